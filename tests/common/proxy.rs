//! A userspace TCP proxy for fault tests (`tc netem` is not available in
//! this kernel): it forwards one listening port to an upstream address and,
//! on command, delays every chunk by a fixed time plus jitter (order kept,
//! as TCP keeps it), cuts every open connection, or stalls the open ones (a
//! half-dead link: bytes go in, nothing comes out) while new connections pass.

#![allow(dead_code, unreachable_pub)]

use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::Ordering::Relaxed;
use std::sync::atomic::{AtomicU64, AtomicUsize};
use std::time::Duration;

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::watch;
use tokio::time::Instant;

#[derive(Default)]
struct Control {
    delay_us: AtomicU64,
    jitter_us: AtomicU64,
    /// Connections numbered below this are stalled.
    stall_below: AtomicU64,
    /// Connections accepted so far (the next one's number).
    accepted: AtomicU64,
    open: AtomicUsize,
    cuts: AtomicU64,
}

/// A running proxy; dropping it stops accepting (open connections end
/// when either side closes).
pub struct Proxy {
    /// Where clients connect.
    pub addr: SocketAddr,
    control: Arc<Control>,
    cut_tx: watch::Sender<u64>,
    accept: tokio::task::JoinHandle<()>,
}

impl Drop for Proxy {
    fn drop(&mut self) {
        self.accept.abort();
    }
}

impl Proxy {
    /// Listens on `127.0.0.1:0` and forwards to `upstream`.
    pub async fn start(upstream: SocketAddr) -> Self {
        let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = listener.local_addr().unwrap();
        let control = Arc::new(Control::default());
        let (cut_tx, _) = watch::channel(0_u64);
        let accept = {
            let control = Arc::clone(&control);
            let cut_tx = cut_tx.clone();
            tokio::spawn(async move {
                while let Ok((down, _)) = listener.accept().await {
                    let number = control.accepted.fetch_add(1, Relaxed);
                    let Ok(up) = TcpStream::connect(upstream).await else {
                        continue; // the client sees its connection closed
                    };
                    let _ = down.set_nodelay(true);
                    let _ = up.set_nodelay(true);
                    let control = Arc::clone(&control);
                    let cut = cut_tx.subscribe();
                    tokio::spawn(connection(down, up, number, control, cut));
                }
            })
        };
        Self {
            addr,
            control,
            cut_tx,
            accept,
        }
    }

    /// `http://` URL of the proxy.
    pub fn url(&self) -> String {
        format!("http://{}", self.addr)
    }

    /// Every chunk from now on waits `delay` plus a uniform `0..jitter`.
    pub fn set_delay(&self, delay: Duration, jitter: Duration) {
        self.control
            .delay_us
            .store(delay.as_micros() as u64, Relaxed);
        self.control
            .jitter_us
            .store(jitter.as_micros() as u64, Relaxed);
    }

    /// Closes every open connection (both directions, at once).
    pub fn cut(&self) {
        self.control.cuts.fetch_add(1, Relaxed);
        self.cut_tx.send_modify(|g| *g += 1);
    }

    /// From now on, the connections open now forward nothing (until cut or
    /// closed); new connections pass.
    pub fn stall_open_connections(&self) {
        let accepted = self.control.accepted.load(Relaxed);
        self.control.stall_below.store(accepted, Relaxed);
    }

    /// Connections forwarding now.
    pub fn open_connections(&self) -> usize {
        self.control.open.load(Relaxed)
    }

    /// Connections accepted since the start.
    pub fn accepted(&self) -> u64 {
        self.control.accepted.load(Relaxed)
    }
}

async fn connection(
    down: TcpStream,
    up: TcpStream,
    number: u64,
    control: Arc<Control>,
    mut cut: watch::Receiver<u64>,
) {
    control.open.fetch_add(1, Relaxed);
    let (down_r, down_w) = down.into_split();
    let (up_r, up_w) = up.into_split();
    let to_up = pump(down_r, up_w, number, Arc::clone(&control));
    let to_down = pump(up_r, down_w, number, Arc::clone(&control));
    tokio::select! {
        _ = to_up => {}
        _ = to_down => {}
        _ = cut.changed() => {}
    }
    // dropping both halves of both sockets closes them
    control.open.fetch_sub(1, Relaxed);
}

/// Copies `from` to `to`, each chunk released at its arrival time plus the
/// delay and jitter, never before the chunk ahead of it.
async fn pump(
    mut from: tokio::net::tcp::OwnedReadHalf,
    mut to: tokio::net::tcp::OwnedWriteHalf,
    number: u64,
    control: Arc<Control>,
) {
    let (tx, mut rx) = tokio::sync::mpsc::unbounded_channel::<(Instant, Vec<u8>)>();
    let reader = {
        let control = Arc::clone(&control);
        async move {
            let mut rng = 0x9E37_79B9_7F4A_7C15_u64 ^ number.wrapping_mul(0xA24B_AED4_963E_E407);
            let mut last_release = Instant::now();
            let mut buf = vec![0_u8; 64 * 1024];
            loop {
                let n = match from.read(&mut buf).await {
                    Ok(0) | Err(_) => return,
                    Ok(n) => n,
                };
                // xorshift64: reproducible jitter without a dependency
                rng ^= rng << 13;
                rng ^= rng >> 7;
                rng ^= rng << 17;
                let jitter_us = control.jitter_us.load(Relaxed);
                let extra_us = if jitter_us == 0 { 0 } else { rng % jitter_us };
                let wait = Duration::from_micros(control.delay_us.load(Relaxed) + extra_us);
                let release = (Instant::now() + wait).max(last_release);
                last_release = release;
                if tx.send((release, buf[..n].to_vec())).is_err() {
                    return;
                }
            }
        }
    };
    let writer = async move {
        while let Some((release, chunk)) = rx.recv().await {
            tokio::time::sleep_until(release).await;
            while number < control.stall_below.load(Relaxed) {
                // stalled: hold everything, forever (the test cuts or the
                // client gives up)
                tokio::time::sleep(Duration::from_millis(50)).await;
            }
            if to.write_all(&chunk).await.is_err() {
                return;
            }
        }
    };
    tokio::join!(reader, writer);
}
