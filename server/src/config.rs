//! The server's configuration: a TOML file, every key optional but the nodes.
//!
//! ```toml
//! [server]
//! grpc_addr = "127.0.0.1:50051"   # where gRPC listens
//! http_addr = "127.0.0.1:8080"     # REST API, /metrics and the dashboard
//! data_dir = "./corridor-data"     # SQLite file corridor.db lives here
//! level_name = "ground"            # the level nodes and zones default to
//! fusion_hz = 10.0                 # fusion cycles per second
//! max_objects_per_list = 512       # larger lists are rejected (TOO_LARGE)
//! max_message_bytes = 4194304      # gRPC messages above this are refused
//! max_future_s = 0.5               # capture stamps later than now + this are rejected
//! max_past_s = 3600.0              # ... and earlier than now - this
//!
//! [fusion]                         # corridor_perception::fusion::FusionConfig
//! compensation = "delay-aware"     # or "baseline" (the paper's)
//! stale_after_s = 1.0              # lists older than this are not fused
//! # person_velocity_memory_s = 3.0 # a person's velocity decorrelates over this when predicted (default: plain CTRV)
//! # captured_in_larger_groups = true # judge views as captured in groups of 3+ views too (sites where 3+ nodes overlap)
//! # ids_by_likelihood = false      # people matched to global tracks by Mahalanobis distance alone (default: by likelihood)
//! # votes_by_age = false           # every node track's vote for an id counts in full (default: by how long it held it, full at 1 s)
//! reacquire_mps = 1.5              # a person found again takes back a track within gate_m + this x seconds unseen, at most 1.5 m (0: gate_m)
//! min_separation_m = 0.3           # a node's two tracks closer than this are one body: one is left out (0: off)
//! # [fusion.person]                # a class's motion model (and [fusion.bed]): keys given replace its defaults
//! # accel_sd_mps2 = 3.0
//!
//! [storage]
//! retention_days = 7.0
//! sample_every_cycles = 1          # store the world every n-th fusion cycle
//! occupancy_period_s = 1.0
//! commit_interval_s = 1.0          # the writer commits at most this often (a kill -9 loses up to this)
//! compact_interval_s = 30.0        # ... and this often packs the newest samples into per-track chunks
//! # max_size_mb = 2048.0           # cap on the database; past it writes fail as on a full disk
//!
//! [[node]]
//! id = "node-a"
//! token = "secret-a"               # the node's Hello must carry it
//! # token_sha256 = "..."           # ... or only its SHA-256 (`corridor token new`)
//! pose = { x_m = 0.4, y_m = -0.6, yaw_rad = 0.0 }
//! level = "ground"                 # default: server.level_name
//! coverage_radius_m = 15.0         # drawn on the dashboard
//!
//! [[zone]]
//! id = "hall"
//! name = "Main hall"
//! polygon = [[0.0, -5.0], [26.0, -5.0], [26.0, 5.0], [0.0, 5.0]]
//! capacity = 20                    # optional
//!
//! # [tls]                          # TLS on gRPC and HTTP (default: none)
//! # cert_pem = "server.pem"        # certificate chain, PEM
//! # key_pem = "server.key"         # private key, PEM
//! # client_ca_pem = "nodes-ca.pem" # nodes must present a certificate it signed (mTLS)
//!
//! [[client]]                       # none: reads are open to anyone
//! id = "bed-12"
//! role = "robot"                   # robot: world state; operator: everything
//! token_sha256 = "5e884898da28047151d0e56f8dc6292773603d0d6aabbdd62a11ef721d1542d8"
//!
//! [[wall]]                         # the floor plan the dashboard draws
//! from = [0.0, -5.0]
//! to = [26.0, -5.0]
//! level = "ground"                 # default: server.level_name
//! ```

use std::net::SocketAddr;
use std::path::PathBuf;

use corridor_perception::fusion::FusionConfig;
use corridor_perception::geometry::{Pose2, Vec2};

/// Why a configuration is unusable.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("reading {path}: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: {message}")]
    Parse { path: PathBuf, message: String },
    #[error("{0}")]
    Invalid(String),
}

/// The whole configuration.
#[derive(Debug, Clone, Default, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ServerConfig {
    #[serde(default)]
    pub server: ServerSection,
    #[serde(default)]
    pub fusion: FusionConfig,
    #[serde(default)]
    pub storage: StorageSection,
    #[serde(default, rename = "node")]
    pub nodes: Vec<NodeEntry>,
    #[serde(default, rename = "zone")]
    pub zones: Vec<ZoneEntry>,
    #[serde(default, rename = "wall")]
    pub walls: Vec<WallEntry>,
    #[serde(default, rename = "client")]
    pub clients: Vec<ClientEntry>,
    /// TLS on both ports; none = plain TCP.
    #[serde(default)]
    pub tls: Option<crate::tls::TlsSection>,
}

/// A client (robot, dashboard, operator tool) allowed to read.
#[derive(Debug, Clone, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClientEntry {
    pub id: String,
    pub role: crate::auth::Role,
    /// The token in plain text ...
    #[serde(default)]
    pub token: String,
    /// ... or its SHA-256 digest, 64 hex digits (give one of the two).
    #[serde(default)]
    pub token_sha256: String,
}

impl ClientEntry {
    /// The client's secret (validated configurations only).
    #[must_use]
    pub fn secret(&self) -> crate::auth::Secret {
        secret_of(&self.token, &self.token_sha256)
    }
}

fn secret_of(token: &str, sha256: &str) -> crate::auth::Secret {
    if sha256.is_empty() {
        crate::auth::Secret::of(token)
    } else {
        crate::auth::Secret::from_hex(sha256).unwrap_or(crate::auth::Secret::of(""))
    }
}

/// Checks a `token` / `token_sha256` pair.
fn check_secret(who: &str, token: &str, sha256: &str) -> Result<crate::auth::Secret, ConfigError> {
    match (token.is_empty(), sha256.is_empty()) {
        (true, true) => Err(ConfigError::Invalid(format!(
            "{who}: give `token` or `token_sha256`"
        ))),
        (false, false) => Err(ConfigError::Invalid(format!(
            "{who}: give `token` or `token_sha256`, not both"
        ))),
        (false, true) if token.chars().count() < crate::auth::MIN_TOKEN_CHARS => {
            Err(ConfigError::Invalid(format!(
                "{who}: token must have at least {} characters",
                crate::auth::MIN_TOKEN_CHARS
            )))
        }
        (false, true) => Ok(crate::auth::Secret::of(token)),
        (true, false) => crate::auth::Secret::from_hex(sha256)
            .map_err(|e| ConfigError::Invalid(format!("{who}: token_sha256 {e}"))),
    }
}

#[derive(Debug, Clone, PartialEq, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ServerSection {
    pub grpc_addr: SocketAddr,
    pub http_addr: SocketAddr,
    pub data_dir: PathBuf,
    pub level_name: String,
    pub fusion_hz: f64,
    pub max_objects_per_list: u32,
    pub max_message_bytes: usize,
    pub max_future_s: f64,
    pub max_past_s: f64,
}

impl Default for ServerSection {
    fn default() -> Self {
        Self {
            grpc_addr: SocketAddr::from(([127, 0, 0, 1], 50051)),
            http_addr: SocketAddr::from(([127, 0, 0, 1], 8080)),
            data_dir: PathBuf::from("./corridor-data"),
            level_name: "ground".into(),
            fusion_hz: 10.0,
            max_objects_per_list: 512,
            max_message_bytes: 4 * 1024 * 1024,
            max_future_s: 0.5,
            max_past_s: 3600.0,
        }
    }
}

#[derive(Debug, Clone, PartialEq, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct StorageSection {
    pub retention_days: f64,
    pub sample_every_cycles: u32,
    pub occupancy_period_s: f64,
    /// The storage writer commits at most once per this interval (group
    /// commit); 0 = as soon as it is free. A `kill -9` loses at most this
    /// much history.
    pub commit_interval_s: f64,
    /// Every this long the writer moves the newest samples (appended per
    /// commit) into longer per-track chunks; 0 = after every commit.
    pub compact_interval_s: f64,
    /// Cap on the database size (SQLite `max_page_count`): when reached,
    /// writes fail as on a full disk (history is lost, the world is not)
    /// until retention frees pages. None: the disk is the limit.
    pub max_size_mb: Option<f64>,
}

impl Default for StorageSection {
    fn default() -> Self {
        Self {
            retention_days: crate::store::RETENTION_DAYS,
            sample_every_cycles: 1,
            occupancy_period_s: 1.0,
            commit_interval_s: crate::store::COMMIT_INTERVAL_S,
            compact_interval_s: crate::store::COMPACT_INTERVAL_S,
            max_size_mb: None,
        }
    }
}

/// A sensor node allowed to connect.
#[derive(Debug, Clone, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NodeEntry {
    pub id: String,
    /// The node's token in plain text ...
    #[serde(default)]
    pub token: String,
    /// ... or its SHA-256 digest, 64 hex digits (give one of the two).
    #[serde(default)]
    pub token_sha256: String,
    #[serde(default)]
    pub pose: Pose2,
    #[serde(default)]
    pub level: Option<String>,
    #[serde(default)]
    pub description: String,
    /// How far from the node its tracks are trusted; the dashboard draws
    /// this circle as the node's coverage.
    #[serde(default = "default_coverage_radius_m")]
    pub coverage_radius_m: f64,
}

impl NodeEntry {
    /// The node's secret (validated configurations only).
    #[must_use]
    pub fn secret(&self) -> crate::auth::Secret {
        secret_of(&self.token, &self.token_sha256)
    }
}

/// The coverage drawn for a node when its entry names none.
pub const DEFAULT_COVERAGE_RADIUS_M: f64 = 15.0;

fn default_coverage_radius_m() -> f64 {
    DEFAULT_COVERAGE_RADIUS_M
}

/// One wall of the floor plan (for display; fusion does not use walls).
#[derive(Debug, Clone, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WallEntry {
    pub from: [f64; 2],
    pub to: [f64; 2],
    #[serde(default)]
    pub level: Option<String>,
}

/// A named floor area whose occupancy is recorded.
#[derive(Debug, Clone, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ZoneEntry {
    pub id: String,
    #[serde(default)]
    pub name: String,
    #[serde(default)]
    pub level: Option<String>,
    pub polygon: Vec<[f64; 2]>,
    #[serde(default)]
    pub capacity: u32,
}

impl ZoneEntry {
    #[must_use]
    pub fn vertices(&self) -> Vec<Vec2> {
        self.polygon.iter().map(|p| Vec2::new(p[0], p[1])).collect()
    }
}

impl ServerConfig {
    /// Reads and validates a TOML file.
    ///
    /// # Errors
    /// When the file cannot be read, parsed or validated; the message names
    /// the file and the offending key.
    pub fn load(path: &std::path::Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        let config = Self::parse(&text).map_err(|e| match e {
            ConfigError::Parse { message, .. } => ConfigError::Parse {
                path: path.to_path_buf(),
                message,
            },
            ConfigError::Invalid(message) => ConfigError::Parse {
                path: path.to_path_buf(),
                message,
            },
            other => other,
        })?;
        Ok(config)
    }

    /// Parses and validates TOML text.
    ///
    /// # Errors
    /// On a syntax error, an unknown key or an invalid value.
    pub fn parse(text: &str) -> Result<Self, ConfigError> {
        let config: Self = toml::from_str(text).map_err(|e| ConfigError::Parse {
            path: PathBuf::from("<config>"),
            message: e.to_string(),
        })?;
        config.validate()?;
        Ok(config)
    }

    /// The level a node or zone is on.
    #[must_use]
    pub fn level_of<'a>(&'a self, level: Option<&'a String>) -> &'a str {
        level.map_or(self.server.level_name.as_str(), String::as_str)
    }

    /// Checks every value.
    ///
    /// # Errors
    /// [`ConfigError::Invalid`] naming every bad value, each with its key and
    /// the reason ([`Self::problems`]), so that one edit fixes them all.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let problems = self.problems();
        if problems.is_empty() {
            Ok(())
        } else {
            Err(ConfigError::Invalid(corridor_perception::problems::listed(
                &problems,
            )))
        }
    }

    /// Every bad value, each with its key and the reason, in file order of
    /// the sections (none: the configuration is valid).
    #[must_use]
    pub fn problems(&self) -> Vec<String> {
        let mut problems = Vec::new();
        let mut bad = |m: String| problems.push(m);
        let s = &self.server;
        if !(s.fusion_hz.is_finite() && s.fusion_hz > 0.0 && s.fusion_hz <= 1000.0) {
            bad(format!(
                "server.fusion_hz must be in (0, 1000], not {}",
                s.fusion_hz
            ));
        }
        if s.max_objects_per_list == 0 {
            bad("server.max_objects_per_list must be >= 1".into());
        }
        if s.max_message_bytes < 1024 {
            bad("server.max_message_bytes must be >= 1024".into());
        }
        for (k, v) in [
            ("max_future_s", s.max_future_s),
            ("max_past_s", s.max_past_s),
        ] {
            if !(v.is_finite() && v > 0.0) {
                bad(format!("server.{k} must be a finite number > 0, not {v}"));
            }
        }
        if s.level_name.is_empty() {
            bad("server.level_name must not be empty".into());
        }
        for m in self.fusion.problems() {
            bad(m);
        }
        let st = &self.storage;
        if !(st.retention_days > 0.0 && st.retention_days <= 36_500.0) {
            bad(format!(
                "storage.retention_days must be in (0, 36500], not {}",
                st.retention_days
            ));
        }
        if st.sample_every_cycles == 0 {
            bad("storage.sample_every_cycles must be >= 1".into());
        }
        if !(st.occupancy_period_s.is_finite() && st.occupancy_period_s >= 0.01) {
            bad(format!(
                "storage.occupancy_period_s must be >= 0.01, not {}",
                st.occupancy_period_s
            ));
        }
        for (name, v, max_s) in [
            (
                "commit_interval_s",
                st.commit_interval_s,
                crate::store::MAX_COMMIT_INTERVAL_S,
            ),
            (
                "compact_interval_s",
                st.compact_interval_s,
                crate::store::MAX_COMPACT_INTERVAL_S,
            ),
        ] {
            if !(v.is_finite() && (0.0..=max_s).contains(&v)) {
                bad(format!("storage.{name} must be in [0, {max_s}], not {v}"));
            }
        }
        if let Some(mb) = st.max_size_mb
            && !(mb.is_finite() && mb >= 0.05)
        {
            bad(format!("storage.max_size_mb must be >= 0.05, not {mb}"));
        }
        let mut ids = std::collections::HashSet::new();
        let mut tokens = std::collections::HashSet::new();
        for (i, n) in self.nodes.iter().enumerate() {
            check_id(&format!("node[{i}]"), &n.id, &mut ids, &mut bad);
            match check_secret(&format!("node `{}`", n.id), &n.token, &n.token_sha256) {
                Ok(secret) if !tokens.insert(secret.to_hex()) => {
                    bad(format!(
                        "node `{}`: token is shared with another node",
                        n.id
                    ));
                }
                Ok(_) => {}
                Err(e) => bad(e.to_string()),
            }
            let p = n.pose;
            if ![p.x_m, p.y_m, p.yaw_rad].iter().all(|v| v.is_finite()) {
                bad(format!("node `{}`: pose must be finite", n.id));
            }
            if !(n.coverage_radius_m.is_finite() && n.coverage_radius_m > 0.0) {
                bad(format!(
                    "node `{}`: coverage_radius_m must be a finite number > 0, not {}",
                    n.id, n.coverage_radius_m
                ));
            }
        }
        let mut zone_ids = std::collections::HashSet::new();
        for (i, z) in self.zones.iter().enumerate() {
            check_id(&format!("zone[{i}]"), &z.id, &mut zone_ids, &mut bad);
            // (one problem per polygon: two vertices have no area either)
            if z.polygon.len() < 3 {
                bad(format!(
                    "zone `{}`: polygon needs at least 3 vertices",
                    z.id
                ));
            } else if !z.polygon.iter().flatten().all(|v| v.is_finite()) {
                bad(format!("zone `{}`: polygon vertices must be finite", z.id));
            } else if crate::occupancy::polygon_area_m2(&z.vertices()).abs() < 1e-6 {
                bad(format!("zone `{}`: polygon has no area", z.id));
            }
        }
        let mut client_ids = std::collections::HashSet::new();
        for (i, c) in self.clients.iter().enumerate() {
            check_id(&format!("client[{i}]"), &c.id, &mut client_ids, &mut bad);
            match check_secret(&format!("client `{}`", c.id), &c.token, &c.token_sha256) {
                Ok(secret) if !tokens.insert(secret.to_hex()) => {
                    bad(format!(
                        "client `{}`: token is shared with a node or another client",
                        c.id
                    ));
                }
                Ok(_) => {}
                Err(e) => bad(e.to_string()),
            }
        }
        for (i, w) in self.walls.iter().enumerate() {
            if !w.from.iter().chain(&w.to).all(|v| v.is_finite()) {
                bad(format!("wall[{i}]: end points must be finite"));
            }
        }
        if s.http_addr == s.grpc_addr && s.http_addr.port() != 0 {
            bad(format!(
                "server.http_addr and server.grpc_addr are both {}",
                s.http_addr
            ));
        }
        problems
    }

    /// What is valid but probably not meant: no node can connect, anyone may
    /// read, tokens would cross the network in plain text. Logged at start,
    /// printed by `corridor server --check`.
    #[must_use]
    pub fn warnings(&self) -> Vec<String> {
        let mut out = Vec::new();
        if self.nodes.is_empty() {
            out.push("no [[node]] in the configuration: no sensor node can connect".to_owned());
        }
        if self.clients.is_empty() {
            out.push(
                "no [[client]] configured: world state, history and occupancy are readable by \
                 anyone who reaches the server"
                    .to_owned(),
            );
        }
        if self.tls.is_none() {
            for (key, addr) in [
                ("grpc_addr", self.server.grpc_addr),
                ("http_addr", self.server.http_addr),
            ] {
                if !addr.ip().is_loopback() {
                    out.push(format!(
                        "server.{key} {addr} is reachable beyond this machine without [tls]: \
                         tokens and the world state cross the network in plain text (SECURITY.md)"
                    ));
                }
            }
        }
        out
    }

    /// The SQLite file.
    #[must_use]
    pub fn database_path(&self) -> PathBuf {
        self.server.data_dir.join("corridor.db")
    }
}

fn id_char(c: char) -> bool {
    c.is_ascii_alphanumeric() || matches!(c, '.' | '_' | '-')
}

/// The problems of the id of `entry` (`node[0]`, …): its characters, and
/// whether `seen` holds it already (it is added).
fn check_id<'a>(
    entry: &str,
    id: &'a str,
    seen: &mut std::collections::HashSet<&'a str>,
    bad: &mut impl FnMut(String),
) {
    if id.is_empty() || id.len() > 64 || !id.chars().all(id_char) {
        bad(format!(
            "{entry}.id `{id}` must be 1-64 characters of [A-Za-z0-9._-]"
        ));
    }
    if !seen.insert(id) {
        bad(format!("{entry}.id `{id}` appears twice"));
    }
}

#[cfg(test)]
#[allow(clippy::float_cmp)] // values that round-trip exactly
mod tests {
    use super::*;
    use corridor_perception::tracking::ClassModel;

    const EXAMPLE: &str = r#"
[server]
grpc_addr = "127.0.0.1:0"
fusion_hz = 20.0

[fusion]
compensation = "baseline"

[[node]]
id = "node-a"
token = "secret-aaaa"
pose = { x_m = 0.4, y_m = -0.6, yaw_rad = 0.0 }

[[node]]
id = "node-b"
token = "secret-bbbb"
level = "first"

[[zone]]
id = "hall"
polygon = [[0.0, -5.0], [26.0, -5.0], [26.0, 5.0], [0.0, 5.0]]
"#;

    #[test]
    fn the_documented_example_parses_with_defaults_elsewhere() {
        let c = ServerConfig::parse(EXAMPLE).unwrap();
        assert_eq!(c.nodes.len(), 2);
        assert_eq!(c.server.fusion_hz, 20.0);
        assert_eq!(c.server.max_objects_per_list, 512);
        assert_eq!(
            c.fusion.compensation,
            corridor_perception::fusion::Compensation::Baseline
        );
        assert_eq!(c.level_of(c.nodes[1].level.as_ref()), "first");
        assert_eq!(c.level_of(c.nodes[0].level.as_ref()), "ground");
        assert_eq!(c.storage.retention_days, 7.0);
        assert_eq!(c.fusion.person_velocity_memory_s, None, "plain CTRV");
        // The doc comment's example is valid too.
        let doc: String = include_str!("config.rs")
            .lines()
            .skip_while(|l| !l.starts_with("//! ```toml"))
            .skip(1)
            .take_while(|l| !l.starts_with("//! ```"))
            .map(|l| l.trim_start_matches("//!").trim_start().to_owned() + "\n")
            .collect();
        let d = ServerConfig::parse(&doc).unwrap();
        // The example's digest is SHA-256("password").
        assert!(d.clients[0].secret().matches("password"));
        assert!(d.nodes[0].secret().matches("secret-a"));
    }

    #[test]
    fn every_mistake_is_named_at_once() {
        // one edit fixes them all: a section's mistake does not hide the
        // next section's, nor one node's another's
        let text = r#"
[server]
fusion_hz = 0.0

[fusion]
gate_m = -1.0
min_separation_m = -0.3

[[node]]
id = "a"
token = "short"

[[node]]
id = "b"
token = "long-enough"
coverage_radius_m = 0.0

[[zone]]
id = "z"
polygon = [[0.0, 0.0], [1.0, 1.0]]
"#;
        let config: ServerConfig = toml::from_str(text).unwrap();
        let problems = config.problems();
        let expected = [
            "server.fusion_hz",
            "fusion.gate_m",
            "fusion.min_separation_m",
            "node `a`: token must have at least 8 characters",
            "node `b`: coverage_radius_m",
            "zone `z`: polygon needs at least 3 vertices",
        ];
        assert_eq!(problems.len(), expected.len(), "{problems:#?}");
        for (p, e) in problems.iter().zip(expected) {
            assert!(p.starts_with(e), "{p} should name {e}");
        }
        let message = ServerConfig::parse(text).unwrap_err().to_string();
        assert!(
            message.starts_with("6 problems:\n  - server.fusion_hz"),
            "{message}"
        );
        assert_eq!(message.lines().count(), 7, "{message}");
        // a single mistake reads as before, on one line
        let one = ServerConfig::parse("[server]\nfusion_hz = 0.0")
            .unwrap_err()
            .to_string();
        assert_eq!(one, "server.fusion_hz must be in (0, 1000], not 0");
        // the documented example has none
        assert!(ServerConfig::parse(EXAMPLE).unwrap().problems().is_empty());
        // a file's problems name the file
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("corridor.toml");
        std::fs::write(&path, text).unwrap();
        let message = ServerConfig::load(&path).unwrap_err().to_string();
        assert!(
            message.starts_with(&format!(
                "{}: 6 problems:\n  - server.fusion_hz",
                path.display()
            )),
            "{message}"
        );
    }

    #[test]
    fn what_is_valid_but_probably_not_meant_is_warned_of() {
        let c = ServerConfig::parse(EXAMPLE).unwrap();
        let w = c.warnings();
        assert_eq!(w.len(), 1, "{w:?}");
        assert!(w[0].starts_with("no [[client]]"), "{w:?}");
        let open = ServerConfig::parse("[server]\ngrpc_addr = \"0.0.0.0:50051\"").unwrap();
        let w = open.warnings();
        assert_eq!(w.len(), 3, "{w:?}");
        assert!(w[0].starts_with("no [[node]]") && w[1].starts_with("no [[client]]"));
        assert!(
            w[2].starts_with("server.grpc_addr 0.0.0.0:50051 is reachable beyond this machine"),
            "{w:?}"
        );
    }

    #[test]
    fn a_class_table_sets_only_the_keys_it_gives() {
        let c = ServerConfig::parse("[fusion.person]\ngate_m = 0.8\n").unwrap();
        assert_eq!(
            (c.fusion.person, c.fusion.bed),
            (
                ClassModel {
                    gate_m: 0.8,
                    ..ClassModel::person()
                },
                ClassModel::bed()
            )
        );
        let e = ServerConfig::parse("[fusion.bed]\ngate = 0.8\n").unwrap_err();
        assert!(e.to_string().contains("unknown field `gate`"), "{e}");
    }

    #[test]
    fn mistakes_are_named() {
        let e = |text: &str| ServerConfig::parse(text).unwrap_err().to_string();
        assert!(e("[server]\nfusion_hz = 0.0").contains("server.fusion_hz"));
        assert!(e("[server]\ngrpc = 1").contains("unknown field `grpc`"));
        assert!(e("[storage]\nmax_size_mb = 0.0").contains("storage.max_size_mb must be >= 0.05"));
        assert!(
            e("[storage]\ncommit_interval_s = -1.0")
                .contains("storage.commit_interval_s must be in [0, 60], not -1")
        );
        assert!(
            e("[storage]\ncompact_interval_s = 7200.0")
                .contains("storage.compact_interval_s must be in [0, 3600], not 7200")
        );
        assert!(e("[[node]]\nid = \"a\"\ntoken = \"short\"").contains("at least 8"));
        assert!(e("[[node]]\nid = \"a\"").contains("give `token` or `token_sha256`"));
        assert!(e("[[node]]\nid = \"a\"\ntoken_sha256 = \"abc\"").contains("64 hex digits"));
        assert!(
            e("[[client]]\nid = \"bed\"\nrole = \"robot\"\ntoken = \"long-enough\"\ntoken_sha256 = \"x\"")
                .contains("not both")
        );
        assert!(
            e("[[client]]\nid = \"bed\"\nrole = \"admin\"\ntoken = \"long-enough\"")
                .contains("unknown variant `admin`")
        );
        assert!(
            e("[[node]]\nid = \"a\"\ntoken = \"long-enough\"\n[[client]]\nid = \"c\"\nrole = \"robot\"\ntoken = \"long-enough\"")
                .contains("shared with a node")
        );
        assert!(e("[[node]]\nid = \"a b\"\ntoken = \"long-enough\"").contains("node[0].id"));
        assert!(
            e("[[node]]\nid = \"a\"\ntoken = \"long-enough\"\n[[node]]\nid = \"a\"\ntoken = \"other-long\"")
                .contains("appears twice")
        );
        assert!(
            e("[[zone]]\nid = \"z\"\npolygon = [[0.0, 0.0], [1.0, 1.0]]").contains("3 vertices")
        );
        assert!(
            e("[[zone]]\nid = \"z\"\npolygon = [[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]]")
                .contains("no area")
        );
        assert!(e("[fusion]\ngate_m = -1.0").contains("fusion.gate_m"));
        assert!(e("[fusion]\nmin_separation_m = -0.3").contains("fusion.min_separation_m"));
        assert!(
            e("[fusion]\nperson_velocity_memory_s = 0.0")
                .contains("fusion.person_velocity_memory_s")
        );
        assert!(
            e("[[wall]]\nfrom = [0.0, nan]\nto = [1.0, 1.0]").contains("wall[0]"),
            "{}",
            e("[[wall]]\nfrom = [0.0, nan]\nto = [1.0, 1.0]")
        );
        assert!(
            e("[server]\ngrpc_addr = \"127.0.0.1:9000\"\nhttp_addr = \"127.0.0.1:9000\"")
                .contains("both")
        );
        assert!(
            e("[[node]]\nid = \"a\"\ntoken = \"long-enough\"\ncoverage_radius_m = 0.0")
                .contains("coverage_radius_m")
        );
    }
}
