//! TLS on both ports, with node certificates (mTLS) required for ingest:
//! certificates made in the test (rcgen), a real server, a real edge agent,
//! a robot's gRPC client and an HTTPS client (rustls) on loopback.

mod common;

use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::Ordering::Relaxed;
use std::time::Duration;

use corridor_edge_agent::AgentStats;
use corridor_edge_agent::config::{EdgeConfig, NodeSection, TlsSection};
use corridor_proto::v1;
use corridor_proto::v1::world_state_client::WorldStateClient;
use rcgen::{BasicConstraints, CertificateParams, IsCa, KeyPair};
use tokio::io::{AsyncReadExt as _, AsyncWriteExt as _};
use tokio_rustls::rustls;

const NODE_TOKEN: &str = "node-a-token-123";
const ROBOT_TOKEN: &str = "robot-token-456";

struct Pki {
    ca_pem: String,
    ca: rcgen::Certificate,
    ca_key: KeyPair,
}

impl Pki {
    fn new(name: &str) -> Self {
        let ca_key = KeyPair::generate().unwrap();
        let mut params = CertificateParams::new(Vec::new()).unwrap();
        params.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
        params
            .distinguished_name
            .push(rcgen::DnType::CommonName, name);
        let ca = params.self_signed(&ca_key).unwrap();
        Self {
            ca_pem: ca.pem(),
            ca,
            ca_key,
        }
    }

    /// A leaf for these names, as (certificate PEM, key PEM).
    fn leaf(&self, names: &[&str]) -> (String, String) {
        let key = KeyPair::generate().unwrap();
        let params =
            CertificateParams::new(names.iter().map(|n| (*n).to_owned()).collect::<Vec<_>>())
                .unwrap();
        let cert = params.signed_by(&key, &self.ca, &self.ca_key).unwrap();
        (cert.pem(), key.serialize_pem())
    }
}

fn write(dir: &Path, name: &str, text: &str) -> std::path::PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

async fn https_get(
    addr: std::net::SocketAddr,
    ca_pem: &str,
    path: &str,
    token: Option<&str>,
) -> std::io::Result<String> {
    use rustls::pki_types::pem::PemObject as _;
    let mut roots = rustls::RootCertStore::empty();
    for c in rustls::pki_types::CertificateDer::pem_slice_iter(ca_pem.as_bytes()) {
        roots.add(c.unwrap()).unwrap();
    }
    #[allow(deprecated)] // ring, as the server uses
    let provider = rustls::crypto::ring::default_provider();
    let config = rustls::ClientConfig::builder_with_provider(Arc::new(provider))
        .with_safe_default_protocol_versions()
        .unwrap()
        .with_root_certificates(roots)
        .with_no_client_auth();
    let connector = tokio_rustls::TlsConnector::from(Arc::new(config));
    let tcp = tokio::net::TcpStream::connect(addr).await?;
    let name = rustls::pki_types::ServerName::try_from("localhost").unwrap();
    let mut tls = connector.connect(name, tcp).await?;
    let auth = token.map_or(String::new(), |t| format!("Authorization: Bearer {t}\r\n"));
    tls.write_all(
        format!("GET {path} HTTP/1.1\r\nHost: localhost\r\n{auth}Connection: close\r\n\r\n")
            .as_bytes(),
    )
    .await?;
    let mut out = Vec::new();
    // rustls reports a peer that closes without close_notify as an error
    // after the data: keep what came.
    let _ = tls.read_to_end(&mut out).await;
    Ok(String::from_utf8_lossy(&out).into_owned())
}

fn node_config(addr: &str, tls: TlsSection) -> EdgeConfig {
    EdgeConfig {
        node: NodeSection {
            id: "node-a".into(),
            token: NODE_TOKEN.into(),
            server: addr.to_owned(),
        },
        tls: Some(tls),
        ..EdgeConfig::default()
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn tls_everywhere_and_node_certificates_for_ingest() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let pki = Pki::new("corridor test CA");
    let (server_cert, server_key) = pki.leaf(&["localhost", "127.0.0.1"]);
    let (node_cert, node_key) = pki.leaf(&["node-a"]);
    let rogue = Pki::new("someone else");
    let (rogue_cert, rogue_key) = rogue.leaf(&["node-a"]);
    let ca = write(d, "ca.pem", &pki.ca_pem);
    let text = format!(
        r#"
[server]
grpc_addr = "127.0.0.1:0"
http_addr = "127.0.0.1:0"
data_dir = "{}"

[tls]
cert_pem = "{}"
key_pem = "{}"
client_ca_pem = "{}"

[[node]]
id = "node-a"
token = "{NODE_TOKEN}"

[[client]]
id = "bed"
role = "robot"
token = "{ROBOT_TOKEN}"
"#,
        d.join("data").display(),
        write(d, "server.pem", &server_cert).display(),
        write(d, "server.key", &server_key).display(),
        ca.display(),
    );
    let config = corridor_server::config::ServerConfig::parse(&text).unwrap();
    let server = corridor_server::start(config).await.unwrap();
    let grpc = format!("https://localhost:{}", server.grpc_addr.port());

    // A node with a certificate from the server's client CA delivers lists.
    let good = node_config(
        &grpc,
        TlsSection {
            ca_pem: ca.clone(),
            cert_pem: Some(write(d, "node.pem", &node_cert)),
            key_pem: Some(write(d, "node.key", &node_key)),
            domain: None,
        },
    );
    good.validate().unwrap();
    let stats = Arc::new(AgentStats::default());
    let (_stop, stop_rx) = tokio::sync::watch::channel(false);
    tokio::time::timeout(
        Duration::from_secs(60),
        corridor_edge_agent::run(good, Some(10), Arc::clone(&stats), stop_rx.clone()),
    )
    .await
    .expect("10 frames in time")
    .unwrap();
    let c = stats.uplink.snapshot();
    assert_eq!(stats.frames.load(Relaxed), 10);
    assert_eq!(c.acked_sequence, c.last_sequence, "{c:?}");

    // Without a certificate: refused, and the agent says why.
    let bare = node_config(
        &grpc,
        TlsSection {
            ca_pem: ca.clone(),
            ..TlsSection::default()
        },
    );
    let err = tokio::time::timeout(
        Duration::from_secs(30),
        corridor_edge_agent::run(
            bare,
            Some(5),
            Arc::new(AgentStats::default()),
            stop_rx.clone(),
        ),
    )
    .await
    .expect("refused in time")
    .unwrap_err();
    assert!(err.to_string().contains("node certificates"), "{err}");

    // A certificate from another CA does not pass the handshake's check:
    // the agent keeps retrying (it cannot tell a bad cert from a bad network);
    // nothing is delivered.
    let rogue_node = node_config(
        &grpc,
        TlsSection {
            ca_pem: ca.clone(),
            cert_pem: Some(write(d, "rogue.pem", &rogue_cert)),
            key_pem: Some(write(d, "rogue.key", &rogue_key)),
            domain: None,
        },
    );
    let (rogue_stop, rogue_rx) = tokio::sync::watch::channel(false);
    let rogue_stats = Arc::new(AgentStats::default());
    let rogue_task = tokio::spawn(corridor_edge_agent::run(
        rogue_node,
        Some(3),
        Arc::clone(&rogue_stats),
        rogue_rx,
    ));
    tokio::time::sleep(Duration::from_secs(2)).await;
    assert_eq!(rogue_stats.uplink.snapshot().acked_sequence, 0);
    let _ = rogue_stop.send(true);
    let _ = rogue_task.await;

    // A node that trusts another CA refuses the server.
    let wrong_ca = node_config(
        &grpc,
        TlsSection {
            ca_pem: write(d, "rogue-ca.pem", &rogue.ca_pem),
            cert_pem: Some(d.join("node.pem")),
            key_pem: Some(d.join("node.key")),
            domain: None,
        },
    );
    let (wrong_stop, wrong_rx) = tokio::sync::watch::channel(false);
    let wrong_stats = Arc::new(AgentStats::default());
    let wrong_task = tokio::spawn(corridor_edge_agent::run(
        wrong_ca,
        Some(3),
        Arc::clone(&wrong_stats),
        wrong_rx,
    ));
    tokio::time::sleep(Duration::from_secs(2)).await;
    assert_eq!(wrong_stats.uplink.snapshot().acked_sequence, 0);
    let _ = wrong_stop.send(true);
    let _ = wrong_task.await;

    // A robot needs no certificate, only the CA and its token.
    let channel = tonic::transport::Endpoint::from_shared(grpc.clone())
        .unwrap()
        .tls_config(
            tonic::transport::ClientTlsConfig::new()
                .ca_certificate(tonic::transport::Certificate::from_pem(&pki.ca_pem)),
        )
        .unwrap()
        .connect()
        .await
        .unwrap();
    let bearer: tonic::metadata::MetadataValue<_> =
        format!("Bearer {ROBOT_TOKEN}").parse().unwrap();
    let snap = WorldStateClient::with_interceptor(channel, move |mut r: tonic::Request<()>| {
        r.metadata_mut().insert("authorization", bearer.clone());
        Ok(r)
    })
    .get_snapshot(v1::SnapshotRequest::default())
    .await
    .unwrap()
    .into_inner();
    assert_eq!(snap.frame_id, "map");

    // The same from `corridor watch` with --ca-pem.
    let watch = |args: Vec<std::ffi::OsString>| {
        tokio::task::spawn_blocking(move || common::corridor().args(args).output().unwrap())
    };
    let os = |v: &[&str]| v.iter().map(std::ffi::OsString::from).collect::<Vec<_>>();
    let mut args = os(&[
        "watch",
        "--server",
        &grpc,
        "--token",
        ROBOT_TOKEN,
        "--count",
        "1",
        "--ca-pem",
    ]);
    args.push(ca.clone().into_os_string());
    let out = tokio::task::spawn_blocking(move || common::succeeds(common::corridor().args(args)))
        .await
        .unwrap();
    assert!(String::from_utf8_lossy(&out.stdout).starts_with("now "));
    let out = watch(os(&["watch", "--server", &grpc, "--token", ROBOT_TOKEN]))
        .await
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--ca-pem"));

    // Plain-text gRPC finds no server there.
    let plain = tonic::transport::Endpoint::from_shared(format!("http://{}", server.grpc_addr))
        .unwrap()
        .connect_timeout(Duration::from_secs(2))
        .connect()
        .await;
    if let Ok(ch) = plain {
        let r = WorldStateClient::new(ch)
            .get_snapshot(v1::SnapshotRequest::default())
            .await;
        assert!(r.is_err(), "plain text answered: {r:?}");
    }

    // HTTPS: the same certificate; the token still decides.
    let ok = https_get(
        server.http_addr,
        &pki.ca_pem,
        "/api/v1/world",
        Some(ROBOT_TOKEN),
    )
    .await
    .unwrap();
    assert!(ok.starts_with("HTTP/1.1 200"), "{ok}");
    assert!(ok.contains("\"frame_id\":\"map\""), "{ok}");
    let no_token = https_get(server.http_addr, &pki.ca_pem, "/api/v1/world", None)
        .await
        .unwrap();
    assert!(no_token.starts_with("HTTP/1.1 401"), "{no_token}");
    let untrusted = https_get(server.http_addr, &rogue.ca_pem, "/healthz", None).await;
    assert!(
        untrusted.is_err(),
        "a client trusting another CA must refuse the server"
    );
    // Plain HTTP to the HTTPS port gets no answer.
    let mut tcp = tokio::net::TcpStream::connect(server.http_addr)
        .await
        .unwrap();
    tcp.write_all(b"GET /healthz HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n")
        .await
        .unwrap();
    let mut out = Vec::new();
    let _ = tokio::time::timeout(Duration::from_secs(5), tcp.read_to_end(&mut out)).await;
    assert!(!String::from_utf8_lossy(&out).contains("200 OK"));

    server.shutdown().await.unwrap();
}

#[test]
fn bad_tls_files_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let rt = tokio::runtime::Runtime::new().unwrap();
    let start = |extra: &str| {
        let text = format!(
            "[server]\ngrpc_addr = \"127.0.0.1:0\"\nhttp_addr = \"127.0.0.1:0\"\ndata_dir = \"{}\"\n{extra}",
            d.join("data").display()
        );
        let config = corridor_server::config::ServerConfig::parse(&text).unwrap();
        rt.block_on(corridor_server::start(config))
            .err()
            .map(|e| e.to_string())
    };
    let missing =
        start("[tls]\ncert_pem = \"/nope/server.pem\"\nkey_pem = \"/nope/server.key\"\n").unwrap();
    assert!(
        missing.contains("tls.cert_pem /nope/server.pem"),
        "{missing}"
    );
    let junk = write(d, "junk.pem", "not a certificate");
    let key = write(d, "key.pem", &KeyPair::generate().unwrap().serialize_pem());
    let err = start(&format!(
        "[tls]\ncert_pem = \"{}\"\nkey_pem = \"{}\"\n",
        junk.display(),
        key.display()
    ))
    .unwrap();
    assert!(err.contains("tls.cert_pem holds no certificate"), "{err}");
    // A node config with https but no CA, or TLS with http, is refused.
    let mut c = node_config("https://localhost:1", TlsSection::default());
    c.tls = None;
    assert!(c.validate().unwrap_err().to_string().contains("tls.ca_pem"));
    let c = node_config("http://127.0.0.1:1", TlsSection::default());
    assert!(c.validate().unwrap_err().to_string().contains("https://"));
}
