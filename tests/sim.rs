//! End-to-end tests of `corridor sim`: recordings are deterministic, hold the
//! three scenarios at 10 Hz, and open in the `mcap` Python library.

mod common;

use std::ffi::OsStr;

use common::{corridor, crosscheck, python, run_ok};

fn record(dir: &std::path::Path, name: &str, extra: &[&str]) -> std::path::PathBuf {
    let out = dir.join(name);
    let mut args: Vec<&OsStr> = vec![
        OsStr::new("sim"),
        OsStr::new("record"),
        OsStr::new("--quiet"),
    ];
    args.extend(extra.iter().map(OsStr::new));
    args.extend([OsStr::new("--out"), out.as_os_str()]);
    run_ok(&args);
    out
}

fn info(path: &std::path::Path) -> String {
    String::from_utf8(run_ok(&[OsStr::new("sim"), OsStr::new("info"), path.as_os_str()]).stdout)
        .unwrap()
}

#[test]
fn same_seed_same_bytes_other_seed_other_recording() {
    let dir = tempfile::tempdir().unwrap();
    let a = record(dir.path(), "a.mcap", &["--frames", "6", "--seed", "11"]);
    let b = record(dir.path(), "b.mcap", &["--frames", "6", "--seed", "11"]);
    let c = record(dir.path(), "c.mcap", &["--frames", "6", "--seed", "12"]);
    let (a, b, c) = (
        std::fs::read(a).unwrap(),
        std::fs::read(b).unwrap(),
        std::fs::read(c).unwrap(),
    );
    assert!(a == b, "same seed must give the same file");
    assert!(a != c, "another seed must give another scene");
}

#[test]
fn the_papers_scenarios_record_at_ten_hertz() {
    let dir = tempfile::tempdir().unwrap();
    for scenario in ["nine-people", "four-people", "three-people-bed"] {
        let f = record(
            dir.path(),
            &format!("{scenario}.mcap"),
            &["--scenario", scenario, "--frames", "11"],
        );
        let text = info(&f);
        assert!(text.contains(&format!("scenario     {scenario}")), "{text}");
        // 11 frames span exactly 1 s at 10 Hz.
        assert!(text.contains("/node-a/lidar/points"), "{text}");
        let line = text.lines().find(|l| l.contains("/ground_truth")).unwrap();
        assert!(
            line.contains("11 msgs") && line.contains("10.00 Hz"),
            "{line}"
        );
    }
}

#[test]
fn recordings_open_in_the_python_mcap_library() {
    let dir = tempfile::tempdir().unwrap();
    let gt_csv = dir.path().join("gt.csv");
    let f = record(
        dir.path(),
        "bed.mcap",
        &[
            "--scenario",
            "three-people-bed",
            "--frames",
            "8",
            "--gt-csv",
            gt_csv.to_str().unwrap(),
        ],
    );
    // The ground-truth CSV scores perfectly against itself.
    let m = run_ok(&[
        OsStr::new("metrics"),
        OsStr::new("--gt"),
        gt_csv.as_os_str(),
        OsStr::new("--hyp"),
        gt_csv.as_os_str(),
    ]);
    let text = String::from_utf8(m.stdout).unwrap();
    assert!(
        text.contains("precision  1.0000") && text.contains("IDF1       1.0000"),
        "{text}"
    );
    assert_eq!(
        std::fs::read_to_string(&gt_csv).unwrap().lines().count(),
        1 + 8 * 4
    );

    let Some(py) = python() else { return };
    let seen = crosscheck(&py, "read_mcap.py", &[f.as_os_str()]);
    let ch = &seen["channels"];
    for node in ["node-a", "node-b"] {
        assert_eq!(ch[format!("/{node}/lidar/points")]["messages"], 8);
        assert_eq!(
            ch[format!("/{node}/lidar/points")]["schema"],
            "corridor.v1.PointCloud"
        );
        assert_eq!(ch[format!("/{node}/cam0/detections")]["messages"], 8);
        assert_eq!(ch[format!("/{node}/calibration")]["messages"], 1);
    }
    assert_eq!(ch["/ground_truth"]["messages"], 8);
    assert_eq!(
        seen["ground_truth_objects"],
        8 * 4,
        "3 people + 1 bed per frame"
    );
    assert_eq!(
        seen["calibrated_nodes"],
        serde_json::json!(["node-a", "node-b"])
    );
    assert_eq!(
        seen["metadata"]["corridor.scenario"]["scenario"],
        "three-people-bed"
    );
    assert!(seen["points"].as_u64().unwrap() > 8 * 2 * 50_000);
    // What Python decoded equals what corridor reports.
    let text = info(&f);
    assert!(text.contains(&format!("messages  {}", 2 + 8 * 7)), "{text}");
}

#[test]
fn export_pcd_writes_one_scan_and_bad_requests_are_clear() {
    let dir = tempfile::tempdir().unwrap();
    let pcd = dir.path().join("scan.pcd");
    let out = run_ok(&[
        OsStr::new("sim"),
        OsStr::new("export-pcd"),
        OsStr::new("--frame"),
        OsStr::new("3"),
        OsStr::new("--node"),
        OsStr::new("node-b"),
        OsStr::new("--out"),
        pcd.as_os_str(),
    ]);
    assert!(String::from_utf8_lossy(&out.stdout).contains("of node node-b at frame 3"));
    let bytes = std::fs::read(&pcd).unwrap();
    let header = String::from_utf8_lossy(&bytes[..300]);
    assert!(header.contains("FIELDS x y z intensity ring"), "{header}");
    let points: usize = header
        .lines()
        .find_map(|l| l.strip_prefix("POINTS "))
        .unwrap()
        .parse()
        .unwrap();
    assert!(points > 50_000, "{points}");

    let bad = corridor()
        .args(["sim", "export-pcd", "--node", "node-z", "--out"])
        .arg(&pcd)
        .output()
        .unwrap();
    assert!(!bad.status.success());
    assert!(
        String::from_utf8_lossy(&bad.stderr)
            .contains("no node `node-z` in the site (nodes: node-a, node-b)")
    );
    let bad = corridor()
        .args(["sim", "record", "--scenario", "ten-people", "--out"])
        .arg(&pcd)
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&bad.stderr).contains("unknown scenario `ten-people`"));
    let bad = corridor().args(["sim", "info"]).arg(&pcd).output().unwrap();
    assert!(String::from_utf8_lossy(&bad.stderr).contains("not a readable MCAP recording"));
}

#[test]
fn plot_draws_every_ground_truth_object() {
    let dir = tempfile::tempdir().unwrap();
    let svg = dir.path().join("f.svg");
    run_ok(&[
        OsStr::new("sim"),
        OsStr::new("plot"),
        OsStr::new("--scenario"),
        OsStr::new("three-people-bed"),
        OsStr::new("--frame"),
        OsStr::new("5"),
        OsStr::new("--out"),
        svg.as_os_str(),
    ]);
    let text = std::fs::read_to_string(&svg).unwrap();
    assert!(text.starts_with("<svg") && text.trim_end().ends_with("</svg>"));
    // 4 ground-truth boxes + 2 node markers
    assert_eq!(text.matches("<polygon").count(), 4 + 2, "{}", &text[..200]);
    assert!(
        text.matches("<circle").count() > 1000,
        "LiDAR returns drawn"
    );
}

#[test]
fn eval_segmentation_prints_both_stages_and_writes_json_rows() {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("segmentation.json");
    let out = run_ok(&[
        OsStr::new("eval"),
        OsStr::new("segmentation"),
        OsStr::new("--scenario"),
        OsStr::new("three-people-bed"),
        OsStr::new("--frames"),
        OsStr::new("6"),
        OsStr::new("--quiet"),
        OsStr::new("--json"),
        json.as_os_str(),
    ]);
    let text = String::from_utf8(out.stdout).unwrap();
    for stage in ["clusters", "candidates"] {
        // two nodes x three methods
        assert_eq!(text.matches(stage).count(), 6, "{stage}:\n{text}");
    }
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let rows = v["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 2 * 3 * 2);
    for r in rows {
        for key in [
            "scenario",
            "node",
            "method",
            "stage",
            "precision",
            "recall",
            "detections_per_object",
        ] {
            assert!(r.get(key).is_some(), "{key} missing in {r}");
        }
        assert!(r["detections_per_object"].as_f64().unwrap() >= 1.0, "{r}");
    }
    // DBSCAN1's raw clusters are the more precise after the candidate stage
    for node in ["node-a", "node-b"] {
        let p = |stage: &str| {
            rows.iter()
                .find(|r| r["node"] == node && r["method"] == "dbscan1" && r["stage"] == stage)
                .unwrap()["precision"]
                .as_f64()
                .unwrap()
        };
        assert!(p("candidates") > p("clusters"), "{node}");
    }
}

#[test]
fn eval_local_prints_table_two_and_writes_json_rows() {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("local.json");
    let out = run_ok(&[
        OsStr::new("eval"),
        OsStr::new("local"),
        OsStr::new("--scenario"),
        OsStr::new("four-people"),
        OsStr::new("--frames"),
        OsStr::new("12"),
        OsStr::new("--quiet"),
        OsStr::new("--json"),
        json.as_os_str(),
    ]);
    let text = String::from_utf8(out.stdout).unwrap();
    for m in ["dbscan1", "dbscan2", "scan-pattern"] {
        assert_eq!(text.matches(m).count(), 2, "{m} once per node:\n{text}");
    }
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let rows = v["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 2 * 3);
    for r in rows {
        for key in [
            "scenario",
            "node",
            "method",
            "precision",
            "recall",
            "avg_de_m",
            "f1",
        ] {
            assert!(r.get(key).is_some(), "{key} missing in {r}");
        }
        let p = r["precision"].as_f64().unwrap();
        let rec = r["recall"].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&p) && (0.0..=1.0).contains(&rec));
        // Every method finds most people in this easy scene.
        assert!(rec > 0.3, "{r}");
    }
    // The scan-pattern method beats DBSCAN2 on F1 on both nodes.
    for node in ["node-a", "node-b"] {
        let f1 = |m: &str| {
            rows.iter()
                .find(|r| r["node"] == node && r["method"] == m)
                .unwrap()["f1"]
                .as_f64()
                .unwrap()
        };
        assert!(f1("scan-pattern") > f1("dbscan2"), "{node}");
    }
}
