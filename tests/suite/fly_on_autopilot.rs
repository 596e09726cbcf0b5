//! `[fly] vehicle_source = "autopilot"` against the built-in SITL in lockstep: the
//! vehicle's pose from the autopilot's own estimate (ODOMETRY at PX4's own 30 Hz, or at the
//! 100 Hz fly asks for by default, `[fly] autopilot_pose_hz`; PX4 personality),
//! the load from mocap, on a vehicle whose body rates answer late, as PX4 SIH's do (slung
//! identify there: τ = 0.040 s and a 47.6 ms dead time).

use crate::common::fly::{airborne, fly_with};
use slung::fly::config::VehicleSource;
use slung::fly::run::FlySettings;
use slung::mpc::{ControllerKind, Hover, Reference};
use std::path::Path;

/// The rate loop's time constant τ [s] and the uplink's latency [s] of the SITL here.
const TAU_S: f64 = 0.04;
const LATENCY_S: f64 = 0.045;

/// On the autopilot's pose, the estimator must know the commands' delay: its newest
/// vehicle sample is a 30 Hz one, so it predicts the state over up to a tick and a half
/// more than on 100 Hz mocap, and a prediction that lets the commands act at once then
/// leads the vehicle by τ + latency. With `[estimator] command_delay` = τ + latency (what
/// `slung identify` reports), the hover holds within 10 mm; with none, the swing is not
/// damped and the flight ends in a failsafe or far off (on PX4 SIH: 144 mm, ±25° of roll
/// at saturated rates). On mocap the same vehicle hovers either way.
/// Hover for 10 s of plant time on `source` with `[estimator] command_delay` [s], the
/// autopilot's pose asked at `pose_hz` (0: its own 30 Hz): the true mean |r − r*| over its
/// last 5 s [m], the samples it is over, and the failsafe if any.
async fn hover(
    dir: &Path,
    source: VehicleSource,
    command_delay: f64,
    pose_hz: f64,
    name: &str,
) -> (f64, usize, Option<String>) {
    let mut sitl = airborne();
    sitl.plant.rate_time_constant = TAU_S;
    sitl.uplink.latency = LATENCY_S;
    let mut settings = FlySettings::default();
    settings.fly.vehicle_source = source;
    settings.fly.autopilot_pose_hz = pose_hz;
    settings.estimator.command_delay = command_delay;
    let tlog = dir.join(format!("{name}.tlog"));
    let f = fly_with(
        sitl,
        settings,
        ControllerKind::Mpc,
        Box::new(Hover::default()),
        12.0,
        10.0,
        &tlog,
    )
    .await;
    let r_ref = Hover::default().position(0.0);
    let err: Vec<f64> = f
        .trace
        .iter()
        .filter(|s| s.snap.t > 5.0 && s.snap.t <= 10.0)
        .map(|s| (s.snap.state.r - r_ref).norm())
        .collect();
    let mean = err.iter().sum::<f64>() / err.len().max(1) as f64;
    eprintln!(
        "{name}: mean |r − r*| {:.1} mm over {} samples; failsafe {:?}",
        mean * 1e3,
        err.len(),
        f.report.failsafe
    );
    (mean, err.len(), f.report.failsafe)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn on_the_autopilots_pose_the_command_delay_is_what_keeps_the_hover() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let delay = TAU_S + LATENCY_S;
    let (with, n, failsafe) =
        hover(d, VehicleSource::Autopilot, delay, 0.0, "autopilot_delay").await;
    assert!(n >= 390, "{n} truth samples");
    assert!(failsafe.is_none(), "{failsafe:?}");
    assert!(
        with <= 0.010,
        "on the autopilot's pose with command_delay: {with} m"
    );
    let (mocap, _, failsafe) = hover(d, VehicleSource::Mocap, 0.0, 0.0, "mocap_no_delay").await;
    assert!(failsafe.is_none(), "{failsafe:?}");
    assert!(mocap <= 0.05, "on mocap without command_delay: {mocap} m");
    let (without, _, failsafe) =
        hover(d, VehicleSource::Autopilot, 0.0, 0.0, "autopilot_no_delay").await;
    assert!(
        failsafe.is_some() || without > 10.0 * with,
        "on the autopilot's pose without command_delay: {without} m against {with} m"
    );
    // At the 100 Hz fly asks PX4 for by default, the same hover with the delay holds too.
    let (fast, _, failsafe) =
        hover(d, VehicleSource::Autopilot, delay, 100.0, "autopilot_100hz").await;
    assert!(failsafe.is_none(), "{failsafe:?}");
    assert!(fast <= 0.010, "on the autopilot's pose at 100 Hz: {fast} m");
}
