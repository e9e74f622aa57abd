//! Property tests over what a node may send: whatever an `ObjectList`
//! holds, the validator never panics, names the field it refuses, and lets
//! through only values the fusion can use; whatever it lets through, a
//! fusion cycle turns into finite world objects.

use corridor_perception::fusion::{Fuser, FusionConfig, NodeList};
use corridor_proto::v1;
use corridor_server::convert::{
    MAX_COORDINATE_M, MAX_COVARIANCE, MAX_SIZE_M, MAX_SPEED_MPS, MAX_YAW_RATE_RADPS,
    objects_from_proto,
};
use proptest::prelude::*;

/// Any f64 a hostile or broken node might send: special values, huge and
/// tiny magnitudes, and ordinary ones near the bounds.
fn wild_f64() -> impl Strategy<Value = f64> {
    prop_oneof![
        Just(f64::NAN),
        Just(f64::INFINITY),
        Just(f64::NEG_INFINITY),
        Just(f64::MAX),
        Just(f64::MIN_POSITIVE),
        Just(-0.0),
        Just(1e300),
        -1.0e6..1.0e6_f64,
        -60.0..60.0_f64,
        -1.0..2.0_f64,
    ]
}

/// Values in `range`, and one in `1 + sane_weight` wild.
fn sane(range: std::ops::Range<f64>, sane_weight: u32) -> BoxedStrategy<f64> {
    if sane_weight == u32::MAX {
        range.boxed()
    } else {
        prop_oneof![sane_weight => range, 1 => wild_f64()].boxed()
    }
}

/// An object whose fields are wild one time in `1 + sane_weight`
/// (`u32::MAX`: never, though its covariance may still be indefinite).
fn object(sane_weight: u32) -> impl Strategy<Value = v1::TrackedObject> {
    let sane = move |r| sane(r, sane_weight);
    let state = (
        sane(-30.0..30.0),
        sane(-30.0..30.0),
        sane(-7.0..7.0),
        sane(0.0..3.0),
        sane(-2.0..2.0),
    )
        .prop_map(
            |(x_m, y_m, yaw_rad, speed_mps, yaw_rate_radps)| v1::ObjectState {
                x_m,
                y_m,
                yaw_rad,
                speed_mps,
                yaw_rate_radps,
            },
        );
    let covariance = prop_oneof![
        Just(None),
        if sane_weight == u32::MAX {
            prop_oneof![Just(0_usize), Just(25_usize)].boxed()
        } else {
            (0_usize..30).boxed()
        }
        .prop_flat_map(move |n| proptest::collection::vec(sane(-0.5..0.5), n))
        .prop_map(move |mut row_major| {
            if sane_weight == u32::MAX {
                // Passes the validator (variances >= 0) yet may be
                // asymmetric or indefinite: what fusion must survive.
                for d in (0..row_major.len()).step_by(6) {
                    row_major[d] = row_major[d].abs() + 1e-3;
                }
            }
            Some(v1::Covariance { row_major })
        }),
        // a plausible diagonal one
        proptest::collection::vec(0.001..1.0_f64, 5).prop_map(|d| {
            let mut row_major = vec![0.0; 25];
            for (i, v) in d.into_iter().enumerate() {
                row_major[i * 6] = v;
            }
            Some(v1::Covariance { row_major })
        }),
    ];
    let shape = prop_oneof![
        Just(None),
        (sane(0.0..3.0), sane(0.0..2.0), sane(0.0..2.0))
            .prop_map(|(l, w, h)| Some(corridor_server::convert::box_shape(l, w, h))),
    ];
    (
        0_u64..20,
        if sane_weight == u32::MAX {
            (1_i32..5).boxed()
        } else {
            prop_oneof![sane_weight => 1_i32..5, 1 => any::<i32>()].boxed()
        },
        sane(0.0..1.0),
        sane(0.0..1.0),
        if sane_weight == u32::MAX {
            state.prop_map(Some).boxed()
        } else {
            proptest::option::weighted(0.95, state).boxed()
        },
        covariance,
        shape,
    )
        .prop_map(
            |(
                id,
                object_class,
                class_probability,
                existence_probability,
                state,
                covariance,
                shape,
            )| {
                v1::TrackedObject {
                    id,
                    object_class,
                    class_probability,
                    existence_probability,
                    state,
                    covariance,
                    shape,
                    ..Default::default()
                }
            },
        )
}

fn list(sane_weight: u32) -> impl Strategy<Value = v1::ObjectList> {
    let frame = if sane_weight == u32::MAX {
        Just(String::new()).boxed()
    } else {
        prop_oneof![8 => Just(String::new()), 1 => "[a-z]{0,5}"].boxed()
    };
    (proptest::collection::vec(object(sane_weight), 0..12), frame).prop_map(
        |(objects, frame_id)| v1::ObjectList {
            objects,
            frame_id,
            ..Default::default()
        },
    )
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, ..ProptestConfig::default() })]

    #[test]
    fn the_validator_refuses_clearly_or_passes_usable_values(l in list(60)) {
        match objects_from_proto(&l, 8) {
            Err(r) => {
                // The message names where the problem is.
                prop_assert!(
                    r.message.contains("objects[") || r.message.contains("objects in one list")
                        || r.message.contains("frame_id"),
                    "{}", r.message
                );
                prop_assert!(r.reason != v1::ErrorReason::Unspecified);
            }
            Ok(objects) => {
                prop_assert!(l.objects.len() <= 8);
                prop_assert_eq!(objects.len(), l.objects.len());
                for o in &objects {
                    prop_assert!(o.state.iter().all(|v| v.is_finite()));
                    prop_assert!(o.state[0].abs() <= MAX_COORDINATE_M && o.state[1].abs() <= MAX_COORDINATE_M);
                    prop_assert!(o.state[3].abs() <= MAX_SPEED_MPS && o.state[4].abs() <= MAX_YAW_RATE_RADPS);
                    prop_assert!(o.covariance.iter().flatten().all(|v| v.is_finite() && v.abs() <= MAX_COVARIANCE));
                    prop_assert!((0..5).all(|d| o.covariance[d][d] >= 0.0));
                    prop_assert!((0.0..=1.0).contains(&o.existence_probability));
                    for v in [o.length_m, o.width_m, o.height_m] {
                        prop_assert!(v.is_finite() && (0.0..=MAX_SIZE_M).contains(&v));
                    }
                }
            }
        }
    }

    #[test]
    fn whatever_passes_fuses_into_finite_objects(
        lists in proptest::collection::vec((0_u32..3, list(u32::MAX), 0_i64..400_000_000), 1..6),
    ) {
        let mut fuser = Fuser::new(FusionConfig::default());
        let now = 10_000_000_000_i64;
        for (node, l, age_ns) in lists {
            // Duplicate ids are refused; everything else here is in bounds.
            let objects = match objects_from_proto(&l, 64) {
                Ok(objects) => objects,
                Err(r) => {
                    prop_assert!(r.message.contains("appears twice"), "{}", r.message);
                    continue;
                }
            };
            fuser.offer(NodeList { node, capture_ns: now - age_ns, objects });
        }
        for step in 0..3 {
            fuser.fuse(now + step * 100_000_000);
            for o in fuser.world() {
                prop_assert!(o.state.iter().all(|v| v.is_finite()), "{o:?}");
                prop_assert!(o.covariance.iter().flatten().all(|v| v.is_finite()), "{o:?}");
                prop_assert!((0.0..=1.0).contains(&o.existence_probability), "{o:?}");
            }
        }
    }
}
