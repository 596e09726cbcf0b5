//! One body's mocap track (vehicle or load): time screening (duplicates, out of order),
//! the Mahalanobis, attitude and cable-length gates, the differentiator of
//! [`super::Differentiator`], loss and re-initialisation from mutually consistent samples,
//! and the history of posteriors that lets the other body be evaluated at a sample's time.
//!
//! Units are SI; positions and velocities NED [m, m/s]; Euler angles ZYX [rad].

use super::attitude::{euler_from_quaternion, quaternion_angle, Quaternion};
use super::config::{CableCheck, Differentiator, EstimatorConfig, MAX_INIT_SAMPLES};
use super::filter::{self, CaKalman, MovingAverage, Ring};
use super::types::{BodyStats, Intake};

/// Two stamps closer than this are duplicates [s].
const DUPLICATE_EPS: f64 = 1e-6;
/// Posteriors kept per body for evaluating a body at an earlier time.
const HISTORY: usize = 128;
/// Recent stamps remembered for duplicate detection.
const SEEN: usize = 8;
/// Gate verdicts remembered for [`Track::gate_rejections`].
pub(super) const VERDICTS: usize = 128;
/// Standard deviation of the acceleration at (re)initialisation [m/s²].
const INIT_ACCEL_SIGMA: f64 = 10.0;
/// Beyond this extrapolation a body is extrapolated at constant velocity, not acceleration [s].
const CA_EXTRAPOLATION_MAX: f64 = 0.05;

/// A body's filtered state at one time.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct Post {
    pub(super) t: f64,
    pub(super) pos: [f64; 3],
    pub(super) vel: [f64; 3],
    pub(super) acc: [f64; 3],
    pub(super) euler: [f64; 3],
}

/// An initialisation candidate.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct Cand {
    pub(super) t: f64,
    pub(super) pos: [f64; 3],
    pub(super) quat: Quaternion,
}

/// The extra check a body's sample must pass besides the Mahalanobis gate.
#[derive(Debug, Clone, Copy)]
pub(super) enum Extra {
    /// Vehicle: bound on the attitude change.
    Attitude,
    /// Load: the cable-length check against the vehicle position at the sample's time.
    Cable(Option<[f64; 3]>),
}

#[derive(Debug, Clone)]
pub(super) struct Track {
    pub(super) q_jerk: f64,
    pub(super) kf: CaKalman,
    pub(super) ma: MovingAverage,
    pub(super) tracking: bool,
    pub(super) initialised: bool,
    pub(super) rejections_in_row: u32,
    pub(super) cand: Ring<Cand, MAX_INIT_SAMPLES>,
    pub(super) last_seen: f64,
    pub(super) seen: Ring<f64, SEEN>,
    pub(super) last_accepted: f64,
    pub(super) last_pos: [f64; 3],
    pub(super) history: Ring<Post, HISTORY>,
    pub(super) stats: BodyStats,
    pub(super) quat: Quaternion,
    pub(super) euler: [f64; 3],
    pub(super) taut: bool,
    /// The tracking samples' Mahalanobis-gate verdicts: (time [s], rejected), newest last.
    pub(super) verdicts: Ring<(f64, bool), VERDICTS>,
}

pub(super) fn dist(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

impl Track {
    pub(super) fn new(q_jerk: f64) -> Self {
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
            verdicts: Ring::new((f64::NEG_INFINITY, false)),
        }
    }

    /// Of the samples gated while tracking in the `window` [s] up to `t` (at most the last
    /// [`VERDICTS`]): (rejected at the Mahalanobis gate, gated in all).
    pub(super) fn gate_rejections(&self, t: f64, window: f64) -> (u32, u32) {
        let (mut rejected, mut all) = (0, 0);
        for i in 0..self.verdicts.len() {
            match self.verdicts.back(i) {
                Some(&(ti, r)) if ti >= t - window => {
                    all += 1;
                    rejected += r as u32;
                }
                _ => break,
            }
        }
        (rejected, all)
    }

    /// Duplicate and out-of-order screening; records `t` as seen when it passes.
    pub(super) fn screen_time(&mut self, t: f64) -> Option<Intake> {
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
    /// `None` when the extrapolation is not finite: a time so far from the posterior's
    /// that velocity × Δt overflows (found by the estimator fuzz target: a load moving at
    /// 1.5 m/s, asked for at t = f64::MAX next to a vehicle sample stamped there, came out
    /// at z = inf).
    pub(super) fn at(&self, t: f64) -> Option<Post> {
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
        let finite = p.pos.iter().chain(&p.vel).all(|c| c.is_finite());
        finite.then_some(p)
    }

    pub(super) fn push_candidate(&mut self, c: Cand, cfg: &EstimatorConfig) {
        if let Some(prev) = self.cand.back(0) {
            let dt = (c.t - prev.t).max(0.0);
            if dist(&c.pos, &prev.pos) > cfg.init_max_speed * dt + cfg.init_tolerance {
                self.cand.clear();
            }
        }
        self.cand.push(c);
    }

    /// Initialise from the candidates (at least two).
    pub(super) fn initialise(&mut self, cfg: &EstimatorConfig) {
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

    pub(super) fn set_attitude(&mut self, q: &Quaternion) {
        // Keep the sign continuous (q and −q are the same attitude).
        let d: f64 = (0..4).map(|i| q[i] * self.quat[i]).sum();
        self.quat = if d < 0.0 { q.map(|c| -c) } else { *q };
        self.euler = euler_from_quaternion(&self.quat).unwrap_or([0.0; 3]);
    }

    pub(super) fn accept(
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
    pub(super) fn record(&mut self, cfg: &EstimatorConfig) {
        let post = self.output(cfg);
        self.history.push(post);
    }

    /// Fuse the velocity `v` (NED [m/s], standard deviation `sigma` per axis) that the
    /// sender measured at the instant of the sample accepted at `t` (an autopilot's EKF):
    /// the Kalman track's velocity update, and that sample's history entry rewritten. With
    /// the other differentiators, if `t` is not the newest sample, or if `v` lies outside
    /// the Mahalanobis gate (`gate_chi2`, as for positions), nothing happens. Whether it
    /// was fused.
    pub(super) fn fuse_velocity(
        &mut self,
        t: f64,
        v: &[f64; 3],
        sigma: f64,
        cfg: &EstimatorConfig,
    ) -> bool {
        if cfg.differentiator != Differentiator::Kalman
            || !self.tracking
            || self.kf.t != t
            || sigma.is_nan()
            || sigma <= 0.0
            || !v.iter().all(|c| c.is_finite())
        {
            return false;
        }
        // Gated as the positions are (a glitch of the sender's estimate, or a velocity near
        // f64::MAX, is not fused): the same χ² bound over the three axes.
        if self.kf.velocity_distance2(v, sigma * sigma) > cfg.gate_chi2 {
            return false;
        }
        self.kf.update_velocity(v, sigma * sigma);
        let post = self.output(cfg);
        match self.history.newest_mut() {
            Some(h) if h.t == t => *h = post,
            _ => self.history.push(post),
        }
        true
    }

    /// The current output per the chosen differentiator.
    fn output(&self, cfg: &EstimatorConfig) -> Post {
        match cfg.differentiator {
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
        }
    }

    /// The cable check of `cfg.cable_check`; `hard_only` (a lost or new load track in
    /// `auto` mode) applies just the stretch bound.
    pub(super) fn cable_ok(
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
    pub(super) fn intake(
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
        let outside = norm > cfg.gate_floor && d2 > cfg.gate_chi2;
        self.verdicts.push((t, outside));
        let verdict = if outside {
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

    pub(super) fn update_taut(
        &mut self,
        cfg: &EstimatorConfig,
        l: f64,
        extra: Extra,
        pos: &[f64; 3],
    ) {
        if let Extra::Cable(Some(r)) = extra {
            self.taut = (dist(&r, pos) - l).abs() <= cfg.cable_tolerance;
        }
    }
}
