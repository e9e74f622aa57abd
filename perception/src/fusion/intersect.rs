//! Covariance intersection: fusing estimates whose cross-correlation is
//! unknown.

// Matrix code indexes rows and columns as the formulas do.
#![allow(clippy::needless_range_loop)]

use crate::tracking::{self, Cov, N, State};

/// Covariance intersection of two estimates of one state, the position and
/// the motion fused apart: the terms that couple the position (x, y) with the
/// motion (yaw, speed, yaw rate) are taken as zero in both inputs (and are
/// zero in the result), so the intersection is that of the 2 × 2 position
/// block and of the 3 × 3 motion block, each with the one weight chosen from
/// the positions' uncertainty (fast CI: ω = tr Pb / (tr Pa + tr Pb) over the
/// position block). The same numbers as `covariance_intersection` of the
/// `decoupled` matrices (a test checks it value for value), for about a
/// quarter of the arithmetic. `None` if a block is singular.
pub(super) fn decoupled_intersection(
    a: &State,
    pa: &Cov,
    b: &State,
    pb: &Cov,
) -> Option<(State, Cov)> {
    const P: usize = 2;
    const M: usize = N - P;
    let w = ci_weight(pa, pb);
    fn vector<const K: usize>(v: &State, off: usize) -> [f64; K] {
        std::array::from_fn(|i| v[off + i])
    }
    fn block<const K: usize>(p: &Cov, off: usize) -> [[f64; K]; K] {
        std::array::from_fn(|i| std::array::from_fn(|j| p[off + i][off + j]))
    }
    let (xp, pp) = intersect::<P>(
        &vector(a, 0),
        &block(pa, 0),
        &vector(b, 0),
        &block(pb, 0),
        w,
    )?;
    let (xm, pm) = intersect::<M>(
        &vector(a, P),
        &block(pa, P),
        &vector(b, P),
        &block(pb, P),
        w,
    )?;
    let mut x = [0.0; N];
    let mut p = [[0.0; N]; N];
    for i in 0..P {
        x[i] = xp[i];
        p[i][..P].copy_from_slice(&pp[i]);
    }
    for i in 0..M {
        x[P + i] = xm[i];
        p[P + i][P..].copy_from_slice(&pm[i]);
    }
    Some((x, p))
}

/// Covariance intersection of two estimates of one state, the weight chosen
/// from the positions' uncertainty (as [`decoupled_intersection`]), the
/// cross terms kept. `None` if a matrix is singular.
#[cfg(test)]
pub(super) fn covariance_intersection(
    a: &State,
    pa: &Cov,
    b: &State,
    pb: &Cov,
) -> Option<(State, Cov)> {
    intersect::<N>(a, pa, b, pb, ci_weight(pa, pb))
}

/// ω = tr Pb / (tr Pa + tr Pb) over the position block.
fn ci_weight(pa: &Cov, pb: &Cov) -> f64 {
    let (ta, tb) = (pa[0][0] + pa[1][1], pb[0][0] + pb[1][1]);
    if ta + tb > 0.0 { tb / (ta + tb) } else { 0.5 }
}

/// `K`-dimensional covariance intersection with weight `w` on `a`: `P = (ω
/// A⁻¹ + (1 − ω) B⁻¹)⁻¹`, `x = P (ω A⁻¹ a + (1 − ω) B⁻¹ b)`. `None` if a
/// matrix is singular or the result is not finite.
fn intersect<const K: usize>(
    a: &[f64; K],
    pa: &[[f64; K]; K],
    b: &[f64; K],
    pb: &[[f64; K]; K],
    w: f64,
) -> Option<([f64; K], [[f64; K]; K])> {
    // With M = ω B + (1 − ω) A: (ω A⁻¹ + (1 − ω) B⁻¹)⁻¹ = B M⁻¹ A, and
    // x = P (ω A⁻¹ a + (1 − ω) B⁻¹ b) = ω B M⁻¹ a + (1 − ω) A M⁻¹ b.
    // One inversion instead of three.
    let (ra, rb) = (regularize(pa), regularize(pb));
    let mut m = [[0.0; K]; K];
    for i in 0..K {
        for j in 0..K {
            m[i][j] = w * rb[i][j] + (1.0 - w) * ra[i][j];
        }
    }
    let mi = invert(&m)?;
    let bm = tracking::mul(&rb, &mi);
    let am = tracking::mul(&ra, &mi);
    let p = tracking::symmetrize(tracking::mul(&bm, &ra));
    let mut x = [0.0; K];
    for i in 0..K {
        x[i] = (0..K)
            .map(|j| w * bm[i][j] * a[j] + (1.0 - w) * am[i][j] * b[j])
            .sum();
    }
    x.iter().all(|v| v.is_finite()).then_some((x, p))
}

/// The covariance without the terms that couple the position (x, y) with
/// the motion (yaw, speed, yaw rate).
#[cfg(test)]
pub(super) fn decoupled(p: &Cov) -> Cov {
    let mut q = *p;
    for i in 0..2 {
        for j in 2..N {
            q[i][j] = 0.0;
            q[j][i] = 0.0;
        }
    }
    q
}

/// Adds a tiny diagonal so that blocks held at zero (a bed's yaw rate) do
/// not make the matrix singular.
pub(super) fn regularize<const K: usize>(p: &[[f64; K]; K]) -> [[f64; K]; K] {
    let mut q = *p;
    for i in 0..K {
        q[i][i] += 1e-9;
    }
    q
}

/// Gauss–Jordan inverse with partial pivoting.
pub(super) fn invert<const K: usize>(m: &[[f64; K]; K]) -> Option<[[f64; K]; K]> {
    let mut a = *m;
    let mut inv = tracking::identity::<K>();
    for col in 0..K {
        let pivot = (col..K).max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs()))?;
        if a[pivot][col].abs().is_nan() || a[pivot][col].abs() <= 1e-15 {
            return None;
        }
        a.swap(col, pivot);
        inv.swap(col, pivot);
        let d = a[col][col];
        for j in 0..K {
            a[col][j] /= d;
            inv[col][j] /= d;
        }
        for i in 0..K {
            if i != col {
                let f = a[i][col];
                if f != 0.0 {
                    for j in 0..K {
                        a[i][j] -= f * a[col][j];
                        inv[i][j] -= f * inv[col][j];
                    }
                }
            }
        }
    }
    Some(inv)
}
