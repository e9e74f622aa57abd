//! `corridor bench load`: N nodes streaming lists and M subscribers reading
//! the world, all over real gRPC on loopback, against the corridor server
//! and, in the same run, against a raw tonic baseline that moves the same
//! bytes with no validation, fusion or storage (it re-publishes every node's
//! newest objects each cycle). The ratio of the two servers' CPU time is the
//! price of corridor's work.
//!
//! Each server runs on its own tokio runtime (threads named `srv-*`), the
//! load on another (`load-*`); CPU time is read per thread from
//! `/proc/self/task`, so the servers' cost excludes the load's.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering::Relaxed};
use std::time::{Duration, Instant};

use corridor_proto::v1;
use corridor_proto::v1::{node_message, server_message};
use tokio::sync::watch;
use tokio_stream::StreamExt as _;
use tonic::{Request, Response, Status};

/// What to load the server with.
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct LoadOptions {
    pub nodes: u32,
    pub rate_hz: f64,
    pub objects_per_list: u32,
    pub subscribers: u32,
    pub subscriber_hz: f64,
    /// Each subscriber asks for the objects within this of a point in one
    /// node's stretch (as a bed asks for people near it); 0 = everything.
    pub subscriber_radius_m: f64,
    /// Measured time (after a warm-up of 3 s).
    pub duration_s: f64,
    /// corridor stores the world every n-th fusion cycle
    /// (`storage.sample_every_cycles`).
    pub sample_every_cycles: u32,
    /// corridor's storage writer commits at most this often
    /// (`storage.commit_interval_s`).
    pub commit_interval_s: f64,
}

/// Subscriptions multiplexed on one HTTP/2 connection.
pub const SUBSCRIBERS_PER_CONNECTION: u32 = 50;
/// Warm-up before measuring.
pub const WARMUP: Duration = Duration::from_secs(3);
/// Resident memory is sampled this often.
pub const RSS_EVERY: Duration = Duration::from_secs(5);

/// What one server did under the load.
#[derive(Debug, Clone, serde::Serialize)]
pub struct LoadReport {
    pub server: String,
    pub lists_per_s: f64,
    pub objects_per_s: f64,
    /// Cycle time of the server's step (corridor: fusion; baseline:
    /// gathering the newest objects).
    pub cycle_p50_ms: f64,
    pub cycle_p99_ms: f64,
    /// Snapshot received minus the cycle it came from, over all subscribers.
    pub latency_p50_ms: f64,
    pub latency_p99_ms: f64,
    pub snapshots_per_s: f64,
    /// CPU seconds of the server's threads per wall second (cores busy).
    pub server_cores: f64,
    /// Resident memory of the process, sampled every 5 s, MB.
    pub rss_mb: Vec<f64>,
    /// Its anonymous part (heap and stacks: what a leak would grow) at the
    /// same instants, MB; the rest is mapped files (the binary, SQLite's
    /// WAL index).
    pub rss_anon_mb: Vec<f64>,
    /// Deepest storage write queue seen at the RSS samples (batches; corridor only).
    pub storage_queue_max: usize,
    /// Batches the storage queue dropped (full) during the run.
    pub storage_dropped_batches: u64,
}

/// Both servers and their ratios.
#[derive(Debug, Clone, serde::Serialize)]
pub struct LoadBench {
    pub options: LoadOptions,
    pub corridor: LoadReport,
    /// None when only corridor ran (a soak).
    pub baseline: Option<LoadReport>,
    /// corridor's server CPU over the baseline's (target <= 1.5).
    pub cpu_ratio: f64,
    /// corridor's subscriber p99 latency minus the baseline's, ms (target < 10).
    pub added_p99_latency_ms: f64,
}

impl LoadBench {
    #[must_use]
    pub fn render(&self) -> String {
        let o = &self.options;
        let mut s = format!(
            "load: {} nodes x {} Hz x {} objects, {} subscribers at {} Hz, {} s\n",
            o.nodes, o.rate_hz, o.objects_per_list, o.subscribers, o.subscriber_hz, o.duration_s
        );
        if o.subscriber_radius_m > 0.0 {
            s.push_str(&format!(
                "each subscriber asks for a circle of {} m in one node's stretch\n",
                o.subscriber_radius_m
            ));
        }
        s.push_str(
            "server     lists/s  objects/s  cycle p50/p99 ms  latency p50/p99 ms  snapshots/s  cores  RSS MB (first..last, anon)\n",
        );
        for r in std::iter::once(&self.corridor).chain(&self.baseline) {
            s.push_str(&format!(
                "{:<9} {:>8.0} {:>10.0} {:>8.2} / {:<6.2} {:>9.2} / {:<7.2} {:>11.0} {:>6.2}  {:.0}..{:.0} ({:.0}..{:.0})\n",
                r.server,
                r.lists_per_s,
                r.objects_per_s,
                r.cycle_p50_ms,
                r.cycle_p99_ms,
                r.latency_p50_ms,
                r.latency_p99_ms,
                r.snapshots_per_s,
                r.server_cores,
                r.rss_mb.first().copied().unwrap_or(0.0),
                r.rss_mb.last().copied().unwrap_or(0.0),
                r.rss_anon_mb.first().copied().unwrap_or(0.0),
                r.rss_anon_mb.last().copied().unwrap_or(0.0),
            ));
        }
        let c = &self.corridor;
        s.push_str(&format!(
            "corridor storage queue: at most {} batches waiting; {} dropped\n",
            c.storage_queue_max, c.storage_dropped_batches
        ));
        if self.baseline.is_some() {
            s.push_str(&format!(
                "corridor / baseline server CPU: {:.2}x (target <= 1.5); added subscriber p99 latency: {:+.2} ms (target < 10)\n",
                self.cpu_ratio, self.added_p99_latency_ms
            ));
        }
        s
    }
}

fn err(e: impl std::fmt::Display) -> std::io::Error {
    std::io::Error::other(e.to_string())
}

/// Latencies in fixed bins (10 µs up to 2 s, then one overflow bin): the
/// load generator's memory stays fixed however long it runs, so a soak's
/// RSS is the server's (a list of every latency grew by 24 MB in 10 min).
struct LatencyHistogram {
    bins: Vec<AtomicU64>,
    count: AtomicU64,
}

impl LatencyHistogram {
    const BIN_MS: f64 = 0.01;
    const BINS: usize = 200_000;

    fn new() -> Self {
        Self {
            bins: (0..=Self::BINS).map(|_| AtomicU64::new(0)).collect(),
            count: AtomicU64::new(0),
        }
    }

    fn add(&self, ms: f64) {
        let i = ((ms.max(0.0) / Self::BIN_MS) as usize).min(Self::BINS);
        self.bins[i].fetch_add(1, Relaxed);
        self.count.fetch_add(1, Relaxed);
    }

    /// The `q` quantile (bin centre, ms); 0 when empty.
    fn percentile(&self, q: f64) -> f64 {
        let n = self.count.load(Relaxed);
        if n == 0 {
            return 0.0;
        }
        let rank = ((n - 1) as f64 * q).round() as u64;
        let mut seen = 0;
        for (i, b) in self.bins.iter().enumerate() {
            seen += b.load(Relaxed);
            if seen > rank {
                return (i as f64 + 0.5) * Self::BIN_MS;
            }
        }
        Self::BINS as f64 * Self::BIN_MS
    }
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    let i = ((sorted.len() - 1) as f64 * q).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

/// CPU seconds of this process's threads whose name starts with `prefix`.
fn thread_cpu_s(prefixes: &[&str]) -> f64 {
    // utime and stime are in clock ticks: 100 a second on Linux (USER_HZ).
    const TICKS_PER_S: f64 = 100.0;
    let Ok(tasks) = std::fs::read_dir("/proc/self/task") else {
        return 0.0;
    };
    let mut total = 0.0;
    for t in tasks.flatten() {
        let comm = std::fs::read_to_string(t.path().join("comm")).unwrap_or_default();
        if !prefixes.iter().any(|p| comm.starts_with(p)) {
            continue;
        }
        let stat = std::fs::read_to_string(t.path().join("stat")).unwrap_or_default();
        // Fields after the `(comm)`: state is 3rd, utime 14th, stime 15th.
        let Some(rest) = stat.rsplit_once(") ").map(|(_, r)| r) else {
            continue;
        };
        let fields: Vec<&str> = rest.split_whitespace().collect();
        let ticks: f64 = [11, 12]
            .iter()
            .filter_map(|&i| fields.get(i).and_then(|v| v.parse::<f64>().ok()))
            .sum();
        total += ticks / TICKS_PER_S;
    }
    total
}

/// The process's resident memory and its anonymous part, MB.
fn rss_mb() -> (f64, f64) {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    let field = |name: &str| {
        status
            .lines()
            .find_map(|l| l.strip_prefix(name))
            .and_then(|v| v.split_whitespace().next()?.parse::<f64>().ok())
            .map_or(0.0, |kb| kb / 1024.0)
    };
    (field("VmRSS:"), field("RssAnon:"))
}

fn object(node: u32, id: u32) -> v1::TrackedObject {
    // Each node watches its own 20 m stretch: 10 × 3 objects on a 2 m grid.
    v1::TrackedObject {
        id: u64::from(id) + 1,
        object_class: v1::ObjectClass::Person as i32,
        class_probability: 0.9,
        existence_probability: 0.9,
        state: Some(v1::ObjectState {
            x_m: f64::from(node) * 20.0 + f64::from(id % 10) * 2.0,
            y_m: f64::from(id / 10) * 2.0,
            yaw_rad: 0.0,
            speed_mps: 1.0,
            yaw_rate_radps: 0.0,
        }),
        covariance: Some(v1::Covariance {
            row_major: (0..25)
                .map(|k| if k % 6 == 0 { 0.01 } else { 0.0 })
                .collect(),
        }),
        shape: Some(crate::convert::box_shape(0.5, 0.5, 1.7)),
        ..Default::default()
    }
}

fn token(node: u32) -> String {
    format!("load-node-token-{node:04}")
}

/// The load: node streams and subscribers until `stop`; returns (lists
/// acknowledged, latencies in ms, snapshots received) after the warm-up.
async fn drive(
    addr: std::net::SocketAddr,
    o: LoadOptions,
    measuring: Arc<AtomicBool>,
    stop: watch::Receiver<bool>,
) -> Result<(u64, Arc<LatencyHistogram>, u64), std::io::Error> {
    let url = format!("http://{addr}");
    let acked = Arc::new(AtomicU64::new(0));
    let mut tasks = Vec::new();
    for n in 0..o.nodes {
        let channel = tonic::transport::Endpoint::from_shared(url.clone())
            .map_err(err)?
            .connect()
            .await
            .map_err(err)?;
        let (tx, rx) = tokio::sync::mpsc::channel(64);
        let hello = v1::NodeMessage {
            msg: Some(node_message::Msg::Hello(v1::Hello {
                node_id: format!("node-{n:03}"),
                auth_token: token(n),
                protocol_version: corridor_proto::PROTOCOL_VERSION,
                ..Default::default()
            })),
        };
        tx.send(hello).await.map_err(err)?;
        let mut replies = v1::edge_ingest_client::EdgeIngestClient::new(channel)
            .stream(tokio_stream::wrappers::ReceiverStream::new(rx))
            .await
            .map_err(err)?
            .into_inner();
        let (acked, measuring) = (acked.clone(), measuring.clone());
        tasks.push(tokio::spawn(async move {
            let mut last = 0;
            while let Ok(Some(m)) = replies.message().await {
                if let Some(server_message::Msg::Ack(a)) = m.msg {
                    let new = a.highest_contiguous_sequence.saturating_sub(last);
                    last = a.highest_contiguous_sequence;
                    if measuring.load(Relaxed) {
                        acked.fetch_add(new, Relaxed);
                    }
                }
            }
        }));
        let mut stop = stop.clone();
        let period = Duration::from_secs_f64(1.0 / o.rate_hz);
        tasks.push(tokio::spawn(async move {
            // Nodes tick at the same instants, as soft triggers do.
            let mut tick = tokio::time::interval(period);
            tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
            let objects: Vec<v1::TrackedObject> =
                (0..o.objects_per_list).map(|i| object(n, i)).collect();
            for seq in 1_u64.. {
                tokio::select! {
                    _ = tick.tick() => {}
                    _ = stop.changed() => break,
                }
                let list = v1::ObjectList {
                    sequence: seq,
                    node_capture_unix_ns: crate::now_unix_ns(),
                    frame_id: "map".into(),
                    objects: objects.clone(),
                    ..Default::default()
                };
                let m = v1::NodeMessage {
                    msg: Some(node_message::Msg::ObjectList(list)),
                };
                if tx.send(m).await.is_err() {
                    break;
                }
            }
        }));
    }
    let latencies = Arc::new(LatencyHistogram::new());
    let (lat_tx, mut lat_rx) = tokio::sync::mpsc::unbounded_channel::<u64>();
    let connections = o.subscribers.div_ceil(SUBSCRIBERS_PER_CONNECTION);
    for c in 0..connections {
        let channel = tonic::transport::Endpoint::from_shared(url.clone())
            .map_err(err)?
            .connect()
            .await
            .map_err(err)?;
        let here = (o.subscribers - c * SUBSCRIBERS_PER_CONNECTION).min(SUBSCRIBERS_PER_CONNECTION);
        for k in 0..here {
            let index = c * SUBSCRIBERS_PER_CONNECTION + k;
            let filter = (o.subscriber_radius_m > 0.0).then(|| v1::WorldFilter {
                region: Some(v1::Region {
                    shape: Some(v1::region::Shape::Circle(v1::Circle {
                        center: Some(v1::Point2 {
                            x_m: f64::from(index % o.nodes) * 20.0 + 10.0,
                            y_m: 3.0,
                        }),
                        radius_m: o.subscriber_radius_m,
                    })),
                }),
                ..Default::default()
            });
            let mut client = v1::world_state_client::WorldStateClient::new(channel.clone());
            let (lat_tx, measuring, mut stop) = (lat_tx.clone(), measuring.clone(), stop.clone());
            let latencies = latencies.clone();
            tasks.push(tokio::spawn(async move {
                let Ok(r) = client
                    .subscribe(v1::SubscribeRequest {
                        max_rate_hz: o.subscriber_hz,
                        filter,
                        ..Default::default()
                    })
                    .await
                else {
                    return;
                };
                let mut stream = r.into_inner();
                let mut n = 0_u64;
                loop {
                    let m = tokio::select! {
                        m = stream.next() => m,
                        _ = stop.changed() => break,
                    };
                    let Some(Ok(snap)) = m else { break };
                    if measuring.load(Relaxed) {
                        latencies.add((crate::now_unix_ns() - snap.fusion_unix_ns) as f64 * 1e-6);
                        n += 1;
                    }
                }
                let _ = lat_tx.send(n);
            }));
        }
    }
    drop(lat_tx);
    let mut stop_wait = stop.clone();
    let _ = stop_wait.wait_for(|s| *s).await;
    let mut snapshots = 0;
    while let Some(n) = lat_rx.recv().await {
        snapshots += n;
    }
    for t in tasks {
        t.abort();
    }
    Ok((acked.load(Relaxed), latencies, snapshots))
}

/// Runs the load against a server at `addr` whose threads are named
/// `server_threads`; `cycles` yields its cycle times (ns) as they happen.
async fn measure(
    name: &str,
    addr: std::net::SocketAddr,
    o: LoadOptions,
    server_threads: &[&str],
    mut cycles: watch::Receiver<i64>,
    load: &tokio::runtime::Handle,
    storage: impl Fn() -> (usize, u64),
) -> Result<LoadReport, std::io::Error> {
    let measuring = Arc::new(AtomicBool::new(false));
    let (stop_tx, stop_rx) = watch::channel(false);
    let driver = load.spawn(drive(addr, o, measuring.clone(), stop_rx));
    tokio::time::sleep(WARMUP).await;
    measuring.store(true, Relaxed);
    let cpu0 = thread_cpu_s(server_threads);
    let started = Instant::now();
    let until = started + Duration::from_secs_f64(o.duration_s);
    let mut cycle_ms = Vec::new();
    let mut rss = vec![rss_mb()];
    let (mut queue_max, dropped0) = storage();
    let mut next_rss = started + RSS_EVERY;
    while Instant::now() < until {
        tokio::select! {
            r = cycles.changed() => {
                if r.is_err() { break; }
                cycle_ms.push(*cycles.borrow_and_update() as f64 * 1e-6);
            }
            () = tokio::time::sleep(Duration::from_millis(200)) => {}
        }
        if Instant::now() >= next_rss {
            rss.push(rss_mb());
            queue_max = queue_max.max(storage().0);
            next_rss += RSS_EVERY;
        }
    }
    let wall = started.elapsed().as_secs_f64();
    let cpu = thread_cpu_s(server_threads) - cpu0;
    rss.push(rss_mb()); // the last sample while under load
    measuring.store(false, Relaxed);
    let _ = stop_tx.send(true);
    let (acked, latencies, snapshots) = driver.await.map_err(err)??;
    cycle_ms.sort_by(f64::total_cmp);
    Ok(LoadReport {
        server: name.to_owned(),
        lists_per_s: acked as f64 / wall,
        objects_per_s: acked as f64 * f64::from(o.objects_per_list) / wall,
        cycle_p50_ms: percentile(&cycle_ms, 0.5),
        cycle_p99_ms: percentile(&cycle_ms, 0.99),
        latency_p50_ms: latencies.percentile(0.5),
        latency_p99_ms: latencies.percentile(0.99),
        snapshots_per_s: snapshots as f64 / wall,
        server_cores: cpu / wall,
        rss_mb: rss.iter().map(|r| r.0).collect(),
        rss_anon_mb: rss.iter().map(|r| r.1).collect(),
        storage_queue_max: queue_max,
        storage_dropped_batches: storage().1 - dropped0,
    })
}

fn runtime(name: &'static str) -> Result<tokio::runtime::Runtime, std::io::Error> {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .thread_name(name)
        .enable_all()
        .build()
}

/// Runs the load against corridor, then (unless `corridor_only`, for a
/// soak) against the raw baseline.
///
/// # Errors
/// When a server cannot start or a connection fails.
pub fn run(
    dir: &std::path::Path,
    o: LoadOptions,
    corridor_only: bool,
) -> Result<LoadBench, std::io::Error> {
    let load_rt = runtime("load-worker")?;
    let load = load_rt.handle().clone();

    // corridor
    let srv = runtime("srv-corridor")?;
    let mut text = format!(
        "[server]\ngrpc_addr = \"127.0.0.1:0\"\nhttp_addr = \"127.0.0.1:0\"\ndata_dir = \"{}\"\n\
         max_past_s = 60.0\n[fusion]\nstale_after_s = 1.0\n[storage]\nsample_every_cycles = {}\n\
         commit_interval_s = {}\n",
        dir.join("corridor").display(),
        o.sample_every_cycles,
        o.commit_interval_s
    );
    for n in 0..o.nodes {
        text.push_str(&format!(
            "[[node]]\nid = \"node-{n:03}\"\ntoken = \"{}\"\n",
            token(n)
        ));
    }
    let config = crate::config::ServerConfig::parse(&text).map_err(err)?;
    let server = srv.block_on(crate::start(config)).map_err(err)?;
    let (cycle_tx, cycle_rx) = watch::channel(0_i64);
    let mut world = server.shared.world.clone();
    srv.spawn(async move {
        while world.changed().await.is_ok() {
            let ns = world.borrow_and_update().fuse_ns;
            if cycle_tx.send(ns).is_err() {
                break;
            }
        }
    });
    let corridor = load_rt.block_on(measure(
        "corridor",
        server.grpc_addr,
        o,
        &["srv-corridor", "sqlx-sqlite"],
        cycle_rx,
        &load,
        {
            let shared = server.shared.clone();
            move || (shared.store.queue_depth(), shared.store.dropped())
        },
    ))?;
    srv.block_on(server.shutdown()).map_err(err)?;
    drop(srv);

    if corridor_only {
        return Ok(LoadBench {
            options: o,
            added_p99_latency_ms: f64::NAN,
            cpu_ratio: f64::NAN,
            baseline: None,
            corridor,
        });
    }
    // the raw tonic baseline
    let raw = runtime("srv-baseline")?;
    let (addr, cycles, stop) = raw.block_on(baseline::start(o))?;
    let baseline = load_rt.block_on(measure(
        "baseline",
        addr,
        o,
        &["srv-baseline"],
        cycles,
        &load,
        || (0, 0),
    ))?;
    let _ = stop.send(true);
    drop(raw);

    let cpu_ratio = if baseline.server_cores > 0.0 {
        corridor.server_cores / baseline.server_cores
    } else {
        f64::NAN
    };
    Ok(LoadBench {
        options: o,
        added_p99_latency_ms: corridor.latency_p99_ms - baseline.latency_p99_ms,
        cpu_ratio,
        corridor,
        baseline: Some(baseline),
    })
}

/// The raw tonic server: the same two services, no checks, no fusion, no
/// storage; every cycle re-publishes all nodes' newest objects.
mod baseline {
    use super::*;

    type Lists = Arc<std::sync::Mutex<std::collections::HashMap<String, Vec<v1::TrackedObject>>>>;

    struct Raw {
        lists: Lists,
        world: watch::Receiver<Arc<v1::WorldSnapshot>>,
    }

    type Out<T> = std::pin::Pin<Box<dyn tokio_stream::Stream<Item = Result<T, Status>> + Send>>;

    #[tonic::async_trait]
    impl v1::edge_ingest_server::EdgeIngest for Raw {
        type StreamStream = Out<v1::ServerMessage>;

        async fn stream(
            &self,
            request: Request<tonic::Streaming<v1::NodeMessage>>,
        ) -> Result<Response<Self::StreamStream>, Status> {
            let mut inbound = request.into_inner();
            let lists = self.lists.clone();
            let (tx, rx) = tokio::sync::mpsc::channel(16);
            tokio::spawn(async move {
                let mut node = String::new();
                while let Ok(Some(m)) = inbound.message().await {
                    match m.msg {
                        Some(node_message::Msg::Hello(h)) => {
                            node = h.node_id;
                            let welcome = v1::ServerMessage {
                                msg: Some(server_message::Msg::Welcome(v1::Welcome::default())),
                            };
                            let _ = tx.send(Ok(welcome)).await;
                        }
                        Some(node_message::Msg::ObjectList(l)) => {
                            let seq = l.sequence;
                            if let Ok(mut map) = lists.lock() {
                                map.insert(node.clone(), l.objects);
                            }
                            let ack = v1::ServerMessage {
                                msg: Some(server_message::Msg::Ack(v1::Ack {
                                    highest_contiguous_sequence: seq,
                                    ..Default::default()
                                })),
                            };
                            if tx.send(Ok(ack)).await.is_err() {
                                break;
                            }
                        }
                        _ => {}
                    }
                }
            });
            Ok(Response::new(Box::pin(
                tokio_stream::wrappers::ReceiverStream::new(rx),
            )))
        }
    }

    #[tonic::async_trait]
    impl v1::world_state_server::WorldState for Raw {
        async fn get_snapshot(
            &self,
            _: Request<v1::SnapshotRequest>,
        ) -> Result<Response<v1::WorldSnapshot>, Status> {
            Ok(Response::new((**self.world.borrow()).clone()))
        }

        type SubscribeStream = Out<v1::WorldSnapshot>;

        async fn subscribe(
            &self,
            request: Request<v1::SubscribeRequest>,
        ) -> Result<Response<Self::SubscribeStream>, Status> {
            let req = request.into_inner();
            let rate = req.max_rate_hz.max(0.1);
            let circle = match req.filter.and_then(|f| f.region).and_then(|r| r.shape) {
                Some(v1::region::Shape::Circle(c)) => {
                    let p = c.center.unwrap_or_default();
                    Some((p.x_m, p.y_m, c.radius_m))
                }
                _ => None,
            };
            let mut world = self.world.clone();
            let (tx, rx) = tokio::sync::mpsc::channel(1);
            tokio::spawn(async move {
                // The same pacing as corridor's Subscribe.
                let rest =
                    Duration::from_secs_f64(1.0 / rate).saturating_sub(Duration::from_millis(101));
                while world.changed().await.is_ok() {
                    let snap = {
                        let all = world.borrow_and_update();
                        v1::WorldSnapshot {
                            objects: all
                                .objects
                                .iter()
                                .filter(|o| {
                                    circle.is_none_or(|(x, y, r)| {
                                        o.state.is_some_and(|s| (s.x_m - x).hypot(s.y_m - y) <= r)
                                    })
                                })
                                .cloned()
                                .collect(),
                            stamp_unix_ns: all.stamp_unix_ns,
                            fusion_cycle: all.fusion_cycle,
                            fusion_unix_ns: all.fusion_unix_ns,
                            frame_id: all.frame_id.clone(),
                            ..Default::default()
                        }
                    };
                    if tx.send(Ok(snap)).await.is_err() {
                        break;
                    }
                    if !rest.is_zero() {
                        tokio::time::sleep(rest).await;
                        world.borrow_and_update();
                    }
                }
            });
            Ok(Response::new(Box::pin(
                tokio_stream::wrappers::ReceiverStream::new(rx),
            )))
        }

        async fn get_track_history(
            &self,
            _: Request<v1::TrackHistoryRequest>,
        ) -> Result<Response<v1::TrackHistory>, Status> {
            Err(Status::unimplemented("the baseline keeps no history"))
        }
    }

    /// Starts the baseline; (address, cycle times, stop).
    pub(super) async fn start(
        _o: LoadOptions,
    ) -> Result<
        (
            std::net::SocketAddr,
            watch::Receiver<i64>,
            watch::Sender<bool>,
        ),
        std::io::Error,
    > {
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await?;
        let addr = listener.local_addr()?;
        let lists: Lists = Arc::default();
        let (world_tx, world) = watch::channel(Arc::new(v1::WorldSnapshot::default()));
        let (cycle_tx, cycles) = watch::channel(0_i64);
        let (stop_tx, mut stop) = watch::channel(false);
        let raw_lists = lists.clone();
        let mut stop_cycle = stop.clone();
        tokio::spawn(async move {
            let mut tick = tokio::time::interval(Duration::from_millis(100));
            let mut cycle = 0;
            loop {
                tokio::select! {
                    _ = tick.tick() => {}
                    _ = stop_cycle.changed() => break,
                }
                let started = Instant::now();
                cycle += 1;
                let objects: Vec<v1::TrackedObject> = raw_lists
                    .lock()
                    .map(|m| m.values().flatten().cloned().collect())
                    .unwrap_or_default();
                let now = crate::now_unix_ns();
                let snap = v1::WorldSnapshot {
                    stamp_unix_ns: now,
                    fusion_cycle: cycle,
                    fusion_unix_ns: now,
                    frame_id: "map".into(),
                    objects,
                    ..Default::default()
                };
                world_tx.send_replace(Arc::new(snap));
                let _ = cycle_tx.send(i64::try_from(started.elapsed().as_nanos()).unwrap_or(0));
            }
        });
        let svc = Raw { lists, world };
        let world_svc = Raw {
            lists: svc.lists.clone(),
            world: svc.world.clone(),
        };
        tokio::spawn(async move {
            let _ = tonic::transport::Server::builder()
                .add_service(v1::edge_ingest_server::EdgeIngestServer::new(svc))
                .add_service(v1::world_state_server::WorldStateServer::new(world_svc))
                .serve_with_incoming_shutdown(
                    tokio_stream::wrappers::TcpListenerStream::new(listener),
                    async move {
                        let _ = stop.wait_for(|s| *s).await;
                    },
                )
                .await;
        });
        Ok((addr, cycles, stop_tx))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn latency_percentiles_come_from_fixed_bins() {
        let h = LatencyHistogram::new();
        assert!(h.percentile(0.5).abs() < 1e-12, "empty: 0");
        for ms in 1..=100 {
            h.add(f64::from(ms));
        }
        h.add(1e9); // beyond the last bin: counted there
        assert!(
            (h.percentile(0.5) - 51.0).abs() < 0.02,
            "{}",
            h.percentile(0.5)
        );
        assert!((h.percentile(0.99) - 100.0).abs() < 0.02);
        assert!((h.percentile(1.0) - 2000.005).abs() < 1e-9);
    }
}
