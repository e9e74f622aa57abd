//! Track samples packed into chunks: the storage format of the track time
//! series (`track_chunks.data`, `recent_chunks.data`).
//!
//! Rows are one blob of many samples, not a row per sample: SQLite's cost
//! goes with rows and the pages they touch, not with bytes.
//!
//! Format 1 (`track_chunks`: one track's samples): one byte `1`, then per
//! sample, little-endian and oldest first: `stamp_unix_ns: i64`,
//! `object_class: i32`, then eight `f64`: x, y, yaw, speed, yaw rate, var x,
//! var y, existence probability (76 bytes).
//!
//! Format 2 (`recent_chunks`: the samples of many tracks, one commit's):
//! one byte `2`, then per sample `track_id: u64` followed by the 76 bytes of
//! format 1.

use crate::store::Sample;

/// The format byte this code writes.
pub const FORMAT: u8 = 1;
/// Bytes per sample in format 1.
pub const SAMPLE_BYTES: usize = 8 + 4 + 8 * 8;
/// A chunk holds at most this many samples ...
pub const MAX_SAMPLES: usize = 600;
/// ... and spans at most this long (first to last stamp), so that a range
/// query knows how far before its start a chunk holding it can begin.
pub const MAX_SPAN_NS: i64 = 60_000_000_000;

/// Why a stored chunk could not be read.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ChunkError {
    #[error("empty sample chunk")]
    Empty,
    #[error("sample chunk format {0} is unknown (this build reads {FORMAT})")]
    Format(u8),
    #[error("sample chunk of {0} bytes does not hold whole samples of its format")]
    Length(usize),
}

/// Packs samples (one track's, oldest first) into a chunk.
#[must_use]
pub fn encode(samples: &[Sample]) -> Vec<u8> {
    let mut out = Vec::with_capacity(1 + samples.len() * SAMPLE_BYTES);
    out.push(FORMAT);
    for s in samples {
        put(&mut out, s);
    }
    out
}

/// Unpacks a chunk of track `track_id`, appending its samples to `out`
/// (`first_seen_unix_ns` is not stored: 0).
///
/// # Errors
/// When the bytes are not a chunk this build can read.
pub fn decode_into(track_id: u64, data: &[u8], out: &mut Vec<Sample>) -> Result<(), ChunkError> {
    let (&format, body) = data.split_first().ok_or(ChunkError::Empty)?;
    if format != FORMAT {
        return Err(ChunkError::Format(format));
    }
    if !body.len().is_multiple_of(SAMPLE_BYTES) {
        return Err(ChunkError::Length(data.len()));
    }
    out.reserve(body.len() / SAMPLE_BYTES);
    out.extend(
        body.chunks_exact(SAMPLE_BYTES)
            .map(|rec| get(track_id, rec)),
    );
    Ok(())
}

/// The format byte of tagged chunks (samples of several tracks).
pub const TAGGED_FORMAT: u8 = 2;
/// Bytes per sample in format 2.
pub const TAGGED_SAMPLE_BYTES: usize = 8 + SAMPLE_BYTES;

fn put(out: &mut Vec<u8>, s: &Sample) {
    out.extend_from_slice(&s.stamp_unix_ns.to_le_bytes());
    out.extend_from_slice(&s.object_class.to_le_bytes());
    for v in s
        .state
        .iter()
        .chain(&[s.var_x_m2, s.var_y_m2, s.existence_probability])
    {
        out.extend_from_slice(&v.to_le_bytes());
    }
}

fn get(track_id: u64, rec: &[u8]) -> Sample {
    let (stamp, rest) = rec.split_at(8);
    let (class, rest) = rest.split_at(4);
    let mut v = [0.0; 8];
    for (x, b) in v.iter_mut().zip(rest.chunks_exact(8)) {
        *x = f64::from_le_bytes(b.try_into().expect("8 bytes"));
    }
    Sample {
        track_id,
        stamp_unix_ns: i64::from_le_bytes(stamp.try_into().expect("8 bytes")),
        first_seen_unix_ns: 0,
        object_class: i32::from_le_bytes(class.try_into().expect("4 bytes")),
        state: [v[0], v[1], v[2], v[3], v[4]],
        var_x_m2: v[5],
        var_y_m2: v[6],
        existence_probability: v[7],
    }
}

/// Packs samples of any tracks, each with its track id, into a tagged chunk.
#[must_use]
pub fn encode_tagged(samples: &[Sample]) -> Vec<u8> {
    let mut out = Vec::with_capacity(1 + samples.len() * TAGGED_SAMPLE_BYTES);
    out.push(TAGGED_FORMAT);
    for s in samples {
        out.extend_from_slice(&s.track_id.to_le_bytes());
        put(&mut out, s);
    }
    out
}

/// Unpacks a tagged chunk, appending its samples (of track `only`, or all
/// with `None`) to `out` in stored order.
///
/// # Errors
/// When the bytes are not a tagged chunk this build can read.
pub fn decode_tagged_into(
    data: &[u8],
    only: Option<u64>,
    out: &mut Vec<Sample>,
) -> Result<(), ChunkError> {
    let (&format, body) = data.split_first().ok_or(ChunkError::Empty)?;
    if format != TAGGED_FORMAT {
        return Err(ChunkError::Format(format));
    }
    if !body.len().is_multiple_of(TAGGED_SAMPLE_BYTES) {
        return Err(ChunkError::Length(data.len()));
    }
    for rec in body.chunks_exact(TAGGED_SAMPLE_BYTES) {
        let (id, rec) = rec.split_at(8);
        let id = u64::from_le_bytes(id.try_into().expect("8 bytes"));
        if only.is_none_or(|o| o == id) {
            out.push(get(id, rec));
        }
    }
    Ok(())
}

/// Splits samples sorted by stamp into runs spanning at most
/// [`MAX_SPAN_NS`] (any number of samples: tagged chunks).
pub fn span_runs(samples: &[Sample]) -> impl Iterator<Item = &[Sample]> {
    runs_of(samples, usize::MAX)
}

/// Sorts samples by stamp, keeping one per stamp: of several, the last in
/// `samples` (the newer write).
pub fn sort_newest_per_stamp(samples: &mut Vec<Sample>) {
    samples.reverse();
    samples.sort_by_key(|s| s.stamp_unix_ns); // stable: the newer stays first
    samples.dedup_by_key(|s| s.stamp_unix_ns);
}

/// Splits one track's samples, sorted by stamp, into runs that each fit a
/// chunk ([`MAX_SAMPLES`], [`MAX_SPAN_NS`]).
pub fn runs(samples: &[Sample]) -> impl Iterator<Item = &[Sample]> {
    runs_of(samples, MAX_SAMPLES)
}

/// Runs of at most `max_samples` samples spanning at most [`MAX_SPAN_NS`].
fn runs_of(samples: &[Sample], max_samples: usize) -> impl Iterator<Item = &[Sample]> {
    let mut rest = samples;
    std::iter::from_fn(move || {
        let first = rest.first()?.stamp_unix_ns;
        let n = rest
            .iter()
            .take(max_samples)
            .take_while(|s| s.stamp_unix_ns.saturating_sub(first) <= MAX_SPAN_NS)
            .count();
        let (run, tail) = rest.split_at(n);
        rest = tail;
        Some(run)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(t: i64) -> Sample {
        Sample {
            track_id: 7,
            stamp_unix_ns: t,
            first_seen_unix_ns: 0,
            object_class: 2,
            state: [1.5, -2.25, 0.1, 1.2, -0.3],
            var_x_m2: 0.01,
            var_y_m2: 0.02,
            existence_probability: 0.9,
        }
    }

    #[test]
    fn samples_survive_a_round_trip_bit_for_bit() {
        let mut s: Vec<Sample> = (0..5).map(|i| sample(1_000 + i * 100_000_000)).collect();
        s[3].state[0] = f64::MIN_POSITIVE;
        s[4].object_class = -1;
        let data = encode(&s);
        assert_eq!(data.len(), 1 + 5 * SAMPLE_BYTES);
        let mut back = Vec::new();
        decode_into(7, &data, &mut back).unwrap();
        assert_eq!(back, s);
    }

    #[test]
    fn tagged_chunks_keep_each_samples_track_and_filter_by_it() {
        let mut s: Vec<Sample> = (0..6).map(|i| sample(1_000 + i * 100_000_000)).collect();
        for (i, x) in s.iter_mut().enumerate() {
            x.track_id = [7, 9, 7, u64::MAX, 9, 7][i];
        }
        let data = encode_tagged(&s);
        assert_eq!(data.len(), 1 + 6 * TAGGED_SAMPLE_BYTES);
        let mut all = Vec::new();
        decode_tagged_into(&data, None, &mut all).unwrap();
        assert_eq!(all, s);
        let mut seven = Vec::new();
        decode_tagged_into(&data, Some(7), &mut seven).unwrap();
        assert_eq!(seven, vec![s[0], s[2], s[5]]);
        assert_eq!(
            decode_tagged_into(&encode(&s), None, &mut seven),
            Err(ChunkError::Format(FORMAT))
        );
        assert_eq!(
            decode_into(7, &data, &mut seven),
            Err(ChunkError::Format(TAGGED_FORMAT))
        );
        let mut cut = data.clone();
        cut.pop();
        assert!(matches!(
            decode_tagged_into(&cut, None, &mut seven),
            Err(ChunkError::Length(_))
        ));
        // runs of at most a span, any count
        let wide: Vec<Sample> = (0..700).map(|i| sample(i * 100_000_000)).collect();
        let runs: Vec<usize> = span_runs(&wide).map(<[Sample]>::len).collect();
        assert_eq!(runs, vec![601, 99]);
    }

    #[test]
    fn bytes_that_are_not_a_chunk_are_errors() {
        let mut out = Vec::new();
        assert_eq!(decode_into(1, &[], &mut out), Err(ChunkError::Empty));
        assert_eq!(
            decode_into(1, &[9, 0], &mut out),
            Err(ChunkError::Format(9))
        );
        let mut data = encode(&[sample(1)]);
        data.pop();
        assert_eq!(
            decode_into(1, &data, &mut out),
            Err(ChunkError::Length(SAMPLE_BYTES))
        );
        assert!(out.is_empty());
        // no samples is a valid (empty) chunk
        decode_into(1, &[FORMAT], &mut out).unwrap();
        assert!(out.is_empty());
    }

    #[test]
    fn runs_respect_the_count_and_the_span() {
        // 10 Hz for 200 s: chunks of 60 s spans (601 stamps would exceed the
        // count, so the count of 600 binds first at 10 Hz)
        let s: Vec<Sample> = (0..2000).map(|i| sample(i * 100_000_000)).collect();
        let r: Vec<&[Sample]> = runs(&s).collect();
        assert_eq!(r.iter().map(|r| r.len()).sum::<usize>(), 2000);
        assert!(r.iter().all(|r| r.len() <= MAX_SAMPLES));
        assert_eq!(r[0].len(), 600);
        // 1 Hz: the span binds (61 stamps span exactly 60 s)
        let s: Vec<Sample> = (0..200).map(|i| sample(i * 1_000_000_000)).collect();
        let r: Vec<&[Sample]> = runs(&s).collect();
        assert_eq!(r[0].len(), 61);
        assert!(
            r.iter()
                .all(|r| { r.last().unwrap().stamp_unix_ns - r[0].stamp_unix_ns <= MAX_SPAN_NS })
        );
        assert_eq!(runs(&[]).count(), 0);
    }
}
