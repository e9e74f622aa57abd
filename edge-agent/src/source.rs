//! Where a node's frames come from: the live simulator, rendered at the
//! trigger instants (agents with the same scenario, seed and epoch see the
//! same world), or a recording replayed ([`ReplaySource`]).

use std::path::Path;

use corridor_sim::render::{NodeFrame, RenderOptions, Renderer};
use corridor_sim::scenario::{ScenarioSpec, Scene};
use corridor_sim::site::{NodeConfig, Site};

use crate::config::SimSource as SimSourceConfig;

/// Why a source could not start.
#[derive(Debug, thiserror::Error)]
pub enum SourceError {
    #[error("cannot read site {path}: {message}")]
    Site { path: String, message: String },
    #[error("scenario: {0}")]
    Scenario(String),
    #[error("the site has no node `{0}` (set source.site_node to one of the site's nodes: {1})")]
    UnknownNode(String, String),
    #[error("recording {path}: {message}")]
    Recording { path: String, message: String },
}

/// 00:00 UTC of the day of `now_unix_ns`: the default scene epoch, so that
/// agents started at different moments of a day share one scene clock.
#[must_use]
pub fn day_start_unix_ns(now_unix_ns: i64) -> i64 {
    const DAY_NS: i64 = 86_400 * 1_000_000_000;
    now_unix_ns.div_euclid(DAY_NS) * DAY_NS
}

/// The live simulated scene as one node senses it.
#[derive(Debug)]
pub struct SimSource {
    renderer: Renderer,
    node: usize,
}

impl SimSource {
    /// Builds the scene; `now_unix_ns` picks the default epoch.
    ///
    /// # Errors
    /// Unreadable site, unknown scenario or site node.
    pub fn new(
        config: &SimSourceConfig,
        node_id: &str,
        rate_hz: f64,
        now_unix_ns: i64,
    ) -> Result<Self, SourceError> {
        let site = match &config.site {
            None => Site::hospital_hall(),
            Some(path) => load_site(path)?,
        };
        let wanted = config.site_node.as_deref().unwrap_or(node_id);
        let Some(node) = site.nodes.iter().position(|n| n.id == wanted) else {
            let ids: Vec<&str> = site.nodes.iter().map(|n| n.id.as_str()).collect();
            return Err(SourceError::UnknownNode(wanted.to_owned(), ids.join(", ")));
        };
        let spec = ScenarioSpec::named(&config.scenario, config.seed)
            .map_err(|e| SourceError::Scenario(e.to_string()))?;
        let scene = Scene::build(site, spec).map_err(|e| SourceError::Scenario(e.to_string()))?;
        let options = RenderOptions {
            rate_hz,
            start_unix_ns: config
                .epoch_unix_ns
                .unwrap_or_else(|| day_start_unix_ns(now_unix_ns)),
            ..RenderOptions::default()
        };
        Ok(Self {
            renderer: Renderer::new(scene, options),
            node,
        })
    }

    /// The capture of trigger `k` at `instant_unix_ns`.
    #[must_use]
    pub fn capture(&self, k: u64, instant_unix_ns: i64) -> NodeFrame {
        self.renderer.node_frame_at(self.node, k, instant_unix_ns)
    }

    #[must_use]
    pub fn renderer(&self) -> &Renderer {
        &self.renderer
    }

    /// Flat-shaded images of what each of this node's cameras sees at its
    /// capture instant in `frame` (for image detectors).
    #[must_use]
    pub fn camera_images(&self, frame: &NodeFrame) -> Vec<crate::detector::Image> {
        let site = &self.renderer.scene.site;
        self.renderer
            .cameras(self.node)
            .iter()
            .zip(&frame.cameras)
            .map(|(camera, shot)| {
                let t_s = (shot.capture_unix_ns - self.epoch_unix_ns()) as f64 * 1e-9;
                let states = self.renderer.scene.states_at(t_s);
                let (width, height, rgb) =
                    corridor_sim::detector::render_image(camera, site, &states);
                crate::detector::Image { width, height, rgb }
            })
            .collect()
    }

    /// This node's entry of the site (pose, sensors).
    #[must_use]
    pub fn site_node(&self) -> &NodeConfig {
        &self.renderer.scene.site.nodes[self.node]
    }

    #[must_use]
    pub fn node_index(&self) -> usize {
        self.node
    }

    /// Scene time 0.
    #[must_use]
    pub fn epoch_unix_ns(&self) -> i64 {
        self.renderer.options.start_unix_ns
    }
}

/// Recorded frames, decoded on a reader thread a few frames ahead.
#[derive(Debug)]
pub struct FrameStream(std::sync::mpsc::Receiver<NodeFrame>);

impl FrameStream {
    /// Runs `pass` on a reader thread named `name`, a few frames ahead of
    /// the consumer: a pass hands each frame to its callback, which answers
    /// false once nobody listens. With `looped` the passes repeat while the
    /// consumer listens; a pass's error ends the stream (logged).
    ///
    /// # Errors
    /// When the thread cannot start.
    pub fn spawn(
        name: String,
        looped: bool,
        mut pass: impl FnMut(&mut dyn FnMut(NodeFrame) -> bool) -> Result<(), String> + Send + 'static,
    ) -> std::io::Result<Self> {
        let (tx, rx) = std::sync::mpsc::sync_channel(4);
        std::thread::Builder::new()
            .name(name.clone())
            .spawn(move || {
                loop {
                    let mut open = true;
                    let r = pass(&mut |f| {
                        open = tx.send(f).is_ok();
                        open
                    });
                    if let Err(e) = r {
                        return tracing::error!(thread = %name, "replay stopped: {e}");
                    }
                    if !(open && looped) {
                        return;
                    }
                }
            })?;
        Ok(Self(rx))
    }

    /// The next recorded frame (recording stamps); `None` at the end.
    #[must_use]
    pub fn next_frame(&self) -> Option<NodeFrame> {
        self.0.recv().ok()
    }
}

/// A recording's frames for one node, decoded on a reader thread a few
/// frames ahead.
#[derive(Debug)]
pub struct ReplaySource {
    site: Site,
    node: usize,
    seed: u64,
    pub frames: FrameStream,
    /// First and last capture instant of the recording (recording clock).
    pub span_unix_ns: (i64, i64),
    /// The recording's frame rate (its metadata).
    pub rate_hz: f64,
}

impl ReplaySource {
    /// Opens the recording and starts decoding.
    ///
    /// # Errors
    /// Unreadable or foreign file, no such node in it or in the site.
    pub fn open(config: &crate::config::McapSource, node_id: &str) -> Result<Self, SourceError> {
        let display = config.path.display().to_string();
        let err = |message: String| SourceError::Recording {
            path: display.clone(),
            message,
        };
        let bytes = std::fs::read(&config.path).map_err(|e| err(e.to_string()))?;
        let info = corridor_sim::record::info(&bytes).map_err(|e| err(e.to_string()))?;
        let meta = info
            .metadata
            .get(corridor_sim::record::SCENARIO_METADATA)
            .cloned()
            .unwrap_or_default();
        let rate_hz: f64 = meta
            .get("rate_hz")
            .and_then(|r| r.parse().ok())
            .ok_or_else(|| err("no rate_hz in its corridor.scenario metadata".into()))?;
        let seed: u64 = meta.get("seed").and_then(|r| r.parse().ok()).unwrap_or(1);
        let wanted = config
            .site_node
            .clone()
            .unwrap_or_else(|| node_id.to_owned());
        let lidar = corridor_sim::record::lidar_topic(&wanted);
        let Some(channel) = info.channels.iter().find(|c| c.topic == lidar) else {
            return Err(err(format!(
                "no node `{wanted}` (its nodes: {})",
                meta.get("nodes").cloned().unwrap_or_default()
            )));
        };
        let span_unix_ns = (
            channel.first_log_unix_ns as i64,
            channel.last_log_unix_ns as i64,
        );
        let site = match &config.site {
            None => Site::hospital_hall(),
            Some(path) => load_site(path)?,
        };
        let Some(node) = site.nodes.iter().position(|n| n.id == wanted) else {
            let ids: Vec<&str> = site.nodes.iter().map(|n| n.id.as_str()).collect();
            return Err(SourceError::UnknownNode(wanted, ids.join(", ")));
        };
        let looped = config.looped && !config.as_fast_as_possible;
        let frames = FrameStream::spawn(format!("replay-{wanted}"), looped, move |send| {
            corridor_sim::record::node_frames(&bytes, &wanted, send).map_err(|e| e.to_string())
        })
        .map_err(|e| err(e.to_string()))?;
        Ok(Self {
            site,
            node,
            seed,
            frames,
            span_unix_ns,
            rate_hz,
        })
    }

    #[must_use]
    pub fn site(&self) -> &Site {
        &self.site
    }

    #[must_use]
    pub fn node_index(&self) -> usize {
        self.node
    }

    /// The recording's seed (the learned ROI's scans use it).
    #[must_use]
    pub fn seed(&self) -> u64 {
        self.seed
    }
}

/// Moves a frame to `capture_unix_ns`, camera lags kept.
pub fn restamp(frame: &mut NodeFrame, capture_unix_ns: i64) {
    let shift = capture_unix_ns - frame.capture_unix_ns;
    frame.capture_unix_ns = capture_unix_ns;
    for c in &mut frame.cameras {
        c.capture_unix_ns += shift;
    }
}

fn load_site(path: &Path) -> Result<Site, SourceError> {
    Site::from_file(path).map_err(|e| SourceError::Site {
        path: path.display().to_string(),
        message: match e {
            corridor_sim::site::SiteError::Read { message, .. } => message,
            e => e.to_string(),
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn two_agents_see_the_same_world_at_the_same_instant() {
        let config = SimSourceConfig::default();
        let now = 1_765_000_000_123_456_789;
        let a = SimSource::new(&config, "node-a", 10.0, now).unwrap();
        // node-b starts 40 minutes later, same day
        let b = SimSource::new(&config, "node-b", 10.0, now + 2_400_000_000_000).unwrap();
        assert_eq!(a.epoch_unix_ns(), b.epoch_unix_ns());
        let (k, at) = (17_650_000_012, 1_765_000_001_200_000_000);
        let t = (at - a.epoch_unix_ns()) as f64 * 1e-9;
        assert_eq!(
            a.renderer().scene.states_at(t),
            b.renderer().scene.states_at(t)
        );
        let (fa, fb) = (a.capture(k, at), b.capture(k, at));
        assert_eq!(fa.capture_unix_ns, at);
        assert_eq!(fb.capture_unix_ns, at);
        assert_eq!(
            (fa.node_id.as_str(), fb.node_id.as_str()),
            ("node-a", "node-b")
        );
        assert!(!fa.points.is_empty() && !fb.points.is_empty());
        // the same node renders the same frame again
        assert_eq!(a.capture(k, at).points, fa.points);
    }

    #[test]
    fn unknown_site_node_lists_the_known_ones() {
        let e = SimSource::new(&SimSourceConfig::default(), "node-z", 10.0, 0).unwrap_err();
        assert!(e.to_string().contains("node-a"), "{e}");
    }
}
