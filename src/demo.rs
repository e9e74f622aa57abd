//! `corridor demo` (and `cargo run --release` with no arguments): the center
//! server with its SQLite store and two edge agents, over real gRPC on
//! loopback, running a simulated scene in real time. Prints the addresses,
//! then a status line every few seconds, until Ctrl-C or `--duration`.

use std::io::Write;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::Ordering::Relaxed;
use std::time::Duration;

use anyhow::Context as _;
use corridor_edge_agent::config::{
    EdgeConfig, NodeSection, SimSource, SourceConfig, UplinkSection,
};
use corridor_edge_agent::{AgentStats, trigger};
use corridor_perception::geometry::Pose2;
use corridor_proto::v1;
use corridor_server::auth::Role;
use corridor_server::config::{ClientEntry, NodeEntry, ServerConfig, WallEntry, ZoneEntry};
use corridor_sim::site::Site;
use tokio::sync::watch;

/// A running agent: id, counters, task.
type Agent = (
    String,
    Arc<AgentStats>,
    tokio::task::JoinHandle<Result<(), corridor_edge_agent::AgentError>>,
);

/// What the demo runs.
#[derive(Debug, Clone)]
pub struct DemoOptions {
    pub scenario: String,
    pub seed: u64,
    /// Stop after this long (default: until Ctrl-C).
    pub duration: Option<Duration>,
    pub grpc_addr: SocketAddr,
    /// REST, `/metrics` and the dashboard.
    pub http_addr: SocketAddr,
    pub data_dir: PathBuf,
    /// Delay added to every list on its way to the server (experiments).
    pub inject_delay_ms: f64,
    pub inject_sd_ms: f64,
    pub status_every: Duration,
}

impl Default for DemoOptions {
    fn default() -> Self {
        Self {
            scenario: "nine-people".into(),
            seed: 1,
            duration: None,
            grpc_addr: ([127, 0, 0, 1], 50051).into(),
            http_addr: ([127, 0, 0, 1], 8080).into(),
            data_dir: PathBuf::from("corridor-data"),
            inject_delay_ms: 0.0,
            inject_sd_ms: 0.0,
            status_every: Duration::from_secs(5),
        }
    }
}

/// The tokens of one demo run: fresh from the system's random source.
#[derive(Debug, Clone)]
struct DemoTokens {
    nodes: Vec<String>,
    operator: String,
    robot: String,
}

impl DemoTokens {
    fn new(nodes: usize) -> anyhow::Result<Self> {
        let token =
            || corridor_server::auth::random_token().context("reading /dev/urandom for tokens");
        Ok(Self {
            nodes: (0..nodes).map(|_| token()).collect::<Result<_, _>>()?,
            operator: token()?,
            robot: token()?,
        })
    }
}

/// Coverage drawn for the demo's nodes: the range within which the
/// simulated nodes see people well (clusters keep enough returns).
const DEMO_COVERAGE_RADIUS_M: f64 = 14.0;

/// Segments drawn for a pillar's outline on the floor plan.
const PILLAR_SEGMENTS: usize = 12;

/// The server configuration of the demo: the site's nodes with fresh
/// tokens, one zone over each walkable area, the walls and pillars as the
/// floor plan.
fn server_config(site: &Site, options: &DemoOptions, tokens: &DemoTokens) -> ServerConfig {
    let mut config = ServerConfig::default();
    config.server.grpc_addr = options.grpc_addr;
    config.server.http_addr = options.http_addr;
    config.server.data_dir.clone_from(&options.data_dir);
    config.server.level_name.clone_from(&site.level_name);
    config.nodes = site
        .nodes
        .iter()
        .zip(&tokens.nodes)
        .map(|(n, token)| NodeEntry {
            id: n.id.clone(),
            token: token.clone(),
            token_sha256: String::new(),
            pose: Pose2 {
                x_m: n.x_m,
                y_m: n.y_m,
                yaw_rad: n.yaw_rad,
            },
            level: None,
            description: format!("simulated {} node", n.lidar),
            coverage_radius_m: DEMO_COVERAGE_RADIUS_M,
        })
        .collect();
    config.clients = vec![
        ClientEntry {
            id: "demo-operator".into(),
            role: Role::Operator,
            token: tokens.operator.clone(),
            token_sha256: String::new(),
        },
        ClientEntry {
            id: "demo-robot".into(),
            role: Role::Robot,
            token: tokens.robot.clone(),
            token_sha256: String::new(),
        },
    ];
    config.walls = site
        .walls
        .iter()
        .map(|w| WallEntry {
            from: w.from,
            to: w.to,
            level: None,
        })
        .chain(site.pillars.iter().flat_map(|p| {
            (0..PILLAR_SEGMENTS).map(move |k| {
                let at = |k: usize| {
                    let a = std::f64::consts::TAU * k as f64 / PILLAR_SEGMENTS as f64;
                    [
                        p.center[0] + p.radius_m * a.cos(),
                        p.center[1] + p.radius_m * a.sin(),
                    ]
                };
                WallEntry {
                    from: at(k),
                    to: at(k + 1),
                    level: None,
                }
            })
        }))
        .collect();
    config.zones = site
        .walkable
        .iter()
        .enumerate()
        .map(|(i, r)| ZoneEntry {
            id: format!("area-{}", i + 1),
            name: format!("walkable area {}", i + 1),
            level: None,
            polygon: vec![
                [r.min[0], r.min[1]],
                [r.max[0], r.min[1]],
                [r.max[0], r.max[1]],
                [r.min[0], r.max[1]],
            ],
            capacity: 0,
        })
        .collect();
    config
}

/// Runs the demo; lines go to `out`.
///
/// # Errors
/// The server cannot start (address in use, data directory not writable),
/// or an agent fails.
pub async fn run(options: DemoOptions, out: &mut (dyn Write + Send)) -> anyhow::Result<()> {
    let site = Site::hospital_hall();
    let tokens = DemoTokens::new(site.nodes.len())?;
    let config = server_config(&site, &options, &tokens);
    let server = corridor_server::start(config).await.with_context(|| {
        format!(
            "starting the server on {} and {} (another corridor running? try --grpc-addr 127.0.0.1:0 --http-addr 127.0.0.1:0)",
            options.grpc_addr, options.http_addr
        )
    })?;
    let addr = server.grpc_addr;
    let period_ns = EdgeConfig::default().period_ns();
    // scene time 0 at the demo's start, on a trigger instant
    let epoch = trigger::node_now_ns().div_euclid(period_ns) * period_ns;
    writeln!(
        out,
        "corridor demo: scene `{}` (seed {}), {} nodes, fusion {} Hz",
        options.scenario,
        options.seed,
        site.nodes.len(),
        server.shared.config.server.fusion_hz
    )?;
    writeln!(
        out,
        "  gRPC        http://{addr}   (health + reflection: grpcurl -plaintext {addr} list)"
    )?;
    let http = server.http_addr;
    writeln!(
        out,
        "  dashboard   http://{http}/#token={}   (REST http://{http}/api/v1, OpenAPI /api/v1/openapi.json, /metrics)",
        tokens.operator
    )?;
    writeln!(
        out,
        "  tokens      operator {} · robot {}   (fresh each run; send `authorization: Bearer <token>`)",
        tokens.operator, tokens.robot
    )?;
    writeln!(
        out,
        "  storage     {}",
        server.shared.config.database_path().display()
    )?;
    writeln!(out, "  scene epoch {epoch} (unix ns)")?;
    writeln!(out, "  Ctrl-C stops.")?;
    out.flush()?;

    let (stop_tx, stop_rx) = watch::channel(false);
    let mut agents = Vec::new();
    for (n, token) in site.nodes.iter().zip(&tokens.nodes) {
        let config = EdgeConfig {
            node: NodeSection {
                id: n.id.clone(),
                token: token.clone(),
                server: format!("http://{addr}"),
            },
            source: SourceConfig::Sim(SimSource {
                scenario: options.scenario.clone(),
                seed: options.seed,
                epoch_unix_ns: Some(epoch),
                ..SimSource::default()
            }),
            uplink: UplinkSection {
                inject_delay_ms: options.inject_delay_ms,
                inject_sd_ms: options.inject_sd_ms,
                ..UplinkSection::default()
            },
            ..EdgeConfig::default()
        };
        config.validate()?;
        let stats = Arc::new(AgentStats::default());
        let task = tokio::spawn(corridor_edge_agent::run(
            config,
            None,
            Arc::clone(&stats),
            stop_rx.clone(),
        ));
        agents.push((n.id.clone(), stats, task));
    }

    let started = tokio::time::Instant::now();
    let mut status = tokio::time::interval_at(started + options.status_every, options.status_every);
    let ctrl_c = tokio::signal::ctrl_c();
    tokio::pin!(ctrl_c);
    let end = async {
        match options.duration {
            Some(d) => tokio::time::sleep_until(started + d).await,
            None => std::future::pending().await,
        }
    };
    tokio::pin!(end);
    let mut failure = None;
    // the second the last status line shows: the closing one is not
    // printed twice when the run ends on a status tick
    let mut last_status_s = None;
    loop {
        tokio::select! {
            _ = status.tick() => {
                let elapsed = started.elapsed();
                writeln!(out, "{}", status_line(&server, &agents, elapsed))?;
                out.flush()?;
                last_status_s = Some(status_second(elapsed));
            }
            _ = &mut ctrl_c => break,
            () = &mut end => break,
            // an agent that stops early failed (it runs until told otherwise)
            i = first_finished(&agents) => {
                let (id, _, task) = agents.remove(i);
                failure = Some(match task.await {
                    Ok(Ok(())) => anyhow::anyhow!("agent {id} stopped"),
                    Ok(Err(e)) => anyhow::Error::new(e).context(format!("agent {id}")),
                    Err(e) => anyhow::anyhow!("agent {id} panicked: {e}"),
                });
                break;
            }
        }
    }
    let elapsed = started.elapsed();
    if last_status_s != Some(status_second(elapsed)) {
        writeln!(out, "{}", status_line(&server, &agents, elapsed))?;
    }
    let _ = stop_tx.send(true);
    for (id, _, task) in agents {
        match task.await {
            Ok(Ok(())) => {}
            Ok(Err(e)) => tracing::warn!(agent = %id, "stopped with: {e}"),
            Err(e) => tracing::warn!(agent = %id, "panicked: {e}"),
        }
    }
    server.shutdown().await.context("stopping the server")?;
    writeln!(out, "corridor demo: stopped; storage flushed")?;
    out.flush()?;
    match failure {
        Some(e) => Err(e),
        None => Ok(()),
    }
}

/// Resolves with the index of the first agent task that has finished.
async fn first_finished(agents: &[Agent]) -> usize {
    loop {
        if let Some(i) = agents.iter().position(|(_, _, t)| t.is_finished()) {
            return i;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

/// The whole second a status line shows for `elapsed`.
fn status_second(elapsed: Duration) -> u64 {
    elapsed.as_secs_f64().round() as u64
}

fn status_line(
    server: &corridor_server::RunningServer,
    agents: &[Agent],
    elapsed: Duration,
) -> String {
    let shared = &server.shared;
    let now = corridor_server::now_unix_ns();
    let statuses: Vec<v1::NodeStatus> = (0..shared.nodes.len())
        .map(|key| shared.node_status(key, now))
        .collect();
    let connected = statuses
        .iter()
        .filter(|s| s.state == v1::NodeState::Connected as i32)
        .count();
    let world = shared.world.borrow().clone();
    let mut line = format!(
        "[{:>5} s] nodes {connected}/{} · tracks {:>2} · fusion {:.2} ms",
        status_second(elapsed),
        statuses.len(),
        world.objects.len(),
        world.fuse_ns as f64 * 1e-6
    );
    for s in &statuses {
        let id = s.node.as_ref().map_or("?", |n| n.node_id.as_str());
        let d = s.delay.unwrap_or_default();
        line.push_str(&format!(
            " · {id}: delay {:.0}±{:.0} ms",
            d.mean_s * 1e3,
            d.sd_s * 1e3
        ));
        if let Some((_, st, _)) = agents.iter().find(|(a, _, _)| a == id) {
            let frame_ms = st.times.lock().map_or(0.0, |t| t.total_ms());
            line.push_str(&format!(
                ", {} objects, frame {frame_ms:.1} ms",
                st.objects.load(Relaxed)
            ));
            let skipped = st.frames_skipped.load(Relaxed);
            if skipped > 0 {
                line.push_str(&format!(" ({skipped} frames skipped)"));
            }
        }
    }
    line
}
