//! `slung fly`: offboard control of a real (or simulated) PX4/ArduPilot vehicle carrying a
//! slung load — the desktop controller of the paper's section 5, over MAVLink. Composes
//! `model`, `mpc`, `estimator` and `link`.
//!
//! Pure pieces, time as input: [`sequencer`] (phases of the flight), [`failsafe`] (the
//! rules), [`integrator`] (the z integrator of section 5.1), [`output`] (clamp, NaN
//! refusal, newtons → normalised thrust), [`config`] (`[fly]` settings). The thin async
//! adapter that moves packets is [`run`].
//!
//! Units are SI. Frames: NED inertial (z down, height = −z), FRD body.

pub mod config;
pub mod failsafe;
pub mod integrator;
pub mod output;
pub mod record;
pub mod run;
pub mod sequencer;

pub use config::{FlyConfig, ZIntegratorConfig};
pub use failsafe::{FailsafeInput, FailsafeReason, Failsafes};
pub use integrator::ZIntegrator;
pub use output::{to_setpoint, OutputError};
pub use sequencer::{
    cable_slack, controller_state, ControlSource, Observation, Phase, PhaseReference, Request,
    Segment, Sequencer, SessionView, Step,
};
