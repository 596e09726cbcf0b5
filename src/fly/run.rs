//! The task adapter of `slung fly` (mini-redis style: `run(settings, options, shutdown)`).
//! It only moves data between the sockets and the pure pieces:
//!
//! - one reader task per link (vehicle link, optional mocap link): receive, record to the
//!   tlog, hand the frame to the I/O loop;
//! - the I/O loop (async): decodes, feeds the [`Session`] and the estimator, sends what the
//!   session and the control thread produce, NAMED_VALUE_FLOAT telemetry at
//!   `telemetry_rate_hz`, the status line at `status_rate_hz`, ODOMETRY forwarding;
//! - the control thread (a dedicated OS thread, never an async task): every 1/80 s it takes
//!   the estimate, steps the [`Sequencer`], runs the controller (the MPC solve), the z
//!   integrator and the output path, and queues the setpoint. A slow solve delays only this
//!   thread: heartbeats and packet reading go on.
//!
//! Shutdown (Ctrl-C): in flight, the control thread first brings the vehicle to rest under
//! its own controller (the sequencer's [`Phase::Stop`], a few seconds at most), then hands
//! it to the `on_shutdown` mode and keeps streaming until the autopilot confirms it (or
//! `shutdown_timeout_s` passes); only then does the stream stop.
//!
//! Time: seconds since the start of `run` on the monotonic clock, read only here, in whole
//! microseconds (so the tick time recorded in the tlog's tick record, see
//! [`super::record`], is bit-identical to the one the controller used).

use super::config::FlyConfig;
use super::intake::{Router, Taken};
use super::integrator::ZIntegrator;
use super::output::to_setpoint;
use super::rejects::{Reject, Rejections};
use super::sequencer::{
    controller_state, ControlSource, Observation, Phase, Request, Sequencer, SessionView,
};
use crate::config::{Config, LoadError};
use crate::estimator::{Estimator, EstimatorConfig};
use crate::link::conn::{Link, LinkError, LinkOptions, LinkStats, PinPolicy, Received};
use crate::link::messages::{self, Inbound, PoseOut, RateThrustCommand};
use crate::link::reject::RejectLog;
use crate::link::session::{Session, SessionEvent, SessionOptions, SessionState};
use crate::link::signing::SigningConfig;
use crate::link::tlog::{unix_time_us_now, TlogRecorder, TlogSink};
use crate::link::MavMessage;
use crate::model::{self, idx, Input};
use crate::mpc::{Controller, Fallback, Reference};
use crate::sim::metrics::Tick;
use crate::validate::ConfigError;
use std::future::Future;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use thiserror::Error;
use tokio::sync::mpsc;

/// Everything `fly` is configured with.
#[derive(Debug, Clone, Default)]
pub struct FlySettings {
    /// Model, limits, controller, references.
    pub config: Config,
    /// `[fly]`.
    pub fly: FlyConfig,
    /// `[estimator]`.
    pub estimator: EstimatorConfig,
}

impl FlySettings {
    /// Load a TOML file holding the sections of [`Config`] plus `[fly]` and `[estimator]`
    /// (each optional, unknown keys rejected), or the defaults; validated either way.
    pub fn load(path: Option<&std::path::Path>) -> Result<FlySettings, LoadError> {
        let Some(path) = path else {
            let s = FlySettings::default();
            s.validate().map_err(|source| LoadError::Invalid {
                path: "<defaults>".into(),
                source,
            })?;
            return Ok(s);
        };
        let name = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| LoadError::Io {
            path: name.clone(),
            source,
        })?;
        Self::from_toml_str(&text, &name)
    }

    /// Parse and validate TOML text; `name` labels error messages. `[fly]` and
    /// `[estimator]` are sections of the one [`Config`].
    pub fn from_toml_str(text: &str, name: &str) -> Result<FlySettings, LoadError> {
        let config = Config::from_toml_str(text, name)?;
        let s = FlySettings {
            fly: config.fly.clone(),
            estimator: config.estimator.clone(),
            config,
        };
        s.validate().map_err(|source| LoadError::Invalid {
            path: name.to_string(),
            source,
        })?;
        Ok(s)
    }

    /// Validate every section.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.config.validate()?;
        self.fly
            .validate("fly", &self.config.model, &self.config.limits)?;
        self.estimator.validate("estimator")
    }
}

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
    /// The estimator's counters at the end: samples accepted and rejected, by body and
    /// reason.
    pub estimator: crate::estimator::Stats,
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

/// From the control thread to the I/O loop.
enum ToIo {
    Setpoint(f64, RateThrustCommand),
    Request(Request),
    Telemetry(Telemetry),
    /// Write this message to the tlog only (tick record, reference), stamped with this
    /// time [s]: not sent.
    Record(f64, Box<MavMessage>),
    /// Write this text to the tlog only (a failsafe and its reason), as STATUSTEXT.
    Text(f64, String),
    Done(Box<ControlOutcome>),
}

#[derive(Debug, Clone, Copy, Default)]
struct Telemetry {
    phase: Option<Phase>,
    swing_deg: f64,
    solve_ms: f64,
    track_err_m: f64,
    fallback: bool,
}

struct ControlOutcome {
    phases: Vec<(f64, Phase)>,
    failsafe: Option<String>,
    refused: u64,
    overruns: u64,
    ticks: Vec<Tick>,
    tick_phases: Vec<Phase>,
}

/// What the I/O loop shares with the control thread.
#[derive(Debug, Clone, Copy, Default)]
struct SharedView {
    session: SessionView,
    shutdown: bool,
}

fn now_s(t0: Instant) -> f64 {
    t0.elapsed().as_micros() as f64 * 1e-6
}

/// Fly until the sequence ends (or a failsafe ends it), or until `shutdown` completes, in
/// which case the vehicle is handed to the `on_shutdown` mode first.
pub async fn run(
    settings: FlySettings,
    opts: FlyOptions,
    shutdown: impl Future<Output = ()>,
) -> Result<FlyReport, FlyError> {
    settings.validate()?;
    let t0 = Instant::now();
    // The tlog's clock: Unix µs at t0 plus fly's own clock, so that replay recovers every
    // arrival and tick time bit for bit (`(stamp − origin) µs · 1e-6 s`).
    let unix_t0 = unix_time_us_now();
    let stamp = move |t: f64| unix_t0 + (t * 1e6).round().max(0.0) as u64;
    let fly = settings.fly.clone();
    let link_opts = LinkOptions {
        pin: PinPolicy::FirstAutopilotHeartbeat,
        drop_unpinned: false,
        signing: opts.signing.clone(),
    };
    let link = Arc::new(Link::open_with(&opts.connect, link_opts.clone()).await?);
    let mocap_link = match &opts.mocap {
        Some(a) => Some(Arc::new(
            Link::open_with(
                a,
                LinkOptions {
                    pin: PinPolicy::FirstFrame,
                    ..link_opts.clone()
                },
            )
            .await?,
        )),
        None => None,
    };
    if let Some(tx) = opts.bound {
        let _ = tx.send(link.local_addr());
    }
    let recorder = match &opts.record {
        Some(p) => Some(TlogRecorder::create(p).map_err(|source| FlyError::Record {
            path: p.display().to_string(),
            source,
        })?),
        None => None,
    };
    let sink = recorder.as_ref().map(|r| r.sink());
    if let Some(s) = &sink {
        // The trajectory flown, for replay (recorded only).
        let spec = format!(
            "{}{}",
            super::record::TRAJECTORY_PREFIX,
            opts.trajectory.spec()
        );
        let sev = mavlink::dialects::ardupilotmega::MavSeverity::MAV_SEVERITY_INFO;
        record_texts(
            s,
            stamp(0.0),
            &fly,
            super::record::TRAJECTORY_TEXT_ID,
            sev,
            &spec,
        );
    }
    tracing::info!(
        "fly: listening on {} ({}), trajectory {}, duration {} s, arm {}",
        opts.connect,
        link.local_addr()
            .map(|a| a.to_string())
            .unwrap_or_else(|| "-".into()),
        opts.trajectory.name(),
        opts.duration_s,
        opts.arm
    );

    // Readers.
    let (rx_tx, mut rx_rx) = mpsc::channel::<(bool, Received)>(4096);
    let mut readers = Vec::new();
    for (is_mocap_link, l) in [(false, Some(link.clone())), (true, mocap_link.clone())] {
        let Some(l) = l else { continue };
        let tx = rx_tx.clone();
        readers.push(tokio::spawn(async move {
            loop {
                match l.recv().await {
                    Ok(r) => {
                        // Recorded by the I/O loop, stamped with the arrival time it uses.
                        if tx.send((is_mocap_link, r)).await.is_err() {
                            break;
                        }
                    }
                    Err(e) => {
                        tracing::error!("link {}: {e}", l.name());
                        break;
                    }
                }
            }
        }));
    }
    drop(rx_tx);

    // Estimator shared with the control thread.
    let estimator = Arc::new(Mutex::new(Estimator::new(
        settings.estimator.clone(),
        settings.config.model,
    )?));
    let shared = Arc::new(Mutex::new(SharedView::default()));
    let (ctl_tx, mut ctl_rx) = mpsc::unbounded_channel::<ToIo>();
    let control = {
        let estimator = estimator.clone();
        let shared = shared.clone();
        let settings = settings.clone();
        let duration = opts.duration_s;
        let controller = opts.controller;
        let lqr = opts.lqr;
        let trajectory = opts.trajectory;
        std::thread::Builder::new()
            .name("fly-control".into())
            .spawn(move || {
                control_loop(
                    t0, settings, duration, controller, lqr, trajectory, estimator, shared, ctl_tx,
                )
            })
            .map_err(|e| FlyError::Thread(e.to_string()))?
    };

    let mut session = Session::new(
        fly.session.clone(),
        SessionOptions {
            arm: opts.arm,
            hover_thrust: fly
                .thrust
                .normalise(settings.config.model.hover_thrust())
                .ok(),
        },
        now_s(t0),
    );
    let (gs, gc) = (fly.session.gcs_system_id, fly.session.gcs_component_id);
    let send = |msg: MavMessage, link: Arc<Link>, sink: Option<TlogSink>| async move {
        match link.send(gs, gc, &msg).await {
            Ok(bytes) => {
                if let Some(s) = &sink {
                    s.record(stamp(now_s(t0)), &bytes);
                }
                true
            }
            Err(LinkError::NoPeer(_)) => false,
            Err(e) => {
                tracing::warn!("send: {e}");
                false
            }
        }
    };

    // What the estimator takes from each message: allow-lists, routing, the mocap and
    // autopilot clocks.
    let mut intake = Router::new(&fly);
    // Allow-lists (see `super::rejects`): what was refused, and its rate-limited log.
    let mut rejects = Rejections::default();
    // Systems other than the autopilot seen on the vehicle link (at most 256 ids).
    let mut other_systems = std::collections::BTreeSet::<u8>::new();
    let mut reject_log = RejectLog::default();
    let mut events = Vec::new();
    let mut setpoints_sent = 0u64;
    let mut telemetry = Telemetry::default();
    let mut next_telemetry = 0.0;
    let mut next_status = 0.0;
    let mut shutdown_seen = false;
    let mut outcome: Option<ControlOutcome> = None;
    let mut tick = tokio::time::interval(Duration::from_millis(10));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    tokio::pin!(shutdown);

    loop {
        tokio::select! {
            _ = &mut shutdown, if !shutdown_seen => {
                shutdown_seen = true;
                if fly.stop_decel_m_s2 > 0.0 {
                    tracing::warn!(
                        "shutdown requested: stopping at {} m/s², holding {} s, then handing the vehicle to {:?}",
                        fly.stop_decel_m_s2, fly.shutdown_settle_s, fly.on_shutdown
                    );
                } else {
                    tracing::warn!("shutdown requested: handing the vehicle to {:?}", fly.on_shutdown);
                }
                shared.lock().map(|mut s| s.shutdown = true).ok();
            }
            Some((from_mocap_link, r)) = rx_rx.recv() => {
                let t = now_s(t0);
                if !r.from_peer {
                    // Counted and logged, not recorded: the tlog holds what fly took in
                    // (so that replay feeds its estimator exactly the same samples).
                    rejects.count(Reject::Unpinned);
                    continue;
                }
                if let Some(s) = &sink {
                    s.record(stamp(t), &r.raw);
                }
                let inbound = match messages::decode(&r.header, &r.msg) {
                    Ok(Some(i)) => i,
                    Ok(None) => continue,
                    Err(e) => {
                        tracing::debug!("dropped: {e}");
                        rejects.count(Reject::InvalidFields);
                        continue;
                    }
                };
                let sysid = r.header.system_id as u8;
                match intake.take(t, sysid, &inbound, session.target().map(|x| x.system)) {
                    Ok(Some(taken)) => {
                        if let Ok(mut e) = estimator.lock() {
                            taken.apply(&mut e);
                        }
                        if let (Taken::Vehicle(_), Inbound::Mocap(m)) = (&taken, &inbound) {
                            if opts.forward_mocap && session.target().is_some() {
                                let pose = PoseOut {
                                    time_usec: m.time_usec,
                                    position_ned: m.position_ned,
                                    q: m.q,
                                    velocity_ned: None,
                                    reset_counter: 0,
                                };
                                if let Ok(msg) = messages::odometry(&pose) {
                                    send(msg, link.clone(), sink.clone()).await;
                                }
                            }
                        }
                    }
                    Ok(None) => {}
                    Err(why) => {
                        rejects.count(why);
                        if why == Reject::VehicleSender && other_systems.insert(sysid) {
                            tracing::info!(
                                "fly: system {sysid} (component {}) also talks on the vehicle link (routed traffic: a payload, a GCS); its messages are ignored and counted",
                                r.header.component_id
                            );
                        }
                        continue;
                    }
                }
                if !from_mocap_link {
                    session.handle_from(t, sysid, &inbound);
                }
            }
            msg = ctl_rx.recv() => {
                let t = now_s(t0);
                match msg {
                    Some(ToIo::Setpoint(ts, sp)) => {
                        if let Some(target) = session.target() {
                            let ms = (ts * 1e3) as u32;
                            if send(sp.to_message(target, ms), link.clone(), sink.clone()).await {
                                setpoints_sent += 1;
                                session.note_setpoint_sent(t);
                            }
                        }
                    }
                    Some(ToIo::Request(Request::Engage)) => session.engage(t),
                    Some(ToIo::Request(Request::HandOver(h))) => session.hand_over(t, h),
                    Some(ToIo::Telemetry(tm)) => telemetry = tm,
                    Some(ToIo::Record(tr, m)) => {
                        if let Some(s) = &sink {
                            let h = crate::link::MavHeader {
                                system_id: gs as u32,
                                component_id: gc,
                                sequence: 0,
                            };
                            s.record(stamp(tr), &crate::link::frame::encode_v2(&h, &m));
                        }
                    }
                    Some(ToIo::Text(tr, text)) => {
                        if let Some(s) = &sink {
                            let sev = mavlink::dialects::ardupilotmega::MavSeverity::MAV_SEVERITY_WARNING;
                            record_texts(s, stamp(tr), &fly, super::record::FAILSAFE_TEXT_ID, sev, &text);
                        }
                    }
                    Some(ToIo::Done(o)) => {
                        outcome = Some(*o);
                        break;
                    }
                    None => break,
                }
            }
            _ = tick.tick() => {
                let t = now_s(t0);
                let stats: Vec<LinkStats> = std::iter::once(&link)
                    .chain(mocap_link.as_ref())
                    .map(|l| l.stats())
                    .collect();
                // Samples the estimator refused, per body and reason (a load starved by
                // one check shows here long before the stale-mocap failsafe).
                let est_stats = estimator.lock().map(|e| e.stats()).ok();
                let samples = est_stats
                    .iter()
                    .flat_map(|st| st.vehicle.rejections(false).into_iter().chain(st.load.rejections(true)));
                for (reason, n) in rejects
                    .with_links(&stats)
                    .warned()
                    .chain(link_rejections(&stats))
                    .chain(samples)
                {
                    if let Some(line) = reject_log.update(reason, n, t) {
                        tracing::warn!("fly: {line}");
                    }
                }
                for m in session.poll(t) {
                    send(m, link.clone(), sink.clone()).await;
                }
                for e in session.take_events() {
                    let s = match &e {
                        SessionEvent::Discovered { autopilot, target } => format!(
                            "discovered {autopilot:?} autopilot, system {} component {}",
                            target.system, target.component
                        ),
                        SessionEvent::Info(s) => s.clone(),
                        SessionEvent::Warning(s) => format!("warning: {s}"),
                        SessionEvent::LinkLost { silent_s } => {
                            format!("link lost: no heartbeat for {silent_s:.2} s")
                        }
                        SessionEvent::LinkRestored => "link restored".into(),
                        SessionEvent::Failed(s) => format!("session failed: {s}"),
                    };
                    if matches!(
                        e,
                        SessionEvent::Failed(_)
                            | SessionEvent::LinkLost { .. }
                            | SessionEvent::Warning(_)
                    ) {
                        tracing::warn!("{s}");
                    } else {
                        tracing::info!("{s}");
                    }
                    events.push(s);
                }
                let view = SessionView {
                    active: session.is_active(),
                    offboard: session.in_offboard(),
                    handed_over: matches!(session.state(), SessionState::HandedOver(_)),
                    lost: matches!(
                        session.state(),
                        SessionState::LostControl(_) | SessionState::Failed(_)
                    ),
                    heartbeat_age_s: if session.target().is_some() {
                        session.heartbeat_age(t)
                    } else {
                        0.0
                    },
                    link_timeout_s: fly.session.link_timeout_s,
                };
                if let Ok(mut s) = shared.lock() {
                    s.session = view;
                }
                if t >= next_telemetry && session.target().is_some() {
                    next_telemetry = t + 1.0 / fly.telemetry_rate_hz;
                    let ms = (t * 1e3) as u32;
                    for (name, v) in [
                        ("swing_deg", telemetry.swing_deg),
                        ("solve_ms", telemetry.solve_ms),
                        ("track_err", telemetry.track_err_m),
                    ] {
                        if let Ok(m) = messages::named_value_float(ms, name, v) {
                            send(m, link.clone(), sink.clone()).await;
                        }
                    }
                }
                if opts.status_line && t >= next_status {
                    next_status = t + 1.0 / fly.status_rate_hz;
                    let st = link.stats();
                    eprintln!(
                        "t {:6.1} s | {:<13} | {:<12} | {} | err {:5.3} m | swing {:4.1} deg | solve {:5.2} ms{} | link hb {:.1} s, rx {} tx {}",
                        t,
                        telemetry.phase.map(|p| p.as_str()).unwrap_or("-"),
                        session.mode_name(),
                        if session.armed() { "ARMED   " } else { "disarmed" },
                        telemetry.track_err_m,
                        telemetry.swing_deg,
                        telemetry.solve_ms,
                        if telemetry.fallback { " FB" } else { "" },
                        session.heartbeat_age(t),
                        st.rx_ok,
                        st.tx,
                    );
                }
            }
        }
    }

    // The controller is done (sequence ended, or handed over after shutdown).
    let t = now_s(t0);
    for m in session.poll(t) {
        send(m, link.clone(), sink.clone()).await;
    }
    let joined = tokio::task::spawn_blocking(move || control.join())
        .await
        .map_err(|e| FlyError::Thread(e.to_string()))?;
    if joined.is_err() {
        return Err(FlyError::Thread("the control thread panicked".into()));
    }
    // Stop the readers and wait until they are gone: they hold tlog sinks, and the recorder
    // finishes only when every sink is dropped.
    for r in &readers {
        r.abort();
    }
    for r in readers {
        let _ = r.await;
    }
    let outcome = outcome.unwrap_or(ControlOutcome {
        phases: Vec::new(),
        failsafe: None,
        refused: 0,
        overruns: 0,
        ticks: Vec::new(),
        tick_phases: Vec::new(),
    });
    drop(sink);
    let tlog_records = match recorder {
        Some(r) => Some(
            tokio::task::spawn_blocking(move || r.finish())
                .await
                .map_err(|e| FlyError::Thread(e.to_string()))?
                .map_err(|source| FlyError::Record {
                    path: opts
                        .record
                        .as_ref()
                        .map(|p| p.display().to_string())
                        .unwrap_or_default(),
                    source,
                })?,
        ),
        None => None,
    };
    Ok(FlyReport {
        phases: outcome.phases,
        failsafe: outcome.failsafe,
        session: format!("{:?}", session.state()),
        events,
        setpoints_sent,
        commands_refused: outcome.refused,
        overruns: outcome.overruns,
        ticks: outcome.ticks,
        tick_phases: outcome.tick_phases,
        link: link.stats(),
        mocap_link: mocap_link.as_ref().map(|l| l.stats()),
        rejected: rejects.with_links(
            &std::iter::once(&link)
                .chain(mocap_link.as_ref())
                .map(|l| l.stats())
                .collect::<Vec<_>>(),
        ),
        tlog_records,
        estimator: estimator.lock().map(|e| e.stats()).unwrap_or_default(),
    })
}

/// Record `text` as STATUSTEXT chunks from fly's GCS ids (tlog only, never sent).
fn record_texts(
    sink: &TlogSink,
    stamp_us: u64,
    fly: &FlyConfig,
    id: u16,
    sev: mavlink::dialects::ardupilotmega::MavSeverity,
    text: &str,
) {
    let h = crate::link::MavHeader {
        system_id: fly.session.gcs_system_id as u32,
        component_id: fly.session.gcs_component_id,
        sequence: 0,
    };
    for m in super::record::text_messages(id, sev, text) {
        sink.record(stamp_us, &crate::link::frame::encode_v2(&h, &m));
    }
}

/// The links' framing rejections summed over `stats`, by reason (for the rate-limited log).
fn link_rejections(stats: &[LinkStats]) -> [(&'static str, u64); 7] {
    let sum = |f: fn(&LinkStats) -> u64| stats.iter().map(f).sum::<u64>();
    [
        ("frame with a bad CRC", sum(|s| s.bad_crc)),
        ("truncated frame", sum(|s| s.truncated)),
        ("frame with an unknown message id", sum(|s| s.unknown_msg)),
        ("frame with an undecodable payload", sum(|s| s.parse_errors)),
        ("oversize datagram", sum(|s| s.oversize)),
        ("frame with unsupported flags", sum(|s| s.bad_flags)),
        (
            "bytes of garbage (no MAVLink start marker)",
            sum(|s| s.garbage_bytes),
        ),
    ]
}

/// The control thread: one tick per 1/update_rate, pure pieces only, time from `t0`.
#[allow(clippy::too_many_arguments)]
fn control_loop(
    t0: Instant,
    settings: FlySettings,
    duration_s: f64,
    mut controller: Box<dyn Controller>,
    mut lqr: Box<dyn Controller>,
    trajectory: Box<dyn Reference>,
    estimator: Arc<Mutex<Estimator>>,
    shared: Arc<Mutex<SharedView>>,
    tx: mpsc::UnboundedSender<ToIo>,
) {
    let cfg = &settings.config;
    let fly = &settings.fly;
    let p = cfg.model;
    let limits = cfg.limits;
    let period = cfg.controller.tick_s();
    let mut seq = Sequencer::new(fly.clone(), p, limits, trajectory.as_ref(), duration_s);
    let mut zi = ZIntegrator::new();
    let mut next = now_s(t0);
    let mut last_fallback = false;
    let mut shutdown_at: Option<f64> = None;
    let mut handover_at: Option<f64> = None;
    // The report's per-tick buffers, sized for the planned flight (the trajectory plus a
    // minute of take-off, hover and landing; at most an hour), so that the 80 Hz loop does
    // not reallocate and copy them while flying.
    let planned = ((duration_s.clamp(0.0, 3600.0) + 60.0) / period).ceil() as usize;
    let mut out = ControlOutcome {
        phases: vec![(next, seq.phase())],
        failsafe: None,
        refused: 0,
        overruns: 0,
        ticks: Vec::with_capacity(planned),
        tick_phases: Vec::with_capacity(planned),
    };
    let mut last_t = next;
    let mut n_ticks = 0u64;
    loop {
        if tx.is_closed() {
            // The I/O loop is gone (the `run` future was dropped): nothing can reach the
            // vehicle any more, so stop rather than compute for no one.
            break;
        }
        let now = now_s(t0);
        if next > now {
            std::thread::sleep(Duration::from_secs_f64(next - now));
        }
        let t = now_s(t0);
        next += period;
        if next < t {
            // Late (a slow solve, a busy machine): the next ticks run at once until the
            // schedule is caught up, so the rate holds; more than two periods behind, the
            // schedule restarts from now (no burst).
            out.overruns += 1;
            if next < t - 2.0 * period {
                next = t;
            }
        }
        let dt = (t - last_t).clamp(0.0, 0.1);
        last_t = t;
        let view = shared.lock().map(|s| *s).unwrap_or_default();
        if view.shutdown && shutdown_at.is_none() {
            shutdown_at = Some(t);
            if let Some(r) = seq.shutdown(t, trajectory.as_ref()) {
                let _ = tx.send(ToIo::Request(r));
            }
            out.phases.push((t, seq.phase()));
        }
        // The wait for the autopilot's confirmation counts from the hand-over request,
        // after the stop (which the sequencer bounds: MAX_BRAKE_S + shutdown_settle_s).
        if shutdown_at.is_some() && handover_at.is_none() && seq.phase() != Phase::Stop {
            handover_at = Some(t);
        }
        if handover_at.is_some_and(|s| t - s > fly.shutdown_timeout_s) {
            tracing::error!(
                "shutdown: the autopilot did not confirm the hand-over within {} s; stopping the stream",
                fly.shutdown_timeout_s
            );
            break;
        }
        let (est, intakes) = estimator
            .lock()
            .map(|e| (e.estimate(t, e.apply_time(t)), e.intakes()))
            .unwrap_or((None, 0));
        let obs = Observation {
            t,
            x: est.map(|e| e.x),
            load_position: est.map(|e| e.load_position),
            vehicle_age_s: est.map(|e| e.vehicle_age).unwrap_or(f64::INFINITY),
            load_age_s: est.map(|e| e.load_age).unwrap_or(f64::INFINITY),
            fallback: last_fallback,
            session: view.session,
        };
        let step = seq.step(&obs, trajectory.as_ref());
        if out.phases.last().map(|x| x.1) != Some(step.phase) {
            out.phases.push((t, step.phase));
        }
        if let Some(r) = step.request {
            let _ = tx.send(ToIo::Request(r));
        }
        if let Some(f) = &step.failsafe {
            let reason = f.to_string();
            if out.failsafe.as_deref() != Some(reason.as_str()) {
                let text = format!("{}{reason}", super::record::FAILSAFE_PREFIX);
                let _ = tx.send(ToIo::Text(t, text));
            }
            out.failsafe = Some(reason);
        }
        let reference = seq.reference(trajectory.as_ref());
        let mut tm = Telemetry {
            phase: Some(step.phase),
            ..Default::default()
        };
        let u: Option<Input> = match (step.control, obs.x) {
            (ControlSource::Stop, _) => {
                if step.phase == Phase::Done {
                    break;
                }
                None
            }
            (ControlSource::Idle, _) => {
                // Recorded too: the idle command enters the estimator's prediction.
                let rec = super::record::TickRecord {
                    time_us: (t * 1e6).round() as u64,
                    xc: model::State::zeros(),
                    dt,
                    source: ControlSource::Idle,
                    integrate: false,
                    slack: step.slack,
                    phase: step.phase,
                    failsafe: seq.failsafe().is_some(),
                    segment: reference.segment,
                    solve_ms: 0.0,
                    fallback: false,
                    intakes,
                };
                let _ = tx.send(ToIo::Record(rec.t(), Box::new(rec.to_message())));
                Some(Input::new(0.0, 0.0, 0.0, fly.ground_idle_thrust_n))
            }
            (c, Some(x)) => {
                let xc = controller_state(&x, step.slack);
                let started = Instant::now();
                let cmd = if c == ControlSource::Lqr {
                    lqr.compute(t, &xc, &reference)
                } else {
                    controller.compute(t, &xc, &reference)
                };
                let solve_ms = started.elapsed().as_secs_f64() * 1e3;
                // The failsafe counts the last resort only: the MPC rides through failed
                // solves on its shifted plan for `fallback_plan_s`, then falls to the LQR.
                last_fallback = cmd.fallback == Fallback::Lqr;
                let any_fallback = cmd.fallback != Fallback::None;
                let z_err = x[idx::Z] - reference.position(t).z;
                let u = zi.apply(
                    &fly.z_integrator,
                    dt,
                    z_err,
                    &cmd.u,
                    &limits,
                    step.integrate,
                );
                let x_ref = reference.state(t);
                let z_load = model::load_position(&p, &x).z;
                let swing = model::swing_angle(&p, &x);
                tm.swing_deg = swing.to_degrees();
                tm.solve_ms = solve_ms;
                tm.track_err_m = ((x[idx::XL] - x_ref[idx::XL]).powi(2)
                    + (x[idx::YL] - x_ref[idx::YL]).powi(2))
                .sqrt();
                tm.fallback = any_fallback;
                out.ticks.push(Tick {
                    t,
                    x,
                    x_ref,
                    z_load,
                    swing,
                    tension: model::tension(&p, &x, &u),
                    u,
                    solve_ms,
                    iterations: cmd.iterations,
                    status: cmd.status.as_str(),
                    fallback: any_fallback,
                });
                out.tick_phases.push(step.phase);
                // For replay: the tick record, and the reference at 10 Hz.
                let rec = super::record::TickRecord {
                    time_us: (t * 1e6).round() as u64,
                    xc,
                    dt,
                    source: c,
                    integrate: step.integrate,
                    slack: step.slack,
                    phase: step.phase,
                    failsafe: seq.failsafe().is_some(),
                    segment: reference.segment,
                    solve_ms,
                    fallback: any_fallback,
                    intakes,
                };
                let _ = tx.send(ToIo::Record(rec.t(), Box::new(rec.to_message())));
                if n_ticks.is_multiple_of(8) {
                    if let Some(m) = super::record::reference_message(&reference, t) {
                        let _ = tx.send(ToIo::Record(t, Box::new(m)));
                    }
                }
                n_ticks += 1;
                Some(u)
            }
            (_, None) => {
                // No state to act on: nothing is sent; counts towards the solver failsafe.
                last_fallback = true;
                out.refused += 1;
                None
            }
        };
        if let Some(u) = u {
            match to_setpoint(&u, &limits, &fly.thrust) {
                Ok(sp) => {
                    if let Ok(mut e) = estimator.lock() {
                        e.note_command(t, &u);
                    }
                    let _ = tx.send(ToIo::Setpoint(t, sp));
                }
                Err(e) => {
                    tracing::error!("{e}");
                    last_fallback = true;
                    out.refused += 1;
                }
            }
        }
        let _ = tx.send(ToIo::Telemetry(tm));
    }
    let _ = tx.send(ToIo::Done(Box::new(out)));
}
