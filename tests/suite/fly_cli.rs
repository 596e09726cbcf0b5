//! `slung fly` and `slung demo` on the command line: bad options and bad config files are
//! refused with a message that names what was wrong, before any socket is opened.

use std::process::Command;

fn slung(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_slung"))
        .args(args)
        .output()
        .expect("run slung");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn fly_refuses_bad_options_in_words() {
    crate::common::yield_to_real_time();
    let (ok, _, err) = slung(&["fly", "--duration", "0"]);
    assert!(!ok);
    assert!(
        err.contains("--duration 0: must be within (0, 3600] s"),
        "{err}"
    );
    let (ok, _, err) = slung(&["fly", "--solver", "nope", "--controller", "mpc"]);
    assert!(!ok);
    assert!(err.contains("--solver nope: unknown QP solver"), "{err}");
    let (ok, _, err) = slung(&["fly", "--trajectory", "/nonexistent/path.csv"]);
    assert!(!ok);
    assert!(err.contains("/nonexistent/path.csv"), "{err}");
    let (ok, _, err) = slung(&["fly", "--connect", "bogus:1.2.3.4"]);
    assert!(!ok);
    assert!(err.contains("bogus"), "{err}");
    let (ok, _, err) = slung(&["demo", "--autopilot", "betaflight"]);
    assert!(!ok);
    assert!(
        err.contains("invalid value 'betaflight' for '--autopilot")
            && err.contains("px4, ardupilot"),
        "{err}"
    );
}

#[test]
fn fly_refuses_a_bad_fly_section() {
    crate::common::yield_to_real_time();
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("bad.toml");
    std::fs::write(&p, "[fly]\nsidestep_m = [0.1, 0.0]\n").unwrap();
    let (ok, _, err) = slung(&["fly", "--config", p.to_str().unwrap()]);
    assert!(!ok);
    assert!(err.contains("fly.sidestep_m"), "{err}");
    assert!(err.contains("l/2"), "{err}");
    std::fs::write(&p, "[fly.session]\nmax_tries = 0\n").unwrap();
    let (ok, _, err) = slung(&["fly", "--config", p.to_str().unwrap()]);
    assert!(!ok);
    assert!(err.contains("fly.session.max_tries"), "{err}");
    std::fs::write(&p, "[fly]\nramp_speed = 1\n").unwrap();
    let (ok, _, err) = slung(&["fly", "--config", p.to_str().unwrap()]);
    assert!(!ok);
    assert!(err.contains("ramp_speed"), "{err}");
}

/// `slung demo --lockstep --json` flies the whole sequence against the built-in SITL and
/// prints one line of JSON with the same metrics keys as `slung sim --json`, measured on the
/// figure-eight (about 30 s of plant time, a few seconds of wall time in lockstep).
#[test]
fn demo_json_has_the_sim_metrics_keys() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("demo");
    let (ok, stdout, err) = slung(&[
        "demo",
        "--lockstep",
        "--duration",
        "8",
        "--json",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    let demo: serde_json::Value = serde_json::from_str(stdout.trim()).expect("one JSON line");
    let (ok, stdout, err) = slung(&["sim", "--duration", "2", "--json"]);
    assert!(ok, "{err}");
    let sim: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    let keys = |v: &serde_json::Value| {
        v.as_object()
            .unwrap()
            .keys()
            .cloned()
            .collect::<std::collections::BTreeSet<_>>()
    };
    assert!(keys(&sim).is_subset(&keys(&demo)), "{demo}");
    for f in [
        "flight.tlog",
        "trajectory.csv",
        "ground_track.svg",
        "x_of_t.png",
    ] {
        assert!(out.join(f).exists(), "{f} written");
    }
}
