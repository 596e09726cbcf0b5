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
//! With `load_source = "observer"` (or `model_filter`), the state comes instead from the
//! model-based observer of [`observer`]: an EKF on the 13 states, walked through the same
//! command history and fed every sample the tracks accept (the vehicle's only, when the
//! load is not tracked) and, with `accel_sigma` > 0, the autopilot's accelerometer
//! ([`Estimator::push_imu`]). The tracks still screen and gate. The estimate turns stale, with
//! an [`EstimateFault`] that says why (`slung fly`'s failsafe shows it), when the
//! observer's divergence test fails, when a tracked load keeps hanging nearer than l, and
//! when an untracked load's weight comes onto the vehicle lower at take-off than a cable
//! of length l allows (both: the configured cable length is wrong). Files: `types.rs`
//! (samples, verdicts, the estimate), `track.rs` (one body's track), `observer.rs` (the
//! EKF), `observe.rs` (the estimator's side of the EKF, its faults), this file (the
//! tracks and the prediction).
//!
//! Everything is pure: time is always an argument, never read from a clock. No update
//! allocates (fixed-size ring buffers).
//!
//! Units are SI. Frames: positions and the load velocity NED [m, m/s]; (u, v, w) FRD body
//! [m/s]; Euler angles ZYX (φ, θ, ψ) [rad] of eq. (1); body rates FRD [rad/s].
//!
//! Choice of the default differentiator: on the figure-eight with 200 Hz mocap and
//! σ = 1 mm (`cargo test --release --test suite estimator::velocity -- --nocapture`), the
//! constant-acceleration Kalman filter has a velocity RMS error of 2.1 cm/s (vehicle) and
//! 2.1 cm/s (load) with no measurable delay; the paper's 10-sample moving average has
//! 5.1 and 4.2 cm/s and lags by 25 ms; a 32-sample Savitzky–Golay fit has 2.6 and
//! 2.1 cm/s, no delay. The filter wins on accuracy, costs O(1) per sample, and supplies
//! the innovation covariance that the Mahalanobis gate needs (it gates in every mode, and
//! its covariance grows through a gap so the gate widens by itself).

pub mod attitude;
pub mod config;
pub mod filter;
mod observe;
pub mod observer;
mod track;
mod types;

pub use attitude::{euler_from_quaternion, quaternion_angle, quaternion_from_euler, Quaternion};
pub use config::{CableCheck, Differentiator, EstimatorConfig, LoadSource};
pub use observer::{Observer, ObserverNoise};
pub use types::{
    BodyStats, Estimate, EstimateFault, Health, ImuSample, Intake, LoadSample, ObserverStats,
    RatesSource, Stats, VehicleSample,
};

use crate::model::{self, idx, Input, Params, State};
use crate::validate::ConfigError;
use filter::Ring;
use nalgebra::Vector3;
use track::{dist, Extra, Post, Track};

/// Commands kept for the forward prediction.
const COMMANDS: usize = 128;
/// Weight of a new measurement in the transport-delay mean.
const DELAY_SMOOTHING: f64 = 0.02;
/// A load nearer the vehicle than l minus this hangs on a slack cable [m].
pub const SLACK_MARGIN_M: f64 = 0.05;
/// A load within this height of the ground (z = 0, NED) rests on it [m].
pub const RESTING_HEIGHT_M: f64 = 0.05;
/// The window over which a tracked load's gate rejections are counted [s].
pub const LOST_TRACK_WINDOW_S: f64 = 2.0;
/// A tracked load is lost when at least this many of its samples in the window were
/// rejected at the gate [-] …
pub const LOST_TRACK_MIN_REJECTED: u32 = 5;
/// … and at least this share of those gated [-] (a healthy track rejects only outliers:
/// none in the ArduCopter figure-eights, 5 % in the suite's worst outlier stream).
pub const LOST_TRACK_SHARE: f64 = 0.2;

/// The mocap estimator for vehicle and load. See the module documentation.
#[derive(Debug, Clone)]
pub struct Estimator {
    cfg: EstimatorConfig,
    /// `cfg` with the load's `position_sigma` ([`EstimatorConfig::for_load`]).
    load_cfg: EstimatorConfig,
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
    /// The model-based observer, once started (only with `cfg.uses_observer()`).
    obs: Option<Observer>,
    obs_stats: ObserverStats,
    /// A latched fault of the observer (its divergence test failed, or the untracked load
    /// lifted too low): the estimate stays stale until a reset.
    obs_fault: Option<EstimateFault>,
    /// A load sample newer than the observer, waiting for the vehicle (time [s], NED [m]).
    pending_load: Option<(f64, [f64; 3])>,
    /// The newest accelerometer samples (time [s], body x and y specific force [m/s²]);
    /// each is fused once a vehicle sample brings the observer past its time.
    imu: Ring<(f64, [f64; 2]), IMU_QUEUE>,
    /// Time of the last load sample that hung at cable length or rested on the ground
    /// (NEG_INFINITY before the first load sample) [s].
    load_plausible_at: f64,
    /// Distance between vehicle and load at the last load sample that was not so [m].
    load_implausible_m: f64,
    /// The take-off's lift-off watch (untracked load): see [`observe`].
    liftoff: observe::LiftoffWatch,
    /// The vehicle's newest mocap position while its estimate comes from elsewhere (the
    /// autopilot): time [s], NED [m] ([`Self::note_vehicle_mocap`]).
    vehicle_mocap: Option<(f64, [f64; 3])>,
}

/// A load sample and a vehicle mocap pose stamped this close together are of one mocap
/// frame [s].
pub const SAME_FRAME_S: f64 = 0.002;

/// Accelerometer samples kept for the observer between two vehicle samples [-] (at the
/// slowest vehicle rate, 30 Hz, an IMU up to 900 Hz).
const IMU_QUEUE: usize = 32;
/// An accelerometer sample older than the observer by at most this is fused at the
/// observer's time [s] (it arrived after a newer vehicle sample).
const IMU_LATE_S: f64 = 0.02;
/// The largest specific force an accelerometer sample may report [m/s²] (16 g: a
/// multirotor's IMU range); beyond it the sample is refused.
pub const MAX_SPECIFIC_FORCE: f64 = 16.0 * 9.80665;

/// Standard deviation of the vehicle's and the load's velocity when the observer starts [m/s].
const OBSERVER_INIT_VEL_SIGMA: f64 = 0.1;
/// Longest the observer is predicted between two vehicle samples; after a longer gap it
/// starts again [s].
const OBSERVER_MAX_WALK_S: f64 = 2.0;

impl Estimator {
    /// A new estimator; checks `cfg` (as section `estimator`) and `params` (as `model`).
    pub fn new(cfg: EstimatorConfig, params: Params) -> Result<Self, ConfigError> {
        cfg.validate("estimator")?;
        params.validate("model")?;
        Ok(Estimator {
            vehicle: Track::new(cfg.vehicle_jerk_psd),
            load: Track::new(cfg.load_jerk_psd),
            load_cfg: cfg.for_load(),
            cfg,
            params,
            commands: Ring::new((f64::NEG_INFINITY, Input::zeros())),
            rates: None,
            delay: None,
            commands_rejected: 0,
            intakes: 0,
            obs: None,
            obs_stats: ObserverStats::default(),
            obs_fault: None,
            pending_load: None,
            imu: Ring::new((f64::NEG_INFINITY, [0.0; 2])),
            load_plausible_at: f64::NEG_INFINITY,
            load_implausible_m: f64::NAN,
            liftoff: observe::LiftoffWatch::default(),
            vehicle_mocap: None,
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
            load_cfg: self.cfg.for_load(),
            cfg: self.cfg.clone(),
            params: self.params,
            commands: Ring::new((f64::NEG_INFINITY, Input::zeros())),
            rates: None,
            delay: None,
            commands_rejected: 0,
            intakes: self.intakes,
            obs: None,
            obs_stats: ObserverStats::default(),
            obs_fault: None,
            pending_load: None,
            imu: Ring::new((f64::NEG_INFINITY, [0.0; 2])),
            load_plausible_at: f64::NEG_INFINITY,
            load_implausible_m: f64::NAN,
            liftoff: observe::LiftoffWatch::default(),
            vehicle_mocap: None,
        };
    }

    /// How many samples have been offered so far (calls of [`Self::push_vehicle`],
    /// [`Self::push_load`] and [`Self::note_attitude_rates`], accepted or not; not reset by
    /// [`Self::reset`]). `fly` records it with every tick so that `slung replay` can feed a
    /// re-run estimator exactly the samples the controller's estimate had seen.
    pub fn intakes(&self) -> u64 {
        self.intakes
    }

    /// The ages at `t_now` of the newest accepted vehicle and load samples [s], as every
    /// [`Estimate`] reports them (`vehicle_age`, `load_age`; without a load measurement,
    /// `load_source = "observer"`, the load's is the vehicle's): `∞` for a body never
    /// initialised. Also for a tick without an estimate, to tell stale samples from fresh
    /// ones that gave no finite state.
    pub fn sample_ages(&self, t_now: f64) -> (f64, f64) {
        // Saturated to ±f64::MAX: far apart near the ends of the f64 range, the difference
        // of two finite times overflows to an infinity (found by the estimator fuzz target
        // in CI: t_now ≈ −1.8e308 against a load sample at 1.8e308 gave an age of −inf).
        let age = |t: f64| {
            if t.is_finite() {
                (t_now - t).clamp(-f64::MAX, f64::MAX)
            } else {
                f64::INFINITY
            }
        };
        let vehicle = age(self.vehicle.last_accepted);
        let load = if self.cfg.load_source == LoadSource::Observer {
            vehicle
        } else {
            age(self.load.last_accepted)
        };
        (vehicle, load)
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
        let ok = plausible(&pos) && euler_from_quaternion(&s.quaternion).is_some();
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
        let verdict = self
            .vehicle
            .intake(&self.cfg, l, t, pos, q, Extra::Attitude);
        if let (true, Some(v)) = (verdict.is_accepted(), s.velocity) {
            if self.vehicle.fuse_velocity(
                t,
                &[v.x, v.y, v.z],
                self.cfg.vehicle_velocity_sigma,
                &self.cfg,
            ) {
                self.vehicle.stats.velocities += 1;
            }
        }
        if verdict.is_accepted() && self.cfg.uses_observer() {
            self.observe_vehicle(t, verdict == Intake::Initialised);
        }
        verdict
    }

    /// Feed one accelerometer sample (the autopilot's IMU). Fused by the observer
    /// (`load_source` "observer" or "payload", `accel_sigma` > 0) once a vehicle sample
    /// brings it past the sample's time, and otherwise [`Intake::Ignored`]. Refused: a
    /// non-finite or out-of-range specific force (beyond [`MAX_SPECIFIC_FORCE`]), a time
    /// refused as for the mocap, or one not after the newest such sample.
    pub fn push_imu(&mut self, s: &ImuSample) -> Intake {
        self.intakes += 1;
        let f = s.specific_force;
        if !f
            .iter()
            .all(|c| c.is_finite() && c.abs() <= MAX_SPECIFIC_FORCE)
        {
            return Intake::RejectedNonFinite;
        }
        if !self.cfg.uses_observer() || self.cfg.accel_sigma == 0.0 {
            return Intake::Ignored;
        }
        let t = match self.sample_time(s.t_stamp, s.t_arrival) {
            Ok(t) => t,
            Err(why) => return why,
        };
        if let Some((tn, _)) = self.imu.back(0) {
            if t <= *tn {
                return if t == *tn {
                    Intake::Duplicate
                } else {
                    Intake::OutOfOrder
                };
            }
        }
        self.imu.push((t, [f.x, f.y]));
        if let Some(mut o) = self.obs.take_if(|o| t <= o.t) {
            // Older than the newest vehicle sample: fused at the observer's time if at
            // most IMU_LATE_S older (the swing's pull changes by well under a percent in
            // that time at its ~0.5 Hz), else not.
            let fused = o.t - t <= IMU_LATE_S && self.fuse_accel(&mut o, t, &[f.x, f.y]);
            self.obs = Some(o);
            if !fused {
                self.obs_stats.out_of_sequence += 1;
                return Intake::OutOfOrder;
            }
        }
        Intake::Accepted
    }

    /// Note the vehicle's own mocap pose while the vehicle's estimate comes from elsewhere
    /// (`vehicle_source = "autopilot"`; not an intake, and not fused). A load sample of the
    /// same mocap frame (stamped within [`SAME_FRAME_S`]) is then taken relative to it and
    /// placed on the vehicle's tracked position: the load's offset from the vehicle, which
    /// the cable check and the swing estimate rest on, comes from one sensor, not from the
    /// difference of the mocap's load and the autopilot's vehicle (whose estimate wanders
    /// by centimetres about the mocap's).
    pub fn note_vehicle_mocap(&mut self, s: &VehicleSample) {
        let pos = [s.position.x, s.position.y, s.position.z];
        if plausible(&pos) {
            if let Ok(t) = self.sample_time(s.t_stamp, s.t_arrival) {
                self.vehicle_mocap = Some((t, pos));
            }
        }
    }

    /// Feed one load sample.
    pub fn push_load(&mut self, s: &LoadSample) -> Intake {
        self.intakes += 1;
        let pos = [s.position.x, s.position.y, s.position.z];
        let t = if plausible(&pos) {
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
        if self.cfg.load_source == LoadSource::Observer {
            return Intake::Ignored;
        }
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
        // Of the vehicle's own mocap frame: relative to the vehicle's mocap pose.
        let pos = match (vehicle, self.vehicle_mocap) {
            (Some(v), Some((tm, m))) if (t - tm).abs() <= SAME_FRAME_S => {
                [0, 1, 2].map(|i| v[i] + pos[i] - m[i])
            }
            _ => pos,
        };
        let l = self.params.cable_length;
        let verdict = self.load.intake(
            &self.load_cfg,
            l,
            t,
            pos,
            [1.0, 0.0, 0.0, 0.0],
            Extra::Cable(vehicle),
        );
        if verdict.is_accepted() {
            self.note_load_geometry(t, &pos, vehicle);
            if self.cfg.uses_observer() {
                self.observe_load(t);
            }
        }
        verdict
    }

    /// Whether the accepted load sample at `t` is where a load on a cable of length l can
    /// be: at cable length (± `cable_tolerance`), resting on the ground, or below a vehicle
    /// too low for it to hang. A load that stays nearer than l while airborne for
    /// `max_slack_s` means the configured l is wrong (see [`Self::cable_mismatch`]).
    fn note_load_geometry(&mut self, t: f64, pos: &[f64; 3], vehicle: Option<[f64; 3]>) {
        let l = self.params.cable_length;
        let plausible = match vehicle {
            None => true,
            Some(r) => {
                (dist(&r, pos) - l).abs() <= self.cfg.cable_tolerance
                    || -pos[2] < RESTING_HEIGHT_M
                    || -r[2] < l + RESTING_HEIGHT_M
            }
        };
        if plausible || self.load_plausible_at == f64::NEG_INFINITY {
            self.load_plausible_at = t;
        } else if let Some(r) = vehicle {
            self.load_implausible_m = dist(&r, pos);
        }
    }

    /// The tracked load's samples have fallen outside its track's gate too often in the
    /// last [`LOST_TRACK_WINDOW_S`] at `t` [s] ([`EstimateFault::LoadTrackLost`]).
    pub fn load_track_lost(&self, t: f64) -> Option<EstimateFault> {
        if self.cfg.load_source != LoadSource::Mocap {
            return None;
        }
        let (rejected, samples) = self.load.gate_rejections(t, LOST_TRACK_WINDOW_S);
        (rejected >= LOST_TRACK_MIN_REJECTED
            && rejected as f64 >= LOST_TRACK_SHARE * samples as f64)
            .then_some(EstimateFault::LoadTrackLost {
                rejected,
                samples,
                seconds: LOST_TRACK_WINDOW_S,
            })
    }

    /// The load, tracked, has hung nearer the vehicle than the configured cable length l,
    /// off the ground, for longer than `max_slack_s` at `t` [s]: l is wrong (or the cable
    /// caught). The estimate is then stale, the failsafe's cue.
    pub fn cable_mismatch(&self, t: f64) -> Option<EstimateFault> {
        let seconds = self.load.last_accepted - self.load_plausible_at;
        (self.cfg.load_source != LoadSource::Observer
            && seconds > self.cfg.max_slack_s
            && t >= self.load.last_accepted)
            .then_some(EstimateFault::TrackedCableShort {
                distance_m: self.load_implausible_m,
                cable_length_m: self.params.cable_length,
                seconds,
            })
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
            observer: ObserverStats {
                nis_mean: self.obs.as_ref().map_or(0.0, |o| o.nis_mean),
                ..self.obs_stats
            },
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
    /// regression test in tests/suite/estimator_fuzz.rs). `s` starts at 0 and keeps full
    /// resolution over the span, which is at most 2 · `max_prediction`. Absolute time is
    /// only used to find the command acting at `t_from + s`.
    fn propagate(&self, x: State, t_from: f64, t_to: f64) -> State {
        self.propagate_ext(x, &Vector3::zeros(), t_from, t_to)
    }

    /// [`Self::propagate`] under the external acceleration `d` of the vehicle, NED [m/s²].
    fn propagate_ext(&self, mut x: State, d: &Vector3<f64>, t_from: f64, t_to: f64) -> State {
        self.walk(t_from, t_to, |u, h| {
            x = model::rk4_ext(&self.params, &x, u, d, h)
        });
        x[idx::PSI] = attitude::wrap_angle(x[idx::PSI]);
        x
    }

    /// The sub-steps of [`Self::propagate`]: `step(u, h)` for each piece of [t_from,
    /// t_to] under one command, each at most `predict_step` long.
    fn walk(&self, t_from: f64, t_to: f64, mut step: impl FnMut(&Input, f64)) {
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
            step(&u, h);
            s += h;
        }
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

    /// The health of an estimate at `t_now` [s] whose newest samples are `vehicle_age` and
    /// `load_age` old [s], and the fault that makes it stale whatever the ages: `fault`
    /// (the observer's), else a tracked load hanging short ([`Self::cable_mismatch`]).
    fn health_and_fault(
        &self,
        t_now: f64,
        vehicle_age: f64,
        load_age: f64,
        fault: Option<EstimateFault>,
    ) -> (Health, Option<EstimateFault>) {
        let fault = fault
            .or_else(|| self.cable_mismatch(t_now))
            .or_else(|| self.load_track_lost(t_now));
        let health = match fault {
            Some(_) => Health::Stale,
            None => self.health_of(vehicle_age).max(self.health_of(load_age)),
        };
        (health, fault)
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
    /// initialised, or for non-finite times. Never returns a non-finite state: where the
    /// coupled model's prediction is not finite, each body's own track instead
    /// ([`Estimate::model_fallback`]).
    pub fn estimate(&self, t_now: f64, t_apply: f64) -> Option<Estimate> {
        if !t_now.is_finite() || !t_apply.is_finite() {
            return None;
        }
        if self.cfg.uses_observer() {
            return self.estimate_observer(self.obs.as_ref()?, t_now, t_apply);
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
        let t_target = self.target_time(t1, t_apply);
        let mut x_pred = if t_target > t1 {
            self.propagate(x, t1, t_target)
        } else {
            x
        };
        if slack {
            Self::put_load(&mut x_meas, &load_now);
            Self::put_load(&mut x_pred, &load_now);
        }
        let (vehicle_age, load_age) = self.sample_ages(t_now);
        let (mut health, fault) = self.health_and_fault(t_now, vehicle_age, load_age, None);
        let finite = |x: &State| x.iter().all(|c| c.is_finite());
        let model_fallback = !(finite(&x_pred) && finite(&x_meas));
        if model_fallback {
            // The coupled model blew up from these two states (a load far out on its
            // swing, where eq. 15 divides by Δ_z → 0, or a body's velocity far off just
            // after a re-initialisation): each body on its own track instead, as the
            // paper's filtered differentiation has it, and never better than Coasting.
            (x_meas, x_pred) = self.tracks_alone(t1, t_target, slack)?;
            health = health.max(Health::Coasting);
        }
        let (omega, rates_source) = self.rates_at(t_now, t_target);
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
            load_covariance: None,
            disturbance: None,
            fault,
            model_fallback,
        })
    }

    /// Each body's own track at `t1` and at `t_target` [s], without the coupled model (the
    /// load below the vehicle while the cable is `slack`, as [`Self::hang_below`]): the
    /// states `(x_meas, x_pred)` of an estimate whose model prediction is not finite.
    /// `None` if the tracks are not finite either.
    fn tracks_alone(&self, t1: f64, t_target: f64, slack: bool) -> Option<(State, State)> {
        let at = |t: f64| -> Option<State> {
            let mut x = State::zeros();
            Self::put_vehicle(&mut x, &self.vehicle.at(t)?);
            Self::put_load(&mut x, &self.load.at(t)?);
            if slack {
                Self::hang_below(&mut x);
            }
            x.iter().all(|c| c.is_finite()).then_some(x)
        };
        Some((at(t1)?, at(t_target)?))
    }

    /// The time of a forward-predicted estimate from a state at `t1` for a command applied
    /// at `t_apply`: `t_apply` within [t1, t1 + max_prediction], or `t1` without prediction.
    fn target_time(&self, t1: f64, t_apply: f64) -> f64 {
        if self.cfg.predict {
            t_apply.clamp(t1, t1 + self.cfg.max_prediction)
        } else {
            t1
        }
    }

    /// The body rates for an estimate at `t_target` queried at `t_now`.
    fn rates_at(&self, t_now: f64, t_target: f64) -> (Vector3<f64>, RatesSource) {
        match self.rates {
            Some((tr, w)) if t_now - tr <= self.cfg.rates_max_age => (w, RatesSource::Attitude),
            _ => match self.command_index_at(t_target) {
                Some(i) => {
                    let u = self.command(Some(i));
                    (Vector3::new(u[0], u[1], u[2]), RatesSource::Command)
                }
                None => (Vector3::zeros(), RatesSource::None),
            },
        }
    }
}

/// The largest |coordinate| of a position the estimator takes [m]: no mocap volume or
/// autopilot's local frame reaches 100 km, and a coordinate near f64::MAX is finite but
/// overflows the first sum it enters (the load placed a cable length from it; found by the
/// estimator fuzz target: a vehicle at x = f64::MAX gave an infinite load position).
pub const MAX_POSITION_M: f64 = 1.0e5;

/// A position [m] the estimator can use: finite and within ±[`MAX_POSITION_M`] per axis.
fn plausible(pos: &[f64; 3]) -> bool {
    pos.iter()
        .all(|c| c.is_finite() && c.abs() <= MAX_POSITION_M)
}
