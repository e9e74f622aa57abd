//! One helios32 scan of the nine-people scene, single-threaded.
//! `cargo bench -p corridor-sim --bench scan`

use std::hint::black_box;

use corridor_sim::lidar::{LidarNoise, LidarRig};
use corridor_sim::rng::Rng;
use corridor_sim::scenario::{ScenarioSpec, Scene};
use corridor_sim::site::Site;
use criterion::{Criterion, criterion_group, criterion_main};

fn scan(c: &mut Criterion) {
    let scene = Scene::build(
        Site::hospital_hall(),
        ScenarioSpec::named("nine-people", 1).unwrap(),
    )
    .unwrap();
    let rig = LidarRig::new(&scene.site, &scene.site.nodes[0]);
    let noise = LidarNoise::default();
    let mut t = 0.0;
    c.bench_function("helios32 scan, nine-people", |b| {
        b.iter(|| {
            t += 0.1;
            let parts = scene.parts_at(t);
            let mut rng = Rng::derive(1, &[0, (t * 10.0) as u64]);
            black_box(rig.scan(&parts, &noise, &mut rng))
        });
    });
    c.bench_function("helios32 rig build (static cast, once per node)", |b| {
        b.iter(|| black_box(LidarRig::new(&scene.site, &scene.site.nodes[0])));
    });
}

criterion_group!(benches, scan);
criterion_main!(benches);
