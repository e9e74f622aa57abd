//! `corridor bench clustering`: clustering time against the number of points,
//! scan-pattern vs DBSCAN, on one simulated scan, with an SVG plot like the
//! paper's computation-time figure. (Criterion gives the statistically
//! careful numbers: `cargo bench -p corridor-sim --bench cluster`.)

use std::fmt::Write as _;
use std::time::Instant;

use corridor_perception::cluster::{
    DbscanParams, ScanPatternParams, ScanPoint, dbscan, scan_pattern,
};
use corridor_perception::geometry::Vec3;

use crate::eval::scan_point;
use crate::lidar::{LidarNoise, LidarRig};
use crate::rng::Rng;
use crate::scenario::{ScenarioSpec, Scene};
use crate::site::Site;

/// One measured size.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ClusterTiming {
    pub points: usize,
    /// Median over the repeats, milliseconds.
    pub scan_pattern_ms: f64,
    pub dbscan_ms: f64,
}

fn median_ms(repeats: usize, mut f: impl FnMut()) -> f64 {
    let mut t: Vec<f64> = (0..repeats.max(1))
        .map(|_| {
            let start = Instant::now();
            f();
            start.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    t.sort_by(f64::total_cmp);
    t[t.len() / 2]
}

/// Times both methods on the first N returns (firing order) of an `os64`
/// scan of the nine-people hall, for each N in `sizes`.
#[must_use]
pub fn clustering_timings(
    sizes: &[usize],
    repeats: usize,
    mut progress: impl FnMut(usize),
) -> Vec<ClusterTiming> {
    let mut site = Site::hospital_hall();
    site.nodes[0].lidar = "os64".into();
    let scene = Scene::build(
        site.clone(),
        ScenarioSpec::named("nine-people", 1).expect("built-in"),
    )
    .expect("built-in scene");
    let rig = LidarRig::new(&site, &site.nodes[0]);
    let scan = rig.scan(
        &scene.parts_at(3.0),
        &LidarNoise::default(),
        &mut Rng::new(1),
    );
    let points: Vec<ScanPoint> = scan.iter().map(scan_point).collect();
    let mut out = Vec::new();
    for (k, &n) in sizes.iter().enumerate() {
        let n = n.min(points.len());
        let pts = &points[..n];
        let xyz: Vec<Vec3> = pts.iter().map(|p| p.position).collect();
        let sp = median_ms(repeats, || {
            std::hint::black_box(scan_pattern(
                pts,
                &rig.geometry,
                &ScanPatternParams::default(),
            ));
        });
        let db = median_ms(repeats, || {
            std::hint::black_box(dbscan(&xyz, DbscanParams::DBSCAN1));
        });
        out.push(ClusterTiming {
            points: n,
            scan_pattern_ms: sp,
            dbscan_ms: db,
        });
        progress(k + 1);
    }
    out
}

/// A log-scale line chart of the timings.
#[must_use]
pub fn timings_svg(t: &[ClusterTiming]) -> String {
    let (w, h, m) = (680.0, 400.0, 80.0);
    let max_n = t.iter().map(|r| r.points).max().unwrap_or(1) as f64;
    let all: Vec<f64> = t
        .iter()
        .flat_map(|r| [r.scan_pattern_ms, r.dbscan_ms])
        .filter(|v| *v > 0.0)
        .collect();
    let lo = all
        .iter()
        .copied()
        .fold(f64::INFINITY, f64::min)
        .max(1e-3)
        .log10()
        .floor();
    let hi = all
        .iter()
        .copied()
        .fold(0.0, f64::max)
        .max(1e-3)
        .log10()
        .ceil()
        .max(lo + 1.0);
    let x = |n: usize| m + (w - 2.0 * m) * n as f64 / max_n;
    let y = |ms: f64| h - m - (h - 2.0 * m) * (ms.max(1e-3).log10() - lo) / (hi - lo);
    let mut s = format!(
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" font-family="sans-serif" font-size="12"><rect width="100%" height="100%" fill="white"/>"#
    );
    let _ = write!(
        s,
        r#"<text x="{}" y="20" text-anchor="middle" font-size="14">Clustering time vs points (one thread)</text>"#,
        w / 2.0
    );
    for e in (lo as i32)..=(hi as i32) {
        let yy = y(10_f64.powi(e));
        let _ = write!(
            s,
            r##"<line x1="{m}" y1="{yy:.1}" x2="{}" y2="{yy:.1}" stroke="#ddd"/><text x="{}" y="{:.1}" text-anchor="end">{} ms</text>"##,
            w - m,
            m - 6.0,
            yy + 4.0,
            10_f64.powi(e)
        );
    }
    for r in t {
        let _ = write!(
            s,
            r#"<text x="{:.1}" y="{}" text-anchor="middle">{}k</text>"#,
            x(r.points),
            h - m + 18.0,
            r.points / 1000
        );
    }
    let _ = write!(
        s,
        r#"<text x="{}" y="{}" text-anchor="middle">points per scan</text>"#,
        w / 2.0,
        h - 12.0
    );
    for (name, color, get) in [
        (
            "scan-pattern (ours)",
            "#c03",
            (|r: &ClusterTiming| r.scan_pattern_ms) as fn(&ClusterTiming) -> f64,
        ),
        ("DBSCAN eps 0.3 m, minPts 4", "#36c", |r: &ClusterTiming| {
            r.dbscan_ms
        }),
    ] {
        let pts: Vec<String> = t
            .iter()
            .map(|r| format!("{:.1},{:.1}", x(r.points), y(get(r))))
            .collect();
        let _ = write!(
            s,
            r#"<polyline points="{}" fill="none" stroke="{color}" stroke-width="2"/>"#,
            pts.join(" ")
        );
        for r in t {
            let _ = write!(
                s,
                r#"<circle cx="{:.1}" cy="{:.1}" r="3" fill="{color}"/>"#,
                x(r.points),
                y(get(r))
            );
        }
        let ly = if color == "#c03" { 44.0 } else { 62.0 };
        let _ = write!(
            s,
            r#"<rect x="{}" y="{}" width="14" height="4" fill="{color}"/><text x="{}" y="{}">{name}</text>"#,
            m + 10.0,
            ly - 6.0,
            m + 30.0,
            ly
        );
    }
    s.push_str("</svg>\n");
    s
}
