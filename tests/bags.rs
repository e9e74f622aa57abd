//! Bags made by a peer: `scripts/crosscheck/write_bags.py` writes simulator
//! output with the Python `rosbags` library as a ROS 1 bag, a ROS 2 MCAP
//! bag, a ROS 2 sqlite3 bag and a Humble-style sqlite3 bag without stored
//! definitions — four point layouts and three detection message types — and
//! corridor must read back exactly what was written.

mod common;

use std::ops::ControlFlow;
use std::path::Path;

use corridor_perception::geometry::Iso3;
use corridor_sensor_io::msgs::{self, CameraInfo, Detections, KnownType, PointCloud2};
use corridor_sensor_io::scan::{self, RingSource};
use corridor_sensor_io::{Bag, Format};
use corridor_sim::detector::BoxClass;
use corridor_sim::render::{NodeFrame, RenderOptions, Renderer};
use corridor_sim::scenario::{ScenarioSpec, Scene};
use serde_json::{Value, json};

const FRAMES: u64 = 4;
const NODE: usize = 0;

struct Written {
    renderer: Renderer,
    frames: Vec<NodeFrame>,
    /// Per-point time written to the bags (from the firing azimuth).
    times: Vec<Vec<f32>>,
    input: Value,
}

fn class_id(c: BoxClass) -> &'static str {
    match c {
        BoxClass::Person => "person",
        BoxClass::Foot => "foot",
        BoxClass::Bed => "bed",
        BoxClass::Robot => "robot",
    }
}

fn label(c: BoxClass) -> u32 {
    c as u32
}

fn tf(parent: &str, child: &str, t: &Iso3) -> Value {
    let tr = t.translation;
    json!({"parent": parent, "child": child, "t": [tr.x, tr.y, tr.z], "q": t.rotation.to_quaternion()})
}

/// Packed records as write_bags.py reads them: x y z intensity (f32), ring (u16), time (f32).
fn write_points(path: &Path, f: &NodeFrame, times: &[f32]) {
    let mut b = Vec::with_capacity(f.points.len() * 22);
    for (p, t) in f.points.iter().zip(times) {
        for v in [p.x_m, p.y_m, p.z_m, p.intensity] {
            b.extend(v.to_le_bytes());
        }
        b.extend(p.ring.to_le_bytes());
        b.extend(t.to_le_bytes());
    }
    std::fs::write(path, b).unwrap();
}

fn write_input(dir: &Path, frame_count: u64) -> Written {
    write_input_of(dir, frame_count, NODE)
}

fn write_input_of(dir: &Path, frame_count: u64, node_index: usize) -> Written {
    let scene = Scene::build(
        corridor_sim::site::Site::hospital_hall(),
        ScenarioSpec::named("four-people", 3).unwrap(),
    )
    .unwrap();
    let renderer = Renderer::new(scene, RenderOptions::default());
    let node = renderer.scene.site.nodes[node_index].clone();
    let geometry = node.lidar_geometry();
    let period_s = 1.0 / geometry.rate_hz;
    let frames: Vec<NodeFrame> = (0..frame_count)
        .map(|k| renderer.node_frame(node_index, k))
        .collect();
    let times: Vec<Vec<f32>> = frames
        .iter()
        .map(|f| {
            f.points
                .iter()
                .map(|p| (f64::from(p.azimuth_rad) / std::f64::consts::TAU * period_s) as f32)
                .collect()
        })
        .collect();
    let cam = &renderer.cameras(node_index)[0];
    let k = &cam.intrinsics;
    let lidar = format!("{}/lidar", node.id);
    let base = format!("{}/base", node.id);
    let optical = format!("{}/{}", node.id, cam.id);
    let lidar_to_optical = node.lidar_to_map().inverse().compose(&cam.optical_to_map);
    let frames_json: Vec<Value> = frames
        .iter()
        .zip(&times)
        .enumerate()
        .map(|(k, (f, t))| {
            let file = format!("points_{k}.bin");
            write_points(&dir.join(&file), f, t);
            let boxes: Vec<Value> = f.cameras[0]
                .detections
                .iter()
                .map(|d| {
                    json!({"class_id": class_id(d.class), "label": label(d.class), "score": d.score, "box": d.box_px})
                })
                .collect();
            json!({"stamp_ns": f.capture_unix_ns, "points": file, "boxes": boxes})
        })
        .collect();
    let input = json!({
        "node": node.id,
        "lidar_frame": lidar,
        "rings": geometry.rings(),
        "frames": frames_json,
        "camera": {
            "frame_id": optical,
            "width": k.width_px, "height": k.height_px,
            "k": [k.fx_px, 0.0, k.cx_px, 0.0, k.fy_px, k.cy_px, 0.0, 0.0, 1.0],
            "d": [0.0, 0.0, 0.0, 0.0, 0.0],
            "r": [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            "p": [k.fx_px, 0.0, k.cx_px, 0.0, 0.0, k.fy_px, k.cy_px, 0.0, 0.0, 0.0, 1.0, 0.0],
        },
        "tf_static": [
            tf("map", &base, &node.ground_to_map()),
            tf(&base, &lidar, &node.lidar_to_ground()),
            tf(&lidar, &optical, &lidar_to_optical),
        ],
    });
    std::fs::write(dir.join("input.json"), serde_json::to_vec(&input).unwrap()).unwrap();
    Written {
        renderer,
        frames,
        times,
        input,
    }
}

/// `frames` simulator frames written as the bag `only` (a write_bags.py
/// name) under `dir/bags`.
fn simulated_bag(
    python: &Path,
    dir: &Path,
    frames: u64,
    only: &str,
) -> (Written, std::path::PathBuf) {
    simulated_bag_of(python, dir, frames, only, NODE)
}

/// As [`simulated_bag`], for node `node_index` of the site.
fn simulated_bag_of(
    python: &Path,
    dir: &Path,
    frames: u64,
    only: &str,
    node_index: usize,
) -> (Written, std::path::PathBuf) {
    let w = write_input_of(dir, frames, node_index);
    let out = dir.join("bags");
    common::crosscheck(
        python,
        "write_bags.py",
        &[
            dir.join("input.json").as_os_str(),
            out.as_os_str(),
            "--only".as_ref(),
            only.as_ref(),
        ],
    );
    (w, out)
}

/// The point layout each bag was written with (see write_bags.py).
#[derive(Debug, Clone, Copy, PartialEq)]
enum Layout {
    Velodyne,
    Ouster,
    Xyz64Be,
}

fn check_bag(w: &Written, path: &Path, format: Format, layout: Layout) {
    check_bag_as(w, path, format, layout, format == Format::Ros1);
}

/// `ros1_messages`: the ROS 1 vision_msgs layout (integer ids; two hypotheses).
fn check_bag_as(w: &Written, path: &Path, format: Format, layout: Layout, ros1_messages: bool) {
    let bag = Bag::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert_eq!(bag.format, format, "{}", path.display());
    let name = path.file_name().unwrap().to_string_lossy().into_owned();
    let info = bag.info().unwrap();
    let count = |topic: &str| {
        info.topics
            .iter()
            .find(|t| t.topic == topic)
            .map(|t| t.count)
    };
    let node = &w.input["node"].as_str().unwrap();
    assert_eq!(
        count(&format!("/{node}/lidar/points")),
        Some(FRAMES),
        "{name}"
    );
    assert_eq!(count("/tf_static"), Some(1), "{name}");
    let rate = info
        .topics
        .iter()
        .find(|t| t.topic == "/tf")
        .unwrap()
        .rate_hz()
        .unwrap();
    assert!((rate - 10.0).abs() < 1e-6, "{name}: /tf at {rate} Hz");

    let geometry = w.renderer.scene.site.nodes[NODE].lidar_geometry();
    let cam = &w.input["camera"];
    let (mut clouds, mut infos, mut dets, mut tfs) = (0, 0, 0, 0);
    bag.for_each(
        |_| true,
        |conn, log_ns, data| {
            let m = Bag::decode(conn, data).unwrap_or_else(|e| panic!("{name}: {e}"));
            match KnownType::of(&conn.msgtype) {
                Some(KnownType::PointCloud2) => {
                    let k = clouds;
                    clouds += 1;
                    let f = &w.frames[k];
                    assert_eq!(log_ns, f.capture_unix_ns);
                    let c = PointCloud2::from_message(&m).unwrap();
                    assert_eq!(c.header.stamp_ns, f.capture_unix_ns, "{name}");
                    assert_eq!(c.header.frame_id, format!("{node}/lidar"));
                    let pts = c.points().unwrap();
                    let n = f.points.len();
                    match layout {
                        Layout::Ouster => {
                            assert_eq!(c.height, 4);
                            assert_eq!(pts.len(), 4 * n.div_ceil(4), "{name}: organized grid");
                            assert!(
                                pts[n..].iter().all(|p| p.x_m.is_nan()),
                                "{name}: NaN filler"
                            );
                        }
                        _ => assert_eq!(pts.len(), n, "{name}"),
                    }
                    for (i, (got, want)) in pts.iter().zip(&f.points).enumerate() {
                        let ctx = || format!("{name} frame {k} point {i}");
                        assert_eq!(
                            (got.x_m.to_bits(), got.y_m.to_bits(), got.z_m.to_bits()),
                            (want.x_m.to_bits(), want.y_m.to_bits(), want.z_m.to_bits()),
                            "{}",
                            ctx()
                        );
                        let t = w.times[k][i];
                        match layout {
                            Layout::Velodyne => {
                                assert_eq!(
                                    got.intensity.to_bits(),
                                    want.intensity.to_bits(),
                                    "{}",
                                    ctx()
                                );
                                assert_eq!(got.ring, Some(want.ring), "{}", ctx());
                                assert_eq!(got.time_offset_s, Some(f64::from(t)), "{}", ctx());
                            }
                            Layout::Ouster => {
                                assert_eq!(
                                    got.intensity.to_bits(),
                                    want.intensity.to_bits(),
                                    "{}",
                                    ctx()
                                );
                                let rings = geometry.rings() as u16;
                                assert_eq!(
                                    got.ring,
                                    Some(rings - 1 - want.ring),
                                    "{}: top-down",
                                    ctx()
                                );
                                let dt = got.time_offset_s.unwrap() - f64::from(t);
                                assert!(dt.abs() <= 0.5e-9, "{}: t off by {dt}", ctx());
                            }
                            Layout::Xyz64Be => {
                                assert_eq!(
                                    (got.ring, got.time_offset_s),
                                    (None, None),
                                    "{}",
                                    ctx()
                                );
                            }
                        }
                    }
                    // In corridor's conventions every layout gives the simulator's rings.
                    let s = scan::to_scan(&pts, &geometry).unwrap();
                    let expected_source = match layout {
                        Layout::Velodyne => RingSource::Field,
                        Layout::Ouster => RingSource::FieldReversed,
                        Layout::Xyz64Be => RingSource::Elevation,
                    };
                    assert_eq!(s.ring_source, expected_source, "{name}");
                    let kept: Vec<_> = f
                        .points
                        .iter()
                        .filter(|p| p.range_m >= geometry.min_range_m as f32)
                        .collect();
                    assert_eq!(s.points.len(), kept.len(), "{name}");
                    let same_ring = s
                        .points
                        .iter()
                        .zip(&kept)
                        .filter(|(a, b)| a.ring == b.ring)
                        .count();
                    assert_eq!(same_ring, kept.len(), "{name}: rings in elevation order");
                }
                Some(KnownType::CameraInfo) => {
                    infos += 1;
                    let c = CameraInfo::from_message(&m).unwrap();
                    assert_eq!(c.header.frame_id, cam["frame_id"].as_str().unwrap());
                    assert_eq!(u64::from(c.width), cam["width"].as_u64().unwrap());
                    let arr = |v: &Value| {
                        v.as_array()
                            .unwrap()
                            .iter()
                            .map(|x| x.as_f64().unwrap())
                            .collect::<Vec<_>>()
                    };
                    assert_eq!(c.k.to_vec(), arr(&cam["k"]), "{name}");
                    assert_eq!(c.p.to_vec(), arr(&cam["p"]), "{name}");
                    assert_eq!(c.d, arr(&cam["d"]), "{name}");
                }
                Some(KnownType::Tf) => {
                    tfs += 1;
                    let t = msgs::transforms(&m).unwrap();
                    let want = w.input["tf_static"].as_array().unwrap();
                    let n = if conn.topic == "/tf_static" { 3 } else { 1 };
                    assert_eq!(t.len(), n, "{name} {}", conn.topic);
                    for (got, want) in t.iter().zip(want) {
                        assert_eq!(got.parent, want["parent"].as_str().unwrap());
                        assert_eq!(got.child, want["child"].as_str().unwrap());
                        let f = |v: &Value, i: usize| v.as_array().unwrap()[i].as_f64().unwrap();
                        for i in 0..3 {
                            assert_eq!(
                                got.translation_m[i].to_bits(),
                                f(&want["t"], i).to_bits(),
                                "{name}"
                            );
                        }
                        for i in 0..4 {
                            assert_eq!(
                                got.rotation[i].to_bits(),
                                f(&want["q"], i).to_bits(),
                                "{name}"
                            );
                        }
                    }
                }
                Some(k @ (KnownType::Detection2DArray | KnownType::BoundingBoxArray)) => {
                    let f = &w.frames[dets];
                    dets += 1;
                    let d = if k == KnownType::Detection2DArray {
                        Detections::from_detection2d_array(&m).unwrap()
                    } else {
                        Detections::from_bounding_box_array(&m).unwrap()
                    };
                    assert_eq!(d.header.stamp_ns, f.capture_unix_ns);
                    let want = &f.cameras[0].detections;
                    assert_eq!(d.boxes.len(), want.len(), "{name}");
                    for (got, want) in d.boxes.iter().zip(want) {
                        for i in 0..4 {
                            assert!(
                                (got.box_px[i] - want.box_px[i]).abs() < 1e-9,
                                "{name}: {got:?} vs {want:?}"
                            );
                        }
                        let (label, score_ok) = match (ros1_messages, k) {
                            // ROS 1 vision_msgs: integer ids; the better of two hypotheses.
                            (true, _) => (
                                label(want.class).to_string(),
                                got.score.to_bits() == want.score.to_bits(),
                            ),
                            (_, KnownType::Detection2DArray) => (
                                class_id(want.class).to_owned(),
                                got.score.to_bits() == want.score.to_bits(),
                            ),
                            // jsk stores the score as float32.
                            _ => (
                                label(want.class).to_string(),
                                got.score.to_bits() == f64::from(want.score as f32).to_bits(),
                            ),
                        };
                        assert_eq!(got.label, label, "{name}");
                        assert!(score_ok, "{name}: score {} vs {}", got.score, want.score);
                    }
                }
                None => panic!("{name}: unexpected type {}", conn.msgtype),
            }
            ControlFlow::Continue(())
        },
    )
    .unwrap();
    assert_eq!(
        (clouds, infos, dets, tfs),
        (
            FRAMES as usize,
            FRAMES as usize,
            FRAMES as usize,
            FRAMES as usize + 1
        ),
        "{name}"
    );
}

#[test]
fn bags_written_by_rosbags_read_back_exactly() {
    let Some(python) = common::python() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let w = write_input(dir.path(), FRAMES);
    assert!(w.frames.iter().all(|f| !f.points.is_empty()));
    assert!(
        w.frames.iter().any(|f| !f.cameras[0].detections.is_empty()),
        "the test needs some boxes"
    );
    let out = dir.path().join("bags");
    let summary = common::crosscheck(
        &python,
        "write_bags.py",
        &[dir.path().join("input.json").as_os_str(), out.as_os_str()],
    );
    assert_eq!(summary["ros1.bag"], json!(1 + 4 * FRAMES));
    check_bag(&w, &out.join("ros1.bag"), Format::Ros1, Layout::Velodyne);
    check_bag(
        &w,
        &out.join("ros1_bz2.bag"),
        Format::Ros1,
        Layout::Velodyne,
    );
    check_bag_as(
        &w,
        &out.join("ros1.mcap"),
        Format::Mcap,
        Layout::Velodyne,
        true,
    );
    check_bag(&w, &out.join("ros2_mcap"), Format::Mcap, Layout::Ouster);
    check_bag(
        &w,
        &out.join("ros2_sqlite3"),
        Format::Sqlite3,
        Layout::Xyz64Be,
    );
    // No definitions stored: the built-in Humble ones decode it the same.
    check_bag(
        &w,
        &out.join("ros2_humble_sqlite3"),
        Format::Sqlite3,
        Layout::Xyz64Be,
    );
    // The storage file alone opens as well as its directory.
    let mcap_file = std::fs::read_dir(out.join("ros2_mcap"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.extension().is_some_and(|e| e == "mcap"))
        .unwrap();
    check_bag(&w, &mcap_file, Format::Mcap, Layout::Ouster);

    // `corridor bag info` lists what was written.
    let text = common::run_ok(&[
        std::ffi::OsStr::new("bag"),
        "info".as_ref(),
        out.join("ros1.bag").as_os_str(),
    ]);
    let text = String::from_utf8(text.stdout).unwrap();
    assert!(text.contains("ROS 1 bag"), "{text}");
    let line = text.lines().find(|l| l.starts_with("/tf ")).expect(&text);
    assert!(
        line.contains("tf2_msgs/TFMessage")
            && line.contains(&FRAMES.to_string())
            && line.contains("10.00 Hz"),
        "{line}"
    );
    let j = common::run_ok(&[
        "bag".as_ref(),
        "info".as_ref(),
        out.join("ros2_sqlite3").as_os_str(),
        "--json".as_ref(),
    ]);
    let j: Value = serde_json::from_slice(&j.stdout).unwrap();
    assert_eq!(j["format"], "rosbag2 sqlite3");
    assert_eq!(j["topics"].as_array().unwrap().len(), 5);
}

#[test]
fn broken_bags_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let junk = dir.path().join("junk.bag");
    std::fs::write(&junk, b"not a bag at all").unwrap();
    let e = Bag::open(&junk).unwrap_err().to_string();
    assert!(e.contains("not a bag corridor can read"), "{e}");
    // A ROS 1 bag that was never closed: index_pos 0.
    let mut open_bag = b"#ROSBAG V2.0\n".to_vec();
    let fields: Vec<u8> = [
        b"op=\x03".to_vec(),
        [b"index_pos=".to_vec(), 0_u64.to_le_bytes().to_vec()].concat(),
    ]
    .iter()
    .flat_map(|f| [(f.len() as u32).to_le_bytes().to_vec(), f.clone()].concat())
    .collect();
    open_bag.extend((fields.len() as u32).to_le_bytes());
    open_bag.extend(&fields);
    open_bag.extend(4_u32.to_le_bytes());
    open_bag.extend(b"    ");
    let unclosed = dir.path().join("unclosed.bag");
    std::fs::write(&unclosed, &open_bag).unwrap();
    let e = Bag::open(&unclosed).unwrap_err().to_string();
    assert!(e.contains("rosbag reindex"), "{e}");
    let empty = dir.path().join("empty_dir");
    std::fs::create_dir(&empty).unwrap();
    assert!(Bag::open(&empty).is_err());
    // The CLI says the same and fails.
    let out = common::corridor()
        .args(["bag", "info"])
        .arg(&junk)
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("not a bag"));
}

/// A bag of simulator frames replayed through the edge agent's bag source
/// gives the node pipeline exactly what the simulator gives it: LiDAR pose
/// and camera calibration from tf + CameraInfo, rings back in elevation
/// order from a top-down organized cloud, detections matched by stamp and
/// mapped to classes — so the tracks are the same.
#[test]
fn a_bag_replays_through_the_node_pipeline_like_the_simulator() {
    use corridor_edge_agent::bag_source::BagReplay;
    use corridor_edge_agent::config::{BagCamera, BagSource, ClassMap, PerceptionSection};
    use corridor_edge_agent::pipeline::{NodePipeline, StageTimes};

    let Some(python) = common::python() else {
        return;
    };
    const N: u64 = 30;
    let dir = tempfile::tempdir().unwrap();
    let (w, out) = simulated_bag(&python, dir.path(), N, "ros2_mcap");
    // One ROI for both sides: the simulator's, as a map_server file.
    let site = &w.renderer.scene.site;
    let rig = corridor_sim::lidar::LidarRig::new(site, &site.nodes[NODE]);
    let roi = corridor_sim::eval::learn_roi(site, &rig, 10, 3).unwrap();
    std::fs::write(dir.path().join("roi.pgm"), roi.grid.to_pgm()).unwrap();
    std::fs::write(dir.path().join("roi.yaml"), roi.grid.to_yaml("roi.pgm")).unwrap();
    let perception = PerceptionSection {
        roi_map: Some(dir.path().join("roi.yaml")),
        ..PerceptionSection::default()
    };

    let node = &site.nodes[NODE];
    let config = BagSource {
        path: out.join("ros2_mcap"),
        lidar_topic: format!("/{}/lidar/points", node.id),
        lidar: node.lidar.clone(),
        map_frame: "map".into(),
        cameras: vec![BagCamera {
            info_topic: format!("/{}/cam0/camera_info", node.id),
            detections_topic: format!("/{}/cam0/detections", node.id),
            rectified: false,
        }],
        classes: ClassMap::default(),
        as_fast_as_possible: true,
        looped: false,
    };
    let replay = BagReplay::open(&config, &node.id, 10).unwrap();
    assert!((replay.rate_hz - 10.0).abs() < 1e-6, "{}", replay.rate_hz);
    assert_eq!(replay.unmapped_boxes, 0);
    // tf and CameraInfo place the sensors where the site has them.
    let err = |a: &Iso3, b: &Iso3| {
        let (a, b) = (a.to_row_major(), b.to_row_major());
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f64::max)
    };
    assert!(err(&replay.lidar_to_map, &rig.lidar_to_map) < 1e-12);
    let cam = &w.renderer.cameras(NODE)[0];
    assert_eq!(replay.cameras.len(), 1);
    assert_eq!(replay.cameras[0].intrinsics, cam.intrinsics);
    assert!(err(&replay.cameras[0].optical_to_map, &cam.optical_to_map) < 1e-12);

    let epoch = w.renderer.options.start_unix_ns;
    let mut from_bag = NodePipeline::for_bag(&replay, epoch, &perception).unwrap();
    let mut reference = NodePipeline::from_parts(
        rig.geometry.clone(),
        rig.lidar_to_map,
        corridor_perception::roi::Roi {
            grid: corridor_edge_agent::roi::load_map(&dir.path().join("roi.yaml")).unwrap(),
            band: corridor_perception::roi::HeightBand::default(),
        },
        vec![cam.clone()],
        epoch,
        &perception,
    );
    let mut tracked = 0;
    for (k, want) in w.frames.iter().enumerate() {
        let got = replay.frames.next_frame().expect("a frame per scan");
        assert_eq!(got.capture_unix_ns, want.capture_unix_ns);
        assert_eq!(
            got.points.len(),
            want.points.len(),
            "frame {k}: NaN filler dropped"
        );
        assert!(
            got.points
                .iter()
                .zip(&want.points)
                .all(|(a, b)| a.ring == b.ring)
        );
        assert_eq!(
            got.cameras[0].detections.len(),
            want.cameras[0].detections.len()
        );
        let mut want = want.clone();
        want.cameras.truncate(1);
        let a = from_bag.process(&got, StageTimes::default());
        let b = reference.process(&want, StageTimes::default());
        assert_eq!(a.points_in_roi, b.points_in_roi, "frame {k}");
        assert_eq!(a.objects.len(), b.objects.len(), "frame {k}");
        for (x, y) in a.objects.iter().zip(&b.objects) {
            assert_eq!((x.id, x.object_class), (y.id, y.object_class), "frame {k}");
            let (sx, sy) = (x.state.as_ref().unwrap(), y.state.as_ref().unwrap());
            assert!(
                (sx.x_m - sy.x_m).abs() < 1e-6 && (sx.y_m - sy.y_m).abs() < 1e-6,
                "frame {k}"
            );
        }
        tracked = tracked.max(a.objects.len());
    }
    assert!(
        replay.frames.next_frame().is_none(),
        "the bag ends after its scans"
    );
    assert!(tracked >= 2, "the test must track people: {tracked}");
}

/// `corridor edge` with a `[source] kind = "bag"` config, as the README's
/// "run on your own recording" shows it, streams a whole bag to a server.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn corridor_edge_streams_a_bag_to_the_server() {
    let Some(python) = common::python() else {
        return;
    };
    const N: u64 = 20;
    let dir = tempfile::tempdir().unwrap();
    let (w, out) = simulated_bag(&python, dir.path(), N, "ros1.bag");
    let token = common::NODE_A_TOKEN;
    let server = common::server_with_node_a(dir.path()).await;
    let addr = format!("http://{}", server.grpc_addr);
    let node = &w.renderer.scene.site.nodes[NODE];
    let node_toml = format!(
        r#"[node]
id = "node-a"
token = "{token}"
server = "{addr}"

[source]
kind = "bag"
path = "{bag}"
lidar_topic = "/{id}/lidar/points"
lidar = "{lidar}"
as_fast_as_possible = true

[[source.cameras]]
info_topic = "/{id}/cam0/camera_info"
detections_topic = "/{id}/cam0/detections"

[source.classes]
person = ["0"]
foot = ["1"]
bed = ["2"]
"#,
        bag = out.join("ros1.bag").display(),
        id = node.id,
        lidar = node.lidar,
    );
    let config = dir.path().join("node.toml");
    // `corridor edge --check` finds the bag's topics, and names one it lacks
    let wrong = dir.path().join("wrong.toml");
    std::fs::write(&wrong, node_toml.replace("/lidar/points", "/lidar/pointz")).unwrap();
    std::fs::write(&config, node_toml).unwrap();
    let checked = common::run_ok(&[
        "edge".as_ref(),
        "--config".as_ref(),
        config.as_os_str(),
        "--check".as_ref(),
    ]);
    let said = String::from_utf8_lossy(&checked.stdout);
    assert!(
        said.contains(&format!(
            "ros1.bag (/{}/lidar/points and 1 camera(s))",
            node.id
        )),
        "{said}"
    );
    let refused = common::corridor()
        .args(["edge", "--check", "--config"])
        .arg(&wrong)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&refused.stderr);
    assert!(
        !refused.status.success()
            && err.contains(&format!(
                "no sensor_msgs/PointCloud2 on /{}/lidar/pointz",
                node.id
            )),
        "{err}"
    );
    let edge = tokio::task::spawn_blocking(move || {
        common::corridor()
            .args(["edge", "--config"])
            .arg(&config)
            .env("RUST_LOG", "warn")
            .output()
    });
    let edge = tokio::time::timeout(std::time::Duration::from_secs(120), edge)
        .await
        .expect("the agent ends at the end of the bag")
        .unwrap()
        .unwrap();
    let stderr = String::from_utf8_lossy(&edge.stderr);
    assert!(edge.status.success(), "{stderr}");
    assert!(
        stderr.contains(&format!("{N} frames, {N} lists sent")),
        "{stderr}"
    );
    let counters = common::first_node_counters(&addr).await;
    assert_eq!(
        (counters.lists_accepted, counters.lists_rejected),
        (N, 0),
        "{counters:?}"
    );
    server.shutdown().await.unwrap();
}

/// Table II on a recording: `corridor eval local --bag … --labels …` on a
/// bag of simulator frames, labelled with the simulator's visible ground
/// truth as a `corridor metrics` CSV and as a CVAT video export of BEV
/// boxes, scores every method exactly as the simulator's own evaluation of
/// the same frames does.
#[test]
fn eval_local_on_a_labelled_bag_scores_as_the_simulator() {
    use corridor_sensor_io::labels::{self, BevGeometry, Labels};
    let Some(python) = common::python() else {
        return;
    };
    const N: u64 = 40;
    let dir = tempfile::tempdir().unwrap();
    let (w, out) = simulated_bag(&python, dir.path(), N, "ros2_mcap");
    let site = &w.renderer.scene.site;
    let node = &site.nodes[NODE];
    let rig = corridor_sim::lidar::LidarRig::new(site, node);
    let roi = corridor_sim::eval::learn_roi(site, &rig, 10, 3).unwrap();
    std::fs::write(dir.path().join("roi.pgm"), roi.grid.to_pgm()).unwrap();
    std::fs::write(dir.path().join("roi.yaml"), roi.grid.to_yaml("roi.pgm")).unwrap();

    // Labels: what the node can see, frame by frame.
    let mut table = Labels::new();
    let mut csv = String::from("frame,id,x,y\n");
    for (k, f) in w.frames.iter().enumerate() {
        let gt =
            corridor_sim::eval::visible_ground_truth(&w.renderer, &roi, &rig, &f.points, k as u64);
        for l in &gt {
            csv += &format!("{k},{},{},{}\n", l.id, l.x_m, l.y_m);
        }
        if !gt.is_empty() {
            table.insert(k as u64, gt);
        }
    }
    assert!(table.len() as u64 > N / 2, "people in view");
    std::fs::write(dir.path().join("labels.csv"), &csv).unwrap();
    let bev = BevGeometry {
        resolution_m: 0.04,
        origin_x_m: -2.0,
        origin_y_m: -3.0,
    };
    std::fs::write(
        dir.path().join("labels.xml"),
        labels::to_cvat_video(&table, &bev, 1000, 600, "person", 0.6, 25.0),
    )
    .unwrap();

    // The simulator's scoring of the same frames, same ROI, same camera.
    let (first, last) = (
        *table.keys().next().unwrap(),
        *table.keys().next_back().unwrap(),
    );
    let period_s = 1.0 / node.lidar_geometry().rate_hz;
    let frames = w.frames.iter().enumerate().map(|(k, f)| {
        let k = k as u64;
        let mut f = f.clone();
        f.cameras.truncate(1);
        let gt = (first..=last)
            .contains(&k)
            .then(|| table.get(&k).cloned().unwrap_or_default());
        (k, k as f64 * period_s, f, gt)
    });
    let reference = corridor_sim::eval::eval_node_frames(
        &rig.geometry,
        rig.lidar_to_map,
        &roi,
        &w.renderer.cameras(NODE)[..1],
        frames,
        &corridor_sim::eval::NodeSettings::default(),
        0.5,
    );

    let node_toml = format!(
        "[node]\nid = \"{id}\"\ntoken = \"token-of-node-a\"\n[source]\nkind = \"bag\"\npath = \"unused\"\nlidar_topic = \"/{id}/lidar/points\"\nlidar = \"{lidar}\"\n[[source.cameras]]\ninfo_topic = \"/{id}/cam0/camera_info\"\ndetections_topic = \"/{id}/cam0/detections\"\n[perception]\nroi_map = \"{roi}\"\n",
        id = node.id,
        lidar = node.lidar,
        roi = dir.path().join("roi.yaml").display(),
    );
    std::fs::write(dir.path().join("node.toml"), node_toml).unwrap();
    let run = |labels: &str, extra: &[&str]| -> Vec<Value> {
        let json = dir.path().join(format!("{labels}.json"));
        let mut args: Vec<std::ffi::OsString> =
            ["eval", "local", "-q", "--bag"].map(Into::into).to_vec();
        args.push(out.join("ros2_mcap").into());
        args.extend(["--node-config".into(), dir.path().join("node.toml").into()]);
        args.extend([
            "--labels".into(),
            dir.path().join(labels).into(),
            "--json".into(),
            json.clone().into(),
        ]);
        args.extend(extra.iter().map(Into::into));
        let args: Vec<&std::ffi::OsStr> = args.iter().map(std::ffi::OsString::as_os_str).collect();
        let text = String::from_utf8(common::run_ok(&args).stdout).unwrap();
        assert!(
            text.contains("scan-pattern") || text.contains("DBSCAN"),
            "{text}"
        );
        let v: Value = serde_json::from_slice(&std::fs::read(json).unwrap()).unwrap();
        v["rows"].as_array().unwrap().clone()
    };
    let from_csv = run("labels.csv", &[]);
    let from_cvat = run(
        "labels.xml",
        &["--bev-resolution-m", "0.04", "--bev-origin-m", "-2,-3"],
    );
    assert_eq!(from_csv.len(), reference.len());
    for ((method, want), (a, b)) in reference.iter().zip(from_csv.iter().zip(&from_cvat)) {
        assert_eq!(a["method"].as_str(), Some(*method));
        for (key, v) in [
            ("precision", want.precision),
            ("recall", want.recall),
            ("avg_de_m", want.avg_de_m),
            ("mota", want.mota),
            ("idf1", want.idf1),
        ] {
            let (x, y) = (a[key].as_f64().unwrap(), b[key].as_f64().unwrap());
            assert!(
                (x - v).abs() < 1e-9,
                "{method} {key}: bag+CSV {x} vs simulator {v}"
            );
            assert!(
                (y - v).abs() < 1e-6,
                "{method} {key}: bag+CVAT {y} vs simulator {v}"
            );
        }
    }
    assert!(
        reference.iter().any(|(_, s)| s.recall > 0.5),
        "{reference:?}"
    );
    // The methods run the node's own [perception] settings: a tracker that
    // reports no track finds nobody, in every method.
    let node_toml = std::fs::read_to_string(dir.path().join("node.toml")).unwrap();
    std::fs::write(
        dir.path().join("node.toml"),
        format!("{node_toml}[perception.tracker]\nreport_min_returns = 1000\n"),
    )
    .unwrap();
    for row in run("labels.csv", &[]) {
        assert_eq!(row["recall"].as_f64(), Some(0.0), "{row}");
    }
    // CVAT without its geometry is refused with what is missing.
    let mut bad = common::corridor();
    let bad = bad
        .args(["eval", "local", "-q", "--bag"])
        .arg(out.join("ros2_mcap"))
        .arg("--node-config")
        .arg(dir.path().join("node.toml"))
        .arg("--labels")
        .arg(dir.path().join("labels.xml"))
        .output()
        .unwrap();
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("--bev-resolution-m"));
}

/// Table III on a recording: `corridor eval delay --node-config a.toml
/// --node-config b.toml --labels …` on two nodes' bags of simulator frames
/// gives exactly the rows the simulator's Table III code gives for the same
/// node lists, delays and fusion instants.
#[test]
fn eval_delay_on_two_nodes_bags_scores_as_the_simulator() {
    use corridor_perception::metrics::Labeled;
    use corridor_perception::pipeline::LocalPipeline;
    use corridor_sim::eval_delay::{
        DelayEval, LocalRun, delay_cells, node_lists, rows_of, scan_pattern_config,
    };
    use std::collections::BTreeMap;
    let Some(python) = common::python() else {
        return;
    };
    const N: u64 = 30;
    let dir = tempfile::tempdir().unwrap();
    let mut truth: BTreeMap<u64, BTreeMap<u64, Labeled>> = BTreeMap::new();
    let mut lists = Vec::new();
    let mut configs = Vec::new();
    let mut stamps = Vec::new();
    for n in 0..2 {
        let sub = dir.path().join(format!("node{n}"));
        std::fs::create_dir(&sub).unwrap();
        let (w, out) = simulated_bag_of(&python, &sub, N, "ros1.bag", n);
        let site = &w.renderer.scene.site;
        let node = &site.nodes[n];
        let rig = corridor_sim::lidar::LidarRig::new(site, node);
        let roi = corridor_sim::eval::learn_roi(site, &rig, 10, 3).unwrap();
        std::fs::write(sub.join("roi.pgm"), roi.grid.to_pgm()).unwrap();
        std::fs::write(sub.join("roi.yaml"), roi.grid.to_yaml("roi.pgm")).unwrap();
        let pipe = LocalPipeline {
            geometry: rig.geometry.clone(),
            lidar_to_map: rig.lidar_to_map,
            roi: roi.clone(),
            config: scan_pattern_config(&Default::default()),
        };
        let period_s = 1.0 / rig.geometry.rate_hz;
        let frames = w.frames.iter().enumerate().map(|(k, f)| {
            let mut f = f.clone();
            f.cameras.truncate(1);
            (k as f64 * period_s, f)
        });
        lists.push(node_lists(
            n as u32,
            &pipe,
            &w.renderer.cameras(n)[..1],
            &Default::default(),
            frames,
            |k, nf| {
                for g in
                    corridor_sim::eval::visible_ground_truth(&w.renderer, &roi, &rig, &nf.points, k)
                {
                    truth.entry(k).or_default().insert(g.id, g);
                }
            },
        ));
        if n == 0 {
            stamps = w.frames.iter().map(|f| f.capture_unix_ns).collect();
        }
        let toml = format!(
            "[node]\nid = \"{id}\"\ntoken = \"token-of-{id}\"\n[source]\nkind = \"bag\"\npath = \"{bag}\"\nlidar_topic = \"/{id}/lidar/points\"\nlidar = \"{lidar}\"\n[[source.cameras]]\ninfo_topic = \"/{id}/cam0/camera_info\"\ndetections_topic = \"/{id}/cam0/detections\"\n[source.classes]\nperson = [\"0\"]\nfoot = [\"1\"]\nbed = [\"2\"]\n[perception]\nroi_map = \"{roi}\"\n",
            id = node.id,
            bag = out.join("ros1.bag").display(),
            lidar = node.lidar,
            roi = sub.join("roi.yaml").display(),
        );
        let config = sub.join("node.toml");
        std::fs::write(&config, toml).unwrap();
        configs.push(config);
    }
    let mut csv = String::from("frame,id,x,y\n");
    for (k, objs) in &truth {
        for l in objs.values() {
            csv += &format!("{k},{},{},{}\n", l.id, l.x_m, l.y_m);
        }
    }
    std::fs::write(dir.path().join("labels.csv"), csv).unwrap();
    let (first, last) = (
        *truth.keys().next().unwrap(),
        *truth.keys().next_back().unwrap(),
    );
    let run = LocalRun {
        lists,
        truth: (0..N)
            .map(|k| {
                (first..=last).contains(&k).then(|| {
                    truth
                        .get(&k)
                        .map(|m| m.values().copied().collect())
                        .unwrap_or_default()
                })
            })
            .collect(),
        stamps_ns: stamps,
    };
    let eval = DelayEval {
        scenarios: Vec::new(),
        delays_ms: vec![50.0, 150.0],
        sd_ms: 8.0,
        frames: N,
        seed: 4,
        gate_m: 0.5,
        fusion: corridor_perception::fusion::FusionConfig::default(),
        node: corridor_sim::eval::NodeSettings::default(),
    };
    let want_cells = delay_cells("ros1.bag", &run, &eval);
    let want = rows_of(&want_cells);

    let json = dir.path().join("delay.json");
    let mut cmd = common::corridor();
    cmd.args([
        "eval",
        "delay",
        "-q",
        "--delay-ms",
        "50,150",
        "--sd-ms",
        "8",
        "--seed",
        "4",
    ]);
    for c in &configs {
        cmd.arg("--node-config").arg(c);
    }
    let out = common::succeeds(
        cmd.arg("--labels")
            .arg(dir.path().join("labels.csv"))
            .arg("--json")
            .arg(&json),
    );
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("delay-aware") || text.contains("baseline"),
        "{text}"
    );
    let json: Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    // the beyond-noise verdicts too, from the same frames as the simulator's
    let comparisons = corridor_sim::paired::compare_methods(
        &[want_cells],
        &corridor_sim::paired::Bootstrap::default(),
    );
    let got = json["comparisons"].as_array().unwrap();
    assert_eq!(got.len(), comparisons.len());
    for (g, w) in got.iter().zip(&comparisons) {
        let w_json = serde_json::to_value(w).unwrap();
        for key in ["scenario", "delay_ms", "metric", "verdict"] {
            assert_eq!(g[key], w_json[key], "{g} vs {w_json}");
        }
        for key in ["baseline", "delay_aware", "difference", "ci_low", "ci_high"] {
            let (x, v) = (g[key].as_f64().unwrap(), w_json[key].as_f64().unwrap());
            assert!((x - v).abs() < 1e-9, "{key}: {g} vs {w_json}");
        }
    }
    let got = json["rows"].as_array().unwrap();
    assert_eq!(got.len(), want.len());
    for (g, w) in got.iter().zip(&want) {
        assert_eq!(g["method"].as_str(), Some(w.method.as_str()));
        for (key, v) in [
            ("precision", w.precision),
            ("recall", w.recall),
            ("mota", w.mota),
            ("idf1", w.idf1),
        ] {
            let x = g[key].as_f64().unwrap();
            assert!(
                (x - v).abs() < 1e-9,
                "{} {}ms {key}: bag {x} vs simulator {v}",
                w.method,
                w.delay_ms
            );
        }
        assert_eq!(g["switches"].as_u64(), Some(w.switches));
    }
    assert!(want.iter().any(|r| r.recall > 0.5), "{want:?}");
}
