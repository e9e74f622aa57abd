//! The indoor scene simulator of corridor: a hospital floor plan, moving people
//! and beds, ray-cast LiDAR scans, camera detections and ground truth, all
//! deterministic for a given seed. Lands with issue #3.
