//! The paper's Table III: two nodes run local perception on a simulated
//! scene, each list crosses a simulated network (Gaussian delay per
//! message), and the center fuses at every frame instant on a simulated
//! clock, with and without delay compensation; both are scored against the
//! ground truth of that instant.
//!
//! Everything runs on the simulated clock, deterministically and faster than
//! real time. Local perception runs once per scenario; every delay and both
//! methods see the same node lists and, per delay, the same message delays.

use std::collections::HashMap;

use corridor_perception::fusion::{Compensation, Fuser, FusionConfig, NodeList, NodeObject};
use corridor_perception::metrics::{Labeled, MotAccumulator};
use corridor_perception::pipeline::LocalPipeline;
use corridor_perception::tracking::{Tracker, TrackerConfig};

use crate::eval::{
    NodeSettings, learn_roi, measurements, scan_point, table2_methods, visible_ground_truth,
};
use crate::latency::LatencyModel;
use crate::render::{RenderOptions, Renderer};
use crate::rng::Rng;
use crate::scenario::{ScenarioError, ScenarioSpec, Scene};
use crate::site::Site;

/// One row of Table III.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct DelayRow {
    pub scenario: String,
    pub delay_ms: f64,
    pub sd_ms: f64,
    pub method: String,
    pub precision: f64,
    pub recall: f64,
    pub avg_de_m: f64,
    pub mota: f64,
    pub idf1: f64,
    /// Identity switches of the fused world.
    pub switches: u64,
}

/// What the delay evaluation varies.
#[derive(Debug, Clone, PartialEq)]
pub struct DelayEval {
    pub scenarios: Vec<String>,
    /// Mean one-way delays, ms.
    pub delays_ms: Vec<f64>,
    /// Their standard deviation, ms.
    pub sd_ms: f64,
    pub frames: u64,
    pub seed: u64,
    /// Matching gate of the metrics, metres.
    pub gate_m: f64,
    /// Fusion settings (the compensation field is set per method).
    pub fusion: FusionConfig,
    /// What each simulated node runs: the scan-pattern method on these
    /// settings ([`scan_pattern_config`]) and this tracker.
    pub node: NodeSettings,
}

/// The node lists of one scenario or recording: `lists[node][frame]`, the
/// fusion instants, and the ground truth at each (objects visible to at
/// least one node; `None`: that instant is fused but not scored).
#[derive(Debug, Clone)]
pub struct LocalRun {
    pub lists: Vec<Vec<NodeList>>,
    pub truth: Vec<Option<Vec<Labeled>>>,
    pub stamps_ns: Vec<i64>,
}

/// The Table II scan-pattern method's local settings on `base` (what each
/// simulated node runs for Table III).
///
/// # Panics
/// Never: the method is in Table II.
#[must_use]
pub fn scan_pattern_config(
    base: &corridor_perception::pipeline::LocalConfig,
) -> corridor_perception::pipeline::LocalConfig {
    table2_methods(base)
        .into_iter()
        .find(|(name, _)| *name == "scan-pattern")
        .map(|(_, c)| c)
        .expect("the scan-pattern method is in Table II")
}

/// One node's object lists: its frames `(tracker time s, frame)` through
/// `pipe`, camera fusion and a tracker of `tracker` settings;
/// `inspect(k, frame)` sees each frame.
pub fn node_lists(
    node: u32,
    pipe: &LocalPipeline,
    cameras: &[corridor_perception::camera::Camera],
    tracker: &TrackerConfig,
    frames: impl IntoIterator<Item = (f64, crate::render::NodeFrame)>,
    mut inspect: impl FnMut(u64, &crate::render::NodeFrame),
) -> Vec<NodeList> {
    let mut tracker = Tracker::new(*tracker);
    let mut lists = Vec::new();
    for (k, (time_s, nf)) in frames.into_iter().enumerate() {
        inspect(k as u64, &nf);
        let points: Vec<_> = nf.points.iter().map(scan_point).collect();
        let out = pipe.process(&points);
        let meas = measurements(cameras, &nf, &out.candidates, &pipe.config.large);
        tracker.step(time_s, &meas);
        lists.push(NodeList {
            node,
            capture_ns: nf.capture_unix_ns,
            objects: tracker
                .reported()
                .map(|t| NodeObject {
                    local_id: t.id,
                    class: t.class,
                    state: t.state,
                    covariance: t.covariance,
                    existence_probability: t.existence_probability,
                    length_m: t.length_m,
                    width_m: t.width_m,
                    height_m: t.height_m,
                })
                .collect(),
        });
    }
    lists
}

fn run_local(
    site: &Site,
    scenario: &str,
    frames: u64,
    seed: u64,
    node_settings: &NodeSettings,
) -> Result<LocalRun, ScenarioError> {
    let scene = Scene::build(site.clone(), ScenarioSpec::named(scenario, seed)?)?;
    let renderer = Renderer::new(scene, RenderOptions::default());
    let config = scan_pattern_config(&node_settings.local);
    let mut lists = Vec::new();
    let mut truth: Vec<HashMap<u64, Labeled>> = vec![HashMap::new(); frames as usize];
    for (n, node) in site.nodes.iter().enumerate() {
        let rig = renderer.rig(n);
        let roi = learn_roi(site, rig, crate::eval::ROI_LEARN_FRAMES, seed)?;
        let pipe = LocalPipeline {
            geometry: rig.geometry.clone(),
            lidar_to_map: rig.lidar_to_map,
            roi: roi.clone(),
            config,
        };
        let frames = (0..frames).map(|k| (renderer.time_s(k), renderer.node_frame(n, k)));
        lists.push(node_lists(
            n as u32,
            &pipe,
            &node.cameras(),
            &node_settings.tracker,
            frames,
            |k, nf| {
                for g in visible_ground_truth(&renderer, &roi, rig, &nf.points, k) {
                    truth[k as usize].insert(g.id, g);
                }
            },
        ));
    }
    let truth = truth
        .into_iter()
        .map(|m| {
            let mut v: Vec<Labeled> = m.into_values().collect();
            v.sort_by_key(|l| l.id);
            Some(v)
        })
        .collect();
    Ok(LocalRun {
        lists,
        truth,
        stamps_ns: (0..frames).map(|k| renderer.stamp_unix_ns(k)).collect(),
    })
}

/// Every message's arrival `(arrival ns, node, frame)`, in arrival order.
fn arrivals(run: &LocalRun, latency: LatencyModel, rng: &mut Rng) -> Vec<(i64, usize, usize)> {
    let mut arrivals = Vec::new();
    for (n, lists) in run.lists.iter().enumerate() {
        for (k, l) in lists.iter().enumerate() {
            arrivals.push((l.capture_ns + latency.sample_ns(rng), n, k));
        }
    }
    arrivals.sort_unstable();
    arrivals
}

/// One scored frame of one method: the counts behind precision, recall and
/// Avg. DE (what [`crate::paired`] resamples).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FrameScore {
    /// Ground-truth objects.
    pub objects: u32,
    /// Fused objects.
    pub predictions: u32,
    /// Matches within the gate (switches included).
    pub detections: u32,
    /// Sum of the matched distances, metres.
    pub distance_m: f64,
}

/// One (scenario, delay) of Table III: baseline and delay-aware, their
/// rows and the scores of every scored frame (the same frames for both).
#[derive(Debug, Clone, PartialEq)]
pub struct DelayCell {
    /// `[baseline, delay-aware]`.
    pub rows: [DelayRow; 2],
    /// Per scored frame, in frame order; `[baseline, delay-aware]`.
    pub frames: [Vec<FrameScore>; 2],
}

/// The rows of `cells`, baseline then delay-aware for each.
#[must_use]
pub fn rows_of(cells: &[DelayCell]) -> Vec<DelayRow> {
    cells.iter().flat_map(|c| c.rows.clone()).collect()
}

/// Fuses one scenario's lists after delays drawn from `latency`; the
/// center fuses at every frame instant.
fn fuse_run(
    run: &LocalRun,
    latency: LatencyModel,
    rng: &mut Rng,
    config: FusionConfig,
    gate_m: f64,
) -> [(Compensation, MotAccumulator, Vec<FrameScore>); 2] {
    let arrivals = arrivals(run, latency, rng);
    [Compensation::Baseline, Compensation::DelayAware].map(|compensation| {
        let config = FusionConfig {
            compensation,
            ..config
        };
        let mut acc = MotAccumulator::new(gate_m).expect("valid gate");
        let mut scores = Vec::new();
        replay(run, &arrivals, config, |k, _, fuser, _| {
            let hyp: Vec<Labeled> = fuser
                .world()
                .iter()
                .map(|o| Labeled {
                    id: o.id,
                    x_m: o.state[0],
                    y_m: o.state[1],
                })
                .collect();
            if let Some(truth) = &run.truth[k] {
                let events = acc
                    .update(k as u64, truth, &hyp)
                    .expect("ids unique and finite");
                let found = events.matched.iter().chain(&events.switched);
                scores.push(FrameScore {
                    objects: truth.len() as u32,
                    predictions: hyp.len() as u32,
                    detections: (events.matched.len() + events.switched.len()) as u32,
                    distance_m: found.map(|m| m.2).sum(),
                });
            }
        });
        (compensation, acc, scores)
    })
}

/// The center on the simulated clock: at every frame instant `t` it takes
/// the lists that have arrived by then (`arrivals`, sorted) and fuses;
/// `each(k, t, fuser, newest list index per node)` after each fusion.
fn replay(
    run: &LocalRun,
    arrivals: &[(i64, usize, usize)],
    config: FusionConfig,
    mut each: impl FnMut(usize, i64, &Fuser, &[Option<usize>]),
) {
    let mut fuser = Fuser::new(config);
    let mut next = 0;
    let mut last_list = vec![None; run.lists.len()];
    for (k, &t) in run.stamps_ns.iter().enumerate() {
        while next < arrivals.len() && arrivals[next].0 <= t {
            let (_, n, f) = arrivals[next];
            fuser.offer(run.lists[n][f].clone());
            last_list[n] = Some(f);
            next += 1;
        }
        fuser.fuse(t);
        each(k, t, &fuser, &last_list);
    }
}

/// Runs the evaluation. `progress(done, total)` after each scenario.
///
/// # Errors
/// For an unknown scenario.
pub fn eval_delay(
    site: &Site,
    eval: &DelayEval,
    mut progress: impl FnMut(usize, usize),
) -> Result<Vec<DelayCell>, ScenarioError> {
    let mut cells = Vec::new();
    for (s, name) in eval.scenarios.iter().enumerate() {
        let run = run_local(site, name, eval.frames, eval.seed, &eval.node)?;
        cells.extend(delay_cells(name, &run, eval));
        progress(s + 1, eval.scenarios.len());
    }
    Ok(cells)
}

/// A stable key of a scenario name (FNV-1a: a name's key must not change
/// between builds or platforms).
pub(crate) fn name_key(name: &str) -> u64 {
    name.bytes().fold(0xcbf2_9ce4_8422_2325_u64, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    })
}

/// The message delays' stream of one (scenario, delay, sd, seed): the same
/// draws however the run is asked for (`--scenario X` or `all`, whatever
/// other delays are listed), so a single scenario's rows equal its rows in
/// a run of all of them.
fn delay_rng(seed: u64, name: &str, delay_ms: f64, sd_ms: f64) -> Rng {
    Rng::derive(
        seed,
        &[11, name_key(name), delay_ms.to_bits(), sd_ms.to_bits()],
    )
}

/// Table III cells of one run: every delay of `eval`, baseline and
/// delay-aware fusion; message delays drawn from (seed, `name`, delay, sd).
#[must_use]
pub fn delay_cells(name: &str, run: &LocalRun, eval: &DelayEval) -> Vec<DelayCell> {
    let mut cells = Vec::new();
    for &delay_ms in &eval.delays_ms {
        let mut rng = delay_rng(eval.seed, name, delay_ms, eval.sd_ms);
        let latency = LatencyModel::from_ms(delay_ms, eval.sd_ms);
        let [base, aware] = fuse_run(run, latency, &mut rng, eval.fusion, eval.gate_m).map(
            |(compensation, acc, scores)| {
                let m = acc.summary();
                let row = DelayRow {
                    scenario: name.to_owned(),
                    delay_ms,
                    sd_ms: eval.sd_ms,
                    method: compensation.name().to_owned(),
                    precision: m.precision,
                    recall: m.recall,
                    avg_de_m: m.avg_de_m,
                    mota: m.mota,
                    idf1: m.idf1,
                    switches: m.id_switches,
                };
                (row, scores)
            },
        );
        cells.push(DelayCell {
            rows: [base.0, aware.0],
            frames: [base.1, aware.1],
        });
    }
    cells
}

/// Table III rows of one run ([`delay_cells`] without the frame scores).
#[must_use]
pub fn delay_rows(name: &str, run: &LocalRun, eval: &DelayEval) -> Vec<DelayRow> {
    rows_of(&delay_cells(name, run, eval))
}

/// The mean of the same rows over several seeds (matched by scenario, delay
/// and method; switches summed).
///
/// # Panics
/// If the runs hold different rows.
#[must_use]
pub fn mean_delay_rows(runs: &[Vec<DelayRow>]) -> Vec<DelayRow> {
    use crate::eval::{combine_runs, mean_of};
    combine_runs(
        runs,
        |a, b| {
            a.scenario == b.scenario
                && a.method == b.method
                && a.delay_ms.to_bits() == b.delay_ms.to_bits()
        },
        |row, rows| DelayRow {
            precision: mean_of(rows, |r| r.precision),
            recall: mean_of(rows, |r| r.recall),
            avg_de_m: mean_of(rows, |r| r.avg_de_m),
            mota: mean_of(rows, |r| r.mota),
            idf1: mean_of(rows, |r| r.idf1),
            switches: rows.iter().map(|r| r.switches).sum(),
            ..row.clone()
        },
    )
}

/// Table III as text.
#[must_use]
pub fn render_delay_table(rows: &[DelayRow]) -> String {
    use std::fmt::Write as _;
    let mut s = format!(
        "{:<18} {:>8} {:<12} {:>9} {:>9} {:>10} {:>7} {:>7} {:>5}\n",
        "scenario", "delay ms", "method", "precision", "recall", "Avg.DE m", "MOTA", "IDF1", "IDSW"
    );
    for r in rows {
        let _ = writeln!(
            s,
            "{:<18} {:>8} {:<12} {:>9.4} {:>9.4} {:>10.4} {:>7.4} {:>7.4} {:>5}",
            r.scenario,
            format!("{}±{}", r.delay_ms, r.sd_ms),
            r.method,
            r.precision,
            r.recall,
            r.avg_de_m,
            r.mota,
            r.idf1,
            r.switches
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The default evaluation of `scenarios` at `delays_ms` ± 8 ms.
    fn eval_of(scenarios: &[&str], delays_ms: &[f64], frames: u64, seed: u64) -> DelayEval {
        DelayEval {
            scenarios: scenarios.iter().map(|s| (*s).to_owned()).collect(),
            delays_ms: delays_ms.to_vec(),
            sd_ms: 8.0,
            frames,
            seed,
            gate_m: corridor_perception::metrics::DEFAULT_GATE_M,
            fusion: FusionConfig::default(),
            node: NodeSettings::default(),
        }
    }

    #[test]
    fn delay_aware_fusion_beats_the_baseline_at_150_ms() {
        let eval = eval_of(&["four-people"], &[150.0], 80, 1);
        let rows = rows_of(&eval_delay(&Site::hospital_hall(), &eval, |_, _| {}).unwrap());
        assert_eq!(rows.len(), 2);
        let (base, aware) = (&rows[0], &rows[1]);
        assert_eq!(
            (base.method.as_str(), aware.method.as_str()),
            ("baseline", "delay-aware")
        );
        assert!(aware.avg_de_m < base.avg_de_m, "{rows:#?}");
        assert!(aware.precision >= base.precision, "{rows:#?}");
        assert!(aware.avg_de_m < 0.12, "{rows:#?}");
    }

    #[test]
    fn the_frame_scores_add_up_to_the_rows() {
        let eval = eval_of(&["three-people-bed"], &[100.0], 40, 2);
        let cells = eval_delay(&Site::hospital_hall(), &eval, |_, _| {}).unwrap();
        let [cell] = &cells[..] else {
            panic!("one cell: {cells:?}")
        };
        for (row, frames) in cell.rows.iter().zip(&cell.frames) {
            assert_eq!(frames.len(), 40);
            let sum = |f: fn(&FrameScore) -> f64| frames.iter().map(f).sum::<f64>();
            let det = sum(|s| f64::from(s.detections));
            assert!((det / sum(|s| f64::from(s.predictions)) - row.precision).abs() < 1e-12);
            assert!((det / sum(|s| f64::from(s.objects)) - row.recall).abs() < 1e-12);
            assert!((sum(|s| s.distance_m) / det - row.avg_de_m).abs() < 1e-12);
        }
    }

    #[test]
    fn one_scenario_alone_draws_the_delays_it_draws_among_all() {
        // at 100 ± 8 ms each draw decides whether a list is fused 100 or
        // 200 ms old (at 50 and 150 ms every list is 100 or 200 ms old
        // whatever is drawn), so these rows show whether the draws agree
        let site = Site::hospital_hall();
        let eval = |scenarios: &[&str], delays_ms: &[f64]| eval_of(scenarios, delays_ms, 40, 3);
        let all = eval_delay(
            &site,
            &eval(&["four-people", "three-people-bed"], &[50.0, 100.0]),
            |_, _| {},
        )
        .unwrap();
        let alone = eval_delay(&site, &eval(&["three-people-bed"], &[100.0]), |_, _| {}).unwrap();
        let from_all: Vec<&DelayCell> = all
            .iter()
            .filter(|c| c.rows[0].scenario == "three-people-bed" && c.rows[0].delay_ms > 75.0)
            .collect();
        assert_eq!(alone.len(), 1);
        assert_eq!(alone.iter().collect::<Vec<_>>(), from_all);
    }
}

#[cfg(test)]
mod diagnose {
    use super::*;

    /// Where the fused distance error comes from, per node subset and per
    /// number of sources. `cargo test -p corridor-sim --release fused_error -- --ignored --nocapture`
    #[test]
    #[ignore = "diagnostic printout"]
    fn fused_error_by_sources() {
        let site = Site::hospital_hall();
        let name = std::env::var("DIAG_SCENARIO").unwrap_or_else(|_| "four-people".into());
        let run = run_local(&site, &name, 300, 1, &NodeSettings::default()).unwrap();
        for subset in [vec![0usize], vec![1], vec![0, 1]] {
            let mut fuser = Fuser::new(FusionConfig::default());
            let mut acc = MotAccumulator::new(0.5).unwrap();
            let mut by_sources: std::collections::BTreeMap<usize, (f64, usize)> =
                Default::default();
            for (k, _) in run.stamps_ns.iter().enumerate() {
                for &n in &subset {
                    fuser.offer(run.lists[n][k].clone());
                }
                fuser.fuse(run.stamps_ns[k]);
                let hyp: Vec<Labeled> = fuser
                    .world()
                    .iter()
                    .map(|o| Labeled {
                        id: o.id,
                        x_m: o.state[0],
                        y_m: o.state[1],
                    })
                    .collect();
                for o in fuser.world() {
                    if let Some(g) = run.truth[k].iter().flatten().min_by(|a, b| {
                        let da = (a.x_m - o.state[0]).hypot(a.y_m - o.state[1]);
                        let db = (b.x_m - o.state[0]).hypot(b.y_m - o.state[1]);
                        da.total_cmp(&db)
                    }) {
                        let d = (g.x_m - o.state[0]).hypot(g.y_m - o.state[1]);
                        if d < 0.5 {
                            let e = by_sources.entry(o.sources.len()).or_default();
                            e.0 += d;
                            e.1 += 1;
                        }
                    }
                }
                acc.update(k as u64, run.truth[k].as_deref().unwrap_or_default(), &hyp)
                    .unwrap();
            }
            let s = acc.summary();
            println!(
                "{name} nodes {subset:?}: P {:.3} R {:.3} DE {:.3} | by sources: {:?}",
                s.precision,
                s.recall,
                s.avg_de_m,
                by_sources
                    .iter()
                    .map(|(k, (d, n))| (*k, d / *n as f64, *n))
                    .collect::<Vec<_>>()
            );
        }
    }
}

#[cfg(test)]
mod diagnose_fp {
    use super::*;

    /// What the fused false positives are: class, number of sources,
    /// existence, distance to the nearest truth.
    /// `cargo test -p corridor-sim --release fused_fp -- --ignored --nocapture`
    #[test]
    #[ignore = "diagnostic printout"]
    fn fused_fp() {
        let site = Site::hospital_hall();
        let name = std::env::var("DIAG_SCENARIO").unwrap_or_else(|_| "three-people-bed".into());
        let run = run_local(&site, &name, 300, 1, &NodeSettings::default()).unwrap();
        let mut fuser = Fuser::new(FusionConfig::default());
        let mut tally: std::collections::BTreeMap<String, usize> = Default::default();
        let mut tp: std::collections::BTreeMap<String, usize> = Default::default();
        for k in 0..300usize {
            fuser.offer(run.lists[0][k].clone());
            fuser.offer(run.lists[1][k].clone());
            fuser.fuse(run.stamps_ns[k]);
            let truth = run.truth[k].as_deref().unwrap_or_default();
            for o in fuser.world() {
                let d = truth
                    .iter()
                    .map(|g| (g.x_m - o.state[0]).hypot(g.y_m - o.state[1]))
                    .fold(f64::INFINITY, f64::min);
                let e = if o.existence_probability > 0.99 {
                    "e>.99"
                } else if o.existence_probability > 0.9 {
                    "e>.9"
                } else {
                    "e<.9"
                };
                let key = format!("{:?} src{} {e}", o.class, o.sources.len());
                if d > 0.5 {
                    let band = if d < 1.0 {
                        "0.5-1"
                    } else if d < 2.0 {
                        "1-2"
                    } else {
                        ">2"
                    };
                    *tally.entry(format!("{key} d{band}")).or_default() += 1;
                } else {
                    *tp.entry(key).or_default() += 1;
                }
            }
        }
        println!("FP (d > 0.5 m from any truth): {tally:#?}\nnear truth: {tp:#?}");
    }
}

#[cfg(test)]
mod diagnose_ids {
    use super::*;

    /// How often truths come close, and where the fused world's identity
    /// switches happen (by the nearest other truth in the second before),
    /// at `DIAG_DELAY_MS` (150) ± 8 ms for both methods; then each truth's runs of fused ids.
    /// `DIAG_SCENARIO`, `DIAG_SEED`; `DIAG_NO_IDS_BY_LIKELIHOOD` and
    /// `DIAG_NO_VOTES_BY_AGE` (set) turn `FusionConfig::ids_by_likelihood`
    /// and `FusionConfig::votes_by_age` off.
    /// `cargo test -p corridor-sim --release fused_ids -- --ignored --nocapture`
    #[test]
    #[ignore = "diagnostic printout"]
    fn fused_ids() {
        let site = Site::hospital_hall();
        let name = std::env::var("DIAG_SCENARIO").unwrap_or_else(|_| "nine-people".into());
        let seed: u64 = std::env::var("DIAG_SEED")
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(1);
        let run = run_local(&site, &name, 300, seed, &NodeSettings::default()).unwrap();
        // DIAG_FRAMES=a-b: print truth, fused world and the newest list of
        // each node at those frames.
        let frames = std::env::var("DIAG_FRAMES").ok().and_then(|v| {
            let (a, b) = v.split_once('-')?;
            Some(a.parse::<usize>().ok()?..=b.parse::<usize>().ok()?)
        });
        let nearest_other = |k: usize, id: u64| {
            let truth = run.truth[k].as_deref().unwrap_or_default();
            truth
                .iter()
                .find(|g| g.id == id)
                .map_or(f64::INFINITY, |me| nearest_other_in(truth, me))
        };
        const BANDS_M: [f64; 4] = [0.3, 0.45, 0.6, 0.8];
        let mut close = [0usize; 4];
        for t in run.truth.iter().flatten() {
            let d = t
                .iter()
                .map(|g| nearest_other_in(t, g))
                .fold(f64::INFINITY, f64::min);
            for (j, lim) in BANDS_M.iter().enumerate() {
                close[j] += usize::from(d < *lim);
            }
        }
        println!("frames with a truth pair closer than {BANDS_M:?} m: {close:?}");
        let delay_ms = crate::eval::diag_delay_ms();
        let mut rng = delay_rng(seed, &name, delay_ms, 8.0);
        let arrivals = arrivals(&run, LatencyModel::from_ms(delay_ms, 8.0), &mut rng);
        for compensation in [Compensation::Baseline, Compensation::DelayAware] {
            let config = FusionConfig {
                compensation,
                ids_by_likelihood: std::env::var("DIAG_NO_IDS_BY_LIKELIHOOD").is_err(),
                votes_by_age: std::env::var("DIAG_NO_VOTES_BY_AGE").is_err(),
                ..FusionConfig::default()
            };
            let mut runs: std::collections::BTreeMap<u64, Vec<(u64, usize, usize)>> =
                Default::default();
            let mut switches_near = [0usize; 5];
            replay(&run, &arrivals, config, |k, t, fuser, last_list| {
                if frames.as_ref().is_some_and(|f| f.contains(&k)) {
                    print_frame(k, t, &run, fuser, last_list, compensation);
                }
                for g in run.truth[k].iter().flatten() {
                    let best = fuser
                        .world()
                        .iter()
                        .map(|o| (o.id, (o.state[0] - g.x_m).hypot(o.state[1] - g.y_m)))
                        .filter(|(_, d)| *d < 0.5)
                        .min_by(|a, b| a.1.total_cmp(&b.1))
                        .map_or(0, |(id, _)| id);
                    let r = runs.entry(g.id).or_default();
                    let last_id = r.iter().rev().map(|x| x.0).find(|id| *id != 0);
                    if best != 0 && last_id.is_some_and(|id| id != best) {
                        let d = (k.saturating_sub(10)..=k)
                            .map(|kk| nearest_other(kk, g.id))
                            .fold(f64::INFINITY, f64::min);
                        switches_near[BANDS_M.iter().position(|b| d < *b).unwrap_or(4)] += 1;
                    }
                    match r.last_mut() {
                        Some((id, _, end)) if *id == best && *end + 1 == k => *end = k,
                        _ => r.push((best, k, k)),
                    }
                }
            });
            println!(
                "{compensation:?}: id changes by nearest other truth in the second before \
                 (bands {BANDS_M:?} m, then farther): {switches_near:?}"
            );
            for (g, r) in runs {
                println!(
                    "  truth {g}: {}",
                    r.iter()
                        .map(|(id, a, b)| format!("{id}@{a}-{b}"))
                        .collect::<Vec<_>>()
                        .join(" ")
                );
            }
        }
    }

    fn print_frame(
        k: usize,
        t_ns: i64,
        run: &LocalRun,
        fuser: &Fuser,
        last_list: &[Option<usize>],
        compensation: Compensation,
    ) {
        let truth = run.truth[k].as_deref().unwrap_or_default();
        let near = |x: f64, y: f64| truth.iter().any(|g| (g.x_m - x).hypot(g.y_m - y) < 2.0);
        println!("{compensation:?} frame {k}:");
        for g in truth {
            println!("  truth {} at ({:.2}, {:.2})", g.id, g.x_m, g.y_m);
        }
        for o in fuser.world() {
            if near(o.state[0], o.state[1]) {
                let d = truth
                    .iter()
                    .map(|g| (g.id, (g.x_m - o.state[0]).hypot(g.y_m - o.state[1])))
                    .min_by(|a, b| a.1.total_cmp(&b.1))
                    .unwrap_or((0, f64::NAN));
                println!(
                    "  fused {} {:?} at ({:.2}, {:.2}) v {:.2} yaw {:.2} sd {:.2} from {:?}: {:.2} m from truth {}",
                    o.id,
                    o.class,
                    o.state[0],
                    o.state[1],
                    o.state[3],
                    o.state[2],
                    o.covariance[0][0].sqrt(),
                    o.sources,
                    d.1,
                    d.0
                );
            }
        }
        for (n, f) in last_list.iter().enumerate() {
            let Some(f) = *f else { continue };
            let l = &run.lists[n][f];
            for o in &l.objects {
                if near(o.state[0], o.state[1]) {
                    println!(
                        "  node {n} list {f} ({:.0} ms old) local {} at ({:.2}, {:.2}) v {:.2}",
                        (t_ns - l.capture_ns) as f64 * 1e-6,
                        o.local_id,
                        o.state[0],
                        o.state[1],
                        o.state[3]
                    );
                }
            }
        }
    }

    fn nearest_other_in(truth: &[Labeled], me: &Labeled) -> f64 {
        truth
            .iter()
            .filter(|g| g.id != me.id)
            .map(|g| (g.x_m - me.x_m).hypot(g.y_m - me.y_m))
            .fold(f64::INFINITY, f64::min)
    }
}

#[cfg(test)]
mod diagnose_delayed_fp {
    use super::*;

    /// The diagnostics' run (`DIAG_SCENARIO`, `DIAG_SEED`, 300 frames) and
    /// its arrivals at `DIAG_DELAY_MS` (150 by default) ± 8 ms.
    fn diag_run() -> (LocalRun, Vec<(i64, usize, usize)>) {
        let site = Site::hospital_hall();
        let name = std::env::var("DIAG_SCENARIO").unwrap_or_else(|_| "nine-people".into());
        let seed = crate::eval::diag_seed();
        let run = run_local(&site, &name, 300, seed, &NodeSettings::default()).unwrap();
        let delay_ms = crate::eval::diag_delay_ms();
        let mut rng = delay_rng(seed, &name, delay_ms, 8.0);
        let arrivals = arrivals(&run, LatencyModel::from_ms(delay_ms, 8.0), &mut rng);
        (run, arrivals)
    }

    /// The metric's matching of truths (rows) and fused objects (columns):
    /// Hungarian within the scoring gate.
    fn scored_pairs(
        truth: &[Labeled],
        world: &[corridor_perception::fusion::WorldObject],
    ) -> Vec<corridor_perception::assignment::Pair> {
        let gate_m = corridor_perception::metrics::DEFAULT_GATE_M;
        let costs = corridor_perception::assignment::CostMatrix::from_fn(
            truth.len(),
            world.len(),
            |i, j| {
                let d = (truth[i].x_m - world[j].state[0]).hypot(truth[i].y_m - world[j].state[1]);
                if d <= gate_m { d } else { f64::INFINITY }
            },
        );
        corridor_perception::assignment::solve(&costs)
    }

    /// The false positives of both methods at 150 ± 8 ms, as Table III
    /// scores them: for each unmatched fused object, whether a matched one
    /// lies within 1 m (a duplicate), or the nearest truth is farther (a lag
    /// or a ghost), and how many nodes formed it; then how many lie within
    /// 0.45 m of a matched object, and how many of one node lie 0.3–0.45 m
    /// from another track of that node at capture (BENCHMARKS, Table III,
    /// "One body, one track"). `DIAG_SCENARIO`, `DIAG_SEED`,
    /// `DIAG_DELAY_MS`; `DIAG_MIN_SEPARATION_M` sets
    /// `FusionConfig::min_separation_m` (0: the build before the rule).
    /// `cargo test -p corridor-sim --release delayed_fp -- --ignored --nocapture`
    #[test]
    #[ignore = "diagnostic printout"]
    fn delayed_fp() {
        let (run, arrivals) = diag_run();
        for compensation in [Compensation::Baseline, Compensation::DelayAware] {
            let defaults = FusionConfig::default();
            let config = FusionConfig {
                compensation,
                min_separation_m: std::env::var("DIAG_MIN_SEPARATION_M")
                    .ok()
                    .and_then(|v| v.parse().ok())
                    .unwrap_or(defaults.min_separation_m),
                ..defaults
            };
            let mut tally: std::collections::BTreeMap<String, usize> = Default::default();
            let mut frames: Vec<u64> = Vec::new();
            let (mut near_matched_045, mut own_node_03_045) = (0, 0);
            replay(&run, &arrivals, config, |k, _, fuser, last_list| {
                let Some(truth) = run.truth[k].as_deref() else {
                    return;
                };
                let world = fuser.world();
                // the distance from a node track to that node's nearest
                // other track in the list fused, at capture
                let own_node = |(n, local_id): (u32, u64)| {
                    let list = &run.lists[n as usize][last_list[n as usize]?];
                    let me = list.objects.iter().find(|o| o.local_id == local_id)?;
                    Some(
                        list.objects
                            .iter()
                            .filter(|o| o.local_id != local_id)
                            .map(|o| (o.state[0] - me.state[0]).hypot(o.state[1] - me.state[1]))
                            .fold(f64::INFINITY, f64::min),
                    )
                };
                let mut matched = vec![false; world.len()];
                for p in scored_pairs(truth, world) {
                    matched[p.col] = true;
                }
                for (j, o) in world.iter().enumerate().filter(|(j, _)| !matched[*j]) {
                    let near_truth = truth
                        .iter()
                        .map(|g| (g.x_m - o.state[0]).hypot(g.y_m - o.state[1]))
                        .fold(f64::INFINITY, f64::min);
                    let near_matched = world
                        .iter()
                        .enumerate()
                        .filter(|(i, _)| matched[*i] && *i != j)
                        .map(|(_, w)| (w.state[0] - o.state[0]).hypot(w.state[1] - o.state[1]))
                        .fold(f64::INFINITY, f64::min);
                    let kind = if near_truth <= 0.5 {
                        "duplicate (within 0.5 m of a truth another object took)"
                    } else if near_matched < 1.0 {
                        "beside a matched object (0.5-1 m)"
                    } else if near_truth < 1.0 {
                        "0.5-1 m from a truth (lag or overshoot)"
                    } else {
                        "no truth within 1 m (ghost or unseen person)"
                    };
                    *tally
                        .entry(format!(
                            "{kind}, {} source(s), {:?}",
                            o.sources.len(),
                            o.class
                        ))
                        .or_default() += 1;
                    frames.push(k as u64);
                    near_matched_045 += usize::from(near_matched < 0.45);
                    if let [source] = o.sources[..] {
                        own_node_03_045 +=
                            usize::from(own_node(source).is_some_and(|d| (0.3..0.45).contains(&d)));
                    }
                }
            });
            println!(
                "{compensation:?}: {tally:#?}\nframes {frames:?}\n\
                 false positives {}, within 0.45 m of a matched object {near_matched_045}, \
                 of one node 0.3-0.45 m from its node's other track {own_node_03_045}",
                frames.len()
            );
        }
    }

    /// How honest the served covariance is: for every fused object Table III
    /// matches to a truth, the squared Mahalanobis distance of the truth
    /// from the object under the object's position covariance (the position
    /// NEES; 2 on average for a consistent estimate), and how often the
    /// truth lies inside the 2σ ellipse the dashboard draws (86.5 % of the
    /// time for a consistent Gaussian) and inside the 95 % one (d² ≤ 5.99).
    /// Scenarios `DIAG_SCENARIOS` (all three by default), seeds
    /// `DIAG_SEEDS` (1-4), `DIAG_DELAY_MS` (150) ± 8 ms;
    /// `DIAG_CENTER_ACCEL=a:y` sets the center's person model's
    /// accelerations (m/s², rad/s²). BENCHMARKS, Table III, "How wide the
    /// served ellipses are".
    /// `cargo test -p corridor-sim --release served_ellipses -- --ignored --nocapture`
    #[test]
    #[ignore = "diagnostic printout"]
    fn served_ellipses() {
        let site = Site::hospital_hall();
        let list = |var: &str, default: &str| -> Vec<String> {
            std::env::var(var)
                .unwrap_or_else(|_| default.into())
                .split(',')
                .map(str::to_owned)
                .collect()
        };
        let scenarios = list("DIAG_SCENARIOS", "nine-people,four-people,three-people-bed");
        let seeds: Vec<u64> = list("DIAG_SEEDS", "1,2,3,4")
            .iter()
            .map(|s| s.parse().expect("a seed"))
            .collect();
        let delay_ms = crate::eval::diag_delay_ms();
        println!(
            "{:18} {:12} {:>6} {:>9} {:>10} {:>8} {:>8} {:>11} {:>10} {:>10}",
            "scenario",
            "method",
            "pairs",
            "mean NEES",
            "median",
            "in 2σ",
            "in 95 %",
            "least sd m",
            "rms err m",
            "rms sd m"
        );
        for name in &scenarios {
            let runs: Vec<_> = seeds
                .iter()
                .map(|&seed| {
                    let run = run_local(&site, name, 300, seed, &NodeSettings::default()).unwrap();
                    let mut rng = delay_rng(seed, name, delay_ms, 8.0);
                    let arrivals = arrivals(&run, LatencyModel::from_ms(delay_ms, 8.0), &mut rng);
                    (run, arrivals)
                })
                .collect();
            for compensation in [Compensation::Baseline, Compensation::DelayAware] {
                let mut config = FusionConfig {
                    compensation,
                    ..FusionConfig::default()
                };
                if let Some(v) = std::env::var("DIAG_CENTER_ACCEL")
                    .ok()
                    .filter(|v| !v.is_empty())
                {
                    // accel_sd:yaw_accel_sd of the center's person model
                    let (a, y) = v.split_once(':').expect("accel:yaw_accel");
                    config.person.accel_sd_mps2 = a.parse().expect("a number");
                    config.person.yaw_accel_sd_radps2 = y.parse().expect("a number");
                }
                let mut nees: Vec<f64> = Vec::new();
                let (mut err2, mut var) = (0.0, 0.0);
                let mut min_sd = f64::INFINITY;
                for (run, arrivals) in &runs {
                    replay(run, arrivals, config, |k, _, fuser, _| {
                        let Some(truth) = run.truth[k].as_deref() else {
                            return;
                        };
                        let world = fuser.world();
                        for p in scored_pairs(truth, world) {
                            let (g, o) = (&truth[p.row], &world[p.col]);
                            let e = [g.x_m - o.state[0], g.y_m - o.state[1]];
                            let c = &o.covariance;
                            let det = c[0][0] * c[1][1] - c[0][1] * c[1][0];
                            min_sd = min_sd.min(c[0][0].min(c[1][1]).sqrt());
                            err2 += e[0] * e[0] + e[1] * e[1];
                            var += c[0][0] + c[1][1];
                            nees.push(
                                (e[0] * (c[1][1] * e[0] - c[0][1] * e[1])
                                    + e[1] * (c[0][0] * e[1] - c[1][0] * e[0]))
                                    / det,
                            );
                        }
                    });
                }
                nees.sort_by(f64::total_cmp);
                let n = nees.len() as f64;
                let share = |d2: f64| nees.iter().filter(|&&v| v <= d2).count() as f64 / n;
                println!(
                    "{name:18} {:12} {:6} {:9.2} {:10.2} {:8.3} {:8.3} {:11.3} {:10.3} {:10.3}",
                    format!("{compensation:?}"),
                    nees.len(),
                    nees.iter().sum::<f64>() / n,
                    nees[nees.len() / 2],
                    share(4.0),
                    share(5.99),
                    min_sd,
                    (err2 / n).sqrt(),
                    (var / n).sqrt(),
                );
            }
        }
    }

    /// The truths one method matches and the other misses at 150 ± 8 ms (the
    /// recall difference of Table III), frame by frame, with the nearest
    /// fused object of each method. `DIAG_SCENARIO`, `DIAG_SEED`.
    /// `cargo test -p corridor-sim --release delayed_misses -- --ignored --nocapture`
    #[test]
    #[ignore = "diagnostic printout"]
    fn delayed_misses() {
        let (run, arrivals) = diag_run();
        // per method and frame, per truth: id, matched, nearest object's
        // distance and its number of sources
        type Seen = (u64, bool, f64, usize);
        let mut seen: Vec<Vec<Vec<Seen>>> = Vec::new();
        for compensation in [Compensation::Baseline, Compensation::DelayAware] {
            let config = FusionConfig {
                compensation,
                ..FusionConfig::default()
            };
            let mut per_frame = vec![Vec::new(); run.truth.len()];
            replay(&run, &arrivals, config, |k, _, fuser, _| {
                let Some(truth) = run.truth[k].as_deref() else {
                    return;
                };
                let world = fuser.world();
                let mut matched = vec![false; truth.len()];
                for p in scored_pairs(truth, world) {
                    matched[p.row] = true;
                }
                for (i, g) in truth.iter().enumerate() {
                    let (near, sources) = world
                        .iter()
                        .map(|o| {
                            (
                                (g.x_m - o.state[0]).hypot(g.y_m - o.state[1]),
                                o.sources.len(),
                            )
                        })
                        .min_by(|a, b| a.0.total_cmp(&b.0))
                        .unwrap_or((f64::INFINITY, 0));
                    per_frame[k].push((g.id, matched[i], near, sources));
                }
            });
            seen.push(per_frame);
        }
        let (mut only_baseline, mut only_aware) = (0, 0);
        for (k, (base, aware)) in seen[0].iter().zip(&seen[1]).enumerate() {
            for (b, a) in base.iter().zip(aware) {
                if b.1 != a.1 {
                    if b.1 {
                        only_baseline += 1;
                    } else {
                        only_aware += 1;
                    }
                    println!(
                        "frame {k} truth {}: baseline {} (nearest {:.2} m, {} source(s)), \
                         delay-aware {} (nearest {:.2} m, {} source(s))",
                        b.0,
                        if b.1 { "matched" } else { "missed" },
                        b.2,
                        b.3,
                        if a.1 { "matched" } else { "missed" },
                        a.2,
                        a.3
                    );
                }
            }
        }
        println!(
            "matched by the baseline only: {only_baseline}, by delay-aware only: {only_aware}"
        );
    }
}
