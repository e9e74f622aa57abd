-- Track samples in chunks: one row per track per writer commit instead of one
-- per sample, the samples packed in `data` (format in server/src/chunk.rs).
-- Rows are clustered by track, so every row is a B-tree search and a page
-- write; a chunk pays that once for all the samples of a commit. A chunk
-- spans at most 60 s (first to last stamp). Rows left in `track_samples` by
-- revision 1 are converted to chunks, and that table dropped, when the
-- server opens the database (which SQL alone cannot do: it packs floats).
CREATE TABLE track_chunks (
    track_id INTEGER NOT NULL,
    first_unix_ns INTEGER NOT NULL,
    last_unix_ns INTEGER NOT NULL,
    samples INTEGER NOT NULL,
    data BLOB NOT NULL,
    PRIMARY KEY (track_id, first_unix_ns)
) WITHOUT ROWID;
