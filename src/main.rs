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
    /// Run the whole system live on this machine (the default command).
    Demo,
    /// List the gRPC services and methods of the corridor.v1 contract.
    Api,
    /// Score any tracker's output against ground truth (precision, recall,
    /// Avg. DE, CLEAR MOT, IDF1; agrees with py-motmetrics).
    Metrics(MetricsArgs),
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
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> anyhow::Result<ExitCode> {
    Ok(match cli.command.unwrap_or(Command::Demo) {
        Command::Demo => {
            eprintln!(
                "corridor demo: not built yet. The live demo (server + two edge agents over \
                 loopback gRPC) lands with issue #6. Until then, `corridor api` lists the \
                 corridor.v1 contract."
            );
            ExitCode::from(2)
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
    })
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
        let text = serde_json::to_string_pretty(&summary)? + "\n";
        std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}
