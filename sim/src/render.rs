//! Renders a scene frame by frame: what every node's LiDAR and cameras
//! capture at each soft-trigger instant, and the ground truth. Frame k is a
//! pure function of (scene, options, k): any process, any order, same data.

use corridor_perception::camera::Camera;
use corridor_proto::v1;

use crate::actors::{ActorClass, ActorState};
use crate::detector::{self, DetectorModel, SimDetection};
use crate::lidar::{LidarNoise, LidarPoint, LidarRig};
use crate::rng::Rng;
use crate::scenario::{DEFAULT_START_UNIX_NS, Scene};

/// How to render.
#[derive(Debug, Clone, PartialEq)]
pub struct RenderOptions {
    /// Frame rate of the soft trigger.
    pub rate_hz: f64,
    /// Simulated clock at frame 0.
    pub start_unix_ns: i64,
    pub noise: LidarNoise,
    pub detector: DetectorModel,
}

impl Default for RenderOptions {
    fn default() -> Self {
        Self {
            rate_hz: 10.0,
            start_unix_ns: DEFAULT_START_UNIX_NS,
            noise: LidarNoise::default(),
            detector: DetectorModel::default(),
        }
    }
}

/// The detections of one camera image.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraFrame {
    pub camera_id: String,
    pub capture_unix_ns: i64,
    pub detections: Vec<SimDetection>,
}

/// What one node captured at one trigger.
#[derive(Debug, Clone, PartialEq)]
pub struct NodeFrame {
    pub node_id: String,
    pub capture_unix_ns: i64,
    pub points: Vec<LidarPoint>,
    pub cameras: Vec<CameraFrame>,
}

/// Everything at one trigger instant.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    pub index: u64,
    pub stamp_unix_ns: i64,
    pub nodes: Vec<NodeFrame>,
    pub ground_truth: Vec<ActorState>,
}

/// A scene with its sensors placed, ready to render frames.
#[derive(Debug)]
pub struct Renderer {
    pub scene: Scene,
    pub options: RenderOptions,
    rigs: Vec<LidarRig>,
    cameras: Vec<Vec<Camera>>,
}

impl Renderer {
    #[must_use]
    pub fn new(scene: Scene, options: RenderOptions) -> Self {
        let rigs = scene
            .site
            .nodes
            .iter()
            .map(|n| LidarRig::new(&scene.site, n))
            .collect();
        let cameras = scene
            .site
            .nodes
            .iter()
            .map(super::site::NodeConfig::cameras)
            .collect();
        Self {
            scene,
            options,
            rigs,
            cameras,
        }
    }

    /// Trigger instant of frame `k`.
    #[must_use]
    pub fn stamp_unix_ns(&self, k: u64) -> i64 {
        self.options.start_unix_ns + (k as f64 * 1e9 / self.options.rate_hz).round() as i64
    }

    /// Seconds since the scene's start at frame `k`.
    #[must_use]
    pub fn time_s(&self, k: u64) -> f64 {
        (self.stamp_unix_ns(k) - self.options.start_unix_ns) as f64 * 1e-9
    }

    /// Ground truth at frame `k` (cheap: no sensors).
    #[must_use]
    pub fn ground_truth(&self, k: u64) -> Vec<ActorState> {
        self.scene.states_at(self.time_s(k))
    }

    /// One node's capture at frame `k`.
    #[must_use]
    pub fn node_frame(&self, node: usize, k: u64) -> NodeFrame {
        self.node_frame_at(node, k, self.stamp_unix_ns(k))
    }

    /// One node's capture at the instant `stamp_unix_ns` (scene time counts
    /// from `options.start_unix_ns`), its noise drawn for frame number `k`:
    /// live sources that trigger at k·period of the clock render here, and
    /// every node asked for the same instant sees the same world.
    #[must_use]
    pub fn node_frame_at(&self, node: usize, k: u64, stamp_unix_ns: i64) -> NodeFrame {
        let seed = self.scene.spec.seed;
        let stamp = stamp_unix_ns;
        let t = (stamp - self.options.start_unix_ns) as f64 * 1e-9;
        let parts = self.scene.parts_at(t);
        let mut rng = Rng::derive(seed, &[1, node as u64, k]);
        let points = self.rigs[node].scan(&parts, &self.options.noise, &mut rng);
        let det = &self.options.detector;
        let cameras = self.cameras[node]
            .iter()
            .enumerate()
            .map(|(c, cam)| {
                let mut rng = Rng::derive(seed, &[2, node as u64, c as u64, k]);
                let lag_s = rng.normal(det.lag_mean_s, det.lag_sd_s).max(0.0);
                let states = self.scene.states_at(t + lag_s);
                CameraFrame {
                    camera_id: cam.id.clone(),
                    capture_unix_ns: stamp + (lag_s * 1e9).round() as i64,
                    detections: detector::detect(cam, &self.scene.site, &states, det, &mut rng),
                }
            })
            .collect();
        NodeFrame {
            node_id: self.scene.site.nodes[node].id.clone(),
            capture_unix_ns: stamp,
            points,
            cameras,
        }
    }

    /// Every node's capture and the ground truth at frame `k`.
    #[must_use]
    pub fn frame(&self, k: u64) -> Frame {
        Frame {
            index: k,
            stamp_unix_ns: self.stamp_unix_ns(k),
            nodes: (0..self.rigs.len())
                .map(|n| self.node_frame(n, k))
                .collect(),
            ground_truth: self.ground_truth(k),
        }
    }

    /// The cameras of node `node`.
    #[must_use]
    pub fn cameras(&self, node: usize) -> &[Camera] {
        &self.cameras[node]
    }

    /// The LiDAR rig of node `node`.
    #[must_use]
    pub fn rig(&self, node: usize) -> &LidarRig {
        &self.rigs[node]
    }

    /// Nodes' descriptions, as recorded and as sent in Hello.
    #[must_use]
    pub fn node_descriptions(&self) -> Vec<v1::NodeDescription> {
        let period = (1e9 / self.options.rate_hz).round() as i64;
        self.scene
            .site
            .nodes
            .iter()
            .map(|n| n.description(&self.scene.site.level_name, period))
            .collect()
    }
}

/// The contract's class of an actor.
#[must_use]
pub fn object_class(c: ActorClass) -> v1::ObjectClass {
    match c {
        ActorClass::Person => v1::ObjectClass::Person,
        ActorClass::Bed => v1::ObjectClass::Bed,
        ActorClass::Robot => v1::ObjectClass::Robot,
    }
}

/// The contract's ground-truth message of a frame.
#[must_use]
pub fn to_ground_truth_frame(
    level_name: &str,
    index: u64,
    stamp_unix_ns: i64,
    states: &[ActorState],
) -> v1::GroundTruthFrame {
    v1::GroundTruthFrame {
        stamp_unix_ns,
        frame_index: index,
        level_name: level_name.to_owned(),
        objects: states
            .iter()
            .map(|s| v1::GroundTruthObject {
                id: s.id,
                object_class: object_class(s.class) as i32,
                pose: Some(v1::Pose2 {
                    x_m: s.position.x,
                    y_m: s.position.y,
                    yaw_rad: s.yaw_rad,
                }),
                length_m: s.length_m,
                width_m: s.width_m,
                height_m: s.height_m,
                vx_mps: s.velocity_mps.x,
                vy_mps: s.velocity_mps.y,
            })
            .collect(),
    }
}
