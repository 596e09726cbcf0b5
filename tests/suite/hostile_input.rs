//! Hostile fields never command: every float field of the messages `slung fly` and the SITL
//! act on, set to NaN, +∞ or −∞, is rejected by the decoder with an error naming message
//! and field (mocap: ATT_POS_MOCAP, ODOMETRY, VISION_POSITION_ESTIMATE; telemetry:
//! ATTITUDE, LOCAL_POSITION_NED; setpoints: SET_ATTITUDE_TARGET), also when it arrives as
//! bytes on the wire; the estimator refuses non-finite samples and absurd stamps (zero,
//! backwards, far future) without the estimate moving by one bit; and the SITL autopilot
//! neither obeys a hostile setpoint nor lets a stream of them keep OFFBOARD alive.

use mavlink::dialects::ardupilotmega::{
    AttitudeTargetTypemask, MavCmd, MavFrame, MavMessage, ATTITUDE_DATA, ATT_POS_MOCAP_DATA,
    COMMAND_LONG_DATA, LOCAL_POSITION_NED_DATA, ODOMETRY_DATA, SET_ATTITUDE_TARGET_DATA,
    VISION_POSITION_ESTIMATE_DATA,
};
use mavlink::MavHeader;
use nalgebra::Vector3;
use slung::estimator::{Estimator, EstimatorConfig, Intake, LoadSample, VehicleSample};
use slung::link::messages::{decode, decode_attitude_target, DecodeError};
use slung::model::{Input, Params};
use slung::sitl::{Autopilot, AutopilotSettings, FlightMode, PlantState};

const HOSTILE: [f32; 3] = [f32::NAN, f32::INFINITY, f32::NEG_INFINITY];

fn mocap_header() -> MavHeader {
    MavHeader {
        system_id: 200,
        component_id: 1,
        sequence: 0,
    }
}

/// Decode `msg` as fly does, and also after a trip through MAVLink 2 bytes (the bytes a
/// hostile peer would send); both must fail the same way.
fn rejected(msg: &MavMessage) -> DecodeError {
    let h = mocap_header();
    let direct = decode(&h, msg).expect_err("must be rejected");
    let bytes = slung::link::frame::encode_v2(&h, msg);
    let frame = slung::link::frame::parse_frame(&bytes).expect("a frame");
    let (h2, m2) = (frame.header, frame.decode().expect("a message"));
    let wire = decode(&h2, &m2).expect_err("must be rejected from the wire");
    assert_eq!(direct, wire);
    direct
}

/// A field's name and how to set it.
type Field<T> = (&'static str, fn(&mut T, f32));

fn check_fields<T: Clone>(message: &str, base: T, fields: &[Field<T>], wrap: fn(T) -> MavMessage) {
    // The base message decodes: the rejections below are the field's doing.
    assert!(decode(&mocap_header(), &wrap(base.clone()))
        .unwrap()
        .is_some());
    for (name, set) in fields {
        for v in HOSTILE {
            let mut d = base.clone();
            set(&mut d, v);
            let e = rejected(&wrap(d));
            assert_eq!(e.message, message, "{e}");
            assert_eq!(&e.field, name, "{message}.{name} = {v}: {e}");
            assert!(e.reason.contains("finite"), "{e}");
        }
    }
}

fn att_pos_mocap() -> ATT_POS_MOCAP_DATA {
    ATT_POS_MOCAP_DATA {
        time_usec: 1_000_000,
        q: [1.0, 0.0, 0.0, 0.0],
        x: 0.1,
        y: 0.2,
        z: -1.5,
        covariance: [0.0; 21],
    }
}

#[test]
fn non_finite_mocap_fields_are_rejected_by_name() {
    check_fields(
        "ATT_POS_MOCAP",
        att_pos_mocap(),
        &[
            ("q[0]", |d, v| d.q[0] = v),
            ("q[1]", |d, v| d.q[1] = v),
            ("q[2]", |d, v| d.q[2] = v),
            ("q[3]", |d, v| d.q[3] = v),
            ("x", |d, v| d.x = v),
            ("y", |d, v| d.y = v),
            ("z", |d, v| d.z = v),
        ],
        MavMessage::ATT_POS_MOCAP,
    );
    let odo = ODOMETRY_DATA {
        time_usec: 1_000_000,
        x: 0.1,
        y: 0.2,
        z: -1.5,
        q: [1.0, 0.0, 0.0, 0.0],
        vx: 0.0,
        vy: 0.0,
        vz: 0.0,
        rollspeed: 0.0,
        pitchspeed: 0.0,
        yawspeed: 0.0,
        frame_id: MavFrame::MAV_FRAME_LOCAL_NED,
        child_frame_id: MavFrame::MAV_FRAME_BODY_FRD,
        ..ODOMETRY_DATA::default()
    };
    // An all-NaN velocity (or rate) vector means "unknown" and is allowed; one NaN among
    // finite components is not, and neither is ±∞ anywhere.
    check_fields(
        "ODOMETRY",
        odo,
        &[
            ("x", |d, v| d.x = v),
            ("y", |d, v| d.y = v),
            ("z", |d, v| d.z = v),
            ("q[0]", |d, v| d.q[0] = v),
            ("q[3]", |d, v| d.q[3] = v),
            ("vx", |d, v| d.vx = v),
            ("vz", |d, v| d.vz = v),
            ("rollspeed", |d, v| d.rollspeed = v),
            ("yawspeed", |d, v| d.yawspeed = v),
        ],
        MavMessage::ODOMETRY,
    );
    let vis = VISION_POSITION_ESTIMATE_DATA {
        usec: 1_000_000,
        x: 0.1,
        y: 0.2,
        z: -1.5,
        roll: 0.0,
        pitch: 0.0,
        yaw: 0.3,
        ..VISION_POSITION_ESTIMATE_DATA::default()
    };
    check_fields(
        "VISION_POSITION_ESTIMATE",
        vis,
        &[
            ("x", |d, v| d.x = v),
            ("y", |d, v| d.y = v),
            ("z", |d, v| d.z = v),
            ("roll", |d, v| d.roll = v),
            ("pitch", |d, v| d.pitch = v),
            ("yaw", |d, v| d.yaw = v),
        ],
        MavMessage::VISION_POSITION_ESTIMATE,
    );
}

#[test]
fn non_finite_telemetry_fields_are_rejected_by_name() {
    let att = ATTITUDE_DATA {
        time_boot_ms: 1000,
        roll: 0.01,
        pitch: -0.02,
        yaw: 0.3,
        rollspeed: 0.0,
        pitchspeed: 0.0,
        yawspeed: 0.0,
    };
    check_fields(
        "ATTITUDE",
        att,
        &[
            ("roll", |d, v| d.roll = v),
            ("pitch", |d, v| d.pitch = v),
            ("yaw", |d, v| d.yaw = v),
            ("rollspeed", |d, v| d.rollspeed = v),
            ("pitchspeed", |d, v| d.pitchspeed = v),
            ("yawspeed", |d, v| d.yawspeed = v),
        ],
        MavMessage::ATTITUDE,
    );
    let lp = LOCAL_POSITION_NED_DATA {
        time_boot_ms: 1000,
        x: 0.1,
        y: 0.2,
        z: -1.5,
        vx: 0.0,
        vy: 0.0,
        vz: 0.0,
    };
    check_fields(
        "LOCAL_POSITION_NED",
        lp,
        &[
            ("x", |d, v| d.x = v),
            ("y", |d, v| d.y = v),
            ("z", |d, v| d.z = v),
            ("vx", |d, v| d.vx = v),
            ("vy", |d, v| d.vy = v),
            ("vz", |d, v| d.vz = v),
        ],
        MavMessage::LOCAL_POSITION_NED,
    );
}

fn rate_sp(pitch_rate: f32, thrust: f32) -> SET_ATTITUDE_TARGET_DATA {
    SET_ATTITUDE_TARGET_DATA {
        time_boot_ms: 0,
        q: [1.0, 0.0, 0.0, 0.0],
        body_roll_rate: 0.0,
        body_pitch_rate: pitch_rate,
        body_yaw_rate: 0.0,
        thrust,
        target_system: 1,
        target_component: 1,
        type_mask: AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE,
        thrust_body: [0.0; 3],
    }
}

type SpField = (&'static str, fn(&mut SET_ATTITUDE_TARGET_DATA, f32));

const SP_FIELDS: [SpField; 4] = [
    ("body_roll_rate", |d, v| d.body_roll_rate = v),
    ("body_pitch_rate", |d, v| d.body_pitch_rate = v),
    ("body_yaw_rate", |d, v| d.body_yaw_rate = v),
    ("thrust", |d, v| d.thrust = v),
];

#[test]
fn non_finite_setpoint_fields_are_rejected_by_name() {
    let h = MavHeader {
        system_id: 255,
        component_id: 190,
        sequence: 0,
    };
    assert!(decode_attitude_target(&h, &rate_sp(0.1, 0.8)).is_ok());
    for (name, set) in SP_FIELDS {
        for v in HOSTILE {
            let mut d = rate_sp(0.1, 0.8);
            set(&mut d, v);
            let e = decode_attitude_target(&h, &d).unwrap_err();
            assert_eq!(e.message, "SET_ATTITUDE_TARGET");
            assert_eq!(e.field, name, "{e}");
            assert!(e.reason.contains("finite"), "{e}");
        }
    }
}

fn gcs() -> MavHeader {
    MavHeader {
        system_id: 255,
        component_id: 190,
        sequence: 0,
    }
}

fn command(command: MavCmd, p1: f32, p2: f32) -> MavMessage {
    MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1: p1,
        param2: p2,
        command,
        target_system: 1,
        target_component: 1,
        ..COMMAND_LONG_DATA::default()
    })
}

/// The SITL autopilot in OFFBOARD, obeying a valid stream of (q = 0.3 rad/s, 0.8): every
/// hostile setpoint (each field NaN/±∞) is counted and ignored, the plant command stays the
/// last valid one, and a stream of nothing but hostile setpoints does not keep OFFBOARD
/// alive: the offboard-loss failsafe holds COM_OF_LOSS_T (1 s) after the last valid one.
#[test]
fn the_sitl_autopilot_never_obeys_a_hostile_setpoint() {
    let st = PlantState::hover(&Params::default(), Vector3::new(0.0, 0.0, -1.5));
    let mut a = Autopilot::new(AutopilotSettings::default());
    a.handle(
        0.0,
        &gcs(),
        &command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0),
        &st,
    );
    let good = MavMessage::SET_ATTITUDE_TARGET(rate_sp(0.3, 0.8));
    let mut t = 0.0;
    while t < 1.5 {
        a.handle(t, &gcs(), &good, &st);
        a.tick(t, &st);
        t += 0.0125;
    }
    a.handle(
        t,
        &gcs(),
        &command(MavCmd::MAV_CMD_DO_SET_MODE, 1.0, 6.0),
        &st,
    );
    a.handle(t, &gcs(), &good, &st);
    let (u, _) = a.tick(t, &st);
    assert_eq!(a.mode(), FlightMode::Offboard);
    let want = u;
    assert!((want[1] - 0.3).abs() < 1e-6 && (want[3] - 0.8 * 14.0).abs() < 1e-4);
    let last_good = t;
    let mut hostile = 0;
    let mut hold_at = None;
    while t < last_good + 1.5 {
        t += 0.0125;
        let (name, set) = SP_FIELDS[hostile % 4];
        let mut d = rate_sp(0.3, 0.8);
        set(&mut d, HOSTILE[hostile % 3]);
        hostile += 1;
        a.handle(t, &gcs(), &MavMessage::SET_ATTITUDE_TARGET(d), &st);
        let (u, _) = a.tick(t, &st);
        assert!(u.iter().all(|c| c.is_finite()), "{name}: {u:?}");
        if a.mode() == FlightMode::Offboard {
            assert_eq!(u, want, "obeyed a hostile {name}");
        } else if hold_at.is_none() {
            hold_at = Some(t);
        }
    }
    assert_eq!(a.counters().rejected_setpoint, hostile as u64);
    let hold = hold_at.expect("offboard-loss failsafe despite the hostile stream");
    eprintln!(
        "{hostile} hostile setpoints; hold {:.4} s after the last valid one",
        hold - last_good
    );
    assert!(
        ((hold - last_good) - 1.0).abs() < 0.02,
        "{}",
        hold - last_good
    );
    // PX4's default offboard-loss action (COM_OBL_RC_ACT = 0): POSCTL.
    assert_eq!(a.mode(), FlightMode::Position);
}

// ----------------------------------------------------------------------------------------
// The estimator.
// ----------------------------------------------------------------------------------------

const RATE: f64 = 200.0;

fn vehicle(t: f64) -> VehicleSample {
    // Hovering with a slow 2 cm sway in x, so velocities are not trivially zero.
    VehicleSample {
        t_stamp: Some(t),
        t_arrival: t + 0.002,
        position: Vector3::new(0.02 * (0.5 * t).sin(), 0.0, -1.5),
        quaternion: [1.0, 0.0, 0.0, 0.0],
        velocity: None,
    }
}

fn load(t: f64) -> LoadSample {
    LoadSample {
        t_stamp: Some(t),
        t_arrival: t + 0.002,
        position: Vector3::new(0.02 * (0.5 * t).sin(), 0.0, -0.5),
    }
}

/// Two estimators fed the same valid stream; one also gets `hostile` samples (vehicle,
/// load) now and then. After every step both give bit-identical estimates.
fn twin_run(hostile: &[(VehicleSample, LoadSample)], offset: impl Fn(f64) -> f64) -> Estimator {
    let p = Params::default();
    let mut clean = Estimator::new(EstimatorConfig::default(), p).unwrap();
    let mut dirty = Estimator::new(EstimatorConfig::default(), p).unwrap();
    let mut k = 0;
    for i in 0..600 {
        let t = i as f64 / RATE;
        for e in [&mut clean, &mut dirty] {
            e.push_vehicle(&vehicle(t));
            e.push_load(&load(t));
            e.note_command(t, &Input::new(0.0, 0.0, 0.0, p.hover_thrust()));
        }
        if i >= 100 && i % 25 == 0 {
            let (v, l) = hostile[k % hostile.len()];
            k += 1;
            let mut v = v;
            let mut l = l;
            // Place the hostile sample relative to now (a non-finite arrival stays).
            if v.t_arrival.is_finite() {
                v.t_arrival = t + 0.003;
            }
            if l.t_arrival.is_finite() {
                l.t_arrival = t + 0.003;
            }
            v.t_stamp = v.t_stamp.map(|s| s + offset(t));
            l.t_stamp = l.t_stamp.map(|s| s + offset(t));
            let (iv, il) = (dirty.push_vehicle(&v), dirty.push_load(&l));
            assert!(
                !iv.is_accepted() && !il.is_accepted(),
                "{v:?}: {iv:?}, {l:?}: {il:?}"
            );
        }
        let tq = t + 0.004;
        let a = clean.estimate(tq, tq);
        let b = dirty.estimate(tq, tq);
        assert_eq!(a, b, "estimates differ at t = {t}");
        if i > 50 {
            let x = a.expect("an estimate").x;
            assert!(x.iter().all(|c| c.is_finite()));
        }
    }
    assert_eq!(
        clean.stats().measured_transport_delay,
        dirty.stats().measured_transport_delay,
        "the measured transport delay is not polluted"
    );
    dirty
}

#[test]
fn non_finite_samples_leave_the_estimate_bit_identical() {
    let v = vehicle(0.0);
    let l = load(0.0);
    let mut cases = Vec::new();
    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        let mut a = v;
        a.position.y = bad;
        let mut b = l;
        b.position.z = bad;
        cases.push((a, b));
        let mut a = v;
        a.quaternion[2] = bad;
        let mut b = l;
        b.t_stamp = Some(bad);
        cases.push((a, b));
        let mut a = v;
        a.t_arrival = bad;
        let mut b = l;
        b.t_arrival = bad;
        cases.push((a, b));
    }
    let e = twin_run(&cases, |t| t);
    let s = e.stats();
    eprintln!("{s:?}");
    assert_eq!(s.vehicle.rejected_nonfinite, 20);
    assert_eq!(s.load.rejected_nonfinite, 20);
}

/// Stamps in the far future (a corrupt `time_usec`: 10⁶ s ahead), just beyond the allowed
/// skew, or far in the past (a stamp of 0 on a clock that has run for hours) are refused as
/// implausible; a stamp jumping 0.3 s backwards (inside `max_sample_age`) is out of order.
/// None of them moves the estimate or the measured transport delay.
#[test]
fn absurd_stamps_leave_the_estimate_bit_identical() {
    let cfg = EstimatorConfig::default();
    let v = vehicle(0.0);
    let l = load(0.0);
    let with = |dt: f64| {
        let mut a = v;
        a.t_stamp = Some(dt);
        let mut b = l;
        b.t_stamp = Some(dt);
        (a, b)
    };
    let cases = [
        with(1e6),
        with(cfg.max_clock_skew + 0.01),
        with(-1e4),
        with(-0.3),
    ];
    // Stamps relative to the current time t (the arrival is t + 3 ms).
    let e = twin_run(&cases, |t| t);
    let s = e.stats();
    eprintln!("{s:?}");
    assert_eq!(s.vehicle.rejected_time, 15, "{s:?}");
    assert_eq!(s.vehicle.out_of_order, 5, "{s:?}");
    assert_eq!(s.load.rejected_time, 15, "{s:?}");
    assert_eq!(s.load.out_of_order, 5, "{s:?}");
    assert_eq!(
        Estimator::new(cfg, Params::default())
            .unwrap()
            .push_vehicle(&with(1e6).0),
        Intake::RejectedTime
    );
}
