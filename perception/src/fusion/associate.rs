//! Which views of different nodes are one object: gating, the floor grid
//! that lists the pairs worth comparing, and the assignment per connected
//! group.

use super::*;

pub(super) fn floor_position(mut p: Cov, min_sd_m: f64) -> Cov {
    let floor = min_sd_m * min_sd_m;
    p[0][0] = p[0][0].max(floor);
    p[1][1] = p[1][1].max(floor);
    p
}

/// A position and its covariance: what gating reads of an estimate.
#[derive(Debug, Clone, Copy)]
pub(super) struct Position {
    pub(super) xy: [f64; 2],
    pub(super) cov: [[f64; 2]; 2],
}

impl Position {
    pub(super) fn of(x: &State, p: &Cov) -> Self {
        Self {
            xy: [x[0], x[1]],
            cov: [[p[0][0], p[0][1]], [p[1][0], p[1][1]]],
        }
    }
}

/// The covariance of the difference of two independent positions, and its
/// determinant.
fn summed_covariance(a: &Position, b: &Position) -> ([[f64; 2]; 2], f64) {
    let (pa, pb) = (&a.cov, &b.cov);
    let s = [
        [pa[0][0] + pb[0][0], pa[0][1] + pb[0][1]],
        [pa[1][0] + pb[1][0], pa[1][1] + pb[1][1]],
    ];
    (s, s[0][0] * s[1][1] - s[0][1] * s[1][0])
}

/// Squared Mahalanobis distance of two positions if inside the gates.
pub(super) fn gated_distance(
    a: &Position,
    b: &Position,
    gate_m: f64,
    cfg: &FusionConfig,
) -> Option<f64> {
    let r = [b.xy[0] - a.xy[0], b.xy[1] - a.xy[1]];
    if r[0] * r[0] + r[1] * r[1] > gate_m * gate_m {
        return None;
    }
    let (s, det) = summed_covariance(a, b);
    if !(det.is_finite() && det > 1e-18) {
        return None;
    }
    let d2 =
        (r[0] * (s[1][1] * r[0] - s[0][1] * r[1]) + r[1] * (s[0][0] * r[1] - s[1][0] * r[0])) / det;
    (d2 <= cfg.gate_chi2).then_some(d2)
}

/// How much vaguer two positions are together than two estimates at the
/// covariance floor (`floor_sd_m` on each axis of each): ln(det S / det S₀)
/// for S the sum of their position covariances, at least 0. Added to the
/// squared Mahalanobis distance, it makes the cost of a pair its negative
/// log-likelihood (up to a constant): a track that has coasted for a second,
/// its covariance grown to a metre or more, sits "close" to everything in
/// Mahalanobis terms ([`FusionConfig::ids_by_likelihood`]).
pub(super) fn vagueness(a: &Position, b: &Position, floor_sd_m: f64) -> f64 {
    let (_, det) = summed_covariance(a, b);
    let floor = 2.0 * floor_sd_m * floor_sd_m;
    let ratio = det / (floor * floor);
    if ratio.is_finite() && ratio > 1.0 {
        ratio.ln()
    } else {
        0.0
    }
}

/// What joining two nodes' views costs on top of their squared Mahalanobis
/// distance, by the global ids their node tracks have been part of for at
/// least [`ESTABLISHED_S`] ([`Item::prior_id`]): views of two different
/// world objects join only well inside the gate (two people walking side by
/// side, each node losing sight of a different one, are not one person
/// halfway between them, while two views of one person, some 0.3 m apart,
/// still are); views of one object keep together a little more readily; a
/// node track without an established id (one a node started on a ghost or on
/// two people at once) is judged by its position alone.
pub(super) fn history_cost(a: Option<u64>, b: Option<u64>) -> f64 {
    match (a, b) {
        (Some(a), Some(b)) if a == b => -SAME_OBJECT_BONUS,
        (Some(_), Some(_)) => OTHER_OBJECT_COST,
        _ => 0.0,
    }
}

/// [`history_cost`] of views of two different world objects: with
/// `gate_chi2` 13.8 they join only within a squared Mahalanobis distance of
/// 3.8 (BENCHMARKS, Table III, "Association memory").
pub(super) const OTHER_OBJECT_COST: f64 = 10.0;
/// [`history_cost`] of views of one world object (a bonus).
const SAME_OBJECT_BONUS: f64 = 2.0;
/// How long a node track must have been part of one global id, without a
/// break, before [`history_cost`] trusts that id, seconds: a track a node
/// started on a ghost or a merged blob is judged by its position.
pub(super) const ESTABLISHED_S: f64 = 1.0;

/// How much a unanimous vote of a group's node tracks for a track's id
/// lowers that pair's cost (a squared Mahalanobis distance, gated at
/// `gate_chi2`).
pub(super) const VOTE_BONUS: f64 = 6.0;

/// Most cells per item the [`FloorGrid`] allocates; past it cells grow
/// (exact still, only more candidates).
const GRID_CELLS_PER_ITEM: usize = 4;

/// Point (item, track) indices binned by floor cell (a counting sort into a dense grid).
pub(super) struct FloorGrid {
    x0_m: f64,
    y0_m: f64,
    per_cell: f64,
    nx: usize,
    ny: usize,
    /// Items of cell c are `items[start[c]..start[c + 1]]`.
    start: Vec<u32>,
    items: Vec<u32>,
}

impl FloorGrid {
    pub(super) fn new(points: &[(f64, f64)], min_cell_m: f64) -> Self {
        let (mut x0, mut y0, mut x1, mut y1) = (0.0_f64, 0.0_f64, 0.0_f64, 0.0_f64);
        for (k, &(x, y)) in points.iter().enumerate() {
            if k == 0 {
                (x0, y0, x1, y1) = (x, y, x, y);
            }
            (x0, y0, x1, y1) = (x0.min(x), y0.min(y), x1.max(x), y1.max(y));
        }
        let cells = |c: f64, span: f64| ((span / c) as usize).saturating_add(1);
        let budget = points.len() * GRID_CELLS_PER_ITEM + 64;
        let mut cell_m = min_cell_m.max(1e-3);
        while cells(cell_m, x1 - x0).saturating_mul(cells(cell_m, y1 - y0)) > budget {
            cell_m *= 2.0;
        }
        let (nx, ny) = (cells(cell_m, x1 - x0), cells(cell_m, y1 - y0));
        let mut grid = Self {
            x0_m: x0,
            y0_m: y0,
            per_cell: 1.0 / cell_m,
            nx,
            ny,
            start: vec![0; nx * ny + 1],
            items: vec![0; points.len()],
        };
        let cell_of: Vec<usize> = points
            .iter()
            .map(|&(x, y)| {
                let (cx, cy) = grid.cell(x, y);
                cy * nx + cx
            })
            .collect();
        for &c in &cell_of {
            grid.start[c + 1] += 1;
        }
        for c in 0..nx * ny {
            grid.start[c + 1] += grid.start[c];
        }
        let mut fill = grid.start.clone();
        for (i, &c) in cell_of.iter().enumerate() {
            grid.items[fill[c] as usize] = i as u32;
            fill[c] += 1;
        }
        grid
    }

    fn cell(&self, x: f64, y: f64) -> (usize, usize) {
        // `as` saturates: NaN and negatives give 0
        (
            (((x - self.x0_m) * self.per_cell) as usize).min(self.nx - 1),
            (((y - self.y0_m) * self.per_cell) as usize).min(self.ny - 1),
        )
    }

    /// Every item in the 3×3 cells around (x, y).
    pub(super) fn for_each_near(&self, x: f64, y: f64, mut f: impl FnMut(usize)) {
        let (cx, cy) = self.cell(x, y);
        for gy in cy.saturating_sub(1)..=(cy + 1).min(self.ny - 1) {
            let row = gy * self.nx;
            let (lo, hi) = (cx.saturating_sub(1), (cx + 1).min(self.nx - 1));
            let (from, to) = (
                self.start[row + lo] as usize,
                self.start[row + hi + 1] as usize,
            );
            for &j in &self.items[from..to] {
                f(j as usize);
            }
        }
    }
}

/// Marks in `duplicate` (one flag per object) each object of one node's list
/// whose centre lies within `min_separation_m` of a kept object of a
/// compatible class ([`FusionConfig::min_separation_m`]), the objects taken
/// in order of `since` (smaller first: known longer), then of existence
/// probability (higher first), then of local id; returns how many. A sweep
/// along x finds the close pairs; a list without one (nearly all) costs a
/// sort of its objects.
pub(super) fn mark_duplicates(
    objects: &[NodeObject],
    min_separation_m: f64,
    since: impl Fn(&NodeObject) -> i64,
    by_x: &mut Vec<(f64, usize)>,
    duplicate: &mut Vec<bool>,
) -> usize {
    duplicate.clear();
    duplicate.resize(objects.len(), false);
    if min_separation_m.is_nan() || min_separation_m <= 0.0 || objects.len() < 2 {
        return 0;
    }
    let r2 = min_separation_m * min_separation_m;
    let close = |a: &NodeObject, b: &NodeObject| {
        compatible(a.class, b.class)
            && (a.state[0] - b.state[0]).powi(2) + (a.state[1] - b.state[1]).powi(2) < r2
    };
    by_x.clear();
    by_x.extend(objects.iter().enumerate().map(|(i, o)| (o.state[0], i)));
    by_x.sort_unstable_by(|a, b| a.0.total_cmp(&b.0));
    let any_close = by_x.iter().enumerate().any(|(k, &(x, i))| {
        by_x[k + 1..]
            .iter()
            .take_while(|&&(xj, _)| xj - x < min_separation_m)
            .any(|&(_, j)| close(&objects[i], &objects[j]))
    });
    if !any_close {
        return 0;
    }
    // rare: non-maximum suppression over the whole list
    by_x.sort_by(|&(_, i), &(_, j)| {
        let (a, b) = (&objects[i], &objects[j]);
        since(a)
            .cmp(&since(b))
            .then(b.existence_probability.total_cmp(&a.existence_probability))
            .then(a.local_id.cmp(&b.local_id))
    });
    let mut count = 0;
    for (k, &(_, i)) in by_x.iter().enumerate() {
        let dup = by_x[..k]
            .iter()
            .any(|&(_, j)| !duplicate[j] && close(&objects[i], &objects[j]));
        duplicate[i] = dup;
        count += usize::from(dup);
    }
    count
}

/// Whether two views of different nodes are of one object: within the gates
/// at the fusion instant, with what their node tracks' histories say
/// ([`history_cost`]); or within the gates as captured, where
/// - both node tracks were parts of one global object in the last cycle and
///   had been for at least [`ESTABLISHED_S`] (with the same-id bonus), or
/// - both are beds or robots ([`driven`]; with the histories' cost).
///
/// Predicting a view carries its node's motion estimate forward, and a
/// track whose velocity went wrong (a walker's track that jumped, a bed's
/// that lags as the part of it a node sees slides) drifts from the other
/// node's view by the prediction alone: the object the world has known as
/// one for a second is not split for that (BENCHMARKS, Table III, "Held
/// together"), nor is a bed or robot, which is pushed or driven and does
/// not swerve within a delay, so that its two views parting only once
/// predicted say that their velocities disagree, not that there are two
/// ("Driven objects as captured"). A pair linked only as captured is joined
/// where it is a component of its own; in a larger one, assignment judges it
/// at the fusion instant, or with [`captured_cost`] where
/// [`FusionConfig::captured_in_larger_groups`] is on.
pub(super) fn views_join(a: &Item, b: &Item, cfg: &FusionConfig) -> bool {
    if !compatible(a.class, b.class) {
        return false;
    }
    gated_distance(
        &Position::of(&a.state, &a.covariance),
        &Position::of(&b.state, &b.covariance),
        cfg.view_gate_m(a.class, b.class),
        cfg,
    )
    .is_some_and(|d2| d2 + history_cost(a.prior_id, b.prior_id) <= cfg.gate_chi2)
        || captured_cost(a, b, cfg).is_some()
}

/// The cost of joining two views of compatible classes as captured (the
/// rules of [`views_join`] past the fusion instant's gates), the lower of
/// the rules that apply, or `None` where none applies within the gates.
fn captured_cost(a: &Item, b: &Item, cfg: &FusionConfig) -> Option<f64> {
    let held = a.held_id.is_some() && a.held_id == b.held_id;
    let both_driven = driven(a.class) && driven(b.class);
    if !held && !both_driven {
        return None;
    }
    let d2 = gated_distance(
        &a.captured,
        &b.captured,
        cfg.view_gate_m(a.class, b.class),
        cfg,
    )?;
    let cost = if held {
        d2 - SAME_OBJECT_BONUS
    } else {
        d2 + history_cost(a.prior_id, b.prior_id)
    };
    (cost <= cfg.gate_chi2).then_some(cost)
}

/// Beds and robots: pushed or driven, predicted at constant velocity, gated
/// with [`FusionConfig::bed_gate_m`].
pub(super) fn driven(class: TrackClass) -> bool {
    matches!(class, TrackClass::Bed | TrackClass::Robot)
}

/// Groups the items: pairs within the gates (different nodes) form connected
/// components; inside one, nodes join in key order, each by Hungarian
/// assignment to the groups built so far.
pub(super) fn associate(
    items: &[Item],
    cfg: &FusionConfig,
    out: &mut Vec<Group>,
    sources: &mut Vec<Vec<(NodeKey, u64)>>,
) {
    let n = items.len();
    // Candidate pairs through a dense floor grid with cells at least the
    // Euclidean gate (grown if the items spread far), filled by counting
    // sort: each item meets the items of its 3×3 cells.
    let positions: Vec<(f64, f64)> = items.iter().map(|it| (it.state[0], it.state[1])).collect();
    let grid = FloorGrid::new(&positions, cfg.view_gate_m.max(cfg.bed_gate_m));
    let mut parent: Vec<usize> = (0..n).collect();
    fn find(parent: &mut [usize], mut i: usize) -> usize {
        while parent[i] != i {
            parent[i] = parent[parent[i]];
            i = parent[i];
        }
        i
    }
    for (i, it) in items.iter().enumerate() {
        grid.for_each_near(it.state[0], it.state[1], |j| {
            if j <= i || items[j].node == it.node {
                return;
            }
            if views_join(it, &items[j], cfg) {
                let (ri, rj) = (find(&mut parent, i), find(&mut parent, j));
                if ri != rj {
                    parent[ri.max(rj)] = ri.min(rj);
                }
            }
        });
    }
    // Components by root, members in index order (a counting sort).
    let roots: Vec<usize> = (0..n).map(|i| find(&mut parent, i)).collect();
    let mut start = vec![0_usize; n + 1];
    for &r in &roots {
        start[r + 1] += 1;
    }
    for r in 0..n {
        start[r + 1] += start[r];
    }
    let mut by_root = vec![0_usize; n];
    let mut fill = start.clone();
    for (i, &r) in roots.iter().enumerate() {
        by_root[fill[r]] = i;
        fill[r] += 1;
    }
    out.clear();
    out.reserve(n);
    let mut seeds: Vec<usize> = Vec::new();
    for root in 0..n {
        let members = &by_root[start[root]..start[root + 1]];
        if members.is_empty() {
            continue;
        }
        match members[..] {
            [only] => {
                out.push(Group::of(&items[only], sources));
                continue;
            }
            // two items of different nodes, linked through the gates: the
            // 1 × 1 assignment below would join them
            [a, b] if items[a].node != items[b].node => {
                let mut g = Group::of(&items[a], sources);
                g.absorb(&items[b]);
                out.push(g);
                continue;
            }
            _ => {}
        }
        // Items are in node order already (nodes were visited sorted). The
        // component's groups are `out[first..]`.
        let first = out.len();
        // the item each of the component's groups began with (its view as
        // captured stands for the group's: `captured_cost`)
        seeds.clear();
        let mut k = 0;
        while k < members.len() {
            let node = items[members[k]].node;
            let mut end = k;
            while end < members.len() && items[members[end]].node == node {
                end += 1;
            }
            let batch = &members[k..end];
            if out.len() == first {
                out.extend(batch.iter().map(|&i| Group::of(&items[i], sources)));
                seeds.extend_from_slice(batch);
                k = end;
                continue;
            }
            let groups = &mut out[first..];
            let costs = CostMatrix::from_fn(groups.len(), batch.len(), |r, c| {
                let g = &groups[r];
                let o = &items[batch[c]];
                if !compatible(g.class, o.class) {
                    return f64::INFINITY;
                }
                gated_distance(
                    &Position::of(&g.state, &g.covariance),
                    &Position::of(&o.state, &o.covariance),
                    cfg.view_gate_m(g.class, o.class),
                    cfg,
                )
                .map(|d2| d2 + history_cost(g.prior_id, o.prior_id))
                .filter(|&cost| cost <= cfg.gate_chi2)
                .or_else(|| {
                    cfg.captured_in_larger_groups
                        .then(|| captured_cost(&items[seeds[r]], o, cfg))
                        .flatten()
                })
                .unwrap_or(f64::INFINITY)
            });
            let mut used = vec![false; batch.len()];
            for p in assignment::solve_or_miss(&costs, cfg.gate_chi2) {
                used[p.col] = true;
                groups[p.row].absorb(&items[batch[p.col]]);
            }
            for (c, &i) in batch.iter().enumerate() {
                if !used[c] {
                    out.push(Group::of(&items[i], sources));
                    seeds.push(i);
                }
            }
            k = end;
        }
    }
}
