//! SQLite storage: one writer task that batches inserts into transactions,
//! a read pool for queries, migrations from `migrations/` applied at open,
//! WAL journaling and a retention sweep.

use std::borrow::Cow;
use std::path::{Path, PathBuf};
use std::pin::Pin;
use std::time::Duration;

use sqlx::migrate::{Migration, MigrationSource, MigrationType, Migrator};
use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteSynchronous};
use sqlx::{QueryBuilder, Sqlite, SqlitePool};
use tokio::sync::{mpsc, oneshot};

use crate::occupancy::ClassCounts;
use crate::occupancy_minute::{self as minute, MINUTE_NS, MinuteError, OccupancySample, Rollup};

/// The migrations, embedded so that the binary needs no files beside it.
const MIGRATIONS: &[(i64, &str, &str)] = &[
    (1, "init", include_str!("../../migrations/0001_init.sql")),
    (
        2,
        "track chunks",
        include_str!("../../migrations/0002_track_chunks.sql"),
    ),
    (
        3,
        "recent chunks",
        include_str!("../../migrations/0003_recent_chunks.sql"),
    ),
    (
        4,
        "occupancy minutes",
        include_str!("../../migrations/0004_occupancy_minutes.sql"),
    ),
];

/// The migrations above (tests take the first few, to make an old database).
#[derive(Debug)]
struct Embedded(&'static [(i64, &'static str, &'static str)]);

impl MigrationSource<'static> for Embedded {
    fn resolve(
        self,
    ) -> Pin<
        Box<
            dyn std::future::Future<Output = Result<Vec<Migration>, sqlx::error::BoxDynError>>
                + Send,
        >,
    > {
        Box::pin(async move {
            Ok(self
                .0
                .iter()
                .map(|(v, d, sql)| {
                    Migration::new(
                        *v,
                        Cow::Borrowed(*d),
                        MigrationType::Simple,
                        Cow::Borrowed(*sql),
                        false,
                    )
                })
                .collect())
        })
    }
}

/// Why storage failed.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error("creating {path}: {source}")]
    CreateDir {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("database {path}: {source}")]
    Open { path: PathBuf, source: sqlx::Error },
    #[error("migrating {path}: {source}")]
    Migrate {
        path: PathBuf,
        source: sqlx::migrate::MigrateError,
    },
    #[error("database: {0}")]
    Sql(#[from] sqlx::Error),
    #[error("the storage writer has stopped")]
    WriterGone,
    #[error("stored samples of track {track_id}: {source}")]
    Chunk {
        track_id: u64,
        source: crate::chunk::ChunkError,
    },
    #[error("stored occupancy of zone `{zone_id}`: {source}")]
    Occupancy {
        zone_id: String,
        source: MinuteError,
    },
}

/// One stored state of one track.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    pub track_id: u64,
    pub stamp_unix_ns: i64,
    pub first_seen_unix_ns: i64,
    /// The contract's `ObjectClass` number.
    pub object_class: i32,
    pub state: [f64; 5],
    pub var_x_m2: f64,
    pub var_y_m2: f64,
    pub existence_probability: f64,
}

/// One zone's counts at one instant.
#[derive(Debug, Clone, PartialEq)]
pub struct OccupancyRow {
    pub zone_id: String,
    pub stamp_unix_ns: i64,
    pub counts: ClassCounts,
}

/// A zone as stored.
#[derive(Debug, Clone, PartialEq)]
pub struct ZoneRow {
    pub id: String,
    pub name: String,
    pub level_name: String,
    pub polygon: Vec<[f64; 2]>,
    pub capacity: u32,
}

#[derive(Debug)]
enum WriteMsg {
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
    tx: mpsc::Sender<WriteMsg>,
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

/// How the store is opened.
#[derive(Debug, Clone)]
pub struct StoreOptions {
    /// Rows older than this are deleted at open and every hour.
    pub retention: Duration,
    /// Cap on the database (SQLite's `max_page_count`): past it, writes fail
    /// with "database or disk is full", exactly as on a full disk. None: the
    /// disk is the limit.
    pub max_bytes: Option<u64>,
    /// The writer commits at most once per this interval (group commit),
    /// with everything that arrived meanwhile; a flush or close commits at
    /// once. Zero: commit as soon as the writer is free.
    pub commit_interval: Duration,
    /// Every this long, the writer moves the newest samples
    /// (`recent_chunks`, appended per commit) into `track_chunks`, one
    /// longer chunk per track; also at open and close. Zero: after every
    /// commit.
    pub compact_interval: Duration,
}

impl Default for StoreOptions {
    fn default() -> Self {
        Self {
            retention: Duration::from_secs_f64(RETENTION_DAYS * 86_400.0),
            max_bytes: None,
            commit_interval: Duration::from_secs_f64(COMMIT_INTERVAL_S),
            compact_interval: Duration::from_secs_f64(COMPACT_INTERVAL_S),
        }
    }
}

/// Default of [`StoreOptions::commit_interval`] and of
/// `storage.commit_interval_s`, in seconds.
///
/// A commit costs by its rows and pages more than by its samples, so the
/// writer groups fusion cycles; a `kill -9` loses at most this much history.
pub const COMMIT_INTERVAL_S: f64 = 1.0;
/// The longest commit interval accepted (config and `bench load`), seconds.
pub const MAX_COMMIT_INTERVAL_S: f64 = 60.0;
/// Default of [`StoreOptions::compact_interval`] and of
/// `storage.compact_interval_s`, in seconds: `track_chunks` rows then hold
/// 300 samples at 10 Hz, and the move rewrites one page per live track
/// (plus the samples) twice a minute instead of every commit.
pub const COMPACT_INTERVAL_S: f64 = 30.0;
/// The longest compaction interval accepted, seconds.
pub const MAX_COMPACT_INTERVAL_S: f64 = 3600.0;
/// Default of [`StoreOptions::retention`] and of `storage.retention_days`.
pub const RETENTION_DAYS: f64 = 7.0;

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

/// The database: a writer task and a read pool.
#[derive(Debug)]
pub struct Store {
    pub path: PathBuf,
    read: SqlitePool,
    writer: StoreWriter,
}

fn options(path: &Path) -> SqliteConnectOptions {
    SqliteConnectOptions::new()
        .filename(path)
        .create_if_missing(true)
        .journal_mode(SqliteJournalMode::Wal)
        .synchronous(SqliteSynchronous::Normal)
        .busy_timeout(Duration::from_secs(5))
}

impl Store {
    /// Opens (creating the folder and file if missing) and migrates the
    /// database, then starts the writer. Rows older than `retention` are
    /// deleted at start and every hour.
    ///
    /// # Errors
    /// When the folder, the file or a migration fails.
    pub async fn open(path: &Path, retention: Duration) -> Result<Self, StoreError> {
        Self::open_with(
            path,
            &StoreOptions {
                retention,
                ..StoreOptions::default()
            },
        )
        .await
    }

    /// [`Store::open`] with every option.
    ///
    /// # Errors
    /// As [`Store::open`].
    pub async fn open_with(path: &Path, o: &StoreOptions) -> Result<Self, StoreError> {
        let (retention, max_bytes) = (o.retention, o.max_bytes);
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|source| StoreError::CreateDir {
                path: dir.to_path_buf(),
                source,
            })?;
        }
        let open_err = |source| StoreError::Open {
            path: path.to_path_buf(),
            source,
        };
        let mut write_options = options(path);
        if let Some(bytes) = max_bytes {
            // pages of SQLite's default size (4 KiB), at least one
            write_options =
                write_options.pragma("max_page_count", (bytes / 4096).max(1).to_string());
        }
        let write = SqlitePoolOptions::new()
            .max_connections(1)
            .connect_with(write_options)
            .await
            .map_err(open_err)?;
        Migrator::new(Embedded(MIGRATIONS))
            .await
            .map_err(|source| StoreError::Migrate {
                path: path.to_path_buf(),
                source,
            })?
            .run(&write)
            .await
            .map_err(|source| StoreError::Migrate {
                path: path.to_path_buf(),
                source,
            })?;
        convert_revision_1_samples(&write).await?;
        // What a killed server left in the recent tier goes where it belongs
        // (not fatal: on a full disk the server still serves the world).
        if let Err(e) = compact(&write).await {
            tracing::error!("storage compaction at open failed, retried later: {e}");
        }
        let read = SqlitePoolOptions::new()
            .max_connections(4)
            .connect_with(options(path).read_only(true))
            .await
            .map_err(open_err)?;
        let (tx, rx) = mpsc::channel(WRITE_QUEUE);
        let health = std::sync::Arc::new(WriteHealth::default());
        // Detached: `close` waits for it through its Close message.
        tokio::spawn(writer_task(
            write,
            rx,
            WriterTiming {
                retention,
                commit_interval: o.commit_interval,
                compact_interval: o.compact_interval,
            },
            health.clone(),
        ));
        Ok(Self {
            path: path.to_path_buf(),
            read,
            writer: StoreWriter {
                tx,
                dropped: std::sync::Arc::default(),
                health,
            },
        })
    }

    #[must_use]
    pub fn writer(&self) -> StoreWriter {
        self.writer.clone()
    }

    /// Commits what is queued, stops the writer and closes the database.
    /// Later writes are dropped (and counted).
    ///
    /// The readers close first: the connection that closes last checkpoints
    /// the write-ahead log into the database file and removes it, and only
    /// the writer's can (a read-only connection leaves the log behind). So a
    /// stopped server's history is all in `corridor.db`, and a copy of that
    /// one file is a whole backup.
    pub async fn close(&self) {
        close_pool(&self.read).await;
        let (tx, rx) = oneshot::channel();
        if self.writer.tx.send(WriteMsg::Close(tx)).await.is_ok() {
            let _ = rx.await;
        }
    }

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

    /// Stores the configured zones (replacing rows of the same id).
    ///
    /// # Errors
    /// On a database error.
    pub async fn put_zones(&self, zones: &[ZoneRow]) -> Result<(), StoreError> {
        // Zones are written once at start, through their own connection.
        let pool = SqlitePoolOptions::new()
            .max_connections(1)
            .connect_with(options(&self.path))
            .await?;
        let mut tx = pool.begin().await?;
        for z in zones {
            let polygon = format!(
                "[{}]",
                z.polygon
                    .iter()
                    .map(|p| format!("[{},{}]", p[0], p[1]))
                    .collect::<Vec<_>>()
                    .join(",")
            );
            sqlx::query(
                "INSERT INTO zones (id, name, level_name, polygon_json, capacity) VALUES (?, ?, ?, ?, ?) \
                 ON CONFLICT(id) DO UPDATE SET name = excluded.name, level_name = excluded.level_name, \
                 polygon_json = excluded.polygon_json, capacity = excluded.capacity",
            )
            .bind(&z.id)
            .bind(&z.name)
            .bind(&z.level_name)
            .bind(polygon)
            .bind(i64::from(z.capacity))
            .execute(&mut *tx)
            .await?;
        }
        tx.commit().await?;
        close_pool(&pool).await;
        Ok(())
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

/// Rows per multi-row INSERT, largest first (SQLite allows 32766 bound
/// values: 512 rows of 18 columns is 9216). Only these sizes are used, so
/// each connection caches at most four prepared statements per table; with
/// any size, every distinct count would be prepared and cached anew (sqlx
/// keeps 100 per connection, up to hundreds of kB each) and memory would
/// creep up for as long as the server runs.
const INSERT_SIZES: [usize; 4] = [512, 64, 8, 1];

/// `items` in consecutive chunks whose lengths are all in [`INSERT_SIZES`].
fn insert_chunks<T>(items: &[T]) -> impl Iterator<Item = &[T]> {
    let mut rest = items;
    std::iter::from_fn(move || {
        let size = INSERT_SIZES.into_iter().find(|&n| n <= rest.len())?;
        let (chunk, tail) = rest.split_at(size);
        rest = tail;
        Some(chunk)
    })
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

/// How long [`close_pool`] waits for connections still on their way back.
const CLOSE_WAIT: Duration = Duration::from_secs(2);

/// Closes a pool and every connection in it.
///
/// sqlx 0.8's `Pool::close` can return with a connection still open
/// (launchbadge/sqlx#3217; its fix, #3952, is in no 0.8 release): a dropped
/// connection goes back to the pool through a spawned task, and one that
/// reaches the idle queue after `close` emptied it stays open as long as the
/// pool does. An open reader keeps SQLite from checkpointing and removing the
/// write-ahead log when the writer closes. So: wait until no connection is
/// out (nothing new is asked of a pool being closed), close, and wait until
/// none is left.
async fn close_pool(pool: &SqlitePool) {
    let until = tokio::time::Instant::now() + CLOSE_WAIT;
    let settle = |done: fn(&SqlitePool) -> bool| async move {
        while !done(pool) && tokio::time::Instant::now() < until {
            tokio::time::sleep(Duration::from_millis(1)).await;
        }
    };
    settle(|p| p.size() as usize <= p.num_idle()).await;
    pool.close().await;
    settle(|p| p.size() == 0).await;
    if pool.size() > 0 {
        tracing::warn!(
            "{} storage connection(s) still open {CLOSE_WAIT:?} after closing",
            pool.size()
        );
    }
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

fn recent_bucket(track_id: u64) -> i64 {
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
async fn compact(pool: &SqlitePool) -> Result<(), sqlx::Error> {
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
async fn convert_revision_1_samples(pool: &SqlitePool) -> Result<(), sqlx::Error> {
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

#[cfg(test)]
#[allow(clippy::float_cmp)] // values that round-trip exactly
mod tests {
    use super::*;

    fn sample(id: u64, t: i64) -> Sample {
        Sample {
            track_id: id,
            stamp_unix_ns: t,
            first_seen_unix_ns: 1_000,
            object_class: 2,
            state: [t as f64 * 1e-9, 1.0, 0.0, 1.0, 0.0],
            var_x_m2: 0.01,
            var_y_m2: 0.02,
            existence_probability: 0.9,
        }
    }

    #[tokio::test]
    async fn samples_and_occupancy_round_trip_through_a_real_file_and_survive_reopening() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("nested/corridor.db");
        // Stamps here are near 1970: a retention that keeps them.
        let century = Duration::from_secs(100 * 365 * 86_400);
        let store = Store::open(&path, century).await.unwrap();
        let w = store.writer();
        w.samples(
            "ground",
            (0..5).map(|k| sample(7, 1_000 + k * 100)).collect(),
        );
        w.samples("ground", vec![sample(8, 1_200)]);
        let occ = |t: i64, person: u32| OccupancyRow {
            zone_id: "hall".into(),
            stamp_unix_ns: t,
            counts: ClassCounts([0, person, 1, 0]),
        };
        w.occupancy((0..10).map(|k| occ(k * 10, k as u32)).collect());
        w.node("node-a", "ground", "", 5, 42);
        w.flush().await.unwrap();
        assert_eq!(store.counts().await.unwrap(), (2, 6, 10));
        assert_eq!(store.max_track_id().await.unwrap(), 8);
        let s = store.samples(7, 1_100, 1_300).await.unwrap();
        assert_eq!(
            s.iter().map(|s| s.stamp_unix_ns).collect::<Vec<_>>(),
            [1_100, 1_200, 1_300]
        );
        assert_eq!(s[0].var_y_m2, 0.02);
        assert_eq!(
            store.track(7).await.unwrap().unwrap(),
            (2, "ground".into(), 1_000, 1_400)
        );
        let b = store.occupancy_buckets("hall", 0, 100, 50).await.unwrap();
        assert_eq!(b.len(), 2);
        assert_eq!(b[0].samples, 5);
        assert_eq!(b[0].per_class[1], (0, 2.0, 4));
        assert_eq!(b[1].total, (6, 8.0, 10));
        assert_eq!(
            store
                .occupancy_at("hall", 55)
                .await
                .unwrap()
                .unwrap()
                .stamp_unix_ns,
            50
        );
        // Whole-minute queries read the rollups; they agree with the samples.
        let base = 600 * MINUTE_NS;
        let rows: Vec<OccupancyRow> = (0..300)
            .map(|k| OccupancyRow {
                zone_id: "hall".into(),
                stamp_unix_ns: base + k * 1_000_000_000 + 500_000_000,
                counts: ClassCounts([0, (k % 7) as u32, (k % 3) as u32, 1]),
            })
            .collect();
        // in two writes, as the server sends them
        w.occupancy(rows[..130].to_vec());
        w.occupancy(rows[130..].to_vec());
        w.flush().await.unwrap();
        let rolled = store
            .occupancy_buckets("hall", base, base + 5 * MINUTE_NS, 2 * MINUTE_NS)
            .await
            .unwrap();
        let raw = store
            .occupancy_buckets("hall", base + 1, base + 5 * MINUTE_NS + 1, 2 * MINUTE_NS)
            .await
            .unwrap();
        assert_eq!((rolled.len(), raw.len()), (3, 3));
        // (the same buckets, each starting 1 ns later)
        let shifted: Vec<OccupancyBucket> = raw
            .iter()
            .map(|b| OccupancyBucket {
                start_unix_ns: b.start_unix_ns - 1,
                ..b.clone()
            })
            .collect();
        assert_same_buckets(&rolled, &shifted);
        store.close().await;
        // Closed, the history is all in the one file: no write-ahead log is
        // left, and a copy of the file alone holds every row.
        let wal = path.with_extension("db-wal");
        assert!(!wal.exists(), "{} left after close", wal.display());
        let copy = dir.path().join("backup/corridor.db");
        std::fs::create_dir_all(copy.parent().unwrap()).unwrap();
        std::fs::copy(&path, &copy).unwrap();
        let backup = Store::open(&copy, century).await.unwrap();
        assert_eq!(backup.counts().await.unwrap(), (2, 6, 310));
        backup.close().await;

        let again = Store::open(&path, century).await.unwrap();
        assert_eq!(again.counts().await.unwrap(), (2, 6, 310));
        assert_eq!(again.node_sequences().await.unwrap()["node-a"], 42);
        again.close().await;
    }

    #[test]
    fn inserts_use_a_few_fixed_sizes_and_cover_every_row() {
        for n in [0_usize, 1, 7, 8, 9, 511, 512, 513, 1920, 5000] {
            let items: Vec<usize> = (0..n).collect();
            let chunks: Vec<&[usize]> = insert_chunks(&items).collect();
            assert!(chunks.iter().all(|c| INSERT_SIZES.contains(&c.len())));
            assert_eq!(chunks.concat(), items, "{n}");
        }
    }

    async fn chunk_rows(path: &Path) -> i64 {
        let pool = SqlitePool::connect_with(options(path).read_only(true))
            .await
            .unwrap();
        let (recent, compacted) = tier_rows(&pool).await;
        pool.close().await;
        recent + compacted
    }

    /// Rows of (recent, compacted) chunks.
    async fn tier_rows(pool: &SqlitePool) -> (i64, i64) {
        sqlx::query_as(
            "SELECT (SELECT COUNT(*) FROM recent_chunks), (SELECT COUNT(*) FROM track_chunks)",
        )
        .fetch_one(pool)
        .await
        .unwrap()
    }

    #[tokio::test]
    async fn compaction_moves_recent_chunks_into_one_per_track_and_merges_rewritten_stamps() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("corridor.db");
        let century = Duration::from_secs(100 * 365 * 86_400);
        let opts = StoreOptions {
            retention: century,
            max_bytes: None,
            commit_interval: Duration::ZERO,
            compact_interval: Duration::from_secs(3600),
        };
        let store = Store::open_with(&path, &opts).await.unwrap();
        let w = store.writer();
        let ms = 1_000_000;
        // 20 commits of 10 cycles, two tracks.
        for c in 0..20 {
            let cycle = |k: i64| 1_000 * ms + (c * 10 + k) * 100 * ms;
            w.samples(
                "ground",
                (0..10)
                    .flat_map(|k| [sample(7, cycle(k)), sample(8, cycle(k))])
                    .collect(),
            );
            w.flush().await.unwrap();
        }
        assert_eq!(tier_rows(&store.read).await, (40, 0), "appended per commit");
        let before = store.samples(7, 0, i64::MAX).await.unwrap();
        assert_eq!(before.len(), 200);
        store.close().await;
        // Closing compacts: 200 samples of a track in one chunk each.
        let store = Store::open_with(&path, &opts).await.unwrap();
        assert_eq!(tier_rows(&store.read).await, (0, 2));
        assert_eq!(store.samples(7, 0, i64::MAX).await.unwrap(), before);
        assert_eq!(store.counts().await.unwrap().1, 400);
        // The wall clock steps back: stamps inside the compacted chunk are
        // written again (newer values), with new ones around them.
        let w = store.writer();
        let mut again: Vec<Sample> = (195..205)
            .map(|k| sample(7, 1_000 * ms + k * 100 * ms))
            .collect();
        for s in &mut again {
            s.state[1] = 9.0;
        }
        w.samples("ground", again);
        w.flush().await.unwrap();
        // Read before compaction: the recent write wins.
        let mid = store.samples(7, 0, i64::MAX).await.unwrap();
        assert_eq!(mid.len(), 205);
        assert_eq!(mid.iter().filter(|s| s.state[1] == 9.0).count(), 10);
        store.close().await;
        // A killed server's recent rows: written here by hand after close.
        let raw = SqlitePool::connect_with(options(&path)).await.unwrap();
        let late: Vec<Sample> = (300..310)
            .map(|k| sample(8, 1_000 * ms + k * 100 * ms))
            .collect();
        sqlx::query(
            "INSERT INTO recent_chunks (bucket, first_unix_ns, last_unix_ns, samples, data) \
             VALUES (8, ?, ?, 10, ?)",
        )
        .bind(late[0].stamp_unix_ns)
        .bind(late[9].stamp_unix_ns)
        .bind(crate::chunk::encode_tagged(&late))
        .execute(&raw)
        .await
        .unwrap();
        // ... and one this build cannot read (another format)
        sqlx::query(
            "INSERT INTO recent_chunks (bucket, first_unix_ns, last_unix_ns, samples, data) \
             VALUES (3, 0, 0, 1, x'0900')",
        )
        .execute(&raw)
        .await
        .unwrap();
        raw.close().await;
        // Opening compacts them; the unreadable row stays as it is.
        let store = Store::open_with(&path, &opts).await.unwrap();
        let (data,): (Vec<u8>,) = sqlx::query_as("SELECT data FROM recent_chunks")
            .fetch_one(&store.read)
            .await
            .unwrap();
        assert_eq!(data, vec![9, 0]);
        let after = store.samples(7, 0, i64::MAX).await.unwrap();
        assert_eq!(after, mid, "compaction changed no sample");
        assert_eq!(store.samples(8, 0, i64::MAX).await.unwrap().len(), 210);
        // A track's compacted chunks do not overlap in time.
        let spans: Vec<(i64, i64, i64)> = sqlx::query_as(
            "SELECT track_id, first_unix_ns, last_unix_ns FROM track_chunks \
             ORDER BY track_id, first_unix_ns",
        )
        .fetch_all(&store.read)
        .await
        .unwrap();
        for p in spans.windows(2) {
            assert!(p[0].0 != p[1].0 || p[0].2 < p[1].1, "{spans:?}");
        }
        assert_eq!(store.counts().await.unwrap().1, 205 + 210 + 1);
        store.close().await;
    }

    /// A store at `path` that keeps everything, commits every `interval`
    /// and does not compact during a test.
    async fn open_committing_every(path: &Path, interval: Duration) -> Store {
        Store::open_with(
            path,
            &StoreOptions {
                retention: Duration::from_secs(100 * 365 * 86_400),
                max_bytes: None,
                commit_interval: interval,
                compact_interval: Duration::from_secs(3600),
            },
        )
        .await
        .unwrap()
    }

    #[tokio::test]
    async fn a_backlog_is_written_in_bounded_transactions_and_loses_nothing() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("corridor.db");
        let store = open_committing_every(&path, Duration::from_secs(5)).await;
        let w = store.writer();
        // 2.5 × MAX_SAMPLES_PER_COMMIT samples queued at once, inside one
        // commit interval, in cycles of 256 tracks (four per recent bucket),
        // two levels: the writer takes at most one cap's worth per
        // transaction, so three commits, 64 recent rows each.
        let tracks = 256_u64;
        let cycles = (MAX_SAMPLES_PER_COMMIT as u64 * 5 / 2).div_ceil(tracks);
        for k in 0..cycles {
            let level = if k % 2 == 0 { "ground" } else { "first" };
            w.samples(
                level,
                (0..tracks)
                    .map(|id| sample(id + 1, 1_000_000 + k as i64 * 100_000_000))
                    .collect(),
            );
        }
        w.flush().await.unwrap();
        assert_eq!(w.dropped(), 0);
        let (recent, _) = tier_rows(&store.read).await;
        assert_eq!(recent, 3 * RECENT_BUCKETS as i64, "three transactions");
        assert_eq!(store.counts().await.unwrap().0, tracks);
        assert_eq!(store.counts().await.unwrap().1, cycles * tracks);
        let one = store.samples(5, 0, i64::MAX).await.unwrap();
        assert_eq!(one.len() as u64, cycles);
        assert_eq!(store.track(6).await.unwrap().unwrap().1, "ground");
        store.close().await;
    }

    #[tokio::test]
    async fn a_commit_interval_packs_cycles_into_one_chunk_and_ranges_cut_through_chunks() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("corridor.db");
        let store = open_committing_every(&path, Duration::from_millis(400)).await;
        let w = store.writer();
        let ms = 1_000_000;
        // Three fusion cycles 100 ms apart, well inside one interval (the
        // writer's first commit waits a whole interval after the open).
        for k in 0..3 {
            w.samples("ground", vec![sample(7, 1_000 * ms + k * 100 * ms)]);
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        w.flush().await.unwrap();
        assert_eq!(chunk_rows(&path).await, 1, "one commit, one chunk");
        // 0.7 s later: the track's row is not rewritten (TRACK_ROW_STALE_NS),
        // its last stamp comes from the newest chunk.
        w.samples("ground", vec![sample(7, 1_900 * ms)]);
        w.flush().await.unwrap();
        assert_eq!(
            store.track(7).await.unwrap().unwrap(),
            (2, "ground".into(), 1_000, 1_900 * ms)
        );
        let (row_last,): (i64,) =
            sqlx::query_as("SELECT last_seen_unix_ns FROM tracks WHERE id = 7")
                .fetch_one(&store.read)
                .await
                .unwrap();
        assert_eq!(row_last, 1_200 * ms, "the row was not rewritten");
        // 70 s of 10 Hz in one go: more than one chunk's span.
        w.samples(
            "ground",
            (0..700)
                .map(|k| sample(7, 2_000 * ms + k * 100 * ms))
                .collect(),
        );
        // A stamp written again (a later commit) is one sample, the newer.
        let mut again = sample(7, 2_000 * ms + 650 * 100 * ms);
        again.state[1] = 5.0;
        w.flush().await.unwrap();
        w.samples("ground", vec![again]);
        w.flush().await.unwrap();
        assert!(chunk_rows(&path).await >= 3);
        assert_eq!(store.counts().await.unwrap().1, 3 + 1 + 700 + 1);
        // A range that starts inside the second chunk and ends before the last.
        let from = 2_000 * ms + 645 * 100 * ms;
        let got = store.samples(7, from, from + 9 * 100 * ms).await.unwrap();
        assert_eq!(
            got.iter().map(|s| s.stamp_unix_ns).collect::<Vec<_>>(),
            (645..655)
                .map(|k| 2_000 * ms + k * 100 * ms)
                .collect::<Vec<_>>()
        );
        assert_eq!(got.iter().filter(|s| s.state[1] == 5.0).count(), 1);
        // The whole history, across both writes.
        let all = store.samples(7, 0, i64::MAX).await.unwrap();
        assert_eq!(all.len(), 704);
        assert!(
            all.windows(2)
                .all(|p| p[0].stamp_unix_ns < p[1].stamp_unix_ns)
        );
        assert!(store.samples(7, 0, 999 * ms).await.unwrap().is_empty());
        store.close().await;
    }

    #[tokio::test]
    async fn samples_of_a_revision_1_database_are_converted_to_chunks() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("corridor.db");
        let century = Duration::from_secs(100 * 365 * 86_400);
        Store::open(&path, century).await.unwrap().close().await;
        // Put back revision 1's table with rows in it, as an old server left it.
        {
            let pool = SqlitePool::connect_with(options(&path)).await.unwrap();
            let create = include_str!("../../migrations/0001_init.sql");
            let start = create.find("CREATE TABLE track_samples").unwrap();
            let end = start + create[start..].find(';').unwrap();
            sqlx::query(&create[start..=end])
                .execute(&pool)
                .await
                .unwrap();
            for (id, t) in [(3_i64, 10_i64), (3, 20), (4, 15), (3, 30)] {
                sqlx::query(
                    "INSERT INTO track_samples VALUES (?, ?, 1, ?, 2.0, 0.5, 1.0, 0.1, 0.04, 0.05, 0.8)",
                )
                .bind(id)
                .bind(t)
                .bind(t as f64)
                .execute(&pool)
                .await
                .unwrap();
            }
            pool.close().await;
        }
        let store = Store::open(&path, century).await.unwrap();
        let s = store.samples(3, 0, 100).await.unwrap();
        assert_eq!(
            s.iter()
                .map(|s| (s.stamp_unix_ns, s.state[0]))
                .collect::<Vec<_>>(),
            [(10, 10.0), (20, 20.0), (30, 30.0)]
        );
        assert_eq!((s[0].object_class, s[0].var_y_m2), (1, 0.05));
        assert_eq!(store.samples(4, 0, 100).await.unwrap().len(), 1);
        assert_eq!(chunk_rows(&path).await, 2);
        store.close().await;
        // The old table is gone; opening again converts nothing twice.
        let store = Store::open(&path, century).await.unwrap();
        assert_eq!(store.counts().await.unwrap().1, 4);
        let (tables,): (i64,) =
            sqlx::query_as("SELECT COUNT(*) FROM sqlite_master WHERE name = 'track_samples'")
                .fetch_one(&store.read)
                .await
                .unwrap();
        assert_eq!(tables, 0);
        store.close().await;
    }

    /// A store on a fresh file in a temporary folder (kept while the folder
    /// lives), with a retention that keeps stamps near 1970.
    async fn scratch_store() -> (tempfile::TempDir, Store) {
        let dir = tempfile::tempdir().unwrap();
        let century = Duration::from_secs(100 * 365 * 86_400);
        let store = Store::open(&dir.path().join("corridor.db"), century)
            .await
            .unwrap();
        (dir, store)
    }

    /// Occupancy statistics of `samples` in `bucket_ns` slices of `[from, to)`,
    /// computed the obvious way.
    fn buckets_of(
        samples: &std::collections::BTreeMap<i64, ClassCounts>,
        from: i64,
        to: i64,
        bucket_ns: i64,
    ) -> Vec<OccupancyBucket> {
        let mut by_bucket: std::collections::BTreeMap<i64, Vec<ClassCounts>> =
            std::collections::BTreeMap::new();
        for (&t, &c) in samples.range(from..to) {
            by_bucket.entry((t - from) / bucket_ns).or_default().push(c);
        }
        by_bucket
            .into_iter()
            .map(|(b, cs)| {
                let stat = |f: &dyn Fn(&ClassCounts) -> u32| {
                    let v: Vec<u32> = cs.iter().map(f).collect();
                    let mean = v.iter().map(|&x| f64::from(x)).sum::<f64>() / v.len() as f64;
                    (*v.iter().min().unwrap(), mean, *v.iter().max().unwrap())
                };
                OccupancyBucket {
                    start_unix_ns: from + b * bucket_ns,
                    samples: cs.len() as u32,
                    per_class: [
                        stat(&|c| c.0[0]),
                        stat(&|c| c.0[1]),
                        stat(&|c| c.0[2]),
                        stat(&|c| c.0[3]),
                    ],
                    total: stat(&|c| c.total()),
                }
            })
            .collect()
    }

    /// The same buckets, means to rounding.
    fn assert_same_buckets(got: &[OccupancyBucket], expected: &[OccupancyBucket]) {
        assert_eq!(got.len(), expected.len());
        for (a, b) in got.iter().zip(expected) {
            assert_eq!((a.start_unix_ns, a.samples), (b.start_unix_ns, b.samples));
            for (x, y) in a
                .per_class
                .iter()
                .chain([&a.total])
                .zip(b.per_class.iter().chain([&b.total]))
            {
                assert_eq!((x.0, x.2), (y.0, y.2), "{a:?} {b:?}");
                assert!((x.1 - y.1).abs() < 1e-9, "{a:?} {b:?}");
            }
        }
    }

    #[tokio::test]
    async fn occupancy_over_any_range_is_what_the_samples_say_whatever_order_they_came_in() {
        let (_dir, store) = scratch_store().await;
        let w = store.writer();
        let base = 1_000 * MINUTE_NS;
        let s = 1_000_000_000_i64;
        let counts = |k: i64| ClassCounts([(k % 2) as u32, (k % 7) as u32, (k % 3) as u32, 1]);
        let row = |t: i64, c: ClassCounts| OccupancyRow {
            zone_id: "hall".into(),
            stamp_unix_ns: t,
            counts: c,
        };
        // What a server sends: one sample a second, a commit at a time, for
        // 5 minutes, then what a clock stepped back writes (earlier stamps,
        // some already stored), a repeated stamp inside a batch, and a
        // zone beside it.
        let mut want = std::collections::BTreeMap::new();
        for commit in 0..30_i64 {
            let rows: Vec<OccupancyRow> = (0..10)
                .map(|k| {
                    let t = base + (commit * 10 + k) * s + 250_000_000;
                    want.insert(t, counts(t / s));
                    row(t, counts(t / s))
                })
                .collect();
            w.occupancy(rows);
            w.occupancy(vec![OccupancyRow {
                zone_id: "ward".into(),
                ..row(base + commit * s, counts(99))
            }]);
            w.flush().await.unwrap();
        }
        let stepped: Vec<OccupancyRow> = (0..90)
            .map(|k| {
                row(
                    base + 20 * s + k * 2 * s + (k % 2) * 250_000_000,
                    counts(1000 + k),
                )
            })
            .chain([row(base + 5 * s, counts(77)), row(base + 5 * s, counts(78))])
            .collect();
        for r in &stepped {
            want.entry(r.stamp_unix_ns).or_insert(r.counts);
        }
        w.occupancy(stepped);
        w.flush().await.unwrap();
        assert_eq!(want[&(base + 5 * s)], counts(77));
        assert_eq!(store.counts().await.unwrap().2, want.len() as u64 + 30);
        // Ranges and buckets on and off whole minutes, and a bucket wider
        // than the range.
        for (from, to, bucket) in [
            (base, base + 5 * MINUTE_NS, MINUTE_NS),
            (base, base + 6 * MINUTE_NS, 2 * MINUTE_NS),
            (base + 1, base + 5 * MINUTE_NS + 1, MINUTE_NS),
            (base - MINUTE_NS + 17 * s, base + 4 * MINUTE_NS, 7 * s),
            (base + 59 * s, base + 61 * s, s),
            (base + 30 * s, base + 31 * s, 3_600 * s),
            (base + 7 * MINUTE_NS, base + 8 * MINUTE_NS + 5, s),
        ] {
            let got = store
                .occupancy_buckets("hall", from, to, bucket)
                .await
                .unwrap();
            assert_same_buckets(&got, &buckets_of(&want, from, to, bucket));
        }
        // The newest sample at or before an instant, across a minute's start.
        for at in [
            base - 1,
            base + 250_000_000,
            base + MINUTE_NS,
            base + MINUTE_NS + 250_000_000 - 1,
            base + 2 * MINUTE_NS + 500_000_000,
            // (its minute holds only later samples)
            base + 4 * MINUTE_NS + 100_000_000,
            base + 99 * MINUTE_NS,
        ] {
            let got = store.occupancy_at("hall", at).await.unwrap();
            let expected = want.range(..=at).next_back();
            assert_eq!(
                got.map(|r| (r.stamp_unix_ns, r.counts)),
                expected.map(|(&t, &c)| (t, c)),
                "at {at}"
            );
        }
        store.close().await;
    }

    #[tokio::test]
    async fn ranges_at_the_ends_of_time_neither_panic_nor_lose_samples() {
        let (_dir, store) = scratch_store().await;
        let w = store.writer();
        let t = 1_000 * MINUTE_NS + 5;
        w.occupancy(vec![OccupancyRow {
            zone_id: "hall".into(),
            stamp_unix_ns: t,
            counts: ClassCounts([0, 2, 0, 0]),
        }]);
        w.flush().await.unwrap();
        let whole_minutes_from = i64::MIN - i64::MIN % MINUTE_NS;
        for (from, to, bucket) in [
            (i64::MIN, i64::MAX, i64::MAX),
            (i64::MIN + 1, i64::MAX, i64::MAX / 2),
            (whole_minutes_from, 0, MINUTE_NS * (i64::MAX / MINUTE_NS)),
            (
                whole_minutes_from,
                i64::MAX - i64::MAX % MINUTE_NS,
                MINUTE_NS,
            ),
        ] {
            let b = store
                .occupancy_buckets("hall", from, to, bucket)
                .await
                .unwrap();
            let want: Vec<u32> = if (from..to).contains(&t) {
                vec![1]
            } else {
                vec![]
            };
            assert_eq!(
                b.iter().map(|b| b.samples).collect::<Vec<_>>(),
                want,
                "{from} {to}"
            );
            for b in &b {
                assert!(
                    b.start_unix_ns <= t
                        && (i128::from(t) - i128::from(b.start_unix_ns)) < i128::from(bucket)
                );
            }
        }
        for (at, want) in [(i64::MIN, None), (i64::MAX, Some(t))] {
            let got = store.occupancy_at("hall", at).await.unwrap();
            assert_eq!(got.map(|r| r.stamp_unix_ns), want);
        }
        store.close().await;
    }

    #[tokio::test]
    async fn a_range_of_more_minutes_than_one_query_reads_loses_none() {
        let (_dir, store) = scratch_store().await;
        let w = store.writer();
        let base = 1_000 * MINUTE_NS;
        // Two samples a minute for 3000 minutes: three queries' worth of rows.
        let mut want = std::collections::BTreeMap::new();
        let rows: Vec<OccupancyRow> = (0..6000_i64)
            .map(|k| {
                let t = base + k * MINUTE_NS / 2 + 7;
                want.insert(t, ClassCounts([0, (k % 5) as u32, 0, 0]));
                OccupancyRow {
                    zone_id: "hall".into(),
                    stamp_unix_ns: t,
                    counts: want[&t],
                }
            })
            .collect();
        w.occupancy(rows);
        w.flush().await.unwrap();
        let (from, to, bucket) = (base + 3, base + 3000 * MINUTE_NS, 7 * MINUTE_NS);
        let got = store
            .occupancy_buckets("hall", from, to, bucket)
            .await
            .unwrap();
        assert_same_buckets(&got, &buckets_of(&want, from, to, bucket));
        assert_eq!(got.iter().map(|b| b.samples).sum::<u32>(), 6000);
        store.close().await;
    }

    #[tokio::test]
    async fn occupancy_of_a_revision_3_database_moves_into_its_minutes() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("corridor.db");
        let century = Duration::from_secs(100 * 365 * 86_400);
        let base = 1_000 * MINUTE_NS;
        let s = 1_000_000_000_i64;
        // A database as revision 3 left it: a row per sample, and rollups
        // that counted a sample twice (its writer rolled up what INSERT OR
        // IGNORE had dropped).
        {
            let pool = SqlitePool::connect_with(options(&path)).await.unwrap();
            Migrator::new(Embedded(&MIGRATIONS[..3]))
                .await
                .unwrap()
                .run(&pool)
                .await
                .unwrap();
            for k in 0..150_i64 {
                sqlx::query("INSERT INTO occupancy VALUES (?, ?, ?, ?, ?, ?)")
                    .bind(if k % 3 == 0 { "ward" } else { "hall" })
                    .bind(base + k * s)
                    .bind(k % 2)
                    .bind(k % 7)
                    .bind(k % 3)
                    .bind(4_000_000_000_i64 * (k % 2))
                    .execute(&pool)
                    .await
                    .unwrap();
            }
            sqlx::query(
                "INSERT INTO occupancy_1m VALUES ('hall', ?, 999, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)",
            )
            .bind(base)
            .execute(&pool)
            .await
            .unwrap();
            pool.close().await;
        }
        let store = Store::open(&path, century).await.unwrap();
        let mut want = std::collections::BTreeMap::new();
        for k in (0..150_i64).filter(|k| k % 3 != 0) {
            want.insert(
                base + k * s,
                ClassCounts([
                    (k % 2) as u32,
                    (k % 7) as u32,
                    (k % 3) as u32,
                    4_000_000_000 * (k % 2) as u32,
                ]),
            );
        }
        assert_eq!(store.counts().await.unwrap().2, 150);
        for (from, to, bucket) in [
            (base, base + 3 * MINUTE_NS, MINUTE_NS),
            (base + 1, base + 3 * MINUTE_NS, 13 * s),
        ] {
            let got = store
                .occupancy_buckets("hall", from, to, bucket)
                .await
                .unwrap();
            assert_same_buckets(&got, &buckets_of(&want, from, to, bucket));
        }
        let at = store.occupancy_at("ward", base + 100 * s).await.unwrap();
        assert_eq!(at.map(|r| r.stamp_unix_ns), Some(base + 99 * s));
        let (tables,): (i64,) =
            sqlx::query_as("SELECT COUNT(*) FROM sqlite_master WHERE name = 'occupancy'")
                .fetch_one(&store.read)
                .await
                .unwrap();
        assert_eq!(tables, 0);
        // New samples join the converted minutes.
        let w = store.writer();
        w.occupancy(vec![OccupancyRow {
            zone_id: "hall".into(),
            stamp_unix_ns: base + 150 * s,
            counts: ClassCounts([0, 9, 0, 0]),
        }]);
        w.flush().await.unwrap();
        let b = store
            .occupancy_buckets(
                "hall",
                base + 2 * MINUTE_NS,
                base + 3 * MINUTE_NS,
                MINUTE_NS,
            )
            .await
            .unwrap();
        assert_eq!((b[0].samples, b[0].per_class[1].2), (21, 9));
        store.close().await;
    }

    #[tokio::test]
    async fn retention_removes_old_rows_at_open() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("corridor.db");
        let store = Store::open(&path, Duration::from_secs(3600)).await.unwrap();
        let now = crate::now_unix_ns();
        let w = store.writer();
        let old = now - 2 * 3_600_000_000_000;
        w.samples("ground", vec![sample(1, old), sample(2, now)]);
        // Occupancy goes a minute at a time, once all of the minute is old.
        w.occupancy(
            [old, now - 3_600_000_000_000 - MINUTE_NS, now]
                .into_iter()
                .map(|t| OccupancyRow {
                    zone_id: "hall".into(),
                    stamp_unix_ns: t,
                    counts: ClassCounts([0, 1, 0, 0]),
                })
                .collect(),
        );
        w.flush().await.unwrap();
        store.close().await;
        let store = Store::open(&path, Duration::from_secs(3600)).await.unwrap();
        // the sweep runs as the writer starts
        store.writer().flush().await.unwrap();
        assert_eq!(store.counts().await.unwrap(), (1, 1, 1));
        store.close().await;
    }

    #[tokio::test]
    async fn an_unwritable_folder_is_a_clear_error() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("file");
        std::fs::write(&file, b"x").unwrap();
        let e = Store::open(&file.join("db"), Duration::from_secs(1))
            .await
            .unwrap_err()
            .to_string();
        assert!(e.contains("file"), "{e}");
    }
}
