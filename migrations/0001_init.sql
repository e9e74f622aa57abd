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
-- (No index on the stamp alone: retention deletes per track through the
-- primary key, which keeps inserts cheap.)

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

-- Per-minute rollups of `occupancy`, kept by the writer as it inserts:
-- sample count and min / sum / max of each class and of the total. Queries
-- whose range and bucket are whole minutes read these (1440 rows a day).
CREATE TABLE occupancy_1m (
    zone_id TEXT NOT NULL,
    minute_unix_ns INTEGER NOT NULL,
    samples INTEGER NOT NULL,
    unknown_min INTEGER NOT NULL, unknown_sum INTEGER NOT NULL, unknown_max INTEGER NOT NULL,
    person_min INTEGER NOT NULL, person_sum INTEGER NOT NULL, person_max INTEGER NOT NULL,
    bed_min INTEGER NOT NULL, bed_sum INTEGER NOT NULL, bed_max INTEGER NOT NULL,
    robot_min INTEGER NOT NULL, robot_sum INTEGER NOT NULL, robot_max INTEGER NOT NULL,
    total_min INTEGER NOT NULL, total_sum INTEGER NOT NULL, total_max INTEGER NOT NULL,
    PRIMARY KEY (zone_id, minute_unix_ns)
) WITHOUT ROWID;
