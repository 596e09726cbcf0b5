//! Instruction-count comparison of the Clarabel formulations (load-independent, for use
//! under `valgrind --tool=callgrind`): `record FILE` stores 100 figure-eight ticks;
//! `solve FILE VARIANT` solves them with one formulation (0..=3, see ClarabelOptions).
use slung::config::Config;
use slung::model::State;
use slung::mpc::clarabel_qp::{ClarabelOptions, ClarabelQp};
use slung::mpc::{self, FigureEight, MpcController, Plan, QpSolver, Reference};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let cfg = Config::default();
    let mut p = mpc::config::mpc_problem(&cfg.model, &cfg.limits, &cfg.controller);
    p.time_limit_s = f64::INFINITY;
    let fig = FigureEight::default();
    match args[1].as_str() {
        "record" => {
            let lqr = mpc::Lqr::new(
                &cfg.model,
                &cfg.limits,
                &cfg.controller.q_x,
                &cfg.controller.q_u,
            )
            .unwrap();
            let qp = ClarabelQp::new(&p).unwrap();
            let mut c = MpcController::new(p.clone(), Box::new(qp), lqr, cfg.limits, 0.5);
            let run = slung::sim::run(&cfg, &mut c, &fig, 11.25);
            let rows: Vec<(f64, Vec<f64>)> = run.ticks[800..900]
                .iter()
                .map(|k| (k.t, k.x.as_slice().to_vec()))
                .collect();
            std::fs::write(&args[2], serde_json::to_string(&rows).unwrap()).unwrap();
        }
        _ => {
            let rows: Vec<(f64, Vec<f64>)> =
                serde_json::from_str(&std::fs::read_to_string(&args[2]).unwrap()).unwrap();
            let v: usize = args[3].parse().unwrap();
            let opts = ClarabelOptions {
                drop_model_zeros: v & 1 == 0,
                x0_variable: v & 2 != 0,
            };
            let mut qp = ClarabelQp::with_options(&p, opts).unwrap();
            let mut plan = Plan::new(&p);
            let mut refs = vec![State::zeros(); p.n + 1];
            let mut iters = 0;
            let t0 = std::time::Instant::now();
            for (t, x) in &rows {
                fig.sample_horizon(*t, p.dt, &mut refs);
                iters += qp
                    .solve(&State::from_column_slice(x), &refs, &mut plan)
                    .iterations;
            }
            println!(
                "variant {v} {opts:?}: size {:?}, iterations {iters}, {:.3} ms/solve",
                qp.size(),
                t0.elapsed().as_secs_f64() * 1e3 / rows.len() as f64
            );
        }
    }
}
