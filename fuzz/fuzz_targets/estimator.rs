//! Fuzz the mocap estimator's intake: a sequence of operations (vehicle and load samples,
//! the vehicle's with or without the sender's own velocity, accelerometer samples (fused by
//! the model-based observer when the setup turns it on), commands, attitude rates,
//! estimates, clock jumps, resets) with arbitrary values, from
//! plausible mocap data near a hover to NaN, infinities, zero, backwards times and clocks
//! at 1e300, on a configuration varied within its validated ranges.
//!
//! Values are mostly generated relative to a running clock and a nominal hover pose, so the
//! fuzzer reaches initialised tracks (where `estimate` returns something) and not only the
//! screening of garbage; `Raw` and `Special` values mix garbage in anywhere.
//!
//! Invariants checked:
//! - no panic and no hang (libFuzzer's `-timeout`);
//! - every `Some(estimate)` is usable: state, predicted state, rates, times, ages and load
//!   position all finite; `t` within [`t_meas`, `t_meas` + `max_prediction`] when
//!   predicting, else `t_meas`; health consistent with the ages and faults (at best Coasting on
//!   the tracks alone, `model_fallback`);
//! - the intake counters agree with what each push returned, and `note_command`'s refusals
//!   with `commands_rejected`.

#![no_main]

use arbitrary::Arbitrary;
use libfuzzer_sys::fuzz_target;
use nalgebra::Vector3;
use slung::estimator::{
    BodyStats, CableCheck, Differentiator, Estimator, EstimatorConfig, Health, ImuSample, Intake,
    LoadSample, LoadSource, VehicleSample,
};
use slung::model::{Input, Params};

/// A float: a small step from a reference, an edge case, or any bit pattern.
#[derive(Arbitrary, Debug, Clone, Copy)]
enum F {
    /// reference + k · 1e-4.
    Near(i16),
    /// reference + k · 1e-2.
    Far(i16),
    /// An edge case (see `special`).
    Special(u8),
    /// Any f64.
    Raw(f64),
}

fn special(k: u8) -> f64 {
    const S: [f64; 16] = [
        0.0,
        -0.0,
        f64::NAN,
        f64::INFINITY,
        f64::NEG_INFINITY,
        1e300,
        -1e300,
        1e16,
        35_184_372_088_832.0, // 2^45: an ulp of 1/128 s, coarser than predict_step
        f64::MAX,
        f64::MIN_POSITIVE,
        -1.0,
        1e9,
        1.7e9, // a Unix time in seconds
        5e-324,
        -1e16,
    ];
    S[k as usize % S.len()]
}

impl F {
    fn at(self, reference: f64) -> f64 {
        match self {
            F::Near(k) => reference + k as f64 * 1e-4,
            F::Far(k) => reference + k as f64 * 1e-2,
            F::Special(k) => special(k),
            F::Raw(v) => v,
        }
    }
}

/// One operation. `None` fields take the nominal value: the running clock for times, the
/// hover pose for positions, identity for the attitude, zero rates, hover thrust; so a run
/// of plain samples is a stationary vehicle and load that the tracks initialise on.
#[derive(Arbitrary, Debug)]
enum Op {
    /// A vehicle sample, after advancing the clock by `advance` ms; with the sender's own
    /// NED velocity (an autopilot's estimate, fused by the vehicle track) where `vel` is
    /// given, about zero.
    Vehicle {
        advance: u8,
        stamp: Option<F>,
        arrival: Option<F>,
        pos: Option<[F; 3]>,
        q: Option<[F; 4]>,
        vel: Option<[F; 3]>,
    },
    /// A load sample, after advancing the clock by `advance` ms.
    Load {
        advance: u8,
        stamp: Option<F>,
        arrival: Option<F>,
        pos: Option<[F; 3]>,
    },
    /// An estimate at `now` (default: the clock) for `apply` (default: `apply_time(now)`).
    Estimate {
        now: Option<F>,
        apply: Option<F>,
    },
    /// A command sent at `t`.
    Command {
        t: Option<F>,
        u: Option<[F; 4]>,
    },
    /// Attitude rates reported at `t`.
    Rates {
        t: Option<F>,
        w: Option<[F; 3]>,
    },
    /// An accelerometer sample (specific force, FRD; default the hover's), after advancing
    /// the clock by `advance` ms.
    Imu {
        advance: u8,
        stamp: Option<F>,
        arrival: Option<F>,
        f: Option<[F; 3]>,
    },
    /// Advance the running clock by k · 1e-4 s.
    Tick(u16),
    /// Set the running clock (to 2^45 s, 1e300, … via `F::Special`).
    Jump(F),
    Reset,
}

fn or_at(f: Option<F>, reference: f64) -> f64 {
    f.map_or(reference, |f| f.at(reference))
}

fn vec_at<const N: usize>(f: Option<[F; N]>, reference: [f64; N]) -> [f64; N] {
    match f {
        Some(v) => std::array::from_fn(|i| v[i].at(reference[i])),
        None => reference,
    }
}

#[derive(Arbitrary, Debug)]
struct Setup {
    differentiator: u8,
    cable_check: u8,
    predict: bool,
    /// Each maps into the field's validated range when `Some`.
    predict_step: Option<u8>,
    max_prediction: Option<u8>,
    command_delay: Option<u8>,
    transport_delay: Option<u8>,
    init_samples: Option<u8>,
    reinit_after_rejections: Option<u8>,
    /// `Some`: the model-based observer (load untracked, or both bodies fused) with the
    /// accelerometer fused.
    observer: Option<bool>,
}

#[derive(Arbitrary, Debug)]
struct Case {
    setup: Setup,
    ops: Vec<Op>,
}

fn config(s: &Setup) -> EstimatorConfig {
    let mut c = EstimatorConfig {
        differentiator: match s.differentiator % 3 {
            0 => Differentiator::Kalman,
            1 => Differentiator::MovingAverage,
            _ => Differentiator::SavitzkyGolay,
        },
        cable_check: match s.cable_check % 3 {
            0 => CableCheck::Auto,
            1 => CableCheck::Taut,
            _ => CableCheck::Off,
        },
        predict: s.predict,
        ..EstimatorConfig::default()
    };
    let frac = |k: u8| k as f64 / 255.0;
    if let Some(k) = s.predict_step {
        c.predict_step = 1e-4 + frac(k) * (0.05 - 1e-4);
    }
    if let Some(k) = s.max_prediction {
        c.max_prediction = frac(k) * 2.0;
    }
    if let Some(k) = s.command_delay {
        c.command_delay = frac(k);
    }
    if let Some(k) = s.transport_delay {
        c.transport_delay = frac(k) * 0.4;
    }
    if let Some(k) = s.init_samples {
        c.init_samples = 2 + (k as usize % 15);
    }
    if let Some(k) = s.reinit_after_rejections {
        c.reinit_after_rejections = 1 + k as u32 % 32;
    }
    if let Some(untracked) = s.observer {
        if untracked {
            c.load_source = LoadSource::Observer;
        } else {
            c.model_filter = true;
        }
        c.accel_sigma = 0.1;
    }
    c
}

/// What the pushes returned, tallied like `BodyStats`.
#[derive(Default)]
struct Tally {
    accepted: u64,
    gate: u64,
    cable: u64,
    nonfinite: u64,
    time: u64,
    out_of_order: u64,
    duplicates: u64,
    pending: u64,
}

impl Tally {
    fn add(&mut self, i: Intake) {
        match i {
            Intake::Accepted | Intake::Initialised => self.accepted += 1,
            Intake::RejectedGate => self.gate += 1,
            Intake::RejectedCable => self.cable += 1,
            Intake::RejectedNonFinite => self.nonfinite += 1,
            Intake::RejectedTime => self.time += 1,
            Intake::OutOfOrder => self.out_of_order += 1,
            Intake::Duplicate => self.duplicates += 1,
            Intake::Pending => self.pending += 1,
            // Not counted (a load sample with load_source = "observer"; checked where pushed).
            Intake::Ignored => {}
        }
    }

    fn check(&self, s: &BodyStats, body: &str) {
        let got = (
            s.accepted,
            s.rejected_gate,
            s.rejected_cable,
            s.rejected_nonfinite,
            s.rejected_time,
            s.out_of_order,
            s.duplicates,
            s.pending,
        );
        let want = (
            self.accepted,
            self.gate,
            self.cable,
            self.nonfinite,
            self.time,
            self.out_of_order,
            self.duplicates,
            self.pending,
        );
        assert_eq!(
            got, want,
            "{body} counters disagree with the intake results"
        );
        assert!(s.initialisations <= s.accepted);
    }
}

fuzz_target!(|case: Case| {
    let cfg = config(&case.setup);
    let params = Params::default();
    let l = params.cable_length;
    let Ok(mut est) = Estimator::new(cfg.clone(), params) else {
        panic!("a configuration within the validated ranges was refused");
    };
    let hover = [0.0, 0.0, -2.0];
    let mut clock = 0.0f64;
    let (mut tv, mut tl) = (Tally::default(), Tally::default());
    let mut refused_commands = 0u64;
    for op in case.ops.iter().take(256) {
        match *op {
            Op::Tick(k) => clock += k as f64 * 1e-4,
            Op::Jump(f) => {
                let t = f.at(clock);
                if t.is_finite() {
                    clock = t;
                }
            }
            Op::Vehicle {
                advance,
                stamp,
                arrival,
                pos,
                q,
                vel,
            } => {
                clock += advance as f64 * 1e-3;
                let p = vec_at(pos, hover);
                let s = VehicleSample {
                    t_stamp: stamp.map(|f| f.at(clock)),
                    t_arrival: or_at(arrival, clock),
                    position: Vector3::from(p),
                    quaternion: vec_at(q, [1.0, 0.0, 0.0, 0.0]),
                    velocity: vel.map(|v| Vector3::from(vec_at(Some(v), [0.0; 3]))),
                };
                tv.add(est.push_vehicle(&s));
            }
            Op::Load {
                advance,
                stamp,
                arrival,
                pos,
            } => {
                clock += advance as f64 * 1e-3;
                let s = LoadSample {
                    t_stamp: stamp.map(|f| f.at(clock)),
                    t_arrival: or_at(arrival, clock),
                    position: Vector3::from(vec_at(pos, [hover[0], hover[1], hover[2] + l])),
                };
                let r = est.push_load(&s);
                assert!(
                    r != Intake::Ignored || cfg.load_source == LoadSource::Observer,
                    "a load sample ignored with load_source = \"mocap\""
                );
                tl.add(r);
            }
            Op::Imu {
                advance,
                stamp,
                arrival,
                f,
            } => {
                clock += advance as f64 * 1e-3;
                let s = ImuSample {
                    t_stamp: stamp.map(|f| f.at(clock)),
                    t_arrival: or_at(arrival, clock),
                    specific_force: Vector3::from(vec_at(f, [0.0, 0.0, -11.0])),
                };
                est.push_imu(&s);
            }
            Op::Command { t, u } => {
                let u = vec_at(u, [0.0, 0.0, 0.0, params.hover_thrust()]);
                let u = Input::new(u[0], u[1], u[2], u[3]);
                if !est.note_command(or_at(t, clock), &u) {
                    refused_commands += 1;
                }
            }
            Op::Rates { t, w } => {
                let t = or_at(t, clock);
                let w = Vector3::from(vec_at(w, [0.0; 3]));
                let ok = est.note_attitude_rates(t, w);
                assert_eq!(ok, t.is_finite() && w.iter().all(|c| c.is_finite()));
            }
            Op::Estimate { now, apply } => {
                let t_now = or_at(now, clock);
                let t_apply = or_at(apply, est.apply_time(t_now));
                let Some(e) = est.estimate(t_now, t_apply) else {
                    continue;
                };
                let finite =
                    e.x.iter()
                        .chain(e.x_meas.iter())
                        .chain(e.omega.iter())
                        .chain(e.load_position.iter())
                        .chain([e.t, e.t_meas, e.vehicle_age, e.load_age].iter())
                        .all(|c| c.is_finite());
                assert!(finite, "estimate with a non-finite value: {e:?}");
                if cfg.predict {
                    assert!(e.t >= e.t_meas && e.t <= e.t_meas + cfg.max_prediction);
                } else {
                    assert_eq!(e.t, e.t_meas);
                }
                let worst = e.vehicle_age.max(e.load_age);
                let mut health = if worst > cfg.stale_after {
                    Health::Stale
                } else if worst > cfg.coast_after {
                    Health::Coasting
                } else {
                    Health::Fresh
                };
                if e.model_fallback {
                    // Each body on its own track (the model's prediction was not finite):
                    // at best Coasting.
                    health = health.max(Health::Coasting);
                }
                if e.fault.is_some() {
                    // A fault (a lost load track, a cable shorter than the config's, a
                    // diverged observer) is not to be flown on, whatever the ages.
                    health = Health::Stale;
                }
                assert_eq!(e.health, health);
            }
            Op::Reset => {
                est.reset();
                tv = Tally::default();
                tl = Tally::default();
                refused_commands = 0;
            }
        }
    }
    let st = est.stats();
    tv.check(&st.vehicle, "vehicle");
    tl.check(&st.load, "load");
    assert_eq!(st.commands_rejected, refused_commands);
    if let Some(d) = st.measured_transport_delay {
        assert!(d.is_finite(), "measured transport delay {d}");
    }
});
