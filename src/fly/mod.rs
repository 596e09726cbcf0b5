//! `slung fly`: offboard control of a real (or simulated) PX4/ArduPilot vehicle carrying a
//! slung load — the desktop controller of the paper's section 5, over MAVLink. Composes
//! `model`, `mpc`, `estimator` and `link`.
//!
//! Pure pieces, time as input: [`sequencer`] (phases of the flight), [`failsafe`] (the
//! rules), [`output`] (clamp, NaN
//! refusal, newtons → normalised thrust), [`clock`] (sample stamps onto the ground clock),
//! [`rejects`] (sender allow-lists and rejection counters), [`intake`] (what the estimator
//! takes from each message), [`config`] (`[fly]` settings), [`settings`] (the whole
//! configuration fly runs with), [`timebase`] (fly's clock: wall, the vehicle's, or
//! lockstep), [`trigger`] (ticks on sample arrival, `tick_on = "sample"`), [`realtime`]
//! (`--realtime` scheduling). The control thread is [`control`]; the thin async adapter that moves packets
//! is [`run`].
//!
//! Units are SI. Frames: NED inertial (z down, height = −z), FRD body.
//!
//! # Real-vehicle quick start
//!
//! Mocap conventions: each body arrives as `ATT_POS_MOCAP` (position NED [m], quaternion
//! w, x, y, z rotating FRD body vectors into NED), told apart by the sender's ids: system
//! 200, component 1 = vehicle, 2 = load (`[fly] mocap_system_id`, `vehicle_component_id`,
//! `load_component_id`). `ODOMETRY` / `VISION_POSITION_ESTIMATE` from the mocap system id
//! are accepted for the vehicle. The mocap's `time_usec` dates each sample (mapped onto the
//! ground clock by the smallest arrival − stamp offset); mocap may come on the vehicle link
//! or on `--mocap ADDR`.
//!
//! **PX4** (`slung fly --connect udpin:0.0.0.0:14540 --mocap udpin:0.0.0.0:14550
//! --forward-mocap --record run.tlog`): set `COM_OF_LOSS_T` (offboard-loss timeout, e.g.
//! 0.5 s) and `COM_OBL_RC_ACT` (its action, e.g. land), `EKF2_EV_CTRL` = 15 with
//! `EKF2_HGT_REF` = vision so EKF2 fuses the forwarded mocap ODOMETRY, and a thrust curve
//! consistent with `[fly.thrust]` (`MPC_THR_HOVER` ≈ 0.79 for the default linear 14 N
//! model). slung streams setpoints for ≥ 1 s, then requests OFFBOARD (retrying
//! TEMPORARILY_REJECTED), and only with `--arm` sends the arm command; otherwise the pilot
//! arms with the RC or QGroundControl.
//!
//! **ArduPilot** (Copter): set `GUID_OPTIONS` bit 3 (value 8, "thrust as thrust"); without
//! it slung refuses GUIDED_NOGPS, because ArduPilot would read the thrust as a climb rate.
//! `GUID_TIMEOUT` (the setpoint-loss timeout) is read and reported at engage (a warning
//! above 1 s). The hold is BRAKE (`[fly.session] ardupilot_hold = "brake"`, the default),
//! which holds without RC; LOITER's climb rate is the RC throttle (`"loiter"` only with an
//! RC in the loop). BRAKE needs a position estimate (GPS, or the EKF fed from mocap:
//! `VISO_TYPE`, `EK3_SRC1_*` = external nav); refused, it falls back to LAND.
//!
//! Safety behaviour: never arms without `--arm`; every command is clamped to Table 1 and a
//! NaN is refused before the wire; stale mocap (`mocap_max_age_s`) → autopilot hold, then
//! land after `failsafe_hold_s`; no heartbeat for `session.link_timeout_s` → autopilot
//! land requested (the autopilot's own `COM_OF_LOSS_T`/`GUID_TIMEOUT` backs it up);
//! `max_consecutive_fallbacks` solver fallbacks → LQR hold, then land; outside the
//! geofence (Table 1 z, `geofence_x_m`/`geofence_y_m`) → hold, then land; Ctrl-C → the
//! `on_shutdown` mode (hold by default), confirmed by the autopilot before the stream
//! stops; a pilot taking over (mode change) ends offboard control at once. With
//! `--forward-mocap`, the pose goes on to the autopilot after any hand-over of an armed
//! vehicle (its hold or landing may fly on it) until it disarms ([`forwarding`]).
//!
//! Security (issue 8): with a signing key (`--signing-key-file`, `SLUNG_SIGNING_KEY` or
//! `[signing] key_file`) both links sign every frame and refuse unsigned (except
//! RADIO_STATUS), forged and replayed ones; vehicle state is taken only from the discovered
//! autopilot, mocap only from the mocap ids, both only from the link's pinned address
//! ([`rejects`]); every refusal is counted by reason in [`run::FlyReport::rejected`] and
//! logged at a rate limit.

pub mod agreement;
pub mod clock;
pub mod config;
pub mod control;
pub mod failsafe;
pub mod forwarding;
pub mod intake;
pub mod output;
pub mod realtime;
pub mod record;
pub mod rejects;
pub mod report;
pub mod run;
pub mod sequencer;
pub mod settings;
pub mod timebase;
pub mod trigger;

pub use crate::mpc::ZIntegrator;
pub use config::{FlyConfig, ZIntegratorConfig};
pub use failsafe::{FailsafeInput, FailsafeReason, Failsafes};
pub use output::{to_setpoint, OutputError};
pub use sequencer::{
    cable_slack, controller_state, ControlSource, Observation, Phase, PhaseReference, Request,
    Segment, Sequencer, SessionView, Step,
};
