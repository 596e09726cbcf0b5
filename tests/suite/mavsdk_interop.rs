//! A third-party client flies the SITL: MAVSDK (v4, the native binding from PyPI, run by
//! `scripts/mavsdk_fly.py`) connects to `slung sitl`'s PX4 personality the way it connects
//! to PX4's own SITL (the SITL sends `udpout` to where MAVSDK listens with `udpin`), reads
//! telemetry, arms, enters OFFBOARD with attitude-rate setpoints, takes off on thrust alone,
//! pitches under a rate pulse and leaves offboard for Hold. The test checks what MAVSDK
//! reports and, independently, the SITL's true plant state: the modes and arming happened,
//! and the climb and the pitch change match what the setpoints command, within bounds from
//! the physics.
//!
//! Python is found via `SLUNG_PYTHON` (default `<repo>/.venv/bin/python`, made by
//! `scripts/setup-venv.sh`); without MAVSDK v4 there the test prints why and passes, unless
//! `CI` is set, when it fails. Wall time ≈ 8 s.

use std::io::{BufRead, BufReader, Read};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use slung::sitl::server::{Server, ServerOptions};
use slung::sitl::{FlightMode, SitlConfig, Snapshot};

use crate::common;
use crate::common::repo;

/// Python with MAVSDK v4 (`mavsdk.asyncio` exists only since v4).
fn python() -> Option<PathBuf> {
    common::python_with("from mavsdk.asyncio import Mavsdk", "MAVSDK v4 (mavsdk>=4)")
}

/// Kills the client if the test ends before it does.
struct Reap(Child);
impl Drop for Reap {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// The snapshots during which the plant was commanded with `pred`, as (first, last).
fn window(trace: &[Snapshot], pred: impl Fn(&Snapshot) -> bool) -> Option<(Snapshot, Snapshot)> {
    let first = trace.iter().position(&pred)?;
    let last = trace.iter().rposition(&pred)?;
    Some((trace[first], trace[last]))
}

/// The first snapshot at or after plant time `t`.
fn at(trace: &[Snapshot], t: f64) -> Snapshot {
    *trace
        .iter()
        .find(|s| s.t >= t)
        .unwrap_or_else(|| trace.last().unwrap())
}

fn num(v: &serde_json::Value, path: &[&str]) -> f64 {
    let mut x = v;
    for p in path {
        x = &x[*p];
    }
    x.as_f64()
        .unwrap_or_else(|| panic!("{} missing in {v}", path.join(".")))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn mavsdk_arms_enters_offboard_and_flies_attitude_rates() {
    let Some(py) = python() else { return };
    // The settings the script flies with (its defaults, passed explicitly).
    let (climb_thrust, climb_secs, hover, pitch_rate_deg, pulse_secs) = (0.9, 1.5, 0.79, 20.0, 0.5);

    // A free UDP port for MAVSDK's `udpin`: bound on port 0, then released.
    let port = std::net::UdpSocket::bind("0.0.0.0:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let mut child = Command::new(&py)
        .arg(repo().join("scripts/mavsdk_fly.py"))
        .args(["--connect", &format!("udpin://0.0.0.0:{port}")])
        .args(["--climb-thrust", &climb_thrust.to_string()])
        .args(["--climb-time", &climb_secs.to_string()])
        .args(["--hover", &hover.to_string()])
        .args(["--pitch-rate", &pitch_rate_deg.to_string()])
        .args(["--pulse-time", &pulse_secs.to_string()])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start python");
    let stderr = child.stderr.take().unwrap();
    let mut stdout = child.stdout.take().unwrap();
    let mut child = Reap(child);
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    let err_reader = std::thread::spawn(move || {
        let mut all = String::new();
        for line in BufReader::new(stderr).lines() {
            let Ok(line) = line else { break };
            if line.trim() == "READY" {
                let _ = ready_tx.send(());
            }
            all.push_str(&line);
            all.push('\n');
        }
        all
    });
    let out_reader = std::thread::spawn(move || {
        let mut s = String::new();
        let _ = stdout.read_to_string(&mut s);
        s
    });
    // MAVSDK is listening once the script says READY (python start-up takes ~1 s).
    let ready = tokio::task::spawn_blocking(move || ready_rx.recv_timeout(Duration::from_secs(20)))
        .await
        .unwrap();
    if ready.is_err() {
        let _ = child.0.kill();
        panic!(
            "mavsdk_fly.py never opened its connection; stderr:\n{}",
            err_reader.join().unwrap()
        );
    }

    // The SITL, PX4 personality, disarmed on the ground, sending to MAVSDK.
    let cfg = SitlConfig::default();
    let (trace_tx, mut trace_rx) = tokio::sync::mpsc::unbounded_channel();
    let opts = ServerOptions {
        link: format!("udpout:127.0.0.1:{port}"),
        trace: Some(trace_tx),
        ..ServerOptions::default()
    };
    let server = Server::bind(cfg.clone(), opts).await.unwrap();
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let sitl = tokio::spawn(server.run(async {
        let _ = stop_rx.await;
    }));

    // The script bounds each step itself (≤ 8 s connect, ≤ 4 s per state change); this is
    // the backstop.
    let deadline = Instant::now() + Duration::from_secs(40);
    let mut trace: Vec<Snapshot> = Vec::new();
    let status = loop {
        while let Ok(s) = trace_rx.try_recv() {
            trace.push(s);
        }
        if let Some(st) = child.0.try_wait().unwrap() {
            break st;
        }
        if Instant::now() > deadline {
            let _ = child.0.kill();
            panic!(
                "mavsdk_fly.py still running after 40 s; stderr:\n{}",
                err_reader.join().unwrap()
            );
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    };
    let _ = stop_tx.send(());
    sitl.await.unwrap().unwrap();
    while let Ok(s) = trace_rx.try_recv() {
        trace.push(s);
    }
    let stdout = out_reader.join().unwrap();
    let stderr = err_reader.join().unwrap();
    let line = stdout.lines().last().unwrap_or_default();
    let r: serde_json::Value = serde_json::from_str(line)
        .unwrap_or_else(|e| panic!("no JSON from mavsdk_fly.py ({e}): {stdout}\n{stderr}"));
    assert!(
        status.success() && r["ok"] == true,
        "MAVSDK flight failed: {r}\nstderr:\n{stderr}"
    );
    eprintln!("MAVSDK: {r}");

    // --- What MAVSDK saw ---------------------------------------------------------------
    assert_eq!(r["system_id"], 1, "{r}");
    assert_eq!(r["autopilot"], "PX4", "{r}");
    assert_eq!(r["initial"]["mode"], "POSCTL", "{r}");
    assert_eq!(r["initial"]["armed"], false, "{r}");
    assert_eq!(r["armed_by_us"], true, "{r}");
    assert_eq!(r["on_ground"], true, "{r}");
    assert_eq!(r["offboard_active"], true, "{r}");
    assert_eq!(r["final_mode"], "HOLD", "{r}");
    // LOCAL_POSITION_NED at 30 Hz and ATTITUDE at 50 Hz over the ≥ 4 s after connecting.
    assert!(num(&r, &["counts", "position_velocity_ned"]) > 100.0, "{r}");
    assert!(num(&r, &["counts", "attitude_euler"]) > 150.0, "{r}");

    // --- What the plant did (truth) ----------------------------------------------------
    assert!(trace.len() > 1000, "{} snapshots", trace.len());
    assert!(!trace[0].armed && trace[0].mode == FlightMode::Position);
    let first_offboard = trace
        .iter()
        .position(|s| s.mode == FlightMode::Offboard)
        .expect("the SITL entered OFFBOARD");
    let armed_at = trace.iter().position(|s| s.armed).expect("the SITL armed");
    assert!(armed_at < first_offboard, "armed before offboard");
    // Before offboard the armed vehicle idles on the ground (MAVSDK's setpoints, streamed
    // outside offboard, are not obeyed).
    for s in &trace[..first_offboard] {
        assert!(
            s.state.r.z > -0.02,
            "left the ground before offboard at t={}",
            s.t
        );
    }
    let last = trace.last().unwrap();
    assert_eq!(last.mode, FlightMode::Hold, "offboard.stop() → PX4 Hold");
    assert!(last.armed);
    // Every MAVSDK setpoint had a type_mask and fields we accept, and MAVSDK kept streaming
    // them at its 20 Hz through the whole offboard phase.
    let c = last.counters;
    assert_eq!(c.rejected_setpoint, 0, "{c:?}");
    let t_offboard = trace
        .iter()
        .filter(|s| s.mode == FlightMode::Offboard)
        .map(|s| s.t)
        .fold(f64::NEG_INFINITY, f64::max)
        - trace[first_offboard].t;
    assert!(
        c.setpoints_obeyed as f64 > 0.8 * 20.0 * t_offboard,
        "{} setpoints obeyed in {t_offboard:.2} s of offboard: {c:?}",
        c.setpoints_obeyed
    );

    // Climb: the plant saw thrust = climb_thrust × f_max (MAVSDK's thrust_value is PX4's
    // normalised thrust). Bounds for the window's duration T from the vertical dynamics,
    // level (zero rates): at most the vehicle alone accelerating, a ≤ F/m_F − g (the cable
    // only pulls down); at least the whole system lifted from the start, a ≥ F/(m_F+m_L) − g,
    // less 20 % for the load's drag and the inelastic jerk when the cable goes taut.
    let f_climb = cfg.autopilot.thrust.thrust_n(climb_thrust);
    let (c0, c1) = window(&trace, |s| {
        s.mode == FlightMode::Offboard && (s.cmd[3] - f_climb).abs() < 1e-3
    })
    .expect("the climb thrust reached the plant");
    let t_climb = c1.t - c0.t;
    assert!(
        (t_climb - climb_secs).abs() < 0.25,
        "climb commanded for {t_climb:.3} s, MAVSDK asked {climb_secs} s"
    );
    let p = &cfg.params;
    let (g, m_f, m_all) = (p.g, p.m_f, p.m_f + p.m_l);
    let dh = -(c1.state.r.z - c0.state.r.z);
    let lo = 0.8 * 0.5 * (f_climb / m_all - g) * t_climb * t_climb;
    let hi = 0.5 * (f_climb / m_f - g) * t_climb * t_climb + 0.02;
    assert!(
        c0.state.r.z > -0.02,
        "climb starts on the ground: z = {}",
        c0.state.r.z
    );
    assert!(
        dh > lo && dh < hi && dh > 0.2,
        "true climb {dh:.3} m in {t_climb:.3} s at {f_climb:.2} N, expected ({lo:.3}, {hi:.3})"
    );
    // The load left the ground with the vehicle.
    assert!(
        c1.state.r_load.z < -0.05,
        "load still on the ground: {}",
        c1.state.r_load.z
    );
    // MAVSDK's height gain (read ~0.1 s after the climb ended) agrees with the truth; the
    // slack below allows ~0.15 s of telemetry staleness at the ~3 m/s climb rate.
    let dh_mavsdk = num(&r, &["climb", "dh_m"]);
    let h_max = trace
        .iter()
        .map(|s| -s.state.r.z)
        .fold(f64::NEG_INFINITY, f64::max);
    assert!(
        dh_mavsdk > dh - 0.5 && dh_mavsdk < h_max + 0.05,
        "MAVSDK saw a climb of {dh_mavsdk:.3} m; truth {dh:.3} m in the window, peak {h_max:.3} m"
    );
    // Hover thrust after the climb reached the plant too.
    let f_hover = cfg.autopilot.thrust.thrust_n(hover);
    assert!(
        (at(&trace, c1.t + 0.1).cmd[3] - f_hover).abs() < 1e-3,
        "hover thrust after the climb"
    );

    // Pitch pulse: the plant saw q = pitch_rate (MAVSDK's deg/s → rad/s), and, level with
    // p = r = 0, θ̇ = q: the pitch change equals q × the window (the first-order rate lag
    // delays but does not lose any of it).
    let q_cmd = f64::to_radians(pitch_rate_deg);
    let (q0, q1) = window(&trace, |s| {
        s.mode == FlightMode::Offboard && s.cmd[1] > 0.5 * q_cmd
    })
    .expect("the pitch-rate pulse reached the plant");
    assert!(
        (q0.cmd[1] - q_cmd).abs() < 1e-4,
        "pitch rate {} rad/s",
        q0.cmd[1]
    );
    let t_pulse = q1.t - q0.t;
    // 3 τ after the pulse (rate lag τ = 0.02 s), or the last offboard sample before that:
    // the script waits 0.1 s of its own wall time before offboard.stop(), after which Hold
    // levels the vehicle, and on a loaded machine the pulse's last setpoints reached the
    // plant late enough that Hold came 3 τ after them (ci-main61). Whatever of the lag is
    // left at the pulse's end (q·τ = 0.007 rad at most) is within the bound below.
    let t_settle = q1.t + 3.0 * cfg.plant.rate_time_constant.max(0.01);
    let settled = *trace
        .iter()
        .rev()
        .find(|s| s.t >= q1.t && s.t <= t_settle && s.mode == FlightMode::Offboard)
        .expect("in offboard at the pulse's end");
    let dtheta = settled.state.euler.y - q0.state.euler.y;
    assert!(
        (dtheta - q_cmd * t_pulse).abs() < 0.01,
        "true pitch change {:.2}° in {t_pulse:.3} s at {pitch_rate_deg}°/s",
        dtheta.to_degrees()
    );
    assert!(
        (dtheta.to_degrees() - pitch_rate_deg * pulse_secs).abs() < 3.0,
        "pitch change {:.2}°",
        dtheta.to_degrees()
    );
    // Roll and yaw untouched until offboard ended.
    for s in trace.iter().filter(|s| s.mode == FlightMode::Offboard) {
        assert!(
            s.state.euler.x.abs() < 1e-3 && s.state.euler.z.abs() < 1e-3,
            "roll {} yaw {} at t={}",
            s.state.euler.x,
            s.state.euler.z,
            s.t
        );
    }
    eprintln!(
        "truth: climb {dh:.3} m in {t_climb:.3} s (bounds {lo:.3}..{hi:.3}), pitch {:.2}° in {t_pulse:.3} s, {} setpoints obeyed",
        dtheta.to_degrees(),
        c.setpoints_obeyed
    );
    // MAVSDK's attitude_euler (ATTITUDE, degrees) saw the same pitch change (read 0.1 s
    // after the pulse, while the pitch holds; 1.5° = 75 ms of pulse).
    let dp_mavsdk = num(&r, &["pitch", "dp_deg"]);
    assert!(
        (dp_mavsdk - dtheta.to_degrees()).abs() < 1.5,
        "MAVSDK saw {dp_mavsdk:.2}°, truth {:.2}°",
        dtheta.to_degrees()
    );
}
