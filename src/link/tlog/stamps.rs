//! The record timestamps of a tlog are input too: this module screens them before replay
//! rebuilds its streams (and identify its series), so that one damaged stamp can neither stretch the flight to years
//! (every loop of replay is sized by the records, but the report would be nonsense) nor
//! reorder it. Owns the plausibility rule and its counts by reason ([`StampRejects`]).
//!
//! What real tlogs look like (MAVProxy, pymavlink, QGroundControl, `slung fly`): each record
//! is stamped by its writer when it was written, in µs since the Unix epoch, so the stamps
//! in file order rise, with jitter of a few ms where several links are interleaved
//! (MAVProxy also uses the two low bits for the link number) and gaps where the link was
//! quiet: seconds, or minutes in a long log; a log that was appended to after a restart
//! jumps once, forwards or backwards. A damaged stamp (a flipped byte whose frame CRC
//! survived, an SD-card sector of garbage) is none of those: it is zero, out of any
//! plausible range, or one record (or a few) far off the trend of its neighbours.
//!
//! The rule, in file order:
//! - **zero**: stamp 0;
//! - **out of range**: outside [2001-09-09, 2100-01-01) (the reader's plausible range, in
//!   either byte order);
//! - **off trend**: above both the median of the [`SIDE`] stamps before it and the median
//!   of the [`SIDE`] stamps after it by more than [`JITTER_S`], or below both by more.
//!   An honest record lies between the two medians (the stamps rise), however sparse the
//!   log, and a gap or a restart of any size moves both medians with it, so neither is
//!   rejected; an isolated jump, of a second or of years, is. Up to `SIDE / 2` damaged
//!   stamps in a row are caught. A record with neighbours on one side only (the first
//!   and the last of the file) is judged by that side, with the wider tolerance
//!   [`EDGE_S`]: an honest first record may be followed by a gap.
//!
//! Cost: O(records · SIDE log SIDE), whatever the stamps are.

use serde::Serialize;

/// Stamps compared on each side of a record [-].
pub const SIDE: usize = 8;
/// How far a stamp may stand out of its neighbours' trend [s]: generous against the
/// interleaving of links, far below any damage that matters to a replay.
pub const JITTER_S: f64 = 2.0;
/// The tolerance at either end of the file, judged by one side only [s] (an hour: a log
/// that starts with one stray record and resumes an hour later is not credible).
pub const EDGE_S: f64 = 3600.0;

/// Plausible timestamps: the reader's range ([`crate::link::tlog`]), µs since the epoch.
const PLAUSIBLE_US: std::ops::Range<u64> = 1_000_000_000_000_000..4_102_444_800_000_000;

/// Records whose stamp was refused, by reason. Their messages are left out of the replay.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct StampRejects {
    /// Stamped 0.
    pub zero: u64,
    /// Outside [2001-09-09, 2100-01-01) in both byte orders.
    pub out_of_range: u64,
    /// Far from the trend of the neighbouring records (see the module doc).
    pub off_trend: u64,
}

impl StampRejects {
    /// All refused records.
    pub fn total(&self) -> u64 {
        self.zero + self.out_of_range + self.off_trend
    }

    /// Count one refused record.
    pub fn count(&mut self, why: Reject) {
        match why {
            Reject::Zero => self.zero += 1,
            Reject::OutOfRange => self.out_of_range += 1,
            Reject::OffTrend => self.off_trend += 1,
        }
    }
}

/// Why one stamp is refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reject {
    Zero,
    OutOfRange,
    OffTrend,
}

/// The median of `v` (sorted in place; `None` when empty).
fn median(v: &mut [u64]) -> Option<u64> {
    if v.is_empty() {
        return None;
    }
    v.sort_unstable();
    Some(v[v.len() / 2])
}

/// The verdict on each stamp of `stamps` (µs, file order): `None` to keep it.
pub fn judge(stamps: &[u64]) -> Vec<Option<Reject>> {
    let mut out: Vec<Option<Reject>> = stamps
        .iter()
        .map(|&s| match s {
            0 => Some(Reject::Zero),
            s if !PLAUSIBLE_US.contains(&s) => Some(Reject::OutOfRange),
            _ => None,
        })
        .collect();
    // The trend test runs over the stamps that are in range.
    let idx: Vec<usize> = (0..stamps.len()).filter(|&i| out[i].is_none()).collect();
    let values: Vec<u64> = idx.iter().map(|&i| stamps[i]).collect();
    for (&i, off) in idx.iter().zip(off_trend(&values)) {
        if off {
            out[i] = Some(Reject::OffTrend);
        }
    }
    out
}

/// Which of `values` (µs, in the order they were written, meant to rise) stand off the
/// trend of their neighbours: the two-sided median rule of the module doc.
pub fn off_trend(values: &[u64]) -> Vec<bool> {
    let us = |s: f64| (s * 1e6) as u64;
    let mut out = vec![false; values.len()];
    let mut buf = Vec::with_capacity(SIDE);
    for (k, &s) in values.iter().enumerate() {
        buf.clear();
        buf.extend_from_slice(&values[k.saturating_sub(SIDE)..k]);
        let before = median(&mut buf);
        buf.clear();
        buf.extend_from_slice(&values[k + 1..(k + 1 + SIDE).min(values.len())]);
        let after = median(&mut buf);
        let tol = match (before, after) {
            (Some(_), Some(_)) => us(JITTER_S),
            // A file of a few records has no trend to speak of.
            _ if values.len() <= SIDE => continue,
            (None, None) => continue,
            _ => us(EDGE_S),
        };
        let above = |m: Option<u64>| m.is_none_or(|m| s > m.saturating_add(tol));
        let below = |m: Option<u64>| m.is_none_or(|m| s < m.saturating_sub(tol));
        out[k] = (above(before) && above(after)) || (below(before) && below(after));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    const T0: u64 = 1_765_000_000_000_000; // December 2025, µs

    /// `n` stamps every `dt_us` from T0.
    fn steady(n: usize, dt_us: u64) -> Vec<u64> {
        (0..n as u64).map(|k| T0 + k * dt_us).collect()
    }

    fn rejected(v: &[Option<Reject>]) -> Vec<(usize, Reject)> {
        v.iter()
            .enumerate()
            .filter_map(|(i, r)| r.map(|r| (i, r)))
            .collect()
    }

    #[test]
    fn an_honest_log_keeps_every_stamp_dense_or_sparse_with_jitter() {
        assert!(rejected(&judge(&steady(500, 5_000))).is_empty());
        // One record a minute (a quiet heartbeat log).
        assert!(rejected(&judge(&steady(50, 60_000_000))).is_empty());
        // Interleaved links: stamps 1.5 s out of order now and then.
        let mut s = steady(600, 10_000);
        for k in (10..440).step_by(37) {
            s.swap(k, k + 150);
        }
        assert!(rejected(&judge(&s)).is_empty());
    }

    #[test]
    fn gaps_of_minutes_and_a_restart_backwards_are_kept() {
        let mut s = steady(100, 20_000);
        // A 10-minute gap, then the log goes on.
        s.extend(
            steady(100, 20_000)
                .iter()
                .map(|t| t + 600_000_000 + 2_000_000),
        );
        // Appended after a restart whose clock is an hour behind.
        s.extend(steady(100, 20_000).iter().map(|t| t - 3_600_000_000));
        assert!(rejected(&judge(&s)).is_empty());
    }

    #[test]
    fn zero_out_of_range_and_isolated_jumps_are_refused_by_reason() {
        let mut s = steady(200, 10_000);
        s[10] = 0;
        s[20] = i64::MAX as u64; // 2^63 − 1
        s[30] = T0 + 3_000_000_000_000; // a month ahead
        s[40] = T0 - 86_400_000_000 * 365 * 10; // ten years back (still in range)
        s[50] = s[49] - 3_600_000_000; // one duplicated an hour backwards
        s[60] += 5_000_000; // 5 s ahead
                            // A run of three far in the future.
        for v in &mut s[70..73] {
            *v = T0 + 86_400_000_000 * 365 * 20;
        }
        let got = rejected(&judge(&s));
        use Reject::*;
        assert_eq!(
            got,
            vec![
                (10, Zero),
                (20, OutOfRange),
                (30, OffTrend),
                (40, OffTrend),
                (50, OffTrend),
                (60, OffTrend),
                (70, OffTrend),
                (71, OffTrend),
                (72, OffTrend),
            ]
        );
    }

    #[test]
    fn the_first_and_last_records_are_judged_by_their_one_side() {
        let mut s = steady(100, 10_000);
        s[0] = T0 - 100_000_000_000;
        s[99] = T0 + 500_000_000_000;
        let got = rejected(&judge(&s));
        assert_eq!(got, vec![(0, Reject::OffTrend), (99, Reject::OffTrend)]);
        // An honest first record, then ten minutes of silence: kept.
        let mut s = steady(100, 10_000);
        s[0] = T0 - 600_000_000;
        assert!(rejected(&judge(&s)).is_empty());
        // Two records far apart: nothing to tell which is wrong; both kept.
        assert!(rejected(&judge(&[T0, T0 + 86_400_000_000])).is_empty());
    }
}
