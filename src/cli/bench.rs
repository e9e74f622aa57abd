//! `corridor bench`: quick measurements with plots.

use std::path::PathBuf;

use anyhow::Context as _;
use clap::Subcommand;

use super::eval::perception_section;
use super::{progress_bar, write_json};

#[derive(Debug, Subcommand)]
pub(crate) enum BenchCommand {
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

/// `corridor bench …`: runs one measurement, prints it, writes its files.
pub(crate) fn run(cmd: BenchCommand) -> anyhow::Result<()> {
    match cmd {
        BenchCommand::Pipeline {
            scenario,
            seed,
            node,
            frames,
            perception,
            json,
            quiet,
        } => {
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
        }
        BenchCommand::Clustering {
            points,
            repeats,
            svg,
            json,
            quiet,
        } => {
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
        }
        BenchCommand::Load {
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
        } => {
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
        }
        BenchCommand::Server {
            samples,
            lists,
            json,
        } => {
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
        }
        BenchCommand::Detector {
            model,
            runs,
            width,
            height,
            json,
            quiet,
        } => {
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
        }
    }
    Ok(())
}
