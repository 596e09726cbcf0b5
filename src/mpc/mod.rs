//! Control (paper sections 3–4): references and trajectories, the LQR baseline, the
//! constrained linear MPC with its QP solvers, offset-free MPC's disturbance observer, and
//! the paper's z integrator (section 5.1). Builds on `model`.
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
pub mod z_integrator;

pub use ahead::{stage_gain, Ahead};
pub use config::ControllerConfig;
pub use controller::{Command, Controller, ControllerKind, Fallback, LqrController, SolveStatus};
pub use lqr::Lqr;
pub use mpc_controller::MpcController;
pub use offset_free::{OffsetFree, OffsetFreeConfig, OffsetTarget};
pub use problem::{MpcProblem, Plan, QpSolver, SolveInfo};
pub use reference::{CsvTrajectory, FigureEight, Hover, Reference};
pub use sysid::Sysid;
pub use z_integrator::{ZIntegrator, ZIntegratorConfig};
