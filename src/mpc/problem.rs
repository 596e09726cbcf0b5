//! The optimal-control problem of eqs. (28)–(32) on the ZOH-discretised hover model, as a
//! backend-neutral description, and the interface every QP backend implements.
//!
//! Decision variables are the input deviations δū_j = ū_j − u₀, j = 0…M−1 (ū_j = ū_{M−1}
//! for j ≥ M, eq. 31), the predicted states x̄_1…x̄_N (x̄_0 = x_k is data, not a variable)
//! and one slack per softened state bound and stage. Prediction, absolute states:
//! x̄_{j+1} = A_d x̄_j + B_d δū_j, which is exact for the linear model because every hover
//! equilibrium x_e satisfies A x_e = 0 (eq. 33: the hover position does not matter).
//!
//! State bounds (z, φ, θ of Table 1) are **soft**: each stage j ≥ 1 has slacks σ_j ≥ 0 with
//! lo − σ ≤ x̄_j ≤ hi + σ, priced ρ₁ σ + ρ₂ σ². With ρ₁ above every multiplier of the hard
//! problem this is an exact penalty: when the hard problem is feasible its solution is
//! returned, and when a measured state lies outside the bounds (so the hard problem is
//! infeasible) the QP still has a solution that steers back as fast as the inputs allow.
//! Input bounds are hard: they are physical.
//!
//! Units SI; frames NED/FRD as in [`crate::model::State`].

use crate::model::{idx, DiscreteModel, Input, Limits, State, NU, NX};
use crate::mpc::controller::SolveStatus;
use nalgebra::{SMatrix, SVector};

/// The state components with bounds (Table 1): z, φ, θ.
pub const BOUNDED: [usize; 3] = [idx::Z, idx::PHI, idx::THETA];
/// Number of bounded state components per stage.
pub const NB: usize = BOUNDED.len();

/// Everything a backend needs to build the QP once.
#[derive(Debug, Clone, PartialEq)]
pub struct MpcProblem {
    /// A_d (13×13), ZOH at δ.
    pub a: SMatrix<f64, NX, NX>,
    /// B_d (13×4), ZOH at δ.
    pub b: SMatrix<f64, NX, NU>,
    /// Prediction step δ [s].
    pub dt: f64,
    /// Prediction steps N.
    pub n: usize,
    /// Control steps M ≤ N.
    pub m: usize,
    /// Q_x diagonal (eq. 37); the terminal weight P = Q_x.
    pub q: SVector<f64, NX>,
    /// Terminal weight P diagonal.
    pub p: SVector<f64, NX>,
    /// Q_u diagonal (eq. 38).
    pub r: SVector<f64, NU>,
    /// u₀ = u\* (eq. 36) [rad/s, N].
    pub u0: Input,
    /// Lower / upper input bounds [rad/s, N].
    pub u_min: Input,
    pub u_max: Input,
    /// Lower / upper bounds of the [`BOUNDED`] components [m, rad].
    pub x_min: [f64; NB],
    pub x_max: [f64; NB],
    /// Slack prices ρ₁ [per unit] and ρ₂ [per unit²].
    pub soft_l1: f64,
    pub soft_l2: f64,
    /// Iteration limit and time limit [s] of a solve.
    pub max_iterations: u32,
    pub time_limit_s: f64,
}

impl MpcProblem {
    /// Build from the discrete model, weights and bounds.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        model: &DiscreteModel,
        n: usize,
        m: usize,
        q_x: &[f64; NX],
        q_u: &[f64; NU],
        u0: Input,
        limits: &Limits,
        soft_l1: f64,
        soft_l2: f64,
        max_iterations: u32,
        time_limit_s: f64,
    ) -> Self {
        let q = SVector::<f64, NX>::from_column_slice(q_x);
        MpcProblem {
            a: model.a,
            b: model.b,
            dt: model.dt,
            n,
            m: m.clamp(1, n),
            q,
            p: q,
            r: SVector::<f64, NU>::from_column_slice(q_u),
            u0,
            u_min: Input::from(limits.u_min()),
            u_max: Input::from(limits.u_max()),
            x_min: [limits.z_min, -limits.roll_max, -limits.pitch_max],
            x_max: [limits.z_max, limits.roll_max, limits.pitch_max],
            soft_l1,
            soft_l2,
            max_iterations,
            time_limit_s,
        }
    }

    /// The input index used at prediction step j (eq. 31: ū_j = ū_{M−1} beyond M).
    #[inline]
    pub fn u_index(&self, j: usize) -> usize {
        j.min(self.m - 1)
    }

    /// The objective J of eq. (29) plus the slack price, for an input plan (absolute inputs,
    /// M entries) applied from `x0` against the preview `refs` (N+1 states). The states are
    /// predicted here, so every backend is scored by the same function.
    pub fn objective(&self, x0: &State, refs: &[State], u: &[Input]) -> f64 {
        let mut x = *x0;
        let mut j_sum = 0.0;
        for j in 0..self.n {
            let e = x - refs[j];
            let du = u[self.u_index(j)] - self.u0;
            j_sum += e.component_mul(&self.q).dot(&e) + du.component_mul(&self.r).dot(&du);
            x = self.a * x + self.b * du;
            j_sum += self.slack_cost(&x);
        }
        let e = x - refs[self.n];
        j_sum + e.component_mul(&self.p).dot(&e)
    }

    /// ρ₁ σ + ρ₂ σ² summed over the bounded components of one predicted state.
    pub fn slack_cost(&self, x: &State) -> f64 {
        let mut c = 0.0;
        for (k, &i) in BOUNDED.iter().enumerate() {
            let s = (x[i] - self.x_max[k]).max(self.x_min[k] - x[i]).max(0.0);
            c += self.soft_l1 * s + self.soft_l2 * s * s;
        }
        c
    }
}

/// A solved plan: M absolute inputs, the N+1 predicted states, and the objective.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// ū_0…ū_{M−1}, absolute (p, q, r [rad/s], f_T [N]).
    pub u: Vec<Input>,
    /// x̄_0…x̄_N.
    pub x: Vec<State>,
    /// The objective as reported by [`MpcProblem::objective`].
    pub objective: f64,
}

impl Plan {
    /// An empty plan sized for `problem`.
    pub fn new(problem: &MpcProblem) -> Self {
        Plan {
            u: vec![problem.u0; problem.m],
            x: vec![State::zeros(); problem.n + 1],
            objective: f64::NAN,
        }
    }
}

/// What a backend reports about one solve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolveInfo {
    pub status: SolveStatus,
    pub iterations: u32,
}

/// A QP backend for [`MpcProblem`]: built once, then solved every tick with new data.
pub trait QpSolver: Send {
    /// The name used by `--solver`.
    fn name(&self) -> &'static str;
    /// Solve from `x0` with the preview `refs` (x\*_0…x\*_N); write the plan into `plan`.
    /// Must not allocate on the hot path.
    fn solve(&mut self, x0: &State, refs: &[State], plan: &mut Plan) -> SolveInfo;
}
