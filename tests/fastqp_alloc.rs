//! The Riccati backend does not allocate on the hot path: a counting global allocator
//! sees zero allocations of the solving thread across solves (after the first), for M = N
//! and M < N, with bounds inactive and active.

use slung::config::Config;
use slung::model::{self, idx, State};
use slung::mpc::riccati::RiccatiQp;
use slung::mpc::{self, FigureEight, Plan, QpSolver, Reference, SolveStatus};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

// Allocations of the test's own thread: the harness's threads allocate as they please
// (a process-wide count saw 4 of theirs on a loaded CI machine, ci-main34).
struct Counting;

thread_local! {
    static COUNT: Cell<usize> = const { Cell::new(0) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        let _ = COUNT.try_with(|c| c.set(c.get() + 1));
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        let _ = COUNT.try_with(|c| c.set(c.get() + 1));
        unsafe { System.realloc(p, l, n) }
    }
}
#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocations() -> usize {
    COUNT.with(|c| c.get())
}

#[test]
fn solves_do_not_allocate() {
    for tc in [5.0, 2.0] {
        let mut cfg = Config::default();
        cfg.controller.control_horizon_s = tc;
        cfg.limits.pitch_max = 0.1;
        cfg.limits.rate_max = 0.5;
        let mut p = mpc::config::mpc_problem(&cfg.model, &cfg.limits, &cfg.controller);
        p.time_limit_s = 0.5;
        let fig = FigureEight::default();
        let mut refs = vec![State::zeros(); p.n + 1];
        let mut plan = Plan::new(&p);
        let mut solver = RiccatiQp::new(&p);
        let mut x = model::hover_state(nalgebra::Vector3::new(0.3, -0.2, -1.5));
        fig.sample_horizon(6.0, p.dt, &mut refs);
        solver.solve(&x, &refs, &mut plan);
        let before = allocations();
        for k in 0..20 {
            fig.sample_horizon(6.0 + k as f64 * 0.0125, p.dt, &mut refs);
            x[idx::THETA] = 0.05 * k as f64; // past pitch_max from k = 3 on
            let info = solver.solve(&x, &refs, &mut plan);
            assert_eq!(info.status, SolveStatus::Solved);
        }
        let after = allocations();
        assert_eq!(
            after - before,
            0,
            "T_c = {tc}: {} allocations",
            after - before
        );
    }
}
