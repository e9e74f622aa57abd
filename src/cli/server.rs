//! `corridor server`, `corridor token` and `corridor api`.

use std::path::PathBuf;

use super::{init_logging, print_check};
use clap::Subcommand;

#[derive(Debug, clap::Args)]
pub(crate) struct ServerArgs {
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
pub(crate) enum TokenCommand {
    /// A fresh random token and its SHA-256, for `token_sha256` in the
    /// server's configuration (the server then never holds the token).
    New,
    /// The SHA-256 of a token read from standard input.
    Hash,
}

/// `corridor server`: check the configuration, or serve until Ctrl-C.
pub(crate) fn run(args: ServerArgs) -> anyhow::Result<()> {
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
        print_check(args.config.as_deref(), &summary, &config.warnings());
        return Ok(());
    }
    init_logging("info");
    corridor_server::run_blocking(config)?;
    Ok(())
}

/// `corridor token new|hash`.
pub(crate) fn token(cmd: TokenCommand) -> anyhow::Result<()> {
    match cmd {
        TokenCommand::New => {
            let token = corridor_server::auth::random_token()?;
            let digest = corridor_server::auth::Secret::of(&token).to_hex();
            println!("token        {token}");
            println!(
                "token_sha256 \"{digest}\"   # for [[node]] or [[client]] in the server's configuration"
            );
        }
        TokenCommand::Hash => {
            let mut line = String::new();
            std::io::stdin().read_line(&mut line)?;
            let token = line.trim_end_matches(['\r', '\n']);
            anyhow::ensure!(
                token.chars().count() >= corridor_server::auth::MIN_TOKEN_CHARS,
                "a token has at least {} characters",
                corridor_server::auth::MIN_TOKEN_CHARS
            );
            println!("{}", corridor_server::auth::Secret::of(token).to_hex());
        }
    }
    Ok(())
}

/// `corridor api`: the contract's services and methods.
pub(crate) fn api() {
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
}
