//! Helpers of the tests that fly slung against real autopilot firmware in its SITL
//! (`tests/system/ardupilot_sitl.rs`, `tests/system/px4_sitl.rs`): a harness (Python,
//! in `scripts/`) starts the firmware and logs its truth as JSON lines; these run `slung
//! fly` as a user would (the binary, a config file, a tlog), read the flight back from the
//! tlog, and measure it against the truth.
#![allow(dead_code)]

use slung::fly::record::TickRecord;
use slung::link::tlog::TlogReader;
use slung::link::MavMessage;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// The firmware folder named by the environment variable `var`, which must hold `exe`; or
/// `None` (SKIPPED, with `how` saying where to get one) when it is unset outside CI.
pub fn firmware_dir(var: &str, exe: &str, how: &str) -> Option<PathBuf> {
    match std::env::var_os(var).map(PathBuf::from) {
        // Absolute: the harnesses run the firmware from their own working folders.
        Some(d) if d.join(exe).is_file() => Some(d.canonicalize().unwrap_or(d)),
        Some(d) => panic!("{var}={} has no {exe}", d.display()),
        None if std::env::var_os("CI").is_some() => {
            panic!("{var} is not set; CI is set, so this is a failure")
        }
        None => {
            eprintln!("SKIPPED: {var} is not set ({how})");
            None
        }
    }
}

/// How many times real time a SITL runs: the environment variable `var` (`what` names the
/// firmware's own knob in the error), default 2, within [0.1, 10].
pub fn speed_from_env(var: &str, what: &str) -> f64 {
    match std::env::var(var) {
        Ok(s) => s
            .parse::<f64>()
            .ok()
            .filter(|v| (0.1..=10.0).contains(v))
            .unwrap_or_else(|| panic!("{var}={s}: {what} in [0.1, 10]")),
        Err(_) => 2.0,
    }
}

/// Stop a harness process: SIGTERM (it stops its firmware and removes its folder), up to
/// 10 s to exit, then SIGKILL.
pub fn stop_harness(child: &mut Child) {
    let _ = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status();
    let t = Instant::now();
    while t.elapsed() < Duration::from_secs(10) {
        if let Ok(Some(_)) = child.try_wait() {
            return;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    let _ = child.kill();
}

/// The records of a harness's JSON-lines log of kind `k` ("veh", "load", "hb", "lpos", …).
pub fn log_records(log: &Path, k: &str) -> Vec<serde_json::Value> {
    std::fs::read_to_string(log)
        .unwrap_or_default()
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .filter(|v| v["k"] == k)
        .collect()
}

pub const LONGEST: Duration = Duration::from_secs(180);

/// A free UDP port on the loopback (bound, read, released).
pub fn free_udp_port() -> u16 {
    let s = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    s.local_addr().unwrap().port()
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Body {
    Vehicle,
    Load,
}

/// One `slung fly` run: its stdout, and the map from fly's clock to the SITL's.
pub struct Flight {
    pub stdout: String,
    /// fly's log (stderr).
    pub stderr: String,
    /// fly time [s] = SITL time [s] + offset.
    pub offset: f64,
    /// Tick records: (fly time [s], phase name).
    pub ticks: Vec<(f64, &'static str)>,
    /// fly times [s] of the autopilot's (system 1) ATTITUDE and LOCAL_POSITION_NED.
    pub attitude: Vec<f64>,
    pub local_position: Vec<f64>,
    /// The autopilot's ATTITUDE: (fly time [s], tilt from level [rad]).
    pub tilt: Vec<(f64, f64)>,
    /// fly time [s] at which the trajectory started (its tick records' segment).
    pub track_t0: Option<f64>,
}

impl Flight {
    /// fly time of the first tick of `phase` and of the first tick after it.
    pub fn phase_window(&self, phase: &str) -> Option<(f64, f64)> {
        let a = self.ticks.iter().position(|t| t.1 == phase)?;
        let b = self.ticks[a..]
            .iter()
            .position(|t| t.1 != phase)
            .map(|k| a + k)
            .unwrap_or(self.ticks.len() - 1);
        Some((self.ticks[a].0, self.ticks[b].0))
    }

    pub fn failsafe(&self) -> Option<&str> {
        self.stdout
            .lines()
            .find_map(|l| l.strip_prefix("failsafe: "))
    }
}

/// Read fly's tlog: its tick records, and the offset of fly's clock from the SITL's (the
/// smallest arrival-minus-stamp of the vehicle's mocap, both on fly's clock).
pub fn read_flight(tlog: &Path, stdout: String, stderr: String) -> Flight {
    let (records, _) = TlogReader::open(tlog).unwrap().read_all();
    // The autopilot: the sender of PX4's or ArduPilot's HEARTBEAT.
    let autopilot = records
        .iter()
        .find_map(|r| match &r.msg {
            MavMessage::HEARTBEAT(h)
                if matches!(
                    h.autopilot,
                    slung::link::dialect::MavAutopilot::MAV_AUTOPILOT_PX4
                        | slung::link::dialect::MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA
                ) =>
            {
                Some(r.header.system_id)
            }
            _ => None,
        })
        .expect("an autopilot heartbeat in the tlog");
    let mut base: Option<i128> = None;
    let mut ticks = Vec::new();
    let mut track_t0 = None;
    for r in &records {
        if let MavMessage::DEBUG_FLOAT_ARRAY(d) = &r.msg {
            if let Some(tr) = TickRecord::from_message(d) {
                let b = r.timestamp_us as i128 - tr.time_us as i128;
                base = Some(base.map_or(b, |x: i128| x.min(b)));
                ticks.push((tr.t(), tr.phase.as_str()));
                if let slung::fly::sequencer::Segment::Trajectory { t0 } = tr.segment {
                    track_t0.get_or_insert(t0);
                }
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
            .filter(|r| r.header.system_id == autopilot && want(&r.msg))
            .map(|r| (r.timestamp_us as i128 - base) as f64 * 1e-6)
            .collect()
    };
    let tilt = records
        .iter()
        .filter(|r| r.header.system_id == autopilot)
        .filter_map(|r| match &r.msg {
            MavMessage::ATTITUDE(a) => Some((
                (r.timestamp_us as i128 - base) as f64 * 1e-6,
                // The angle between body z and the vertical: cos = cos φ cos θ.
                ((a.roll as f64).cos() * (a.pitch as f64).cos())
                    .clamp(-1.0, 1.0)
                    .acos(),
            )),
            _ => None,
        })
        .collect();
    Flight {
        stdout,
        stderr,
        offset,
        ticks,
        attitude: times(|m| matches!(m, MavMessage::ATTITUDE(_))),
        local_position: times(|m| matches!(m, MavMessage::LOCAL_POSITION_NED(_))),
        tilt,
        track_t0,
    }
}

/// When to send fly a signal: `after` from the start, or from the moment fly logs that
/// it entered `phase`.
#[derive(Clone, Copy)]
pub struct Signal {
    pub sig: &'static str,
    /// The process to signal (None: fly).
    pub pid: Option<u32>,
    pub phase: Option<&'static str>,
    pub after: Duration,
}

/// Run `slung fly` with `args` to completion (or until `signal` says when to send it a
/// signal); its flight.
pub fn fly(
    dir: &Path,
    name: &str,
    config: &str,
    port: u16,
    mocap: u16,
    args: &[&str],
    signal: Option<Signal>,
) -> Flight {
    let tlog = dir.join(format!("{name}.tlog"));
    let cfg = dir.join(config);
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
    let (entered_tx, entered_rx) = std::sync::mpsc::channel::<(String, Instant)>();
    let err_t = std::thread::spawn(move || {
        let mut s = String::new();
        for l in BufReader::new(err).lines().map_while(Result::ok) {
            if let Some(p) = l.split(" -> ").nth(1).and_then(|r| r.split(' ').next()) {
                let _ = entered_tx.send((p.to_string(), Instant::now()));
            }
            if ["WARN", "phase", "handed", "says", "waiting"]
                .iter()
                .any(|k| l.contains(k))
            {
                eprintln!("fly {l}");
            }
            s.push_str(&l);
            s.push('\n');
        }
        s
    });
    let started = Instant::now();
    if let Some(sg) = signal {
        let mut from = sg.phase.is_none().then_some(started);
        loop {
            if let Ok(Some(_)) = child.try_wait() {
                break;
            }
            while let Ok((p, at)) = entered_rx.try_recv() {
                if Some(p.as_str()) == sg.phase {
                    from.get_or_insert(at);
                }
            }
            if from.is_some_and(|f| f.elapsed() >= sg.after) || started.elapsed() > LONGEST {
                break;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        let pid = sg.pid.unwrap_or(child.id());
        let _ = Command::new("kill")
            .args([sg.sig, &pid.to_string()])
            .status();
    }
    // Bounded: a flight here lasts under two minutes.
    let deadline = LONGEST;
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
    let stderr = err_t.join().unwrap_or_default();
    eprintln!("{name}: {status}\n{stdout}");
    // SLUNG_TEST_KEEP=DIR keeps each flight's tlog (the scratch folder goes with the test).
    if let Some(keep) = std::env::var_os("SLUNG_TEST_KEEP") {
        let to = Path::new(&keep).join(format!("{name}.tlog"));
        let _ = std::fs::create_dir_all(&keep);
        if std::fs::copy(&tlog, &to).is_ok() {
            eprintln!("{name}: kept {}", to.display());
        }
    }
    if signal.is_none_or(|s| s.sig != "-KILL") {
        assert!(status.success(), "{name}: {status}");
    }
    read_flight(&tlog, stdout, stderr)
}

/// Flight `k` of a test flew the full sequence (take-off, trajectory, lower, side-step,
/// land, the hand-over to the autopilot's land mode) with no failsafe.
pub fn assert_full_sequence(f: &Flight, k: usize) {
    assert_eq!(f.failsafe(), None, "sequence {k}: {}", f.stdout);
    for p in ["takeoff", "track", "lower", "sidestep", "land", "handover"] {
        assert!(
            f.ticks.iter().any(|t| t.1 == p),
            "sequence {k}: no {p} phase"
        );
    }
    assert!(
        f.stdout.contains("session: HandedOver(Land)"),
        "sequence {k}: {}",
        f.stdout
    );
}

/// Mean |x − x*| (the x coordinate, as the paper and `slung sim` report it) and the mean
/// 3D distance of `body` from the point `r_ref` (NED) over SITL times [t0, t1] [m].
pub fn hover_error(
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
pub fn altitude_span(truth: &[(f64, Body, [f64; 3])], t0: f64, t1: f64) -> (f64, usize) {
    let z: Vec<f64> = truth
        .iter()
        .filter(|s| s.1 == Body::Vehicle && s.0 >= t0 && s.0 <= t1)
        .map(|s| s.2[2])
        .collect();
    let hi = z.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    let lo = z.iter().cloned().fold(f64::INFINITY, f64::min);
    (hi - lo, z.len())
}

/// What a hold did from `t0` (the hand-over, SITL time [s]) for 5 s, from the truth.
pub struct HoldTrace {
    /// Horizontal speed at the hand-over [m/s] (over the 0.2 s before it).
    pub speed: f64,
    /// Altitude span over the 5 s [m].
    pub span: f64,
    /// Net altitude change z(t0 + 5) − z(t0), NED (positive = lower) [m].
    pub sink: f64,
    /// Horizontal distance covered from 2 s to 5 s after the hand-over [m].
    pub creep: f64,
    /// Samples in the 5 s.
    pub n: usize,
}

pub fn hold_trace(truth: &[(f64, Body, [f64; 3])], t0: f64) -> HoldTrace {
    let veh: Vec<&(f64, Body, [f64; 3])> = truth.iter().filter(|s| s.1 == Body::Vehicle).collect();
    let at = |t: f64| {
        veh.iter()
            .min_by(|a, b| (a.0 - t).abs().total_cmp(&(b.0 - t).abs()))
            .map(|s| (s.0, s.2))
            .unwrap()
    };
    let ((ta, pa), (tb, pb)) = (at(t0 - 0.2), at(t0));
    let speed = ((pb[0] - pa[0]).hypot(pb[1] - pa[1])) / (tb - ta).max(1e-3);
    let (span, n) = altitude_span(truth, t0, t0 + 5.0);
    let ((_, p2), (_, p5)) = (at(t0 + 2.0), at(t0 + 5.0));
    HoldTrace {
        speed,
        span,
        sink: p5[2] - pb[2],
        creep: (p5[0] - p2[0]).hypot(p5[1] - p2[1]),
        n,
    }
}

/// The truth samples a harness logged so far (its JSON-lines log: "veh" and "load" records
/// with "tb", the firmware's boot time [s], and "ned" [m]): (firmware time [s], body, NED).
pub fn truth(log: &Path) -> Vec<(f64, Body, [f64; 3])> {
    let text = std::fs::read_to_string(log).unwrap_or_default();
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

/// The figure-eight's tracking on `vehicle` (its name, for the report) against the truth
/// over the track: mean |x − x*| and mean 3D distance of the vehicle and the load (the load's
/// reference 1 m below the vehicle's), against the paper's 34.6 / 10.3 mm, and the largest
/// tilt over the track, printed and returned as (vehicle, load) mean |x − x*| [m]. With
/// `check`, asserted: both within the paper's 34.6 mm, and the largest tilt around each
/// phase change (from 0.5 s before to 2 s after) within Table 1's 30°.
pub fn figure_eight_report(
    vehicle: &str,
    f: &Flight,
    truth: &[(f64, Body, [f64; 3])],
    check: bool,
) -> (f64, f64) {
    use slung::mpc::Reference;
    let fig = slung::mpc::FigureEight::default();
    let t0 = f.track_t0.expect("a trajectory segment");
    let (a, b) = f.phase_window("track").unwrap();
    // Mean |e_x|, mean 3D distance, the count, and mean |e_y|, |e_z| [m].
    let err = |body: Body| {
        let (mut e, mut e3, mut n) = ([0.0; 3], 0.0, 0usize);
        for s in truth.iter().filter(|s| s.1 == body) {
            let t = s.0 + f.offset;
            if t < a || t > b {
                continue;
            }
            let mut r = fig.position(t - t0);
            if body == Body::Load {
                r.z += 1.0;
            }
            let d = [s.2[0] - r.x, s.2[1] - r.y, s.2[2] - r.z];
            for i in 0..3 {
                e[i] += d[i].abs();
            }
            e3 += (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
            n += 1;
        }
        let m = n.max(1) as f64;
        (e[0] / m, e3 / m, n, e[1] / m, e[2] / m)
    };
    let (vx, v3, nv, vy, vz) = err(Body::Vehicle);
    let (lx, l3, nl, ly, lz) = err(Body::Load);
    // The lag of each body's x behind the reference's (`slung::metrics::lag`, after the
    // first 8 s of the track), on the truth resampled at 100 Hz.
    let lag = |body: Body| {
        let s: Vec<(f64, f64)> = truth
            .iter()
            .filter(|s| s.1 == body)
            .map(|s| (s.0 + f.offset, s.2[0]))
            .collect();
        let dt = 0.01;
        let (mut t, mut y, mut r) = (Vec::new(), Vec::new(), Vec::new());
        let mut ti = a;
        while ti <= b {
            let k = s.partition_point(|p| p.0 < ti);
            if k > 0 && k < s.len() {
                let (p, q) = (s[k - 1], s[k]);
                let w = (ti - p.0) / (q.0 - p.0).max(1e-9);
                t.push(ti);
                y.push(p.1 + w * (q.1 - p.1));
                r.push(fig.position(ti - t0).x);
            }
            ti += dt;
        }
        slung::metrics::lag(&t, &y, &r, dt, a + 8.0, 2.0)
    };
    let (lag_v, lag_l) = (lag(Body::Vehicle), lag(Body::Load));
    let max_tilt = |from: f64, to: f64| {
        f.tilt
            .iter()
            .filter(|x| x.0 >= from && x.0 <= to)
            .map(|x| x.1)
            .fold(0.0, f64::max)
            .to_degrees()
    };
    eprintln!(
        "figure-eight on {vehicle} (truth, {:.1} s of track): mean |x - x*| vehicle {:.1} mm, \
         load {:.1} mm (paper 34.6 / 10.3); mean 3D distance vehicle {:.1} mm, load {:.1} mm \
         ({nv} / {nl} samples); mean |y - y*|, |z - z*| vehicle {:.1}, {:.1} mm, load {:.1}, \
         {:.1} mm; lag vehicle {:.3} s, load {:.3} s; largest tilt over the track {:.1}°",
        b - a,
        vx * 1e3,
        lx * 1e3,
        v3 * 1e3,
        l3 * 1e3,
        vy * 1e3,
        vz * 1e3,
        ly * 1e3,
        lz * 1e3,
        lag_v,
        lag_l,
        max_tilt(a, b)
    );
    if !check {
        return (vx, lx);
    }
    assert!(nv > 1500 && nl > 300, "{nv} {nl}");
    // The paper's vehicle figure, for both bodies (issue 17); the load's 10.3 mm is the
    // identification's aim.
    assert!(
        vx <= 0.0346 && lx <= 0.0346,
        "vehicle {:.1} mm, load {:.1} mm: beyond the paper's 34.6 mm",
        vx * 1e3,
        lx * 1e3
    );
    let changes: Vec<(f64, &str)> = f
        .ticks
        .windows(2)
        .filter(|w| w[0].1 != w[1].1)
        .map(|w| (w[1].0, w[1].1))
        .collect();
    let mut worst: f64 = 0.0;
    for (tc, p) in &changes {
        let tilt = max_tilt(tc - 0.5, tc + 2.0);
        eprintln!("  largest tilt around -> {p} at {tc:.1} s: {tilt:.1}°");
        if *p != "handover" && *p != "done" {
            worst = worst.max(tilt);
        }
    }
    assert!(
        worst <= 30.0,
        "tilt {worst}° at a phase change, beyond Table 1's 30°"
    );
    (vx, lx)
}

/// `slung identify dir/tlog --config dir/config --out dir/identify` as a user runs it; its
/// report printed, and the path of the `identified.toml` it wrote (printed too).
pub fn identify(dir: &Path, tlog: &str, config: &str) -> PathBuf {
    let out = dir.join("identify");
    let o = Command::new(env!("CARGO_BIN_EXE_slung"))
        .arg("identify")
        .arg(dir.join(tlog))
        .arg("--config")
        .arg(dir.join(config))
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    let report = String::from_utf8_lossy(&o.stdout);
    eprintln!("{report}{}", String::from_utf8_lossy(&o.stderr));
    assert!(o.status.success(), "identify failed");
    let fragment = out.join("identified.toml");
    let text = std::fs::read_to_string(&fragment).unwrap();
    eprintln!("identified.toml:\n{text}");
    fragment
}

/// The 35 s figure-eight twice after a sysid flight, as a user compares: flight 2 with the
/// test's config alone, flight 3 with identify's `fragment` layered over it. `fly_one(k,
/// args)` flies flight `k` with fly's `args` (those past `--config`); its results in order.
pub fn figure_eight_before_and_after<R>(
    fragment: &Path,
    mut fly_one: impl FnMut(usize, &[&str]) -> R,
) -> Vec<R> {
    let fragment = fragment.display().to_string();
    [(2, vec![]), (3, vec!["--config", fragment.as_str()])]
        .into_iter()
        .map(|(k, extra)| {
            let mut args = vec!["--arm", "--trajectory", "figure8", "--duration", "35"];
            args.extend(&extra);
            fly_one(k, &args)
        })
        .collect()
}
