//! An edge agent against a real `corridor server` process: the server is
//! killed (SIGKILL) mid-stream and restarted on the same port and database;
//! the agent reconnects on its own and delivers the lists it buffered while
//! the server was down.

use std::process::{Child, Command};
use std::sync::Arc;
use std::sync::atomic::Ordering::Relaxed;
use std::time::{Duration, Instant};

use corridor_edge_agent::config::{EdgeConfig, NodeSection, UplinkSection};
use corridor_edge_agent::{AgentStats, run};
use corridor_proto::v1;
use corridor_proto::v1::fleet_client::FleetClient;
use corridor_proto::v1::world_state_client::WorldStateClient;

#[path = "common/proxy.rs"]
mod proxy;

const TOKEN: &str = "token-of-node-a";

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn start_server(config: &std::path::Path) -> Child {
    Command::new(env!("CARGO_BIN_EXE_corridor"))
        .arg("server")
        .arg("--config")
        .arg(config)
        .env("RUST_LOG", "warn")
        .spawn()
        .expect("the server starts")
}

/// Waits until the gRPC health check answers SERVING.
async fn wait_serving(addr: &str) {
    let until = Instant::now() + Duration::from_secs(60);
    loop {
        if let Ok(ch) = tonic::transport::Endpoint::from_shared(addr.to_owned())
            .unwrap()
            .connect()
            .await
        {
            let mut health = tonic_health::pb::health_client::HealthClient::new(ch);
            if let Ok(r) = health
                .check(tonic_health::pb::HealthCheckRequest::default())
                .await
                && r.into_inner().status == 1
            {
                return;
            }
        }
        assert!(Instant::now() < until, "server at {addr} not serving");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

/// The server configuration of these tests: node-a with [`TOKEN`].
fn server_toml(dir: &std::path::Path, port: u16) -> String {
    format!(
        "[server]\ngrpc_addr = \"127.0.0.1:{port}\"\nhttp_addr = \"127.0.0.1:0\"\ndata_dir = \"{}\"\n\n[[node]]\nid = \"node-a\"\ntoken = \"{TOKEN}\"\n",
        dir.join("data").display()
    )
}

/// A `corridor server` process on a free port, serving: (process, URL, config file).
async fn server_process(dir: &std::path::Path) -> (Child, String, std::path::PathBuf) {
    let port = free_port();
    let addr = format!("http://127.0.0.1:{port}");
    let config_path = dir.join("corridor.toml");
    std::fs::write(&config_path, server_toml(dir, port)).unwrap();
    let server = start_server(&config_path);
    wait_serving(&addr).await;
    (server, addr, config_path)
}

/// The server in this process on a free port.
async fn server_in_process(dir: &std::path::Path) -> corridor_server::RunningServer {
    let config = corridor_server::config::ServerConfig::parse(&server_toml(dir, 0)).unwrap();
    corridor_server::start(config).await.unwrap()
}

/// The server's `Fleet.ListNodes`.
async fn list_nodes(addr: &str) -> Vec<v1::NodeStatus> {
    FleetClient::connect(addr.to_owned())
        .await
        .unwrap()
        .list_nodes(v1::ListNodesRequest::default())
        .await
        .unwrap()
        .into_inner()
        .nodes
}

/// node-a's agent configuration for the server at `addr`.
fn node_a(addr: &str, token: &str) -> EdgeConfig {
    EdgeConfig {
        node: NodeSection {
            id: "node-a".into(),
            token: token.into(),
            server: addr.to_owned(),
        },
        ..EdgeConfig::default()
    }
}

async fn wait_for(what: &str, timeout: Duration, mut done: impl FnMut() -> bool) {
    let until = Instant::now() + timeout;
    while !done() {
        assert!(Instant::now() < until, "timed out waiting for {what}");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// Checks a database a killed (or stopped) server left: `PRAGMA
/// integrity_check` passes, and its newest track sample is this many ms older
/// than `kill_unix_ns`.
async fn stored_after_kill(path: &std::path::Path, kill_unix_ns: i64) -> f64 {
    use sqlx::Connection as _;
    let mut db = sqlx::SqliteConnection::connect_with(
        &sqlx::sqlite::SqliteConnectOptions::new().filename(path),
    )
    .await
    .unwrap();
    let (check,): (String,) = sqlx::query_as("PRAGMA integrity_check")
        .fetch_one(&mut db)
        .await
        .unwrap();
    assert_eq!(check, "ok");
    // (the newest samples are in the recent tier until the next compaction)
    let (newest,): (Option<i64>,) = sqlx::query_as(
        "SELECT MAX(m) FROM (SELECT MAX(last_unix_ns) AS m FROM track_chunks \
         UNION ALL SELECT MAX(last_unix_ns) FROM recent_chunks)",
    )
    .fetch_one(&mut db)
    .await
    .unwrap();
    db.close().await.unwrap();
    let newest = newest.expect("samples were stored before the kill");
    (kill_unix_ns - newest) as f64 * 1e-6
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_agent_reconnects_and_delivers_what_it_buffered() {
    let dir = tempfile::tempdir().unwrap();
    let (mut server, addr, config_path) = server_process(dir.path()).await;

    let config = EdgeConfig {
        uplink: UplinkSection {
            backoff_initial_s: 0.1,
            backoff_max_s: 0.4,
            ..UplinkSection::default()
        },
        ..node_a(&addr, TOKEN)
    };
    let stats = Arc::new(AgentStats::default());
    let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
    let agent = tokio::spawn(run(config, None, Arc::clone(&stats), stop_rx));
    let up = &stats.uplink;
    wait_for(
        "the first acknowledgements",
        Duration::from_secs(60),
        || up.acked_sequence.load(Relaxed) > 0 && up.lists_sent.load(Relaxed) >= 10,
    )
    .await;

    // kill -9 mid-stream; the agent keeps capturing and buffers
    let kill_unix_ns = corridor_server::now_unix_ns();
    server.kill().unwrap();
    server.wait().unwrap();
    let killed_at = Instant::now();
    // What the killed server left: an intact database missing at most the
    // batch that was being written.
    let loss_ms = stored_after_kill(&dir.path().join("data/corridor.db"), kill_unix_ns).await;
    eprintln!("kill -9: the newest stored sample is {loss_ms:.0} ms older than the kill");
    // One writer batch: up to a commit interval, plus a cycle and the commit.
    let batch_ms = corridor_server::store::COMMIT_INTERVAL_S * 1e3;
    assert!(
        loss_ms < batch_ms + 1_000.0,
        "{loss_ms} ms of samples lost (commit interval {batch_ms} ms)"
    );
    wait_for("the agent to notice", Duration::from_secs(10), || {
        !up.connected.load(Relaxed)
    })
    .await;
    tokio::time::sleep(Duration::from_millis(1500).saturating_sub(killed_at.elapsed())).await;
    let acked_before = up.acked_sequence.load(Relaxed);
    let buffered = up.buffered.load(Relaxed);
    assert!(
        buffered >= 10,
        "lists buffered while the server was down: {buffered}"
    );
    assert!(up.reconnects.load(Relaxed) >= 1);

    let mut server = start_server(&config_path);
    wait_serving(&addr).await;
    let last_before_restart = up.last_sequence.load(Relaxed);
    wait_for(
        "the buffered lists to be acknowledged by the new server",
        Duration::from_secs(30),
        || up.sessions.load(Relaxed) >= 2 && up.acked_sequence.load(Relaxed) >= last_before_restart,
    )
    .await;

    let c = up.snapshot();
    eprintln!("buffered while down: {buffered}; agent: {c:?}");
    assert!(c.acked_sequence > acked_before);
    assert_eq!(c.dropped_buffer_full, 0, "{c:?}");
    assert_eq!(c.dropped_too_old, 0, "{c:?}");
    // the new server holds every list the agent kept while it was down
    let nodes = list_nodes(&addr).await;
    let node = &nodes[0];
    assert_eq!(node.state, v1::NodeState::Connected as i32, "{node:?}");
    let counters = node.counters.unwrap();
    assert!(
        counters.lists_accepted >= buffered,
        "accepted {} after the restart, {buffered} were buffered",
        counters.lists_accepted
    );
    assert_eq!(counters.lists_rejected, 0, "{counters:?}");
    assert!(node.highest_contiguous_sequence >= last_before_restart);

    // A graceful stop (SIGTERM, as a service manager sends it) while the
    // agent streams: a clean exit, the last fusion cycles stored, and the
    // whole history in corridor.db (no write-ahead log left). First the new
    // server must be fusing fresh lists: the buffered ones it acknowledged
    // are too old to fuse, and a stop before the first fresh one would find
    // nothing newer stored than what the killed server wrote.
    let mut world = WorldStateClient::connect(addr.clone()).await.unwrap();
    let fused = Instant::now();
    while world
        .get_snapshot(v1::SnapshotRequest::default())
        .await
        .unwrap()
        .into_inner()
        .objects
        .is_empty()
    {
        assert!(
            fused.elapsed() < Duration::from_secs(30),
            "no fresh world after the restart"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    // ... for a few cycles (the newest of which only the stop's flush stores)
    tokio::time::sleep(Duration::from_millis(500)).await;
    let stop_unix_ns = corridor_server::now_unix_ns();
    let sent = Command::new("kill")
        .args(["-TERM", &server.id().to_string()])
        .status()
        .unwrap();
    assert!(sent.success());
    let exit = server.wait().unwrap();
    assert!(exit.success(), "SIGTERM: {exit:?}");
    let db = dir.path().join("data/corridor.db");
    assert!(
        !db.with_extension("db-wal").exists(),
        "a WAL left after a graceful stop"
    );
    let lag_ms = stored_after_kill(&db, stop_unix_ns).await;
    eprintln!("SIGTERM: the newest stored sample is {lag_ms:.0} ms older than the signal");
    assert!(
        lag_ms < 300.0,
        "{lag_ms} ms of samples not stored by a graceful stop"
    );
    stop_tx.send(true).unwrap();
    agent.await.unwrap().unwrap();
}

/// Through a link that delays and jitters every packet, is cut three times
/// and then goes half-dead (bytes in, nothing out), the agent delivers every
/// list it captured: the server sees no gap and refuses nothing, keepalive
/// notices the dead link, and the delay statistics see the link's delay.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_bad_link_delays_and_cuts_but_loses_no_list() {
    let dir = tempfile::tempdir().unwrap();
    let server = server_in_process(dir.path()).await;
    let proxy = proxy::Proxy::start(server.grpc_addr).await;
    proxy.set_delay(Duration::from_millis(60), Duration::from_millis(40));
    let config = EdgeConfig {
        uplink: UplinkSection {
            backoff_initial_s: 0.1,
            backoff_max_s: 0.4,
            keepalive_interval_s: 0.5,
            keepalive_timeout_s: 0.5,
            ..UplinkSection::default()
        },
        ..node_a(&proxy.url(), TOKEN)
    };
    let stats = Arc::new(AgentStats::default());
    let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
    let agent = tokio::spawn(run(config, None, Arc::clone(&stats), stop_rx));
    let up = &stats.uplink;
    wait_for("20 acknowledged lists", Duration::from_secs(60), || {
        up.acked_sequence.load(Relaxed) >= 20
    })
    .await;
    let direct = format!("http://{}", server.grpc_addr);
    let node = list_nodes(&direct).await.remove(0);
    let delay = node.delay.unwrap();
    // one way: 60 ms + U(0, 40) ms, plus the agent's own processing
    assert!(
        delay.mean_s > 0.06 && delay.mean_s < 0.5,
        "delay through the proxy: {delay:?}"
    );
    // The clock probes cross the same link both ways: the offset (0 here,
    // one machine) is found to within the jitter.
    let offset_ms = node.clock_offset.unwrap().offset_ns as f64 * 1e-6;
    assert!(offset_ms.abs() < 40.0, "clock offset {offset_ms} ms");

    for cut in 1..=3 {
        let sessions = up.sessions.load(Relaxed);
        proxy.cut();
        wait_for(
            &format!("a new session after cut {cut}"),
            Duration::from_secs(20),
            || up.sessions.load(Relaxed) > sessions,
        )
        .await;
        tokio::time::sleep(Duration::from_millis(500)).await;
    }
    // Half-dead: the open connection forwards nothing, new ones pass.
    let sessions = up.sessions.load(Relaxed);
    proxy.stall_open_connections();
    wait_for(
        "keepalive to give up on the stalled link and reconnect",
        Duration::from_secs(20),
        || up.sessions.load(Relaxed) > sessions,
    )
    .await;

    // Everything the agent captured is delivered.
    let last = up.last_sequence.load(Relaxed);
    wait_for(
        "every list up to the stall to be acknowledged",
        Duration::from_secs(30),
        || up.acked_sequence.load(Relaxed) >= last,
    )
    .await;
    let c = up.snapshot();
    let node = list_nodes(&direct).await.remove(0);
    let counters = node.counters.unwrap();
    eprintln!(
        "agent {c:?}\nserver {counters:?}\nproxy accepted {}",
        proxy.accepted()
    );
    assert!(c.sessions >= 5 && c.lists_resent > 0, "{c:?}");
    assert_eq!(
        c.dropped_buffer_full + c.dropped_too_old + c.rejected,
        0,
        "{c:?}"
    );
    assert_eq!(counters.gaps, 0, "{counters:?}");
    assert_eq!(counters.lists_rejected, 0, "{counters:?}");
    assert!(node.highest_contiguous_sequence >= last, "{node:?}");
    assert!(counters.lists_accepted >= last, "{counters:?}");

    stop_tx.send(true).unwrap();
    agent.await.unwrap().unwrap();
    server.shutdown().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_wrong_token_stops_the_agent_with_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let (mut server, addr, _) = server_process(dir.path()).await;
    let config = node_a(&addr, "not-the-token");
    let (_stop_tx, stop_rx) = tokio::sync::watch::channel(false);
    let err = tokio::time::timeout(
        Duration::from_secs(60),
        run(config, None, Arc::new(AgentStats::default()), stop_rx),
    )
    .await
    .expect("a refusal ends the agent")
    .unwrap_err();
    let text = err.to_string();
    assert!(text.contains("refused node `node-a`"), "{text}");
    assert!(
        text.contains("Unauthenticated") || text.contains("PermissionDenied"),
        "{text}"
    );
    server.kill().unwrap();
    server.wait().unwrap();
}

/// A recording of `frames` frames of the four-people scene.
fn recording(dir: &std::path::Path, frames: u64) -> std::path::PathBuf {
    use corridor_sim::render::{RenderOptions, Renderer};
    use corridor_sim::scenario::{ScenarioSpec, Scene};
    let scene = Scene::build(
        corridor_sim::site::Site::hospital_hall(),
        ScenarioSpec::named("four-people", 2).unwrap(),
    )
    .unwrap();
    let renderer = Renderer::new(scene, RenderOptions::default());
    let path = dir.join("scene.mcap");
    let file = std::io::BufWriter::new(std::fs::File::create(&path).unwrap());
    corridor_sim::record::record(&renderer, frames, file, |_| {}).unwrap();
    path
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_recording_replays_as_fast_as_possible_and_in_real_time() {
    let dir = tempfile::tempdir().unwrap();
    let mcap = recording(dir.path(), 30);
    let server = server_in_process(dir.path()).await;
    let addr = format!("http://{}", server.grpc_addr);
    let replay = |fast: bool| EdgeConfig {
        source: corridor_edge_agent::config::SourceConfig::Mcap(
            corridor_edge_agent::config::McapSource {
                path: mcap.clone(),
                site: None,
                site_node: None,
                as_fast_as_possible: fast,
                looped: false,
            },
        ),
        ..node_a(&addr, TOKEN)
    };
    let (_stop_tx, stop_rx) = tokio::sync::watch::channel(false);

    // as fast as possible: all 30 frames, the agent ends at the recording's end
    let stats = Arc::new(AgentStats::default());
    let started = Instant::now();
    tokio::time::timeout(
        Duration::from_secs(60),
        run(replay(true), None, Arc::clone(&stats), stop_rx.clone()),
    )
    .await
    .expect("the replay ends")
    .unwrap();
    let fast_s = started.elapsed().as_secs_f64();
    let c = stats.uplink.snapshot();
    assert_eq!(stats.frames.load(Relaxed), 30);
    assert_eq!(c.lists_sent, 30, "{c:?}");
    assert_eq!(c.acked_sequence, c.last_sequence, "{c:?}");
    assert!(
        stats.objects.load(Relaxed) >= 2,
        "people tracked in the replay"
    );

    // real time: 10 frames at the trigger, stamped with its instants
    let stats = Arc::new(AgentStats::default());
    let started = Instant::now();
    run(replay(false), Some(10), Arc::clone(&stats), stop_rx)
        .await
        .unwrap();
    let real_s = started.elapsed().as_secs_f64();
    assert_eq!(stats.uplink.snapshot().lists_sent, 10);
    assert!(
        real_s >= 0.9,
        "10 frames at 10 Hz take about a second: {real_s:.2} s"
    );
    eprintln!("30 frames as fast as possible: {fast_s:.2} s; 10 in real time: {real_s:.2} s");

    let nodes = list_nodes(&addr).await;
    let counters = nodes[0].counters.unwrap();
    assert_eq!(counters.lists_accepted, 40, "{counters:?}");
    assert_eq!(counters.lists_rejected, 0, "{counters:?}");
    // Each list says how long the node's perception took, on its monotonic
    // clock: not from the replay's stamps, which are set back by the
    // recording's length (3 s) when it goes as fast as possible.
    let processing = nodes[0].processing.unwrap();
    assert_eq!(processing.count, 40, "{processing:?}");
    assert!(
        processing.p50_s > 0.0 && processing.max_s < 1.0,
        "{processing:?}"
    );
    server.shutdown().await.unwrap();
}

/// `CORRIDOR_PYTHON` (with `onnx`) and `ORT_DYLIB_PATH`, as `scripts/test`
/// sets them; required in CI, else the test is skipped with a note.
fn onnx_tools() -> Option<(std::path::PathBuf, std::path::PathBuf)> {
    let python = std::env::var_os("CORRIDOR_PYTHON").map(std::path::PathBuf::from);
    let ort = std::env::var_os("ORT_DYLIB_PATH").map(std::path::PathBuf::from);
    match (python, ort) {
        (Some(p), Some(o)) => Some((p, o)),
        _ => {
            assert!(
                std::env::var_os("CI").is_none(),
                "CI must run the ONNX test: use scripts/test"
            );
            eprintln!("CORRIDOR_PYTHON or ORT_DYLIB_PATH not set: ONNX agent test skipped");
            None
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_agent_configured_with_onnx_detects_on_every_frame() {
    let Some((python, ort)) = onnx_tools() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let model = dir.path().join("yolo640.onnx");
    let out = Command::new(python)
        .arg(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/scripts/crosscheck/make_yolo_onnx.py"
        ))
        .arg(&model)
        .args(["--size", "640"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let server = server_in_process(dir.path()).await;
    let config = EdgeConfig {
        detector: corridor_edge_agent::config::DetectorSection::Onnx {
            model,
            runtime: Some(ort),
            yolo: corridor_edge_agent::detector::YoloConfig::default(),
        },
        ..node_a(&format!("http://{}", server.grpc_addr), TOKEN)
    };
    // `corridor edge --check` loads the model in a real session too
    let checked = corridor_edge_agent::check(&config).unwrap();
    assert!(
        checked.contains("yolo640.onnx (640×640 input)"),
        "{checked}"
    );
    let stats = Arc::new(AgentStats::default());
    let (_stop_tx, stop_rx) = tokio::sync::watch::channel(false);
    tokio::time::timeout(
        Duration::from_secs(120),
        run(config, Some(15), Arc::clone(&stats), stop_rx),
    )
    .await
    .expect("15 frames")
    .unwrap();
    let times = *stats.times.lock().unwrap();
    eprintln!("last frame with ONNX: {times:?}");
    assert!(times.detector_ms > 0.0, "{times:?}");
    assert_eq!(stats.frames.load(Relaxed), 15);
    let c = stats.uplink.snapshot();
    assert_eq!(c.acked_sequence, c.last_sequence, "{c:?}");
    server.shutdown().await.unwrap();
}
