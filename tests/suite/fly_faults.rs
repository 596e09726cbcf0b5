//! Fault injection over real loopback UDP: `slung fly`'s `run()` against the built-in SITL
//! `Server` with the faults in the SITL's settings (link loss and latency, thrust and drag
//! miscalibration, a gust, mocap dropouts), a controller killed and restarted mid-flight,
//! and the SITL itself restarted mid-flight. Each test asserts either "still tracks
//! within X" (X derived in a comment from the nominal figures below plus the physics of the
//! fault) or "clean failsafe, no fly-away" (the expected failsafe and hand-over happened,
//! the vehicle stayed near where it was, within Table 1, and nothing was NaN).
//!
//! Nominal figures (measured with `nominal_hover_and_sidestep` on a loaded 2-core machine,
//! true state from the SITL): hover (LQR), worst true 3-D error from the hover point during
//! tracking 0.15–1.2 cm; the 1 m sidestep in 2 s at 0.5 m/s (MPC/riccati), worst true
//! vehicle error from the reference 11.3 cm (the vehicle leads its load to accelerate it:
//! Q_x weighs the load's position 10× the vehicle's). Bounds below add the fault's physics
//! to these and leave margin for scheduling on a busy machine.
//!
//! Each flight is ≤ 12 s of real time. The controllers are the LQR and the MPC with the
//! riccati solver, so solver timing does not enter.

use crate::common;

use crate::common::fly::{
    airborne, airborne_with_dropout, check_envelope, check_setpoints_on_the_wire,
    check_stale_mocap_failsafe, error_from, fly_options, fly_with, run_retrying_bind, start_sitl,
    Flown,
};
use nalgebra::Vector3;
use slung::fly::run::FlySettings;
use slung::fly::Phase;
use slung::model::Limits;
use slung::mpc::{ControllerKind, CsvTrajectory, Hover, Reference};
use slung::sitl::netsim::LinkFaults;
use slung::sitl::{FlightMode, SitlConfig};
use std::time::{Duration, Instant};

const HOVER: [f64; 3] = [0.0, 0.0, -1.5];

fn limits() -> Limits {
    Limits::default()
}

/// Truth during the tracking phase, from `skip_s` after it started to its end.
fn tracking_truth(f: &Flown, skip_s: f64) -> Vec<slung::sitl::Snapshot> {
    let a = f.phase_at(Phase::Track).expect("tracked") + skip_s;
    let b = f
        .phase_at(Phase::Handover)
        .or(f.phase_at(Phase::Done))
        .unwrap_or(f64::INFINITY);
    f.truth_between(a, b)
}

/// A 1 m sidestep east at 0.5 m/s from the hover point, then hold: 1 s still, 2 s moving,
/// held to the end.
fn sidestep() -> Box<dyn Reference> {
    Box::new(
        CsvTrajectory::parse(
            "t,x,y,z\n0,0,0,-1.5\n1,0,0,-1.5\n3,0,1,-1.5\n",
            "sidestep.csv",
        )
        .unwrap(),
    )
}

/// The sidestep's reference at fly time `t` given the time the track started.
fn sidestep_ref(t_track: f64, t: f64) -> [f64; 3] {
    let s = t - t_track;
    let y = ((s - 1.0) / 2.0).clamp(0.0, 1.0);
    [0.0, y, -1.5]
}

/// Worst true 3-D error from the sidestep reference during tracking.
fn sidestep_error(f: &Flown) -> f64 {
    let t_track = f.phase_at(Phase::Track).expect("tracked");
    // The trajectory's end: then the sequencer returns to its first point (Hover).
    let end = f
        .phase_at(Phase::Hover)
        .or(f.phase_at(Phase::Handover))
        .unwrap_or(f64::INFINITY);
    f.trace
        .iter()
        .filter(|s| {
            let t = s.wall - f.fly_start;
            t >= t_track + 0.5 && t <= end
        })
        .map(|s| {
            let r = sidestep_ref(t_track, s.wall - f.fly_start);
            (s.snap.state.r - Vector3::from(r)).norm()
        })
        .fold(0.0, f64::max)
}

fn no_failsafe_and_tracked(f: &Flown) {
    let r = &f.report;
    eprintln!(
        "phases {:?}\nfailsafe {:?}\nevents {:#?}",
        r.phases, r.failsafe, r.events
    );
    assert!(r.failsafe.is_none(), "no failsafe: {:?}", r.failsafe);
    assert!(f.phases().contains(&Phase::Track), "{:?}", f.phases());
    assert!(r.session.contains("HandedOver(Hold)"), "{}", r.session);
}

/// The figures the bounds of this file are derived from: hover and the sidestep with no
/// fault. Two flights of 9 s of plant time, in lockstep (a second or two of wall time).
#[test]
fn nominal_hover_and_sidestep() {
    crate::common::in_the_background(async {
        let dir = tempfile::tempdir().unwrap();
        let f = fly_with(
            airborne(),
            FlySettings::default(),
            ControllerKind::Lqr,
            Box::new(Hover::default()),
            60.0,
            9.0,
            &dir.path().join("hover.tlog"),
        )
        .await;
        no_failsafe_and_tracked(&f);
        let (worst, mean) = error_from(&tracking_truth(&f, 1.0), HOVER);
        eprintln!("nominal hover (LQR): worst {worst:.4} m, mean {mean:.4} m");
        assert!(worst < 0.03, "{worst}");
        let f = fly_with(
            airborne(),
            FlySettings::default(),
            ControllerKind::Mpc,
            sidestep(),
            4.5,
            9.0,
            &dir.path().join("side.tlog"),
        )
        .await;
        eprintln!("phases {:?}", f.report.phases);
        let e = sidestep_error(&f);
        eprintln!("nominal sidestep (MPC/riccati): worst {e:.4} m");
        assert!(e < 0.2, "{e}");
    })
}

/// Settings for a lossy link. At 30 % loss a 1 Hz heartbeat is missed three times in a row
/// every ≈ 37 s (1/0.3³), so the default `link_timeout_s` = 3.5 s (which tolerates two
/// missed heartbeats) could declare the link lost; 5 s tolerates four in a row (p = 0.3⁵ =
/// 0.24 % per heartbeat). A command and its ack both get through with p = 0.7² = 0.49, so
/// ten tries fail with p = 0.51¹⁰ ≈ 0.1 %. The Ctrl-C hand-over needs the mode command,
/// its ack and then a heartbeat showing the mode: 6 s instead of 3 s for that.
fn lossy_link_settings() -> FlySettings {
    let mut s = FlySettings::default();
    s.fly.session.link_timeout_s = 5.0;
    s.fly.session.max_tries = 10;
    s.fly.shutdown_timeout_s = 6.0;
    s
}

fn lossy(loss: f64) -> SitlConfig {
    let mut c = airborne();
    c.uplink = LinkFaults {
        loss,
        seed: 11,
        ..LinkFaults::default()
    };
    c.downlink = LinkFaults {
        loss,
        seed: 12,
        ..LinkFaults::default()
    };
    // The mocap is its own system in the SITL (not behind the vehicle downlink): lose its
    // samples at the same rate.
    c.mocap.dropout_probability = loss;
    c
}

async fn hover_with_loss(loss: f64) -> (f64, Flown) {
    let dir = tempfile::tempdir().unwrap();
    let f = fly_with(
        lossy(loss),
        lossy_link_settings(),
        ControllerKind::Mpc,
        Box::new(Hover::default()),
        60.0,
        10.0,
        &dir.path().join("loss.tlog"),
    )
    .await;
    let r = &f.report;
    eprintln!(
        "phases {:?}\nfailsafe {:?}\nevents {:#?}",
        r.phases, r.failsafe, r.events
    );
    assert!(r.failsafe.is_none(), "no failsafe: {:?}", r.failsafe);
    assert!(f.phases().contains(&Phase::Track), "{:?}", f.phases());
    // The Ctrl-C hand-over needs the command, its ack and a heartbeat showing the mode to
    // get through: on a lossy link its confirmation may time out (then fly falls back to
    // land). Either way the vehicle is the autopilot's, holding or landing, at the end.
    assert!(
        r.session.contains("Handed") || r.session.contains("Handing"),
        "{}",
        r.session
    );
    assert!(
        matches!(f.last.mode, FlightMode::Hold | FlightMode::Land),
        "{:?}",
        f.last.mode
    );
    let truth = tracking_truth(&f, 1.0);
    let (worst, mean) = error_from(&truth, HOVER);
    let env = check_envelope(&truth, &limits(), 0.0, HOVER);
    let n = check_setpoints_on_the_wire(&f.records, &limits());
    let (down, up) = f.last.dropped;
    eprintln!(
        "loss {loss}: worst {worst:.4} m, mean {mean:.4} m, dropped down {down} up {up}, {n} setpoints, {env:?}"
    );
    // The fault really was applied: of the ≈ 80 setpoints/s up and ≈ 85 telemetry
    // messages/s down (heartbeat, SYS_STATUS, ATTITUDE 50 Hz, LOCAL_POSITION_NED 30 Hz…)
    // over ≥ 6 s, about `loss` were dropped.
    assert!(
        down as f64 > 0.5 * loss * 6.0 * 80.0 && up as f64 > 0.5 * loss * 6.0 * 80.0,
        "dropped {down} down, {up} up"
    );
    (worst, f)
}

/// 10 % loss on both vehicle links and of the mocap samples: a lost setpoint leaves the
/// previous one acting 12.5 ms longer, a lost mocap sample is bridged by the estimator's
/// 1/200 s prediction (the effective mocap rate is still 180 Hz); neither moves a hovering
/// vehicle measurably. Bound: the
/// nominal hover's worst 1.2 cm, with margin, 5 cm.
#[test]
fn ten_percent_loss_on_both_links_still_hovers_within_5_cm() {
    crate::common::in_the_background(async {
        let (worst, _) = hover_with_loss(0.10).await;
        assert!(worst < 0.05, "worst true error {worst} m");
    })
}

/// 30 % loss on both links: the same argument (setpoints still arrive at 56 Hz, mocap at
/// 140 Hz); a run of k lost setpoints holds a rate command k × 12.5 ms longer, and runs of
/// 4 (p = 0.8 %) hold it 50 ms: at the hover's rate commands (≲ 0.05 rad/s) that tilts
/// 2.5 mrad, i.e. < 1 mm of drift. Bound as for 10 %: 5 cm.
#[test]
fn thirty_percent_loss_on_both_links_still_hovers_within_5_cm() {
    crate::common::in_the_background(async {
        let (worst, _) = hover_with_loss(0.30).await;
        assert!(worst < 0.05, "worst true error {worst} m");
    })
}

/// 50 ms added one-way latency on both vehicle links (setpoints reach the autopilot 50 ms
/// late; heartbeats and ATTITUDE, whose body rates the estimator uses, arrive 50 ms late;
/// the mocap is its own system and not delayed). Nothing compensates it by default
/// (`estimator.command_delay` = 0), so the commands act τ = 50 ms late and on the
/// 0.5 m/s sidestep the vehicle can lag by up to v τ = 2.5 cm more than nominally. Bound:
/// nominal worst 11.3 cm + 4 × 2.5 cm = 21 cm, within Table 1 on the truth, no failsafe.
///
/// Measured beyond this test (figures in the branch report): 50 ms of mocap latency on
/// top (100 ms around the loop) takes the true roll to 0.91 rad on this sidestep, past
/// Table 1's π/6, because fly's clock map absorbs a constant mocap latency into its
/// offset and so cannot compensate it; with `estimator.command_delay` = 0.05 it is
/// 0.55 rad, still past π/6.
#[test]
fn fifty_ms_latency_on_both_links_still_tracks_the_sidestep() {
    crate::common::in_the_background(async {
        let dir = tempfile::tempdir().unwrap();
        let mut c = airborne();
        c.uplink.latency = 0.05;
        c.downlink.latency = 0.05;
        let f = fly_with(
            c,
            FlySettings::default(),
            ControllerKind::Mpc,
            sidestep(),
            4.5,
            9.0,
            &dir.path().join("lat.tlog"),
        )
        .await;
        no_failsafe_and_tracked(&f);
        let e = sidestep_error(&f);
        let env = check_envelope(&tracking_truth(&f, 0.0), &limits(), 0.0, HOVER);
        check_setpoints_on_the_wire(&f.records, &limits());
        eprintln!("latency 50 ms up and down: worst sidestep error {e:.4} m, {env:?}");
        assert!(e < 0.21, "worst true error {e} m");
        assert!(f.last.dropped == (0, 0), "latency only, no loss");
    })
}

/// 2× the model's load drag (`plant.load_drag_factor` = 2) on the sidestep: the drag on
/// the load is k v² with k = ½ C_D ρ A_L = 0.0101 kg/m, at 0.5 m/s 2.5 mN; doubling it
/// adds 2.5 mN, which deflects the load by l ΔF/(m_L g) = 1.3 mm. Bound: the nominal
/// worst 11.3 cm + 1.3 mm, with 3.5 cm of margin for run-to-run scatter: 15 cm.
#[test]
fn double_load_drag_still_tracks_the_sidestep() {
    crate::common::in_the_background(async {
        let dir = tempfile::tempdir().unwrap();
        let mut c = airborne();
        c.plant.load_drag_factor = 2.0;
        let f = fly_with(
            c,
            FlySettings::default(),
            ControllerKind::Mpc,
            sidestep(),
            4.5,
            9.0,
            &dir.path().join("drag.tlog"),
        )
        .await;
        no_failsafe_and_tracked(&f);
        let e = sidestep_error(&f);
        check_envelope(&tracking_truth(&f, 0.0), &limits(), 0.0, HOVER);
        eprintln!("load drag x2: worst sidestep error {e:.4} m");
        assert!(e < 0.15, "worst true error {e} m");
    })
}

/// The plant makes 15 % less thrust than commanded (`plant.thrust_factor` = 0.85). Hover
/// then needs f_T = (m_F + m_L) g / 0.85 = 13.04 N commanded (within Table 1's 14 N and the
/// integrator's 3 N clamp: 1.96 N of correction). The z integrator (k_i = 4 N/(m s)) must
/// find it: in the last 3 s of a 12 s flight the mean commanded thrust is within 2 % of
/// 13.04 N and the mean |z − z*| below 2 cm (the 10 % test's bound in fly_run).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn fifteen_percent_thrust_loss_is_integrated_out() {
    let dir = tempfile::tempdir().unwrap();
    let mut c = airborne();
    c.plant.thrust_factor = 0.85;
    let f = fly_with(
        c,
        FlySettings::default(),
        ControllerKind::Lqr,
        Box::new(Hover::default()),
        60.0,
        12.0,
        &dir.path().join("thrust.tlog"),
    )
    .await;
    no_failsafe_and_tracked(&f);
    let r = &f.report;
    let t_end = r
        .ticks
        .iter()
        .zip(&r.tick_phases)
        .filter(|(_, p)| **p == Phase::Track)
        .map(|(t, _)| t.t)
        .fold(0.0, f64::max);
    let late: Vec<_> = r
        .ticks
        .iter()
        .zip(&r.tick_phases)
        .filter(|(t, p)| **p == Phase::Track && t.t > t_end - 3.0)
        .map(|(t, _)| t)
        .collect();
    let f_t = late.iter().map(|t| t.u[3]).sum::<f64>() / late.len() as f64;
    let z_err = late
        .iter()
        .map(|t| (t.x[2] - t.x_ref[2]).abs())
        .sum::<f64>()
        / late.len() as f64;
    let want = slung::model::Params::default().hover_thrust() / 0.85;
    let max_f = r.ticks.iter().map(|t| t.u[3]).fold(0.0, f64::max);
    let env = check_envelope(&tracking_truth(&f, 0.0), &limits(), 0.0, HOVER);
    check_setpoints_on_the_wire(&f.records, &limits());
    eprintln!(
        "thrust x0.85: late mean f_T {f_t:.3} N (want {want:.3}), max {max_f:.3} N, late mean |z - z*| {z_err:.4} m, {env:?}"
    );
    assert!((f_t - want).abs() < 0.02 * want, "f_T {f_t} N vs {want} N");
    assert!(z_err < 0.02, "z error {z_err} m");
}

/// A 3 m/s 1−cos gust from the south (NED +x), 2 s long, starting at plant time 5 s, with a
/// vehicle drag of k_F = ½ ρ C_D A = ½ · 1.184 · 1.0 · 0.05 m² = 0.03 kg/m (a 330 mm frame;
/// the controller's model has none) on top of the load's 0.0101 kg/m. Peak force
/// (k_F + k_L) w² = 0.36 N on 1.13 kg. Left alone, the gust would carry the vehicle
/// x(D) = ∫₀ᴰ (D − s) a(s) ds ≈ 0.24 m by its end (computed below) and keep drifting; the
/// controller must keep the worst error below half of that, and be back within the nominal
/// hover bound (5 cm, with margin) 2 s after the gust.
#[test]
fn a_three_m_s_gust_is_rejected() {
    crate::common::in_the_background(async {
        let dir = tempfile::tempdir().unwrap();
        let mut c = airborne();
        let (w, start, dur) = (3.0, 5.0, 2.0);
        c.plant.vehicle_drag = 0.5 * 1.184 * 1.0 * 0.05;
        c.plant.gust_ned = [w, 0.0, 0.0];
        c.plant.gust_start = start;
        c.plant.gust_duration = dur;
        let k = c.plant.vehicle_drag + c.params.drag_factor();
        let m = c.params.m_f + c.params.m_l;
        // Open-loop displacement at the gust's end, by quadrature.
        let n = 2000;
        let h = dur / n as f64;
        let open_loop: f64 = (0..n)
            .map(|i| {
                let s = (i as f64 + 0.5) * h;
                let g = w * 0.5 * (1.0 - (2.0 * std::f64::consts::PI * s / dur).cos());
                (dur - s) * k * g * g / m * h
            })
            .sum();
        let f = fly_with(
            c,
            FlySettings::default(),
            ControllerKind::Mpc,
            Box::new(Hover::default()),
            60.0,
            11.0,
            &dir.path().join("gust.tlog"),
        )
        .await;
        no_failsafe_and_tracked(&f);
        // The plant clock started with the SITL, just before fly: plant time ≈ fly time.
        let during: Vec<_> = f
            .trace
            .iter()
            .filter(|s| s.snap.t >= start && s.snap.t <= start + dur + 2.0)
            .map(|s| s.snap)
            .collect();
        let after: Vec<_> = f
            .trace
            .iter()
            .filter(|s| s.snap.t >= start + dur + 2.0 && s.wall - f.fly_start < 10.9)
            .map(|s| s.snap)
            .collect();
        assert!(
            f.phase_at(Phase::Track).unwrap() < start - 0.5,
            "tracking before the gust"
        );
        let (worst, _) = error_from(&during, HOVER);
        let (after_worst, _) = error_from(&after, HOVER);
        let env = check_envelope(&during, &limits(), 0.0, HOVER);
        eprintln!(
        "gust {w} m/s: open-loop {open_loop:.3} m, worst {worst:.4} m, 2 s after {after_worst:.4} m, {env:?}"
    );
        assert!(open_loop > 0.2, "the gust matters: {open_loop} m");
        assert!(worst < 0.5 * open_loop, "worst {worst} m");
        assert!(after_worst < 0.05, "after {after_worst} m");
    })
}

/// A 2 s mocap dropout (both bodies) from plant time 4.5 s: after `mocap_max_age_s`
/// (0.5 s) the stale-mocap failsafe hands the vehicle to AUTO.LOITER, and the mocap coming
/// back at 6.5 s does not undo it: `failsafe_hold_s` (3 s) after the hold, AUTO.LAND. While
/// the SITL holds and lands the vehicle stays within 0.3 m horizontally of where it was
/// when the failsafe fired (its hold controller holds the position of the switch; 0.3 m
/// is ≈ 5 × the hover's worst error), within Table 1 and finite.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_two_second_mocap_dropout_trips_the_stale_mocap_failsafe() {
    let dir = tempfile::tempdir().unwrap();
    let settings = FlySettings::default();
    let f = fly_with(
        airborne_with_dropout(4.5, 2.0),
        settings.clone(),
        ControllerKind::Lqr,
        Box::new(Hover::default()),
        60.0,
        12.0,
        &dir.path().join("drop2.tlog"),
    )
    .await;
    let r = &f.report;
    eprintln!(
        "phases {:?}\nevents {:#?}\nfailsafe {:?}",
        r.phases, r.events, r.failsafe
    );
    let (hold, land) = check_stale_mocap_failsafe(&f, &settings, 4.5);
    assert!(!f.phases().contains(&Phase::Ramp) || f.phase_at(Phase::Ramp).unwrap() < hold);
    assert!(r.session.contains("HandedOver(Land)"), "{}", r.session);
    assert_eq!(f.last.mode, FlightMode::Land);
    let at_hold = f
        .truth_between(hold - 0.02, hold + 0.02)
        .first()
        .expect("truth at the hold")
        .state
        .r;
    let after = f.truth_between(hold, 13.0);
    let env = check_envelope(&after, &limits(), 0.0, [at_hold.x, at_hold.y, at_hold.z]);
    eprintln!("2 s dropout: hold at {hold:.3} s, land at {land:.3} s, {env:?}");
    assert!(env.max_horizontal < 0.3, "{env:?}");
}

/// The controller dies mid-flight (its task is dropped: no hand-over, the stream stops)
/// and is started again 1.5 s later on the same port (fly listening, `udpin`, the SITL
/// sending to it as PX4's SITL does to 14540). In between the SITL's offboard-loss failsafe
/// must take over (HOLD within COM_OF_LOSS_T = 1 s + margin). The new run finds the vehicle
/// airborne with its load hanging: it skips the takeoff, re-engages OFFBOARD and hovers at
/// the hover point, within the nominal bound (5 cm with margin) 2 s into tracking. Until
/// the SITL's failsafe acts, PX4 keeps flying the last rate setpoint for COM_OF_LOSS_T, so
/// some drift is expected (up to ≈ g q t³/6 + braking ≈ 0.4 m for a last rate command of
/// q = 0.2 rad/s; measured 0.24–0.92 m): the bound is fly_run's offboard-loss bound, 2 m;
/// a fly-away leaves it fast.
///
/// Also printed: the `fly-control` threads still alive after the kill. Dropping the `run`
/// future does not stop its control thread (it runs on, its sends going nowhere, until
/// the process exits): 1 when this test runs alone (the count is process-wide, so tests
/// running in parallel add theirs); a leak reported with the branch.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_killed_and_restarted_controller_re_engages() {
    let dir = tempfile::tempdir().unwrap();
    let epoch = Instant::now();
    // Fly #1 listens on an ephemeral port; the SITL is told to send there.
    let (bound_tx, bound_rx) = tokio::sync::oneshot::channel();
    let mut opts = fly_options(
        "udpin:127.0.0.1:0".into(),
        ControllerKind::Lqr,
        Box::new(Hover::default()),
        60.0,
        &dir.path().join("one.tlog"),
    );
    opts.bound = Some(bound_tx);
    let mut settings = FlySettings::default();
    settings.fly.settle_s = 0.0;
    let fly1 = tokio::spawn(slung::fly::run::run(
        settings.clone(),
        opts,
        std::future::pending(),
    ));
    let fly_port = bound_rx.await.unwrap().expect("bound").port();
    // COM_OBL_RC_ACT = 5, as the README recommends: the offboard loss holds (PX4's
    // default, Position mode, descends without RC).
    let mut cfg = airborne();
    cfg.autopilot.com_obl_rc_act = 5;
    let mut sitl = start_sitl(cfg, &format!("udpout:127.0.0.1:{fly_port}"), epoch).await;
    assert!(
        sitl.wait_for(Duration::from_secs(10), |s| s.mode == FlightMode::Offboard)
            .await
            .is_some(),
        "fly #1 never reached offboard"
    );
    tokio::time::sleep(Duration::from_secs(2)).await;
    fly1.abort();
    let _ = fly1.await;
    let killed = Instant::now();
    let held = sitl
        .wait_for(Duration::from_secs(3), |s| {
            s.failsafe && s.mode == FlightMode::Hold
        })
        .await
        .expect("the SITL's offboard-loss failsafe holds");
    eprintln!(
        "offboard-loss hold {:.3} s after the kill",
        held.as_secs_f64()
    );
    assert!((0.8..2.5).contains(&held.as_secs_f64()), "{held:?}");
    tokio::time::sleep(Duration::from_millis(1500).saturating_sub(killed.elapsed())).await;
    eprintln!(
        "fly-control threads alive 1.5 s after the kill: {}",
        common::fly::threads_named("fly-control")
    );
    // Fly #2 on the same port.
    let t2 = epoch.elapsed().as_secs_f64();
    let tlog2 = dir.path().join("two.tlog");
    let report = run_retrying_bind(
        settings,
        || {
            fly_options(
                format!("udpin:127.0.0.1:{fly_port}"),
                ControllerKind::Lqr,
                Box::new(Hover::default()),
                60.0,
                &tlog2,
            )
        },
        tokio::time::sleep(Duration::from_secs(8)),
    )
    .await;
    tokio::time::sleep(Duration::from_millis(300)).await;
    let last = sitl.last();
    let trace = sitl.stop().await;
    eprintln!(
        "fly #2 phases {:?}\nevents {:#?}\nfailsafe {:?}",
        report.phases, report.events, report.failsafe
    );
    let phases: Vec<Phase> = report.phases.iter().map(|p| p.1).collect();
    assert!(!phases.contains(&Phase::Takeoff), "airborne: no takeoff");
    assert!(phases.contains(&Phase::Track), "re-engaged: {phases:?}");
    assert!(report.failsafe.is_none(), "{:?}", report.failsafe);
    assert!(
        report.session.contains("HandedOver(Hold)"),
        "{}",
        report.session
    );
    assert_eq!(last.mode, FlightMode::Hold);
    let t_track = report
        .phases
        .iter()
        .find(|p| p.1 == Phase::Track)
        .unwrap()
        .0;
    let all: Vec<_> = trace.iter().map(|s| s.snap).collect();
    let env = check_envelope(&all, &limits(), 0.0, HOVER);
    let settled: Vec<_> = trace
        .iter()
        .filter(|s| s.wall >= t2 + t_track + 2.0 && s.wall <= t2 + 7.9)
        .map(|s| s.snap)
        .collect();
    let (worst, _) = error_from(&settled, HOVER);
    eprintln!("restart: track at {t_track:.2} s of run #2, settled worst {worst:.4} m, {env:?}");
    assert!(env.max_horizontal < 2.0, "{env:?}");
    assert!(worst < 0.05, "{worst} m");
    check_setpoints_on_the_wire(&common::fly::read_tlog(&tlog2), &limits());
}

/// The SITL is stopped mid-flight and a new one bound on the same port 2.5 s later (a new
/// vehicle process: its plant clock and mocap stamps start again from 0). Fly must fail
/// safe in two steps and not panic: `mocap_max_age_s` (0.5 s) after the stop the
/// stale-mocap hold, `link_timeout_s` (1.5 s) after it the link-lost land, which the new
/// vehicle is told (fly repeats the land request) and confirms. Fly never takes the new
/// vehicle into OFFBOARD (the failsafe is latched; also, today, the new mocap stamps
/// restart from 0, so fly's clock map puts them far in the past and the estimator refuses
/// them), and the new vehicle, which starts holding at the hover point, stays within 0.3 m
/// of it.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_restarted_sitl_fails_safe_without_a_panic() {
    let dir = tempfile::tempdir().unwrap();
    let epoch = Instant::now();
    let mut sitl = start_sitl(airborne(), "udpin:127.0.0.1:0", epoch).await;
    let port = sitl.port;
    let mut settings = FlySettings::default();
    settings.fly.settle_s = 0.0;
    // Shorter than the 2.5 s gap, so the link is lost before the new SITL answers.
    settings.fly.session.link_timeout_s = 1.5;
    let tlog = dir.path().join("restart.tlog");
    let opts = fly_options(
        format!("udpout:127.0.0.1:{port}"),
        ControllerKind::Lqr,
        Box::new(Hover::default()),
        60.0,
        &tlog,
    );
    let fly_start = epoch.elapsed().as_secs_f64();
    let fly = tokio::spawn(slung::fly::run::run(
        settings.clone(),
        opts,
        tokio::time::sleep(Duration::from_secs(11)),
    ));
    assert!(sitl
        .wait_for(Duration::from_secs(10), |s| s.mode == FlightMode::Offboard)
        .await
        .is_some());
    tokio::time::sleep(Duration::from_secs(1)).await;
    let stopped = epoch.elapsed().as_secs_f64() - fly_start;
    let old = sitl.stop().await;
    // Longer than link_timeout_s (1.5 s), so the link is lost before the new SITL's first
    // heartbeat whatever its phase: the failsafe sequence does not depend on timing.
    tokio::time::sleep(Duration::from_millis(2500)).await;
    let sitl2 = start_sitl(airborne(), &format!("udpin:127.0.0.1:{port}"), epoch).await;
    let report = tokio::time::timeout(Duration::from_secs(25), fly)
        .await
        .expect("fly ends")
        .expect("fly does not panic")
        .expect("fly runs");
    tokio::time::sleep(Duration::from_millis(300)).await;
    let last = sitl2.last();
    let new = sitl2.stop().await;
    eprintln!(
        "phases {:?}\nevents {:#?}\nfailsafe {:?}\nsession {}",
        report.phases, report.events, report.failsafe, report.session
    );
    let at = |p: Phase| report.phases.iter().find(|x| x.1 == p).map(|x| x.0);
    let hold = at(Phase::FailsafeHold).expect("stale-mocap hold");
    let land = at(Phase::FailsafeLand).expect("link-lost land");
    eprintln!(
        "SITL stopped at {stopped:.3} s: hold {:.3} s later, land {:.3} s later",
        hold - stopped,
        land - stopped
    );
    assert!(
        (hold - stopped - settings.fly.mocap_max_age_s).abs() < 0.3,
        "hold {hold}"
    );
    assert!(
        (land - stopped - settings.fly.session.link_timeout_s).abs() < 0.3,
        "land {land}"
    );
    assert!(
        report
            .failsafe
            .as_deref()
            .unwrap_or("")
            .starts_with("link lost"),
        "{:?}",
        report.failsafe
    );
    assert!(
        report.session.contains("HandedOver(Land)"),
        "{}",
        report.session
    );
    let old_truth: Vec<_> = old.iter().map(|s| s.snap).collect();
    let new_truth: Vec<_> = new.iter().map(|s| s.snap).collect();
    let e_old = check_envelope(&old_truth, &limits(), 0.0, HOVER);
    let e_new = check_envelope(&new_truth, &limits(), 0.0, HOVER);
    eprintln!(
        "old SITL {e_old:?}\nnew SITL {e_new:?}\nnew SITL ends {:?}",
        last.mode
    );
    assert!(e_old.max_horizontal < 0.05, "{e_old:?}");
    assert!(e_new.max_horizontal < 0.3, "{e_new:?}");
    assert!(
        new_truth.iter().all(|s| s.mode != FlightMode::Offboard),
        "fly took the new vehicle into OFFBOARD"
    );
    assert_eq!(last.mode, FlightMode::Land);
    check_setpoints_on_the_wire(&common::fly::read_tlog(&tlog), &limits());
}

/// A hostile sender on the network sends fly's vehicle link, while it hovers, 50 frames/s
/// each of (a) ATT_POS_MOCAP / ODOMETRY / VISION_POSITION_ESTIMATE / ATTITUDE with a NaN or
/// ±∞ field, (b) mocap of the vehicle at the hover point stamped 0 (no stamp: dated by
/// arrival) or jumping 10 s backwards. fly takes nothing from an address other than the
/// pinned vehicle's (counted as `rejected.unpinned`); the same kinds from the pinned
/// address are refused by the decoder, the clock map and the estimator (tests/system/security.rs
/// soak, tests/suite/hostile_input.rs). No effect: no failsafe, the hover within the nominal bound
/// (5 cm), and every setpoint finite and within Table 1.
async fn hover_with_hostile_sender(frames: Vec<Vec<u8>>, fly_s: f64) -> Flown {
    let dir = tempfile::tempdir().unwrap();
    let tlog = dir.path().join("hostile.tlog");
    let epoch = Instant::now();
    let sitl = start_sitl(airborne(), "udpin:127.0.0.1:0", epoch).await;
    let (bound_tx, bound_rx) = tokio::sync::oneshot::channel();
    let mut opts = fly_options(
        format!("udpout:127.0.0.1:{}", sitl.port),
        ControllerKind::Lqr,
        Box::new(Hover::default()),
        60.0,
        &tlog,
    );
    opts.bound = Some(bound_tx);
    let mut settings = FlySettings::default();
    settings.fly.settle_s = 0.0;
    let fly_start = epoch.elapsed().as_secs_f64();
    let fly = tokio::spawn(slung::fly::run::run(
        settings,
        opts,
        tokio::time::sleep(Duration::from_secs_f64(fly_s)),
    ));
    let fly_addr = bound_rx.await.unwrap().expect("fly's address");
    let rogue = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let sender = tokio::spawn(async move {
        // Start once fly tracks (≈ 3 s), stop 1 s before the shutdown.
        tokio::time::sleep(Duration::from_secs(4)).await;
        let mut sent = 0u64;
        let t_end = Instant::now() + Duration::from_secs_f64(fly_s - 5.0);
        while Instant::now() < t_end {
            for f in &frames {
                let _ = rogue.send_to(f, fly_addr).await;
                sent += 1;
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        sent
    });
    let report = tokio::time::timeout(Duration::from_secs_f64(fly_s + 10.0), fly)
        .await
        .expect("fly ends")
        .expect("no panic")
        .expect("fly runs");
    let sent = sender.await.unwrap();
    tokio::time::sleep(Duration::from_millis(300)).await;
    let last = sitl.last();
    let trace = sitl.stop().await;
    eprintln!(
        "hostile frames sent: {sent}; fly counted {} from unpinned addresses, refused {}",
        report.link.from_unpinned, report.rejected.unpinned
    );
    assert!(report.link.from_unpinned as f64 > 0.9 * sent as f64);
    // fly takes nothing from an address other than the vehicle's.
    assert_eq!(report.rejected.unpinned, report.link.from_unpinned);
    Flown {
        report,
        last,
        trace,
        fly_start,
        records: common::fly::read_tlog(&tlog),
    }
}

fn frame(sys: u8, comp: u8, msg: &mavlink::dialects::ardupilotmega::MavMessage) -> Vec<u8> {
    let h = mavlink::MavHeader {
        system_id: sys as u32,
        component_id: comp,
        sequence: 0,
    };
    slung::link::frame::encode_v2(&h, msg)
}

fn mocap_at_hover(time_usec: u64) -> mavlink::dialects::ardupilotmega::ATT_POS_MOCAP_DATA {
    mavlink::dialects::ardupilotmega::ATT_POS_MOCAP_DATA {
        time_usec,
        q: [1.0, 0.0, 0.0, 0.0],
        x: 0.0,
        y: 0.0,
        z: -1.5,
        covariance: [0.0; 21],
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn hostile_frames_over_udp_never_command() {
    use mavlink::dialects::ardupilotmega::{
        MavFrame, MavMessage as M, ATTITUDE_DATA, ODOMETRY_DATA, VISION_POSITION_ESTIMATE_DATA,
    };
    let mut frames = Vec::new();
    for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
        let mut m = mocap_at_hover(5_000_000);
        m.y = bad;
        frames.push(frame(200, 1, &M::ATT_POS_MOCAP(m)));
        let mut m = mocap_at_hover(5_000_000);
        m.q[1] = bad;
        frames.push(frame(200, 2, &M::ATT_POS_MOCAP(m)));
        frames.push(frame(
            200,
            1,
            &M::ODOMETRY(ODOMETRY_DATA {
                time_usec: 5_000_000,
                z: bad,
                q: [1.0, 0.0, 0.0, 0.0],
                frame_id: MavFrame::MAV_FRAME_LOCAL_NED,
                child_frame_id: MavFrame::MAV_FRAME_BODY_FRD,
                ..ODOMETRY_DATA::default()
            }),
        ));
        frames.push(frame(
            200,
            1,
            &M::VISION_POSITION_ESTIMATE(VISION_POSITION_ESTIMATE_DATA {
                usec: 5_000_000,
                z: -1.5,
                roll: bad,
                ..VISION_POSITION_ESTIMATE_DATA::default()
            }),
        ));
        // Telemetry claiming to be the autopilot (system 1).
        frames.push(frame(
            1,
            1,
            &M::ATTITUDE(ATTITUDE_DATA {
                time_boot_ms: 5000,
                pitchspeed: bad,
                ..ATTITUDE_DATA::default()
            }),
        ));
    }
    // Absurd stamps with a plausible pose: 0 (unstamped), and 10 s behind the SITL's clock
    // (1 µs after its start).
    frames.push(frame(200, 1, &M::ATT_POS_MOCAP(mocap_at_hover(0))));
    frames.push(frame(200, 2, &M::ATT_POS_MOCAP(mocap_at_hover(0))));
    frames.push(frame(200, 1, &M::ATT_POS_MOCAP(mocap_at_hover(1))));
    let f = hover_with_hostile_sender(frames, 10.0).await;
    no_failsafe_and_tracked(&f);
    let truth = tracking_truth(&f, 1.0);
    let (worst, mean) = error_from(&truth, HOVER);
    check_envelope(&truth, &limits(), 0.0, HOVER);
    let n = check_setpoints_on_the_wire(&f.records, &limits());
    eprintln!("hostile frames: worst {worst:.4} m, mean {mean:.4} m, {n} setpoints");
    assert!(worst < 0.05, "{worst} m");
    assert_eq!(f.report.commands_refused, 0);
}

// A far-future mocap stamp from the pinned address is refused by fly's clock map without
// moving it (src/fly/clock.rs unit tests; the soak in tests/system/security.rs sends 10⁴ absurd
// stamps through the pinned address while flying).

/// 50 ms of mocap latency (`sitl.mocap.latency`: poses arrive 50 ms after the time they
/// carry). fly maps the mocap clock by the smallest delay seen, which folds a constant
/// latency into the clock offset: without `[fly] mocap_latency_s` every pose is dated
/// 50 ms late and the controller acts on where the vehicle was. Given the latency, the
/// estimator predicts over it. The same sidestep flown both ways (measured: without,
/// worst 13.1 cm and roll up to 0.33 rad; with, 11.5 cm and 0.23 rad, the nominal flight's
/// 11.3 cm): with the latency given it tracks like the nominal flight (bound 15 cm) within
/// Table 1, and swings the vehicle less than without.
#[test]
fn a_known_mocap_latency_is_compensated() {
    crate::common::in_the_background(async {
        let dir = tempfile::tempdir().unwrap();
        let mut c = airborne();
        c.mocap.latency = 0.05;
        let mut rolls = Vec::new();
        for known in [0.0, 0.05] {
            let mut settings = FlySettings::default();
            settings.fly.mocap_latency_s = known;
            let f = fly_with(
                c.clone(),
                settings,
                ControllerKind::Mpc,
                sidestep(),
                4.5,
                9.0,
                &dir.path().join(format!("mocap_lat_{known}.tlog")),
            )
            .await;
            no_failsafe_and_tracked(&f);
            let e = sidestep_error(&f);
            let truth = tracking_truth(&f, 0.0);
            let roll = truth
                .iter()
                .map(|s| s.state.euler.x.abs())
                .fold(0.0, f64::max);
            eprintln!(
            "mocap latency 50 ms, mocap_latency_s {known}: worst {e:.4} m, max roll {roll:.3} rad"
        );
            if known > 0.0 {
                check_envelope(&truth, &limits(), 0.0, HOVER);
                assert!(e < 0.15, "worst true error {e} m");
            }
            rolls.push(roll);
        }
        assert!(
            rolls[1] < rolls[0],
            "max roll compensated {} vs not {}",
            rolls[1],
            rolls[0]
        );
    })
}
