//! The flight sequencer of `slung fly`: a pure state machine, one [`Sequencer::step`] per
//! controller tick, time as input. It decides the phase, the reference the controller
//! follows, which controller acts, whether the z integrator integrates, and what to ask of
//! the vehicle session (engage, hand over).
//!
//! The sequence: wait for fresh state of vehicle and load → engage (offboard, armed) →
//! take off with the load resting on the ground (vertical climb at `climb_speed_m_s` to a
//! height of l + `lift_m`; a load resting beside the vehicle is hopped over first, low, so
//! that it lifts from straight below) → ramp at `ramp_speed_m_s` to the trajectory's first point →
//! fly the trajectory for the duration → come to rest along its path (at `stop_decel_m_s2`)
//! and return to hover at the first point for `hover_s` →
//! lower until the load touches down, then `lower_extra_m` more so the cable goes slack →
//! move sideways by `sidestep_m` (≥ l/2) → descend to `land_height_m` → hand over to the
//! autopilot's land mode, which lands and disarms. A vehicle already airborne with its load
//! hanging skips the takeoff and ramps from where it is. Ctrl-C in flight
//! ([`Sequencer::shutdown`]) brings the reference to rest along its path
//! ([`Segment::Brake`], [`Phase::Stop`]) and holds it for `shutdown_settle_s` before the
//! hand-over to the `on_shutdown` mode.
//!
//! While the cable is slack (|r − r_L| < l − `slack_margin_m`, or the load on the ground),
//! the controller is fed the load as hanging straight below the vehicle
//! ([`controller_state`]): x_L, y_L, u_L, v_L are replaced by the vehicle's.
//!
//! Failsafes ([`super::failsafe`]) are checked in every flight phase; see that module for
//! the rules and here for the responses.
//!
//! Positions NED [m] (z down), times [s].

use super::config::FlyConfig;
use super::failsafe::{FailsafeInput, FailsafeReason, Failsafes};
use crate::estimator::EstimateFault;
use crate::link::session::Handover;
use crate::model::{self, idx, Limits, Params, State};
use crate::mpc::Reference;
use nalgebra::Vector3;
use serde::Serialize;

/// A load resting farther than this beside the vehicle [m] is hopped over before the
/// take-off lifts it ([`Sequencer`]'s take-off).
pub const TAKEOFF_ALIGN_M: f64 = 0.1;

/// Height of that hop above the ground it starts from, as a fraction of the cable
/// length [-].
pub const HOP_HEIGHT_FRACTION: f64 = 0.3;

/// The hop goes sideways once the vehicle has climbed this fraction of its height [-].
pub const HOP_AIRBORNE_FRACTION: f64 = 0.7;

/// The hop's sideways speed, as a fraction of `ramp_speed_m_s` [-]: gentle, low over the
/// ground and with the vehicle just off it.
pub const HOP_SPEED_FRACTION: f64 = 0.5;

/// The phase of the flight. Logged on every change.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    /// Waiting for fresh mocap of vehicle and load.
    WaitState,
    /// Asking the session for offboard control (and arming, with `--arm`).
    Engage,
    /// Climbing with the load resting on the ground until it hangs.
    Takeoff,
    /// Ramping the reference to the trajectory's first point.
    Ramp,
    /// Flying the trajectory.
    Track,
    /// Back to hover at the first point (after coming to rest along the trajectory's
    /// path, at `stop_decel_m_s2`).
    Hover,
    /// Lowering until the load touches down and the cable is slack.
    Lower,
    /// Moving sideways so the vehicle does not land on the load.
    Sidestep,
    /// Final descent to the hand-over height.
    Land,
    /// Handing over to the autopilot (land, or the shutdown mode).
    Handover,
    /// Ctrl-C in flight: the reference decelerates to rest along its own path (at
    /// `stop_decel_m_s2`) and slung's controller holds it there for
    /// `shutdown_settle_s`, so that the autopilot's hold takes over a vehicle at rest with
    /// the load damped (ArduCopter's BRAKE stops at 7.5 m/s²: from 1.1 m/s, the load's
    /// swing pulled the altitude 0.31 m off).
    Stop,
    /// Failsafe hold (autopilot hold, or LQR hold after solver fallbacks).
    FailsafeHold,
    /// Failsafe land (autopilot land mode).
    FailsafeLand,
    /// Finished: handed over, or control lost.
    Done,
}

impl Phase {
    /// The phase in words.
    pub fn as_str(self) -> &'static str {
        match self {
            Phase::WaitState => "wait_state",
            Phase::Engage => "engage",
            Phase::Takeoff => "takeoff",
            Phase::Ramp => "ramp",
            Phase::Track => "track",
            Phase::Hover => "hover",
            Phase::Lower => "lower",
            Phase::Sidestep => "sidestep",
            Phase::Land => "land",
            Phase::Handover => "handover",
            Phase::Stop => "stop",
            Phase::FailsafeHold => "failsafe_hold",
            Phase::FailsafeLand => "failsafe_land",
            Phase::Done => "done",
        }
    }

    /// Phases in which the vehicle may be flying under our control.
    pub fn is_flight(self) -> bool {
        matches!(
            self,
            Phase::Takeoff
                | Phase::Ramp
                | Phase::Track
                | Phase::Hover
                | Phase::Lower
                | Phase::Sidestep
                | Phase::Land
                | Phase::Stop
        )
    }
}

/// The longest deceleration of a Ctrl-C stop [s] (see [`Sequencer::shutdown`]).
pub const MAX_BRAKE_S: f64 = 5.0;

/// A piece of reference, in absolute time t [s] (the sequencer's clock).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Segment {
    /// Hold position `p` (NED [m]) with yaw ψ [rad].
    Hold { p: Vector3<f64>, yaw: f64 },
    /// Move from `from` to `to` (NED [m]) in a straight line at `speed` [m/s] from `t0` [s].
    Line {
        from: Vector3<f64>,
        to: Vector3<f64>,
        t0: f64,
        speed: f64,
        yaw: f64,
    },
    /// The trajectory, started at `t0` [s].
    Trajectory { t0: f64 },
    /// Decelerate to rest from `from` (NED [m]) moving at `v0` (NED [m/s]) at time `t0`
    /// [s], at `decel` [m/s²] along v0: r(τ) = from + v0 τ − ½ decel v̂0 τ² for
    /// τ ≤ |v0|/decel, then at rest.
    Brake {
        from: Vector3<f64>,
        v0: Vector3<f64>,
        t0: f64,
        decel: f64,
        yaw: f64,
    },
}

/// How long a [`Segment::Brake`] decelerates [s] (0 for a decoded record's non-positive
/// or non-finite deceleration: at rest at once).
fn brake_time(v0: &Vector3<f64>, decel: f64) -> f64 {
    let v = v0.norm();
    if decel > 0.0 && decel.is_finite() && v.is_finite() {
        v / decel
    } else {
        0.0
    }
}

impl Segment {
    /// A line's arrival time [s] (−∞ for a hold, +∞ for a trajectory).
    pub fn end_time(&self) -> f64 {
        match self {
            Segment::Hold { .. } => f64::NEG_INFINITY,
            Segment::Line {
                from,
                to,
                t0,
                speed,
                ..
            } => t0 + (to - from).norm() / speed,
            Segment::Trajectory { .. } => f64::INFINITY,
            Segment::Brake { v0, t0, decel, .. } => t0 + brake_time(v0, *decel),
        }
    }
}

/// A [`Segment`] as a [`Reference`] in absolute time (the MPC previews along it).
pub struct PhaseReference<'a> {
    /// The segment.
    pub segment: Segment,
    /// The trajectory being flown.
    pub trajectory: &'a dyn Reference,
}

impl Reference for PhaseReference<'_> {
    fn position(&self, t: f64) -> Vector3<f64> {
        match self.segment {
            Segment::Hold { p, .. } => p,
            Segment::Line {
                from,
                to,
                t0,
                speed,
                ..
            } => {
                let d = to - from;
                let n = d.norm();
                if n < 1e-9 {
                    return to;
                }
                let s = (speed * (t - t0)).clamp(0.0, n);
                from + d * (s / n)
            }
            Segment::Trajectory { t0 } => self.trajectory.position(t - t0),
            Segment::Brake {
                from,
                v0,
                t0,
                decel,
                ..
            } => {
                let tb = brake_time(&v0, decel);
                let tau = (t - t0).clamp(0.0, tb);
                // v0 τ − ½ decel v̂0 τ² = v0 τ (1 − τ / (2 t_b)).
                if tb > 0.0 {
                    from + v0 * (tau * (1.0 - tau / (2.0 * tb)))
                } else {
                    from
                }
            }
        }
    }
    fn yaw(&self, t: f64) -> f64 {
        match self.segment {
            Segment::Hold { yaw, .. } | Segment::Line { yaw, .. } | Segment::Brake { yaw, .. } => {
                yaw
            }
            Segment::Trajectory { t0 } => self.trajectory.yaw(t - t0),
        }
    }
    fn name(&self) -> String {
        self.trajectory.name()
    }
}

/// Which controller acts this tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ControlSource {
    /// On the ground, waiting: zero rates and `ground_idle_thrust_n`.
    Idle,
    /// The configured controller (MPC or LQR).
    Primary,
    /// The LQR (solver failsafe).
    Lqr,
    /// Nothing is streamed: the autopilot flies.
    Stop,
}

/// What the sequencer asks of the vehicle session.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Request {
    /// Start (or keep) the engagement: offboard mode, arming with `--arm`.
    Engage,
    /// Hand over to the autopilot.
    HandOver(Handover),
}

/// What the session reports, one tick.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SessionView {
    /// Offboard confirmed and armed.
    pub active: bool,
    /// The autopilot's heartbeat reports the offboard mode (our setpoints act), armed or not.
    pub offboard: bool,
    /// The hand-over was confirmed by the autopilot.
    pub handed_over: bool,
    /// Control was lost (pilot take-over) or the session failed.
    pub lost: bool,
    /// Seconds since the last autopilot heartbeat.
    pub heartbeat_age_s: f64,
    /// The session's link timeout [s].
    pub link_timeout_s: f64,
}

/// One tick's input.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Observation {
    /// Time [s].
    pub t: f64,
    /// The 13-state estimate (eq. 19; NED/FRD), if any.
    pub x: Option<State>,
    /// Load position NED [m], including z_L (the taut-cable state does not carry it).
    pub load_position: Option<Vector3<f64>>,
    /// Age of the newest accepted vehicle sample [s] (∞ if none), with or without an
    /// estimate.
    pub vehicle_age_s: f64,
    /// Age of the newest accepted load sample [s] (∞ if none; without a load measurement,
    /// the vehicle's).
    pub load_age_s: f64,
    /// The estimator's fault, if any: the estimate is not to be flown on.
    pub estimate_fault: Option<EstimateFault>,
    /// The previous tick ran on the controller's last-resort fallback (the MPC's LQR, after
    /// its shifted plan ran out), or had no command (refused, or no state).
    pub fallback: bool,
    /// The session.
    pub session: SessionView,
    /// With `vehicle_source = "autopilot"` and the vehicle's mocap also received: the
    /// distance between the two vehicle positions [m] ([`super::agreement`]); `None`
    /// otherwise. fly does not engage while it exceeds [`super::agreement::AGREEMENT_M`].
    pub estimate_offset_m: Option<f64>,
}

/// One tick's output.
#[derive(Debug, Clone, PartialEq)]
pub struct Step {
    /// The phase after this tick.
    pub phase: Phase,
    /// The reference segment.
    pub segment: Segment,
    /// Which controller acts.
    pub control: ControlSource,
    /// A request to the session, if any this tick.
    pub request: Option<Request>,
    /// The z integrator integrates.
    pub integrate: bool,
    /// The cable is slack: the controller sees the load below the vehicle.
    pub slack: bool,
    /// A failsafe that fired this tick.
    pub failsafe: Option<FailsafeReason>,
    /// A phase change this tick, in words, for the log.
    pub log: Option<String>,
}

/// True when the cable is slack: |r − r_L| < l − margin, or the load is on the ground.
pub fn cable_slack(cfg: &FlyConfig, p: &Params, x: &State, load: &Vector3<f64>) -> bool {
    let r = Vector3::new(x[idx::X], x[idx::Y], x[idx::Z]);
    (r - load).norm() < p.cable_length - cfg.slack_margin_m || -load.z < cfg.touchdown_height_m
}

/// The state the controller is fed: with a slack cable, the load hangs straight below the
/// vehicle (x_L, y_L ← x, y; u_L, v_L ← the vehicle's NED velocity).
pub fn controller_state(x: &State, slack: bool) -> State {
    let mut xc = *x;
    if slack {
        let v = model::dynamics::vehicle_velocity_ned(x);
        xc[idx::XL] = x[idx::X];
        xc[idx::YL] = x[idx::Y];
        xc[idx::UL] = v.x;
        xc[idx::VL] = v.y;
    }
    xc
}

/// Height above its ground at which the vehicle counts as lifted off [m].
const LIFTED_M: f64 = 0.1;

/// How long take-off waits at the top of its climb for the load to lift before the
/// take-off failsafe (hold, then land) [s].
pub const TAKEOFF_STALL_S: f64 = 10.0;

/// The flight sequencer. See the module doc.
#[derive(Debug, Clone)]
pub struct Sequencer {
    cfg: FlyConfig,
    params: Params,
    limits: Limits,
    duration_s: f64,
    start: Vector3<f64>,
    start_yaw: f64,
    /// z of the ground the vehicle stands on until it has lifted off, NED [m]: the lowest
    /// point it reached before lift-off (it sinks a few cm when the motors spool up on
    /// ArduCopter SITL).
    ground_z: Option<f64>,
    /// The vehicle has been 10 cm above `ground_z` (the ground stops following it).
    lifted: bool,
    phase: Phase,
    since: f64,
    segment: Segment,
    failsafes: Failsafes,
    failsafe: Option<FailsafeReason>,
    lqr_hold: bool,
    touched_down: bool,
    arrived_at: Option<f64>,
    airborne_at_engage: bool,
    engage_hold: Option<Vector3<f64>>,
    /// Whether the estimate's fault that keeps the vehicle on the ground was said.
    ground_fault_said: bool,
    /// Take-off over a load resting beside the vehicle: the hop's end above the load (next,
    /// once the vehicle is up at the hop's height), and the top of the climb (after it).
    takeoff_hop_to: Option<Vector3<f64>>,
    takeoff_climb_to: Option<Vector3<f64>>,
    /// When the take-off's climb ended with the load still down [s].
    climb_done_at: Option<f64>,
    /// Ctrl-C has been seen (a failsafe hold then hands over instead of waiting to land).
    shutdown: bool,
}

impl Sequencer {
    /// A sequencer for `trajectory` flown for `duration_s` [s].
    pub fn new(
        cfg: FlyConfig,
        params: Params,
        limits: Limits,
        trajectory: &dyn Reference,
        duration_s: f64,
    ) -> Self {
        let start = trajectory.position(0.0);
        let start_yaw = trajectory.yaw(0.0);
        Sequencer {
            cfg,
            params,
            limits,
            duration_s,
            start,
            start_yaw,
            ground_z: None,
            lifted: false,
            phase: Phase::WaitState,
            since: 0.0,
            segment: Segment::Hold {
                p: start,
                yaw: start_yaw,
            },
            failsafes: Failsafes::new(),
            failsafe: None,
            lqr_hold: false,
            touched_down: false,
            arrived_at: None,
            airborne_at_engage: false,
            takeoff_hop_to: None,
            takeoff_climb_to: None,
            climb_done_at: None,
            engage_hold: None,
            ground_fault_said: false,
            shutdown: false,
        }
    }

    /// The current phase.
    pub fn phase(&self) -> Phase {
        self.phase
    }
    /// The current segment.
    pub fn segment(&self) -> Segment {
        self.segment
    }
    /// The failsafe that fired, if any.
    pub fn failsafe(&self) -> Option<&FailsafeReason> {
        self.failsafe.as_ref()
    }
    /// The reference the controller follows now.
    pub fn reference<'a>(&self, trajectory: &'a dyn Reference) -> PhaseReference<'a> {
        PhaseReference {
            segment: self.segment,
            trajectory,
        }
    }
    /// The settings.
    pub fn config(&self) -> &FlyConfig {
        &self.cfg
    }

    fn ref_position(&self, t: f64, trajectory: &dyn Reference) -> Vector3<f64> {
        self.reference(trajectory).position(t)
    }

    fn enter(&mut self, t: f64, phase: Phase, segment: Segment, log: &mut Option<String>) {
        let msg = format!(
            "phase {} -> {} at t = {:.2} s",
            self.phase.as_str(),
            phase.as_str(),
            t
        );
        tracing::info!("{msg}");
        *log = Some(msg);
        self.phase = phase;
        self.since = t;
        self.segment = segment;
        self.arrived_at = None;
    }

    /// A [`Segment::Brake`] that takes the current reference's position and velocity at
    /// `t` to rest at `decel` [m/s²] (continuous in both, so no step for the controller).
    /// The velocity is capped at `decel · MAX_BRAKE_S` (a reference faster than that
    /// cannot have been followed anyway), which bounds the stop.
    fn brake(&self, t: f64, trajectory: &dyn Reference, decel: f64) -> Segment {
        let r = self.reference(trajectory);
        let h = 0.01;
        let from = r.position(t);
        let mut v0 = (r.position(t + h) - r.position(t - h)) / (2.0 * h);
        if !v0.iter().all(|v| v.is_finite()) {
            v0 = Vector3::zeros();
        }
        let vmax = decel * MAX_BRAKE_S;
        if v0.norm() > vmax {
            v0 *= vmax / v0.norm();
        }
        Segment::Brake {
            from,
            v0,
            t0: t,
            decel,
            yaw: r.yaw(t),
        }
    }

    /// The take-off from the ground at `pos`: a vertical climb to l + `lift_m`; but where
    /// the load rests more than [`TAKEOFF_ALIGN_M`] beside the vehicle (the side-step of
    /// the last landing leaves it `sidestep_m` away), a hop over it first: up to
    /// [`HOP_HEIGHT_FRACTION`] · l, sideways at [`HOP_SPEED_FRACTION`] of `ramp_speed_m_s`
    /// to above the load once the vehicle is up ([`HOP_AIRBORNE_FRACTION`] of that
    /// height), then the climb, the cable slack until then where d² + (0.3 l)² <
    /// (l − `slack_margin_m`)² (each corner of the path, and so every point of it, is that
    /// near the load). Lifted from d beside, the
    /// load would start swinging at asin(d / l): 44° for 0.7 m (found on ArduCopter's
    /// payload, which after one landing rested 0.99 m beside the vehicle).
    fn takeoff(&mut self, t: f64, pos: Vector3<f64>, load: Option<Vector3<f64>>) -> Segment {
        let l = self.params.cable_length;
        let top_z = -(l + self.cfg.lift_m);
        self.takeoff_hop_to = None;
        self.takeoff_climb_to = None;
        let hop_z = pos.z - HOP_HEIGHT_FRACTION * l;
        // Beyond the cable's reach the load cannot be (a bad estimate): no hop then. Up to
        // it, the climb to the hop's height may tighten a cable that was nearly straight
        // on the ground and drag the load a little; the sideways leg then slackens it.
        let beside = load.filter(|lp| {
            let d = (lp.x - pos.x).hypot(lp.y - pos.y);
            d > TAKEOFF_ALIGN_M && d <= l + self.cfg.slack_margin_m
        });
        match beside {
            Some(lp) => {
                self.takeoff_hop_to = Some(Vector3::new(lp.x, lp.y, hop_z));
                self.takeoff_climb_to = Some(Vector3::new(lp.x, lp.y, top_z));
                let up = Vector3::new(pos.x, pos.y, hop_z);
                self.line(t, pos, up, self.cfg.climb_speed_m_s)
            }
            None => self.line(
                t,
                pos,
                Vector3::new(pos.x, pos.y, top_z),
                self.cfg.climb_speed_m_s,
            ),
        }
    }

    fn line(&self, t: f64, from: Vector3<f64>, to: Vector3<f64>, speed: f64) -> Segment {
        Segment::Line {
            from,
            to,
            t0: t,
            speed,
            yaw: self.start_yaw,
        }
    }

    /// Ctrl-C: hand the vehicle to the `on_shutdown` mode (nothing to hand over before
    /// engaging). In flight under slung's own controller, and with a positive
    /// `stop_decel_m_s2`, first [`Phase::Stop`]: the request comes from [`Self::step`]
    /// once the vehicle has been brought to rest. Returns the request for the session, if
    /// any.
    pub fn shutdown(&mut self, t: f64, trajectory: &dyn Reference) -> Option<Request> {
        let mut log = None;
        self.shutdown = true;
        match self.phase {
            Phase::WaitState | Phase::Done => {
                self.enter(t, Phase::Done, self.segment, &mut log);
                None
            }
            Phase::Stop | Phase::Handover => None,
            p if p.is_flight() && !self.lqr_hold && self.cfg.stop_decel_m_s2 > 0.0 => {
                let seg = self.brake(t, trajectory, self.cfg.stop_decel_m_s2);
                self.enter(t, Phase::Stop, seg, &mut log);
                None
            }
            _ => {
                let p = self.ref_position(t, trajectory);
                let to = self.cfg.on_shutdown;
                let seg = Segment::Hold {
                    p,
                    yaw: self.start_yaw,
                };
                self.enter(t, Phase::Handover, seg, &mut log);
                Some(Request::HandOver(to))
            }
        }
    }

    /// One tick. See the module doc for the sequence.
    pub fn step(&mut self, o: &Observation, trajectory: &dyn Reference) -> Step {
        let t = o.t;
        let mut log = None;
        let mut request = None;
        let mut fired = None;
        // Fresh state to leave the ground on: both bodies, recent, and no estimate fault the
        // in-flight failsafes would answer at once. On PX4 SIH with `vehicle_source =
        // "autopilot"`, the load's track still carried the rejections of EKF2's converging
        // when PX4 armed, and the take-off ended in the load-gate failsafe on its first tick.
        let fresh = o.x.is_some()
            && o.load_position.is_some()
            && o.vehicle_age_s <= self.cfg.mocap_max_age_s
            && o.load_age_s <= self.cfg.mocap_max_age_s
            && o.estimate_fault.is_none();
        if let (Some(fault), Phase::WaitState | Phase::Engage) = (&o.estimate_fault, self.phase) {
            if !self.ground_fault_said {
                self.ground_fault_said = true;
                tracing::warn!("fly: not taking off yet: {fault}");
            }
        }
        let slack = match (&o.x, &o.load_position) {
            (Some(x), Some(l)) => cable_slack(&self.cfg, &self.params, x, l),
            _ => true,
        };
        let pos =
            o.x.map(|x| Vector3::new(x[idx::X], x[idx::Y], x[idx::Z]))
                .unwrap_or(self.start);

        // Control lost: the pilot or the autopilot has the vehicle.
        if o.session.lost && self.phase != Phase::Done {
            self.enter(t, Phase::Done, self.segment, &mut log);
        }

        // The ground the vehicle stands on, until it has lifted off.
        let on_ground_phase = !self.phase.is_flight() || self.phase == Phase::Takeoff;
        if let (Some(x), false, true) = (&o.x, self.lifted, on_ground_phase) {
            let z = x[idx::Z];
            if z.is_finite() {
                let g = self.ground_z.map_or(z, |g| g.max(z));
                self.ground_z = Some(g);
                self.lifted = z < g - LIFTED_M;
            }
        }
        // Failsafes in flight.
        if self.phase.is_flight() || self.phase == Phase::FailsafeHold {
            let fi = FailsafeInput {
                vehicle_age_s: o.vehicle_age_s,
                load_age_s: o.load_age_s,
                estimated: o.x.is_some(),
                estimate_fault: o.estimate_fault,
                heartbeat_age_s: o.session.heartbeat_age_s,
                link_timeout_s: o.session.link_timeout_s,
                fallback: o.fallback,
                position: pos,
                ground_z: self.ground_z,
            };
            if let Some(reason) = self.failsafes.check(&self.cfg, &self.limits, &fi) {
                let escalate = match (&reason, self.phase) {
                    (_, p) if p.is_flight() => true,
                    // In a hold, only a lost link escalates (to land at once).
                    (FailsafeReason::LinkLost { .. }, Phase::FailsafeHold) => true,
                    _ => false,
                };
                if escalate {
                    tracing::warn!("failsafe: {reason}");
                    let hold = Segment::Hold {
                        p: self.ref_position(t, trajectory),
                        yaw: self.start_yaw,
                    };
                    match reason {
                        FailsafeReason::LinkLost { .. } => {
                            self.enter(t, Phase::FailsafeLand, hold, &mut log);
                            self.lqr_hold = true;
                            request = Some(Request::HandOver(Handover::Land));
                        }
                        FailsafeReason::SolverFallbacks { .. } => {
                            let h = Segment::Hold {
                                p: pos,
                                yaw: self.start_yaw,
                            };
                            self.enter(t, Phase::FailsafeHold, h, &mut log);
                            self.lqr_hold = true;
                        }
                        _ => {
                            self.enter(t, Phase::FailsafeHold, hold, &mut log);
                            request = Some(Request::HandOver(Handover::Hold));
                        }
                    }
                    self.failsafe = Some(reason.clone());
                    fired = Some(reason);
                }
            }
        }

        let seg_done = t >= self.segment.end_time();
        match self.phase {
            Phase::WaitState => {
                if fresh && super::agreement::agrees(o.estimate_offset_m) {
                    self.airborne_at_engage = -pos.z > self.cfg.airborne_height_m;
                    self.engage_hold = None;
                    self.enter(
                        t,
                        Phase::Engage,
                        Segment::Hold {
                            p: pos,
                            yaw: self.start_yaw,
                        },
                        &mut log,
                    );
                    request = Some(Request::Engage);
                }
            }
            Phase::Engage => {
                request = Some(Request::Engage);
                // Flying (or taken off by the pilot meanwhile): never idle thrust again.
                if -pos.z > self.cfg.airborne_height_m {
                    self.airborne_at_engage = true;
                }
                if o.session.active && fresh {
                    if self.airborne_at_engage && !slack {
                        let seg = self.line(t, pos, self.start, self.cfg.ramp_speed_m_s);
                        self.enter(t, Phase::Ramp, seg, &mut log);
                    } else {
                        let seg = self.takeoff(t, pos, o.load_position);
                        self.enter(t, Phase::Takeoff, seg, &mut log);
                    }
                } else {
                    // Before the autopilot obeys us, hold wherever it holds the vehicle; from
                    // the moment it reports offboard, hold that point (our commands act).
                    let p = if o.session.offboard {
                        *self.engage_hold.get_or_insert(pos)
                    } else {
                        self.engage_hold = None;
                        pos
                    };
                    self.segment = Segment::Hold {
                        p,
                        yaw: self.start_yaw,
                    };
                }
            }
            Phase::Takeoff => {
                let hop_h = HOP_HEIGHT_FRACTION * self.params.cable_length;
                if let Some(to) = self.takeoff_hop_to.filter(|_| seg_done) {
                    // Sideways only once the vehicle is really up (it may sit on the ground
                    // for a while as its thrust rises): then over to above the load.
                    if -pos.z >= HOP_AIRBORNE_FRACTION * hop_h {
                        let from = self.ref_position(t, trajectory);
                        let v = HOP_SPEED_FRACTION * self.cfg.ramp_speed_m_s;
                        self.segment = self.line(t, from, to, v);
                        self.takeoff_hop_to = None;
                    }
                } else if seg_done && self.takeoff_climb_to.is_some() {
                    // Above the load: now the vertical climb that lifts it.
                    let from = self.ref_position(t, trajectory);
                    let top = self.takeoff_climb_to.take().unwrap_or(from);
                    self.segment = self.line(t, from, top, self.cfg.climb_speed_m_s);
                } else if seg_done && !slack {
                    let from = self.ref_position(t, trajectory);
                    let seg = self.line(t, from, self.start, self.cfg.ramp_speed_m_s);
                    self.enter(t, Phase::Ramp, seg, &mut log);
                } else if seg_done && self.takeoff_hop_to.is_none() {
                    // At the top of the climb with the load still down: a cable longer
                    // than `cable_length` + `lift_m`, or a thrust short of lifting it (a
                    // heavier load or a weaker vehicle than the config's). Waiting would
                    // hover forever: after TAKEOFF_STALL_S, hold and land, saying why.
                    let since = *self.climb_done_at.get_or_insert(t);
                    if t - since >= TAKEOFF_STALL_S {
                        let reason = FailsafeReason::TakeoffStalled {
                            height_m: -pos.z,
                            top_m: -self.ref_position(t, trajectory).z,
                            seconds: t - since,
                        };
                        tracing::warn!("failsafe: {reason}");
                        let hold = Segment::Hold {
                            p: pos,
                            yaw: self.start_yaw,
                        };
                        self.enter(t, Phase::FailsafeHold, hold, &mut log);
                        request = Some(Request::HandOver(Handover::Hold));
                        self.failsafe = Some(reason.clone());
                        fired = Some(reason);
                    }
                }
            }
            Phase::Ramp => {
                // Arrived: hover `settle_s` at the first point, then start the trajectory.
                if seg_done {
                    let at = *self.arrived_at.get_or_insert(t);
                    if t - at >= self.cfg.settle_s {
                        self.enter(t, Phase::Track, Segment::Trajectory { t0: t }, &mut log);
                    }
                }
            }
            Phase::Track => {
                if let Segment::Trajectory { t0 } = self.segment {
                    if t - t0 >= self.duration_s {
                        // Come to rest along the path first (no velocity step: the paper's
                        // vehicle pitched to 26–33° here on ArduCopter, beyond Table 1's
                        // 30°), then line back to the first point.
                        let seg = if self.cfg.stop_decel_m_s2 > 0.0 {
                            self.brake(t, trajectory, self.cfg.stop_decel_m_s2)
                        } else {
                            let from = self.ref_position(t, trajectory);
                            self.line(t, from, self.start, self.cfg.ramp_speed_m_s)
                        };
                        self.enter(t, Phase::Hover, seg, &mut log);
                    }
                }
            }
            Phase::Hover if seg_done && matches!(self.segment, Segment::Brake { .. }) => {
                let from = self.ref_position(t, trajectory);
                self.segment = self.line(t, from, self.start, self.cfg.ramp_speed_m_s);
            }
            Phase::Hover => {
                if seg_done {
                    let at = *self.arrived_at.get_or_insert(t);
                    if t - at >= self.cfg.hover_s {
                        let from = self.ref_position(t, trajectory);
                        let to = Vector3::new(from.x, from.y, -self.cfg.land_height_m);
                        let seg = self.line(t, from, to, self.cfg.descent_speed_m_s);
                        self.touched_down = false;
                        self.enter(t, Phase::Lower, seg, &mut log);
                    }
                }
            }
            Phase::Lower => {
                if !self.touched_down && slack {
                    self.touched_down = true;
                    let from = self.ref_position(t, trajectory);
                    let z = (from.z + self.cfg.lower_extra_m).min(-self.cfg.land_height_m);
                    let to = Vector3::new(from.x, from.y, z);
                    self.segment = self.line(t, from, to, self.cfg.descent_speed_m_s);
                    let m = format!(
                        "load touched down at t = {t:.2} s (vehicle z = {:.2} m)",
                        pos.z
                    );
                    tracing::info!("{m}");
                    log = Some(m);
                } else if seg_done {
                    if !self.touched_down {
                        tracing::warn!(
                            "lowered to the land height without seeing the load touch down"
                        );
                    }
                    let from = self.ref_position(t, trajectory);
                    let to =
                        from + Vector3::new(self.cfg.sidestep_m[0], self.cfg.sidestep_m[1], 0.0);
                    let seg = self.line(t, from, to, self.cfg.ramp_speed_m_s);
                    self.enter(t, Phase::Sidestep, seg, &mut log);
                }
            }
            Phase::Sidestep => {
                if seg_done {
                    let from = self.ref_position(t, trajectory);
                    let to = Vector3::new(from.x, from.y, -self.cfg.land_height_m);
                    let seg = self.line(t, from, to, self.cfg.descent_speed_m_s);
                    self.enter(t, Phase::Land, seg, &mut log);
                }
            }
            Phase::Land => {
                if seg_done {
                    self.enter(t, Phase::Handover, self.segment, &mut log);
                    request = Some(Request::HandOver(Handover::Land));
                }
            }
            Phase::Stop => {
                if seg_done {
                    let at = *self.arrived_at.get_or_insert(t);
                    if t - at >= self.cfg.shutdown_settle_s {
                        let seg = Segment::Hold {
                            p: self.ref_position(t, trajectory),
                            yaw: self.start_yaw,
                        };
                        self.enter(t, Phase::Handover, seg, &mut log);
                        request = Some(Request::HandOver(self.cfg.on_shutdown));
                    }
                }
            }
            Phase::FailsafeHold if self.shutdown => {
                // A failsafe during the Ctrl-C stop: its hold was requested; hand over to
                // the shutdown mode now rather than wait to land.
                self.enter(t, Phase::Handover, self.segment, &mut log);
                request = Some(Request::HandOver(self.cfg.on_shutdown));
            }
            Phase::FailsafeHold => {
                if t - self.since >= self.cfg.failsafe_hold_s {
                    self.enter(t, Phase::FailsafeLand, self.segment, &mut log);
                    request = Some(Request::HandOver(Handover::Land));
                }
            }
            Phase::Handover | Phase::FailsafeLand => {
                if o.session.handed_over {
                    self.enter(t, Phase::Done, self.segment, &mut log);
                }
            }
            Phase::Done => {}
        }
        let control = match self.phase {
            Phase::Done => ControlSource::Stop,
            Phase::WaitState => ControlSource::Idle,
            Phase::Engage if self.airborne_at_engage => ControlSource::Primary,
            Phase::Engage => ControlSource::Idle,
            Phase::FailsafeHold | Phase::FailsafeLand | Phase::Handover
                if o.session.handed_over =>
            {
                ControlSource::Stop
            }
            _ if self.lqr_hold => ControlSource::Lqr,
            _ => ControlSource::Primary,
        };
        let integrate = matches!(
            self.phase,
            Phase::Ramp
                | Phase::Track
                | Phase::Hover
                | Phase::Lower
                | Phase::Sidestep
                | Phase::Land
                | Phase::Stop
        );
        Step {
            phase: self.phase,
            segment: self.segment,
            control,
            request,
            integrate,
            slack,
            failsafe: fired,
            log,
        }
    }
}
