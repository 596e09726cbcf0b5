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
    /// Median interval [s].
    pub median_interval_s: f64,
    /// Longest interval [s].
    pub max_gap_s: f64,
    /// Intervals longer than GAP_FACTOR median intervals and GAP_MIN_S.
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
}

/// The link statistics of a file.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct LinkReport {
    /// Between the first and the last record [s].
    pub span_s: f64,
    pub per_message: BTreeMap<String, MessageStats>,
    pub senders: Vec<SenderStats>,
    /// Over all senders.
    pub lost: u64,
    pub loss_ratio: f64,
}

fn record_only(r: &TlogRecord, gcs: u8) -> bool {
    r.header.system_id as u8 == gcs
        && matches!(
            r.msg,
            MavMessage::DEBUG_FLOAT_ARRAY(_) | MavMessage::POSITION_TARGET_LOCAL_NED(_)
        )
}

/// Compute the statistics over `records` visited in `order` (timestamp order).
pub fn compute(records: &[TlogRecord], order: &[usize], gcs: u8) -> LinkReport {
    let mut times: BTreeMap<&'static str, Vec<u64>> = BTreeMap::new();
    let mut seq = SeqTracker::new();
    for &i in order {
        let r = &records[i];
        times
            .entry(r.msg.message_name())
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
        .map(|(name, ts)| {
            let mut iv: Vec<f64> = ts
                .windows(2)
                .map(|w| w[1].saturating_sub(w[0]) as f64 * 1e-6)
                .collect();
            let total: f64 = iv.iter().sum();
            let max_gap_s = iv.iter().cloned().fold(0.0, f64::max);
            let median = crate::sim::metrics::percentile(&mut iv, 50.0);
            let gaps = iv
                .iter()
                .filter(|&&d| d > GAP_MIN_S && d > GAP_FACTOR * median)
                .count() as u64;
            (
                name.to_string(),
                MessageStats {
                    count: ts.len() as u64,
                    rate_hz: if total > 0.0 {
                        (ts.len() - 1) as f64 / total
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
        })
        .collect();
    let total = seq.total();
    LinkReport {
        span_s,
        per_message,
        senders,
        lost: total.lost,
        loss_ratio: total.loss_ratio(),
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
