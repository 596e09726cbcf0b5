//! The simulated motion-capture system: from the true vehicle pose and load position it
//! produces time-stamped samples at a configured rate, with noise, transport latency and
//! jitter, dropouts (random and scheduled), outliers, duplicates and, optionally, spurious
//! samples near the border of the camera volume (paper section 5.2). Deterministic from a
//! seed; the generator is a small SplitMix64 with Box–Muller normals, so no extra crate.
//!
//! Each sample is stamped with the plant time at which it was true and delivered
//! `latency` (+ jitter) later. Units are SI; positions NED [m]; the vehicle quaternion
//! (w, x, y, z) rotates body FRD vectors into NED (eq. 1).

use crate::model::{self, Params, State};
use crate::validate::{self, ConfigError};
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// A scheduled dropout: no samples with stamps in [start, start + duration).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DropoutWindow {
    /// Start of the window, plant time [s].
    pub start: f64,
    /// Length of the window [s].
    pub duration: f64,
    /// Whether the vehicle's samples are lost [-].
    #[serde(default = "yes")]
    pub vehicle: bool,
    /// Whether the load's samples are lost [-].
    #[serde(default = "yes")]
    pub load: bool,
}

fn yes() -> bool {
    true
}

/// A camera volume: outside it nothing is seen, and within `border` of its faces samples
/// are spurious with probability `spurious_fraction`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraVolume {
    /// Lower corner, NED [m].
    pub min: [f64; 3],
    /// Upper corner, NED [m].
    pub max: [f64; 3],
    /// Width of the border band inside the faces [m].
    pub border: f64,
    /// Probability that a sample in the border band is spurious [-].
    pub spurious_fraction: f64,
    /// Smallest displacement of a spurious sample [m].
    pub spurious_min: f64,
    /// Largest displacement of a spurious sample [m].
    pub spurious_max: f64,
}

/// Settings of [`Mocap`]. TOML section `[mocap]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MocapConfig {
    /// Sample rate [Hz]; the paper's lab runs at 200.
    pub rate_hz: f64,
    /// Whether the load is tracked at all; false sends the vehicle only (for flying with `[estimator] load_source = "observer"`) [-].
    pub track_load: bool,
    /// The load's own sample rate, at most `rate_hz` (a payload's own telemetry: about 10); absent: `rate_hz` [Hz].
    pub load_rate_hz: Option<f64>,
    /// The load's own position noise per axis; absent: `position_sigma` [m].
    pub load_position_sigma: Option<f64>,
    /// The load's positions are rounded to multiples of this per axis (GLOBAL_POSITION_INT's 1e-7° of latitude is 1.1 cm); 0 = not rounded [m].
    pub load_quantum_m: f64,
    /// Position noise, standard deviation per axis, both bodies [m].
    pub position_sigma: f64,
    /// Attitude noise, standard deviation per axis of a small rotation [rad].
    pub attitude_sigma: f64,
    /// Transport latency: delivery time minus stamp [s].
    pub latency: f64,
    /// Extra delivery delay, uniform in [0, latency_jitter]; above 1/rate_hz it reorders [s].
    pub latency_jitter: f64,
    /// Whether samples carry the mocap's own timestamp (time_usec); else only arrival [-].
    pub stamped: bool,
    /// Probability that a body's sample is lost, per sample [-].
    pub dropout_probability: f64,
    /// Scheduled dropouts.
    pub dropout_windows: Vec<DropoutWindow>,
    /// Probability that a body's sample is an outlier, per sample [-].
    pub outlier_fraction: f64,
    /// Smallest outlier displacement [m].
    pub outlier_min: f64,
    /// Largest outlier displacement [m].
    pub outlier_max: f64,
    /// Probability that a frame is delivered a second time, shortly after the first [-].
    pub duplicate_fraction: f64,
    /// Optional camera volume with a spurious border band.
    pub volume: Option<CameraVolume>,
    /// Seed of the deterministic generator [-].
    pub seed: u64,
}

impl Default for MocapConfig {
    fn default() -> Self {
        MocapConfig {
            rate_hz: 200.0,
            track_load: true,
            load_rate_hz: None,
            load_position_sigma: None,
            load_quantum_m: 0.0,
            position_sigma: 1e-3,
            attitude_sigma: 2e-3,
            latency: 0.0,
            latency_jitter: 0.0,
            stamped: true,
            dropout_probability: 0.0,
            dropout_windows: Vec::new(),
            outlier_fraction: 0.0,
            outlier_min: 0.3,
            outlier_max: 1.0,
            duplicate_fraction: 0.0,
            volume: None,
            seed: 1,
        }
    }
}

impl MocapConfig {
    /// Check every field; `prefix` is the TOML section name used in messages.
    pub fn validate(&self, prefix: &str) -> Result<(), ConfigError> {
        let f = |n: &str| format!("{prefix}.{n}");
        validate::within(&f("rate_hz"), self.rate_hz, 1.0, 10_000.0)?;
        if let Some(r) = self.load_rate_hz {
            validate::within(&f("load_rate_hz"), r, 0.1, self.rate_hz)?;
        }
        if let Some(sg) = self.load_position_sigma {
            validate::within(&f("load_position_sigma"), sg, 0.0, 10.0)?;
        }
        validate::within(&f("load_quantum_m"), self.load_quantum_m, 0.0, 1.0)?;
        validate::non_negative(&f("position_sigma"), self.position_sigma)?;
        validate::non_negative(&f("attitude_sigma"), self.attitude_sigma)?;
        validate::within(&f("latency"), self.latency, 0.0, 1.0)?;
        validate::within(&f("latency_jitter"), self.latency_jitter, 0.0, 1.0)?;
        validate::within(
            &f("dropout_probability"),
            self.dropout_probability,
            0.0,
            1.0,
        )?;
        for (i, w) in self.dropout_windows.iter().enumerate() {
            validate::finite(&f(&format!("dropout_windows[{i}].start")), w.start)?;
            validate::non_negative(&f(&format!("dropout_windows[{i}].duration")), w.duration)?;
        }
        validate::within(&f("outlier_fraction"), self.outlier_fraction, 0.0, 1.0)?;
        validate::non_negative(&f("outlier_min"), self.outlier_min)?;
        validate::finite(&f("outlier_max"), self.outlier_max)?;
        if self.outlier_max < self.outlier_min {
            return Err(ConfigError::new(
                f("outlier_max"),
                self.outlier_max,
                format!("must be >= outlier_min = {}", self.outlier_min),
            ));
        }
        validate::within(&f("duplicate_fraction"), self.duplicate_fraction, 0.0, 1.0)?;
        if let Some(v) = &self.volume {
            for a in 0..3 {
                validate::finite(&f(&format!("volume.min[{a}]")), v.min[a])?;
                validate::finite(&f(&format!("volume.max[{a}]")), v.max[a])?;
                if v.max[a] <= v.min[a] {
                    return Err(ConfigError::new(
                        f(&format!("volume.max[{a}]")),
                        v.max[a],
                        format!("must be > volume.min[{a}] = {}", v.min[a]),
                    ));
                }
            }
            validate::non_negative(&f("volume.border"), v.border)?;
            validate::within(
                &f("volume.spurious_fraction"),
                v.spurious_fraction,
                0.0,
                1.0,
            )?;
            validate::non_negative(&f("volume.spurious_min"), v.spurious_min)?;
            validate::finite(&f("volume.spurious_max"), v.spurious_max)?;
            if v.spurious_max < v.spurious_min {
                return Err(ConfigError::new(
                    f("volume.spurious_max"),
                    v.spurious_max,
                    format!("must be >= volume.spurious_min = {}", v.spurious_min),
                ));
            }
        }
        Ok(())
    }
}

/// A small deterministic generator: SplitMix64, with Box–Muller normals.
#[derive(Debug, Clone)]
pub struct Prng {
    state: u64,
    spare: Option<f64>,
}

impl Prng {
    pub fn new(seed: u64) -> Self {
        Prng {
            state: seed,
            spare: None,
        }
    }

    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Uniform in [lo, hi).
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.uniform()
    }

    /// Standard normal.
    pub fn normal(&mut self) -> f64 {
        if let Some(s) = self.spare.take() {
            return s;
        }
        let u1 = self.uniform().max(f64::MIN_POSITIVE);
        let u2 = self.uniform();
        let r = (-2.0 * u1.ln()).sqrt();
        let (s, c) = (std::f64::consts::TAU * u2).sin_cos();
        self.spare = Some(r * s);
        r * c
    }

    /// A uniformly distributed unit vector.
    pub fn unit_vector(&mut self) -> Vector3<f64> {
        let z = self.range(-1.0, 1.0);
        let a = self.range(0.0, std::f64::consts::TAU);
        let s = (1.0 - z * z).sqrt();
        Vector3::new(s * a.cos(), s * a.sin(), z)
    }
}

/// A simulated vehicle pose sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MocapPose {
    /// Position, NED [m].
    pub position: Vector3<f64>,
    /// Attitude quaternion (w, x, y, z), body FRD → NED.
    pub quaternion: [f64; 4],
}

/// One delivered mocap frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MocapFrame {
    /// The mocap's own timestamp [s] (plant time at which the frame was true), or `None`
    /// when `stamped` is off.
    pub t_stamp: Option<f64>,
    /// Plant time at which the frame was true [s] (ground truth, for tests and logs).
    pub t_true: f64,
    /// Delivery time [s]: t_true + latency + jitter (+ duplicate offset).
    pub t_delivery: f64,
    /// Vehicle pose, or `None` when lost.
    pub vehicle: Option<MocapPose>,
    /// Load position NED [m], or `None` when lost.
    pub load: Option<Vector3<f64>>,
    /// Whether the vehicle sample is an injected outlier or spurious (ground truth).
    pub vehicle_outlier: bool,
    /// Whether the load sample is an injected outlier or spurious (ground truth).
    pub load_outlier: bool,
    /// Whether this delivery is a duplicate of an earlier one.
    pub duplicate: bool,
}

impl MocapFrame {
    /// The stamp in microseconds, as MAVLink's `time_usec` carries it.
    pub fn time_usec(&self) -> Option<u64> {
        self.t_stamp.map(|t| (t.max(0.0) * 1e6).round() as u64)
    }
}

/// The simulated mocap system. Call [`Mocap::observe`] (or [`Mocap::observe_state`]) at
/// every plant step and [`Mocap::poll`] to take the frames delivered by a given time.
#[derive(Debug, Clone)]
pub struct Mocap {
    cfg: MocapConfig,
    next_tick: u64,
    next_load_tick: u64,
    noise: Prng,
    faults: Prng,
    pending: Vec<MocapFrame>,
}

pub use crate::model::attitude::quaternion_from_euler;

/// q ⊗ δq for a small rotation vector `e` [rad] in body axes.
fn perturb(q: &[f64; 4], e: &Vector3<f64>) -> [f64; 4] {
    let a = e.norm();
    let (s, c) = if a > 1e-12 {
        let (s, c) = (0.5 * a).sin_cos();
        (s / a, c)
    } else {
        (0.5, 1.0)
    };
    let d = [c, s * e.x, s * e.y, s * e.z];
    let [w1, x1, y1, z1] = *q;
    let [w2, x2, y2, z2] = d;
    let r = [
        w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
        w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
        w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
    ];
    let n = r.iter().map(|v| v * v).sum::<f64>().sqrt();
    r.map(|v| v / n)
}

impl Mocap {
    /// A new mocap; checks `cfg` (as section `mocap`).
    pub fn new(cfg: MocapConfig) -> Result<Self, ConfigError> {
        cfg.validate("mocap")?;
        let seed = cfg.seed;
        Ok(Mocap {
            cfg,
            next_tick: 0,
            next_load_tick: 0,
            noise: Prng::new(seed ^ 0x6E6F_6973_6521),
            faults: Prng::new(seed ^ 0x6661_756C_7473),
            pending: Vec::new(),
        })
    }

    pub fn config(&self) -> &MocapConfig {
        &self.cfg
    }

    /// Observe the plant state `x` at plant time `t` [s] (load via `model::load_position`).
    pub fn observe_state(&mut self, t: f64, x: &State, params: &Params) {
        let r = Vector3::new(x[0], x[1], x[2]);
        let e = Vector3::new(x[6], x[7], x[8]);
        let r_l = model::load_position(params, x);
        self.observe(t, &r, &e, &r_l);
    }

    /// Observe the vehicle position `r` (NED, m), Euler angles `euler` (φ, θ, ψ, rad) and
    /// the load position `r_l` (NED, m) at plant time `t` [s]. A sample is taken when a
    /// tick of the mocap clock (k / rate_hz) has passed since the previous call; it is
    /// stamped `t`, the time at which it is true.
    pub fn observe(&mut self, t: f64, r: &Vector3<f64>, euler: &Vector3<f64>, r_l: &Vector3<f64>) {
        let period = 1.0 / self.cfg.rate_hz;
        let mut due = false;
        while (self.next_tick as f64) * period <= t + 1e-9 {
            self.next_tick += 1;
            due = true;
        }
        if !due {
            return;
        }
        let load_period = 1.0 / self.cfg.load_rate_hz.unwrap_or(self.cfg.rate_hz);
        let mut load_due = false;
        while (self.next_load_tick as f64) * load_period <= t + 1e-9 {
            self.next_load_tick += 1;
            load_due = true;
        }
        let cfg = &self.cfg;
        // Noise first, always drawn, so that fault settings do not change the noise.
        let sig = cfg.position_sigma;
        let nv = Vector3::new(
            self.noise.normal(),
            self.noise.normal(),
            self.noise.normal(),
        ) * sig;
        let nl = Vector3::new(
            self.noise.normal(),
            self.noise.normal(),
            self.noise.normal(),
        ) * cfg.load_position_sigma.unwrap_or(sig);
        let na = Vector3::new(
            self.noise.normal(),
            self.noise.normal(),
            self.noise.normal(),
        ) * cfg.attitude_sigma;
        let mut vehicle = Some(MocapPose {
            position: r + nv,
            quaternion: perturb(&quaternion_from_euler(euler.x, euler.y, euler.z), &na),
        });
        let q = cfg.load_quantum_m;
        let quantise = |p: Vector3<f64>| {
            if q > 0.0 {
                p.map(|c| (c / q).round() * q)
            } else {
                p
            }
        };
        let mut load = (cfg.track_load && load_due).then_some(quantise(r_l + nl));
        let mut vo = false;
        let mut lo = false;
        // Random dropouts and outliers, per body.
        let f = &mut self.faults;
        if f.uniform() < cfg.dropout_probability {
            vehicle = None;
        }
        if f.uniform() < cfg.dropout_probability {
            load = None;
        }
        for w in &cfg.dropout_windows {
            if t >= w.start && t < w.start + w.duration {
                if w.vehicle {
                    vehicle = None;
                }
                if w.load {
                    load = None;
                }
            }
        }
        let (omin, omax) = (cfg.outlier_min, cfg.outlier_max);
        if f.uniform() < cfg.outlier_fraction {
            if let Some(v) = vehicle.as_mut() {
                v.position += f.unit_vector() * f.range(omin, omax);
                vo = true;
            }
        }
        if f.uniform() < cfg.outlier_fraction {
            if let Some(p) = load.as_mut() {
                *p += f.unit_vector() * f.range(omin, omax);
                lo = true;
            }
        }
        if let Some(vol) = &cfg.volume {
            let classify = |p: &Vector3<f64>| -> (bool, bool) {
                let mut inside = true;
                let mut border = false;
                for a in 0..3 {
                    if p[a] < vol.min[a] || p[a] > vol.max[a] {
                        inside = false;
                    }
                    if p[a] < vol.min[a] + vol.border || p[a] > vol.max[a] - vol.border {
                        border = true;
                    }
                }
                (inside, border)
            };
            let (vin, vb) = classify(r);
            if !vin {
                vehicle = None;
            } else if vb && f.uniform() < vol.spurious_fraction {
                if let Some(v) = vehicle.as_mut() {
                    v.position += f.unit_vector() * f.range(vol.spurious_min, vol.spurious_max);
                    vo = true;
                }
            }
            let (lin, lb) = classify(r_l);
            if !lin {
                load = None;
            } else if lb && f.uniform() < vol.spurious_fraction {
                if let Some(p) = load.as_mut() {
                    *p += f.unit_vector() * f.range(vol.spurious_min, vol.spurious_max);
                    lo = true;
                }
            }
        }
        if vehicle.is_none() && load.is_none() {
            return;
        }
        let jitter = if cfg.latency_jitter > 0.0 {
            f.range(0.0, cfg.latency_jitter)
        } else {
            0.0
        };
        let frame = MocapFrame {
            t_stamp: cfg.stamped.then_some(t),
            t_true: t,
            t_delivery: t + cfg.latency + jitter,
            vehicle,
            load,
            vehicle_outlier: vo && vehicle.is_some(),
            load_outlier: lo && load.is_some(),
            duplicate: false,
        };
        let dup = f.uniform() < cfg.duplicate_fraction;
        let dup_offset = f.range(0.0, 2.0 * period);
        self.pending.push(frame);
        if dup {
            self.pending.push(MocapFrame {
                t_delivery: frame.t_delivery + dup_offset,
                duplicate: true,
                ..frame
            });
        }
    }

    /// The next frame delivered by `t_now` [s], earliest delivery first.
    pub fn poll(&mut self, t_now: f64) -> Option<MocapFrame> {
        let (i, _) = self
            .pending
            .iter()
            .enumerate()
            .filter(|(_, fr)| fr.t_delivery <= t_now)
            .min_by(|a, b| a.1.t_delivery.total_cmp(&b.1.t_delivery))?;
        Some(self.pending.remove(i))
    }
}
