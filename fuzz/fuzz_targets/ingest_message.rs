//! What a node's bytes can do to the server: decode as a `NodeMessage`
//! (as tonic does), validate an `ObjectList` (as ingest does), fuse what
//! passes (as the fusion loop does). Nothing may panic, refusals must carry
//! a reason, and fused objects must be finite.
//!
//! The first byte chooses how the rest is read:
//! - even: raw bytes to the protobuf decoder (what a hostile peer sends);
//! - odd: a recipe for lists — every field drawn from the bytes, floats from
//!   a table of hostile values or raw bit patterns — encoded, decoded again,
//!   validated and fused over three cycles. This reaches deep into
//!   validation and fusion without a seed corpus.

#![no_main]

use corridor_perception::fusion::{Fuser, FusionConfig, NodeList};
use corridor_proto::v1;
use corridor_server::convert::objects_from_proto;
use libfuzzer_sys::fuzz_target;
use prost::Message as _;

/// The server's default `server.max_objects_per_list`.
const MAX_OBJECTS: u32 = 512;

fuzz_target!(|data: &[u8]| {
    let Some((&mode, rest)) = data.split_first() else {
        return;
    };
    if mode % 2 == 0 {
        if let Ok(m) = v1::NodeMessage::decode(rest)
            && let Some(v1::node_message::Msg::ObjectList(list)) = m.msg
        {
            let mut fuser = Fuser::new(FusionConfig::default());
            check_and_offer(&list, 0, &mut fuser);
            fuse_and_check(&mut fuser, list.node_capture_unix_ns);
        }
        return;
    }
    let mut r = Bytes(rest);
    let mut fuser = Fuser::new(FusionConfig::default());
    let now_ns = 1_800_000_000_000_000_000_i64;
    for _ in 0..(r.byte() % 4) + 1 {
        let node = u32::from(r.byte() % 3);
        let list = r.list(now_ns);
        // what travels is bytes: a round trip must give the same bytes
        // back (not `==`: NaN is not equal to itself)
        let bytes = list.encode_to_vec();
        let decoded = v1::ObjectList::decode(bytes.as_slice()).expect("round trip");
        assert_eq!(decoded.encode_to_vec(), bytes);
        check_and_offer(&decoded, node, &mut fuser);
    }
    fuse_and_check(&mut fuser, now_ns);
});

fn check_and_offer(list: &v1::ObjectList, node: u32, fuser: &mut Fuser) {
    match objects_from_proto(list, MAX_OBJECTS) {
        Err(r) => {
            assert_ne!(r.reason, v1::ErrorReason::Unspecified, "{}", r.message);
            assert!(!r.message.is_empty());
        }
        Ok(objects) => {
            for o in &objects {
                assert!(o.state.iter().all(|v| v.is_finite()), "{o:?}");
                assert!(
                    o.covariance.iter().flatten().all(|v| v.is_finite()),
                    "{o:?}"
                );
                assert!((0.0..=1.0).contains(&o.existence_probability), "{o:?}");
            }
            fuser.offer(NodeList {
                node,
                capture_ns: list.node_capture_unix_ns,
                objects,
            });
        }
    }
}

fn fuse_and_check(fuser: &mut Fuser, t0_ns: i64) {
    for step in 0..3_i64 {
        fuser.fuse(t0_ns.saturating_add(step * 100_000_000));
        for o in fuser.world() {
            assert!(o.state.iter().all(|v| v.is_finite()), "{o:?}");
            assert!(
                o.covariance.iter().flatten().all(|v| v.is_finite()),
                "{o:?}"
            );
            assert!((0.0..=1.0).contains(&o.existence_probability), "{o:?}");
        }
    }
}

/// Reads fuzz bytes as choices; zeros once they run out.
struct Bytes<'a>(&'a [u8]);

impl Bytes<'_> {
    fn byte(&mut self) -> u8 {
        let Some((&b, rest)) = self.0.split_first() else {
            return 0;
        };
        self.0 = rest;
        b
    }

    fn u64(&mut self) -> u64 {
        (0..8).fold(0, |v, _| (v << 8) | u64::from(self.byte()))
    }

    /// Mostly ordinary values near the bounds, sometimes hostile ones,
    /// sometimes any bit pattern.
    fn f64(&mut self, scale: f64) -> f64 {
        match self.byte() {
            0 => f64::NAN,
            1 => f64::INFINITY,
            2 => f64::NEG_INFINITY,
            3 => f64::MAX,
            4 => f64::MIN_POSITIVE,
            5 => -0.0,
            6 => 1e300,
            7 => f64::from_bits(self.u64()),
            b => (f64::from(b) - 136.0) / 120.0 * scale,
        }
    }

    fn object(&mut self) -> v1::TrackedObject {
        let covariance = match self.byte() % 4 {
            0 => None,
            1 => Some(v1::Covariance {
                row_major: (0..usize::from(self.byte() % 30))
                    .map(|_| self.f64(1.0))
                    .collect(),
            }),
            _ => Some(v1::Covariance {
                row_major: (0..25)
                    .map(|k| {
                        if k % 6 == 0 {
                            self.f64(0.5).abs()
                        } else {
                            self.f64(0.05)
                        }
                    })
                    .collect(),
            }),
        };
        v1::TrackedObject {
            id: u64::from(self.byte() % 16),
            object_class: i32::from(self.byte() % 6) - 1,
            class_probability: self.f64(1.0),
            existence_probability: self.f64(1.0),
            state: (self.byte() % 8 != 0).then(|| v1::ObjectState {
                x_m: self.f64(40.0),
                y_m: self.f64(40.0),
                yaw_rad: self.f64(7.0),
                speed_mps: self.f64(4.0),
                yaw_rate_radps: self.f64(3.0),
            }),
            covariance,
            shape: (self.byte() % 2 == 0).then(|| {
                corridor_proto::convert::box_shape(self.f64(3.0), self.f64(3.0), self.f64(3.0))
            }),
            stamp_unix_ns: self.u64() as i64,
            ..Default::default()
        }
    }

    fn list(&mut self, now_ns: i64) -> v1::ObjectList {
        let age_ns = i64::from(self.byte()) * 4_000_000;
        v1::ObjectList {
            sequence: u64::from(self.byte()),
            node_capture_unix_ns: now_ns - age_ns,
            node_send_unix_ns: now_ns,
            frame_id: if self.byte() % 8 == 0 {
                "odom".into()
            } else {
                "map".into()
            },
            objects: (0..self.byte() % 24).map(|_| self.object()).collect(),
            ..Default::default()
        }
    }
}
