-- corridor center storage, revision 1. Times are int64 ns since the Unix
-- epoch (server clock); positions are metres in `map`.

-- Sensor nodes as last seen (the configuration is the source of truth for
-- which nodes may connect; this keeps what they reported).
CREATE TABLE nodes (
    id TEXT PRIMARY KEY NOT NULL,
    level_name TEXT NOT NULL,
    description TEXT NOT NULL DEFAULT '',
    first_seen_unix_ns INTEGER,
    last_seen_unix_ns INTEGER,
    highest_contiguous_sequence INTEGER NOT NULL DEFAULT 0
);

-- One row per global track id.
CREATE TABLE tracks (
    id INTEGER PRIMARY KEY NOT NULL,
    object_class INTEGER NOT NULL,
    level_name TEXT NOT NULL,
    first_seen_unix_ns INTEGER NOT NULL,
    last_seen_unix_ns INTEGER NOT NULL
);
CREATE INDEX tracks_last_seen ON tracks (last_seen_unix_ns);

-- The time series of every track, one row per stored fusion cycle.
CREATE TABLE track_samples (
    track_id INTEGER NOT NULL,
    stamp_unix_ns INTEGER NOT NULL,
    object_class INTEGER NOT NULL,
    x_m REAL NOT NULL,
    y_m REAL NOT NULL,
    yaw_rad REAL NOT NULL,
    speed_mps REAL NOT NULL,
    yaw_rate_radps REAL NOT NULL,
    var_x_m2 REAL NOT NULL,
    var_y_m2 REAL NOT NULL,
    existence_probability REAL NOT NULL,
    PRIMARY KEY (track_id, stamp_unix_ns)
) WITHOUT ROWID;
CREATE INDEX track_samples_stamp ON track_samples (stamp_unix_ns);

-- Zones as configured (kept so that history stays readable after a zone is
-- removed from the configuration).
CREATE TABLE zones (
    id TEXT PRIMARY KEY NOT NULL,
    name TEXT NOT NULL,
    level_name TEXT NOT NULL,
    polygon_json TEXT NOT NULL,
    capacity INTEGER NOT NULL DEFAULT 0
);

-- Per-zone counts of each class, sampled periodically.
CREATE TABLE occupancy (
    zone_id TEXT NOT NULL,
    stamp_unix_ns INTEGER NOT NULL,
    unknown INTEGER NOT NULL,
    person INTEGER NOT NULL,
    bed INTEGER NOT NULL,
    robot INTEGER NOT NULL,
    PRIMARY KEY (zone_id, stamp_unix_ns)
) WITHOUT ROWID;
