//! The low-level rate loop: a first-order lag τ behind a dead time L,
//! ω̇ = (ω_cmd(t − L) − ω)/τ, per FRD axis, fitted to the autopilot's measured body rates
//! (ATTITUDE) against the setpoints sent. Nonlinear in (τ, L): a grid search, finer grids
//! around its best, then the Gauss–Newton covariance at the optimum, with the stamps'
//! resolution added to it (`STAMP_UNCERTAINTY_S`).

use super::fit::{correlation_inflation, Estimate};
use super::series::{Rates, Series};
use nalgebra::{Matrix2, Vector2};

/// The fitted rate loop.
#[derive(Debug, Clone)]
pub struct RateLoopFit {
    /// Time constant τ [s].
    pub tau: Estimate,
    /// Dead time L [s].
    pub latency: Estimate,
    /// The samples fitted: (t [s], measured p, q, r, predicted p, q, r [rad/s]).
    pub samples: Vec<(f64, [f64; 3], [f64; 3])>,
}

/// Setpoints further apart than this do not count as a stream [s].
const STREAM_GAP_S: f64 = 0.1;
/// The least commanded-rate spread (std, any axis) that excites the loop [rad/s].
const MIN_EXCITATION: f64 = 0.05;
/// The resolution of both streams' stamps (SET_ATTITUDE_TARGET's and ATTITUDE's
/// `time_boot_ms`) [s].
const STAMP_RESOLUTION_S: f64 = 1e-3;
/// The standard uncertainty that resolution leaves on any time read from the two streams
/// [s]: each stamp rounded within ±q/2 (uniform, q/√12), two streams, so q/√6 = 0.41 ms.
/// It is added (in quadrature) to the statistical standard errors of τ and L, which alone
/// are tenths of a millisecond on a minute's flight and missed the truth by about as much
/// (in `slung sim`, with every sample's time exact but its stamp rounded to the ms).
const STAMP_UNCERTAINTY_S: f64 = STAMP_RESOLUTION_S / 2.449_489_742_783_178;

/// The measured samples the fit uses: those with a setpoint in force (sent within
/// STREAM_GAP_S before t − L_max), obeyed by the autopilot (its mode) from t − L_max to
/// t, and at least 1 s after the first setpoint.
fn usable(s: &Series, l_max: f64) -> Vec<&Rates> {
    let Some(first) = s.setpoints.first() else {
        return Vec::new();
    };
    s.rates
        .iter()
        .filter(|m| {
            m.t > first.t + 1.0
                && s.obeys_at(m.t - l_max)
                && s.obeys_at(m.t)
                && s.setpoint_at(m.t - l_max)
                    .is_some_and(|sp| m.t - l_max - sp.t < STREAM_GAP_S)
                && s.setpoint_at(m.t)
                    .is_some_and(|sp| m.t - sp.t < STREAM_GAP_S)
        })
        .collect()
}

/// The predicted rates at each of `meas`'s times for (τ, L): the lag driven by the
/// setpoints, held between them, started from the first measurement.
fn predict(s: &Series, meas: &[&Rates], tau: f64, lag: f64, out: &mut Vec<[f64; 3]>) {
    out.clear();
    let Some(m0) = meas.first() else { return };
    let mut y = m0.pqr;
    let mut ty = m0.t;
    let mut k = s.setpoints.partition_point(|sp| sp.t + lag <= ty);
    let mut u = k
        .checked_sub(1)
        .map(|j| s.setpoints[j].rates)
        .unwrap_or([0.0; 3]);
    let step = |y: &mut [f64; 3], u: &[f64; 3], dt: f64| {
        let a = if tau > 0.0 { (-dt / tau).exp() } else { 0.0 };
        for i in 0..3 {
            y[i] = u[i] + (y[i] - u[i]) * a;
        }
    };
    for m in meas {
        // A gap between usable samples restarts the prediction at the measurement.
        if m.t - ty > 0.5 {
            y = m.pqr;
            ty = m.t;
            k = s.setpoints.partition_point(|sp| sp.t + lag <= ty);
            u = k
                .checked_sub(1)
                .map(|j| s.setpoints[j].rates)
                .unwrap_or([0.0; 3]);
        }
        while k < s.setpoints.len() && s.setpoints[k].t + lag <= m.t {
            let te = s.setpoints[k].t + lag;
            step(&mut y, &u, te - ty);
            ty = te;
            u = s.setpoints[k].rates;
            k += 1;
        }
        step(&mut y, &u, m.t - ty);
        ty = m.t;
        out.push(y);
    }
}

fn sse(meas: &[&Rates], pred: &[[f64; 3]]) -> f64 {
    meas.iter()
        .zip(pred)
        .map(|(m, p)| (0..3).map(|i| (m.pqr[i] - p[i]).powi(2)).sum::<f64>())
        .sum()
}

/// Fit (τ, L) over τ ∈ [2 ms, 0.5 s], L ∈ [0, 0.2 s]; `config_delay` is the config's
/// `[estimator] command_delay`, for comparison.
pub fn fit(s: &Series, config_delay: f64) -> RateLoopFit {
    const L_MAX: f64 = 0.2;
    let none = |why: String| RateLoopFit {
        tau: Estimate::none("s", None, why.clone()),
        latency: Estimate::none("s", Some(config_delay), why),
        samples: Vec::new(),
    };
    if s.rates.is_empty() {
        return none("the tlog has no ATTITUDE (measured body rates) from the autopilot".into());
    }
    let meas = usable(s, L_MAX);
    if meas.len() < 200 {
        return none(format!(
            "only {} ATTITUDE samples fall while setpoints stream (200 needed)",
            meas.len()
        ));
    }
    // Excitation: the commanded rates' spread over the fitted span.
    let (t_a, t_b) = (meas[0].t, meas[meas.len() - 1].t);
    let cmd: Vec<&[f64; 3]> = s
        .setpoints
        .iter()
        .filter(|sp| sp.t >= t_a && sp.t <= t_b)
        .map(|sp| &sp.rates)
        .collect();
    let spread = (0..3)
        .map(|i| {
            let v: Vec<f64> = cmd.iter().map(|r| r[i]).collect();
            let mean = v.iter().sum::<f64>() / v.len().max(1) as f64;
            (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / v.len().max(1) as f64).sqrt()
        })
        .fold(0.0, f64::max);
    let mut pred = Vec::with_capacity(meas.len());
    let eval = |tau: f64, lag: f64, pred: &mut Vec<[f64; 3]>| {
        predict(s, &meas, tau, lag, pred);
        sse(&meas, pred)
    };
    // Coarse grid, then a fine one around the best.
    let taus: Vec<f64> = (0..40)
        .map(|i| 0.002 * (250.0f64).powf(i as f64 / 39.0))
        .collect();
    let mut best = (f64::INFINITY, 0.02, 0.0);
    for k in 0..=100 {
        let lag = k as f64 * 0.002;
        for &tau in &taus {
            let e = eval(tau, lag, &mut pred);
            if e < best.0 {
                best = (e, tau, lag);
            }
        }
    }
    // Each finer grid spans two steps of the one before (1.5 % of τ and 0.2 ms of L at
    // first, a fifth of that each round): the last steps, 0.0024 % of τ and 0.3 µs of L, lie
    // far inside the standard errors, so the grid does not bias the estimate.
    for round in 0..5 {
        let (_, tau0, lag0) = best;
        let shrink = 0.2f64.powi(round);
        for i in -10..=10 {
            let tau = tau0 * (1.0 + 0.015 * shrink * i as f64);
            for j in -10..=10 {
                let lag = (lag0 + 0.0002 * shrink * j as f64).clamp(0.0, L_MAX);
                let e = eval(tau, lag, &mut pred);
                if e < best.0 {
                    best = (e, tau, lag);
                }
            }
        }
    }
    let (_, tau, lag) = best;
    // Gauss–Newton covariance: J by central differences.
    let mut p0 = Vec::new();
    predict(s, &meas, tau, lag, &mut p0);
    let (dtau, dlag) = (1e-3 * tau, 1e-4);
    let mut pa = Vec::new();
    let mut pb = Vec::new();
    let mut jac = |a: f64, b: f64, c: f64, d: f64| -> Vec<f64> {
        predict(s, &meas, a, b, &mut pa);
        predict(s, &meas, c, d, &mut pb);
        pa.iter()
            .zip(&pb)
            .flat_map(|(x, y)| (0..3).map(move |i| x[i] - y[i]))
            .collect()
    };
    let j_tau: Vec<f64> = jac(tau + dtau, lag, tau - dtau, lag)
        .into_iter()
        .map(|d| d / (2.0 * dtau))
        .collect();
    let lag_lo = (lag - dlag).max(0.0);
    let j_lag: Vec<f64> = jac(tau, lag + dlag, tau, lag_lo)
        .into_iter()
        .map(|d| d / (lag + dlag - lag_lo))
        .collect();
    let res: Vec<f64> = meas
        .iter()
        .zip(&p0)
        .flat_map(|(m, p)| (0..3).map(move |i| m.pqr[i] - p[i]))
        .collect();
    let n = res.len();
    let s2 = res.iter().map(|r| r * r).sum::<f64>() / (n - 2) as f64;
    let inflation = correlation_inflation(&res, 3);
    let jtj = Matrix2::new(
        dot(&j_tau, &j_tau),
        dot(&j_tau, &j_lag),
        dot(&j_tau, &j_lag),
        dot(&j_lag, &j_lag),
    );
    let cov = jtj.try_inverse().unwrap_or(Matrix2::from_element(f64::NAN)) * (s2 * inflation);
    let se = Vector2::new(cov[(0, 0)].max(0.0), cov[(1, 1)].max(0.0))
        .map(|var| (var + STAMP_UNCERTAINTY_S * STAMP_UNCERTAINTY_S).sqrt());
    let why = if spread < MIN_EXCITATION {
        Some(format!(
            "the commanded body rates hardly vary (std {spread:.3} rad/s < {MIN_EXCITATION})"
        ))
    } else {
        None
    };
    let edge = |v: f64, lo: f64, hi: f64, what: &str| {
        (v <= lo * 1.0001 || v >= hi * 0.9999)
            .then(|| format!("{what} sits at the edge of its search range [{lo}, {hi}] s"))
    };
    let tau_why = why
        .clone()
        .or_else(|| edge(tau, taus[0], taus[39], "τ"))
        .or_else(|| {
            (se[0] > 0.5 * tau).then(|| "its standard error exceeds half its value".to_string())
        });
    let lag_why = why.or_else(|| (lag >= L_MAX * 0.9999).then(|| "L at 0.2 s".to_string()));
    let samples = meas
        .iter()
        .zip(&p0)
        .map(|(m, p)| (m.t, m.pqr, *p))
        .collect();
    RateLoopFit {
        tau: Estimate::new(tau, se[0], "s", None, tau_why),
        latency: Estimate::new(lag, se[1], "s", Some(config_delay), lag_why),
        samples,
    }
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}
