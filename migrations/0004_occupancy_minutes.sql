-- Occupancy samples packed a minute to a row. Revision 3 kept a row per
-- sample in `occupancy` beside the per-minute rollups of `occupancy_1m`; a
-- query whose range or bucket was not whole minutes (an API client asking
-- for "now - 24 h .. now") had SQLite group 86 400 rows a day, 85-145 ms. Here
-- `occupancy_samples` holds each zone's samples of one minute in one row, so
-- any range reads at most one row per minute (1441 a day), folded in Rust.
-- The rollups stay in their own small rows: whole-minute queries (a
-- dashboard's day view) read only those.
--
-- `data`: the minute's samples in stamp order, no stamp twice, 24 bytes each,
-- big-endian: stamp_unix_ns (i64), then unknown, person, bed, robot (u32).
-- (Big-endian so that SQL can write it: printf('%016X') and unhex().) The
-- writer rewrites a touched minute's two rows whole; a zone's minute has a
-- row in both tables or in neither, and its rollup is always that of `data`.
-- (A rowid table: rows of 1.4 kB and more would each take an overflow page
-- in a WITHOUT ROWID B-tree.)
CREATE TABLE occupancy_samples (
    zone_id TEXT NOT NULL,
    minute_unix_ns INTEGER NOT NULL,
    data BLOB NOT NULL,
    PRIMARY KEY (zone_id, minute_unix_ns)
);

-- The rows of revision 3 move in here; the rollups are rebuilt from them
-- (revision 3 also rolled up a repeated stamp that its INSERT OR IGNORE had
-- dropped).
INSERT INTO occupancy_samples (zone_id, minute_unix_ns, data)
SELECT zone_id, minute,
    unhex(group_concat(printf('%016X%08X%08X%08X%08X', stamp_unix_ns, unknown, person, bed, robot),
        '' ORDER BY stamp_unix_ns))
FROM (SELECT *, stamp_unix_ns - ((stamp_unix_ns % 60000000000) + 60000000000) % 60000000000 AS minute
      FROM occupancy)
GROUP BY zone_id, minute;

DELETE FROM occupancy_1m;
INSERT INTO occupancy_1m (zone_id, minute_unix_ns, samples,
    unknown_min, unknown_sum, unknown_max, person_min, person_sum, person_max,
    bed_min, bed_sum, bed_max, robot_min, robot_sum, robot_max,
    total_min, total_sum, total_max)
SELECT zone_id, minute, COUNT(*),
    MIN(unknown), SUM(unknown), MAX(unknown), MIN(person), SUM(person), MAX(person),
    MIN(bed), SUM(bed), MAX(bed), MIN(robot), SUM(robot), MAX(robot),
    MIN(total), SUM(total), MAX(total)
FROM (SELECT *, unknown + person + bed + robot AS total,
        stamp_unix_ns - ((stamp_unix_ns % 60000000000) + 60000000000) % 60000000000 AS minute
      FROM occupancy)
GROUP BY zone_id, minute;

DROP TABLE occupancy;
