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

/// What `--check` prints: the configuration it read (or the defaults), what
/// would run, and each warning.
pub(crate) fn print_check(path: Option<&std::path::Path>, summary: &str, warnings: &[String]) {
    let name = path.map_or("the default configuration".into(), |p| {
        p.display().to_string()
    });
    println!("{name}: {summary}");
    for warning in warnings {
        println!("  warning: {warning}");
    }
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

/// Logs to stderr; `RUST_LOG` picks the level, `default` without it
/// (`info` for the server and a node; `warn` for the demo, whose own lines
/// are the output and whose logs only say what goes wrong).
pub(crate) fn init_logging(default: &str) {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(default));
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
