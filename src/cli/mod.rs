//! The subcommands, one module each: their arguments (clap) and the few
//! lines that turn them into a call of a workspace crate. What several share
//! is here.

pub(crate) mod bench;
pub(crate) mod edge;
pub(crate) mod eval;
pub(crate) mod live;
pub(crate) mod server;
pub(crate) mod sim;
pub(crate) mod tools;

use anyhow::Context as _;

/// What `--check` calls the configuration it read.
pub(crate) fn config_name(path: Option<&std::path::Path>) -> String {
    path.map_or("the default configuration".into(), |p| {
        p.display().to_string()
    })
}

/// An error and its causes, each cause once: most of the workspace's errors
/// already say their cause (`reading corridor.toml: No such file …`), and
/// anyhow's `{:#}` would repeat it.
pub(crate) fn error_text(e: &anyhow::Error) -> String {
    let mut out = e.to_string();
    for cause in e.chain().skip(1) {
        let cause = cause.to_string();
        if !out.contains(&cause) {
            out = format!("{out}: {cause}");
        }
    }
    out
}

/// Writes `value` as pretty JSON, the file named in any error.
pub(crate) fn write_json(
    path: &std::path::Path,
    value: &impl serde::Serialize,
) -> anyhow::Result<()> {
    std::fs::write(path, serde_json::to_string_pretty(value)? + "\n")
        .with_context(|| format!("writing {}", path.display()))
}

/// Logs to stderr; `RUST_LOG` picks the level (default: info).
pub(crate) fn init_logging() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .try_init();
}

/// The demo's own lines are the output; logs only say what goes wrong
/// (`RUST_LOG` overrides).
pub(crate) fn init_logging_quiet() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .try_init();
}

/// A bar of `len` steps counted in `unit` (hidden with `--quiet`).
pub(crate) fn progress_bar(
    quiet: bool,
    len: u64,
    unit: &str,
) -> anyhow::Result<indicatif::ProgressBar> {
    if quiet {
        return Ok(indicatif::ProgressBar::hidden());
    }
    let template = format!("{{msg}} [{{bar:40}}] {{pos}}/{{len}} {unit}, eta {{eta}}");
    Ok(indicatif::ProgressBar::new(len)
        .with_style(indicatif::ProgressStyle::with_template(&template)?.progress_chars("=> ")))
}
