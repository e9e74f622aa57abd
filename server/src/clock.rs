//! Per-node clock offset (NTP-style, min-delay filtered) and delay
//! statistics.

use std::collections::VecDeque;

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
#[derive(Debug, Clone, Default)]
pub struct ClockSync {
    samples: VecDeque<ClockSample>,
    pub probes: u64,
    /// Probes answered, waiting for the node's receive instant:
    /// (probe id, t0, t1, t2).
    pending: VecDeque<(u64, i64, i64, i64)>,
}

impl ClockSync {
    /// Samples the estimate is chosen from.
    pub const WINDOW: usize = 32;

    /// Records that probe `id` (sent at node time `t0`) arrived at `t1` and
    /// was answered at `t2`; completes the previous probe with its node
    /// receive instant `prev_t3` (0 = none).
    pub fn on_probe(&mut self, id: u64, t0: i64, t1: i64, t2: i64, prev_t3: i64) {
        if prev_t3 > 0
            && id > 0
            && let Some(pos) = self.pending.iter().position(|p| p.0 == id - 1)
        {
            let (_, p0, p1, p2) = self.pending[pos];
            if let Some(s) = ClockSample::from_instants(p0, p1, p2, prev_t3, t1) {
                self.add(s);
            }
        }
        self.pending.push_back((id, t0, t1, t2));
        while self.pending.len() > 4 {
            self.pending.pop_front();
        }
    }

    /// Adds a completed sample.
    pub fn add(&mut self, s: ClockSample) {
        self.probes += 1;
        self.samples.push_back(s);
        while self.samples.len() > Self::WINDOW {
            self.samples.pop_front();
        }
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
