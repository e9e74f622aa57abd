//! The site: a floor plan (walls, pillars, doorways as gaps between walls, an
//! optional ceiling) and the sensor nodes placed in it. Loaded from a TOML or
//! JSON file, or the built-in hospital hall.

use std::f64::consts::PI;

use corridor_perception::camera::{Camera, Intrinsics};
use corridor_perception::geometry::{Iso3, LidarGeometry, Vec2, Vec3};
use corridor_proto::v1;
use serde::{Deserialize, Serialize};

/// A vertical wall between two floor points.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Wall {
    pub from: [f64; 2],
    pub to: [f64; 2],
    #[serde(default = "default_wall_height_m")]
    pub height_m: f64,
}

/// A round pillar.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Pillar {
    pub center: [f64; 2],
    pub radius_m: f64,
    #[serde(default = "default_wall_height_m")]
    pub height_m: f64,
}

/// An axis-aligned rectangle on the floor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Rect {
    pub min: [f64; 2],
    pub max: [f64; 2],
}

impl Rect {
    #[must_use]
    pub fn contains(&self, p: Vec2) -> bool {
        p.x >= self.min[0] && p.x <= self.max[0] && p.y >= self.min[1] && p.y <= self.max[1]
    }
}

/// A camera on a node, placed relative to the node's LiDAR mount.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraConfig {
    pub id: String,
    /// Yaw relative to the node's heading (left positive).
    pub yaw_offset_rad: f64,
    /// Downward tilt (positive looks down).
    pub pitch_rad: f64,
    /// Height relative to the LiDAR's optical centre.
    #[serde(default = "default_camera_height_offset_m")]
    pub height_offset_m: f64,
    #[serde(default = "Intrinsics::default_1920x1200")]
    pub intrinsics: Intrinsics,
}

/// A sensor node: a LiDAR on a pole or ceiling mount, with cameras.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NodeConfig {
    pub id: String,
    /// Floor position of the mount, `map` frame.
    pub x_m: f64,
    pub y_m: f64,
    /// Heading the node faces (its LiDAR's +x, projected on the floor).
    pub yaw_rad: f64,
    #[serde(default = "default_mount_height_m")]
    pub mount_height_m: f64,
    /// Downward tilt of the LiDAR (positive looks down).
    #[serde(default = "default_pitch_rad")]
    pub pitch_rad: f64,
    /// LiDAR preset (`helios32`, `vlp16`, `os64`).
    #[serde(default = "default_lidar")]
    pub lidar: String,
    #[serde(default = "default_cameras")]
    pub cameras: Vec<CameraConfig>,
}

fn default_wall_height_m() -> f64 {
    3.2
}
fn default_camera_height_offset_m() -> f64 {
    -0.12
}
fn default_mount_height_m() -> f64 {
    2.5
}
fn default_pitch_rad() -> f64 {
    12.0_f64.to_radians()
}
fn default_lidar() -> String {
    "helios32".into()
}
fn default_cameras() -> Vec<CameraConfig> {
    vec![
        CameraConfig {
            id: "cam0".into(),
            yaw_offset_rad: 0.45,
            pitch_rad: 0.30,
            height_offset_m: default_camera_height_offset_m(),
            intrinsics: Intrinsics::default_1920x1200(),
        },
        CameraConfig {
            id: "cam1".into(),
            yaw_offset_rad: -0.45,
            pitch_rad: 0.30,
            height_offset_m: default_camera_height_offset_m(),
            intrinsics: Intrinsics::default_1920x1200(),
        },
    ]
}

impl NodeConfig {
    /// LiDAR frame → the node's ground frame (floor below the mount).
    #[must_use]
    pub fn lidar_to_ground(&self) -> Iso3 {
        Iso3::from_xyz_rpy(
            Vec3::new(0.0, 0.0, self.mount_height_m),
            0.0,
            self.pitch_rad,
            0.0,
        )
    }

    /// Ground frame → `map`.
    #[must_use]
    pub fn ground_to_map(&self) -> Iso3 {
        Iso3::from_xyz_rpy(Vec3::new(self.x_m, self.y_m, 0.0), 0.0, 0.0, self.yaw_rad)
    }

    #[must_use]
    pub fn lidar_to_map(&self) -> Iso3 {
        self.ground_to_map().compose(&self.lidar_to_ground())
    }

    /// The LiDAR's geometry (validated at site load).
    ///
    /// # Panics
    /// Never for a node of a validated [`Site`].
    #[must_use]
    pub fn lidar_geometry(&self) -> LidarGeometry {
        LidarGeometry::preset(&self.lidar).expect("validated at site load")
    }

    /// The node's cameras, placed in `map`.
    #[must_use]
    pub fn cameras(&self) -> Vec<Camera> {
        self.cameras
            .iter()
            .map(|c| {
                let body_to_ground = Iso3::from_xyz_rpy(
                    Vec3::new(0.0, 0.0, self.mount_height_m + c.height_offset_m),
                    0.0,
                    c.pitch_rad,
                    c.yaw_offset_rad,
                );
                Camera::from_body_pose(
                    &c.id,
                    c.intrinsics,
                    &self.ground_to_map().compose(&body_to_ground),
                )
            })
            .collect()
    }

    /// The contract's description of this node.
    #[must_use]
    pub fn description(&self, level_name: &str, frame_period_ns: i64) -> v1::NodeDescription {
        let g = self.lidar_geometry();
        let lidar_to_map = self.lidar_to_map();
        let cameras = self
            .cameras()
            .iter()
            .map(|cam| {
                let k = cam.intrinsics;
                let camera_to_lidar = lidar_to_map.inverse().compose(&cam.optical_to_map);
                v1::CameraCalibration {
                    camera_id: cam.id.clone(),
                    width_px: k.width_px,
                    height_px: k.height_px,
                    fx_px: k.fx_px,
                    fy_px: k.fy_px,
                    cx_px: k.cx_px,
                    cy_px: k.cy_px,
                    distortion: Vec::new(),
                    camera_to_lidar: Some(transform(&camera_to_lidar)),
                    projection_map_to_px: cam
                        .projection_matrix()
                        .iter()
                        .flatten()
                        .copied()
                        .collect(),
                }
            })
            .collect();
        v1::NodeDescription {
            node_id: self.id.clone(),
            level_name: level_name.to_owned(),
            lidar_to_ground: Some(transform(&self.lidar_to_ground())),
            ground_to_map: Some(transform(&self.ground_to_map())),
            lidar: Some(v1::LidarGeometry {
                model: g.model.clone(),
                ring_elevations_rad: g.ring_elevations_rad.clone(),
                horizontal_resolution_rad: g.horizontal_resolution_rad,
                rate_hz: g.rate_hz,
                max_range_m: g.max_range_m,
                min_range_m: g.min_range_m,
            }),
            cameras,
            frame_period_ns,
            description: format!("simulated node at ({:.2}, {:.2})", self.x_m, self.y_m),
        }
    }
}

fn transform(t: &Iso3) -> v1::Transform3 {
    v1::Transform3 {
        row_major: t.to_row_major().to_vec(),
    }
}

/// A floor plan with its sensor nodes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Site {
    #[serde(default = "default_level")]
    pub level_name: String,
    /// Height of a flat ceiling; none for an open hall.
    #[serde(default)]
    pub ceiling_height_m: Option<f64>,
    pub walls: Vec<Wall>,
    #[serde(default)]
    pub pillars: Vec<Pillar>,
    /// Where routes of people, beds and robots may run.
    pub walkable: Vec<Rect>,
    pub nodes: Vec<NodeConfig>,
}

fn default_level() -> String {
    "L1".into()
}

/// Why a site file is unusable.
#[derive(Debug, thiserror::Error)]
pub enum SiteError {
    #[error("cannot parse the site file as {format}: {message}")]
    Parse {
        format: &'static str,
        message: String,
    },
    #[error("reading {path}: {message}")]
    Read { path: String, message: String },
    #[error("site: {0}")]
    Invalid(String),
}

impl Site {
    /// The built-in hospital hall: 26 m × 10 m with a doorway to a side
    /// corridor, two pillars, a 3.2 m ceiling, and two nodes at the hall's
    /// ends facing each other (coverage overlaps in the middle).
    #[must_use]
    pub fn hospital_hall() -> Self {
        let wall = |a: [f64; 2], b: [f64; 2]| Wall {
            from: a,
            to: b,
            height_m: default_wall_height_m(),
        };
        Self {
            level_name: "L1".into(),
            ceiling_height_m: Some(3.2),
            walls: vec![
                wall([0.0, -5.0], [26.0, -5.0]),
                wall([26.0, -5.0], [26.0, 5.0]),
                wall([26.0, 5.0], [13.0, 5.0]),
                // doorway from x = 11 to 13 into a side corridor
                wall([11.0, 5.0], [0.0, 5.0]),
                wall([0.0, 5.0], [0.0, -5.0]),
                wall([11.0, 5.0], [11.0, 9.0]),
                wall([13.0, 5.0], [13.0, 9.0]),
            ],
            pillars: vec![
                Pillar {
                    center: [8.5, 2.2],
                    radius_m: 0.3,
                    height_m: default_wall_height_m(),
                },
                Pillar {
                    center: [17.5, -2.2],
                    radius_m: 0.3,
                    height_m: default_wall_height_m(),
                },
            ],
            walkable: vec![Rect {
                min: [2.5, -4.2],
                max: [23.5, 4.2],
            }],
            nodes: vec![
                NodeConfig {
                    id: "node-a".into(),
                    x_m: 0.4,
                    y_m: -0.6,
                    yaw_rad: 0.0,
                    mount_height_m: default_mount_height_m(),
                    pitch_rad: default_pitch_rad(),
                    lidar: default_lidar(),
                    cameras: default_cameras(),
                },
                NodeConfig {
                    id: "node-b".into(),
                    x_m: 25.6,
                    y_m: 0.6,
                    yaw_rad: PI,
                    mount_height_m: default_mount_height_m(),
                    pitch_rad: default_pitch_rad(),
                    lidar: default_lidar(),
                    cameras: default_cameras(),
                },
            ],
        }
    }

    /// Reads the site file at `path`: JSON if its extension is `json`, TOML
    /// otherwise ([`Site::parse`]).
    ///
    /// # Errors
    /// If the file cannot be read, or as [`Site::parse`].
    pub fn from_file(path: &std::path::Path) -> Result<Self, SiteError> {
        let text = std::fs::read_to_string(path).map_err(|e| SiteError::Read {
            path: path.display().to_string(),
            message: e.to_string(),
        })?;
        Self::parse(&text, path.extension().is_some_and(|e| e == "json"))
    }

    /// Parses a site from TOML (or JSON when `json` is true) and validates it.
    ///
    /// # Errors
    /// On a syntax error or an invalid site, with the reason.
    pub fn parse(text: &str, json: bool) -> Result<Self, SiteError> {
        let site: Self = if json {
            serde_json::from_str(text).map_err(|e| SiteError::Parse {
                format: "JSON",
                message: e.to_string(),
            })?
        } else {
            toml::from_str(text).map_err(|e| SiteError::Parse {
                format: "TOML",
                message: e.to_string(),
            })?
        };
        site.validate()?;
        Ok(site)
    }

    /// Checks finiteness, sizes, presets and unique node ids.
    ///
    /// # Errors
    /// Naming the first problem.
    pub fn validate(&self) -> Result<(), SiteError> {
        let bad = |m: String| Err(SiteError::Invalid(m));
        let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
        for (i, w) in self.walls.iter().enumerate() {
            if !finite(&[w.from[0], w.from[1], w.to[0], w.to[1], w.height_m]) || w.height_m <= 0.0 {
                return bad(format!(
                    "walls[{i}] has a non-finite coordinate or height <= 0"
                ));
            }
        }
        for (i, p) in self.pillars.iter().enumerate() {
            if !finite(&[p.center[0], p.center[1], p.radius_m, p.height_m]) || p.radius_m <= 0.0 {
                return bad(format!(
                    "pillars[{i}] has a non-finite value or radius <= 0"
                ));
            }
        }
        if self.walkable.is_empty() {
            return bad("no walkable area".into());
        }
        for (i, r) in self.walkable.iter().enumerate() {
            if !finite(&[r.min[0], r.min[1], r.max[0], r.max[1]])
                || r.max[0] - r.min[0] < 2.0
                || r.max[1] - r.min[1] < 2.0
            {
                return bad(format!(
                    "walkable[{i}] must be a finite rectangle of at least 2 m x 2 m"
                ));
            }
        }
        if self.nodes.is_empty() {
            return bad("no sensor nodes".into());
        }
        let mut ids = std::collections::HashSet::new();
        for n in &self.nodes {
            if !ids.insert(n.id.as_str()) {
                return bad(format!("node id {} appears twice", n.id));
            }
            let id_ok = !n.id.is_empty()
                && n.id.len() <= 64
                && n.id
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || "_.-".contains(c));
            if !id_ok {
                return bad(format!(
                    "node id `{}` must be 1..64 of [A-Za-z0-9_.-]",
                    n.id
                ));
            }
            if !finite(&[n.x_m, n.y_m, n.yaw_rad, n.mount_height_m, n.pitch_rad])
                || n.mount_height_m <= 0.0
            {
                return bad(format!(
                    "node {}: non-finite pose or mount height <= 0",
                    n.id
                ));
            }
            if LidarGeometry::preset(&n.lidar).is_none() {
                return bad(format!(
                    "node {}: unknown lidar `{}` (one of {:?})",
                    n.id,
                    n.lidar,
                    corridor_perception::geometry::LIDAR_PRESETS
                ));
            }
        }
        if let Some(h) = self.ceiling_height_m
            && !(h.is_finite() && h > 0.0)
        {
            return bad(format!("ceiling height {h} m must be > 0"));
        }
        Ok(())
    }

    /// The floor's bounding box, `([min_x, min_y], [max_x, max_y])` in
    /// metres: its walls, pillars, walkable areas and nodes (finite for a
    /// valid site, which has a walkable area).
    #[must_use]
    pub fn extent_m(&self) -> ([f64; 2], [f64; 2]) {
        let walls = self.walls.iter().flat_map(|w| [w.from, w.to]);
        let pillars = self.pillars.iter().flat_map(|p| {
            let r = p.radius_m;
            [
                [p.center[0] - r, p.center[1] - r],
                [p.center[0] + r, p.center[1] + r],
            ]
        });
        let walkable = self.walkable.iter().flat_map(|r| [r.min, r.max]);
        let nodes = self.nodes.iter().map(|n| [n.x_m, n.y_m]);
        walls.chain(pillars).chain(walkable).chain(nodes).fold(
            ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]),
            |(lo, hi), p| {
                (
                    [lo[0].min(p[0]), lo[1].min(p[1])],
                    [hi[0].max(p[0]), hi[1].max(p[1])],
                )
            },
        )
    }

    /// Distance from a floor point to the nearest pillar surface or wall.
    #[must_use]
    pub fn clearance_m(&self, p: Vec2) -> f64 {
        let walls = self.walls.iter().map(|w| {
            let (a, b) = (Vec2::new(w.from[0], w.from[1]), Vec2::new(w.to[0], w.to[1]));
            segment_distance(p, a, b)
        });
        let pillars = self
            .pillars
            .iter()
            .map(|q| p.distance(Vec2::new(q.center[0], q.center[1])) - q.radius_m);
        walls.chain(pillars).fold(f64::INFINITY, f64::min)
    }

    #[must_use]
    pub fn node(&self, id: &str) -> Option<&NodeConfig> {
        self.nodes.iter().find(|n| n.id == id)
    }
}

/// Distance from `p` to the segment a–b.
#[must_use]
pub fn segment_distance(p: Vec2, a: Vec2, b: Vec2) -> f64 {
    let ab = b - a;
    let len2 = ab.dot(ab);
    let t = if len2 > 0.0 {
        ((p - a).dot(ab) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    p.distance(a + ab * t)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn built_in_hall_is_valid_and_round_trips_through_toml_and_json() {
        let hall = Site::hospital_hall();
        hall.validate().unwrap();
        let toml_text = toml::to_string(&hall).unwrap();
        assert_eq!(Site::parse(&toml_text, false).unwrap(), hall);
        let json_text = serde_json::to_string(&hall).unwrap();
        assert_eq!(Site::parse(&json_text, true).unwrap(), hall);
    }

    #[test]
    fn every_table_of_a_site_refuses_a_key_it_does_not_read() {
        /// JSON pointers to every object in `v` (tables and arrays' tables).
        fn objects(v: &serde_json::Value, at: String, out: &mut Vec<String>) {
            match v {
                serde_json::Value::Object(map) => {
                    out.push(at.clone());
                    for (k, child) in map {
                        objects(child, format!("{at}/{k}"), out);
                    }
                }
                serde_json::Value::Array(items) => {
                    for (i, child) in items.iter().enumerate() {
                        objects(child, format!("{at}/{i}"), out);
                    }
                }
                _ => {}
            }
        }
        let hall = serde_json::to_value(Site::hospital_hall()).unwrap();
        let mut at = Vec::new();
        objects(&hall, String::new(), &mut at);
        // the site, 7 walls, 2 pillars, a walkable area, 2 nodes, their 4
        // cameras and those cameras' intrinsics
        assert_eq!(at.len(), 1 + 7 + 2 + 1 + 2 + 4 + 4, "{at:?}");
        for pointer in &at {
            let mut bad = hall.clone();
            bad.pointer_mut(pointer)
                .and_then(serde_json::Value::as_object_mut)
                .unwrap()
                .insert("misspelt_key".into(), 1.into());
            let Err(e) = Site::parse(&bad.to_string(), true) else {
                panic!("a key added at {pointer:?} was accepted");
            };
            assert!(e.to_string().contains("misspelt_key"), "{pointer}: {e}");
        }
    }

    #[test]
    fn the_three_node_example_is_the_hall_with_a_third_node() {
        let text = include_str!("../../docs/examples/site-three-nodes.toml");
        let mut site = Site::parse(text, false).unwrap();
        let c = site.nodes.pop().unwrap();
        assert_eq!(site, Site::hospital_hall());
        assert_eq!((c.id.as_str(), c.x_m, c.y_m), ("node-c", 13.0, -4.6));
        // the floor's extent: the side corridor's walls reach y = 9
        assert_eq!(site.extent_m(), ([0.0, -5.0], [26.0, 9.0]));
    }

    #[test]
    fn minimal_toml_uses_documented_defaults_and_errors_are_clear() {
        let text = r#"
            walls = [{ from = [0, 0], to = [10, 0] }]
            walkable = [{ min = [1, 1], max = [9, 9] }]
            [[nodes]]
            id = "n1"
            x_m = 0.5
            y_m = 5
            yaw_rad = 0
        "#;
        let site = Site::parse(text, false).unwrap();
        let n = &site.nodes[0];
        assert_eq!((n.lidar.as_str(), n.cameras.len()), ("helios32", 2));
        assert!((n.mount_height_m - 2.5).abs() < 1e-12);
        let err = Site::parse(&text.replace("\"n1\"", "\"bad id\""), false).unwrap_err();
        assert!(err.to_string().contains("must be 1..64"), "{err}");
        let err = Site::parse(&format!("{text}\nlidar = \"hdl64\""), false).unwrap_err();
        assert!(err.to_string().contains("unknown lidar `hdl64`"), "{err}");
        // a misspelt key is named, not left to its default
        for (typo, says) in [
            ("mount_heigth_m = 3.0", "mount_heigth_m"),
            (
                "cameras = [{ id = \"c\", yaw_offset_rad = 0, pitch_rad = 0, fov = 1 }]",
                "fov",
            ),
        ] {
            let err = Site::parse(&format!("{text}\n{typo}"), false).unwrap_err();
            assert!(err.to_string().contains(says), "{typo}: {err}");
        }
        for typo in [
            "ceiling_height = 3.0\n",
            "pillars = [{ center = [5, 5], radius = 0.3 }]\n",
        ] {
            let err = Site::parse(&format!("{typo}{text}"), false).unwrap_err();
            assert!(err.to_string().contains("unknown field"), "{typo}: {err}");
        }
        assert!(matches!(
            Site::parse("walls = 3", false),
            Err(SiteError::Parse { .. })
        ));
    }

    #[test]
    fn node_transforms_put_the_lidar_at_the_mount() {
        let hall = Site::hospital_hall();
        let b = hall.node("node-b").unwrap();
        let o = b.lidar_to_map().apply(Vec3::new(0.0, 0.0, 0.0));
        assert!((o - Vec3::new(25.6, 0.6, 2.5)).norm() < 1e-12);
        // The LiDAR's +x looks down towards -x of the map.
        let f = b.lidar_to_map().apply_vector(Vec3::new(1.0, 0.0, 0.0));
        assert!(f.x < -0.9 && f.z < -0.1);
        let d = b.description("L1", 100_000_000);
        assert_eq!(d.cameras.len(), 2);
        assert_eq!(d.cameras[0].projection_map_to_px.len(), 12);
    }
}
