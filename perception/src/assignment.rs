//! Linear assignment (the Hungarian method) for rectangular cost matrices with
//! forbidden pairs.
//!
//! Every association step of corridor uses this one solver: metrics (ground
//! truth ↔ hypotheses), camera boxes ↔ LiDAR clusters, tracks ↔ detections,
//! and cross-node fusion.
//!
//! A pair is *forbidden* when its cost is not finite (NaN or ±∞): gated out.
//! The result has the largest possible number of allowed pairs and, among
//! those, the smallest total cost — the same objective as py-motmetrics'
//! `linear_sum_assignment`, which replaces forbidden costs by a constant so
//! large that using one is always worse than any allowed alternative.
//!
//! The allowed pairs split a problem into independent parts (the connected
//! components of the bipartite graph they form), each solved alone: the
//! same optimum, at the cost of the parts. Within a part the algorithm is
//! the O(n²·m) shortest-augmenting-path form of the
//! Hungarian method with potentials (Kuhn–Munkres, as in Jonker–Volgenant).
//! Forbidden pairs are given a finite cost above any allowed total before the
//! search, so the inner loop never meets NaN or ∞ and always terminates.

/// A dense cost matrix, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct CostMatrix {
    rows: usize,
    cols: usize,
    data: Vec<f64>,
}

impl CostMatrix {
    /// A `rows × cols` matrix with every pair forbidden.
    #[must_use]
    pub fn forbidden(rows: usize, cols: usize) -> Self {
        Self {
            rows,
            cols,
            data: vec![f64::INFINITY; rows * cols],
        }
    }

    /// A matrix from a function of (row, column).
    pub fn from_fn(rows: usize, cols: usize, mut f: impl FnMut(usize, usize) -> f64) -> Self {
        let mut data = Vec::with_capacity(rows * cols);
        for r in 0..rows {
            for c in 0..cols {
                data.push(f(r, c));
            }
        }
        Self { rows, cols, data }
    }

    /// A matrix from row-major values.
    ///
    /// # Panics
    /// If `data.len() != rows * cols`.
    #[must_use]
    pub fn from_row_major(rows: usize, cols: usize, data: Vec<f64>) -> Self {
        assert_eq!(data.len(), rows * cols, "cost matrix size mismatch");
        Self { rows, cols, data }
    }

    #[must_use]
    pub fn rows(&self) -> usize {
        self.rows
    }

    #[must_use]
    pub fn cols(&self) -> usize {
        self.cols
    }

    #[must_use]
    pub fn get(&self, row: usize, col: usize) -> f64 {
        self.data[row * self.cols + col]
    }

    pub fn set(&mut self, row: usize, col: usize, cost: f64) {
        self.data[row * self.cols + col] = cost;
    }

    /// Forbids every pair of `row`.
    pub fn forbid_row(&mut self, row: usize) {
        for c in 0..self.cols {
            self.set(row, c, f64::INFINITY);
        }
    }

    /// Forbids every pair of `col`.
    pub fn forbid_col(&mut self, col: usize) {
        for r in 0..self.rows {
            self.set(r, col, f64::INFINITY);
        }
    }
}

/// One assigned pair.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pair {
    pub row: usize,
    pub col: usize,
    pub cost: f64,
}

/// Matrices with a side this short are solved whole.
const SMALL_SIDE: usize = 2;

/// Solves the assignment problem; returns the allowed pairs sorted by row.
///
/// Rows and columns left out of the result are unassigned. The allowed pairs
/// split the problem into independent parts (connected components of the
/// bipartite graph they form: gating leaves many), each solved on its own —
/// the same optimum, at the cost of the parts instead of the whole.
#[must_use]
pub fn solve(costs: &CostMatrix) -> Vec<Pair> {
    let (rows, cols) = (costs.rows, costs.cols);
    if rows == 1 || cols == 1 {
        // one pair at most: the cheapest allowed one
        let best = (0..rows * cols)
            .map(|k| (k / cols, k % cols))
            .filter(|&(r, c)| costs.get(r, c).is_finite())
            .min_by(|a, b| costs.get(a.0, a.1).total_cmp(&costs.get(b.0, b.1)));
        return best
            .map(|(row, col)| Pair {
                row,
                col,
                cost: costs.get(row, col),
            })
            .into_iter()
            .collect();
    }
    if rows.min(cols) <= SMALL_SIDE {
        return solve_dense(costs); // cheaper than splitting
    }
    // components over rows 0..rows and columns rows..rows + cols
    let mut parent: Vec<usize> = (0..rows + cols).collect();
    fn root(parent: &mut [usize], mut i: usize) -> usize {
        while parent[i] != i {
            parent[i] = parent[parent[i]];
            i = parent[i];
        }
        i
    }
    for r in 0..rows {
        for c in 0..cols {
            if costs.get(r, c).is_finite() {
                let (a, b) = (root(&mut parent, r), root(&mut parent, rows + c));
                if a != b {
                    parent[a.max(b)] = a.min(b);
                }
            }
        }
    }
    let mut members: Vec<(usize, usize)> = (0..rows + cols)
        .map(|i| (root(&mut parent, i), i))
        .collect();
    members.sort_unstable();
    let mut out = Vec::new();
    // the parts' solver work vectors and pairs, reused part to part
    let (mut ws, mut sub_out) = (Workspace::default(), Vec::new());
    let mut at = 0;
    while at < members.len() {
        let mut end = at;
        while end < members.len() && members[end].0 == members[at].0 {
            end += 1;
        }
        let part = &members[at..end];
        at = end;
        let split = part.partition_point(|&(_, i)| i < rows);
        let (part_rows, part_cols) = (&part[..split], &part[split..]);
        match (part_rows, part_cols) {
            ([], _) | (_, []) => {}
            ([(_, r)], [(_, c)]) => out.push(Pair {
                row: *r,
                col: *c - rows,
                cost: costs.get(*r, *c - rows),
            }),
            _ if part_rows.len() == rows && part_cols.len() == cols => {
                return solve_dense(costs);
            }
            _ => {
                let sub = CostMatrix::from_fn(part_rows.len(), part_cols.len(), |i, j| {
                    costs.get(part_rows[i].1, part_cols[j].1 - rows)
                });
                sub_out.clear();
                solve_dense_into(&sub, &mut ws, &mut sub_out);
                for p in &sub_out {
                    out.push(Pair {
                        row: part_rows[p.row].1,
                        col: part_cols[p.col].1 - rows,
                        cost: p.cost,
                    });
                }
            }
        }
    }
    out.sort_unstable_by_key(|p| p.row); // rows are distinct
    out
}

/// [`solve`] for a problem given by its allowed pairs `(row, col, cost)` (all
/// others forbidden): never builds the `rows × cols` matrix, only one per
/// independent part with several rows and several columns. Non-finite costs
/// count as forbidden; a pair listed twice keeps its lower cost.
///
/// The pairs are sorted by part with a counting sort (keeping their order),
/// so a part allocates nothing (the parts that need a matrix share one, and
/// the solver's work vectors); a part of one row or one column (most, where
/// gating leaves each object one or two candidates) is answered directly as
/// [`solve`] would: its cheapest pair, the first column (row) in order of
/// appearance among equals.
#[must_use]
pub fn solve_sparse(rows: usize, cols: usize, pairs: &[(usize, usize, f64)]) -> Vec<Pair> {
    solve_allowed(rows, cols, pairs.to_vec())
}

/// [`solve_sparse`] on pairs it owns (filtered in place, their order kept).
fn solve_allowed(rows: usize, cols: usize, mut allowed: Vec<(usize, usize, f64)>) -> Vec<Pair> {
    allowed.retain(|&(r, c, cost)| r < rows && c < cols && cost.is_finite());
    if allowed.is_empty() {
        return Vec::new();
    }
    let mut parent: Vec<usize> = (0..rows + cols).collect();
    fn root(parent: &mut [usize], mut i: usize) -> usize {
        while parent[i] != i {
            parent[i] = parent[parent[i]];
            i = parent[i];
        }
        i
    }
    for &(r, c, _) in &allowed {
        let (a, b) = (root(&mut parent, r), root(&mut parent, rows + c));
        if a != b {
            parent[a.max(b)] = a.min(b);
        }
    }
    // parts numbered in order of their first pair; pairs grouped by part
    // (a stable counting sort)
    let mut part_of_root = vec![usize::MAX; rows + cols];
    let mut part_of_pair = Vec::with_capacity(allowed.len());
    let mut start = vec![0_usize];
    for &(r, _, _) in &allowed {
        let root = root(&mut parent, r);
        if part_of_root[root] == usize::MAX {
            part_of_root[root] = start.len() - 1;
            start.push(0);
        }
        part_of_pair.push(part_of_root[root]);
        start[part_of_root[root] + 1] += 1;
    }
    for k in 1..start.len() {
        start[k] += start[k - 1];
    }
    let mut by_part = vec![0_usize; allowed.len()];
    let mut fill = start.clone();
    for (i, &k) in part_of_pair.iter().enumerate() {
        by_part[fill[k]] = i;
        fill[k] += 1;
    }
    // each part: its rows and columns numbered locally, in order of
    // appearance
    let mut local = vec![usize::MAX; rows + cols];
    let (mut part_rows, mut part_cols) = (Vec::new(), Vec::new());
    let mut out = Vec::with_capacity(rows.min(cols));
    // a part's matrix, solver work vectors and pairs, reused part to part
    let (mut sub, mut ws, mut sub_out) = (
        CostMatrix::forbidden(0, 0),
        Workspace::default(),
        Vec::new(),
    );
    for k in 0..start.len() - 1 {
        let part = &by_part[start[k]..start[k + 1]];
        part_rows.clear();
        part_cols.clear();
        for &i in part {
            let (r, c, _) = allowed[i];
            if local[r] == usize::MAX {
                local[r] = part_rows.len();
                part_rows.push(r);
            }
            if local[rows + c] == usize::MAX {
                local[rows + c] = part_cols.len();
                part_cols.push(c);
            }
        }
        if part_rows.len() == 1 || part_cols.len() == 1 {
            // one pair at most: the cheapest, then the first in row-major
            // local order (what `solve` picks from the part's matrix)
            let key = |&(r, c, cost): &(usize, usize, f64)| (cost, local[r], local[rows + c]);
            let best = part
                .iter()
                .map(|&i| allowed[i])
                .min_by(|a, b| {
                    let (ka, kb) = (key(a), key(b));
                    ka.0.total_cmp(&kb.0)
                        .then(ka.1.cmp(&kb.1))
                        .then(ka.2.cmp(&kb.2))
                })
                .expect("a part has a pair");
            out.push(Pair {
                row: best.0,
                col: best.1,
                cost: best.2,
            });
        } else {
            sub.rows = part_rows.len();
            sub.cols = part_cols.len();
            sub.data.clear();
            sub.data.resize(sub.rows * sub.cols, f64::INFINITY);
            for &i in part {
                let (r, c, cost) = allowed[i];
                let (r, c) = (local[r], local[rows + c]);
                // forbidden (∞) or dearer than this listing
                if sub.get(r, c).is_infinite() || cost < sub.get(r, c) {
                    sub.set(r, c, cost);
                }
            }
            // connected, with two rows and two columns at least: what
            // `solve` would do with it
            sub_out.clear();
            solve_dense_into(&sub, &mut ws, &mut sub_out);
            for p in &sub_out {
                out.push(Pair {
                    row: part_rows[p.row],
                    col: part_cols[p.col],
                    cost: p.cost,
                });
            }
        }
        for &r in &part_rows {
            local[r] = usize::MAX;
        }
        for &c in &part_cols {
            local[rows + c] = usize::MAX;
        }
    }
    out.sort_unstable_by_key(|p| p.row); // rows are distinct
    out
}

/// The association form: every row may also stay unassigned at `miss_cost`,
/// and the result has the smallest total (pair costs plus `miss_cost` per
/// unassigned row) with no preference for more pairs. A pair dearer than
/// `miss_cost` is never taken.
///
/// Tracking wants this, not [`solve`]'s largest matching: with tracks A, B
/// and objects a, b, where A–a is cheap and B–a and A–b are allowed but
/// dear, the largest matching takes A–b and B–a (a swap), while here A–a
/// is kept and b starts afresh.
///
/// Solved as [`solve_sparse`] with one extra column per row, allowed for
/// that row only, at `miss_cost`.
#[must_use]
pub fn solve_sparse_or_miss(
    rows: usize,
    cols: usize,
    pairs: &[(usize, usize, f64)],
    miss_cost: f64,
) -> Vec<Pair> {
    let mut with_miss = Vec::with_capacity(pairs.len() + rows);
    with_miss.extend_from_slice(pairs);
    solve_allowed_or_miss(rows, cols, with_miss, miss_cost)
}

/// [`solve_sparse_or_miss`] for a dense matrix (non-finite costs forbidden).
#[must_use]
pub fn solve_or_miss(costs: &CostMatrix, miss_cost: f64) -> Vec<Pair> {
    let mut pairs = Vec::with_capacity(costs.data.len() + costs.rows);
    for r in 0..costs.rows {
        for c in 0..costs.cols {
            let cost = costs.get(r, c);
            if cost.is_finite() {
                pairs.push((r, c, cost));
            }
        }
    }
    solve_allowed_or_miss(costs.rows, costs.cols, pairs, miss_cost)
}

/// [`solve_sparse_or_miss`] on pairs it owns (filtered in place, their
/// order kept, the miss columns appended).
fn solve_allowed_or_miss(
    rows: usize,
    cols: usize,
    mut pairs: Vec<(usize, usize, f64)>,
    miss_cost: f64,
) -> Vec<Pair> {
    pairs.retain(|&(r, c, cost)| r < rows && c < cols && cost < miss_cost);
    if pairs.is_empty() {
        return Vec::new();
    }
    let mut has_pair = vec![false; rows];
    for &(r, _, _) in &pairs {
        has_pair[r] = true;
    }
    for (r, _) in has_pair.iter().enumerate().filter(|(_, h)| **h) {
        pairs.push((r, cols + r, miss_cost));
    }
    let mut out = solve_allowed(rows, cols + rows, pairs);
    out.retain(|p| p.col < cols);
    out
}

/// [`solve`] on the whole matrix at once.
fn solve_dense(costs: &CostMatrix) -> Vec<Pair> {
    let mut out = Vec::new();
    solve_dense_into(costs, &mut Workspace::default(), &mut out);
    out.sort_unstable_by_key(|p| p.row); // rows are distinct
    out
}

/// The Hungarian method's work vectors, kept across the parts of one
/// problem (a cycle of the center solves some hundreds of small ones).
#[derive(Debug, Default)]
struct Workspace {
    reals: Vec<f64>,
    indices: Vec<usize>,
    used: Vec<bool>,
}

/// [`solve_dense`], the pairs appended to `out` in column order.
fn solve_dense_into(costs: &CostMatrix, ws: &mut Workspace, out: &mut Vec<Pair>) {
    let (rows, cols) = (costs.rows, costs.cols);
    if rows == 0 || cols == 0 {
        return;
    }
    if !costs.data.iter().any(|c| c.is_finite()) {
        return;
    }
    let max_abs = costs
        .data
        .iter()
        .filter(|c| c.is_finite())
        .fold(0.0_f64, |m, c| m.max(c.abs()));
    // Using one forbidden pair must cost more than any change among allowed
    // pairs can save: with r = min(rows, cols) pairs of cost in [-c, c],
    // l > (2r - 1) c suffices.
    let r = rows.min(cols) as f64;
    let forbidden_cost = 2.0 * r * max_abs + 1.0;
    let transposed = rows > cols;
    let (n, m) = if transposed {
        (cols, rows)
    } else {
        (rows, cols)
    };
    let cost = |i: usize, j: usize| -> f64 {
        let c = if transposed {
            costs.get(j, i)
        } else {
            costs.get(i, j)
        };
        if c.is_finite() { c } else { forbidden_cost }
    };
    let row_of_col = hungarian(n, m, cost, ws);
    for (j, &i) in row_of_col.iter().enumerate() {
        // 0: no row (rows count from 1)
        let Some(i) = i.checked_sub(1) else { continue };
        let (row, col) = if transposed { (j, i) } else { (i, j) };
        let c = costs.get(row, col);
        if c.is_finite() {
            out.push(Pair { row, col, cost: c });
        }
    }
}

/// Min-cost assignment of every one of `n` rows to distinct columns among
/// `m >= n`, with finite costs. Returns, per column, its row counted from 1
/// (0: none).
fn hungarian(
    n: usize,
    m: usize,
    cost: impl Fn(usize, usize) -> f64,
    ws: &mut Workspace,
) -> &[usize] {
    debug_assert!(n <= m);
    // 1-based internally; index 0 is the virtual start column. Six work
    // vectors in three, reused from part to part.
    ws.reals.clear();
    ws.reals.resize(n + 1 + 2 * (m + 1), 0.0);
    let (u, rest) = ws.reals.split_at_mut(n + 1);
    let (v, minv) = rest.split_at_mut(m + 1);
    ws.indices.clear();
    ws.indices.resize(2 * (m + 1), 0);
    // p[j]: row matched to column j (0 = none)
    let (p, way) = ws.indices.split_at_mut(m + 1);
    ws.used.clear();
    ws.used.resize(m + 1, false);
    let used = &mut ws.used;
    for i in 1..=n {
        p[0] = i;
        let mut j0 = 0_usize;
        minv.fill(f64::INFINITY);
        used.fill(false);
        loop {
            used[j0] = true;
            let i0 = p[j0];
            let mut delta = f64::INFINITY;
            let mut j1 = 0_usize;
            for j in 1..=m {
                if used[j] {
                    continue;
                }
                let cur = cost(i0 - 1, j - 1) - u[i0] - v[j];
                if cur < minv[j] {
                    minv[j] = cur;
                    way[j] = j0;
                }
                if minv[j] < delta {
                    delta = minv[j];
                    j1 = j;
                }
            }
            // All costs are finite, so some unused column always has a finite
            // reduced cost: j1 != 0.
            for j in 0..=m {
                if used[j] {
                    u[p[j]] += delta;
                    v[j] -= delta;
                } else {
                    minv[j] -= delta;
                }
            }
            j0 = j1;
            if p[j0] == 0 {
                break;
            }
        }
        loop {
            let j1 = way[j0];
            p[j0] = p[j1];
            j0 = j1;
            if j0 == 0 {
                break;
            }
        }
    }
    &p[1..]
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Exhaustive search: (number of allowed pairs, total cost) maximised
    /// lexicographically as (more pairs, then less cost).
    fn brute_force(c: &CostMatrix) -> (usize, f64) {
        fn go(
            c: &CostMatrix,
            row: usize,
            used: &mut Vec<bool>,
            best: &mut (usize, f64),
            acc: (usize, f64),
        ) {
            if row == c.rows() {
                if acc.0 > best.0 || (acc.0 == best.0 && acc.1 < best.1) {
                    *best = acc;
                }
                return;
            }
            go(c, row + 1, used, best, acc); // leave the row unassigned
            for col in 0..c.cols() {
                let v = c.get(row, col);
                if !used[col] && v.is_finite() {
                    used[col] = true;
                    go(c, row + 1, used, best, (acc.0 + 1, acc.1 + v));
                    used[col] = false;
                }
            }
        }
        let mut best = (0, 0.0);
        go(c, 0, &mut vec![false; c.cols()], &mut best, (0, 0.0));
        best
    }

    #[test]
    fn square_textbook_case() {
        let c = CostMatrix::from_row_major(3, 3, vec![4.0, 1.0, 3.0, 2.0, 0.0, 5.0, 3.0, 2.0, 2.0]);
        let pairs = solve(&c);
        let total: f64 = pairs.iter().map(|p| p.cost).sum();
        assert_eq!(pairs.len(), 3);
        assert!((total - 5.0).abs() < 1e-12);
    }

    #[test]
    fn forbidden_pairs_are_never_returned_and_cardinality_comes_first() {
        // Row 0 can only take column 0; row 1 prefers column 0 by far.
        // Max cardinality forces row 1 onto column 1.
        let nan = f64::NAN;
        let c = CostMatrix::from_row_major(2, 2, vec![5.0, nan, 0.1, 9.0]);
        let pairs = solve(&c);
        assert_eq!(
            pairs.iter().map(|p| (p.row, p.col)).collect::<Vec<_>>(),
            [(0, 0), (1, 1)]
        );
        let all_forbidden = CostMatrix::forbidden(3, 4);
        assert!(solve(&all_forbidden).is_empty());
        assert!(solve(&CostMatrix::forbidden(0, 4)).is_empty());
    }

    #[test]
    fn rectangular_both_ways() {
        let wide = CostMatrix::from_row_major(2, 4, vec![9.0, 1.0, 9.0, 9.0, 9.0, 9.0, 9.0, 2.0]);
        let p = solve(&wide);
        assert_eq!(
            p.iter().map(|p| (p.row, p.col)).collect::<Vec<_>>(),
            [(0, 1), (1, 3)]
        );
        let tall = CostMatrix::from_fn(4, 2, |r, c| wide.get(c, r));
        let p = solve(&tall);
        assert_eq!(
            p.iter().map(|p| (p.row, p.col)).collect::<Vec<_>>(),
            [(1, 0), (3, 1)]
        );
    }

    fn matrix() -> impl Strategy<Value = CostMatrix> {
        (0_usize..6, 0_usize..6).prop_flat_map(|(r, c)| {
            prop::collection::vec(
                prop_oneof![3 => -10.0_f64..10.0, 1 => Just(f64::NAN), 1 => Just(f64::INFINITY)],
                r * c,
            )
            .prop_map(move |d| CostMatrix::from_row_major(r, c, d))
        })
    }

    /// Exhaustive search of the association objective: pair costs plus
    /// `miss` per unassigned row, smallest.
    fn brute_force_or_miss(c: &CostMatrix, miss: f64) -> f64 {
        fn go(c: &CostMatrix, miss: f64, row: usize, used: &mut Vec<bool>, acc: f64) -> f64 {
            if row == c.rows() {
                return acc;
            }
            let mut best = go(c, miss, row + 1, used, acc + miss);
            for col in 0..c.cols() {
                let v = c.get(row, col);
                if !used[col] && v.is_finite() {
                    used[col] = true;
                    best = best.min(go(c, miss, row + 1, used, acc + v));
                    used[col] = false;
                }
            }
            best
        }
        go(c, miss, 0, &mut vec![false; c.cols()], 0.0)
    }

    #[test]
    fn with_a_miss_cost_a_cheap_pair_is_not_traded_for_two_dear_ones() {
        // Track 0 sits on object 0 (cost 0); track 1 and object 1 are each
        // within the gate (12) of the other's partner only.
        let inf = f64::INFINITY;
        let c = CostMatrix::from_row_major(2, 2, vec![0.0, 9.0, 9.0, inf]);
        let largest: Vec<_> = solve(&c).iter().map(|p| (p.row, p.col)).collect();
        assert_eq!(largest, [(0, 1), (1, 0)], "the largest matching swaps");
        let kept: Vec<_> = solve_or_miss(&c, 12.0)
            .iter()
            .map(|p| (p.row, p.col))
            .collect();
        assert_eq!(kept, [(0, 0)]);
        // dearer than a miss: never taken
        assert!(solve_or_miss(&CostMatrix::from_row_major(1, 1, vec![13.0]), 12.0).is_empty());
    }

    /// One independent part of a sparse problem: its rows, its columns, and its
    /// pairs in local numbering.
    type SparsePart = (Vec<usize>, Vec<usize>, Vec<(usize, usize, f64)>);

    /// The previous `solve_sparse` (a hash map of parts, a matrix and a
    /// `solve` for each), kept as the reference the counting-sort version
    /// must agree with pair for pair, ties included.
    fn solve_sparse_reference(
        rows: usize,
        cols: usize,
        pairs: &[(usize, usize, f64)],
    ) -> Vec<Pair> {
        let allowed: Vec<(usize, usize, f64)> = pairs
            .iter()
            .copied()
            .filter(|&(r, c, cost)| r < rows && c < cols && cost.is_finite())
            .collect();
        let mut parent: Vec<usize> = (0..rows + cols).collect();
        fn root(parent: &mut [usize], mut i: usize) -> usize {
            while parent[i] != i {
                parent[i] = parent[parent[i]];
                i = parent[i];
            }
            i
        }
        for &(r, c, _) in &allowed {
            let (a, b) = (root(&mut parent, r), root(&mut parent, rows + c));
            if a != b {
                parent[a.max(b)] = a.min(b);
            }
        }
        // each part: its rows and columns, numbered locally
        let mut local = vec![usize::MAX; rows + cols];
        let mut parts: Vec<SparsePart> = Vec::new();
        let mut part_of_root = std::collections::HashMap::new();
        for &(r, c, cost) in &allowed {
            let k = *part_of_root.entry(root(&mut parent, r)).or_insert_with(|| {
                parts.push((Vec::new(), Vec::new(), Vec::new()));
                parts.len() - 1
            });
            let part = &mut parts[k];
            if local[r] == usize::MAX {
                local[r] = part.0.len();
                part.0.push(r);
            }
            if local[rows + c] == usize::MAX {
                local[rows + c] = part.1.len();
                part.1.push(c);
            }
            part.2.push((local[r], local[rows + c], cost));
        }
        let mut out = Vec::new();
        for (part_rows, part_cols, edges) in parts {
            let mut sub = CostMatrix::forbidden(part_rows.len(), part_cols.len());
            for (r, c, cost) in edges {
                // forbidden (∞) or dearer than this listing
                if sub.get(r, c).is_infinite() || cost < sub.get(r, c) {
                    sub.set(r, c, cost);
                }
            }
            for p in solve(&sub) {
                out.push(Pair {
                    row: part_rows[p.row],
                    col: part_cols[p.col],
                    cost: p.cost,
                });
            }
        }
        out.sort_by_key(|p| p.row);
        out
    }

    /// Allowed pairs with duplicates, forbidden costs and many ties.
    fn sparse_pairs() -> impl Strategy<Value = (usize, usize, Vec<(usize, usize, f64)>)> {
        (1_usize..7, 1_usize..7).prop_flat_map(|(r, c)| {
            let cost = prop_oneof![
                4 => (-2_i32..4).prop_map(f64::from),
                1 => Just(f64::INFINITY),
                1 => Just(f64::NAN)
            ];
            let pairs = prop::collection::vec((0..r + 1, 0..c + 1, cost), 0..24);
            (Just(r), Just(c), pairs)
        })
    }

    proptest! {
        #[test]
        fn or_miss_is_optimal_against_brute_force(c in matrix(), miss in -2.0_f64..12.0) {
            let pairs = solve_or_miss(&c, miss);
            let unassigned = c.rows() - pairs.len();
            let total: f64 = pairs.iter().map(|p| p.cost).sum::<f64>() + miss * unassigned as f64;
            let best = brute_force_or_miss(&c, miss);
            prop_assert!((total - best).abs() < 1e-9, "{} vs {}", total, best);
            let mut rows = std::collections::HashSet::new();
            let mut cols = std::collections::HashSet::new();
            for p in &pairs {
                prop_assert!(p.cost.is_finite() && p.cost < miss);
                prop_assert!(rows.insert(p.row) && cols.insert(p.col));
            }
        }

        #[test]
        fn sparse_by_counting_sort_picks_the_pairs_the_previous_code_picked(
            (rows, cols, pairs) in sparse_pairs()
        ) {
            prop_assert_eq!(
                solve_sparse(rows, cols, &pairs),
                solve_sparse_reference(rows, cols, &pairs)
            );
        }

        #[test]
        fn sparse_input_gives_the_same_optimum(c in matrix()) {
            let pairs: Vec<(usize, usize, f64)> = (0..c.rows())
                .flat_map(|r| (0..c.cols()).map(move |col| (r, col)))
                .map(|(r, col)| (r, col, c.get(r, col)))
                .collect();
            let sparse = solve_sparse(c.rows(), c.cols(), &pairs);
            let dense = solve(&c);
            prop_assert_eq!(sparse.len(), dense.len());
            let (a, b): (f64, f64) = (sparse.iter().map(|p| p.cost).sum(), dense.iter().map(|p| p.cost).sum());
            prop_assert!((a - b).abs() < 1e-9, "{} vs {}", a, b);
        }

        #[test]
        fn optimal_against_brute_force(c in matrix()) {
            let pairs = solve(&c);
            let (best_n, best_cost) = brute_force(&c);
            prop_assert_eq!(pairs.len(), best_n);
            let total: f64 = pairs.iter().map(|p| p.cost).sum();
            prop_assert!((total - best_cost).abs() < 1e-9, "{} vs {}", total, best_cost);
            // a valid matching of allowed pairs
            let mut rows = std::collections::HashSet::new();
            let mut cols = std::collections::HashSet::new();
            for p in &pairs {
                prop_assert!(p.cost.is_finite());
                prop_assert!(rows.insert(p.row) && cols.insert(p.col));
            }
        }
    }
}
