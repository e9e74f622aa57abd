//! `corridor`: the one binary. Parses the command line and hands over to the
//! workspace crates; no logic lives here. Each subcommand's arguments and
//! hand-over are a module of `cli/`.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod cli;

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
    Demo(cli::live::DemoArgs),
    /// A sensor node: soft-triggered capture, local perception, uplink to
    /// the server (reconnects and resends on its own).
    Edge(cli::edge::EdgeArgs),
    /// A robot's view: the world state near a point, printed live (a Rust
    /// example client of WorldState: GetSnapshot, then Subscribe).
    Watch(cli::live::WatchArgs),
    /// Tokens for nodes and clients: make one, or hash one for the config.
    #[command(subcommand)]
    Token(cli::server::TokenCommand),
    /// List the gRPC services and methods of the corridor.v1 contract.
    Api,
    /// The center server: gRPC ingest, delay-aware fusion, world state,
    /// storage and occupancy (health and reflection served).
    Server(cli::server::ServerArgs),
    /// Score any tracker's output against ground truth (precision, recall,
    /// Avg. DE, CLEAR MOT, IDF1; agrees with py-motmetrics).
    Metrics(cli::tools::MetricsArgs),
    /// The indoor scene simulator: record, inspect, export.
    #[command(subcommand)]
    Sim(cli::sim::SimCommand),
    /// Evaluations on simulated ground truth (the paper's tables).
    #[command(subcommand)]
    Eval(cli::eval::EvalCommand),
    /// Cluster one scan (PCD) and write a label per point, for checking
    /// against other tools.
    Cluster(cli::tools::ClusterArgs),
    /// Quick measurements with plots (criterion benches give the careful
    /// numbers: see BENCHMARKS.md).
    #[command(subcommand)]
    Bench(cli::bench::BenchCommand),
    /// Real recordings: ROS 1 bags and ROS 2 bags (MCAP or sqlite3).
    #[command(subcommand)]
    Bag(cli::tools::BagCommand),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", cli::error_text(&e));
            ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> anyhow::Result<()> {
    let command = match cli.command {
        Some(c) => c,
        // no arguments: the demo with its defaults
        None => Cli::parse_from(["corridor", "demo"])
            .command
            .expect("`demo` parses"),
    };
    match command {
        Command::Demo(args) => cli::live::demo(args),
        Command::Edge(args) => cli::edge::run(args),
        Command::Watch(args) => cli::live::watch(args),
        Command::Token(cmd) => cli::server::token(cmd),
        Command::Api => {
            cli::server::api();
            Ok(())
        }
        Command::Server(args) => cli::server::run(args),
        Command::Metrics(args) => cli::tools::run_metrics(&args),
        Command::Sim(cmd) => cli::sim::run(cmd),
        Command::Eval(cmd) => cli::eval::run(cmd),
        Command::Cluster(args) => cli::tools::run_cluster(&args),
        Command::Bench(cmd) => cli::bench::run(cmd),
        Command::Bag(cmd) => cli::tools::bag(cmd),
    }
}
