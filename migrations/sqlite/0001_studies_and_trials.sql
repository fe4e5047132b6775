-- Studies and their trials. Points are stored as little-endian f64 blobs in the unit cube, so a
-- restarted server hands the engine bit-identical data.

CREATE TABLE studies (
    id          INTEGER PRIMARY KEY AUTOINCREMENT,
    name        TEXT    NOT NULL,
    -- JSON array of {name, low, high}, in coordinate order.
    parameters  TEXT    NOT NULL,
    -- JSON of the engine settings (ubo::study::EngineSettings).
    settings    TEXT    NOT NULL,
    budget      INTEGER CHECK (budget IS NULL OR budget >= 0),
    metadata    TEXT    NOT NULL DEFAULT '{}',
    -- JSON of the hyperparameter chain after the last fit (ubo::study::engine::ChainState).
    chain       TEXT,
    created_at  TEXT    NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now'))
);

CREATE TABLE trials (
    id           INTEGER PRIMARY KEY AUTOINCREMENT,
    study_id     INTEGER NOT NULL REFERENCES studies (id) ON DELETE CASCADE,
    state        TEXT    NOT NULL CHECK (state IN ('pending', 'completed', 'failed', 'abandoned')),
    -- 'initial_design', 'acquisition', 'random' (created by ask) or 'imported' (told without ask).
    origin       TEXT    NOT NULL CHECK (origin IN ('initial_design', 'acquisition', 'random', 'imported')),
    design_index INTEGER,
    client_id    TEXT,
    point        BLOB    NOT NULL,
    -- The outcome: NULL while pending; 'quality', 'collision', 'failed' or 'abandoned'.
    outcome      TEXT    CHECK (outcome IN ('quality', 'collision', 'failed', 'abandoned')),
    quality      REAL,
    contacts     INTEGER CHECK (contacts IS NULL OR contacts >= 0),
    reason       TEXT,
    created_at   TEXT    NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
    finished_at  TEXT,
    CHECK ((state = 'pending') = (outcome IS NULL))
);

CREATE INDEX trials_by_study_state ON trials (study_id, state, id);
CREATE INDEX trials_pending_by_client ON trials (study_id, client_id) WHERE state = 'pending';
