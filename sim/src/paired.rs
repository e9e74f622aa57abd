//! Is delay-aware fusion better than the baseline, or is the difference in
//! Table III within noise? A paired circular block bootstrap over frames.
//!
//! Both methods see the same frames, so their difference is judged frame by
//! frame: each resample draws blocks of consecutive frames (circularly, the
//! same blocks for both methods) within each seed, recomputes each seed's
//! precision, recall and Avg. DE from the summed counts, averages the seeds
//! as the table does, and takes delay-aware minus baseline. The 2.5 % and
//! 97.5 % quantiles of that difference over the resamples are the 95 %
//! interval. Blocks, not single frames, because frames are not independent:
//! a person who turns inside the delay is missed for several frames in a
//! row, and resampling single frames would make such a run look like many
//! independent events (an interval too narrow). Seeds are strata: a resample
//! keeps each seed's frame count.
//!
//! That interval is frame-sampling noise within the seeds' scenes: it says
//! nothing of scenes not run. With many seeds, [`Bootstrap::over_seeds`]
//! resamples the seeds too (a two-stage bootstrap: the seeds with
//! replacement, then blocks within each drawn seed), so the interval also
//! holds the spread from scene to scene, and speaks of scenes like these
//! rather than of these scenes.
//!
//! A verdict reads the interval: `better` or `worse` where it excludes zero,
//! `within-noise` where it holds zero, `same` where every resample gives
//! zero (both methods scored the same in every frame, e.g. both at 1.0000).

use crate::eval_delay::{DelayCell, FrameScore, name_key};
use crate::rng::Rng;

/// Frames per block by default (3 s at the simulator's 10 Hz: longer than
/// the runs of misses a turn causes).
pub const DEFAULT_BLOCK_FRAMES: usize = 30;
/// Bootstrap resamples per cell.
pub const RESAMPLES: usize = 2000;
/// Coverage of the interval.
pub const CONFIDENCE: f64 = 0.95;

/// How the bootstrap resamples.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct Bootstrap {
    /// Frames per block (>= 1).
    pub block_frames: usize,
    pub resamples: usize,
    /// Seed of the resampling stream (each cell derives its own from it and
    /// the cell's scenario and delay).
    pub seed: u64,
    /// Resample the seeds too, with replacement, before the blocks within
    /// each (see the module's doc). Meaningful with many seeds (a dozen or
    /// more); with one seed it changes nothing.
    pub over_seeds: bool,
}

impl Default for Bootstrap {
    fn default() -> Self {
        Self {
            block_frames: DEFAULT_BLOCK_FRAMES,
            resamples: RESAMPLES,
            seed: 0,
            over_seeds: false,
        }
    }
}

/// What a difference's interval says.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Verdict {
    /// The interval excludes zero on delay-aware's good side.
    Better,
    /// The interval excludes zero on its bad side.
    Worse,
    /// The interval holds zero.
    WithinNoise,
    /// Every resample gave exactly zero.
    Same,
}

impl Verdict {
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Better => "better",
            Self::Worse => "worse",
            Self::WithinNoise => "within-noise",
            Self::Same => "same",
        }
    }
}

/// The metrics compared, in output order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Metric {
    Precision,
    Recall,
    AvgDeM,
}

impl Metric {
    pub const ALL: [Self; 3] = [Self::Precision, Self::Recall, Self::AvgDeM];

    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Precision => "precision",
            Self::Recall => "recall",
            Self::AvgDeM => "avg_de_m",
        }
    }

    /// Whether a larger value is better.
    #[must_use]
    pub fn higher_is_better(self) -> bool {
        !matches!(self, Self::AvgDeM)
    }

    fn of(self, row: &crate::eval_delay::DelayRow) -> f64 {
        match self {
            Self::Precision => row.precision,
            Self::Recall => row.recall,
            Self::AvgDeM => row.avg_de_m,
        }
    }
}

/// Delay-aware minus baseline in one metric of one (scenario, delay); the
/// `comparisons` of `eval delay --json` (read back by `eval differences`).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Comparison {
    pub scenario: String,
    pub delay_ms: f64,
    pub metric: Metric,
    /// The table's values (the mean over seeds).
    pub baseline: f64,
    pub delay_aware: f64,
    /// `delay_aware - baseline`.
    pub difference: f64,
    /// The 95 % interval of the difference.
    pub ci_low: f64,
    pub ci_high: f64,
    pub verdict: Verdict,
}

/// Summed counts of a span of frames, both methods.
#[derive(Debug, Clone, Copy, Default)]
struct Sums {
    objects: f64,
    predictions: [f64; 2],
    detections: [f64; 2],
    distance_m: [f64; 2],
}

impl Sums {
    fn of(a: &FrameScore, b: &FrameScore) -> Self {
        Self {
            objects: f64::from(a.objects),
            predictions: [a.predictions, b.predictions].map(f64::from),
            detections: [a.detections, b.detections].map(f64::from),
            distance_m: [a.distance_m, b.distance_m],
        }
    }

    fn add(&mut self, o: &Self, sign: f64) {
        self.objects += sign * o.objects;
        for m in 0..2 {
            self.predictions[m] += sign * o.predictions[m];
            self.detections[m] += sign * o.detections[m];
            self.distance_m[m] += sign * o.distance_m[m];
        }
    }

    /// Method `m`'s value of `metric` (NaN where it is 0/0).
    fn metric(&self, metric: Metric, m: usize) -> f64 {
        match metric {
            Metric::Precision => self.detections[m] / self.predictions[m],
            Metric::Recall => self.detections[m] / self.objects,
            Metric::AvgDeM => self.distance_m[m] / self.detections[m],
        }
    }
}

/// One seed's paired frames, as prefix sums over the frames twice over (a
/// circular block is then one subtraction).
struct Stratum {
    frames: usize,
    /// `prefix[i]`: the sum of the first `i` frames of the doubled sequence.
    prefix: Vec<Sums>,
}

impl Stratum {
    fn new(a: &[FrameScore], b: &[FrameScore]) -> Self {
        assert_eq!(a.len(), b.len(), "both methods score the same frames");
        let mut prefix = Vec::with_capacity(2 * a.len() + 1);
        let mut sum = Sums::default();
        prefix.push(sum);
        for (fa, fb) in a.iter().zip(b).chain(a.iter().zip(b)) {
            sum.add(&Sums::of(fa, fb), 1.0);
            prefix.push(sum);
        }
        Self {
            frames: a.len(),
            prefix,
        }
    }

    /// The sums of `len` frames from `start`, wrapping at the end.
    fn span(&self, start: usize, len: usize) -> Sums {
        let mut s = self.prefix[start + len];
        s.add(&self.prefix[start], -1.0);
        s
    }

    /// The sums of one resample: circular blocks of `block` frames from
    /// random starts until the stratum's frame count is reached (the last
    /// block cut short).
    fn resample(&self, block: usize, rng: &mut Rng) -> Sums {
        let mut sums = Sums::default();
        let mut left = self.frames;
        while left > 0 {
            let len = block.min(left);
            sums.add(&self.span(rng.below(self.frames), len), 1.0);
            left -= len;
        }
        sums
    }
}

/// The `q` quantile of sorted values, interpolated linearly between order
/// statistics (NumPy's default).
fn quantile(sorted: &[f64], q: f64) -> f64 {
    let Some(&last) = sorted.last() else {
        return f64::NAN;
    };
    let h = q * (sorted.len() - 1) as f64;
    let i = h.floor() as usize;
    if i + 1 >= sorted.len() {
        return last;
    }
    sorted[i] + (h - i as f64) * (sorted[i + 1] - sorted[i])
}

/// The bootstrap distribution of delay-aware minus baseline in each metric
/// (`[precision, recall, avg_de]`, non-finite resamples dropped), from one
/// cell's frames in each seed.
fn differences(strata: &[Stratum], bootstrap: &Bootstrap, rng: &mut Rng) -> [Vec<f64>; 3] {
    let mut out: [Vec<f64>; 3] = Default::default();
    let strata: Vec<&Stratum> = strata.iter().filter(|s| s.frames > 0).collect();
    if strata.is_empty() {
        return out;
    }
    let block = bootstrap.block_frames.max(1);
    let n = strata.len();
    for _ in 0..bootstrap.resamples {
        let sums: Vec<Sums> = (0..n)
            .map(|i| {
                let s = if bootstrap.over_seeds && n > 1 {
                    strata[rng.below(n)]
                } else {
                    strata[i]
                };
                s.resample(block, rng)
            })
            .collect();
        for (k, metric) in Metric::ALL.into_iter().enumerate() {
            let mean = |m: usize| {
                sums.iter().map(|s| s.metric(metric, m)).sum::<f64>() / sums.len() as f64
            };
            let d = mean(1) - mean(0);
            if d.is_finite() {
                out[k].push(d);
            }
        }
    }
    out
}

/// Reads an interval (and whether every resample was zero) as a verdict.
pub(crate) fn verdict(metric: Metric, low: f64, high: f64, all_zero: bool) -> Verdict {
    let (good, bad) = if metric.higher_is_better() {
        (low > 0.0, high < 0.0)
    } else {
        (high < 0.0, low > 0.0)
    };
    if all_zero {
        Verdict::Same
    } else if good {
        Verdict::Better
    } else if bad {
        Verdict::Worse
    } else {
        Verdict::WithinNoise
    }
}

/// Delay-aware against the baseline in every cell: `seeds[s]` holds seed
/// `s`'s cells, the same cells in the same order in every seed; the
/// compared values are the mean over seeds (the table's).
///
/// # Panics
/// If the seeds hold different cells, or a cell's methods scored different
/// numbers of frames.
#[must_use]
pub fn compare_methods(seeds: &[Vec<DelayCell>], bootstrap: &Bootstrap) -> Vec<Comparison> {
    let Some(first) = seeds.first() else {
        return Vec::new();
    };
    let mut out = Vec::new();
    for (i, cell) in first.iter().enumerate() {
        let base = &cell.rows[0];
        let cells: Vec<&DelayCell> = seeds.iter().map(|s| &s[i]).collect();
        assert!(
            cells.iter().all(|c| c.rows[0].scenario == base.scenario
                && c.rows[0].delay_ms.to_bits() == base.delay_ms.to_bits()),
            "seeds hold different cells"
        );
        let strata: Vec<Stratum> = cells
            .iter()
            .map(|c| Stratum::new(&c.frames[0], &c.frames[1]))
            .collect();
        let mut rng = Rng::derive(
            bootstrap.seed,
            &[23, name_key(&base.scenario), base.delay_ms.to_bits()],
        );
        let diffs = differences(&strata, bootstrap, &mut rng);
        for (metric, mut d) in Metric::ALL.into_iter().zip(diffs) {
            let mean = |m: usize| {
                cells.iter().map(|c| metric.of(&c.rows[m])).sum::<f64>() / cells.len() as f64
            };
            let (b, a) = (mean(0), mean(1));
            let all_zero = !d.is_empty() && d.iter().all(|&x| x == 0.0) && a.total_cmp(&b).is_eq();
            d.sort_by(f64::total_cmp);
            let tail = (1.0 - CONFIDENCE) / 2.0;
            let (low, high) = (quantile(&d, tail), quantile(&d, 1.0 - tail));
            out.push(Comparison {
                scenario: base.scenario.clone(),
                delay_ms: base.delay_ms,
                metric,
                baseline: b,
                delay_aware: a,
                difference: a - b,
                ci_low: low,
                ci_high: high,
                verdict: verdict(metric, low, high, all_zero),
            });
        }
    }
    out
}

/// The comparisons as a table: one line per (scenario, delay), each metric
/// as `difference [low, high] verdict`.
#[must_use]
pub fn render_comparisons(comparisons: &[Comparison], bootstrap: &Bootstrap) -> String {
    use std::fmt::Write as _;
    let mut s = format!(
        "delay-aware - baseline, {:.0} % interval (paired circular block bootstrap over frames: \
         {}{}-frame blocks within each seed, {} resamples)\n",
        CONFIDENCE * 100.0,
        if bootstrap.over_seeds {
            "the seeds resampled, then "
        } else {
            ""
        },
        bootstrap.block_frames,
        bootstrap.resamples
    );
    let _ = write!(s, "{:<18} {:>8}", "scenario", "delay ms");
    for m in Metric::ALL {
        let _ = write!(s, "  {:<40}", m.name());
    }
    s.truncate(s.trim_end().len());
    s.push('\n');
    for cell in comparisons.chunks(Metric::ALL.len()) {
        let c0 = &cell[0];
        let _ = write!(s, "{:<18} {:>8}", c0.scenario, c0.delay_ms);
        for c in cell {
            let _ = write!(
                s,
                "  {:<40}",
                format!(
                    "{:+.4} [{:+.4}, {:+.4}] {}",
                    c.difference,
                    c.ci_low,
                    c.ci_high,
                    c.verdict.name()
                )
            );
        }
        s.truncate(s.trim_end().len());
        s.push('\n');
    }
    s
}

#[cfg(test)]
#[allow(clippy::float_cmp)] // sums of small counts, exact
mod tests {
    use super::*;
    use crate::eval_delay::DelayRow;

    /// A cell from per-frame scores of both methods; the rows hold the
    /// pooled metrics of those frames (what `delay_cells` computes).
    fn cell(scenario: &str, frames: [Vec<FrameScore>; 2]) -> DelayCell {
        let rows = [0, 1].map(|m| {
            let f = &frames[m];
            let sum = |g: fn(&FrameScore) -> f64| f.iter().map(g).sum::<f64>();
            let det = sum(|s| f64::from(s.detections));
            DelayRow {
                scenario: scenario.into(),
                delay_ms: 150.0,
                sd_ms: 8.0,
                method: ["baseline", "delay-aware"][m].into(),
                precision: det / sum(|s| f64::from(s.predictions)),
                recall: det / sum(|s| f64::from(s.objects)),
                avg_de_m: sum(|s| s.distance_m) / det,
                mota: 0.0,
                idf1: 0.0,
                switches: 0,
            }
        });
        DelayCell { rows, frames }
    }

    /// `frames` frames of 5 objects; each method finds each object with its
    /// probability and places it `error_m` off; with `run_frames` > 1 a
    /// method's outcome is drawn once per run of that many frames (frames
    /// that are not independent, as Table III's are not).
    fn synthetic(
        rng: &mut Rng,
        frames: usize,
        p_found: [f64; 2],
        error_m: [f64; 2],
        run_frames: usize,
    ) -> [Vec<FrameScore>; 2] {
        let mut out: [Vec<FrameScore>; 2] = Default::default();
        let mut current = [FrameScore::default(); 2];
        for k in 0..frames {
            if k % run_frames == 0 {
                for m in 0..2 {
                    let found = (0..5).filter(|_| rng.chance(p_found[m])).count() as u32;
                    let fp = u32::from(rng.chance(0.1));
                    current[m] = FrameScore {
                        objects: 5,
                        predictions: found + fp,
                        detections: found,
                        distance_m: (0..found).map(|_| rng.range(0.0, 2.0 * error_m[m])).sum(),
                    };
                }
            }
            for m in 0..2 {
                out[m].push(current[m]);
            }
        }
        out
    }

    #[test]
    fn the_same_scores_in_both_methods_read_same_with_a_zero_interval() {
        let mut rng = Rng::new(1);
        let [a, _] = synthetic(&mut rng, 100, [0.9, 0.9], [0.1, 0.1], 1);
        let seeds = vec![vec![cell("x", [a.clone(), a])]];
        let c = compare_methods(&seeds, &Bootstrap::default());
        assert_eq!(c.len(), 3);
        for c in &c {
            assert_eq!(
                (c.difference, c.ci_low, c.ci_high),
                (0.0, 0.0, 0.0),
                "{c:?}"
            );
            assert_eq!(c.verdict, Verdict::Same, "{c:?}");
        }
    }

    #[test]
    fn a_clear_gain_reads_better_and_a_clear_loss_worse_with_the_interval_around_it() {
        let mut rng = Rng::new(2);
        // delay-aware finds more, and places them closer
        let seeds: Vec<Vec<DelayCell>> = (0..4)
            .map(|_| {
                vec![cell(
                    "x",
                    synthetic(&mut rng, 300, [0.8, 0.95], [0.2, 0.05], 1),
                )]
            })
            .collect();
        let c = compare_methods(&seeds, &Bootstrap::default());
        let [p, r, de] = [&c[0], &c[1], &c[2]];
        assert_eq!(
            (p.metric, r.metric, de.metric),
            (Metric::Precision, Metric::Recall, Metric::AvgDeM)
        );
        assert_eq!(r.verdict, Verdict::Better, "{r:?}");
        assert_eq!(de.verdict, Verdict::Better, "{de:?}");
        for c in &c {
            assert!(
                c.ci_low <= c.difference && c.difference <= c.ci_high,
                "{c:?}"
            );
            let mean = |m: usize| {
                seeds
                    .iter()
                    .map(|s| c.metric.of(&s[0].rows[m]))
                    .sum::<f64>()
                    / 4.0
            };
            assert!(
                (c.baseline - mean(0)).abs() < 1e-15 && (c.delay_aware - mean(1)).abs() < 1e-15
            );
        }
        assert!((r.difference - 0.15).abs() < 0.03, "{r:?}");
        // the other way round it is worse
        let swapped: Vec<Vec<DelayCell>> = seeds
            .iter()
            .map(|s| {
                let [a, b] = s[0].frames.clone();
                vec![cell("x", [b, a])]
            })
            .collect();
        let c = compare_methods(&swapped, &Bootstrap::default());
        assert_eq!(
            (c[1].verdict, c[2].verdict),
            (Verdict::Worse, Verdict::Worse)
        );
    }

    #[test]
    fn one_missed_object_in_thousands_is_within_noise() {
        // Table III's remaining gaps: one object-frame of ~6000
        let mut rng = Rng::new(3);
        let seeds: Vec<Vec<DelayCell>> = (0..4)
            .map(|s| {
                let [a, _] = synthetic(&mut rng, 300, [0.98, 0.98], [0.05, 0.05], 1);
                let mut b = a.clone();
                if s == 2 {
                    b[17].detections -= 1;
                    b[17].predictions -= 1;
                    b[17].distance_m *= 0.8;
                }
                vec![cell("x", [a, b])]
            })
            .collect();
        let c = compare_methods(&seeds, &Bootstrap::default());
        let r = &c[1];
        assert!(r.difference < 0.0, "{r:?}");
        assert_eq!(r.verdict, Verdict::WithinNoise, "{r:?}");
    }

    /// How the synthetic evaluations of a coverage check are drawn and
    /// judged.
    struct Trial {
        seeds: usize,
        /// Frames of one outcome (1: independent frames).
        run_frames: usize,
        /// Each seed's true recall gain is drawn uniformly within this of
        /// the population's (0: every scene alike).
        seed_spread: f64,
        bootstrap: Bootstrap,
    }

    /// How often the interval holds the true recall difference (the
    /// population's, 0.03), over `trials` synthetic evaluations of
    /// `seeds` x 300 frames.
    fn coverage(t: &Trial, trials: u64) -> f64 {
        let base = 0.90;
        let truth = 0.03;
        let held = (0..trials)
            .filter(|&k| {
                let mut rng = Rng::derive(77, &[k, t.run_frames as u64, t.seeds as u64]);
                let seeds: Vec<Vec<DelayCell>> = (0..t.seeds)
                    .map(|_| {
                        let gain = truth + rng.range(-t.seed_spread, t.seed_spread);
                        let frames =
                            synthetic(&mut rng, 300, [base, base + gain], [0.1, 0.1], t.run_frames);
                        vec![cell("x", frames)]
                    })
                    .collect();
                let r = &compare_methods(&seeds, &t.bootstrap)[1];
                r.ci_low <= truth && truth <= r.ci_high
            })
            .count();
        held as f64 / trials as f64
    }

    fn frames_only(block_frames: usize) -> Bootstrap {
        Bootstrap {
            block_frames,
            resamples: 400,
            seed: 9,
            over_seeds: false,
        }
    }

    #[test]
    fn the_interval_covers_the_true_difference_about_95_percent_of_the_time() {
        let trial = |run_frames, block_frames| Trial {
            seeds: 4,
            run_frames,
            seed_spread: 0.0,
            bootstrap: frames_only(block_frames),
        };
        // independent frames: single-frame blocks are right
        let iid = coverage(&trial(1, 1), 300);
        assert!((0.90..=0.99).contains(&iid), "{iid}");
        // runs of 10 dependent frames: single frames under-cover badly
        // (0.45 here), 30-frame blocks do not (0.91; 0.96 independent)
        let runs_single = coverage(&trial(10, 1), 300);
        let runs_blocks = coverage(&trial(10, DEFAULT_BLOCK_FRAMES), 300);
        assert!(runs_single < 0.6, "{runs_single}");
        assert!(runs_blocks > 0.88, "{runs_blocks}");
    }

    #[test]
    fn with_scenes_that_differ_only_resampling_the_seeds_covers_the_population() {
        // 16 scenes whose own gains spread +-0.04 around 0.03: blocks within
        // the seeds alone measure only frame noise and miss the population's
        // gain often (0.55 here); resampling the seeds too covers it (0.96)
        let trial = |over_seeds| Trial {
            seeds: 16,
            run_frames: 1,
            seed_spread: 0.04,
            bootstrap: Bootstrap {
                over_seeds,
                ..frames_only(1)
            },
        };
        let within = coverage(&trial(false), 200);
        let over = coverage(&trial(true), 200);
        assert!(within < 0.8, "{within}");
        assert!(over > 0.88, "{over}");
        // with alike scenes the two-stage interval still covers (0.99: it
        // counts frame noise twice, once in each seed's mean, and errs wide)
        let alike = Trial {
            seed_spread: 0.0,
            ..trial(true)
        };
        let alike = coverage(&alike, 200);
        assert!(alike > 0.9, "{alike}");
    }

    #[test]
    fn resampling_one_seed_over_seeds_changes_nothing() {
        let mut rng = Rng::new(5);
        let seeds = vec![vec![cell(
            "x",
            synthetic(&mut rng, 300, [0.9, 0.93], [0.1, 0.1], 1),
        )]];
        let frames = compare_methods(&seeds, &Bootstrap::default());
        let over = compare_methods(
            &seeds,
            &Bootstrap {
                over_seeds: true,
                ..Bootstrap::default()
            },
        );
        assert_eq!(frames, over);
    }

    #[test]
    fn quantiles_interpolate_as_numpy_does() {
        // numpy.quantile([1, 2, 4, 8], [0, 0.025, 0.5, 0.975, 1])
        let v = [1.0, 2.0, 4.0, 8.0];
        let want = [1.0, 1.075, 3.0, 7.7, 8.0];
        for (q, w) in [0.0, 0.025, 0.5, 0.975, 1.0].into_iter().zip(want) {
            assert!(
                (quantile(&v, q) - w).abs() < 1e-12,
                "{q}: {}",
                quantile(&v, q)
            );
        }
        assert!(quantile(&[], 0.5).is_nan());
        assert_eq!(quantile(&[3.0], 0.975), 3.0);
    }

    #[test]
    fn a_circular_block_wraps_and_a_resample_keeps_the_frame_count() {
        let a: Vec<FrameScore> = (0..7)
            .map(|k| FrameScore {
                objects: 1,
                predictions: k,
                detections: 0,
                distance_m: 0.0,
            })
            .collect();
        let s = Stratum::new(&a, &a);
        // frames 5, 6, 0, 1
        let span = s.span(5, 4);
        assert_eq!((span.objects, span.predictions[0]), (4.0, 12.0));
        let mut rng = Rng::new(4);
        for block in [1, 3, 7, 50] {
            assert_eq!(s.resample(block, &mut rng).objects, 7.0, "{block}");
        }
    }
}
