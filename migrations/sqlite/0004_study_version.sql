-- A counter every write that changes a study's observations, pending points, chain or settings
-- bumps: a server that caches the study's engine compares it with the one it last read, and
-- catches up from the database when another server (or a tool) changed the study.
ALTER TABLE studies ADD COLUMN version INTEGER NOT NULL DEFAULT 0;
