//! The command line as a user runs it: output format, keys, and error messages.

use std::process::Command;

fn slung(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_slung"))
        .args(args)
        .output()
        .expect("run slung")
}

const SIM_KEYS: [&str; 16] = [
    "controller",
    "duration_s",
    "mean_abs_x_err_vehicle_mm",
    "mean_abs_x_err_load_mm",
    "lag_vehicle_s",
    "lag_load_s",
    "max_roll_deg",
    "max_pitch_deg",
    "max_swing_deg",
    "constraint_violations",
    "solve_ms_median",
    "solve_ms_p99",
    "solve_ms_max",
    "deadline_misses",
    "wall_s",
    "solver",
];

#[test]
fn sim_json_prints_one_line_with_the_documented_keys() {
    let out = slung(&["sim", "--controller", "lqr", "--json"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8(out.stdout).unwrap();
    assert_eq!(stdout.lines().count(), 1, "stdout: {stdout}");
    let v: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    for k in SIM_KEYS {
        assert!(v.get(k).is_some(), "missing key {k} in {v}");
    }
    assert_eq!(v["controller"], "lqr");
    assert!((v["duration_s"].as_f64().unwrap() - 35.0).abs() < 1e-6);
    // The whole 35 s run takes well under its simulated duration.
    assert!(v["wall_s"].as_f64().unwrap() < 3.5, "{v}");
}

#[test]
fn sim_writes_csv_and_figures() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path().to_str().unwrap();
    let out = slung(&["sim", "--duration", "10", "--out", d]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.contains("mean |x - x*|"), "{text}");
    for f in [
        "trajectory.csv",
        "ground_track.svg",
        "ground_track.png",
        "x_of_t.svg",
        "x_of_t.png",
    ] {
        let p = dir.path().join(f);
        assert!(
            p.metadata().map(|m| m.len() > 500).unwrap_or(false),
            "{f} missing or empty"
        );
    }
    let csv = std::fs::read_to_string(dir.path().join("trajectory.csv")).unwrap();
    let mut lines = csv.lines();
    assert!(lines
        .next()
        .unwrap()
        .starts_with("t,x,y,z,u,v,w,phi,theta,psi,x_l,y_l,u_l,v_l"));
    assert_eq!(lines.count(), 800);
    let png = std::fs::read(dir.path().join("x_of_t.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
}

#[test]
fn bad_config_and_trajectory_are_reported_by_name() {
    crate::common::yield_to_real_time();
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("bad.toml");
    std::fs::write(&cfg, "[limits]\nthrust_max = 9.0\n").unwrap();
    let out = slung(&["sim", "--json", "--config", cfg.to_str().unwrap()]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("limits.thrust_max"), "{err}");
    let csv = dir.path().join("t.csv");
    std::fs::write(&csv, "t,x,y,z\n0,0,0,-1\n1,0,zero,-1\n").unwrap();
    let out = slung(&["sim", "--json", "--trajectory", csv.to_str().unwrap()]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("t.csv:3: column 3 `zero` is not a number"),
        "{err}"
    );
}

#[test]
fn csv_trajectory_is_flown() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("line.csv");
    std::fs::write(&csv, "t,x,y,z\n0,0,0,-1.5\n5,1,0,-1.5\n").unwrap();
    let out = slung(&[
        "sim",
        "--json",
        "--duration",
        "20",
        "--trajectory",
        csv.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["constraint_violations"], 0);
    // After 15 s at the end point the LQR has settled: mean error well below the 1 m step.
    assert!(v["mean_abs_x_err_load_mm"].as_f64().unwrap() < 300.0, "{v}");
}

#[test]
fn control_prints_the_documented_keys() {
    crate::common::yield_to_real_time();
    for controller in ["lqr", "mpc"] {
        let out = slung(&[
            "control",
            "--controller",
            controller,
            "--state",
            "0.1,0,-1.5,0,0,0,0,0,0,0.1,0,0,0",
            "--time",
            "0",
        ]);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let stdout = String::from_utf8(out.stdout).unwrap();
        assert_eq!(stdout.lines().count(), 1);
        let v: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
        for k in [
            "p",
            "q",
            "r",
            "thrust_n",
            "status",
            "iterations",
            "solve_ms",
        ] {
            assert!(v.get(k).is_some(), "missing {k} in {v}");
        }
        // 10 cm north of the reference: pitch nose-up (positive q, FRD) to tilt the thrust
        // vector south, at about hover thrust.
        assert!(v["q"].as_f64().unwrap() > 0.0, "{v}");
        let thrust = v["thrust_n"].as_f64().unwrap();
        assert!((thrust - 11.0853).abs() < 1.0, "{v}");
    }
    let out = slung(&["control", "--controller", "mpc", "--state", "0,0,-1.5"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--state needs 13"));
    let out = slung(&["sim", "--controller", "mpc", "--solver", "osqp", "--json"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--solver osqp: unknown QP solver"));
}

/// `slung identify` on a recorded flight: one JSON line with every parameter's value,
/// standard error, interval and identifiability; identified.toml and the four fit figures
/// under --out; identified.toml layers over the default config. A missing file is an
/// error naming it.
#[test]
fn identify_writes_the_fragment_and_the_figures_and_prints_json() {
    crate::common::yield_to_real_time();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("id");
    let o = slung(&[
        "identify",
        "tests/data/flight.tlog",
        "--out",
        out.to_str().unwrap(),
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stdout = String::from_utf8(o.stdout).unwrap();
    assert_eq!(stdout.lines().count(), 1, "{stdout}");
    let j: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    for key in [
        "m_f",
        "m_l",
        "cable_length",
        "drag_area",
        "rate_tau",
        "latency",
    ] {
        let e = &j[key];
        for field in [
            "value",
            "std_error",
            "ci95",
            "unit",
            "identifiable",
            "reason",
        ] {
            assert!(e.get(field).is_some(), "{key}.{field} in {e}");
        }
    }
    assert!(j["thrust"]["gain_n"]["identifiable"].as_bool().unwrap());
    // This flight (figure-eight) reaches 0.8 m/s: the drag is named as not identifiable.
    assert!(!j["drag_area"]["identifiable"].as_bool().unwrap());
    for f in ["rates", "cable", "thrust", "drag", "swing"] {
        for ext in ["png", "svg"] {
            let p = out.join(format!("identify_{f}.{ext}"));
            assert!(p.metadata().unwrap().len() > 1000, "{}", p.display());
        }
    }
    let toml = std::fs::read_to_string(out.join("identified.toml")).unwrap();
    let cfg = slung::config::Config::from_toml_str(&toml, "identified.toml").unwrap();
    let l = j["cable_length"]["value"].as_f64().unwrap();
    assert!((cfg.model.cable_length - l).abs() < 1e-4 && (l - 1.0).abs() < 0.01);

    let o = slung(&["identify", "no-such.tlog"]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("cannot read no-such.tlog"), "{err}");
}

/// `slung sim --tlog` writes an identification flight that `slung identify` reads: 60 s of
/// sysid on a plant whose cable is 1.15 m, rate loop 0.05 s, latency 0.02 s and thrust 15 %
/// weak (`[sim.plant]`, `[sim]`, `[sim.thrust]`), the config believing 1.0 m, none, none and
/// 20 N; identify finds the plant's. The --json line stays alone on stdout; an unwritable
/// --tlog is an error naming the file, before anything is flown.
#[test]
fn sim_writes_a_tlog_that_identify_reads() {
    crate::common::yield_to_real_time();
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("plant.toml");
    std::fs::write(
        &cfg,
        "[fly.thrust]\nmax_thrust_n = 20.0\n[limits]\nthrust_max = 18.0\n\
         [mocap]\nposition_sigma = 0.001\n[hover]\nposition = [0.0, 0.0, -2.0]\n\
         [estimator]\ncable_tolerance = 0.3\n\
         [sim]\nthrust_factor = 0.85\nrate_time_constant_s = 0.05\ncommand_latency_s = 0.02\n\
         [sim.offset_free]\nenabled = true\n[sim.thrust]\nmax_thrust_n = 20.0\n\
         [sim.plant]\ncable_length = 1.15\n",
    )
    .unwrap();
    let tlog = dir.path().join("sysid.tlog");
    let (cfg, tlog) = (cfg.to_str().unwrap(), tlog.to_str().unwrap());
    let o = slung(&[
        "sim",
        "--controller",
        "mpc",
        "--trajectory",
        "sysid",
        "--duration",
        "60",
        "--sensors",
        "mocap",
        "--config",
        cfg,
        "--tlog",
        tlog,
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(String::from_utf8(o.stdout).unwrap().lines().count(), 1);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains(&format!("wrote {tlog} (")) && err.contains(" records)"),
        "{err}"
    );
    let o = slung(&["identify", tlog, "--config", cfg, "--json"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let value = |k: &str| j[k]["value"].as_f64().unwrap();
    assert!((value("cable_length") - 1.15).abs() < 1e-3, "{j}");
    assert!((value("rate_tau") - 0.05).abs() < 0.005, "{j}");
    assert!((value("latency") - 0.02).abs() < 0.005, "{j}");
    let gain = j["thrust"]["gain_n"]["value"].as_f64().unwrap();
    assert!((gain - 17.0).abs() < 0.05 * 17.0, "{j}");

    let bad = dir.path().join("no-such-dir").join("x.tlog");
    let o = slung(&["sim", "--duration", "1", "--tlog", bad.to_str().unwrap()]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains(&format!("cannot write {}", bad.display())),
        "{err}"
    );
}
