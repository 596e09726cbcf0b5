//! `slung sim --sensors mocap`: the closed loop on the estimate from simulated 200 Hz mocap
//! (σ = 1 mm). With 20 ms of mocap latency, the estimator's forward prediction brings the
//! MPC's tracking within 20 % of the ideal-feedback figure.
//!
//! The MPC is fly's and sim's default, the Riccati interior point (`solver = "riccati"`,
//! cross-validated against Clarabel in `fastqp`), and its solves run without a time limit,
//! so the figures do not depend on machine load.

use slung::cli::build_controller_untimed;
use slung::config::Config;
use slung::mpc::{self, Controller, ControllerKind, FigureEight};
use slung::sim::{self, Sensors};

/// fly's and sim's MPC (the Riccati backend) without a time limit, as `slung demo
/// --lockstep` builds it.
fn mpc(cfg: &Config) -> Box<dyn Controller> {
    build_controller_untimed(cfg, ControllerKind::Mpc, "riccati").unwrap()
}

fn run(cfg: &Config, sensors: Sensors) -> sim::RunResult {
    let mut c = mpc(cfg);
    sim::run_with(cfg, c.as_mut(), &FigureEight::default(), 20.0, sensors).unwrap()
}

#[test]
fn latency_compensation_keeps_mpc_tracking_within_20_percent() {
    crate::common::yield_to_real_time();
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

#[test]
fn z_integrator_absorbs_a_thrust_miscalibration_in_sim() {
    // The plant makes 10 % less thrust than commanded; hover at the figure-eight's point.
    let hover = slung::mpc::Hover::default();
    let mut errs = Vec::new();
    for on in [false, true] {
        let mut cfg = Config::default();
        cfg.sim.thrust_factor = 0.9;
        cfg.sim.z_integrator.enabled = on;
        let lqr = mpc::Lqr::new(
            &cfg.model,
            &cfg.limits,
            &cfg.controller.q_x,
            &cfg.controller.q_u,
        )
        .unwrap();
        let mut c = mpc::LqrController::new(lqr, cfg.limits);
        let r = sim::run_with(&cfg, &mut c, &hover, 20.0, Sensors::Ideal).unwrap();
        // Steady z error over the last 5 s.
        let tail = &r.ticks[r.ticks.len() - 400..];
        let e = tail
            .iter()
            .map(|k| (k.x[2] - k.x_ref[2]).abs())
            .fold(0.0, f64::max);
        errs.push(e);
    }
    println!(
        "steady hover z error, thrust -10 %: integrator off {:.3} m, on {:.4} m",
        errs[0], errs[1]
    );
    assert!(errs[1] < 0.02, "with the integrator: {} m", errs[1]);
    assert!(
        errs[0] > 5.0 * errs[1] && errs[0] > 0.05,
        "without: {} m",
        errs[0]
    );
}

/// A plant that acts on each command 100 ms late (`[sim] command_latency_s`): flown as if
/// it were immediate the loop goes unstable (the swing beyond Table 1's bounds), and with
/// `[estimator] command_delay` = 100 ms, where the state is predicted to when the command
/// takes effect and the controller plans from that time (state and reference at t + 0.1 s),
/// it tracks within 20 % of the plant without latency (measured: 10 %), with no added lag.
#[test]
fn a_command_latency_is_compensated_by_command_delay() {
    crate::common::yield_to_real_time();
    let mut cfg = Config::default();
    cfg.mocap.position_sigma = 1e-3;
    let base = run(&cfg, Sensors::Mocap).metrics;
    cfg.sim.command_latency_s = 0.1;
    let raw = run(&cfg, Sensors::Mocap).metrics;
    cfg.estimator.command_delay = 0.1;
    let comp = run(&cfg, Sensors::Mocap).metrics;
    println!(
        "figure-eight, load / vehicle mean |x - x*| [mm], lag [s]: no latency {:.2} / {:.2}, {:.3}; 100 ms latency uncompensated {:.2} / {:.2}, max swing {:.1} deg, {} violations; with command_delay {:.2} / {:.2}, {:.3}",
        base.mean_abs_x_err_load_mm,
        base.mean_abs_x_err_vehicle_mm,
        base.lag_load_s,
        raw.mean_abs_x_err_load_mm,
        raw.mean_abs_x_err_vehicle_mm,
        raw.max_swing_deg,
        raw.constraint_violations,
        comp.mean_abs_x_err_load_mm,
        comp.mean_abs_x_err_vehicle_mm,
        comp.lag_load_s,
    );
    assert!(raw.constraint_violations > 0, "{raw:?}");
    for (c, b) in [
        (comp.mean_abs_x_err_load_mm, base.mean_abs_x_err_load_mm),
        (
            comp.mean_abs_x_err_vehicle_mm,
            base.mean_abs_x_err_vehicle_mm,
        ),
    ] {
        assert!(c <= 1.2 * b, "{c} vs {b}");
    }
    assert_eq!(comp.constraint_violations, 0);
    assert!(
        comp.lag_load_s <= base.lag_load_s + 0.01,
        "{} vs {}",
        comp.lag_load_s,
        base.lag_load_s
    );
}

/// Issue 14's disturbances: a 2 m/s steady wind north (on the load's drag, eq. 12, and
/// on a vehicle drag of `vehicle_drag` [kg/s] that the model lacks: 0 is the paper's
/// plant) and a thrust gain 15 % low.
fn disturbed(mut cfg: Config, vehicle_drag: f64) -> Config {
    cfg.sim.thrust_factor = 0.85;
    cfg.sim.wind_ned = [2.0, 0.0, 0.0];
    cfg.sim.plant = Some(slung::model::Params {
        vehicle_drag,
        ..cfg.model
    });
    cfg
}

/// Offset-free MPC in `slung sim`: 30 s of hover under [`disturbed`] (with the vehicle's
/// drag, so the wind pushes both bodies), the offsets over the
/// last 10 s. With the disturbance observer the load is on its reference within 2 mm
/// (measured 0.2 mm) and the vehicle upwind of it by exactly the lean that the wind's drag
/// gives the load, l·sin(atan(d_L/g)) = 20.6 mm, its z within 2 mm; with
/// `target = "vehicle"` the roles swap. The paper's z integrator alone and no correction
/// are reported beside: both leave centimetres.
#[test]
fn offset_free_mpc_leaves_no_steady_state_error_under_wind_and_a_thrust_deficit() {
    crate::common::yield_to_real_time();
    let hover = slung::mpc::Hover::default();
    let run = |of: bool, zi: bool, target: slung::mpc::OffsetTarget| {
        let mut cfg = disturbed(Config::default(), 0.3);
        cfg.sim.offset_free.enabled = of;
        cfg.sim.offset_free.target = target;
        cfg.sim.z_integrator.enabled = zi;
        let mut c = mpc(&cfg);
        let r = sim::run_with(&cfg, c.as_mut(), &hover, 30.0, Sensors::Ideal).unwrap();
        assert_eq!(r.metrics.constraint_violations, 0);
        let s = slung::metrics::steady_state(&r.ticks, cfg.model.cable_length, 10.0).unwrap();
        let last = r.ticks.last().unwrap();
        let lean_x = last.x[0] - last.x[9];
        (s, lean_x, r.disturbance)
    };
    use slung::mpc::OffsetTarget::{Load, Vehicle};
    let (of, lean, d) = run(true, false, Load);
    let (of_v, _, _) = run(true, false, Vehicle);
    let (zi, _, _) = run(false, true, Load);
    let (none, _, _) = run(false, false, Load);
    for (name, s) in [
        ("observer (target load)", of),
        ("observer (target vehicle)", of_v),
        ("z integrator alone", zi),
        ("no correction", none),
    ] {
        println!(
            "{name}: last 10 s offset load {:.2} mm, vehicle {:.2} mm",
            s.load_m * 1e3,
            s.vehicle_m * 1e3
        );
    }
    let d = d.unwrap();
    println!("estimate {d:?}");
    let p = Config::default().model;
    // The wind's drag on the load, ½ C_D ρ A_L v² / m_L, is what d_L must find.
    let drag = 0.5 * p.load_drag_coefficient * p.air_density * p.load_area * 4.0 / p.m_l;
    assert!(
        (d.load[0] - drag).abs() < 1e-3 * drag,
        "d_L {:?} vs {drag}",
        d.load
    );
    let want_lean = p.cable_length * (drag / p.g).atan().sin();
    assert!(of.load_m < 0.002, "observer: load {} m", of.load_m);
    assert!(
        (lean + want_lean).abs() < 1e-3,
        "lean {lean} vs {want_lean}"
    );
    assert!(
        (of.vehicle_m - want_lean).abs() < 2e-3,
        "vehicle {}",
        of.vehicle_m
    );
    assert!(
        of_v.vehicle_m < 0.002,
        "target vehicle: vehicle {}",
        of_v.vehicle_m
    );
    assert!(zi.load_m > 0.02 && none.load_m > 0.1, "{zi:?} {none:?}");
}

/// The figure-eight under the same disturbances, with the observer: the load's mean
/// |x − x*| within 1.2 × the undisturbed figure (issue 14; measured 1.05 ×). Without it,
/// far beyond. A vehicle drag that the model lacks is not a constant disturbance (it
/// grows with the speed along the path, and the observer follows it 0.5 s late): with it
/// the observer still removes most of the error, and the figure is reported.
#[test]
fn offset_free_mpc_flies_the_figure_eight_under_wind_as_well_as_undisturbed() {
    crate::common::yield_to_real_time();
    let fig = FigureEight::default();
    let run = |cfg: &Config| {
        let mut c = mpc(cfg);
        let r = sim::run_with(cfg, c.as_mut(), &fig, 40.0, Sensors::Ideal).unwrap();
        assert_eq!(r.metrics.constraint_violations, 0);
        r.metrics
    };
    let base = run(&Config::default()).mean_abs_x_err_load_mm;
    let mut figures = Vec::new();
    for drag in [0.0, 0.3] {
        let mut cfg = disturbed(Config::default(), drag);
        let plain = run(&cfg);
        cfg.sim.offset_free.enabled = true;
        let of = run(&cfg);
        println!(
            "figure-eight load mean |x - x*|: undisturbed {base:.2} mm; wind, thrust -15 %, vehicle drag {drag} kg/s: {:.2} mm, with the observer {:.2} mm (lag {:.3} s)",
            plain.mean_abs_x_err_load_mm, of.mean_abs_x_err_load_mm, of.lag_load_s
        );
        figures.push((plain.mean_abs_x_err_load_mm, of.mean_abs_x_err_load_mm));
    }
    let (plain, of) = figures[0];
    assert!(of <= 1.2 * base, "{of} vs {base}");
    assert!(plain > 5.0 * base, "{plain} vs {base}");
    let (plain, of) = figures[1];
    assert!(
        of < 0.15 * plain,
        "with the vehicle's drag: {of} vs {plain}"
    );
}
