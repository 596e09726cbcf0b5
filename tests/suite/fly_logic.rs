//! The pure logic of `slung fly`: the sequencer's phases on scripted states, each failsafe,
//! the z integrator against a thrust miscalibration in closed loop (model::rk4), its
//! anti-windup, and the command output path (hover thrust ≈ 0.79, NaN refused).

use nalgebra::Vector3;
use slung::fly::sequencer::{Segment, HOP_AIRBORNE_FRACTION, HOP_HEIGHT_FRACTION};
use slung::fly::{
    cable_slack, controller_state, to_setpoint, ControlSource, FailsafeReason, FlyConfig,
    Observation, OutputError, Phase, Request, Sequencer, SessionView, ZIntegrator,
    ZIntegratorConfig,
};
use slung::link::session::Handover;
use slung::link::thrust::ThrustModel;
use slung::model::{self, idx, Input, Limits, Params, State};
use slung::mpc::{Controller, FigureEight, Hover, Lqr, LqrController, Reference};

const TICK: f64 = 1.0 / 80.0;

fn session(active: bool, handed_over: bool) -> SessionView {
    SessionView {
        active,
        offboard: active,
        handed_over,
        lost: false,
        heartbeat_age_s: 0.1,
        link_timeout_s: 1.5,
    }
}

/// A tick's input at `t` [s] with the vehicle at `x` and the load at `load` (NED [m]),
/// both measured just now, no fault and no fallback, in `session`.
fn observation(t: f64, x: State, load: Vector3<f64>, session: SessionView) -> Observation {
    Observation {
        t,
        x: Some(x),
        load_position: Some(load),
        vehicle_age_s: 0.0,
        load_age_s: 0.0,
        estimate_fault: None,
        fallback: false,
        session,
        estimate_offset_m: None,
    }
}

/// A vehicle that follows the reference exactly, its load hanging l below it, or resting on
/// the ground (z = 0) when the vehicle is lower than l.
fn kinematic(p: &Params, r: Vector3<f64>, load_xy: Option<[f64; 2]>) -> (State, Vector3<f64>) {
    let mut x = model::hover_state(r);
    let l = p.cable_length;
    let load = if -r.z >= l + 1e-3 {
        Vector3::new(r.x, r.y, r.z + l)
    } else {
        let [lx, ly] = load_xy.unwrap_or([r.x, r.y]);
        Vector3::new(lx, ly, 0.0)
    };
    x[idx::XL] = load.x;
    x[idx::YL] = load.y;
    (x, load)
}

struct Flight {
    phases: Vec<Phase>,
    steps: Vec<(f64, slung::fly::Step, Vector3<f64>, Vector3<f64>)>,
}

/// Fly the sequencer over the kinematic vehicle from `start` until Done (or `t_max`).
/// `tweak` may change each observation (inject faults).
fn fly(
    start: Vector3<f64>,
    duration: f64,
    t_max: f64,
    tweak: &mut dyn FnMut(f64, &mut Observation),
) -> Flight {
    fly_with(FlyConfig::default(), start, duration, t_max, None, tweak)
}

/// [`fly`] with `cfg`, and Ctrl-C at `ctrl_c` [s] if given.
fn fly_with(
    cfg: FlyConfig,
    start: Vector3<f64>,
    duration: f64,
    t_max: f64,
    ctrl_c: Option<f64>,
    tweak: &mut dyn FnMut(f64, &mut Observation),
) -> Flight {
    let p = Params::default();
    let traj = FigureEight::default();
    let mut seq = Sequencer::new(cfg, p, Limits::default(), &traj, duration);
    let mut pos = start;
    let mut active = false;
    let mut handed = false;
    let mut engage_t = None;
    let mut handover_t = None;
    let mut phases = vec![seq.phase()];
    let mut steps = Vec::new();
    let mut load_rest: Option<[f64; 2]> = None;
    let mut t = 0.0;
    while t < t_max {
        let (x, load) = kinematic(&p, pos, load_rest);
        if load.z >= 0.0 && load_rest.is_none() {
            load_rest = Some([load.x, load.y]);
        }
        if load.z < 0.0 {
            load_rest = None;
        }
        let mut o = Observation {
            vehicle_age_s: 0.005,
            load_age_s: 0.005,
            ..observation(t, x, load, session(active, handed))
        };
        tweak(t, &mut o);
        let mut request = None;
        if ctrl_c.is_some_and(|c| t >= c && t < c + TICK / 2.0) {
            request = seq.shutdown(t, &traj);
        }
        let mut s = seq.step(&o, &traj);
        if s.request.is_none() {
            s.request = request;
        }
        match s.request {
            Some(Request::Engage) => {
                engage_t.get_or_insert(t);
            }
            Some(Request::HandOver(_)) => {
                handover_t = Some(t);
                handed = false;
            }
            None => {}
        }
        // The session becomes active 1.5 s after the first engage request, and confirms a
        // hand-over 0.3 s after it was asked.
        if engage_t.is_some_and(|e| t - e > 1.5) {
            active = true;
        }
        if handover_t.is_some_and(|h| t - h > 0.3) {
            handed = true;
        }
        if *phases.last().unwrap() != s.phase {
            phases.push(s.phase);
        }
        // The vehicle is where the reference is (the controller is perfect here).
        if s.control == ControlSource::Primary || s.control == ControlSource::Lqr {
            pos = seq.reference(&traj).position(t);
        }
        steps.push((t, s.clone(), pos, load));
        if s.phase == Phase::Done {
            break;
        }
        t += TICK;
    }
    Flight { phases, steps }
}

#[test]
fn full_sequence_from_the_ground() {
    let start = Vector3::new(0.5, -0.5, 0.0);
    let f = fly(start, 10.0, 200.0, &mut |_, _| {});
    assert_eq!(
        f.phases,
        vec![
            Phase::WaitState,
            Phase::Engage,
            Phase::Takeoff,
            Phase::Ramp,
            Phase::Track,
            Phase::Hover,
            Phase::Lower,
            Phase::Sidestep,
            Phase::Land,
            Phase::Handover,
            Phase::Done
        ]
    );
    let cfg = FlyConfig::default();
    let p = Params::default();
    // On the ground: idle, cable slack; the controller sees the load below the vehicle.
    let s0 = &f.steps[0].1;
    assert_eq!(s0.control, ControlSource::Idle);
    assert!(s0.slack);
    // Takeoff is vertical from where the vehicle stood.
    for (_, s, pos, _) in f.steps.iter().filter(|x| x.1.phase == Phase::Takeoff) {
        assert!((pos.x - start.x).abs() < 1e-9 && (pos.y - start.y).abs() < 1e-9);
        assert_eq!(s.control, ControlSource::Primary);
        assert!(!s.integrate, "integrator frozen during takeoff");
    }
    // Reference speed bounded during the ramps.
    let mut vmax: f64 = 0.0;
    for w in f.steps.windows(2) {
        // (Hover starts by braking from the trajectory's speed: see
        // end_of_track_comes_to_rest_along_the_path_before_the_return.)
        if matches!(w[1].1.phase, Phase::Ramp | Phase::Hover | Phase::Sidestep)
            && w[0].1.phase == w[1].1.phase
            && !matches!(w[1].1.segment, Segment::Brake { .. })
        {
            vmax = vmax.max((w[1].2 - w[0].2).norm() / TICK);
        }
    }
    assert!(vmax <= cfg.ramp_speed_m_s + 1e-6, "ramp speed {vmax}");
    assert!(vmax > 0.9 * cfg.ramp_speed_m_s, "the ramps moved: {vmax}");
    // Track lasts the duration, starting at the trajectory's first point.
    let track: Vec<_> = f
        .steps
        .iter()
        .filter(|x| x.1.phase == Phase::Track)
        .collect();
    let dur = track.last().unwrap().0 - track[0].0;
    assert!((dur - 10.0).abs() < 2.0 * TICK, "track for {dur} s");
    assert!((track[0].2 - FigureEight::default().position(0.0)).norm() < 1e-6);
    // The load touched down before the sidestep, and the vehicle ends ≥ l/2 away from it.
    let side_start = f
        .steps
        .iter()
        .find(|x| x.1.phase == Phase::Sidestep)
        .unwrap();
    assert_eq!(
        side_start.3.z, 0.0,
        "load on the ground before moving sideways"
    );
    let last = f.steps.last().unwrap();
    let d = ((last.2.x - last.3.x).powi(2) + (last.2.y - last.3.y).powi(2)).sqrt();
    assert!(
        d >= 0.5 * p.cable_length,
        "vehicle lands {d} m from the load"
    );
    assert!(-last.2.z <= cfg.land_height_m + 1e-6);
    // The final request was the autopilot's land mode.
    let ho = f.steps.iter().rev().find_map(|x| x.1.request).unwrap();
    assert_eq!(ho, Request::HandOver(Handover::Land));
    assert_eq!(last.1.control, ControlSource::Stop);
}

#[test]
fn airborne_start_skips_takeoff_and_ramps_from_the_vehicle() {
    let start = Vector3::new(1.0, 1.0, -2.0);
    let f = fly(start, 5.0, 200.0, &mut |_, _| {});
    assert_eq!(
        &f.phases[..4],
        &[Phase::WaitState, Phase::Engage, Phase::Ramp, Phase::Track]
    );
    let ramp = f.steps.iter().find(|x| x.1.phase == Phase::Ramp).unwrap();
    assert!(
        (ramp.2 - start).norm() < 0.5 * TICK + 1e-9,
        "ramp starts at the vehicle"
    );
    // Airborne while engaging: the controller holds (not idle thrust).
    let eng = f.steps.iter().find(|x| x.1.phase == Phase::Engage).unwrap();
    assert_eq!(eng.1.control, ControlSource::Primary);
}

#[test]
fn waits_for_fresh_state_of_both_bodies() {
    let f = fly(Vector3::new(0.0, 0.0, 0.0), 5.0, 3.0, &mut |_, o| {
        o.load_age_s = 1.0;
    });
    assert_eq!(f.phases, vec![Phase::WaitState]);
    let f = fly(Vector3::new(0.0, 0.0, 0.0), 5.0, 3.0, &mut |_, o| {
        o.load_position = None;
    });
    assert_eq!(f.phases, vec![Phase::WaitState]);
}

fn track_with_fault(fault: &mut dyn FnMut(f64, &mut Observation)) -> Flight {
    // Airborne start: engaged at ~1.5 s, ramp of < 1 s, track from ~3 s.
    fly(Vector3::new(0.0, 0.0, -1.5), 20.0, 20.0, &mut |t, o| {
        if t >= 5.0 {
            fault(t, o)
        }
    })
}

fn fired(f: &Flight) -> Vec<(f64, FailsafeReason)> {
    f.steps
        .iter()
        .filter_map(|x| x.1.failsafe.clone().map(|r| (x.0, r)))
        .collect()
}

fn requests(f: &Flight) -> Vec<(f64, Request)> {
    f.steps
        .iter()
        .filter_map(|x| x.1.request.map(|r| (x.0, r)))
        .filter(|x| x.1 != Request::Engage)
        .collect()
}

/// The failsafe's response: a hold requested first, then land `failsafe_hold_s` later.
fn assert_holds_then_lands(f: &Flight, cfg: &FlyConfig) {
    let rq = requests(f);
    assert_eq!(rq[0].1, Request::HandOver(Handover::Hold));
    assert_eq!(rq[1].1, Request::HandOver(Handover::Land));
    assert!((rq[1].0 - rq[0].0 - cfg.failsafe_hold_s).abs() < 2.0 * TICK);
}

#[test]
fn stale_mocap_holds_then_lands() {
    let cfg = FlyConfig::default();
    let f = track_with_fault(&mut |t, o| {
        o.vehicle_age_s = t - 5.0 + 0.005;
    });
    let fs = fired(&f);
    assert_eq!(fs.len(), 1);
    let (t_fire, r) = &fs[0];
    assert!(matches!(
        r,
        FailsafeReason::StaleMocap {
            body: "vehicle",
            ..
        }
    ));
    assert!(
        (*t_fire - 5.0 - cfg.mocap_max_age_s).abs() < 2.0 * TICK,
        "fires when the sample is older than mocap_max_age_s: {t_fire}"
    );
    assert_holds_then_lands(&f, &cfg);
    assert!(f.phases.contains(&Phase::FailsafeHold) && f.phases.contains(&Phase::FailsafeLand));
    assert_eq!(*f.phases.last().unwrap(), Phase::Done);
}

/// An estimate fault on the ground keeps the vehicle there: no take-off into a failsafe
/// that would answer the fault on its first tick. Found on PX4 SIH with `vehicle_source =
/// "autopilot"`: PX4 armed while the load's track still carried the gate rejections of
/// EKF2's converging, and the take-off ended at once in the load-gate failsafe (hold,
/// land). Here the fault lasts the first 6 s: the full sequence follows it, with no failsafe.
#[test]
fn no_take_off_on_an_estimate_the_failsafes_would_refuse() {
    use slung::estimator::EstimateFault;
    let fault = EstimateFault::LoadTrackLost {
        rejected: 26,
        samples: 128,
        seconds: 2.0,
    };
    let start = Vector3::new(0.0, 0.0, 0.0);
    let f = fly(start, 10.0, 200.0, &mut |t, o| {
        if t < 6.0 {
            o.estimate_fault = Some(fault);
        }
    });
    assert!(fired(&f).is_empty(), "{:?}", fired(&f));
    assert!(!f.phases.contains(&Phase::FailsafeHold), "{:?}", f.phases);
    assert_eq!(*f.phases.last().unwrap(), Phase::Done);
    let first = |f: &Flight, p: Phase| {
        f.steps
            .iter()
            .find(|x| x.1.phase == p)
            .map(|x| x.0)
            .unwrap_or_else(|| panic!("no {p:?}: {:?}", f.phases))
    };
    // Engaged once the fault cleared, and took off as long after as without a fault.
    let clean = fly(start, 10.0, 200.0, &mut |_, _| {});
    let (engage, takeoff) = (first(&f, Phase::Engage), first(&f, Phase::Takeoff));
    let delay = first(&clean, Phase::Takeoff) - first(&clean, Phase::Engage);
    assert!(
        (6.0..6.0 + 1.5 * TICK).contains(&engage),
        "engaged at {engage} s"
    );
    assert!(
        (takeoff - engage - delay).abs() < 1.5 * TICK,
        "took off {} s after engaging, against {delay} s without the fault",
        takeoff - engage
    );
    assert!(f.phases.contains(&Phase::Track), "{:?}", f.phases);
}

/// Samples keep arriving, but the estimator says its estimate is not to be flown on (the
/// load observer diverged, or the cable is not the configured length): the same response
/// as stale mocap, at the first such tick, with the estimator's words in the reason.
#[test]
fn an_estimate_fault_holds_then_lands_with_the_estimators_reason() {
    use slung::estimator::EstimateFault;
    let cfg = FlyConfig::default();
    let fault = EstimateFault::LiftedTooLow {
        height_m: 1.0,
        cable_length_m: 1.3,
    };
    let f = track_with_fault(&mut |_, o| o.estimate_fault = Some(fault));
    let fs = fired(&f);
    assert_eq!(fs.len(), 1, "{fs:?}");
    assert_eq!(fs[0].1, FailsafeReason::Estimate(fault));
    assert!(
        (fs[0].0 - 5.0).abs() < 1.5 * TICK,
        "fires at once: {}",
        fs[0].0
    );
    assert_eq!(
        fs[0].1.to_string(),
        "estimate: the load's weight came onto the vehicle 1.00 m above the ground, but \
         [model] cable_length is 1.30 m: the cable is shorter than the config's, or the load \
         lay more than 0.57 m beside the vehicle (the load is not tracked; `slung identify` \
         measures l)"
    );
    assert_holds_then_lands(&f, &cfg);
    assert_eq!(*f.phases.last().unwrap(), Phase::Done);
}

/// Both bodies' samples are fresh, but the estimator gives no state (its model's prediction
/// from them is not finite): a hold at once, then land, and the reason says so. On
/// ArduCopter SITL this was reported as "stale mocap: no vehicle sample for inf s" while
/// the vehicle's samples arrived at 50 Hz (the ages came from the missing estimate).
#[test]
fn fresh_samples_without_an_estimate_hold_with_that_reason_not_stale_mocap() {
    let cfg = FlyConfig::default();
    let f = track_with_fault(&mut |_, o| {
        o.x = None;
        o.load_position = None;
    });
    let fs = fired(&f);
    assert_eq!(fs.len(), 1, "{fs:?}");
    assert_eq!(
        fs[0].1,
        FailsafeReason::NoEstimate {
            vehicle_age_s: 0.005,
            load_age_s: 0.005
        }
    );
    assert!((fs[0].0 - 5.0).abs() < 1.5 * TICK, "at once: {}", fs[0].0);
    assert_eq!(
        fs[0].1.to_string(),
        "estimate: no finite state from fresh samples (vehicle 0.005 s, load 0.005 s old): \
         the model's prediction from them is not finite"
    );
    assert_holds_then_lands(&f, &cfg);
    // Without an estimate and with old samples, it is stale mocap, as before.
    let f = track_with_fault(&mut |_, o| {
        o.x = None;
        o.load_position = None;
        o.vehicle_age_s = f64::INFINITY;
        o.load_age_s = f64::INFINITY;
    });
    let fs = fired(&f);
    assert_eq!(
        fs[0].1.to_string(),
        "stale mocap: no vehicle sample for inf s"
    );
}

#[test]
fn link_loss_requests_land() {
    let f = track_with_fault(&mut |t, o| {
        o.session.heartbeat_age_s = t - 5.0 + 0.1;
    });
    let fs = fired(&f);
    assert!(matches!(fs[0].1, FailsafeReason::LinkLost { .. }), "{fs:?}");
    assert!((fs[0].0 - (5.0 + 1.5 - 0.1)).abs() < 2.0 * TICK);
    assert_eq!(requests(&f)[0].1, Request::HandOver(Handover::Land));
    assert!(f.phases.contains(&Phase::FailsafeLand));
    // Commands keep streaming (LQR hold) until the hand-over is confirmed.
    let after = f
        .steps
        .iter()
        .find(|x| x.1.phase == Phase::FailsafeLand)
        .unwrap();
    assert_eq!(after.1.control, ControlSource::Lqr);
}

#[test]
fn repeated_solver_fallbacks_hold_with_the_lqr_then_land() {
    let cfg = FlyConfig::default();
    let n = cfg.max_consecutive_fallbacks as usize;
    // N − 1 consecutive fallbacks, then a good tick, repeatedly: never fires.
    let mut k = 0usize;
    let f = track_with_fault(&mut |_, o| {
        o.fallback = k % n != n - 1;
        k += 1;
    });
    assert!(fired(&f).is_empty(), "{:?}", fired(&f));
    // N consecutive: fires.
    let f = track_with_fault(&mut |_, o| o.fallback = true);
    let fs = fired(&f);
    assert_eq!(fs[0].1, FailsafeReason::SolverFallbacks { n: n as u32 });
    assert!((fs[0].0 - (5.0 + (n - 1) as f64 * TICK)).abs() < 1e-6);
    let hold = f
        .steps
        .iter()
        .find(|x| x.1.phase == Phase::FailsafeHold)
        .unwrap();
    assert_eq!(hold.1.control, ControlSource::Lqr, "hold via the LQR");
    let rq = requests(&f);
    assert_eq!(rq[0].1, Request::HandOver(Handover::Land), "then land");
    assert!((rq[0].0 - fs[0].0 - cfg.failsafe_hold_s).abs() < 2.0 * TICK);
}

#[test]
fn geofence_holds_then_lands() {
    let f = track_with_fault(&mut |_, o| {
        if let Some(x) = o.x.as_mut() {
            x[idx::X] = 3.6;
        }
    });
    let fs = fired(&f);
    assert!(
        matches!(&fs[0].1, FailsafeReason::Geofence { rule, .. } if rule.contains("geofence_x_m")),
        "{fs:?}"
    );
    assert_eq!(requests(&f)[0].1, Request::HandOver(Handover::Hold));
    // Table 1 z bound: higher than 4 m.
    let f = track_with_fault(&mut |_, o| {
        if let Some(x) = o.x.as_mut() {
            x[idx::Z] = -4.1;
        }
    });
    assert!(
        matches!(&fired(&f)[0].1, FailsafeReason::Geofence { rule, .. } if rule.contains("z_min"))
    );
}

/// The figure-eight flown from an airborne start; Ctrl-C at `at` [s].
fn ctrl_c_in_track(
    cfg: FlyConfig,
    at: f64,
    tweak: &mut dyn FnMut(f64, &mut Observation),
) -> Flight {
    fly_with(
        cfg,
        Vector3::new(0.0, 0.0, -1.5),
        30.0,
        60.0,
        Some(at),
        tweak,
    )
}

#[test]
fn ctrl_c_in_flight_stops_along_the_path_then_hands_over_at_rest() {
    // Ctrl-C 10 s into the figure-eight's track (which starts ≈ 3 s after engage + settle):
    // find a tick at the crossing's full speed instead, by first flying without it.
    let f = fly_with(
        FlyConfig::default(),
        Vector3::new(0.0, 0.0, -1.5),
        30.0,
        60.0,
        None,
        &mut |_, _| {},
    );
    let speed = |steps: &[(f64, slung::fly::Step, Vector3<f64>, Vector3<f64>)], i: usize| {
        (steps[i + 1].2 - steps[i - 1].2).norm() / (2.0 * TICK)
    };
    let track: Vec<usize> = (1..f.steps.len() - 1)
        .filter(|&i| f.steps[i].1.phase == Phase::Track)
        .collect();
    let fastest = *track
        .iter()
        .max_by(|&&a, &&b| speed(&f.steps, a).total_cmp(&speed(&f.steps, b)))
        .unwrap();
    let (t_c, v_c) = (f.steps[fastest].0, speed(&f.steps, fastest));
    // The figure-eight's top speed, a ω √2 = 1.13 m/s, at the crossing.
    assert!((v_c - 2.0 * 0.4 * 2f64.sqrt()).abs() < 0.01, "{v_c}");

    let cfg = FlyConfig::default();
    let (decel, settle) = (cfg.stop_decel_m_s2, cfg.shutdown_settle_s);
    let f = ctrl_c_in_track(cfg, t_c, &mut |_, _| {});
    let stop: Vec<&(f64, slung::fly::Step, Vector3<f64>, Vector3<f64>)> = f
        .steps
        .iter()
        .filter(|s| s.1.phase == Phase::Stop)
        .collect();
    assert!(
        f.phases
            .ends_with(&[Phase::Track, Phase::Stop, Phase::Handover, Phase::Done]),
        "{:?}",
        f.phases
    );
    // No request while stopping; the hold's request once at rest for `settle`.
    assert!(stop.iter().all(|s| s.1.request.is_none()));
    let handover = f
        .steps
        .iter()
        .find(|s| s.1.phase == Phase::Handover)
        .unwrap();
    assert_eq!(handover.1.request, Some(Request::HandOver(Handover::Hold)));
    let took = handover.0 - t_c;
    let planned = v_c / decel + settle;
    assert!((took - planned).abs() < 2.0 * TICK, "{took} vs {planned}");
    // The reference (the perfect vehicle's path) is continuous at Ctrl-C, in position and
    // velocity, and decelerates at `decel`, never more, to rest.
    let i0 = f
        .steps
        .iter()
        .position(|s| s.1.phase == Phase::Stop)
        .unwrap();
    let p: Vec<Vector3<f64>> = f.steps[i0 - 2..].iter().map(|s| s.2).collect();
    let v: Vec<Vector3<f64>> = p.windows(2).map(|w| (w[1] - w[0]) / TICK).collect();
    assert!(
        (v[1] - v[0]).norm() / TICK <= decel * 1.05,
        "{:?} {:?}",
        v[0],
        v[1]
    );
    let a_max = v
        .windows(2)
        .map(|w| (w[1] - w[0]).norm() / TICK)
        .fold(0.0, f64::max);
    assert!(a_max <= decel * 1.05, "deceleration {a_max} m/s²");
    let rest = stop.last().unwrap().2;
    let travelled = (rest - p[1]).norm();
    assert!(
        (travelled - v_c * v_c / (2.0 * decel)).abs() < 0.02,
        "stopping distance {travelled} m"
    );
    assert!(
        stop.iter().all(|s| s.1.integrate),
        "the z integrator keeps integrating"
    );

    // 0: hand over at once, moving.
    let cfg = FlyConfig {
        stop_decel_m_s2: 0.0,
        ..FlyConfig::default()
    };
    let f = ctrl_c_in_track(cfg, t_c, &mut |_, _| {});
    assert!(!f.phases.contains(&Phase::Stop), "{:?}", f.phases);
    let h = f
        .steps
        .iter()
        .find(|s| s.1.phase == Phase::Handover)
        .unwrap();
    assert!((h.0 - t_c).abs() < TICK, "{}", h.0);

    // A failsafe while stopping: the autopilot's hold at once, and the hand-over to the
    // shutdown mode rather than the failsafe's land.
    let f = ctrl_c_in_track(FlyConfig::default(), t_c, &mut |t, o| {
        if t > t_c + 0.5 {
            o.load_age_s = 1.0;
        }
    });
    assert!(
        f.phases
            .ends_with(&[Phase::Stop, Phase::Handover, Phase::Done]),
        "{:?}",
        f.phases
    );
    let reqs: Vec<Request> = f.steps.iter().filter_map(|s| s.1.request).collect();
    assert!(
        !reqs.contains(&Request::HandOver(Handover::Land)),
        "{reqs:?}"
    );
    let fs = f.steps.iter().find(|s| s.1.failsafe.is_some()).unwrap();
    assert!(matches!(
        fs.1.failsafe,
        Some(FailsafeReason::StaleMocap { body: "load", .. })
    ));
    assert_eq!(fs.1.phase, Phase::Handover);
    assert_eq!(fs.1.request, Some(Request::HandOver(Handover::Hold)));
    assert!(fs.0 - t_c < 0.5 + 2.0 * TICK, "{}", fs.0 - t_c);
}

/// At the end of the trajectory the reference comes to rest along its path at
/// `stop_decel_m_s2` before it lines back to the first point: no velocity step (ArduCopter
/// pitched to 26–33°, beyond Table 1's 30°, at the old step from the figure-eight's speed
/// to the ramp's).
#[test]
fn end_of_track_comes_to_rest_along_the_path_before_the_return() {
    let decel = FlyConfig::default().stop_decel_m_s2;
    // 10 s of figure-eight: it ends at s = 0.4 (10 − 2) = 3.2 rad, near the crossing.
    let f = fly(Vector3::new(0.0, 0.0, -1.5), 10.0, 200.0, &mut |_, _| {});
    let i0 = f
        .steps
        .iter()
        .position(|s| s.1.phase == Phase::Hover)
        .unwrap();
    let p: Vec<Vector3<f64>> = f.steps[i0 - 3..i0 + 400].iter().map(|s| s.2).collect();
    let v: Vec<Vector3<f64>> = p.windows(2).map(|w| (w[1] - w[0]) / TICK).collect();
    assert!(
        v[1].norm() > 1.0,
        "at speed when the track ends: {}",
        v[1].norm()
    );
    let a: Vec<f64> = v.windows(2).map(|w| (w[1] - w[0]).norm() / TICK).collect();
    // Braking: |a| ≤ decel while the speed falls to zero (≈ 1.1 s); then the line starts.
    // (The last tick of the brake moves ½ decel δ² ≈ 0.08 mm: a speed of 6 mm/s.)
    let stop = v
        .iter()
        .position(|v| v.norm() < 0.01)
        .expect("comes to rest");
    assert!(
        (stop as f64 * TICK - v[1].norm() / decel).abs() < 3.0 * TICK,
        "{stop}"
    );
    let a_max = a[..stop - 1].iter().cloned().fold(0.0, f64::max);
    assert!(a_max <= decel * 1.05, "deceleration {a_max} m/s²");
    // Then back to the first point at the ramp speed.
    let ramp = FlyConfig::default().ramp_speed_m_s;
    assert!(
        (v[stop + 5].norm() - ramp).abs() < 1e-6,
        "{}",
        v[stop + 5].norm()
    );
    assert!(f.phases.contains(&Phase::Lower), "{:?}", f.phases);
}

/// `vehicle_source = "autopilot"` with a tracked load: fly does not engage while the
/// autopilot's vehicle position is more than 0.1 m from the mocap's (on PX4 SIH on vision,
/// EKF2 was 4.04 m off when PX4 first allowed arming), and engages once they agree.
#[test]
fn no_engage_while_the_autopilots_estimate_and_the_mocap_disagree() {
    use slung::fly::agreement::AGREEMENT_M;
    let p = Params::default();
    let traj = Hover::default();
    let mut seq = Sequencer::new(FlyConfig::default(), p, Limits::default(), &traj, 10.0);
    let (x, load) = kinematic(&p, Vector3::new(0.0, 0.0, -1.5), None);
    let obs = |t: f64, d: Option<f64>| Observation {
        estimate_offset_m: d,
        ..observation(t, x, load, session(false, false))
    };
    for (k, d) in [4.04, 0.5, AGREEMENT_M + 0.01].into_iter().enumerate() {
        let s = seq.step(&obs(k as f64 * 0.0125, Some(d)), &traj);
        assert_eq!(s.phase, Phase::WaitState, "{d} m apart");
        assert_eq!(s.request, None);
    }
    let s = seq.step(&obs(0.05, Some(AGREEMENT_M - 0.01)), &traj);
    assert_eq!(s.phase, Phase::Engage);
    assert_eq!(s.request, Some(Request::Engage));
}

#[test]
fn shutdown_hands_over_to_the_configured_mode() {
    let p = Params::default();
    let traj = Hover::default();
    let mut seq = Sequencer::new(FlyConfig::default(), p, Limits::default(), &traj, 10.0);
    assert_eq!(
        seq.shutdown(0.0, &traj),
        None,
        "nothing to hand over before engaging"
    );
    let mut seq = Sequencer::new(FlyConfig::default(), p, Limits::default(), &traj, 10.0);
    let (x, load) = kinematic(&p, Vector3::new(0.0, 0.0, -1.5), None);
    let o = observation(0.0, x, load, session(false, false));
    seq.step(&o, &traj);
    assert_eq!(seq.phase(), Phase::Engage);
    assert_eq!(
        seq.shutdown(0.1, &traj),
        Some(Request::HandOver(Handover::Hold))
    );
    assert_eq!(seq.phase(), Phase::Handover);
}

#[test]
fn slack_cable_feeds_the_load_below_the_vehicle() {
    let p = Params::default();
    let cfg = FlyConfig::default();
    let mut x = model::hover_state(Vector3::new(1.0, 2.0, -0.5));
    x[idx::U] = 0.3;
    x[idx::XL] = 1.4;
    x[idx::YL] = 2.0;
    x[idx::UL] = -0.2;
    let load = Vector3::new(1.4, 2.0, 0.0);
    assert!(cable_slack(&cfg, &p, &x, &load), "load on the ground");
    let xc = controller_state(&x, true);
    assert_eq!((xc[idx::XL], xc[idx::YL]), (1.0, 2.0));
    assert!((xc[idx::UL] - 0.3).abs() < 1e-12 && xc[idx::VL].abs() < 1e-12);
    // Taut: hanging l below.
    let x = model::hover_state(Vector3::new(0.0, 0.0, -1.5));
    assert!(!cable_slack(&cfg, &p, &x, &Vector3::new(0.0, 0.0, -0.5)));
    assert_eq!(controller_state(&x, false), x);
}

// ---------------------------------------------------------------------------------------
// z integrator
// ---------------------------------------------------------------------------------------

/// Hover at z* = −1.5 with the LQR for 40 s on the nonlinear model, with the plant's thrust
/// 10 % below the command (miscalibration). Returns the mean |z − z*| over the last 5 s.
fn hover_error(integrator: bool) -> f64 {
    let p = Params::default();
    let limits = Limits::default();
    let c = slung::mpc::ControllerConfig::default();
    let lqr = Lqr::new(&p, &limits, &c.q_x, &c.q_u).unwrap();
    let mut ctl = LqrController::new(lqr, limits);
    let reference = Hover::default();
    let zcfg = ZIntegratorConfig {
        enabled: integrator,
        ..Default::default()
    };
    let mut zi = ZIntegrator::new();
    let mut x = model::hover_state(reference.position(0.0));
    let (mut sum, mut n) = (0.0, 0);
    let steps = (40.0 / TICK) as usize;
    for k in 0..steps {
        let t = k as f64 * TICK;
        let cmd = ctl.compute(t, &x, &reference);
        let u = zi.apply(
            &zcfg,
            TICK,
            x[idx::Z] - reference.position(t).z,
            &cmd.u,
            &limits,
            true,
        );
        let mut u_plant: Input = u;
        u_plant[idx::FT] *= 0.9;
        for _ in 0..5 {
            x = model::rk4(&p, &x, &u_plant, TICK / 5.0);
        }
        if t >= 35.0 {
            sum += (x[idx::Z] - reference.position(t).z).abs();
            n += 1;
        }
    }
    sum / n as f64
}

#[test]
fn integrator_removes_a_10_percent_thrust_miscalibration() {
    let with = hover_error(true);
    let without = hover_error(false);
    eprintln!("steady hover |z - z*|: with integrator {with:.4} m, without {without:.4} m");
    assert!(with < 0.02, "with the integrator: {with} m");
    assert!(without > 0.05, "without: {without} m");
    assert!(without > 5.0 * with);
}

#[test]
fn anti_windup_bounds_the_correction() {
    let limits = Limits::default();
    let cfg = ZIntegratorConfig::default();
    let mut zi = ZIntegrator::new();
    let u = Input::new(0.0, 0.0, 0.0, 11.0);
    // A large steady error for 100 s: the correction stays clamped.
    for _ in 0..8000 {
        let out = zi.apply(&cfg, TICK, 2.0, &u, &limits, true);
        assert!(out[idx::FT] <= 11.0 + cfg.max_correction_n + 1e-9);
    }
    assert!((zi.correction_n(&cfg) - cfg.max_correction_n).abs() < 1e-9);
    // Recovery after the error flips: no wound-up integral to unwind beyond the clamp.
    let mut ticks = 0;
    while zi.correction_n(&cfg) > 0.0 {
        zi.apply(&cfg, TICK, -2.0, &u, &limits, true);
        ticks += 1;
    }
    let t_unwind = ticks as f64 * TICK;
    let expected = cfg.max_correction_n / (cfg.k_i * 2.0);
    assert!(t_unwind <= expected + 2.0 * TICK, "unwinds in {t_unwind} s");
    // Conditional integration: with the thrust saturated high, a positive error does not
    // integrate at all.
    let mut zi = ZIntegrator::new();
    let u_max = Input::new(0.0, 0.0, 0.0, limits.thrust_max);
    for _ in 0..800 {
        let out = zi.apply(&cfg, TICK, 1.0, &u_max, &limits, true);
        assert!(out[idx::FT] <= limits.thrust_max);
    }
    assert_eq!(zi.correction_n(&cfg), 0.0);
    // Inactive (ground, takeoff): no integration.
    let mut zi = ZIntegrator::new();
    zi.apply(&cfg, 1.0, 1.0, &u, &limits, false);
    assert_eq!(zi.correction_n(&cfg), 0.0);
}

// ---------------------------------------------------------------------------------------
// Output path
// ---------------------------------------------------------------------------------------

#[test]
fn hover_thrust_normalises_to_0_79() {
    let p = Params::default();
    let sp = to_setpoint(
        &model::hover_input(&p),
        &Limits::default(),
        &ThrustModel::default(),
    )
    .unwrap();
    let expected = (0.93 + 0.2) * 9.81 / 14.0;
    assert!((sp.thrust() - expected).abs() < 1e-12);
    assert!((sp.thrust() - 0.792).abs() < 1e-3);
    let m = sp.to_message(
        slung::link::messages::Target {
            system: 1,
            component: 1,
        },
        0,
    );
    match m {
        slung::link::MavMessage::SET_ATTITUDE_TARGET(d) => {
            assert_eq!(d.type_mask.bits(), 128);
            assert!((d.thrust - 0.7918).abs() < 1e-4);
        }
        _ => panic!("not SET_ATTITUDE_TARGET"),
    }
}

#[test]
fn nan_never_leaves_and_commands_are_clamped() {
    let l = Limits::default();
    let tm = ThrustModel::default();
    for i in 0..4 {
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            let mut u = Input::new(0.0, 0.0, 0.0, 11.0);
            u[i] = bad;
            assert!(matches!(
                to_setpoint(&u, &l, &tm),
                Err(OutputError::NonFinite { .. })
            ));
        }
    }
    let sp = to_setpoint(&Input::new(10.0, -10.0, 4.0, 30.0), &l, &tm).unwrap();
    let pi = std::f64::consts::PI;
    assert_eq!(sp.rates(), [pi, -pi, pi]);
    assert_eq!(sp.thrust(), 1.0);
    let sp = to_setpoint(&Input::new(0.0, 0.0, 0.0, -3.0), &l, &tm).unwrap();
    assert_eq!(sp.thrust(), 0.0);
}

#[test]
fn fly_config_validation() {
    let p = Params::default();
    let l = Limits::default();
    FlyConfig::default().validate("fly", &p, &l).unwrap();
    let c = FlyConfig {
        sidestep_m: [0.3, 0.0],
        ..Default::default()
    };
    let e = c.validate("fly", &p, &l).unwrap_err();
    assert_eq!(e.field, "fly.sidestep_m");
    assert!(e.reason.contains("l/2"));
    let c = FlyConfig {
        thrust: ThrustModel::linear(10.0),
        ..Default::default()
    };
    assert_eq!(
        c.validate("fly", &p, &l).unwrap_err().field,
        "fly.thrust.max_thrust_n"
    );
    let c = FlyConfig {
        stop_decel_m_s2: 0.1,
        ..Default::default()
    };
    let e = c.validate("fly", &p, &l).unwrap_err();
    assert_eq!(e.field, "fly.stop_decel_m_s2");
    assert!(
        e.reason.contains("0 (hand over at once) or at least 0.2"),
        "{}",
        e.reason
    );
    let e = toml::from_str::<FlyConfig>("ramp_speed = 1.0").unwrap_err();
    assert!(e.to_string().contains("ramp_speed"));
    let c: FlyConfig = toml::from_str("ramp_speed_m_s = 0.3\n[z_integrator]\nk_i = 2.0").unwrap();
    assert_eq!(c.ramp_speed_m_s, 0.3);
    assert_eq!(c.z_integrator.k_i, 2.0);
}

#[test]
fn fly_settings_file_sections() {
    use slung::fly::run::FlySettings;
    let s = FlySettings::from_toml_str(
        "[model]\nm_l = 0.25\n[fly]\nramp_speed_m_s = 0.4\n[estimator]\nstale_after = 0.3\n",
        "t.toml",
    )
    .unwrap();
    assert_eq!(s.config.model.m_l, 0.25);
    assert_eq!(s.fly.ramp_speed_m_s, 0.4);
    assert_eq!(s.estimator.stale_after, 0.3);
    let e = FlySettings::from_toml_str("[fly]\nbogus = 1\n", "t.toml").unwrap_err();
    assert!(
        e.to_string().contains("unknown field `bogus`") && e.to_string().contains("line 2"),
        "{e}"
    );
    let e = FlySettings::from_toml_str("[fly]\nsidestep_m = [0.1, 0.1]\n", "t.toml").unwrap_err();
    assert!(e.to_string().contains("fly.sidestep_m"), "{e}");
    let e = FlySettings::from_toml_str("[limits]\nbogus = 1\n", "t.toml").unwrap_err();
    assert!(e.to_string().contains("bogus"), "{e}");
}

#[test]
fn airborne_while_engaging_never_idles_even_when_the_load_touches_down() {
    // The autopilot's own hold lets the vehicle sink (say a thrust miscalibration) until the
    // load rests on the ground: the vehicle is still flying, so the command stays the
    // controller's (never idle thrust), and once the session is active it climbs (takeoff).
    let p = Params::default();
    let traj = Hover::default();
    let mut seq = Sequencer::new(FlyConfig::default(), p, Limits::default(), &traj, 10.0);
    let mut t = 0.0;
    let mut z = -1.5;
    let mut last = None;
    while t < 4.0 {
        z = (z + 0.25 * TICK).min(-0.95); // sinks to 0.95 m height: load on the ground
        let (x, load) = kinematic(&p, Vector3::new(0.0, 0.0, z), None);
        let o = observation(t, x, load, session(t > 3.0, false));
        let s = seq.step(&o, &traj);
        if s.phase == Phase::Engage {
            assert_eq!(s.control, ControlSource::Primary, "at t = {t}, z = {z}");
        }
        last = Some(s);
        t += TICK;
    }
    let s = last.unwrap();
    assert_eq!(
        s.phase,
        Phase::Takeoff,
        "slack at engage: climbs to lift the load"
    );
    assert!(s.slack);
}

/// A load resting 0.7 m beside the vehicle (where a side-stepped landing leaves it): the
/// take-off climbs to 0.3 l, moves sideways (once up) to above the load, the cable slack,
/// then climbs vertically from there, so that the load lifts from straight below (from
/// 0.7 m beside it would start swinging at asin(0.7 / l) = 44°: on ArduCopter's payload,
/// roll to 32° and a 21° swing in the hover that followed).
#[test]
fn a_load_resting_beside_is_hopped_over_before_the_climb() {
    let start = Vector3::new(0.0, 0.0, 0.0);
    let beside = Vector3::new(0.7, 0.0, 0.0);
    let p = Params::default();
    let cfg = FlyConfig::default();
    let f = fly(start, 5.0, 200.0, &mut |_, o| {
        let x = o.x.as_mut().unwrap();
        if -x[idx::Z] < p.cable_length + 1e-3 && o.t < 20.0 {
            x[idx::XL] = beside.x;
            x[idx::YL] = beside.y;
            o.load_position = Some(beside);
        }
    });
    assert!(f.phases.contains(&Phase::Ramp), "{:?}", f.phases);
    let takeoff: Vec<_> = f
        .steps
        .iter()
        .filter(|x| x.1.phase == Phase::Takeoff)
        .collect();
    // Over the load before it climbs above the hop's height, the cable slack all the way.
    let hop_top = HOP_HEIGHT_FRACTION * p.cable_length;
    let mut over = false;
    for (_, s, pos, _) in &takeoff {
        let d = (pos - beside).norm();
        if -pos.z < HOP_AIRBORNE_FRACTION * hop_top - 1e-6 {
            assert!(
                pos.x.abs() < 1e-9 && pos.y.abs() < 1e-9,
                "sideways on the ground: {pos:?}"
            );
        }
        if -pos.z > hop_top + 1e-6 {
            assert!(
                (pos.x - beside.x).abs() < 1e-6 && (pos.y - beside.y).abs() < 1e-6,
                "climbing beside the load at {pos:?}"
            );
            over = true;
        } else {
            assert!(s.slack, "taut during the hop at {pos:?}");
            assert!(d < p.cable_length - cfg.slack_margin_m, "{d}");
        }
    }
    assert!(over, "never climbed above the load");
    // The hop's sideways speed is half the ramp's.
    for w in takeoff.windows(2) {
        if -w[1].2.z <= hop_top {
            let d = w[1].2 - w[0].2;
            assert!(d.x.hypot(d.y) / TICK <= 0.5 * cfg.ramp_speed_m_s + 1e-6);
        }
    }
}

/// After the hand-over, the mocap forwarding (`--forward-mocap`) goes on only for an armed
/// vehicle handed over, never in lockstep or with a 0 s limit, and ends on the first of:
/// disarmed, link lost, the limit.
#[test]
fn mocap_forwarding_after_the_hand_over_starts_and_ends_as_documented() {
    use slung::fly::forwarding::{ForwardEnd, Forwarding};
    assert!(Forwarding::start(10.0, 120.0, false, true, false).is_none());
    assert!(Forwarding::start(10.0, 120.0, true, false, false).is_none());
    assert!(Forwarding::start(10.0, 120.0, true, true, true).is_none());
    assert!(Forwarding::start(10.0, 0.0, true, true, false).is_none());
    let f = Forwarding::start(10.0, 120.0, true, true, false).unwrap();
    // Armed, heartbeats fresh (link timeout 1.5 s), within the limit: on.
    assert_eq!(f.check(50.0, true, 0.5, 1.5), None);
    assert_eq!(f.check(50.0, false, 0.5, 1.5), Some(ForwardEnd::Disarmed));
    assert_eq!(f.check(50.0, true, 1.6, 1.5), Some(ForwardEnd::LinkLost));
    assert_eq!(f.check(130.0, true, 0.5, 1.5), Some(ForwardEnd::TimeUp));
    assert_eq!(f.check(129.9, true, 0.5, 1.5), None);
    // A disarm wins over the others (it says the vehicle landed).
    assert_eq!(f.check(130.0, false, 2.0, 1.5), Some(ForwardEnd::Disarmed));
    let done = f.finish(12.5, ForwardEnd::Stopped);
    assert_eq!(done.seconds, 2.5);
    assert_eq!(done.poses, 0);
}

/// A load that never lifts (a cable longer than the config's, or too little thrust): at
/// the top of the climb fly waits TAKEOFF_STALL_S for it, then holds and lands, saying
/// why, instead of hovering over it for ever.
#[test]
fn a_load_that_never_lifts_fails_the_take_off_after_the_stall_time() {
    use slung::fly::sequencer::TAKEOFF_STALL_S;
    let start = Vector3::new(0.0, 0.0, 0.0);
    let f = fly(start, 10.0, 120.0, &mut |_, o| {
        // The load stays where it rests, on the ground under the vehicle.
        o.load_position = Some(Vector3::new(0.0, 0.0, 0.0));
        if let Some(x) = o.x.as_mut() {
            x[idx::XL] = 0.0;
            x[idx::YL] = 0.0;
        }
    });
    let fs = fired(&f);
    assert_eq!(fs.len(), 1, "{fs:?}");
    let (t_fire, reason) = &fs[0];
    let FailsafeReason::TakeoffStalled {
        height_m,
        top_m,
        seconds,
    } = reason
    else {
        panic!("{reason:?}");
    };
    let cfg = FlyConfig::default();
    let p = Params::default();
    assert!(
        (top_m - (p.cable_length + cfg.lift_m)).abs() < 1e-6,
        "{reason}"
    );
    assert!((height_m - top_m).abs() < 1e-6 && (seconds - TAKEOFF_STALL_S).abs() < 2.0 * TICK);
    assert!(reason.to_string().contains("cable_length"), "{reason}");
    // The climb to l + lift_m at climb_speed ends, then the wait.
    let climb_end = f
        .steps
        .iter()
        .find(|x| x.1.phase == Phase::Takeoff)
        .map(|x| x.0)
        .unwrap()
        + top_m / cfg.climb_speed_m_s;
    assert!(
        (t_fire - climb_end - TAKEOFF_STALL_S).abs() < 0.5,
        "{t_fire} {climb_end}"
    );
    let rq = requests(&f);
    assert_eq!(rq[0].1, Request::HandOver(Handover::Hold));
    assert_eq!(rq[1].1, Request::HandOver(Handover::Land));
    assert_eq!(*f.phases.last().unwrap(), Phase::Done);
}

/// `vehicle_source = "autopilot"`: heights are above the take-off point. The autopilot's
/// local z of the ground (PX4's EKF2 on SIH put it at +1.5 to +2.2 m NED) is learnt while
/// it reports itself disarmed and frozen when it arms; x and y stay the autopilot's. Not
/// with the load from mocap (the two frames must then agree), and not for a vehicle first
/// seen armed, which fly says.
#[test]
fn the_autopilots_pose_is_taken_above_the_ground_it_stood_on() {
    use mavlink::dialects::ardupilotmega::{MavState, MavType};
    use slung::estimator::LoadSource;
    use slung::fly::config::VehicleSource;
    use slung::fly::intake::{Router, Taken};
    use slung::link::messages::{
        AttitudeInfo, AutopilotKind, HeartbeatInfo, Inbound, LocalPositionNed,
    };
    let fly = FlyConfig {
        vehicle_source: VehicleSource::Autopilot,
        ..Default::default()
    };
    let heartbeat = |armed: bool| {
        Inbound::Heartbeat(HeartbeatInfo {
            sysid: 1,
            compid: 1,
            autopilot: AutopilotKind::Px4,
            vehicle_type: MavType::MAV_TYPE_QUADROTOR,
            base_mode: if armed { 128 } else { 0 },
            armed,
            custom_mode: 0,
            system_status: MavState::MAV_STATE_STANDBY,
        })
    };
    // One pose: ATTITUDE, then LOCAL_POSITION_NED at the same boot time.
    let pose = |r: &mut Router, ms: u32, p: [f64; 3]| -> Vector3<f64> {
        let t = f64::from(ms) * 1e-3;
        let att = Inbound::Attitude(AttitudeInfo {
            sysid: 1,
            time_boot_ms: ms,
            euler: [0.0; 3],
            q: [1.0, 0.0, 0.0, 0.0],
            body_rates: [0.0; 3],
        });
        r.take(t, 1, &att, Some(1)).unwrap();
        let lp = Inbound::LocalPosition(LocalPositionNed {
            sysid: 1,
            time_boot_ms: ms,
            position_ned: p,
            velocity_ned: [0.0; 3],
        });
        match r.take(t, 1, &lp, Some(1)) {
            Ok(Some(Taken::Vehicle(v))) => v.position,
            other => panic!("{other:?}"),
        }
    };
    let mut r = Router::new(&fly, LoadSource::Observer);
    // Before any heartbeat: the autopilot's z as it is.
    assert_eq!(pose(&mut r, 1000, [0.1, 0.2, 2.0]).z, 2.0);
    r.take(1.1, 1, &heartbeat(false), Some(1)).unwrap();
    // Disarmed: on the ground, whatever its z drifts to.
    assert_eq!(
        pose(&mut r, 1200, [0.1, 0.2, 2.1]),
        Vector3::new(0.1, 0.2, 0.0)
    );
    assert_eq!(pose(&mut r, 1300, [0.1, 0.2, 2.2]).z, 0.0);
    assert_eq!(r.ground_z(), Some(2.2));
    assert_eq!(r.take_note(), None);
    // Armed: the ground stays where it was; 1.5 m up is z = -1.5.
    r.take(1.4, 1, &heartbeat(true), Some(1)).unwrap();
    let up = pose(&mut r, 5000, [0.3, 0.2, 0.7]);
    assert!((up - Vector3::new(0.3, 0.2, -1.5)).norm() < 1e-12, "{up}");
    let note = r.take_note().expect("a note at arming");
    assert!(
        note.contains("above the take-off point") && note.contains("+2.20 m"),
        "{note}"
    );
    assert_eq!(r.take_note(), None, "once");
    // Disarmed again (landed): it learns the new ground.
    r.take(9.0, 1, &heartbeat(false), Some(1)).unwrap();
    assert_eq!(pose(&mut r, 9100, [0.3, 0.2, 2.3]).z, 0.0);

    // First seen armed (fly started in the air): no shift, and it says so.
    let mut r = Router::new(&fly, LoadSource::Observer);
    r.take(1.0, 1, &heartbeat(true), Some(1)).unwrap();
    assert_eq!(pose(&mut r, 1100, [0.0, 0.0, 0.7]).z, 0.7);
    let note = r.take_note().unwrap();
    assert!(
        note.contains("armed before fly saw it on the ground"),
        "{note}"
    );

    // The load from mocap: both frames as sent.
    let mut r = Router::new(&fly, LoadSource::Mocap);
    r.take(1.0, 1, &heartbeat(false), Some(1)).unwrap();
    assert_eq!(pose(&mut r, 1100, [0.0, 0.0, 2.2]).z, 2.2);
    assert_eq!(r.ground_z(), None);
}
