//! Mapping a sender's sample stamps (mocap `time_usec`, the autopilot's `time_boot_ms`)
//! onto fly's ground clock, pure: offset = min(t_arrival − stamp), so a stamp keeps the time
//! its pose was true and transport jitter does not enter it (the smallest delay seen is the
//! best estimate of the clock offset).
//!
//! The minimum makes the map fragile against one absurd stamp: a stamp far in the future
//! would pull the offset down for good, and every later honest sample would look seconds
//! old (the estimator refuses those: the stale-mocap failsafe would follow). So a stamp
//! more than [`CLOCK_JUMP_S`] ahead of the clock is refused, and so is one more than
//! [`CLOCK_JUMP_S`] behind it, unless [`RESEAT_AFTER`] such samples come in a row, which
//! means the sender's clock really moved (or the first sample was the absurd one): then
//! the clock is re-seated on them.
//!
//! A constant transport latency cannot be told from a clock offset: the minimum folds it
//! in, and a mapped stamp lands at the sample's arrival (less jitter), not when its pose
//! was true. A sender's known smallest latency ([`ClockMap::with_latency`], `[fly]
//! mocap_latency_s`) is subtracted back, so the estimator predicts over it.

/// A stamp further than this from the mapped clock is implausible [s].
pub const CLOCK_JUMP_S: f64 = 1.0;
/// Consecutive samples behind the clock by more than [`CLOCK_JUMP_S`] that re-seat it [-].
pub const RESEAT_AFTER: u32 = 20;

/// A sample whose stamp does not fit the stream's clock.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Implausible {
    /// Stamp minus where the clock expects it (positive: ahead) [s].
    pub jump_s: f64,
}

/// Stamp → ground-clock map of one sender. See the module doc.
#[derive(Debug, Default, Clone)]
pub struct ClockMap {
    offset: Option<f64>,
    late_run: u32,
    late_min: f64,
    latency_s: f64,
}

impl ClockMap {
    /// A map for a sender whose smallest stamp-to-arrival latency is `latency_s` [s]
    /// (0 = [`ClockMap::default`]): mapped times are that much earlier.
    pub fn with_latency(latency_s: f64) -> Self {
        ClockMap {
            latency_s: if latency_s.is_finite() {
                latency_s.max(0.0)
            } else {
                0.0
            },
            ..ClockMap::default()
        }
    }

    /// Ground time [s] of a sample stamped `stamp_us` [µs] that arrived at `t_arrival` [s];
    /// `Ok(None)` for an unstamped sample (stamp 0).
    pub fn map(&mut self, stamp_us: u64, t_arrival: f64) -> Result<Option<f64>, Implausible> {
        if stamp_us == 0 {
            return Ok(None);
        }
        let s = stamp_us as f64 * 1e-6;
        let o = t_arrival - s;
        let off = match self.offset {
            None => o,
            Some(prev) if o < prev - CLOCK_JUMP_S => {
                return Err(Implausible { jump_s: prev - o });
            }
            Some(prev) if o > prev + CLOCK_JUMP_S => {
                self.late_min = if self.late_run == 0 {
                    o
                } else {
                    self.late_min.min(o)
                };
                self.late_run += 1;
                if self.late_run < RESEAT_AFTER {
                    return Err(Implausible { jump_s: prev - o });
                }
                self.late_run = 0;
                self.late_min
            }
            Some(prev) => {
                self.late_run = 0;
                prev.min(o)
            }
        };
        self.offset = Some(off);
        Ok(Some(s + off - self.latency_s))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_offset_is_the_smallest_delay_and_jitter_does_not_enter() {
        let mut c = ClockMap::default();
        // Stamps 1000 s on the sender's clock; delays 5, 3, 7 ms.
        assert!((c.map(1_000_000_000, 10.005).unwrap().unwrap() - 10.005).abs() < 1e-9);
        assert!((c.map(1_000_010_000, 10.013).unwrap().unwrap() - 10.013).abs() < 1e-9);
        let t = c.map(1_000_020_000, 10.027).unwrap().unwrap();
        assert!((t - 10.023).abs() < 1e-9, "{t}");
        assert_eq!(c.map(0, 10.03), Ok(None), "unstamped");
    }

    #[test]
    fn one_absurd_stamp_is_refused_and_does_not_poison_the_clock() {
        let mut c = ClockMap::default();
        c.map(1_000_000_000, 10.0).unwrap();
        // u64::MAX µs, and an hour ahead: refused.
        assert!(c.map(u64::MAX, 10.01).is_err());
        assert!(c.map(1_003_600_000_000, 10.02).is_err());
        // 1 µs since the sender's epoch: far behind, refused.
        assert!(c.map(1, 10.03).is_err());
        // The honest stream goes on as before.
        let t = c.map(1_000_040_000, 10.04).unwrap().unwrap();
        assert!((t - 10.04).abs() < 1e-9, "{t}");
    }

    #[test]
    fn an_absurd_first_stamp_is_outvoted_by_the_honest_stream() {
        let mut c = ClockMap::default();
        c.map(u64::MAX / 2, 0.0).unwrap();
        let mut first_ok = None;
        for k in 0..50u64 {
            let t = 0.005 * (k + 1) as f64;
            if let Ok(Some(m)) = c.map(1_000_000_000 + 5_000 * k, t) {
                first_ok.get_or_insert((k, m, t));
            }
        }
        let (k, m, t) = first_ok.expect("re-seated");
        assert_eq!(k as u32, RESEAT_AFTER - 1);
        assert!((m - t).abs() < 1e-9, "mapped {m} at arrival {t}");
    }

    #[test]
    fn a_known_latency_is_subtracted_from_every_mapped_stamp() {
        let mut plain = ClockMap::default();
        let mut known = ClockMap::with_latency(0.03);
        for k in 0..50u64 {
            let stamp = 1_000_000 + k * 5_000;
            // 30 ms latency plus up to 2 ms jitter, on a ground clock 100 s ahead.
            let arrival = 100.0 + stamp as f64 * 1e-6 + 0.03 + (k % 3) as f64 * 1e-3;
            let a = plain.map(stamp, arrival).unwrap().unwrap();
            let b = known.map(stamp, arrival).unwrap().unwrap();
            assert!((a - b - 0.03).abs() < 1e-12);
            // The true time of the pose is stamp + 100 s.
            assert!((b - (100.0 + stamp as f64 * 1e-6)).abs() < 1e-9, "{b}");
        }
    }
}
