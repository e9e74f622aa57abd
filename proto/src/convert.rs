//! How the algorithm types of `corridor-perception` appear on the wire: one
//! place for the class and state mappings that nodes and the server share.

use corridor_perception::tracking::TrackClass;

use crate::v1;

/// The contract's class of a tracker class.
#[must_use]
pub fn class_to_proto(c: TrackClass) -> v1::ObjectClass {
    match c {
        TrackClass::Person => v1::ObjectClass::Person,
        TrackClass::Bed => v1::ObjectClass::Bed,
        TrackClass::Robot => v1::ObjectClass::Robot,
        TrackClass::Unknown => v1::ObjectClass::Unknown,
    }
}

/// The tracker class of a contract class (unspecified reads as unknown).
#[must_use]
pub fn class_from_proto(c: v1::ObjectClass) -> TrackClass {
    match c {
        v1::ObjectClass::Person => TrackClass::Person,
        v1::ObjectClass::Bed => TrackClass::Bed,
        v1::ObjectClass::Robot => TrackClass::Robot,
        v1::ObjectClass::Unknown | v1::ObjectClass::Unspecified => TrackClass::Unknown,
    }
}

/// The contract's `ObjectState` of a state vector `[x, y, yaw, v, ω]`.
#[must_use]
pub fn state_to_proto(s: &[f64; 5]) -> v1::ObjectState {
    v1::ObjectState {
        x_m: s[0],
        y_m: s[1],
        yaw_rad: s[2],
        speed_mps: s[3],
        yaw_rate_radps: s[4],
    }
}

/// A 5×5 covariance, row-major, as the contract carries it.
#[must_use]
pub fn covariance_to_proto(p: &[[f64; 5]; 5]) -> v1::Covariance {
    v1::Covariance {
        row_major: p.iter().flatten().copied().collect(),
    }
}

/// An oriented box shape.
#[must_use]
pub fn box_shape(length_m: f64, width_m: f64, height_m: f64) -> v1::Shape {
    v1::Shape {
        kind: Some(v1::shape::Kind::Box(v1::Box {
            length_m,
            width_m,
            height_m,
        })),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn classes_round_trip() {
        for c in [
            TrackClass::Person,
            TrackClass::Bed,
            TrackClass::Robot,
            TrackClass::Unknown,
        ] {
            assert_eq!(class_from_proto(class_to_proto(c)), c);
        }
        assert_eq!(
            class_from_proto(v1::ObjectClass::Unspecified),
            TrackClass::Unknown
        );
    }
}
