//! Clustering time against the number of points, scan-pattern vs DBSCAN, on
//! simulated scans (an os64 scan of the nine-people hall, the first N returns
//! in firing order, i.e. a contiguous sector), plus the whole per-frame local
//! pipeline (ROI, clustering, candidates) on a helios32 scan.
//! `cargo bench -p corridor-sim --bench cluster`

use std::hint::black_box;

use corridor_perception::cluster::{DbscanParams, ScanPatternParams, dbscan, scan_pattern};
use corridor_perception::geometry::Vec3;
use corridor_perception::pipeline::{LocalConfig, LocalPipeline};
use corridor_sim::eval::{learn_roi, scan_point};
use corridor_sim::lidar::{LidarNoise, LidarRig};
use corridor_sim::render::{RenderOptions, Renderer};
use corridor_sim::rng::Rng;
use corridor_sim::scenario::{ScenarioSpec, Scene};
use corridor_sim::site::Site;
use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};

fn clustering(c: &mut Criterion) {
    let mut site = Site::hospital_hall();
    site.nodes[0].lidar = "os64".into();
    let scene = Scene::build(site.clone(), ScenarioSpec::named("nine-people", 1).unwrap()).unwrap();
    let rig = LidarRig::new(&site, &site.nodes[0]);
    let scan = rig.scan(
        &scene.parts_at(3.0),
        &LidarNoise::default(),
        &mut Rng::new(1),
    );
    let points: Vec<_> = scan.iter().map(scan_point).collect();
    let mut group = c.benchmark_group("clustering");
    group.sample_size(10);
    for n in [10_000, 30_000, 60_000, 120_000] {
        let n = n.min(points.len());
        let pts = &points[..n];
        let xyz: Vec<Vec3> = pts.iter().map(|p| p.position).collect();
        group.bench_with_input(BenchmarkId::new("scan-pattern", n), &n, |b, _| {
            b.iter(|| {
                black_box(scan_pattern(
                    pts,
                    &rig.geometry,
                    &ScanPatternParams::default(),
                ))
            });
        });
        group.bench_with_input(BenchmarkId::new("dbscan(0.3,4)", n), &n, |b, _| {
            b.iter(|| black_box(dbscan(&xyz, DbscanParams::DBSCAN1)));
        });
    }
    group.finish();

    // The whole local pipeline on the default helios32 node.
    let site = Site::hospital_hall();
    let scene = Scene::build(site.clone(), ScenarioSpec::named("nine-people", 1).unwrap()).unwrap();
    let renderer = Renderer::new(scene, RenderOptions::default());
    let rig = renderer.rig(0);
    let pipeline = LocalPipeline {
        geometry: rig.geometry.clone(),
        lidar_to_map: rig.lidar_to_map,
        roi: learn_roi(&site, rig, 10, 1).unwrap(),
        config: LocalConfig::default(),
    };
    let frame: Vec<_> = renderer
        .node_frame(0, 30)
        .points
        .iter()
        .map(scan_point)
        .collect();
    c.bench_function(
        "local pipeline, helios32 nine-people (ROI + scan-pattern + candidates)",
        |b| {
            b.iter(|| black_box(pipeline.process(&frame)));
        },
    );
    let xyz: Vec<Vec3> = frame.iter().map(|p| p.position).collect();
    let mut g = c.benchmark_group("full helios32 scan, no ROI");
    g.sample_size(10);
    g.bench_function("scan-pattern", |b| {
        b.iter(|| {
            black_box(scan_pattern(
                &frame,
                &rig.geometry,
                &ScanPatternParams::default(),
            ))
        });
    });
    g.bench_function("dbscan(0.3,4)", |b| {
        b.iter(|| black_box(dbscan(&xyz, DbscanParams::DBSCAN1)))
    });
    g.finish();
}

criterion_group!(benches, clustering);
criterion_main!(benches);
