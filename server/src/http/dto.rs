//! The JSON bodies of the REST API: plain structs whose OpenAPI schemas
//! utoipa derives, each built from the gRPC message the same query returns
//! (so REST and gRPC never disagree on a value). Classes and node states are
//! lower-case strings (`person`, `connected`); instants are Unix nanoseconds
//! on the server clock, durations seconds, lengths metres.

use std::collections::BTreeMap;

use corridor_proto::v1;
use serde::Serialize;
use utoipa::ToSchema;

/// An error: the gRPC status code's name and number, and what was wrong.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct ErrorBody {
    /// The gRPC code's name, e.g. `INVALID_ARGUMENT`, `NOT_FOUND`.
    pub code: String,
    /// The gRPC code's number (3 = INVALID_ARGUMENT, 5 = NOT_FOUND, ...).
    pub grpc_code: i32,
    pub message: String,
}

/// `person`, `bed`, `robot` or `unknown`.
#[must_use]
pub fn class_name(c: i32) -> String {
    v1::ObjectClass::try_from(c)
        .unwrap_or(v1::ObjectClass::Unspecified)
        .as_str_name()
        .trim_start_matches("OBJECT_CLASS_")
        .to_ascii_lowercase()
}

/// The classes a query may name.
pub const CLASS_NAMES: [&str; 4] = ["person", "bed", "robot", "unknown"];

/// A class by its REST name.
#[must_use]
pub fn class_from_name(name: &str) -> Option<v1::ObjectClass> {
    if !CLASS_NAMES.contains(&name) {
        return None;
    }
    v1::ObjectClass::from_str_name(&format!("OBJECT_CLASS_{}", name.to_ascii_uppercase()))
}

fn state_name(s: i32) -> String {
    v1::NodeState::try_from(s)
        .unwrap_or(v1::NodeState::Unspecified)
        .as_str_name()
        .trim_start_matches("NODE_STATE_")
        .to_ascii_lowercase()
}

/// The world at one instant.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct World {
    /// The instant the objects are predicted to.
    pub stamp_unix_ns: i64,
    pub fusion_cycle: u64,
    /// When the fusion cycle these predictions start from ran.
    pub fusion_unix_ns: i64,
    pub frame_id: String,
    pub level_name: String,
    pub objects: Vec<WorldObject>,
    /// Fusion cycles this stream skipped since its previous snapshot
    /// (event stream only; 0 for a single query).
    pub dropped_since_last: u64,
    pub contributing_node_ids: Vec<String>,
    pub stale_node_ids: Vec<String>,
}

/// One fused object.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct WorldObject {
    /// The global track id: stable while the object is tracked, never reused.
    pub id: u64,
    /// `person`, `bed`, `robot` or `unknown`.
    pub class: String,
    pub class_probability: f64,
    pub existence_probability: f64,
    pub x_m: f64,
    pub y_m: f64,
    pub yaw_rad: f64,
    pub speed_mps: f64,
    pub yaw_rate_radps: f64,
    /// State covariance, 5 × 5 row-major over (x, y, yaw, speed, yaw rate).
    pub covariance: Vec<f64>,
    pub shape: Option<Shape>,
    pub stamp_unix_ns: i64,
    pub source_node_ids: Vec<String>,
    pub first_seen_unix_ns: i64,
    pub last_observed_unix_ns: i64,
    /// Recent positions, oldest first (when the query asked for a trail).
    pub trail: Vec<[f64; 2]>,
}

/// An object's extent.
#[derive(Debug, Clone, Serialize, ToSchema)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Shape {
    /// An oriented box: length along yaw, width across it.
    Box {
        length_m: f64,
        width_m: f64,
        height_m: f64,
    },
    Cylinder {
        radius_m: f64,
        height_m: f64,
    },
}

fn state_fields(s: Option<v1::ObjectState>) -> v1::ObjectState {
    s.unwrap_or_default()
}

impl From<v1::TrackedObject> for WorldObject {
    fn from(o: v1::TrackedObject) -> Self {
        let s = state_fields(o.state);
        Self {
            id: o.id,
            class: class_name(o.object_class),
            class_probability: o.class_probability,
            existence_probability: o.existence_probability,
            x_m: s.x_m,
            y_m: s.y_m,
            yaw_rad: s.yaw_rad,
            speed_mps: s.speed_mps,
            yaw_rate_radps: s.yaw_rate_radps,
            covariance: o.covariance.map(|c| c.row_major).unwrap_or_default(),
            shape: o.shape.and_then(|s| s.kind).map(|k| match k {
                v1::shape::Kind::Box(b) => Shape::Box {
                    length_m: b.length_m,
                    width_m: b.width_m,
                    height_m: b.height_m,
                },
                v1::shape::Kind::Cylinder(c) => Shape::Cylinder {
                    radius_m: c.radius_m,
                    height_m: c.height_m,
                },
            }),
            stamp_unix_ns: o.stamp_unix_ns,
            source_node_ids: o.source_node_ids,
            first_seen_unix_ns: o.first_seen_unix_ns,
            last_observed_unix_ns: o.last_observed_unix_ns,
            trail: o.trail.iter().map(|p| [p.x_m, p.y_m]).collect(),
        }
    }
}

impl From<v1::WorldSnapshot> for World {
    fn from(w: v1::WorldSnapshot) -> Self {
        Self {
            stamp_unix_ns: w.stamp_unix_ns,
            fusion_cycle: w.fusion_cycle,
            fusion_unix_ns: w.fusion_unix_ns,
            frame_id: w.frame_id,
            level_name: w.level_name,
            objects: w.objects.into_iter().map(WorldObject::from).collect(),
            dropped_since_last: w.dropped_since_last,
            contributing_node_ids: w.contributing_node_ids,
            stale_node_ids: w.stale_node_ids,
        }
    }
}

/// Delay (or any duration) statistics, seconds.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct DelayStats {
    pub count: u64,
    pub mean_s: f64,
    pub sd_s: f64,
    pub p50_s: f64,
    pub p99_s: f64,
    pub max_s: f64,
}

impl From<v1::DelayStats> for DelayStats {
    fn from(d: v1::DelayStats) -> Self {
        Self {
            count: d.count,
            mean_s: d.mean_s,
            sd_s: d.sd_s,
            p50_s: d.p50_s,
            p99_s: d.p99_s,
            max_s: d.max_s,
        }
    }
}

/// The node clock's offset from the server clock: server − node, added to a
/// node stamp to give server time (`corridor.v1.ClockOffset`).
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct ClockOffset {
    pub offset_s: f64,
    pub uncertainty_s: f64,
    pub min_round_trip_s: f64,
    pub probes: u64,
    pub updated_unix_ns: i64,
    /// Times the offset stepped (the node's clock or the server's was set)
    /// and the estimate restarted.
    pub steps: u64,
}

/// What ingest counted for a node.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct IngestCounters {
    pub lists_accepted: u64,
    pub lists_rejected: u64,
    pub duplicates: u64,
    pub gaps: u64,
    pub out_of_order: u64,
    pub too_late: u64,
    pub objects_received: u64,
    pub reconnects: u64,
}

/// Where a node stands on the floor plan.
#[derive(Debug, Clone, Copy, Serialize, ToSchema)]
pub struct Pose {
    pub x_m: f64,
    pub y_m: f64,
    pub yaw_rad: f64,
}

/// A sensor node and how its stream is doing.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct Node {
    pub id: String,
    pub level_name: String,
    pub description: String,
    /// `connected`, `stale` (connected, no recent list), `disconnected` or
    /// `never_seen`.
    pub state: String,
    pub pose: Pose,
    pub coverage_radius_m: f64,
    pub last_seen_unix_ns: i64,
    pub connected_since_unix_ns: i64,
    /// Capture to arrival, clock-corrected: the node's perception and the
    /// network.
    pub delay: DelayStats,
    /// The node's perception per list, as its lists report it (count 0:
    /// none reported).
    pub processing: DelayStats,
    pub clock_offset: ClockOffset,
    pub counters: IngestCounters,
    pub highest_contiguous_sequence: u64,
    pub software_version: String,
    pub peer_address: String,
}

/// The pose in a `ground_to_map` transform (row-major 4 × 4).
#[must_use]
pub fn pose_of(t: Option<&v1::Transform3>) -> Pose {
    match t.map(|t| t.row_major.as_slice()) {
        Some(m) if m.len() == 16 => Pose {
            x_m: m[3],
            y_m: m[7],
            yaw_rad: m[4].atan2(m[0]),
        },
        _ => Pose {
            x_m: 0.0,
            y_m: 0.0,
            yaw_rad: 0.0,
        },
    }
}

impl Node {
    /// From the Fleet service's status and the configured coverage.
    #[must_use]
    pub fn from_status(s: v1::NodeStatus, coverage_radius_m: f64) -> Self {
        let node = s.node.unwrap_or_default();
        let c = s.clock_offset.unwrap_or_default();
        let k = s.counters.unwrap_or_default();
        Self {
            pose: pose_of(node.ground_to_map.as_ref()),
            id: node.node_id,
            level_name: node.level_name,
            description: node.description,
            state: state_name(s.state),
            coverage_radius_m,
            last_seen_unix_ns: s.last_seen_unix_ns,
            connected_since_unix_ns: s.connected_since_unix_ns,
            delay: s.delay.unwrap_or_default().into(),
            processing: s.processing.unwrap_or_default().into(),
            clock_offset: ClockOffset {
                offset_s: c.offset_ns as f64 * 1e-9,
                uncertainty_s: c.uncertainty_ns as f64 * 1e-9,
                min_round_trip_s: c.min_round_trip_ns as f64 * 1e-9,
                probes: c.probes,
                updated_unix_ns: c.updated_unix_ns,
                steps: c.steps,
            },
            counters: IngestCounters {
                lists_accepted: k.lists_accepted,
                lists_rejected: k.lists_rejected,
                duplicates: k.duplicates,
                gaps: k.gaps,
                out_of_order: k.out_of_order,
                too_late: k.too_late,
                objects_received: k.objects_received,
                reconnects: k.reconnects,
            },
            highest_contiguous_sequence: s.highest_contiguous_sequence,
            software_version: s.software_version,
            peer_address: s.peer_address,
        }
    }
}

/// All nodes.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct Nodes {
    pub nodes: Vec<Node>,
    pub server_unix_ns: i64,
}

/// Counts of each class in a zone at one instant.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct OccupancyNow {
    /// When the counts were sampled (0: not sampled yet).
    pub stamp_unix_ns: i64,
    pub total: u32,
    /// Count per class name.
    pub counts: BTreeMap<String, u32>,
}

impl From<v1::ZoneOccupancy> for OccupancyNow {
    fn from(o: v1::ZoneOccupancy) -> Self {
        Self {
            stamp_unix_ns: o.stamp_unix_ns,
            total: o.total,
            counts: o
                .counts
                .iter()
                .map(|c| (class_name(c.object_class), c.count))
                .collect(),
        }
    }
}

/// A zone whose occupancy is recorded, with its latest counts.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct Zone {
    pub id: String,
    pub name: String,
    pub level_name: String,
    /// Vertices in the `map` frame, metres.
    pub polygon: Vec<[f64; 2]>,
    /// 0 = not set.
    pub capacity: u32,
    pub occupancy: OccupancyNow,
}

/// All zones.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct Zones {
    pub zones: Vec<Zone>,
}

/// Count statistics over a bucket.
#[derive(Debug, Clone, Copy, Serialize, ToSchema)]
pub struct CountStats {
    pub min: u32,
    pub mean: f64,
    pub max: u32,
}

impl From<Option<v1::CountStats>> for CountStats {
    fn from(s: Option<v1::CountStats>) -> Self {
        let s = s.unwrap_or_default();
        Self {
            min: s.min,
            mean: s.mean,
            max: s.max,
        }
    }
}

/// One time bucket of a zone's occupancy.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct OccupancyBucket {
    pub start_unix_ns: i64,
    /// Samples (one a second by default) in the bucket; 0 = no data.
    pub samples: u32,
    pub total: CountStats,
    pub per_class: BTreeMap<String, CountStats>,
}

/// A zone's occupancy over a time range.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct OccupancySeries {
    pub zone_id: String,
    pub from_unix_ns: i64,
    pub to_unix_ns: i64,
    pub bucket_s: f64,
    pub buckets: Vec<OccupancyBucket>,
}

impl OccupancySeries {
    #[must_use]
    pub fn from_proto(s: v1::OccupancySeries, from_unix_ns: i64, to_unix_ns: i64) -> Self {
        Self {
            zone_id: s.zone_id,
            from_unix_ns,
            to_unix_ns,
            bucket_s: s.bucket_ns as f64 * 1e-9,
            buckets: s
                .buckets
                .into_iter()
                .map(|b| OccupancyBucket {
                    start_unix_ns: b.start_unix_ns,
                    samples: b.samples,
                    total: b.total.into(),
                    per_class: b
                        .per_class
                        .into_iter()
                        .map(|c| (class_name(c.object_class), c.stats.into()))
                        .collect(),
                })
                .collect(),
        }
    }
}

/// One stored state of a track.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct TrackSample {
    pub stamp_unix_ns: i64,
    pub x_m: f64,
    pub y_m: f64,
    pub yaw_rad: f64,
    pub speed_mps: f64,
    pub yaw_rate_radps: f64,
    pub class: String,
    pub existence_probability: f64,
    pub var_x_m2: f64,
    pub var_y_m2: f64,
}

/// A track's stored history.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct TrackHistory {
    pub track_id: u64,
    pub class: String,
    pub level_name: String,
    pub first_seen_unix_ns: i64,
    pub last_seen_unix_ns: i64,
    /// True when the range held more samples than asked for and these are
    /// evenly thinned.
    pub thinned: bool,
    pub samples: Vec<TrackSample>,
}

impl From<v1::TrackHistory> for TrackHistory {
    fn from(h: v1::TrackHistory) -> Self {
        Self {
            track_id: h.track_id,
            class: class_name(h.object_class),
            level_name: h.level_name,
            first_seen_unix_ns: h.first_seen_unix_ns,
            last_seen_unix_ns: h.last_seen_unix_ns,
            thinned: h.thinned,
            samples: h
                .samples
                .into_iter()
                .map(|s| {
                    let st = state_fields(s.state);
                    TrackSample {
                        stamp_unix_ns: s.stamp_unix_ns,
                        x_m: st.x_m,
                        y_m: st.y_m,
                        yaw_rad: st.yaw_rad,
                        speed_mps: st.speed_mps,
                        yaw_rate_radps: st.yaw_rate_radps,
                        class: class_name(s.object_class),
                        existence_probability: s.existence_probability,
                        var_x_m2: s.var_x_m2,
                        var_y_m2: s.var_y_m2,
                    }
                })
                .collect(),
        }
    }
}

/// A wall of the floor plan.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct Wall {
    pub from: [f64; 2],
    pub to: [f64; 2],
    pub level_name: String,
}

/// A node as configured: where it stands and what it covers.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct SiteNode {
    pub id: String,
    pub level_name: String,
    pub pose: Pose,
    pub coverage_radius_m: f64,
}

/// The floor plan: levels, walls, nodes and zones (static while the server
/// runs).
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct Site {
    /// The default level.
    pub level_name: String,
    pub levels: Vec<String>,
    pub walls: Vec<Wall>,
    pub nodes: Vec<SiteNode>,
    pub zones: Vec<Zone>,
    /// How often the world is fused, Hz.
    pub fusion_hz: f64,
}

/// `/readyz`, `/healthz`.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct Health {
    /// `ok`, or `starting` / `unavailable` with the reason.
    pub status: String,
    pub fusion_cycle: u64,
    pub storage_writer: bool,
    /// The storage writer's last error while its writes fail (world state is
    /// still served; history and occupancy of that time are lost).
    pub storage_error: Option<String>,
}
