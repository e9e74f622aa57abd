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
#[serde(default)]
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
    /// The run's returns are `run_points[first..first + len]`.
    first: usize,
    len: usize,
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

impl Segment {
    /// The representative points: first, mean and last return.
    fn representatives(&self) -> [Vec3; 3] {
        [self.ends[0], self.mean, self.ends[1]]
    }
}

/// Axis-aligned box `(lo, hi)` of a segment's representative points.
type Bounds = (Vec3, Vec3);

fn representative_bounds(s: &Segment) -> Bounds {
    let [a, b, c] = s.representatives();
    (
        Vec3::new(
            a.x.min(b.x).min(c.x),
            a.y.min(b.y).min(c.y),
            a.z.min(b.z).min(c.z),
        ),
        Vec3::new(
            a.x.max(b.x).max(c.x),
            a.y.max(b.y).max(c.y),
            a.z.max(b.z).max(c.z),
        ),
    )
}

/// Distance between two segments, from their representative points (first,
/// mean, last return): the nearest pair. For segments of similar length this
/// is about the paper's mean-point distance; a short segment next to the end
/// of a long one (a bed's headboard beside its side rail) is near, as it is.
fn representative_distance(a: &Segment, b: &Segment) -> f64 {
    let mut best = f64::INFINITY;
    for p in a.representatives() {
        for q in b.representatives() {
            let d = p - q;
            best = best.min(d.dot(d));
        }
    }
    best.sqrt()
}

/// Squared distance between two boxes (0 where they overlap): a lower bound
/// of [`representative_distance`]², cheap enough to try first.
fn bounds_gap_squared(a: &Bounds, b: &Bounds) -> f64 {
    let gap = |alo: f64, ahi: f64, blo: f64, bhi: f64| (blo - ahi).max(alo - bhi).max(0.0);
    let x = gap(a.0.x, a.1.x, b.0.x, b.1.x);
    let y = gap(a.0.y, a.1.y, b.0.y, b.1.y);
    let z = gap(a.0.z, a.1.z, b.0.z, b.1.z);
    x * x + y * y + z * z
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

/// Most (cell, rank) lists the segment grid of [`scan_pattern`] allocates for
/// one scan; past it the cells grow (the search stays exact, only slower).
const MAX_GRID_LISTS: usize = 1 << 18;

/// Segments binned by (BEV cell, elevation rank) in singly linked lists: a
/// segment's join candidates are the few lists that its neighbourhood and the
/// next `max_ring_gap` ranks touch. Each segment is in every cell its
/// representative box covers.
struct SegmentGrid {
    origin_m: (f64, f64),
    /// 1 / cell size.
    per_cell: f64,
    nx: usize,
    ny: usize,
    ranks: usize,
    head: Vec<u32>,
    /// Per entry: the next entry of the same list, and the segment.
    entries: Vec<(u32, u32)>,
}

impl SegmentGrid {
    const END: u32 = u32::MAX;

    fn new(
        segments: &[Segment],
        bounds: &[Bounds],
        members: &[usize],
        ranks: usize,
        cell_m: f64,
    ) -> Self {
        let (mut x0, mut y0, mut x1, mut y1) = (0.0_f64, 0.0_f64, 0.0_f64, 0.0_f64);
        for (k, &i) in members.iter().enumerate() {
            let (lo, hi) = bounds[i];
            if k == 0 {
                (x0, y0, x1, y1) = (lo.x, lo.y, hi.x, hi.y);
            }
            x0 = x0.min(lo.x);
            y0 = y0.min(lo.y);
            x1 = x1.max(hi.x);
            y1 = y1.max(hi.y);
        }
        let cells = |c: f64, span: f64| ((span / c) as usize).saturating_add(1);
        let mut cell_m = cell_m.max(1e-3);
        while cells(cell_m, x1 - x0)
            .saturating_mul(cells(cell_m, y1 - y0))
            .saturating_mul(ranks)
            > MAX_GRID_LISTS
        {
            cell_m *= 2.0;
        }
        let mut grid = Self {
            origin_m: (x0, y0),
            per_cell: 1.0 / cell_m,
            nx: cells(cell_m, x1 - x0),
            ny: cells(cell_m, y1 - y0),
            ranks,
            head: Vec::new(),
            entries: Vec::with_capacity(members.len() * 2),
        };
        grid.head = vec![Self::END; grid.nx * grid.ny * ranks];
        for &i in members {
            let ((x_lo, x_hi), (y_lo, y_hi)) = grid.cells(&bounds[i], 0.0);
            for y in y_lo..=y_hi {
                for x in x_lo..=x_hi {
                    let list = (y * grid.nx + x) * ranks + segments[i].rank;
                    let entry = grid.entries.len() as u32;
                    grid.entries.push((grid.head[list], i as u32));
                    grid.head[list] = entry;
                }
            }
        }
        grid
    }

    /// Cell ranges (x, y) that the box grown by `margin_m` touches.
    fn cells(&self, b: &Bounds, margin_m: f64) -> ((usize, usize), (usize, usize)) {
        let index = |v: f64, o: f64, n: usize| {
            // `as` saturates: NaN and negatives give 0
            (((v - o) * self.per_cell) as usize).min(n - 1)
        };
        (
            (
                index(b.0.x - margin_m, self.origin_m.0, self.nx),
                index(b.1.x + margin_m, self.origin_m.0, self.nx),
            ),
            (
                index(b.0.y - margin_m, self.origin_m.1, self.ny),
                index(b.1.y + margin_m, self.origin_m.1, self.ny),
            ),
        )
    }

    /// Every segment of `rank` in the cells the box grown by `margin_m`
    /// touches (a segment in several cells comes once per cell).
    fn for_each(&self, b: &Bounds, margin_m: f64, rank: usize, mut f: impl FnMut(usize)) {
        let ((x_lo, x_hi), (y_lo, y_hi)) = self.cells(b, margin_m);
        for y in y_lo..=y_hi {
            for x in x_lo..=x_hi {
                let mut e = self.head[(y * self.nx + x) * self.ranks + rank];
                while e != Self::END {
                    let (next, segment) = self.entries[e as usize];
                    f(segment as usize);
                    e = next;
                }
            }
        }
    }
}

/// The join test of two segments on different rings (elevations `ea`, `eb`):
/// representative distance within `max_mean_distance_m` and
/// d_norm + φ_∩norm < `eps_custom`.
fn segments_join(sa: &Segment, sb: &Segment, ea: f64, eb: f64, params: &ScanPatternParams) -> bool {
    let d = representative_distance(sa, sb);
    if d > params.max_mean_distance_m {
        return false;
    }
    // mean ring spacing between the two rings: adjacent rings on one
    // vertical surface give d_norm ≈ 1 even where spacing varies
    let dtheta = (ea - eb).abs() / sa.rank.abs_diff(sb.rank) as f64;
    let d_norm = d / (sa.range_m.min(sb.range_m) * dtheta);
    if d_norm >= params.eps_custom {
        return false; // φ_∩norm ≥ 0
    }
    let inter = arc_overlap(
        sa.phi_start_rad,
        sa.phi_width_rad,
        sb.phi_start_rad,
        sb.phi_width_rad,
    );
    let phi_norm = 1.0 - inter / sa.phi_width_rad.min(sb.phi_width_rad);
    d_norm + phi_norm < params.eps_custom
}

/// How [`scan_pattern_with`] finds the segment pairs to test.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum PairSearch {
    /// The grid with exact pre-checks.
    Grid,
    /// Every pair (tests' reference).
    #[cfg_attr(not(test), allow(dead_code))]
    All,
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
///
/// Cost: O(n) to segment (rings arrive in azimuth order from a rotating
/// sensor; they are sorted otherwise), then each segment meets only the
/// segments of the next rings in its BEV neighbourhood (a grid of cells half
/// `max_mean_distance_m` wide), each pair first through a box bound. The
/// neighbourhood's radius is the largest d that can still pass, min(
/// `max_mean_distance_m`, eps_custom·s·Δθ): millimetres for a wall beside the
/// sensor, whose hundreds of short segments would otherwise all meet. The
/// labels are exactly those of comparing every pair.
#[must_use]
pub fn scan_pattern(
    points: &[ScanPoint],
    geometry: &LidarGeometry,
    params: &ScanPatternParams,
) -> Vec<i32> {
    scan_pattern_with(points, geometry, params, PairSearch::Grid)
}

fn scan_pattern_with(
    points: &[ScanPoint],
    geometry: &LidarGeometry,
    params: &ScanPatternParams,
    search: PairSearch,
) -> Vec<i32> {
    let n = points.len();
    let mut labels = vec![NOISE; n];
    let rings = geometry.rings();
    if n == 0 || rings == 0 {
        return labels;
    }
    let dphi = geometry.horizontal_resolution_rad;
    // elevation rank of each ring
    let mut order: Vec<usize> = (0..rings).collect();
    order.sort_by(|&a, &b| {
        geometry.ring_elevations_rad[a].total_cmp(&geometry.ring_elevations_rad[b])
    });
    let mut rank = vec![0; rings];
    for (r, &ring) in order.iter().enumerate() {
        rank[ring] = r;
    }

    // Step 1: segments per ring. Returns grouped by ring (counting sort),
    // each ring in azimuth order.
    let mut ring_start = vec![0_usize; rings + 1];
    for p in points {
        if let Some(c) = ring_start.get_mut(p.ring as usize + 1) {
            *c += 1;
        }
    }
    for r in 0..rings {
        ring_start[r + 1] += ring_start[r];
    }
    let mut by_ring = vec![0_u32; ring_start[rings]];
    let mut fill = ring_start.clone();
    for (i, p) in points.iter().enumerate() {
        if let Some(at) = fill.get_mut(p.ring as usize) {
            by_ring[*at] = i as u32;
            *at += 1;
        }
    }
    let joins = |a: u32, b: u32| {
        let (pa, pb) = (&points[a as usize], &points[b as usize]);
        let s = pa.range_m.min(pb.range_m);
        let eps = (params.n_min * dphi * s).max(params.min_segment_gap_m);
        let d = pa.position - pb.position;
        d.dot(d) < eps * eps
    };
    let azimuth = |i: u32| points[i as usize].azimuth_rad;
    let mut segments: Vec<Segment> = Vec::new();
    let mut seg_elevation: Vec<f64> = Vec::new();
    // the runs' returns, run after run
    let mut run_points: Vec<u32> = Vec::with_capacity(by_ring.len());
    for ring in 0..rings {
        let idx = &mut by_ring[ring_start[ring]..ring_start[ring + 1]];
        if idx.is_empty() {
            continue;
        }
        if !idx.is_sorted_by(|&a, &b| azimuth(a) <= azimuth(b)) {
            idx.sort_by(|&a, &b| azimuth(a).total_cmp(&azimuth(b)));
        }
        let len = idx.len();
        // The ring closes at 2π: where the last return joins the first, the
        // first run continues the last one, so start after the first break.
        let first_break = (1..len).find(|&k| !joins(idx[k - 1], idx[k]));
        let start = match first_break {
            Some(k) if joins(idx[len - 1], idx[0]) => k,
            _ => 0,
        };
        idx.rotate_left(start);
        let mut k = 0;
        while k < len {
            let first = run_points.len();
            run_points.push(idx[k]);
            k += 1;
            while k < len && joins(idx[k - 1], idx[k]) {
                run_points.push(idx[k]);
                k += 1;
            }
            let run = &run_points[first..];
            let count = run.len() as f64;
            let mut mean = Vec3::default();
            let mut range = 0.0;
            for &i in run {
                mean = mean + points[i as usize].position;
                range += points[i as usize].range_m;
            }
            let (head, tail) = (run[0], run[run.len() - 1]);
            let width = (azimuth(tail) - azimuth(head)).rem_euclid(std::f64::consts::TAU);
            let mean = mean * (1.0 / count);
            let ends = [
                points[head as usize].position,
                points[tail as usize].position,
            ];
            let extent_m = (ends[0] - mean).norm().max((ends[1] - mean).norm());
            segments.push(Segment {
                rank: rank[ring],
                first,
                len: run.len(),
                mean,
                ends,
                extent_m,
                range_m: range / count,
                phi_start_rad: (azimuth(head) - dphi / 2.0).rem_euclid(std::f64::consts::TAU),
                phi_width_rad: width + dphi,
            });
            seg_elevation.push(geometry.ring_elevations_rad[ring]);
        }
    }

    // Step 2: join segments across rings. Candidates of segment a: the
    // segments of the next `max_ring_gap` ranks (in elevation order) in the
    // grid cells within `max_mean_distance_m` of a's representative box —
    // every pair that can pass the distance pre-check.
    let d_max = params.max_mean_distance_m;
    let joinable: Vec<usize> = (0..segments.len())
        .filter(|&i| segments[i].extent_m <= params.max_segment_extent_m)
        .collect();
    let bounds: Vec<Bounds> = segments.iter().map(representative_bounds).collect();
    let ranks = segments.iter().map(|s| s.rank + 1).max().unwrap_or(0);
    let mut parent: Vec<usize> = (0..segments.len()).collect();
    match search {
        PairSearch::Grid => {
            let grid = SegmentGrid::new(&segments, &bounds, &joinable, ranks, d_max / 2.0);
            // the last segment that met each segment: one visit per pair
            let mut met_by = vec![usize::MAX; segments.len()];
            let mut rank_elevation = vec![0.0; rings];
            for (ring, &r) in rank.iter().enumerate() {
                rank_elevation[r] = geometry.ring_elevations_rad[ring];
            }
            for &a in &joinable {
                let sa = &segments[a];
                for r in sa.rank + 1..=(sa.rank + params.max_ring_gap).min(ranks.saturating_sub(1))
                {
                    // d_norm < eps_custom needs d < eps_custom·min(s_a, s_b)·Δθ ≤
                    // eps_custom·s_a·Δθ: near the sensor that is millimetres, not
                    // `max_mean_distance_m` (the slack covers rounding)
                    let dtheta =
                        (rank_elevation[r] - rank_elevation[sa.rank]).abs() / (r - sa.rank) as f64;
                    let reach = d_max.min(params.eps_custom * sa.range_m * dtheta * (1.0 + 1e-9));
                    grid.for_each(&bounds[a], reach, r, |b| {
                        if met_by[b] == a
                            || bounds_gap_squared(&bounds[a], &bounds[b]) > reach * reach
                        {
                            return;
                        }
                        met_by[b] = a;
                        let (ra, rb) = (
                            union_find_root(&mut parent, a),
                            union_find_root(&mut parent, b),
                        );
                        if ra == rb {
                            return; // joined already
                        }
                        if segments_join(
                            sa,
                            &segments[b],
                            seg_elevation[a],
                            seg_elevation[b],
                            params,
                        ) {
                            parent[ra.max(rb)] = ra.min(rb);
                        }
                    });
                }
            }
        }
        PairSearch::All => {
            // the reference: every pair, no pre-check but the rank window
            for &a in &joinable {
                for &b in &joinable {
                    let (sa, sb) = (&segments[a], &segments[b]);
                    if sb.rank > sa.rank
                        && sb.rank <= sa.rank + params.max_ring_gap
                        && segments_join(sa, sb, seg_elevation[a], seg_elevation[b], params)
                    {
                        let (ra, rb) = (
                            union_find_root(&mut parent, a),
                            union_find_root(&mut parent, b),
                        );
                        parent[ra.max(rb)] = ra.min(rb);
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
        size[r] += seg.len;
    }
    let mut root_of_point = vec![usize::MAX; n];
    for (seg, &r) in segments.iter().zip(&roots) {
        if size[r] >= params.min_cluster_points {
            for &i in &run_points[seg.first..seg.first + seg.len] {
                root_of_point[i as usize] = r;
            }
        }
    }
    let mut number = vec![NOISE; segments.len()];
    let mut clusters = 0;
    for (i, &r) in root_of_point.iter().enumerate() {
        if r != usize::MAX {
            if number[r] == NOISE {
                number[r] = clusters;
                clusters += 1;
            }
            labels[i] = number[r];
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

    /// Ray-cast returns of a room: floor 2.4 m below the sensor, a wall
    /// 0.4 m behind it (a wall-mounted node: hundreds of short segments close
    /// to the sensor), a far wall, upright cylinders from 1 m to 18 m; a
    /// little range noise from a fixed-seed LCG. Rings in firing order.
    fn room_scan(geometry: &LidarGeometry) -> Vec<ScanPoint> {
        let people = [
            (1.0, 0.6),
            (3.0, -1.0),
            (3.4, -0.6),
            (7.5, 2.0),
            (12.0, -3.0),
            (18.0, 1.0),
        ];
        let mut seed = 0x2545_f491_4f6c_dd1d_u64;
        let mut noise = move || {
            seed = seed.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1);
            ((seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 0.02
        };
        let mut out = Vec::new();
        for c in 0..geometry.columns() {
            let az = c as f64 * geometry.horizontal_resolution_rad;
            for (ring, &el) in geometry.ring_elevations_rad.iter().enumerate() {
                let dir = Vec3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin());
                let mut t = f64::INFINITY;
                if dir.z < 0.0 {
                    t = t.min(-2.4 / dir.z);
                }
                for wall_x in [-0.4, 25.0] {
                    let tx = wall_x / dir.x;
                    if tx > 0.0 {
                        t = t.min(tx);
                    }
                }
                for (px, py) in people {
                    // ray–cylinder (radius 0.2 m, z from −2.4 to −0.6) in the plane
                    let (dx, dy) = (dir.x, dir.y);
                    let a = dx * dx + dy * dy;
                    let b = -2.0 * (dx * px + dy * py);
                    let cc = px * px + py * py - 0.04;
                    let disc = b * b - 4.0 * a * cc;
                    if disc >= 0.0 {
                        let th = (-b - disc.sqrt()) / (2.0 * a);
                        let z = th * dir.z;
                        if th > 0.0 && (-2.4..=-0.6).contains(&z) {
                            t = t.min(th);
                        }
                    }
                }
                if t.is_finite() && t < geometry.max_range_m {
                    let p = dir * (t + noise());
                    out.push(ScanPoint::from_lidar_frame(p, ring as u16));
                }
            }
        }
        out
    }

    #[test]
    fn grid_search_gives_the_labels_of_every_pair() {
        let params = ScanPatternParams::default();
        for geometry in [LidarGeometry::vlp16(), LidarGeometry::helios32()] {
            let mut g = geometry.clone();
            // a third of the columns keeps the all-pairs reference quick
            g.horizontal_resolution_rad *= 3.0;
            let points = room_scan(&g);
            assert!(points.len() > 5_000, "{}", points.len());
            let grid = scan_pattern_with(&points, &g, &params, PairSearch::Grid);
            let all = scan_pattern_with(&points, &g, &params, PairSearch::All);
            assert!(cluster_count(&all) >= 6, "{}", cluster_count(&all));
            assert_eq!(grid, all, "{}", g.model);
        }
    }

    #[test]
    fn arc_overlap_handles_the_wrap() {
        use std::f64::consts::TAU;
        assert!((arc_overlap(0.1, 0.2, 0.2, 0.3) - 0.1).abs() < 1e-12);
        assert!((arc_overlap(TAU - 0.05, 0.1, 0.0, 0.1) - 0.05).abs() < 1e-12);
        assert!(arc_overlap(1.0, 0.1, 2.0, 0.1).abs() < 1e-12);
    }
}
