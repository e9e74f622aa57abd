//! The center server end to end: real gRPC on loopback, a real SQLite file.
//! A test node streams lists captured 150 ms ago from a clock 3 s behind the
//! server's; the server learns the offset from the node's probes, predicts
//! the walker to now, stores its track, counts it in a zone, and keeps it
//! all across a restart.

mod common;
#[path = "common/node.rs"]
mod node;

use std::time::Duration;

use corridor_proto::v1;
use corridor_proto::v1::fleet_client::FleetClient;
use corridor_proto::v1::occupancy_client::OccupancyClient;
use corridor_proto::v1::world_state_client::WorldStateClient;
use corridor_proto::v1::{node_message, server_message};
use corridor_server::config::ServerConfig;
use tokio::sync::mpsc;
use tokio_stream::StreamExt as _;
use tokio_stream::wrappers::ReceiverStream;
use tonic::Code;
use tonic::transport::Channel;

use node::*;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_delayed_walker_is_served_where_it_is_now_and_its_history_survives_a_restart() {
    let (server, ch, dir) = center().await;

    let mut node = Node::connect(ch.clone(), "node-a", "token-of-node-a")
        .await
        .unwrap();
    assert_eq!(node.welcome.highest_contiguous_sequence, 0);
    assert_eq!(node.welcome.max_objects_per_list, 512);
    node.sync_clock(6).await;

    // The walker moves at 1 m/s along +x; it passed x = 2 m at `t0` (server
    // clock). Each list describes it 150 ms before it is sent.
    let t0 = now();
    let truth_x = |t_server_ns: i64| 2.0 + (t_server_ns - t0) as f64 * 1e-9;
    let mut seq = 0;
    for _ in 0..20 {
        seq += 1;
        let capture_server = now() - 150 * MS;
        let list = v1::ObjectList {
            // 10 of the 150 ms were the node's perception
            processing_ns: 10 * MS,
            ..walker(
                truth_x(capture_server),
                capture_server - NODE_CLOCK_BEHIND_NS,
                seq,
            )
        };
        node.send(node_message::Msg::ObjectList(list)).await;
        tokio::time::sleep(Duration::from_millis(50)).await;
    }

    let mut world = WorldStateClient::new(ch.clone());
    let snap = world
        .get_snapshot(v1::SnapshotRequest::default())
        .await
        .unwrap()
        .into_inner();
    let expected = truth_x(snap.stamp_unix_ns);
    assert_eq!(snap.objects.len(), 1, "{snap:#?}");
    let o = &snap.objects[0];
    let x = o.state.unwrap().x_m;
    assert!(
        (x - expected).abs() < 0.03,
        "served at x = {x:.3}, the walker is at {expected:.3} (uncompensated it would be ~0.15-0.2 m behind)"
    );
    assert_eq!(o.source_node_ids, vec!["node-a".to_owned()]);
    assert_eq!(snap.contributing_node_ids, vec!["node-a".to_owned()]);
    let track_id = o.id;
    // A look 0.5 s ahead.
    let ahead = world
        .get_snapshot(v1::SnapshotRequest {
            when: Some(v1::snapshot_request::When::HorizonNs(500 * MS)),
            ..Default::default()
        })
        .await
        .unwrap()
        .into_inner();
    let xa = ahead.objects[0].state.unwrap().x_m;
    assert!((xa - truth_x(ahead.stamp_unix_ns)).abs() < 0.03);
    // Filters: a region that excludes it, a class that excludes it.
    let none = world
        .get_snapshot(v1::SnapshotRequest {
            filter: Some(v1::WorldFilter {
                classes: vec![v1::ObjectClass::Bed as i32],
                ..Default::default()
            }),
            ..Default::default()
        })
        .await
        .unwrap()
        .into_inner();
    assert!(none.objects.is_empty());
    let far = world
        .get_snapshot(v1::SnapshotRequest {
            filter: Some(v1::WorldFilter {
                region: Some(v1::Region {
                    shape: Some(v1::region::Shape::Circle(v1::Circle {
                        center: Some(v1::Point2 {
                            x_m: 20.0,
                            y_m: 0.0,
                        }),
                        radius_m: 1.0,
                    })),
                }),
                ..Default::default()
            }),
            ..Default::default()
        })
        .await
        .unwrap()
        .into_inner();
    assert!(far.objects.is_empty());
    let bad = world
        .get_snapshot(v1::SnapshotRequest {
            when: Some(v1::snapshot_request::When::HorizonNs(60_000 * MS)),
            ..Default::default()
        })
        .await
        .unwrap_err();
    assert_eq!(bad.code(), Code::InvalidArgument);

    // The fleet view: connected, offset learned from the probes, delays.
    let status = FleetClient::new(ch.clone())
        .get_node(v1::GetNodeRequest {
            node_id: "node-a".into(),
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(status.state, v1::NodeState::Connected as i32);
    let offset = status.clock_offset.unwrap();
    assert!(
        (offset.offset_ns - NODE_CLOCK_BEHIND_NS).abs() < 5 * MS,
        "offset {} ns",
        offset.offset_ns
    );
    let delay = status.delay.unwrap();
    assert_eq!(delay.count, 20);
    assert!((delay.mean_s - 0.15).abs() < 0.02, "{delay:?}");
    let processing = status.processing.unwrap();
    assert_eq!(processing.count, 20);
    assert!((processing.max_s - 0.010).abs() < 1e-12, "{processing:?}");
    assert_eq!(status.counters.unwrap().lists_accepted, 20);
    let nodes = FleetClient::new(ch.clone())
        .list_nodes(v1::ListNodesRequest::default())
        .await
        .unwrap()
        .into_inner();
    assert_eq!(nodes.nodes.len(), 2);
    assert_eq!(nodes.nodes[1].state, v1::NodeState::NeverSeen as i32);

    // Bad input loses nothing: a NaN list is refused with a reason, a
    // duplicate is dropped and counted, the stream stays open.
    let mut nan = walker(f64::NAN, node_now(), seq + 1);
    nan.objects[0].id = 3;
    node.send(node_message::Msg::ObjectList(nan)).await;
    let server_message::Msg::Error(e) = node.next_non_ack().await else {
        panic!("expected an IngestError");
    };
    assert_eq!(e.reason, v1::ErrorReason::NonFinite as i32);
    assert_eq!(e.sequence, seq + 1);
    assert!(
        e.message.contains("objects[0].state.x_m is NaN"),
        "{}",
        e.message
    );
    let future = walker(1.0, node_now() + 60_000 * MS, seq + 2);
    node.send(node_message::Msg::ObjectList(future)).await;
    let server_message::Msg::Error(e) = node.next_non_ack().await else {
        panic!("expected an IngestError");
    };
    assert_eq!(e.reason, v1::ErrorReason::StampOutOfRange as i32);
    // Extreme stamps are refused, not overflowed.
    let extreme = walker(1.0, i64::MAX, seq + 3);
    node.send(node_message::Msg::ObjectList(extreme)).await;
    let server_message::Msg::Error(e) = node.next_non_ack().await else {
        panic!("expected an IngestError");
    };
    assert_eq!(e.reason, v1::ErrorReason::StampOutOfRange as i32);
    // A duration below zero is refused.
    let backwards = v1::ObjectList {
        processing_ns: -MS,
        ..walker(1.0, node_now(), seq + 4)
    };
    node.send(node_message::Msg::ObjectList(backwards)).await;
    let server_message::Msg::Error(e) = node.next_non_ack().await else {
        panic!("expected an IngestError");
    };
    assert_eq!(e.reason, v1::ErrorReason::OutOfBounds as i32);
    assert!(e.message.contains("processing_ns"), "{}", e.message);
    // Each refusal is counted by its reason in /metrics.
    assert_metrics_have(
        &server,
        &[
            "corridor_ingest_errors_total{reason=\"non_finite\"} 1",
            "corridor_ingest_errors_total{reason=\"stamp_out_of_range\"} 2",
            "corridor_ingest_errors_total{reason=\"out_of_bounds\"} 1",
        ],
    );
    node.send(node_message::Msg::ObjectList(walker(1.0, node_now(), seq)))
        .await;
    seq += 4;
    // An ack reports the duplicate and the highest contiguous sequence.
    let ack = node.ack_where(|a| a.duplicates == 1).await;
    assert_eq!(ack.highest_contiguous_sequence, seq);
    assert_eq!(ack.lists_rejected, 4);

    // A subscriber gets a stream of fresh snapshots.
    let mut sub = world
        .subscribe(v1::SubscribeRequest {
            max_rate_hz: 10.0,
            ..Default::default()
        })
        .await
        .unwrap()
        .into_inner();
    let a = sub.next().await.unwrap().unwrap();
    let b = sub.next().await.unwrap().unwrap();
    assert!(b.fusion_cycle > a.fusion_cycle && b.stamp_unix_ns > a.stamp_unix_ns);
    drop(sub);

    // Occupancy: the walker is in the hall.
    let mut occ = OccupancyClient::new(ch.clone());
    let current = occ
        .get_occupancy(v1::GetOccupancyRequest {
            zone_id: "hall".into(),
            at_unix_ns: 0,
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(current.total, 1, "{current:?}");
    let unknown = occ
        .get_occupancy(v1::GetOccupancyRequest {
            zone_id: "nowhere".into(),
            at_unix_ns: 0,
        })
        .await
        .unwrap_err();
    assert_eq!(unknown.code(), Code::NotFound);

    drop(node);
    let t_end = now();
    server.shutdown().await.unwrap();

    // Restart on the same data folder: history and occupancy are there.
    let server = corridor_server::start(config(dir.path())).await.unwrap();
    let ch = channel(server.grpc_addr).await;
    let history = WorldStateClient::new(ch.clone())
        .get_track_history(v1::TrackHistoryRequest {
            track_id,
            ..Default::default()
        })
        .await
        .unwrap()
        .into_inner();
    assert!(
        history.samples.len() >= 10,
        "{} samples",
        history.samples.len()
    );
    assert_eq!(history.object_class, v1::ObjectClass::Person as i32);
    let xs: Vec<f64> = history
        .samples
        .iter()
        .map(|s| s.state.unwrap().x_m)
        .collect();
    assert!(
        xs.windows(2).all(|w| w[1] >= w[0] - 1e-9),
        "the walker only moves +x"
    );
    let thin = WorldStateClient::new(ch.clone())
        .get_track_history(v1::TrackHistoryRequest {
            track_id,
            max_samples: 5,
            ..Default::default()
        })
        .await
        .unwrap()
        .into_inner();
    assert!(thin.thinned && thin.samples.len() == 5);
    let series = OccupancyClient::new(ch.clone())
        .query_occupancy(v1::QueryOccupancyRequest {
            zone_id: "hall".into(),
            from_unix_ns: t0 - 10_000 * MS,
            to_unix_ns: t_end + 1_000 * MS,
            bucket_ns: 1_000 * MS,
            classes: vec![v1::ObjectClass::Person as i32],
        })
        .await
        .unwrap()
        .into_inner();
    // Consecutive buckets over the whole range, empty ones included.
    let span = t_end + 1_000 * MS - (t0 - 10_000 * MS);
    assert_eq!(
        series.buckets.len() as i64,
        (span + 999 * MS) / (1_000 * MS)
    );
    for (k, b) in series.buckets.iter().enumerate() {
        assert_eq!(b.start_unix_ns, t0 - 10_000 * MS + k as i64 * 1_000 * MS);
    }
    assert_eq!(series.buckets[0].samples, 0, "before the first sample");
    assert!(
        series
            .buckets
            .iter()
            .any(|b| b.per_class[0].stats.unwrap().max == 1),
        "{series:#?}"
    );
    let missing = WorldStateClient::new(ch.clone())
        .get_track_history(v1::TrackHistoryRequest {
            track_id: 999_999,
            ..Default::default()
        })
        .await
        .unwrap_err();
    assert_eq!(missing.code(), Code::NotFound);
    // The node resumes where it left off.
    let node = Node::connect(ch.clone(), "node-a", "token-of-node-a")
        .await
        .unwrap();
    assert_eq!(node.welcome.highest_contiguous_sequence, seq);
    drop(node);
    server.shutdown().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn wrong_credentials_are_refused_with_the_right_codes() {
    let (server, ch, _dir) = center().await;
    let code = |r: Result<Node, tonic::Status>| r.err().map(|s| s.code());
    assert_eq!(
        code(Node::connect(ch.clone(), "node-a", "not-the-token").await),
        Some(Code::Unauthenticated)
    );
    assert_eq!(
        code(Node::connect(ch.clone(), "node-a", "token-of-node-b").await),
        Some(Code::PermissionDenied)
    );
    assert_eq!(
        code(Node::connect(ch.clone(), "node-z", "token-of-node-a").await),
        Some(Code::NotFound)
    );
    // A second stream of one node supersedes the first.
    let mut first = Node::connect(ch.clone(), "node-b", "token-of-node-b")
        .await
        .unwrap();
    let _second = Node::connect(ch.clone(), "node-b", "token-of-node-b")
        .await
        .unwrap();
    let server_message::Msg::Error(e) = first.next_non_ack().await else {
        panic!("expected SUPERSEDED");
    };
    assert_eq!(e.reason, v1::ErrorReason::Superseded as i32);
    server.shutdown().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn health_and_reflection_are_served() {
    let (server, ch, _dir) = center().await;
    let mut health = tonic_health::pb::health_client::HealthClient::new(ch.clone());
    for service in corridor_proto::SERVICES {
        let r = health
            .check(tonic_health::pb::HealthCheckRequest {
                service: service.into(),
            })
            .await
            .unwrap()
            .into_inner();
        assert_eq!(
            r.status,
            tonic_health::pb::health_check_response::ServingStatus::Serving as i32,
            "{service}"
        );
    }
    // Reflection lists every corridor service, in both revisions.
    use tonic_reflection::pb::{v1 as r1, v1alpha as r0};
    let (tx1, rx) = mpsc::channel(1);
    tx1.send(r1::ServerReflectionRequest {
        host: String::new(),
        message_request: Some(r1::server_reflection_request::MessageRequest::ListServices(
            String::new(),
        )),
    })
    .await
    .unwrap();
    let mut replies = r1::server_reflection_client::ServerReflectionClient::new(ch.clone())
        .server_reflection_info(ReceiverStream::new(rx))
        .await
        .unwrap()
        .into_inner();
    let Some(r1::server_reflection_response::MessageResponse::ListServicesResponse(list)) =
        replies.message().await.unwrap().unwrap().message_response
    else {
        panic!("expected a service list");
    };
    let names: Vec<String> = list.service.into_iter().map(|s| s.name).collect();
    for service in corridor_proto::SERVICES {
        assert!(
            names.iter().any(|n| n == service),
            "{service} not in {names:?}"
        );
    }
    let (tx, rx) = mpsc::channel(1);
    tx.send(r0::ServerReflectionRequest {
        host: String::new(),
        message_request: Some(r0::server_reflection_request::MessageRequest::ListServices(
            String::new(),
        )),
    })
    .await
    .unwrap();
    let mut replies = r0::server_reflection_client::ServerReflectionClient::new(ch)
        .server_reflection_info(ReceiverStream::new(rx))
        .await
        .unwrap()
        .into_inner();
    assert!(replies.message().await.unwrap().is_some());
    drop((tx, tx1));
    server.shutdown().await.unwrap();
}

/// With `[[client]]` entries, every read needs a token and its role decides
/// what it reads; node tokens may be stored as digests.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn client_tokens_and_roles() {
    use corridor_server::auth::Secret;
    let dir = tempfile::tempdir().unwrap();
    let text = format!(
        r#"
[server]
grpc_addr = "127.0.0.1:0"
http_addr = "127.0.0.1:0"
data_dir = "{}"

[[node]]
id = "node-a"
token_sha256 = "{}"

[[client]]
id = "bed-12"
role = "robot"
token = "robot-token-123"

[[client]]
id = "ops"
role = "operator"
token_sha256 = "{}"
"#,
        dir.path().display(),
        Secret::of("hashed-node-token").to_hex(),
        Secret::of("operator-token-456").to_hex(),
    );
    let server = corridor_server::start(ServerConfig::parse(&text).unwrap())
        .await
        .unwrap();
    let ch = channel(server.grpc_addr).await;
    let with = |token: Option<&'static str>| {
        move |mut r: tonic::Request<()>| {
            if let Some(t) = token {
                r.metadata_mut()
                    .insert("authorization", format!("Bearer {t}").parse().unwrap());
            }
            Ok(r)
        }
    };
    let snapshot = |token| {
        let ch = ch.clone();
        async move {
            WorldStateClient::with_interceptor(ch, with(token))
                .get_snapshot(v1::SnapshotRequest::default())
                .await
                .map(|_| ())
                .map_err(|s| s.code())
        }
    };
    assert_eq!(snapshot(None).await, Err(Code::Unauthenticated));
    assert_eq!(
        snapshot(Some("guessed-token")).await,
        Err(Code::Unauthenticated)
    );
    assert_eq!(
        snapshot(Some("hashed-node-token")).await,
        Err(Code::Unauthenticated),
        "a node's token is not a client's"
    );
    assert_eq!(snapshot(Some("robot-token-123")).await, Ok(()));
    assert_eq!(snapshot(Some("operator-token-456")).await, Ok(()));

    // History, fleet and occupancy are the operator's.
    let history = |token| {
        let ch = ch.clone();
        async move {
            WorldStateClient::with_interceptor(ch, with(token))
                .get_track_history(v1::TrackHistoryRequest {
                    track_id: 1,
                    ..Default::default()
                })
                .await
                .map(|_| ())
                .map_err(|s| s.code())
        }
    };
    assert_eq!(
        history(Some("robot-token-123")).await,
        Err(Code::PermissionDenied)
    );
    assert_eq!(
        history(Some("operator-token-456")).await,
        Err(Code::NotFound)
    );
    let fleet = FleetClient::with_interceptor(ch.clone(), with(Some("robot-token-123")))
        .list_nodes(v1::ListNodesRequest::default())
        .await
        .unwrap_err();
    assert_eq!(fleet.code(), Code::PermissionDenied);
    let zones = OccupancyClient::with_interceptor(ch.clone(), with(Some("operator-token-456")))
        .list_zones(v1::ListZonesRequest::default())
        .await;
    assert!(zones.is_ok());
    let subscribe = WorldStateClient::with_interceptor(ch.clone(), with(None))
        .subscribe(v1::SubscribeRequest::default())
        .await
        .unwrap_err();
    assert_eq!(subscribe.code(), Code::Unauthenticated);

    // The node whose config holds only the digest connects with the token.
    let node = Node::connect(ch.clone(), "node-a", "hashed-node-token").await;
    assert!(node.is_ok(), "{:?}", node.err());
    let wrong = Node::connect(ch.clone(), "node-a", "robot-token-123").await;
    assert_eq!(wrong.err().map(|s| s.code()), Some(Code::Unauthenticated));
    server.shutdown().await.unwrap();
}

/// Polls `done` every 100 ms; fails after `timeout`, naming `what`.
async fn wait_until(what: &str, timeout: Duration, done: impl Fn() -> bool) {
    let until = std::time::Instant::now() + timeout;
    while !done() {
        assert!(std::time::Instant::now() < until, "timed out: {what}");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

/// `/metrics` counts at least one failed storage batch.
fn assert_failed_batches_counted(server: &corridor_server::RunningServer) {
    let m = corridor_server::metrics::render(&server.shared);
    assert!(
        m.lines()
            .any(|l| l.starts_with("corridor_storage_failed_batches_total ") && !l.ends_with(" 0")),
        "{m}"
    );
}

/// node-a, clock synced, streaming `list(seq)` at 10 Hz in the background
/// (its replies drained) until the server goes.
async fn stream_at_10_hz(ch: Channel, list: impl Fn(u64) -> v1::ObjectList + Send + 'static) {
    let node = synced_node_a(ch).await;
    let Node { tx, mut rx, .. } = node;
    tokio::spawn(async move { while let Ok(Some(_)) = rx.message().await {} });
    tokio::spawn(async move {
        for seq in 1_u64.. {
            let m = v1::NodeMessage {
                msg: Some(node_message::Msg::ObjectList(list(seq))),
            };
            if tx.send(m).await.is_err() {
                break;
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    });
}

/// A database that another process holds locked loses the history of that
/// time, never the world: fusion and queries go on, the failure is visible
/// (`/metrics`, `/readyz`), and writes resume when the lock goes.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_locked_database_loses_history_not_the_world() {
    use sqlx::Connection as _;
    let (server, ch, dir) = center().await;
    stream_at_10_hz(ch.clone(), |seq| {
        walker(1.0 + seq as f64 * 0.1, node_now(), seq)
    })
    .await;
    let secs_20 = Duration::from_secs(20);
    wait_until("the walker is fused", secs_20, || {
        server.shared.world.borrow().objects.len() == 1
    })
    .await;
    let id = snapshot(&ch).await.objects[0].id;
    // What was fused so far is committed (the writer commits once a second).
    server.shared.store.flush().await.unwrap();

    // Another process takes the write lock.
    let mut lock = sqlx::SqliteConnection::connect_with(
        &sqlx::sqlite::SqliteConnectOptions::new().filename(dir.path().join("corridor.db")),
    )
    .await
    .unwrap();
    sqlx::query("BEGIN EXCLUSIVE")
        .execute(&mut lock)
        .await
        .unwrap();
    let locked_at = now();
    wait_until("a failed write is reported", secs_20, || {
        server.shared.store.failing().is_some()
    })
    .await;
    let error = server.shared.store.failing().unwrap();
    assert!(error.contains("locked"), "{error}");
    assert!(server.shared.store.failed() >= 1);
    assert_failed_batches_counted(&server);
    // The world is served all along, the walker where it is now.
    let snap = snapshot(&ch).await;
    assert_eq!(snap.objects.len(), 1, "{snap:?}");
    assert_eq!(snap.objects[0].id, id);

    // The lock goes: writes resume, history continues.
    sqlx::query("ROLLBACK").execute(&mut lock).await.unwrap();
    lock.close().await.unwrap();
    let released_at = now();
    wait_until("writes succeed again", secs_20, || {
        server.shared.store.failing().is_none()
    })
    .await;
    tokio::time::sleep(Duration::from_millis(500)).await;
    server.shared.store.flush().await.unwrap();
    let history = WorldStateClient::new(ch.clone())
        .get_track_history(v1::TrackHistoryRequest {
            track_id: id,
            from_unix_ns: locked_at - 2_000 * MS,
            ..Default::default()
        })
        .await
        .unwrap()
        .into_inner();
    let stamps: Vec<i64> = history.samples.iter().map(|s| s.stamp_unix_ns).collect();
    assert!(
        stamps.iter().any(|&t| t < locked_at),
        "samples before the lock are kept"
    );
    assert!(
        stamps.iter().any(|&t| t > released_at),
        "samples after the lock are written"
    );
    server.shutdown().await.unwrap();
}

/// A subscriber that stops reading neither slows fusion nor other
/// subscribers, and holds at most one pending snapshot on the server (plus
/// what HTTP/2 flow control lets through): when it reads again, it is told
/// how many snapshots it missed and gets a fresh one.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_subscriber_that_stops_reading_slows_nobody() {
    let (server, ch, _dir) = center().await;
    // 300 people on a grid: each snapshot is tens of kB, so a reader that
    // stops soon fills the HTTP/2 window and the server must skip for it.
    stream_at_10_hz(ch.clone(), |seq| {
        let mut list = walker(1.0, node_now(), seq);
        let one = list.objects.pop().unwrap();
        let (x0_m, y0_m) = (one.state.unwrap().x_m, one.state.unwrap().y_m);
        list.objects = (0..300_u64)
            .map(|k| {
                let (x_m, y_m) = ((k % 20) as f64 * 1.5, (k / 20) as f64 * 1.5);
                moved(&one, k + 1, x_m - x0_m, y_m - y0_m)
            })
            .collect();
        list
    })
    .await;
    wait_until("the grid is fused", Duration::from_secs(20), || {
        server.shared.world.borrow().objects.len() >= 300
    })
    .await;

    let subscribe = || {
        let ch = ch.clone();
        async move {
            WorldStateClient::new(ch)
                .subscribe(v1::SubscribeRequest::default())
                .await
                .unwrap()
                .into_inner()
        }
    };
    let mut stalled = subscribe().await;
    let first = stalled.message().await.unwrap().unwrap();
    // ... and now it stops reading, while another reads along for 3 s.
    let mut reader = subscribe().await;
    let cycle_before = server.shared.world.borrow().cycle;
    let started = std::time::Instant::now();
    let mut got = 0;
    while started.elapsed() < Duration::from_secs(3) {
        let s = reader.message().await.unwrap().unwrap();
        assert!(
            s.dropped_since_last <= 1,
            "the reader keeps up: {}",
            s.dropped_since_last
        );
        got += 1;
    }
    let cycles = server.shared.world.borrow().cycle - cycle_before;
    assert!(cycles >= 25, "fusion went on: {cycles} cycles in 3 s");
    assert!(got >= 25, "the reader got {got} snapshots in 3 s");
    assert!(
        server
            .shared
            .subscribers
            .load(std::sync::atomic::Ordering::Relaxed)
            >= 2,
        "both subscriptions are open"
    );

    // The stalled one reads again: what HTTP/2 had buffered, then fresh
    // snapshots, with the skipped ones counted.
    let mut skipped = 0;
    let mut last = first;
    for _ in 0..40 {
        let s = stalled.message().await.unwrap().unwrap();
        skipped += s.dropped_since_last;
        last = s;
        if now() - last.stamp_unix_ns < 300 * MS && skipped > 0 {
            break;
        }
    }
    assert!(
        skipped >= 10,
        "the stalled subscriber was told it skipped {skipped}"
    );
    assert!(
        now() - last.stamp_unix_ns < 300 * MS,
        "it catches up to the present"
    );
    assert!(
        server
            .shared
            .subscriber_drops
            .load(std::sync::atomic::Ordering::Relaxed)
            >= skipped
    );
    server.shutdown().await.unwrap();
}

/// Hostile lists over the wire: each is refused with its reason (counted in
/// `/metrics`), and nothing else is lost — the stream stays open after a
/// refused list, sequence gaps and reordering are counted, a message above
/// `server.max_message_bytes` closes only its own stream, and a second
/// stream of one node takes over from the first.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn hostile_lists_are_refused_counted_and_lose_nothing_else() {
    let (server, ch, _dir) = center().await;
    let mut node = synced_node_a(ch.clone()).await;
    let refusal = |m: server_message::Msg| match m {
        server_message::Msg::Error(e) => e,
        other => panic!("expected an IngestError, got {other:?}"),
    };

    // Thousands of objects in one list.
    let mut crowd = walker(1.0, node_now(), 1);
    crowd.objects = (0..5000)
        .map(|i| v1::TrackedObject {
            id: i,
            ..crowd.objects[0].clone()
        })
        .collect();
    node.send(node_message::Msg::ObjectList(crowd)).await;
    let e = refusal(node.next_non_ack().await);
    assert_eq!(e.reason, v1::ErrorReason::TooLarge as i32);
    assert_eq!(e.sequence, 1);
    assert!(
        e.message.contains("5000 objects in one list (at most 512)"),
        "{}",
        e.message
    );
    // An enum value this server does not know.
    let mut odd = walker(1.0, node_now(), 2);
    odd.objects[0].object_class = 99;
    node.send(node_message::Msg::ObjectList(odd)).await;
    let e = refusal(node.next_non_ack().await);
    assert_eq!(e.reason, v1::ErrorReason::UnknownEnum as i32);
    assert!(e.message.contains("object_class = 99"), "{}", e.message);

    // Good lists with a gap and a late one: 3, 6, 5 (4 never comes).
    for seq in [3, 6, 5] {
        let list = walker(1.0 + seq as f64 * 0.1, node_now(), seq);
        node.send(node_message::Msg::ObjectList(list)).await;
    }
    // the gap is given up after its timeout (1 s)
    let ack = node.ack_where(|a| a.highest_contiguous_sequence == 6).await;
    assert_eq!((ack.gaps, ack.lists_rejected), (1, 2), "{ack:?}");
    let status = FleetClient::new(ch.clone())
        .get_node(v1::GetNodeRequest {
            node_id: "node-a".into(),
        })
        .await
        .unwrap()
        .into_inner();
    let counters = status.counters.unwrap();
    assert_eq!(
        (
            counters.lists_accepted,
            counters.out_of_order,
            counters.gaps
        ),
        (3, 1, 1),
        "{counters:?}"
    );

    // A message above max_message_bytes (4 MiB): refused from its length
    // prefix, its stream is closed with the reason; the server goes on.
    let mut huge = walker(1.0, node_now(), 7);
    huge.frame_id = "x".repeat(5 << 20);
    node.send(node_message::Msg::ObjectList(huge)).await;
    let (error, status) = tokio::time::timeout(Duration::from_secs(10), async {
        let mut error = None;
        loop {
            match node.rx.message().await {
                Ok(Some(v1::ServerMessage {
                    msg: Some(server_message::Msg::Error(e)),
                })) => error = Some(e),
                Ok(Some(_)) => {}
                Ok(None) => panic!("the stream ended without a status"),
                Err(status) => break (error, status),
            }
        }
    })
    .await
    .expect("the oversized stream is closed");
    assert_eq!(status.code(), Code::ResourceExhausted, "{status:?}");
    assert!(status.message().contains("max_message_bytes"), "{status:?}");
    let error = error.expect("an IngestError before the status");
    assert_eq!(error.reason, v1::ErrorReason::TooLarge as i32);

    // The node comes back where it was; list 7 was never taken, so it counts.
    let mut node = Node::connect(ch.clone(), "node-a", "token-of-node-a")
        .await
        .unwrap();
    assert_eq!(node.welcome.highest_contiguous_sequence, 6);
    node.send(node_message::Msg::ObjectList(walker(1.8, node_now(), 7)))
        .await;
    node.ack_where(|a| a.highest_contiguous_sequence == 7).await;
    // A second stream of node-a takes over; the first is told why.
    let second = Node::connect(ch.clone(), "node-a", "token-of-node-a")
        .await
        .unwrap();
    let e = refusal(node.next_non_ack().await);
    assert_eq!(e.reason, v1::ErrorReason::Superseded as i32);
    let status = node.rx.message().await.unwrap_err();
    assert_eq!(status.code(), Code::Aborted);
    assert_eq!(second.welcome.highest_contiguous_sequence, 7);

    // The world state has the walker, from the stream that took over (list
    // 7 may be older than stale_after_s by now).
    second
        .send(node_message::Msg::ObjectList(walker(1.9, node_now(), 8)))
        .await;
    wait_until("the walker is fused again", Duration::from_secs(10), || {
        server.shared.world.borrow().objects.len() == 1
    })
    .await;
    let snap = snapshot(&ch).await;
    assert_eq!(snap.objects.len(), 1, "{snap:?}");
    assert!(
        snap.objects
            .iter()
            .all(|o| o.state.unwrap().x_m.is_finite())
    );
    assert_metrics_have(
        &server,
        &[
            "corridor_ingest_errors_total{reason=\"too_large\"} 2",
            "corridor_ingest_errors_total{reason=\"unknown_enum\"} 1",
            "corridor_ingest_errors_total{reason=\"superseded\"} 1",
            "corridor_ingest_sequence_gaps_total{node=\"node-a\"} 1",
        ],
    );
    server.shutdown().await.unwrap();
}

/// A full disk (here the database's configured cap, which fails the same
/// way: SQLite's "database or disk is full") loses history, not the world:
/// the failure is named in `/readyz` and counted, fusion and queries go on.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_full_disk_loses_history_not_the_world() {
    let dir = tempfile::tempdir().unwrap();
    let text = config_text(dir.path()).replace("[storage]\n", "[storage]\nmax_size_mb = 0.1\n");
    let server = corridor_server::start(ServerConfig::parse(&text).unwrap())
        .await
        .unwrap();
    let ch = channel(server.grpc_addr).await;
    // a crowd of 40, half a metre apart, fills 100 kB of samples in seconds
    stream_at_10_hz(ch.clone(), |seq| {
        let mut list = walker(1.0 + seq as f64 * 0.1, node_now(), seq);
        list.objects = (0..40)
            .map(|i| {
                let mut o = list.objects[0].clone();
                o.id = i;
                o.state.as_mut().unwrap().y_m = -10.0 + f64::from(i as u32) * 0.5;
                o
            })
            .collect();
        list
    })
    .await;
    wait_until("the database fills", Duration::from_secs(60), || {
        server.shared.store.failing().is_some()
    })
    .await;
    let error = server.shared.store.failing().unwrap();
    assert!(error.contains("full"), "{error}");
    let size = std::fs::metadata(dir.path().join("corridor.db"))
        .unwrap()
        .len();
    assert!(size <= 110 * 1024, "database file {size} bytes");
    // Fusion goes on: the crowd is served, cycles keep coming.
    let cycle = server.shared.world.borrow().cycle;
    tokio::time::sleep(Duration::from_millis(500)).await;
    assert!(server.shared.world.borrow().cycle > cycle);
    assert_eq!(snapshot(&ch).await.objects.len(), 40);
    // /readyz names it, /metrics counts it. Still ready (the world is served), with the storage error named.
    let http = server.http_addr.to_string();
    let ready = tokio::task::spawn_blocking(move || common::http_get(&http, "/readyz", None))
        .await
        .unwrap();
    assert_eq!(ready.status, 200, "{}", ready.body);
    let error = ready.json()["storage_error"]
        .as_str()
        .unwrap_or_default()
        .to_owned();
    assert!(error.contains("full"), "{}", ready.body);
    assert_failed_batches_counted(&server);
    server.shutdown().await.unwrap();
}

/// A node that stops sending (its stream still open) ages out: after
/// `fusion.stale_after_s` its objects leave the world and it shows as STALE;
/// when it sends again it is back.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_node_that_stops_sending_ages_out() {
    let (server, ch, _dir) = center().await;
    let node = synced_node_a(ch.clone()).await;
    let world = |ch: Channel| async move { snapshot(&ch).await.objects.len() };
    let state = |ch: Channel| async move { node_a_status(&ch).await.state };
    for seq in 1..=5 {
        node.send(node_message::Msg::ObjectList(walker(1.0, node_now(), seq)))
            .await;
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    tokio::time::sleep(Duration::from_millis(200)).await;
    assert_eq!(world(ch.clone()).await, 1);
    assert_eq!(state(ch.clone()).await, v1::NodeState::Connected as i32);

    // Silence for longer than stale_after_s (1 s).
    tokio::time::sleep(Duration::from_millis(1600)).await;
    assert_eq!(
        world(ch.clone()).await,
        0,
        "the silent node's walker is gone"
    );
    assert_eq!(state(ch.clone()).await, v1::NodeState::Stale as i32);

    node.send(node_message::Msg::ObjectList(walker(2.0, node_now(), 6)))
        .await;
    tokio::time::sleep(Duration::from_millis(300)).await;
    assert_eq!(world(ch.clone()).await, 1);
    assert_eq!(state(ch.clone()).await, v1::NodeState::Connected as i32);
    server.shutdown().await.unwrap();
}

/// A node whose clock steps 1.5 s forward while it streams (NTP setting it
/// at boot, say): the server's offset follows at the second sample taken
/// wholly after the step, although their round trips are longer than those
/// before it (the min-delay filter alone would keep the old offset until the
/// last of those left the window, 32 probes later); lists stamped by the new
/// clock are placed right, and the step is counted.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_node_clock_that_steps_is_followed_at_the_second_sample_after_it() {
    let (server, ch, _dir) = center().await;
    let mut node = synced_node_a(ch.clone()).await;
    const STEP_NS: i64 = 1_500_000_000;
    let stepped_now = || node_now() + STEP_NS;
    node.send(node_message::Msg::ObjectList(walker(1.0, node_now(), 1)))
        .await;
    node.ack_where(|a| a.highest_contiguous_sequence == 1).await;

    // The first probe after the step completes the sample of the one before
    // it, on the old clock; each later one completes a sample on the new
    // clock, their uplink 20 ms slower.
    let queued = Duration::from_millis(20);
    node.probe(1, stepped_now, queued).await;
    let before = node_a_status(&ch).await.clock_offset.unwrap();
    assert!(
        (before.offset_ns - NODE_CLOCK_BEHIND_NS).abs() < 5 * MS,
        "{before:?}"
    );
    // Until then a list stamped by the new clock reads 1.5 s in the future.
    node.send(node_message::Msg::ObjectList(walker(1.0, stepped_now(), 2)))
        .await;
    let server_message::Msg::Error(e) = node.next_non_ack().await else {
        panic!("expected the stamp refused");
    };
    assert_eq!(e.reason, v1::ErrorReason::StampOutOfRange as i32, "{e:?}");
    node.probe(1, stepped_now, queued).await;
    let held = node_a_status(&ch).await.clock_offset.unwrap();
    assert_eq!(held.offset_ns, before.offset_ns, "one sample is not a step");
    node.probe(1, stepped_now, queued).await;
    let offset = node_a_status(&ch).await.clock_offset.unwrap();
    // within the sample's own bound (half its round trip; the 20 ms queue
    // on one way biases it by 10 ms)
    let error_ns = (offset.offset_ns - (NODE_CLOCK_BEHIND_NS - STEP_NS)).abs();
    assert!(error_ns <= offset.uncertainty_ns + MS, "{offset:?}");
    assert_eq!(offset.steps, 1);

    // A walker at 1 m/s, each list 100 ms old, stamped by the new clock.
    let t0 = now();
    let truth_x = |t_ns: i64| 2.0 + (t_ns - t0) as f64 * 1e-9;
    for seq in 3..=8 {
        let capture = now() - 100 * MS;
        let list = walker(
            truth_x(capture),
            capture - NODE_CLOCK_BEHIND_NS + STEP_NS,
            seq,
        );
        node.send(node_message::Msg::ObjectList(list)).await;
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let ack = node.ack_where(|a| a.highest_contiguous_sequence == 8).await;
    assert_eq!(ack.lists_rejected, 1, "{ack:?}");
    tokio::time::sleep(Duration::from_millis(100)).await;
    let snap = snapshot(&ch).await;
    assert_eq!(snap.objects.len(), 1, "{snap:#?}");
    let x = snap.objects[0].state.unwrap().x_m;
    let expected = truth_x(snap.stamp_unix_ns);
    assert!(
        (x - expected).abs() < 0.03,
        "served at {x:.3}, the walker is at {expected:.3}"
    );
    assert_metrics_have(
        &server,
        &["corridor_node_clock_steps_total{node=\"node-a\"} 1"],
    );
    server.shutdown().await.unwrap();
}

/// A node that reports one body twice (a second track 0.15 m behind the
/// first, as a fragment of a body gives) serves one object, and `/metrics`
/// counts the duplicate left out; a person 0.6 m away in the same list is
/// a second object.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_nodes_two_tracks_of_one_body_are_one_object_and_counted() {
    let (server, ch, _dir) = center().await;
    stream_at_10_hz(ch.clone(), |seq| {
        let mut list = walker(1.0, node_now(), seq);
        let body = list.objects[0].clone();
        list.objects.push(moved(&body, 18, -0.15, 0.0));
        list.objects.push(moved(&body, 19, 0.0, 0.6));
        list
    })
    .await;
    let shared = server.shared.clone();
    let duplicates = move || {
        corridor_server::metrics::render(&shared)
            .lines()
            .find_map(|l| l.strip_prefix("corridor_fusion_duplicate_objects_total "))
            .and_then(|v| v.parse::<u64>().ok())
            .unwrap_or(0)
    };
    wait_until("a duplicate counted", Duration::from_secs(10), || {
        duplicates() >= 3
    })
    .await;
    let world = snapshot(&ch).await;
    let mut ys: Vec<f64> = world
        .objects
        .iter()
        .map(|o| o.state.unwrap_or_default().y_m)
        .collect();
    ys.sort_by(f64::total_cmp);
    assert_eq!(ys.len(), 2, "{world:?}");
    assert!(
        (ys[0] - 1.0).abs() < 0.05 && (ys[1] - 1.6).abs() < 0.05,
        "{ys:?}"
    );
    server.shutdown().await.unwrap();
}
