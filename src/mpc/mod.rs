//! Control (paper sections 3–4): references and trajectories, the LQR baseline, and the
//! constrained linear MPC with its QP solvers. Builds on `model`.
//!
//! Units are SI. Frames: NED inertial (z down, height = −z), FRD body rates.

pub mod config;
pub mod controller;
pub mod lqr;
pub mod reference;

pub use config::ControllerConfig;
pub use controller::{Command, Controller, ControllerKind, Fallback, LqrController, SolveStatus};
pub use lqr::Lqr;
pub use reference::{CsvTrajectory, FigureEight, Hover, Reference};
