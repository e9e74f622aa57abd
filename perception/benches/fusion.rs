//! One center fusion cycle (prediction, association, covariance
//! intersection, global ids) against nodes × objects.
//! `cargo bench -p corridor-perception --bench fusion`
//!
//! The workload: nodes 8 m apart along a corridor, each tracking the 30
//! people nearest to it, so neighbouring nodes share about a third of their
//! objects; lists are 100–200 ms old, each node's estimates off by a few cm.

use std::hint::black_box;

use corridor_perception::fusion::{Fuser, FusionConfig};
use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};

#[path = "common/fusion_workload.rs"]
mod workload;
use workload::{OBJECTS_PER_NODE, lists};

fn fusion_cycle(c: &mut Criterion) {
    let mut group = c.benchmark_group("fusion-cycle");
    for nodes in [2, 8, 16, 32, 64] {
        let input = lists(nodes, 7);
        let mut fuser = Fuser::new(FusionConfig::default());
        for l in &input {
            fuser.offer(l.clone());
        }
        // warm: global tracks exist, as in steady state
        fuser.fuse(1_000_000_000);
        let mut t = 1_000_000_000;
        group.bench_with_input(
            BenchmarkId::new(format!("{OBJECTS_PER_NODE}-objects-per-node"), nodes),
            &nodes,
            |b, _| {
                b.iter(|| {
                    t += 1_000;
                    black_box(fuser.fuse(t));
                });
            },
        );
    }
    group.finish();
}

criterion_group!(benches, fusion_cycle);
criterion_main!(benches);
