//! `corridor demo` (the default command) and `corridor watch`.

use std::path::PathBuf;

use super::init_logging;

#[derive(Debug, clap::Args)]
pub(crate) struct DemoArgs {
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
pub(crate) struct WatchArgs {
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

/// `corridor demo`: the server and two edge agents on loopback, live.
pub(crate) fn demo(args: DemoArgs) -> anyhow::Result<()> {
    init_logging("warn");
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
    Ok(())
}

/// `corridor watch`: a robot's live view.
pub(crate) fn watch(args: WatchArgs) -> anyhow::Result<()> {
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
    Ok(())
}
