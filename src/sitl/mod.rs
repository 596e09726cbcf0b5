//! The simulated vehicle: the nonlinear plant with cable slack, ground contact, a rate loop
//! and fault injection, and a simulated PX4/ArduPilot autopilot answering over MAVLink.
//! Builds on `model` and `link`.

pub mod mocap;
