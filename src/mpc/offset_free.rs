//! Offset-free control (Pannocchia and Rawlings 2003): a disturbance observer and the
//! steady-state target it shifts the controller to, so that a constant force the model
//! lacks (a steady wind, a thrust gain off the config, a drag the model undervalues)
//! leaves no steady-state error.
//!
//! **The disturbance** d = (d_F, d_L): an external acceleration of the vehicle d_F, NED
//! [m/s²] (a force m_F·d_F), and of the load in the horizontal, d_L = (north, east) NED
//! [m/s²] (a force m_L·d_L). The model with it is ẋ = g(x, u, d), eq. (22) with these
//! external forces ([`crate::model::Env`]: on each body, and through the tension on the
//! other).
//!
//! **The observer** is a Kalman filter on the model's one-step prediction residual, in its
//! steady-state form: between two ticks (t₀, x₀) → (t₁, x₁) under the input u that acted,
//! the five velocity rows (u, v, w of the vehicle, FRD body; u_L, v_L of the load, NED)
//! give the residual z = (x₁ − x₀)/Δt − ½(g(x₀, u, 0) + g(x₁, u, 0)), and since g is affine
//! in d, the disturbance that explains it, d_z = M⁻¹ z with M = ∂g/∂d at x₀. A random-walk
//! disturbance observed in white noise has a constant steady-state Kalman gain K; here d
//! follows d_z through two such stages of time constant τ/2 each (τ = `time_constant_s`;
//! K = Δt / (τ/2 + Δt)): d₁ ← d₁ + K (d_z − d₁), d ← d + K (d₁ − d). The residual
//! differences velocities, so its noise is the velocity's over one tick; one stage would
//! pass the newest velocity's noise through with weight 1/τ, the second smooths it. The
//! estimate's noise grows with the position noise: τ = 0.5 s suits an optical mocap
//! (σ ≈ 1 mm), a noisier source wants τ in proportion. Each component is clamped to
//! `max_vehicle_accel` / `max_load_accel`.
//!
//! **The target** (x_s, u_s) is the equilibrium of the model with d: g(x_s, u_s, d) = 0 at
//! zero velocity and zero rates, with the body chosen by `target` on its reference. Its
//! unknowns are the roll φ_s, the pitch θ_s, the thrust f_T,s and the load's horizontal
//! offset below the vehicle (Δx, Δy) (Newton's method on the five velocity rows, warm
//! started). The controller then flies the deviation system: it is handed x − Δx_s and
//! its input is shifted by Δu_s = u_s − u₀, where Δx_s = x_s − x* holds φ_s, θ_s and the
//! horizontal offset of the body not on its reference. For the linear model this is exact
//! (x̃⁺ = A x̃ + B (ũ − u₀)); and since the observer and the target use the same g, a
//! closed loop that settles does so where g with the plant's d is at rest, with the chosen
//! body on its reference: no offset. The shifted state keeps Table 1's bounds on the
//! deviation, and the shifted input is clipped to them again.
//!
//! A horizontal force on the load makes it hang off the vertical (a 2 m/s wind on Table
//! 3's load: 1.2°, 21 mm at l = 1 m), so the vehicle and the load cannot both be on a
//! reference that puts the load straight below the vehicle: `target` says which is.
//!
//! Pure: time is an argument. Units SI; frames NED inertial, FRD body.

use super::ahead::Ahead;
use super::controller::{Command, Controller};
use super::lqr::clip_input;
use super::reference::Reference;
use crate::model::{self, idx, Env, Input, Limits, Params, State, NU, NX};
use crate::validate::{self, ConfigError};
use nalgebra::{SMatrix, SVector};
use serde::{Deserialize, Serialize};

/// Number of disturbance components: d_F (3) and d_L (2).
pub const ND: usize = 5;
/// The rows of ẋ the disturbance enters: the vehicle's u, v, w and the load's u_L, v_L.
const ROWS: [usize; ND] = [idx::U, idx::V, idx::W, idx::UL, idx::VL];
/// Longest gap between two observations that still forms a residual [s].
const MAX_GAP_S: f64 = 0.1;
/// Newton iterations of the target, at most.
const NEWTON_MAX: usize = 12;
/// Newton's stopping rule on the largest residual [m/s²].
const NEWTON_TOL: f64 = 1e-11;

/// Which body the steady-state target puts on its reference.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum OffsetTarget {
    /// The load on its reference (x_L\*, y_L\*), the vehicle above it where the cable
    /// hangs; both at the reference's z.
    #[default]
    Load,
    /// The vehicle on its reference; the load hangs where the disturbance puts it.
    Vehicle,
}

/// Settings of the disturbance observer (TOML `[fly.offset_free]`, `[sim.offset_free]`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OffsetFreeConfig {
    /// Estimate the disturbance and shift the controller's target [-].
    pub enabled: bool,
    /// Time constant τ of the disturbance estimate (two stages of τ/2, each a steady-state
    /// Kalman gain K = Δt/(τ/2 + Δt)); 0.5 s suits σ ≈ 1 mm, scale it with the position
    /// noise [s].
    pub time_constant_s: f64,
    /// Which body the target puts on its reference: "load" or "vehicle" [-].
    pub target: OffsetTarget,
    /// Estimate the load's horizontal disturbance d_L too (needs the load's velocity);
    /// off, d_L stays 0 [-].
    pub load: bool,
    /// Largest |component| of the vehicle's disturbance d_F [m/s²].
    pub max_vehicle_accel: f64,
    /// Largest |component| of the load's disturbance d_L [m/s²].
    pub max_load_accel: f64,
}

impl Default for OffsetFreeConfig {
    fn default() -> Self {
        OffsetFreeConfig {
            enabled: true,
            time_constant_s: 0.5,
            target: OffsetTarget::Load,
            load: true,
            max_vehicle_accel: 4.0,
            max_load_accel: 4.0,
        }
    }
}

impl OffsetFreeConfig {
    /// Check every field; `prefix` is the TOML section name.
    pub fn validate(&self, prefix: &str) -> Result<(), ConfigError> {
        let f = |n: &str| format!("{prefix}.{n}");
        validate::within(&f("time_constant_s"), self.time_constant_s, 0.05, 100.0)?;
        validate::within(&f("max_vehicle_accel"), self.max_vehicle_accel, 0.0, 9.81)?;
        validate::within(&f("max_load_accel"), self.max_load_accel, 0.0, 9.81)
    }
}

/// The disturbance estimate d (see the module documentation).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct Disturbance {
    /// External acceleration of the vehicle d_F, NED [m/s²].
    pub vehicle: [f64; 3],
    /// External horizontal acceleration of the load d_L, (north, east) NED [m/s²].
    pub load: [f64; 2],
}

impl Disturbance {
    /// (d_F north, east, down, d_L north, east) [m/s²], in the order of
    /// [`DISTURBANCE_NAMES`].
    pub fn components(&self) -> [f64; ND] {
        [
            self.vehicle[0],
            self.vehicle[1],
            self.vehicle[2],
            self.load[0],
            self.load[1],
        ]
    }
}

/// NAMED_VALUE_FLOAT names of the estimate in fly's telemetry and tlog, [m/s²] NED: the
/// vehicle's d_F (north, east, down) and the load's d_L (north, east).
pub const DISTURBANCE_NAMES: [&str; ND] = [
    "dist_veh_n",
    "dist_veh_e",
    "dist_veh_d",
    "dist_ld_n",
    "dist_ld_e",
];

/// The steady-state target as a shift of the controller's state and input.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TargetShift {
    /// Δx_s: roll, pitch and the horizontal offset of the body not on its reference
    /// (NED [m], [rad]); zero elsewhere.
    pub dx: State,
    /// Δu_s: the thrust change f_T,s − f_T,0 [N]; zero rates.
    pub du: Input,
}

impl TargetShift {
    /// The state the controller is handed: x − Δx_s.
    pub fn state(&self, x: &State) -> State {
        x - self.dx
    }

    /// The controller's input `u` shifted by Δu_s and clipped to `limits`; a non-finite
    /// component falls back to u₀ + Δu_s's (`u0` the hover input), so never NaN.
    pub fn input(&self, u: &Input, limits: &Limits, u0: &Input) -> Input {
        clip_input(&(u + self.du), limits, &(u0 + self.du))
    }
}

impl Default for TargetShift {
    fn default() -> Self {
        TargetShift {
            dx: State::zeros(),
            du: Input::zeros(),
        }
    }
}

/// The disturbance observer and its target (pure; one [`Self::observe`] per tick).
#[derive(Debug, Clone)]
pub struct OffsetFree {
    cfg: OffsetFreeConfig,
    p: Params,
    limits: Limits,
    u0: Input,
    /// The first stage of the estimate, and the estimate d.
    d1: SVector<f64, ND>,
    d: SVector<f64, ND>,
    /// The previous observation (t [s], x) and the input noted since.
    last: Option<(f64, State)>,
    u_acting: Option<Input>,
    /// The target's Newton unknowns (φ_s, θ_s, f_T,s, Δx, Δy), warm start.
    z: SVector<f64, ND>,
    shift: TargetShift,
    /// Residuals formed (updates of d).
    pub updates: u64,
    /// Targets that did not converge or left Table 1 (the previous target was kept).
    pub target_failures: u64,
}

/// g(x, u, d) of the module documentation.
fn g(p: &Params, x: &State, u: &Input, d: &SVector<f64, ND>) -> State {
    let env = Env {
        a_vehicle: [d[0], d[1], d[2]],
        a_load: [d[3], d[4], 0.0],
        wind: [0.0; 3],
    };
    model::f_env(p, x, u, &env)
}

fn rows(v: &State) -> SVector<f64, ND> {
    SVector::from_fn(|i, _| v[ROWS[i]])
}

impl OffsetFree {
    /// An observer with d = 0 and no shift, for the controller's model `p`.
    pub fn new(cfg: OffsetFreeConfig, p: Params, limits: Limits) -> Self {
        let u0 = model::hover_input(&p);
        OffsetFree {
            cfg,
            p,
            limits,
            u0,
            d1: SVector::zeros(),
            d: SVector::zeros(),
            last: None,
            u_acting: None,
            z: SVector::from([0.0, 0.0, u0[idx::FT], 0.0, 0.0]),
            shift: TargetShift::default(),
            updates: 0,
            target_failures: 0,
        }
    }

    /// The disturbance estimate.
    pub fn estimate(&self) -> Disturbance {
        Disturbance {
            vehicle: [self.d[0], self.d[1], self.d[2]],
            load: [self.d[3], self.d[4]],
        }
    }

    /// The current target shift (zero while disabled or before the first update).
    pub fn shift(&self) -> &TargetShift {
        &self.shift
    }

    /// The input that acts on the vehicle from now until the next observation (what was
    /// sent, as the vehicle got it).
    pub fn note_command(&mut self, u: &Input) {
        if u.iter().all(|v| v.is_finite()) {
            self.u_acting = Some(*u);
        }
    }

    /// Take the state `x` (NED/FRD, eq. 19) at time `t` [s]. While `active`, the residual
    /// since the previous observation updates d and the target; otherwise d is frozen (on
    /// the ground, at take-off, in a failsafe). Non-finite states, gaps over 0.1 s and
    /// backward time form no residual.
    pub fn observe(&mut self, t: f64, x: &State, active: bool) {
        if !self.cfg.enabled || !t.is_finite() || !x.iter().all(|v| v.is_finite()) {
            return;
        }
        let prev = self.last.replace((t, *x));
        let (Some((t0, x0)), Some(u), true) = (prev, self.u_acting, active) else {
            return;
        };
        let dt = t - t0;
        if !(dt > 0.0 && dt <= MAX_GAP_S) {
            return;
        }
        let zero = SVector::zeros();
        let model = (g(&self.p, &x0, &u, &zero) + g(&self.p, x, &u, &zero)) * 0.5;
        let z = rows(&((x - x0) / dt - model));
        let m = self.sensitivity(&x0, &u);
        let Some(dz) = m.lu().solve(&z) else {
            return;
        };
        if !dz.iter().all(|v| v.is_finite()) {
            return;
        }
        // Two first-order stages of τ/2 each: the residual differences velocities, so its
        // noise is the velocity's over Δt; a single stage would pass the newest velocity's
        // noise through with weight 1/τ, the second smooths it.
        let k = dt / (0.5 * self.cfg.time_constant_s + dt);
        self.d1 += (dz - self.d1) * k;
        self.d += (self.d1 - self.d) * k;
        let (mv, ml) = (self.cfg.max_vehicle_accel, self.cfg.max_load_accel);
        for i in 0..ND {
            let lim = if i < 3 { mv } else { ml };
            self.d1[i] = self.d1[i].clamp(-lim, lim);
            self.d[i] = self.d[i].clamp(-lim, lim);
        }
        if !self.cfg.load {
            for v in [&mut self.d1, &mut self.d] {
                v[3] = 0.0;
                v[4] = 0.0;
            }
        }
        self.updates += 1;
        self.retarget(x[idx::PSI]);
    }

    /// M = ∂g/∂d on the five rows at (x, u): g is affine in d, so one difference per
    /// column is exact to rounding.
    fn sensitivity(&self, x: &State, u: &Input) -> SMatrix<f64, ND, ND> {
        let zero = SVector::zeros();
        let base = rows(&g(&self.p, x, u, &zero));
        let mut m = SMatrix::<f64, ND, ND>::zeros();
        for j in 0..ND {
            let mut e = SVector::<f64, ND>::zeros();
            e[j] = 1.0;
            m.set_column(j, &(rows(&g(&self.p, x, u, &e)) - base));
        }
        m
    }

    /// The equilibrium state and input for unknowns z = (φ, θ, f_T, Δx, Δy) at yaw ψ, the
    /// load at the origin.
    fn equilibrium(&self, z: &SVector<f64, ND>, psi: f64) -> (State, Input) {
        let mut x = State::zeros();
        x[idx::X] = z[3];
        x[idx::Y] = z[4];
        x[idx::PHI] = z[0];
        x[idx::THETA] = z[1];
        x[idx::PSI] = psi;
        (x, Input::new(0.0, 0.0, 0.0, z[2]))
    }

    fn target_residual(&self, z: &SVector<f64, ND>, psi: f64) -> SVector<f64, ND> {
        let (x, u) = self.equilibrium(z, psi);
        rows(&g(&self.p, &x, &u, &self.d))
    }

    /// Newton on the target's five rows, warm started at the previous target. A target
    /// that does not converge, is not finite or leaves Table 1 (tilt, thrust, a cable
    /// offset past 0.9 l) keeps the previous one.
    fn retarget(&mut self, psi: f64) {
        let mut z = self.z;
        let mut ok = false;
        for _ in 0..NEWTON_MAX {
            let r = self.target_residual(&z, psi);
            if r.amax() < NEWTON_TOL {
                ok = true;
                break;
            }
            let mut jac = SMatrix::<f64, ND, ND>::zeros();
            for j in 0..ND {
                let h = if j == 2 { 1e-6 } else { 1e-7 };
                let mut zp = z;
                zp[j] += h;
                jac.set_column(j, &((self.target_residual(&zp, psi) - r) / h));
            }
            match jac.lu().solve(&r) {
                Some(step) if step.iter().all(|v| v.is_finite()) => z -= step,
                _ => break,
            }
        }
        let l = &self.limits;
        let within = z.iter().all(|v| v.is_finite())
            && z[0].abs() <= l.roll_max
            && z[1].abs() <= l.pitch_max
            && z[2] >= l.thrust_min
            && z[2] <= l.thrust_max
            && z[3].hypot(z[4]) <= 0.9 * self.p.cable_length;
        if !(ok && within) {
            self.target_failures += 1;
            return;
        }
        self.z = z;
        let mut dx = State::zeros();
        dx[idx::PHI] = z[0];
        dx[idx::THETA] = z[1];
        match self.cfg.target {
            OffsetTarget::Load => {
                dx[idx::X] = z[3];
                dx[idx::Y] = z[4];
            }
            OffsetTarget::Vehicle => {
                dx[idx::XL] = -z[3];
                dx[idx::YL] = -z[4];
            }
        }
        let mut du = Input::zeros();
        du[idx::FT] = z[2] - self.u0[idx::FT];
        self.shift = TargetShift { dx, du };
    }

    /// The state the controller is handed: x − Δx_s.
    pub fn controller_state(&self, x: &State) -> State {
        if self.cfg.enabled {
            self.shift.state(x)
        } else {
            *x
        }
    }

    /// The controller's input shifted by Δu_s and clipped to Table 1 (never NaN).
    pub fn vehicle_input(&self, u: &Input) -> Input {
        if self.cfg.enabled {
            self.shift.input(u, &self.limits, &self.u0)
        } else {
            *u
        }
    }

    /// One tick: observe (t, x), with `x` the state at `t` [s], the time the command takes
    /// effect; then run `controller` on the deviation system at `t` and shift its input
    /// back. The caller notes the input finally sent with [`Self::note_command`].
    pub fn compute(
        &mut self,
        controller: &mut dyn Controller,
        t: f64,
        x: &State,
        reference: &dyn Reference,
        active: bool,
    ) -> Command {
        self.observe(t, x, active);
        let mut cmd = controller.compute(t, &self.controller_state(x), reference);
        cmd.u = self.vehicle_input(&cmd.u);
        cmd
    }

    /// Solve ahead ([`super::ahead`]): `controller` on the deviation system at `t` [s] from
    /// the predicted state `x`, with the target as it stands (nothing is observed).
    pub fn ahead(
        &self,
        controller: &mut dyn Controller,
        t: f64,
        x: &State,
        reference: &dyn Reference,
    ) -> Ahead {
        Ahead::solve(controller, t, &self.controller_state(x), reference)
    }

    /// [`Self::compute`] from a command solved ahead: observe (t, x), correct `ahead` to
    /// the deviation state that x gives under the target now (K₀ = `gain`), shift back.
    pub fn compute_ahead(
        &mut self,
        ahead: &Ahead,
        gain: &SMatrix<f64, NU, NX>,
        t: f64,
        x: &State,
        reference: &dyn Reference,
        active: bool,
    ) -> Command {
        self.observe(t, x, active);
        let mut cmd = ahead.correct(gain, t, &self.controller_state(x), reference, &self.limits);
        cmd.u = self.vehicle_input(&cmd.u);
        cmd
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    fn of(cfg: OffsetFreeConfig) -> OffsetFree {
        OffsetFree::new(cfg, Params::default(), Limits::default())
    }

    /// The plant: the model with a true disturbance d, integrated by RK4.
    fn step(p: &Params, x: &State, u: &Input, d: &SVector<f64, ND>, dt: f64) -> State {
        let n = 10;
        let h = dt / n as f64;
        let mut x = *x;
        for _ in 0..n {
            let k1 = g(p, &x, u, d);
            let k2 = g(p, &(x + k1 * (h / 2.0)), u, d);
            let k3 = g(p, &(x + k2 * (h / 2.0)), u, d);
            let k4 = g(p, &(x + k3 * h), u, d);
            x += (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0);
        }
        x
    }

    #[test]
    fn a_constant_disturbance_is_estimated_from_the_residual() {
        // Hold a fixed input in open loop under a known d: the estimate converges to it.
        let p = Params::default();
        let d_true = SVector::<f64, ND>::from([0.3, -0.2, 1.1, 0.05, -0.08]);
        let mut o = of(OffsetFreeConfig {
            time_constant_s: 0.2,
            ..Default::default()
        });
        let mut x = model::hover_state(Vector3::new(0.0, 0.0, -1.5));
        let u = model::hover_input(&p);
        let dt = 0.0125;
        for k in 0..120 {
            o.note_command(&u);
            o.observe(k as f64 * dt, &x, true);
            x = step(&p, &x, &u, &d_true, dt);
        }
        let e = o.estimate();
        let got = [
            e.vehicle[0],
            e.vehicle[1],
            e.vehicle[2],
            e.load[0],
            e.load[1],
        ];
        for (i, (g, w)) in got.iter().zip(d_true.iter()).enumerate() {
            // Trapezoid residual over 12.5 ms of a 1.5 s drift: within 2 % of the truth.
            assert!((g - w).abs() <= 0.02 * w.abs() + 1e-3, "d[{i}] {g} vs {w}");
        }
    }

    #[test]
    fn the_target_is_an_equilibrium_of_the_model_with_the_disturbance() {
        let p = Params::default();
        let mut o = of(Default::default());
        o.d = SVector::from([0.4, -0.3, 1.5, 0.1, 0.0]);
        o.retarget(0.3);
        assert_eq!(o.target_failures, 0);
        let s = *o.shift();
        // The equilibrium with the load at its reference: every row of ẋ is zero.
        let mut x = model::hover_state(Vector3::new(1.0, 2.0, -1.5)) + s.dx;
        x[idx::PSI] = 0.3;
        let u = model::hover_input(&p) + s.du;
        let xd = g(&p, &x, &u, &o.d);
        assert!(xd.amax() < 1e-9, "ẋ at the target: {xd}");
        // Physics: a vertical push down of 1.5 m/s² on m_F needs m_F·1.5 N more thrust
        // (to first order in the tilt).
        let want = p.m_f * 1.5;
        assert!(
            (s.du[idx::FT] - want).abs() < 0.02 * want,
            "{}",
            s.du[idx::FT]
        );
        // The load hangs downwind of the vehicle by l·d_L/g to first order: the vehicle
        // sits upwind (its x below the load's for a load pushed north).
        let lean = s.dx[idx::X];
        assert!(
            lean < 0.0 && (lean + p.cable_length * 0.1 / p.g).abs() < 2e-3,
            "{lean}"
        );
    }

    #[test]
    fn disabled_it_changes_nothing_and_bad_input_forms_no_residual() {
        let mut o = of(OffsetFreeConfig {
            enabled: false,
            ..Default::default()
        });
        let x = model::hover_state(Vector3::new(0.0, 0.0, -1.0));
        let u = Input::new(0.1, 0.0, 0.0, 12.0);
        o.note_command(&u);
        o.observe(0.0, &x, true);
        o.observe(0.0125, &(x * 1.01), true);
        assert_eq!(o.controller_state(&x), x);
        assert_eq!(o.vehicle_input(&u), u);
        assert_eq!(o.updates, 0);
        let mut o = of(Default::default());
        o.note_command(&u);
        o.observe(0.0, &x, true);
        let mut bad = x;
        bad[idx::U] = f64::NAN;
        o.observe(0.0125, &bad, true);
        o.observe(0.5, &x, true); // a 0.5 s gap
        o.observe(0.4, &x, true); // backwards
        assert_eq!(o.updates, 0);
        assert_eq!(o.estimate(), Disturbance::default());
        // Inactive: d frozen.
        o.observe(0.4125, &(x * 1.01), false);
        assert_eq!(o.updates, 0);
    }

    #[test]
    fn the_estimate_is_clamped_and_an_impossible_target_is_refused() {
        let mut o = of(OffsetFreeConfig {
            time_constant_s: 0.05,
            max_vehicle_accel: 9.0,
            ..Default::default()
        });
        let p = Params::default();
        let x0 = model::hover_state(Vector3::new(0.0, 0.0, -1.0));
        let u = model::hover_input(&p);
        o.note_command(&u);
        // A huge, steady northward acceleration of both bodies (50 m/s²): clamped at
        // 9 m/s², which still needs a tilt far past Table 1's.
        for k in 0..80 {
            let mut x = x0;
            x[idx::U] = 50.0 * 0.0125 * k as f64;
            x[idx::UL] = x[idx::U];
            o.observe(k as f64 * 0.0125, &x, true);
        }
        assert!(
            (o.estimate().vehicle[0] - 9.0).abs() < 1e-12,
            "{:?}",
            o.estimate()
        );
        assert!(o.estimate().vehicle.iter().all(|v| v.abs() <= 9.0));
        assert!(o.target_failures > 0);
        let l = Limits::default();
        assert!(o.shift().dx[idx::THETA].abs() <= l.pitch_max);
        let v = o.vehicle_input(&Input::new(f64::NAN, 0.0, 0.0, f64::NAN));
        assert!(v.iter().all(|c| c.is_finite()));
    }
}
