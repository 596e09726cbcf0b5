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
    assert_eq!(e.field, "sitl.autopilot.thrust_max", "{e}");
}
