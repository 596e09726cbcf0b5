//! Link statistics of a recorded flight: rate and gaps per message type, packet loss by
//! sequence numbers per sender, autopilot mode changes and warnings. Record-only messages
//! `fly` writes for replay (tick records, reference) are left out of the loss counts.

use super::Event;
use crate::link::messages::{self, Inbound};
use crate::link::seq::SeqTracker;
use crate::link::tlog::TlogRecord;
use crate::link::MavMessage;
use mavlink::Message;
use serde::Serialize;
use std::collections::BTreeMap;

/// A gap is an interval longer than this many median intervals (and than [`GAP_MIN_S`]).
pub const GAP_FACTOR: f64 = 5.0;
/// Shortest interval counted as a gap [s].
pub const GAP_MIN_S: f64 = 0.05;

/// Per message name.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct MessageStats {
    pub count: u64,
    /// count − 1 over the time between the first and the last [Hz].
    pub rate_hz: f64,
    /// Median interval of the busiest stream (this message from one sender), bursts
    /// counted once [s].
    pub median_interval_s: f64,
    /// Longest interval of any one stream [s].
    pub max_gap_s: f64,
    /// Intervals longer than GAP_FACTOR median intervals of their stream and GAP_MIN_S,
    /// summed over the streams.
    pub gaps: u64,
}

/// Per sender (system id, component id), from MAVLink sequence numbers.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct SenderStats {
    pub sysid: u8,
    pub compid: u8,
    pub received: u64,
    pub lost: u64,
    pub duplicates: u64,
    pub resets: u64,
    pub loss_ratio: f64,
    /// Not a direct peer of the ground station (neither the autopilot fly commanded nor the
    /// mocap system): traffic routed onto the link (a payload's own autopilot, another
    /// GCS), whose sequence gaps include what its router did not forward here, so they are
    /// not loss on this link and not in the headline figure.
    pub routed: bool,
}

/// The link statistics of a file.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct LinkReport {
    /// Between the first and the last record [s].
    pub span_s: f64,
    pub per_message: BTreeMap<String, MessageStats>,
    pub senders: Vec<SenderStats>,
    /// Over the direct senders (the autopilot and the mocap system; every sender but the
    /// ground station in a file with no commands of fly's to tell the autopilot).
    pub lost: u64,
    pub loss_ratio: f64,
}

fn record_only(r: &TlogRecord, gcs: u8) -> bool {
    r.header.system_id as u8 == gcs
        && matches!(
            r.msg,
            MavMessage::DEBUG_FLOAT_ARRAY(_)
                | MavMessage::POSITION_TARGET_LOCAL_NED(_)
                | MavMessage::DEBUG_VECT(_)
        )
}

/// Messages of one stream closer than this are one burst (fly's telemetry sends several
/// NAMED_VALUE_FLOATs at once) [s]: a burst counts as one arrival for intervals and gaps.
pub const BURST_S: f64 = 1e-3;

/// The intervals between the bursts of one stream (one message type from one sender),
/// timestamps in µs in time order [s].
fn stream_intervals(ts: &[u64]) -> Vec<f64> {
    ts.windows(2)
        .map(|w| w[1].saturating_sub(w[0]) as f64 * 1e-6)
        .filter(|&d| d >= BURST_S)
        .collect()
}

/// Compute the statistics over `records` visited in `order` (timestamp order). Rates are
/// per message type over all senders; intervals and gaps per stream (message type and
/// sender), so that two senders of HEARTBEAT, or bursts, do not look like gaps.
pub fn compute(records: &[TlogRecord], order: &[usize], gcs: u8, mocap_system: u8) -> LinkReport {
    // The autopilot: the system fly's setpoints and commands went to.
    let autopilot = order.iter().find_map(|&i| {
        let r = &records[i];
        if r.header.system_id as u8 != gcs {
            return None;
        }
        match &r.msg {
            MavMessage::SET_ATTITUDE_TARGET(d) if d.target_system != 0 => Some(d.target_system),
            MavMessage::COMMAND_LONG(d) if d.target_system != 0 => Some(d.target_system),
            _ => None,
        }
    });
    let direct = |sysid: u8| autopilot.is_none_or(|a| sysid == a || sysid == mocap_system);
    // message name → (sysid, compid) → timestamps [µs].
    type Streams = BTreeMap<(u32, u8), Vec<u64>>;
    let mut times: BTreeMap<&'static str, Streams> = BTreeMap::new();
    let mut seq = SeqTracker::new();
    for &i in order {
        let r = &records[i];
        times
            .entry(r.msg.message_name())
            .or_default()
            .entry((r.header.system_id, r.header.component_id))
            .or_default()
            .push(r.timestamp_us);
        if !record_only(r, gcs) {
            seq.observe(&r.header);
        }
    }
    let span_s = match (order.first(), order.last()) {
        (Some(&a), Some(&b)) => {
            (records[b]
                .timestamp_us
                .saturating_sub(records[a].timestamp_us)) as f64
                * 1e-6
        }
        _ => 0.0,
    };
    let per_message = times
        .into_iter()
        .map(|(name, streams)| {
            let count: usize = streams.values().map(Vec::len).sum();
            let first = streams.values().filter_map(|t| t.first()).min().copied();
            let last = streams.values().filter_map(|t| t.last()).max().copied();
            let total = match (first, last) {
                (Some(a), Some(b)) => b.saturating_sub(a) as f64 * 1e-6,
                _ => 0.0,
            };
            let (mut max_gap_s, mut gaps) = (0.0f64, 0u64);
            // The median interval of the busiest stream.
            let mut median = 0.0;
            let mut busiest = 0;
            for ts in streams.values() {
                let mut iv = stream_intervals(ts);
                max_gap_s = iv.iter().cloned().fold(max_gap_s, f64::max);
                let m = crate::metrics::percentile(&mut iv, 50.0);
                gaps += iv
                    .iter()
                    .filter(|&&d| d > GAP_MIN_S && d > GAP_FACTOR * m)
                    .count() as u64;
                if ts.len() > busiest {
                    busiest = ts.len();
                    median = m;
                }
            }
            (
                name.to_string(),
                MessageStats {
                    count: count as u64,
                    rate_hz: if total > 0.0 {
                        (count - 1) as f64 / total
                    } else {
                        0.0
                    },
                    median_interval_s: median,
                    max_gap_s,
                    gaps,
                },
            )
        })
        .collect();
    let senders: Vec<SenderStats> = seq
        .senders()
        .map(|((sysid, compid), c)| SenderStats {
            sysid,
            compid,
            received: c.received,
            lost: c.lost,
            duplicates: c.duplicates,
            resets: c.resets,
            loss_ratio: c.loss_ratio(),
            routed: sysid != gcs && !direct(sysid),
        })
        .collect();
    let (received, lost) = senders
        .iter()
        .filter(|s| !s.routed)
        .fold((0, 0), |(r, l), s| (r + s.received, l + s.lost));
    LinkReport {
        span_s,
        per_message,
        senders,
        lost,
        loss_ratio: if received + lost == 0 {
            0.0
        } else {
            lost as f64 / (received + lost) as f64
        },
    }
}

/// Autopilot mode and arming changes (heartbeats of autopilots), and STATUSTEXT with
/// severity ≤ WARNING from anyone but the ground station: (modes, warnings). Times on the
/// replay clock (`base` µs is its origin).
pub fn modes_and_warnings(
    records: &[TlogRecord],
    order: &[usize],
    base: i128,
    gcs: u8,
) -> (Vec<Event>, Vec<Event>) {
    let mut modes = Vec::new();
    let mut warnings = Vec::new();
    let mut last: BTreeMap<u8, (bool, u32)> = BTreeMap::new();
    for &i in order {
        let r = &records[i];
        let t = (r.timestamp_us as i128 - base) as f64 * 1e-6;
        if r.header.system_id as u8 == gcs {
            continue;
        }
        match &r.msg {
            MavMessage::STATUSTEXT(d) if (d.severity as u8) <= 4 => {
                let text = d.text.to_str().unwrap_or("<not UTF-8>").to_string();
                warnings.push(Event {
                    t,
                    what: format!("system {} {:?}: {}", r.header.system_id, d.severity, text),
                });
            }
            m => {
                if let Ok(Some(Inbound::Heartbeat(h))) = messages::decode(&r.header, m) {
                    if matches!(h.autopilot, messages::AutopilotKind::NotAnAutopilot) {
                        continue;
                    }
                    let now = (h.armed, h.custom_mode);
                    if last.insert(h.sysid, now) != Some(now) {
                        let mode = match h.autopilot {
                            messages::AutopilotKind::Px4 => {
                                crate::link::session::px4_mode_name(h.custom_mode).to_string()
                            }
                            _ => format!("custom_mode {}", h.custom_mode),
                        };
                        modes.push(Event {
                            t,
                            what: format!(
                                "system {}: {mode}, {}",
                                h.sysid,
                                if h.armed { "armed" } else { "disarmed" }
                            ),
                        });
                    }
                }
            }
        }
    }
    (modes, warnings)
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::ardupilotmega as apm;
    use mavlink::{MavHeader, MavlinkVersion};

    fn rec(t_us: u64, sysid: u8, seq: u8, msg: MavMessage) -> TlogRecord {
        TlogRecord {
            timestamp_us: t_us,
            little_endian: false,
            header: MavHeader {
                system_id: sysid.into(),
                component_id: 1,
                sequence: seq,
            },
            version: MavlinkVersion::V2,
            msg,
            raw: Vec::new(),
            offset: 0,
        }
    }

    fn stats(mut records: Vec<TlogRecord>) -> LinkReport {
        records.sort_by_key(|r| r.timestamp_us);
        let order: Vec<usize> = (0..records.len()).collect();
        compute(&records, &order, 255, 200)
    }

    #[test]
    fn two_heartbeat_senders_and_telemetry_bursts_are_not_gaps() {
        let hb = || MavMessage::HEARTBEAT(apm::HEARTBEAT_DATA::default());
        let nvf = || MavMessage::NAMED_VALUE_FLOAT(apm::NAMED_VALUE_FLOAT_DATA::default());
        let mut r = Vec::new();
        for k in 0..20u64 {
            // The vehicle's and the ground station's heartbeats, 2 ms apart, at 1 Hz.
            r.push(rec(k * 1_000_000, 1, k as u8, hb()));
            r.push(rec(k * 1_000_000 + 2_000, 255, k as u8, hb()));
        }
        for k in 0..100u64 {
            // Six telemetry values sent at once, at 10 Hz.
            for j in 0..6u64 {
                r.push(rec(k * 100_000 + j * 10, 255, (6 * k + j) as u8, nvf()));
            }
        }
        let s = stats(r);
        let h = &s.per_message["HEARTBEAT"];
        assert_eq!((h.count, h.gaps), (40, 0), "{h:?}");
        assert!((h.median_interval_s - 1.0).abs() < 1e-9, "{h:?}");
        assert!((h.max_gap_s - 1.0).abs() < 1e-9, "{h:?}");
        let n = &s.per_message["NAMED_VALUE_FLOAT"];
        assert_eq!((n.count, n.gaps), (600, 0), "{n:?}");
        assert!((n.median_interval_s - 0.1).abs() < 1e-4, "{n:?}");
    }

    #[test]
    fn a_hole_in_one_stream_is_one_gap() {
        let hb = || MavMessage::HEARTBEAT(apm::HEARTBEAT_DATA::default());
        // 200 Hz with 0.5 s missing after 1 s; a second sender keeps going through it.
        let mut r = Vec::new();
        for k in (0..600u64).filter(|k| !(200..300).contains(k)) {
            r.push(rec(k * 5_000, 200, k as u8, hb()));
        }
        for k in 0..600u64 {
            r.push(rec(k * 5_000 + 1_000, 201, k as u8, hb()));
        }
        let s = stats(r);
        let h = &s.per_message["HEARTBEAT"];
        assert_eq!(h.gaps, 1, "{h:?}");
        assert!((h.max_gap_s - 0.505).abs() < 1e-9, "{h:?}");
        assert!((h.median_interval_s - 0.005).abs() < 1e-9, "{h:?}");
        // The sequence numbers show the 100 lost messages of sender 200.
        assert_eq!(s.lost, 100, "{s:?}");
    }

    #[test]
    fn a_routed_payloads_sequence_gaps_are_not_loss_on_the_link() {
        // fly (255) commands the autopilot (1); the mocap (200) and a payload's own
        // autopilot (2, routed by the autopilot: only every 4th of its messages reaches
        // this link, so its sequence shows 3 of 4 "lost") are on the same link.
        let hb = || MavMessage::HEARTBEAT(apm::HEARTBEAT_DATA::default());
        let sp = MavMessage::SET_ATTITUDE_TARGET(apm::SET_ATTITUDE_TARGET_DATA {
            target_system: 1,
            target_component: 1,
            ..apm::SET_ATTITUDE_TARGET_DATA::default()
        });
        let mut r = vec![rec(0, 255, 0, sp)];
        for k in 0..400u64 {
            r.push(rec(1_000 + k * 10_000, 1, k as u8, hb()));
            r.push(rec(2_000 + k * 10_000, 200, k as u8, hb()));
            r.push(rec(3_000 + k * 10_000, 2, (4 * k) as u8, hb()));
        }
        let order: Vec<usize> = (0..r.len()).collect();
        let s = compute(&r, &order, 255, 200);
        assert_eq!((s.lost, s.loss_ratio), (0, 0.0), "{s:?}");
        let payload = s.senders.iter().find(|x| x.sysid == 2).unwrap();
        assert!(payload.routed && payload.lost > 1000, "{payload:?}");
        assert!(s.senders.iter().filter(|x| x.sysid != 2).all(|x| !x.routed));
    }
}
