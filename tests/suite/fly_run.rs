//! `slung fly`'s task adapter over real UDP on ephemeral ports, against the built-in SITL
//! (PX4 personality): the setpoints on the wire (type_mask 128, hover thrust ≈ 0.79 under
//! the linear 14 N model), the setpoint rate with the MPC (default riccati solver) in the
//! loop, Ctrl-C (the
//! shutdown future) handing over to a safe mode before the stream stops, and no arming
//! without `--arm`. Each test runs a few seconds of real time.

use crate::common::fly::{
    airborne, airborne_with_dropout, check_stale_mocap_failsafe, fly_against, fly_against_realtime,
    fly_options, fly_with, hover_options, phase_at, phases, print_report, start_sitl, Flown,
};
use mavlink::dialects::ardupilotmega::{MavCmd, MavMessage, COMMAND_LONG_DATA};
use slung::cli::build_controller_untimed;
use slung::config::Config;
use slung::fly::config::TickOn;
use slung::fly::forwarding::ForwardEnd;
use slung::fly::run::{run, FlyOptions, FlySettings};
use slung::fly::Phase;
use slung::link::session::{Handover, SessionState};
use slung::link::tlog::{TlogReader, TlogRecord};
use slung::mpc::{ControllerKind, Hover, Reference};
use slung::replay::{replay, Alignment, ReplayOptions, ReplayResult};
use slung::sitl::{FlightMode, SitlConfig};
use std::path::Path;
use std::time::{Duration, Instant};

/// Hover (fly's default trajectory, for up to 60 s) against a fresh SITL running `sitl`
/// with `settings` and `controller`, Ctrl-C after `stop_after_s`; no `--arm`.
async fn hover_with(
    sitl: SitlConfig,
    settings: FlySettings,
    controller: ControllerKind,
    stop_after_s: f64,
    tlog: &Path,
) -> Flown {
    fly_with(
        sitl,
        settings,
        controller,
        Box::new(Hover::default()),
        60.0,
        stop_after_s,
        tlog,
    )
    .await
}

/// [`hover_with`] with the default settings.
async fn hover(
    sitl: SitlConfig,
    controller: ControllerKind,
    stop_after_s: f64,
    tlog: &Path,
) -> Flown {
    hover_with(sitl, FlySettings::default(), controller, stop_after_s, tlog).await
}

/// Every SET_ATTITUDE_TARGET in `records`: (tlog time [s], type_mask, normalised thrust).
fn setpoints(records: &[TlogRecord]) -> Vec<(f64, u8, f32)> {
    records
        .iter()
        .filter_map(|r| match &r.msg {
            MavMessage::SET_ATTITUDE_TARGET(d) => {
                Some((r.timestamp_us as f64 * 1e-6, d.type_mask.bits(), d.thrust))
            }
            _ => None,
        })
        .collect()
}

/// How many COMMAND_LONGs in `records` satisfy `pred`.
fn commands(records: &[TlogRecord], pred: impl Fn(&COMMAND_LONG_DATA) -> bool) -> usize {
    records
        .iter()
        .filter(|rec| matches!(&rec.msg, MavMessage::COMMAND_LONG(d) if pred(d)))
        .count()
}

/// `slung replay` of the flight recorded in `tlog` under `cfg`, with the (untimed) LQR as
/// controller and failsafe, aligned by best fit; `reestimate` re-runs the estimator.
fn replay_lqr(tlog: &Path, cfg: &Config, reestimate: bool) -> ReplayResult {
    let (records, counts) = TlogReader::open(tlog).unwrap().read_all();
    let lqr = || build_controller_untimed(cfg, ControllerKind::Lqr, "riccati").unwrap();
    replay(
        &records,
        counts,
        ReplayOptions {
            config: cfg.clone(),
            controller: lqr(),
            lqr: lqr(),
            trajectory: None,
            alignment: Alignment::BestFit,
            reestimate,
            parallel: None,
        },
    )
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn px4_airborne_mpc_on_the_wire_and_ctrl_c_hands_over_to_loiter() {
    let dir = tempfile::tempdir().unwrap();
    let tlog = dir.path().join("fly.tlog");
    // In real time: the 80 Hz wire rate on the wall clock, and the command latency.
    let f = fly_against_realtime(airborne(), FlySettings::default(), 7.0, |connect| {
        fly_options(
            connect,
            ControllerKind::Mpc,
            Box::new(Hover::default()),
            60.0,
            &tlog,
        )
    })
    .await;
    let r = &f.report;
    print_report(r);
    let phases = f.phases();
    for p in [Phase::Engage, Phase::Track, Phase::Handover, Phase::Done] {
        assert!(phases.contains(&p), "phase {p:?} in {phases:?}");
    }
    assert!(!phases.contains(&Phase::Takeoff), "airborne: no takeoff");
    assert!(r.failsafe.is_none(), "no failsafe: {:?}", r.failsafe);
    // Ctrl-C handed over to AUTO.LOITER, confirmed, before the stream stopped.
    assert_eq!(
        r.session,
        format!("{:?}", SessionState::HandedOver(Handover::Hold))
    );
    assert_eq!(f.last.mode, FlightMode::Hold, "the SITL holds");
    assert!(f.last.armed);
    assert!(!f.last.failsafe, "no offboard-loss failsafe on the vehicle");
    // On the wire: every setpoint has type_mask 128 (ATTITUDE_IGNORE).
    let sp = setpoints(&f.records);
    assert!(sp.len() > 200);
    assert!(
        sp.iter().all(|s| s.1 == 128),
        "type_mask 128 on every setpoint"
    );
    // Hover thrust under the linear model: (m_F + m_L) g / 14 N = 0.7918.
    let t_end = sp.last().unwrap().0;
    let late: Vec<f64> = sp
        .iter()
        .filter(|s| s.0 > t_end - 2.5 && s.0 < t_end - 0.5)
        .map(|s| s.2 as f64)
        .collect();
    let mean = late.iter().sum::<f64>() / late.len() as f64;
    eprintln!("mean hover thrust on the wire {mean:.4}");
    assert!((mean - 0.7918).abs() < 0.01, "hover thrust {mean}");
    // Setpoint rate with the MPC in the loop: within 5 % of 80 Hz over 3 s of tracking.
    let t_track = f.phase_at(Phase::Track).unwrap();
    let first = sp[0].0;
    let t_a = first + (t_track - r.phases[0].0).max(0.0) + 0.5;
    let t_b = t_a + 3.0;
    let n = sp.iter().filter(|s| s.0 >= t_a && s.0 < t_b).count();
    let rate = n as f64 / 3.0;
    let mut solve: Vec<f64> = r.ticks.iter().map(|t| t.solve_ms).collect();
    solve.sort_by(f64::total_cmp);
    eprintln!(
        "setpoint rate {rate:.1} Hz, overruns {}, solve median {:.2} ms, p99 {:.2} ms, max {:.2} ms",
        r.overruns,
        solve[solve.len() / 2],
        solve[solve.len() * 99 / 100],
        solve[solve.len() - 1]
    );
    assert!((rate - 80.0).abs() <= 4.0, "setpoint rate {rate} Hz");
    // The command latency, per setpoint: a sample waits at most one control period (12.5
    // ms) for its tick, plus the solve and the send; its stamp is no later than its
    // arrival. Replay reads the same figures back from the tlog.
    let lat = r.latency.expect("latency measured");
    eprintln!("{}", lat.summary());
    assert!(
        lat.samples as f64 >= 0.9 * r.setpoints_sent as f64,
        "{lat:?}"
    );
    assert!(
        lat.arrival_p50_ms > 0.0 && lat.arrival_p50_ms <= 12.5,
        "{lat:?}"
    );
    assert!(lat.arrival_p99_ms <= 25.0, "{lat:?}");
    assert!(lat.stamp_p50_ms >= lat.arrival_p50_ms - 1e-3, "{lat:?}");
    // The setpoints leave one control period apart on the wall clock.
    assert!((lat.interval_p50_ms - 12.5).abs() <= 1.0, "{lat:?}");
    let replayed = replay_lqr(&tlog, &Config::default(), false)
        .latency
        .expect("replay reads the latency records");
    assert_eq!(replayed.samples, lat.samples);
    assert!((replayed.arrival_p50_ms - lat.arrival_p50_ms).abs() < 1e-3);
    assert!((replayed.stamp_max_ms - lat.stamp_max_ms).abs() < 1e-3);
    // From the records' times (µs): the same intervals.
    assert!((replayed.interval_p50_ms - lat.interval_p50_ms).abs() < 2e-3);
    assert!((replayed.interval_max_ms - lat.interval_max_ms).abs() < 2e-3);
    let mpc_solved = r.ticks.iter().filter(|t| t.status == "solved").count();
    assert!(
        mpc_solved as f64 > 0.95 * r.ticks.len() as f64,
        "the MPC solved {mpc_solved} of {} ticks",
        r.ticks.len()
    );
    // Never an ARM command (no --arm).
    let arms = commands(&f.records, |d| {
        d.command == MavCmd::MAV_CMD_COMPONENT_ARM_DISARM && d.param1 == 1.0
    });
    assert_eq!(arms, 0, "no ARM command");
    // Telemetry for QGC / MAVExplorer.
    let nvf = f
        .records
        .iter()
        .filter(|rec| matches!(&rec.msg, MavMessage::NAMED_VALUE_FLOAT(_)))
        .count();
    assert!(
        nvf >= 3 * 5 * 10 / 2,
        "NAMED_VALUE_FLOAT at about 10 Hz: {nvf}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn on_the_ground_without_arm_it_never_arms() {
    let dir = tempfile::tempdir().unwrap();
    let tlog = dir.path().join("ground.tlog");
    let f = hover(SitlConfig::default(), ControllerKind::Lqr, 4.0, &tlog).await;
    let r = &f.report;
    print_report(r);
    assert!(r
        .events
        .iter()
        .any(|e| e.contains("waiting for the pilot to arm")));
    assert!(!f.last.armed, "the SITL is still disarmed");
    let arm_disarm = commands(&f.records, |d| {
        d.command == MavCmd::MAV_CMD_COMPONENT_ARM_DISARM
    });
    assert_eq!(arm_disarm, 0, "no arm or disarm command");
    assert!(!f.phases().contains(&Phase::Takeoff));
}

fn ardupilot(guid_options: u32) -> SitlConfig {
    let mut c = airborne();
    c.autopilot.personality = slung::sitl::Personality::Ardupilot;
    c.autopilot.guid_options = guid_options;
    // What fly needs of ArduPilot besides GUID_OPTIONS: thrust reaches the motors as sent
    // (no angle boost, no battery-voltage compensation), body rates flown as sent (no input
    // shaping; fly warns otherwise), and, until fly requests them with
    // SET_MESSAGE_INTERVAL, the telemetry rates it flies with (ArduPilot's defaults are
    // 10 Hz ATTITUDE and no LOCAL_POSITION_NED).
    c.autopilot.atc_angle_boost = 0;
    c.autopilot.mot_bat_volt_max = 0.0;
    c.autopilot.atc_accel_r_max = 0.0;
    c.autopilot.atc_accel_p_max = 0.0;
    c.autopilot.rates.attitude_hz = Some(50.0);
    c.autopilot.rates.local_position_hz = Some(30.0);
    c
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn ardupilot_without_guid_options_bit_3_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let tlog = dir.path().join("ap0.tlog");
    let f = hover(ardupilot(0), ControllerKind::Lqr, 8.0, &tlog).await;
    let r = &f.report;
    print_report(r);
    assert!(
        r.session.contains("GUID_OPTIONS = 0 lacks bit 3"),
        "refused in words: {}",
        r.session
    );
    assert_eq!(
        r.phases.last().unwrap().1,
        Phase::Done,
        "fly gives up at once"
    );
    assert!(r.phases.last().unwrap().0 < 6.0, "before the shutdown");
    assert!(f.records.iter().any(|rec| matches!(&rec.msg,
        MavMessage::PARAM_REQUEST_READ(d) if d.param_id.to_str().unwrap() == "GUID_OPTIONS")));
    let mode_switches = commands(&f.records, |d| d.command == MavCmd::MAV_CMD_DO_SET_MODE);
    assert_eq!(mode_switches, 0, "no mode switch");
    assert_ne!(f.last.mode, FlightMode::Offboard);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn ardupilot_with_bit_3_flies_guided_nogps_and_hands_over_to_brake() {
    let dir = tempfile::tempdir().unwrap();
    let tlog = dir.path().join("ap8.tlog");
    let f = hover(ardupilot(8), ControllerKind::Lqr, 6.0, &tlog).await;
    let r = &f.report;
    print_report(r);
    assert!(r
        .events
        .iter()
        .any(|e| e.contains("confirmed GUIDED_NOGPS")));
    assert!(f.phases().contains(&Phase::Track));
    assert!(r.session.contains("HandedOver(Hold)"), "{}", r.session);
    // ArduPilot BRAKE (17), fly's hand-over mode: it holds without RC (LOITER would
    // descend to the ground at the pilot's full rate).
    assert_eq!(f.last.mode, FlightMode::Hold);
    let guided_nogps = commands(&f.records, |d| {
        d.command == MavCmd::MAV_CMD_DO_SET_MODE && d.param2 == 20.0
    });
    assert!(guided_nogps > 0, "GUIDED_NOGPS (20) requested");
}

/// The whole sequence from the ground with `--arm`: take off with the load resting on the
/// ground, hover, lower the load until it touches down, move sideways, land. About 30 s of
/// plant time, flown in lockstep (a few seconds of wall time).
#[test]
fn px4_full_sequence_from_the_ground_with_the_load() {
    crate::common::in_the_background(async {
        let dir = tempfile::tempdir().unwrap();
        let tlog = dir.path().join("full.tlog");
        let mut settings = FlySettings::default();
        settings.fly.hover_s = 1.0;
        // Started as the vehicle boots: the SITL's PX4 fails its preflight checks for the first
        // 5 s (heartbeat UNINIT, ARM refused), as PX4 v1.15 does for 37-39 s.
        let mut sitl = SitlConfig::default();
        sitl.autopilot.preflight_s = 5.0;
        let f = fly_against(sitl, settings, 60.0, |connect| FlyOptions {
            arm: true,
            ..fly_options(
                connect,
                ControllerKind::Mpc,
                Box::new(Hover::default()),
                4.0,
                &tlog,
            )
        })
        .await;
        let r = &f.report;
        print_report(r);
        assert_eq!(
            f.phases(),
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
        // fly waited for the autopilot (no ARM refused), then took off.
        let waited = r
            .events
            .iter()
            .filter(|e| e.contains("waiting for PX4 to be ready to arm"))
            .count();
        assert_eq!(waited, 1, "{:?}", r.events);
        assert!(
            !r.events.iter().any(|e| e.contains("rejected ARM")),
            "{:?}",
            r.events
        );
        let takeoff = f.phase_at(Phase::Takeoff).unwrap();
        assert!((5.0..6.5).contains(&takeoff), "take-off at {takeoff} s");
        // The load was lifted: during tracking it hangs about l below the vehicle.
        let track = f.ticks_in(Phase::Track);
        let lifted = track.iter().filter(|t| t.z_load < -0.3).count();
        assert!(lifted as f64 > 0.9 * track.len() as f64, "load lifted");
        let zerr = track
            .iter()
            .map(|t| (t.x[2] - t.x_ref[2]).abs())
            .fold(0.0, f64::max);
        assert!(zerr < 0.15, "z error while hovering {zerr}");
        // After the hand-over to AUTO.LAND, the vehicle descends.
        assert_eq!(f.last.mode, FlightMode::Land);
        let d = (f.last.state.r.xy() - f.last.state.r_load.xy()).norm();
        assert!(d >= 0.5, "the vehicle lands {d} m from the load");
    })
}

/// The vehicle goes silent mid-flight (the SITL stops): the link-loss failsafe fires, fly
/// records it, asks for the autopilot's land mode, reports that it went unacknowledged,
/// and ends on its own.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn link_loss_mid_flight_is_recorded_and_land_is_requested() {
    let dir = tempfile::tempdir().unwrap();
    let tlog = dir.path().join("lost.tlog");
    // HEARTBEAT at 4 Hz: with PX4's 1 Hz a 1 s link timeout fires on any jitter of the
    // heartbeat before the SITL stops (seen on a loaded CI machine, ci-main49: "link lost:
    // no heartbeat for 1.00 s", then "link restored", then an AUTO.LAND that was
    // acknowledged).
    let mut sitl_cfg = airborne();
    sitl_cfg.autopilot.rates.heartbeat_hz = Some(4.0);
    let sitl = start_sitl(sitl_cfg, "udpin:127.0.0.1:0", Instant::now()).await;
    let port = sitl.port;
    // The SITL stops 5 s after it started.
    let sitl_task = tokio::spawn(async move {
        tokio::time::sleep(Duration::from_secs(5)).await;
        sitl.stop().await
    });
    let mut settings = FlySettings::default();
    settings.fly.session.link_timeout_s = 1.0;
    settings.fly.session.ack_timeout_s = 0.3;
    settings.fly.session.max_tries = 2;
    let opts = hover_options(format!("udpout:127.0.0.1:{port}"), &tlog);
    let r = tokio::time::timeout(
        Duration::from_secs(20),
        run(settings, opts, std::future::pending::<()>()),
    )
    .await
    .expect("fly ends by itself after the link loss")
    .unwrap();
    let _ = sitl_task.await;
    print_report(&r);
    let f = r.failsafe.as_deref().unwrap_or("");
    assert!(f.starts_with("link lost"), "failsafe: {f}");
    assert!(phase_at(&r, Phase::FailsafeLand).is_some(), "failsafe land");
    assert!(r.events.iter().any(|e| e.starts_with("link lost")));
    assert!(
        r.events
            .iter()
            .any(|e| e.contains("did not acknowledge AUTO.LAND after 2 tries")),
        "the unacknowledged land request is reported"
    );
    let (records, _) = TlogReader::open(&tlog).unwrap().read_all();
    let is_land = |m: &MavMessage| {
        matches!(m, MavMessage::COMMAND_LONG(d) if d.command == MavCmd::MAV_CMD_DO_SET_MODE
            && d.param2 == 4.0 && d.param3 == 6.0)
    };
    let lands = records.iter().filter(|rec| is_land(&rec.msg)).count();
    assert_eq!(lands, 2, "AUTO.LAND requested, and retried once");
    // It fires link_timeout_s (1 s) after the autopilot's last HEARTBEAT, both on the
    // tlog's clock: the silence is measured, not assumed from the SITL's 5 s (the SITL
    // stops at the instant of a heartbeat, which it may or may not have sent, and fly
    // starts later than the SITL, by more on a loaded machine).
    let t_us = |rec: &TlogRecord| rec.timestamp_us as f64 * 1e-6;
    let last_heard = records
        .iter()
        .filter(|rec| rec.header.system_id == 1 && matches!(rec.msg, MavMessage::HEARTBEAT(_)))
        .map(t_us)
        .fold(f64::NAN, f64::max);
    let first_land = records
        .iter()
        .find(|rec| is_land(&rec.msg))
        .map(t_us)
        .unwrap();
    let silence = first_land - last_heard;
    assert!(
        (1.0..1.0 + 0.3).contains(&silence),
        "fires ~1 s after silence: {silence} s"
    );
}

/// Mocap stops mid-flight: after `mocap_max_age_s` the stale-mocap failsafe hands the
/// vehicle to AUTO.LOITER, and `failsafe_hold_s` later to AUTO.LAND.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn stale_mocap_over_udp_holds_then_lands() {
    let dir = tempfile::tempdir().unwrap();
    let tlog = dir.path().join("stale.tlog");
    let mut settings = FlySettings::default();
    settings.fly.failsafe_hold_s = 1.0;
    let f = hover_with(
        airborne_with_dropout(4.5, 30.0),
        settings.clone(),
        ControllerKind::Lqr,
        12.0,
        &tlog,
    )
    .await;
    let r = &f.report;
    print_report(r);
    check_stale_mocap_failsafe(&f, &settings, 4.5);
    assert!(r.events.iter().any(|e| e.contains("AUTO.LOITER")));
    assert!(r.session.contains("HandedOver(Land)"), "{}", r.session);
    assert_eq!(f.last.mode, FlightMode::Land);
    assert!(r.phases.last().unwrap().0 < 11.0, "fly ends on its own");
    // The tlog carries the failsafe and its reason, and replay reports them.
    let rep = replay_lqr(&tlog, &Config::default(), false);
    let fs: Vec<&str> = rep.failsafes.iter().map(|e| e.what.as_str()).collect();
    assert!(
        fs.iter()
            .any(|w| w.starts_with("fly failsafe: stale mocap")),
        "{fs:?}"
    );
    assert!(
        rep.reference.contains("recorded trajectory hover"),
        "{}",
        rep.reference
    );
}

/// A 300 ms mocap dropout is coasted through on the estimator's prediction: no failsafe, no
/// crash, no fly-away.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_300_ms_mocap_dropout_is_coasted_through() {
    let dir = tempfile::tempdir().unwrap();
    let tlog = dir.path().join("drop.tlog");
    let f = hover(
        airborne_with_dropout(4.5, 0.3),
        ControllerKind::Lqr,
        7.0,
        &tlog,
    )
    .await;
    let r = &f.report;
    assert!(r.failsafe.is_none(), "{:?}", r.failsafe);
    let worst = r
        .ticks
        .iter()
        .filter(|t| t.t > 4.0)
        .map(|t| (t.x.fixed_rows::<3>(0) - t.x_ref.fixed_rows::<3>(0)).norm())
        .fold(0.0, f64::max);
    let truth = (f.last.state.r - Hover::default().position(0.0)).norm();
    eprintln!("worst estimated error after the dropout {worst:.3} m, true {truth:.3} m");
    assert!(worst < 0.1, "estimated position error {worst} m");
    assert!(truth < 0.1, "true position error at the end {truth} m");
}

/// Offset-free control over MAVLink (issue 14): the SITL's plant makes 15 % less thrust
/// than commanded and a 2 m/s wind blows north on its load, which no model here has.
/// Three hovers side by side, 16 s each: fly's default (the disturbance observer), the
/// paper's z integrator alone, and neither. The offsets are the SITL's truth averaged over
/// the last 4 s. With the observer the load sits on its reference (within 3 mm: the
/// estimator's own bias and the mocap's noise over MAVLink; 0.2 mm in `slung sim`),
/// the vehicle upwind of it by the lean the wind's drag gives the load (l·d_L/g ≈ 21 mm);
/// the integrator removes the z offset only; with neither the load is off by centimetres.
/// The LQR keeps the solver's timing on a busy machine out of this test.
#[test]
fn offset_free_holds_the_load_under_wind_and_a_thrust_deficit_over_mavlink() {
    crate::common::in_the_background(async {
        let dir = tempfile::tempdir().unwrap();
        let flight = |observer: bool, integrator: bool| {
            let tlog = dir.path().join(format!("of-{observer}-{integrator}.tlog"));
            async move {
                let mut sitl = airborne();
                sitl.plant.thrust_factor = 0.85;
                sitl.plant.wind_ned = [2.0, 0.0, 0.0];
                let mut settings = FlySettings::default();
                settings.fly.offset_free.enabled = observer;
                settings.fly.z_integrator.enabled = integrator;
                hover_with(sitl, settings, ControllerKind::Lqr, 16.0, &tlog).await
            }
        };
        let (of, zi, none) = tokio::join!(
            flight(true, false),
            flight(false, true),
            flight(false, false)
        );
        let p = slung::model::Params::default();
        let r_ref = Hover::default().position(0.0);
        let l_ref = r_ref + nalgebra::Vector3::new(0.0, 0.0, p.cable_length);
        let offsets = |f: &Flown, name: &str| {
            assert!(
                f.report.failsafe.is_none(),
                "{name}: {:?}",
                f.report.failsafe
            );
            let track = f.ticks_in(Phase::Track);
            let t_end = track.last().unwrap().t;
            let truth = f.truth_between(t_end - 4.0, t_end);
            assert!(truth.len() > 300, "{name}: {} truth samples", truth.len());
            let n = truth.len() as f64;
            let v = truth
                .iter()
                .map(|s| s.state.r - r_ref)
                .sum::<nalgebra::Vector3<f64>>()
                / n;
            let l = truth
                .iter()
                .map(|s| s.state.r_load - l_ref)
                .sum::<nalgebra::Vector3<f64>>()
                / n;
            eprintln!(
            "{name}: load offset {:.1} mm ({:+.1}, {:+.1}, {:+.1}), vehicle {:.1} mm ({:+.1}, {:+.1}, {:+.1})",
            l.norm() * 1e3, l.x * 1e3, l.y * 1e3, l.z * 1e3,
            v.norm() * 1e3, v.x * 1e3, v.y * 1e3, v.z * 1e3
        );
            (l, v)
        };
        let (l_of, v_of) = offsets(&of, "observer");
        let (l_zi, v_zi) = offsets(&zi, "z integrator");
        let (l_no, _) = offsets(&none, "neither");
        // The observer's estimate (NED m/s²): the thrust deficit as a push down on the vehicle
        // (0.15 f_T / m_F ≈ 2.1 m/s²) and the wind's drag on the load (≈ 0.20 m/s² north).
        let d = of.report.disturbance.expect("the estimate in the report");
        eprintln!("estimate {d:?}");
        assert!((d.vehicle[2] - 2.1).abs() < 0.3, "{d:?}");
        assert!((d.load[0] - 0.2).abs() < 0.05, "{d:?}");
        assert!(l_of.norm() < 0.003, "observer: load offset {l_of}");
        // The vehicle leans upwind (south) of the load by l·sin(α), tan α = d_L/g.
        let lean = p.cable_length * (0.2018f64 / p.g).atan().sin();
        assert!(
            (v_of.x + lean).abs() < 0.004,
            "observer: vehicle {v_of}, lean {lean}"
        );
        assert!(v_of.z.abs() < 0.003, "observer: vehicle z {v_of}");
        // The integrator removes the z offset only.
        assert!(v_zi.z.abs() < 0.02, "integrator: vehicle z {v_zi}");
        assert!(l_zi.norm() > 5.0 * l_of.norm(), "integrator: load {l_zi}");
        assert!(
            l_no.norm() > 0.03 && l_no.norm() > 10.0 * l_of.norm(),
            "neither: load {l_no}"
        );
    })
}

/// The real PX4-SITL topology: fly listens (`udpin`, here on an ephemeral port), the vehicle
/// sends to it, fly pins the vehicle's address and answers there; a datagram from another
/// address (a second "vehicle" claiming the same system id and OFFBOARD) does not redirect
/// or confuse the session.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn udpin_pins_the_vehicle_and_ignores_a_rogue_sender() {
    let dir = tempfile::tempdir().unwrap();
    let tlog = dir.path().join("udpin.tlog");
    let (bound_tx, bound_rx) = tokio::sync::oneshot::channel();
    let mut opts = hover_options("udpin:127.0.0.1:0".into(), &tlog);
    opts.bound = Some(bound_tx);
    let fly = tokio::spawn(run(
        FlySettings::default(),
        opts,
        tokio::time::sleep(Duration::from_secs(6)),
    ));
    let fly_addr = bound_rx.await.unwrap().expect("a UDP address");
    let sitl = start_sitl(
        airborne(),
        &format!("udpout:127.0.0.1:{}", fly_addr.port()),
        Instant::now(),
    )
    .await;
    // A rogue sender: heartbeats from sysid 1 (the vehicle's id) claiming POSCTL, armed,
    // every 100 ms from another socket.
    let rogue = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let hb = slung::link::messages::autopilot_heartbeat(&slung::link::messages::AutopilotStatus {
        autopilot: slung::link::messages::AutopilotKind::Px4,
        vehicle_type: mavlink::dialects::ardupilotmega::MavType::MAV_TYPE_QUADROTOR,
        armed: true,
        custom_mode: 3 << 16,
        system_status: mavlink::dialects::ardupilotmega::MavState::MAV_STATE_ACTIVE,
    });
    let header = mavlink::MavHeader {
        system_id: 1,
        component_id: 1,
        sequence: 0,
    };
    let bytes = slung::link::frame::encode_v2(&header, &hb);
    let rogue_task = tokio::spawn(async move {
        tokio::time::sleep(Duration::from_millis(1500)).await;
        let mut buf = [0u8; 512];
        let mut got = 0usize;
        for _ in 0..40 {
            let _ = rogue.send_to(&bytes, fly_addr).await;
            while let Ok(Ok(_)) =
                tokio::time::timeout(Duration::from_millis(1), rogue.recv_from(&mut buf)).await
            {
                got += 1;
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        got
    });
    let r = tokio::time::timeout(Duration::from_secs(20), fly)
        .await
        .unwrap()
        .unwrap()
        .unwrap();
    let rogue_got = rogue_task.await.unwrap();
    tokio::time::sleep(Duration::from_millis(300)).await;
    let last = sitl.last();
    sitl.stop().await;
    print_report(&r);
    assert_eq!(rogue_got, 0, "nothing was sent to the rogue address");
    assert!(
        r.link.from_unpinned > 0,
        "the rogue frames arrived and were counted"
    );
    let phases = phases(&r);
    assert!(phases.contains(&Phase::Track), "{phases:?}");
    assert!(r.session.contains("HandedOver(Hold)"), "{}", r.session);
    assert_eq!(last.mode, FlightMode::Hold);
}

/// `[fly] vehicle_source = "autopilot"`: the vehicle pose comes from the autopilot's
/// LOCAL_POSITION_NED + ATTITUDE (the load still from mocap), and the vehicle hovers on it.
/// To show the mocap vehicle stream is not used, the SITL drops the vehicle's mocap entirely
/// (a dropout over the whole flight): with the mocap source that would be the stale-mocap
/// failsafe.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_vehicle_state_can_come_from_the_autopilot() {
    let dir = tempfile::tempdir().unwrap();
    let tlog = dir.path().join("ap.tlog");
    let mut sitl = airborne();
    // The vehicle's mocap samples never arrive: its component is not the one fly listens to.
    sitl.autopilot.mocap_vehicle_component = 9;
    let mut settings = FlySettings::default();
    settings.fly.vehicle_source = slung::fly::config::VehicleSource::Autopilot;
    let cfg = Config {
        fly: settings.fly.clone(),
        ..Config::default()
    };
    let f = hover_with(sitl, settings, ControllerKind::Lqr, 5.0, &tlog).await;
    let r = &f.report;
    let phases = f.phases();
    assert!(phases.contains(&Phase::Track), "{phases:?}");
    assert!(r.failsafe.is_none(), "{:?}", r.failsafe);
    let truth = (f.last.state.r - Hover::default().position(0.0)).norm();
    assert!(truth < 0.1, "true position error at the end {truth} m");
    assert!(r.ticks.len() > 200, "{} control ticks", r.ticks.len());
    // Replay routes the recorded autopilot pose as fly did (the same `fly::intake`), so the
    // re-run estimator gives, bit for bit, the state fly's controller used on every tick.
    let rep = replay_lqr(&tlog, &cfg, true);
    assert_eq!(rep.estimator.ticks, r.ticks.len(), "{:?}", rep.estimator);
    assert_eq!(rep.estimator.max_state_abs, 0.0, "{:?}", rep.estimator);
    for d in rep.commands.max_abs {
        assert!(d <= 1e-5, "{:?}", rep.commands);
    }
}

/// `vehicle_source = "autopilot"` with `--forward-mocap`: the vehicle's mocap is not what
/// fly estimates from (the autopilot's pose is), but it is what fly forwards, so that the
/// autopilot's EKF fuses it and its estimate, which fly then flies on, shares the mocap's
/// frame with the tracked load (PX4 on vision: `tests/system/px4_sitl.rs`). In lockstep:
/// every one of the SITL's 200 Hz vehicle samples after discovery is forwarded once.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn on_the_autopilots_pose_the_vehicles_mocap_is_still_forwarded() {
    let dir = tempfile::tempdir().unwrap();
    let tlog = dir.path().join("ap_forward.tlog");
    let mut settings = FlySettings::default();
    settings.fly.vehicle_source = slung::fly::config::VehicleSource::Autopilot;
    let f = fly_against(airborne(), settings, 3.0, |connect| FlyOptions {
        forward_mocap: true,
        ..hover_options(connect, &tlog)
    })
    .await;
    let r = &f.report;
    assert!(r.failsafe.is_none(), "{:?}", r.failsafe);
    assert!(phases(r).contains(&Phase::Track), "{:?}", phases(r));
    let from = |sys: u32, what: fn(&MavMessage) -> bool| {
        f.records
            .iter()
            .filter(|x| x.header.system_id == sys && what(&x.msg))
            .count()
    };
    let mocap_vehicle = f
        .records
        .iter()
        .filter(|x| matches!(&x.msg, MavMessage::ATT_POS_MOCAP(_)) && x.header.component_id == 1)
        .count();
    let gcs = u32::from(
        slung::fly::config::FlyConfig::default()
            .session
            .gcs_system_id,
    );
    let forwarded = from(gcs, |m| matches!(m, MavMessage::ODOMETRY(_)));
    let own = from(1, |m| {
        matches!(
            m,
            MavMessage::ODOMETRY(_) | MavMessage::LOCAL_POSITION_NED(_)
        )
    });
    eprintln!(
        "{mocap_vehicle} vehicle mocap samples, {forwarded} forwarded; {own} autopilot poses; \
         vehicle samples accepted {}",
        r.estimator.vehicle.accepted
    );
    // Forwarded: each vehicle sample once, from discovery on (a few before it, none after).
    assert!(mocap_vehicle > 500, "{mocap_vehicle}");
    assert!(
        forwarded <= mocap_vehicle && forwarded + 20 >= mocap_vehicle,
        "{forwarded} of {mocap_vehicle}"
    );
    // Estimated from: the autopilot's pose (ODOMETRY, asked at 100 Hz: `[fly]
    // autopilot_pose_hz`), not the 200 Hz mocap, which carries no velocity.
    let accepted = r.estimator.vehicle.accepted as usize;
    assert!(accepted * 3 < mocap_vehicle * 2, "{accepted} accepted");
    assert!(
        accepted <= own && own * 3 > mocap_vehicle,
        "{accepted} accepted of {own} autopilot poses"
    );
    assert!(
        r.estimator.vehicle.velocities as usize * 10 >= accepted * 9,
        "{accepted} accepted, {} with the autopilot's velocity",
        r.estimator.vehicle.velocities
    );
}

/// The controller dies mid-flight (its task is aborted: no hand-over, the setpoint stream
/// just stops). The SITL's offboard-loss failsafe takes over after COM_OF_LOSS_T (1 s),
/// as PX4 v1.15 does with its defaults and no RC: POSCTL, a descent at MPC_LAND_SPEED
/// (0.7 m/s) to the ground, disarmed, with no fly-away.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn offboard_loss_failsafe_when_the_controller_stops() {
    let dir = tempfile::tempdir().unwrap();
    let mut sitl = start_sitl(airborne(), "udpin:127.0.0.1:0", Instant::now()).await;
    let opts = hover_options(
        format!("udpout:127.0.0.1:{}", sitl.port),
        &dir.path().join("loss.tlog"),
    );
    let mut settings = FlySettings::default();
    settings.fly.settle_s = 0.0;
    let fly = tokio::spawn(run(settings, opts, std::future::pending()));
    // Wait until the vehicle flies offboard, then a little more.
    let t_off = sitl
        .wait_for(Duration::from_secs(10), |s| s.mode == FlightMode::Offboard)
        .await;
    assert!(t_off.is_some(), "never reached offboard");
    tokio::time::sleep(Duration::from_secs(2)).await;
    fly.abort();
    let _ = fly.await;
    let killed = Instant::now();
    let start = sitl.last().state.r;
    // The failsafe within COM_OF_LOSS_T (1 s) plus margin.
    let failsafe = sitl
        .wait_for(Duration::from_secs(3), |s| {
            s.failsafe && s.mode == FlightMode::Position
        })
        .await;
    assert!(failsafe.is_some(), "no failsafe after the stream stopped");
    let dt = killed.elapsed().as_secs_f64();
    assert!((0.8..2.5).contains(&dt), "failsafe after {dt} s");
    // Then down and disarmed, without flying away: PX4 keeps the last rate setpoint for
    // COM_OF_LOSS_T before its failsafe, so some drift is expected (up to ≈ ½ g tan(Δθ) t²
    // ≈ 1 m for a last pitch-rate command of 0.2 rad/s); a fly-away would leave this bound
    // fast.
    let vz_max = std::cell::Cell::new(0.0f64);
    let down = sitl
        .wait_for(Duration::from_secs(10), |s| {
            let d = s.state.r - start;
            assert!(
                (d.x * d.x + d.y * d.y).sqrt() < 2.0,
                "drifted {d:?} during the failsafe"
            );
            vz_max.set(vz_max.get().max(s.state.v_ned().z));
            !s.armed
        })
        .await;
    assert!(down.is_some(), "the failsafe never came down");
    let vz_max = vz_max.get();
    assert!(
        vz_max < 0.85,
        "descended at up to {vz_max} m/s (MPC_LAND_SPEED 0.7)"
    );
    sitl.stop().await;
}

/// `--realtime`: the control thread runs under SCHED_FIFO where the OS permits it, and the
/// report says why not where it does not (a probe thread tells which case this machine is).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn realtime_raises_the_control_thread_or_says_why_not() {
    let permitted = std::thread::spawn(slung::fly::realtime::raise_current_thread)
        .join()
        .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let tlog = dir.path().join("rt.tlog");
    let f = fly_against(airborne(), FlySettings::default(), 2.0, |connect| {
        let mut o = hover_options(connect, &tlog);
        o.realtime = true;
        o
    })
    .await;
    assert!(f.report.failsafe.is_none(), "{:?}", f.report.failsafe);
    match (permitted, f.report.realtime.clone().expect("asked for")) {
        (Ok(()), Ok(())) => {}
        (Err(_), Err(why)) => assert!(why.contains("CAP_SYS_NICE"), "{why}"),
        (p, r) => panic!("probe {p:?}, flight {r:?}"),
    }
}

/// The ODOMETRY fly sent (forwarded mocap), by tlog time [s].
fn odometry_times(records: &[TlogRecord]) -> Vec<f64> {
    records
        .iter()
        .filter(|r| matches!(&r.msg, MavMessage::ODOMETRY(_)))
        .map(|r| r.timestamp_us as f64 * 1e-6)
        .collect()
}

/// `--forward-mocap`: the autopilot's hold may fly on the forwarded pose (PX4's EKF2 on
/// vision), so after Ctrl-C's hand-over fly goes on forwarding it, and on sending its
/// heartbeat, until a second stop; with `forward_after_handover_s = 0` it stops at the
/// hand-over, as before. In real time: the forwarding is for a real vehicle.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn forwarded_mocap_goes_on_after_the_hand_over_until_a_second_ctrl_c() {
    let dir = tempfile::tempdir().unwrap();
    let mut ends = Vec::new();
    for (k, limit_s) in [(0, 120.0), (1, 0.0)] {
        let tlog = dir.path().join(format!("forward{k}.tlog"));
        let mut settings = FlySettings::default();
        settings.fly.forward_after_handover_s = limit_s;
        // Ctrl-C 3 s in; the second 3 s after the first (the stop and its 1 s settle take
        // about 1.2 s of them). The second stop's wall time, on the tlog's clock, is kept:
        // the forwarding is measured against it, so a slow start or hand-over on a loaded
        // machine shortens what is expected rather than failing.
        let second_stop = unix_s() + 6.0;
        let f = fly_against_realtime(airborne(), settings, 3.0, |connect| FlyOptions {
            forward_mocap: true,
            stop_forwarding: Some(Box::pin(tokio::time::sleep(Duration::from_secs(6)))),
            ..fly_options(
                connect,
                ControllerKind::Lqr,
                Box::new(Hover::default()),
                60.0,
                &tlog,
            )
        })
        .await;
        let r = &f.report;
        print_report(r);
        assert_eq!(
            r.session,
            format!("{:?}", SessionState::HandedOver(Handover::Hold))
        );
        assert_eq!(f.last.mode, FlightMode::Hold, "the SITL holds");
        assert!(f.last.armed);
        let sp = setpoints(&f.records);
        let last_setpoint = sp.last().expect("setpoints").0;
        let odo = odometry_times(&f.records);
        let before = odo.iter().filter(|&&t| t <= last_setpoint).count();
        let after: Vec<f64> = odo.iter().copied().filter(|&t| t > last_setpoint).collect();
        eprintln!(
            "forward_after_handover_s = {limit_s}: {before} ODOMETRY up to the last setpoint, \
             {} after it (over {:.2} s); report {:?}",
            after.len(),
            after.last().map(|t| t - last_setpoint).unwrap_or(0.0),
            r.forwarded
        );
        assert!(before > 100, "forwarded while flying: {before}");
        if limit_s > 0.0 {
            let fw = r.forwarded.expect("forwarding went on after the hand-over");
            assert_eq!(fw.ended, ForwardEnd::Stopped);
            // From the hand-over (about 4.2 s in, the last setpoint) to the second stop (6 s
            // in), at the SITL's 200 Hz mocap.
            let expected = second_stop - last_setpoint;
            assert!(
                expected > 0.3,
                "the hand-over came {expected} s before the second stop"
            );
            assert!(
                (fw.seconds - expected).abs() < 0.3,
                "{fw:?}, expected {expected} s"
            );
            assert!(fw.poses as f64 >= 0.8 * 200.0 * fw.seconds, "{fw:?}");
            // Those, and the ones of the wait for the controller's end after its last
            // setpoint (0.3 s here).
            assert!(
                after.len() >= fw.poses as usize && after.len() <= fw.poses as usize + 100,
                "{} {fw:?}",
                after.len()
            );
            // Up to the second stop, without a gap.
            let gap = after.windows(2).map(|w| w[1] - w[0]).fold(0.0, f64::max);
            assert!(gap < 0.1, "largest gap {gap} s");
            // ... and it ended at the second stop.
            let end = after.last().unwrap();
            assert!(
                (end - second_stop).abs() < 0.2,
                "last pose {end}, stop {second_stop}"
            );
            ends.push(end - last_setpoint);
        } else {
            assert!(r.forwarded.is_none(), "{:?}", r.forwarded);
            // The last poses forwarded at the controller's end, within 0.5 s of its last
            // setpoint.
            let span = after.last().map(|t| t - last_setpoint).unwrap_or(0.0);
            assert!(span < 0.5, "forwarded {span} s after the last setpoint");
        }
    }
    assert!(ends[0] > 0.3, "{ends:?}");
}

/// Now on the tlog's clock: seconds since the Unix epoch.
fn unix_s() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_secs_f64()
}

/// `[fly] tick_on = "sample"`: three real-time hovers side by side against fresh SITLs (200
/// Hz mocap), one on the 80 Hz grid, one ticking on sample arrival, one ticking on arrival
/// and solved ahead. On the grid a sample waits for its tick, half a mocap period at the
/// median; on arrival the tick answers it at once, and the wire still carries 80 Hz.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn ticks_on_samples_answer_each_sample_at_once_and_keep_80_hz() {
    let dir = tempfile::tempdir().unwrap();
    let flight = |tick_on: TickOn, solve_ahead: bool, name: &str| {
        let tlog = dir.path().join(name);
        let mut settings = FlySettings::default();
        settings.fly.tick_on = tick_on;
        settings.fly.solve_ahead = solve_ahead;
        async move {
            fly_against_realtime(airborne(), settings, 5.5, |connect| {
                fly_options(
                    connect,
                    ControllerKind::Mpc,
                    Box::new(Hover::default()),
                    60.0,
                    &tlog,
                )
            })
            .await
        }
    };
    let (grid, on_sample, ahead) = tokio::join!(
        flight(TickOn::Clock, false, "grid.tlog"),
        flight(TickOn::Sample, false, "sample.tlog"),
        flight(TickOn::Sample, true, "ahead.tlog")
    );
    let (lg, ls) = (
        grid.report.latency.expect("latency"),
        on_sample.report.latency.expect("latency"),
    );
    eprintln!(
        "on the grid: {}\non samples: {}\non samples, solved ahead: {}",
        lg.summary(),
        ls.summary(),
        ahead
            .report
            .latency
            .map(|l| l.summary())
            .unwrap_or_default()
    );
    for f in [&grid, &on_sample, &ahead] {
        assert!(f.report.failsafe.is_none(), "{:?}", f.report.failsafe);
        assert!(f.phases().contains(&Phase::Track));
    }
    // Solved ahead (`[fly] solve_ahead`): nearly every tick corrected from its ahead solve,
    // although its tick ran when its sample came, not when predicted; and replay reproduces
    // the commands from the recorded ahead solves (up to a solve that hit fly's wall-clock
    // limit on a busy machine, which replay counts and cannot reproduce).
    let n = ahead.report.ticks.len() as u64;
    assert!(
        ahead.report.ahead_ticks * 10 >= n * 9,
        "{} of {n} ticks corrected",
        ahead.report.ahead_ticks
    );
    assert!(
        ahead.report.latency.expect("latency").arrival_p50_ms < 2.5,
        "{:?}",
        ahead.report.latency
    );
    let mut cfg = Config::default();
    cfg.fly.tick_on = TickOn::Sample;
    cfg.fly.solve_ahead = true;
    let (records, counts) = TlogReader::open(&dir.path().join("ahead.tlog"))
        .unwrap()
        .read_all();
    let r = super::replay::run_replay_jobs(
        &cfg,
        &records,
        counts,
        Some(Box::new(Hover::default())),
        false,
        1,
    );
    eprintln!("solved ahead, replayed: {:?}", r.commands);
    assert!(
        r.commands.compared_before_fallback > 300,
        "{:?}",
        r.commands
    );
    assert!(
        r.commands
            .max_abs_before_fallback
            .iter()
            .all(|d| *d <= 1e-5),
        "{:?}",
        r.commands
    );
    // Half a mocap period (2.5 ms) is the grid's median wait alone.
    assert!(ls.arrival_p50_ms < 2.5, "{ls:?}");
    assert!(ls.arrival_p50_ms < lg.arrival_p50_ms, "{ls:?} / {lg:?}");
    // 80 Hz on the wire while tracking, and the mean interval 12.5 ms.
    let sp = setpoints(&on_sample.records);
    let t_track = on_sample.phase_at(Phase::Track).unwrap();
    let t_a = sp[0].0 + (t_track - on_sample.report.phases[0].0).max(0.0) + 0.5;
    let t_b = sp.last().unwrap().0 - 0.5;
    assert!(t_b - t_a > 1.5, "{t_a} .. {t_b}");
    let n = sp.iter().filter(|s| s.0 >= t_a && s.0 < t_b).count();
    let rate = n as f64 / (t_b - t_a);
    assert!(
        (rate - 80.0).abs() <= 4.0,
        "{n} setpoints in {} s",
        t_b - t_a
    );
    let t: Vec<f64> = on_sample.report.ticks.iter().map(|k| k.t).collect();
    let iv: Vec<f64> = t.windows(2).map(|w| w[1] - w[0]).collect();
    // Against a 200 Hz stream the intervals are 10 and 15 ms, never under half a period.
    assert!(
        iv.iter().all(|&d| d >= 0.5 * 0.0125 - 1e-6),
        "shortest interval {:?} s",
        iv.iter().copied().reduce(f64::min)
    );
    let mean = (t[t.len() - 1] - t[0]) / (t.len() - 1) as f64;
    assert!(
        (mean - 0.0125).abs() < 0.0005,
        "mean tick interval {mean} s"
    );
}
