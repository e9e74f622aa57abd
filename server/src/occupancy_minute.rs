//! One zone's occupancy over one minute as stored: the samples packed in a
//! blob (a row of `occupancy_samples`) and their rollup (a row of
//! `occupancy_1m`: sample count, min / sum / max of each class and of the
//! total). The format is the one `migrations/0004_occupancy_minutes.sql`
//! writes: per sample, in stamp order with no stamp twice, 24 bytes
//! big-endian: `stamp_unix_ns` (i64), then the counts of unknown, person, bed,
//! robot (u32).

use crate::occupancy::ClassCounts;

/// One minute, nanoseconds; rows start on whole minutes of Unix time.
pub const MINUTE_NS: i64 = 60_000_000_000;

/// Bytes of one packed sample.
pub const SAMPLE_BYTES: usize = 24;

/// One zone's counts at one instant.
pub type OccupancySample = (i64, ClassCounts);

/// Why stored occupancy could not be read.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum MinuteError {
    #[error("{len} bytes are not a whole number of {SAMPLE_BYTES}-byte samples")]
    Length { len: usize },
    #[error("not hexadecimal text at byte {at}")]
    Hex { at: usize },
}

/// The start of the minute that holds `stamp_unix_ns` (`i64::MIN` for the
/// partial minute at the start of the i64 range, whose start is below it).
#[must_use]
pub fn minute_of(stamp_unix_ns: i64) -> i64 {
    stamp_unix_ns.saturating_sub(stamp_unix_ns.rem_euclid(MINUTE_NS))
}

/// Packs samples (already in stamp order) as stored.
#[must_use]
pub fn encode(samples: &[OccupancySample]) -> Vec<u8> {
    let mut out = Vec::with_capacity(samples.len() * SAMPLE_BYTES);
    for (stamp, counts) in samples {
        out.extend_from_slice(&stamp.to_be_bytes());
        for c in counts.0 {
            out.extend_from_slice(&c.to_be_bytes());
        }
    }
    out
}

/// Appends the samples packed in `data` to `out`.
///
/// # Errors
/// When `data` is not a whole number of samples (nothing is appended then).
pub fn decode_into(data: &[u8], out: &mut Vec<OccupancySample>) -> Result<(), MinuteError> {
    if !data.len().is_multiple_of(SAMPLE_BYTES) {
        return Err(MinuteError::Length { len: data.len() });
    }
    out.reserve(data.len() / SAMPLE_BYTES);
    for s in data.chunks_exact(SAMPLE_BYTES) {
        let word = |k: usize| {
            let at = 8 + 4 * k;
            u32::from_be_bytes([s[at], s[at + 1], s[at + 2], s[at + 3]])
        };
        let stamp = i64::from_be_bytes([s[0], s[1], s[2], s[3], s[4], s[5], s[6], s[7]]);
        out.push((stamp, ClassCounts([word(0), word(1), word(2), word(3)])));
    }
    Ok(())
}

/// The bytes of SQLite's `hex()` text (upper-case digits; lower case is read
/// too). Rows come back as one such text: sqlx hands SQLite rows over one at a
/// time, and a day is 1441 rows.
///
/// # Errors
/// On a character that is not a hex digit, or an odd length.
pub fn from_hex(text: &str) -> Result<Vec<u8>, MinuteError> {
    // (a table, not a match per digit: a day is 4 MB of text)
    const BAD: u8 = 0xFF;
    const VALUE: [u8; 256] = {
        let mut t = [BAD; 256];
        let mut k = 0;
        while k < 10 {
            t[b'0' as usize + k] = k as u8;
            k += 1;
        }
        let mut k = 0;
        while k < 6 {
            t[b'A' as usize + k] = 10 + k as u8;
            t[b'a' as usize + k] = 10 + k as u8;
            k += 1;
        }
        t
    };
    let bytes = text.as_bytes();
    if !bytes.len().is_multiple_of(2) {
        return Err(MinuteError::Hex { at: bytes.len() });
    }
    let mut out = Vec::with_capacity(bytes.len() / 2);
    for (k, p) in bytes.chunks_exact(2).enumerate() {
        let (hi, lo) = (VALUE[usize::from(p[0])], VALUE[usize::from(p[1])]);
        if hi | lo == BAD {
            // (digits are below 16: only a bad one sets all the bits)
            let at = 2 * k + usize::from(hi != BAD);
            return Err(MinuteError::Hex { at });
        }
        out.push(hi << 4 | lo);
    }
    Ok(out)
}

/// `stored` with `new` merged in, in stamp order. A stamp already stored keeps
/// its stored counts, and a stamp twice in `new` keeps its first counts (as an
/// `INSERT OR IGNORE` of a row per sample did). `stored` must be in stamp
/// order without repeats (as [`encode`] output read back is).
#[must_use]
pub fn merge(stored: &[OccupancySample], mut new: Vec<OccupancySample>) -> Vec<OccupancySample> {
    new.sort_by_key(|s| s.0); // stable: the first of equal stamps stays first
    new.dedup_by_key(|s| s.0);
    if stored
        .last()
        .is_none_or(|l| new.first().is_none_or(|f| f.0 > l.0))
    {
        // the usual case: the new samples follow the stored ones
        let mut out = stored.to_vec();
        out.extend(new);
        return out;
    }
    let mut out = Vec::with_capacity(stored.len() + new.len());
    let (mut a, mut b) = (stored.iter().peekable(), new.into_iter().peekable());
    loop {
        match (a.peek(), b.peek()) {
            (Some(x), Some(y)) if x.0 < y.0 => out.extend(a.next()),
            (Some(x), Some(y)) if x.0 == y.0 => {
                out.extend(a.next());
                b.next();
            }
            (_, Some(_)) => out.extend(b.next()),
            (Some(_), None) => out.extend(a.next()),
            (None, None) => return out,
        }
    }
}

/// Sample count and min / sum / max of each class and of the total, in the
/// contract's class order then the total.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Rollup {
    pub samples: i64,
    pub stats: [[i64; 3]; 5],
}

impl Default for Rollup {
    fn default() -> Self {
        Self {
            samples: 0,
            stats: [[i64::MAX, 0, i64::MIN]; 5],
        }
    }
}

impl Rollup {
    #[must_use]
    pub fn of(samples: &[OccupancySample]) -> Self {
        let mut r = Self::default();
        for (_, c) in samples {
            r.add(*c);
        }
        r
    }

    pub fn merge(&mut self, other: &Self) {
        self.samples += other.samples;
        for (s, o) in self.stats.iter_mut().zip(&other.stats) {
            s[0] = s[0].min(o[0]);
            s[1] += o[1];
            s[2] = s[2].max(o[2]);
        }
    }

    pub fn add(&mut self, c: ClassCounts) {
        self.samples += 1;
        let values = [c.0[0], c.0[1], c.0[2], c.0[3], c.total()];
        for (s, v) in self.stats.iter_mut().zip(values) {
            let v = i64::from(v);
            s[0] = s[0].min(v);
            s[1] += v;
            s[2] = s[2].max(v);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn counts(k: u32) -> ClassCounts {
        ClassCounts([k % 2, k, u32::MAX - k, 7])
    }

    #[test]
    fn minutes_start_on_whole_minutes_before_1970_too() {
        assert_eq!(minute_of(0), 0);
        assert_eq!(minute_of(MINUTE_NS - 1), 0);
        assert_eq!(minute_of(MINUTE_NS), MINUTE_NS);
        assert_eq!(minute_of(-1), -MINUTE_NS);
        assert_eq!(minute_of(i64::MIN + 1), i64::MIN);
        assert_eq!(minute_of(i64::MAX), i64::MAX - i64::MAX % MINUTE_NS);
    }

    #[test]
    fn bad_data_is_an_error_and_appends_nothing() {
        let mut out = vec![(1, counts(1))];
        assert_eq!(
            decode_into(&[0; 25], &mut out),
            Err(MinuteError::Length { len: 25 })
        );
        assert_eq!(out.len(), 1);
        assert_eq!(from_hex("0G"), Err(MinuteError::Hex { at: 1 }));
        assert_eq!(from_hex("abc"), Err(MinuteError::Hex { at: 3 }));
        assert_eq!(from_hex("00fF7a").unwrap(), [0, 255, 122]);
    }

    #[test]
    fn the_format_is_the_one_the_migration_writes() {
        // printf('%016X%08X%08X%08X%08X', ...) for (-2, 0, 1, 4294967295, 16)
        let text = "FFFFFFFFFFFFFFFE0000000000000001FFFFFFFF00000010";
        assert_eq!(
            encode(&[(-2, ClassCounts([0, 1, u32::MAX, 16]))]),
            from_hex(text).unwrap()
        );
    }

    #[test]
    fn a_stored_stamp_keeps_its_counts_and_a_repeated_new_one_its_first() {
        let stored = [(10, counts(1)), (20, counts(2)), (30, counts(3))];
        let new = vec![
            (25, counts(9)),
            (20, counts(8)),
            (5, counts(7)),
            (25, counts(6)),
            (40, counts(5)),
        ];
        assert_eq!(
            merge(&stored, new),
            [
                (5, counts(7)),
                (10, counts(1)),
                (20, counts(2)),
                (25, counts(9)),
                (30, counts(3)),
                (40, counts(5)),
            ]
        );
        assert_eq!(merge(&[], vec![]), []);
    }

    proptest! {
        #[test]
        fn packing_round_trips_and_merging_is_a_sorted_union(
            stored in proptest::collection::btree_map(-1000_i64..1000, 0_u32..9, 0..40),
            new in proptest::collection::vec((-1000_i64..1000, 0_u32..9), 0..40),
        ) {
            let stored: Vec<OccupancySample> =
                stored.into_iter().map(|(t, k)| (t, counts(k))).collect();
            let new: Vec<OccupancySample> = new.into_iter().map(|(t, k)| (t, counts(k))).collect();
            let mut back = Vec::new();
            decode_into(&encode(&stored), &mut back).unwrap();
            prop_assert_eq!(&back, &stored);
            // the union, the stored counts first, then the first new ones
            let mut want = std::collections::BTreeMap::new();
            for &(t, c) in stored.iter().chain(&new) {
                want.entry(t).or_insert(c);
            }
            let want: Vec<OccupancySample> = want.into_iter().collect();
            prop_assert_eq!(merge(&stored, new), want);
        }
    }
}
