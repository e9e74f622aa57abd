//! The node's per-frame local perception: ROI → scan-pattern clustering →
//! candidates → ground-contact camera fusion → class-aware tracking, with
//! each stage timed (tracing spans and [`StageTimes`]).

use std::time::Instant;

use corridor_perception::pipeline::LocalPipeline;
use corridor_perception::tracking::Tracker;
use corridor_proto::convert::{box_shape, class_to_proto, covariance_to_proto, state_to_proto};
use corridor_proto::v1;
use corridor_sim::eval::{learn_roi, measurements, scan_point};
use corridor_sim::lidar::LidarRig;
use corridor_sim::render::NodeFrame;
use corridor_sim::site::Site;

use crate::config::PerceptionSection;
use crate::source::SimSource;

/// Wall time of each stage of one frame, milliseconds.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StageTimes {
    /// Rendering or reading the frame.
    pub capture_ms: f64,
    /// The image detector on every camera (0 with the simulator's detector).
    pub detector_ms: f64,
    /// ROI filter, clustering and candidates.
    pub lidar_ms: f64,
    /// Camera boxes → ground positions → candidates.
    pub camera_fusion_ms: f64,
    pub tracking_ms: f64,
}

impl StageTimes {
    #[must_use]
    pub fn total_ms(&self) -> f64 {
        self.capture_ms
            + self.detector_ms
            + self.lidar_ms
            + self.camera_fusion_ms
            + self.tracking_ms
    }
}

/// One frame's result: the confirmed tracks as the contract's objects.
#[derive(Debug, Clone, Default)]
pub struct FrameOutput {
    pub objects: Vec<v1::TrackedObject>,
    pub points_in: usize,
    pub points_in_roi: usize,
    pub candidates: usize,
    pub times: StageTimes,
}

/// A node's perception state (the tracker lives across frames).
#[derive(Debug)]
pub struct NodePipeline {
    local: LocalPipeline,
    cameras: Vec<corridor_perception::camera::Camera>,
    tracker: Tracker,
    /// Tracker time 0 (node clock).
    epoch_unix_ns: i64,
}

/// Why the pipeline could not be built.
#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    #[error("ROI: {0}")]
    Roi(String),
}

impl NodePipeline {
    /// The pipeline of node `node` of `site`: its sensor geometry, mounting
    /// and cameras; the ROI from a map file or learned from
    /// `roi_learn_frames` scans of the empty site (noise seeded by `seed`).
    /// The tracker's time 0 is `epoch_unix_ns`.
    ///
    /// # Errors
    /// An unreadable ROI map.
    pub fn for_site(
        site: &Site,
        node: usize,
        seed: u64,
        epoch_unix_ns: i64,
        config: &PerceptionSection,
    ) -> Result<Self, PipelineError> {
        let rig = LidarRig::new(site, &site.nodes[node]);
        let roi = match &config.roi_map {
            Some(yaml) => {
                crate::roi::load_roi(yaml).map_err(|e| PipelineError::Roi(e.to_string()))?
            }
            None => learn_roi(site, &rig, config.roi_learn_frames, seed)
                .map_err(|e| PipelineError::Roi(e.to_string()))?,
        };
        Ok(Self::from_parts(
            rig.geometry.clone(),
            rig.lidar_to_map,
            roi,
            site.nodes[node].cameras(),
            epoch_unix_ns,
            config,
        ))
    }

    /// A pipeline from its parts: the sensor geometry and pose, the ROI and
    /// the calibrated cameras (as a bag's tf and CameraInfo give them).
    #[must_use]
    pub fn from_parts(
        geometry: corridor_perception::geometry::LidarGeometry,
        lidar_to_map: corridor_perception::geometry::Iso3,
        roi: corridor_perception::roi::Roi,
        cameras: Vec<corridor_perception::camera::Camera>,
        epoch_unix_ns: i64,
        config: &PerceptionSection,
    ) -> Self {
        Self {
            local: LocalPipeline {
                geometry,
                lidar_to_map,
                roi,
                config: config.local,
            },
            cameras,
            tracker: Tracker::new(config.tracker),
            epoch_unix_ns,
        }
    }

    /// The pipeline of a bag's node: its ROI from `perception.roi_map` or
    /// learned from the bag's first scans.
    ///
    /// # Errors
    /// An unreadable ROI map, or no points to learn one from.
    pub fn for_bag(
        bag: &crate::bag_source::BagReplay,
        epoch_unix_ns: i64,
        config: &PerceptionSection,
    ) -> Result<Self, PipelineError> {
        let roi = crate::roi::map_or_learned(config.roi_map.as_deref(), &bag.first_scans_map)
            .map_err(PipelineError::Roi)?;
        Ok(Self::from_parts(
            bag.geometry.clone(),
            bag.lidar_to_map,
            roi,
            bag.cameras.clone(),
            epoch_unix_ns,
            config,
        ))
    }

    /// The pipeline of the simulated node (see [`Self::for_site`]).
    ///
    /// # Errors
    /// An unreadable ROI map.
    pub fn for_sim(source: &SimSource, config: &PerceptionSection) -> Result<Self, PipelineError> {
        Self::for_site(
            &source.renderer().scene.site,
            source.node_index(),
            source.renderer().scene.spec.seed,
            source.epoch_unix_ns(),
            config,
        )
    }

    /// Runs one frame; `before` holds the caller's stage times (capture,
    /// detector).
    pub fn process(&mut self, frame: &NodeFrame, before: StageTimes) -> FrameOutput {
        let mut times = before;
        let t0 = Instant::now();
        let local = {
            let _span = tracing::debug_span!("lidar").entered();
            let points: Vec<_> = frame.points.iter().map(scan_point).collect();
            self.local.process(&points)
        };
        let t1 = Instant::now();
        let meas = {
            let _span = tracing::debug_span!("camera_fusion").entered();
            measurements(
                &self.cameras,
                frame,
                &local.candidates,
                &self.local.config.large,
            )
        };
        let t2 = Instant::now();
        {
            let _span = tracing::debug_span!("tracking").entered();
            let time_s = (frame.capture_unix_ns - self.epoch_unix_ns) as f64 * 1e-9;
            self.tracker.step(time_s, &meas);
        }
        let t3 = Instant::now();
        times.lidar_ms = (t1 - t0).as_secs_f64() * 1e3;
        times.camera_fusion_ms = (t2 - t1).as_secs_f64() * 1e3;
        times.tracking_ms = (t3 - t2).as_secs_f64() * 1e3;
        let stamp = frame.capture_unix_ns;
        let objects = self
            .tracker
            .reported()
            .map(|t| v1::TrackedObject {
                id: t.id,
                object_class: class_to_proto(t.class) as i32,
                class_probability: 1.0,
                existence_probability: t.existence_probability,
                state: Some(state_to_proto(&t.state)),
                covariance: Some(covariance_to_proto(&t.covariance)),
                shape: Some(box_shape(t.length_m, t.width_m, t.height_m)),
                stamp_unix_ns: stamp,
                source_node_ids: vec![frame.node_id.clone()],
                ..v1::TrackedObject::default()
            })
            .collect();
        FrameOutput {
            objects,
            points_in: local.points_in,
            points_in_roi: local.points_in_roi,
            candidates: local.candidates.len(),
            times,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{PerceptionSection, SimSource as SimSourceConfig};

    #[test]
    fn a_second_of_frames_tracks_the_people_in_view() {
        let source = SimSource::new(&SimSourceConfig::default(), "node-a", 10.0, 0).unwrap();
        let mut pipe = NodePipeline::for_sim(&source, &PerceptionSection::default()).unwrap();
        let mut out = FrameOutput::default();
        for k in 0..20 {
            let at = source.epoch_unix_ns() + k * 100_000_000;
            out = pipe.process(&source.capture(k as u64, at), StageTimes::default());
        }
        assert!(out.points_in > 10_000 && out.points_in_roi < out.points_in);
        // nine people walk the hall; node-a sees most of them
        assert!(out.objects.len() >= 4, "{}", out.objects.len());
        for o in &out.objects {
            assert_eq!(o.stamp_unix_ns, source.epoch_unix_ns() + 19 * 100_000_000);
            assert_eq!(o.covariance.as_ref().unwrap().row_major.len(), 25);
        }
        assert!(out.times.lidar_ms > 0.0 && out.times.total_ms() >= out.times.lidar_ms);
    }
}
