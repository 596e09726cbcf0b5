use slung::config::Config;
use slung::mpc::{self, clarabel_qp::ClarabelQp, FigureEight, MpcController};
fn main() {
    let cfg = Config::default();
    let mut problem = mpc::config::mpc_problem(&cfg.model, &cfg.limits, &cfg.controller);
    problem.time_limit_s = f64::INFINITY;
    let lqr = mpc::Lqr::new(
        &cfg.model,
        &cfg.limits,
        &cfg.controller.q_x,
        &cfg.controller.q_u,
    )
    .unwrap();
    let qp = ClarabelQp::new(&problem).unwrap();
    println!("size {:?}", qp.size());
    let mut c = MpcController::new(problem, Box::new(qp), lqr, cfg.limits, 0.5);
    let r = slung::sim::run(&cfg, &mut c, &FigureEight::default(), 35.0);
    println!("{}", serde_json::to_string(&r.metrics).unwrap());
}
