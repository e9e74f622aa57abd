//! The uplink: one bidirectional gRPC stream to the server's `EdgeIngest`.
//! Hello, object lists, clock probes out; Welcome, acks, clock replies and
//! errors in. Reconnects with exponential backoff and jitter; lists the
//! server has not acknowledged stay in a bounded buffer and are resent after
//! a reconnect with their original sequence numbers, except those too old to
//! matter (counted).

use std::collections::VecDeque;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering::Relaxed};
use std::time::Duration;

use corridor_proto::v1;
use corridor_proto::v1::edge_ingest_client::EdgeIngestClient;
use corridor_proto::v1::{node_message, server_message};
use corridor_sim::rng::Rng;
use tokio::sync::{mpsc, watch};
use tokio_stream::wrappers::ReceiverStream;
use tonic::transport::Endpoint;

use crate::config::UplinkSection;
use crate::trigger::node_now_ns;

/// Counters of one uplink, readable while it runs.
#[derive(Debug, Default)]
pub struct UplinkStats {
    /// Lists handed to the uplink.
    pub lists_queued: AtomicU64,
    /// Lists written to a stream (first sends and resends).
    pub lists_sent: AtomicU64,
    /// Of those, resends after a reconnect.
    pub lists_resent: AtomicU64,
    /// Dropped unsent because the buffer was full.
    pub dropped_buffer_full: AtomicU64,
    /// Not resent because they were older than `max_list_age_s`.
    pub dropped_too_old: AtomicU64,
    /// Lists the server refused (an `IngestError` naming them).
    pub rejected: AtomicU64,
    /// The server's highest contiguous acknowledged sequence.
    pub acked_sequence: AtomicU64,
    /// Streams that ended and were retried.
    pub reconnects: AtomicU64,
    /// Streams that reached Welcome.
    pub sessions: AtomicU64,
    pub connected: AtomicBool,
    /// Lists waiting for an acknowledgement.
    pub buffered: AtomicU64,
    /// The sequence of the newest list.
    pub last_sequence: AtomicU64,
}

/// A plain copy of [`UplinkStats`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct UplinkCounters {
    pub lists_queued: u64,
    pub lists_sent: u64,
    pub lists_resent: u64,
    pub dropped_buffer_full: u64,
    pub dropped_too_old: u64,
    pub rejected: u64,
    pub acked_sequence: u64,
    pub reconnects: u64,
    pub sessions: u64,
    pub connected: bool,
    pub buffered: u64,
    pub last_sequence: u64,
}

impl UplinkStats {
    #[must_use]
    pub fn snapshot(&self) -> UplinkCounters {
        UplinkCounters {
            lists_queued: self.lists_queued.load(Relaxed),
            lists_sent: self.lists_sent.load(Relaxed),
            lists_resent: self.lists_resent.load(Relaxed),
            dropped_buffer_full: self.dropped_buffer_full.load(Relaxed),
            dropped_too_old: self.dropped_too_old.load(Relaxed),
            rejected: self.rejected.load(Relaxed),
            acked_sequence: self.acked_sequence.load(Relaxed),
            reconnects: self.reconnects.load(Relaxed),
            sessions: self.sessions.load(Relaxed),
            connected: self.connected.load(Relaxed),
            buffered: self.buffered.load(Relaxed),
            last_sequence: self.last_sequence.load(Relaxed),
        }
    }
}

/// Why the uplink stopped for good.
#[derive(Debug, thiserror::Error)]
pub enum UplinkError {
    /// The server refused the node (unknown id, bad token): retrying cannot help.
    #[error("the server refused node `{node}`: {code:?}: {message}")]
    Refused {
        node: String,
        code: tonic::Code,
        message: String,
    },
    #[error("uplink configuration: {0}")]
    Config(String),
}

/// How long an agent whose input ended waits for the last acknowledgements.
pub const FLUSH_WAIT: Duration = Duration::from_secs(3);

/// Unacknowledged lists, in sequence order. The uplink numbers the lists:
/// consecutively, from 1 until the process's first Welcome, which renumbers
/// them to follow the server's highest contiguous sequence (so a restarted
/// agent continues where its predecessor stopped, and the server sees no gap).
#[derive(Debug)]
struct Buffer {
    lists: VecDeque<(v1::ObjectList, bool)>,
    capacity: usize,
    next_sequence: u64,
    numbered_by_server: bool,
}

impl Buffer {
    fn new(capacity: usize) -> Self {
        Self {
            lists: VecDeque::new(),
            capacity,
            next_sequence: 1,
            numbered_by_server: false,
        }
    }

    fn push(&mut self, mut list: v1::ObjectList, stats: &UplinkStats) {
        if self.lists.len() == self.capacity {
            self.lists.pop_front();
            stats.dropped_buffer_full.fetch_add(1, Relaxed);
        }
        list.sequence = self.next_sequence;
        self.next_sequence += 1;
        stats.last_sequence.store(list.sequence, Relaxed);
        self.lists.push_back((list, false));
        stats.buffered.store(self.lists.len() as u64, Relaxed);
    }

    /// At the process's first Welcome: number the lists after `highest`.
    fn follow_server(&mut self, highest: u64, stats: &UplinkStats) {
        if self.numbered_by_server {
            return;
        }
        self.numbered_by_server = true;
        self.next_sequence = highest + 1;
        for (list, _) in &mut self.lists {
            list.sequence = self.next_sequence;
            self.next_sequence += 1;
        }
        stats.last_sequence.store(self.next_sequence - 1, Relaxed);
    }

    fn ack(&mut self, highest: u64, stats: &UplinkStats) {
        while self
            .lists
            .front()
            .is_some_and(|(l, _)| l.sequence <= highest)
        {
            self.lists.pop_front();
        }
        stats.acked_sequence.fetch_max(highest, Relaxed);
        stats.buffered.store(self.lists.len() as u64, Relaxed);
    }

    fn drop_older_than(&mut self, capture_unix_ns: i64, stats: &UplinkStats) {
        let before = self.lists.len();
        self.lists
            .retain(|(l, _)| l.node_capture_unix_ns >= capture_unix_ns);
        stats
            .dropped_too_old
            .fetch_add((before - self.lists.len()) as u64, Relaxed);
        stats.buffered.store(self.lists.len() as u64, Relaxed);
    }
}

/// Exponential backoff with ±50 % jitter.
#[derive(Debug)]
struct Backoff {
    initial_s: f64,
    max_s: f64,
    next_s: f64,
    rng: Rng,
}

impl Backoff {
    fn wait(&mut self) -> Duration {
        let base = self.next_s;
        self.next_s = (self.next_s * 2.0).min(self.max_s);
        Duration::from_secs_f64(base * self.rng.range(0.5, 1.5))
    }

    fn reset(&mut self) {
        self.next_s = self.initial_s;
    }
}

/// How a stream ended.
#[derive(Debug)]
enum SessionEnd {
    Shutdown,
    /// The input closed and everything was acknowledged (or the flush wait ran out).
    InputDone,
    Lost {
        welcomed: bool,
        reason: String,
    },
    Fatal(UplinkError),
}

/// One node's uplink.
#[derive(Debug, Clone)]
pub struct Uplink {
    pub node_id: String,
    pub token: String,
    /// `http://host:port`.
    pub server: String,
    pub config: UplinkSection,
    pub software_version: String,
    /// TLS towards an `https://` server.
    pub tls: Option<tonic::transport::ClientTlsConfig>,
}

fn msg(m: node_message::Msg) -> v1::NodeMessage {
    v1::NodeMessage { msg: Some(m) }
}

fn refusal(code: tonic::Code) -> bool {
    matches!(
        code,
        tonic::Code::Unauthenticated | tonic::Code::PermissionDenied | tonic::Code::NotFound
    )
}

impl Uplink {
    /// Runs until `shutdown` turns true, or `lists` closes and its lists are
    /// acknowledged (at most [`FLUSH_WAIT`] more).
    ///
    /// # Errors
    /// When the server refuses the node (id or token), or the server
    /// address is not a URL.
    pub async fn run(
        self,
        mut lists: mpsc::Receiver<v1::ObjectList>,
        stats: Arc<UplinkStats>,
        mut shutdown: watch::Receiver<bool>,
    ) -> Result<(), UplinkError> {
        let mut buffer = Buffer::new(self.config.buffer_lists);
        let seed = self
            .node_id
            .bytes()
            .fold(node_now_ns() as u64, |h, b| h.rotate_left(5) ^ u64::from(b));
        let mut backoff = Backoff {
            initial_s: self.config.backoff_initial_s,
            max_s: self.config.backoff_max_s,
            next_s: self.config.backoff_initial_s,
            rng: Rng::new(seed),
        };
        let mut input_open = true;
        loop {
            if *shutdown.borrow() {
                return Ok(());
            }
            let end = self
                .session(
                    &mut buffer,
                    &mut lists,
                    &mut input_open,
                    &stats,
                    &mut shutdown,
                )
                .await;
            stats.connected.store(false, Relaxed);
            match end {
                SessionEnd::Shutdown | SessionEnd::InputDone => return Ok(()),
                SessionEnd::Fatal(e) => return Err(e),
                SessionEnd::Lost { welcomed, reason } => {
                    if welcomed {
                        backoff.reset();
                    }
                    if !input_open && buffer.lists.is_empty() {
                        return Ok(());
                    }
                    stats.reconnects.fetch_add(1, Relaxed);
                    let wait = backoff.wait();
                    tracing::warn!(node = %self.node_id, %reason, retry_in_ms = wait.as_millis() as u64, "uplink lost");
                    let deadline = tokio::time::Instant::now() + wait;
                    loop {
                        tokio::select! {
                            () = tokio::time::sleep_until(deadline) => break,
                            l = lists.recv(), if input_open => match l {
                                Some(l) => {
                                    stats.lists_queued.fetch_add(1, Relaxed);
                                    buffer.push(l, &stats);
                                }
                                None => input_open = false,
                            },
                            _ = shutdown.changed() => return Ok(()),
                        }
                    }
                }
            }
        }
    }

    fn hello(&self) -> v1::NodeMessage {
        msg(node_message::Msg::Hello(v1::Hello {
            node_id: self.node_id.clone(),
            auth_token: self.token.clone(),
            software_version: self.software_version.clone(),
            protocol_version: corridor_proto::PROTOCOL_VERSION,
            node_send_unix_ns: node_now_ns(),
            ..v1::Hello::default()
        }))
    }

    #[allow(clippy::too_many_lines)] // one stream's protocol, top to bottom
    async fn session(
        &self,
        buffer: &mut Buffer,
        lists: &mut mpsc::Receiver<v1::ObjectList>,
        input_open: &mut bool,
        stats: &UplinkStats,
        shutdown: &mut watch::Receiver<bool>,
    ) -> SessionEnd {
        let lost = |welcomed, reason: String| SessionEnd::Lost { welcomed, reason };
        let c = &self.config;
        let endpoint = match Endpoint::from_shared(self.server.clone()) {
            Ok(e) => {
                let e = e
                    .connect_timeout(Duration::from_secs_f64(c.connect_timeout_s))
                    .http2_keep_alive_interval(Duration::from_secs_f64(c.keepalive_interval_s))
                    .keep_alive_timeout(Duration::from_secs_f64(c.keepalive_timeout_s))
                    .keep_alive_while_idle(true);
                match &self.tls {
                    None => e,
                    Some(tls) => match e.tls_config(tls.clone()) {
                        Ok(e) => e,
                        Err(err) => {
                            return SessionEnd::Fatal(UplinkError::Config(format!("tls: {err}")));
                        }
                    },
                }
            }
            Err(e) => {
                return SessionEnd::Fatal(UplinkError::Config(format!(
                    "server `{}`: {e}",
                    self.server
                )));
            }
        };
        let channel = tokio::select! {
            r = endpoint.connect() => match r {
                Ok(ch) => ch,
                Err(e) => return lost(false, format!("connect to {}: {e}", self.server)),
            },
            _ = shutdown.changed() => return SessionEnd::Shutdown,
        };
        let (tx, rx) = mpsc::channel(c.buffer_lists + 64);
        let _ = tx.try_send(self.hello());
        let mut request = tonic::Request::new(ReceiverStream::new(rx));
        match format!("Bearer {}", self.token).parse() {
            Ok(v) => {
                request.metadata_mut().insert("authorization", v);
            }
            Err(_) => {
                return SessionEnd::Fatal(UplinkError::Config(
                    "node.token holds characters a gRPC header cannot carry".into(),
                ));
            }
        }
        let handshake = async {
            let mut inbound = EdgeIngestClient::new(channel)
                .stream(request)
                .await?
                .into_inner();
            let first = inbound.message().await?;
            Ok::<_, tonic::Status>((inbound, first))
        };
        let timeout = Duration::from_secs_f64(c.connect_timeout_s.max(1.0) * 2.0);
        let (mut inbound, first) = tokio::select! {
            r = tokio::time::timeout(timeout, handshake) => match r {
                Err(_) => return lost(false, "no Welcome in time".into()),
                Ok(Err(status)) if refusal(status.code()) => {
                    return SessionEnd::Fatal(UplinkError::Refused {
                        node: self.node_id.clone(),
                        code: status.code(),
                        message: status.message().to_owned(),
                    });
                }
                Ok(Err(status)) => return lost(false, format!("stream: {status}")),
                Ok(Ok(v)) => v,
            },
            _ = shutdown.changed() => return SessionEnd::Shutdown,
        };
        let welcome = match first.and_then(|m| m.msg) {
            Some(server_message::Msg::Welcome(w)) => w,
            Some(server_message::Msg::Error(e)) => {
                // the contract: an IngestError, then the status
                let status = inbound.message().await.err();
                let code = status
                    .as_ref()
                    .map_or(tonic::Code::Unknown, tonic::Status::code);
                if refusal(code) {
                    return SessionEnd::Fatal(UplinkError::Refused {
                        node: self.node_id.clone(),
                        code,
                        message: e.message,
                    });
                }
                return lost(false, format!("refused: {}", e.message));
            }
            other => return lost(false, format!("unexpected first reply {other:?}")),
        };
        stats.sessions.fetch_add(1, Relaxed);
        stats.connected.store(true, Relaxed);
        tracing::info!(node = %self.node_id, session = %welcome.session_id, acked = welcome.highest_contiguous_sequence, "uplink connected");
        buffer.follow_server(welcome.highest_contiguous_sequence, stats);
        buffer.ack(welcome.highest_contiguous_sequence, stats);
        let max_age_ns = (c.max_list_age_s * 1e9) as i64;
        buffer.drop_older_than(node_now_ns() - max_age_ns, stats);
        // resend what the server has not acknowledged, in order
        for (list, sent) in &mut buffer.lists {
            let mut l = list.clone();
            l.node_send_unix_ns = node_now_ns();
            if tx
                .send(msg(node_message::Msg::ObjectList(l)))
                .await
                .is_err()
            {
                return lost(true, "stream closed while resending".into());
            }
            stats.lists_sent.fetch_add(1, Relaxed);
            if *sent {
                stats.lists_resent.fetch_add(1, Relaxed);
            }
            *sent = true;
        }
        let mut probe_id = 0_u64;
        let mut last_reply_receive_ns = 0_i64;
        let mut probes = tokio::time::interval(Duration::from_millis(200));
        probes.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        let probe_every = Duration::from_secs_f64(c.clock_probe_interval_s);
        let mut flush_deadline = (!*input_open).then(|| tokio::time::Instant::now() + FLUSH_WAIT);
        loop {
            if !*input_open && buffer.lists.is_empty() {
                return SessionEnd::InputDone;
            }
            let flush = async {
                match flush_deadline {
                    Some(d) => tokio::time::sleep_until(d).await,
                    None => std::future::pending().await,
                }
            };
            tokio::select! {
                l = lists.recv(), if *input_open => match l {
                    Some(l) => {
                        stats.lists_queued.fetch_add(1, Relaxed);
                        buffer.push(l, stats);
                        let Some((last, sent)) = buffer.lists.back_mut() else { continue };
                        *sent = true;
                        let mut l = last.clone();
                        l.node_send_unix_ns = node_now_ns();
                        if tx.send(msg(node_message::Msg::ObjectList(l))).await.is_err() {
                            return lost(true, "stream closed".into());
                        }
                        stats.lists_sent.fetch_add(1, Relaxed);
                    }
                    None => {
                        *input_open = false;
                        flush_deadline = Some(tokio::time::Instant::now() + FLUSH_WAIT);
                    }
                },
                m = inbound.message() => match m {
                    Ok(Some(v1::ServerMessage { msg: Some(m) })) => match m {
                        server_message::Msg::Ack(a) => buffer.ack(a.highest_contiguous_sequence, stats),
                        server_message::Msg::ClockSyncReply(_) => last_reply_receive_ns = node_now_ns(),
                        server_message::Msg::Error(e) => {
                            if e.sequence > 0 {
                                stats.rejected.fetch_add(1, Relaxed);
                            }
                            tracing::warn!(node = %self.node_id, sequence = e.sequence, reason = e.reason, "server: {}", e.message);
                        }
                        server_message::Msg::Welcome(_) => {}
                    },
                    Ok(Some(_)) => {}
                    Ok(None) => return lost(true, "the server closed the stream".into()),
                    Err(status) if refusal(status.code()) => {
                        return SessionEnd::Fatal(UplinkError::Refused {
                            node: self.node_id.clone(),
                            code: status.code(),
                            message: status.message().to_owned(),
                        });
                    }
                    Err(status) => return lost(true, format!("stream: {status}")),
                },
                _ = probes.tick() => {
                    probe_id += 1;
                    if probe_id == u64::from(c.clock_probe_burst) {
                        probes = tokio::time::interval_at(tokio::time::Instant::now() + probe_every, probe_every);
                    }
                    let probe = v1::ClockProbe {
                        probe_id,
                        node_send_unix_ns: node_now_ns(),
                        previous_node_receive_unix_ns: last_reply_receive_ns,
                    };
                    if tx.send(msg(node_message::Msg::ClockProbe(probe))).await.is_err() {
                        return lost(true, "stream closed".into());
                    }
                }
                () = flush => return SessionEnd::InputDone,
                _ = shutdown.changed() => return SessionEnd::Shutdown,
            }
        }
    }
}

/// Forwards lists after a normal(`mean_ms`, `sd_ms`) delay each, in order
/// (a later list never overtakes an earlier one, as on one TCP stream).
pub async fn delay_line(
    mut input: mpsc::Receiver<v1::ObjectList>,
    output: mpsc::Sender<v1::ObjectList>,
    mean_ms: f64,
    sd_ms: f64,
    seed: u64,
) {
    let model = corridor_sim::latency::LatencyModel::from_ms(mean_ms, sd_ms);
    let mut rng = Rng::new(seed);
    let mut queue: VecDeque<(tokio::time::Instant, v1::ObjectList)> = VecDeque::new();
    let mut open = true;
    while open || !queue.is_empty() {
        let next_due = queue.front().map(|(due, _)| *due);
        let wait = async {
            match next_due {
                Some(due) => tokio::time::sleep_until(due).await,
                None => std::future::pending().await,
            }
        };
        tokio::select! {
            l = input.recv(), if open => match l {
                Some(list) => {
                    let delay = Duration::from_nanos(model.sample_ns(&mut rng).max(0) as u64);
                    let last = queue.back().map(|(due, _)| *due);
                    let due = (tokio::time::Instant::now() + delay).max(last.unwrap_or_else(tokio::time::Instant::now));
                    queue.push_back((due, list));
                }
                None => open = false,
            },
            () = wait => {
                if let Some((_, list)) = queue.pop_front()
                    && output.send(list).await.is_err()
                {
                    return;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn list(capture_unix_ns: i64) -> v1::ObjectList {
        v1::ObjectList {
            node_capture_unix_ns: capture_unix_ns,
            ..v1::ObjectList::default()
        }
    }

    fn sequences(b: &Buffer) -> Vec<u64> {
        b.lists.iter().map(|(l, _)| l.sequence).collect()
    }

    #[test]
    fn lists_follow_the_servers_sequence_from_the_first_welcome() {
        let stats = UplinkStats::default();
        let mut b = Buffer::new(3);
        for t in 0..2 {
            b.push(list(t), &stats);
        }
        assert_eq!(sequences(&b), [1, 2]);
        // a restarted agent: the server had 41 lists of this node
        b.follow_server(41, &stats);
        b.ack(41, &stats);
        assert_eq!(sequences(&b), [42, 43]);
        b.push(list(2), &stats);
        assert_eq!(stats.last_sequence.load(Relaxed), 44);
        // a later Welcome (a reconnect) renumbers nothing
        b.follow_server(10, &stats);
        assert_eq!(sequences(&b), [42, 43, 44]);
        // full: the oldest goes, counted
        b.push(list(3), &stats);
        assert_eq!(sequences(&b), [43, 44, 45]);
        assert_eq!(stats.dropped_buffer_full.load(Relaxed), 1);
        b.ack(44, &stats);
        assert_eq!(sequences(&b), [45]);
        assert_eq!(stats.acked_sequence.load(Relaxed), 44);
        b.drop_older_than(4, &stats);
        assert!(b.lists.is_empty());
        assert_eq!(stats.dropped_too_old.load(Relaxed), 1);
    }

    #[test]
    fn backoff_doubles_with_jitter_up_to_the_maximum() {
        let mut b = Backoff {
            initial_s: 0.2,
            max_s: 1.0,
            next_s: 0.2,
            rng: Rng::new(7),
        };
        let waits: Vec<f64> = (0..6).map(|_| b.wait().as_secs_f64()).collect();
        for (w, base) in waits.iter().zip([0.2, 0.4, 0.8, 1.0, 1.0, 1.0]) {
            assert!(*w >= base * 0.5 && *w <= base * 1.5, "{waits:?}");
        }
        b.reset();
        assert!(b.wait().as_secs_f64() <= 0.3);
    }

    #[tokio::test]
    async fn the_delay_line_delays_and_keeps_order() {
        let (in_tx, in_rx) = mpsc::channel(16);
        let (out_tx, mut out_rx) = mpsc::channel(16);
        tokio::spawn(delay_line(in_rx, out_tx, 60.0, 20.0, 3));
        let start = tokio::time::Instant::now();
        for t in 0..5 {
            in_tx.send(list(t)).await.unwrap();
        }
        drop(in_tx);
        let mut got = Vec::new();
        while let Some(l) = out_rx.recv().await {
            got.push((l.node_capture_unix_ns, start.elapsed()));
        }
        assert_eq!(got.iter().map(|g| g.0).collect::<Vec<_>>(), [0, 1, 2, 3, 4]);
        assert!(got[0].1 >= Duration::from_millis(5), "{got:?}");
    }
}
