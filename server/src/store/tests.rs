//! Storage on real SQLite files.

use super::writer::{INSERT_SIZES, insert_chunks};
use super::*;
use crate::occupancy_minute::MINUTE_NS;

fn sample(id: u64, t: i64) -> Sample {
    Sample {
        track_id: id,
        stamp_unix_ns: t,
        first_seen_unix_ns: 1_000,
        object_class: 2,
        state: [t as f64 * 1e-9, 1.0, 0.0, 1.0, 0.0],
        var_x_m2: 0.01,
        var_y_m2: 0.02,
        existence_probability: 0.9,
    }
}

#[tokio::test]
async fn samples_and_occupancy_round_trip_through_a_real_file_and_survive_reopening() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("nested/corridor.db");
    // Stamps here are near 1970: a retention that keeps them.
    let century = Duration::from_secs(100 * 365 * 86_400);
    let store = Store::open(&path, century).await.unwrap();
    let w = store.writer();
    w.samples(
        "ground",
        (0..5).map(|k| sample(7, 1_000 + k * 100)).collect(),
    );
    w.samples("ground", vec![sample(8, 1_200)]);
    let occ = |t: i64, person: u32| OccupancyRow {
        zone_id: "hall".into(),
        stamp_unix_ns: t,
        counts: ClassCounts([0, person, 1, 0]),
    };
    w.occupancy((0..10).map(|k| occ(k * 10, k as u32)).collect());
    w.node("node-a", "ground", "", 5, 42);
    w.flush().await.unwrap();
    assert_eq!(store.counts().await.unwrap(), (2, 6, 10));
    assert_eq!(store.max_track_id().await.unwrap(), 8);
    let s = store.samples(7, 1_100, 1_300).await.unwrap();
    assert_eq!(
        s.iter().map(|s| s.stamp_unix_ns).collect::<Vec<_>>(),
        [1_100, 1_200, 1_300]
    );
    assert_eq!(s[0].var_y_m2, 0.02);
    assert_eq!(
        store.track(7).await.unwrap().unwrap(),
        (2, "ground".into(), 1_000, 1_400)
    );
    let b = store.occupancy_buckets("hall", 0, 100, 50).await.unwrap();
    assert_eq!(b.len(), 2);
    assert_eq!(b[0].samples, 5);
    assert_eq!(b[0].per_class[1], (0, 2.0, 4));
    assert_eq!(b[1].total, (6, 8.0, 10));
    assert_eq!(
        store
            .occupancy_at("hall", 55)
            .await
            .unwrap()
            .unwrap()
            .stamp_unix_ns,
        50
    );
    // Whole-minute queries read the rollups; they agree with the samples.
    let base = 600 * MINUTE_NS;
    let rows: Vec<OccupancyRow> = (0..300)
        .map(|k| OccupancyRow {
            zone_id: "hall".into(),
            stamp_unix_ns: base + k * 1_000_000_000 + 500_000_000,
            counts: ClassCounts([0, (k % 7) as u32, (k % 3) as u32, 1]),
        })
        .collect();
    // in two writes, as the server sends them
    w.occupancy(rows[..130].to_vec());
    w.occupancy(rows[130..].to_vec());
    w.flush().await.unwrap();
    let rolled = store
        .occupancy_buckets("hall", base, base + 5 * MINUTE_NS, 2 * MINUTE_NS)
        .await
        .unwrap();
    let raw = store
        .occupancy_buckets("hall", base + 1, base + 5 * MINUTE_NS + 1, 2 * MINUTE_NS)
        .await
        .unwrap();
    assert_eq!((rolled.len(), raw.len()), (3, 3));
    // (the same buckets, each starting 1 ns later)
    let shifted: Vec<OccupancyBucket> = raw
        .iter()
        .map(|b| OccupancyBucket {
            start_unix_ns: b.start_unix_ns - 1,
            ..b.clone()
        })
        .collect();
    assert_same_buckets(&rolled, &shifted);
    store.close().await;
    // Closed, the history is all in the one file: no write-ahead log is
    // left, and a copy of the file alone holds every row.
    let wal = path.with_extension("db-wal");
    assert!(!wal.exists(), "{} left after close", wal.display());
    let copy = dir.path().join("backup/corridor.db");
    std::fs::create_dir_all(copy.parent().unwrap()).unwrap();
    std::fs::copy(&path, &copy).unwrap();
    let backup = Store::open(&copy, century).await.unwrap();
    assert_eq!(backup.counts().await.unwrap(), (2, 6, 310));
    backup.close().await;

    let again = Store::open(&path, century).await.unwrap();
    assert_eq!(again.counts().await.unwrap(), (2, 6, 310));
    assert_eq!(again.node_sequences().await.unwrap()["node-a"], 42);
    again.close().await;
}

#[test]
fn inserts_use_a_few_fixed_sizes_and_cover_every_row() {
    for n in [0_usize, 1, 7, 8, 9, 511, 512, 513, 1920, 5000] {
        let items: Vec<usize> = (0..n).collect();
        let chunks: Vec<&[usize]> = insert_chunks(&items).collect();
        assert!(chunks.iter().all(|c| INSERT_SIZES.contains(&c.len())));
        assert_eq!(chunks.concat(), items, "{n}");
    }
}

async fn chunk_rows(path: &Path) -> i64 {
    let pool = SqlitePool::connect_with(options(path).read_only(true))
        .await
        .unwrap();
    let (recent, compacted) = tier_rows(&pool).await;
    pool.close().await;
    recent + compacted
}

/// Rows of (recent, compacted) chunks.
async fn tier_rows(pool: &SqlitePool) -> (i64, i64) {
    sqlx::query_as(
        "SELECT (SELECT COUNT(*) FROM recent_chunks), (SELECT COUNT(*) FROM track_chunks)",
    )
    .fetch_one(pool)
    .await
    .unwrap()
}

#[tokio::test]
async fn compaction_moves_recent_chunks_into_one_per_track_and_merges_rewritten_stamps() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("corridor.db");
    let century = Duration::from_secs(100 * 365 * 86_400);
    let opts = StoreOptions {
        retention: century,
        max_bytes: None,
        commit_interval: Duration::ZERO,
        compact_interval: Duration::from_secs(3600),
    };
    let store = Store::open_with(&path, &opts).await.unwrap();
    let w = store.writer();
    let ms = 1_000_000;
    // 20 commits of 10 cycles, two tracks.
    for c in 0..20 {
        let cycle = |k: i64| 1_000 * ms + (c * 10 + k) * 100 * ms;
        w.samples(
            "ground",
            (0..10)
                .flat_map(|k| [sample(7, cycle(k)), sample(8, cycle(k))])
                .collect(),
        );
        w.flush().await.unwrap();
    }
    assert_eq!(tier_rows(&store.read).await, (40, 0), "appended per commit");
    let before = store.samples(7, 0, i64::MAX).await.unwrap();
    assert_eq!(before.len(), 200);
    store.close().await;
    // Closing compacts: 200 samples of a track in one chunk each.
    let store = Store::open_with(&path, &opts).await.unwrap();
    assert_eq!(tier_rows(&store.read).await, (0, 2));
    assert_eq!(store.samples(7, 0, i64::MAX).await.unwrap(), before);
    assert_eq!(store.counts().await.unwrap().1, 400);
    // The wall clock steps back: stamps inside the compacted chunk are
    // written again (newer values), with new ones around them.
    let w = store.writer();
    let mut again: Vec<Sample> = (195..205)
        .map(|k| sample(7, 1_000 * ms + k * 100 * ms))
        .collect();
    for s in &mut again {
        s.state[1] = 9.0;
    }
    w.samples("ground", again);
    w.flush().await.unwrap();
    // Read before compaction: the recent write wins.
    let mid = store.samples(7, 0, i64::MAX).await.unwrap();
    assert_eq!(mid.len(), 205);
    assert_eq!(mid.iter().filter(|s| s.state[1] == 9.0).count(), 10);
    store.close().await;
    // A killed server's recent rows: written here by hand after close.
    let raw = SqlitePool::connect_with(options(&path)).await.unwrap();
    let late: Vec<Sample> = (300..310)
        .map(|k| sample(8, 1_000 * ms + k * 100 * ms))
        .collect();
    sqlx::query(
        "INSERT INTO recent_chunks (bucket, first_unix_ns, last_unix_ns, samples, data) \
         VALUES (8, ?, ?, 10, ?)",
    )
    .bind(late[0].stamp_unix_ns)
    .bind(late[9].stamp_unix_ns)
    .bind(crate::chunk::encode_tagged(&late))
    .execute(&raw)
    .await
    .unwrap();
    // ... and one this build cannot read (another format)
    sqlx::query(
        "INSERT INTO recent_chunks (bucket, first_unix_ns, last_unix_ns, samples, data) \
         VALUES (3, 0, 0, 1, x'0900')",
    )
    .execute(&raw)
    .await
    .unwrap();
    raw.close().await;
    // Opening compacts them; the unreadable row stays as it is.
    let store = Store::open_with(&path, &opts).await.unwrap();
    let (data,): (Vec<u8>,) = sqlx::query_as("SELECT data FROM recent_chunks")
        .fetch_one(&store.read)
        .await
        .unwrap();
    assert_eq!(data, vec![9, 0]);
    let after = store.samples(7, 0, i64::MAX).await.unwrap();
    assert_eq!(after, mid, "compaction changed no sample");
    assert_eq!(store.samples(8, 0, i64::MAX).await.unwrap().len(), 210);
    // A track's compacted chunks do not overlap in time.
    let spans: Vec<(i64, i64, i64)> = sqlx::query_as(
        "SELECT track_id, first_unix_ns, last_unix_ns FROM track_chunks \
         ORDER BY track_id, first_unix_ns",
    )
    .fetch_all(&store.read)
    .await
    .unwrap();
    for p in spans.windows(2) {
        assert!(p[0].0 != p[1].0 || p[0].2 < p[1].1, "{spans:?}");
    }
    assert_eq!(store.counts().await.unwrap().1, 205 + 210 + 1);
    store.close().await;
}

/// A store at `path` that keeps everything, commits every `interval`
/// and does not compact during a test.
async fn open_committing_every(path: &Path, interval: Duration) -> Store {
    Store::open_with(
        path,
        &StoreOptions {
            retention: Duration::from_secs(100 * 365 * 86_400),
            max_bytes: None,
            commit_interval: interval,
            compact_interval: Duration::from_secs(3600),
        },
    )
    .await
    .unwrap()
}

#[tokio::test]
async fn a_backlog_is_written_in_bounded_transactions_and_loses_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("corridor.db");
    let store = open_committing_every(&path, Duration::from_secs(5)).await;
    let w = store.writer();
    // 2.5 × MAX_SAMPLES_PER_COMMIT samples queued at once, inside one
    // commit interval, in cycles of 256 tracks (four per recent bucket),
    // two levels: the writer takes at most one cap's worth per
    // transaction, so three commits, 64 recent rows each.
    let tracks = 256_u64;
    let cycles = (MAX_SAMPLES_PER_COMMIT as u64 * 5 / 2).div_ceil(tracks);
    for k in 0..cycles {
        let level = if k % 2 == 0 { "ground" } else { "first" };
        w.samples(
            level,
            (0..tracks)
                .map(|id| sample(id + 1, 1_000_000 + k as i64 * 100_000_000))
                .collect(),
        );
    }
    w.flush().await.unwrap();
    assert_eq!(w.dropped(), 0);
    let (recent, _) = tier_rows(&store.read).await;
    assert_eq!(recent, 3 * RECENT_BUCKETS as i64, "three transactions");
    assert_eq!(store.counts().await.unwrap().0, tracks);
    assert_eq!(store.counts().await.unwrap().1, cycles * tracks);
    let one = store.samples(5, 0, i64::MAX).await.unwrap();
    assert_eq!(one.len() as u64, cycles);
    assert_eq!(store.track(6).await.unwrap().unwrap().1, "ground");
    store.close().await;
}

#[tokio::test]
async fn a_commit_interval_packs_cycles_into_one_chunk_and_ranges_cut_through_chunks() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("corridor.db");
    let store = open_committing_every(&path, Duration::from_millis(400)).await;
    let w = store.writer();
    let ms = 1_000_000;
    // Three fusion cycles 100 ms apart, well inside one interval (the
    // writer's first commit waits a whole interval after the open).
    for k in 0..3 {
        w.samples("ground", vec![sample(7, 1_000 * ms + k * 100 * ms)]);
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    w.flush().await.unwrap();
    assert_eq!(chunk_rows(&path).await, 1, "one commit, one chunk");
    // 0.7 s later: the track's row is not rewritten (TRACK_ROW_STALE_NS),
    // its last stamp comes from the newest chunk.
    w.samples("ground", vec![sample(7, 1_900 * ms)]);
    w.flush().await.unwrap();
    assert_eq!(
        store.track(7).await.unwrap().unwrap(),
        (2, "ground".into(), 1_000, 1_900 * ms)
    );
    let (row_last,): (i64,) = sqlx::query_as("SELECT last_seen_unix_ns FROM tracks WHERE id = 7")
        .fetch_one(&store.read)
        .await
        .unwrap();
    assert_eq!(row_last, 1_200 * ms, "the row was not rewritten");
    // 70 s of 10 Hz in one go: more than one chunk's span.
    w.samples(
        "ground",
        (0..700)
            .map(|k| sample(7, 2_000 * ms + k * 100 * ms))
            .collect(),
    );
    // A stamp written again (a later commit) is one sample, the newer.
    let mut again = sample(7, 2_000 * ms + 650 * 100 * ms);
    again.state[1] = 5.0;
    w.flush().await.unwrap();
    w.samples("ground", vec![again]);
    w.flush().await.unwrap();
    assert!(chunk_rows(&path).await >= 3);
    assert_eq!(store.counts().await.unwrap().1, 3 + 1 + 700 + 1);
    // A range that starts inside the second chunk and ends before the last.
    let from = 2_000 * ms + 645 * 100 * ms;
    let got = store.samples(7, from, from + 9 * 100 * ms).await.unwrap();
    assert_eq!(
        got.iter().map(|s| s.stamp_unix_ns).collect::<Vec<_>>(),
        (645..655)
            .map(|k| 2_000 * ms + k * 100 * ms)
            .collect::<Vec<_>>()
    );
    assert_eq!(got.iter().filter(|s| s.state[1] == 5.0).count(), 1);
    // The whole history, across both writes.
    let all = store.samples(7, 0, i64::MAX).await.unwrap();
    assert_eq!(all.len(), 704);
    assert!(
        all.windows(2)
            .all(|p| p[0].stamp_unix_ns < p[1].stamp_unix_ns)
    );
    assert!(store.samples(7, 0, 999 * ms).await.unwrap().is_empty());
    store.close().await;
}

#[tokio::test]
async fn samples_of_a_revision_1_database_are_converted_to_chunks() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("corridor.db");
    let century = Duration::from_secs(100 * 365 * 86_400);
    Store::open(&path, century).await.unwrap().close().await;
    // Put back revision 1's table with rows in it, as an old server left it.
    {
        let pool = SqlitePool::connect_with(options(&path)).await.unwrap();
        let create = include_str!("../../../migrations/0001_init.sql");
        let start = create.find("CREATE TABLE track_samples").unwrap();
        let end = start + create[start..].find(';').unwrap();
        sqlx::query(&create[start..=end])
            .execute(&pool)
            .await
            .unwrap();
        for (id, t) in [(3_i64, 10_i64), (3, 20), (4, 15), (3, 30)] {
            sqlx::query(
                "INSERT INTO track_samples VALUES (?, ?, 1, ?, 2.0, 0.5, 1.0, 0.1, 0.04, 0.05, 0.8)",
            )
            .bind(id)
            .bind(t)
            .bind(t as f64)
            .execute(&pool)
            .await
            .unwrap();
        }
        pool.close().await;
    }
    let store = Store::open(&path, century).await.unwrap();
    let s = store.samples(3, 0, 100).await.unwrap();
    assert_eq!(
        s.iter()
            .map(|s| (s.stamp_unix_ns, s.state[0]))
            .collect::<Vec<_>>(),
        [(10, 10.0), (20, 20.0), (30, 30.0)]
    );
    assert_eq!((s[0].object_class, s[0].var_y_m2), (1, 0.05));
    assert_eq!(store.samples(4, 0, 100).await.unwrap().len(), 1);
    assert_eq!(chunk_rows(&path).await, 2);
    store.close().await;
    // The old table is gone; opening again converts nothing twice.
    let store = Store::open(&path, century).await.unwrap();
    assert_eq!(store.counts().await.unwrap().1, 4);
    let (tables,): (i64,) =
        sqlx::query_as("SELECT COUNT(*) FROM sqlite_master WHERE name = 'track_samples'")
            .fetch_one(&store.read)
            .await
            .unwrap();
    assert_eq!(tables, 0);
    store.close().await;
}

/// A store on a fresh file in a temporary folder (kept while the folder
/// lives), with a retention that keeps stamps near 1970.
async fn scratch_store() -> (tempfile::TempDir, Store) {
    let dir = tempfile::tempdir().unwrap();
    let century = Duration::from_secs(100 * 365 * 86_400);
    let store = Store::open(&dir.path().join("corridor.db"), century)
        .await
        .unwrap();
    (dir, store)
}

/// Occupancy statistics of `samples` in `bucket_ns` slices of `[from, to)`,
/// computed the obvious way.
fn buckets_of(
    samples: &std::collections::BTreeMap<i64, ClassCounts>,
    from: i64,
    to: i64,
    bucket_ns: i64,
) -> Vec<OccupancyBucket> {
    let mut by_bucket: std::collections::BTreeMap<i64, Vec<ClassCounts>> =
        std::collections::BTreeMap::new();
    for (&t, &c) in samples.range(from..to) {
        by_bucket.entry((t - from) / bucket_ns).or_default().push(c);
    }
    by_bucket
        .into_iter()
        .map(|(b, cs)| {
            let stat = |f: &dyn Fn(&ClassCounts) -> u32| {
                let v: Vec<u32> = cs.iter().map(f).collect();
                let mean = v.iter().map(|&x| f64::from(x)).sum::<f64>() / v.len() as f64;
                (*v.iter().min().unwrap(), mean, *v.iter().max().unwrap())
            };
            OccupancyBucket {
                start_unix_ns: from + b * bucket_ns,
                samples: cs.len() as u32,
                per_class: [
                    stat(&|c| c.0[0]),
                    stat(&|c| c.0[1]),
                    stat(&|c| c.0[2]),
                    stat(&|c| c.0[3]),
                ],
                total: stat(&|c| c.total()),
            }
        })
        .collect()
}

/// The same buckets, means to rounding.
fn assert_same_buckets(got: &[OccupancyBucket], expected: &[OccupancyBucket]) {
    assert_eq!(got.len(), expected.len());
    for (a, b) in got.iter().zip(expected) {
        assert_eq!((a.start_unix_ns, a.samples), (b.start_unix_ns, b.samples));
        for (x, y) in a
            .per_class
            .iter()
            .chain([&a.total])
            .zip(b.per_class.iter().chain([&b.total]))
        {
            assert_eq!((x.0, x.2), (y.0, y.2), "{a:?} {b:?}");
            assert!((x.1 - y.1).abs() < 1e-9, "{a:?} {b:?}");
        }
    }
}

#[tokio::test]
async fn occupancy_over_any_range_is_what_the_samples_say_whatever_order_they_came_in() {
    let (_dir, store) = scratch_store().await;
    let w = store.writer();
    let base = 1_000 * MINUTE_NS;
    let s = 1_000_000_000_i64;
    let counts = |k: i64| ClassCounts([(k % 2) as u32, (k % 7) as u32, (k % 3) as u32, 1]);
    let row = |t: i64, c: ClassCounts| OccupancyRow {
        zone_id: "hall".into(),
        stamp_unix_ns: t,
        counts: c,
    };
    // What a server sends: one sample a second, a commit at a time, for
    // 5 minutes, then what a clock stepped back writes (earlier stamps,
    // some already stored), a repeated stamp inside a batch, and a
    // zone beside it.
    let mut want = std::collections::BTreeMap::new();
    for commit in 0..30_i64 {
        let rows: Vec<OccupancyRow> = (0..10)
            .map(|k| {
                let t = base + (commit * 10 + k) * s + 250_000_000;
                want.insert(t, counts(t / s));
                row(t, counts(t / s))
            })
            .collect();
        w.occupancy(rows);
        w.occupancy(vec![OccupancyRow {
            zone_id: "ward".into(),
            ..row(base + commit * s, counts(99))
        }]);
        w.flush().await.unwrap();
    }
    let stepped: Vec<OccupancyRow> = (0..90)
        .map(|k| {
            row(
                base + 20 * s + k * 2 * s + (k % 2) * 250_000_000,
                counts(1000 + k),
            )
        })
        .chain([row(base + 5 * s, counts(77)), row(base + 5 * s, counts(78))])
        .collect();
    for r in &stepped {
        want.entry(r.stamp_unix_ns).or_insert(r.counts);
    }
    w.occupancy(stepped);
    w.flush().await.unwrap();
    assert_eq!(want[&(base + 5 * s)], counts(77));
    assert_eq!(store.counts().await.unwrap().2, want.len() as u64 + 30);
    // Ranges and buckets on and off whole minutes, and a bucket wider
    // than the range.
    for (from, to, bucket) in [
        (base, base + 5 * MINUTE_NS, MINUTE_NS),
        (base, base + 6 * MINUTE_NS, 2 * MINUTE_NS),
        (base + 1, base + 5 * MINUTE_NS + 1, MINUTE_NS),
        (base - MINUTE_NS + 17 * s, base + 4 * MINUTE_NS, 7 * s),
        (base + 59 * s, base + 61 * s, s),
        (base + 30 * s, base + 31 * s, 3_600 * s),
        (base + 7 * MINUTE_NS, base + 8 * MINUTE_NS + 5, s),
    ] {
        let got = store
            .occupancy_buckets("hall", from, to, bucket)
            .await
            .unwrap();
        assert_same_buckets(&got, &buckets_of(&want, from, to, bucket));
    }
    // The newest sample at or before an instant, across a minute's start.
    for at in [
        base - 1,
        base + 250_000_000,
        base + MINUTE_NS,
        base + MINUTE_NS + 250_000_000 - 1,
        base + 2 * MINUTE_NS + 500_000_000,
        // (its minute holds only later samples)
        base + 4 * MINUTE_NS + 100_000_000,
        base + 99 * MINUTE_NS,
    ] {
        let got = store.occupancy_at("hall", at).await.unwrap();
        let expected = want.range(..=at).next_back();
        assert_eq!(
            got.map(|r| (r.stamp_unix_ns, r.counts)),
            expected.map(|(&t, &c)| (t, c)),
            "at {at}"
        );
    }
    store.close().await;
}

#[tokio::test]
async fn ranges_at_the_ends_of_time_neither_panic_nor_lose_samples() {
    let (_dir, store) = scratch_store().await;
    let w = store.writer();
    let t = 1_000 * MINUTE_NS + 5;
    w.occupancy(vec![OccupancyRow {
        zone_id: "hall".into(),
        stamp_unix_ns: t,
        counts: ClassCounts([0, 2, 0, 0]),
    }]);
    w.flush().await.unwrap();
    let whole_minutes_from = i64::MIN - i64::MIN % MINUTE_NS;
    for (from, to, bucket) in [
        (i64::MIN, i64::MAX, i64::MAX),
        (i64::MIN + 1, i64::MAX, i64::MAX / 2),
        (whole_minutes_from, 0, MINUTE_NS * (i64::MAX / MINUTE_NS)),
        (
            whole_minutes_from,
            i64::MAX - i64::MAX % MINUTE_NS,
            MINUTE_NS,
        ),
    ] {
        let b = store
            .occupancy_buckets("hall", from, to, bucket)
            .await
            .unwrap();
        let want: Vec<u32> = if (from..to).contains(&t) {
            vec![1]
        } else {
            vec![]
        };
        assert_eq!(
            b.iter().map(|b| b.samples).collect::<Vec<_>>(),
            want,
            "{from} {to}"
        );
        for b in &b {
            assert!(
                b.start_unix_ns <= t
                    && (i128::from(t) - i128::from(b.start_unix_ns)) < i128::from(bucket)
            );
        }
    }
    for (at, want) in [(i64::MIN, None), (i64::MAX, Some(t))] {
        let got = store.occupancy_at("hall", at).await.unwrap();
        assert_eq!(got.map(|r| r.stamp_unix_ns), want);
    }
    store.close().await;
}

#[tokio::test]
async fn a_range_of_more_minutes_than_one_query_reads_loses_none() {
    let (_dir, store) = scratch_store().await;
    let w = store.writer();
    let base = 1_000 * MINUTE_NS;
    // Two samples a minute for 3000 minutes: three queries' worth of rows.
    let mut want = std::collections::BTreeMap::new();
    let rows: Vec<OccupancyRow> = (0..6000_i64)
        .map(|k| {
            let t = base + k * MINUTE_NS / 2 + 7;
            want.insert(t, ClassCounts([0, (k % 5) as u32, 0, 0]));
            OccupancyRow {
                zone_id: "hall".into(),
                stamp_unix_ns: t,
                counts: want[&t],
            }
        })
        .collect();
    w.occupancy(rows);
    w.flush().await.unwrap();
    let (from, to, bucket) = (base + 3, base + 3000 * MINUTE_NS, 7 * MINUTE_NS);
    let got = store
        .occupancy_buckets("hall", from, to, bucket)
        .await
        .unwrap();
    assert_same_buckets(&got, &buckets_of(&want, from, to, bucket));
    assert_eq!(got.iter().map(|b| b.samples).sum::<u32>(), 6000);
    store.close().await;
}

#[tokio::test]
async fn occupancy_of_a_revision_3_database_moves_into_its_minutes() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("corridor.db");
    let century = Duration::from_secs(100 * 365 * 86_400);
    let base = 1_000 * MINUTE_NS;
    let s = 1_000_000_000_i64;
    // A database as revision 3 left it: a row per sample, and rollups
    // that counted a sample twice (its writer rolled up what INSERT OR
    // IGNORE had dropped).
    {
        let pool = SqlitePool::connect_with(options(&path)).await.unwrap();
        Migrator::new(Embedded(&MIGRATIONS[..3]))
            .await
            .unwrap()
            .run(&pool)
            .await
            .unwrap();
        for k in 0..150_i64 {
            sqlx::query("INSERT INTO occupancy VALUES (?, ?, ?, ?, ?, ?)")
                .bind(if k % 3 == 0 { "ward" } else { "hall" })
                .bind(base + k * s)
                .bind(k % 2)
                .bind(k % 7)
                .bind(k % 3)
                .bind(4_000_000_000_i64 * (k % 2))
                .execute(&pool)
                .await
                .unwrap();
        }
        sqlx::query(
            "INSERT INTO occupancy_1m VALUES ('hall', ?, 999, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)",
        )
        .bind(base)
        .execute(&pool)
        .await
        .unwrap();
        pool.close().await;
    }
    let store = Store::open(&path, century).await.unwrap();
    let mut want = std::collections::BTreeMap::new();
    for k in (0..150_i64).filter(|k| k % 3 != 0) {
        want.insert(
            base + k * s,
            ClassCounts([
                (k % 2) as u32,
                (k % 7) as u32,
                (k % 3) as u32,
                4_000_000_000 * (k % 2) as u32,
            ]),
        );
    }
    assert_eq!(store.counts().await.unwrap().2, 150);
    for (from, to, bucket) in [
        (base, base + 3 * MINUTE_NS, MINUTE_NS),
        (base + 1, base + 3 * MINUTE_NS, 13 * s),
    ] {
        let got = store
            .occupancy_buckets("hall", from, to, bucket)
            .await
            .unwrap();
        assert_same_buckets(&got, &buckets_of(&want, from, to, bucket));
    }
    let at = store.occupancy_at("ward", base + 100 * s).await.unwrap();
    assert_eq!(at.map(|r| r.stamp_unix_ns), Some(base + 99 * s));
    let (tables,): (i64,) =
        sqlx::query_as("SELECT COUNT(*) FROM sqlite_master WHERE name = 'occupancy'")
            .fetch_one(&store.read)
            .await
            .unwrap();
    assert_eq!(tables, 0);
    // New samples join the converted minutes.
    let w = store.writer();
    w.occupancy(vec![OccupancyRow {
        zone_id: "hall".into(),
        stamp_unix_ns: base + 150 * s,
        counts: ClassCounts([0, 9, 0, 0]),
    }]);
    w.flush().await.unwrap();
    let b = store
        .occupancy_buckets(
            "hall",
            base + 2 * MINUTE_NS,
            base + 3 * MINUTE_NS,
            MINUTE_NS,
        )
        .await
        .unwrap();
    assert_eq!((b[0].samples, b[0].per_class[1].2), (21, 9));
    store.close().await;
}

#[tokio::test]
async fn retention_removes_old_rows_at_open() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("corridor.db");
    let store = Store::open(&path, Duration::from_secs(3600)).await.unwrap();
    let now = crate::now_unix_ns();
    let w = store.writer();
    let old = now - 2 * 3_600_000_000_000;
    w.samples("ground", vec![sample(1, old), sample(2, now)]);
    // Occupancy goes a minute at a time, once all of the minute is old.
    w.occupancy(
        [old, now - 3_600_000_000_000 - MINUTE_NS, now]
            .into_iter()
            .map(|t| OccupancyRow {
                zone_id: "hall".into(),
                stamp_unix_ns: t,
                counts: ClassCounts([0, 1, 0, 0]),
            })
            .collect(),
    );
    w.flush().await.unwrap();
    store.close().await;
    let store = Store::open(&path, Duration::from_secs(3600)).await.unwrap();
    // the sweep runs as the writer starts
    store.writer().flush().await.unwrap();
    assert_eq!(store.counts().await.unwrap(), (1, 1, 1));
    store.close().await;
}

#[tokio::test]
async fn an_unwritable_folder_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("file");
    std::fs::write(&file, b"x").unwrap();
    let e = Store::open(&file.join("db"), Duration::from_secs(1))
        .await
        .unwrap_err()
        .to_string();
    assert!(e.contains("file"), "{e}");
}
