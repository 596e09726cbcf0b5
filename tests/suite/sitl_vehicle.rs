//! The composed simulated vehicle (plant + autopilot + mocap + link faults), pure: start
//! states, latency that delays delivery but not the stamps, seeded packet loss, and the
//! config checks.

use mavlink::dialects::ardupilotmega::MavMessage;
use slung::sitl::autopilot::Channel;
use slung::sitl::netsim::{DelayLine, LinkFaults};
use slung::sitl::{FlightMode, Sim, SitlConfig};

#[test]
fn start_airborne_hovers_with_load_hanging_still() {
    let cfg = SitlConfig {
        start_airborne: true,
        ..SitlConfig::default()
    };
    let mut sim = Sim::new(cfg).unwrap();
    sim.advance_to(5.0);
    let s = sim.snapshot();
    assert!(s.armed && s.mode == FlightMode::Position);
    assert!(s.state.taut);
    let r = s.state.r;
    assert!(
        (r - nalgebra::Vector3::new(0.0, 0.0, -1.5)).norm() < 0.05,
        "{r}"
    );
    assert!(
        s.state.v_load.norm() < 0.05,
        "load still: {}",
        s.state.v_load
    );
    assert!((s.state.r_load.z + 0.5).abs() < 0.05);
}

#[test]
fn ground_start_is_disarmed_with_load_beside_feet() {
    let mut sim = Sim::new(SitlConfig::default()).unwrap();
    let out = sim.advance_to(2.0);
    let s = sim.snapshot();
    assert!(!s.armed);
    assert_eq!(s.state.r.z, 0.0);
    assert_eq!(s.state.r_load, nalgebra::Vector3::new(0.3, 0.0, 0.0));
    assert!(!s.state.taut);
    // Mocap of both bodies at 200 Hz, with plant-time stamps strictly increasing.
    let mut last = [0u64; 3];
    let mut n = [0usize; 3];
    for o in &out {
        if let MavMessage::ATT_POS_MOCAP(m) = &o.msg {
            assert_eq!(o.channel, Channel::Mocap);
            let c = o.component_id as usize;
            assert!(n[c] == 0 || m.time_usec > last[c]);
            last[c] = m.time_usec;
            n[c] += 1;
        }
    }
    assert!(
        (399..=401).contains(&n[1]) && (399..=401).contains(&n[2]),
        "{n:?}"
    );
}

#[test]
fn downlink_latency_delays_delivery_not_stamps() {
    let cfg = SitlConfig {
        downlink: LinkFaults {
            latency: 0.05,
            ..LinkFaults::default()
        },
        ..SitlConfig::default()
    };
    let mut sim = Sim::new(cfg).unwrap();
    let mut checked = 0;
    // Step 10 ms at a time: what is delivered by t was true at t − 50 ms (± one step).
    for k in 1..200 {
        let t = k as f64 * 0.01;
        for o in sim.advance_to(t) {
            if let MavMessage::ATTITUDE(a) = o.msg {
                let stamp = a.time_boot_ms as f64 / 1e3;
                let age = t - stamp;
                assert!((0.049..=0.061).contains(&age), "age {age}");
                checked += 1;
            }
        }
    }
    assert!(checked > 80);
}

#[test]
fn packet_loss_is_seeded_and_near_its_rate() {
    let f = LinkFaults {
        loss: 0.3,
        seed: 42,
        ..LinkFaults::default()
    };
    let mut a = DelayLine::new(f.clone());
    let mut b = DelayLine::new(f);
    let mut kept_a = Vec::new();
    let mut kept_b = Vec::new();
    for i in 0..10_000 {
        if a.push(0.0, i) {
            kept_a.push(i);
        }
        if b.push(0.0, i) {
            kept_b.push(i);
        }
    }
    assert_eq!(kept_a, kept_b, "same seed, same losses");
    let rate = a.dropped() as f64 / 10_000.0;
    assert!((rate - 0.3).abs() < 0.02, "loss rate {rate}");
    assert_eq!(a.pop_due(0.0), Some(kept_a[0]));
}

#[test]
fn config_rejects_bad_values_by_name() {
    let e = toml::from_str::<SitlConfig>("start_airbourne = true").unwrap_err();
    assert!(e.to_string().contains("start_airbourne"));
    let cfg: SitlConfig = toml::from_str(
        "start_airborne = true\n[plant]\nthrust_factor = 0.9\n[autopilot]\npersonality = \"ardupilot\"\n",
    )
    .unwrap();
    assert!(cfg.validate("sitl").is_ok());
    let bad = SitlConfig {
        start_airborne: true,
        start_position: [0.0, 0.0, -0.5],
        ..SitlConfig::default()
    };
    assert_eq!(
        bad.validate("sitl").unwrap_err().field,
        "sitl.start_position[2]"
    );
    let mut bad = SitlConfig::default();
    bad.uplink.loss = 1.0;
    assert_eq!(bad.validate("sitl").unwrap_err().field, "sitl.uplink.loss");
    let mut bad = SitlConfig::default();
    bad.plant.thrust_factor = 0.5;
    let e = bad.validate("sitl").unwrap_err();
    assert_eq!(e.field, "sitl.autopilot.thrust.max_thrust_n", "{e}");
}

/// A minimal offboard controller for the test: position PD + z integrator → tilt → body
/// rates, thrust normalised by the 14 N linear model.
struct TestController {
    z_int: f64,
}

impl TestController {
    fn setpoint(
        &mut self,
        s: &slung::sitl::Snapshot,
        target: nalgebra::Vector3<f64>,
        dt: f64,
    ) -> MavMessage {
        use mavlink::dialects::ardupilotmega::{AttitudeTargetTypemask, SET_ATTITUDE_TARGET_DATA};
        let st = &s.state;
        let v = st.v_ned();
        let e = target - st.r;
        self.z_int = (self.z_int + e.z * dt).clamp(-2.0, 2.0);
        let ax = 1.5 * e.x - 2.0 * v.x;
        let ay = 1.5 * e.y - 2.0 * v.y;
        let az = 3.0 * e.z - 3.0 * v.z + 1.5 * self.z_int;
        let g = 9.81;
        let theta_ref = (-ax / g).clamp(-0.3, 0.3);
        let phi_ref = (ay / g).clamp(-0.3, 0.3);
        let f = 1.13 * (g - az) / (st.euler.x.cos() * st.euler.y.cos());
        MavMessage::SET_ATTITUDE_TARGET(SET_ATTITUDE_TARGET_DATA {
            time_boot_ms: 0,
            q: [1.0, 0.0, 0.0, 0.0],
            body_roll_rate: (5.0 * (phi_ref - st.euler.x)) as f32,
            body_pitch_rate: (5.0 * (theta_ref - st.euler.y)) as f32,
            body_yaw_rate: (-st.euler.z) as f32,
            thrust: (f / 14.0).clamp(0.0, 1.0) as f32,
            target_system: 1,
            target_component: 1,
            type_mask: AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE,
            thrust_body: [0.0; 3],
        })
    }
}

fn command(c: mavlink::dialects::ardupilotmega::MavCmd, p1: f32, p2: f32) -> MavMessage {
    MavMessage::COMMAND_LONG(mavlink::dialects::ardupilotmega::COMMAND_LONG_DATA {
        param1: p1,
        param2: p2,
        command: c,
        target_system: 1,
        target_component: 1,
        ..mavlink::dialects::ardupilotmega::COMMAND_LONG_DATA::DEFAULT
    })
}

#[test]
fn offboard_takeoff_lifts_load_then_failsafe_lands_and_disarms() {
    use mavlink::dialects::ardupilotmega::{MavCmd, MavResult};
    let gcs = mavlink::MavHeader {
        system_id: 255,
        component_id: 190,
        sequence: 0,
    };
    let mut sim = Sim::new(SitlConfig::default()).unwrap();
    let mut ctl = TestController { z_int: 0.0 };
    let target = nalgebra::Vector3::new(0.0, 0.0, -2.0);
    let dt = 0.02;
    let mut acks = Vec::new();
    let mut max_load_height: f64 = 0.0;
    let mut hover_err: f64 = 0.0;
    for k in 1..(35.0 / dt) as usize {
        let t = k as f64 * dt;
        let snap = sim.snapshot();
        if t < 14.0 {
            sim.receive(gcs, ctl.setpoint(&snap, target, dt));
        }
        if (t - 0.5).abs() < dt / 2.0 {
            sim.receive(gcs, command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0));
        }
        if (t - 1.5).abs() < dt / 2.0 {
            sim.receive(gcs, command(MavCmd::MAV_CMD_DO_SET_MODE, 1.0, 6.0));
        }
        for o in sim.advance_to(t) {
            if let MavMessage::COMMAND_ACK(a) = o.msg {
                acks.push((a.command, a.result));
            }
        }
        let s = sim.snapshot();
        max_load_height = max_load_height.max(-s.state.r_load.z);
        if (10.0..14.0).contains(&t) {
            hover_err = hover_err.max((s.state.r - target).norm());
            assert!(s.state.taut, "load hangs on a taut cable at t = {t}");
        }
        assert!(s.state.r.z <= 0.0 && s.state.r_load.z <= 0.0);
    }
    assert_eq!(
        acks,
        vec![
            (
                MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                MavResult::MAV_RESULT_ACCEPTED
            ),
            (MavCmd::MAV_CMD_DO_SET_MODE, MavResult::MAV_RESULT_ACCEPTED),
        ]
    );
    assert!(max_load_height > 0.8, "load lifted to {max_load_height} m");
    assert!(hover_err < 0.1, "hover error {hover_err} m");
    let s = sim.snapshot();
    // PX4's default offboard-loss action without RC: POSCTL, down to the ground, disarmed.
    assert!(
        s.failsafe && s.mode == FlightMode::Position && !s.armed,
        "{s:?}"
    );
    assert!(
        s.state.r.z == 0.0 && s.state.r_load.z == 0.0,
        "both on the ground"
    );
    assert!(s.state.r.xy().norm() < 0.3, "no fly-away: {}", s.state.r);
}

#[test]
fn set_message_interval_changes_the_mocap_rate() {
    let gcs = mavlink::MavHeader {
        system_id: 255,
        component_id: 190,
        sequence: 0,
    };
    let mut sim = Sim::new(SitlConfig::default()).unwrap();
    let count = |out: &[slung::sitl::autopilot::Outgoing]| {
        out.iter()
            .filter(|o| o.component_id == 1 && matches!(o.msg, MavMessage::ATT_POS_MOCAP(_)))
            .count()
    };
    assert!((199..=201).contains(&count(&sim.advance_to(1.0))));
    // 50 Hz (20 000 µs), then off (−1).
    sim.receive(
        gcs,
        command(
            mavlink::dialects::ardupilotmega::MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
            138.0,
            20_000.0,
        ),
    );
    sim.advance_to(1.01);
    let n = count(&sim.advance_to(2.01));
    assert!((49..=51).contains(&n), "{n} frames at 50 Hz");
    sim.receive(
        gcs,
        command(
            mavlink::dialects::ardupilotmega::MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
            138.0,
            -1.0,
        ),
    );
    sim.advance_to(2.02);
    assert_eq!(count(&sim.advance_to(3.0)), 0);
}
