//! Controller settings: Table 2 (rates and horizons) and the weights of eqs. (37)–(38),
//! plus the real-time and soft-constraint choices of this implementation.

use crate::model::{NU, NX};
use crate::validate::{self, ConfigError};
use serde::{Deserialize, Serialize};

/// Settings of the LQR and MPC controllers.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerConfig {
    /// Controller update rate 1/T_s [Hz] (Table 2: 80).
    pub update_rate_hz: f64,
    /// Prediction horizon T_p [s] (Table 2: 5).
    pub prediction_horizon_s: f64,
    /// Prediction step δ [s] (Table 2: 0.1).
    pub step_s: f64,
    /// Control horizon T_c [s] (Table 2: 5); inputs beyond it hold ū_M (eq. 31).
    pub control_horizon_s: f64,
    /// State weight Q_x diagonal, eq. (37), order (x y z u v w φ θ ψ x_L y_L u_L v_L)
    /// [1/m², 1/(m/s)², 1/rad²]. The terminal weight is P = Q_x.
    ///
    /// The default is the paper's but for ψ: 1e-2, not 1e-6. In the hover linearisation
    /// yaw is decoupled (ψ̇ = r), so its weight sets the yaw loop alone: with the paper's
    /// 1e-6 against Q_u's 1e-2 on r its time constant is about 100 s, i.e. yaw is not
    /// held at all. On ArduCopter SITL a yaw disturbance then turned the vehicle 190° in
    /// 10 s, and the ψ = 0 linearisation put roll and pitch on the wrong axes: the vehicle
    /// flew 9 m out of the geofence. With 1e-2 the time constant is about 1 s and the
    /// other modes are unchanged (tests/suite/lqr.rs).
    pub q_x: [f64; NX],
    /// Input weight Q_u diagonal, eq. (38), order (p q r f_T − f_T,0) [1/(rad/s)², 1/N²].
    pub q_u: [f64; NU],
    /// Linear penalty on the slack of a softened state bound [1/m or 1/rad]. Larger than
    /// any multiplier of the hard problem, so the soft problem has the hard solution
    /// whenever that one exists (exact penalty).
    pub soft_l1: f64,
    /// Quadratic penalty on the same slack [1/m² or 1/rad²].
    pub soft_l2: f64,
    /// Fraction of the tick period 1/update_rate given to the solver as its time limit [-].
    pub deadline_fraction: f64,
    /// Iteration limit of the QP solver [-].
    pub max_iterations: u32,
    /// After a failed solve, the last good plan is applied (shifted to the current time)
    /// for at most this long before the LQR takes over [s].
    pub fallback_plan_s: f64,
}

impl Default for ControllerConfig {
    fn default() -> Self {
        ControllerConfig {
            update_rate_hz: 80.0,
            prediction_horizon_s: 5.0,
            step_s: 0.1,
            control_horizon_s: 5.0,
            // The paper's eq. (37), but ψ weighted 1e-2 instead of 1e-6: see `q_x`.
            q_x: [
                0.1, 0.1, 1.0, 1e-6, 1e-6, 1e-6, 1e-6, 1e-6, 1e-2, 1.0, 1.0, 1e-6, 1e-6,
            ],
            q_u: [1e-2; NU],
            soft_l1: 1e4,
            soft_l2: 1e4,
            deadline_fraction: 0.8,
            max_iterations: 100,
            fallback_plan_s: 0.5,
        }
    }
}

fn whole_steps(field: &str, horizon: f64, step: f64) -> Result<usize, ConfigError> {
    validate::positive(field, horizon)?;
    let n = horizon / step;
    let r = n.round();
    if (n - r).abs() > 1e-9 * n.max(1.0) || r < 1.0 {
        return Err(ConfigError::new(
            field,
            horizon,
            format!("must be a whole number (>= 1) of prediction steps step_s = {step} s (got {n} steps)"),
        ));
    }
    Ok(r as usize)
}

impl ControllerConfig {
    /// Tick period T_s [s].
    pub fn tick_s(&self) -> f64 {
        1.0 / self.update_rate_hz
    }
    /// Prediction steps N = T_p/δ.
    pub fn n_predict(&self) -> usize {
        (self.prediction_horizon_s / self.step_s).round() as usize
    }
    /// Control steps M = T_c/δ.
    pub fn n_control(&self) -> usize {
        (self.control_horizon_s / self.step_s).round() as usize
    }
    /// The solver's time limit [s].
    pub fn time_limit_s(&self) -> f64 {
        self.deadline_fraction * self.tick_s()
    }

    /// Check every field; `prefix` is the TOML section name.
    pub fn validate(&self, prefix: &str) -> Result<(), ConfigError> {
        let f = |n: &str| format!("{prefix}.{n}");
        validate::within(&f("update_rate_hz"), self.update_rate_hz, 1.0, 1000.0)?;
        validate::positive(&f("step_s"), self.step_s)?;
        let n = whole_steps(
            &f("prediction_horizon_s"),
            self.prediction_horizon_s,
            self.step_s,
        )?;
        let m = whole_steps(&f("control_horizon_s"), self.control_horizon_s, self.step_s)?;
        if m > n {
            return Err(ConfigError::new(
                f("control_horizon_s"),
                self.control_horizon_s,
                format!(
                    "must not exceed prediction_horizon_s = {}",
                    self.prediction_horizon_s
                ),
            ));
        }
        if n > 400 {
            return Err(ConfigError::new(
                f("prediction_horizon_s"),
                self.prediction_horizon_s,
                format!("gives {n} steps; at most 400 are supported"),
            ));
        }
        validate::non_negative_all(&f("q_x"), &self.q_x)?;
        for (i, q) in self.q_u.iter().enumerate() {
            validate::positive(&format!("{}[{i}]", f("q_u")), *q)?;
        }
        validate::non_negative(&f("soft_l1"), self.soft_l1)?;
        validate::positive(&f("soft_l2"), self.soft_l2)?;
        validate::within(&f("deadline_fraction"), self.deadline_fraction, 0.05, 1.0)?;
        validate::within(
            &f("fallback_plan_s"),
            self.fallback_plan_s,
            0.0,
            self.control_horizon_s,
        )?;
        if self.max_iterations == 0 {
            return Err(ConfigError::new(f("max_iterations"), 0, "must be >= 1"));
        }
        Ok(())
    }
}

/// Build the MPC problem description of eqs. (28)–(32) from the configuration.
pub fn mpc_problem(
    params: &crate::model::Params,
    limits: &crate::model::Limits,
    c: &ControllerConfig,
) -> crate::mpc::MpcProblem {
    let lin = crate::model::hover_linearisation(params);
    let d = crate::model::discretise(&lin, c.step_s);
    crate::mpc::MpcProblem::new(
        &d,
        c.n_predict(),
        c.n_control(),
        &c.q_x,
        &c.q_u,
        crate::model::hover_input(params),
        limits,
        c.soft_l1,
        c.soft_l2,
        c.max_iterations,
        c.time_limit_s(),
    )
}
