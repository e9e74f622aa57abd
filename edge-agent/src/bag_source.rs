//! A node's frames from a ROS bag: PointCloud2 scans put into corridor's
//! ring conventions, cameras calibrated from CameraInfo and placed by tf,
//! 2D detections matched to each scan by stamp.
//!
//! Opening reads the bag once for everything but the scans (tf, camera
//! info, detections: small) and the first scans (for a learned ROI); a
//! reader thread then decodes the scans a few frames ahead, like the MCAP
//! replay.

use std::collections::HashMap;
use std::ops::ControlFlow;

use corridor_perception::camera::{Camera, Distortion, Intrinsics};
use corridor_perception::geometry::{Iso3, LidarGeometry, Vec3};
use corridor_sensor_io::msgs::{self, CameraInfo, Detections, KnownType, PointCloud2};
use corridor_sensor_io::tf::TfTree;
use corridor_sensor_io::{Bag, Connection, scan};
use corridor_sim::detector::{BoxClass, SimDetection};
use corridor_sim::lidar::LidarPoint;
use corridor_sim::render::{CameraFrame, NodeFrame};

use crate::config::{BagSource as BagConfig, ClassMap};
use crate::source::{FrameStream, SourceError};

/// Detections of one camera, by stamp.
type Shots = Vec<(i64, Vec<SimDetection>)>;

/// A bag opened for one node.
#[derive(Debug)]
pub struct BagReplay {
    pub geometry: LidarGeometry,
    /// The LiDAR's pose in the map frame (from tf at the first scan).
    pub lidar_to_map: Iso3,
    pub cameras: Vec<Camera>,
    /// The first scans in the map frame (for a learned ROI).
    pub first_scans_map: Vec<Vec<Vec3>>,
    pub frames: FrameStream,
    /// First and last scan stamp.
    pub span_unix_ns: (i64, i64),
    /// The scans' mean rate.
    pub rate_hz: f64,
    /// Detector boxes whose label no class maps to (ignored).
    pub unmapped_boxes: u64,
}

fn class_of(classes: &ClassMap, label: &str) -> Option<BoxClass> {
    let has = |v: &[String]| v.iter().any(|l| l == label);
    if has(&classes.person) {
        Some(BoxClass::Person)
    } else if has(&classes.foot) {
        Some(BoxClass::Foot)
    } else if has(&classes.bed) {
        Some(BoxClass::Bed)
    } else if has(&classes.robot) {
        Some(BoxClass::Robot)
    } else {
        None
    }
}

/// A scan in corridor's conventions as the pipeline takes it.
fn lidar_points(cloud: &PointCloud2, geometry: &LidarGeometry) -> Result<Vec<LidarPoint>, String> {
    let pts = cloud.points().map_err(|e| e.to_string())?;
    let scan = scan::to_scan(&pts, geometry).map_err(|e| e.to_string())?;
    Ok(scan
        .points
        .iter()
        .map(|p| LidarPoint {
            x_m: p.x_m,
            y_m: p.y_m,
            z_m: p.z_m,
            intensity: p.intensity,
            ring: p.ring,
            azimuth_rad: p.azimuth_rad,
            range_m: p.range_m,
            ground_truth_id: 0,
        })
        .collect())
}

/// The shot of `shots` nearest `t_ns`, within `tolerance_ns`.
fn nearest(shots: &Shots, t_ns: i64, tolerance_ns: i64) -> Option<&(i64, Vec<SimDetection>)> {
    let i = shots.partition_point(|(t, _)| *t < t_ns);
    [i.checked_sub(1), Some(i)]
        .into_iter()
        .flatten()
        .filter_map(|j| shots.get(j))
        .filter(|(t, _)| t.abs_diff(t_ns) <= tolerance_ns.unsigned_abs())
        .min_by_key(|(t, _)| t.abs_diff(t_ns))
}

/// Opens the bag of `config` and checks that its topics are there: a
/// `PointCloud2` on the LiDAR topic, each camera's info and detections
/// (what `corridor edge --check` asks of a bag; the messages are read at
/// start).
///
/// # Errors
/// Unreadable bag, unknown LiDAR model, missing topics.
pub fn open_checked(config: &BagConfig) -> Result<(Bag, LidarGeometry), SourceError> {
    let err = |message: String| SourceError::Recording {
        path: config.path.display().to_string(),
        message,
    };
    let geometry = LidarGeometry::preset(&config.lidar)
        .ok_or_else(|| err(format!("unknown LiDAR model {}", config.lidar)))?;
    let bag = Bag::open(&config.path).map_err(|e| err(e.to_string()))?;
    let topic_list = |ty: KnownType| {
        bag.connections
            .iter()
            .filter(|c| KnownType::of(&c.msgtype) == Some(ty))
            .map(|c| c.topic.as_str())
            .collect::<Vec<_>>()
            .join(", ")
    };
    if !bag
        .on_topic(&config.lidar_topic)
        .any(|c| KnownType::of(&c.msgtype) == Some(KnownType::PointCloud2))
    {
        return Err(err(format!(
            "no sensor_msgs/PointCloud2 on {} (PointCloud2 topics: {})",
            config.lidar_topic,
            topic_list(KnownType::PointCloud2)
        )));
    }
    for cam in &config.cameras {
        for (topic, what) in [
            (&cam.info_topic, "camera info"),
            (&cam.detections_topic, "detections"),
        ] {
            if bag.on_topic(topic).next().is_none() {
                return Err(err(format!("no {what} topic {topic} in the bag")));
            }
        }
    }
    Ok((bag, geometry))
}

impl BagReplay {
    /// Opens the bag and starts decoding scans; `learn_frames` scans are
    /// kept for a learned ROI.
    ///
    /// # Errors
    /// Unreadable bag, missing topics, a LiDAR or camera frame tf cannot
    /// place in `map_frame`.
    pub fn open(config: &BagConfig, node_id: &str, learn_frames: u64) -> Result<Self, SourceError> {
        let display = config.path.display().to_string();
        let err = |message: String| SourceError::Recording {
            path: display.clone(),
            message,
        };
        let (bag, geometry) = open_checked(config)?;

        // Pass 1: everything but the scans after the first `learn_frames`.
        let mut tree = TfTree::default();
        let mut infos: HashMap<String, CameraInfo> = HashMap::new();
        let mut shots: HashMap<String, Shots> = HashMap::new();
        let mut first_clouds: Vec<PointCloud2> = Vec::new();
        let mut scan_stamps: Vec<i64> = Vec::new();
        let mut unmapped_boxes = 0_u64;
        let mut failure: Option<String> = None;
        let is_lidar = |c: &Connection| c.topic == config.lidar_topic;
        // Only the topics used (a bag's image topics are most of its bytes;
        // sqlite3 storage then never reads them).
        let wanted = |conn: &Connection| {
            KnownType::of(&conn.msgtype).is_some()
                && (conn.topic == "/tf"
                    || conn.topic == "/tf_static"
                    || is_lidar(conn)
                    || config
                        .cameras
                        .iter()
                        .any(|c| c.info_topic == conn.topic || c.detections_topic == conn.topic))
        };
        bag.for_each(wanted, |conn, _log_ns, data| {
            let kind = KnownType::of(&conn.msgtype);
            // At least one scan is kept: its frame and stamp place the LiDAR.
            if is_lidar(conn) && first_clouds.len() as u64 >= learn_frames.max(1) {
                // Only the stamp: the header is the first field, so the
                // point data of scans not kept is never decoded.
                if let Ok(m) = Bag::decode_head(conn, data, 1)
                    && let Some(stamp) = m
                        .get("header")
                        .and_then(|h| h.as_message())
                        .and_then(|h| h.get("stamp"))
                        .and_then(msgs::time_ns)
                {
                    scan_stamps.push(stamp);
                }
                return ControlFlow::Continue(());
            }
            let r: Result<(), String> = (|| {
                let m = Bag::decode(conn, data).map_err(|e| e.to_string())?;
                match kind {
                    Some(KnownType::Tf) => {
                        let t = msgs::transforms(&m).map_err(|e| e.to_string())?;
                        tree.add(&t, conn.topic == "/tf_static")
                            .map_err(|e| e.to_string())?;
                    }
                    Some(KnownType::PointCloud2) => {
                        let c = PointCloud2::from_message(&m).map_err(|e| e.to_string())?;
                        scan_stamps.push(c.header.stamp_ns);
                        first_clouds.push(c);
                    }
                    Some(KnownType::CameraInfo) if !infos.contains_key(&conn.topic) => {
                        let c = CameraInfo::from_message(&m).map_err(|e| e.to_string())?;
                        infos.insert(conn.topic.clone(), c);
                    }
                    Some(KnownType::CameraInfo) => {}
                    Some(k @ (KnownType::Detection2DArray | KnownType::BoundingBoxArray)) => {
                        let d = if k == KnownType::Detection2DArray {
                            Detections::from_detection2d_array(&m)
                        } else {
                            Detections::from_bounding_box_array(&m)
                        }
                        .map_err(|e| e.to_string())?;
                        let boxes = d
                            .boxes
                            .iter()
                            .filter_map(|b| {
                                let class = class_of(&config.classes, &b.label);
                                if class.is_none() {
                                    unmapped_boxes += 1;
                                }
                                Some(SimDetection {
                                    class: class?,
                                    score: b.score,
                                    box_px: b.box_px,
                                    ground_truth_id: 0,
                                })
                            })
                            .collect();
                        shots
                            .entry(conn.topic.clone())
                            .or_default()
                            .push((d.header.stamp_ns, boxes));
                    }
                    None => {}
                }
                Ok(())
            })();
            match r {
                Ok(()) => ControlFlow::Continue(()),
                Err(e) => {
                    failure = Some(format!("{}: {e}", conn.topic));
                    ControlFlow::Break(())
                }
            }
        })
        .map_err(|e| err(e.to_string()))?;
        if let Some(f) = failure {
            return Err(err(f));
        }
        let Some(first) = first_clouds.first() else {
            return Err(err(format!("no scans on {}", config.lidar_topic)));
        };
        let t0 = first.header.stamp_ns;
        let lidar_to_map = tree
            .lookup(&config.map_frame, &first.header.frame_id, t0)
            .map_err(|e| err(format!("placing the LiDAR: {e}")))?;
        let mut distortions = Vec::new();
        let cameras = config
            .cameras
            .iter()
            .map(|c| {
                let info = infos
                    .get(&c.info_topic)
                    .ok_or_else(|| err(format!("no CameraInfo on {}", c.info_topic)))?;
                let optical_to_map = tree
                    .lookup(&config.map_frame, &info.header.frame_id, t0)
                    .map_err(|e| err(format!("placing camera {}: {e}", info.header.frame_id)))?;
                // Rectified images: P is their camera matrix; raw ones: K, and D undistorts the boxes.
                let (fx, fy, cx, cy) = if c.rectified {
                    (info.p[0], info.p[5], info.p[2], info.p[6])
                } else {
                    (info.k[0], info.k[4], info.k[2], info.k[5])
                };
                distortions.push(if c.rectified {
                    None
                } else {
                    Distortion::from_ros(&info.distortion_model, &info.d)
                        .map_err(|e| err(format!("{}: {e}", c.info_topic)))?
                });
                Ok(Camera {
                    id: info.header.frame_id.clone(),
                    intrinsics: Intrinsics {
                        width_px: info.width,
                        height_px: info.height,
                        fx_px: fx,
                        fy_px: fy,
                        cx_px: cx,
                        cy_px: cy,
                    },
                    optical_to_map,
                })
            })
            .collect::<Result<Vec<_>, SourceError>>()?;
        let mut first_scans_map = Vec::new();
        for c in &first_clouds {
            let pts = lidar_points(c, &geometry)
                .map_err(|e| err(format!("{}: {e}", config.lidar_topic)))?;
            first_scans_map.push(
                pts.iter()
                    .map(|p| {
                        lidar_to_map.apply(Vec3::new(
                            f64::from(p.x_m),
                            f64::from(p.y_m),
                            f64::from(p.z_m),
                        ))
                    })
                    .collect(),
            );
        }
        let span_unix_ns = (
            scan_stamps.iter().copied().min().unwrap_or(t0),
            scan_stamps.iter().copied().max().unwrap_or(t0),
        );
        let rate_hz = if scan_stamps.len() >= 2 && span_unix_ns.1 > span_unix_ns.0 {
            (scan_stamps.len() - 1) as f64 / ((span_unix_ns.1 - span_unix_ns.0) as f64 * 1e-9)
        } else {
            geometry.rate_hz
        };

        // Pass 2 (on a thread): the scans, with each camera's nearest shot.
        let tolerance_ns = (0.5e9 / rate_hz) as i64;
        let camera_shots: Vec<(String, Shots)> = config
            .cameras
            .iter()
            .zip(&cameras)
            .zip(&distortions)
            .map(|((c, cam), distortion)| {
                let mut s = shots.remove(&c.detections_topic).unwrap_or_default();
                s.sort_by_key(|(t, _)| *t);
                if let Some(d) = distortion {
                    for det in s.iter_mut().flat_map(|(_, d)| d.iter_mut()) {
                        det.box_px = d.undistort_box(&cam.intrinsics, det.box_px);
                    }
                }
                (cam.id.clone(), s)
            })
            .collect();
        let looped = config.looped && !config.as_fast_as_possible;
        let (topic, node) = (config.lidar_topic.clone(), node_id.to_owned());
        let g = geometry.clone();
        let frames = FrameStream::spawn(format!("bag-{node}"), looped, move |send| {
            bag.for_each(
                |c| c.topic == topic,
                |conn, _, data| {
                    let scan = Bag::decode(conn, data)
                        .map_err(|e| e.to_string())
                        .and_then(|m| PointCloud2::from_message(&m).map_err(|e| e.to_string()))
                        .and_then(|c| Ok((c.header.stamp_ns, lidar_points(&c, &g)?)));
                    let (t, points) = match scan {
                        Ok(f) => f,
                        Err(e) => {
                            tracing::warn!(node = %node, "{topic}: scan skipped: {e}");
                            return ControlFlow::Continue(());
                        }
                    };
                    let cameras = camera_shots
                        .iter()
                        .map(|(id, s)| {
                            let (at, detections) = nearest(s, t, tolerance_ns)
                                .map_or((t, Vec::new()), |(at, d)| (*at, d.clone()));
                            CameraFrame {
                                camera_id: id.clone(),
                                capture_unix_ns: at,
                                detections,
                            }
                        })
                        .collect();
                    let frame = NodeFrame {
                        node_id: node.clone(),
                        capture_unix_ns: t,
                        points,
                        cameras,
                    };
                    if send(frame) {
                        ControlFlow::Continue(())
                    } else {
                        ControlFlow::Break(())
                    }
                },
            )
            .map_err(|e| e.to_string())
        })
        .map_err(|e| err(e.to_string()))?;
        Ok(Self {
            geometry,
            lidar_to_map,
            cameras,
            first_scans_map,
            frames,
            span_unix_ns,
            rate_hz,
            unmapped_boxes,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shots_match_the_nearest_stamp_within_tolerance() {
        let shots: Shots = vec![(100, vec![]), (200, vec![]), (300, vec![])];
        assert_eq!(nearest(&shots, 190, 50).map(|s| s.0), Some(200));
        assert_eq!(nearest(&shots, 260, 50).map(|s| s.0), Some(300));
        assert_eq!(nearest(&shots, 100, 0).map(|s| s.0), Some(100));
        assert_eq!(nearest(&shots, 450, 100).map(|s| s.0), None);
        assert_eq!(nearest(&Vec::new(), 0, 100).map(|s| s.0), None);
    }

    #[test]
    fn labels_map_to_classes_or_nothing() {
        let mut m = ClassMap::default();
        assert_eq!(class_of(&m, "person"), Some(BoxClass::Person));
        assert_eq!(class_of(&m, "0"), None);
        m.person.push("0".into());
        assert_eq!(class_of(&m, "0"), Some(BoxClass::Person));
        assert_eq!(class_of(&m, "bed"), Some(BoxClass::Bed));
    }
}
