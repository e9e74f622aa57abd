//! The three users of corridor against one live `corridor demo` (server +
//! two edge agents, real gRPC and HTTP on loopback, a real SQLite file):
//!
//! - robot developers: the Python client examples (stubs generated from
//!   `proto/` by grpcio-tools), gRPC discovered by reflection from Python,
//!   and `corridor watch`;
//! - dashboard users: the REST API (agreeing with gRPC), `/metrics` parsed
//!   by Prometheus' own parser, the event stream, and the dashboard in
//!   headless Chromium;
//! - operators: `occupancy_report.py` and the occupancy endpoints.

mod common;

use std::ffi::OsStr;
use std::io::{BufRead as _, Write as _};
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use common::{Demo, HttpResponse, repo_root};
use corridor_proto::v1;
use corridor_proto::v1::world_state_client::WorldStateClient;
use serde_json::Value;

/// The HTTP side of the demo, called as its operator.
struct Api {
    addr: String,
    token: String,
}

impl Api {
    fn get(&self, path: &str) -> HttpResponse {
        common::http_get(&self.addr, path, Some(&self.token))
    }

    fn get_as(&self, path: &str, token: Option<&str>) -> HttpResponse {
        common::http_get(&self.addr, path, token)
    }
}

/// Polls `path` until `ok` holds for its answer.
fn wait_for(
    api: &Api,
    path: &str,
    wait: Duration,
    ok: impl Fn(&HttpResponse) -> bool,
) -> HttpResponse {
    let until = Instant::now() + wait;
    loop {
        let r = api.get(path);
        if ok(&r) {
            return r;
        }
        assert!(Instant::now() < until, "{path} never became ready: {r:?}");
        std::thread::sleep(Duration::from_millis(250));
    }
}

fn assert_error(r: &HttpResponse, status: u16, code: &str, says: &str) {
    assert_eq!(r.status, status, "{r:?}");
    assert_eq!(
        r.header("content-type"),
        Some("application/json"),
        "errors are JSON: {r:?}"
    );
    let e = r.json();
    assert_eq!(e["code"], code, "{e}");
    assert!(e["message"].as_str().unwrap().contains(says), "{e}");
}

#[test]
fn robots_dashboard_users_and_operators_against_a_live_demo() {
    let dir = tempfile::tempdir().unwrap();
    let demo = Demo::start(
        &dir.path().join("data"),
        &["--duration", "300", "--status-every", "60"],
    );
    let api = Api {
        addr: demo.http_addr.clone(),
        token: demo.operator_token.clone(),
    };
    let robot = demo.robot_token.as_str();

    // Health first: live at once, ready after the first fusion cycle.
    let h = api.get("/healthz");
    assert_eq!(h.status, 200, "{h:?}");
    wait_for(&api, "/readyz", Duration::from_secs(20), |r| {
        r.status == 200
    });
    // People confirmed in the world.
    wait_for(
        &api,
        "/api/v1/world?class=person",
        Duration::from_secs(60),
        |r| r.status == 200 && r.json()["objects"].as_array().is_some_and(|o| o.len() >= 3),
    );
    // ... counted in the zone by the 1 Hz occupancy sampler, and a few
    // seconds of history stored.
    wait_for(&api, "/api/v1/zones", Duration::from_secs(30), |r| {
        r.status == 200 && r.json()["zones"][0]["occupancy"]["total"].as_u64() >= Some(3)
    });
    std::thread::sleep(Duration::from_secs(3));

    access_by_role(&api, robot);
    rest_api(&api, &demo.grpc_addr, robot, dir.path());
    metrics(&api, dir.path());
    event_stream(&api, robot);
    rust_watch(&demo.grpc_addr, robot);
    python_clients(&demo.grpc_addr, robot, &api.token, dir.path());
    dashboard_in_a_browser(&api);
}

/// Who may read what over REST (gRPC shares the check: REST calls it).
fn access_by_role(api: &Api, robot: &str) {
    // Open: liveness, readiness, the API's description, the page itself.
    for path in [
        "/healthz",
        "/readyz",
        "/api/v1/openapi.json",
        "/",
        "/assets/app.js",
    ] {
        assert_eq!(api.get_as(path, None).status, 200, "{path}");
    }
    // A token is needed for data ...
    let none = api.get_as("/api/v1/world", None);
    assert_error(&none, 401, "UNAUTHENTICATED", "client token");
    assert_error(
        &api.get_as("/api/v1/world", Some("not-a-token-we-know")),
        401,
        "UNAUTHENTICATED",
        "unknown",
    );
    // ... a robot's reads the world, nothing else ...
    assert_eq!(api.get_as("/api/v1/world", Some(robot)).status, 200);
    for path in [
        "/api/v1/zones",
        "/api/v1/zones/area-1/occupancy",
        "/api/v1/nodes",
        "/api/v1/site",
        "/api/v1/tracks/1/history",
        "/metrics",
    ] {
        assert_error(
            &api.get_as(path, Some(robot)),
            403,
            "PERMISSION_DENIED",
            "robot",
        );
    }
    // ... and an operator's everything.
    for path in ["/api/v1/zones", "/api/v1/nodes", "/api/v1/site", "/metrics"] {
        assert_eq!(api.get(path).status, 200, "{path}");
    }
}

/// The REST endpoints: bodies, filters, errors, and agreement with gRPC.
fn rest_api(api: &Api, grpc: &str, robot: &str, dir: &Path) {
    // The OpenAPI document describes every endpoint the issue lists.
    let doc = api.get("/api/v1/openapi.json").json();
    assert!(
        doc["openapi"].as_str().unwrap().starts_with("3."),
        "{}",
        doc["openapi"]
    );
    for p in [
        "/api/v1/world",
        "/api/v1/nodes",
        "/api/v1/zones",
        "/api/v1/zones/{id}/occupancy",
        "/api/v1/tracks/{id}/history",
        "/healthz",
        "/readyz",
        "/metrics",
    ] {
        assert!(
            doc["paths"].get(p).is_some(),
            "{p} not in the OpenAPI paths"
        );
    }

    // Nodes: both connected, delay and clock measured.
    validate_against_openapi(api, dir);

    let nodes = api.get("/api/v1/nodes").json();
    let nodes = nodes["nodes"].as_array().unwrap();
    assert_eq!(nodes.len(), 2);
    for n in nodes {
        assert_eq!(n["state"], "connected", "{n}");
        assert!(n["delay"]["count"].as_u64().unwrap() > 0, "{n}");
        // the node's perception is part of the delay
        let processing_s = n["processing"]["p50_s"].as_f64().unwrap();
        assert!(n["processing"]["count"].as_u64().unwrap() > 0, "{n}");
        assert!(
            processing_s > 0.0 && processing_s < n["delay"]["max_s"].as_f64().unwrap(),
            "{n}"
        );
        assert!(n["clock_offset"]["probes"].as_u64().unwrap() > 0, "{n}");
        assert!(n["coverage_radius_m"].as_f64().unwrap() > 0.0, "{n}");
    }
    let one = api.get("/api/v1/nodes/node-a").json();
    assert_eq!(one["id"], "node-a");

    // The world through REST equals gRPC's answer for the same fusion cycle,
    // instant and filter (up to JSON's round trip of f64, which is exact).
    let rt = tokio::runtime::Runtime::new().unwrap();
    let channel = rt
        .block_on(
            tonic::transport::Endpoint::from_shared(format!("http://{grpc}"))
                .unwrap()
                .connect(),
        )
        .unwrap();
    let bearer: tonic::metadata::MetadataValue<_> = format!("Bearer {robot}").parse().unwrap();
    let mut client =
        WorldStateClient::with_interceptor(channel, move |mut r: tonic::Request<()>| {
            r.metadata_mut().insert("authorization", bearer.clone());
            Ok(r)
        });
    let filter = v1::WorldFilter {
        region: Some(v1::Region {
            shape: Some(v1::region::Shape::Circle(v1::Circle {
                center: Some(v1::Point2 {
                    x_m: 13.0,
                    y_m: 0.0,
                }),
                radius_m: 8.0,
            })),
        }),
        classes: vec![v1::ObjectClass::Person as i32],
        ..v1::WorldFilter::default()
    };
    let mut agreed = false;
    for _ in 0..20 {
        let at = corridor_server::now_unix_ns();
        let g = rt
            .block_on(client.get_snapshot(v1::SnapshotRequest {
                filter: Some(filter.clone()),
                when: Some(v1::snapshot_request::When::PredictToUnixNs(at)),
            }))
            .unwrap()
            .into_inner();
        let r = api
            .get(&format!(
                "/api/v1/world?circle=13,0,8&class=person&at_unix_ns={at}"
            ))
            .json();
        if r["fusion_cycle"].as_u64() != Some(g.fusion_cycle) {
            continue; // a cycle ran in between: ask again
        }
        let objects = r["objects"].as_array().unwrap();
        assert_eq!(objects.len(), g.objects.len());
        for (j, o) in objects.iter().zip(&g.objects) {
            let s = o.state.unwrap();
            assert_eq!(j["id"].as_u64(), Some(o.id));
            assert_eq!(j["class"], "person");
            assert!(
                (j["x_m"].as_f64().unwrap() - s.x_m).abs() < 1e-12,
                "{j} vs {o:?}"
            );
            assert!(
                (j["y_m"].as_f64().unwrap() - s.y_m).abs() < 1e-12,
                "{j} vs {o:?}"
            );
            assert!((13.0 - s.x_m).hypot(s.y_m) <= 8.0);
        }
        assert_eq!(r["stamp_unix_ns"].as_i64(), Some(at));
        agreed = true;
        break;
    }
    assert!(
        agreed,
        "REST and gRPC never answered for the same fusion cycle"
    );

    // Trails and a track's stored history.
    let w = api.get("/api/v1/world?trail=5").json();
    let first = &w["objects"][0];
    assert!(!first["trail"].as_array().unwrap().is_empty(), "{first}");
    let id = first["id"].as_u64().unwrap();
    let h = wait_for(
        api,
        &format!("/api/v1/tracks/{id}/history?from=-10m"),
        Duration::from_secs(10),
        |r| r.status == 200 && !r.json()["samples"].as_array().unwrap().is_empty(),
    )
    .json();
    assert_eq!(h["track_id"].as_u64(), Some(id));
    assert_eq!(h["class"], first["class"]);

    // Zones: counts now, and a series over the last minutes.
    let z = api.get("/api/v1/zones").json();
    let zone = &z["zones"][0];
    assert_eq!(zone["id"], "area-1");
    assert!(zone["occupancy"]["total"].as_u64().unwrap() >= 1, "{zone}");
    let s = api
        .get("/api/v1/zones/area-1/occupancy?from=-2m&bucket=10s")
        .json();
    let buckets = s["buckets"].as_array().unwrap();
    assert_eq!(buckets.len(), 12, "2 min in 10 s buckets");
    assert!(
        buckets.iter().any(|b| b["samples"].as_u64().unwrap() > 0 && b["total"]["max"].as_u64().unwrap() >= 1),
        "{s}"
    );

    // Bad requests: JSON errors with the gRPC code, nothing served wrong.
    for (path, says) in [
        ("/api/v1/world?class=cat", "`cat`"),
        ("/api/v1/world?circle=1,nan,3", "circle"),
        ("/api/v1/world?horizon_s=60", "prediction instant"),
        ("/api/v1/world?colour=red", "colour"),
        ("/api/v1/zones/area-1/occupancy?bucket=10ms", "bucket"),
        ("/api/v1/tracks/abc/history", "abc"),
    ] {
        assert_error(&api.get(path), 400, "INVALID_ARGUMENT", says);
    }
    for (path, says) in [
        ("/api/v1/zones/nope/occupancy", "nope"),
        ("/api/v1/tracks/99999999/history", "99999999"),
        ("/api/v1/nodes/ghost", "ghost"),
        ("/api/v2/anything", "openapi.json"),
    ] {
        assert_error(&api.get(path), 404, "NOT_FOUND", says);
    }
}

/// The OpenAPI document passes openapi-spec-validator, and real answers
/// match the schemas it declares.
fn validate_against_openapi(api: &Api, dir: &Path) {
    let Some(py) = common::python() else { return };
    let mut args = vec![dir.join("openapi.json")];
    std::fs::write(&args[0], api.get("/api/v1/openapi.json").body).unwrap();
    let mut names = Vec::new();
    for (schema, path) in [
        ("World", "/api/v1/world?trail=3"),
        ("Nodes", "/api/v1/nodes"),
        ("Node", "/api/v1/nodes/node-b"),
        ("Zones", "/api/v1/zones"),
        (
            "OccupancySeries",
            "/api/v1/zones/area-1/occupancy?from=-1m&bucket=15s",
        ),
        ("Site", "/api/v1/site"),
        ("Health", "/readyz"),
        ("ErrorBody", "/api/v1/zones/nope/occupancy"),
    ] {
        let file = dir.join(format!("{schema}.json"));
        std::fs::write(&file, api.get(path).body).unwrap();
        args.push(format!("{schema}={}", file.display()).into());
        names.push(schema);
    }
    let args: Vec<&OsStr> = args.iter().map(|a| a.as_os_str()).collect();
    let r = common::crosscheck(&py, "validate_openapi.py", &args);
    assert_eq!(r["valid"], true, "{r}");
    for schema in names {
        assert_eq!(r["bodies"][schema], serde_json::json!([]), "{schema}: {r}");
    }
}

/// `/metrics`, read by the Prometheus project's own parser.
fn metrics(api: &Api, dir: &Path) {
    let r = api.get("/metrics");
    assert_eq!(r.status, 200);
    assert!(
        r.header("content-type")
            .unwrap()
            .starts_with("text/plain; version=0.0.4")
    );
    let Some(py) = common::python() else { return };
    let file = dir.join("metrics.txt");
    std::fs::write(&file, &r.body).unwrap();
    let m = common::crosscheck(&py, "parse_metrics.py", &[file.as_os_str()]);
    let samples = |family: &str| -> Vec<Value> {
        m[family]["samples"]
            .as_array()
            .unwrap_or_else(|| panic!("no family {family} in {m}"))
            .clone()
    };
    // Counters lose `_total` in the family name, as Prometheus spells them.
    assert_eq!(m["corridor_ingest_lists"]["type"], "counter");
    for node in ["node-a", "node-b"] {
        let accepted = samples("corridor_ingest_lists")
            .into_iter()
            .find(|s| s[1]["node"] == node && s[1]["result"] == "accepted")
            .unwrap();
        assert!(accepted[2].as_f64().unwrap() > 10.0, "{accepted}");
        let delay = samples("corridor_node_delay_seconds")
            .into_iter()
            .find(|s| s[1]["node"] == node && s[1]["stat"] == "p99")
            .unwrap();
        assert!(delay[2].as_f64().unwrap() > 0.0, "{delay}");
        let processing = samples("corridor_node_processing_seconds")
            .into_iter()
            .find(|s| s[1]["node"] == node && s[1]["stat"] == "p50")
            .unwrap();
        assert!(processing[2].as_f64().unwrap() > 0.0, "{processing}");
    }
    assert_eq!(m["corridor_fusion_cycle_seconds"]["type"], "histogram");
    let count = samples("corridor_fusion_cycle_seconds")
        .into_iter()
        .find(|s| s[0] == "corridor_fusion_cycle_seconds_count")
        .unwrap();
    assert!(count[2].as_f64().unwrap() > 10.0, "{count}");
    assert_eq!(m["corridor_fusion_duplicate_objects"]["type"], "counter");
    // one unlabelled sample, a count (what it counts: tests/server.rs)
    let duplicates = samples("corridor_fusion_duplicate_objects");
    assert_eq!(duplicates.len(), 1, "{duplicates:?}");
    let count = duplicates[0][2].as_f64().unwrap();
    assert!(count >= 0.0 && count.fract() == 0.0, "{duplicates:?}");
    // access_by_role ran first: its refusals are counted.
    let refused = |reason: &str| {
        samples("corridor_client_refusals")
            .into_iter()
            .find(|s| s[1]["reason"] == reason)
            .unwrap()[2]
            .as_f64()
            .unwrap()
    };
    assert!(
        refused("unauthenticated") >= 2.0 && refused("permission_denied") >= 6.0,
        "{m}"
    );
    for family in [
        "corridor_subscribers",
        "corridor_subscriber_skipped_snapshots",
        "corridor_storage_queue_depth",
        "corridor_storage_dropped_batches",
        "corridor_world_objects",
        "corridor_node_clock_offset_seconds",
    ] {
        assert!(!samples(family).is_empty(), "{family}");
    }
}

/// The server-sent event stream the dashboard lives on: snapshots arrive
/// at the asked rate, and the subscription is counted while open.
fn event_stream(api: &Api, robot: &str) {
    let http = api.addr.as_str();
    let mut s = std::net::TcpStream::connect(http).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    write!(
        s,
        "GET /api/v1/world/stream?class=person&rate_hz=4&trail=3&access_token={robot} HTTP/1.1\r\nHost: {http}\r\n\r\n"
    )
    .unwrap();
    let mut reader = std::io::BufReader::new(s);
    let mut status = String::new();
    reader.read_line(&mut status).unwrap();
    assert!(status.contains(" 200 "), "{status}");
    let mut snapshots = Vec::new();
    let started = Instant::now();
    let mut line = String::new();
    while snapshots.len() < 4 {
        line.clear();
        reader.read_line(&mut line).expect("events keep coming");
        if let Some(data) = line.strip_prefix("data: ") {
            let v: Value = serde_json::from_str(data.trim()).unwrap();
            snapshots.push(v);
        }
    }
    let elapsed = started.elapsed();
    assert!(
        elapsed >= Duration::from_millis(500),
        "4 Hz at most: {elapsed:?}"
    );
    let cycles: Vec<u64> = snapshots
        .iter()
        .map(|s| s["fusion_cycle"].as_u64().unwrap())
        .collect();
    assert!(cycles.windows(2).all(|w| w[1] > w[0]), "{cycles:?}");
    for s in &snapshots {
        for o in s["objects"].as_array().unwrap() {
            assert_eq!(o["class"], "person");
        }
    }
    let m = api.get("/metrics").body;
    let open: u64 = m
        .lines()
        .find_map(|l| l.strip_prefix("corridor_subscribers "))
        .unwrap()
        .parse()
        .unwrap();
    assert!(open >= 1, "the open stream is counted: {open}");
}

/// `corridor watch`: the Rust example client.
fn rust_watch(grpc: &str, robot: &str) {
    let out = common::succeeds(
        common::corridor()
            .args([
                "watch",
                "--server",
                &format!("http://{grpc}"),
                "--token",
                robot,
            ])
            .args([
                "--region",
                "13,0,20",
                "--classes",
                "person",
                "--count",
                "3",
                "--rate-hz",
                "5",
            ]),
    );
    let text = String::from_utf8_lossy(&out.stdout);
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 4, "one `now` and three `live` lines: {text}");
    assert!(lines[0].starts_with("now "), "{text}");
    assert!(lines[1..].iter().all(|l| l.starts_with("live ")), "{text}");
    assert!(text.contains("person#"), "{text}");
    assert!(!text.contains("bed#"), "{text}");

    let out = common::corridor()
        .args([
            "watch",
            "--server",
            &format!("http://{grpc}"),
            "--region",
            "1,2",
        ])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("x_m,y_m,radius_m"));
}

fn python_script(py: &Path, stubs: &Path, script: &Path, args: &[&str]) -> std::process::Output {
    let path = std::env::join_paths([stubs, &repo_root().join("clients/python")]).unwrap();
    Command::new(py)
        .arg(script)
        .args(args)
        .env("PYTHONPATH", path)
        .output()
        .expect("python runs")
}

/// The Python package and its examples, and reflection from Python.
fn python_clients(grpc: &str, robot: &str, operator: &str, dir: &Path) {
    let Some(py) = common::python() else { return };
    let stubs = dir.join("stubs");
    let clients = repo_root().join("clients/python");
    common::succeeds(
        Command::new(&py)
            .arg(clients.join("generate.py"))
            .arg("--out")
            .arg(&stubs),
    );
    assert!(stubs.join("corridor/v1/world_pb2_grpc.py").exists());

    // A bed at the hall's centre asks who is within 6 m, then subscribes.
    let out = python_script(
        &py,
        &stubs,
        &clients.join("examples/nearby.py"),
        &[
            "--server", grpc, "--token", robot, "--pose", "13,0", "--radius", "6", "--count", "3",
        ],
    );
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let heads: Vec<&str> = text
        .lines()
        .filter(|l| l.contains(" within 6 m of (13.00, 0.00)"))
        .collect();
    assert_eq!(
        heads.len(),
        4,
        "the answer for now and three updates: {text}"
    );
    assert!(text.lines().next().unwrap().starts_with("now:"), "{text}");
    for l in text
        .lines()
        .filter(|l| l.trim_start().starts_with("person #"))
    {
        let away: f64 = l
            .split(", ")
            .find_map(|part| part.strip_suffix(" m away"))
            .unwrap_or_else(|| panic!("no distance in {l}"))
            .parse()
            .unwrap();
        assert!(away <= 6.0, "{l}");
    }

    // Follow a tracked bed? None in this scene: a clear refusal.
    let out = python_script(
        &py,
        &stubs,
        &clients.join("examples/nearby.py"),
        &["--server", grpc, "--token", robot, "--bed", "424242"],
    );
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("no track #424242"));

    // The operator's report over the last two minutes.
    let out = python_script(
        &py,
        &stubs,
        &clients.join("examples/occupancy_report.py"),
        &[
            "--server", grpc, "--token", operator, "--from", "-2m", "--bucket", "20s",
        ],
    );
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(text.starts_with("zone area-1 (walkable area 1)"), "{text}");
    let rows: Vec<&str> = text.lines().skip(2).collect();
    assert_eq!(rows.len(), 6, "2 min in 20 s buckets: {text}");
    let csv = python_script(
        &py,
        &stubs,
        &clients.join("examples/occupancy_report.py"),
        &[
            "--server", grpc, "--token", operator, "--zone", "area-1", "--from", "-1m", "--bucket",
            "30s", "--csv",
        ],
    );
    let csv_text = String::from_utf8_lossy(&csv.stdout);
    assert!(csv.status.success());
    let data: Vec<Vec<&str>> = csv_text
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    assert_eq!(data.len(), 2, "{csv_text}");
    assert!(
        data.iter()
            .any(|r| r[2].parse::<u32>().unwrap() > 0 && r[6].parse::<f64>().unwrap() >= 1.0),
        "people were counted: {csv_text}"
    );
    let bad = python_script(
        &py,
        &stubs,
        &clients.join("examples/occupancy_report.py"),
        &["--server", grpc, "--token", operator, "--zone", "nope"],
    );
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("no zone nope"));
    // A robot's token does not open the occupancy history.
    let denied = python_script(
        &py,
        &stubs,
        &clients.join("examples/occupancy_report.py"),
        &["--server", grpc, "--token", robot],
    );
    assert!(!denied.status.success());
    assert!(String::from_utf8_lossy(&denied.stderr).contains("PERMISSION_DENIED"));

    // Reflection alone is enough to find and call the API.
    let r = common::crosscheck(
        &py,
        "reflection_client.py",
        &[OsStr::new(grpc), OsStr::new(robot)],
    );
    let services: Vec<&str> = r["services"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s.as_str().unwrap())
        .collect();
    for s in [
        "corridor.v1.WorldState",
        "corridor.v1.Fleet",
        "corridor.v1.Occupancy",
        "corridor.v1.EdgeIngest",
        "grpc.health.v1.Health",
    ] {
        assert!(services.contains(&s), "{s} not discoverable: {services:?}");
    }
    let world_methods = r["methods"]["corridor.v1.WorldState"].as_array().unwrap();
    assert_eq!(world_methods.len(), 3, "{r}");
    assert!(r["snapshot_objects"].as_u64().unwrap() >= 1, "{r}");
    assert_eq!(
        r["snapshot_classes"],
        serde_json::json!(["OBJECT_CLASS_PERSON"]),
        "{r}"
    );
}

/// The dashboard in headless Chromium: tracks drawn, nodes and occupancy
/// shown, a screenshot kept under target/.
fn dashboard_in_a_browser(api: &Api) {
    let Some(driver) = common::browser_driver() else {
        return;
    };
    let shot = Path::new(env!("CARGO_TARGET_TMPDIR")).join("dashboard.png");
    let out = Command::new("node")
        .arg(driver.join("dashboard.mjs"))
        .arg(format!("http://{}/#token={}", api.addr, api.token))
        .arg(&shot)
        .output()
        .expect("node runs");
    assert!(
        out.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let seen: Value = serde_json::from_slice(&out.stdout).expect("JSON from dashboard.mjs");
    eprintln!("dashboard: {seen}\nscreenshot: {}", shot.display());
    assert!(seen["tracks"].as_u64().unwrap() >= 3, "{seen}");
    assert_eq!(seen["tracks"], seen["header_objects"], "{seen}");
    assert!(seen["trails"].as_u64().unwrap() >= 1, "{seen}");
    assert!(
        seen["ids_kept"].as_u64().unwrap() >= 1,
        "ids are stable: {seen}"
    );
    assert!(
        seen["cycle_advanced"].as_u64().unwrap() >= 3,
        "live: {seen}"
    );
    assert!(seen["walls"].as_u64().unwrap() >= 4, "{seen}");
    assert_eq!(seen["zones"], 1, "{seen}");
    assert_eq!(seen["nodes_drawn"], 2, "{seen}");
    assert_eq!(seen["coverage"], 2, "{seen}");
    for row in seen["node_rows"].as_array().unwrap() {
        assert_eq!(row[1], "connected", "{row}");
        let ms = |cell: &str| cell.parse::<f64>().unwrap_or_else(|_| panic!("{row}"));
        let delay = row[2].as_str().unwrap().split(" / ").map(ms);
        assert_eq!(delay.count(), 2, "delay p50 / p99 shown: {row}");
        assert!(
            ms(row[3].as_str().unwrap()) > 0.0,
            "perception shown: {row}"
        );
    }
    let occ = &seen["occupancy_rows"][0];
    assert_eq!(occ[0], "walkable area 1");
    assert!(
        occ[1].as_str().unwrap().parse::<u32>().unwrap() >= 1,
        "{occ}"
    );
    assert!(seen["chart_series"][0].as_u64().unwrap() >= 1, "{seen}");
    assert_eq!(seen["link"], "live");
    assert_eq!(
        seen["errors"],
        serde_json::json!([]),
        "no errors in the page"
    );
    let png = std::fs::read(&shot).unwrap();
    assert_eq!(&png[1..4], b"PNG");
}
