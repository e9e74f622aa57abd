//! The fusion bench's workload, shared by `benches/fusion.rs` (criterion)
//! and `examples/fusion_cycles.rs` (a fixed number of cycles, for
//! instruction counts under callgrind): nodes 8 m apart along a corridor,
//! each tracking the 30 people nearest to it, so neighbouring nodes share
//! about a third of their objects, people at least 0.5 m apart; lists are
//! 100–200 ms old, each node's estimates off by a few cm.

use corridor_perception::fusion::{NodeList, NodeObject};
use corridor_perception::tracking::{N, TrackClass};

/// Objects each node tracks.
pub(crate) const OBJECTS_PER_NODE: usize = 30;

/// People's centres keep this far apart, m (the simulator's walkers keep
/// 0.5 m).
const MIN_GAP_M: f64 = 0.5;

/// A tiny deterministic generator (the bench needs no quality).
struct Lcg(u64);

impl Lcg {
    fn unit(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// The newest list of each of `nodes` nodes.
pub(crate) fn lists(nodes: usize, seed: u64) -> Vec<NodeList> {
    let mut rng = Lcg(seed);
    let spacing_m = 8.0;
    // drawn until each keeps `MIN_GAP_M` from those before (bodies do not
    // overlap; a node's two tracks closer than the fusion's
    // `min_separation_m` would be one body's duplicates)
    let mut people: Vec<(f64, f64)> = Vec::with_capacity(nodes * 20);
    while people.len() < nodes * 20 {
        let p = (
            rng.unit() * spacing_m * nodes as f64,
            rng.unit() * 6.0 - 3.0,
        );
        if people
            .iter()
            .all(|q| (p.0 - q.0).hypot(p.1 - q.1) >= MIN_GAP_M)
        {
            people.push(p);
        }
    }
    (0..nodes)
        .map(|n| {
            let x0 = spacing_m * (n as f64 + 0.5);
            let mut near: Vec<usize> = (0..people.len()).collect();
            near.sort_by(|&a, &b| {
                (people[a].0 - x0)
                    .abs()
                    .total_cmp(&(people[b].0 - x0).abs())
            });
            let age_ns = 100_000_000 + (rng.unit() * 1e8) as i64;
            let objects = near[..OBJECTS_PER_NODE]
                .iter()
                .map(|&i| {
                    let mut p = [[0.0; N]; N];
                    for (d, v) in [0.003, 0.003, 0.05, 0.04, 0.05].into_iter().enumerate() {
                        p[d][d] = v;
                    }
                    NodeObject {
                        local_id: i as u64,
                        class: TrackClass::Person,
                        state: [
                            people[i].0 + (rng.unit() - 0.5) * 0.06,
                            people[i].1 + (rng.unit() - 0.5) * 0.06,
                            rng.unit() * 6.0 - 3.0,
                            1.0,
                            0.0,
                        ],
                        covariance: p,
                        existence_probability: 0.9,
                        length_m: 0.4,
                        width_m: 0.5,
                        height_m: 1.7,
                    }
                })
                .collect();
            NodeList {
                node: n as u32,
                capture_ns: 1_000_000_000 - age_ns,
                objects,
            }
        })
        .collect()
}
