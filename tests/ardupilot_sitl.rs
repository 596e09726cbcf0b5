//! `slung fly` against the real ArduCopter firmware (issue 17): ArduCopter 4.7 SITL with
//! ArduPilot's own slung-payload simulation, started by `scripts/ardupilot/sitl.py` (flat
//! terrain served, parameters set over MAVLink, the EKF waited for, and the SITL's truth
//! fed to slung as ATT_POS_MOCAP: the vehicle at 50 Hz from SIM_STATE, the load at 10 Hz
//! from the payload's own GLOBAL_POSITION_INT, each stamped with the SITL time it was true).
//!
//! The firmware is found through `SLUNG_ARDUPILOT_DIR` (the folder with `arducopter`,
//! `copter.parm` and `frame-paper.json`; `.ci/run` sets it to `../shared/ardupilot`).
//! Without it the test prints SKIPPED and passes, except under `CI`. One test, one SITL:
//! ArduCopter's TCP ports and its payload's 127.0.0.1:5763 are fixed, so no two may run at
//! once on a machine.
//!
//! What it flies, on one SITL, one flight after the other (about 3 minutes):
//! 1. three full sequences in a row (take-off with the resting load, hover, lower to
//!    touchdown, side-step, land, disarm), the first with a 20 s hover: no failsafe, and
//!    the hover within 10 mm of the reference for the vehicle and the load (the SITL's
//!    truth, not slung's estimate);
//! 2. Ctrl-C in mid-figure-eight: slung hands over to BRAKE, and the altitude stays within
//!    0.3 m for 5 s;
//! 3. a restarted slung re-engages the airborne vehicle, and is killed (SIGKILL): after
//!    `GUID_TIMEOUT` (0.5 s) ArduCopter levels and holds altitude (measured 0.23 m of
//!    altitude span over the 5 s from 1 s after the last setpoint; bound 0.5 m);
//! 4. a restarted slung lands it: the vertical speed at touchdown is measured.

mod common;

use slung::fly::record::TickRecord;
use slung::link::tlog::TlogReader;
use slung::link::MavMessage;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// The firmware folder, or `None` (SKIPPED) when the variable is unset outside CI.
fn firmware() -> Option<PathBuf> {
    match std::env::var_os("SLUNG_ARDUPILOT_DIR").map(PathBuf::from) {
        Some(d) if d.join("arducopter").is_file() => Some(d),
        Some(d) => panic!("SLUNG_ARDUPILOT_DIR={} has no arducopter", d.display()),
        None if std::env::var_os("CI").is_some() => {
            panic!("SLUNG_ARDUPILOT_DIR is not set; CI is set, so this is a failure")
        }
        None => {
            eprintln!(
                "SKIPPED: SLUNG_ARDUPILOT_DIR is not set (the folder of an ArduCopter SITL \
                 build: see the README's ArduPilot section)"
            );
            None
        }
    }
}

/// A free UDP port on the loopback (bound, read, released).
fn free_udp_port() -> u16 {
    let s = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    s.local_addr().unwrap().port()
}

/// The harness process: the SITL's parent for the whole test; stopped on drop.
struct Harness {
    child: Child,
    log: PathBuf,
}

impl Harness {
    fn start(py: &Path, fw: &Path, dir: &Path, port: u16, mocap: u16) -> Harness {
        let log = dir.join("truth.jsonl");
        let mut child = Command::new(py)
            .arg(common::repo().join("scripts/ardupilot/sitl.py"))
            .args(["--port", &port.to_string()])
            .args(["--mocap", &format!("127.0.0.1:{mocap}")])
            .arg("--log")
            .arg(&log)
            .args(["--param", "ATC_ANGLE_BOOST=0"])
            .args(["--param", "MOT_BAT_VOLT_MAX=0"])
            .args(["--param", "GUID_TIMEOUT=0.5"])
            .arg("--quiet")
            .env("ARDUPILOT_DIR", fw)
            .env("MAVLINK20", "1")
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("start scripts/ardupilot/sitl.py");
        let out = child.stdout.take().unwrap();
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(out).lines().map_while(Result::ok) {
                eprintln!("harness: {line}");
                if line.starts_with("READY") {
                    let _ = tx.send(());
                }
            }
        });
        let h = Harness { child, log };
        rx.recv_timeout(Duration::from_secs(150))
            .expect("the SITL's EKF was not ready within 150 s");
        h
    }

    /// The truth samples logged so far: (SITL time [s], body, NED position [m]).
    fn truth(&self) -> Vec<(f64, Body, [f64; 3])> {
        let text = std::fs::read_to_string(&self.log).unwrap();
        text.lines()
            .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
            .filter_map(|v| {
                let body = match v["k"].as_str()? {
                    "veh" => Body::Vehicle,
                    "load" => Body::Load,
                    _ => return None,
                };
                let p = v["ned"].as_array()?;
                Some((
                    v["tb"].as_f64()?,
                    body,
                    [p[0].as_f64()?, p[1].as_f64()?, p[2].as_f64()?],
                ))
            })
            .collect()
    }
}

impl Drop for Harness {
    fn drop(&mut self) {
        // SIGTERM: the harness stops the SITL and removes its folder.
        let _ = Command::new("kill")
            .args(["-TERM", &self.child.id().to_string()])
            .status();
        let t = Instant::now();
        while t.elapsed() < Duration::from_secs(10) {
            if let Ok(Some(_)) = self.child.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        let _ = self.child.kill();
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Body {
    Vehicle,
    Load,
}

/// One `slung fly` run: its stdout, and the map from fly's clock to the SITL's.
struct Flight {
    stdout: String,
    /// fly time [s] = SITL time [s] + offset.
    offset: f64,
    /// Tick records: (fly time [s], phase name).
    ticks: Vec<(f64, &'static str)>,
    /// fly times [s] of the autopilot's (system 1) ATTITUDE and LOCAL_POSITION_NED.
    attitude: Vec<f64>,
    local_position: Vec<f64>,
}

impl Flight {
    /// fly time of the first tick of `phase` and of the first tick after it.
    fn phase_window(&self, phase: &str) -> Option<(f64, f64)> {
        let a = self.ticks.iter().position(|t| t.1 == phase)?;
        let b = self.ticks[a..]
            .iter()
            .position(|t| t.1 != phase)
            .map(|k| a + k)
            .unwrap_or(self.ticks.len() - 1);
        Some((self.ticks[a].0, self.ticks[b].0))
    }

    fn failsafe(&self) -> Option<&str> {
        self.stdout
            .lines()
            .find_map(|l| l.strip_prefix("failsafe: "))
    }
}

/// Read fly's tlog: its tick records, and the offset of fly's clock from the SITL's (the
/// smallest arrival-minus-stamp of the vehicle's mocap, both on fly's clock).
fn read_flight(tlog: &Path, stdout: String) -> Flight {
    let (records, _) = TlogReader::open(tlog).unwrap().read_all();
    let mut base: Option<i128> = None;
    let mut ticks = Vec::new();
    for r in &records {
        if let MavMessage::DEBUG_FLOAT_ARRAY(d) = &r.msg {
            if let Some(tr) = TickRecord::from_message(d) {
                let b = r.timestamp_us as i128 - tr.time_us as i128;
                base = Some(base.map_or(b, |x: i128| x.min(b)));
                ticks.push((tr.t(), tr.phase.as_str()));
            }
        }
    }
    let base = base.expect("tick records");
    let offset = records
        .iter()
        .filter_map(|r| match &r.msg {
            MavMessage::ATT_POS_MOCAP(m) if r.header.component_id == 1 => {
                Some((r.timestamp_us as i128 - base) as f64 * 1e-6 - m.time_usec as f64 * 1e-6)
            }
            _ => None,
        })
        .fold(f64::INFINITY, f64::min);
    assert!(offset.is_finite(), "no vehicle mocap in the tlog");
    let times = |want: fn(&MavMessage) -> bool| -> Vec<f64> {
        records
            .iter()
            .filter(|r| r.header.system_id == 1 && want(&r.msg))
            .map(|r| (r.timestamp_us as i128 - base) as f64 * 1e-6)
            .collect()
    };
    Flight {
        stdout,
        offset,
        ticks,
        attitude: times(|m| matches!(m, MavMessage::ATTITUDE(_))),
        local_position: times(|m| matches!(m, MavMessage::LOCAL_POSITION_NED(_))),
    }
}

/// Run `slung fly` with `args` to completion (or until `interrupt` says when to send it a
/// signal); its flight.
fn fly(
    dir: &Path,
    name: &str,
    port: u16,
    mocap: u16,
    args: &[&str],
    signal: Option<(&str, Duration)>,
) -> Flight {
    let tlog = dir.join(format!("{name}.tlog"));
    let cfg = dir.join("ardupilot.toml");
    let mut child = Command::new(env!("CARGO_BIN_EXE_slung"))
        .arg("fly")
        .args(["--connect", &format!("udpin:127.0.0.1:{port}")])
        .args(["--mocap", &format!("udpin:127.0.0.1:{mocap}")])
        .arg("--config")
        .arg(&cfg)
        .arg("--record")
        .arg(&tlog)
        .arg("--quiet")
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let out = child.stdout.take().unwrap();
    let err = child.stderr.take().unwrap();
    let out_t = std::thread::spawn(move || std::io::read_to_string(out).unwrap_or_default());
    let err_t = std::thread::spawn(move || {
        let mut s = String::new();
        for l in BufReader::new(err).lines().map_while(Result::ok) {
            if l.contains("WARN") || l.contains("phase") || l.contains("handed") {
                eprintln!("fly {l}");
            }
            s.push_str(&l);
            s.push('\n');
        }
        s
    });
    let started = Instant::now();
    if let Some((sig, after)) = signal {
        while started.elapsed() < after {
            if let Ok(Some(_)) = child.try_wait() {
                break;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        let _ = Command::new("kill")
            .args([sig, &child.id().to_string()])
            .status();
    }
    // Bounded: a flight here lasts under two minutes.
    let deadline = Duration::from_secs(180);
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if started.elapsed() > deadline {
            let _ = child.kill();
            panic!("{name}: slung fly did not finish within {deadline:?}");
        }
        std::thread::sleep(Duration::from_millis(100));
    };
    let stdout = out_t.join().unwrap();
    let _ = err_t.join();
    eprintln!("{name}: {status}\n{stdout}");
    if signal.is_none_or(|(s, _)| s != "-KILL") {
        assert!(status.success(), "{name}: {status}");
    }
    read_flight(&tlog, stdout)
}

/// Mean |x − x*| (the x coordinate, as the paper and `slung sim` report it) and the mean
/// 3D distance of `body` from the point `r_ref` (NED) over SITL times [t0, t1] [m].
fn hover_error(
    truth: &[(f64, Body, [f64; 3])],
    body: Body,
    r_ref: [f64; 3],
    t0: f64,
    t1: f64,
) -> (f64, f64, usize) {
    let pts: Vec<[f64; 3]> = truth
        .iter()
        .filter(|s| s.1 == body && s.0 >= t0 && s.0 <= t1)
        .map(|s| s.2)
        .collect();
    let n = pts.len().max(1) as f64;
    let ex = pts.iter().map(|p| (p[0] - r_ref[0]).abs()).sum::<f64>() / n;
    let e3 = pts
        .iter()
        .map(|p| {
            ((p[0] - r_ref[0]).powi(2) + (p[1] - r_ref[1]).powi(2) + (p[2] - r_ref[2]).powi(2))
                .sqrt()
        })
        .sum::<f64>()
        / n;
    (ex, e3, pts.len())
}

/// The vehicle's altitude span (max − min of z) over SITL times [t0, t1] [m], and the
/// number of samples.
fn altitude_span(truth: &[(f64, Body, [f64; 3])], t0: f64, t1: f64) -> (f64, usize) {
    let z: Vec<f64> = truth
        .iter()
        .filter(|s| s.1 == Body::Vehicle && s.0 >= t0 && s.0 <= t1)
        .map(|s| s.2[2])
        .collect();
    let hi = z.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    let lo = z.iter().cloned().fold(f64::INFINITY, f64::min);
    (hi - lo, z.len())
}

#[test]
fn slung_flies_the_real_arducopter_firmware() {
    let Some(fw) = firmware() else { return };
    let Some(py) = common::python_with("import pymavlink", "pymavlink") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    // The SITL's frame: the paper's masses (frame-paper.json), thrust measured at
    // F = t · 24.74 N with ATC_ANGLE_BOOST = MOT_BAT_VOLT_MAX = 0 (air-density
    // compensation included; scripts/ardupilot/FINDINGS.md, D).
    // The test-only mocap is the SITL's truth in lat/lon integers of 1e-7° (1.1 cm north,
    // 0.9 cm east) and the payload's cm altitude, each dated by the SITL's 1 ms boot clock
    // through the ATTITUDE sent with it (good to a scheduler pass): its σ, about 4 mm, is
    // what the estimator is told (1 mm, the default, is an optical mocap's), and its gate
    // floor is 5 cm (2 cm, the default, rejected a third of the vehicle's samples while it
    // flew at 0.5 m/s: the quantum plus 20 ms of dating at that speed).
    std::fs::write(
        dir.path().join("ardupilot.toml"),
        "[fly.thrust]\ncurve = \"linear\"\nmax_thrust_n = 24.74\n\n\
         [estimator]\nposition_sigma = 0.004\ngate_floor = 0.05\n",
    )
    .unwrap();
    let (port, mocap) = (free_udp_port(), free_udp_port());
    let h = Harness::start(&py, &fw, dir.path(), port, mocap);
    let hover_ref = [0.0, 0.0, -1.5];

    // 1. Three full sequences in a row, no failsafe; the first hovers 20 s.
    for (k, secs) in [(1, "20"), (2, "5"), (3, "5")] {
        let f = fly(
            dir.path(),
            &format!("sequence{k}"),
            port,
            mocap,
            &["--arm", "--trajectory", "hover", "--duration", secs],
            None,
        );
        assert_eq!(f.failsafe(), None, "sequence {k}: {}", f.stdout);
        for p in ["takeoff", "track", "lower", "sidestep", "land", "handover"] {
            assert!(
                f.ticks.iter().any(|t| t.1 == p),
                "sequence {k}: no {p} phase"
            );
        }
        assert!(
            f.stdout.contains("session: HandedOver(Land)"),
            "{}",
            f.stdout
        );
        if k == 1 {
            let (a, b) = f.phase_window("track").unwrap();
            // The last 15 s of the 20 s hover (the first seconds settle the ramp).
            let (t0, t1) = (b - 15.0 - f.offset, b - f.offset);
            assert!(b - a > 19.0, "{a} {b}");
            let truth = h.truth();
            let (vx, v3, nv) = hover_error(&truth, Body::Vehicle, hover_ref, t0, t1);
            let load_ref = [hover_ref[0], hover_ref[1], hover_ref[2] + 1.0];
            let (lx, l3, nl) = hover_error(&truth, Body::Load, load_ref, t0, t1);
            eprintln!(
                "hover on ArduCopter (truth, 15 s): mean |x - x*| vehicle {:.1} mm, load {:.1} mm; \
                 mean 3D distance vehicle {:.1} mm, load {:.1} mm ({nv} / {nl} samples)",
                vx * 1e3,
                lx * 1e3,
                v3 * 1e3,
                l3 * 1e3
            );
            assert!(nv > 600 && nl > 120, "{nv} {nl}");
            assert!(vx <= 0.010 && lx <= 0.010, "{vx} {lx}");
            assert!(v3 <= 0.010 && l3 <= 0.010, "{v3} {l3}");
            // What slung asked for at engage (SET_MESSAGE_INTERVAL), as it arrived over
            // the hover.
            let rate =
                |ts: &[f64]| ts.iter().filter(|&&t| t >= a && t < b).count() as f64 / (b - a);
            let (att, lpos) = (rate(&f.attitude), rate(&f.local_position));
            eprintln!(
                "telemetry on slung's link: ATTITUDE {att:.1} Hz, LOCAL_POSITION_NED {lpos:.1} Hz"
            );
            assert!(att >= 45.0 && lpos >= 25.0, "{att} {lpos}");
        }
        // ArduCopter disarms a few seconds after LAND touches down.
        std::thread::sleep(Duration::from_secs(4));
    }

    // 2. Ctrl-C in mid-figure-eight: BRAKE holds.
    let f = fly(
        dir.path(),
        "ctrl_c",
        port,
        mocap,
        &["--arm", "--trajectory", "figure8", "--duration", "30"],
        Some(("-INT", Duration::from_secs(16))),
    );
    assert!(
        f.stdout.contains("session: HandedOver(Hold)"),
        "{}",
        f.stdout
    );
    let end = f.ticks.last().unwrap().0 - f.offset;
    std::thread::sleep(Duration::from_secs(6));
    let truth = h.truth();
    let (span, n) = altitude_span(&truth, end, end + 5.0);
    eprintln!(
        "Ctrl-C: BRAKE, altitude span over the 5 s after the hand-over {:.3} m ({n} samples)",
        span
    );
    assert!(n > 200 && span <= 0.3, "{span} {n}");

    // 3. A restarted slung re-engages the airborne vehicle; killed, GUID_TIMEOUT holds.
    let f = fly(
        dir.path(),
        "killed",
        port,
        mocap,
        &["--arm", "--trajectory", "hover", "--duration", "30"],
        Some(("-KILL", Duration::from_secs(8))),
    );
    let end = f.ticks.last().unwrap().0 - f.offset;
    std::thread::sleep(Duration::from_secs(7));
    let truth = h.truth();
    let (span, n) = altitude_span(&truth, end + 1.0, end + 6.0);
    eprintln!(
        "killed: altitude span from 1 s to 6 s after the last setpoint {:.3} m ({n} samples)",
        span
    );
    // Measured 0.23 m: the last setpoint acts for GUID_TIMEOUT, then ArduCopter's own
    // altitude hold settles; the bound is a hold's, not a descent's (2.3 m/s in LOITER).
    assert!(n > 200 && span <= 0.5, "{span} {n}");

    // 4. A restarted slung lands it; the vertical speed at contact.
    let f = fly(
        dir.path(),
        "land",
        port,
        mocap,
        &["--arm", "--trajectory", "hover", "--duration", "1"],
        None,
    );
    assert_eq!(f.failsafe(), None, "{}", f.stdout);
    std::thread::sleep(Duration::from_secs(4));
    let truth = h.truth();
    let veh: Vec<&(f64, Body, [f64; 3])> = truth.iter().filter(|s| s.1 == Body::Vehicle).collect();
    let last = veh.len() - 1;
    let contact = (1..=last)
        .rev()
        .find(|&i| veh[i].2[2] < -0.05)
        .expect("an airborne sample");
    let (a, b) = (veh[contact.saturating_sub(10)], veh[contact]);
    let vz = (b.2[2] - a.2[2]) / (b.0 - a.0);
    eprintln!("landed: vertical speed before contact {vz:.2} m/s (down positive)");
    assert!(vz < 1.0, "{vz}");
}
