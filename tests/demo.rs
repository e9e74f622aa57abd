//! The live demo end to end: `corridor demo` (server + two edge agents over
//! real gRPC on loopback, the nine-people scene in real time) is queried
//! through gRPC while it runs, and its fused world is compared with the
//! simulator's ground truth at the snapshot instants.

use std::time::{Duration, Instant};

use corridor_perception::assignment::{CostMatrix, solve};
use corridor_proto::v1;
use corridor_proto::v1::world_state_client::WorldStateClient;
use corridor_sim::eval::{learn_roi, visible_at};
use corridor_sim::render::{RenderOptions, Renderer};
use corridor_sim::scenario::{ScenarioSpec, Scene};
use corridor_sim::site::Site;

mod common;
use common::line_starting;

/// A fused object within this of a visible person counts as that person.
const MATCH_M: f64 = 0.5;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_demo_fuses_what_the_simulator_shows() {
    let dir = tempfile::tempdir().unwrap();
    let mut demo = common::Demo::start(dir.path(), &["--duration", "16", "--status-every", "1"]);
    let lines = &demo.lines;
    let addr = format!("http://{}", demo.grpc_addr);
    let epoch: i64 = line_starting(lines, "scene epoch", Duration::from_secs(5))
        .split_whitespace()
        .nth(2)
        .unwrap()
        .parse()
        .unwrap();
    // both nodes connected and tracks confirmed
    let until = Instant::now() + Duration::from_secs(60);
    loop {
        let l = line_starting(lines, "[", until.saturating_duration_since(Instant::now()));
        if l.contains("nodes 2/2") && !l.contains("tracks  0") {
            break;
        }
    }

    // the same scene, as the agents render it
    let site = Site::hospital_hall();
    let scene = Scene::build(site.clone(), ScenarioSpec::named("nine-people", 1).unwrap()).unwrap();
    let renderer = Renderer::new(
        scene,
        RenderOptions {
            start_unix_ns: epoch,
            ..RenderOptions::default()
        },
    );
    let rois: Vec<_> = (0..site.nodes.len())
        .map(|n| learn_roi(&site, renderer.rig(n), 10, 1).unwrap())
        .collect();

    let channel = tonic::transport::Endpoint::from_shared(addr.clone())
        .unwrap()
        .connect()
        .await
        .unwrap();
    let bearer: tonic::metadata::MetadataValue<_> =
        format!("Bearer {}", demo.robot_token).parse().unwrap();
    let mut client =
        WorldStateClient::with_interceptor(channel, move |mut r: tonic::Request<()>| {
            r.metadata_mut().insert("authorization", bearer.clone());
            Ok(r)
        });
    tokio::time::sleep(Duration::from_secs(3)).await; // tracks settle
    let (mut tp, mut fp, mut misses, mut snapshots) = (0_usize, 0_usize, 0_usize, 0);
    for _ in 0..8 {
        let snap = client
            .get_snapshot(v1::SnapshotRequest::default())
            .await
            .unwrap()
            .into_inner();
        assert_eq!(snap.contributing_node_ids.len(), 2, "{snap:?}");
        let k = (snap.stamp_unix_ns / 100_000_000) as u64;
        let truth = visible_at(&renderer, &rois, k, snap.stamp_unix_ns);
        let fused: Vec<(f64, f64)> = snap
            .objects
            .iter()
            .map(|o| o.state.map(|s| (s.x_m, s.y_m)).unwrap())
            .collect();
        let costs = CostMatrix::from_fn(truth.len(), fused.len(), |i, j| {
            let d = (truth[i].x_m - fused[j].0).hypot(truth[i].y_m - fused[j].1);
            if d <= MATCH_M { d } else { f64::INFINITY }
        });
        let matched = solve(&costs).len();
        tp += matched;
        fp += fused.len() - matched;
        misses += truth.len() - matched;
        snapshots += 1;
        tokio::time::sleep(Duration::from_millis(500)).await;
    }
    let precision = tp as f64 / (tp + fp) as f64;
    let recall = tp as f64 / (tp + misses) as f64;
    eprintln!(
        "{snapshots} snapshots: tp {tp} fp {fp} fn {misses}: precision {precision:.3} recall {recall:.3}"
    );
    assert!(tp >= snapshots * 5, "people were in view: tp {tp}");
    assert!(precision >= 0.9, "precision {precision:.3}");
    assert!(recall >= 0.9, "recall {recall:.3}");

    let status = demo.child.wait().unwrap();
    assert!(status.success(), "{status:?}");
    // the status lines up to the end, each second's once
    let mut seconds = Vec::new();
    loop {
        let l = lines
            .recv_timeout(Duration::from_secs(10))
            .expect("the demo says it stopped");
        if l.starts_with("corridor demo: stopped; storage flushed") {
            break;
        }
        if let Some(stamp) = l.strip_prefix('[').and_then(|l| l.split(']').next()) {
            seconds.push(stamp.trim().to_owned());
        }
    }
    assert!(!seconds.is_empty());
    assert!(
        seconds.windows(2).all(|w| w[0] != w[1]),
        "a status line repeated: {seconds:?}"
    );
    // the history is all in the database file: no write-ahead log is left
    assert!(dir.path().join("corridor.db").exists());
    assert!(!dir.path().join("corridor.db-wal").exists());
}
