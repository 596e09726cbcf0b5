//! `slung fly`'s allow-lists (issue 8), pure: which received messages the I/O loop may use,
//! and the counters of those it refused, by reason. Vehicle state (HEARTBEAT, ATTITUDE,
//! LOCAL_POSITION_NED, ACKs, parameters, the autopilot's ODOMETRY) is taken only from the
//! discovered autopilot's system id; mocap poses (ATT_POS_MOCAP, ODOMETRY,
//! VISION_POSITION_ESTIMATE) only from `[fly] mocap_system_id` with the vehicle's or the
//! load's component id; and everything only from the link's pinned address (the vehicle's
//! on the vehicle link, the first sender on a separate mocap link). Messages whose fields
//! fail validation (NaN, infinity, out of range) and mocap samples with implausible
//! timestamps are counted too. Signing rejections are the links' ([`LinkStats`]).

use crate::link::conn::LinkStats;
use crate::link::messages::Inbound;
use serde::Serialize;

/// Why a received message was not used.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reject {
    /// From an address other than the link's pinned peer.
    Unpinned,
    /// A pose (mocap, odometry, vision) from ids other than the configured mocap body ids
    /// (and, for ODOMETRY, other than the autopilot's).
    MocapSender,
    /// Vehicle state from a system other than the discovered autopilot: on a routed link
    /// (a payload's own autopilot, a second GCS) that is ordinary traffic, counted but not
    /// warned about.
    VehicleSender,
    /// A COMMAND_ACK or PARAM_VALUE from a system other than the autopilot: answers to
    /// commands fly sends only to the autopilot, so someone else is answering for it.
    ForeignReply,
    /// Fields that fail validation (NaN, infinity, out of range, bad enum).
    InvalidFields,
    /// A mocap timestamp that jumps ahead of the stream's clock (see `fly::run`'s clock map).
    ImplausibleTime,
    /// A payload's GLOBAL_POSITION_INT before the autopilot's local origin is known (no
    /// GPS_GLOBAL_ORIGIN or HOME_POSITION yet): it cannot be put into the local frame.
    NoOrigin,
}

impl Reject {
    /// The reason in words, for the log.
    pub fn as_str(self) -> &'static str {
        match self {
            Reject::Unpinned => "frame from an address other than the pinned peer",
            Reject::MocapSender => "pose from a sender other than the configured mocap ids",
            Reject::VehicleSender => "vehicle message from a system other than the autopilot",
            Reject::ForeignReply => {
                "COMMAND_ACK or PARAM_VALUE from a system other than the autopilot"
            }
            Reject::InvalidFields => "message with invalid fields (NaN, infinity, out of range)",
            Reject::ImplausibleTime => "mocap sample with an implausible timestamp",
            Reject::NoOrigin => {
                "payload position before the autopilot's local origin is known (no GPS_GLOBAL_ORIGIN or HOME_POSITION yet)"
            }
        }
    }
}

/// Messages refused by `fly`, by reason (a snapshot in [`super::run::FlyReport`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct Rejections {
    /// Valid frames from an address other than the link's pinned peer.
    pub unpinned: u64,
    /// Poses from ids other than the configured mocap ids.
    pub mocap_sender: u64,
    /// Vehicle messages from a system other than the discovered autopilot (routed traffic:
    /// counted, not warned about).
    pub vehicle_sender: u64,
    /// COMMAND_ACK / PARAM_VALUE from a system other than the discovered autopilot.
    pub foreign_reply: u64,
    /// Messages whose fields failed validation.
    pub invalid_fields: u64,
    /// Mocap samples with a timestamp jumping ahead of the stream's clock.
    pub implausible_time: u64,
    /// Payload positions before the autopilot's local origin was known.
    pub no_origin: u64,
    /// Unsigned frames refused by the signing policy (all links).
    pub unsigned: u64,
    /// Signed frames with a wrong signature (all links).
    pub bad_signature: u64,
    /// Signed frames refused as replays (all links).
    pub replayed: u64,
    /// Not a rejection: frames that arrived before the vehicle link had pinned the
    /// autopilot (its first HEARTBEAT; PX4 streams ~100 messages a second before it).
    /// Not used, and in none of the sums above.
    pub before_heartbeat: u64,
}

impl Rejections {
    /// Count one rejection.
    pub fn count(&mut self, why: Reject) {
        let c = match why {
            Reject::Unpinned => &mut self.unpinned,
            Reject::MocapSender => &mut self.mocap_sender,
            Reject::VehicleSender => &mut self.vehicle_sender,
            Reject::ForeignReply => &mut self.foreign_reply,
            Reject::InvalidFields => &mut self.invalid_fields,
            Reject::ImplausibleTime => &mut self.implausible_time,
            Reject::NoOrigin => &mut self.no_origin,
        };
        *c += 1;
    }

    /// Copy the signing counters of the links.
    pub fn with_links<'a>(mut self, links: impl IntoIterator<Item = &'a LinkStats>) -> Self {
        let (mut u, mut b, mut r) = (0, 0, 0);
        for s in links {
            u += s.unsigned_rejected;
            b += s.bad_signature;
            r += s.replayed;
        }
        self.unsigned = u;
        self.bad_signature = b;
        self.replayed = r;
        self
    }

    /// Every counter with its reason in words.
    pub fn by_reason(&self) -> [(&'static str, u64); 10] {
        [
            (Reject::VehicleSender.as_str(), self.vehicle_sender),
            (Reject::Unpinned.as_str(), self.unpinned),
            (Reject::MocapSender.as_str(), self.mocap_sender),
            (Reject::ForeignReply.as_str(), self.foreign_reply),
            (Reject::InvalidFields.as_str(), self.invalid_fields),
            (Reject::ImplausibleTime.as_str(), self.implausible_time),
            (Reject::NoOrigin.as_str(), self.no_origin),
            ("unsigned frame (signing on)", self.unsigned),
            ("frame with a bad signature", self.bad_signature),
            ("replayed signed frame (old timestamp)", self.replayed),
        ]
    }

    /// The counters that are warned about (the rate-limited log): all but the routed
    /// traffic of other systems on the vehicle link ([`Reject::VehicleSender`]), which is
    /// normal there and logged once per system instead.
    pub fn warned(&self) -> impl Iterator<Item = (&'static str, u64)> {
        self.by_reason().into_iter().skip(1)
    }

    /// Sum of all counters.
    pub fn total(&self) -> u64 {
        self.by_reason().iter().map(|(_, n)| n).sum()
    }

    /// One line for the end-of-run summary.
    pub fn summary(&self) -> String {
        format!(
            "rejected: {} unpinned address, {} wrong mocap sender, {} from other systems (routed), {} foreign replies, {} invalid fields, {} implausible mocap time, {} unsigned, {} bad signature, {} replayed",
            self.unpinned,
            self.mocap_sender,
            self.vehicle_sender,
            self.foreign_reply,
            self.invalid_fields,
            self.implausible_time,
            self.unsigned,
            self.bad_signature,
            self.replayed
        ) + &if self.before_heartbeat > 0 {
            format!(
                "; not used: {} before the autopilot's first heartbeat",
                self.before_heartbeat
            )
        } else {
            String::new()
        }
    }
}

/// The ids the allow-lists use.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct AllowList {
    /// `[fly] mocap_system_id`.
    pub mocap_system: u8,
    /// `[fly] vehicle_component_id`.
    pub vehicle_component: u8,
    /// `[fly] load_component_id`.
    pub load_component: u8,
    /// The discovered autopilot's system id (`None` before its first heartbeat).
    pub autopilot_system: Option<u8>,
    /// `[fly] payload_system_id`, with `load_source = "payload"`: its GLOBAL_POSITION_INT.
    pub payload_system: Option<u8>,
}

/// Whether a decoded message from `sysid` (header) passes the id allow-lists; `Err` says
/// why not. Messages that are merely unused (e.g. before the autopilot is discovered, or
/// other messages from the mocap system) pass: the I/O loop ignores them.
pub fn screen(allow: &AllowList, sysid: u8, msg: &Inbound) -> Result<(), Reject> {
    let mocap_body = |s: u8, c: u8| {
        s == allow.mocap_system && (c == allow.vehicle_component || c == allow.load_component)
    };
    let from_autopilot = allow.autopilot_system == Some(sysid);
    match msg {
        Inbound::Mocap(m) if mocap_body(m.sysid, m.compid) => Ok(()),
        Inbound::Mocap(_) => Err(Reject::MocapSender),
        // The autopilot's own ODOMETRY (used with `vehicle_source = autopilot`); before the
        // autopilot is discovered nobody's vehicle state is used, so nothing is refused.
        Inbound::Odometry(_) if from_autopilot || allow.autopilot_system.is_none() => Ok(()),
        Inbound::Odometry(o)
            if o.sysid == allow.mocap_system && o.compid == allow.vehicle_component =>
        {
            Ok(())
        }
        Inbound::Vision(v)
            if v.sysid == allow.mocap_system && v.compid == allow.vehicle_component =>
        {
            Ok(())
        }
        Inbound::Odometry(_) | Inbound::Vision(_) => Err(Reject::MocapSender),
        Inbound::GlobalPosition(g) if allow.payload_system == Some(g.sysid) => Ok(()),
        _ if sysid == allow.mocap_system => Ok(()),
        _ => match allow.autopilot_system {
            Some(a) if a != sysid => Err(match msg {
                Inbound::CommandAck(_) | Inbound::ParamValue(_) => Reject::ForeignReply,
                _ => Reject::VehicleSender,
            }),
            _ => Ok(()),
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::link::messages::{AttitudeInfo, MocapSample};

    fn allow() -> AllowList {
        AllowList {
            mocap_system: 200,
            vehicle_component: 1,
            load_component: 2,
            autopilot_system: Some(1),
            payload_system: None,
        }
    }

    fn mocap(sysid: u8, compid: u8) -> Inbound {
        Inbound::Mocap(MocapSample {
            sysid,
            compid,
            time_usec: 1,
            q: [1.0, 0.0, 0.0, 0.0],
            position_ned: [0.0; 3],
        })
    }

    fn attitude(sysid: u8) -> Inbound {
        Inbound::Attitude(AttitudeInfo {
            sysid,
            time_boot_ms: 0,
            euler: [0.0; 3],
            q: [1.0, 0.0, 0.0, 0.0],
            body_rates: [0.0; 3],
        })
    }

    #[test]
    fn mocap_only_from_the_configured_body_ids() {
        let a = allow();
        assert_eq!(screen(&a, 200, &mocap(200, 1)), Ok(()));
        assert_eq!(screen(&a, 200, &mocap(200, 2)), Ok(()));
        assert_eq!(screen(&a, 201, &mocap(201, 1)), Err(Reject::MocapSender));
        assert_eq!(screen(&a, 200, &mocap(200, 3)), Err(Reject::MocapSender));
        assert_eq!(
            screen(&a, 1, &mocap(1, 1)),
            Err(Reject::MocapSender),
            "not even from the autopilot"
        );
    }

    #[test]
    fn vehicle_state_only_from_the_discovered_autopilot() {
        let a = allow();
        assert_eq!(screen(&a, 1, &attitude(1)), Ok(()));
        assert_eq!(screen(&a, 7, &attitude(7)), Err(Reject::VehicleSender));
        let before = AllowList {
            autopilot_system: None,
            ..a
        };
        assert_eq!(
            screen(&before, 7, &attitude(7)),
            Ok(()),
            "not discovered yet"
        );
    }

    /// A routed link carries a payload's or a GCS's own traffic: counted, but not among the
    /// warned reasons; a reply to a command (which fly sends only to the autopilot) from
    /// another system is an impostor, and warned about.
    #[test]
    fn routed_traffic_is_counted_quietly_and_foreign_replies_are_warned() {
        use crate::link::messages::CommandAckInfo;
        use mavlink::dialects::ardupilotmega::{MavCmd, MavResult};
        let a = allow();
        let ack = Inbound::CommandAck(CommandAckInfo {
            command: MavCmd::MAV_CMD_DO_SET_MODE,
            result: MavResult::MAV_RESULT_ACCEPTED,
            progress: 0,
            result_param2: 0,
            target_system: 255,
            target_component: 190,
        });
        assert_eq!(screen(&a, 2, &ack), Err(Reject::ForeignReply));
        assert_eq!(screen(&a, 1, &ack), Ok(()));
        let mut r = Rejections::default();
        for _ in 0..25 {
            r.count(Reject::VehicleSender);
        }
        r.count(Reject::ForeignReply);
        assert_eq!(r.total(), 26);
        let warned: Vec<_> = r.warned().filter(|(_, n)| *n > 0).collect();
        assert_eq!(warned, vec![(Reject::ForeignReply.as_str(), 1)]);
    }

    #[test]
    fn counters_by_reason_and_the_links_signing_counts() {
        let mut r = Rejections::default();
        r.count(Reject::Unpinned);
        r.count(Reject::MocapSender);
        r.count(Reject::MocapSender);
        let a = LinkStats {
            unsigned_rejected: 3,
            bad_signature: 1,
            ..Default::default()
        };
        let b = LinkStats {
            unsigned_rejected: 2,
            replayed: 4,
            ..Default::default()
        };
        let r = r.with_links([&a, &b]);
        assert_eq!((r.unpinned, r.mocap_sender), (1, 2));
        assert_eq!((r.unsigned, r.bad_signature, r.replayed), (5, 1, 4));
        assert_eq!(r.total(), 13);
        assert!(
            r.summary().contains("2 wrong mocap sender"),
            "{}",
            r.summary()
        );
    }
}
