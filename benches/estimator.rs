//! Cost of one estimator update for both bodies: push a vehicle sample, push a load
//! sample, note a command and estimate with forward prediction to the apply time
//! (20 ms mocap latency + 10 ms uplink, i.e. 30 ms of RK4 through the command history).
//! Target (issue 6): ≤ 20 µs.
//!
//! The model-based observer (issue 15, target ≤ 50 µs per update): one vehicle sample at
//! 200 Hz with `load_source = "observer"` (predict the EKF 5 ms through the commands, then
//! fuse the pose), against the same push into the per-body tracks in the same run, and
//! that push with the sender's own velocity fused as well (`vehicle_velocity_sigma`), and
//! the observer with one accelerometer sample fused between two vehicle samples as well
//! (`accel_sigma`: its own predict to the IMU's time and a two-component update).
use criterion::{criterion_group, criterion_main, Criterion};
use nalgebra::Vector3;
use slung::estimator::{
    quaternion_from_euler, Estimator, EstimatorConfig, ImuSample, LoadSample, LoadSource,
    VehicleSample,
};
use slung::model::{Input, Params};
use std::hint::black_box;

/// A smooth figure-eight-like motion with a swinging load at mocap time `t`.
fn frame(t: f64) -> (VehicleSample, LoadSample, Input) {
    let s = 0.4 * t;
    let r = Vector3::new(2.0 * s.sin(), s.sin() * s.cos() * 2.0, -1.5);
    let (phi, theta) = (0.05 * (0.8 * t).sin(), -0.08 * (0.4 * t).cos());
    let sw = 3.45 * t;
    let d = Vector3::new(0.1 * sw.sin(), 0.08 * sw.cos(), 0.0);
    let dz = (1.0 - d.norm_squared()).sqrt();
    let r_l = r + d + Vector3::new(0.0, 0.0, dz);
    let ta = t + 0.02;
    (
        VehicleSample {
            t_stamp: Some(t),
            t_arrival: ta,
            position: r,
            quaternion: quaternion_from_euler(phi, theta, 0.0),
            velocity: None,
        },
        LoadSample {
            t_stamp: Some(t),
            t_arrival: ta,
            position: r_l,
        },
        Input::new(0.1 * (0.8 * t).cos(), 0.05 * (0.4 * t).sin(), 0.0, 11.1),
    )
}

/// An estimator with `cfg` after 2 s of samples and commands (tracks and the command
/// history full), and the next sample's index.
fn warmed_up(cfg: EstimatorConfig) -> (Estimator, u64) {
    let mut est = Estimator::new(cfg, Params::default()).unwrap();
    let mut k: u64 = 0;
    for _ in 0..400 {
        let t = k as f64 / 200.0;
        let (v, l, u) = frame(t);
        est.push_vehicle(&v);
        est.push_load(&l);
        est.note_command(t + 0.02, &u);
        k += 1;
    }
    (est, k)
}

fn bench(c: &mut Criterion) {
    let cfg = EstimatorConfig {
        command_delay: 0.01,
        ..EstimatorConfig::default()
    };
    let (mut est, mut k) = warmed_up(cfg);
    c.bench_function("estimator update (vehicle + load + predict 30 ms)", |b| {
        b.iter(|| {
            let t = k as f64 / 200.0;
            k += 1;
            let (v, l, u) = frame(t);
            let now = t + 0.02;
            black_box(est.push_vehicle(black_box(&v)));
            black_box(est.push_load(black_box(&l)));
            let e = est.estimate(now, est.apply_time(now));
            est.note_command(now, &u);
            black_box(e)
        })
    });
    c.bench_function("estimate only (predict 30 ms)", |b| {
        let t = k as f64 / 200.0 + 0.02;
        b.iter(|| black_box(est.estimate(black_box(t), black_box(t + 0.01))))
    });
}

/// One vehicle sample (and the command after it) at 200 Hz into an estimator with `cfg`;
/// with the sender's own NED velocity (an autopilot's, fused by the track) if `velocity`;
/// after an accelerometer sample 2.5 ms before it if `imu`.
fn vehicle_push(c: &mut Criterion, name: &str, cfg: EstimatorConfig, velocity: bool, imu: bool) {
    let (mut est, mut k) = warmed_up(cfg);
    c.bench_function(name, |b| {
        b.iter(|| {
            let t = k as f64 / 200.0;
            k += 1;
            if imu {
                let ti = t - 0.0025;
                est.push_imu(black_box(&ImuSample {
                    t_stamp: Some(ti),
                    t_arrival: ti + 0.005,
                    specific_force: Vector3::new(0.05 * (3.45 * ti).sin(), 0.04, -11.0),
                }));
            }
            let (mut v, _, u) = frame(t);
            if velocity {
                // d/dt of `frame`'s r.
                let s = 0.4 * t;
                v.velocity = Some(Vector3::new(0.8 * s.cos(), 0.8 * (2.0 * s).cos(), 0.0));
            }
            let i = est.push_vehicle(black_box(&v));
            est.note_command(t + 0.02, &u);
            black_box(i)
        })
    });
}

fn bench_observer(c: &mut Criterion) {
    vehicle_push(
        c,
        "vehicle sample, tracks (baseline)",
        EstimatorConfig::default(),
        false,
        false,
    );
    vehicle_push(
        c,
        "vehicle sample with the sender's velocity, tracks",
        EstimatorConfig::default(),
        true,
        false,
    );
    vehicle_push(
        c,
        "vehicle sample, observer (EKF predict 5 ms + fuse)",
        EstimatorConfig {
            load_source: LoadSource::Observer,
            ..EstimatorConfig::default()
        },
        false,
        false,
    );
    vehicle_push(
        c,
        "vehicle sample after an accelerometer sample, observer (2 x predict 2.5 ms + fuse both)",
        EstimatorConfig {
            load_source: LoadSource::Observer,
            accel_sigma: 0.1,
            ..EstimatorConfig::default()
        },
        false,
        true,
    );
}

criterion_group!(benches, bench, bench_observer);
criterion_main!(benches);
