//! The model-based observer (issue 15): an extended Kalman filter on the 13 states x of
//! eq. (19), propagated through the nonlinear model of eqs. (2)–(22) under the commands
//! sent, and corrected by what is measured: the vehicle's pose always, the load's position
//! where something tracks it. With the vehicle alone it still observes the swing: the
//! cable's pull T Δ/l (ERRATA closed form) shows in the vehicle's acceleration, which the
//! model predicts from the commanded thrust and rates.
//!
//! [`Observer`] is the pure filter: a state, its covariance and their time. The owner
//! ([`super::Estimator`]) walks it through its command history in sub-steps
//! ([`Observer::step`]) and hands it screened samples. Per step of length h:
//! x ← RK4(x, u, h), P ← F P Fᵀ + Q h with F = I + A h + (A h)²/2 and A = ∂f/∂x exact
//! ([`crate::model::jacobian`]); Q is white noise on the vehicle's body accelerations,
//! its Euler rates (the rate loop's tracking error) and the load's accelerations. The
//! measurements are scalar updates in turn (diagonal R), so no matrix is inverted; each
//! update is a symmetric rank-1 downdate of P.
//!
//! Divergence: the normalised innovation squared (NIS) of each vehicle update, divided by
//! its degrees of freedom, enters an exponentially weighted mean over
//! `observer_nis_window_s`; above `observer_nis_limit` the observer is declared diverged
//! (the estimator then reports [`super::Health::Stale`], the failsafe's cue).
//!
//! Units are SI. Frames as in eq. (19): positions and the load velocity NED [m, m/s];
//! (u, v, w) FRD body [m/s]; Euler angles ZYX [rad]. Nothing allocates.

use crate::model::{self, idx, Input, Params, State, NX};
use nalgebra::{Matrix4, SMatrix, SVector};

/// The 13×13 covariance of [`State`] (same units, squared).
pub type Covariance = SMatrix<f64, NX, NX>;

/// The noise the observer assumes. Built from [`super::EstimatorConfig`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObserverNoise {
    /// White-noise PSD of the vehicle's body accelerations (u̇, v̇, ẇ) [m²/s³].
    pub accel_psd: f64,
    /// White-noise PSD of the Euler rates (φ̇, θ̇, ψ̇) [rad²/s].
    pub rate_psd: f64,
    /// White-noise PSD of the load's accelerations (u̇_L, v̇_L) [m²/s³].
    pub load_accel_psd: f64,
    /// Position noise of a sample, per axis [m].
    pub position_sigma: f64,
    /// Attitude noise of a vehicle sample, per Euler angle [rad].
    pub attitude_sigma: f64,
}

/// The filter. See the module documentation.
#[derive(Debug, Clone, Copy)]
pub struct Observer {
    /// State estimate, eq. (19).
    pub x: State,
    /// Its covariance.
    pub p: Covariance,
    /// Time of `x` and `p` [s].
    pub t: f64,
    /// Weighted mean of the vehicle updates' NIS per degree of freedom [-].
    pub nis_mean: f64,
    /// Time over which `nis_mean` has been accumulated [s] (the test waits for one window).
    nis_span: f64,
    /// Time of the last vehicle update [s].
    t_vehicle: f64,
}

impl Observer {
    /// A filter at `t` [s] with state `x` and standard deviations `sigma` per state.
    pub fn new(t: f64, x: State, sigma: &State) -> Self {
        Observer {
            x,
            p: Covariance::from_diagonal(&sigma.component_mul(sigma)),
            t,
            nis_mean: 1.0,
            nis_span: 0.0,
            t_vehicle: t,
        }
    }

    /// Propagate by `h` [s] under the command `u` (RK4 for the state, the first-order
    /// transition for the covariance).
    pub fn step(&mut self, params: &Params, u: &Input, h: f64, noise: &ObserverNoise) {
        if h <= 0.0 {
            return;
        }
        let (a, _) = model::jacobian(params, &self.x, u);
        let ah = a * h;
        let f = Covariance::identity() + ah + ah * ah * 0.5;
        self.x = model::rk4(params, &self.x, u, h);
        self.p = f * self.p * f.transpose();
        for (i, q) in [
            (idx::U, noise.accel_psd),
            (idx::V, noise.accel_psd),
            (idx::W, noise.accel_psd),
            (idx::PHI, noise.rate_psd),
            (idx::THETA, noise.rate_psd),
            (idx::PSI, noise.rate_psd),
            (idx::UL, noise.load_accel_psd),
            (idx::VL, noise.load_accel_psd),
        ] {
            self.p[(i, i)] += q * h;
        }
        self.t += h;
    }

    /// A scalar measurement z = h(x) + n, n ~ N(0, r), with Jacobian row `hrow` and
    /// innovation `nu`. Returns ν²/S, or `None` (nothing changed) when S is not positive.
    fn update(&mut self, hrow: &SVector<f64, NX>, nu: f64, r: f64) -> Option<f64> {
        let ph = self.p * hrow;
        let s = hrow.dot(&ph) + r;
        if s.is_nan() || s <= 0.0 || !nu.is_finite() {
            return None;
        }
        self.x += ph * (nu / s);
        // P ← P − P h hᵀ P / S: symmetric by construction.
        self.p -= ph * ph.transpose() / s;
        Some(nu * nu / s)
    }

    fn unit(i: usize) -> SVector<f64, NX> {
        let mut h = SVector::<f64, NX>::zeros();
        h[i] = 1.0;
        h
    }

    /// Fuse a vehicle pose measured at the filter's time: position NED [m] and ZYX Euler
    /// angles [rad]. Returns the NIS over the six components. Feeds the divergence test.
    pub fn update_vehicle(
        &mut self,
        pos: &[f64; 3],
        euler: &[f64; 3],
        noise: &ObserverNoise,
        window_s: f64,
    ) -> f64 {
        let rp = noise.position_sigma * noise.position_sigma;
        let ra = noise.attitude_sigma * noise.attitude_sigma;
        let mut nis = 0.0;
        let mut dof = 0.0;
        for (k, i) in [idx::X, idx::Y, idx::Z].into_iter().enumerate() {
            if let Some(d) = self.update(&Self::unit(i), pos[k] - self.x[i], rp) {
                nis += d;
                dof += 1.0;
            }
        }
        for (k, i) in [idx::PHI, idx::THETA, idx::PSI].into_iter().enumerate() {
            let nu = super::attitude::wrap_angle(euler[k] - self.x[i]);
            if let Some(d) = self.update(&Self::unit(i), nu, ra) {
                nis += d;
                dof += 1.0;
            }
        }
        self.x[idx::PSI] = super::attitude::wrap_angle(self.x[idx::PSI]);
        if dof > 0.0 {
            let dt = (self.t - self.t_vehicle).max(0.0);
            let w = 1.0 - (-dt / window_s).exp();
            self.nis_mean += w * (nis / dof - self.nis_mean);
            self.nis_span += dt;
        }
        self.t_vehicle = self.t;
        nis
    }

    /// Whether the divergence test fails: the weighted mean NIS per degree of freedom
    /// above `limit`, once a full window of updates has been seen.
    pub fn diverged(&self, limit: f64, window_s: f64) -> bool {
        self.nis_span >= window_s && self.nis_mean > limit
    }

    /// Fuse a load position measured at the filter's time, NED [m]: x_L and y_L directly,
    /// z_L through the taut cable, z_L = z + √(l² − Δx² − Δy²) (eq. 14). Returns the NIS
    /// over the components fused (z_L is skipped where the cable would be horizontal).
    pub fn update_load(&mut self, params: &Params, pos: &[f64; 3], noise: &ObserverNoise) -> f64 {
        let r = noise.position_sigma * noise.position_sigma;
        let mut nis = 0.0;
        for (k, i) in [idx::XL, idx::YL].into_iter().enumerate() {
            nis += self
                .update(&Self::unit(i), pos[k] - self.x[i], r)
                .unwrap_or(0.0);
        }
        let l = params.cable_length;
        let dx = self.x[idx::XL] - self.x[idx::X];
        let dy = self.x[idx::YL] - self.x[idx::Y];
        let dz2 = l * l - dx * dx - dy * dy;
        if dz2 > (0.1 * l).powi(2) {
            let dz = dz2.sqrt();
            let mut h = SVector::<f64, NX>::zeros();
            h[idx::Z] = 1.0;
            h[idx::X] = dx / dz;
            h[idx::Y] = dy / dz;
            h[idx::XL] = -dx / dz;
            h[idx::YL] = -dy / dz;
            nis += self
                .update(&h, pos[2] - (self.x[idx::Z] + dz), r)
                .unwrap_or(0.0);
        }
        nis
    }

    /// The load straight below the vehicle, moving with it, with standard deviations
    /// `sigma_pos` [m] and `sigma_vel` [m/s] and no correlation with the rest: for a slack
    /// cable (the load resting on the ground) and for a start with an untracked load.
    pub fn hang_load_below(&mut self, sigma_pos: f64, sigma_vel: f64) {
        let v = model::dynamics::vehicle_velocity_ned(&self.x);
        self.x[idx::XL] = self.x[idx::X];
        self.x[idx::YL] = self.x[idx::Y];
        self.x[idx::UL] = v.x;
        self.x[idx::VL] = v.y;
        for i in [idx::XL, idx::YL, idx::UL, idx::VL] {
            for j in 0..NX {
                self.p[(i, j)] = 0.0;
                self.p[(j, i)] = 0.0;
            }
        }
        for i in [idx::XL, idx::YL] {
            self.p[(i, i)] = sigma_pos * sigma_pos;
        }
        for i in [idx::UL, idx::VL] {
            self.p[(i, i)] = sigma_vel * sigma_vel;
        }
    }

    /// Covariance of the load's horizontal state (x_L, y_L, u_L, v_L) [m², m²/s, m²/s²].
    pub fn load_covariance(&self) -> Matrix4<f64> {
        let ix = [idx::XL, idx::YL, idx::UL, idx::VL];
        Matrix4::from_fn(|r, c| self.p[(ix[r], ix[c])])
    }

    /// Whether the state and the covariance's diagonal are finite and the diagonal ≥ 0.
    pub fn is_sane(&self) -> bool {
        self.x.iter().all(|v| v.is_finite())
            && (0..NX).all(|i| self.p[(i, i)].is_finite() && self.p[(i, i)] >= 0.0)
    }
}
