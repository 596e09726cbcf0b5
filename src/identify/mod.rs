//! `slung identify`: the vehicle's physical parameters from one recorded flight. Owns the
//! pipeline from a tlog to the identified values with their uncertainties, the config
//! fragment `identified.toml` that flies with them, and the fit figures.
//!
//! What it estimates, in order (each step uses the ones before):
//! 1. the **rate loop**: its time constant τ and dead time L ([`rate_loop`]), from the
//!    setpoints' body rates against ATTITUDE's;
//! 2. the **cable length** l, from the mocap distance while taut ([`body::cable`]);
//! 3. the **load drag** C_D·A_L, from the load's acceleration across the cable
//!    ([`body::drag_per_mass`]);
//! 4. the **thrust map** (normalised thrust → N: gain, hover value, a quadratic term where
//!    the data supports it), the **load mass ratio** m_L / M and the vehicle's own linear
//!    **drag** c_F, from the vehicle's acceleration: the thrust, the tension's pull (the
//!    tension from the load's own acceleration) and the drag ([`body::thrust`]);
//! 5. the **mass ratio again, from the swing frequency**: the load's swing against the
//!    vehicle, whose free frequency is √((g / l)(1 + m_L / m_F)) ([`body::swing`]), with
//!    the thrust per total mass from the vertical balance; the two ratios are compared.
//!
//! The total mass M = m_F + m_L is not identifiable from motion (every force scales
//! with it): it comes from `--total-mass` (a scale's figure) or the config.
//!
//! Where the flight does not excite a parameter, it is reported as not identifiable, with
//! the reason and the estimate's uncertainty, and left out of `identified.toml`.
//! Units SI; NED inertial, FRD body.

pub mod body;
pub mod fit;
pub mod rate_loop;
pub mod series;
pub mod smooth;

use crate::config::Config;
use crate::link::tlog::TlogRecord;
pub use fit::{Estimate, Z95};
use serde::Serialize;
pub use series::Series;
use std::f64::consts::TAU;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Options of `slung identify`.
#[derive(Debug, Clone, Default)]
pub struct IdentifyOptions {
    /// The total mass m_F + m_L [kg] (a scale's figure); None: the config's.
    pub total_mass: Option<f64>,
    /// The tlog's name, for the fragment's header.
    pub source: String,
}

/// Why identification could not start.
#[derive(Debug, thiserror::Error)]
pub enum IdentifyError {
    #[error("the tlog has no vehicle pose (ATT_POS_MOCAP from system {sys}, component {comp}): nothing to identify")]
    NoVehicle { sys: u8, comp: u8 },
    #[error("the tlog has no load pose (ATT_POS_MOCAP from system {sys}, component {comp}): the load cannot be identified")]
    NoLoad { sys: u8, comp: u8 },
    #[error(
        "the tlog has no setpoints (SET_ATTITUDE_TARGET from system {0}): the commands are needed"
    )]
    NoSetpoints(u8),
    #[error("--total-mass {0}: must be a mass within (0, 100] kg")]
    BadMass(f64),
}

/// The thrust map found.
#[derive(Debug, Clone, Serialize)]
pub struct ThrustMap {
    /// Gain: thrust at u = 1 of the linear map f_T = gain · u [N].
    pub gain_n: Estimate,
    /// Normalised thrust that holds the total weight, M g / gain [-].
    pub hover_thrust: Estimate,
    /// Quadratic coefficient c₂ of f_T = c₁ u + c₂ u² [N], where significant.
    pub quadratic_n: Estimate,
    /// c₁ of that quadratic [N] (NaN where the quadratic is not significant).
    pub quadratic_c1_n: f64,
    /// The thrust sent spanned [p5, p95] [-].
    pub u_range: [f64; 2],
}

/// Everything identified.
#[derive(Debug, Clone, Serialize)]
pub struct Identified {
    /// Total mass used, and where it came from.
    pub total_mass_kg: f64,
    /// "--total-mass" or "config".
    pub total_mass_source: String,
    /// Load mass ratio m_L / M [-], from the tension's pull on the vehicle (the vehicle's
    /// equation, [`body::thrust`]); m_F and m_L below are from it.
    pub mass_ratio: Estimate,
    /// Load mass ratio m_L / M [-] from the swing frequency (the load's swing against the
    /// vehicle, [`body::swing`]): a second estimate, independent of the first's regressors.
    pub mass_ratio_swing: Estimate,
    /// The swing's frequency on a vehicle free to move, ω_s / 2π = √((g / l) M / m_F) / 2π
    /// [Hz], from that fit (the closed loop's own swing is another).
    pub swing_frequency: Estimate,
    /// m_F = (1 − μ) M [kg].
    pub m_f: Estimate,
    /// m_L = μ M [kg].
    pub m_l: Estimate,
    /// Cable length l [m].
    pub cable_length: Estimate,
    /// The load's C_D·A_L [m²].
    pub drag_area: Estimate,
    /// The vehicle's own linear drag c_F, `[model] vehicle_drag` [kg/s].
    pub vehicle_drag: Estimate,
    /// The load's top speed over the flight [m/s].
    pub load_speed_max: f64,
    /// The thrust map.
    pub thrust: ThrustMap,
    /// Rate-loop time constant τ [s].
    pub rate_tau: Estimate,
    /// Command dead time L [s].
    pub latency: Estimate,
    /// How the streams were put on one clock.
    pub clock: Vec<String>,
    /// Samples used: vehicle poses, load poses, setpoints, ATTITUDE, grid points (taut).
    pub counts: Counts,
    /// The fit data for the figures (not serialised).
    #[serde(skip)]
    pub figures: FigureData,
}

/// Samples used.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct Counts {
    pub vehicle_poses: usize,
    pub load_poses: usize,
    pub setpoints: usize,
    pub attitude: usize,
    pub grid_points: usize,
    pub taut_points: usize,
}

/// What the figures draw: measured against predicted.
#[derive(Debug, Clone, Default)]
pub struct FigureData {
    /// (t, measured p, q, r, predicted p, q, r).
    pub rates: Vec<(f64, [f64; 3], [f64; 3])>,
    /// (t, vehicle–load distance) and the fitted l.
    pub cable: Vec<(f64, f64)>,
    /// (t, measured, predicted) of the z row of the vehicle's equation g e3 − a_F =
    /// thrust + the load's tension (see [`body::thrust`]) [m/s²].
    pub thrust: Vec<(f64, f64, f64)>,
    /// (t, measured, predicted) of the load's acceleration across the cable, its component
    /// along the velocity [m/s²].
    pub drag: Vec<(f64, f64, f64)>,
    /// (t, measured, predicted) of the relative acceleration across the cable (see
    /// [`body::swing`]), its largest component [m/s²].
    pub swing: Vec<(f64, f64, f64)>,
}

/// Identify from `records` with the ids and the nominal values of `cfg`.
pub fn identify(
    records: &[TlogRecord],
    cfg: &Config,
    opts: &IdentifyOptions,
) -> Result<Identified, IdentifyError> {
    let p = &cfg.model;
    let (total_mass, total_mass_source) = match opts.total_mass {
        Some(m) if m.is_finite() && m > 0.0 && m <= 100.0 => (m, "--total-mass".to_string()),
        Some(m) => return Err(IdentifyError::BadMass(m)),
        None => (p.m_f + p.m_l, "the config (m_f + m_l)".to_string()),
    };
    let s = Series::from_records(records, cfg);
    let fly = &cfg.fly;
    if s.vehicle.is_empty() {
        return Err(IdentifyError::NoVehicle {
            sys: fly.mocap_system_id,
            comp: fly.vehicle_component_id,
        });
    }
    if s.load.is_empty() {
        return Err(IdentifyError::NoLoad {
            sys: fly.mocap_system_id,
            comp: fly.load_component_id,
        });
    }
    if s.setpoints.is_empty() {
        return Err(IdentifyError::NoSetpoints(fly.session.gcs_system_id));
    }
    let g = p.g;
    // 1. The rate loop.
    let rl = rate_loop::fit(&s, cfg.estimator.command_delay);
    let lag = if rl.latency.value.is_finite() {
        rl.latency.value
    } else {
        0.0
    };
    // 2. The cable.
    let grid = body::grid(&s);
    let (cable_length, taut) = body::cable(&grid, p.cable_length);
    let n_taut = taut.iter().filter(|t| **t).count();
    // 3. The load's drag per mass.
    let (beta, vmax) = body::drag_per_mass(&grid, &taut, g);
    // 4. Thrust and mass ratio (the drag enters with β).
    let beta_v = beta.map(|b| b.0).unwrap_or(0.0);
    let lin = body::thrust(&s, &grid, &taut, g, lag, beta_v, 1);
    let quad = body::thrust(&s, &grid, &taut, g, lag, beta_v, 2);
    let config_gain = cfg.fly.thrust.thrust_n(1.0);
    let none_all = |why: &str| Estimate::none("", None, why.to_string());
    // Why nothing of the vehicle's equation can be fitted.
    let no_rows = "too few taut grid points with a setpoint in force";
    let vehicle_drag = match &lin {
        None => Estimate::none("kg/s", Some(p.vehicle_drag), no_rows.into()),
        Some(f) => {
            let (c, c_se) = f.drag_per_mass;
            let why = (f.speed_max < body::VEHICLE_DRAG_SPEED).then(|| {
                format!(
                    "the vehicle reached only {:.2} m/s (< {} m/s): its drag is too small to see",
                    f.speed_max,
                    body::VEHICLE_DRAG_SPEED
                )
            });
            Estimate::new(
                c * total_mass,
                c_se * total_mass,
                "kg/s",
                Some(p.vehicle_drag),
                why,
            )
        }
    };
    let config_mu = p.m_l / (p.m_f + p.m_l);
    let (mass_ratio, m_f, m_l, thrust, thrust_samples) = match &lin {
        None => {
            let why = no_rows;
            (
                none_all(why),
                Estimate::none("kg", Some(p.m_f), why.into()),
                Estimate::none("kg", Some(p.m_l), why.into()),
                ThrustMap {
                    gain_n: Estimate::none("N", Some(config_gain), why.into()),
                    hover_thrust: Estimate::none("", None, why.into()),
                    quadratic_n: Estimate::none("N", None, why.into()),
                    quadratic_c1_n: f64::NAN,
                    u_range: [f64::NAN; 2],
                },
                Vec::new(),
            )
        }
        Some(f) => {
            let (mu, mu_se) = f.mu;
            // The load must swing against the vehicle for its pull to show. An estimate
            // too small to fix to 10 % but far more precise than the config's ratio is a
            // different finding: the vehicle feels far less pull than the config says (a
            // very light load, or one that pulls nothing, such as a test's virtual load).
            let mu_why = (mu_se > 0.1 * mu.abs().max(1e-3)).then(|| {
                // Only where the whole interval lies below half the config's ratio.
                if mu.abs() + Z95 * mu_se < 0.5 * config_mu {
                    format!(
                        "the vehicle feels far less pull than the config's m_L/M = \
                         {config_mu:.4}: m_L/M = {mu:.4} ± {:.4} (95 %), too small to fix to \
                         10 % (a very light load, or one that pulls nothing)",
                        Z95 * mu_se
                    )
                } else {
                    "the load hardly swung relative to the vehicle (its pull is lost in the noise)"
                        .to_string()
                }
            });
            let mr = Estimate::new(mu, mu_se, "", Some(config_mu), mu_why.clone());
            let m_f = Estimate::new(
                (1.0 - mu) * total_mass,
                mu_se * total_mass,
                "kg",
                Some(p.m_f),
                mu_why.clone(),
            );
            let m_l = Estimate::new(
                mu * total_mass,
                mu_se * total_mass,
                "kg",
                Some(p.m_l),
                mu_why,
            );
            let (k1, k1_se) = f.k[0];
            let gain = k1 * total_mass;
            let u_why = (f.u_range.1 - f.u_range.0 < 0.01).then(|| {
                format!(
                    "the thrust sent hardly varied ({:.3}..{:.3})",
                    f.u_range.0, f.u_range.1
                )
            });
            let gain_n = Estimate::new(gain, k1_se * total_mass, "N", Some(config_gain), u_why);
            let hover = g / k1;
            let hover_thrust = Estimate::new(
                hover,
                hover * k1_se / k1,
                "",
                cfg.fly.thrust.normalise(total_mass * g).ok(),
                None,
            );
            let (quadratic_n, c1) = match &quad {
                Some(q) if q.k.len() == 2 => {
                    let (k2, k2_se) = q.k[1];
                    let why = (k2.abs() < 4.0 * k2_se).then(|| {
                        format!(
                            "not significant: |c₂| < 4 standard errors over u in [{:.2}, {:.2}] (the linear map suffices)",
                            q.u_range.0, q.u_range.1
                        )
                    });
                    let c1 = if why.is_none() {
                        q.k[0].0 * total_mass
                    } else {
                        f64::NAN
                    };
                    (
                        Estimate::new(k2 * total_mass, k2_se * total_mass, "N", None, why),
                        c1,
                    )
                }
                _ => (
                    Estimate::none("N", None, "the quadratic fit failed".into()),
                    f64::NAN,
                ),
            };
            (
                mr,
                m_f,
                m_l,
                ThrustMap {
                    gain_n,
                    hover_thrust,
                    quadratic_n,
                    quadratic_c1_n: c1,
                    u_range: [f.u_range.0, f.u_range.1],
                },
                f.samples.clone(),
            )
        }
    };
    // 5. The mass ratio again, from the swing frequency, with the thrust map's shape
    // (c₂/c₁ where the quadratic is significant) and the cable's length.
    let k2_over_k1 = match &quad {
        Some(q) if thrust.quadratic_n.identifiable && q.k.len() == 2 => q.k[1].0 / q.k[0].0,
        _ => 0.0,
    };
    let swing = if cable_length.value.is_finite() {
        body::swing(
            &s,
            &grid,
            &taut,
            g,
            lag,
            beta_v,
            k2_over_k1,
            cable_length.value,
        )
    } else {
        Err("it needs the cable's length, which is not identifiable here".to_string())
    };
    let config_swing_hz = (g / p.cable_length * (1.0 + p.m_l / p.m_f)).sqrt() / TAU;
    let (mass_ratio_swing, swing_frequency, swing_samples) = match swing {
        Err(why) => (
            Estimate::none("", Some(config_mu), why.clone()),
            Estimate::none("Hz", Some(config_swing_hz), why),
            Vec::new(),
        ),
        Ok(f) => {
            let (mu, mu_se) = f.mu;
            let why = (mu_se > 0.1 * mu.abs().max(1e-3)).then(|| {
                format!(
                    "the load's swing against the vehicle does not fix m_L/M to 10 % ({mu:.4} ± {:.4}, 95 %)",
                    Z95 * mu_se
                )
            });
            (
                Estimate::new(mu, mu_se, "", Some(config_mu), why.clone()),
                Estimate::new(
                    f.omega.0 / TAU,
                    f.omega.1 / TAU,
                    "Hz",
                    Some(config_swing_hz),
                    why,
                ),
                f.samples,
            )
        }
    };
    // C_D·A_L = 2 β m_L / ρ.
    let config_cda = p.load_drag_coefficient * p.load_area;
    let drag_area = match beta {
        None => Estimate::none("m²", Some(config_cda), "too few taut grid points".into()),
        Some((b, b_se)) => {
            let ml = m_l.value;
            let cda = 2.0 * b * ml / p.air_density;
            let rel = ((b_se / b).powi(2) + (m_l.std_error / ml).powi(2)).sqrt();
            let why = if vmax < body::DRAG_SPEED {
                Some(format!(
                    "the load reached only {vmax:.2} m/s (< {} m/s): its drag is too small to see",
                    body::DRAG_SPEED
                ))
            } else if !m_l.identifiable {
                Some("it needs m_L, which is not identifiable here".into())
            } else {
                None
            };
            Estimate::new(cda, (rel * cda).abs(), "m²", Some(config_cda), why)
        }
    };
    let figures = FigureData {
        rates: rl.samples.clone(),
        cable: grid.iter().map(|g| (g.t, (g.l.r - g.f.r).norm())).collect(),
        thrust: thrust_samples,
        drag: drag_samples(&grid, &taut, g, beta_v),
        swing: swing_samples,
    };
    Ok(Identified {
        total_mass_kg: total_mass,
        total_mass_source,
        mass_ratio,
        mass_ratio_swing,
        swing_frequency,
        m_f,
        m_l,
        cable_length,
        drag_area,
        vehicle_drag,
        load_speed_max: vmax,
        thrust,
        rate_tau: rl.tau,
        latency: rl.latency,
        clock: s.notes.clone(),
        counts: Counts {
            vehicle_poses: s.vehicle.len(),
            load_poses: s.load.len(),
            setpoints: s.setpoints.len(),
            attitude: s.rates.len(),
            grid_points: grid.len(),
            taut_points: n_taut,
        },
        figures,
    })
}

/// The drag figure's data: the load's acceleration across the cable along its velocity,
/// measured and β-predicted.
fn drag_samples(
    grid: &[body::GridPoint],
    taut: &[bool],
    g: f64,
    beta: f64,
) -> Vec<(f64, f64, f64)> {
    use nalgebra::{Matrix3, Vector3};
    grid.iter()
        .zip(taut)
        .filter(|(_, &t)| t)
        .filter_map(|(p, _)| {
            let n = (p.l.r - p.f.r).normalize();
            let proj = Matrix3::identity() - n * n.transpose();
            let v = p.l.v;
            let dir = (proj * v).try_normalize(1e-6)?;
            let y = (proj * (p.l.a - Vector3::new(0.0, 0.0, g))).dot(&dir);
            let x = -(proj * (v * v.norm())).dot(&dir) * beta;
            Some((p.t, y, x))
        })
        .collect()
}

impl Identified {
    /// The config fragment that flies with the identified values: `[model]` masses, cable
    /// length and drag coefficient (C_D·A_L over the config's `load_area`), `[fly.thrust]`
    /// (and `[limits] thrust_max` where full throttle delivers less than the config's
    /// limit), and `[estimator] command_delay` = L + τ (the controller's model has no rate loop: a
    /// first-order lag delays like a dead time of τ at low frequency). A parameter that is
    /// not identifiable is left out, with a comment saying why.
    pub fn to_toml(&self, cfg: &Config, source: &str) -> String {
        let mut s = String::new();
        let _ = writeln!(
            s,
            "# slung identify {source}: the identified vehicle. Use it after your own config:\n\
             #   slung fly --config mine.toml --config identified.toml ...\n\
             # Total mass {:.4} kg from {}. Values ± 1.96 standard errors (95 %).",
            self.total_mass_kg, self.total_mass_source
        );
        let line = |s: &mut String, key: &str, e: &Estimate, value: f64, digits: usize| {
            if e.identifiable {
                let unit = if e.unit.is_empty() {
                    String::new()
                } else {
                    format!(" {}", e.unit)
                };
                let _ = writeln!(
                    s,
                    "{key} = {value:.digits$}    # ± {:.digits$}{unit}",
                    Z95 * e.std_error
                );
            } else {
                let _ = writeln!(
                    s,
                    "# {key}: {}",
                    e.reason.as_deref().unwrap_or("not identifiable")
                );
            }
        };
        let _ = writeln!(s, "\n[model]");
        line(&mut s, "m_f", &self.m_f, self.m_f.value, 4);
        line(&mut s, "m_l", &self.m_l, self.m_l.value, 4);
        let sw = &self.mass_ratio_swing;
        if sw.identifiable {
            let _ = writeln!(
                s,
                "# m_l above: the tension's pull. From the swing frequency ({:.3} Hz free): m_L/M = {:.4} ± {:.4}, m_l = {:.4} kg",
                self.swing_frequency.value,
                sw.value,
                Z95 * sw.std_error,
                sw.value * self.total_mass_kg
            );
        }
        line(
            &mut s,
            "cable_length",
            &self.cable_length,
            self.cable_length.value,
            4,
        );
        let area = cfg.model.load_area;
        // C_D is a pure number: its line carries no unit (it said m², C_D·A_L's).
        let cd = Estimate {
            std_error: self.drag_area.std_error / area,
            unit: "",
            ..self.drag_area.clone()
        };
        let _ = writeln!(s, "# C_D·A_L = C_D × load_area ({area} m²)");
        line(
            &mut s,
            "load_drag_coefficient",
            &cd,
            self.drag_area.value / area,
            4,
        );
        // The model's drag is not negative: an estimate below 0 (noise about none) is 0.
        line(
            &mut s,
            "vehicle_drag",
            &self.vehicle_drag,
            self.vehicle_drag.value.max(0.0),
            4,
        );
        let _ = writeln!(s, "\n[fly.thrust]");
        let t = &self.thrust;
        if t.quadratic_n.identifiable && t.quadratic_c1_n.is_finite() {
            let _ = writeln!(
                s,
                "curve = \"polynomial\"\ncoeffs = [0.0, {:.4}, {:.4}]    # f_T = c1 u + c2 u² [N]",
                t.quadratic_c1_n, t.quadratic_n.value
            );
        } else if t.gain_n.identifiable {
            let _ = writeln!(s, "curve = \"linear\"");
            line(&mut s, "max_thrust_n", &t.gain_n, t.gain_n.value, 4);
            let _ = writeln!(s, "# hover thrust {:.4} (normalised)", t.hover_thrust.value);
        } else {
            line(&mut s, "max_thrust_n", &t.gain_n, t.gain_n.value, 4);
        }
        // The thrust map must reach Table 1's f_T,max, or commands clip: a vehicle that
        // delivers less at full throttle than the config's limit gets its own limit.
        let top = if t.quadratic_n.identifiable && t.quadratic_c1_n.is_finite() {
            t.quadratic_c1_n + t.quadratic_n.value
        } else {
            t.gain_n.value
        };
        if (t.gain_n.identifiable || t.quadratic_n.identifiable) && top < cfg.limits.thrust_max {
            let limit = (top * 1000.0).floor() / 1000.0;
            let _ = writeln!(
                s,
                "\n[limits]\nthrust_max = {limit:.3}    # N: full throttle delivers {top:.4} N, below the config's {} N",
                cfg.limits.thrust_max
            );
        }
        let _ = writeln!(s, "\n[estimator]");
        if self.latency.identifiable && self.rate_tau.identifiable {
            let d = self.latency.value + self.rate_tau.value;
            let se = (self.latency.std_error.powi(2) + self.rate_tau.std_error.powi(2)).sqrt();
            let _ = writeln!(
                s,
                "command_delay = {d:.4}    # ± {:.4} s: dead time L = {:.4} s + rate-loop τ = {:.4} s",
                Z95 * se,
                self.latency.value,
                self.rate_tau.value
            );
        } else {
            let why = self
                .latency
                .reason
                .clone()
                .or(self.rate_tau.reason.clone())
                .unwrap_or_default();
            let _ = writeln!(s, "# command_delay: {why}");
        }
        s
    }

    /// The JSON report.
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::to_value(self).unwrap_or(serde_json::Value::Null)
    }

    /// The report as text, one parameter a line.
    pub fn summary(&self) -> String {
        let mut s = String::new();
        let rows: [(&str, &Estimate); 13] = [
            ("rate-loop τ", &self.rate_tau),
            ("dead time L", &self.latency),
            ("cable length l", &self.cable_length),
            ("mass ratio m_L/M", &self.mass_ratio),
            ("m_L/M (swing)", &self.mass_ratio_swing),
            ("free swing", &self.swing_frequency),
            ("m_F", &self.m_f),
            ("m_L", &self.m_l),
            ("C_D·A_L", &self.drag_area),
            ("vehicle drag c_F", &self.vehicle_drag),
            ("thrust gain", &self.thrust.gain_n),
            ("hover thrust", &self.thrust.hover_thrust),
            ("quadratic c₂", &self.thrust.quadratic_n),
        ];
        let _ = writeln!(
            s,
            "total mass {:.4} kg ({}); load top speed {:.2} m/s",
            self.total_mass_kg, self.total_mass_source, self.load_speed_max
        );
        for (name, e) in rows {
            let cfg = e
                .config
                .map(|c| format!("   [config {c:.5}]"))
                .unwrap_or_default();
            let _ = writeln!(s, "{name:>18}: {}{cfg}", e.summary());
        }
        if let Some(a) = self.mass_ratio_agreement() {
            let _ = writeln!(s, "  {a}");
        }
        for n in &self.clock {
            let _ = writeln!(s, "  clock: {n}");
        }
        s
    }

    /// Whether the two mass ratios (the tension's pull, the swing frequency) agree within
    /// their combined 95 % interval, in words; None unless one is identifiable and both
    /// have a finite value and error (a wide one can still rule the other out).
    pub fn mass_ratio_agreement(&self) -> Option<String> {
        let (a, b) = (&self.mass_ratio, &self.mass_ratio_swing);
        let finite = |e: &Estimate| e.value.is_finite() && e.std_error.is_finite();
        if !((a.identifiable || b.identifiable) && finite(a) && finite(b)) {
            return None;
        }
        let d = a.value - b.value;
        let bound = Z95 * (a.std_error.powi(2) + b.std_error.powi(2)).sqrt();
        Some(if d.abs() <= bound {
            format!("the two mass ratios agree: they differ by {d:.4}, within ± {bound:.4} (95 %)")
        } else {
            format!(
                "the two mass ratios disagree: they differ by {d:.4}, beyond ± {bound:.4} (95 %): a force neither model has (the cable's own mass or stretch, a load that is not a point, wind, a payload simulation that is not a rigid pendulum) acts on one of them"
            )
        })
    }

    /// Write the fit figures (SVG and PNG) under `dir`: rates, cable, thrust, drag, swing.
    pub fn write_figures(&self, dir: &Path) -> Result<Vec<PathBuf>, String> {
        use crate::plots::{line_plot, Series as Line};
        use plotters::style::RGBColor;
        std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
        let (meas, pred) = (RGBColor(30, 30, 30), RGBColor(220, 50, 50));
        let pair = |name: &str, v: Vec<(f64, f64)>, w: Vec<(f64, f64)>| {
            vec![
                Line {
                    label: format!("{name} measured"),
                    color: meas,
                    points: v,
                },
                Line {
                    label: format!("{name} predicted"),
                    color: pred,
                    points: w,
                },
            ]
        };
        let f = &self.figures;
        let l = self.cable_length.value;
        let xy = |v: &[(f64, f64, f64)], k: usize| -> Vec<(f64, f64)> {
            v.iter()
                .map(|r| (r.0, if k == 1 { r.1 } else { r.2 }))
                .collect()
        };
        // (file, title, y label, measured against predicted).
        let figures = [
            (
                "identify_rates",
                format!(
                    "Rate loop: τ = {:.4} s, L = {:.4} s",
                    self.rate_tau.value, self.latency.value
                ),
                "p [rad/s]",
                pair(
                    "roll rate p",
                    f.rates.iter().map(|r| (r.0, r.1[0])).collect(),
                    f.rates.iter().map(|r| (r.0, r.2[0])).collect(),
                ),
            ),
            (
                "identify_cable",
                format!("Cable: l = {l:.4} m"),
                "|r_L - r_F| [m]",
                pair(
                    "distance",
                    f.cable.clone(),
                    f.cable.iter().map(|c| (c.0, l)).collect(),
                ),
            ),
            (
                "identify_thrust",
                format!(
                    "Thrust and mass ratio: gain {:.3} N, m_L/M = {:.4}",
                    self.thrust.gain_n.value, self.mass_ratio.value
                ),
                "vehicle, z row of g e3 - a_F [m/s^2]",
                pair("g - a_z", xy(&f.thrust, 1), xy(&f.thrust, 2)),
            ),
            (
                "identify_drag",
                format!("Load drag: C_D A_L = {:.5} m^2", self.drag_area.value),
                "along the load's velocity [m/s^2]",
                pair("across-cable accel.", xy(&f.drag, 1), xy(&f.drag, 2)),
            ),
            (
                "identify_swing",
                format!(
                    "Swing: m_L/M = {:.4}, free swing {:.3} Hz",
                    self.mass_ratio_swing.value, self.swing_frequency.value
                ),
                "a_L - a_F across the cable [m/s^2]",
                pair("relative accel.", xy(&f.swing, 1), xy(&f.swing, 2)),
            ),
        ];
        let mut files = Vec::new();
        for (file, title, y_label, lines) in &figures {
            files.extend(
                line_plot(&dir.join(file), title, "t [s]", y_label, lines, false)
                    .map_err(|e| e.to_string())?,
            );
        }
        Ok(files)
    }
}
