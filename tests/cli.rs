//! End-to-end tests of the `corridor` binary's command line.

mod common;

use common::corridor;

#[test]
fn api_lists_every_service_of_the_contract() {
    let out = common::succeeds(corridor().arg("api"));
    let text = String::from_utf8(out.stdout).expect("utf-8");
    for svc in corridor_proto::SERVICES {
        assert!(text.contains(svc), "{svc} missing from:\n{text}");
    }
    assert!(text.contains("Stream") && text.contains("bidirectional stream"));
    assert!(text.contains("Subscribe") && text.contains("server stream"));
}

#[test]
fn unknown_subcommand_is_a_usage_error() {
    let out = corridor().arg("no-such-command").output().expect("runs");
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("unrecognized subcommand"));
}

#[test]
fn metrics_scores_csv_files_like_py_motmetrics() {
    let fixtures = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/metrics");
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("m.json");
    let out = common::succeeds(
        corridor()
            .arg("metrics")
            .arg("--gt")
            .arg(fixtures.join("crowd/gt.csv"))
            .arg("--hyp")
            .arg(fixtures.join("crowd/hyp.csv"))
            .arg("--json")
            .arg(&json),
    );
    let text = String::from_utf8(out.stdout).unwrap();
    for label in [
        "precision",
        "recall",
        "Avg. DE",
        "MOTA",
        "MOTP",
        "IDF1",
        "ID switches",
        "FP",
        "FN",
    ] {
        assert!(text.contains(label), "{label} missing:\n{text}");
    }
    let got: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let reference: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(fixtures.join("reference.json")).unwrap())
            .unwrap();
    let want = &reference["fixtures"]["crowd"];
    for key in [
        "precision",
        "recall",
        "avg_de_m",
        "mota",
        "motp_m",
        "idf1",
        "id_switches",
        "fp",
        "fn",
    ] {
        let (g, w) = (got[key].as_f64().unwrap(), want[key].as_f64().unwrap());
        assert!((g - w).abs() < 1e-9, "{key}: {g} vs {w}");
    }
}

#[test]
fn metrics_reports_a_bad_file_with_its_line() {
    let dir = tempfile::tempdir().unwrap();
    let gt = dir.path().join("gt.csv");
    std::fs::write(&gt, "frame,id,x,y\n0,1,0,0\n1,1,inf,0\n").unwrap();
    let out = corridor()
        .args(["metrics", "--gt"])
        .arg(&gt)
        .arg("--hyp")
        .arg(&gt)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("line 3: x `inf` is not a finite number"),
        "{err}"
    );
    assert!(err.contains("gt.csv"), "{err}");
}

#[test]
fn cluster_dbscan_on_a_pcd_equals_scikit_learn() {
    let fixtures = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/dbscan");
    let csv = std::fs::read_to_string(fixtures.join("points.csv")).unwrap();
    let rows: Vec<&str> = csv.lines().skip(1).collect();
    let dir = tempfile::tempdir().unwrap();
    let pcd = dir.path().join("scan.pcd");
    let mut text = format!(
        "VERSION 0.7\nFIELDS x y z\nSIZE 8 8 8\nTYPE F F F\nCOUNT 1 1 1\nWIDTH {n}\nHEIGHT 1\nPOINTS {n}\nDATA ascii\n",
        n = rows.len()
    );
    for r in &rows {
        text.push_str(&r.replace(',', " "));
        text.push('\n');
    }
    std::fs::write(&pcd, text).unwrap();
    let labels = dir.path().join("labels.csv");
    common::succeeds(
        corridor()
            .args([
                "cluster",
                "--method",
                "dbscan",
                "--eps",
                "0.3",
                "--min-pts",
                "4",
                "--input",
            ])
            .arg(&pcd)
            .arg("--labels")
            .arg(&labels),
    );
    let got: Vec<i64> = std::fs::read_to_string(&labels)
        .unwrap()
        .lines()
        .enumerate()
        .map(|(i, l)| {
            let (idx, label) = l.split_once(',').unwrap();
            assert_eq!(idx.parse::<usize>().unwrap(), i);
            label.parse().unwrap()
        })
        .collect();
    let reference: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(fixtures.join("reference.json")).unwrap())
            .unwrap();
    let want: Vec<i64> = reference["configs"][0]["labels"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_i64().unwrap())
        .collect();
    assert_eq!(reference["configs"][0]["min_pts"], 4);
    assert_eq!(got, want);
    // Scanline needs rings: a clear error.
    let out = corridor()
        .args(["cluster", "--input"])
        .arg(&pcd)
        .arg("--labels")
        .arg(&labels)
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&out.stderr).contains("needs a `ring` field"));
}

#[test]
fn cluster_scanline_runs_on_an_exported_scan() {
    let dir = tempfile::tempdir().unwrap();
    let pcd = dir.path().join("scan.pcd");
    let labels = dir.path().join("labels.csv");
    let out = corridor()
        .args(["sim", "export-pcd", "--frame", "4", "--out"])
        .arg(&pcd)
        .output()
        .unwrap();
    assert!(out.status.success());
    let out = common::succeeds(
        corridor()
            .args(["cluster", "--input"])
            .arg(&pcd)
            .arg("--labels")
            .arg(&labels),
    );
    let summary = String::from_utf8_lossy(&out.stdout);
    assert!(summary.contains("clusters (scan-pattern)"), "{summary}");
    let n = std::fs::read_to_string(&labels).unwrap().lines().count();
    assert!(n > 50_000, "{n} labels");
}

#[test]
fn bench_clustering_writes_a_plot_and_timings() {
    let dir = tempfile::tempdir().unwrap();
    let svg = dir.path().join("t.svg");
    let json = dir.path().join("t.json");
    common::succeeds(
        corridor()
            .args([
                "bench",
                "clustering",
                "--points",
                "2000,4000",
                "--repeats",
                "1",
                "--quiet",
                "--svg",
            ])
            .arg(&svg)
            .arg("--json")
            .arg(&json),
    );
    let text = std::fs::read_to_string(&svg).unwrap();
    assert_eq!(text.matches("<polyline").count(), 2);
    let t: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let rows = t.as_array().unwrap();
    assert_eq!(rows.len(), 2);
    assert_eq!(rows[1]["points"], 4000);
    assert!(
        rows[1]["scan_pattern_ms"].as_f64().unwrap() > 0.0
            && rows[1]["dbscan_ms"].as_f64().unwrap() > 0.0
    );
}

#[test]
fn server_check_reads_a_configuration_and_starts_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let config = dir.path().join("corridor.toml");
    let good = format!(
        "[server]\ndata_dir = {data:?}\n\n[[node]]\nid = \"node-a\"\ntoken = \"a-long-secret\"\n\n\
         [[zone]]\nid = \"hall\"\npolygon = [[0.0, 0.0], [4.0, 0.0], [4.0, 3.0]]\n"
    );
    std::fs::write(&config, &good).unwrap();
    let out = common::run_ok(&[
        "server".as_ref(),
        "--config".as_ref(),
        config.as_os_str(),
        "--check".as_ref(),
    ]);
    let said = String::from_utf8_lossy(&out.stdout);
    assert!(
        said.contains(
            "corridor.toml: ok: 1 node, 1 zone, 0 walls, 0 clients; gRPC 127.0.0.1:50051"
        ) && said.contains("fusion delay-aware at 10 Hz"),
        "{said}"
    );
    assert!(
        said.contains("  warning: no [[client]] configured"),
        "what a start would warn of: {said}"
    );
    assert!(!data.exists(), "--check opens no database");
    assert!(
        said.contains("(will be created, retention 7 days)"),
        "{said}"
    );
    let left: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
    assert_eq!(left.len(), 1, "its write probe is gone: {left:?}");
    // storage a start could not use is named
    let check_with_data = |data_dir: &std::path::Path| {
        let text = good.replace(&format!("{data:?}"), &format!("{data_dir:?}"));
        std::fs::write(&config, text).unwrap();
        corridor()
            .arg("server")
            .arg("--config")
            .arg(&config)
            .arg("--check")
            .output()
            .expect("runs")
    };
    let file = dir.path().join("a-file");
    std::fs::write(&file, "not a folder").unwrap();
    for (data_dir, says) in [
        (file.clone(), "is not a directory"),
        (file.join("data"), "cannot be created: "),
    ] {
        let out = check_with_data(&data_dir);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            !out.status.success() && err.contains("storage: data_dir") && err.contains(says),
            "{data_dir:?}: {err}"
        );
    }
    std::fs::create_dir(&data).unwrap();
    let said = |out: std::process::Output| {
        assert!(out.status.success(), "{out:?}");
        String::from_utf8_lossy(&out.stdout).into_owned()
    };
    assert!(said(check_with_data(&data)).contains("(a new database, "));
    std::fs::create_dir(data.join("corridor.db")).unwrap();
    let out = check_with_data(&data);
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("corridor.db is not a file"),
        "{out:?}"
    );
    std::fs::remove_dir(data.join("corridor.db")).unwrap();
    std::fs::write(data.join("corridor.db"), "").unwrap();
    assert!(said(check_with_data(&data)).contains("(exists, "));
    std::fs::write(&config, &good).unwrap();
    // the TLS files are read as a start would
    std::fs::write(
        &config,
        format!("{good}\n[tls]\ncert_pem = \"/nonexistent/server.pem\"\nkey_pem = \"/nonexistent/server.key\"\n"),
    )
    .unwrap();
    let out = corridor()
        .arg("server")
        .arg("--config")
        .arg(&config)
        .arg("--check")
        .output()
        .expect("runs");
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("tls.cert_pem /nonexistent/server.pem"),
        "{err}"
    );
}

#[test]
fn edge_check_reads_a_configuration_and_connects_to_nothing() {
    let token = ["--token".as_ref(), "a-long-secret".as_ref()];
    let out = common::run_ok(&[&["edge".as_ref(), "--check".as_ref()], &token[..]].concat());
    let said = String::from_utf8_lossy(&out.stdout);
    assert!(
        said.contains(
            "ok: node `node-a` to http://127.0.0.1:50051; simulated `nine-people` (seed 1) at 10 Hz"
        ),
        "{said}"
    );
    assert!(!said.contains("warning"), "{said}");
    let far = ["--server".as_ref(), "http://10.1.2.3:50051".as_ref()];
    let out =
        common::run_ok(&[&["edge".as_ref(), "--check".as_ref()], &token[..], &far[..]].concat());
    let said = String::from_utf8_lossy(&out.stdout);
    assert!(
        said.contains("  warning: node.server http://10.1.2.3:50051 is plain http://"),
        "{said}"
    );
    for (args, says) in [
        (
            &["--mcap", "/nonexistent/scene.mcap"][..],
            "cannot read /nonexistent/scene.mcap",
        ),
        (&["--node-id", "node-z"][..], "node-z"),
        (
            &["--scenario", "ten-people"][..],
            "unknown scenario `ten-people`",
        ),
    ] {
        let out = corridor()
            .args(["edge", "--check", "--token", "a-long-secret"])
            .args(args)
            .output()
            .expect("runs");
        assert!(!out.status.success(), "{args:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(says), "{args:?}: {err}");
    }
    // a recording is opened and its first frame decoded, as a start would
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("scene.mcap");
    common::run_ok(&[
        "sim".as_ref(),
        "record".as_ref(),
        "--quiet".as_ref(),
        "--scenario".as_ref(),
        "four-people".as_ref(),
        "--frames".as_ref(),
        "3".as_ref(),
        "--out".as_ref(),
        scene.as_os_str(),
    ]);
    let mcap = ["--mcap".as_ref(), scene.as_os_str()];
    let out = common::run_ok(
        &[
            &["edge".as_ref(), "--check".as_ref()],
            &token[..],
            &mcap[..],
        ]
        .concat(),
    );
    let said = String::from_utf8_lossy(&out.stdout);
    assert!(
        said.contains("scene.mcap (0.2 s recorded at 10 Hz; ")
            && said.contains(" returns in its first frame)"),
        "{said}"
    );
    // a recording at another rate than the trigger's, as a start refuses it
    let fast = dir.path().join("fast.mcap");
    common::run_ok(&[
        "sim".as_ref(),
        "record".as_ref(),
        "--quiet".as_ref(),
        "--frames".as_ref(),
        "3".as_ref(),
        "--rate-hz".as_ref(),
        "20".as_ref(),
        "--out".as_ref(),
        fast.as_os_str(),
    ]);
    let garbage = dir.path().join("garbage.mcap");
    std::fs::write(&garbage, b"not a recording at all").unwrap();
    let check = ["edge", "--check", "--token", "a-long-secret", "--mcap"];
    let path = |p: &std::path::Path| p.to_str().unwrap().to_owned();
    assert_refused(
        &[&check[..], &[&path(&fast)]].concat(),
        "recorded at 20.000 Hz, but trigger.rate_hz is 10",
    );
    assert_refused(&[&check[..], &[&path(&garbage)]].concat(), "garbage.mcap: ");
    assert_refused(
        &[&check[..], &[&path(&scene), "--node-id", "node-z"]].concat(),
        "no node `node-z`",
    );
}

#[test]
fn server_refuses_a_bad_configuration_with_every_key_named() {
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("corridor.toml");
    std::fs::write(
        &config,
        "[server]\nfusion_hz = -3.0\n[fusion]\ngate_m = -1.0\n",
    )
    .unwrap();
    let out = corridor()
        .arg("server")
        .arg("--config")
        .arg(&config)
        .output()
        .expect("runs");
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("corridor.toml: 2 problems")
            && err.contains("server.fusion_hz")
            && err.contains("fusion.gate_m"),
        "{err}"
    );
    let missing = corridor()
        .args(["server", "--config", "/nonexistent/corridor.toml"])
        .output()
        .expect("runs");
    let err = String::from_utf8_lossy(&missing.stderr);
    assert!(err.contains("reading /nonexistent/corridor.toml"), "{err}");
    // the cause once, not again as anyhow's chain
    assert_eq!(err.matches("os error 2").count(), 1, "{err}");
}

/// Runs `corridor args…` and asserts that it fails with `says` in its
/// stderr.
fn assert_refused(args: &[&str], says: &str) {
    let out = corridor().args(args).output().expect("runs");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains(says),
        "{args:?}: {err}"
    );
}

/// `corridor eval delay` on four-people at 150 ms with `extra` arguments:
/// (stdout, the JSON written).
fn eval_delay(extra: &[&str]) -> (String, serde_json::Value) {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("delay.json");
    let out = common::succeeds(
        corridor()
            .args([
                "eval",
                "delay",
                "--scenario",
                "four-people",
                "--delay-ms",
                "150",
            ])
            .args(extra)
            .args(["-q", "--json"])
            .arg(&json),
    );
    let v = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    (String::from_utf8_lossy(&out.stdout).into_owned(), v)
}

#[test]
#[allow(clippy::float_cmp)] // one seed: the compared values are the rows', exactly
fn eval_delay_prints_table_iii_and_writes_json_rows() {
    let dir = tempfile::tempdir().unwrap();
    let svg = dir.path().join("delay.svg");
    let (text, v) = eval_delay(&["--frames", "40", "--svg", svg.to_str().unwrap()]);
    // the picture: precision, recall and Avg. DE, a line for each method
    let picture = std::fs::read_to_string(&svg).unwrap();
    assert!(picture.starts_with("<svg") && picture.ends_with("</svg>\n"));
    assert_eq!(
        picture.matches(r#"class="series""#).count(),
        2 * 3,
        "{picture}"
    );
    assert!(
        text.contains("baseline") && text.contains("delay-aware"),
        "{text}"
    );
    let rows = v["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 2);
    for key in [
        "scenario",
        "delay_ms",
        "method",
        "precision",
        "recall",
        "avg_de_m",
        "mota",
        "idf1",
    ] {
        assert!(rows[0].get(key).is_some(), "{key}");
    }
    // under the table: is each difference beyond noise?
    assert!(text.contains("paired circular block bootstrap"), "{text}");
    let comparisons = v["comparisons"].as_array().unwrap();
    let metrics: Vec<&str> = comparisons
        .iter()
        .map(|c| c["metric"].as_str().unwrap())
        .collect();
    assert_eq!(metrics, ["precision", "recall", "avg_de_m"]);
    for c in comparisons {
        let (base, aware) = (
            c["baseline"].as_f64().unwrap(),
            c["delay_aware"].as_f64().unwrap(),
        );
        let row = |m: &str| rows.iter().find(|r| r["method"] == m).unwrap();
        let key = c["metric"].as_str().unwrap();
        assert_eq!(row("baseline")[key].as_f64().unwrap(), base);
        assert_eq!(row("delay-aware")[key].as_f64().unwrap(), aware);
        let (lo, hi) = (
            c["ci_low"].as_f64().unwrap(),
            c["ci_high"].as_f64().unwrap(),
        );
        assert!(lo <= aware - base && aware - base <= hi, "{c}");
        let verdict = c["verdict"].as_str().unwrap();
        assert!(
            ["better", "worse", "within-noise", "same"].contains(&verdict),
            "{c}"
        );
    }
    // 40 frames at 150 ms: compensation's gain in Avg. DE is far beyond noise
    assert_eq!(comparisons[2]["verdict"], "better", "{}", v["comparisons"]);
    // how it was scored and resampled travels with it
    assert_eq!(v["gate_m"], 0.5);
    assert_eq!(v["bootstrap"]["block_frames"], 30);
    assert_eq!(v["bootstrap"]["over_seeds"], false);

    // the differences drawn from the file: an interval per metric, on the
    // side of zero its verdict says
    let file = dir.path().join("delay.json");
    std::fs::write(&file, v.to_string()).unwrap();
    let drawn = dir.path().join("differences.svg");
    common::succeeds(
        corridor()
            .args(["eval", "differences"])
            .arg(&file)
            .arg("--out")
            .arg(&drawn),
    );
    let picture = std::fs::read_to_string(&drawn).unwrap();
    assert_eq!(
        picture.matches(r#"class="interval""#).count(),
        3,
        "{picture}"
    );
    assert!(
        picture.contains(r#"data-metric="avg_de_m" data-verdict="better""#),
        "{picture}"
    );
    assert!(picture.contains("delay.json, gate 0.5 m"), "{picture}");
    let rows_only = dir.path().join("rows.json");
    std::fs::write(&rows_only, serde_json::json!({ "rows": rows }).to_string()).unwrap();
    let (file, rows_only, drawn) = (
        file.to_str().unwrap(),
        rows_only.to_str().unwrap(),
        drawn.to_str().unwrap(),
    );
    assert_refused(
        &["eval", "differences", rows_only, "--out", drawn],
        "has no `comparisons`: give the --json of `corridor eval delay`",
    );
    assert_refused(
        &[
            "eval",
            "differences",
            file,
            "--out",
            drawn,
            "--label",
            "a",
            "--label",
            "b",
        ],
        "2 --label for 1 file(s)",
    );
    assert_refused(
        &[
            "eval",
            "delay",
            "--frames",
            "5",
            "-q",
            "--block-frames",
            "0",
        ],
        "--block-frames must be at least 1",
    );
}

#[test]
fn eval_delay_takes_fusion_settings_and_refuses_bad_ones() {
    let de = |extra: &[&str]| {
        let (_, v) = eval_delay(&[&["--frames", "40"], extra].concat());
        let rows = v["rows"].as_array().unwrap().clone();
        let of = |method: &str| {
            rows.iter()
                .find(|r| r["method"] == method)
                .map(|r| r["avg_de_m"].as_f64().unwrap())
                .unwrap()
        };
        (of("baseline"), of("delay-aware"))
    };
    // a velocity memory moves the compensated people less far than plain
    // CTRV does; the baseline does not predict, so it is unmoved
    let (base, aware) = de(&[]);
    let (base_memory, aware_memory) = de(&["--fusion", "person_velocity_memory_s=3"]);
    assert!(
        (base - base_memory).abs() < 1e-12,
        "{base} vs {base_memory}"
    );
    assert!(
        (aware - aware_memory).abs() > 1e-6,
        "{aware} vs {aware_memory}"
    );
    for (bad, says) in [
        (
            "person_velocity_memory_s=0",
            "fusion.person_velocity_memory_s",
        ),
        (
            "person_velocity_memory_s=inf",
            "fusion.person_velocity_memory_s",
        ),
        ("no_such_key=1", "no_such_key"),
        (
            "person.gate=1",
            "--fusion `person.gate=1`: unknown field `gate`",
        ),
        ("view_gate_m", "KEY=VALUE"),
        (
            "captured_in_larger_groups=3",
            "--fusion `captured_in_larger_groups=3`: invalid type: integer `3`, expected a boolean",
        ),
    ] {
        assert_refused(
            &["eval", "delay", "--frames", "5", "-q", "--fusion", bad],
            says,
        );
    }
}

#[test]
fn eval_delay_over_several_seeds_reports_their_mean() {
    let (text, v) = eval_delay(&["--frames", "30", "--seed", "1-2,3"]);
    assert!(text.contains("mean over seeds 1-3"), "{text}");
    assert!(text.contains("30-frame blocks within each seed"), "{text}");
    let per_seed = v["per_seed"].as_array().unwrap();
    assert_eq!(v["seeds"], serde_json::json!([1, 2, 3]));
    assert_eq!(per_seed.len(), 3);
    for (i, row) in v["rows"].as_array().unwrap().iter().enumerate() {
        for key in ["precision", "recall", "avg_de_m", "idf1"] {
            let of = |s: usize| per_seed[s]["rows"][i][key].as_f64().unwrap();
            let mean = row[key].as_f64().unwrap();
            assert!(
                (mean - (of(0) + of(1) + of(2)) / 3.0).abs() < 1e-12,
                "{key}: {mean} vs {}, {}, {}",
                of(0),
                of(1),
                of(2)
            );
        }
    }
    // the bootstrap over scenes: the same differences, its own intervals
    let (over_text, over) = eval_delay(&["--frames", "30", "--seed", "1-3", "--bootstrap-seeds"]);
    assert!(
        over_text.contains("the seeds resampled, then 30-frame blocks"),
        "{over_text}"
    );
    let comparisons = |v: &serde_json::Value| v["comparisons"].as_array().unwrap().clone();
    let (frames, scenes) = (comparisons(&v), comparisons(&over));
    assert_eq!(frames.len(), scenes.len());
    assert!(!frames.is_empty());
    for (a, b) in frames.iter().zip(&scenes) {
        assert_eq!(a["difference"], b["difference"], "{a} vs {b}");
        let (low, high) = (
            b["ci_low"].as_f64().unwrap(),
            b["ci_high"].as_f64().unwrap(),
        );
        assert!(low <= high, "{b}");
    }
    assert_ne!(frames, scenes, "resampling the seeds changes some interval");
    // drawn, each file is named by its seeds, gate and resampling
    let dir = tempfile::tempdir().unwrap();
    let (a, b, svg) = (
        dir.path().join("a.json"),
        dir.path().join("b.json"),
        dir.path().join("d.svg"),
    );
    std::fs::write(&a, v.to_string()).unwrap();
    std::fs::write(&b, over.to_string()).unwrap();
    common::succeeds(
        corridor()
            .args(["eval", "differences"])
            .args([&a, &b])
            .arg("--out")
            .arg(&svg),
    );
    let picture = std::fs::read_to_string(&svg).unwrap();
    assert!(picture.contains(">seeds 1–3, gate 0.5 m<"), "{picture}");
    assert!(
        picture.contains(">seeds 1–3, gate 0.5 m, seeds resampled<"),
        "{picture}"
    );
    for (args, says) in [
        (&["--seed", "3-1"][..], "the range 3-1 runs backwards"),
        (&["--seed", "1,2,1"], "names seed 1 twice"),
        (&["--seed", "one"], "\"one\" is not a seed"),
        (&["--seed", "0-99999"], "more than 10000 seeds"),
        (&["--bootstrap-seeds"], "give several seeds"),
    ] {
        assert_refused(
            &[&["eval", "delay", "--frames", "2", "-q"], args].concat(),
            says,
        );
    }
    assert_refused(
        &["eval", "local", "--frames", "2", "-q", "--seed", "2-1"],
        "runs backwards",
    );
}

/// `corridor eval <what> -q --json F` with `args`: the JSON's rows.
fn eval_rows(what: &str, args: &[&str]) -> Vec<serde_json::Value> {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("rows.json");
    common::succeeds(
        corridor()
            .args(["eval", what, "-q", "--json"])
            .arg(&json)
            .args(args),
    );
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    v["rows"].as_array().unwrap().clone()
}

/// The example site with a third node: every eval runs on it, the JSON
/// names it, and a bad site file is refused with what is wrong.
#[test]
fn evals_run_on_a_site_file_and_refuse_a_bad_one() {
    let example = common::repo_root().join("docs/examples/site-three-nodes.toml");
    let site = example.to_str().unwrap();
    let (text, v) = eval_delay(&["--site", site, "--frames", "30"]);
    assert!(
        text.starts_with(&format!("site {site}: 3 node(s)")),
        "{text}"
    );
    assert_eq!(v["site"], site);
    let rows = v["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 2, "{v}");
    for r in rows {
        // four people, each seen by up to three nodes, and never twice
        assert!(r["precision"].as_f64().unwrap() >= 0.95, "{r}");
        assert!(r["recall"].as_f64().unwrap() >= 0.8, "{r}");
    }
    let (_, hall) = eval_delay(&["--frames", "30"]);
    assert_eq!(hall["site"], "built-in hospital hall");
    let scenes = [
        "--scenario",
        "four-people",
        "--frames",
        "10",
        "--site",
        site,
    ];
    for what in ["local", "segmentation"] {
        let nodes: std::collections::BTreeSet<String> = eval_rows(what, &scenes)
            .iter()
            .map(|r| r["node"].as_str().unwrap().to_owned())
            .collect();
        assert_eq!(
            nodes.iter().map(String::as_str).collect::<Vec<_>>(),
            ["node-a", "node-b", "node-c"],
            "eval {what}"
        );
    }

    // no walls: an open floor, its extent the walkable area's and the node's
    let dir = tempfile::tempdir().unwrap();
    let node = "[[nodes]]\nid = \"n1\"\nx_m = 0.5\ny_m = 5\nyaw_rad = 0\n";
    let open = dir.path().join("open-floor.toml");
    let area = "walkable = [{ min = [1, 1], max = [9, 9] }]";
    std::fs::write(&open, format!("walls = []\n{area}\n{node}")).unwrap();
    let (text, _) = eval_delay(&["--site", open.to_str().unwrap(), "--frames", "5"]);
    assert!(text.contains("1 node(s)"), "{text}");
    let bad = dir.path().join("no-floor.toml");
    std::fs::write(&bad, format!("walls = []\nwalkable = []\n{node}")).unwrap();
    let bad = bad.to_str().unwrap();
    for (args, says) in [
        (vec!["eval", "delay", "--site", bad], "no walkable area"),
        (vec!["eval", "local", "--site", bad], "no-floor.toml"),
        (vec!["eval", "delay", "--site", "/no/site.toml"], "reading"),
    ] {
        assert_refused(&args, says);
    }
    let bag = [
        "--node-config",
        "n.toml",
        "--labels",
        "l.csv",
        "--site",
        site,
    ];
    for what in ["delay", "local"] {
        let args = [&["eval", what][..], &bag].concat();
        assert_refused(&args, "--site is for the simulated scenes");
    }
}

#[test]
fn evals_take_the_simulated_nodes_settings_and_refuse_bad_ones() {
    let four = ["--scenario", "four-people", "--frames", "20"];
    let silent = ["--perception", "tracker.report_min_returns=1000"];
    // a tracker that reports no track: the nodes find nobody, in every
    // Table II method and at the center
    let local = eval_rows("local", &four);
    assert!(local.iter().any(|r| r["recall"].as_f64().unwrap() > 0.5));
    for row in eval_rows("local", &[&four[..], &silent].concat()) {
        assert_eq!(row["recall"].as_f64(), Some(0.0), "{row}");
    }
    for row in eval_rows(
        "delay",
        &[&four[..], &silent, &["--delay-ms", "150"]].concat(),
    ) {
        assert_eq!(row["recall"].as_f64(), Some(0.0), "{row}");
    }
    // no merging of stacked pieces: more candidates per person before tracking
    let seg = ["--scenario", "four-people", "--frames", "10"];
    let candidates = |rows: &[serde_json::Value]| -> f64 {
        rows.iter()
            .filter(|r| r["stage"] == "candidates")
            .map(|r| r["detections_per_object"].as_f64().unwrap())
            .sum()
    };
    let merged = eval_rows("segmentation", &seg);
    let unmerged = eval_rows(
        "segmentation",
        &[&seg[..], &["--perception", "local.stack_merge_m=0"]].concat(),
    );
    assert!(candidates(&unmerged) > candidates(&merged), "{unmerged:?}");
    for (bad, says) in [
        ("local.support_radius_m=-1", "support_radius_m"),
        ("roi_learn_frames=3", "learns each node's ROI"),
        ("nosuch=1", "unknown field `nosuch`"),
        ("tracker.report_min_returns", "KEY=VALUE"),
        (
            "local.stack_merge_m=true",
            "--perception `local.stack_merge_m=true`",
        ),
        (
            "local.cluster={method=\"dbscan\",eps_m=0.5,min_pts=4}",
            "set the clustering",
        ),
    ] {
        assert_refused(
            &["eval", "local", "--frames", "2", "-q", "--perception", bad],
            says,
        );
    }
    // segmentation stops before tracking: a tracker key would do nothing
    assert_refused(
        &[
            "eval",
            "segmentation",
            "--frames",
            "2",
            "-q",
            "--perception",
            "tracker.report_min_returns=11",
        ],
        "stops before tracking",
    );
    // a recording's nodes run their own [perception] tables
    assert_refused(
        &[
            &[
                "eval",
                "delay",
                "-q",
                "--node-config",
                "a.toml",
                "--labels",
                "l.csv",
            ][..],
            &silent,
        ]
        .concat(),
        "each node's [perception] table",
    );
}

#[test]
fn edge_and_demo_refuse_bad_settings_clearly() {
    let out = corridor()
        .args(["edge", "--token", "short"])
        .output()
        .expect("runs");
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("node.token"), "{err}");

    let out = corridor()
        .args([
            "edge",
            "--token",
            "long-enough-token",
            "--as-fast-as-possible",
        ])
        .output()
        .expect("runs");
    assert_eq!(out.status.code(), Some(2), "a usage error");
    assert!(String::from_utf8_lossy(&out.stderr).contains("--mcap"));

    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("nope.mcap");
    let out = corridor()
        .args([
            "edge",
            "--token",
            "long-enough-token",
            "--server",
            "http://127.0.0.1:9",
        ])
        .arg("--mcap")
        .arg(&missing)
        .output()
        .expect("runs");
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("nope.mcap"), "{err}");

    let out = corridor()
        .args(["demo", "--duration", "0"])
        .output()
        .expect("runs");
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--duration"));
}

/// `corridor token hash` with `line` on its standard input.
fn token_hash(line: &str) -> std::process::Output {
    use std::io::Write as _;
    use std::process::Stdio;
    let mut child = corridor()
        .args(["token", "hash"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    writeln!(child.stdin.take().unwrap(), "{line}").unwrap();
    child.wait_with_output().unwrap()
}

#[test]
fn token_new_and_hash_agree() {
    let out = corridor().args(["token", "new"]).output().expect("runs");
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    let token = text
        .lines()
        .find_map(|l| l.strip_prefix("token        "))
        .expect("a token line")
        .trim()
        .to_owned();
    assert_eq!(token.len(), 64);
    let digest = text
        .lines()
        .find_map(|l| l.strip_prefix("token_sha256 \""))
        .and_then(|l| l.split('"').next())
        .expect("a digest line");
    let hashed = token_hash(&token);
    assert!(hashed.status.success());
    assert_eq!(String::from_utf8_lossy(&hashed.stdout).trim(), digest);
    // The digest is what the server accepts in place of the token.
    let config = format!("[[node]]\nid = \"n\"\ntoken_sha256 = \"{digest}\"\n");
    let c = corridor_server::config::ServerConfig::parse(&config).unwrap();
    assert!(c.nodes[0].secret().matches(&token));
    // Too short to be a token.
    let short = token_hash("short");
    assert!(!short.status.success());
    assert!(String::from_utf8_lossy(&short.stderr).contains("at least 8"));
}

#[test]
fn bench_pipeline_times_every_stage() {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("pipeline.json");
    let out = common::succeeds(
        corridor()
            .args([
                "bench",
                "pipeline",
                "-q",
                "--scenario",
                "four-people",
                "--node",
                "node-b",
                "--frames",
                "4",
            ])
            .arg("--json")
            .arg(&json),
    );
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("whole pipeline") && text.contains("target:"),
        "{text}"
    );
    let b: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    assert_eq!(
        (b["frames"].as_u64(), b["node"].as_str()),
        (Some(4), Some("node-b"))
    );
    for stage in ["lidar", "camera_fusion", "tracking", "total"] {
        assert!(b[stage]["p99_ms"].as_f64().unwrap() > 0.0, "{b}");
    }
    // a node setting, as eval takes it: one rule off, or a bad value named
    common::succeeds(
        corridor()
            .args(["bench", "pipeline", "-q", "--scenario", "three-people-bed"])
            .args(["--frames", "1", "--perception"])
            .arg("local.large.partial_side_evidence=false"),
    );
    assert_refused(
        &[
            "bench",
            "pipeline",
            "-q",
            "--frames",
            "1",
            "--perception",
            "local.large.deck_max_z_m=0.1",
        ],
        "large.deck_max_z_m must be",
    );
    let out = corridor()
        .args(["bench", "pipeline", "--scenario", "nope", "--frames", "1"])
        .output()
        .expect("runs");
    assert!(!out.status.success());
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("unknown scenario"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn bench_server_measures_storage_occupancy_and_ingest() {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("server.json");
    let args = [
        "bench",
        "server",
        "--samples",
        "600",
        "--lists",
        "20",
        "--json",
    ];
    let mut args: Vec<&std::ffi::OsStr> = args.iter().map(std::ffi::OsStr::new).collect();
    args.push(json.as_os_str());
    let out = common::run_ok(&args);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("not minute-aligned"), "{text}");
    let b: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    assert_eq!(b["samples"], 600, "{b}");
    assert_eq!(b["occupancy_rows"], 86_400, "{b}");
    for key in [
        "samples_per_s",
        "occupancy_rows_per_s",
        "occupancy_query_24h_ms",
        "occupancy_query_24h_unaligned_ms",
        "ingest_lists_per_s",
    ] {
        assert!(b[key].as_f64().unwrap() > 0.0, "{key}: {b}");
    }
    let commits = b["occupancy_commit_us"].as_array().unwrap();
    let rates: Vec<f64> = commits.iter().map(|c| c[0].as_f64().unwrap()).collect();
    assert_eq!(rates, [1.0, 10.0, 100.0], "{b}");
    assert!(commits.iter().all(|c| c[1].as_f64().unwrap() > 0.0), "{b}");
}

#[test]
fn bench_load_runs_both_servers_and_reports() {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("load.json");
    let out = common::succeeds(
        corridor()
            .args([
                "bench",
                "load",
                "--nodes",
                "2",
                "--objects",
                "5",
                "--subscribers",
                "3",
                "--duration",
                "1",
                "--sample-every-cycles",
                "2",
                "--commit-interval-s",
                "0.25",
            ])
            .arg("--json")
            .arg(&json),
    );
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("corridor / baseline server CPU"), "{text}");
    let b: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    assert_eq!(b["options"]["sample_every_cycles"], 2, "{b}");
    assert_eq!(b["options"]["commit_interval_s"], 0.25, "{b}");
    for server in ["corridor", "baseline"] {
        let r = &b[server];
        assert_eq!(r["server"], server);
        assert!(r["lists_per_s"].as_f64().unwrap() > 5.0, "{r}");
        assert!(r["snapshots_per_s"].as_f64().unwrap() > 5.0, "{r}");
        assert!(!r["rss_mb"].as_array().unwrap().is_empty(), "{r}");
        let (rss, anon) = (
            r["rss_mb"].as_array().unwrap(),
            r["rss_anon_mb"].as_array().unwrap(),
        );
        assert_eq!(anon.len(), rss.len(), "{r}");
        for (t, a) in rss.iter().zip(anon) {
            let (t, a) = (t.as_f64().unwrap(), a.as_f64().unwrap());
            assert!(a > 0.0 && a <= t, "anon {a} of {t} MB: {r}");
        }
    }
    let out = corridor()
        .args(["bench", "load", "--duration", "0"])
        .output()
        .expect("runs");
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--duration"));
}
