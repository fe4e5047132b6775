-- A counter that every change to a study's trials (a new trial, a state change: tell, expiry)
-- and every saved chain bumps: a server that caches the study's engine compares it with the
-- one it last read, and catches up from the database when another server (or a tool) changed
-- the study. Triggers keep it in the statement that makes the change, whoever writes.
ALTER TABLE studies ADD COLUMN version INTEGER NOT NULL DEFAULT 0;

CREATE TRIGGER trials_inserted_bump_version AFTER INSERT ON trials
BEGIN
    UPDATE studies SET version = version + 1 WHERE id = NEW.study_id;
END;

CREATE TRIGGER trials_state_bump_version AFTER UPDATE OF state ON trials
BEGIN
    UPDATE studies SET version = version + 1 WHERE id = NEW.study_id;
END;
