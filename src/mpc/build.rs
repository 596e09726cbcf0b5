//! The controller and QP backend that a configuration names: the LQR baseline, or the
//! paper's MPC on Clarabel or on the structure-exploiting Riccati solver, built from the
//! model (Table 3), Table 1's limits and the controller's weights. The command line, the
//! tests and the fuzz targets all build their controllers here.

use super::{
    clarabel_qp::ClarabelQp, config::mpc_problem, riccati::RiccatiQp, Controller, ControllerConfig,
    ControllerKind, Lqr, LqrController, MpcController, MpcProblem, QpSolver,
};
use crate::model::{Limits, Params};
use thiserror::Error;

/// The QP backends [`solver`] builds, by name.
pub const SOLVERS: [&str; 2] = ["clarabel", "riccati"];

/// Why a controller could not be built.
#[derive(Debug, Error)]
pub enum BuildError {
    /// No QP backend of that name ([`SOLVERS`] lists them).
    #[error("unknown QP solver `{0}`; available: {list}", list = SOLVERS.join(", "))]
    UnknownSolver(String),
    /// The LQR or the QP could not be set up from the model, limits and weights.
    #[error("{0}")]
    Setup(String),
}

/// Build the QP backend named `name` (one of [`SOLVERS`]) for `problem`.
pub fn solver(problem: &MpcProblem, name: &str) -> Result<Box<dyn QpSolver>, BuildError> {
    match name {
        "clarabel" => Ok(Box::new(
            ClarabelQp::new(problem).map_err(|e| BuildError::Setup(e.to_string()))?,
        )),
        "riccati" => Ok(Box::new(RiccatiQp::new(problem))),
        other => Err(BuildError::UnknownSolver(other.to_string())),
    }
}

/// Whether the MPC's solve keeps the wall-clock limit of its settings
/// ([`MpcProblem::time_limit_s`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SolveTime {
    /// The settings' limit: for flight, where a late command is a wrong one.
    Limited,
    /// No wall-clock limit: for `slung replay`, whose results must depend on the data only.
    Unlimited,
}

/// Build the controller `kind`, its MPC (if any) on the QP backend `solver_name`.
pub fn controller(
    model: &Params,
    limits: &Limits,
    weights: &ControllerConfig,
    kind: ControllerKind,
    solver_name: &str,
    time: SolveTime,
) -> Result<Box<dyn Controller>, BuildError> {
    let lqr = Lqr::new(model, limits, &weights.q_x, &weights.q_u)
        .map_err(|e| BuildError::Setup(e.to_string()))?;
    match kind {
        ControllerKind::Lqr => Ok(Box::new(LqrController::new(lqr, *limits))),
        ControllerKind::Mpc => {
            let mut problem = mpc_problem(model, limits, weights);
            if time == SolveTime::Unlimited {
                problem.time_limit_s = f64::INFINITY;
            }
            let backend = solver(&problem, solver_name)?;
            Ok(Box::new(MpcController::new(
                problem,
                backend,
                lqr,
                *limits,
                weights.fallback_plan_s,
            )))
        }
    }
}
