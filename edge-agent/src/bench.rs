//! `corridor bench pipeline`: the whole per-frame node pipeline (ROI filter,
//! scan-pattern clustering, candidates, ground-contact camera fusion,
//! tracking) timed frame by frame on one thread, over a simulated scenario.
//! Frames are rendered first, so capture is not timed; the 2D detector is
//! the simulator's (its ONNX cost is `corridor bench detector`).

use std::time::Instant;

use crate::config::{PerceptionSection, SimSource as SimSourceConfig};
use crate::pipeline::{NodePipeline, PipelineError, StageTimes};
use crate::source::{SimSource, SourceError};

/// Issue #4's target for the whole pipeline's p99 on one thread, detection
/// excluded, milliseconds.
pub const PIPELINE_P99_TARGET_MS: f64 = 5.0;

/// Median, p99 and worst of one stage over the frames, milliseconds.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Spread {
    pub median_ms: f64,
    pub p99_ms: f64,
    pub max_ms: f64,
}

impl Spread {
    /// Of `ms` (any order; empty: zeros). p99 is the nearest-rank one.
    #[must_use]
    pub fn of(ms: &[f64]) -> Self {
        let mut v = ms.to_vec();
        v.sort_by(f64::total_cmp);
        let at = |q: f64| {
            v.get(((q * v.len() as f64).ceil() as usize).saturating_sub(1))
                .copied()
                .unwrap_or(0.0)
        };
        Self {
            median_ms: at(0.5),
            p99_ms: at(0.99),
            max_ms: v.last().copied().unwrap_or(0.0),
        }
    }
}

/// What one run measured.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct PipelineBench {
    pub scenario: String,
    pub seed: u64,
    pub node: String,
    pub frames: u64,
    /// Returns per scan (mean) and within the ROI (mean).
    pub points_per_frame: f64,
    pub points_in_roi_per_frame: f64,
    /// Confirmed tracks reported (mean per frame).
    pub objects_per_frame: f64,
    /// ROI filter + clustering + candidates.
    pub lidar: Spread,
    pub camera_fusion: Spread,
    pub tracking: Spread,
    /// The three together, per frame (not the sum of the spreads).
    pub total: Spread,
}

/// Why the bench could not run.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    #[error(transparent)]
    Source(#[from] SourceError),
    #[error(transparent)]
    Pipeline(#[from] PipelineError),
}

/// Renders `frames` frames of `scenario` (seed `seed`) as node `node` sees
/// them at 10 Hz, then times the pipeline on each; `progress(k)` after each
/// frame rendered and each processed (0..2·frames).
///
/// # Errors
/// An unknown scenario or node.
pub fn pipeline_timings(
    scenario: &str,
    seed: u64,
    node: &str,
    frames: u64,
    perception: &PerceptionSection,
    mut progress: impl FnMut(u64),
) -> Result<PipelineBench, BenchError> {
    const RATE_HZ: f64 = 10.0;
    let config = SimSourceConfig {
        scenario: scenario.to_owned(),
        seed,
        ..SimSourceConfig::default()
    };
    let source = SimSource::new(&config, node, RATE_HZ, 0)?;
    let mut pipe = NodePipeline::for_sim(&source, perception)?;
    let period_ns = (1e9 / RATE_HZ) as i64;
    let rendered: Vec<_> = (0..frames)
        .map(|k| {
            let f = source.capture(k, source.epoch_unix_ns() + k as i64 * period_ns);
            progress(k + 1);
            f
        })
        .collect();
    let (mut lidar, mut camera, mut tracking, mut total) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let (mut points, mut in_roi, mut objects) = (0_usize, 0_usize, 0_usize);
    for (k, frame) in rendered.iter().enumerate() {
        let start = Instant::now();
        let out = pipe.process(frame, StageTimes::default());
        total.push(start.elapsed().as_secs_f64() * 1e3);
        lidar.push(out.times.lidar_ms);
        camera.push(out.times.camera_fusion_ms);
        tracking.push(out.times.tracking_ms);
        points += out.points_in;
        in_roi += out.points_in_roi;
        objects += out.objects.len();
        progress(frames + k as u64 + 1);
    }
    let per_frame = |n: usize| n as f64 / frames.max(1) as f64;
    Ok(PipelineBench {
        scenario: scenario.to_owned(),
        seed,
        node: node.to_owned(),
        frames,
        points_per_frame: per_frame(points),
        points_in_roi_per_frame: per_frame(in_roi),
        objects_per_frame: per_frame(objects),
        lidar: Spread::of(&lidar),
        camera_fusion: Spread::of(&camera),
        tracking: Spread::of(&tracking),
        total: Spread::of(&total),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spread_is_nearest_rank() {
        let v: Vec<f64> = (1..=200).rev().map(f64::from).collect();
        let s = Spread::of(&v);
        assert_eq!((s.median_ms, s.p99_ms, s.max_ms), (100.0, 198.0, 200.0));
        assert_eq!(Spread::of(&[]), Spread::of(&[0.0]));
        assert_eq!(Spread::of(&[3.0]).p99_ms.to_bits(), 3.0_f64.to_bits());
    }

    #[test]
    fn a_short_run_times_every_stage_of_every_frame() {
        let mut calls = 0;
        let b = pipeline_timings(
            "four-people",
            1,
            "node-a",
            12,
            &PerceptionSection::default(),
            |_| calls += 1,
        )
        .unwrap();
        assert_eq!(calls, 24);
        assert_eq!(b.frames, 12);
        assert!(b.points_per_frame > 10_000.0 && b.points_in_roi_per_frame < b.points_per_frame);
        assert!(b.objects_per_frame > 0.0, "{b:?}");
        for s in [b.lidar, b.camera_fusion, b.tracking] {
            assert!(s.median_ms > 0.0 && s.median_ms <= s.p99_ms && s.p99_ms <= s.max_ms);
        }
        assert!(b.total.max_ms >= b.lidar.max_ms);
        assert!(
            pipeline_timings(
                "no-such",
                1,
                "node-a",
                1,
                &PerceptionSection::default(),
                |_| ()
            )
            .is_err()
        );
        assert!(
            pipeline_timings(
                "four-people",
                1,
                "node-z",
                1,
                &PerceptionSection::default(),
                |_| ()
            )
            .is_err()
        );
    }
}
