//! Cross-validation of the Riccati interior point (`--solver riccati`) against Clarabel on
//! QPs recorded from closed-loop figure-eight runs: the paper's case, a fast figure-eight
//! on tightened limits (so input and tilt bounds are active), a control horizon M < N, and
//! measured states outside the bounds (the soft case). Each QP is solved by both backends;
//! the objectives, scored by the shared `MpcProblem::objective`, agree to 1e-5 relative
//! and the first inputs to 1e-3 (rad/s, N). The whole closed loop gives the same tracking
//! figures with either backend, within 0.5 mm.
//!
//! Solves run without a time limit, so the results do not depend on machine load.

use nalgebra::Vector3;
use slung::config::Config;
use slung::model::{self, idx, State};
use slung::mpc::clarabel_qp::ClarabelQp;
use slung::mpc::riccati::RiccatiQp;
use slung::mpc::{
    self, Controller, FigureEight, MpcController, MpcProblem, Plan, QpSolver, SolveInfo,
    SolveStatus,
};
use std::sync::{Arc, Mutex};

type Qp = (State, Vec<State>);

fn problem(cfg: &Config) -> MpcProblem {
    let mut p = mpc::config::mpc_problem(&cfg.model, &cfg.limits, &cfg.controller);
    p.time_limit_s = f64::INFINITY;
    p
}

/// A backend that records every QP it is given.
struct Recorder {
    inner: RiccatiQp,
    out: Arc<Mutex<Vec<Qp>>>,
}
impl QpSolver for Recorder {
    fn name(&self) -> &'static str {
        "recorder"
    }
    fn solve(&mut self, x0: &State, refs: &[State], plan: &mut Plan) -> SolveInfo {
        self.out.lock().unwrap().push((*x0, refs.to_vec()));
        self.inner.solve(x0, refs, plan)
    }
}

fn controller(cfg: &Config, backend: Box<dyn QpSolver>) -> MpcController {
    let lqr = mpc::Lqr::new(
        &cfg.model,
        &cfg.limits,
        &cfg.controller.q_x,
        &cfg.controller.q_u,
    )
    .unwrap();
    MpcController::new(
        problem(cfg),
        backend,
        lqr,
        cfg.limits,
        cfg.controller.fallback_plan_s,
    )
}

/// Every `every`-th QP of a closed-loop run of `duration` s on `fig`.
fn record(cfg: &Config, fig: &FigureEight, duration: f64, every: usize) -> Vec<Qp> {
    let out = Arc::new(Mutex::new(Vec::new()));
    let rec = Recorder {
        inner: RiccatiQp::new(&problem(cfg)),
        out: out.clone(),
    };
    let mut c = controller(cfg, Box::new(rec));
    slung::sim::run(cfg, &mut c, fig, duration);
    let all = out.lock().unwrap().clone();
    all.into_iter().step_by(every).collect()
}

/// What the comparison saw.
#[derive(Default, Debug)]
struct Seen {
    input_bound: usize,
    state_bound: usize,
    slack: usize,
}

/// Solve every QP with both backends and compare; returns how many had active bounds.
fn cross_validate(cfg: &Config, qps: &[Qp]) -> Seen {
    let p = problem(cfg);
    let mut cl = ClarabelQp::new(&p).unwrap();
    let mut rq = RiccatiQp::new(&p);
    let mut pc = Plan::new(&p);
    let mut pr = Plan::new(&p);
    let mut seen = Seen::default();
    for (i, (x0, refs)) in qps.iter().enumerate() {
        let ic = cl.solve(x0, refs, &mut pc);
        let ir = rq.solve(x0, refs, &mut pr);
        assert_eq!(ic.status, SolveStatus::Solved, "QP {i}: clarabel {ic:?}");
        assert_eq!(ir.status, SolveStatus::Solved, "QP {i}: riccati {ir:?}");
        assert!(ir.iterations <= p.max_iterations);
        let jc = p.objective(x0, refs, &pc.u);
        let jr = p.objective(x0, refs, &pr.u);
        assert_eq!(jr, pr.objective);
        let rel = (jc - jr).abs() / jc.abs().max(1e-300);
        assert!(
            rel <= 1e-5,
            "QP {i}: objective clarabel {jc} riccati {jr} (rel {rel:e})"
        );
        let du = (pc.u[0] - pr.u[0]).amax();
        assert!(
            du <= 1e-3,
            "QP {i}: ū_0 clarabel {} riccati {}",
            pc.u[0],
            pr.u[0]
        );
        // The predicted states are those of the plan's inputs.
        let mut x = *x0;
        for j in 0..p.n {
            x = p.a * x + p.b * (pr.u[p.u_index(j)] - p.u0);
            assert!((x - pr.x[j + 1]).amax() < 1e-6, "QP {i}: x̄_{}", j + 1);
        }
        for u in &pr.u {
            for k in 0..4 {
                assert!(u[k] >= p.u_min[k] - 1e-7 && u[k] <= p.u_max[k] + 1e-7);
            }
            if (0..4).any(|k| u[k] < p.u_min[k] + 1e-4 || u[k] > p.u_max[k] - 1e-4) {
                seen.input_bound += 1;
            }
        }
        for xs in &pr.x[1..] {
            for (k, &s) in mpc::problem::BOUNDED.iter().enumerate() {
                if xs[s] > p.x_max[k] - 1e-4 || xs[s] < p.x_min[k] + 1e-4 {
                    seen.state_bound += 1;
                }
            }
            if p.slack_cost(xs) > 0.0 {
                seen.slack += 1;
            }
        }
    }
    seen
}

/// A fast figure-eight (ω = 1.2 rad/s) on tightened limits: rates ≤ 0.5 rad/s, tilt ≤ 0.1 rad.
fn tight() -> (Config, FigureEight) {
    let mut cfg = Config::default();
    cfg.limits.rate_max = 0.5;
    cfg.limits.pitch_max = 0.1;
    cfg.limits.roll_max = 0.1;
    let fig = FigureEight {
        omega: 1.2,
        ..FigureEight::default()
    };
    (cfg, fig)
}

#[test]
fn agrees_with_clarabel_on_the_papers_figure_eight() {
    crate::common::yield_to_real_time();
    let cfg = Config::default();
    let fig = FigureEight::default();
    let qps = record(&cfg, &fig, 35.0, 50);
    assert!(qps.len() >= 50);
    cross_validate(&cfg, &qps);
}

#[test]
fn agrees_with_clarabel_with_active_bounds() {
    crate::common::yield_to_real_time();
    let (cfg, fig) = tight();
    let qps = record(&cfg, &fig, 12.0, 16);
    let seen = cross_validate(&cfg, &qps);
    assert!(seen.input_bound > 0, "no input bound was active: {seen:?}");
    assert!(seen.state_bound > 0, "no state bound was active: {seen:?}");
}

#[test]
fn agrees_with_clarabel_when_the_control_horizon_is_shorter() {
    crate::common::yield_to_real_time();
    let (mut cfg, fig) = tight();
    cfg.controller.control_horizon_s = 2.0;
    let p = problem(&cfg);
    assert_eq!((p.n, p.m), (50, 20));
    let qps = record(&cfg, &fig, 12.0, 16);
    let seen = cross_validate(&cfg, &qps);
    assert!(seen.input_bound > 0 && seen.state_bound > 0, "{seen:?}");
    // And M = 1: one input held over the whole horizon.
    let mut cfg1 = Config::default();
    cfg1.controller.control_horizon_s = 0.1;
    let qps = record(&cfg1, &FigureEight::default(), 8.0, 40);
    cross_validate(&cfg1, &qps);
}

#[test]
fn agrees_with_clarabel_from_states_outside_the_bounds() {
    crate::common::yield_to_real_time();
    let cfg = Config::default();
    let fig = FigureEight::default();
    let mut qps = record(&cfg, &fig, 10.0, 100);
    // Below the ground, tilted past π/6 and descending: the hard problem is infeasible.
    for (k, (x0, _)) in qps.iter_mut().enumerate() {
        let s = if k % 2 == 0 { 1.0 } else { -1.0 };
        x0[idx::Z] = 0.3;
        x0[idx::W] = 2.0;
        x0[idx::THETA] = 0.8 * s;
        x0[idx::PHI] = -0.7 * s;
    }
    let seen = cross_validate(&cfg, &qps);
    assert!(seen.slack > 0, "no slack was used: {seen:?}");
    // Above the ceiling (z < z_min) on tight limits, with M < N.
    let (mut cfg, fig) = tight();
    cfg.controller.control_horizon_s = 2.0;
    let mut qps = record(&cfg, &fig, 6.0, 60);
    for (x0, _) in qps.iter_mut() {
        x0[idx::Z] = -4.5;
        x0[idx::THETA] = 0.3;
    }
    let seen = cross_validate(&cfg, &qps);
    assert!(seen.slack > 0, "no slack was used: {seen:?}");
}

#[test]
fn closed_loop_tracking_matches_clarabel_within_half_a_millimetre() {
    crate::common::yield_to_real_time();
    let cfg = Config::default();
    let fig = FigureEight::default();
    let p = problem(&cfg);
    let mut a = controller(&cfg, Box::new(ClarabelQp::new(&p).unwrap()));
    let mut b = controller(&cfg, Box::new(RiccatiQp::new(&p)));
    let ra = slung::sim::run(&cfg, &mut a, &fig, 35.0);
    let rb = slung::sim::run(&cfg, &mut b, &fig, 35.0);
    let (ma, mb) = (&ra.metrics, &rb.metrics);
    assert_eq!(mb.solver, "riccati");
    assert!(
        (ma.mean_abs_x_err_vehicle_mm - mb.mean_abs_x_err_vehicle_mm).abs() <= 0.5,
        "{ma:?}\n{mb:?}"
    );
    assert!(
        (ma.mean_abs_x_err_load_mm - mb.mean_abs_x_err_load_mm).abs() <= 0.5,
        "{ma:?}\n{mb:?}"
    );
    assert!((ma.lag_vehicle_s - mb.lag_vehicle_s).abs() <= 0.01);
    assert!((ma.lag_load_s - mb.lag_load_s).abs() <= 0.01);
    assert_eq!(mb.constraint_violations, 0);
    assert!(rb.ticks.iter().all(|k| k.status == "solved" && !k.fallback));
    // The trajectories themselves agree tick by tick, to well under a millimetre.
    let worst = ra
        .ticks
        .iter()
        .zip(&rb.ticks)
        .map(|(x, y)| (x.x.fixed_rows::<3>(0) - y.x.fixed_rows::<3>(0)).amax())
        .fold(0.0, f64::max);
    assert!(worst < 1e-4, "largest position difference {worst} m");
}

#[test]
fn limits_give_max_iterations_and_max_time_and_the_controller_falls_back() {
    crate::common::yield_to_real_time();
    let cfg = Config::default();
    let fig = FigureEight::default();
    let qps = record(&cfg, &fig, 8.0, 200);
    let (x0, refs) = &qps[qps.len() - 1];
    let mut p = problem(&cfg);
    p.max_iterations = 2;
    let mut plan = Plan::new(&p);
    let info = RiccatiQp::new(&p).solve(x0, refs, &mut plan);
    assert_eq!(info.status, SolveStatus::MaxIterations);
    assert_eq!(info.iterations, 2);
    let mut p = problem(&cfg);
    p.time_limit_s = 0.0;
    let info = RiccatiQp::new(&p).solve(x0, refs, &mut plan);
    assert_eq!(info.status, SolveStatus::MaxTime);
    // Such a solve is never applied: the controller falls back to the LQR (no good plan yet).
    let lqr = mpc::Lqr::new(
        &cfg.model,
        &cfg.limits,
        &cfg.controller.q_x,
        &cfg.controller.q_u,
    )
    .unwrap();
    let mut c = MpcController::new(
        p.clone(),
        Box::new(RiccatiQp::new(&p)),
        lqr,
        cfg.limits,
        0.5,
    );
    let x = model::hover_state(Vector3::new(0.1, 0.0, -1.5));
    let cmd = c.compute(6.0, &x, &fig);
    assert_eq!(cmd.status, SolveStatus::MaxTime);
    assert_eq!(cmd.fallback, mpc::Fallback::Lqr);
    assert!(cmd.u.iter().all(|v| v.is_finite()));
}

#[test]
fn the_cli_accepts_solver_riccati() {
    let cfg = Config::default();
    let p = problem(&cfg);
    let s = slung::cli::build_solver(&p, "riccati").unwrap();
    assert_eq!(s.name(), "riccati");
    let err = slung::cli::build_solver(&p, "osqp")
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("riccati") && err.contains("clarabel"), "{err}");
}
