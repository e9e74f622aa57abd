//! The corridor sensor-node runtime: sensor sources, soft trigger, detector,
//! local perception pipeline and the gRPC uplink to the center server.
//! Lands with issues #4 and #6.
