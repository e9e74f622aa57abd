//! The center's own clock set while it runs (NTP stepping it, an operator):
//! fusion and every node's clock offset follow the step at once, so the world
//! goes on with the same people, in the right places, under the same ids; a
//! node's staleness follows it too, and a sequence gap waits on a clock no
//! one sets. A jump forward past `fusion.stale_after_s` is not followed (it
//! may be the machine resuming from suspend, whose lists are as old as it
//! says): the world waits for fresh lists, placed right once the node's
//! offset is re-learned.
//!
//! The server's clock is set with `corridor_server::set_clock_for_tests`,
//! which is the process's: this file is a test binary of its own, and its one
//! test sets the clock forward, back, and far forward.

#[path = "common/node.rs"]
mod node;

use std::time::Duration;

use corridor_proto::v1;
use corridor_proto::v1::node_message;
use corridor_proto::v1::world_state_client::WorldStateClient;

use node::*;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_server_clock_set_is_followed_at_once_and_a_far_jump_forward_is_not() {
    let (server, ch, _dir) = center().await;
    let mut node = synced_node_a(ch.clone()).await;

    // A walker at 1 m/s along +x, at x = 2 m at `t0` of the machine's clock;
    // node-a streams it at 10 Hz, each list 100 ms old, with a clock probe
    // after every fifth list.
    let t0 = machine_now();
    let truth_x = |machine_ns: i64| 2.0 + (machine_ns - t0) as f64 * 1e-9;
    let mut seq = 0;
    let mut id = None;
    // forward 0.6 s, then back an hour
    for (set_ns, label) in [
        (0, "as set"),
        (600 * MS, "forward"),
        (-3_600_000_000_000, "back"),
    ] {
        corridor_server::set_clock_for_tests(set_ns);
        // a fusion cycle (20 Hz) finds the step before the next list comes
        // (one converted before it would be refused or left out as stale)
        tokio::time::sleep(Duration::from_millis(120)).await;
        for k in 0..12 {
            seq += 1;
            let capture = machine_now() - 100 * MS;
            let list = walker(truth_x(capture), capture - NODE_CLOCK_BEHIND_NS, seq);
            node.send(node_message::Msg::ObjectList(list)).await;
            if k % 5 == 4 {
                node.probe(1, node_now, Duration::ZERO).await;
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
            let snap = snapshot(&ch).await;
            let [o] = &snap.objects[..] else {
                panic!("{label}, list {k}: one walker, not {:#?}", snap.objects);
            };
            let x = o.state.unwrap().x_m;
            let expected = truth_x(snap.stamp_unix_ns - set_ns);
            assert!(
                (x - expected).abs() < 0.05,
                "{label}, list {k}: served at x = {x:.3}, the walker is at {expected:.3}"
            );
            assert_eq!(*id.get_or_insert(o.id), o.id, "{label}, list {k}: one id");
        }
        let status = node_a_status(&ch).await;
        let offset = status.clock_offset.unwrap();
        assert!(
            (offset.offset_ns - (NODE_CLOCK_BEHIND_NS + set_ns)).abs() < 5 * MS,
            "{label}: {offset:?}"
        );
        assert_eq!(offset.steps, 0, "{label}: the node's clock did not step");
        let counters = status.counters.unwrap();
        assert_eq!(counters.lists_rejected, 0, "{label}: {counters:?}");
    }
    assert_metrics_have(&server, &["corridor_server_clock_steps_total 2"]);
    let ack = node
        .ack_where(|a| a.highest_contiguous_sequence == seq)
        .await;
    assert_eq!((ack.gaps, ack.lists_rejected), (0, 0), "{ack:?}");
    // No list for over stale_after_s (1 s): the node is stale, although the
    // lists from before the step back had been stamped an hour ahead.
    tokio::time::sleep(Duration::from_millis(1300)).await;
    let state = node_a_status(&ch).await.state;
    assert_eq!(state, v1::NodeState::Stale as i32, "after the step back");

    // Far forward (5 s, past stale_after_s): not followed. The held lists
    // are stale and the node's lists read 5 s old, until its probes re-learn
    // its offset (a step of its own, at the second sample after it); then
    // the walker is back where it is.
    // A list is late across the jump (seq + 2 comes before it, seq + 1
    // after): its gap's wait is timed by a clock no one sets, so acks
    // during it do not give the gap up as 5 s old, and the late list fills it.
    let set_ns = -3_600_000_000_000 + 5_000_000_000;
    let list_at = |seq| {
        let capture = machine_now() - 100 * MS;
        walker(truth_x(capture), capture - NODE_CLOCK_BEHIND_NS, seq)
    };
    let accepted = ack.lists_accepted;
    node.send(node_message::Msg::ObjectList(list_at(seq + 2)))
        .await;
    node.ack_where(|a| a.lists_accepted == accepted + 1).await;
    corridor_server::set_clock_for_tests(set_ns);
    // (an ack tick or two, well inside the gap's 1 s)
    tokio::time::sleep(Duration::from_millis(150)).await;
    assert!(
        snapshot(&ch).await.objects.is_empty(),
        "stale lists left out"
    );
    node.send(node_message::Msg::ObjectList(list_at(seq + 1)))
        .await;
    seq += 2;
    let ack = node
        .ack_where(|a| a.highest_contiguous_sequence == seq)
        .await;
    assert_eq!(
        (ack.gaps, ack.duplicates),
        (0, 0),
        "late list across the jump: {ack:?}"
    );
    for _ in 0..3 {
        seq += 1;
        node.send(node_message::Msg::ObjectList(list_at(seq))).await;
        node.probe(1, node_now, Duration::ZERO).await;
    }
    let offset = node_a_status(&ch).await.clock_offset.unwrap();
    assert!(
        (offset.offset_ns - (NODE_CLOCK_BEHIND_NS + set_ns)).abs() < 5 * MS,
        "far forward: {offset:?}"
    );
    assert_eq!(offset.steps, 1, "far forward: re-learned as a step");
    seq += 1;
    node.send(node_message::Msg::ObjectList(list_at(seq))).await;
    tokio::time::sleep(Duration::from_millis(100)).await;
    let snap = snapshot(&ch).await;
    let [o] = &snap.objects[..] else {
        panic!("far forward: one walker, not {:#?}", snap.objects);
    };
    let expected = truth_x(snap.stamp_unix_ns - set_ns);
    let x = o.state.unwrap().x_m;
    assert!(
        (x - expected).abs() < 0.05,
        "far forward: at {x:.3}, not {expected:.3}"
    );
    assert_metrics_have(&server, &["corridor_server_clock_steps_total 2"]);
    // The history of the first id reads back whole and in stamp order (the
    // samples from before the step back stamped an hour after the rest, as
    // the clock then said).
    let history = WorldStateClient::new(ch.clone())
        .get_track_history(v1::TrackHistoryRequest {
            track_id: id.unwrap(),
            ..Default::default()
        })
        .await
        .unwrap()
        .into_inner();
    let stamps: Vec<i64> = history.samples.iter().map(|s| s.stamp_unix_ns).collect();
    assert!(stamps.is_sorted(), "{stamps:?}");
    let after_step = stamps.iter().filter(|&&t| t <= now()).count();
    assert!(after_step >= 5 && after_step < stamps.len(), "{stamps:?}");
    corridor_server::set_clock_for_tests(0);
    server.shutdown().await.unwrap();
}
