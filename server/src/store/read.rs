//! The read side: queries over the read pool.

use super::writer::recent_bucket;
use super::{OccupancyRow, Sample, Store, StoreError};
use crate::occupancy_minute::{self as minute, MINUTE_NS, OccupancySample, Rollup};

impl Store {
    /// The largest track id ever stored (0 if none), so that ids stay
    /// unique across restarts.
    ///
    /// # Errors
    /// On a database error.
    pub async fn max_track_id(&self) -> Result<u64, StoreError> {
        let (id,): (Option<i64>,) = sqlx::query_as("SELECT MAX(id) FROM tracks")
            .fetch_one(&self.read)
            .await?;
        Ok(id.unwrap_or(0).max(0) as u64)
    }

    /// The highest contiguous sequence stored per node.
    ///
    /// # Errors
    /// On a database error.
    pub async fn node_sequences(
        &self,
    ) -> Result<std::collections::HashMap<String, u64>, StoreError> {
        let rows: Vec<(String, i64)> =
            sqlx::query_as("SELECT id, highest_contiguous_sequence FROM nodes")
                .fetch_all(&self.read)
                .await?;
        Ok(rows
            .into_iter()
            .map(|(id, s)| (id, s.max(0) as u64))
            .collect())
    }

    /// A track's class, level, first and last stamps.
    ///
    /// # Errors
    /// On a database error.
    pub async fn track(&self, id: u64) -> Result<Option<(i32, String, i64, i64)>, StoreError> {
        // The row's last stamp is written lazily (TRACK_ROW_STALE_NS); the
        // newest chunk has the exact one: compacted, or a recent one after it.
        let row: Option<(i64, String, i64, i64)> = sqlx::query_as(
            "SELECT object_class, level_name, first_seen_unix_ns, MAX(last_seen_unix_ns, \
             COALESCE((SELECT last_unix_ns FROM track_chunks WHERE track_id = tracks.id \
             ORDER BY first_unix_ns DESC LIMIT 1), last_seen_unix_ns)) FROM tracks WHERE id = ?",
        )
        .bind(id as i64)
        .fetch_optional(&self.read)
        .await?;
        let Some((class, level, first, last)) = row else {
            return Ok(None);
        };
        let mut recent = Vec::new();
        self.recent_samples(id, last.saturating_add(1), i64::MAX, &mut recent)
            .await?;
        let last = recent.iter().map(|s| s.stamp_unix_ns).fold(last, i64::max);
        Ok(Some((class as i32, level, first, last)))
    }

    /// A track's samples in `[from, to]` (inclusive), oldest first.
    ///
    /// # Errors
    /// On a database error, or a stored chunk this build cannot read.
    pub async fn samples(
        &self,
        id: u64,
        from_ns: i64,
        to_ns: i64,
    ) -> Result<Vec<Sample>, StoreError> {
        // A chunk holding a stamp >= from starts at most MAX_SPAN before it.
        let chunks: Vec<(Vec<u8>,)> = sqlx::query_as(
            "SELECT data FROM track_chunks WHERE track_id = ? AND first_unix_ns BETWEEN ? AND ? \
             AND last_unix_ns >= ? ORDER BY first_unix_ns",
        )
        .bind(id as i64)
        .bind(from_ns.saturating_sub(crate::chunk::MAX_SPAN_NS))
        .bind(to_ns)
        .bind(from_ns)
        .fetch_all(&self.read)
        .await?;
        let mut out = Vec::new();
        for (data,) in &chunks {
            crate::chunk::decode_into(id, data, &mut out).map_err(|source| StoreError::Chunk {
                track_id: id,
                source,
            })?;
        }
        // Then the recent ones: every one was written after every compacted
        // chunk, so they come last (the newer writes).
        self.recent_samples(id, from_ns, to_ns, &mut out).await?;
        out.retain(|s| (from_ns..=to_ns).contains(&s.stamp_unix_ns));
        // Chunks do not overlap unless a stamp was written again in a later
        // commit: one sample per stamp, that of the chunk that starts later
        // (the newer write), as a replaced row was.
        crate::chunk::sort_newest_per_stamp(&mut out);
        Ok(out)
    }

    /// Appends track `id`'s samples of the recent tier that chunks starting
    /// in `[from - MAX_SPAN, to]` and ending at or after `from` hold, in
    /// write order (unfiltered by stamp).
    async fn recent_samples(
        &self,
        id: u64,
        from_ns: i64,
        to_ns: i64,
        out: &mut Vec<Sample>,
    ) -> Result<(), StoreError> {
        let rows: Vec<(Vec<u8>,)> = sqlx::query_as(
            "SELECT data FROM recent_chunks WHERE bucket = ? AND first_unix_ns BETWEEN ? AND ? \
             AND last_unix_ns >= ? ORDER BY rowid",
        )
        .bind(recent_bucket(id))
        .bind(from_ns.saturating_sub(crate::chunk::MAX_SPAN_NS))
        .bind(to_ns)
        .bind(from_ns)
        .fetch_all(&self.read)
        .await?;
        for (data,) in &rows {
            crate::chunk::decode_tagged_into(data, Some(id), out).map_err(|source| {
                StoreError::Chunk {
                    track_id: id,
                    source,
                }
            })?;
        }
        Ok(())
    }

    /// Occupancy buckets of one zone: for each `bucket_ns` slice of
    /// `[from, to)` that holds samples, the sample count and min / mean / max
    /// of each class and of the total.
    ///
    /// # Errors
    /// On a database error, or stored samples that cannot be read.
    pub async fn occupancy_buckets(
        &self,
        zone_id: &str,
        from_ns: i64,
        to_ns: i64,
        bucket_ns: i64,
    ) -> Result<Vec<OccupancyBucket>, StoreError> {
        let bucket_ns = bucket_ns.max(1);
        let whole_minutes = from_ns.rem_euclid(MINUTE_NS) == 0
            && to_ns.rem_euclid(MINUTE_NS) == 0
            && bucket_ns % MINUTE_NS == 0;
        // (bucket index, statistics), in bucket order
        let mut out: Vec<(i64, Rollup)> = Vec::new();
        if whole_minutes {
            // Every bucket is whole minutes: the minutes' rollups, folded
            // into buckets here (cheaper than SQLite's GROUP BY sorter).
            // One row back: sqlx hands SQLite rows over one at a time (~15
            // µs each), so the day's 1440 minute rows come as one JSON array.
            let (json,): (String,) = sqlx::query_as(
                "SELECT json_group_array(json_array(minute_unix_ns, samples, \
                 unknown_min, unknown_sum, unknown_max, person_min, person_sum, person_max, \
                 bed_min, bed_sum, bed_max, robot_min, robot_sum, robot_max, \
                 total_min, total_sum, total_max)) FROM occupancy_1m \
                 WHERE zone_id = ?1 AND minute_unix_ns >= ?2 AND minute_unix_ns < ?3",
            )
            .bind(zone_id)
            .bind(from_ns)
            .bind(to_ns)
            .fetch_one(&self.read)
            .await?;
            let mut parsed: Vec<[i64; 17]> =
                serde_json::from_str(&json).map_err(|e| sqlx::Error::Decode(Box::new(e)))?;
            // (in key order as SQLite reads them; an ORDER BY in the
            // aggregate would sort them all again)
            if !parsed.is_sorted_by_key(|v| v[0]) {
                parsed.sort_unstable_by_key(|v| v[0]);
            }
            for v in parsed {
                let mut rollup = Rollup {
                    samples: v[1],
                    ..Rollup::default()
                };
                for (k, s) in rollup.stats.iter_mut().enumerate() {
                    s.copy_from_slice(&v[2 + 3 * k..5 + 3 * k]);
                }
                let bucket =
                    ((i128::from(v[0]) - i128::from(from_ns)) / i128::from(bucket_ns)) as i64;
                if out.last().is_none_or(|(b, _)| *b != bucket) {
                    out.push((bucket, Rollup::default()));
                }
                if let Some((_, acc)) = out.last_mut() {
                    acc.merge(&rollup);
                }
            }
        } else {
            // Buckets cut minutes: the samples of every minute the range
            // touches (one row per minute, as hex text in one row back).
            let samples = self
                .occupancy_samples(zone_id, minute::minute_of(from_ns), to_ns)
                .await?;
            for (stamp, counts) in samples {
                if stamp < from_ns || stamp >= to_ns {
                    continue;
                }
                // (i128: a range may span more than i64 nanoseconds)
                let bucket =
                    ((i128::from(stamp) - i128::from(from_ns)) / i128::from(bucket_ns)) as i64;
                if out.last().is_none_or(|(b, _)| *b != bucket) {
                    out.push((bucket, Rollup::default()));
                }
                if let Some((_, acc)) = out.last_mut() {
                    acc.add(counts);
                }
            }
        }
        Ok(out
            .into_iter()
            .map(|(b, r)| {
                let n = r.samples.max(1) as f64;
                let stat = |s: [i64; 3]| (s[0] as u32, s[1] as f64 / n, s[2] as u32);
                OccupancyBucket {
                    // (at or before a sample's stamp: no overflow)
                    start_unix_ns: (i128::from(from_ns) + i128::from(b) * i128::from(bucket_ns))
                        as i64,
                    samples: r.samples as u32,
                    per_class: [
                        stat(r.stats[0]),
                        stat(r.stats[1]),
                        stat(r.stats[2]),
                        stat(r.stats[3]),
                    ],
                    total: stat(r.stats[4]),
                }
            })
            .collect())
    }

    /// The stored samples of a zone's minute rows that start in
    /// `[from_minute_ns, to_ns)`, in stamp order.
    async fn occupancy_samples(
        &self,
        zone_id: &str,
        from_minute_ns: i64,
        to_ns: i64,
    ) -> Result<Vec<OccupancySample>, StoreError> {
        // A day of rows per query (4 MB of text at 1 Hz, 400 MB at 100 Hz:
        // under SQLite's 1 GB limit on a value), each query going on after
        // the last row of the one before.
        const ROWS_PER_QUERY: i64 = 1440;
        let bad = |source| StoreError::Occupancy {
            zone_id: zone_id.to_owned(),
            source,
        };
        let mut out = Vec::new();
        let mut from = from_minute_ns;
        loop {
            let (text, last, rows): (Option<String>, Option<i64>, i64) = sqlx::query_as(
                "SELECT group_concat(hex(data), ''), MAX(minute_unix_ns), COUNT(*) FROM \
                 (SELECT data, minute_unix_ns FROM occupancy_samples \
                 WHERE zone_id = ?1 AND minute_unix_ns >= ?2 AND minute_unix_ns < ?3 \
                 ORDER BY minute_unix_ns LIMIT ?4)",
            )
            .bind(zone_id)
            .bind(from)
            .bind(to_ns)
            .bind(ROWS_PER_QUERY)
            .fetch_one(&self.read)
            .await?;
            let data = minute::from_hex(text.as_deref().unwrap_or_default()).map_err(bad)?;
            minute::decode_into(&data, &mut out).map_err(bad)?;
            match last {
                Some(last) if rows == ROWS_PER_QUERY && last < i64::MAX => from = last + 1,
                _ => break,
            }
        }
        // (rows come in key order as SQLite reads them; an ORDER BY in the
        // aggregate would sort a day's 4 MB of text again)
        if !out.is_sorted_by_key(|s| s.0) {
            out.sort_unstable_by_key(|s| s.0);
        }
        Ok(out)
    }

    /// The newest occupancy sample of a zone at or before `at_ns`.
    ///
    /// # Errors
    /// On a database error, or stored samples that cannot be read.
    pub async fn occupancy_at(
        &self,
        zone_id: &str,
        at_ns: i64,
    ) -> Result<Option<OccupancyRow>, StoreError> {
        // The minute of `at_ns` may hold only later samples; every earlier
        // row holds only earlier ones, so the newest two rows are enough.
        let rows: Vec<(Vec<u8>,)> = sqlx::query_as(
            "SELECT data FROM occupancy_samples WHERE zone_id = ? AND minute_unix_ns <= ? \
             ORDER BY minute_unix_ns DESC LIMIT 2",
        )
        .bind(zone_id)
        .bind(at_ns)
        .fetch_all(&self.read)
        .await?;
        let mut samples = Vec::new();
        for (data,) in &rows {
            samples.clear();
            minute::decode_into(data, &mut samples).map_err(|source| StoreError::Occupancy {
                zone_id: zone_id.to_owned(),
                source,
            })?;
            if let Some(&(stamp, counts)) = samples.iter().rev().find(|s| s.0 <= at_ns) {
                return Ok(Some(OccupancyRow {
                    zone_id: zone_id.to_owned(),
                    stamp_unix_ns: stamp,
                    counts,
                }));
            }
        }
        Ok(None)
    }

    /// How many tracks, track samples and occupancy samples are stored, for
    /// diagnostics and tests.
    ///
    /// # Errors
    /// On a database error.
    pub async fn counts(&self) -> Result<(u64, u64, u64), StoreError> {
        let (a, b, c): (i64, i64, i64) = sqlx::query_as(
            "SELECT (SELECT COUNT(*) FROM tracks), (SELECT COALESCE(SUM(samples), 0) FROM track_chunks) \
             + (SELECT COALESCE(SUM(samples), 0) FROM recent_chunks), \
             (SELECT COALESCE(SUM(samples), 0) FROM occupancy_1m)",
        )
        .fetch_one(&self.read)
        .await?;
        Ok((a as u64, b as u64, c as u64))
    }
}

/// Occupancy statistics of one time bucket.
#[derive(Debug, Clone, PartialEq)]
pub struct OccupancyBucket {
    pub start_unix_ns: i64,
    pub samples: u32,
    /// min, mean, max per class (unknown, person, bed, robot).
    pub per_class: [(u32, f64, u32); 4],
    pub total: (u32, f64, u32),
}
