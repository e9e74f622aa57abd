//! `EdgeIngest`: one bidirectional stream per node (see ingest.proto for the
//! protocol). Each stream runs in its own task; it validates, corrects the
//! capture stamp to the server clock and hands lists to the fusion task.

use std::pin::Pin;
use std::sync::Arc;
use std::time::Duration;

use corridor_perception::fusion::NodeList;
use corridor_proto::v1;
use corridor_proto::v1::edge_ingest_server::EdgeIngest;
use corridor_proto::v1::{NodeMessage, node_message, server_message};
use tokio::sync::mpsc;
use tokio_stream::Stream;
use tonic::{Request, Response, Status, Streaming};

use crate::Shared;
use crate::clock::SampleVerdict;
use crate::convert::objects_from_proto;
use crate::fusion_loop::FusionMsg;
use crate::registry::{SeqVerdict, Session};

/// Acknowledgements go out at least this often while lists arrive.
pub const ACK_PERIOD: Duration = Duration::from_millis(100);

type Outbound = Pin<Box<dyn Stream<Item = Result<v1::ServerMessage, Status>> + Send>>;

/// The service.
#[derive(Debug, Clone)]
pub struct Ingest {
    pub shared: Arc<Shared>,
}

fn msg(m: server_message::Msg) -> v1::ServerMessage {
    v1::ServerMessage { msg: Some(m) }
}

fn error_msg(
    reason: v1::ErrorReason,
    message: impl Into<String>,
    sequence: u64,
) -> v1::ServerMessage {
    msg(server_message::Msg::Error(v1::IngestError {
        reason: reason as i32,
        message: message.into(),
        sequence,
    }))
}

/// An `IngestError` (counted), then the stream ends with `status`.
fn refuse(shared: &Shared, reason: v1::ErrorReason, status: Status) -> Response<Outbound> {
    shared.ingest_errors.add(reason as i32);
    let items = vec![
        Ok(error_msg(reason, status.message().to_owned(), 0)),
        Err(status),
    ];
    Response::new(Box::pin(tokio_stream::iter(items)))
}

/// Compares secrets in time independent of where they differ.
fn same_secret(a: &str, b: &str) -> bool {
    let (a, b) = (a.as_bytes(), b.as_bytes());
    a.len() == b.len() && a.iter().zip(b).fold(0_u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

#[tonic::async_trait]
impl EdgeIngest for Ingest {
    type StreamStream = Outbound;

    async fn stream(
        &self,
        request: Request<Streaming<NodeMessage>>,
    ) -> Result<Response<Outbound>, Status> {
        let mtls = self
            .shared
            .config
            .tls
            .as_ref()
            .is_some_and(|t| t.client_ca_pem.is_some());
        if mtls && request.peer_certs().is_none_or(|c| c.is_empty()) {
            return Err(Status::unauthenticated(
                "this server requires node certificates (mTLS): give the node [tls] cert_pem and key_pem signed by the server's client CA",
            ));
        }
        let peer = request
            .remote_addr()
            .map(|a| a.to_string())
            .unwrap_or_default();
        let bearer = request
            .metadata()
            .get("authorization")
            .and_then(|v| v.to_str().ok())
            .and_then(|v| v.strip_prefix("Bearer "))
            .map(str::to_owned);
        let mut inbound = request.into_inner();
        let first = tokio::time::timeout(Duration::from_secs(10), inbound.message())
            .await
            .map_err(|_| Status::deadline_exceeded("no Hello within 10 s"))??;
        let Some(NodeMessage {
            msg: Some(node_message::Msg::Hello(hello)),
        }) = first
        else {
            return Ok(refuse(
                &self.shared,
                v1::ErrorReason::Protocol,
                Status::invalid_argument("the first message of a stream must be Hello"),
            ));
        };
        if hello.protocol_version != 0 && hello.protocol_version != corridor_proto::PROTOCOL_VERSION
        {
            return Ok(refuse(
                &self.shared,
                v1::ErrorReason::Protocol,
                Status::failed_precondition(format!(
                    "protocol revision {} is not served (this server speaks {})",
                    hello.protocol_version,
                    corridor_proto::PROTOCOL_VERSION
                )),
            ));
        }
        let shared = &self.shared;
        let Some(&key) = shared.node_index.get(&hello.node_id) else {
            return Ok(refuse(
                &self.shared,
                v1::ErrorReason::UnknownNode,
                Status::not_found(format!("node `{}` is not configured", hello.node_id)),
            ));
        };
        let token = match (&bearer, hello.auth_token.is_empty()) {
            (Some(b), false) if !same_secret(b, &hello.auth_token) => {
                return Ok(refuse(
                    &self.shared,
                    v1::ErrorReason::BadCredentials,
                    Status::unauthenticated("the metadata token and the Hello token differ"),
                ));
            }
            (Some(b), _) => b.clone(),
            (None, _) => hello.auth_token.clone(),
        };
        let slot = &shared.nodes[key as usize];
        if !slot.entry.secret().matches(&token) {
            let other = shared
                .nodes
                .iter()
                .any(|n| n.entry.id != slot.entry.id && n.entry.secret().matches(&token));
            let status = if other {
                Status::permission_denied(format!(
                    "that token belongs to another node, not `{}`",
                    hello.node_id
                ))
            } else if token.is_empty() {
                Status::unauthenticated("no token (Hello.auth_token or `authorization: Bearer`)")
            } else {
                Status::unauthenticated(format!("bad token for node `{}`", hello.node_id))
            };
            return Ok(refuse(
                &self.shared,
                v1::ErrorReason::BadCredentials,
                status,
            ));
        }

        // Accepted: this stream supersedes any earlier one of the node.
        let now = crate::now_unix_ns();
        let session_id = format!("{}-{now}", hello.node_id);
        let (supersede_tx, supersede_rx) = tokio::sync::watch::channel(false);
        let contiguous = {
            let mut rt = slot.lock();
            if let Some(old) = rt.session.take() {
                let _ = old.supersede.send(true);
                rt.counters.reconnects += 1;
            } else if rt.ever_connected {
                rt.counters.reconnects += 1;
            }
            if let Some(mut d) = hello.node.clone() {
                d.node_id.clone_from(&slot.entry.id);
                if d.level_name.is_empty() {
                    d.level_name.clone_from(&slot.level_name);
                }
                rt.description = Some(d);
            }
            rt.session = Some(Session {
                id: session_id.clone(),
                since_unix_ns: now,
                peer,
                software_version: hello.software_version.clone(),
                supersede: supersede_tx,
            });
            rt.ever_connected = true;
            rt.last_seen_unix_ns = now;
            rt.clock.new_stream();
            rt.sequence.contiguous
        };
        tracing::info!(node = %hello.node_id, session = %session_id, "node connected");
        let (tx, rx) = mpsc::channel(64);
        let welcome = msg(server_message::Msg::Welcome(v1::Welcome {
            session_id: session_id.clone(),
            server_send_unix_ns: crate::now_unix_ns(),
            highest_contiguous_sequence: contiguous,
            max_list_age_ns: (shared.config.fusion.stale_after_s * 1e9) as i64,
            max_objects_per_list: shared.config.server.max_objects_per_list,
            protocol_version: corridor_proto::PROTOCOL_VERSION,
        }));
        tx.send(Ok(welcome))
            .await
            .map_err(|_| Status::cancelled("client went away"))?;
        let stream = NodeStream {
            shared: shared.clone(),
            key,
            session_id,
            tx,
        };
        tokio::spawn(stream.run(inbound, supersede_rx));
        Ok(Response::new(Box::pin(
            tokio_stream::wrappers::ReceiverStream::new(rx),
        )))
    }
}

/// The IngestError and closing status for a stream that could not be read
/// any further: a message above `server.max_message_bytes` (tonic refuses it
/// from its length prefix, before buffering it) or bytes that do not decode.
fn unreadable(status: &Status) -> (Option<v1::ServerMessage>, Status) {
    let (reason, code, text) = if status.code() == tonic::Code::OutOfRange {
        (
            v1::ErrorReason::TooLarge,
            tonic::Code::ResourceExhausted,
            format!(
                "{} (server.max_message_bytes); the stream is closed, send smaller lists",
                status.message()
            ),
        )
    } else {
        (
            v1::ErrorReason::Protocol,
            tonic::Code::InvalidArgument,
            format!(
                "the stream could not be read ({:?}: {}); it is closed",
                status.code(),
                status.message()
            ),
        )
    };
    (
        Some(error_msg(reason, text.clone(), 0)),
        Status::new(code, text),
    )
}

/// One accepted stream.
struct NodeStream {
    shared: Arc<Shared>,
    key: u32,
    session_id: String,
    tx: mpsc::Sender<Result<v1::ServerMessage, Status>>,
}

impl NodeStream {
    async fn run(
        self,
        mut inbound: Streaming<NodeMessage>,
        mut supersede: tokio::sync::watch::Receiver<bool>,
    ) {
        let mut shutdown = self.shared.shutdown.subscribe();
        let mut ack_tick = tokio::time::interval(ACK_PERIOD);
        let mut unacked = false;
        // How the stream ends: an IngestError to send first (if any), then
        // the status that closes it.
        let end: Option<(Option<v1::ServerMessage>, Status)> = loop {
            tokio::select! {
                m = inbound.message() => match m {
                    Ok(Some(m)) => {
                        if let Some(reply) = self.handle(m, &mut unacked).await {
                            if let Some(server_message::Msg::Error(e)) = &reply.msg {
                                self.shared.ingest_errors.add(e.reason);
                            }
                            if self.tx.send(Ok(reply)).await.is_err() {
                                break None;
                            }
                        }
                    }
                    Ok(None) => break None,
                    Err(status) => {
                        tracing::warn!(session = %self.session_id, "stream error: {status}");
                        break Some(unreadable(&status));
                    }
                },
                _ = ack_tick.tick() => {
                    // also while a gap waits to be given up: the ack after
                    // it carries the sequences behind it
                    let pending = self.shared.nodes[self.key as usize].lock().sequence.has_pending();
                    if unacked || pending {
                        unacked = false;
                        if self.tx.send(Ok(self.ack())).await.is_err() {
                            break None;
                        }
                    }
                }
                _ = supersede.changed() => {
                    break Some((
                        Some(error_msg(
                            v1::ErrorReason::Superseded,
                            "a newer stream of this node replaced this one",
                            0,
                        )),
                        Status::aborted("superseded by a newer stream"),
                    ));
                }
                _ = shutdown.changed() => {
                    break Some((None, Status::unavailable("the server is shutting down")));
                }
            }
        };
        if unacked {
            let _ = self.tx.send(Ok(self.ack())).await;
        }
        if let Some((last, status)) = end {
            if let Some(last) = last {
                if let Some(server_message::Msg::Error(e)) = &last.msg {
                    self.shared.ingest_errors.add(e.reason);
                }
                let _ = self.tx.send(Ok(last)).await;
            }
            let _ = self.tx.send(Err(status)).await;
        }
        let slot = &self.shared.nodes[self.key as usize];
        let mut rt = slot.lock();
        if rt.session.as_ref().is_some_and(|s| s.id == self.session_id) {
            rt.session = None;
            tracing::info!(node = %slot.entry.id, "node disconnected");
        }
        let (contiguous, seen) = (rt.sequence.contiguous, rt.last_seen_unix_ns);
        drop(rt);
        self.shared.store.node(
            &slot.entry.id,
            &slot.level_name,
            &slot.entry.description,
            seen,
            contiguous,
        );
    }

    fn ack(&self) -> v1::ServerMessage {
        let slot = &self.shared.nodes[self.key as usize];
        let mut rt = slot.lock();
        rt.sequence.advance(crate::monotonic_ns());
        msg(server_message::Msg::Ack(v1::Ack {
            highest_contiguous_sequence: rt.sequence.contiguous,
            lists_accepted: rt.counters.lists_accepted,
            lists_rejected: rt.counters.lists_rejected,
            duplicates: rt.counters.duplicates,
            gaps: rt.sequence.gaps,
        }))
    }

    async fn handle(&self, m: NodeMessage, unacked: &mut bool) -> Option<v1::ServerMessage> {
        let shared = &self.shared;
        let slot = &shared.nodes[self.key as usize];
        let now = crate::now_unix_ns();
        match m.msg {
            None | Some(node_message::Msg::Hello(_)) => Some(error_msg(
                v1::ErrorReason::Protocol,
                "expected an ObjectList or a ClockProbe (Hello only once, first)",
                0,
            )),
            Some(node_message::Msg::ClockProbe(p)) => {
                let mut rt = slot.lock();
                rt.last_seen_unix_ns = now;
                let t2 = crate::now_unix_ns();
                rt.clock.follow_server(shared.server_clock_steps.total_ns());
                let verdict = rt.clock.on_probe(
                    p.probe_id,
                    p.node_send_unix_ns,
                    now,
                    t2,
                    p.previous_node_receive_unix_ns,
                );
                rt.clock_updated_unix_ns = now;
                let best = rt.clock.best();
                drop(rt);
                if let Some(SampleVerdict::Stepped { by_ns }) = verdict {
                    tracing::warn!(
                        node = %slot.entry.id,
                        step_s = by_ns as f64 * 1e-9,
                        "the offset to the node's clock stepped (its clock or this server's was set): estimated afresh"
                    );
                }
                Some(msg(server_message::Msg::ClockSyncReply(
                    v1::ClockSyncReply {
                        probe_id: p.probe_id,
                        node_send_unix_ns: p.node_send_unix_ns,
                        server_receive_unix_ns: now,
                        server_send_unix_ns: t2,
                        estimated_offset_ns: best.map_or(0, |b| b.offset_ns),
                        offset_uncertainty_ns: best.map_or(0, |b| b.round_trip_ns / 2),
                    },
                )))
            }
            Some(node_message::Msg::ObjectList(list)) => {
                *unacked = true;
                let seq = list.sequence;
                if seq == 0 {
                    slot.lock().counters.lists_rejected += 1;
                    return Some(error_msg(
                        v1::ErrorReason::MissingField,
                        "sequence must be >= 1",
                        0,
                    ));
                }
                let (verdict, offset) = {
                    let mut rt = slot.lock();
                    rt.last_seen_unix_ns = now;
                    rt.clock.follow_server(shared.server_clock_steps.total_ns());
                    (
                        rt.sequence.observe(seq, crate::monotonic_ns()),
                        rt.clock.offset_ns(),
                    )
                };
                match verdict {
                    SeqVerdict::Duplicate => {
                        slot.lock().counters.duplicates += 1;
                        return None;
                    }
                    SeqVerdict::New { out_of_order: true } => {
                        slot.lock().counters.out_of_order += 1
                    }
                    SeqVerdict::New { .. } => {}
                }
                let cfg = &shared.config.server;
                let reject = |reason, text: String| {
                    slot.lock().counters.lists_rejected += 1;
                    Some(error_msg(reason, text, seq))
                };
                let objects = match objects_from_proto(&list, cfg.max_objects_per_list) {
                    Ok(o) => o,
                    Err(r) => return reject(r.reason, r.message),
                };
                let capture = list.node_capture_unix_ns.saturating_add(offset);
                let future_ns = (cfg.max_future_s * 1e9) as i64;
                let past_ns = (cfg.max_past_s * 1e9) as i64;
                if list.node_capture_unix_ns <= 0 {
                    return reject(
                        v1::ErrorReason::MissingField,
                        "node_capture_unix_ns must be set".into(),
                    );
                }
                if capture > now.saturating_add(future_ns) || capture < now.saturating_sub(past_ns)
                {
                    return reject(
                        v1::ErrorReason::StampOutOfRange,
                        format!(
                            "capture stamp is {:+.3} s from the server clock (after the node's clock offset); \
                             accepted: -{} s .. +{} s",
                            (capture - now) as f64 * 1e-9,
                            cfg.max_past_s,
                            cfg.max_future_s
                        ),
                    );
                }
                if list.processing_ns < 0 {
                    return reject(
                        v1::ErrorReason::OutOfBounds,
                        format!(
                            "processing_ns is {}: a duration is >= 0 (0: not measured)",
                            list.processing_ns
                        ),
                    );
                }
                let age_s = now.saturating_sub(capture) as f64 * 1e-9;
                let n_objects = objects.len() as u64;
                {
                    let mut rt = slot.lock();
                    rt.counters.lists_accepted += 1;
                    rt.counters.objects_received += n_objects;
                    rt.delay.add(age_s);
                    if list.processing_ns > 0 {
                        rt.processing.add(list.processing_ns as f64 * 1e-9);
                    }
                    rt.captured(capture, shared.server_clock_steps.total_ns());
                    if age_s > shared.config.fusion.stale_after_s {
                        rt.counters.too_late += 1;
                    }
                }
                let node_list = NodeList {
                    node: self.key,
                    capture_ns: capture,
                    objects,
                };
                if shared
                    .fusion_tx
                    .send(FusionMsg::List(node_list))
                    .await
                    .is_err()
                {
                    return Some(error_msg(
                        v1::ErrorReason::Unspecified,
                        "the server is shutting down",
                        seq,
                    ));
                }
                None
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn secrets_compare_by_value() {
        assert!(same_secret("abc", "abc"));
        assert!(!same_secret("abc", "abd") && !same_secret("abc", "abcd") && !same_secret("", "a"));
    }
}
