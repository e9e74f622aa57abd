//! The fusion owner task: the only place the [`Fuser`] lives. Ingest sends
//! it lists through a channel; every cycle it fuses, publishes the world as
//! an immutable [`WorldView`] through a `watch` (readers never block it, and
//! it never waits for them), and hands samples and occupancy to the storage
//! writer without waiting either.

use std::collections::{HashMap, VecDeque};
use std::sync::Arc;
use std::time::Duration;

use corridor_perception::fusion::{Fuser, NodeList, Offer, WorldObject};
use corridor_perception::geometry::Vec2;
use tokio::sync::{mpsc, watch};

use crate::occupancy::{ClassCounts, Zone};
use crate::store::{OccupancyRow, Sample, StoreWriter};

/// Points kept per track for `trail`.
pub const TRAIL_CAP: usize = 50;

/// Input of the fusion task.
#[derive(Debug)]
pub enum FusionMsg {
    List(NodeList),
}

/// The world after one fusion cycle. Immutable once published.
#[derive(Debug, Clone, Default)]
pub struct WorldView {
    pub cycle: u64,
    pub fusion_unix_ns: i64,
    pub objects: Vec<WorldObject>,
    /// Per object: the newest capture among its sources, and its level.
    pub last_observed_unix_ns: Vec<i64>,
    pub level_of: Vec<u32>,
    /// The objects binned by position, for region queries.
    pub grid: crate::grid::Grid,
    /// Per object id: recent positions, oldest first.
    pub trails: HashMap<u64, Vec<Vec2>>,
    pub contributing: Vec<u32>,
    pub stale: Vec<u32>,
    /// The newest counts of each zone (same order as the zones).
    pub occupancy: Vec<(i64, ClassCounts)>,
    /// Wall time of this cycle's fusion step (prediction, association,
    /// fusion, global ids), nanoseconds.
    pub fuse_ns: i64,
}

/// What the task needs besides its channel.
#[derive(Debug)]
pub struct FusionLoop {
    pub fuser: Fuser,
    pub period: Duration,
    /// Level index of each node key.
    pub node_levels: Vec<u32>,
    pub level_names: Vec<String>,
    pub zones: Vec<Zone>,
    pub store: StoreWriter,
    pub sample_every_cycles: u32,
    pub occupancy_period: Duration,
    /// Lists a node sent that a newer one had already replaced.
    pub superseded: Arc<Vec<std::sync::atomic::AtomicU64>>,
    pub metrics: Arc<crate::metrics::FusionMetrics>,
    /// Where the steps of this server's clock found here are told.
    pub server_clock_steps: Arc<crate::clock::ServerClockSteps>,
}

impl FusionLoop {
    /// Runs until `rx` closes or `shutdown` turns true.
    pub async fn run(
        mut self,
        mut rx: mpsc::Receiver<FusionMsg>,
        world: watch::Sender<Arc<WorldView>>,
        mut shutdown: watch::Receiver<bool>,
    ) {
        let mut tick = tokio::time::interval(self.period);
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
        let mut cycle = 0_u64;
        let mut trails: HashMap<u64, VecDeque<Vec2>> = HashMap::new();
        let mut last_occupancy_ns = i64::MIN;
        let mut occupancy: Vec<(i64, ClassCounts)> =
            vec![(0, ClassCounts::default()); self.zones.len()];
        let occupancy_ns = self.occupancy_period.as_nanos().min(i64::MAX as u128) as i64;
        let mut clock = crate::clock::ClockWatch::default();
        loop {
            tokio::select! {
                msg = rx.recv() => match msg {
                    Some(FusionMsg::List(list)) => {
                        let node = list.node as usize;
                        if self.fuser.offer(list) == Offer::Superseded
                            && let Some(c) = self.superseded.get(node)
                        {
                            c.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                        }
                    }
                    None => break,
                },
                _ = tick.tick() => {
                    cycle += 1;
                    let (now, step) = clock.read(crate::now_unix_ns);
                    let stale_ns = (self.fuser.config.stale_after_s * 1e9) as i64;
                    match step {
                        // This server's clock was set: what fusion holds and
                        // every node's offset move with it.
                        Some(step_ns) if step_ns <= stale_ns => {
                            self.fuser.shift_instants(step_ns);
                            last_occupancy_ns = last_occupancy_ns.saturating_add(step_ns);
                            self.server_clock_steps.record(step_ns);
                            tracing::warn!(
                                step_s = step_ns as f64 * 1e-9,
                                "this server's clock was set: fusion and the nodes' clock offsets follow it"
                            );
                        }
                        // Or the machine resumed from suspend, when the
                        // monotonic clock stands still while the world moves
                        // on: what fusion holds is as old as the wall clock
                        // says, and is left to go stale rather than served
                        // as fresh.
                        Some(step_ns) => tracing::warn!(
                            step_s = step_ns as f64 * 1e-9,
                            "the wall clock ran ahead of the monotonic clock (set forward, or a resume from suspend): not followed; the nodes' offsets are re-learned from their probes"
                        ),
                        None => {}
                    }
                    let started = std::time::Instant::now();
                    let stats = self.fuser.fuse(now);
                    let fuse_ns = i64::try_from(started.elapsed().as_nanos()).unwrap_or(i64::MAX);
                    self.metrics.observe(fuse_ns);
                    self.metrics.add_duplicates(stats.duplicates);
                    let objects = self.fuser.world().to_vec();
                    let captures: HashMap<u32, i64> = self.fuser.nodes().collect();
                    let (mut contributing, mut stale): (Vec<u32>, Vec<u32>) =
                        captures.keys().partition(|n| now - captures[n] <= stale_ns);
                    contributing.sort_unstable();
                    stale.sort_unstable();
                    // trails
                    let alive: std::collections::HashSet<u64> = objects.iter().map(|o| o.id).collect();
                    trails.retain(|id, _| alive.contains(id));
                    for o in &objects {
                        let t = trails.entry(o.id).or_default();
                        t.push_back(o.position());
                        while t.len() > TRAIL_CAP {
                            t.pop_front();
                        }
                    }
                    let last_observed = objects
                        .iter()
                        .map(|o| o.sources.iter().filter_map(|(n, _)| captures.get(n)).copied().max().unwrap_or(now))
                        .collect();
                    let level_of: Vec<u32> = objects
                        .iter()
                        .map(|o| o.sources.first().and_then(|(n, _)| self.node_levels.get(*n as usize)).copied().unwrap_or(0))
                        .collect();
                    if cycle.is_multiple_of(u64::from(self.sample_every_cycles)) {
                        self.store_samples(&objects, &level_of, now);
                    }
                    if now.saturating_sub(last_occupancy_ns) >= occupancy_ns {
                        last_occupancy_ns = now;
                        let rows: Vec<OccupancyRow> = self
                            .zones
                            .iter()
                            .zip(&mut occupancy)
                            .map(|(z, slot)| {
                                let counts = z.count(&objects);
                                *slot = (now, counts);
                                OccupancyRow { zone_id: z.id.clone(), stamp_unix_ns: now, counts }
                            })
                            .collect();
                        self.store.occupancy(rows);
                    }
                    let grid = crate::grid::Grid::build(objects.iter().map(|o| (o.state[0], o.state[1], o.state[3])));
                    let view = WorldView {
                        cycle,
                        fusion_unix_ns: now,
                        grid,
                        objects,
                        last_observed_unix_ns: last_observed,
                        level_of,
                        trails: trails.iter().map(|(id, t)| (*id, t.iter().copied().collect())).collect(),
                        contributing,
                        stale,
                        occupancy: occupancy.clone(),
                        fuse_ns,
                    };
                    world.send_replace(Arc::new(view));
                }
                _ = shutdown.changed() => break,
            }
        }
    }

    fn store_samples(&self, objects: &[WorldObject], level_of: &[u32], now: i64) {
        let mut by_level: HashMap<u32, Vec<Sample>> = HashMap::new();
        for (o, &level) in objects.iter().zip(level_of) {
            by_level.entry(level).or_default().push(Sample {
                track_id: o.id,
                stamp_unix_ns: now,
                first_seen_unix_ns: o.first_seen_ns,
                object_class: crate::convert::class_to_proto(o.class) as i32,
                state: o.state,
                var_x_m2: o.covariance[0][0],
                var_y_m2: o.covariance[1][1],
                existence_probability: o.existence_probability,
            });
        }
        for (level, samples) in by_level {
            let name = self
                .level_names
                .get(level as usize)
                .map_or("", String::as_str);
            self.store.samples(name, samples);
        }
    }
}
