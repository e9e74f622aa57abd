//! The indoor scene simulator of corridor: a hospital floor plan, moving
//! people and beds, ray-cast LiDAR scans, camera detections and ground truth,
//! all deterministic for a given seed — the ground truth corridor is
//! evaluated against, since the paper's own recordings cannot be reached.
//!
//! - [`site`]: floor plan and sensor nodes (TOML/JSON or the built-in hall);
//! - [`actors`], [`scenario`]: who moves where (the paper's three scenarios);
//! - [`lidar`]: ray-cast scans for the `helios32`, `vlp16` and `os64` presets;
//! - [`detector`]: pinhole cameras and a YOLOv8-like detector model;
//! - [`latency`]: the node → center delay model;
//! - [`render`]: frame k of every sensor, a pure function of the scene;
//! - [`record`], [`pcd`]: MCAP recordings and PCD scans;
//! - [`rng`]: the portable seeded generator everything draws from.

pub mod actors;
pub mod bench;
pub mod detector;
pub mod eval;
pub mod eval_delay;
pub mod eval_segmentation;
pub mod latency;
pub mod lidar;
pub mod paired;
pub mod pcd;
pub mod plot;
pub mod record;
pub mod render;
pub mod rng;
pub mod scenario;
pub mod site;
mod tracker_diag;
