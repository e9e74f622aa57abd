//! Clustering of LiDAR returns into objects: the paper's hierarchical
//! clustering considering the scanning pattern, and the DBSCAN baseline.
//!
//! Both take the same input ([`ScanPoint`]: position plus the scan
//! coordinates ring, azimuth and range) and return one label per point,
//! `-1` for noise, clusters numbered 0, 1, … in order of discovery.

use crate::geometry::{LidarGeometry, Vec3};

/// One LiDAR return as the clustering sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScanPoint {
    /// Position in any rigid frame (the `lidar` frame as recorded).
    pub position: Vec3,
    /// Ring index as in the sensor's `LidarGeometry`.
    pub ring: u16,
    /// Column azimuth in the `lidar` frame, [0, 2π).
    pub azimuth_rad: f64,
    /// Distance from the sensor.
    pub range_m: f64,
}

impl ScanPoint {
    /// From a position in the `lidar` frame: azimuth and range computed.
    #[must_use]
    pub fn from_lidar_frame(position: Vec3, ring: u16) -> Self {
        Self {
            position,
            ring,
            azimuth_rad: position
                .y
                .atan2(position.x)
                .rem_euclid(std::f64::consts::TAU),
            range_m: position.norm(),
        }
    }
}

/// Label of a point that belongs to no cluster.
pub const NOISE: i32 = -1;

/// DBSCAN (Ester et al. 1996) with scikit-learn's conventions: a point is a
/// core point when at least `min_pts` points (itself included) lie within
/// `eps_m` (inclusive); clusters are numbered in order of their first core
/// point; a border point reachable from several clusters joins the first.
/// Labels equal `sklearn.cluster.DBSCAN(eps, min_samples).fit(X).labels_`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DbscanParams {
    pub eps_m: f64,
    pub min_pts: usize,
}

impl DbscanParams {
    /// The paper's DBSCAN1: eps 0.3 m, minPts 4.
    pub const DBSCAN1: Self = Self {
        eps_m: 0.3,
        min_pts: 4,
    };
    /// The paper's DBSCAN2: eps 0.3 m, minPts 8.
    pub const DBSCAN2: Self = Self {
        eps_m: 0.3,
        min_pts: 8,
    };
}

/// A uniform grid over points, cell size = the search radius.
struct Grid {
    cell_m: f64,
    /// (cell key, point index), sorted by key
    entries: Vec<((i32, i32, i32), u32)>,
}

impl Grid {
    fn new(points: &[Vec3], cell_m: f64) -> Self {
        let mut entries: Vec<((i32, i32, i32), u32)> = points
            .iter()
            .enumerate()
            .map(|(i, p)| (Self::key(*p, cell_m), i as u32))
            .collect();
        entries.sort_unstable();
        Self { cell_m, entries }
    }

    fn key(p: Vec3, cell_m: f64) -> (i32, i32, i32) {
        let f = |v: f64| (v / cell_m).floor().clamp(-1e9, 1e9) as i32;
        (f(p.x), f(p.y), f(p.z))
    }

    fn cell(&self, key: (i32, i32, i32)) -> &[((i32, i32, i32), u32)] {
        let lo = self.entries.partition_point(|e| e.0 < key);
        let hi = lo + self.entries[lo..].partition_point(|e| e.0 == key);
        &self.entries[lo..hi]
    }

    /// Calls `f` with every point index within one cell size of `p`
    /// (inclusive): the 27 cells around it hold them all.
    fn for_each_within(&self, points: &[Vec3], p: Vec3, mut f: impl FnMut(usize)) {
        let (kx, ky, kz) = Self::key(p, self.cell_m);
        let r2 = self.cell_m * self.cell_m;
        for dx in -1..=1 {
            for dy in -1..=1 {
                for dz in -1..=1 {
                    for &(_, j) in self.cell((kx + dx, ky + dy, kz + dz)) {
                        let q = points[j as usize];
                        let d = q - p;
                        if d.dot(d) <= r2 {
                            f(j as usize);
                        }
                    }
                }
            }
        }
    }
}

/// DBSCAN labels of `points` (see [`DbscanParams`]).
#[must_use]
pub fn dbscan(points: &[Vec3], params: DbscanParams) -> Vec<i32> {
    let n = points.len();
    let mut labels = vec![NOISE; n];
    if n == 0 || !(params.eps_m > 0.0 && params.eps_m.is_finite()) {
        return labels;
    }
    let grid = Grid::new(points, params.eps_m);
    let mut neighbours: Vec<Vec<u32>> = Vec::with_capacity(n);
    for &p in points {
        let mut v = Vec::new();
        grid.for_each_within(points, p, |j| v.push(j as u32));
        neighbours.push(v);
    }
    let core: Vec<bool> = neighbours
        .iter()
        .map(|v| v.len() >= params.min_pts)
        .collect();
    let mut next = 0;
    let mut stack = Vec::new();
    for i in 0..n {
        if labels[i] != NOISE || !core[i] {
            continue;
        }
        labels[i] = next;
        stack.push(i);
        while let Some(c) = stack.pop() {
            for &j in &neighbours[c] {
                let j = j as usize;
                if labels[j] == NOISE {
                    labels[j] = next;
                    if core[j] {
                        stack.push(j);
                    }
                }
            }
        }
        next += 1;
    }
    labels
}

/// Parameters of the scan-pattern clustering (the paper's Algorithm 1).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ScanPatternParams {
    /// N_min of ε(s) = N_min · Δφ · s: consecutive returns of one ring stay in
    /// one segment while closer than N_min column widths at their range.
    pub n_min: f64,
    /// Segments whose custom distance d_norm + φ_∩norm is below this join.
    pub eps_custom: f64,
    /// Pre-check: segments more rings apart (in elevation order) never join.
    pub max_ring_gap: usize,
    /// Pre-check: segments whose mean points are farther apart never join.
    pub max_mean_distance_m: f64,
    /// Clusters with fewer returns are noise.
    pub min_cluster_points: usize,
    /// Floor of ε(s): measurement noise keeps close returns apart otherwise.
    pub min_segment_gap_m: f64,
    /// Pre-check: segments reaching farther than this from their mean (floor
    /// rings, walls) are background and join nothing.
    pub max_segment_extent_m: f64,
}

impl Default for ScanPatternParams {
    fn default() -> Self {
        Self {
            n_min: 4.0,
            eps_custom: 1.25,
            max_ring_gap: 4,
            max_mean_distance_m: 1.2,
            min_cluster_points: 4,
            min_segment_gap_m: 0.06,
            max_segment_extent_m: 1.5,
        }
    }
}

/// A run of consecutive returns of one ring.
#[derive(Debug, Clone)]
struct Segment {
    rank: usize,
    points: Vec<u32>,
    mean: Vec3,
    /// First and last return (azimuth order).
    ends: [Vec3; 2],
    /// Largest distance from the mean to an end.
    extent_m: f64,
    range_m: f64,
    /// Azimuth interval [start, start + width], start in [0, 2π).
    phi_start_rad: f64,
    phi_width_rad: f64,
}

/// Distance between two segments, from their representative points (first,
/// mean, last return): the nearest pair. For segments of similar length this
/// is about the paper's mean-point distance; a short segment next to the end
/// of a long one (a bed's headboard beside its side rail) is near, as it is.
fn representative_distance(a: &Segment, b: &Segment) -> f64 {
    let ra = [a.ends[0], a.mean, a.ends[1]];
    let rb = [b.ends[0], b.mean, b.ends[1]];
    let mut best = f64::INFINITY;
    for p in ra {
        for q in rb {
            best = best.min((p - q).norm());
        }
    }
    best
}

fn union_find_root(parent: &mut [usize], mut i: usize) -> usize {
    while parent[i] != i {
        parent[i] = parent[parent[i]];
        i = parent[i];
    }
    i
}

/// Intersection length of two azimuth intervals on the circle.
fn arc_overlap(a_start: f64, a_width: f64, b_start: f64, b_width: f64) -> f64 {
    use std::f64::consts::TAU;
    let mut best: f64 = 0.0;
    for shift in [-TAU, 0.0, TAU] {
        let lo = a_start.max(b_start + shift);
        let hi = (a_start + a_width).min(b_start + shift + b_width);
        best = best.max(hi - lo);
    }
    best.max(0.0)
}

/// The paper's hierarchical clustering considering the scanning pattern.
///
/// 1. Per ring, in azimuth order, consecutive returns closer than
///    ε(s) = N_min·Δφ·s (s the nearer return's range) form a segment.
/// 2. Two segments a, b within `max_ring_gap` rings and
///    `max_mean_distance_m` of each other (cheap pre-checks) have the custom
///    distance d_norm + φ_∩norm, with d_norm = d / (min(s_a, s_b)·Δθ) and
///    φ_∩norm = 1 − |φ_a ∩ φ_b| / min(|φ_a|, |φ_b|); below `eps_custom` they
///    join one cluster (union–find).
///
/// One departure from the paper: d is the distance between the nearest of
/// the segments' representative points (first, mean and last return) rather
/// than between the mean points alone, so that short segments beside the end
/// of a long one (a bed's head- or footboard beside its side) join it.
///
/// Δθ is the mean ring spacing between the two segments' rings (the Helios'
/// spacing is not uniform: adjacent rings on one surface still give d_norm ≈
/// 1, rings two apart ≈ 2). Each segment's azimuth
/// interval is widened by half a column on both sides, so that a single
/// return covers one column.
#[must_use]
pub fn scan_pattern(
    points: &[ScanPoint],
    geometry: &LidarGeometry,
    params: &ScanPatternParams,
) -> Vec<i32> {
    let n = points.len();
    let mut labels = vec![NOISE; n];
    let rings = geometry.rings();
    if n == 0 || rings == 0 {
        return labels;
    }
    let dphi = geometry.horizontal_resolution_rad;
    // elevation rank of each ring, and the local vertical resolution
    let mut order: Vec<usize> = (0..rings).collect();
    order.sort_by(|&a, &b| {
        geometry.ring_elevations_rad[a].total_cmp(&geometry.ring_elevations_rad[b])
    });
    let mut rank = vec![0; rings];
    for (r, &ring) in order.iter().enumerate() {
        rank[ring] = r;
    }

    // Step 1: segments per ring.
    let mut per_ring: Vec<Vec<u32>> = vec![Vec::new(); rings];
    for (i, p) in points.iter().enumerate() {
        if let Some(v) = per_ring.get_mut(p.ring as usize) {
            v.push(i as u32);
        }
    }
    let mut segments: Vec<Segment> = Vec::new();
    let mut seg_elevation: Vec<f64> = Vec::new();
    for (ring, idx) in per_ring.iter_mut().enumerate() {
        if idx.is_empty() {
            continue;
        }
        idx.sort_by(|&a, &b| {
            points[a as usize]
                .azimuth_rad
                .total_cmp(&points[b as usize].azimuth_rad)
        });
        let joins = |a: u32, b: u32| {
            let (pa, pb) = (&points[a as usize], &points[b as usize]);
            let s = pa.range_m.min(pb.range_m);
            let eps = (params.n_min * dphi * s).max(params.min_segment_gap_m);
            let d = pa.position - pb.position;
            d.dot(d) < eps * eps
        };
        let mut runs: Vec<Vec<u32>> = vec![vec![idx[0]]];
        for w in idx.windows(2) {
            if joins(w[0], w[1]) {
                runs.last_mut().expect("non-empty").push(w[1]);
            } else {
                runs.push(vec![w[1]]);
            }
        }
        // the ring closes at 2π
        if runs.len() > 1 && joins(*idx.last().expect("non-empty"), idx[0]) {
            let first = runs.remove(0);
            runs.last_mut().expect("non-empty").extend(first);
        }
        for run in runs {
            let k = run.len() as f64;
            let mut mean = Vec3::default();
            let mut range = 0.0;
            for &i in &run {
                mean = mean + points[i as usize].position;
                range += points[i as usize].range_m;
            }
            let first = points[run[0] as usize].azimuth_rad;
            let last = points[*run.last().expect("non-empty") as usize].azimuth_rad;
            let width = (last - first).rem_euclid(std::f64::consts::TAU);
            let mean = mean * (1.0 / k);
            let ends = [
                points[run[0] as usize].position,
                points[*run.last().expect("non-empty") as usize].position,
            ];
            let extent_m = (ends[0] - mean).norm().max((ends[1] - mean).norm());
            segments.push(Segment {
                rank: rank[ring],
                points: run,
                mean,
                ends,
                extent_m,
                range_m: range / k,
                phi_start_rad: (first - dphi / 2.0).rem_euclid(std::f64::consts::TAU),
                phi_width_rad: width + dphi,
            });
            seg_elevation.push(geometry.ring_elevations_rad[ring]);
        }
    }

    // Step 2: join segments across rings. Candidates of segment a are the
    // segments on the next `max_ring_gap` rings (in elevation order) whose
    // azimuth interval comes within the angle that `max_mean_distance_m`
    // subtends at a's nearest representative point: every pair that can pass
    // the distance pre-check, found by binary search per ring.
    let joinable = |s: &Segment| s.extent_m <= params.max_segment_extent_m;
    let ranks = segments.iter().map(|s| s.rank + 1).max().unwrap_or(0);
    let mut by_rank: Vec<Vec<(f64, usize)>> = vec![Vec::new(); ranks];
    let mut max_width = vec![0.0_f64; ranks];
    for (i, sg) in segments.iter().enumerate() {
        if joinable(sg) {
            by_rank[sg.rank].push((sg.phi_start_rad, i));
            max_width[sg.rank] = max_width[sg.rank].max(sg.phi_width_rad);
        }
    }
    for v in &mut by_rank {
        v.sort_by(|x, y| x.0.total_cmp(&y.0));
    }
    let mut parent: Vec<usize> = (0..segments.len()).collect();
    let tau = std::f64::consts::TAU;
    for (a, sa) in segments.iter().enumerate() {
        if !joinable(sa) {
            continue;
        }
        let near = [sa.ends[0], sa.mean, sa.ends[1]]
            .iter()
            .map(|p| p.x.hypot(p.y))
            .fold(f64::INFINITY, f64::min);
        let d = params.max_mean_distance_m;
        let delta = if near > d {
            (d / near).asin()
        } else {
            std::f64::consts::PI
        };
        let lo = sa.phi_start_rad - delta;
        let hi = sa.phi_start_rad + sa.phi_width_rad + delta;
        for r in sa.rank + 1..=(sa.rank + params.max_ring_gap).min(ranks.saturating_sub(1)) {
            let list = &by_rank[r];
            // b overlaps [lo, hi] (mod 2π) iff start_b ∈ [lo − width_b, hi];
            // search each 2π shift of that window.
            for shift in [-tau, 0.0, tau] {
                let (wlo, whi) = (lo - max_width[r] - shift, hi - shift);
                let first = list.partition_point(|e| e.0 < wlo);
                for &(start_b, b) in &list[first..] {
                    if start_b > whi {
                        break;
                    }
                    let sb = &segments[b];
                    if start_b + shift + sb.phi_width_rad < lo {
                        continue;
                    }
                    let (a, b) = (a.min(b), a.max(b));
                    let (sa, sb) = (&segments[a], &segments[b]);
                    let d = representative_distance(sa, sb);
                    if d > params.max_mean_distance_m {
                        continue;
                    }
                    // mean ring spacing between the two rings: adjacent rings on one
                    // vertical surface give d_norm ≈ 1 even where spacing varies
                    let dtheta = (seg_elevation[a] - seg_elevation[b]).abs()
                        / sa.rank.abs_diff(sb.rank) as f64;
                    let d_norm = d / (sa.range_m.min(sb.range_m) * dtheta);
                    let inter = arc_overlap(
                        sa.phi_start_rad,
                        sa.phi_width_rad,
                        sb.phi_start_rad,
                        sb.phi_width_rad,
                    );
                    let phi_norm = 1.0 - inter / sa.phi_width_rad.min(sb.phi_width_rad);
                    if d_norm + phi_norm < params.eps_custom {
                        let (ra, rb) = (
                            union_find_root(&mut parent, a),
                            union_find_root(&mut parent, b),
                        );
                        if ra != rb {
                            parent[ra.max(rb)] = ra.min(rb);
                        }
                    }
                }
            }
        }
    }

    // Labels, numbered by first point index; small clusters are noise.
    let roots: Vec<usize> = (0..segments.len())
        .map(|s| union_find_root(&mut parent, s))
        .collect();
    let mut size = vec![0_usize; segments.len()];
    for (seg, &r) in segments.iter().zip(&roots) {
        size[r] += seg.points.len();
    }
    let mut root_of_point = vec![usize::MAX; n];
    for (seg, &r) in segments.iter().zip(&roots) {
        if size[r] >= params.min_cluster_points {
            for &i in &seg.points {
                root_of_point[i as usize] = r;
            }
        }
    }
    let mut number = std::collections::HashMap::new();
    for (i, &r) in root_of_point.iter().enumerate() {
        if r != usize::MAX {
            let next = number.len() as i32;
            labels[i] = *number.entry(r).or_insert(next);
        }
    }
    labels
}

/// Which clustering to run, by configuration.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "method", rename_all = "kebab-case")]
pub enum ClusterMethod {
    ScanPattern(ScanPatternParams),
    Dbscan(DbscanParams),
}

impl ClusterMethod {
    /// Labels of `points`.
    #[must_use]
    pub fn run(&self, points: &[ScanPoint], geometry: &LidarGeometry) -> Vec<i32> {
        match self {
            Self::ScanPattern(p) => scan_pattern(points, geometry, p),
            Self::Dbscan(p) => {
                let xyz: Vec<Vec3> = points.iter().map(|p| p.position).collect();
                dbscan(&xyz, *p)
            }
        }
    }

    /// Short name for tables: `scan-pattern`, `dbscan(0.3,4)`.
    #[must_use]
    pub fn name(&self) -> String {
        match self {
            Self::ScanPattern(_) => "scan-pattern".into(),
            Self::Dbscan(p) => format!("dbscan({},{})", p.eps_m, p.min_pts),
        }
    }
}

/// Number of clusters in a labelling.
#[must_use]
pub fn cluster_count(labels: &[i32]) -> usize {
    labels
        .iter()
        .copied()
        .max()
        .map_or(0, |m| (m + 1).max(0) as usize)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Brute-force DBSCAN with the same conventions.
    fn dbscan_reference(points: &[Vec3], eps: f64, min_pts: usize) -> Vec<i32> {
        let n = points.len();
        let nb: Vec<Vec<usize>> = (0..n)
            .map(|i| {
                (0..n)
                    .filter(|&j| (points[i] - points[j]).norm() <= eps)
                    .collect()
            })
            .collect();
        let core: Vec<bool> = nb.iter().map(|v| v.len() >= min_pts).collect();
        let mut labels = vec![NOISE; n];
        let mut next = 0;
        for i in 0..n {
            if labels[i] != NOISE || !core[i] {
                continue;
            }
            let mut stack = vec![i];
            labels[i] = next;
            while let Some(c) = stack.pop() {
                for &j in &nb[c] {
                    if labels[j] == NOISE {
                        labels[j] = next;
                        if core[j] {
                            stack.push(j);
                        }
                    }
                }
            }
            next += 1;
        }
        labels
    }

    #[test]
    fn dbscan_grid_equals_brute_force() {
        let mut s = 12345_u64;
        let mut r = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1_u64 << 53) as f64
        };
        for trial in 0..20 {
            let pts: Vec<Vec3> = (0..300)
                .map(|_| Vec3::new(r() * 4.0, r() * 4.0, r() * 0.5 - 1.0))
                .collect();
            let eps = 0.15 + 0.02 * f64::from(trial % 5);
            let min_pts = 2 + trial as usize % 6;
            assert_eq!(
                dbscan(
                    &pts,
                    DbscanParams {
                        eps_m: eps,
                        min_pts
                    }
                ),
                dbscan_reference(&pts, eps, min_pts)
            );
        }
    }

    fn ring_points(geometry: &LidarGeometry, center: Vec3, radius: f64) -> Vec<ScanPoint> {
        // returns of an upright cylinder seen from the origin: per ring the
        // columns whose ray hits it
        let mut out = Vec::new();
        let dist = center.x.hypot(center.y);
        let az0 = center.y.atan2(center.x);
        let half = (radius / dist).asin();
        let res = geometry.horizontal_resolution_rad;
        for (ring, &el) in geometry.ring_elevations_rad.iter().enumerate() {
            let z = dist * el.tan();
            if z < center.z - 0.9 || z > center.z + 0.9 {
                continue;
            }
            let mut az = az0 - half;
            while az < az0 + half {
                let col = (az / res).round();
                let a = col * res;
                let p = Vec3::new(
                    (dist - radius * 0.5) * a.cos(),
                    (dist - radius * 0.5) * a.sin(),
                    z,
                );
                out.push(ScanPoint::from_lidar_frame(p, ring as u16));
                az += res;
            }
        }
        out
    }

    #[test]
    fn scan_pattern_keeps_a_far_person_whole_and_two_people_apart() {
        let params = ScanPatternParams::default();
        // A person 12 m from a VLP-16 mounted 1.6 m above their middle: ring
        // lines 0.42 m apart vertically, so DBSCAN(0.3, 4) splits the person;
        // the scan-pattern method does not.
        let vlp = LidarGeometry::vlp16();
        let far = ring_points(&vlp, Vec3::new(12.0, 0.0, -1.6), 0.22);
        assert!(far.len() > 20);
        let labels = scan_pattern(&far, &vlp, &params);
        assert_eq!(cluster_count(&labels), 1, "{labels:?}");
        assert!(labels.iter().all(|&l| l == 0));
        let xyz: Vec<Vec3> = far.iter().map(|p| p.position).collect();
        assert!(
            cluster_count(&dbscan(&xyz, DbscanParams::DBSCAN1)) > 1,
            "DBSCAN1 over-segments"
        );
        // Two people 0.7 m apart at 6 m stay two clusters.
        let g = LidarGeometry::helios32();
        let mut two = ring_points(&g, Vec3::new(6.0, 0.35, 0.0), 0.2);
        let k = two.len();
        two.extend(ring_points(&g, Vec3::new(6.0, -0.35, 0.0), 0.2));
        let labels = scan_pattern(&two, &g, &params);
        assert_eq!(cluster_count(&labels), 2);
        assert!(labels[..k].iter().all(|&l| l == labels[0]));
        assert!(labels[k..].iter().all(|&l| l == labels[k]) && labels[0] != labels[k]);
    }

    #[test]
    fn arc_overlap_handles_the_wrap() {
        use std::f64::consts::TAU;
        assert!((arc_overlap(0.1, 0.2, 0.2, 0.3) - 0.1).abs() < 1e-12);
        assert!((arc_overlap(TAU - 0.05, 0.1, 0.0, 0.1) - 0.05).abs() < 1e-12);
        assert!(arc_overlap(1.0, 0.1, 2.0, 0.1).abs() < 1e-12);
    }
}
