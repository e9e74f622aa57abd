//! The writing side: the one writer task, its batches and transactions,
//! the two tiers of sample chunks, compaction and the retention sweep.

use std::time::Duration;

use sqlx::{QueryBuilder, Sqlite, SqlitePool};
use tokio::sync::{mpsc, oneshot};

use super::{OccupancyRow, Sample, StoreError, StoreOptions, close_pool};
use crate::occupancy_minute::{self as minute, MINUTE_NS, OccupancySample, Rollup};

#[derive(Debug)]
pub(super) enum WriteMsg {
    Samples {
        level_name: String,
        samples: Vec<Sample>,
    },
    Occupancy(Vec<OccupancyRow>),
    Node {
        id: String,
        level_name: String,
        description: String,
        seen_unix_ns: i64,
        highest_contiguous_sequence: u64,
    },
    Flush(oneshot::Sender<()>),
    /// Commit what came before, close the database, stop.
    Close(oneshot::Sender<()>),
}

/// The writing side, cheap to clone. Sends never block the caller for long:
/// the queue holds [`WRITE_QUEUE`] batches, and a full queue drops the batch
/// (counted) rather than stall fusion.
#[derive(Debug, Clone)]
pub struct StoreWriter {
    pub(super) tx: mpsc::Sender<WriteMsg>,
    dropped: std::sync::Arc<std::sync::atomic::AtomicU64>,
    health: std::sync::Arc<WriteHealth>,
}

/// How the writer's transactions are going (shared with the writer task).
#[derive(Debug, Default)]
pub struct WriteHealth {
    /// Batches whose transaction failed (their rows are lost).
    pub failed: std::sync::atomic::AtomicU64,
    /// The last failure, while no transaction has succeeded since.
    pub failing: std::sync::Mutex<Option<String>>,
}

/// Batches queued to the writer before new ones are dropped.
pub const WRITE_QUEUE: usize = 1024;

/// Most samples one transaction takes from the queue. A writer behind its
/// queue drains it in transactions of this size instead of one of the whole
/// backlog: a 500-batch backlog of 1920 tracks was one 1M-sample
/// transaction whose buffers (about 200 MB) the allocator kept afterwards
/// (BENCHMARKS, "Soak again"). At the 1 s default commit interval and 10 Hz
/// a commit holds 10 cycles, 19 200 samples at 1920 tracks.
pub const MAX_SAMPLES_PER_COMMIT: usize = 65_536;

impl StoreWriter {
    fn send(&self, msg: WriteMsg) {
        if self.tx.try_send(msg).is_err() {
            self.dropped
                .fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        }
    }

    /// Queues track samples (one fusion cycle, or several).
    pub fn samples(&self, level_name: &str, samples: Vec<Sample>) {
        if !samples.is_empty() {
            self.send(WriteMsg::Samples {
                level_name: level_name.to_owned(),
                samples,
            });
        }
    }

    /// Queues occupancy rows.
    pub fn occupancy(&self, rows: Vec<OccupancyRow>) {
        if !rows.is_empty() {
            self.send(WriteMsg::Occupancy(rows));
        }
    }

    /// Records a node's last contact and sequence.
    pub fn node(
        &self,
        id: &str,
        level_name: &str,
        description: &str,
        seen_unix_ns: i64,
        highest_contiguous_sequence: u64,
    ) {
        self.send(WriteMsg::Node {
            id: id.to_owned(),
            level_name: level_name.to_owned(),
            description: description.to_owned(),
            seen_unix_ns,
            highest_contiguous_sequence,
        });
    }

    /// Batches queued and not yet taken by the writer.
    #[must_use]
    pub fn queue_depth(&self) -> usize {
        self.tx.max_capacity() - self.tx.capacity()
    }

    /// Whether the writer task still runs.
    #[must_use]
    pub fn is_open(&self) -> bool {
        !self.tx.is_closed()
    }

    /// Batches lost to failed transactions (disk full, database locked...).
    #[must_use]
    pub fn failed(&self) -> u64 {
        self.health
            .failed
            .load(std::sync::atomic::Ordering::Relaxed)
    }

    /// The error of the last transaction, while it is failing.
    #[must_use]
    pub fn failing(&self) -> Option<String> {
        self.health
            .failing
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .clone()
    }

    /// Batches dropped because the writer fell behind.
    #[must_use]
    pub fn dropped(&self) -> u64 {
        self.dropped.load(std::sync::atomic::Ordering::Relaxed)
    }

    /// Waits until everything queued before this call is committed.
    ///
    /// # Errors
    /// When the writer has stopped.
    pub async fn flush(&self) -> Result<(), StoreError> {
        let (tx, rx) = oneshot::channel();
        self.tx
            .send(WriteMsg::Flush(tx))
            .await
            .map_err(|_| StoreError::WriterGone)?;
        rx.await.map_err(|_| StoreError::WriterGone)
    }
}

/// Rows per multi-row INSERT, largest first (SQLite allows 32766 bound
/// values: 512 rows of 18 columns is 9216). Only these sizes are used, so
/// each connection caches at most four prepared statements per table; with
/// any size, every distinct count would be prepared and cached anew (sqlx
/// keeps 100 per connection, up to hundreds of kB each) and memory would
/// creep up for as long as the server runs.
pub(super) const INSERT_SIZES: [usize; 4] = [512, 64, 8, 1];

/// `items` in consecutive chunks whose lengths are all in [`INSERT_SIZES`].
pub(super) fn insert_chunks<T>(items: &[T]) -> impl Iterator<Item = &[T]> {
    let mut rest = items;
    std::iter::from_fn(move || {
        let size = INSERT_SIZES.into_iter().find(|&n| n <= rest.len())?;
        let (chunk, tail) = rest.split_at(size);
        rest = tail;
        Some(chunk)
    })
}

/// Starts the writer task on `pool` (its one connection) and returns its
/// sending side. Detached: [`super::Store::close`] waits for it through its
/// Close message.
pub(super) fn start(pool: SqlitePool, o: &StoreOptions) -> StoreWriter {
    let (tx, rx) = mpsc::channel(WRITE_QUEUE);
    let health = std::sync::Arc::new(WriteHealth::default());
    tokio::spawn(writer_task(
        pool,
        rx,
        WriterTiming {
            retention: o.retention,
            commit_interval: o.commit_interval,
            compact_interval: o.compact_interval,
        },
        health.clone(),
    ));
    StoreWriter {
        tx,
        dropped: std::sync::Arc::default(),
        health,
    }
}

/// When the writer commits, compacts and prunes.
#[derive(Debug, Clone, Copy)]
struct WriterTiming {
    retention: Duration,
    commit_interval: Duration,
    compact_interval: Duration,
}

async fn writer_task(
    pool: SqlitePool,
    mut rx: mpsc::Receiver<WriteMsg>,
    timing: WriterTiming,
    health: std::sync::Arc<WriteHealth>,
) {
    let WriterTiming {
        retention,
        commit_interval,
        compact_interval,
    } = timing;
    let compact_now = |pool: SqlitePool| async move {
        if let Err(e) = compact(&pool).await {
            tracing::error!("storage compaction failed, retried later: {e}");
        }
    };
    let mut last_compact = tokio::time::Instant::now();
    let sweep = |pool: SqlitePool| async move {
        let before = crate::now_unix_ns() - retention.as_nanos().min(i64::MAX as u128) as i64;
        if let Err(e) = prune_before(&pool, before).await {
            tracing::error!("retention sweep: {e}");
        }
    };
    sweep(pool.clone()).await;
    let hour = Duration::from_secs(3600);
    let mut prune = tokio::time::interval_at(tokio::time::Instant::now() + hour, hour);
    let mut last_commit = tokio::time::Instant::now();
    let mut track_rows = TrackRows::default();
    loop {
        let first = tokio::select! {
            biased;
            m = rx.recv() => m,
            _ = prune.tick() => {
                sweep(pool.clone()).await;
                continue;
            }
        };
        let Some(first) = first else { break };
        // Everything that arrives until the commit interval is up goes into
        // one transaction; a flush or close ends the wait.
        let deadline = last_commit + commit_interval;
        let samples_of = |m: &WriteMsg| match m {
            WriteMsg::Samples { samples, .. } => samples.len(),
            _ => 0,
        };
        let mut held = samples_of(&first);
        let mut batch = vec![first];
        while batch.len() < WRITE_QUEUE
            && held < MAX_SAMPLES_PER_COMMIT
            && !matches!(batch.last(), Some(WriteMsg::Flush(_) | WriteMsg::Close(_)))
        {
            let next = match rx.try_recv() {
                Ok(m) => Some(m),
                Err(mpsc::error::TryRecvError::Disconnected) => None,
                Err(mpsc::error::TryRecvError::Empty) => {
                    tokio::time::timeout_at(deadline, rx.recv())
                        .await
                        .ok()
                        .flatten()
                }
            };
            match next {
                Some(m) => {
                    held += samples_of(&m);
                    batch.push(m);
                }
                None => break,
            }
        }
        last_commit = tokio::time::Instant::now();
        let close = batch.iter().position(|m| matches!(m, WriteMsg::Close(_)));
        let closer = close.map(|i| batch.split_off(i));
        let mut flushes = Vec::new();
        let result = write_batch(&pool, batch, &mut flushes, &mut track_rows).await;
        {
            let mut failing = health
                .failing
                .lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner);
            match result {
                Ok(()) => {
                    if let Some(e) = failing.take() {
                        tracing::warn!("storage writes again (last failure: {e})");
                    }
                }
                Err(e) => {
                    health
                        .failed
                        .fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    tracing::error!("storage write failed, batch lost: {e}");
                    *failing = Some(e.to_string());
                }
            }
        }
        for f in flushes {
            let _ = f.send(());
        }
        if closer.is_some() || last_compact.elapsed() >= compact_interval {
            compact_now(pool.clone()).await;
            last_compact = tokio::time::Instant::now();
        }
        if let Some(mut rest) = closer {
            close_pool(&pool).await;
            if let WriteMsg::Close(done) = rest.swap_remove(0) {
                let _ = done.send(());
            }
            return;
        }
    }
    close_pool(&pool).await;
}

/// A track row's `last_seen_unix_ns` is rewritten once it lags the track's
/// newest sample by this much, not at every commit: rewriting every live
/// track's row each commit cost as much as storing its samples. Readers take
/// the exact stamp from the newest chunk.
pub const TRACK_ROW_STALE_NS: i64 = 10_000_000_000;

/// A track's row as a batch has it: id, (class, level, first seen, last seen).
type TrackRow<'a> = (u64, (i32, &'a str, i64, i64));

/// What the writer last wrote to each recently seen track's row.
#[derive(Debug, Default)]
struct TrackRows {
    /// id -> (class, first seen, last seen) as in the row.
    rows: std::collections::HashMap<u64, (i32, i64, i64)>,
}

impl TrackRows {
    /// Whether a row written as `(class, first, last)` must be written again.
    fn stale(&self, id: u64, class: i32, first: i64, last: i64) -> bool {
        self.rows.get(&id).is_none_or(|&(c, f, l)| {
            c != class || first < f || last.saturating_sub(l) >= TRACK_ROW_STALE_NS
        })
    }

    /// After a commit: remember what was written, forget tracks not seen for
    /// a minute (the map stays as large as the live world).
    fn committed(&mut self, written: &[TrackRow<'_>], newest_ns: i64) {
        for &(id, (class, _, first, last)) in written {
            self.rows.insert(id, (class, first, last));
        }
        let horizon = newest_ns.saturating_sub(MINUTE_NS);
        self.rows.retain(|_, &mut (_, _, l)| l >= horizon);
    }
}

async fn write_batch(
    pool: &SqlitePool,
    batch: Vec<WriteMsg>,
    flushes: &mut Vec<oneshot::Sender<()>>,
    track_rows: &mut TrackRows,
) -> Result<(), sqlx::Error> {
    // Coalesce the batch: every message's samples and occupancy rows go into
    // a few large statements.
    // (index into `levels`, sample): one level name per message, not a
    // copy per sample
    let mut levels: Vec<String> = Vec::new();
    let mut samples: Vec<(usize, Sample)> = Vec::new();
    let mut occupancy: Vec<OccupancyRow> = Vec::new();
    let mut nodes = Vec::new();
    for msg in batch {
        match msg {
            // Close is split off before writing; answered like a flush here.
            WriteMsg::Flush(done) | WriteMsg::Close(done) => flushes.push(done),
            WriteMsg::Samples {
                level_name,
                samples: s,
            } => {
                let level = levels
                    .iter()
                    .position(|l| *l == level_name)
                    .unwrap_or_else(|| {
                        levels.push(level_name);
                        levels.len() - 1
                    });
                samples.extend(s.into_iter().map(|x| (level, x)));
            }
            WriteMsg::Occupancy(rows) => occupancy.extend(rows),
            node @ WriteMsg::Node { .. } => nodes.push(node),
        }
    }
    let mut tx = pool.begin().await?;
    // Track rows: one per id.
    let mut tracks: std::collections::BTreeMap<u64, (i32, &str, i64, i64)> =
        std::collections::BTreeMap::new();
    for &(level, ref s) in &samples {
        let e = tracks.entry(s.track_id).or_insert((
            s.object_class,
            levels[level].as_str(),
            s.first_seen_unix_ns,
            s.stamp_unix_ns,
        ));
        e.0 = s.object_class;
        e.2 = e.2.min(s.first_seen_unix_ns);
        e.3 = e.3.max(s.stamp_unix_ns);
    }
    let newest_ns = tracks.values().map(|t| t.3).max().unwrap_or(i64::MIN);
    let tracks: Vec<_> = tracks
        .into_iter()
        .filter(|&(id, (class, _, first, last))| track_rows.stale(id, class, first, last))
        .collect();
    for chunk in insert_chunks(&tracks) {
        let mut q = QueryBuilder::<Sqlite>::new(
            "INSERT INTO tracks (id, object_class, level_name, first_seen_unix_ns, last_seen_unix_ns) ",
        );
        q.push_values(chunk, |mut b, (id, (class, level, first, last))| {
            b.push_bind(*id as i64)
                .push_bind(i64::from(*class))
                .push_bind(*level)
                .push_bind(*first)
                .push_bind(*last);
        });
        q.push(
            " ON CONFLICT(id) DO UPDATE SET object_class = excluded.object_class, \
             last_seen_unix_ns = MAX(last_seen_unix_ns, excluded.last_seen_unix_ns), \
             first_seen_unix_ns = MIN(first_seen_unix_ns, excluded.first_seen_unix_ns)",
        );
        q.build().execute(&mut *tx).await?;
    }
    let rows = recent_chunk_rows(samples.iter().map(|(_, s)| *s));
    insert_chunk_rows(&mut tx, Tier::Recent, &rows).await?;
    write_occupancy(&mut tx, &occupancy).await?;
    for node in nodes {
        let WriteMsg::Node {
            id,
            level_name,
            description,
            seen_unix_ns,
            highest_contiguous_sequence,
        } = node
        else {
            continue;
        };
        sqlx::query(
            "INSERT INTO nodes (id, level_name, description, first_seen_unix_ns, last_seen_unix_ns, \
             highest_contiguous_sequence) VALUES (?1, ?2, ?3, ?4, ?4, ?5) \
             ON CONFLICT(id) DO UPDATE SET level_name = excluded.level_name, \
             description = excluded.description, last_seen_unix_ns = excluded.last_seen_unix_ns, \
             highest_contiguous_sequence = MAX(highest_contiguous_sequence, excluded.highest_contiguous_sequence)",
        )
        .bind(id)
        .bind(level_name)
        .bind(description)
        .bind(seen_unix_ns)
        .bind(highest_contiguous_sequence.min(i64::MAX as u64) as i64)
        .execute(&mut *tx)
        .await?;
    }
    tx.commit().await?;
    // (A failed transaction changed no row: nothing to remember.)
    track_rows.committed(&tracks, newest_ns);
    Ok(())
}

/// A chunk row: track id (or recent bucket), first and last stamp, sample
/// count, packed data.
type ChunkRow = (i64, i64, i64, i64, Vec<u8>);

/// Tracks share `recent_chunks` rows by `track_id % RECENT_BUCKETS`: a commit
/// writes this many rows at most, not one per track, and reading one track's
/// recent samples decodes 1/64 of a commit's.
pub const RECENT_BUCKETS: u64 = 64;

pub(super) fn recent_bucket(track_id: u64) -> i64 {
    (track_id % RECENT_BUCKETS) as i64
}

/// A commit's samples as `recent_chunks` rows: per bucket, its tracks'
/// samples (a stamp given twice: the later one) sorted by stamp and cut into
/// runs of at most [`crate::chunk::MAX_SPAN_NS`], packed with their ids.
fn recent_chunk_rows(samples: impl Iterator<Item = Sample>) -> Vec<ChunkRow> {
    let mut per_track: std::collections::BTreeMap<u64, Vec<Sample>> =
        std::collections::BTreeMap::new();
    for s in samples {
        per_track.entry(s.track_id).or_default().push(s);
    }
    let mut per_bucket: std::collections::BTreeMap<i64, Vec<Sample>> =
        std::collections::BTreeMap::new();
    for (id, mut v) in per_track {
        crate::chunk::sort_newest_per_stamp(&mut v);
        per_bucket.entry(recent_bucket(id)).or_default().extend(v);
    }
    let mut rows = Vec::with_capacity(per_bucket.len());
    for (bucket, mut v) in per_bucket {
        v.sort_by_key(|s| s.stamp_unix_ns); // stable: one track's order stays
        for run in crate::chunk::span_runs(&v) {
            rows.push((
                bucket,
                run[0].stamp_unix_ns,
                run[run.len() - 1].stamp_unix_ns,
                run.len() as i64,
                crate::chunk::encode_tagged(run),
            ));
        }
    }
    rows
}

/// The two tables that hold chunks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Tier {
    /// `recent_chunks`: appended by every commit.
    Recent,
    /// `track_chunks`: clustered by track, written by compaction.
    Compacted,
}

/// Samples as chunk rows: per track, sorted by stamp (a stamp given twice:
/// the later one), in runs that fit [`crate::chunk::runs`].
fn sample_chunk_rows(samples: impl Iterator<Item = Sample>) -> Vec<ChunkRow> {
    let mut per_track: std::collections::BTreeMap<u64, Vec<Sample>> =
        std::collections::BTreeMap::new();
    for s in samples {
        per_track.entry(s.track_id).or_default().push(s);
    }
    let mut rows: Vec<ChunkRow> = Vec::with_capacity(per_track.len());
    for (id, mut v) in per_track {
        crate::chunk::sort_newest_per_stamp(&mut v);
        for run in crate::chunk::runs(&v) {
            rows.push((
                id as i64,
                run[0].stamp_unix_ns,
                run[run.len() - 1].stamp_unix_ns,
                run.len() as i64,
                crate::chunk::encode(run),
            ));
        }
    }
    rows
}

async fn insert_chunk_rows(
    tx: &mut sqlx::SqliteConnection,
    tier: Tier,
    rows: &[ChunkRow],
) -> Result<(), sqlx::Error> {
    for chunk in insert_chunks(rows) {
        let mut q = QueryBuilder::<Sqlite>::new(match tier {
            Tier::Recent => {
                "INSERT INTO recent_chunks (bucket, first_unix_ns, last_unix_ns, samples, data) "
            }
            Tier::Compacted => {
                "INSERT OR REPLACE INTO track_chunks (track_id, first_unix_ns, last_unix_ns, samples, data) "
            }
        });
        q.push_values(chunk, |mut b, (id, first, last, n, data)| {
            b.push_bind(*id)
                .push_bind(*first)
                .push_bind(*last)
                .push_bind(*n)
                .push_bind(data.as_slice());
        });
        q.build().execute(&mut *tx).await?;
    }
    Ok(())
}

/// Moves every `recent_chunks` row into `track_chunks` in one transaction.
/// Per track, its recent samples in write order become chunks of up to
/// [`crate::chunk::MAX_SAMPLES`]; compacted chunks they overlap in time (a
/// stamp written again, e.g. after the wall clock stepped back) are merged
/// in as the older writes, so a track's compacted chunks never overlap and a
/// replaced key never loses a sample. A recent row this build cannot decode
/// stays where it is. One bucket at a time: the buffers held are 1/64 of the
/// recent tier (about 1 MB of chunks at 1920 tracks and 30 s, three times
/// that with their decoded and re-encoded copies).
pub(super) async fn compact(pool: &SqlitePool) -> Result<(), sqlx::Error> {
    let mut tx = pool.begin().await?;
    let (newest,): (Option<i64>,) = sqlx::query_as("SELECT MAX(rowid) FROM recent_chunks")
        .fetch_one(&mut *tx)
        .await?;
    let Some(newest) = newest else {
        return Ok(());
    };
    let mut kept: Vec<i64> = Vec::new();
    for bucket in 0..RECENT_BUCKETS as i64 {
        let recent: Vec<(i64, Vec<u8>)> = sqlx::query_as(
            "SELECT rowid, data FROM recent_chunks \
             WHERE bucket = ? AND rowid <= ? ORDER BY rowid",
        )
        .bind(bucket)
        .bind(newest)
        .fetch_all(&mut *tx)
        .await?;
        // per track: (compacted samples it overlaps, recent samples)
        let mut per_track: std::collections::BTreeMap<u64, (Vec<Sample>, Vec<Sample>)> =
            std::collections::BTreeMap::new();
        let mut samples = Vec::new();
        for (rowid, data) in recent {
            samples.clear();
            if let Err(e) = crate::chunk::decode_tagged_into(&data, None, &mut samples) {
                tracing::warn!("recent chunk {rowid} is kept where it is: {e}");
                kept.push(rowid);
                continue;
            }
            for s in &samples {
                per_track.entry(s.track_id).or_default().1.push(*s);
            }
        }
        let windows: Vec<(i64, i64, i64)> = per_track
            .iter()
            .filter_map(|(&id, (_, new))| {
                let a = new.iter().map(|s| s.stamp_unix_ns).min()?;
                let b = new.iter().map(|s| s.stamp_unix_ns).max()?;
                Some((id as i64, a, b))
            })
            .collect();
        let mut overlapped: Vec<(i64, i64)> = Vec::new();
        for part in insert_chunks(&windows) {
            let mut q = QueryBuilder::<Sqlite>::new("WITH w(id, a, b) AS (");
            q.push_values(part, |mut b, &(id, lo, hi)| {
                b.push_bind(id).push_bind(lo).push_bind(hi);
            });
            q.push(format!(
                ") SELECT c.track_id, c.first_unix_ns, c.data FROM w JOIN track_chunks c \
                 ON c.track_id = w.id AND c.first_unix_ns BETWEEN w.a - {} AND w.b \
                 AND c.last_unix_ns >= w.a ORDER BY c.track_id, c.first_unix_ns",
                crate::chunk::MAX_SPAN_NS
            ));
            let old: Vec<(i64, i64, Vec<u8>)> = q.build_query_as().fetch_all(&mut *tx).await?;
            for (id, first, data) in old {
                let entry = per_track.entry(id as u64).or_default();
                // unreadable: left alone (its key is not reused unless a
                // stamp equals its first)
                if crate::chunk::decode_into(id as u64, &data, &mut entry.0).is_ok() {
                    overlapped.push((id, first));
                }
            }
        }
        for &(id, first) in &overlapped {
            sqlx::query("DELETE FROM track_chunks WHERE track_id = ? AND first_unix_ns = ?")
                .bind(id)
                .bind(first)
                .execute(&mut *tx)
                .await?;
        }
        // sample_chunk_rows keeps the later of two writes of a stamp: the
        // compacted samples go first, then the recent ones in write order.
        let rows = sample_chunk_rows(
            per_track
                .into_values()
                .flat_map(|(old, new)| old.into_iter().chain(new)),
        );
        insert_chunk_rows(&mut tx, Tier::Compacted, &rows).await?;
    }
    if kept.is_empty() {
        sqlx::query("DELETE FROM recent_chunks WHERE rowid <= ?")
            .bind(newest)
            .execute(&mut *tx)
            .await?;
    } else {
        sqlx::query(
            "DELETE FROM recent_chunks WHERE rowid <= ? \
             AND rowid NOT IN (SELECT value FROM json_each(?))",
        )
        .bind(newest)
        .bind(serde_json::to_string(&kept).unwrap_or_default())
        .execute(&mut *tx)
        .await?;
    }
    tx.commit().await
}

/// Revision 1 stored a row per sample in `track_samples`; those rows become
/// chunks, and the table goes (one transaction, once).
pub(super) async fn convert_revision_1_samples(pool: &SqlitePool) -> Result<(), sqlx::Error> {
    let mut tx = pool.begin().await?;
    let (exists,): (i64,) = sqlx::query_as(
        "SELECT COUNT(*) FROM sqlite_master WHERE type = 'table' AND name = 'track_samples'",
    )
    .fetch_one(&mut *tx)
    .await?;
    if exists == 0 {
        return Ok(());
    }
    type Row = (i64, i64, i64, f64, f64, f64, f64, f64, f64, f64, f64);
    let mut after = (i64::MIN, i64::MIN);
    let mut converted = 0_u64;
    loop {
        // In primary-key order, a page at a time.
        let rows: Vec<Row> = sqlx::query_as(
            "SELECT track_id, stamp_unix_ns, object_class, x_m, y_m, yaw_rad, speed_mps, \
             yaw_rate_radps, var_x_m2, var_y_m2, existence_probability FROM track_samples \
             WHERE (track_id, stamp_unix_ns) > (?, ?) ORDER BY track_id, stamp_unix_ns LIMIT 50000",
        )
        .bind(after.0)
        .bind(after.1)
        .fetch_all(&mut *tx)
        .await?;
        let Some(last) = rows.last() else { break };
        after = (last.0, last.1);
        converted += rows.len() as u64;
        // A track cut by the page limit continues in a chunk of its own.
        let chunks = sample_chunk_rows(rows.into_iter().map(
            |(id, t, c, x, y, yaw, v, w, vx, vy, e)| Sample {
                track_id: id as u64,
                stamp_unix_ns: t,
                first_seen_unix_ns: 0,
                object_class: c as i32,
                state: [x, y, yaw, v, w],
                var_x_m2: vx,
                var_y_m2: vy,
                existence_probability: e,
            },
        ));
        insert_chunk_rows(&mut tx, Tier::Compacted, &chunks).await?;
    }
    sqlx::query("DROP TABLE track_samples")
        .execute(&mut *tx)
        .await?;
    tx.commit().await?;
    if converted > 0 {
        tracing::info!("converted {converted} revision-1 track samples to chunks");
    }
    Ok(())
}

/// Merges occupancy rows into their minutes, rewriting each touched minute's
/// samples and rollup whole, in a few multi-row statements.
async fn write_occupancy(
    tx: &mut sqlx::Transaction<'_, Sqlite>,
    occupancy: &[OccupancyRow],
) -> Result<(), sqlx::Error> {
    let mut minutes: std::collections::BTreeMap<(&str, i64), Vec<OccupancySample>> =
        std::collections::BTreeMap::new();
    for r in occupancy {
        minutes
            .entry((r.zone_id.as_str(), minute::minute_of(r.stamp_unix_ns)))
            .or_default()
            .push((r.stamp_unix_ns, r.counts));
    }
    let mut rows: Vec<(&str, i64, Rollup, Vec<u8>)> = Vec::with_capacity(minutes.len());
    let mut stored: Vec<OccupancySample> = Vec::new();
    for ((zone, start), new) in minutes {
        // (one row per zone and minute a commit touches: a few a second)
        let row: Option<(Vec<u8>,)> = sqlx::query_as(
            "SELECT data FROM occupancy_samples WHERE zone_id = ? AND minute_unix_ns = ?",
        )
        .bind(zone)
        .bind(start)
        .fetch_optional(&mut **tx)
        .await?;
        stored.clear();
        if let Some((data,)) = row
            && let Err(e) = minute::decode_into(&data, &mut stored)
        {
            // Unreadable either way; the new samples are not lost with it.
            tracing::error!(
                "stored occupancy of zone `{zone}` at minute {start} ns: {e}; the row is rewritten from the new samples"
            );
        }
        let merged = minute::merge(&stored, new);
        if merged.len() == stored.len() {
            continue; // every stamp was stored already
        }
        rows.push((zone, start, Rollup::of(&merged), minute::encode(&merged)));
    }
    for chunk in insert_chunks(&rows) {
        let mut q = QueryBuilder::<Sqlite>::new(
            "INSERT INTO occupancy_1m (zone_id, minute_unix_ns, samples, \
             unknown_min, unknown_sum, unknown_max, person_min, person_sum, person_max, \
             bed_min, bed_sum, bed_max, robot_min, robot_sum, robot_max, \
             total_min, total_sum, total_max) ",
        );
        q.push_values(chunk, |mut b, (zone, start, r, _)| {
            b.push_bind(*zone).push_bind(*start).push_bind(r.samples);
            for s in r.stats {
                b.push_bind(s[0]).push_bind(s[1]).push_bind(s[2]);
            }
        });
        q.push(" ON CONFLICT(zone_id, minute_unix_ns) DO UPDATE SET samples = excluded.samples");
        for c in ["unknown", "person", "bed", "robot", "total"] {
            q.push(format!(
                ", {c}_min = excluded.{c}_min, {c}_sum = excluded.{c}_sum, {c}_max = excluded.{c}_max"
            ));
        }
        q.build().execute(&mut **tx).await?;
        let mut q = QueryBuilder::<Sqlite>::new(
            "INSERT INTO occupancy_samples (zone_id, minute_unix_ns, data) ",
        );
        q.push_values(chunk, |mut b, (zone, start, _, data)| {
            b.push_bind(*zone)
                .push_bind(*start)
                .push_bind(data.as_slice());
        });
        q.push(" ON CONFLICT(zone_id, minute_unix_ns) DO UPDATE SET data = excluded.data");
        q.build().execute(&mut **tx).await?;
    }
    Ok(())
}

async fn prune_before(pool: &SqlitePool, before_ns: i64) -> Result<(), sqlx::Error> {
    // Through the primary keys: per old track, per known zone.
    let mut tx = pool.begin().await?;
    // (Chunks are deleted whole, once their last sample is old.)
    sqlx::query(
        "DELETE FROM track_chunks WHERE track_id IN \
         (SELECT id FROM tracks WHERE first_seen_unix_ns < ?1) AND first_unix_ns < ?1 \
         AND last_unix_ns < ?1",
    )
    .bind(before_ns)
    .execute(&mut *tx)
    .await?;
    // (recent rows are normally younger than the last compaction)
    sqlx::query("DELETE FROM recent_chunks WHERE last_unix_ns < ?")
        .bind(before_ns)
        .execute(&mut *tx)
        .await?;
    // A row's last stamp may lag (TRACK_ROW_STALE_NS): a track goes with its
    // last chunk.
    sqlx::query(
        "DELETE FROM tracks WHERE last_seen_unix_ns < ? \
         AND NOT EXISTS (SELECT 1 FROM track_chunks WHERE track_id = tracks.id)",
    )
    .bind(before_ns)
    .execute(&mut *tx)
    .await?;
    // A minute goes once its last instant is old; the samples through their
    // primary key (a scan would read every blob), the small rollups after.
    let minute_before = before_ns.saturating_sub(MINUTE_NS);
    sqlx::query(
        "DELETE FROM occupancy_samples WHERE zone_id IN (SELECT DISTINCT zone_id FROM occupancy_1m) \
         AND minute_unix_ns <= ?",
    )
    .bind(minute_before)
    .execute(&mut *tx)
    .await?;
    sqlx::query("DELETE FROM occupancy_1m WHERE minute_unix_ns <= ?")
        .bind(minute_before)
        .execute(&mut *tx)
        .await?;
    tx.commit().await
}
