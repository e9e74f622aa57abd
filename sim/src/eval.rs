//! Evaluations on simulated ground truth: the paper's Table II (local
//! perception per scenario, node and method).

use corridor_perception::camera_fusion::{self, BoxKind, Detection, FusionParams, PixelBox};
use corridor_perception::cluster::{ClusterMethod, DbscanParams, ScanPatternParams, ScanPoint};
use corridor_perception::geometry::{Vec2, Vec3};
use corridor_perception::metrics::{Labeled, MotAccumulator};
use corridor_perception::pipeline::Candidate;
use corridor_perception::pipeline::{LocalConfig, LocalPipeline};
use corridor_perception::roi::{HeightBand, Roi, RoiGrid};
use corridor_perception::tracking::{TrackClass, Tracker, TrackerConfig};

use crate::lidar::{LidarPoint, LidarRig};
use crate::render::{RenderOptions, Renderer};
use crate::rng::Rng;
use crate::scenario::{ScenarioError, ScenarioSpec, Scene};
use crate::site::Site;

/// An object counts as visible to a node when at least this many of its
/// returns pass the node's ROI.
pub const MIN_VISIBLE_RETURNS: usize = 10;

/// Scans of the empty site each simulated node learns its ROI from.
pub const ROI_LEARN_FRAMES: u64 = 10;

/// What a node runs besides its ROI: the local settings every Table II
/// method shares (each sets its own clustering) and the tracker's (the
/// `[perception.local]` and `[perception.tracker]` tables of a node's TOML).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct NodeSettings {
    pub local: LocalConfig,
    pub tracker: TrackerConfig,
}

/// The three methods of Table II on `base`'s settings: the paper's two
/// DBSCANs, and the scan-pattern clustering with `base`'s own parameters
/// where it has scan-pattern ones (the defaults otherwise).
#[must_use]
pub fn table2_methods(base: &LocalConfig) -> Vec<(&'static str, LocalConfig)> {
    let with = |cluster| LocalConfig { cluster, ..*base };
    let scan_pattern = match base.cluster {
        ClusterMethod::ScanPattern(p) => p,
        ClusterMethod::Dbscan(_) => ScanPatternParams::default(),
    };
    vec![
        (
            "dbscan1",
            with(ClusterMethod::Dbscan(DbscanParams::DBSCAN1)),
        ),
        (
            "dbscan2",
            with(ClusterMethod::Dbscan(DbscanParams::DBSCAN2)),
        ),
        (
            "scan-pattern",
            with(ClusterMethod::ScanPattern(scan_pattern)),
        ),
    ]
}

/// Learns a node's ROI from `frames` scans of the empty site.
///
/// # Errors
/// Where the site's extent ([`Site::extent_m`]) is too large for a grid.
pub fn learn_roi(
    site: &Site,
    rig: &LidarRig,
    frames: u64,
    seed: u64,
) -> Result<Roi, corridor_perception::roi::RoiError> {
    let noise = crate::lidar::LidarNoise::default();
    let scans: Vec<Vec<Vec3>> = (0..frames)
        .map(|k| {
            let mut rng = Rng::derive(seed, &[7, k]);
            rig.scan(&[], &noise, &mut rng)
                .iter()
                .map(|p| rig.lidar_to_map.apply(lidar_xyz(p)))
                .collect()
        })
        .collect();
    let ([min_x, min_y], [max_x, max_y]) = site.extent_m();
    let band = HeightBand::default();
    let grid = RoiGrid::learn_background(
        scans.iter().map(Vec::as_slice),
        Vec2::new(min_x - 0.5, min_y - 0.5),
        Vec2::new(max_x + 0.5, max_y + 0.5),
        band,
    )?;
    Ok(Roi { grid, band })
}

fn lidar_xyz(p: &LidarPoint) -> Vec3 {
    Vec3::new(f64::from(p.x_m), f64::from(p.y_m), f64::from(p.z_m))
}

/// A simulated return as the clustering takes it.
#[must_use]
pub fn scan_point(p: &LidarPoint) -> ScanPoint {
    ScanPoint {
        position: lidar_xyz(p),
        ring: p.ring,
        azimuth_rad: f64::from(p.azimuth_rad),
        range_m: f64::from(p.range_m),
    }
}

/// One row of Table II.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct LocalRow {
    pub scenario: String,
    pub node: String,
    pub method: String,
    pub precision: f64,
    pub recall: f64,
    pub avg_de_m: f64,
    pub f1: f64,
    pub mota: f64,
    pub idf1: f64,
}

impl LocalRow {
    /// The row of `method` on `node` in `scenario`, from its metrics.
    #[must_use]
    pub fn new(
        scenario: &str,
        node: &str,
        method: &str,
        s: &corridor_perception::metrics::Summary,
    ) -> Self {
        Self {
            scenario: scenario.to_owned(),
            node: node.to_owned(),
            method: method.to_owned(),
            precision: s.precision,
            recall: s.recall,
            avg_de_m: s.avg_de_m,
            f1: s.f1,
            mota: s.mota,
            idf1: s.idf1,
        }
    }
}

/// Runs every method on every node of each scenario for `frames` frames.
/// `progress(done, total)` after each scenario × node.
///
/// # Errors
/// For an unknown scenario.
pub fn eval_local(
    site: &Site,
    scenarios: &[String],
    frames: u64,
    seed: u64,
    gate_m: f64,
    node_settings: &NodeSettings,
    mut progress: impl FnMut(usize, usize),
) -> Result<Vec<LocalRow>, ScenarioError> {
    let mut rows = Vec::new();
    let total = scenarios.len() * site.nodes.len();
    let mut done = 0;
    for name in scenarios {
        let scene = Scene::build(site.clone(), ScenarioSpec::named(name, seed)?)?;
        let renderer = Renderer::new(scene, RenderOptions::default());
        for (n, node) in site.nodes.iter().enumerate() {
            let rig = renderer.rig(n);
            let roi = learn_roi(site, rig, ROI_LEARN_FRAMES, seed)?;
            let cameras = node.cameras();
            let frames = (0..frames).map(|k| {
                let nf = renderer.node_frame(n, k);
                let gt = visible_ground_truth(&renderer, &roi, rig, &nf.points, k);
                (k, renderer.time_s(k), nf, Some(gt))
            });
            let scored = eval_node_frames(
                &rig.geometry,
                rig.lidar_to_map,
                &roi,
                &cameras,
                frames,
                node_settings,
                gate_m,
            );
            rows.extend(
                scored
                    .iter()
                    .map(|(method, s)| LocalRow::new(name, &node.id, method, s)),
            );
            done += 1;
            progress(done, total);
        }
    }
    Ok(rows)
}

/// One node's frames `(k, tracker time s, frame, ground truth)` through
/// every Table II method on the node's settings ([`table2_methods`], its
/// tracker settings); frames whose ground truth is `None` are tracked
/// but not scored. Used by the simulated tables and by recordings with
/// labels alike.
///
/// # Panics
/// If `gate_m` is not a positive finite gate.
pub fn eval_node_frames(
    geometry: &corridor_perception::geometry::LidarGeometry,
    lidar_to_map: corridor_perception::geometry::Iso3,
    roi: &Roi,
    cameras: &[corridor_perception::camera::Camera],
    frames: impl IntoIterator<Item = (u64, f64, crate::render::NodeFrame, Option<Vec<Labeled>>)>,
    node_settings: &NodeSettings,
    gate_m: f64,
) -> Vec<(&'static str, corridor_perception::metrics::Summary)> {
    let methods = table2_methods(&node_settings.local);
    let pipelines: Vec<LocalPipeline> = methods
        .iter()
        .map(|(_, config)| LocalPipeline {
            geometry: geometry.clone(),
            lidar_to_map,
            roi: roi.clone(),
            config: *config,
        })
        .collect();
    let mut accs: Vec<MotAccumulator> = methods
        .iter()
        .map(|_| MotAccumulator::new(gate_m).expect("valid gate"))
        .collect();
    let mut trackers: Vec<Tracker> = methods
        .iter()
        .map(|_| Tracker::new(node_settings.tracker))
        .collect();
    for (k, time_s, nf, gt) in frames {
        let points: Vec<ScanPoint> = nf.points.iter().map(scan_point).collect();
        for ((pipe, acc), tracker) in pipelines.iter().zip(&mut accs).zip(&mut trackers) {
            let out = pipe.process(&points);
            let meas = measurements(cameras, &nf, &out.candidates, &pipe.config.large);
            tracker.step(time_s, &meas);
            if let Some(gt) = &gt {
                let hyp: Vec<Labeled> = track_labels(tracker);
                acc.update(k, gt, &hyp).expect("ids unique and finite");
            }
        }
    }
    methods
        .iter()
        .zip(&accs)
        .map(|((method, _), acc)| (*method, acc.summary()))
        .collect()
}

/// The tracker's measurements of a frame's candidates: the LiDAR shape's
/// class, named by the cameras where it leaves the class open (a bed-shaped
/// cluster stays a bed: a pusher's box often matches it too).
#[must_use]
pub fn measurements(
    cameras: &[corridor_perception::camera::Camera],
    frame: &crate::render::NodeFrame,
    candidates: &[Candidate],
    large: &corridor_perception::pipeline::LargeObjectModel,
) -> Vec<corridor_perception::tracking::Measurement> {
    let classes = camera_classes(cameras, frame, candidates);
    candidates
        .iter()
        .zip(classes)
        .map(|(c, class)| {
            let mut m = c.measurement(large);
            if let Some(class) = class
                && m.class != TrackClass::Bed
            {
                m.class = class;
            }
            m
        })
        .collect()
}

/// The class the node's cameras give each candidate (ground-contact fusion),
/// `None` where no camera box matched it.
#[must_use]
pub fn camera_classes(
    cameras: &[corridor_perception::camera::Camera],
    frame: &crate::render::NodeFrame,
    candidates: &[Candidate],
) -> Vec<Option<TrackClass>> {
    let params = FusionParams::default();
    let mut best: Vec<Option<(TrackClass, f64)>> = vec![None; candidates.len()];
    for (cam, cf) in cameras.iter().zip(&frame.cameras) {
        let dets: Vec<Detection> = cf
            .detections
            .iter()
            .map(|d| Detection {
                kind: match d.class {
                    crate::detector::BoxClass::Person => BoxKind::Person,
                    crate::detector::BoxClass::Foot => BoxKind::Foot,
                    crate::detector::BoxClass::Bed => BoxKind::Bed,
                    crate::detector::BoxClass::Robot => BoxKind::Robot,
                },
                score: d.score,
                bbox: PixelBox {
                    x_min: d.box_px[0],
                    y_min: d.box_px[1],
                    x_max: d.box_px[2],
                    y_max: d.box_px[3],
                },
            })
            .collect();
        let h = cam.projection_matrix();
        let boxes = camera_fusion::ground_boxes(&h, &dets, &params);
        for (slot, got) in best.iter_mut().zip(camera_fusion::classify_candidates(
            cam, &boxes, candidates, &params,
        )) {
            if let Some((class, score)) = got
                && slot.is_none_or(|(_, s)| score > s)
            {
                *slot = Some((class, score));
            }
        }
    }
    best.into_iter().map(|b| b.map(|(c, _)| c)).collect()
}

/// Returns per ground-truth id that pass the node's ROI.
fn returns_in_roi(
    roi: &Roi,
    rig: &LidarRig,
    points: &[LidarPoint],
) -> std::collections::HashMap<u32, usize> {
    let mut count = std::collections::HashMap::<u32, usize>::new();
    for p in points {
        if p.ground_truth_id != 0 && roi.keep(rig.lidar_to_map.apply(lidar_xyz(p))) {
            *count.entry(p.ground_truth_id).or_insert(0) += 1;
        }
    }
    count
}

/// Ground-truth objects with at least [`MIN_VISIBLE_RETURNS`] returns in the
/// node's ROI.
pub fn visible_ground_truth(
    renderer: &Renderer,
    roi: &Roi,
    rig: &LidarRig,
    points: &[LidarPoint],
    k: u64,
) -> Vec<Labeled> {
    visible_among(renderer, &returns_in_roi(roi, rig, points), k)
}

/// The ground truth of frame `k` with at least [`MIN_VISIBLE_RETURNS`] of
/// `count` (returns per id in the node's ROI).
fn visible_among(
    renderer: &Renderer,
    count: &std::collections::HashMap<u32, usize>,
    k: u64,
) -> Vec<Labeled> {
    renderer
        .ground_truth(k)
        .iter()
        .filter(|a| count.get(&a.id).copied().unwrap_or(0) >= MIN_VISIBLE_RETURNS)
        .map(|a| Labeled {
            id: u64::from(a.id),
            x_m: a.position.x,
            y_m: a.position.y,
        })
        .collect()
}

/// The ids of the ground-truth objects with at least [`MIN_VISIBLE_RETURNS`]
/// returns in the node's ROI.
pub(crate) fn visible_ids(
    renderer: &Renderer,
    roi: &Roi,
    rig: &LidarRig,
    points: &[LidarPoint],
    k: u64,
) -> std::collections::HashSet<u32> {
    visible_ground_truth(renderer, roi, rig, points, k)
        .iter()
        .map(|g| u32::try_from(g.id).expect("actor ids are u32"))
        .collect()
}

/// Ground truth at the instant `stamp_unix_ns` that at least one node sees
/// (≥ [`MIN_VISIBLE_RETURNS`] returns in its ROI; `rois` by node): what a
/// live system's fused world should hold then. `k` draws the scan noise.
#[must_use]
pub fn visible_at(renderer: &Renderer, rois: &[Roi], k: u64, stamp_unix_ns: i64) -> Vec<Labeled> {
    let mut seen = std::collections::HashSet::new();
    for (n, roi) in rois.iter().enumerate() {
        let frame = renderer.node_frame_at(n, k, stamp_unix_ns);
        for (id, c) in returns_in_roi(roi, renderer.rig(n), &frame.points) {
            if c >= MIN_VISIBLE_RETURNS {
                seen.insert(id);
            }
        }
    }
    let t_s = (stamp_unix_ns - renderer.options.start_unix_ns) as f64 * 1e-9;
    renderer
        .scene
        .states_at(t_s)
        .iter()
        .filter(|a| seen.contains(&a.id))
        .map(|a| Labeled {
            id: u64::from(a.id),
            x_m: a.position.x,
            y_m: a.position.y,
        })
        .collect()
}

/// Rows of several seeds' runs combined row by row (all runs must hold the
/// same rows, in the same order: `same` checks; `combine` gets the first
/// run's row and that row of every run).
///
/// # Panics
/// If `same` says the runs hold different rows.
pub fn combine_runs<R: Clone>(
    runs: &[Vec<R>],
    same: impl Fn(&R, &R) -> bool,
    combine: impl Fn(&R, &[&R]) -> R,
) -> Vec<R> {
    let Some(first) = runs.first() else {
        return Vec::new();
    };
    first
        .iter()
        .enumerate()
        .map(|(i, row)| {
            let rows: Vec<&R> = runs.iter().map(|r| &r[i]).collect();
            assert!(
                rows.iter().all(|r| same(r, row)),
                "runs hold different rows"
            );
            combine(row, &rows)
        })
        .collect()
}

/// Mean of `f` over rows.
pub(crate) fn mean_of<R>(rows: &[&R], f: impl Fn(&R) -> f64) -> f64 {
    rows.iter().map(|r| f(r)).sum::<f64>() / rows.len().max(1) as f64
}

/// The mean of the same rows over several seeds (matched by scenario, node
/// and method).
///
/// # Panics
/// If the runs hold different rows.
#[must_use]
pub fn mean_local_rows(runs: &[Vec<LocalRow>]) -> Vec<LocalRow> {
    combine_runs(
        runs,
        |a, b| (&a.scenario, &a.node, &a.method) == (&b.scenario, &b.node, &b.method),
        |row, rows| LocalRow {
            precision: mean_of(rows, |r| r.precision),
            recall: mean_of(rows, |r| r.recall),
            avg_de_m: mean_of(rows, |r| r.avg_de_m),
            f1: mean_of(rows, |r| r.f1),
            mota: mean_of(rows, |r| r.mota),
            idf1: mean_of(rows, |r| r.idf1),
            ..row.clone()
        },
    )
}

/// The scenario seed of the diagnostics (ignored tests): `DIAG_SEED`, default 1.
#[cfg(test)]
pub(crate) fn diag_seed() -> u64 {
    std::env::var("DIAG_SEED")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1)
}

/// The mean link delay of the delay diagnostics: `DIAG_DELAY_MS`, default 150.
#[cfg(test)]
pub(crate) fn diag_delay_ms() -> f64 {
    std::env::var("DIAG_DELAY_MS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(150.0)
}

/// One node of a diagnostic's scenario (`DIAG_SEED`): frames 0..300 through
/// the default local pipeline and tracker; `each(k, renderer, frame, tracker,
/// visible truth, returns per truth id in the ROI)` after every tracker step.
#[cfg(test)]
pub(crate) fn diag_track_node(
    name: &str,
    n: usize,
    mut each: impl FnMut(
        u64,
        &Renderer,
        &corridor_perception::pipeline::LocalFrame,
        &Tracker,
        &[Labeled],
        &std::collections::HashMap<u32, usize>,
    ),
) {
    let site = Site::hospital_hall();
    let spec = ScenarioSpec::named(name, diag_seed()).expect("a known scenario");
    let renderer = Renderer::new(
        Scene::build(site.clone(), spec).expect("the scene builds"),
        RenderOptions::default(),
    );
    let rig = renderer.rig(n);
    let roi = learn_roi(&site, rig, 10, diag_seed()).expect("site walls bound the grid");
    let pipe = LocalPipeline {
        geometry: rig.geometry.clone(),
        lidar_to_map: rig.lidar_to_map,
        roi: roi.clone(),
        config: LocalConfig::default(),
    };
    let cameras = site.nodes[n].cameras();
    let mut tracker = Tracker::new(TrackerConfig::default());
    for k in 0..300 {
        let nf = renderer.node_frame(n, k);
        let pts: Vec<ScanPoint> = nf.points.iter().map(scan_point).collect();
        let out = pipe.process(&pts);
        let meas = measurements(&cameras, &nf, &out.candidates, &pipe.config.large);
        tracker.step(renderer.time_s(k), &meas);
        let returns = returns_in_roi(&roi, rig, &nf.points);
        let gt = visible_among(&renderer, &returns, k);
        each(k, &renderer, &out, &tracker, &gt, &returns);
    }
}

/// A tracker's reported tracks as metric hypotheses.
pub(crate) fn track_labels(tracker: &Tracker) -> Vec<Labeled> {
    tracker
        .reported()
        .map(|t| Labeled {
            id: t.id,
            x_m: t.state[0],
            y_m: t.state[1],
        })
        .collect()
}

/// Table II as text.
#[must_use]
pub fn render_local_table(rows: &[LocalRow]) -> String {
    use std::fmt::Write as _;
    let mut s = format!(
        "{:<18} {:<8} {:<13} {:>9} {:>9} {:>10} {:>7} {:>7} {:>7}\n",
        "scenario", "node", "method", "precision", "recall", "Avg.DE m", "F1", "MOTA", "IDF1"
    );
    for r in rows {
        let _ = writeln!(
            s,
            "{:<18} {:<8} {:<13} {:>9.4} {:>9.4} {:>10.4} {:>7.4} {:>7.4} {:>7.4}",
            r.scenario, r.node, r.method, r.precision, r.recall, r.avg_de_m, r.f1, r.mota, r.idf1
        );
    }
    s
}

#[cfg(test)]
mod diagnose {
    use super::*;

    /// Which updated confirmed tracks a return threshold keeps, by the
    /// cluster's returns and by its support at several radii (the larger of
    /// those and the ROI's returns around its centroid, which counts returns
    /// the clustering dropped; `Candidate::support`):
    /// kept tracks on a visible person (≈ true positives) and on a hidden one
    /// or nothing (false positives). The measurement is the candidate nearest
    /// the updated track. `DIAG_SCENARIO`, `DIAG_SEED`; `cargo test -p
    /// corridor-sim --release thin_track_support -- --ignored --nocapture`.
    #[test]
    #[ignore = "diagnostic printout"]
    fn thin_track_support() {
        let name = std::env::var("DIAG_SCENARIO").unwrap_or_else(|_| "nine-people".into());
        let radii = [0.25, 0.35, 0.45];
        let site = Site::hospital_hall();
        let spec = ScenarioSpec::named(&name, diag_seed()).unwrap();
        let renderer = Renderer::new(
            Scene::build(site.clone(), spec).unwrap(),
            RenderOptions::default(),
        );
        for n in 0..2 {
            let rig = renderer.rig(n);
            let roi = learn_roi(&site, rig, 10, diag_seed()).unwrap();
            let pipe = LocalPipeline {
                geometry: rig.geometry.clone(),
                lidar_to_map: rig.lidar_to_map,
                roi: roi.clone(),
                config: LocalConfig::default(),
            };
            let cameras = site.nodes[n].cameras();
            let mut tracker = Tracker::new(TrackerConfig {
                report_min_returns: 0,
                ..TrackerConfig::default()
            });
            // (cluster returns, support per radius, on a visible person)
            type Record = (usize, Vec<usize>, bool);
            let mut rec: Vec<Record> = Vec::new();
            for k in 0..300 {
                let nf = renderer.node_frame(n, k);
                let pts: Vec<ScanPoint> = nf.points.iter().map(scan_point).collect();
                let out = pipe.process(&pts);
                let meas = measurements(&cameras, &nf, &out.candidates, &pipe.config.large);
                tracker.step(renderer.time_s(k), &meas);
                let returns = returns_in_roi(&roi, rig, &nf.points);
                let gt = visible_among(&renderer, &returns, k);
                let roi_xy: Vec<Vec2> = nf
                    .points
                    .iter()
                    .map(|p| rig.lidar_to_map.apply(lidar_xyz(p)))
                    .filter(|m| roi.keep(*m))
                    .map(|m| m.xy())
                    .collect();
                for t in tracker.reported() {
                    let p = Vec2::new(t.state[0], t.state[1]);
                    let Some(c) = out
                        .candidates
                        .iter()
                        .min_by(|a, b| a.position.distance(p).total_cmp(&b.position.distance(p)))
                    else {
                        continue;
                    };
                    let support = radii
                        .iter()
                        .map(|r| {
                            let near = roi_xy.iter().filter(|q| q.distance(c.centroid) <= *r);
                            c.points.max(near.count())
                        })
                        .collect();
                    let on_visible = gt
                        .iter()
                        .any(|g| p.distance(Vec2::new(g.x_m, g.y_m)) <= 0.5);
                    rec.push((c.points, support, on_visible));
                }
            }
            let count = |keep: &dyn Fn(&Record) -> bool| {
                let tp = rec.iter().filter(|r| r.2 && keep(r)).count();
                let fp = rec.iter().filter(|r| !r.2 && keep(r)).count();
                (tp, fp)
            };
            println!("{name} node {n} seed {}:", diag_seed());
            for th in [0, 8, 9, 10] {
                let (tp, fp) = count(&|r| r.0 >= th);
                println!("   cluster >= {th:2}: tp {tp:6} fp {fp:5}");
            }
            for (i, r) in radii.iter().enumerate() {
                for th in [8, 10, 11, 12, 14] {
                    let (tp, fp) = count(&|x| x.1[i] >= th);
                    println!("   support({r}) >= {th:2}: tp {tp:6} fp {fp:5}");
                }
            }
        }
    }

    /// Where recall and precision go.
    /// `cargo test -p corridor-sim --release diagnose -- --ignored --nocapture`
    #[test]
    #[ignore = "diagnostic printout"]
    fn where_do_errors_come_from() {
        for name in ["nine-people", "four-people", "three-people-bed"] {
            let site = Site::hospital_hall();
            let scene = Scene::build(site.clone(), ScenarioSpec::named(name, 1).unwrap()).unwrap();
            let renderer = Renderer::new(scene, RenderOptions::default());
            for n in 0..2 {
                let rig = renderer.rig(n);
                let roi = learn_roi(&site, rig, 10, crate::eval::diag_seed()).unwrap();
                let eps: f64 = std::env::var("DIAG_EPS")
                    .ok()
                    .and_then(|v| v.parse().ok())
                    .unwrap_or(3.0);
                let params = ScanPatternParams {
                    eps_custom: eps,
                    ..ScanPatternParams::default()
                };
                let pipe = LocalPipeline {
                    geometry: rig.geometry.clone(),
                    lidar_to_map: rig.lidar_to_map,
                    roi: roi.clone(),
                    config: LocalConfig {
                        cluster: ClusterMethod::ScanPattern(params),
                        ..LocalConfig::default()
                    },
                };
                let mut split_parts = std::collections::BTreeMap::<String, usize>::new();
                let mut tally = std::collections::BTreeMap::<&str, usize>::new();
                for k in (0..150).step_by(3) {
                    let nf = renderer.node_frame(n, k);
                    let pts: Vec<ScanPoint> = nf.points.iter().map(scan_point).collect();
                    let out = pipe.process(&pts);
                    let gt = visible_ground_truth(&renderer, &roi, rig, &nf.points, k);
                    // majority owner of each candidate
                    let owner: Vec<u32> = out
                        .candidates
                        .iter()
                        .map(|c| {
                            let mut votes = std::collections::HashMap::<u32, usize>::new();
                            for &i in &c.point_indices {
                                *votes
                                    .entry(nf.points[i as usize].ground_truth_id)
                                    .or_insert(0) += 1;
                            }
                            *votes.iter().max_by_key(|(_, v)| **v).unwrap().0
                        })
                        .collect();
                    for g in &gt {
                        let id = g.id as u32;
                        let mine: Vec<usize> =
                            (0..owner.len()).filter(|&i| owner[i] == id).collect();
                        let key = if mine.is_empty() {
                            let in_other = out.candidates.iter().any(|c| {
                                c.point_indices
                                    .iter()
                                    .any(|&i| nf.points[i as usize].ground_truth_id == id)
                            });
                            if in_other {
                                "gt merged into another"
                            } else {
                                "gt lost (filtered/noise)"
                            }
                        } else {
                            let best = mine
                                .iter()
                                .map(|&i| {
                                    out.candidates[i].position.distance(Vec2::new(g.x_m, g.y_m))
                                })
                                .fold(f64::INFINITY, f64::min);
                            if mine.len() > 1 {
                                // which heights do the extra pieces cover?
                                let to_map = rig.lidar_to_map;
                                for &c in &mine {
                                    let zs: Vec<f64> = out.candidates[c]
                                        .point_indices
                                        .iter()
                                        .map(|&i| {
                                            let p = &nf.points[i as usize];
                                            to_map
                                                .apply(Vec3::new(
                                                    f64::from(p.x_m),
                                                    f64::from(p.y_m),
                                                    f64::from(p.z_m),
                                                ))
                                                .z
                                        })
                                        .collect();
                                    let lo = zs.iter().copied().fold(f64::INFINITY, f64::min);
                                    let hi = zs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                                    *split_parts
                                        .entry(format!("z{:.1}-{:.1}", lo, hi))
                                        .or_insert(0) += 1;
                                }
                            }
                            if best > 0.5 && std::env::var("DIAG_FAR").is_ok() {
                                for &c in &mine {
                                    let cc = &out.candidates[c];
                                    let a = renderer
                                        .ground_truth(k)
                                        .into_iter()
                                        .find(|a| u64::from(a.id) == g.id)
                                        .unwrap();
                                    println!(
                                        "far {:?} gt ({:.2},{:.2}) yaw {:.2} | cand ({:.2},{:.2}) len {:.2} wid {:.2} z {:.2}-{:.2} yaw {:.2} pts {}",
                                        a.class,
                                        g.x_m,
                                        g.y_m,
                                        a.yaw_rad,
                                        cc.position.x,
                                        cc.position.y,
                                        cc.length_m,
                                        cc.width_m,
                                        cc.z_min_m,
                                        cc.z_max_m,
                                        cc.yaw_rad,
                                        cc.points
                                    );
                                }
                            }
                            if best > 0.5 {
                                "gt candidate > 0.5 m"
                            } else if mine.len() > 1 {
                                "gt ok but split (extra FP)"
                            } else {
                                "gt ok"
                            }
                        };
                        *tally.entry(key).or_insert(0) += 1;
                    }
                    for (i, &o) in owner.iter().enumerate() {
                        if o == 0 {
                            *tally.entry("fp background").or_insert(0) += 1;
                        } else if !gt.iter().any(|g| g.id as u32 == o) {
                            *tally.entry("fp of invisible gt").or_insert(0) += 1;
                        }
                        let _ = i;
                    }
                }
                println!("{name} node {n}: {tally:?}");
                let mut parts: Vec<_> = split_parts.into_iter().collect();
                parts.sort_by_key(|(_, c)| std::cmp::Reverse(*c));
                println!(
                    "   split pieces by height: {:?}",
                    &parts[..parts.len().min(12)]
                );
            }
        }
    }
}

#[cfg(test)]
mod track_diagnose {
    use super::*;

    /// What the tracker's false positives are.
    /// `cargo test -p corridor-sim --release track_diagnose -- --ignored --nocapture`
    #[test]
    #[ignore = "diagnostic"]
    fn where_do_misses_come_from() {
        let name = std::env::var("DIAG_SCENARIO").unwrap_or_else(|_| "nine-people".into());
        for n in 0..2 {
            let mut tally = std::collections::BTreeMap::<String, usize>::new();
            crate::eval::diag_track_node(&name, n, |k, _, out, tracker, gt, _| {
                for g in gt {
                    let gp = Vec2::new(g.x_m, g.y_m);
                    let dt = tracker
                        .reported()
                        .map(|t| gp.distance(Vec2::new(t.state[0], t.state[1])))
                        .fold(f64::INFINITY, f64::min);
                    if dt <= 0.5 {
                        // is that track nearer another visible truth?
                        let t = tracker
                            .reported()
                            .min_by(|a, b| {
                                gp.distance(Vec2::new(a.state[0], a.state[1]))
                                    .total_cmp(&gp.distance(Vec2::new(b.state[0], b.state[1])))
                            })
                            .unwrap();
                        let tp = Vec2::new(t.state[0], t.state[1]);
                        let other = gt
                            .iter()
                            .filter(|o| o.id != g.id)
                            .map(|o| tp.distance(Vec2::new(o.x_m, o.y_m)))
                            .fold(f64::INFINITY, f64::min);
                        if other < tp.distance(gp) {
                            let sep = gt
                                .iter()
                                .filter(|o| o.id != g.id)
                                .map(|o| gp.distance(Vec2::new(o.x_m, o.y_m)))
                                .fold(f64::INFINITY, f64::min);
                            let cands = out
                                .candidates
                                .iter()
                                .filter(|c| gp.distance(c.position) < 0.5)
                                .count();
                            *tally
                                .entry(format!(
                                    "shared track, people {:.1} m apart, candidates near {cands}",
                                    (sep * 5.0).round() / 5.0
                                ))
                                .or_insert(0) += 1;
                        }
                        continue;
                    }
                    let dc = out
                        .candidates
                        .iter()
                        .map(|c| gp.distance(c.position))
                        .fold(f64::INFINITY, f64::min);
                    let band = |d: f64| {
                        if d < 0.5 {
                            "<0.5"
                        } else if d < 1.0 {
                            "0.5-1"
                        } else {
                            ">1"
                        }
                    };
                    let any_track = tracker
                        .tracks()
                        .iter()
                        .map(|t| gp.distance(Vec2::new(t.state[0], t.state[1])))
                        .fold(f64::INFINITY, f64::min);
                    let key = format!(
                        "k<10:{} candidate {} reported {} any-track {}",
                        k < 10,
                        band(dc),
                        band(dt),
                        band(any_track)
                    );
                    *tally.entry(key).or_insert(0) += 1;
                }
            });
            println!("{name} node {n} misses:");
            for (k, v) in &tally {
                println!("   {v:5}  {k}");
            }
        }
    }

    #[test]
    #[ignore = "diagnostic printout"]
    fn where_do_track_false_positives_come_from() {
        let name = std::env::var("DIAG_SCENARIO").unwrap_or_else(|_| "three-people-bed".into());
        for n in 0..2 {
            let mut tally = std::collections::BTreeMap::<String, usize>::new();
            crate::eval::diag_track_node(&name, n, |k, renderer, _, tracker, gt, returns| {
                let all = renderer.ground_truth(k);
                for t in tracker.reported() {
                    let p = Vec2::new(t.state[0], t.state[1]);
                    let near_visible = gt
                        .iter()
                        .map(|g| p.distance(Vec2::new(g.x_m, g.y_m)))
                        .fold(f64::INFINITY, f64::min);
                    if near_visible <= 0.5 {
                        continue;
                    }
                    let (nearest, d) = all
                        .iter()
                        .map(|a| (a, p.distance(a.position)))
                        .min_by(|x, y| x.1.total_cmp(&y.1))
                        .unwrap();
                    let key = format!(
                        "{:?} track near {:?} ({}) {} m, {}",
                        t.class,
                        nearest.class,
                        if gt.iter().any(|g| g.id == u64::from(nearest.id)) {
                            "visible"
                        } else {
                            "not visible"
                        },
                        if d < 0.5 {
                            "<0.5"
                        } else if d < 1.0 {
                            "0.5-1"
                        } else if d < 2.0 {
                            "1-2"
                        } else {
                            ">2"
                        },
                        if t.misses > 0 { "coasting" } else { "updated" }
                    );
                    // a person too hidden to count: how hidden
                    let key = if d < 0.5 && !gt.iter().any(|g| g.id == u64::from(nearest.id)) {
                        let n = returns.get(&nearest.id).copied().unwrap_or(0);
                        format!("{key}, {n} returns in the ROI")
                    } else {
                        key
                    };
                    *tally.entry(key).or_insert(0) += 1;
                }
            });
            println!("{name} node {n}:");
            for (k, v) in &tally {
                println!("   {v:5}  {k}");
            }
        }
    }
}

#[cfg(test)]
mod sweep {
    use super::*;

    /// Precision/recall of the scan-pattern method over a parameter grid.
    /// `cargo test -p corridor-sim --release sweep -- --ignored --nocapture`
    #[test]
    #[ignore = "parameter sweep printout"]
    fn scan_pattern_parameter_sweep() {
        let site = Site::hospital_hall();
        let setups: Vec<(String, Renderer, Vec<Roi>)> =
            ["nine-people", "four-people", "three-people-bed"]
                .iter()
                .map(|name| {
                    let scene =
                        Scene::build(site.clone(), ScenarioSpec::named(name, 1).unwrap()).unwrap();
                    let r = Renderer::new(scene, RenderOptions::default());
                    let rois = (0..2)
                        .map(|n| learn_roi(&site, r.rig(n), 10, 1).unwrap())
                        .collect();
                    ((*name).to_owned(), r, rois)
                })
                .collect();
        type Frames = Vec<(Vec<ScanPoint>, Vec<Labeled>)>;
        let frames: Vec<Vec<Frames>> = setups
            .iter()
            .map(|(_, r, rois)| {
                (0..2)
                    .map(|n| {
                        (0..120)
                            .step_by(2)
                            .map(|k| {
                                let nf = r.node_frame(n, k);
                                let gt = visible_ground_truth(r, &rois[n], r.rig(n), &nf.points, k);
                                (nf.points.iter().map(scan_point).collect(), gt)
                            })
                            .collect()
                    })
                    .collect()
            })
            .collect();
        let env = |k: &str, d: &str| std::env::var(k).unwrap_or_else(|_| d.to_owned());
        let eps_list: Vec<f64> = env("SWEEP_EPS", "1.5,2.0,2.5,3.0")
            .split(',')
            .map(|x| x.parse().unwrap())
            .collect();
        let nmin_list: Vec<f64> = env("SWEEP_NMIN", "3,4,6")
            .split(',')
            .map(|x| x.parse().unwrap())
            .collect();
        for &eps in &eps_list {
            for &n_min in &nmin_list {
                let params = ScanPatternParams {
                    eps_custom: eps,
                    n_min,
                    ..ScanPatternParams::default()
                };
                let mut line = format!("eps {eps:.2} nmin {n_min:.1}:");
                for (si, (name, r, rois)) in setups.iter().enumerate() {
                    for n in 0..2 {
                        let pipe = LocalPipeline {
                            geometry: r.rig(n).geometry.clone(),
                            lidar_to_map: r.rig(n).lidar_to_map,
                            roi: rois[n].clone(),
                            config: LocalConfig {
                                cluster: ClusterMethod::ScanPattern(params),
                                stack_merge_m: std::env::var("SWEEP_STACK")
                                    .ok()
                                    .and_then(|v| v.parse().ok())
                                    .unwrap_or(0.3),
                                ..LocalConfig::default()
                            },
                        };
                        let mut acc = MotAccumulator::new(0.5).unwrap();
                        for (k, (pts, gt)) in frames[si][n].iter().enumerate() {
                            let hyp: Vec<Labeled> = pipe
                                .process(pts)
                                .candidates
                                .iter()
                                .enumerate()
                                .map(|(i, c)| Labeled {
                                    id: k as u64 * 1000 + i as u64,
                                    x_m: c.position.x,
                                    y_m: c.position.y,
                                })
                                .collect();
                            acc.update(k as u64, gt, &hyp).unwrap();
                        }
                        let s = acc.summary();
                        line += &format!(
                            " {}{} P{:.3} R{:.3} DE{:.3} |",
                            &name[..4],
                            n,
                            s.precision,
                            s.recall,
                            s.avg_de_m
                        );
                    }
                }
                println!("{line}");
            }
        }
    }
}

#[cfg(test)]
mod fixtures {
    use super::*;

    /// Writes `tests/fixtures/dbscan/points.csv`: the returns of one
    /// simulated scan (nine-people, seed 1, frame 40, node-a) between floor
    /// and ceiling and within 14 m — people, walls, a pillar — in the lidar
    /// frame. `cargo test -p corridor-sim write_dbscan_fixture -- --ignored`
    #[test]
    #[ignore = "regenerates a committed fixture"]
    fn write_dbscan_fixture() {
        use std::fmt::Write as _;
        let site = Site::hospital_hall();
        let scene =
            Scene::build(site.clone(), ScenarioSpec::named("nine-people", 1).unwrap()).unwrap();
        let renderer = Renderer::new(scene, RenderOptions::default());
        let rig = renderer.rig(0);
        let roi = learn_roi(&site, rig, 10, crate::eval::diag_seed()).unwrap();
        let nf = renderer.node_frame(0, 40);
        let mut s = String::from("x,y,z\n");
        for p in &nf.points {
            let m = rig.lidar_to_map.apply(lidar_xyz(p));
            if roi.band.min_z_m <= m.z && m.z <= roi.band.max_z_m && p.range_m <= 14.0 {
                let _ = writeln!(s, "{:.6},{:.6},{:.6}", p.x_m, p.y_m, p.z_m);
            }
        }
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../tests/fixtures/dbscan/points.csv"
        );
        std::fs::write(path, s).unwrap();
    }
}

#[cfg(test)]
mod id_diagnose {
    #[test]
    #[ignore = "diagnostic printout"]
    fn id_runs_per_truth() {
        let name = std::env::var("DIAG_SCENARIO").unwrap_or_else(|_| "four-people".into());
        let n: usize = std::env::var("DIAG_NODE")
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(1);
        let mut runs: std::collections::BTreeMap<u64, Vec<(u64, u64, u64)>> = Default::default();
        crate::eval::diag_track_node(&name, n, |k, _, _, tracker, gt, _| {
            for g in gt {
                let best = tracker
                    .reported()
                    .map(|t| (t.id, (t.state[0] - g.x_m).hypot(t.state[1] - g.y_m)))
                    .filter(|(_, d)| *d < 0.5)
                    .min_by(|a, b| a.1.total_cmp(&b.1))
                    .map_or(0, |(id, _)| id);
                let r = runs.entry(g.id).or_default();
                match r.last_mut() {
                    Some((id, _, end)) if *id == best && *end + 1 == k => *end = k,
                    _ => r.push((best, k, k)),
                }
            }
        });
        for (g, r) in runs {
            println!(
                "truth {g}: {}",
                r.iter()
                    .map(|(id, a, b)| format!("{id}@{a}-{b}"))
                    .collect::<Vec<_>>()
                    .join(" ")
            );
        }
    }
}

#[cfg(test)]
mod dont_care_diagnose {
    use super::*;
    use corridor_perception::assignment::{self, CostMatrix};

    /// Table II's scan-pattern precision as scored (a track on a person with
    /// fewer than 10 returns in the ROI is a false positive) and with a
    /// don't-care rule (such a track is left out, as py-motmetrics' MOT16
    /// preprocessing leaves out hypotheses matched to distractors): each
    /// frame's tracks are matched to every actor, visible or not, within the
    /// gate; those matched to an actor that is not visible are dropped.
    /// `DIAG_SEED`. `cargo test -p corridor-sim --release dont_care -- --ignored --nocapture`
    #[test]
    #[ignore = "diagnostic printout"]
    fn precision_with_a_dont_care_rule() {
        let gate_m = corridor_perception::metrics::DEFAULT_GATE_M;
        for name in crate::scenario::SCENARIOS {
            for n in 0..2 {
                let mut strict = MotAccumulator::new(gate_m).unwrap();
                let mut dont_care = MotAccumulator::new(gate_m).unwrap();
                diag_track_node(name, n, |k, renderer, _, tracker, visible, _| {
                    let hyps: Vec<Labeled> = track_labels(tracker);
                    strict.update(k, visible, &hyps).unwrap();
                    let all = renderer.ground_truth(k);
                    let dist = CostMatrix::from_fn(all.len(), hyps.len(), |r, c| {
                        let d = (all[r].position.x - hyps[c].x_m)
                            .hypot(all[r].position.y - hyps[c].y_m);
                        if d <= gate_m { d } else { f64::INFINITY }
                    });
                    let mut keep = vec![true; hyps.len()];
                    for p in assignment::solve(&dist) {
                        let id = u64::from(all[p.row].id);
                        if !visible.iter().any(|g| g.id == id) {
                            keep[p.col] = false;
                        }
                    }
                    let kept: Vec<Labeled> = hyps
                        .iter()
                        .zip(&keep)
                        .filter(|(_, k)| **k)
                        .map(|(h, _)| *h)
                        .collect();
                    dont_care.update(k, visible, &kept).unwrap();
                });
                let (s, d) = (strict.summary(), dont_care.summary());
                println!(
                    "{name:<17} node {n}: precision {:.3} -> {:.3} with don't-care, recall {:.3} -> {:.3}",
                    s.precision, d.precision, s.recall, d.recall
                );
            }
        }
    }
}

#[cfg(test)]
mod bed_placement {
    use super::*;
    use corridor_perception::pipeline::LargeObjectModel;

    /// The bed's candidate in each frame of `three-people-bed` seen by
    /// `nodes` (the candidate most of whose returns are the bed's), placed
    /// with and without [`LargeObjectModel::partial_side_evidence`]:
    /// `each(node, frame, errors with, errors without)`, each candidate's in
    /// metres from the bed's true centre, nearest first (none where no
    /// candidate is the bed's).
    fn bed_errors(
        seed: u64,
        nodes: std::ops::Range<usize>,
        frames: std::ops::Range<u64>,
        mut each: impl FnMut(usize, u64, &[f64], &[f64]),
    ) {
        let site = Site::hospital_hall();
        let spec = ScenarioSpec::named("three-people-bed", seed).expect("a known scenario");
        let renderer = Renderer::new(
            Scene::build(site.clone(), spec).expect("the scene builds"),
            RenderOptions::default(),
        );
        for n in nodes {
            let rig = renderer.rig(n);
            let roi = learn_roi(&site, rig, 10, seed).expect("site walls bound the grid");
            let pipe = |partial_side_evidence| LocalPipeline {
                geometry: rig.geometry.clone(),
                lidar_to_map: rig.lidar_to_map,
                roi: roi.clone(),
                config: LocalConfig {
                    large: LargeObjectModel {
                        partial_side_evidence,
                        ..LargeObjectModel::default()
                    },
                    ..LocalConfig::default()
                },
            };
            let (on, off) = (pipe(true), pipe(false));
            for k in frames.clone() {
                let truth = renderer.ground_truth(k);
                let Some(bed) = truth
                    .iter()
                    .find(|a| a.class == crate::actors::ActorClass::Bed)
                else {
                    continue;
                };
                let nf = renderer.node_frame(n, k);
                let pts: Vec<ScanPoint> = nf.points.iter().map(scan_point).collect();
                let error = |pipe: &LocalPipeline| {
                    pipe.process(&pts)
                        .candidates
                        .iter()
                        .filter(|c| {
                            let on_bed = c
                                .point_indices
                                .iter()
                                .filter(|&&i| nf.points[i as usize].ground_truth_id == bed.id)
                                .count();
                            on_bed * 2 > c.point_indices.len()
                        })
                        .map(|c| c.position.distance(bed.position))
                        .collect::<Vec<f64>>()
                };
                let (mut with, mut without) = (error(&on), error(&off));
                with.sort_by(f64::total_cmp);
                without.sort_by(f64::total_cmp);
                each(n, k, &with, &without);
            }
        }
    }

    /// In `three-people-bed` seed 18 the bed turns a corner past a person who
    /// hides its near end from node 1, which sees 1.3-1.5 m of one side and
    /// the headboard at the far end over the bed. Laid out from the side's
    /// visible edge facing the sensor, the bed was placed 0.26-0.78 m too far
    /// on in frames 98-110 (and the delay-aware fusion carried it further);
    /// its far end seen whole places it.
    #[test]
    fn a_bed_whose_near_end_is_hidden_is_placed_by_the_end_it_shows() {
        let (mut with, mut without) = (0.0_f64, 0.0_f64);
        bed_errors(18, 1..2, 98..111, |_, _, on, off| {
            with = with.max(on.first().copied().unwrap_or(f64::INFINITY));
            without = without.max(off.first().copied().unwrap_or(f64::INFINITY));
        });
        assert!(with < 0.1, "placed up to {with:.2} m off");
        assert!(without > 0.5, "without the ends' evidence: {without:.2} m");
    }

    /// Bed placements 0.3 m or more off, with and without
    /// [`LargeObjectModel::partial_side_evidence`], over `DIAG_SEEDS` (default
    /// 1-8; a range `a-b`), frames `DIAG_FRAMES` (default 0-299); `DIAG_ALL`
    /// prints every frame, not only those it moves.
    /// `cargo test -p corridor-sim --release --lib bed_placement_errors -- --ignored --nocapture`
    #[test]
    #[ignore = "diagnostic printout"]
    fn bed_placement_errors() {
        let seeds = std::env::var("DIAG_SEEDS").unwrap_or_else(|_| "1-8".into());
        let (a, b) = seeds.split_once('-').unwrap_or((&seeds, &seeds));
        let (a, b): (u64, u64) = (a.parse().unwrap(), b.parse().unwrap());
        let (mut seen, mut off_on, mut off_off, mut sum_on, mut sum_off) = (0, 0, 0, 0.0, 0.0);
        let frames = || {
            std::env::var("DIAG_FRAMES")
                .ok()
                .and_then(|f| {
                    let (a, b) = f.split_once('-')?;
                    Some(a.parse().ok()?..b.parse::<u64>().ok()? + 1)
                })
                .unwrap_or(0..300)
        };
        for seed in a..=b {
            bed_errors(seed, 0..2, frames(), |n, k, all_on, all_off| {
                if all_on != all_off || std::env::var("DIAG_ALL").is_ok() {
                    println!("seed {seed} node {n} frame {k}: {all_off:.2?} m -> {all_on:.2?} m");
                }
                let (Some(&on), Some(&off)) = (all_on.first(), all_off.first()) else {
                    return;
                };
                seen += 1;
                off_on += usize::from(on >= 0.3);
                off_off += usize::from(off >= 0.3);
                sum_on += on;
                sum_off += off;
            });
        }
        println!(
            "{seen} node frames with the bed: {off_off} placed 0.3 m or more off without the ends' evidence, \
             {off_on} with it; mean error {:.4} -> {:.4} m",
            sum_off / f64::from(seen),
            sum_on / f64::from(seen)
        );
    }
}
