//! fly on a SITL that runs faster than real time (`slung sitl --speed 5`, no lockstep),
//! with `[fly] clock = "vehicle"`: fly's clock follows the autopilot's ATTITUDE
//! `time_boot_ms`, so it keeps 80 Hz of vehicle time and flies the figure-eight as at speed
//! 1. Times are vehicle (plant) seconds; NED, SI.

use crate::common::fly::{airborne, fly_against_realtime, fly_options, Flown};
use slung::config::Config;
use slung::fly::config::ClockKind;
use slung::fly::run::FlySettings;
use slung::fly::Phase;
use slung::metrics::{self, RunInfo, Tick};
use slung::mpc::{ControllerKind, FigureEight};

/// The airborne SITL at `speed`, fly on its clock: ramp to the figure-eight, 8 s of it, then
/// Ctrl-C (after 14 s of vehicle time: `14 / speed` of wall time).
async fn figure_eight_at(speed: f64, tlog: &std::path::Path) -> Flown {
    let mut sitl = airborne();
    sitl.speed = speed;
    let mut settings = FlySettings::default();
    settings.fly.clock = ClockKind::Vehicle;
    fly_against_realtime(sitl, settings, 14.0 / speed, |connect| {
        fly_options(
            connect,
            ControllerKind::Mpc,
            Box::new(FigureEight::default()),
            8.0,
            tlog,
        )
    })
    .await
}

/// The tracking phase's ticks (re-based to its start), its metrics, and the tick rate
/// over it [Hz of fly's clock].
fn tracking(f: &Flown) -> (metrics::Metrics, f64) {
    let track: Vec<Tick> = f.ticks_in(Phase::Track).into_iter().copied().collect();
    assert!(track.len() > 400, "{} tracking ticks", track.len());
    let t0 = track[0].t;
    let span = track.last().unwrap().t - t0;
    let rate = (track.len() - 1) as f64 / span;
    let track: Vec<Tick> = track.iter().map(|k| Tick { t: k.t - t0, ..*k }).collect();
    let cfg = Config::default();
    let info = RunInfo {
        controller: "mpc",
        solver: "riccati",
        trajectory: "figure8",
        tick_s: cfg.controller.tick_s(),
        wall_s: span,
    };
    (metrics::compute(&track, &cfg.limits, &info), rate)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn on_a_five_times_faster_sitl_fly_keeps_80_hz_of_vehicle_time() {
    let dir = tempfile::tempdir().unwrap();
    let fast = figure_eight_at(5.0, &dir.path().join("x5.tlog")).await;
    let real = figure_eight_at(1.0, &dir.path().join("x1.tlog")).await;
    for f in [&fast, &real] {
        assert!(f.report.failsafe.is_none(), "{:?}", f.report.failsafe);
        assert!(f.phases().contains(&Phase::Track), "{:?}", f.phases());
    }
    // On the vehicle's own clock: the setpoints the SITL obeyed per second of plant time,
    // over 6 s from 2 s after the first.
    let obeyed_rate = |f: &Flown| {
        let tr: Vec<_> = f.trace.iter().map(|s| s.snap).collect();
        let first = tr
            .iter()
            .find(|s| s.counters.setpoints_obeyed > 0)
            .expect("setpoints obeyed")
            .t;
        let at = |t: f64| tr.iter().find(|s| s.t >= t).expect("traced");
        let (a, b) = (at(first + 2.0), at(first + 8.0));
        (b.counters.setpoints_obeyed - a.counters.setpoints_obeyed) as f64 / (b.t - a.t)
    };
    let (sitl5, sitl1) = (obeyed_rate(&fast), obeyed_rate(&real));
    eprintln!("setpoints obeyed per plant second: speed 5 {sitl5:.1} Hz, speed 1 {sitl1:.1} Hz");
    assert!(
        (sitl5 - 80.0).abs() <= 4.0,
        "speed 5: {sitl5} Hz of vehicle time"
    );
    assert!((sitl1 - 80.0).abs() <= 4.0, "speed 1: {sitl1} Hz");
    let (m5, rate5) = tracking(&fast);
    let (m1, rate1) = tracking(&real);
    eprintln!(
        "speed 5: {rate5:.1} Hz of vehicle time, {:.2} / {:.2} mm; speed 1: {rate1:.1} Hz, {:.2} / {:.2} mm; overruns {} / {}",
        m5.mean_abs_x_err_vehicle_mm,
        m5.mean_abs_x_err_load_mm,
        m1.mean_abs_x_err_vehicle_mm,
        m1.mean_abs_x_err_load_mm,
        fast.report.overruns,
        real.report.overruns
    );
    assert!((rate5 - 80.0).abs() <= 4.0, "speed 5: {rate5} Hz");
    assert!((rate1 - 80.0).abs() <= 4.0, "speed 1: {rate1} Hz");
    assert!(
        (m5.mean_abs_x_err_vehicle_mm - m1.mean_abs_x_err_vehicle_mm).abs() <= 1.0,
        "vehicle {} vs {} mm",
        m5.mean_abs_x_err_vehicle_mm,
        m1.mean_abs_x_err_vehicle_mm
    );
    assert!(
        (m5.mean_abs_x_err_load_mm - m1.mean_abs_x_err_load_mm).abs() <= 1.0,
        "load {} vs {} mm",
        m5.mean_abs_x_err_load_mm,
        m1.mean_abs_x_err_load_mm
    );
}
