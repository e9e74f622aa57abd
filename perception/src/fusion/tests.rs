use super::*;
use crate::tracking::N;

const MS: i64 = 1_000_000;

fn person(local_id: u64, x: f64, y: f64, speed: f64, sd: f64) -> NodeObject {
    let mut p = [[0.0; N]; N];
    p[0][0] = sd * sd;
    p[1][1] = sd * sd;
    p[2][2] = 0.05;
    p[3][3] = 0.04;
    p[4][4] = 0.05;
    NodeObject {
        local_id,
        class: TrackClass::Person,
        state: [x, y, 0.0, speed, 0.0],
        covariance: p,
        existence_probability: 0.9,
        length_m: 0.4,
        width_m: 0.5,
        height_m: 1.7,
    }
}

fn list(node: NodeKey, capture_ns: i64, objects: Vec<NodeObject>) -> NodeList {
    NodeList {
        node,
        capture_ns,
        objects,
    }
}

#[test]
fn a_cycle_gives_what_a_fresh_copy_gives_whatever_its_buffers_held() {
    // The crowd grows and shrinks from cycle to cycle, so the kept
    // buffers (scratch) hold more or fewer old objects than a cycle
    // needs; a clone starts with none. Both must fuse the same world.
    let mut f = Fuser::new(FusionConfig::default());
    for k in 0..40_i64 {
        let t = k * 100 * MS;
        let n = 1 + (k * 7 % 12) as u64;
        let at = |i: u64| (i as f64 * 1.5, 0.2 * (k as f64 * 0.1).sin());
        let seen_by_0 = (0..n).map(|i| person(i, at(i).0, at(i).1, 1.0, 0.1));
        let seen_by_1 = (0..n)
            .filter(|i| i % 3 != 0)
            .map(|i| person(100 + i, at(i).0 + 0.05, at(i).1, 1.0, 0.1));
        f.offer(list(0, t - 20 * MS, seen_by_0.collect()));
        f.offer(list(1, t - 30 * MS, seen_by_1.collect()));
        let mut fresh = f.clone();
        assert!(fresh.scratch.world.capacity() == 0 && fresh.scratch.sources.is_empty());
        assert_eq!(f.fuse(t), fresh.fuse(t), "cycle {k}");
        assert_eq!(f.world(), fresh.world(), "cycle {k}");
        assert_eq!(f.world().len() as u64, n, "cycle {k}");
        assert!(f.scratch.sources.len() <= f.world().len());
        assert!(f.scratch.items.is_empty() && f.scratch.groups.is_empty());
    }
}

#[test]
fn two_views_join_only_within_the_view_gate() {
    // uncertain views (sd 0.4 m): the χ² gate alone would join them
    let count = |dx: f64, view_gate_m: f64| {
        let mut f = Fuser::new(FusionConfig {
            view_gate_m,
            ..FusionConfig::default()
        });
        f.offer(list(1, 0, vec![person(1, 0.0, 0.0, 0.0, 0.4)]));
        f.offer(list(2, 0, vec![person(1, dx, 0.0, 0.0, 0.4)]));
        f.fuse(0);
        f.world().len()
    };
    let gate = FusionConfig::default().view_gate_m;
    assert_eq!(count(0.3, gate), 1, "one person seen from two sides");
    assert_eq!(count(gate + 0.1, gate), 2, "two people side by side");
    assert_eq!(count(gate + 0.1, gate + 0.2), 1, "a wider gate joins them");
}

#[test]
fn a_view_whose_velocity_went_wrong_stays_with_the_object_it_has_been_part_of() {
    // Two nodes see a walker at 1 m/s along x, node 2's view 0.45 m to
    // its side; each list is fused 100 ms after its capture. In the last
    // cycle node 2's track reads 4 m/s away from node 1's view (a track
    // that jumped): predicted to the fusion instant the views are 0.86 m
    // apart, past the view gate; as captured they are 0.45 m apart.
    let objects_at_the_end = |cycles: i64| {
        let mut f = Fuser::new(FusionConfig::default());
        for k in 0..cycles {
            let t = k * 100 * MS;
            let x = 0.1 * k as f64;
            let mut two = person(21, x, 0.45, 1.0, 0.15);
            if k == cycles - 1 {
                two.state[2] = std::f64::consts::FRAC_PI_2;
                two.state[3] = 4.0;
            }
            f.offer(list(1, t - 100 * MS, vec![person(11, x, 0.0, 1.0, 0.15)]));
            f.offer(list(2, t - 100 * MS, vec![two]));
            f.fuse(t);
            if k < cycles - 1 {
                assert_eq!(f.world().len(), 1, "k = {k}: {:?}", f.world());
            }
        }
        f.world().len()
    };
    assert_eq!(objects_at_the_end(16), 1, "one object for 1.5 s stays one");
    assert_eq!(
        objects_at_the_end(6),
        2,
        "after 0.5 s the prediction decides"
    );
    assert_eq!(
        objects_at_the_end(1),
        2,
        "views with no history: two objects"
    );
}

#[test]
fn a_beds_two_views_that_part_only_once_predicted_stay_one_bed() {
    // A bed pushed at 0.75 m/s along x; node 2's track of it sits 0.75 m
    // behind node 1's and lags at 0.1 m/s. Both lists are fused 200 ms
    // after their capture, with no history: as captured the views are
    // within the gates, predicted they are 0.88 m apart, past them. A
    // third node that sees the bed as node 1 does makes the three views
    // one component, which assignment splits, unless
    // `captured_in_larger_groups` judges the lagging view as captured
    // there too.
    let objects = |class: TrackClass, nodes: u32, in_larger: bool| {
        let view = |id: u64, x: f64, speed: f64| {
            let mut o = person(id, x, 0.0, speed, 0.15);
            o.class = class;
            o.covariance[4][4] = 0.0;
            o
        };
        let mut f = Fuser::new(FusionConfig {
            captured_in_larger_groups: in_larger,
            ..FusionConfig::default()
        });
        f.offer(list(1, 0, vec![view(11, 5.0, 0.75)]));
        f.offer(list(2, 0, vec![view(21, 4.25, 0.1)]));
        if nodes == 3 {
            f.offer(list(3, 0, vec![view(31, 5.05, 0.75)]));
        }
        f.fuse(200 * MS);
        f.world().len()
    };
    for (nodes, in_larger) in [(2, false), (2, true), (3, true)] {
        let objects = |class| objects(class, nodes, in_larger);
        assert_eq!(objects(TrackClass::Bed), 1, "a bed does not swerve");
        assert_eq!(objects(TrackClass::Robot), 1);
        assert_eq!(
            objects(TrackClass::Person),
            2,
            "two walkers may part: the prediction decides"
        );
    }
    // by default assignment judges a component of three at the instant
    assert_eq!(objects(TrackClass::Bed, 3, false), 2);
}

#[test]
fn a_list_captured_150_ms_ago_is_predicted_to_now() {
    for (mode, expect_x) in [
        (Compensation::DelayAware, 2.15),
        (Compensation::Baseline, 2.0),
    ] {
        let mut f = Fuser::new(FusionConfig {
            compensation: mode,
            ..FusionConfig::default()
        });
        assert_eq!(
            f.offer(list(1, 0, vec![person(7, 2.0, 1.0, 1.0, 0.05)])),
            Offer::Accepted
        );
        let stats = f.fuse(150 * MS);
        assert_eq!((stats.fresh_nodes, stats.objects_out), (1, 1));
        let o = &f.world()[0];
        assert!(
            (o.state[0] - expect_x).abs() < 1e-9,
            "{mode:?}: {}",
            o.state[0]
        );
        if mode == Compensation::DelayAware {
            assert!(
                o.covariance[0][0] > 0.05 * 0.05,
                "prediction grows the covariance"
            );
        }
    }
}

#[test]
fn a_persons_prediction_can_remember_velocity_for_a_while_and_a_beds_keeps_it() {
    let walker = person(1, 0.0, 0.0, 1.2, 0.05);
    let x_after = |cfg: &FusionConfig, class: TrackClass, dt_s: f64| {
        cfg.predict(&walker.state, &walker.covariance, dt_s, class)
            .0[0]
    };
    // the default is plain CTRV
    let plain = FusionConfig::default();
    assert!((x_after(&plain, TrackClass::Person, 0.15) - 0.18).abs() < 1e-12);
    // v τ (1 − e^(−Δt/τ)): shorter than v Δt, by more the longer the delay
    let tau_s = 3.0;
    let cfg = FusionConfig {
        person_velocity_memory_s: Some(tau_s),
        ..plain
    };
    assert!(cfg.validate().is_ok());
    for dt_s in [0.05, 0.15, 1.0] {
        let x = x_after(&cfg, TrackClass::Person, dt_s);
        assert!((x - 1.2 * tau_s * (1.0 - (-dt_s / tau_s).exp())).abs() < 1e-12);
        assert!(x < 1.2 * dt_s && x > 1.2 * dt_s * (1.0 - dt_s / (2.0 * tau_s)));
        // retrodiction is the mirror image
        assert!((x_after(&cfg, TrackClass::Person, -dt_s) + x).abs() < 1e-12);
        // a bed or robot is driven: constant velocity
        for class in [TrackClass::Bed, TrackClass::Robot] {
            assert!((x_after(&cfg, class, dt_s) - 1.2 * dt_s).abs() < 1e-12);
        }
    }
    for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        let e = FusionConfig {
            person_velocity_memory_s: Some(bad),
            ..cfg
        }
        .validate()
        .unwrap_err();
        assert!(e.contains("fusion.person_velocity_memory_s"), "{e}");
    }
}

#[test]
fn two_nodes_seeing_one_person_give_one_object_and_a_tighter_estimate() {
    // Floors below the inputs' spreads, so the intersection shows.
    let mut f = Fuser::new(FusionConfig {
        min_position_sd_m: 0.01,
        ..FusionConfig::default()
    });
    f.offer(list(1, 0, vec![person(3, 5.00, 1.00, 1.0, 0.10)]));
    f.offer(list(2, -50 * MS, vec![person(9, 4.92, 1.04, 1.0, 0.05)]));
    // and a second person only node 2 sees
    f.fuse(100 * MS);
    assert_eq!(f.world().len(), 1);
    let o = &f.world()[0];
    assert_eq!(o.sources, vec![(1, 3), (2, 9)]);
    // node 1: 5.10, node 2 (150 ms old): 4.92 + 0.15 = 5.07, weighted to the tighter one
    assert!(
        o.state[0] > 5.07 - 1e-9 && o.state[0] < 5.10,
        "{}",
        o.state[0]
    );
    assert!((o.existence_probability - 0.99).abs() < 1e-12);
    // CI never claims more than the best input knew... but not less either
    assert!(o.covariance[0][0] <= 0.10f64.powi(2) + 1e-6);
}

#[test]
fn nearby_people_of_one_node_are_never_merged_and_far_ones_never_associate() {
    let mut f = Fuser::new(FusionConfig::default());
    f.offer(list(
        1,
        0,
        vec![
            person(1, 0.0, 0.0, 0.0, 0.05),
            person(2, 0.3, 0.0, 0.0, 0.05),
        ],
    ));
    f.offer(list(
        2,
        0,
        vec![
            person(1, 0.02, 0.0, 0.0, 0.05),
            person(2, 3.0, 0.0, 0.0, 0.05),
        ],
    ));
    f.fuse(0);
    let w = f.world();
    assert_eq!(w.len(), 3, "{w:#?}");
    assert!(w.iter().any(|o| o.sources == vec![(1, 1), (2, 1)]));
}

#[test]
fn a_person_handed_from_node_to_node_keeps_one_global_id() {
    let mut f = Fuser::new(FusionConfig::default());
    let mut ids = std::collections::BTreeSet::new();
    for k in 0..40_i64 {
        let t = k * 100 * MS;
        let x = 1.0 * k as f64 * 0.1;
        if k < 25 {
            f.offer(list(1, t, vec![person(11, x, 0.0, 1.0, 0.05)]));
        } else {
            f.forget(1);
        }
        if k >= 15 {
            // node 2's own ids: a switch at k = 32 (local id 5 -> 6)
            let local = if k < 32 { 5 } else { 6 };
            f.offer(list(2, t, vec![person(local, x + 0.03, 0.02, 1.0, 0.05)]));
        }
        f.fuse(t);
        assert_eq!(f.world().len(), 1, "k = {k}");
        ids.insert(f.world()[0].id);
    }
    assert_eq!(ids.len(), 1, "{ids:?}");
}

/// People walking along x at 1 m/s (position sd 0.2 m), at cycle `k` of
/// 100 ms: `(local id, y)` of each.
fn abreast(k: i64, which: &[(u64, f64)]) -> Vec<NodeObject> {
    let x = 0.1 * k as f64;
    which
        .iter()
        .map(|&(local, y)| person(local, x, y, 1.0, 0.2))
        .collect()
}

#[test]
fn two_people_side_by_side_stay_two_when_each_node_loses_a_different_one() {
    // Two people walk 0.67 m apart, both nodes see both for 2 s; then
    // node 1 loses the one at y = 0.67 and node 2 the one at y = 0: the
    // two views left are inside every gate (sd 0.2 m: d² ≈ 5.6 < 13.8),
    // but they were parts of two different world objects.
    let mut f = Fuser::new(FusionConfig::default());
    let y_of = |f: &Fuser, id: u64| f.world().iter().find(|o| o.id == id).map(|o| o.state[1]);
    // the ids of the person at y = 0 and of the one at y = 0.68
    let mut ids_of = (0, 0);
    for k in 0..26_i64 {
        let t = k * 100 * MS;
        // (local id, y) of what each node reports
        let both = k < 20;
        let one = if both {
            &[(11, 0.0), (12, 0.67)][..]
        } else {
            &[(11, 0.0)]
        };
        let two = if both {
            &[(21, 0.02), (22, 0.69)][..]
        } else {
            &[(22, 0.69)]
        };
        f.offer(list(1, t, abreast(k, one)));
        f.offer(list(2, t, abreast(k, two)));
        f.fuse(t);
        assert_eq!(f.world().len(), 2, "k = {k}: {:?}", f.world());
        if k == 19 {
            let (a, b) = (&f.world()[0], &f.world()[1]);
            ids_of = if a.state[1] < b.state[1] {
                (a.id, b.id)
            } else {
                (b.id, a.id)
            };
        } else if k > 19 {
            // each person keeps their id, where they are
            let (low, high) = (y_of(&f, ids_of.0), y_of(&f, ids_of.1));
            assert!(
                low.is_some_and(|y| y.abs() < 0.1),
                "k = {k}: {:?}",
                f.world()
            );
            assert!(
                high.is_some_and(|y| (y - 0.69).abs() < 0.1),
                "k = {k}: {:?}",
                f.world()
            );
        }
    }
    // Without that history the same two views are one object.
    let mut fresh = Fuser::new(FusionConfig::default());
    fresh.offer(list(1, 0, abreast(20, &[(11, 0.0)])));
    fresh.offer(list(2, 0, abreast(20, &[(22, 0.69)])));
    fresh.fuse(0);
    assert_eq!(fresh.world().len(), 1, "the gates alone join them");
}

#[test]
fn a_node_track_back_on_another_person_is_joined_by_where_it_is() {
    // Two people walk 0.67 m apart, both nodes see both for 2 s; then
    // node 1's track 11 (on the person at y = 0) goes unreported for two
    // cycles and comes back on the person at y = 0.67, whose own track 12
    // node 1 has lost. Its id says the first person, its position the
    // second: the position decides.
    let mut f = Fuser::new(FusionConfig::default());
    for k in 0..26_i64 {
        let t = k * 100 * MS;
        let one = match k {
            ..20 => &[(11, 0.0), (12, 0.67)][..],
            20 | 21 => &[(12, 0.67)][..],
            _ => &[(11, 0.67)][..],
        };
        f.offer(list(1, t, abreast(k, one)));
        f.offer(list(2, t, abreast(k, &[(21, 0.02), (22, 0.69)])));
        f.fuse(t);
        assert_eq!(f.world().len(), 2, "k = {k}: {:?}", f.world());
        if k >= 22 {
            for o in f.world() {
                let near_zero = o.state[1].abs() < 0.1;
                assert!(
                    near_zero || (o.state[1] - 0.68).abs() < 0.1,
                    "k = {k}: {:?}",
                    f.world()
                );
                assert_eq!(
                    o.sources.contains(&(1, 11)),
                    !near_zero,
                    "k = {k}: {:?}",
                    f.world()
                );
            }
        }
    }
}

#[test]
fn a_person_every_node_finds_again_keeps_the_id_of_the_track_left_behind() {
    // Both nodes' tracks stall (speed 0) while the person walks on; then
    // both drop them and start new ones 0.8 m further: outside the χ²
    // gate of the stalled global track, inside its Euclidean gate.
    let mut f = Fuser::new(FusionConfig::default());
    for node in [1, 2] {
        f.offer(list(node, 0, vec![person(3, 0.0, 0.0, 0.0, 0.05)]));
    }
    f.fuse(0);
    let id = f.world()[0].id;
    let t = 100 * MS;
    for node in [1, 2] {
        f.offer(list(node, t, vec![person(9, 0.8, 0.0, 1.2, 0.05)]));
    }
    f.fuse(t);
    assert_eq!(f.world().len(), 1);
    assert_eq!(f.world()[0].id, id);
    // a person next to a track another group kept is somebody else
    let t = 200 * MS;
    for node in [1, 2] {
        f.offer(list(
            node,
            t,
            vec![
                person(9, 0.92, 0.0, 1.2, 0.05),
                person(12, 0.92, 0.9, 1.2, 0.05),
            ],
        ));
    }
    f.fuse(t);
    let ids: Vec<u64> = f.world().iter().map(|o| o.id).collect();
    assert_eq!(ids.len(), 2);
    assert!(ids.contains(&id) && ids.iter().any(|&i| i != id), "{ids:?}");
}

/// Seed 206's case (BENCHMARKS, "A vague track's claim"): a node's ghost
/// track just ahead of a walker gets an id of its own, is dropped and
/// coasts; the node then gives the ghost's local id to the walker. The
/// walker's object has one vote for its own id and one for the ghost's, and
/// the ghost's coasting track, its covariance grown along the way it went,
/// is the nearer in Mahalanobis terms. Returns whether the walker kept
/// their id.
fn walker_keeps_id_when_a_ghosts_vague_track_claims_them(cfg: FusionConfig) -> bool {
    let mut f = Fuser::new(cfg);
    let x = |t_ms: i64| 0.8 * t_ms as f64 * 1e-3;
    let mut walker = None;
    for t_ms in (0..=1000).step_by(100) {
        let t = t_ms * MS;
        f.offer(list(1, t, vec![person(1, x(t_ms), 0.0, 0.8, 0.05)]));
        f.offer(list(
            2,
            t,
            vec![
                person(3, x(t_ms), 0.0, 0.8, 0.05),
                person(5, x(t_ms) + 0.35, 0.0, 0.8, 0.05),
            ],
        ));
        f.fuse(t);
        assert_eq!(f.world().len(), 2, "the walker and the ghost");
        walker = f
            .world()
            .iter()
            .find(|o| o.sources.contains(&(1, 1)))
            .map(|o| o.id);
    }
    for t_ms in (1100..=1500).step_by(100) {
        let t = t_ms * MS;
        f.offer(list(1, t, vec![person(1, x(t_ms), 0.0, 0.8, 0.05)]));
        f.offer(list(2, t, vec![person(3, x(t_ms), 0.0, 0.8, 0.05)]));
        f.fuse(t);
        assert_eq!(f.coasting.len(), 1, "the ghost's track coasts");
    }
    let t = 1600 * MS;
    f.offer(list(1, t, vec![person(1, x(1600), 0.0, 0.8, 0.05)]));
    f.offer(list(2, t, vec![person(5, x(1600) + 0.25, 0.0, 0.8, 0.05)]));
    f.fuse(t);
    assert_eq!(f.world().len(), 1, "{:?}", f.world());
    Some(f.world()[0].id) == walker
}

#[test]
fn a_coasting_tracks_grown_covariance_does_not_take_a_walker_from_their_own_track() {
    let cfg = FusionConfig::default();
    assert!(walker_keeps_id_when_a_ghosts_vague_track_claims_them(
        FusionConfig {
            ids_by_likelihood: true,
            ..cfg
        }
    ));
    assert!(!walker_keeps_id_when_a_ghosts_vague_track_claims_them(
        FusionConfig {
            ids_by_likelihood: false,
            ..cfg
        }
    ));
}

#[test]
fn a_global_track_coasts_through_a_gap_of_coast_s_and_not_longer() {
    // A walker at 1 m/s, unseen for 1.5 s (two empty cycles), is found
    // again under a new local id where the coasting track predicts him:
    // the old id. Unseen for longer than coast_s, the track is gone.
    let cfg = FusionConfig::default();
    let mut f = Fuser::new(cfg);
    f.offer(list(1, 0, vec![person(3, 0.0, 0.0, 1.0, 0.05)]));
    f.fuse(0);
    let id = f.world()[0].id;
    for t in [500 * MS, 1000 * MS] {
        f.offer(list(1, t, vec![]));
        f.fuse(t);
        assert!(f.world().is_empty());
        assert_eq!(f.coasting.len(), 1, "the unseen track coasts");
    }
    let t = 1500 * MS;
    f.offer(list(1, t, vec![person(7, 1.5, 0.0, 1.0, 0.05)]));
    f.fuse(t);
    assert_eq!(f.world().len(), 1);
    assert_eq!(f.world()[0].id, id);
    assert_eq!(f.world()[0].first_seen_ns, 0);
    assert!(
        f.coasting.is_empty(),
        "a track is the world's or coasting, not both"
    );
    // unseen for 2.1 s > coast_s: dropped, and a new local id there is new
    let last_seen = t;
    let t = last_seen + (cfg.coast_s * 1e9) as i64 + 100 * MS;
    f.offer(list(1, t, vec![]));
    f.fuse(t);
    assert!(f.coasting.is_empty());
    let t = t + 100 * MS;
    let x = 1.5 + (t - last_seen) as f64 * 1e-9;
    f.offer(list(1, t, vec![person(8, x, 0.0, 1.0, 0.05)]));
    f.fuse(t);
    assert_eq!(f.world().len(), 1);
    assert_ne!(f.world()[0].id, id);
    assert_eq!(f.world()[0].first_seen_ns, t);
}

#[test]
fn stale_nodes_age_out_and_older_lists_are_superseded() {
    let mut f = Fuser::new(FusionConfig::default());
    f.offer(list(1, 0, vec![person(1, 0.0, 0.0, 0.0, 0.05)]));
    assert_eq!(f.offer(list(1, 0, vec![])), Offer::Superseded);
    assert_eq!(f.offer(list(1, -MS, vec![])), Offer::Superseded);
    assert_eq!(f.fuse(900 * MS).stale_nodes, 0);
    let s = f.fuse(1_100 * MS);
    assert_eq!((s.stale_nodes, s.objects_out), (1, 0));
    assert_eq!(f.latest_capture_ns(1), Some(0));
}

#[test]
fn a_late_list_is_used_with_its_own_age() {
    // Node 2's list is 300 ms old when node 1's is 100 ms old: both are
    // predicted to the same instant and fuse into one object.
    let mut f = Fuser::new(FusionConfig::default());
    f.offer(list(1, 200 * MS, vec![person(1, 1.2, 0.0, 1.0, 0.05)]));
    f.offer(list(2, 0, vec![person(4, 1.0, 0.0, 1.0, 0.05)]));
    f.fuse(300 * MS);
    assert_eq!(f.world().len(), 1);
    assert!((f.world()[0].state[0] - 1.3).abs() < 1e-6);
    // In the baseline, the same two lists are 0.2 m apart: still one
    // object here, but placed where the person was, not where they are.
    let mut b = Fuser::new(FusionConfig {
        compensation: Compensation::Baseline,
        ..FusionConfig::default()
    });
    b.offer(list(1, 200 * MS, vec![person(1, 1.2, 0.0, 1.0, 0.05)]));
    b.offer(list(2, 0, vec![person(4, 1.0, 0.0, 1.0, 0.05)]));
    b.fuse(300 * MS);
    assert!(b.world()[0].state[0] < 1.21);
}

#[test]
fn non_finite_objects_are_dropped_and_counted() {
    let mut f = Fuser::new(FusionConfig::default());
    let mut bad = person(2, f64::NAN, 0.0, 0.0, 0.05);
    bad.covariance[3][3] = f64::INFINITY;
    f.offer(list(1, 0, vec![person(1, 0.0, 0.0, 0.0, 0.05), bad]));
    f.fuse(0);
    assert_eq!((f.world().len(), f.dropped_objects), (1, 1));
}

#[test]
fn beds_and_people_do_not_fuse_and_beds_keep_zero_yaw_rate() {
    let mut f = Fuser::new(FusionConfig::default());
    let mut bed = person(1, 0.0, 0.0, 0.5, 0.1);
    bed.class = TrackClass::Bed;
    bed.covariance[4][4] = 0.0;
    let mut bed2 = bed.clone();
    bed2.local_id = 8;
    bed2.state[0] = 0.05;
    f.offer(list(1, 0, vec![bed]));
    f.offer(list(2, 0, vec![bed2, person(2, 0.1, 0.0, 0.5, 0.1)]));
    f.fuse(100 * MS);
    let w = f.world();
    assert_eq!(w.len(), 2);
    let b = w.iter().find(|o| o.class == TrackClass::Bed).unwrap();
    assert_eq!(b.sources.len(), 2);
    assert!(b.state.iter().all(|v| v.is_finite()) && b.state[4].abs() < 1e-9);
}

#[test]
fn the_same_motion_with_opposite_speed_signs_fuses_cleanly() {
    let mut f = Fuser::new(FusionConfig::default());
    let a = person(1, 2.0, 0.0, 1.0, 0.05);
    let mut b = person(2, 2.0, 0.0, -1.0, 0.05);
    b.state[2] = std::f64::consts::PI;
    f.offer(list(1, 0, vec![a]));
    f.offer(list(2, 0, vec![b]));
    f.fuse(100 * MS);
    let o = &f.world()[0];
    assert_eq!(o.sources.len(), 2);
    assert!(
        (o.state[0] - 2.1).abs() < 1e-6 && o.state[2].abs() < 1e-6,
        "{:?}",
        o.state
    );
    assert!((o.state[3] - 1.0).abs() < 1e-6);
}

#[test]
fn two_views_that_disagree_on_motion_fuse_where_they_agree_the_walker_is() {
    // Seed 13 of `four-people`, frame 248: node 0's track of a walker
    // heading west at 1.85 m/s, and node 1's two-frame-old track of the
    // same walker, 0.09 m away, still heading east at 0.53 m/s; their
    // covariances as the trackers gave them (position correlated with
    // heading and speed). Fused with those correlations, the object
    // landed 0.3 m off both views, turned to head south.
    let view = |local_id, state, covariance| NodeObject {
        state,
        covariance,
        ..person(local_id, 0.0, 0.0, 0.0, 0.15)
    };
    let a = view(
        4,
        [16.0699, 0.6251, -3.0314, 1.8511, 2.1419],
        [
            [0.0225, -7.786e-6, -0.0060385, -0.026336, -0.0061675],
            [-7.786e-6, 0.0225, -0.033937, 0.0037889, -0.036175],
            [-0.0060385, -0.033937, 0.19144, 0.0040803, 0.24899],
            [-0.026336, 0.0037889, 0.0040803, 0.21834, 0.019370],
            [-0.0061675, -0.036175, 0.24899, 0.019370, 0.62721],
        ],
    );
    let b = view(
        34,
        [16.1558, 0.5909, 0.0082, 0.5259, 0.0226],
        [
            [0.0225, 6.536e-5, 0.0034531, 0.034009, 0.00039808],
            [6.536e-5, 0.0225, 0.022198, -0.0052008, 0.0032904],
            [0.0034531, 0.022198, 0.15299, -0.00064750, 0.10568],
            [0.034009, -0.0052008, -0.00064750, 0.40687, 0.00051164],
            [0.00039808, 0.0032904, 0.10568, 0.00051164, 0.67818],
        ],
    );
    let mut f = Fuser::new(FusionConfig {
        compensation: Compensation::Baseline,
        ..FusionConfig::default()
    });
    f.offer(list(0, 0, vec![a]));
    f.offer(list(1, 0, vec![b]));
    f.fuse(0);
    let [o] = f.world() else {
        panic!("one walker, not {:?}", f.world());
    };
    assert_eq!(o.sources.len(), 2);
    // equal position spreads: halfway between the views
    let off_m = (o.state[0] - 16.1128).hypot(o.state[1] - 0.6080);
    assert!(off_m < 0.01, "{off_m} m from halfway: {:?}", o.state);
    // still heading west, slower than the faster view
    assert!(wrap_angle(o.state[2] + 3.0314).abs() < 0.2, "{:?}", o.state);
    assert!(o.state[3] > 0.5 && o.state[3] < 1.85, "{:?}", o.state);

    // Two views at one spot, one heading, and speeds 0.6 and 1.4 m/s
    // whose errors the filters tie to the position with opposite signs:
    // the position stays where both put it.
    let views = [(1, 0.6, -0.03, 0.2), (2, 1.4, 0.03, 0.4)].map(|(id, speed, xv, vv)| {
        let mut o = person(id, 5.0, 1.0, speed, 0.15);
        o.covariance[0][3] = xv;
        o.covariance[3][0] = xv;
        o.covariance[3][3] = vv;
        o
    });
    let mut f = Fuser::new(FusionConfig {
        compensation: Compensation::Baseline,
        ..FusionConfig::default()
    });
    for (node, o) in views.into_iter().enumerate() {
        f.offer(list(node as NodeKey, 0, vec![o]));
    }
    f.fuse(0);
    let [o] = f.world() else {
        panic!("one walker, not {:?}", f.world());
    };
    let off_m = (o.state[0] - 5.0).hypot(o.state[1] - 1.0);
    assert!(off_m < 1e-6, "{off_m} m off: {:?}", o.state);
    assert!(o.state[3] > 0.6 && o.state[3] < 1.4, "{:?}", o.state);
}

#[test]
fn a_center_clock_set_back_moves_what_the_fuser_holds_with_it() {
    // Two nodes follow a walker at 1 m/s, each list 100 ms old, fused at
    // 10 Hz for 2.5 s; then the center's clock is set back an hour, and
    // after one cycle without lists (the server refuses them while it
    // re-learns the nodes' offsets) they come stamped on the new clock.
    const S: i64 = 1_000_000_000;
    let mut f = Fuser::new(FusionConfig::default());
    let walker = |node: NodeKey, capture_ns: i64, x: f64| {
        list(
            node,
            capture_ns,
            vec![person(u64::from(node) + 6, x, 0.0, 1.0, 0.05)],
        )
    };
    let mut id = None;
    for k in 0..35_i64 {
        let back_ns = if k < 25 { 0 } else { 3600 * S };
        let t = 1000 * S + k * 100 * MS - back_ns;
        let x = (k - 1) as f64 * 0.1; // where it was at capture
        if k != 25 {
            for node in [1, 2] {
                let offer = f.offer(walker(node, t - 100 * MS, x));
                assert_eq!(offer, Offer::Accepted, "k {k}");
            }
        }
        let stats = f.fuse(t);
        assert_eq!((stats.fresh_nodes, stats.objects_out), (2, 1), "k {k}");
        let o = &f.world()[0];
        // the cycle after the step cannot know how long it has been: it
        // serves the held lists as they were at the cycle before
        let x_now = if k == 25 { 2.4 } else { k as f64 * 0.1 };
        assert!((o.state[0] - x_now).abs() < 1e-6, "k {k}: {:?}", o.state);
        assert_eq!(*id.get_or_insert(o.id), o.id, "k {k}: one global id");
    }
    // a list older than the one held is still superseded, on the new clock
    let t = 1000 * S + 34 * 100 * MS - 3600 * S;
    assert_eq!(f.offer(walker(1, t - 300 * MS, 3.0)), Offer::Superseded);
}

#[test]
fn one_inversion_ci_equals_the_information_form() {
    let a = [1.0, 2.0, 0.3, 1.0, 0.1];
    let b = [1.1, 1.9, 0.2, 1.2, 0.0];
    let mut pa = tracking::identity::<N>();
    let mut pb = tracking::identity::<N>();
    for i in 0..N {
        pa[i][i] = 0.01 * (i + 1) as f64;
        pb[i][i] = 0.03 / (i + 1) as f64;
    }
    pa[0][3] = 0.002;
    pa[3][0] = 0.002;
    pb[1][2] = -0.001;
    pb[2][1] = -0.001;
    let (x, p) = covariance_intersection(&a, &pa, &b, &pb).unwrap();
    let w = (pb[0][0] + pb[1][1]) / (pa[0][0] + pa[1][1] + pb[0][0] + pb[1][1]);
    let (ia, ib) = (
        invert(&regularize(&pa)).unwrap(),
        invert(&regularize(&pb)).unwrap(),
    );
    let mut info = [[0.0; N]; N];
    for i in 0..N {
        for j in 0..N {
            info[i][j] = w * ia[i][j] + (1.0 - w) * ib[i][j];
        }
    }
    let p_ref = invert(&info).unwrap();
    for i in 0..N {
        for j in 0..N {
            assert!((p[i][j] - p_ref[i][j]).abs() < 1e-9, "P[{i}][{j}]");
        }
    }
    for i in 0..N {
        let xr: f64 = (0..N)
            .map(|k| {
                p_ref[i][k]
                    * (0..N)
                        .map(|j| w * ia[k][j] * a[j] + (1.0 - w) * ib[k][j] * b[j])
                        .sum::<f64>()
            })
            .sum();
        assert!((x[i] - xr).abs() < 1e-9, "x[{i}] {} vs {xr}", x[i]);
    }
}

#[test]
fn unlikely_objects_are_hidden_unless_another_node_backs_them() {
    let mut f = Fuser::new(FusionConfig::default());
    let mut weak = person(1, 0.0, 0.0, 0.0, 0.05);
    weak.existence_probability = 0.5;
    f.offer(list(1, 0, vec![weak.clone()]));
    f.fuse(0);
    assert!(f.world().is_empty());
    let mut other = weak;
    other.existence_probability = 0.7;
    f.offer(list(2, 0, vec![other]));
    f.fuse(1);
    assert_eq!(f.world().len(), 1);
    assert!((f.world()[0].existence_probability - 0.85).abs() < 1e-12);
}

#[test]
fn invert_is_an_inverse() {
    let mut m = tracking::identity::<N>();
    m[0][1] = 0.3;
    m[1][0] = 0.3;
    m[2][4] = -0.2;
    m[4][2] = -0.2;
    m[3][3] = 4.0;
    let inv = invert(&m).unwrap();
    let id = tracking::mul(&m, &inv);
    for i in 0..N {
        for j in 0..N {
            let e = if i == j { 1.0 } else { 0.0 };
            assert!((id[i][j] - e).abs() < 1e-12);
        }
    }
    assert!(invert(&[[0.0; N]; N]).is_none());
}

#[test]
fn a_nodes_second_track_of_one_body_is_left_out_and_the_one_known_longer_kept() {
    // Both nodes see one walker for 2 s; then node 1 starts a second
    // track 0.2 m behind it (a fragment of the body) under a lower local
    // id. The world keeps one object, with its id and its old node
    // track; two people 0.5 m apart in one list stay two.
    let run = |min_separation_m: f64| {
        let mut f = Fuser::new(FusionConfig {
            min_separation_m,
            ..FusionConfig::default()
        });
        let mut id = 0;
        for k in 0..30_i64 {
            let (t, x) = (k * 100 * MS, 0.1 * k as f64);
            let mut one = vec![person(50, x, 0.0, 1.0, 0.1)];
            if k >= 20 {
                one.push(person(3, x - 0.2, 0.02, 1.0, 0.1));
            }
            one.push(person(51, x, 3.0, 1.0, 0.1));
            one.push(person(52, x, 3.5, 1.0, 0.1));
            f.offer(list(1, t, one));
            f.offer(list(2, t, vec![person(7, x + 0.03, 0.0, 1.0, 0.1)]));
            let stats = f.fuse(t);
            let walker: Vec<&WorldObject> = f
                .world()
                .iter()
                .filter(|o| o.state[1].abs() < 1.0)
                .collect();
            if k == 19 {
                id = walker[0].id;
            }
            if k >= 20 && min_separation_m > 0.0 {
                assert_eq!(stats.duplicates, 1, "k = {k}");
                assert_eq!(stats.objects_in, 4, "k = {k}");
                assert_eq!(walker.len(), 1, "k = {k}: {walker:?}");
                assert_eq!(walker[0].id, id);
                assert_eq!(walker[0].sources, vec![(1, 50), (2, 7)]);
            } else {
                assert_eq!(stats.duplicates, 0, "k = {k}");
            }
            assert_eq!(
                f.world().iter().filter(|o| o.state[1] > 2.0).count(),
                2,
                "two people 0.5 m apart, k = {k}"
            );
        }
        f.world().len()
    };
    assert_eq!(run(FusionConfig::default().min_separation_m), 3);
    assert_eq!(run(0.0), 4, "0 keeps the duplicate");
}

#[test]
fn only_objects_of_compatible_classes_are_duplicates() {
    let mut bed = person(2, 0.2, 0.0, 0.0, 0.1);
    bed.class = TrackClass::Bed;
    let mut unknown = person(5, 5.1, 0.0, 0.0, 0.1);
    unknown.class = TrackClass::Unknown;
    let objects = vec![
        person(1, 0.0, 0.0, 0.0, 0.1),
        bed,
        person(4, 5.0, 0.0, 0.0, 0.1),
        unknown,
    ];
    let (mut by_x, mut dup) = (Vec::new(), Vec::new());
    let n = mark_duplicates(&objects, 0.3, |_| 0, &mut by_x, &mut dup);
    // a person beside a bed stays; an unknown on a person (the same
    // rank but a later local id) does not
    assert_eq!((n, dup), (1, vec![false, false, false, true]));
    let cfg = |m: f64| FusionConfig {
        min_separation_m: m,
        ..FusionConfig::default()
    };
    assert!(cfg(0.0).validate().is_ok());
    for bad in [-0.1, f64::NAN, f64::INFINITY] {
        let e = cfg(bad).validate().unwrap_err();
        assert!(e.contains("fusion.min_separation_m"), "{e}");
    }
}

#[test]
fn every_bad_setting_is_named_at_once() {
    assert!(FusionConfig::default().problems().is_empty());
    let cfg = FusionConfig {
        gate_m: -1.0,
        coast_s: f64::NAN,
        min_separation_m: -0.3,
        min_existence_probability: 2.0,
        ..FusionConfig::default()
    };
    let problems = cfg.problems();
    let keys = [
        "fusion.gate_m ",
        "fusion.coast_s ",
        "fusion.min_separation_m ",
        "fusion.min_existence_probability ",
    ];
    assert_eq!(problems.len(), keys.len(), "{problems:?}");
    for (p, key) in problems.iter().zip(keys) {
        assert!(p.starts_with(key), "{p} names {key}");
    }
    assert_eq!(cfg.validate().unwrap_err(), problems.join("; "));
}

/// `L Lᵀ + diag`: a covariance from any entries.
fn spd(l: &[f64], diag: &[f64]) -> Cov {
    let mut p = [[0.0; N]; N];
    for i in 0..N {
        for j in 0..N {
            p[i][j] = (0..N).map(|k| l[i * N + k] * l[j * N + k]).sum();
        }
        p[i][i] += diag[i];
    }
    p
}

proptest::proptest! {
    /// The block-wise intersection is the full one of the decoupled
    /// matrices, value for value (zeros of either sign equal), whatever
    /// the cross terms of the inputs; a bed's yaw-rate block held at
    /// zero included.
    #[test]
    fn decoupled_intersection_is_the_full_one_of_the_decoupled_matrices(
        la in proptest::collection::vec(-1.0..1.0_f64, N * N),
        lb in proptest::collection::vec(-1.0..1.0_f64, N * N),
        da in proptest::collection::vec(1e-4..0.5_f64, N),
        db in proptest::collection::vec(1e-4..0.5_f64, N),
        a in proptest::collection::vec(-10.0..10.0_f64, N),
        b in proptest::collection::vec(-10.0..10.0_f64, N),
        bed in proptest::bool::ANY,
    ) {
        let (mut pa, mut pb) = (spd(&la, &da), spd(&lb, &db));
        if bed {
            for p in [&mut pa, &mut pb] {
                for k in 0..N {
                    p[4][k] = 0.0;
                    p[k][4] = 0.0;
                }
            }
        }
        let (a, b): (State, State) = (a.try_into().unwrap(), b.try_into().unwrap());
        let full = covariance_intersection(&a, &decoupled(&pa), &b, &decoupled(&pb));
        let blocks = decoupled_intersection(&a, &pa, &b, &pb);
        proptest::prop_assert!(blocks.is_some());
        proptest::prop_assert_eq!(full, blocks);
    }

    /// Non-maximum suppression: what is kept is pairwise apart, and each
    /// object left out is close to a kept one that ranks before it.
    #[test]
    fn duplicates_are_marked_as_non_maximum_suppression_would(
        objects in proptest::collection::vec(
            (0.0..2.0_f64, 0.0..2.0_f64, 0..3_u8, 0..4_i64, 0..3_u8),
            0..24,
        ),
        r in 0.0..0.6_f64,
    ) {
        let class = [TrackClass::Person, TrackClass::Bed, TrackClass::Unknown];
        let list: Vec<NodeObject> = objects
            .iter()
            .enumerate()
            .map(|(i, &(x, y, c, _, e))| NodeObject {
                class: class[usize::from(c)],
                existence_probability: 0.5 + 0.1 * f64::from(e),
                ..person(i as u64, x, y, 0.0, 0.1)
            })
            .collect();
        let since = |o: &NodeObject| objects[o.local_id as usize].3;
        let rank = |o: &NodeObject| (since(o), -o.existence_probability, o.local_id);
        let (mut by_x, mut dup) = (Vec::new(), Vec::new());
        let n = mark_duplicates(&list, r, since, &mut by_x, &mut dup);
        proptest::prop_assert_eq!(dup.len(), list.len());
        proptest::prop_assert_eq!(n, dup.iter().filter(|d| **d).count());
        let close = |a: &NodeObject, b: &NodeObject| {
            compatible(a.class, b.class)
                && (a.state[0] - b.state[0]).hypot(a.state[1] - b.state[1]) < r
        };
        for (i, a) in list.iter().enumerate() {
            if dup[i] {
                let covered = list.iter().enumerate().any(|(j, b)| {
                    !dup[j] && close(a, b) && rank(b).partial_cmp(&rank(a)).unwrap().is_lt()
                });
                proptest::prop_assert!(covered, "object {} left out alone", i);
            } else {
                for (j, b) in list.iter().enumerate() {
                    proptest::prop_assert!(j == i || dup[j] || !close(a, b));
                }
            }
        }
    }
}

/// Seed 178's case (BENCHMARKS, "A vote by age"): node 2 starts a track
/// beside a walker both nodes follow, which becomes an object with an id of
/// its own; node 2's track on the walker is pulled ahead and ends, and its
/// young track joins node 1's view of the walker. The walker's object has
/// one vote for their own id (node 1's track, on it for two seconds) and one
/// for the young one's (three frames), and the young one's global track lies
/// a little nearer (0.23 m against 0.26: the walker's was pulled ahead).
/// Returns whether the walker kept their id.
fn walker_keeps_id_when_a_young_tracks_id_claims_them(cfg: FusionConfig) -> bool {
    let mut f = Fuser::new(cfg);
    let x = |t_ms: i64| 1.0 * t_ms as f64 * 1e-3;
    let mut walker = None;
    for t_ms in (0..=2000).step_by(100) {
        let t = t_ms * MS;
        let mut seen_by_2 = vec![person(11, x(t_ms), 0.0, 1.0, 0.05)];
        if t_ms >= 1800 {
            // pulled ahead, and a young track beside the walker
            seen_by_2[0] = person(11, x(t_ms) + 0.3, 0.0, 2.5, 0.05);
            seen_by_2.push(person(24, x(t_ms), 0.35, 1.0, 0.05));
        }
        f.offer(list(1, t, vec![person(8, x(t_ms), 0.0, 1.0, 0.05)]));
        f.offer(list(2, t, seen_by_2));
        f.fuse(t);
        if t_ms < 1800 {
            walker = f.world().first().map(|o| o.id);
            assert_eq!(f.world().len(), 1);
        } else {
            assert_eq!(f.world().len(), 2, "the walker and the young track");
        }
    }
    let t_ms = 2100;
    f.offer(list(1, t_ms * MS, vec![person(8, x(t_ms), 0.0, 1.0, 0.05)]));
    f.offer(list(
        2,
        t_ms * MS,
        vec![person(24, x(t_ms), 0.25, 1.0, 0.05)],
    ));
    f.fuse(t_ms * MS);
    assert_eq!(f.world().len(), 1, "{:?}", f.world());
    Some(f.world()[0].id) == walker
}

#[test]
fn a_young_tracks_id_does_not_take_a_walker_from_the_id_another_node_held_for_seconds() {
    let cfg = FusionConfig::default();
    assert!(walker_keeps_id_when_a_young_tracks_id_claims_them(
        FusionConfig {
            votes_by_age: true,
            ..cfg
        }
    ));
    assert!(!walker_keeps_id_when_a_young_tracks_id_claims_them(
        FusionConfig {
            votes_by_age: false,
            ..cfg
        }
    ));
}

/// Seed 166's case (BENCHMARKS, "Found again after a turn"): a walker at
/// 1.5 m/s turns back while no node sees them; their global track coasts on
/// the old velocity, and the node's new track on them, 0.4 s later, lies
/// 1.2 m from where the track has gone, beyond `gate_m`. Returns whether
/// the walker got their id back, and the same for a new person 1.2 m from a
/// track unseen for one cycle only.
fn found_again_after_a_turn(cfg: FusionConfig) -> (bool, bool) {
    let turned = {
        let mut f = Fuser::new(cfg);
        for t_ms in (0..=1000).step_by(100) {
            let x = 1.5 * t_ms as f64 * 1e-3;
            f.offer(list(1, t_ms * MS, vec![person(3, x, 0.0, 1.5, 0.05)]));
            f.fuse(t_ms * MS);
        }
        let id = f.world()[0].id;
        for t_ms in [1100, 1200, 1300] {
            f.offer(list(1, t_ms * MS, vec![]));
            f.fuse(t_ms * MS);
        }
        // back from x = 1.5 m at 1.5 m/s for 0.4 s; the track went on to 2.1
        let mut back = person(9, 0.9, 0.0, 1.5, 0.05);
        back.state[2] = std::f64::consts::PI;
        f.offer(list(1, 1400 * MS, vec![back]));
        f.fuse(1400 * MS);
        assert_eq!(f.world().len(), 1);
        f.world()[0].id == id
    };
    let stranger = {
        let mut f = Fuser::new(cfg);
        for t_ms in (0..=1000).step_by(100) {
            f.offer(list(1, t_ms * MS, vec![person(3, 0.0, 0.0, 0.0, 0.05)]));
            f.fuse(t_ms * MS);
        }
        let id = f.world()[0].id;
        f.offer(list(1, 1100 * MS, vec![person(9, 1.2, 0.0, 0.0, 0.05)]));
        f.fuse(1100 * MS);
        assert_eq!(f.world().len(), 1);
        f.world()[0].id == id
    };
    (turned, stranger)
}

#[test]
fn a_walker_who_turned_unseen_gets_their_id_back_and_a_stranger_a_new_one() {
    let cfg = FusionConfig::default();
    assert_eq!(
        found_again_after_a_turn(FusionConfig {
            reacquire_mps: 1.5,
            ..cfg
        }),
        (true, false)
    );
    assert_eq!(
        found_again_after_a_turn(FusionConfig {
            reacquire_mps: 0.0,
            ..cfg
        }),
        (false, false)
    );
}
