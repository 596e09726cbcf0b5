//! The estimates of `slung identify` and the least squares behind them.
//!
//! Each estimate carries a standard error: the least-squares covariance s²(XᵀX)⁻¹, inflated
//! by the residuals' correlation time (1 + 2 Σ ρ_k over the lags while ρ_k > 0.05: the
//! smoothed accelerations of neighbouring samples share their noise), so that the 95 %
//! interval is honest for correlated data.

use nalgebra::{DMatrix, DVector};
use serde::Serialize;

/// The 95 % two-sided quantile of the standard normal: an interval is value ± Z95 σ.
pub const Z95: f64 = 1.96;

/// One identified parameter.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Estimate {
    /// Best estimate (SI unit in `unit`); present even where not identifiable.
    pub value: f64,
    /// Standard error (same unit).
    pub std_error: f64,
    /// 95 % interval, value ± 1.96 standard errors.
    pub ci95: [f64; 2],
    /// The unit.
    pub unit: &'static str,
    /// The value the config holds, for comparison (absent where it has none).
    pub config: Option<f64>,
    /// False where the flight does not determine it; `reason` says why.
    pub identifiable: bool,
    /// Why not identifiable (None when it is).
    pub reason: Option<String>,
}

impl Estimate {
    /// An estimate with its standard error; identifiable unless `reason` is given.
    pub fn new(
        value: f64,
        std_error: f64,
        unit: &'static str,
        config: Option<f64>,
        reason: Option<String>,
    ) -> Estimate {
        let ok = value.is_finite() && std_error.is_finite();
        let reason = match (ok, reason) {
            (_, Some(r)) => Some(r),
            (false, None) => Some("the fit did not converge (no finite estimate)".into()),
            (true, None) => None,
        };
        Estimate {
            value,
            std_error,
            ci95: [value - Z95 * std_error, value + Z95 * std_error],
            unit,
            config,
            identifiable: reason.is_none(),
            reason,
        }
    }

    /// Not identifiable at all: no value.
    pub fn none(unit: &'static str, config: Option<f64>, reason: String) -> Estimate {
        Estimate::new(f64::NAN, f64::NAN, unit, config, Some(reason))
    }

    /// A one-line summary: `value ± 1.96σ unit` or `not identifiable: reason`.
    pub fn summary(&self) -> String {
        let v = if self.value.is_finite() {
            // A unitless estimate (a mass ratio) without the unit's space.
            let unit = if self.unit.is_empty() {
                String::new()
            } else {
                format!(" {}", self.unit)
            };
            format!(
                "{:.5} ± {:.5}{unit} (95 %)",
                self.value,
                Z95 * self.std_error
            )
        } else {
            "-".into()
        };
        match &self.reason {
            None => v,
            Some(r) => format!("not identifiable: {r} (estimate {v})"),
        }
    }
}

/// A least-squares solution.
#[derive(Debug, Clone)]
pub struct Ols {
    /// Coefficients.
    pub beta: DVector<f64>,
    /// Their standard errors (inflated for correlation).
    pub std_error: DVector<f64>,
    /// Residuals, row order.
    pub residuals: Vec<f64>,
    /// The correlation inflation of the variance [-] (≥ 1).
    pub inflation: f64,
}

/// Solve y ≈ X β for rows in time order, `stride` rows per time step (3 for a vector
/// equation): the residual correlation is measured between rows `stride` apart. None if
/// there are fewer rows than twice the unknowns or XᵀX is singular.
pub fn ols(x: &DMatrix<f64>, y: &DVector<f64>, stride: usize) -> Option<Ols> {
    ols_corrected(x, y, stride, None)
}

/// [`ols`] with the regressors' known noise covariance, summed over the rows, taken off
/// XᵀX (corrected least squares: noise in a regressor otherwise shrinks its coefficient
/// by var(signal) / (var(signal) + var(noise))).
pub fn ols_corrected(
    x: &DMatrix<f64>,
    y: &DVector<f64>,
    stride: usize,
    noise: Option<&DMatrix<f64>>,
) -> Option<Ols> {
    let (n, p) = x.shape();
    if n < 2 * p + 2 || p == 0 {
        return None;
    }
    let mut xtx = x.transpose() * x;
    if let Some(c) = noise {
        if c.shape() != (p, p) {
            return None;
        }
        xtx -= c;
    }
    let inv = xtx.clone().try_inverse()?;
    let beta = &inv * (x.transpose() * y);
    let res = y - x * &beta;
    let s2 = res.norm_squared() / (n - p) as f64;
    let residuals: Vec<f64> = res.iter().copied().collect();
    let inflation = correlation_inflation(&residuals, stride.max(1));
    let std_error = DVector::from_iterator(
        p,
        (0..p).map(|i| (s2 * inv[(i, i)] * inflation).max(0.0).sqrt()),
    );
    Some(Ols {
        beta,
        std_error,
        residuals,
        inflation,
    })
}

/// 1 + 2 Σ ρ_k, over lags k·stride while ρ_k > 0.05 (at most 400 lags).
pub fn correlation_inflation(res: &[f64], stride: usize) -> f64 {
    let n = res.len();
    let var: f64 = res.iter().map(|r| r * r).sum::<f64>() / n.max(1) as f64;
    if var <= 0.0 || !var.is_finite() {
        return 1.0;
    }
    let mut sum = 0.0;
    for k in 1..=400usize {
        let lag = k * stride;
        if lag >= n / 2 {
            break;
        }
        let c: f64 = (0..n - lag).map(|i| res[i] * res[i + lag]).sum::<f64>() / n as f64;
        let rho = c / var;
        if rho <= 0.05 {
            break;
        }
        sum += rho;
    }
    1.0 + 2.0 * sum
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_summary_names_the_unit_and_a_unitless_one_has_no_stray_space() {
        let e = Estimate::new(1.15, 0.01, "m", None, None);
        assert_eq!(e.summary(), "1.15000 ± 0.01960 m (95 %)");
        let mu = Estimate::new(0.2293, 0.0015, "", None, None);
        assert_eq!(mu.summary(), "0.22930 ± 0.00294 (95 %)");
    }

    #[test]
    fn ols_recovers_a_line_and_its_error_covers_it() {
        // y = 2 + 3 x + noise (a fixed pseudo-random sequence, σ = 0.1).
        let n = 400;
        let mut s = 12345u64;
        let mut noise = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 0.1 * 12f64.sqrt()
        };
        let x = DMatrix::from_fn(n, 2, |i, j| if j == 0 { 1.0 } else { i as f64 / n as f64 });
        let y = DVector::from_fn(n, |i, _| 2.0 + 3.0 * i as f64 / n as f64 + noise());
        let o = ols(&x, &y, 1).unwrap();
        for (b, want) in [(0, 2.0), (1, 3.0)] {
            assert!(
                (o.beta[b] - want).abs() < 3.0 * o.std_error[b],
                "{} ± {}",
                o.beta[b],
                o.std_error[b]
            );
        }
        // σ_slope ≈ 0.1 / sqrt(n var(x)) = 0.1 / sqrt(400 / 12) ≈ 0.017.
        assert!(
            (o.std_error[1] - 0.0173).abs() < 0.004,
            "{}",
            o.std_error[1]
        );
        // Too few rows: none.
        assert!(ols(&x.rows(0, 5).into_owned(), &y.rows(0, 5).into_owned(), 1).is_none());
    }
}
