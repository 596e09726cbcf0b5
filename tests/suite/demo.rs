//! `slung demo` end to end: the SITL and `fly` in one process over loopback UDP on
//! ephemeral ports, flying the PX4-style sequence from the ground: take off with the load
//! resting beside the feet, a short figure-eight, lower the load, side-step, land. About
//! 30 s of plant time: once in real time, and in lockstep (a few seconds each), where the
//! same flight must come out twice.

use slung::cli::{build_controller, build_controller_untimed};
use slung::config::Config;
use slung::demo::{self, DemoOptions, DemoResult};
use slung::link::tlog::TlogReader;
use slung::link::MavMessage;
use slung::mpc::{ControllerKind, FigureEight};
use std::path::{Path, PathBuf};

/// The demo with the 8 s figure-eight, written to `dir`.
async fn demo_8s(dir: PathBuf, lockstep: bool) -> DemoResult {
    let cfg = Config::default();
    let opts = DemoOptions {
        // Lockstep: untimed solves, as `slung demo --lockstep` builds them (a wall-clock
        // limit on a busy machine made one of two runs fall back once, record 14159).
        controller: if lockstep {
            build_controller_untimed(&cfg, ControllerKind::Mpc, "riccati").unwrap()
        } else {
            build_controller(&cfg, ControllerKind::Mpc, "riccati").unwrap()
        },
        lqr: build_controller(&cfg, ControllerKind::Lqr, "riccati").unwrap(),
        trajectory: Box::new(FigureEight::default()),
        duration_s: 8.0,
        out_dir: dir,
        status_line: false,
        lockstep,
        realtime: false,
    };
    demo::run(&cfg, opts, std::future::pending()).await.unwrap()
}

/// A tlog as (µs since its first record, sender, sequence, message), with the fields that
/// hold wall-clock figures zeroed: the solve time in fly's tick record (DEBUG_FLOAT_ARRAY
/// data[50..52]) and its `solve_ms` NAMED_VALUE_FLOAT. Sequence numbers are kept: a lockstep
/// marker or reply resent after 20 ms of wall time without an answer is a copy (same number)
/// and is not recorded, so they do not depend on the wall clock (see [`check_sequences`]).
fn tlog_without_wall_clock(path: &Path) -> Vec<(u64, u8, u8, u8, String)> {
    let (records, counts) = TlogReader::open(path).unwrap().read_all();
    assert!(counts.is_clean(), "{counts:?}");
    let t0 = records.first().map(|r| r.timestamp_us).unwrap_or(0);
    records
        .into_iter()
        .map(|r| {
            let mut msg = r.msg;
            match &mut msg {
                MavMessage::DEBUG_FLOAT_ARRAY(d) => {
                    d.data[50] = 0.0;
                    d.data[51] = 0.0;
                }
                MavMessage::NAMED_VALUE_FLOAT(v) if v.name.to_str() == Ok("solve_ms") => {
                    v.value = 0.0;
                }
                _ => {}
            }
            (
                r.timestamp_us - t0,
                r.header.system_id as u8,
                r.header.component_id,
                r.header.sequence,
                format!("{msg:?}"),
            )
        })
        .collect()
}

/// In real time, then in lockstep twice (see [`check_lockstep_against`]).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn px4_demo_takes_off_tracks_lowers_and_lands_and_lockstep_repeats_it() {
    let dir = tempfile::tempdir().unwrap();
    // The lockstep flights fly while the real-time one does (they need no wall clock), on
    // a thread of their own under SCHED_IDLE, so that they take only what the real-time
    // flight leaves.
    let lockstep = std::thread::spawn(|| crate::common::in_the_background(lockstep_twice()));
    let r = demo_8s(dir.path().to_path_buf(), false).await;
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
    // Command latency in real time: a sample waits at most one control period (12.5 ms)
    // for its tick, plus the solve and the send.
    let lat = r.report.latency.expect("latency");
    assert!(
        lat.arrival_p50_ms > 0.0 && lat.arrival_p50_ms <= 12.5,
        "{lat:?}"
    );
    // The same demo in lockstep (one real-time flight per test run is enough).
    let (a, b, dirs) = lockstep.join().unwrap();
    // The real-time flight is at the mercy of the scheduler: beside the suite's other
    // flights on 2 cores it once tracked 1.5 mm worse than the lockstep one (20.60 against
    // 19.10 mm, ci-main60, on a machine running 26 % slower than the day before). A flight
    // that misses the 0.5 mm is flown once more, now without the lockstep pair beside it,
    // and that one must meet it.
    let near = |rt: &DemoResult| {
        (a.metrics.mean_abs_x_err_vehicle_mm - rt.metrics.mean_abs_x_err_vehicle_mm).abs() <= 0.5
            && (a.metrics.mean_abs_x_err_load_mm - rt.metrics.mean_abs_x_err_load_mm).abs() <= 0.5
    };
    let again;
    let rt = if near(&r) {
        &r
    } else {
        eprintln!(
            "real time {:.2} / {:.2} mm against lockstep {:.2} / {:.2} mm: flying it once more",
            r.metrics.mean_abs_x_err_vehicle_mm,
            r.metrics.mean_abs_x_err_load_mm,
            a.metrics.mean_abs_x_err_vehicle_mm,
            a.metrics.mean_abs_x_err_load_mm
        );
        let dir2 = tempfile::tempdir().unwrap();
        again = demo_8s(dir2.path().to_path_buf(), false).await;
        &again
    };
    check_lockstep_against(rt, &a, &b, &dirs);
}

/// Lockstep (`slung demo --lockstep`): the same flight twice, record for record and byte
/// for byte (apart from the solve times, which are wall-clock figures), and the tracking of
/// the real-time flight within 0.5 mm.
/// Two lockstep demos, one after the other, and their folders.
async fn lockstep_twice() -> (DemoResult, DemoResult, [tempfile::TempDir; 2]) {
    let dirs = [(); 2].map(|_| tempfile::tempdir().unwrap());
    let a = demo_8s(dirs[0].path().to_path_buf(), true).await;
    let b = demo_8s(dirs[1].path().to_path_buf(), true).await;
    (a, b, dirs)
}

/// `rt`: the real-time flight of the same demo; `a`, `b`: the lockstep ones, in `dirs`.
fn check_lockstep_against(
    rt: &DemoResult,
    a: &DemoResult,
    b: &DemoResult,
    dirs: &[tempfile::TempDir; 2],
) {
    for r in [a, b] {
        assert!(r.report.failsafe.is_none(), "{:?}", r.report.failsafe);
        assert!(r.load_lowered && r.disarmed);
        // No time passes between a marker and the setpoint it answers; the newest sample
        // was true at most one mocap period (200 Hz) before.
        let lat = r.report.latency.expect("latency");
        assert_eq!(lat.arrival_max_ms, 0.0, "{lat:?}");
        assert!(lat.stamp_max_ms <= 5.0 + 1e-6, "{lat:?}");
        // One setpoint per 12.5 ms step of the lockstep clock.
        assert!((lat.interval_p50_ms - 12.5).abs() < 1e-6, "{lat:?}");
    }
    let (ta, tb) = (
        tlog_without_wall_clock(&dirs[0].path().join("flight.tlog")),
        tlog_without_wall_clock(&dirs[1].path().join("flight.tlog")),
    );
    assert!(ta.len() > 10_000, "{} records", ta.len());
    assert_eq!(ta.len(), tb.len(), "record counts");
    if let Some(i) = (0..ta.len()).find(|&i| ta[i] != tb[i]) {
        panic!("record {i} differs:\n{:?}\n{:?}", ta[i], tb[i]);
    }
    check_sequences(&ta);
    // The stamps are plant time: the tick records sit on the 80 Hz grid exactly.
    let ticks: Vec<f64> = a.report.ticks.iter().map(|k| k.t).collect();
    assert!(ticks
        .windows(2)
        .all(|w| ((w[1] - w[0]) * 80.0 - 1.0).abs() < 1e-3));
    let (m, mrt) = (&a.metrics, &rt.metrics);
    eprintln!(
        "lockstep {:.2} / {:.2} mm, real time {:.2} / {:.2} mm",
        m.mean_abs_x_err_vehicle_mm,
        m.mean_abs_x_err_load_mm,
        mrt.mean_abs_x_err_vehicle_mm,
        mrt.mean_abs_x_err_load_mm
    );
    assert!((m.mean_abs_x_err_vehicle_mm - mrt.mean_abs_x_err_vehicle_mm).abs() <= 0.5);
    assert!((m.mean_abs_x_err_load_mm - mrt.mean_abs_x_err_load_mm).abs() <= 0.5);
}

/// The SITL's sequence numbers in a lockstep tlog (`records` from
/// [`tlog_without_wall_clock`]): each of its records follows the one before by exactly 1,
/// markers included. A marker resent on the wall clock (20 ms without an answer) is a copy
/// with the same number, so it takes none: replay counts no losses on a lockstep flight
/// however busy the machine was.
fn check_sequences(records: &[(u64, u8, u8, u8, String)]) {
    let sitl: Vec<&(u64, u8, u8, u8, String)> =
        records.iter().filter(|r| (r.1, r.2) == (1, 1)).collect();
    assert!(sitl.len() > 5_000, "{} records from the SITL", sitl.len());
    for w in sitl.windows(2) {
        assert_eq!(
            w[1].3,
            w[0].3.wrapping_add(1),
            "sequence gap between\n{:?}\n{:?}",
            w[0],
            w[1]
        );
    }
}
