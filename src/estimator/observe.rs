//! How the [`Estimator`] drives its model-based observer ([`super::observer`]): starting
//! it from the tracks, walking it through the command history to each accepted sample,
//! fusing the samples, deciding when the load rests on the ground (the cable slack), the
//! faults that turn the estimate stale (the divergence test, the load lifted too low), and
//! the estimate built from it. The pure filter is in `observer.rs`; this file is the
//! estimator's side of it.
//!
//! Units are SI. Frames: positions and the load velocity NED [m, m/s]; (u, v, w) FRD body
//! [m/s]; Euler angles ZYX [rad].

use super::observer::D;
use super::*;

impl Estimator {
    /// Whether the observer runs without a load measurement.
    fn observer_only(&self) -> bool {
        self.cfg.load_source == LoadSource::Observer
    }

    /// A hanging load is impossible: the vehicle is less than l above the ground (plus
    /// [`RESTING_HEIGHT_M`]), so the load rests on it (observer without a load measurement).
    fn load_must_rest(&self, x: &State) -> bool {
        -x[idx::Z] < self.params.cable_length + RESTING_HEIGHT_M
    }

    /// Start the observer at `t` from the tracks: the vehicle as measured, the load as
    /// measured or, without a load measurement, hanging below the vehicle.
    fn start_observer(&mut self, t: f64) {
        let Some(v) = self.vehicle.at(t) else { return };
        let load = if self.observer_only() {
            None
        } else if self.load.initialised {
            match self.load.at(t) {
                Some(l) => Some(l),
                None => return,
            }
        } else {
            return;
        };
        let mut x = State::zeros();
        Self::put_vehicle(&mut x, &v);
        let c = &self.cfg;
        let mut sigma = State::zeros();
        for i in [idx::X, idx::Y, idx::Z, idx::XL, idx::YL] {
            sigma[i] = c.position_sigma;
        }
        for i in [idx::U, idx::V, idx::W, idx::UL, idx::VL] {
            sigma[i] = OBSERVER_INIT_VEL_SIGMA;
        }
        for i in [idx::PHI, idx::THETA, idx::PSI] {
            sigma[i] = c.attitude_sigma;
        }
        let sd = c.observer_disturbance_sigma;
        let mut o = match load {
            Some(l) => {
                Self::put_load(&mut x, &l);
                Observer::new(t, x, &sigma, sd)
            }
            None => {
                let mut o = Observer::new(t, x, &sigma, sd);
                let s = c.observer_init_load_sigma;
                o.hang_load_below(s, s * self.params.swing_frequency());
                o
            }
        };
        self.settle_load(&mut o, t);
        self.obs = Some(o);
        self.obs_stats.starts += 1;
    }

    /// The standard deviations [m, m/s] of a load carried below the vehicle while it rests:
    /// measured, the next taut sample corrects it; unmeasured, it may lie anywhere the
    /// cable reaches when it lifts (`observer_liftoff_load_sigma`, swinging at the
    /// pendulum's frequency).
    fn resting_sigma(&self) -> (f64, f64) {
        if self.observer_only() {
            let s = self.cfg.observer_liftoff_load_sigma;
            (s, s * self.params.swing_frequency())
        } else {
            (self.cfg.position_sigma, OBSERVER_INIT_VEL_SIGMA)
        }
    }

    /// Tell the observer whether the load rests at `t` and, if it does, carry it below the
    /// vehicle. Returns whether it rests.
    fn settle_load(&self, o: &mut Observer, t: f64) -> bool {
        o.set_load_resting(
            self.slack_for_observer(&o.x, t),
            self.cfg.observer_disturbance_sigma,
        );
        if o.load_resting {
            let (sp, sv) = self.resting_sigma();
            o.hang_load_below(sp, sv);
        }
        o.load_resting
    }

    /// Whether the cable is slack at `t` for the observer's state `x`: from the load's
    /// measurement where there is one, else from the vehicle's height.
    fn slack_for_observer(&self, x: &State, t: f64) -> bool {
        if self.observer_only() {
            return self.load_must_rest(x);
        }
        match self.load.at(t) {
            Some(l) => self.slack(x, &l),
            None => false,
        }
    }

    /// Bring the observer to `t` [s] through the command history. False (and counted) when
    /// `t` is before the observer's time.
    fn observer_to(&mut self, o: &mut Observer, t: f64) -> bool {
        if t < o.t - 1e-9 {
            self.obs_stats.out_of_sequence += 1;
            return false;
        }
        if t > o.t {
            let noise = self.cfg.observer_noise();
            let p = self.params;
            self.walk(o.t, t, |u, h| {
                o.step(&p, u, h, &noise);
                o.stand_on_ground();
            });
            o.t = t;
        }
        true
    }

    /// Fuse the vehicle sample just accepted at `t` (`initialised`: its track restarted).
    pub(super) fn observe_vehicle(&mut self, t: f64, initialised: bool) {
        let Some(mut o) = self.obs.take() else {
            self.start_observer(t);
            return;
        };
        // The vehicle's track restarted (lost, or a long gap): its new samples need not
        // agree with the observer's prediction, so the observer starts again too. So it
        // does after more than OBSERVER_MAX_WALK_S without a vehicle sample (the track
        // restarts after `reinit_after_gap` already), which bounds every walk of the
        // observer below to OBSERVER_MAX_WALK_S / predict_step steps, whatever the config.
        if initialised || t - o.t > OBSERVER_MAX_WALK_S {
            self.start_observer(t);
            return;
        }
        // The accelerometer's samples up to the next measurement, in time order.
        let t_next = self.pending_load.map_or(t, |p| p.0.min(t));
        self.fuse_imu(&mut o, t_next);
        if let Some((tl, pl)) = self.pending_load.take_if(|p| p.0 <= t) {
            self.obs = Some(o);
            self.fuse_load(tl, pl);
            let Some(next) = self.obs.take() else {
                self.start_observer(t);
                return;
            };
            o = next;
        }
        self.fuse_imu(&mut o, t);
        if self.observer_to(&mut o, t) {
            let noise = self.cfg.observer_noise();
            // The test runs while the load hangs: on the ground and while the load rests
            // (the model knows neither), it starts again.
            let hanging = !self.slack_for_observer(&o.x, t);
            o.update_vehicle(
                &self.vehicle.last_pos,
                &self.vehicle.euler,
                &noise,
                self.cfg.observer_nis_window_s,
                hanging,
            );
            self.obs_stats.vehicle_updates += 1;
            self.settle_load(&mut o, t);
            let window = self.cfg.observer_nis_window_s;
            if o.tested(window) {
                self.obs_stats.nis_mean_max = self.obs_stats.nis_mean_max.max(o.nis_mean);
                self.obs_stats.bias_max = self.obs_stats.bias_max.max(o.bias_score());
            }
            self.obs_stats.disturbance_max = self.obs_stats.disturbance_max.max(o.d.norm());
            if self.obs_fault.is_none()
                && (o.diverged(
                    self.cfg.observer_nis_limit,
                    self.cfg.observer_bias_limit,
                    window,
                ) || (hanging && o.d.norm() > self.cfg.observer_max_disturbance))
            {
                self.obs_fault = Some(EstimateFault::ObserverDiverged {
                    nis_mean: o.nis_mean,
                    bias: o.bias_score(),
                    disturbance: o.d.norm(),
                });
                self.obs_stats.divergences += 1;
            }
            if self.observer_only() && self.obs_fault.is_none() {
                self.obs_fault = self.liftoff.watch(&self.params, &o);
            }
        }
        if o.is_sane() {
            self.obs = Some(o);
        } else {
            // Non-finite: count it as a divergence and start again from the tracks.
            self.observer_not_finite();
            self.start_observer(t);
        }
    }

    /// Fuse the accelerometer samples after the observer's time and up to `t` [s], oldest
    /// first, each under the command acting at its time ([`Observer::update_accel`]).
    fn fuse_imu(&mut self, o: &mut Observer, t: f64) {
        if self.cfg.accel_sigma == 0.0 {
            return;
        }
        for i in (0..self.imu.len()).rev() {
            let Some(&(ti, f)) = self.imu.back(i) else {
                continue;
            };
            if ti <= o.t || ti > t || !self.observer_to(o, ti) {
                continue;
            }
            self.fuse_accel(o, ti, &f);
        }
    }

    /// Fuse the body x, y specific force `f` [m/s²] measured at `t` [s] at the observer's
    /// time, under the command acting at `t`. Whether it was fused.
    pub(super) fn fuse_accel(&mut self, o: &mut Observer, t: f64, f: &[f64; 2]) -> bool {
        let u = self.command(self.command_index_at(t));
        let Some(nis) = o.update_accel(&self.params, &u, f, self.cfg.accel_sigma) else {
            return false;
        };
        let s = &mut self.obs_stats;
        s.accel_updates += 1;
        s.accel_nis_mean += (nis / 2.0 - s.accel_nis_mean) / s.accel_updates as f64;
        true
    }

    /// Fuse the load sample just accepted at `t` (load measured by mocap).
    pub(super) fn observe_load(&mut self, t: f64) {
        let pos = self.load.last_pos;
        let Some(o) = self.obs.as_ref() else {
            // The observer starts on a vehicle sample, once the load is known.
            return;
        };
        if t > o.t + 1e-9 {
            // Newer than the newest vehicle sample (an unstamped payload sample dated by
            // its arrival, say): fused once a vehicle sample reaches its time, so that the
            // vehicle's samples stay in order.
            self.pending_load = Some((t, pos));
            return;
        }
        self.fuse_load(t, pos);
    }

    /// Fuse the load position `pos` (NED [m]) measured at `t` [s] ≤ the observer's time
    /// (or equal to it after [`Self::observer_to`]).
    fn fuse_load(&mut self, t: f64, pos: [f64; 3]) {
        let Some(mut o) = self.obs.take() else { return };
        // A resting load is carried below the vehicle, not fused.
        if self.observer_to(&mut o, t) && !self.settle_load(&mut o, t) {
            let noise = self.load_cfg.observer_noise();
            o.update_load(&self.params, &pos, &noise);
            self.obs_stats.load_updates += 1;
        }
        if o.is_sane() {
            self.obs = Some(o);
        } else {
            self.observer_not_finite();
        }
    }

    /// [`Self::estimate`] from the model-based observer: its state at its time (the
    /// newest fused sample), forward-predicted like the tracks' state.
    pub(super) fn estimate_observer(
        &self,
        o: &Observer,
        t_now: f64,
        t_apply: f64,
    ) -> Option<Estimate> {
        let t1 = o.t;
        let mut x = o.x;
        let load_now = if self.observer_only() {
            None
        } else {
            Some(self.load.at(t1)?)
        };
        let slack = match &load_now {
            Some(l) => self.slack(&x, l),
            None => self.load_must_rest(&x),
        };
        if slack {
            Self::hang_below(&mut x);
        }
        let mut x_meas = x;
        let t_target = self.target_time(t1, t_apply);
        let a_ext = o.external_acceleration(&self.params, slack);
        let mut x_pred = if t_target > t1 {
            self.propagate_ext(x, &a_ext, t1, t_target)
        } else {
            x
        };
        if let (true, Some(l)) = (slack, &load_now) {
            Self::put_load(&mut x_meas, l);
            Self::put_load(&mut x_pred, l);
        }
        if !x_pred.iter().chain(x_meas.iter()).all(|c| c.is_finite()) {
            return None;
        }
        let (vehicle_age, load_age) = self.sample_ages(t_now);
        let (health, fault) = self.health_and_fault(t_now, vehicle_age, load_age, self.obs_fault);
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
            load_position: match &load_now {
                Some(l) => Vector3::from(l.pos),
                None => model::load_position(&self.params, &x_meas),
            },
            cable_taut: match load_now {
                Some(_) => self.load.taut,
                None => !slack,
            },
            load_covariance: Some(o.load_covariance()),
            disturbance: Some(o.d),
            fault,
            model_fallback: false,
        })
    }

    /// The observer's state or covariance went non-finite: a divergence.
    fn observer_not_finite(&mut self) {
        self.obs_fault
            .get_or_insert(EstimateFault::ObserverDiverged {
                nis_mean: f64::NAN,
                bias: f64::NAN,
                disturbance: f64::NAN,
            });
        self.obs_stats.divergences += 1;
    }

    /// Whether the observer's divergence test has failed (the estimate is stale until
    /// [`Self::reset`]).
    pub fn observer_diverged(&self) -> bool {
        matches!(self.obs_fault, Some(EstimateFault::ObserverDiverged { .. }))
    }
}

/// Top of the climb's reference band, where the watch learns d_z with the load still
/// resting, as a fraction of the configured cable length l [-].
const LIFTOFF_REFERENCE_TOP: f64 = 0.4;
/// Lowest height at which the load may lift, as a fraction of l [-]: a load resting
/// r = l √(1 − 0.9²) = 0.44 l beside the vehicle lifts at 0.9 l.
pub const LIFTOFF_MIN_HEIGHT_RATIO: f64 = 0.9;
/// How long d_z must stay above the reference by half the load's weight [s].
const LIFTOFF_SUSTAIN_S: f64 = 0.2;
/// The smallest half-weight m_L g / (2 m_F) the watch looks for [m/s²]: a lighter load
/// (m_L below about a tenth of m_F) is lost in d_z's noise, and is not watched.
pub const LIFTOFF_MIN_HALF_WEIGHT: f64 = 0.5;
/// The rise must also be this many of d_z's own standard deviations [-].
const LIFTOFF_SIGMAS: f64 = 3.0;
/// How long after the observer hangs the load the watch looks for its weight missing [s].
const LIFTOFF_LATE_WINDOW_S: f64 = 2.0;

/// The take-off's lift-off watch, for a load that nothing tracks (`load_source =
/// "observer"`), where only the vehicle's motion can tell the cable's length.
///
/// While the load rests on the ground the ground carries its weight; the cable takes it
/// when the vehicle is l √(1 − (r/l)²) above the ground (r: how far beside the vehicle the
/// load rests). The observer believes the load rests until the vehicle is l + 5 cm up, so
/// a weight that comes on earlier shows in its disturbance estimate d_z as an unexplained
/// downward acceleration of m_L g / m_F (eq. 20 with the cable taut). The watch arms
/// with the vehicle on the ground, learns d_z's level over the climb below
/// [`LIFTOFF_REFERENCE_TOP`] l (a thrust gain or mass error is there too), and from there
/// to [`LIFTOFF_MIN_HEIGHT_RATIO`] l reports [`EstimateFault::LiftedTooLow`] once d_z
/// has stood more than m_L g / (2 m_F), and [`LIFTOFF_SIGMAS`] of its own standard
/// deviation, above that level for [`LIFTOFF_SUSTAIN_S`].
///
/// The other way round, a cable longer than the config's: once the climb has passed that
/// band, the observer hangs the load at l + 5 cm, and a weight that has not come on by
/// then shows as d_z standing the same amount *below* the level (the model pulls the
/// vehicle down with a weight the cable does not carry yet). Within
/// [`LIFTOFF_LATE_WINDOW_S`] of that, the same test with the sign turned reports
/// [`EstimateFault::LiftedTooHigh`]. The observer resets d_z's variance when it hangs the
/// load, so the 3 σ floor holds the test off for its first quarter second. Seen in `slung
/// demo --lockstep`, the load not tracked, on the SITL's 1.0 m cable: with l = 0.7 m
/// configured, d_z stood 1.8–1.9 m/s² (the full m_L g / m_F = 1.96) below the level from
/// 0.78 to 0.96 m; with l = 1.0 m its lowest was 0.07 m/s² below it. l = 0.7, 0.75 and
/// 0.8 m are caught; 0.85 and 0.9 m are not (the real load lifts before the test can
/// fire).
///
/// Not caught here: a cable shorter than 0.4 l, a flight that starts in the air, and a
/// load whose half-weight is under [`LIFTOFF_MIN_HALF_WEIGHT`] (on PX4's SIH with a 0.05 kg
/// load, 0.26 m/s², d_z on EKF2's pose wandered by ±1 m/s² in the climb).
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct LiftoffWatch {
    /// The vehicle stood on the ground with the load resting: a take-off is watched.
    armed: bool,
    /// Sum of d_z over the reference band [m/s²], and the number of updates in it.
    reference_sum: f64,
    reference_n: u32,
    /// Time [s] and height [m] at which d_z rose above the reference (fell below it, once
    /// the load hangs), while it stays so.
    rise: Option<(f64, f64)>,
    /// The climb passed the band below [`LIFTOFF_MIN_HEIGHT_RATIO`] l with the weight
    /// watched: the observer's hanging of the load is watched next.
    passed: bool,
    /// When [s] the observer hung the load, while its weight is watched for.
    hung_at: Option<f64>,
}

impl LiftoffWatch {
    /// One vehicle update of the observer `o` (the model's l and masses from `p`).
    pub(super) fn watch(&mut self, p: &Params, o: &Observer) -> Option<EstimateFault> {
        let h = -o.x[idx::Z];
        let l = p.cable_length;
        if !o.load_resting {
            // The observer's load hangs: the take-off is over (or this is no take-off),
            // but for the watch of a weight that has not come on yet.
            self.armed = false;
            return self.watch_hung(p, o, h);
        }
        if h < RESTING_HEIGHT_M {
            *self = LiftoffWatch {
                armed: true,
                ..Default::default()
            };
            return None;
        }
        if !self.armed {
            return None;
        }
        if h < LIFTOFF_REFERENCE_TOP * l {
            self.reference_sum += o.d.z;
            self.reference_n = self.reference_n.saturating_add(1);
            return None;
        }
        let half_weight = Self::half_weight(p);
        if self.reference_n == 0 || half_weight < LIFTOFF_MIN_HALF_WEIGHT {
            self.armed = false;
            return None;
        }
        if h > LIFTOFF_MIN_HEIGHT_RATIO * l {
            self.armed = false;
            self.passed = true;
            self.rise = None;
            return None;
        }
        let (off, threshold) = self.excursion(o, half_weight);
        let (_, h0) = self.sustained(off > threshold, o.t, h)?;
        self.armed = false;
        Some(EstimateFault::LiftedTooLow {
            height_m: h0,
            cable_length_m: l,
        })
    }

    /// m_L g / (2 m_F): half the load's weight as an acceleration of the vehicle [m/s²].
    fn half_weight(p: &Params) -> f64 {
        0.5 * p.m_l * p.g / p.m_f
    }

    /// d_z's offset from the level learned over the climb, and the offset that counts:
    /// half the load's weight, or [`LIFTOFF_SIGMAS`] of d_z's own standard deviation if
    /// larger [m/s²].
    fn excursion(&self, o: &Observer, half_weight: f64) -> (f64, f64) {
        let level = self.reference_sum / f64::from(self.reference_n);
        let sigma = o.p[(D, D)].max(0.0).sqrt();
        (o.d.z - level, half_weight.max(LIFTOFF_SIGMAS * sigma))
    }

    /// Whether an excursion (`beyond` at time `t` [s], height `h` [m]) has lasted
    /// [`LIFTOFF_SUSTAIN_S`]: then the time and height at which it began.
    fn sustained(&mut self, beyond: bool, t: f64, h: f64) -> Option<(f64, f64)> {
        if !beyond {
            self.rise = None;
            return None;
        }
        let start = *self.rise.get_or_insert((t, h));
        (t - start.0 >= LIFTOFF_SUSTAIN_S).then_some(start)
    }

    /// One vehicle update of `o` at height `h` [m] with the observer's load hanging: within
    /// [`LIFTOFF_LATE_WINDOW_S`] of its hanging after a watched climb, d_z standing half the
    /// load's weight (and 3 σ) below the climb's level for [`LIFTOFF_SUSTAIN_S`] is a
    /// weight that has not come on: [`EstimateFault::LiftedTooHigh`].
    fn watch_hung(&mut self, p: &Params, o: &Observer, h: f64) -> Option<EstimateFault> {
        if std::mem::take(&mut self.passed) {
            self.hung_at = Some(o.t);
        }
        if o.t - self.hung_at? > LIFTOFF_LATE_WINDOW_S {
            self.hung_at = None;
            return None;
        }
        // `passed` is set only after a learned level and a watched weight.
        let (off, threshold) = self.excursion(o, Self::half_weight(p));
        self.sustained(-off > threshold, o.t, h)?;
        self.hung_at = None;
        Some(EstimateFault::LiftedTooHigh {
            height_m: h,
            cable_length_m: p.cable_length,
        })
    }
}
