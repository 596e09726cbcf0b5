//! One estimator update (push vehicle, push load, note a command, estimate with forward
//! prediction) allocates nothing: the tracks, the history and the command log are
//! fixed-size ring buffers. Counted with a global allocator that tallies the allocations
//! made by the test's own thread.

use nalgebra::Vector3;
use slung::estimator::{
    quaternion_from_euler, Estimator, EstimatorConfig, LoadSample, VehicleSample,
};
use slung::model::{Input, Params};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

struct Counting;

thread_local! {
    static COUNT: Cell<u64> = const { Cell::new(0) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let _ = COUNT.try_with(|c| c.set(c.get() + 1));
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocations() -> u64 {
    COUNT.with(|c| c.get())
}

#[test]
fn an_update_does_not_allocate() {
    let cfg = EstimatorConfig {
        command_delay: 0.01,
        ..EstimatorConfig::default()
    };
    let mut est = Estimator::new(cfg, Params::default()).unwrap();
    let step = |est: &mut Estimator, k: usize| {
        let t = k as f64 / 200.0;
        let r = Vector3::new((0.4 * t).sin(), 0.5 * (0.8 * t).sin(), -1.5);
        let d = Vector3::new(0.1 * (3.45 * t).sin(), 0.0, 0.0);
        let v = VehicleSample {
            t_stamp: Some(t),
            t_arrival: t + 0.02,
            position: r,
            quaternion: quaternion_from_euler(0.02 * t.sin(), 0.0, 0.0),
            velocity: None,
        };
        let l = LoadSample {
            t_stamp: Some(t),
            t_arrival: t + 0.02,
            position: r + d + Vector3::new(0.0, 0.0, (1.0 - d.norm_squared()).sqrt()),
        };
        est.push_vehicle(&v);
        est.push_load(&l);
        let now = t + 0.02;
        let e = est.estimate(now, est.apply_time(now));
        est.note_command(now, &Input::new(0.1, 0.0, 0.0, 11.1));
        e.is_some()
    };
    // Fill every ring first, then count.
    for k in 0..500 {
        step(&mut est, k);
    }
    let before = allocations();
    let mut ok = 0;
    for k in 500..1500 {
        ok += step(&mut est, k) as usize;
    }
    let n = allocations() - before;
    assert_eq!(ok, 1000);
    assert_eq!(n, 0, "{n} allocations in 1000 updates");
}
