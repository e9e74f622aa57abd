//! A node's frames from a LiDAR's own UDP packets: replayed from a pcap
//! capture (like a recording), or live from a socket (the newest complete
//! revolution at each trigger instant, stamped with its own first firing).
//! No cameras: raw packets carry none, so classes come from cluster shape.

use std::net::UdpSocket;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering::Relaxed};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

use corridor_perception::geometry::{Iso3, LidarGeometry, Vec3};
use corridor_sensor_io::lidar::pcap::PcapReader;
use corridor_sensor_io::lidar::{AssembledScan, ScanAssembler, decoder_for};
use corridor_sim::lidar::LidarPoint;
use corridor_sim::render::NodeFrame;

use crate::config::LidarSource;
use crate::source::{FrameStream, SourceError};

fn to_frame(node_id: &str, scan: &AssembledScan) -> NodeFrame {
    NodeFrame {
        node_id: node_id.to_owned(),
        capture_unix_ns: scan.stamp_unix_ns,
        points: scan
            .returns
            .iter()
            .map(|r| LidarPoint {
                x_m: r.x_m,
                y_m: r.y_m,
                z_m: r.z_m,
                intensity: r.intensity,
                ring: r.ring,
                azimuth_rad: r.azimuth_rad,
                range_m: r.range_m,
                ground_truth_id: 0,
            })
            .collect(),
        cameras: Vec::new(),
    }
}

fn in_map(lidar_to_map: &Iso3, scan: &AssembledScan) -> Vec<Vec3> {
    scan.returns
        .iter()
        .map(|r| {
            lidar_to_map.apply(Vec3::new(
                f64::from(r.x_m),
                f64::from(r.y_m),
                f64::from(r.z_m),
            ))
        })
        .collect()
}

fn assembler(model: &str) -> Result<ScanAssembler, String> {
    decoder_for(model)
        .map(ScanAssembler::new)
        .ok_or_else(|| format!("no packet decoder for `{model}`"))
}

/// `config.pcap`'s datagrams.
fn open_capture(
    config: &LidarSource,
) -> Result<PcapReader<std::io::BufReader<std::fs::File>>, String> {
    let path = config.pcap.as_ref().ok_or("no source.pcap")?;
    let file = std::fs::File::open(path).map_err(|e| format!("{}: {e}", path.display()))?;
    PcapReader::new(std::io::BufReader::new(file)).map_err(|e| e.to_string())
}

/// Every complete revolution of a capture, in order; packets the decoder
/// refuses are skipped and counted. `f` may stop early by returning false.
fn scans_of(config: &LidarSource, mut f: impl FnMut(AssembledScan) -> bool) -> Result<u64, String> {
    let reader = open_capture(config)?;
    let mut asm = assembler(&config.model)?;
    let mut refused = 0;
    for d in reader {
        let d = d.map_err(|e| e.to_string())?;
        if d.dst_port != config.port {
            continue;
        }
        match asm.push(&d.payload, d.time_unix_ns) {
            Ok(scans) => {
                for s in scans {
                    if !f(s) {
                        return Ok(refused);
                    }
                }
            }
            Err(_) => refused += 1,
        }
    }
    if let Some(s) = asm.finish() {
        f(s);
    }
    Ok(refused)
}

/// Revolutions a second over scan stamps (ns, in order); `None` for fewer
/// than two or no time between them.
fn revolution_rate_hz(stamps: &[i64]) -> Option<f64> {
    match (stamps.first(), stamps.last()) {
        (Some(&first), Some(&last)) if last > first => {
            Some((stamps.len() - 1) as f64 / ((last - first) as f64 * 1e-9))
        }
        _ => None,
    }
}

/// The error of a capture that cannot be used.
fn capture_error(config: &LidarSource, message: String) -> SourceError {
    SourceError::Recording {
        path: config
            .pcap
            .as_ref()
            .map_or_else(String::new, |p| p.display().to_string()),
        message,
    }
}

/// Revolutions `probe_pcap` decodes for the rate (10 intervals).
pub const PROBE_REVOLUTIONS: usize = 11;

/// What `corridor edge --check` learns of a capture without replaying it.
#[derive(Debug, Clone, PartialEq)]
pub struct PcapProbe {
    /// Revolutions decoded (at most [`PROBE_REVOLUTIONS`]).
    pub revolutions: usize,
    /// Returns in the first.
    pub first_returns: usize,
    /// Over the revolutions decoded; `None` for one.
    pub rate_hz: Option<f64>,
    /// Packets on the data port the decoder refused on the way.
    pub refused_packets: u64,
}

/// Decodes the first revolutions of `config.pcap` on `config.port`, as a
/// replay would start.
///
/// # Errors
/// Unreadable capture, or no revolution on the port.
pub fn probe_pcap(config: &LidarSource) -> Result<PcapProbe, SourceError> {
    let err = |message: String| capture_error(config, message);
    let mut stamps = Vec::new();
    let mut first_returns = None;
    let refused_packets = scans_of(config, |s| {
        first_returns.get_or_insert(s.returns.len());
        stamps.push(s.stamp_unix_ns);
        stamps.len() < PROBE_REVOLUTIONS
    })
    .map_err(&err)?;
    let Some(first_returns) = first_returns else {
        return Err(err(format!(
            "no {} revolution on port {} ({refused_packets} packets on it refused); {}",
            config.model,
            config.port,
            ports_of(config).map_err(&err)?
        )));
    };
    Ok(PcapProbe {
        revolutions: stamps.len(),
        first_returns,
        rate_hz: revolution_rate_hz(&stamps),
        refused_packets,
    })
}

/// The UDP ports a capture's datagrams go to, with their counts, most
/// first: what to set `port` to when the configured one holds nothing.
fn ports_of(config: &LidarSource) -> Result<String, String> {
    let mut count = std::collections::BTreeMap::<u16, u64>::new();
    for d in open_capture(config)? {
        *count
            .entry(d.map_err(|e| e.to_string())?.dst_port)
            .or_default() += 1;
    }
    let mut ports: Vec<(u16, u64)> = count.into_iter().collect();
    ports.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
    Ok(if ports.is_empty() {
        "the capture holds no UDP datagram".to_owned()
    } else {
        let listed: Vec<String> = ports
            .iter()
            .take(5)
            .map(|(port, n)| format!("port {port}: {n}"))
            .collect();
        format!("UDP datagrams by port: {}", listed.join(", "))
    })
}

/// Binds `config.udp` and lets it go, as `corridor edge --check` asks of a
/// live LiDAR (its model validated with the configuration): the address is
/// valid and free. Waits for no packet. Returns the address bound.
///
/// # Errors
/// No address, or one that cannot be bound (in use, not this host's).
pub fn probe_udp(config: &LidarSource) -> Result<std::net::SocketAddr, SourceError> {
    let addr = config.udp.clone().unwrap_or_default();
    let err = |message: String| SourceError::Recording {
        path: format!("udp://{addr}"),
        message,
    };
    UdpSocket::bind(&addr)
        .and_then(|s| s.local_addr())
        .map_err(|e| err(format!("cannot listen: {e}")))
}

/// A pcap capture replayed.
#[derive(Debug)]
pub struct LidarPcap {
    pub geometry: LidarGeometry,
    pub lidar_to_map: Iso3,
    pub first_scans_map: Vec<Vec<Vec3>>,
    pub frames: FrameStream,
    pub span_unix_ns: (i64, i64),
    pub rate_hz: f64,
    /// Packets on the data port the decoder refused.
    pub refused_packets: u64,
}

impl LidarPcap {
    /// Reads the capture once for the scan stamps and the first
    /// `learn_frames` scans, then decodes it on a thread.
    ///
    /// # Errors
    /// Unreadable capture, or no revolution in it.
    pub fn open(
        config: &LidarSource,
        node_id: &str,
        learn_frames: u64,
    ) -> Result<Self, SourceError> {
        let err = |message: String| capture_error(config, message);
        let lidar_to_map = config.pose.to_iso3();
        let geometry = assembler(&config.model).map_err(&err)?.geometry();
        let mut stamps = Vec::new();
        let mut first_scans_map = Vec::new();
        let refused_packets = scans_of(config, |s| {
            stamps.push(s.stamp_unix_ns);
            if (first_scans_map.len() as u64) < learn_frames {
                first_scans_map.push(in_map(&lidar_to_map, &s));
            }
            true
        })
        .map_err(&err)?;
        let (Some(&first), Some(&last)) = (stamps.first(), stamps.last()) else {
            return Err(err(format!(
                "no {} revolution on port {} ({refused_packets} packets on it refused); {}",
                config.model,
                config.port,
                ports_of(config).map_err(&err)?
            )));
        };
        let rate_hz = revolution_rate_hz(&stamps).unwrap_or(geometry.rate_hz);
        let (cfg, node) = (config.clone(), node_id.to_owned());
        let looped = config.looped && !config.as_fast_as_possible;
        let frames = FrameStream::spawn(format!("pcap-{node}"), looped, move |send| {
            scans_of(&cfg, |s| send(to_frame(&node, &s))).map(|_| ())
        })
        .map_err(|e| err(e.to_string()))?;
        Ok(Self {
            geometry,
            lidar_to_map,
            first_scans_map,
            frames,
            span_unix_ns: (first, last),
            rate_hz,
            refused_packets,
        })
    }
}

/// The newest revolution, replaced as packets arrive.
#[derive(Debug, Default)]
struct Latest {
    slot: Mutex<Option<NodeFrame>>,
    ready: Condvar,
}

/// A LiDAR streaming to a UDP socket.
#[derive(Debug)]
pub struct LiveLidar {
    pub geometry: LidarGeometry,
    pub lidar_to_map: Iso3,
    pub first_scans_map: Vec<Vec<Vec3>>,
    /// The bound address (a `:0` port resolved).
    pub local_addr: std::net::SocketAddr,
    latest: Arc<Latest>,
    stop: Arc<AtomicBool>,
    /// Revolutions replaced before the pipeline took them.
    pub overwritten: Arc<AtomicU64>,
    /// Datagrams the decoder refused.
    pub refused_packets: Arc<AtomicU64>,
}

/// How long to wait for the first revolutions before giving up.
const FIRST_SCANS_TIMEOUT: Duration = Duration::from_secs(10);

impl LiveLidar {
    /// Binds `udp`, starts receiving, and waits for `learn_frames` complete
    /// revolutions (for a learned ROI; at least one).
    ///
    /// # Errors
    /// The address cannot be bound, or no revolution arrives in 10 s.
    pub fn open(
        config: &LidarSource,
        node_id: &str,
        learn_frames: u64,
    ) -> Result<Self, SourceError> {
        let addr = config.udp.clone().unwrap_or_default();
        let err = |message: String| SourceError::Recording {
            path: format!("udp://{addr}"),
            message,
        };
        let socket = UdpSocket::bind(&addr).map_err(|e| err(format!("cannot listen: {e}")))?;
        socket
            .set_read_timeout(Some(Duration::from_millis(200)))
            .map_err(|e| err(e.to_string()))?;
        let local_addr = socket.local_addr().map_err(|e| err(e.to_string()))?;
        let mut asm = assembler(&config.model).map_err(&err)?;
        let geometry = asm.geometry();
        let lidar_to_map = config.pose.to_iso3();
        let latest = Arc::new(Latest::default());
        let stop = Arc::new(AtomicBool::new(false));
        let overwritten = Arc::new(AtomicU64::new(0));
        let refused_packets = Arc::new(AtomicU64::new(0));
        let (first_tx, first_rx) = std::sync::mpsc::channel::<Vec<Vec3>>();
        {
            let (latest, stop, overwritten, refused) = (
                Arc::clone(&latest),
                Arc::clone(&stop),
                Arc::clone(&overwritten),
                Arc::clone(&refused_packets),
            );
            let node = node_id.to_owned();
            std::thread::Builder::new()
                .name(format!("udp-{node}"))
                .spawn(move || {
                    let mut buf = vec![0_u8; 65_536];
                    let mut first_left = learn_frames.max(1);
                    while !stop.load(Relaxed) {
                        let n = match socket.recv(&mut buf) {
                            Ok(n) => n,
                            Err(e)
                                if matches!(
                                    e.kind(),
                                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                                ) =>
                            {
                                continue;
                            }
                            Err(e) => return tracing::error!(node = %node, "LiDAR socket: {e}"),
                        };
                        let scans = match asm.push(&buf[..n], crate::trigger::node_now_ns()) {
                            Ok(s) => s,
                            Err(_) => {
                                refused.fetch_add(1, Relaxed);
                                continue;
                            }
                        };
                        for s in scans {
                            if first_left > 0 {
                                first_left -= 1;
                                let _ = first_tx.send(in_map(&lidar_to_map, &s));
                            }
                            let mut slot = latest
                                .slot
                                .lock()
                                .unwrap_or_else(std::sync::PoisonError::into_inner);
                            if slot.replace(to_frame(&node, &s)).is_some() {
                                overwritten.fetch_add(1, Relaxed);
                            }
                            latest.ready.notify_all();
                        }
                    }
                })
                .map_err(|e| err(e.to_string()))?;
        }
        let until = Instant::now() + FIRST_SCANS_TIMEOUT;
        let mut first_scans_map = Vec::new();
        while (first_scans_map.len() as u64) < learn_frames.max(1) {
            let left = until.saturating_duration_since(Instant::now());
            match first_rx.recv_timeout(left) {
                Ok(s) => first_scans_map.push(s),
                Err(_) => {
                    stop.store(true, Relaxed);
                    return Err(err(format!(
                        "{} of {} revolutions arrived in {} s ({} packets refused): is the LiDAR sending {} packets to {local_addr}?",
                        first_scans_map.len(),
                        learn_frames.max(1),
                        FIRST_SCANS_TIMEOUT.as_secs(),
                        refused_packets.load(Relaxed),
                        config.model
                    )));
                }
            }
        }
        Ok(Self {
            geometry,
            lidar_to_map,
            first_scans_map,
            local_addr,
            latest,
            stop,
            overwritten,
            refused_packets,
        })
    }

    /// The newest revolution not yet taken, waiting up to `timeout`.
    #[must_use]
    pub fn take(&self, timeout: Duration) -> Option<NodeFrame> {
        let slot = self
            .latest
            .slot
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        let (mut slot, _) = self
            .latest
            .ready
            .wait_timeout_while(slot, timeout, |s| s.is_none())
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        slot.take()
    }
}

impl Drop for LiveLidar {
    fn drop(&mut self) {
        self.stop.store(true, Relaxed);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use corridor_sensor_io::lidar::pcap::{Datagram, write_udp};

    #[test]
    fn a_capture_without_revolutions_on_the_port_names_the_ports_it_has() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("other.pcap");
        let datagram = |port: u16| Datagram {
            time_unix_ns: 1_765_000_800_000_000_000,
            dst_port: port,
            payload: vec![0; 32],
        };
        let datagrams = [datagram(2369), datagram(9000), datagram(2369)];
        write_udp(std::fs::File::create(&path).unwrap(), &datagrams).unwrap();
        let config = LidarSource {
            model: "vlp16".into(),
            udp: None,
            pcap: Some(path),
            port: 2368,
            pose: crate::config::SensorPose::default(),
            as_fast_as_possible: true,
            looped: false,
        };
        let expect = "no vlp16 revolution on port 2368 (0 packets on it refused); \
                      UDP datagrams by port: port 2369: 2, port 9000: 1";
        let replay = LidarPcap::open(&config, "node-a", 1)
            .unwrap_err()
            .to_string();
        assert!(replay.contains(expect), "{replay}");
        let probe = probe_pcap(&config).unwrap_err().to_string();
        assert!(probe.contains(expect), "{probe}");
    }
}
