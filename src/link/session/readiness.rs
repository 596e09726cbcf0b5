//! Whether the autopilot is ready to arm, and what it says: the session's view of the
//! autopilot's own readiness reports and words (issue 18, "wait for the autopilot to be
//! ready").
//!
//! - **Ready** ([`Readiness::check`]): the last HEARTBEAT's `system_status` is
//!   MAV_STATE_STANDBY or MAV_STATE_ACTIVE, and, where SYS_STATUS reports the pre-arm check
//!   (`MAV_SYS_STATUS_PREARM_CHECK` present: ArduPilot), that check is healthy. PX4 v1.15
//!   reports MAV_STATE_UNINIT until its preflight checks pass (37–39 s after boot on SIH)
//!   and refuses ARM with TEMPORARILY_REJECTED until then; it leaves the pre-arm bit out of
//!   `present`, so its heartbeat alone decides.
//! - **Words** ([`Words`]): STATUSTEXT chunks reassembled by `id` (MAVLink 2's long
//!   statustext: chunks of 50 bytes, the last one shorter or NUL-terminated), with PX4's
//!   trailing tab (its marker for "also sent as an EVENT") and non-printable bytes
//!   removed. PX4 v1.15 gives its summary reason ("Arming denied: Resolve system health
//!   failures first") as STATUSTEXT and the individual failed checks only as EVENT
//!   messages (id 410), whose text lives in PX4's event metadata, which slung does not
//!   download: those are recorded in the tlog, not put into words.
//!
//! Bounded: [`TextAssembler`]'s limits (64 open texts of at most 255 chunks), and a text
//! kept is cut to [`MAX_TEXT`] bytes.

use super::super::dialect::MavState;
use super::super::messages::{HeartbeatInfo, StatusTextChunk, SysStatusInfo, TextAssembler};

/// The longest assembled text kept [bytes] (5 chunks; MAVLink's long statustext).
pub const MAX_TEXT: usize = 250;

/// MAV_SEVERITY_WARNING: this and more severe texts are the autopilot's complaints.
pub const SEVERITY_WARNING: u8 = 4;

/// One text in the autopilot's words.
#[derive(Debug, Clone, PartialEq)]
pub struct Said {
    /// MAV_SEVERITY (0 emergency … 7 debug).
    pub severity: u8,
    pub text: String,
}

/// The autopilot's texts: STATUSTEXT chunks joined ([`TextAssembler`]), cleaned.
#[derive(Debug, Default)]
pub struct Words {
    texts: TextAssembler,
    /// The last complaint (severity ≤ warning) in full, for refusal messages.
    last_complaint: Option<String>,
}

/// Without control characters (PX4's trailing tab), trimmed, at most [`MAX_TEXT`] bytes.
fn clean(s: &str) -> String {
    let mut out = String::new();
    for c in s.chars().filter(|c| !c.is_control()) {
        if out.len() + c.len_utf8() > MAX_TEXT {
            break;
        }
        out.push(c);
    }
    out.trim().to_string()
}

impl Words {
    /// Feed one chunk; returns the text when this chunk completes one.
    pub fn push(&mut self, c: &StatusTextChunk) -> Option<Said> {
        let (_, text) = self.texts.push_chunk(c.id, c.chunk_seq, &c.bytes)?;
        let text = clean(&text);
        if text.is_empty() {
            return None;
        }
        if c.severity <= SEVERITY_WARNING {
            self.last_complaint = Some(text.clone());
        }
        Some(Said {
            severity: c.severity,
            text,
        })
    }

    /// The last complaint (severity warning or worse) the autopilot made.
    pub fn last_complaint(&self) -> Option<&str> {
        self.last_complaint.as_deref()
    }
}

/// The autopilot's readiness to arm, from its HEARTBEAT and SYS_STATUS.
#[derive(Debug, Default, Clone)]
pub struct Readiness {
    /// The pre-arm check's health, where SYS_STATUS reports it (None: not reported).
    prearm_healthy: Option<bool>,
}

/// MAV_STATE in words.
pub fn state_name(s: MavState) -> &'static str {
    match s {
        MavState::MAV_STATE_UNINIT => "UNINIT",
        MavState::MAV_STATE_BOOT => "BOOT",
        MavState::MAV_STATE_CALIBRATING => "CALIBRATING",
        MavState::MAV_STATE_STANDBY => "STANDBY",
        MavState::MAV_STATE_ACTIVE => "ACTIVE",
        MavState::MAV_STATE_CRITICAL => "CRITICAL",
        MavState::MAV_STATE_EMERGENCY => "EMERGENCY",
        MavState::MAV_STATE_POWEROFF => "POWEROFF",
        MavState::MAV_STATE_FLIGHT_TERMINATION => "FLIGHT_TERMINATION",
    }
}

impl Readiness {
    /// Feed one SYS_STATUS.
    pub fn on_sys_status(&mut self, s: &SysStatusInfo) {
        self.prearm_healthy = s.prearm_present.then_some(s.prearm_healthy);
    }

    /// Ok when ready to arm; else why not, in words.
    pub fn check(&self, hb: Option<&HeartbeatInfo>) -> Result<(), String> {
        let Some(hb) = hb else {
            return Err("no heartbeat yet".into());
        };
        match hb.system_status {
            MavState::MAV_STATE_STANDBY | MavState::MAV_STATE_ACTIVE => {}
            s => {
                return Err(format!(
                    "its heartbeat reports system_status {} (ready is STANDBY)",
                    state_name(s)
                ))
            }
        }
        if self.prearm_healthy == Some(false) {
            return Err("its SYS_STATUS reports the pre-arm check as failing".into());
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn chunk(id: u16, seq: u8, text: &str) -> StatusTextChunk {
        StatusTextChunk {
            sysid: 1,
            compid: 1,
            severity: 2,
            bytes: text.as_bytes().to_vec(),
            id,
            chunk_seq: seq,
        }
    }

    #[test]
    fn px4s_two_chunk_refusal_is_one_text_without_its_tab() {
        // As PX4 v1.15 SITL sent it (tlog of a refused ARM): 50 bytes, then "t\t".
        let mut w = Words::default();
        let a = "Arming denied: Resolve system health failures firs";
        assert_eq!(a.len(), 50);
        assert_eq!(w.push(&chunk(1, 0, a)), None);
        let said = w.push(&chunk(1, 1, "t\t")).unwrap();
        assert_eq!(
            said.text,
            "Arming denied: Resolve system health failures first"
        );
        assert_eq!(said.severity, 2);
        assert_eq!(w.last_complaint(), Some(said.text.as_str()));
    }

    #[test]
    fn an_informational_text_is_not_a_complaint() {
        let mut w = Words::default();
        let mut c = chunk(0, 0, "[logger] ./log/2026-12-16/10_47_49.ulg\t");
        c.severity = 6;
        assert_eq!(
            w.push(&c).unwrap().text,
            "[logger] ./log/2026-12-16/10_47_49.ulg"
        );
        assert_eq!(w.last_complaint(), None);
    }

    #[test]
    fn a_long_text_is_cut_to_max_text() {
        let mut w = Words::default();
        let fifty = "x".repeat(50);
        for k in 0..20u8 {
            assert_eq!(w.push(&chunk(3, k, &fifty)), None);
        }
        let s = w.push(&chunk(3, 20, "end")).unwrap();
        assert_eq!(s.text.len(), MAX_TEXT);
    }
}
