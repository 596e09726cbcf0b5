//! The per-body building blocks: a fixed-size ring buffer (no allocation per update), the
//! constant-acceleration Kalman filter and the paper's moving-average differentiator.
//!
//! Positions are NED [m], velocities NED [m/s], accelerations NED [m/s²], times [s].

// 3×3 matrix products read best with explicit indices.
#![allow(clippy::needless_range_loop)]

/// A fixed-capacity ring buffer; `back(0)` is the newest entry. Never allocates after
/// construction.
#[derive(Clone, Debug)]
pub struct Ring<T: Copy, const N: usize> {
    buf: [T; N],
    head: usize,
    len: usize,
}

impl<T: Copy, const N: usize> Ring<T, N> {
    /// An empty ring whose slots hold `fill`.
    pub fn new(fill: T) -> Self {
        Ring {
            buf: [fill; N],
            head: N - 1,
            len: 0,
        }
    }

    /// Append `v`, overwriting the oldest entry when full.
    pub fn push(&mut self, v: T) {
        self.head = (self.head + 1) % N;
        self.buf[self.head] = v;
        if self.len < N {
            self.len += 1;
        }
    }

    /// The `i`-th newest entry (0 = newest).
    pub fn back(&self, i: usize) -> Option<&T> {
        (i < self.len).then(|| &self.buf[(self.head + N - i) % N])
    }

    /// The newest entry, mutable.
    pub fn newest_mut(&mut self) -> Option<&mut T> {
        (self.len > 0).then(|| &mut self.buf[self.head])
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    pub fn clear(&mut self) {
        self.len = 0;
    }
}

type M3 = [[f64; 3]; 3];

/// State transition of the constant-acceleration model over `dt`: (p, v, a).
#[inline]
fn transition(dt: f64) -> M3 {
    [[1.0, dt, 0.5 * dt * dt], [0.0, 1.0, dt], [0.0, 0.0, 1.0]]
}

/// Process noise of white jerk with spectral density `q` [m²/s⁵] over `dt`.
#[inline]
fn process_noise(q: f64, dt: f64) -> M3 {
    let dt2 = dt * dt;
    let dt3 = dt2 * dt;
    let dt4 = dt3 * dt;
    let dt5 = dt4 * dt;
    [
        [q * dt5 / 20.0, q * dt4 / 8.0, q * dt3 / 6.0],
        [q * dt4 / 8.0, q * dt3 / 3.0, q * dt2 / 2.0],
        [q * dt3 / 6.0, q * dt2 / 2.0, q * dt],
    ]
}

/// A constant-acceleration Kalman filter for one body, three decoupled axes.
///
/// All axes see the same time steps and the same noise, so they share one 3×3 covariance
/// P over (p, v, a). The filter state is NED.
#[derive(Clone, Copy, Debug)]
pub struct CaKalman {
    /// Time of the posterior [s].
    pub t: f64,
    /// Per axis (x, y, z): (position [m], velocity [m/s], acceleration [m/s²]).
    pub s: [[f64; 3]; 3],
    /// Covariance of (p, v, a), shared by the axes.
    pub p: M3,
}

/// The filter's prediction for a candidate sample.
#[derive(Clone, Copy, Debug)]
pub struct Prediction {
    /// Predicted state per axis.
    pub s: [[f64; 3]; 3],
    /// Predicted covariance.
    pub p: M3,
}

impl CaKalman {
    /// A filter at `t` with position `pos`, velocity `vel`, zero acceleration and the given
    /// standard deviations.
    pub fn new(t: f64, pos: [f64; 3], vel: [f64; 3], sig: [f64; 3]) -> Self {
        let mut s = [[0.0; 3]; 3];
        for i in 0..3 {
            s[i] = [pos[i], vel[i], 0.0];
        }
        let mut p = [[0.0; 3]; 3];
        for i in 0..3 {
            p[i][i] = sig[i] * sig[i];
        }
        CaKalman { t, s, p }
    }

    /// Predict to time `t` (dt = t − self.t may be negative only by rounding; clamped ≥ 0).
    pub fn predict(&self, t: f64, q: f64) -> Prediction {
        let dt = (t - self.t).max(0.0);
        let f = transition(dt);
        let mut s = [[0.0; 3]; 3];
        for (ax, out) in s.iter_mut().enumerate() {
            let x = &self.s[ax];
            out[0] = x[0] + dt * x[1] + 0.5 * dt * dt * x[2];
            out[1] = x[1] + dt * x[2];
            out[2] = x[2];
        }
        // F P Fᵀ + Q
        let mut fp = [[0.0; 3]; 3];
        for i in 0..3 {
            for j in 0..3 {
                fp[i][j] = (0..3).map(|k| f[i][k] * self.p[k][j]).sum();
            }
        }
        let qn = process_noise(q, dt);
        let mut p = [[0.0; 3]; 3];
        for i in 0..3 {
            for j in 0..3 {
                p[i][j] = (0..3).map(|k| fp[i][k] * f[j][k]).sum::<f64>() + qn[i][j];
            }
        }
        Prediction { s, p }
    }

    /// Squared Mahalanobis distance of the position measurement `z` against `pred` with
    /// measurement variance `r` [m²], and the innovation's norm [m].
    pub fn mahalanobis(pred: &Prediction, z: &[f64; 3], r: f64) -> (f64, f64) {
        let s = pred.p[0][0] + r;
        let n2: f64 = (0..3).map(|i| (z[i] - pred.s[i][0]).powi(2)).sum();
        (n2 / s, n2.sqrt())
    }

    /// Measurement update at `t` with the position `z` and variance `r` [m²], from `pred`
    /// (the prediction to `t`).
    pub fn update(&mut self, t: f64, pred: &Prediction, z: &[f64; 3], r: f64) {
        let pp = &pred.p;
        let s = pp[0][0] + r;
        let k = [pp[0][0] / s, pp[1][0] / s, pp[2][0] / s];
        for ax in 0..3 {
            let nu = z[ax] - pred.s[ax][0];
            for i in 0..3 {
                self.s[ax][i] = pred.s[ax][i] + k[i] * nu;
            }
        }
        for i in 0..3 {
            for j in 0..3 {
                self.p[i][j] = pp[i][j] - k[i] * pp[0][j];
            }
        }
        symmetrise(&mut self.p);
        self.t = t;
    }

    /// The squared Mahalanobis distance of the velocity `z` [m/s] with variance `r`
    /// [(m/s)²] from the posterior's velocity, summed over the three axes (χ², 3 dof).
    pub fn velocity_distance2(&self, z: &[f64; 3], r: f64) -> f64 {
        let s = self.p[1][1] + r;
        (0..3).map(|ax| (z[ax] - self.s[ax][1]).powi(2) / s).sum()
    }

    /// Measurement update with the velocity `z` [m/s] and variance `r` [(m/s)²], at the
    /// posterior's own time (a sender's velocity of the instant whose position was just
    /// fused): the second half of a sequential (position, velocity) update.
    pub fn update_velocity(&mut self, z: &[f64; 3], r: f64) {
        let pp = self.p;
        let s = pp[1][1] + r;
        let k = [pp[0][1] / s, pp[1][1] / s, pp[2][1] / s];
        for ax in 0..3 {
            let nu = z[ax] - self.s[ax][1];
            for i in 0..3 {
                self.s[ax][i] += k[i] * nu;
            }
        }
        for i in 0..3 {
            for j in 0..3 {
                self.p[i][j] = pp[i][j] - k[i] * pp[1][j];
            }
        }
        symmetrise(&mut self.p);
    }

    /// Posterior position, velocity and acceleration as three NED vectors.
    pub fn pva(&self) -> ([f64; 3], [f64; 3], [f64; 3]) {
        let g = |i: usize| [self.s[0][i], self.s[1][i], self.s[2][i]];
        (g(0), g(1), g(2))
    }
}

/// Keep a covariance symmetric against rounding.
fn symmetrise(p: &mut M3) {
    for i in 0..3 {
        for j in (i + 1)..3 {
            let m = 0.5 * (p[i][j] + p[j][i]);
            p[i][j] = m;
            p[j][i] = m;
        }
    }
}

/// The paper's differentiator (section 5): the finite differences of consecutive accepted
/// positions, averaged over the last `window` differences. Each difference uses its own
/// Δt, so a missing sample does not bias the velocity.
#[derive(Clone, Debug)]
pub struct MovingAverage {
    samples: Ring<(f64, [f64; 3]), { super::config::MAX_MOVING_AVERAGE_WINDOW + 1 }>,
}

impl Default for MovingAverage {
    fn default() -> Self {
        MovingAverage {
            samples: Ring::new((0.0, [0.0; 3])),
        }
    }
}

impl MovingAverage {
    pub fn clear(&mut self) {
        self.samples.clear();
    }

    pub fn push(&mut self, t: f64, pos: [f64; 3]) {
        self.samples.push((t, pos));
    }

    /// Savitzky–Golay: the least-squares quadratic through the last `window` samples (each
    /// at its own time), evaluated at the newest one: (position, velocity, acceleration).
    /// With fewer than three samples, the last position and a finite difference.
    pub fn savitzky_golay(&self, window: usize) -> ([f64; 3], [f64; 3], [f64; 3]) {
        let n = window.min(self.samples.len());
        let Some(&(t0, p0)) = self.samples.back(0) else {
            return ([0.0; 3], [0.0; 3], [0.0; 3]);
        };
        if n < 3 {
            return (p0, self.velocity(1), [0.0; 3]);
        }
        // Normalised time τ = (t − t0)/T ≤ 0 keeps the normal equations well conditioned.
        let (t_old, _) = self.samples.back(n - 1).copied().unwrap_or_default();
        let span = (t0 - t_old).max(1e-6);
        let mut a = [[0.0; 3]; 3];
        let mut b = [[0.0; 3]; 3]; // per axis
        for i in 0..n {
            let (t, p) = self.samples.back(i).copied().unwrap_or_default();
            let tau = (t - t0) / span;
            let phi = [1.0, tau, tau * tau];
            for r in 0..3 {
                for c in 0..3 {
                    a[r][c] += phi[r] * phi[c];
                }
                for ax in 0..3 {
                    b[ax][r] += phi[r] * p[ax];
                }
            }
        }
        let Some(inv) = inverse3(&a) else {
            return (p0, self.velocity(1), [0.0; 3]);
        };
        let mut pos = [0.0; 3];
        let mut vel = [0.0; 3];
        let mut acc = [0.0; 3];
        for ax in 0..3 {
            let c: [f64; 3] =
                std::array::from_fn(|r| (0..3).map(|k| inv[r][k] * b[ax][k]).sum::<f64>());
            pos[ax] = c[0];
            vel[ax] = c[1] / span;
            acc[ax] = 2.0 * c[2] / (span * span);
        }
        (pos, vel, acc)
    }

    /// The averaged velocity [m/s] over up to `window` differences; zero with one sample.
    pub fn velocity(&self, window: usize) -> [f64; 3] {
        let n = window.min(self.samples.len().saturating_sub(1));
        let mut v = [0.0; 3];
        if n == 0 {
            return v;
        }
        for i in 0..n {
            let (t1, p1) = self.samples.back(i).copied().unwrap_or_default();
            let (t0, p0) = self.samples.back(i + 1).copied().unwrap_or_default();
            let dt = (t1 - t0).max(1e-6);
            for a in 0..3 {
                v[a] += (p1[a] - p0[a]) / dt;
            }
        }
        v.map(|c| c / n as f64)
    }
}

/// Inverse of a 3×3 matrix, `None` when (near) singular.
fn inverse3(m: &M3) -> Option<M3> {
    let c = |r: usize, k: usize| {
        let (r1, r2) = ((r + 1) % 3, (r + 2) % 3);
        let (k1, k2) = ((k + 1) % 3, (k + 2) % 3);
        m[r1][k1] * m[r2][k2] - m[r1][k2] * m[r2][k1]
    };
    let det = m[0][0] * c(0, 0) + m[0][1] * c(0, 1) + m[0][2] * c(0, 2);
    if !det.is_finite() || det.abs() < 1e-12 {
        return None;
    }
    // inv[i][j] = cofactor(j, i) / det
    Some(std::array::from_fn(|i| {
        std::array::from_fn(|j| c(j, i) / det)
    }))
}
