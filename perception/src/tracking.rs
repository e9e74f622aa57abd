//! Class-aware multi-object tracking: an extended Kalman filter per track
//! with a per-class motion model (CTRV for people, constant velocity for beds
//! and robots), Mahalanobis-gated Hungarian association, and a tentative →
//! confirmed → lost life cycle with stable ids and an existence probability.
//!
//! The state is the contract's `[x_m, y_m, yaw_rad, speed_mps,
//! yaw_rate_radps]` in `map`; the covariance is 5×5 over it.

// Matrix code indexes rows and columns as the formulas do.
#![allow(clippy::needless_range_loop)]

use crate::assignment::{self, CostMatrix};
use crate::geometry::{Vec2, wrap_angle};

/// State dimension.
pub const N: usize = 5;
pub type State = [f64; N];
pub type Cov = [[f64; N]; N];

/// What a track is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum TrackClass {
    Unknown,
    Person,
    Bed,
    Robot,
}

/// Motion model and gates of one class (a config file's table is read over
/// the class's defaults: [`person_table`], [`bed_table`]).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct ClassModel {
    /// Turning allowed (CTRV); otherwise constant velocity, yaw rate 0.
    pub turns: bool,
    /// Process noise: longitudinal acceleration, yaw acceleration (1 σ).
    pub accel_sd_mps2: f64,
    pub yaw_accel_sd_radps2: f64,
    /// Measurement noise of a position, 1 σ per axis.
    pub position_sd_m: f64,
    /// Association gate: squared Mahalanobis distance (χ², 2 dof) and a hard
    /// Euclidean bound.
    pub gate_chi2: f64,
    pub gate_m: f64,
    /// Frames a track may go unseen before it is dropped.
    pub max_misses: u32,
    /// Highest plausible speed (states are clamped to it).
    pub max_speed_mps: f64,
}

impl ClassModel {
    /// A walking person. The noises were chosen with the tracker sweep
    /// (`sim/src/tracker_diag.rs`) over the simulated scenes, seeds 1-4, and
    /// checked on seeds 5-8: a cluster centroid moves about 0.12 m as the
    /// visible side of a body changes, and people stop, start and turn back
    /// (3 m/s² and 3 rad/s² of 1σ acceleration let a track follow a U-turn
    /// within a few frames). 0.08 m and 2 m/s² had 30% more identity
    /// switches.
    #[must_use]
    pub fn person() -> Self {
        Self {
            turns: true,
            accel_sd_mps2: 3.0,
            yaw_accel_sd_radps2: 3.0,
            position_sd_m: 0.12,
            gate_chi2: 13.8,
            gate_m: 1.0,
            max_misses: 15,
            max_speed_mps: 3.0,
        }
    }

    #[must_use]
    pub fn bed() -> Self {
        Self {
            turns: false,
            accel_sd_mps2: 0.8,
            yaw_accel_sd_radps2: 0.5,
            position_sd_m: 0.15,
            gate_chi2: 13.8,
            gate_m: 1.5,
            max_misses: 10,
            max_speed_mps: 2.0,
        }
    }
}

/// A class's model as a config file's table (`[fusion.person]`,
/// `[perception.tracker.bed]`): the keys it gives replace the class's
/// defaults and the others keep them, so changing one noise does not mean
/// spelling out the whole model.
#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct ClassModelTable {
    turns: Option<bool>,
    accel_sd_mps2: Option<f64>,
    yaw_accel_sd_radps2: Option<f64>,
    position_sd_m: Option<f64>,
    gate_chi2: Option<f64>,
    gate_m: Option<f64>,
    max_misses: Option<u32>,
    max_speed_mps: Option<f64>,
}

impl ClassModelTable {
    fn over(self, d: ClassModel) -> ClassModel {
        ClassModel {
            turns: self.turns.unwrap_or(d.turns),
            accel_sd_mps2: self.accel_sd_mps2.unwrap_or(d.accel_sd_mps2),
            yaw_accel_sd_radps2: self.yaw_accel_sd_radps2.unwrap_or(d.yaw_accel_sd_radps2),
            position_sd_m: self.position_sd_m.unwrap_or(d.position_sd_m),
            gate_chi2: self.gate_chi2.unwrap_or(d.gate_chi2),
            gate_m: self.gate_m.unwrap_or(d.gate_m),
            max_misses: self.max_misses.unwrap_or(d.max_misses),
            max_speed_mps: self.max_speed_mps.unwrap_or(d.max_speed_mps),
        }
    }
}

/// Reads a person's table (the keys it gives) over [`ClassModel::person`]
/// (`#[serde(deserialize_with)]`).
pub fn person_table<'de, D: serde::Deserializer<'de>>(d: D) -> Result<ClassModel, D::Error> {
    Ok(<ClassModelTable as serde::Deserialize>::deserialize(d)?.over(ClassModel::person()))
}

/// Reads a bed's table over [`ClassModel::bed`].
pub fn bed_table<'de, D: serde::Deserializer<'de>>(d: D) -> Result<ClassModel, D::Error> {
    Ok(<ClassModelTable as serde::Deserialize>::deserialize(d)?.over(ClassModel::bed()))
}

/// Tracker settings.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrackerConfig {
    #[serde(deserialize_with = "person_table")]
    pub person: ClassModel,
    #[serde(deserialize_with = "bed_table")]
    pub bed: ClassModel,
    /// Hits before a tentative track is confirmed.
    pub confirm_hits: u32,
    /// Hits before a tentative track with no confirmed track within
    /// `isolation_m` is confirmed: someone entering the view, or re-appearing
    /// away from everyone tracked. Near a confirmed track a new one may be a
    /// fragment or a duplicate of that person, and needs `confirm_hits`.
    pub isolated_confirm_hits: u32,
    /// See `isolated_confirm_hits`.
    pub isolation_m: f64,
    /// A bed measurement no track took, shorter than `bed_piece_max_length_m`
    /// and nearer than `bed_piece_radius_m` to a confirmed bed's track, is a
    /// piece of that bed (an end board, a deck edge one ring crosses, a
    /// corner) placed off its centre, and starts no track: a second bed's
    /// centre cannot lie within a bed's width of the first's. Left to start
    /// one, such a piece became a second bed track that took the bed's
    /// identity. A longer measurement shows a whole side, is placed well,
    /// and may start a track (the bed's own track may have drifted off).
    /// Defaults: the bed's width and the visible extent from which a side is
    /// seen ([`crate::pipeline::LargeObjectModel`]). A radius of 0 disables.
    pub bed_piece_radius_m: f64,
    /// See `bed_piece_radius_m`.
    pub bed_piece_max_length_m: f64,
    /// Position noise (1 σ) of a bed measurement shorter than
    /// `bed_piece_max_length_m` when it updates a track: a piece is placed
    /// by a guess of which side or end it is, and the two guesses lie half a
    /// bed's length less half its width apart (0.55 m), so about half that.
    /// A whole side is placed to the bed's `position_sd_m`. Weighed as a
    /// whole side, pieces cost the simulated bed its identity, on a node and
    /// at the center (BENCHMARKS, "A far bed on one ring").
    pub bed_piece_position_sd_m: f64,
    /// A tentative track dropped after this many misses.
    pub tentative_max_misses: u32,
    /// Detection probability and clutter ratio of the existence update.
    pub detection_probability: f64,
    pub false_alarm_ratio: f64,
    /// Confirmed tracks unseen for at most this many frames are still
    /// reported. 0 (the default) reports only tracks a measurement updated
    /// this frame, as SORT does: a coasting track keeps its id inside the
    /// tracker and the center keeps its own global tracks through occlusions,
    /// while a reported coasting track was mostly a person hidden from this
    /// node, i.e. a false positive of its view (ARCHITECTURE, "Tracking").
    pub report_max_misses: u32,
    /// A track is reported only when the measurement that updated it this
    /// frame is backed by at least this many LiDAR returns (0: any; the
    /// candidate's support, its own returns or the ROI's returns around it,
    /// [`crate::pipeline::Candidate::support`]). Fewer is mostly a person
    /// hidden from this node behind someone else, whom another node sees
    /// better; the track keeps its id and its state while it is not
    /// reported. 10 is the evaluation's visibility (`MIN_VISIBLE_RETURNS`:
    /// the ground truth counts an object from 10 returns in the ROI);
    /// counting the returns around a cluster, not only its own, keeps the
    /// people the clustering took only part of (BENCHMARKS, "Thin tracks"
    /// and "Support: the returns around a cluster").
    pub report_min_returns: usize,
}

impl Default for TrackerConfig {
    fn default() -> Self {
        let bed_size = crate::pipeline::LargeObjectModel::default();
        Self {
            person: ClassModel::person(),
            bed: ClassModel::bed(),
            confirm_hits: 3,
            isolated_confirm_hits: 2,
            isolation_m: 1.0,
            bed_piece_radius_m: bed_size.width_m,
            bed_piece_max_length_m: bed_size.side_min_length_m,
            bed_piece_position_sd_m: 0.3,
            tentative_max_misses: 1,
            detection_probability: 0.9,
            false_alarm_ratio: 0.2,
            report_max_misses: 0,
            report_min_returns: 10,
        }
    }
}

/// A detection handed to the tracker: a position, a class guess, a size.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measurement {
    pub position: Vec2,
    pub class: TrackClass,
    pub length_m: f64,
    pub width_m: f64,
    pub height_m: f64,
    /// The LiDAR returns that back it (a candidate's support: its cluster's,
    /// or the ROI's returns around it where those are more).
    pub returns: usize,
}

/// Life-cycle stage.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum Stage {
    Tentative,
    Confirmed,
}

/// One track.
#[derive(Debug, Clone, PartialEq)]
pub struct Track {
    pub id: u64,
    pub class: TrackClass,
    pub stage: Stage,
    pub state: State,
    pub covariance: Cov,
    pub existence_probability: f64,
    pub hits: u32,
    pub misses: u32,
    pub length_m: f64,
    pub width_m: f64,
    pub height_m: f64,
    /// The LiDAR returns of the measurement that last updated it.
    pub returns: usize,
    /// Where the first hit was, for the velocity of the second.
    first_position: Vec2,
}

impl TrackerConfig {
    /// Checks the values; names every bad one, joined by "; ".
    ///
    /// # Errors
    /// A non-finite or out-of-range noise, gate, speed, distance or
    /// probability, or a confirmation after 0 hits.
    pub fn validate(&self) -> Result<(), String> {
        let mut p = crate::problems::Problems::new();
        for (class, m) in [("person", &self.person), ("bed", &self.bed)] {
            p.non_negative(&format!("{class}.accel_sd_mps2"), m.accel_sd_mps2);
            p.non_negative(
                &format!("{class}.yaw_accel_sd_radps2"),
                m.yaw_accel_sd_radps2,
            );
            p.positive(&format!("{class}.position_sd_m"), m.position_sd_m);
            p.positive(&format!("{class}.gate_chi2"), m.gate_chi2);
            p.positive(&format!("{class}.gate_m"), m.gate_m);
            p.positive(&format!("{class}.max_speed_mps"), m.max_speed_mps);
        }
        if self.confirm_hits == 0 || self.isolated_confirm_hits == 0 {
            p.push("confirm_hits and isolated_confirm_hits must be at least 1".into());
        }
        p.non_negative("isolation_m", self.isolation_m);
        p.non_negative("bed_piece_radius_m", self.bed_piece_radius_m);
        p.non_negative("bed_piece_max_length_m", self.bed_piece_max_length_m);
        p.positive("bed_piece_position_sd_m", self.bed_piece_position_sd_m);
        p.non_negative("false_alarm_ratio", self.false_alarm_ratio);
        if !(self.detection_probability > 0.0 && self.detection_probability < 1.0) {
            p.push(format!(
                "detection_probability must be in (0, 1), not {}",
                self.detection_probability
            ));
        }
        p.into_result()
    }
}

impl TrackerConfig {
    /// Whether a tentative track with `hits` is confirmed, `isolated`: no
    /// confirmed track within `isolation_m` (see `isolated_confirm_hits`).
    fn confirms(&self, hits: u32, isolated: bool) -> bool {
        hits >= self.confirm_hits || (isolated && hits >= self.isolated_confirm_hits)
    }

    /// Whether `m` shows only a piece of a bed (see `bed_piece_radius_m`).
    fn is_bed_piece(&self, m: &Measurement) -> bool {
        m.class == TrackClass::Bed && m.length_m < self.bed_piece_max_length_m
    }
}

/// The tracker: call [`Tracker::step`] once per frame.
#[derive(Debug, Clone)]
pub struct Tracker {
    pub config: TrackerConfig,
    tracks: Vec<Track>,
    next_id: u64,
    last_time_s: Option<f64>,
}

fn model_of(cfg: &TrackerConfig, class: TrackClass) -> &ClassModel {
    match class {
        TrackClass::Bed | TrackClass::Robot => &cfg.bed,
        TrackClass::Person | TrackClass::Unknown => &cfg.person,
    }
}

/// The speed below which a non-turning model's lateral acceleration turns
/// its heading no faster than at this speed.
pub const LATERAL_MIN_SPEED_MPS: f64 = 0.5;

/// Predicts a state and covariance by `dt_s` with a class model (the
/// paper's CTRV for people; yaw rate held at 0 otherwise).
#[must_use]
pub fn predict(state: &State, cov: &Cov, dt_s: f64, model: &ClassModel) -> (State, Cov) {
    let [x, y, yaw, v, w] = *state;
    let w = if model.turns { w } else { 0.0 };
    let (s, c) = yaw.sin_cos();
    let next = [
        x + v * c * dt_s,
        y + v * s * dt_s,
        wrap_angle(yaw + w * dt_s),
        v,
        w,
    ];
    // F = I + the few Jacobian terms below; F P Fᵀ is done row and column
    // wise on those terms only (4x fewer operations than a dense product).
    let (f02, f03, f12, f13) = (-v * s * dt_s, c * dt_s, v * c * dt_s, s * dt_s);
    let f24 = if model.turns { dt_s } else { 0.0 };
    let mut p = *cov;
    let (r2, r3, r4) = (p[2], p[3], p[4]);
    for j in 0..N {
        p[0][j] += f02 * r2[j] + f03 * r3[j];
        p[1][j] += f12 * r2[j] + f13 * r3[j];
        p[2][j] += f24 * r4[j];
    }
    for row in &mut p {
        let (c2, c3, c4) = (row[2], row[3], row[4]);
        row[0] += f02 * c2 + f03 * c3;
        row[1] += f12 * c2 + f13 * c3;
        row[2] += f24 * c4;
    }
    // noise enters as accelerations through G
    let h = 0.5 * dt_s * dt_s;
    let g = [
        [h * c, 0.0],
        [h * s, 0.0],
        [0.0, h],
        [dt_s, 0.0],
        [0.0, dt_s],
    ];
    let qa = model.accel_sd_mps2.powi(2);
    let qw = if model.turns {
        model.yaw_accel_sd_radps2.powi(2)
    } else {
        0.0
    };
    for i in 0..N {
        for j in 0..N {
            p[i][j] += g[i][0] * qa * g[j][0] + g[i][1] * qw * g[j][1];
        }
    }
    if !model.turns {
        // Constant velocity in the plane: the same acceleration noise
        // across the heading too, which turns the heading by a_lat·dt/v (at
        // walking pace or below the turn is bounded by LATERAL_MIN_SPEED_MPS).
        // Without it a bed's heading, once wrong, could never be corrected.
        let lat = [
            -h * s,
            h * c,
            dt_s / v.abs().max(LATERAL_MIN_SPEED_MPS),
            0.0,
            0.0,
        ];
        for i in 0..N {
            for j in 0..N {
                p[i][j] += lat[i] * qa * lat[j];
            }
        }
        for i in 0..N {
            p[4][i] = 0.0;
            p[i][4] = 0.0;
        }
    }
    (next, symmetrize(p))
}

/// The position and its 2 × 2 covariance of [`predict`]'s result, the same
/// numbers bit for bit, at a fifth of the work: what gating reads of a
/// prediction (the center predicts every global track each cycle to gate
/// the new groups against it).
#[must_use]
pub fn predict_position(
    state: &State,
    cov: &Cov,
    dt_s: f64,
    model: &ClassModel,
) -> ([f64; 2], [[f64; 2]; 2]) {
    let [x, y, yaw, v, _] = *state;
    let (s, c) = yaw.sin_cos();
    let xy = [x + v * c * dt_s, y + v * s * dt_s];
    // rows 0 and 1 of F P, then of F P Fᵀ, in `predict`'s order of operations
    let (f02, f03, f12, f13) = (-v * s * dt_s, c * dt_s, v * c * dt_s, s * dt_s);
    let f = [[f02, f03], [f12, f13]];
    let mut rows = [[0.0; 4]; 2];
    for (i, row) in rows.iter_mut().enumerate() {
        for (j, r) in row.iter_mut().enumerate() {
            *r = cov[i][j] + (f[i][0] * cov[2][j] + f[i][1] * cov[3][j]);
        }
    }
    let mut p = [[0.0; 2]; 2];
    for (i, row) in rows.iter().enumerate() {
        let (c2, c3) = (row[2], row[3]);
        p[i] = [
            row[0] + (f02 * c2 + f03 * c3),
            row[1] + (f12 * c2 + f13 * c3),
        ];
    }
    let h = 0.5 * dt_s * dt_s;
    let g = [[h * c, 0.0], [h * s, 0.0]];
    let qa = model.accel_sd_mps2.powi(2);
    let qw = if model.turns {
        model.yaw_accel_sd_radps2.powi(2)
    } else {
        0.0
    };
    for i in 0..2 {
        for j in 0..2 {
            p[i][j] += g[i][0] * qa * g[j][0] + g[i][1] * qw * g[j][1];
        }
    }
    if !model.turns {
        let lat = [-h * s, h * c];
        for i in 0..2 {
            for j in 0..2 {
                p[i][j] += lat[i] * qa * lat[j];
            }
        }
    }
    let off = 0.5 * (p[0][1] + p[1][0]);
    (xy, [[p[0][0], off], [off, p[1][1]]])
}

/// The same motion with a non-negative speed: `(yaw, -v)` and `(yaw + π, v)`
/// describe one movement, and estimates from different filters must agree on
/// the form before they are compared or fused.
#[must_use]
pub fn canonical(state: &State, cov: &Cov) -> (State, Cov) {
    if state[3] >= 0.0 {
        (*state, *cov)
    } else {
        reversed(state, cov)
    }
}

/// The other form of the same motion: `(yaw + π, -v)` for `(yaw, v)`, the
/// covariance carried through the change (J P J, J = diag(1, 1, 1, -1, 1)).
#[must_use]
pub fn reversed(state: &State, cov: &Cov) -> (State, Cov) {
    let mut x = *state;
    x[2] = wrap_angle(x[2] + std::f64::consts::PI);
    x[3] = -x[3];
    let mut p = *cov;
    for i in 0..N {
        if i != 3 {
            p[3][i] = -p[3][i];
            p[i][3] = -p[i][3];
        }
    }
    (x, p)
}

/// The `K` × `K` identity.
pub(crate) fn identity<const K: usize>() -> [[f64; K]; K] {
    let mut m = [[0.0; K]; K];
    for (i, row) in m.iter_mut().enumerate() {
        row[i] = 1.0;
    }
    m
}

/// a · b
pub(crate) fn mul<const K: usize>(a: &[[f64; K]; K], b: &[[f64; K]; K]) -> [[f64; K]; K] {
    let mut m = [[0.0; K]; K];
    for i in 0..K {
        for j in 0..K {
            m[i][j] = (0..K).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    m
}

/// a · bᵀ
#[cfg(test)]
pub(crate) fn mul_t(a: &Cov, b: &Cov) -> Cov {
    let mut m = [[0.0; N]; N];
    for i in 0..N {
        for j in 0..N {
            m[i][j] = (0..N).map(|k| a[i][k] * b[j][k]).sum();
        }
    }
    m
}

/// `p` with each pair of off-diagonal terms replaced by their mean.
pub(crate) fn symmetrize<const K: usize>(mut p: [[f64; K]; K]) -> [[f64; K]; K] {
    for i in 0..K {
        for j in i + 1..K {
            let v = 0.5 * (p[i][j] + p[j][i]);
            p[i][j] = v;
            p[j][i] = v;
        }
    }
    p
}

/// Innovation of a position measurement: (residual, S⁻¹, squared
/// Mahalanobis distance).
fn innovation(
    state: &State,
    cov: &Cov,
    z: Vec2,
    r_m2: f64,
) -> Option<([f64; 2], [[f64; 2]; 2], f64)> {
    let res = [z.x - state[0], z.y - state[1]];
    let s = [[cov[0][0] + r_m2, cov[0][1]], [cov[1][0], cov[1][1] + r_m2]];
    let det = s[0][0] * s[1][1] - s[0][1] * s[1][0];
    if !(det.is_finite() && det > 1e-18) {
        return None;
    }
    let inv = [
        [s[1][1] / det, -s[0][1] / det],
        [-s[1][0] / det, s[0][0] / det],
    ];
    let d2 = res[0] * (inv[0][0] * res[0] + inv[0][1] * res[1])
        + res[1] * (inv[1][0] * res[0] + inv[1][1] * res[1]);
    Some((res, inv, d2))
}

/// Kalman update with a position measurement (H = [I₂ 0]).
fn update(state: &State, cov: &Cov, z: Vec2, r_m2: f64) -> Option<(State, Cov)> {
    let (res, inv, _) = innovation(state, cov, z, r_m2)?;
    // K = P Hᵀ S⁻¹ (5×2)
    let mut k = [[0.0; 2]; N];
    for (i, row) in k.iter_mut().enumerate() {
        for (j, cell) in row.iter_mut().enumerate() {
            *cell = cov[i][0] * inv[0][j] + cov[i][1] * inv[1][j];
        }
    }
    let mut x = *state;
    for i in 0..N {
        x[i] += k[i][0] * res[0] + k[i][1] * res[1];
    }
    x[2] = wrap_angle(x[2]);
    // P = (I − K H) P
    let mut p = [[0.0; N]; N];
    for i in 0..N {
        for j in 0..N {
            p[i][j] = cov[i][j] - k[i][0] * cov[0][j] - k[i][1] * cov[1][j];
        }
    }
    Some((x, symmetrize(p)))
}

impl Tracker {
    #[must_use]
    pub fn new(config: TrackerConfig) -> Self {
        Self {
            config,
            tracks: Vec::new(),
            next_id: 1,
            last_time_s: None,
        }
    }

    /// All live tracks.
    #[must_use]
    pub fn tracks(&self) -> &[Track] {
        &self.tracks
    }

    /// Confirmed tracks worth reporting now: updated this frame (or coasting
    /// for at most `report_max_misses` frames) by a measurement of at least
    /// `report_min_returns` returns.
    pub fn reported(&self) -> impl Iterator<Item = &Track> {
        self.tracks.iter().filter(|t| {
            t.stage == Stage::Confirmed
                && t.misses <= self.config.report_max_misses
                && t.returns >= self.config.report_min_returns
        })
    }

    /// Advances to `time_s` and incorporates this frame's measurements.
    /// Non-finite measurements are ignored; time never runs backwards (an
    /// older frame is treated as simultaneous with the last), except that a
    /// frame more than [`CLOCK_SET_BACK_S`] older than the newest means the
    /// clock was set back, and time restarts from it.
    pub fn step(&mut self, time_s: f64, measurements: &[Measurement]) {
        let dt = match self.last_time_s {
            Some(t) if time_s.is_finite() => (time_s - t).clamp(0.0, 5.0),
            _ => 0.0,
        };
        if time_s.is_finite() {
            self.last_time_s = Some(match self.last_time_s {
                Some(t) if time_s >= t - CLOCK_SET_BACK_S => t.max(time_s),
                _ => time_s,
            });
        }
        let cfg = self.config;
        for t in &mut self.tracks {
            let m = model_of(&cfg, t.class);
            let (x, p) = predict(&t.state, &t.covariance, dt, m);
            t.state = x;
            t.covariance = p;
        }
        let meas: Vec<&Measurement> = measurements
            .iter()
            .filter(|m| m.position.is_finite())
            .collect();

        // Associate: confirmed tracks first (they are more certain), then the
        // tentative ones with what is left.
        let mut taken = vec![false; meas.len()];
        let mut hit = vec![false; self.tracks.len()];
        for stage in [Stage::Confirmed, Stage::Tentative] {
            let rows: Vec<usize> = (0..self.tracks.len())
                .filter(|&i| self.tracks[i].stage == stage)
                .collect();
            let cols: Vec<usize> = (0..meas.len()).filter(|&j| !taken[j]).collect();
            let costs = CostMatrix::from_fn(rows.len(), cols.len(), |r, c| {
                let t = &self.tracks[rows[r]];
                let z = meas[cols[c]];
                let m = model_of(&cfg, t.class);
                if compatible(t.class, z.class)
                    && Vec2::new(t.state[0], t.state[1]).distance(z.position) <= m.gate_m
                {
                    match innovation(&t.state, &t.covariance, z.position, m.position_sd_m.powi(2)) {
                        Some((_, _, d2)) if d2 <= m.gate_chi2 => d2,
                        _ => f64::INFINITY,
                    }
                } else {
                    f64::INFINITY
                }
            });
            // A pair dearer than its gate is gated out already; at the gate a
            // track is as well left unmatched (no swap for a larger matching).
            let miss_cost = cfg.person.gate_chi2.max(cfg.bed.gate_chi2);
            for p in assignment::solve_or_miss(&costs, miss_cost) {
                let (ti, mi) = (rows[p.row], cols[p.col]);
                taken[mi] = true;
                hit[ti] = true;
                self.absorb(ti, meas[mi], dt);
            }
        }
        let pd = cfg.detection_probability;
        for (t, &h) in self.tracks.iter_mut().zip(&hit) {
            if !h {
                t.misses += 1;
                let p = t.existence_probability;
                t.existence_probability = p * (1.0 - pd) / (p * (1.0 - pd) + (1.0 - p));
            }
        }
        self.confirm(&hit);
        self.tracks.retain(|t| match t.stage {
            Stage::Tentative => t.misses <= cfg.tentative_max_misses,
            Stage::Confirmed => t.misses <= model_of(&cfg, t.class).max_misses,
        });
        let beds: Vec<Vec2> = self
            .tracks
            .iter()
            .filter(|t| t.stage == Stage::Confirmed && t.class == TrackClass::Bed)
            .map(|t| Vec2::new(t.state[0], t.state[1]))
            .collect();
        let bed_piece = |m: &Measurement| {
            cfg.is_bed_piece(m)
                && beds
                    .iter()
                    .any(|b| b.distance(m.position) < cfg.bed_piece_radius_m)
        };
        for (j, m) in meas.iter().enumerate() {
            if !taken[j] && !bed_piece(m) {
                self.birth(m);
            }
        }
    }

    /// The one place tentative tracks hit this frame are confirmed: after
    /// `confirm_hits` hits; then, against every confirmed track (those just
    /// confirmed included), after `isolated_confirm_hits` where none is
    /// within `isolation_m` (someone entering the view or re-appearing away
    /// from everyone tracked).
    fn confirm(&mut self, hit: &[bool]) {
        let cfg = self.config;
        for (t, &h) in self.tracks.iter_mut().zip(hit) {
            if h && t.stage == Stage::Tentative && cfg.confirms(t.hits, false) {
                t.stage = Stage::Confirmed;
            }
        }
        let confirmed: Vec<Vec2> = self
            .tracks
            .iter()
            .filter(|t| t.stage == Stage::Confirmed)
            .map(|t| Vec2::new(t.state[0], t.state[1]))
            .collect();
        for (t, &h) in self.tracks.iter_mut().zip(hit) {
            if h && t.stage == Stage::Tentative && cfg.confirms(t.hits, true) {
                let at = Vec2::new(t.state[0], t.state[1]);
                if confirmed.iter().all(|c| c.distance(at) > cfg.isolation_m) {
                    t.stage = Stage::Confirmed;
                }
            }
        }
    }

    fn absorb(&mut self, ti: usize, z: &Measurement, dt: f64) {
        let cfg = self.config;
        let t = &mut self.tracks[ti];
        let model = *model_of(&cfg, t.class);
        let r = if cfg.is_bed_piece(z) {
            cfg.bed_piece_position_sd_m.powi(2)
        } else {
            model.position_sd_m.powi(2)
        };
        if t.hits == 1 && dt > 0.0 {
            // Second hit: velocity from the displacement.
            let d = z.position - t.first_position;
            let v = (d.norm() / dt).min(model.max_speed_mps);
            t.state = [z.position.x, z.position.y, d.angle(), v, 0.0];
            let mut p = [[0.0; N]; N];
            p[0][0] = r;
            p[1][1] = r;
            p[2][2] = if v > 0.2 { 0.3 } else { 3.0 };
            p[3][3] = 0.5;
            p[4][4] = if model.turns { 0.5 } else { 0.0 };
            t.covariance = p;
        } else if let Some((x, p)) = update(&t.state, &t.covariance, z.position, r) {
            t.state = x;
            t.covariance = p;
        }
        t.state[3] = t.state[3].clamp(-model.max_speed_mps, model.max_speed_mps);
        (t.state, t.covariance) = canonical(&t.state, &t.covariance);
        t.hits += 1;
        t.misses = 0;
        t.returns = z.returns;
        let a = 0.3;
        t.length_m = (1.0 - a) * t.length_m + a * z.length_m;
        t.width_m = (1.0 - a) * t.width_m + a * z.width_m;
        t.height_m = (1.0 - a) * t.height_m + a * z.height_m;
        let p = t.existence_probability;
        let pd = cfg.detection_probability;
        t.existence_probability = p * pd / (p * pd + (1.0 - p) * cfg.false_alarm_ratio);
        if t.class == TrackClass::Unknown && z.class != TrackClass::Unknown {
            t.class = z.class;
        }
    }

    fn birth(&mut self, z: &Measurement) {
        let model = model_of(&self.config, z.class);
        let r = model.position_sd_m.powi(2);
        let mut p = [[0.0; N]; N];
        p[0][0] = r;
        p[1][1] = r;
        p[2][2] = std::f64::consts::PI.powi(2);
        p[3][3] = 1.0;
        p[4][4] = if model.turns { 0.5 } else { 0.0 };
        self.tracks.push(Track {
            id: self.next_id,
            class: z.class,
            stage: if self.config.confirms(1, false) {
                Stage::Confirmed
            } else {
                Stage::Tentative
            },
            state: [z.position.x, z.position.y, 0.0, 0.0, 0.0],
            covariance: p,
            existence_probability: 0.5,
            hits: 1,
            misses: 0,
            length_m: z.length_m,
            width_m: z.width_m,
            height_m: z.height_m,
            returns: z.returns,
            first_position: z.position,
        });
        self.next_id += 1;
    }
}

/// A frame this much older than the newest one the tracker has seen, s, is
/// not a frame out of order but a clock set back (NTP stepping a node's
/// clock): [`Tracker::step`] restarts its time from it. Without this every
/// frame until the clock came back to the newest would be simultaneous with
/// it, and the tracks would stand still however the people walked.
pub const CLOCK_SET_BACK_S: f64 = 1.0;

/// Whether two class guesses may be the same object (`Unknown` fits any).
#[must_use]
pub fn compatible(track: TrackClass, meas: TrackClass) -> bool {
    track == meas || track == TrackClass::Unknown || meas == TrackClass::Unknown
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn person_at(x: f64, y: f64) -> Measurement {
        Measurement {
            position: Vec2::new(x, y),
            class: TrackClass::Person,
            length_m: 0.4,
            width_m: 0.5,
            height_m: 1.7,
            returns: 20,
        }
    }

    #[test]
    fn a_walker_gets_one_stable_id_and_its_velocity() {
        let mut t = Tracker::new(TrackerConfig::default());
        for k in 0..30 {
            let time = f64::from(k) * 0.1;
            t.step(time, &[person_at(1.0 + 1.2 * time, 2.0)]);
        }
        let out: Vec<&Track> = t.reported().collect();
        assert_eq!(out.len(), 1);
        let s = out[0].state;
        assert!((s[3] - 1.2).abs() < 0.1, "speed {}", s[3]);
        assert!(s[2].abs() < 0.1, "heading {}", s[2]);
        assert!((s[0] - (1.0 + 1.2 * 2.9)).abs() < 0.05);
        assert_eq!(out[0].id, 1);
        assert!(out[0].existence_probability > 0.95);
    }

    #[test]
    fn a_clock_set_back_restarts_time_and_the_walker_is_still_followed() {
        let mut t = Tracker::new(TrackerConfig::default());
        let x = |k: i32| 1.0 + 1.2 * f64::from(k) * 0.1;
        for k in 0..20 {
            t.step(1000.0 + f64::from(k) * 0.1, &[person_at(x(k), 2.0)]);
        }
        // the clock is set back 600 s; the walker walks on
        for k in 20..40 {
            t.step(400.0 + f64::from(k) * 0.1, &[person_at(x(k), 2.0)]);
        }
        let out: Vec<&Track> = t.reported().collect();
        assert_eq!(out.len(), 1);
        assert_eq!(out[0].id, 1);
        let s = out[0].state;
        assert!((s[3] - 1.2).abs() < 0.1, "speed {}", s[3]);
        assert!((s[0] - x(39)).abs() < 0.05, "x {} for {}", s[0], x(39));
        // a frame a little out of order is still taken as simultaneous
        let before = t.tracks()[0].state;
        t.step(400.0 + 3.85, &[]);
        let after = t.tracks()[0].state;
        assert!(before.iter().zip(after).all(|(a, b)| (a - b).abs() < 1e-12));
    }

    fn bed_at(x: f64, y: f64) -> Measurement {
        Measurement {
            class: TrackClass::Bed,
            length_m: 2.1,
            width_m: 1.0,
            height_m: 0.9,
            ..person_at(x, y)
        }
    }

    #[test]
    fn a_bed_turning_a_corner_keeps_its_track_and_takes_the_new_heading() {
        // 0.9 m/s along +x for 4 s, then along +y: a constant-velocity model
        // must still be able to turn its heading (lateral acceleration noise)
        let mut t = Tracker::new(TrackerConfig::default());
        let mut ids = std::collections::BTreeSet::new();
        for k in 0..100 {
            let time = f64::from(k) * 0.1;
            let (x, y) = if time <= 4.0 {
                (0.9 * time, 0.0)
            } else {
                (3.6, 0.9 * (time - 4.0))
            };
            t.step(time, &[bed_at(x, y)]);
            for tr in t.reported() {
                ids.insert(tr.id);
                if k > 5 {
                    let d = (tr.state[0] - x).hypot(tr.state[1] - y);
                    assert!(d < 0.3, "frame {k}: {d:.2} m behind");
                }
            }
        }
        assert_eq!(ids.len(), 1, "{ids:?}");
        let b = t.reported().next().unwrap();
        assert!(
            (b.state[2] - std::f64::consts::FRAC_PI_2).abs() < 0.1,
            "heading {}",
            b.state[2]
        );
        assert!((b.state[3] - 0.9).abs() < 0.1, "speed {}", b.state[3]);
    }

    #[test]
    fn a_walker_who_turns_back_keeps_the_track() {
        // 1 m/s along +x for 2 s, then back along -x (the simulated routes'
        // turn in place)
        let mut t = Tracker::new(TrackerConfig::default());
        let mut ids = std::collections::BTreeSet::new();
        for k in 0..50 {
            let time = f64::from(k) * 0.1;
            let x = if time <= 2.0 { time } else { 4.0 - time };
            t.step(time, &[person_at(x, 0.0)]);
            for tr in t.reported() {
                ids.insert(tr.id);
                assert!(
                    (tr.state[0] - x).abs() < 0.25,
                    "frame {k}: {:.2} vs {x:.2}",
                    tr.state[0]
                );
            }
        }
        assert_eq!(ids.len(), 1, "{ids:?}");
        let w = t.reported().next().unwrap();
        assert!(
            (w.state[2].abs() - std::f64::consts::PI).abs() < 0.2,
            "heading {}",
            w.state[2]
        );
    }

    #[test]
    fn two_crossing_walkers_keep_their_ids() {
        let mut t = Tracker::new(TrackerConfig::default());
        let mut ids = std::collections::BTreeSet::new();
        for k in 0..60 {
            let time = f64::from(k) * 0.1;
            // one walks +x, one walks -x, passing 0.7 m apart at t = 3 s
            let a = person_at(1.2 * time, 0.35);
            let b = person_at(7.2 - 1.2 * time, -0.35);
            t.step(time, &[a, b]);
            for tr in t.reported() {
                ids.insert(tr.id);
            }
        }
        assert_eq!(ids.len(), 2, "{ids:?}");
        let a = t
            .reported()
            .find(|tr| tr.state[3] > 0.0 && tr.state[2].abs() < 0.5);
        assert!(
            a.is_some_and(|a| a.state[1] > 0.0),
            "the +x walker stays on the +y side"
        );
    }

    #[test]
    fn a_one_frame_false_alarm_never_confirms_and_occlusions_are_bridged() {
        let mut t = Tracker::new(TrackerConfig::default());
        t.step(0.0, &[person_at(5.0, 5.0)]);
        t.step(0.1, &[]);
        t.step(0.2, &[]);
        assert!(t.tracks().is_empty());
        for k in 0..20 {
            let time = 1.0 + f64::from(k) * 0.1;
            // hidden for frames 8..11
            let m = if (8..11).contains(&k) {
                vec![]
            } else {
                vec![person_at(time, 0.0)]
            };
            t.step(time, &m);
        }
        assert_eq!(t.reported().map(|tr| tr.id).collect::<Vec<_>>().len(), 1);
    }

    #[test]
    fn a_newcomer_alone_confirms_after_two_hits_one_beside_a_tracked_person_after_three() {
        let cfg = TrackerConfig::default();
        assert!(cfg.isolated_confirm_hits < cfg.confirm_hits);
        // a walker along y = 0, tracked from frame 0
        let walker = |k: u32| person_at(0.1 * f64::from(k), 0.0);
        // frames at which a newcomer (from frame 10) is first reported
        let first_reported = |newcomer_y: f64| {
            let mut t = Tracker::new(cfg);
            for k in 0..20 {
                let time = f64::from(k) * 0.1;
                let mut m = vec![walker(k)];
                if k >= 10 {
                    m.push(person_at(0.1 * f64::from(k), newcomer_y));
                }
                t.step(time, &m);
                if k >= 10 && t.reported().count() == 2 {
                    return Some(k - 10 + 1);
                }
            }
            None
        };
        let alone = first_reported(3.0);
        let beside = first_reported(0.8);
        assert_eq!(alone, Some(cfg.isolated_confirm_hits), "3 m from anyone");
        assert_eq!(
            beside,
            Some(cfg.confirm_hits),
            "0.8 m from a tracked person"
        );
        // a one-frame false alarm alone still never confirms
        let mut t = Tracker::new(cfg);
        t.step(0.0, &[person_at(5.0, 5.0)]);
        t.step(0.1, &[]);
        assert_eq!(t.reported().count(), 0);
    }

    #[test]
    fn a_bed_piece_pulls_the_beds_track_less_than_a_whole_side() {
        // a parked bed at (5, 0) seen whole for 20 frames, then one piece
        // placed 0.3 m off its centre
        let moved = |cfg: TrackerConfig| {
            let mut t = Tracker::new(cfg);
            for k in 0..20 {
                t.step(f64::from(k) * 0.1, &[bed_at(5.0, 0.0)]);
            }
            let piece = Measurement {
                length_m: 0.9,
                width_m: 0.08,
                ..bed_at(5.3, 0.0)
            };
            t.step(2.0, &[piece]);
            let out: Vec<&Track> = t.reported().collect();
            assert_eq!(out.len(), 1, "the piece updates the bed's track");
            out[0].state[0] - 5.0
        };
        let cfg = TrackerConfig::default();
        let as_piece = moved(cfg);
        let as_side = moved(TrackerConfig {
            bed_piece_position_sd_m: cfg.bed.position_sd_m,
            ..cfg
        });
        assert!(
            as_piece > 0.0 && as_piece < 0.6 * as_side,
            "{as_piece} vs {as_side}"
        );
    }

    #[test]
    fn a_bad_tracker_setting_is_named() {
        assert_eq!(TrackerConfig::default().validate(), Ok(()));
        let bad = |c: TrackerConfig| c.validate().unwrap_err();
        let d = TrackerConfig::default();
        let mut person = d.person;
        person.gate_m = f64::NAN;
        assert!(bad(TrackerConfig { person, ..d }).starts_with("person.gate_m"));
        let mut bed = d.bed;
        bed.position_sd_m = 0.0;
        assert!(bad(TrackerConfig { bed, ..d }).starts_with("bed.position_sd_m"));
        // every bad key at once
        assert_eq!(
            bad(TrackerConfig {
                person,
                bed,
                isolation_m: -1.0,
                ..d
            }),
            "person.gate_m must be a finite number > 0, not NaN; \
             bed.position_sd_m must be a finite number > 0, not 0; \
             isolation_m must be a finite number ≥ 0, not -1"
        );
        assert!(
            bad(TrackerConfig {
                isolation_m: -1.0,
                ..d
            })
            .starts_with("isolation_m")
        );
        assert!(
            bad(TrackerConfig {
                confirm_hits: 0,
                ..d
            })
            .contains("confirm_hits")
        );
        assert!(
            bad(TrackerConfig {
                detection_probability: 1.0,
                ..d
            })
            .starts_with("detection_probability")
        );
    }

    #[test]
    fn a_piece_of_a_tracked_bed_starts_no_track_a_second_bed_and_a_person_beside_it_do() {
        let cfg = TrackerConfig::default();
        // a parked bed at (5, 0), tracked from frame 0
        let bed = bed_at(5.0, 0.0);
        // from frame 10: its end board placed 0.8 m off its centre (a piece),
        // a second bed parked beside it (1.2 m: centres a bed's width and a
        // gap apart) and a person 0.8 m from it
        let piece = Measurement {
            length_m: 0.9,
            width_m: 0.08,
            ..bed_at(5.8, 0.0)
        };
        let run = |extra: &[Measurement]| {
            let mut t = Tracker::new(cfg);
            for k in 0..20 {
                let mut m = vec![bed];
                if k >= 10 {
                    m.extend_from_slice(extra);
                }
                t.step(f64::from(k) * 0.1, &m);
            }
            t
        };
        let t = run(&[piece]);
        assert_eq!(t.tracks().len(), 1, "the piece started a track");
        assert_eq!(t.reported().count(), 1);
        let second = bed_at(5.0, 1.2);
        let person = person_at(5.0, -0.8);
        let t = run(&[piece, second, person]);
        let mut at: Vec<(TrackClass, f64)> = t
            .reported()
            .map(|tr| (tr.class, (tr.state[1] * 10.0).round() / 10.0))
            .collect();
        at.sort_by(|a, b| a.1.total_cmp(&b.1));
        assert_eq!(
            at,
            [
                (TrackClass::Person, -0.8),
                (TrackClass::Bed, 0.0),
                (TrackClass::Bed, 1.2)
            ]
        );
        // a whole side there is placed well and may start a track (the
        // bed's own may have drifted off it)
        let side = bed_at(5.8, 0.0);
        assert!(side.length_m >= cfg.bed_piece_max_length_m);
        assert_eq!(run(&[side]).reported().count(), 2);
        // disabled, the piece is tracked as a bed of its own
        let mut t = Tracker::new(TrackerConfig {
            bed_piece_radius_m: 0.0,
            ..cfg
        });
        for k in 0..20 {
            let m = if k >= 10 { vec![bed, piece] } else { vec![bed] };
            t.step(f64::from(k) * 0.1, &m);
        }
        assert_eq!(t.reported().count(), 2);
    }

    #[test]
    fn a_hidden_track_is_not_reported_but_keeps_its_id() {
        for report_max_misses in [0, 2] {
            let mut t = Tracker::new(TrackerConfig {
                report_max_misses,
                ..TrackerConfig::default()
            });
            let mut reported = Vec::new();
            for k in 0..20 {
                let time = f64::from(k) * 0.1;
                // hidden for frames 10..13
                let m = if (10..13).contains(&k) {
                    vec![]
                } else {
                    vec![person_at(time, 0.0)]
                };
                t.step(time, &m);
                reported.push(t.reported().map(|tr| tr.id).collect::<Vec<_>>());
            }
            let id = reported[9][0];
            // coasting for misses 1, 2, 3 in frames 10, 11, 12
            for (k, ids) in reported.iter().enumerate().skip(10).take(3) {
                let misses = (k - 9) as u32;
                let expected = if misses <= report_max_misses {
                    vec![id]
                } else {
                    vec![]
                };
                assert_eq!(
                    *ids, expected,
                    "frame {k}, report_max_misses {report_max_misses}"
                );
            }
            assert_eq!(reported[13], vec![id], "seen again: the same id");
        }
    }

    #[test]
    fn a_thin_track_is_not_reported_but_keeps_its_id() {
        let mut t = Tracker::new(TrackerConfig::default());
        let min = t.config.report_min_returns;
        assert!(min > 1);
        let mut reported = Vec::new();
        for k in 0..20 {
            let time = f64::from(k) * 0.1;
            let mut m = person_at(time, 0.0);
            // mostly hidden for frames 10..13: a cluster one return short
            if (10..13).contains(&k) {
                m.returns = min - 1;
            }
            t.step(time, &[m]);
            reported.push(t.reported().map(|x| x.id).collect::<Vec<_>>());
        }
        let id = reported[9][0];
        assert_eq!(reported[9], vec![id]);
        for ids in &reported[10..13] {
            assert!(ids.is_empty(), "{reported:?}");
        }
        assert_eq!(t.tracks().len(), 1, "the thin measurements updated it");
        assert_eq!(reported[13], vec![id], "seen well again: the same id");
        // and with the rule off, the thin frames are reported too
        let mut t = Tracker::new(TrackerConfig {
            report_min_returns: 0,
            ..TrackerConfig::default()
        });
        for k in 0..13 {
            let mut m = person_at(f64::from(k) * 0.1, 0.0);
            m.returns = 1;
            t.step(f64::from(k) * 0.1, &[m]);
        }
        assert_eq!(t.reported().count(), 1);
    }

    #[test]
    fn bad_input_changes_nothing_it_should_not() {
        let mut t = Tracker::new(TrackerConfig::default());
        t.step(0.0, &[person_at(f64::NAN, 0.0)]);
        assert!(t.tracks().is_empty());
        t.step(f64::NAN, &[person_at(1.0, 1.0)]);
        t.step(-5.0, &[person_at(1.0, 1.0)]);
        assert_eq!(t.tracks().len(), 1);
    }

    proptest! {
        #[test]
        fn sparse_prediction_equals_the_dense_jacobian_product(
            v in -3.0..3.0_f64, yaw in -3.0..3.0_f64, dt in -1.0..1.0_f64, c in -0.2..0.2_f64
        ) {
            let mut p = identity();
            for i in 0..N {
                for j in 0..N {
                    p[i][j] += if i == j { 0.5 * i as f64 } else { c * (i + j) as f64 * 0.1 };
                }
            }
            let p = symmetrize(p);
            for model in [ClassModel::person(), ClassModel::bed()] {
                let (_, q) = predict(&[1.0, 2.0, yaw, v, 0.3], &p, dt, &model);
                let (s, co) = yaw.sin_cos();
                let mut f = identity();
                f[0][2] = -v * s * dt;
                f[0][3] = co * dt;
                f[1][2] = v * co * dt;
                f[1][3] = s * dt;
                if model.turns { f[2][4] = dt } else { f[4][4] = 0.0 }
                let dense = mul_t(&mul(&f, &p), &f);
                let zero_q = ClassModel { accel_sd_mps2: 0.0, yaw_accel_sd_radps2: 0.0, ..model };
                let (_, q0) = predict(&[1.0, 2.0, yaw, v, 0.3], &p, dt, &zero_q);
                for i in 0..N {
                    for j in 0..N {
                        prop_assert!((q0[i][j] - dense[i][j]).abs() < 1e-12, "{i},{j}");
                        prop_assert!(q[i][j].is_finite());
                    }
                }
            }
        }

        #[test]
        fn position_prediction_is_the_full_predictions_position_block_bit_for_bit(
            x in -50.0..50.0_f64, v in -3.0..3.0_f64, w in -2.0..2.0_f64, yaw in -7.0..7.0_f64,
            dt in -1.0..2.0_f64, c in -0.2..0.2_f64, d in 0.01..2.0_f64
        ) {
            let mut p = identity();
            for i in 0..N {
                for j in 0..N {
                    p[i][j] = if i == j { d * (1.0 + i as f64) } else { c * (i + 2 * j) as f64 };
                }
            }
            let p = symmetrize(p);
            let state = [x, -x * 0.3, yaw, v, w];
            for model in [ClassModel::person(), ClassModel::bed()] {
                let (s, q) = predict(&state, &p, dt, &model);
                let (xy, pos) = predict_position(&state, &p, dt, &model);
                prop_assert_eq!(xy.map(f64::to_bits), [s[0], s[1]].map(f64::to_bits));
                for i in 0..2 {
                    prop_assert_eq!(pos[i].map(f64::to_bits), [q[i][0], q[i][1]].map(f64::to_bits));
                }
            }
        }

        #[test]
        fn prediction_keeps_covariance_symmetric_psd(
            v in -3.0..3.0_f64, w in -2.0..2.0_f64, yaw in -3.0..3.0_f64, dt in 0.0..1.0_f64
        ) {
            let mut p = identity();
            p[0][1] = 0.3;
            p[1][0] = 0.3;
            for model in [ClassModel::person(), ClassModel::bed()] {
                let (x, q) = predict(&[1.0, 2.0, yaw, v, w], &p, dt, &model);
                prop_assert!(x.iter().all(|v| v.is_finite()));
                for i in 0..N {
                    prop_assert!(q[i][i] >= -1e-12);
                    for j in 0..N {
                        prop_assert!((q[i][j] - q[j][i]).abs() < 1e-12);
                    }
                }
                if !model.turns {
                    prop_assert!(x[4].abs() < 1e-15);
                }
            }
        }
    }
}
