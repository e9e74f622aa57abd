//! Between the contract's messages and the fusion's values, with the
//! validation every incoming list goes through.

use corridor_perception::fusion::{NodeObject, WorldObject};
use corridor_perception::tracking::{Cov, N, State};
use corridor_proto::v1;

/// The largest |x| or |y| accepted, metres (any building fits).
pub const MAX_COORDINATE_M: f64 = 100_000.0;
/// The largest |speed| accepted, m/s.
pub const MAX_SPEED_MPS: f64 = 50.0;
/// The largest |yaw rate| accepted, rad/s.
pub const MAX_YAW_RATE_RADPS: f64 = 50.0;
/// The largest object dimension accepted, metres.
pub const MAX_SIZE_M: f64 = 50.0;
/// The largest |covariance entry| accepted (a 1 km standard deviation is
/// already no information; larger values only overflow prediction —
/// found by the fuzz target).
pub const MAX_COVARIANCE: f64 = 1.0e6;

/// Why a list was rejected.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Rejection {
    pub reason: v1::ErrorReason,
    pub message: String,
}

impl Rejection {
    fn new(reason: v1::ErrorReason, message: impl Into<String>) -> Self {
        Self {
            reason,
            message: message.into(),
        }
    }
}

pub use corridor_proto::convert::{
    box_shape, class_from_proto, class_to_proto, covariance_to_proto, state_to_proto,
};

/// Checks a list's objects and converts them. Stamps and sequence numbers
/// are the caller's (they need the node's state).
///
/// # Errors
/// The first problem found, with the field it is in.
pub fn objects_from_proto(
    list: &v1::ObjectList,
    max_objects: u32,
) -> Result<Vec<NodeObject>, Rejection> {
    use v1::ErrorReason as R;
    if list.objects.len() > max_objects as usize {
        return Err(Rejection::new(
            R::TooLarge,
            format!(
                "{} objects in one list (at most {max_objects})",
                list.objects.len()
            ),
        ));
    }
    if !(list.frame_id.is_empty() || list.frame_id == "map") {
        return Err(Rejection::new(
            R::Protocol,
            format!(
                "frame_id `{}`: revision 1 lists are in `map`",
                list.frame_id
            ),
        ));
    }
    let mut ids = std::collections::HashSet::new();
    let mut out = Vec::with_capacity(list.objects.len());
    for (i, o) in list.objects.iter().enumerate() {
        let at = |field: &str| format!("objects[{i}].{field}");
        if !ids.insert(o.id) {
            return Err(Rejection::new(
                R::Protocol,
                format!("objects[{i}].id {} appears twice", o.id),
            ));
        }
        let class = v1::ObjectClass::try_from(o.object_class).map_err(|_| {
            Rejection::new(
                R::UnknownEnum,
                format!(
                    "{} = {} is not a known class",
                    at("object_class"),
                    o.object_class
                ),
            )
        })?;
        let s = o.state.as_ref().ok_or_else(|| {
            Rejection::new(R::MissingField, format!("{} is missing", at("state")))
        })?;
        let named = [
            ("state.x_m", s.x_m),
            ("state.y_m", s.y_m),
            ("state.yaw_rad", s.yaw_rad),
            ("state.speed_mps", s.speed_mps),
            ("state.yaw_rate_radps", s.yaw_rate_radps),
            ("existence_probability", o.existence_probability),
            ("class_probability", o.class_probability),
        ];
        for (field, v) in named {
            if !v.is_finite() {
                return Err(Rejection::new(
                    R::NonFinite,
                    format!("{} is {v}", at(field)),
                ));
            }
        }
        let bounds = [
            ("state.x_m", s.x_m.abs() <= MAX_COORDINATE_M),
            ("state.y_m", s.y_m.abs() <= MAX_COORDINATE_M),
            ("state.speed_mps", s.speed_mps.abs() <= MAX_SPEED_MPS),
            (
                "state.yaw_rate_radps",
                s.yaw_rate_radps.abs() <= MAX_YAW_RATE_RADPS,
            ),
            ("state.yaw_rad", s.yaw_rad.abs() <= 100.0),
            (
                "existence_probability",
                (0.0..=1.0).contains(&o.existence_probability),
            ),
        ];
        for (field, ok) in bounds {
            if !ok {
                return Err(Rejection::new(
                    R::OutOfBounds,
                    format!("{} is out of bounds", at(field)),
                ));
            }
        }
        let covariance = match &o.covariance {
            None => default_covariance(),
            Some(c) if c.row_major.is_empty() => default_covariance(),
            Some(c) if c.row_major.len() == N * N => {
                if let Some((k, v)) = c.row_major.iter().enumerate().find(|(_, v)| !v.is_finite()) {
                    return Err(Rejection::new(
                        R::NonFinite,
                        format!("{}[{k}] is {v}", at("covariance.row_major")),
                    ));
                }
                if let Some((k, v)) = c
                    .row_major
                    .iter()
                    .enumerate()
                    .find(|(_, v)| v.abs() > MAX_COVARIANCE)
                {
                    return Err(Rejection::new(
                        R::OutOfBounds,
                        format!(
                            "{}[{k}] is {v} (at most {MAX_COVARIANCE:e} in magnitude)",
                            at("covariance.row_major")
                        ),
                    ));
                }
                let mut p = [[0.0; N]; N];
                for (k, v) in c.row_major.iter().enumerate() {
                    p[k / N][k % N] = *v;
                }
                if (0..N).any(|d| p[d][d] < 0.0) {
                    return Err(Rejection::new(
                        R::OutOfBounds,
                        format!("{}: a variance is negative", at("covariance")),
                    ));
                }
                p
            }
            Some(c) => {
                return Err(Rejection::new(
                    R::Protocol,
                    format!(
                        "{} has {} values (25 or none)",
                        at("covariance.row_major"),
                        c.row_major.len()
                    ),
                ));
            }
        };
        let (length_m, width_m, height_m) = match o.shape.as_ref().and_then(|s| s.kind.as_ref()) {
            Some(v1::shape::Kind::Box(b)) => (b.length_m, b.width_m, b.height_m),
            Some(v1::shape::Kind::Cylinder(c)) => (2.0 * c.radius_m, 2.0 * c.radius_m, c.height_m),
            None => (0.0, 0.0, 0.0),
        };
        for (field, v) in [("shape", length_m), ("shape", width_m), ("shape", height_m)] {
            if !(v.is_finite() && (0.0..=MAX_SIZE_M).contains(&v)) {
                return Err(Rejection::new(
                    R::OutOfBounds,
                    format!("{}: size {v} m", at(field)),
                ));
            }
        }
        out.push(NodeObject {
            local_id: o.id,
            class: class_from_proto(class),
            state: [s.x_m, s.y_m, s.yaw_rad, s.speed_mps, s.yaw_rate_radps],
            covariance,
            existence_probability: o.existence_probability,
            length_m,
            width_m,
            height_m,
        });
    }
    Ok(out)
}

/// What a node that sends no covariance is assumed to know: 0.2 m in
/// position, loose heading and speed.
#[must_use]
pub fn default_covariance() -> Cov {
    let mut p = [[0.0; N]; N];
    for (d, v) in [0.04, 0.04, 1.0, 0.25, 0.25].into_iter().enumerate() {
        p[d][d] = v;
    }
    p
}

/// A world object as the contract's `TrackedObject`.
#[must_use]
pub fn world_object_to_proto(
    o: &WorldObject,
    (state, covariance): (&State, &Cov),
    stamp_unix_ns: i64,
    last_observed_unix_ns: i64,
    node_ids: &dyn Fn(u32) -> String,
    trail: Vec<v1::Point2>,
) -> v1::TrackedObject {
    let mut sources: Vec<String> = o.sources.iter().map(|(n, _)| node_ids(*n)).collect();
    sources.dedup();
    v1::TrackedObject {
        id: o.id,
        object_class: class_to_proto(o.class) as i32,
        class_probability: 1.0,
        existence_probability: o.existence_probability,
        state: Some(state_to_proto(state)),
        covariance: Some(covariance_to_proto(covariance)),
        shape: Some(box_shape(o.length_m, o.width_m, o.height_m)),
        stamp_unix_ns,
        source_node_ids: sources,
        first_seen_unix_ns: o.first_seen_ns,
        last_observed_unix_ns,
        trail,
    }
}

#[cfg(test)]
#[allow(clippy::float_cmp)] // values that round-trip exactly
mod tests {
    use super::*;

    fn object(id: u64, x: f64) -> v1::TrackedObject {
        v1::TrackedObject {
            id,
            object_class: v1::ObjectClass::Person as i32,
            existence_probability: 0.9,
            state: Some(v1::ObjectState {
                x_m: x,
                y_m: 1.0,
                yaw_rad: 0.0,
                speed_mps: 1.0,
                yaw_rate_radps: 0.0,
            }),
            ..Default::default()
        }
    }

    fn list(objects: Vec<v1::TrackedObject>) -> v1::ObjectList {
        v1::ObjectList {
            sequence: 1,
            objects,
            ..Default::default()
        }
    }

    #[test]
    fn a_good_list_converts() {
        let out = objects_from_proto(&list(vec![object(1, 2.0), object(2, 3.0)]), 10).unwrap();
        assert_eq!(out.len(), 2);
        assert_eq!(out[1].state[0], 3.0);
        assert_eq!(out[0].covariance, default_covariance());
    }

    #[test]
    fn bad_lists_are_rejected_with_the_field_named() {
        use v1::ErrorReason as R;
        let check = |l: v1::ObjectList, reason: R, text: &str| {
            let e = objects_from_proto(&l, 3).unwrap_err();
            assert_eq!(e.reason, reason, "{e:?}");
            assert!(e.message.contains(text), "{e:?}");
        };
        check(
            list(vec![object(1, f64::NAN)]),
            R::NonFinite,
            "objects[0].state.x_m is NaN",
        );
        check(
            list(vec![object(1, 1e9)]),
            R::OutOfBounds,
            "objects[0].state.x_m",
        );
        check(
            list(vec![object(1, 0.0), object(1, 1.0)]),
            R::Protocol,
            "appears twice",
        );
        check(
            list((0..4).map(|i| object(i, 0.0)).collect()),
            R::TooLarge,
            "4 objects",
        );
        let mut o = object(1, 0.0);
        o.state = None;
        check(
            list(vec![o]),
            R::MissingField,
            "objects[0].state is missing",
        );
        let mut o = object(1, 0.0);
        o.object_class = 99;
        check(list(vec![o]), R::UnknownEnum, "object_class = 99");
        let mut o = object(1, 0.0);
        o.covariance = Some(v1::Covariance {
            row_major: vec![1.0; 24],
        });
        check(list(vec![o]), R::Protocol, "24 values");
        let mut o = object(1, 0.0);
        let mut c = vec![0.0; 25];
        c[6] = f64::INFINITY;
        o.covariance = Some(v1::Covariance { row_major: c });
        check(list(vec![o]), R::NonFinite, "row_major[6] is inf");
        let mut o = object(1, 0.0);
        let mut c = vec![0.0; 25];
        c[3] = 9e307;
        o.covariance = Some(v1::Covariance { row_major: c });
        check(list(vec![o]), R::OutOfBounds, "row_major[3] is 9");
        let mut l = list(vec![]);
        l.frame_id = "odom".into();
        check(l, R::Protocol, "frame_id");
    }
}
