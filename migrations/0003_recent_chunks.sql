-- The newest samples, appended in commit order. A commit used to store one
-- chunk per live track in `track_chunks`, clustered by track: every one of
-- those rows landed on a page of its own, so a commit rewrote one page per
-- live track (46-63 MB of disk writes a second at 1920 tracks). Here each
-- commit appends one row per bucket of tracks (track_id % 64), holding the
-- samples of its tracks tagged with their ids (chunk format 2), so rows fill
-- pages one after the other and a commit writes a few dozen rows, not one per
-- track. Every `storage.compact_interval_s` (and when the server opens or
-- closes the database) the writer moves these rows into `track_chunks`, one
-- longer chunk per track, in one transaction: a sample is always in exactly
-- one of the two tables.
CREATE TABLE recent_chunks (
    bucket INTEGER NOT NULL,
    first_unix_ns INTEGER NOT NULL,
    last_unix_ns INTEGER NOT NULL,
    samples INTEGER NOT NULL,
    data BLOB NOT NULL
);
CREATE INDEX recent_chunks_bucket ON recent_chunks (bucket, first_unix_ns);
