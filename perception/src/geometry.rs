//! Small, exact geometry: vectors, rotations, rigid transforms, poses, and the
//! LiDAR scan geometry as a value.
//!
//! Frames follow REP-103/105: x forward, y left, z up; angles counter-clockwise
//! in radians.

use std::f64::consts::{PI, TAU};
use std::ops::{Add, Mul, Neg, Sub};

/// A point or vector on the floor plane, metres.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct Vec2 {
    pub x: f64,
    pub y: f64,
}

impl Vec2 {
    #[must_use]
    pub const fn new(x: f64, y: f64) -> Self {
        Self { x, y }
    }
    #[must_use]
    pub fn from_angle(angle_rad: f64) -> Self {
        Self::new(angle_rad.cos(), angle_rad.sin())
    }
    #[must_use]
    pub fn dot(self, o: Self) -> f64 {
        self.x * o.x + self.y * o.y
    }
    /// z component of the 3D cross product.
    #[must_use]
    pub fn cross(self, o: Self) -> f64 {
        self.x * o.y - self.y * o.x
    }
    #[must_use]
    pub fn norm(self) -> f64 {
        self.x.hypot(self.y)
    }
    #[must_use]
    pub fn angle(self) -> f64 {
        self.y.atan2(self.x)
    }
    /// Rotated +90°.
    #[must_use]
    pub fn perp(self) -> Self {
        Self::new(-self.y, self.x)
    }
    #[must_use]
    pub fn rotated(self, angle_rad: f64) -> Self {
        let (s, c) = angle_rad.sin_cos();
        Self::new(c * self.x - s * self.y, s * self.x + c * self.y)
    }
    /// Unit vector in the same direction; zero stays zero.
    #[must_use]
    pub fn normalized(self) -> Self {
        let n = self.norm();
        if n > 0.0 { self * (1.0 / n) } else { self }
    }
    #[must_use]
    pub fn distance(self, o: Self) -> f64 {
        (self - o).norm()
    }
    #[must_use]
    pub fn is_finite(self) -> bool {
        self.x.is_finite() && self.y.is_finite()
    }
}

impl Add for Vec2 {
    type Output = Self;
    fn add(self, o: Self) -> Self {
        Self::new(self.x + o.x, self.y + o.y)
    }
}
impl Sub for Vec2 {
    type Output = Self;
    fn sub(self, o: Self) -> Self {
        Self::new(self.x - o.x, self.y - o.y)
    }
}
impl Mul<f64> for Vec2 {
    type Output = Self;
    fn mul(self, k: f64) -> Self {
        Self::new(self.x * k, self.y * k)
    }
}
impl Neg for Vec2 {
    type Output = Self;
    fn neg(self) -> Self {
        Self::new(-self.x, -self.y)
    }
}

/// A point or vector in 3D, metres.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct Vec3 {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

impl Vec3 {
    #[must_use]
    pub const fn new(x: f64, y: f64, z: f64) -> Self {
        Self { x, y, z }
    }
    #[must_use]
    pub fn dot(self, o: Self) -> f64 {
        self.x * o.x + self.y * o.y + self.z * o.z
    }
    #[must_use]
    pub fn cross(self, o: Self) -> Self {
        Self::new(
            self.y * o.z - self.z * o.y,
            self.z * o.x - self.x * o.z,
            self.x * o.y - self.y * o.x,
        )
    }
    #[must_use]
    pub fn norm(self) -> f64 {
        self.dot(self).sqrt()
    }
    #[must_use]
    pub fn xy(self) -> Vec2 {
        Vec2::new(self.x, self.y)
    }
    #[must_use]
    pub fn is_finite(self) -> bool {
        self.x.is_finite() && self.y.is_finite() && self.z.is_finite()
    }
}

impl Add for Vec3 {
    type Output = Self;
    fn add(self, o: Self) -> Self {
        Self::new(self.x + o.x, self.y + o.y, self.z + o.z)
    }
}
impl Sub for Vec3 {
    type Output = Self;
    fn sub(self, o: Self) -> Self {
        Self::new(self.x - o.x, self.y - o.y, self.z - o.z)
    }
}
impl Mul<f64> for Vec3 {
    type Output = Self;
    fn mul(self, k: f64) -> Self {
        Self::new(self.x * k, self.y * k, self.z * k)
    }
}

/// A 3×3 rotation matrix, row-major.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rot3(pub [[f64; 3]; 3]);

impl Rot3 {
    pub const IDENTITY: Self = Self([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]);

    /// Rotation about z (yaw), then y (pitch), then x (roll), applied to
    /// vectors as R = Rz(yaw) · Ry(pitch) · Rx(roll) (the ROS `rpy` order).
    #[must_use]
    pub fn from_rpy(roll_rad: f64, pitch_rad: f64, yaw_rad: f64) -> Self {
        let (sr, cr) = roll_rad.sin_cos();
        let (sp, cp) = pitch_rad.sin_cos();
        let (sy, cy) = yaw_rad.sin_cos();
        Self([
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ])
    }

    #[must_use]
    pub fn transpose(self) -> Self {
        let m = self.0;
        Self([
            [m[0][0], m[1][0], m[2][0]],
            [m[0][1], m[1][1], m[2][1]],
            [m[0][2], m[1][2], m[2][2]],
        ])
    }

    #[must_use]
    pub fn apply(self, v: Vec3) -> Vec3 {
        let m = self.0;
        Vec3::new(
            m[0][0] * v.x + m[0][1] * v.y + m[0][2] * v.z,
            m[1][0] * v.x + m[1][1] * v.y + m[1][2] * v.z,
            m[2][0] * v.x + m[2][1] * v.y + m[2][2] * v.z,
        )
    }

    /// From a quaternion `[x, y, z, w]` (ROS order; normalized here).
    /// `None` when it is zero or not finite.
    #[must_use]
    pub fn from_quaternion(q_xyzw: [f64; 4]) -> Option<Self> {
        let n = q_xyzw.iter().map(|v| v * v).sum::<f64>().sqrt();
        if !n.is_finite() || n < 1e-12 {
            return None;
        }
        let [x, y, z, w] = q_xyzw.map(|v| v / n);
        Some(Self([
            [
                1.0 - 2.0 * (y * y + z * z),
                2.0 * (x * y - z * w),
                2.0 * (x * z + y * w),
            ],
            [
                2.0 * (x * y + z * w),
                1.0 - 2.0 * (x * x + z * z),
                2.0 * (y * z - x * w),
            ],
            [
                2.0 * (x * z - y * w),
                2.0 * (y * z + x * w),
                1.0 - 2.0 * (x * x + y * y),
            ],
        ]))
    }

    /// The unit quaternion `[x, y, z, w]` with w ≥ 0 (Shepperd's method).
    #[must_use]
    pub fn to_quaternion(self) -> [f64; 4] {
        let m = self.0;
        let trace = m[0][0] + m[1][1] + m[2][2];
        let q = if trace > 0.0 {
            let s = (trace + 1.0).sqrt() * 2.0;
            [
                (m[2][1] - m[1][2]) / s,
                (m[0][2] - m[2][0]) / s,
                (m[1][0] - m[0][1]) / s,
                0.25 * s,
            ]
        } else if m[0][0] > m[1][1] && m[0][0] > m[2][2] {
            let s = (1.0 + m[0][0] - m[1][1] - m[2][2]).sqrt() * 2.0;
            [
                0.25 * s,
                (m[0][1] + m[1][0]) / s,
                (m[0][2] + m[2][0]) / s,
                (m[2][1] - m[1][2]) / s,
            ]
        } else if m[1][1] > m[2][2] {
            let s = (1.0 + m[1][1] - m[0][0] - m[2][2]).sqrt() * 2.0;
            [
                (m[0][1] + m[1][0]) / s,
                0.25 * s,
                (m[1][2] + m[2][1]) / s,
                (m[0][2] - m[2][0]) / s,
            ]
        } else {
            let s = (1.0 + m[2][2] - m[0][0] - m[1][1]).sqrt() * 2.0;
            [
                (m[0][2] + m[2][0]) / s,
                (m[1][2] + m[2][1]) / s,
                0.25 * s,
                (m[1][0] - m[0][1]) / s,
            ]
        };
        if q[3] < 0.0 { q.map(|v| -v) } else { q }
    }

    #[must_use]
    pub fn compose(self, o: Self) -> Self {
        let (a, b) = (self.0, o.0);
        let mut m = [[0.0; 3]; 3];
        for (i, row) in m.iter_mut().enumerate() {
            for (j, cell) in row.iter_mut().enumerate() {
                *cell = (0..3).map(|k| a[i][k] * b[k][j]).sum();
            }
        }
        Self(m)
    }
}

/// A rigid transform p_parent = R · p_child + t.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Iso3 {
    pub rotation: Rot3,
    pub translation: Vec3,
}

impl Iso3 {
    pub const IDENTITY: Self = Self {
        rotation: Rot3::IDENTITY,
        translation: Vec3::new(0.0, 0.0, 0.0),
    };

    #[must_use]
    pub fn from_xyz_rpy(translation: Vec3, roll_rad: f64, pitch_rad: f64, yaw_rad: f64) -> Self {
        Self {
            rotation: Rot3::from_rpy(roll_rad, pitch_rad, yaw_rad),
            translation,
        }
    }

    #[must_use]
    pub fn apply(&self, p: Vec3) -> Vec3 {
        self.rotation.apply(p) + self.translation
    }

    /// Rotates a direction (no translation).
    #[must_use]
    pub fn apply_vector(&self, v: Vec3) -> Vec3 {
        self.rotation.apply(v)
    }

    /// `self ∘ child`: first `child`, then `self`.
    #[must_use]
    pub fn compose(&self, child: &Self) -> Self {
        Self {
            rotation: self.rotation.compose(child.rotation),
            translation: self.apply(child.translation),
        }
    }

    #[must_use]
    pub fn inverse(&self) -> Self {
        let rt = self.rotation.transpose();
        let t = rt.apply(self.translation);
        Self {
            rotation: rt,
            translation: Vec3::new(-t.x, -t.y, -t.z),
        }
    }

    /// The 4×4 homogeneous matrix, row-major (the contract's `Transform3`).
    #[must_use]
    pub fn to_row_major(&self) -> [f64; 16] {
        let r = self.rotation.0;
        let t = self.translation;
        [
            r[0][0], r[0][1], r[0][2], t.x, r[1][0], r[1][1], r[1][2], t.y, r[2][0], r[2][1],
            r[2][2], t.z, 0.0, 0.0, 0.0, 1.0,
        ]
    }

    /// From a 4×4 row-major matrix; `None` unless it has 16 finite values, a
    /// last row of 0 0 0 1 and an orthonormal, right-handed rotation (to 1e-6).
    #[must_use]
    pub fn from_row_major(m: &[f64]) -> Option<Self> {
        if m.len() != 16 || m.iter().any(|v| !v.is_finite()) {
            return None;
        }
        let last_row_ok = m[12].abs() < 1e-9
            && m[13].abs() < 1e-9
            && m[14].abs() < 1e-9
            && (m[15] - 1.0).abs() < 1e-9;
        if !last_row_ok {
            return None;
        }
        let rotation = Rot3([[m[0], m[1], m[2]], [m[4], m[5], m[6]], [m[8], m[9], m[10]]]);
        let should_be_identity = rotation.compose(rotation.transpose()).0;
        for (i, row) in should_be_identity.iter().enumerate() {
            for (j, v) in row.iter().enumerate() {
                let want = if i == j { 1.0 } else { 0.0 };
                if (v - want).abs() > 1e-6 {
                    return None;
                }
            }
        }
        let r = rotation.0;
        let det = r[0][0] * (r[1][1] * r[2][2] - r[1][2] * r[2][1])
            - r[0][1] * (r[1][0] * r[2][2] - r[1][2] * r[2][0])
            + r[0][2] * (r[1][0] * r[2][1] - r[1][1] * r[2][0]);
        if det < 0.0 {
            return None;
        }
        Some(Self {
            rotation,
            translation: Vec3::new(m[3], m[7], m[11]),
        })
    }
}

/// A planar pose in the `map` frame.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Pose2 {
    pub x_m: f64,
    pub y_m: f64,
    pub yaw_rad: f64,
}

impl Pose2 {
    #[must_use]
    pub fn position(&self) -> Vec2 {
        Vec2::new(self.x_m, self.y_m)
    }
}

/// Wraps an angle to (-π, π].
#[must_use]
pub fn wrap_angle(a_rad: f64) -> f64 {
    let mut a = (a_rad + PI).rem_euclid(TAU) - PI;
    if a <= -PI {
        a += TAU;
    }
    a
}

/// The scan geometry of a rotating LiDAR, described once as a value and
/// shared by the simulator, the clustering and the uplink's `LidarGeometry`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LidarGeometry {
    /// Preset or product name.
    pub model: String,
    /// Elevation of each ring above the sensor's xy plane, by ring index.
    pub ring_elevations_rad: Vec<f64>,
    /// Azimuth step between consecutive firings of a ring.
    pub horizontal_resolution_rad: f64,
    pub rate_hz: f64,
    pub max_range_m: f64,
    pub min_range_m: f64,
}

/// Names of the built-in LiDAR presets.
pub const LIDAR_PRESETS: [&str; 3] = ["helios32", "vlp16", "os64"];

impl LidarGeometry {
    /// RoboSense Helios-1615 class (the paper's sensor): 32 rings, non-uniform
    /// vertical angles from −16° to +15°, dense around the horizon; 0.2° at
    /// 10 Hz (1800 columns). The ring table approximates the product's
    /// published layout: 1° steps from −16° to −8°, 0.5°… spacing near the
    /// horizon, coarser steps up to +15°.
    #[must_use]
    pub fn helios32() -> Self {
        let deg = [
            -16.0, -15.0, -14.0, -13.0, -12.0, -11.0, -10.0, -9.0, -8.0, -7.0, -6.0, -5.33, -4.67,
            -4.0, -3.33, -2.67, -2.0, -1.33, -0.67, 0.0, 0.67, 1.33, 2.0, 3.0, 4.0, 5.0, 6.5, 8.0,
            9.5, 11.0, 13.0, 15.0,
        ];
        Self {
            model: "helios32".into(),
            ring_elevations_rad: deg.iter().map(|d: &f64| d.to_radians()).collect(),
            horizontal_resolution_rad: 0.2_f64.to_radians(),
            rate_hz: 10.0,
            max_range_m: 150.0,
            min_range_m: 0.2,
        }
    }

    /// Velodyne VLP-16: 16 rings, ±15° at 2° spacing, 0.2° at 10 Hz. Ring
    /// index is elevation order (−15° first), not the firing order.
    #[must_use]
    pub fn vlp16() -> Self {
        Self {
            model: "vlp16".into(),
            ring_elevations_rad: (0..16)
                .map(|i| (-15.0 + 2.0 * f64::from(i)).to_radians())
                .collect(),
            horizontal_resolution_rad: 0.2_f64.to_radians(),
            rate_hz: 10.0,
            max_range_m: 100.0,
            min_range_m: 0.5,
        }
    }

    /// Ouster OS1-64 class: 64 uniform rings over ±16.6°, 2048 columns at
    /// 10 Hz.
    #[must_use]
    pub fn os64() -> Self {
        Self {
            model: "os64".into(),
            ring_elevations_rad: (0..64)
                .map(|i| (-16.6 + 33.2 * f64::from(i) / 63.0).to_radians())
                .collect(),
            horizontal_resolution_rad: TAU / 2048.0,
            rate_hz: 10.0,
            max_range_m: 120.0,
            min_range_m: 0.3,
        }
    }

    /// A preset by name (see [`LIDAR_PRESETS`]).
    #[must_use]
    pub fn preset(name: &str) -> Option<Self> {
        match name {
            "helios32" => Some(Self::helios32()),
            "vlp16" => Some(Self::vlp16()),
            "os64" => Some(Self::os64()),
            _ => None,
        }
    }

    #[must_use]
    pub fn rings(&self) -> usize {
        self.ring_elevations_rad.len()
    }

    /// Firings per ring and revolution.
    #[must_use]
    pub fn columns(&self) -> usize {
        (TAU / self.horizontal_resolution_rad).round() as usize
    }

    /// Points in a full scan with a return on every ray.
    #[must_use]
    pub fn points_per_scan(&self) -> usize {
        self.rings() * self.columns()
    }

    /// Gap between `ring`'s elevation and the nearest other ring's: the local
    /// vertical resolution Δθ (non-uniform for the Helios).
    #[must_use]
    pub fn ring_spacing_rad(&self, ring: usize) -> f64 {
        let e = self.ring_elevations_rad[ring];
        self.ring_elevations_rad
            .iter()
            .enumerate()
            .filter(|&(i, _)| i != ring)
            .map(|(_, o)| (o - e).abs())
            .fold(f64::INFINITY, f64::min)
    }

    /// Checks that the geometry is usable.
    ///
    /// # Errors
    /// A message naming the first problem.
    pub fn validate(&self) -> Result<(), String> {
        if self.ring_elevations_rad.is_empty() || self.ring_elevations_rad.len() > 256 {
            return Err(format!(
                "{} rings: need 1..=256",
                self.ring_elevations_rad.len()
            ));
        }
        if let Some(e) = self
            .ring_elevations_rad
            .iter()
            .find(|e| !e.is_finite() || e.abs() >= PI / 2.0)
        {
            return Err(format!("ring elevation {e} rad is not in (-pi/2, pi/2)"));
        }
        let r = self.horizontal_resolution_rad;
        if !(r.is_finite() && r > 1e-4 && r < 0.5) {
            return Err(format!(
                "horizontal resolution {r} rad is not in (1e-4, 0.5)"
            ));
        }
        if !(self.rate_hz.is_finite() && self.rate_hz > 0.0 && self.rate_hz <= 100.0) {
            return Err(format!("rate {} Hz is not in (0, 100]", self.rate_hz));
        }
        if !(self.min_range_m.is_finite()
            && self.max_range_m.is_finite()
            && 0.0 <= self.min_range_m
            && self.min_range_m < self.max_range_m)
        {
            return Err(format!(
                "range limits [{}, {}] m are not 0 <= min < max",
                self.min_range_m, self.max_range_m
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use std::f64::consts::FRAC_PI_4;

    #[test]
    fn presets_have_their_published_shape() {
        let h = LidarGeometry::helios32();
        assert_eq!(
            (h.rings(), h.columns(), h.points_per_scan()),
            (32, 1800, 57_600)
        );
        assert!((h.ring_elevations_rad[0].to_degrees() + 16.0).abs() < 1e-9);
        assert!((h.ring_elevations_rad[31].to_degrees() - 15.0).abs() < 1e-9);
        assert!(h.ring_elevations_rad.windows(2).all(|w| w[0] < w[1]));
        let v = LidarGeometry::vlp16();
        assert_eq!((v.rings(), v.columns()), (16, 1800));
        assert!((v.ring_spacing_rad(3).to_degrees() - 2.0).abs() < 1e-9);
        assert_eq!(LidarGeometry::os64().rings(), 64);
        for name in LIDAR_PRESETS {
            LidarGeometry::preset(name).unwrap().validate().unwrap();
        }
        assert!(LidarGeometry::preset("hdl64").is_none());
    }

    #[test]
    fn quaternion_conventions_match_ros() {
        // A quarter turn about z: q = (0, 0, sin 45°, cos 45°).
        let q = [0.0, 0.0, FRAC_PI_4.sin(), FRAC_PI_4.cos()];
        let r = Rot3::from_quaternion(q).unwrap();
        let v = r.apply(Vec3::new(1.0, 0.0, 0.0));
        assert!((v - Vec3::new(0.0, 1.0, 0.0)).norm() < 1e-12);
        assert!(Rot3::from_quaternion([0.0; 4]).is_none());
        assert!(Rot3::from_quaternion([f64::NAN, 0.0, 0.0, 1.0]).is_none());
        // The half turn (trace −1) takes a non-trace branch.
        let half = Rot3::from_rpy(0.0, 0.0, PI).to_quaternion();
        assert!((half[2].abs() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn invalid_geometry_is_named() {
        let mut g = LidarGeometry::vlp16();
        g.horizontal_resolution_rad = f64::NAN;
        assert!(g.validate().unwrap_err().contains("horizontal resolution"));
    }

    #[test]
    fn transform_row_major_round_trip_and_rejects_garbage() {
        let t = Iso3::from_xyz_rpy(Vec3::new(1.0, -2.0, 2.5), 0.1, -0.2, 2.0);
        let back = Iso3::from_row_major(&t.to_row_major()).unwrap();
        for (a, b) in t.to_row_major().iter().zip(back.to_row_major()) {
            assert!((a - b).abs() < 1e-12);
        }
        let mut m = t.to_row_major();
        m[0] = 2.0;
        assert!(Iso3::from_row_major(&m).is_none());
        assert!(Iso3::from_row_major(&m[..15]).is_none());
    }

    proptest! {
        #[test]
        fn inverse_undoes_the_transform(
            x in -50.0..50.0_f64, y in -50.0..50.0_f64, z in -5.0..5.0_f64,
            r in -3.0..3.0_f64, p in -1.5..1.5_f64, w in -3.0..3.0_f64,
            px in -20.0..20.0_f64, py in -20.0..20.0_f64, pz in -20.0..20.0_f64,
        ) {
            let t = Iso3::from_xyz_rpy(Vec3::new(x, y, z), r, p, w);
            let q = Vec3::new(px, py, pz);
            let back = t.inverse().apply(t.apply(q));
            prop_assert!((back - q).norm() < 1e-9);
            let c = t.compose(&t.inverse()).apply(q);
            prop_assert!((c - q).norm() < 1e-9);
        }

        #[test]
        fn quaternions_round_trip_every_rotation(r in -3.1..3.1_f64, p in -1.5..1.5_f64, w in -3.1..3.1_f64) {
            let rot = Rot3::from_rpy(r, p, w);
            let q = rot.to_quaternion();
            prop_assert!((q.iter().map(|v| v * v).sum::<f64>() - 1.0).abs() < 1e-12);
            prop_assert!(q[3] >= 0.0);
            let back = Rot3::from_quaternion(q).unwrap();
            for i in 0..3 {
                for j in 0..3 {
                    prop_assert!((back.0[i][j] - rot.0[i][j]).abs() < 1e-12);
                }
            }
        }

        #[test]
        fn wrap_angle_is_in_range_and_equivalent(a in -100.0..100.0_f64) {
            let w = wrap_angle(a);
            prop_assert!(w > -PI && w <= PI);
            prop_assert!(((a - w) / TAU - ((a - w) / TAU).round()).abs() < 1e-9);
        }
    }
}
