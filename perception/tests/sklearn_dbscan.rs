//! corridor's DBSCAN equals scikit-learn's on a simulated scan
//! (`tests/fixtures/dbscan/points.csv`): core/noise labels and clusters,
//! label for label.
//!
//! The reference labels are committed (`reference.json`); under
//! `scripts/test` (which sets `CORRIDOR_PYTHON`) and in CI, scikit-learn
//! recomputes them from the same CSV and both must agree.

use std::path::{Path, PathBuf};
use std::process::Command;

use corridor_perception::cluster::{DbscanParams, dbscan};
use corridor_perception::geometry::Vec3;
use serde_json::Value;

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/fixtures/dbscan")
}

fn points() -> Vec<Vec3> {
    let text = std::fs::read_to_string(fixtures().join("points.csv")).unwrap();
    text.lines()
        .skip(1)
        .map(|l| {
            let v: Vec<f64> = l.split(',').map(|x| x.parse().unwrap()).collect();
            Vec3::new(v[0], v[1], v[2])
        })
        .collect()
}

fn compare(reference: &Value, source: &str) {
    let pts = points();
    let configs = reference["configs"].as_array().unwrap();
    assert!(configs.len() >= 2);
    for c in configs {
        let params = DbscanParams {
            eps_m: c["eps_m"].as_f64().unwrap(),
            min_pts: usize::try_from(c["min_pts"].as_u64().unwrap()).unwrap(),
        };
        let want: Vec<i32> = c["labels"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| i32::try_from(v.as_i64().unwrap()).unwrap())
            .collect();
        assert_eq!(
            want.len(),
            pts.len(),
            "{source}: fixture and labels differ in length"
        );
        let got = dbscan(&pts, params);
        let wrong = got.iter().zip(&want).filter(|(g, w)| g != w).count();
        assert_eq!(
            wrong,
            0,
            "{source}: {params:?}: {wrong} of {} labels differ",
            pts.len()
        );
        // Non-trivial: several clusters and some noise.
        let clusters = want.iter().copied().max().unwrap_or(-1) + 1;
        assert!(
            clusters >= 3,
            "{source}: {params:?} gives only {clusters} clusters"
        );
    }
}

#[test]
fn dbscan_equals_committed_scikit_learn_labels() {
    let text = std::fs::read_to_string(fixtures().join("reference.json")).unwrap();
    compare(&serde_json::from_str(&text).unwrap(), "reference.json");
}

#[test]
fn dbscan_equals_scikit_learn_recomputed_now() {
    let Some(python) = std::env::var_os("CORRIDOR_PYTHON") else {
        assert!(
            std::env::var_os("CI").is_none(),
            "CI must recompute the scikit-learn reference: run scripts/test (sets CORRIDOR_PYTHON)"
        );
        eprintln!("CORRIDOR_PYTHON not set: scikit-learn not rerun (scripts/test sets it)");
        return;
    };
    let script =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../scripts/crosscheck/dbscan_reference.py");
    let out = Command::new(python)
        .arg(script)
        .arg(fixtures().join("points.csv"))
        .output()
        .expect("python runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    compare(
        &serde_json::from_slice(&out.stdout).unwrap(),
        "scikit-learn now",
    );
}
