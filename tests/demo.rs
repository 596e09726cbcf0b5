//! `slung demo` end to end: the SITL and `fly` in one process over loopback UDP on
//! ephemeral ports, flying the PX4-style sequence from the ground: take off with the load
//! resting beside the feet, a short figure-eight, lower the load, side-step, land. About
//! 30 s of real time.

use slung::cli::build_controller;
use slung::config::Config;
use slung::demo::{self, DemoOptions};
use slung::link::tlog::TlogReader;
use slung::mpc::{ControllerKind, FigureEight};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn px4_demo_takes_off_tracks_lowers_and_lands() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = Config::default();
    let opts = DemoOptions {
        controller: build_controller(&cfg, ControllerKind::Mpc, "riccati").unwrap(),
        lqr: build_controller(&cfg, ControllerKind::Lqr, "riccati").unwrap(),
        trajectory: Box::new(FigureEight::default()),
        duration_s: 8.0,
        out_dir: dir.path().to_path_buf(),
        status_line: false,
    };
    let r = demo::run(&cfg, opts, std::future::pending()).await.unwrap();
    let phases: Vec<&str> = r.report.phases.iter().map(|p| p.1.as_str()).collect();
    eprintln!("phases {phases:?}, failsafe {:?}", r.report.failsafe);
    for p in [
        "takeoff", "ramp", "track", "lower", "sidestep", "land", "done",
    ] {
        assert!(phases.contains(&p), "phase {p} missing from {phases:?}");
    }
    assert!(r.report.failsafe.is_none(), "{:?}", r.report.failsafe);
    // The load left the ground on the cable (l = 1 m, flying at 1.5 m) and came back down.
    assert!(
        r.max_load_height_m > 0.3,
        "load lifted to {} m",
        r.max_load_height_m
    );
    assert!(r.load_lowered, "load not back on the ground");
    assert!(r.disarmed, "vehicle not disarmed at the end");
    // Tracking over MAVLink on the short figure-eight: the paper's bound for the load.
    let m = &r.metrics;
    assert!(m.mean_abs_x_err_load_mm <= 15.0, "{m:?}");
    assert!(m.mean_abs_x_err_vehicle_mm <= 34.6, "{m:?}");
    assert_eq!(m.constraint_violations, 0);
    assert!((m.duration_s - 8.0).abs() < 0.1, "{m:?}");
    // The run folder.
    for f in [
        "flight.tlog",
        "trajectory.csv",
        "ground_track.png",
        "x_of_t.svg",
    ] {
        assert!(dir.path().join(f).exists(), "{f} missing");
    }
    let (records, counts) = TlogReader::open(&dir.path().join("flight.tlog"))
        .unwrap()
        .read_all();
    assert!(counts.is_clean(), "{counts:?}");
    assert!(records.len() > 1000);
}
