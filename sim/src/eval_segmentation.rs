//! The paper's over-segmentation, measured before tracking: what Table II's
//! DBSCAN1 shows in the paper ("low precision, worst on the bed") happens in
//! the clustering, and the candidate stage that all three methods share
//! joins most of it before the tracker. Per scenario, node and method, the
//! raw clusters (at least `CandidateFilter::min_points` returns) and the
//! candidates made of them, each named by the actor most of its returns hit.
//! A visible object (Table II's ground truth) found by one detection is a
//! true positive; every further detection of it (a fragment), and a
//! detection of the background or of a hidden person, counts against
//! precision.

use std::collections::{HashMap, HashSet};

use corridor_perception::cluster::ScanPoint;
use corridor_perception::pipeline::LocalPipeline;

use crate::eval::{combine_runs, learn_roi, mean_of, scan_point, table2_methods, visible_ids};
use crate::lidar::LidarPoint;
use crate::render::{RenderOptions, Renderer};
use crate::scenario::{ScenarioError, ScenarioSpec, Scene};
use crate::site::Site;

/// The two stages measured.
pub const STAGES: [&str; 2] = ["clusters", "candidates"];

/// One row: a method's detections at one stage on one node of a scenario.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct SegmentationRow {
    pub scenario: String,
    pub node: String,
    pub method: String,
    /// `clusters` or `candidates` ([`STAGES`]).
    pub stage: String,
    /// Visible objects found over detections.
    pub precision: f64,
    /// Visible objects found over visible objects.
    pub recall: f64,
    /// Detections of a found object, per found object (1: no fragments).
    pub detections_per_object: f64,
}

/// Counts at one stage: detections, visible objects found, detections of a
/// found object beyond its first (fragments), visible objects.
#[derive(Default, Clone, Copy)]
struct Counts {
    detections: usize,
    found: usize,
    fragments: usize,
    visible: usize,
}

impl Counts {
    /// One frame: each detection (its returns' input indices) is named by
    /// the actor most of its returns hit (0: background).
    fn add<'a>(
        &mut self,
        detections: impl IntoIterator<Item = &'a [u32]>,
        points: &[LidarPoint],
        visible: &HashSet<u32>,
    ) {
        let mut per_object: HashMap<u32, usize> = HashMap::new();
        for d in detections {
            self.detections += 1;
            let mut votes: HashMap<u32, usize> = HashMap::new();
            for &i in d {
                *votes.entry(points[i as usize].ground_truth_id).or_default() += 1;
            }
            let owner = votes
                .into_iter()
                .max_by_key(|&(id, n)| (n, std::cmp::Reverse(id)))
                .map_or(0, |(id, _)| id);
            if visible.contains(&owner) {
                *per_object.entry(owner).or_default() += 1;
            }
        }
        self.found += per_object.len();
        self.fragments += per_object.values().map(|n| n - 1).sum::<usize>();
        self.visible += visible.len();
    }

    fn row(&self, scenario: &str, node: &str, method: &str, stage: &str) -> SegmentationRow {
        let ratio = |a: usize, b: usize| a as f64 / b.max(1) as f64;
        SegmentationRow {
            scenario: scenario.to_owned(),
            node: node.to_owned(),
            method: method.to_owned(),
            stage: stage.to_owned(),
            precision: ratio(self.found, self.detections),
            recall: ratio(self.found, self.visible),
            detections_per_object: ratio(self.found + self.fragments, self.found),
        }
    }
}

/// Runs every Table II method's ROI, clustering and candidate stage on every
/// node of each scenario for `frames` frames. `progress(done, total)` after
/// each scenario × node.
///
/// # Errors
/// For an unknown scenario.
pub fn eval_segmentation(
    site: &Site,
    scenarios: &[String],
    frames: u64,
    seed: u64,
    local: &corridor_perception::pipeline::LocalConfig,
    mut progress: impl FnMut(usize, usize),
) -> Result<Vec<SegmentationRow>, ScenarioError> {
    let mut rows = Vec::new();
    let total = scenarios.len() * site.nodes.len();
    let mut done = 0;
    for name in scenarios {
        let scene = Scene::build(site.clone(), ScenarioSpec::named(name, seed)?)?;
        let renderer = Renderer::new(scene, RenderOptions::default());
        for (n, node) in site.nodes.iter().enumerate() {
            let rig = renderer.rig(n);
            let roi = learn_roi(site, rig, crate::eval::ROI_LEARN_FRAMES, seed)?;
            let methods = table2_methods(local);
            let pipes: Vec<LocalPipeline> = methods
                .iter()
                .map(|(_, config)| LocalPipeline {
                    geometry: rig.geometry.clone(),
                    lidar_to_map: rig.lidar_to_map,
                    roi: roi.clone(),
                    config: *config,
                })
                .collect();
            // per method: raw clusters, candidates
            let mut counts = vec![[Counts::default(); 2]; methods.len()];
            for k in 0..frames {
                let nf = renderer.node_frame(n, k);
                let pts: Vec<ScanPoint> = nf.points.iter().map(scan_point).collect();
                let visible = visible_ids(&renderer, &roi, rig, &nf.points, k);
                for (pipe, [raw, cand]) in pipes.iter().zip(&mut counts) {
                    let out = pipe.process(&pts);
                    let mut clusters: HashMap<i32, Vec<u32>> = HashMap::new();
                    for (i, &l) in out.labels.iter().enumerate() {
                        if l >= 0 {
                            clusters.entry(l).or_default().push(i as u32);
                        }
                    }
                    let min = pipe.config.filter.min_points;
                    raw.add(
                        clusters
                            .values()
                            .filter(|c| c.len() >= min)
                            .map(Vec::as_slice),
                        &nf.points,
                        &visible,
                    );
                    cand.add(
                        out.candidates.iter().map(|c| c.point_indices.as_slice()),
                        &nf.points,
                        &visible,
                    );
                }
            }
            for ((method, _), stages) in methods.iter().zip(&counts) {
                for (c, stage) in stages.iter().zip(STAGES) {
                    rows.push(c.row(name, &node.id, method, stage));
                }
            }
            done += 1;
            progress(done, total);
        }
    }
    Ok(rows)
}

/// The mean of the same rows over several seeds.
///
/// # Panics
/// If the runs hold different rows.
#[must_use]
pub fn mean_segmentation_rows(runs: &[Vec<SegmentationRow>]) -> Vec<SegmentationRow> {
    combine_runs(
        runs,
        |a, b| {
            (&a.scenario, &a.node, &a.method, &a.stage)
                == (&b.scenario, &b.node, &b.method, &b.stage)
        },
        |row, rows| SegmentationRow {
            precision: mean_of(rows, |r| r.precision),
            recall: mean_of(rows, |r| r.recall),
            detections_per_object: mean_of(rows, |r| r.detections_per_object),
            ..row.clone()
        },
    )
}

/// The rows as a text table.
#[must_use]
pub fn render_segmentation_table(rows: &[SegmentationRow]) -> String {
    use std::fmt::Write as _;
    let mut s = format!(
        "{:<18} {:<8} {:<13} {:<11} {:>9} {:>9} {:>18}\n",
        "scenario", "node", "method", "stage", "precision", "recall", "per object found"
    );
    for r in rows {
        let _ = writeln!(
            s,
            "{:<18} {:<8} {:<13} {:<11} {:>9.3} {:>9.3} {:>18.2}",
            r.scenario, r.node, r.method, r.stage, r.precision, r.recall, r.detections_per_object
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_candidate_stage_joins_what_the_clustering_cut() {
        let site = Site::hospital_hall();
        let rows = eval_segmentation(
            &site,
            &["three-people-bed".into()],
            8,
            1,
            &Default::default(),
            |_, _| {},
        )
        .expect("a known scenario");
        assert_eq!(rows.len(), 2 * 3 * STAGES.len());
        for r in &rows {
            assert!((0.0..=1.0).contains(&r.precision), "{r:?}");
            assert!((0.0..=1.0).contains(&r.recall), "{r:?}");
            assert!(r.recall > 0.3, "every method finds most objects: {r:?}");
            assert!(r.detections_per_object >= 1.0, "{r:?}");
        }
        for pair in rows.chunks(2) {
            let (raw, cand) = (&pair[0], &pair[1]);
            assert_eq!((raw.stage.as_str(), cand.stage.as_str()), STAGES.into());
            assert!(
                cand.detections_per_object <= raw.detections_per_object,
                "{raw:?} {cand:?}"
            );
            assert!(cand.precision >= raw.precision, "{raw:?} {cand:?}");
        }
        // DBSCAN1 cuts objects into several clusters
        let dbscan1_raw: Vec<_> = rows
            .iter()
            .filter(|r| r.method == "dbscan1" && r.stage == "clusters")
            .collect();
        assert!(
            dbscan1_raw.iter().all(|r| r.detections_per_object > 1.2),
            "{dbscan1_raw:?}"
        );
        assert!(
            eval_segmentation(
                &site,
                &["nowhere".into()],
                1,
                1,
                &Default::default(),
                |_, _| {}
            )
            .is_err()
        );
    }
}
