//! The MPC's QP on Clarabel's interior-point method. The sparse problem is built once at
//! start-up; each tick changes only the vectors q (the reference preview) and b (the
//! measured state), through Clarabel's data-update API with presolve off and structural
//! zeros kept, so there is no re-allocation and no new symbolic factorisation.
//!
//! Variable layout: z = [δū_0…δū_{M−1}, x̄_1…x̄_N, σ_1…σ_N] (x̄_0 stays out: it is data).
//! Rows: 13 N dynamics equalities (zero cone), then nonnegative rows for the input boxes,
//! the softened state bounds and σ ≥ 0.

use super::controller::SolveStatus;
use super::problem::{MpcProblem, Plan, QpSolver, SolveInfo, BOUNDED, NB};
use crate::model::{State, NU, NX};
use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};

/// Formulation choices, kept switchable so that their effect can be measured
/// (`benches/mpc.rs`). The defaults are the fastest measured.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ClarabelOptions {
    /// Leave the exact zeros of A_d and B_d out of the constraint matrix.
    pub drop_model_zeros: bool,
    /// Make x̄_0 a variable fixed by 13 equality rows (the textbook layout) instead of
    /// folding A_d x₀ into b.
    pub x0_variable: bool,
}

impl Default for ClarabelOptions {
    fn default() -> Self {
        ClarabelOptions {
            drop_model_zeros: true,
            x0_variable: false,
        }
    }
}

/// The Clarabel backend.
pub struct ClarabelQp {
    problem: MpcProblem,
    solver: DefaultSolver<f64>,
    q: Vec<f64>,
    b: Vec<f64>,
    n_u: usize,
    /// Index of the first state block held as a variable: 0 with x̄_0 a variable, else 1.
    x_first: usize,
}

/// Clarabel refused the problem at set-up.
#[derive(Debug, thiserror::Error)]
#[error("clarabel set-up failed: {0}")]
pub struct ClarabelSetupError(pub String);

impl ClarabelQp {
    #[inline]
    fn iu(&self, j: usize) -> usize {
        NU * j
    }
    #[inline]
    fn ix(&self, j: usize) -> usize {
        self.n_u + NX * (j - self.x_first)
    }

    /// Build the QP once, in the default formulation.
    pub fn new(problem: &MpcProblem) -> Result<Self, ClarabelSetupError> {
        Self::with_options(problem, ClarabelOptions::default())
    }

    /// Build the QP once, in a chosen formulation.
    pub fn with_options(
        problem: &MpcProblem,
        opts: ClarabelOptions,
    ) -> Result<Self, ClarabelSetupError> {
        let pr = problem.clone();
        let (n, m) = (pr.n, pr.m);
        let x_first = usize::from(!opts.x0_variable);
        let n_u = NU * m;
        let n_x = NX * (n + 1 - x_first);
        let n_s = NB * n;
        let nvar = n_u + n_x + n_s;
        let iu = |j: usize| NU * j;
        let ix = |j: usize| n_u + NX * (j - x_first);
        let is = |j: usize| n_u + n_x + NB * (j - 1);
        // P (upper triangle; diagonal here).
        let mut pi = Vec::new();
        let mut pv = Vec::new();
        for j in 0..m {
            // ū_{M−1} is held for steps M−1…N−1: it is counted N−M+1 times.
            let mult = if j == m - 1 { (n - m + 1) as f64 } else { 1.0 };
            for k in 0..NU {
                pi.push(iu(j) + k);
                pv.push(2.0 * pr.r[k] * mult);
            }
        }
        for j in x_first..=n {
            let w = if j == n { &pr.p } else { &pr.q };
            for k in 0..NX {
                pi.push(ix(j) + k);
                pv.push(2.0 * w[k]);
            }
        }
        for j in 1..=n {
            for k in 0..NB {
                pi.push(is(j) + k);
                pv.push(2.0 * pr.soft_l2);
            }
        }
        let p_mat = CscMatrix::new_from_triplets(nvar, nvar, pi.clone(), pi, pv);
        // Constraints.
        let (mut ai, mut aj, mut av) = (Vec::new(), Vec::new(), Vec::new());
        let mut push = |r: usize, c: usize, v: f64| {
            ai.push(r);
            aj.push(c);
            av.push(v);
        };
        let mut b = Vec::new();
        let mut row = 0;
        if opts.x0_variable {
            // x̄_0 = x₀.
            for r in 0..NX {
                push(r, ix(0) + r, 1.0);
                b.push(0.0);
            }
            row += NX;
        }
        let keep = |v: f64| v != 0.0 || !opts.drop_model_zeros;
        // Dynamics: x̄_{j+1} − A x̄_j − B δū_j = (j = 0 with x̄_0 as data: A x₀).
        for j in 0..n {
            for r in 0..NX {
                push(row + r, ix(j + 1) + r, 1.0);
                // A_d and B_d never change after set-up, so their exact zeros (123 of
                // A_d's 169 entries, 39 of B_d's 52) can be left out of the pattern.
                if j >= x_first {
                    for c in 0..NX {
                        if keep(pr.a[(r, c)]) {
                            push(row + r, ix(j) + c, -pr.a[(r, c)]);
                        }
                    }
                }
                for c in 0..NU {
                    if keep(pr.b[(r, c)]) {
                        push(row + r, iu(pr.u_index(j)) + c, -pr.b[(r, c)]);
                    }
                }
                b.push(0.0);
            }
            row += NX;
        }
        let n_eq = row;
        // Input boxes: δū ≤ u_max − u₀, −δū ≤ u₀ − u_min.
        for j in 0..m {
            for k in 0..NU {
                push(row, iu(j) + k, 1.0);
                b.push(pr.u_max[k] - pr.u0[k]);
                row += 1;
                push(row, iu(j) + k, -1.0);
                b.push(pr.u0[k] - pr.u_min[k]);
                row += 1;
            }
        }
        // Soft state bounds: x − σ ≤ hi, −x − σ ≤ −lo, −σ ≤ 0.
        for j in 1..=n {
            for (k, &i) in BOUNDED.iter().enumerate() {
                push(row, ix(j) + i, 1.0);
                push(row, is(j) + k, -1.0);
                b.push(pr.x_max[k]);
                row += 1;
                push(row, ix(j) + i, -1.0);
                push(row, is(j) + k, -1.0);
                b.push(-pr.x_min[k]);
                row += 1;
                push(row, is(j) + k, -1.0);
                b.push(0.0);
                row += 1;
            }
        }
        let n_ineq = row - n_eq;
        let a_mat = CscMatrix::new_from_triplets(row, nvar, ai, aj, av);
        let mut q = vec![0.0; nvar];
        for j in 1..=n {
            for k in 0..NB {
                q[is(j) + k] = pr.soft_l1;
            }
        }
        let cones = [
            SupportedConeT::ZeroConeT(n_eq),
            SupportedConeT::NonnegativeConeT(n_ineq),
        ];
        let settings: DefaultSettings<f64> = DefaultSettingsBuilder::default()
            .verbose(false)
            .presolve_enable(false)
            .input_sparse_dropzeros(false)
            .max_iter(pr.max_iterations)
            .time_limit(pr.time_limit_s)
            .build()
            .map_err(|e| ClarabelSetupError(e.to_string()))?;
        let mut solver = DefaultSolver::new(&p_mat, &q, &a_mat, &b, &cones, settings)
            .map_err(|e| ClarabelSetupError(e.to_string()))?;
        reset_clock(&mut solver);
        if !solver.is_data_update_allowed() {
            return Err(ClarabelSetupError(
                "data updates are not allowed (presolve or zero dropping active)".into(),
            ));
        }
        Ok(ClarabelQp {
            problem: pr,
            solver,
            q,
            b,
            n_u,
            x_first,
        })
    }

    /// Number of variables and constraint rows of the QP.
    pub fn size(&self) -> (usize, usize) {
        (self.q.len(), self.b.len())
    }
}

/// Clarabel (0.11) checks its time limit against the sum of all its top-level timers, and
/// only the "solve" timer is reset by a new solve: the one-off "setup" time and the
/// "post-process" time of every earlier solve stay on the clock, so after a few thousand
/// solves every solve would stop at iteration 0 with `MaxTime`. Reset both before each
/// solve, so that the limit covers that solve alone. (No allocation: the keys exist.)
fn reset_clock(solver: &mut DefaultSolver<f64>) {
    if let Some(t) = solver.timers.as_mut() {
        t.reset_timer("setup");
        t.reset_timer("post-process");
    }
}

/// Map Clarabel's status onto ours.
pub fn map_status(s: SolverStatus) -> SolveStatus {
    match s {
        SolverStatus::Solved => SolveStatus::Solved,
        SolverStatus::AlmostSolved => SolveStatus::AlmostSolved,
        SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => {
            SolveStatus::PrimalInfeasible
        }
        SolverStatus::DualInfeasible | SolverStatus::AlmostDualInfeasible => {
            SolveStatus::DualInfeasible
        }
        SolverStatus::MaxIterations => SolveStatus::MaxIterations,
        SolverStatus::MaxTime => SolveStatus::MaxTime,
        SolverStatus::InsufficientProgress => SolveStatus::InsufficientProgress,
        SolverStatus::NumericalError
        | SolverStatus::Unsolved
        | SolverStatus::CallbackTerminated => SolveStatus::NumericalError,
    }
}

impl QpSolver for ClarabelQp {
    fn name(&self) -> &'static str {
        "clarabel"
    }

    fn solve(&mut self, x0: &State, refs: &[State], plan: &mut Plan) -> SolveInfo {
        let n = self.problem.n;
        // q: −2 W x*_j on the state blocks.
        for (j, r) in refs.iter().enumerate().take(n + 1).skip(self.x_first) {
            let w = if j == n {
                &self.problem.p
            } else {
                &self.problem.q
            };
            let base = self.ix(j);
            for k in 0..NX {
                self.q[base + k] = -2.0 * w[k] * r[k];
            }
        }
        // b: the first block carries x₀ (x̄_0 a variable) or A x₀ (x̄_0 as data).
        if self.x_first == 0 {
            self.b[..NX].copy_from_slice(x0.as_slice());
        } else {
            let ax0 = self.problem.a * x0;
            self.b[..NX].copy_from_slice(ax0.as_slice());
        }
        if self.solver.update_q(&self.q).is_err() || self.solver.update_b(&self.b).is_err() {
            return SolveInfo {
                status: SolveStatus::NumericalError,
                iterations: 0,
            };
        }
        reset_clock(&mut self.solver);
        self.solver.solve();
        let sol = &self.solver.solution;
        let status = map_status(sol.status);
        for j in 0..self.problem.m {
            let i = self.iu(j);
            for k in 0..NU {
                plan.u[j][k] = self.problem.u0[k] + sol.x[i + k];
            }
        }
        plan.x[0] = *x0;
        for j in 1..=n {
            let i = self.ix(j);
            plan.x[j] = State::from_column_slice(&sol.x[i..i + NX]);
        }
        plan.objective = self.problem.objective(x0, refs, &plan.u);
        SolveInfo {
            status,
            iterations: sol.iterations,
        }
    }
}
