//! Validation at the link boundary: every NaN, infinity or absurd value in a received message
//! is rejected with an error naming message and field; no command with NaN can be built;
//! commands are clamped; the hover thrust under the default model is (m_F+m_L)g / 14 N.

use slung::link::dialect::{self as apm, MavFrame, MavMessage, MavParamType};
use slung::link::messages::{self as m, DecodeError, Inbound, Target};
use slung::link::thrust::ThrustModel;
use slung::link::MavHeader;

fn h() -> MavHeader {
    MavHeader {
        system_id: 200,
        component_id: 1,
        sequence: 0,
    }
}

fn decode_err(msg: MavMessage) -> DecodeError {
    m::decode(&h(), &msg).expect_err("must be rejected")
}

fn mocap(q: [f32; 4], p: [f32; 3]) -> MavMessage {
    MavMessage::ATT_POS_MOCAP(apm::ATT_POS_MOCAP_DATA {
        time_usec: 1,
        q,
        x: p[0],
        y: p[1],
        z: p[2],
        covariance: [0.0; 21],
    })
}

#[test]
fn mocap_nan_inf_and_bad_quaternions_are_rejected_by_field() {
    let e = decode_err(mocap([1.0, 0.0, 0.0, 0.0], [0.0, f32::NAN, 0.0]));
    assert_eq!((e.message, e.field.as_str()), ("ATT_POS_MOCAP", "y"));
    assert_eq!(e.to_string(), "ATT_POS_MOCAP.y = NaN: must be finite");
    let e = decode_err(mocap([1.0, 0.0, 0.0, 0.0], [0.0, 0.0, f32::INFINITY]));
    assert_eq!(e.field, "z");
    let e = decode_err(mocap([1.0, 0.0, 0.0, 0.0], [2.0e5, 0.0, 0.0]));
    assert_eq!(e.field, "x");
    assert!(e.reason.contains("<= 100000"), "{e}");
    let e = decode_err(mocap([f32::NAN, 0.0, 0.0, 0.0], [0.0; 3]));
    assert_eq!(e.field, "q[0]");
    let e = decode_err(mocap([0.0, 0.0, 0.0, 0.0], [0.0; 3]));
    assert_eq!(e.field, "q");
    assert!(e.reason.contains("norm"), "{e}");
    // A slightly unnormalised quaternion is accepted and renormalised.
    let Some(Inbound::Mocap(s)) = m::decode(&h(), &mocap([1.02, 0.0, 0.0, 0.0], [0.0; 3])).unwrap()
    else {
        panic!()
    };
    assert_eq!(s.q, [1.0, 0.0, 0.0, 0.0]);
}

#[test]
fn odometry_frames_and_optional_velocity() {
    let base = apm::ODOMETRY_DATA {
        frame_id: MavFrame::MAV_FRAME_LOCAL_NED,
        child_frame_id: MavFrame::MAV_FRAME_BODY_FRD,
        q: [1.0, 0.0, 0.0, 0.0],
        vx: f32::NAN,
        vy: f32::NAN,
        vz: f32::NAN,
        rollspeed: 0.1,
        ..Default::default()
    };
    let Some(Inbound::Odometry(o)) = m::decode(&h(), &MavMessage::ODOMETRY(base.clone())).unwrap()
    else {
        panic!()
    };
    assert_eq!(o.velocity, None);
    assert_eq!(o.velocity_frame, m::VelocityFrame::BodyFrd);
    assert_eq!(o.body_rates, Some([0.1f32 as f64, 0.0, 0.0]));
    // Partly NaN velocity is not "unknown", it is broken.
    let e = decode_err(MavMessage::ODOMETRY(apm::ODOMETRY_DATA {
        vx: 1.0,
        ..base.clone()
    }));
    assert_eq!((e.message, e.field.as_str()), ("ODOMETRY", "vy"));
    let e = decode_err(MavMessage::ODOMETRY(apm::ODOMETRY_DATA {
        frame_id: MavFrame::MAV_FRAME_GLOBAL,
        ..base.clone()
    }));
    assert_eq!(e.field, "frame_id");
    let e = decode_err(MavMessage::ODOMETRY(apm::ODOMETRY_DATA {
        yawspeed: 1.0e3,
        ..base
    }));
    assert_eq!(e.field, "yawspeed");
}

#[test]
fn telemetry_nan_is_rejected_by_field() {
    let e = decode_err(MavMessage::ATTITUDE(apm::ATTITUDE_DATA {
        pitchspeed: f32::NAN,
        ..Default::default()
    }));
    assert_eq!((e.message, e.field.as_str()), ("ATTITUDE", "pitchspeed"));
    let e = decode_err(MavMessage::ATTITUDE(apm::ATTITUDE_DATA {
        roll: 7.0,
        ..Default::default()
    }));
    assert_eq!(e.field, "roll");
    let e = decode_err(MavMessage::LOCAL_POSITION_NED(
        apm::LOCAL_POSITION_NED_DATA {
            vz: f32::NEG_INFINITY,
            ..Default::default()
        },
    ));
    assert_eq!((e.message, e.field.as_str()), ("LOCAL_POSITION_NED", "vz"));
    let e = decode_err(MavMessage::VISION_POSITION_ESTIMATE(
        apm::VISION_POSITION_ESTIMATE_DATA {
            yaw: f32::NAN,
            ..Default::default()
        },
    ));
    assert_eq!(
        (e.message, e.field.as_str()),
        ("VISION_POSITION_ESTIMATE", "yaw")
    );
}

#[test]
fn param_value_float_nan_rejected_but_bytewise_int_accepted() {
    let mut d = apm::PARAM_VALUE_DATA {
        param_value: f32::NAN,
        param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
        param_id: "MPC_THR_HOVER".into(),
        ..Default::default()
    };
    let e = decode_err(MavMessage::PARAM_VALUE(d.clone()));
    assert_eq!(e.field, "param_value");
    // PX4 packs INT32 bytewise: 0x7FC0_0001 is a NaN float but the integer 2143289345.
    d.param_type = MavParamType::MAV_PARAM_TYPE_INT32;
    d.param_value = f32::from_bits(0x7FC0_0001);
    let Some(Inbound::ParamValue(p)) =
        m::decode(&h(), &MavMessage::PARAM_VALUE(d.clone())).unwrap()
    else {
        panic!()
    };
    assert_eq!(p.as_int(m::ParamEncoding::Bytewise), Some(0x7FC0_0001));
    assert_eq!(p.as_int(m::ParamEncoding::CCast), None);
    d.param_id = "".into();
    assert_eq!(decode_err(MavMessage::PARAM_VALUE(d)).field, "param_id");
}

#[test]
fn a_nan_command_cannot_be_built_and_commands_are_clamped() {
    let l = m::CommandLimits::default();
    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        assert!(m::RateThrustCommand::new(bad, 0.0, 0.0, 0.5, &l).is_err());
        assert!(m::RateThrustCommand::new(0.0, bad, 0.0, 0.5, &l).is_err());
        assert!(m::RateThrustCommand::new(0.0, 0.0, bad, 0.5, &l).is_err());
        let e = m::RateThrustCommand::new(0.0, 0.0, 0.0, bad, &l).unwrap_err();
        assert_eq!(e.field, "thrust");
    }
    let c = m::RateThrustCommand::new(10.0, -10.0, 5.0, 1.5, &l).unwrap();
    assert_eq!(c.rates(), [4.0, -4.0, 2.0]);
    assert_eq!(c.thrust(), 1.0);
    let c = m::RateThrustCommand::new(0.0, 0.0, 0.0, -0.2, &l).unwrap();
    assert_eq!(c.thrust(), 0.0);
    let MavMessage::SET_ATTITUDE_TARGET(d) = c.to_message(
        Target {
            system: 3,
            component: 1,
        },
        7,
    ) else {
        panic!()
    };
    assert_eq!(d.type_mask.bits(), 128);
    assert_eq!((d.target_system, d.target_component), (3, 1));
    // Bad limits are refused too.
    let bad = m::CommandLimits {
        max_thrust: f64::NAN,
        ..l
    };
    assert!(m::RateThrustCommand::new(0.0, 0.0, 0.0, 0.5, &bad).is_err());
    // Other encoders refuse NaN with the field named.
    assert_eq!(
        m::named_value_float(0, "x", f64::NAN).unwrap_err().field,
        "value"
    );
    assert_eq!(
        m::att_pos_mocap(0, [1.0, 0.0, 0.0, 0.0], [0.0, f64::NAN, 0.0])
            .unwrap_err()
            .field,
        "y"
    );
    let t = Target {
        system: 1,
        component: 1,
    };
    assert_eq!(
        m::command_long(
            t,
            apm::MavCmd::MAV_CMD_DO_SET_MODE,
            [1.0, f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0],
            0
        )
        .unwrap_err()
        .field,
        "param2"
    );
}

#[test]
fn received_setpoints_are_validated() {
    let hh = h();
    let mut d = apm::SET_ATTITUDE_TARGET_DATA {
        type_mask: apm::AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE,
        thrust: 0.5,
        ..Default::default()
    };
    assert!(m::decode_attitude_target(&hh, &d).is_ok());
    d.thrust = f32::NAN;
    assert_eq!(
        m::decode_attitude_target(&hh, &d).unwrap_err().field,
        "thrust"
    );
    d.thrust = 1.5;
    assert_eq!(
        m::decode_attitude_target(&hh, &d).unwrap_err().field,
        "thrust"
    );
    d.thrust = 0.5;
    d.type_mask = apm::AttitudeTargetTypemask::DEFAULT;
    let e = m::decode_attitude_target(&hh, &d).unwrap_err();
    assert_eq!(e.field, "type_mask");
}

#[test]
fn hover_thrust_under_default_model_is_total_weight_over_14n() {
    // (m_F + m_L) g / f_T,max with the figure ≈ 0.79: 0.79 · 14 N / g ≈ 1.128 kg.
    let model = ThrustModel::default();
    let g = 9.81;
    let total_mass = 1.128;
    let u = model.normalise(total_mass * g).unwrap();
    assert!((u - total_mass * g / 14.0).abs() < 1e-12);
    assert!((u - 0.79).abs() < 0.005, "{u}");
    let cmd = m::RateThrustCommand::new(0.0, 0.0, 0.0, u, &m::CommandLimits::default()).unwrap();
    let MavMessage::SET_ATTITUDE_TARGET(d) = cmd.to_message(
        Target {
            system: 1,
            component: 1,
        },
        0,
    ) else {
        panic!()
    };
    assert_eq!(d.thrust, u as f32);
}
