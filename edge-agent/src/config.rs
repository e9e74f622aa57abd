//! The node's configuration (`corridor edge --config node.toml`): who it is,
//! where the server is, what it senses and how it perceives and uplinks.
//! Every key has a default; unknown keys are errors that name the key.
//!
//! ```toml
//! [node]
//! id = "node-a"
//! token = "node-a-secret"
//! server = "http://127.0.0.1:50051"
//!
//! [source]            # the live simulator
//! kind = "sim"
//! scenario = "nine-people"
//! seed = 1
//! # epoch_unix_ns = 0  # scene time 0; default: 00:00 UTC of today, so
//! #                    # agents started apart still see the same world
//! # or a recording:    kind = "mcap", path = "scene.mcap",
//! #                    as_fast_as_possible = false, loop = false
//!
//! [trigger]
//! rate_hz = 10.0
//!
//! # [tls]             # for an https:// server
//! # ca_pem = "ca.pem"           # the CA that signed the server's certificate
//! # cert_pem = "node-a.pem"     # this node's certificate and key, when the
//! # key_pem = "node-a.key"      #   server requires node certificates (mTLS)
//! # domain = "corridor.local"   # the name in the server's certificate
//! #                             #   (default: the host of node.server)
//!
//! [uplink]
//! buffer_lists = 300
//! max_list_age_s = 5.0
//! inject_delay_ms = 0.0
//! inject_sd_ms = 0.0
//! ```

use std::path::{Path, PathBuf};

use corridor_perception::pipeline::LocalConfig;
use corridor_perception::tracking::TrackerConfig;
use serde::Deserialize;

/// Why a configuration was refused.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("cannot read {path}: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{0}")]
    Parse(String),
    /// Every invalid value found (at least one), by key.
    #[error("{}", corridor_perception::problems::listed(.0))]
    Invalid(Vec<Problem>),
}

/// One invalid value of a node configuration.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Problem {
    pub key: &'static str,
    pub message: String,
}

impl std::fmt::Display for Problem {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "`{}`: {}", self.key, self.message)
    }
}

/// The whole node configuration.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EdgeConfig {
    pub node: NodeSection,
    pub source: SourceConfig,
    pub trigger: TriggerSection,
    pub perception: PerceptionSection,
    pub detector: DetectorSection,
    pub uplink: UplinkSection,
    /// TLS towards an `https://` server.
    pub tls: Option<TlsSection>,
}

/// `[tls]`: how the node checks the server and, for mTLS, proves itself.
#[derive(Debug, Clone, Default, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TlsSection {
    /// CA certificate(s), PEM, that the server's certificate must chain to.
    pub ca_pem: PathBuf,
    /// This node's certificate chain and key, PEM (both or neither).
    #[serde(default)]
    pub cert_pem: Option<PathBuf>,
    #[serde(default)]
    pub key_pem: Option<PathBuf>,
    /// The server name to verify (default: the host of `node.server`).
    #[serde(default)]
    pub domain: Option<String>,
}

impl TlsSection {
    /// tonic's client configuration, files read.
    ///
    /// # Errors
    /// A file that cannot be read.
    pub fn client_config(&self) -> Result<tonic::transport::ClientTlsConfig, ConfigError> {
        let read = |p: &Path| {
            std::fs::read(p).map_err(|source| ConfigError::Read {
                path: p.to_path_buf(),
                source,
            })
        };
        let mut c = tonic::transport::ClientTlsConfig::new()
            .ca_certificate(tonic::transport::Certificate::from_pem(read(&self.ca_pem)?));
        if let (Some(cert), Some(key)) = (&self.cert_pem, &self.key_pem) {
            c = c.identity(tonic::transport::Identity::from_pem(
                read(cert)?,
                read(key)?,
            ));
        }
        if let Some(d) = &self.domain {
            c = c.domain_name(d.clone());
        }
        Ok(c)
    }
}

/// `[detector]`: where the camera boxes come from.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum DetectorSection {
    /// The simulator's detector model (no images, no ONNX Runtime).
    #[default]
    Sim,
    /// A YOLOv8-layout ONNX model run by ONNX Runtime on each camera image
    /// (the live simulator renders flat-shaded images for it).
    Onnx {
        model: PathBuf,
        /// `libonnxruntime.so`; default: `ORT_DYLIB_PATH`.
        #[serde(default)]
        runtime: Option<PathBuf>,
        /// Confidence, NMS IoU, class mapping (default: person, foot, bed).
        #[serde(default)]
        yolo: crate::detector::YoloConfig,
    },
}

/// `[node]`: identity and server.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NodeSection {
    /// The node id the server's config knows (also the site node simulated).
    pub id: String,
    /// The node's token (as in the server's `[[node]]` entry).
    pub token: String,
    /// The server's gRPC endpoint.
    pub server: String,
}

impl Default for NodeSection {
    fn default() -> Self {
        Self {
            id: "node-a".into(),
            token: String::new(),
            server: "http://127.0.0.1:50051".into(),
        }
    }
}

/// `[source]`: where frames come from.
#[derive(Debug, Clone, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum SourceConfig {
    /// The simulator, rendered live at the trigger instants.
    Sim(SimSource),
    /// A `corridor sim record` file, replayed.
    Mcap(McapSource),
    /// A ROS bag (ROS 1 `.bag`, ROS 2 MCAP or sqlite3), replayed.
    Bag(BagSource),
    /// A LiDAR's own UDP packets: live from a socket, or a pcap capture.
    Lidar(LidarSource),
}

impl Default for SourceConfig {
    fn default() -> Self {
        Self::Sim(SimSource::default())
    }
}

/// The live simulated scene. Agents with the same scenario, seed and epoch
/// see the same world at the same instants.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimSource {
    pub scenario: String,
    pub seed: u64,
    /// Site description (YAML/JSON as `corridor sim site`); default: the
    /// built-in hospital hall.
    pub site: Option<PathBuf>,
    /// The instant of scene time 0. Default: 00:00 UTC of the day the agent
    /// starts.
    pub epoch_unix_ns: Option<i64>,
    /// Which of the site's nodes this agent is; default: `node.id`.
    pub site_node: Option<String>,
}

impl Default for SimSource {
    fn default() -> Self {
        Self {
            scenario: "nine-people".into(),
            seed: 1,
            site: None,
            epoch_unix_ns: None,
            site_node: None,
        }
    }
}

/// A recording replayed: in real time, one frame per trigger instant and
/// stamped with it (the recording's rate must be the trigger's); or as fast
/// as possible, keeping the recorded spacing, stamped so the last frame is
/// the start instant.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct McapSource {
    pub path: PathBuf,
    /// The site it was recorded in (sensor mounting, cameras, walls for the
    /// learned ROI); default: the built-in hospital hall.
    #[serde(default)]
    pub site: Option<PathBuf>,
    /// Which of the recording's nodes this agent is; default: `node.id`.
    #[serde(default)]
    pub site_node: Option<String>,
    #[serde(default)]
    pub as_fast_as_possible: bool,
    /// Start again at the end (real time only).
    #[serde(default, rename = "loop")]
    pub looped: bool,
}

/// A real recording: a ROS 1 or ROS 2 bag with the node's LiDAR scans
/// (`sensor_msgs/PointCloud2`), optionally camera calibration
/// (`sensor_msgs/CameraInfo`) and 2D detections (`vision_msgs/
/// Detection2DArray` or jsk `BoundingBoxArray`), and `/tf_static` / `/tf`
/// placing the LiDAR and cameras in `map_frame`. Replayed like a recording:
/// in real time (the bag's LiDAR rate must be the trigger's) or as fast as
/// possible.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BagSource {
    /// The bag file or rosbag2 directory.
    pub path: PathBuf,
    /// The node's PointCloud2 topic.
    pub lidar_topic: String,
    /// LiDAR model (`helios32`, `vlp16`, `os64`): ring elevations for rings
    /// recovered from elevation, and the clustering's ring spacing.
    #[serde(default = "default_bag_lidar")]
    pub lidar: String,
    /// The frame the node reports in (the root of the tf tree it uses).
    #[serde(default = "default_map_frame")]
    pub map_frame: String,
    #[serde(default)]
    pub cameras: Vec<BagCamera>,
    /// Which detector labels are which class.
    #[serde(default)]
    pub classes: ClassMap,
    #[serde(default)]
    pub as_fast_as_possible: bool,
    /// Start again at the end (real time only).
    #[serde(default, rename = "loop")]
    pub looped: bool,
}

/// A LiDAR streaming its packets (Velodyne VLP-16 here; a vendor is one
/// decoder file in `corridor-sensor-io`), live on `udp` or replayed from a
/// `pcap` capture. Raw packets carry no pose and no images: the LiDAR's pose
/// in `map` is configured, and there are no cameras (classes come from the
/// clusters' shapes).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LidarSource {
    /// Packet format and ring table (`vlp16`).
    #[serde(default = "default_bag_lidar")]
    pub model: String,
    /// Listen address for live packets, e.g. `0.0.0.0:2368`.
    #[serde(default)]
    pub udp: Option<String>,
    /// A capture to replay instead.
    #[serde(default)]
    pub pcap: Option<PathBuf>,
    /// The data port in the capture.
    #[serde(default = "default_lidar_port")]
    pub port: u16,
    pub pose: SensorPose,
    /// pcap only: unpaced, keeping the recorded spacing.
    #[serde(default)]
    pub as_fast_as_possible: bool,
    /// pcap only: start again at the end (real time only).
    #[serde(default, rename = "loop")]
    pub looped: bool,
}

fn default_lidar_port() -> u16 {
    2368
}

/// A sensor's pose in `map`: p_map = R(roll, pitch, yaw) · p_sensor + t
/// (R = Rz(yaw)·Ry(pitch)·Rx(roll), as ROS `static_transform_publisher`).
#[derive(Debug, Clone, Copy, Deserialize, PartialEq, Default)]
#[serde(deny_unknown_fields, default)]
pub struct SensorPose {
    pub x_m: f64,
    pub y_m: f64,
    pub z_m: f64,
    pub roll_rad: f64,
    pub pitch_rad: f64,
    pub yaw_rad: f64,
}

impl SensorPose {
    #[must_use]
    pub fn to_iso3(&self) -> corridor_perception::geometry::Iso3 {
        corridor_perception::geometry::Iso3::from_xyz_rpy(
            corridor_perception::geometry::Vec3::new(self.x_m, self.y_m, self.z_m),
            self.roll_rad,
            self.pitch_rad,
            self.yaw_rad,
        )
    }
}

fn default_bag_lidar() -> String {
    "vlp16".into()
}

fn default_map_frame() -> String {
    "map".into()
}

/// One camera of a bag: its calibration and detections topics.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BagCamera {
    pub info_topic: String,
    pub detections_topic: String,
    /// The detector ran on rectified images (`image_rect`): boxes are used
    /// with CameraInfo's P as they are. Default: raw images, so boxes are
    /// undistorted with K and D (plumb_bob or rational_polynomial).
    #[serde(default)]
    pub rectified: bool,
}

/// Detector labels (vision_msgs `class_id`, integer ids as text) per class;
/// boxes with any other label are ignored. Default: the names themselves
/// (`person`, `foot`, `bed`, `robot`); for a COCO model, `person = ["0"]`.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct ClassMap {
    pub person: Vec<String>,
    pub foot: Vec<String>,
    pub bed: Vec<String>,
    pub robot: Vec<String>,
}

impl Default for ClassMap {
    fn default() -> Self {
        Self {
            person: vec!["person".into()],
            foot: vec!["foot".into()],
            bed: vec!["bed".into()],
            robot: vec!["robot".into()],
        }
    }
}

/// `[trigger]`: the soft trigger.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TriggerSection {
    /// Frames at k / rate_hz seconds of the node clock.
    pub rate_hz: f64,
}

impl Default for TriggerSection {
    fn default() -> Self {
        Self { rate_hz: 10.0 }
    }
}

/// `[perception]`: local perception settings.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PerceptionSection {
    /// ROI: a map_server YAML (mask image beside it), or learned from
    /// `roi_learn_frames` scans of the empty scene when absent (sim only).
    pub roi_map: Option<PathBuf>,
    pub roi_learn_frames: u64,
    pub local: LocalConfig,
    pub tracker: TrackerConfig,
}

impl Default for PerceptionSection {
    fn default() -> Self {
        Self {
            roi_map: None,
            roi_learn_frames: 10,
            local: LocalConfig::default(),
            tracker: TrackerConfig::default(),
        }
    }
}

/// `[uplink]`: the gRPC stream to the server.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct UplinkSection {
    /// Unacknowledged lists kept for resending (oldest dropped beyond).
    pub buffer_lists: usize,
    /// Lists older than this are not resent (they no longer matter).
    pub max_list_age_s: f64,
    /// Reconnect backoff: first wait, doubling up to the maximum, ±50 % jitter.
    pub backoff_initial_s: f64,
    pub backoff_max_s: f64,
    pub connect_timeout_s: f64,
    /// HTTP/2 keepalive pings (the server's are 10 s / 5 s).
    pub keepalive_interval_s: f64,
    pub keepalive_timeout_s: f64,
    /// Clock probes: this many at start, 200 ms apart, then one per interval.
    pub clock_probe_burst: u32,
    pub clock_probe_interval_s: f64,
    /// Experiments: each list waits a normal(mean, sd) delay before it is
    /// sent (in order), as over a slow network.
    pub inject_delay_ms: f64,
    pub inject_sd_ms: f64,
}

impl Default for UplinkSection {
    fn default() -> Self {
        Self {
            buffer_lists: 300,
            max_list_age_s: 5.0,
            backoff_initial_s: 0.2,
            backoff_max_s: 5.0,
            connect_timeout_s: 2.0,
            keepalive_interval_s: 10.0,
            keepalive_timeout_s: 5.0,
            clock_probe_burst: 5,
            clock_probe_interval_s: 1.0,
            inject_delay_ms: 0.0,
            inject_sd_ms: 0.0,
        }
    }
}

impl EdgeConfig {
    /// Reads and validates a TOML file.
    ///
    /// # Errors
    /// Unreadable file, bad TOML or unknown key, invalid value.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.to_owned(),
            source,
        })?;
        Self::parse(&text).map_err(|e| match e {
            ConfigError::Parse(m) => ConfigError::Parse(format!("{}: {m}", path.display())),
            ConfigError::Invalid(problems) => ConfigError::Parse(format!(
                "{}: {}",
                path.display(),
                corridor_perception::problems::listed(&problems)
            )),
            other @ ConfigError::Read { .. } => other,
        })
    }

    /// Parses and validates TOML text.
    ///
    /// # Errors
    /// Bad TOML or unknown key, invalid value.
    pub fn parse(text: &str) -> Result<Self, ConfigError> {
        let config: Self = toml::from_str(text).map_err(|e| ConfigError::Parse(e.to_string()))?;
        config.validate()?;
        Ok(config)
    }

    /// Checks values a TOML type cannot.
    ///
    /// # Errors
    /// [`ConfigError::Invalid`] with every invalid value, by key
    /// ([`Self::problems`]), so that one edit fixes them all.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let problems = self.problems();
        if problems.is_empty() {
            Ok(())
        } else {
            Err(ConfigError::Invalid(problems))
        }
    }

    /// Every invalid value, by key, in the order of the sections (none:
    /// the configuration is valid).
    #[must_use]
    pub fn problems(&self) -> Vec<Problem> {
        let mut problems = Vec::new();
        let mut invalid = |key, message: &str| {
            problems.push(Problem {
                key,
                message: message.to_owned(),
            });
        };
        if self.node.id.is_empty() {
            invalid("node.id", "must not be empty");
        }
        if self.node.token.len() < 8 {
            invalid(
                "node.token",
                "must be at least 8 characters (the server's [[node]] token)",
            );
        }
        if !(self.node.server.starts_with("http://") || self.node.server.starts_with("https://")) {
            invalid(
                "node.server",
                "must be a URL such as http://127.0.0.1:50051",
            );
        }
        if let Some(tls) = &self.tls {
            if !self.node.server.starts_with("https://") {
                invalid("tls", "is set, but node.server is not an https:// URL");
            }
            if tls.cert_pem.is_some() != tls.key_pem.is_some() {
                invalid("tls", "give cert_pem and key_pem together");
            }
        } else if self.node.server.starts_with("https://") {
            invalid(
                "tls.ca_pem",
                "an https:// server needs the CA that signed its certificate",
            );
        }
        let t = &self.trigger;
        if !(t.rate_hz.is_finite() && t.rate_hz > 0.0 && t.rate_hz <= 100.0) {
            invalid("trigger.rate_hz", "must be in (0, 100]");
        }
        let u = &self.uplink;
        if u.buffer_lists == 0 {
            invalid("uplink.buffer_lists", "must be at least 1");
        }
        for (key, v) in [
            ("uplink.max_list_age_s", u.max_list_age_s),
            ("uplink.backoff_initial_s", u.backoff_initial_s),
            ("uplink.backoff_max_s", u.backoff_max_s),
            ("uplink.connect_timeout_s", u.connect_timeout_s),
            ("uplink.keepalive_interval_s", u.keepalive_interval_s),
            ("uplink.keepalive_timeout_s", u.keepalive_timeout_s),
            ("uplink.clock_probe_interval_s", u.clock_probe_interval_s),
        ] {
            if !(v.is_finite() && v > 0.0 && v <= 86_400.0) {
                invalid(key, "must be a duration in (0, 86400] seconds");
            }
        }
        if u.backoff_max_s < u.backoff_initial_s {
            invalid("uplink.backoff_max_s", "must be ≥ uplink.backoff_initial_s");
        }
        for (key, v) in [
            ("uplink.inject_delay_ms", u.inject_delay_ms),
            ("uplink.inject_sd_ms", u.inject_sd_ms),
        ] {
            if !(v.is_finite() && (0.0..=60_000.0).contains(&v)) {
                invalid(key, "must be in [0, 60000] ms");
            }
        }
        if let SourceConfig::Bag(bag) = &self.source {
            if bag.lidar_topic.trim().is_empty() {
                invalid(
                    "source.lidar_topic",
                    "must name the bag's PointCloud2 topic",
                );
            }
            if corridor_perception::geometry::LidarGeometry::preset(&bag.lidar).is_none() {
                invalid(
                    "source.lidar",
                    &format!(
                        "unknown LiDAR model `{}` (known: {})",
                        bag.lidar,
                        corridor_perception::geometry::LIDAR_PRESETS.join(", ")
                    ),
                );
            }
        }
        if let SourceConfig::Lidar(l) = &self.source {
            if l.udp.is_some() == l.pcap.is_some() {
                invalid(
                    "source.udp",
                    "give exactly one of source.udp (live) and source.pcap (a capture)",
                );
            }
            if corridor_sensor_io::lidar::decoder_for(&l.model).is_none() {
                invalid(
                    "source.model",
                    &format!("no packet decoder for `{}` (known: vlp16)", l.model),
                );
            }
            let p = &l.pose;
            if ![p.x_m, p.y_m, p.z_m, p.roll_rad, p.pitch_rad, p.yaw_rad]
                .iter()
                .all(|v| v.is_finite())
            {
                invalid("source.pose", "must be finite");
            }
        }
        if matches!(self.detector, DetectorSection::Onnx { .. })
            && matches!(
                self.source,
                SourceConfig::Mcap(_) | SourceConfig::Bag(_) | SourceConfig::Lidar(_)
            )
        {
            invalid(
                "detector.kind",
                "`onnx` needs camera images; a recording carries detections only (use `sim`)",
            );
        }
        if let Err(message) = self.perception.local.validate() {
            invalid("perception.local", &message);
        }
        if let Err(message) = self.perception.tracker.validate() {
            invalid("perception.tracker", &message);
        }
        if self.perception.roi_learn_frames == 0 && self.perception.roi_map.is_none() {
            invalid(
                "perception.roi_learn_frames",
                "must be at least 1 when no perception.roi_map is given",
            );
        }
        problems
    }

    /// What is valid but probably not meant: a server beyond this machine
    /// over plain `http://` (the token and the lists cross the network in
    /// plain text). Logged at start, printed by `corridor edge --check`.
    #[must_use]
    pub fn warnings(&self) -> Vec<String> {
        let mut out = Vec::new();
        if let Some(rest) = self.node.server.strip_prefix("http://") {
            let host = rest
                .parse::<tonic::transport::Uri>()
                .ok()
                .and_then(|u| u.host().map(str::to_owned))
                .unwrap_or_default();
            let ip = host.trim_start_matches('[').trim_end_matches(']');
            let loopback = host == "localhost"
                || ip
                    .parse::<std::net::IpAddr>()
                    .is_ok_and(|a| a.is_loopback());
            if !loopback {
                out.push(format!(
                    "node.server {} is plain http:// beyond this machine: the token and the lists \
                     cross the network in plain text (an https:// server and [tls], SECURITY.md)",
                    self.node.server
                ));
            }
        }
        out
    }

    /// The trigger period in nanoseconds.
    #[must_use]
    pub fn period_ns(&self) -> i64 {
        (1e9 / self.trigger.rate_hz).round() as i64
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use corridor_perception::tracking::ClassModel;

    #[test]
    fn defaults_need_only_a_token() {
        let c = EdgeConfig::parse("[node]\ntoken = \"node-a-secret\"\n").unwrap();
        assert_eq!(c.node.id, "node-a");
        assert_eq!(c.period_ns(), 100_000_000);
        assert!(matches!(c.source, SourceConfig::Sim(ref s) if s.scenario == "nine-people"));
    }

    #[test]
    fn the_example_configs_in_docs_are_valid() {
        for (name, text) in [
            (
                "node-bag.toml",
                include_str!("../../docs/examples/node-bag.toml"),
            ),
            (
                "node-lidar.toml",
                include_str!("../../docs/examples/node-lidar.toml"),
            ),
        ] {
            let c = EdgeConfig::parse(text).unwrap_or_else(|e| panic!("docs/examples/{name}: {e}"));
            assert!(
                matches!(c.source, SourceConfig::Bag(_) | SourceConfig::Lidar(_)),
                "{name}"
            );
        }
    }

    #[test]
    fn a_bag_source_parses_with_defaults_and_bad_models_are_named() {
        let text = "[node]\ntoken = \"node-a-secret\"\n[source]\nkind = \"bag\"\npath = \"run.bag\"\nlidar_topic = \"/velodyne_points\"\n[[source.cameras]]\ninfo_topic = \"/cam/camera_info\"\ndetections_topic = \"/cam/detections\"\n[source.classes]\nperson = [\"0\"]\n";
        let c = EdgeConfig::parse(text).unwrap();
        let SourceConfig::Bag(b) = &c.source else {
            panic!("not a bag source")
        };
        assert_eq!((b.lidar.as_str(), b.map_frame.as_str()), ("vlp16", "map"));
        assert_eq!(b.cameras.len(), 1);
        assert_eq!(b.classes.person, ["0"]);
        assert_eq!(b.classes.bed, ["bed"], "unset classes keep their defaults");
        let e = EdgeConfig::parse(&text.replace("lidar_topic", "lidar = \"hdl99\"\nlidar_topic"))
            .unwrap_err();
        assert!(
            e.to_string().contains("source.lidar") && e.to_string().contains("vlp16"),
            "{e}"
        );
    }

    #[test]
    fn every_mistake_is_named_at_once() {
        let text = "[node]\ntoken = \"short\"\nserver = \"127.0.0.1:50051\"\n\
                    [trigger]\nrate_hz = 0\n[uplink]\ninject_sd_ms = -1\n";
        let config: EdgeConfig = toml::from_str(text).unwrap();
        let keys: Vec<&str> = config.problems().iter().map(|p| p.key).collect();
        assert_eq!(
            keys,
            [
                "node.token",
                "node.server",
                "trigger.rate_hz",
                "uplink.inject_sd_ms"
            ]
        );
        let message = EdgeConfig::parse(text).unwrap_err().to_string();
        assert!(
            message.starts_with("4 problems:\n  - `node.token`: must be at least 8"),
            "{message}"
        );
        assert_eq!(message.lines().count(), 5, "{message}");
        // a single mistake reads as before, on one line
        let one = EdgeConfig::parse("[node]\ntoken = \"node-a-secret\"\n[trigger]\nrate_hz = 0\n")
            .unwrap_err()
            .to_string();
        assert_eq!(one, "`trigger.rate_hz`: must be in (0, 100]");
        // a file's problems name the file
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("node.toml");
        std::fs::write(&path, text).unwrap();
        let message = EdgeConfig::load(&path).unwrap_err().to_string();
        assert!(
            message.starts_with(&format!(
                "{}: 4 problems:\n  - `node.token`",
                path.display()
            )),
            "{message}"
        );
    }

    #[test]
    fn a_plain_server_beyond_this_machine_is_warned_of() {
        let with = |server: &str| EdgeConfig {
            node: NodeSection {
                server: server.into(),
                ..NodeSection::default()
            },
            ..EdgeConfig::default()
        };
        for quiet in [
            "http://127.0.0.1:50051",
            "http://localhost:50051",
            "http://[::1]:50051",
            "https://10.0.0.5:50051",
        ] {
            assert!(with(quiet).warnings().is_empty(), "{quiet}");
        }
        for loud in ["http://10.0.0.5:50051", "http://center.hospital:50051"] {
            let w = with(loud).warnings();
            assert!(w.len() == 1 && w[0].contains("plain text"), "{loud}: {w:?}");
        }
    }

    #[test]
    fn errors_name_the_key() {
        let e = EdgeConfig::parse("[node]\ntoken = \"short\"\n").unwrap_err();
        assert!(e.to_string().contains("node.token"), "{e}");
        let e = EdgeConfig::parse("[node]\ntoken = \"node-a-secret\"\n[trigger]\nrate_hz = -1\n")
            .unwrap_err();
        assert!(e.to_string().contains("trigger.rate_hz"), "{e}");
        let e = EdgeConfig::parse("[node]\ntoken = \"node-a-secret\"\nbogus = 1\n").unwrap_err();
        assert!(e.to_string().contains("bogus"), "{e}");
        let e = EdgeConfig::parse(
            "[node]\ntoken = \"node-a-secret\"\n[uplink]\ninject_delay_ms = nan\n",
        )
        .unwrap_err();
        assert!(e.to_string().contains("uplink.inject_delay_ms"), "{e}");
        let e = EdgeConfig::parse("[node]\ntoken = \"node-a-secret\"\n[source]\nkind = \"tape\"\n")
            .unwrap_err();
        assert!(e.to_string().contains("tape"), "{e}");
        let e = EdgeConfig::parse(
            "[node]\ntoken = \"node-a-secret\"\n[perception.tracker]\nisolation_m = nan\n",
        )
        .unwrap_err();
        assert!(
            e.to_string().contains("perception.tracker") && e.to_string().contains("isolation_m"),
            "{e}"
        );
        let e = EdgeConfig::parse(
            "[node]\ntoken = \"node-a-secret\"\n[perception.local]\nstack_merge_m = -1.0\n",
        )
        .unwrap_err();
        assert!(
            e.to_string().contains("perception.local") && e.to_string().contains("stack_merge_m"),
            "{e}"
        );
    }

    #[test]
    fn a_misspelt_perception_key_is_refused_and_a_class_table_may_set_one_key() {
        let node = "[node]\ntoken = \"node-a-secret\"\n";
        for (table, says) in [
            ("[perception.local]\nstack_merge = 0.1", "stack_merge"),
            ("[perception.local.filter]\nmin_point = 3", "min_point"),
            ("[perception.local.large]\nwidth = 1.0", "width"),
            (
                "[perception.local.cluster]\nmethod = \"dbscan\"\neps_m = 0.5\nmin_pts = 4\nleaf = 8",
                "leaf",
            ),
            (
                "[perception.local.cluster]\nmethod = \"scan-pattern\"\nmax_gap = 0.3",
                "max_gap",
            ),
            (
                "[perception.tracker]\nreport_min_return = 3",
                "report_min_return",
            ),
            ("[perception.tracker.person]\naccel_sd = 2.0", "accel_sd"),
        ] {
            let Err(e) = EdgeConfig::parse(&format!("{node}{table}\n")) else {
                panic!("{table} was accepted");
            };
            assert!(e.to_string().contains(says), "{table}: {e}");
        }
        let c = EdgeConfig::parse(&format!(
            "{node}[perception.tracker.person]\naccel_sd_mps2 = 2.0\n[perception.tracker.bed]\nmax_misses = 4\n"
        ))
        .unwrap();
        let (person, bed) = (c.perception.tracker.person, c.perception.tracker.bed);
        assert_eq!(
            person,
            ClassModel {
                accel_sd_mps2: 2.0,
                ..ClassModel::person()
            }
        );
        assert_eq!(
            bed,
            ClassModel {
                max_misses: 4,
                ..ClassModel::bed()
            }
        );
    }
}
