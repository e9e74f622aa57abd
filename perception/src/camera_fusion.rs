//! Ground-contact LiDAR–camera fusion (the paper's §III-A.5).
//!
//! 1. Foot boxes are associated with their person box by the overlap ratio
//!    (intersection / smaller area) and the cosine between the vectors from
//!    the z-axis vanishing point v_z to the two boxes' centroids.
//! 2. Each person's floor position comes from its feet (or the bottom of its
//!    box) through the 3×4 projection H at known height z = 0.
//! 3. Boxes are assigned to LiDAR candidates by the Hungarian method with the
//!    cost (1 − overlap ratio of the box and the candidate's projected box) +
//!    distance between the box's floor position and the candidate (the paper
//!    sums the overlap ratio and the distance; an overlap is a similarity, so
//!    it enters as 1 − ratio). The matched candidate takes the box's class.

use crate::assignment::{self, CostMatrix};
use crate::camera::Camera;
use crate::geometry::{Vec2, Vec3};
use crate::pipeline::Candidate;
use crate::tracking::TrackClass;

/// A 3×4 projection matrix, row-major: `H[r][c]` is the paper's h_(r+1)(c+1).
pub type Projection = [[f64; 4]; 3];

/// An axis-aligned image box, pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PixelBox {
    pub x_min: f64,
    pub y_min: f64,
    pub x_max: f64,
    pub y_max: f64,
}

impl PixelBox {
    #[must_use]
    pub fn area(&self) -> f64 {
        (self.x_max - self.x_min).max(0.0) * (self.y_max - self.y_min).max(0.0)
    }
    #[must_use]
    pub fn centroid(&self) -> (f64, f64) {
        (
            (self.x_min + self.x_max) / 2.0,
            (self.y_min + self.y_max) / 2.0,
        )
    }
    /// Bottom centre: where the object meets the floor.
    #[must_use]
    pub fn bottom_center(&self) -> (f64, f64) {
        ((self.x_min + self.x_max) / 2.0, self.y_max)
    }
    #[must_use]
    pub fn is_valid(&self) -> bool {
        [self.x_min, self.y_min, self.x_max, self.y_max]
            .iter()
            .all(|v| v.is_finite())
            && self.x_min < self.x_max
            && self.y_min < self.y_max
    }
}

/// Intersection area over the smaller box's area (0 when either is empty).
#[must_use]
pub fn overlap_ratio(a: &PixelBox, b: &PixelBox) -> f64 {
    let w = (a.x_max.min(b.x_max) - a.x_min.max(b.x_min)).max(0.0);
    let h = (a.y_max.min(b.y_max) - a.y_min.max(b.y_min)).max(0.0);
    let smaller = a.area().min(b.area());
    if smaller > 0.0 { w * h / smaller } else { 0.0 }
}

/// The vanishing point of the world z axis: v_z = (h13/h33, h23/h33).
/// `None` when the camera's optical axis is horizontal (h33 = 0).
#[must_use]
pub fn vanishing_point_z(h: &Projection) -> Option<(f64, f64)> {
    if h[2][2].abs() < 1e-12 {
        return None;
    }
    Some((h[0][2] / h[2][2], h[1][2] / h[2][2]))
}

/// The floor position (x_w, y_w) of pixel (x_p, y_p) at height z_w (the
/// paper's Eq. 4). `None` for a pixel on the horizon of that height.
#[must_use]
pub fn ground_position(h: &Projection, pixel: (f64, f64), z_w: f64) -> Option<Vec2> {
    let (xp, yp) = pixel;
    let a11 = h[2][0] * xp - h[0][0];
    let a12 = h[2][1] * xp - h[0][1];
    let a21 = h[2][0] * yp - h[1][0];
    let a22 = h[2][1] * yp - h[1][1];
    let b1 = (h[0][2] - h[2][2] * xp) * z_w + h[0][3] - h[2][3] * xp;
    let b2 = (h[1][2] - h[2][2] * yp) * z_w + h[1][3] - h[2][3] * yp;
    let det = a11 * a22 - a12 * a21;
    if det.abs() < 1e-12 {
        return None;
    }
    let p = Vec2::new((b1 * a22 - b2 * a12) / det, (b2 * a11 - b1 * a21) / det);
    p.is_finite().then_some(p)
}

/// What a detector reported, in the classes fusion uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum BoxKind {
    Person,
    Foot,
    Bed,
    Robot,
}

/// One 2D detection.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Detection {
    pub kind: BoxKind,
    pub score: f64,
    pub bbox: PixelBox,
}

/// Fusion thresholds.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FusionParams {
    /// A foot belongs to a person when the overlap ratio is at least this …
    pub foot_min_overlap: f64,
    /// … and the cosine of the two vanishing-point vectors at least this.
    pub foot_min_cosine: f64,
    /// Box ↔ candidate pairs farther apart on the floor never match.
    pub max_distance_m: f64,
}

impl Default for FusionParams {
    fn default() -> Self {
        Self {
            foot_min_overlap: 0.6,
            foot_min_cosine: 0.95,
            max_distance_m: 1.0,
        }
    }
}

/// An object box with its floor position.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GroundedBox {
    pub class: TrackClass,
    pub score: f64,
    pub bbox: PixelBox,
    pub position: Vec2,
    pub feet: usize,
}

/// Steps 1–2: person (and bed, robot) boxes with floor positions, from
/// their feet when they have any.
#[must_use]
pub fn ground_boxes(
    h: &Projection,
    detections: &[Detection],
    params: &FusionParams,
) -> Vec<GroundedBox> {
    let vz = vanishing_point_z(h);
    let objects: Vec<&Detection> = detections
        .iter()
        .filter(|d| d.kind != BoxKind::Foot && d.bbox.is_valid())
        .collect();
    let mut feet_of: Vec<Vec<Vec2>> = vec![Vec::new(); objects.len()];
    for foot in detections
        .iter()
        .filter(|d| d.kind == BoxKind::Foot && d.bbox.is_valid())
    {
        let mut best: Option<(usize, f64)> = None;
        for (i, o) in objects.iter().enumerate() {
            if o.kind != BoxKind::Person {
                continue;
            }
            let overlap = overlap_ratio(&foot.bbox, &o.bbox);
            let cosine = vz.map_or(1.0, |(vx, vy)| {
                let (fx, fy) = foot.bbox.centroid();
                let (px, py) = o.bbox.centroid();
                let (a, b) = ((fx - vx, fy - vy), (px - vx, py - vy));
                let n = a.0.hypot(a.1) * b.0.hypot(b.1);
                if n > 0.0 {
                    (a.0 * b.0 + a.1 * b.1) / n
                } else {
                    0.0
                }
            });
            if overlap >= params.foot_min_overlap && cosine >= params.foot_min_cosine {
                let score = overlap + cosine;
                if best.is_none_or(|(_, s)| score > s) {
                    best = Some((i, score));
                }
            }
        }
        if let Some((i, _)) = best
            && let Some(p) = ground_position(h, foot.bbox.bottom_center(), 0.0)
        {
            feet_of[i].push(p);
        }
    }
    objects
        .iter()
        .zip(feet_of)
        .filter_map(|(o, feet)| {
            let position = if feet.is_empty() {
                ground_position(h, o.bbox.bottom_center(), 0.0)?
            } else {
                feet.iter().fold(Vec2::default(), |a, &p| a + p) * (1.0 / feet.len() as f64)
            };
            let class = match o.kind {
                BoxKind::Person | BoxKind::Foot => TrackClass::Person,
                BoxKind::Bed => TrackClass::Bed,
                BoxKind::Robot => TrackClass::Robot,
            };
            Some(GroundedBox {
                class,
                score: o.score,
                bbox: o.bbox,
                position,
                feet: feet.len(),
            })
        })
        .collect()
}

/// The image box of a candidate's 3D extent, if it is in front of the camera.
#[must_use]
pub fn project_candidate(camera: &Camera, c: &Candidate) -> Option<PixelBox> {
    let f = Vec2::from_angle(c.yaw_rad) * (c.length_m / 2.0);
    let l = Vec2::from_angle(c.yaw_rad).perp() * (c.width_m / 2.0);
    let mut b = PixelBox {
        x_min: f64::INFINITY,
        y_min: f64::INFINITY,
        x_max: f64::NEG_INFINITY,
        y_max: f64::NEG_INFINITY,
    };
    for corner in [
        c.centroid + f + l,
        c.centroid + f - l,
        c.centroid - f + l,
        c.centroid - f - l,
    ] {
        for z in [0.0, c.z_max_m] {
            let (u, v, _) = camera.project(Vec3::new(corner.x, corner.y, z))?;
            b.x_min = b.x_min.min(u);
            b.y_min = b.y_min.min(v);
            b.x_max = b.x_max.max(u);
            b.y_max = b.y_max.max(v);
        }
    }
    Some(b)
}

/// Step 3: the class each candidate gets from one camera's boxes (`None`
/// where no box matched), with the box's score.
#[must_use]
pub fn classify_candidates(
    camera: &Camera,
    boxes: &[GroundedBox],
    candidates: &[Candidate],
    params: &FusionParams,
) -> Vec<Option<(TrackClass, f64)>> {
    let projected: Vec<Option<PixelBox>> = candidates
        .iter()
        .map(|c| project_candidate(camera, c))
        .collect();
    let costs = CostMatrix::from_fn(boxes.len(), candidates.len(), |i, j| {
        let d = boxes[i].position.distance(candidates[j].position);
        if d > params.max_distance_m {
            return f64::INFINITY;
        }
        let overlap = projected[j].map_or(0.0, |p| overlap_ratio(&boxes[i].bbox, &p));
        (1.0 - overlap) + d
    });
    let mut out = vec![None; candidates.len()];
    for p in assignment::solve(&costs) {
        out[p.col] = Some((boxes[p.row].class, boxes[p.row].score));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Intrinsics;
    use crate::geometry::Iso3;
    use proptest::prelude::*;

    fn camera() -> Camera {
        let body = Iso3::from_xyz_rpy(Vec3::new(0.0, 0.0, 2.4), 0.0, 0.3, 0.2);
        Camera::from_body_pose("cam0", Intrinsics::default_1920x1200(), &body)
    }

    proptest! {
        /// Eq. 4 inverts the projection at the known height.
        #[test]
        fn ground_position_inverts_the_projection(x in 2.0..15.0_f64, y in -4.0..6.0_f64, z in 0.0..1.8_f64) {
            let cam = camera();
            let h = cam.projection_matrix();
            let Some((u, v, _)) = cam.project(Vec3::new(x, y, z)) else { return Ok(()) };
            let p = ground_position(&h, (u, v), z).unwrap();
            prop_assert!((p.x - x).abs() < 1e-6 && (p.y - y).abs() < 1e-6, "{:?} vs {} {}", p, x, y);
        }
    }

    #[test]
    fn vertical_lines_meet_at_the_vanishing_point() {
        let cam = camera();
        let h = cam.projection_matrix();
        let (vx, vy) = vanishing_point_z(&h).unwrap();
        // The image of a vertical pole passes through v_z.
        let (u0, v0, _) = cam.project(Vec3::new(6.0, 1.0, 0.0)).unwrap();
        let (u1, v1, _) = cam.project(Vec3::new(6.0, 1.0, 1.5)).unwrap();
        let cross = (u1 - u0) * (vy - v0) - (v1 - v0) * (vx - u0);
        assert!(cross.abs() / ((u1 - u0).hypot(v1 - v0) * (vx - u0).hypot(vy - v0)) < 1e-9);
    }

    #[test]
    fn feet_ground_a_person_and_overlap_is_by_the_smaller_box() {
        let a = PixelBox {
            x_min: 0.0,
            y_min: 0.0,
            x_max: 10.0,
            y_max: 10.0,
        };
        let b = PixelBox {
            x_min: 5.0,
            y_min: 5.0,
            x_max: 7.0,
            y_max: 7.0,
        };
        assert!((overlap_ratio(&a, &b) - 1.0).abs() < 1e-12);
        let cam = camera();
        let h = cam.projection_matrix();
        // A person standing at (7, 2): box from the floor to 1.75 m, two feet.
        let at = |x: f64, y: f64, z: f64| cam.project(Vec3::new(x, y, z)).unwrap();
        let (l, top, _) = at(7.0, 2.25, 1.75);
        let (r, bottom, _) = at(7.0, 1.75, 0.0);
        let person = PixelBox {
            x_min: l,
            y_min: top,
            x_max: r,
            y_max: bottom,
        };
        let foot = |y: f64| {
            let (fl, ft, _) = at(7.0, y + 0.06, 0.12);
            let (fr, fb, _) = at(7.0, y - 0.06, 0.0);
            Detection {
                kind: BoxKind::Foot,
                score: 0.8,
                bbox: PixelBox {
                    x_min: fl,
                    y_min: ft,
                    x_max: fr,
                    y_max: fb,
                },
            }
        };
        let dets = [
            Detection {
                kind: BoxKind::Person,
                score: 0.9,
                bbox: person,
            },
            foot(2.1),
            foot(1.9),
        ];
        let g = ground_boxes(&h, &dets, &FusionParams::default());
        assert_eq!(g.len(), 1);
        assert_eq!(g[0].feet, 2);
        assert!(
            g[0].position.distance(Vec2::new(7.0, 2.0)) < 0.05,
            "{:?}",
            g[0].position
        );
    }
}
