//! The corridor center server: gRPC ingest from sensor nodes, clock sync,
//! delay-aware fusion, world-state query and subscription, SQLite storage
//! and occupancy.
//!
//! Shape: one task per node stream ([`ingest`]) validates and corrects lists
//! and sends them through a channel to the one fusion task
//! ([`fusion_loop`]), which owns the fuser and publishes each cycle's world
//! as an immutable snapshot through a `watch`. Queries and subscriptions
//! ([`services`]) read that snapshot; storage ([`store`]) has one writer
//! task fed through a bounded queue and a read pool. Nothing on the fusion
//! path takes a lock or waits for a reader.

pub mod auth;
pub mod bench;
pub mod chunk;
pub mod clock;
pub mod config;
pub mod convert;
pub mod fusion_loop;
pub mod grid;
pub mod http;
pub mod ingest;
pub mod load;
pub mod metrics;
pub mod occupancy;
pub mod occupancy_minute;
pub mod registry;
pub mod services;
pub mod store;
pub mod tls;

use std::collections::HashMap;
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

use corridor_perception::fusion::Fuser;
use corridor_proto::v1;
use tokio::sync::{mpsc, watch};

use crate::config::ServerConfig;
use crate::fusion_loop::{FusionLoop, FusionMsg, WorldView};
use crate::occupancy::Zone;
use crate::registry::{NodeRuntime, NodeSlot, SequenceTracker};
use crate::store::{Store, StoreWriter, ZoneRow};

/// HTTP/2 keepalive pings to every client (the edge agent's defaults
/// match): a node whose link died is noticed within interval + timeout.
pub const HTTP2_KEEPALIVE_INTERVAL: Duration = Duration::from_secs(10);
pub const HTTP2_KEEPALIVE_TIMEOUT: Duration = Duration::from_secs(5);

/// Server clock, ns since the Unix epoch.
#[must_use]
pub fn now_unix_ns() -> i64 {
    let wall = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos().min(i64::MAX as u128) as i64);
    wall.saturating_add(CLOCK_SET_FOR_TESTS_NS.load(std::sync::atomic::Ordering::Relaxed))
}

/// A clock no one sets: ns since this process first asked. For waits and
/// timeouts, which a step of the wall clock ([`now_unix_ns`]) must neither
/// cut short nor stretch.
#[must_use]
pub fn monotonic_ns() -> i64 {
    static START: std::sync::OnceLock<std::time::Instant> = std::sync::OnceLock::new();
    let start = *START.get_or_init(std::time::Instant::now);
    start.elapsed().as_nanos().min(i64::MAX as u128) as i64
}

/// Added to [`now_unix_ns`]: a fault injected in-process, a clock set while
/// the server runs (the machine's clock cannot be set in a test). 0 but in
/// tests, which run it in a process of their own.
static CLOCK_SET_FOR_TESTS_NS: std::sync::atomic::AtomicI64 = std::sync::atomic::AtomicI64::new(0);

/// Sets the server's clock `by_ns` from the machine's (see
/// [`now_unix_ns`]): for tests of a clock set while the server runs, each
/// in its own process, since the setting is the process's.
#[doc(hidden)]
pub fn set_clock_for_tests(by_ns: i64) {
    CLOCK_SET_FOR_TESTS_NS.store(by_ns, std::sync::atomic::Ordering::Relaxed);
}

/// How long open client streams may run on after shutdown begins.
pub const SHUTDOWN_GRACE: Duration = Duration::from_secs(3);

/// Why the server could not start or stopped.
#[derive(Debug, thiserror::Error)]
pub enum ServerError {
    #[error(transparent)]
    Config(#[from] config::ConfigError),
    #[error(transparent)]
    Store(#[from] store::StoreError),
    #[error("binding gRPC to {addr}: {source}")]
    Bind {
        addr: SocketAddr,
        source: std::io::Error,
    },
    #[error("binding HTTP (REST, dashboard) to {addr}: {source}")]
    BindHttp {
        addr: SocketAddr,
        source: std::io::Error,
    },
    #[error("gRPC server: {0}")]
    Transport(#[from] tonic::transport::Error),
    #[error("{0}")]
    Tls(String),
    #[error("reflection: {0}")]
    Reflection(#[from] tonic_reflection::server::Error),
    #[error("runtime: {0}")]
    Runtime(std::io::Error),
    #[error("storage: {0}")]
    Storage(String),
}

/// State shared by the services. Per-node state sits behind one mutex per
/// node (touched by that node's stream and by status queries only).
#[derive(Debug)]
pub struct Shared {
    pub config: ServerConfig,
    pub nodes: Vec<NodeSlot>,
    pub node_index: HashMap<String, u32>,
    pub level_names: Vec<String>,
    pub zones: Vec<Zone>,
    pub world: watch::Receiver<Arc<WorldView>>,
    pub fusion_tx: mpsc::Sender<FusionMsg>,
    pub store: StoreWriter,
    pub read: Arc<Store>,
    pub shutdown: watch::Sender<bool>,
    /// Snapshots replaced unsent, over all subscribers.
    pub subscriber_drops: std::sync::atomic::AtomicU64,
    pub superseded: Arc<Vec<std::sync::atomic::AtomicU64>>,
    /// World-state subscriptions open now.
    pub subscribers: std::sync::atomic::AtomicU64,
    pub fusion_metrics: Arc<metrics::FusionMetrics>,
    /// Steps of this server's clock found by the fusion loop, which node
    /// offsets follow.
    pub server_clock_steps: Arc<clock::ServerClockSteps>,
    /// The clients that may read, and what.
    pub auth: auth::ClientAuth,
    /// IngestErrors sent, by reason.
    pub ingest_errors: metrics::ReasonCounts,
}

impl Shared {
    /// A node's id by its key.
    #[must_use]
    pub fn node_id(&self, key: u32) -> String {
        self.nodes
            .get(key as usize)
            .map(|n| n.entry.id.clone())
            .unwrap_or_default()
    }

    /// What the Fleet service, `/metrics` and the dashboard say of the node
    /// with `key` at `now_ns`, server clock.
    ///
    /// # Panics
    /// If `key` is no node's.
    #[must_use]
    pub fn node_status(&self, key: usize, now_ns: i64) -> v1::NodeStatus {
        let stale_ns = (self.config.fusion.stale_after_s * 1e9) as i64;
        let mut s = self.nodes[key].status(now_ns, stale_ns, self.server_clock_steps.total_ns());
        if let (Some(c), Some(extra)) = (s.counters.as_mut(), self.superseded.get(key)) {
            c.out_of_order += extra.load(std::sync::atomic::Ordering::Relaxed);
        }
        s
    }
}

/// A server that is running; [`RunningServer::shutdown`] stops it cleanly.
#[derive(Debug)]
pub struct RunningServer {
    /// Where gRPC listens (the real port when the config said `:0`).
    pub grpc_addr: SocketAddr,
    /// Where REST, `/metrics` and the dashboard listen.
    pub http_addr: SocketAddr,
    pub shared: Arc<Shared>,
    task: tokio::task::JoinHandle<Result<(), ServerError>>,
}

impl RunningServer {
    /// Stops accepting, ends streams, stops fusion, flushes storage.
    ///
    /// # Errors
    /// When serving had failed.
    pub async fn shutdown(self) -> Result<(), ServerError> {
        let Self { shared, task, .. } = self;
        let _ = shared.shutdown.send(true);
        drop(shared);
        task.await
            .unwrap_or_else(|e| Err(ServerError::Runtime(std::io::Error::other(e))))
    }
}

/// What `corridor server --check` does: validates `config` and reads its
/// TLS files, as a start would, without opening the database or binding a
/// port; returns a one-line summary of what would be served.
///
/// # Errors
/// Every invalid value ([`ServerConfig::validate`]), the first TLS file
/// that cannot be read or does not fit, or storage a start could not use
/// ([`check_storage`]).
pub fn check(config: &ServerConfig) -> Result<String, ServerError> {
    config.validate()?;
    if let Some(tls) = &config.tls {
        tls.load().map_err(ServerError::Tls)?;
    }
    let storage = check_storage(config)?;
    let s = &config.server;
    let count = |n: usize, one: &str| format!("{n} {one}{}", if n == 1 { "" } else { "s" });
    Ok(format!(
        "ok: {}, {}, {}, {}; gRPC {} and HTTP {}{}; fusion {} at {} Hz; storage {} ({storage}, retention {} days)",
        count(config.nodes.len(), "node"),
        count(config.zones.len(), "zone"),
        count(config.walls.len(), "wall"),
        count(config.clients.len(), "client"),
        s.grpc_addr,
        s.http_addr,
        if config.tls.is_some() {
            " over TLS"
        } else {
            ""
        },
        config.fusion.compensation.name(),
        s.fusion_hz,
        config.database_path().display(),
        config.storage.retention_days,
    ))
}

/// Whether a start could keep its database where `config` says, touching
/// nothing that stays: the data directory is a writable directory, or the
/// nearest existing folder above it is one (a start creates the rest), and
/// a database file already there opens for writing. Says which: "exists",
/// "a new database", "will be created".
///
/// # Errors
/// What a start would fail on, in words.
pub fn check_storage(config: &ServerConfig) -> Result<&'static str, ServerError> {
    let fail = |what: String| Err(ServerError::Storage(what));
    let dir = &config.server.data_dir;
    let db = config.database_path();
    let (folder, said) = if dir.exists() {
        if !dir.is_dir() {
            return fail(format!("data_dir {} is not a directory", dir.display()));
        }
        if db.exists() {
            if !db.is_file() {
                return fail(format!("{} is not a file", db.display()));
            }
            if let Err(e) = std::fs::OpenOptions::new().read(true).write(true).open(&db) {
                return fail(format!(
                    "{} cannot be opened for writing: {e}",
                    db.display()
                ));
            }
            (dir.clone(), "exists")
        } else {
            (dir.clone(), "a new database")
        }
    } else {
        // the nearest folder that exists, where create_dir_all would start
        let mut above = dir.as_path();
        loop {
            above = match above.parent() {
                Some(p) if p.as_os_str().is_empty() => std::path::Path::new("."),
                Some(p) => p,
                None => return fail(format!("no folder above data_dir {} exists", dir.display())),
            };
            if above.exists() {
                break;
            }
        }
        if !above.is_dir() {
            return fail(format!(
                "data_dir {} cannot be created: {} is not a directory",
                dir.display(),
                above.display()
            ));
        }
        (above.to_path_buf(), "will be created")
    };
    let probe = folder.join(format!(".corridor-check-{}", std::process::id()));
    match std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(&probe)
    {
        Ok(_) => {
            let _ = std::fs::remove_file(&probe);
            Ok(said)
        }
        Err(e) => fail(format!("{} is not writable: {e}", folder.display())),
    }
}

/// Starts the server inside the current tokio runtime.
///
/// # Errors
/// When the configuration, the database or the address is unusable.
pub async fn start(config: ServerConfig) -> Result<RunningServer, ServerError> {
    config.validate()?;
    let tls = config
        .tls
        .as_ref()
        .map(tls::TlsSection::load)
        .transpose()
        .map_err(ServerError::Tls)?;
    let retention = Duration::from_secs_f64(config.storage.retention_days * 86_400.0);
    let max_bytes = config
        .storage
        .max_size_mb
        .map(|mb| (mb * 1024.0 * 1024.0) as u64);
    let store = Store::open_with(
        &config.database_path(),
        &store::StoreOptions {
            retention,
            max_bytes,
            commit_interval: Duration::from_secs_f64(config.storage.commit_interval_s),
            compact_interval: Duration::from_secs_f64(config.storage.compact_interval_s),
        },
    )
    .await?;
    let sequences = store.node_sequences().await?;
    let first_id = store.max_track_id().await? + 1;

    let mut level_names: Vec<String> = vec![config.server.level_name.clone()];
    let mut level_index = |name: &str| -> u32 {
        if let Some(i) = level_names.iter().position(|l| l == name) {
            i as u32
        } else {
            level_names.push(name.to_owned());
            (level_names.len() - 1) as u32
        }
    };
    let mut node_levels = Vec::new();
    let nodes: Vec<NodeSlot> = config
        .nodes
        .iter()
        .map(|n| {
            let level = config.level_of(n.level.as_ref()).to_owned();
            node_levels.push(level_index(&level));
            NodeSlot {
                entry: n.clone(),
                level_name: level,
                state: std::sync::Mutex::new(NodeRuntime {
                    sequence: SequenceTracker::resume(sequences.get(&n.id).copied().unwrap_or(0)),
                    ..NodeRuntime::default()
                }),
            }
        })
        .collect();
    let zones: Vec<Zone> = config
        .zones
        .iter()
        .map(|z| Zone {
            id: z.id.clone(),
            name: if z.name.is_empty() {
                z.id.clone()
            } else {
                z.name.clone()
            },
            level_name: config.level_of(z.level.as_ref()).to_owned(),
            polygon: z.vertices(),
            capacity: z.capacity,
        })
        .collect();
    store
        .put_zones(
            &zones
                .iter()
                .map(|z| ZoneRow {
                    id: z.id.clone(),
                    name: z.name.clone(),
                    level_name: z.level_name.clone(),
                    polygon: z.polygon.iter().map(|p| [p.x, p.y]).collect(),
                    capacity: z.capacity,
                })
                .collect::<Vec<_>>(),
        )
        .await?;

    let addr = config.server.grpc_addr;
    let listener = tokio::net::TcpListener::bind(addr)
        .await
        .map_err(|source| ServerError::Bind { addr, source })?;
    let grpc_addr = listener
        .local_addr()
        .map_err(|source| ServerError::Bind { addr, source })?;
    let http_want = config.server.http_addr;
    let http_listener = tokio::net::TcpListener::bind(http_want)
        .await
        .map_err(|source| ServerError::BindHttp {
            addr: http_want,
            source,
        })?;
    let http_addr = http_listener
        .local_addr()
        .map_err(|source| ServerError::BindHttp {
            addr: http_want,
            source,
        })?;

    let (fusion_tx, fusion_rx) = mpsc::channel(4096);
    let (world_tx, world_rx) = watch::channel(Arc::new(WorldView::default()));
    let (shutdown_tx, _) = watch::channel(false);
    let superseded: Arc<Vec<_>> = Arc::new(
        (0..nodes.len())
            .map(|_| std::sync::atomic::AtomicU64::new(0))
            .collect(),
    );
    let fusion_metrics = Arc::new(metrics::FusionMetrics::default());
    let server_clock_steps = Arc::new(clock::ServerClockSteps::default());
    let mut fuser = Fuser::new(config.fusion);
    fuser.start_ids_at(first_id);
    let writer = store.writer();
    let fusion = FusionLoop {
        fuser,
        period: Duration::from_secs_f64(1.0 / config.server.fusion_hz),
        node_levels,
        level_names: level_names.clone(),
        zones: zones.clone(),
        store: writer.clone(),
        sample_every_cycles: config.storage.sample_every_cycles,
        occupancy_period: Duration::from_secs_f64(config.storage.occupancy_period_s),
        superseded: superseded.clone(),
        metrics: fusion_metrics.clone(),
        server_clock_steps: server_clock_steps.clone(),
    };
    let fusion_task = tokio::spawn(fusion.run(fusion_rx, world_tx, shutdown_tx.subscribe()));

    let node_index = config
        .nodes
        .iter()
        .enumerate()
        .map(|(i, n)| (n.id.clone(), i as u32))
        .collect();
    let max_message_bytes = config.server.max_message_bytes;
    let auth = auth::ClientAuth {
        clients: config
            .clients
            .iter()
            .map(|c| auth::Client {
                id: c.id.clone(),
                role: c.role,
                secret: c.secret(),
            })
            .collect(),
        ..auth::ClientAuth::default()
    };
    for warning in config.warnings() {
        tracing::warn!("{warning}");
    }
    let store = Arc::new(store);
    let shared = Arc::new(Shared {
        config,
        nodes,
        node_index,
        level_names,
        zones,
        world: world_rx,
        fusion_tx,
        store: writer,
        read: store.clone(),
        shutdown: shutdown_tx,
        subscriber_drops: std::sync::atomic::AtomicU64::new(0),
        superseded,
        subscribers: std::sync::atomic::AtomicU64::new(0),
        fusion_metrics,
        server_clock_steps,
        auth,
        ingest_errors: metrics::ReasonCounts::default(),
    });

    let (health, health_service) = tonic_health::server::health_reporter();
    health
        .set_serving::<v1::edge_ingest_server::EdgeIngestServer<ingest::Ingest>>()
        .await;
    health
        .set_serving::<v1::world_state_server::WorldStateServer<services::World>>()
        .await;
    health
        .set_serving::<v1::fleet_server::FleetServer<services::FleetService>>()
        .await;
    health
        .set_serving::<v1::occupancy_server::OccupancyServer<services::OccupancyService>>()
        .await;
    // Reflection in both revisions: grpcurl speaks v1, Python's
    // grpcio-reflection still v1alpha.
    let reflection_builder = || {
        tonic_reflection::server::Builder::configure()
            .register_encoded_file_descriptor_set(corridor_proto::FILE_DESCRIPTOR_SET)
            .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
    };
    let reflection = reflection_builder().build_v1()?;
    let reflection_alpha = reflection_builder().build_v1alpha()?;
    let ingest = v1::edge_ingest_server::EdgeIngestServer::new(ingest::Ingest {
        shared: shared.clone(),
    })
    .max_decoding_message_size(max_message_bytes);
    let world = v1::world_state_server::WorldStateServer::new(services::World {
        shared: shared.clone(),
    })
    .max_decoding_message_size(max_message_bytes);
    let fleet = v1::fleet_server::FleetServer::new(services::FleetService {
        shared: shared.clone(),
    });
    let occupancy = v1::occupancy_server::OccupancyServer::new(services::OccupancyService {
        shared: shared.clone(),
    });

    let mut http_stop = shared.shutdown.subscribe();
    let http_stopped = async move {
        let _ = http_stop.wait_for(|s| *s).await;
    };
    let http_task = match &tls {
        Some(files) => {
            let listener = tls::TlsListener::new(
                http_listener,
                files.http_config().map_err(ServerError::Tls)?,
            );
            tokio::spawn(
                axum::serve(listener, http::router(shared.clone()))
                    .with_graceful_shutdown(http_stopped)
                    .into_future(),
            )
        }
        None => tokio::spawn(
            axum::serve(http_listener, http::router(shared.clone()))
                .with_graceful_shutdown(http_stopped)
                .into_future(),
        ),
    };
    let mut grpc_builder = tonic::transport::Server::builder();
    if let Some(files) = &tls {
        grpc_builder = grpc_builder.tls_config(files.grpc_config())?;
    }
    let mut stop = shared.shutdown.subscribe();
    let mut stop_grace = shared.shutdown.subscribe();
    let serve_shared = shared.clone();
    let task = tokio::spawn(async move {
        let serve = grpc_builder
            .http2_keepalive_interval(Some(HTTP2_KEEPALIVE_INTERVAL))
            .http2_keepalive_timeout(Some(HTTP2_KEEPALIVE_TIMEOUT))
            .add_service(health_service)
            .add_service(reflection)
            .add_service(reflection_alpha)
            .add_service(ingest)
            .add_service(world)
            .add_service(fleet)
            .add_service(occupancy)
            .serve_with_incoming_shutdown(
                tokio_stream::wrappers::TcpListenerStream::new(listener),
                async move {
                    let _ = stop.wait_for(|s| *s).await;
                },
            );
        // Our own streams end at the signal; a client's open stream (a health
        // watch, say) gets a grace period, then its connection is closed.
        let served = tokio::select! {
            r = serve => r,
            () = async {
                let _ = stop_grace.wait_for(|s| *s).await;
                tokio::time::sleep(SHUTDOWN_GRACE).await;
            } => {
                tracing::warn!("connections still open {SHUTDOWN_GRACE:?} after shutdown: closed");
                Ok(())
            }
        };
        // Serving is over: stop fusion, then drain storage.
        let _ = serve_shared.shutdown.send(true);
        match tokio::time::timeout(SHUTDOWN_GRACE, http_task).await {
            Ok(Ok(Ok(()))) => {}
            Ok(Ok(Err(e))) => tracing::error!("HTTP server: {e}"),
            Ok(Err(e)) => tracing::error!("HTTP task: {e}"),
            Err(_) => tracing::warn!(
                "HTTP connections still open {SHUTDOWN_GRACE:?} after shutdown: closed"
            ),
        }
        if let Err(e) = fusion_task.await {
            tracing::error!("fusion task: {e}");
        }
        if let Err(e) = serve_shared.store.flush().await {
            tracing::error!("final storage flush: {e}");
        }
        store.close().await;
        drop(serve_shared);
        served.map_err(ServerError::from)
    });
    tracing::info!(
        "corridor server: gRPC on {grpc_addr}, HTTP on {http_addr}{}",
        if tls.is_some() { " (TLS)" } else { "" }
    );
    Ok(RunningServer {
        grpc_addr,
        http_addr,
        shared,
        task,
    })
}

/// `corridor server`: runs until Ctrl-C or SIGTERM, then shuts down cleanly.
///
/// # Errors
/// When the configuration is invalid or the server cannot start.
pub fn run_blocking(config: ServerConfig) -> Result<(), ServerError> {
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .map_err(ServerError::Runtime)?;
    runtime.block_on(async {
        let server = start(config).await?;
        eprintln!(
            "corridor server: gRPC on {} (health, reflection); dashboard http://{}/ (REST /api/v1, /metrics); storage {}; Ctrl-C to stop",
            server.grpc_addr,
            server.http_addr,
            server.shared.read.path.display()
        );
        wait_for_signal().await;
        eprintln!("corridor server: shutting down (flushing storage)");
        let path = server.shared.read.path.clone();
        server.shutdown().await?;
        eprintln!(
            "corridor server: stopped; the whole history is in {}",
            path.display()
        );
        Ok(())
    })
}

async fn wait_for_signal() {
    #[cfg(unix)]
    {
        let mut term =
            match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
                Ok(s) => s,
                Err(_) => {
                    let _ = tokio::signal::ctrl_c().await;
                    return;
                }
            };
        tokio::select! {
            _ = tokio::signal::ctrl_c() => {}
            _ = term.recv() => {}
        }
    }
    #[cfg(not(unix))]
    {
        let _ = tokio::signal::ctrl_c().await;
    }
}
