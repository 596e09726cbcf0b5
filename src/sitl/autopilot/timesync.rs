//! PX4's requester side of the time-synchronisation protocol (TIMESYNC, #111), as the
//! SITL's PX4 personality runs it on plant time: a request every [`PERIOD_S`] (`tc1` = 0,
//! `ts1` = plant time [ns] as the lockstep markers carry it, clamped to ten days,
//! broadcast), and from each answer (`tc1` ≠ 0, `ts1` one of ours)
//! the round trip and the offset of the answering clock from the plant's. PX4 v1.15
//! (`src/lib/timesync/Timesync.cpp`, as [`crate::link::timesync`] describes it) keeps an
//! answer only if its round trip is under [`MAX_RTT_S`] and dates forwarded poses by the
//! filtered offset once [`CONVERGED_AFTER`] such answers have come. The SITL does not date
//! poses by it; it counts, so that a loopback test sees what PX4 would: whether the GCS
//! answers, how fast, and on a clock steady enough to sync to. PX4's offset filter adapts
//! its gain as it converges; here it is a plain exponential average ([`ALPHA`]), with the
//! largest jump of a kept answer from it recorded. Not run in lockstep, where the server's
//! TIMESYNC requests are its markers ([`crate::link::lockstep`]).

use crate::link::dialect::TIMESYNC_DATA;
use crate::link::lockstep::to_ns as ns;
use crate::link::MavMessage;

/// PX4's request period [s] (10 Hz of its own clock).
pub const PERIOD_S: f64 = 0.1;
/// The longest round trip of an answer PX4 keeps [s].
pub const MAX_RTT_S: f64 = 0.010;
/// Kept answers after which PX4 takes the offset as converged and dates poses by it.
pub const CONVERGED_AFTER: u64 = 500;
/// Gain of the offset's exponential average.
pub const ALPHA: f64 = 0.05;
/// Kept answers before the offset's jumps are recorded (the average settles first).
const SETTLE: u64 = 20;

/// What the requester has seen; plant seconds.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct TimesyncStats {
    /// Requests sent.
    pub requests: u64,
    /// Answers to our requests (`ts1` within the last second of plant time).
    pub answers: u64,
    /// Of those, with a round trip under [`MAX_RTT_S`]: what PX4 keeps.
    pub kept: u64,
    /// The longest round trip of any answer [s].
    pub max_rtt_s: f64,
    /// The offset, plant time minus the answering clock [s], averaged over the kept
    /// answers (`None` before the first).
    pub offset_s: Option<f64>,
    /// The largest |kept answer's offset − the average| after the first few [s]: a few
    /// ms at most from a steady clock answered at once; a clock that changes its rate or
    /// jumps shows here.
    pub max_offset_jump_s: f64,
}

/// The requester.
#[derive(Debug, Clone, Default)]
pub struct Requester {
    next_s: Option<f64>,
    stats: TimesyncStats,
}

impl Requester {
    /// The request due at plant time `t` [s], if one is.
    pub fn poll(&mut self, t: f64) -> Option<MavMessage> {
        let due = self.next_s.unwrap_or(t);
        if t + 1e-9 < due {
            return None;
        }
        // One request per period, the next a period after this one (not after a late tick
        // at once again).
        self.next_s = Some(if due + PERIOD_S <= t { t } else { due } + PERIOD_S);
        self.stats.requests += 1;
        Some(MavMessage::TIMESYNC(TIMESYNC_DATA {
            tc1: 0,
            ts1: ns(t),
            target_system: 0,
            target_component: 0,
        }))
    }

    /// An answer `tc1` [ns of the answering clock], `ts1` [ns of ours] received at plant
    /// time `t` [s]. Anything not an answer to a request of the last second is ignored
    /// (another system's request, a stale or forged echo).
    pub fn answer(&mut self, t: f64, tc1: i64, ts1: i64) {
        let now = ns(t);
        // Checked: `ts1` is any i64 off the wire (i64::MIN would overflow the difference).
        let Some(age) = now.checked_sub(ts1) else {
            return;
        };
        if tc1 == 0 || self.stats.requests == 0 || !(0..=1_000_000_000).contains(&age) {
            return;
        }
        let rtt = age as f64 * 1e-9;
        self.stats.answers += 1;
        self.stats.max_rtt_s = self.stats.max_rtt_s.max(rtt);
        if rtt >= MAX_RTT_S {
            return;
        }
        self.stats.kept += 1;
        // The answer's clock was read halfway through the round trip.
        let offset = ((ts1 as f64 + now as f64) * 0.5 - tc1 as f64) * 1e-9;
        let avg = match self.stats.offset_s {
            None => offset,
            Some(a) => {
                if self.stats.kept > SETTLE {
                    let jump = (offset - a).abs();
                    self.stats.max_offset_jump_s = self.stats.max_offset_jump_s.max(jump);
                }
                a + ALPHA * (offset - a)
            }
        };
        self.stats.offset_s = Some(avg);
    }

    /// What it has seen so far.
    pub fn stats(&self) -> TimesyncStats {
        self.stats
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn request(m: Option<MavMessage>) -> i64 {
        match m {
            Some(MavMessage::TIMESYNC(ts)) if ts.tc1 == 0 => ts.ts1,
            other => panic!("no request: {other:?}"),
        }
    }

    #[test]
    fn requests_at_10_hz_and_an_offset_from_prompt_answers() {
        let mut r = Requester::default();
        let mut sent = 0;
        // A responder whose clock reads plant time − 3 s, answering 2 ms after each request.
        for k in 0..1000 {
            let t = k as f64 * 0.001;
            if let Some(m) = r.poll(t) {
                let ts1 = request(Some(m));
                sent += 1;
                let tc1 = ts1 + 1_000_000 - 3_000_000_000;
                r.answer(ts1 as f64 * 1e-9 + 0.002, tc1, ts1);
            }
        }
        let s = r.stats();
        assert_eq!(sent, 10, "1 s at 10 Hz");
        assert_eq!((s.requests, s.answers, s.kept), (10, 10, 10));
        assert!((s.offset_s.unwrap() - 3.0).abs() < 1e-9, "{s:?}");
        assert!((s.max_rtt_s - 0.002).abs() < 1e-9);
    }

    #[test]
    fn slow_stale_and_foreign_answers_are_not_kept() {
        let mut r = Requester::default();
        r.answer(0.0, 5, 0);
        assert_eq!(r.stats().answers, 0, "no request sent yet");
        let ts1 = request(r.poll(1.0));
        // 20 ms round trip: an answer, not kept.
        r.answer(1.02, 7, ts1);
        // A request (tc1 = 0), an echo from the future, one older than a second.
        r.answer(1.03, 0, ts1);
        r.answer(1.03, 7, ts1 + 50_000_000);
        r.answer(2.5, 7, ts1);
        // Any i64 off the wire: ignored, no overflow.
        for (tc1, ts1) in [(i64::MAX, i64::MIN), (i64::MIN, i64::MAX), (-1, -1)] {
            r.answer(1.03, tc1, ts1);
        }
        let s = r.stats();
        assert_eq!((s.answers, s.kept), (1, 0), "{s:?}");
        assert_eq!(s.offset_s, None);
        assert!((s.max_rtt_s - 0.02).abs() < 1e-9);
    }
}
