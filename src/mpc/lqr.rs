//! The LQR baseline of section 4.1: the constant gain K = R⁻¹ Bᵀ X from the
//! continuous-time algebraic Riccati equation (what MATLAB `lqr()` computes) on the hover
//! linearisation, and the control law u = u₀ − K (x − x\*(t)) clipped to Table 1.
//!
//! The CARE AᵀX + XA − X B R⁻¹ Bᵀ X + Q = 0 is solved by the matrix sign function of the
//! Hamiltonian (with determinant scaling), then polished by Newton–Kleinman steps, each a
//! Lyapunov equation solved exactly through its Kronecker form.

use crate::model::{idx, Input, Limits, Params, State, NU, NX};
use nalgebra::{DMatrix, SMatrix};
use thiserror::Error;

/// The CARE could not be solved.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum CareError {
    #[error("CARE: dimensions do not match ({0})")]
    Dimensions(String),
    #[error("CARE: the Hamiltonian sign iteration did not converge (is (A, B) stabilisable and (A, Q) detectable?)")]
    NoConvergence,
    #[error("CARE: singular matrix in {0}")]
    Singular(&'static str),
}

/// Relative residual ‖AᵀX + XA − XGX + Q‖_F / (‖AᵀX‖_F + ‖XA‖_F + ‖XGX‖_F + ‖Q‖_F),
/// G = B R⁻¹ Bᵀ.
pub fn care_residual(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    x: &DMatrix<f64>,
) -> f64 {
    let g = b * r.clone().try_inverse().expect("R invertible") * b.transpose();
    let atx = a.transpose() * x;
    let xa = x * a;
    let xgx = x * &g * x;
    let res = &atx + &xa - &xgx + q;
    res.norm() / (atx.norm() + xa.norm() + xgx.norm() + q.norm())
}

/// Solve the CARE for the stabilising X = Xᵀ ⪰ 0.
pub fn solve_care(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<DMatrix<f64>, CareError> {
    let n = a.nrows();
    let m = b.ncols();
    if a.ncols() != n || b.nrows() != n || q.shape() != (n, n) || r.shape() != (m, m) {
        return Err(CareError::Dimensions(format!(
            "A {:?}, B {:?}, Q {:?}, R {:?}",
            a.shape(),
            b.shape(),
            q.shape(),
            r.shape()
        )));
    }
    let r_inv = r.clone().try_inverse().ok_or(CareError::Singular("R"))?;
    let g = b * &r_inv * b.transpose();
    // Hamiltonian H = [[A, −G], [−Q, −Aᵀ]].
    let mut h = DMatrix::<f64>::zeros(2 * n, 2 * n);
    h.view_mut((0, 0), (n, n)).copy_from(a);
    h.view_mut((0, n), (n, n)).copy_from(&(-&g));
    h.view_mut((n, 0), (n, n)).copy_from(&(-q));
    h.view_mut((n, n), (n, n)).copy_from(&(-a.transpose()));
    // Sign iteration Z ← (Z/c + c Z⁻¹)/2, c = |det Z|^{1/2n}.
    let mut z = h;
    let mut converged = false;
    for _ in 0..100 {
        let lu = z.clone().lu();
        let det = lu.determinant();
        let z_inv = lu.try_inverse().ok_or(CareError::Singular("Hamiltonian"))?;
        let c = if det.is_finite() && det != 0.0 {
            det.abs().powf(1.0 / (2 * n) as f64)
        } else {
            1.0
        };
        let z_next = (&z / c + &z_inv * c) * 0.5;
        let delta = (&z_next - &z).norm() / z.norm();
        z = z_next;
        if delta < 1e-13 {
            converged = true;
            break;
        }
    }
    if !converged {
        return Err(CareError::NoConvergence);
    }
    // [W12; W22 + I] X = −[W11 + I; W21].
    let w11 = z.view((0, 0), (n, n)).into_owned();
    let w12 = z.view((0, n), (n, n)).into_owned();
    let w21 = z.view((n, 0), (n, n)).into_owned();
    let w22 = z.view((n, n), (n, n)).into_owned();
    let eye = DMatrix::<f64>::identity(n, n);
    let mut lhs = DMatrix::<f64>::zeros(2 * n, n);
    lhs.view_mut((0, 0), (n, n)).copy_from(&w12);
    lhs.view_mut((n, 0), (n, n)).copy_from(&(&w22 + &eye));
    let mut rhs = DMatrix::<f64>::zeros(2 * n, n);
    rhs.view_mut((0, 0), (n, n)).copy_from(&(-(&w11 + &eye)));
    rhs.view_mut((n, 0), (n, n)).copy_from(&(-&w21));
    let mut x = lhs
        .svd(true, true)
        .solve(&rhs, 1e-15)
        .map_err(|_| CareError::Singular("sign-function solve"))?;
    x = (&x + x.transpose()) * 0.5;
    // Newton–Kleinman polish: (A − GX)ᵀ X⁺ + X⁺ (A − GX) = −(Q + X G X).
    for _ in 0..4 {
        let acl = a - &g * &x;
        let rhs = -(q + &x * &g * &x);
        let x_next = solve_lyapunov(&acl, &rhs)?;
        let x_next = (&x_next + x_next.transpose()) * 0.5;
        let step = (&x_next - &x).norm() / x.norm().max(1e-300);
        x = x_next;
        if step < 1e-15 {
            break;
        }
    }
    Ok(x)
}

/// Solve AᵀX + XA = C exactly through (I ⊗ Aᵀ + Aᵀ ⊗ I) vec(X) = vec(C).
pub fn solve_lyapunov(a: &DMatrix<f64>, c: &DMatrix<f64>) -> Result<DMatrix<f64>, CareError> {
    let n = a.nrows();
    let at = a.transpose();
    let mut k = DMatrix::<f64>::zeros(n * n, n * n);
    // Column-major vec: vec(AᵀX)[i + n j] = Σ_l Aᵀ[i,l] X[l,j]; vec(XA)[i + n j] = Σ_l X[i,l] A[l,j].
    for j in 0..n {
        for i in 0..n {
            let row = i + n * j;
            for l in 0..n {
                k[(row, l + n * j)] += at[(i, l)];
                k[(row, i + n * l)] += a[(l, j)];
            }
        }
    }
    let v = DMatrix::from_column_slice(n * n, 1, c.as_slice());
    let sol = k.lu().solve(&v).ok_or(CareError::Singular("Lyapunov"))?;
    Ok(DMatrix::from_column_slice(n, n, sol.as_slice()))
}

/// The baseline LQR: constant gain on the continuous hover model.
#[derive(Debug, Clone)]
pub struct Lqr {
    /// K (4×13), u = u₀ − K (x − x\*).
    pub k: SMatrix<f64, NU, NX>,
    /// Riccati solution X (13×13).
    pub x: SMatrix<f64, NX, NX>,
    /// u₀ = (0, 0, 0, (m_F + m_L) g), eq. (34)–(35).
    pub u0: Input,
    limits: Limits,
    /// Relative CARE residual of the computed X.
    pub residual: f64,
}

impl Lqr {
    /// Build the LQR from the hover linearisation with weights Q_x (13) and Q_u (4).
    pub fn new(
        params: &Params,
        limits: &Limits,
        q_x: &[f64; NX],
        q_u: &[f64; NU],
    ) -> Result<Self, CareError> {
        let lin = crate::model::hover_linearisation(params);
        let a = DMatrix::from_column_slice(NX, NX, lin.a.as_slice());
        let b = DMatrix::from_column_slice(NX, NU, lin.b.as_slice());
        let q = DMatrix::from_diagonal(&nalgebra::DVector::from_column_slice(q_x));
        let r = DMatrix::from_diagonal(&nalgebra::DVector::from_column_slice(q_u));
        let x = solve_care(&a, &b, &q, &r)?;
        let residual = care_residual(&a, &b, &q, &r, &x);
        let r_inv = r.try_inverse().ok_or(CareError::Singular("R"))?;
        let k = &r_inv * b.transpose() * &x;
        Ok(Lqr {
            k: SMatrix::from_column_slice(k.as_slice()),
            x: SMatrix::from_column_slice(x.as_slice()),
            u0: crate::model::hover_input(params),
            limits: *limits,
            residual,
        })
    }

    /// u = u₀ − K (x − x\*), clipped to the input bounds of Table 1. The yaw error is
    /// wrapped to (−π, π].
    pub fn control(&self, x: &State, x_ref: &State) -> Input {
        let e = state_error(x, x_ref);
        let u = self.u0 - self.k * e;
        clip_input(&u, &self.limits, &self.u0)
    }
}

/// x − x\* with the yaw difference wrapped to (−π, π].
pub fn state_error(x: &State, x_ref: &State) -> State {
    let mut e = x - x_ref;
    e[idx::PSI] = wrap_angle(e[idx::PSI]);
    e
}

pub use crate::model::attitude::wrap_angle;

/// Clip to the input bounds of Table 1. A non-finite component becomes its safe value
/// (zero rate; the thrust falls back to `u_safe`'s, normally the hover thrust), so NaN can
/// never leave a controller.
pub fn clip_input(u: &Input, limits: &Limits, u_safe: &Input) -> Input {
    let lo = limits.u_min();
    let hi = limits.u_max();
    let mut out = Input::zeros();
    for i in 0..NU {
        let v = u[i];
        out[i] = if v.is_finite() {
            v.clamp(lo[i], hi[i])
        } else if i == idx::FT {
            u_safe[i].clamp(lo[i], hi[i])
        } else {
            0.0
        };
    }
    out
}
