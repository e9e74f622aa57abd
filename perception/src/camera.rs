//! Pinhole cameras: intrinsics, placement, and the paper's 3×4 projection
//! H = K [R | t] from `map` points to pixels.

use crate::geometry::{Iso3, Rot3, Vec3};

/// Pinhole intrinsics (images rectified: no distortion).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Intrinsics {
    pub width_px: u32,
    pub height_px: u32,
    pub fx_px: f64,
    pub fy_px: f64,
    pub cx_px: f64,
    pub cy_px: f64,
}

impl Intrinsics {
    /// A camera of the paper's class: 1920×1200 global shutter, ~82° wide.
    #[must_use]
    pub fn default_1920x1200() -> Self {
        Self {
            width_px: 1920,
            height_px: 1200,
            fx_px: 1100.0,
            fy_px: 1100.0,
            cx_px: 960.0,
            cy_px: 600.0,
        }
    }
}

/// Lens distortion of a raw image, in the OpenCV / ROS model: radial
/// (k1, k2, k3 over 1 + k4 r² + k5 r⁴ + k6 r⁶) and tangential (p1, p2) terms
/// on normalized image coordinates. Boxes a detector draws on raw images are
/// undistorted before ground-contact fusion, which assumes a pinhole.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Distortion {
    /// k1 … k6.
    pub k: [f64; 6],
    /// p1, p2.
    pub p: [f64; 2],
}

impl Distortion {
    /// From a ROS `CameraInfo`'s `distortion_model` and `D`: `plumb_bob`
    /// (k1 k2 p1 p2 k3) or `rational_polynomial` (… k4 k5 k6). `None` when
    /// every coefficient is 0 (or `D` is empty).
    ///
    /// # Errors
    /// Another model with non-zero coefficients (fisheye `equidistant` is not
    /// handled), or a wrong count or non-finite value.
    pub fn from_ros(model: &str, d: &[f64]) -> Result<Option<Self>, String> {
        if d.iter().all(|v| *v == 0.0) {
            return Ok(None);
        }
        if !d.iter().all(|v| v.is_finite()) {
            return Err(format!("distortion {d:?} is not finite"));
        }
        let n = match model {
            "plumb_bob" => 5,
            "rational_polynomial" => 8,
            other => {
                return Err(format!(
                    "distortion model `{other}` is not supported (plumb_bob, rational_polynomial)"
                ));
            }
        };
        if d.len() < n {
            return Err(format!("{model} needs {n} coefficients, D has {}", d.len()));
        }
        let g = |i: usize| d.get(i).copied().unwrap_or(0.0);
        Ok(Some(Self {
            k: [g(0), g(1), g(4), g(5), g(6), g(7)],
            p: [g(2), g(3)],
        }))
    }

    /// Where the ideal normalized point (x, y) appears in the raw image.
    #[must_use]
    pub fn distort(&self, x: f64, y: f64) -> (f64, f64) {
        let [k1, k2, k3, k4, k5, k6] = self.k;
        let [p1, p2] = self.p;
        let r2 = x * x + y * y;
        let radial =
            (1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1.0 + r2 * (k4 + r2 * (k5 + r2 * k6)));
        (
            x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
            y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
        )
    }

    /// The ideal pixel of raw pixel (u, v): the inverse of [`Self::distort`]
    /// by Newton's method (numeric Jacobian), from the raw point.
    #[must_use]
    pub fn undistort_px(&self, k: &Intrinsics, u: f64, v: f64) -> (f64, f64) {
        let (xd, yd) = ((u - k.cx_px) / k.fx_px, (v - k.cy_px) / k.fy_px);
        let (mut x, mut y) = (xd, yd);
        const H: f64 = 1e-7;
        for _ in 0..20 {
            let (fx, fy) = self.distort(x, y);
            let (ex, ey) = (fx - xd, fy - yd);
            if ex.abs().max(ey.abs()) < 1e-14 {
                break;
            }
            let (ax, ay) = self.distort(x + H, y);
            let (bx, by) = self.distort(x, y + H);
            let (j11, j21, j12, j22) = ((ax - fx) / H, (ay - fy) / H, (bx - fx) / H, (by - fy) / H);
            let det = j11 * j22 - j12 * j21;
            if det.abs() < 1e-12 {
                break;
            }
            x -= (j22 * ex - j12 * ey) / det;
            y -= (j11 * ey - j21 * ex) / det;
        }
        (x * k.fx_px + k.cx_px, y * k.fy_px + k.cy_px)
    }

    /// The ideal-image box around a raw-image box `[x_min, y_min, x_max,
    /// y_max]`: its corners and edge midpoints undistorted, bounded.
    #[must_use]
    pub fn undistort_box(&self, k: &Intrinsics, b: [f64; 4]) -> [f64; 4] {
        let [x0, y0, x1, y1] = b;
        let (xm, ym) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
        let pts = [
            (x0, y0),
            (xm, y0),
            (x1, y0),
            (x1, ym),
            (x1, y1),
            (xm, y1),
            (x0, y1),
            (x0, ym),
        ];
        let mut out = [
            f64::INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NEG_INFINITY,
        ];
        for (u, v) in pts {
            let (u, v) = self.undistort_px(k, u, v);
            out = [out[0].min(u), out[1].min(v), out[2].max(u), out[3].max(v)];
        }
        out
    }
}

/// Rotation from a camera's optical frame (x right, y down, z forward) to
/// its body frame (x forward, y left, z up).
pub const OPTICAL_TO_BODY: Rot3 = Rot3([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]);

/// A placed pinhole camera.
#[derive(Debug, Clone, PartialEq)]
pub struct Camera {
    pub id: String,
    pub intrinsics: Intrinsics,
    /// Optical frame → `map`.
    pub optical_to_map: Iso3,
}

/// Smallest depth in front of the camera that projects.
pub const MIN_DEPTH_M: f64 = 0.05;

impl Camera {
    /// A camera whose body frame sits at `body_to_map` (x forward).
    #[must_use]
    pub fn from_body_pose(id: &str, intrinsics: Intrinsics, body_to_map: &Iso3) -> Self {
        let optical_to_body = Iso3 {
            rotation: OPTICAL_TO_BODY,
            translation: Vec3::new(0.0, 0.0, 0.0),
        };
        Self {
            id: id.to_owned(),
            intrinsics,
            optical_to_map: body_to_map.compose(&optical_to_body),
        }
    }

    /// H = K [R | t] with (R, t) the map → optical transform: homogeneous
    /// `map` point (x, y, z, 1) → homogeneous pixel (u·w, v·w, w).
    #[must_use]
    pub fn projection_matrix(&self) -> [[f64; 4]; 3] {
        let m = self.optical_to_map.inverse();
        let r = m.rotation.0;
        let t = m.translation;
        let k = &self.intrinsics;
        let rt = [
            [r[0][0], r[0][1], r[0][2], t.x],
            [r[1][0], r[1][1], r[1][2], t.y],
            [r[2][0], r[2][1], r[2][2], t.z],
        ];
        let mut h = [[0.0; 4]; 3];
        for j in 0..4 {
            h[0][j] = k.fx_px * rt[0][j] + k.cx_px * rt[2][j];
            h[1][j] = k.fy_px * rt[1][j] + k.cy_px * rt[2][j];
            h[2][j] = rt[2][j];
        }
        h
    }

    /// Pixel (u, v) and depth of a `map` point, or `None` behind the camera.
    /// The pixel may lie outside the image.
    #[must_use]
    pub fn project(&self, p_map: Vec3) -> Option<(f64, f64, f64)> {
        let p = self.optical_to_map.inverse().apply(p_map);
        if p.z < MIN_DEPTH_M {
            return None;
        }
        let k = &self.intrinsics;
        Some((
            k.fx_px * p.x / p.z + k.cx_px,
            k.fy_px * p.y / p.z + k.cy_px,
            p.z,
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn undistortion_inverts_distortion_across_the_image() {
        let k = Intrinsics::default_1920x1200();
        // A wide lens's plumb_bob (k1 k2 p1 p2 k3) and a rational one.
        for (model, d) in [
            ("plumb_bob", vec![-0.28, 0.07, 0.001, -0.0005, -0.008]),
            (
                "rational_polynomial",
                vec![0.4, -0.1, 0.0008, 0.0002, 0.01, 0.75, -0.05, 0.02],
            ),
        ] {
            let dist = Distortion::from_ros(model, &d).unwrap().unwrap();
            for (u, v) in [
                (960.0, 600.0),
                (100.0, 80.0),
                (1850.0, 1150.0),
                (1500.0, 300.0),
            ] {
                let (x, y) = ((u - k.cx_px) / k.fx_px, (v - k.cy_px) / k.fy_px);
                let (xd, yd) = dist.distort(x, y);
                let (ru, rv) = (xd * k.fx_px + k.cx_px, yd * k.fy_px + k.cy_px);
                let (bu, bv) = dist.undistort_px(&k, ru, rv);
                assert!(
                    (bu - u).abs() < 1e-6 && (bv - v).abs() < 1e-6,
                    "{model} ({u}, {v}) -> ({bu}, {bv})"
                );
            }
            let b = dist.undistort_box(&k, [100.0, 100.0, 300.0, 500.0]);
            assert!(b[0] < b[2] && b[1] < b[3]);
        }
        assert_eq!(Distortion::from_ros("plumb_bob", &[0.0; 5]).unwrap(), None);
        assert_eq!(Distortion::from_ros("plumb_bob", &[]).unwrap(), None);
        assert!(Distortion::from_ros("equidistant", &[0.1, 0.0, 0.0, 0.0]).is_err());
        assert!(Distortion::from_ros("plumb_bob", &[0.1, 0.2]).is_err());
    }

    #[test]
    fn projection_matrix_agrees_with_project() {
        let body = Iso3::from_xyz_rpy(Vec3::new(1.0, 2.0, 2.4), 0.0, 0.3, 0.5);
        let cam = Camera::from_body_pose("cam0", Intrinsics::default_1920x1200(), &body);
        let h = cam.projection_matrix();
        for p in [
            Vec3::new(6.0, 4.0, 0.0),
            Vec3::new(5.0, 2.0, 1.7),
            Vec3::new(9.0, 6.5, 0.3),
        ] {
            let (u, v, _) = cam.project(p).unwrap();
            let w = h[2][0] * p.x + h[2][1] * p.y + h[2][2] * p.z + h[2][3];
            let hu = (h[0][0] * p.x + h[0][1] * p.y + h[0][2] * p.z + h[0][3]) / w;
            let hv = (h[1][0] * p.x + h[1][1] * p.y + h[1][2] * p.z + h[1][3]) / w;
            assert!((u - hu).abs() < 1e-9 && (v - hv).abs() < 1e-9);
        }
        // Straight ahead projects to the principal point; behind does not project.
        let level = Camera::from_body_pose("c", Intrinsics::default_1920x1200(), &Iso3::IDENTITY);
        let (u, v, d) = level.project(Vec3::new(5.0, 0.0, 0.0)).unwrap();
        assert!((u - 960.0).abs() < 1e-9 && (v - 600.0).abs() < 1e-9 && (d - 5.0).abs() < 1e-12);
        // Left of the camera is left in the image, up is up.
        let (u, v, _) = level.project(Vec3::new(5.0, 1.0, 1.0)).unwrap();
        assert!(u < 960.0 && v < 600.0);
        assert!(level.project(Vec3::new(-5.0, 0.0, 0.0)).is_none());
    }
}
