//! The LQR baseline of section 4.1: the CARE is solved to a tight residual, the gain
//! stabilises the hover linearisation, and the closed loop reproduces the paper's lag.

use nalgebra::DMatrix;
use slung::config::Config;
use slung::mpc::lqr::{care_residual, solve_care, solve_lyapunov};
use slung::mpc::{FigureEight, Lqr, LqrController};

#[test]
fn care_residual_is_below_1e_9() {
    let cfg = Config::default();
    let lqr = Lqr::new(
        &cfg.model,
        &cfg.limits,
        &cfg.controller.q_x,
        &cfg.controller.q_u,
    )
    .unwrap();
    assert!(
        lqr.residual <= 1e-9,
        "relative CARE residual {}",
        lqr.residual
    );
    // X is symmetric positive definite (Q > 0).
    let x = DMatrix::from_column_slice(13, 13, lqr.x.as_slice());
    assert!((&x - x.transpose()).amax() < 1e-9 * x.amax());
    let eig = x.symmetric_eigenvalues();
    assert!(eig.min() > 0.0, "X eigenvalues {eig}");
    // A − BK is Hurwitz.
    let lin = slung::model::hover_linearisation(&cfg.model);
    let acl = lin.a - lin.b * lqr.k;
    let acl = DMatrix::from_column_slice(13, 13, acl.as_slice());
    let max_re = acl
        .complex_eigenvalues()
        .iter()
        .map(|e| e.re)
        .fold(f64::NEG_INFINITY, f64::max);
    assert!(max_re < 0.0, "closed loop not stable: max Re = {max_re}");
}

#[test]
fn care_matches_the_scalar_closed_form() {
    // ẋ = a x + b u, cost q x² + r u²: X = r (a + sqrt(a² + b² q / r)) / b².
    let (a, b, q, r) = (0.7, 2.0, 3.0, 0.5);
    let x = solve_care(
        &DMatrix::from_element(1, 1, a),
        &DMatrix::from_element(1, 1, b),
        &DMatrix::from_element(1, 1, q),
        &DMatrix::from_element(1, 1, r),
    )
    .unwrap();
    let want = r * (a + (a * a + b * b * q / r).sqrt()) / (b * b);
    assert!(
        (x[(0, 0)] - want).abs() < 1e-12 * want,
        "{} vs {want}",
        x[(0, 0)]
    );
    // Double integrator with unit weights: X = [[√3, 1], [1, √3]].
    let a2 = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, 0.0, 0.0]);
    let b2 = DMatrix::from_row_slice(2, 1, &[0.0, 1.0]);
    let q2 = DMatrix::identity(2, 2);
    let r2 = DMatrix::identity(1, 1);
    let x2 = solve_care(&a2, &b2, &q2, &r2).unwrap();
    let s3 = 3f64.sqrt();
    let want2 = DMatrix::from_row_slice(2, 2, &[s3, 1.0, 1.0, s3]);
    assert!((&x2 - want2).amax() < 1e-12);
    assert!(care_residual(&a2, &b2, &q2, &r2, &x2) < 1e-14);
}

#[test]
fn lyapunov_solution_satisfies_its_equation() {
    let a = DMatrix::from_row_slice(3, 3, &[-1.0, 2.0, 0.0, 0.0, -3.0, 1.0, 0.5, 0.0, -2.0]);
    let c = DMatrix::from_row_slice(3, 3, &[1.0, 0.2, 0.0, 0.2, 2.0, 0.1, 0.0, 0.1, 3.0]);
    let x = solve_lyapunov(&a, &c).unwrap();
    let res = a.transpose() * &x + &x * &a - &c;
    assert!(res.amax() < 1e-12);
}

#[test]
fn lqr_lags_the_figure_eight_as_in_the_paper() {
    let cfg = Config::default();
    let lqr = Lqr::new(
        &cfg.model,
        &cfg.limits,
        &cfg.controller.q_x,
        &cfg.controller.q_u,
    )
    .unwrap();
    let mut c = LqrController::new(lqr, cfg.limits);
    let reference = FigureEight::default();
    let run = slung::sim::run(&cfg, &mut c, &reference, 35.0);
    let m = &run.metrics;
    // Paper section 4.2: the LQR lags by about 0.8 s.
    assert!(
        (0.6..=0.95).contains(&m.lag_vehicle_s),
        "vehicle lag {} s",
        m.lag_vehicle_s
    );
    assert!(
        (0.6..=0.95).contains(&m.lag_load_s),
        "load lag {} s",
        m.lag_load_s
    );
    assert_eq!(m.constraint_violations, 0);
    // Every applied input is within Table 1.
    for k in &run.ticks {
        assert!(k.u[3] >= 0.0 && k.u[3] <= 14.0);
        for i in 0..3 {
            assert!(k.u[i].abs() <= std::f64::consts::PI);
        }
        assert!(k.tension > 0.0, "cable went slack at t = {}", k.t);
    }
    assert_eq!(run.ticks.len(), 2800);
}

/// Yaw is decoupled in the hover linearisation (ψ̇ = r), so the weight on ψ alone sets
/// the yaw loop: with the paper's 1e-6 its closed-loop pole is at about −0.01 /s (a 100 s
/// time constant: yaw unheld, which on ArduCopter SITL let a yaw disturbance turn the
/// vehicle until the ψ = 0 linearisation failed and it flew away). The default 1e-2 puts
/// it at −1 /s, and leaves every other pole where the paper's weights put it.
#[test]
fn the_yaw_loop_has_a_time_constant_of_about_a_second() {
    let cfg = Config::default();
    let lin = slung::model::hover_linearisation(&cfg.model);
    let poles = |q_x: &[f64; 13]| {
        let lqr = Lqr::new(&cfg.model, &cfg.limits, q_x, &cfg.controller.q_u).unwrap();
        let acl = lin.a - lin.b * lqr.k;
        let acl = DMatrix::from_column_slice(13, 13, acl.as_slice());
        let mut p: Vec<(f64, f64)> = acl
            .complex_eigenvalues()
            .iter()
            .map(|e| (e.re, e.im))
            .collect();
        p.sort_by(|a, b| a.partial_cmp(b).unwrap());
        (p, acl[(8, 8)])
    };
    let (ours, yaw) = poles(&cfg.controller.q_x);
    let mut paper_q = cfg.controller.q_x;
    paper_q[8] = 1e-6;
    let (paper, yaw_paper) = poles(&paper_q);
    println!("yaw pole: {yaw:.3} /s (paper's weights: {yaw_paper:.4} /s)");
    assert!((-1.5..=-0.7).contains(&yaw), "{yaw}");
    assert!((-0.02..0.0).contains(&yaw_paper), "{yaw_paper}");
    // The other twelve poles are the paper's.
    let others = |p: &[(f64, f64)], y: f64| -> Vec<(f64, f64)> {
        let i = p
            .iter()
            .position(|e| (e.0 - y).abs() < 1e-9 && e.1 == 0.0)
            .unwrap();
        p.iter()
            .enumerate()
            .filter(|(k, _)| *k != i)
            .map(|(_, e)| *e)
            .collect()
    };
    for (a, b) in others(&ours, yaw).iter().zip(others(&paper, yaw_paper)) {
        assert!(
            (a.0 - b.0).abs() < 1e-6 && (a.1 - b.1).abs() < 1e-6,
            "{a:?} {b:?}"
        );
    }
}
