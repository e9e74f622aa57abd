//! A node's local perception, per frame: ROI filter → clustering → object
//! candidates in the `map` frame.

use crate::cluster::{ClusterMethod, ScanPatternParams, ScanPoint};
use crate::geometry::{Iso3, LidarGeometry, Vec2, Vec3};
use crate::roi::Roi;

/// Which clusters count as object candidates.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CandidateFilter {
    /// Fewer returns: noise.
    pub min_points: usize,
    /// Vertical extent of the returns at least this (drops floor clutter),
    /// except for a flat deck (`flat_deck_min_z_m`).
    pub min_height_m: f64,
    /// A flatter candidate is kept when it is as long as a bed
    /// ([`LargeObjectModel::min_length_m`]), no taller than one, and all its
    /// returns lie at least this high: a far bed's deck edge that a single
    /// ring crosses (in the simulated hall, a bed about 20 m from a helios32
    /// is seen by one ring at deck height). Floor clutter lies lower, and a
    /// far person's slice is shorter.
    pub flat_deck_min_z_m: f64,
    /// Footprint diagonal at most this (drops walls the ROI let through).
    pub max_footprint_m: f64,
}

impl Default for CandidateFilter {
    fn default() -> Self {
        Self {
            min_points: 5,
            min_height_m: 0.25,
            flat_deck_min_z_m: 0.3,
            max_footprint_m: 3.0,
        }
    }
}

impl CandidateFilter {
    /// Whether `c` is an object candidate (see the fields).
    #[must_use]
    pub fn keeps(&self, c: &Candidate, large: &LargeObjectModel) -> bool {
        let tall_enough = c.z_max_m - c.z_min_m >= self.min_height_m;
        let flat_deck = c.length_m >= large.min_length_m
            && c.z_max_m <= large.max_height_m
            && c.z_min_m >= self.flat_deck_min_z_m;
        c.points >= self.min_points
            && (tall_enough || flat_deck)
            && c.length_m.hypot(c.width_m) <= self.max_footprint_m
    }
}

/// Local perception settings.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LocalConfig {
    pub cluster: ClusterMethod,
    pub filter: CandidateFilter,
    /// The LiDAR sees an object's near surface: its centre lies this much
    /// farther from the sensor than the mean of the returns (about a
    /// person's half depth).
    pub surface_to_center_m: f64,
    /// Clusters whose footprint centres are closer than this are pieces of
    /// one upright object (a person's leg beside their body, a head above
    /// it) and are merged; two people cannot stand closer. 0 disables.
    pub stack_merge_m: f64,
    pub large: LargeObjectModel,
    /// Returns at least this high place an upright body (torso and head);
    /// lower ones (legs, a bed in front) only when there are too few.
    pub upper_body_min_z_m: f64,
    /// A cluster whose upper-body returns form two groups with means at
    /// least this far apart is two people abreast and is split (see
    /// `split_abreast`). 0 disables.
    pub abreast_min_separation_m: f64,
    /// A candidate's support ([`Candidate::support`]) counts the ROI's
    /// returns within this of its centroid, in plan: about a body's radius
    /// around the near surface, so returns of a person that the clustering
    /// dropped as noise or cut off as small pieces count too. 0: its own
    /// returns only.
    pub support_radius_m: f64,
}

/// Beds: low, long objects of known size, recognised by their returns and
/// placed by their visible sides.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LargeObjectModel {
    /// A candidate at least this long and at most `max_height_m` tall is a bed.
    pub min_length_m: f64,
    pub max_height_m: f64,
    /// The bed's size: its centre lies half the width behind a visible long
    /// side, half the length behind a visible end.
    pub length_m: f64,
    pub width_m: f64,
    /// Visible extent from which a side (not an end) is seen.
    pub side_min_length_m: f64,
    /// A low, flat candidate at least this long and at most this thick is a
    /// bed's end board seen end-on.
    pub board_min_length_m: f64,
    pub board_max_thickness_m: f64,
    /// Low candidates within this margin of a bed's box are its pieces
    /// (head- and footboard, castors) and are merged into it.
    pub absorb_margin_m: f64,
    /// Where a bed's side is seen shorter than its length, place the bed by
    /// what the frame shows of its ends instead of only from the visible
    /// edge facing the sensor (see `fit_bed`): an end seen whole is where
    /// the bed ends, and a placement whose hidden part the returns see
    /// through gives way to one whose hidden part lies behind something.
    pub partial_side_evidence: bool,
    /// The heights at which a bed blocks a ray anywhere in its footprint (its
    /// frame and mattress; under it only the legs stand).
    pub deck_min_z_m: f64,
    pub deck_max_z_m: f64,
    /// With `partial_side_evidence`, a bed is laid out from its other visible
    /// edge when rays that would have crossed the first placement's hidden
    /// part between the deck heights and returned from beyond it outnumber
    /// those through the other's by at least this many.
    pub seen_through_min_returns: usize,
}

impl Default for LargeObjectModel {
    /// A hospital bed, 2.1 m × 1.0 m, at most 1.15 m tall.
    fn default() -> Self {
        Self {
            min_length_m: 0.6,
            max_height_m: 1.15,
            length_m: 2.1,
            width_m: 1.0,
            side_min_length_m: 1.5,
            board_min_length_m: 0.35,
            board_max_thickness_m: 0.12,
            absorb_margin_m: 0.25,
            partial_side_evidence: true,
            deck_min_z_m: 0.42,
            deck_max_z_m: 0.58,
            seen_through_min_returns: 3,
        }
    }
}

impl Default for LocalConfig {
    fn default() -> Self {
        Self {
            cluster: ClusterMethod::ScanPattern(ScanPatternParams::default()),
            filter: CandidateFilter::default(),
            surface_to_center_m: 0.1,
            stack_merge_m: 0.3,
            large: LargeObjectModel::default(),
            upper_body_min_z_m: 1.0,
            abreast_min_separation_m: 0.4,
            support_radius_m: 0.35,
        }
    }
}

impl LocalConfig {
    /// Checks the values; names every bad one (its TOML key under
    /// `[perception.local]`), joined by "; ".
    ///
    /// # Errors
    /// A non-finite or out-of-range length, height, distance or count.
    pub fn validate(&self) -> Result<(), String> {
        let mut problems = crate::problems::Problems::new();
        match &self.cluster {
            ClusterMethod::ScanPattern(p) => {
                problems.positive("cluster.n_min", p.n_min);
                problems.positive("cluster.eps_custom", p.eps_custom);
                problems.positive("cluster.max_mean_distance_m", p.max_mean_distance_m);
                problems.non_negative("cluster.min_segment_gap_m", p.min_segment_gap_m);
                problems.positive("cluster.max_segment_extent_m", p.max_segment_extent_m);
                problems.at_least_one("cluster.min_cluster_points", p.min_cluster_points);
            }
            ClusterMethod::Dbscan(p) => {
                problems.positive("cluster.eps_m", p.eps_m);
                problems.at_least_one("cluster.min_pts", p.min_pts);
            }
        }
        let f = &self.filter;
        problems.at_least_one("filter.min_points", f.min_points);
        problems.non_negative("filter.min_height_m", f.min_height_m);
        problems.non_negative("filter.flat_deck_min_z_m", f.flat_deck_min_z_m);
        problems.positive("filter.max_footprint_m", f.max_footprint_m);
        problems.non_negative("surface_to_center_m", self.surface_to_center_m);
        problems.non_negative("stack_merge_m", self.stack_merge_m);
        problems.non_negative("abreast_min_separation_m", self.abreast_min_separation_m);
        problems.non_negative("support_radius_m", self.support_radius_m);
        problems.check(
            "upper_body_min_z_m",
            self.upper_body_min_z_m,
            true,
            "of metres above the floor",
        );
        let l = &self.large;
        problems.positive("large.min_length_m", l.min_length_m);
        problems.positive("large.max_height_m", l.max_height_m);
        problems.positive("large.width_m", l.width_m);
        problems.check(
            "large.length_m",
            l.length_m,
            l.length_m >= l.width_m,
            "≥ large.width_m",
        );
        problems.positive("large.side_min_length_m", l.side_min_length_m);
        problems.positive("large.board_min_length_m", l.board_min_length_m);
        problems.positive("large.board_max_thickness_m", l.board_max_thickness_m);
        problems.non_negative("large.absorb_margin_m", l.absorb_margin_m);
        problems.non_negative("large.deck_min_z_m", l.deck_min_z_m);
        problems.check(
            "large.deck_max_z_m",
            l.deck_max_z_m,
            l.deck_max_z_m > l.deck_min_z_m && l.deck_max_z_m <= l.max_height_m,
            "above large.deck_min_z_m and at most large.max_height_m",
        );
        problems.at_least_one("large.seen_through_min_returns", l.seen_through_min_returns);
        problems.into_result()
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
    /// The returns that back it: its own, or all the ROI's returns within
    /// [`LocalConfig::support_radius_m`] of its centroid where those are more.
    /// This is what the tracker's output rule counts
    /// ([`crate::tracking::TrackerConfig::report_min_returns`]).
    pub support: usize,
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
        let sensor = self.lidar_to_map.translation;
        let members = merge_stacked(&map, members, self.config.stack_merge_m);
        // two bodies in one cluster, then once more the pieces of a body
        // that the clustering cut off and that now lie on one of them
        let members = split_abreast(&map, members, &self.config);
        let members = merge_stacked(&map, members, self.config.stack_merge_m);
        let members = split_pushers(&map, members, &self.config.large);
        let raw: Vec<Candidate> = members
            .into_iter()
            .filter_map(|m| summarise(&map, m, sensor, &self.config))
            .collect();
        let raw = join_low_pieces(raw, &map, sensor, &self.config);
        let mut candidates: Vec<Candidate> = absorb_bed_pieces(raw, &map, sensor, &self.config)
            .into_iter()
            .filter(|c| self.config.filter.keeps(c, &self.config.large))
            .collect();
        count_support(&mut candidates, &map, &kept, self.config.support_radius_m);
        LocalFrame {
            candidates,
            points_in: points.len(),
            points_in_roi: kept.len(),
            clusters,
            labels,
        }
    }
}

/// Sets each candidate's [`Candidate::support`]: its own returns, or the ROI's
/// returns (`kept`, indices into `map`) within `radius_m` of its centroid in
/// plan where those are more. A frame has a few hundred ROI returns and tens of
/// candidates, so every pair is tested.
fn count_support(candidates: &mut [Candidate], map: &[Vec3], kept: &[u32], radius_m: f64) {
    let r2 = radius_m * radius_m;
    for c in candidates {
        let near = kept
            .iter()
            .filter(|&&i| {
                let d = map[i as usize].xy() - c.centroid;
                d.dot(d) <= r2
            })
            .count();
        c.support = c.points.max(near);
    }
}

/// A person standing at a bed's end (its pusher) often shares the bed's
/// cluster: too tall to be a bed, too long to be a person. Such a cluster is
/// split: the returns above any bed ([`LargeObjectModel::max_height_m`])
/// mark the person; those returns' footprint, widened by
/// [`PUSHER_RADIUS_M`], is the person, the rest the bed. Only when the high
/// returns are compact (one upright body, not two people side by side) and
/// the cluster reaches [`PUSHER_MIN_LENGTH_M`] beyond them.
fn split_pushers(map: &[Vec3], members: Vec<Vec<u32>>, large: &LargeObjectModel) -> Vec<Vec<u32>> {
    let mut out = Vec::with_capacity(members.len());
    for m in members {
        let high: Vec<Vec2> = m
            .iter()
            .map(|&i| map[i as usize])
            .filter(|p| p.z > large.max_height_m)
            .map(|p| p.xy())
            .collect();
        if high.len() < 3 {
            out.push(m);
            continue;
        }
        let c = high.iter().fold(Vec2::default(), |a, &p| a + p) * (1.0 / high.len() as f64);
        let compact = high.iter().all(|p| p.distance(c) <= PUSHER_RADIUS_M);
        let reach = m
            .iter()
            .map(|&i| map[i as usize].xy().distance(c))
            .fold(0.0, f64::max);
        if !compact || reach < PUSHER_MIN_LENGTH_M {
            out.push(m);
            continue;
        }
        let (person, rest): (Vec<u32>, Vec<u32>) = m
            .into_iter()
            .partition(|&i| map[i as usize].xy().distance(c) <= PUSHER_RADIUS_M);
        out.push(person);
        if !rest.is_empty() {
            out.push(rest);
        }
    }
    out
}

/// Two people walking abreast often share one cluster: too wide for one
/// body. A cluster whose upper-body returns (at least
/// [`LocalConfig::upper_body_min_z_m`], and above any bed) fall, along their
/// principal axis,
/// into two groups whose means lie at least
/// [`LocalConfig::abreast_min_separation_m`] apart, each with a quarter of those returns or more, is split at the
/// middle between the means (all its returns, by their position along that
/// axis). One body's upper returns span about its shoulders (≤ 0.5 m), so
/// the best split of one body leaves its halves' means about 0.25 m apart.
fn split_abreast(map: &[Vec3], members: Vec<Vec<u32>>, cfg: &LocalConfig) -> Vec<Vec<u32>> {
    if cfg.abreast_min_separation_m <= 0.0 {
        return members;
    }
    let mut out = Vec::with_capacity(members.len());
    for m in members {
        let upper: Vec<Vec2> = m
            .iter()
            .map(|&i| map[i as usize])
            .filter(|p| p.z >= cfg.upper_body_min_z_m && p.z > cfg.large.max_height_m)
            .map(|p| p.xy())
            .collect();
        match abreast_split(&upper, cfg.abreast_min_separation_m) {
            Some((c, axis, at)) => {
                let (a, b): (Vec<u32>, Vec<u32>) = m
                    .into_iter()
                    .partition(|&i| (map[i as usize].xy() - c).dot(axis) < at);
                out.push(a);
                out.push(b);
            }
            None => out.push(m),
        }
    }
    out
}

/// Where to split `upper` (a cluster's upper-body returns) into two bodies:
/// (their mean, the principal axis, the cut along it from the mean), or
/// `None` when they are one body. The optimal two-means cut of the sorted
/// projections (prefix sums: O(n log n)).
fn abreast_split(upper: &[Vec2], min_separation_m: f64) -> Option<(Vec2, Vec2, f64)> {
    let n = upper.len();
    if n < 8 || min_separation_m <= 0.0 {
        return None;
    }
    let c = upper.iter().fold(Vec2::default(), |a, &p| a + p) * (1.0 / n as f64);
    let axis = Vec2::from_angle(principal_yaw(upper.iter().copied(), c));
    let mut t: Vec<f64> = upper.iter().map(|p| (*p - c).dot(axis)).collect();
    t.sort_by(f64::total_cmp);
    if t[n - 1] - t[0] < min_separation_m {
        return None;
    }
    let (total, total2) = t.iter().fold((0.0, 0.0), |(a, b), x| (a + x, b + x * x));
    let (mut sum, mut sum2) = (0.0, 0.0);
    let mut best: Option<(f64, usize)> = None;
    for k in 1..n {
        sum += t[k - 1];
        sum2 += t[k - 1] * t[k - 1];
        let (l, r) = (k as f64, (n - k) as f64);
        let sse = (sum2 - sum * sum / l) + ((total2 - sum2) - (total - sum).powi(2) / r);
        if best.is_none_or(|(b, _)| sse < b) {
            best = Some((sse, k));
        }
    }
    let (_, k) = best?;
    let (ml, mr) = (
        t[..k].iter().sum::<f64>() / k as f64,
        t[k..].iter().sum::<f64>() / (n - k) as f64,
    );
    let quarter = n.div_ceil(4);
    (mr - ml >= min_separation_m && k >= quarter && n - k >= quarter).then_some((
        c,
        axis,
        (ml + mr) / 2.0,
    ))
}

/// A standing person's returns lie within this of their upper body's centre.
pub const PUSHER_RADIUS_M: f64 = 0.4;
/// A cluster reaching this far from a compact upper body holds something
/// else beside the person (a bed they push).
pub const PUSHER_MIN_LENGTH_M: f64 = 1.0;

/// Merges clusters whose footprint centres lie within `radius_m` of each
/// other (union–find over cluster pairs).
fn merge_stacked(map: &[Vec3], members: Vec<Vec<u32>>, radius_m: f64) -> Vec<Vec<u32>> {
    if radius_m <= 0.0 || members.len() < 2 {
        return members;
    }
    let centres: Vec<Vec2> = members
        .iter()
        .map(|m| {
            let s = m
                .iter()
                .fold(Vec2::default(), |acc, &i| acc + map[i as usize].xy());
            s * (1.0 / m.len().max(1) as f64)
        })
        .collect();
    let mut parent: Vec<usize> = (0..members.len()).collect();
    fn root(p: &mut [usize], mut i: usize) -> usize {
        while p[i] != i {
            p[i] = p[p[i]];
            i = p[i];
        }
        i
    }
    for a in 0..members.len() {
        for b in a + 1..members.len() {
            if centres[a].distance(centres[b]) < radius_m {
                let (ra, rb) = (root(&mut parent, a), root(&mut parent, b));
                parent[ra.max(rb)] = ra.min(rb);
            }
        }
    }
    let mut out: Vec<Vec<u32>> = vec![Vec::new(); members.len()];
    for (i, m) in members.into_iter().enumerate() {
        let r = root(&mut parent, i);
        out[r].extend(m);
    }
    out.retain(|m| !m.is_empty());
    out
}

impl Candidate {
    /// The tracker's measurement: a bed if bed-shaped, a person otherwise
    /// (until camera fusion names it).
    #[must_use]
    pub fn measurement(&self, large: &LargeObjectModel) -> crate::tracking::Measurement {
        use crate::tracking::TrackClass;
        crate::tracking::Measurement {
            position: self.position,
            class: if is_bed_like(self, large) {
                TrackClass::Bed
            } else {
                TrackClass::Person
            },
            length_m: self.length_m,
            width_m: self.width_m,
            height_m: self.z_max_m,
            returns: self.support,
        }
    }
}

fn is_bed_like(c: &Candidate, large: &LargeObjectModel) -> bool {
    bed_shape(c.length_m, c.width_m, c.z_max_m, large)
}

/// Low and long, or low and board-thin (a head- or footboard seen end-on).
fn bed_shape(length_m: f64, width_m: f64, z_max_m: f64, large: &LargeObjectModel) -> bool {
    z_max_m <= large.max_height_m
        && (length_m >= large.min_length_m
            || (length_m >= large.board_min_length_m && width_m <= large.board_max_thickness_m))
}

/// Low pieces side by side are one low object: an end board that a pusher,
/// a patient's feet or a railing cut into stretches, or the two corners of a
/// far bed's end. Candidates no taller than a bed whose centroids lie within
/// a bed's width ([`LargeObjectModel::width_m`]) of each other join
/// (union–find), and the union is summarised again, so a board split in
/// three becomes one board-thin, bed-like candidate. Nobody stands that low.
fn join_low_pieces(
    cands: Vec<Candidate>,
    map: &[Vec3],
    sensor: Vec3,
    cfg: &LocalConfig,
) -> Vec<Candidate> {
    let low: Vec<usize> = (0..cands.len())
        .filter(|&i| cands[i].z_max_m <= cfg.large.max_height_m)
        .collect();
    if low.len() < 2 {
        return cands;
    }
    let mut parent: Vec<usize> = (0..cands.len()).collect();
    fn root(p: &mut [usize], mut i: usize) -> usize {
        while p[i] != i {
            p[i] = p[p[i]];
            i = p[i];
        }
        i
    }
    for (a, &i) in low.iter().enumerate() {
        for &j in &low[a + 1..] {
            if cands[i].centroid.distance(cands[j].centroid) <= cfg.large.width_m {
                let (ri, rj) = (root(&mut parent, i), root(&mut parent, j));
                if ri != rj {
                    parent[ri.max(rj)] = ri.min(rj);
                }
            }
        }
    }
    let mut groups: std::collections::BTreeMap<usize, Vec<usize>> =
        std::collections::BTreeMap::new();
    for i in 0..cands.len() {
        let r = root(&mut parent, i);
        groups.entry(r).or_default().push(i);
    }
    let mut cands: Vec<Option<Candidate>> = cands.into_iter().map(Some).collect();
    let mut out = Vec::with_capacity(cands.len());
    for (_, members) in groups {
        if let [only] = members[..] {
            out.extend(cands[only].take());
            continue;
        }
        let points: Vec<u32> = members
            .iter()
            .filter_map(|&i| cands[i].take())
            .flat_map(|c| c.point_indices)
            .collect();
        out.extend(summarise(map, points, sensor, cfg));
    }
    out
}

/// Merges low pieces into a bed when the bed and the pieces together still
/// fit in one bed's footprint ([`LargeObjectModel::length_m`] ×
/// [`LargeObjectModel::width_m`], each grown by
/// [`LargeObjectModel::absorb_margin_m`], either way round), measured along
/// the bed piece's principal axis. A bed's side is often seen in two or three
/// stretches (head- and footboard, castors, a railing's gaps); which stretch
/// has more returns says nothing about which is the bed, so any low piece
/// may join, the largest bed-like candidates first.
fn absorb_bed_pieces(
    mut cands: Vec<Candidate>,
    map: &[Vec3],
    sensor: Vec3,
    cfg: &LocalConfig,
) -> Vec<Candidate> {
    let large = &cfg.large;
    let mut order: Vec<usize> = (0..cands.len()).collect();
    order.sort_by_key(|&i| std::cmp::Reverse(cands[i].points));
    let mut absorbed = vec![false; cands.len()];
    let (long, short) = (
        large.length_m + large.absorb_margin_m,
        large.width_m + large.absorb_margin_m,
    );
    let fits = |e: &[f64; 4]| {
        let (a, b) = (e[1] - e[0], e[3] - e[2]);
        (a <= long && b <= short) || (a <= short && b <= long)
    };
    let mut done = vec![false; cands.len()];
    for &big in &order {
        if absorbed[big] || !is_bed_like(&cands[big], large) {
            continue;
        }
        done[big] = true;
        let b = &cands[big];
        // the bed's own axes (a bed seen at a corner is L-shaped, and the
        // principal axis of an L runs diagonally)
        let pts: Vec<Vec2> = b
            .point_indices
            .iter()
            .map(|&i| map[i as usize].xy() - b.centroid)
            .collect();
        let theta = l_shape_axis(&pts);
        let (axis, across) = (Vec2::from_angle(theta), Vec2::from_angle(theta).perp());
        let extents = |pts: &[u32], e: [f64; 4]| {
            grow_extents(e, pts.iter().map(|&i| map[i as usize].xy()), axis, across)
        };
        let mut e = extents(&b.point_indices, NO_EXTENTS);
        let centroid = b.centroid;
        // nearest pieces first, so a far piece cannot block a near one
        let mut near: Vec<usize> = (0..cands.len())
            .filter(|&i| {
                !done[i]
                    && !absorbed[i]
                    && cands[i].z_max_m <= large.max_height_m
                    && cands[i].centroid.distance(centroid) <= long
            })
            .collect();
        near.sort_by(|&i, &j| {
            cands[i]
                .centroid
                .distance(centroid)
                .total_cmp(&cands[j].centroid.distance(centroid))
        });
        let mut merged = b.point_indices.clone();
        for i in near {
            let grown = extents(&cands[i].point_indices, e);
            if fits(&grown) {
                e = grown;
                absorbed[i] = true;
                merged.extend_from_slice(&cands[i].point_indices);
            }
        }
        if merged.len() != cands[big].points
            && let Some(m) = summarise(map, merged, sensor, cfg)
        {
            cands[big] = m;
        }
    }
    cands
        .into_iter()
        .zip(absorbed)
        .filter_map(|(c, a)| (!a).then_some(c))
        .collect()
}

/// The axes of a rectangle's footprint `points` hug, by the closeness
/// criterion of Zhang et al. (2017): the angle in [0, π/2) of one axis.
fn l_shape_axis(points: &[Vec2]) -> f64 {
    let closeness = |theta: f64| {
        let (u, v, e) = footprint_extents(points.iter().copied(), theta);
        points
            .iter()
            .map(|p| {
                let (a, b) = (p.dot(u), p.dot(v));
                let d = (a - e[0]).min(e[1] - a).min(b - e[2]).min(e[3] - b);
                1.0 / d.max(0.02)
            })
            .sum::<f64>()
    };
    (0..45)
        .map(|k| f64::from(k) * std::f64::consts::FRAC_PI_2 / 45.0)
        .max_by(|x, y| closeness(*x).total_cmp(&closeness(*y)))
        .unwrap_or(0.0)
}

/// The axes at `theta` and the extents of `points` along them (min, max
/// along the first, min, max along the second).
fn footprint_extents(points: impl IntoIterator<Item = Vec2>, theta: f64) -> (Vec2, Vec2, [f64; 4]) {
    let (u, v) = (Vec2::from_angle(theta), Vec2::from_angle(theta).perp());
    (u, v, grow_extents(NO_EXTENTS, points, u, v))
}

/// Extents (min, max along `u`, min, max along `v`) of nothing.
const NO_EXTENTS: [f64; 4] = [
    f64::INFINITY,
    f64::NEG_INFINITY,
    f64::INFINITY,
    f64::NEG_INFINITY,
];

/// `e` grown to cover `points` along the axes `u` and `v`.
fn grow_extents(
    mut e: [f64; 4],
    points: impl IntoIterator<Item = Vec2>,
    u: Vec2,
    v: Vec2,
) -> [f64; 4] {
    for p in points {
        let (a, b) = (p.dot(u), p.dot(v));
        e = [e[0].min(a), e[1].max(a), e[2].min(b), e[3].max(b)];
    }
    e
}

/// The principal axis of `points` about their `mean`, as a yaw.
fn principal_yaw(points: impl IntoIterator<Item = Vec2>, mean: Vec2) -> f64 {
    let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
    for p in points {
        let d = p - mean;
        sxx += d.x * d.x;
        sxy += d.x * d.y;
        syy += d.y * d.y;
    }
    0.5 * (2.0 * sxy).atan2(sxx - syy)
}

/// Centre of a bed of known size from its visible returns (relative to their
/// mean), seen from `sensor` (relative too).
///
/// The orientation comes from L-shape fitting (the closeness criterion of
/// Zhang et al., 2017: the rectangle whose edges the returns hug); a visible
/// extent of more than the bed's width plus 0.2 m is its length, otherwise an
/// end is seen. Along each axis the full size is laid out from the edge that
/// faces the sensor. A side seen shorter than the bed's length has an end
/// hidden, and the near one may be the hidden one (a person in front of it)
/// while the far end's taller headboard shows over the bed; so, with
/// [`LargeObjectModel::partial_side_evidence`], the length is laid out from
/// the one visible end seen whole (returns across half the bed's width or
/// more within [`END_FACE_BAND_M`] of it), and where neither or both are,
/// from the other edge (or centred on the visible part) when that leaves at
/// least [`LargeObjectModel::seen_through_min_returns`] fewer returns seen
/// through its hidden part than the facing-edge placement does
/// (`seen_through` counts those through a rectangle of the plan:
/// [`Sight::seen_through`]).
fn fit_bed(
    points: &[Vec2],
    sensor: Vec2,
    large: &LargeObjectModel,
    seen_through: impl Fn(&Rect) -> usize,
) -> Vec2 {
    let best = l_shape_axis(points);
    let (u, v, e) = footprint_extents(points.iter().copied(), best);
    let (ext_u, ext_v) = (e[1] - e[0], e[3] - e[2]);
    let long_is_length = ext_u.max(ext_v) > large.width_m + 0.2;
    let (dim_u, dim_v) = if (ext_u >= ext_v) == long_is_length {
        (large.length_m, large.width_m)
    } else {
        (large.width_m, large.length_m)
    };
    let place = |lo: f64, hi: f64, s: f64, dim: f64| {
        if hi - lo >= dim - 0.1 || (lo..=hi).contains(&s) {
            (lo + hi) / 2.0
        } else if s < lo {
            lo + dim / 2.0
        } else {
            hi - dim / 2.0
        }
    };
    let mut at = [
        place(e[0], e[1], sensor.dot(u), dim_u),
        place(e[2], e[3], sensor.dot(v), dim_v),
    ];
    let axes = [(u, e[0], e[1], dim_u), (v, e[2], e[3], dim_v)];
    // a side seen in part: its length is the longer visible extent
    let k = if ext_u >= ext_v { 0 } else { 1 };
    let (_, lo, hi, dim) = axes[k];
    if long_is_length && large.partial_side_evidence && hi - lo < dim - 0.1 {
        // the parts of the bed placed at `c` along axis k that nothing saw,
        // shrunk by a margin so rays past the visible edges do not count
        let hidden = |c: f64| -> usize {
            let (a, b) = (c - dim / 2.0, c + dim / 2.0);
            let (other, olo, ohi) = {
                let (w, _, _, odim) = axes[1 - k];
                (w, at[1 - k] - odim / 2.0, at[1 - k] + odim / 2.0)
            };
            [(a, lo.min(b)), (hi.max(a), b)]
                .into_iter()
                .map(|(p0, p1)| (p0 + HIDDEN_MARGIN_M, p1 - HIDDEN_MARGIN_M))
                .filter(|(p0, p1)| p1 > p0)
                .map(|(p0, p1)| {
                    let axis = axes[k].0;
                    seen_through(&Rect {
                        centre: axis * ((p0 + p1) / 2.0) + other * ((olo + ohi) / 2.0),
                        axis,
                        half_m: [(p1 - p0) / 2.0, (ohi - olo) / 2.0 - HIDDEN_MARGIN_M],
                    })
                })
                .sum()
        };
        // an end seen whole (returns across the bed's width at that end,
        // such as a headboard seen over the bed from the far side) is where
        // the bed ends, whichever way the sensor looks
        let face = |end: f64| {
            let (w, _, _, _) = axes[1 - k];
            let across = points
                .iter()
                .filter(|p| (p.dot(axes[k].0) - end).abs() <= END_FACE_BAND_M)
                .map(|p| p.dot(w));
            let (a, b) = across.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
                (a.min(x), b.max(x))
            });
            b - a >= large.width_m / 2.0
        };
        match (face(lo), face(hi)) {
            (true, false) => at[k] = lo + dim / 2.0,
            (false, true) => at[k] = hi - dim / 2.0,
            _ => {
                let first = hidden(at[k]);
                if first >= large.seen_through_min_returns {
                    let best = [lo + dim / 2.0, hi - dim / 2.0, (lo + hi) / 2.0]
                        .into_iter()
                        .filter(|c| (c - at[k]).abs() > 0.05)
                        .map(|c| (hidden(c), c))
                        .min_by(|x, y| {
                            let shift = |c: f64| (c - at[k]).abs();
                            x.0.cmp(&y.0).then(shift(x.1).total_cmp(&shift(y.1)))
                        });
                    if let Some((n, c)) = best
                        && n + large.seen_through_min_returns <= first
                    {
                        at[k] = c;
                    }
                }
            }
        }
    }
    u * at[0] + v * at[1]
}

/// Returns within this of a bed's visible end (along its length) belong to
/// that end's face.
const END_FACE_BAND_M: f64 = 0.15;

/// How far inside a bed's hidden part a ray must pass to count as crossing
/// it (the visible edges are a return spacing or so off the true ones).
const HIDDEN_MARGIN_M: f64 = 0.1;

/// A rectangle in plan: its centre, its first axis (a unit vector) and its
/// half extents along that axis and across it.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Rect {
    centre: Vec2,
    axis: Vec2,
    half_m: [f64; 2],
}

/// A frame's returns as seen from its sensor, for the free space they show
/// around one bed candidate: its own returns (`own`, sorted indices into
/// `map`) left out, rectangles given relative to `origin` (its mean), rays
/// counted where they cross them between the heights `deck_z_m`.
struct Sight<'a> {
    map: &'a [Vec3],
    sensor: Vec3,
    origin: Vec2,
    own: &'a [u32],
    deck_z_m: [f64; 2],
}

/// A return counts as beyond a rectangle when it lies at least this much
/// farther along its ray than the ray's exit (range noise and the visible
/// edges' spread).
const SEEN_BEYOND_M: f64 = 0.15;

impl Sight<'_> {
    /// The returns, other than the candidate's own, whose rays cross `rect`
    /// between the deck heights and end at least [`SEEN_BEYOND_M`] beyond it:
    /// the space the rectangle covers is seen empty there.
    fn seen_through(&self, rect: &Rect) -> usize {
        let (u, v) = (rect.axis, rect.axis.perp());
        let s = self.sensor.xy() - (rect.centre + self.origin);
        let (su, sv) = (s.dot(u), s.dot(v));
        if su.abs() <= rect.half_m[0] && sv.abs() <= rect.half_m[1] {
            // the sensor stands in it: nothing is seen through it
            return 0;
        }
        // the wedge of directions from the sensor that meet the rectangle,
        // between its corners' extreme bearings (under a half turn, as the
        // sensor is outside), to pass over every other return cheaply
        let towards = -s;
        let bearing = |c: Vec2| towards.cross(c).atan2(towards.dot(c));
        let corners = [(1.0, 1.0), (1.0, -1.0), (-1.0, 1.0), (-1.0, -1.0)]
            .map(|(a, b)| towards + u * (a * rect.half_m[0]) + v * (b * rect.half_m[1]));
        let by_bearing = |x: &Vec2, y: &Vec2| bearing(*x).total_cmp(&bearing(*y));
        let (Some(&first), Some(&last)) = (
            corners.iter().min_by(|x, y| by_bearing(x, y)),
            corners.iter().max_by(|x, y| by_bearing(x, y)),
        ) else {
            return 0;
        };
        let mut n = 0;
        for (i, p) in self.map.iter().enumerate() {
            let d = p.xy() - self.sensor.xy();
            if first.cross(d) < 0.0 || d.cross(last) < 0.0 {
                continue;
            }
            let r = d.norm();
            if r <= SEEN_BEYOND_M || self.own.binary_search(&(i as u32)).is_ok() {
                continue;
            }
            // the ray s + t·d/r, t in metres along the plan, against the slabs
            let (du, dv) = (d.dot(u) / r, d.dot(v) / r);
            let (mut t0, mut t1) = (0.0_f64, f64::INFINITY);
            for (o, dir, h) in [(su, du, rect.half_m[0]), (sv, dv, rect.half_m[1])] {
                if dir.abs() < 1e-12 {
                    if o.abs() > h {
                        t1 = f64::NEG_INFINITY;
                    }
                    continue;
                }
                let (a, b) = ((-h - o) / dir, (h - o) / dir);
                t0 = t0.max(a.min(b));
                t1 = t1.min(a.max(b));
            }
            if t0 >= t1 || r < t1 + SEEN_BEYOND_M {
                continue;
            }
            let z = |t: f64| self.sensor.z + (p.z - self.sensor.z) * t / r;
            let (za, zb) = (z(t0), z(t1));
            if za.max(zb) >= self.deck_z_m[0] && za.min(zb) <= self.deck_z_m[1] {
                n += 1;
            }
        }
        n
    }
}

fn summarise(
    map: &[Vec3],
    members: Vec<u32>,
    sensor: Vec3,
    cfg: &LocalConfig,
) -> Option<Candidate> {
    if members.is_empty() {
        return None;
    }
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
    let xy = || members.iter().map(|&i| map[i as usize].xy());
    let yaw = principal_yaw(xy(), c);
    let (_, _, [a0, a1, b0, b1]) = footprint_extents(xy().map(|p| p - c), yaw);
    if !c.is_finite() {
        return None;
    }
    let (length, width) = (a1 - a0, b1 - b0);
    let large = &cfg.large;
    let position = if bed_shape(length, width, z1, large) {
        let pts: Vec<Vec2> = members.iter().map(|&i| map[i as usize].xy() - c).collect();
        let mut own = members.clone();
        own.sort_unstable();
        let sight = Sight {
            map,
            sensor,
            origin: c,
            own: &own,
            deck_z_m: [large.deck_min_z_m, large.deck_max_z_m],
        };
        c + fit_bed(&pts, sensor.xy() - c, large, |r| sight.seen_through(r))
    } else {
        // An upright body: its upper part (above anything a bed or a leg
        // swing contributes) marks where it stands.
        let upper: Vec<Vec2> = members
            .iter()
            .map(|&i| map[i as usize])
            .filter(|p| p.z >= cfg.upper_body_min_z_m)
            .map(|p| p.xy())
            .collect();
        let base = if upper.len() >= 3 {
            upper.iter().fold(Vec2::default(), |a, &p| a + p) * (1.0 / upper.len() as f64)
        } else {
            c
        };
        base + (base - sensor.xy()).normalized() * cfg.surface_to_center_m
    };
    Some(Candidate {
        position,
        centroid: c,
        z_min_m: z0,
        z_max_m: z1,
        yaw_rad: yaw,
        length_m: length,
        width_m: width,
        points: members.len(),
        support: members.len(),
        point_indices: members,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_candidates_support_counts_the_roi_returns_near_it_that_the_clustering_dropped() {
        let cfg = LocalConfig::default();
        let sensor = Vec3::new(0.0, 0.0, 2.5);
        // a person's upper body seen from the sensor: 8 returns in the cluster
        let mut map: Vec<Vec3> = (0..8)
            .map(|i| Vec3::new(5.0, -0.14 + 0.04 * f64::from(i), 1.0 + 0.08 * f64::from(i)))
            .collect();
        // their legs, 4 returns the clustering left as noise
        map.extend((0..4).map(|i| Vec3::new(5.05, -0.1 + 0.07 * f64::from(i), 0.3)));
        // someone 1 m behind, and a return near the person outside the ROI
        map.push(Vec3::new(6.0, 0.0, 1.2));
        map.push(Vec3::new(5.0, 0.0, 0.5));
        let kept: Vec<u32> = (0..13).collect();
        let person = summarise(&map, (0..8).collect(), sensor, &cfg).unwrap();
        assert_eq!((person.points, person.support), (8, 8));
        let mut c = [person.clone()];
        count_support(&mut c, &map, &kept, cfg.support_radius_m);
        assert_eq!(c[0].support, 12, "its own 8 and the 4 dropped leg returns");
        assert_eq!(c[0].measurement(&cfg.large).returns, 12);
        let mut own = [person];
        count_support(&mut own, &map, &kept, 0.0);
        assert_eq!(own[0].support, 8, "radius 0: its own returns");
        // a bed's side is longer than the radius: it keeps its own returns
        let side: Vec<Vec3> = (0..20)
            .map(|i| Vec3::new(8.0 + 0.1 * f64::from(i), 2.0, 0.6))
            .collect();
        let bed = summarise(&side, (0..20).collect(), sensor, &cfg).unwrap();
        let mut b = [bed];
        count_support(
            &mut b,
            &side,
            &(0..20).collect::<Vec<u32>>(),
            cfg.support_radius_m,
        );
        assert_eq!(b[0].support, 20);
    }

    #[test]
    fn a_bad_local_setting_is_named() {
        assert_eq!(LocalConfig::default().validate(), Ok(()));
        let d = LocalConfig::default();
        let bad = |c: LocalConfig| c.validate().unwrap_err();
        assert!(
            bad(LocalConfig {
                cluster: ClusterMethod::Dbscan(crate::cluster::DbscanParams {
                    eps_m: f64::NAN,
                    min_pts: 4
                }),
                ..d
            })
            .starts_with("cluster.eps_m")
        );
        assert!(
            bad(LocalConfig {
                cluster: ClusterMethod::ScanPattern(ScanPatternParams {
                    n_min: 0.0,
                    ..ScanPatternParams::default()
                }),
                ..d
            })
            .starts_with("cluster.n_min")
        );
        // every bad key at once
        let both = bad(LocalConfig {
            cluster: ClusterMethod::ScanPattern(ScanPatternParams {
                n_min: 0.0,
                ..ScanPatternParams::default()
            }),
            stack_merge_m: -1.0,
            ..d
        });
        assert!(
            both.starts_with("cluster.n_min") && both.contains("; stack_merge_m must be"),
            "{both}"
        );
        let mut filter = d.filter;
        filter.max_footprint_m = f64::INFINITY;
        assert!(bad(LocalConfig { filter, ..d }).starts_with("filter.max_footprint_m"));
        let mut large = d.large;
        large.length_m = 0.5;
        assert!(bad(LocalConfig { large, ..d }).contains("large.width_m"));
        let mut large = d.large;
        large.deck_max_z_m = large.deck_min_z_m;
        large.seen_through_min_returns = 0;
        let deck = bad(LocalConfig { large, ..d });
        assert!(
            deck.starts_with("large.deck_max_z_m must be")
                && deck.contains("; large.seen_through_min_returns must be at least 1"),
            "{deck}"
        );
        assert!(
            bad(LocalConfig {
                stack_merge_m: -0.1,
                ..d
            })
            .starts_with("stack_merge_m")
        );
        assert!(
            bad(LocalConfig {
                support_radius_m: f64::NAN,
                ..d
            })
            .starts_with("support_radius_m")
        );
    }

    /// Returns on the faces of a 2.1 × 1.0 bed centred at `c` with heading
    /// `yaw` that a sensor at `s` sees (the faces turned towards it).
    fn bed_returns(c: Vec2, yaw: f64, s: Vec2) -> Vec<Vec2> {
        let f = Vec2::from_angle(yaw);
        let l = f.perp();
        let corners = [
            c + f * 1.05 + l * 0.5,
            c - f * 1.05 + l * 0.5,
            c - f * 1.05 - l * 0.5,
            c + f * 1.05 - l * 0.5,
        ];
        let mut out = Vec::new();
        for k in 0..4 {
            let (a, b) = (corners[k], corners[(k + 1) % 4]);
            let mid = (a + b) * 0.5;
            let outward = (mid - c).normalized();
            if outward.dot(s - mid) > 0.0 {
                for i in 0..=20 {
                    out.push(a + (b - a) * (f64::from(i) / 20.0));
                }
            }
        }
        out
    }

    fn check(c: Vec2, yaw: f64, s: Vec2) {
        let pts = bed_returns(c, yaw, s);
        let mean = pts.iter().fold(Vec2::default(), |a, &p| a + p) * (1.0 / pts.len() as f64);
        let rel: Vec<Vec2> = pts.iter().map(|&p| p - mean).collect();
        let got = mean + fit_bed(&rel, s - mean, &LargeObjectModel::default(), |_| 0);
        assert!(
            got.distance(c) < 0.1,
            "bed at {c:?} yaw {yaw} seen from {s:?}: estimated {got:?}"
        );
    }

    /// A bed 2.1 × 1.0 centred at (5, 3) along x, seen from a sensor 2.5 m up
    /// at the origin: the near side (y = 2.5) from x = 4.65 to its far end at
    /// 6.05, its near 0.7 m hidden. Returns: the side (indices 0..29), then
    /// whatever `more` adds.
    fn side_in_part(more: impl FnOnce(&mut Vec<Vec3>)) -> (Vec<Vec3>, Vec<u32>) {
        let mut map: Vec<Vec3> = (0..29)
            .map(|i| {
                let z = if i % 2 == 0 { 0.45 } else { 0.55 };
                Vec3::new(4.65 + 0.05 * f64::from(i), 2.5, z)
            })
            .collect();
        more(&mut map);
        (map, (0..29).collect())
    }

    const SIDE_SENSOR: Vec3 = Vec3 {
        x: 0.0,
        y: 0.0,
        z: 2.5,
    };

    fn placed(map: &[Vec3], side: Vec<u32>, evidence: bool) -> Vec2 {
        let mut cfg = LocalConfig::default();
        cfg.large.partial_side_evidence = evidence;
        summarise(map, side, SIDE_SENSOR, &cfg).unwrap().position
    }

    #[test]
    fn a_bed_seen_in_part_is_laid_out_away_from_the_hidden_end_the_floor_beyond_shows() {
        let truth = Vec2::new(5.0, 3.0);
        let (map, side) = side_in_part(|map| {
            let s = SIDE_SENSOR.xy();
            for i in 0..6 {
                for j in 0..5 {
                    // where the facing-edge rule puts the hidden part, past
                    // x = 6.05: rays cross it at 0.5 m and reach the floor
                    let q = Vec2::new(6.15 + 0.1 * f64::from(i), 2.6 + 0.2 * f64::from(j));
                    let floor = s + (q - s) * (2.5 / 2.0);
                    map.push(Vec3::new(floor.x, floor.y, 0.0));
                    // the real hidden part, x 3.95 to 4.65, behind someone
                    // standing 0.6 of the way out
                    let q = Vec2::new(4.05 + 0.1 * f64::from(i), 2.6 + 0.2 * f64::from(j));
                    let body = s + (q - s) * 0.6;
                    map.push(Vec3::new(body.x, body.y, 1.1));
                }
            }
        });
        let got = placed(&map, side.clone(), true);
        assert!(got.distance(truth) < 0.05, "placed at {got:?}");
        // the facing-edge rule alone lays it out from x = 4.65
        let facing = placed(&map, side.clone(), false);
        assert!(
            (facing.x - 5.7).abs() < 0.05 && (facing.y - 3.0).abs() < 0.05,
            "{facing:?}"
        );
        // with no returns past either end nothing says which is hidden
        let (bare, side) = side_in_part(|_| {});
        assert_eq!(
            placed(&bare, side.clone(), true),
            placed(&bare, side, false)
        );
    }

    #[test]
    fn a_bed_seen_in_part_ends_where_an_end_is_seen_whole() {
        // the far end's headboard over the bed, its top at 0.95 m
        let headboard = |x: f64| {
            move |map: &mut Vec<Vec3>| {
                map.extend((0..11).map(|j| Vec3::new(x, 2.5 + 0.1 * f64::from(j), 0.95)));
            }
        };
        let (map, mut side) = side_in_part(headboard(6.03));
        side.extend(29..map.len() as u32);
        let got = placed(&map, side.clone(), true);
        assert!(
            got.distance(Vec2::new(5.0, 3.0)) < 0.05,
            "placed at {got:?}"
        );
        assert!(placed(&map, side, false).x > 5.6);
        // the near end seen whole: the bed runs on from it
        let (map, mut side) = side_in_part(headboard(4.67));
        side.extend(29..map.len() as u32);
        let got = placed(&map, side, true);
        assert!(
            got.distance(Vec2::new(5.7, 3.0)) < 0.05,
            "placed at {got:?}"
        );
    }

    #[test]
    fn a_beds_side_seen_in_two_stretches_is_one_bed_whichever_has_more_returns() {
        // A bed centred at (10, 2) along x, its near side at y = 1.5 seen
        // from below: a long stretch with few returns (bed-like) and, past a
        // gap, a short block near the foot with more (not bed-like alone).
        let cfg = LocalConfig::default();
        let mut map = Vec::new();
        let mut stretch = |x0: f64, x1: f64, dy: f64, z1: f64, n: u32| -> Vec<u32> {
            let start = map.len() as u32;
            for k in 0..n {
                let t = f64::from(k) / f64::from(n - 1);
                let y = 1.5 + dy * f64::from(k % 3) / 2.0;
                map.push(Vec3::new(
                    x0 + (x1 - x0) * t,
                    y,
                    0.3 + (z1 - 0.3) * f64::from(k % 5) / 4.0,
                ));
            }
            (start..map.len() as u32).collect()
        };
        let long = stretch(8.95, 10.05, 0.0, 0.75, 20);
        let block = stretch(10.75, 11.05, 0.1, 1.0, 42);
        let sensor = Vec3::new(10.0, -6.0, 2.5);
        let cands: Vec<Candidate> = [long, block]
            .into_iter()
            .filter_map(|m| summarise(&map, m, sensor, &cfg))
            .collect();
        assert!(is_bed_like(&cands[0], &cfg.large) && !is_bed_like(&cands[1], &cfg.large));
        assert!(cands[1].points > cands[0].points);
        let beds = absorb_bed_pieces(cands, &map, sensor, &cfg);
        assert_eq!(beds.len(), 1, "{beds:?}");
        assert_eq!(beds[0].points, 62);
        let c = beds[0].position;
        assert!(c.distance(Vec2::new(10.0, 2.0)) < 0.15, "centre {c:?}");
    }

    #[test]
    fn a_far_beds_deck_edge_on_one_ring_is_a_bed_floor_clutter_and_a_far_persons_slice_are_not() {
        let cfg = LocalConfig::default();
        let sensor = Vec3::new(0.0, 0.0, 2.5);
        // one ring's returns along a line at (20, y0..y1), height z
        let slice = |y0: f64, y1: f64, z: f64| {
            let map: Vec<Vec3> = (0..15)
                .map(|k| {
                    let t = f64::from(k) / 14.0;
                    Vec3::new(20.0, y0 + (y1 - y0) * t, z + 0.01 * f64::from(k % 2))
                })
                .collect();
            let c = summarise(&map, (0..15).collect(), sensor, &cfg).unwrap();
            (
                cfg.filter.keeps(&c, &cfg.large),
                c.measurement(&cfg.large).class,
            )
        };
        use crate::tracking::TrackClass;
        assert_eq!(slice(0.0, 0.9, 0.55), (true, TrackClass::Bed), "deck edge");
        assert!(!slice(0.0, 0.9, 0.1).0, "floor clutter");
        assert!(!slice(0.0, 0.35, 0.55).0, "a far person's legs");
        assert!(!slice(0.0, 0.9, 1.4).0, "higher than any bed");
        // an upright body needs no such exemption
        let mut map = Vec::new();
        let m = body(&mut map, 5.0, 1.0, 1.75);
        let c = summarise(&map, m, sensor, &cfg).unwrap();
        assert!(cfg.filter.keeps(&c, &cfg.large));
    }

    /// Returns of an upright body at `(x, y)`: a column of rings over a
    /// shoulder-wide arc facing -y, up to `top` m.
    fn body(map: &mut Vec<Vec3>, x: f64, y: f64, top: f64) -> Vec<u32> {
        let start = map.len() as u32;
        for ring in 0..12 {
            let z = 0.2 + (top - 0.2) * f64::from(ring) / 11.0;
            for k in 0..5 {
                let a = std::f64::consts::PI * (1.25 + 0.5 * f64::from(k) / 4.0);
                map.push(Vec3::new(x + 0.22 * a.cos(), y + 0.15 * a.sin(), z));
            }
        }
        (start..map.len() as u32).collect()
    }

    #[test]
    fn two_people_abreast_in_one_cluster_are_split_and_one_person_is_not() {
        let cfg = LocalConfig::default();
        let mut map = Vec::new();
        // side by side, 0.65 m centre to centre, seen from below: one cluster
        let mut pair = body(&mut map, 5.0, 1.0, 1.75);
        pair.extend(body(&mut map, 5.65, 1.0, 1.6));
        let one = body(&mut map, 9.0, 1.0, 1.8);
        let out = split_abreast(&map, vec![pair, one], &cfg);
        assert_eq!(out.len(), 3, "the pair is split, the single body is not");
        let centre = |m: &[u32]| {
            m.iter()
                .fold(Vec2::default(), |a, &i| a + map[i as usize].xy())
                * (1.0 / m.len() as f64)
        };
        let mut xs: Vec<f64> = out[..2].iter().map(|m| centre(m).x).collect();
        xs.sort_by(f64::total_cmp);
        assert!(
            (xs[0] - 5.0).abs() < 0.05 && (xs[1] - 5.65).abs() < 0.05,
            "{xs:?}"
        );
        assert_eq!(out[0].len() + out[1].len(), 120);
        // disabled
        let off = LocalConfig {
            abreast_min_separation_m: 0.0,
            ..cfg
        };
        let mut pair = body(&mut map, 5.0, 1.0, 1.75);
        pair.extend(body(&mut map, 5.65, 1.0, 1.6));
        assert_eq!(split_abreast(&map, vec![pair], &off).len(), 1);
    }

    #[test]
    fn a_board_cut_in_three_becomes_one_bed_end_and_the_pusher_stays() {
        let cfg = LocalConfig::default();
        let mut map = Vec::new();
        let mut piece = |x: f64, y0: f64, len: f64, z0: f64, z1: f64| -> Vec<u32> {
            let start = map.len() as u32;
            for k in 0..12 {
                let t = f64::from(k) / 11.0;
                map.push(Vec3::new(x + 0.01 * t, y0 + len * t, z0 + (z1 - z0) * t));
            }
            (start..map.len() as u32).collect()
        };
        // an end board across y in [-0.75, 0], cut into three by occlusion
        let pieces = [
            piece(11.26, -0.75, 0.15, 0.2, 0.8),
            piece(11.26, -0.42, 0.08, 0.2, 0.8),
            piece(11.26, -0.15, 0.15, 0.2, 0.8),
        ];
        let person = piece(10.72, -0.45, 0.2, 0.1, 1.8);
        let sensor = Vec3::new(0.4, -0.6, 2.5);
        let cands: Vec<Candidate> = pieces
            .iter()
            .chain([&person])
            .filter_map(|m| summarise(&map, m.clone(), sensor, &cfg))
            .collect();
        assert!(
            cands[..3].iter().all(|c| !is_bed_like(c, &cfg.large)),
            "each piece alone is not a bed"
        );
        let joined = join_low_pieces(cands, &map, sensor, &cfg);
        assert_eq!(joined.len(), 2);
        let bed = joined.iter().find(|c| c.z_max_m < 1.0).unwrap();
        assert_eq!(bed.points, 36);
        assert!(is_bed_like(bed, &cfg.large), "{bed:?}");
        let p = joined.iter().find(|c| c.z_max_m > 1.5).unwrap();
        assert_eq!(p.points, 12);
    }

    #[test]
    fn a_far_beds_two_end_corners_become_one_bed_end() {
        let cfg = LocalConfig::default();
        // the two corners of a bed's end 0.7 m apart, 14 m away: legs and
        // board ends, each too short and too thick to be a bed on its own
        let mut map = Vec::new();
        let mut corner = |y0: f64| -> Vec<u32> {
            let start = map.len() as u32;
            for k in 0..12 {
                let t = f64::from(k) / 11.0;
                map.push(Vec3::new(13.9 + 0.15 * t, y0 + 0.3 * t, 0.15 + 0.7 * t));
            }
            (start..map.len() as u32).collect()
        };
        let pieces = [corner(-0.95), corner(-0.25)];
        let sensor = Vec3::new(0.4, -0.6, 2.5);
        let cands: Vec<Candidate> = pieces
            .iter()
            .filter_map(|m| summarise(&map, m.clone(), sensor, &cfg))
            .collect();
        assert!(cands.iter().all(|c| !is_bed_like(c, &cfg.large)));
        let joined = join_low_pieces(cands, &map, sensor, &cfg);
        assert_eq!(joined.len(), 1);
        assert!(is_bed_like(&joined[0], &cfg.large), "{:?}", joined[0]);
    }

    #[test]
    fn a_pusher_sharing_the_beds_cluster_is_split_off_but_two_walkers_are_not() {
        fn column(map: &mut Vec<Vec3>, x: f64, y: f64, z1: f64) -> Vec<u32> {
            let start = map.len() as u32;
            for k in 0..10 {
                let a = f64::from(k) * 0.6;
                map.push(Vec3::new(
                    x + 0.15 * a.cos(),
                    y + 0.15 * a.sin(),
                    z1 * f64::from(k) / 9.0,
                ));
            }
            (start..map.len() as u32).collect()
        }
        let large = LargeObjectModel::default();
        let mut map = Vec::new();
        // a bed (low returns over 2.1 m) and its pusher just behind its end
        let mut bed_and_pusher: Vec<u32> = Vec::new();
        for x in [0.0, 0.5, 1.0, 1.5, 2.0] {
            bed_and_pusher.extend(column(&mut map, x, 0.0, 0.9));
        }
        bed_and_pusher.extend(column(&mut map, 2.5, 0.0, 1.8));
        // two people side by side in one cluster; one person alone
        let mut two = column(&mut map, 5.0, 0.0, 1.8);
        two.extend(column(&mut map, 5.0, 0.7, 1.7));
        let one = column(&mut map, 8.0, 0.0, 1.8);

        let out = split_pushers(&map, vec![bed_and_pusher], &large);
        assert_eq!(out.len(), 2, "{out:?}");
        let person = out
            .iter()
            .find(|m| m.iter().any(|&i| map[i as usize].z > 1.5))
            .unwrap();
        assert!(
            person.iter().all(|&i| map[i as usize].x > 1.9),
            "only the pusher's end"
        );
        assert_eq!(split_pushers(&map, vec![two], &large).len(), 1);
        assert_eq!(split_pushers(&map, vec![one], &large).len(), 1);
    }

    #[test]
    fn a_bed_is_placed_from_its_visible_side_end_or_corner() {
        let c = Vec2::new(10.0, 2.0);
        check(c, 0.0, Vec2::new(10.0, -6.0)); // a long side only
        check(c, 0.0, Vec2::new(0.0, 2.0)); // an end only
        check(c, 0.4, Vec2::new(2.0, -5.0)); // side and end (a corner)
        check(c, 2.0, Vec2::new(16.0, 9.0));
    }
}
