//! The simulated autopilot as a pure state machine (no sockets): heartbeat encodings of both
//! personalities, arming only by command, PX4's OFFBOARD stream rule, the offboard-loss
//! failsafe, ArduPilot's GUID_OPTIONS, which setpoints are obeyed, and plant-time stamps.
//! (ArduPilot's flight without RC, GUID_TIMEOUT, thrust compensation, parameters and
//! stream groups: tests/suite/sitl_ardupilot.rs.)

use mavlink::dialects::ardupilotmega::{
    AttitudeTargetTypemask, MavAutopilot, MavCmd, MavMessage, MavModeFlag, MavResult, MavType,
    COMMAND_LONG_DATA, PARAM_REQUEST_READ_DATA, PARAM_SET_DATA, SET_ATTITUDE_TARGET_DATA,
};
use mavlink::MavHeader;
use nalgebra::Vector3;
use slung::model::Params;
use slung::sitl::autopilot::{ardupilot, px4, Channel, Outgoing};
use slung::sitl::PlantState;
use slung::sitl::{Autopilot, AutopilotSettings, FlightMode, Personality, Plant, PlantSettings};

const GCS: MavHeader = MavHeader {
    system_id: 255,
    component_id: 190,
    sequence: 0,
};

fn ap(personality: Personality) -> Autopilot {
    Autopilot::new(AutopilotSettings {
        personality,
        ..AutopilotSettings::default()
    })
}

fn hover_state() -> PlantState {
    PlantState::hover(&Params::default(), Vector3::new(0.0, 0.0, -1.5))
}

fn cmd(command: MavCmd, p: [f32; 7]) -> MavMessage {
    MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1: p[0],
        param2: p[1],
        param3: p[2],
        param4: p[3],
        param5: p[4],
        param6: p[5],
        param7: p[6],
        command,
        target_system: 1,
        target_component: 1,
        confirmation: 0,
    })
}

fn arm() -> MavMessage {
    cmd(
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        [1.0, 0., 0., 0., 0., 0., 0.],
    )
}

fn set_mode(main: f32, sub: f32) -> MavMessage {
    cmd(
        MavCmd::MAV_CMD_DO_SET_MODE,
        [1.0, main, sub, 0., 0., 0., 0.],
    )
}

fn rate_sp(q: f32, thrust: f32) -> SET_ATTITUDE_TARGET_DATA {
    SET_ATTITUDE_TARGET_DATA {
        time_boot_ms: 0,
        q: [1.0, 0.0, 0.0, 0.0],
        body_roll_rate: 0.0,
        body_pitch_rate: q,
        body_yaw_rate: 0.0,
        thrust,
        target_system: 1,
        target_component: 1,
        type_mask: AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE,
        thrust_body: [0.0; 3],
    }
}

fn ack_of(out: &[Outgoing], command: MavCmd) -> MavResult {
    let acks: Vec<_> = out
        .iter()
        .filter_map(|o| match &o.msg {
            MavMessage::COMMAND_ACK(a) if a.command == command => Some(a.clone()),
            _ => None,
        })
        .collect();
    assert_eq!(acks.len(), 1, "exactly one ACK for {command:?}: {out:?}");
    assert_eq!(acks[0].target_system, 255);
    assert_eq!(acks[0].target_component, 190);
    acks[0].result
}

fn heartbeat(a: &Autopilot) -> mavlink::dialects::ardupilotmega::HEARTBEAT_DATA {
    match a.heartbeat() {
        MavMessage::HEARTBEAT(h) => h,
        m => panic!("{m:?}"),
    }
}

/// Stream setpoints at 50 Hz from t0 for `secs`, returning the end time.
fn stream(
    a: &mut Autopilot,
    st: &PlantState,
    t0: f64,
    secs: f64,
    sp: &SET_ATTITUDE_TARGET_DATA,
) -> f64 {
    let n = (secs * 50.0).round() as usize;
    let mut t = t0;
    for _ in 0..=n {
        a.handle(t, &GCS, &MavMessage::SET_ATTITUDE_TARGET(sp.clone()), st);
        a.tick(t, st);
        t += 0.02;
    }
    t - 0.02
}

#[test]
fn heartbeat_encodings_px4_and_ardupilot() {
    let st = hover_state();
    let mut a = ap(Personality::Px4);
    let h = heartbeat(&a);
    assert_eq!(h.autopilot, MavAutopilot::MAV_AUTOPILOT_PX4);
    assert_eq!(h.autopilot as u8, 12);
    assert_eq!(h.mavtype, MavType::MAV_TYPE_QUADROTOR);
    assert_eq!(h.base_mode.bits(), 1, "custom mode enabled, disarmed");
    assert_eq!(h.custom_mode, 3 << 16, "POSCTL main mode 3 in bits 16-23");
    a.handle(0.0, &GCS, &arm(), &st);
    a.handle(0.0, &GCS, &set_mode(4.0, 3.0), &st);
    let h = heartbeat(&a);
    assert_eq!(h.base_mode.bits(), 1 | 128, "armed");
    assert_eq!(h.custom_mode, (4 << 16) | (3 << 24), "AUTO.LOITER");
    a.handle(0.0, &GCS, &set_mode(4.0, 6.0), &st);
    assert_eq!(
        heartbeat(&a).custom_mode,
        (4 << 16) | (6 << 24),
        "AUTO.LAND"
    );
    assert_eq!(px4::custom_mode(px4::MAIN_OFFBOARD, 0), 6 << 16);

    let mut a = ap(Personality::Ardupilot);
    let h = heartbeat(&a);
    assert_eq!(h.autopilot as u8, 3);
    assert_eq!(h.mavtype as u8, 2);
    assert_eq!(h.custom_mode, ardupilot::STABILIZE);
    for (mode, want) in [
        (20.0, 20),
        (5.0, 5),
        (9.0, 9),
        (17.0, 17),
        (2.0, 2),
        (0.0, 0),
        (4.0, 4),
    ] {
        let out = a.handle(0.0, &GCS, &set_mode(mode, 0.0), &st);
        assert_eq!(
            ack_of(&out, MavCmd::MAV_CMD_DO_SET_MODE),
            MavResult::MAV_RESULT_ACCEPTED
        );
        assert_eq!(heartbeat(&a).custom_mode, want);
    }
    let out = a.handle(0.0, &GCS, &set_mode(6.0, 0.0), &st);
    assert_eq!(
        ack_of(&out, MavCmd::MAV_CMD_DO_SET_MODE),
        MavResult::MAV_RESULT_UNSUPPORTED,
        "RTL (6) is not simulated"
    );
}

#[test]
fn heartbeat_at_1hz_and_streams_at_their_rates() {
    let st = hover_state();
    let mut a = ap(Personality::Px4);
    let mut counts = std::collections::HashMap::<u32, usize>::new();
    let dt = 1.0 / 400.0;
    for k in 0..(400 * 10) {
        let (_, out) = a.tick(k as f64 * dt, &st);
        for o in out {
            *counts
                .entry(mavlink::Message::message_id(&o.msg))
                .or_default() += 1;
        }
    }
    // 10 s of plant time.
    assert_eq!(counts[&0], 10, "HEARTBEAT at 1 Hz");
    assert_eq!(counts[&30], 500, "ATTITUDE at 50 Hz");
    assert!(
        (299..=301).contains(&counts[&32]),
        "LOCAL_POSITION_NED at 30 Hz"
    );
    assert!((299..=301).contains(&counts[&331]), "ODOMETRY at 30 Hz");
    assert_eq!(
        counts[&138],
        2 * 2000,
        "ATT_POS_MOCAP at 200 Hz for 2 bodies"
    );

    // SET_MESSAGE_INTERVAL: ATTITUDE at 100 Hz (10 000 µs), LOCAL_POSITION_NED off.
    let out = a.handle(
        10.0,
        &GCS,
        &cmd(
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
            [30.0, 10_000.0, 0., 0., 0., 0., 0.],
        ),
        &st,
    );
    assert_eq!(
        ack_of(&out, MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL),
        MavResult::MAV_RESULT_ACCEPTED
    );
    let out = a.handle(
        10.0,
        &GCS,
        &cmd(
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
            [32.0, -1.0, 0., 0., 0., 0., 0.],
        ),
        &st,
    );
    assert_eq!(
        ack_of(&out, MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL),
        MavResult::MAV_RESULT_ACCEPTED
    );
    let mut att = 0;
    let mut lpos = 0;
    for k in 0..400 {
        let (_, out) = a.tick(10.0 + k as f64 * dt, &st);
        for o in out {
            match o.msg {
                MavMessage::ATTITUDE(_) => att += 1,
                MavMessage::LOCAL_POSITION_NED(_) => lpos += 1,
                _ => {}
            }
        }
    }
    assert_eq!(att, 100);
    assert_eq!(lpos, 0);
}

#[test]
fn commands_are_acked_and_unknown_ones_unsupported() {
    let st = hover_state();
    let mut a = ap(Personality::Px4);
    let out = a.handle(
        0.0,
        &GCS,
        &cmd(
            MavCmd::MAV_CMD_REQUEST_MESSAGE,
            [148.0, 0., 0., 0., 0., 0., 0.],
        ),
        &st,
    );
    assert_eq!(
        ack_of(&out, MavCmd::MAV_CMD_REQUEST_MESSAGE),
        MavResult::MAV_RESULT_ACCEPTED
    );
    let ver = out.iter().find_map(|o| match &o.msg {
        MavMessage::AUTOPILOT_VERSION(v) => Some(v.clone()),
        _ => None,
    });
    let ver = ver.expect("AUTOPILOT_VERSION sent");
    assert!(
        ver.capabilities.bits() & (1 << 13) != 0,
        "MAVLINK2 capability"
    );
    assert!(
        ver.capabilities.bits() & 64 != 0,
        "SET_ATTITUDE_TARGET capability"
    );
    #[allow(deprecated)]
    let c520 = MavCmd::MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES;
    let out = a.handle(0.0, &GCS, &cmd(c520, [1.0, 0., 0., 0., 0., 0., 0.]), &st);
    assert_eq!(ack_of(&out, c520), MavResult::MAV_RESULT_ACCEPTED);
    assert!(out
        .iter()
        .any(|o| matches!(o.msg, MavMessage::AUTOPILOT_VERSION(_))));
    let out = a.handle(
        0.0,
        &GCS,
        &cmd(
            MavCmd::MAV_CMD_DO_SET_SERVO,
            [1.0, 1500.0, 0., 0., 0., 0., 0.],
        ),
        &st,
    );
    assert_eq!(
        ack_of(&out, MavCmd::MAV_CMD_DO_SET_SERVO),
        MavResult::MAV_RESULT_UNSUPPORTED
    );
    // A command for another system gets no answer.
    let mut other = cmd(
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        [1.0, 0., 0., 0., 0., 0., 0.],
    );
    if let MavMessage::COMMAND_LONG(c) = &mut other {
        c.target_system = 7;
    }
    assert!(a.handle(0.0, &GCS, &other, &st).is_empty());
    assert!(!a.armed());
}

#[test]
fn arming_only_by_command() {
    let p = Params::default();
    let mut plant = Plant::new(
        p,
        PlantSettings::default(),
        PlantState::on_ground(0.0, 0.0, 0.3),
    );
    let mut a = ap(Personality::Px4);
    let sp = rate_sp(0.0, 0.9);
    // Setpoints streamed and OFFBOARD asked for, but never armed: the motors stay off.
    let mut t = 0.0;
    for k in 0..400 {
        a.handle(
            t,
            &GCS,
            &MavMessage::SET_ATTITUDE_TARGET(sp.clone()),
            plant.state(),
        );
        if k == 200 {
            let out = a.handle(t, &GCS, &set_mode(6.0, 0.0), plant.state());
            assert_eq!(
                ack_of(&out, MavCmd::MAV_CMD_DO_SET_MODE),
                MavResult::MAV_RESULT_ACCEPTED
            );
        }
        let (u, _) = a.tick(t, plant.state());
        assert_eq!(u[3], 0.0, "no thrust while disarmed");
        plant.step(0.01, &u);
        t += 0.01;
    }
    assert!(!a.armed());
    assert_eq!(plant.state().r.z, 0.0);
    let out = a.handle(t, &GCS, &arm(), plant.state());
    assert_eq!(
        ack_of(&out, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM),
        MavResult::MAV_RESULT_ACCEPTED
    );
    assert!(a.armed());
    assert!(heartbeat(&a)
        .base_mode
        .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED));
    a.handle(
        t,
        &GCS,
        &MavMessage::SET_ATTITUDE_TARGET(sp.clone()),
        plant.state(),
    );
    let (u, _) = a.tick(t, plant.state());
    assert!(
        (u[3] - 0.9 * 14.0).abs() < 1e-6,
        "thrust = norm × 14 N: {}",
        u[3]
    );
}

#[test]
fn px4_offboard_rejected_until_setpoints_stream() {
    let st = hover_state();
    let mut a = ap(Personality::Px4);
    a.handle(0.0, &GCS, &arm(), &st);
    let out = a.handle(0.0, &GCS, &set_mode(6.0, 0.0), &st);
    assert_eq!(
        ack_of(&out, MavCmd::MAV_CMD_DO_SET_MODE),
        MavResult::MAV_RESULT_TEMPORARILY_REJECTED
    );
    let sp = rate_sp(0.0, 0.79);
    // Half a second of streaming is not enough.
    let t = stream(&mut a, &st, 0.0, 0.5, &sp);
    let out = a.handle(t, &GCS, &set_mode(6.0, 0.0), &st);
    assert_eq!(
        ack_of(&out, MavCmd::MAV_CMD_DO_SET_MODE),
        MavResult::MAV_RESULT_TEMPORARILY_REJECTED
    );
    assert_eq!(a.mode(), FlightMode::Position);
    // A stream at 1 Hz (below 2 Hz) does not count either.
    let mut b = ap(Personality::Px4);
    for k in 0..3 {
        b.handle(
            k as f64,
            &GCS,
            &MavMessage::SET_ATTITUDE_TARGET(sp.clone()),
            &st,
        );
    }
    let out = b.handle(2.0, &GCS, &set_mode(6.0, 0.0), &st);
    assert_eq!(
        ack_of(&out, MavCmd::MAV_CMD_DO_SET_MODE),
        MavResult::MAV_RESULT_TEMPORARILY_REJECTED
    );
    // After ≥ 1 s at 50 Hz it is accepted and the heartbeat says OFFBOARD.
    let t = stream(&mut a, &st, t + 0.02, 0.6, &sp);
    let out = a.handle(t, &GCS, &set_mode(6.0, 0.0), &st);
    assert_eq!(
        ack_of(&out, MavCmd::MAV_CMD_DO_SET_MODE),
        MavResult::MAV_RESULT_ACCEPTED
    );
    assert_eq!(a.mode(), FlightMode::Offboard);
    assert_eq!(heartbeat(&a).custom_mode, 6 << 16);
}

#[test]
fn offboard_loss_failsafe_holds_then_lands() {
    let p = Params::default();
    // COM_OBL_RC_ACT = 5 (Hold), with the SITL's optional landing 2 s later.
    let settings = AutopilotSettings {
        failsafe_hold_time: 2.0,
        com_obl_rc_act: 5,
        ..AutopilotSettings::default()
    };
    let mut a = Autopilot::new(settings);
    let mut plant = Plant::new(p, PlantSettings::default(), hover_state());
    a.handle(0.0, &GCS, &arm(), plant.state());
    let hover = (p.hover_thrust() / 14.0) as f32;
    let sp = rate_sp(0.0, hover);
    let dt: f64 = 0.0025;
    let mut t: f64 = 0.0;
    let mut mode_at = Vec::new();
    let mut lost_at = None;
    while t < 40.0 {
        let streaming = t < 3.0;
        if streaming && (t / dt).round() as i64 % 8 == 0 {
            a.handle(
                t,
                &GCS,
                &MavMessage::SET_ATTITUDE_TARGET(sp.clone()),
                plant.state(),
            );
        }
        if (t - 1.5).abs() < dt / 2.0 {
            let out = a.handle(t, &GCS, &set_mode(6.0, 0.0), plant.state());
            assert_eq!(
                ack_of(&out, MavCmd::MAV_CMD_DO_SET_MODE),
                MavResult::MAV_RESULT_ACCEPTED
            );
        }
        let before = a.mode();
        let (u, _) = a.tick(t, plant.state());
        if before != a.mode() {
            mode_at.push((t, a.mode()));
            if a.mode() == FlightMode::Hold {
                lost_at = Some(t);
            }
        }
        plant.step(dt, &u);
        t += dt;
    }
    // Last setpoint at t ≈ 2.98 s: hold after COM_OF_LOSS_T = 1 s, land 2 s later, then
    // auto-disarm on the ground.
    let lost = lost_at.expect("failsafe hold");
    assert!((lost - 3.98).abs() < 0.03, "hold at {lost}: {mode_at:?}");
    let land = mode_at
        .iter()
        .find(|m| m.1 == FlightMode::Land)
        .expect("land")
        .0;
    assert!((land - lost - 2.0).abs() < 0.01, "land at {land}");
    assert!(a.in_failsafe());
    let st = plant.state();
    assert!(st.r.z > -0.01, "landed, z = {}", st.r.z);
    assert!(st.r.xy().norm() < 0.3, "no fly-away: {}", st.r);
    assert!(!a.armed(), "auto-disarmed after landing");
    assert_eq!(heartbeat(&a).custom_mode, (4 << 16) | (6 << 24));
}

#[test]
fn ardupilot_guid_options_answered_and_settable() {
    let st = hover_state();
    let mut a = ap(Personality::Ardupilot);
    let read = MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
        param_index: -1,
        target_system: 1,
        target_component: 1,
        param_id: "GUID_OPTIONS".into(),
    });
    let out = a.handle(0.0, &GCS, &read, &st);
    let pv = match &out[..] {
        [Outgoing {
            msg: MavMessage::PARAM_VALUE(v),
            ..
        }] => v.clone(),
        o => panic!("{o:?}"),
    };
    assert_eq!(pv.param_id.to_str().unwrap(), "GUID_OPTIONS");
    assert_eq!(pv.param_value, 0.0, "ArduPilot's default");
    let set = MavMessage::PARAM_SET(PARAM_SET_DATA {
        param_value: 8.0,
        target_system: 1,
        target_component: 1,
        param_id: "GUID_OPTIONS".into(),
        param_type: pv.param_type,
    });
    let out = a.handle(0.0, &GCS, &set, &st);
    assert!(
        matches!(&out[..], [Outgoing { msg: MavMessage::PARAM_VALUE(v), .. }] if v.param_value == 8.0)
    );
    assert_eq!(a.param("GUID_OPTIONS"), Some(8.0));
    // An unknown parameter gets no answer; PX4 answers COM_OF_LOSS_T.
    let unknown = MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
        param_index: -1,
        target_system: 1,
        target_component: 1,
        param_id: "NO_SUCH_PARAM".into(),
    });
    assert!(a.handle(0.0, &GCS, &unknown, &st).is_empty());
    let mut p = ap(Personality::Px4);
    let read = MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
        param_index: -1,
        target_system: 1,
        target_component: 1,
        param_id: "COM_OF_LOSS_T".into(),
    });
    let out = p.handle(0.0, &GCS, &read, &st);
    assert!(
        matches!(&out[..], [Outgoing { msg: MavMessage::PARAM_VALUE(v), .. }] if v.param_value == 1.0)
    );
}

#[test]
fn ardupilot_guided_nogps_thrust_semantics_follow_guid_options() {
    let st = hover_state();
    for (opts, expect_thrust) in [(8u32, true), (0, false)] {
        let mut a = Autopilot::new(AutopilotSettings {
            personality: Personality::Ardupilot,
            guid_options: opts,
            // Thrust reaches the motors as sent (no angle boost, no battery compensation).
            atc_angle_boost: 0,
            mot_bat_volt_max: 0.0,
            ..AutopilotSettings::default()
        });
        a.handle(0.0, &GCS, &arm(), &st);
        let out = a.handle(0.0, &GCS, &set_mode(20.0, 0.0), &st);
        assert_eq!(
            ack_of(&out, MavCmd::MAV_CMD_DO_SET_MODE),
            MavResult::MAV_RESULT_ACCEPTED,
            "no stream needed"
        );
        a.handle(
            0.0,
            &GCS,
            &MavMessage::SET_ATTITUDE_TARGET(rate_sp(0.0, 0.5)),
            &st,
        );
        let (u, _) = a.tick(0.0, &st);
        if expect_thrust {
            assert!((u[3] - 7.0).abs() < 1e-6, "0.5 × 14 N");
        } else {
            // 0.5 = zero climb rate: the autopilot holds height with its own thrust.
            assert!((u[3] - 1.13 * 9.81).abs() < 0.01, "{}", u[3]);
        }
    }
}

#[test]
fn setpoints_ignored_unless_addressed_rate_mode_and_offboard() {
    let st = hover_state();
    let mut a = ap(Personality::Px4);
    a.handle(0.0, &GCS, &arm(), &st);
    let good = rate_sp(0.5, 0.6);
    let t = stream(&mut a, &st, 0.0, 1.2, &good);
    // Not in OFFBOARD yet: the setpoint is not obeyed (hold controller output instead).
    let (u, _) = a.tick(t, &st);
    assert!((u[1] - 0.5).abs() > 0.1);
    a.handle(t, &GCS, &set_mode(6.0, 0.0), &st);
    let (u, _) = a.tick(t, &st);
    assert!((u[1] - 0.5).abs() < 1e-6 && (u[3] - 0.6 * 14.0).abs() < 1e-5);

    let mut variants = Vec::new();
    let mut wrong_sys = rate_sp(-1.0, 0.1);
    wrong_sys.target_system = 2;
    variants.push(wrong_sys);
    let mut wrong_comp = rate_sp(-1.0, 0.1);
    wrong_comp.target_component = 5;
    variants.push(wrong_comp);
    let mut attitude_mode = rate_sp(-1.0, 0.1);
    attitude_mode.type_mask = AttitudeTargetTypemask::empty();
    variants.push(attitude_mode);
    let mut rate_ignored = rate_sp(-1.0, 0.1);
    rate_ignored.type_mask = AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE
        | AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE;
    variants.push(rate_ignored);
    let mut nan = rate_sp(f32::NAN, 0.1);
    nan.body_pitch_rate = f32::NAN;
    variants.push(nan);
    for v in variants {
        a.handle(t, &GCS, &MavMessage::SET_ATTITUDE_TARGET(v.clone()), &st);
        let (u, _) = a.tick(t, &st);
        assert!((u[1] - 0.5).abs() < 1e-6, "obeyed a bad setpoint {v:?}");
    }
    let c = a.counters();
    assert_eq!(c.rejected_target, 2);
    assert_eq!(c.rejected_setpoint, 3);
    // Component 0 (broadcast component) is fine.
    let mut bc = rate_sp(0.2, 0.6);
    bc.target_component = 0;
    a.handle(t, &GCS, &MavMessage::SET_ATTITUDE_TARGET(bc), &st);
    assert!((a.tick(t, &st).0[1] - 0.2).abs() < 1e-6);
    // The GCS allow-list: sysid 42 is not allowed.
    let mut b = Autopilot::new(AutopilotSettings {
        gcs_sysids: vec![255],
        ..AutopilotSettings::default()
    });
    let rogue = MavHeader {
        system_id: 42,
        ..GCS
    };
    assert!(b.handle(0.0, &rogue, &arm(), &st).is_empty());
    assert!(!b.armed());
    assert_eq!(b.counters().rejected_sender, 1);
    b.handle(0.0, &GCS, &arm(), &st);
    assert!(b.armed());
}

#[test]
fn telemetry_stamped_with_plant_time() {
    let st = hover_state();
    let mut a = ap(Personality::Px4);
    let dt = 1.0 / 400.0;
    let mut seen = 0;
    for k in 1..2000 {
        let t = 0.123 + k as f64 * dt;
        let (_, out) = a.tick(t, &st);
        for o in out {
            let us = (t * 1e6).round() as u64;
            let ms = (t * 1e3).floor() as u32;
            match &o.msg {
                MavMessage::ATT_POS_MOCAP(m) => {
                    assert_eq!(o.channel, Channel::Mocap);
                    assert_eq!(o.system_id, 200);
                    assert!(o.component_id == 1 || o.component_id == 2);
                    assert_eq!(m.time_usec, us);
                    if o.component_id == 2 {
                        assert!((m.z as f64 - (-0.5)).abs() < 1e-6, "load 1 m below");
                    }
                    seen += 1;
                }
                MavMessage::ODOMETRY(m) => assert_eq!(m.time_usec, us),
                MavMessage::ATTITUDE(m) => assert_eq!(m.time_boot_ms, ms),
                MavMessage::LOCAL_POSITION_NED(m) => {
                    assert_eq!(m.time_boot_ms, ms);
                    assert!((m.z + 1.5).abs() < 1e-6);
                }
                _ => {}
            }
        }
    }
    assert!(seen > 1000);
}

#[test]
fn ardupilot_guided_nogps_without_setpoints_holds_altitude_and_stays_after_guid_timeout() {
    let st = hover_state();
    let mut a = ap(Personality::Ardupilot);
    a.handle(0.0, &GCS, &arm(), &st);
    a.handle(5.0, &GCS, &set_mode(20.0, 0.0), &st);
    // No setpoint yet: the vehicle holds rather than cutting the motors.
    let (u, _) = a.tick(5.0, &st);
    assert_eq!(a.mode(), FlightMode::Offboard);
    assert!(
        (u[3] - 1.13 * 9.81).abs() < 0.05,
        "hover thrust, got {}",
        u[3]
    );
    // GUID_TIMEOUT (3 s) after entering: ArduCopter levels and holds altitude, and stays
    // in GUIDED_NOGPS (no mode change, no landing).
    a.tick(7.9, &st);
    assert!(!a.in_failsafe());
    let (u, _) = a.tick(8.1, &st);
    assert!(a.in_failsafe());
    assert_eq!(a.mode(), FlightMode::Offboard);
    assert_eq!(a.custom_mode(), ardupilot::GUIDED_NOGPS);
    assert!((u[3] - 1.13 * 9.81).abs() < 0.05, "altitude held: {}", u[3]);
    a.tick(60.0, &st);
    assert_eq!(
        a.custom_mode(),
        ardupilot::GUIDED_NOGPS,
        "never lands by itself"
    );
}

#[test]
fn command_int_is_acked_like_command_long() {
    use mavlink::dialects::ardupilotmega::{MavFrame, COMMAND_INT_DATA};
    let st = hover_state();
    let mut a = ap(Personality::Px4);
    let c = MavMessage::COMMAND_INT(COMMAND_INT_DATA {
        param1: 1.0,
        command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        target_system: 1,
        target_component: 1,
        frame: MavFrame::MAV_FRAME_GLOBAL,
        ..COMMAND_INT_DATA::DEFAULT
    });
    let out = a.handle(0.0, &GCS, &c, &st);
    assert_eq!(
        ack_of(&out, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM),
        MavResult::MAV_RESULT_ACCEPTED
    );
    assert!(a.armed());
}

#[test]
fn hostile_command_params_never_arm_or_panic() {
    use mavlink::dialects::ardupilotmega::SET_ATTITUDE_TARGET_DATA as Sp;
    let st = hover_state();
    #[allow(deprecated)]
    let cmds = [
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        MavCmd::MAV_CMD_DO_SET_MODE,
        MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
        MavCmd::MAV_CMD_REQUEST_MESSAGE,
        MavCmd::MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
        MavCmd::MAV_CMD_NAV_LAND,
    ];
    let bad = [
        f32::NAN,
        f32::INFINITY,
        f32::NEG_INFINITY,
        -1e30,
        1e30,
        0.5,
        2.0,
        -1.0,
    ];
    for personality in [Personality::Px4, Personality::Ardupilot] {
        let mut a = ap(personality);
        for c in cmds {
            for v in bad {
                let out = a.handle(0.0, &GCS, &cmd(c, [v; 7]), &st);
                assert_eq!(
                    out.iter()
                        .filter(|o| matches!(o.msg, MavMessage::COMMAND_ACK(_)))
                        .count(),
                    1
                );
            }
        }
        assert!(!a.armed(), "{personality:?} armed by garbage");
        // Setpoints with absurd values are clamped or rejected; nothing non-finite leaves.
        a.handle(0.0, &GCS, &arm(), &st);
        for v in bad {
            let sp = Sp {
                body_roll_rate: v,
                body_pitch_rate: v,
                body_yaw_rate: v,
                thrust: v,
                ..rate_sp(0.0, 0.5)
            };
            a.handle(0.0, &GCS, &MavMessage::SET_ATTITUDE_TARGET(sp), &st);
            let (u, _) = a.tick(0.0, &st);
            assert!(u.iter().all(|x| x.is_finite()), "{u:?}");
            assert!(u[0].abs() <= 3.84 && u[3] >= 0.0 && u[3] <= 14.0, "{u:?}");
        }
    }
}

#[test]
fn timesync_answered_with_plant_time() {
    use mavlink::dialects::ardupilotmega::TIMESYNC_DATA;
    let st = hover_state();
    let mut a = ap(Personality::Px4);
    let req = MavMessage::TIMESYNC(TIMESYNC_DATA {
        tc1: 0,
        ts1: 123_456,
        target_system: 1,
        target_component: 1,
    });
    let out = a.handle(2.5, &GCS, &req, &st);
    match &out[..] {
        [Outgoing {
            msg: MavMessage::TIMESYNC(r),
            ..
        }] => {
            assert_eq!(r.tc1, 2_500_000_000);
            assert_eq!(r.ts1, 123_456);
        }
        o => panic!("{o:?}"),
    }
}

#[test]
fn thrust_model_is_the_links_and_configurable() {
    let st = hover_state();
    for (model, expect) in [
        (slung::link::thrust::ThrustModel::default(), 0.5 * 14.0),
        (
            slung::link::thrust::ThrustModel::quadratic(14.0),
            0.25 * 14.0,
        ),
    ] {
        let mut a = Autopilot::new(AutopilotSettings {
            thrust: model,
            ..AutopilotSettings::default()
        });
        a.handle(0.0, &GCS, &arm(), &st);
        let t = stream(&mut a, &st, 0.0, 1.1, &rate_sp(0.0, 0.5));
        a.handle(t, &GCS, &set_mode(6.0, 0.0), &st);
        let (u, _) = a.tick(t, &st);
        assert!((u[3] - expect).abs() < 1e-9, "{} vs {expect}", u[3]);
    }
    // Hover thrust (m_F + m_L) g / 14 N ≈ 0.79 under the linear default.
    let p = Params::default();
    let hover = AutopilotSettings::default()
        .thrust
        .normalise(p.hover_thrust())
        .unwrap();
    assert!((hover - 0.792).abs() < 1e-3, "{hover}");
}

/// PX4's default offboard-loss action (COM_OBL_RC_ACT = 0, Position mode) without RC, as
/// PX4 v1.15 SIH does it (measured: POSCTL shown, down at 0.72 m/s, disarmed after
/// landing): the SITL's heartbeat says POSCTL, the vehicle descends at MPC_LAND_SPEED
/// (0.7 m/s) to the ground and disarms.
#[test]
fn offboard_loss_without_rc_descends_in_position_mode_as_px4_does() {
    let p = Params::default();
    let mut a = Autopilot::new(AutopilotSettings::default());
    let mut plant = Plant::new(p, PlantSettings::default(), hover_state());
    a.handle(0.0, &GCS, &arm(), plant.state());
    let sp = rate_sp(0.0, (p.hover_thrust() / 14.0) as f32);
    let dt: f64 = 0.0025;
    let mut t: f64 = 0.0;
    let mut lost_at = None;
    let mut vz_max: f64 = 0.0;
    let mut z_at_loss = 0.0;
    while t < 20.0 {
        if t < 3.0 && (t / dt).round() as i64 % 8 == 0 {
            a.handle(
                t,
                &GCS,
                &MavMessage::SET_ATTITUDE_TARGET(sp.clone()),
                plant.state(),
            );
        }
        if (t - 1.5).abs() < dt / 2.0 {
            a.handle(t, &GCS, &set_mode(6.0, 0.0), plant.state());
        }
        let before = a.mode();
        let (u, _) = a.tick(t, plant.state());
        if before == FlightMode::Offboard && a.mode() != before {
            lost_at = Some(t);
            z_at_loss = plant.state().r.z;
        }
        plant.step(dt, &u);
        if lost_at.is_some() {
            vz_max = vz_max.max(plant.state().v_ned().z);
        }
        t += dt;
    }
    let lost = lost_at.expect("offboard lost");
    assert!((lost - 3.98).abs() < 0.03, "failsafe at {lost}");
    assert_eq!(a.mode(), FlightMode::Position);
    assert_eq!(
        heartbeat(&a).custom_mode,
        3 << 16,
        "POSCTL, as PX4 reports it"
    );
    assert!(z_at_loss < -1.0, "it was flying: z = {z_at_loss}");
    assert!((vz_max - 0.7).abs() < 0.1, "descent at {vz_max} m/s");
    let st = plant.state();
    assert!(st.r.z > -0.01, "on the ground, z = {}", st.r.z);
    assert!(!a.armed(), "disarmed after landing");
}

/// The accelerometer stream (issue 15's observer): off until asked for, then the
/// personality's own message at the asked rate, carrying the plant's specific force (FRD
/// body [m/s²]): PX4's HIGHRES_IMU for 105, ArduPilot's SCALED_IMU (mG) for 26.
#[test]
fn the_accelerometer_streams_once_asked_for_in_each_personalitys_message() {
    let p = Params::default();
    let st = hover_state();
    let hover = -p.g * (p.m_f + p.m_l) / p.m_f;
    assert!((st.specific_force.z - hover).abs() < 1e-12);
    for (personality, id) in [(Personality::Px4, 105.0), (Personality::Ardupilot, 26.0)] {
        let mut a = ap(personality);
        let dt = 1.0 / 400.0;
        let count = |a: &mut Autopilot, t0: f64| {
            let mut f = Vec::new();
            for k in 0..400 {
                for o in a.tick(t0 + k as f64 * dt, &st).1 {
                    match o.msg {
                        MavMessage::HIGHRES_IMU(h) => {
                            assert_eq!(personality, Personality::Px4);
                            f.push(f64::from(h.zacc));
                        }
                        MavMessage::SCALED_IMU(s) => {
                            assert_eq!(personality, Personality::Ardupilot);
                            f.push(f64::from(s.zacc) * 9.80665e-3);
                        }
                        _ => {}
                    }
                }
            }
            f
        };
        assert!(
            count(&mut a, 0.0).is_empty(),
            "{personality:?}: off until asked"
        );
        let out = a.handle(
            1.0,
            &GCS,
            &cmd(
                MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
                [id, 20_000.0, 0., 0., 0., 0., 0.],
            ),
            &st,
        );
        assert_eq!(
            ack_of(&out, MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL),
            MavResult::MAV_RESULT_ACCEPTED
        );
        let f = count(&mut a, 1.0);
        assert_eq!(f.len(), 50, "{personality:?}: 50 Hz over 1 s");
        for z in f {
            // ArduPilot's mG: within half a milli-g.
            assert!(
                (z - hover).abs() < 5e-3,
                "{personality:?}: z {z} vs {hover}"
            );
        }
    }
}
