//! What goes into and comes out of the [`super::Estimator`]: the mocap samples, the
//! verdict on each ([`Intake`]), the health of the estimate, the counters, and the
//! [`Estimate`] itself.
//!
//! Units are SI. Frames: positions and the load velocity NED [m, m/s]; (u, v, w) FRD body
//! [m/s]; Euler angles ZYX (φ, θ, ψ) [rad] of eq. (1); body rates FRD [rad/s].

use super::attitude::Quaternion;
use crate::model::State;
use nalgebra::Vector3;

/// One mocap sample of the vehicle: pose of the body FRD frame in NED.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VehicleSample {
    /// The mocap's own timestamp (`time_usec`, converted to seconds on the ground clock) [s].
    pub t_stamp: Option<f64>,
    /// Arrival time on the ground clock [s]; dates the sample (minus the transport delay)
    /// when `t_stamp` is `None`.
    pub t_arrival: f64,
    /// Position of the vehicle's centre of gravity, NED [m].
    pub position: Vector3<f64>,
    /// Attitude quaternion (w, x, y, z), rotating body FRD vectors into NED.
    pub quaternion: Quaternion,
    /// The sender's own velocity estimate of the same instant, NED [m/s], where it has one
    /// (an autopilot's EKF: LOCAL_POSITION_NED or ODOMETRY, `vehicle_source = "autopilot"`);
    /// fused with `[estimator] vehicle_velocity_sigma`. `None`: the velocity is
    /// differentiated from the positions alone (mocap).
    pub velocity: Option<Vector3<f64>>,
}

/// One mocap sample of the load: its position in NED.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoadSample {
    /// The mocap's own timestamp (`time_usec`, converted to seconds on the ground clock) [s].
    pub t_stamp: Option<f64>,
    /// Arrival time on the ground clock [s].
    pub t_arrival: f64,
    /// Position of the load, NED [m].
    pub position: Vector3<f64>,
}

/// One accelerometer sample of the vehicle (the autopilot's HIGHRES_IMU or SCALED_IMU):
/// the specific force at its centre of gravity, acceleration minus gravity, FRD body.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuSample {
    /// The sender's timestamp, converted to seconds on the ground clock [s].
    pub t_stamp: Option<f64>,
    /// Arrival time on the ground clock [s].
    pub t_arrival: f64,
    /// Specific force, FRD body [m/s²]: (0, 0, −9.81) standing level, at rest.
    pub specific_force: Vector3<f64>,
}

/// What became of one sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Intake {
    /// Fused into the track.
    Accepted,
    /// The track was (re)initialised from this and the preceding consistent samples.
    Initialised,
    /// The track is lost or new; the sample was kept as a candidate for initialisation.
    Pending,
    /// A NaN/inf field, a position beyond ±[`super::MAX_POSITION_M`], or a zero quaternion.
    RejectedNonFinite,
    /// Outside the Mahalanobis gate (or, for the vehicle, an impossible attitude jump).
    RejectedGate,
    /// Inconsistent with the cable length l (load only).
    RejectedCable,
    /// Stamped later than its arrival (beyond `max_clock_skew`) or older than
    /// `max_sample_age` on arrival: a corrupt or unsynchronised clock.
    RejectedTime,
    /// Older than a sample already processed.
    OutOfOrder,
    /// The same timestamp as a sample already processed.
    Duplicate,
    /// A load sample while `load_source = "observer"`: screened, not used.
    Ignored,
}

impl Intake {
    /// True when the sample was fused into the estimate.
    pub fn is_accepted(self) -> bool {
        matches!(self, Intake::Accepted | Intake::Initialised)
    }
}

/// Health of the estimate, ordered from best to worst.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Health {
    /// Both bodies' newest samples are younger than `coast_after`.
    Fresh,
    /// At least one body coasts on the model (no sample for `coast_after`).
    Coasting,
    /// At least one body has no sample for `stale_after`: the fly failsafe triggers.
    Stale,
}

/// Why the estimate is not to be flown on although samples arrive: the failsafe's cue in
/// `slung fly`, as for stale mocap (the estimate is then [`Health::Stale`]). Lengths [m],
/// times [s], accelerations [m/s²].
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum EstimateFault {
    /// The model-based observer's divergence test failed: the model does not explain the
    /// vehicle's motion under the commands sent; or its state went non-finite (all three
    /// NaN). Latched until [`super::Estimator::reset`].
    ObserverDiverged {
        /// Weighted mean NIS per degree of freedom of the vehicle updates [-].
        nis_mean: f64,
        /// Largest bias of the normalised innovations, in standard deviations [-].
        bias: f64,
        /// |d| of the disturbance estimate [m/s²].
        disturbance: f64,
    },
    /// The tracked load has hung `distance_m` from the vehicle, nearer than the configured
    /// cable length, off the ground, for `seconds`: l is wrong, or the cable caught.
    TrackedCableShort {
        /// Distance between vehicle and load at the last such sample [m].
        distance_m: f64,
        /// `[model] cable_length` [m].
        cable_length_m: f64,
        /// How long the load has hung so [s].
        seconds: f64,
    },
    /// The load is not tracked, and its weight came onto the vehicle at take-off with the
    /// vehicle `height_m` above the ground, below 0.9 of the configured cable length
    /// (latched until [`super::Estimator::reset`]; see `estimator/observe.rs`).
    LiftedTooLow {
        /// The vehicle's height above the ground when the load's weight came on [m].
        height_m: f64,
        /// `[model] cable_length` [m].
        cable_length_m: f64,
    },
    /// The load is not tracked, and its weight had still not come onto the vehicle at take-off
    /// with the vehicle `height_m` above the ground, past the configured cable length,
    /// where the observer hung it (latched until [`super::Estimator::reset`]; see
    /// `estimator/observe.rs`).
    LiftedTooHigh {
        /// The vehicle's height above the ground with the weight still missing [m].
        height_m: f64,
        /// `[model] cable_length` [m].
        cable_length_m: f64,
    },
    /// The tracked load's samples fall outside its track's Mahalanobis gate too often: of
    /// those gated in the last `seconds`, `rejected` of `samples` (at least
    /// [`super::LOST_TRACK_MIN_REJECTED`] and [`super::LOST_TRACK_SHARE`] of them). The track
    /// no longer follows the load, and the controller would fly on a load that is not there
    /// (seen once on ArduCopter SITL: the figure-eight ran out to the geofence).
    LoadTrackLost {
        /// Samples rejected at the gate [-].
        rejected: u32,
        /// Samples gated [-].
        samples: u32,
        /// The window [s].
        seconds: f64,
    },
}

impl std::fmt::Display for EstimateFault {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match *self {
            EstimateFault::ObserverDiverged { nis_mean, .. } if nis_mean.is_nan() => {
                write!(f, "the load observer's state went non-finite")
            }
            EstimateFault::ObserverDiverged {
                nis_mean,
                bias,
                disturbance,
            } => write!(
                f,
                "the load observer diverged: the model does not explain the vehicle's motion \
                 (mean NIS per dof {nis_mean:.1}, innovation bias {bias:.1} sigma, |d_z| \
                 {disturbance:.2} m/s^2; [estimator] observer_nis_limit, observer_bias_limit, \
                 observer_max_disturbance)"
            ),
            EstimateFault::TrackedCableShort {
                distance_m,
                cable_length_m,
                seconds,
            } => write!(
                f,
                "the tracked load has hung {distance_m:.2} m from the vehicle, off the ground, \
                 for {seconds:.1} s, but [model] cable_length is {cable_length_m:.2} m: the \
                 cable is shorter than the config's, or caught"
            ),
            EstimateFault::LiftedTooLow {
                height_m,
                cable_length_m,
            } => write!(
                f,
                "the load's weight came onto the vehicle {height_m:.2} m above the ground, \
                 but [model] cable_length is {cable_length_m:.2} m: the cable is shorter than \
                 the config's, or the load lay more than {beside:.2} m beside the vehicle (the \
                 load is not tracked; `slung identify` measures l)",
                beside = cable_length_m
                    * (1.0 - super::observe::LIFTOFF_MIN_HEIGHT_RATIO.powi(2)).sqrt()
            ),
            EstimateFault::LiftedTooHigh {
                height_m,
                cable_length_m,
            } => write!(
                f,
                "the load's weight had not come onto the vehicle {height_m:.2} m above the \
                 ground, but [model] cable_length is {cable_length_m:.2} m: the cable is longer \
                 than the config's (the load is not tracked; `slung identify` measures l)"
            ),
            EstimateFault::LoadTrackLost {
                rejected,
                samples,
                seconds,
            } => write!(
                f,
                "the load's track rejected {rejected} of its last {samples} samples at the \
                 Mahalanobis gate in {seconds:.1} s: it no longer follows the load \
                 ([estimator] position_sigma, gate_chi2, gate_floor)"
            ),
        }
    }
}

/// Where the body rates of an [`Estimate`] come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RatesSource {
    /// The autopilot's ATTITUDE message ([`Estimator::note_attitude_rates`]).
    Attitude,
    /// The command acting at the estimate's time (the paper's choice).
    Command,
    /// Neither is known: zero.
    None,
}

/// Counters of one body's track.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct BodyStats {
    /// Samples fused (including those that initialised the track).
    pub accepted: u64,
    /// Samples rejected by the Mahalanobis or attitude gate.
    pub rejected_gate: u64,
    /// Samples rejected by the cable-length check.
    pub rejected_cable: u64,
    /// Samples rejected for a NaN/inf field or a zero quaternion.
    pub rejected_nonfinite: u64,
    /// Samples with an implausible time (see [`Intake::RejectedTime`]).
    pub rejected_time: u64,
    /// Samples older than one already processed.
    pub out_of_order: u64,
    /// Samples with a timestamp already processed.
    pub duplicates: u64,
    /// Samples kept as initialisation candidates while the track was lost or new.
    pub pending: u64,
    /// (Re)initialisations of the track, the first one included.
    pub initialisations: u64,
    /// Accepted samples whose sender's own velocity was fused with them (an autopilot's
    /// EKF, [`VehicleSample::velocity`]).
    pub velocities: u64,
}

/// The rejection counters of [`BodyStats`] in words, vehicle then load, for the
/// rate-limited log of `slung fly` (one static line per body and reason).
const REJECTION_WORDS: [[&str; 6]; 2] = [
    [
        "vehicle sample rejected: outside the Mahalanobis or attitude gate",
        "vehicle sample rejected: inconsistent with the cable length",
        "vehicle sample rejected: NaN/inf field or zero quaternion",
        "vehicle sample rejected: implausible time (ahead of its arrival, or too old)",
        "vehicle sample rejected: older than one already processed",
        "vehicle sample rejected: duplicate timestamp",
    ],
    [
        "load sample rejected: outside the Mahalanobis gate",
        "load sample rejected: inconsistent with the cable length",
        "load sample rejected: NaN/inf field or zero quaternion",
        "load sample rejected: implausible time (ahead of its arrival, or too old)",
        "load sample rejected: older than one already processed",
        "load sample rejected: duplicate timestamp",
    ],
];

impl ObserverStats {
    /// One line for the end-of-run summary.
    pub fn summary(&self) -> String {
        format!(
            "{} vehicle, {} load and {} accelerometer updates (mean NIS {:.2}), {} out of sequence, {} starts, {} divergences; mean NIS per dof max {:.2}, innovation bias max {:.1}, |d_z| max {:.2} m/s²",
            self.vehicle_updates,
            self.load_updates,
            self.accel_updates,
            self.accel_nis_mean,
            self.out_of_sequence,
            self.starts,
            self.divergences,
            self.nis_mean_max,
            self.bias_max,
            self.disturbance_max
        )
    }
}

impl BodyStats {
    /// Every rejection counter with its reason in words; `load` picks the load's words.
    pub fn rejections(&self, load: bool) -> [(&'static str, u64); 6] {
        let w = &REJECTION_WORDS[load as usize];
        [
            (w[0], self.rejected_gate),
            (w[1], self.rejected_cable),
            (w[2], self.rejected_nonfinite),
            (w[3], self.rejected_time),
            (w[4], self.out_of_order),
            (w[5], self.duplicates),
        ]
    }

    /// One line for the end-of-run summary.
    pub fn summary(&self) -> String {
        format!(
            "{} accepted{}, {} pending, {} initialisations; rejected: {} gate, {} cable, {} non-finite, {} time, {} out of order, {} duplicates",
            self.accepted,
            match self.velocities {
                0 => String::new(),
                n => format!(" ({n} with the sender's velocity)"),
            },
            self.pending,
            self.initialisations,
            self.rejected_gate,
            self.rejected_cable,
            self.rejected_nonfinite,
            self.rejected_time,
            self.out_of_order,
            self.duplicates
        )
    }

    pub(super) fn count_refusal(&mut self, why: Intake) {
        match why {
            Intake::RejectedTime => self.rejected_time += 1,
            _ => self.rejected_nonfinite += 1,
        }
    }
}

/// Counters of the estimator.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct Stats {
    pub vehicle: BodyStats,
    pub load: BodyStats,
    /// Commands refused by [`Estimator::note_command`] (non-finite or older than the last).
    pub commands_rejected: u64,
    /// Mean (exponentially weighted) of arrival − mocap stamp [s], once a stamped sample arrived.
    pub measured_transport_delay: Option<f64>,
    /// The model-based observer's counters (zero when it is off).
    pub observer: ObserverStats,
}

/// Counters of the model-based observer.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct ObserverStats {
    /// Vehicle samples fused.
    pub vehicle_updates: u64,
    /// Load samples fused.
    pub load_updates: u64,
    /// Accelerometer samples fused (`accel_sigma` > 0).
    pub accel_updates: u64,
    /// The accelerometer updates' mean NIS per component [-]: about 1 when `accel_sigma`
    /// and the model explain what the accelerometer measures, larger when they do not.
    pub accel_nis_mean: f64,
    /// Accepted samples older than the observer's time, not fused.
    pub out_of_sequence: u64,
    /// Starts of the observer (the first included): after a vehicle track (re)initialises.
    pub starts: u64,
    /// Times the divergence test failed.
    pub divergences: u64,
    /// The current mean NIS per degree of freedom of the vehicle updates [-].
    pub nis_mean: f64,
    /// The largest `nis_mean` seen once a full window had passed [-].
    pub nis_mean_max: f64,
    /// The largest bias score of the innovations seen once a full window had passed [-]
    /// ([`super::Observer::bias_score`]).
    pub bias_max: f64,
    /// The largest |d| of the disturbance estimate [m/s²].
    pub disturbance_max: f64,
}

/// The estimator's output.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    /// State x of eq. (19) at `t`: (x y z) NED [m], (u v w) FRD body [m/s], (φ θ ψ) ZYX
    /// [rad], (x_L y_L) NED [m], (u_L v_L) NED [m/s].
    pub x: State,
    /// Time of `x` [s]: the requested apply time when prediction is on (clamped to
    /// [`t_meas`, `t_meas` + `max_prediction`]), else `t_meas`.
    pub t: f64,
    /// The state at `t_meas`, before forward prediction (same frames as `x`).
    pub x_meas: State,
    /// Time of the newest accepted mocap sample of either body [s].
    pub t_meas: f64,
    /// Body rates (p, q, r), FRD [rad/s].
    pub omega: Vector3<f64>,
    /// Where `omega` comes from.
    pub rates_source: RatesSource,
    /// Worst health of the two bodies at the query time.
    pub health: Health,
    /// Age of the vehicle's newest accepted sample at the query time [s].
    pub vehicle_age: f64,
    /// Age of the load's newest accepted sample at the query time [s].
    pub load_age: f64,
    /// Filtered load position r_L including the measured z_L, NED [m], at `t_meas`.
    pub load_position: Vector3<f64>,
    /// Whether the load's last accepted sample was at cable length (± tolerance); with
    /// the observer and no load measurement, whether the load can hang (the vehicle
    /// higher than l above the ground).
    pub cable_taut: bool,
    /// With the model-based observer: the covariance of the load's (x_L, y_L, u_L, v_L) at
    /// `t_meas` [m², m²/s, m²/s²], NED.
    pub load_covariance: Option<nalgebra::Matrix4<f64>>,
    /// With the model-based observer: the disturbance estimate d at `t_meas`, an external
    /// acceleration of the vehicle, NED [m/s²].
    pub disturbance: Option<Vector3<f64>>,
    /// Why the estimate is not to be flown on although samples arrive (`health` is then
    /// [`Health::Stale`]); `None` otherwise.
    pub fault: Option<EstimateFault>,
    /// The coupled model's prediction from the bodies' states was not finite, so `x` and
    /// `x_meas` are each body's own track, extrapolated without the model (`health` is then
    /// at best [`Health::Coasting`]). Tracked load only; `fly` fails safe when it lasts
    /// longer than `mocap_max_age_s`.
    pub model_fallback: bool,
}
