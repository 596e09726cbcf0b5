//! Tracking and timing figures of a run, as printed by `slung sim --json` (and by `demo`
//! and `replay`, which reuse the same keys). Computed from a per-tick record.

use crate::model::{idx, Limits, State};
use serde::Serialize;

/// One controller tick of a run. Frames: NED/FRD as in [`State`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tick {
    /// Time along the reference [s].
    pub t: f64,
    /// State fed back (eq. 19).
    pub x: State,
    /// Reference x\*(t).
    pub x_ref: State,
    /// Load height z_L, NED [m].
    pub z_load: f64,
    /// Swing angle of the cable from the vertical [rad].
    pub swing: f64,
    /// Cable tension [N].
    pub tension: f64,
    /// Applied input (p, q, r [rad/s], f_T [N]).
    pub u: crate::model::Input,
    /// Controller compute time [ms].
    pub solve_ms: f64,
    /// Solver iterations.
    pub iterations: u32,
    /// Solver status name.
    pub status: &'static str,
    /// Whether a fallback was applied on this tick.
    pub fallback: bool,
}

/// The figures of `slung sim --json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Metrics {
    pub controller: String,
    pub solver: String,
    pub trajectory: String,
    pub duration_s: f64,
    /// Mean over all ticks of |x(t) − x\*(t)| for the vehicle [mm].
    pub mean_abs_x_err_vehicle_mm: f64,
    /// Mean over all ticks of |x_L(t) − x\*(t)| for the load [mm].
    pub mean_abs_x_err_load_mm: f64,
    /// Shift τ ∈ [0, 2] s maximising the normalised cross-correlation of x(t) with
    /// x\*(t − τ), over t ≥ 8 s [s].
    pub lag_vehicle_s: f64,
    /// The same for the load's x_L [s].
    pub lag_load_s: f64,
    pub max_roll_deg: f64,
    pub max_pitch_deg: f64,
    /// Largest cable angle from the vertical [deg].
    pub max_swing_deg: f64,
    /// Ticks with a state outside Table 1 (z, φ, θ).
    pub constraint_violations: usize,
    pub solve_ms_median: f64,
    pub solve_ms_p99: f64,
    pub solve_ms_max: f64,
    /// Ticks whose compute time exceeded the tick period, or that applied a fallback.
    pub deadline_misses: usize,
    /// Wall-clock time of the whole run [s].
    pub wall_s: f64,
}

/// Percentile `p` ∈ [0, 100] of `v` by linear interpolation (v is sorted in place).
pub fn percentile(v: &mut [f64], p: f64) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    let pos = (p / 100.0) * (v.len() - 1) as f64;
    let lo = pos.floor() as usize;
    let hi = pos.ceil() as usize;
    v[lo] + (v[hi] - v[lo]) * (pos - lo as f64)
}

/// The shift τ ∈ [0, max_shift] [s] that maximises the normalised cross-correlation of
/// `y(t)` with `r(t − τ)`, over samples with t ≥ `t_from`. Samples are `dt` apart; the peak
/// is refined by a parabola through its neighbours.
pub fn lag(t: &[f64], y: &[f64], r: &[f64], dt: f64, t_from: f64, max_shift: f64) -> f64 {
    let n = t.len();
    let start = t.partition_point(|&ti| ti < t_from);
    let kmax = (max_shift / dt).round() as usize;
    if n < start + 10 || start < kmax {
        return f64::NAN;
    }
    let corr = |k: usize| -> f64 {
        let m = (n - start) as f64;
        let (mut sa, mut sb) = (0.0, 0.0);
        for i in start..n {
            sa += y[i];
            sb += r[i - k];
        }
        let (ma, mb) = (sa / m, sb / m);
        let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
        for i in start..n {
            let a = y[i] - ma;
            let b = r[i - k] - mb;
            sab += a * b;
            saa += a * a;
            sbb += b * b;
        }
        sab / (saa * sbb).sqrt().max(1e-300)
    };
    let c: Vec<f64> = (0..=kmax).map(corr).collect();
    let (best, _) =
        c.iter().enumerate().fold(
            (0, f64::NEG_INFINITY),
            |acc, (k, &v)| if v > acc.1 { (k, v) } else { acc },
        );
    let mut shift = best as f64;
    if best > 0 && best < kmax {
        let (a, b, cc) = (c[best - 1], c[best], c[best + 1]);
        let den = a - 2.0 * b + cc;
        if den.abs() > 1e-300 {
            shift += (0.5 * (a - cc) / den).clamp(-0.5, 0.5);
        }
    }
    shift * dt
}

/// The quantile of χ² with `k` degrees of freedom at the standard normal quantile `z`, by
/// the Wilson–Hilferty cube-root approximation k (1 − 2/(9k) + z √(2/(9k)))³: within
/// 0.1 % of the exact value for k ≥ 20 (χ²(40): 24.42 and 59.34 at z = ∓1.96 against
/// 24.433 and 59.342).
pub fn chi2_quantile(k: f64, z: f64) -> f64 {
    let a = 2.0 / (9.0 * k);
    k * (1.0 - a + z * a.sqrt()).powi(3)
}

/// The Monte-Carlo NEES test of a filter's covariance (Bar-Shalom, Li and Kirubarajan,
/// *Estimation with Applications to Tracking and Navigation*, 2001, §5.4.2): N runs that
/// differ only in their noise; at each time the average of the N runs' NEES ε̄ = (1/N) Σ ε_i
/// is, for a consistent filter on `dof` states, χ²(N·dof)/N distributed, so it lies within
/// the two-sided 95 % bounds at 95 % of the times. One run alone is a weak test where the
/// errors stay correlated for seconds: its NEES wanders slowly, and the fraction of one
/// run's ticks within the χ²(dof) interval spreads widely around 95 %.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MonteCarloNees {
    /// Runs N.
    pub runs: usize,
    /// Times at which all N runs evaluated their NEES (from `from_s` on).
    pub times: usize,
    /// Mean NEES over those times and runs [-] (dof for a consistent filter).
    pub mean: f64,
    /// The 95 % bounds of ε̄: the 2.5 % and 97.5 % quantiles of χ²(N·dof), over N [-].
    pub bounds: (f64, f64),
    /// Fractions of the times with ε̄ within, below and above the bounds [-].
    pub within: f64,
    pub below: f64,
    pub above: f64,
}

/// [`MonteCarloNees`] of `runs`, each a series of (time [s], NEES [-]) on `dof` states,
/// over the times ≥ `from_s` [s] that every run has (times equal to 1 µs). `None` with
/// fewer than two runs or no common time.
pub fn monte_carlo_nees(runs: &[&[(f64, f64)]], dof: usize, from_s: f64) -> Option<MonteCarloNees> {
    let n = runs.len();
    if n < 2 {
        return None;
    }
    let key = |t: f64| (t * 1e6).round() as i64;
    // ε̄ at the first run's times that each other run has too (every series is in time
    // order: a merge walk per run).
    let mut sums: Vec<(i64, f64, usize)> = runs[0]
        .iter()
        .filter(|s| s.0 >= from_s)
        .map(|s| (key(s.0), s.1, 1))
        .collect();
    for r in &runs[1..] {
        let mut j = 0;
        for s in sums.iter_mut() {
            while j < r.len() && key(r[j].0) < s.0 {
                j += 1;
            }
            if j < r.len() && key(r[j].0) == s.0 {
                s.1 += r[j].1;
                s.2 += 1;
            }
        }
    }
    let avg: Vec<f64> = sums
        .iter()
        .filter(|s| s.2 == n)
        .map(|s| s.1 / n as f64)
        .collect();
    if avg.is_empty() {
        return None;
    }
    let k = (n * dof) as f64;
    let bounds = (
        chi2_quantile(k, -1.959964) / n as f64,
        chi2_quantile(k, 1.959964) / n as f64,
    );
    let m = avg.len() as f64;
    let below = avg.iter().filter(|&&a| a < bounds.0).count() as f64 / m;
    let above = avg.iter().filter(|&&a| a > bounds.1).count() as f64 / m;
    Some(MonteCarloNees {
        runs: n,
        times: avg.len(),
        mean: avg.iter().sum::<f64>() / m,
        bounds,
        within: 1.0 - below - above,
        below,
        above,
    })
}

/// Whether `x` lies outside the state bounds of Table 1.
pub fn violates(x: &State, limits: &Limits) -> bool {
    let eps = 1e-9;
    x[idx::Z] < limits.z_min - eps
        || x[idx::Z] > limits.z_max + eps
        || x[idx::PHI].abs() > limits.roll_max + eps
        || x[idx::THETA].abs() > limits.pitch_max + eps
}

/// Labels of the run, for the report.
pub struct RunInfo<'a> {
    pub controller: &'a str,
    pub solver: &'a str,
    pub trajectory: &'a str,
    pub tick_s: f64,
    pub wall_s: f64,
}

/// Compute the figures of a run.
pub fn compute(ticks: &[Tick], limits: &Limits, info: &RunInfo) -> Metrics {
    let n = ticks.len().max(1) as f64;
    let ev: f64 = ticks
        .iter()
        .map(|k| (k.x[idx::X] - k.x_ref[idx::X]).abs())
        .sum();
    let el: f64 = ticks
        .iter()
        .map(|k| (k.x[idx::XL] - k.x_ref[idx::X]).abs())
        .sum();
    let t: Vec<f64> = ticks.iter().map(|k| k.t).collect();
    let xv: Vec<f64> = ticks.iter().map(|k| k.x[idx::X]).collect();
    let xl: Vec<f64> = ticks.iter().map(|k| k.x[idx::XL]).collect();
    let xr: Vec<f64> = ticks.iter().map(|k| k.x_ref[idx::X]).collect();
    let mut solve: Vec<f64> = ticks.iter().map(|k| k.solve_ms).collect();
    let deg = 180.0 / std::f64::consts::PI;
    let maxabs = |i: usize| ticks.iter().map(|k| k.x[i].abs()).fold(0.0, f64::max) * deg;
    let tick_ms = info.tick_s * 1e3;
    Metrics {
        controller: info.controller.to_string(),
        solver: info.solver.to_string(),
        trajectory: info.trajectory.to_string(),
        duration_s: ((ticks.last().map(|k| k.t + info.tick_s).unwrap_or(0.0)
            - ticks.first().map(|k| k.t).unwrap_or(0.0))
            * 1e6)
            .round()
            / 1e6,
        mean_abs_x_err_vehicle_mm: ev / n * 1e3,
        mean_abs_x_err_load_mm: el / n * 1e3,
        lag_vehicle_s: lag(&t, &xv, &xr, info.tick_s, 8.0, 2.0),
        lag_load_s: lag(&t, &xl, &xr, info.tick_s, 8.0, 2.0),
        max_roll_deg: maxabs(idx::PHI),
        max_pitch_deg: maxabs(idx::THETA),
        max_swing_deg: ticks.iter().map(|k| k.swing).fold(0.0, f64::max) * deg,
        constraint_violations: ticks.iter().filter(|k| violates(&k.x, limits)).count(),
        solve_ms_median: percentile(&mut solve, 50.0),
        solve_ms_p99: percentile(&mut solve, 99.0),
        solve_ms_max: solve.iter().cloned().fold(0.0, f64::max),
        deadline_misses: ticks
            .iter()
            .filter(|k| k.fallback || k.solve_ms > tick_ms)
            .count(),
        wall_s: info.wall_s,
    }
}

/// The offset at the end of a run: the error of each body averaged over the last
/// `window_s` of ticks, as a vector, then its length (noise averages out; an offset does
/// not). The load's reference is x\*, y\* below the vehicle's by the cable length `l` (the
/// reference of section 4.2). NED [m].
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct SteadyState {
    /// The window [s] (from the last tick back).
    pub window_s: f64,
    /// |mean(r − r\*)| of the vehicle [m].
    pub vehicle_m: f64,
    /// |mean(r_L − r_L\*)| of the load [m].
    pub load_m: f64,
    /// mean |r − r\*| of the vehicle, noise included [m].
    pub vehicle_mean_abs_m: f64,
    /// mean |r_L − r_L\*| of the load [m].
    pub load_mean_abs_m: f64,
}

/// [`SteadyState`] over the last `window_s` [s] of `ticks` (None without ticks in it).
pub fn steady_state(ticks: &[Tick], cable_length: f64, window_s: f64) -> Option<SteadyState> {
    let t_end = ticks.last()?.t;
    let from = t_end - window_s;
    let (mut sv, mut sl) = (nalgebra::Vector3::zeros(), nalgebra::Vector3::zeros());
    let (mut av, mut al, mut n) = (0.0, 0.0, 0usize);
    for k in ticks.iter().filter(|k| k.t > from - 1e-9) {
        let r_ref = nalgebra::Vector3::new(k.x_ref[idx::X], k.x_ref[idx::Y], k.x_ref[idx::Z]);
        let ev = nalgebra::Vector3::new(k.x[idx::X], k.x[idx::Y], k.x[idx::Z]) - r_ref;
        let el = nalgebra::Vector3::new(k.x[idx::XL], k.x[idx::YL], k.z_load)
            - (r_ref + nalgebra::Vector3::new(0.0, 0.0, cable_length));
        sv += ev;
        sl += el;
        av += ev.norm();
        al += el.norm();
        n += 1;
    }
    let n = n.max(1) as f64;
    Some(SteadyState {
        window_s,
        vehicle_m: (sv / n).norm(),
        load_m: (sl / n).norm(),
        vehicle_mean_abs_m: av / n,
        load_mean_abs_m: al / n,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn latency_intervals_are_between_consecutive_setpoints_leaving() {
        // 80 Hz with one setpoint 10 ms late (and the next on time again).
        let mut left: Vec<f64> = (0..200).map(|k| k as f64 * 0.0125).collect();
        left[100] += 0.010;
        let per: Vec<(f64, f64, f64)> = left.iter().map(|&t| (t, 0.003, 0.004)).collect();
        let l = Latency::of(&per).unwrap();
        assert_eq!(l.samples, 200);
        assert!((l.interval_p50_ms - 12.5).abs() < 1e-9, "{l:?}");
        assert!((l.interval_max_ms - 22.5).abs() < 1e-9, "{l:?}");
        assert!((l.arrival_p99_ms - 3.0).abs() < 1e-9 && (l.stamp_max_ms - 4.0).abs() < 1e-9);
        let one = Latency::of(&per[..1]).unwrap();
        assert_eq!((one.interval_p50_ms, one.interval_max_ms), (0.0, 0.0));
        assert!(Latency::of(&[]).is_none());
    }

    #[test]
    fn lag_recovers_a_known_delay() {
        let dt = 0.0125;
        let t: Vec<f64> = (0..2800).map(|k| k as f64 * dt).collect();
        let r: Vec<f64> = t.iter().map(|&t| (0.4 * t).sin()).collect();
        let y: Vec<f64> = t.iter().map(|&t| 0.9 * (0.4 * (t - 0.8)).sin()).collect();
        let l = lag(&t, &y, &r, dt, 8.0, 2.0);
        assert!((l - 0.8).abs() < 0.01, "lag {l}");
        let l0 = lag(&t, &r, &r, dt, 8.0, 2.0);
        assert!(l0.abs() < 1e-9);
    }

    #[test]
    fn chi2_quantiles_match_the_tables() {
        // χ²(40) and χ²(4·10): 24.433, 59.342; χ²(20): 9.591, 34.170.
        for (k, lo, hi) in [(40.0, 24.433, 59.342), (20.0, 9.591, 34.170)] {
            let (a, b) = (chi2_quantile(k, -1.959964), chi2_quantile(k, 1.959964));
            assert!(
                (a - lo).abs() < 2e-3 * lo && (b - hi).abs() < 2e-3 * hi,
                "{k}: {a} {b}"
            );
        }
    }

    #[test]
    fn monte_carlo_nees_averages_the_runs_at_common_times() {
        // Two runs: a consistent one (ε = dof everywhere) and one twice as large; the second
        // lacks t = 0.2 s, and t < 0.1 s is left out.
        let a = [(0.0, 4.0), (0.1, 4.0), (0.2, 4.0), (0.3, 4.0)];
        let b = [(0.0, 8.0), (0.1, 8.0), (0.3, 8.0)];
        let m = monte_carlo_nees(&[&a, &b], 4, 0.1).unwrap();
        assert_eq!((m.runs, m.times), (2, 2));
        assert!((m.mean - 6.0).abs() < 1e-12, "{m:?}");
        // χ²(8)/2: [1.09, 8.77]: 6 lies within.
        assert!(m.bounds.0 > 1.0 && m.bounds.0 < 1.2 && m.bounds.1 > 8.6 && m.bounds.1 < 8.9);
        assert_eq!((m.within, m.below, m.above), (1.0, 0.0, 0.0));
        let c = [(0.1, 40.0), (0.3, 40.0)];
        let m = monte_carlo_nees(&[&a, &c], 4, 0.0).unwrap();
        assert_eq!((m.times, m.above), (2, 1.0));
        assert!(monte_carlo_nees(&[&a], 4, 0.0).is_none());
        assert!(monte_carlo_nees(&[&a, &[]], 4, 0.0).is_none());
    }

    #[test]
    fn percentiles() {
        let mut v: Vec<f64> = (1..=100).map(|k| k as f64).collect();
        assert!((percentile(&mut v, 50.0) - 50.5).abs() < 1e-12);
        assert!((percentile(&mut v, 99.0) - 99.01).abs() < 1e-9);
    }
}

/// Command latency of a flight: for each setpoint, the time from the arrival of the newest
/// vehicle sample the controller had, and from that sample's own stamp (mapped onto fly's
/// clock), to the setpoint leaving the socket. Percentiles over the setpoints [ms].
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Latency {
    /// Setpoints measured [-].
    pub samples: usize,
    /// From the sample's arrival: median, 99th percentile, maximum [ms].
    pub arrival_p50_ms: f64,
    pub arrival_p99_ms: f64,
    pub arrival_max_ms: f64,
    /// From the sample's stamp: median, 99th percentile, maximum [ms].
    pub stamp_p50_ms: f64,
    pub stamp_p99_ms: f64,
    pub stamp_max_ms: f64,
    /// Between consecutive measured setpoints leaving the socket (one control period, 12.5
    /// ms at 80 Hz, when none is late): median, 99th percentile, maximum [ms].
    pub interval_p50_ms: f64,
    pub interval_p99_ms: f64,
    pub interval_max_ms: f64,
}

impl Latency {
    /// The figures of `per_setpoint` = (the time it left the socket [s], from arrival [s],
    /// from stamp [s]) per setpoint, in the order sent; `None` when there is none.
    pub fn of(per_setpoint: &[(f64, f64, f64)]) -> Option<Latency> {
        if per_setpoint.is_empty() {
            return None;
        }
        let stats = |mut v: Vec<f64>| {
            let max = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            (
                percentile(&mut v, 50.0) * 1e3,
                percentile(&mut v, 99.0) * 1e3,
                max * 1e3,
            )
        };
        let a = stats(per_setpoint.iter().map(|p| p.1).collect());
        let s = stats(per_setpoint.iter().map(|p| p.2).collect());
        let i = match per_setpoint.len() {
            1 => (0.0, 0.0, 0.0),
            _ => stats(per_setpoint.windows(2).map(|w| w[1].0 - w[0].0).collect()),
        };
        Some(Latency {
            samples: per_setpoint.len(),
            arrival_p50_ms: a.0,
            arrival_p99_ms: a.1,
            arrival_max_ms: a.2,
            stamp_p50_ms: s.0,
            stamp_p99_ms: s.1,
            stamp_max_ms: s.2,
            interval_p50_ms: i.0,
            interval_p99_ms: i.1,
            interval_max_ms: i.2,
        })
    }

    /// One line: `latency from arrival p50 / p99 / max … ms, from stamp … ms; setpoint
    /// interval … ms (N setpoints)`.
    pub fn summary(&self) -> String {
        format!(
            "command latency from the newest sample's arrival {:.2} / {:.2} / {:.2} ms, from its stamp {:.2} / {:.2} / {:.2} ms; setpoint interval {:.2} / {:.2} / {:.2} ms (p50 / p99 / max, {} setpoints)",
            self.arrival_p50_ms,
            self.arrival_p99_ms,
            self.arrival_max_ms,
            self.stamp_p50_ms,
            self.stamp_p99_ms,
            self.stamp_max_ms,
            self.interval_p50_ms,
            self.interval_p99_ms,
            self.interval_max_ms,
            self.samples
        )
    }
}
