//! The mocap estimator (issue 6) on the figure-eight of eq. (39), fed by the simulated
//! 200 Hz mocap with σ = 1 mm: velocity accuracy and delay of the default differentiator
//! against the paper's moving average, outlier gating, a 300 ms dropout, latency
//! compensation, NaN / out-of-order / duplicate samples, re-initialisation after the truth
//! jumps, and the cable-length check with a load resting on the ground.
//!
//! The truth is `model::rk4` at 400 Hz under a simple cascaded position/attitude
//! controller fed with the true state, so the estimator runs open loop alongside and every
//! configuration sees the same trajectory. Run with `-- --nocapture` to see the figures.

use nalgebra::Vector3;
use slung::estimator::{
    euler_from_quaternion, quaternion_from_euler, CableCheck, Differentiator, Estimate, Estimator,
    EstimatorConfig, Health, Intake, LoadSample, VehicleSample,
};
use slung::model::{self, idx, Input, Params, State};
use slung::sitl::mocap::{self, DropoutWindow, Mocap, MocapConfig, MocapFrame};

const DT: f64 = 1.0 / 400.0;
/// Controller period (100 Hz) in plant steps.
const CTRL_EVERY: usize = 4;
/// Metrics skip the start-up (track initialisation, the first ramp).
const T_SKIP: f64 = 2.0;

/// The figure-eight of eq. (39) with the ramped phase of the ERRATA: r*, ṙ*, r̈*.
fn figure_eight(t: f64) -> (Vector3<f64>, Vector3<f64>, Vector3<f64>) {
    let w = 0.4;
    let (s, sd, sdd) = if t < 4.0 {
        (w * t * t / 8.0, w * t / 4.0, w / 4.0)
    } else {
        (w * (t - 2.0), w, 0.0)
    };
    let r = Vector3::new(2.0 * s.sin(), 2.0 * s.sin() * s.cos(), -1.5);
    let v = Vector3::new(2.0 * s.cos() * sd, 2.0 * (2.0 * s).cos() * sd, 0.0);
    let a = Vector3::new(
        -2.0 * s.sin() * sd * sd + 2.0 * s.cos() * sdd,
        -4.0 * (2.0 * s).sin() * sd * sd + 2.0 * (2.0 * s).cos() * sdd,
        0.0,
    );
    (r, v, a)
}

/// A stabilising cascaded controller on the true state: PD on position to a thrust
/// vector for the total mass, then a proportional attitude loop to body rates.
fn controller(p: &Params, x: &State, t: f64) -> Input {
    let (r_ref, v_ref, a_ref) = figure_eight(t);
    let r = Vector3::new(x[0], x[1], x[2]);
    let v = model::dynamics::vehicle_velocity_ned(x);
    let a_des = a_ref + (r_ref - r) * 4.0 + (v_ref - v) * 3.0;
    let m = p.m_f + p.m_l;
    let f = (a_des - Vector3::new(0.0, 0.0, p.g)) * m; // −f_T R z_F
    let f_t = f.norm().clamp(0.0, 14.0);
    let zb = -f / f.norm(); // desired R z_F
    let phi_d = (-zb.y).asin().clamp(-0.4, 0.4);
    let theta_d = zb.x.atan2(zb.z).clamp(-0.4, 0.4);
    let (phi, theta, psi) = (x[idx::PHI], x[idx::THETA], x[idx::PSI]);
    let k = 8.0;
    let (ed_phi, ed_theta, ed_psi) = (k * (phi_d - phi), k * (theta_d - theta), k * (-psi));
    // Inverse of eq. (6): ω = J⁻¹ φ̇.
    let (sf, cf) = phi.sin_cos();
    let (st, ct) = theta.sin_cos();
    let pr = ed_phi - st * ed_psi;
    let qr = cf * ed_theta + sf * ct * ed_psi;
    let rr = -sf * ed_theta + cf * ct * ed_psi;
    let lim = std::f64::consts::PI;
    Input::new(
        pr.clamp(-lim, lim),
        qr.clamp(-lim, lim),
        rr.clamp(-lim, lim),
        f_t,
    )
}

/// One estimator output with the query times.
#[derive(Clone, Copy)]
struct Rec {
    t_now: f64,
    est: Estimate,
}

/// One delivered frame and what the estimator made of it.
#[derive(Clone, Copy)]
struct Delivery {
    frame: MocapFrame,
    vehicle: Option<Intake>,
    load: Option<Intake>,
}

struct Run {
    truth: Vec<State>,
    recs: Vec<Rec>,
    deliveries: Vec<Delivery>,
    est: Estimator,
}

impl Run {
    /// The true state at time `t` (linear interpolation of the 400 Hz log).
    fn truth_at(&self, t: f64) -> State {
        let k = ((t / DT).floor() as usize).min(self.truth.len() - 2);
        let a = (t - k as f64 * DT) / DT;
        self.truth[k] * (1.0 - a) + self.truth[k + 1] * a
    }
}

struct Scenario {
    mocap: MocapConfig,
    est: EstimatorConfig,
    duration: f64,
    /// Uplink delay of the commands in the truth plant [s].
    command_delay: f64,
}

impl Scenario {
    fn new(est: EstimatorConfig) -> Self {
        Scenario {
            mocap: MocapConfig::default(),
            est,
            duration: 20.0,
            command_delay: 0.0,
        }
    }
}

fn to_vehicle_sample(fr: &MocapFrame, t_arrival: f64) -> Option<VehicleSample> {
    fr.vehicle.map(|v| VehicleSample {
        t_stamp: fr.t_stamp,
        t_arrival,
        position: v.position,
        quaternion: v.quaternion,
        velocity: None,
    })
}

fn to_load_sample(fr: &MocapFrame, t_arrival: f64) -> Option<LoadSample> {
    fr.load.map(|p| LoadSample {
        t_stamp: fr.t_stamp,
        t_arrival,
        position: p,
    })
}

/// Fly the figure-eight; `hook` may alter each delivered frame before the estimator sees it.
fn run(sc: &Scenario, mut hook: impl FnMut(&mut MocapFrame)) -> Run {
    let p = Params::default();
    let mut est = Estimator::new(sc.est.clone(), p).expect("valid estimator config");
    let mut mc = Mocap::new(sc.mocap.clone()).expect("valid mocap config");
    let mut x = model::hover_state(Vector3::new(0.0, 0.0, -1.5));
    let n = (sc.duration / DT).round() as usize;
    let mut truth = Vec::with_capacity(n + 1);
    let mut recs = Vec::new();
    let mut deliveries = Vec::new();
    // Commands in flight to the plant: (time they take effect, u).
    let mut uplink: Vec<(f64, Input)> = Vec::new();
    let mut u_plant = model::hover_input(&p);
    for k in 0..=n {
        let t = k as f64 * DT;
        truth.push(x);
        mc.observe_state(t, &x, &p);
        while let Some(mut fr) = mc.poll(t + 1e-9) {
            hook(&mut fr);
            let vehicle = to_vehicle_sample(&fr, t).map(|s| est.push_vehicle(&s));
            let load = to_load_sample(&fr, t).map(|s| est.push_load(&s));
            deliveries.push(Delivery {
                frame: fr,
                vehicle,
                load,
            });
        }
        if k % CTRL_EVERY == 0 {
            if let Some(e) = est.estimate(t, est.apply_time(t)) {
                recs.push(Rec { t_now: t, est: e });
            }
            let u = controller(&p, &x, t);
            est.note_command(t, &u);
            uplink.push((t + sc.command_delay, u));
        }
        while let Some(&(te, u)) = uplink.first() {
            if te <= t + 1e-9 {
                u_plant = u;
                uplink.remove(0);
            } else {
                break;
            }
        }
        x = model::rk4(&p, &x, &u_plant, DT);
    }
    Run {
        truth,
        recs,
        deliveries,
        est,
    }
}

fn norm_of(e: &State, range: std::ops::Range<usize>) -> f64 {
    range.map(|i| e[i] * e[i]).sum::<f64>().sqrt()
}

fn rms(v: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = v.fold((0.0, 0usize), |(s, n), e| (s + e * e, n + 1));
    assert!(n > 0, "no samples for an RMS");
    (s / n as f64).sqrt()
}

/// Figures of the measurement-time state x_meas against the truth at t_meas.
#[derive(Debug, Clone, Copy)]
struct Figures {
    /// RMS of |(u,v,w) error| [m/s].
    vel_vehicle: f64,
    /// RMS of |(u_L,v_L) error| [m/s].
    vel_load: f64,
    /// RMS of |(x,y,z) error| [m].
    pos_vehicle: f64,
    /// RMS of |(x_L,y_L) error| [m].
    pos_load: f64,
    /// Velocity delay: the lag τ minimising the vehicle's velocity error [s].
    delay_vehicle: f64,
    /// The same for the load [s].
    delay_load: f64,
}

fn figures(run: &Run) -> Figures {
    let recs: Vec<&Rec> = run.recs.iter().filter(|r| r.t_now >= T_SKIP).collect();
    let err = |r: &Rec, lag: f64| r.est.x_meas - run.truth_at(r.est.t_meas - lag);
    let vel = |lag: f64, rg: std::ops::Range<usize>| {
        rms(recs.iter().map(|r| norm_of(&err(r, lag), rg.clone())))
    };
    let delay = |rg: std::ops::Range<usize>| {
        let mut best = (f64::INFINITY, 0.0);
        for i in -20..=120 {
            let lag = i as f64 * 0.0005;
            let e = vel(lag, rg.clone());
            if e < best.0 {
                best = (e, lag);
            }
        }
        best.1
    };
    Figures {
        vel_vehicle: vel(0.0, 3..6),
        vel_load: vel(0.0, 11..13),
        pos_vehicle: vel(0.0, 0..3),
        pos_load: vel(0.0, 9..11),
        delay_vehicle: delay(3..6),
        delay_load: delay(11..13),
    }
}

fn cfg_with(d: Differentiator) -> EstimatorConfig {
    EstimatorConfig {
        differentiator: d,
        ..EstimatorConfig::default()
    }
}

#[test]
fn figure_eight_truth_is_flown() {
    // The harness itself: the controller must track the figure-eight, or every figure
    // below is measured on a meaningless trajectory.
    let r = run(&Scenario::new(EstimatorConfig::default()), |_| {});
    let mut worst: f64 = 0.0;
    let mut vmax: f64 = 0.0;
    for (k, x) in r.truth.iter().enumerate() {
        let t = k as f64 * DT;
        let (rr, _, _) = figure_eight(t);
        worst = worst.max((Vector3::new(x[0], x[1], x[2]) - rr).norm());
        vmax = vmax.max(model::dynamics::vehicle_velocity_ned(x).norm());
    }
    println!("truth: worst tracking error {worst:.3} m, peak speed {vmax:.2} m/s");
    assert!(
        worst < 0.3,
        "harness controller lost the figure-eight: {worst} m"
    );
    assert!(vmax > 0.8, "the figure-eight must move: {vmax} m/s");
}

#[test]
fn velocity_accuracy_default_beats_moving_average() {
    let kf = figures(&run(
        &Scenario::new(cfg_with(Differentiator::Kalman)),
        |_| {},
    ));
    let ma = figures(&run(
        &Scenario::new(cfg_with(Differentiator::MovingAverage)),
        |_| {},
    ));
    let sg = figures(&run(
        &Scenario::new(cfg_with(Differentiator::SavitzkyGolay)),
        |_| {},
    ));
    for (name, f) in [
        ("kalman (default)", kf),
        ("moving average 10", ma),
        ("savitzky-golay 32", sg),
    ] {
        println!(
            "{name:18}: vel RMS vehicle {:.2} cm/s, load {:.2} cm/s; pos RMS vehicle {:.2} mm, load {:.2} mm; delay vehicle {:.1} ms, load {:.1} ms",
            f.vel_vehicle * 100.0,
            f.vel_load * 100.0,
            f.pos_vehicle * 1000.0,
            f.pos_load * 1000.0,
            f.delay_vehicle * 1000.0,
            f.delay_load * 1000.0
        );
    }
    assert_eq!(
        EstimatorConfig::default().differentiator,
        Differentiator::Kalman
    );
    assert!(
        kf.vel_vehicle <= 0.03,
        "vehicle velocity RMS {}",
        kf.vel_vehicle
    );
    assert!(kf.vel_load <= 0.05, "load velocity RMS {}", kf.vel_load);
    assert!(kf.vel_vehicle < ma.vel_vehicle, "{kf:?} vs {ma:?}");
    assert!(kf.vel_load < ma.vel_load, "{kf:?} vs {ma:?}");
    // The moving average lags by about (10 − 1)/2 samples = 22.5 ms; the filter must not.
    assert!(ma.delay_vehicle > 0.015, "{ma:?}");
    assert!(kf.delay_vehicle.abs() < 0.5 * ma.delay_vehicle, "{kf:?}");
}

#[test]
fn outliers_never_pass_the_gate() {
    let clean = figures(&run(&Scenario::new(EstimatorConfig::default()), |_| {}));
    let mut sc = Scenario::new(EstimatorConfig::default());
    sc.mocap.outlier_fraction = 0.01;
    sc.mocap.outlier_min = 0.3;
    sc.mocap.outlier_max = 1.0;
    let r = run(&sc, |_| {});
    let dirty = figures(&r);
    let (mut n_out, mut passed) = (0, 0);
    for d in &r.deliveries {
        if d.frame.vehicle_outlier {
            n_out += 1;
            passed += d.vehicle.is_some_and(|i| i.is_accepted()) as usize;
        }
        if d.frame.load_outlier {
            n_out += 1;
            passed += d.load.is_some_and(|i| i.is_accepted()) as usize;
        }
    }
    let s = r.est.stats();
    println!(
        "outliers injected {n_out}, passed {passed}; rejected gate/cable: vehicle {}/{}, load {}/{}",
        s.vehicle.rejected_gate, s.vehicle.rejected_cable, s.load.rejected_gate, s.load.rejected_cable
    );
    println!("clean {clean:?}\nwith outliers {dirty:?}");
    assert!(
        n_out > 50,
        "1 % of 2 × 4000 samples should be outliers: {n_out}"
    );
    assert_eq!(passed, 0, "outliers fused into the estimate");
    let rejected = s.vehicle.rejected_gate
        + s.vehicle.rejected_cable
        + s.load.rejected_gate
        + s.load.rejected_cable;
    assert_eq!(
        rejected as usize, n_out,
        "every rejection is an outlier and vice versa"
    );
    assert_eq!(s.vehicle.initialisations + s.load.initialisations, 2);
    assert!(dirty.vel_vehicle <= 2.0 * clean.vel_vehicle);
    assert!(dirty.vel_load <= 2.0 * clean.vel_load);
    assert!(dirty.pos_vehicle <= 2.0 * clean.pos_vehicle);
    assert!(dirty.pos_load <= 2.0 * clean.pos_load);
}

#[test]
fn dropout_of_300_ms_coasts_goes_stale_and_recovers() {
    let cfg = EstimatorConfig::default();
    let (t0, len) = (9.0, 0.3);
    let mut sc = Scenario::new(cfg.clone());
    sc.mocap.dropout_windows = vec![DropoutWindow {
        start: t0,
        duration: len,
        vehicle: true,
        load: true,
    }];
    let r = run(&sc, |_| {});
    let clean = figures(&r);
    let last_before = r
        .deliveries
        .iter()
        .map(|d| d.frame.t_true)
        .filter(|&t| t < t0)
        .fold(f64::NEG_INFINITY, f64::max);
    let (mut max_pos, mut max_vel): (f64, f64) = (0.0, 0.0);
    let mut saw = [false; 3];
    for rec in r.recs.iter().filter(|c| c.t_now > t0 && c.t_now < t0 + len) {
        let age = rec.t_now - last_before;
        let want = if age > cfg.stale_after {
            Health::Stale
        } else if age > cfg.coast_after {
            Health::Coasting
        } else {
            Health::Fresh
        };
        assert_eq!(rec.est.health, want, "at t = {} (age {age})", rec.t_now);
        assert!((rec.est.vehicle_age - age).abs() < 1e-9);
        saw[want as usize] = true;
        let e = rec.est.x - r.truth_at(rec.est.t);
        max_pos = max_pos.max(norm_of(&e, 0..3)).max(norm_of(&e, 9..11));
        max_vel = max_vel.max(norm_of(&e, 3..6)).max(norm_of(&e, 11..13));
    }
    assert!(
        saw[1] && saw[2],
        "the gap must show coasting and stale: {saw:?}"
    );
    println!("300 ms dropout: largest coasting error: position {max_pos:.4} m, velocity {max_vel:.3} m/s");
    // Coasting on the model with the commands sent keeps the state bounded.
    assert!(
        max_pos < 0.05,
        "position drifted {max_pos} m while coasting"
    );
    assert!(
        max_vel < 0.2,
        "velocity drifted {max_vel} m/s while coasting"
    );
    // Recovery: fresh within 50 ms of the first new sample, and as accurate as before.
    for rec in r
        .recs
        .iter()
        .filter(|c| c.t_now > t0 + len + 0.05 && c.t_now < t0 + len + 1.0)
    {
        assert_eq!(rec.est.health, Health::Fresh, "at t = {}", rec.t_now);
        let e = rec.est.x_meas - r.truth_at(rec.est.t_meas);
        assert!(norm_of(&e, 0..3) < 0.01 && norm_of(&e, 9..11) < 0.01);
        assert!(norm_of(&e, 3..6) < 0.1 && norm_of(&e, 11..13) < 0.15);
    }
    let after: Vec<_> = r
        .deliveries
        .iter()
        .filter(|d| d.frame.t_true >= t0 + len)
        .take(3)
        .collect();
    assert!(after
        .iter()
        .all(|d| d.vehicle.is_some_and(|i| i.is_accepted())
            && d.load.is_some_and(|i| i.is_accepted())));
    println!("after the gap: {clean:?}");
}

#[test]
fn latency_compensation_reduces_error_at_the_apply_time() {
    let mut cfg = EstimatorConfig {
        command_delay: 0.01,
        ..EstimatorConfig::default()
    };
    let mut sc = Scenario::new(cfg.clone());
    sc.mocap.latency = 0.02;
    sc.command_delay = 0.01;
    let with = run(&sc, |_| {});
    cfg.predict = false;
    sc.est = cfg;
    let without = run(&sc, |_| {});
    let errs = |r: &Run| {
        let recs: Vec<&Rec> = r.recs.iter().filter(|c| c.t_now >= T_SKIP).collect();
        // The state the controller uses, against the truth when the command acts.
        let e = |c: &Rec| c.est.x - r.truth_at(c.t_now + 0.01);
        [
            rms(recs.iter().map(|c| norm_of(&e(c), 0..3))),
            rms(recs.iter().map(|c| norm_of(&e(c), 3..6))),
            rms(recs.iter().map(|c| norm_of(&e(c), 9..11))),
            rms(recs.iter().map(|c| norm_of(&e(c), 11..13))),
        ]
    };
    let (a, b) = (errs(&with), errs(&without));
    println!(
        "20 ms mocap latency + 10 ms uplink, error at the apply time (RMS):\n  predicted:     pos vehicle {:.2} mm, vel vehicle {:.2} cm/s, pos load {:.2} mm, vel load {:.2} cm/s\n  not predicted: pos vehicle {:.2} mm, vel vehicle {:.2} cm/s, pos load {:.2} mm, vel load {:.2} cm/s",
        a[0] * 1e3, a[1] * 1e2, a[2] * 1e3, a[3] * 1e2, b[0] * 1e3, b[1] * 1e2, b[2] * 1e3, b[3] * 1e2
    );
    let d = with
        .est
        .stats()
        .measured_transport_delay
        .expect("stamped samples");
    assert!((d - 0.02).abs() < 0.003, "measured transport delay {d}");
    // Positions: the 30 ms of motion the naive state misses (~v·30 ms) is predicted away.
    for i in [0, 2] {
        assert!(
            a[i] < 0.2 * b[i],
            "prediction must cut position error {i}: {a:?} vs {b:?}"
        );
    }
    // Velocities change little in 30 ms; prediction must still reduce the error.
    for i in [1, 3] {
        assert!(
            a[i] < b[i],
            "prediction must reduce velocity error {i}: {a:?} vs {b:?}"
        );
    }
    // The predicted state is stamped with the apply time.
    assert!(with
        .recs
        .iter()
        .all(|c| (c.est.t - (c.t_now + 0.01)).abs() < 1e-9));
}

#[test]
fn non_finite_samples_never_reach_the_output() {
    let sc = Scenario::new(EstimatorConfig::default());
    let mut k = 0usize;
    let mut injected = [0u64; 2];
    let r = run(&sc, |fr| {
        k += 1;
        match k % 37 {
            5 => {
                if let Some(v) = fr.vehicle.as_mut() {
                    v.position.x = f64::NAN;
                    injected[0] += 1;
                }
            }
            11 => {
                if let Some(v) = fr.vehicle.as_mut() {
                    v.quaternion = [f64::INFINITY, 0.0, 0.0, 0.0];
                    injected[0] += 1;
                }
            }
            17 => {
                if let Some(v) = fr.vehicle.as_mut() {
                    v.quaternion = [0.0; 4];
                    injected[0] += 1;
                }
            }
            23 => {
                if let Some(p) = fr.load.as_mut() {
                    p.z = f64::NEG_INFINITY;
                    injected[1] += 1;
                }
            }
            29 => {
                fr.t_stamp = Some(f64::NAN);
                injected[0] += fr.vehicle.is_some() as u64;
                injected[1] += fr.load.is_some() as u64;
            }
            _ => {}
        }
    });
    let s = r.est.stats();
    assert_eq!(s.vehicle.rejected_nonfinite, injected[0]);
    assert_eq!(s.load.rejected_nonfinite, injected[1]);
    assert!(r.recs.iter().all(|c| c.est.x.iter().all(|v| v.is_finite())));
    let f = figures(&r);
    assert!(f.vel_vehicle <= 0.03 && f.vel_load <= 0.05, "{f:?}");
    // The command path too: a NaN command is refused.
    let mut est = r.est.clone();
    assert!(!est.note_command(100.0, &Input::new(f64::NAN, 0.0, 0.0, 11.0)));
    assert_eq!(est.stats().commands_rejected, 1);
}

#[test]
fn out_of_order_and_duplicate_samples_are_dropped() {
    let mut sc = Scenario::new(EstimatorConfig::default());
    sc.mocap.latency = 0.005;
    sc.mocap.latency_jitter = 0.012; // > the 5 ms period: deliveries reorder
    sc.mocap.duplicate_fraction = 0.05;
    let r = run(&sc, |_| {});
    let s = r.est.stats();
    println!(
        "out-of-order: {} / {}, duplicates: {} / {}",
        s.vehicle.out_of_order, s.load.out_of_order, s.vehicle.duplicates, s.load.duplicates
    );
    assert!(
        s.vehicle.out_of_order > 100 && s.load.out_of_order > 100,
        "{s:?}"
    );
    assert!(s.vehicle.duplicates > 50 && s.load.duplicates > 50, "{s:?}");
    for d in r.deliveries.iter().filter(|d| d.frame.duplicate) {
        for i in [d.vehicle, d.load].into_iter().flatten() {
            assert!(
                matches!(i, Intake::Duplicate | Intake::OutOfOrder),
                "a duplicate was {i:?}"
            );
        }
    }
    // Accepted samples are in stamp order.
    let mut last = f64::NEG_INFINITY;
    for d in r
        .deliveries
        .iter()
        .filter(|d| d.vehicle.is_some_and(|i| i.is_accepted()))
    {
        assert!(d.frame.t_true > last);
        last = d.frame.t_true;
    }
    let f = figures(&r);
    println!("with reordering and duplicates: {f:?}");
    assert!(f.vel_vehicle <= 0.03 && f.vel_load <= 0.05, "{f:?}");
}

#[test]
fn track_reinitialises_when_the_truth_jumps() {
    // The mocap origin shifts by 0.5 m at t = 10 s (re-calibration): every later sample
    // fails the gate until the track is declared lost and restarted.
    let cfg = EstimatorConfig::default();
    let sc = Scenario::new(cfg.clone());
    let shift = Vector3::new(0.5, 0.0, 0.0);
    let tj = 10.0;
    let r = run(&sc, |fr| {
        if fr.t_true >= tj {
            if let Some(v) = fr.vehicle.as_mut() {
                v.position += shift;
            }
            if let Some(p) = fr.load.as_mut() {
                *p += shift;
            }
        }
    });
    let s = r.est.stats();
    assert_eq!(s.vehicle.initialisations, 2, "{s:?}");
    assert_eq!(s.load.initialisations, 2, "{s:?}");
    let n = cfg.reinit_after_rejections as u64;
    assert_eq!(s.vehicle.rejected_gate, n - 1);
    let first_ok = r
        .deliveries
        .iter()
        .find(|d| d.frame.t_true >= tj && d.vehicle == Some(Intake::Initialised))
        .map(|d| d.frame.t_true)
        .expect("re-initialised");
    println!(
        "re-initialised {:.0} ms after the jump",
        (first_ok - tj) * 1e3
    );
    assert!(first_ok - tj < (n as f64 + 1.0) / 200.0 + 1e-9);
    for c in r.recs.iter().filter(|c| c.t_now > tj + 0.2) {
        let mut want = r.truth_at(c.est.t_meas);
        want[idx::X] += shift.x;
        want[idx::XL] += shift.x;
        let e = c.est.x_meas - want;
        assert!(
            norm_of(&e, 0..3) < 0.01 && norm_of(&e, 9..11) < 0.01,
            "at {}",
            c.t_now
        );
        assert!(norm_of(&e, 3..6) < 0.1, "at {}", c.t_now);
    }
}

/// At 10 Hz (a payload reporting its own position, as ArduPilot's slung-payload simulation
/// does) the count of `reinit_after_rejections` rejected samples would take a second,
/// past the stale-mocap failsafe's 0.5 s: seen on ArduCopter SITL, where a load's track
/// that rejected a few samples at lift-off starved into the failsafe. The track is declared
/// lost after `reinit_after_rejected_s` of rejections instead, and is back within 0.3 s.
#[test]
fn a_10_hz_track_reinitialises_before_the_stale_failsafe() {
    let cfg = EstimatorConfig::default();
    let mut sc = Scenario::new(cfg.clone());
    sc.mocap.rate_hz = 10.0;
    let shift = Vector3::new(0.1, 0.0, 0.0);
    let tj = 10.0;
    let r = run(&sc, |fr| {
        if fr.t_true >= tj - 1e-9 {
            if let Some(p) = fr.load.as_mut() {
                *p += shift;
            }
        }
    });
    let accepted: Vec<f64> = r
        .deliveries
        .iter()
        .filter(|d| d.load.is_some_and(|i| i.is_accepted()))
        .map(|d| d.frame.t_true)
        .collect();
    let worst_gap = accepted
        .windows(2)
        .filter(|w| w[0] > 1.0)
        .map(|w| w[1] - w[0])
        .fold(0.0, f64::max);
    let back = accepted.iter().find(|&&t| t >= tj).copied().unwrap();
    println!(
        "10 Hz: load track back {:.0} ms after the jump; longest gap between accepted samples {:.0} ms",
        (back - tj) * 1e3,
        worst_gap * 1e3
    );
    assert!(back - tj <= 0.2 + 1e-6, "{back}");
    assert!(worst_gap <= 0.3 + 1e-6, "{worst_gap}");
    assert!(worst_gap < fly_mocap_max_age(), "{worst_gap}");
    assert_eq!(r.est.stats().load.initialisations, 2);
}

/// `[fly] mocap_max_age_s`: a body without an accepted sample for this long is stale.
fn fly_mocap_max_age() -> f64 {
    slung::fly::FlyConfig::default().mocap_max_age_s
}

/// A synthetic take-off: the vehicle climbs at 0.5 m/s from 0.5 m height while the load
/// rests on the ground until the cable is taut, then hangs below.
fn takeoff_samples(k: usize) -> (VehicleSample, LoadSample) {
    let t = k as f64 / 200.0;
    let zv = -0.5 - 0.5 * t.min(3.0);
    let zl = (zv + 1.0).min(0.0);
    let q = quaternion_from_euler(0.0, 0.0, 0.0);
    (
        VehicleSample {
            t_stamp: Some(t),
            t_arrival: t,
            position: Vector3::new(0.0, 0.0, zv),
            quaternion: q,
            velocity: None,
        },
        LoadSample {
            t_stamp: Some(t),
            t_arrival: t,
            position: Vector3::new(0.0, 0.0, zl),
        },
    )
}

#[test]
fn cable_check_accepts_a_resting_load_and_rejects_an_impossible_one() {
    let p = Params::default();
    // Auto: the load on the ground (|r − r_L| < l) is fine; it becomes taut on lift-off.
    let mut est = Estimator::new(EstimatorConfig::default(), p).unwrap();
    let mut taut_at = None;
    for k in 0..800 {
        let (v, l) = takeoff_samples(k);
        assert!(est.push_vehicle(&v).is_accepted() || k < 2);
        let i = est.push_load(&l);
        assert!(i.is_accepted() || i == Intake::Pending, "k {k}: {i:?}");
        let e = est.estimate(v.t_arrival, v.t_arrival);
        if taut_at.is_none() && e.is_some_and(|e| e.cable_taut) {
            taut_at = Some(k);
        }
    }
    let taut_at = taut_at.expect("the cable becomes taut");
    // Taut within the tolerance of 0.1 m: from 0.9 m separation, i.e. t = 0.8 s.
    assert!((155..=165).contains(&taut_at), "taut at sample {taut_at}");
    assert_eq!(est.stats().load.rejected_cable, 0);
    // Taut mode rejects the resting load outright.
    let cfg = EstimatorConfig {
        cable_check: CableCheck::Taut,
        ..EstimatorConfig::default()
    };
    let mut est = Estimator::new(cfg, p).unwrap();
    for k in 0..20 {
        let (v, l) = takeoff_samples(k);
        est.push_vehicle(&v);
        let i = est.push_load(&l);
        // The first load samples arrive before the vehicle track exists: nothing to check.
        if k >= 3 {
            assert_eq!(i, Intake::RejectedCable, "k {k}");
        }
    }
    // With a wide-open Mahalanobis gate, the cable check alone catches a load sample
    // that would stretch the cable, and (once taut) one too close to the vehicle.
    for (check, dz, want) in [
        (CableCheck::Auto, 0.15, Intake::RejectedCable),
        (CableCheck::Auto, -0.15, Intake::RejectedCable),
        (CableCheck::Taut, 0.15, Intake::RejectedCable),
        (CableCheck::Off, 0.15, Intake::Accepted),
    ] {
        let cfg = EstimatorConfig {
            cable_check: check,
            gate_chi2: 1e12,
            ..EstimatorConfig::default()
        };
        let mut est = Estimator::new(cfg, p).unwrap();
        for k in 0..200 {
            let t = k as f64 / 200.0;
            let v = VehicleSample {
                t_stamp: Some(t),
                t_arrival: t,
                position: Vector3::new(0.0, 0.0, -1.5),
                quaternion: [1.0, 0.0, 0.0, 0.0],
                velocity: None,
            };
            est.push_vehicle(&v);
            let dzk = if k == 199 { dz } else { 0.0 };
            let l = LoadSample {
                t_stamp: Some(t),
                t_arrival: t,
                position: Vector3::new(0.0, 0.0, -0.5 + dzk),
            };
            let i = est.push_load(&l);
            if k == 199 {
                assert_eq!(i, want, "{check:?} with dz {dz}");
            }
        }
    }
}

/// `vehicle_source = "autopilot"` with the load from mocap: the vehicle's estimate is the
/// autopilot's (here 0.5 m off the mocap's, as an EKF that has not converged), the load's
/// sample is the mocap's. With the vehicle's own mocap pose noted, a load sample of the
/// same mocap frame is placed by its offset from that pose: the cable check passes and the
/// load hangs straight below the autopilot's vehicle, as it does in the mocap. Without the
/// note, or with the vehicle's pose from another frame (5 ms apart), the difference of the
/// two sources is 1.118 m for a 1 m cable, and the cable check rejects the load (what
/// fly's counters showed on PX4's EKF2: 858–1016 cable rejections in a flight).
#[test]
fn on_the_autopilots_vehicle_the_load_is_placed_by_its_offset_from_the_vehicles_mocap() {
    let p = Params::default();
    assert_eq!(p.cable_length, 1.0);
    let run = |note: Option<f64>| {
        let mut est = Estimator::new(EstimatorConfig::default(), p).unwrap();
        let mut last = None;
        for k in 0..200 {
            let t = k as f64 / 100.0;
            let vehicle = |x: f64, t: f64| VehicleSample {
                t_stamp: Some(t),
                t_arrival: t + 0.01,
                position: Vector3::new(x, 0.0, -1.5),
                quaternion: [1.0, 0.0, 0.0, 0.0],
                velocity: None,
            };
            // The autopilot's pose at about 33 Hz, 0.5 m north of the mocap's.
            if k % 3 == 0 {
                est.push_vehicle(&vehicle(0.5, t));
            }
            if let Some(shift) = note {
                est.note_vehicle_mocap(&vehicle(0.0, t + shift));
            }
            let load = LoadSample {
                t_stamp: Some(t),
                t_arrival: t + 0.01,
                position: Vector3::new(0.0, 0.0, -0.5),
            };
            est.push_load(&load);
            last = est.estimate(t + 0.01, t + 0.01);
        }
        assert_eq!(est.stats().vehicle.rejected_gate, 0);
        (est.stats().load, last)
    };
    let (stats, e) = run(Some(0.0));
    assert_eq!(stats.rejected_cable, 0, "{stats:?}");
    let x = e.expect("an estimate").x;
    let (dx, dy) = (x[idx::XL] - x[idx::X], x[idx::YL] - x[idx::Y]);
    assert!(
        dx.abs() < 0.005 && dy.abs() < 0.005,
        "load offset {dx} {dy}"
    );
    assert!((x[idx::X] - 0.5).abs() < 0.005, "vehicle x {}", x[idx::X]);
    for note in [None, Some(0.005)] {
        let (stats, _) = run(note);
        // Most of the 200 (175 here; the track re-initialises from the others).
        assert!(stats.rejected_cable >= 150, "{note:?}: {stats:?}");
    }
}

#[test]
fn unstamped_samples_are_dated_by_arrival_minus_the_configured_delay() {
    let cfg = EstimatorConfig {
        transport_delay: 0.02,
        ..EstimatorConfig::default()
    };
    let mut sc = Scenario::new(cfg);
    sc.mocap.latency = 0.02;
    sc.mocap.stamped = false;
    let r = run(&sc, |_| {});
    assert!(r.est.stats().measured_transport_delay.is_none());
    let f = figures(&r);
    // Dated right, the figures equal the stamped ones: no time offset, no delay.
    assert!(f.vel_vehicle <= 0.03 && f.vel_load <= 0.05, "{f:?}");
    assert!(f.delay_vehicle.abs() < 0.004, "{f:?}");
    for c in r.recs.iter().filter(|c| c.t_now > T_SKIP) {
        assert!((c.t_now - c.est.t_meas - 0.02).abs() < 0.0026 + 1e-9);
    }
}

#[test]
fn euler_angles_follow_eq_1() {
    let mut k = 0.0;
    for phi in [-0.5, 0.0, 0.3] {
        for theta in [-0.4, 0.1, 0.5] {
            for psi in [-3.0, -1.0, 0.0, 2.5] {
                k += 1.0;
                let q = quaternion_from_euler(phi, theta, psi);
                // The estimator's and the mocap's conventions agree.
                let qm = mocap::quaternion_from_euler(phi, theta, psi);
                assert!(q.iter().zip(qm).all(|(a, b)| (a - b).abs() < 1e-15));
                let e = euler_from_quaternion(&q).unwrap();
                assert!((e[0] - phi).abs() < 1e-12 && (e[1] - theta).abs() < 1e-12);
                assert!((e[2] - psi).abs() < 1e-12);
                // −q and a scaled q are the same attitude.
                let e2 = euler_from_quaternion(&q.map(|c| -2.0 * c)).unwrap();
                assert!((0..3).all(|i| (e2[i] - e[i]).abs() < 1e-12));
                // q rotates body vectors into NED exactly as R of eq. (1).
                let rm = model::dynamics::rotation_matrix(phi, theta, psi);
                let uq = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                    q[0], q[1], q[2], q[3],
                ));
                let b = Vector3::new(0.3, -1.0, 2.0 + k);
                assert!((rm * b - uq * b).norm() < 1e-12);
            }
        }
    }
    assert!(euler_from_quaternion(&[0.0; 4]).is_none());
    assert!(euler_from_quaternion(&[f64::NAN, 0.0, 0.0, 1.0]).is_none());
}

#[test]
fn config_is_validated_and_strict() {
    assert!(EstimatorConfig::default().validate("estimator").is_ok());
    let bad = EstimatorConfig {
        position_sigma: -1.0,
        ..EstimatorConfig::default()
    };
    let e = bad.validate("estimator").unwrap_err();
    assert_eq!(e.field, "estimator.position_sigma");
    assert!(Estimator::new(bad, Params::default()).is_err());
    let bad = EstimatorConfig {
        stale_after: 0.01,
        ..EstimatorConfig::default()
    };
    assert_eq!(
        bad.validate("estimator").unwrap_err().field,
        "estimator.stale_after"
    );
    let parsed: EstimatorConfig =
        toml::from_str("differentiator = \"moving_average\"\nstale_after = 0.3\n").unwrap();
    assert_eq!(parsed.differentiator, Differentiator::MovingAverage);
    assert_eq!(parsed.stale_after, 0.3);
    assert_eq!(
        parsed.position_sigma,
        EstimatorConfig::default().position_sigma
    );
    let err = toml::from_str::<EstimatorConfig>("stale_aftr = 0.3\n").unwrap_err();
    assert!(err.to_string().contains("stale_aftr"), "{err}");
    // Round trip.
    let s = toml::to_string(&EstimatorConfig::default()).unwrap();
    assert_eq!(
        toml::from_str::<EstimatorConfig>(&s).unwrap(),
        EstimatorConfig::default()
    );
}

#[test]
fn no_estimate_before_both_bodies_are_tracked() {
    let mut est = Estimator::new(EstimatorConfig::default(), Params::default()).unwrap();
    assert!(est.estimate(0.0, 0.0).is_none());
    for k in 0..5 {
        let (v, _) = takeoff_samples(k);
        est.push_vehicle(&v);
    }
    assert!(est.estimate(0.03, 0.03).is_none(), "no load yet");
    for k in 5..8 {
        let (v, l) = takeoff_samples(k);
        est.push_vehicle(&v);
        est.push_load(&l);
    }
    let e = est.estimate(0.04, 0.04).expect("both tracked");
    assert_eq!(e.health, Health::Fresh);
    assert!(est.estimate(f64::NAN, 0.04).is_none());
}

#[test]
fn load_only_dropout_coasts_the_load_on_the_model() {
    // The vehicle keeps being seen; the load vanishes for 300 ms (e.g. hidden by the
    // vehicle). The load's state is carried by the model, driven by the measured vehicle.
    let cfg = EstimatorConfig::default();
    let (t0, len) = (11.0, 0.3);
    let mut sc = Scenario::new(cfg.clone());
    sc.mocap.dropout_windows = vec![DropoutWindow {
        start: t0,
        duration: len,
        vehicle: false,
        load: true,
    }];
    let r = run(&sc, |_| {});
    let mut max_pos: f64 = 0.0;
    let mut max_vel: f64 = 0.0;
    let mut max_veh: f64 = 0.0;
    for c in r.recs.iter().filter(|c| c.t_now > t0 && c.t_now < t0 + len) {
        let e = c.est.x - r.truth_at(c.est.t);
        max_pos = max_pos.max(norm_of(&e, 9..11));
        max_vel = max_vel.max(norm_of(&e, 11..13));
        max_veh = max_veh.max(norm_of(&e, 0..3));
        assert!(c.est.vehicle_age < cfg.coast_after);
        let want = if c.est.load_age > cfg.stale_after {
            Health::Stale
        } else if c.est.load_age > cfg.coast_after {
            Health::Coasting
        } else {
            Health::Fresh
        };
        assert_eq!(c.est.health, want, "at {}", c.t_now);
    }
    println!("load-only dropout: load error ≤ {max_pos:.4} m, {max_vel:.3} m/s; vehicle ≤ {max_veh:.4} m");
    assert!(max_pos < 0.03 && max_vel < 0.15, "{max_pos} {max_vel}");
    // The vehicle, still measured, is as good as ever.
    assert!(max_veh < 0.005, "{max_veh}");
}

#[test]
fn body_rates_come_from_attitude_when_fresh_else_the_command() {
    let mut est = Estimator::new(EstimatorConfig::default(), Params::default()).unwrap();
    for k in 0..10 {
        let (v, l) = takeoff_samples(k);
        est.push_vehicle(&v);
        est.push_load(&l);
    }
    let t = 9.0 / 200.0;
    let e = est.estimate(t, t).unwrap();
    assert_eq!(e.rates_source, slung::estimator::RatesSource::None);
    est.note_command(t - 0.01, &Input::new(0.1, -0.2, 0.3, 11.0));
    let e = est.estimate(t, t).unwrap();
    assert_eq!(e.rates_source, slung::estimator::RatesSource::Command);
    assert_eq!(e.omega, Vector3::new(0.1, -0.2, 0.3));
    assert!(est.note_attitude_rates(t, Vector3::new(0.5, 0.0, 0.0)));
    let e = est.estimate(t + 0.05, t + 0.05).unwrap();
    assert_eq!(e.rates_source, slung::estimator::RatesSource::Attitude);
    assert_eq!(e.omega.x, 0.5);
    // Older than rates_max_age: back to the command.
    let e = est.estimate(t + 0.2, t + 0.2).unwrap();
    assert_eq!(e.rates_source, slung::estimator::RatesSource::Command);
    assert!(!est.note_attitude_rates(t, Vector3::new(f64::NAN, 0.0, 0.0)));
}

#[test]
fn savitzky_golay_is_exact_on_a_parabola() {
    // Noise-free samples of r(t) = r0 + v0 t + a t²/2: the local quadratic fit returns the
    // exact velocity at the newest sample, with no delay.
    let cfg = EstimatorConfig {
        differentiator: Differentiator::SavitzkyGolay,
        ..EstimatorConfig::default()
    };
    let mut est = Estimator::new(cfg, Params::default()).unwrap();
    let (v0, a) = (Vector3::new(0.5, -0.2, 0.1), Vector3::new(0.8, 0.3, -0.2));
    let r = |t: f64| Vector3::new(0.0, 0.0, -1.5) + v0 * t + a * (0.5 * t * t);
    for k in 0..100 {
        let t = k as f64 / 200.0;
        let q = quaternion_from_euler(0.0, 0.0, 0.0);
        assert!(
            est.push_vehicle(&VehicleSample {
                t_stamp: Some(t),
                t_arrival: t,
                position: r(t),
                quaternion: q,
                velocity: None,
            })
            .is_accepted()
                || k < 2
        );
        est.push_load(&LoadSample {
            t_stamp: Some(t),
            t_arrival: t,
            position: r(t) + Vector3::new(0.0, 0.0, 1.0),
        });
    }
    let t = 99.0 / 200.0;
    let e = est.estimate(t, t).unwrap();
    let v = v0 + a * t;
    for i in 0..3 {
        assert!(
            (e.x_meas[3 + i] - v[i]).abs() < 1e-9,
            "{} vs {}",
            e.x_meas[3 + i],
            v[i]
        );
    }
}

#[test]
fn implausible_stamps_are_refused_and_do_not_block_the_track() {
    // One vehicle sample carries a stamp 10 s in the future (a corrupt time_usec). Taken
    // at face value it would make every later sample "out of order"; it must be refused.
    let sc = Scenario::new(EstimatorConfig::default());
    let mut k = 0;
    let r = run(&sc, |fr| {
        k += 1;
        if k == 1000 || k == 2000 {
            fr.t_stamp = fr.t_stamp.map(|t| t + 10.0);
        }
        if k == 3000 {
            fr.t_stamp = fr.t_stamp.map(|t| t - 5.0);
        }
    });
    let s = r.est.stats();
    assert_eq!(s.vehicle.rejected_time, 3, "{s:?}");
    assert_eq!(s.load.rejected_time, 3, "{s:?}");
    assert_eq!(s.vehicle.out_of_order, 0);
    let last = r.recs.last().unwrap();
    assert_eq!(last.est.health, Health::Fresh);
    // The measured delay is not polluted by the refused stamps.
    assert!(s.measured_transport_delay.unwrap().abs() < 1e-3);
    let f = figures(&r);
    assert!(f.vel_vehicle <= 0.03 && f.vel_load <= 0.05, "{f:?}");
}

#[test]
fn spurious_samples_at_the_camera_border_are_gated() {
    // Paper section 5.2: on the second leg the trajectory reaches the border of the camera
    // coverage and the measurement turns spurious. Here both legs reach x = ±2 m and the
    // band within 0.3 m of the faces x = ±2.2 m gives 30 % spurious samples of 5–30 cm.
    let clean = figures(&run(&Scenario::new(EstimatorConfig::default()), |_| {}));
    let mut sc = Scenario::new(EstimatorConfig::default());
    sc.mocap.volume = Some(mocap::CameraVolume {
        min: [-2.2, -3.0, -4.0],
        max: [2.2, 3.0, 0.5],
        border: 0.3,
        spurious_fraction: 0.3,
        spurious_min: 0.05,
        spurious_max: 0.3,
    });
    let r = run(&sc, |_| {});
    let dirty = figures(&r);
    let mut n = 0;
    for d in &r.deliveries {
        if d.frame.vehicle_outlier {
            n += 1;
            assert!(
                !d.vehicle.unwrap().is_accepted(),
                "spurious vehicle sample fused"
            );
        }
        if d.frame.load_outlier {
            n += 1;
            assert!(!d.load.unwrap().is_accepted(), "spurious load sample fused");
        }
    }
    println!("camera border: {n} spurious samples, all gated; {dirty:?}");
    assert!(n > 100, "{n}");
    assert!(dirty.vel_vehicle <= 2.0 * clean.vel_vehicle);
    assert!(dirty.vel_load <= 2.0 * clean.vel_load);
}

#[test]
fn a_gap_longer_than_reinit_after_gap_restarts_the_tracks() {
    let cfg = EstimatorConfig::default();
    let (t0, len) = (9.0, 1.0);
    assert!(len > cfg.reinit_after_gap);
    let mut sc = Scenario::new(cfg.clone());
    sc.mocap.dropout_windows = vec![DropoutWindow {
        start: t0,
        duration: len,
        vehicle: true,
        load: true,
    }];
    let r = run(&sc, |_| {});
    let s = r.est.stats();
    assert_eq!(s.vehicle.initialisations, 2, "{s:?}");
    assert_eq!(s.load.initialisations, 2, "{s:?}");
    let after: Vec<_> = r
        .deliveries
        .iter()
        .filter(|d| d.frame.t_true >= t0 + len)
        .take(cfg.init_samples)
        .collect();
    for (i, d) in after.iter().enumerate() {
        let want = if i + 1 < cfg.init_samples {
            Intake::Pending
        } else {
            Intake::Initialised
        };
        assert_eq!(d.vehicle, Some(want));
        assert_eq!(d.load, Some(want));
    }
    // Stale through the gap (held at most max_prediction ahead), fresh and accurate after.
    assert!(r
        .recs
        .iter()
        .filter(|c| c.t_now > t0 + cfg.stale_after + 0.01 && c.t_now < t0 + len)
        .all(|c| c.est.health == Health::Stale && c.est.x.iter().all(|v| v.is_finite())));
    for c in r
        .recs
        .iter()
        .filter(|c| c.t_now > t0 + len + 0.2 && c.t_now < t0 + len + 2.0)
    {
        assert_eq!(c.est.health, Health::Fresh);
        let e = c.est.x_meas - r.truth_at(c.est.t_meas);
        assert!(
            norm_of(&e, 0..3) < 0.01 && norm_of(&e, 9..11) < 0.01,
            "at {}",
            c.t_now
        );
        assert!(
            norm_of(&e, 3..6) < 0.1 && norm_of(&e, 11..13) < 0.15,
            "at {}",
            c.t_now
        );
    }
}

/// Take-off beside the load the last landing's side-step left: the vehicle on the ground,
/// the load resting 0.95 l away. The model's taut cable swings that load (here by 0.25 m
/// within the 0.1 s prediction), and nearer the horizontal, where eq. 15 divides by
/// Δ_z ≈ 0, the prediction diverges and the estimate is refused (on ArduCopter SITL:
/// "stale mocap: no vehicle sample for inf s" as a take-off began). With the cable slack
/// the vehicle is predicted with the load below it, and the load is reported where it
/// rests.
#[test]
fn a_take_off_beside_a_resting_load_keeps_its_estimate() {
    let p = Params::default();
    let l = p.cable_length;
    let mut est = Estimator::new(EstimatorConfig::default(), p).unwrap();
    let q = quaternion_from_euler(0.0, 0.0, 0.0);
    let load = Vector3::new(0.95 * l, 0.0, 0.0);
    let mut refused = 0;
    let mut last = None;
    for k in 0..400 {
        let t = k as f64 / 200.0;
        // Climbing off the ground at 0.4 m/s after 0.5 s.
        let z = -0.4 * (t - 0.5).max(0.0);
        est.push_vehicle(&VehicleSample {
            t_stamp: Some(t),
            t_arrival: t,
            position: Vector3::new(0.0, 0.0, z),
            quaternion: q,
            velocity: None,
        });
        if k % 20 == 0 {
            est.push_load(&LoadSample {
                t_stamp: Some(t),
                t_arrival: t,
                position: load,
            });
        }
        // Take-off thrust, 20 % above the hover.
        let thrust = if t > 0.5 { 1.2 * p.hover_thrust() } else { 0.0 };
        est.note_command(t, &Input::new(0.0, 0.0, 0.0, thrust));
        last = est.estimate(t, t + 0.1);
        if k >= 60 && last.is_none() {
            refused += 1;
        }
    }
    assert_eq!(refused, 0, "ticks without an estimate");
    let e = last.expect("an estimate");
    assert!(e.x.iter().all(|c| c.is_finite()), "{:?}", e.x);
    assert!(
        (e.load_position - load).norm() < 0.01,
        "{:?}",
        e.load_position
    );
    assert!(
        (e.x[idx::XL] - load.x).abs() < 0.01,
        "the load as it rests: {}",
        e.x[idx::XL]
    );
}

/// An estimator with the ArduCopter SITL test's settings (`[estimator]` of
/// `tests/system/ardupilot_sitl.rs`: position_sigma 4 mm, gate_floor 5 cm).
fn arducopter_estimator(p: Params) -> Estimator {
    let cfg = EstimatorConfig {
        position_sigma: 0.004,
        gate_floor: 0.05,
        ..EstimatorConfig::default()
    };
    Estimator::new(cfg, p).unwrap()
}

/// The vehicle's sample at `t` [s], hovering level at (0, 0, −1.5) m NED.
fn hover_at(est: &mut Estimator, t: f64) {
    est.push_vehicle(&VehicleSample {
        t_stamp: Some(t),
        t_arrival: t,
        position: Vector3::new(0.0, 0.0, -1.5),
        quaternion: quaternion_from_euler(0.0, 0.0, 0.0),
        velocity: None,
    });
}

/// A load far out on its swing (80° amplitude, a 2 s period, sampled at 10 Hz as a
/// payload reports): the coupled model's prediction from such a state is not finite (eq. 15
/// divides by Δ_z → 0), and the estimate used to be refused, which `fly` reported as "stale
/// mocap: no vehicle sample for inf s" while both bodies' samples arrived. Now every tick
/// has an estimate: on those ticks each body on its own track (`model_fallback`, at best
/// Coasting), with the load where its track has it; a load hanging still never needs it.
#[test]
fn a_load_far_out_on_its_swing_keeps_an_estimate_on_its_own_track() {
    let run = |amplitude: f64| {
        let p = Params::default();
        let l = p.cable_length;
        let mut est = arducopter_estimator(p);
        let load = |t: f64| {
            let th = amplitude * (std::f64::consts::PI * t).sin();
            Vector3::new(l * th.sin(), 0.0, -1.5 + l * th.cos())
        };
        let (mut none, mut fallback, mut worst) = (0, 0, 0.0f64);
        for k in 0..1600 {
            let t = k as f64 / 400.0;
            if k % 8 == 0 {
                hover_at(&mut est, t);
            }
            if k % 40 == 0 {
                est.push_load(&LoadSample {
                    t_stamp: Some(t),
                    t_arrival: t,
                    position: load(t),
                });
            }
            if k % 5 != 0 || t < 0.5 {
                continue;
            }
            match est.estimate(t, est.apply_time(t)) {
                None => none += 1,
                Some(e) => {
                    assert!(e.x.iter().chain(e.x_meas.iter()).all(|c| c.is_finite()));
                    if e.model_fallback {
                        fallback += 1;
                        assert!(e.health >= Health::Coasting, "{:?}", e.health);
                        // Each body where its own track has it: the vehicle where it
                        // hovers, the load's state at its track's position.
                        let xm = &e.x_meas;
                        let v = Vector3::new(xm[idx::X], xm[idx::Y], xm[idx::Z]);
                        worst = worst.max((v - Vector3::new(0.0, 0.0, -1.5)).norm());
                        worst = worst.max((xm[idx::XL] - e.load_position.x).abs());
                        worst = worst.max((xm[idx::YL] - e.load_position.y).abs());
                    }
                }
            }
        }
        (none, fallback, worst)
    };
    let (none, fallback, worst) = run(1.4);
    println!(
        "80° swing: {none} ticks without an estimate, {fallback} on the tracks alone, \
         each body within {worst:.4} m of its track"
    );
    assert_eq!(none, 0, "ticks without an estimate");
    assert!(
        fallback > 0,
        "the model's prediction blew up on none: test not exercised"
    );
    assert!(worst < 0.005, "{worst} m from the tracks");
    assert_eq!(
        run(0.0),
        (0, 0, 0.0),
        "a hanging load never needs the fallback"
    );
}

/// A tracked load whose samples keep falling outside its gate is reported as lost
/// (`EstimateFault::LoadTrackLost`, the failsafe's cue), naming the counts; a stream with
/// the suite's worst outlier rate (5 %, and 10 %) never is. A still load at 10 Hz below a
/// hovering vehicle (50 Hz), each displaced sample 15 cm off (the ArduCopter test's
/// settings: position_sigma 4 mm, gate_floor 5 cm).
#[test]
fn a_load_track_that_keeps_rejecting_its_samples_is_reported_lost() {
    use slung::estimator::EstimateFault;
    let run = |percent: u64| {
        let p = Params::default();
        let mut est = arducopter_estimator(p);
        let hang = Vector3::new(0.0, 0.0, -1.5 + p.cable_length);
        let mut first_lost: Option<(f64, EstimateFault)> = None;
        let mut lost_ticks = 0;
        for k in 0..1000u64 {
            let t = k as f64 / 50.0;
            hover_at(&mut est, t);
            if k % 5 == 0 {
                // After a clean start (2 s), `percent` % of the samples 15 cm off.
                let j = k / 5;
                let off = j >= 20 && (j * 7919 + 13) % 100 < percent;
                let d = if off {
                    Vector3::new(0.15, 0.0, 0.0)
                } else {
                    Vector3::zeros()
                };
                est.push_load(&LoadSample {
                    t_stamp: Some(t),
                    t_arrival: t,
                    position: hang + d,
                });
            }
            if let Some(e) = est.estimate(t, est.apply_time(t)) {
                if let Some(f @ EstimateFault::LoadTrackLost { .. }) = e.fault {
                    lost_ticks += 1;
                    first_lost.get_or_insert((t, f));
                }
            }
        }
        (first_lost, lost_ticks, est.stats().load.rejected_gate)
    };
    for percent in [5, 10] {
        let (lost, _, rejected) = run(percent);
        println!("{percent} % off: {rejected} gate rejections, lost: {lost:?}");
        assert!(
            rejected > 0,
            "{percent} %: the displaced samples were gated"
        );
        assert!(lost.is_none(), "{percent} %: {lost:?}");
    }
    let (lost, ticks, rejected) = run(40);
    println!("40 % off: {rejected} gate rejections, lost at {lost:?} ({ticks} ticks)");
    let (t, f) = lost.expect("a track rejecting 40 % of its samples is lost");
    assert!(t < 6.0, "reported at {t} s (displaced from 2 s)");
    let text = f.to_string();
    assert!(
        text.starts_with("the load's track rejected")
            && text.contains("at the Mahalanobis gate in")
            && text.contains("no longer follows the load (")
            && !text.contains("  "),
        "{text}"
    );
}

/// `vehicle_source = "autopilot"`: an autopilot's EKF reports its velocity with its pose
/// (LOCAL_POSITION_NED, ODOMETRY), from the IMU. Fused beside the positions
/// (`[estimator] vehicle_velocity_sigma`), it gives the vehicle's velocity better than
/// differentiating a 30 Hz, centimetre-grade position can. A vehicle swinging ±0.2 m at
/// 0.5 Hz in x, its pose at 30 Hz with σ = 2 cm (`position_sigma` 0.02), the EKF's velocity
/// with σ = 0.05 m/s; the load hanging below it, tracked exactly.
#[test]
fn the_autopilots_own_velocity_is_fused_with_its_pose() {
    let p = Params::default();
    // A deterministic standard normal (Box–Muller on a 64-bit LCG).
    let mut state = 0x2545_f491_4f6c_dd1d_u64;
    let mut gauss = move || {
        let mut u = || {
            state = state
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            ((state >> 11) as f64 + 0.5) / (1u64 << 53) as f64
        };
        let (a, b) = (u(), u());
        (-2.0 * a.ln()).sqrt() * (std::f64::consts::TAU * b).cos()
    };
    let noise: Vec<[f64; 2]> = (0..600).map(|_| [gauss(), gauss()]).collect();
    let run = |sigma_v: f64| {
        let cfg = EstimatorConfig {
            position_sigma: 0.02,
            load_position_sigma: Some(0.001),
            vehicle_velocity_sigma: sigma_v,
            predict: false,
            ..EstimatorConfig::default()
        };
        let mut est = Estimator::new(cfg, p).unwrap();
        let w = std::f64::consts::TAU * 0.5;
        let mut err2 = 0.0;
        let mut n = 0;
        for (k, z) in noise.iter().enumerate() {
            let t = k as f64 / 30.0;
            let (x, u) = (0.2 * (w * t).sin(), 0.2 * w * (w * t).cos());
            est.push_vehicle(&VehicleSample {
                t_stamp: Some(t),
                t_arrival: t,
                position: Vector3::new(x + 0.02 * z[0], 0.0, -1.5),
                quaternion: [1.0, 0.0, 0.0, 0.0],
                velocity: Some(Vector3::new(u + 0.05 * z[1], 0.0, 0.0)),
            });
            est.push_load(&LoadSample {
                t_stamp: Some(t),
                t_arrival: t,
                position: Vector3::new(x, 0.0, -0.5),
            });
            if t > 5.0 {
                let e = est.estimate(t, t).expect("an estimate");
                err2 += (e.x[idx::U] - u).powi(2);
                n += 1;
            }
        }
        ((err2 / n as f64).sqrt(), est.stats().vehicle)
    };
    let (fused, stats) = run(0.05);
    let (alone, stats_alone) = run(0.0);
    eprintln!(
        "vehicle velocity RMS error: {fused:.4} m/s with the EKF's velocity, {alone:.4} m/s from \
         the positions alone; {}",
        stats.summary()
    );
    assert_eq!(
        stats.velocities, stats.accepted,
        "every accepted pose with its velocity"
    );
    assert_eq!(
        stats_alone.velocities, 0,
        "vehicle_velocity_sigma = 0: not fused"
    );
    assert!(
        fused < 0.05,
        "fused: {fused} m/s, no worse than the EKF's own 0.05"
    );
    assert!(fused < 0.5 * alone, "fused {fused} against {alone} m/s");
}
