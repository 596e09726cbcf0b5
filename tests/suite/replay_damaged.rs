//! `slung replay` on damaged copies of a real recorded flight (issue 13): stamps hit (zero,
//! 2⁶³ − 1, far future, far past, a record duplicated far backwards), bytes flipped,
//! garbage inserted, the tail cut, with a fixed seed. Each copy replays with its damage
//! counted and its metrics close to the undamaged flight's; the undamaged flight's report
//! is the one the code gave before stamps were screened, byte for byte.
//!
//! The flight: `tests/data/flight.tlog`, `slung demo --duration 8` (take-off with the
//! resting load, an 8 s figure-eight, landing; 21 918 records, 31 s), as `slung fly`
//! recorded it; and the same records as another ground station would have logged them
//! (without fly's tick records), which replay aligns by best fit: the path that spun
//! forever on a far-future stamp. The golden reports `tests/data/*.replay.json` were
//! written by `slung replay --json` of commit 3263ca5, before this change, and equalled
//! it byte for byte; since the estimator predicts a slack cable's vehicle with the load
//! below it (issue 17), five figures moved in their last digits (the re-run estimator
//! against fly's recorded one: 5.4e-3 in the state, 2.3e-5 m in position, during the
//! take-off and landing; the other-GCS file's errors by < 2e-3 mm), and the goldens were
//! written again.

#[path = "../common/damage.rs"]
mod damage;

use slung::cli::build_controller_untimed;
use slung::config::Config;
use slung::link::tlog::TlogReader;
use slung::mpc::ControllerKind;
use slung::replay::{self, Alignment, ReplayOptions, ReplayResult};
use std::path::PathBuf;

fn data(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(name)
}

/// The configuration the flight was flown with: the defaults of 3263ca5, whose ψ weight
/// was still the paper's 1e-6 (now 1e-2, see `ControllerConfig::q_x`), and whose fly ran
/// the z integrator (now off by default) rather than the disturbance observer.
fn flown_config() -> Config {
    let mut cfg = Config::default();
    cfg.controller.q_x[8] = 1e-6;
    cfg.fly.z_integrator.enabled = true;
    cfg.fly.offset_free.enabled = false;
    cfg
}

/// `slung replay FILE --config FLOWN` as the CLI runs it (riccati MPC, the recorded or the
/// config's trajectory, best fit), on one thread.
fn replay_bytes(bytes: Vec<u8>) -> ReplayResult {
    let cfg = flown_config();
    let (records, counts) = TlogReader::from_bytes(bytes).read_all();
    replay::replay(
        &records,
        counts,
        ReplayOptions {
            config: cfg.clone(),
            controller: build_controller_untimed(&cfg, ControllerKind::Mpc, "riccati").unwrap(),
            lqr: build_controller_untimed(&cfg, ControllerKind::Lqr, "riccati").unwrap(),
            trajectory: None,
            alignment: Alignment::BestFit,
            reestimate: false,
            parallel: None,
        },
    )
}

/// The report without the keys added since the golden files were written (the
/// refused-stamp counts, which are zero on a clean file, and the command latency, which
/// this older flight did not record, the estimator check's RMS figures and counters),
/// serialised as the CLI prints it.
fn without_new_keys(r: &ReplayResult) -> String {
    let mut j = r.to_json();
    assert_eq!(
        j.as_object_mut().unwrap().remove("latency").unwrap(),
        serde_json::Value::Null
    );
    // This flight was not solved ahead ([fly] solve_ahead): no ahead records.
    assert_eq!(
        j.as_object_mut().unwrap().remove("ahead_ticks").unwrap(),
        serde_json::json!({"recorded": 0, "corrected": 0})
    );
    // The disturbance observer's re-run: off, as fly flew.
    assert_eq!(
        j.as_object_mut().unwrap().remove("offset_free").unwrap(),
        serde_json::Value::Null
    );
    let tlog = j["tlog"].as_object_mut().unwrap();
    assert_eq!(
        tlog.remove("rejected_stamps").unwrap(),
        serde_json::json!({"zero": 0, "out_of_range": 0, "off_trend": 0})
    );
    assert_eq!(tlog.remove("rejected_tick_records").unwrap(), 0);
    // The estimator check's load source and RMS figures (issue 15): the re-run is the
    // estimator fly flew on, so its RMS errors are those of a replay of itself.
    let est = j["estimator"].as_object_mut().unwrap();
    assert_eq!(est.remove("load_source").unwrap(), "mocap");
    for k in ["rms_load_position_m", "rms_vehicle_position_m"] {
        let v = est.remove(k).unwrap().as_f64().unwrap();
        assert!(v < 1e-4, "{k} = {v}");
    }
    assert!(est.remove("taut_ticks").unwrap().as_u64().is_some());
    // The re-run estimator's counters (newer than the golden file): every vehicle sample
    // of this clean flight accepted.
    let stats = est.remove("stats").unwrap();
    let v = &stats["vehicle"];
    assert!(v["accepted"].as_u64().unwrap() > 6000, "{stats}");
    for k in [
        "rejected_gate",
        "rejected_cable",
        "rejected_nonfinite",
        "rejected_time",
    ] {
        assert_eq!(v[k].as_u64(), Some(0), "{k}: {stats}");
    }
    // Every sender of these flights is a direct peer (the autopilot, the mocap, fly).
    for s in j["link"]["senders"].as_array_mut().unwrap() {
        assert_eq!(
            s.as_object_mut().unwrap().remove("routed").unwrap(),
            serde_json::Value::Bool(false)
        );
    }
    j.to_string()
}

fn flight() -> Vec<u8> {
    std::fs::read(data("flight.tlog")).unwrap()
}

#[test]
fn the_undamaged_flight_reports_as_before_byte_for_byte() {
    crate::common::yield_to_real_time();
    let fly = flight();
    let golden = std::fs::read_to_string(data("flight.replay.json")).unwrap();
    assert_eq!(
        without_new_keys(&replay_bytes(fly.clone())),
        golden.trim_end()
    );
    let other = damage::as_other_gcs(&fly);
    let golden = std::fs::read_to_string(data("flight-other-gcs.replay.json")).unwrap();
    let r = replay_bytes(other);
    assert_eq!(r.tick_records, 0);
    assert!(r.reference.contains("best fit"), "{}", r.reference);
    assert_eq!(without_new_keys(&r), golden.trim_end());
}

/// One damaged copy: replayed, its damage counted, its metrics printed and checked
/// against the clean replay of the same file.
fn check(name: &str, clean: &ReplayResult, bytes: Vec<u8>) -> ReplayResult {
    let r = replay_bytes(bytes);
    let (m, z, k) = (&r.metrics, &r.rejected_stamps, &r.counts);
    eprintln!(
        "{name}: {} ticks over {:.1} s; load {:.2} mm (clean {:.2}), vehicle {:.2} mm (clean {:.2}); \
         refused stamps zero {} out of range {} off trend {}, tick records {}; \
         bad CRC {}, garbage {} bytes in {} resyncs, truncated tail {}",
        r.ticks.len(),
        r.link.span_s,
        m.mean_abs_x_err_load_mm,
        clean.metrics.mean_abs_x_err_load_mm,
        m.mean_abs_x_err_vehicle_mm,
        clean.metrics.mean_abs_x_err_vehicle_mm,
        z.zero,
        z.out_of_range,
        z.off_trend,
        r.rejected_tick_records,
        k.bad_crc,
        k.garbage_bytes,
        k.resyncs,
        k.truncated_tail
    );
    // The work is bounded by the records: no more ticks than the clean flight, over no
    // longer a span (a far-future stamp once made it years).
    assert!(r.ticks.len() <= clean.ticks.len(), "{name}");
    assert!(r.ticks.len() >= clean.ticks.len() * 9 / 10, "{name}");
    assert!(r.link.span_s <= clean.link.span_s + 1e-6, "{name}");
    // The metrics stay those of the flight.
    for (a, b) in [
        (
            m.mean_abs_x_err_load_mm,
            clean.metrics.mean_abs_x_err_load_mm,
        ),
        (
            m.mean_abs_x_err_vehicle_mm,
            clean.metrics.mean_abs_x_err_vehicle_mm,
        ),
    ] {
        assert!(
            a.is_finite() && (a - b).abs() <= 0.1 * b + 0.5,
            "{name}: {a} vs {b}"
        );
    }
    // The JSON counts what was refused (bytes flipped in a record's 8-byte stamp, which no
    // CRC covers, are refused too where they move it off the trend).
    let j = r.to_json();
    assert_eq!(j["tlog"]["rejected_stamps"]["off_trend"], z.off_trend);
    r
}

#[test]
fn damaged_stamps_are_refused_and_counted_by_reason() {
    crate::common::yield_to_real_time();
    let fly = flight();
    for (label, src) in [
        ("fly", fly.clone()),
        ("other GCS", damage::as_other_gcs(&fly)),
    ] {
        let clean = replay_bytes(src.clone());
        for seed in [1u64, 2, 3] {
            let (bytes, d) = damage::stamps(&src, seed, 4);
            let r = check(&format!("{label} stamps seed {seed}"), &clean, bytes);
            // Stamps only: the frames are intact, so every damaged stamp reaches the
            // screen, and each is refused for its own reason.
            let z = r.rejected_stamps;
            assert_eq!(
                (z.zero, z.out_of_range, z.off_trend),
                (d.zero, d.out_of_range, d.off_trend),
                "{label} seed {seed}"
            );
        }
    }
}

#[test]
fn garbage_flips_and_a_cut_tail_with_damaged_stamps_replay() {
    crate::common::yield_to_real_time();
    let fly = flight();
    for (label, src) in [
        ("fly", fly.clone()),
        ("other GCS", damage::as_other_gcs(&fly)),
    ] {
        let clean = replay_bytes(src.clone());
        for seed in [11u64, 12] {
            let (bytes, _) = damage::bytes(&src, seed, 300, 12);
            let r = check(&format!("{label} bytes seed {seed}"), &clean, bytes);
            assert!(
                r.counts.garbage_bytes > 0 && r.counts.resyncs > 0,
                "{label}"
            );
            let (bytes, d) = damage::everything(&src, seed);
            let r = check(&format!("{label} everything seed {seed}"), &clean, bytes);
            assert!(d.zero + d.out_of_range + d.off_trend == 16);
            // Most damaged stamps survive the flipped bytes around them, and are refused.
            assert!(
                r.rejected_stamps.total() >= 10,
                "{label}: {:?}",
                r.rejected_stamps
            );
            assert!(r.counts.truncated_tail || r.counts.garbage_bytes > 0);
        }
    }
}

/// What hung before: a far-future stamp on one setpoint of a file without tick records
/// made the best fit walk a 0.05 s grid over 40 years (commit 3263ca5 was still spinning
/// when killed after 30 s). Now refused, and the report counts it.
#[test]
fn one_far_future_stamp_no_longer_stretches_the_flight() {
    crate::common::yield_to_real_time();
    let src = damage::as_other_gcs(&flight());
    // The middle SET_ATTITUDE_TARGET: its stamp is a tick of the replay.
    let (records, _) = TlogReader::from_bytes(src.clone()).read_all();
    let setpoints: Vec<usize> = records
        .iter()
        .filter(|r| matches!(r.msg, slung::link::MavMessage::SET_ATTITUDE_TARGET(_)))
        .map(|r| r.offset)
        .collect();
    let mut bytes = src.clone();
    let at = setpoints[setpoints.len() / 2];
    let s = u64::from_be_bytes(bytes[at..at + 8].try_into().unwrap());
    bytes[at..at + 8].copy_from_slice(&(s + 40 * 365 * 86_400_000_000).to_be_bytes());
    let clean = replay_bytes(src);
    let r = replay_bytes(bytes);
    assert_eq!(r.rejected_stamps.off_trend, 1);
    assert_eq!(r.link.span_s, clean.link.span_s);
    assert_eq!(r.metrics.duration_s, clean.metrics.duration_s);
}
