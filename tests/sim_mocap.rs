//! `slung sim --sensors mocap`: the closed loop on the estimate from simulated 200 Hz mocap
//! (σ = 1 mm). With 20 ms of mocap latency, the estimator's forward prediction brings the
//! MPC's tracking within 20 % of the ideal-feedback figure.
//!
//! Solves run without a time limit, so the figures do not depend on machine load.

use slung::config::Config;
use slung::mpc::clarabel_qp::ClarabelQp;
use slung::mpc::{self, Controller, FigureEight, MpcController};
use slung::sim::{self, Sensors};

fn mpc(cfg: &Config) -> MpcController {
    let mut p = mpc::config::mpc_problem(&cfg.model, &cfg.limits, &cfg.controller);
    p.time_limit_s = f64::INFINITY;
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

fn run(cfg: &Config, sensors: Sensors) -> sim::RunResult {
    let mut c = mpc(cfg);
    let c: &mut dyn Controller = &mut c;
    sim::run_with(cfg, c, &FigureEight::default(), 20.0, sensors).unwrap()
}

#[test]
fn latency_compensation_keeps_mpc_tracking_within_20_percent() {
    let ideal = run(&Config::default(), Sensors::Ideal).metrics;
    let mut cfg = Config::default();
    cfg.mocap.latency = 0.020;
    cfg.mocap.position_sigma = 1e-3;
    cfg.mocap.rate_hz = 200.0;
    let comp = run(&cfg, Sensors::Mocap);
    let mut off = cfg.clone();
    off.estimator.predict = false;
    let raw = run(&off, Sensors::Mocap);
    let (i, c, r) = (
        ideal.mean_abs_x_err_load_mm,
        comp.metrics.mean_abs_x_err_load_mm,
        raw.metrics.mean_abs_x_err_load_mm,
    );
    let (iv, cv, rv) = (
        ideal.mean_abs_x_err_vehicle_mm,
        comp.metrics.mean_abs_x_err_vehicle_mm,
        raw.metrics.mean_abs_x_err_vehicle_mm,
    );
    println!(
        "load mean |x - x*|: ideal {i:.2} mm, mocap 20 ms with prediction {c:.2} mm, without {r:.2} mm"
    );
    println!(
        "vehicle mean |x - x*|: ideal {iv:.2} mm, with prediction {cv:.2} mm, without {rv:.2} mm"
    );
    println!("estimator (with prediction): {:?}", comp.sensors.unwrap());
    assert!(c <= 1.2 * i, "load: {c} mm vs ideal {i} mm");
    assert!(cv <= 1.2 * iv, "vehicle: {cv} mm vs ideal {iv} mm");
    assert_eq!(comp.metrics.constraint_violations, 0);
    let s = comp.sensors.unwrap();
    assert_eq!(s.ticks_stale, 0);
    assert!(s.ticks_without_estimate <= 4, "{s:?}");
}
