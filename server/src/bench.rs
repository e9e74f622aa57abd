//! `corridor bench server`: storage and ingest throughput on this machine,
//! on a real SQLite file and over real gRPC on loopback.

use std::time::{Duration, Instant};

use corridor_proto::v1;

use crate::config::ServerConfig;
use crate::occupancy::ClassCounts;
use crate::occupancy_minute::MINUTE_NS;
use crate::store::{OccupancyRow, Sample, Store};

/// The measured numbers.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ServerBench {
    pub samples: u64,
    pub samples_per_s: f64,
    /// Rows of one zone over 24 h at 1 Hz, how fast they were stored (in
    /// batches of 10 000), and the time of one query over all of it in
    /// 1-minute buckets (median of 9).
    pub occupancy_rows: u64,
    pub occupancy_rows_per_s: f64,
    pub occupancy_query_24h_ms: f64,
    /// (sampling rate Hz, mean time of a commit of one second of samples for
    /// each of 16 zones).
    pub occupancy_commit_us: Vec<(f64, f64)>,
    /// The same query over a range that is not whole minutes: every bucket
    /// cuts two minutes, so the samples themselves are folded.
    pub occupancy_query_24h_unaligned_ms: f64,
    pub ingest_lists: u64,
    pub objects_per_list: u32,
    pub ingest_lists_per_s: f64,
    pub ingest_objects_per_s: f64,
}

impl ServerBench {
    #[must_use]
    pub fn render(&self) -> String {
        format!(
            "storage: {} track samples in {:.0} samples/s (target >= 200000)\n\
             occupancy: {} rows stored in {:.0} rows/s; 24 h query, 1-min buckets: {:.1} ms \
             (target < 50 ms); not minute-aligned: {:.1} ms\n\
             occupancy at a server's pace, a commit of a second of 16 zones' samples: {}\n\
             ingest: {} lists x {} objects over gRPC: {:.0} lists/s = {:.0} objects/s\n",
            self.samples,
            self.samples_per_s,
            self.occupancy_rows,
            self.occupancy_rows_per_s,
            self.occupancy_query_24h_ms,
            self.occupancy_query_24h_unaligned_ms,
            self.occupancy_commit_us
                .iter()
                .map(|(hz, us)| format!("{us:.0} µs at {hz} Hz"))
                .collect::<Vec<_>>()
                .join(", "),
            self.ingest_lists,
            self.objects_per_list,
            self.ingest_lists_per_s,
            self.ingest_objects_per_s
        )
    }
}

fn err(e: impl std::fmt::Display) -> std::io::Error {
    std::io::Error::other(e.to_string())
}

/// Runs the three measurements in `dir` (a scratch folder).
///
/// # Errors
/// When the database or the server fails.
pub async fn run(
    dir: &std::path::Path,
    samples: u64,
    ingest_lists: u64,
) -> Result<ServerBench, std::io::Error> {
    // 1. Track samples: fusion-cycle-sized batches of 60, as the fusion task
    //    sends them, until the writer has committed them all.
    let store = Store::open(&dir.join("bench.db"), Duration::from_secs(365 * 86_400))
        .await
        .map_err(err)?;
    let w = store.writer();
    let t0_ns = crate::now_unix_ns();
    let per_cycle = 60_u64;
    let start = Instant::now();
    let mut k = 0;
    while k < samples {
        let batch: Vec<Sample> = (0..per_cycle.min(samples - k))
            .map(|i| Sample {
                track_id: i + 1,
                stamp_unix_ns: t0_ns + (k / per_cycle) as i64 * 100_000_000,
                first_seen_unix_ns: t0_ns,
                object_class: 2,
                state: [i as f64, 1.0, 0.5, 1.0, 0.0],
                var_x_m2: 0.01,
                var_y_m2: 0.01,
                existence_probability: 0.9,
            })
            .collect();
        k += batch.len() as u64;
        w.samples("ground", batch);
        if k % (per_cycle * 512) == 0 {
            // Keep the queue from overflowing (the fusion task would drop).
            w.flush().await.map_err(err)?;
        }
    }
    w.flush().await.map_err(err)?;
    let samples_per_s = samples as f64 / start.elapsed().as_secs_f64();

    // 2. 24 h of occupancy at 1 Hz, then the query (a dashboard's day view:
    //    whole minutes), and once more shifted off the minute.
    let day_s = 86_400_i64;
    let t0_ns = crate::occupancy_minute::minute_of(t0_ns);
    let rows: Vec<OccupancyRow> = (0..day_s)
        .map(|s| OccupancyRow {
            zone_id: "hall".into(),
            stamp_unix_ns: t0_ns + s * 1_000_000_000,
            counts: ClassCounts([0, (s % 7) as u32, (s % 3) as u32, 0]),
        })
        .collect();
    let start = Instant::now();
    for chunk in rows.chunks(10_000) {
        w.occupancy(chunk.to_vec());
    }
    w.flush().await.map_err(err)?;
    let occupancy_rows_per_s = day_s as f64 / start.elapsed().as_secs_f64();
    let mut medians = Vec::new();
    for shift_ns in [0, 500_000_000] {
        let mut times = Vec::new();
        for _ in 0..9 {
            let q = Instant::now();
            let from = t0_ns + shift_ns;
            let b = store
                .occupancy_buckets("hall", from, from + day_s * 1_000_000_000, MINUTE_NS)
                .await
                .map_err(err)?;
            times.push(q.elapsed().as_secs_f64() * 1e3);
            if b.len() != 1440 {
                return Err(err(format!("{} buckets, expected 1440", b.len())));
            }
        }
        times.sort_by(f64::total_cmp);
        medians.push(times[times.len() / 2]);
    }
    // 2b. At a server's pace: each commit (the writer commits every second)
    //     brings a second of samples for each of 16 zones, for 2 minutes of
    //     stamps, at the default 1 Hz and at 10 and 100 Hz
    //     (`storage.occupancy_period_s` 0.1 and 0.01).
    let (zones, commits) = (16_i64, 120_i64);
    let mut occupancy_commit_us = Vec::new();
    for rate_hz in [1_i64, 10, 100] {
        let start = Instant::now();
        for c in 0..commits {
            w.occupancy(
                (0..zones)
                    .flat_map(|z| {
                        (0..rate_hz).map(move |k| OccupancyRow {
                            zone_id: format!("zone-{rate_hz}-{z}"),
                            stamp_unix_ns: t0_ns + c * 1_000_000_000 + k * 1_000_000_000 / rate_hz,
                            counts: ClassCounts([0, ((c + z + k) % 5) as u32, (z % 2) as u32, 0]),
                        })
                    })
                    .collect(),
            );
            w.flush().await.map_err(err)?;
        }
        occupancy_commit_us.push((
            rate_hz as f64,
            start.elapsed().as_secs_f64() * 1e6 / commits as f64,
        ));
    }
    store.close().await;

    // 3. Ingest over gRPC: one node streams lists as fast as the server acks.
    let mut config = ServerConfig::parse(&format!(
        "[server]\ngrpc_addr = \"127.0.0.1:0\"\nhttp_addr = \"127.0.0.1:0\"\ndata_dir = \"{}\"\n\
         [[node]]\nid = \"bench\"\ntoken = \"bench-token-123\"\n",
        dir.join("ingest").display()
    ))
    .map_err(err)?;
    config.fusion.stale_after_s = 60.0;
    let server = crate::start(config).await.map_err(err)?;
    let objects_per_list = 30_u32;
    let (lists_per_s, objects_per_s) =
        ingest(server.grpc_addr, ingest_lists, objects_per_list).await?;
    server.shutdown().await.map_err(err)?;

    Ok(ServerBench {
        samples,
        samples_per_s,
        occupancy_rows: day_s as u64,
        occupancy_rows_per_s,
        occupancy_query_24h_ms: medians[0],
        occupancy_commit_us,
        occupancy_query_24h_unaligned_ms: medians[1],
        ingest_lists,
        objects_per_list,
        ingest_lists_per_s: lists_per_s,
        ingest_objects_per_s: objects_per_s,
    })
}

async fn ingest(
    addr: std::net::SocketAddr,
    lists: u64,
    objects: u32,
) -> Result<(f64, f64), std::io::Error> {
    use v1::{node_message, server_message};
    let channel = tonic::transport::Channel::from_shared(format!("http://{addr}"))
        .map_err(err)?
        .connect()
        .await
        .map_err(err)?;
    let (tx, rx) = tokio::sync::mpsc::channel(256);
    let send = |m| v1::NodeMessage { msg: Some(m) };
    tx.send(send(node_message::Msg::Hello(v1::Hello {
        node_id: "bench".into(),
        auth_token: "bench-token-123".into(),
        protocol_version: corridor_proto::PROTOCOL_VERSION,
        ..Default::default()
    })))
    .await
    .map_err(err)?;
    let mut replies = v1::edge_ingest_client::EdgeIngestClient::new(channel)
        .stream(tokio_stream::wrappers::ReceiverStream::new(rx))
        .await
        .map_err(err)?
        .into_inner();
    let object = |id: u32| v1::TrackedObject {
        id: u64::from(id),
        object_class: v1::ObjectClass::Person as i32,
        existence_probability: 0.9,
        state: Some(v1::ObjectState {
            x_m: f64::from(id) * 0.5,
            y_m: 1.0,
            yaw_rad: 0.0,
            speed_mps: 1.0,
            yaw_rate_radps: 0.0,
        }),
        covariance: Some(v1::Covariance {
            row_major: (0..25)
                .map(|k| if k % 6 == 0 { 0.01 } else { 0.0 })
                .collect(),
        }),
        ..Default::default()
    };
    let start = Instant::now();
    let producer = tokio::spawn(async move {
        for seq in 1..=lists {
            let list = v1::ObjectList {
                sequence: seq,
                node_capture_unix_ns: crate::now_unix_ns(),
                frame_id: "map".into(),
                objects: (0..objects).map(object).collect(),
                ..Default::default()
            };
            if tx
                .send(send(node_message::Msg::ObjectList(list)))
                .await
                .is_err()
            {
                break;
            }
        }
        tx
    });
    loop {
        let m = replies.message().await.map_err(err)?;
        match m.and_then(|m| m.msg) {
            Some(server_message::Msg::Ack(a)) if a.highest_contiguous_sequence >= lists => break,
            Some(server_message::Msg::Error(e)) => return Err(err(e.message)),
            Some(_) => {}
            None => return Err(err("the stream ended early")),
        }
    }
    let secs = start.elapsed().as_secs_f64();
    drop(producer.await);
    Ok((
        lists as f64 / secs,
        (lists * u64::from(objects)) as f64 / secs,
    ))
}
