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
#[serde(deny_unknown_fields)]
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
#[serde(default, deny_unknown_fields)]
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
    /// Number of returns.
    len: usize,
    /// Lowest input index among them.
    first_point: u32,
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
    /// A segment not yet written (it joins nothing).
    const PLACEHOLDER: Self = Self {
        rank: 0,
        len: 0,
        first_point: u32::MAX,
        mean: Vec3::new(0.0, 0.0, 0.0),
        ends: [Vec3::new(0.0, 0.0, 0.0); 2],
        extent_m: f64::INFINITY,
        range_m: 0.0,
        phi_start_rad: 0.0,
        phi_width_rad: 0.0,
    };

    /// The representative points: first, mean and last return.
    fn representatives(&self) -> [Vec3; 3] {
        [self.ends[0], self.mean, self.ends[1]]
    }
}

/// The lesser of `a` and `b`, `a` where `b` is NaN: `f64::min` for
/// numbers, one instruction instead of its NaN handling in the hot loops.
#[inline]
fn lesser(a: f64, b: f64) -> f64 {
    if b < a { b } else { a }
}

/// The greater of `a` and `b`, `a` where `b` is NaN (see [`lesser`]).
#[inline]
fn greater(a: f64, b: f64) -> f64 {
    if b > a { b } else { a }
}

/// Axis-aligned box `(lo, hi)` of a segment's representative points.
type Bounds = (Vec3, Vec3);

fn representative_bounds(s: &Segment) -> Bounds {
    let [a, b, c] = s.representatives();
    (
        Vec3::new(
            lesser(lesser(a.x, b.x), c.x),
            lesser(lesser(a.y, b.y), c.y),
            lesser(lesser(a.z, b.z), c.z),
        ),
        Vec3::new(
            greater(greater(a.x, b.x), c.x),
            greater(greater(a.y, b.y), c.y),
            greater(greater(a.z, b.z), c.z),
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
            best = lesser(best, d.dot(d));
        }
    }
    best.sqrt()
}

/// Squared distance between two boxes (0 where they overlap): a lower bound
/// of [`representative_distance`]², cheap enough to try first.
fn bounds_gap_squared(a: &Bounds, b: &Bounds) -> f64 {
    let gap = |alo: f64, ahi: f64, blo: f64, bhi: f64| greater(greater(blo - ahi, alo - bhi), 0.0);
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

/// Inclusive ranges of grid cells, (x, y).
type Cells = ((usize, usize), (usize, usize));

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
    fn cells(&self, b: &Bounds, margin_m: f64) -> Cells {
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

    /// Every segment of `rank` in `cells` (from [`Self::cells`]; a segment in
    /// several cells comes once per cell).
    fn for_each(&self, cells: Cells, rank: usize, mut f: impl FnMut(usize)) {
        let ((x_lo, x_hi), (y_lo, y_hi)) = cells;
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

/// Mean ring spacing between ranks `ra` and `rb` (elevations `ea`, `eb`):
/// adjacent rings on one vertical surface give d_norm ≈ 1 even where the
/// spacing varies.
fn ring_spacing_rad(ra: usize, rb: usize, ea: f64, eb: f64) -> f64 {
    (ea - eb).abs() / ra.abs_diff(rb) as f64
}

/// The join test of two segments on different rings, `dtheta` their
/// [`ring_spacing_rad`]: representative distance within
/// `max_mean_distance_m` and d_norm + φ_∩norm < `eps_custom`.
fn segments_join(sa: &Segment, sb: &Segment, dtheta: f64, params: &ScanPatternParams) -> bool {
    let d = representative_distance(sa, sb);
    if d > params.max_mean_distance_m {
        return false;
    }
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
    // elevation rank of each ring
    let mut order: Vec<usize> = (0..rings).collect();
    order.sort_by(|&a, &b| {
        geometry.ring_elevations_rad[a].total_cmp(&geometry.ring_elevations_rad[b])
    });
    let mut rank = vec![0; rings];
    for (r, &ring) in order.iter().enumerate() {
        rank[ring] = r;
    }
    let rank_elevation: Vec<f64> = order
        .iter()
        .map(|&ring| geometry.ring_elevations_rad[ring])
        .collect();

    // Step 1: segments per ring, all rings in one pass over the returns in
    // the order they come (a rotating sensor fires a column at a time, so
    // each ring is in azimuth order and the pass is sequential); a scan whose
    // rings are not in azimuth order is grouped and sorted first.
    let segmenter = Segmenter {
        points,
        geometry,
        params,
        rank: &rank,
    };
    let Segmentation {
        segments,
        point_segment,
        aliases,
    } = match segmenter.run(Visit::InputOrder) {
        Some(s) => s,
        None => {
            // counting sort by ring, then each ring by azimuth (stable:
            // returns of one azimuth keep their order)
            let mut ring_start = vec![0_usize; rings + 1];
            for p in points {
                if let Some(c) = ring_start.get_mut(usize::from(p.ring) + 1) {
                    *c += 1;
                }
            }
            for r in 0..rings {
                ring_start[r + 1] += ring_start[r];
            }
            let mut by_ring = vec![0_u32; ring_start[rings]];
            let mut fill = ring_start.clone();
            for (i, p) in points.iter().enumerate() {
                if let Some(at) = fill.get_mut(usize::from(p.ring)) {
                    by_ring[*at] = i as u32;
                    *at += 1;
                }
            }
            for w in ring_start.windows(2) {
                by_ring[w[0]..w[1]].sort_by(|&a, &b| {
                    points[a as usize]
                        .azimuth_rad
                        .total_cmp(&points[b as usize].azimuth_rad)
                });
            }
            match segmenter.run(Visit::Sorted(&by_ring)) {
                Some(s) => s,
                None => return labels, // not reached: unchecked
            }
        }
    };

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
    // a ring's first run continued by its last one is that segment
    for &(first, last) in &aliases {
        parent[first] = last;
    }
    match search {
        PairSearch::Grid => {
            let grid = SegmentGrid::new(&segments, &bounds, &joinable, ranks, d_max / 2.0);
            // the last segment that met each segment: one visit per pair
            let mut met_by = vec![usize::MAX; segments.len()];
            // mean ring spacing from each rank to the next `max_ring_gap`
            let gap = params.max_ring_gap;
            let mut spacing = vec![0.0; ranks * (gap + 1)];
            for r in 0..ranks {
                for k in 1..=gap.min(ranks - 1 - r) {
                    spacing[r * (gap + 1) + k] =
                        ring_spacing_rad(r, r + k, rank_elevation[r], rank_elevation[r + k]);
                }
            }
            for &a in &joinable {
                let sa = &segments[a];
                let last = (sa.rank + gap).min(ranks.saturating_sub(1));
                // d_norm < eps_custom needs d < eps_custom·min(s_a, s_b)·Δθ ≤
                // eps_custom·s_a·Δθ: near the sensor that is millimetres, not
                // `max_mean_distance_m` (the slack covers rounding)
                let reach_to = |r: usize| {
                    let dtheta = spacing[sa.rank * (gap + 1) + r - sa.rank];
                    lesser(
                        d_max,
                        params.eps_custom * sa.range_m * dtheta * (1.0 + 1e-9),
                    )
                };
                // one cell range for all ranks, at the largest reach
                let widest = (sa.rank + 1..=last).map(reach_to).fold(0.0, f64::max);
                let cells = grid.cells(&bounds[a], widest);
                for r in sa.rank + 1..=last {
                    let reach = reach_to(r);
                    let dtheta = spacing[sa.rank * (gap + 1) + r - sa.rank];
                    grid.for_each(cells, r, |b| {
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
                        if segments_join(sa, &segments[b], dtheta, params) {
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
                        && segments_join(
                            sa,
                            sb,
                            ring_spacing_rad(
                                sa.rank,
                                sb.rank,
                                rank_elevation[sa.rank],
                                rank_elevation[sb.rank],
                            ),
                            params,
                        )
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
    let mut size = vec![0_usize; segments.len()];
    let mut first = vec![u32::MAX; segments.len()];
    let mut roots = Vec::with_capacity(segments.len());
    for (s, seg) in segments.iter().enumerate() {
        let r = union_find_root(&mut parent, s);
        size[r] += seg.len;
        first[r] = first[r].min(seg.first_point);
        roots.push(r);
    }
    let mut clusters: Vec<(u32, usize)> = (0..segments.len())
        .filter(|&r| roots[r] == r && size[r] >= params.min_cluster_points)
        .map(|r| (first[r], r))
        .collect();
    clusters.sort_unstable();
    let mut number = vec![NOISE; segments.len()];
    for (k, &(_, r)) in clusters.iter().enumerate() {
        number[r] = k as i32;
    }
    let segment_label: Vec<i32> = roots.iter().map(|&r| number[r]).collect();
    for (label, &s) in labels.iter_mut().zip(&point_segment) {
        // `u32::MAX`: a return of no ring
        if let Some(&l) = segment_label.get(s as usize) {
            *label = l;
        }
    }
    labels
}

/// `x` in [0, 2π) for x in [−2π, 4π): `rem_euclid(2π)` without its division.
fn wrap_turn(x: f64) -> f64 {
    use std::f64::consts::TAU;
    if (0.0..TAU).contains(&x) {
        x
    } else if (-TAU..0.0).contains(&x) {
        x + TAU
    } else if (TAU..2.0 * TAU).contains(&x) {
        x - TAU
    } else {
        x.rem_euclid(TAU)
    }
}

/// Segments of a scan, from [`Segmenter::run`].
struct Segmentation {
    segments: Vec<Segment>,
    /// Each return's segment (`u32::MAX`: a return of no ring).
    point_segment: Vec<u32>,
    /// (first, last) runs of a ring that are one segment across 2π: the
    /// first holds the returns before the ring's first break, the last all
    /// of the segment's features (the first joins nothing).
    aliases: Vec<(usize, usize)>,
}

/// The run of a ring being built. Its returns are named by input index, so
/// that extending it writes a few words (the hot loop of segmentation).
#[derive(Debug, Clone, Copy)]
struct OpenRun {
    segment: u32,
    /// Lowest input index of its returns.
    first_point: u32,
    /// Its first and last return in azimuth order.
    head_point: u32,
    last_point: u32,
    count: u32,
    sum: Vec3,
    range_sum: f64,
}

/// Where a ring's segmentation stands.
#[derive(Debug, Clone, Copy, Default)]
struct RingState {
    open: Option<OpenRun>,
    /// The ring's first run, once a break closed it.
    first: Option<OpenRun>,
    /// The ring's first return.
    first_return: Option<u32>,
    start_azimuth_rad: f64,
    /// Where the azimuth fell, if it did (the scan began mid-turn): the
    /// returns before and after.
    fall: Option<[u32; 2]>,
}

/// How [`Segmenter::run`] visits the returns.
#[derive(Debug, Clone, Copy)]
enum Visit<'a> {
    /// In input order, checked to be each ring's azimuth order.
    InputOrder,
    /// Grouped by ring, each in azimuth order (not checked).
    Sorted(&'a [u32]),
}

/// Step 1 of [`scan_pattern`]: consecutive returns of a ring closer than
/// ε(s) form a segment.
struct Segmenter<'a> {
    points: &'a [ScanPoint],
    geometry: &'a LidarGeometry,
    params: &'a ScanPatternParams,
    /// Elevation rank of each ring.
    rank: &'a [usize],
}

impl Segmenter<'_> {
    /// Whether two consecutive returns of a ring are in one segment: closer
    /// than ε(s) = N_min·Δφ·s, s the nearer range.
    fn joins(&self, a: &ScanPoint, b: &ScanPoint) -> bool {
        let s = lesser(a.range_m, b.range_m);
        let eps = greater(
            self.params.n_min * self.geometry.horizontal_resolution_rad * s,
            self.params.min_segment_gap_m,
        );
        let d = a.position - b.position;
        d.dot(d) < eps * eps
    }

    /// Segments the returns visited in `visit`; in input order `None` where
    /// a ring's returns are not in azimuth order from some azimuth on round
    /// the circle (a rotating sensor's scan may begin anywhere).
    fn run(&self, visit: Visit<'_>) -> Option<Segmentation> {
        match visit {
            Visit::InputOrder => self.run_in(0..self.points.len() as u32, true),
            Visit::Sorted(by_ring) => self.run_in(by_ring.iter().copied(), false),
        }
    }

    fn run_in(&self, order: impl Iterator<Item = u32>, check: bool) -> Option<Segmentation> {
        let rings = self.geometry.rings();
        let points = self.points;
        let mut out = Segmentation {
            segments: Vec::new(),
            point_segment: vec![u32::MAX; points.len()],
            aliases: Vec::new(),
        };
        let mut state = vec![RingState::default(); rings];
        for i in order {
            let p = &points[i as usize];
            let ring = usize::from(p.ring);
            let Some(st) = state.get_mut(ring) else {
                continue;
            };
            if check
                && let Some(run) = &st.open
                && (p.azimuth_rad < points[run.last_point as usize].azimuth_rad
                    || (st.fall.is_some() && p.azimuth_rad >= st.start_azimuth_rad))
            {
                // the azimuth may fall once (past 2π), and the ring must then
                // stay short of where it began
                if st.fall.is_some() || p.azimuth_rad >= st.start_azimuth_rad {
                    return None;
                }
                st.fall = Some([run.last_point, i]);
            }
            let open = match st.open.as_mut() {
                Some(run) if self.joins(&points[run.last_point as usize], p) => {
                    if !check {
                        // visited in azimuth order: not the lowest first
                        run.first_point = run.first_point.min(i);
                    }
                    run.sum = run.sum + p.position;
                    run.range_sum += p.range_m;
                    run.count += 1;
                    run.last_point = i;
                    run.segment
                }
                _ => {
                    if let Some(run) = st.open {
                        self.close(&mut out, ring, run, run.last_point);
                        st.first.get_or_insert(run);
                    }
                    if st.first_return.is_none() {
                        st.first_return = Some(i);
                        st.start_azimuth_rad = p.azimuth_rad;
                    }
                    let segment = out.segments.len() as u32;
                    out.segments.push(Segment::PLACEHOLDER);
                    st.open = Some(OpenRun {
                        segment,
                        first_point: i,
                        head_point: i,
                        last_point: i,
                        count: 1,
                        sum: p.position,
                        range_sum: p.range_m,
                    });
                    segment
                }
            };
            out.point_segment[i as usize] = open;
        }
        for (ring, st) in state.iter().enumerate() {
            let Some(last) = st.open else {
                continue;
            };
            // The ring closes at 2π: where its last return joins its first,
            // the last run continues into the first one.
            match (st.first, st.first_return) {
                (Some(first), Some(start))
                    if self.joins(&points[last.last_point as usize], &points[start as usize]) =>
                {
                    let merged = OpenRun {
                        first_point: last.first_point.min(first.first_point),
                        sum: last.sum + first.sum,
                        range_sum: last.range_sum + first.range_sum,
                        count: last.count + first.count,
                        ..last
                    };
                    self.close(&mut out, ring, merged, first.last_point);
                    let dead = &mut out.segments[first.segment as usize];
                    dead.len = 0;
                    dead.extent_m = f64::INFINITY;
                    out.aliases
                        .push((first.segment as usize, last.segment as usize));
                }
                (None, _) if st.fall.is_some() => {
                    // one run round the whole ring: it starts where azimuth
                    // order starts, after the fall, as if sorted
                    let [before, after] = st.fall.unwrap_or_default();
                    let whole = OpenRun {
                        head_point: after,
                        ..last
                    };
                    self.close(&mut out, ring, whole, before);
                }
                _ => self.close(&mut out, ring, last, last.last_point),
            }
        }
        Some(out)
    }

    /// Writes the segment of `run`, whose last return is `tail`.
    fn close(&self, out: &mut Segmentation, ring: usize, run: OpenRun, tail: u32) {
        let dphi = self.geometry.horizontal_resolution_rad;
        let (head, tail) = (
            &self.points[run.head_point as usize],
            &self.points[tail as usize],
        );
        let count = f64::from(run.count);
        let mean = run.sum * (1.0 / count);
        let ends = [head.position, tail.position];
        let width = wrap_turn(tail.azimuth_rad - head.azimuth_rad);
        out.segments[run.segment as usize] = Segment {
            rank: self.rank[ring],
            len: run.count as usize,
            first_point: run.first_point,
            mean,
            ends,
            extent_m: (ends[0] - mean).norm().max((ends[1] - mean).norm()),
            range_m: run.range_sum / count,
            phi_start_rad: wrap_turn(head.azimuth_rad - dphi / 2.0),
            phi_width_rad: width + dphi,
        };
    }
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

    /// The live segments of `points` in input order, in a canonical order.
    fn segments_of(points: &[ScanPoint], g: &LidarGeometry) -> Vec<Segment> {
        let mut order: Vec<usize> = (0..g.rings()).collect();
        order.sort_by(|&a, &b| g.ring_elevations_rad[a].total_cmp(&g.ring_elevations_rad[b]));
        let mut rank = vec![0; g.rings()];
        for (r, &ring) in order.iter().enumerate() {
            rank[ring] = r;
        }
        let params = ScanPatternParams::default();
        let segmenter = Segmenter {
            points,
            geometry: g,
            params: &params,
            rank: &rank,
        };
        let mut out: Vec<Segment> = segmenter
            .run(Visit::InputOrder)
            .expect("each ring in azimuth order round the circle")
            .segments
            .into_iter()
            .filter(|s| s.len > 0)
            .collect();
        out.sort_by(|a, b| {
            (a.rank, a.phi_start_rad)
                .partial_cmp(&(b.rank, b.phi_start_rad))
                .unwrap()
        });
        out
    }

    #[test]
    fn segments_do_not_depend_on_where_the_scan_begins() {
        let mut g = LidarGeometry::helios32();
        g.horizontal_resolution_rad *= 3.0;
        let mut points = room_scan(&g);
        // one more ring, round the sensor in one run: a circle on the floor
        let ring = g.rings() as u16 - 1;
        points.retain(|p| p.ring != ring);
        for c in 0..g.columns() {
            let az = c as f64 * g.horizontal_resolution_rad;
            let p = Vec3::new(0.3 * az.cos(), 0.3 * az.sin(), -0.5);
            points.push(ScanPoint::from_lidar_frame(p, ring));
        }
        let n = points.len();
        let sorted = segments_of(&points, &g);
        let whole = sorted.iter().filter(|s| s.phi_width_rad > 6.0).count();
        assert_eq!(whole, 1, "the floor ring is one segment");
        for k in [1, n / 3, n / 2 + 7, n - 100, n - 1] {
            // the scan begins k returns later (mid-turn), as a sensor may
            let mut begun = points.clone();
            begun.rotate_left(k);
            let rotated = segments_of(&begun, &g);
            assert_eq!(rotated.len(), sorted.len(), "begun at return {k}");
            for (a, b) in rotated.iter().zip(&sorted) {
                assert_eq!((a.rank, a.len), (b.rank, b.len));
                assert_eq!(a.ends, b.ends);
                assert!((a.phi_start_rad - b.phi_start_rad).abs() < 1e-12);
                assert!((a.phi_width_rad - b.phi_width_rad).abs() < 1e-12);
                // the sums run in another order
                assert!((a.mean - b.mean).norm() < 1e-12);
                assert!((a.range_m - b.range_m).abs() < 1e-12);
            }
            let labels = scan_pattern(&begun, &g, &ScanPatternParams::default());
            assert!(numbered_in_order(&labels), "begun at return {k}");
        }
    }

    /// Whether clusters are numbered 0, 1, … by their first return.
    fn numbered_in_order(labels: &[i32]) -> bool {
        let mut next = 0;
        for &l in labels {
            if l == next {
                next += 1;
            } else if l > next {
                return false;
            }
        }
        next > 0
    }

    #[test]
    fn a_shuffled_scan_gives_the_same_clusters() {
        let mut g = LidarGeometry::vlp16();
        g.horizontal_resolution_rad *= 3.0;
        let points = room_scan(&g);
        let labels = scan_pattern(&points, &g, &ScanPatternParams::default());
        // a fixed permutation (LCG-driven Fisher–Yates)
        let mut perm: Vec<usize> = (0..points.len()).collect();
        let mut seed = 7_u64;
        for i in (1..perm.len()).rev() {
            seed = seed.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1);
            perm.swap(i, (seed >> 33) as usize % (i + 1));
        }
        let shuffled: Vec<ScanPoint> = perm.iter().map(|&i| points[i]).collect();
        let got = scan_pattern(&shuffled, &g, &ScanPatternParams::default());
        // the same partition: one label of the original per label here
        let mut map = std::collections::HashMap::new();
        for (j, &i) in perm.iter().enumerate() {
            assert_eq!(got[j] == NOISE, labels[i] == NOISE, "return {i}");
            if got[j] != NOISE {
                assert_eq!(
                    *map.entry(got[j]).or_insert(labels[i]),
                    labels[i],
                    "return {i}"
                );
            }
        }
        assert_eq!(map.len(), cluster_count(&labels));
        assert!(map.len() >= 6);
        assert!(numbered_in_order(&labels) && numbered_in_order(&got));
    }

    #[test]
    fn arc_overlap_handles_the_wrap() {
        use std::f64::consts::TAU;
        assert!((arc_overlap(0.1, 0.2, 0.2, 0.3) - 0.1).abs() < 1e-12);
        assert!((arc_overlap(TAU - 0.05, 0.1, 0.0, 0.1) - 0.05).abs() < 1e-12);
        assert!(arc_overlap(1.0, 0.1, 2.0, 0.1).abs() < 1e-12);
    }

    #[test]
    #[allow(clippy::float_cmp)] // the same value, exactly, is the claim
    fn lesser_and_greater_are_min_and_max_for_numbers() {
        let values = [
            -3.5,
            -0.0,
            0.0,
            1e-300,
            2.0,
            7.25,
            f64::INFINITY,
            f64::NEG_INFINITY,
        ];
        for a in values {
            for b in values {
                // equal values (0 and −0 too) compare equal either way
                assert_eq!(lesser(a, b), a.min(b), "lesser({a}, {b})");
                assert_eq!(greater(a, b), a.max(b), "greater({a}, {b})");
            }
            // a NaN second argument is ignored, as `min`/`max` ignore it
            assert_eq!(lesser(a, f64::NAN), a);
            assert_eq!(greater(a, f64::NAN), a);
        }
    }
}
