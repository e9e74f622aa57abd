//! The soft trigger: frames are captured at k·period of the node clock, so
//! every node with a synchronised clock samples the same instants, and each
//! list carries that capture instant.

use std::time::{Duration, SystemTime, UNIX_EPOCH};

/// The node clock: nanoseconds since the Unix epoch.
#[must_use]
pub fn node_now_ns() -> i64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| i64::try_from(d.as_nanos()).unwrap_or(i64::MAX))
}

/// Trigger instants k·`period_ns` (k counts from the Unix epoch, so it is
/// also a frame number that every node agrees on).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SoftTrigger {
    period_ns: i64,
}

impl SoftTrigger {
    /// # Panics
    /// If `period_ns` is not positive (the configuration checks the rate).
    #[must_use]
    pub fn new(period_ns: i64) -> Self {
        assert!(period_ns > 0, "trigger period must be positive");
        Self { period_ns }
    }

    #[must_use]
    pub fn period_ns(&self) -> i64 {
        self.period_ns
    }

    /// The first trigger strictly after `now_ns`: (k, k·period).
    #[must_use]
    pub fn next_after(&self, now_ns: i64) -> (u64, i64) {
        let k = now_ns.div_euclid(self.period_ns) + 1;
        (k.max(0) as u64, k * self.period_ns)
    }

    /// The instant of trigger `k`.
    #[must_use]
    pub fn instant_ns(&self, k: u64) -> i64 {
        (k as i64).saturating_mul(self.period_ns)
    }

    /// Sleeps the thread until trigger `k` on the node clock and returns
    /// how late it woke (ns, ≥ 0); `None` if the node clock was set back
    /// meanwhile (NTP stepping it, an operator): trigger `k` is then more
    /// than a period away, maybe hours, and the caller takes the next
    /// trigger after the clock's new time instead of waiting for the clock
    /// to come back to `k`.
    pub fn sleep_until(&self, k: u64) -> Option<i64> {
        self.sleep_until_on(k, node_now_ns)
    }

    /// Of the triggers strictly between `prev` and `k`, those the capture
    /// thread missed (it ran late), given `elapsed_ns` between waking for
    /// `prev` and for `k` on a clock no one sets; and the node clock's step
    /// forward (ns, 0 if none) that put the others there, which are no
    /// frames missed (an hour's step is not 36 000 of them).
    #[must_use]
    pub fn missed_between(&self, prev: u64, k: u64, elapsed_ns: i64) -> (u64, i64) {
        let by_clock = k.saturating_sub(prev).saturating_sub(1);
        // both wakes lie within a sleep's overshoot after their triggers
        let periods = (elapsed_ns.max(0) + self.period_ns / 2) / self.period_ns;
        let by_time = (periods.max(1) - 1) as u64;
        if by_clock > by_time + 1 {
            let step = (by_clock - by_time) as i64;
            (by_time, step.saturating_mul(self.period_ns))
        } else {
            (by_clock, 0)
        }
    }

    /// [`Self::sleep_until`] on `clock`.
    fn sleep_until_on(&self, k: u64, clock: impl Fn() -> i64) -> Option<i64> {
        let at = self.instant_ns(k);
        loop {
            let now = clock();
            if now >= at {
                return Some(now - at);
            }
            if at - now > self.period_ns {
                return None;
            }
            std::thread::sleep(Duration::from_nanos((at - now) as u64));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn triggers_are_multiples_of_the_period() {
        let t = SoftTrigger::new(100_000_000);
        assert_eq!(t.next_after(1_000_000_000), (11, 1_100_000_000));
        assert_eq!(t.next_after(1_050_000_000), (11, 1_100_000_000));
        assert_eq!(t.next_after(1_099_999_999), (11, 1_100_000_000));
        assert_eq!(t.instant_ns(11), 1_100_000_000);
        // two nodes starting at different moments meet on the same instants
        let (ka, _) = t.next_after(5_012_345_678);
        let (kb, _) = t.next_after(5_087_654_321);
        assert_eq!(t.instant_ns(ka), t.instant_ns(kb));
    }

    #[test]
    fn sleeping_wakes_at_or_after_the_instant() {
        let t = SoftTrigger::new(20_000_000);
        let (k, at) = t.next_after(node_now_ns());
        let late = t.sleep_until(k).unwrap();
        assert!(late >= 0 && node_now_ns() >= at);
    }

    #[test]
    fn a_step_forward_is_no_missed_frames() {
        let t = SoftTrigger::new(100_000_000);
        // on time, or a sleep's overshoot late
        assert_eq!(t.missed_between(10, 11, 100_000_000), (0, 0));
        assert_eq!(t.missed_between(10, 11, 100_300_000), (0, 0));
        // a frame that took 2.5 periods: the two triggers it ran over
        assert_eq!(t.missed_between(10, 13, 300_000_000), (2, 0));
        // the node clock set an hour forward between two frames on time
        assert_eq!(
            t.missed_between(10, 36_011, 100_000_000),
            (0, 36_000 * 100_000_000)
        );
        // and while a frame ran over a period
        assert_eq!(
            t.missed_between(10, 36_012, 200_000_000),
            (1, 36_000 * 100_000_000)
        );
        // a set back misses nothing
        assert_eq!(t.missed_between(36_011, 12, 100_000_000), (0, 0));
    }

    /// A clock that reads `first_ns`, then `then_ns` ever after.
    fn clock_reading(first_ns: i64, then_ns: i64) -> impl Fn() -> i64 {
        let read = std::cell::Cell::new(false);
        move || {
            if read.replace(true) {
                then_ns
            } else {
                first_ns
            }
        }
    }

    #[test]
    fn a_clock_set_back_while_waiting_ends_the_wait() {
        let t = SoftTrigger::new(100_000_000);
        let (k, at) = t.next_after(5_000_000_000);
        // 1 ms before the trigger, then the clock is set back an hour: the
        // wait ends at once instead of lasting the hour
        let set_back = clock_reading(at - 1_000_000, at - 3_600_000_000_000);
        assert_eq!(t.sleep_until_on(k, set_back), None);
        // a clock that reaches the trigger: how late it woke
        let on_time = clock_reading(at - 1_000_000, at + 2_000);
        assert_eq!(t.sleep_until_on(k, on_time), Some(2_000));
    }
}
