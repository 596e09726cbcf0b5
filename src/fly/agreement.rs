//! Whether the autopilot's estimate and the mocap share one frame. With `[fly]
//! vehicle_source = "autopilot"` and the load tracked by mocap, the controller puts the
//! autopilot's vehicle position beside the mocap's load position, so the two must be in one
//! frame: the autopilot's EKF must fuse the mocap (`--forward-mocap`) and have converged on
//! it. Where the vehicle's mocap pose also arrives, this compares the two (positions NED
//! [m], times on fly's clock [s]); the sequencer does not engage while they are more than
//! [`AGREEMENT_M`] apart, and the I/O loop says why it waits. Found on PX4 v1.15 SIH on
//! vision alone: PX4 armed 10 s after boot with EKF2 at (-1.89, -3.57) m against the
//! forwarded (0, 0), and the take-off left the geofence.

use nalgebra::Vector3;

/// Largest distance between the autopilot's and the mocap's vehicle position at which fly
/// engages [m].
pub const AGREEMENT_M: f64 = 0.1;
/// Largest time between the two positions compared [s].
pub const PAIR_S: f64 = 0.1;
/// Time between two warnings while they disagree [s].
pub const WARN_EVERY_S: f64 = 5.0;

/// The two newest vehicle positions and their distance.
#[derive(Debug, Clone, Default)]
pub struct Agreement {
    autopilot: Option<(f64, Vector3<f64>)>,
    offset_m: Option<f64>,
    warned_at: Option<f64>,
}

impl Agreement {
    /// The autopilot's vehicle position `p` (NED [m]) arrived at `t` [s].
    pub fn autopilot(&mut self, t: f64, p: Vector3<f64>) {
        self.autopilot = Some((t, p));
    }

    /// The mocap's vehicle position `p` (NED [m]) arrived at `t` [s]: the distance to the
    /// autopilot's, where one came within [`PAIR_S`] (else the last distance stands).
    pub fn mocap(&mut self, t: f64, p: Vector3<f64>) -> Option<f64> {
        if let Some((ta, pa)) = self.autopilot {
            let d = (p - pa).norm();
            if (t - ta).abs() <= PAIR_S && d.is_finite() {
                self.offset_m = Some(d);
            }
        }
        self.offset_m
    }

    /// The last distance [m], `None` before both came.
    pub fn offset_m(&self) -> Option<f64> {
        self.offset_m
    }

    /// A warning at `t` [s] while they disagree, at most every [`WARN_EVERY_S`] (the I/O
    /// loop logs it only until the session first becomes active: it is about engaging).
    pub fn warning(&mut self, t: f64) -> Option<String> {
        let d = self.offset_m.filter(|d| !agrees(Some(*d)))?;
        if self.warned_at.is_some_and(|w| t - w < WARN_EVERY_S) {
            return None;
        }
        self.warned_at = Some(t);
        Some(format!(
            "fly: the autopilot's vehicle position is {d:.3} m from the mocap's (vehicle_source = \"autopilot\" with a tracked load: the two must share one frame, within {AGREEMENT_M} m); not engaging until they agree. Does the autopilot's EKF fuse the mocap (--forward-mocap, PX4 EKF2_EV_CTRL) and has it converged?"
        ))
    }
}

/// Whether a distance allows engaging: unknown (nothing to compare) or within
/// [`AGREEMENT_M`].
pub fn agrees(offset_m: Option<f64>) -> bool {
    offset_m.is_none_or(|d| d <= AGREEMENT_M)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn positions_are_compared_only_when_they_came_together() {
        let mut a = Agreement::default();
        assert_eq!(a.mocap(0.0, Vector3::zeros()), None);
        a.autopilot(1.0, Vector3::new(-1.89, -3.57, 0.01));
        // 0.5 s apart: not compared.
        assert_eq!(a.mocap(1.5, Vector3::zeros()), None);
        let d = a.mocap(1.05, Vector3::zeros()).unwrap();
        assert!((d - 4.0394).abs() < 1e-3, "{d}");
        assert!(!agrees(Some(d)));
        let w = a.warning(1.05).unwrap();
        assert!(w.contains("4.039 m from the mocap's"), "{w}");
        assert_eq!(a.warning(3.0), None);
        assert!(a.warning(6.1).is_some());
        // Converged: 3 cm apart.
        a.autopilot(7.0, Vector3::new(0.03, 0.0, 0.0));
        assert!(agrees(a.mocap(7.01, Vector3::zeros())));
        assert_eq!(a.warning(20.0), None);
        // A non-finite mocap position leaves the last distance.
        assert!(agrees(a.mocap(7.02, Vector3::new(f64::NAN, 0.0, 0.0))));
        assert!(agrees(None));
    }
}
