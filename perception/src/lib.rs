//! Pure perception algorithms of corridor.
//!
//! Everything here is deterministic, synchronous and free of I/O: no files,
//! no sockets, no clocks, no async runtime, no global state. Inputs are plain
//! values (points, boxes, stamps as numbers), outputs are plain values. The
//! edge agent, the server, the simulator and the evaluations all call into
//! this crate, so one algorithm has one implementation.
//!
//! The modules follow the paper's pipeline (see `ARCHITECTURE.md`); they land
//! issue by issue.

pub mod assignment;
pub mod camera;
pub mod camera_fusion;
pub mod cluster;
pub mod fusion;
pub mod geometry;
pub mod metrics;
pub mod pipeline;
pub mod problems;
pub mod roi;
pub mod tracking;
