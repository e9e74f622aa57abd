//! Live LiDAR packets: a simulated VLP-16 revolution encoded as Velodyne data
//! packets in a pcap capture, decoded by corridor and by the Python
//! `velodyne-decoder` package (a peer implementation) — the points must agree.

mod common;

use std::f64::consts::TAU;

use corridor_sensor_io::lidar::pcap::{self, Datagram};
use corridor_sensor_io::lidar::velodyne::{self, Firing, ReturnMode};
use corridor_sensor_io::lidar::{PacketDecoder as _, Return, ReturnKind, ScanAssembler};
use corridor_sim::render::{RenderOptions, Renderer};
use corridor_sim::scenario::{ScenarioSpec, Scene};

/// One revolution of node-a, re-mounted with a VLP-16.
fn firings() -> Vec<Firing> {
    let mut site = corridor_sim::site::Site::hospital_hall();
    site.nodes[0].lidar = "vlp16".into();
    let scene = Scene::build(site, ScenarioSpec::named("four-people", 1).unwrap()).unwrap();
    let renderer = Renderer::new(scene, RenderOptions::default());
    let frame = renderer.node_frame(0, 5);
    assert!(frame.points.len() > 5000, "{}", frame.points.len());
    frame
        .points
        .iter()
        .enumerate()
        .map(|(i, p)| {
            // Velodyne azimuth is clockwise; a column every 0.2°.
            let alpha = (TAU - f64::from(p.azimuth_rad)).rem_euclid(TAU);
            Firing {
                ring: p.ring,
                column: (alpha / TAU * 1800.0).round() as usize % 1800,
                range_m: f64::from(p.range_m),
                intensity: p.intensity.clamp(0.0, 255.0) as u8,
                // Every 7th firing also has a farther echo (dual mode).
                last_range_m: (i % 7 == 0).then(|| f64::from(p.range_m) + 0.8),
            }
        })
        .collect()
}

/// Two revolutions as datagrams received 0.3 ms after each packet's time.
fn capture(firings: &[Firing], mode: ReturnMode) -> (Vec<Datagram>, i64) {
    // An hour (2025-12-06 06:00 UTC), then 17 min 0.25 s into it: the packet clock is µs past the hour.
    let hour_ns = 1_765_000_800_000_000_000_i64;
    assert_eq!(hour_ns % 3_600_000_000_000, 0);
    let start_us = 17 * 60 * 1_000_000 + 250_000;
    let mut out = Vec::new();
    for rev in 0..2_u32 {
        let t0 = start_us + rev * 100_000;
        for p in velodyne::encode_revolution(firings, 1800, t0, mode) {
            let ts = u32::from_le_bytes([p[1200], p[1201], p[1202], p[1203]]);
            out.push(Datagram {
                time_unix_ns: hour_ns + i64::from(ts) * 1000 + 300_000,
                dst_port: 2368,
                payload: p.to_vec(),
            });
        }
    }
    (out, hour_ns)
}

fn decode_all(datagrams: &[Datagram]) -> Vec<Return> {
    let mut dec = velodyne::Vlp16;
    let mut out = Vec::new();
    for d in datagrams {
        dec.decode(&d.payload, d.time_unix_ns, &mut out).unwrap();
    }
    out
}

fn crosscheck(python: &std::path::Path, mode: ReturnMode) {
    let firings = firings();
    let (datagrams, _) = capture(&firings, mode);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("vlp16.pcap");
    pcap::write_udp(std::fs::File::create(&path).unwrap(), &datagrams).unwrap();
    // corridor reads its own capture back
    let read = pcap::read_udp(std::fs::File::open(&path).unwrap()).unwrap();
    assert_eq!(read, datagrams);
    let mut ours = decode_all(&read);
    let theirs = common::crosscheck(python, "velodyne_decode.py", &[path.as_os_str()]);
    let mut theirs: Vec<Vec<f64>> = theirs["points"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| {
            r.as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_f64().unwrap())
                .collect()
        })
        .collect();
    assert_eq!(ours.len(), theirs.len(), "{mode:?}: point counts");
    // velodyne-decoder places the packet clock in the host's hour too: µs since the epoch.
    let us_since_epoch = |r: &Return| r.time_unix_ns as f64 * 1e-3;
    ours.sort_by(|a, b| {
        us_since_epoch(a)
            .total_cmp(&us_since_epoch(b))
            .then(a.ring.cmp(&b.ring))
            .then(a.range_m.total_cmp(&b.range_m))
    });
    theirs.sort_by(|a, b| {
        a[4].total_cmp(&b[4])
            .then(a[5].total_cmp(&b[5]))
            .then(a[0].hypot(a[1]).total_cmp(&b[0].hypot(b[1])))
    });
    let mut worst = [0.0_f64; 2];
    for (o, t) in ours.iter().zip(&theirs) {
        let d_xyz = (f64::from(o.x_m) - t[0])
            .hypot(f64::from(o.y_m) - t[1])
            .hypot(f64::from(o.z_m) - t[2]);
        let d_t = (us_since_epoch(o) - t[4]).abs();
        worst = [worst[0].max(d_xyz), worst[1].max(d_t)];
        assert!(d_xyz < 1e-4, "{mode:?}: {o:?} vs {t:?} ({d_xyz} m)");
        assert!(
            d_t < 1.0,
            "{mode:?}: time {} vs {} µs",
            us_since_epoch(o),
            t[4]
        );
        assert_eq!(i64::from(o.ring), t[5] as i64, "{mode:?}");
        assert!((f64::from(o.intensity) - t[3]).abs() < 1e-6, "{mode:?}");
        let kind = match o.kind {
            ReturnKind::Strongest => 1,
            ReturnKind::Last => 2,
            ReturnKind::Both => 3,
        };
        assert_eq!(kind, t[6] as i64, "{mode:?}: return type of {o:?}");
    }
    eprintln!(
        "{mode:?}: {} points, worst |Δxyz| {:.2e} m, |Δt| {:.2e} µs",
        ours.len(),
        worst[0],
        worst[1]
    );
}

#[test]
fn velodyne_packets_decode_as_velodyne_decoder_decodes_them() {
    let Some(python) = common::python() else {
        return;
    };
    crosscheck(&python, ReturnMode::Strongest);
    crosscheck(&python, ReturnMode::Dual);
}

#[test]
fn packets_assemble_into_the_simulated_scans() {
    let firings = firings();
    let (datagrams, _) = capture(&firings, ReturnMode::Strongest);
    let mut asm = ScanAssembler::new(corridor_sensor_io::lidar::decoder_for("vlp16").unwrap());
    let mut scans = Vec::new();
    for d in &datagrams {
        scans.extend(asm.push(&d.payload, d.time_unix_ns).unwrap());
    }
    scans.extend(asm.finish());
    assert_eq!(scans.len(), 2, "two revolutions");
    for s in &scans {
        assert_eq!(s.returns.len(), firings.len());
        // Every simulated return comes back on its ring at its range (2 mm units).
        let mut want: Vec<(u16, i64)> = firings
            .iter()
            .map(|f| (f.ring, (f.range_m / 0.002).round() as i64))
            .collect();
        let mut got: Vec<(u16, i64)> = s
            .returns
            .iter()
            .map(|r| (r.ring, (f64::from(r.range_m) / 0.002).round() as i64))
            .collect();
        want.sort_unstable();
        got.sort_unstable();
        assert_eq!(got, want);
    }
    assert!((scans[1].stamp_unix_ns - scans[0].stamp_unix_ns - 100_000_000).abs() < 200_000);
    let geometry = asm.geometry();
    // The scan in corridor's conventions keeps the packet's rings.
    let pts: Vec<_> = scans[0]
        .returns
        .iter()
        .map(|r| corridor_sensor_io::msgs::CloudPoint {
            x_m: r.x_m,
            y_m: r.y_m,
            z_m: r.z_m,
            intensity: r.intensity,
            ring: Some(r.ring),
            time_offset_s: None,
        })
        .collect();
    let scan = corridor_sensor_io::scan::to_scan(&pts, &geometry).unwrap();
    assert_eq!(
        scan.ring_source,
        corridor_sensor_io::scan::RingSource::Field
    );
}

/// A VLP-16 node of the hall, its revolutions `k0..k0+n` as packets.
struct VelodyneNode {
    renderer: Renderer,
    dir: tempfile::TempDir,
}

impl VelodyneNode {
    fn new() -> Self {
        let mut site = corridor_sim::site::Site::hospital_hall();
        site.nodes[0].lidar = "vlp16".into();
        let scene = Scene::build(site, ScenarioSpec::named("four-people", 1).unwrap()).unwrap();
        let renderer = Renderer::new(scene, RenderOptions::default());
        let dir = tempfile::tempdir().unwrap();
        let site = &renderer.scene.site;
        let rig = corridor_sim::lidar::LidarRig::new(site, &site.nodes[0]);
        let roi = corridor_sim::eval::learn_roi(site, &rig, 10, 1).unwrap();
        std::fs::write(dir.path().join("roi.pgm"), roi.grid.to_pgm()).unwrap();
        std::fs::write(dir.path().join("roi.yaml"), roi.grid.to_yaml("roi.pgm")).unwrap();
        Self { renderer, dir }
    }

    fn revolution(&self, k: u64, start_us_past_hour: u32) -> Vec<[u8; velodyne::PACKET_BYTES]> {
        let frame = self.renderer.node_frame(0, k);
        let firings: Vec<Firing> = frame
            .points
            .iter()
            .map(|p| Firing {
                ring: p.ring,
                column: ((TAU - f64::from(p.azimuth_rad)).rem_euclid(TAU) / TAU * 1800.0).round()
                    as usize
                    % 1800,
                range_m: f64::from(p.range_m),
                intensity: p.intensity.clamp(0.0, 255.0) as u8,
                last_range_m: None,
            })
            .collect();
        velodyne::encode_revolution(&firings, 1800, start_us_past_hour, ReturnMode::Strongest)
    }

    /// `[source]` for this node: its pose from the site, `extra` lines added.
    fn node_toml(&self, server: &str, extra: &str) -> std::path::PathBuf {
        let n = &self.renderer.scene.site.nodes[0];
        let token = common::NODE_A_TOKEN;
        let text = format!(
            "[node]\nid = \"node-a\"\ntoken = \"{token}\"\nserver = \"{server}\"\n[source]\nkind = \"lidar\"\nmodel = \"vlp16\"\n{extra}\n[source.pose]\nx_m = {}\ny_m = {}\nz_m = {}\npitch_rad = {}\nyaw_rad = {}\n[perception]\nroi_map = \"{}\"\n",
            n.x_m,
            n.y_m,
            n.mount_height_m,
            n.pitch_rad,
            n.yaw_rad,
            self.dir.path().join("roi.yaml").display()
        );
        let path = self.dir.path().join("node.toml");
        std::fs::write(&path, text).unwrap();
        path
    }
}

/// `corridor edge` with `[source] kind = "lidar"` and a pcap: every
/// revolution of the capture becomes a list at the server.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn corridor_edge_replays_a_velodyne_capture() {
    const N: u64 = 20;
    let node = VelodyneNode::new();
    let mut datagrams = Vec::new();
    let hour_ns = 1_765_000_800_000_000_000_i64;
    for k in 0..N {
        let start_us = 600_000_000 + (k as u32) * 100_000;
        for p in node.revolution(k, start_us) {
            let ts = u32::from_le_bytes([p[1200], p[1201], p[1202], p[1203]]);
            datagrams.push(Datagram {
                time_unix_ns: hour_ns + i64::from(ts) * 1000 + 200_000,
                dst_port: 2368,
                payload: p.to_vec(),
            });
        }
    }
    let capture = node.dir.path().join("run.pcap");
    pcap::write_udp(std::fs::File::create(&capture).unwrap(), &datagrams).unwrap();
    let server = common::server_with_node_a(node.dir.path()).await;
    let addr = format!("http://{}", server.grpc_addr);
    // `corridor edge --check` decodes the capture's first revolutions on the
    // data port, and names the port that holds none
    let on_port = |port: u16| {
        let config = node.node_toml(
            &addr,
            &format!("pcap = \"{}\"\nport = {port}", capture.display()),
        );
        let config = corridor_edge_agent::config::EdgeConfig::load(&config).unwrap();
        corridor_edge_agent::check(&config).map_err(|e| e.to_string())
    };
    let checked = on_port(2368).unwrap();
    assert!(
        checked.contains("returns in its first revolution, 10.0 Hz over its first 11"),
        "{checked}"
    );
    let wrong = on_port(2369).unwrap_err();
    assert!(
        wrong.contains("no vlp16 revolution on port 2369")
            && wrong.contains(&format!(
                "UDP datagrams by port: port 2368: {}",
                datagrams.len()
            )),
        "{wrong}"
    );
    let config = node.node_toml(
        &addr,
        &format!(
            "pcap = \"{}\"\nas_fast_as_possible = true",
            capture.display()
        ),
    );
    let out = tokio::task::spawn_blocking(move || {
        common::succeeds(
            common::corridor()
                .args(["edge", "--config"])
                .arg(config)
                .env("RUST_LOG", "warn"),
        )
    })
    .await
    .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains(&format!("{N} frames, {N} lists sent")),
        "{stderr}"
    );
    assert_eq!(common::first_node_counters(&addr).await.lists_accepted, N);
    server.shutdown().await.unwrap();
}

/// A LiDAR sending its packets to the agent's UDP socket in real time: the
/// agent takes the newest revolution at each trigger and tracks the people.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_live_lidar_streams_over_udp_to_the_server() {
    use corridor_edge_agent::config::EdgeConfig;
    use corridor_edge_agent::{AgentStats, run};
    use std::sync::Arc;
    use std::sync::atomic::{AtomicBool, Ordering::Relaxed};
    let node = Arc::new(VelodyneNode::new());
    let server = common::server_with_node_a(node.dir.path()).await;
    let addr = format!("http://{}", server.grpc_addr);
    let port = std::net::UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let config =
        EdgeConfig::load(&node.node_toml(&addr, &format!("udp = \"127.0.0.1:{port}\""))).unwrap();
    // `corridor edge --check` binds the address and lets it go; one in use
    // is named
    let checked = corridor_edge_agent::check(&config).unwrap();
    assert!(
        checked.contains(&format!(
            "vlp16 packets on 127.0.0.1:{port} (bound and released)"
        )),
        "{checked}"
    );
    let held = std::net::UdpSocket::bind(format!("127.0.0.1:{port}")).unwrap();
    let busy = corridor_edge_agent::check(&config).unwrap_err().to_string();
    assert!(busy.contains("cannot listen"), "{busy}");
    drop(held);

    // The "sensor": revolutions at 10 Hz, packets spread over each 100 ms.
    let sending = Arc::new(AtomicBool::new(true));
    let sender = {
        let (node, sending) = (Arc::clone(&node), Arc::clone(&sending));
        std::thread::spawn(move || {
            let socket = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
            let start = std::time::Instant::now();
            let mut k = 0_u64;
            while sending.load(Relaxed) && k < 600 {
                let now_ns = corridor_edge_agent::trigger::node_now_ns();
                let us_past_hour = ((now_ns % 3_600_000_000_000) / 1000) as u32;
                let packets = node.revolution(k % 300, us_past_hour);
                let n = packets.len() as u32;
                for (i, p) in packets.iter().enumerate() {
                    let due = std::time::Duration::from_micros(
                        k * 100_000 + i as u64 * 100_000 / u64::from(n),
                    );
                    if let Some(wait) = due.checked_sub(start.elapsed()) {
                        std::thread::sleep(wait);
                    }
                    let _ = socket.send_to(p, ("127.0.0.1", port));
                }
                k += 1;
            }
        })
    };
    let stats = Arc::new(AgentStats::default());
    let (_stop_tx, stop_rx) = tokio::sync::watch::channel(false);
    tokio::time::timeout(
        std::time::Duration::from_secs(60),
        run(config, Some(15), Arc::clone(&stats), stop_rx),
    )
    .await
    .expect("15 live frames")
    .unwrap();
    sending.store(false, Relaxed);
    sender.join().unwrap();
    assert_eq!(stats.frames.load(Relaxed), 15);
    assert!(
        stats.objects.load(Relaxed) >= 1,
        "people tracked from live packets"
    );
    assert!(common::first_node_counters(&addr).await.lists_accepted >= 15);
    server.shutdown().await.unwrap();
}
