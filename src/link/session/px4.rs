//! PX4's side of the engagement: the parameters the session reads before it streams
//! setpoints, and what it makes of each (issue 18, "holds and failsafes as PX4 really does
//! them"). Nothing here refuses: PX4 flies slung's body rates and thrust with its defaults.
//! What decides whether a lost controller ends in a hold or in a descent is warned about.
//!
//! Measured on PX4 v1.15.4 SITL (SIH, no RC): with `COM_OBL_RC_ACT` = 0 (its default,
//! Position mode) a killed slung left the vehicle descending to the ground; with 5 (Hold)
//! it held in AUTO.LOITER (the figures are in the README's PX4 section).

use super::ardupilot::{Verdict, HOVER_MISMATCH_WARN};

/// The parameters read at engage, in order.
pub const ENGAGE_PARAMS: [&str; 5] = [
    "COM_OF_LOSS_T",
    "COM_OBL_RC_ACT",
    "COM_RCL_EXCEPT",
    "NAV_RCL_ACT",
    "MPC_THR_HOVER",
];

/// A `COM_OF_LOSS_T` above this is warned about at engage [s].
pub const OF_LOSS_WARN_S: f64 = 1.0;

/// `COM_OBL_RC_ACT` (PX4 v1.15): what PX4 does when offboard setpoints stop.
pub fn offboard_loss_action(v: i64) -> &'static str {
    match v {
        0 => "Position mode",
        1 => "Altitude mode",
        2 => "Manual mode",
        3 => "Return",
        4 => "Land",
        5 => "Hold (AUTO.LOITER)",
        6 => "Terminate",
        7 => "Disarm",
        _ => "an unknown action",
    }
}

/// Judge `name` = `value` (integers decoded as PX4 sends them: the int32's bytes in the
/// float). `hover_thrust`: the normalised hover thrust `[fly.thrust]` implies for the
/// configured masses, if known.
pub fn judge(name: &str, value: f64, hover_thrust: Option<f64>) -> Verdict {
    if !value.is_finite() {
        return Verdict::Warn(format!("PX4 {name} has an unreadable value {value}"));
    }
    let shown = value as f32;
    match name {
        "COM_OF_LOSS_T" => {
            let what = format!(
                "PX4 COM_OF_LOSS_T = {shown} s: if slung stops, the last setpoints act for \
                 {shown} s, then PX4's offboard-loss failsafe (COM_OBL_RC_ACT)"
            );
            if value > OF_LOSS_WARN_S {
                Verdict::Warn(format!("{what}; above {OF_LOSS_WARN_S} s: set 0.5"))
            } else {
                Verdict::Info(what)
            }
        }
        "COM_OBL_RC_ACT" => {
            let v = value as i64;
            let action = offboard_loss_action(v);
            match v {
                0..=2 => Verdict::Warn(format!(
                    "PX4 COM_OBL_RC_ACT = {v}: on offboard loss PX4 switches to {action}, \
                     which without an RC transmitter is no hold: PX4 descends to the ground \
                     (measured on v1.15 SITL). Set COM_OBL_RC_ACT to 5 (Hold) unless a pilot \
                     with an RC is in the loop"
                )),
                3 | 6 | 7 => Verdict::Warn(format!(
                    "PX4 COM_OBL_RC_ACT = {v}: on offboard loss PX4 will {}; set 5 (Hold) or \
                     4 (Land)",
                    match v {
                        3 => "climb to its return altitude and fly home with the load",
                        6 => "cut the motors (flight termination)",
                        _ => "disarm in the air",
                    }
                )),
                4 | 5 => Verdict::Info(format!(
                    "PX4 COM_OBL_RC_ACT = {v}: on offboard loss PX4 switches to {action}"
                )),
                _ => Verdict::Warn(format!(
                    "PX4 COM_OBL_RC_ACT = {v}: unknown to slung (PX4 v1.15 has 0-7)"
                )),
            }
        }
        "COM_RCL_EXCEPT" => {
            let v = value as i64;
            let modes: Vec<&str> = [(1, "Mission"), (2, "Hold"), (4, "Offboard")]
                .iter()
                .filter(|(bit, _)| v & bit != 0)
                .map(|(_, m)| *m)
                .collect();
            Verdict::Info(format!(
                "PX4 COM_RCL_EXCEPT = {v}: RC loss ignored in {}",
                if modes.is_empty() {
                    "no mode".to_string()
                } else {
                    modes.join(", ")
                }
            ))
        }
        "NAV_RCL_ACT" => Verdict::Info(format!("PX4 NAV_RCL_ACT = {}", value as i64)),
        "MPC_THR_HOVER" => match hover_thrust {
            Some(h) if h > 0.0 && ((value - h) / h).abs() > HOVER_MISMATCH_WARN => {
                Verdict::Warn(format!(
                    "PX4 MPC_THR_HOVER = {value:.3}, but [fly.thrust] and the masses put the \
                     hover at {h:.3} ({:+.0} %): one of them is wrong. slung flies by \
                     [fly.thrust] (PX4 applies no curve to offboard thrust); PX4's own hold and \
                     land start from MPC_THR_HOVER",
                    (value - h) / h * 100.0
                ))
            }
            Some(h) => Verdict::Info(format!(
                "PX4 MPC_THR_HOVER = {value:.3}, [fly.thrust] hover {h:.3}: agree within {:.0} %",
                HOVER_MISMATCH_WARN * 100.0
            )),
            None => Verdict::Info(format!("PX4 MPC_THR_HOVER = {value:.3}")),
        },
        _ => Verdict::Info(format!("PX4 {name} = {shown}")),
    }
}

/// PX4 did not answer the read of `name` after `tries` tries: a warning (nothing on PX4's
/// side refuses slung's setpoints).
pub fn unanswered(name: &str, tries: u32) -> Verdict {
    Verdict::Warn(format!(
        "PX4 did not answer PARAM_REQUEST_READ {name} after {tries} tries: its effect is unknown"
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn position_mode_on_offboard_loss_is_warned_about_and_hold_is_not() {
        let w = judge("COM_OBL_RC_ACT", 0.0, None);
        assert!(
            matches!(&w, Verdict::Warn(m) if m.contains("Set COM_OBL_RC_ACT to 5 (Hold)")),
            "{w:?}"
        );
        assert!(matches!(
            judge("COM_OBL_RC_ACT", 5.0, None),
            Verdict::Info(_)
        ));
        assert!(matches!(
            judge("COM_OBL_RC_ACT", 7.0, None),
            Verdict::Warn(_)
        ));
        assert!(matches!(
            judge("COM_OF_LOSS_T", 1.0, None),
            Verdict::Info(_)
        ));
        assert!(matches!(
            judge("COM_OF_LOSS_T", 2.0, None),
            Verdict::Warn(_)
        ));
    }

    #[test]
    fn hover_thrust_is_cross_checked_against_mpc_thr_hover() {
        // SIH: 1.0 kg on 20 N hovers at 0.49; PX4's default MPC_THR_HOVER is 0.5.
        assert!(matches!(
            judge("MPC_THR_HOVER", 0.5, Some(0.4905)),
            Verdict::Info(_)
        ));
        let w = judge("MPC_THR_HOVER", 0.5, Some(0.7));
        assert!(
            matches!(&w, Verdict::Warn(m) if m.contains("-29 %")),
            "{w:?}"
        );
    }
}
