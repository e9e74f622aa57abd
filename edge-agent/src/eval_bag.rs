//! Table II on a real recording: a node's bag through every local method,
//! scored against labels (`corridor eval local --bag … --labels …`).
//!
//! Frames are the bag's scans in order (frame 0 = the first scan). Every
//! frame from the first to the last labelled one is scored; a frame inside
//! that span without labels has no objects (so false alarms there count),
//! as an empty BEV image in a CVAT export does.

use corridor_sensor_io::labels::Labels;
use corridor_sim::eval::{LocalRow, NodeSettings, eval_node_frames};

use crate::bag_source::BagReplay;
use crate::config::{BagSource, PerceptionSection};
use crate::source::SourceError;

#[derive(Debug, thiserror::Error)]
pub enum EvalBagError {
    #[error(transparent)]
    Source(#[from] SourceError),
    #[error("ROI: {0}")]
    Roi(String),
    #[error("the labels hold no frame")]
    NoLabels,
    #[error("the labels go to frame {last}, but the bag has {scans} scans")]
    PastTheEnd { last: u64, scans: u64 },
}

/// Runs the Table II methods over the bag of `source` on the node's
/// `perception` settings (each method its own clustering) and scores them
/// against `labels`; `progress(scans done)` after each scan.
///
/// # Errors
/// An unreadable bag, no usable ROI, labels that are empty or past the
/// bag's end.
pub fn eval_bag(
    source: &BagSource,
    node_id: &str,
    perception: &PerceptionSection,
    labels: &Labels,
    gate_m: f64,
    mut progress: impl FnMut(u64),
) -> Result<Vec<LocalRow>, EvalBagError> {
    let (Some(&first), Some(&last)) = (labels.keys().next(), labels.keys().next_back()) else {
        return Err(EvalBagError::NoLabels);
    };
    let replay = BagReplay::open(source, node_id, perception.roi_learn_frames)?;
    let roi = crate::roi::map_or_learned(perception.roi_map.as_deref(), &replay.first_scans_map)
        .map_err(EvalBagError::Roi)?;
    let t0 = replay.span_unix_ns.0;
    let mut scans = 0_u64;
    let frames = std::iter::from_fn(|| {
        let frame = replay.frames.next_frame()?;
        let k = scans;
        scans += 1;
        progress(scans);
        let gt = (first..=last)
            .contains(&k)
            .then(|| labels.get(&k).cloned().unwrap_or_default());
        Some((k, (frame.capture_unix_ns - t0) as f64 * 1e-9, frame, gt))
    });
    let scored = eval_node_frames(
        &replay.geometry,
        replay.lidar_to_map,
        &roi,
        &replay.cameras,
        frames,
        &NodeSettings {
            local: perception.local,
            tracker: perception.tracker,
        },
        gate_m,
    );
    if last >= scans {
        return Err(EvalBagError::PastTheEnd { last, scans });
    }
    let name = source.path.file_name().map_or_else(
        || source.path.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    );
    Ok(scored
        .iter()
        .map(|(method, s)| LocalRow::new(&name, node_id, method, s))
        .collect())
}

/// One node of a recording for Table III: its bag source, id and perception.
#[derive(Debug, Clone)]
pub struct BagNode {
    pub source: BagSource,
    pub node_id: String,
    pub perception: PerceptionSection,
}

/// Table III on a recording: each node's bag through its own `[perception]`
/// settings (what `corridor edge` runs; by default the scan-pattern
/// method), its lists then delayed and fused at the first node's scan
/// instants (the fusion clock), scored against `labels` in `map` (frame =
/// the first node's scan index; the span rule of [`eval_bag`]).
///
/// # Errors
/// As [`eval_bag`].
pub fn eval_delay_bags(
    nodes: &[BagNode],
    labels: &Labels,
    eval: &corridor_sim::eval_delay::DelayEval,
    mut progress: impl FnMut(usize),
) -> Result<Vec<corridor_sim::eval_delay::DelayCell>, EvalBagError> {
    use corridor_perception::pipeline::LocalPipeline;
    use corridor_sim::eval_delay::{LocalRun, delay_cells, node_lists};
    let (Some(&first), Some(&last)) = (labels.keys().next(), labels.keys().next_back()) else {
        return Err(EvalBagError::NoLabels);
    };
    let mut lists = Vec::new();
    for (n, node) in nodes.iter().enumerate() {
        let replay = BagReplay::open(
            &node.source,
            &node.node_id,
            node.perception.roi_learn_frames,
        )?;
        let roi =
            crate::roi::map_or_learned(node.perception.roi_map.as_deref(), &replay.first_scans_map)
                .map_err(EvalBagError::Roi)?;
        let pipe = LocalPipeline {
            geometry: replay.geometry.clone(),
            lidar_to_map: replay.lidar_to_map,
            roi,
            config: node.perception.local,
        };
        let t0 = replay.span_unix_ns.0;
        let frames = std::iter::from_fn(|| {
            let f = replay.frames.next_frame()?;
            Some(((f.capture_unix_ns - t0) as f64 * 1e-9, f))
        });
        lists.push(node_lists(
            n as u32,
            &pipe,
            &replay.cameras,
            &node.perception.tracker,
            frames,
            |_, _| {},
        ));
        progress(n + 1);
    }
    let stamps_ns: Vec<i64> = lists
        .first()
        .map(|l| l.iter().map(|l| l.capture_ns).collect())
        .unwrap_or_default();
    let scans = stamps_ns.len() as u64;
    if last >= scans {
        return Err(EvalBagError::PastTheEnd { last, scans });
    }
    let truth = (0..scans)
        .map(|k| {
            (first..=last)
                .contains(&k)
                .then(|| labels.get(&k).cloned().unwrap_or_default())
        })
        .collect();
    let run = LocalRun {
        lists,
        truth,
        stamps_ns,
    };
    let name = nodes
        .first()
        .and_then(|n| n.source.path.file_name())
        .map_or_else(String::new, |n| n.to_string_lossy().into_owned());
    Ok(delay_cells(&name, &run, eval))
}
