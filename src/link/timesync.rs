//! Answering an autopilot's TIMESYNC (#111) requests, sans-I/O: the time-synchronisation
//! protocol's responder side, outside lockstep (in lockstep the same requests are the
//! SITL's markers, [`super::lockstep`]).
//!
//! PX4 (v1.15, `src/lib/timesync/Timesync.cpp`) sends a request at 10 Hz of its own clock
//! (`tc1` = 0, `ts1` = its time [ns]). From each answer (`tc1` = the responder's clock
//! [ns], `ts1` echoed) whose round trip is under 10 ms it updates an estimate of the offset
//! between the two clocks; once 500 such answers have come it dates every external pose it
//! is sent (ODOMETRY `time_usec`) by that stamp plus the offset, and until then, or for
//! ever if nobody answers, by the pose's arrival. So the answer must come at once, and its
//! clock must be the one the forwarded poses are stamped on. ArduPilot answers requests
//! itself and dates external poses by its own jitter filter; answering its requests changes
//! nothing there.

use super::dialect::TIMESYNC_DATA;
use super::lockstep::to_ns;
use super::MavMessage;

/// The answer to `msg`, if it is a TIMESYNC request (`tc1` = 0), from system `sysid`,
/// component `compid`, with the responder's clock `t` [s since its start] (clamped to
/// 0 ..= ten days, NaN as 0; `tc1` never 0, which would make it a request). Addressed to
/// the requester. `None` for anything else, replies included.
pub fn answer(msg: &MavMessage, sysid: u8, compid: u8, t: f64) -> Option<MavMessage> {
    match msg {
        MavMessage::TIMESYNC(ts) if ts.tc1 == 0 => Some(MavMessage::TIMESYNC(TIMESYNC_DATA {
            tc1: to_ns(t).max(1),
            ts1: ts.ts1,
            target_system: sysid,
            target_component: compid,
        })),
        _ => None,
    }
}

/// The responder's clock `t` [s] as a pose stamp [µs] on the same clock as [`answer`]'s
/// `tc1` (the same clamp: 0 ..= ten days, NaN as 0).
pub fn stamp_us(t: f64) -> u64 {
    ((to_ns(t) + 500) / 1000) as u64
}

#[cfg(test)]
mod tests {
    use super::*;

    fn request(tc1: i64, ts1: i64) -> MavMessage {
        MavMessage::TIMESYNC(TIMESYNC_DATA {
            tc1,
            ts1,
            target_system: 0,
            target_component: 0,
        })
    }

    #[test]
    fn a_request_is_answered_with_our_clock_and_its_own_stamp() {
        let a = answer(&request(0, 38_700_000_000), 1, 1, 12.345_678).unwrap();
        let MavMessage::TIMESYNC(t) = a else {
            panic!("{a:?}")
        };
        assert_eq!(
            t.tc1, 12_345_678_000,
            "our clock in ns, whole µs like the pose stamps"
        );
        assert_eq!(t.ts1, 38_700_000_000, "the request's stamp echoed");
        assert_eq!((t.target_system, t.target_component), (1, 1));
        assert_eq!(stamp_us(12.345_678) as i64 * 1000, t.tc1);
    }

    #[test]
    fn replies_are_not_answered_and_our_stamp_is_never_a_request() {
        assert_eq!(answer(&request(5, 7), 1, 1, 1.0), None, "a reply");
        for t in [0.0, -3.0, f64::NAN] {
            let Some(MavMessage::TIMESYNC(a)) = answer(&request(0, 7), 1, 1, t) else {
                panic!()
            };
            assert_eq!(a.tc1, 1, "t = {t}: tc1 0 would read as a request");
        }
        assert_eq!(stamp_us(f64::INFINITY), 0);
        assert_eq!(stamp_us(1e30), 864_000_000_000);
    }
}
