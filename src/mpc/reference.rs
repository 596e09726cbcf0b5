//! References x\*(t): the paper's figure-eight (eq. 39), hover at a point, and a CSV file of
//! waypoints. Each gives the full 13-state reference of section 4.2: only the vehicle
//! position (and yaw, from CSV) is non-zero, and the load's x_L\*, y_L\* equal x\*, y\*.
//!
//! Positions are NED [m] (z down, height = −z); yaw ψ [rad]; time [s].

use crate::model::{idx, State};
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use std::path::Path;
use thiserror::Error;

/// A time-dependent reference. `t` is the time since the start of the reference [s].
pub trait Reference: Send + Sync {
    /// Reference position r\*(t), NED [m].
    fn position(&self, t: f64) -> Vector3<f64>;
    /// Reference yaw ψ\*(t) [rad].
    fn yaw(&self, _t: f64) -> f64 {
        0.0
    }
    /// The natural length of the reference [s], if it has one (a CSV file does).
    fn duration(&self) -> Option<f64> {
        None
    }
    /// A short name for reports.
    fn name(&self) -> String;

    /// A self-contained description, `KIND JSON`, that [`from_spec`] turns back into this
    /// reference: `fly` records it in its tlog so that `slung replay` rebuilds the reference
    /// it flew. The default (just the name) is not rebuildable.
    fn spec(&self) -> String {
        self.name()
    }

    /// The full 13-state reference x\*(t) (section 4.2).
    fn state(&self, t: f64) -> State {
        let r = self.position(t);
        let mut x = State::zeros();
        x[idx::X] = r.x;
        x[idx::Y] = r.y;
        x[idx::Z] = r.z;
        x[idx::PSI] = self.yaw(t);
        x[idx::XL] = r.x;
        x[idx::YL] = r.y;
        x
    }

    /// Sample the preview x\*(t0 + j δ), j = 0…out.len()−1, into `out` (no allocation).
    fn sample_horizon(&self, t0: f64, step: f64, out: &mut [State]) {
        for (j, o) in out.iter_mut().enumerate() {
            *o = self.state(t0 + j as f64 * step);
        }
    }
}

/// The figure-eight of eq. (39): r\* = (a sin s, a sin s cos s, z₀), with the phase rate
/// ramped linearly from 0 to ω over `ramp_s` (ERRATA): s = ω t²/(2 T_r) for t < T_r, then
/// ω (t − T_r/2).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FigureEight {
    /// Amplitude a [m] (eq. 39: 2).
    pub amplitude: f64,
    /// Final phase rate ω [rad/s] (paper: 0.4).
    pub omega: f64,
    /// Ramp time T_r of the phase rate [s] (paper: 4).
    pub ramp_s: f64,
    /// Constant z₀, NED [m] (paper: −1.5, i.e. 1.5 m height).
    pub z: f64,
    /// Centre (x, y) offset, NED [m].
    pub centre: [f64; 2],
}

impl Default for FigureEight {
    fn default() -> Self {
        FigureEight {
            amplitude: 2.0,
            omega: 0.4,
            ramp_s: 4.0,
            z: -1.5,
            centre: [0.0, 0.0],
        }
    }
}

impl FigureEight {
    /// The phase s(t) [rad] (integral of the ramped rate).
    pub fn phase(&self, t: f64) -> f64 {
        let t = t.max(0.0);
        if t < self.ramp_s {
            self.omega * t * t / (2.0 * self.ramp_s)
        } else {
            self.omega * (t - self.ramp_s / 2.0)
        }
    }
}

impl Reference for FigureEight {
    fn position(&self, t: f64) -> Vector3<f64> {
        let s = self.phase(t);
        Vector3::new(
            self.centre[0] + self.amplitude * s.sin(),
            self.centre[1] + self.amplitude * s.sin() * s.cos(),
            self.z,
        )
    }
    fn name(&self) -> String {
        "figure8".into()
    }
    fn spec(&self) -> String {
        format!(
            "figure8 {}",
            serde_json::to_string(self).unwrap_or_default()
        )
    }
}

/// Hover at a fixed point (default (0, 0, −1.5) m NED, the figure-eight's first point).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Hover {
    /// Hover position, NED [m].
    pub position: [f64; 3],
    /// Hover yaw [rad].
    pub yaw: f64,
}

impl Default for Hover {
    fn default() -> Self {
        Hover {
            position: [0.0, 0.0, -1.5],
            yaw: 0.0,
        }
    }
}

impl Reference for Hover {
    fn position(&self, _t: f64) -> Vector3<f64> {
        Vector3::from(self.position)
    }
    fn yaw(&self, _t: f64) -> f64 {
        self.yaw
    }
    fn name(&self) -> String {
        "hover".into()
    }
    fn spec(&self) -> String {
        format!("hover {}", serde_json::to_string(self).unwrap_or_default())
    }
}

/// A problem with a CSV trajectory file.
#[derive(Debug, Error)]
pub enum CsvError {
    #[error("cannot read trajectory file {path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}:{line}: {reason}")]
    Parse {
        path: String,
        line: usize,
        reason: String,
    },
}

/// Waypoints `t,x,y,z[,yaw]` (s, m NED, rad), linearly interpolated; held constant before
/// the first and after the last row. An optional header row is skipped; `#` starts a
/// comment line. Times must be finite and strictly increasing.
#[derive(Debug, Clone, PartialEq)]
pub struct CsvTrajectory {
    name: String,
    t: Vec<f64>,
    p: Vec<[f64; 4]>,
}

impl CsvTrajectory {
    /// Read and validate a CSV file.
    pub fn from_file(path: &Path) -> Result<Self, CsvError> {
        let text = std::fs::read_to_string(path).map_err(|source| CsvError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Self::parse(&text, &path.display().to_string())
    }

    /// Parse CSV text; `name` is used in error messages and reports.
    pub fn parse(text: &str, name: &str) -> Result<Self, CsvError> {
        let err = |line: usize, reason: String| CsvError::Parse {
            path: name.to_string(),
            line,
            reason,
        };
        let mut t = Vec::new();
        let mut p: Vec<[f64; 4]> = Vec::new();
        for (i, raw) in text.lines().enumerate() {
            let line = raw.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            let cols: Vec<&str> = line.split(',').map(|c| c.trim()).collect();
            if t.is_empty() && p.is_empty() && cols[0].parse::<f64>().is_err() {
                // Header row.
                let want = ["t", "x", "y", "z"];
                if cols.len() < 4 || cols[..4] != want || (cols.len() == 5 && cols[4] != "yaw") {
                    return Err(err(
                        i + 1,
                        format!("header must be `t,x,y,z` or `t,x,y,z,yaw`, found `{line}`"),
                    ));
                }
                continue;
            }
            if cols.len() != 4 && cols.len() != 5 {
                return Err(err(
                    i + 1,
                    format!(
                        "expected 4 or 5 columns (t,x,y,z[,yaw]), found {}",
                        cols.len()
                    ),
                ));
            }
            let mut v = [0.0; 5];
            for (k, c) in cols.iter().enumerate() {
                let x: f64 = c
                    .parse()
                    .map_err(|_| err(i + 1, format!("column {} `{c}` is not a number", k + 1)))?;
                if !x.is_finite() {
                    return Err(err(i + 1, format!("column {} is not finite", k + 1)));
                }
                v[k] = x;
            }
            if let Some(&last) = t.last() {
                if v[0] <= last {
                    return Err(err(
                        i + 1,
                        format!("time {} is not after the previous row's {last}", v[0]),
                    ));
                }
            }
            t.push(v[0]);
            p.push([v[1], v[2], v[3], v[4]]);
        }
        if t.is_empty() {
            return Err(err(0, "no waypoint rows".into()));
        }
        Ok(CsvTrajectory {
            name: name.to_string(),
            t,
            p,
        })
    }

    fn interp(&self, t: f64) -> [f64; 4] {
        let n = self.t.len();
        if t <= self.t[0] || n == 1 {
            return self.p[0];
        }
        if t >= self.t[n - 1] {
            return self.p[n - 1];
        }
        let k = self.t.partition_point(|&ti| ti <= t) - 1;
        let a = (t - self.t[k]) / (self.t[k + 1] - self.t[k]);
        let mut out = [0.0; 4];
        for (i, o) in out.iter_mut().enumerate() {
            *o = self.p[k][i] + a * (self.p[k + 1][i] - self.p[k][i]);
        }
        out
    }
}

impl Reference for CsvTrajectory {
    fn position(&self, t: f64) -> Vector3<f64> {
        let v = self.interp(t);
        Vector3::new(v[0], v[1], v[2])
    }
    fn yaw(&self, t: f64) -> f64 {
        self.interp(t)[3]
    }
    fn duration(&self) -> Option<f64> {
        Some(self.t[self.t.len() - 1])
    }
    fn name(&self) -> String {
        self.name.clone()
    }
    fn spec(&self) -> String {
        let j = serde_json::json!({ "name": self.name, "t": self.t, "p": self.p });
        let s = format!("csv {j}");
        // STATUSTEXT chunking carries at most 255 × 50 bytes.
        if s.len() < MAX_SPEC_BYTES {
            s
        } else {
            format!("csv-file {}", self.name)
        }
    }
}

/// The longest spec `fly` can record (255 STATUSTEXT chunks of 50 bytes, less one).
pub const MAX_SPEC_BYTES: usize = 255 * 50 - 1;

/// Rebuild a reference from [`Reference::spec`] (untrusted text from a tlog: every value is
/// checked; the error says what is wrong). `csv-file PATH` loads the file, which must still
/// exist.
pub fn from_spec(spec: &str) -> Result<Box<dyn Reference>, String> {
    let (kind, body) = spec.split_once(' ').unwrap_or((spec, ""));
    let bad = |e: &dyn std::fmt::Display| format!("trajectory spec `{kind}`: {e}");
    let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
    match kind {
        "figure8" => {
            let f: FigureEight = serde_json::from_str(body).map_err(|e| bad(&e))?;
            if !finite(&[f.amplitude, f.omega, f.ramp_s, f.z, f.centre[0], f.centre[1]])
                || f.ramp_s <= 0.0
            {
                return Err(bad(&"non-finite value or ramp_s <= 0"));
            }
            Ok(Box::new(f))
        }
        "hover" => {
            let h: Hover = serde_json::from_str(body).map_err(|e| bad(&e))?;
            if !finite(&h.position) || !h.yaw.is_finite() {
                return Err(bad(&"non-finite value"));
            }
            Ok(Box::new(h))
        }
        "sysid" => {
            let s: super::sysid::Sysid = serde_json::from_str(body).map_err(|e| bad(&e))?;
            s.check().map_err(|e| bad(&e))?;
            Ok(Box::new(s))
        }
        "csv" => {
            #[derive(Deserialize)]
            struct Csv {
                name: String,
                t: Vec<f64>,
                p: Vec<[f64; 4]>,
            }
            let c: Csv = serde_json::from_str(body).map_err(|e| bad(&e))?;
            let ok = !c.t.is_empty()
                && c.t.len() == c.p.len()
                && finite(&c.t)
                && c.p.iter().all(|r| finite(r))
                && c.t.windows(2).all(|w| w[1] > w[0]);
            if !ok {
                return Err(bad(&"times must be finite and increasing, one row per time"));
            }
            Ok(Box::new(CsvTrajectory {
                name: c.name,
                t: c.t,
                p: c.p,
            }))
        }
        "csv-file" => CsvTrajectory::from_file(Path::new(body))
            .map(|c| Box::new(c) as Box<dyn Reference>)
            .map_err(|e| bad(&e)),
        other => Err(format!(
            "trajectory `{other}` was recorded by name only and cannot be rebuilt: pass --trajectory"
        )),
    }
}

/// Build a reference from its command-line name: `figure8`, `hover`, `sysid` (the
/// identification flight, centred on the hover position), or a path to a CSV.
pub fn from_name(
    name: &str,
    figure8: &FigureEight,
    hover: &Hover,
) -> Result<Box<dyn Reference>, CsvError> {
    match name {
        "figure8" | "figure-eight" => Ok(Box::new(*figure8)),
        "hover" => Ok(Box::new(*hover)),
        "sysid" => Ok(Box::new(super::sysid::Sysid {
            centre: hover.position,
            ..Default::default()
        })),
        path => Ok(Box::new(CsvTrajectory::from_file(Path::new(path))?)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn figure_eight_phase_is_the_integral_of_the_ramped_rate() {
        let f = FigureEight::default();
        // ds/dt = ω t / T_r during the ramp, ω after: check by central differences.
        for &t in &[0.5, 2.0, 3.9, 4.1, 10.0] {
            let h = 1e-6;
            let rate = (f.phase(t + h) - f.phase(t - h)) / (2.0 * h);
            let want = if t < 4.0 { 0.4 * t / 4.0 } else { 0.4 };
            assert!((rate - want).abs() < 1e-6, "t = {t}: {rate}");
        }
        assert!((f.phase(4.0) - 0.8).abs() < 1e-12);
        let r0 = f.position(0.0);
        assert_eq!(r0, Vector3::new(0.0, 0.0, -1.5));
        let x = f.state(7.0);
        assert_eq!(x[idx::XL], x[idx::X]);
        assert_eq!(x[idx::YL], x[idx::Y]);
    }

    #[test]
    fn csv_interpolates_and_names_bad_lines() {
        let c = CsvTrajectory::parse("t,x,y,z,yaw\n0,0,0,-1,0\n2,2,0,-2,1\n", "a.csv").unwrap();
        let p = c.position(1.0);
        assert!((p.x - 1.0).abs() < 1e-12 && (p.z + 1.5).abs() < 1e-12);
        assert!((c.yaw(1.0) - 0.5).abs() < 1e-12);
        assert_eq!(c.position(5.0), Vector3::new(2.0, 0.0, -2.0));
        let e = CsvTrajectory::parse("0,0,0,-1\n0,1,0,-1\n", "b.csv").unwrap_err();
        assert_eq!(
            e.to_string(),
            "b.csv:2: time 0 is not after the previous row's 0"
        );
        let e = CsvTrajectory::parse("0,0,zz,-1\n", "c.csv").unwrap_err();
        assert!(e.to_string().contains("c.csv:1: column 3 `zz`"), "{e}");
    }
}
