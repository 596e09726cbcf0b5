//! The ArduPilot parameters the session reads at engage ([`ENGAGE_PARAMS`], in that order)
//! and what it does about each value: a pure table, one PARAM_VALUE judged at a time
//! ([`judge`]), and what an unanswered read means ([`unanswered`]). Every rule comes from a
//! measurement on ArduCopter 4.7 SITL (`scripts/ardupilot/FINDINGS.md`, D).
//!
//! | parameter | slung needs | otherwise |
//! |---|---|---|
//! | `GUID_OPTIONS` | bit 3 (8): SET_ATTITUDE_TARGET thrust read as thrust | refused: it would be read as a climb rate |
//! | `ATC_ANGLE_BOOST` | 0 | refused: thrust multiplied by 1/cos(tilt) on its way to the motors |
//! | `MOT_BAT_VOLT_MAX` | 0 (no battery-voltage compensation) | refused: the thrust map drifts as the battery drains |
//! | `MOT_THST_HOVER` | within 10 % of the hover thrust `[fly.thrust]` implies | warned: one of the two is wrong (and ArduPilot's own BRAKE/LAND start from it) |
//! | `MOT_THST_EXPO` | the motors' real curve (ArduPilot linearises with it) | reported |
//! | `GUID_TIMEOUT` | ≤ 1 s | warned: a dead controller's last rates act this long |
//! | `ATC_ACCEL_R_MAX`, `ATC_ACCEL_P_MAX` | 0 (no input shaping of body-rate targets) | warned: ArduCopter slews slung's roll and pitch rates at most this fast (cdeg/s²), which the MPC's model does not know |
//!
//! Telemetry: the session asks with SET_MESSAGE_INTERVAL; where ArduPilot refuses it, or
//! ATTITUDE still arrives too slowly, it falls back once to REQUEST_DATA_STREAM
//! ([`DATA_STREAM_FALLBACK`], [`request_data_stream`]), the older request ArduPilot still
//! obeys.
//!
//! Thrust is normalised, [0, 1]; times in seconds.

use super::super::messages::Target;
use super::super::MavMessage;
use mavlink::dialects::ardupilotmega as apm;

/// REQUEST_DATA_STREAM's requests: (MAV_DATA_STREAM group, rate [Hz]). EXTRA1 (10) carries
/// ATTITUDE, POSITION (6) LOCAL_POSITION_NED (and GLOBAL_POSITION_INT).
#[allow(deprecated)] // REQUEST_DATA_STREAM: superseded since 2015, but ArduPilot obeys it.
pub const DATA_STREAM_FALLBACK: [(apm::MavDataStream, u16); 2] = [
    (apm::MavDataStream::MAV_DATA_STREAM_EXTRA1, 50),
    (apm::MavDataStream::MAV_DATA_STREAM_POSITION, 30),
];

/// REQUEST_DATA_STREAM: start group `stream_id` at `hz` [Hz] (deprecated in MAVLink, still
/// obeyed by ArduPilot: its per-link SRn_ rates).
#[allow(deprecated)]
pub fn request_data_stream(target: Target, stream_id: apm::MavDataStream, hz: u16) -> MavMessage {
    MavMessage::REQUEST_DATA_STREAM(apm::REQUEST_DATA_STREAM_DATA {
        req_message_rate: hz,
        target_system: target.system,
        target_component: target.component,
        req_stream_id: stream_id,
        start_stop: 1,
    })
}

/// The parameters read at engage, in order.
pub const ENGAGE_PARAMS: [&str; 8] = [
    "GUID_OPTIONS",
    "ATC_ANGLE_BOOST",
    "MOT_BAT_VOLT_MAX",
    "MOT_THST_HOVER",
    "MOT_THST_EXPO",
    "GUID_TIMEOUT",
    "ATC_ACCEL_R_MAX",
    "ATC_ACCEL_P_MAX",
];

/// The `GUID_OPTIONS` bit that makes ArduPilot read SET_ATTITUDE_TARGET thrust as thrust.
pub const GUID_OPTIONS_THRUST_AS_THRUST: i64 = 8;
/// A `GUID_TIMEOUT` above this is warned about at engage [s]: until it runs out, the last
/// body rates of a controller that died keep acting (measured on ArduCopter 4.7 SITL: a
/// 0.3 rad/s yaw rate went on for the whole 3 s default).
pub const GUID_TIMEOUT_WARN_S: f64 = 1.0;
/// `MOT_THST_HOVER` further than this fraction from the configured hover thrust is warned
/// about [-].
pub const HOVER_MISMATCH_WARN: f64 = 0.10;

/// An ArduPilot angular acceleration in its units, cdeg/s² (`ATC_ACCEL_R_MAX`,
/// `ATC_ACCEL_P_MAX`), as rad/s².
pub const fn radss_from_cdss(cdss: f64) -> f64 {
    (cdss / 100.0).to_radians()
}

/// What the session does with a parameter's value.
#[derive(Debug, Clone, PartialEq)]
pub enum Verdict {
    /// Fine: logged.
    Info(String),
    /// Engage goes on, with a warning.
    Warn(String),
    /// Engage is refused (the session fails with this message).
    Refuse(String),
}

/// Judge `name` = `value` (the value decoded as ArduPilot sends it: integers C-cast to the
/// float). `hover_thrust`: the normalised hover thrust `[fly.thrust]` implies for the
/// configured masses, if known.
pub fn judge(name: &str, value: f64, hover_thrust: Option<f64>) -> Verdict {
    if !value.is_finite() {
        return Verdict::Refuse(format!("ArduPilot {name} has an unreadable value {value}"));
    }
    // As the autopilot holds it (a float parameter is an f32 on the wire): 12.8, not
    // 12.800000190734863.
    let shown = value as f32;
    match name {
        "GUID_OPTIONS" => {
            let v = value as i64;
            if v & GUID_OPTIONS_THRUST_AS_THRUST != 0 {
                Verdict::Info(format!(
                    "ArduPilot GUID_OPTIONS = {v}: bit 3 (thrust as thrust) is set"
                ))
            } else {
                Verdict::Refuse(format!(
                    "ArduPilot GUID_OPTIONS = {v} lacks bit 3 (value 8, thrust as thrust): \
                     refusing GUIDED_NOGPS, because ArduPilot would read our thrust as a \
                     climb rate; set GUID_OPTIONS to {} and retry",
                    v | GUID_OPTIONS_THRUST_AS_THRUST
                ))
            }
        }
        "ATC_ANGLE_BOOST" if value != 0.0 => Verdict::Refuse(format!(
            "ArduPilot ATC_ANGLE_BOOST = {shown}: ArduCopter would multiply slung's thrust by \
             1/cos(tilt) on its way to the motors (the MPC already tilts the thrust it needs); \
             set ATC_ANGLE_BOOST to 0 and retry"
        )),
        "ATC_ANGLE_BOOST" => Verdict::Info("ArduPilot ATC_ANGLE_BOOST = 0: no angle boost".into()),
        "MOT_BAT_VOLT_MAX" if value > 0.0 => Verdict::Refuse(format!(
            "ArduPilot MOT_BAT_VOLT_MAX = {shown} V: ArduCopter would scale slung's thrust up \
             as the battery sags below it, so [fly.thrust] would drift through the flight; \
             set MOT_BAT_VOLT_MAX to 0 and retry (the z integrator takes up the slow sag)"
        )),
        "MOT_BAT_VOLT_MAX" => Verdict::Info(format!(
            "ArduPilot MOT_BAT_VOLT_MAX = {shown}: no battery-voltage compensation"
        )),
        "MOT_THST_HOVER" => match hover_thrust {
            Some(h) if h > 0.0 && ((value - h) / h).abs() > HOVER_MISMATCH_WARN => {
                Verdict::Warn(format!(
                    "ArduPilot MOT_THST_HOVER = {value:.3}, but [fly.thrust] and the masses put \
                     the hover at {h:.3} ({:+.0} %): one of them is wrong. slung flies by \
                     [fly.thrust] (its z integrator takes up the error); ArduCopter's own BRAKE, \
                     LAND and GUID_TIMEOUT hold start from MOT_THST_HOVER (MOT_HOVER_LEARN \
                     learns it in flight): where [fly.thrust] is right, set MOT_THST_HOVER to \
                     {h:.3} (on ArduCopter's SITL, 0.39 against 0.448 made the hold after a \
                     killed slung sink 0.56 m)",
                    (value - h) / h * 100.0
                ))
            }
            Some(h) => Verdict::Info(format!(
                "ArduPilot MOT_THST_HOVER = {value:.3}, [fly.thrust] hover {h:.3}: agree within \
                 {:.0} %",
                HOVER_MISMATCH_WARN * 100.0
            )),
            None => Verdict::Info(format!("ArduPilot MOT_THST_HOVER = {value:.3}")),
        },
        "MOT_THST_EXPO" => Verdict::Info(format!(
            "ArduPilot MOT_THST_EXPO = {value:.2}: ArduCopter linearises thrust with it, so \
             [fly.thrust] holds only if it matches the motors' real curve"
        )),
        "GUID_TIMEOUT" => {
            let what = format!(
                "ArduPilot GUID_TIMEOUT = {value:.2} s: if slung stops, the last body rates and \
                 thrust act for {value:.2} s, then ArduCopter levels and holds altitude in \
                 GUIDED_NOGPS"
            );
            if value > GUID_TIMEOUT_WARN_S {
                Verdict::Warn(format!(
                    "{what}; above {GUID_TIMEOUT_WARN_S} s: set GUID_TIMEOUT to 0.5"
                ))
            } else {
                Verdict::Info(what)
            }
        }
        "ATC_ACCEL_R_MAX" | "ATC_ACCEL_P_MAX" => {
            let axis = if name == "ATC_ACCEL_R_MAX" {
                "roll"
            } else {
                "pitch"
            };
            if value > 0.0 {
                Verdict::Warn(format!(
                    "ArduPilot {name} = {shown} cdeg/s²: ArduCopter slews slung's {axis} rate \
                     at most {:.1} rad/s², which the MPC's model (the rate flown as \
                     commanded) does not know: in a hard manoeuvre the rate lags more the \
                     larger the command (on ArduCopter's SITL at its default 110000, 1 \
                     figure-eight in 5 ended in a 1.8 Hz pitch oscillation of ±0.5 rad); set \
                     {name} to 0",
                    radss_from_cdss(value)
                ))
            } else {
                Verdict::Info(format!(
                    "ArduPilot {name} = {shown}: no input shaping of slung's {axis} rate"
                ))
            }
        }
        _ => Verdict::Info(format!("ArduPilot {name} = {shown}")),
    }
}

/// What it means that ArduPilot did not answer the read of `name` after `tries` tries: the
/// thrust path's parameters refuse (their effect on slung's thrust is unknown), the others
/// warn.
pub fn unanswered(name: &str, tries: u32) -> Verdict {
    let what = format!("ArduPilot did not answer PARAM_REQUEST_READ {name} after {tries} tries");
    match name {
        "GUID_OPTIONS" | "ATC_ANGLE_BOOST" | "MOT_BAT_VOLT_MAX" => Verdict::Refuse(format!(
            "{what}: what it does to slung's thrust is unknown, refusing GUIDED_NOGPS"
        )),
        "GUID_TIMEOUT" => Verdict::Warn(format!("{what}: its setpoint-loss behaviour is unknown")),
        _ => Verdict::Warn(what),
    }
}
