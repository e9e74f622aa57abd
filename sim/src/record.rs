//! Recordings: MCAP files with protobuf-encoded channels whose schemas come
//! from `proto/` (the encoded `FileDescriptorSet`), readable by any MCAP tool
//! (Foxglove, the `mcap` Python library with protobuf support).
//!
//! Topics (`{node}` = node id, `{cam}` = camera id):
//! - `/{node}/calibration` — `corridor.v1.NodeDescription`, once, at the start;
//! - `/{node}/lidar/points` — `corridor.v1.PointCloud`, one per trigger;
//! - `/{node}/{cam}/detections` — `corridor.v1.DetectionFrame`, one per image;
//! - `/ground_truth` — `corridor.v1.GroundTruthFrame`, one per trigger.
//!
//! Log and publish times are the capture instants on the simulated clock.
//! The metadata record `corridor.scenario` names the scenario, seed, rate
//! and LiDAR.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::io::{Seek, Write};

use prost::Message as _;

use corridor_proto::v1;

use crate::detector::{BoxClass, SimDetection};
use crate::lidar::{LidarPoint, to_point_cloud};
use crate::render::{CameraFrame, NodeFrame, Renderer, to_ground_truth_frame};

/// Name of the metadata record describing the scenario.
pub const SCENARIO_METADATA: &str = "corridor.scenario";
pub const GROUND_TRUTH_TOPIC: &str = "/ground_truth";

/// Topic of a node's LiDAR scans.
#[must_use]
pub fn lidar_topic(node_id: &str) -> String {
    format!("/{node_id}/lidar/points")
}

/// Topic of a node's calibration.
#[must_use]
pub fn calibration_topic(node_id: &str) -> String {
    format!("/{node_id}/calibration")
}

/// Topic of a camera's detections.
#[must_use]
pub fn detections_topic(node_id: &str, camera_id: &str) -> String {
    format!("/{node_id}/{camera_id}/detections")
}

#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    #[error("MCAP: {0}")]
    Mcap(#[from] mcap::McapError),
    #[error("the file is not a readable MCAP recording: {0}")]
    NotMcap(String),
    #[error("the recording has no node `{node}` (its nodes: {known})")]
    UnknownNode { node: String, known: String },
    #[error("message on {topic}: {message}")]
    Decode { topic: String, message: String },
}

/// What a recording holds.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RecordStats {
    pub frames: u64,
    pub messages: u64,
    pub points: u64,
    pub detections: u64,
    pub ground_truth_objects: u64,
}

/// Renders `frames` frames of `renderer` into an MCAP stream.
/// `progress` is called after each frame with the number done.
///
/// # Errors
/// When writing fails.
pub fn record<W: Write + Seek>(
    renderer: &Renderer,
    frames: u64,
    out: W,
    mut progress: impl FnMut(u64),
) -> Result<RecordStats, RecordError> {
    let mut w = mcap::Writer::new(out)?;
    let fds = corridor_proto::FILE_DESCRIPTOR_SET;
    let schema = |w: &mut mcap::Writer<W>, name: &str| w.add_schema(name, "protobuf", fds);
    let s_points = schema(&mut w, "corridor.v1.PointCloud")?;
    let s_det = schema(&mut w, "corridor.v1.DetectionFrame")?;
    let s_calib = schema(&mut w, "corridor.v1.NodeDescription")?;
    let s_gt = schema(&mut w, "corridor.v1.GroundTruthFrame")?;
    let no_meta = BTreeMap::new();

    let scene = &renderer.scene;
    let site = &scene.site;
    let spec = &scene.spec;
    let mut meta = BTreeMap::new();
    meta.insert("scenario".to_owned(), spec.name.clone());
    meta.insert("seed".to_owned(), spec.seed.to_string());
    meta.insert("frames".to_owned(), frames.to_string());
    meta.insert("rate_hz".to_owned(), renderer.options.rate_hz.to_string());
    meta.insert("people".to_owned(), spec.people.to_string());
    meta.insert("beds".to_owned(), spec.beds.to_string());
    meta.insert("robots".to_owned(), spec.robots.to_string());
    meta.insert("level_name".to_owned(), site.level_name.clone());
    meta.insert(
        "nodes".to_owned(),
        site.nodes
            .iter()
            .map(|n| n.id.as_str())
            .collect::<Vec<_>>()
            .join(","),
    );
    meta.insert(
        "lidar".to_owned(),
        site.nodes
            .iter()
            .map(|n| n.lidar.as_str())
            .collect::<Vec<_>>()
            .join(","),
    );
    meta.insert(
        "generator".to_owned(),
        format!("corridor {}", env!("CARGO_PKG_VERSION")),
    );
    w.write_metadata(&mcap::records::Metadata {
        name: SCENARIO_METADATA.to_owned(),
        metadata: meta,
    })?;

    let mut stats = RecordStats::default();
    let mut seq = BTreeMap::<u16, u32>::new();
    let mut put = |w: &mut mcap::Writer<W>,
                   channel_id: u16,
                   time_ns: i64,
                   data: &[u8],
                   stats: &mut RecordStats| {
        let s = seq.entry(channel_id).or_insert(0);
        *s += 1;
        stats.messages += 1;
        let t = u64::try_from(time_ns).unwrap_or(0);
        w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id,
                sequence: *s,
                log_time: t,
                publish_time: t,
            },
            data,
        )
    };

    let start = renderer.stamp_unix_ns(0);
    let mut lidar_ch = Vec::new();
    let mut cam_ch = Vec::new();
    for (node, desc) in site.nodes.iter().zip(renderer.node_descriptions()) {
        let c = w.add_channel(s_calib, &calibration_topic(&node.id), "protobuf", &no_meta)?;
        put(&mut w, c, start, &desc.encode_to_vec(), &mut stats)?;
        lidar_ch.push(w.add_channel(s_points, &lidar_topic(&node.id), "protobuf", &no_meta)?);
        let mut chans = Vec::new();
        for cam in &node.cameras {
            chans.push(w.add_channel(
                s_det,
                &detections_topic(&node.id, &cam.id),
                "protobuf",
                &no_meta,
            )?);
        }
        cam_ch.push(chans);
    }
    let gt_ch = w.add_channel(s_gt, GROUND_TRUTH_TOPIC, "protobuf", &no_meta)?;

    for k in 0..frames {
        let frame = renderer.frame(k);
        for (n, nf) in frame.nodes.iter().enumerate() {
            let pc = to_point_cloud(&nf.node_id, nf.capture_unix_ns, k, &nf.points, true);
            stats.points += nf.points.len() as u64;
            put(
                &mut w,
                lidar_ch[n],
                nf.capture_unix_ns,
                &pc.encode_to_vec(),
                &mut stats,
            )?;
            for (c, cf) in nf.cameras.iter().enumerate() {
                let df = crate::detector::to_detection_frame(
                    &nf.node_id,
                    &cf.camera_id,
                    cf.capture_unix_ns,
                    k,
                    &cf.detections,
                );
                stats.detections += cf.detections.len() as u64;
                put(
                    &mut w,
                    cam_ch[n][c],
                    cf.capture_unix_ns,
                    &df.encode_to_vec(),
                    &mut stats,
                )?;
            }
        }
        let gt = to_ground_truth_frame(
            &site.level_name,
            k,
            frame.stamp_unix_ns,
            &frame.ground_truth,
        );
        stats.ground_truth_objects += gt.objects.len() as u64;
        put(
            &mut w,
            gt_ch,
            frame.stamp_unix_ns,
            &gt.encode_to_vec(),
            &mut stats,
        )?;
        stats.frames += 1;
        progress(k + 1);
    }
    w.finish()?;
    Ok(stats)
}

/// The ground truth of `frames` frames as the CSV of `corridor metrics`
/// (`frame,id,x,y`).
#[must_use]
pub fn ground_truth_csv(renderer: &Renderer, frames: u64) -> String {
    let mut s = String::from("frame,id,x,y\n");
    for k in 0..frames {
        for a in renderer.ground_truth(k) {
            let _ = writeln!(s, "{k},{},{:.6},{:.6}", a.id, a.position.x, a.position.y);
        }
    }
    s
}

/// One channel of a recording.
#[derive(Debug, Clone, PartialEq)]
pub struct ChannelInfo {
    pub topic: String,
    pub schema: String,
    pub messages: u64,
    pub first_log_unix_ns: u64,
    pub last_log_unix_ns: u64,
}

impl ChannelInfo {
    /// Mean message rate between the channel's first and last message.
    #[must_use]
    pub fn rate_hz(&self) -> f64 {
        let span_s = self.last_log_unix_ns.saturating_sub(self.first_log_unix_ns) as f64 * 1e-9;
        if span_s > 0.0 && self.messages > 1 {
            (self.messages - 1) as f64 / span_s
        } else {
            0.0
        }
    }
}

/// A recording's summary.
#[derive(Debug, Clone, PartialEq)]
pub struct McapInfo {
    pub messages: u64,
    pub start_unix_ns: u64,
    pub end_unix_ns: u64,
    pub channels: Vec<ChannelInfo>,
    pub metadata: BTreeMap<String, BTreeMap<String, String>>,
}

/// Reads every message of an MCAP file and summarises it per channel.
///
/// # Errors
/// When the bytes are not a readable MCAP file.
pub fn info(bytes: &[u8]) -> Result<McapInfo, RecordError> {
    let not_mcap = |e: mcap::McapError| RecordError::NotMcap(e.to_string());
    let summary = mcap::Summary::read(bytes)
        .map_err(not_mcap)?
        .ok_or_else(|| RecordError::NotMcap("no summary section".into()))?;
    let mut channels = BTreeMap::<u16, ChannelInfo>::new();
    let mut messages = 0;
    for m in mcap::MessageStream::new(bytes).map_err(not_mcap)? {
        let m = m.map_err(not_mcap)?;
        messages += 1;
        let c = channels.entry(m.channel.id).or_insert_with(|| ChannelInfo {
            topic: m.channel.topic.clone(),
            schema: m
                .channel
                .schema
                .as_ref()
                .map(|s| s.name.clone())
                .unwrap_or_default(),
            messages: 0,
            first_log_unix_ns: m.log_time,
            last_log_unix_ns: m.log_time,
        });
        c.messages += 1;
        c.first_log_unix_ns = c.first_log_unix_ns.min(m.log_time);
        c.last_log_unix_ns = c.last_log_unix_ns.max(m.log_time);
    }
    let mut channels: Vec<ChannelInfo> = channels.into_values().collect();
    channels.sort_by(|a, b| a.topic.cmp(&b.topic));
    let mut metadata = BTreeMap::new();
    for index in &summary.metadata_indexes {
        let m = mcap::read::metadata(bytes, index).map_err(not_mcap)?;
        metadata.insert(m.name, m.metadata);
    }
    Ok(McapInfo {
        messages,
        start_unix_ns: channels
            .iter()
            .map(|c| c.first_log_unix_ns)
            .min()
            .unwrap_or(0),
        end_unix_ns: channels
            .iter()
            .map(|c| c.last_log_unix_ns)
            .max()
            .unwrap_or(0),
        channels,
        metadata,
    })
}

impl std::fmt::Display for McapInfo {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let span_s = self.end_unix_ns.saturating_sub(self.start_unix_ns) as f64 * 1e-9;
        writeln!(f, "messages  {}", self.messages)?;
        writeln!(
            f,
            "duration  {span_s:.3} s (log times {} .. {} ns)",
            self.start_unix_ns, self.end_unix_ns
        )?;
        for (name, kv) in &self.metadata {
            writeln!(f, "metadata  {name}")?;
            for (k, v) in kv {
                writeln!(f, "  {k:<12} {v}")?;
            }
        }
        writeln!(f, "channels")?;
        for c in &self.channels {
            writeln!(
                f,
                "  {:<28} {:<32} {:>7} msgs {:>6.2} Hz",
                c.topic,
                c.schema,
                c.messages,
                c.rate_hz()
            )?;
        }
        Ok(())
    }
}

/// The returns of a recorded scan. Azimuth and range, when the recording
/// leaves them out, are computed from the position.
///
/// # Errors
/// When the per-point arrays differ in length.
pub fn points_from_cloud(pc: &v1::PointCloud) -> Result<Vec<LidarPoint>, String> {
    let n = pc.x_m.len();
    if pc.y_m.len() != n || pc.z_m.len() != n || pc.ring.len() != n {
        return Err(format!(
            "x/y/z/ring arrays differ in length ({n}, {}, {}, {})",
            pc.y_m.len(),
            pc.z_m.len(),
            pc.ring.len()
        ));
    }
    let optional = |v: &[f32], name: &str| -> Result<bool, String> {
        match v.len() {
            0 => Ok(false),
            l if l == n => Ok(true),
            l => Err(format!("{name} has {l} values for {n} points")),
        }
    };
    let (has_i, has_az, has_r) = (
        optional(&pc.intensity, "intensity")?,
        optional(&pc.azimuth_rad, "azimuth_rad")?,
        optional(&pc.range_m, "range_m")?,
    );
    if !(pc.ground_truth_id.is_empty() || pc.ground_truth_id.len() == n) {
        return Err("ground_truth_id length differs from the points'".into());
    }
    Ok((0..n)
        .map(|i| {
            let (x, y, z) = (pc.x_m[i], pc.y_m[i], pc.z_m[i]);
            LidarPoint {
                x_m: x,
                y_m: y,
                z_m: z,
                intensity: if has_i { pc.intensity[i] } else { 0.0 },
                ring: u16::try_from(pc.ring[i]).unwrap_or(u16::MAX),
                azimuth_rad: if has_az {
                    pc.azimuth_rad[i]
                } else {
                    y.atan2(x).rem_euclid(std::f32::consts::TAU)
                },
                range_m: if has_r {
                    pc.range_m[i]
                } else {
                    (x * x + y * y + z * z).sqrt()
                },
                ground_truth_id: pc.ground_truth_id.get(i).copied().unwrap_or(0),
            }
        })
        .collect())
}

fn detections_from_frame(df: &v1::DetectionFrame) -> Vec<SimDetection> {
    df.detections
        .iter()
        .filter_map(|d| {
            let b = d.r#box?;
            Some(SimDetection {
                class: BoxClass::from_proto(d.detection_class)?,
                score: d.score,
                box_px: [b.x_min_px, b.y_min_px, b.x_max_px, b.y_max_px],
                ground_truth_id: d.ground_truth_id,
            })
        })
        .collect()
}

/// One node's frames of a recording, in order, as `corridor sim record`
/// wrote them (scan first, then its cameras' detections).
///
/// # Errors
/// Not an MCAP file, no such node, or a message that does not decode.
pub fn node_frames(
    bytes: &[u8],
    node_id: &str,
    mut each: impl FnMut(NodeFrame) -> bool,
) -> Result<(), RecordError> {
    let not_mcap = |e: mcap::McapError| RecordError::NotMcap(e.to_string());
    let lidar = lidar_topic(node_id);
    let det_prefix = format!("/{node_id}/");
    let mut current: Option<NodeFrame> = None;
    let mut seen_node = false;
    for m in mcap::MessageStream::new(bytes).map_err(not_mcap)? {
        let m = m.map_err(not_mcap)?;
        let topic = &m.channel.topic;
        let decode = |e: prost::DecodeError| RecordError::Decode {
            topic: topic.clone(),
            message: e.to_string(),
        };
        if *topic == lidar {
            seen_node = true;
            let pc = v1::PointCloud::decode(&m.data[..]).map_err(decode)?;
            let points = points_from_cloud(&pc).map_err(|message| RecordError::Decode {
                topic: topic.clone(),
                message,
            })?;
            if let Some(done) = current.take()
                && !each(done)
            {
                return Ok(());
            }
            current = Some(NodeFrame {
                node_id: node_id.to_owned(),
                capture_unix_ns: pc.node_capture_unix_ns,
                points,
                cameras: Vec::new(),
            });
        } else if topic.starts_with(&det_prefix) && topic.ends_with("/detections") {
            let df = v1::DetectionFrame::decode(&m.data[..]).map_err(decode)?;
            if let Some(f) = current.as_mut() {
                f.cameras.push(CameraFrame {
                    camera_id: df.camera_id.clone(),
                    capture_unix_ns: df.node_capture_unix_ns,
                    detections: detections_from_frame(&df),
                });
            }
        }
    }
    if !seen_node {
        let known = info(bytes)?
            .metadata
            .get(SCENARIO_METADATA)
            .and_then(|m| m.get("nodes").cloned())
            .unwrap_or_default();
        return Err(RecordError::UnknownNode {
            node: node_id.to_owned(),
            known,
        });
    }
    if let Some(done) = current {
        each(done);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::RenderOptions;
    use crate::scenario::{ScenarioSpec, Scene};
    use crate::site::Site;

    #[test]
    fn a_node_reads_back_exactly_what_was_recorded() {
        let scene = Scene::build(
            Site::hospital_hall(),
            ScenarioSpec::named("four-people", 3).unwrap(),
        )
        .unwrap();
        let renderer = Renderer::new(scene, RenderOptions::default());
        let mut bytes = std::io::Cursor::new(Vec::new());
        record(&renderer, 4, &mut bytes, |_| {}).unwrap();
        let bytes = bytes.into_inner();
        let mut got = Vec::new();
        node_frames(&bytes, "node-b", |f| {
            got.push(f);
            true
        })
        .unwrap();
        assert_eq!(got.len(), 4);
        for (k, f) in got.iter().enumerate() {
            assert_eq!(*f, renderer.node_frame(1, k as u64), "frame {k}");
        }
        // stopping early, and an unknown node
        let mut n = 0;
        node_frames(&bytes, "node-a", |_| {
            n += 1;
            n < 2
        })
        .unwrap();
        assert_eq!(n, 2);
        let e = node_frames(&bytes, "node-z", |_| true).unwrap_err();
        assert!(e.to_string().contains("node-a,node-b"), "{e}");
    }
}
