//! The identification flight, `--trajectory sysid`: a reference that excites what `slung
//! identify` estimates. Doublets (a step one way, then the other, then back) in x, y and z
//! swing the load and move the thrust over a range; a chirp along x, its amplitude capped
//! by an acceleration bound, sweeps the swing frequency and drives the load past 1.5 m/s
//! (its drag); a yaw step follows. It starts and ends at rest on its centre.
//!
//! Safe indoors at the default size: it stays within ±1 m in x, ±0.8 m in y and 0.5 m in z
//! of the centre (up 0.5 m, down 0.25 m), (0, 0, −1.5) m NED by default (1.5 m height), with a reference
//! acceleration of at most `chirp_accel` (3.5 m/s², a 20° tilt) in the chirp. The steps are
//! steps: the controller, within Table 1, decides how fast it gets there.
//!
//! Units SI; positions NED [m], yaw [rad].

use super::reference::Reference;
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// The sysid reference; every field has the default shown in its doc line.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Sysid {
    /// Centre, NED [m]: where it starts and ends (default the hover position).
    pub centre: [f64; 3],
    /// Horizontal doublet step, in x and in y [m] (0.8).
    pub step_m: f64,
    /// Vertical doublet step [m] (0.5: up to 2.0 m height, then down to half of it below
    /// the centre, 1.25 m: a 1 m cable's load then clears the floor by 0.25 m).
    pub step_z_m: f64,
    /// How long each step is held [s] (3).
    pub hold_s: f64,
    /// Chirp amplitude cap along x [m] (1.0).
    pub chirp_amplitude_m: f64,
    /// Chirp acceleration cap: amplitude ≤ chirp_accel / ω² [m/s²] (3.5).
    pub chirp_accel: f64,
    /// Chirp angular frequency at its start and at its end [rad/s] (0.6 → 3.0).
    pub chirp_omega: [f64; 2],
    /// Chirp length [s] (20).
    pub chirp_s: f64,
    /// Yaw step [rad] (0.5), held `hold_s` then back.
    pub yaw_step: f64,
    /// Rest at the centre at the start and at the end [s] (3.5: 60 s in all).
    pub rest_s: f64,
}

impl Default for Sysid {
    fn default() -> Self {
        Sysid {
            centre: [0.0, 0.0, -1.5],
            step_m: 0.8,
            step_z_m: 0.5,
            hold_s: 3.0,
            chirp_amplitude_m: 1.0,
            chirp_accel: 3.5,
            chirp_omega: [0.6, 3.0],
            chirp_s: 20.0,
            yaw_step: 0.5,
            rest_s: 3.5,
        }
    }
}

impl Sysid {
    /// The segment boundaries [s]: rest, x, y, z doublets (3 holds each), chirp, yaw (2
    /// holds), rest.
    fn ends(&self) -> [f64; 7] {
        let d = 3.0 * self.hold_s;
        let mut e = [0.0; 7];
        let lens = [
            self.rest_s,
            d,
            d,
            d,
            self.chirp_s,
            2.0 * self.hold_s,
            self.rest_s,
        ];
        let mut acc = 0.0;
        for (o, l) in e.iter_mut().zip(lens) {
            acc += l;
            *o = acc;
        }
        e
    }

    /// The doublet's value at time `s` into it: +1, −`down`, 0 for a hold each.
    fn doublet(&self, s: f64, down: f64) -> f64 {
        if s < self.hold_s {
            1.0
        } else if s < 2.0 * self.hold_s {
            -down
        } else {
            0.0
        }
    }

    /// The chirp's offset along x at time `s` into it [m]: a sin φ(s), with ω(s) linear
    /// from `chirp_omega[0]` to `[1]`, φ its integral, the amplitude a ≈ min(cap, accel/ω²)
    /// (smoothly)
    /// and a half-cosine taper over the first and the last 2 s (it starts and ends at
    /// rest).
    pub fn chirp(&self, s: f64) -> f64 {
        let [w0, w1] = self.chirp_omega;
        let len = self.chirp_s.max(1e-9);
        let s = s.clamp(0.0, len);
        let w = w0 + (w1 - w0) * s / len;
        let phase = w0 * s + 0.5 * (w1 - w0) * s * s / len;
        // min(cap, accel/ω²), smoothed (a 4-norm), so that the reference's velocity has
        // no kink where the cap hands over to the acceleration bound.
        let cap = self.chirp_amplitude_m;
        let x = cap * w * w / self.chirp_accel.max(1e-9);
        let a = cap / (1.0 + x.powi(4)).powf(0.25);
        let taper_s = 2.0f64.min(len / 4.0);
        let edge = s.min(len - s);
        let taper = if edge < taper_s {
            0.5 - 0.5 * (std::f64::consts::PI * edge / taper_s).cos()
        } else {
            1.0
        };
        taper * a * phase.sin()
    }
}

impl Reference for Sysid {
    fn position(&self, t: f64) -> Vector3<f64> {
        let e = self.ends();
        let mut p = Vector3::from(self.centre);
        if t >= e[0] && t < e[1] {
            p.x += self.step_m * self.doublet(t - e[0], 1.0);
        } else if t >= e[1] && t < e[2] {
            p.y += self.step_m * self.doublet(t - e[1], 1.0);
        } else if t >= e[2] && t < e[3] {
            // Up first (z down: −), then down by half as much: the load hangs l below,
            // and at the default 1.5 m height a full step down would put a 1 m cable's
            // load on the floor.
            p.z -= self.step_z_m * self.doublet(t - e[2], 0.5);
        } else if t >= e[3] && t < e[4] {
            p.x += self.chirp(t - e[3]);
        }
        p
    }
    fn yaw(&self, t: f64) -> f64 {
        let e = self.ends();
        if t >= e[4] && t < e[4] + self.hold_s {
            self.yaw_step
        } else {
            0.0
        }
    }
    fn duration(&self) -> Option<f64> {
        Some(self.ends()[6])
    }
    fn name(&self) -> String {
        "sysid".into()
    }
    fn spec(&self) -> String {
        format!("sysid {}", serde_json::to_string(self).unwrap_or_default())
    }
}

impl Sysid {
    /// Check an untrusted description (a tlog's spec): finite, positive lengths, and the
    /// indoor envelope (steps ≤ 2 m, chirp amplitude ≤ 2 m, accel ≤ 6 m/s²).
    pub fn check(&self) -> Result<(), String> {
        let v = [
            self.centre[0],
            self.centre[1],
            self.centre[2],
            self.step_m,
            self.step_z_m,
            self.hold_s,
            self.chirp_amplitude_m,
            self.chirp_accel,
            self.chirp_omega[0],
            self.chirp_omega[1],
            self.chirp_s,
            self.yaw_step,
            self.rest_s,
        ];
        if !v.iter().all(|x| x.is_finite()) {
            return Err("non-finite value".into());
        }
        let ok = (0.0..=2.0).contains(&self.step_m)
            && (0.0..=2.0).contains(&self.step_z_m)
            && (0.1..=60.0).contains(&self.hold_s)
            && (0.0..=2.0).contains(&self.chirp_amplitude_m)
            && (0.0..=6.0).contains(&self.chirp_accel)
            && self.chirp_omega.iter().all(|w| (0.05..=10.0).contains(w))
            && (1.0..=600.0).contains(&self.chirp_s)
            && self.yaw_step.abs() <= std::f64::consts::PI
            && (0.0..=60.0).contains(&self.rest_s);
        if ok {
            Ok(())
        } else {
            Err(
                "a value outside its range (steps and amplitude <= 2 m, accel <= 6 m/s^2, \
                 hold 0.1..60 s, chirp 1..600 s, omega 0.05..10 rad/s, |yaw| <= pi)"
                    .into(),
            )
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sysid_stays_in_its_envelope_and_reaches_the_drag_speed() {
        let s = Sysid::default();
        assert_eq!(s.duration(), Some(60.0));
        let (dt, n) = (0.001, 60_000);
        let c = Vector3::from(s.centre);
        let mut vmax = 0.0f64;
        let mut chirp_amax = 0.0f64;
        for k in 1..n {
            let t = k as f64 * dt;
            let d = s.position(t) - c;
            assert!(d.x.abs() <= 1.0 + 1e-9 && d.y.abs() <= 0.8 + 1e-9);
            assert!(d.z >= -0.5 - 1e-9 && d.z <= 0.25 + 1e-9, "z {}", d.z);
            let e = s.ends();
            if t > e[3] + dt && t < e[4] - dt {
                let v = (s.chirp(t - e[3] + dt) - s.chirp(t - e[3] - dt)) / (2.0 * dt);
                let a = (s.chirp(t - e[3] + dt) - 2.0 * s.chirp(t - e[3]) + s.chirp(t - e[3] - dt))
                    / (dt * dt);
                vmax = vmax.max(v.abs());
                chirp_amax = chirp_amax.max(a.abs());
            }
        }
        // The chirp drives the reference past 1.5 m/s, within about its acceleration cap
        // (the taper and the sweep add a little).
        assert!(vmax > 1.5, "chirp speed {vmax}");
        assert!(
            chirp_amax < 1.3 * s.chirp_accel,
            "chirp accel {chirp_amax} (speed {vmax})"
        );
        // At rest at both ends, yaw stepped once.
        assert_eq!(s.position(0.5), c);
        assert_eq!(s.position(59.5), c);
        assert!(s.yaw(52.0) == 0.5 && s.yaw(56.0) == 0.0);
        let back: Sysid = serde_json::from_str(s.spec().strip_prefix("sysid ").unwrap()).unwrap();
        assert_eq!(back, s);
        assert!(back.check().is_ok());
        let bad = Sysid { step_m: 5.0, ..s };
        assert!(bad.check().is_err());
    }
}
