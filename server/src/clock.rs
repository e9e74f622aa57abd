//! Per-node clock offset (NTP-style, min-delay filtered), delay
//! statistics, and the server's own clock watched for being set.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicI64, AtomicU64, Ordering::Relaxed};
use std::time::Instant;

/// Steps of the server's own wall clock (NTP or an operator setting it),
/// found by the fusion loop ([`ClockWatch`]) and followed by every node's
/// offset estimate ([`ClockSync::follow_server`]): a node's samples from
/// before a step are moved with it, so its offset stays right at once
/// instead of being re-learned from new probes.
#[derive(Debug, Default)]
pub struct ServerClockSteps {
    /// The steps found so far, summed, ns.
    pub total_ns: AtomicI64,
    /// How many.
    pub count: AtomicU64,
}

impl ServerClockSteps {
    /// Adds a step found.
    pub fn record(&self, step_ns: i64) {
        self.total_ns.fetch_add(step_ns, Relaxed);
        self.count.fetch_add(1, Relaxed);
    }

    /// The steps found so far, summed, ns.
    #[must_use]
    pub fn total_ns(&self) -> i64 {
        self.total_ns.load(Relaxed)
    }
}

/// A difference between the wall clock's and the monotonic clock's advance
/// over one fusion cycle taken for a step of the wall clock, ns (NTP slews
/// at most 500 ppm: 50 µs over 100 ms).
pub const SERVER_STEP_MIN_NS: i64 = 5_000_000;

/// A wall-clock reading is paired with a monotonic one only if the two
/// monotonic readings around it are this close, ns (a thread preempted
/// between them would look like a step).
const PAIR_WITHIN_NS: u128 = 1_000_000;

/// Readings [`ClockWatch::read`] takes to find one that pairs.
const PAIR_TRIES: usize = 3;

/// Watches the wall clock against the monotonic clock, one reading a cycle.
#[derive(Debug, Default)]
pub struct ClockWatch {
    last: Option<(i64, Instant)>,
}

impl ClockWatch {
    /// Reads the wall clock with `wall` and returns it with the step found
    /// since the last reading (wall advance − monotonic advance), if it is
    /// more than [`SERVER_STEP_MIN_NS`].
    pub fn read(&mut self, wall: impl Fn() -> i64) -> (i64, Option<i64>) {
        self.read_on(wall, Instant::now)
    }

    /// [`Self::read`] with the monotonic clock read by `mono`. A reading
    /// the thread was preempted in is taken again, up to
    /// [`PAIR_TRIES`] times; if none pairs, the watch forgets its last pair
    /// and finds no step until the next two that do, since a step back
    /// meanwhile is followed by [`corridor_perception::fusion::Fuser::fuse`]
    /// itself, and counting it again later would move fusion twice.
    fn read_on(
        &mut self,
        wall: impl Fn() -> i64,
        mut mono: impl FnMut() -> Instant,
    ) -> (i64, Option<i64>) {
        let mut paired = None;
        let mut now_ns = 0;
        for _ in 0..PAIR_TRIES {
            let before = mono();
            now_ns = wall();
            if mono().duration_since(before).as_nanos() <= PAIR_WITHIN_NS {
                paired = Some(before);
                break;
            }
        }
        let Some(before) = paired else {
            self.last = None;
            return (now_ns, None);
        };
        let step = self.last.and_then(|(last_ns, last)| {
            let mono_ns = i64::try_from(before.duration_since(last).as_nanos()).ok()?;
            let step = now_ns.saturating_sub(last_ns).saturating_sub(mono_ns);
            (step.abs() > SERVER_STEP_MIN_NS).then_some(step)
        });
        self.last = Some((now_ns, before));
        (now_ns, step)
    }
}

/// One completed probe exchange.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ClockSample {
    /// server clock − node clock, ns.
    pub offset_ns: i64,
    pub round_trip_ns: i64,
    /// Server clock when completed.
    pub at_ns: i64,
}

impl ClockSample {
    /// From the four NTP instants: t0 node send, t1 server receive, t2
    /// server send, t3 node receive. `None` when they are inconsistent.
    #[must_use]
    pub fn from_instants(t0: i64, t1: i64, t2: i64, t3: i64, at_ns: i64) -> Option<Self> {
        let round_trip_ns = (t3.checked_sub(t0)?).checked_sub(t2.checked_sub(t1)?)?;
        if round_trip_ns < 0 || t2 < t1 || t3 < t0 {
            return None;
        }
        let offset_ns = ((i128::from(t1) - i128::from(t0) + i128::from(t2) - i128::from(t3)) / 2)
            .try_into()
            .ok()?;
        Some(Self {
            offset_ns,
            round_trip_ns,
            at_ns,
        })
    }
}

/// Offset estimate: the sample with the smallest round trip among the last
/// [`ClockSync::WINDOW`] (its error is at most half that round trip).
///
/// A node's clock can step (NTP setting it at boot, an operator, a reboot
/// onto an unset clock): its samples then disagree with the estimate by more
/// than their round trips and the clocks' drift allow (`consistent`), and
/// the min-delay filter alone would keep the old offset until the last
/// sample from before the step left the window, half a minute at one probe a
/// second, stamping every list by the step meanwhile (or refusing them as
/// out of range). So a sample that disagrees is held back; a second one that
/// disagrees with the estimate as well but agrees with the first confirms a
/// step, and the estimate restarts from the two. One sample that disagrees
/// alone (a probe that straddled the step, or a glitch) is dropped.
#[derive(Debug, Clone, Default)]
pub struct ClockSync {
    samples: VecDeque<ClockSample>,
    pub probes: u64,
    /// Steps of the offset found (the node's clock or the server's was set;
    /// the estimate restarted).
    pub steps: u64,
    /// A sample that disagreed with the estimate, held back until the next.
    suspect: Option<ClockSample>,
    /// Samples held back since the last one used.
    held_in_row: u32,
    /// The server's clock steps its samples have been moved by
    /// ([`ServerClockSteps::total_ns`] when last followed).
    server_steps_ns: i64,
    /// Probes answered, waiting for the node's receive instant:
    /// (probe id, t0, t1, t2).
    pending: VecDeque<(u64, i64, i64, i64)>,
}

/// How fast two clocks may drift apart without a step: Linux slews a clock
/// by at most 500 ppm (`adjtimex`), and crystals drift by far less.
const MAX_DRIFT: f64 = 500e-6;

/// The smallest disagreement taken for a step, ns: below it a step moves a
/// walker by under 0.5 cm and is not worth a restart.
const MIN_STEP_NS: f64 = 2e6;

/// Whether two samples can come from one clock offset (drifting at most
/// [`MAX_DRIFT`]): each puts the offset within half its round trip of its
/// own value.
fn consistent(a: &ClockSample, b: &ClockSample) -> bool {
    let apart_ns = (a.at_ns as f64 - b.at_ns as f64).abs();
    let bound_ns = (a.round_trip_ns as f64 + b.round_trip_ns as f64) / 2.0
        + MAX_DRIFT * apart_ns
        + MIN_STEP_NS;
    (a.offset_ns as f64 - b.offset_ns as f64).abs() <= bound_ns
}

/// After this many samples in a row that disagree with the estimate and
/// with each other (a clock running away rather than stepping once), the
/// estimate restarts from the newest.
const MAX_HELD_IN_ROW: u32 = 4;

/// What [`ClockSync::add`] made of a sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SampleVerdict {
    /// In the window.
    Used,
    /// Disagrees with the estimate: held back until the next sample.
    Held,
    /// Confirmed a step of the node's clock: the estimate restarted, moved by
    /// this much, ns.
    Stepped { by_ns: i64 },
}

impl ClockSync {
    /// Samples the estimate is chosen from.
    pub const WINDOW: usize = 32;

    /// Records that probe `id` (sent at node time `t0`) arrived at `t1` and
    /// was answered at `t2`; completes the previous probe with its node
    /// receive instant `prev_t3` (0 = none): what became of that sample, if
    /// one was completed.
    pub fn on_probe(
        &mut self,
        id: u64,
        t0: i64,
        t1: i64,
        t2: i64,
        prev_t3: i64,
    ) -> Option<SampleVerdict> {
        let mut verdict = None;
        if prev_t3 > 0
            && id > 0
            && let Some(pos) = self.pending.iter().position(|p| p.0 == id - 1)
        {
            let (_, p0, p1, p2) = self.pending[pos];
            if let Some(s) = ClockSample::from_instants(p0, p1, p2, prev_t3, t1) {
                verdict = Some(self.add(s));
            }
        }
        self.pending.push_back((id, t0, t1, t2));
        while self.pending.len() > 4 {
            self.pending.pop_front();
        }
        verdict
    }

    /// Moves the samples by the server's clock steps since the last call
    /// (`total_ns` as [`ServerClockSteps::total_ns`]): server − node changed
    /// by as much, and the node's clock did not. A sample taken after a step
    /// but moved with it (the step is found up to a fusion cycle late)
    /// disagrees with the rest and is held back, then dropped.
    pub fn follow_server(&mut self, total_ns: i64) {
        let by = total_ns.wrapping_sub(self.server_steps_ns);
        if by == 0 {
            return;
        }
        self.server_steps_ns = total_ns;
        let shift = |s: &mut ClockSample| {
            s.offset_ns = s.offset_ns.saturating_add(by);
            s.at_ns = s.at_ns.saturating_add(by);
        };
        self.samples.iter_mut().for_each(shift);
        self.suspect.iter_mut().for_each(shift);
        for (_, _, t1, t2) in &mut self.pending {
            *t1 = t1.saturating_add(by);
            *t2 = t2.saturating_add(by);
        }
    }

    /// Forgets the probes waiting for their node receive instant: a new
    /// stream numbers its probes afresh, and an old stream's probe completed
    /// with a new stream's instant would be a sample of neither.
    pub fn new_stream(&mut self) {
        self.pending.clear();
    }

    /// Adds a completed sample.
    pub fn add(&mut self, s: ClockSample) -> SampleVerdict {
        self.probes += 1;
        let held = self.suspect.take();
        if let Some(best) = self.best()
            && !consistent(&s, &best)
        {
            self.held_in_row += 1;
            let confirmed = held.filter(|first| consistent(&s, first));
            if confirmed.is_none() && self.held_in_row < MAX_HELD_IN_ROW {
                self.suspect = Some(s);
                return SampleVerdict::Held;
            }
            self.samples.clear();
            self.samples.extend(confirmed);
            self.samples.push_back(s);
            self.steps += 1;
            self.held_in_row = 0;
            let by_ns = self.offset_ns().saturating_sub(best.offset_ns);
            return SampleVerdict::Stepped { by_ns };
        }
        self.held_in_row = 0;
        self.samples.push_back(s);
        while self.samples.len() > Self::WINDOW {
            self.samples.pop_front();
        }
        SampleVerdict::Used
    }

    /// The min-delay sample, if any.
    #[must_use]
    pub fn best(&self) -> Option<ClockSample> {
        self.samples.iter().min_by_key(|s| s.round_trip_ns).copied()
    }

    /// server − node, ns (0 until estimated: nodes are assumed synchronised
    /// until their probes say otherwise).
    #[must_use]
    pub fn offset_ns(&self) -> i64 {
        self.best().map_or(0, |s| s.offset_ns)
    }
}

/// Running delay statistics over the last [`DelayStats::WINDOW`] lists (the contract says 600).
#[derive(Debug, Clone, Default)]
pub struct DelayStats {
    window: VecDeque<f64>,
    pub count: u64,
}

impl DelayStats {
    pub const WINDOW: usize = 600;

    pub fn add(&mut self, delay_s: f64) {
        if !delay_s.is_finite() {
            return;
        }
        self.count += 1;
        self.window.push_back(delay_s);
        while self.window.len() > Self::WINDOW {
            self.window.pop_front();
        }
    }

    /// The contract's message.
    #[must_use]
    pub fn to_proto(&self) -> corridor_proto::v1::DelayStats {
        let n = self.window.len();
        if n == 0 {
            return corridor_proto::v1::DelayStats::default();
        }
        let mean = self.window.iter().sum::<f64>() / n as f64;
        let var = self.window.iter().map(|d| (d - mean).powi(2)).sum::<f64>() / n as f64;
        let mut sorted: Vec<f64> = self.window.iter().copied().collect();
        sorted.sort_by(f64::total_cmp);
        let q = |p: f64| sorted[((n - 1) as f64 * p).round() as usize];
        corridor_proto::v1::DelayStats {
            count: self.count,
            mean_s: mean,
            sd_s: var.sqrt(),
            p50_s: q(0.5),
            p99_s: q(0.99),
            max_s: sorted[n - 1],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn min_delay_filtering_finds_the_offset_despite_asymmetric_queues() {
        // Node clock = server clock - 5 s. Each probe has 1 ms base delay
        // each way plus a queueing delay on the uplink only.
        let offset = 5_000_000_000_i64;
        let mut c = ClockSync::default();
        let mut prev_t3 = 0;
        for (id, queue_ns) in [30_000_000, 4_000_000, 50_000_000, 0, 12_000_000]
            .into_iter()
            .enumerate()
        {
            let t_node = 1_000_000_000 + id as i64 * 1_000_000_000;
            let t0 = t_node;
            let t1 = t0 + offset + 1_000_000 + queue_ns;
            let t2 = t1 + 100_000;
            c.on_probe(id as u64, t0, t1, t2, prev_t3);
            prev_t3 = t2 - offset + 1_000_000;
        }
        // the last probe is still pending; the zero-queue one (id 3) won
        assert_eq!(c.probes, 4);
        let best = c.best().unwrap();
        assert_eq!(best.round_trip_ns, 2_000_000);
        assert_eq!(c.offset_ns(), offset);
    }

    /// A sample at `t_s` seconds of offset `offset_ns` whose round trip is
    /// `rtt_ns`.
    fn sample(t_s: i64, offset_ns: i64, rtt_ns: i64) -> ClockSample {
        ClockSample {
            offset_ns,
            round_trip_ns: rtt_ns,
            at_ns: t_s * 1_000_000_000,
        }
    }

    #[test]
    fn a_clock_step_is_followed_at_the_second_probe_after_it() {
        let mut c = ClockSync::default();
        for t in 0..40 {
            let rtt = 200_000 + (t * 7919 % 13) * 10_000;
            assert_eq!(c.add(sample(t, 3_000_000_000, rtt)), SampleVerdict::Used);
        }
        // The node's clock jumps 1.5 s forward: server - node falls by 1.5 s.
        // The new samples' round trips are larger: the min-delay filter
        // alone would keep 3 s for the whole window.
        let after = 1_500_000_000;
        assert_eq!(c.add(sample(40, after, 600_000)), SampleVerdict::Held);
        assert_eq!(c.offset_ns(), 3_000_000_000, "one sample is not a step");
        assert_eq!(
            c.add(sample(41, after + 50_000, 500_000)),
            SampleVerdict::Stepped {
                by_ns: after + 50_000 - 3_000_000_000
            }
        );
        assert_eq!(c.offset_ns(), after + 50_000);
        assert_eq!(c.steps, 1);
        assert_eq!(c.add(sample(42, after, 700_000)), SampleVerdict::Used);
        assert_eq!(c.best().unwrap().round_trip_ns, 500_000);
        assert_eq!(c.probes, 43);
    }

    #[test]
    fn drift_and_slewing_are_not_steps() {
        // 400 ppm, a clock NTP slews near the kernel's fastest rate, with the
        // smallest round trip 31 probes old: 12.4 ms apart, no step.
        let mut c = ClockSync::default();
        for t in 0..200_i64 {
            let rtt = if t % 32 == 0 { 100_000 } else { 900_000 };
            let offset = 1_000_000_000 + t * 400_000;
            assert_eq!(c.add(sample(t, offset, rtt)), SampleVerdict::Used, "t {t}");
        }
        assert_eq!(c.steps, 0);
        // ... and the estimate is the newest smallest round trip's
        assert_eq!(c.offset_ns(), 1_000_000_000 + 192 * 400_000);
    }

    #[test]
    fn one_sample_that_disagrees_alone_is_dropped() {
        let mut c = ClockSync::default();
        for t in 0..10 {
            c.add(sample(t, 5_000_000, 300_000));
        }
        // 80 ms off with the smallest round trip yet (a probe that
        // straddled a glitch): held, then dropped by the next good one
        assert_eq!(c.add(sample(10, 85_000_000, 50_000)), SampleVerdict::Held);
        assert_eq!(c.add(sample(11, 5_000_000, 300_000)), SampleVerdict::Used);
        assert_eq!(c.offset_ns(), 5_000_000);
        assert_eq!(c.best().unwrap().round_trip_ns, 300_000);
        // two that disagree with the estimate and with each other: no step
        assert_eq!(c.add(sample(12, 85_000_000, 50_000)), SampleVerdict::Held);
        assert_eq!(c.add(sample(13, -60_000_000, 50_000)), SampleVerdict::Held);
        assert_eq!(c.add(sample(14, 5_000_000, 300_000)), SampleVerdict::Used);
        assert_eq!((c.offset_ns(), c.steps), (5_000_000, 0));
    }

    #[test]
    fn a_clock_that_runs_away_restarts_the_estimate_from_the_newest() {
        // 5 % fast: each probe 50 ms further, never two that agree
        let mut c = ClockSync::default();
        c.add(sample(0, 0, 100_000));
        for t in 1..MAX_HELD_IN_ROW as i64 {
            assert_eq!(
                c.add(sample(t, -t * 50_000_000, 100_000)),
                SampleVerdict::Held
            );
        }
        let t = i64::from(MAX_HELD_IN_ROW);
        assert_eq!(
            c.add(sample(t, -t * 50_000_000, 100_000)),
            SampleVerdict::Stepped {
                by_ns: -t * 50_000_000
            }
        );
        assert_eq!((c.offset_ns(), c.steps), (-t * 50_000_000, 1));
    }

    #[test]
    fn a_new_stream_completes_its_own_probes() {
        let mut c = ClockSync::default();
        // an old stream's three probes, the last two never completed
        c.on_probe(1, 100, 200, 210, 0);
        c.on_probe(2, 1_000, 1_100, 1_110, 300);
        c.on_probe(3, 2_000, 2_100, 2_110, 1_200);
        assert_eq!(c.probes, 2);
        // the node reconnects 10 s later and numbers its probes from 1 again
        c.new_stream();
        let t = 10_000_000_000;
        c.on_probe(1, t, t + 100, t + 110, 0);
        c.on_probe(2, t + 1_000, t + 1_100, t + 1_110, t + 200);
        assert_eq!(c.probes, 3);
        // the sample is the new probe 1's: a 190 ns round trip, not 10 s
        let newest = *c.samples.back().unwrap();
        assert_eq!((newest.round_trip_ns, newest.offset_ns), (190, 5));
    }

    #[test]
    fn a_wall_clock_set_is_found_against_the_monotonic_one() {
        let mut w = ClockWatch::default();
        let wall = crate::now_unix_ns;
        assert_eq!(w.read(wall).1, None, "nothing to compare the first with");
        std::thread::sleep(std::time::Duration::from_millis(20));
        assert_eq!(w.read(wall).1, None, "a clock that runs is not set");
        for set_ns in [2_000_000_000_i64, -3_600_000_000_000] {
            let set = || crate::now_unix_ns() + set_ns;
            let (now_ns, step) = w.read(set);
            let step = step.expect("a step");
            assert!((step - set_ns).abs() < 1_000_000, "{step} for {set_ns}");
            assert!((now_ns - crate::now_unix_ns() - set_ns).abs() < 1_000_000);
            // the clock runs on from there
            assert_eq!(w.read(set).1, None);
            // and back to the machine's for the next
            w.read(wall);
        }
    }

    #[test]
    fn a_reading_that_does_not_pair_is_taken_again_or_forgotten() {
        let t0 = Instant::now();
        let ms = |k: u64| t0 + std::time::Duration::from_millis(k);
        // monotonic reads in order; each pair of them brackets one wall read
        let monotonic = |reads: Vec<Instant>| {
            let mut reads = reads.into_iter();
            move || reads.next().unwrap()
        };
        let mut w = ClockWatch::default();
        assert_eq!(w.read_on(|| 0, monotonic(vec![ms(0), ms(0)])).1, None);
        // preempted twice, then a pair: the wall's 2 s step is found
        let reads = vec![ms(100), ms(105), ms(106), ms(110), ms(110), ms(110)];
        let (now_ns, step) = w.read_on(|| 2_110_000_000, monotonic(reads));
        assert_eq!((now_ns, step), (2_110_000_000, Some(2_000_000_000)));
        // preempted every time: no step, and the last pair is forgotten
        let reads = vec![ms(200), ms(205), ms(205), ms(210), ms(210), ms(215)];
        assert_eq!(w.read_on(|| 1_000, monotonic(reads)).1, None);
        // so the next pair is compared with nothing, though the wall went
        // back meanwhile (which fusion has followed by itself)
        assert_eq!(
            w.read_on(|| 1_100, monotonic(vec![ms(300), ms(300)])).1,
            None
        );
        assert_eq!(
            w.read_on(|| 101_001_100, monotonic(vec![ms(400), ms(400)]))
                .1,
            None
        );
    }

    #[test]
    fn node_offsets_follow_the_servers_steps_without_a_step_of_their_own() {
        let mut c = ClockSync::default();
        for t in 0..10 {
            c.add(sample(t, 3_000_000_000, 300_000));
        }
        c.follow_server(2_000_000_000);
        assert_eq!(c.offset_ns(), 5_000_000_000);
        // a sample taken after the step, on the server's new time
        let mut next = sample(10, 5_000_000_000, 400_000);
        next.at_ns += 2_000_000_000;
        assert_eq!(c.add(next), SampleVerdict::Used);
        c.follow_server(2_000_000_000); // nothing new
        assert_eq!((c.offset_ns(), c.steps), (5_000_000_000, 0));
        // set back an hour
        c.follow_server(2_000_000_000 - 3_600_000_000_000);
        assert_eq!(c.offset_ns(), 5_000_000_000 - 3_600_000_000_000);
        assert_eq!(c.best().unwrap().round_trip_ns, 300_000);
    }

    #[test]
    fn inconsistent_instants_are_ignored() {
        assert!(ClockSample::from_instants(10, 5, 4, 20, 0).is_none());
        assert!(ClockSample::from_instants(10, 5, 6, 9, 0).is_none());
        assert!(ClockSample::from_instants(i64::MIN, 0, 1, i64::MAX, 0).is_none());
        assert_eq!(ClockSync::default().offset_ns(), 0);
    }

    #[test]
    fn delay_stats_summarise_the_window() {
        let mut d = DelayStats::default();
        for k in 0..100 {
            d.add(0.1 + f64::from(k) * 0.001);
        }
        d.add(f64::NAN);
        let p = d.to_proto();
        assert_eq!(p.count, 100);
        assert!((p.mean_s - 0.1495).abs() < 1e-9);
        assert!((p.p99_s - 0.198).abs() < 1e-9 && (p.max_s - 0.199).abs() < 1e-9);
    }
}
