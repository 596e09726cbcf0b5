//! The constrained MPC of section 3 on Clarabel: it is the finite-horizon LQ law when no
//! bound is active, it keeps every bound when they are, it gives a defined command from a
//! state outside the bounds, and on the figure-eight it beats the paper's figures.
//!
//! Solves here run without a time limit so that the results do not depend on how loaded
//! the test machine is; the real-time path is covered by `slung sim` and the bench.

use nalgebra::{DMatrix, DVector, Vector3};
use slung::config::Config;
use slung::model::{self, idx, Input, State};
use slung::mpc::clarabel_qp::ClarabelQp;
use slung::mpc::{
    self, Controller, Fallback, FigureEight, Hover, MpcController, MpcProblem, Plan, QpSolver,
    SolveStatus,
};

fn problem(cfg: &Config) -> MpcProblem {
    let mut p = mpc::config::mpc_problem(&cfg.model, &cfg.limits, &cfg.controller);
    p.time_limit_s = f64::INFINITY;
    p
}

fn controller(cfg: &Config) -> MpcController {
    let p = problem(cfg);
    let lqr = mpc::Lqr::new(
        &cfg.model,
        &cfg.limits,
        &cfg.controller.q_x,
        &cfg.controller.q_u,
    )
    .unwrap();
    let qp = ClarabelQp::new(&p).unwrap();
    MpcController::new(
        p,
        Box::new(qp),
        lqr,
        cfg.limits,
        cfg.controller.fallback_plan_s,
    )
}

/// The finite-horizon LQ gain K_0 by the backward Riccati recursion
/// P_N = P, K_j = (R + BᵀP_{j+1}B)⁻¹ BᵀP_{j+1}A, P_j = Q + AᵀP_{j+1}(A − B K_j).
fn riccati_k0(p: &MpcProblem) -> DMatrix<f64> {
    let a = DMatrix::from_column_slice(13, 13, p.a.as_slice());
    let b = DMatrix::from_column_slice(13, 4, p.b.as_slice());
    let q = DMatrix::from_diagonal(&DVector::from_column_slice(p.q.as_slice()));
    let r = DMatrix::from_diagonal(&DVector::from_column_slice(p.r.as_slice()));
    let mut pp = DMatrix::from_diagonal(&DVector::from_column_slice(p.p.as_slice()));
    let mut k = DMatrix::zeros(4, 13);
    for _ in 0..p.n {
        let s = &r + b.transpose() * &pp * &b;
        k = s.lu().solve(&(b.transpose() * &pp * &a)).unwrap();
        pp = &q + a.transpose() * &pp * (&a - &b * &k);
    }
    k
}

#[test]
fn unconstrained_mpc_equals_the_finite_horizon_lq_law() {
    let cfg = Config::default();
    let p = problem(&cfg);
    assert_eq!((p.n, p.m), (50, 50));
    let k0 = riccati_k0(&p);
    let hover = Hover::default();
    let mut c = controller(&cfg);
    let x_ref = mpc::Reference::state(&hover, 0.0);
    for (i, dev) in [
        [
            0.05, -0.03, 0.02, 0.02, 0.0, -0.01, 0.01, -0.02, 0.03, 0.04, -0.02, 0.0, 0.01,
        ],
        [
            -0.1, 0.08, -0.05, 0.0, 0.03, 0.0, -0.01, 0.01, -0.05, -0.12, 0.1, 0.02, -0.03,
        ],
    ]
    .iter()
    .enumerate()
    {
        let e = State::from_column_slice(dev);
        let x = x_ref + e;
        let cmd = c.compute(0.0, &x, &hover);
        assert_eq!(cmd.status, SolveStatus::Solved);
        let want = model::hover_input(&cfg.model)
            - Input::from_column_slice((&k0 * DVector::from_column_slice(e.as_slice())).as_slice());
        // No bound may be active in this case, or the comparison means nothing.
        let plan = c.last_plan();
        for u in &plan.u {
            for k in 0..3 {
                assert!(
                    u[k].abs() < 0.9 * std::f64::consts::PI,
                    "case {i}: rate bound active"
                );
            }
        }
        let err = (cmd.u - want).amax();
        assert!(
            err < 1e-6,
            "case {i}: MPC {} vs LQ {} (err {err:e})",
            cmd.u,
            want
        );
    }
}

#[test]
fn bounds_hold_when_they_are_hit() {
    crate::common::yield_to_real_time();
    let cfg = Config::default();
    let mut c = controller(&cfg);
    // A 6 m step to the side and 2 m up: the inputs and the tilt saturate.
    let target = Hover {
        position: [6.0, -4.0, -3.5],
        yaw: 0.0,
    };
    let mut x = model::hover_state(Vector3::new(0.0, 0.0, -1.5));
    let p = cfg.model;
    let lim = cfg.limits;
    let mut saw_rate_bound = false;
    let mut saw_tilt_bound = false;
    for k in 0..240 {
        let t = k as f64 / 80.0;
        let cmd = c.compute(t, &x, &target);
        assert_eq!(cmd.status, SolveStatus::Solved, "tick {k}");
        assert_eq!(cmd.fallback, Fallback::None);
        let plan = c.last_plan();
        for u in plan.u.iter().chain(std::iter::once(&cmd.u)) {
            for i in 0..3 {
                assert!(
                    u[i].abs() <= lim.rate_max + 1e-7,
                    "rate {} out of bounds",
                    u[i]
                );
                saw_rate_bound |= u[i].abs() > lim.rate_max - 1e-3;
            }
            assert!(u[3] >= lim.thrust_min - 1e-7 && u[3] <= lim.thrust_max + 1e-7);
        }
        for xp in &plan.x[1..] {
            // Soft bounds, exact penalty: no slack is used when the hard problem is feasible.
            assert!(
                xp[idx::THETA].abs() <= lim.pitch_max + 1e-6,
                "theta {}",
                xp[idx::THETA]
            );
            assert!(
                xp[idx::PHI].abs() <= lim.roll_max + 1e-6,
                "phi {}",
                xp[idx::PHI]
            );
            assert!(xp[idx::Z] >= lim.z_min - 1e-6 && xp[idx::Z] <= lim.z_max + 1e-6);
            saw_tilt_bound |= xp[idx::THETA].abs().max(xp[idx::PHI].abs()) > lim.pitch_max - 1e-3;
        }
        x = model::integrate::rk4_span(&p, &x, &cmd.u, 1.0 / 80.0, 5);
    }
    assert!(saw_rate_bound, "the case never reached a rate bound");
    assert!(saw_tilt_bound, "the case never reached a tilt bound");
}

#[test]
fn a_state_outside_the_bounds_gives_a_defined_command() {
    let cfg = Config::default();
    let mut c = controller(&cfg);
    let hover = Hover::default();
    let mut x = model::hover_state(Vector3::new(0.0, 0.0, 0.3)); // 0.3 m below ground
    x[idx::THETA] = 0.8; // beyond π/6
    x[idx::PHI] = -0.7;
    x[idx::W] = 2.0; // descending fast
    let cmd = c.compute(0.0, &x, &hover);
    assert_eq!(cmd.status, SolveStatus::Solved);
    assert!(cmd.u.iter().all(|v| v.is_finite()));
    // It steers back: pitch down hard, roll up hard, climb at full thrust.
    assert!(cmd.u[idx::Q] < -1.0, "{}", cmd.u);
    assert!(cmd.u[idx::P] > 1.0, "{}", cmd.u);
    assert!(
        (cmd.u[idx::FT] - cfg.limits.thrust_max).abs() < 1e-6,
        "{}",
        cmd.u
    );
    // A non-finite state gives the LQR fallback on safe values, never NaN.
    let mut bad = x;
    bad[idx::U] = f64::NAN;
    let cmd = c.compute(0.0125, &bad, &hover);
    assert!(cmd.u.iter().all(|v| v.is_finite()), "{}", cmd.u);
    assert_ne!(cmd.status, SolveStatus::Solved);
    assert!(cmd.u[3] <= cfg.limits.thrust_max);
}

/// A backend that always fails, to exercise the fallback chain.
struct Failing {
    inner: ClarabelQp,
    fail_from: usize,
    calls: usize,
}
impl QpSolver for Failing {
    fn name(&self) -> &'static str {
        "failing"
    }
    fn solve(&mut self, x0: &State, refs: &[State], plan: &mut Plan) -> mpc::SolveInfo {
        self.calls += 1;
        let info = self.inner.solve(x0, refs, plan);
        if self.calls > self.fail_from {
            for u in plan.u.iter_mut() {
                u[0] = f64::NAN;
            }
            return mpc::SolveInfo {
                status: SolveStatus::MaxTime,
                iterations: info.iterations,
            };
        }
        info
    }
}

#[test]
fn failed_solves_fall_back_to_the_shifted_plan_then_lqr() {
    let cfg = Config::default();
    let p = problem(&cfg);
    let lqr = mpc::Lqr::new(
        &cfg.model,
        &cfg.limits,
        &cfg.controller.q_x,
        &cfg.controller.q_u,
    )
    .unwrap();
    let failing = Failing {
        inner: ClarabelQp::new(&p).unwrap(),
        fail_from: 1,
        calls: 0,
    };
    let mut c = MpcController::new(p, Box::new(failing), lqr.clone(), cfg.limits, 0.5);
    let fig = FigureEight::default();
    let x = model::hover_state(Vector3::new(0.0, 0.0, -1.5));
    let first = c.compute(6.0, &x, &fig);
    assert_eq!(first.fallback, Fallback::None);
    let good = c.last_plan().u.clone();
    // 0.15 s later: the plan's step 1 (0.1–0.2 s), shifted.
    let cmd = c.compute(6.15, &x, &fig);
    assert!(
        matches!(cmd.fallback, Fallback::ShiftedPlan { .. }),
        "{:?}",
        cmd.fallback
    );
    assert!((cmd.u - good[1]).amax() < 1e-12);
    // Past fallback_plan_s: the LQR.
    let cmd = c.compute(6.6, &x, &fig);
    assert_eq!(cmd.fallback, Fallback::Lqr);
    let want = lqr.control(&x, &mpc::Reference::state(&fig, 6.6));
    assert!((cmd.u - want).amax() < 1e-12);
    assert!(cmd.u.iter().all(|v| v.is_finite()));
    assert_eq!(c.fallbacks, 2);
}

#[test]
fn mpc_beats_the_papers_figures_on_the_figure_eight() {
    crate::common::yield_to_real_time();
    let cfg = Config::default();
    let mut c = controller(&cfg);
    let run = slung::sim::run(&cfg, &mut c, &FigureEight::default(), 35.0);
    let m = &run.metrics;
    // Paper section 4.2: 34.6 mm (vehicle) and 10.3 mm (load).
    assert!(m.mean_abs_x_err_vehicle_mm <= 34.6, "{m:?}");
    assert!(m.mean_abs_x_err_load_mm <= 10.3, "{m:?}");
    // The preview removes the LQR's ~0.8 s lag.
    assert!(m.lag_vehicle_s <= 0.1 && m.lag_load_s <= 0.1, "{m:?}");
    assert_eq!(m.constraint_violations, 0);
    assert!(run
        .ticks
        .iter()
        .all(|k| k.status == "solved" && !k.fallback));
}
