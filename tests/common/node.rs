//! A test node and a test server for the end-to-end tests of the center:
//! the configuration, a node that speaks EdgeIngest by hand (Hello, lists,
//! clock probes), and the world and fleet as a client reads them.

#![allow(dead_code, unreachable_pub)]

use std::time::Duration;

use corridor_proto::v1;
use corridor_proto::v1::edge_ingest_client::EdgeIngestClient;
use corridor_proto::v1::fleet_client::FleetClient;
use corridor_proto::v1::world_state_client::WorldStateClient;
use corridor_proto::v1::{node_message, server_message};
use corridor_server::config::ServerConfig;
use tokio::sync::mpsc;
use tokio_stream::wrappers::ReceiverStream;
use tonic::transport::Channel;

/// The test node's clock runs this far behind the server's.
pub const NODE_CLOCK_BEHIND_NS: i64 = 3_000_000_000;
pub const MS: i64 = 1_000_000;

/// The server's clock (the machine's, unless a test sets it:
/// `corridor_server::set_clock_for_tests`).
pub fn now() -> i64 {
    corridor_server::now_unix_ns()
}

/// The machine's clock, whatever the server's is set to.
pub fn machine_now() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| i64::try_from(d.as_nanos()).unwrap_or(i64::MAX))
}

/// The test node's clock.
pub fn node_now() -> i64 {
    machine_now() - NODE_CLOCK_BEHIND_NS
}

pub fn config(dir: &std::path::Path) -> ServerConfig {
    ServerConfig::parse(&config_text(dir)).unwrap()
}

pub fn config_text(dir: &std::path::Path) -> String {
    format!(
        r#"
[server]
grpc_addr = "127.0.0.1:0"
http_addr = "127.0.0.1:0"
data_dir = "{}"
fusion_hz = 20.0

[storage]
occupancy_period_s = 0.2

[[node]]
id = "node-a"
token = "token-of-node-a"

[[node]]
id = "node-b"
token = "token-of-node-b"

[[zone]]
id = "hall"
polygon = [[0.0, -5.0], [26.0, -5.0], [26.0, 5.0], [0.0, 5.0]]
"#,
        dir.display()
    )
}

/// A server in this process on [`config`], a channel to its gRPC port, and
/// its data's temporary folder (removed when that is dropped: keep it bound).
pub async fn center() -> (corridor_server::RunningServer, Channel, tempfile::TempDir) {
    let dir = tempfile::tempdir().unwrap();
    let server = corridor_server::start(config(dir.path())).await.unwrap();
    let ch = channel(server.grpc_addr).await;
    (server, ch, dir)
}

pub async fn channel(addr: std::net::SocketAddr) -> Channel {
    Channel::from_shared(format!("http://{addr}"))
        .unwrap()
        .connect()
        .await
        .unwrap()
}

pub fn hello(node_id: &str, token: &str) -> v1::NodeMessage {
    v1::NodeMessage {
        msg: Some(node_message::Msg::Hello(v1::Hello {
            node_id: node_id.into(),
            auth_token: token.into(),
            software_version: "test-node".into(),
            protocol_version: corridor_proto::PROTOCOL_VERSION,
            node_send_unix_ns: node_now(),
            ..Default::default()
        })),
    }
}

/// A connected test node.
pub struct Node {
    pub tx: mpsc::Sender<v1::NodeMessage>,
    pub rx: tonic::Streaming<v1::ServerMessage>,
    pub welcome: v1::Welcome,
    /// The last clock probe's id, and the node's clock when its reply came.
    pub probe_id: u64,
    pub reply_node_ns: i64,
}

impl Node {
    pub async fn connect(ch: Channel, node_id: &str, token: &str) -> Result<Self, tonic::Status> {
        let (tx, out) = mpsc::channel(64);
        tx.send(hello(node_id, token)).await.unwrap();
        let mut rx = EdgeIngestClient::new(ch)
            .stream(ReceiverStream::new(out))
            .await?
            .into_inner();
        match rx.message().await? {
            Some(v1::ServerMessage {
                msg: Some(server_message::Msg::Welcome(welcome)),
            }) => Ok(Self {
                tx,
                rx,
                welcome,
                probe_id: 0,
                reply_node_ns: 0,
            }),
            Some(v1::ServerMessage {
                msg: Some(server_message::Msg::Error(e)),
            }) => {
                // The contract: an IngestError, then the status.
                let status = rx.message().await.unwrap_err();
                assert_eq!(status.message(), e.message);
                Err(status)
            }
            other => panic!("unexpected first reply {other:?}"),
        }
    }

    pub async fn send(&self, m: node_message::Msg) {
        self.tx
            .send(v1::NodeMessage { msg: Some(m) })
            .await
            .unwrap();
    }

    /// The next reply that is not an Ack.
    pub async fn next_non_ack(&mut self) -> server_message::Msg {
        loop {
            let m = tokio::time::timeout(Duration::from_secs(5), self.rx.message())
                .await
                .expect("a reply within 5 s")
                .unwrap()
                .unwrap()
                .msg
                .unwrap();
            if !matches!(m, server_message::Msg::Ack(_)) {
                return m;
            }
        }
    }

    /// The next Ack that satisfies `done` (within 10 s; other replies are skipped).
    pub async fn ack_where(&mut self, done: impl Fn(&v1::Ack) -> bool) -> v1::Ack {
        tokio::time::timeout(Duration::from_secs(10), async {
            loop {
                if let server_message::Msg::Ack(a) =
                    self.rx.message().await.unwrap().unwrap().msg.unwrap()
                    && done(&a)
                {
                    break a;
                }
            }
        })
        .await
        .expect("an ack within 10 s")
    }

    /// NTP-style probes until the server has a few samples.
    pub async fn sync_clock(&mut self, probes: u64) {
        self.probe(probes, node_now, Duration::ZERO).await;
    }

    /// `probes` more NTP-style probes, the node's clock read by `node_clock`
    /// (each completes the one before it, as the agent's do), each sent
    /// `uplink_delay` after it is stamped (a queue on the way).
    pub async fn probe(
        &mut self,
        probes: u64,
        node_clock: impl Fn() -> i64,
        uplink_delay: Duration,
    ) {
        for _ in 0..probes {
            self.probe_id += 1;
            let node_send_unix_ns = node_clock();
            tokio::time::sleep(uplink_delay).await;
            self.send(node_message::Msg::ClockProbe(v1::ClockProbe {
                probe_id: self.probe_id,
                node_send_unix_ns,
                previous_node_receive_unix_ns: self.reply_node_ns,
            }))
            .await;
            let server_message::Msg::ClockSyncReply(r) = self.next_non_ack().await else {
                panic!("expected a clock reply");
            };
            self.reply_node_ns = node_clock();
            assert_eq!(r.probe_id, self.probe_id);
        }
    }
}

pub fn walker(x_m: f64, capture_node_ns: i64, sequence: u64) -> v1::ObjectList {
    v1::ObjectList {
        sequence,
        node_capture_unix_ns: capture_node_ns,
        node_send_unix_ns: node_now(),
        frame_id: "map".into(),
        objects: vec![v1::TrackedObject {
            id: 17,
            object_class: v1::ObjectClass::Person as i32,
            class_probability: 0.9,
            existence_probability: 0.95,
            state: Some(v1::ObjectState {
                x_m,
                y_m: 1.0,
                yaw_rad: 0.0,
                speed_mps: 1.0,
                yaw_rate_radps: 0.0,
            }),
            covariance: Some(v1::Covariance {
                row_major: (0..25)
                    .map(|k| match k {
                        0 | 6 => 0.0025,
                        12 => 0.01,
                        18 => 0.0025,
                        24 => 0.01,
                        _ => 0.0,
                    })
                    .collect(),
            }),
            stamp_unix_ns: capture_node_ns,
            ..Default::default()
        }],
        ..Default::default()
    }
}

/// `o` as another track `id` of its list, `dx_m`, `dy_m` away.
pub fn moved(o: &v1::TrackedObject, id: u64, dx_m: f64, dy_m: f64) -> v1::TrackedObject {
    let mut o = o.clone();
    o.id = id;
    let s = o.state.as_mut().unwrap();
    s.x_m += dx_m;
    s.y_m += dy_m;
    o
}

/// node-a, connected, its clock synced by five probes.
pub async fn synced_node_a(ch: Channel) -> Node {
    let mut node = Node::connect(ch, "node-a", "token-of-node-a")
        .await
        .unwrap();
    node.sync_clock(5).await;
    node
}

/// The whole world, now.
pub async fn snapshot(ch: &Channel) -> v1::WorldSnapshot {
    WorldStateClient::new(ch.clone())
        .get_snapshot(v1::SnapshotRequest::default())
        .await
        .unwrap()
        .into_inner()
}

/// node-a as the Fleet service reports it.
pub async fn node_a_status(ch: &Channel) -> v1::NodeStatus {
    FleetClient::new(ch.clone())
        .get_node(v1::GetNodeRequest {
            node_id: "node-a".into(),
        })
        .await
        .unwrap()
        .into_inner()
}

/// `/metrics` of `server` has each of `lines`, whole.
pub fn assert_metrics_have(server: &corridor_server::RunningServer, lines: &[&str]) {
    let m = corridor_server::metrics::render(&server.shared);
    for line in lines {
        assert!(m.lines().any(|l| l == *line), "{line} not in\n{m}");
    }
}
