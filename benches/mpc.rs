//! One MPC solve, Clarabel against the Riccati interior point, on the same recorded QP
//! sequence: 200 consecutive ticks (2.5 s) of the paper's figure-eight (section 4), taken
//! once from a closed-loop run after the phase-rate ramp. Both backends run in the same
//! process and the same criterion run; afterwards the two are timed solve by solve,
//! interleaved (so machine load hits both alike), and the medians, p99 and the ratio are
//! printed. Time limits are off so every solve runs to convergence.
//!
//! Also one tick of the offset-free disturbance observer (`mpc::offset_free`: the
//! residual, the gain, the Newton target) on the same 200 recorded states, timed beside
//! the Riccati solve.
use criterion::{criterion_group, criterion_main, Criterion};
use slung::config::Config;
use slung::model::State;
use slung::mpc::clarabel_qp::ClarabelQp;
use slung::mpc::riccati::RiccatiQp;
use slung::mpc::{self, FigureEight, MpcController, MpcProblem, Plan, QpSolver, SolveStatus};
use std::hint::black_box;
use std::time::{Duration, Instant};

const FIRST_TICK: usize = 480; // t = 6 s: the ramp of the phase rate has ended.
const TICKS: usize = 200;

fn problem(cfg: &Config) -> MpcProblem {
    let mut p = mpc::config::mpc_problem(&cfg.model, &cfg.limits, &cfg.controller);
    p.time_limit_s = f64::INFINITY;
    p
}

/// (x₀, preview) of ticks FIRST_TICK…FIRST_TICK+TICKS of the closed-loop figure-eight.
fn record(cfg: &Config) -> Vec<(State, Vec<State>)> {
    let p = problem(cfg);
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
        cfg.controller.fallback_plan_s,
    );
    let fig = FigureEight::default();
    let tick = cfg.controller.tick_s();
    let run = slung::sim::run(
        &cfg.clone(),
        &mut c,
        &fig,
        (FIRST_TICK + TICKS) as f64 * tick,
    );
    let mut out = Vec::new();
    let mut refs = vec![State::zeros(); p.n + 1];
    for k in &run.ticks[FIRST_TICK..FIRST_TICK + TICKS] {
        mpc::Reference::sample_horizon(&fig, k.t, p.dt, &mut refs);
        out.push((k.x, refs.clone()));
    }
    out
}

fn percentile(v: &mut [f64], p: f64) -> f64 {
    slung::metrics::percentile(v, p)
}

fn bench(c: &mut Criterion) {
    let cfg = Config::default();
    let p = problem(&cfg);
    let qps = record(&cfg);
    let mut backends: Vec<Box<dyn QpSolver>> = vec![
        Box::new(ClarabelQp::new(&p).unwrap()),
        Box::new(RiccatiQp::new(&p)),
    ];
    let mut plan = Plan::new(&p);
    let mut group = c.benchmark_group("mpc solve (figure-eight, 200 recorded ticks)");
    group
        .sample_size(20)
        .measurement_time(Duration::from_secs(5))
        .warm_up_time(Duration::from_secs(1));
    for be in backends.iter_mut() {
        let name = be.name();
        let mut k = 0usize;
        group.bench_function(name, |b| {
            b.iter(|| {
                let (x0, refs) = &qps[k % TICKS];
                k += 1;
                black_box(be.solve(black_box(x0), black_box(refs), &mut plan))
            })
        });
    }
    // The disturbance observer's tick on the same states (the recorded ticks 12.5 ms apart).
    let mut of = mpc::OffsetFree::new(mpc::OffsetFreeConfig::default(), cfg.model, cfg.limits);
    let u0 = slung::model::hover_input(&cfg.model);
    let tick = cfg.controller.tick_s();
    let mut k = 0usize;
    group.bench_function("offset_free observe + target", |b| {
        b.iter(|| {
            let (x0, _) = &qps[k % TICKS];
            of.note_command(&u0);
            of.observe(k as f64 * tick, black_box(x0), true);
            k += 1;
            black_box(of.shift().du)
        })
    });
    group.finish();
    // Solve by solve, interleaved: 3 passes over the sequence.
    let mut times = [Vec::new(), Vec::new()];
    let mut iters = [Vec::new(), Vec::new()];
    for _ in 0..3 {
        for (x0, refs) in &qps {
            for (i, be) in backends.iter_mut().enumerate() {
                let t = Instant::now();
                let info = be.solve(x0, refs, &mut plan);
                times[i].push(t.elapsed().as_secs_f64() * 1e3);
                assert_eq!(info.status, SolveStatus::Solved, "{}", be.name());
                iters[i].push(info.iterations as f64);
            }
        }
    }
    let med: Vec<f64> = times.iter_mut().map(|t| percentile(t, 50.0)).collect();
    let p99: Vec<f64> = times.iter_mut().map(|t| percentile(t, 99.0)).collect();
    for (i, be) in backends.iter().enumerate() {
        let it_med = percentile(&mut iters[i], 50.0);
        let it_max = percentile(&mut iters[i], 100.0);
        println!(
            "{:>9}: median {:.4} ms, p99 {:.4} ms per solve; iterations median {it_med}, max {it_max}",
            be.name(),
            med[i],
            p99[i]
        );
    }
    let mut of = mpc::OffsetFree::new(mpc::OffsetFreeConfig::default(), cfg.model, cfg.limits);
    let mut t_of = Vec::new();
    for pass in 0..3 {
        for (k, (x0, _)) in qps.iter().enumerate() {
            let t = Instant::now();
            of.note_command(&u0);
            of.observe((pass * TICKS + k) as f64 * tick, x0, true);
            black_box(of.shift());
            t_of.push(t.elapsed().as_secs_f64() * 1e6);
        }
    }
    println!(
        "offset_free: median {:.2} us, p99 {:.2} us per tick ({} updates, {} targets refused); {:.1} % of the riccati solve's median",
        percentile(&mut t_of, 50.0),
        percentile(&mut t_of, 99.0),
        of.updates,
        of.target_failures,
        percentile(&mut t_of, 50.0) * 1e-3 / med[1] * 100.0
    );
    let rq = RiccatiQp::new(&p);
    let fl = rq.flops_per_iteration();
    let it_med = percentile(&mut iters[1], 50.0);
    println!(
        "ratio clarabel / riccati (median per solve, same run): {:.1}x; riccati {:.0} flop per iteration, {:.2} GFLOP/s at the median",
        med[0] / med[1],
        fl,
        fl * it_med / (med[1] * 1e-3) * 1e-9
    );
}

criterion_group!(benches, bench);
criterion_main!(benches);
