//! Linearisation at hover (eqs. 33–35) and exact zero-order-hold discretisation.

use super::dynamics::{hover_input, hover_state, jacobian, NU, NX};
use super::params::Params;
use nalgebra::{DMatrix, SMatrix, Vector3};

/// Continuous-time model ẋ = A x + B u (deviations from the hover point).
#[derive(Debug, Clone, PartialEq)]
pub struct LinearModel {
    pub a: SMatrix<f64, NX, NX>,
    pub b: SMatrix<f64, NX, NU>,
}

/// Discrete-time model x⁺ = A_d x + B_d u at step `dt` [s].
#[derive(Debug, Clone, PartialEq)]
pub struct DiscreteModel {
    pub a: SMatrix<f64, NX, NX>,
    pub b: SMatrix<f64, NX, NU>,
    /// Step δ [s].
    pub dt: f64,
}

/// The hover linearisation of eqs. (33)–(35). The hover position does not matter (eq. 33).
pub fn hover_linearisation(p: &Params) -> LinearModel {
    let x0 = hover_state(Vector3::zeros());
    let u0 = hover_input(p);
    let (a, b) = jacobian(p, &x0, &u0);
    LinearModel { a, b }
}

/// Exact ZOH discretisation of any (A, B): exp([[A, B], [0, 0]] dt) = [[A_d, B_d], [0, I]].
pub fn zoh_dyn(a: &DMatrix<f64>, b: &DMatrix<f64>, dt: f64) -> (DMatrix<f64>, DMatrix<f64>) {
    let n = a.nrows();
    let m = b.ncols();
    let mut aug = DMatrix::<f64>::zeros(n + m, n + m);
    aug.view_mut((0, 0), (n, n)).copy_from(&(a * dt));
    aug.view_mut((0, n), (n, m)).copy_from(&(b * dt));
    let e = aug.exp();
    (
        e.view((0, 0), (n, n)).into_owned(),
        e.view((0, n), (n, m)).into_owned(),
    )
}

/// Exact ZOH discretisation of the 13-state model at step `dt` [s].
pub fn discretise(lin: &LinearModel, dt: f64) -> DiscreteModel {
    let a = DMatrix::from_column_slice(NX, NX, lin.a.as_slice());
    let b = DMatrix::from_column_slice(NX, NU, lin.b.as_slice());
    let (ad, bd) = zoh_dyn(&a, &b, dt);
    DiscreteModel {
        a: SMatrix::from_column_slice(ad.as_slice()),
        b: SMatrix::from_column_slice(bd.as_slice()),
        dt,
    }
}
