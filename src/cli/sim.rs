//! `corridor sim`: record, inspect and export simulated scenes.

use std::path::PathBuf;

use anyhow::Context as _;
use clap::Subcommand;

use super::progress_bar;

#[derive(Debug, Subcommand)]
pub(crate) enum SimCommand {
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
pub(crate) struct SceneArgs {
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
pub(crate) struct RecordArgs {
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
pub(crate) struct ExportPcdArgs {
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

/// The site file at `path` (TOML, or JSON by extension), validated; the
/// built-in hospital hall without one.
pub(crate) fn load_site(
    path: Option<&std::path::Path>,
) -> anyhow::Result<corridor_sim::site::Site> {
    use corridor_sim::site::{Site, SiteError};
    let Some(path) = path else {
        return Ok(Site::hospital_hall());
    };
    match Site::from_file(path) {
        Err(e @ SiteError::Read { .. }) => Err(e.into()),
        other => other.with_context(|| format!("in {}", path.display())),
    }
}

pub(crate) fn renderer(args: &SceneArgs) -> anyhow::Result<corridor_sim::render::Renderer> {
    use corridor_sim::{render, scenario};
    anyhow::ensure!(
        args.rate_hz.is_finite() && args.rate_hz > 0.0 && args.rate_hz <= 100.0,
        "--rate-hz must be in (0, 100], got {}",
        args.rate_hz
    );
    let site = load_site(args.site.as_deref())?;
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

/// `corridor sim …`.
pub(crate) fn run(cmd: SimCommand) -> anyhow::Result<()> {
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
