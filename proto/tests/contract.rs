//! Tests of the corridor.v1 contract itself: it compiles (this file builds
//! against the generated code), messages survive the wire, the descriptor set
//! is complete, and the contract keeps its own conventions.

use corridor_proto::v1;
use prost::Message as _;
use prost_types::field_descriptor_proto::Type;

fn sample_object() -> v1::TrackedObject {
    v1::TrackedObject {
        id: 42,
        object_class: v1::ObjectClass::Person as i32,
        class_probability: 0.93,
        existence_probability: 0.99,
        state: Some(v1::ObjectState {
            x_m: 3.25,
            y_m: -1.5,
            yaw_rad: 0.7,
            speed_mps: 1.2,
            yaw_rate_radps: -0.1,
        }),
        covariance: Some(v1::Covariance {
            row_major: (0..25).map(|i| f64::from(i) * 0.01).collect(),
        }),
        shape: Some(v1::Shape {
            kind: Some(v1::shape::Kind::Cylinder(v1::Cylinder {
                radius_m: 0.3,
                height_m: 1.75,
            })),
        }),
        stamp_unix_ns: 1_765_000_000_123_456_789,
        source_node_ids: vec!["node-a".into(), "node-b".into()],
        first_seen_unix_ns: 1_765_000_000_000_000_000,
        last_observed_unix_ns: 1_765_000_000_100_000_000,
        trail: vec![v1::Point2 {
            x_m: 3.0,
            y_m: -1.6,
        }],
    }
}

#[test]
fn ingest_messages_round_trip_through_the_wire_format() {
    let msgs = vec![
        v1::NodeMessage {
            msg: Some(v1::node_message::Msg::Hello(v1::Hello {
                node_id: "node-a".into(),
                auth_token: "secret".into(),
                node: Some(v1::NodeDescription {
                    node_id: "node-a".into(),
                    level_name: "L2".into(),
                    lidar: Some(v1::LidarGeometry {
                        model: "helios32".into(),
                        ring_elevations_rad: vec![-0.279, 0.0, 0.262],
                        horizontal_resolution_rad: 0.2_f64.to_radians(),
                        rate_hz: 10.0,
                        max_range_m: 150.0,
                        min_range_m: 0.2,
                    }),
                    frame_period_ns: 100_000_000,
                    ..Default::default()
                }),
                software_version: "corridor-edge 0.1.0".into(),
                protocol_version: corridor_proto::PROTOCOL_VERSION,
                node_send_unix_ns: 5,
            })),
        },
        v1::NodeMessage {
            msg: Some(v1::node_message::Msg::ObjectList(v1::ObjectList {
                sequence: 7,
                node_capture_unix_ns: 1_765_000_000_100_000_000,
                node_send_unix_ns: 1_765_000_000_112_000_000,
                frame_id: "map".into(),
                objects: vec![sample_object(), sample_object()],
                processing_ns: 3_100_000,
                frame_index: 70,
            })),
        },
        v1::NodeMessage {
            msg: Some(v1::node_message::Msg::ClockProbe(v1::ClockProbe {
                probe_id: 3,
                node_send_unix_ns: -12,
                previous_node_receive_unix_ns: i64::MAX,
            })),
        },
    ];
    for m in msgs {
        let bytes = m.encode_to_vec();
        let back = v1::NodeMessage::decode(bytes.as_slice()).expect("decodes");
        assert_eq!(back, m);
    }

    let reply = v1::ServerMessage {
        msg: Some(v1::server_message::Msg::Error(v1::IngestError {
            reason: v1::ErrorReason::NonFinite as i32,
            message: "objects[0].state.x_m is NaN".into(),
            sequence: 9,
        })),
    };
    let back = v1::ServerMessage::decode(reply.encode_to_vec().as_slice()).expect("decodes");
    assert_eq!(back, reply);
}

#[test]
fn world_snapshot_round_trips_and_unknown_enum_values_survive() {
    let mut snap = v1::WorldSnapshot {
        stamp_unix_ns: 10,
        fusion_cycle: 11,
        fusion_unix_ns: 9,
        frame_id: "map".into(),
        level_name: "L2".into(),
        objects: vec![sample_object()],
        dropped_since_last: 2,
        contributing_node_ids: vec!["node-a".into()],
        stale_node_ids: vec!["node-c".into()],
    };
    // A newer peer may send a class this build does not know: it must decode
    // (as the raw number) so that the receiver can reject it with a clear
    // error instead of failing the whole message.
    snap.objects[0].object_class = 99;
    let back = v1::WorldSnapshot::decode(snap.encode_to_vec().as_slice()).expect("decodes");
    assert_eq!(back, snap);
    assert!(v1::ObjectClass::try_from(back.objects[0].object_class).is_err());
}

#[test]
fn descriptor_set_holds_every_service_and_method() {
    let services = corridor_proto::services();
    let names: Vec<&str> = services.iter().map(|s| s.name.as_str()).collect();
    for want in corridor_proto::SERVICES {
        assert!(names.contains(&want), "{want} missing from {names:?}");
    }
    assert_eq!(names.len(), corridor_proto::SERVICES.len());
    let methods = |svc: &str| -> Vec<String> {
        services
            .iter()
            .find(|s| s.name == svc)
            .map(|s| s.methods.iter().map(|m| m.name.clone()).collect())
            .unwrap_or_default()
    };
    assert_eq!(methods("corridor.v1.EdgeIngest"), ["Stream"]);
    assert_eq!(
        methods("corridor.v1.WorldState"),
        ["GetSnapshot", "Subscribe", "GetTrackHistory"]
    );
    assert_eq!(
        methods("corridor.v1.Occupancy"),
        ["ListZones", "GetOccupancy", "QueryOccupancy"]
    );
    assert_eq!(methods("corridor.v1.Fleet"), ["ListNodes", "GetNode"]);

    // Streaming shapes are part of the contract.
    let ingest = services
        .iter()
        .find(|s| s.name == "corridor.v1.EdgeIngest")
        .unwrap();
    let stream = &ingest.methods[0];
    assert!(stream.client_streaming && stream.server_streaming);
    let world = services
        .iter()
        .find(|s| s.name == "corridor.v1.WorldState")
        .unwrap();
    let subscribe = &world.methods[1];
    assert!(!subscribe.client_streaming && subscribe.server_streaming);

    // Reflection needs the imports too (self-contained set).
    let fds = corridor_proto::file_descriptor_set();
    let files: Vec<&str> = fds.file.iter().map(|f| f.name()).collect();
    for f in &fds.file {
        for dep in &f.dependency {
            assert!(files.contains(&dep.as_str()), "{dep} not in the set");
        }
    }
}

/// Every service and RPC carries a comment, and every floating-point field
/// names its unit (or is a probability, score, statistic, or matrix whose
/// unit the message documents).
#[test]
fn contract_documents_services_and_names_units() {
    let fds = corridor_proto::file_descriptor_set();
    let unitless_ok = [
        "class_probability",
        "existence_probability",
        "min_existence_probability",
        "score",
        "intensity",
        "row_major",
        "distortion",
        "projection_map_to_px",
        "mean",
    ];
    let units = [
        "_m", "_m2", "_s", "_mps", "_rad", "_radps", "_px", "_hz", "_ns",
    ];
    let mut problems = Vec::new();
    for file in fds
        .file
        .iter()
        .filter(|f| f.package() == corridor_proto::PACKAGE)
    {
        let info = file.source_code_info.as_ref().expect("source info kept");
        let commented = |path: &[i32]| {
            info.location
                .iter()
                .any(|l| l.path == path && !l.leading_comments().trim().is_empty())
        };
        for (si, svc) in file.service.iter().enumerate() {
            let si = i32::try_from(si).unwrap();
            // 6 = FileDescriptorProto.service, 2 = ServiceDescriptorProto.method
            if !commented(&[6, si]) {
                problems.push(format!("service {} has no comment", svc.name()));
            }
            for (mi, m) in svc.method.iter().enumerate() {
                let mi = i32::try_from(mi).unwrap();
                if !commented(&[6, si, 2, mi]) {
                    problems.push(format!("rpc {}.{} has no comment", svc.name(), m.name()));
                }
            }
        }
        for msg in &file.message_type {
            for field in &msg.field {
                let float = matches!(field.r#type(), Type::Double | Type::Float);
                let name = field.name();
                if float && !unitless_ok.contains(&name) && !units.iter().any(|u| name.ends_with(u))
                {
                    problems.push(format!("{}.{name} has no unit suffix", msg.name()));
                }
                if name.contains("time") || name.contains("stamp") {
                    let int64 = field.r#type() == Type::Int64;
                    if !int64 || !(name.ends_with("_unix_ns") || name.ends_with("_ns")) {
                        problems.push(format!(
                            "{}.{name}: instants are int64 *_unix_ns",
                            msg.name()
                        ));
                    }
                }
            }
        }
    }
    assert!(problems.is_empty(), "{problems:#?}");
}
