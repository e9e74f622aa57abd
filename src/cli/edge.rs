//! `corridor edge`: a sensor node.

use std::path::PathBuf;

use super::{init_logging, print_check};

#[derive(Debug, clap::Args)]
pub(crate) struct EdgeArgs {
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

/// `corridor edge`: the configuration with the flags' overrides, checked;
/// then the node runs until Ctrl-C (or `--frames`), or `--check` reports.
pub(crate) fn run(args: EdgeArgs) -> anyhow::Result<()> {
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
        let summary = corridor_edge_agent::check(&config)?;
        print_check(args.config.as_deref(), &summary, &config.warnings());
        return Ok(());
    }
    config.validate()?;
    init_logging("info");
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
