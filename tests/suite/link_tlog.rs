//! `.tlog` writer and tolerant reader: round trip, corrupted copies (truncated, flipped,
//! garbage-laden, little-endian, unknown ids), and cross-checks with pymavlink both ways.
//!
//! The pymavlink tests find python via `SLUNG_PYTHON` (default `<repo>/.venv/bin/python`,
//! made by `scripts/setup-venv.sh`); without it they print why and pass, unless `CI` is set,
//! when they fail.

use std::path::{Path, PathBuf};
use std::process::Command;

use slung::link::dialect::{MavMessage, MavState, MavType};
use slung::link::frame::encode_v2;
use slung::link::messages::{self as m, AutopilotKind, Target};
use slung::link::tlog::{TlogReader, TlogWriter};
use slung::link::MavHeader;

const T0: u64 = 1_765_500_000_000_000; // 2025-12, µs

fn hdr(sysid: u8, compid: u8, seq: u8) -> MavHeader {
    MavHeader {
        system_id: sysid as u32,
        component_id: compid,
        sequence: seq,
    }
}

/// A flight-like stream: heartbeats, mocap, setpoints, attitude; returns (timestamp, raw).
fn flight(n: usize) -> Vec<(u64, Vec<u8>)> {
    let hb = m::autopilot_heartbeat(&m::AutopilotStatus {
        autopilot: AutopilotKind::Px4,
        vehicle_type: MavType::MAV_TYPE_QUADROTOR,
        armed: true,
        custom_mode: m::px4_custom_mode(6, 0),
        system_status: MavState::MAV_STATE_ACTIVE,
    });
    let vehicle = Target {
        system: 1,
        component: 1,
    };
    let mut out = Vec::new();
    let mut t = T0;
    for i in 0..n {
        let seq = i as u8;
        let mut push = |msg: &MavMessage, h: MavHeader| {
            out.push((t, encode_v2(&h, msg)));
            t += 1_000;
        };
        if i % 80 == 0 {
            push(&hb, hdr(1, 1, seq));
            push(&m::gcs_heartbeat(), hdr(255, 190, seq));
        }
        let x = 0.01 * i as f64;
        push(
            &m::att_pos_mocap(i as u64 * 12_500, [1.0, 0.0, 0.0, 0.0], [x, 0.0, -1.5]).unwrap(),
            hdr(200, 1, seq),
        );
        let cmd =
            m::RateThrustCommand::new(0.0, 0.01 * (i % 7) as f64, 0.0, 0.79, &Default::default())
                .unwrap();
        push(&cmd.to_message(vehicle, i as u32), hdr(255, 190, seq));
        if i % 4 == 0 {
            push(
                &m::attitude(i as u32, [0.01, -0.02, 0.5], [0.0, 0.1, 0.0]).unwrap(),
                hdr(1, 1, seq),
            );
        }
    }
    out
}

fn write_tlog(records: &[(u64, Vec<u8>)]) -> Vec<u8> {
    let mut w = TlogWriter::new(Vec::new());
    for (t, raw) in records {
        w.write(*t, raw).unwrap();
    }
    assert_eq!(w.records(), records.len() as u64);
    w.into_inner().unwrap()
}

#[test]
fn round_trip_is_exact_and_clean() {
    let recs = flight(400);
    let bytes = write_tlog(&recs);
    assert_eq!(
        bytes.len(),
        recs.iter().map(|(_, r)| 8 + r.len()).sum::<usize>()
    );
    // First record: big-endian timestamp then the frame.
    assert_eq!(&bytes[..8], &recs[0].0.to_be_bytes());
    assert_eq!(bytes[8], 0xFD);

    let (got, counts) = TlogReader::from_bytes(bytes).read_all();
    assert!(counts.is_clean(), "{counts:?}");
    assert_eq!(got.len(), recs.len());
    for (g, (t, raw)) in got.iter().zip(&recs) {
        assert_eq!(g.timestamp_us, *t);
        assert_eq!(&g.raw, raw);
        assert!(!g.little_endian);
    }
    assert_eq!(counts.per_message["ATT_POS_MOCAP"], 400);
    assert_eq!(counts.per_message["SET_ATTITUDE_TARGET"], 400);
    assert_eq!(counts.per_message["ATTITUDE"], 100);
    assert_eq!(counts.per_message["HEARTBEAT"], 10);
    assert_eq!(counts.records, recs.len() as u64);
}

#[test]
fn corrupted_copy_is_counted_not_fatal() {
    let recs = flight(200);
    let clean = write_tlog(&recs);
    let n = recs.len();
    // Offsets of each record.
    let mut offs = Vec::new();
    let mut o = 0;
    for (_, r) in &recs {
        offs.push(o);
        o += 8 + r.len();
    }
    let mut bad = clean.clone();
    // Flip a payload byte in record 10 (bad CRC) and in record 50.
    for k in [10usize, 50] {
        bad[offs[k] + 8 + 12] ^= 0x5A;
    }
    // Insert garbage (with fake start bytes) before record 100.
    let garbage: Vec<u8> = (0..97u8)
        .map(|i| if i % 9 == 0 { 0xFD } else { i.wrapping_mul(37) })
        .collect();
    let at = offs[100];
    bad.splice(at..at, garbage.iter().copied());
    // Truncate the last record.
    bad.truncate(bad.len() - 5);

    let (got, c) = TlogReader::from_bytes(bad).read_all();
    assert_eq!(c.bad_crc, 2, "{c:?}");
    assert!(c.truncated_tail, "{c:?}");
    assert!(c.resyncs >= 3, "{c:?}");
    assert!(c.garbage_bytes >= garbage.len() as u64, "{c:?}");
    // Every undamaged record is there, intact.
    assert_eq!(got.len(), n - 3, "{c:?}");
    let want: Vec<_> = recs
        .iter()
        .enumerate()
        .filter(|(i, _)| ![10, 50, n - 1].contains(i))
        .map(|(_, r)| r)
        .collect();
    for (g, (t, raw)) in got.iter().zip(want) {
        assert_eq!((&g.raw, g.timestamp_us), (raw, *t));
    }
}

#[test]
fn random_damage_never_panics() {
    let clean = write_tlog(&flight(60));
    let mut rng: u64 = 0x9E37_79B9_7F4A_7C15;
    let mut next = || {
        rng ^= rng << 13;
        rng ^= rng >> 7;
        rng ^= rng << 17;
        rng
    };
    for _ in 0..300 {
        let mut b = clean.clone();
        for _ in 0..(next() % 20) {
            let i = (next() as usize) % b.len();
            match next() % 3 {
                0 => b[i] = next() as u8,
                1 => b.insert(i, next() as u8),
                _ => {
                    b.remove(i);
                }
            }
        }
        let cut = (next() as usize) % (b.len() + 1);
        b.truncate(cut);
        let (got, c) = TlogReader::from_bytes(b).read_all();
        assert_eq!(got.len() as u64, c.records);
    }
}

#[test]
fn little_endian_timestamps_are_detected() {
    let recs = flight(20);
    let mut bytes = Vec::new();
    for (t, raw) in &recs {
        bytes.extend_from_slice(&t.to_le_bytes());
        bytes.extend_from_slice(raw);
    }
    let (got, c) = TlogReader::from_bytes(bytes).read_all();
    assert_eq!(got.len(), recs.len());
    assert_eq!(c.little_endian, recs.len() as u64);
    assert!(got
        .iter()
        .zip(&recs)
        .all(|(g, (t, _))| g.timestamp_us == *t && g.little_endian));
}

#[test]
fn mavproxy_link_bits_and_unknown_ids() {
    let recs = flight(3);
    let mut bytes = Vec::new();
    // Record 0 on MAVProxy link 2.
    bytes.extend_from_slice(&((recs[0].0 & !3) | 2).to_be_bytes());
    bytes.extend_from_slice(&recs[0].1);
    // A record with an unknown message id (a valid-looking MAVLink 2 header, id 60123).
    let mut unk = vec![
        0xFD, 4, 0, 0, 7, 1, 1, 0xDB, 0xEA, 0x00, 1, 2, 3, 4, 0xAB, 0xCD,
    ];
    unk[1] = 4;
    bytes.extend_from_slice(&(T0 + 5).to_be_bytes());
    bytes.append(&mut unk);
    for (t, raw) in &recs[1..] {
        bytes.extend_from_slice(&t.to_be_bytes());
        bytes.extend_from_slice(raw);
    }
    let (got, c) = TlogReader::from_bytes(bytes).read_all();
    assert_eq!(got[0].mavproxy_link(), 2);
    assert_eq!(c.unknown_msg, 1, "{c:?}");
    assert_eq!(c.garbage_bytes, 0, "{c:?}");
    assert_eq!(got.len(), recs.len());
}

#[test]
fn mavlink1_records_are_read() {
    let v1 = "fe090301010000000600020c81040376d1"; // pymavlink v10 HEARTBEAT (link_golden)
    let raw: Vec<u8> = (0..v1.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&v1[i..i + 2], 16).unwrap())
        .collect();
    let mut recs = flight(2);
    recs.insert(1, (T0 + 1, raw.clone()));
    let (got, c) = TlogReader::from_bytes(write_tlog(&recs)).read_all();
    assert!(c.is_clean(), "{c:?}");
    assert_eq!(got[1].raw, raw);
    assert_eq!(got[1].version, mavlink::MavlinkVersion::V1);
}

// ----- pymavlink cross-checks -----------------------------------------------------------

use crate::common;
use crate::common::repo;

fn python() -> Option<PathBuf> {
    common::python_with("import pymavlink", "pymavlink")
}

fn run_script(py: &Path, args: &[&str]) -> serde_json::Value {
    let out = Command::new(py)
        .arg(repo().join("scripts/tlog_pymavlink.py"))
        .args(args)
        .output()
        .expect("run python");
    assert!(
        out.status.success(),
        "python failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("json from script")
}

fn counts_of(v: &serde_json::Value) -> std::collections::BTreeMap<String, u64> {
    v["counts"]
        .as_object()
        .unwrap()
        .iter()
        .map(|(k, n)| (k.clone(), n.as_u64().unwrap()))
        .collect()
}

#[test]
fn reads_a_pymavlink_tlog_with_pymavlinks_counts() {
    let Some(py) = python() else { return };
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("py.tlog");
    let wrote = run_script(&py, &["write", path.to_str().unwrap()]);
    let read = run_script(&py, &["read", path.to_str().unwrap()]);
    assert_eq!(read["bad_data"], 0);
    let (got, c) = TlogReader::open(&path).unwrap().read_all();
    assert!(c.is_clean(), "{c:?}");
    assert_eq!(c.per_message, counts_of(&read));
    assert_eq!(c.per_message, counts_of(&wrote));
    assert_eq!(got[0].timestamp_us, wrote["first_us"].as_u64().unwrap());
    assert!(got.iter().any(|r| r.version == mavlink::MavlinkVersion::V1));
}

#[test]
fn a_tlog_we_write_reads_in_pymavlink_with_no_bad_data() {
    let Some(py) = python() else { return };
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("slung.tlog");
    let recs = flight(300);
    let mut w = TlogWriter::create(&path).unwrap();
    for (t, raw) in &recs {
        w.write(*t, raw).unwrap();
    }
    w.flush().unwrap();
    drop(w);
    let read = run_script(&py, &["read", path.to_str().unwrap()]);
    assert_eq!(read["bad_data"], 0, "{read}");
    let (_, c) = TlogReader::open(&path).unwrap().read_all();
    assert_eq!(counts_of(&read), c.per_message);
    assert_eq!(read["first_us"].as_u64().unwrap(), recs[0].0);
}

#[test]
fn recorder_thread_writes_what_two_producers_queue() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("rec.tlog");
    let rec = slung::link::tlog::TlogRecorder::create(&path).unwrap();
    let recs = flight(100);
    let half = recs.len() / 2;
    let (a, b) = recs.split_at(half);
    let sinks = [rec.sink(), rec.sink()];
    std::thread::scope(|s| {
        for (sink, part) in sinks.iter().zip([a, b]) {
            s.spawn(move || {
                for (t, raw) in part {
                    sink.record(*t, raw);
                }
            });
        }
    });
    assert_eq!(sinks[0].dropped(), 0);
    drop(sinks);
    assert_eq!(rec.finish().unwrap(), recs.len() as u64);
    let (got, c) = TlogReader::open(&path).unwrap().read_all();
    assert!(c.is_clean(), "{c:?}");
    let mut got: Vec<_> = got.into_iter().map(|r| (r.timestamp_us, r.raw)).collect();
    got.sort();
    let mut want = recs.clone();
    want.sort();
    assert_eq!(got, want);
}

/// A lockstep flight's recording: a burst several times the queue's size, from producers
/// faster than the writer, is written whole (the sink waits for room), in order per
/// producer.
#[test]
fn a_lossless_sink_writes_a_burst_larger_than_its_queue() {
    use slung::link::tlog::RECORDER_QUEUE;
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("burst.tlog");
    let rec = slung::link::tlog::TlogRecorder::create(&path).unwrap();
    let one = flight(1);
    let base = one[0].0;
    let n = 4 * RECORDER_QUEUE;
    let sink = rec.sink().lossless();
    let sinks = [sink.clone(), sink];
    std::thread::scope(|s| {
        for (k, sink) in sinks.iter().enumerate() {
            let one = &one;
            s.spawn(move || {
                for i in 0..n / 2 {
                    let (_, raw) = &one[i % one.len()];
                    sink.record(base + (k * n + i) as u64, raw);
                }
            });
        }
    });
    assert_eq!(sinks[0].dropped(), 0);
    drop(sinks);
    assert_eq!(rec.finish().unwrap(), n as u64);
    let (got, c) = TlogReader::open(&path).unwrap().read_all();
    assert!(c.is_clean(), "{c:?}");
    assert_eq!(got.len(), n);
    for k in 0..2u64 {
        let stamps: Vec<u64> = got
            .iter()
            .map(|r| r.timestamp_us - base)
            .filter(|t| (t / n as u64) == k)
            .collect();
        assert_eq!(stamps.len(), n / 2);
        assert!(stamps.windows(2).all(|w| w[1] == w[0] + 1));
    }
}
