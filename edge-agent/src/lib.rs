//! The corridor sensor-node runtime: sensor sources, soft trigger, detector,
//! local perception pipeline and the gRPC uplink to the center server.
//!
//! Today: the [`detector`] (the ONNX YOLOv8 path) and [`roi`] map loading.
//! Sources, trigger, pipeline wiring and uplink land with issue #6.

pub mod detector;
pub mod roi;
