//! fly's control thread (a dedicated OS thread, never an async task): every control period
//! it takes the estimate, steps the [`Sequencer`], runs the controller (the MPC solve), the
//! z integrator and the output path, and queues the setpoint for the I/O loop. Pure pieces
//! only; time comes from the [`TimeBase`] (the wall clock, or the SITL's plant time in
//! lockstep, where the thread tells the I/O loop when it is done with each marker's time).
//! Units SI; frames NED inertial, FRD body.

use super::config::TickOn;
use super::output::{as_received, to_setpoint};
use super::run::FlySettings;
use super::sequencer::{
    controller_state, ControlSource, Observation, Phase, Request, Segment, Sequencer, SessionView,
};
use super::timebase::TimeBase;
use super::trigger::{SampleBell, SampleTrigger};
use crate::estimator::Estimator;
use crate::link::messages::RateThrustCommand;
use crate::link::reject::RejectLog;
use crate::link::MavMessage;
use crate::metrics::Tick;
use crate::model::{self, idx, Input};
use crate::mpc::offset_free::Disturbance;
use crate::mpc::ZIntegrator;
use crate::mpc::{Ahead, Controller, Fallback, OffsetFree, Reference};
use std::sync::{Arc, Mutex};
use std::time::Instant;
use tokio::sync::mpsc;

/// Longest wait for the I/O loop to send a setpoint before solving the next tick ahead
/// (wall clock).
const SENT_WAIT: std::time::Duration = std::time::Duration::from_millis(2);

/// Window of the keep-up check [s of fly's clock].
const KEEP_UP_WINDOW_S: f64 = 5.0;

/// From the control thread to the I/O loop.
pub(super) enum ToIo {
    /// The setpoint of the tick at this time [s], with the arrival and stamp times [s] of
    /// the newest vehicle sample the controller had (for the command latency).
    Setpoint(f64, RateThrustCommand, Option<(f64, f64)>),
    Request(Request),
    Telemetry(Telemetry),
    /// Write this message to the tlog only (tick record, reference), stamped with this
    /// time [s]: not sent.
    Record(f64, Box<MavMessage>),
    /// Write this text to the tlog only (a failsafe and its reason), as STATUSTEXT.
    Text(f64, String),
    /// Lockstep: every tick due by this time [s] has been sent.
    Ticked(f64),
    Done(Box<ControlOutcome>),
}

#[derive(Debug, Clone, Copy, Default)]
pub(super) struct Telemetry {
    pub(super) phase: Option<Phase>,
    pub(super) swing_deg: f64,
    pub(super) solve_ms: f64,
    pub(super) track_err_m: f64,
    pub(super) fallback: bool,
    /// The disturbance estimate, with `[fly.offset_free]` on.
    pub(super) disturbance: Option<Disturbance>,
}

#[derive(Default)]
pub(super) struct ControlOutcome {
    pub(super) phases: Vec<(f64, Phase)>,
    pub(super) failsafe: Option<String>,
    pub(super) refused: u64,
    pub(super) overruns: u64,
    /// Ticks whose command was solved ahead and corrected (`[fly] solve_ahead`).
    pub(super) ahead_ticks: u64,
    /// Ticks flown on each body's own track ([`crate::estimator::Estimate::model_fallback`]).
    pub(super) model_fallback_ticks: u64,
    pub(super) ticks: Vec<Tick>,
    pub(super) tick_phases: Vec<Phase>,
    /// The disturbance estimate at the last controller tick (`[fly.offset_free]` on).
    pub(super) disturbance: Option<Disturbance>,
}

/// What the I/O loop shares with the control thread: the view, the bell it rings on each
/// vehicle sample (for `tick_on = "sample"`), and the one it rings on each setpoint sent.
#[derive(Debug, Default)]
pub(super) struct Shared {
    pub(super) view: Mutex<SharedView>,
    pub(super) bell: SampleBell,
    /// Rung by the I/O loop once it has handled a setpoint (sent it): the control thread
    /// waits for it before solving the next tick ahead, so that on a machine with few
    /// cores the solve does not keep the I/O loop from the socket.
    pub(super) sent: SampleBell,
}

/// The I/O loop's state as the control thread sees it.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct SharedView {
    pub(super) session: SessionView,
    pub(super) shutdown: bool,
    /// The newest vehicle sample handed to the estimator: (arrival, stamp on fly's
    /// clock) [s].
    pub(super) newest_vehicle: Option<(f64, f64)>,
    /// The autopilot's vehicle position from the mocap's [m] ([`super::agreement`]).
    pub(super) estimate_offset_m: Option<f64>,
}

/// Ticks of a planned flight: the trajectory (`duration_s`, at most an hour) plus a minute
/// of take-off, hover and landing, at one tick per `period` [s] (bounded by the config,
/// never by input).
pub(super) fn planned_ticks(duration_s: f64, period: f64) -> usize {
    ((duration_s.clamp(0.0, 3600.0) + 60.0) / period).ceil() as usize
}

/// `tick_on = "sample"`: block until the tick nominally at `t_k` [s] is due by `tr`'s rule
/// (a fresh vehicle sample in its window, or the window's end); the caller notes it as
/// run ([`SampleTrigger::ran`]) with the tick's time and view. The bell is read before the
/// shared view, so a sample that comes between the look and the wait ends the wait at once.
fn wait_for_sample(
    tr: &mut SampleTrigger,
    t_k: f64,
    clock: &TimeBase,
    shared: &Shared,
    tx: &mpsc::UnboundedSender<ToIo>,
) {
    loop {
        let seen = shared.bell.rings();
        let newest = shared
            .view
            .lock()
            .ok()
            .and_then(|s| s.newest_vehicle.map(|n| n.0));
        let now = clock.now();
        if tr.due(t_k, now, newest) || tx.is_closed() {
            return;
        }
        let (opens, closes) = tr.window(t_k);
        if now + 1e-9 < opens {
            // Nothing counts before the window opens: sleep until then.
            clock.wait_until(opens);
            continue;
        }
        shared.bell.wait(seen, clock.nap_until(closes));
    }
}

/// The control thread: one tick per control period, pure pieces only, time from `clock`.
#[allow(clippy::too_many_arguments)]
pub(super) fn control_loop(
    clock: Arc<TimeBase>,
    settings: FlySettings,
    duration_s: f64,
    mut controller: Box<dyn Controller>,
    mut lqr: Box<dyn Controller>,
    trajectory: Box<dyn Reference>,
    estimator: Arc<Mutex<Estimator>>,
    shared: Arc<Shared>,
    tx: mpsc::UnboundedSender<ToIo>,
) {
    let cfg = &settings.config;
    let fly = &settings.fly;
    let p = cfg.model;
    let limits = cfg.limits;
    let period = cfg.controller.tick_s();
    let mut seq = Sequencer::new(fly.clone(), p, limits, trajectory.as_ref(), duration_s);
    let mut zi = ZIntegrator::new();
    let mut offset_free = OffsetFree::new(fly.offset_free, p, limits);
    let mut next = clock.now();
    // Lockstep: the last time reported done to the I/O loop.
    let mut reported: Option<f64> = None;
    let mut last_fallback = false;
    // Since when the estimate has been on each body's own track (its model fallback), and
    // the rate limit of its warning (the first at once, then one line per 5 s).
    let mut model_fallback_since: Option<f64> = None;
    let mut model_fallback_log = RejectLog::default();
    let mut shutdown_at: Option<f64> = None;
    let mut handover_at: Option<f64> = None;
    // The report's per-tick buffers, sized for the planned flight, so that the 80 Hz loop
    // does not reallocate and copy them while flying.
    let planned = planned_ticks(duration_s, period);
    let mut out = ControlOutcome {
        phases: vec![(next, seq.phase())],
        failsafe: None,
        refused: 0,
        overruns: 0,
        model_fallback_ticks: 0,
        ahead_ticks: 0,
        ticks: Vec::with_capacity(planned),
        tick_phases: Vec::with_capacity(planned),
        disturbance: None,
    };
    let mut last_t = next;
    let mut n_ticks = 0u64;
    // The keep-up check's window: its start [s], ticks in it, overruns at its start.
    let mut keep_up = (next, 0u64, 0u64);
    // `tick_on = "sample"` (not in lockstep, whose ticks already answer their step's
    // samples with no wait).
    let mut trigger =
        (fly.tick_on == TickOn::Sample && !clock.is_lockstep()).then(|| SampleTrigger::new(period));
    // `solve_ahead`: the controller's K₀, and the next tick's command solved ahead.
    let gain = if fly.solve_ahead {
        let g = controller.feedback_gain();
        if g.is_none() {
            tracing::warn!(
                "fly: [fly] solve_ahead is on, but the {} controller has no feedback gain to correct an ahead solve with: every tick solves after its sample",
                controller.name()
            );
        }
        g
    } else {
        None
    };
    let mut pending: Option<Pending> = None;
    loop {
        if tx.is_closed() {
            // The I/O loop is gone (the `run` future was dropped): nothing can reach the
            // vehicle any more, so stop rather than compute for no one.
            break;
        }
        if let Some(tr) = trigger.as_mut() {
            wait_for_sample(tr, next, &clock, &shared, &tx);
        } else if !clock.is_lockstep() {
            while !clock.due(next) && !tx.is_closed() {
                clock.wait_until(next);
            }
        } else if !clock.due(next) {
            // Done with this marker's time: the I/O loop may answer it. The time is read
            // again here, and the I/O loop may have released the next marker since
            // `due` read it: "done" is said only of a time before the next tick, or the
            // SITL would step on past a tick never run (seen: a tick skipped and the
            // next run twice, `tests/suite/lockstep.rs` under loss, ci-main27 and ci-main37).
            let now = clock.now();
            if clock.started() && now + 1e-9 < next && reported != Some(now) {
                reported = Some(now);
                let _ = tx.send(ToIo::Ticked(now));
            }
            clock.wait_until(next);
            continue;
        }
        let t = clock.now();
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
        // Say so when the ticks cannot keep up with the clock: more than 10 % of them late
        // over 5 s of fly's clock (a busy machine, or a SITL sped up beyond what fly computes).
        keep_up.1 += 1;
        if t - keep_up.0 >= KEEP_UP_WINDOW_S {
            let late = out.overruns - keep_up.2;
            if late * 10 > keep_up.1 {
                tracing::warn!(
                    "fly: {late} of {} control ticks started more than one period late in the last {KEEP_UP_WINDOW_S} s: fly cannot keep up with its clock ({})",
                    keep_up.1,
                    if clock.vehicle_speed() != 1.0 {
                        format!("the vehicle's, at {:.1}x real time", clock.vehicle_speed())
                    } else {
                        "a slow solve or a busy machine".to_string()
                    }
                );
            }
            keep_up = (t, 0, out.overruns);
        }
        let dt = (t - last_t).clamp(0.0, 0.1);
        last_t = t;
        // Whatever this tick does, the ahead solve was for it alone.
        let ahead = pending.take();
        let view = shared.view.lock().map(|s| *s).unwrap_or_default();
        if let Some(tr) = trigger.as_mut() {
            tr.ran(t, view.newest_vehicle.map(|n| n.0));
        }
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
        // The state is predicted to when this tick's command takes effect, t + the
        // uplink delay; the controller plans from there, against the reference then.
        let (est, intakes, t_apply, ages) = estimator
            .lock()
            .map(|e| {
                let ta = e.apply_time(t);
                (e.estimate(t, ta), e.intakes(), ta, e.sample_ages(t))
            })
            .unwrap_or((None, 0, t, (f64::INFINITY, f64::INFINITY)));
        // An estimate on each body's own track (the coupled model's prediction from the
        // samples was not finite) is flown for at most `mocap_max_age_s` in a row, as a
        // stale sample would be; after that the tick has no estimate, and the failsafe
        // says so.
        let est = match est {
            Some(e) if e.model_fallback => {
                out.model_fallback_ticks += 1;
                let since = *model_fallback_since.get_or_insert(t);
                (t - since <= fly.mocap_max_age_s).then_some(e)
            }
            other => {
                model_fallback_since = None;
                other
            }
        };
        if let Some(l) = model_fallback_log.update("model fallback", out.model_fallback_ticks, t) {
            if l.first {
                tracing::warn!(
                    "estimate: the model's prediction from the samples is not finite at t = \
                     {t:.2} s; flying on each body's own track (at most {} s in a row)",
                    fly.mocap_max_age_s
                );
            } else {
                tracing::warn!(
                    "estimate: {} more ticks on each body's own track in {:.1} s ({} in total)",
                    l.new,
                    l.window_s,
                    l.total
                );
            }
        }
        let obs = Observation {
            t,
            x: est.map(|e| e.x),
            load_position: est.map(|e| e.load_position),
            // The estimate's own ages are these (Estimator::sample_ages).
            vehicle_age_s: ages.0,
            load_age_s: ages.1,
            estimate_fault: est.and_then(|e| e.fault),
            fallback: last_fallback,
            session: view.session,
            estimate_offset_m: view.estimate_offset_m,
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
                let ctrl: &mut dyn Controller = if c == ControlSource::Lqr {
                    lqr.as_mut()
                } else {
                    controller.as_mut()
                };
                // The disturbance observer takes this state (frozen where the integrator
                // is, and while the cable is slack: a load resting on the ground is no
                // disturbance) and shifts the controller to its target (a no-op when off).
                let active = step.integrate && !step.slack;
                // Solved ahead: corrected to this tick's state, if the ahead solve was for
                // this tick's reference segment (or a hold, for another hold) and cable
                // state and succeeded; else solved now. The tick's solve time is then the ahead solve's.
                let usable = ahead.as_ref().zip(gain.as_ref()).filter(|(a, _)| {
                    c == ControlSource::Primary
                        && corrects_to(&a.segment, &reference.segment)
                        && a.slack == step.slack
                        && a.ahead.cmd.fallback == Fallback::None
                });
                let (cmd, solve_ms) = match usable {
                    Some((a, k)) => {
                        out.ahead_ticks += 1;
                        let cmd = offset_free
                            .compute_ahead(&a.ahead, k, t_apply, &xc, &reference, active);
                        (cmd, a.solve_ms)
                    }
                    None => {
                        let cmd = offset_free.compute(ctrl, t_apply, &xc, &reference, active);
                        (cmd, started.elapsed().as_secs_f64() * 1e3)
                    }
                };
                let ahead_rec = ahead.as_ref().map(|a| super::record::AheadRecord {
                    time_us: (t * 1e6).round() as u64,
                    t_plan: a.ahead.t,
                    xc: a.ahead.x,
                    solve_ms: a.solve_ms,
                    used: usable.is_some(),
                });
                if fly.offset_free.enabled {
                    tm.disturbance = Some(offset_free.estimate());
                    out.disturbance = tm.disturbance;
                }
                // The failsafe counts the last resort only: the MPC rides through failed
                // solves on its shifted plan for `fallback_plan_s`, then falls to the LQR.
                last_fallback = cmd.fallback == Fallback::Lqr;
                let any_fallback = cmd.fallback != Fallback::None;
                let z_err = x[idx::Z] - reference.position(t_apply).z;
                let u = zi.apply(
                    &fly.z_integrator,
                    dt,
                    z_err,
                    &cmd.u,
                    &limits,
                    step.integrate,
                );
                let x_ref = reference.state(t_apply);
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
                // The ahead solve's record follows its tick's (replay pairs them).
                if let Some(a) = ahead_rec {
                    let _ = tx.send(ToIo::Record(rec.t(), Box::new(a.to_message())));
                }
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
        // The setpoint queued for the I/O loop (the sent bell's count before it).
        let mut queued: Option<u64> = None;
        if let Some(u) = u {
            match to_setpoint(&u, &limits, &fly.thrust) {
                Ok(sp) => {
                    if let Ok(mut e) = estimator.lock() {
                        e.note_command(t, &u);
                    }
                    // What the vehicle gets (the wire's f32), as replay reads it back.
                    offset_free.note_command(&as_received(sp.rates(), sp.thrust(), &fly.thrust));
                    queued = Some(shared.sent.rings());
                    let _ = tx.send(ToIo::Setpoint(t, sp, view.newest_vehicle));
                }
                Err(e) => {
                    tracing::error!("{e}");
                    last_fallback = true;
                    out.refused += 1;
                }
            }
        }
        let _ = tx.send(ToIo::Telemetry(tm));
        // Solve the next tick ahead, on the state predicted for when it is expected to run,
        // while the control thread would otherwise wait for its sample.
        // (An ahead solve whose tick then runs no controller, a ground-idle tick or one
        // without a state, is not recorded: replay does not re-run it.)
        if let (Some(_), ControlSource::Primary, Some(_)) = (gain, step.control, u) {
            // The setpoint leaves first (bounded: the I/O loop may be gone).
            if let Some(seen) = queued {
                shared.sent.wait(seen, SENT_WAIT);
            }
            let t_next = trigger.as_ref().map_or(next, |tr| tr.expected(next));
            let predicted = estimator.lock().ok().and_then(|e| {
                let ta = e.apply_time(t_next);
                e.estimate(t_next, ta).map(|est| (ta, est))
            });
            if let Some((ta, est)) = predicted.filter(|(_, e)| !e.model_fallback) {
                let started = Instant::now();
                let xc = controller_state(&est.x, step.slack);
                let ahead = offset_free.ahead(controller.as_mut(), ta, &xc, &reference);
                pending = Some(Pending {
                    ahead,
                    segment: reference.segment,
                    slack: step.slack,
                    solve_ms: started.elapsed().as_secs_f64() * 1e3,
                });
            }
        }
    }
    let _ = tx.send(ToIo::Done(Box::new(out)));
}

/// Whether a command solved ahead against segment `from` may be corrected to one against
/// `to`: the same segment, or two holds with the same yaw (before the autopilot obeys,
/// the engage hold follows the vehicle). The correction's error coordinates take up a
/// constant shift of the reference exactly: the hover model is the same at every position
/// (eq. 33).
fn corrects_to(from: &Segment, to: &Segment) -> bool {
    match (from, to) {
        (Segment::Hold { yaw: a, .. }, Segment::Hold { yaw: b, .. }) => a == b,
        _ => from == to,
    }
}

/// A tick's command solved ahead, with what it was solved for.
struct Pending {
    ahead: Ahead,
    /// The reference segment and cable state it was solved with.
    segment: Segment,
    slack: bool,
    /// Its solve time [ms] (wall clock).
    solve_ms: f64,
}
