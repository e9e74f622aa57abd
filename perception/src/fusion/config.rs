//! The center's fusion settings (`[fusion]` of corridor.toml).

use super::associate::driven;
use crate::tracking::{self, ClassModel, Cov, State, TrackClass};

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
    /// longest kept ([`CycleStats::duplicates`](super::CycleStats::duplicates)). Only within one list, at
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
    /// Whether the as-captured rules of `views_join` (views held as one
    /// object, views of beds or robots) also apply inside a connected
    /// component of three or more views, where assignment otherwise judges
    /// each pair at the fusion instant. Off by default: on the paper's
    /// two-node scenes it costs a little precision, on a site where three
    /// nodes overlap it gains a little (BENCHMARKS, Table III, "As captured
    /// in a larger component").
    pub captured_in_larger_groups: bool,
    /// Whether a fused person is matched to the recently seen global tracks
    /// by likelihood rather than by Mahalanobis distance alone: the cost of
    /// a pair gains ln(det S / det S₀), how much vaguer the two positions
    /// are together than two at the covariance floor (`associate::vagueness`).
    /// Without it a track that has coasted for a second, its covariance
    /// grown to a metre along its way, is "near" everything and can take a
    /// person from the track that followed them all along (BENCHMARKS,
    /// Table III, "A vague track's claim"). On by default, with
    /// [`Self::votes_by_age`]: alone, once a duplicate's young id had taken
    /// a person it also kept the old, vague id from winning them back; the
    /// vote by age keeps the young id from taking them, and the two together
    /// remove a third of the ID switches of both methods over 320 scenes
    /// ("A vote by age").
    pub ids_by_likelihood: bool,
    /// Whether a node track's vote for a global id, when a fused person is
    /// matched to the recently seen tracks, counts in proportion to how long
    /// the track has been part of that id without a break, in full from
    /// one second on (`associate::ESTABLISHED_S`): a duplicate track a node
    /// started beside a walker a few frames ago, its own id still new, then
    /// weighs less than the other node's track that has followed the walker
    /// all along. On by default (BENCHMARKS, Table III, "A vote by age").
    pub votes_by_age: bool,
    /// How fast the gate grows, metres per second unseen, within which a
    /// person whose node tracks are all new (each node lost them and found
    /// them again) takes back a global track left without a group: `gate_m`
    /// plus this much for each second since the track was last seen, at
    /// most the grid's reach (`gate_m` or `bed_gate_m`, the larger). A
    /// walker who turned while unseen is found again farther from where
    /// their track, coasting on the old velocity, has gone. 0: the gate is
    /// `gate_m` however long the track coasted. 1.5 by default (BENCHMARKS,
    /// Table III, "Found again after a turn").
    pub reacquire_mps: f64,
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
            ids_by_likelihood: true,
            votes_by_age: true,
            // A brisk walk: how far a person unseen may have gone in a
            // direction their coasting track did not (BENCHMARKS, Table III,
            // "Found again after a turn").
            reacquire_mps: 1.5,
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
        if !(self.reacquire_mps.is_finite() && self.reacquire_mps >= 0.0) {
            problems.push(format!(
                "fusion.reacquire_mps must be a finite number >= 0 (0 keeps the gate at gate_m), not {}",
                self.reacquire_mps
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
    pub(super) fn gate_m(&self, a: TrackClass, b: TrackClass) -> f64 {
        self.pair_gate_m(a, b, self.gate_m)
    }

    /// The Euclidean bound for two nodes' views: a bed's if either is a bed
    /// or robot.
    pub(super) fn view_gate_m(&self, a: TrackClass, b: TrackClass) -> f64 {
        self.pair_gate_m(a, b, self.view_gate_m)
    }

    fn pair_gate_m(&self, a: TrackClass, b: TrackClass, person_m: f64) -> f64 {
        if driven(a) || driven(b) {
            self.bed_gate_m
        } else {
            person_m
        }
    }

    pub(super) fn min_sd_m(&self, class: TrackClass) -> f64 {
        match class {
            TrackClass::Bed | TrackClass::Robot => self.bed_min_position_sd_m,
            TrackClass::Person | TrackClass::Unknown => self.min_position_sd_m,
        }
    }
}
