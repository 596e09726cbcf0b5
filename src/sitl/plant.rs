//! The simulated plant: the paper's vehicle-plus-load dynamics (section 2, eq. 22) with what
//! a real flight adds on top: cable slack and the inelastic jerk when it re-tightens, ground
//! contact for both bodies, a first-order low-level rate loop, and disturbances and faults
//! (thrust miscalibration, steady wind and a discrete gust, vehicle drag, load drag that
//! differs from the controller's model).
//!
//! Frames: positions and velocities of the load and the wind are NED inertial [m, m/s];
//! the vehicle velocity (u, v, w) and the body rates (p, q, r) are FRD body [m/s, rad/s];
//! attitude is ZYX Euler (φ, θ, ψ) [rad] with R of eq. (1). The ground is the plane z = 0
//! (NED, height = −z).
//!
//! Time is an input: [`Plant::step`] advances by a given `dt`; the plant never reads a
//! clock. While the cable is taut the plant integrates the model's own 13-state
//! coordinates (so the constraint |r − r_L| = l holds exactly), and while it is slack a
//! full 3-D load state.

use crate::model::dynamics::{rotation_matrix, vehicle_velocity_ned};
use crate::model::{self, idx, Input, Params, State};
use crate::validate::{self, ConfigError};
use nalgebra::{SVector, Vector3};
use serde::{Deserialize, Serialize};

/// Plant settings: integration rate, rate loop, contact, disturbances and faults.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlantSettings {
    /// Integration rate of the plant [Hz]; `step` sub-divides any `dt` into steps of at
    /// most 1/rate_hz. Must be ≥ 400.
    pub rate_hz: f64,
    /// Time constant τ of the first-order low-level rate loop [s]; 0 gives the paper's
    /// instantaneous body rates (section 2).
    pub rate_time_constant: f64,
    /// Thrust miscalibration: actual thrust = factor × commanded thrust [-] (1 = exact).
    pub thrust_factor: f64,
    /// Load drag relative to the controller's model: k_plant = factor × ½ C_D,L ρ A_L [-].
    pub load_drag_factor: f64,
    /// Vehicle drag factor k_F with f_D = −k_F |ṙ − w| (ṙ − w) [kg/m]; 0 = none (paper).
    pub vehicle_drag: f64,
    /// Steady wind velocity, NED [m/s] (the air's velocity, i.e. where the wind blows to).
    pub wind_ned: [f64; 3],
    /// Peak velocity of a discrete 1−cos gust added to the wind, NED [m/s].
    pub gust_ned: [f64; 3],
    /// Plant time at which the gust starts [s].
    pub gust_start: f64,
    /// Duration of the gust [s]; 0 = no gust.
    pub gust_duration: f64,
    /// Coulomb friction coefficient μ between the load and the ground [-].
    pub ground_friction: f64,
}

impl Default for PlantSettings {
    fn default() -> Self {
        PlantSettings {
            rate_hz: 400.0,
            rate_time_constant: 0.02,
            thrust_factor: 1.0,
            load_drag_factor: 1.0,
            vehicle_drag: 0.0,
            wind_ned: [0.0; 3],
            gust_ned: [0.0; 3],
            gust_start: 0.0,
            gust_duration: 0.0,
            ground_friction: 0.5,
        }
    }
}

impl PlantSettings {
    /// Check every field; `prefix` is the TOML section name used in messages.
    pub fn validate(&self, prefix: &str) -> Result<(), ConfigError> {
        let f = |n: &str| format!("{prefix}.{n}");
        validate::within(&f("rate_hz"), self.rate_hz, 400.0, 100_000.0)?;
        validate::within(&f("rate_time_constant"), self.rate_time_constant, 0.0, 1.0)?;
        if self.rate_time_constant > 0.0 && self.rate_time_constant * self.rate_hz < 2.0 {
            return Err(ConfigError::new(
                f("rate_time_constant"),
                self.rate_time_constant,
                format!(
                    "must be 0 or >= 2 / rate_hz = {:.5} s for a stable integration",
                    2.0 / self.rate_hz
                ),
            ));
        }
        validate::within(&f("thrust_factor"), self.thrust_factor, 0.1, 10.0)?;
        validate::within(&f("load_drag_factor"), self.load_drag_factor, 0.0, 100.0)?;
        validate::within(&f("vehicle_drag"), self.vehicle_drag, 0.0, 10.0)?;
        for (name, v) in [("wind_ned", &self.wind_ned), ("gust_ned", &self.gust_ned)] {
            for (i, c) in v.iter().enumerate() {
                validate::within(&format!("{}[{i}]", f(name)), *c, -50.0, 50.0)?;
            }
        }
        validate::non_negative(&f("gust_start"), self.gust_start)?;
        validate::within(&f("gust_duration"), self.gust_duration, 0.0, 3600.0)?;
        validate::within(&f("ground_friction"), self.ground_friction, 0.0, 10.0)?;
        Ok(())
    }

    /// Wind velocity at plant time `t` [s], NED [m/s]: steady wind plus the 1−cos gust.
    pub fn wind_at(&self, t: f64) -> Vector3<f64> {
        let mut w = Vector3::from(self.wind_ned);
        if self.gust_duration > 0.0 && t >= self.gust_start {
            let s = (t - self.gust_start) / self.gust_duration;
            if s <= 1.0 {
                let shape = 0.5 * (1.0 - (std::f64::consts::TAU * s).cos());
                w += Vector3::from(self.gust_ned) * shape;
            }
        }
        w
    }
}

/// The plant's full state. Positions NED [m], `v_body` FRD [m/s], `euler` ZYX [rad],
/// `rates` FRD body rates [rad/s] (the rate loop's output), `r_load`/`v_load` NED [m, m/s].
/// While `taut`, |r − r_load| = l and the load is below the vehicle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlantState {
    /// Vehicle position r, NED [m].
    pub r: Vector3<f64>,
    /// Vehicle velocity (u, v, w), FRD body [m/s].
    pub v_body: Vector3<f64>,
    /// Attitude (φ, θ, ψ), ZYX Euler [rad].
    pub euler: Vector3<f64>,
    /// Actual body rates (p, q, r), FRD [rad/s].
    pub rates: Vector3<f64>,
    /// Load position r_L, NED [m].
    pub r_load: Vector3<f64>,
    /// Load velocity v_L, NED [m/s].
    pub v_load: Vector3<f64>,
    /// Whether the cable is taut.
    pub taut: bool,
    /// What an accelerometer at the vehicle's centre of gravity measured over the last
    /// plant step: its mean acceleration less gravity, FRD body [m/s²] ((0, 0, −g) at rest).
    pub specific_force: Vector3<f64>,
}

impl PlantState {
    /// The taut state equal to the model's 13-state `x` (rates zero).
    pub fn from_model(p: &Params, x: &State) -> Self {
        PlantState {
            r: Vector3::new(x[idx::X], x[idx::Y], x[idx::Z]),
            v_body: Vector3::new(x[idx::U], x[idx::V], x[idx::W]),
            euler: Vector3::new(x[idx::PHI], x[idx::THETA], x[idx::PSI]),
            rates: Vector3::zeros(),
            r_load: model::load_position(p, x),
            v_load: model::load_velocity(p, x),
            taut: true,
            // At rest: the thrust carries both bodies.
            specific_force: Vector3::new(0.0, 0.0, -p.g * (p.m_f + p.m_l) / p.m_f),
        }
    }

    /// The model's 13-state (eq. 19), or `None` while the cable is slack.
    pub fn to_model(&self) -> Option<State> {
        self.taut.then(|| self.model_coords())
    }

    fn model_coords(&self) -> State {
        let mut x = State::zeros();
        for i in 0..3 {
            x[idx::X + i] = self.r[i];
            x[idx::U + i] = self.v_body[i];
            x[idx::PHI + i] = self.euler[i];
        }
        x[idx::XL] = self.r_load.x;
        x[idx::YL] = self.r_load.y;
        x[idx::UL] = self.v_load.x;
        x[idx::VL] = self.v_load.y;
        x
    }

    /// Hovering at rest at NED `r` [m], level, the load hanging still straight below.
    pub fn hover(p: &Params, r: Vector3<f64>) -> Self {
        Self::from_model(p, &model::hover_state(r))
    }

    /// Standing on the ground below NED (x, y) = (`x`, `y`) [m], level, heading 0, with the
    /// load resting on the ground `offset` [m] to the north of the vehicle's feet (cable
    /// slack; `offset` < l).
    pub fn on_ground(x: f64, y: f64, offset: f64) -> Self {
        PlantState {
            r: Vector3::new(x, y, 0.0),
            v_body: Vector3::zeros(),
            euler: Vector3::zeros(),
            rates: Vector3::zeros(),
            r_load: Vector3::new(x + offset, y, 0.0),
            v_load: Vector3::zeros(),
            taut: false,
            specific_force: Vector3::new(0.0, 0.0, -crate::model::Params::default().g),
        }
    }

    /// Vehicle velocity ṙ = R v, NED [m/s].
    pub fn v_ned(&self) -> Vector3<f64> {
        rotation_matrix(self.euler.x, self.euler.y, self.euler.z) * self.v_body
    }

    /// Total linear momentum m_F ṙ + m_L v_L, NED [kg m/s].
    pub fn momentum(&self, p: &Params) -> Vector3<f64> {
        self.v_ned() * p.m_f + self.v_load * p.m_l
    }
}

/// Euler-angle rates φ̇ = J ω (eqs. 4, 6).
fn euler_rates(e: &Vector3<f64>, w: &Vector3<f64>) -> Vector3<f64> {
    let (sf, cf) = e.x.sin_cos();
    let (st, ct) = e.y.sin_cos();
    Vector3::new(
        w.x + sf * st / ct * w.y + cf * st / ct * w.z,
        cf * w.y - sf * w.z,
        (sf * w.y + cf * w.z) / ct,
    )
}

/// Quadratic drag −k |v_rel| v_rel [N] for air-relative velocity `v_rel` [m/s].
fn drag(k: f64, v_rel: Vector3<f64>) -> Vector3<f64> {
    -k * v_rel.norm() * v_rel
}

type Taut = SVector<f64, 16>;
type Slack = SVector<f64, 21>;

/// The simulated vehicle-plus-load plant. Pure: time is an input.
#[derive(Debug, Clone)]
pub struct Plant {
    /// Physical parameters (Table 3) of the real system.
    pub params: Params,
    /// Disturbances, faults and integration settings.
    pub settings: PlantSettings,
    state: PlantState,
    t: f64,
    /// The model parameters with the load drag removed: drag is added as an external force.
    p_nodrag: Params,
}

impl Plant {
    /// A plant at plant time 0 in `state`.
    pub fn new(params: Params, settings: PlantSettings, state: PlantState) -> Self {
        let mut p_nodrag = params;
        p_nodrag.load_drag_coefficient = 0.0;
        let mut plant = Plant {
            params,
            settings,
            state,
            t: 0.0,
            p_nodrag,
        };
        if plant.state.taut {
            plant.state.taut = plant.cable_delta().z < 0.0;
        }
        plant
    }

    /// The current state.
    pub fn state(&self) -> &PlantState {
        &self.state
    }

    /// Replace the state (e.g. to place the vehicle); the taut flag is taken as given.
    pub fn set_state(&mut self, s: PlantState) {
        self.state = s;
    }

    /// Plant time [s].
    pub fn time(&self) -> f64 {
        self.t
    }

    /// Whether the vehicle stands on the ground (z = 0, at rest).
    pub fn vehicle_on_ground(&self) -> bool {
        self.state.r.z >= 0.0 && self.state.v_ned().norm() == 0.0
    }

    /// Whether the load lies on the ground (z_L = 0).
    pub fn load_on_ground(&self) -> bool {
        self.state.r_load.z >= 0.0
    }

    fn cable_delta(&self) -> Vector3<f64> {
        self.state.r - self.state.r_load
    }

    fn load_drag_k(&self) -> f64 {
        self.params.drag_factor() * self.settings.load_drag_factor
    }

    /// Actual thrust [N] for a commanded thrust [N].
    fn actual_thrust(&self, cmd: f64) -> f64 {
        (cmd * self.settings.thrust_factor).max(0.0)
    }

    /// External (non-cable, non-gravity, non-thrust) forces on vehicle and load, NED [N].
    fn external(
        &self,
        t: f64,
        v_f: Vector3<f64>,
        v_l: Vector3<f64>,
    ) -> (Vector3<f64>, Vector3<f64>) {
        let w = self.settings.wind_at(t);
        let f_f = if self.settings.vehicle_drag > 0.0 {
            drag(self.settings.vehicle_drag, v_f - w)
        } else {
            Vector3::zeros()
        };
        (f_f, drag(self.load_drag_k(), v_l - w))
    }

    /// Cable tension [N] the taut constraint would need in 3-D state `s` with thrust
    /// `f_t` [N] (ERRATA closed form, extended by the external forces); negative = slack.
    fn tension_3d(&self, s: &PlantState, f_t: f64) -> f64 {
        let p = &self.params;
        let delta = s.r - s.r_load;
        let l = delta.norm();
        if l == 0.0 {
            return -1.0;
        }
        let rot = rotation_matrix(s.euler.x, s.euler.y, s.euler.z);
        let v_f = rot * s.v_body;
        let (f_ef, f_el) = self.external(self.t, v_f, s.v_load);
        let ddelta = v_f - s.v_load;
        // a_F,free − a_L,free (gravity cancels).
        let rel = (-rot.column(2) * f_t + f_ef) / p.m_f - f_el / p.m_l;
        p.reduced_mass() / l * (ddelta.norm_squared() + delta.dot(&rel))
    }

    /// Cable tension now for commanded input `cmd` [N]; 0 while slack.
    pub fn tension(&self, cmd: &Input) -> f64 {
        if self.state.taut {
            self.tension_3d(&self.state, self.actual_thrust(cmd[idx::FT]))
        } else {
            0.0
        }
    }

    fn rates_of(&self, w_state: Vector3<f64>, cmd: &Input) -> (Vector3<f64>, Vector3<f64>) {
        let w_cmd = Vector3::new(cmd[0], cmd[1], cmd[2]);
        let tau = self.settings.rate_time_constant;
        if tau > 0.0 {
            (w_state, (w_cmd - w_state) / tau)
        } else {
            (w_cmd, Vector3::zeros())
        }
    }

    /// ẋ in taut coordinates (13 model states + 3 rates).
    fn taut_deriv(&self, t: f64, x: &Taut, cmd: &Input) -> Taut {
        let p = &self.params;
        let x13 = State::from_fn(|i, _| x[i]);
        let (w, w_dot) = self.rates_of(Vector3::new(x[13], x[14], x[15]), cmd);
        let u = Input::new(w.x, w.y, w.z, self.actual_thrust(cmd[idx::FT]));
        let xd = model::f(&self.p_nodrag, &x13, &u);
        let v_f = vehicle_velocity_ned(&x13);
        let v_l = model::load_velocity(p, &x13);
        let (f_ef, f_el) = self.external(t, v_f, v_l);
        // Superpose the external forces: they change the tension by ΔT (closed form, ERRATA)
        // and accelerate each body directly.
        let r = Vector3::new(x13[idx::X], x13[idx::Y], x13[idx::Z]);
        let delta = r - model::load_position(p, &x13);
        let l = p.cable_length;
        let d_t = p.reduced_mass() / l * delta.dot(&(f_ef / p.m_f - f_el / p.m_l));
        let a_f = f_ef / p.m_f - delta * (d_t / (l * p.m_f));
        let a_l = f_el / p.m_l + delta * (d_t / (l * p.m_l));
        let rot = rotation_matrix(x13[idx::PHI], x13[idx::THETA], x13[idx::PSI]);
        let dv = rot.transpose() * a_f;
        let mut out = Taut::zeros();
        for i in 0..13 {
            out[i] = xd[i];
        }
        for i in 0..3 {
            out[idx::U + i] += dv[i];
            out[13 + i] = w_dot[i];
        }
        out[idx::UL] += a_l.x;
        out[idx::VL] += a_l.y;
        out
    }

    /// ẋ in slack coordinates: r, v_body, euler, r_L, v_L, rates.
    fn slack_deriv(&self, t: f64, x: &Slack, cmd: &Input) -> Slack {
        let p = &self.params;
        let v3 = |i: usize| Vector3::new(x[i], x[i + 1], x[i + 2]);
        let (v_b, e, v_l) = (v3(3), v3(6), v3(12));
        let (w, w_dot) = self.rates_of(v3(15), cmd);
        let rot = rotation_matrix(e.x, e.y, e.z);
        let v_f = rot * v_b;
        let (f_ef, f_el) = self.external(t, v_f, v_l);
        let g = Vector3::new(0.0, 0.0, p.g);
        let f_t = self.actual_thrust(cmd[idx::FT]);
        // Eq. (3) with f_H = 0.
        let v_dot = -w.cross(&v_b)
            + rot.transpose() * (g + f_ef / p.m_f)
            + Vector3::new(0.0, 0.0, -f_t / p.m_f);
        let e_dot = euler_rates(&e, &w);
        let a_l = g + f_el / p.m_l;
        let mut out = Slack::zeros();
        for i in 0..3 {
            out[i] = v_f[i];
            out[3 + i] = v_dot[i];
            out[6 + i] = e_dot[i];
            out[9 + i] = v_l[i];
            out[12 + i] = a_l[i];
            out[15 + i] = w_dot[i];
        }
        out
    }

    /// Advance the plant by `dt` [s] holding the commanded input `cmd` = (p, q, r) [rad/s,
    /// FRD] and collective thrust f_T [N]. `dt` is split into steps of at most 1/rate_hz.
    /// Non-finite command entries are treated as 0 (motors off, rates zero).
    pub fn step(&mut self, dt: f64, cmd: &Input) {
        if dt.is_nan() || dt <= 0.0 || dt.is_infinite() {
            return;
        }
        let cmd = cmd.map(|v| if v.is_finite() { v } else { 0.0 });
        let n = (dt * self.settings.rate_hz - 1e-9).ceil().max(1.0) as usize;
        let h = dt / n as f64;
        for _ in 0..n {
            self.substep(h, &cmd);
        }
    }

    fn substep(&mut self, h: f64, cmd: &Input) {
        let e = self.state.euler;
        let r_before = rotation_matrix(e.x, e.y, e.z);
        // ṙ, as `PlantState::v_ned` computes it, from the rotation already built.
        let v_before = r_before * self.state.v_body;
        // Static friction: a load lying still stays put unless the sliding check below
        // finds that the horizontal force overcame μ N within this step.
        let resting = (!self.state.taut
            && self.state.r_load.z >= 0.0
            && self.state.v_load.x == 0.0
            && self.state.v_load.y == 0.0)
            .then_some(self.state.r_load);
        let f_t = self.actual_thrust(cmd[idx::FT]);
        let tau = self.settings.rate_time_constant;
        if tau == 0.0 {
            self.state.rates = Vector3::new(cmd[0], cmd[1], cmd[2]);
        }
        // Taut → slack when the cable would have to push.
        if self.state.taut && self.tension_3d(&self.state, f_t) < 0.0 {
            self.state.taut = false;
        }
        let t = self.t;
        if self.state.taut {
            let m = self.state.model_coords();
            let mut x = Taut::zeros();
            for i in 0..13 {
                x[i] = m[i];
            }
            for i in 0..3 {
                x[13 + i] = self.state.rates[i];
            }
            let k1 = self.taut_deriv(t, &x, cmd);
            let k2 = self.taut_deriv(t + 0.5 * h, &(x + k1 * (0.5 * h)), cmd);
            let k3 = self.taut_deriv(t + 0.5 * h, &(x + k2 * (0.5 * h)), cmd);
            let k4 = self.taut_deriv(t + h, &(x + k3 * h), cmd);
            let x = x + (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0);
            let x13 = State::from_fn(|i, _| x[i]);
            let rates = Vector3::new(x[13], x[14], x[15]);
            let mut s = PlantState::from_model(&self.params, &x13);
            s.rates = if tau > 0.0 { rates } else { self.state.rates };
            self.state = s;
        } else {
            let s = &self.state;
            let mut x = Slack::zeros();
            for i in 0..3 {
                x[i] = s.r[i];
                x[3 + i] = s.v_body[i];
                x[6 + i] = s.euler[i];
                x[9 + i] = s.r_load[i];
                x[12 + i] = s.v_load[i];
                x[15 + i] = s.rates[i];
            }
            let k1 = self.slack_deriv(t, &x, cmd);
            let k2 = self.slack_deriv(t + 0.5 * h, &(x + k1 * (0.5 * h)), cmd);
            let k3 = self.slack_deriv(t + 0.5 * h, &(x + k2 * (0.5 * h)), cmd);
            let k4 = self.slack_deriv(t + h, &(x + k3 * h), cmd);
            let x = x + (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0);
            let v3 = |i: usize| Vector3::new(x[i], x[i + 1], x[i + 2]);
            let rates = if tau > 0.0 { v3(15) } else { self.state.rates };
            self.state = PlantState {
                r: v3(0),
                v_body: v3(3),
                euler: v3(6),
                rates,
                r_load: v3(9),
                v_load: v3(12),
                taut: false,
                specific_force: self.state.specific_force,
            };
        }
        self.t += h;
        if !self.state.taut {
            self.cable_constraint(f_t);
        }
        self.ground_contact(h, resting);
        // The step's mean acceleration, less gravity, in the step's mean body frame (R at
        // both ends averaged: second order in the step, as the mean is).
        let r = rotation_matrix(self.state.euler.x, self.state.euler.y, self.state.euler.z);
        let a = (self.state.v_ned() - v_before) / h;
        self.state.specific_force =
            (r + r_before).transpose() * 0.5 * (a - Vector3::new(0.0, 0.0, self.params.g));
    }

    /// Slack cable reaching full length: remove the separating relative velocity along the
    /// cable by an internal impulse (inelastic jerk, momentum conserved), put the bodies
    /// back at distance l about their centre of mass, and go taut if the cable then pulls.
    fn cable_constraint(&mut self, f_t: f64) {
        let p = self.params;
        let delta = self.state.r_load - self.state.r; // vehicle → load
        let d = delta.norm();
        if d < p.cable_length || d == 0.0 {
            return;
        }
        let n = delta / d;
        let m = p.m_f + p.m_l;
        // Positions: share the excess by mass so that the centre of mass does not move.
        let excess = d - p.cable_length;
        let mut r = self.state.r + n * (excess * p.m_l / m);
        let mut r_l = self.state.r_load - n * (excess * p.m_f / m);
        if self.state.r.z >= 0.0 {
            r = self.state.r;
            r_l = r + n * p.cable_length;
        }
        self.state.r = r;
        self.state.r_load = r_l;
        // Velocities: the jerk.
        let rot = rotation_matrix(self.state.euler.x, self.state.euler.y, self.state.euler.z);
        let v_f = rot * self.state.v_body;
        let v_rel = (self.state.v_load - v_f).dot(&n);
        if v_rel > 0.0 {
            let j = p.reduced_mass() * v_rel; // impulse on the load, −n
            let v_f = v_f + n * (j / p.m_f);
            self.state.v_load -= n * (j / p.m_l);
            self.state.v_body = rot.transpose() * v_f;
        }
        if n.z > 1e-3 && self.tension_3d(&self.state, f_t) >= 0.0 {
            self.state.taut = true;
        }
    }

    /// Neither body below z = 0. The load rests on the ground with Coulomb friction; the
    /// vehicle stands on its legs (level, at rest) when pressed into the ground.
    fn ground_contact(&mut self, h: f64, resting: Option<Vector3<f64>>) {
        let p = self.params;
        let mut broke_taut = false;
        if self.state.r_load.z >= 0.0 {
            if self.state.taut && self.state.v_load.z > 0.0 {
                broke_taut = true;
            }
            if !self.state.taut || broke_taut {
                self.state.r_load.z = 0.0;
                self.state.v_load.z = self.state.v_load.z.min(0.0);
                let vh = Vector3::new(self.state.v_load.x, self.state.v_load.y, 0.0);
                let speed = vh.norm();
                let dv = self.settings.ground_friction * p.g * h;
                if speed <= dv {
                    self.state.v_load.x = 0.0;
                    self.state.v_load.y = 0.0;
                    if let Some(r0) = resting {
                        self.state.r_load.x = r0.x;
                        self.state.r_load.y = r0.y;
                    }
                } else {
                    let k = (speed - dv) / speed;
                    self.state.v_load.x *= k;
                    self.state.v_load.y *= k;
                }
            }
        }
        if self.state.r.z >= 0.0 {
            let v = self.state.v_ned();
            if v.z >= 0.0 || self.state.r.z > 0.0 {
                if self.state.taut {
                    broke_taut = true;
                }
                self.state.r.z = 0.0;
                self.state.v_body = Vector3::zeros();
                self.state.euler.x = 0.0;
                self.state.euler.y = 0.0;
                self.state.rates = Vector3::zeros();
            }
        }
        if broke_taut {
            self.state.taut = false;
            if self.state.r_load.z > 0.0 {
                self.state.r_load.z = 0.0;
            }
        }
    }
}
