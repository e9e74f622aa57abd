//! Optional TLS for both ports (rustls, ring): the server's certificate for
//! gRPC and HTTP, and optionally a CA whose certificates nodes must present
//! (mTLS) to open an ingest stream. Robots, operators and browsers need no
//! certificate of their own: their tokens say who they are.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use tokio::net::{TcpListener, TcpStream};
use tokio_rustls::TlsAcceptor;
use tokio_rustls::rustls;
use tokio_rustls::rustls::pki_types::pem::PemObject as _;
use tokio_rustls::rustls::pki_types::{CertificateDer, PrivateKeyDer};

/// A TLS handshake that takes longer than this is dropped.
pub const HANDSHAKE_TIMEOUT: Duration = Duration::from_secs(10);
/// Connections whose handshakes run at once (more wait to be accepted).
pub const MAX_HANDSHAKES: usize = 256;

/// `[tls]` of the server's configuration.
#[derive(Debug, Clone, PartialEq, Eq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TlsSection {
    /// The server's certificate chain, PEM (leaf first).
    pub cert_pem: PathBuf,
    /// Its private key, PEM (PKCS#8, PKCS#1 or SEC1).
    pub key_pem: PathBuf,
    /// When set, a node must present a certificate signed by this CA (PEM)
    /// to open an ingest stream (mTLS); other clients need none.
    #[serde(default)]
    pub client_ca_pem: Option<PathBuf>,
}

/// The files of a [`TlsSection`], read.
#[derive(Debug, Clone)]
pub struct TlsFiles {
    pub cert: Vec<u8>,
    pub key: Vec<u8>,
    pub client_ca: Option<Vec<u8>>,
}

fn read(path: &Path, what: &str) -> Result<Vec<u8>, String> {
    std::fs::read(path).map_err(|e| format!("tls.{what} {}: {e}", path.display()))
}

impl TlsSection {
    /// Reads the files and checks that they parse.
    ///
    /// # Errors
    /// A file that cannot be read or holds no certificate / key.
    pub fn load(&self) -> Result<TlsFiles, String> {
        let files = TlsFiles {
            cert: read(&self.cert_pem, "cert_pem")?,
            key: read(&self.key_pem, "key_pem")?,
            client_ca: self
                .client_ca_pem
                .as_deref()
                .map(|p| read(p, "client_ca_pem"))
                .transpose()?,
        };
        files.http_config()?;
        if let Some(ca) = &files.client_ca
            && certificates(ca, "tls.client_ca_pem")?.is_empty()
        {
            return Err("tls.client_ca_pem holds no certificate".into());
        }
        Ok(files)
    }
}

fn certificates(pem: &[u8], what: &str) -> Result<Vec<CertificateDer<'static>>, String> {
    CertificateDer::pem_slice_iter(pem)
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| format!("{what}: {e}"))
}

impl TlsFiles {
    /// tonic's server configuration.
    #[must_use]
    pub fn grpc_config(&self) -> tonic::transport::ServerTlsConfig {
        let mut c = tonic::transport::ServerTlsConfig::new()
            .identity(tonic::transport::Identity::from_pem(&self.cert, &self.key));
        if let Some(ca) = &self.client_ca {
            // Optional at the handshake: robots and browsers have no
            // certificate; the ingest service refuses nodes without one.
            c = c
                .client_ca_root(tonic::transport::Certificate::from_pem(ca))
                .client_auth_optional(true);
        }
        c
    }

    /// rustls' configuration for the HTTP port (HTTP/1.1, no client
    /// certificates).
    ///
    /// # Errors
    /// No certificate, no key, or a key that does not fit.
    pub fn http_config(&self) -> Result<Arc<rustls::ServerConfig>, String> {
        let certs = certificates(&self.cert, "tls.cert_pem")?;
        if certs.is_empty() {
            return Err("tls.cert_pem holds no certificate".into());
        }
        let key =
            PrivateKeyDer::from_pem_slice(&self.key).map_err(|e| format!("tls.key_pem: {e}"))?;
        // ring, as tonic's `tls-ring` uses: aws-lc-rs would add post-quantum
        // key exchange (rustls deprecates ring for lacking it) but needs
        // cmake and minutes more of build on this project's 2-core machines.
        #[allow(deprecated)]
        let provider = rustls::crypto::ring::default_provider();
        let mut config = rustls::ServerConfig::builder_with_provider(Arc::new(provider))
            .with_safe_default_protocol_versions()
            .map_err(|e| e.to_string())?
            .with_no_client_auth()
            .with_single_cert(certs, key)
            .map_err(|e| format!("tls: the certificate and key do not fit: {e}"))?;
        config.alpn_protocols = vec![b"http/1.1".to_vec()];
        Ok(Arc::new(config))
    }
}

/// A TCP listener whose connections come out TLS-wrapped. Handshakes run in
/// their own tasks (a slow client delays nobody); failed ones are logged and
/// dropped.
#[derive(Debug)]
pub struct TlsListener {
    local: std::net::SocketAddr,
    ready: tokio::sync::mpsc::Receiver<(
        tokio_rustls::server::TlsStream<TcpStream>,
        std::net::SocketAddr,
    )>,
}

impl TlsListener {
    #[must_use]
    pub fn new(tcp: TcpListener, config: Arc<rustls::ServerConfig>) -> Self {
        let local = tcp
            .local_addr()
            .unwrap_or_else(|_| std::net::SocketAddr::from(([0, 0, 0, 0], 0)));
        let (tx, ready) = tokio::sync::mpsc::channel(MAX_HANDSHAKES);
        let acceptor = TlsAcceptor::from(config);
        let slots = Arc::new(tokio::sync::Semaphore::new(MAX_HANDSHAKES));
        tokio::spawn(async move {
            loop {
                let Ok(permit) = slots.clone().acquire_owned().await else {
                    return;
                };
                let (stream, peer) = match tcp.accept().await {
                    Ok(c) => c,
                    Err(e) => {
                        tracing::warn!("HTTPS accept: {e}");
                        tokio::time::sleep(Duration::from_millis(50)).await;
                        continue;
                    }
                };
                if tx.is_closed() {
                    return;
                }
                let (acceptor, tx) = (acceptor.clone(), tx.clone());
                tokio::spawn(async move {
                    let _permit = permit;
                    match tokio::time::timeout(HANDSHAKE_TIMEOUT, acceptor.accept(stream)).await {
                        Ok(Ok(tls)) => {
                            let _ = tx.send((tls, peer)).await;
                        }
                        Ok(Err(e)) => tracing::debug!(%peer, "TLS handshake failed: {e}"),
                        Err(_) => tracing::debug!(%peer, "TLS handshake timed out"),
                    }
                });
            }
        });
        Self { local, ready }
    }
}

impl axum::serve::Listener for TlsListener {
    type Io = tokio_rustls::server::TlsStream<TcpStream>;
    type Addr = std::net::SocketAddr;

    async fn accept(&mut self) -> (Self::Io, Self::Addr) {
        match self.ready.recv().await {
            Some(c) => c,
            // The accept task ended (its listener failed for good): serve
            // no more connections, but let open ones finish.
            None => std::future::pending().await,
        }
    }

    fn local_addr(&self) -> std::io::Result<Self::Addr> {
        Ok(self.local)
    }
}
