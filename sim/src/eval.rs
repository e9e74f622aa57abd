//! Evaluations on simulated ground truth: the paper's Table II (local
//! perception per scenario, node and method).

use corridor_perception::cluster::{ClusterMethod, DbscanParams, ScanPatternParams, ScanPoint};
use corridor_perception::geometry::{Vec2, Vec3};
use corridor_perception::metrics::{Labeled, MotAccumulator};
use corridor_perception::pipeline::{LocalConfig, LocalPipeline};
use corridor_perception::roi::{HeightBand, Roi, RoiGrid};

use crate::lidar::{LidarPoint, LidarRig};
use crate::render::{RenderOptions, Renderer};
use crate::rng::Rng;
use crate::scenario::{ScenarioError, ScenarioSpec, Scene};
use crate::site::Site;

/// An object counts as visible to a node when at least this many of its
/// returns pass the node's ROI.
pub const MIN_VISIBLE_RETURNS: usize = 10;

/// The three methods of Table II.
#[must_use]
pub fn table2_methods() -> Vec<(&'static str, LocalConfig)> {
    let with = |cluster| LocalConfig {
        cluster,
        ..LocalConfig::default()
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
            with(ClusterMethod::ScanPattern(ScanPatternParams::default())),
        ),
    ]
}

/// Learns a node's ROI from `frames` scans of the empty site.
///
/// # Errors
/// Never for a valid site (the bounds come from its walls).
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
    let xs = site.walls.iter().flat_map(|w| [w.from[0], w.to[0]]);
    let ys = site.walls.iter().flat_map(|w| [w.from[1], w.to[1]]);
    let (min_x, max_x) = xs.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
        (a.min(x), b.max(x))
    });
    let (min_y, max_y) = ys.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), y| {
        (a.min(y), b.max(y))
    });
    let band = HeightBand::default();
    let grid = RoiGrid::learn(
        scans.iter().map(Vec::as_slice),
        Vec2::new(min_x - 0.5, min_y - 0.5),
        Vec2::new(max_x + 0.5, max_y + 0.5),
        0.1,
        band,
        0.2,
        1,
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
    mut progress: impl FnMut(usize, usize),
) -> Result<Vec<LocalRow>, ScenarioError> {
    let methods = table2_methods();
    let mut rows = Vec::new();
    let total = scenarios.len() * site.nodes.len();
    let mut done = 0;
    for name in scenarios {
        let scene = Scene::build(site.clone(), ScenarioSpec::named(name, seed)?)?;
        let renderer = Renderer::new(scene, RenderOptions::default());
        for (n, node) in site.nodes.iter().enumerate() {
            let rig = renderer.rig(n);
            let roi = learn_roi(site, rig, 10, seed).expect("site walls bound the grid");
            let pipelines: Vec<LocalPipeline> = methods
                .iter()
                .map(|(_, config)| LocalPipeline {
                    geometry: rig.geometry.clone(),
                    lidar_to_map: rig.lidar_to_map,
                    roi: roi.clone(),
                    config: *config,
                })
                .collect();
            let mut accs: Vec<MotAccumulator> = methods
                .iter()
                .map(|_| MotAccumulator::new(gate_m).expect("valid gate"))
                .collect();
            for k in 0..frames {
                let nf = renderer.node_frame(n, k);
                let points: Vec<ScanPoint> = nf.points.iter().map(scan_point).collect();
                let gt = visible_ground_truth(&renderer, &roi, rig, &nf.points, k);
                for (pipe, acc) in pipelines.iter().zip(&mut accs) {
                    let out = pipe.process(&points);
                    let hyp: Vec<Labeled> = out
                        .candidates
                        .iter()
                        .enumerate()
                        .map(|(i, c)| Labeled {
                            id: k * 10_000 + i as u64,
                            x_m: c.position.x,
                            y_m: c.position.y,
                        })
                        .collect();
                    acc.update(k, &gt, &hyp).expect("ids unique and finite");
                }
            }
            for ((method, _), acc) in methods.iter().zip(&accs) {
                let s = acc.summary();
                rows.push(LocalRow {
                    scenario: name.clone(),
                    node: node.id.clone(),
                    method: (*method).to_owned(),
                    precision: s.precision,
                    recall: s.recall,
                    avg_de_m: s.avg_de_m,
                    f1: s.f1,
                });
            }
            done += 1;
            progress(done, total);
        }
    }
    Ok(rows)
}

/// Ground-truth objects with at least [`MIN_VISIBLE_RETURNS`] returns in the
/// node's ROI.
fn visible_ground_truth(
    renderer: &Renderer,
    roi: &Roi,
    rig: &LidarRig,
    points: &[LidarPoint],
    k: u64,
) -> Vec<Labeled> {
    let mut count = std::collections::HashMap::<u32, usize>::new();
    for p in points {
        if p.ground_truth_id != 0 && roi.keep(rig.lidar_to_map.apply(lidar_xyz(p))) {
            *count.entry(p.ground_truth_id).or_insert(0) += 1;
        }
    }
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

/// Table II as text.
#[must_use]
pub fn render_local_table(rows: &[LocalRow]) -> String {
    use std::fmt::Write as _;
    let mut s = format!(
        "{:<18} {:<8} {:<13} {:>9} {:>9} {:>10} {:>7}\n",
        "scenario", "node", "method", "precision", "recall", "Avg.DE m", "F1"
    );
    for r in rows {
        let _ = writeln!(
            s,
            "{:<18} {:<8} {:<13} {:>9.4} {:>9.4} {:>10.4} {:>7.4}",
            r.scenario, r.node, r.method, r.precision, r.recall, r.avg_de_m, r.f1
        );
    }
    s
}

#[cfg(test)]
mod diagnose {
    use super::*;

    /// `cargo test -p corridor-sim --release diagnose -- --ignored --nocapture`
    #[test]
    #[ignore = "diagnostic printout"]
    fn where_do_false_positives_come_from() {
        for name in ["three-people-bed", "nine-people"] {
            let site = Site::hospital_hall();
            let scene = Scene::build(site.clone(), ScenarioSpec::named(name, 1).unwrap()).unwrap();
            let renderer = Renderer::new(scene, RenderOptions::default());
            for n in 0..2 {
                let rig = renderer.rig(n);
                let roi = learn_roi(&site, rig, 10, 1).unwrap();
                let pipe = LocalPipeline {
                    geometry: rig.geometry.clone(),
                    lidar_to_map: rig.lidar_to_map,
                    roi: roi.clone(),
                    config: LocalConfig::default(),
                };
                let (mut background, mut split, mut merged, mut total) = (0, 0, 0, 0);
                let mut split_by_class = std::collections::BTreeMap::<String, usize>::new();
                for k in (0..100).step_by(2) {
                    let nf = renderer.node_frame(n, k);
                    let pts: Vec<ScanPoint> = nf.points.iter().map(scan_point).collect();
                    let out = pipe.process(&pts);
                    let mut per_gt = std::collections::HashMap::<u32, usize>::new();
                    for c in &out.candidates {
                        total += 1;
                        let mut votes = std::collections::HashMap::<u32, usize>::new();
                        for &i in &c.point_indices {
                            *votes
                                .entry(nf.points[i as usize].ground_truth_id)
                                .or_insert(0) += 1;
                        }
                        let (&top, &cnt) = votes.iter().max_by_key(|(_, c)| **c).unwrap();
                        if top == 0 {
                            background += 1;
                        } else {
                            *per_gt.entry(top).or_insert(0) += 1;
                        }
                        if votes.len() > 1 && votes.values().filter(|&&v| v * 5 > cnt).count() > 1 {
                            merged += 1;
                        }
                    }
                    for (id, c) in per_gt {
                        if c > 1 {
                            split += c - 1;
                            let class = format!(
                                "{:?}",
                                renderer
                                    .scene
                                    .actors
                                    .iter()
                                    .find(|a| a.id == id)
                                    .unwrap()
                                    .class
                            );
                            *split_by_class.entry(class).or_insert(0) += c - 1;
                        }
                    }
                }
                println!(
                    "{name} node {n}: candidates {total}, background {background}, extra pieces {split} {split_by_class:?}, merged {merged}"
                );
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
        let roi = learn_roi(&site, rig, 10, 1).unwrap();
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
