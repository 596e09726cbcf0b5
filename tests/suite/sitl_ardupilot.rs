//! The ArduPilot personality does what ArduCopter does without RC (throttle stick at
//! minimum): LOITER and ALT_HOLD descend at the pilot's full descent rate to the ground and
//! disarm after DISARM_DELAY, STABILIZE falls, BRAKE holds, LAND descends at LAND_SPEED,
//! GUIDED holds a position target; GUID_TIMEOUT levels and holds altitude in GUIDED_NOGPS
//! without leaving it; thrust as thrust gets the angle boost and the battery-voltage
//! compensation; its parameters are readable and settable; its stream rates follow
//! SET_MESSAGE_INTERVAL and REQUEST_DATA_STREAM. Pure: the state machine or the Sim, no
//! sockets; every figure is plant time.

#![allow(deprecated)] // MavDataStream / REQUEST_DATA_STREAM: superseded, ArduPilot obeys them.

use mavlink::dialects::ardupilotmega::{
    AttitudeTargetTypemask, MavCmd, MavDataStream, MavFrame, MavMessage, MavParamType,
    PositionTargetTypemask, COMMAND_LONG_DATA, PARAM_REQUEST_LIST_DATA, PARAM_REQUEST_READ_DATA,
    PARAM_SET_DATA, REQUEST_DATA_STREAM_DATA, SET_ATTITUDE_TARGET_DATA,
    SET_POSITION_TARGET_LOCAL_NED_DATA,
};
use mavlink::MavHeader;
use nalgebra::Vector3;
use slung::link::messages::{self as lm, LocalTarget, Target};
use slung::model::Params;
use slung::sitl::autopilot::{ardupilot, battery_compensation, Outgoing};
use slung::sitl::{Autopilot, AutopilotSettings, FlightMode, Personality, PlantState};
use slung::sitl::{Sim, SitlConfig};

const GCS: MavHeader = MavHeader {
    system_id: 255,
    component_id: 190,
    sequence: 0,
};
const VEHICLE: Target = Target {
    system: 1,
    component: 1,
};

fn cmd(command: MavCmd, p1: f32, p2: f32) -> MavMessage {
    MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1: p1,
        param2: p2,
        command,
        target_system: 1,
        target_component: 1,
        ..COMMAND_LONG_DATA::DEFAULT
    })
}

fn set_mode(mode: u32) -> MavMessage {
    cmd(MavCmd::MAV_CMD_DO_SET_MODE, 1.0, mode as f32)
}

fn arm() -> MavMessage {
    cmd(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0)
}

fn rate_sp(p: f32, thrust: f32) -> MavMessage {
    MavMessage::SET_ATTITUDE_TARGET(SET_ATTITUDE_TARGET_DATA {
        body_roll_rate: p,
        thrust,
        target_system: 1,
        target_component: 1,
        type_mask: AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE,
        q: [1.0, 0.0, 0.0, 0.0],
        ..SET_ATTITUDE_TARGET_DATA::DEFAULT
    })
}

/// An ArduPilot SITL hovering (in BRAKE, armed) at NED (0, 0, `z`) with the load below.
fn airborne_at(z: f64) -> SitlConfig {
    let mut c = SitlConfig {
        start_airborne: true,
        start_position: [0.0, 0.0, z],
        ..SitlConfig::default()
    };
    c.autopilot.personality = Personality::Ardupilot;
    c
}

/// Advance `sim` to `t_end` in 10 ms steps, calling `each` with every snapshot.
fn run(sim: &mut Sim, t_end: f64, mut each: impl FnMut(&slung::sitl::Snapshot)) {
    while sim.time() < t_end - 1e-9 {
        let t = sim.time() + 0.01;
        sim.advance_to(t);
        each(&sim.snapshot());
    }
}

/// Mean descent speed [m/s] while the vehicle passed from z = `from` down to z = `to`.
fn descent_speed(trace: &[(f64, f64)], from: f64, to: f64) -> f64 {
    let a = trace.iter().find(|p| p.1 >= from).expect("passed `from`");
    let b = trace.iter().find(|p| p.1 >= to).expect("passed `to`");
    (b.1 - a.1) / (b.0 - a.0)
}

/// LOITER (5) or ALT_HOLD (2) from a hover at 6 m: (trace of (t, z), touchdown time, the
/// time of the disarm, the largest horizontal offset [m], the mode at the end).
fn descend_in(mode: u32) -> (Vec<(f64, f64)>, f64, Option<f64>, f64, FlightMode) {
    let mut sim = Sim::new(airborne_at(-6.0)).unwrap();
    sim.advance_to(1.0);
    sim.receive(GCS, set_mode(mode));
    let mut trace = Vec::new();
    let mut touchdown = None;
    let mut disarmed = None;
    let mut xy: f64 = 0.0;
    run(&mut sim, 20.0, |s| {
        trace.push((s.t, s.state.r.z));
        xy = xy.max(s.state.r.xy().norm());
        if touchdown.is_none() && s.state.r.z >= 0.0 {
            touchdown = Some(s.t);
        }
        if disarmed.is_none() && !s.armed {
            disarmed = Some(s.t);
        }
    });
    let mode = sim.snapshot().mode;
    (
        trace,
        touchdown.expect("reached the ground"),
        disarmed,
        xy,
        mode,
    )
}

#[test]
fn loiter_without_rc_descends_at_the_pilot_rate_lands_and_disarms_after_disarm_delay() {
    let (trace, touchdown, disarmed, xy, mode) = descend_in(ardupilot::LOITER);
    let v = descent_speed(&trace, -5.0, -2.0);
    eprintln!("LOITER: descent {v:.2} m/s, touchdown at {touchdown:.2} s, disarmed at {disarmed:?}, xy ≤ {xy:.3} m");
    // PILOT_SPEED_DN = 0 → PILOT_SPEED_UP = 2.5 m/s (the real one measured 1.9–2.4 m/s).
    assert!((1.5..=2.6).contains(&v), "descent {v} m/s");
    assert!(
        touchdown < 1.0 + 6.0 / 1.5,
        "on the ground at {touchdown} s"
    );
    assert!(xy < 0.3, "LOITER holds its horizontal position: {xy} m");
    assert_eq!(mode, FlightMode::Position, "still LOITER");
    // Land detector (1 s) + DISARM_DELAY (10 s) with the throttle at minimum.
    let d = disarmed.expect("auto-disarmed") - touchdown;
    assert!((10.5..12.5).contains(&d), "disarmed {d} s after touchdown");
}

#[test]
fn alt_hold_without_rc_descends_at_the_pilot_rate_and_reaches_the_ground() {
    let (trace, touchdown, disarmed, _, mode) = descend_in(ardupilot::ALT_HOLD);
    let v = descent_speed(&trace, -5.0, -2.0);
    eprintln!("ALT_HOLD: descent {v:.2} m/s, touchdown at {touchdown:.2} s");
    assert!((1.5..=2.6).contains(&v), "descent {v} m/s");
    assert!(touchdown < 1.0 + 6.0 / 1.5);
    assert_eq!(mode, FlightMode::AltHold);
    assert!(disarmed.is_some(), "auto-disarmed after DISARM_DELAY");
}

#[test]
fn stabilize_with_the_throttle_at_minimum_idles_and_falls() {
    let mut sim = Sim::new(airborne_at(-3.0)).unwrap();
    sim.advance_to(1.0);
    sim.receive(GCS, set_mode(ardupilot::STABILIZE));
    let mut max_thrust: f64 = 0.0;
    let mut touchdown = None;
    run(&mut sim, 3.0, |s| {
        if s.t > 1.02 {
            max_thrust = max_thrust.max(s.cmd[3]);
        }
        if touchdown.is_none() && s.state.r.z >= 0.0 {
            touchdown = Some(s.t);
        }
    });
    assert_eq!(max_thrust, 0.0, "motors at minimum");
    // Free fall from 3 m: sqrt(2 · 3 / 9.81) = 0.78 s.
    let t = touchdown.expect("fell to the ground") - 1.0;
    assert!(t < 0.9, "fell in {t} s");
}

#[test]
fn brake_holds_position_and_altitude_without_rc() {
    // With 10 % less thrust than commanded, so that holding takes the integrator.
    let mut cfg = airborne_at(-2.0);
    cfg.plant.thrust_factor = 0.9;
    let mut sim = Sim::new(cfg).unwrap();
    sim.advance_to(0.5);
    sim.receive(GCS, set_mode(ardupilot::BRAKE));
    sim.advance_to(1.0);
    let z0 = sim.snapshot().state.r.z;
    let mut dz: f64 = 0.0;
    let mut modes = Vec::new();
    run(&mut sim, 11.0, |s| {
        dz = dz.max((s.state.r.z - z0).abs());
        modes.push(s.mode);
    });
    eprintln!("BRAKE: |z − z0| ≤ {dz:.4} m over 10 s");
    assert!(dz < 0.3, "altitude held within {dz} m");
    assert!(
        modes.iter().all(|m| *m == FlightMode::Hold),
        "stays in BRAKE"
    );
    assert_eq!(sim.snapshot().custom_mode, ardupilot::BRAKE);
    assert!(sim.snapshot().armed);
}

#[test]
fn land_descends_at_land_speed_high_then_land_speed_and_disarms() {
    let mut sim = Sim::new(airborne_at(-12.0)).unwrap();
    sim.advance_to(0.5);
    sim.receive(GCS, set_mode(ardupilot::LAND));
    let mut trace = Vec::new();
    let mut disarmed = None;
    run(&mut sim, 40.0, |s| {
        trace.push((s.t, s.state.r.z));
        if disarmed.is_none() && !s.armed {
            disarmed = Some(s.t);
        }
    });
    let high = descent_speed(&trace, -11.5, -10.5);
    let low = descent_speed(&trace, -8.0, -2.0);
    eprintln!("LAND: {high:.3} m/s above LAND_ALT_LOW, {low:.3} m/s below");
    // LAND_SPEED_HIGH = 0 → WPNAV_SPEED_DN 1.5 m/s above 10 m; LAND_SPEED 0.5 m/s below.
    assert!((high - 1.5).abs() < 0.15, "{high}");
    assert!((low - 0.5).abs() < 0.05, "{low}");
    assert!(disarmed.is_some(), "disarmed on the ground");
    let s = sim.snapshot();
    assert_eq!(s.state.r.z, 0.0);
    assert_eq!(s.mode, FlightMode::Land);
}

#[test]
fn guid_timeout_keeps_the_last_setpoint_then_levels_and_holds_altitude_in_guided_nogps() {
    let mut cfg = airborne_at(-2.0);
    cfg.autopilot.guid_options = 8;
    cfg.autopilot.atc_angle_boost = 0;
    cfg.autopilot.mot_bat_volt_max = 0.0;
    let mut sim = Sim::new(cfg).unwrap();
    sim.advance_to(0.5);
    sim.receive(GCS, set_mode(ardupilot::GUIDED_NOGPS));
    let hover = (Params::default().hover_thrust() / 14.0) as f32;
    // Setpoints at 50 Hz for 1 s: a slow roll (0.05 rad/s) at hover thrust.
    let mut t = 0.5;
    while t < 1.5 {
        t += 0.02;
        sim.advance_to(t);
        sim.receive(GCS, rate_sp(0.05, hover));
    }
    let t_last = sim.time();
    let timeout = t_last + 3.0;
    let mut obeyed_until = 0.0;
    let mut level_at = None;
    let mut z_at_timeout = None;
    let mut dz: f64 = 0.0;
    let mut modes = Vec::new();
    let mut tilt_at_timeout = 0.0;
    run(&mut sim, timeout + 11.5, |s| {
        modes.push(s.mode);
        let obeyed =
            (s.cmd[0] - 0.05).abs() < 1e-6 && (s.cmd[3] - hover as f64 * 14.0).abs() < 1e-4;
        if s.t < timeout - 0.02 {
            assert!(obeyed, "the last setpoint acts at t = {}: {:?}", s.t, s.cmd);
            obeyed_until = s.t;
            tilt_at_timeout = s.state.euler.x;
        } else if s.t > timeout + 0.02 {
            assert!(!obeyed, "no longer obeyed at t = {}", s.t);
            let tilt = s.state.euler.x.abs().max(s.state.euler.y.abs());
            if level_at.is_none() && tilt < 0.02 {
                level_at = Some(s.t);
            }
            let z0 = *z_at_timeout.get_or_insert(s.state.r.z);
            if s.t > timeout + 1.0 {
                dz = dz.max((s.state.r.z - z0).abs());
            }
        }
    });
    let level = level_at.expect("levelled") - timeout;
    eprintln!(
        "GUID_TIMEOUT: obeyed until {:.2} s after the last setpoint, roll {:.3} rad then; level (< 0.02 rad) {level:.2} s after the timeout; |Δz| ≤ {dz:.3} m over 10 s",
        obeyed_until - t_last,
        tilt_at_timeout
    );
    assert!(tilt_at_timeout > 0.1, "the setpoint tilted the vehicle");
    assert!(level < 1.0, "level {level} s after the timeout");
    assert!(dz < 0.3, "altitude held within {dz} m");
    assert!(
        modes.iter().all(|m| *m == FlightMode::Offboard),
        "stays in GUIDED_NOGPS"
    );
    let s = sim.snapshot();
    assert_eq!(s.custom_mode, ardupilot::GUIDED_NOGPS);
    assert!(s.armed && s.failsafe, "armed, timed out");
    // A new setpoint is obeyed again at once.
    sim.receive(GCS, rate_sp(0.0, hover));
    sim.advance_to(sim.time() + 0.01);
    assert!((sim.snapshot().cmd[3] - hover as f64 * 14.0).abs() < 1e-4);
    assert!(!sim.snapshot().failsafe);
}

/// ArduCopter's input shaping of body-rate targets in GUIDED_NOGPS: each roll and pitch
/// rate step is slewed at `ATC_ACCEL_R_MAX` / `ATC_ACCEL_P_MAX` (measured on ArduCopter 4.7
/// SITL at its default 110000 cdeg/s², 19.2 rad/s²: the pitch rate ramped at 17–19 rad/s²
/// through a 3 rad/s swing), so a 2 rad/s pitch step takes 0.10 s; 0 passes it as sent.
/// Yaw is not shaped.
#[test]
fn guided_nogps_slews_body_rate_steps_at_atc_accel_max_unless_0() {
    // (ATC_ACCEL_R_MAX, ATC_ACCEL_P_MAX) [cdeg/s²] as set, None: the default. The
    // plant command's (p, q, r) 0.05 s and 0.15 s after a step to (1, 2, 0.5) rad/s.
    let step = |accel: Option<(f32, f32)>| {
        let mut cfg = airborne_at(-2.0);
        cfg.autopilot.guid_options = 8;
        cfg.autopilot.atc_angle_boost = 0;
        cfg.autopilot.mot_bat_volt_max = 0.0;
        let mut sim = Sim::new(cfg).unwrap();
        if let Some((r, p)) = accel {
            sim.receive(GCS, param_set("ATC_ACCEL_R_MAX", r));
            sim.receive(GCS, param_set("ATC_ACCEL_P_MAX", p));
        }
        sim.advance_to(0.5);
        sim.receive(GCS, set_mode(ardupilot::GUIDED_NOGPS));
        let hover = (Params::default().hover_thrust() / 14.0) as f32;
        sim.receive(GCS, rate_sp(0.0, hover));
        sim.advance_to(0.6);
        let sp = MavMessage::SET_ATTITUDE_TARGET(SET_ATTITUDE_TARGET_DATA {
            body_roll_rate: 1.0,
            body_pitch_rate: 2.0,
            body_yaw_rate: 0.5,
            thrust: hover,
            target_system: 1,
            target_component: 1,
            type_mask: AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE,
            q: [1.0, 0.0, 0.0, 0.0],
            ..SET_ATTITUDE_TARGET_DATA::DEFAULT
        });
        sim.receive(GCS, sp.clone());
        sim.advance_to(0.65);
        let a = sim.snapshot().cmd;
        sim.receive(GCS, sp);
        sim.advance_to(0.75);
        let b = sim.snapshot().cmd;
        ([a[0], a[1], a[2]], [b[0], b[1], b[2]])
    };
    let close = |got: f64, want: f64, tol: f64| (got - want).abs() <= tol;
    // ArduCopter's defaults, 19.2 rad/s² on both axes: 0.96 rad/s after 0.05 s (within
    // one 400 Hz plant step, 0.048), the step's full value after 0.15 s; yaw at once.
    let a = 110000f64 / 100.0 * std::f64::consts::PI / 180.0;
    let (early, late) = step(None);
    assert!(close(early[0], a * 0.05, a * 0.0026), "roll {early:?}");
    assert!(close(early[1], a * 0.05, a * 0.0026), "pitch {early:?}");
    assert!(close(early[2], 0.5, 1e-6), "yaw unshaped {early:?}");
    assert!(
        close(late[0], 1.0, 1e-6) && close(late[1], 2.0, 1e-6),
        "{late:?}"
    );
    // Roll at 54000 (9.4 rad/s²), pitch off: the pitch step at once.
    let (early, _) = step(Some((54000.0, 0.0)));
    let a_r = 540f64 * std::f64::consts::PI / 180.0;
    assert!(close(early[0], a_r * 0.05, a_r * 0.0026), "roll {early:?}");
    assert!(close(early[1], 2.0, 1e-6), "pitch unshaped {early:?}");
    // Both off (what slung asks for): flown as sent.
    let (early, _) = step(Some((0.0, 0.0)));
    assert!(
        close(early[0], 1.0, 1e-6) && close(early[1], 2.0, 1e-6),
        "{early:?}"
    );
}

fn guided_nogps(settings: AutopilotSettings) -> Autopilot {
    let st = level();
    let mut a = Autopilot::new(AutopilotSettings {
        personality: Personality::Ardupilot,
        guid_options: 8,
        ..settings
    });
    a.handle(0.0, &GCS, &arm(), &st);
    a.handle(0.0, &GCS, &set_mode(ardupilot::GUIDED_NOGPS), &st);
    a
}

fn level() -> PlantState {
    PlantState::hover(&Params::default(), Vector3::new(0.0, 0.0, -1.5))
}

/// The thrust [N] delivered for a normalised 0.5 at `state`.
fn delivered(a: &mut Autopilot, state: &PlantState) -> f64 {
    a.handle(0.0, &GCS, &rate_sp(0.0, 0.5), state);
    a.tick(0.0, state).0[3]
}

#[test]
fn angle_boost_multiplies_thrust_by_one_over_cos_tilt_unless_off() {
    let mut tilted = level();
    tilted.euler.x = 30f64.to_radians();
    let no_batt = AutopilotSettings {
        mot_bat_volt_max: 0.0,
        ..AutopilotSettings::default()
    };
    let mut a = guided_nogps(no_batt.clone());
    let f = delivered(&mut a, &tilted);
    let want = 7.0 / 30f64.to_radians().cos();
    eprintln!(
        "angle boost at 30°: {f:.4} N for 7 N commanded ({:.4}×)",
        f / 7.0
    );
    assert!((f / want - 1.0).abs() < 0.01, "{f} N vs {want} N (1.155×)");
    assert!((f / 7.0 - 1.155).abs() < 0.005);
    assert!((delivered(&mut a, &level()) - 7.0).abs() < 1e-9, "1× level");
    let mut off = guided_nogps(AutopilotSettings {
        atc_angle_boost: 0,
        ..no_batt
    });
    let f = delivered(&mut off, &tilted);
    assert!((f - 7.0).abs() < 1e-9, "ATC_ANGLE_BOOST = 0: 1.0×, got {f}");
    // Beyond 60° the boost stops at 2×.
    let mut steep = level();
    steep.euler.x = 70f64.to_radians();
    assert!((delivered(&mut a, &steep) - 14.0).abs() < 1e-9);
}

#[test]
fn battery_voltage_compensation_as_modelled_unless_mot_bat_volt_max_is_0() {
    // ArduPilot's lift_max at 12.6 V of 12.8 V with MOT_THST_EXPO 0.65.
    let v = 12.6 / 12.8;
    let want = 1.0 / (v * (1.0 - 0.65) + 0.65 * v * v);
    assert!((battery_compensation(12.6, 9.6, 12.8, 0.65) - want).abs() < 1e-12);
    let no_boost = AutopilotSettings {
        atc_angle_boost: 0,
        ..AutopilotSettings::default()
    };
    let mut a = guided_nogps(no_boost.clone());
    let f = delivered(&mut a, &level());
    eprintln!(
        "battery compensation at 12.6 V: {:.4}× (model {want:.4}×)",
        f / 7.0
    );
    assert!((f / 7.0 - want).abs() < 1e-6, "{}", f / 7.0);
    assert!((f / 7.0 - 1.026).abs() < 0.001, "about +2.6 %");
    // MOT_BAT_VOLT_MAX = 0, by configuration or live over PARAM_SET: 1.0×.
    let mut off = guided_nogps(AutopilotSettings {
        mot_bat_volt_max: 0.0,
        ..no_boost
    });
    assert!((delivered(&mut off, &level()) - 7.0).abs() < 1e-9);
    a.handle(0.0, &GCS, &param_set("MOT_BAT_VOLT_MAX", 0.0), &level());
    assert!((delivered(&mut a, &level()) - 7.0).abs() < 1e-9);
    // Below MOT_BAT_VOLT_MIN the compensation stops growing; a flat battery (< V_min/4)
    // is treated as none, as ArduPilot does.
    assert_eq!(
        battery_compensation(8.0, 9.6, 12.8, 0.65),
        battery_compensation(9.6, 9.6, 12.8, 0.65)
    );
    assert_eq!(battery_compensation(1.0, 9.6, 12.8, 0.65), 1.0);
}

fn param_set(name: &str, v: f32) -> MavMessage {
    MavMessage::PARAM_SET(PARAM_SET_DATA {
        param_value: v,
        target_system: 1,
        target_component: 1,
        param_id: name.into(),
        param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
    })
}

fn read(a: &mut Autopilot, name: &str, index: i16) -> Option<(String, f32, u16, u16)> {
    let out = a.handle(
        0.0,
        &GCS,
        &MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
            param_index: index,
            target_system: 1,
            target_component: 1,
            param_id: name.into(),
        }),
        &level(),
    );
    match &out[..] {
        [Outgoing {
            msg: MavMessage::PARAM_VALUE(v),
            ..
        }] => Some((
            v.param_id.to_str().unwrap().to_string(),
            v.param_value,
            v.param_index,
            v.param_count,
        )),
        [] => None,
        o => panic!("{o:?}"),
    }
}

#[test]
fn the_new_parameters_are_readable_by_name_and_index_listable_and_settable() {
    let mut a = Autopilot::new(AutopilotSettings {
        personality: Personality::Ardupilot,
        ..AutopilotSettings::default()
    });
    for (name, want) in [
        ("GUID_OPTIONS", 0.0),
        ("GUID_TIMEOUT", 3.0),
        ("ATC_ANGLE_BOOST", 1.0),
        ("ATC_ACCEL_R_MAX", 110000.0),
        ("ATC_ACCEL_P_MAX", 110000.0),
        ("MOT_BAT_VOLT_MAX", 12.8),
        ("MOT_BAT_VOLT_MIN", 9.6),
        ("MOT_THST_HOVER", 0.39),
        ("MOT_THST_EXPO", 0.65),
        ("FS_GCS_ENABLE", 0.0),
        ("PILOT_SPEED_UP", 250.0),
        ("PILOT_SPEED_DN", 0.0),
        ("DISARM_DELAY", 10.0),
        ("LAND_SPEED", 50.0),
        ("LAND_SPEED_HIGH", 0.0),
        ("LAND_ALT_LOW", 1000.0),
    ] {
        let (n, v, i, count) = read(&mut a, name, -1).unwrap_or_else(|| panic!("{name}"));
        assert_eq!(n, name);
        assert_eq!(v, want as f32, "{name}");
        // The same parameter by its index.
        let (n2, v2, i2, count2) = read(&mut a, "", i as i16).unwrap();
        assert_eq!((n2.as_str(), v2, i2, count2), (name, v, i, count));
        assert_eq!(count, 16);
    }
    assert!(read(&mut a, "", 16).is_none(), "index past the end");
    // PARAM_REQUEST_LIST: every one, indices 0..count.
    let list = a.handle(
        0.0,
        &GCS,
        &MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA {
            target_system: 1,
            target_component: 1,
        }),
        &level(),
    );
    let idx: Vec<u16> = list
        .iter()
        .filter_map(|o| match &o.msg {
            MavMessage::PARAM_VALUE(v) => Some(v.param_index),
            _ => None,
        })
        .collect();
    assert_eq!(idx, (0..16).collect::<Vec<_>>());
    // PARAM_SET answered with the new value; integers C-cast in the float.
    for (name, v) in [
        ("ATC_ANGLE_BOOST", 0.0),
        ("MOT_BAT_VOLT_MAX", 0.0),
        ("GUID_TIMEOUT", 1.5),
        ("FS_GCS_ENABLE", 1.0),
        ("PILOT_SPEED_DN", 150.0),
        ("DISARM_DELAY", 5.0),
        ("MOT_THST_HOVER", 0.45),
        ("ATC_ACCEL_P_MAX", 0.0),
        ("ATC_ACCEL_R_MAX", 54000.0),
    ] {
        let out = a.handle(0.0, &GCS, &param_set(name, v), &level());
        assert!(
            matches!(&out[..], [Outgoing { msg: MavMessage::PARAM_VALUE(p), .. }]
                if p.param_value == v && p.param_id.to_str().unwrap() == name),
            "{name}: {out:?}"
        );
        assert_eq!(a.param(name), Some(v));
    }
    // NaN is ignored; the answer carries the unchanged value.
    a.handle(0.0, &GCS, &param_set("GUID_TIMEOUT", f32::NAN), &level());
    assert_eq!(a.param("GUID_TIMEOUT"), Some(1.5));
    // The live GUID_TIMEOUT acts: 1.5 s after entering GUIDED_NOGPS without a setpoint.
    let st = level();
    a.handle(0.0, &GCS, &arm(), &st);
    a.handle(1.0, &GCS, &set_mode(ardupilot::GUIDED_NOGPS), &st);
    a.tick(2.4, &st);
    assert!(!a.guided_timed_out());
    a.tick(2.6, &st);
    assert!(a.guided_timed_out());
    assert_eq!(a.mode(), FlightMode::Offboard);
}

/// Message counts per id over `secs` of plant time at 400 Hz from `t0`.
fn counts(a: &mut Autopilot, t0: f64, secs: f64) -> std::collections::HashMap<u32, usize> {
    let st = level();
    let mut c = std::collections::HashMap::new();
    for k in 0..(secs * 400.0) as usize {
        for o in a.tick(t0 + k as f64 / 400.0, &st).1 {
            *c.entry(mavlink::Message::message_id(&o.msg)).or_default() += 1;
        }
    }
    c
}

#[allow(deprecated)] // REQUEST_DATA_STREAM: superseded, but ArduPilot obeys it.
fn data_stream(id: MavDataStream, hz: u16, start: u8) -> MavMessage {
    MavMessage::REQUEST_DATA_STREAM(REQUEST_DATA_STREAM_DATA {
        req_message_rate: hz,
        target_system: 1,
        target_component: 1,
        req_stream_id: id,
        start_stop: start,
    })
}

#[test]
#[allow(deprecated)]
fn stream_rates_default_low_and_follow_set_message_interval_and_request_data_stream() {
    let st = level();
    let mut a = Autopilot::new(AutopilotSettings {
        personality: Personality::Ardupilot,
        ..AutopilotSettings::default()
    });
    let c = counts(&mut a, 0.0, 10.0);
    let n = |c: &std::collections::HashMap<u32, usize>, id| c.get(&id).copied().unwrap_or(0);
    assert_eq!(n(&c, 0), 10, "HEARTBEAT 1 Hz");
    assert_eq!(n(&c, 30), 100, "ATTITUDE 10 Hz");
    assert_eq!(n(&c, 32), 0, "no LOCAL_POSITION_NED before a request");
    assert_eq!(n(&c, 331), 0, "no ODOMETRY before a request");
    // SET_MESSAGE_INTERVAL: ATTITUDE 50 Hz, LOCAL_POSITION_NED 30 Hz (fly's requests).
    a.handle(
        10.0,
        &GCS,
        &cmd(MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, 30.0, 20_000.0),
        &st,
    );
    a.handle(
        10.0,
        &GCS,
        &cmd(MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, 32.0, 33_333.0),
        &st,
    );
    let c = counts(&mut a, 10.0, 10.0);
    assert_eq!(n(&c, 30), 500, "ATTITUDE 50 Hz");
    assert!(
        (299..=301).contains(&n(&c, 32)),
        "LOCAL_POSITION_NED {}",
        n(&c, 32)
    );
    // Interval 0: back to the default.
    a.handle(
        20.0,
        &GCS,
        &cmd(MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, 30.0, 0.0),
        &st,
    );
    assert_eq!(n(&counts(&mut a, 20.0, 10.0), 30), 100);
    // REQUEST_DATA_STREAM: POSITION at 25 Hz, EXTRA1 (ATTITUDE) at 40 Hz, then EXTRA1 off.
    a.handle(
        30.0,
        &GCS,
        &data_stream(MavDataStream::MAV_DATA_STREAM_POSITION, 25, 1),
        &st,
    );
    a.handle(
        30.0,
        &GCS,
        &data_stream(MavDataStream::MAV_DATA_STREAM_EXTRA1, 40, 1),
        &st,
    );
    let c = counts(&mut a, 30.0, 10.0);
    assert_eq!(n(&c, 32), 250);
    assert_eq!(n(&c, 30), 400);
    assert_eq!(n(&c, 0), 10, "HEARTBEAT is in no stream group");
    a.handle(
        40.0,
        &GCS,
        &data_stream(MavDataStream::MAV_DATA_STREAM_EXTRA1, 40, 0),
        &st,
    );
    a.handle(
        40.0,
        &GCS,
        &data_stream(MavDataStream::MAV_DATA_STREAM_EXTENDED_STATUS, 5, 1),
        &st,
    );
    let c = counts(&mut a, 40.0, 10.0);
    assert_eq!(n(&c, 30), 0, "EXTRA1 stopped");
    assert_eq!(n(&c, 1), 50, "SYS_STATUS in EXTENDED_STATUS at 5 Hz");
    // PX4 ignores REQUEST_DATA_STREAM and keeps its rates.
    let mut p = Autopilot::new(AutopilotSettings::default());
    p.handle(
        0.0,
        &GCS,
        &data_stream(MavDataStream::MAV_DATA_STREAM_ALL, 2, 1),
        &st,
    );
    let c = counts(&mut p, 0.0, 2.0);
    assert_eq!(n(&c, 30), 100, "PX4 ATTITUDE 50 Hz");
    assert!((59..=61).contains(&n(&c, 32)));
    // A configured rate overrides the personality's default.
    let mut d = Autopilot::new(AutopilotSettings {
        personality: Personality::Ardupilot,
        rates: slung::sitl::autopilot::StreamRates {
            local_position_hz: Some(30.0),
            ..Default::default()
        },
        ..AutopilotSettings::default()
    });
    assert!((59..=61).contains(&n(&counts(&mut d, 0.0, 2.0), 32)));
}

fn position_target(what: LocalTarget) -> MavMessage {
    lm::set_position_target_local_ned(VEHICLE, 0, what, None).unwrap()
}

#[test]
fn guided_holds_a_position_target_and_obeys_velocity_until_guid_timeout() {
    let mut cfg = airborne_at(-2.0);
    cfg.plant.thrust_factor = 0.9;
    let mut sim = Sim::new(cfg).unwrap();
    sim.advance_to(0.5);
    sim.receive(GCS, set_mode(ardupilot::GUIDED));
    sim.advance_to(0.6);
    assert_eq!(sim.snapshot().custom_mode, ardupilot::GUIDED);
    // A hold: a position target at the current point.
    let here = sim.snapshot().state.r;
    sim.receive(GCS, position_target(LocalTarget::Position(here.into())));
    let mut err: f64 = 0.0;
    run(&mut sim, 10.6, |s| err = err.max((s.state.r - here).norm()));
    eprintln!("GUIDED position hold: within {err:.3} m for 10 s");
    assert!(err < 0.1, "{err}");
    // 1 m north.
    let north = here + Vector3::new(1.0, 0.0, 0.0);
    sim.receive(GCS, position_target(LocalTarget::Position(north.into())));
    sim.advance_to(18.0);
    let e = (sim.snapshot().state.r - north).norm();
    assert!(e < 0.1, "reached the new target within {e} m");
    // 0.5 m/s east, once: flown for GUID_TIMEOUT (3 s), then stopped.
    sim.receive(GCS, position_target(LocalTarget::Velocity([0.0, 0.5, 0.0])));
    sim.advance_to(20.0);
    let vy = sim.snapshot().state.v_ned().y;
    assert!((vy - 0.5).abs() < 0.1, "flies the velocity: {vy}");
    sim.advance_to(26.0);
    let s = sim.snapshot();
    assert!(s.state.v_ned().norm() < 0.1, "stopped after GUID_TIMEOUT");
    assert!(s.state.r.y > 1.0 && s.state.r.y < 2.2, "{}", s.state.r.y);
    assert_eq!(s.mode, FlightMode::Guided);
    // A NaN target is refused and leaves the vehicle where it is.
    let before = s.counters.rejected_setpoint;
    let mut nan = SET_POSITION_TARGET_LOCAL_NED_DATA {
        x: f32::NAN,
        target_system: 1,
        target_component: 1,
        coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
        type_mask: PositionTargetTypemask::from_bits_truncate(0b1101_1111_1000),
        ..SET_POSITION_TARGET_LOCAL_NED_DATA::DEFAULT
    };
    sim.receive(GCS, MavMessage::SET_POSITION_TARGET_LOCAL_NED(nan.clone()));
    nan.x = 0.0;
    nan.coordinate_frame = MavFrame::MAV_FRAME_GLOBAL;
    sim.receive(GCS, MavMessage::SET_POSITION_TARGET_LOCAL_NED(nan));
    sim.advance_to(27.0);
    assert_eq!(sim.snapshot().counters.rejected_setpoint, before + 2);
    assert!(sim.snapshot().state.r.iter().all(|v| v.is_finite()));
}

#[test]
fn attitude_targets_outside_guided_nogps_are_dropped_not_kept_for_later() {
    let st = level();
    let mut a = Autopilot::new(AutopilotSettings {
        personality: Personality::Ardupilot,
        guid_options: 8,
        atc_angle_boost: 0,
        mot_bat_volt_max: 0.0,
        ..AutopilotSettings::default()
    });
    a.handle(0.0, &GCS, &arm(), &st);
    a.handle(0.0, &GCS, &set_mode(ardupilot::BRAKE), &st);
    a.handle(0.0, &GCS, &rate_sp(1.0, 0.2), &st);
    a.handle(0.01, &GCS, &set_mode(ardupilot::GUIDED_NOGPS), &st);
    let (u, _) = a.tick(0.02, &st);
    // Entering GUIDED_NOGPS: level, climb rate 0 (hover thrust), not the earlier target.
    assert!(u[0].abs() < 1e-9, "{u:?}");
    assert!((u[3] - 1.13 * 9.81).abs() < 0.05, "{u:?}");
    assert_eq!(a.counters().setpoints_outside_offboard, 1);
}
