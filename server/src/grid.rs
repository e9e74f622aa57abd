//! The fused world binned by position, built once per fusion cycle and read
//! by every snapshot: a region query visits the objects of the cells it
//! covers instead of the whole world (500 subscribers × 1920 objects at
//! 10 Hz made the scan the largest part of answering them).

/// Objects of one cycle by grid cell.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Grid {
    /// (cell, object index), sorted.
    cells: Vec<((i32, i32), u32)>,
    /// The fastest object's speed: how far any object can get by a later
    /// instant.
    pub max_speed_mps: f64,
}

/// Cell edge, metres: a few people wide, so that a subscriber's circle (10 m
/// in the load bench) covers a few dozen cells.
pub const CELL_M: f64 = 4.0;

fn cell(x_m: f64, y_m: f64) -> (i32, i32) {
    // `as` saturates (and takes NaN to 0): any value has a cell.
    ((x_m / CELL_M).floor() as i32, (y_m / CELL_M).floor() as i32)
}

impl Grid {
    /// Bins objects given as (x, y, speed), in index order.
    #[must_use]
    pub fn build(objects: impl IntoIterator<Item = (f64, f64, f64)>) -> Self {
        let mut max_speed_mps: f64 = 0.0;
        let mut cells: Vec<((i32, i32), u32)> = objects
            .into_iter()
            .enumerate()
            .map(|(i, (x, y, v))| {
                if v.is_finite() {
                    max_speed_mps = max_speed_mps.max(v.abs());
                } else {
                    max_speed_mps = f64::INFINITY;
                }
                (cell(x, y), i as u32)
            })
            .collect();
        cells.sort_unstable();
        Self {
            cells,
            max_speed_mps,
        }
    }

    /// Indices (ascending) of every object whose position lies in the box
    /// `[x0, x1] × [y0, y1]`, and maybe some others near it; `None` when the
    /// box is not finite or covers more cells than a scan would visit.
    #[must_use]
    pub fn candidates(&self, x0: f64, y0: f64, x1: f64, y1: f64) -> Option<Vec<u32>> {
        if !(x0.is_finite() && y0.is_finite() && x1.is_finite() && y1.is_finite()) {
            return None;
        }
        let (a, b) = (cell(x0, y0), cell(x1, y1));
        let columns = i64::from(b.0) - i64::from(a.0) + 1;
        if columns <= 0 || i64::from(b.1) < i64::from(a.1) {
            return Some(Vec::new());
        }
        if columns > self.cells.len() as i64 {
            return None;
        }
        let mut out = Vec::new();
        for cx in a.0..=b.0 {
            let start = self.cells.partition_point(|&(c, _)| c < (cx, a.1));
            out.extend(
                self.cells[start..]
                    .iter()
                    .take_while(|&&(c, _)| c <= (cx, b.1))
                    .map(|&(_, i)| i),
            );
        }
        out.sort_unstable();
        Some(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn a_box_finds_the_objects_in_it_in_index_order() {
        let g = Grid::build([
            (1.0, 1.0, 0.5),
            (-9.5, 3.0, 1.0),
            (30.0, -2.0, 2.5),
            (2.0, 2.5, 0.0),
        ]);
        assert_eq!(g.max_speed_mps.to_bits(), 2.5_f64.to_bits());
        assert_eq!(g.candidates(0.0, 0.0, 3.0, 3.0), Some(vec![0, 3]));
        assert_eq!(g.candidates(-10.0, -10.0, 3.0, 10.0), Some(vec![0, 1, 3]));
        assert_eq!(g.candidates(100.0, 100.0, 101.0, 101.0), Some(vec![]));
        assert_eq!(g.candidates(f64::NAN, 0.0, 1.0, 1.0), None);
        // more columns than objects: a scan is cheaper
        assert_eq!(g.candidates(-10.0, -10.0, 40.0, 10.0), None);
        assert_eq!(g.candidates(-1e6, 0.0, 1e6, 1.0), None);
        assert_eq!(Grid::build([]).candidates(0.0, 0.0, 1.0, 1.0), None);
    }

    proptest! {
        /// Every object inside the box is among the candidates.
        #[test]
        fn no_object_in_the_box_is_missed(
            objects in proptest::collection::vec((-60.0..60.0f64, -60.0..60.0f64), 1..200),
            (cx, cy, half) in (-70.0..70.0f64, -70.0..70.0f64, 0.0..30.0f64),
        ) {
            let g = Grid::build(objects.iter().map(|&(x, y)| (x, y, 1.0)));
            let (x0, y0, x1, y1) = (cx - half, cy - half, cx + half, cy + half);
            let inside: Vec<u32> = objects
                .iter()
                .enumerate()
                .filter(|(_, (x, y))| (x0..=x1).contains(x) && (y0..=y1).contains(y))
                .map(|(i, _)| i as u32)
                .collect();
            if let Some(c) = g.candidates(x0, y0, x1, y1) {
                prop_assert!(c.windows(2).all(|w| w[0] < w[1]));
                prop_assert!(inside.iter().all(|i| c.contains(i)), "{inside:?} not in {c:?}");
            }
        }
    }
}
