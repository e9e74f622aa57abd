//! Zones and how many objects of each class are in them.

use corridor_perception::fusion::WorldObject;
use corridor_perception::geometry::Vec2;
use corridor_perception::tracking::TrackClass;

/// Signed area (counter-clockwise positive), square metres.
#[must_use]
pub fn polygon_area_m2(v: &[Vec2]) -> f64 {
    let n = v.len();
    (0..n)
        .map(|i| {
            let (a, b) = (v[i], v[(i + 1) % n]);
            a.x * b.y - b.x * a.y
        })
        .sum::<f64>()
        * 0.5
}

/// Whether `p` lies inside the polygon (even-odd rule; on an edge counts as
/// inside for the lower and left edges only, so adjacent zones never both
/// count a point).
#[must_use]
pub fn contains(poly: &[Vec2], p: Vec2) -> bool {
    let mut inside = false;
    let n = poly.len();
    let mut j = n.wrapping_sub(1);
    for i in 0..n {
        let (a, b) = (poly[i], poly[j]);
        if (a.y > p.y) != (b.y > p.y) {
            let x = a.x + (p.y - a.y) / (b.y - a.y) * (b.x - a.x);
            if p.x < x {
                inside = !inside;
            }
        }
        j = i;
    }
    inside
}

/// Counts per class, in the contract's order: unknown, person, bed, robot.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ClassCounts(pub [u32; 4]);

impl ClassCounts {
    pub const CLASSES: [TrackClass; 4] = [
        TrackClass::Unknown,
        TrackClass::Person,
        TrackClass::Bed,
        TrackClass::Robot,
    ];

    #[must_use]
    pub fn index(class: TrackClass) -> usize {
        match class {
            TrackClass::Unknown => 0,
            TrackClass::Person => 1,
            TrackClass::Bed => 2,
            TrackClass::Robot => 3,
        }
    }

    #[must_use]
    pub fn total(&self) -> u32 {
        self.0.iter().sum()
    }
}

/// A zone ready for counting.
#[derive(Debug, Clone, PartialEq)]
pub struct Zone {
    pub id: String,
    pub name: String,
    pub level_name: String,
    pub polygon: Vec<Vec2>,
    pub capacity: u32,
}

impl Zone {
    /// Objects of `world` inside, per class.
    #[must_use]
    pub fn count(&self, world: &[WorldObject]) -> ClassCounts {
        let mut c = ClassCounts::default();
        for o in world {
            if contains(&self.polygon, o.position()) {
                c.0[ClassCounts::index(o.class)] += 1;
            }
        }
        c
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn point_in_polygon_and_area() {
        let sq = [
            Vec2::new(0.0, 0.0),
            Vec2::new(2.0, 0.0),
            Vec2::new(2.0, 2.0),
            Vec2::new(0.0, 2.0),
        ];
        assert!((polygon_area_m2(&sq) - 4.0).abs() < 1e-12);
        assert!(contains(&sq, Vec2::new(1.0, 1.0)));
        assert!(!contains(&sq, Vec2::new(3.0, 1.0)));
        // An L shape: the notch is outside.
        let l = [
            Vec2::new(0.0, 0.0),
            Vec2::new(2.0, 0.0),
            Vec2::new(2.0, 1.0),
            Vec2::new(1.0, 1.0),
            Vec2::new(1.0, 2.0),
            Vec2::new(0.0, 2.0),
        ];
        assert!(contains(&l, Vec2::new(0.5, 1.5)) && !contains(&l, Vec2::new(1.5, 1.5)));
        // Two zones sharing an edge never both count a point on it.
        let right = [
            Vec2::new(2.0, 0.0),
            Vec2::new(4.0, 0.0),
            Vec2::new(4.0, 2.0),
            Vec2::new(2.0, 2.0),
        ];
        let p = Vec2::new(2.0, 1.0);
        assert!(contains(&sq, p) != contains(&right, p));
    }
}
