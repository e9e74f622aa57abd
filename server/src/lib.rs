//! The corridor center server: gRPC ingest, clock sync, delay-aware fusion,
//! world-state query and subscription, SQLite track store, occupancy, REST and
//! dashboard. Lands with issues #5 and #7.
