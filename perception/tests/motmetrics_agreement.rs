//! corridor's metrics equal py-motmetrics' on the committed fixtures
//! (`tests/fixtures/metrics/`), to 1e-9.
//!
//! The reference values are committed (`reference.json`) so that a plain
//! `cargo test` checks them; under `scripts/test` (which sets
//! `CORRIDOR_PYTHON`) and in CI, py-motmetrics recomputes them from the same
//! CSV files and both must agree.

use std::path::{Path, PathBuf};
use std::process::Command;

use corridor_perception::metrics::{Summary, evaluate_tables, parse_frame_table};
use serde_json::Value;

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/fixtures/metrics")
}

fn ours(dir: &Path, gate_m: f64) -> Summary {
    let read = |f: &str| parse_frame_table(&std::fs::read_to_string(dir.join(f)).unwrap()).unwrap();
    evaluate_tables(gate_m, &read("gt.csv"), &read("hyp.csv")).unwrap()
}

fn compare(reference: &Value, source: &str) {
    let gate_m = reference["gate_m"].as_f64().unwrap();
    let fixtures_in_ref = reference["fixtures"].as_object().unwrap();
    assert!(fixtures_in_ref.len() >= 5, "{source}: too few fixtures");
    for (name, want) in fixtures_in_ref {
        let got = serde_json::to_value(ours(&fixtures().join(name), gate_m)).unwrap();
        for (key, w) in want.as_object().unwrap() {
            let g = &got[key];
            match (w.as_f64(), g.as_f64()) {
                (Some(w), Some(g)) => assert!(
                    (w - g).abs() <= 1e-9,
                    "{source}: fixture {name}, {key}: py-motmetrics {w}, corridor {g}"
                ),
                // NaN (0/0) is null on both sides.
                _ => assert_eq!(w, g, "{source}: fixture {name}, {key}"),
            }
        }
    }
}

#[test]
fn metrics_equal_committed_py_motmetrics_reference() {
    let text = std::fs::read_to_string(fixtures().join("reference.json")).unwrap();
    compare(&serde_json::from_str(&text).unwrap(), "reference.json");
}

#[test]
fn metrics_equal_py_motmetrics_recomputed_now() {
    let python = std::env::var("CORRIDOR_PYTHON").ok();
    let Some(python) = python else {
        assert!(
            std::env::var_os("CI").is_none(),
            "CI must recompute the py-motmetrics reference: run scripts/test (sets CORRIDOR_PYTHON)"
        );
        eprintln!("CORRIDOR_PYTHON not set: py-motmetrics not rerun (scripts/test sets it)");
        return;
    };
    let script =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../scripts/crosscheck/motmetrics_reference.py");
    let out = Command::new(python)
        .arg(script)
        .arg("reference")
        .arg(fixtures())
        .output()
        .expect("python runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    compare(
        &serde_json::from_slice(&out.stdout).unwrap(),
        "py-motmetrics now",
    );
}
