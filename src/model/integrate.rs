//! Fixed-step integration of ẋ = f(x, u) with the input held constant over the step.

use super::dynamics::{f_env, Env, Input, State};
use super::params::Params;
use nalgebra::Vector3;

/// One classical fourth-order Runge–Kutta step of length `dt` [s].
#[inline]
pub fn rk4(p: &Params, x: &State, u: &Input, dt: f64) -> State {
    // f is f_ext without a force, bit for bit (eval is eval_ext with zeros).
    rk4_ext(p, x, u, &Vector3::zeros(), dt)
}

/// Integrate over `duration` [s] in `steps` equal RK4 steps.
pub fn rk4_span(p: &Params, x: &State, u: &Input, duration: f64, steps: usize) -> State {
    let dt = duration / steps.max(1) as f64;
    let mut x = *x;
    for _ in 0..steps.max(1) {
        x = rk4(p, &x, u, dt);
    }
    x
}

/// One RK4 step under an external acceleration `a_ext` of the vehicle, NED [m/s²]
/// ([`super::dynamics::eval_ext`]), held over the step.
#[inline]
pub fn rk4_ext(p: &Params, x: &State, u: &Input, a_ext: &Vector3<f64>, dt: f64) -> State {
    // f_ext is f_env with only the vehicle's force, bit for bit.
    rk4_env(p, x, u, &Env::with_vehicle([a_ext.x, a_ext.y, a_ext.z]), dt)
}

/// One RK4 step in the environment `env` (external forces on both bodies and a wind;
/// [`super::dynamics::Env`]), held over the step.
#[inline]
pub fn rk4_env(p: &Params, x: &State, u: &Input, env: &Env<f64>, dt: f64) -> State {
    let k1 = f_env(p, x, u, env);
    let k2 = f_env(p, &(x + k1 * (0.5 * dt)), u, env);
    let k3 = f_env(p, &(x + k2 * (0.5 * dt)), u, env);
    let k4 = f_env(p, &(x + k3 * dt), u, env);
    x + (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (dt / 6.0)
}
