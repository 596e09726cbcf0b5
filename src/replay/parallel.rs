//! Solving a replay's recorded ticks on several threads, and the offset-free observer's
//! shifts that such a solve needs in advance. Bit for bit a sequential replay's.

use super::{Parallel, TickIn, MAX_JOBS};
use crate::config::Config;
use crate::fly::output::as_received;
use crate::fly::record::AheadRecord;
use crate::fly::sequencer::{ControlSource, PhaseReference};
use crate::model::{self, Input, Limits};
use crate::mpc::offset_free::TargetShift;
use crate::mpc::{Ahead, Command, Controller, OffsetFree, Reference};

/// The disturbance observer fly ran, re-run on the recorded ticks in their order: each
/// tick's target shift (index = tick index; the default shift where none ran). It takes
/// what fly's took: the tick's recorded state at t + command_delay, frozen where the
/// integrator was and while the cable was slack, and each recorded setpoint as the
/// vehicle got it. The sequential path ([`super::replay`]) runs the same observer inline
/// with the same arguments.
pub(super) fn offset_free_shifts(ticks: &[TickIn], cfg: &Config) -> Vec<TargetShift> {
    let mut of = OffsetFree::new(cfg.fly.offset_free, cfg.model, cfg.limits);
    let mut out = Vec::with_capacity(ticks.len());
    for tk in ticks {
        if let Some(r) = tk.rec.filter(|r| r.source != ControlSource::Idle) {
            of.observe(
                tk.t + cfg.estimator.command_delay,
                &r.xc,
                r.integrate && !r.slack,
            );
        }
        out.push(*of.shift());
        if let Some(c) = tk.sent {
            of.note_command(&as_received(c.rates, c.thrust, &cfg.fly.thrust));
        }
    }
    out
}

/// One tick's command from the controller fly used on it: the LQR on its solver-failsafe
/// ticks, else the configured one. Shared by the sequential and the parallel paths.
pub(super) fn compute(
    controller: &mut dyn Controller,
    lqr: &mut dyn Controller,
    source: ControlSource,
    t: f64,
    xc: &model::State,
    reference: &dyn Reference,
) -> Command {
    if source == ControlSource::Lqr {
        lqr.compute(t, xc, reference)
    } else {
        controller.compute(t, xc, reference)
    }
}

/// A tick's ahead solve as fly ran it (`[fly] solve_ahead`): its record, and the reference
/// it was solved against (the previous tick's segment).
pub(super) type AheadIn<'a> = (&'a AheadRecord, &'a dyn Reference);

/// [`compute`] for a tick that fly may have solved ahead: the ahead QP is solved again on
/// its recorded state and time (it moves the MPC's fallback plan as fly's did, used or
/// not); a used one is corrected to `xc` at `t` through the controller's K₀ and clipped to
/// `limits`, otherwise the tick solves on `xc`. `xc` is the controller's state (any target
/// shift applied); the result is the controller's command (not shifted back).
#[allow(clippy::too_many_arguments)]
pub(super) fn tick_command(
    controller: &mut dyn Controller,
    lqr: &mut dyn Controller,
    source: ControlSource,
    ahead: Option<AheadIn>,
    t: f64,
    xc: &model::State,
    reference: &dyn Reference,
    limits: &Limits,
) -> Command {
    if let Some((rec, solved_against)) = ahead.filter(|_| source == ControlSource::Primary) {
        let a = Ahead::solve(controller, rec.t_plan, &rec.xc, solved_against);
        if let (true, Some(k)) = (rec.used, controller.feedback_gain()) {
            return a.correct(&k, t, xc, reference, limits);
        }
    }
    compute(controller, lqr, source, t, xc, reference)
}

/// The reference segment of the tick before tick `i` (that an ahead solve for tick `i`
/// was solved against).
pub(super) fn previous_segment(
    ticks: &[TickIn],
    i: usize,
) -> Option<crate::fly::sequencer::Segment> {
    i.checked_sub(1)
        .and_then(|j| ticks.get(j))
        .and_then(|k| k.rec)
        .map(|r| r.segment)
}

/// The commands of every tick that runs a controller on its recorded state, solved in
/// `par.jobs` contiguous chunks on as many threads, each at least 2 × `warmup_s` long
/// (index = tick index; None for ground-idle ticks).
///
/// Exact: a controller's command at a tick is a function of the state, the reference and
/// the time (the QP backends start every solve afresh), except that a failed solve falls
/// back on the last good plan of the `fallback_plan_s` before it
/// ([`crate::mpc::MpcController`]). So each chunk first re-runs the ticks of the
/// `warmup_s` (> `fallback_plan_s`) before its first one, and its commands equal a
/// sequential run's. With offset-free control, `offset` holds each tick's target shift
/// (index = tick index, from [`offset_free_shifts`]; empty when off), the envelope and
/// the hover input: the controller runs on the shifted state and its input is shifted
/// back, as in the sequential path.
pub(super) fn solve_chunks(
    ticks: &[TickIn],
    trajectory: &dyn Reference,
    par: &Parallel,
    warmup_s: f64,
    command_delay: f64,
    offset: (&[TargetShift], &Limits, Input),
) -> Vec<Option<Command>> {
    let (shifts, limits, u0) = offset;
    let work: Vec<usize> = ticks
        .iter()
        .enumerate()
        .filter(|(_, k)| k.rec.is_some_and(|r| r.source != ControlSource::Idle))
        .map(|(i, _)| i)
        .collect();
    let mut out: Vec<Option<Command>> = vec![None; ticks.len()];
    if work.is_empty() {
        return out;
    }
    // Chunks of at least 2 × warmup_s of flight, so that the re-run ticks stay at most
    // half of a chunk's work however many threads there are.
    let span = ticks[work[work.len() - 1]].t - ticks[work[0]].t;
    let most = ((span / (2.0 * warmup_s)).floor() as usize).max(1);
    let threads = par.jobs.min(MAX_JOBS).clamp(1, most.min(work.len()));
    let chunk = work.len().div_ceil(threads);
    let work = &work;
    let solved: Vec<Vec<(usize, Command)>> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..work.len())
            .step_by(chunk)
            .map(|start| {
                s.spawn(move || {
                    let (mut controller, mut lqr) = (par.build)();
                    let end = (start + chunk).min(work.len());
                    let t_first = ticks[work[start]].t;
                    let mut from = start;
                    while from > 0 && ticks[work[from - 1]].t >= t_first - warmup_s {
                        from -= 1;
                    }
                    let mut res = Vec::with_capacity(end - start);
                    for (pos, &i) in work.iter().enumerate().take(end).skip(from) {
                        let tk = &ticks[i];
                        let Some(r) = tk.rec else { continue };
                        let reference = PhaseReference {
                            segment: r.segment,
                            trajectory,
                        };
                        let shift = shifts.get(i).copied().unwrap_or_default();
                        let before = PhaseReference {
                            segment: previous_segment(ticks, i).unwrap_or(r.segment),
                            trajectory,
                        };
                        let mut cmd = tick_command(
                            controller.as_mut(),
                            lqr.as_mut(),
                            r.source,
                            tk.ahead.as_ref().map(|a| (a, &before as &dyn Reference)),
                            tk.t + command_delay,
                            &shift.state(&r.xc),
                            &reference,
                            limits,
                        );
                        if !shifts.is_empty() {
                            cmd.u = shift.input(&cmd.u, limits, &u0);
                        }
                        if pos >= start {
                            res.push((i, cmd));
                        }
                    }
                    res
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().unwrap_or_else(|e| std::panic::resume_unwind(e)))
            .collect()
    });
    for (i, cmd) in solved.into_iter().flatten() {
        out[i] = Some(cmd);
    }
    out
}
