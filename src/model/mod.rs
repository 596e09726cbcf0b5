//! The physics of the vehicle-plus-load system (paper section 2): parameters (Table 3),
//! the flight envelope (Table 1), the nonlinear dynamics ẋ = f(x, u) of eqs. (2)–(22),
//! RK4 integration, the exact Jacobian, the hover linearisation (eqs. 33–35) and exact
//! zero-order-hold discretisation. Shared by `mpc`, `estimator` and `sitl`; imports no
//! other module of the crate except `validate`.
//!
//! Units are SI. Frames: NED inertial (z down, height = −z), FRD body.

pub mod attitude;
pub mod dynamics;
pub mod geo;
pub mod integrate;
pub mod linear;
pub mod params;
pub mod scalar;

pub use dynamics::{
    f, f_env, hover_input, hover_state, idx, jacobian, load_position, load_velocity, swing_angle,
    tension, Env, Input, State, NU, NX,
};
pub use integrate::{rk4, rk4_env, rk4_ext};
pub use linear::{discretise, hover_linearisation, DiscreteModel, LinearModel};
pub use params::{Limits, Params};
