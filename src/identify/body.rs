//! The rigid-body fits of `slung identify`, on a 100 Hz grid of smoothed motion (see
//! `smooth`), where the cable is taut:
//! - **cable length** l: the mean vehicle–load distance;
//! - **load drag** k_D = ½ ρ C_D A_L: the load's equation (eqs. 10–12) across the cable.
//!   With n the unit vector from the vehicle to the load and P = I − n nᵀ,
//!   P (a_L − g e₃) = −(k_D / m_L) P |v_L| v_L (the tension acts along n only; still air);
//! - **thrust map, load mass ratio and the vehicle's drag**: the vehicle's equation with
//!   the tension taken from the load's, g e₃ − a_F = (f_T(u) / m_F) b₃ + ρ n nᵀ (a_L −
//!   g e₃ + β |v_L| v_L) + γ v_F, ρ = m_L / m_F, β = k_D / m_L, γ = c_F / m_F (the frame's
//!   linear drag, `vehicle_drag`; still air), b₃ the body z axis in NED and u the
//!   normalised thrust sent L before. Linear in ρ, γ and the coefficients of f_T / m_F.
//!   (Not the centre of mass's equation: a_F's noise would sit in its response and in its
//!   regressor a_L − a_F at once and pull the mass ratio towards 1. Here the regressor
//!   holds a_L only, whose noise is small beside g.) Then μ = m_L / M = ρ / (1 + ρ) and f_T / M = (f_T / m_F) /
//!   (1 + ρ): M itself (the scale's figure) only sets the units of f_T.
//!
//! Units SI; NED inertial, FRD body.

use super::fit::{ols, ols_corrected, Estimate};
use super::series::{Pose, Series, Setpoint};
use super::smooth::{self, Motion};
use nalgebra::{DMatrix, DVector, Matrix3, Vector3};

/// The grid rate [Hz].
pub const GRID_HZ: f64 = 100.0;
/// The smallest smoothing half-width [s]: at 200 Hz and 1 mm noise, an acceleration noise
/// of about 0.1 m/s² per point, and 1 % attenuation of a 0.5 Hz swing.
pub const H_MIN: f64 = 0.1;
/// The load speed from which the drag is taken as identifiable [m/s] (the 1.5).
pub const DRAG_SPEED: f64 = 1.5;
/// The vehicle speed from which its own drag is taken as identifiable [m/s]: at 0.5 m/s a
/// c_F of 0.35 kg/s on 1 kg is 0.18 m/s², about the acceleration noise of a grid point.
pub const VEHICLE_DRAG_SPEED: f64 = 0.5;

/// The smoothed motion of both bodies at one grid time, where both fit.
#[derive(Debug, Clone)]
pub struct GridPoint {
    /// Time [s].
    pub t: f64,
    /// The vehicle.
    pub f: Motion,
    /// The load.
    pub l: Motion,
    /// Body z axis b₃ in NED (thrust acts along −b₃).
    pub b3: Vector3<f64>,
    /// The vehicle fit's acceleration kernel over the vehicle's poses.
    pub kernel: smooth::Kernel,
}

fn positions(p: &[Pose]) -> (Vec<f64>, Vec<Vector3<f64>>) {
    (
        p.iter().map(|x| x.t).collect(),
        p.iter().map(|x| x.r).collect(),
    )
}

/// The grid over the vehicle's span (at its sample times, at most [`GRID_HZ`]), where both
/// bodies' fits exist.
pub fn grid(s: &Series) -> Vec<GridPoint> {
    let (Some(a), Some(b)) = (s.vehicle.first(), s.vehicle.last()) else {
        return Vec::new();
    };
    if s.load.len() < smooth::MIN_SAMPLES {
        return Vec::new();
    }
    let (tf, rf) = positions(&s.vehicle);
    let (tl, rl) = positions(&s.load);
    let hf = smooth::half_width(&tf, H_MIN);
    let hl = smooth::half_width(&tl, H_MIN);
    // At the vehicle's own sample times, at most GRID_HZ: the grid is bounded by the
    // samples, whatever their stamps say (a damaged stamp far off cannot make it longer).
    let mut out = Vec::with_capacity(tf.len().min(((b.t - a.t) * GRID_HZ) as usize + 1));
    let mut last = f64::NEG_INFINITY;
    for &t in &tf {
        if t < last + 1.0 / GRID_HZ - 1e-9 {
            continue;
        }
        last = t;
        let (Some((f, kernel)), Some(l)) = (
            smooth::fit_with_kernel(&tf, &rf, t, hf),
            smooth::fit(&tl, &rl, t, hl),
        ) else {
            continue;
        };
        // Attitude: the nearer vehicle pose.
        let j = tf.partition_point(|&x| x < t).min(tf.len() - 1);
        let j = if j > 0 && (t - tf[j - 1]) < (tf[j] - t) {
            j - 1
        } else {
            j
        };
        let b3 = s.vehicle[j].q * Vector3::z();
        out.push(GridPoint {
            t,
            f,
            l,
            b3,
            kernel,
        });
    }
    out
}

/// Height above the ground (the load's lowest point while slack) below which the load
/// may be on it [m].
pub const GROUND_CLEARANCE: f64 = 0.1;

/// The cable length and the mask of `grid` where the equations hold: the cable taut
/// (distance within 5 % of the median, the load below the vehicle) and the load clear of
/// the ground (more than [`GROUND_CLEARANCE`] above its lowest point while slack; no
/// ground where the cable never went slack).
pub fn cable(grid: &[GridPoint], config: f64) -> (Estimate, Vec<bool>) {
    let d: Vec<f64> = grid.iter().map(|g| (g.l.r - g.f.r).norm()).collect();
    if d.len() < 100 {
        return (
            Estimate::none(
                "m",
                Some(config),
                format!(
                    "only {} grid points with both bodies tracked (100 needed)",
                    d.len()
                ),
            ),
            vec![false; d.len()],
        );
    }
    let mut sorted = d.clone();
    sorted.sort_by(f64::total_cmp);
    let med = sorted[sorted.len() / 2];
    // The ground, where the flight shows it: the load's highest z (NED: its lowest point)
    // while the cable is slack (a load resting at take-off or after touchdown). Within
    // GROUND_CLEARANCE of it the ground's push is a force no equation here has.
    let ground = grid
        .iter()
        .zip(&d)
        .filter(|(_, &d)| d < 0.95 * med)
        .map(|(g, _)| g.l.r.z)
        .fold(
            f64::INFINITY,
            |a: f64, z| if a.is_finite() { a.max(z) } else { z },
        );
    let taut: Vec<bool> = grid
        .iter()
        .zip(&d)
        .map(|(g, &d)| {
            (d - med).abs() < 0.05 * med && g.l.r.z > g.f.r.z && g.l.r.z < ground - GROUND_CLEARANCE
        })
        .collect();
    let v: Vec<f64> = d
        .iter()
        .zip(&taut)
        .filter(|(_, &t)| t)
        .map(|(d, _)| *d)
        .collect();
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    let sd = (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
    // Neighbouring grid points share their smoothing window: count windows, not points.
    let n_eff = (n / (2.0 * H_MIN * GRID_HZ)).max(1.0);
    let why =
        (v.len() < 100).then(|| format!("the cable was taut at only {} grid points", v.len()));
    (
        Estimate::new(mean, sd / n_eff.sqrt(), "m", Some(config), why),
        taut,
    )
}

/// β = k_D / m_L [1/m] from the load's equation across the cable, and the load's top speed
/// [m/s]; rows where taut.
pub fn drag_per_mass(grid: &[GridPoint], taut: &[bool], g: f64) -> (Option<(f64, f64)>, f64) {
    let mut xs = Vec::new();
    let mut ys = Vec::new();
    let mut vmax = 0.0f64;
    for (p, _) in grid.iter().zip(taut).filter(|(_, &t)| t) {
        let n = (p.l.r - p.f.r).normalize();
        let proj = Matrix3::identity() - n * n.transpose();
        let v = p.l.v;
        vmax = vmax.max(v.norm());
        let x = -(proj * (v * v.norm()));
        let y = proj * (p.l.a - Vector3::new(0.0, 0.0, g));
        xs.extend_from_slice(x.as_slice());
        ys.extend_from_slice(y.as_slice());
    }
    let x = DMatrix::from_column_slice(xs.len(), 1, &xs);
    let y = DVector::from_column_slice(&ys);
    let fit = ols(&x, &y, 3).map(|o| (o.beta[0], o.std_error[0]));
    (fit, vmax)
}

/// The taut grid points the vehicle's equations use, with the setpoint in force `lag`
/// before each: sent within 0.1 s of it, at least 1 s after the first setpoint, and the
/// autopilot obeying over the whole smoothing window (the kernel reaches H_MIN-ish either
/// side).
fn equation_rows<'a>(
    s: &'a Series,
    grid: &'a [GridPoint],
    taut: &'a [bool],
    lag: f64,
) -> impl Iterator<Item = (&'a GridPoint, &'a Setpoint)> + 'a {
    let first = s.setpoints.first().map_or(f64::INFINITY, |sp| sp.t);
    grid.iter()
        .zip(taut)
        .filter(|(_, &t)| t)
        .filter_map(move |(p, _)| {
            let sp = s.setpoint_at(p.t - lag)?;
            let (k0, k1) = (
                s.vehicle[p.kernel.first].t,
                s.vehicle[p.kernel.first + p.kernel.weights.len() - 1].t,
            );
            let ok = p.t - lag - sp.t <= 0.1
                && p.t >= first + 1.0
                && s.obeys_at(k0 - lag)
                && s.obeys_at(k1);
            ok.then_some((p, sp))
        })
}

/// The thrust map and mass-ratio regression.
#[derive(Debug, Clone)]
pub struct ThrustFit {
    /// μ = m_L / M (M = m_F + m_L) and its standard error.
    pub mu: (f64, f64),
    /// The vehicle's linear drag per total mass c_F / M and its standard error [1/s].
    pub drag_per_mass: (f64, f64),
    /// The vehicle's top speed over the rows [m/s].
    pub speed_max: f64,
    /// Coefficients of f_T(u) / M, lowest order first from u¹ (k₁, or k₁ and k₂) and
    /// their standard errors [m/s² per unit u^i].
    pub k: Vec<(f64, f64)>,
    /// Per row: (t [s], measured, predicted) of the z row of g − a_F, for the figure.
    pub samples: Vec<(f64, f64, f64)>,
    /// The normalised thrust's 5th and 95th percentiles [-].
    pub u_range: (f64, f64),
}

/// Fit μ and f_T/M = Σ k_i u^i (i = 1..=order) over the taut grid points with a setpoint
/// sent `lag` before; `beta` the load's k_D/m_L. See the module doc for the equation.
pub fn thrust(
    s: &Series,
    grid: &[GridPoint],
    taut: &[bool],
    g: f64,
    lag: f64,
    beta: f64,
    order: usize,
) -> Option<ThrustFit> {
    let mut rows: Vec<Vec<f64>> = Vec::new();
    let mut ys: Vec<f64> = Vec::new();
    let mut ts: Vec<f64> = Vec::new();
    let mut us: Vec<f64> = Vec::new();
    let mut noise_var: Vec<f64> = Vec::new();
    let mut speed_max: f64 = 0.0;
    s.setpoints.first()?;
    for (p, sp) in equation_rows(s, grid, taut, lag) {
        let u = sp.thrust;
        let v = p.l.v;
        let n = (p.l.r - p.f.r).normalize();
        let ge3 = Vector3::new(0.0, 0.0, g);
        // The tension per vehicle mass, along n, from the load's equation.
        let rho_col = n * n.dot(&(p.l.a - ge3 + beta * v * v.norm()));
        let y = ge3 - p.f.a;
        // The thrust terms u^k b₃, averaged by the vehicle fit's kernel (as a_F is), with
        // each pose's attitude and the thrust sent L before it.
        let mut forcing = vec![Vector3::zeros(); order];
        for (j, w) in p.kernel.weights.iter().enumerate() {
            let pose = &s.vehicle[p.kernel.first + j];
            let uj = s.setpoint_at(pose.t - lag).map_or(u, |sp| sp.thrust);
            let b3 = pose.q * Vector3::z();
            for (k, fk) in forcing.iter_mut().enumerate() {
                *fk += *w * uj.powi(k as i32 + 1) * b3;
            }
        }
        speed_max = speed_max.max(p.f.v.norm());
        for i in 0..3 {
            let mut row = vec![rho_col[i], p.f.v[i]];
            row.extend(forcing.iter().map(|fk| fk[i]));
            rows.push(row);
            ys.push(y[i]);
        }
        ts.push(p.t);
        us.push(u);
        noise_var.push(p.l.a_noise_var);
    }
    let n = rows.len();
    let cols = 2 + order;
    let x = DMatrix::from_fn(n, cols, |i, j| rows[i][j]);
    let y = DVector::from_column_slice(&ys);
    // The load's acceleration noise sits in ρ's regressor (one axis of it: along n).
    let mut noise = DMatrix::zeros(cols, cols);
    noise[(0, 0)] = noise_var.iter().sum::<f64>();
    let o = ols_corrected(&x, &y, 3, Some(&noise))?;
    let pred = &x * &o.beta;
    let samples = (0..n / 3)
        .map(|k| (ts[k], ys[3 * k + 2], pred[3 * k + 2]))
        .collect();
    us.sort_by(f64::total_cmp);
    let q = |p: f64| us[((us.len() - 1) as f64 * p).round() as usize];
    // μ = ρ / (1 + ρ); f_T / M = k_F / (1 + ρ) (first-order errors, the covariance
    // between ρ and k_F neglected).
    let (rho, rho_se) = (o.beta[0], o.std_error[0]);
    let mu = rho / (1.0 + rho);
    let mu_se = rho_se / (1.0 + rho).powi(2);
    // c_F / M = γ / (1 + ρ), as for the thrust coefficients.
    let (gamma, gamma_se) = (o.beta[1], o.std_error[1]);
    Some(ThrustFit {
        mu: (mu, mu_se),
        drag_per_mass: (gamma / (1.0 + rho), gamma_se / (1.0 + rho)),
        speed_max,
        k: (2..cols)
            .map(|j| {
                let k = o.beta[j] / (1.0 + rho);
                let rel =
                    ((o.std_error[j] / o.beta[j]).powi(2) + (rho_se / (1.0 + rho)).powi(2)).sqrt();
                (k, (k * rel).abs())
            })
            .collect(),
        samples,
        u_range: (q(0.05), q(0.95)),
    })
}

/// The mass ratio from the swing: the fit of the load's swing against the vehicle.
#[derive(Debug, Clone)]
pub struct SwingFit {
    /// μ = m_L / M and its standard error.
    pub mu: (f64, f64),
    /// The free swing's angular frequency at the hover, ω_s = √((g / l) M / m_F), and its
    /// standard error [rad/s].
    pub omega: (f64, f64),
    /// Per row: (t [s], measured, predicted) of the relative acceleration across the cable
    /// along its largest component, for the figure [m/s²].
    pub samples: Vec<(f64, f64, f64)>,
}

/// The mass ratio from the swing frequency. Across the cable (P = I − n nᵀ) the relative
/// acceleration of the load has no tension in it:
/// P (a_L − a_F + β |v_L| v_L) = (f_T(u) / m_F) P b₃ + (c_F / m_F) P v_F,
/// which linearised about the hover is d̈ + ω_s² d = ω_s² l θ with d the load's offset
/// from under the vehicle, θ the vehicle's tilt against the cable and ω_s² = (g / l)
/// (1 + m_L / m_F), the swing's frequency on a vehicle free to move (not the one the
/// closed loop shows). The fit gives f_T / m_F per unit of the thrust map's shape s(u)
/// (`k2_over_k1`: s = u + (k₂/k₁) u², as the vehicle's equation found it); the vertical
/// balance of the centre of mass over the flight, f_T b₃,z = M (g − a_cm,z) on average
/// (accelerations and vertical drag average out over a flight that starts and ends at
/// rest), gives f_T / M per unit s(u), independently of the masses; their ratio is M / m_F,
/// so μ = 1 − (f_T / M) / (f_T / m_F). Only a_L − a_F sits in the response; the regressors
/// hold the attitude, the thrust sent and v_F. Rows as for [`thrust`]. `cable` is l [m].
#[allow(clippy::too_many_arguments)]
pub fn swing(
    s: &Series,
    grid: &[GridPoint],
    taut: &[bool],
    g: f64,
    lag: f64,
    beta: f64,
    k2_over_k1: f64,
    cable: f64,
) -> Result<SwingFit, String> {
    const FEW: &str = "too few taut grid points with a setpoint in force";
    let shape = |u: f64| u + k2_over_k1 * u * u;
    let mut rows: Vec<[f64; 2]> = Vec::new();
    let mut ys: Vec<f64> = Vec::new();
    let mut ts: Vec<f64> = Vec::new();
    // Per row, for the vertical balance: the z accelerations of both bodies and s(u) b₃,z.
    let mut vertical: Vec<(f64, f64, f64)> = Vec::new();
    for (p, sp) in equation_rows(s, grid, taut, lag) {
        // s(u) P b₃, averaged by the vehicle fit's kernel as a_F is (as in `thrust`), with
        // each pose's own cable direction (the load where its fit puts it at that time):
        // P turns with the swing within the window, and taking it out of the average
        // biased the ratio by a few per cent.
        let mut x_thrust = Vector3::zeros();
        let mut forcing_z = 0.0;
        for (j, w) in p.kernel.weights.iter().enumerate() {
            let pose = &s.vehicle[p.kernel.first + j];
            let uj = s
                .setpoint_at(pose.t - lag)
                .map_or(sp.thrust, |sp| sp.thrust);
            let dt = pose.t - p.t;
            let r_l = p.l.r + p.l.v * dt + p.l.a * (0.5 * dt * dt);
            let Some(nj) = (r_l - pose.r).try_normalize(1e-6) else {
                continue;
            };
            let b3 = pose.q * Vector3::z();
            x_thrust += *w * shape(uj) * (b3 - nj * nj.dot(&b3));
            forcing_z += *w * shape(uj) * b3.z;
        }
        let n = (p.l.r - p.f.r).normalize();
        let proj = Matrix3::identity() - n * n.transpose();
        let v = p.l.v;
        let y = proj * (p.l.a - p.f.a + beta * v * v.norm());
        let x_drag = proj * p.f.v;
        for i in 0..3 {
            rows.push([x_thrust[i], x_drag[i]]);
            ys.push(y[i]);
        }
        ts.push(p.t);
        vertical.push((p.f.a.z, p.l.a.z, forcing_z));
    }
    let n_rows = rows.len();
    let x = DMatrix::from_fn(n_rows, 2, |i, j| rows[i][j]);
    let y = DVector::from_column_slice(&ys);
    let o = ols(&x, &y, 3).ok_or(FEW)?;
    let (c, c_se) = (o.beta[0], o.std_error[0]);
    if c.is_nan() || c <= 0.0 {
        return Err(format!(
            "the load hardly swung against the vehicle (f_T/m_F fitted as {c:.3} m/s² per unit thrust)"
        ));
    }
    // f_T / M per unit s(u): κ Σ s b₃,z = Σ (g − a_cm,z), a_cm = (1 − μ) a_F + μ a_L,
    // with μ from the fit (twice: the acceleration term is small).
    let n = vertical.len() as f64;
    let den: f64 = vertical.iter().map(|v| v.2).sum();
    if den.is_nan() || den <= 0.0 {
        return Err("the thrust sent never held the vehicle up (no vertical balance)".into());
    }
    let mut mu = 0.0;
    let mut kappa = 0.0;
    for _ in 0..3 {
        let num: f64 = vertical
            .iter()
            .map(|v| g - ((1.0 - mu) * v.0 + mu * v.1))
            .sum();
        kappa = num / den;
        mu = 1.0 - kappa / c;
    }
    // κ's standard error from the rows' scatter about the balance, per smoothing window.
    let scatter = vertical
        .iter()
        .map(|v| (g - ((1.0 - mu) * v.0 + mu * v.1) - kappa * v.2).powi(2))
        .sum::<f64>()
        / (n - 1.0).max(1.0);
    let n_eff = (n / (2.0 * H_MIN * GRID_HZ)).max(1.0);
    let kappa_se = scatter.sqrt() / (den / n) / n_eff.sqrt();
    let ratio = kappa / c;
    let mu_se = ratio * ((c_se / c).powi(2) + (kappa_se / kappa).powi(2)).sqrt();
    // ω_s² = (g / l) M / m_F = (g / l) / (1 − μ).
    let omega = (g / cable / (1.0 - mu)).sqrt();
    let omega_se = 0.5 * omega * mu_se / (1.0 - mu);
    // The figure: each row's largest-component axis, measured against predicted.
    let pred = &x * &o.beta;
    let samples = (0..n_rows / 3)
        .map(|k| {
            let i = (0..3)
                .max_by(|&a, &b| ys[3 * k + a].abs().total_cmp(&ys[3 * k + b].abs()))
                .unwrap_or(0);
            (ts[k], ys[3 * k + i], pred[3 * k + i])
        })
        .collect();
    Ok(SwingFit {
        mu: (mu, mu_se),
        omega: (omega, omega_se),
        samples,
    })
}
