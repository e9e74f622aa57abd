//! Prometheus metrics: counters the server keeps anyway (per-node ingest
//! counters, delay statistics, clock offsets, storage queue), a histogram of
//! fusion cycle times, and the exposition text `/metrics` serves (format
//! 0.0.4, written by hand: a few lines do not need a crate).

use std::fmt::Write as _;
use std::sync::atomic::{AtomicU64, Ordering::Relaxed};

use crate::Shared;

/// Upper bounds of the fusion-cycle histogram, seconds.
pub const FUSION_BUCKETS_S: [f64; 10] = [
    0.000_1, 0.000_25, 0.000_5, 0.001, 0.002, 0.005, 0.01, 0.025, 0.05, 0.1,
];

/// Fusion cycle times: one writer (the fusion task), any number of readers.
#[derive(Debug, Default)]
pub struct FusionMetrics {
    /// Non-cumulative counts per bucket; the last slot is `+Inf`.
    buckets: [AtomicU64; FUSION_BUCKETS_S.len() + 1],
    sum_ns: AtomicU64,
    count: AtomicU64,
    /// Node objects left out as duplicates in their own list.
    duplicates: AtomicU64,
}

impl FusionMetrics {
    /// Records one cycle.
    pub fn observe(&self, cycle_ns: i64) {
        let s = cycle_ns.max(0) as f64 * 1e-9;
        let slot = FUSION_BUCKETS_S
            .iter()
            .position(|&b| s <= b)
            .unwrap_or(FUSION_BUCKETS_S.len());
        self.buckets[slot].fetch_add(1, Relaxed);
        self.sum_ns.fetch_add(cycle_ns.max(0) as u64, Relaxed);
        self.count.fetch_add(1, Relaxed);
    }

    /// Adds a cycle's node objects left out as duplicates
    /// (`fusion.min_separation_m`).
    pub fn add_duplicates(&self, n: usize) {
        self.duplicates.fetch_add(n as u64, Relaxed);
    }

    /// Cycles recorded.
    #[must_use]
    pub fn count(&self) -> u64 {
        self.count.load(Relaxed)
    }
}

/// Ingest errors sent to nodes, by `ErrorReason` value.
#[derive(Debug, Default)]
pub struct ReasonCounts([AtomicU64; 32]);

impl ReasonCounts {
    pub fn add(&self, reason: i32) {
        let i = usize::try_from(reason).unwrap_or(0).min(self.0.len() - 1);
        self.0[i].fetch_add(1, Relaxed);
    }

    /// `(reason, count)` for every reason counted at least once.
    pub fn counted(&self) -> impl Iterator<Item = (i32, u64)> + '_ {
        self.0
            .iter()
            .enumerate()
            .map(|(i, c)| (i as i32, c.load(Relaxed)))
            .filter(|(_, n)| *n > 0)
    }
}

/// `non_finite`, `stamp_out_of_range`, ...
fn reason_name(reason: i32) -> String {
    corridor_proto::v1::ErrorReason::try_from(reason)
        .map(|r| r.as_str_name())
        .unwrap_or("ERROR_REASON_UNSPECIFIED")
        .trim_start_matches("ERROR_REASON_")
        .to_ascii_lowercase()
}

/// Subscribers now connected (gRPC `Subscribe` and the REST event stream);
/// dropping the guard counts one out.
#[derive(Debug)]
pub struct SubscriberGuard(std::sync::Arc<Shared>);

impl SubscriberGuard {
    #[must_use]
    pub fn new(shared: std::sync::Arc<Shared>) -> Self {
        shared.subscribers.fetch_add(1, Relaxed);
        Self(shared)
    }
}

impl Drop for SubscriberGuard {
    fn drop(&mut self) {
        self.0.subscribers.fetch_sub(1, Relaxed);
    }
}

/// A label value with `\`, `"` and newlines escaped.
fn label(v: &str) -> String {
    v.replace('\\', "\\\\")
        .replace('"', "\\\"")
        .replace('\n', "\\n")
}

fn header(out: &mut String, name: &str, kind: &str, help: &str) {
    let _ = writeln!(out, "# HELP {name} {help}");
    let _ = writeln!(out, "# TYPE {name} {kind}");
}

/// The exposition text of everything the server counts.
#[must_use]
pub fn render(shared: &Shared) -> String {
    let now = crate::now_unix_ns();
    let nodes: Vec<_> = shared
        .nodes
        .iter()
        .enumerate()
        .map(|(i, n)| (label(&n.entry.id), shared.node_status(i, now)))
        .collect();
    let mut out = String::with_capacity(4096);

    header(
        &mut out,
        "corridor_ingest_lists_total",
        "counter",
        "Object lists received from nodes, by outcome.",
    );
    for (id, s) in &nodes {
        let c = s.counters.unwrap_or_default();
        for (result, v) in [
            ("accepted", c.lists_accepted),
            ("rejected", c.lists_rejected),
            ("duplicate", c.duplicates),
            ("too_late", c.too_late),
        ] {
            let _ = writeln!(
                out,
                "corridor_ingest_lists_total{{node=\"{id}\",result=\"{result}\"}} {v}"
            );
        }
    }
    type NodeValue = fn(&corridor_proto::v1::NodeStatus) -> f64;
    let per_node: [(&str, &str, &str, NodeValue); 6] = [
        (
            "corridor_ingest_objects_total",
            "counter",
            "Objects received in accepted lists.",
            |s| s.counters.unwrap_or_default().objects_received as f64,
        ),
        (
            "corridor_ingest_sequence_gaps_total",
            "counter",
            "Sequence numbers a node never delivered.",
            |s| s.counters.unwrap_or_default().gaps as f64,
        ),
        (
            "corridor_node_reconnects_total",
            "counter",
            "Streams a node opened after its first.",
            |s| s.counters.unwrap_or_default().reconnects as f64,
        ),
        (
            "corridor_node_clock_steps_total",
            "counter",
            "Steps of the offset to a node's clock found by its clock probes (either clock set; the estimate restarted).",
            |s| s.clock_offset.unwrap_or_default().steps as f64,
        ),
        (
            "corridor_node_connected",
            "gauge",
            "1 while the node has a stream open.",
            |s| {
                use corridor_proto::v1::NodeState;
                let open = matches!(
                    NodeState::try_from(s.state),
                    Ok(NodeState::Connected | NodeState::Stale)
                );
                f64::from(u8::from(open))
            },
        ),
        (
            "corridor_node_clock_offset_seconds",
            "gauge",
            "Server clock minus node clock (added to a node stamp gives server time), from the best clock probe.",
            |s| s.clock_offset.unwrap_or_default().offset_ns as f64 * 1e-9,
        ),
    ];
    for (name, kind, help, value) in per_node {
        header(&mut out, name, kind, help);
        for (id, s) in &nodes {
            let _ = writeln!(out, "{name}{{node=\"{id}\"}} {}", value(s));
        }
    }
    type NodeStats = fn(&corridor_proto::v1::NodeStatus) -> Option<corridor_proto::v1::DelayStats>;
    let per_node_stats: [(&str, &str, NodeStats); 2] = [
        (
            "corridor_node_delay_seconds",
            "Delay of the node's lists (capture to arrival, clock-corrected: its perception and the network), over a recent window.",
            |s| s.delay,
        ),
        (
            "corridor_node_processing_seconds",
            "The node's perception per list (reading the frame to the list, as the node reports it), over the same window.",
            |s| s.processing,
        ),
    ];
    for (name, help, stats) in per_node_stats {
        header(&mut out, name, "gauge", help);
        for (id, s) in &nodes {
            let d = stats(s).unwrap_or_default();
            for (stat, v) in [
                ("mean", d.mean_s),
                ("p50", d.p50_s),
                ("p99", d.p99_s),
                ("max", d.max_s),
            ] {
                let _ = writeln!(out, "{name}{{node=\"{id}\",stat=\"{stat}\"}} {v}");
            }
        }
    }
    let view = shared.world.borrow().clone();
    header(
        &mut out,
        "corridor_fusion_cycle_seconds",
        "histogram",
        "Wall time of one fusion cycle (prediction, association, fusion, global ids).",
    );
    let f = &shared.fusion_metrics;
    let mut cumulative = 0_u64;
    for (i, b) in FUSION_BUCKETS_S.iter().enumerate() {
        cumulative += f.buckets[i].load(Relaxed);
        let _ = writeln!(
            out,
            "corridor_fusion_cycle_seconds_bucket{{le=\"{b}\"}} {cumulative}"
        );
    }
    cumulative += f.buckets[FUSION_BUCKETS_S.len()].load(Relaxed);
    let _ = writeln!(
        out,
        "corridor_fusion_cycle_seconds_bucket{{le=\"+Inf\"}} {cumulative}"
    );
    let _ = writeln!(
        out,
        "corridor_fusion_cycle_seconds_sum {}",
        f.sum_ns.load(Relaxed) as f64 * 1e-9
    );
    let _ = writeln!(out, "corridor_fusion_cycle_seconds_count {cumulative}");
    header(
        &mut out,
        "corridor_fusion_duplicate_objects_total",
        "counter",
        "Node objects left out of fusion: within fusion.min_separation_m of another object of the same list (a node's duplicate track of one body).",
    );
    let _ = writeln!(
        out,
        "corridor_fusion_duplicate_objects_total {}",
        f.duplicates.load(Relaxed)
    );
    header(
        &mut out,
        "corridor_server_clock_steps_total",
        "counter",
        "Times this server's clock was set while it ran (fusion and the nodes' offsets followed).",
    );
    let _ = writeln!(
        out,
        "corridor_server_clock_steps_total {}",
        shared.server_clock_steps.count.load(Relaxed)
    );
    header(
        &mut out,
        "corridor_world_objects",
        "gauge",
        "Objects in the world after the latest fusion cycle.",
    );
    let _ = writeln!(out, "corridor_world_objects {}", view.objects.len());

    header(
        &mut out,
        "corridor_subscribers",
        "gauge",
        "World-state subscriptions open (gRPC Subscribe and the REST event stream).",
    );
    let _ = writeln!(
        out,
        "corridor_subscribers {}",
        shared.subscribers.load(Relaxed)
    );
    header(
        &mut out,
        "corridor_subscriber_skipped_snapshots_total",
        "counter",
        "Snapshots a slow subscriber never got (latest-wins): subscriber lag.",
    );
    let _ = writeln!(
        out,
        "corridor_subscriber_skipped_snapshots_total {}",
        shared.subscriber_drops.load(Relaxed)
    );

    header(
        &mut out,
        "corridor_ingest_errors_total",
        "counter",
        "IngestError messages sent to nodes (a refused stream or list), by reason.",
    );
    for (reason, n) in shared.ingest_errors.counted() {
        let _ = writeln!(
            out,
            "corridor_ingest_errors_total{{reason=\"{}\"}} {n}",
            reason_name(reason)
        );
    }
    header(
        &mut out,
        "corridor_client_refusals_total",
        "counter",
        "Client calls refused: no or an unknown token (unauthenticated), a role that does not allow the call (permission_denied).",
    );
    for (reason, c) in [
        ("unauthenticated", &shared.auth.unauthenticated),
        ("permission_denied", &shared.auth.permission_denied),
    ] {
        let _ = writeln!(
            out,
            "corridor_client_refusals_total{{reason=\"{reason}\"}} {}",
            c.load(Relaxed)
        );
    }
    header(
        &mut out,
        "corridor_storage_queue_depth",
        "gauge",
        "Batches waiting for the SQLite writer.",
    );
    let _ = writeln!(
        out,
        "corridor_storage_queue_depth {}",
        shared.store.queue_depth()
    );
    header(
        &mut out,
        "corridor_storage_failed_batches_total",
        "counter",
        "Batches whose transaction failed (disk full, database locked): their rows are lost.",
    );
    let _ = writeln!(
        out,
        "corridor_storage_failed_batches_total {}",
        shared.store.failed()
    );
    header(
        &mut out,
        "corridor_storage_dropped_batches_total",
        "counter",
        "Batches dropped because the writer fell behind.",
    );
    let _ = writeln!(
        out,
        "corridor_storage_dropped_batches_total {}",
        shared.store.dropped()
    );
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn histogram_buckets_take_each_cycle_once() {
        let f = FusionMetrics::default();
        f.observe(50_000); // 50 µs
        f.observe(1_000_000); // exactly 1 ms: le="0.001"
        f.observe(1_000_000_000); // 1 s: +Inf
        let counts: Vec<u64> = f.buckets.iter().map(|b| b.load(Relaxed)).collect();
        assert_eq!(counts[0], 1);
        assert_eq!(counts[3], 1);
        assert_eq!(counts[FUSION_BUCKETS_S.len()], 1);
        assert_eq!(f.count(), 3);
        assert_eq!(f.sum_ns.load(Relaxed), 1_001_050_000);
    }

    #[test]
    fn reasons_are_counted_and_named() {
        let r = ReasonCounts::default();
        r.add(corridor_proto::v1::ErrorReason::NonFinite as i32);
        r.add(corridor_proto::v1::ErrorReason::NonFinite as i32);
        r.add(-5);
        let counted: Vec<_> = r.counted().collect();
        assert_eq!(
            counted,
            vec![
                (0, 1),
                (corridor_proto::v1::ErrorReason::NonFinite as i32, 2)
            ]
        );
        assert_eq!(
            reason_name(corridor_proto::v1::ErrorReason::StampOutOfRange as i32),
            "stamp_out_of_range"
        );
    }

    #[test]
    fn label_values_are_escaped() {
        assert_eq!(label("a\"b\\c\nd"), "a\\\"b\\\\c\\nd");
    }
}
