-- Trial leases: a pending trial holds its point until lease_expires_at (the database's clock,
-- UTC, RFC 3339); a trial whose lease ran out before a tell is 'expired': out of the model's
-- fantasies and the budget, its point free again, a late tell still accepted. SQLite cannot
-- change a CHECK constraint in place, so the table is rebuilt with the new state.
CREATE TABLE trials_leased (
    id               INTEGER PRIMARY KEY AUTOINCREMENT,
    study_id         INTEGER NOT NULL REFERENCES studies (id) ON DELETE CASCADE,
    state            TEXT    NOT NULL CHECK (state IN ('pending', 'completed', 'failed', 'abandoned', 'expired')),
    origin           TEXT    NOT NULL CHECK (origin IN ('initial_design', 'acquisition', 'random', 'imported')),
    design_index     INTEGER,
    client_id        TEXT,
    point            BLOB    NOT NULL,
    outcome          TEXT    CHECK (outcome IN ('quality', 'collision', 'failed', 'abandoned')),
    quality          REAL,
    contacts         INTEGER CHECK (contacts IS NULL OR contacts >= 0),
    reason           TEXT,
    created_at       TEXT    NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
    finished_at      TEXT,
    lease_expires_at TEXT,
    CHECK ((state IN ('pending', 'expired')) = (outcome IS NULL))
);

-- Trials pending before leases existed get a lease of the default length from now.
INSERT INTO trials_leased (id, study_id, state, origin, design_index, client_id, point, outcome,
                           quality, contacts, reason, created_at, finished_at, lease_expires_at)
SELECT id, study_id, state, origin, design_index, client_id, point, outcome, quality, contacts,
       reason, created_at, finished_at,
       CASE WHEN state = 'pending'
            THEN strftime('%Y-%m-%dT%H:%M:%fZ', 'now', '+600 seconds') END
FROM trials;

DROP TABLE trials;
ALTER TABLE trials_leased RENAME TO trials;

CREATE INDEX trials_by_study_state ON trials (study_id, state, id);
CREATE INDEX trials_pending_by_client ON trials (study_id, client_id) WHERE state = 'pending';
CREATE INDEX trials_leases ON trials (lease_expires_at) WHERE state = 'pending';

-- How long a study's asked trials are held without a heartbeat.
ALTER TABLE studies ADD COLUMN lease_seconds INTEGER NOT NULL DEFAULT 600 CHECK (lease_seconds > 0);

-- API tokens: only a SHA-256 of each is stored.
CREATE TABLE tokens (
    id          INTEGER PRIMARY KEY AUTOINCREMENT,
    name        TEXT    NOT NULL,
    scope       TEXT    NOT NULL CHECK (scope IN ('read', 'write', 'admin')),
    hash        TEXT    NOT NULL UNIQUE,
    created_at  TEXT    NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
    revoked_at  TEXT
);
