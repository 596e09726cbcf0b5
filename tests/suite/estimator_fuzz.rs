//! Regression tests for what the `estimator` fuzz target (fuzz/fuzz_targets/estimator.rs,
//! issue 8) found, replayed through the public API.
//!
//! Found 2026-12-12: `Estimator::estimate` never returned when the newest sample's time
//! was so large that its floating-point resolution was coarser than the prediction step
//! (|t| ≳ 2^44 s with the default 2.5 ms step): the model integration advanced an absolute
//! `t += h` that no longer changed `t`. The fuzzer's input had a load sample arriving at
//! t = 1e16 s next to a vehicle tracked near t = 0.
//!
//! Found 2026-12-25 (CI's fuzz smoke): a sample's age, now minus its time, overflowed to
//! −inf where both were finite but near the opposite ends of the f64 range (t_now ≈
//! −1.8e308 against a load sample at 1.8e308): a non-finite value in the estimate.
//!
//! Each case runs the estimator on a worker thread and fails if no answer comes within
//! `DEADLINE` (a hang cannot be caught otherwise); the work itself takes microseconds.

use nalgebra::Vector3;
use slung::estimator::{
    CableCheck, Differentiator, Estimate, Estimator, EstimatorConfig, Health, Intake, LoadSample,
    VehicleSample,
};
use slung::model::{idx, Params};
use std::sync::mpsc;
use std::time::Duration;

const DEADLINE: Duration = Duration::from_secs(20);
/// Hover position of the vehicle, NED [m]; the load hangs `cable_length` below it.
const HOVER: [f64; 3] = [0.0, 0.0, -2.0];

fn vehicle(t: f64) -> VehicleSample {
    VehicleSample {
        t_stamp: None,
        t_arrival: t,
        position: Vector3::from(HOVER),
        quaternion: [1.0, 0.0, 0.0, 0.0],
        velocity: None,
    }
}

fn load(t: f64, l: f64) -> LoadSample {
    LoadSample {
        t_stamp: None,
        t_arrival: t,
        position: Vector3::new(HOVER[0], HOVER[1], HOVER[2] + l),
    }
}

/// Run `f` on a thread; panic if it does not finish within `DEADLINE`.
fn within_deadline<T: Send + 'static>(what: &str, f: impl FnOnce() -> T + Send + 'static) -> T {
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(f());
    });
    match rx.recv_timeout(DEADLINE) {
        Ok(v) => v,
        Err(_) => panic!("{what}: no answer within {DEADLINE:?} (the estimator hangs)"),
    }
}

fn assert_finite(e: &Estimate) {
    let times = [e.t, e.t_meas, e.vehicle_age, e.load_age];
    let all =
        e.x.iter()
            .chain(e.x_meas.iter())
            .chain(e.omega.iter())
            .chain(e.load_position.iter())
            .chain(times.iter());
    for v in all {
        assert!(v.is_finite(), "non-finite value in {e:?}");
    }
}

/// The fuzzer's input, minimised by hand: a vehicle tracked near t = 0.3 s, then a load
/// whose two samples (0.2 s, then 1e16 s) initialise its track, then an estimate.
#[test]
fn estimate_returns_with_a_load_sample_at_1e16_s() {
    let cfg = EstimatorConfig {
        differentiator: Differentiator::SavitzkyGolay,
        cable_check: CableCheck::Taut,
        init_samples: 2,
        transport_delay: 0.0,
        max_prediction: 221.0 / 255.0 * 2.0,
        predict_step: 1e-4 + 5.0 / 255.0 * (0.05 - 1e-4),
        ..EstimatorConfig::default()
    };
    let p = Params::default();
    let mut est = Estimator::new(cfg, p).unwrap();
    assert_eq!(est.push_load(&load(0.2, p.cable_length)), Intake::Pending);
    assert_eq!(est.push_vehicle(&vehicle(0.25)), Intake::Pending);
    assert_eq!(est.push_vehicle(&vehicle(0.3)), Intake::Initialised);
    // Two samples 1e16 s apart are "consistent" for the initialisation (10 m/s · 1e16 s).
    assert_eq!(
        est.push_load(&load(1e16, p.cable_length)),
        Intake::Initialised
    );
    let e = within_deadline("estimate at t = 1e16 s", move || {
        est.estimate(1e16, est.apply_time(1e16))
    });
    if let Some(e) = e {
        assert_finite(&e);
        assert_eq!(e.t_meas, 1e16);
    }
}

/// Both bodies hovering at t ≈ 2^45 s (an ulp of 1/128 s, coarser than the 2.5 ms step):
/// the estimate comes back, predicted 0.1 s ahead as at any other time, and a vehicle
/// hovering on the hover thrust stays where it was.
#[test]
fn estimate_predicts_at_2_pow_45_s() {
    let cfg = EstimatorConfig::default();
    assert_eq!(cfg.predict_step, 0.0025);
    let p = Params::default();
    let mut est = Estimator::new(cfg.clone(), p).unwrap();
    let t0 = 2f64.powi(45);
    // One ulp (2^-7 s) apart, the finest step at this magnitude.
    let times: Vec<f64> = (0..5).map(|k| t0 + k as f64 * 0.0078125).collect();
    let want = [
        Intake::Pending,
        Intake::Pending,
        Intake::Initialised,
        Intake::Accepted,
        Intake::Accepted,
    ];
    for (&t, &w) in times.iter().zip(&want) {
        assert_eq!(
            est.push_vehicle(&vehicle(t)),
            w,
            "vehicle at t0 + {}",
            t - t0
        );
        assert_eq!(
            est.push_load(&load(t, p.cable_length)),
            w,
            "load at t0 + {}",
            t - t0
        );
    }
    let t_now = times[4];
    let t_apply = t_now + 0.1;
    assert!(t_apply > t_now, "0.1 s is resolved at 2^45 s");
    let e = within_deadline("estimate at t = 2^45 s", move || {
        est.estimate(t_now, t_apply)
    })
    .expect("both bodies are tracked");
    assert_finite(&e);
    assert_eq!(e.t_meas, t_now);
    assert_eq!(e.t, t_apply, "predicted to the apply time");
    assert_eq!(e.health, Health::Fresh);
    // Hovering on the hover thrust for 0.1 s: the vehicle moves < 1 mm.
    for (a, want) in [(idx::X, HOVER[0]), (idx::Y, HOVER[1]), (idx::Z, HOVER[2])] {
        assert!(
            (e.x[a] - want).abs() < 1e-3,
            "state {a}: {} after prediction, hover at {want}",
            e.x[a]
        );
    }
}

/// Both bodies tracked near 1e308 s, the estimate asked for at −1e308 s: the ages (−2e308,
/// beyond f64::MAX) are saturated, not −inf, and the estimate stays finite.
#[test]
fn sample_ages_do_not_overflow_at_the_ends_of_the_f64_range() {
    let p = Params::default();
    let mut est = Estimator::new(EstimatorConfig::default(), p).unwrap();
    let t0 = 1e308;
    // 1e293 apart: about five ulps at this magnitude.
    for k in 0..5 {
        let t = t0 * (1.0 + k as f64 * 1e-15);
        est.push_vehicle(&vehicle(t));
        est.push_load(&load(t, p.cable_length));
    }
    let (va, la) = est.sample_ages(-t0);
    assert_eq!((va, la), (-f64::MAX, -f64::MAX));
    let e = within_deadline("estimate at t = -1e308 s", move || est.estimate(-t0, -t0))
        .expect("both bodies are tracked");
    assert_finite(&e);
}

/// Found by the estimator fuzz target (CI's smoke, stop 34): a vehicle sample at x =
/// f64::MAX (finite) was taken, and the estimate's load position, a cable length from it,
/// was infinite. Positions beyond ±100 km are refused like non-finite ones, for both bodies,
/// and the estimate from the plausible samples stays finite. A sender's velocity near
/// f64::MAX (or any outside the gate) is not fused either.
#[test]
fn positions_and_velocities_near_the_f64_limit_are_refused() {
    use slung::estimator::{Intake, MAX_POSITION_M};
    let p = Params::default();
    let mut est = Estimator::new(EstimatorConfig::default(), p).unwrap();
    for k in 0..40 {
        let t = k as f64 * 0.005;
        est.push_vehicle(&vehicle(t));
        est.push_load(&load(t, p.cable_length));
    }
    let t = 0.2;
    let mut far = vehicle(t);
    far.position = Vector3::new(f64::MAX, 2.41e64, 195.89);
    assert_eq!(est.push_vehicle(&far), Intake::RejectedNonFinite);
    far.position = Vector3::new(0.0, 0.0, -1.1 * MAX_POSITION_M);
    assert_eq!(est.push_vehicle(&far), Intake::RejectedNonFinite);
    let mut far_load = load(t, p.cable_length);
    far_load.position.x = f64::MAX;
    assert_eq!(est.push_load(&far_load), Intake::RejectedNonFinite);
    let before = est.stats().vehicle.velocities;
    let mut fast = vehicle(t);
    fast.velocity = Some(Vector3::new(f64::MAX, 0.0, 0.0));
    assert!(est.push_vehicle(&fast).is_accepted());
    assert_eq!(est.stats().vehicle.velocities, before, "not fused");
    let e = est.estimate(t, t).expect("both bodies tracked");
    assert_finite(&e);
    assert!(
        e.x[0].abs() < 0.1,
        "the vehicle where its samples put it: {}",
        e.x[0]
    );
}

/// Found by the estimator fuzz target (CI's smoke on ca0abca): a vehicle sample stamped at
/// t = f64::MAX (finite, and no later than its arrival) initialised the vehicle's track
/// next to a load tracked near t = 1 s and falling at 1.5 m/s. The estimate, at the newer
/// sample's time, extrapolated the load over ~1.8e308 s to z = inf. A track's state is now
/// only given where its extrapolation is finite: here no estimate at all, the load's
/// newest sample being out of all reach.
#[test]
fn a_body_extrapolated_beyond_the_f64_range_gives_no_estimate_not_an_infinite_one() {
    let cfg = EstimatorConfig {
        differentiator: Differentiator::MovingAverage,
        cable_check: CableCheck::Off,
        init_samples: 2,
        predict: false,
        transport_delay: 0.0,
        command_delay: 0.0,
        ..EstimatorConfig::default()
    };
    let p = Params::default();
    let mut est = Estimator::new(cfg, p).unwrap();
    let l = p.cable_length;
    let falling = |t: f64, z: f64| {
        let mut s = load(t, l);
        s.position.z += z;
        s
    };
    assert_eq!(est.push_load(&falling(1.0, 0.0)), Intake::Pending);
    assert_eq!(est.push_load(&falling(1.033, 0.05)), Intake::Initialised);
    assert_eq!(est.push_vehicle(&vehicle(0.9)), Intake::Pending);
    let mut last = vehicle(f64::MAX);
    last.t_stamp = Some(f64::MAX);
    assert_eq!(est.push_vehicle(&last), Intake::Initialised);
    let e = within_deadline("estimate next to a sample at f64::MAX", move || {
        est.estimate(2.0, 2.0)
    });
    if let Some(e) = &e {
        assert_finite(e);
    }
    assert!(
        e.is_none(),
        "the load at t = f64::MAX is out of reach: {e:?}"
    );
}
