//! The receding-horizon controller of section 3: every tick it samples the reference
//! preview x\*(t + jδ), j = 0…N (section 4.2), solves the QP of eqs. (28)–(32) and applies
//! ū_0. A solve that does not return `Solved` falls back, in order, to the last good plan
//! shifted to the current time (for at most `fallback_plan_s`), then to the LQR law. The
//! output is always clipped to Table 1 and finite.

use super::controller::{Command, Controller, Fallback, SolveStatus};
use super::lqr::{clip_input, wrap_angle, Lqr};
use super::problem::{MpcProblem, Plan, QpSolver};
use super::reference::Reference;
use crate::model::{idx, Input, Limits, State, NU, NX};
use nalgebra::SMatrix;

/// The MPC as a [`Controller`].
pub struct MpcController {
    problem: MpcProblem,
    solver: Box<dyn QpSolver>,
    lqr: Lqr,
    limits: Limits,
    refs: Vec<State>,
    plan: Plan,
    good: Plan,
    good_t: Option<f64>,
    fallback_plan_s: f64,
    /// K₀ of the unconstrained problem ([`super::ahead::stage_gain`]).
    gain: Option<SMatrix<f64, NU, NX>>,
    /// Ticks that applied a fallback.
    pub fallbacks: u64,
}

impl MpcController {
    pub fn new(
        problem: MpcProblem,
        solver: Box<dyn QpSolver>,
        lqr: Lqr,
        limits: Limits,
        fallback_plan_s: f64,
    ) -> Self {
        let plan = Plan::new(&problem);
        MpcController {
            gain: super::ahead::stage_gain(&problem),
            refs: vec![State::zeros(); problem.n + 1],
            good: plan.clone(),
            plan,
            problem,
            solver,
            lqr,
            limits,
            good_t: None,
            fallback_plan_s,
            fallbacks: 0,
        }
    }

    /// The plan of the last solve (whatever its status).
    pub fn last_plan(&self) -> &Plan {
        &self.plan
    }

    /// The reference preview of the last tick.
    pub fn last_preview(&self) -> &[State] {
        &self.refs
    }

    /// The problem description.
    pub fn problem(&self) -> &MpcProblem {
        &self.problem
    }

    fn fallback(&mut self, t: f64, x: &State, x_ref: &State) -> (Input, Fallback) {
        self.fallbacks += 1;
        if let Some(t0) = self.good_t {
            let age = t - t0;
            let j = (age / self.problem.dt + 1e-9).floor() as usize;
            if age >= 0.0 && age <= self.fallback_plan_s && j < self.problem.m {
                let ticks = (age * 1e3).round() as u32;
                return (self.good.u[j], Fallback::ShiftedPlan { age: ticks });
            }
        }
        (self.lqr.control(x, x_ref), Fallback::Lqr)
    }
}

impl Controller for MpcController {
    fn name(&self) -> &'static str {
        "mpc"
    }
    fn solver_name(&self) -> &'static str {
        self.solver.name()
    }
    fn feedback_gain(&self) -> Option<SMatrix<f64, NU, NX>> {
        self.gain
    }

    fn compute(&mut self, t: f64, x: &State, reference: &dyn Reference) -> Command {
        reference.sample_horizon(t, self.problem.dt, &mut self.refs);
        let mut x0 = *x;
        // Put the measured yaw on the branch nearest the reference's.
        x0[idx::PSI] = self.refs[0][idx::PSI] + wrap_angle(x[idx::PSI] - self.refs[0][idx::PSI]);
        let (status, iterations) = if x0.iter().all(|v| v.is_finite()) {
            let info = self.solver.solve(&x0, &self.refs, &mut self.plan);
            (info.status, info.iterations)
        } else {
            (SolveStatus::NumericalError, 0)
        };
        let finite = self.plan.u[0].iter().all(|v| v.is_finite());
        let (u, fallback) = if status == SolveStatus::Solved && finite {
            self.good.u.clone_from_slice(&self.plan.u);
            self.good_t = Some(t);
            (self.plan.u[0], Fallback::None)
        } else {
            let r0 = self.refs[0];
            self.fallback(t, &x0, &r0)
        };
        Command {
            u: clip_input(&u, &self.limits, &self.lqr.u0),
            status,
            iterations,
            fallback,
        }
    }
}
