//! `slung replay` (issue 7): a SITL flight recorded by `fly --record` replays to the same
//! commands, from the recorded state and from the re-run estimator, on one thread or
//! several; a corrupted copy is read with its damage counted; tlogs written by pymavlink
//! and by MAVProxy are read with pymavlink's own message counts.

use crate::common;
use slung::cli::build_controller_untimed;
use slung::config::Config;
use slung::demo::{self, DemoOptions};
use slung::link::tlog::{TlogCounts, TlogReader, TlogRecord};
use slung::mpc::{ControllerKind, FigureEight};
use slung::replay::{self, Alignment, Parallel, ReplayOptions, ReplayResult};
use std::path::PathBuf;

fn run_replay(cfg: &Config, records: &[TlogRecord], counts: TlogCounts) -> ReplayResult {
    run_replay_with(
        cfg,
        records,
        counts,
        Some(Box::new(FigureEight::default())),
        false,
    )
}

fn run_replay_with(
    cfg: &Config,
    records: &[TlogRecord],
    counts: TlogCounts,
    trajectory: Option<Box<dyn slung::mpc::Reference>>,
    reestimate: bool,
) -> ReplayResult {
    run_replay_jobs(cfg, records, counts, trajectory, reestimate, 1)
}

/// Replay with the riccati MPC, solved on `jobs` threads (1: sequentially).
pub(crate) fn run_replay_jobs(
    cfg: &Config,
    records: &[TlogRecord],
    counts: TlogCounts,
    trajectory: Option<Box<dyn slung::mpc::Reference>>,
    reestimate: bool,
    jobs: usize,
) -> ReplayResult {
    let worker_cfg = cfg.clone();
    replay::replay(
        records,
        counts,
        ReplayOptions {
            config: cfg.clone(),
            controller: build_controller_untimed(cfg, ControllerKind::Mpc, "riccati").unwrap(),
            lqr: build_controller_untimed(cfg, ControllerKind::Lqr, "riccati").unwrap(),
            trajectory,
            alignment: Alignment::BestFit,
            reestimate,
            parallel: (jobs > 1).then(|| Parallel {
                jobs,
                build: Box::new(move || {
                    let b = |k| build_controller_untimed(&worker_cfg, k, "riccati").unwrap();
                    (b(ControllerKind::Mpc), b(ControllerKind::Lqr))
                }),
            }),
        },
    )
}

/// Run `scripts/NAME` with the venv's Python; it must succeed. Its standard output.
fn run_script(py: &std::path::Path, name: &str, args: &[&std::ffi::OsStr]) -> Vec<u8> {
    let out = std::process::Command::new(py)
        .arg(
            PathBuf::from(env!("CARGO_MANIFEST_DIR"))
                .join("scripts")
                .join(name),
        )
        .args(args)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{name}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out.stdout
}

/// The first tick where two replays differ (index, the two ticks), if any.
pub(crate) fn first_difference(
    a: &ReplayResult,
    b: &ReplayResult,
) -> Option<(usize, slung::metrics::Tick, slung::metrics::Tick)> {
    if a.ticks.len() != b.ticks.len() {
        return Some((a.ticks.len().min(b.ticks.len()), a.ticks[0], b.ticks[0]));
    }
    (0..a.ticks.len())
        .find(|&i| a.ticks[i] != b.ticks[i])
        .map(|i| (i, a.ticks[i], b.ticks[i]))
}

/// One SITL flight (the demo sequence with a 2 s figure-eight, about 22 s of plant time,
/// flown in lockstep) serves the reproduction, determinism and corruption checks.
#[test]
fn recorded_sitl_flight_replays_to_the_recorded_commands() {
    crate::common::in_the_background(async {
        let dir = tempfile::tempdir().unwrap();
        let cfg = Config::default();
        let opts = DemoOptions {
            // fly's solver without its wall-clock limit: on a loaded CI machine a timed solve
            // can fall back (the one input of the controller that is not in the data), which
            // replay accounts for but cannot reproduce; untimed, every tick is reproducible.
            controller: build_controller_untimed(&cfg, ControllerKind::Mpc, "riccati").unwrap(),
            lqr: build_controller_untimed(&cfg, ControllerKind::Lqr, "riccati").unwrap(),
            trajectory: Box::new(FigureEight::default()),
            duration_s: 2.0,
            out_dir: dir.path().to_path_buf(),
            status_line: false,
            lockstep: true,
            realtime: false,
        };
        let flown = demo::run(&cfg, opts, std::future::pending()).await.unwrap();
        let tlog = dir.path().join("flight.tlog");
        let bytes = std::fs::read(&tlog).unwrap();
        let (records, counts) = TlogReader::from_bytes(bytes.clone()).read_all();
        assert!(counts.is_clean(), "{counts:?}");

        let r = run_replay(&cfg, &records, counts.clone());
        let c = &r.commands;
        eprintln!("commands {c:?}");
        // Every controller tick fly ran is in the file and was re-run.
        assert_eq!(r.tick_records, flown.report.ticks.len());
        assert_eq!(r.ticks.len(), flown.report.ticks.len());
        // Each has its setpoint (fly streams one per tick once the vehicle is discovered).
        assert_eq!(c.compared, flown.report.ticks.len(), "{c:?}");
        // The controller is deterministic: equal to 1e-5 (the wire's f32 rounding is ~1e-7)
        // on every tick (fly's solver was untimed, so it never fell back).
        assert_eq!(c.fly_fallback_ticks, 0, "{c:?}");
        assert_eq!(c.compared_before_fallback, c.compared, "{c:?}");
        for (axis, d) in ["p", "q", "r", "thrust"]
            .iter()
            .zip(c.max_abs_before_fallback)
        {
            assert!(d <= 1e-5, "{axis}: recomputed differs by {d}: {c:?}");
        }
        if c.fly_fallback_ticks == 0 {
            for d in c.max_abs {
                assert!(d <= 1e-5, "{c:?}");
            }
        }
        // fly's disturbance observer (on by default), re-run from the recorded states and the
        // setpoints as the vehicle got them: the same estimate at the last tick, bit for bit.
        let of = r
            .offset_free
            .expect("the observer's report (fly's default)");
        eprintln!("offset-free {of:?}");
        assert_eq!(Some(of.last), flown.report.disturbance);
        assert!(of.updates > 100, "{of:?}");
        assert_eq!(of.target_failures, 0, "{of:?}");
        // The phases fly went through, from its tick records.
        let phases: Vec<&str> = r.phases.iter().map(|e| e.what.as_str()).collect();
        for p in ["takeoff", "track", "land"] {
            assert!(phases.contains(&p), "{p} missing from {phases:?}");
        }
        assert_eq!(
            r.metrics.constraint_violations,
            flown.metrics.constraint_violations
        );
        // Tracking from the recorded states equals what fly measured on the same ticks.
        assert!(
            (r.metrics.mean_abs_x_err_load_mm - flown.metrics.mean_abs_x_err_load_mm).abs() < 1e-6,
            "replay {:?} fly {:?}",
            r.metrics,
            flown.metrics
        );
        assert!(r.reference.starts_with("tlog"), "{}", r.reference);
        // The re-run estimator's counters (the replay report's "vehicle samples" / "load
        // samples") are fly's own: the same samples in the same order, so the same verdicts, up
        // to the samples fly's estimator took after its last tick.
        let (re, fl) = (&r.estimator.stats, &flown.report.estimator);
        eprintln!("replay {re:?}\nfly    {fl:?}");
        for (body, a, b) in [
            ("vehicle", re.vehicle, fl.vehicle),
            ("load", re.load, fl.load),
        ] {
            assert!(
                a.accepted > 1000 && a.accepted <= b.accepted && b.accepted - a.accepted <= 10,
                "{body}: replay {a:?} fly {b:?}"
            );
            assert_eq!(a.initialisations, b.initialisations, "{body}");
            assert_eq!(a.rejections(false), b.rejections(false), "{body}");
        }
        // Link statistics: the SITL's mocap at its configured rate, nothing lost on loopback.
        let mocap = &r.link.per_message["ATT_POS_MOCAP"];
        assert!(mocap.rate_hz > 100.0, "{mocap:?}");
        assert_eq!(r.link.lost, 0, "{:?}", r.link);

        // Without --trajectory the reference is the one fly recorded (its spec in the tlog):
        // the same report.
        let own = run_replay_with(&cfg, &records, counts.clone(), None, false);
        assert!(
            own.reference
                .contains("the tlog's recorded trajectory figure8"),
            "{}",
            own.reference
        );
        assert_eq!(own.commands, r.commands);
        // --trajectory hover overrides it, and says what the tlog had.
        let hover = run_replay_with(
            &cfg,
            &records,
            counts.clone(),
            Some(Box::new(slung::mpc::Hover::default())),
            false,
        );
        assert!(
            hover
                .reference
                .contains("--trajectory hover (the tlog records `figure8"),
            "{}",
            hover.reference
        );

        // Re-estimation: fly records each arrival on its own clock and, with every tick, how
        // many samples its estimator had been offered, so the re-run estimator is fed exactly
        // what fly's was and reproduces the state fly's controller used.
        let re = run_replay_with(&cfg, &records, counts.clone(), None, true);
        eprintln!(
            "re-estimated: {:?} commands {:?}",
            re.estimator, re.commands
        );
        assert_eq!(re.estimator.ticks, flown.report.ticks.len());
        // Bit for bit: the same samples at the same times, in the same order, with the same
        // commands (idle ticks included) give the same state. On a loaded machine fly's solve
        // can hit its wall-clock limit and fall back: replay then notes fly's command as the
        // wire has it (f32), and the state agrees to the f32 rounding of that command only.
        if c.fly_fallback_ticks == 0 {
            assert_eq!(re.estimator.max_state_abs, 0.0, "{:?}", re.estimator);
        } else {
            assert!(
                re.estimator.max_vehicle_position_m < 1e-4,
                "{:?}",
                re.estimator
            );
        }
        for d in re.commands.max_abs_before_fallback {
            assert!(d <= 1e-5, "{:?}", re.commands);
        }
        // Another controller on the same data (the LQR, open loop, on the re-run estimator's
        // state): its commands differ from the ones flown, but the estimator still predicts
        // with what the vehicle was sent (the recorded commands), so its state stays fly's, to
        // the f32 rounding of those commands on the wire.
        let other = replay::replay(
            &records,
            counts.clone(),
            ReplayOptions {
                config: cfg.clone(),
                controller: build_controller_untimed(&cfg, ControllerKind::Lqr, "riccati").unwrap(),
                lqr: build_controller_untimed(&cfg, ControllerKind::Lqr, "riccati").unwrap(),
                trajectory: None,
                alignment: Alignment::BestFit,
                reestimate: true,
                parallel: None,
            },
        );
        eprintln!(
            "LQR on the same data: {:?} commands {:?}",
            other.estimator, other.commands
        );
        assert!(other.commands.max_abs[1] > 1e-2, "{:?}", other.commands);
        // Measured: 2.3e-9 (fed the LQR's own commands instead, as before this was fixed:
        // 1.8e-2, the body rates predicted through commands that were never flown).
        assert!(
            other.estimator.max_state_abs < 1e-6,
            "{:?}",
            other.estimator
        );

        // Deterministic: the same file and config give byte-identical JSON.
        let a = r.to_json().to_string();
        let b = run_replay(&cfg, &records, counts.clone())
            .to_json()
            .to_string();
        assert_eq!(a, b);
        // Solved on several threads: the same report, byte for byte. Also when solves fail
        // (an iteration limit of 6, the typical count: about 40 % of the ticks fall back on the
        // last good plan or the LQR, the one state a controller carries from tick to tick).
        let figure8 =
            || -> Option<Box<dyn slung::mpc::Reference>> { Some(Box::new(FigureEight::default())) };
        for jobs in [2, 3, 7] {
            let p = run_replay_jobs(&cfg, &records, counts.clone(), figure8(), false, jobs);
            assert_eq!(p.to_json().to_string(), a, "jobs {jobs}");
            assert_eq!(first_difference(&p, &r), None, "jobs {jobs}");
        }
        let mut starved = cfg.clone();
        starved.controller.max_iterations = 6;
        let seq = run_replay_jobs(&starved, &records, counts.clone(), figure8(), false, 1);
        let fell_back = seq.ticks.iter().filter(|k| k.fallback).count();
        let solved = seq.ticks.iter().filter(|k| k.status == "solved").count();
        eprintln!(
            "6 iterations: {fell_back} fallbacks, {solved} solved of {}",
            seq.ticks.len()
        );
        assert!(
            fell_back > seq.ticks.len() / 10 && solved > seq.ticks.len() / 10,
            "{fell_back} {solved}"
        );
        for jobs in 2..=9 {
            let p = run_replay_jobs(&starved, &records, counts.clone(), figure8(), false, jobs);
            assert_eq!(
                first_difference(&p, &seq),
                None,
                "jobs {jobs}, 6 iterations"
            );
            assert_eq!(p.to_json().to_string(), seq.to_json().to_string());
        }

        // A corrupted copy: bytes flipped in the middle, garbage inserted, the tail cut.
        let mut bad = bytes.clone();
        for k in 1..20 {
            let at = k * bad.len() / 23;
            bad[at] ^= 0x5A;
        }
        let at = bad.len() / 3;
        bad.splice(at..at, (0..777u32).map(|i| (i * 31 % 251) as u8));
        bad.truncate(bad.len() - 7);
        let (bad_records, bad_counts) = TlogReader::from_bytes(bad).read_all();
        eprintln!("corrupted: {bad_counts:?}");
        assert!(bad_counts.truncated_tail || bad_counts.garbage_bytes > 0);
        assert!(
            bad_counts.bad_crc + bad_counts.resyncs > 0,
            "{bad_counts:?}"
        );
        assert!(bad_counts.garbage_bytes >= 777, "{bad_counts:?}");
        assert!(bad_records.len() < records.len());
        assert!(bad_records.len() > records.len() * 9 / 10);
        let rb = run_replay(&cfg, &bad_records, bad_counts.clone());
        let j = rb.to_json();
        assert_eq!(j["tlog"]["garbage_bytes"], bad_counts.garbage_bytes);
        assert!(rb.ticks.len() > r.ticks.len() * 9 / 10);
    })
}

#[test]
fn pymavlink_tlog_is_read_with_pymavlinks_counts() {
    let Some(py) = common::python_with("import pymavlink", "pymavlink") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("py.tlog");
    let out = run_script(&py, "replay_pymavlink_tlog.py", &[path.as_os_str()]);
    let theirs: std::collections::BTreeMap<String, u64> =
        serde_json::from_slice(out.trim_ascii()).unwrap();
    let (records, counts) = TlogReader::open(&path).unwrap().read_all();
    assert!(counts.is_clean(), "{counts:?}");
    assert_eq!(counts.per_message, theirs);
    assert_eq!(counts.records, theirs.values().sum::<u64>());
    // Replay works on it: no tick records, so the reference is aligned by best fit, and
    // the commands come from the estimator's state.
    let cfg = Config::default();
    let r = run_replay(&cfg, &records, counts);
    assert!(r.reference.contains("best fit"), "{}", r.reference);
    assert_eq!(r.tick_records, 0);
    assert!(r.ticks.len() >= 45, "{}", r.ticks.len());
    assert_eq!(r.link.per_message["ATT_POS_MOCAP"].count, 800);
    assert!((r.link.per_message["ATT_POS_MOCAP"].rate_hz - 200.0).abs() < 1.0);
    assert_eq!(r.link.lost, 0);
}

#[test]
fn tick_record_round_trips_bit_exact_through_the_wire() {
    use slung::fly::record::TickRecord;
    use slung::fly::sequencer::{ControlSource, Segment};
    use slung::fly::Phase;
    use slung::link::frame;
    let mut xc = slung::model::State::zeros();
    for k in 0..13 {
        // Values whose low mantissa bits an f32 pair (hi + lo) would not keep.
        xc[k] = (k as f64 + 0.1).sin() * 1.234_567_890_123_456e-3 + 1.0 / 3.0;
    }
    xc[4] = -0.0;
    let rec = TickRecord {
        time_us: 12_345_678,
        xc,
        dt: 0.0125 + f64::EPSILON * 0.0125,
        source: ControlSource::Lqr,
        integrate: true,
        slack: false,
        phase: Phase::Sidestep,
        failsafe: false,
        segment: Segment::Line {
            from: nalgebra::Vector3::new(0.1, -0.2, -1.5),
            to: nalgebra::Vector3::new(0.1, 1.0 / 7.0, -1.5),
            t0: 21.512_345_678_9,
            speed: 0.3,
            yaw: std::f64::consts::FRAC_PI_3,
        },
        solve_ms: 0.278,
        fallback: true,
        intakes: 1_234_567_890_123,
    };
    let h = slung::link::MavHeader {
        system_id: 255,
        component_id: 190,
        sequence: 0,
    };
    let bytes = frame::encode_v2(&h, &rec.to_message());
    // MAVLink 2, message id 350 (DEBUG_FLOAT_ARRAY), from 255/190.
    assert_eq!(&bytes[..1], &[0xFD]);
    assert_eq!(&bytes[5..10], &[255, 190, 0x5E, 0x01, 0x00]);
    let f = frame::parse_frame(&bytes).unwrap();
    let slung::link::MavMessage::DEBUG_FLOAT_ARRAY(d) = f.decode().unwrap() else {
        panic!("not a DEBUG_FLOAT_ARRAY")
    };
    let back = TickRecord::from_message(&d).unwrap();
    assert_eq!(back.time_us, rec.time_us);
    for k in 0..13 {
        assert_eq!(back.xc[k].to_bits(), rec.xc[k].to_bits(), "x[{k}]");
    }
    assert_eq!(back.dt.to_bits(), rec.dt.to_bits());
    assert_eq!(back, rec);
    assert_eq!(back.intakes, 1_234_567_890_123);
    // The Ctrl-C stop's braking segment, in phase Stop, round trips too.
    let stop = TickRecord {
        phase: Phase::Stop,
        segment: Segment::Brake {
            from: nalgebra::Vector3::new(0.3, -1.0 / 3.0, -1.5),
            v0: nalgebra::Vector3::new(0.8, 0.8 / 7.0, 0.0),
            t0: 17.123_456_789,
            decel: 1.0,
            yaw: 0.1,
        },
        ..rec
    };
    let stop_bytes = frame::encode_v2(&h, &stop.to_message());
    let f = frame::parse_frame(&stop_bytes).unwrap();
    let slung::link::MavMessage::DEBUG_FLOAT_ARRAY(e) = f.decode().unwrap() else {
        panic!("not a DEBUG_FLOAT_ARRAY")
    };
    assert_eq!(TickRecord::from_message(&e).unwrap(), stop);
    // Another tool's DEBUG_FLOAT_ARRAY is not a tick record.
    let mut other = d.clone();
    other.array_id = 1;
    assert!(TickRecord::from_message(&other).is_none());
}

/// `[fly] solve_ahead`'s record: bit-exact through the wire, told apart from a tick record
/// and from another tool's array, and a damaged (non-finite) one refused.
#[test]
fn ahead_record_round_trips_bit_exact_and_is_not_a_tick_record() {
    use slung::fly::record::{AheadRecord, TickRecord, AHEAD_ARRAY_ID};
    use slung::link::frame;
    let mut xc = slung::model::State::zeros();
    for k in 0..13 {
        xc[k] = (k as f64 + 0.3).cos() * 9.876_543_210_987e-4 - 1.0 / 7.0;
    }
    let rec = AheadRecord {
        time_us: 9_876_543,
        t_plan: 9.876_543_210_987_6,
        xc,
        solve_ms: 0.731,
        used: true,
    };
    let h = slung::link::MavHeader {
        system_id: 255,
        component_id: 190,
        sequence: 0,
    };
    let bytes = frame::encode_v2(&h, &rec.to_message());
    // MAVLink 2, DEBUG_FLOAT_ARRAY (350) from 255/190, array_id 0x5119, name "slung_ahd".
    assert_eq!(&bytes[5..10], &[255, 190, 0x5E, 0x01, 0x00]);
    let f = frame::parse_frame(&bytes).unwrap();
    let slung::link::MavMessage::DEBUG_FLOAT_ARRAY(d) = f.decode().unwrap() else {
        panic!("not a DEBUG_FLOAT_ARRAY")
    };
    assert_eq!(d.array_id, AHEAD_ARRAY_ID);
    assert_eq!(d.name.to_str().unwrap(), "slung_ahd");
    let back = AheadRecord::from_message(&d).unwrap();
    for k in 0..13 {
        assert_eq!(back.xc[k].to_bits(), rec.xc[k].to_bits(), "x[{k}]");
    }
    assert_eq!(back.t_plan.to_bits(), rec.t_plan.to_bits());
    assert_eq!(back, rec);
    assert!(TickRecord::from_message(&d).is_none());
    let unused = AheadRecord { used: false, ..rec };
    let slung::link::MavMessage::DEBUG_FLOAT_ARRAY(u) = unused.to_message() else {
        unreachable!()
    };
    assert_eq!(AheadRecord::from_message(&u), Some(unused));
    // x[0]'s high word made that of an f64 NaN.
    let mut nan = d.clone();
    nan.data[0] = f32::from_bits(0x7FF8_0000);
    assert!(AheadRecord::from_message(&nan).is_none());
    let mut other = d.clone();
    other.array_id = 1;
    assert!(AheadRecord::from_message(&other).is_none());
}

#[test]
fn csv_export_writes_one_file_per_message_with_field_names() {
    use mavlink::dialects::ardupilotmega as apm;
    use slung::link::frame;
    use slung::link::tlog::TlogWriter;
    let mut w = TlogWriter::new(Vec::new());
    let h = slung::link::MavHeader {
        system_id: 1,
        component_id: 1,
        sequence: 0,
    };
    let t0 = 1_700_000_000_000_000u64;
    for k in 0..3u32 {
        let hb = slung::link::MavMessage::HEARTBEAT(apm::HEARTBEAT_DATA {
            custom_mode: 6 << 16,
            ..Default::default()
        });
        w.write(t0 + k as u64 * 1_000_000, &frame::encode_v2(&h, &hb))
            .unwrap();
        let nv = slung::link::messages::named_value_float(k, "swing_deg", 1.5).unwrap();
        w.write(t0 + k as u64 * 1_000_000 + 10, &frame::encode_v2(&h, &nv))
            .unwrap();
    }
    let (records, _) = TlogReader::from_bytes(w.into_inner().unwrap()).read_all();
    let dir = tempfile::tempdir().unwrap();
    let files = replay::csv::export(&records, dir.path()).unwrap();
    assert_eq!(files.len(), 2);
    let hb = std::fs::read_to_string(dir.path().join("HEARTBEAT.csv")).unwrap();
    let lines: Vec<&str> = hb.lines().collect();
    assert_eq!(lines.len(), 4);
    assert!(
        lines[0].starts_with("timestamp_us,sysid,compid,seq,custom_mode,"),
        "{}",
        lines[0]
    );
    assert!(
        lines[1].starts_with("1700000000000000,1,1,0,393216,"),
        "{}",
        lines[1]
    );
    let nv = std::fs::read_to_string(dir.path().join("NAMED_VALUE_FLOAT.csv")).unwrap();
    assert_eq!(
        nv.lines().nth(2).unwrap(),
        "1700000001000010,1,1,0,1,1.5,swing_deg"
    );
}

/// fly's recorded texts (trajectory spec, failsafe reason) are STATUSTEXT chunks of 50 bytes
/// with an id; they reassemble byte for byte, and each trajectory's spec rebuilds it.
#[test]
fn recorded_texts_and_trajectory_specs_round_trip() {
    use slung::fly::record::{text_messages, TextAssembler};
    use slung::link::MavMessage;
    use slung::mpc::reference::{from_spec, CsvTrajectory, Reference};
    let sev = mavlink::dialects::ardupilotmega::MavSeverity::MAV_SEVERITY_INFO;
    for text in [
        String::new(),
        "x".repeat(49),
        "y".repeat(50),
        "z".repeat(101),
        "ünïcødé split across chunks ".repeat(5),
    ] {
        let msgs = text_messages(7, sev, &text);
        assert_eq!(msgs.len(), text.len() / 50 + 1, "{text}");
        let mut asm = TextAssembler::default();
        let mut got = None;
        for m in &msgs {
            let MavMessage::STATUSTEXT(d) = m else {
                panic!()
            };
            assert!(got.is_none(), "completed early");
            got = asm.push(d);
        }
        assert_eq!(got, Some((7, text.clone())));
    }
    let csv = CsvTrajectory::parse("t,x,y,z,yaw\n0,0,0,-1,0\n2,2,0,-2,1\n", "a.csv").unwrap();
    let refs: Vec<Box<dyn Reference>> = vec![
        Box::new(FigureEight {
            amplitude: 1.25,
            omega: 0.3,
            ..FigureEight::default()
        }),
        Box::new(slung::mpc::Hover {
            position: [1.0, -2.0, -3.0],
            yaw: 0.5,
        }),
        Box::new(csv),
    ];
    for r in refs {
        let back = from_spec(&r.spec()).unwrap();
        for t in [0.0, 0.7, 3.3, 12.0] {
            assert_eq!(back.position(t), r.position(t), "{} at {t}", r.name());
            assert_eq!(back.yaw(t), r.yaw(t));
        }
    }
    // Untrusted specs: a clear error, never a panic.
    for bad in [
        "figure8 {\"ramp_s\": -1}",
        "figure8 {",
        "hover {\"position\": [1, 2]}",
        "csv {\"name\": \"a\", \"t\": [1, 0], \"p\": [[0,0,0,0],[0,0,0,0]]}",
        "mystery",
    ] {
        let e = from_spec(bad).err().unwrap();
        assert!(e.contains("trajectory"), "{bad}: {e}");
    }
}

/// A tlog written by MAVProxy itself (from PyPI, in the venv), as the GCS of the built-in
/// SITL for about 3 s: read with the per-message counts pymavlink reads from the same file,
/// and replayed (no tick records: the commands come from the re-run estimator's state).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn mavproxy_tlog_is_read_with_pymavlinks_counts() {
    let Some(py) = common::python_with("import MAVProxy, pymavlink", "MAVProxy") else {
        return;
    };
    let server = slung::sitl::server::Server::bind(
        slung::sitl::SitlConfig {
            start_airborne: true,
            ..Default::default()
        },
        slung::sitl::server::ServerOptions {
            link: "udpin:127.0.0.1:0".into(),
            ..Default::default()
        },
    )
    .await
    .unwrap();
    let port = server.local_addr().unwrap().port();
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let sitl = tokio::spawn(server.run(async {
        let _ = stop_rx.await;
    }));
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("mavproxy.tlog");
    // MAVProxy sends its GCS heartbeat first; the SITL then streams to it.
    let mut mavproxy = std::process::Command::new(&py)
        .args(["-m", "MAVProxy.mavproxy", "--daemon", "--non-interactive"])
        .arg("--default-modules=link")
        .arg(format!("--master=udpout:127.0.0.1:{port}"))
        .arg(format!("--logfile={}", path.display()))
        .current_dir(dir.path())
        .env("MAVLINK20", "1")
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    tokio::time::sleep(std::time::Duration::from_secs(3)).await;
    // SIGTERM lets MAVProxy close its log; a packet cut by the kill would be a truncated tail.
    let _ = std::process::Command::new("kill")
        .arg(mavproxy.id().to_string())
        .status();
    let _ = tokio::task::spawn_blocking(move || mavproxy.wait()).await;
    let _ = stop_tx.send(());
    let _ = sitl.await;

    let out = run_script(
        &py,
        "tlog_pymavlink.py",
        &["read".as_ref(), path.as_os_str()],
    );
    let theirs: serde_json::Value = serde_json::from_slice(out.trim_ascii()).unwrap();
    let theirs: std::collections::BTreeMap<String, u64> =
        serde_json::from_value(theirs["counts"].clone()).unwrap();
    let (records, counts) = TlogReader::open(&path).unwrap().read_all();
    eprintln!("MAVProxy tlog: {counts:?}");
    assert_eq!(counts.bad_crc + counts.garbage_bytes, 0, "{counts:?}");
    assert_eq!(counts.per_message, theirs, "{counts:?}");
    // About 3 s of the SITL's streams (mocap at 200 Hz) went through MAVProxy.
    assert!(
        theirs.get("ATT_POS_MOCAP").copied().unwrap_or(0) > 300,
        "{theirs:?}"
    );
    let cfg = Config::default();
    let r = run_replay(&cfg, &records, counts);
    assert_eq!(r.tick_records, 0);
    // Two bodies (vehicle and load) at the SITL's 200 Hz each, dated by MAVProxy's clock.
    let mocap = &r.link.per_message["ATT_POS_MOCAP"];
    assert!((mocap.rate_hz - 400.0).abs() < 20.0, "{mocap:?}");
    assert!(!r.ticks.is_empty());
}
