//! A fixed number of fusion cycles on the fusion bench's workload, for
//! counts that do not depend on how busy the machine is:
//!
//! ```sh
//! cargo build --release -p corridor-perception --example fusion_cycles
//! valgrind --tool=callgrind --callgrind-out-file=/dev/null target/release/examples/fusion_cycles 64 100
//! valgrind --tool=callgrind --callgrind-out-file=/dev/null target/release/examples/fusion_cycles 64 0
//! ```
//!
//! (the difference of the two "Collected" counts over 100 is one cycle's
//! instructions). Arguments: nodes, cycles, and optionally the fusion's
//! `min_separation_m` (0 turns the duplicate check off); prints the wall
//! time per cycle.

use std::hint::black_box;

use corridor_perception::fusion::{Fuser, FusionConfig};

#[path = "../benches/common/fusion_workload.rs"]
mod workload;

fn main() {
    const USAGE: &str = "usage: fusion_cycles NODES CYCLES [MIN_SEPARATION_M]";
    let args: Vec<f64> = std::env::args()
        .skip(1)
        .map(|a| a.parse().expect(USAGE))
        .collect();
    let (nodes, cycles, min_separation_m) = match args[..] {
        [n, c] => (
            n as usize,
            c as usize,
            FusionConfig::default().min_separation_m,
        ),
        [n, c, m] => (n as usize, c as usize, m),
        _ => panic!("{USAGE}"),
    };
    let mut fuser = Fuser::new(FusionConfig {
        min_separation_m,
        ..FusionConfig::default()
    });
    for l in workload::lists(nodes, 7) {
        fuser.offer(l);
    }
    // warm: global tracks exist, as in steady state (as the bench)
    fuser.fuse(1_000_000_000);
    let mut t = 1_000_000_000;
    let start = std::time::Instant::now();
    for _ in 0..cycles {
        t += 1_000;
        black_box(fuser.fuse(t));
    }
    let per_cycle_us = start.elapsed().as_secs_f64() * 1e6 / cycles.max(1) as f64;
    println!(
        "{nodes} nodes x {} objects: {per_cycle_us:.1} us per cycle",
        workload::OBJECTS_PER_NODE
    );
}
