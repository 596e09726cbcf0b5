//! The controller interface shared by the LQR and the MPC: one call per tick, from the
//! state and the time along the reference to a clipped, finite input, plus what the
//! solver did. A pure algorithm: the caller passes time in and measures compute time.

use super::lqr::{clip_input, Lqr};
use super::reference::Reference;
use crate::model::{Input, Limits, State, NU, NX};
use nalgebra::SMatrix;
use serde::Serialize;

/// How a QP solve ended (mirrors the solver's own status; the LQR reports `NotApplicable`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum SolveStatus {
    Solved,
    AlmostSolved,
    MaxIterations,
    MaxTime,
    PrimalInfeasible,
    DualInfeasible,
    NumericalError,
    InsufficientProgress,
    /// No QP was solved (the LQR).
    NotApplicable,
}

impl SolveStatus {
    /// Whether the solution may be applied.
    pub fn is_ok(self) -> bool {
        matches!(self, SolveStatus::Solved | SolveStatus::NotApplicable)
    }
    pub fn as_str(self) -> &'static str {
        match self {
            SolveStatus::Solved => "solved",
            SolveStatus::AlmostSolved => "almost_solved",
            SolveStatus::MaxIterations => "max_iterations",
            SolveStatus::MaxTime => "max_time",
            SolveStatus::PrimalInfeasible => "primal_infeasible",
            SolveStatus::DualInfeasible => "dual_infeasible",
            SolveStatus::NumericalError => "numerical_error",
            SolveStatus::InsufficientProgress => "insufficient_progress",
            SolveStatus::NotApplicable => "not_applicable",
        }
    }
}

/// What the tick applied when the solve was not usable.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Fallback {
    /// The fresh solution was applied.
    None,
    /// The previous plan, shifted by `age` ticks.
    ShiftedPlan { age: u32 },
    /// The LQR law, after the shifted plan ran out.
    Lqr,
}

/// One tick's output.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Command {
    /// The input to apply: FRD body rates [rad/s] and collective thrust [N], within
    /// Table 1 and always finite.
    pub u: Input,
    pub status: SolveStatus,
    /// Solver iterations (0 for the LQR).
    pub iterations: u32,
    pub fallback: Fallback,
}

/// A controller evaluated once per tick.
pub trait Controller: Send {
    /// `lqr` or `mpc`.
    fn name(&self) -> &'static str;
    /// The solver backend's name (`none` for the LQR).
    fn solver_name(&self) -> &'static str {
        "none"
    }
    /// The command at time `t` [s] along `reference`, from state `x` (NED/FRD, eq. 19).
    fn compute(&mut self, t: f64, x: &State, reference: &dyn Reference) -> Command;
    /// ∂u/∂x of the command where no bound is active, for correcting a command solved
    /// ahead ([`crate::mpc::ahead`]); `None`: this controller cannot be solved ahead.
    fn feedback_gain(&self) -> Option<SMatrix<f64, NU, NX>> {
        None
    }
}

/// The controller chosen on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum ControllerKind {
    Lqr,
    Mpc,
}

/// The LQR baseline as a [`Controller`].
pub struct LqrController {
    pub lqr: Lqr,
    limits: Limits,
}

impl LqrController {
    pub fn new(lqr: Lqr, limits: Limits) -> Self {
        LqrController { lqr, limits }
    }
}

impl Controller for LqrController {
    fn name(&self) -> &'static str {
        "lqr"
    }
    fn feedback_gain(&self) -> Option<SMatrix<f64, NU, NX>> {
        // u = u₀ − K (x − x*).
        Some(-self.lqr.k)
    }
    fn compute(&mut self, t: f64, x: &State, reference: &dyn Reference) -> Command {
        let u = self.lqr.control(x, &reference.state(t));
        Command {
            u: clip_input(&u, &self.limits, &self.lqr.u0),
            status: SolveStatus::NotApplicable,
            iterations: 0,
            fallback: Fallback::None,
        }
    }
}
