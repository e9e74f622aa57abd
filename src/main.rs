//! `corridor`: the one binary. Parses the command line and hands over to the
//! workspace crates; no logic lives here.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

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
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match cli.command.unwrap_or(Command::Demo) {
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
    }
}
