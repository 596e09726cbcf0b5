//! Mocap forwarding after the hand-over (`--forward-mocap`): when fly hands an armed vehicle
//! to the autopilot (Ctrl-C's hold, a failsafe's hold or land, the sequence's land), the
//! autopilot's own hold or landing may fly on the pose fly forwards (PX4's EKF2 with
//! `EKF2_EV_CTRL` and `EKF2_HGT_REF` = vision, ArduPilot's external navigation). Stopping
//! the forwarding at the hand-over would take that position away at the moment the
//! autopilot starts to rely on it. So fly goes on forwarding, and on sending its heartbeat,
//! until the autopilot disarms, its link is lost, a second stop (Ctrl-C) comes, or
//! `[fly] forward_after_handover_s` runs out. This module owns that decision; the I/O loop
//! in [`super::run`] only asks it. Times are fly's clock [s].

/// Why the forwarding after the hand-over ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ForwardEnd {
    /// The autopilot reported itself disarmed (landed).
    Disarmed,
    /// No autopilot heartbeat for the session's `link_timeout_s`.
    LinkLost,
    /// A second stop (Ctrl-C) was asked for: the autopilot's external position stops.
    Stopped,
    /// `[fly] forward_after_handover_s` ran out.
    TimeUp,
}

impl ForwardEnd {
    /// In words, for the report.
    pub fn as_str(self) -> &'static str {
        match self {
            ForwardEnd::Disarmed => "the autopilot disarmed",
            ForwardEnd::LinkLost => "the autopilot's link was lost",
            ForwardEnd::Stopped => "stopped (a second Ctrl-C)",
            ForwardEnd::TimeUp => "forward_after_handover_s ran out",
        }
    }
}

/// The forwarding after a hand-over, while it lasts.
#[derive(Debug, Clone, Copy)]
pub struct Forwarding {
    /// When it started (the controller's end) [s].
    since: f64,
    /// When it ends at the latest [s].
    until: f64,
    /// Poses forwarded since [-].
    pub poses: u64,
}

/// What the forwarding after the hand-over did (in the fly report).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Forwarded {
    /// How long it went on [s].
    pub seconds: f64,
    /// Poses forwarded (ODOMETRY sent) [-].
    pub poses: u64,
    /// Why it ended.
    pub ended: ForwardEnd,
}

impl Forwarding {
    /// At the controller's end, time `t`: forwarding goes on when fly forwards the mocap,
    /// the vehicle was handed over armed, `limit_s` > 0 and the flight is not in lockstep
    /// (a lockstep SITL waits for a controller that is gone).
    pub fn start(
        t: f64,
        limit_s: f64,
        forward_mocap: bool,
        handed_over_armed: bool,
        lockstep: bool,
    ) -> Option<Forwarding> {
        (forward_mocap && handed_over_armed && !lockstep && limit_s > 0.0).then_some(Forwarding {
            since: t,
            until: t + limit_s,
            poses: 0,
        })
    }

    /// Whether it ends at time `t`, given the autopilot's armed flag and heartbeat age.
    pub fn check(
        &self,
        t: f64,
        armed: bool,
        heartbeat_age_s: f64,
        link_timeout_s: f64,
    ) -> Option<ForwardEnd> {
        if !armed {
            Some(ForwardEnd::Disarmed)
        } else if heartbeat_age_s > link_timeout_s {
            Some(ForwardEnd::LinkLost)
        } else if t >= self.until {
            Some(ForwardEnd::TimeUp)
        } else {
            None
        }
    }

    /// The report at time `t`, ended by `ended`.
    pub fn finish(&self, t: f64, ended: ForwardEnd) -> Forwarded {
        Forwarded {
            seconds: (t - self.since).max(0.0),
            poses: self.poses,
            ended,
        }
    }
}
