//! `corridor`: the one binary. Parses the command line and hands over to the
//! workspace crates; no logic lives here.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context as _;
use clap::{Parser, Subcommand};
use corridor_perception::metrics;

/// Cooperative, delay-aware perception for hospital robots.
#[derive(Debug, Parser)]
#[command(name = "corridor", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run the whole system live on this machine (the default command): the
    /// server and two edge agents over gRPC on loopback, a simulated scene.
    Demo(DemoArgs),
    /// A sensor node: soft-triggered capture, local perception, uplink to
    /// the server (reconnects and resends on its own).
    Edge(EdgeArgs),
    /// A robot's view: the world state near a point, printed live (a Rust
    /// example client of WorldState: GetSnapshot, then Subscribe).
    Watch(WatchArgs),
    /// Tokens for nodes and clients: make one, or hash one for the config.
    #[command(subcommand)]
    Token(TokenCommand),
    /// List the gRPC services and methods of the corridor.v1 contract.
    Api,
    /// The center server: gRPC ingest, delay-aware fusion, world state,
    /// storage and occupancy (health and reflection served).
    Server(ServerArgs),
    /// Score any tracker's output against ground truth (precision, recall,
    /// Avg. DE, CLEAR MOT, IDF1; agrees with py-motmetrics).
    Metrics(MetricsArgs),
    /// The indoor scene simulator: record, inspect, export.
    #[command(subcommand)]
    Sim(SimCommand),
    /// Evaluations on simulated ground truth (the paper's tables).
    #[command(subcommand)]
    Eval(EvalCommand),
    /// Cluster one scan (PCD) and write a label per point, for checking
    /// against other tools.
    Cluster(ClusterArgs),
    /// Quick measurements with plots (criterion benches give the careful
    /// numbers: see BENCHMARKS.md).
    #[command(subcommand)]
    Bench(BenchCommand),
    /// Real recordings: ROS 1 bags and ROS 2 bags (MCAP or sqlite3).
    #[command(subcommand)]
    Bag(BagCommand),
}

#[derive(Debug, Subcommand)]
enum BagCommand {
    /// List a bag's topics: message type, count, rate, serialization.
    Info {
        /// A ROS 1 `.bag`, an `.mcap`, a `.db3`, or a rosbag2 directory.
        path: PathBuf,
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
}

#[derive(Debug, clap::Args)]
struct DemoArgs {
    /// Scene to simulate.
    #[arg(long, default_value = "nine-people")]
    scenario: String,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Stop after this many seconds (default: until Ctrl-C).
    #[arg(long)]
    duration: Option<f64>,
    /// The server's gRPC address (127.0.0.1:0 picks a free port).
    #[arg(long, default_value = "127.0.0.1:50051")]
    grpc_addr: std::net::SocketAddr,
    /// The dashboard, REST API and /metrics (127.0.0.1:0 picks a free port).
    #[arg(long, default_value = "127.0.0.1:8080")]
    http_addr: std::net::SocketAddr,
    /// Where the SQLite store lives.
    #[arg(long, default_value = "corridor-data")]
    data_dir: PathBuf,
    /// Add this network delay to every list (mean, ms) — see the
    /// compensation at work in the status lines.
    #[arg(long, default_value_t = 0.0)]
    inject_delay_ms: f64,
    #[arg(long, default_value_t = 0.0)]
    inject_sd_ms: f64,
    /// Seconds between status lines.
    #[arg(long, default_value_t = 5.0)]
    status_every: f64,
}

#[derive(Debug, clap::Args)]
struct WatchArgs {
    /// The server's gRPC address.
    #[arg(long, default_value = "http://127.0.0.1:50051")]
    server: String,
    /// Only objects within this circle, `x_m,y_m,radius_m` (map frame).
    #[arg(long, allow_hyphen_values = true)]
    region: Option<String>,
    /// Only these classes, comma-separated: person,bed,robot,unknown.
    #[arg(long)]
    classes: Option<String>,
    /// At most this many updates a second (0: every fusion cycle).
    #[arg(long, default_value_t = 2.0)]
    rate_hz: f64,
    /// Stop after this many updates.
    #[arg(long)]
    count: Option<u64>,
    /// Client token (robot or operator); default: $CORRIDOR_TOKEN.
    #[arg(long)]
    token: Option<String>,
    /// For an https:// server: the CA certificate (PEM) of its certificate.
    #[arg(long)]
    ca_pem: Option<PathBuf>,
}

#[derive(Debug, Subcommand)]
enum TokenCommand {
    /// A fresh random token and its SHA-256, for `token_sha256` in the
    /// server's configuration (the server then never holds the token).
    New,
    /// The SHA-256 of a token read from standard input.
    Hash,
}

#[derive(Debug, clap::Args)]
struct EdgeArgs {
    /// TOML configuration (see `edge-agent/src/config.rs` for every key).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Override `node.id`.
    #[arg(long)]
    node_id: Option<String>,
    /// Override `node.token`.
    #[arg(long)]
    token: Option<String>,
    /// Override `node.server` (e.g. http://127.0.0.1:50051).
    #[arg(long)]
    server: Option<String>,
    /// Override the simulated scenario / seed / scene epoch.
    #[arg(long)]
    scenario: Option<String>,
    #[arg(long)]
    seed: Option<u64>,
    #[arg(long)]
    epoch_unix_ns: Option<i64>,
    /// Override `uplink.inject_delay_ms` / `uplink.inject_sd_ms`.
    #[arg(long)]
    inject_delay_ms: Option<f64>,
    #[arg(long)]
    inject_sd_ms: Option<f64>,
    /// Replay this `corridor sim record` file instead of the live simulator.
    #[arg(long)]
    mcap: Option<PathBuf>,
    /// With --mcap: no pacing, recorded spacing kept.
    #[arg(long, requires = "mcap")]
    as_fast_as_possible: bool,
    /// With --mcap: start again at the end.
    #[arg(long, requires = "mcap")]
    r#loop: bool,
    /// Detect camera boxes with this YOLOv8-layout ONNX model (ONNX Runtime
    /// from ORT_DYLIB_PATH) instead of the simulator's detector model.
    #[arg(long)]
    onnx_model: Option<PathBuf>,
    /// Stop after this many frames (once they are acknowledged).
    #[arg(long)]
    frames: Option<u64>,
    /// Check the configuration (every key, the TLS files, the ONNX model,
    /// the source) and exit: prints what would run, or what is wrong;
    /// connects to nothing.
    #[arg(long)]
    check: bool,
}

#[derive(Debug, clap::Args)]
struct ServerArgs {
    /// TOML configuration (nodes, zones, fusion, storage); see
    /// `server/src/config.rs` for every key and its default.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Override `server.grpc_addr` (default 127.0.0.1:50051).
    #[arg(long)]
    grpc_addr: Option<std::net::SocketAddr>,
    /// Override `server.http_addr` (default 127.0.0.1:8080): REST, /metrics,
    /// the dashboard.
    #[arg(long)]
    http_addr: Option<std::net::SocketAddr>,
    /// Override `server.data_dir` (default ./corridor-data).
    #[arg(long)]
    data_dir: Option<PathBuf>,
    /// Override `fusion.compensation`: `delay-aware` (default) or `baseline`
    /// (the paper's: lists used as received).
    #[arg(long, value_parser = ["delay-aware", "baseline"])]
    fusion: Option<String>,
    /// Check the configuration (every key, and the TLS files) and exit:
    /// prints what would be served, or every problem found; opens no
    /// database and binds no port.
    #[arg(long)]
    check: bool,
}

#[derive(Debug, Subcommand)]
enum BenchCommand {
    /// Clustering time vs points, scan-pattern vs DBSCAN, on a simulated scan.
    Clustering {
        /// Point counts to measure.
        #[arg(
            long,
            value_delimiter = ',',
            default_value = "10000,20000,40000,60000,90000,120000"
        )]
        points: Vec<usize>,
        /// Runs per size (the median is reported).
        #[arg(long, default_value_t = 3)]
        repeats: usize,
        /// Write the plot here (SVG).
        #[arg(long)]
        svg: Option<PathBuf>,
        /// Write the timings here (JSON).
        #[arg(long)]
        json: Option<PathBuf>,
        #[arg(long, short)]
        quiet: bool,
    },
    /// The whole per-frame node pipeline (ROI, scan-pattern clustering,
    /// camera fusion, tracking) timed frame by frame on one thread over a
    /// simulated scenario: median, p99 and worst per stage (capture and the
    /// 2D detector excluded).
    Pipeline {
        /// four-people, nine-people or three-people-bed.
        #[arg(long, default_value = "nine-people")]
        scenario: String,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Which of the hall's nodes runs it.
        #[arg(long, default_value = "node-a")]
        node: String,
        #[arg(long, default_value_t = 600)]
        frames: u64,
        /// A setting of the node, as a key of a node TOML's `[perception]`
        /// table would give it (repeatable), e.g. `--perception
        /// local.large.partial_side_evidence=false`, to time one rule's cost
        /// against the defaults on the same frames.
        #[arg(long = "perception", value_name = "KEY=VALUE")]
        perception: Vec<String>,
        /// Write the timings here (JSON).
        #[arg(long)]
        json: Option<PathBuf>,
        #[arg(long, short)]
        quiet: bool,
    },
    /// Center server throughput: SQLite track samples/s, a 24 h occupancy
    /// query, ingest lists/s over gRPC on loopback.
    Server {
        /// Track samples to store.
        #[arg(long, default_value_t = 1_000_000)]
        samples: u64,
        /// Object lists (30 objects each) to stream.
        #[arg(long, default_value_t = 20_000)]
        lists: u64,
        /// Write the numbers here (JSON).
        #[arg(long)]
        json: Option<PathBuf>,
    },
    /// N nodes streaming and M subscribers reading over gRPC on loopback,
    /// against corridor and a raw tonic baseline in the same run.
    Load {
        #[arg(long, default_value_t = 64)]
        nodes: u32,
        #[arg(long, default_value_t = 10.0)]
        rate_hz: f64,
        #[arg(long, default_value_t = 30)]
        objects: u32,
        #[arg(long, default_value_t = 500)]
        subscribers: u32,
        #[arg(long, default_value_t = 10.0)]
        subscriber_hz: f64,
        /// Each subscriber asks for a circle this wide in one node's stretch
        /// (0: the whole world).
        #[arg(long, default_value_t = 10.0)]
        subscriber_radius_m: f64,
        /// Seconds measured per server (after 3 s of warm-up); 600 for a soak.
        #[arg(long, default_value_t = 20.0)]
        duration: f64,
        /// corridor stores the world every n-th fusion cycle
        /// (`storage.sample_every_cycles`; 1 = every cycle, the default).
        #[arg(long, default_value_t = 1)]
        sample_every_cycles: u32,
        /// corridor's storage writer commits at most this often, in seconds
        /// (`storage.commit_interval_s`; 0 = as soon as it is free).
        #[arg(long, default_value_t = corridor_server::store::COMMIT_INTERVAL_S)]
        commit_interval_s: f64,
        /// Only corridor, no baseline run (a soak: watch the RSS samples).
        #[arg(long)]
        corridor_only: bool,
        /// Write the numbers here (JSON).
        #[arg(long)]
        json: Option<PathBuf>,
    },
    /// Time an ONNX YOLOv8-layout detector on one camera-sized image
    /// (letterbox, inference, decode + NMS). Needs ORT_DYLIB_PATH.
    Detector {
        /// The model (`scripts/crosscheck/make_yolo_onnx.py` builds one).
        #[arg(long)]
        model: PathBuf,
        /// Detections to time (after two warm-up runs).
        #[arg(long, default_value_t = 50)]
        runs: usize,
        /// Camera image size, pixels.
        #[arg(long, default_value_t = 1280)]
        width: u32,
        #[arg(long, default_value_t = 720)]
        height: u32,
        /// Write the timings here (JSON).
        #[arg(long)]
        json: Option<PathBuf>,
        #[arg(long, short)]
        quiet: bool,
    },
}

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
enum ClusterMethodArg {
    /// The paper's hierarchical clustering considering the scanning pattern.
    Scanline,
    /// DBSCAN (scikit-learn's conventions).
    Dbscan,
}

#[derive(Debug, clap::Args)]
struct ClusterArgs {
    #[arg(long, value_enum, default_value = "scanline")]
    method: ClusterMethodArg,
    /// DBSCAN radius, metres.
    #[arg(long, default_value_t = 0.3)]
    eps: f64,
    /// DBSCAN minimum neighbourhood size (the point itself included).
    #[arg(long, default_value_t = 4)]
    min_pts: usize,
    /// LiDAR preset whose ring table the scan uses (helios32, vlp16, os64).
    #[arg(long, default_value = "helios32")]
    lidar: String,
    /// Input scan: PCD with fields x y z (and ring, for scanline), lidar frame.
    #[arg(long)]
    input: PathBuf,
    /// Output CSV: `index,label`, one line per input point, -1 = noise.
    #[arg(long)]
    labels: PathBuf,
}

#[derive(Debug, Subcommand)]
enum EvalCommand {
    /// Local perception per scenario, node and method (the paper's Table II).
    Local(EvalArgs),
    /// The over-segmentation before tracking, per scenario, node and method:
    /// the raw clusters and the candidates the shared candidate stage makes
    /// of them (what the paper's DBSCAN1 shows in Table II).
    Segmentation(SegmentationArgs),
    /// Cross-node fusion under network delay, baseline vs delay-aware (the
    /// paper's Table III).
    Delay {
        /// Mean one-way delays to evaluate, ms.
        #[arg(long, value_delimiter = ',', default_value = "50,100,150")]
        delay_ms: Vec<f64>,
        /// Standard deviation of the delay, ms.
        #[arg(long, default_value_t = 8.0)]
        sd_ms: f64,
        /// A fusion setting for both methods, as a `[fusion]` key of
        /// corridor.toml would give it (repeatable), e.g.
        /// `--fusion view_gate_m=0.7 --fusion person_velocity_memory_s=3`.
        #[arg(long = "fusion", value_name = "KEY=VALUE")]
        fusion: Vec<String>,
        /// Frames per block of the paired bootstrap that says whether each
        /// difference is beyond noise (blocks of consecutive frames, since
        /// neighbouring frames are not independent).
        #[arg(long, default_value_t = corridor_sim::paired::DEFAULT_BLOCK_FRAMES)]
        block_frames: usize,
        /// Also draw the table as an SVG: precision, recall and Avg. DE
        /// against the delay, both methods, one colour per scenario.
        #[arg(long)]
        svg: Option<PathBuf>,
        /// Let the bootstrap resample the seeds too (then blocks within each
        /// drawn seed), so that its interval holds the spread from scene to
        /// scene and not only frame noise within these scenes; wants a dozen
        /// seeds or more (e.g. `--seed 1-32`).
        #[arg(long)]
        bootstrap_seeds: bool,
        #[command(flatten)]
        common: EvalArgs,
    },
}

/// What every evaluation takes.
#[derive(Debug, clap::Args)]
struct EvalArgs {
    /// A scenario name, or `all`.
    #[arg(long, default_value = "all")]
    scenario: String,
    /// Frames per scenario.
    #[arg(long, default_value_t = 300)]
    frames: u64,
    /// Seeds, comma-separated, each a number or an inclusive range
    /// (`1,2,3`, `1-32`, `1-4,9`): with several, the table shows the mean
    /// over them and the JSON holds each seed's rows too.
    #[arg(long, value_delimiter = ',', default_value = "1", value_parser = parse_seed_span)]
    seed: Vec<std::ops::RangeInclusive<u64>>,
    /// Matching gate, metres.
    #[arg(long, default_value_t = metrics::DEFAULT_GATE_M)]
    gate: f64,
    #[command(flatten)]
    perception: PerceptionArgs,
    /// Also write the rows as JSON.
    #[arg(long)]
    json: Option<PathBuf>,
    /// No progress bar.
    #[arg(long, short)]
    quiet: bool,
    #[command(flatten)]
    bag: BagEvalArgs,
}

/// The simulated nodes' settings.
#[derive(Debug, clap::Args)]
struct PerceptionArgs {
    /// A setting of the simulated nodes, as a key of a node TOML's
    /// `[perception]` table would give it (repeatable), e.g.
    /// `--perception local.support_radius_m=0.25 --perception
    /// tracker.report_min_returns=11` (`eval segmentation` stops before
    /// tracking and refuses `tracker.*` keys). With --node-config, each
    /// node's own `[perception]` table is used instead.
    #[arg(long = "perception", value_name = "KEY=VALUE")]
    settings: Vec<String>,
}

/// What `eval segmentation` takes (a simulated scenario; no gate: a
/// detection is named by the actor most of its returns hit).
#[derive(Debug, clap::Args)]
struct SegmentationArgs {
    /// A scenario name, or `all`.
    #[arg(long, default_value = "all")]
    scenario: String,
    /// Frames per scenario.
    #[arg(long, default_value_t = 300)]
    frames: u64,
    /// Seeds, comma-separated, each a number or an inclusive range
    /// (`1,2,3`, `1-32`, `1-4,9`): with several, the table shows the mean
    /// over them and the JSON holds each seed's rows too.
    #[arg(long, value_delimiter = ',', default_value = "1", value_parser = parse_seed_span)]
    seed: Vec<std::ops::RangeInclusive<u64>>,
    #[command(flatten)]
    perception: PerceptionArgs,
    /// Also write the rows as JSON.
    #[arg(long)]
    json: Option<PathBuf>,
    /// No progress bar.
    #[arg(long, short)]
    quiet: bool,
}

/// The tables on a labelled recording instead of the simulator.
#[derive(Debug, clap::Args)]
struct BagEvalArgs {
    /// A node's `corridor edge` config with a `[source] kind = "bag"`
    /// section (topics, LiDAR model, cameras, classes, `[perception]`):
    /// one for `eval local`, one per node for `eval delay`. Evaluating on a
    /// recording is asked for by giving it.
    #[arg(long, requires = "labels")]
    node_config: Vec<PathBuf>,
    /// The bag to use instead of each config's `path`: one for all nodes,
    /// or one per `--node-config`.
    #[arg(long, requires = "node_config")]
    bag: Vec<PathBuf>,
    /// Ground truth in `map`: a `frame,id,x,y` CSV (as `corridor metrics`)
    /// or a CVAT XML export of BEV boxes; frame = scan index in the (first)
    /// node's bag.
    #[arg(long)]
    labels: Option<PathBuf>,
    /// CVAT only: metres per BEV pixel.
    #[arg(long)]
    bev_resolution_m: Option<f64>,
    /// CVAT only: map position of the BEV image's lower-left corner, `x,y`.
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    bev_origin_m: Option<Vec<f64>>,
    /// CVAT only: the labels to evaluate (default: all).
    #[arg(long, value_delimiter = ',')]
    label_classes: Option<Vec<String>>,
}

#[derive(Debug, Subcommand)]
enum SimCommand {
    /// Render a scenario into an MCAP recording (LiDAR scans, camera
    /// detections, calibration, ground truth).
    Record(RecordArgs),
    /// Summarise an MCAP recording: channels, counts, rates, scenario.
    Info {
        /// The recording.
        file: PathBuf,
    },
    /// Write one simulated scan as a PCD file (fields x y z intensity ring,
    /// lidar frame).
    ExportPcd(ExportPcdArgs),
    /// Draw one frame from above as SVG: floor plan, nodes, LiDAR returns,
    /// ground truth.
    Plot {
        #[command(flatten)]
        scene: SceneArgs,
        /// Frame index.
        #[arg(long, default_value_t = 0)]
        frame: u64,
        /// Output SVG file.
        #[arg(long)]
        out: PathBuf,
    },
}

/// Which scene to simulate.
#[derive(Debug, clap::Args)]
struct SceneArgs {
    /// A scenario of the paper: nine-people, four-people, three-people-bed.
    #[arg(long, default_value = "nine-people")]
    scenario: String,
    /// Override: number of people (each bed's pusher included).
    #[arg(long)]
    people: Option<usize>,
    /// Override: number of hospital beds (each pushed by a person).
    #[arg(long)]
    beds: Option<usize>,
    /// Override: number of delivery robots.
    #[arg(long)]
    robots: Option<usize>,
    /// Seed of everything random: routes, bodies, noise, detections.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Frame rate of the soft trigger.
    #[arg(long, default_value_t = 10.0)]
    rate_hz: f64,
    /// Site file (TOML, or JSON by extension): floor plan and nodes.
    /// Default: the built-in hospital hall with two nodes.
    #[arg(long)]
    site: Option<PathBuf>,
}

#[derive(Debug, clap::Args)]
struct RecordArgs {
    #[command(flatten)]
    scene: SceneArgs,
    /// Number of frames (at --rate-hz).
    #[arg(long, default_value_t = 600)]
    frames: u64,
    /// Output MCAP file.
    #[arg(long)]
    out: PathBuf,
    /// Also write the ground truth as `frame,id,x,y` CSV (for `corridor metrics`).
    #[arg(long)]
    gt_csv: Option<PathBuf>,
    /// No progress bar.
    #[arg(long, short)]
    quiet: bool,
}

#[derive(Debug, clap::Args)]
struct ExportPcdArgs {
    #[command(flatten)]
    scene: SceneArgs,
    /// Frame index.
    #[arg(long, default_value_t = 0)]
    frame: u64,
    /// Node id (default: the first node of the site).
    #[arg(long)]
    node: Option<String>,
    /// Output PCD file.
    #[arg(long)]
    out: PathBuf,
}

#[derive(Debug, clap::Args)]
struct MetricsArgs {
    /// Ground truth CSV: header `frame,id,x,y`, metres in the map frame.
    #[arg(long)]
    gt: PathBuf,
    /// Tracker output CSV, same columns.
    #[arg(long)]
    hyp: PathBuf,
    /// Matching gate in metres: farther pairs cannot match.
    #[arg(long, default_value_t = metrics::DEFAULT_GATE_M)]
    gate: f64,
    /// Also write the metrics as JSON to this file.
    #[arg(long)]
    json: Option<PathBuf>,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {}", error_text(&e));
            ExitCode::FAILURE
        }
    }
}

/// What `--check` calls the configuration it read.
fn config_name(path: Option<&std::path::Path>) -> String {
    path.map_or("the default configuration".into(), |p| {
        p.display().to_string()
    })
}

/// An error and its causes, each cause once: most of the workspace's errors
/// already say their cause (`reading corridor.toml: No such file …`), and
/// anyhow's `{:#}` would repeat it.
fn error_text(e: &anyhow::Error) -> String {
    let mut out = e.to_string();
    for cause in e.chain().skip(1) {
        let cause = cause.to_string();
        if !out.contains(&cause) {
            out = format!("{out}: {cause}");
        }
    }
    out
}

/// The most seeds one evaluation runs.
const MAX_SEEDS: u64 = 10_000;

/// One item of `--seed`: a seed, or an inclusive range `a-b`.
fn parse_seed_span(text: &str) -> Result<std::ops::RangeInclusive<u64>, String> {
    let (a, b) = text.split_once('-').unwrap_or((text, text));
    let number = |t: &str| {
        t.trim()
            .parse::<u64>()
            .map_err(|e| format!("{t:?} is not a seed (a whole number >= 0): {e}"))
    };
    let (a, b) = (number(a)?, number(b)?);
    if a > b {
        return Err(format!("the range {text} runs backwards"));
    }
    if b - a >= MAX_SEEDS {
        return Err(format!("{text} is more than {MAX_SEEDS} seeds"));
    }
    Ok(a..=b)
}

/// The seeds `--seed` names, in order; each once.
fn seed_list(spans: &[std::ops::RangeInclusive<u64>]) -> anyhow::Result<Vec<u64>> {
    let mut seeds = Vec::new();
    let mut seen = std::collections::HashSet::new();
    for span in spans {
        for s in span.clone() {
            anyhow::ensure!(
                seen.insert(s),
                "--seed names seed {s} twice (it would count twice in the mean)"
            );
            seeds.push(s);
        }
    }
    anyhow::ensure!(
        seeds.len() as u64 <= MAX_SEEDS,
        "--seed names {} seeds, more than {MAX_SEEDS}",
        seeds.len()
    );
    Ok(seeds)
}

/// Seeds as a person writes them: runs of consecutive seeds as `a-b`.
fn seeds_text(seeds: &[u64]) -> String {
    let mut parts: Vec<String> = Vec::new();
    let mut i = 0;
    while i < seeds.len() {
        let mut j = i;
        while j + 1 < seeds.len() && seeds[j + 1] == seeds[j] + 1 {
            j += 1;
        }
        parts.push(match j - i {
            0 => seeds[i].to_string(),
            1 => format!("{},{}", seeds[i], seeds[j]),
            _ => format!("{}-{}", seeds[i], seeds[j]),
        });
        i = j + 1;
    }
    parts.join(",")
}

/// With several seeds, says that the table is their mean.
fn print_seeds_header(seeds: &[u64]) {
    if seeds.len() > 1 {
        println!("mean over seeds {}", seeds_text(seeds));
    }
}

/// `{"rows": mean rows, "seeds": [...], "per_seed": [{"seed", "rows"}]}`
/// (one seed: `rows` alone, as before).
fn seeded_json<R: serde::Serialize>(
    rows: &[R],
    seeds: &[u64],
    runs: &[Vec<R>],
) -> serde_json::Value {
    if seeds.len() == 1 {
        return serde_json::json!({ "rows": rows });
    }
    let per_seed: Vec<serde_json::Value> = seeds
        .iter()
        .zip(runs)
        .map(|(s, r)| serde_json::json!({ "seed": s, "rows": r }))
        .collect();
    serde_json::json!({ "rows": rows, "seeds": seeds, "per_seed": per_seed })
}

/// Writes `value` as pretty JSON, the file named in any error.
fn write_json(path: &std::path::Path, value: &impl serde::Serialize) -> anyhow::Result<()> {
    std::fs::write(path, serde_json::to_string_pretty(value)? + "\n")
        .with_context(|| format!("writing {}", path.display()))
}

/// Logs to stderr; `RUST_LOG` picks the level (default: info).
fn init_logging() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .try_init();
}

/// The demo's own lines are the output; logs only say what goes wrong
/// (`RUST_LOG` overrides).
fn init_logging_quiet() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .try_init();
}

/// What `eval local|delay --node-config …` runs on: each node's bag source
/// (`--bag` replacing its path), and the labels by their extension (`.csv`
/// or CVAT `.xml`).
fn bag_eval_inputs(
    args: &BagEvalArgs,
) -> anyhow::Result<(
    Vec<corridor_edge_agent::eval_bag::BagNode>,
    corridor_sensor_io::labels::Labels,
)> {
    use corridor_edge_agent::config::{EdgeConfig, SourceConfig};
    use corridor_sensor_io::labels;
    anyhow::ensure!(
        args.bag.len() <= 1 || args.bag.len() == args.node_config.len(),
        "give one --bag for all nodes, or one per --node-config ({} bags, {} configs)",
        args.bag.len(),
        args.node_config.len()
    );
    let mut nodes = Vec::new();
    for (i, path) in args.node_config.iter().enumerate() {
        let config = EdgeConfig::load(path)?;
        let SourceConfig::Bag(mut source) = config.source else {
            anyhow::bail!(
                "{}: [source] must be kind = \"bag\" (topics, LiDAR model, cameras)",
                path.display()
            );
        };
        if let Some(bag) = args.bag.get(i).or(args.bag.first()) {
            source.path.clone_from(bag);
        }
        nodes.push(corridor_edge_agent::eval_bag::BagNode {
            source,
            node_id: config.node.id,
            perception: config.perception,
        });
    }
    let labels_path = args
        .labels
        .as_ref()
        .context("--labels is needed with --node-config")?;
    let text = std::fs::read_to_string(labels_path)
        .with_context(|| format!("reading {}", labels_path.display()))?;
    let table = if labels_path.extension().is_some_and(|e| e.eq_ignore_ascii_case("xml")) {
        let (Some(resolution_m), Some(&[x, y])) = (args.bev_resolution_m, args.bev_origin_m.as_deref()) else {
            anyhow::bail!("CVAT labels need --bev-resolution-m and --bev-origin-m X,Y (where the BEV images lie in map)");
        };
        let bev = labels::BevGeometry {
            resolution_m,
            origin_x_m: x,
            origin_y_m: y,
        };
        let keep = args.label_classes.as_deref();
        labels::from_cvat(&text, &bev, |c| keep.is_none_or(|k| k.iter().any(|w| w == c)))
    } else {
        labels::from_csv(&text)
    }
    .with_context(|| format!("in {}", labels_path.display()))?;
    Ok((nodes, table))
}

fn run_edge(args: EdgeArgs) -> anyhow::Result<()> {
    use corridor_edge_agent::config::{EdgeConfig, SourceConfig};
    let mut config = match &args.config {
        Some(path) => EdgeConfig::load(path)?,
        None => EdgeConfig::default(),
    };
    if let Some(v) = args.node_id {
        config.node.id = v;
    }
    if let Some(v) = args.token {
        config.node.token = v;
    }
    if let Some(v) = args.server {
        config.node.server = v;
    }
    if let Some(path) = args.mcap {
        config.source = SourceConfig::Mcap(corridor_edge_agent::config::McapSource {
            path,
            site: None,
            site_node: None,
            as_fast_as_possible: args.as_fast_as_possible,
            looped: args.r#loop,
        });
    }
    match &mut config.source {
        SourceConfig::Sim(sim) => {
            if let Some(v) = args.scenario {
                sim.scenario = v;
            }
            if let Some(v) = args.seed {
                sim.seed = v;
            }
            if let Some(v) = args.epoch_unix_ns {
                sim.epoch_unix_ns = Some(v);
            }
        }
        SourceConfig::Mcap(_) | SourceConfig::Bag(_) | SourceConfig::Lidar(_) => anyhow::ensure!(
            args.scenario.is_none() && args.seed.is_none() && args.epoch_unix_ns.is_none(),
            "--scenario, --seed and --epoch-unix-ns are for the simulator source, not a recording"
        ),
    }
    if let Some(model) = args.onnx_model {
        config.detector = corridor_edge_agent::config::DetectorSection::Onnx {
            model,
            runtime: None,
            yolo: corridor_edge_agent::detector::YoloConfig::default(),
        };
    }
    if let Some(v) = args.inject_delay_ms {
        config.uplink.inject_delay_ms = v;
    }
    if let Some(v) = args.inject_sd_ms {
        config.uplink.inject_sd_ms = v;
    }
    if args.check {
        let name = config_name(args.config.as_deref());
        println!("{name}: {}", corridor_edge_agent::check(&config)?);
        for warning in config.warnings() {
            println!("  warning: {warning}");
        }
        return Ok(());
    }
    config.validate()?;
    init_logging();
    let runtime = tokio::runtime::Runtime::new()?;
    runtime.block_on(async move {
        let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
        tokio::spawn(async move {
            let _ = tokio::signal::ctrl_c().await;
            let _ = stop_tx.send(true);
        });
        let stats = std::sync::Arc::new(corridor_edge_agent::AgentStats::default());
        let result =
            corridor_edge_agent::run(config, args.frames, std::sync::Arc::clone(&stats), stop_rx)
                .await;
        let c = stats.uplink.snapshot();
        eprintln!(
            "corridor edge: {} frames, {} lists sent ({} resent), acknowledged up to {}, dropped {} (buffer full) + {} (too old), {} reconnects",
            stats.frames.load(std::sync::atomic::Ordering::Relaxed),
            c.lists_sent,
            c.lists_resent,
            c.acked_sequence,
            c.dropped_buffer_full,
            c.dropped_too_old,
            c.reconnects
        );
        result
    })?;
    Ok(())
}

fn run(cli: Cli) -> anyhow::Result<ExitCode> {
    let command = match cli.command {
        Some(c) => c,
        // no arguments: the demo with its defaults
        None => Cli::parse_from(["corridor", "demo"])
            .command
            .expect("`demo` parses"),
    };
    Ok(match command {
        Command::Demo(args) => {
            init_logging_quiet();
            let duration = match args.duration {
                Some(d) if !(d.is_finite() && d > 0.0) => {
                    anyhow::bail!("--duration must be a positive number of seconds")
                }
                d => d.map(std::time::Duration::from_secs_f64),
            };
            anyhow::ensure!(
                args.status_every.is_finite() && args.status_every >= 0.1,
                "--status-every must be at least 0.1 s"
            );
            let options = corridor::demo::DemoOptions {
                scenario: args.scenario,
                seed: args.seed,
                duration,
                grpc_addr: args.grpc_addr,
                http_addr: args.http_addr,
                data_dir: args.data_dir,
                inject_delay_ms: args.inject_delay_ms,
                inject_sd_ms: args.inject_sd_ms,
                status_every: std::time::Duration::from_secs_f64(args.status_every),
            };
            let runtime = tokio::runtime::Runtime::new()?;
            let mut out = std::io::stdout();
            runtime.block_on(corridor::demo::run(options, &mut out))?;
            ExitCode::SUCCESS
        }
        Command::Edge(args) => {
            run_edge(args)?;
            ExitCode::SUCCESS
        }
        Command::Token(TokenCommand::New) => {
            let token = corridor_server::auth::random_token()?;
            let digest = corridor_server::auth::Secret::of(&token).to_hex();
            println!("token        {token}");
            println!(
                "token_sha256 \"{digest}\"   # for [[node]] or [[client]] in the server's configuration"
            );
            ExitCode::SUCCESS
        }
        Command::Token(TokenCommand::Hash) => {
            let mut line = String::new();
            std::io::stdin().read_line(&mut line)?;
            let token = line.trim_end_matches(['\r', '\n']);
            anyhow::ensure!(
                token.chars().count() >= corridor_server::auth::MIN_TOKEN_CHARS,
                "a token has at least {} characters",
                corridor_server::auth::MIN_TOKEN_CHARS
            );
            println!("{}", corridor_server::auth::Secret::of(token).to_hex());
            ExitCode::SUCCESS
        }
        Command::Watch(args) => {
            anyhow::ensure!(
                args.rate_hz.is_finite() && args.rate_hz >= 0.0,
                "--rate-hz must be a number >= 0"
            );
            let options = corridor::watch::WatchOptions {
                server: args.server,
                region: args
                    .region
                    .as_deref()
                    .map(corridor::watch::parse_region)
                    .transpose()?,
                classes: args
                    .classes
                    .as_deref()
                    .map(corridor::watch::parse_classes)
                    .transpose()?
                    .unwrap_or_default(),
                rate_hz: args.rate_hz,
                count: args.count,
                connect_timeout: std::time::Duration::from_secs(5),
                token: args
                    .token
                    .or_else(|| std::env::var("CORRIDOR_TOKEN").ok())
                    .filter(|t| !t.is_empty()),
                ca_pem: args.ca_pem,
            };
            let runtime = tokio::runtime::Runtime::new()?;
            let mut out = std::io::stdout();
            runtime.block_on(corridor::watch::run(options, &mut out))?;
            ExitCode::SUCCESS
        }
        Command::Server(args) => {
            let mut config = match &args.config {
                Some(path) => corridor_server::config::ServerConfig::load(path)?,
                None => corridor_server::config::ServerConfig::default(),
            };
            if let Some(a) = args.grpc_addr {
                config.server.grpc_addr = a;
            }
            if let Some(a) = args.http_addr {
                config.server.http_addr = a;
            }
            if let Some(d) = args.data_dir {
                config.server.data_dir = d;
            }
            if let Some(f) = args.fusion.as_deref() {
                config.fusion.compensation = match f {
                    "baseline" => corridor_perception::fusion::Compensation::Baseline,
                    _ => corridor_perception::fusion::Compensation::DelayAware,
                };
            }
            if args.check {
                let summary = corridor_server::check(&config)?;
                println!("{}: {summary}", config_name(args.config.as_deref()));
                for warning in config.warnings() {
                    println!("  warning: {warning}");
                }
                return Ok(ExitCode::SUCCESS);
            }
            init_logging();
            corridor_server::run_blocking(config)?;
            ExitCode::SUCCESS
        }
        Command::Api => {
            for service in corridor_proto::services() {
                println!("{}", service.name);
                for m in service.methods {
                    let kind = match (m.client_streaming, m.server_streaming) {
                        (true, true) => "bidirectional stream",
                        (false, true) => "server stream",
                        (true, false) => "client stream",
                        (false, false) => "unary",
                    };
                    println!("  {:<16} {kind}", m.name);
                }
            }
            ExitCode::SUCCESS
        }
        Command::Metrics(args) => {
            run_metrics(&args)?;
            ExitCode::SUCCESS
        }
        Command::Sim(cmd) => {
            run_sim(cmd)?;
            ExitCode::SUCCESS
        }
        Command::Bench(BenchCommand::Pipeline {
            scenario,
            seed,
            node,
            frames,
            perception,
            json,
            quiet,
        }) => {
            anyhow::ensure!(frames >= 1, "--frames must be at least 1");
            let settings = perception_section(&perception)?;
            let bar = progress_bar(quiet, 2 * frames, "frames rendered, then processed")?;
            let b = corridor_edge_agent::bench::pipeline_timings(
                &scenario,
                seed,
                &node,
                frames,
                &settings,
                |k| bar.set_position(k),
            )?;
            bar.finish_and_clear();
            println!(
                "{scenario} seed {seed}, {node}: {frames} frames, {:.0} returns ({:.0} in the ROI), {:.1} tracks a frame",
                b.points_per_frame, b.points_in_roi_per_frame, b.objects_per_frame
            );
            println!(
                "{:<36} {:>9} {:>9} {:>9}",
                "stage", "median ms", "p99 ms", "max ms"
            );
            for (name, s) in [
                ("ROI + clustering + candidates", b.lidar),
                ("camera fusion (ground contact)", b.camera_fusion),
                ("tracking", b.tracking),
                ("whole pipeline", b.total),
            ] {
                println!(
                    "{name:<36} {:>9.3} {:>9.3} {:>9.3}",
                    s.median_ms, s.p99_ms, s.max_ms
                );
            }
            let target_ms = corridor_edge_agent::bench::PIPELINE_P99_TARGET_MS;
            println!(
                "target: whole pipeline < {target_ms} ms p99 single-threaded: {}",
                if b.total.p99_ms < target_ms {
                    "met"
                } else {
                    "NOT met"
                }
            );
            if let Some(path) = json {
                write_json(&path, &b)?;
            }
            ExitCode::SUCCESS
        }
        Command::Bench(BenchCommand::Clustering {
            points,
            repeats,
            svg,
            json,
            quiet,
        }) => {
            let bar = progress_bar(quiet, points.len() as u64, "sizes")?;
            let t = corridor_sim::bench::clustering_timings(&points, repeats, |k| {
                bar.set_position(k as u64)
            });
            bar.finish_and_clear();
            println!(
                "{:>8} {:>16} {:>12} {:>7}",
                "points", "scan-pattern ms", "DBSCAN ms", "ratio"
            );
            for r in &t {
                println!(
                    "{:>8} {:>16.2} {:>12.2} {:>6.1}x",
                    r.points,
                    r.scan_pattern_ms,
                    r.dbscan_ms,
                    r.dbscan_ms / r.scan_pattern_ms
                );
            }
            if let Some(path) = svg {
                std::fs::write(&path, corridor_sim::bench::timings_svg(&t))
                    .with_context(|| format!("writing {}", path.display()))?;
            }
            if let Some(path) = json {
                write_json(&path, &t)?;
            }
            ExitCode::SUCCESS
        }
        Command::Bench(BenchCommand::Load {
            nodes,
            rate_hz,
            objects,
            subscribers,
            subscriber_hz,
            subscriber_radius_m,
            duration,
            sample_every_cycles,
            commit_interval_s,
            corridor_only,
            json,
        }) => {
            anyhow::ensure!(
                sample_every_cycles >= 1,
                "--sample-every-cycles must be at least 1"
            );
            let max_commit_s = corridor_server::store::MAX_COMMIT_INTERVAL_S;
            anyhow::ensure!(
                commit_interval_s.is_finite() && (0.0..=max_commit_s).contains(&commit_interval_s),
                "--commit-interval-s must be in [0, {max_commit_s}]"
            );
            anyhow::ensure!((1..=1000).contains(&nodes), "--nodes must be in 1..=1000");
            anyhow::ensure!(
                rate_hz.is_finite() && rate_hz > 0.0 && rate_hz <= 100.0,
                "--rate-hz must be in (0, 100]"
            );
            anyhow::ensure!(
                subscriber_hz.is_finite() && subscriber_hz > 0.0,
                "--subscriber-hz must be > 0"
            );
            anyhow::ensure!(
                duration.is_finite() && duration >= 1.0,
                "--duration must be at least 1 s"
            );
            let dir = tempfile::tempdir().context("a scratch folder")?;
            let options = corridor_server::load::LoadOptions {
                nodes,
                rate_hz,
                objects_per_list: objects,
                subscribers,
                subscriber_hz,
                subscriber_radius_m,
                duration_s: duration,
                sample_every_cycles,
                commit_interval_s,
            };
            eprintln!(
                "corridor bench load: {nodes} nodes x {rate_hz} Hz x {objects} objects, {subscribers} subscribers; {duration} s against corridor{} ...",
                if corridor_only {
                    ""
                } else {
                    ", then as long against the raw tonic baseline"
                }
            );
            let b = corridor_server::load::run(dir.path(), options, corridor_only)?;
            print!("{}", b.render());
            if let Some(path) = json {
                write_json(&path, &b)?;
            }
            ExitCode::SUCCESS
        }
        Command::Bench(BenchCommand::Server {
            samples,
            lists,
            json,
        }) => {
            let dir = tempfile::tempdir().context("a scratch folder")?;
            let runtime = tokio::runtime::Runtime::new()?;
            eprintln!(
                "corridor bench server: {samples} samples, 24 h of occupancy, {lists} lists ..."
            );
            let b = runtime.block_on(corridor_server::bench::run(dir.path(), samples, lists))?;
            print!("{}", b.render());
            if let Some(path) = json {
                write_json(&path, &b)?;
            }
            ExitCode::SUCCESS
        }
        Command::Bench(BenchCommand::Detector {
            model,
            runs,
            width,
            height,
            json,
            quiet,
        }) => {
            use corridor_edge_agent::detector::{DetectorBench, Image, OnnxYolo, YoloConfig};
            let mut det = OnnxYolo::load(None, &model, YoloConfig::default())?;
            // A grey frame with one bright red "person" block.
            let mut image = Image::new(width, height);
            for (i, px) in image.rgb.chunks_exact_mut(3).enumerate() {
                let (x, y) = (i as u32 % width, i as u32 / width);
                let inside = (width / 3..width / 3 + width / 8).contains(&x)
                    && (height / 3..height / 3 + height / 4).contains(&y);
                px.copy_from_slice(if inside { &[255, 0, 0] } else { &[90, 90, 90] });
            }
            let bar = progress_bar(quiet, runs as u64, "detections")?;
            let b = DetectorBench::measure(&mut det, &image, runs, |k| bar.set_position(k as u64))?;
            bar.finish_and_clear();
            print!("{}", b.render());
            if let Some(path) = json {
                write_json(&path, &b)?;
            }
            ExitCode::SUCCESS
        }
        Command::Bag(BagCommand::Info { path, json }) => {
            let bag = corridor_sensor_io::Bag::open(&path)?;
            let info = bag.info()?;
            if json {
                println!("{}", serde_json::to_string_pretty(&info)?);
            } else {
                print!("{info}");
            }
            ExitCode::SUCCESS
        }
        Command::Cluster(args) => {
            run_cluster(&args)?;
            ExitCode::SUCCESS
        }
        Command::Eval(EvalCommand::Local(EvalArgs {
            gate,
            json,
            quiet,
            bag,
            perception,
            ..
        })) if !bag.node_config.is_empty() => {
            refuse_perception_with_bags(&perception)?;
            let (nodes, labels) = bag_eval_inputs(&bag)?;
            anyhow::ensure!(
                nodes.len() == 1,
                "eval local scores one node: give one --node-config (and labels of what it sees)"
            );
            let n = &nodes[0];
            let bar = progress_bar(
                quiet,
                labels.keys().next_back().map_or(0, |l| l + 1),
                "scans",
            )?;
            let rows = corridor_edge_agent::eval_bag::eval_bag(
                &n.source,
                &n.node_id,
                &n.perception,
                &labels,
                gate,
                |k| bar.set_position(k),
            )?;
            bar.finish_and_clear();
            print!("{}", corridor_sim::eval::render_local_table(&rows));
            if let Some(path) = json {
                write_json(&path, &serde_json::json!({ "rows": rows }))?;
            }
            ExitCode::SUCCESS
        }
        Command::Eval(EvalCommand::Local(EvalArgs {
            scenario,
            frames,
            seed,
            gate,
            json,
            quiet,
            perception,
            ..
        })) => {
            let seed = seed_list(&seed)?;
            let node = perception_settings(&perception)?;
            let scenarios = scenario_names(scenario);
            let site = corridor_sim::site::Site::hospital_hall();
            let per_seed = scenarios.len() * site.nodes.len();
            let runs = over_seeds(&seed, per_seed, quiet, |s, progress| {
                corridor_sim::eval::eval_local(
                    &site,
                    &scenarios,
                    frames,
                    s,
                    gate,
                    &node,
                    |done, _| progress(done),
                )
            })?;
            let rows = corridor_sim::eval::mean_local_rows(&runs);
            print_seeds_header(&seed);
            print!("{}", corridor_sim::eval::render_local_table(&rows));
            if let Some(path) = json {
                write_json(&path, &seeded_json(&rows, &seed, &runs))?;
            }
            ExitCode::SUCCESS
        }
        Command::Eval(EvalCommand::Segmentation(SegmentationArgs {
            scenario,
            frames,
            seed,
            perception,
            json,
            quiet,
        })) => {
            let seed = seed_list(&seed)?;
            // it stops before tracking: a tracker key would change nothing
            if let Some(key) = perception
                .settings
                .iter()
                .find(|s| s.trim_start().starts_with("tracker."))
            {
                anyhow::bail!(
                    "--perception {key}: eval segmentation stops before tracking, so tracker.* \
                     keys change nothing (eval local and eval delay take them)"
                );
            }
            let node = perception_settings(&perception)?;
            let scenarios = scenario_names(scenario);
            let site = corridor_sim::site::Site::hospital_hall();
            let per_seed = scenarios.len() * site.nodes.len();
            let runs = over_seeds(&seed, per_seed, quiet, |s, progress| {
                corridor_sim::eval_segmentation::eval_segmentation(
                    &site,
                    &scenarios,
                    frames,
                    s,
                    &node.local,
                    |done, _| progress(done),
                )
            })?;
            let rows = corridor_sim::eval_segmentation::mean_segmentation_rows(&runs);
            print_seeds_header(&seed);
            print!(
                "{}",
                corridor_sim::eval_segmentation::render_segmentation_table(&rows)
            );
            if let Some(path) = json {
                write_json(&path, &seeded_json(&rows, &seed, &runs))?;
            }
            ExitCode::SUCCESS
        }
        Command::Eval(EvalCommand::Delay {
            delay_ms,
            sd_ms,
            fusion,
            block_frames,
            svg,
            bootstrap_seeds,
            common:
                EvalArgs {
                    scenario,
                    frames,
                    seed,
                    gate,
                    perception,
                    json,
                    quiet,
                    bag,
                },
        }) => {
            anyhow::ensure!(
                delay_ms
                    .iter()
                    .chain([&sd_ms])
                    .all(|d| d.is_finite() && *d >= 0.0),
                "delays must be finite and >= 0 ms"
            );
            anyhow::ensure!(block_frames >= 1, "--block-frames must be at least 1");
            let seed = seed_list(&seed)?;
            anyhow::ensure!(
                !bootstrap_seeds || (bag.node_config.is_empty() && seed.len() >= 2),
                "--bootstrap-seeds resamples the simulated scenes: give several seeds (a dozen or \
                 more, e.g. --seed 1-32), and no --node-config (a recording is one scene)"
            );
            let bootstrap = corridor_sim::paired::Bootstrap {
                block_frames,
                over_seeds: bootstrap_seeds,
                ..corridor_sim::paired::Bootstrap::default()
            };
            let fusion = fusion_settings(&fusion)?;
            if !bag.node_config.is_empty() {
                refuse_perception_with_bags(&perception)?;
                let (nodes, labels) = bag_eval_inputs(&bag)?;
                let eval = corridor_sim::eval_delay::DelayEval {
                    scenarios: Vec::new(),
                    delays_ms: delay_ms,
                    sd_ms,
                    frames: 0,
                    seed: seed[0],
                    gate_m: gate,
                    fusion,
                    // each node's own [perception] runs its bag
                    node: corridor_sim::eval::NodeSettings::default(),
                };
                let bar = progress_bar(quiet, nodes.len() as u64, "nodes")?;
                let cells =
                    corridor_edge_agent::eval_bag::eval_delay_bags(&nodes, &labels, &eval, |n| {
                        bar.set_position(n as u64);
                    })?;
                bar.finish_and_clear();
                let rows = corridor_sim::eval_delay::rows_of(&cells);
                let comparisons = print_delay_tables(&rows, &[cells], &bootstrap);
                write_delay_svg(svg.as_deref(), &rows)?;
                if let Some(path) = json {
                    write_json(
                        &path,
                        &serde_json::json!({ "rows": rows, "comparisons": comparisons }),
                    )?;
                }
                return Ok(ExitCode::SUCCESS);
            }
            let mut eval = corridor_sim::eval_delay::DelayEval {
                scenarios: scenario_names(scenario),
                delays_ms: delay_ms,
                sd_ms,
                frames,
                seed: seed[0],
                gate_m: gate,
                fusion,
                node: perception_settings(&perception)?,
            };
            let site = corridor_sim::site::Site::hospital_hall();
            let per_seed = eval.scenarios.len() as u64;
            let bar = progress_bar(quiet, per_seed * seed.len() as u64, "scenarios x seeds")?;
            let mut runs = Vec::new();
            for (k, &s) in seed.iter().enumerate() {
                eval.seed = s;
                runs.push(corridor_sim::eval_delay::eval_delay(
                    &site,
                    &eval,
                    |done, _| {
                        bar.set_position(k as u64 * per_seed + done as u64);
                    },
                )?);
            }
            bar.finish_and_clear();
            let seed_rows: Vec<_> = runs
                .iter()
                .map(|c| corridor_sim::eval_delay::rows_of(c))
                .collect();
            let rows = corridor_sim::eval_delay::mean_delay_rows(&seed_rows);
            print_seeds_header(&seed);
            let comparisons = print_delay_tables(&rows, &runs, &bootstrap);
            write_delay_svg(svg.as_deref(), &rows)?;
            if let Some(path) = json {
                let mut v = seeded_json(&rows, &seed, &seed_rows);
                v["comparisons"] = serde_json::to_value(&comparisons)?;
                write_json(&path, &v)?;
            }
            ExitCode::SUCCESS
        }
    })
}

/// Writes Table III's picture to `path`, if given.
fn write_delay_svg(
    path: Option<&std::path::Path>,
    rows: &[corridor_sim::eval_delay::DelayRow],
) -> anyhow::Result<()> {
    if let Some(path) = path {
        std::fs::write(path, corridor_sim::plot::table3_svg(rows))
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}

/// Prints Table III (`rows`, the mean over seeds) and under it whether
/// each difference between the methods is beyond noise (from each seed's
/// cells); returns those comparisons.
fn print_delay_tables(
    rows: &[corridor_sim::eval_delay::DelayRow],
    seeds: &[Vec<corridor_sim::eval_delay::DelayCell>],
    bootstrap: &corridor_sim::paired::Bootstrap,
) -> Vec<corridor_sim::paired::Comparison> {
    print!("{}", corridor_sim::eval_delay::render_delay_table(rows));
    let comparisons = corridor_sim::paired::compare_methods(seeds, bootstrap);
    println!();
    print!(
        "{}",
        corridor_sim::paired::render_comparisons(&comparisons, bootstrap)
    );
    comparisons
}

/// The defaults of a config table with `KEY=VALUE` overrides, read as the
/// table of a config file is (unknown keys and bad values are errors that
/// name `flag`).
fn table_settings<T: serde::de::DeserializeOwned>(
    flag: &str,
    overrides: &[String],
) -> anyhow::Result<T> {
    let mut table = String::new();
    for o in overrides {
        let Some((key, value)) = o.split_once('=') else {
            anyhow::bail!("{flag} takes KEY=VALUE, not `{o}`");
        };
        table.push_str(&format!("{} = {}\n", key.trim(), value.trim()));
    }
    toml::from_str(&table).map_err(|e| anyhow::anyhow!("{flag}: {}", e.message()))
}

/// The default fusion settings with `--fusion KEY=VALUE` overrides, read as
/// the `[fusion]` table of corridor.toml is.
fn fusion_settings(
    overrides: &[String],
) -> anyhow::Result<corridor_perception::fusion::FusionConfig> {
    let cfg: corridor_perception::fusion::FusionConfig = table_settings("--fusion", overrides)?;
    cfg.validate().map_err(anyhow::Error::msg)?;
    Ok(cfg)
}

/// The simulated nodes' settings: the defaults with `--perception
/// KEY=VALUE` overrides, read as a node TOML's `[perception]` table is
/// (its `local` and `tracker` tables; the simulator learns the ROI itself,
/// and the Table II methods set the clustering).
fn perception_settings(args: &PerceptionArgs) -> anyhow::Result<corridor_sim::eval::NodeSettings> {
    use corridor_edge_agent::config::PerceptionSection;
    let p = perception_section(&args.settings)?;
    anyhow::ensure!(
        p.roi_map.is_none() && p.roi_learn_frames == PerceptionSection::default().roi_learn_frames,
        "--perception sets local.* and tracker.* keys: the simulator learns each node's ROI from \
         {} scans of the empty site",
        corridor_sim::eval::ROI_LEARN_FRAMES
    );
    anyhow::ensure!(
        matches!(
            p.local.cluster,
            corridor_perception::cluster::ClusterMethod::ScanPattern(_)
        ),
        "--perception: the Table II methods set the clustering; local.cluster can only give the \
         scan-pattern method's parameters"
    );
    Ok(corridor_sim::eval::NodeSettings {
        local: p.local,
        tracker: p.tracker,
    })
}

/// A node's `[perception]` table from `--perception KEY=VALUE` overrides
/// of the defaults, its `local` and `tracker` values checked.
fn perception_section(
    overrides: &[String],
) -> anyhow::Result<corridor_edge_agent::config::PerceptionSection> {
    let p: corridor_edge_agent::config::PerceptionSection =
        table_settings("--perception", overrides)?;
    p.local
        .validate()
        .map_err(|e| anyhow::anyhow!("--perception: perception.local: {e}"))?;
    p.tracker
        .validate()
        .map_err(|e| anyhow::anyhow!("--perception: perception.tracker: {e}"))?;
    Ok(p)
}

/// `--perception` is for the simulator: a recording's nodes run their own
/// `[perception]` tables.
fn refuse_perception_with_bags(args: &PerceptionArgs) -> anyhow::Result<()> {
    anyhow::ensure!(
        args.settings.is_empty(),
        "--perception sets the simulated nodes; with --node-config set them in each node's \
         [perception] table"
    );
    Ok(())
}

/// `all` or one scenario name.
fn scenario_names(scenario: String) -> Vec<String> {
    if scenario == "all" {
        corridor_sim::scenario::SCENARIOS
            .iter()
            .map(|s| (*s).to_owned())
            .collect()
    } else {
        vec![scenario]
    }
}

fn run_cluster(args: &ClusterArgs) -> anyhow::Result<()> {
    use corridor_perception::cluster::{
        self, ClusterMethod, DbscanParams, ScanPatternParams, ScanPoint,
    };
    use corridor_perception::geometry::{LIDAR_PRESETS, LidarGeometry, Vec3};
    let geometry = LidarGeometry::preset(&args.lidar).with_context(|| {
        format!(
            "unknown --lidar `{}` (one of {LIDAR_PRESETS:?})",
            args.lidar
        )
    })?;
    let bytes =
        std::fs::read(&args.input).with_context(|| format!("reading {}", args.input.display()))?;
    let pcd = corridor_sim::pcd::read_pcd(&bytes)
        .with_context(|| format!("in {}", args.input.display()))?;
    let method = match args.method {
        ClusterMethodArg::Dbscan => {
            anyhow::ensure!(
                args.eps.is_finite() && args.eps > 0.0,
                "--eps must be > 0, got {}",
                args.eps
            );
            ClusterMethod::Dbscan(DbscanParams {
                eps_m: args.eps,
                min_pts: args.min_pts,
            })
        }
        ClusterMethodArg::Scanline => {
            anyhow::ensure!(
                pcd.ring.is_some(),
                "--method scanline needs a `ring` field in the PCD"
            );
            ClusterMethod::ScanPattern(ScanPatternParams::default())
        }
    };
    let rings = pcd.ring.clone().unwrap_or_else(|| vec![0; pcd.xyz.len()]);
    if let Some(bad) = rings.iter().find(|&&r| usize::from(r) >= geometry.rings()) {
        anyhow::bail!(
            "ring {bad} is out of range for {} ({} rings)",
            geometry.model,
            geometry.rings()
        );
    }
    let points: Vec<ScanPoint> = pcd
        .xyz
        .iter()
        .zip(&rings)
        .map(|(p, &r)| ScanPoint::from_lidar_frame(Vec3::new(p[0], p[1], p[2]), r))
        .collect();
    if let Some(i) = points.iter().position(|p| !p.position.is_finite()) {
        anyhow::bail!("point {i} has a non-finite coordinate");
    }
    let labels = method.run(&points, &geometry);
    let mut text = String::with_capacity(labels.len() * 8);
    for (i, l) in labels.iter().enumerate() {
        use std::fmt::Write as _;
        let _ = writeln!(text, "{i},{l}");
    }
    std::fs::write(&args.labels, text)
        .with_context(|| format!("writing {}", args.labels.display()))?;
    println!(
        "{} points, {} clusters ({}), {} noise",
        labels.len(),
        cluster::cluster_count(&labels),
        method.name(),
        labels.iter().filter(|&&l| l < 0).count()
    );
    Ok(())
}

/// `eval(seed, progress)` for each seed, under one progress bar of
/// `per_seed` steps (scenario × node) a seed; `progress(done)` within a seed.
fn over_seeds<R, E>(
    seeds: &[u64],
    per_seed: usize,
    quiet: bool,
    mut eval: impl FnMut(u64, &dyn Fn(usize)) -> Result<Vec<R>, E>,
) -> anyhow::Result<Vec<Vec<R>>>
where
    E: std::error::Error + Send + Sync + 'static,
{
    let bar = progress_bar(
        quiet,
        (per_seed * seeds.len()) as u64,
        "scenario x node x seed",
    )?;
    let mut runs = Vec::with_capacity(seeds.len());
    for (k, &s) in seeds.iter().enumerate() {
        let before = (k * per_seed) as u64;
        runs.push(eval(s, &|done| bar.set_position(before + done as u64))?);
    }
    bar.finish_and_clear();
    Ok(runs)
}

fn progress_bar(quiet: bool, len: u64, unit: &str) -> anyhow::Result<indicatif::ProgressBar> {
    if quiet {
        return Ok(indicatif::ProgressBar::hidden());
    }
    let template = format!("{{msg}} [{{bar:40}}] {{pos}}/{{len}} {unit}, eta {{eta}}");
    Ok(indicatif::ProgressBar::new(len)
        .with_style(indicatif::ProgressStyle::with_template(&template)?.progress_chars("=> ")))
}

fn renderer(args: &SceneArgs) -> anyhow::Result<corridor_sim::render::Renderer> {
    use corridor_sim::{render, scenario, site};
    anyhow::ensure!(
        args.rate_hz.is_finite() && args.rate_hz > 0.0 && args.rate_hz <= 100.0,
        "--rate-hz must be in (0, 100], got {}",
        args.rate_hz
    );
    let site = match &args.site {
        None => site::Site::hospital_hall(),
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("reading {}", path.display()))?;
            let json = path.extension().is_some_and(|e| e == "json");
            site::Site::parse(&text, json).with_context(|| format!("in {}", path.display()))?
        }
    };
    let request = scenario::SceneRequest {
        scenario: args.scenario.clone(),
        people: args.people,
        beds: args.beds,
        robots: args.robots,
        seed: args.seed,
    };
    let scene = scenario::Scene::build(site, request.spec()?)?;
    let options = render::RenderOptions {
        rate_hz: args.rate_hz,
        ..render::RenderOptions::default()
    };
    Ok(render::Renderer::new(scene, options))
}

fn run_sim(cmd: SimCommand) -> anyhow::Result<()> {
    use corridor_sim::{pcd, record};
    match cmd {
        SimCommand::Record(args) => {
            let renderer = renderer(&args.scene)?;
            let file = std::fs::File::create(&args.out)
                .with_context(|| format!("creating {}", args.out.display()))?;
            let bar = progress_bar(args.quiet, args.frames, "frames")?;
            bar.set_message(format!("recording {}", renderer.scene.spec.name));
            let stats =
                record::record(&renderer, args.frames, std::io::BufWriter::new(file), |k| {
                    bar.set_position(k)
                })?;
            bar.finish_and_clear();
            if let Some(path) = &args.gt_csv {
                std::fs::write(path, record::ground_truth_csv(&renderer, args.frames))
                    .with_context(|| format!("writing {}", path.display()))?;
            }
            if !args.quiet {
                println!(
                    "wrote {}: {} frames, {} messages, {} points, {} detections, {} ground-truth objects",
                    args.out.display(),
                    stats.frames,
                    stats.messages,
                    stats.points,
                    stats.detections,
                    stats.ground_truth_objects
                );
            }
        }
        SimCommand::Info { file } => {
            let bytes =
                std::fs::read(&file).with_context(|| format!("reading {}", file.display()))?;
            let info = record::info(&bytes).with_context(|| format!("in {}", file.display()))?;
            print!("{info}");
        }
        SimCommand::Plot { scene, frame, out } => {
            let renderer = renderer(&scene)?;
            std::fs::write(&out, corridor_sim::plot::frame_svg(&renderer, frame))
                .with_context(|| format!("writing {}", out.display()))?;
            println!("wrote {}", out.display());
        }
        SimCommand::ExportPcd(args) => {
            let renderer = renderer(&args.scene)?;
            let nodes = &renderer.scene.site.nodes;
            let index = match &args.node {
                None => 0,
                Some(id) => nodes.iter().position(|n| &n.id == id).with_context(|| {
                    let ids: Vec<&str> = nodes.iter().map(|n| n.id.as_str()).collect();
                    format!("no node `{id}` in the site (nodes: {})", ids.join(", "))
                })?,
            };
            let frame = renderer.node_frame(index, args.frame);
            let file = std::fs::File::create(&args.out)
                .with_context(|| format!("creating {}", args.out.display()))?;
            pcd::write_pcd(std::io::BufWriter::new(file), &frame.points)?;
            println!(
                "wrote {}: {} points of node {} at frame {}",
                args.out.display(),
                frame.points.len(),
                frame.node_id,
                args.frame
            );
        }
    }
    Ok(())
}

fn run_metrics(args: &MetricsArgs) -> anyhow::Result<()> {
    let read = |path: &PathBuf| -> anyhow::Result<metrics::FrameTable> {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        metrics::parse_frame_table(&text).with_context(|| format!("in {}", path.display()))
    };
    let summary = metrics::evaluate_tables(args.gate, &read(&args.gt)?, &read(&args.hyp)?)?;
    print!("{}", metrics::render_summary(&summary, args.gate));
    if let Some(path) = &args.json {
        write_json(path, &summary)?;
    }
    Ok(())
}
