//! What `slung fly` takes and gives: its options ([`FlyOptions`]: the command line and the
//! objects built from it), its report ([`FlyReport`]) and its errors ([`FlyError`]). The
//! task adapter that uses them is [`super::run`].
//!
//! Units SI; times in seconds since the start of `run`; frames NED/FRD.

use super::forwarding::Forwarded;
use super::rejects::Rejections;
use super::sequencer::Phase;
use crate::link::conn::{LinkError, LinkStats};
use crate::link::signing::SigningConfig;
use crate::metrics::{Latency, Tick};
use crate::mpc::{Controller, Reference};
use crate::validate::ConfigError;
use std::future::Future;
use std::path::PathBuf;
use std::pin::Pin;
use thiserror::Error;

/// The run's options (command line) and the objects built from them.
pub struct FlyOptions {
    /// Vehicle link address (`udpin:0.0.0.0:14540`, `udpout:…`, `tcpout:…`, `serial:…`).
    pub connect: String,
    /// Optional separate mocap link.
    pub mocap: Option<String>,
    /// Arm the vehicle (never without it).
    pub arm: bool,
    /// How long the trajectory is flown [s].
    pub duration_s: f64,
    /// Record every packet in and out to this tlog.
    pub record: Option<PathBuf>,
    /// Forward the vehicle's mocap pose to the autopilot as ODOMETRY.
    pub forward_mocap: bool,
    /// Print the status line on stderr.
    pub status_line: bool,
    /// The controller (MPC or LQR).
    pub controller: Box<dyn Controller>,
    /// The LQR used by the solver failsafe.
    pub lqr: Box<dyn Controller>,
    /// The trajectory.
    pub trajectory: Box<dyn Reference>,
    /// Told the vehicle link's local address once it is bound (e.g. `udpin:127.0.0.1:0`
    /// for a SITL that is started next and sends to it).
    pub bound: Option<tokio::sync::oneshot::Sender<Option<std::net::SocketAddr>>>,
    /// MAVLink 2 signing of the vehicle and mocap links (`--signing-key-file`); `None`:
    /// unsigned, and unsigned frames accepted.
    pub signing: Option<SigningConfig>,
    /// Lockstep with `slung sitl --lockstep` (see [`crate::link::lockstep`]): fly's clock
    /// is the SITL's plant time. Never for a real vehicle.
    pub lockstep: bool,
    /// Raise the control thread to SCHED_FIFO ([`super::realtime`]) where the OS permits.
    pub realtime: bool,
    /// A second stop (the CLI: a second Ctrl-C): ends the forwarding of the mocap after the
    /// hand-over at once ([`super::forwarding`]). `None`: only a disarm, a lost link or
    /// `forward_after_handover_s` end it.
    pub stop_forwarding: Option<Pin<Box<dyn Future<Output = ()> + Send>>>,
}

/// What a run did.
#[derive(Debug, Clone)]
pub struct FlyReport {
    /// Phase changes (time [s], phase).
    pub phases: Vec<(f64, Phase)>,
    /// The failsafe that fired, in words.
    pub failsafe: Option<String>,
    /// The session's final state, in words.
    pub session: String,
    /// Session events in words, in order.
    pub events: Vec<String>,
    /// Setpoints sent.
    pub setpoints_sent: u64,
    /// Commands refused by the output path (NaN) or with no state to act on.
    pub commands_refused: u64,
    /// Control ticks that started later than their slot.
    pub overruns: u64,
    /// Control ticks flown on each body's own track because the coupled model's prediction
    /// from the samples was not finite ([`crate::estimator::Estimate::model_fallback`]).
    pub model_fallback_ticks: u64,
    /// Controller ticks whose command was solved ahead and corrected to the tick's sample
    /// (`[fly] solve_ahead`); the others solved after their sample.
    pub ahead_ticks: u64,
    /// Per control tick while the controller flew (Primary or LQR).
    pub ticks: Vec<Tick>,
    /// Phase of each tick in `ticks`.
    pub tick_phases: Vec<Phase>,
    /// Vehicle link counters at the end.
    pub link: LinkStats,
    /// Mocap link counters at the end (with `--mocap`).
    pub mocap_link: Option<LinkStats>,
    /// Messages refused by the allow-lists, the field checks and signing, by reason.
    pub rejected: Rejections,
    /// Records written to the tlog.
    pub tlog_records: Option<u64>,
    /// Records not written because the tlog's queue was full (a disk slower than the link;
    /// never in lockstep, where the recording waits for room).
    pub tlog_dropped: u64,
    /// The estimator's counters at the end: samples accepted and rejected, by body and
    /// reason.
    pub estimator: crate::estimator::Stats,
    /// The command latency over the setpoints sent (`None` before the first).
    pub latency: Option<Latency>,
    /// With [`FlyOptions::realtime`]: whether the control thread ran under SCHED_FIFO, or
    /// why not.
    pub realtime: Option<Result<(), String>>,
    /// With `--forward-mocap`: the forwarding after the hand-over, if it went on.
    pub forwarded: Option<Forwarded>,
    /// The autopilot's TIMESYNC requests answered (PX4 sends 10 a second of its clock and
    /// dates the forwarded poses by the answers; none in lockstep) [-].
    pub timesyncs_answered: u64,
    /// With `[fly.offset_free]` on: the disturbance estimate at the last controller tick
    /// (d_F NED, d_L north/east) [m/s²].
    pub disturbance: Option<crate::mpc::offset_free::Disturbance>,
}

/// Why `fly` could not run.
#[derive(Debug, Error)]
pub enum FlyError {
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error("vehicle link: {0}")]
    Link(#[from] LinkError),
    #[error("cannot create {path}: {source}")]
    Record {
        path: String,
        source: std::io::Error,
    },
    #[error("control thread: {0}")]
    Thread(String),
}
