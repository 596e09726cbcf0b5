//! The MPC of section 3 flying the figure-eight on the estimate instead of the true state:
//! 200 Hz simulated mocap, σ = 1 mm, 20 ms transport latency. With latency compensation
//! the tracking must stay within 20 % of the ideal-feedback figure (issue 6); the figure
//! without compensation is printed alongside (`-- --nocapture`).
//!
//! Solves run without a time limit so that the result does not depend on the load of the
//! test machine.

use slung::config::Config;
use slung::estimator::{Estimator, EstimatorConfig, LoadSample, VehicleSample};
use slung::model::{self, idx, State};
use slung::mpc::clarabel_qp::ClarabelQp;
use slung::mpc::{self, Controller, FigureEight, MpcController, Reference};
use slung::sitl::mocap::{Mocap, MocapConfig};

fn controller(cfg: &Config) -> MpcController {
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

#[derive(Clone, Copy, PartialEq)]
enum Feedback {
    Ideal,
    Estimated { predict: bool },
}

/// Mean |x − x*| of the vehicle and of the load [m] over the run, as `sim::metrics`.
fn fly(feedback: Feedback, duration: f64) -> (f64, f64) {
    let cfg = Config::default();
    let p = cfg.model;
    let reference = FigureEight::default();
    let mut c = controller(&cfg);
    let tick = cfg.controller.tick_s();
    let substeps = (400.0 * tick - 1e-9).ceil() as usize;
    let dt = tick / substeps as f64;
    let mut mocap = Mocap::new(MocapConfig {
        latency: 0.02,
        ..MocapConfig::default()
    })
    .unwrap();
    let ecfg = EstimatorConfig {
        predict: matches!(feedback, Feedback::Estimated { predict: true }),
        ..EstimatorConfig::default()
    };
    let mut est = Estimator::new(ecfg, p).unwrap();
    let mut x: State = model::hover_state(reference.position(0.0));
    let n = (duration / tick).round() as usize;
    let (mut ev, mut el) = (0.0, 0.0);
    let mut u = model::hover_input(&p);
    let mut t = 0.0;
    for k in 0..n {
        let t_tick = k as f64 * tick;
        let x_ref = reference.state(t_tick);
        ev += (x[idx::X] - x_ref[idx::X]).abs();
        el += (x[idx::XL] - x_ref[idx::X]).abs();
        let x_fb = match feedback {
            Feedback::Ideal => Some(x),
            Feedback::Estimated { .. } => est.estimate(t_tick, est.apply_time(t_tick)).map(|e| e.x),
        };
        // Until the tracks exist (the first samples are 20 ms late), hold hover thrust.
        u = match x_fb {
            Some(xf) => c.compute(t_tick, &xf, &reference).u,
            None => u,
        };
        assert!(u.iter().all(|v| v.is_finite()));
        est.note_command(t_tick, &u);
        for _ in 0..substeps {
            x = model::rk4(&p, &x, &u, dt);
            t += dt;
            mocap.observe_state(t, &x, &p);
            while let Some(fr) = mocap.poll(t + 1e-9) {
                if let Some(v) = fr.vehicle {
                    est.push_vehicle(&VehicleSample {
                        t_stamp: fr.t_stamp,
                        t_arrival: t,
                        position: v.position,
                        quaternion: v.quaternion,
                    });
                }
                if let Some(l) = fr.load {
                    est.push_load(&LoadSample {
                        t_stamp: fr.t_stamp,
                        t_arrival: t,
                        position: l,
                    });
                }
            }
        }
    }
    (ev / n as f64, el / n as f64)
}

#[test]
fn mpc_on_the_estimate_tracks_within_20_percent_of_ideal_feedback() {
    let d = 20.0;
    let ideal = fly(Feedback::Ideal, d);
    let comp = fly(Feedback::Estimated { predict: true }, d);
    let raw = fly(Feedback::Estimated { predict: false }, d);
    let pr = |n: &str, (v, l): (f64, f64)| {
        println!(
            "{n:34}: mean |x − x*| vehicle {:.1} mm, load {:.1} mm",
            v * 1e3,
            l * 1e3
        )
    };
    pr("ideal state feedback", ideal);
    pr("mocap 20 ms, with compensation", comp);
    pr("mocap 20 ms, without compensation", raw);
    assert!(
        comp.0 <= 1.2 * ideal.0,
        "vehicle {comp:?} vs ideal {ideal:?}"
    );
    assert!(comp.1 <= 1.2 * ideal.1, "load {comp:?} vs ideal {ideal:?}");
    // And compensation is what gets it there.
    assert!(comp.1 < raw.1, "load {comp:?} vs uncompensated {raw:?}");
}
