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
//!    they agree as captured ([`views_join`]);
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
use crate::tracking::{self, ClassModel, Cov, N, State, TrackClass, compatible};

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

/// Whether lists are predicted to the fusion instant.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Compensation {
    /// Predict every object from its capture time (this work).
    DelayAware,
    /// Use lists as received (the paper's baseline).
    Baseline,
}

impl Compensation {
    /// The name used on the command line and in reports.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::DelayAware => "delay-aware",
            Self::Baseline => "baseline",
        }
    }
}

/// Fusion settings.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FusionConfig {
    pub compensation: Compensation,
    /// Motion models for prediction (people; beds and robots).
    #[serde(deserialize_with = "crate::tracking::person_table")]
    pub person: ClassModel,
    #[serde(deserialize_with = "crate::tracking::bed_table")]
    pub bed: ClassModel,
    /// Association gate: squared Mahalanobis distance of two positions (χ²,
    /// 2 dof: 13.8 = 99.9 %) and a hard Euclidean bound, metres, for a
    /// fused object and a global track.
    pub gate_chi2: f64,
    pub gate_m: f64,
    /// The Euclidean bound for two nodes' views of one person, metres.
    pub view_gate_m: f64,
    /// The Euclidean bound for beds and robots (their placement from
    /// different sides differs more), metres.
    pub bed_gate_m: f64,
    /// A node whose newest list is older than this is stale: left out.
    pub stale_after_s: f64,
    /// Predictions are capped at this interval (a list this old is stale
    /// anyway).
    pub max_prediction_s: f64,
    /// A global track unseen for this long loses its id for good.
    pub coast_s: f64,
    /// Floor on each position standard deviation of a person (keeps gates
    /// and intersections well conditioned), metres.
    pub min_position_sd_m: f64,
    /// The same floor for beds and robots (a large object's reference point
    /// is less certain than its filter says), metres.
    pub bed_min_position_sd_m: f64,
    /// Fused objects less likely than this to exist are left out of the
    /// world (a track one node has been coasting on for frames, alone).
    pub min_existence_probability: f64,
    /// Two objects of one node's list, of compatible classes, whose centres
    /// are closer than this are one body, metres: no two bodies stand that
    /// close (people keep 0.45 m and more), so one is the node's duplicate
    /// track (a fragment of the body, or a track left behind when the
    /// person turned) and is left out, the node track the center has known
    /// longest kept ([`CycleStats::duplicates`]). Only within one list, at
    /// its capture instant: two nodes' views, each predicted over its own
    /// delay, do come this close for two people. 0 keeps every object.
    /// BENCHMARKS, Table III, "One body, one track".
    pub min_separation_m: f64,
    /// How long a person's velocity is remembered when the center predicts
    /// (a list over its age, a snapshot to the caller's time), seconds: with
    /// `Some(τ)` the velocity is taken to decorrelate with this time
    /// constant, so a person is moved `v τ (1 − e^(−Δt/τ))` rather than
    /// `v Δt` (the mean of a Singer / Ornstein–Uhlenbeck velocity). `None`
    /// (the default): plain CTRV, the paper's model. Beds and robots, which
    /// are driven, are always predicted at constant velocity. What it trades
    /// (shorter horizons a little better, longer ones worse in Avg. DE):
    /// BENCHMARKS, Table III, "Velocity memory".
    pub person_velocity_memory_s: Option<f64>,
    /// Whether the as-captured rules of [`views_join`] (views held as one
    /// object, views of beds or robots) also apply inside a connected
    /// component of three or more views, where assignment otherwise judges
    /// each pair at the fusion instant. Off by default: on the paper's
    /// two-node scenes it costs a little precision, on a site where three
    /// nodes overlap it gains a little (BENCHMARKS, Table III, "As captured
    /// in a larger component").
    pub captured_in_larger_groups: bool,
}

impl Default for FusionConfig {
    fn default() -> Self {
        Self {
            compensation: Compensation::DelayAware,
            person: ClassModel::person(),
            bed: ClassModel::bed(),
            gate_chi2: 13.8,
            gate_m: 1.0,
            // Two nodes' views of one person agree within about 0.3 m once
            // each is predicted to the same instant; two people walk 0.5 m
            // apart and more. 1.0 m let one node's view of a person join a
            // neighbour's object (BENCHMARKS, Table III, "The view gate").
            view_gate_m: 0.8,
            bed_gate_m: 1.5,
            stale_after_s: 1.0,
            max_prediction_s: 1.0,
            coast_s: 2.0,
            // Node filters are over-confident about where a body is (each
            // sees its near side): 0.15 m lets two nodes' views of one person
            // associate (Table III: IDF1 0.76 -> 0.82 in nine-people).
            min_position_sd_m: 0.15,
            bed_min_position_sd_m: 0.15,
            // Hides what one node alone has coasted on for two frames
            // (three-people-bed precision 0.69 -> 0.80 at no recall cost).
            min_existence_probability: 0.8,
            min_separation_m: 0.3,
            person_velocity_memory_s: None,
            captured_in_larger_groups: false,
        }
    }
}

impl FusionConfig {
    /// The motion model the center predicts `class` with.
    #[must_use]
    pub fn model(&self, class: TrackClass) -> &ClassModel {
        match class {
            TrackClass::Bed | TrackClass::Robot => &self.bed,
            TrackClass::Person | TrackClass::Unknown => &self.person,
        }
    }

    /// `(state, cov)` predicted by `dt_s` with `class`'s motion model, a
    /// person's displacement shortened by [`Self::person_velocity_memory_s`].
    #[must_use]
    pub fn predict(&self, state: &State, cov: &Cov, dt_s: f64, class: TrackClass) -> (State, Cov) {
        let model = self.model(class);
        let person = std::ptr::eq(model, &self.person);
        let dt_s = match self.person_velocity_memory_s {
            // the expected displacement of an OU velocity over |dt|, signed
            Some(tau_s) if person => tau_s * (1.0 - (-dt_s.abs() / tau_s).exp()) * dt_s.signum(),
            _ => dt_s,
        };
        tracking::predict(state, cov, dt_s, model)
    }

    /// Checks the values.
    ///
    /// # Errors
    /// A non-finite or non-positive gate, age or floor: every bad value
    /// ([`Self::problems`]), joined by "; ".
    pub fn validate(&self) -> Result<(), String> {
        self.checked().into_result()
    }

    /// Every bad value, each named by its `[fusion]` key with the reason
    /// (none: the settings are valid).
    #[must_use]
    pub fn problems(&self) -> Vec<String> {
        self.checked().into_vec()
    }

    fn checked(&self) -> crate::problems::Problems {
        let mut problems = crate::problems::Problems::new();
        for (name, v) in [
            ("gate_chi2", self.gate_chi2),
            ("gate_m", self.gate_m),
            ("view_gate_m", self.view_gate_m),
            ("bed_gate_m", self.bed_gate_m),
            ("stale_after_s", self.stale_after_s),
            ("max_prediction_s", self.max_prediction_s),
            ("coast_s", self.coast_s),
            ("min_position_sd_m", self.min_position_sd_m),
            ("bed_min_position_sd_m", self.bed_min_position_sd_m),
        ] {
            problems.positive(&format!("fusion.{name}"), v);
        }
        if let Some(tau_s) = self.person_velocity_memory_s
            && !(tau_s.is_finite() && tau_s > 0.0)
        {
            problems.push(format!(
                "fusion.person_velocity_memory_s must be a finite number > 0 (leave it out for plain CTRV), not {tau_s}"
            ));
        }
        if !(self.min_separation_m.is_finite() && self.min_separation_m >= 0.0) {
            problems.push(format!(
                "fusion.min_separation_m must be a finite number >= 0 (0 keeps every object), not {}",
                self.min_separation_m
            ));
        }
        if !(0.0..=1.0).contains(&self.min_existence_probability) {
            problems.push(format!(
                "fusion.min_existence_probability must be in [0, 1], not {}",
                self.min_existence_probability
            ));
        }
        problems
    }

    /// The Euclidean bound for a fused object and a global track: a bed's
    /// if either is a bed or robot.
    fn gate_m(&self, a: TrackClass, b: TrackClass) -> f64 {
        self.pair_gate_m(a, b, self.gate_m)
    }

    /// The Euclidean bound for two nodes' views: a bed's if either is a bed
    /// or robot.
    fn view_gate_m(&self, a: TrackClass, b: TrackClass) -> f64 {
        self.pair_gate_m(a, b, self.view_gate_m)
    }

    fn pair_gate_m(&self, a: TrackClass, b: TrackClass, person_m: f64) -> f64 {
        if driven(a) || driven(b) {
            self.bed_gate_m
        } else {
            person_m
        }
    }

    fn min_sd_m(&self, class: TrackClass) -> f64 {
        match class {
            TrackClass::Bed | TrackClass::Robot => self.bed_min_position_sd_m,
            TrackClass::Person | TrackClass::Unknown => self.min_position_sd_m,
        }
    }
}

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
        let grid = FloorGrid::new(&positions, cfg.gate_m.max(cfg.bed_gate_m));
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
                let id = track_ids[ti];
                let votes = group
                    .sources
                    .iter()
                    .filter(|s| self.by_source.get(s).is_some_and(|e| e.id == id))
                    .count();
                let bonus = VOTE_BONUS * votes as f64 / group.sources.len().max(1) as f64;
                edges.push((g, ti, d2 - bonus));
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
        let mut reacquire: Vec<(usize, usize, f64)> = Vec::new();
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
                // a pair beyond the gate costs more than a miss: dropped
                let d = (x.xy[0] - group.state[0]).hypot(x.xy[1] - group.state[1]);
                reacquire.push((g, ti, d));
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
        let world_ns = self.world_ns.unwrap_or(t_ns);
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

fn floor_position(mut p: Cov, min_sd_m: f64) -> Cov {
    let floor = min_sd_m * min_sd_m;
    p[0][0] = p[0][0].max(floor);
    p[1][1] = p[1][1].max(floor);
    p
}

/// A position and its covariance: what gating reads of an estimate.
#[derive(Debug, Clone, Copy)]
struct Position {
    xy: [f64; 2],
    cov: [[f64; 2]; 2],
}

impl Position {
    fn of(x: &State, p: &Cov) -> Self {
        Self {
            xy: [x[0], x[1]],
            cov: [[p[0][0], p[0][1]], [p[1][0], p[1][1]]],
        }
    }
}

/// Squared Mahalanobis distance of two positions if inside the gates.
fn gated_distance(a: &Position, b: &Position, gate_m: f64, cfg: &FusionConfig) -> Option<f64> {
    let (pa, pb) = (&a.cov, &b.cov);
    let (a, b) = (&a.xy, &b.xy);
    let r = [b[0] - a[0], b[1] - a[1]];
    if r[0] * r[0] + r[1] * r[1] > gate_m * gate_m {
        return None;
    }
    let s = [
        [pa[0][0] + pb[0][0], pa[0][1] + pb[0][1]],
        [pa[1][0] + pb[1][0], pa[1][1] + pb[1][1]],
    ];
    let det = s[0][0] * s[1][1] - s[0][1] * s[1][0];
    if !(det.is_finite() && det > 1e-18) {
        return None;
    }
    let d2 =
        (r[0] * (s[1][1] * r[0] - s[0][1] * r[1]) + r[1] * (s[0][0] * r[1] - s[1][0] * r[0])) / det;
    (d2 <= cfg.gate_chi2).then_some(d2)
}

/// What joining two nodes' views costs on top of their squared Mahalanobis
/// distance, by the global ids their node tracks have been part of for at
/// least [`ESTABLISHED_S`] ([`Item::prior_id`]): views of two different
/// world objects join only well inside the gate (two people walking side by
/// side, each node losing sight of a different one, are not one person
/// halfway between them, while two views of one person, some 0.3 m apart,
/// still are); views of one object keep together a little more readily; a
/// node track without an established id (one a node started on a ghost or on
/// two people at once) is judged by its position alone.
fn history_cost(a: Option<u64>, b: Option<u64>) -> f64 {
    match (a, b) {
        (Some(a), Some(b)) if a == b => -SAME_OBJECT_BONUS,
        (Some(_), Some(_)) => OTHER_OBJECT_COST,
        _ => 0.0,
    }
}

/// [`history_cost`] of views of two different world objects: with
/// `gate_chi2` 13.8 they join only within a squared Mahalanobis distance of
/// 3.8 (BENCHMARKS, Table III, "Association memory").
const OTHER_OBJECT_COST: f64 = 10.0;
/// [`history_cost`] of views of one world object (a bonus).
const SAME_OBJECT_BONUS: f64 = 2.0;
/// How long a node track must have been part of one global id, without a
/// break, before [`history_cost`] trusts that id, seconds: a track a node
/// started on a ghost or a merged blob is judged by its position.
const ESTABLISHED_S: f64 = 1.0;

/// How much a unanimous vote of a group's node tracks for a track's id
/// lowers that pair's cost (a squared Mahalanobis distance, gated at
/// `gate_chi2`).
const VOTE_BONUS: f64 = 6.0;

/// Most cells per item the [`FloorGrid`] allocates; past it cells grow
/// (exact still, only more candidates).
const GRID_CELLS_PER_ITEM: usize = 4;

/// Point (item, track) indices binned by floor cell (a counting sort into a dense grid).
struct FloorGrid {
    x0_m: f64,
    y0_m: f64,
    per_cell: f64,
    nx: usize,
    ny: usize,
    /// Items of cell c are `items[start[c]..start[c + 1]]`.
    start: Vec<u32>,
    items: Vec<u32>,
}

impl FloorGrid {
    fn new(points: &[(f64, f64)], min_cell_m: f64) -> Self {
        let (mut x0, mut y0, mut x1, mut y1) = (0.0_f64, 0.0_f64, 0.0_f64, 0.0_f64);
        for (k, &(x, y)) in points.iter().enumerate() {
            if k == 0 {
                (x0, y0, x1, y1) = (x, y, x, y);
            }
            (x0, y0, x1, y1) = (x0.min(x), y0.min(y), x1.max(x), y1.max(y));
        }
        let cells = |c: f64, span: f64| ((span / c) as usize).saturating_add(1);
        let budget = points.len() * GRID_CELLS_PER_ITEM + 64;
        let mut cell_m = min_cell_m.max(1e-3);
        while cells(cell_m, x1 - x0).saturating_mul(cells(cell_m, y1 - y0)) > budget {
            cell_m *= 2.0;
        }
        let (nx, ny) = (cells(cell_m, x1 - x0), cells(cell_m, y1 - y0));
        let mut grid = Self {
            x0_m: x0,
            y0_m: y0,
            per_cell: 1.0 / cell_m,
            nx,
            ny,
            start: vec![0; nx * ny + 1],
            items: vec![0; points.len()],
        };
        let cell_of: Vec<usize> = points
            .iter()
            .map(|&(x, y)| {
                let (cx, cy) = grid.cell(x, y);
                cy * nx + cx
            })
            .collect();
        for &c in &cell_of {
            grid.start[c + 1] += 1;
        }
        for c in 0..nx * ny {
            grid.start[c + 1] += grid.start[c];
        }
        let mut fill = grid.start.clone();
        for (i, &c) in cell_of.iter().enumerate() {
            grid.items[fill[c] as usize] = i as u32;
            fill[c] += 1;
        }
        grid
    }

    fn cell(&self, x: f64, y: f64) -> (usize, usize) {
        // `as` saturates: NaN and negatives give 0
        (
            (((x - self.x0_m) * self.per_cell) as usize).min(self.nx - 1),
            (((y - self.y0_m) * self.per_cell) as usize).min(self.ny - 1),
        )
    }

    /// Every item in the 3×3 cells around (x, y).
    fn for_each_near(&self, x: f64, y: f64, mut f: impl FnMut(usize)) {
        let (cx, cy) = self.cell(x, y);
        for gy in cy.saturating_sub(1)..=(cy + 1).min(self.ny - 1) {
            let row = gy * self.nx;
            let (lo, hi) = (cx.saturating_sub(1), (cx + 1).min(self.nx - 1));
            let (from, to) = (
                self.start[row + lo] as usize,
                self.start[row + hi + 1] as usize,
            );
            for &j in &self.items[from..to] {
                f(j as usize);
            }
        }
    }
}

/// Marks in `duplicate` (one flag per object) each object of one node's list
/// whose centre lies within `min_separation_m` of a kept object of a
/// compatible class ([`FusionConfig::min_separation_m`]), the objects taken
/// in order of `since` (smaller first: known longer), then of existence
/// probability (higher first), then of local id; returns how many. A sweep
/// along x finds the close pairs; a list without one (nearly all) costs a
/// sort of its objects.
fn mark_duplicates(
    objects: &[NodeObject],
    min_separation_m: f64,
    since: impl Fn(&NodeObject) -> i64,
    by_x: &mut Vec<(f64, usize)>,
    duplicate: &mut Vec<bool>,
) -> usize {
    duplicate.clear();
    duplicate.resize(objects.len(), false);
    if min_separation_m.is_nan() || min_separation_m <= 0.0 || objects.len() < 2 {
        return 0;
    }
    let r2 = min_separation_m * min_separation_m;
    let close = |a: &NodeObject, b: &NodeObject| {
        compatible(a.class, b.class)
            && (a.state[0] - b.state[0]).powi(2) + (a.state[1] - b.state[1]).powi(2) < r2
    };
    by_x.clear();
    by_x.extend(objects.iter().enumerate().map(|(i, o)| (o.state[0], i)));
    by_x.sort_unstable_by(|a, b| a.0.total_cmp(&b.0));
    let any_close = by_x.iter().enumerate().any(|(k, &(x, i))| {
        by_x[k + 1..]
            .iter()
            .take_while(|&&(xj, _)| xj - x < min_separation_m)
            .any(|&(_, j)| close(&objects[i], &objects[j]))
    });
    if !any_close {
        return 0;
    }
    // rare: non-maximum suppression over the whole list
    by_x.sort_by(|&(_, i), &(_, j)| {
        let (a, b) = (&objects[i], &objects[j]);
        since(a)
            .cmp(&since(b))
            .then(b.existence_probability.total_cmp(&a.existence_probability))
            .then(a.local_id.cmp(&b.local_id))
    });
    let mut count = 0;
    for (k, &(_, i)) in by_x.iter().enumerate() {
        let dup = by_x[..k]
            .iter()
            .any(|&(_, j)| !duplicate[j] && close(&objects[i], &objects[j]));
        duplicate[i] = dup;
        count += usize::from(dup);
    }
    count
}

/// Whether two views of different nodes are of one object: within the gates
/// at the fusion instant, with what their node tracks' histories say
/// ([`history_cost`]); or within the gates as captured, where
/// - both node tracks were parts of one global object in the last cycle and
///   had been for at least [`ESTABLISHED_S`] (with the same-id bonus), or
/// - both are beds or robots ([`driven`]; with the histories' cost).
///
/// Predicting a view carries its node's motion estimate forward, and a
/// track whose velocity went wrong (a walker's track that jumped, a bed's
/// that lags as the part of it a node sees slides) drifts from the other
/// node's view by the prediction alone: the object the world has known as
/// one for a second is not split for that (BENCHMARKS, Table III, "Held
/// together"), nor is a bed or robot, which is pushed or driven and does
/// not swerve within a delay, so that its two views parting only once
/// predicted say that their velocities disagree, not that there are two
/// ("Driven objects as captured"). A pair linked only as captured is joined
/// where it is a component of its own; in a larger one, assignment judges it
/// at the fusion instant, or with [`captured_cost`] where
/// [`FusionConfig::captured_in_larger_groups`] is on.
fn views_join(a: &Item, b: &Item, cfg: &FusionConfig) -> bool {
    if !compatible(a.class, b.class) {
        return false;
    }
    gated_distance(
        &Position::of(&a.state, &a.covariance),
        &Position::of(&b.state, &b.covariance),
        cfg.view_gate_m(a.class, b.class),
        cfg,
    )
    .is_some_and(|d2| d2 + history_cost(a.prior_id, b.prior_id) <= cfg.gate_chi2)
        || captured_cost(a, b, cfg).is_some()
}

/// The cost of joining two views of compatible classes as captured (the
/// rules of [`views_join`] past the fusion instant's gates), the lower of
/// the rules that apply, or `None` where none applies within the gates.
fn captured_cost(a: &Item, b: &Item, cfg: &FusionConfig) -> Option<f64> {
    let held = a.held_id.is_some() && a.held_id == b.held_id;
    let both_driven = driven(a.class) && driven(b.class);
    if !held && !both_driven {
        return None;
    }
    let d2 = gated_distance(
        &a.captured,
        &b.captured,
        cfg.view_gate_m(a.class, b.class),
        cfg,
    )?;
    let cost = if held {
        d2 - SAME_OBJECT_BONUS
    } else {
        d2 + history_cost(a.prior_id, b.prior_id)
    };
    (cost <= cfg.gate_chi2).then_some(cost)
}

/// Beds and robots: pushed or driven, predicted at constant velocity, gated
/// with [`FusionConfig::bed_gate_m`].
fn driven(class: TrackClass) -> bool {
    matches!(class, TrackClass::Bed | TrackClass::Robot)
}

/// Groups the items: pairs within the gates (different nodes) form connected
/// components; inside one, nodes join in key order, each by Hungarian
/// assignment to the groups built so far.
fn associate(
    items: &[Item],
    cfg: &FusionConfig,
    out: &mut Vec<Group>,
    sources: &mut Vec<Vec<(NodeKey, u64)>>,
) {
    let n = items.len();
    // Candidate pairs through a dense floor grid with cells at least the
    // Euclidean gate (grown if the items spread far), filled by counting
    // sort: each item meets the items of its 3×3 cells.
    let positions: Vec<(f64, f64)> = items.iter().map(|it| (it.state[0], it.state[1])).collect();
    let grid = FloorGrid::new(&positions, cfg.view_gate_m.max(cfg.bed_gate_m));
    let mut parent: Vec<usize> = (0..n).collect();
    fn find(parent: &mut [usize], mut i: usize) -> usize {
        while parent[i] != i {
            parent[i] = parent[parent[i]];
            i = parent[i];
        }
        i
    }
    for (i, it) in items.iter().enumerate() {
        grid.for_each_near(it.state[0], it.state[1], |j| {
            if j <= i || items[j].node == it.node {
                return;
            }
            if views_join(it, &items[j], cfg) {
                let (ri, rj) = (find(&mut parent, i), find(&mut parent, j));
                if ri != rj {
                    parent[ri.max(rj)] = ri.min(rj);
                }
            }
        });
    }
    // Components by root, members in index order (a counting sort).
    let roots: Vec<usize> = (0..n).map(|i| find(&mut parent, i)).collect();
    let mut start = vec![0_usize; n + 1];
    for &r in &roots {
        start[r + 1] += 1;
    }
    for r in 0..n {
        start[r + 1] += start[r];
    }
    let mut by_root = vec![0_usize; n];
    let mut fill = start.clone();
    for (i, &r) in roots.iter().enumerate() {
        by_root[fill[r]] = i;
        fill[r] += 1;
    }
    out.clear();
    out.reserve(n);
    let mut seeds: Vec<usize> = Vec::new();
    for root in 0..n {
        let members = &by_root[start[root]..start[root + 1]];
        if members.is_empty() {
            continue;
        }
        match members[..] {
            [only] => {
                out.push(Group::of(&items[only], sources));
                continue;
            }
            // two items of different nodes, linked through the gates: the
            // 1 × 1 assignment below would join them
            [a, b] if items[a].node != items[b].node => {
                let mut g = Group::of(&items[a], sources);
                g.absorb(&items[b]);
                out.push(g);
                continue;
            }
            _ => {}
        }
        // Items are in node order already (nodes were visited sorted). The
        // component's groups are `out[first..]`.
        let first = out.len();
        // the item each of the component's groups began with (its view as
        // captured stands for the group's: `captured_cost`)
        seeds.clear();
        let mut k = 0;
        while k < members.len() {
            let node = items[members[k]].node;
            let mut end = k;
            while end < members.len() && items[members[end]].node == node {
                end += 1;
            }
            let batch = &members[k..end];
            if out.len() == first {
                out.extend(batch.iter().map(|&i| Group::of(&items[i], sources)));
                seeds.extend_from_slice(batch);
                k = end;
                continue;
            }
            let groups = &mut out[first..];
            let costs = CostMatrix::from_fn(groups.len(), batch.len(), |r, c| {
                let g = &groups[r];
                let o = &items[batch[c]];
                if !compatible(g.class, o.class) {
                    return f64::INFINITY;
                }
                gated_distance(
                    &Position::of(&g.state, &g.covariance),
                    &Position::of(&o.state, &o.covariance),
                    cfg.view_gate_m(g.class, o.class),
                    cfg,
                )
                .map(|d2| d2 + history_cost(g.prior_id, o.prior_id))
                .filter(|&cost| cost <= cfg.gate_chi2)
                .or_else(|| {
                    cfg.captured_in_larger_groups
                        .then(|| captured_cost(&items[seeds[r]], o, cfg))
                        .flatten()
                })
                .unwrap_or(f64::INFINITY)
            });
            let mut used = vec![false; batch.len()];
            for p in assignment::solve_or_miss(&costs, cfg.gate_chi2) {
                used[p.col] = true;
                groups[p.row].absorb(&items[batch[p.col]]);
            }
            for (c, &i) in batch.iter().enumerate() {
                if !used[c] {
                    out.push(Group::of(&items[i], sources));
                    seeds.push(i);
                }
            }
            k = end;
        }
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

/// Covariance intersection of two estimates of one state, the position and
/// the motion fused apart: the terms that couple the position (x, y) with the
/// motion (yaw, speed, yaw rate) are taken as zero in both inputs (and are
/// zero in the result), so the intersection is that of the 2 × 2 position
/// block and of the 3 × 3 motion block, each with the one weight chosen from
/// the positions' uncertainty (fast CI: ω = tr Pb / (tr Pa + tr Pb) over the
/// position block). The same numbers as [`covariance_intersection`] of the
/// [`decoupled`] matrices (a test checks it value for value), for about a
/// quarter of the arithmetic. `None` if a block is singular.
fn decoupled_intersection(a: &State, pa: &Cov, b: &State, pb: &Cov) -> Option<(State, Cov)> {
    const P: usize = 2;
    const M: usize = N - P;
    let w = ci_weight(pa, pb);
    fn vector<const K: usize>(v: &State, off: usize) -> [f64; K] {
        std::array::from_fn(|i| v[off + i])
    }
    fn block<const K: usize>(p: &Cov, off: usize) -> [[f64; K]; K] {
        std::array::from_fn(|i| std::array::from_fn(|j| p[off + i][off + j]))
    }
    let (xp, pp) = intersect::<P>(
        &vector(a, 0),
        &block(pa, 0),
        &vector(b, 0),
        &block(pb, 0),
        w,
    )?;
    let (xm, pm) = intersect::<M>(
        &vector(a, P),
        &block(pa, P),
        &vector(b, P),
        &block(pb, P),
        w,
    )?;
    let mut x = [0.0; N];
    let mut p = [[0.0; N]; N];
    for i in 0..P {
        x[i] = xp[i];
        p[i][..P].copy_from_slice(&pp[i]);
    }
    for i in 0..M {
        x[P + i] = xm[i];
        p[P + i][P..].copy_from_slice(&pm[i]);
    }
    Some((x, p))
}

/// Covariance intersection of two estimates of one state, the weight chosen
/// from the positions' uncertainty (as [`decoupled_intersection`]), the
/// cross terms kept. `None` if a matrix is singular.
#[cfg(test)]
fn covariance_intersection(a: &State, pa: &Cov, b: &State, pb: &Cov) -> Option<(State, Cov)> {
    intersect::<N>(a, pa, b, pb, ci_weight(pa, pb))
}

/// ω = tr Pb / (tr Pa + tr Pb) over the position block.
fn ci_weight(pa: &Cov, pb: &Cov) -> f64 {
    let (ta, tb) = (pa[0][0] + pa[1][1], pb[0][0] + pb[1][1]);
    if ta + tb > 0.0 { tb / (ta + tb) } else { 0.5 }
}

/// `K`-dimensional covariance intersection with weight `w` on `a`: `P = (ω
/// A⁻¹ + (1 − ω) B⁻¹)⁻¹`, `x = P (ω A⁻¹ a + (1 − ω) B⁻¹ b)`. `None` if a
/// matrix is singular or the result is not finite.
fn intersect<const K: usize>(
    a: &[f64; K],
    pa: &[[f64; K]; K],
    b: &[f64; K],
    pb: &[[f64; K]; K],
    w: f64,
) -> Option<([f64; K], [[f64; K]; K])> {
    // With M = ω B + (1 − ω) A: (ω A⁻¹ + (1 − ω) B⁻¹)⁻¹ = B M⁻¹ A, and
    // x = P (ω A⁻¹ a + (1 − ω) B⁻¹ b) = ω B M⁻¹ a + (1 − ω) A M⁻¹ b.
    // One inversion instead of three.
    let (ra, rb) = (regularize(pa), regularize(pb));
    let mut m = [[0.0; K]; K];
    for i in 0..K {
        for j in 0..K {
            m[i][j] = w * rb[i][j] + (1.0 - w) * ra[i][j];
        }
    }
    let mi = invert(&m)?;
    let bm = tracking::mul(&rb, &mi);
    let am = tracking::mul(&ra, &mi);
    let p = tracking::symmetrize(tracking::mul(&bm, &ra));
    let mut x = [0.0; K];
    for i in 0..K {
        x[i] = (0..K)
            .map(|j| w * bm[i][j] * a[j] + (1.0 - w) * am[i][j] * b[j])
            .sum();
    }
    x.iter().all(|v| v.is_finite()).then_some((x, p))
}

/// The covariance without the terms that couple the position (x, y) with
/// the motion (yaw, speed, yaw rate).
#[cfg(test)]
fn decoupled(p: &Cov) -> Cov {
    let mut q = *p;
    for i in 0..2 {
        for j in 2..N {
            q[i][j] = 0.0;
            q[j][i] = 0.0;
        }
    }
    q
}

/// Adds a tiny diagonal so that blocks held at zero (a bed's yaw rate) do
/// not make the matrix singular.
fn regularize<const K: usize>(p: &[[f64; K]; K]) -> [[f64; K]; K] {
    let mut q = *p;
    for i in 0..K {
        q[i][i] += 1e-9;
    }
    q
}

/// Gauss–Jordan inverse with partial pivoting.
fn invert<const K: usize>(m: &[[f64; K]; K]) -> Option<[[f64; K]; K]> {
    let mut a = *m;
    let mut inv = tracking::identity::<K>();
    for col in 0..K {
        let pivot = (col..K).max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs()))?;
        if a[pivot][col].abs().is_nan() || a[pivot][col].abs() <= 1e-15 {
            return None;
        }
        a.swap(col, pivot);
        inv.swap(col, pivot);
        let d = a[col][col];
        for j in 0..K {
            a[col][j] /= d;
            inv[col][j] /= d;
        }
        for i in 0..K {
            if i != col {
                let f = a[i][col];
                if f != 0.0 {
                    for j in 0..K {
                        a[i][j] -= f * a[col][j];
                        inv[i][j] -= f * inv[col][j];
                    }
                }
            }
        }
    }
    Some(inv)
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: i64 = 1_000_000;

    fn person(local_id: u64, x: f64, y: f64, speed: f64, sd: f64) -> NodeObject {
        let mut p = [[0.0; N]; N];
        p[0][0] = sd * sd;
        p[1][1] = sd * sd;
        p[2][2] = 0.05;
        p[3][3] = 0.04;
        p[4][4] = 0.05;
        NodeObject {
            local_id,
            class: TrackClass::Person,
            state: [x, y, 0.0, speed, 0.0],
            covariance: p,
            existence_probability: 0.9,
            length_m: 0.4,
            width_m: 0.5,
            height_m: 1.7,
        }
    }

    fn list(node: NodeKey, capture_ns: i64, objects: Vec<NodeObject>) -> NodeList {
        NodeList {
            node,
            capture_ns,
            objects,
        }
    }

    #[test]
    fn a_cycle_gives_what_a_fresh_copy_gives_whatever_its_buffers_held() {
        // The crowd grows and shrinks from cycle to cycle, so the kept
        // buffers (scratch) hold more or fewer old objects than a cycle
        // needs; a clone starts with none. Both must fuse the same world.
        let mut f = Fuser::new(FusionConfig::default());
        for k in 0..40_i64 {
            let t = k * 100 * MS;
            let n = 1 + (k * 7 % 12) as u64;
            let at = |i: u64| (i as f64 * 1.5, 0.2 * (k as f64 * 0.1).sin());
            let seen_by_0 = (0..n).map(|i| person(i, at(i).0, at(i).1, 1.0, 0.1));
            let seen_by_1 = (0..n)
                .filter(|i| i % 3 != 0)
                .map(|i| person(100 + i, at(i).0 + 0.05, at(i).1, 1.0, 0.1));
            f.offer(list(0, t - 20 * MS, seen_by_0.collect()));
            f.offer(list(1, t - 30 * MS, seen_by_1.collect()));
            let mut fresh = f.clone();
            assert!(fresh.scratch.world.capacity() == 0 && fresh.scratch.sources.is_empty());
            assert_eq!(f.fuse(t), fresh.fuse(t), "cycle {k}");
            assert_eq!(f.world(), fresh.world(), "cycle {k}");
            assert_eq!(f.world().len() as u64, n, "cycle {k}");
            assert!(f.scratch.sources.len() <= f.world().len());
            assert!(f.scratch.items.is_empty() && f.scratch.groups.is_empty());
        }
    }

    #[test]
    fn two_views_join_only_within_the_view_gate() {
        // uncertain views (sd 0.4 m): the χ² gate alone would join them
        let count = |dx: f64, view_gate_m: f64| {
            let mut f = Fuser::new(FusionConfig {
                view_gate_m,
                ..FusionConfig::default()
            });
            f.offer(list(1, 0, vec![person(1, 0.0, 0.0, 0.0, 0.4)]));
            f.offer(list(2, 0, vec![person(1, dx, 0.0, 0.0, 0.4)]));
            f.fuse(0);
            f.world().len()
        };
        let gate = FusionConfig::default().view_gate_m;
        assert_eq!(count(0.3, gate), 1, "one person seen from two sides");
        assert_eq!(count(gate + 0.1, gate), 2, "two people side by side");
        assert_eq!(count(gate + 0.1, gate + 0.2), 1, "a wider gate joins them");
    }

    #[test]
    fn a_view_whose_velocity_went_wrong_stays_with_the_object_it_has_been_part_of() {
        // Two nodes see a walker at 1 m/s along x, node 2's view 0.45 m to
        // its side; each list is fused 100 ms after its capture. In the last
        // cycle node 2's track reads 4 m/s away from node 1's view (a track
        // that jumped): predicted to the fusion instant the views are 0.86 m
        // apart, past the view gate; as captured they are 0.45 m apart.
        let objects_at_the_end = |cycles: i64| {
            let mut f = Fuser::new(FusionConfig::default());
            for k in 0..cycles {
                let t = k * 100 * MS;
                let x = 0.1 * k as f64;
                let mut two = person(21, x, 0.45, 1.0, 0.15);
                if k == cycles - 1 {
                    two.state[2] = std::f64::consts::FRAC_PI_2;
                    two.state[3] = 4.0;
                }
                f.offer(list(1, t - 100 * MS, vec![person(11, x, 0.0, 1.0, 0.15)]));
                f.offer(list(2, t - 100 * MS, vec![two]));
                f.fuse(t);
                if k < cycles - 1 {
                    assert_eq!(f.world().len(), 1, "k = {k}: {:?}", f.world());
                }
            }
            f.world().len()
        };
        assert_eq!(objects_at_the_end(16), 1, "one object for 1.5 s stays one");
        assert_eq!(
            objects_at_the_end(6),
            2,
            "after 0.5 s the prediction decides"
        );
        assert_eq!(
            objects_at_the_end(1),
            2,
            "views with no history: two objects"
        );
    }

    #[test]
    fn a_beds_two_views_that_part_only_once_predicted_stay_one_bed() {
        // A bed pushed at 0.75 m/s along x; node 2's track of it sits 0.75 m
        // behind node 1's and lags at 0.1 m/s. Both lists are fused 200 ms
        // after their capture, with no history: as captured the views are
        // within the gates, predicted they are 0.88 m apart, past them. A
        // third node that sees the bed as node 1 does makes the three views
        // one component, which assignment splits, unless
        // `captured_in_larger_groups` judges the lagging view as captured
        // there too.
        let objects = |class: TrackClass, nodes: u32, in_larger: bool| {
            let view = |id: u64, x: f64, speed: f64| {
                let mut o = person(id, x, 0.0, speed, 0.15);
                o.class = class;
                o.covariance[4][4] = 0.0;
                o
            };
            let mut f = Fuser::new(FusionConfig {
                captured_in_larger_groups: in_larger,
                ..FusionConfig::default()
            });
            f.offer(list(1, 0, vec![view(11, 5.0, 0.75)]));
            f.offer(list(2, 0, vec![view(21, 4.25, 0.1)]));
            if nodes == 3 {
                f.offer(list(3, 0, vec![view(31, 5.05, 0.75)]));
            }
            f.fuse(200 * MS);
            f.world().len()
        };
        for (nodes, in_larger) in [(2, false), (2, true), (3, true)] {
            let objects = |class| objects(class, nodes, in_larger);
            assert_eq!(objects(TrackClass::Bed), 1, "a bed does not swerve");
            assert_eq!(objects(TrackClass::Robot), 1);
            assert_eq!(
                objects(TrackClass::Person),
                2,
                "two walkers may part: the prediction decides"
            );
        }
        // by default assignment judges a component of three at the instant
        assert_eq!(objects(TrackClass::Bed, 3, false), 2);
    }

    #[test]
    fn a_list_captured_150_ms_ago_is_predicted_to_now() {
        for (mode, expect_x) in [
            (Compensation::DelayAware, 2.15),
            (Compensation::Baseline, 2.0),
        ] {
            let mut f = Fuser::new(FusionConfig {
                compensation: mode,
                ..FusionConfig::default()
            });
            assert_eq!(
                f.offer(list(1, 0, vec![person(7, 2.0, 1.0, 1.0, 0.05)])),
                Offer::Accepted
            );
            let stats = f.fuse(150 * MS);
            assert_eq!((stats.fresh_nodes, stats.objects_out), (1, 1));
            let o = &f.world()[0];
            assert!(
                (o.state[0] - expect_x).abs() < 1e-9,
                "{mode:?}: {}",
                o.state[0]
            );
            if mode == Compensation::DelayAware {
                assert!(
                    o.covariance[0][0] > 0.05 * 0.05,
                    "prediction grows the covariance"
                );
            }
        }
    }

    #[test]
    fn a_persons_prediction_can_remember_velocity_for_a_while_and_a_beds_keeps_it() {
        let walker = person(1, 0.0, 0.0, 1.2, 0.05);
        let x_after = |cfg: &FusionConfig, class: TrackClass, dt_s: f64| {
            cfg.predict(&walker.state, &walker.covariance, dt_s, class)
                .0[0]
        };
        // the default is plain CTRV
        let plain = FusionConfig::default();
        assert!((x_after(&plain, TrackClass::Person, 0.15) - 0.18).abs() < 1e-12);
        // v τ (1 − e^(−Δt/τ)): shorter than v Δt, by more the longer the delay
        let tau_s = 3.0;
        let cfg = FusionConfig {
            person_velocity_memory_s: Some(tau_s),
            ..plain
        };
        assert!(cfg.validate().is_ok());
        for dt_s in [0.05, 0.15, 1.0] {
            let x = x_after(&cfg, TrackClass::Person, dt_s);
            assert!((x - 1.2 * tau_s * (1.0 - (-dt_s / tau_s).exp())).abs() < 1e-12);
            assert!(x < 1.2 * dt_s && x > 1.2 * dt_s * (1.0 - dt_s / (2.0 * tau_s)));
            // retrodiction is the mirror image
            assert!((x_after(&cfg, TrackClass::Person, -dt_s) + x).abs() < 1e-12);
            // a bed or robot is driven: constant velocity
            for class in [TrackClass::Bed, TrackClass::Robot] {
                assert!((x_after(&cfg, class, dt_s) - 1.2 * dt_s).abs() < 1e-12);
            }
        }
        for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            let e = FusionConfig {
                person_velocity_memory_s: Some(bad),
                ..cfg
            }
            .validate()
            .unwrap_err();
            assert!(e.contains("fusion.person_velocity_memory_s"), "{e}");
        }
    }

    #[test]
    fn two_nodes_seeing_one_person_give_one_object_and_a_tighter_estimate() {
        // Floors below the inputs' spreads, so the intersection shows.
        let mut f = Fuser::new(FusionConfig {
            min_position_sd_m: 0.01,
            ..FusionConfig::default()
        });
        f.offer(list(1, 0, vec![person(3, 5.00, 1.00, 1.0, 0.10)]));
        f.offer(list(2, -50 * MS, vec![person(9, 4.92, 1.04, 1.0, 0.05)]));
        // and a second person only node 2 sees
        f.fuse(100 * MS);
        assert_eq!(f.world().len(), 1);
        let o = &f.world()[0];
        assert_eq!(o.sources, vec![(1, 3), (2, 9)]);
        // node 1: 5.10, node 2 (150 ms old): 4.92 + 0.15 = 5.07, weighted to the tighter one
        assert!(
            o.state[0] > 5.07 - 1e-9 && o.state[0] < 5.10,
            "{}",
            o.state[0]
        );
        assert!((o.existence_probability - 0.99).abs() < 1e-12);
        // CI never claims more than the best input knew... but not less either
        assert!(o.covariance[0][0] <= 0.10f64.powi(2) + 1e-6);
    }

    #[test]
    fn nearby_people_of_one_node_are_never_merged_and_far_ones_never_associate() {
        let mut f = Fuser::new(FusionConfig::default());
        f.offer(list(
            1,
            0,
            vec![
                person(1, 0.0, 0.0, 0.0, 0.05),
                person(2, 0.3, 0.0, 0.0, 0.05),
            ],
        ));
        f.offer(list(
            2,
            0,
            vec![
                person(1, 0.02, 0.0, 0.0, 0.05),
                person(2, 3.0, 0.0, 0.0, 0.05),
            ],
        ));
        f.fuse(0);
        let w = f.world();
        assert_eq!(w.len(), 3, "{w:#?}");
        assert!(w.iter().any(|o| o.sources == vec![(1, 1), (2, 1)]));
    }

    #[test]
    fn a_person_handed_from_node_to_node_keeps_one_global_id() {
        let mut f = Fuser::new(FusionConfig::default());
        let mut ids = std::collections::BTreeSet::new();
        for k in 0..40_i64 {
            let t = k * 100 * MS;
            let x = 1.0 * k as f64 * 0.1;
            if k < 25 {
                f.offer(list(1, t, vec![person(11, x, 0.0, 1.0, 0.05)]));
            } else {
                f.forget(1);
            }
            if k >= 15 {
                // node 2's own ids: a switch at k = 32 (local id 5 -> 6)
                let local = if k < 32 { 5 } else { 6 };
                f.offer(list(2, t, vec![person(local, x + 0.03, 0.02, 1.0, 0.05)]));
            }
            f.fuse(t);
            assert_eq!(f.world().len(), 1, "k = {k}");
            ids.insert(f.world()[0].id);
        }
        assert_eq!(ids.len(), 1, "{ids:?}");
    }

    /// People walking along x at 1 m/s (position sd 0.2 m), at cycle `k` of
    /// 100 ms: `(local id, y)` of each.
    fn abreast(k: i64, which: &[(u64, f64)]) -> Vec<NodeObject> {
        let x = 0.1 * k as f64;
        which
            .iter()
            .map(|&(local, y)| person(local, x, y, 1.0, 0.2))
            .collect()
    }

    #[test]
    fn two_people_side_by_side_stay_two_when_each_node_loses_a_different_one() {
        // Two people walk 0.67 m apart, both nodes see both for 2 s; then
        // node 1 loses the one at y = 0.67 and node 2 the one at y = 0: the
        // two views left are inside every gate (sd 0.2 m: d² ≈ 5.6 < 13.8),
        // but they were parts of two different world objects.
        let mut f = Fuser::new(FusionConfig::default());
        let y_of = |f: &Fuser, id: u64| f.world().iter().find(|o| o.id == id).map(|o| o.state[1]);
        // the ids of the person at y = 0 and of the one at y = 0.68
        let mut ids_of = (0, 0);
        for k in 0..26_i64 {
            let t = k * 100 * MS;
            // (local id, y) of what each node reports
            let both = k < 20;
            let one = if both {
                &[(11, 0.0), (12, 0.67)][..]
            } else {
                &[(11, 0.0)]
            };
            let two = if both {
                &[(21, 0.02), (22, 0.69)][..]
            } else {
                &[(22, 0.69)]
            };
            f.offer(list(1, t, abreast(k, one)));
            f.offer(list(2, t, abreast(k, two)));
            f.fuse(t);
            assert_eq!(f.world().len(), 2, "k = {k}: {:?}", f.world());
            if k == 19 {
                let (a, b) = (&f.world()[0], &f.world()[1]);
                ids_of = if a.state[1] < b.state[1] {
                    (a.id, b.id)
                } else {
                    (b.id, a.id)
                };
            } else if k > 19 {
                // each person keeps their id, where they are
                let (low, high) = (y_of(&f, ids_of.0), y_of(&f, ids_of.1));
                assert!(
                    low.is_some_and(|y| y.abs() < 0.1),
                    "k = {k}: {:?}",
                    f.world()
                );
                assert!(
                    high.is_some_and(|y| (y - 0.69).abs() < 0.1),
                    "k = {k}: {:?}",
                    f.world()
                );
            }
        }
        // Without that history the same two views are one object.
        let mut fresh = Fuser::new(FusionConfig::default());
        fresh.offer(list(1, 0, abreast(20, &[(11, 0.0)])));
        fresh.offer(list(2, 0, abreast(20, &[(22, 0.69)])));
        fresh.fuse(0);
        assert_eq!(fresh.world().len(), 1, "the gates alone join them");
    }

    #[test]
    fn a_node_track_back_on_another_person_is_joined_by_where_it_is() {
        // Two people walk 0.67 m apart, both nodes see both for 2 s; then
        // node 1's track 11 (on the person at y = 0) goes unreported for two
        // cycles and comes back on the person at y = 0.67, whose own track 12
        // node 1 has lost. Its id says the first person, its position the
        // second: the position decides.
        let mut f = Fuser::new(FusionConfig::default());
        for k in 0..26_i64 {
            let t = k * 100 * MS;
            let one = match k {
                ..20 => &[(11, 0.0), (12, 0.67)][..],
                20 | 21 => &[(12, 0.67)][..],
                _ => &[(11, 0.67)][..],
            };
            f.offer(list(1, t, abreast(k, one)));
            f.offer(list(2, t, abreast(k, &[(21, 0.02), (22, 0.69)])));
            f.fuse(t);
            assert_eq!(f.world().len(), 2, "k = {k}: {:?}", f.world());
            if k >= 22 {
                for o in f.world() {
                    let near_zero = o.state[1].abs() < 0.1;
                    assert!(
                        near_zero || (o.state[1] - 0.68).abs() < 0.1,
                        "k = {k}: {:?}",
                        f.world()
                    );
                    assert_eq!(
                        o.sources.contains(&(1, 11)),
                        !near_zero,
                        "k = {k}: {:?}",
                        f.world()
                    );
                }
            }
        }
    }

    #[test]
    fn a_person_every_node_finds_again_keeps_the_id_of_the_track_left_behind() {
        // Both nodes' tracks stall (speed 0) while the person walks on; then
        // both drop them and start new ones 0.8 m further: outside the χ²
        // gate of the stalled global track, inside its Euclidean gate.
        let mut f = Fuser::new(FusionConfig::default());
        for node in [1, 2] {
            f.offer(list(node, 0, vec![person(3, 0.0, 0.0, 0.0, 0.05)]));
        }
        f.fuse(0);
        let id = f.world()[0].id;
        let t = 100 * MS;
        for node in [1, 2] {
            f.offer(list(node, t, vec![person(9, 0.8, 0.0, 1.2, 0.05)]));
        }
        f.fuse(t);
        assert_eq!(f.world().len(), 1);
        assert_eq!(f.world()[0].id, id);
        // a person next to a track another group kept is somebody else
        let t = 200 * MS;
        for node in [1, 2] {
            f.offer(list(
                node,
                t,
                vec![
                    person(9, 0.92, 0.0, 1.2, 0.05),
                    person(12, 0.92, 0.9, 1.2, 0.05),
                ],
            ));
        }
        f.fuse(t);
        let ids: Vec<u64> = f.world().iter().map(|o| o.id).collect();
        assert_eq!(ids.len(), 2);
        assert!(ids.contains(&id) && ids.iter().any(|&i| i != id), "{ids:?}");
    }

    #[test]
    fn a_global_track_coasts_through_a_gap_of_coast_s_and_not_longer() {
        // A walker at 1 m/s, unseen for 1.5 s (two empty cycles), is found
        // again under a new local id where the coasting track predicts him:
        // the old id. Unseen for longer than coast_s, the track is gone.
        let cfg = FusionConfig::default();
        let mut f = Fuser::new(cfg);
        f.offer(list(1, 0, vec![person(3, 0.0, 0.0, 1.0, 0.05)]));
        f.fuse(0);
        let id = f.world()[0].id;
        for t in [500 * MS, 1000 * MS] {
            f.offer(list(1, t, vec![]));
            f.fuse(t);
            assert!(f.world().is_empty());
            assert_eq!(f.coasting.len(), 1, "the unseen track coasts");
        }
        let t = 1500 * MS;
        f.offer(list(1, t, vec![person(7, 1.5, 0.0, 1.0, 0.05)]));
        f.fuse(t);
        assert_eq!(f.world().len(), 1);
        assert_eq!(f.world()[0].id, id);
        assert_eq!(f.world()[0].first_seen_ns, 0);
        assert!(
            f.coasting.is_empty(),
            "a track is the world's or coasting, not both"
        );
        // unseen for 2.1 s > coast_s: dropped, and a new local id there is new
        let last_seen = t;
        let t = last_seen + (cfg.coast_s * 1e9) as i64 + 100 * MS;
        f.offer(list(1, t, vec![]));
        f.fuse(t);
        assert!(f.coasting.is_empty());
        let t = t + 100 * MS;
        let x = 1.5 + (t - last_seen) as f64 * 1e-9;
        f.offer(list(1, t, vec![person(8, x, 0.0, 1.0, 0.05)]));
        f.fuse(t);
        assert_eq!(f.world().len(), 1);
        assert_ne!(f.world()[0].id, id);
        assert_eq!(f.world()[0].first_seen_ns, t);
    }

    #[test]
    fn stale_nodes_age_out_and_older_lists_are_superseded() {
        let mut f = Fuser::new(FusionConfig::default());
        f.offer(list(1, 0, vec![person(1, 0.0, 0.0, 0.0, 0.05)]));
        assert_eq!(f.offer(list(1, 0, vec![])), Offer::Superseded);
        assert_eq!(f.offer(list(1, -MS, vec![])), Offer::Superseded);
        assert_eq!(f.fuse(900 * MS).stale_nodes, 0);
        let s = f.fuse(1_100 * MS);
        assert_eq!((s.stale_nodes, s.objects_out), (1, 0));
        assert_eq!(f.latest_capture_ns(1), Some(0));
    }

    #[test]
    fn a_late_list_is_used_with_its_own_age() {
        // Node 2's list is 300 ms old when node 1's is 100 ms old: both are
        // predicted to the same instant and fuse into one object.
        let mut f = Fuser::new(FusionConfig::default());
        f.offer(list(1, 200 * MS, vec![person(1, 1.2, 0.0, 1.0, 0.05)]));
        f.offer(list(2, 0, vec![person(4, 1.0, 0.0, 1.0, 0.05)]));
        f.fuse(300 * MS);
        assert_eq!(f.world().len(), 1);
        assert!((f.world()[0].state[0] - 1.3).abs() < 1e-6);
        // In the baseline, the same two lists are 0.2 m apart: still one
        // object here, but placed where the person was, not where they are.
        let mut b = Fuser::new(FusionConfig {
            compensation: Compensation::Baseline,
            ..FusionConfig::default()
        });
        b.offer(list(1, 200 * MS, vec![person(1, 1.2, 0.0, 1.0, 0.05)]));
        b.offer(list(2, 0, vec![person(4, 1.0, 0.0, 1.0, 0.05)]));
        b.fuse(300 * MS);
        assert!(b.world()[0].state[0] < 1.21);
    }

    #[test]
    fn non_finite_objects_are_dropped_and_counted() {
        let mut f = Fuser::new(FusionConfig::default());
        let mut bad = person(2, f64::NAN, 0.0, 0.0, 0.05);
        bad.covariance[3][3] = f64::INFINITY;
        f.offer(list(1, 0, vec![person(1, 0.0, 0.0, 0.0, 0.05), bad]));
        f.fuse(0);
        assert_eq!((f.world().len(), f.dropped_objects), (1, 1));
    }

    #[test]
    fn beds_and_people_do_not_fuse_and_beds_keep_zero_yaw_rate() {
        let mut f = Fuser::new(FusionConfig::default());
        let mut bed = person(1, 0.0, 0.0, 0.5, 0.1);
        bed.class = TrackClass::Bed;
        bed.covariance[4][4] = 0.0;
        let mut bed2 = bed.clone();
        bed2.local_id = 8;
        bed2.state[0] = 0.05;
        f.offer(list(1, 0, vec![bed]));
        f.offer(list(2, 0, vec![bed2, person(2, 0.1, 0.0, 0.5, 0.1)]));
        f.fuse(100 * MS);
        let w = f.world();
        assert_eq!(w.len(), 2);
        let b = w.iter().find(|o| o.class == TrackClass::Bed).unwrap();
        assert_eq!(b.sources.len(), 2);
        assert!(b.state.iter().all(|v| v.is_finite()) && b.state[4].abs() < 1e-9);
    }

    #[test]
    fn the_same_motion_with_opposite_speed_signs_fuses_cleanly() {
        let mut f = Fuser::new(FusionConfig::default());
        let a = person(1, 2.0, 0.0, 1.0, 0.05);
        let mut b = person(2, 2.0, 0.0, -1.0, 0.05);
        b.state[2] = std::f64::consts::PI;
        f.offer(list(1, 0, vec![a]));
        f.offer(list(2, 0, vec![b]));
        f.fuse(100 * MS);
        let o = &f.world()[0];
        assert_eq!(o.sources.len(), 2);
        assert!(
            (o.state[0] - 2.1).abs() < 1e-6 && o.state[2].abs() < 1e-6,
            "{:?}",
            o.state
        );
        assert!((o.state[3] - 1.0).abs() < 1e-6);
    }

    #[test]
    fn two_views_that_disagree_on_motion_fuse_where_they_agree_the_walker_is() {
        // Seed 13 of `four-people`, frame 248: node 0's track of a walker
        // heading west at 1.85 m/s, and node 1's two-frame-old track of the
        // same walker, 0.09 m away, still heading east at 0.53 m/s; their
        // covariances as the trackers gave them (position correlated with
        // heading and speed). Fused with those correlations, the object
        // landed 0.3 m off both views, turned to head south.
        let view = |local_id, state, covariance| NodeObject {
            state,
            covariance,
            ..person(local_id, 0.0, 0.0, 0.0, 0.15)
        };
        let a = view(
            4,
            [16.0699, 0.6251, -3.0314, 1.8511, 2.1419],
            [
                [0.0225, -7.786e-6, -0.0060385, -0.026336, -0.0061675],
                [-7.786e-6, 0.0225, -0.033937, 0.0037889, -0.036175],
                [-0.0060385, -0.033937, 0.19144, 0.0040803, 0.24899],
                [-0.026336, 0.0037889, 0.0040803, 0.21834, 0.019370],
                [-0.0061675, -0.036175, 0.24899, 0.019370, 0.62721],
            ],
        );
        let b = view(
            34,
            [16.1558, 0.5909, 0.0082, 0.5259, 0.0226],
            [
                [0.0225, 6.536e-5, 0.0034531, 0.034009, 0.00039808],
                [6.536e-5, 0.0225, 0.022198, -0.0052008, 0.0032904],
                [0.0034531, 0.022198, 0.15299, -0.00064750, 0.10568],
                [0.034009, -0.0052008, -0.00064750, 0.40687, 0.00051164],
                [0.00039808, 0.0032904, 0.10568, 0.00051164, 0.67818],
            ],
        );
        let mut f = Fuser::new(FusionConfig {
            compensation: Compensation::Baseline,
            ..FusionConfig::default()
        });
        f.offer(list(0, 0, vec![a]));
        f.offer(list(1, 0, vec![b]));
        f.fuse(0);
        let [o] = f.world() else {
            panic!("one walker, not {:?}", f.world());
        };
        assert_eq!(o.sources.len(), 2);
        // equal position spreads: halfway between the views
        let off_m = (o.state[0] - 16.1128).hypot(o.state[1] - 0.6080);
        assert!(off_m < 0.01, "{off_m} m from halfway: {:?}", o.state);
        // still heading west, slower than the faster view
        assert!(wrap_angle(o.state[2] + 3.0314).abs() < 0.2, "{:?}", o.state);
        assert!(o.state[3] > 0.5 && o.state[3] < 1.85, "{:?}", o.state);

        // Two views at one spot, one heading, and speeds 0.6 and 1.4 m/s
        // whose errors the filters tie to the position with opposite signs:
        // the position stays where both put it.
        let views = [(1, 0.6, -0.03, 0.2), (2, 1.4, 0.03, 0.4)].map(|(id, speed, xv, vv)| {
            let mut o = person(id, 5.0, 1.0, speed, 0.15);
            o.covariance[0][3] = xv;
            o.covariance[3][0] = xv;
            o.covariance[3][3] = vv;
            o
        });
        let mut f = Fuser::new(FusionConfig {
            compensation: Compensation::Baseline,
            ..FusionConfig::default()
        });
        for (node, o) in views.into_iter().enumerate() {
            f.offer(list(node as NodeKey, 0, vec![o]));
        }
        f.fuse(0);
        let [o] = f.world() else {
            panic!("one walker, not {:?}", f.world());
        };
        let off_m = (o.state[0] - 5.0).hypot(o.state[1] - 1.0);
        assert!(off_m < 1e-6, "{off_m} m off: {:?}", o.state);
        assert!(o.state[3] > 0.6 && o.state[3] < 1.4, "{:?}", o.state);
    }

    #[test]
    fn a_center_clock_set_back_moves_what_the_fuser_holds_with_it() {
        // Two nodes follow a walker at 1 m/s, each list 100 ms old, fused at
        // 10 Hz for 2.5 s; then the center's clock is set back an hour, and
        // after one cycle without lists (the server refuses them while it
        // re-learns the nodes' offsets) they come stamped on the new clock.
        const S: i64 = 1_000_000_000;
        let mut f = Fuser::new(FusionConfig::default());
        let walker = |node: NodeKey, capture_ns: i64, x: f64| {
            list(
                node,
                capture_ns,
                vec![person(u64::from(node) + 6, x, 0.0, 1.0, 0.05)],
            )
        };
        let mut id = None;
        for k in 0..35_i64 {
            let back_ns = if k < 25 { 0 } else { 3600 * S };
            let t = 1000 * S + k * 100 * MS - back_ns;
            let x = (k - 1) as f64 * 0.1; // where it was at capture
            if k != 25 {
                for node in [1, 2] {
                    let offer = f.offer(walker(node, t - 100 * MS, x));
                    assert_eq!(offer, Offer::Accepted, "k {k}");
                }
            }
            let stats = f.fuse(t);
            assert_eq!((stats.fresh_nodes, stats.objects_out), (2, 1), "k {k}");
            let o = &f.world()[0];
            // the cycle after the step cannot know how long it has been: it
            // serves the held lists as they were at the cycle before
            let x_now = if k == 25 { 2.4 } else { k as f64 * 0.1 };
            assert!((o.state[0] - x_now).abs() < 1e-6, "k {k}: {:?}", o.state);
            assert_eq!(*id.get_or_insert(o.id), o.id, "k {k}: one global id");
        }
        // a list older than the one held is still superseded, on the new clock
        let t = 1000 * S + 34 * 100 * MS - 3600 * S;
        assert_eq!(f.offer(walker(1, t - 300 * MS, 3.0)), Offer::Superseded);
    }

    #[test]
    fn one_inversion_ci_equals_the_information_form() {
        let a = [1.0, 2.0, 0.3, 1.0, 0.1];
        let b = [1.1, 1.9, 0.2, 1.2, 0.0];
        let mut pa = tracking::identity::<N>();
        let mut pb = tracking::identity::<N>();
        for i in 0..N {
            pa[i][i] = 0.01 * (i + 1) as f64;
            pb[i][i] = 0.03 / (i + 1) as f64;
        }
        pa[0][3] = 0.002;
        pa[3][0] = 0.002;
        pb[1][2] = -0.001;
        pb[2][1] = -0.001;
        let (x, p) = covariance_intersection(&a, &pa, &b, &pb).unwrap();
        let w = (pb[0][0] + pb[1][1]) / (pa[0][0] + pa[1][1] + pb[0][0] + pb[1][1]);
        let (ia, ib) = (
            invert(&regularize(&pa)).unwrap(),
            invert(&regularize(&pb)).unwrap(),
        );
        let mut info = [[0.0; N]; N];
        for i in 0..N {
            for j in 0..N {
                info[i][j] = w * ia[i][j] + (1.0 - w) * ib[i][j];
            }
        }
        let p_ref = invert(&info).unwrap();
        for i in 0..N {
            for j in 0..N {
                assert!((p[i][j] - p_ref[i][j]).abs() < 1e-9, "P[{i}][{j}]");
            }
        }
        for i in 0..N {
            let xr: f64 = (0..N)
                .map(|k| {
                    p_ref[i][k]
                        * (0..N)
                            .map(|j| w * ia[k][j] * a[j] + (1.0 - w) * ib[k][j] * b[j])
                            .sum::<f64>()
                })
                .sum();
            assert!((x[i] - xr).abs() < 1e-9, "x[{i}] {} vs {xr}", x[i]);
        }
    }

    #[test]
    fn unlikely_objects_are_hidden_unless_another_node_backs_them() {
        let mut f = Fuser::new(FusionConfig::default());
        let mut weak = person(1, 0.0, 0.0, 0.0, 0.05);
        weak.existence_probability = 0.5;
        f.offer(list(1, 0, vec![weak.clone()]));
        f.fuse(0);
        assert!(f.world().is_empty());
        let mut other = weak;
        other.existence_probability = 0.7;
        f.offer(list(2, 0, vec![other]));
        f.fuse(1);
        assert_eq!(f.world().len(), 1);
        assert!((f.world()[0].existence_probability - 0.85).abs() < 1e-12);
    }

    #[test]
    fn invert_is_an_inverse() {
        let mut m = tracking::identity::<N>();
        m[0][1] = 0.3;
        m[1][0] = 0.3;
        m[2][4] = -0.2;
        m[4][2] = -0.2;
        m[3][3] = 4.0;
        let inv = invert(&m).unwrap();
        let id = tracking::mul(&m, &inv);
        for i in 0..N {
            for j in 0..N {
                let e = if i == j { 1.0 } else { 0.0 };
                assert!((id[i][j] - e).abs() < 1e-12);
            }
        }
        assert!(invert(&[[0.0; N]; N]).is_none());
    }

    #[test]
    fn a_nodes_second_track_of_one_body_is_left_out_and_the_one_known_longer_kept() {
        // Both nodes see one walker for 2 s; then node 1 starts a second
        // track 0.2 m behind it (a fragment of the body) under a lower local
        // id. The world keeps one object, with its id and its old node
        // track; two people 0.5 m apart in one list stay two.
        let run = |min_separation_m: f64| {
            let mut f = Fuser::new(FusionConfig {
                min_separation_m,
                ..FusionConfig::default()
            });
            let mut id = 0;
            for k in 0..30_i64 {
                let (t, x) = (k * 100 * MS, 0.1 * k as f64);
                let mut one = vec![person(50, x, 0.0, 1.0, 0.1)];
                if k >= 20 {
                    one.push(person(3, x - 0.2, 0.02, 1.0, 0.1));
                }
                one.push(person(51, x, 3.0, 1.0, 0.1));
                one.push(person(52, x, 3.5, 1.0, 0.1));
                f.offer(list(1, t, one));
                f.offer(list(2, t, vec![person(7, x + 0.03, 0.0, 1.0, 0.1)]));
                let stats = f.fuse(t);
                let walker: Vec<&WorldObject> = f
                    .world()
                    .iter()
                    .filter(|o| o.state[1].abs() < 1.0)
                    .collect();
                if k == 19 {
                    id = walker[0].id;
                }
                if k >= 20 && min_separation_m > 0.0 {
                    assert_eq!(stats.duplicates, 1, "k = {k}");
                    assert_eq!(stats.objects_in, 4, "k = {k}");
                    assert_eq!(walker.len(), 1, "k = {k}: {walker:?}");
                    assert_eq!(walker[0].id, id);
                    assert_eq!(walker[0].sources, vec![(1, 50), (2, 7)]);
                } else {
                    assert_eq!(stats.duplicates, 0, "k = {k}");
                }
                assert_eq!(
                    f.world().iter().filter(|o| o.state[1] > 2.0).count(),
                    2,
                    "two people 0.5 m apart, k = {k}"
                );
            }
            f.world().len()
        };
        assert_eq!(run(FusionConfig::default().min_separation_m), 3);
        assert_eq!(run(0.0), 4, "0 keeps the duplicate");
    }

    #[test]
    fn only_objects_of_compatible_classes_are_duplicates() {
        let mut bed = person(2, 0.2, 0.0, 0.0, 0.1);
        bed.class = TrackClass::Bed;
        let mut unknown = person(5, 5.1, 0.0, 0.0, 0.1);
        unknown.class = TrackClass::Unknown;
        let objects = vec![
            person(1, 0.0, 0.0, 0.0, 0.1),
            bed,
            person(4, 5.0, 0.0, 0.0, 0.1),
            unknown,
        ];
        let (mut by_x, mut dup) = (Vec::new(), Vec::new());
        let n = mark_duplicates(&objects, 0.3, |_| 0, &mut by_x, &mut dup);
        // a person beside a bed stays; an unknown on a person (the same
        // rank but a later local id) does not
        assert_eq!((n, dup), (1, vec![false, false, false, true]));
        let cfg = |m: f64| FusionConfig {
            min_separation_m: m,
            ..FusionConfig::default()
        };
        assert!(cfg(0.0).validate().is_ok());
        for bad in [-0.1, f64::NAN, f64::INFINITY] {
            let e = cfg(bad).validate().unwrap_err();
            assert!(e.contains("fusion.min_separation_m"), "{e}");
        }
    }

    #[test]
    fn every_bad_setting_is_named_at_once() {
        assert!(FusionConfig::default().problems().is_empty());
        let cfg = FusionConfig {
            gate_m: -1.0,
            coast_s: f64::NAN,
            min_separation_m: -0.3,
            min_existence_probability: 2.0,
            ..FusionConfig::default()
        };
        let problems = cfg.problems();
        let keys = [
            "fusion.gate_m ",
            "fusion.coast_s ",
            "fusion.min_separation_m ",
            "fusion.min_existence_probability ",
        ];
        assert_eq!(problems.len(), keys.len(), "{problems:?}");
        for (p, key) in problems.iter().zip(keys) {
            assert!(p.starts_with(key), "{p} names {key}");
        }
        assert_eq!(cfg.validate().unwrap_err(), problems.join("; "));
    }

    /// `L Lᵀ + diag`: a covariance from any entries.
    fn spd(l: &[f64], diag: &[f64]) -> Cov {
        let mut p = [[0.0; N]; N];
        for i in 0..N {
            for j in 0..N {
                p[i][j] = (0..N).map(|k| l[i * N + k] * l[j * N + k]).sum();
            }
            p[i][i] += diag[i];
        }
        p
    }

    proptest::proptest! {
        /// The block-wise intersection is the full one of the decoupled
        /// matrices, value for value (zeros of either sign equal), whatever
        /// the cross terms of the inputs; a bed's yaw-rate block held at
        /// zero included.
        #[test]
        fn decoupled_intersection_is_the_full_one_of_the_decoupled_matrices(
            la in proptest::collection::vec(-1.0..1.0_f64, N * N),
            lb in proptest::collection::vec(-1.0..1.0_f64, N * N),
            da in proptest::collection::vec(1e-4..0.5_f64, N),
            db in proptest::collection::vec(1e-4..0.5_f64, N),
            a in proptest::collection::vec(-10.0..10.0_f64, N),
            b in proptest::collection::vec(-10.0..10.0_f64, N),
            bed in proptest::bool::ANY,
        ) {
            let (mut pa, mut pb) = (spd(&la, &da), spd(&lb, &db));
            if bed {
                for p in [&mut pa, &mut pb] {
                    for k in 0..N {
                        p[4][k] = 0.0;
                        p[k][4] = 0.0;
                    }
                }
            }
            let (a, b): (State, State) = (a.try_into().unwrap(), b.try_into().unwrap());
            let full = covariance_intersection(&a, &decoupled(&pa), &b, &decoupled(&pb));
            let blocks = decoupled_intersection(&a, &pa, &b, &pb);
            proptest::prop_assert!(blocks.is_some());
            proptest::prop_assert_eq!(full, blocks);
        }

        /// Non-maximum suppression: what is kept is pairwise apart, and each
        /// object left out is close to a kept one that ranks before it.
        #[test]
        fn duplicates_are_marked_as_non_maximum_suppression_would(
            objects in proptest::collection::vec(
                (0.0..2.0_f64, 0.0..2.0_f64, 0..3_u8, 0..4_i64, 0..3_u8),
                0..24,
            ),
            r in 0.0..0.6_f64,
        ) {
            let class = [TrackClass::Person, TrackClass::Bed, TrackClass::Unknown];
            let list: Vec<NodeObject> = objects
                .iter()
                .enumerate()
                .map(|(i, &(x, y, c, _, e))| NodeObject {
                    class: class[usize::from(c)],
                    existence_probability: 0.5 + 0.1 * f64::from(e),
                    ..person(i as u64, x, y, 0.0, 0.1)
                })
                .collect();
            let since = |o: &NodeObject| objects[o.local_id as usize].3;
            let rank = |o: &NodeObject| (since(o), -o.existence_probability, o.local_id);
            let (mut by_x, mut dup) = (Vec::new(), Vec::new());
            let n = mark_duplicates(&list, r, since, &mut by_x, &mut dup);
            proptest::prop_assert_eq!(dup.len(), list.len());
            proptest::prop_assert_eq!(n, dup.iter().filter(|d| **d).count());
            let close = |a: &NodeObject, b: &NodeObject| {
                compatible(a.class, b.class)
                    && (a.state[0] - b.state[0]).hypot(a.state[1] - b.state[1]) < r
            };
            for (i, a) in list.iter().enumerate() {
                if dup[i] {
                    let covered = list.iter().enumerate().any(|(j, b)| {
                        !dup[j] && close(a, b) && rank(b).partial_cmp(&rank(a)).unwrap().is_lt()
                    });
                    proptest::prop_assert!(covered, "object {} left out alone", i);
                } else {
                    for (j, b) in list.iter().enumerate() {
                        proptest::prop_assert!(j == i || dup[j] || !close(a, b));
                    }
                }
            }
        }
    }
}
