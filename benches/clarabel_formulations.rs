//! The formulation choices of the Clarabel QP, measured on the same recorded sequence of
//! figure-eight states in one run: x̄_0 as data vs as a variable, and A_d/B_d zeros dropped
//! vs kept. Run: `cargo bench --bench clarabel_formulations`.
use criterion::{criterion_group, criterion_main, Criterion};
use slung::config::Config;
use slung::model::State;
use slung::mpc::clarabel_qp::{ClarabelOptions, ClarabelQp};
use slung::mpc::{self, FigureEight, MpcController, Plan, QpSolver, Reference};
use std::time::Duration;

/// 100 consecutive ticks of a converged figure-eight run (t = 10…11.25 s) and their previews.
fn recorded(cfg: &Config) -> Vec<(State, Vec<State>)> {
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
    let mut c = MpcController::new(p.clone(), Box::new(qp), lqr, cfg.limits, 0.5);
    let fig = FigureEight::default();
    let run = slung::sim::run(cfg, &mut c, &fig, 11.25);
    run.ticks[800..900]
        .iter()
        .map(|k| {
            let mut refs = vec![State::zeros(); p.n + 1];
            fig.sample_horizon(k.t, p.dt, &mut refs);
            (k.x, refs)
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let cfg = Config::default();
    let seq = recorded(&cfg);
    let mut p = mpc::config::mpc_problem(&cfg.model, &cfg.limits, &cfg.controller);
    p.time_limit_s = f64::INFINITY;
    let mut g = c.benchmark_group("clarabel formulation, one solve");
    g.sample_size(20).measurement_time(Duration::from_secs(6));
    for (name, opts) in [
        (
            "x0 data, zeros dropped (default)",
            ClarabelOptions::default(),
        ),
        (
            "x0 data, zeros kept",
            ClarabelOptions {
                drop_model_zeros: false,
                x0_variable: false,
            },
        ),
        (
            "x0 variable, zeros dropped",
            ClarabelOptions {
                drop_model_zeros: true,
                x0_variable: true,
            },
        ),
        (
            "x0 variable, zeros kept",
            ClarabelOptions {
                drop_model_zeros: false,
                x0_variable: true,
            },
        ),
    ] {
        let mut qp = ClarabelQp::with_options(&p, opts).unwrap();
        let mut plan = Plan::new(&p);
        let mut i = 0;
        g.bench_function(name, |b| {
            b.iter(|| {
                let (x, refs) = &seq[i % seq.len()];
                i += 1;
                qp.solve(x, refs, &mut plan)
            })
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
