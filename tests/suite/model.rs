//! The physics of section 2 against what it must satisfy: equilibrium at hover, the cable
//! constraint, the exact Jacobian, the swing mode, the eq. (21) route, and exact ZOH.

use nalgebra::{DMatrix, Vector3};
use slung::model::dynamics::{f_eq21, vehicle_velocity_ned};
use slung::model::linear::zoh_dyn;
use slung::model::{self, idx, Input, Params, State};

/// A deterministic pseudo-random generator, so the tests need no extra crate.
struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 11) as f64) / ((1u64 << 53) as f64)
    }
    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next()
    }
}

/// A random state inside the flight envelope with the load within 45° of the vertical.
fn random_state(rng: &mut Lcg) -> (State, Input) {
    let mut x = State::zeros();
    for i in 0..3 {
        x[i] = rng.range(-2.0, 2.0);
        x[3 + i] = rng.range(-2.0, 2.0);
    }
    x[idx::Z] = rng.range(-3.5, -0.5);
    x[idx::PHI] = rng.range(-0.5, 0.5);
    x[idx::THETA] = rng.range(-0.5, 0.5);
    x[idx::PSI] = rng.range(-3.0, 3.0);
    let ang = rng.range(0.0, 0.7);
    let dir = rng.range(0.0, std::f64::consts::TAU);
    x[idx::XL] = x[idx::X] + ang.sin() * dir.cos();
    x[idx::YL] = x[idx::Y] + ang.sin() * dir.sin();
    x[idx::UL] = rng.range(-2.0, 2.0);
    x[idx::VL] = rng.range(-2.0, 2.0);
    let u = Input::new(
        rng.range(-3.0, 3.0),
        rng.range(-3.0, 3.0),
        rng.range(-3.0, 3.0),
        rng.range(2.0, 14.0),
    );
    (x, u)
}

#[test]
fn f_vanishes_at_hover() {
    let p = Params::default();
    let x = model::hover_state(Vector3::new(0.3, -0.7, -1.5));
    let u = model::hover_input(&p);
    let xd = model::f(&p, &x, &u);
    assert!(xd.amax() < 1e-12, "f at hover = {xd}");
    // The cable carries exactly the load's weight at hover (ERRATA).
    let t = model::tension(&p, &x, &u);
    assert!((t - p.m_l * p.g).abs() < 1e-12, "tension {t}");
}

#[test]
fn cable_length_is_held_along_trajectories() {
    let p = Params::default();
    let mut rng = Lcg(7);
    for _ in 0..10 {
        let x0 = model::hover_state(Vector3::new(0.0, 0.0, -1.5));
        let mut x = x0;
        // A swinging start: displace the load 20° and give it a push.
        x[idx::XL] += 0.34;
        x[idx::VL] = 0.5;
        let dt = 1.0 / 400.0;
        for k in 0..2000 {
            let t = k as f64 * dt;
            let u = Input::new(
                0.4 * (t * rng.range(0.5, 3.0)).sin(),
                0.4 * (t * 1.3).cos(),
                0.1,
                p.hover_thrust() + 0.5 * (t * 2.0).sin(),
            );
            x = model::rk4(&p, &x, &u, dt);
            let r = Vector3::new(x[0], x[1], x[2]);
            let r_l = model::load_position(&p, &x);
            let len = (r - r_l).norm();
            assert!(
                (len - p.cable_length).abs() < 1e-9,
                "cable length {len} at step {k}"
            );
            assert!(r_l.z > r.z, "load must hang below the vehicle");
            // The load velocity keeps the cable length: (r − r_L)·(ṙ − v_L) = 0 (eq. 15).
            let v = vehicle_velocity_ned(&x);
            let v_l = model::load_velocity(&p, &x);
            assert!(((r - r_l).dot(&(v - v_l))).abs() < 1e-9);
        }
    }
}

#[test]
fn jacobian_matches_central_differences() {
    let p = Params::default();
    let mut rng = Lcg(42);
    for _ in 0..50 {
        let (x, u) = random_state(&mut rng);
        let (a, b) = model::jacobian(&p, &x, &u);
        let h = 1e-6;
        for j in 0..model::NX {
            let mut xp = x;
            let mut xm = x;
            xp[j] += h;
            xm[j] -= h;
            let col = (model::f(&p, &xp, &u) - model::f(&p, &xm, &u)) / (2.0 * h);
            for i in 0..model::NX {
                let err = (a[(i, j)] - col[i]).abs();
                assert!(
                    err < 1e-6 * (1.0 + col[i].abs()),
                    "dA[{i},{j}] analytic {} vs FD {}",
                    a[(i, j)],
                    col[i]
                );
            }
        }
        for j in 0..model::NU {
            let mut up = u;
            let mut um = u;
            up[j] += h;
            um[j] -= h;
            let col = (model::f(&p, &x, &up) - model::f(&p, &x, &um)) / (2.0 * h);
            for i in 0..model::NX {
                let err = (b[(i, j)] - col[i]).abs();
                assert!(err < 1e-6 * (1.0 + col[i].abs()), "dB[{i},{j}]");
            }
        }
    }
}

#[test]
fn hover_linearisation_has_the_swing_mode() {
    let p = Params::default();
    let lin = model::hover_linearisation(&p);
    let expected = (p.g * (p.m_f + p.m_l) / (p.m_f * p.cable_length)).sqrt();
    assert!((expected - 3.452).abs() < 1e-3);
    let a = DMatrix::from_column_slice(13, 13, lin.a.as_slice());
    let eig = a.complex_eigenvalues();
    // The swing appears as an undamped pair ±iω in x and in y: two pairs.
    let n = eig
        .iter()
        .filter(|e| e.re.abs() < 1e-9 && (e.im.abs() - expected).abs() < 1e-9)
        .count();
    assert_eq!(n, 4, "eigenvalues {eig}");
    // Everything else sits at the origin (integrator chains).
    let rest = eig
        .iter()
        .filter(|e| (e.im.abs() - expected).abs() > 1e-6)
        .all(|e| e.norm() < 1e-6);
    assert!(rest, "eigenvalues {eig}");
    // The input enters where it must: thrust lifts vehicle and load together through the
    // taut cable (−1/(m_F + m_L) on ẇ), pitch rate drives θ.
    assert!((lin.b[(idx::W, idx::FT)] + 1.0 / (p.m_f + p.m_l)).abs() < 1e-12);
    assert!((lin.b[(idx::THETA, idx::Q)] - 1.0).abs() < 1e-12);
}

#[test]
fn tension_route_agrees_with_eq21_route() {
    let p = Params::default();
    let mut rng = Lcg(1234);
    for _ in 0..200 {
        let (x, u) = random_state(&mut rng);
        let a = model::f(&p, &x, &u);
        let b = f_eq21(&p, &x, &u);
        let err = (a - b).amax();
        assert!(err < 1e-9 * (1.0 + a.amax()), "routes differ by {err}");
    }
}

#[test]
fn zoh_is_exact_for_known_systems() {
    // Double integrator: A_d = [[1, δ], [0, 1]], B_d = [δ²/2, δ].
    let a = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, 0.0, 0.0]);
    let b = DMatrix::from_row_slice(2, 1, &[0.0, 1.0]);
    let dt = 0.1;
    let (ad, bd) = zoh_dyn(&a, &b, dt);
    let ad_ok = DMatrix::from_row_slice(2, 2, &[1.0, dt, 0.0, 1.0]);
    let bd_ok = DMatrix::from_row_slice(2, 1, &[dt * dt / 2.0, dt]);
    assert!((ad - ad_ok).amax() < 1e-15);
    assert!((bd - bd_ok).amax() < 1e-15);
    // First-order lag ẋ = −2x + u: A_d = e^{−2δ}, B_d = (1 − e^{−2δ})/2.
    let a = DMatrix::from_element(1, 1, -2.0);
    let b = DMatrix::from_element(1, 1, 1.0);
    let (ad, bd) = zoh_dyn(&a, &b, 0.37);
    let e = (-2.0f64 * 0.37).exp();
    assert!((ad[(0, 0)] - e).abs() < 1e-15);
    assert!((bd[(0, 0)] - (1.0 - e) / 2.0).abs() < 1e-15);
    // An undamped oscillator: A_d is a rotation by ωδ.
    let w = 3.0;
    let a = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, -w * w, 0.0]);
    let (ad, _) = zoh_dyn(&a, &b.clone().resize(2, 1, 0.0), 0.1);
    assert!((ad[(0, 0)] - (w * 0.1).cos()).abs() < 1e-14);
    assert!((ad[(0, 1)] - (w * 0.1).sin() / w).abs() < 1e-14);
}

#[test]
fn discrete_model_matches_nonlinear_step_near_hover() {
    // A small deviation from hover, propagated 0.1 s by the ZOH model and by RK4 on the
    // nonlinear plant, must agree to second order in the deviation.
    let p = Params::default();
    let lin = model::hover_linearisation(&p);
    let d = model::discretise(&lin, 0.1);
    let x0 = model::hover_state(Vector3::zeros());
    let u0 = model::hover_input(&p);
    let mut dx = State::zeros();
    dx[idx::U] = 0.01;
    dx[idx::THETA] = 0.005;
    dx[idx::XL] = 0.01;
    let du = Input::new(0.01, -0.02, 0.0, 0.05);
    let lin_next = d.a * dx + d.b * du;
    let nl_next = model::integrate::rk4_span(&p, &(x0 + dx), &(u0 + du), 0.1, 100) - x0;
    assert!((lin_next - nl_next).amax() < 1e-4, "{}", lin_next - nl_next);
}

/// An external force m_F·a on the vehicle (the observer's disturbance, eq. 3 with an extra
/// term) changes the horizontal momentum rate of vehicle plus load by exactly m_F·a: the
/// cable's pull is internal, so whatever the tension does with the extra force, it cancels.
#[test]
fn an_external_force_on_the_vehicle_adds_its_momentum_and_nothing_else() {
    let p = Params::default();
    let mut rng = Lcg(11);
    for _ in 0..200 {
        let (x, u) = random_state(&mut rng);
        let a = Vector3::new(
            rng.range(-3.0, 3.0),
            rng.range(-3.0, 3.0),
            rng.range(-3.0, 3.0),
        );
        let f0 = model::f(&p, &x, &u);
        let f1 = model::dynamics::f_ext(&p, &x, &u, &a);
        let r = model::dynamics::rotation_matrix(x[idx::PHI], x[idx::THETA], x[idx::PSI]);
        let dv = r * Vector3::new(f1[3] - f0[3], f1[4] - f0[4], f1[5] - f0[5]);
        for k in 0..2 {
            let dp = p.m_f * dv[k] + p.m_l * (f1[idx::UL + k] - f0[idx::UL + k]);
            assert!(
                (dp - p.m_f * a[k]).abs() < 1e-9,
                "axis {k}: {dp} vs {}",
                p.m_f * a[k]
            );
        }
        // Kinematics do not change.
        for i in [0, 1, 2, 6, 7, 8, idx::XL, idx::YL] {
            assert_eq!(f1[i], f0[i]);
        }
    }
    let (x, u) = random_state(&mut rng);
    assert_eq!(
        model::dynamics::f_ext(&p, &x, &u, &Vector3::zeros()),
        model::f(&p, &x, &u)
    );
}

/// The vehicle's linear drag (`vehicle_drag` = c_F): the same as an external force of
/// −c_F ṙ on the vehicle, so the horizontal momentum of vehicle plus load changes by
/// exactly −c_F ṙ; and in the hover linearisation it damps the vehicle's velocity,
/// ∂(m_F v̇ + m_L v̇_L)/∂v = −c_F (the MPC and the LQR plan with it).
#[test]
fn the_vehicles_drag_is_an_external_force_against_its_velocity() {
    let p0 = Params::default();
    let p = Params {
        vehicle_drag: 0.35,
        ..p0
    };
    let mut rng = Lcg(12);
    for _ in 0..200 {
        let (x, u) = random_state(&mut rng);
        let r = model::dynamics::rotation_matrix(x[idx::PHI], x[idx::THETA], x[idx::PSI]);
        let r_dot = r * Vector3::new(x[idx::U], x[idx::V], x[idx::W]);
        let a = -r_dot * (p.vehicle_drag / p.m_f);
        let with_drag = model::f(&p, &x, &u);
        let as_force = model::dynamics::f_ext(&p0, &x, &u, &a);
        for i in 0..13 {
            assert!(
                (with_drag[i] - as_force[i]).abs() < 1e-9 * (1.0 + as_force[i].abs()),
                "state {i}: {} vs {}",
                with_drag[i],
                as_force[i]
            );
        }
        let f0 = model::f(&p0, &x, &u);
        let dv = r * Vector3::new(
            with_drag[3] - f0[3],
            with_drag[4] - f0[4],
            with_drag[5] - f0[5],
        );
        for k in 0..2 {
            let dp = p.m_f * dv[k] + p.m_l * (with_drag[idx::UL + k] - f0[idx::UL + k]);
            assert!(
                (dp + p.vehicle_drag * r_dot[k]).abs() < 1e-9,
                "axis {k}: {dp}"
            );
        }
    }
    // At hover (level, ψ = 0: body axes = NED), the total momentum's rate against the
    // vehicle's velocity u is −c_F, and 0 without drag.
    for (pp, want) in [(p0, 0.0), (p, -0.35)] {
        let lin = model::linear::hover_linearisation(&pp);
        let d = pp.m_f * lin.a[(idx::U, idx::U)] + pp.m_l * lin.a[(idx::UL, idx::U)];
        assert!((d - want).abs() < 1e-9, "{d} vs {want}");
    }
}

/// The environment of `model::Env`: still air and no force is eq. (22) bit for bit; the
/// load drag of eq. (12) acts on the airspeed, so a load drifting with the wind feels none
/// and a load at rest in a wind feels ½ C_D ρ A_L |w| w; an external force on the load acts
/// on it as that drag does (through the tension on the vehicle too).
#[test]
fn the_environment_moves_the_drag_to_the_airspeed_and_adds_forces() {
    use slung::model::{f, f_env, hover_input, hover_state, idx, Env, Params};
    let p = Params::default();
    let mut x = hover_state(nalgebra::Vector3::new(0.0, 0.0, -1.5));
    x[idx::THETA] = 0.05;
    x[idx::XL] += 0.1;
    x[idx::U] = 0.7;
    x[idx::UL] = 0.4;
    let u = hover_input(&p);
    assert_eq!(f_env(&p, &x, &u, &Env::none()), f(&p, &x, &u));
    // At rest in a 2 m/s wind north: the load's drag, as an external force, is the wind.
    let x0 = hover_state(nalgebra::Vector3::new(0.0, 0.0, -1.5));
    let wind = Env {
        wind: [2.0, 0.0, 0.0],
        ..Env::none()
    };
    let drag = 0.5 * p.load_drag_coefficient * p.air_density * p.load_area * 4.0;
    let force = Env {
        a_load: [drag / p.m_l, 0.0, 0.0],
        ..Env::none()
    };
    let (a, b) = (f_env(&p, &x0, &u, &wind), f_env(&p, &x0, &u, &force));
    assert!((a - b).amax() < 1e-12, "{a} vs {b}");
    assert!((a[idx::UL] - drag / p.m_l).abs() < 1e-12, "{}", a[idx::UL]);
    // A load moving with the air: no drag (the load's horizontal acceleration is the
    // cable's alone, as in still air at rest).
    let mut xw = x0;
    xw[idx::UL] = 2.0;
    xw[idx::U] = 2.0;
    let still = f(&p, &x0, &u);
    let moving = f_env(&p, &xw, &u, &wind);
    assert!((moving[idx::UL] - still[idx::UL]).abs() < 1e-12);
}
