//! SQLite storage: one writer task that batches inserts into transactions,
//! a read pool for queries, migrations from `migrations/` applied at open,
//! WAL journaling and a retention sweep.

use std::borrow::Cow;
use std::path::{Path, PathBuf};
use std::pin::Pin;
use std::time::Duration;

use sqlx::SqlitePool;
use sqlx::migrate::{Migration, MigrationSource, MigrationType, Migrator};
use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteSynchronous};
use tokio::sync::oneshot;

use crate::occupancy::ClassCounts;
use crate::occupancy_minute::MinuteError;

mod read;
#[cfg(test)]
#[allow(clippy::float_cmp)] // values that round-trip exactly
mod tests;
mod writer;

pub use read::OccupancyBucket;
pub use writer::{
    MAX_SAMPLES_PER_COMMIT, RECENT_BUCKETS, StoreWriter, TRACK_ROW_STALE_NS, WRITE_QUEUE,
    WriteHealth,
};
use writer::{WriteMsg, compact, convert_revision_1_samples};

/// The migrations, embedded so that the binary needs no files beside it.
const MIGRATIONS: &[(i64, &str, &str)] = &[
    (1, "init", include_str!("../../../migrations/0001_init.sql")),
    (
        2,
        "track chunks",
        include_str!("../../../migrations/0002_track_chunks.sql"),
    ),
    (
        3,
        "recent chunks",
        include_str!("../../../migrations/0003_recent_chunks.sql"),
    ),
    (
        4,
        "occupancy minutes",
        include_str!("../../../migrations/0004_occupancy_minutes.sql"),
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
        if let Some(bytes) = o.max_bytes {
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
        Ok(Self {
            path: path.to_path_buf(),
            read,
            writer: writer::start(write, o),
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
