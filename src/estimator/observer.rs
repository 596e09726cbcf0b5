//! The model-based observer (issue 15): an extended Kalman filter on the 13 states x of
//! eq. (19), propagated through the nonlinear model of eqs. (2)–(22) under the commands
//! sent, and corrected by what is measured: the vehicle's pose always, the load's position
//! where something tracks it. With the vehicle alone it still observes the swing: the
//! cable's pull T Δ/l (ERRATA closed form) shows in the vehicle's acceleration, which the
//! model predicts from the commanded thrust and rates.
//!
//! A 14th state carries a vertical disturbance d_z: an external acceleration of the vehicle,
//! NED down [m/s²], a random walk (`observer_disturbance_psd`). It takes up a thrust gain
//! that is off by some percent, or a mass that is not the config's (the paper's z
//! integrator answers the same, section 5.1). Horizontally a constant force on the vehicle
//! and a load hanging off the vertical pull alike; only the swing's dynamics tell them
//! apart, and an estimated horizontal force wandered by 1 m/s² on the figure-eight, so the
//! horizontal components are left out (d = (0, 0, d_z)). The test of
//! [`Observer::diverged`] and a bound on |d_z| (`observer_max_disturbance`) catch a vehicle
//! that does not do what is commanded at all.
//!
//! Two more states carry the accelerometer's bias on its body x and y axes. Where the
//! autopilot streams its IMU (`[estimator] accel_sigma` > 0), the body x and y specific
//! force is a measurement ([`Observer::update_accel`]): those components are the cable's
//! pull across the thrust axis, so they see the swing directly, at the IMU's rate and
//! without the differentiation of a pose. The body z component (mostly the thrust) is left
//! out.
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
use nalgebra::{Matrix4, SMatrix, SVector, Vector3};

/// The observer's states: the 13 of eq. (19), the vertical disturbance d_z, and the
/// accelerometer's bias on its body x and y axes (b_x, b_y).
pub const NO: usize = NX + 3;
/// Index of the disturbance in the covariance.
pub const D: usize = NX;
/// Index of the accelerometer's body-x bias (body y: `BA + 1`) in the covariance.
pub const BA: usize = NX + 1;
/// Standard deviation of each accelerometer bias when the observer starts [m/s²]: an
/// autopilot's calibrated IMU is within a few hundredths to a tenth.
pub const ACCEL_BIAS_SIGMA: f64 = 0.1;
/// Random-walk PSD of each accelerometer bias [m²/s⁵] (its temperature drift: about
/// 0.01 m/s² over a 10-minute flight).
pub const ACCEL_BIAS_PSD: f64 = 1e-7;
/// The 16×16 covariance of ([`State`], d_z, b_x, b_y) (same units, squared).
pub type Covariance = SMatrix<f64, NO, NO>;
type Row = SVector<f64, NO>;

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
    /// Random-walk PSD of the disturbance acceleration d [m²/s⁵].
    pub disturbance_psd: f64,
}

/// The filter. See the module documentation.
#[derive(Debug, Clone, Copy)]
pub struct Observer {
    /// State estimate, eq. (19).
    pub x: State,
    /// Disturbance: an external acceleration of the vehicle, NED [m/s²]: (0, 0, d_z), d_z a
    /// random walk (a thrust miscalibration; [`model::dynamics::eval_ext`]).
    pub d: Vector3<f64>,
    /// The accelerometer's bias on its body x and y axes, FRD [m/s²]: estimated only where
    /// it is fused ([`Self::update_accel`]); without it, its cost is nothing but two
    /// states whose variance grows.
    pub b: [f64; 2],
    /// The covariance of (x, d_z, b_x, b_y).
    pub p: Covariance,
    /// Time of `x` and `p` [s].
    pub t: f64,
    /// Weighted mean of the vehicle updates' NIS per degree of freedom [-].
    pub nis_mean: f64,
    /// Time over which `nis_mean` has been accumulated [s] (the test waits for one window).
    nis_span: f64,
    /// Weighted means of the normalised innovations ν/√S of (x, y, z, φ, θ, ψ) [-]: zero
    /// for a filter that explains the vehicle, biased for one that does not.
    bias: [f64; 6],
    /// The variances those means would have for white unit innovations [-].
    bias_var: [f64; 6],
    /// Time of the last vehicle update [s].
    t_vehicle: f64,
    /// The load rests on the ground ([`Self::set_load_resting`]): the ground, not the
    /// vehicle, carries its weight, so the prediction adds m_L g/m_F upwards to the vehicle.
    pub load_resting: bool,
    /// d_z when the load last hung [m/s²].
    d_hanging: f64,
}

impl Observer {
    /// A filter at `t` [s] with state `x` and standard deviations `sigma` per state, and
    /// no disturbance, with standard deviation `sigma_d` [m/s²].
    pub fn new(t: f64, x: State, sigma: &State, sigma_d: f64) -> Self {
        let mut var = Row::zeros();
        for i in 0..NX {
            var[i] = sigma[i] * sigma[i];
        }
        var[D] = sigma_d * sigma_d;
        var[BA] = ACCEL_BIAS_SIGMA * ACCEL_BIAS_SIGMA;
        var[BA + 1] = ACCEL_BIAS_SIGMA * ACCEL_BIAS_SIGMA;
        Observer {
            x,
            d: Vector3::zeros(),
            b: [0.0; 2],
            p: Covariance::from_diagonal(&var),
            t,
            nis_mean: 1.0,
            nis_span: 0.0,
            bias: [0.0; 6],
            bias_var: [0.0; 6],
            t_vehicle: t,
            load_resting: false,
            d_hanging: 0.0,
        }
    }

    /// Propagate by `h` [s] under the command `u` (RK4 for the state, the first-order
    /// transition for the covariance). A = ∂f/∂x is taken at d = 0 (d enters A only
    /// through the rotation of a few m/s²); ∂f/∂d is exact (f is linear in d).
    pub fn step(&mut self, params: &Params, u: &Input, h: f64, noise: &ObserverNoise) {
        if h <= 0.0 {
            return;
        }
        let (a, _) = model::jacobian(params, &self.x, u);
        let mut ah = Covariance::zeros();
        ah.fixed_view_mut::<NX, NX>(0, 0).copy_from(&(a * h));
        let a_ext = self.external_acceleration(params, self.load_resting);
        let f0 = model::dynamics::f_ext(params, &self.x, u, &a_ext);
        let mut dz = a_ext;
        dz.z += 1.0;
        let g = (model::dynamics::f_ext(params, &self.x, u, &dz) - f0) * h;
        ah.fixed_view_mut::<NX, 1>(0, D).copy_from(&g);
        let f = Covariance::identity() + ah + ah * ah * 0.5;
        self.x = model::rk4_ext(params, &self.x, u, &a_ext, h);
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
            (D, noise.disturbance_psd),
            (BA, ACCEL_BIAS_PSD),
            (BA + 1, ACCEL_BIAS_PSD),
        ] {
            self.p[(i, i)] += q * h;
        }
        self.t += h;
    }

    /// A scalar measurement z = h(x) + n, n ~ N(0, r), with Jacobian row `hrow` and
    /// innovation `nu`. Returns ν²/S, or `None` (nothing changed) when S is not positive.
    fn update(&mut self, hrow: &Row, nu: f64, r: f64) -> Option<f64> {
        let ph = self.p * hrow;
        let s = hrow.dot(&ph) + r;
        if s.is_nan() || s <= 0.0 || !nu.is_finite() {
            return None;
        }
        let k = ph * (nu / s);
        self.x += k.fixed_rows::<NX>(0);
        self.d.z += k[D];
        self.b[0] += k[BA];
        self.b[1] += k[BA + 1];
        // P ← P − P h hᵀ P / S: symmetric by construction.
        self.p -= ph * ph.transpose() / s;
        Some(nu * nu / s)
    }

    fn unit(i: usize) -> Row {
        let mut h = Row::zeros();
        h[i] = 1.0;
        h
    }

    /// Fuse a vehicle pose measured at the filter's time: position NED [m] and ZYX Euler
    /// angles [rad]. Returns the NIS over the six components. Feeds the divergence test
    /// when `test` (else the test starts again: on the ground, or with the load resting).
    pub fn update_vehicle(
        &mut self,
        pos: &[f64; 3],
        euler: &[f64; 3],
        noise: &ObserverNoise,
        window_s: f64,
        test: bool,
    ) -> f64 {
        let rp = noise.position_sigma * noise.position_sigma;
        let ra = noise.attitude_sigma * noise.attitude_sigma;
        let mut nis = 0.0;
        let mut dof = 0.0;
        let mut e = [f64::NAN; 6];
        for (k, i) in [idx::X, idx::Y, idx::Z, idx::PHI, idx::THETA, idx::PSI]
            .into_iter()
            .enumerate()
        {
            let (nu, r) = if k < 3 {
                (pos[k] - self.x[i], rp)
            } else {
                (super::attitude::wrap_angle(euler[k - 3] - self.x[i]), ra)
            };
            if let Some(d) = self.update(&Self::unit(i), nu, r) {
                nis += d;
                dof += 1.0;
                e[k] = d.sqrt().copysign(nu);
            }
        }
        self.x[idx::PSI] = super::attitude::wrap_angle(self.x[idx::PSI]);
        if !test {
            self.nis_mean = 1.0;
            self.nis_span = 0.0;
            self.bias = [0.0; 6];
            self.bias_var = [0.0; 6];
        } else if dof > 0.0 {
            let dt = (self.t - self.t_vehicle).max(0.0);
            let w = 1.0 - (-dt / window_s).exp();
            self.nis_mean += w * (nis / dof - self.nis_mean);
            self.nis_span += dt;
            for ((b, v), ek) in self.bias.iter_mut().zip(&mut self.bias_var).zip(e) {
                if ek.is_finite() {
                    *b += w * (ek - *b);
                    *v = (1.0 - w) * (1.0 - w) * *v + w * w;
                }
            }
        }
        self.t_vehicle = self.t;
        nis
    }

    /// Fuse the accelerometer's body x and y specific force `f` (FRD [m/s²]) measured at the
    /// filter's time under the command `u`, each with standard deviation `sigma` [m/s²]:
    /// h(x) = a_s + b, a_s of [`model::dynamics::specific_force_jacobian`] (the cable's
    /// pull across the thrust axis, T (Rᵀ Δ)_{x,y}/(l m_F), and the drag's share; the
    /// disturbance d_z, a thrust error, only through the tension) and b the bias. Hovering, a bias and a load off the vertical read
    /// alike; the vehicle's motion under the pull tells them apart over the swing, so the
    /// accelerometer adds the swing's fast part and the pose keeps its mean. The
    /// body z component is left out: it is mostly the thrust, which the model takes from
    /// the command and the vehicle's rotors do not deliver exactly (d_z takes up the
    /// difference already). Both components are fused about one linearisation (diagonal
    /// R, scalar updates). Returns the NIS over the two, or `None` (nothing fused) while
    /// the load rests: a slack cable pulls on nothing.
    pub fn update_accel(
        &mut self,
        params: &Params,
        u: &Input,
        f: &[f64; 2],
        sigma: f64,
    ) -> Option<f64> {
        if self.load_resting {
            return None;
        }
        let a_ext = self.external_acceleration(params, false);
        let (h, hx, hd) = model::dynamics::specific_force_jacobian(params, &self.x, u, &a_ext);
        let (x0, d0, b0) = (self.x, self.d.z, self.b);
        let r = sigma * sigma;
        let mut nis = 0.0;
        for k in 0..2 {
            let mut row = Row::zeros();
            for c in 0..NX {
                row[c] = hx[(k, c)];
            }
            row[D] = hd[k];
            row[BA + k] = 1.0;
            // The prediction at the current estimate, to first order about x0.
            let moved = (0..NX).map(|c| row[c] * (self.x[c] - x0[c])).sum::<f64>()
                + row[D] * (self.d.z - d0)
                + (self.b[k] - b0[k]);
            nis += self.update(&row, f[k] - h[k] - b0[k] - moved, r)?;
        }
        Some(nis)
    }

    /// The ground (z = 0, NED) holds the vehicle up: the model has no ground contact, and
    /// on the ground, at idle thrust, it would predict a fall. Clamps z ≤ 0 and a downward
    /// NED velocity to zero there.
    pub fn stand_on_ground(&mut self) {
        if self.x[idx::Z] <= 0.0 {
            return;
        }
        self.x[idx::Z] = 0.0;
        let r = model::dynamics::rotation_matrix(
            self.x[idx::PHI],
            self.x[idx::THETA],
            self.x[idx::PSI],
        );
        let mut v = r * nalgebra::Vector3::new(self.x[idx::U], self.x[idx::V], self.x[idx::W]);
        if v.z > 0.0 {
            v.z = 0.0;
            let vb = r.transpose() * v;
            self.x[idx::U] = vb.x;
            self.x[idx::V] = vb.y;
            self.x[idx::W] = vb.z;
        }
    }

    /// The largest bias of the vehicle's normalised innovations, in standard deviations of
    /// its weighted mean for white innovations [-]: ≈ N(0, 1) per component for a filter
    /// that explains the vehicle's motion; a model that pulls the prediction one way
    /// (the vehicle not doing what is commanded, a wrong mass or thrust) makes it grow
    /// with the square root of the samples in the window.
    pub fn bias_score(&self) -> f64 {
        (0..6)
            .filter(|&k| self.bias_var[k] > 0.0)
            .map(|k| self.bias[k].abs() / self.bias_var[k].sqrt())
            .fold(0.0, f64::max)
    }

    /// The external acceleration of the vehicle the prediction uses, NED [m/s²]: d, and,
    /// with the load `resting` on the ground, m_L g/m_F upwards (the ground carries it).
    pub fn external_acceleration(&self, params: &Params, resting: bool) -> Vector3<f64> {
        let mut a = self.d;
        if resting {
            a.z -= params.m_l * params.g / params.m_f;
        }
        a
    }

    /// Whether a full window of vehicle updates has passed since the test (re)started.
    pub fn tested(&self, window_s: f64) -> bool {
        self.nis_span >= window_s
    }

    /// Whether the load rests on the ground. While it does, d_z also takes up the part of
    /// its weight the cable carries as it tightens on lift-off (about m_L g/m_F at the
    /// end), which is gone once it hangs: d_z then goes back to its value from when the
    /// load last hung (0 on the first lift-off), with standard deviation `sigma_d` [m/s²].
    pub fn set_load_resting(&mut self, resting: bool, sigma_d: f64) {
        if resting && !self.load_resting {
            self.d_hanging = self.d.z;
        } else if !resting && self.load_resting {
            self.d.z = self.d_hanging;
            for j in 0..NO {
                self.p[(D, j)] = 0.0;
                self.p[(j, D)] = 0.0;
            }
            self.p[(D, D)] = sigma_d * sigma_d;
        }
        self.load_resting = resting;
    }

    /// Whether the divergence test fails, once a full window of updates has been seen:
    /// the weighted mean NIS per degree of freedom above `nis_limit`, or the innovations'
    /// bias ([`Self::bias_score`]) above `bias_limit`.
    pub fn diverged(&self, nis_limit: f64, bias_limit: f64, window_s: f64) -> bool {
        self.tested(window_s) && (self.nis_mean > nis_limit || self.bias_score() > bias_limit)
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
            let mut h = Row::zeros();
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
            for j in 0..NO {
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
        self.x
            .iter()
            .chain(self.d.iter())
            .chain(&self.b)
            .all(|v| v.is_finite())
            && (0..NO).all(|i| self.p[(i, i)].is_finite() && self.p[(i, i)] >= 0.0)
    }
}
