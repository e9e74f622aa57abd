//! What the server knows about each configured node: its session, clock,
//! delays, sequence numbers and counters.

use std::collections::BTreeMap;

use corridor_proto::v1;

use crate::clock::{ClockSync, DelayStats};
use crate::config::NodeEntry;

/// A gap in the sequence numbers not filled within this long is given up
/// (counted in `gaps`, and the acknowledgement moves past it).
pub const GAP_TIMEOUT_NS: i64 = 1_000_000_000;

/// What a sequence number turned out to be.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SeqVerdict {
    /// Never seen; `out_of_order` when a higher one came first.
    New { out_of_order: bool },
    /// Seen before (a resend): dropped.
    Duplicate,
}

/// Sequence bookkeeping of one node, across its streams.
#[derive(Debug, Clone, Default)]
pub struct SequenceTracker {
    /// Every sequence up to this one is settled.
    pub contiguous: u64,
    /// Received above `contiguous`: sequence → arrival,
    /// [`crate::monotonic_ns`].
    pending: BTreeMap<u64, i64>,
    max_seen: u64,
    started: bool,
    pub gaps: u64,
}

impl SequenceTracker {
    /// Resumes from a stored acknowledgement.
    #[must_use]
    pub fn resume(contiguous: u64) -> Self {
        Self {
            contiguous,
            max_seen: contiguous,
            started: contiguous > 0,
            ..Self::default()
        }
    }

    /// Records `seq` (≥ 1) arriving at `now_ns`.
    pub fn observe(&mut self, seq: u64, now_ns: i64) -> SeqVerdict {
        if !self.started {
            // A node may start anywhere.
            self.started = true;
            self.contiguous = seq - 1;
            self.max_seen = seq - 1;
        }
        if seq <= self.contiguous || self.pending.contains_key(&seq) {
            return SeqVerdict::Duplicate;
        }
        let out_of_order = seq < self.max_seen;
        self.max_seen = self.max_seen.max(seq);
        self.pending.insert(seq, now_ns);
        self.advance(now_ns);
        SeqVerdict::New { out_of_order }
    }

    /// Whether lists above a gap wait to be settled (acks should go on until
    /// the gap is given up).
    #[must_use]
    pub fn has_pending(&self) -> bool {
        !self.pending.is_empty()
    }

    /// Moves `contiguous` over what is settled, giving up gaps older than
    /// [`GAP_TIMEOUT_NS`]. `now_ns`, as every instant given here, is
    /// [`crate::monotonic_ns`]: the server's wall clock set back or forward
    /// neither holds a gap for as long as the step nor gives it up at once.
    pub fn advance(&mut self, now_ns: i64) {
        while let Some((&first, &arrived)) = self.pending.first_key_value() {
            if first == self.contiguous + 1 {
                self.contiguous = first;
            } else if now_ns - arrived > GAP_TIMEOUT_NS {
                self.gaps += first - self.contiguous - 1;
                self.contiguous = first;
            } else {
                break;
            }
            self.pending.pop_first();
        }
    }
}

/// A node's live session.
#[derive(Debug, Clone)]
pub struct Session {
    pub id: String,
    pub since_unix_ns: i64,
    pub peer: String,
    pub software_version: String,
    /// Tells the stream that a newer one replaced it.
    pub supersede: tokio::sync::watch::Sender<bool>,
}

/// Mutable state of one node.
#[derive(Debug, Default)]
pub struct NodeRuntime {
    pub description: Option<v1::NodeDescription>,
    pub session: Option<Session>,
    pub ever_connected: bool,
    pub last_seen_unix_ns: i64,
    /// The newest capture instant of a list accepted, server clock as it
    /// read when the list came: [`Self::last_capture_now`] gives it on the
    /// clock as it reads now.
    pub last_capture_unix_ns: i64,
    /// The server clock's steps, summed, when `last_capture_unix_ns` was set
    /// ([`crate::clock::ServerClockSteps::total_ns`]).
    pub last_capture_steps_ns: i64,
    pub clock: ClockSync,
    pub clock_updated_unix_ns: i64,
    /// Capture to arrival, clock-corrected.
    pub delay: DelayStats,
    /// The part of it the node spent on perception, as the lists report it.
    pub processing: DelayStats,
    pub counters: v1::IngestCounters,
    pub sequence: SequenceTracker,
}

impl NodeRuntime {
    /// The newest capture instant on the server clock that the steps
    /// summing to `steps_ns` have set: an instant from before the clock was
    /// set back an hour is an hour earlier now (the fuser's lists are moved
    /// alike), not an hour ahead of every list to come.
    #[must_use]
    pub fn last_capture_now(&self, steps_ns: i64) -> i64 {
        self.last_capture_unix_ns
            .saturating_add(steps_ns.wrapping_sub(self.last_capture_steps_ns))
    }

    /// Records a list captured at `capture_ns`, server clock after the
    /// steps summing to `steps_ns`.
    pub fn captured(&mut self, capture_ns: i64, steps_ns: i64) {
        self.last_capture_unix_ns = self.last_capture_now(steps_ns).max(capture_ns);
        self.last_capture_steps_ns = steps_ns;
    }
}

/// One configured node.
#[derive(Debug)]
pub struct NodeSlot {
    pub entry: NodeEntry,
    pub level_name: String,
    pub state: std::sync::Mutex<NodeRuntime>,
}

impl NodeSlot {
    /// Locks the runtime state (a poisoned lock is recovered: the state is
    /// plain counters).
    pub fn lock(&self) -> std::sync::MutexGuard<'_, NodeRuntime> {
        self.state
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// The node's status as the Fleet service reports it.
    #[must_use]
    pub fn status(&self, now_ns: i64, stale_after_ns: i64, steps_ns: i64) -> v1::NodeStatus {
        let rt = self.lock();
        let state = match (&rt.session, rt.ever_connected) {
            (_, false) => v1::NodeState::NeverSeen,
            (None, true) => v1::NodeState::Disconnected,
            (Some(_), true) if now_ns - rt.last_capture_now(steps_ns) > stale_after_ns => {
                v1::NodeState::Stale
            }
            (Some(_), true) => v1::NodeState::Connected,
        };
        let best = rt.clock.best();
        let pose = self.entry.pose;
        let (s, c) = pose.yaw_rad.sin_cos();
        let ground_to_map = v1::Transform3 {
            row_major: vec![
                c, -s, 0.0, pose.x_m, s, c, 0.0, pose.y_m, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0,
            ],
        };
        let node = rt
            .description
            .clone()
            .unwrap_or_else(|| v1::NodeDescription {
                node_id: self.entry.id.clone(),
                level_name: self.level_name.clone(),
                ground_to_map: Some(ground_to_map),
                description: self.entry.description.clone(),
                ..Default::default()
            });
        v1::NodeStatus {
            node: Some(node),
            state: state as i32,
            last_seen_unix_ns: rt.last_seen_unix_ns,
            connected_since_unix_ns: rt.session.as_ref().map_or(0, |s| s.since_unix_ns),
            delay: Some(rt.delay.to_proto()),
            processing: Some(rt.processing.to_proto()),
            clock_offset: Some(v1::ClockOffset {
                offset_ns: best.map_or(0, |b| b.offset_ns),
                uncertainty_ns: best.map_or(0, |b| b.round_trip_ns / 2),
                min_round_trip_ns: best.map_or(0, |b| b.round_trip_ns),
                probes: rt.clock.probes,
                updated_unix_ns: rt.clock_updated_unix_ns,
                steps: rt.clock.steps,
            }),
            counters: Some(v1::IngestCounters {
                gaps: rt.sequence.gaps,
                ..rt.counters
            }),
            highest_contiguous_sequence: rt.sequence.contiguous,
            software_version: rt
                .session
                .as_ref()
                .map(|s| s.software_version.clone())
                .unwrap_or_default(),
            peer_address: rt
                .session
                .as_ref()
                .map(|s| s.peer.clone())
                .unwrap_or_default(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_last_capture_moves_with_the_server_clock() {
        const HOUR_NS: i64 = 3_600_000_000_000;
        let mut rt = NodeRuntime::default();
        rt.captured(10 * HOUR_NS, 0);
        // the clock set back an hour: that capture was an hour earlier on
        // the clock as it reads now, and a list after the step is newer
        assert_eq!(rt.last_capture_now(-HOUR_NS), 9 * HOUR_NS);
        rt.captured(9 * HOUR_NS + 5, -HOUR_NS);
        assert_eq!(rt.last_capture_now(-HOUR_NS), 9 * HOUR_NS + 5);
        // an older list (out of order) leaves the newest as it is
        rt.captured(9 * HOUR_NS, -HOUR_NS);
        assert_eq!(rt.last_capture_now(-HOUR_NS), 9 * HOUR_NS + 5);
    }

    #[test]
    fn duplicates_gaps_and_reordering() {
        let mut s = SequenceTracker::default();
        assert_eq!(
            s.observe(100, 0),
            SeqVerdict::New {
                out_of_order: false
            }
        );
        assert_eq!(s.contiguous, 100, "a node may start anywhere");
        assert_eq!(s.observe(100, 1), SeqVerdict::Duplicate);
        assert_eq!(
            s.observe(102, 2),
            SeqVerdict::New {
                out_of_order: false
            }
        );
        assert_eq!(s.contiguous, 100, "101 is missing");
        assert_eq!(s.observe(101, 3), SeqVerdict::New { out_of_order: true });
        assert_eq!(s.contiguous, 102);
        // 103 never comes: given up after the timeout.
        s.observe(104, 10);
        s.advance(10 + GAP_TIMEOUT_NS);
        assert_eq!(s.contiguous, 102);
        s.advance(11 + GAP_TIMEOUT_NS);
        assert_eq!((s.contiguous, s.gaps), (104, 1));
        assert_eq!(s.observe(103, 12 + GAP_TIMEOUT_NS), SeqVerdict::Duplicate);
        let mut r = SequenceTracker::resume(50);
        assert_eq!(r.observe(50, 0), SeqVerdict::Duplicate);
        assert_eq!(
            r.observe(51, 0),
            SeqVerdict::New {
                out_of_order: false
            }
        );
    }
}
