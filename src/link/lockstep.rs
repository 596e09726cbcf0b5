//! The lockstep handshake between `slung sitl --lockstep` and `slung fly --lockstep`, on
//! plain TIMESYNC (#111) messages, sans-I/O. It owns the wire form of the two messages and
//! their checks; the SITL server and fly's I/O loop own the waiting.
//!
//! One control step of plant time goes like this:
//!
//! 1. The SITL advances its plant to `T` (a multiple of its lockstep step, 1/80 s by
//!    default) and sends everything that came due: telemetry and mocap, each stamped with the
//!    plant time at which it was true.
//! 2. It then sends the **marker**: TIMESYNC from the autopilot with `tc1` = 0 (a request)
//!    and `ts1` = `T` in nanoseconds of plant time.
//! 3. fly takes the marker as "vehicle time is now `T`, and everything of this step has
//!    arrived": it hands the step's messages to the estimator stamped `T`, runs its control
//!    ticks up to `T`, sends their setpoints (`time_boot_ms` = the tick time), and then the
//!    **reply**: TIMESYNC with `tc1` = fly's own clock [ns] (never 0) and `ts1` = the
//!    marker's `T`.
//! 4. The SITL hands everything that came before the reply to its autopilot at `T`, and
//!    advances to the next step.
//!
//! A lost datagram cannot deadlock: the SITL resends an unanswered marker every
//! [`RESEND_S`] of wall time, and fly answers a repeated marker again. Both resends are
//! copies of the first frame, sequence number included, and fly records neither, so a
//! lockstep tlog (and the losses replay counts in it) does not depend on the wall clock. If fly stays silent
//! for [`STALL_S`] (it was stopped or killed), the SITL runs on in real time, still sending
//! markers, and goes back to lockstep at the first answer. fly, if no marker comes for
//! [`STALL_S`], runs on its wall clock from the last vehicle time (so its link-loss
//! failsafes still fire), and follows the markers again when they return. Times are SI:
//! seconds of plant time in the API, nanoseconds on the wire.

use super::dialect::TIMESYNC_DATA;
use super::MavMessage;

/// Wall time after which an unanswered marker is sent again [s].
pub const RESEND_S: f64 = 0.02;
/// Wall time without an answer (SITL) or a marker (fly) after which that side runs on in
/// real time [s].
pub const STALL_S: f64 = 0.5;
/// Latest plant time a marker may carry: ten days [s] (beyond it a stamp is not a SITL's).
pub const MAX_T_S: f64 = 864_000.0;

/// The marker for plant time `t` [s] (clamped to 0 ..= [`MAX_T_S`]), broadcast (target
/// 0/0: the one peer of the link is meant).
pub fn marker(t: f64) -> MavMessage {
    MavMessage::TIMESYNC(TIMESYNC_DATA {
        tc1: 0,
        ts1: to_ns(t),
        target_system: 0,
        target_component: 0,
    })
}

/// fly's reply to the marker of plant time `t_marker_ns` [ns, as received], with fly's own
/// clock `t_fly` [s], broadcast like the marker.
pub fn reply(t_marker_ns: i64, t_fly: f64) -> MavMessage {
    MavMessage::TIMESYNC(TIMESYNC_DATA {
        tc1: to_ns(t_fly).max(1),
        ts1: t_marker_ns,
        target_system: 0,
        target_component: 0,
    })
}

/// A marker's plant time: `Some((t [s], ts1 [ns]))` for a TIMESYNC request whose `ts1` is a
/// plausible plant time (0 ..= [`MAX_T_S`]), `None` for anything else.
pub fn parse_marker(msg: &MavMessage) -> Option<(f64, i64)> {
    match msg {
        MavMessage::TIMESYNC(ts) if ts.tc1 == 0 && (0..=to_ns(MAX_T_S)).contains(&ts.ts1) => {
            Some((ts.ts1 as f64 * 1e-9, ts.ts1))
        }
        _ => None,
    }
}

/// A reply's marker time `ts1` [ns]: `Some` for a TIMESYNC with `tc1` ≠ 0, `None` otherwise.
pub fn parse_reply(msg: &MavMessage) -> Option<i64> {
    match msg {
        MavMessage::TIMESYNC(ts) if ts.tc1 != 0 => Some(ts.ts1),
        _ => None,
    }
}

/// A clock's time [s] (plant time here; fly's clock in [`super::timesync`]) → wire
/// nanoseconds, clamped to 0 ..= [`MAX_T_S`] (NaN → 0).
pub fn to_ns(t: f64) -> i64 {
    let t = if t.is_finite() { t } else { 0.0 };
    (t.clamp(0.0, MAX_T_S) * 1e9).round() as i64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_marker_round_trips_and_its_reply_names_it() {
        let m = marker(12.3875);
        let (t, ns) = parse_marker(&m).unwrap();
        assert_eq!(ns, 12_387_500_000);
        assert!((t - 12.3875).abs() < 1e-12);
        assert_eq!(parse_reply(&m), None, "a marker is not a reply");
        let r = reply(ns, 0.0);
        assert_eq!(parse_reply(&r), Some(ns));
        assert_eq!(parse_marker(&r), None, "a reply is not a marker");
    }

    #[test]
    fn absurd_marker_times_are_not_markers() {
        for ts1 in [-1, to_ns(MAX_T_S) + 1, i64::MAX, i64::MIN] {
            let m = MavMessage::TIMESYNC(TIMESYNC_DATA {
                tc1: 0,
                ts1,
                target_system: 0,
                target_component: 0,
            });
            assert_eq!(parse_marker(&m), None, "ts1 {ts1}");
        }
        assert_eq!(to_ns(f64::NAN), 0);
        assert_eq!(to_ns(-5.0), 0);
        assert_eq!(to_ns(1e30), to_ns(MAX_T_S));
    }
}
