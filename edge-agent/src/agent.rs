//! One edge agent: soft trigger → capture → local perception → uplink.
//! The capture and perception run on their own thread (CPU work, paced by the
//! node clock); the uplink is async.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering::Relaxed};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use corridor_proto::v1;
use tokio::sync::{mpsc, watch};

use crate::config::{DetectorSection, EdgeConfig, SourceConfig};
use crate::detector::{Detector as _, OnnxYolo};
use crate::pipeline::{NodePipeline, PipelineError, StageTimes};
use corridor_sim::detector::{BoxClass, SimDetection};
use corridor_sim::render::NodeFrame;

use crate::bag_source::BagReplay;
use crate::lidar_source::{LidarPcap, LiveLidar};
use crate::source::{FrameStream, ReplaySource, SimSource, SourceError, restamp};
use crate::trigger::{SoftTrigger, node_now_ns};
use crate::uplink::{Uplink, UplinkError, UplinkStats, delay_line};

/// Why an agent stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum AgentError {
    #[error(transparent)]
    Source(#[from] SourceError),
    #[error(transparent)]
    Pipeline(#[from] PipelineError),
    #[error(transparent)]
    Uplink(#[from] UplinkError),
    #[error("the capture thread failed: {0}")]
    Capture(String),
    #[error("detector: {0}")]
    Detector(crate::detector::DetectorError),
    #[error(transparent)]
    Config(#[from] crate::config::ConfigError),
}

/// What an agent has done so far, readable while it runs.
#[derive(Debug, Default)]
pub struct AgentStats {
    pub uplink: Arc<UplinkStats>,
    /// Frames captured and processed.
    pub frames: AtomicU64,
    /// Trigger instants missed because the previous frame ran late.
    pub frames_skipped: AtomicU64,
    /// Objects in the latest list.
    pub objects: AtomicU64,
    /// Stage times of the latest frame.
    pub times: Mutex<StageTimes>,
    /// The trigger index (frame number) of the latest frame.
    pub last_frame_index: AtomicU64,
}

/// What `corridor edge --check` does: validates `config`, reads its TLS
/// files, loads its ONNX model (a real ONNX Runtime session, as a start
/// would), builds a simulated source's scene, opens a bag and finds its
/// topics, opens a recording and decodes its first frame, decodes a LiDAR
/// capture's first revolutions, and binds a live LiDAR's UDP address (and
/// lets it go); connects to nothing, waits for no packet and learns no ROI.
/// Returns a one-line summary of what would run.
///
/// # Errors
/// Every invalid value, or the first file, model or scene that cannot be used.
pub fn check(config: &EdgeConfig) -> Result<String, AgentError> {
    config.validate()?;
    if let Some(tls) = &config.tls {
        tls.client_config()?;
    }
    let detector = match &config.detector {
        DetectorSection::Sim => "the simulator's detector model".to_owned(),
        DetectorSection::Onnx {
            model,
            runtime,
            yolo,
        } => {
            let (w, h) = OnnxYolo::load(runtime.as_deref(), model, yolo.clone())
                .map_err(AgentError::Detector)?
                .input_size();
            format!("ONNX {} ({w}×{h} input)", model.display())
        }
    };
    let readable = |path: &std::path::Path| {
        std::fs::File::open(path)
            .map(drop)
            .map_err(|source| crate::config::ConfigError::Read {
                path: path.to_path_buf(),
                source,
            })
    };
    let source = match &config.source {
        SourceConfig::Sim(sim) => {
            SimSource::new(sim, &config.node.id, config.trigger.rate_hz, node_now_ns())?;
            format!("simulated `{}` (seed {})", sim.scenario, sim.seed)
        }
        SourceConfig::Mcap(m) => {
            readable(&m.path)?;
            // opened, its rate checked and its first frame decoded, as a
            // start would
            let replay = ReplaySource::open(m, &config.node.id)?;
            ReplayTiming::new(
                &m.path,
                replay.span_unix_ns,
                replay.rate_hz,
                m.as_fast_as_possible,
                config,
            )?;
            let first = replay
                .frames
                .next_frame()
                .ok_or_else(|| SourceError::Recording {
                    path: m.path.display().to_string(),
                    message: "it holds no frame of this node".into(),
                })?;
            let (t0, t1) = replay.span_unix_ns;
            format!(
                "recording {} ({:.1} s recorded at {} Hz; {} returns in its first frame)",
                m.path.display(),
                (t1 - t0) as f64 * 1e-9,
                replay.rate_hz,
                first.points.len()
            )
        }
        SourceConfig::Bag(b) => {
            crate::bag_source::open_checked(b)?;
            format!(
                "bag {} ({} and {} camera(s))",
                b.path.display(),
                b.lidar_topic,
                b.cameras.len()
            )
        }
        SourceConfig::Lidar(l) => match &l.pcap {
            Some(pcap) => {
                readable(pcap)?;
                let probe = crate::lidar_source::probe_pcap(l)?;
                format!(
                    "{} capture {} ({} returns in its first revolution{}{})",
                    l.model,
                    pcap.display(),
                    probe.first_returns,
                    probe.rate_hz.map_or_else(String::new, |hz| format!(
                        ", {hz:.1} Hz over its first {}",
                        probe.revolutions
                    )),
                    match probe.refused_packets {
                        0 => String::new(),
                        n => format!(", {n} packets refused"),
                    }
                )
            }
            None => {
                let at = crate::lidar_source::probe_udp(l)?;
                format!("{} packets on {at} (bound and released)", l.model)
            }
        },
    };
    Ok(format!(
        "ok: node `{}` to {}{}; {source} at {} Hz; {detector}",
        config.node.id,
        config.node.server,
        if config.tls.is_some() {
            " over TLS"
        } else {
            ""
        },
        config.trigger.rate_hz,
    ))
}

/// Runs an agent until `shutdown` turns true (or, with `frames`, after that
/// many frames once their lists are acknowledged).
///
/// # Errors
/// The source or pipeline cannot start, or the server refuses the node.
pub async fn run(
    config: EdgeConfig,
    max_frames: Option<u64>,
    stats: Arc<AgentStats>,
    shutdown: watch::Receiver<bool>,
) -> Result<(), AgentError> {
    for warning in config.warnings() {
        tracing::warn!(node = %config.node.id, "{warning}");
    }
    let period_ns = config.period_ns();
    let perception = config.perception.clone();
    let tls = config
        .tls
        .as_ref()
        .map(crate::config::TlsSection::client_config)
        .transpose()?;
    let (frames, pipeline) = match &config.source {
        SourceConfig::Sim(sim) => {
            let detector = match &config.detector {
                DetectorSection::Sim => None,
                DetectorSection::Onnx {
                    model,
                    runtime,
                    yolo,
                } => Some(
                    OnnxYolo::load(runtime.as_deref(), model, yolo.clone())
                        .map_err(AgentError::Detector)?,
                ),
            };
            let source =
                SimSource::new(sim, &config.node.id, config.trigger.rate_hz, node_now_ns())?;
            tracing::info!(node = %config.node.id, scene_epoch_unix_ns = source.epoch_unix_ns(), "simulated scene");
            tokio::task::spawn_blocking(move || {
                NodePipeline::for_sim(&source, &perception)
                    .map(|p| (Frames::Sim(Box::new(source), detector), p))
            })
            .await
            .map_err(|e| AgentError::Capture(e.to_string()))??
        }
        SourceConfig::Mcap(mcap) => {
            let replay = ReplaySource::open(mcap, &config.node.id)?;
            let timing = ReplayTiming::new(
                &mcap.path,
                replay.span_unix_ns,
                replay.rate_hz,
                mcap.as_fast_as_possible,
                &config,
            )?;
            tokio::task::spawn_blocking(move || {
                NodePipeline::for_site(
                    replay.site(),
                    replay.node_index(),
                    replay.seed(),
                    timing.epoch_unix_ns,
                    &perception,
                )
                .map(|p| (timing.frames(replay.frames), p))
            })
            .await
            .map_err(|e| AgentError::Capture(e.to_string()))??
        }
        SourceConfig::Bag(bag) => {
            let (opened, node_id, learn) = (
                bag.clone(),
                config.node.id.clone(),
                perception.roi_learn_frames,
            );
            let replay =
                tokio::task::spawn_blocking(move || BagReplay::open(&opened, &node_id, learn))
                    .await
                    .map_err(|e| AgentError::Capture(e.to_string()))??;
            tracing::info!(
                node = %config.node.id,
                rate_hz = replay.rate_hz,
                cameras = replay.cameras.len(),
                unmapped_boxes = replay.unmapped_boxes,
                "bag opened"
            );
            let timing = ReplayTiming::new(
                &bag.path,
                replay.span_unix_ns,
                replay.rate_hz,
                bag.as_fast_as_possible,
                &config,
            )?;
            tokio::task::spawn_blocking(move || {
                NodePipeline::for_bag(&replay, timing.epoch_unix_ns, &perception)
                    .map(|p| (timing.frames(replay.frames), p))
            })
            .await
            .map_err(|e| AgentError::Capture(e.to_string()))??
        }
        SourceConfig::Lidar(lidar) => {
            let (opened, node_id, learn) = (
                lidar.clone(),
                config.node.id.clone(),
                perception.roi_learn_frames,
            );
            let pipeline_of = |geometry,
                               lidar_to_map,
                               first: &[Vec<corridor_perception::geometry::Vec3>],
                               epoch| {
                crate::roi::map_or_learned(perception.roi_map.as_deref(), first)
                    .map(|roi| {
                        NodePipeline::from_parts(
                            geometry,
                            lidar_to_map,
                            roi,
                            Vec::new(),
                            epoch,
                            &perception,
                        )
                    })
                    .map_err(|e| AgentError::Pipeline(crate::pipeline::PipelineError::Roi(e)))
            };
            if lidar.pcap.is_some() {
                let replay =
                    tokio::task::spawn_blocking(move || LidarPcap::open(&opened, &node_id, learn))
                        .await
                        .map_err(|e| AgentError::Capture(e.to_string()))??;
                if replay.refused_packets > 0 {
                    tracing::warn!(node = %config.node.id, refused = replay.refused_packets, "capture packets the decoder refused (skipped)");
                }
                let path = lidar.pcap.clone().unwrap_or_default();
                let timing = ReplayTiming::new(
                    &path,
                    replay.span_unix_ns,
                    replay.rate_hz,
                    lidar.as_fast_as_possible,
                    &config,
                )?;
                let p = pipeline_of(
                    replay.geometry.clone(),
                    replay.lidar_to_map,
                    &replay.first_scans_map,
                    timing.epoch_unix_ns,
                )?;
                (timing.frames(replay.frames), p)
            } else {
                let live =
                    tokio::task::spawn_blocking(move || LiveLidar::open(&opened, &node_id, learn))
                        .await
                        .map_err(|e| AgentError::Capture(e.to_string()))??;
                tracing::info!(node = %config.node.id, addr = %live.local_addr, "LiDAR packets arriving");
                let p = pipeline_of(
                    live.geometry.clone(),
                    live.lidar_to_map,
                    &live.first_scans_map,
                    0,
                )?;
                (Frames::Live(Box::new(live)), p)
            }
        }
    };
    tracing::info!(node = %config.node.id, "agent ready");

    let (list_tx, list_rx) = mpsc::channel::<v1::ObjectList>(64);
    let stop = Arc::new(AtomicBool::new(false));
    let trigger = SoftTrigger::new(period_ns);
    let capture = {
        let stats = Arc::clone(&stats);
        let stop = Arc::clone(&stop);
        std::thread::Builder::new()
            .name(format!("capture-{}", config.node.id))
            .spawn(move || {
                capture_loop(
                    frames, pipeline, trigger, max_frames, &list_tx, &stats, &stop,
                )
            })
            .map_err(|e| AgentError::Capture(e.to_string()))?
    };
    let uplink_rx = if config.uplink.inject_delay_ms > 0.0 || config.uplink.inject_sd_ms > 0.0 {
        let (tx, rx) = mpsc::channel(256);
        tokio::spawn(delay_line(
            list_rx,
            tx,
            config.uplink.inject_delay_ms,
            config.uplink.inject_sd_ms,
            node_now_ns() as u64,
        ));
        rx
    } else {
        list_rx
    };
    let uplink = Uplink {
        node_id: config.node.id.clone(),
        token: config.node.token.clone(),
        server: config.node.server.clone(),
        config: config.uplink.clone(),
        software_version: format!("corridor-edge {}", env!("CARGO_PKG_VERSION")),
        tls,
    };
    let result = uplink
        .run(uplink_rx, Arc::clone(&stats.uplink), shutdown)
        .await;
    stop.store(true, Relaxed);
    let _ = tokio::task::spawn_blocking(move || capture.join()).await;
    result.map_err(AgentError::from)
}

/// How a recording is replayed: in real time (one recorded frame per
/// trigger, which needs the recording's rate to be the trigger's) or as fast
/// as possible (recorded spacing, the last frame stamped now).
#[derive(Debug, Clone, Copy)]
struct ReplayTiming {
    as_fast_as_possible: bool,
    shift_ns: i64,
    /// The tracker's time 0.
    epoch_unix_ns: i64,
}

impl ReplayTiming {
    fn new(
        path: &std::path::Path,
        span_unix_ns: (i64, i64),
        rate_hz: f64,
        as_fast_as_possible: bool,
        config: &EdgeConfig,
    ) -> Result<Self, AgentError> {
        let recorded_period = (1e9 / rate_hz).round() as i64;
        let period_ns = config.period_ns();
        // Real sensors drift from their nominal rate: 2 % is still "the same rate".
        if !as_fast_as_possible && (recorded_period - period_ns).abs() * 50 > period_ns {
            return Err(AgentError::Source(SourceError::Recording {
                path: path.display().to_string(),
                message: format!(
                    "recorded at {rate_hz:.3} Hz, but trigger.rate_hz is {} (real-time replay plays one frame per trigger; or set as_fast_as_possible)",
                    config.trigger.rate_hz
                ),
            }));
        }
        let shift_ns = node_now_ns() - span_unix_ns.1;
        let epoch_unix_ns = if as_fast_as_possible {
            shift_ns + span_unix_ns.0
        } else {
            0
        };
        Ok(Self {
            as_fast_as_possible,
            shift_ns,
            epoch_unix_ns,
        })
    }

    fn frames(self, stream: FrameStream) -> Frames {
        if self.as_fast_as_possible {
            Frames::ReplayFast {
                stream,
                shift_ns: self.shift_ns,
            }
        } else {
            Frames::Replay(stream)
        }
    }
}

/// The frames an agent captures.
#[derive(Debug)]
enum Frames {
    /// The live simulator; with an image detector, its boxes replace the
    /// simulator's detections.
    Sim(Box<SimSource>, Option<OnnxYolo>),
    /// Real time: one recorded frame per trigger, stamped with it.
    Replay(FrameStream),
    /// As fast as possible: recorded stamps + `shift_ns`.
    ReplayFast { stream: FrameStream, shift_ns: i64 },
    /// A live LiDAR: at each trigger, its newest revolution (own stamp).
    Live(Box<LiveLidar>),
}

impl Frames {
    /// The next frame, its trigger index and capture instant; `None` at the
    /// end of a recording. Skipped trigger instants are counted.
    fn next(
        &mut self,
        trigger: SoftTrigger,
        pacing: &mut Pacing,
        stats: &AgentStats,
        stop: &AtomicBool,
    ) -> Option<(u64, i64, NodeFrame, StageTimes)> {
        let last_k = pacing.last_k;
        let paced = |stats: &AgentStats, pacing: &mut Pacing| loop {
            let (k, at) = trigger.next_after(node_now_ns());
            if trigger.sleep_until(k).is_none() {
                tracing::warn!(
                    "the node clock was set back: frames follow its new time (the server re-estimates its offset)"
                );
                continue;
            }
            let woke = Instant::now();
            if let (Some(prev), Some(prev_woke)) = (pacing.last_k, pacing.last_woke) {
                let elapsed = woke
                    .duration_since(prev_woke)
                    .as_nanos()
                    .min(i64::MAX as u128);
                let (missed, step_ns) = trigger.missed_between(prev, k, elapsed as i64);
                stats.frames_skipped.fetch_add(missed, Relaxed);
                if step_ns > 0 {
                    tracing::warn!(
                        step_s = step_ns as f64 * 1e-9,
                        "the node clock was set forward: frames follow its new time (the server re-estimates its offset)"
                    );
                }
            }
            pacing.last_woke = Some(woke);
            break (k, at);
        };
        match self {
            Self::Sim(source, detector) => {
                let (k, at) = paced(stats, pacing);
                let t0 = Instant::now();
                let mut frame = {
                    let _span = tracing::debug_span!("capture", k).entered();
                    source.capture(k, at)
                };
                let mut detector_ms = 0.0;
                if let Some(yolo) = detector {
                    let _span = tracing::debug_span!("detector", k).entered();
                    let images = source.camera_images(&frame);
                    let t_detect = Instant::now();
                    for (shot, image) in frame.cameras.iter_mut().zip(&images) {
                        shot.detections = match yolo.detect(image) {
                            Ok(d) => d.iter().map(to_sim_detection).collect(),
                            Err(e) => {
                                tracing::warn!(camera = %shot.camera_id, "detector: {e}");
                                Vec::new()
                            }
                        };
                    }
                    detector_ms = t_detect.elapsed().as_secs_f64() * 1e3;
                }
                let times = StageTimes {
                    capture_ms: t0.elapsed().as_secs_f64() * 1e3 - detector_ms,
                    detector_ms,
                    ..StageTimes::default()
                };
                Some((k, at, frame, times))
            }
            Self::Replay(stream) => {
                let (k, at) = paced(stats, pacing);
                let t0 = Instant::now();
                let mut frame = stream.next_frame()?;
                restamp(&mut frame, at);
                Some((k, at, frame, decoded(t0)))
            }
            Self::Live(lidar) => {
                let (k, _) = paced(stats, pacing);
                let mut warned = Instant::now();
                loop {
                    if stop.load(Relaxed) {
                        return None;
                    }
                    if let Some(frame) = lidar.take(Duration::from_millis(200)) {
                        let at = frame.capture_unix_ns;
                        // the receiver thread assembled the revolution; the
                        // wait for it is not the node's work
                        return Some((k, at, frame, StageTimes::default()));
                    }
                    if warned.elapsed() > Duration::from_secs(5) {
                        tracing::warn!(addr = %lidar.local_addr, "no LiDAR revolution for 5 s");
                        warned = Instant::now();
                    }
                }
            }
            Self::ReplayFast { stream, shift_ns } => {
                let t0 = Instant::now();
                let mut frame = stream.next_frame()?;
                let at = frame.capture_unix_ns + *shift_ns;
                restamp(&mut frame, at);
                let k = at.div_euclid(trigger.period_ns()).max(0) as u64;
                // two frames in one trigger period keep distinct sequences
                let k = last_k.map_or(k, |prev| k.max(prev + 1));
                Some((k, at, frame, decoded(t0)))
            }
        }
    }
}

/// The frames taken so far, as the next one's trigger needs them.
#[derive(Debug, Default)]
struct Pacing {
    /// The last frame's trigger index.
    last_k: Option<u64>,
    /// When the thread last woke for a trigger.
    last_woke: Option<Instant>,
}

/// Capture time of a recorded frame read since `t0`.
fn decoded(t0: Instant) -> StageTimes {
    StageTimes {
        capture_ms: t0.elapsed().as_secs_f64() * 1e3,
        ..StageTimes::default()
    }
}

fn capture_loop(
    mut frames: Frames,
    mut pipeline: NodePipeline,
    trigger: SoftTrigger,
    max_frames: Option<u64>,
    lists: &mpsc::Sender<v1::ObjectList>,
    stats: &AgentStats,
    stop: &AtomicBool,
) {
    let mut done = 0_u64;
    let mut pacing = Pacing::default();
    while !stop.load(Relaxed) && max_frames.is_none_or(|f| done < f) {
        let Some((k, at, frame, before)) = frames.next(trigger, &mut pacing, stats, stop) else {
            tracing::info!("end of the recording");
            return;
        };
        let out = {
            let _span = tracing::debug_span!("perception", k).entered();
            pipeline.process(&frame, before)
        };
        let list = v1::ObjectList {
            sequence: 0, // the uplink numbers the lists
            node_capture_unix_ns: at,
            node_send_unix_ns: 0,
            frame_id: "map".into(),
            // on the monotonic clock, so a clock step or a replay's stamps
            // (set back by the recording's length) do not count
            processing_ns: (out.times.total_ms() * 1e6).round() as i64,
            frame_index: k,
            objects: out.objects,
        };
        stats.objects.store(list.objects.len() as u64, Relaxed);
        if let Ok(mut t) = stats.times.lock() {
            *t = out.times;
        }
        stats.last_frame_index.store(k, Relaxed);
        stats.frames.fetch_add(1, Relaxed);
        pacing.last_k = Some(k);
        done += 1;
        if lists.blocking_send(list).is_err() {
            return; // the uplink ended
        }
    }
}

/// An image detector's box as the camera fusion takes the simulator's.
fn to_sim_detection(d: &corridor_perception::camera_fusion::Detection) -> SimDetection {
    use corridor_perception::camera_fusion::BoxKind;
    SimDetection {
        class: match d.kind {
            BoxKind::Person => BoxClass::Person,
            BoxKind::Foot => BoxClass::Foot,
            BoxKind::Bed => BoxClass::Bed,
            BoxKind::Robot => BoxClass::Robot,
        },
        score: d.score,
        box_px: [d.bbox.x_min, d.bbox.y_min, d.bbox.x_max, d.bbox.y_max],
        ground_truth_id: 0,
    }
}
