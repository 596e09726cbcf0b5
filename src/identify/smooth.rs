//! Position, velocity and acceleration of a body from its noisy poses, off line: a local
//! least-squares quadratic in time over the samples within ±h of each query time (a
//! Savitzky–Golay filter for samples that need not be evenly spaced). Symmetric, so it
//! adds no lag; its noise falls as h^(5/2) for the acceleration. Units SI, NED.
//!
//! The fitted acceleration is a weighted mean of the true one, ∫ K(σ) a(t + σ) dσ, with
//! the fit's Peano kernel K (∫ K = 1). An equation a = F(t) then holds for the fit only
//! with F averaged by the same kernel: [`Kernel`] gives its weights at the samples, so that
//! a force known at the sample times (the thrust along the body axis) is smoothed exactly
//! as the acceleration it explains.

use nalgebra::{Matrix3, Vector3};

/// The fitted motion at one time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Motion {
    /// Position NED [m].
    pub r: Vector3<f64>,
    /// Velocity NED [m/s].
    pub v: Vector3<f64>,
    /// Acceleration NED [m/s²].
    pub a: Vector3<f64>,
    /// The acceleration's noise variance per axis [m²/s⁴]: the window's residual variance
    /// times Σ w_k² of the acceleration weights (white position noise).
    pub a_noise_var: f64,
}

/// The fewest samples a window needs.
pub const MIN_SAMPLES: usize = 7;

/// The window half-width for samples at times `t` (rising) [s]: at least `h_min`, and
/// wide enough to hold about 12 samples at their median spacing (at most 1 s: a stream
/// sparser than 6 Hz gives no accelerations worth fitting). The median, not the span: one
/// damaged stamp cannot widen every window.
pub fn half_width(t: &[f64], h_min: f64) -> f64 {
    if t.len() < 2 {
        return h_min;
    }
    let mut d: Vec<f64> = t.windows(2).map(|w| w[1] - w[0]).collect();
    d.sort_by(f64::total_cmp);
    let dt = d[d.len() / 2];
    h_min.max(6.0 * dt).min(1.0)
}

/// The acceleration kernel of one fit: `weights[j]` belongs to sample `first + j`; the
/// kernel-averaged F is Σ weights[j] F(t[first + j]) (the weights sum to 1).
#[derive(Debug, Clone, PartialEq)]
pub struct Kernel {
    /// Index of the window's first sample.
    pub first: usize,
    /// Quadrature weights of K at the window's samples.
    pub weights: Vec<f64>,
}

/// The window of samples within ±h of `tq`, or None (see [`fit`]).
fn window(t: &[f64], tq: f64, h: f64) -> Option<(usize, usize)> {
    let a = t.partition_point(|&x| x < tq - h);
    let b = t.partition_point(|&x| x <= tq + h);
    if b <= a || b - a < MIN_SAMPLES || t[a] > tq - 0.5 * h || t[b - 1] < tq + 0.5 * h {
        return None;
    }
    Some((a, b))
}

/// One window's least-squares quadratic in s = (t − tq)/h (scaled for conditioning): the
/// window [a, b) and the inverse of its 3×3 normal matrix Σ φ φᵀ, φ = (1, s, s²). The
/// fitted acceleration is Σ w_k r_k with w_k = [`Solve::accel_weight`].
struct Solve {
    a: usize,
    b: usize,
    inv: Matrix3<f64>,
}

impl Solve {
    fn new(t: &[f64], tq: f64, h: f64) -> Option<Solve> {
        let (a, b) = window(t, tq, h)?;
        let mut m = Matrix3::<f64>::zeros();
        for &tk in &t[a..b] {
            let s = (tk - tq) / h;
            let phi = [1.0, s, s * s];
            for i in 0..3 {
                for j in 0..3 {
                    m[(i, j)] += phi[i] * phi[j];
                }
            }
        }
        Some(Solve {
            a,
            b,
            inv: m.try_inverse()?,
        })
    }

    /// The weight of the sample at scaled time `s` in the fitted acceleration [1/s²].
    fn accel_weight(&self, s: f64, h: f64) -> f64 {
        let inv = &self.inv;
        2.0 / (h * h) * (inv[(2, 0)] + inv[(2, 1)] * s + inv[(2, 2)] * s * s)
    }

    /// The fitted motion of the samples `(t, r)` at `tq`.
    fn motion(&self, t: &[f64], r: &[Vector3<f64>], tq: f64, h: f64) -> Motion {
        let (a, b, inv) = (self.a, self.b, &self.inv);
        let mut rhs = [Vector3::<f64>::zeros(); 3];
        for k in a..b {
            let s = (t[k] - tq) / h;
            for (i, p) in [1.0, s, s * s].into_iter().enumerate() {
                rhs[i] += p * r[k];
            }
        }
        let mut c = [Vector3::<f64>::zeros(); 3];
        for (i, ci) in c.iter_mut().enumerate() {
            for (j, rj) in rhs.iter().enumerate() {
                *ci += inv[(i, j)] * rj;
            }
        }
        // Residual variance (per axis, n − 3 degrees of freedom) and Σ w_k².
        let (mut rss, mut w2) = (0.0, 0.0);
        for k in a..b {
            let s = (t[k] - tq) / h;
            let e = r[k] - (c[0] + c[1] * s + c[2] * (s * s));
            rss += e.norm_squared();
            w2 += self.accel_weight(s, h).powi(2);
        }
        let dof = (b - a - 3) as f64;
        Motion {
            r: c[0],
            v: c[1] / h,
            a: 2.0 * c[2] / (h * h),
            a_noise_var: rss / (3.0 * dof) * w2,
        }
    }

    /// The fit's acceleration kernel (see [`kernel`]).
    fn kernel(&self, t: &[f64], tq: f64, h: f64) -> Option<Kernel> {
        let s: Vec<f64> = t[self.a..self.b].iter().map(|&tk| tk - tq).collect();
        let w: Vec<f64> = s.iter().map(|&sk| self.accel_weight(sk / h, h)).collect();
        let n = s.len();
        let k_at = |sigma: f64| -> f64 {
            if sigma >= 0.0 {
                s.iter()
                    .zip(&w)
                    .filter(|(sk, _)| **sk > sigma)
                    .map(|(sk, wk)| wk * (sk - sigma))
                    .sum()
            } else {
                s.iter()
                    .zip(&w)
                    .filter(|(sk, _)| **sk < sigma)
                    .map(|(sk, wk)| wk * (sigma - sk))
                    .sum()
            }
        };
        let mut weights: Vec<f64> = (0..n)
            .map(|j| {
                let lo = if j > 0 { s[j - 1] } else { s[j] };
                let hi = if j + 1 < n { s[j + 1] } else { s[j] };
                k_at(s[j]) * 0.5 * (hi - lo)
            })
            .collect();
        let total: f64 = weights.iter().sum();
        if !(total.is_finite() && total > 0.0) {
            return None;
        }
        for x in &mut weights {
            *x /= total;
        }
        Some(Kernel {
            first: self.a,
            weights,
        })
    }
}

/// The fit's acceleration kernel at `tq` (see the module doc): with w_k the weights that
/// make the fitted acceleration Σ w_k r_k and s_k = t_k − tq, K(σ) = Σ_{s_k > σ} w_k (s_k − σ)
/// for σ ≥ 0 and Σ_{s_k < σ} w_k (σ − s_k) for σ < 0, by the trapezoid rule at the samples.
pub fn kernel(t: &[f64], tq: f64, h: f64) -> Option<Kernel> {
    Solve::new(t, tq, h)?.kernel(t, tq, h)
}

/// Fit at `tq` over the samples `(t, r)` (times rising) within ±h; None where the window
/// holds fewer than [`MIN_SAMPLES`] or does not straddle `tq`.
pub fn fit(t: &[f64], r: &[Vector3<f64>], tq: f64, h: f64) -> Option<Motion> {
    Some(Solve::new(t, tq, h)?.motion(t, r, tq, h))
}

/// [`fit`] and [`kernel`] of the same window, its normal equations solved once.
pub fn fit_with_kernel(t: &[f64], r: &[Vector3<f64>], tq: f64, h: f64) -> Option<(Motion, Kernel)> {
    let w = Solve::new(t, tq, h)?;
    Some((w.motion(t, r, tq, h), w.kernel(t, tq, h)?))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_quadratic_is_fitted_exactly_and_a_gap_gives_none() {
        let t: Vec<f64> = (0..200).map(|k| k as f64 * 0.005).collect();
        let r: Vec<Vector3<f64>> = t
            .iter()
            .map(|&t| Vector3::new(1.0 + 2.0 * t + 1.5 * t * t, -t * t, 0.3))
            .collect();
        let m = fit(&t, &r, 0.5, 0.06).unwrap();
        assert!((m.v.x - (2.0 + 3.0 * 0.5)).abs() < 1e-9);
        assert!((m.a.x - 3.0).abs() < 1e-8 && (m.a.y + 2.0).abs() < 1e-8);
        // Near an end the window does not straddle the query.
        assert!(fit(&t, &r, 0.001, 0.06).is_none());
    }

    #[test]
    fn the_kernel_averages_an_acceleration_as_the_fit_does() {
        // r = sin(ω t): the fitted acceleration equals the kernel average of −ω² sin(ω t),
        // to the trapezoid rule's accuracy, for a fast ω where the fit attenuates.
        let w = 12.0;
        let t: Vec<f64> = (0..400)
            .map(|k| k as f64 * 0.005 + 1e-4 * (k % 3) as f64)
            .collect();
        let r: Vec<Vector3<f64>> = t
            .iter()
            .map(|&t| Vector3::new((w * t).sin(), 0.0, 0.0))
            .collect();
        for &tq in &[0.5, 0.77, 1.3] {
            let m = fit(&t, &r, tq, 0.1).unwrap();
            let k = kernel(&t, tq, 0.1).unwrap();
            let avg: f64 = k
                .weights
                .iter()
                .enumerate()
                .map(|(j, wj)| wj * -(w * w) * (w * t[k.first + j]).sin())
                .sum();
            let truth = -(w * w) * (w * tq).sin();
            // The fit misses a 1.9 Hz swing by 10–15 %; the kernel average follows
            // the fit to 0.1 %.
            assert!(
                (m.a.x - truth).abs() > 0.01 * w * w,
                "t {tq}: {} {truth}",
                m.a.x
            );
            assert!(
                (m.a.x - avg).abs() < 0.01 * w * w,
                "t {tq}: fit {} kernel {avg} truth {truth}",
                m.a.x
            );
        }
    }
}
