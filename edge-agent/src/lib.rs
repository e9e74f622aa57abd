//! The corridor sensor-node runtime: sensor sources, soft trigger, detector,
//! local perception pipeline and the gRPC uplink to the center server.
//!
//! [`agent::run`] wires them: the [`trigger`] paces a capture thread that
//! renders or reads each frame ([`source`]), runs the local perception
//! ([`pipeline`]) and hands the list to the [`uplink`] (one bidi stream,
//! reconnect with backoff, resend of unacknowledged lists). The ONNX YOLOv8
//! [`detector`] and [`roi`] map loading are here too.

pub mod agent;
pub mod bag_source;
pub mod bench;
pub mod config;
pub mod detector;
pub mod eval_bag;
pub mod lidar_source;
pub mod pipeline;
pub mod roi;
pub mod source;
pub mod trigger;
pub mod uplink;

pub use agent::{AgentError, AgentStats, check, run};
pub use config::EdgeConfig;
