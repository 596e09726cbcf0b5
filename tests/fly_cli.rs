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
        err.contains("--autopilot betaflight: expected px4 or ardupilot"),
        "{err}"
    );
}

#[test]
fn fly_refuses_a_bad_fly_section() {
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
