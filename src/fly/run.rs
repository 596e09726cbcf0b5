//! The task adapter of `slung fly` (mini-redis style: `run(settings, options, shutdown)`).
//! It only moves data between the sockets and the pure pieces:
//!
//! - one reader task per link (vehicle link, optional mocap link): receive, record to the
//!   tlog, hand the frame to the I/O loop;
//! - the I/O loop (async): decodes, feeds the [`Session`] and the estimator, sends what the
//!   session and the control thread produce, NAMED_VALUE_FLOAT telemetry at
//!   `telemetry_rate_hz`, the status line at `status_rate_hz`, ODOMETRY forwarding;
//! - the control thread ([`super::control`], a dedicated OS thread, never an async task):
//!   every 1/80 s it takes the estimate, steps the sequencer, runs the controller (the MPC
//!   solve), the z integrator and the output path, and queues the setpoint. A slow solve
//!   delays only this thread: heartbeats and packet reading go on.
//!
//! Shutdown (Ctrl-C): in flight, the control thread first brings the vehicle to rest under
//! its own controller (the sequencer's
//! [`Phase::Stop`](super::sequencer::Phase::Stop), a few seconds at most), then hands
//! it to the `on_shutdown` mode and keeps streaming until the autopilot confirms it (or
//! `shutdown_timeout_s` passes); only then does the stream stop. With `--forward-mocap`
//! the I/O loop then goes on forwarding the vehicle's pose (and sending heartbeats) for
//! the autopilot's hold or landing until [`super::forwarding`] says it ends: disarmed,
//! link lost, `FlyOptions::stop_forwarding` (a second Ctrl-C) or
//! `forward_after_handover_s`.
//!
//! Time: seconds since the start of `run` ([`TimeBase`]), in whole microseconds (so the
//! tick time recorded in the tlog's tick record, see [`super::record`], is bit-identical to
//! the one the controller used): the monotonic wall clock, or with
//! [`FlyOptions::lockstep`] the plant time of `slung sitl --lockstep`. In lockstep the I/O
//! loop holds what arrives until the SITL's marker (see [`crate::link::lockstep`]), hands
//! it to the estimator stamped with the marker's time, runs the session and telemetry at
//! that time, lets the control thread tick, and answers the marker once its setpoints are
//! sent: the same inputs then give the same flight, as fast as both sides compute.

use super::control::{control_loop, ControlOutcome, Shared, Telemetry, ToIo};
use super::forwarding::{ForwardEnd, Forwarding};
use super::intake::{Router, Taken};
use super::rejects::{Reject, Rejections};
use super::sequencer::{Request, SessionView};
use super::timebase::TimeBase;
use crate::estimator::{Estimator, Intake};
use crate::link::conn::{Link, LinkError, LinkOptions, LinkStats, PinPolicy, Received};
use crate::link::messages::{self, Inbound, PoseOut};
use crate::link::reject::RejectLog;
use crate::link::session::readiness::SEVERITY_WARNING;
use crate::link::session::{Session, SessionEvent, SessionOptions, SessionState};
use crate::link::tlog::{unix_time_us_now, TlogRecorder, TlogSink};
use crate::link::MavMessage;
use crate::link::{lockstep, timesync};
use crate::metrics::Latency;
use crate::mpc::offset_free::DISTURBANCE_NAMES;
use std::future::Future;
use std::pin::Pin;
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio::sync::mpsc;

/// The rate at which fly asks the autopilot for its accelerometer when the observer fuses
/// it (`[estimator] accel_sigma` > 0) [Hz]: PX4's own HIGHRES_IMU rate on its onboard link.
pub const IMU_REQUEST_HZ: f64 = 50.0;

/// Messages held for the next lockstep marker, at most (beyond it they are taken at once).
const MAX_PENDING: usize = 65_536;
/// Setpoint latencies kept for the report, at most (ten hours at 80 Hz).
const MAX_LATENCIES: usize = 2_880_000;

pub use super::settings::FlySettings;

pub use super::report::{FlyError, FlyOptions, FlyReport};

/// Fly until the sequence ends (or a failsafe ends it), or until `shutdown` completes, in
/// which case the vehicle is handed to the `on_shutdown` mode first.
pub async fn run(
    settings: FlySettings,
    opts: FlyOptions,
    shutdown: impl Future<Output = ()> + Send,
) -> Result<FlyReport, FlyError> {
    // The body below is not generic, so it is compiled once, in the library, rather than
    // again (at opt-level 3) in every crate that calls `run` with its own future's type, as
    // each test binary did (with demo's and the SITL server's, the release test build went
    // from 5 m 30 s to 5 m 09 s).
    run_boxed(settings, opts, Box::pin(shutdown)).await
}

async fn run_boxed(
    settings: FlySettings,
    mut opts: FlyOptions,
    shutdown: Pin<Box<dyn Future<Output = ()> + Send + '_>>,
) -> Result<FlyReport, FlyError> {
    settings.validate()?;
    let mut stop_forwarding = opts.stop_forwarding.take();
    let clock = Arc::new(match (opts.lockstep, settings.fly.clock) {
        (true, _) => TimeBase::lockstep(),
        (false, super::config::ClockKind::Vehicle) => TimeBase::vehicle(),
        (false, super::config::ClockKind::Wall) => TimeBase::wall(),
    });
    if settings.fly.tick_on == super::config::TickOn::Sample {
        if opts.lockstep {
            tracing::info!("fly: [fly] tick_on = \"sample\" is not needed in lockstep (each step's ticks answer its samples at once): ticks stay on the lockstep grid");
        } else {
            tracing::info!("fly: control ticks run on the arrival of a vehicle sample within half a period of the 80 Hz grid ([fly] tick_on = \"sample\")");
        }
    }
    // The tlog's clock: Unix µs at the start plus fly's own clock, so that replay recovers every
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
    // In lockstep the recording waits for room rather than drop a record: the plant waits
    // for fly anyway, and replay and two runs' identical tlogs need every record.
    let sink = recorder.as_ref().map(|r| match opts.lockstep {
        true => r.sink().lossless(),
        false => r.sink(),
    });
    // fly's ids on the records written to the tlog only (tick records, texts, latencies).
    let gcs_header = crate::link::MavHeader {
        system_id: fly.session.gcs_system_id as u32,
        component_id: fly.session.gcs_component_id,
        sequence: 0,
    };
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
            &gcs_header,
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
    let shared = Arc::new(Shared::default());
    let (ctl_tx, mut ctl_rx) = mpsc::unbounded_channel::<ToIo>();
    // The control thread's --realtime outcome.
    let (rt_tx, rt_rx) = std::sync::mpsc::channel::<Result<(), String>>();
    let control = {
        let estimator = estimator.clone();
        let shared = shared.clone();
        let settings = settings.clone();
        let duration = opts.duration_s;
        let controller = opts.controller;
        let lqr = opts.lqr;
        let trajectory = opts.trajectory;
        let clock_c = clock.clone();
        let realtime = opts.realtime;
        let rt_tx = rt_tx.clone();
        std::thread::Builder::new()
            .name("fly-control".into())
            .spawn(move || {
                if realtime {
                    let r = super::realtime::raise_current_thread().and_then(|()| {
                        if super::realtime::current_thread_is_fifo() {
                            Ok(())
                        } else {
                            Err("the policy did not stick (not SCHED_FIFO afterwards)".into())
                        }
                    });
                    match &r {
                        Ok(()) => tracing::info!(
                            "fly: control thread at SCHED_FIFO {}",
                            super::realtime::FIFO_PRIORITY
                        ),
                        Err(e) => tracing::warn!(
                            "fly --realtime: the control thread stays at normal priority: {e}"
                        ),
                    }
                    let _ = rt_tx.send(r);
                }
                control_loop(
                    clock_c, settings, duration, controller, lqr, trajectory, estimator, shared,
                    ctl_tx,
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
            imu_hz: (settings.estimator.uses_observer() && settings.estimator.accel_sigma > 0.0)
                .then_some(IMU_REQUEST_HZ),
            // 0 (not asked) is the session's to skip, as for any rate.
            pose_hz: (fly.vehicle_source == super::config::VehicleSource::Autopilot)
                .then_some(fly.autopilot_pose_hz),
        },
        clock.now(),
    );
    let (gs, gc) = (fly.session.gcs_system_id, fly.session.gcs_component_id);
    let tb: &TimeBase = &clock;
    let send = |msg: MavMessage, link: Arc<Link>, sink: Option<TlogSink>| async move {
        match link.send(gs, gc, &msg).await {
            Ok(bytes) => {
                if let Some(s) = &sink {
                    s.record(stamp(tb.now()), &bytes);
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
    let mut intake = Router::new(&fly, settings.estimator.load_source);
    // Allow-lists (see `super::rejects`): what was refused, and its rate-limited log.
    let mut rejects = Rejections::default();
    // Systems other than the autopilot seen on the vehicle link (at most 256 ids).
    let mut other_systems = std::collections::BTreeSet::<u8>::new();
    let mut reject_log = RejectLog::default();
    let mut events = Vec::new();
    let mut setpoints_sent = 0u64;
    // The autopilot's TIMESYNC requests answered.
    let mut timesyncs_answered = 0u64;
    // Per setpoint: (left the socket, from arrival, from stamp) [s], sized like the control thread's
    // per-tick buffers so that the 80 Hz path does not reallocate them.
    let mut latencies: Vec<(f64, f64, f64)> = Vec::with_capacity(
        super::control::planned_ticks(opts.duration_s, settings.config.controller.tick_s())
            .min(MAX_LATENCIES),
    );
    let mut telemetry = Telemetry::default();
    let mut next_telemetry = 0.0;
    let mut next_status = 0.0;
    let mut shutdown_seen = false;
    let mut outcome: Option<ControlOutcome> = None;
    let mut tick = tokio::time::interval(Duration::from_millis(10));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    tokio::pin!(shutdown);
    // Lockstep: what came since the last marker; the marker being worked on (wire ns, fly
    // time) and the last one answered (wire ns) with the reply's header and message.
    let mut pending: Vec<(bool, Received)> = Vec::new();
    let mut awaiting: Option<(i64, f64)> = None;
    let mut answered: Option<i64> = None;
    let mut last_reply: Option<(crate::link::MavHeader, MavMessage)> = None;
    // vehicle_source = "autopilot" with the load from mocap: the autopilot's and the mocap's
    // vehicle positions, which must share one frame.
    let from_autopilot = fly.vehicle_source == super::config::VehicleSource::Autopilot
        && settings.estimator.load_source == crate::estimator::LoadSource::Mocap;
    let mut agreement = super::agreement::Agreement::default();
    // Whether the session was ever active: the agreement's warning is about engaging.
    let mut was_active = false;
    let mut batch: Vec<(bool, Received)> = Vec::new();
    let mut stall_warned = false;
    // After the hand-over (`--forward-mocap`): the forwarding that goes on, and its end.
    let mut forwarding: Option<Forwarding> = None;
    let mut forward_end: Option<ForwardEnd> = None;
    if clock.is_lockstep() {
        // Say hello at once: a SITL listening with `udpin` learns fly's address from it.
        for m in session.poll(0.0) {
            send(m, link.clone(), sink.clone()).await;
        }
    }

    loop {
        // What this pass takes in (at time `t_in`), whether the periodic work runs (at
        // `t_io`), and the lockstep time to release to the control thread after that.
        let mut t_in = 0.0;
        let mut t_io: Option<f64> = None;
        let mut release: Option<f64> = None;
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
                shared.view.lock().map(|mut s| s.shutdown = true).ok();
            }
            Some((from_mocap_link, r)) = rx_rx.recv() => {
                let marker = if clock.is_lockstep() && !from_mocap_link && r.from_peer {
                    lockstep::parse_marker(&r.msg)
                } else {
                    None
                };
                if let Some((t_plant, ns)) = marker {
                    if answered == Some(ns) {
                        // A resend of a marker already answered (the reply was lost):
                        // answered again with a copy of the reply (same sequence number),
                        // neither recorded (resends depend on the wall clock; the tlog of a
                        // lockstep flight does not).
                        if let Some((h, m)) = &last_reply {
                            let _ = link.send_with_header(h, m).await;
                        }
                    } else if awaiting.is_none() {
                        let tm = clock.marker_time(t_plant);
                        std::mem::swap(&mut batch, &mut pending);
                        // Recorded after the step's messages, as it came on the wire.
                        batch.push((from_mocap_link, r));
                        t_in = tm;
                        t_io = Some(tm);
                        release = Some(tm);
                        awaiting = Some((ns, tm));
                        stall_warned = false;
                    }
                } else if clock.is_lockstep() && !clock.stalled() && pending.len() < MAX_PENDING {
                    pending.push((from_mocap_link, r));
                } else {
                    t_in = clock.now();
                    batch.push((from_mocap_link, r));
                }
            }
            _ = async {
                match stop_forwarding.as_mut() {
                    Some(f) => f.await,
                    None => std::future::pending().await,
                }
            }, if forwarding.is_some() => {
                forward_end = Some(ForwardEnd::Stopped);
            }
            msg = ctl_rx.recv(), if outcome.is_none() => {
                let t = clock.now();
                match msg {
                    Some(ToIo::Setpoint(ts, sp, newest)) => {
                        if let Some(target) = session.target() {
                            let ms = (ts * 1e3) as u32;
                            if send(sp.to_message(target, ms), link.clone(), sink.clone()).await {
                                setpoints_sent += 1;
                                session.note_setpoint_sent(t);
                                // The command latency: the setpoint has left the socket.
                                if let Some((arrival, stamped)) = newest {
                                    let left = clock.now();
                                    let l = (left - arrival, left - stamped);
                                    if latencies.len() < MAX_LATENCIES {
                                        latencies.push((left, l.0, l.1));
                                    }
                                    if let Some(s) = &sink {
                                        let m = super::record::latency_message(ts, l.0, l.1);
                                        s.record(stamp(left), &crate::link::frame::encode_v2(&gcs_header, &m));
                                    }
                                }
                            }
                        }
                        // The control thread may now solve the next tick ahead.
                        shared.sent.ring();
                    }
                    Some(ToIo::Request(Request::Engage)) => session.engage(t),
                    Some(ToIo::Request(Request::HandOver(h))) => session.hand_over(t, h),
                    Some(ToIo::Telemetry(tm)) => telemetry = tm,
                    Some(ToIo::Record(tr, m)) => {
                        if let Some(s) = &sink {
                            s.record(stamp(tr), &crate::link::frame::encode_v2(&gcs_header, &m));
                        }
                    }
                    Some(ToIo::Text(tr, text)) => {
                        if let Some(s) = &sink {
                            let sev = mavlink::dialects::ardupilotmega::MavSeverity::MAV_SEVERITY_WARNING;
                            record_texts(s, stamp(tr), &gcs_header, super::record::FAILSAFE_TEXT_ID, sev, &text);
                        }
                    }
                    Some(ToIo::Ticked(tt)) => {
                        // Lockstep: this marker's ticks are sent; answer it.
                        if let Some((ns, tm)) = awaiting {
                            if tt + 1e-9 >= tm {
                                awaiting = None;
                                answered = Some(ns);
                                let m = lockstep::reply(ns, tt);
                                match link.send_numbered(gs, gc, &m).await {
                                    Ok((h, bytes)) => {
                                        if let Some(s) = &sink {
                                            s.record(stamp(tb.now()), &bytes);
                                        }
                                        last_reply = Some((h, m));
                                    }
                                    Err(LinkError::NoPeer(_)) => {}
                                    Err(e) => tracing::warn!("send: {e}"),
                                }
                            }
                        }
                    }
                    Some(ToIo::Done(o)) => {
                        outcome = Some(*o);
                        let handed_over = matches!(session.state(), SessionState::HandedOver(_));
                        forwarding = Forwarding::start(
                            t,
                            fly.forward_after_handover_s,
                            opts.forward_mocap,
                            handed_over && session.armed(),
                            clock.is_lockstep(),
                        );
                        if forwarding.is_none() {
                            break;
                        }
                        tracing::warn!(
                            "fly: handed over; still forwarding the vehicle's mocap to the autopilot (its hold or landing may fly on it) until it disarms, for at most {} s; Ctrl-C again stops it, and with it the autopilot's external position",
                            fly.forward_after_handover_s
                        );
                    }
                    None => break,
                }
            }
            _ = tick.tick() => {
                if clock.stalled() && !stall_warned {
                    stall_warned = true;
                    tracing::warn!(
                        "fly: lockstep: no marker from the SITL for {} s ({}); flying on the wall clock until markers come again",
                        if clock.started() { lockstep::STALL_S } else { super::timebase::FIRST_MARKER_S },
                        if clock.started() { "it stopped answering" } else { "is it running with --lockstep?" }
                    );
                }
                if !clock.is_lockstep() || clock.stalled() {
                    let t = clock.now();
                    t_in = t;
                    t_io = Some(t);
                    std::mem::swap(&mut batch, &mut pending);
                }
            }
        }
        for (from_mocap_link, r) in batch.drain(..) {
            let t = t_in;
            if !r.from_peer {
                // Counted and logged, not recorded: the tlog holds what fly took in
                // (so that replay feeds its estimator exactly the same samples). Traffic
                // before the autopilot's first HEARTBEAT is counted apart, not warned about.
                if r.before_pin {
                    rejects.before_heartbeat += 1;
                } else {
                    rejects.count(Reject::Unpinned);
                }
                continue;
            }
            if let Some(s) = &sink {
                s.record(stamp(t), &r.raw);
            }
            // The autopilot's TIMESYNC requests (PX4 dates the forwarded poses by them),
            // answered at once on fly's clock, the clock the forwarded poses carry, once
            // that clock is steady; not in lockstep, where the SITL's requests are its
            // markers (above). A request not answered is dropped like any TIMESYNC.
            if clock.steady()
                && !from_mocap_link
                && session.target().map(|x| x.system) == Some(r.header.system_id as u8)
            {
                if let Some(m) = timesync::answer(
                    &r.msg,
                    r.header.system_id as u8,
                    r.header.component_id,
                    tb.now(),
                ) {
                    if send(m, link.clone(), sink.clone()).await {
                        timesyncs_answered += 1;
                    }
                    continue;
                }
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
            if let Inbound::Attitude(a) = &inbound {
                if Some(sysid) == session.target().map(|x| x.system) {
                    clock.vehicle_stamp(a.time_boot_ms as f64 * 1e-3);
                }
            }
            match intake.take(t, sysid, &inbound, session.target().map(|x| x.system)) {
                Ok(Some(taken)) => {
                    match &taken {
                        Taken::Vehicle(v) if from_autopilot => {
                            agreement.autopilot(v.t_arrival, v.position)
                        }
                        Taken::MocapOnly(m) => {
                            let d = agreement.mocap(m.t_arrival, m.position);
                            if let Ok(mut s) = shared.view.lock() {
                                s.estimate_offset_m = d;
                            }
                            was_active |= session.is_active();
                            if let Some(w) = agreement.warning(t).filter(|_| !was_active) {
                                tracing::warn!("{w}");
                            }
                        }
                        _ => {}
                    }
                    let newest = match (&taken, estimator.lock()) {
                        (Taken::Vehicle(v), Ok(mut e)) => {
                            matches!(e.push_vehicle(v), Intake::Accepted | Intake::Initialised)
                                .then(|| (v.t_arrival, v.t_stamp.unwrap_or(v.t_arrival)))
                        }
                        (_, Ok(mut e)) => {
                            taken.apply(&mut e);
                            None
                        }
                        _ => None,
                    };
                    if let (Some(n), Ok(mut s)) = (newest, shared.view.lock()) {
                        s.newest_vehicle = Some(n);
                        drop(s);
                        shared.bell.ring();
                    }
                    if let (Taken::Vehicle(v) | Taken::MocapOnly(v), Inbound::Mocap(m)) =
                        (&taken, &inbound)
                    {
                        if opts.forward_mocap && session.target().is_some() {
                            // Dated on fly's clock (the sample's own time, mapped), the
                            // clock of fly's TIMESYNC answers, so that an autopilot synced
                            // to it dates the pose as true when it was.
                            let pose = PoseOut {
                                time_usec: timesync::stamp_us(v.t_stamp.unwrap_or(v.t_arrival)),
                                position_ned: m.position_ned,
                                q: m.q,
                                velocity_ned: None,
                                reset_counter: 0,
                            };
                            if let Ok(msg) = messages::odometry(&pose) {
                                if send(msg, link.clone(), sink.clone()).await {
                                    if let Some(f) = forwarding.as_mut() {
                                        f.poses += 1;
                                    }
                                }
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
        if let Some(t) = t_io {
            let stats: Vec<LinkStats> = std::iter::once(&link)
                .chain(mocap_link.as_ref())
                .map(|l| l.stats())
                .collect();
            // Samples the estimator refused, per body and reason (a load starved by
            // one check shows here long before the stale-mocap failsafe).
            let est_stats = estimator.lock().map(|e| e.stats()).ok();
            let samples = est_stats.iter().flat_map(|st| {
                st.vehicle
                    .rejections(false)
                    .into_iter()
                    .chain(st.load.rejections(true))
            });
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
            if let Some(target) = session.target() {
                if intake.origin_request_due(t) {
                    tracing::info!(
                        "fly: asking the autopilot for its local origin (GPS_GLOBAL_ORIGIN, HOME_POSITION): the payload's positions wait for it"
                    );
                    for id in super::intake::ORIGIN_MESSAGES {
                        send(
                            messages::request_message(target, id),
                            link.clone(),
                            sink.clone(),
                        )
                        .await;
                    }
                }
            }
            if let Some(n) = intake.take_note() {
                tracing::info!("fly: {n}");
                events.push(n);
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
                    // The autopilot's words: logged, not kept (an autopilot may talk a lot).
                    SessionEvent::Said(w) => {
                        let who = match session.autopilot() {
                            Some(messages::AutopilotKind::ArduPilot) => "ArduPilot",
                            Some(messages::AutopilotKind::Px4) => "PX4",
                            _ => "the autopilot",
                        };
                        if w.severity <= SEVERITY_WARNING {
                            tracing::warn!("{who} says: {}", w.text);
                        } else {
                            tracing::info!("{who} says: {}", w.text);
                        }
                        continue;
                    }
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
            if let Ok(mut s) = shared.view.lock() {
                s.session = view;
            }
            // The controller's telemetry, while it flies (not while only forwarding).
            if t >= next_telemetry && session.target().is_some() && outcome.is_none() {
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
                // The disturbance estimate (`[fly.offset_free]`), NED [m/s²].
                if let Some(d) = telemetry.disturbance {
                    for (name, v) in DISTURBANCE_NAMES.iter().zip(d.components()) {
                        if let Ok(m) = messages::named_value_float(ms, name, v) {
                            send(m, link.clone(), sink.clone()).await;
                        }
                    }
                }
            }
            if opts.status_line && t >= next_status {
                next_status = t + 1.0 / fly.status_rate_hz;
                let st = link.stats();
                eprintln!(
                    "t {:6.1} s | {:<13} | {:<12} | {} | err {:5.3} m | swing {:4.1} deg | solve {:5.2} ms{}{} | link hb {:.1} s, rx {} tx {}",
                    t,
                    telemetry.phase.map(|p| p.as_str()).unwrap_or("-"),
                    session.mode_name(),
                    if session.armed() { "ARMED   " } else { "disarmed" },
                    telemetry.track_err_m,
                    telemetry.swing_deg,
                    telemetry.solve_ms,
                    if telemetry.fallback { " FB" } else { "" },
                    telemetry
                        .disturbance
                        .map(|d| format!(
                            " | d ({:+.2}, {:+.2}, {:+.2}) m/s²",
                            d.vehicle[0], d.vehicle[1], d.vehicle[2]
                        ))
                        .unwrap_or_default(),
                    session.heartbeat_age(t),
                    st.rx_ok,
                    st.tx,
                );
            }
        }
        if let (Some(t), Some(f)) = (t_io, &forwarding) {
            forward_end = forward_end.or_else(|| {
                f.check(
                    t,
                    session.armed(),
                    session.heartbeat_age(t),
                    fly.session.link_timeout_s,
                )
            });
        }
        if let Some(t) = release {
            clock.release(t);
        }
        if forwarding.is_some() && forward_end.is_some() {
            break;
        }
    }
    let forwarded = match (&forwarding, forward_end) {
        (Some(f), Some(end)) => {
            let done = f.finish(clock.now(), end);
            tracing::info!(
                "fly: forwarded {} poses for {:.1} s after the hand-over; ended: {}",
                done.poses,
                done.seconds,
                end.as_str()
            );
            Some(done)
        }
        _ => None,
    };

    // The controller is done (sequence ended, or handed over after shutdown).
    let t = clock.now();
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
    let outcome = outcome.unwrap_or_default();
    let tlog_dropped = sink.as_ref().map_or(0, |s| s.dropped());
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
        model_fallback_ticks: outcome.model_fallback_ticks,
        ahead_ticks: outcome.ahead_ticks,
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
        tlog_dropped,
        estimator: estimator.lock().map(|e| e.stats()).unwrap_or_default(),
        latency: Latency::of(&latencies),
        realtime: rt_rx.try_recv().ok(),
        forwarded,
        timesyncs_answered,
        disturbance: outcome.disturbance,
    })
}

/// Record `text` as STATUSTEXT chunks under `header` (fly's GCS ids; tlog only, never sent).
fn record_texts(
    sink: &TlogSink,
    stamp_us: u64,
    header: &crate::link::MavHeader,
    id: u16,
    sev: mavlink::dialects::ardupilotmega::MavSeverity,
    text: &str,
) {
    for m in super::record::text_messages(id, sev, text) {
        sink.record(stamp_us, &crate::link::frame::encode_v2(header, &m));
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
