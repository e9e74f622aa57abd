//! Real sensor data in: ROS 1 bags and ROS 2 bags (MCAP or sqlite3 storage)
//! read through one [`bag::Bag`], their messages decoded by the definitions
//! stored with them ([`msgdef`], [`decode`]), and typed views of the
//! messages corridor uses ([`msgs`]: PointCloud2, CameraInfo, tf, 2D
//! detections).
//!
//! No async and no network: a bag is a file, read piece by piece.

pub mod bag;
pub mod builtin;
pub mod decode;
pub mod labels;
pub mod lidar;
pub mod msgdef;
pub mod msgs;
pub mod scan;
pub mod tf;

pub use bag::{Bag, BagError, BagInfo, Connection, Format};
