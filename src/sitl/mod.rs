//! The simulated vehicle: the nonlinear plant with cable slack, ground contact, a rate loop
//! and fault injection, and a simulated PX4/ArduPilot autopilot answering over MAVLink.
//! Builds on `model` and `link`.
//!
//! - [`plant`]: the physics (pure, time as input).
//! - [`autopilot`]: the PX4/ArduPilot state machine and telemetry (pure).
//! - [`mocap`]: the simulated motion-capture system (pure).
//! - [`netsim`]: link latency and packet loss (pure).
//! - [`vehicle`]: all of the above composed, with its configuration (pure).
//! - [`server`]: the async UDP server running a [`vehicle::Sim`] against a clock.

pub mod autopilot;
pub mod mocap;
pub mod netsim;
pub mod payload;
pub mod plant;
pub mod server;
pub mod vehicle;

pub use autopilot::{Autopilot, AutopilotSettings, FlightMode, Personality};
pub use plant::{Plant, PlantSettings, PlantState};
pub use vehicle::{Sim, SitlConfig, Snapshot};
