//! A node's local perception, per frame: ROI filter → clustering → object
//! candidates in the `map` frame.

use crate::cluster::{ClusterMethod, ScanPatternParams, ScanPoint};
use crate::geometry::{Iso3, LidarGeometry, Vec2, Vec3};
use crate::roi::Roi;

/// Which clusters count as object candidates.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CandidateFilter {
    /// Fewer returns: noise.
    pub min_points: usize,
    /// Vertical extent of the returns at least this (drops floor clutter).
    pub min_height_m: f64,
    /// Footprint diagonal at most this (drops walls the ROI let through).
    pub max_footprint_m: f64,
}

impl Default for CandidateFilter {
    fn default() -> Self {
        Self {
            min_points: 5,
            min_height_m: 0.25,
            max_footprint_m: 3.0,
        }
    }
}

/// Local perception settings.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LocalConfig {
    pub cluster: ClusterMethod,
    pub filter: CandidateFilter,
    /// The LiDAR sees an object's near surface: its centre lies this much
    /// farther from the sensor than the mean of the returns (about a
    /// person's half depth).
    pub surface_to_center_m: f64,
}

impl Default for LocalConfig {
    fn default() -> Self {
        Self {
            cluster: ClusterMethod::ScanPattern(ScanPatternParams::default()),
            filter: CandidateFilter::default(),
            surface_to_center_m: 0.1,
        }
    }
}

/// An object candidate: one cluster, summarised in `map`.
#[derive(Debug, Clone, PartialEq)]
pub struct Candidate {
    /// Estimated centre on the floor.
    pub position: Vec2,
    /// Mean of the returns (before the surface correction).
    pub centroid: Vec2,
    pub z_min_m: f64,
    pub z_max_m: f64,
    /// Principal axis of the footprint and extents along/across it.
    pub yaw_rad: f64,
    pub length_m: f64,
    pub width_m: f64,
    pub points: usize,
    /// Indices into the frame's input points.
    pub point_indices: Vec<u32>,
}

/// The per-frame local perception of one node.
#[derive(Debug, Clone)]
pub struct LocalPipeline {
    pub geometry: LidarGeometry,
    pub lidar_to_map: Iso3,
    pub roi: Roi,
    pub config: LocalConfig,
}

/// What one frame produced, with the intermediate counts.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LocalFrame {
    pub candidates: Vec<Candidate>,
    pub points_in: usize,
    pub points_in_roi: usize,
    pub clusters: usize,
    /// Per input point: its cluster label, -1 for dropped or noise.
    pub labels: Vec<i32>,
}

impl LocalPipeline {
    /// Runs ROI, clustering and candidate extraction. `points` are in the
    /// `lidar` frame.
    #[must_use]
    pub fn process(&self, points: &[ScanPoint]) -> LocalFrame {
        let map: Vec<Vec3> = points
            .iter()
            .map(|p| self.lidar_to_map.apply(p.position))
            .collect();
        let kept: Vec<u32> = (0..points.len() as u32)
            .filter(|&i| self.roi.keep(map[i as usize]))
            .collect();
        let roi_points: Vec<ScanPoint> = kept.iter().map(|&i| points[i as usize]).collect();
        let labels_roi = self.config.cluster.run(&roi_points, &self.geometry);
        let clusters = crate::cluster::cluster_count(&labels_roi);
        let mut members: Vec<Vec<u32>> = vec![Vec::new(); clusters];
        let mut labels = vec![crate::cluster::NOISE; points.len()];
        for (k, &l) in labels_roi.iter().enumerate() {
            if l >= 0 {
                members[l as usize].push(kept[k]);
                labels[kept[k] as usize] = l;
            }
        }
        let sensor = self.lidar_to_map.translation.xy();
        let f = &self.config.filter;
        let candidates = members
            .into_iter()
            .filter(|m| m.len() >= f.min_points)
            .filter_map(|m| summarise(&map, m, sensor, self.config.surface_to_center_m))
            .filter(|c| {
                c.z_max_m - c.z_min_m >= f.min_height_m
                    && c.length_m.hypot(c.width_m) <= f.max_footprint_m
            })
            .collect();
        LocalFrame {
            candidates,
            points_in: points.len(),
            points_in_roi: kept.len(),
            clusters,
            labels,
        }
    }
}

fn summarise(
    map: &[Vec3],
    members: Vec<u32>,
    sensor: Vec2,
    surface_to_center_m: f64,
) -> Option<Candidate> {
    let n = members.len() as f64;
    let mut c = Vec2::default();
    let (mut z0, mut z1) = (f64::INFINITY, f64::NEG_INFINITY);
    for &i in &members {
        let p = map[i as usize];
        c = c + p.xy();
        z0 = z0.min(p.z);
        z1 = z1.max(p.z);
    }
    let c = c * (1.0 / n);
    // principal axes of the footprint
    let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
    for &i in &members {
        let d = map[i as usize].xy() - c;
        sxx += d.x * d.x;
        sxy += d.x * d.y;
        syy += d.y * d.y;
    }
    let yaw = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    let (axis, across) = (Vec2::from_angle(yaw), Vec2::from_angle(yaw).perp());
    let (mut a0, mut a1, mut b0, mut b1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for &i in &members {
        let d = map[i as usize].xy() - c;
        a0 = a0.min(d.dot(axis));
        a1 = a1.max(d.dot(axis));
        b0 = b0.min(d.dot(across));
        b1 = b1.max(d.dot(across));
    }
    let away = (c - sensor).normalized();
    if !c.is_finite() {
        return None;
    }
    Some(Candidate {
        position: c + away * surface_to_center_m,
        centroid: c,
        z_min_m: z0,
        z_max_m: z1,
        yaw_rad: yaw,
        length_m: a1 - a0,
        width_m: b1 - b0,
        points: members.len(),
        point_indices: members,
    })
}
