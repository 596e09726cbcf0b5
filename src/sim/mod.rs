//! `slung sim`: the closed loop in process, with no network (paper section 4). The
//! nonlinear plant of eq. (22) is integrated by RK4 at ≥ 400 Hz; the controller runs at
//! the update rate of Table 2 on the ideal state (or on the estimate, with simulated
//! mocap); the run starts at rest in hover at the reference's first point.

pub mod metrics;
pub mod output;
pub mod plots;

use crate::config::Config;
use crate::model::{self, idx, Input, State};
use crate::mpc::{Controller, Reference};
use metrics::{Metrics, RunInfo, Tick};
use std::time::Instant;

/// A finished run: its per-tick record and the figures.
pub struct RunResult {
    pub ticks: Vec<Tick>,
    pub metrics: Metrics,
}

/// Run the closed loop for `duration_s` [s] of simulated time.
pub fn run(
    cfg: &Config,
    controller: &mut dyn Controller,
    reference: &dyn Reference,
    duration_s: f64,
) -> RunResult {
    let wall = Instant::now();
    let p = &cfg.model;
    let tick = cfg.controller.tick_s();
    let substeps = (cfg.sim.plant_rate_hz * tick - 1e-9).ceil().max(1.0) as usize;
    let dt = tick / substeps as f64;
    let n_ticks = (duration_s / tick).round() as usize;
    // At rest in hover at the reference's first point, load hanging still.
    let mut x: State = model::hover_state(reference.position(0.0));
    x[idx::PSI] = reference.yaw(0.0);
    let mut ticks = Vec::with_capacity(n_ticks);
    for k in 0..n_ticks {
        let t = k as f64 * tick;
        let started = Instant::now();
        let cmd = controller.compute(t, &x, reference);
        let solve_ms = started.elapsed().as_secs_f64() * 1e3;
        let u: Input = cmd.u;
        ticks.push(Tick {
            t,
            x,
            x_ref: reference.state(t),
            z_load: model::load_position(p, &x).z,
            swing: model::swing_angle(p, &x),
            tension: model::tension(p, &x, &u),
            u,
            solve_ms,
            iterations: cmd.iterations,
            status: cmd.status.as_str(),
            fallback: cmd.fallback != crate::mpc::Fallback::None,
        });
        for _ in 0..substeps {
            x = model::rk4(p, &x, &u, dt);
        }
    }
    let wall_s = wall.elapsed().as_secs_f64();
    let metrics = metrics::compute(
        &ticks,
        &cfg.limits,
        &RunInfo {
            controller: controller.name(),
            solver: controller.solver_name(),
            trajectory: &reference.name(),
            tick_s: tick,
            wall_s,
        },
    );
    RunResult { ticks, metrics }
}
