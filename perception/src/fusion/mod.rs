//! Delay-aware cross-node fusion at the center (the paper's second
//! contribution).
//!
//! Each node sends lists of tracked objects stamped with their capture time.
//! A [`Fuser`] keeps the newest list of every node; [`Fuser::fuse`] builds the
//! world at one instant:
//!
//! 0. two objects of one list closer than two bodies can stand are one body
//!    ([`FusionConfig::min_separation_m`]): the node's duplicate track is
//!    left out;
//! 1. every object of every fresh list is **predicted from its capture time
//!    to the fusion instant** with its class motion model (CTRV for people,
//!    constant velocity for beds and robots), covariance included
//!    ([`Compensation::DelayAware`]); the paper's baseline uses the lists as
//!    they are ([`Compensation::Baseline`]);
//! 2. objects of different nodes are **associated** by Hungarian assignment
//!    on the squared Mahalanobis distance of their positions, gated (χ², 2
//!    dof, and a Euclidean bound); only pairs near each other are compared
//!    (a grid over the floor), and association runs per connected group, so
//!    a cycle costs about O(objects); two views the world has held as one
//!    object for a second, and two views of a bed or a robot, also join if
//!    they agree as captured (`associate::views_join`);
//! 3. associated objects are **fused by covariance intersection**, which is
//!    consistent whatever the (unknown) correlation between the nodes'
//!    estimates: their filters saw the same person move. Positions are fused
//!    with positions and motions with motions (the cross terms left out), so
//!    a disagreement on speed or heading never moves the position the views
//!    agree on, and each view is taken in the form of its motion, `(yaw, v)`
//!    or `(yaw + π, −v)`, whose heading is nearer the others';
//! 4. fused objects get **global ids** that outlive nodes' local ids: an
//!    object keeps the global id of the node tracks it is made of (so a person
//!    handed from one node to the next keeps one id), and an object none of
//!    whose node tracks is known yet is matched by position against recently
//!    seen global tracks before a new id is drawn.
//!
//! The center keeps no filter of its own: the nodes' trackers have already
//! smoothed each object over time, and a cycle re-fuses the newest lists. A
//! list that arrives late is therefore used exactly like a timely one, only
//! predicted over a longer interval; a list older than one already held for
//! its node is superseded and dropped ([`Offer::Superseded`]). Times are
//! integer nanoseconds of the center's clock (the caller corrects node
//! clocks).

// Matrix code indexes rows and columns as the formulas do.
#![allow(clippy::needless_range_loop)]

use std::collections::HashMap as StdHashMap;
use std::hash::{BuildHasherDefault, Hasher};

use crate::assignment::{self, CostMatrix};
use crate::geometry::{Vec2, wrap_angle};
use crate::tracking::{self, Cov, State, TrackClass, compatible};

/// The multiplicative hash rustc uses for small integer keys: several times
/// faster than SipHash, and keys here are ids and cells, not attacker input.
#[derive(Debug, Default, Clone, Copy)]
struct FxHasher(u64);

impl Hasher for FxHasher {
    fn write(&mut self, bytes: &[u8]) {
        for chunk in bytes.chunks(8) {
            let mut b = [0_u8; 8];
            b[..chunk.len()].copy_from_slice(chunk);
            self.write_u64(u64::from_le_bytes(b));
        }
    }
    fn write_u64(&mut self, v: u64) {
        self.0 = (self.0.rotate_left(5) ^ v).wrapping_mul(0x51_7c_c1_b7_27_22_0a_95);
    }
    fn write_u32(&mut self, v: u32) {
        self.write_u64(u64::from(v));
    }
    fn write_i64(&mut self, v: i64) {
        self.write_u64(v as u64);
    }
    fn write_usize(&mut self, v: usize) {
        self.write_u64(v as u64);
    }
    fn finish(&self) -> u64 {
        self.0
    }
}

type HashMap<K, V> = StdHashMap<K, V, BuildHasherDefault<FxHasher>>;
type HashSet<K> = std::collections::HashSet<K, BuildHasherDefault<FxHasher>>;

/// A node, as the caller numbers them.
pub type NodeKey = u32;

/// One tracked object of a node's list, in `map`.
#[derive(Debug, Clone, PartialEq)]
pub struct NodeObject {
    /// The node's own track id (stable while the node tracks it).
    pub local_id: u64,
    pub class: TrackClass,
    /// `[x_m, y_m, yaw_rad, speed_mps, yaw_rate_radps]` at capture time.
    pub state: State,
    pub covariance: Cov,
    pub existence_probability: f64,
    pub length_m: f64,
    pub width_m: f64,
    pub height_m: f64,
}

impl NodeObject {
    fn is_finite(&self) -> bool {
        self.state.iter().all(|v| v.is_finite())
            && self.covariance.iter().flatten().all(|v| v.is_finite())
            && self.existence_probability.is_finite()
            && self.length_m.is_finite()
            && self.width_m.is_finite()
            && self.height_m.is_finite()
    }
}

/// A node's list: what it tracked at one capture instant.
#[derive(Debug, Clone, PartialEq)]
pub struct NodeList {
    pub node: NodeKey,
    /// Capture instant in the center's clock, ns.
    pub capture_ns: i64,
    pub objects: Vec<NodeObject>,
}

mod associate;
mod config;
mod intersect;

use associate::*;
pub use config::{Compensation, FusionConfig};
use intersect::*;

/// One object of the fused world state.
#[derive(Debug, Clone, PartialEq)]
pub struct WorldObject {
    /// Global id: stable across nodes and over time.
    pub id: u64,
    pub class: TrackClass,
    /// At the fusion instant.
    pub state: State,
    pub covariance: Cov,
    pub existence_probability: f64,
    pub length_m: f64,
    pub width_m: f64,
    pub height_m: f64,
    /// The node tracks it was fused from: (node, local id).
    pub sources: Vec<(NodeKey, u64)>,
    /// When this global id was first given, ns.
    pub first_seen_ns: i64,
}

impl WorldObject {
    #[must_use]
    pub fn position(&self) -> Vec2 {
        Vec2::new(self.state[0], self.state[1])
    }
}

/// What became of an offered list.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Offer {
    /// Held as the node's newest list.
    Accepted,
    /// Not newer than the list already held for that node: dropped.
    Superseded,
}

/// Counters of one fusion cycle.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CycleStats {
    /// Nodes whose list was used.
    pub fresh_nodes: usize,
    /// Nodes left out as stale.
    pub stale_nodes: usize,
    /// Node objects in, world objects out.
    pub objects_in: usize,
    pub objects_out: usize,
    /// Node objects left out as another's duplicate in the same list
    /// ([`FusionConfig::min_separation_m`]); not in `objects_in`.
    pub duplicates: usize,
}

#[derive(Debug, Clone)]
struct GlobalTrack {
    id: u64,
    class: TrackClass,
    state: State,
    covariance: Cov,
    first_seen_ns: i64,
    last_seen_ns: i64,
}

/// The center's fusion state: newest list per node, global tracks.
#[derive(Debug, Clone)]
pub struct Fuser {
    pub config: FusionConfig,
    latest: HashMap<NodeKey, NodeList>,
    /// Global tracks besides the world's (each world object is one, seen at
    /// `world_ns`): those unseen for at most `coast_s`.
    coasting: Vec<GlobalTrack>,
    /// The last fusion instant (`None` before the first).
    world_ns: Option<i64>,
    /// The global id each node track was last part of.
    by_source: HashMap<(NodeKey, u64), SourceId>,
    /// The previous cycle's `by_source`, emptied: its table is reused.
    by_source_spare: HashMap<(NodeKey, u64), SourceId>,
    next_id: u64,
    world: Vec<WorldObject>,
    /// Objects dropped on offer for non-finite values.
    pub dropped_objects: u64,
    /// Buffers a cycle fills and empties, kept for the next.
    scratch: Scratch,
}

/// The per-cycle buffers of [`Fuser::fuse`], holding nothing a cycle reads
/// between cycles (the vectors are empty; `sources` holds empty lists): kept
/// so that a cycle does not allocate (and the allocator does not hand back
/// to the kernel, to fault in again next cycle) its largest vectors, some
/// hundreds of kB each at 64 nodes.
#[derive(Debug, Default)]
struct Scratch {
    items: Vec<Item>,
    groups: Vec<Group>,
    /// The world before last, emptied.
    world: Vec<WorldObject>,
    /// Its objects' source lists, emptied: a new group takes one (no more
    /// are kept than the last world has objects).
    sources: Vec<Vec<(NodeKey, u64)>>,
    /// [`mark_duplicates`]' marks and order for one list.
    duplicate: Vec<bool>,
    by_x: Vec<(f64, usize)>,
}

impl Clone for Scratch {
    /// Empty: a clone has its own buffers.
    fn clone(&self) -> Self {
        Self::default()
    }
}

/// A node object predicted to the fusion instant, ready to associate.
#[derive(Debug, Clone)]
struct Item {
    node: NodeKey,
    local_id: u64,
    class: TrackClass,
    existence_probability: f64,
    /// Length, width, height, m.
    dims_m: [f64; 3],
    state: State,
    covariance: Cov,
    /// The global id this node track has been part of for at least
    /// [`ESTABLISHED_S`], if any.
    prior_id: Option<u64>,
    /// The view as captured (its position covariance floored as the
    /// predicted one's is).
    captured: Position,
    /// The global id this node track was part of in the last cycle, if it
    /// had been for at least [`ESTABLISHED_S`] (whether or not the view is
    /// still where that id's object has gone: see [`views_join`]).
    held_id: Option<u64>,
}

/// The global id a node track was last part of ([`Fuser::by_source`]).
#[derive(Debug, Clone, Copy)]
struct SourceId {
    id: u64,
    /// When the node track was last part of it.
    seen_ns: i64,
    /// Since when, without a break.
    since_ns: i64,
    /// Where the id's object was then, and its velocity (m/s, x and y).
    at: Position,
    velocity_mps: [f64; 2],
}

impl SourceId {
    /// Whether a view of the node track, `view` at `t_ns`, is still where
    /// its id's object has gone since `seen_ns` (moved on at its velocity):
    /// no farther from it than two views of different objects may be and
    /// still join ([`history_cost`]). A node track that comes back from a
    /// gap on another person, or swaps two people, is judged by its position
    /// alone.
    fn still_holds(&self, view: &Position, t_ns: i64, gate_m: f64, cfg: &FusionConfig) -> bool {
        let dt_s = (t_ns - self.seen_ns) as f64 * 1e-9;
        let moved = Position {
            xy: [
                self.at.xy[0] + self.velocity_mps[0] * dt_s,
                self.at.xy[1] + self.velocity_mps[1] * dt_s,
            ],
            cov: self.at.cov,
        };
        gated_distance(&moved, view, gate_m, cfg)
            .is_some_and(|d2| d2 + OTHER_OBJECT_COST <= cfg.gate_chi2)
    }
}

/// Objects being fused into one.
#[derive(Debug, Clone)]
struct Group {
    class: TrackClass,
    state: State,
    covariance: Cov,
    miss_all: f64,
    dims: [f64; 3],
    members: usize,
    sources: Vec<(NodeKey, u64)>,
    /// The first member's [`Item::prior_id`] that has one.
    prior_id: Option<u64>,
}

impl Fuser {
    #[must_use]
    pub fn new(config: FusionConfig) -> Self {
        Self {
            config,
            latest: HashMap::default(),
            coasting: Vec::new(),
            world_ns: None,
            by_source: HashMap::default(),
            by_source_spare: HashMap::default(),
            next_id: 1,
            world: Vec::new(),
            dropped_objects: 0,
            scratch: Scratch::default(),
        }
    }

    /// Offers a node's list. Objects with non-finite values are dropped (and
    /// counted); a list not newer than the node's current one is superseded.
    pub fn offer(&mut self, mut list: NodeList) -> Offer {
        if self
            .latest
            .get(&list.node)
            .is_some_and(|l| l.capture_ns >= list.capture_ns)
        {
            return Offer::Superseded;
        }
        let before = list.objects.len();
        list.objects.retain(NodeObject::is_finite);
        for o in &mut list.objects {
            (o.state, o.covariance) = tracking::canonical(&o.state, &o.covariance);
        }
        self.dropped_objects += (before - list.objects.len()) as u64;
        self.latest.insert(list.node, list);
        Offer::Accepted
    }

    /// Forgets a node's list (it disconnected or was removed).
    pub fn forget(&mut self, node: NodeKey) {
        self.latest.remove(&node);
    }

    /// Capture time of the newest list held for `node`.
    #[must_use]
    pub fn latest_capture_ns(&self, node: NodeKey) -> Option<i64> {
        self.latest.get(&node).map(|l| l.capture_ns)
    }

    /// Every node with a list held, and that list's capture time.
    pub fn nodes(&self) -> impl Iterator<Item = (NodeKey, i64)> + '_ {
        self.latest.values().map(|l| (l.node, l.capture_ns))
    }

    /// Global ids start at `first` (to stay unique across restarts of a
    /// center whose ids are stored).
    pub fn start_ids_at(&mut self, first: u64) {
        self.next_id = self.next_id.max(first);
    }

    /// The world of the last [`Self::fuse`].
    #[must_use]
    pub fn world(&self) -> &[WorldObject] {
        &self.world
    }

    /// Fuses the newest lists at `t_ns` and assigns global ids. Instants
    /// should not decrease: one before the last means the center's clock
    /// was set back, and everything the fuser holds is moved back by as
    /// much ([`Self::shift_instants`]).
    pub fn fuse(&mut self, t_ns: i64) -> CycleStats {
        if let Some(last_ns) = self.world_ns
            && t_ns < last_ns
        {
            self.shift_instants(t_ns - last_ns);
        }
        let cfg = self.config;
        let mut stats = CycleStats::default();
        let stale_ns = (cfg.stale_after_s * 1e9) as i64;
        let established_ns = (ESTABLISHED_S * 1e9) as i64;
        let mut nodes: Vec<&NodeList> = self.latest.values().collect();
        nodes.sort_by_key(|l| l.node);
        let mut items = std::mem::take(&mut self.scratch.items);
        items.clear();
        items.reserve(nodes.iter().map(|l| l.objects.len()).sum());
        for list in nodes {
            if t_ns.saturating_sub(list.capture_ns) > stale_ns {
                stats.stale_nodes += 1;
                continue;
            }
            stats.fresh_nodes += 1;
            let dt_s = match cfg.compensation {
                Compensation::DelayAware => (t_ns.saturating_sub(list.capture_ns) as f64 * 1e-9)
                    .clamp(-cfg.max_prediction_s, cfg.max_prediction_s),
                Compensation::Baseline => 0.0,
            };
            let by_source = &self.by_source;
            let duplicate = &mut self.scratch.duplicate;
            stats.duplicates += mark_duplicates(
                &list.objects,
                cfg.min_separation_m,
                // the node track the center has known longest first
                |o| {
                    by_source
                        .get(&(list.node, o.local_id))
                        .map_or(i64::MAX, |e| e.since_ns)
                },
                &mut self.scratch.by_x,
                duplicate,
            );
            for (o, _) in list
                .objects
                .iter()
                .zip(duplicate.iter())
                .filter(|(_, d)| !**d)
            {
                let (state, covariance) = cfg.predict(&o.state, &o.covariance, dt_s, o.class);
                let covariance = floor_position(covariance, cfg.min_sd_m(o.class));
                let view = Position::of(&state, &covariance);
                let gate_m = cfg.view_gate_m(o.class, o.class);
                let known = self
                    .by_source
                    .get(&(list.node, o.local_id))
                    .filter(|e| t_ns - e.since_ns >= established_ns);
                items.push(Item {
                    node: list.node,
                    local_id: o.local_id,
                    class: o.class,
                    existence_probability: o.existence_probability,
                    dims_m: [o.length_m, o.width_m, o.height_m],
                    state,
                    covariance,
                    prior_id: known
                        .filter(|e| e.still_holds(&view, t_ns, gate_m, &cfg))
                        .map(|e| e.id),
                    captured: Position::of(
                        &o.state,
                        &floor_position(o.covariance, cfg.min_sd_m(o.class)),
                    ),
                    held_id: known
                        .filter(|e| Some(e.seen_ns) == self.world_ns)
                        .map(|e| e.id),
                });
            }
        }
        stats.objects_in = items.len();
        let mut groups = std::mem::take(&mut self.scratch.groups);
        associate(&items, &cfg, &mut groups, &mut self.scratch.sources);
        items.clear();
        self.scratch.items = items;
        groups.retain(|g| 1.0 - g.miss_all >= cfg.min_existence_probability);
        self.assign_ids(&mut groups, t_ns);
        groups.clear();
        self.scratch.groups = groups;
        stats.objects_out = self.world.len();
        stats
    }

    /// Moves every instant the fuser holds by `shift_ns` (the center's clock
    /// was set by that much; [`Self::fuse`] does it for a step back, a caller
    /// that watches its clock for any step): the held lists, the global
    /// tracks and the node tracks' ids keep their ages. Left as they were, they would lie in
    /// the future for as long as the step: held lists fresh and every newer
    /// list superseded (the world frozen), node tracks never established,
    /// coasting tracks never expiring.
    pub fn shift_instants(&mut self, shift_ns: i64) {
        let shift = |t: &mut i64| *t = t.saturating_add(shift_ns);
        if let Some(t) = self.world_ns.as_mut() {
            shift(t);
        }
        for list in self.latest.values_mut() {
            shift(&mut list.capture_ns);
        }
        for t in &mut self.coasting {
            shift(&mut t.first_seen_ns);
            shift(&mut t.last_seen_ns);
        }
        for e in self.by_source.values_mut() {
            shift(&mut e.seen_ns);
            shift(&mut e.since_ns);
        }
        for o in &mut self.world {
            shift(&mut o.first_seen_ns);
        }
    }

    fn assign_ids(&mut self, groups: &mut Vec<Group>, t_ns: i64) {
        let cfg = self.config;
        // 1. People to recently seen tracks by position (predicted to now,
        //    gated), each vote of a group's node tracks for a track's id
        //    lowering that pair's cost: positions decide where the nodes'
        //    ids disagree (one node swapped two people), votes where the
        //    positions are ambiguous. A group may also stay unmatched at the
        //    gate's cost: a larger matching would trade one sure pair for two
        //    poor ones, a swap. Beds keep the votes' id (step 2): their fused
        //    centre jumps as their visible sides change.
        // The global tracks: the world's, then the coasting ones (indices of
        // `predicted` and `track_ids`).
        let seen = self.world.iter().map(|o| {
            (
                o.id,
                o.class,
                &o.state,
                &o.covariance,
                self.world_ns.unwrap_or(t_ns),
            )
        });
        let coasting = self
            .coasting
            .iter()
            .map(|t| (t.id, t.class, &t.state, &t.covariance, t.last_seen_ns));
        let (track_ids, predicted): (Vec<u64>, Vec<(TrackClass, Position)>) = seen
            .chain(coasting)
            .map(|(id, class, x, p, last_seen_ns)| {
                let dt = ((t_ns - last_seen_ns) as f64 * 1e-9).clamp(0.0, cfg.coast_s);
                let (xy, cov) = tracking::predict_position(x, p, dt, cfg.model(class));
                (id, (class, Position { xy, cov }))
            })
            .unzip();
        let positions: Vec<(f64, f64)> =
            predicted.iter().map(|(_, x)| (x.xy[0], x.xy[1])).collect();
        let reach_m = cfg.gate_m.max(cfg.bed_gate_m);
        let grid = FloorGrid::new(&positions, reach_m);
        let mut edges: Vec<(usize, usize, f64)> = Vec::with_capacity(groups.len() * 4);
        for (g, group) in groups.iter().enumerate() {
            if group.class == TrackClass::Bed {
                continue;
            }
            let at = Position::of(&group.state, &group.covariance);
            grid.for_each_near(at.xy[0], at.xy[1], |ti| {
                let (class, x) = &predicted[ti];
                if !compatible(group.class, *class) || *class == TrackClass::Bed {
                    return;
                }
                let Some(d2) = gated_distance(&at, x, cfg.gate_m(group.class, *class), &cfg) else {
                    return;
                };
                let vague = if cfg.ids_by_likelihood {
                    vagueness(&at, x, cfg.min_sd_m(group.class))
                } else {
                    0.0
                };
                let id = track_ids[ti];
                let votes: f64 = group
                    .sources
                    .iter()
                    .filter_map(|s| self.by_source.get(s).filter(|e| e.id == id))
                    .map(|e| {
                        if cfg.votes_by_age {
                            ((t_ns - e.since_ns) as f64 * 1e-9 / ESTABLISHED_S).clamp(0.0, 1.0)
                        } else {
                            1.0
                        }
                    })
                    .sum();
                let bonus = VOTE_BONUS * votes / group.sources.len().max(1) as f64;
                edges.push((g, ti, d2 + vague - bonus));
            });
        }
        let mut id_of: Vec<Option<u64>> = vec![None; groups.len()];
        let mut taken: HashSet<u64> = HashSet::default();
        for p in
            assignment::solve_sparse_or_miss(groups.len(), track_ids.len(), &edges, cfg.gate_chi2)
        {
            let id = track_ids[p.col];
            id_of[p.row] = Some(id);
            taken.insert(id);
        }
        // 2. The rest (beds, people outside every track's gate) keep the id
        //    their node tracks vote for: most votes first, each id once.
        let mut claims: Vec<(usize, u64, usize)> = Vec::new(); // (votes, id, group)
        for (g, group) in groups.iter().enumerate() {
            if id_of[g].is_some() {
                continue;
            }
            let start = claims.len();
            for s in &group.sources {
                if let Some(&SourceId { id, .. }) = self.by_source.get(s) {
                    match claims[start..].iter_mut().find(|c| c.1 == id) {
                        Some(c) => c.0 += 1,
                        None => claims.push((1, id, g)),
                    }
                }
            }
        }
        claims.sort_by(|a, b| b.0.cmp(&a.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
        for (_, id, g) in claims {
            if id_of[g].is_none() && !taken.contains(&id) {
                id_of[g] = Some(id);
                taken.insert(id);
            }
        }
        // 2b. People whose node tracks are all new (both nodes lost and
        //    found them again) take the nearest recently seen track left
        //    without a group, inside the Euclidean gate: that track's last
        //    velocity came from node tracks that were losing the person, so
        //    its prediction is worth less than its chi-squared gate says.
        //    The gate grows with the time the track went unseen
        //    (`reacquire_mps`): a walker may have turned meanwhile.
        let mut reacquire: Vec<(usize, usize, f64)> = Vec::new();
        let world_ns = self.world_ns.unwrap_or(t_ns);
        let last_seen_ns = |ti: usize| match ti.checked_sub(self.world.len()) {
            None => world_ns,
            Some(c) => self.coasting[c].last_seen_ns,
        };
        for (g, group) in groups.iter().enumerate() {
            if id_of[g].is_some()
                || group.class == TrackClass::Bed
                || group.sources.iter().any(|s| self.by_source.contains_key(s))
            {
                continue;
            }
            grid.for_each_near(group.state[0], group.state[1], |ti| {
                let (class, x) = &predicted[ti];
                if !compatible(group.class, *class)
                    || *class == TrackClass::Bed
                    || taken.contains(&track_ids[ti])
                {
                    return;
                }
                // the distance in gates (the track's grows with the time it
                // went unseen), scaled to gate_m: a pair beyond its gate
                // costs more than a miss, and is dropped
                let unseen_s = (t_ns - last_seen_ns(ti)) as f64 * 1e-9;
                let gate_m = (cfg.gate_m + cfg.reacquire_mps * unseen_s.max(0.0)).min(reach_m);
                let d = (x.xy[0] - group.state[0]).hypot(x.xy[1] - group.state[1]);
                reacquire.push((g, ti, d * cfg.gate_m / gate_m));
            });
        }
        for p in
            assignment::solve_sparse_or_miss(groups.len(), track_ids.len(), &reacquire, cfg.gate_m)
        {
            let id = track_ids[p.col];
            id_of[p.row] = Some(id);
            taken.insert(id);
        }
        // 3. New ids for the rest; the world is rebuilt, and the tracks
        //    left without a group coast.
        let first_seen: HashMap<u64, i64> = self
            .world
            .iter()
            .map(|o| (o.id, o.first_seen_ns))
            .chain(self.coasting.iter().map(|t| (t.id, t.first_seen_ns)))
            .collect();
        let mut world = std::mem::take(&mut self.scratch.world);
        world.clear();
        world.reserve(groups.len());
        for (group, id) in groups.drain(..).zip(id_of) {
            let id = id.unwrap_or_else(|| {
                let id = self.next_id;
                self.next_id += 1;
                id
            });
            world.push(WorldObject {
                id,
                class: group.class,
                state: group.state,
                covariance: group.covariance,
                existence_probability: 1.0 - group.miss_all,
                length_m: group.dims[0],
                width_m: group.dims[1],
                height_m: group.dims[2],
                sources: group.sources,
                first_seen_ns: first_seen.get(&id).copied().unwrap_or(t_ns),
            });
        }
        world.sort_unstable_by_key(|o| o.id); // ids are distinct
        // The tracks left without a group coast (the last world's first,
        // then those coasting already) while seen within `coast_s`.
        let coast_ns = (cfg.coast_s * 1e9) as i64;
        let keeps =
            |id: u64, last_seen_ns: i64| !taken.contains(&id) && t_ns - last_seen_ns <= coast_ns;
        let mut still: Vec<GlobalTrack> = self
            .world
            .iter()
            .filter(|o| keeps(o.id, world_ns))
            .map(|o| GlobalTrack {
                id: o.id,
                class: o.class,
                state: o.state,
                covariance: o.covariance,
                first_seen_ns: o.first_seen_ns,
                last_seen_ns: world_ns,
            })
            .collect();
        still.extend(
            self.coasting
                .drain(..)
                .filter(|t| keeps(t.id, t.last_seen_ns)),
        );
        let coasting: HashSet<u64> = still.iter().map(|t| t.id).collect();
        // Node tracks of the world, plus those that were part of an id still
        // in the world or coasting within `coast_s` (a node that sees a
        // person again under the same local id gets the old id, and its view
        // is not joined with another object's: `history_cost`).
        let mut by_source = std::mem::take(&mut self.by_source_spare);
        by_source.reserve(world.len() * 2);
        for (s, e) in self.by_source.drain() {
            // an old id lives on in this cycle's world (taken) or coasts
            let alive = taken.contains(&e.id) || coasting.contains(&e.id);
            if alive && t_ns - e.seen_ns <= coast_ns {
                by_source.insert(s, e);
            }
        }
        for o in &world {
            let (sin, cos) = o.state[2].sin_cos();
            for &s in &o.sources {
                let now = SourceId {
                    id: o.id,
                    seen_ns: t_ns,
                    since_ns: t_ns,
                    at: Position::of(&o.state, &o.covariance),
                    velocity_mps: [o.state[3] * cos, o.state[3] * sin],
                };
                by_source
                    .entry(s)
                    .and_modify(|e| {
                        let since_ns = if e.id == o.id { e.since_ns } else { t_ns };
                        *e = SourceId { since_ns, ..now };
                    })
                    .or_insert(now);
            }
        }
        self.by_source_spare = std::mem::replace(&mut self.by_source, by_source);
        self.coasting = still;
        self.scratch.world = std::mem::replace(&mut self.world, world);
        // about as many lists as the next cycle's groups will take, no more
        let spare = &mut self.scratch.sources;
        spare.extend(self.scratch.world.drain(..).map(|o| {
            let mut sources = o.sources;
            sources.clear();
            sources
        }));
        spare.truncate(self.world.len());
        self.world_ns = Some(t_ns);
    }
}

impl Group {
    /// A group of one item, its source list taken from `spare` (emptied
    /// lists of an earlier world) if there is one.
    fn of(it: &Item, spare: &mut Vec<Vec<(NodeKey, u64)>>) -> Self {
        // room for a second node's view (neighbours share a third of their
        // objects) without a reallocation
        let mut sources = spare.pop().unwrap_or_else(|| Vec::with_capacity(2));
        sources.push((it.node, it.local_id));
        Self {
            class: it.class,
            state: it.state,
            covariance: it.covariance,
            miss_all: 1.0 - it.existence_probability.clamp(0.0, 1.0),
            dims: it.dims_m,
            members: 1,
            sources,
            prior_id: it.prior_id,
        }
    }

    fn absorb(&mut self, it: &Item) {
        // (yaw, v) and (yaw + π, −v) are one motion: the item is fused in the
        // form whose heading is nearer the group's, so that two estimates of
        // one walker whose headings differ by more than a right angle (a young
        // track still finding its way) average as velocities do, not by
        // turning the heading through the angle between them.
        let (mut b, mut pb) = (it.state, it.covariance);
        if wrap_angle(b[2] - self.state[2]).abs() > std::f64::consts::FRAC_PI_2 {
            (b, pb) = tracking::reversed(&b, &pb);
        }
        b[2] = self.state[2] + wrap_angle(b[2] - self.state[2]);
        // Positions are fused with positions and motions with motions: the
        // cross terms are left out, so that two nodes' disagreement on speed
        // or heading cannot move the position they agree on ("Decoupled
        // fusion" in BENCHMARKS: with them, a young track's wrong heading
        // dragged fused walkers 0.3-0.5 m off both views).
        if let Some((x, p)) = decoupled_intersection(&self.state, &self.covariance, &b, &pb) {
            (self.state, self.covariance) = tracking::canonical(&x, &p);
            self.state[2] = wrap_angle(self.state[2]);
        }
        if self.class == TrackClass::Unknown {
            self.class = it.class;
        }
        self.miss_all *= 1.0 - it.existence_probability.clamp(0.0, 1.0);
        let m = self.members as f64;
        for (d, v) in self.dims.iter_mut().zip(it.dims_m) {
            *d = (*d * m + v) / (m + 1.0);
        }
        self.members += 1;
        self.sources.push((it.node, it.local_id));
        self.prior_id = self.prior_id.or(it.prior_id);
    }
}

#[cfg(test)]
mod tests;
