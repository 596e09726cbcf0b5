//! `slung sim`: the closed loop in process, with no network (paper section 4). The
//! nonlinear plant of eq. (22) is integrated by RK4 at ≥ 400 Hz; the controller runs at
//! the update rate of Table 2 on the ideal state (or on the estimate, with simulated
//! mocap); the run starts at rest in hover at the reference's first point.

/// The tracking figures, kept below `sim`, `fly` and `replay` (re-exported here).
pub use crate::metrics;
pub mod output;
pub mod tlog;

use crate::config::Config;
use crate::estimator::{Estimator, LoadSample, VehicleSample};
use crate::model::{self, idx, Input, State};
use crate::mpc::{Controller, OffsetFree, Reference};
use crate::sitl::mocap::Mocap;
use crate::validate::ConfigError;
use metrics::{Metrics, RunInfo, Tick};
use nalgebra::Vector3;
use std::io::Write;
use std::time::Instant;
use tlog::SimTlog;

/// What the controller is fed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum Sensors {
    /// The true plant state, without noise or delay (the paper's section 4).
    Ideal,
    /// The truth through the simulated mocap (`[mocap]`: noise, latency, rate, dropouts,
    /// outliers) and the estimator (`[estimator]`).
    Mocap,
}

/// Estimation figures of a run with `--sensors mocap`.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct SensorReport {
    /// RMS of the estimated minus true vehicle NED velocity at the ticks [m/s].
    pub vel_rms_vehicle: f64,
    /// RMS of the estimated minus true load NED velocity [m/s].
    pub vel_rms_load: f64,
    /// RMS of the estimated minus true vehicle position [m].
    pub pos_rms_vehicle: f64,
    /// RMS of the estimated minus true load position r_L (with z_L of eq. 14) [m].
    pub pos_rms_load: f64,
    /// RMS of the angle between the estimated and the true cable direction r_L − r [deg].
    pub swing_rms_deg: f64,
    /// With the model-based observer: the load's NEES over (x_L, y_L, u_L, v_L) at the
    /// ticks where the estimate is not extrapolated (t_meas = t).
    pub nees: Option<Nees>,
    /// The model-based observer's counters, when it ran.
    pub observer: Option<crate::estimator::ObserverStats>,
    /// Samples rejected by the gates (both bodies).
    pub rejected: u64,
    /// Ticks on which no estimate was available yet (hover thrust applied).
    pub ticks_without_estimate: u64,
    /// Ticks on which the estimate was stale.
    pub ticks_stale: u64,
}

/// The normalised estimation error squared of the load's horizontal state (4 dof): for
/// a consistent filter its mean is 4 and 95 % of the ticks lie within the χ²(4) interval.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct Nees {
    /// Mean NEES [-] (4 for a consistent filter).
    pub mean: f64,
    /// Fraction of the ticks whose NEES lies within the 95 % χ²(4) interval [0.484, 11.14] [-].
    pub in_bounds_95: f64,
    /// Ticks evaluated.
    pub ticks: u64,
}

/// The 2.5 % and 97.5 % quantiles of χ² with 4 degrees of freedom.
pub const CHI2_4_95: (f64, f64) = (0.4844, 11.143);

/// A finished run: its per-tick record and the figures.
pub struct RunResult {
    pub ticks: Vec<Tick>,
    pub metrics: Metrics,
    /// With `Sensors::Mocap`: how well the estimator did.
    pub sensors: Option<SensorReport>,
    /// With `[sim.offset_free] enabled`: the disturbance estimate at the end.
    pub disturbance: Option<crate::mpc::offset_free::Disturbance>,
    /// The load's NEES at each tick where it was evaluated (see [`SensorReport::nees`]):
    /// (tick time [s], NEES [-]); empty where none was. Several runs that differ only in
    /// their noise seeds make the Monte-Carlo test of [`crate::metrics::monte_carlo_nees`].
    pub nees_series: Vec<(f64, f64)>,
}

/// Run the closed loop for `duration_s` [s] of simulated time on the ideal state.
pub fn run(
    cfg: &Config,
    controller: &mut dyn Controller,
    reference: &dyn Reference,
    duration_s: f64,
) -> RunResult {
    run_with(cfg, controller, reference, duration_s, Sensors::Ideal)
        .expect("the ideal-sensor run has no sensor settings to reject")
}

/// Sensor-side state of a `--sensors mocap` run.
struct MocapLoop {
    mocap: Mocap,
    est: Estimator,
    report: SensorReport,
    /// Sums of squares: vehicle velocity, load velocity, vehicle position, load position,
    /// cable-direction angle.
    sq: [f64; 5],
    n: u64,
    /// (t [s], NEES [-]) per evaluated tick (at most one per tick: allocated up front).
    nees_series: Vec<(f64, f64)>,
    /// The frames delivered this tick, when a tlog is written (cleared each tick).
    delivered: Vec<crate::sitl::mocap::MocapFrame>,
    /// The accelerometer (`[sim] imu_rate_hz` > 0): its samples of the last tick's plant
    /// steps (time [s], specific force FRD [m/s²]), delivered at the next tick.
    imu: Vec<(f64, Vector3<f64>)>,
    /// When the accelerometer samples next [s], and its noise.
    imu_next: f64,
    imu_noise: crate::sitl::mocap::Prng,
}

impl MocapLoop {
    /// Deliver the frames that arrived by `t` and return the state to feed back.
    /// `p`: what the estimator believes; `plant`: the world (for the truth's load).
    /// With `record`, the frames delivered are also kept in `self.delivered` for the tlog
    /// (written after the tick's compute time is taken).
    fn feedback(
        &mut self,
        p: &model::Params,
        plant: &model::Params,
        t: f64,
        truth: &State,
        record: bool,
    ) -> Option<State> {
        self.delivered.clear();
        while let Some(fr) = self.mocap.poll(t) {
            if record {
                self.delivered.push(fr);
            }
            if let Some(v) = fr.vehicle {
                self.est.push_vehicle(&VehicleSample {
                    t_stamp: fr.t_stamp,
                    t_arrival: fr.t_delivery,
                    position: v.position,
                    quaternion: v.quaternion,
                    velocity: None,
                });
            }
            if let Some(l) = fr.load {
                self.est.push_load(&LoadSample {
                    t_stamp: fr.t_stamp,
                    t_arrival: fr.t_delivery,
                    position: l,
                });
            }
        }
        for (ti, f) in self.imu.drain(..) {
            self.est.push_imu(&crate::estimator::ImuSample {
                t_stamp: Some(ti),
                t_arrival: t,
                specific_force: f,
            });
        }
        let e = self.est.estimate(t, self.est.apply_time(t))?;
        if e.health == crate::estimator::Health::Stale {
            self.report.ticks_stale += 1;
        }
        // Accuracy against the truth at the same time (no command latency in sim).
        let dv = model::dynamics::vehicle_velocity_ned(&e.x)
            - model::dynamics::vehicle_velocity_ned(truth);
        let dl = model::load_velocity(p, &e.x) - model::load_velocity(plant, truth);
        let dp = (e.x - truth).fixed_rows::<3>(0).norm();
        let rl = model::load_position(p, &e.x);
        let rl_true = model::load_position(plant, truth);
        let c = rl - e.x.fixed_rows::<3>(0);
        let c_true = rl_true - truth.fixed_rows::<3>(0);
        let ang = c.angle(&c_true);
        self.sq[0] += dv.norm_squared();
        self.sq[1] += dl.norm_squared();
        self.sq[2] += dp * dp;
        self.sq[3] += (rl - rl_true).norm_squared();
        self.sq[4] += ang * ang;
        self.n += 1;
        if let (Some(pl), true) = (e.load_covariance, (e.t_meas - t).abs() < 1e-9) {
            let ix = [idx::XL, idx::YL, idx::UL, idx::VL];
            let err = nalgebra::Vector4::from_fn(|i, _| e.x_meas[ix[i]] - truth[ix[i]]);
            if let Some(inv) = pl.try_inverse() {
                let nees = (err.transpose() * inv * err)[0];
                self.nees_series.push((t, nees));
            }
        }
        Some(e.x)
    }

    /// The accelerometer at plant time `t` [s]: the plant's specific force under the
    /// input it flies, with white noise, once per `1 / imu_rate_hz`.
    fn sample_imu(
        &mut self,
        c: &crate::config::SimConfig,
        plant: &model::Params,
        t: f64,
        x: &State,
        u: &Input,
        env: &model::Env<f64>,
    ) {
        if t + 1e-9 < self.imu_next || self.imu.len() == self.imu.capacity() {
            return;
        }
        self.imu_next = t + 1.0 / c.imu_rate_hz;
        let mut f = model::dynamics::specific_force(plant, x, u, env);
        for (v, b) in f.iter_mut().zip(c.imu_bias) {
            *v += b + c.imu_sigma * self.imu_noise.normal();
        }
        self.imu.push((t, f));
    }

    fn finish(mut self) -> (SensorReport, Vec<(f64, f64)>) {
        let n = self.n.max(1) as f64;
        self.report.vel_rms_vehicle = (self.sq[0] / n).sqrt();
        self.report.vel_rms_load = (self.sq[1] / n).sqrt();
        self.report.pos_rms_vehicle = (self.sq[2] / n).sqrt();
        self.report.pos_rms_load = (self.sq[3] / n).sqrt();
        self.report.swing_rms_deg = (self.sq[4] / n).sqrt().to_degrees();
        // The summary of the series (summed in the same order as ever).
        if !self.nees_series.is_empty() {
            let n = self.nees_series.len();
            let inside = self
                .nees_series
                .iter()
                .filter(|s| (CHI2_4_95.0..=CHI2_4_95.1).contains(&s.1))
                .count();
            self.report.nees = Some(Nees {
                mean: self.nees_series.iter().map(|s| s.1).sum::<f64>() / n as f64,
                in_bounds_95: inside as f64 / n as f64,
                ticks: n as u64,
            });
        }
        let s = self.est.stats();
        if self.est.config().uses_observer() {
            self.report.observer = Some(s.observer);
        }
        self.report.rejected = s.vehicle.rejected_gate
            + s.vehicle.rejected_cable
            + s.load.rejected_gate
            + s.load.rejected_cable;
        (self.report, self.nees_series)
    }
}

/// The plant's random accelerations (`[sim] *_noise_psd`): white noise held over each
/// plant step, as velocity kicks of σ = √(PSD·dt).
struct ProcessNoise(crate::sitl::mocap::Prng);

impl ProcessNoise {
    fn kick(&mut self, c: &crate::config::SimConfig, x: &mut State, dt: f64) {
        for (ix, psd) in [
            ([idx::U, idx::V, idx::W].as_slice(), c.accel_noise_psd),
            (&[idx::PHI, idx::THETA, idx::PSI], c.rate_noise_psd),
            (&[idx::UL, idx::VL], c.load_accel_noise_psd),
        ] {
            if psd > 0.0 {
                let s = (psd * dt).sqrt();
                for &i in ix {
                    x[i] += s * self.0.normal();
                }
            }
        }
    }
}

/// Run the closed loop with the chosen sensors. Errors only for bad sensor settings.
pub fn run_with(
    cfg: &Config,
    controller: &mut dyn Controller,
    reference: &dyn Reference,
    duration_s: f64,
    sensors: Sensors,
) -> Result<RunResult, ConfigError> {
    run_recorded::<std::io::Sink>(cfg, controller, reference, duration_s, sensors, None)
}

/// As [`run_with`], writing the flight to `tlog` as it goes (see [`tlog`]): the poses the
/// controller was fed (each delivered mocap frame, or the true state at each tick with
/// `Sensors::Ideal`), then each tick's plant attitude and body rates and its setpoint.
pub fn run_recorded<W: Write>(
    cfg: &Config,
    controller: &mut dyn Controller,
    reference: &dyn Reference,
    duration_s: f64,
    sensors: Sensors,
    mut tlog: Option<&mut SimTlog<W>>,
) -> Result<RunResult, ConfigError> {
    let wall = Instant::now();
    let p = &cfg.model;
    // The world (`[sim.plant]`, else `[model]`); the controller and the estimator believe `p`.
    let plant = cfg.sim.plant.as_ref().unwrap_or(p);
    let tick = cfg.controller.tick_s();
    let substeps = (cfg.sim.plant_rate_hz * tick - 1e-9).ceil().max(1.0) as usize;
    let dt = tick / substeps as f64;
    let n_ticks = (duration_s / tick).round() as usize;
    // At rest in hover at the reference's first point, load hanging still.
    let mut x: State = model::hover_state(reference.position(0.0));
    x[idx::PSI] = reference.yaw(0.0);
    let mut ticks = Vec::with_capacity(n_ticks);
    let mut sens = match sensors {
        Sensors::Ideal => None,
        Sensors::Mocap => {
            let mut m = MocapLoop {
                mocap: Mocap::new(cfg.mocap.clone())?,
                est: Estimator::new(cfg.estimator.clone(), *p)?,
                report: SensorReport::default(),
                sq: [0.0; 5],
                n: 0,
                nees_series: Vec::with_capacity(n_ticks),
                delivered: Vec::new(),
                imu: Vec::with_capacity(substeps + 1),
                imu_next: 0.0,
                imu_noise: crate::sitl::mocap::Prng::new(cfg.sim.noise_seed ^ 0x1301),
            };
            m.mocap.observe_state(0.0, &x, plant);
            Some(m)
        }
    };
    let u0 = model::hover_input(p);
    let mut noise = ProcessNoise(crate::sitl::mocap::Prng::new(cfg.sim.noise_seed));
    let mut zi = crate::mpc::ZIntegrator::new();
    let mut offset_free = OffsetFree::new(cfg.sim.offset_free, *p, cfg.limits);
    let env = model::Env {
        wind: cfg.sim.wind_ned,
        ..model::Env::none()
    };
    let mut queued: std::collections::VecDeque<(f64, Input)> =
        std::collections::VecDeque::with_capacity(
            (cfg.sim.command_latency_s / tick).ceil() as usize + 2,
        );
    // The thrust the plant delivers for a commanded f_T [N] (`[sim] thrust_factor` and
    // `[sim.thrust]`; a non-finite command delivers nothing).
    let delivered = |f_t: f64| -> f64 {
        let f = match &cfg.sim.thrust {
            Some(world) => world.thrust_n(cfg.fly.thrust.normalise(f_t).unwrap_or(0.0)),
            None => f_t,
        };
        f * cfg.sim.thrust_factor
    };
    let mut u_acting = {
        let mut u = u0;
        u[idx::FT] = delivered(u[idx::FT]);
        u
    };
    // The plant's FRD body rates [rad/s]: the commanded ones through the first-order rate
    // loop of `[sim] rate_time_constant_s` (at rest in hover at the start).
    let tau = cfg.sim.rate_time_constant_s;
    let mut rates = Vector3::zeros();
    for k in 0..n_ticks {
        let t = k as f64 * tick;
        let started = Instant::now();
        let feedback = match sens.as_mut() {
            None => Some(x),
            Some(m) => m.feedback(p, plant, t, &x, tlog.is_some()),
        };
        // With sensors, the estimate is predicted to when this command takes effect
        // (t + command_delay): the controller plans from there.
        let t_plan = if sens.is_some() {
            t + cfg.estimator.command_delay
        } else {
            t
        };
        let cmd = match feedback {
            Some(xf) if cfg.sim.offset_free.enabled => {
                offset_free.compute(controller, t_plan, &xf, reference, true)
            }
            Some(xf) => controller.compute(t_plan, &xf, reference),
            None => {
                // No estimate yet: hold the hover thrust with zero rates.
                if let Some(m) = sens.as_mut() {
                    m.report.ticks_without_estimate += 1;
                }
                crate::mpc::Command {
                    u: u0,
                    status: crate::mpc::SolveStatus::NotApplicable,
                    iterations: 0,
                    fallback: crate::mpc::Fallback::None,
                }
            }
        };
        // The z integrator of section 5.1, in parallel to the controller (off by default).
        let z_fb = feedback.map(|xf| xf[idx::Z]).unwrap_or(f64::NAN);
        let u: Input = zi.apply(
            &cfg.sim.z_integrator,
            tick,
            z_fb - reference.position(t_plan).z,
            &cmd.u,
            &cfg.limits,
            feedback.is_some(),
        );
        let solve_ms = started.elapsed().as_secs_f64() * 1e3;
        // The tlog, outside the compute time: the poses fed (each frame delivered, or the
        // truth with ideal sensors), the plant's attitude and rates at t, the setpoint.
        if let Some(r) = tlog.as_deref_mut() {
            match sens.as_ref() {
                None => {
                    let q = crate::link::messages::quat_from_euler(
                        x[idx::PHI],
                        x[idx::THETA],
                        x[idx::PSI],
                    );
                    let vehicle = Some((x.fixed_rows::<3>(0).into_owned(), q));
                    r.mocap(t, t, vehicle, Some(model::load_position(plant, &x)));
                }
                Some(m) => {
                    for fr in &m.delivered {
                        let vehicle = fr.vehicle.map(|v| (v.position, v.quaternion));
                        let stamp = fr.t_stamp.unwrap_or(fr.t_delivery);
                        r.mocap(fr.t_delivery, stamp, vehicle, fr.load);
                    }
                }
            }
            r.attitude(t, [x[idx::PHI], x[idx::THETA], x[idx::PSI]], rates.into());
            r.setpoint(t, &u);
        }
        if let Some(m) = sens.as_mut() {
            m.est.note_command(t, &u);
        }
        offset_free.note_command(&u);
        // The plant's thrust miscalibration.
        let mut u_new = u;
        u_new[idx::FT] = delivered(u[idx::FT]);
        // Its command latency: what it flies at t' was computed `command_latency_s` before
        // t' (the hover input before the first), switched at the plant's own steps. At
        // most latency / tick + 2 commands wait.
        queued.push_back((t + cfg.sim.command_latency_s, u_new));
        let mut acting_at = |ts: f64| {
            while queued.len() > 1 && queued[1].0 <= ts + 1e-9 {
                queued.pop_front();
            }
            if let Some(&(ta, u)) = queued.front() {
                if ta <= ts + 1e-9 {
                    u_acting = u;
                }
            }
            u_acting
        };
        let u_plant = acting_at(t);
        ticks.push(Tick {
            t,
            x,
            x_ref: reference.state(t),
            z_load: model::load_position(plant, &x).z,
            swing: model::swing_angle(plant, &x),
            tension: model::tension(plant, &x, &u_plant),
            u,
            solve_ms,
            iterations: cmd.iterations,
            status: cmd.status.as_str(),
            fallback: cmd.fallback != crate::mpc::Fallback::None,
        });
        for s in 0..substeps {
            let mut u_plant = acting_at(t + s as f64 * dt);
            let w_cmd = Vector3::new(u_plant[idx::P], u_plant[idx::Q], u_plant[idx::R]);
            if tau > 0.0 {
                // Exact for the held command: the rates at the step's end, and their mean
                // over the step, which the RK4 step flies.
                let decay = (-dt / tau).exp();
                let mean = w_cmd + (rates - w_cmd) * (tau / dt * (1.0 - decay));
                rates = w_cmd + (rates - w_cmd) * decay;
                for (i, v) in [idx::P, idx::Q, idx::R].into_iter().zip(mean.iter()) {
                    u_plant[i] = *v;
                }
            } else {
                rates = w_cmd;
            }
            if let (Some(m), true) = (sens.as_mut(), cfg.sim.imu_rate_hz > 0.0) {
                m.sample_imu(&cfg.sim, plant, t + s as f64 * dt, &x, &u_plant, &env);
            }
            x = model::rk4_env(plant, &x, &u_plant, &env, dt);
            noise.kick(&cfg.sim, &mut x, dt);
            if let Some(m) = sens.as_mut() {
                m.mocap.observe_state(t + (s + 1) as f64 * dt, &x, plant);
            }
        }
    }
    let wall_s = wall.elapsed().as_secs_f64();
    let metrics = metrics::compute(
        &ticks,
        &cfg.limits,
        &RunInfo {
            controller: controller.name(),
            solver: controller.solver_name(),
            trajectory: &reference.name(),
            tick_s: tick,
            wall_s,
        },
    );
    let (sensors, nees_series) = match sens.map(MocapLoop::finish) {
        Some((r, s)) => (Some(r), s),
        None => (None, Vec::new()),
    };
    Ok(RunResult {
        ticks,
        metrics,
        sensors,
        disturbance: cfg.sim.offset_free.enabled.then(|| offset_free.estimate()),
        nees_series,
    })
}
