//! The vehicle session as a pure state machine, driven by scripted heartbeats, acks and
//! parameter values: the PX4 sequence (setpoints before the mode switch, retry after a
//! rejection), the ArduPilot refusal without GUID_OPTIONS bit 3, no arming without the flag,
//! hand-over modes, link loss, and failures reported in words.

use mavlink::dialects::ardupilotmega::{
    MavCmd, MavMessage, MavParamType, MavResult, MavState, MavType,
};
use mavlink::MavHeader;
use slung::link::messages::{
    self, px4_custom_mode, AutopilotKind, AutopilotStatus, Inbound, Target,
};
use slung::link::session::{Handover, Session, SessionConfig, SessionOptions, SessionState};

const AP: Target = Target {
    system: 1,
    component: 1,
};

fn decode_from(sysid: u8, compid: u8, msg: &MavMessage) -> Inbound {
    let h = MavHeader {
        system_id: sysid.into(),
        component_id: compid,
        sequence: 0,
    };
    messages::decode(&h, msg)
        .expect("valid message")
        .expect("a message the link interprets")
}

fn heartbeat(kind: AutopilotKind, custom_mode: u32, armed: bool) -> Inbound {
    decode_from(
        AP.system,
        AP.component,
        &messages::autopilot_heartbeat(&AutopilotStatus {
            autopilot: kind,
            vehicle_type: MavType::MAV_TYPE_QUADROTOR,
            armed,
            custom_mode,
            system_status: MavState::MAV_STATE_STANDBY,
        }),
    )
}

fn ack(cmd: MavCmd, result: MavResult) -> Inbound {
    decode_from(
        AP.system,
        AP.component,
        &messages::command_ack(
            cmd,
            result,
            Target {
                system: 255,
                component: 190,
            },
        ),
    )
}

/// The COMMAND_LONGs in `out`, as (command, param1, param2, param3).
fn commands(out: &[MavMessage]) -> Vec<(MavCmd, f32, f32, f32)> {
    out.iter()
        .filter_map(|m| match m {
            MavMessage::COMMAND_LONG(d) => {
                assert_eq!(d.target_system, AP.system, "commands target the autopilot");
                assert_eq!(d.target_component, AP.component);
                Some((d.command, d.param1, d.param2, d.param3))
            }
            _ => None,
        })
        .collect()
}

const PX4_POSCTL: u32 = 3 << 16;
const PX4_OFFBOARD: u32 = 6 << 16;

/// Run the session from `t0` to `t1` in 12.5 ms ticks (80 Hz), streaming setpoints when
/// `stream` is set, feeding a PX4-like heartbeat every second. Returns all messages sent.
fn run_px4(
    s: &mut Session,
    t0: f64,
    t1: f64,
    stream: bool,
    hb: &mut dyn FnMut(f64) -> Option<Inbound>,
) -> Vec<(f64, MavMessage)> {
    let mut out = Vec::new();
    let mut t = t0;
    while t < t1 {
        if let Some(h) = hb(t) {
            s.handle_from(t, AP.system, &h);
        }
        if stream {
            s.note_setpoint_sent(t);
        }
        for m in s.poll(t) {
            out.push((t, m));
        }
        t += 0.0125;
    }
    out
}

#[test]
fn gcs_heartbeat_at_1_hz_and_discovery_ignores_other_systems() {
    let mut s = Session::new(SessionConfig::default(), SessionOptions::default(), 0.0);
    let mut hbs = 0;
    let mut t = 0.0;
    while t < 10.0 - 1e-9 {
        for m in s.poll(t) {
            if let MavMessage::HEARTBEAT(d) = m {
                assert_eq!(d.mavtype, MavType::MAV_TYPE_GCS);
                hbs += 1;
            }
        }
        t += 0.01;
    }
    assert_eq!(hbs, 10, "one GCS heartbeat per second over 10 s");
    assert_eq!(*s.state(), SessionState::Discovering);
    // A GCS heartbeat (autopilot INVALID) is not a vehicle.
    let gcs = decode_from(42, 190, &messages::gcs_heartbeat());
    s.handle_from(10.0, 42, &gcs);
    assert!(s.target().is_none());
    s.handle_from(
        10.0,
        AP.system,
        &heartbeat(AutopilotKind::Px4, PX4_POSCTL, false),
    );
    assert_eq!(s.target(), Some(AP));
    assert_eq!(s.autopilot(), Some(AutopilotKind::Px4));
    assert_eq!(*s.state(), SessionState::Ready);
    // Another system's heartbeat (say sysid 2 claiming OFFBOARD and armed) changes nothing.
    let other = decode_from(
        2,
        1,
        &messages::autopilot_heartbeat(&AutopilotStatus {
            autopilot: AutopilotKind::Px4,
            vehicle_type: MavType::MAV_TYPE_QUADROTOR,
            armed: true,
            custom_mode: PX4_OFFBOARD,
            system_status: MavState::MAV_STATE_ACTIVE,
        }),
    );
    s.handle_from(10.1, 2, &other);
    assert!(!s.armed());
    assert_eq!(s.last_heartbeat().unwrap().custom_mode, PX4_POSCTL);
}

#[test]
fn px4_streams_setpoints_for_1s_before_offboard_and_retries_after_rejection() {
    let cfg = SessionConfig::default();
    let mut s = Session::new(
        cfg.clone(),
        SessionOptions {
            arm: true,
            ..Default::default()
        },
        0.0,
    );
    s.handle_from(
        0.0,
        AP.system,
        &heartbeat(AutopilotKind::Px4, PX4_POSCTL, false),
    );
    s.engage(0.0);
    assert_eq!(*s.state(), SessionState::Prestream);
    // No stream: no mode request, however long we wait.
    let mut none = |_t: f64| None;
    let out = run_px4(&mut s, 0.0, 3.0, false, &mut none);
    assert!(commands(&out.iter().map(|x| x.1.clone()).collect::<Vec<_>>()).is_empty());
    // Stream from t = 3: the OFFBOARD request comes at t >= 4 (1 s of setpoints).
    let out = run_px4(&mut s, 3.0, 4.5, true, &mut none);
    let first = out
        .iter()
        .find(|(_, m)| matches!(m, MavMessage::COMMAND_LONG(_)))
        .expect("a DO_SET_MODE");
    assert!(
        first.0 >= 4.0 - 1e-9 && first.0 < 4.05,
        "OFFBOARD requested after 1 s of setpoints, at {}",
        first.0
    );
    let c = commands(std::slice::from_ref(&first.1));
    assert_eq!(c, vec![(MavCmd::MAV_CMD_DO_SET_MODE, 1.0, 6.0, 0.0)]);
    assert_eq!(*s.state(), SessionState::SettingMode);
    // First answer: TEMPORARILY_REJECTED. A retry follows after the backoff, not before.
    let t_rej = 4.5;
    s.handle_from(
        t_rej,
        AP.system,
        &ack(
            MavCmd::MAV_CMD_DO_SET_MODE,
            MavResult::MAV_RESULT_TEMPORARILY_REJECTED,
        ),
    );
    let out = run_px4(&mut s, t_rej, t_rej + 0.2, true, &mut none);
    assert!(
        commands(&out.iter().map(|x| x.1.clone()).collect::<Vec<_>>()).is_empty(),
        "no resend before the backoff"
    );
    let out = run_px4(&mut s, t_rej + 0.2, t_rej + 0.4, true, &mut none);
    let c = commands(&out.iter().map(|x| x.1.clone()).collect::<Vec<_>>());
    assert_eq!(
        c,
        vec![(MavCmd::MAV_CMD_DO_SET_MODE, 1.0, 6.0, 0.0)],
        "one retry"
    );
    // Accepted, but not confirmed until the heartbeat says main mode 6.
    s.handle_from(
        5.0,
        AP.system,
        &ack(MavCmd::MAV_CMD_DO_SET_MODE, MavResult::MAV_RESULT_ACCEPTED),
    );
    assert_eq!(
        *s.state(),
        SessionState::SettingMode,
        "ACK alone is not enough"
    );
    s.handle_from(
        5.1,
        AP.system,
        &heartbeat(AutopilotKind::Px4, PX4_OFFBOARD, false),
    );
    assert_eq!(*s.state(), SessionState::Arming);
    // With --arm: exactly one ARM command with param1 = 1.
    let out = s.poll(5.1);
    let c = commands(&out);
    assert_eq!(
        c,
        vec![(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0, 0.0)]
    );
    s.handle_from(
        5.2,
        AP.system,
        &ack(
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            MavResult::MAV_RESULT_ACCEPTED,
        ),
    );
    s.handle_from(
        5.3,
        AP.system,
        &heartbeat(AutopilotKind::Px4, PX4_OFFBOARD, true),
    );
    assert!(s.is_active());
    // Pilot switches to POSCTL: control is lost and reported.
    s.handle_from(
        6.0,
        AP.system,
        &heartbeat(AutopilotKind::Px4, PX4_POSCTL, true),
    );
    assert!(matches!(s.state(), SessionState::LostControl(m) if m.contains("POSCTL")));
}

#[test]
fn px4_rejections_are_bounded_and_reported_in_words() {
    let cfg = SessionConfig::default();
    let mut s = Session::new(cfg.clone(), SessionOptions::default(), 0.0);
    s.handle_from(
        0.0,
        AP.system,
        &heartbeat(AutopilotKind::Px4, PX4_POSCTL, false),
    );
    s.engage(0.0);
    let mut t = 0.0;
    let mut sent = 0;
    while t < 30.0 && !s.is_finished() {
        s.note_setpoint_sent(t);
        let out = s.poll(t);
        for (cmd, ..) in commands(&out) {
            assert_eq!(cmd, MavCmd::MAV_CMD_DO_SET_MODE);
            sent += 1;
            s.handle_from(
                t,
                AP.system,
                &ack(cmd, MavResult::MAV_RESULT_TEMPORARILY_REJECTED),
            );
        }
        t += 0.0125;
    }
    assert_eq!(sent, cfg.max_tries, "exactly max_tries attempts");
    assert_eq!(
        s.failure(),
        Some("PX4 rejected OFFBOARD: TEMPORARILY_REJECTED after 5 tries")
    );
}

#[test]
fn command_without_ack_times_out_with_a_message() {
    let mut s = Session::new(SessionConfig::default(), SessionOptions::default(), 0.0);
    s.handle_from(
        0.0,
        AP.system,
        &heartbeat(AutopilotKind::Px4, PX4_POSCTL, false),
    );
    s.engage(0.0);
    let mut sent = 0;
    let mut t = 0.0;
    while t < 20.0 && !s.is_finished() {
        s.note_setpoint_sent(t);
        // keep the link alive
        if (t * 80.0).round() as i64 % 80 == 0 {
            s.handle_from(
                t,
                AP.system,
                &heartbeat(AutopilotKind::Px4, PX4_POSCTL, false),
            );
        }
        sent += commands(&s.poll(t)).len();
        t += 0.0125;
    }
    assert_eq!(sent, 5);
    let m = s.failure().expect("failed");
    assert!(
        m.contains("did not acknowledge OFFBOARD after 5 tries"),
        "message in words: {m}"
    );
}

#[test]
fn never_arms_without_the_flag() {
    let mut s = Session::new(
        SessionConfig::default(),
        SessionOptions {
            arm: false,
            ..Default::default()
        },
        0.0,
    );
    s.handle_from(
        0.0,
        AP.system,
        &heartbeat(AutopilotKind::Px4, PX4_POSCTL, false),
    );
    s.engage(0.0);
    let mut all = Vec::new();
    let mut t = 0.0;
    let mut offboard = false;
    while t < 20.0 {
        s.note_setpoint_sent(t);
        if (t * 80.0).round() as i64 % 40 == 0 {
            let mode = if offboard { PX4_OFFBOARD } else { PX4_POSCTL };
            s.handle_from(t, AP.system, &heartbeat(AutopilotKind::Px4, mode, false));
        }
        let out = s.poll(t);
        for (cmd, ..) in commands(&out) {
            if cmd == MavCmd::MAV_CMD_DO_SET_MODE {
                offboard = true;
                s.handle_from(t, AP.system, &ack(cmd, MavResult::MAV_RESULT_ACCEPTED));
            }
            all.push(cmd);
        }
        t += 0.0125;
    }
    assert!(
        !all.contains(&MavCmd::MAV_CMD_COMPONENT_ARM_DISARM),
        "no ARM command without --arm: {all:?}"
    );
    assert_eq!(*s.state(), SessionState::Arming, "waits for the pilot");
    // The pilot arms: the controller gets the vehicle.
    s.handle_from(
        20.0,
        AP.system,
        &heartbeat(AutopilotKind::Px4, PX4_OFFBOARD, true),
    );
    assert!(s.is_active());
}

/// The hover thrust the tests' fly config implies (ArduCopter SITL's: 1.13 kg at 24.74 N).
const HOVER: f64 = 0.448;

fn ardupilot_to_param(guid_options: f32) -> (Session, Vec<MavMessage>) {
    let opts = SessionOptions {
        arm: true,
        hover_thrust: Some(HOVER),
        imu_hz: None,
        pose_hz: None,
    };
    let mut s = Session::new(SessionConfig::default(), opts, 0.0);
    s.handle_from(
        0.0,
        AP.system,
        &heartbeat(AutopilotKind::ArduPilot, 0, false),
    );
    s.engage(0.0);
    let out = s.poll(0.0);
    let req = out
        .iter()
        .find_map(|m| match m {
            MavMessage::PARAM_REQUEST_READ(d) => Some(d.clone()),
            _ => None,
        })
        .expect("PARAM_REQUEST_READ");
    assert_eq!(req.param_index, -1);
    assert_eq!(&req.param_id.to_str().unwrap(), &"GUID_OPTIONS");
    assert_eq!(req.target_system, AP.system);
    let pv = decode_from(
        AP.system,
        AP.component,
        &messages::param_value(
            "GUID_OPTIONS",
            guid_options,
            MavParamType::MAV_PARAM_TYPE_INT32,
            900,
            10,
        )
        .unwrap(),
    );
    s.handle_from(0.1, AP.system, &pv);
    let out = s.poll(0.1);
    (s, out)
}

#[test]
fn ardupilot_refuses_without_guid_options_bit_3() {
    let (s, out) = ardupilot_to_param(0.0);
    assert!(commands(&out).is_empty(), "no mode switch, no arming");
    let m = s.failure().expect("refused");
    assert!(m.contains("GUID_OPTIONS = 0 lacks bit 3"), "{m}");
    assert!(m.contains("climb rate"), "{m}");
    // Other bits set but not bit 3: still refused.
    let (s, _) = ardupilot_to_param(7.0);
    assert!(s.failure().unwrap().contains("set GUID_OPTIONS to 15"));
}

const F32: MavParamType = MavParamType::MAV_PARAM_TYPE_REAL32;

/// The PARAM_REQUEST_READ in `out`, which must be for `name`, answered with `v` of type
/// `ty` at `t`; what the session sends next.
fn answer(
    s: &mut Session,
    out: &[MavMessage],
    t: f64,
    name: &str,
    v: f32,
    ty: MavParamType,
) -> Vec<MavMessage> {
    let names: Vec<String> = out
        .iter()
        .filter_map(|m| match m {
            MavMessage::PARAM_REQUEST_READ(d) => Some(d.param_id.to_str().unwrap().to_string()),
            _ => None,
        })
        .collect();
    assert_eq!(names, vec![name.to_string()]);
    assert!(
        commands(out).is_empty(),
        "no mode switch before {name} is read"
    );
    let pv = decode_from(
        AP.system,
        AP.component,
        &messages::param_value(name, v, ty, 900, 11).unwrap(),
    );
    s.handle_from(t, AP.system, &pv);
    s.poll(t)
}

/// After GUID_OPTIONS: the thrust path's parameters as ArduCopter SITL has them once slung's
/// requirements are met (ATC_ANGLE_BOOST 0 as INT8, MOT_BAT_VOLT_MAX 0, MOT_THST_HOVER
/// `hover`, MOT_THST_EXPO 0.65); what the session sends next.
fn answer_thrust_params(
    s: &mut Session,
    out: &[MavMessage],
    t: f64,
    hover: f32,
) -> Vec<MavMessage> {
    use MavParamType::MAV_PARAM_TYPE_INT8 as I8;
    let out = answer(s, out, t, "ATC_ANGLE_BOOST", 0.0, I8);
    let out = answer(s, &out, t, "MOT_BAT_VOLT_MAX", 0.0, F32);
    let out = answer(s, &out, t, "MOT_THST_HOVER", hover, F32);
    answer(s, &out, t, "MOT_THST_EXPO", 0.65, F32)
}

/// The thrust parameters answered well, then `GUID_TIMEOUT` = `v`, then no input shaping
/// (`ATC_ACCEL_R_MAX` = `ATC_ACCEL_P_MAX` = 0).
fn answer_guid_timeout(s: &mut Session, out: &[MavMessage], t: f64, v: f32) -> Vec<MavMessage> {
    let out = answer_thrust_params(s, out, t, HOVER as f32);
    let out = answer(s, &out, t, "GUID_TIMEOUT", v, F32);
    answer_accel_max(s, &out, t, 0.0, 0.0)
}

/// `ATC_ACCEL_R_MAX` = `r`, then `ATC_ACCEL_P_MAX` = `p` [cdeg/s²]; what the session sends next.
fn answer_accel_max(
    s: &mut Session,
    out: &[MavMessage],
    t: f64,
    r: f32,
    p: f32,
) -> Vec<MavMessage> {
    let out = answer(s, out, t, "ATC_ACCEL_R_MAX", r, F32);
    answer(s, &out, t, "ATC_ACCEL_P_MAX", p, F32)
}

/// ArduCopter's input shaping slews the body rates slung commands (measured on ArduCopter
/// 4.7 SITL at its default 110000 cdeg/s²: the pitch rate ramped at 17–19 rad/s², and 1
/// figure-eight in 5 ended in a ±0.5 rad pitch oscillation): each of `ATC_ACCEL_R_MAX` and
/// `ATC_ACCEL_P_MAX` above 0 is a warning naming the limit in rad/s² and the value to set;
/// the flight goes on.
#[test]
fn ardupilot_input_shaping_of_body_rates_is_warned_about() {
    let (mut s, out) = ardupilot_to_param(8.0);
    let out = answer_thrust_params(&mut s, &out, 0.15, HOVER as f32);
    let out = answer(&mut s, &out, 0.15, "GUID_TIMEOUT", 0.5, F32);
    let out = answer_accel_max(&mut s, &out, 0.15, 110000.0, 110000.0);
    assert_eq!(
        commands(&out),
        vec![(MavCmd::MAV_CMD_DO_SET_MODE, 1.0, 20.0, 0.0)],
        "warned, not refused"
    );
    let w = warnings(&mut s);
    assert_eq!(w.len(), 2, "{w:?}");
    for (w, name, axis) in [
        (&w[0], "ATC_ACCEL_R_MAX", "roll"),
        (&w[1], "ATC_ACCEL_P_MAX", "pitch"),
    ] {
        assert!(w.contains(&format!("{name} = 110000 cdeg/s²")), "{w}");
        assert!(
            w.contains(&format!("slews slung's {axis} rate at most 19.2 rad/s²")),
            "{w}"
        );
        assert!(w.contains(&format!("set {name} to 0")), "{w}");
        assert!(!w.contains("  "), "{w}");
    }
    // Off: quiet.
    let (mut s, out) = ardupilot_to_param(8.0);
    let out = answer_guid_timeout(&mut s, &out, 0.15, 0.5);
    assert_eq!(commands(&out).len(), 1);
    assert!(warnings(&mut s).is_empty());
}

fn warnings(s: &mut Session) -> Vec<String> {
    s.take_events()
        .into_iter()
        .filter_map(|e| match e {
            slung::link::session::SessionEvent::Warning(w) => Some(w),
            _ => None,
        })
        .collect()
}

/// GUID_TIMEOUT is read and reported at engage: ArduCopter's default 3 s means a dead
/// controller's last body rates act for 3 s (measured on the real SITL), so above 1 s it is
/// a warning that names the value to set; unanswered, a warning, and the flight goes on.
#[test]
fn ardupilot_guid_timeout_is_read_and_warned_above_1_s() {
    let (mut s, out) = ardupilot_to_param(8.0);
    let out = answer_guid_timeout(&mut s, &out, 0.15, 3.0);
    assert_eq!(
        commands(&out),
        vec![(MavCmd::MAV_CMD_DO_SET_MODE, 1.0, 20.0, 0.0)]
    );
    let w = warnings(&mut s);
    assert_eq!(w.len(), 1, "{w:?}");
    assert!(w[0].contains("GUID_TIMEOUT = 3.00 s"), "{}", w[0]);
    assert!(w[0].contains("set GUID_TIMEOUT to 0.5"), "{}", w[0]);
    assert_eq!(s.guid_timeout_s(), Some(3.0));

    let (mut s, out) = ardupilot_to_param(8.0);
    let out = answer_guid_timeout(&mut s, &out, 0.15, 0.5);
    assert_eq!(commands(&out).len(), 1);
    assert!(warnings(&mut s).is_empty());

    // No answer: after max_tries a warning, then GUIDED_NOGPS all the same.
    let (mut s, out) = ardupilot_to_param(8.0);
    answer_thrust_params(&mut s, &out, 0.1, HOVER as f32);
    let mut t = 0.1;
    let mut set_mode = Vec::new();
    for _ in 0..20 {
        t += SessionConfig::default().ack_timeout_s;
        set_mode.extend(commands(&s.poll(t)));
        if !set_mode.is_empty() {
            break;
        }
    }
    assert_eq!(
        set_mode,
        vec![(MavCmd::MAV_CMD_DO_SET_MODE, 1.0, 20.0, 0.0)]
    );
    let w = warnings(&mut s);
    assert!(
        w.iter()
            .any(|w| w.contains("did not answer PARAM_REQUEST_READ GUID_TIMEOUT")),
        "{w:?}"
    );
    assert_eq!(s.guid_timeout_s(), None);
}

/// ArduCopter scales thrust-as-thrust on its way to the motors by the angle boost and the
/// battery-voltage compensation (ArduCopter 4.7 SITL: FINDINGS.md, D): slung refuses either,
/// naming the parameter and the value to set, as for GUID_OPTIONS; unanswered, the same.
#[test]
fn ardupilot_thrust_scaling_is_refused_and_hover_thrust_cross_checked() {
    use MavParamType::MAV_PARAM_TYPE_INT8 as I8;
    // ArduCopter's defaults: ATC_ANGLE_BOOST 1.
    let (mut s, out) = ardupilot_to_param(8.0);
    let out = answer(&mut s, &out, 0.15, "ATC_ANGLE_BOOST", 1.0, I8);
    assert!(commands(&out).is_empty(), "no mode switch, no arming");
    let m = s.failure().expect("refused");
    assert!(m.contains("ATC_ANGLE_BOOST = 1"), "{m}");
    assert!(m.contains("set ATC_ANGLE_BOOST to 0 and retry"), "{m}");
    // MOT_BAT_VOLT_MAX 12.8 (copter.parm).
    let (mut s, out) = ardupilot_to_param(8.0);
    let out = answer(&mut s, &out, 0.15, "ATC_ANGLE_BOOST", 0.0, I8);
    let out = answer(&mut s, &out, 0.15, "MOT_BAT_VOLT_MAX", 12.8, F32);
    assert!(commands(&out).is_empty());
    let m = s.failure().expect("refused");
    assert!(m.contains("MOT_BAT_VOLT_MAX = 12.8 V"), "{m}");
    assert!(m.contains("set MOT_BAT_VOLT_MAX to 0 and retry"), "{m}");
    // Unanswered: refused, never GUIDED_NOGPS with an unknown thrust path.
    let (mut s, _) = ardupilot_to_param(8.0);
    let mut t = 0.1;
    let mut sent = Vec::new();
    for _ in 0..20 {
        t += SessionConfig::default().ack_timeout_s;
        sent.extend(commands(&s.poll(t)));
    }
    assert!(sent.is_empty(), "{sent:?}");
    let m = s.failure().expect("refused");
    assert!(
        m.contains("did not answer PARAM_REQUEST_READ ATC_ANGLE_BOOST after 5 tries"),
        "{m}"
    );
    // MOT_THST_HOVER 0.39 (copter.parm) against the config's 0.448: 13 % low, warned; the
    // flight goes on. 0.435 (learned in flight): within 10 %, quiet.
    let (mut s, out) = ardupilot_to_param(8.0);
    let out = answer_thrust_params(&mut s, &out, 0.15, 0.39);
    let w = warnings(&mut s);
    assert_eq!(w.len(), 1, "{w:?}");
    assert!(w[0].contains("MOT_THST_HOVER = 0.390"), "{}", w[0]);
    assert!(w[0].contains("hover at 0.448 (-13 %)"), "{}", w[0]);
    // It names the value to set, and what a wrong one does to ArduCopter's own holds.
    assert!(w[0].contains("set MOT_THST_HOVER to 0.448"), "{}", w[0]);
    assert!(w[0].contains("GUID_TIMEOUT hold"), "{}", w[0]);
    answer(&mut s, &out, 0.2, "GUID_TIMEOUT", 0.5, F32);
    assert!(s.failure().is_none());
    let (mut s, out) = ardupilot_to_param(8.0);
    answer_thrust_params(&mut s, &out, 0.15, 0.435);
    assert!(warnings(&mut s).is_empty());
}

#[test]
fn ardupilot_with_bit_3_goes_to_guided_nogps() {
    let (mut s, out) = ardupilot_to_param(8.0);
    let out = answer_guid_timeout(&mut s, &out, 0.15, 0.5);
    assert_eq!(
        commands(&out),
        vec![(MavCmd::MAV_CMD_DO_SET_MODE, 1.0, 20.0, 0.0)],
        "GUIDED_NOGPS = custom mode 20"
    );
    s.handle_from(
        0.2,
        AP.system,
        &ack(MavCmd::MAV_CMD_DO_SET_MODE, MavResult::MAV_RESULT_ACCEPTED),
    );
    s.handle_from(
        0.3,
        AP.system,
        &heartbeat(AutopilotKind::ArduPilot, 20, false),
    );
    assert_eq!(*s.state(), SessionState::Arming);
    assert_eq!(
        commands(&s.poll(0.3)),
        vec![(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0, 0.0)],
        "--arm given: ARM"
    );
    // Hand-over to hold: BRAKE (17), which holds without RC (LOITER's climb rate is the
    // RC throttle: without RC it descends into the ground); DENIED falls back to LAND (9).
    s.hand_over(1.0, Handover::Hold);
    let out = s.poll(1.0);
    assert_eq!(
        commands(&out),
        vec![(MavCmd::MAV_CMD_DO_SET_MODE, 1.0, 17.0, 0.0)]
    );
    s.handle_from(
        1.1,
        AP.system,
        &ack(MavCmd::MAV_CMD_DO_SET_MODE, MavResult::MAV_RESULT_DENIED),
    );
    let out = s.poll(1.1);
    assert_eq!(
        commands(&out),
        vec![(MavCmd::MAV_CMD_DO_SET_MODE, 1.0, 9.0, 0.0)]
    );
    s.handle_from(
        1.2,
        AP.system,
        &ack(MavCmd::MAV_CMD_DO_SET_MODE, MavResult::MAV_RESULT_ACCEPTED),
    );
    s.handle_from(
        1.3,
        AP.system,
        &heartbeat(AutopilotKind::ArduPilot, 9, true),
    );
    assert_eq!(*s.state(), SessionState::HandedOver(Handover::Land));
}

/// A PX4 session in OFFBOARD asked at 0.5 s to hold: it sends AUTO.LOITER at once.
fn px4_in_offboard_asked_to_hold() -> Session {
    let mut s = Session::new(SessionConfig::default(), SessionOptions::default(), 0.0);
    s.handle_from(
        0.0,
        AP.system,
        &heartbeat(AutopilotKind::Px4, PX4_OFFBOARD, true),
    );
    s.hand_over(0.5, Handover::Hold);
    assert_eq!(
        commands(&s.poll(0.5)),
        vec![(MavCmd::MAV_CMD_DO_SET_MODE, 1.0, 4.0, 3.0)],
        "AUTO.LOITER: main 4, sub 3"
    );
    s
}

#[test]
fn px4_hand_over_to_loiter_and_land() {
    let mut s = px4_in_offboard_asked_to_hold();
    s.handle_from(
        0.6,
        AP.system,
        &ack(MavCmd::MAV_CMD_DO_SET_MODE, MavResult::MAV_RESULT_ACCEPTED),
    );
    s.handle_from(
        0.7,
        AP.system,
        &heartbeat(AutopilotKind::Px4, px4_custom_mode(4, 3), true),
    );
    assert_eq!(*s.state(), SessionState::HandedOver(Handover::Hold));
    s.hand_over(1.0, Handover::Land);
    assert_eq!(
        commands(&s.poll(1.0)),
        vec![(MavCmd::MAV_CMD_DO_SET_MODE, 1.0, 4.0, 6.0)],
        "AUTO.LAND: main 4, sub 6"
    );
}

/// PX4 v1.15 on vision alone (no global position) answers the hold with
/// TEMPORARILY_REJECTED ("Switching to Hold is currently not available"): the session does
/// not retry it (the retries' 0.25 + 0.5 + 1 + 2 s would outlast fly's 3 s
/// `shutdown_timeout_s`, and the stream would stop in offboard) but asks for AUTO.LAND at
/// once, and says why in PX4's words.
#[test]
fn px4_temporarily_rejected_hold_falls_back_to_land_at_once() {
    let mut s = px4_in_offboard_asked_to_hold();
    for m in messages::text_messages(
        1,
        mavlink::dialects::ardupilotmega::MavSeverity::MAV_SEVERITY_CRITICAL,
        "Switching to Hold is currently not available",
    ) {
        s.handle_from(0.55, AP.system, &decode_from(AP.system, AP.component, &m));
    }
    s.handle_from(
        0.6,
        AP.system,
        &ack(
            MavCmd::MAV_CMD_DO_SET_MODE,
            MavResult::MAV_RESULT_TEMPORARILY_REJECTED,
        ),
    );
    assert_eq!(
        commands(&s.poll(0.6)),
        vec![(MavCmd::MAV_CMD_DO_SET_MODE, 1.0, 4.0, 6.0)],
        "AUTO.LAND at once, no retry of the hold"
    );
    let said: Vec<String> = s
        .take_events()
        .into_iter()
        .filter_map(|e| match e {
            slung::link::session::SessionEvent::Info(m) => Some(m),
            _ => None,
        })
        .collect();
    let m = said
        .iter()
        .find(|m| m.contains("falling back to land"))
        .unwrap_or_else(|| panic!("{said:?}"));
    assert!(m.contains("the hold is not available now"), "{m}");
    assert!(
        m.contains("said: \"Switching to Hold is currently not available\""),
        "{m}"
    );
    s.handle_from(
        0.7,
        AP.system,
        &ack(MavCmd::MAV_CMD_DO_SET_MODE, MavResult::MAV_RESULT_ACCEPTED),
    );
    s.handle_from(
        0.8,
        AP.system,
        &heartbeat(AutopilotKind::Px4, px4_custom_mode(4, 6), true),
    );
    assert_eq!(*s.state(), SessionState::HandedOver(Handover::Land));
}

#[test]
fn link_loss_is_detected_from_the_heartbeat() {
    let cfg = SessionConfig::default();
    let mut s = Session::new(cfg.clone(), SessionOptions::default(), 0.0);
    s.handle_from(
        0.0,
        AP.system,
        &heartbeat(AutopilotKind::Px4, PX4_POSCTL, false),
    );
    s.poll(1.0);
    assert!(s.link_ok(1.0));
    s.poll(cfg.link_timeout_s + 0.1);
    assert!(!s.link_ok(cfg.link_timeout_s + 0.1));
    let ev = s.take_events();
    assert!(ev
        .iter()
        .any(|e| matches!(e, slung::link::session::SessionEvent::LinkLost { .. })));
}

#[test]
fn session_config_validation_names_the_field() {
    let c = SessionConfig {
        px4_prestream_s: 0.5,
        ..Default::default()
    };
    let e = c.validate("session").unwrap_err();
    assert_eq!(e.field, "session.px4_prestream_s");
    let c: Result<SessionConfig, _> = toml::from_str("bogus = 1");
    assert!(c.unwrap_err().to_string().contains("bogus"));
}

/// LOITER stays available for a pilot with an RC in the loop, but engaging with it says
/// plainly what it does without one, and the hold then asks for LOITER (5).
#[test]
fn ardupilot_loiter_hold_is_warned_about_at_engage() {
    let cfg = SessionConfig {
        ardupilot_hold: slung::link::session::ArduPilotHold::Loiter,
        ..SessionConfig::default()
    };
    let mut s = Session::new(
        cfg,
        SessionOptions {
            arm: true,
            ..Default::default()
        },
        0.0,
    );
    s.handle_from(
        0.0,
        AP.system,
        &heartbeat(AutopilotKind::ArduPilot, 0, false),
    );
    s.engage(0.0);
    let warned: Vec<String> = s
        .take_events()
        .into_iter()
        .filter_map(|e| match e {
            slung::link::session::SessionEvent::Warning(w) => Some(w),
            _ => None,
        })
        .collect();
    assert_eq!(warned.len(), 1, "{warned:?}");
    assert!(warned[0].contains("RC throttle"), "{}", warned[0]);
    assert!(warned[0].contains("\"brake\""), "{}", warned[0]);
    s.hand_over(1.0, Handover::Hold);
    let set_mode: Vec<_> = commands(&s.poll(1.0))
        .into_iter()
        .filter(|c| c.0 == MavCmd::MAV_CMD_DO_SET_MODE)
        .collect();
    assert_eq!(set_mode, vec![(MavCmd::MAV_CMD_DO_SET_MODE, 1.0, 5.0, 0.0)]);
    // The default is BRAKE, without a warning.
    let mut s = Session::new(
        SessionConfig::default(),
        SessionOptions {
            arm: true,
            ..Default::default()
        },
        0.0,
    );
    s.handle_from(
        0.0,
        AP.system,
        &heartbeat(AutopilotKind::ArduPilot, 0, false),
    );
    s.engage(0.0);
    assert!(!s
        .take_events()
        .iter()
        .any(|e| matches!(e, slung::link::session::SessionEvent::Warning(_))));
}

/// ArduCopter streams no ATTITUDE and no LOCAL_POSITION_NED until asked (measured on 4.7
/// SITL), so engage asks for 50 Hz and 30 Hz with SET_MESSAGE_INTERVAL, and the rates
/// that then arrive are measured from 1 s to 3 s after engage: a warning under 40 Hz of
/// ATTITUDE (the estimator would take the body rates from the commands).
#[test]
#[allow(deprecated)] // REQUEST_DATA_STREAM: superseded, but ArduPilot obeys it.
fn ardupilot_telemetry_is_requested_at_engage_and_its_rates_checked() {
    use mavlink::dialects::ardupilotmega as apm;
    let attitude = || {
        decode_from(
            AP.system,
            AP.component,
            &MavMessage::ATTITUDE(apm::ATTITUDE_DATA {
                time_boot_ms: 1,
                roll: 0.0,
                pitch: 0.0,
                yaw: 0.0,
                rollspeed: 0.0,
                pitchspeed: 0.0,
                yawspeed: 0.0,
            }),
        )
    };
    let local = || {
        decode_from(
            AP.system,
            AP.component,
            &MavMessage::LOCAL_POSITION_NED(apm::LOCAL_POSITION_NED_DATA {
                time_boot_ms: 1,
                x: 0.0,
                y: 0.0,
                z: -1.0,
                vx: 0.0,
                vy: 0.0,
                vz: 0.0,
            }),
        )
    };
    // (ATTITUDE, LOCAL_POSITION_NED) rates before and after a REQUEST_DATA_STREAM [Hz],
    // whether slung falls back to it, and whether it warns in the end.
    let cases = [
        // ArduCopter 4.7 SITL: SET_MESSAGE_INTERVAL obeyed.
        ((50.0, 30.0), (50.0, 30.0), false, false),
        // Neither request obeyed: one fallback, then the warning.
        ((10.0, 0.0), (10.0, 0.0), true, true),
        // Only the older request obeyed (an older ArduPilot): the fallback fixes it.
        ((10.0, 0.0), (50.0, 30.0), true, false),
    ];
    for (before, after, falls_back, warned) in cases {
        let mut s = Session::new(
            SessionConfig::default(),
            SessionOptions {
                arm: true,
                ..Default::default()
            },
            0.0,
        );
        s.handle_from(
            0.0,
            AP.system,
            &heartbeat(AutopilotKind::ArduPilot, 0, false),
        );
        s.engage(0.0);
        let asked: Vec<(f32, f32)> = commands(&s.poll(0.0))
            .into_iter()
            .filter(|c| c.0 == MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL)
            .map(|c| (c.1, c.2))
            .collect();
        assert_eq!(asked, vec![(30.0, 20_000.0), (32.0, 33_333.0)]);
        s.take_events();
        // 7 s of telemetry at the given rates.
        let mut t = 0.0;
        let (mut na, mut nl) = (0.0, 0.0);
        let mut streams = Vec::new();
        let mut fell_back_at = None;
        while t < 7.0 {
            t += 1e-3;
            let (att_hz, lpos_hz) = if fell_back_at.is_some() {
                after
            } else {
                before
            };
            if t * att_hz >= na + 1.0 {
                na += 1.0;
                s.handle_from(t, AP.system, &attitude());
            } else if na > t * att_hz + 1.0 {
                na = (t * att_hz).floor();
            }
            if lpos_hz > 0.0 && t * lpos_hz >= nl + 1.0 {
                nl += 1.0;
                s.handle_from(t, AP.system, &local());
            }
            for m in s.poll(t) {
                if let MavMessage::REQUEST_DATA_STREAM(d) = m {
                    streams.push((d.req_stream_id as u8, d.req_message_rate, d.start_stop));
                    assert_eq!(
                        (d.target_system, d.target_component),
                        (AP.system, AP.component)
                    );
                    fell_back_at.get_or_insert(t);
                    na = (t * after.0).floor();
                    nl = (t * after.1).floor();
                }
            }
        }
        if falls_back {
            // EXTRA1 (ATTITUDE) at 50 Hz, POSITION (LOCAL_POSITION_NED) at 30 Hz, once,
            // when the first measurement (1 s to 3 s after engage) came short.
            assert_eq!(streams, vec![(10, 50, 1), (6, 30, 1)]);
            assert!(
                (fell_back_at.unwrap() - 3.0).abs() < 0.01,
                "{fell_back_at:?}"
            );
        } else {
            assert!(streams.is_empty(), "{streams:?}");
        }
        let hz = s.telemetry_hz().expect("measured");
        assert!((hz[0] - after.0).abs() <= 1.0, "{hz:?}");
        assert!((hz[1] - after.1).abs() <= 1.0, "{hz:?}");
        let w = warnings(&mut s);
        assert_eq!(
            w.iter().any(|w| w.contains("ATTITUDE under 40 Hz")),
            warned,
            "{w:?}"
        );
    }
}

/// A refused SET_MESSAGE_INTERVAL (UNSUPPORTED) makes ArduPilot's session fall back to
/// REQUEST_DATA_STREAM at once, once for both refusals, without the refusal warning.
#[test]
#[allow(deprecated)] // REQUEST_DATA_STREAM: superseded, but ArduPilot obeys it.
fn ardupilot_refused_message_interval_falls_back_to_request_data_stream() {
    let mut s = Session::new(SessionConfig::default(), SessionOptions::default(), 0.0);
    s.handle_from(
        0.0,
        AP.system,
        &heartbeat(AutopilotKind::ArduPilot, 0, false),
    );
    s.engage(0.0);
    s.poll(0.0);
    s.take_events();
    let mut streams = Vec::new();
    for k in 0..2 {
        let t = 0.1 + 0.01 * k as f64;
        s.handle_from(
            t,
            AP.system,
            &ack(
                MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
                MavResult::MAV_RESULT_UNSUPPORTED,
            ),
        );
        for m in s.poll(t) {
            if let MavMessage::REQUEST_DATA_STREAM(d) = m {
                streams.push((d.req_stream_id as u8, d.req_message_rate));
            }
        }
    }
    assert_eq!(streams, vec![(10, 50), (6, 30)]);
    assert!(warnings(&mut s).is_empty());
}

/// A PX4 heartbeat in OFFBOARD with `status` (UNINIT while its preflight checks fail).
fn px4_heartbeat_with(status: MavState, armed: bool) -> Inbound {
    decode_from(
        AP.system,
        AP.component,
        &messages::autopilot_heartbeat(&AutopilotStatus {
            autopilot: AutopilotKind::Px4,
            vehicle_type: MavType::MAV_TYPE_QUADROTOR,
            armed,
            custom_mode: PX4_OFFBOARD,
            system_status: status,
        }),
    )
}

/// PX4's refusal as v1.15 SITL sends it after a refused ARM: two STATUSTEXT chunks.
fn px4_refusal_words(s: &mut Session, t: f64, id: u16) {
    for m in messages::text_messages(
        id,
        mavlink::dialects::ardupilotmega::MavSeverity::MAV_SEVERITY_CRITICAL,
        "Arming denied: Resolve system health failures first\t",
    ) {
        s.handle_from(t, AP.system, &decode_from(AP.system, AP.component, &m));
    }
}

/// Engage a PX4 session to the point of arming (OFFBOARD acknowledged and confirmed by a
/// heartbeat whose system_status is `status`); returns the time reached.
fn px4_to_arming(s: &mut Session, status: MavState) -> f64 {
    let mut t = 0.0;
    s.handle_from(t, AP.system, &px4_heartbeat_with(status, false));
    s.engage(t);
    while t < 3.0 && *s.state() != SessionState::Arming {
        s.note_setpoint_sent(t);
        for (cmd, ..) in commands(&s.poll(t)) {
            assert_eq!(cmd, MavCmd::MAV_CMD_DO_SET_MODE);
            s.handle_from(t, AP.system, &ack(cmd, MavResult::MAV_RESULT_ACCEPTED));
            s.handle_from(t, AP.system, &px4_heartbeat_with(status, false));
        }
        t += 0.0125;
    }
    assert_eq!(*s.state(), SessionState::Arming);
    t
}

#[test]
fn px4_is_armed_only_once_it_reports_ready_and_its_words_are_shown() {
    // PX4 v1.15 SITL: heartbeat UNINIT for 37-39 s after boot, ARM TEMPORARILY_REJECTED
    // until then. slung waits (no ARM sent), says why, and arms at STANDBY.
    let opts = SessionOptions {
        arm: true,
        ..Default::default()
    };
    let mut s = Session::new(SessionConfig::default(), opts, 0.0);
    let mut t = px4_to_arming(&mut s, MavState::MAV_STATE_UNINIT);
    let mut infos = Vec::new();
    let mut said = Vec::new();
    let mut arms = Vec::new();
    let ready_at = 40.0;
    while t < 45.0 && !s.is_active() {
        s.note_setpoint_sent(t);
        if (t * 80.0).round() as i64 % 80 == 0 {
            let status = if t >= ready_at {
                MavState::MAV_STATE_STANDBY
            } else {
                MavState::MAV_STATE_UNINIT
            };
            s.handle_from(t, AP.system, &px4_heartbeat_with(status, !arms.is_empty()));
            if t > 10.0 && t < 11.0 {
                px4_refusal_words(&mut s, t, 3);
            }
        }
        for (cmd, p1, ..) in commands(&s.poll(t)) {
            assert_eq!((cmd, p1), (MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0));
            arms.push(t);
            s.handle_from(t, AP.system, &ack(cmd, MavResult::MAV_RESULT_ACCEPTED));
        }
        for e in s.take_events() {
            match e {
                slung::link::session::SessionEvent::Info(m) => infos.push(m),
                slung::link::session::SessionEvent::Said(w) => said.push(w.text),
                _ => {}
            }
        }
        t += 0.0125;
    }
    assert!(s.is_active(), "{:?} {infos:?}", s.state());
    assert_eq!(arms.len(), 1, "one ARM, at STANDBY: {arms:?}");
    assert!(arms[0] >= ready_at && arms[0] < ready_at + 0.1, "{arms:?}");
    let waiting: Vec<_> = infos
        .iter()
        .filter(|m| m.contains("waiting for PX4"))
        .collect();
    assert_eq!(waiting.len(), 1, "said once: {infos:?}");
    assert!(
        waiting[0].contains("system_status UNINIT"),
        "{}",
        waiting[0]
    );
    assert_eq!(
        said,
        vec!["Arming denied: Resolve system health failures first".to_string()]
    );
}

#[test]
fn px4_not_ready_within_the_limit_fails_with_its_own_words() {
    let cfg = SessionConfig {
        ready_timeout_s: 20.0,
        ..Default::default()
    };
    let opts = SessionOptions {
        arm: true,
        ..Default::default()
    };
    let mut s = Session::new(cfg, opts, 0.0);
    let mut t = px4_to_arming(&mut s, MavState::MAV_STATE_UNINIT);
    let t_arming = t;
    while t < 60.0 && !s.is_finished() {
        s.note_setpoint_sent(t);
        if (t * 80.0).round() as i64 % 80 == 0 {
            s.handle_from(
                t,
                AP.system,
                &px4_heartbeat_with(MavState::MAV_STATE_UNINIT, false),
            );
            px4_refusal_words(&mut s, t, 9);
        }
        assert!(commands(&s.poll(t)).is_empty(), "no ARM while not ready");
        t += 0.0125;
    }
    assert!(
        (t - t_arming - 20.0).abs() < 0.1,
        "gave up after ready_timeout_s: {t} {t_arming}"
    );
    assert_eq!(
        s.failure(),
        Some(
            "PX4 was not ready to arm within 20 s: its heartbeat reports system_status UNINIT \
             (ready is STANDBY); PX4 said: \"Arming denied: Resolve system health failures \
             first\""
        )
    );
}

#[test]
fn px4_arm_temporarily_rejected_at_standby_is_retried_within_the_limit() {
    // Ready by its heartbeat, yet refused for a while (a check between two heartbeats):
    // retried past max_tries, at most every 2 s, and armed once PX4 accepts.
    let opts = SessionOptions {
        arm: true,
        ..Default::default()
    };
    let mut s = Session::new(SessionConfig::default(), opts, 0.0);
    let mut t = px4_to_arming(&mut s, MavState::MAV_STATE_STANDBY);
    let t0 = t;
    let mut arms = Vec::new();
    while t < t0 + 30.0 && !s.is_active() {
        s.note_setpoint_sent(t);
        for (cmd, ..) in commands(&s.poll(t)) {
            arms.push(t);
            let r = if t < t0 + 15.0 {
                MavResult::MAV_RESULT_TEMPORARILY_REJECTED
            } else {
                MavResult::MAV_RESULT_ACCEPTED
            };
            s.handle_from(t, AP.system, &ack(cmd, r));
            s.handle_from(
                t,
                AP.system,
                &px4_heartbeat_with(
                    MavState::MAV_STATE_STANDBY,
                    r == MavResult::MAV_RESULT_ACCEPTED,
                ),
            );
        }
        t += 0.0125;
    }
    assert!(s.is_active(), "{:?}", s.state());
    assert!(
        arms.len() > SessionConfig::default().max_tries as usize,
        "{arms:?}"
    );
    assert!(
        arms.windows(2).all(|w| w[1] - w[0] <= 2.0 + 0.02),
        "retries at most 2 s apart: {arms:?}"
    );
}

/// The PARAM_REQUEST_READ names in `out`.
fn param_reads(out: &[MavMessage]) -> Vec<String> {
    out.iter()
        .filter_map(|m| match m {
            MavMessage::PARAM_REQUEST_READ(d) => Some(d.param_id.to_str().unwrap().to_string()),
            _ => None,
        })
        .collect()
}

#[test]
fn px4_offboard_loss_parameters_are_read_beside_the_engagement_and_judged() {
    let mut s = Session::new(SessionConfig::default(), SessionOptions::default(), 0.0);
    s.handle_from(
        0.0,
        AP.system,
        &heartbeat(AutopilotKind::Px4, PX4_POSCTL, false),
    );
    s.engage(0.0);
    // PX4 v1.15's defaults, integers bytewise as PX4 sends them.
    let answer = |name: &str| -> Option<MavMessage> {
        let int = |v: i32| (f32::from_bits(v as u32), MavParamType::MAV_PARAM_TYPE_INT32);
        let real = |v: f32| (v, MavParamType::MAV_PARAM_TYPE_REAL32);
        let (v, ty) = match name {
            "COM_OF_LOSS_T" => real(1.0),
            "COM_OBL_RC_ACT" => int(0),
            "COM_RCL_EXCEPT" => int(0),
            "NAV_RCL_ACT" => int(2),
            "MPC_THR_HOVER" => real(0.5),
            _ => return None,
        };
        messages::param_value(name, v, ty, 5, 0).ok()
    };
    let mut t = 0.0;
    let mut read = Vec::new();
    let mut offboard_at = None;
    let mut warnings = Vec::new();
    while t < 6.0 {
        s.note_setpoint_sent(t);
        let out = s.poll(t);
        for (cmd, ..) in commands(&out) {
            if cmd == MavCmd::MAV_CMD_DO_SET_MODE {
                offboard_at.get_or_insert(t);
            }
        }
        for name in param_reads(&out) {
            read.push(name.clone());
            // The first read of each is lost; its retry is answered.
            if read.iter().filter(|n| **n == name).count() > 1 {
                let m = answer(&name).unwrap();
                s.handle_from(t, AP.system, &decode_from(AP.system, AP.component, &m));
            }
        }
        for e in s.take_events() {
            if let slung::link::session::SessionEvent::Warning(w) = e {
                warnings.push(w);
            }
        }
        t += 0.0125;
    }
    // The lost answers delayed the reads, not the OFFBOARD request (1 s of setpoints).
    let at = offboard_at.expect("OFFBOARD requested");
    assert!((1.0..1.05).contains(&at), "OFFBOARD at {at}");
    let distinct: Vec<&String> = read.iter().step_by(2).collect();
    assert_eq!(
        distinct,
        [
            "COM_OF_LOSS_T",
            "COM_OBL_RC_ACT",
            "COM_RCL_EXCEPT",
            "NAV_RCL_ACT",
            "MPC_THR_HOVER"
        ],
        "read one by one, each retried after the 1 s ack timeout: {read:?}"
    );
    assert_eq!(warnings.len(), 1, "{warnings:?}");
    assert!(
        warnings[0].starts_with(
            "PX4 COM_OBL_RC_ACT = 0: on offboard loss PX4 switches to \
                                 Position mode"
        ) && warnings[0].contains("Set COM_OBL_RC_ACT to 5 (Hold)"),
        "{}",
        warnings[0]
    );
}

/// The SET_MESSAGE_INTERVAL requests a session sends at discovery: (message id, interval
/// [µs]) of each.
fn interval_requests(kind: AutopilotKind, opts: SessionOptions) -> Vec<(f32, f32)> {
    let mut s = Session::new(SessionConfig::default(), opts, 0.0);
    s.handle_from(0.0, AP.system, &heartbeat(kind, 0, false));
    s.poll(0.0)
        .iter()
        .filter_map(|m| match m {
            MavMessage::COMMAND_LONG(c) if c.command == MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL => {
                assert_eq!((c.target_system, c.target_component), (1, 1));
                Some((c.param1, c.param2))
            }
            _ => None,
        })
        .collect()
}

/// With `vehicle_source = "autopilot"`, fly asks PX4 for its ODOMETRY (331) at 100 Hz: PX4
/// sends 30 Hz on its onboard link unless asked, and on PX4 SIH the hover on EKF2's pose
/// was 14.0–14.3 mm at 30 Hz against 9.3–16.9 mm (median 11.8) at 100 Hz. Not asked
/// otherwise, and ArduPilot
/// keeps its LOCAL_POSITION_NED at the telemetry request's 30 Hz.
#[test]
fn px4_is_asked_for_its_pose_at_the_rate_fly_flies_on_it() {
    let pose = SessionOptions {
        pose_hz: Some(slung::fly::config::FlyConfig::default().autopilot_pose_hz),
        ..Default::default()
    };
    assert_eq!(
        interval_requests(AutopilotKind::Px4, pose),
        vec![(331.0, 10_000.0)]
    );
    assert!(interval_requests(AutopilotKind::Px4, SessionOptions::default()).is_empty());
    let ardupilot = interval_requests(AutopilotKind::ArduPilot, pose);
    assert!(
        !ardupilot.iter().any(|r| r.0 == 331.0) && ardupilot.contains(&(32.0, 33_333.0)),
        "{ardupilot:?}"
    );
}
