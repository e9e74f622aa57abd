//! The query side: `WorldState`, `Fleet` and `Occupancy`. Everything reads
//! the fusion task's latest [`WorldView`] or the storage's read pool.

use std::pin::Pin;
use std::sync::Arc;
use std::time::Duration;

use corridor_perception::geometry::Vec2;
use corridor_perception::tracking::{Cov, State};
use corridor_proto::v1;
use tokio_stream::Stream;
use tonic::{Request, Response, Status};

use crate::Shared;
use crate::auth::Access;
use crate::convert::{class_from_proto, world_object_to_proto};
use crate::fusion_loop::{TRAIL_CAP, WorldView};
use crate::occupancy::ClassCounts;

/// Predictions further than this from now are refused.
pub const MAX_HORIZON_NS: i64 = 2_000_000_000;
/// Track history answers hold at most this many samples.
pub const MAX_HISTORY_SAMPLES: u32 = 100_000;
/// ... and this many when the request says 0.
pub const DEFAULT_HISTORY_SAMPLES: u32 = 10_000;
/// The slowest subscription served, Hz.
pub const MIN_SUBSCRIBE_HZ: f64 = 1.0 / 60.0;
/// Occupancy series hold at most this many buckets.
pub const MAX_BUCKETS: i64 = 100_000;

/// A parsed `WorldFilter`.
#[derive(Debug, Clone)]
enum Area {
    All,
    Polygon(Vec<Vec2>),
    Circle(Vec2, f64),
}

#[derive(Debug, Clone)]
struct Filter {
    area: Area,
    classes: Vec<corridor_perception::tracking::TrackClass>,
    level: Option<u32>,
    min_existence: f64,
    trail_points: usize,
}

fn finite(v: f64, what: &str) -> Result<f64, Status> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(Status::invalid_argument(format!("{what} is {v}")))
    }
}

fn parse_filter(shared: &Shared, f: Option<&v1::WorldFilter>) -> Result<Filter, Status> {
    let Some(f) = f else {
        return Ok(Filter {
            area: Area::All,
            classes: Vec::new(),
            level: Some(0),
            min_existence: 0.0,
            trail_points: 0,
        });
    };
    let area = match f.region.as_ref().and_then(|r| r.shape.as_ref()) {
        None => Area::All,
        Some(v1::region::Shape::Polygon(p)) => {
            if p.vertices.len() < 3 {
                return Err(Status::invalid_argument(
                    "filter.region.polygon needs at least 3 vertices",
                ));
            }
            let mut v = Vec::with_capacity(p.vertices.len());
            for (i, q) in p.vertices.iter().enumerate() {
                v.push(Vec2::new(
                    finite(q.x_m, &format!("filter.region.polygon.vertices[{i}].x_m"))?,
                    finite(q.y_m, &format!("filter.region.polygon.vertices[{i}].y_m"))?,
                ));
            }
            Area::Polygon(v)
        }
        Some(v1::region::Shape::Circle(c)) => {
            let center = c.center.unwrap_or_default();
            let r = finite(c.radius_m, "filter.region.circle.radius_m")?;
            if r <= 0.0 {
                return Err(Status::invalid_argument(
                    "filter.region.circle.radius_m must be > 0",
                ));
            }
            Area::Circle(
                Vec2::new(
                    finite(center.x_m, "filter.region.circle.center.x_m")?,
                    finite(center.y_m, "filter.region.circle.center.y_m")?,
                ),
                r,
            )
        }
    };
    let mut classes = Vec::new();
    for &c in &f.classes {
        let c = v1::ObjectClass::try_from(c)
            .map_err(|_| Status::invalid_argument(format!("filter.classes: {c} is not a class")))?;
        classes.push(class_from_proto(c));
    }
    let level = if f.level_name.is_empty() {
        Some(0)
    } else {
        shared
            .level_names
            .iter()
            .position(|l| *l == f.level_name)
            .map(|i| i as u32)
    };
    let min_existence = finite(
        f.min_existence_probability,
        "filter.min_existence_probability",
    )?;
    Ok(Filter {
        area,
        classes,
        level,
        min_existence,
        trail_points: (f.trail_points as usize).min(TRAIL_CAP),
    })
}

/// How far beyond |speed| · |dt| an object may be found by a later instant
/// (the turn of a CTRV prediction stays inside |speed| · |dt|; this is slack).
const REACH_MARGIN_M: f64 = 0.5;

/// One object a filter kept: its index in the view and its predicted state.
#[derive(Debug, Clone, Copy)]
struct Selected {
    index: usize,
    state: State,
    covariance: Cov,
}

/// The objects of `view` that `filter` keeps, predicted by `dt_s`, in index
/// order. With `use_grid`, only the objects of the grid cells the area can
/// reach are looked at (the same result).
fn select(
    view: &WorldView,
    filter: &Filter,
    dt_s: f64,
    cfg: &corridor_perception::fusion::FusionConfig,
    use_grid: bool,
) -> Vec<Selected> {
    let mut out = Vec::new();
    let visit = |i: usize, out: &mut Vec<Selected>| {
        let Some(o) = view.objects.get(i) else { return };
        if Some(view.level_of.get(i).copied().unwrap_or(0)) != filter.level {
            return;
        }
        if !filter.classes.is_empty() && !filter.classes.contains(&o.class) {
            return;
        }
        if o.existence_probability < filter.min_existence {
            return;
        }
        // Cheap rejection before predicting: an object cannot move further
        // than |speed| · |dt| (plus a margin for the turn) by then.
        let reach_m = o.state[3].abs() * dt_s.abs() + REACH_MARGIN_M;
        let maybe = match &filter.area {
            Area::All => true,
            Area::Circle(c, r) => {
                // squared: hypot is a noticeable cost over thousands of objects
                let (dx, dy) = (o.state[0] - c.x, o.state[1] - c.y);
                dx * dx + dy * dy <= (r + reach_m) * (r + reach_m)
            }
            Area::Polygon(_) => true,
        };
        if !maybe {
            return;
        }
        let (state, covariance) = cfg.predict(&o.state, &o.covariance, dt_s, o.class);
        let at = Vec2::new(state[0], state[1]);
        let inside = match &filter.area {
            Area::All => true,
            Area::Polygon(v) => crate::occupancy::contains(v, at),
            Area::Circle(c, r) => {
                let (dx, dy) = (at.x - c.x, at.y - c.y);
                dx * dx + dy * dy <= r * r
            }
        };
        if inside {
            out.push(Selected {
                index: i,
                state,
                covariance,
            });
        }
    };
    // Only the grid cells the area can reach by then: an object outside its
    // box, grown by the fastest object's reach, cannot be inside it then.
    let reach_all_m = view.grid.max_speed_mps * dt_s.abs() + REACH_MARGIN_M;
    let bbox = match &filter.area {
        Area::All => None,
        Area::Circle(c, r) => Some((c.x - r, c.y - r, c.x + r, c.y + r)),
        Area::Polygon(v) => Some(v.iter().fold(
            (
                f64::INFINITY,
                f64::INFINITY,
                f64::NEG_INFINITY,
                f64::NEG_INFINITY,
            ),
            |(x0, y0, x1, y1), p| (x0.min(p.x), y0.min(p.y), x1.max(p.x), y1.max(p.y)),
        )),
    }
    .filter(|_| use_grid);
    match bbox.and_then(|(x0, y0, x1, y1)| {
        view.grid.candidates(
            x0 - reach_all_m,
            y0 - reach_all_m,
            x1 + reach_all_m,
            y1 + reach_all_m,
        )
    }) {
        Some(near) => {
            out.reserve(near.len());
            near.into_iter().for_each(|i| visit(i as usize, &mut out));
        }
        None => {
            out.reserve(view.objects.len());
            (0..view.objects.len()).for_each(|i| visit(i, &mut out));
        }
    }
    out
}

/// The snapshot of `view` predicted to `target_ns`, filtered.
fn snapshot(
    shared: &Shared,
    view: &WorldView,
    filter: &Filter,
    target_ns: i64,
) -> v1::WorldSnapshot {
    let dt_s = (target_ns - view.fusion_unix_ns) as f64 * 1e-9;
    let objects = select(view, filter, dt_s, &shared.config.fusion, true)
        .into_iter()
        .map(|sel| {
            let o = &view.objects[sel.index];
            let trail = if filter.trail_points > 0 {
                view.trails
                    .get(&o.id)
                    .map(|t| {
                        t[t.len().saturating_sub(filter.trail_points)..]
                            .iter()
                            .map(|q| v1::Point2 { x_m: q.x, y_m: q.y })
                            .collect()
                    })
                    .unwrap_or_default()
            } else {
                Vec::new()
            };
            world_object_to_proto(
                o,
                (&sel.state, &sel.covariance),
                target_ns,
                view.last_observed_unix_ns
                    .get(sel.index)
                    .copied()
                    .unwrap_or(0),
                &|n| shared.node_id(n),
                trail,
            )
        })
        .collect();
    v1::WorldSnapshot {
        stamp_unix_ns: target_ns,
        fusion_cycle: view.cycle,
        fusion_unix_ns: view.fusion_unix_ns,
        frame_id: "map".into(),
        level_name: filter
            .level
            .and_then(|l| shared.level_names.get(l as usize).cloned())
            .unwrap_or_default(),
        objects,
        dropped_since_last: 0,
        contributing_node_ids: view
            .contributing
            .iter()
            .map(|n| shared.node_id(*n))
            .collect(),
        stale_node_ids: view.stale.iter().map(|n| shared.node_id(*n)).collect(),
    }
}

/// `WorldState`.
#[derive(Debug, Clone)]
pub struct World {
    pub shared: Arc<Shared>,
}

type SnapshotStream = Pin<Box<dyn Stream<Item = Result<v1::WorldSnapshot, Status>> + Send>>;

#[tonic::async_trait]
impl v1::world_state_server::WorldState for World {
    async fn get_snapshot(
        &self,
        request: Request<v1::SnapshotRequest>,
    ) -> Result<Response<v1::WorldSnapshot>, Status> {
        self.shared
            .auth
            .authorize(request.metadata(), Access::World)?;
        let req = request.into_inner();
        let filter = parse_filter(&self.shared, req.filter.as_ref())?;
        let now = crate::now_unix_ns();
        let target = match req.when {
            None => now,
            Some(v1::snapshot_request::When::PredictToUnixNs(t)) => t,
            Some(v1::snapshot_request::When::HorizonNs(h)) => now.saturating_add(h),
        };
        if (target - now).abs() > MAX_HORIZON_NS {
            return Err(Status::invalid_argument(format!(
                "prediction instant {:+.3} s from now; at most ±{} s",
                (target - now) as f64 * 1e-9,
                MAX_HORIZON_NS / 1_000_000_000
            )));
        }
        let view = self.shared.world.borrow().clone();
        Ok(Response::new(snapshot(
            &self.shared,
            &view,
            &filter,
            target,
        )))
    }

    type SubscribeStream = SnapshotStream;

    async fn subscribe(
        &self,
        request: Request<v1::SubscribeRequest>,
    ) -> Result<Response<SnapshotStream>, Status> {
        self.shared
            .auth
            .authorize(request.metadata(), Access::World)?;
        let req = request.into_inner();
        let filter = parse_filter(&self.shared, req.filter.as_ref())?;
        let rate = finite(req.max_rate_hz, "max_rate_hz")?;
        if rate < 0.0 {
            return Err(Status::invalid_argument("max_rate_hz must be >= 0"));
        }
        if req.horizon_ns.abs() > MAX_HORIZON_NS {
            return Err(Status::invalid_argument("horizon_ns: at most ±2 s"));
        }
        let fusion_hz = self.shared.config.server.fusion_hz;
        let rate = if rate == 0.0 {
            fusion_hz
        } else {
            rate.min(fusion_hz)
        };
        let min_gap = Duration::from_secs_f64(1.0 / rate);
        let cycle_period = Duration::from_secs_f64(1.0 / fusion_hz);
        // Cycles expected between two sends at this rate.
        let expected = (fusion_hz / rate).round().max(1.0) as u64;
        let shared = self.shared.clone();
        let (tx, rx) = tokio::sync::mpsc::channel(1);
        let mut world = shared.world.clone();
        let mut shutdown = shared.shutdown.subscribe();
        let horizon = req.horizon_ns;
        tokio::spawn(async move {
            let _counted = crate::metrics::SubscriberGuard::new(shared.clone());
            let mut last_cycle: Option<u64> = None;
            loop {
                tokio::select! {
                    changed = world.changed() => if changed.is_err() { break },
                    _ = shutdown.changed() => break,
                }
                let view = world.borrow_and_update().clone();
                if view.cycle == 0 {
                    continue;
                }
                let mut snap = snapshot(&shared, &view, &filter, crate::now_unix_ns() + horizon);
                if let Some(last) = last_cycle {
                    let dropped = view.cycle.saturating_sub(last).saturating_sub(expected);
                    snap.dropped_since_last = dropped;
                    shared
                        .subscriber_drops
                        .fetch_add(dropped, std::sync::atomic::Ordering::Relaxed);
                }
                last_cycle = Some(view.cycle);
                // The one-slot mailbox: waiting here only delays this
                // subscriber; the next snapshot is taken fresh.
                if tx.send(Ok(snap)).await.is_err() {
                    break;
                }
                // Pace to the rate, then send the next *fresh* cycle: the
                // view that changed while sleeping is already old, so it
                // is skipped (with rate = fusion rate nothing sleeps).
                let rest = min_gap.saturating_sub(cycle_period + Duration::from_millis(1));
                if !rest.is_zero() {
                    tokio::time::sleep(rest).await;
                    world.borrow_and_update();
                }
            }
        });
        Ok(Response::new(Box::pin(
            tokio_stream::wrappers::ReceiverStream::new(rx),
        )))
    }

    async fn get_track_history(
        &self,
        request: Request<v1::TrackHistoryRequest>,
    ) -> Result<Response<v1::TrackHistory>, Status> {
        self.shared
            .auth
            .authorize(request.metadata(), Access::Operator)?;
        let req = request.into_inner();
        let store = &self.shared.read;
        let internal = |e: crate::store::StoreError| Status::internal(e.to_string());
        let Some((class, level, first, last)) =
            store.track(req.track_id).await.map_err(internal)?
        else {
            return Err(Status::not_found(format!("no track {}", req.track_id)));
        };
        let from = if req.from_unix_ns == 0 {
            i64::MIN
        } else {
            req.from_unix_ns
        };
        let to = if req.to_unix_ns == 0 {
            i64::MAX
        } else {
            req.to_unix_ns
        };
        if from > to {
            return Err(Status::invalid_argument("from_unix_ns is after to_unix_ns"));
        }
        let max = match req.max_samples {
            0 => DEFAULT_HISTORY_SAMPLES,
            n => n.min(MAX_HISTORY_SAMPLES),
        } as usize;
        let samples = store
            .samples(req.track_id, from, to)
            .await
            .map_err(internal)?;
        let thinned = samples.len() > max;
        let picked: Vec<_> = if thinned {
            let n = samples.len();
            (0..max)
                .map(|k| samples[k * (n - 1) / (max - 1).max(1)])
                .collect()
        } else {
            samples
        };
        Ok(Response::new(v1::TrackHistory {
            track_id: req.track_id,
            object_class: class,
            level_name: level,
            first_seen_unix_ns: first,
            last_seen_unix_ns: last,
            samples: picked
                .into_iter()
                .map(|s| v1::TrackSample {
                    stamp_unix_ns: s.stamp_unix_ns,
                    state: Some(crate::convert::state_to_proto(&s.state)),
                    object_class: s.object_class,
                    existence_probability: s.existence_probability,
                    var_x_m2: s.var_x_m2,
                    var_y_m2: s.var_y_m2,
                })
                .collect(),
            thinned,
        }))
    }
}

/// `Fleet`.
#[derive(Debug, Clone)]
pub struct FleetService {
    pub shared: Arc<Shared>,
}

#[tonic::async_trait]
impl v1::fleet_server::Fleet for FleetService {
    async fn list_nodes(
        &self,
        request: Request<v1::ListNodesRequest>,
    ) -> Result<Response<v1::ListNodesResponse>, Status> {
        self.shared
            .auth
            .authorize(request.metadata(), Access::Operator)?;
        let level = request.into_inner().level_name;
        let now = crate::now_unix_ns();
        let nodes = self
            .shared
            .nodes
            .iter()
            .enumerate()
            .filter(|(_, n)| level.is_empty() || n.level_name == level)
            .map(|(key, _)| self.shared.node_status(key, now))
            .collect();
        Ok(Response::new(v1::ListNodesResponse {
            nodes,
            server_unix_ns: now,
        }))
    }

    async fn get_node(
        &self,
        request: Request<v1::GetNodeRequest>,
    ) -> Result<Response<v1::NodeStatus>, Status> {
        self.shared
            .auth
            .authorize(request.metadata(), Access::Operator)?;
        let id = request.into_inner().node_id;
        let Some(&key) = self.shared.node_index.get(&id) else {
            return Err(Status::not_found(format!("node `{id}` is not configured")));
        };
        Ok(Response::new(
            self.shared.node_status(key as usize, crate::now_unix_ns()),
        ))
    }
}

/// `Occupancy`.
#[derive(Debug, Clone)]
pub struct OccupancyService {
    pub shared: Arc<Shared>,
}

fn counts_to_proto(zone_id: &str, stamp: i64, c: ClassCounts) -> v1::ZoneOccupancy {
    v1::ZoneOccupancy {
        zone_id: zone_id.to_owned(),
        stamp_unix_ns: stamp,
        counts: ClassCounts::CLASSES
            .iter()
            .zip(c.0)
            .map(|(class, count)| v1::ClassCount {
                object_class: crate::convert::class_to_proto(*class) as i32,
                count,
            })
            .collect(),
        total: c.total(),
    }
}

fn stats(s: (u32, f64, u32)) -> v1::CountStats {
    v1::CountStats {
        min: s.0,
        mean: s.1,
        max: s.2,
    }
}

/// The contract's series: consecutive buckets over `[from, to)`, the store's
/// (which holds only buckets with samples) and empty ones between them.
fn with_empty_buckets(
    stored: Vec<crate::store::OccupancyBucket>,
    from_ns: i64,
    to_ns: i64,
    bucket_ns: i64,
) -> Vec<crate::store::OccupancyBucket> {
    let span = i128::from(to_ns) - i128::from(from_ns);
    let n = ((span + i128::from(bucket_ns) - 1) / i128::from(bucket_ns)).max(0) as i64;
    let mut stored = stored.into_iter().peekable();
    (0..n)
        .map(|k| {
            let start = from_ns + k * bucket_ns;
            stored
                .next_if(|b| b.start_unix_ns == start)
                .unwrap_or(crate::store::OccupancyBucket {
                    start_unix_ns: start,
                    samples: 0,
                    per_class: [(0, 0.0, 0); 4],
                    total: (0, 0.0, 0),
                })
        })
        .collect()
}

#[tonic::async_trait]
impl v1::occupancy_server::Occupancy for OccupancyService {
    async fn list_zones(
        &self,
        request: Request<v1::ListZonesRequest>,
    ) -> Result<Response<v1::ListZonesResponse>, Status> {
        self.shared
            .auth
            .authorize(request.metadata(), Access::Operator)?;
        let level = request.into_inner().level_name;
        Ok(Response::new(v1::ListZonesResponse {
            zones: self
                .shared
                .zones
                .iter()
                .filter(|z| level.is_empty() || z.level_name == level)
                .map(|z| v1::Zone {
                    zone_id: z.id.clone(),
                    name: z.name.clone(),
                    level_name: z.level_name.clone(),
                    polygon: Some(v1::Polygon {
                        vertices: z
                            .polygon
                            .iter()
                            .map(|p| v1::Point2 { x_m: p.x, y_m: p.y })
                            .collect(),
                    }),
                    capacity: z.capacity,
                })
                .collect(),
        }))
    }

    async fn get_occupancy(
        &self,
        request: Request<v1::GetOccupancyRequest>,
    ) -> Result<Response<v1::ZoneOccupancy>, Status> {
        self.shared
            .auth
            .authorize(request.metadata(), Access::Operator)?;
        let req = request.into_inner();
        let Some(index) = self.shared.zones.iter().position(|z| z.id == req.zone_id) else {
            return Err(Status::not_found(format!(
                "zone `{}` is not configured",
                req.zone_id
            )));
        };
        if req.at_unix_ns == 0 {
            let view = self.shared.world.borrow().clone();
            let (stamp, counts) = view.occupancy.get(index).copied().unwrap_or_default();
            return Ok(Response::new(counts_to_proto(&req.zone_id, stamp, counts)));
        }
        let row = self
            .shared
            .read
            .occupancy_at(&req.zone_id, req.at_unix_ns)
            .await
            .map_err(|e| Status::internal(e.to_string()))?;
        let (stamp, counts) =
            row.map_or((0, ClassCounts::default()), |r| (r.stamp_unix_ns, r.counts));
        Ok(Response::new(counts_to_proto(&req.zone_id, stamp, counts)))
    }

    async fn query_occupancy(
        &self,
        request: Request<v1::QueryOccupancyRequest>,
    ) -> Result<Response<v1::OccupancySeries>, Status> {
        self.shared
            .auth
            .authorize(request.metadata(), Access::Operator)?;
        let req = request.into_inner();
        if !self.shared.zones.iter().any(|z| z.id == req.zone_id) {
            return Err(Status::not_found(format!(
                "zone `{}` is not configured",
                req.zone_id
            )));
        }
        if req.from_unix_ns >= req.to_unix_ns {
            return Err(Status::invalid_argument(
                "from_unix_ns must be before to_unix_ns",
            ));
        }
        if req.bucket_ns < 1_000_000_000 {
            return Err(Status::invalid_argument("bucket_ns must be >= 1 s"));
        }
        let span = i128::from(req.to_unix_ns) - i128::from(req.from_unix_ns);
        if span / i128::from(req.bucket_ns) > i128::from(MAX_BUCKETS) {
            return Err(Status::invalid_argument(format!(
                "the range holds more than {MAX_BUCKETS} buckets"
            )));
        }
        let mut wanted = [true; 4];
        if !req.classes.is_empty() {
            wanted = [false; 4];
            for &c in &req.classes {
                let c = v1::ObjectClass::try_from(c).map_err(|_| {
                    Status::invalid_argument(format!("classes: {c} is not a class"))
                })?;
                wanted[ClassCounts::index(class_from_proto(c))] = true;
            }
        }
        let stored = self
            .shared
            .read
            .occupancy_buckets(
                &req.zone_id,
                req.from_unix_ns,
                req.to_unix_ns,
                req.bucket_ns,
            )
            .await
            .map_err(|e| Status::internal(e.to_string()))?;
        let buckets = with_empty_buckets(stored, req.from_unix_ns, req.to_unix_ns, req.bucket_ns);
        Ok(Response::new(v1::OccupancySeries {
            zone_id: req.zone_id,
            bucket_ns: req.bucket_ns,
            buckets: buckets
                .into_iter()
                .map(|b| v1::OccupancyBucket {
                    start_unix_ns: b.start_unix_ns,
                    samples: b.samples,
                    per_class: ClassCounts::CLASSES
                        .iter()
                        .zip(b.per_class)
                        .zip(wanted)
                        .filter(|(_, w)| *w)
                        .map(|((class, s), _)| v1::ClassCountStats {
                            object_class: crate::convert::class_to_proto(*class) as i32,
                            stats: Some(stats(s)),
                        })
                        .collect(),
                    total: Some(stats(b.total)),
                })
                .collect(),
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use corridor_perception::fusion::{FusionConfig, WorldObject};
    use corridor_perception::tracking::TrackClass;
    use proptest::prelude::*;

    fn view(objects: &[(f64, f64, f64, f64, f64)]) -> WorldView {
        let objects: Vec<WorldObject> = objects
            .iter()
            .enumerate()
            .map(|(i, &(x, y, yaw, v, w))| WorldObject {
                id: i as u64 + 1,
                class: if i % 5 == 0 {
                    TrackClass::Bed
                } else {
                    TrackClass::Person
                },
                state: [x, y, yaw, v, w],
                covariance: std::array::from_fn(|r| {
                    std::array::from_fn(|c| if r == c { 0.1 } else { 0.0 })
                }),
                existence_probability: 0.9,
                length_m: 0.5,
                width_m: 0.5,
                height_m: 1.7,
                sources: vec![(0, i as u64)],
                first_seen_ns: 0,
            })
            .collect();
        WorldView {
            grid: crate::grid::Grid::build(
                objects.iter().map(|o| (o.state[0], o.state[1], o.state[3])),
            ),
            level_of: vec![0; objects.len()],
            last_observed_unix_ns: vec![0; objects.len()],
            objects,
            ..WorldView::default()
        }
    }

    fn filter(area: Area) -> Filter {
        Filter {
            area,
            classes: Vec::new(),
            level: Some(0),
            min_existence: 0.0,
            trail_points: 0,
        }
    }

    proptest! {
        /// The grid changes which objects are looked at, never the answer.
        #[test]
        fn the_grid_selects_what_a_scan_selects(
            objects in proptest::collection::vec(
                (-80.0..80.0f64, -20.0..20.0f64, -3.2..3.2f64, -3.0..3.0f64, -1.0..1.0f64),
                0..150,
            ),
            (cx, cy, r) in (-90.0..90.0f64, -25.0..25.0f64, 0.1..25.0f64),
            dt_s in -2.0..2.0f64,
            polygon in proptest::bool::ANY,
        ) {
            let view = view(&objects);
            let area = if polygon {
                Area::Polygon(vec![
                    Vec2::new(cx - r, cy - r * 0.5),
                    Vec2::new(cx + r, cy - r),
                    Vec2::new(cx + 0.3 * r, cy + r),
                ])
            } else {
                Area::Circle(Vec2::new(cx, cy), r)
            };
            let f = filter(area);
            let cfg = FusionConfig::default();
            let a = select(&view, &f, dt_s, &cfg, true);
            let b = select(&view, &f, dt_s, &cfg, false);
            let ids = |v: &[Selected]| v.iter().map(|s| s.index).collect::<Vec<_>>();
            prop_assert_eq!(ids(&a), ids(&b));
        }
    }
}
