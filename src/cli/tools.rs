//! `corridor metrics`, `corridor cluster` and `corridor bag`: tools for
//! checking other trackers, other clustering and real recordings.

use std::path::PathBuf;

use anyhow::Context as _;
use clap::Subcommand;
use corridor_perception::metrics;

use super::write_json;

#[derive(Debug, clap::Args)]
pub(crate) struct MetricsArgs {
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

pub(crate) fn run_metrics(args: &MetricsArgs) -> anyhow::Result<()> {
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

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub(crate) enum ClusterMethodArg {
    /// The paper's hierarchical clustering considering the scanning pattern.
    Scanline,
    /// DBSCAN (scikit-learn's conventions).
    Dbscan,
}

#[derive(Debug, clap::Args)]
pub(crate) struct ClusterArgs {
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

pub(crate) fn run_cluster(args: &ClusterArgs) -> anyhow::Result<()> {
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

#[derive(Debug, Subcommand)]
pub(crate) enum BagCommand {
    /// List a bag's topics: message type, count, rate, serialization.
    Info {
        /// A ROS 1 `.bag`, an `.mcap`, a `.db3`, or a rosbag2 directory.
        path: PathBuf,
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
}

/// `corridor bag info`.
pub(crate) fn bag(cmd: BagCommand) -> anyhow::Result<()> {
    match cmd {
        BagCommand::Info { path, json } => {
            let bag = corridor_sensor_io::Bag::open(&path)?;
            let info = bag.info()?;
            if json {
                println!("{}", serde_json::to_string_pretty(&info)?);
            } else {
                print!("{info}");
            }
        }
    }
    Ok(())
}
