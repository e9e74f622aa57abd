//! Detection and tracking metrics on the floor plane: the paper's precision,
//! recall and average distance error, CLEAR MOT (MOTA, MOTP, ID switches) and
//! IDF1 — computed exactly as py-motmetrics computes them from plain Euclidean
//! distance matrices with pairs beyond the gate marked as forbidden.
//!
//! Per frame ([`MotAccumulator::update`], after py-motmetrics' `update`):
//! 1. pairs matched in an earlier frame are kept if both are present and
//!    within the gate;
//! 2. the rest are matched by the Hungarian method (most pairs, then least
//!    total distance);
//! 3. a match whose ground-truth object was last matched to another
//!    hypothesis is an ID switch;
//! 4. unmatched ground truth are misses (FN), unmatched hypotheses false
//!    positives (FP).
//!
//! Then, with *detections* = matches + switches:
//! precision = detections / hypotheses, recall = detections / ground truth,
//! Avg. DE = MOTP = mean distance of detections, MOTA = 1 − (FN + FP + IDSW) /
//! ground truth, IDF1 = 2·IDTP / (ground truth + hypotheses) with IDTP from the
//! global one-to-one matching of ground-truth and hypothesis trajectories
//! that maximises the number of frames in which they lie within the gate.
//!
//! Ratios with a zero denominator are NaN, as in py-motmetrics.

use std::collections::BTreeMap;

use crate::assignment::{self, CostMatrix};

/// Default matching gate: a hypothesis farther than this from a ground-truth
/// object cannot be matched to it.
pub const DEFAULT_GATE_M: f64 = 0.5;

/// One labelled position on the floor (ground truth or hypothesis).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Labeled {
    pub id: u64,
    pub x_m: f64,
    pub y_m: f64,
}

/// Why a frame cannot be evaluated.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MetricsError {
    #[error("frame {frame}: {what} id {id} appears twice")]
    DuplicateId {
        frame: u64,
        what: &'static str,
        id: u64,
    },
    #[error("frame {frame}: {what} id {id} has a non-finite position")]
    NonFinite {
        frame: u64,
        what: &'static str,
        id: u64,
    },
    #[error("the gate must be finite and > 0, got {0}")]
    BadGate(f64),
}

/// Accumulates per-frame matching events; [`MotAccumulator::summary`] gives
/// the metrics so far.
#[derive(Debug, Clone)]
pub struct MotAccumulator {
    gate_m: f64,
    frames: u64,
    /// Ground-truth id → hypothesis id it was last matched to.
    last_match: BTreeMap<u64, u64>,
    matches: u64,
    switches: u64,
    false_positives: u64,
    misses: u64,
    sum_distance_m: f64,
    num_objects: u64,
    num_predictions: u64,
    /// Frames in which (gt id, hyp id) lay within the gate: IDF1's evidence.
    co_occurrence: BTreeMap<(u64, u64), u64>,
}

/// The metrics of everything accumulated.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Summary {
    pub frames: u64,
    /// Ground-truth appearances over all frames.
    pub num_objects: u64,
    /// Hypothesis appearances over all frames.
    pub num_predictions: u64,
    pub matches: u64,
    pub id_switches: u64,
    pub fp: u64,
    #[serde(rename = "fn")]
    pub fn_: u64,
    pub precision: f64,
    pub recall: f64,
    pub f1: f64,
    /// Mean distance of matched pairs (the paper's Avg. DE; equals MOTP).
    pub avg_de_m: f64,
    pub mota: f64,
    pub motp_m: f64,
    pub idf1: f64,
    pub idtp: u64,
    pub idfp: u64,
    pub idfn: u64,
}

impl MotAccumulator {
    /// An empty accumulator with a matching gate in metres.
    ///
    /// # Errors
    /// If the gate is not a finite positive number.
    pub fn new(gate_m: f64) -> Result<Self, MetricsError> {
        if !(gate_m.is_finite() && gate_m > 0.0) {
            return Err(MetricsError::BadGate(gate_m));
        }
        Ok(Self {
            gate_m,
            frames: 0,
            last_match: BTreeMap::new(),
            matches: 0,
            switches: 0,
            false_positives: 0,
            misses: 0,
            sum_distance_m: 0.0,
            num_objects: 0,
            num_predictions: 0,
            co_occurrence: BTreeMap::new(),
        })
    }

    #[must_use]
    pub fn gate_m(&self) -> f64 {
        self.gate_m
    }

    /// Adds one frame. Frames must come in time order.
    ///
    /// # Errors
    /// On a duplicate id or a non-finite position within the frame; the
    /// accumulator is then unchanged.
    pub fn update(
        &mut self,
        frame: u64,
        gt: &[Labeled],
        hyp: &[Labeled],
    ) -> Result<FrameEvents, MetricsError> {
        check_frame(frame, "ground-truth", gt)?;
        check_frame(frame, "hypothesis", hyp)?;
        self.frames += 1;
        self.num_objects += gt.len() as u64;
        self.num_predictions += hyp.len() as u64;

        let mut dist = CostMatrix::from_fn(gt.len(), hyp.len(), |i, j| {
            let d = (gt[i].x_m - hyp[j].x_m).hypot(gt[i].y_m - hyp[j].y_m);
            if d <= self.gate_m { d } else { f64::INFINITY }
        });
        for (i, g) in gt.iter().enumerate() {
            for (j, h) in hyp.iter().enumerate() {
                if dist.get(i, j).is_finite() {
                    *self.co_occurrence.entry((g.id, h.id)).or_insert(0) += 1;
                }
            }
        }

        let mut events = FrameEvents::default();
        let mut gt_done = vec![false; gt.len()];
        let mut hyp_done = vec![false; hyp.len()];
        // 1. Keep established pairs.
        for (i, g) in gt.iter().enumerate() {
            let Some(&h_prev) = self.last_match.get(&g.id) else {
                continue;
            };
            let Some(j) = (0..hyp.len()).find(|&j| !hyp_done[j] && hyp[j].id == h_prev) else {
                continue;
            };
            let d = dist.get(i, j);
            if d.is_finite() {
                gt_done[i] = true;
                hyp_done[j] = true;
                self.matches += 1;
                self.sum_distance_m += d;
                events.matched.push((g.id, hyp[j].id, d));
            }
        }
        // 2. Match the rest.
        for i in (0..gt.len()).filter(|&i| gt_done[i]) {
            dist.forbid_row(i);
        }
        for j in (0..hyp.len()).filter(|&j| hyp_done[j]) {
            dist.forbid_col(j);
        }
        for p in assignment::solve(&dist) {
            let (o, h) = (gt[p.row].id, hyp[p.col].id);
            let switched = self.last_match.get(&o).is_some_and(|&prev| prev != h);
            if switched {
                self.switches += 1;
                events.switched.push((o, h, p.cost));
            } else {
                self.matches += 1;
                events.matched.push((o, h, p.cost));
            }
            self.sum_distance_m += p.cost;
            self.last_match.insert(o, h);
            gt_done[p.row] = true;
            hyp_done[p.col] = true;
        }
        // 3./4. Misses and false positives.
        for (i, g) in gt.iter().enumerate() {
            if !gt_done[i] {
                self.misses += 1;
                events.missed.push(g.id);
            }
        }
        for (j, h) in hyp.iter().enumerate() {
            if !hyp_done[j] {
                self.false_positives += 1;
                events.false_positives.push(h.id);
            }
        }
        Ok(events)
    }

    /// The metrics of all frames so far.
    #[must_use]
    pub fn summary(&self) -> Summary {
        let detections = self.matches + self.switches;
        let idtp = self.id_true_positives();
        let div = |a: f64, b: f64| a / b; // 0/0 = NaN, as py-motmetrics
        let precision = div(detections as f64, self.num_predictions as f64);
        let recall = div(detections as f64, self.num_objects as f64);
        let motp = div(self.sum_distance_m, detections as f64);
        Summary {
            frames: self.frames,
            num_objects: self.num_objects,
            num_predictions: self.num_predictions,
            matches: self.matches,
            id_switches: self.switches,
            fp: self.false_positives,
            fn_: self.misses,
            precision,
            recall,
            f1: div(2.0 * precision * recall, precision + recall),
            avg_de_m: motp,
            mota: 1.0
                - div(
                    (self.misses + self.switches + self.false_positives) as f64,
                    self.num_objects as f64,
                ),
            motp_m: motp,
            idf1: div(
                2.0 * idtp as f64,
                (self.num_objects + self.num_predictions) as f64,
            ),
            idtp,
            idfp: self.num_predictions - idtp,
            idfn: self.num_objects - idtp,
        }
    }

    /// The largest total co-occurrence over one-to-one pairings of ground
    /// truth and hypothesis trajectories.
    fn id_true_positives(&self) -> u64 {
        let mut gt_index = BTreeMap::new();
        let mut hyp_index = BTreeMap::new();
        for &(o, h) in self.co_occurrence.keys() {
            let n = gt_index.len();
            gt_index.entry(o).or_insert(n);
            let n = hyp_index.len();
            hyp_index.entry(h).or_insert(n);
        }
        let mut weights = CostMatrix::from_fn(gt_index.len(), hyp_index.len(), |_, _| 0.0);
        for (&(o, h), &n) in &self.co_occurrence {
            weights.set(gt_index[&o], hyp_index[&h], -(n as f64));
        }
        assignment::solve(&weights)
            .iter()
            .map(|p| (-p.cost).round() as u64)
            .sum()
    }
}

/// What one [`MotAccumulator::update`] decided.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FrameEvents {
    /// (gt id, hyp id, distance m)
    pub matched: Vec<(u64, u64, f64)>,
    /// (gt id, new hyp id, distance m)
    pub switched: Vec<(u64, u64, f64)>,
    pub missed: Vec<u64>,
    pub false_positives: Vec<u64>,
}

fn check_frame(frame: u64, what: &'static str, items: &[Labeled]) -> Result<(), MetricsError> {
    let mut seen = std::collections::HashSet::with_capacity(items.len());
    for it in items {
        if !(it.x_m.is_finite() && it.y_m.is_finite()) {
            return Err(MetricsError::NonFinite {
                frame,
                what,
                id: it.id,
            });
        }
        if !seen.insert(it.id) {
            return Err(MetricsError::DuplicateId {
                frame,
                what,
                id: it.id,
            });
        }
    }
    Ok(())
}

/// Evaluates whole sequences: `frames` yields (frame, gt, hyp) in order.
///
/// # Errors
/// As [`MotAccumulator::update`] and [`MotAccumulator::new`].
pub fn evaluate<'a>(
    gate_m: f64,
    frames: impl IntoIterator<Item = (u64, &'a [Labeled], &'a [Labeled])>,
) -> Result<Summary, MetricsError> {
    let mut acc = MotAccumulator::new(gate_m)?;
    for (frame, gt, hyp) in frames {
        acc.update(frame, gt, hyp)?;
    }
    Ok(acc.summary())
}

/// Positions per frame, as read from a `frame,id,x,y` table.
pub type FrameTable = BTreeMap<u64, Vec<Labeled>>;

/// Why a `frame,id,x,y` table cannot be read.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CsvError {
    #[error("line 1: expected the header `frame,id,x,y`, found `{0}`")]
    Header(String),
    #[error("line {line}: {reason}")]
    Row { line: usize, reason: String },
}

/// Parses the CSV of `corridor metrics`: a header line `frame,id,x,y`, then
/// one row per object and frame (frame and id non-negative integers, x and y
/// metres in `map`). Blank lines are ignored.
///
/// # Errors
/// On a wrong header, a malformed or non-finite value, or an id twice in one
/// frame, naming the line.
pub fn parse_frame_table(text: &str) -> Result<FrameTable, CsvError> {
    let mut lines = text.lines().enumerate();
    let header = lines.next().map_or("", |(_, l)| l.trim());
    let cols: Vec<&str> = header.split(',').map(str::trim).collect();
    if cols != ["frame", "id", "x", "y"] {
        return Err(CsvError::Header(header.to_owned()));
    }
    let mut table = FrameTable::new();
    for (index, raw) in lines {
        let line = index + 1;
        let raw = raw.trim();
        if raw.is_empty() {
            continue;
        }
        let row = |reason: String| CsvError::Row { line, reason };
        let fields: Vec<&str> = raw.split(',').map(str::trim).collect();
        let [frame, id, x, y] = fields[..] else {
            return Err(row(format!("expected 4 fields, found {}", fields.len())));
        };
        let int = |name: &str, v: &str| {
            v.parse::<u64>()
                .map_err(|_| row(format!("{name} `{v}` is not a non-negative integer")))
        };
        let float = |name: &str, v: &str| match v.parse::<f64>() {
            Ok(f) if f.is_finite() => Ok(f),
            _ => Err(row(format!("{name} `{v}` is not a finite number"))),
        };
        let frame = int("frame", frame)?;
        let item = Labeled {
            id: int("id", id)?,
            x_m: float("x", x)?,
            y_m: float("y", y)?,
        };
        let rows = table.entry(frame).or_default();
        if rows.iter().any(|r| r.id == item.id) {
            return Err(row(format!(
                "id {} appears twice in frame {frame}",
                item.id
            )));
        }
        rows.push(item);
    }
    Ok(table)
}

/// Evaluates two tables frame by frame (every frame present in either).
///
/// # Errors
/// As [`MotAccumulator::new`].
pub fn evaluate_tables(
    gate_m: f64,
    gt: &FrameTable,
    hyp: &FrameTable,
) -> Result<Summary, MetricsError> {
    let frames: std::collections::BTreeSet<u64> = gt.keys().chain(hyp.keys()).copied().collect();
    let empty = Vec::new();
    evaluate(
        gate_m,
        frames.into_iter().map(|f| {
            (
                f,
                gt.get(&f).unwrap_or(&empty).as_slice(),
                hyp.get(&f).unwrap_or(&empty).as_slice(),
            )
        }),
    )
}

/// A human-readable table of a summary.
#[must_use]
pub fn render_summary(s: &Summary, gate_m: f64) -> String {
    format!(
        "frames {frames}, ground truth {gt}, hypotheses {hyp}, gate {gate_m} m\n\
         precision  {p:.4}\n\
         recall     {r:.4}\n\
         Avg. DE    {de:.4} m\n\
         MOTA       {mota:.4}\n\
         MOTP       {motp:.4} m\n\
         IDF1       {idf1:.4}\n\
         ID switches {sw}\n\
         FP          {fp}\n\
         FN          {fn_}\n",
        frames = s.frames,
        gt = s.num_objects,
        hyp = s.num_predictions,
        p = s.precision,
        r = s.recall,
        de = s.avg_de_m,
        mota = s.mota,
        motp = s.motp_m,
        idf1 = s.idf1,
        sw = s.id_switches,
        fp = s.fp,
        fn_ = s.fn_,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn l(id: u64, x_m: f64, y_m: f64) -> Labeled {
        Labeled { id, x_m, y_m }
    }

    #[test]
    fn perfect_tracking_scores_one() {
        let gt = [l(1, 0.0, 0.0), l(2, 3.0, 0.0)];
        let hyp = [l(10, 0.1, 0.0), l(20, 3.0, 0.2)];
        let mut acc = MotAccumulator::new(DEFAULT_GATE_M).unwrap();
        for f in 0..10 {
            acc.update(f, &gt, &hyp).unwrap();
        }
        let s = acc.summary();
        assert_eq!((s.matches, s.id_switches, s.fp, s.fn_), (20, 0, 0, 0));
        assert!((s.precision - 1.0).abs() < 1e-12 && (s.recall - 1.0).abs() < 1e-12);
        assert!((s.mota - 1.0).abs() < 1e-12 && (s.idf1 - 1.0).abs() < 1e-12);
        assert!((s.avg_de_m - 0.15).abs() < 1e-12);
    }

    #[test]
    fn an_id_swap_is_one_switch_and_costs_idf1() {
        let mut acc = MotAccumulator::new(DEFAULT_GATE_M).unwrap();
        let gt = [l(1, 0.0, 0.0)];
        for f in 0..4 {
            acc.update(f, &gt, &[l(10, 0.0, 0.1)]).unwrap();
        }
        for f in 4..8 {
            let e = acc.update(f, &gt, &[l(11, 0.0, 0.1)]).unwrap();
            assert_eq!(e.switched.len(), usize::from(f == 4));
        }
        let s = acc.summary();
        assert_eq!(s.id_switches, 1);
        assert!((s.mota - (1.0 - 1.0 / 8.0)).abs() < 1e-12);
        assert_eq!(s.idtp, 4);
        assert!((s.idf1 - 0.5).abs() < 1e-12);
    }

    #[test]
    fn beyond_the_gate_is_a_miss_and_a_false_positive() {
        let mut acc = MotAccumulator::new(0.5).unwrap();
        let e = acc.update(0, &[l(1, 0.0, 0.0)], &[l(9, 0.6, 0.0)]).unwrap();
        assert_eq!(
            (e.missed.as_slice(), e.false_positives.as_slice()),
            (&[1][..], &[9][..])
        );
        let s = acc.summary();
        assert!(s.precision.abs() < 1e-12 && s.avg_de_m.is_nan());
    }

    #[test]
    fn csv_tables_parse_and_report_bad_rows_by_line() {
        let t = parse_frame_table("frame,id,x,y\n0,1,0.5,-1\n\n0,2,1e1,2\n3,1,0,0\n").unwrap();
        assert_eq!(t.len(), 2);
        assert_eq!(t[&0][1], l(2, 10.0, 2.0));
        let err = |s: &str| parse_frame_table(s).unwrap_err().to_string();
        assert_eq!(
            err("f,id,x,y\n"),
            "line 1: expected the header `frame,id,x,y`, found `f,id,x,y`"
        );
        assert_eq!(
            err("frame,id,x,y\n0,1,nan,0\n"),
            "line 2: x `nan` is not a finite number"
        );
        assert_eq!(
            err("frame,id,x,y\n0,1,0\n"),
            "line 2: expected 4 fields, found 3"
        );
        assert_eq!(
            err("frame,id,x,y\n-1,1,0,0\n"),
            "line 2: frame `-1` is not a non-negative integer"
        );
        assert_eq!(
            err("frame,id,x,y\n0,1,0,0\n0,1,2,2\n"),
            "line 3: id 1 appears twice in frame 0"
        );
    }

    #[test]
    fn bad_input_is_a_clear_error_and_changes_nothing() {
        let mut acc = MotAccumulator::new(0.5).unwrap();
        let err = acc
            .update(3, &[l(1, 0.0, 0.0), l(1, 1.0, 0.0)], &[])
            .unwrap_err();
        assert_eq!(err.to_string(), "frame 3: ground-truth id 1 appears twice");
        assert!(acc.update(4, &[], &[l(2, f64::NAN, 0.0)]).is_err());
        assert_eq!(acc.summary().frames, 0);
        assert!(MotAccumulator::new(f64::NAN).is_err());
        assert!(MotAccumulator::new(0.0).is_err());
    }
}
