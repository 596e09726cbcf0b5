//! Control (paper sections 3–4): references and trajectories, the LQR baseline, and the
//! constrained linear MPC with its QP solvers. Builds on `model`.
//!
//! Units are SI. Frames: NED inertial (z down, height = −z), FRD body rates.

pub mod ahead;
pub mod build;
pub mod clarabel_qp;
pub mod config;
pub mod controller;
pub mod lqr;
pub mod mpc_controller;
pub mod offset_free;
pub mod problem;
pub mod reference;
pub mod riccati;
pub mod sysid;

pub use ahead::{stage_gain, Ahead};
pub use config::ControllerConfig;
pub use controller::{Command, Controller, ControllerKind, Fallback, LqrController, SolveStatus};
pub use lqr::Lqr;
pub use mpc_controller::MpcController;
pub use offset_free::{OffsetFree, OffsetFreeConfig, OffsetTarget};
pub use problem::{MpcProblem, Plan, QpSolver, SolveInfo};
pub use reference::{CsvTrajectory, FigureEight, Hover, Reference};
pub use sysid::Sysid;
