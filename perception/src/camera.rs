//! Pinhole cameras: intrinsics, placement, and the paper's 3×4 projection
//! H = K [R | t] from `map` points to pixels.

use crate::geometry::{Iso3, Rot3, Vec3};

/// Pinhole intrinsics (images rectified: no distortion).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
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
