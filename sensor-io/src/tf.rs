//! A transform tree from `/tf_static` and `/tf`: the pose of any frame in
//! any ancestor frame, as `tf2` looks it up for fixed sensor mounts.
//!
//! Static transforms hold at all times; a dynamic edge takes its sample
//! nearest the asked instant (sensor nodes are bolted to walls: their /tf
//! edges, if any, barely move, and interpolation would add nothing).

use std::collections::HashMap;

use corridor_perception::geometry::{Iso3, Rot3, Vec3};

use crate::msgs::Transform;

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TfError {
    #[error(
        "no transform from `{from}` to `{to}`: the chain stops at `{stuck}` (known frames: {known})"
    )]
    NoPath {
        from: String,
        to: String,
        stuck: String,
        known: String,
    },
    #[error("transform {parent} → {child} has an invalid rotation {rotation:?}")]
    BadRotation {
        parent: String,
        child: String,
        rotation: [f64; 4],
    },
    #[error("the frames form a loop at `{0}`")]
    Loop(String),
}

#[derive(Debug, Clone)]
struct Edge {
    parent: String,
    /// (stamp, child → parent); one sample for static edges.
    samples: Vec<(i64, Iso3)>,
    is_static: bool,
}

/// Child frame → its parent edge.
#[derive(Debug, Clone, Default)]
pub struct TfTree {
    edges: HashMap<String, Edge>,
}

fn strip(frame: &str) -> &str {
    frame.trim_start_matches('/')
}

impl TfTree {
    /// Adds transforms from `/tf_static` (`is_static`) or `/tf`.
    ///
    /// # Errors
    /// When a rotation is not a quaternion.
    pub fn add(&mut self, transforms: &[Transform], is_static: bool) -> Result<(), TfError> {
        for t in transforms {
            let rotation =
                Rot3::from_quaternion(t.rotation).ok_or_else(|| TfError::BadRotation {
                    parent: t.parent.clone(),
                    child: t.child.clone(),
                    rotation: t.rotation,
                })?;
            let [x, y, z] = t.translation_m;
            let iso = Iso3 {
                rotation,
                translation: Vec3::new(x, y, z),
            };
            let child = strip(&t.child).to_owned();
            let edge = self.edges.entry(child).or_insert_with(|| Edge {
                parent: strip(&t.parent).to_owned(),
                samples: Vec::new(),
                is_static,
            });
            // A static edge is the latest published; a re-parented frame follows its newest parent.
            if is_static || edge.parent != strip(&t.parent) {
                edge.samples.clear();
                edge.parent = strip(&t.parent).to_owned();
                edge.is_static = is_static;
            }
            if !edge.is_static || edge.samples.is_empty() {
                edge.samples.push((t.stamp_ns, iso));
            }
        }
        Ok(())
    }

    /// Every frame that appears in the tree.
    #[must_use]
    pub fn frames(&self) -> Vec<String> {
        let mut f: Vec<String> = self
            .edges
            .iter()
            .flat_map(|(c, e)| [c.clone(), e.parent.clone()])
            .collect();
        f.sort();
        f.dedup();
        f
    }

    /// The pose of `from` in `to` (p_to = T · p_from) at `at_ns`; `to` must
    /// be an ancestor of `from`.
    ///
    /// # Errors
    /// When the chain from `from` never reaches `to`.
    pub fn lookup(&self, to: &str, from: &str, at_ns: i64) -> Result<Iso3, TfError> {
        let (to, from) = (strip(to), strip(from));
        let mut pose = Iso3::IDENTITY;
        let mut frame = from.to_owned();
        for _ in 0..=self.edges.len() {
            if frame == to {
                return Ok(pose);
            }
            let Some(edge) = self.edges.get(&frame) else {
                return Err(TfError::NoPath {
                    from: from.to_owned(),
                    to: to.to_owned(),
                    stuck: frame,
                    known: self.frames().join(", "),
                });
            };
            let nearest = edge
                .samples
                .iter()
                .min_by_key(|(t, _)| t.abs_diff(at_ns))
                .map_or(Iso3::IDENTITY, |(_, iso)| *iso);
            pose = nearest.compose(&pose);
            frame.clone_from(&edge.parent);
        }
        Err(TfError::Loop(frame))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn t(parent: &str, child: &str, stamp_ns: i64, xyz: [f64; 3], yaw_rad: f64) -> Transform {
        Transform {
            stamp_ns,
            parent: parent.into(),
            child: child.into(),
            translation_m: xyz,
            rotation: Rot3::from_rpy(0.0, 0.0, yaw_rad).to_quaternion(),
        }
    }

    #[test]
    fn chains_compose_and_dynamic_edges_take_the_nearest_sample() {
        let mut tree = TfTree::default();
        tree.add(
            &[
                t(
                    "map",
                    "base",
                    0,
                    [1.0, 2.0, 0.0],
                    std::f64::consts::FRAC_PI_2,
                ),
                t("/base", "lidar", 0, [0.5, 0.0, 2.0], 0.0),
            ],
            true,
        )
        .unwrap();
        let p = tree
            .lookup("map", "lidar", 0)
            .unwrap()
            .apply(Vec3::new(1.0, 0.0, 0.0));
        // lidar x=1 → base (1.5, 0, 2) → map: rotate 90° → (0, 1.5, 2) + (1, 2, 0)
        assert!((p - Vec3::new(1.0, 3.5, 2.0)).norm() < 1e-12, "{p:?}");
        tree.add(
            &[
                t("odom", "robot", 100, [1.0, 0.0, 0.0], 0.0),
                t("odom", "robot", 200, [2.0, 0.0, 0.0], 0.0),
            ],
            false,
        )
        .unwrap();
        let at = |ns| tree.lookup("odom", "robot", ns).unwrap().translation.x;
        assert!((at(120) - 1.0).abs() < 1e-12 && (at(190) - 2.0).abs() < 1e-12);
        let e = tree.lookup("map", "robot", 0).unwrap_err().to_string();
        assert!(e.contains("stops at `odom`") && e.contains("lidar"), "{e}");
        let mut bad = t("a", "b", 0, [0.0; 3], 0.0);
        bad.rotation = [0.0; 4];
        assert!(tree.add(&[bad], true).is_err());
    }
}
