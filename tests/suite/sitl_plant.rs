//! The SITL plant against physics: in taut flight with faults off it is the model of eq. (22);
//! a slack load falls freely and the cable re-tightens with conserved momentum; neither body
//! goes below the ground; the rate loop is first order; the faults act as configured.

use nalgebra::Vector3;
use slung::model::{self, idx, Input, Params};
use slung::sitl::{Plant, PlantSettings, PlantState};

fn ideal() -> PlantSettings {
    PlantSettings {
        rate_time_constant: 0.0,
        ..PlantSettings::default()
    }
}

/// A manoeuvre: roll and pitch oscillations of about ±0.3 rad around level, a yaw sweep, and
/// thrust that holds height on average, evaluated on the reference state `x`.
fn manoeuvre(p: &Params, x: &model::State, t: f64) -> Input {
    let q = 0.6 * (2.0 * t).cos();
    let pr = 0.4 * (1.3 * t).cos();
    let r = 0.2 * (0.7 * t).cos();
    let tilt = x[idx::PHI].cos() * x[idx::THETA].cos();
    let ft = p.hover_thrust() / tilt * (1.0 + 0.03 * (3.0 * t).sin());
    Input::new(pr, q, r, ft)
}

#[test]
fn taut_plant_matches_model_rk4() {
    let p = Params::default();
    let x0 = model::hover_state(Vector3::new(0.0, 0.0, -2.0));
    let mut plant = Plant::new(p, ideal(), PlantState::from_model(&p, &x0));
    let dt = 1.0 / 400.0;
    let mut x = x0;
    let mut max_err: f64 = 0.0;
    let mut min_tension = f64::INFINITY;
    let mut max_swing: f64 = 0.0;
    for k in 0..(5 * 400) {
        let u = manoeuvre(&p, &x, k as f64 * dt);
        min_tension = min_tension.min(plant.tension(&u));
        plant.step(dt, &u);
        x = model::rk4(&p, &x, &u, dt);
        let xp = plant.state().to_model().unwrap_or_else(|| {
            panic!(
                "slack at k={k} T={} st={:?}",
                plant.tension(&u),
                plant.state()
            )
        });
        max_err = max_err.max((xp - x).amax());
        max_swing = max_swing.max(model::swing_angle(&p, &x));
    }
    // A real manoeuvre (the load swings), tension positive throughout, and agreement to
    // rounding error over 5 s.
    assert!(max_swing > 0.05, "swing {max_swing}");
    assert!(min_tension > 0.0);
    assert!(max_err < 1e-9, "max state difference {max_err}");
}

#[test]
fn slack_load_falls_freely_and_cable_jerk_conserves_momentum() {
    let p = Params::default();
    let settings = PlantSettings {
        load_drag_factor: 0.0,
        ..ideal()
    };
    // Vehicle hovering on its own thrust at z = −3; load held 0.5 m below, released at rest.
    let mut s = PlantState::hover(&p, Vector3::new(0.0, 0.0, -3.0));
    s.r_load = Vector3::new(0.0, 0.0, -2.5);
    s.taut = false;
    let mut plant = Plant::new(p, settings, s);
    let u = Input::new(0.0, 0.0, 0.0, p.m_f * p.g);
    let dt = 1.0 / 400.0;
    let mut t = 0.0;
    loop {
        let before = *plant.state();
        plant.step(dt, &u);
        t += dt;
        let after = *plant.state();
        if after.taut {
            // The step that tightened the cable: total momentum changes only by the
            // external impulse (gravity on both bodies minus thrust) over dt.
            let ext = Vector3::new(0.0, 0.0, (p.m_f + p.m_l) * p.g - p.m_f * p.g) * dt;
            let dp = after.momentum(&p) - before.momentum(&p) - ext;
            assert!(dp.norm() < 1e-9, "momentum not conserved: {dp}");
            // Inelastic: no relative velocity along the cable afterwards.
            let n = (after.r_load - after.r).normalize();
            let v_rel = (after.v_load - after.v_ned()).dot(&n);
            assert!(v_rel.abs() < 1e-9, "relative velocity along cable {v_rel}");
            // The load hit the end of the cable at v = √(2 g 0.5): the vehicle is jerked
            // down by the momentum share m_L/(m_F+m_L) of that.
            let v_hit = (2.0 * p.g * 0.5).sqrt();
            let expect = p.m_l / (p.m_f + p.m_l) * v_hit;
            assert!(
                (after.v_ned().z - expect).abs() < 0.03,
                "vehicle jerked to {} m/s, expected about {expect}",
                after.v_ned().z
            );
            assert!((after.r_load - after.r).norm() - p.cable_length < 1e-12);
            break;
        }
        // Free fall until then: z_L = −2.5 + ½ g t², vehicle untouched.
        let z_free = -2.5 + 0.5 * p.g * t * t;
        assert!(
            (after.r_load.z - z_free).abs() < 1e-9,
            "load at {} not in free fall {z_free}",
            after.r_load.z
        );
        assert!((after.r.z + 3.0).abs() < 1e-12);
        assert!(t < 0.5, "cable never tightened");
    }
    let t_fall = (2.0 * 0.5 / p.g).sqrt();
    assert!(
        (t - t_fall).abs() <= dt + 1e-9,
        "tightened at {t}, expected {t_fall}"
    );
}

#[test]
fn ground_contact_keeps_bodies_above_ground_and_load_at_rest() {
    let p = Params::default();
    let settings = PlantSettings {
        wind_ned: [2.0, 1.0, 0.0],
        ..PlantSettings::default()
    };
    let s = PlantState::on_ground(0.0, 0.0, 0.3);
    let mut plant = Plant::new(p, settings, s);
    let motors_off = Input::zeros();
    for _ in 0..800 {
        plant.step(1.0 / 400.0, &motors_off);
        let st = plant.state();
        assert!(st.r.z <= 0.0 && st.r_load.z <= 0.0);
    }
    let st = plant.state();
    // The load rests where it was despite a 2.2 m/s breeze (drag ≪ μ m_L g).
    assert!(
        (st.r_load - Vector3::new(0.3, 0.0, 0.0)).norm() < 1e-12,
        "{}",
        st.r_load
    );
    assert!(st.v_load.norm() == 0.0);
    // The vehicle stands level on its legs.
    assert!(st.r.norm() < 1e-12 && st.euler.x == 0.0 && st.euler.y == 0.0);
    assert!(plant.vehicle_on_ground() && plant.load_on_ground() && !st.taut);

    // Dropped from 0.5 m with the motors off, both land and stay at z = 0.
    let mut s = PlantState::hover(&p, Vector3::new(0.0, 0.0, -1.2));
    s.r_load.z = -0.3;
    s.taut = false;
    let mut plant = Plant::new(p, PlantSettings::default(), s);
    let mut min_z: f64 = -10.0;
    for _ in 0..800 {
        plant.step(1.0 / 400.0, &motors_off);
        min_z = min_z.max(plant.state().r.z).max(plant.state().r_load.z);
    }
    assert!(min_z <= 0.0, "a body went below ground: {min_z}");
    assert!(plant.vehicle_on_ground() && plant.load_on_ground());
    assert!(plant.state().v_load.norm() < 1e-12);
}

#[test]
fn takeoff_lifts_the_load_off_the_ground() {
    let p = Params::default();
    let mut plant = Plant::new(
        p,
        PlantSettings::default(),
        PlantState::on_ground(0.0, 0.0, 0.3),
    );
    // Climb at 1.15 × hover thrust for 1.5 s, then hover thrust.
    let dt = 1.0 / 400.0;
    for k in 0..1200 {
        let ft = if k < 600 { 1.15 } else { 1.0 } * p.hover_thrust();
        plant.step(dt, &Input::new(0.0, 0.0, 0.0, ft));
    }
    let st = plant.state();
    assert!(st.taut, "cable taut once the load hangs");
    assert!(st.r_load.z < -0.05, "load lifted, z_L = {}", st.r_load.z);
    assert!(((st.r - st.r_load).norm() - p.cable_length).abs() < 1e-9);
}

#[test]
fn thrust_factor_needs_thrust_over_factor_to_hover() {
    let p = Params::default();
    let factor = 0.9;
    let settings = PlantSettings {
        thrust_factor: factor,
        ..ideal()
    };
    let x0 = model::hover_state(Vector3::new(0.0, 0.0, -2.0));
    let mut plant = Plant::new(p, settings.clone(), PlantState::from_model(&p, &x0));
    let u = Input::new(0.0, 0.0, 0.0, p.hover_thrust() / factor);
    plant.step(2.0, &u);
    let z = plant.state().r.z;
    assert!(
        (z + 2.0).abs() < 1e-9,
        "hover with f/factor drifted to z = {z}"
    );

    // Commanding the nominal hover thrust, the system sinks at (1 − factor) g.
    let mut plant = Plant::new(p, settings, PlantState::from_model(&p, &x0));
    plant.step(1.0, &model::hover_input(&p));
    let dz = plant.state().r.z + 2.0;
    let expect = 0.5 * (1.0 - factor) * p.g;
    // Load drag slows the descent slightly (< 2 %).
    assert!(
        (dz - expect).abs() < 0.02 * expect,
        "sank {dz} m, expected {expect}"
    );
}

#[test]
fn wind_pushes_the_load_with_the_configured_drag() {
    let p = Params::default();
    let wind = 3.0;
    for drag_factor in [1.0, 2.0] {
        let settings = PlantSettings {
            wind_ned: [wind, 0.0, 0.0],
            load_drag_factor: drag_factor,
            ..ideal()
        };
        let x0 = model::hover_state(Vector3::new(0.0, 0.0, -2.0));
        let mut plant = Plant::new(p, settings, PlantState::from_model(&p, &x0));
        let dt = 1e-3;
        plant.step(dt, &model::hover_input(&p));
        // Hanging straight down, the horizontal drag k w² is perpendicular to the cable:
        // the load accelerates downwind at k w² / m_L and the vehicle not at all.
        let a = plant.state().v_load.x / dt;
        let expect = drag_factor * p.drag_factor() * wind * wind / p.m_l;
        assert!(
            (a - expect).abs() < 0.01 * expect,
            "a_L = {a}, expected {expect}"
        );
        assert!(plant.state().v_ned().x.abs() < 0.01 * expect * dt);
    }

    // Vehicle drag: with k_F set, the vehicle alone is pushed at k_F w² / m_F.
    let settings = PlantSettings {
        wind_ned: [0.0, wind, 0.0],
        vehicle_drag: 0.05,
        load_drag_factor: 0.0,
        ..ideal()
    };
    let x0 = model::hover_state(Vector3::new(0.0, 0.0, -2.0));
    let mut plant = Plant::new(p, settings, PlantState::from_model(&p, &x0));
    let dt = 1e-3;
    plant.step(dt, &model::hover_input(&p));
    let a = plant.state().v_ned().y / dt;
    let expect = 0.05 * wind * wind / p.m_f;
    assert!(
        (a - expect).abs() < 0.01 * expect,
        "a_F = {a}, expected {expect}"
    );
}

#[test]
fn gust_is_one_minus_cosine() {
    let s = PlantSettings {
        wind_ned: [1.0, 0.0, 0.0],
        gust_ned: [0.0, 3.0, 0.0],
        gust_start: 2.0,
        gust_duration: 1.0,
        ..PlantSettings::default()
    };
    assert_eq!(s.wind_at(1.9), Vector3::new(1.0, 0.0, 0.0));
    assert!((s.wind_at(2.5) - Vector3::new(1.0, 3.0, 0.0)).norm() < 1e-12);
    assert!((s.wind_at(3.0) - Vector3::new(1.0, 0.0, 0.0)).norm() < 1e-12);
    assert_eq!(s.wind_at(3.1), Vector3::new(1.0, 0.0, 0.0));
}

#[test]
fn rate_loop_is_first_order_lag() {
    let p = Params::default();
    let tau = 0.02;
    let settings = PlantSettings {
        rate_time_constant: tau,
        ..PlantSettings::default()
    };
    let x0 = model::hover_state(Vector3::new(0.0, 0.0, -2.0));
    let mut plant = Plant::new(p, settings, PlantState::from_model(&p, &x0));
    let mut u = model::hover_input(&p);
    u[idx::P] = 1.0;
    plant.step(tau, &u);
    let p_rate = plant.state().rates.x;
    let expect = 1.0 - (-1.0f64).exp();
    assert!(
        (p_rate - expect).abs() < 1e-6,
        "p(τ) = {p_rate}, expected {expect}"
    );
    plant.step(10.0 * tau, &u);
    assert!((plant.state().rates.x - 1.0).abs() < 1e-4);
}

#[test]
fn settings_reject_unknown_keys_and_bad_values() {
    let err = toml::from_str::<PlantSettings>("thrust_factr = 0.9").unwrap_err();
    assert!(err.to_string().contains("thrust_factr"), "{err}");
    let s: PlantSettings =
        toml::from_str("thrust_factor = 0.9\nwind_ned = [1.0, 0.0, 0.0]").unwrap();
    assert!(s.validate("sitl.plant").is_ok());
    let bad = PlantSettings {
        rate_hz: 100.0,
        ..PlantSettings::default()
    };
    let e = bad.validate("sitl.plant").unwrap_err();
    assert_eq!(e.field, "sitl.plant.rate_hz");
    let bad = PlantSettings {
        rate_time_constant: -0.01,
        ..PlantSettings::default()
    };
    assert_eq!(
        bad.validate("sitl.plant").unwrap_err().field,
        "sitl.plant.rate_time_constant"
    );
}

#[test]
fn non_finite_commands_are_motors_off_not_nan_states() {
    let p = Params::default();
    let x0 = model::hover_state(Vector3::new(0.0, 0.0, -2.0));
    let mut plant = Plant::new(p, PlantSettings::default(), PlantState::from_model(&p, &x0));
    plant.step(0.1, &Input::new(f64::NAN, f64::INFINITY, 0.0, f64::NAN));
    let s = plant.state();
    assert!(s
        .r
        .iter()
        .chain(s.v_body.iter())
        .chain(s.r_load.iter())
        .all(|v| v.is_finite()));
    // Motors off: the system falls (≈ ½ g t² = 4.9 cm in 0.1 s), nothing turned.
    assert!(
        (s.r.z + 2.0 - 0.5 * p.g * 0.01).abs() < 2e-3,
        "z = {}",
        s.r.z
    );
    assert!(s.rates.norm() < 1e-12);
    plant.step(f64::NAN, &model::hover_input(&p));
    plant.step(-1.0, &model::hover_input(&p));
    assert!((plant.time() - 0.1).abs() < 1e-12, "bad dt ignored");
}

/// The plant's accelerometer (what the SITL's HIGHRES_IMU and SCALED_IMU carry): over a
/// manoeuvre that swings the load, each step's specific force is the model's a_s = (Rᵀ f_H −
/// f_T z_F)/m_F of eq. (3), averaged over the step, to 1 mm/s²; its body x and y components
/// (the cable's pull across the thrust axis) swing by more than 0.1 m/s².
#[test]
fn the_plants_accelerometer_measures_the_models_specific_force() {
    let p = Params::default();
    let x0 = model::hover_state(Vector3::new(0.0, 0.0, -2.0));
    let mut plant = Plant::new(p, ideal(), PlantState::from_model(&p, &x0));
    let dt = 1.0 / 400.0;
    let env = model::Env::none();
    let (mut max_err, mut max_xy) = (0.0f64, 0.0f64);
    for k in 0..(5 * 400) {
        let x = plant.state().to_model().expect("taut");
        let u = manoeuvre(&p, &x, k as f64 * dt);
        let a0 = model::dynamics::specific_force(&p, &x, &u, &env);
        plant.step(dt, &u);
        let x1 = plant.state().to_model().expect("taut");
        let a1 = model::dynamics::specific_force(&p, &x1, &u, &env);
        let mean = (a0 + a1) * 0.5;
        max_err = max_err.max((plant.state().specific_force - mean).amax());
        max_xy = max_xy.max(mean.x.abs()).max(mean.y.abs());
    }
    assert!(max_err < 1e-3, "largest difference {max_err} m/s²");
    assert!(
        max_xy > 0.1,
        "the pull across the thrust axis reached only {max_xy} m/s²"
    );
}
