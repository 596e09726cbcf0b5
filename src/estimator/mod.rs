//! State estimation from motion capture (paper section 5.1): per-body filtered
//! differentiation, outlier gating, dropout handling and latency compensation. Builds on
//! `model`.
//!
//! [`Estimator`] owns one track per body (vehicle, load). Each track screens the samples it
//! is given (non-finite, implausible time, duplicate, out-of-order), gates them
//! (Mahalanobis distance of the position innovation, an attitude-jump bound for the
//! vehicle, the cable-length consistency |r − r_L| ≈ l for the load), and differentiates
//! the accepted positions into velocities with a constant-acceleration Kalman filter
//! (default), the paper's finite difference plus 10-sample moving average, or a
//! Savitzky–Golay local quadratic fit. A track that keeps rejecting, or that has seen a
//! long gap, is declared lost and re-initialised from a few mutually consistent samples.
//!
//! Plugging in (`slung sim --sensors mocap`, `slung fly`): convert each mocap frame into a
//! [`VehicleSample`] / [`LoadSample`] (stamp = `time_usec` on the ground clock, else
//! `None`; arrival = receive time) and push them; at each controller tick call
//! `estimate(t, apply_time(t))`, feed `x` to the controller, then `note_command(t, &u)`.
//! `None` or [`Health::Stale`] is the failsafe's cue.
//!
//! [`Estimator::estimate`] assembles the 13-state x of eq. (19) at the time of the newest
//! measurement and forward-predicts it with the nonlinear model (`model::rk4`) through the
//! history of commands already sent ([`Estimator::note_command`]) to the time at which the
//! next command will take effect. The same prediction coasts the state through a dropout;
//! the health flag turns from fresh to coasting to stale with the age of the newest sample.
//!
//! Everything is pure: time is always an argument, never read from a clock. No update
//! allocates (fixed-size ring buffers).
//!
//! Units are SI. Frames: positions and the load velocity NED [m, m/s]; (u, v, w) FRD body
//! [m/s]; Euler angles ZYX (φ, θ, ψ) [rad] of eq. (1); body rates FRD [rad/s].
//!
//! Choice of the default differentiator: on the figure-eight with 200 Hz mocap and
//! σ = 1 mm (`cargo test --release --test estimator -- --nocapture velocity`), the
//! constant-acceleration Kalman filter has a velocity RMS error of 2.1 cm/s (vehicle) and
//! 2.1 cm/s (load) with no measurable delay; the paper's 10-sample moving average has
//! 5.1 and 4.2 cm/s and lags by 25 ms; a 32-sample Savitzky–Golay fit has 2.6 and
//! 2.1 cm/s, no delay. The filter wins on accuracy, costs O(1) per sample, and supplies
//! the innovation covariance that the Mahalanobis gate needs (it gates in every mode, and
//! its covariance grows through a gap so the gate widens by itself).

pub mod attitude;
pub mod config;
pub mod filter;

pub use attitude::{euler_from_quaternion, quaternion_angle, quaternion_from_euler, Quaternion};
pub use config::{CableCheck, Differentiator, EstimatorConfig};

use crate::model::{self, idx, Input, Params, State};
use crate::validate::ConfigError;
use config::MAX_INIT_SAMPLES;
use filter::{CaKalman, MovingAverage, Ring};
use nalgebra::Vector3;

/// One mocap sample of the vehicle: pose of the body FRD frame in NED.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VehicleSample {
    /// The mocap's own timestamp (`time_usec`, converted to seconds on the ground clock) [s].
    pub t_stamp: Option<f64>,
    /// Arrival time on the ground clock [s]; dates the sample (minus the transport delay)
    /// when `t_stamp` is `None`.
    pub t_arrival: f64,
    /// Position of the vehicle's centre of gravity, NED [m].
    pub position: Vector3<f64>,
    /// Attitude quaternion (w, x, y, z), rotating body FRD vectors into NED.
    pub quaternion: Quaternion,
}

/// One mocap sample of the load: its position in NED.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoadSample {
    /// The mocap's own timestamp (`time_usec`, converted to seconds on the ground clock) [s].
    pub t_stamp: Option<f64>,
    /// Arrival time on the ground clock [s].
    pub t_arrival: f64,
    /// Position of the load, NED [m].
    pub position: Vector3<f64>,
}

/// What became of one sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Intake {
    /// Fused into the track.
    Accepted,
    /// The track was (re)initialised from this and the preceding consistent samples.
    Initialised,
    /// The track is lost or new; the sample was kept as a candidate for initialisation.
    Pending,
    /// A NaN/inf field, or a zero quaternion.
    RejectedNonFinite,
    /// Outside the Mahalanobis gate (or, for the vehicle, an impossible attitude jump).
    RejectedGate,
    /// Inconsistent with the cable length l (load only).
    RejectedCable,
    /// Stamped later than its arrival (beyond `max_clock_skew`) or older than
    /// `max_sample_age` on arrival: a corrupt or unsynchronised clock.
    RejectedTime,
    /// Older than a sample already processed.
    OutOfOrder,
    /// The same timestamp as a sample already processed.
    Duplicate,
}

impl Intake {
    /// True when the sample was fused into the estimate.
    pub fn is_accepted(self) -> bool {
        matches!(self, Intake::Accepted | Intake::Initialised)
    }
}

/// Health of the estimate, ordered from best to worst.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Health {
    /// Both bodies' newest samples are younger than `coast_after`.
    Fresh,
    /// At least one body coasts on the model (no sample for `coast_after`).
    Coasting,
    /// At least one body has no sample for `stale_after`: the fly failsafe triggers.
    Stale,
}

/// Where the body rates of an [`Estimate`] come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RatesSource {
    /// The autopilot's ATTITUDE message ([`Estimator::note_attitude_rates`]).
    Attitude,
    /// The command acting at the estimate's time (the paper's choice).
    Command,
    /// Neither is known: zero.
    None,
}

/// Counters of one body's track.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct BodyStats {
    /// Samples fused (including those that initialised the track).
    pub accepted: u64,
    /// Samples rejected by the Mahalanobis or attitude gate.
    pub rejected_gate: u64,
    /// Samples rejected by the cable-length check.
    pub rejected_cable: u64,
    /// Samples rejected for a NaN/inf field or a zero quaternion.
    pub rejected_nonfinite: u64,
    /// Samples with an implausible time (see [`Intake::RejectedTime`]).
    pub rejected_time: u64,
    /// Samples older than one already processed.
    pub out_of_order: u64,
    /// Samples with a timestamp already processed.
    pub duplicates: u64,
    /// Samples kept as initialisation candidates while the track was lost or new.
    pub pending: u64,
    /// (Re)initialisations of the track, the first one included.
    pub initialisations: u64,
}

/// The rejection counters of [`BodyStats`] in words, vehicle then load, for the
/// rate-limited log of `slung fly` (one static line per body and reason).
const REJECTION_WORDS: [[&str; 6]; 2] = [
    [
        "vehicle sample rejected: outside the Mahalanobis or attitude gate",
        "vehicle sample rejected: inconsistent with the cable length",
        "vehicle sample rejected: NaN/inf field or zero quaternion",
        "vehicle sample rejected: implausible time (ahead of its arrival, or too old)",
        "vehicle sample rejected: older than one already processed",
        "vehicle sample rejected: duplicate timestamp",
    ],
    [
        "load sample rejected: outside the Mahalanobis gate",
        "load sample rejected: inconsistent with the cable length",
        "load sample rejected: NaN/inf field or zero quaternion",
        "load sample rejected: implausible time (ahead of its arrival, or too old)",
        "load sample rejected: older than one already processed",
        "load sample rejected: duplicate timestamp",
    ],
];

impl BodyStats {
    /// Every rejection counter with its reason in words; `load` picks the load's words.
    pub fn rejections(&self, load: bool) -> [(&'static str, u64); 6] {
        let w = &REJECTION_WORDS[load as usize];
        [
            (w[0], self.rejected_gate),
            (w[1], self.rejected_cable),
            (w[2], self.rejected_nonfinite),
            (w[3], self.rejected_time),
            (w[4], self.out_of_order),
            (w[5], self.duplicates),
        ]
    }

    /// One line for the end-of-run summary.
    pub fn summary(&self) -> String {
        format!(
            "{} accepted, {} pending, {} initialisations; rejected: {} gate, {} cable, {} non-finite, {} time, {} out of order, {} duplicates",
            self.accepted,
            self.pending,
            self.initialisations,
            self.rejected_gate,
            self.rejected_cable,
            self.rejected_nonfinite,
            self.rejected_time,
            self.out_of_order,
            self.duplicates
        )
    }

    fn count_refusal(&mut self, why: Intake) {
        match why {
            Intake::RejectedTime => self.rejected_time += 1,
            _ => self.rejected_nonfinite += 1,
        }
    }
}

/// Counters of the estimator.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Stats {
    pub vehicle: BodyStats,
    pub load: BodyStats,
    /// Commands refused by [`Estimator::note_command`] (non-finite or older than the last).
    pub commands_rejected: u64,
    /// Mean (exponentially weighted) of arrival − mocap stamp [s], once a stamped sample arrived.
    pub measured_transport_delay: Option<f64>,
}

/// The estimator's output.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    /// State x of eq. (19) at `t`: (x y z) NED [m], (u v w) FRD body [m/s], (φ θ ψ) ZYX
    /// [rad], (x_L y_L) NED [m], (u_L v_L) NED [m/s].
    pub x: State,
    /// Time of `x` [s]: the requested apply time when prediction is on (clamped to
    /// [`t_meas`, `t_meas` + `max_prediction`]), else `t_meas`.
    pub t: f64,
    /// The state at `t_meas`, before forward prediction (same frames as `x`).
    pub x_meas: State,
    /// Time of the newest accepted mocap sample of either body [s].
    pub t_meas: f64,
    /// Body rates (p, q, r), FRD [rad/s].
    pub omega: Vector3<f64>,
    /// Where `omega` comes from.
    pub rates_source: RatesSource,
    /// Worst health of the two bodies at the query time.
    pub health: Health,
    /// Age of the vehicle's newest accepted sample at the query time [s].
    pub vehicle_age: f64,
    /// Age of the load's newest accepted sample at the query time [s].
    pub load_age: f64,
    /// Filtered load position r_L including the measured z_L, NED [m], at `t_meas`.
    pub load_position: Vector3<f64>,
    /// Whether the load's last accepted sample was at cable length (± tolerance).
    pub cable_taut: bool,
}

/// Two stamps closer than this are duplicates [s].
const DUPLICATE_EPS: f64 = 1e-6;
/// Posteriors kept per body for evaluating a body at an earlier time.
const HISTORY: usize = 128;
/// Commands kept for the forward prediction.
const COMMANDS: usize = 128;
/// Recent stamps remembered for duplicate detection.
const SEEN: usize = 8;
/// Standard deviation of the acceleration at (re)initialisation [m/s²].
const INIT_ACCEL_SIGMA: f64 = 10.0;
/// Beyond this extrapolation a body is extrapolated at constant velocity, not acceleration [s].
const CA_EXTRAPOLATION_MAX: f64 = 0.05;
/// Weight of a new measurement in the transport-delay mean.
const DELAY_SMOOTHING: f64 = 0.02;
/// A load nearer the vehicle than l minus this hangs on a slack cable [m].
pub const SLACK_MARGIN_M: f64 = 0.05;
/// A load within this height of the ground (z = 0, NED) rests on it [m].
pub const RESTING_HEIGHT_M: f64 = 0.05;

/// A body's filtered state at one time.
#[derive(Debug, Clone, Copy, Default)]
struct Post {
    t: f64,
    pos: [f64; 3],
    vel: [f64; 3],
    acc: [f64; 3],
    euler: [f64; 3],
}

/// An initialisation candidate.
#[derive(Debug, Clone, Copy, Default)]
struct Cand {
    t: f64,
    pos: [f64; 3],
    quat: Quaternion,
}

/// The extra check a body's sample must pass besides the Mahalanobis gate.
#[derive(Debug, Clone, Copy)]
enum Extra {
    /// Vehicle: bound on the attitude change.
    Attitude,
    /// Load: the cable-length check against the vehicle position at the sample's time.
    Cable(Option<[f64; 3]>),
}

#[derive(Debug, Clone)]
struct Track {
    q_jerk: f64,
    kf: CaKalman,
    ma: MovingAverage,
    tracking: bool,
    initialised: bool,
    rejections_in_row: u32,
    cand: Ring<Cand, MAX_INIT_SAMPLES>,
    last_seen: f64,
    seen: Ring<f64, SEEN>,
    last_accepted: f64,
    last_pos: [f64; 3],
    history: Ring<Post, HISTORY>,
    stats: BodyStats,
    quat: Quaternion,
    euler: [f64; 3],
    taut: bool,
}

fn dist(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

impl Track {
    fn new(q_jerk: f64) -> Self {
        Track {
            q_jerk,
            kf: CaKalman::new(0.0, [0.0; 3], [0.0; 3], [1.0; 3]),
            ma: MovingAverage::default(),
            tracking: false,
            initialised: false,
            rejections_in_row: 0,
            cand: Ring::new(Cand::default()),
            last_seen: f64::NEG_INFINITY,
            seen: Ring::new(f64::NAN),
            last_accepted: f64::NEG_INFINITY,
            last_pos: [0.0; 3],
            history: Ring::new(Post::default()),
            stats: BodyStats::default(),
            quat: [1.0, 0.0, 0.0, 0.0],
            euler: [0.0; 3],
            taut: false,
        }
    }

    /// Duplicate and out-of-order screening; records `t` as seen when it passes.
    fn screen_time(&mut self, t: f64) -> Option<Intake> {
        for i in 0..self.seen.len() {
            if self
                .seen
                .back(i)
                .is_some_and(|s| (s - t).abs() < DUPLICATE_EPS)
            {
                self.stats.duplicates += 1;
                return Some(Intake::Duplicate);
            }
        }
        if t < self.last_seen {
            self.stats.out_of_order += 1;
            return Some(Intake::OutOfOrder);
        }
        self.seen.push(t);
        self.last_seen = t;
        None
    }

    /// The body's state at `t`, from the newest posterior not after `t`, extrapolated.
    fn at(&self, t: f64) -> Option<Post> {
        let mut base = None;
        for i in 0..self.history.len() {
            let e = self.history.back(i)?;
            base = Some(*e);
            if e.t <= t {
                break;
            }
        }
        let mut p = base?;
        let dt = t - p.t;
        let ca = if dt.abs() <= CA_EXTRAPOLATION_MAX {
            1.0
        } else {
            0.0
        };
        for a in 0..3 {
            p.pos[a] += p.vel[a] * dt + ca * 0.5 * p.acc[a] * dt * dt;
            p.vel[a] += ca * p.acc[a] * dt;
        }
        p.t = t;
        Some(p)
    }

    fn push_candidate(&mut self, c: Cand, cfg: &EstimatorConfig) {
        if let Some(prev) = self.cand.back(0) {
            let dt = (c.t - prev.t).max(0.0);
            if dist(&c.pos, &prev.pos) > cfg.init_max_speed * dt + cfg.init_tolerance {
                self.cand.clear();
            }
        }
        self.cand.push(c);
    }

    /// Initialise from the candidates (at least two).
    fn initialise(&mut self, cfg: &EstimatorConfig) {
        let n = self.cand.len().min(cfg.init_samples);
        let newest = *self.cand.back(0).expect("candidates");
        let oldest = *self.cand.back(n - 1).expect("candidates");
        let span = (newest.t - oldest.t).max(1e-3);
        let mut vel = [0.0; 3];
        for (a, v) in vel.iter_mut().enumerate() {
            *v = (newest.pos[a] - oldest.pos[a]) / span;
        }
        let s = cfg.position_sigma;
        let sv = (2.0 * s * s / (span * span) + (INIT_ACCEL_SIGMA * span).powi(2)).sqrt();
        self.kf = CaKalman::new(newest.t, newest.pos, vel, [s, sv, INIT_ACCEL_SIGMA]);
        self.ma.clear();
        for i in (0..n).rev() {
            let c = self.cand.back(i).expect("candidates");
            self.ma.push(c.t, c.pos);
        }
        self.set_attitude(&newest.quat);
        self.tracking = true;
        self.initialised = true;
        self.rejections_in_row = 0;
        self.cand.clear();
        self.last_accepted = newest.t;
        self.last_pos = newest.pos;
        self.stats.initialisations += 1;
        self.stats.accepted += 1;
        self.record(cfg);
    }

    fn set_attitude(&mut self, q: &Quaternion) {
        // Keep the sign continuous (q and −q are the same attitude).
        let d: f64 = (0..4).map(|i| q[i] * self.quat[i]).sum();
        self.quat = if d < 0.0 { q.map(|c| -c) } else { *q };
        self.euler = euler_from_quaternion(&self.quat).unwrap_or([0.0; 3]);
    }

    fn accept(
        &mut self,
        t: f64,
        pred: &filter::Prediction,
        pos: &[f64; 3],
        quat: &Quaternion,
        cfg: &EstimatorConfig,
    ) {
        self.kf
            .update(t, pred, pos, cfg.position_sigma * cfg.position_sigma);
        self.ma.push(t, *pos);
        self.set_attitude(quat);
        self.last_accepted = t;
        self.last_pos = *pos;
        self.rejections_in_row = 0;
        self.cand.clear();
        self.stats.accepted += 1;
        self.record(cfg);
    }

    /// Append the current output (per the chosen differentiator) to the history.
    fn record(&mut self, cfg: &EstimatorConfig) {
        let post = match cfg.differentiator {
            Differentiator::Kalman => {
                let (pos, vel, acc) = self.kf.pva();
                Post {
                    t: self.kf.t,
                    pos,
                    vel,
                    acc,
                    euler: self.euler,
                }
            }
            Differentiator::MovingAverage => Post {
                t: self.last_accepted,
                pos: self.last_pos,
                vel: self.ma.velocity(cfg.moving_average_window),
                acc: [0.0; 3],
                euler: self.euler,
            },
            Differentiator::SavitzkyGolay => {
                let (pos, vel, acc) = self.ma.savitzky_golay(cfg.savitzky_golay_window);
                Post {
                    t: self.last_accepted,
                    pos,
                    vel,
                    acc,
                    euler: self.euler,
                }
            }
        };
        self.history.push(post);
    }

    /// The cable check of `cfg.cable_check`; `hard_only` (a lost or new load track in
    /// `auto` mode) applies just the stretch bound.
    fn cable_ok(
        &self,
        cfg: &EstimatorConfig,
        l: f64,
        vehicle: Option<[f64; 3]>,
        pos: &[f64; 3],
        hard_only: bool,
    ) -> bool {
        let Some(r) = vehicle else { return true };
        let d = dist(&r, pos);
        match cfg.cable_check {
            CableCheck::Off => true,
            CableCheck::Auto => {
                d <= l + cfg.cable_tolerance
                    && (hard_only || !self.taut || d >= l - cfg.cable_tolerance)
            }
            CableCheck::Taut => (d - l).abs() <= cfg.cable_tolerance,
        }
    }

    /// Gate and fuse one screened sample.
    fn intake(
        &mut self,
        cfg: &EstimatorConfig,
        l: f64,
        t: f64,
        pos: [f64; 3],
        quat: Quaternion,
        extra: Extra,
    ) -> Intake {
        if self.tracking && t - self.last_accepted > cfg.reinit_after_gap {
            self.tracking = false;
            self.cand.clear();
        }
        let cand = Cand { t, pos, quat };
        if !self.tracking {
            if let Extra::Cable(v) = extra {
                if !self.cable_ok(cfg, l, v, &pos, true) {
                    self.stats.rejected_cable += 1;
                    return Intake::RejectedCable;
                }
            }
            self.push_candidate(cand, cfg);
            if self.cand.len() >= cfg.init_samples {
                self.initialise(cfg);
                self.update_taut(cfg, l, extra, &pos);
                return Intake::Initialised;
            }
            self.stats.pending += 1;
            return Intake::Pending;
        }
        let pred = self.kf.predict(t, self.q_jerk);
        let r = cfg.position_sigma * cfg.position_sigma;
        let (d2, norm) = CaKalman::mahalanobis(&pred, &pos, r);
        let verdict = if norm > cfg.gate_floor && d2 > cfg.gate_chi2 {
            Err(Intake::RejectedGate)
        } else {
            match extra {
                Extra::Attitude => {
                    let bound =
                        cfg.attitude_gate + cfg.max_body_rate * (t - self.last_accepted).max(0.0);
                    if quaternion_angle(&quat, &self.quat) > bound {
                        Err(Intake::RejectedGate)
                    } else {
                        Ok(())
                    }
                }
                Extra::Cable(v) => {
                    if self.cable_ok(cfg, l, v, &pos, false) {
                        Ok(())
                    } else {
                        Err(Intake::RejectedCable)
                    }
                }
            }
        };
        match verdict {
            Ok(()) => {
                self.accept(t, &pred, &pos, &quat, cfg);
                self.update_taut(cfg, l, extra, &pos);
                Intake::Accepted
            }
            Err(why) => {
                self.rejections_in_row += 1;
                self.push_candidate(cand, cfg);
                if self.rejections_in_row >= cfg.reinit_after_rejections
                    || t - self.last_accepted >= cfg.reinit_after_rejected_s
                {
                    // The truth has moved away from the track: start again from the
                    // rejected samples if they agree with each other.
                    self.tracking = false;
                    if self.cand.len() >= cfg.init_samples {
                        self.initialise(cfg);
                        self.update_taut(cfg, l, extra, &pos);
                        return Intake::Initialised;
                    }
                }
                match why {
                    Intake::RejectedCable => self.stats.rejected_cable += 1,
                    _ => self.stats.rejected_gate += 1,
                }
                why
            }
        }
    }

    fn update_taut(&mut self, cfg: &EstimatorConfig, l: f64, extra: Extra, pos: &[f64; 3]) {
        if let Extra::Cable(Some(r)) = extra {
            self.taut = (dist(&r, pos) - l).abs() <= cfg.cable_tolerance;
        }
    }
}

/// The mocap estimator for vehicle and load. See the module documentation.
#[derive(Debug, Clone)]
pub struct Estimator {
    cfg: EstimatorConfig,
    params: Params,
    vehicle: Track,
    load: Track,
    /// (send time [s], command).
    commands: Ring<(f64, Input), COMMANDS>,
    rates: Option<(f64, Vector3<f64>)>,
    delay: Option<f64>,
    commands_rejected: u64,
    /// Calls of push_vehicle, push_load and note_attitude_rates, accepted or not.
    intakes: u64,
}

impl Estimator {
    /// A new estimator; checks `cfg` (as section `estimator`) and `params` (as `model`).
    pub fn new(cfg: EstimatorConfig, params: Params) -> Result<Self, ConfigError> {
        cfg.validate("estimator")?;
        params.validate("model")?;
        Ok(Estimator {
            vehicle: Track::new(cfg.vehicle_jerk_psd),
            load: Track::new(cfg.load_jerk_psd),
            cfg,
            params,
            commands: Ring::new((f64::NEG_INFINITY, Input::zeros())),
            rates: None,
            delay: None,
            commands_rejected: 0,
            intakes: 0,
        })
    }

    /// The settings.
    pub fn config(&self) -> &EstimatorConfig {
        &self.cfg
    }

    /// Forget everything (tracks, commands, counters).
    pub fn reset(&mut self) {
        *self = Estimator {
            vehicle: Track::new(self.cfg.vehicle_jerk_psd),
            load: Track::new(self.cfg.load_jerk_psd),
            cfg: self.cfg.clone(),
            params: self.params,
            commands: Ring::new((f64::NEG_INFINITY, Input::zeros())),
            rates: None,
            delay: None,
            commands_rejected: 0,
            intakes: self.intakes,
        };
    }

    /// How many samples have been offered so far (calls of [`Self::push_vehicle`],
    /// [`Self::push_load`] and [`Self::note_attitude_rates`], accepted or not; not reset by
    /// [`Self::reset`]). `fly` records it with every tick so that `slung replay` can feed a
    /// re-run estimator exactly the samples the controller's estimate had seen.
    pub fn intakes(&self) -> u64 {
        self.intakes
    }

    /// The time at which a command sent at `t_now` takes effect: `t_now + command_delay` [s].
    pub fn apply_time(&self, t_now: f64) -> f64 {
        t_now + self.cfg.command_delay
    }

    /// The sample's time: its mocap stamp, else arrival minus the transport delay (the
    /// measured one once stamped samples have been seen, else the configured one).
    /// Non-finite times, stamps later than the arrival by more than `max_clock_skew`, and
    /// samples older than `max_sample_age` on arrival are refused.
    fn sample_time(&self, t_stamp: Option<f64>, t_arrival: f64) -> Result<f64, Intake> {
        if !t_arrival.is_finite() {
            return Err(Intake::RejectedNonFinite);
        }
        let t = match t_stamp {
            Some(ts) if ts.is_finite() => ts,
            Some(_) => return Err(Intake::RejectedNonFinite),
            None => t_arrival - self.delay.unwrap_or(self.cfg.transport_delay),
        };
        if t > t_arrival + self.cfg.max_clock_skew || t < t_arrival - self.cfg.max_sample_age {
            return Err(Intake::RejectedTime);
        }
        Ok(t)
    }

    /// Fold a plausible stamped sample into the measured transport delay.
    fn note_delay(&mut self, t_stamp: Option<f64>, t_arrival: f64) {
        if let Some(ts) = t_stamp {
            let d = t_arrival - ts;
            self.delay = Some(match self.delay {
                Some(m) => m + DELAY_SMOOTHING * (d - m),
                None => d,
            });
        }
    }

    /// Feed one vehicle sample.
    pub fn push_vehicle(&mut self, s: &VehicleSample) -> Intake {
        self.intakes += 1;
        let pos = [s.position.x, s.position.y, s.position.z];
        let ok =
            pos.iter().all(|c| c.is_finite()) && euler_from_quaternion(&s.quaternion).is_some();
        let t = if ok {
            self.sample_time(s.t_stamp, s.t_arrival)
        } else {
            Err(Intake::RejectedNonFinite)
        };
        let t = match t {
            Ok(t) => t,
            Err(why) => {
                self.vehicle.stats.count_refusal(why);
                return why;
            }
        };
        if let Some(r) = self.vehicle.screen_time(t) {
            return r;
        }
        // Only after the screen: a duplicate or out-of-order sample (e.g. a stamp jumping
        // back within max_sample_age) must not enter the measured transport delay.
        self.note_delay(s.t_stamp, s.t_arrival);
        let q = attitude::normalised(&s.quaternion);
        let l = self.params.cable_length;
        self.vehicle
            .intake(&self.cfg, l, t, pos, q, Extra::Attitude)
    }

    /// Feed one load sample.
    pub fn push_load(&mut self, s: &LoadSample) -> Intake {
        self.intakes += 1;
        let pos = [s.position.x, s.position.y, s.position.z];
        let t = if pos.iter().all(|c| c.is_finite()) {
            self.sample_time(s.t_stamp, s.t_arrival)
        } else {
            Err(Intake::RejectedNonFinite)
        };
        let t = match t {
            Ok(t) => t,
            Err(why) => {
                self.load.stats.count_refusal(why);
                return why;
            }
        };
        if let Some(r) = self.load.screen_time(t) {
            return r;
        }
        // As for the vehicle: screened samples only.
        self.note_delay(s.t_stamp, s.t_arrival);
        // The vehicle's position at the load sample's time, if the vehicle is tracked there.
        let vehicle = (self.vehicle.tracking
            && (t - self.vehicle.last_accepted).abs() <= self.cfg.coast_after)
            .then(|| self.vehicle.at(t).map(|p| p.pos))
            .flatten();
        let l = self.params.cable_length;
        self.load.intake(
            &self.cfg,
            l,
            t,
            pos,
            [1.0, 0.0, 0.0, 0.0],
            Extra::Cable(vehicle),
        )
    }

    /// Record the command u = (p, q, r, f_T) [rad/s, N] sent at `t` [s]; it acts from
    /// `t + command_delay`. Returns false (and counts) for a non-finite command or one
    /// older than the last; a command at the same time replaces the last.
    pub fn note_command(&mut self, t: f64, u: &Input) -> bool {
        if !t.is_finite() || !u.iter().all(|c| c.is_finite()) {
            self.commands_rejected += 1;
            return false;
        }
        if let Some(last) = self.commands.newest_mut() {
            if (last.0 - t).abs() < 1e-9 {
                *last = (t, *u);
                return true;
            }
            if t < last.0 {
                self.commands_rejected += 1;
                return false;
            }
        }
        self.commands.push((t, *u));
        true
    }

    /// Record the body rates (p, q, r) FRD [rad/s] reported by the autopilot's ATTITUDE at
    /// `t` [s]; preferred over the commanded rates while younger than `rates_max_age`.
    pub fn note_attitude_rates(&mut self, t: f64, omega: Vector3<f64>) -> bool {
        self.intakes += 1;
        if !t.is_finite() || !omega.iter().all(|c| c.is_finite()) {
            return false;
        }
        self.rates = Some((t, omega));
        true
    }

    /// Counters.
    pub fn stats(&self) -> Stats {
        Stats {
            vehicle: self.vehicle.stats,
            load: self.load.stats,
            commands_rejected: self.commands_rejected,
            measured_transport_delay: self.delay,
        }
    }

    /// The command acting at `t`: its index from the back of the ring, or `None` (no
    /// command yet). Before the oldest command, the oldest is used.
    fn command_index_at(&self, t: f64) -> Option<usize> {
        let n = self.commands.len();
        if n == 0 {
            return None;
        }
        for i in 0..n {
            let (tc, _) = self.commands.back(i)?;
            if tc + self.cfg.command_delay <= t {
                return Some(i);
            }
        }
        Some(n - 1)
    }

    fn command(&self, i: Option<usize>) -> Input {
        match i.and_then(|i| self.commands.back(i)) {
            Some((_, u)) => *u,
            None => model::hover_input(&self.params),
        }
    }

    /// Integrate the nonlinear model from `t_from` to `t_to` through the command history.
    ///
    /// The steps are counted in time elapsed since `t_from` (`s`), not in absolute time:
    /// where |t| is so large that its resolution is coarser than the step (an ulp above
    /// 2 · `predict_step`: from |t| ≈ 2^44 s with the default 2.5 ms), `t += h` leaves `t`
    /// unchanged and the loop never ended (found by fuzzing, fuzz/fuzz_targets/estimator.rs;
    /// regression test in tests/estimator_fuzz.rs). `s` starts at 0 and keeps full
    /// resolution over the span, which is at most 2 · `max_prediction`. Absolute time is
    /// only used to find the command acting at `t_from + s`.
    fn propagate(&self, mut x: State, t_from: f64, t_to: f64) -> State {
        let delay = self.cfg.command_delay;
        let span = t_to - t_from;
        let mut s = 0.0;
        let mut i = self.command_index_at(t_from);
        let mut u = self.command(i);
        loop {
            let t = t_from + s;
            // Advance to the newest command already acting at t.
            while let Some(k) = i.filter(|&k| k > 0) {
                let (tc, un) = self.commands.back(k - 1).copied().unwrap_or_default();
                if tc + delay <= t + 1e-12 {
                    i = Some(k - 1);
                    u = un;
                } else {
                    break;
                }
            }
            if s >= span - 1e-12 {
                break;
            }
            // Both bounds are positive and far above the resolution of s, so s advances.
            let mut h = (span - s).min(self.cfg.predict_step);
            if let Some(k) = i.filter(|&k| k > 0) {
                let (tc, _) = self.commands.back(k - 1).copied().unwrap_or_default();
                h = h.min(tc + delay - t);
            }
            x = model::rk4(&self.params, &x, &u, h);
            s += h;
        }
        x[idx::PSI] = attitude::wrap_angle(x[idx::PSI]);
        x
    }

    fn put_vehicle(x: &mut State, v: &Post) {
        x[idx::X] = v.pos[0];
        x[idx::Y] = v.pos[1];
        x[idx::Z] = v.pos[2];
        let r = model::dynamics::rotation_matrix(v.euler[0], v.euler[1], v.euler[2]);
        let vb = r.transpose() * Vector3::from(v.vel); // v = Rᵀ ṙ (eq. 2)
        x[idx::U] = vb.x;
        x[idx::V] = vb.y;
        x[idx::W] = vb.z;
        x[idx::PHI] = v.euler[0];
        x[idx::THETA] = v.euler[1];
        x[idx::PSI] = v.euler[2];
    }

    /// The cable is slack: the load nearer the vehicle than l − [`SLACK_MARGIN_M`], or
    /// resting on the ground (within [`RESTING_HEIGHT_M`] of z = 0, NED). The same rule as
    /// `fly`'s sequencer with its defaults (`slack_margin_m`, `touchdown_height_m`).
    fn slack(&self, x: &State, load: &Post) -> bool {
        let r = [x[idx::X], x[idx::Y], x[idx::Z]];
        dist(&r, &load.pos) < self.params.cable_length - SLACK_MARGIN_M
            || -load.pos[2] < RESTING_HEIGHT_M
    }

    /// The load straight below the vehicle, moving with it (x_L, y_L ← x, y; u_L, v_L ←
    /// the vehicle's NED velocity).
    fn hang_below(x: &mut State) {
        let v = model::dynamics::vehicle_velocity_ned(x);
        x[idx::XL] = x[idx::X];
        x[idx::YL] = x[idx::Y];
        x[idx::UL] = v.x;
        x[idx::VL] = v.y;
    }

    fn put_load(x: &mut State, l: &Post) {
        x[idx::XL] = l.pos[0];
        x[idx::YL] = l.pos[1];
        x[idx::UL] = l.vel[0];
        x[idx::VL] = l.vel[1];
    }

    fn health_of(&self, age: f64) -> Health {
        if age > self.cfg.stale_after {
            Health::Stale
        } else if age > self.cfg.coast_after {
            Health::Coasting
        } else {
            Health::Fresh
        }
    }

    /// The state for a command computed at `t_now` that takes effect at `t_apply` [s]
    /// (typically [`Estimator::apply_time`]`(t_now)`). `None` until both bodies have been
    /// initialised, or for non-finite times. Never returns a non-finite state.
    pub fn estimate(&self, t_now: f64, t_apply: f64) -> Option<Estimate> {
        if !t_now.is_finite() || !t_apply.is_finite() {
            return None;
        }
        if !self.vehicle.initialised || !self.load.initialised {
            return None;
        }
        let tv = self.vehicle.last_accepted;
        let tl = self.load.last_accepted;
        let t1 = tv.max(tl);
        // A body far behind is brought forward over at most max_prediction.
        let t0 = tv.min(tl).max(t1 - self.cfg.max_prediction);
        let mut x = State::zeros();
        Self::put_vehicle(&mut x, &self.vehicle.at(t0)?);
        Self::put_load(&mut x, &self.load.at(t0)?);
        let load_now = self.load.at(t1)?;
        // A slack cable (the load resting on the ground, or nearer than l): the model's
        // taut cable would put a load resting 0.9 l away at the horizontal, where eq. 15
        // divides by Δ_z ≈ 0 and the prediction diverges (a take-off on ArduCopter SITL
        // next to the load left by the last landing's side-step ended in "no state").
        // The vehicle is predicted with the load hanging below it, as the controller is
        // fed it (fly's sequencer), and the load is reported as measured.
        let slack = self.slack(&x, &load_now);
        if slack {
            Self::hang_below(&mut x);
        }
        if t1 > t0 {
            // Coast both bodies on the model to the newer sample, then take the newer
            // body's own measurement there.
            x = self.propagate(x, t0, t1);
            if tv >= tl {
                Self::put_vehicle(&mut x, &self.vehicle.at(t1)?);
            } else {
                Self::put_load(&mut x, &load_now);
            }
            if slack {
                Self::hang_below(&mut x);
            }
        }
        let mut x_meas = x;
        let t_target = if self.cfg.predict {
            t_apply.clamp(t1, t1 + self.cfg.max_prediction)
        } else {
            t1
        };
        let mut x_pred = if t_target > t1 {
            self.propagate(x, t1, t_target)
        } else {
            x
        };
        if slack {
            Self::put_load(&mut x_meas, &load_now);
            Self::put_load(&mut x_pred, &load_now);
        }
        if !x_pred.iter().chain(x_meas.iter()).all(|c| c.is_finite()) {
            return None;
        }
        let vehicle_age = t_now - tv;
        let load_age = t_now - tl;
        let health = self.health_of(vehicle_age).max(self.health_of(load_age));
        let (omega, rates_source) = match self.rates {
            Some((tr, w)) if t_now - tr <= self.cfg.rates_max_age => (w, RatesSource::Attitude),
            _ => match self.command_index_at(t_target) {
                Some(i) => {
                    let u = self.command(Some(i));
                    (Vector3::new(u[0], u[1], u[2]), RatesSource::Command)
                }
                None => (Vector3::zeros(), RatesSource::None),
            },
        };
        Some(Estimate {
            x: x_pred,
            t: t_target,
            x_meas,
            t_meas: t1,
            omega,
            rates_source,
            health,
            vehicle_age,
            load_age,
            load_position: Vector3::from(load_now.pos),
            cable_taut: self.load.taut,
        })
    }
}
