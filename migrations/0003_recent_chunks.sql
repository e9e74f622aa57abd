-- The newest samples, appended in commit order. Each writer commit stores one
-- chunk per live track; in `track_chunks`, clustered by track, every one of
-- those rows landed on a page of its own, so a commit rewrote one page per
-- live track (about 50 MB of WAL and database writes per second at 1920
-- tracks). Here rows are appended in rowid order and fill pages one after
-- the other; the index, a few bytes per row, serves the queries. Every
-- `storage.compact_interval_s` (and when the server opens the database) the
-- writer moves these rows into `track_chunks`, one longer chunk per track, in
-- one transaction: a sample is always in exactly one of the two tables.
CREATE TABLE recent_chunks (
    track_id INTEGER NOT NULL,
    first_unix_ns INTEGER NOT NULL,
    last_unix_ns INTEGER NOT NULL,
    samples INTEGER NOT NULL,
    data BLOB NOT NULL
);
CREATE INDEX recent_chunks_track ON recent_chunks (track_id, first_unix_ns);
