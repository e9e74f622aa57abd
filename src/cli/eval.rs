//! `corridor eval`: the paper's tables on simulated ground truth (or a
//! labelled recording), over one seed or many.

use std::path::PathBuf;

use anyhow::Context as _;
use clap::Subcommand;
use corridor_perception::metrics;

use super::{progress_bar, write_json};

#[derive(Debug, Subcommand)]
pub(crate) enum EvalCommand {
    /// Local perception per scenario, node and method (the paper's Table II).
    Local(EvalArgs),
    /// The over-segmentation before tracking, per scenario, node and method:
    /// the raw clusters and the candidates the shared candidate stage makes
    /// of them (what the paper's DBSCAN1 shows in Table II).
    Segmentation(SegmentationArgs),
    /// Cross-node fusion under network delay, baseline vs delay-aware (the
    /// paper's Table III).
    Delay {
        /// Mean one-way delays to evaluate, ms.
        #[arg(long, value_delimiter = ',', default_value = "50,100,150")]
        delay_ms: Vec<f64>,
        /// Standard deviation of the delay, ms.
        #[arg(long, default_value_t = 8.0)]
        sd_ms: f64,
        /// A fusion setting for both methods, as a `[fusion]` key of
        /// corridor.toml would give it (repeatable), e.g.
        /// `--fusion view_gate_m=0.7 --fusion person_velocity_memory_s=3`.
        #[arg(long = "fusion", value_name = "KEY=VALUE")]
        fusion: Vec<String>,
        /// Frames per block of the paired bootstrap that says whether each
        /// difference is beyond noise (blocks of consecutive frames, since
        /// neighbouring frames are not independent).
        #[arg(long, default_value_t = corridor_sim::paired::DEFAULT_BLOCK_FRAMES)]
        block_frames: usize,
        /// Also draw the table as an SVG: precision, recall and Avg. DE
        /// against the delay, both methods, one colour per scenario.
        #[arg(long)]
        svg: Option<PathBuf>,
        /// Let the bootstrap resample the seeds too (then blocks within each
        /// drawn seed), so that its interval holds the spread from scene to
        /// scene and not only frame noise within these scenes; wants a dozen
        /// seeds or more (e.g. `--seed 1-32`).
        #[arg(long)]
        bootstrap_seeds: bool,
        #[command(flatten)]
        common: EvalArgs,
    },
    /// Draws the differences that `eval delay --json` files hold
    /// (delay-aware − baseline with its interval, per scenario, delay and
    /// metric), one colour per file: several seed sets, or two gates, side
    /// by side.
    Differences {
        /// `eval delay --json` outputs (a file's legend: its seeds and gate).
        #[arg(required = true)]
        files: Vec<PathBuf>,
        /// The SVG to write.
        #[arg(long)]
        out: PathBuf,
        /// The legend of each file, in order (repeatable; a file without
        /// one is named by its seeds and gate).
        #[arg(long)]
        label: Vec<String>,
    },
}

/// Which simulated scenes an evaluation runs.
#[derive(Debug, clap::Args)]
pub(crate) struct Scenes {
    /// A scenario name, or `all`.
    #[arg(long, default_value = "all")]
    scenario: String,
    /// Frames per scenario.
    #[arg(long, default_value_t = 300)]
    frames: u64,
    /// Seeds, comma-separated, each a number or an inclusive range
    /// (`1,2,3`, `1-32`, `1-4,9`): with several, the table shows the mean
    /// over them and the JSON holds each seed's rows too.
    #[arg(long, value_delimiter = ',', default_value = "1", value_parser = parse_seed_span)]
    seed: Vec<std::ops::RangeInclusive<u64>>,
    /// Site file (TOML, or JSON by extension; the format of `corridor sim
    /// --site`): the floor plan and the nodes whose views are scored and
    /// fused. Default: the built-in hospital hall with two nodes.
    #[arg(long)]
    site: Option<PathBuf>,
}

/// What every evaluation takes.
#[derive(Debug, clap::Args)]
pub(crate) struct EvalArgs {
    #[command(flatten)]
    scenes: Scenes,
    /// Matching gate, metres.
    #[arg(long, default_value_t = metrics::DEFAULT_GATE_M)]
    gate: f64,
    #[command(flatten)]
    perception: PerceptionArgs,
    /// Also write the rows as JSON.
    #[arg(long)]
    json: Option<PathBuf>,
    /// No progress bar.
    #[arg(long, short)]
    quiet: bool,
    #[command(flatten)]
    bag: BagEvalArgs,
}

/// The simulated nodes' settings.
#[derive(Debug, clap::Args)]
pub(crate) struct PerceptionArgs {
    /// A setting of the simulated nodes, as a key of a node TOML's
    /// `[perception]` table would give it (repeatable), e.g.
    /// `--perception local.support_radius_m=0.25 --perception
    /// tracker.report_min_returns=11` (`eval segmentation` stops before
    /// tracking and refuses `tracker.*` keys). With --node-config, each
    /// node's own `[perception]` table is used instead.
    #[arg(long = "perception", value_name = "KEY=VALUE")]
    settings: Vec<String>,
}

/// What `eval segmentation` takes (a simulated scenario; no gate: a
/// detection is named by the actor most of its returns hit).
#[derive(Debug, clap::Args)]
pub(crate) struct SegmentationArgs {
    #[command(flatten)]
    scenes: Scenes,
    #[command(flatten)]
    perception: PerceptionArgs,
    /// Also write the rows as JSON.
    #[arg(long)]
    json: Option<PathBuf>,
    /// No progress bar.
    #[arg(long, short)]
    quiet: bool,
}

/// The tables on a labelled recording instead of the simulator.
#[derive(Debug, clap::Args)]
pub(crate) struct BagEvalArgs {
    /// A node's `corridor edge` config with a `[source] kind = "bag"`
    /// section (topics, LiDAR model, cameras, classes, `[perception]`):
    /// one for `eval local`, one per node for `eval delay`. Evaluating on a
    /// recording is asked for by giving it.
    #[arg(long, requires = "labels")]
    node_config: Vec<PathBuf>,
    /// The bag to use instead of each config's `path`: one for all nodes,
    /// or one per `--node-config`.
    #[arg(long, requires = "node_config")]
    bag: Vec<PathBuf>,
    /// Ground truth in `map`: a `frame,id,x,y` CSV (as `corridor metrics`)
    /// or a CVAT XML export of BEV boxes; frame = scan index in the (first)
    /// node's bag.
    #[arg(long)]
    labels: Option<PathBuf>,
    /// CVAT only: metres per BEV pixel.
    #[arg(long)]
    bev_resolution_m: Option<f64>,
    /// CVAT only: map position of the BEV image's lower-left corner, `x,y`.
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    bev_origin_m: Option<Vec<f64>>,
    /// CVAT only: the labels to evaluate (default: all).
    #[arg(long, value_delimiter = ',')]
    label_classes: Option<Vec<String>>,
}

/// `corridor eval …`: one table over the seeds, printed, and its JSON and plot.
pub(crate) fn run(cmd: EvalCommand) -> anyhow::Result<()> {
    match cmd {
        EvalCommand::Local(EvalArgs {
            scenes,
            gate,
            json,
            quiet,
            bag,
            perception,
        }) if !bag.node_config.is_empty() => {
            refuse_perception_with_bags(&perception)?;
            refuse_site_with_bags(scenes.site.as_deref())?;
            let (nodes, labels) = bag_eval_inputs(&bag)?;
            anyhow::ensure!(
                nodes.len() == 1,
                "eval local scores one node: give one --node-config (and labels of what it sees)"
            );
            let n = &nodes[0];
            let bar = progress_bar(
                quiet,
                labels.keys().next_back().map_or(0, |l| l + 1),
                "scans",
            )?;
            let rows = corridor_edge_agent::eval_bag::eval_bag(
                &n.source,
                &n.node_id,
                &n.perception,
                &labels,
                gate,
                |k| bar.set_position(k),
            )?;
            bar.finish_and_clear();
            print!("{}", corridor_sim::eval::render_local_table(&rows));
            if let Some(path) = json {
                write_json(&path, &serde_json::json!({ "rows": rows }))?;
            }
        }
        EvalCommand::Local(EvalArgs {
            scenes:
                Scenes {
                    scenario,
                    frames,
                    seed,
                    site,
                },
            gate,
            json,
            quiet,
            perception,
            ..
        }) => {
            let seed = seed_list(&seed)?;
            let node = perception_settings(&perception)?;
            let scenarios = scenario_names(scenario);
            let (site, site_name) = eval_site(site)?;
            let per_seed = scenarios.len() * site.nodes.len();
            let runs = over_seeds(&seed, per_seed, quiet, |s, progress| {
                corridor_sim::eval::eval_local(
                    &site,
                    &scenarios,
                    frames,
                    s,
                    gate,
                    &node,
                    |done, _| progress(done),
                )
            })?;
            let rows = corridor_sim::eval::mean_local_rows(&runs);
            print_seeds_header(&seed);
            print!("{}", corridor_sim::eval::render_local_table(&rows));
            if let Some(path) = json {
                let mut v = seeded_json(&rows, &seed, &runs);
                v["site"] = site_name.into();
                write_json(&path, &v)?;
            }
        }
        EvalCommand::Segmentation(SegmentationArgs {
            scenes:
                Scenes {
                    scenario,
                    frames,
                    seed,
                    site,
                },
            perception,
            json,
            quiet,
        }) => {
            let seed = seed_list(&seed)?;
            // it stops before tracking: a tracker key would change nothing
            if let Some(key) = perception
                .settings
                .iter()
                .find(|s| s.trim_start().starts_with("tracker."))
            {
                anyhow::bail!(
                    "--perception {key}: eval segmentation stops before tracking, so tracker.* \
                     keys change nothing (eval local and eval delay take them)"
                );
            }
            let node = perception_settings(&perception)?;
            let scenarios = scenario_names(scenario);
            let (site, site_name) = eval_site(site)?;
            let per_seed = scenarios.len() * site.nodes.len();
            let runs = over_seeds(&seed, per_seed, quiet, |s, progress| {
                corridor_sim::eval_segmentation::eval_segmentation(
                    &site,
                    &scenarios,
                    frames,
                    s,
                    &node.local,
                    |done, _| progress(done),
                )
            })?;
            let rows = corridor_sim::eval_segmentation::mean_segmentation_rows(&runs);
            print_seeds_header(&seed);
            print!(
                "{}",
                corridor_sim::eval_segmentation::render_segmentation_table(&rows)
            );
            if let Some(path) = json {
                let mut v = seeded_json(&rows, &seed, &runs);
                v["site"] = site_name.into();
                write_json(&path, &v)?;
            }
        }
        EvalCommand::Delay {
            delay_ms,
            sd_ms,
            fusion,
            block_frames,
            svg,
            bootstrap_seeds,
            common:
                EvalArgs {
                    scenes:
                        Scenes {
                            scenario,
                            frames,
                            seed,
                            site,
                        },
                    gate,
                    perception,
                    json,
                    quiet,
                    bag,
                },
        } => {
            anyhow::ensure!(
                delay_ms
                    .iter()
                    .chain([&sd_ms])
                    .all(|d| d.is_finite() && *d >= 0.0),
                "delays must be finite and >= 0 ms"
            );
            anyhow::ensure!(block_frames >= 1, "--block-frames must be at least 1");
            let seed = seed_list(&seed)?;
            anyhow::ensure!(
                !bootstrap_seeds || (bag.node_config.is_empty() && seed.len() >= 2),
                "--bootstrap-seeds resamples the simulated scenes: give several seeds (a dozen or \
                 more, e.g. --seed 1-32), and no --node-config (a recording is one scene)"
            );
            let bootstrap = corridor_sim::paired::Bootstrap {
                block_frames,
                over_seeds: bootstrap_seeds,
                ..corridor_sim::paired::Bootstrap::default()
            };
            let fusion = fusion_settings(&fusion)?;
            if !bag.node_config.is_empty() {
                refuse_perception_with_bags(&perception)?;
                refuse_site_with_bags(site.as_deref())?;
                let (nodes, labels) = bag_eval_inputs(&bag)?;
                let eval = corridor_sim::eval_delay::DelayEval {
                    scenarios: Vec::new(),
                    delays_ms: delay_ms,
                    sd_ms,
                    frames: 0,
                    seed: seed[0],
                    gate_m: gate,
                    fusion,
                    // each node's own [perception] runs its bag
                    node: corridor_sim::eval::NodeSettings::default(),
                };
                let bar = progress_bar(quiet, nodes.len() as u64, "nodes")?;
                let cells =
                    corridor_edge_agent::eval_bag::eval_delay_bags(&nodes, &labels, &eval, |n| {
                        bar.set_position(n as u64);
                    })?;
                bar.finish_and_clear();
                let rows = corridor_sim::eval_delay::rows_of(&cells);
                let comparisons = print_delay_tables(&rows, &[cells], &bootstrap);
                write_delay_svg(svg.as_deref(), &rows)?;
                if let Some(path) = json {
                    write_json(
                        &path,
                        &serde_json::json!({
                            "rows": rows,
                            "comparisons": comparisons,
                            "gate_m": gate,
                            "bootstrap": bootstrap,
                        }),
                    )?;
                }
                return Ok(());
            }
            let mut eval = corridor_sim::eval_delay::DelayEval {
                scenarios: scenario_names(scenario),
                delays_ms: delay_ms,
                sd_ms,
                frames,
                seed: seed[0],
                gate_m: gate,
                fusion,
                node: perception_settings(&perception)?,
            };
            let (site, site_name) = eval_site(site)?;
            let per_seed = eval.scenarios.len() as u64;
            let bar = progress_bar(quiet, per_seed * seed.len() as u64, "scenarios x seeds")?;
            let mut runs = Vec::new();
            for (k, &s) in seed.iter().enumerate() {
                eval.seed = s;
                runs.push(corridor_sim::eval_delay::eval_delay(
                    &site,
                    &eval,
                    |done, _| {
                        bar.set_position(k as u64 * per_seed + done as u64);
                    },
                )?);
            }
            bar.finish_and_clear();
            let seed_rows: Vec<_> = runs
                .iter()
                .map(|c| corridor_sim::eval_delay::rows_of(c))
                .collect();
            let rows = corridor_sim::eval_delay::mean_delay_rows(&seed_rows);
            print_seeds_header(&seed);
            let comparisons = print_delay_tables(&rows, &runs, &bootstrap);
            write_delay_svg(svg.as_deref(), &rows)?;
            if let Some(path) = json {
                let mut v = seeded_json(&rows, &seed, &seed_rows);
                v["site"] = site_name.into();
                v["comparisons"] = serde_json::to_value(&comparisons)?;
                v["gate_m"] = gate.into();
                v["bootstrap"] = serde_json::to_value(bootstrap)?;
                write_json(&path, &v)?;
            }
        }
        EvalCommand::Differences { files, out, label } => {
            anyhow::ensure!(
                label.len() <= files.len(),
                "{} --label for {} file(s): one per file at most",
                label.len(),
                files.len()
            );
            let mut sets = files
                .iter()
                .map(|f| difference_set(f))
                .collect::<anyhow::Result<Vec<_>>>()?;
            for (set, label) in sets.iter_mut().zip(label) {
                set.label = label;
            }
            std::fs::write(&out, corridor_sim::plot::differences_svg(&sets))
                .with_context(|| format!("writing {}", out.display()))?;
        }
    }
    Ok(())
}

/// An `eval delay --json` file's comparisons, labelled by its seeds and
/// gate (or by its name, where it does not say them).
fn difference_set(path: &std::path::Path) -> anyhow::Result<corridor_sim::plot::DifferenceSet> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let v: serde_json::Value =
        serde_json::from_str(&text).with_context(|| format!("{} is not JSON", path.display()))?;
    let comparisons = v.get("comparisons").cloned().with_context(|| {
        format!(
            "{} has no `comparisons`: give the --json of `corridor eval delay`",
            path.display()
        )
    })?;
    let comparisons: Vec<corridor_sim::paired::Comparison> = serde_json::from_value(comparisons)
        .with_context(|| format!("the comparisons in {}", path.display()))?;
    let seeds: Vec<u64> = v
        .get("seeds")
        .and_then(|s| serde_json::from_value(s.clone()).ok())
        .unwrap_or_default();
    let mut label = match seeds.len() {
        0 => path
            .file_name()
            .map_or_else(String::new, |n| n.to_string_lossy().into_owned()),
        1 => format!("seed {}", seeds[0]),
        // ranges with an en dash, as a legend writes them
        _ => format!("seeds {}", seeds_text(&seeds).replace('-', "–")),
    };
    if let Some(gate) = v.get("gate_m").and_then(serde_json::Value::as_f64) {
        label.push_str(&format!(", gate {gate} m"));
    }
    if v["bootstrap"]["over_seeds"] == true {
        label.push_str(", seeds resampled");
    }
    Ok(corridor_sim::plot::DifferenceSet { label, comparisons })
}

/// The most seeds one evaluation runs.
pub(crate) const MAX_SEEDS: u64 = 10_000;

/// One item of `--seed`: a seed, or an inclusive range `a-b`.
pub(crate) fn parse_seed_span(text: &str) -> Result<std::ops::RangeInclusive<u64>, String> {
    let (a, b) = text.split_once('-').unwrap_or((text, text));
    let number = |t: &str| {
        t.trim()
            .parse::<u64>()
            .map_err(|e| format!("{t:?} is not a seed (a whole number >= 0): {e}"))
    };
    let (a, b) = (number(a)?, number(b)?);
    if a > b {
        return Err(format!("the range {text} runs backwards"));
    }
    if b - a >= MAX_SEEDS {
        return Err(format!("{text} is more than {MAX_SEEDS} seeds"));
    }
    Ok(a..=b)
}

/// The seeds `--seed` names, in order; each once.
pub(crate) fn seed_list(spans: &[std::ops::RangeInclusive<u64>]) -> anyhow::Result<Vec<u64>> {
    let mut seeds = Vec::new();
    let mut seen = std::collections::HashSet::new();
    for span in spans {
        for s in span.clone() {
            anyhow::ensure!(
                seen.insert(s),
                "--seed names seed {s} twice (it would count twice in the mean)"
            );
            seeds.push(s);
        }
    }
    anyhow::ensure!(
        seeds.len() as u64 <= MAX_SEEDS,
        "--seed names {} seeds, more than {MAX_SEEDS}",
        seeds.len()
    );
    Ok(seeds)
}

/// Seeds as a person writes them: runs of consecutive seeds as `a-b`.
pub(crate) fn seeds_text(seeds: &[u64]) -> String {
    let mut parts: Vec<String> = Vec::new();
    let mut i = 0;
    while i < seeds.len() {
        let mut j = i;
        while j + 1 < seeds.len() && seeds[j + 1] == seeds[j] + 1 {
            j += 1;
        }
        parts.push(match j - i {
            0 => seeds[i].to_string(),
            1 => format!("{},{}", seeds[i], seeds[j]),
            _ => format!("{}-{}", seeds[i], seeds[j]),
        });
        i = j + 1;
    }
    parts.join(",")
}

/// With several seeds, says that the table is their mean.
pub(crate) fn print_seeds_header(seeds: &[u64]) {
    if seeds.len() > 1 {
        println!("mean over seeds {}", seeds_text(seeds));
    }
}

/// `{"rows": mean rows, "seeds": [...], "per_seed": [{"seed", "rows"}]}`
/// (one seed: `rows` alone, as before).
pub(crate) fn seeded_json<R: serde::Serialize>(
    rows: &[R],
    seeds: &[u64],
    runs: &[Vec<R>],
) -> serde_json::Value {
    if seeds.len() == 1 {
        return serde_json::json!({ "rows": rows });
    }
    let per_seed: Vec<serde_json::Value> = seeds
        .iter()
        .zip(runs)
        .map(|(s, r)| serde_json::json!({ "seed": s, "rows": r }))
        .collect();
    serde_json::json!({ "rows": rows, "seeds": seeds, "per_seed": per_seed })
}

/// `eval(seed, progress)` for each seed, under one progress bar of
/// `per_seed` steps (scenario × node) a seed; `progress(done)` within a seed.
pub(crate) fn over_seeds<R, E>(
    seeds: &[u64],
    per_seed: usize,
    quiet: bool,
    mut eval: impl FnMut(u64, &dyn Fn(usize)) -> Result<Vec<R>, E>,
) -> anyhow::Result<Vec<Vec<R>>>
where
    E: std::error::Error + Send + Sync + 'static,
{
    let bar = progress_bar(
        quiet,
        (per_seed * seeds.len()) as u64,
        "scenario x node x seed",
    )?;
    let mut runs = Vec::with_capacity(seeds.len());
    for (k, &s) in seeds.iter().enumerate() {
        let before = (k * per_seed) as u64;
        runs.push(eval(s, &|done| bar.set_position(before + done as u64))?);
    }
    bar.finish_and_clear();
    Ok(runs)
}

/// What `eval local|delay --node-config …` runs on: each node's bag source
/// (`--bag` replacing its path), and the labels by their extension (`.csv`
/// or CVAT `.xml`).
pub(crate) fn bag_eval_inputs(
    args: &BagEvalArgs,
) -> anyhow::Result<(
    Vec<corridor_edge_agent::eval_bag::BagNode>,
    corridor_sensor_io::labels::Labels,
)> {
    use corridor_edge_agent::config::{EdgeConfig, SourceConfig};
    use corridor_sensor_io::labels;
    anyhow::ensure!(
        args.bag.len() <= 1 || args.bag.len() == args.node_config.len(),
        "give one --bag for all nodes, or one per --node-config ({} bags, {} configs)",
        args.bag.len(),
        args.node_config.len()
    );
    let mut nodes = Vec::new();
    for (i, path) in args.node_config.iter().enumerate() {
        let config = EdgeConfig::load(path)?;
        let SourceConfig::Bag(mut source) = config.source else {
            anyhow::bail!(
                "{}: [source] must be kind = \"bag\" (topics, LiDAR model, cameras)",
                path.display()
            );
        };
        if let Some(bag) = args.bag.get(i).or(args.bag.first()) {
            source.path.clone_from(bag);
        }
        nodes.push(corridor_edge_agent::eval_bag::BagNode {
            source,
            node_id: config.node.id,
            perception: config.perception,
        });
    }
    let labels_path = args
        .labels
        .as_ref()
        .context("--labels is needed with --node-config")?;
    let text = std::fs::read_to_string(labels_path)
        .with_context(|| format!("reading {}", labels_path.display()))?;
    let table = if labels_path.extension().is_some_and(|e| e.eq_ignore_ascii_case("xml")) {
        let (Some(resolution_m), Some(&[x, y])) = (args.bev_resolution_m, args.bev_origin_m.as_deref()) else {
            anyhow::bail!("CVAT labels need --bev-resolution-m and --bev-origin-m X,Y (where the BEV images lie in map)");
        };
        let bev = labels::BevGeometry {
            resolution_m,
            origin_x_m: x,
            origin_y_m: y,
        };
        let keep = args.label_classes.as_deref();
        labels::from_cvat(&text, &bev, |c| keep.is_none_or(|k| k.iter().any(|w| w == c)))
    } else {
        labels::from_csv(&text)
    }
    .with_context(|| format!("in {}", labels_path.display()))?;
    Ok((nodes, table))
}

/// Writes Table III's picture to `path`, if given.
pub(crate) fn write_delay_svg(
    path: Option<&std::path::Path>,
    rows: &[corridor_sim::eval_delay::DelayRow],
) -> anyhow::Result<()> {
    if let Some(path) = path {
        std::fs::write(path, corridor_sim::plot::table3_svg(rows))
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}

/// Prints Table III (`rows`, the mean over seeds) and under it whether
/// each difference between the methods is beyond noise (from each seed's
/// cells); returns those comparisons.
pub(crate) fn print_delay_tables(
    rows: &[corridor_sim::eval_delay::DelayRow],
    seeds: &[Vec<corridor_sim::eval_delay::DelayCell>],
    bootstrap: &corridor_sim::paired::Bootstrap,
) -> Vec<corridor_sim::paired::Comparison> {
    print!("{}", corridor_sim::eval_delay::render_delay_table(rows));
    let comparisons = corridor_sim::paired::compare_methods(seeds, bootstrap);
    println!();
    print!(
        "{}",
        corridor_sim::paired::render_comparisons(&comparisons, bootstrap)
    );
    comparisons
}

/// The defaults of a config table with `KEY=VALUE` overrides, read as the
/// table of a config file is (unknown keys and bad values are errors that
/// name `flag`).
pub(crate) fn table_settings<T: serde::de::DeserializeOwned>(
    flag: &str,
    overrides: &[String],
) -> anyhow::Result<T> {
    let mut table = String::new();
    for o in overrides {
        let Some((key, value)) = o.split_once('=') else {
            anyhow::bail!("{flag} takes KEY=VALUE, not `{o}`");
        };
        table.push_str(&format!("{} = {}\n", key.trim(), value.trim()));
    }
    toml::from_str(&table).map_err(|e| {
        // The error's span points into `table`, one override a line: name
        // the override it is in, as "invalid type" alone does not.
        let at = e
            .span()
            .map(|span| table[..span.start].matches('\n').count());
        match at.and_then(|line| overrides.get(line)) {
            Some(o) => anyhow::anyhow!("{flag} `{}`: {}", o.trim(), e.message()),
            None => anyhow::anyhow!("{flag}: {}", e.message()),
        }
    })
}

/// The default fusion settings with `--fusion KEY=VALUE` overrides, read as
/// the `[fusion]` table of corridor.toml is.
pub(crate) fn fusion_settings(
    overrides: &[String],
) -> anyhow::Result<corridor_perception::fusion::FusionConfig> {
    let cfg: corridor_perception::fusion::FusionConfig = table_settings("--fusion", overrides)?;
    cfg.validate().map_err(anyhow::Error::msg)?;
    Ok(cfg)
}

/// The simulated nodes' settings: the defaults with `--perception
/// KEY=VALUE` overrides, read as a node TOML's `[perception]` table is
/// (its `local` and `tracker` tables; the simulator learns the ROI itself,
/// and the Table II methods set the clustering).
pub(crate) fn perception_settings(
    args: &PerceptionArgs,
) -> anyhow::Result<corridor_sim::eval::NodeSettings> {
    use corridor_edge_agent::config::PerceptionSection;
    let p = perception_section(&args.settings)?;
    anyhow::ensure!(
        p.roi_map.is_none() && p.roi_learn_frames == PerceptionSection::default().roi_learn_frames,
        "--perception sets local.* and tracker.* keys: the simulator learns each node's ROI from \
         {} scans of the empty site",
        corridor_sim::eval::ROI_LEARN_FRAMES
    );
    anyhow::ensure!(
        matches!(
            p.local.cluster,
            corridor_perception::cluster::ClusterMethod::ScanPattern(_)
        ),
        "--perception: the Table II methods set the clustering; local.cluster can only give the \
         scan-pattern method's parameters"
    );
    Ok(corridor_sim::eval::NodeSettings {
        local: p.local,
        tracker: p.tracker,
    })
}

/// A node's `[perception]` table from `--perception KEY=VALUE` overrides
/// of the defaults, its `local` and `tracker` values checked.
pub(crate) fn perception_section(
    overrides: &[String],
) -> anyhow::Result<corridor_edge_agent::config::PerceptionSection> {
    let p: corridor_edge_agent::config::PerceptionSection =
        table_settings("--perception", overrides)?;
    p.local
        .validate()
        .map_err(|e| anyhow::anyhow!("--perception: perception.local: {e}"))?;
    p.tracker
        .validate()
        .map_err(|e| anyhow::anyhow!("--perception: perception.tracker: {e}"))?;
    Ok(p)
}

/// `--perception` is for the simulator: a recording's nodes run their own
/// `[perception]` tables.
pub(crate) fn refuse_perception_with_bags(args: &PerceptionArgs) -> anyhow::Result<()> {
    anyhow::ensure!(
        args.settings.is_empty(),
        "--perception sets the simulated nodes; with --node-config set them in each node's \
         [perception] table"
    );
    Ok(())
}

/// The site the simulated scenes run on ([`crate::cli::sim::load_site`]),
/// and its name for the JSON; a site file is named on standard output too.
fn eval_site(file: Option<PathBuf>) -> anyhow::Result<(corridor_sim::site::Site, String)> {
    let site = crate::cli::sim::load_site(file.as_deref())?;
    let Some(file) = file else {
        return Ok((site, "built-in hospital hall".into()));
    };
    let name = file.display().to_string();
    println!("site {name}: {} node(s)", site.nodes.len());
    Ok((site, name))
}

/// A recording's nodes and floor come from its `--node-config`s.
fn refuse_site_with_bags(site: Option<&std::path::Path>) -> anyhow::Result<()> {
    anyhow::ensure!(
        site.is_none(),
        "--site is for the simulated scenes: a recording's nodes come from --node-config"
    );
    Ok(())
}

/// `all` or one scenario name.
pub(crate) fn scenario_names(scenario: String) -> Vec<String> {
    if scenario == "all" {
        corridor_sim::scenario::SCENARIOS
            .iter()
            .map(|s| (*s).to_owned())
            .collect()
    } else {
        vec![scenario]
    }
}
