//! Solving ahead (real-time-iteration style): a tick's QP is solved before its sample
//! arrives, on the state the estimator predicts for the tick, and when the sample comes
//! the command is only corrected to first order, through the MPC's stage-0 feedback gain
//! K₀ = ∂ū₀/∂x̄₀ of the unconstrained problem. The command then leaves a few tens of
//! microseconds after the sample instead of a solve later.
//!
//! The correction works in error coordinates e = x − x\*(t) (yaw wrapped), so that a tick
//! that runs a little earlier or later than predicted is corrected for the reference's
//! motion as well as for the state's: ū₀ ≈ ū₀,ahead + K₀ (e − e_ahead), clipped to Table 1.
//! It is exact for the unconstrained MPC (eqs. 28–31 without the bounds, which is linear
//! in x̄₀ with this gain) and for the LQR; where a bound is active the next tick's solve,
//! again from a fresh prediction, takes it into account (each tick solves its own QP; only
//! its last sample's innovation is linearised).
//!
//! K₀ is computed once from the problem by the Riccati recursion of its unconstrained
//! part (O(N) in 17 × 17 matrices, whatever the horizon): from the end, while the input is
//! held (steps M−1 … N−1, eq. 31), the cost-to-go is a quadratic in (x̄_j, δū_{M−1}),
//! S_j = diag(Q_x, Q_u) + Āᵀ S_{j+1} Ā with Ā = [[A_d, B_d], [0, I]] and S_N = diag(P, 0);
//! at step M−1 the held input is chosen, V_{M−1} = S_xx − S_xu S_uu⁻¹ S_ux; before it the
//! usual recursion V_j = Q_x + AᵀVA − AᵀVB (Q_u + BᵀVB)⁻¹ BᵀVA, each step's gain
//! −(Q_u + BᵀV_{j+1}B)⁻¹ BᵀV_{j+1}A. K₀ is stage 0's (the objective of
//! [`MpcProblem::objective`] without its slacks).
//!
//! Pure: time is an argument. Units SI; frames NED inertial, FRD body (as
//! [`crate::model::State`]).

use super::controller::{Command, Controller};
use super::lqr::{clip_input, state_error};
use super::problem::MpcProblem;
use super::reference::Reference;
use crate::model::{Limits, State, NU, NX};
use nalgebra::SMatrix;

/// K₀ = ∂ū₀/∂x̄₀ of `problem` without its bounds (see the module doc) [rad/s or N per
/// state unit]. `None` if a step's input Hessian is not positive definite (Q_u must be
/// positive; [`crate::mpc::ControllerConfig::validate`] checks it) or the gain not finite.
pub fn stage_gain(problem: &MpcProblem) -> Option<SMatrix<f64, NU, NX>> {
    const NZ: usize = NX + NU;
    let (n, m) = (problem.n, problem.m.min(problem.n));
    if n == 0 || m == 0 {
        return None;
    }
    let (a, b) = (problem.a, problem.b);
    let q = SMatrix::<f64, NX, NX>::from_diagonal(&problem.q);
    let r = SMatrix::<f64, NU, NU>::from_diagonal(&problem.r);
    // The held input's steps: z = (x̄, δū_{M−1}), z⁺ = Ā z.
    let mut abar = SMatrix::<f64, NZ, NZ>::identity();
    abar.fixed_view_mut::<NX, NX>(0, 0).copy_from(&a);
    abar.fixed_view_mut::<NX, NU>(0, NX).copy_from(&b);
    let mut stage = SMatrix::<f64, NZ, NZ>::zeros();
    stage.fixed_view_mut::<NX, NX>(0, 0).copy_from(&q);
    stage.fixed_view_mut::<NU, NU>(NX, NX).copy_from(&r);
    let mut s = SMatrix::<f64, NZ, NZ>::zeros();
    s.fixed_view_mut::<NX, NX>(0, 0)
        .copy_from(&SMatrix::<f64, NX, NX>::from_diagonal(&problem.p));
    for _ in (m - 1)..n {
        s = stage + abar.transpose() * s * abar;
        s = (s + s.transpose()) * 0.5;
    }
    let s_xx = s.fixed_view::<NX, NX>(0, 0).into_owned();
    let s_ux = s.fixed_view::<NU, NX>(NX, 0).into_owned();
    let s_uu = s.fixed_view::<NU, NU>(NX, NX).into_owned();
    let chol = s_uu.cholesky()?;
    let mut k = -chol.solve(&s_ux);
    let mut v = s_xx + s_ux.transpose() * k;
    // The free inputs' steps M−2 … 0.
    for _ in 0..(m - 1) {
        v = (v + v.transpose()) * 0.5;
        let h = r + b.transpose() * v * b;
        let g = b.transpose() * v * a;
        k = -h.cholesky()?.solve(&g);
        v = q + a.transpose() * v * a + g.transpose() * k;
    }
    k.iter().all(|x| x.is_finite()).then_some(k)
}

/// A command solved ahead of its tick (see the module doc).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ahead {
    /// The time the ahead solve planned from [s]: the predicted tick's time plus the
    /// command delay.
    pub t: f64,
    /// The state handed to the controller there (NED/FRD, SI).
    pub x: State,
    /// The reference there, x\*(t).
    pub x_ref: State,
    /// The controller's command from `x` at `t` (Table 1, finite).
    pub cmd: Command,
}

impl Ahead {
    /// Solve ahead: `controller`'s command from the predicted state `x` at `t` [s].
    pub fn solve(
        controller: &mut dyn Controller,
        t: f64,
        x: &State,
        reference: &dyn Reference,
    ) -> Ahead {
        Ahead {
            t,
            x: *x,
            x_ref: reference.state(t),
            cmd: controller.compute(t, x, reference),
        }
    }

    /// The command at `t` [s] from the state `x` that the tick's fresh sample gives:
    /// ū₀,ahead + K₀ (e − e_ahead), e = x − x\*(t), clipped to `limits` (a non-finite
    /// correction keeps the ahead command). Status and iterations are the ahead solve's.
    pub fn correct(
        &self,
        gain: &SMatrix<f64, NU, NX>,
        t: f64,
        x: &State,
        reference: &dyn Reference,
        limits: &Limits,
    ) -> Command {
        let de = state_error(x, &reference.state(t)) - state_error(&self.x, &self.x_ref);
        if !de.iter().all(|v| v.is_finite()) {
            return self.cmd;
        }
        let u = self.cmd.u + gain * de;
        Command {
            u: clip_input(&u, limits, &self.cmd.u),
            ..self.cmd
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{self, Params};
    use crate::mpc::{config::mpc_problem, ControllerConfig, Hover};
    use nalgebra::Vector3;

    #[test]
    fn the_gain_of_a_one_step_problem_is_the_closed_form() {
        // N = M = 1: J = e₀ᵀQe₀ + δuᵀRδu + (A x₀ + B δu)ᵀ P (A x₀ + B δu) (r = 0), so
        // δu\* = −(BᵀPB + R)⁻¹ BᵀPA x₀.
        let p = Params::default();
        let c = ControllerConfig {
            prediction_horizon_s: 0.1,
            control_horizon_s: 0.1,
            ..Default::default()
        };
        let pr = mpc_problem(&p, &model::Limits::default(), &c);
        assert_eq!((pr.n, pr.m), (1, 1));
        let pm = SMatrix::<f64, NX, NX>::from_diagonal(&pr.p);
        let rm = SMatrix::<f64, NU, NU>::from_diagonal(&pr.r);
        let hm = pr.b.transpose() * pm * pr.b + rm;
        let want = -hm.try_inverse().unwrap() * pr.b.transpose() * pm * pr.a;
        let got = stage_gain(&pr).unwrap();
        assert!(
            (got - want).amax() <= 1e-9 * want.amax(),
            "got {got}, want {want}"
        );
    }

    /// K₀ by brute force: the condensed problem's U\* = −H⁻¹ C x̄₀, with H and C read off
    /// [`MpcProblem::objective`] itself by exact second differences (it is quadratic near
    /// a hover inside the bounds).
    fn condensed_gain(pr: &MpcProblem) -> SMatrix<f64, NU, NX> {
        use nalgebra::{DMatrix, DVector};
        let nu = NU * pr.m;
        let base = model::hover_state(Vector3::new(0.0, 0.0, -1.5));
        let refs = vec![base; pr.n + 1];
        let (eps, del) = (1e-3, 1e-3);
        let cost = |dx: &State, du: &DVector<f64>| {
            let u: Vec<_> = (0..pr.m)
                .map(|c| pr.u0 + crate::model::Input::from_fn(|i, _| du[NU * c + i]))
                .collect();
            pr.objective(&(base + dx), &refs, &u)
        };
        let unit = |i: usize| {
            let mut v = DVector::<f64>::zeros(nu);
            v[i] = eps;
            v
        };
        let (z, x0) = (DVector::<f64>::zeros(nu), State::zeros());
        let j0 = cost(&x0, &z);
        let mut h = DMatrix::<f64>::zeros(nu, nu);
        for i in 0..nu {
            for k in 0..nu {
                let (ei, ek) = (unit(i), unit(k));
                h[(i, k)] = (cost(&x0, &(&ei + &ek)) - cost(&x0, &ei) - cost(&x0, &ek) + j0)
                    / (2.0 * eps * eps);
            }
        }
        let mut c = DMatrix::<f64>::zeros(nu, NX);
        for k in 0..NX {
            let mut xk = State::zeros();
            xk[k] = del;
            let jk = cost(&xk, &z);
            for i in 0..nu {
                let ei = unit(i);
                c[(i, k)] = (cost(&xk, &ei) - jk - cost(&x0, &ei) + j0) / (2.0 * eps * del);
            }
        }
        let sol = h.cholesky().unwrap().solve(&c);
        SMatrix::<f64, NU, NX>::from_fn(|i, k| -sol[(i, k)])
    }

    #[test]
    fn the_riccati_gain_is_the_condensed_problems_with_a_held_input() {
        // N = 6, M = 3 (the last input held for four steps, eq. 31), and N = M = 4.
        let p = Params::default();
        for (tp, tc) in [(0.6, 0.3), (0.4, 0.4), (0.5, 0.1)] {
            let c = ControllerConfig {
                prediction_horizon_s: tp,
                control_horizon_s: tc,
                ..Default::default()
            };
            let pr = mpc_problem(&p, &model::Limits::default(), &c);
            let want = condensed_gain(&pr);
            let got = stage_gain(&pr).unwrap();
            assert!(
                (got - want).amax() <= 1e-6 * want.amax(),
                "N = {}, M = {}: got {got}, want {want}",
                pr.n,
                pr.m
            );
        }
    }

    #[test]
    fn a_correction_from_the_same_state_is_the_ahead_command() {
        let p = Params::default();
        let pr = mpc_problem(&p, &model::Limits::default(), &ControllerConfig::default());
        let k = stage_gain(&pr).unwrap();
        let hover = Hover {
            position: [0.0, 0.0, -1.0],
            yaw: 0.0,
        };
        let x = model::hover_state(Vector3::new(0.1, 0.0, -1.0));
        let a = Ahead {
            t: 1.0,
            x,
            x_ref: hover.state(1.0),
            cmd: Command {
                u: model::hover_input(&p),
                status: crate::mpc::SolveStatus::Solved,
                iterations: 7,
                fallback: crate::mpc::Fallback::None,
            },
        };
        let c = a.correct(&k, 1.0, &x, &hover, &model::Limits::default());
        assert_eq!(c, a.cmd);
        // A state off by NaN keeps the ahead command, never NaN.
        let mut bad = x;
        bad[0] = f64::NAN;
        let c = a.correct(&k, 1.0, &bad, &hover, &model::Limits::default());
        assert!(c.u.iter().all(|v| v.is_finite()));
    }
}
