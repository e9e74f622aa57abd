//! One center fusion cycle (prediction, association, covariance
//! intersection, global ids) against nodes × objects.
//! `cargo bench -p corridor-perception --bench fusion`
//!
//! The workload: nodes 8 m apart along a corridor, each tracking the 30
//! people nearest to it, so neighbouring nodes share about a third of their
//! objects, people at least 0.5 m apart; lists are 100–200 ms old, each
//! node's estimates off by a few cm.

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

/// The same 64 × 30 cycle with and without the check for a node's
/// duplicate tracks (`FusionConfig::min_separation_m`), in one run: what
/// the check costs.
fn duplicate_check(c: &mut Criterion) {
    let mut group = c.benchmark_group("fusion-cycle-64-nodes");
    let input = lists(64, 7);
    for (name, min_separation_m) in [
        ("duplicate-check", FusionConfig::default().min_separation_m),
        ("no-duplicate-check", 0.0),
    ] {
        let mut fuser = Fuser::new(FusionConfig {
            min_separation_m,
            ..FusionConfig::default()
        });
        for l in &input {
            fuser.offer(l.clone());
        }
        assert_eq!(
            fuser.fuse(1_000_000_000).duplicates,
            0,
            "the workload has none"
        );
        let mut t = 1_000_000_000;
        group.bench_function(name, |b| {
            b.iter(|| {
                t += 1_000;
                black_box(fuser.fuse(t));
            });
        });
    }
    group.finish();
}

criterion_group!(benches, fusion_cycle, duplicate_check);
criterion_main!(benches);
