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
//! The SITL runs at twice real time (`--speedup 2`; `SLUNG_ARDUPILOT_SPEED` sets it) and
//! slung flies on its clock (`[fly] clock = "vehicle"`); every figure below is in SITL time.
//!
//! What it flies, on one SITL, one flight after the other (about 2 minutes of wall time):
//! 1. three full sequences in a row (take-off with the resting load, trajectory, lower to
//!    touchdown, side-step, land, disarm), the first with a 20 s hover, the third with the
//!    35 s figure-eight: no failsafe; the hover within 10 mm of the reference for the
//!    vehicle and the load (the SITL's truth, not slung's estimate), and the telemetry
//!    rates slung asked for; the figure-eight within the paper's 34.6 mm for both, with no
//!    tilt beyond Table 1 around a phase change;
//! 2. slung killed (SIGKILL) in a hover: ArduCopter's GUID_TIMEOUT hold keeps the altitude
//!    within 0.3 m, and a restarted slung lands it below 1 m/s;
//! 3. Ctrl-C 3.5 s into a figure-eight: slung stops along the path and hands over to
//!    BRAKE, which holds the altitude within 0.3 m for 5 s, and a restarted slung lands it
//!    below 1 m/s.
//!
//! Four more, ignored (see each for why), each on a fresh SITL:
//! `killed_slung_guid_timeout_holds_on_arducopter` (2. alone),
//! `ctrl_c_stops_then_brake_holds_on_arducopter` (a fresh SITL, figure-eight and hover),
//! `a_load_dropout_holds_in_brake_on_arducopter` (the stale-mocap failsafe's BRAKE, at
//! speed) and `slung_hovers_on_arducopters_own_ekf` (`vehicle_source = "autopilot"`).

use crate::common;
use crate::common::firmware::*;

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

/// The firmware folder, or `None` (SKIPPED) when the variable is unset outside CI.
fn firmware() -> Option<PathBuf> {
    firmware_dir(
        "SLUNG_ARDUPILOT_DIR",
        "arducopter",
        "the folder of an ArduCopter SITL build: see the README's ArduPilot section",
    )
}

/// How fast the SITL runs (its `--speedup`): `SLUNG_ARDUPILOT_SPEED`, default 2. At any
/// speed but 1, slung flies on the vehicle's clock (`[fly] clock = "vehicle"`: ArduCopter's
/// ATTITUDE time), as it must against a SITL that runs faster than real time; every figure
/// below is in SITL time.
fn speed() -> f64 {
    speed_from_env("SLUNG_ARDUPILOT_SPEED", "a speedup")
}

/// The wall time that `secs` of SITL time take (nominally: a busy SITL runs slower).
fn wall(secs: f64) -> Duration {
    Duration::from_secs_f64(secs / speed())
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
            // The hover throttle slung's engage warning names (the configured masses on
            // `[fly.thrust]`): ArduCopter's own holds (GUID_TIMEOUT's, BRAKE, LAND) start
            // from it; with copter.parm's 0.39 a killed slung's hold sank 0.56 m.
            .args(["--param", "MOT_THST_HOVER=0.448"])
            // No input shaping of slung's body rates (fly warns otherwise): at ArduCopter's
            // default 110000 cdeg/s² the pitch rate ramped at 17-19 rad/s², the largest tilt
            // around the figure-eight's change to hover was 18.8-20.4° (4 runs), and in a
            // fifth the pitch went into a 1.8 Hz oscillation of ±0.5 rad that ended in the
            // lost-load-track failsafe; with 0, 13.6-19.6° (9 runs), no oscillation.
            .args(["--param", "ATC_ACCEL_R_MAX=0"])
            .args(["--param", "ATC_ACCEL_P_MAX=0"])
            .args(["--speedup", &speed().to_string()])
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

    /// SITL times [s] at which the autopilot (system 1) entered `mode`. The harness logs
    /// each mode change on its own (wall) clock; it is mapped to SITL time through the
    /// vehicle sample logged nearest to it, which carries both. Not through one offset for
    /// the whole log: the SITL's clock drifts from the wall's (it ran 1–5 % slow on a busy
    /// machine here), seconds over a test of several flights.
    fn mode_entered(&self, mode: u64) -> Vec<f64> {
        let text = std::fs::read_to_string(&self.log).unwrap();
        let recs: Vec<serde_json::Value> = text
            .lines()
            .filter_map(|l| serde_json::from_str(l).ok())
            .collect();
        // (wall time, wall − SITL) of every vehicle sample, in log order (wall time rising).
        let veh: Vec<(f64, f64)> = recs
            .iter()
            .filter(|v| v["k"] == "veh")
            .filter_map(|v| Some((v["t"].as_f64()?, v["t"].as_f64()? - v["tb"].as_f64()?)))
            .collect();
        if veh.is_empty() {
            return Vec::new();
        }
        let first = veh.iter().map(|x| x.1).fold(f64::INFINITY, f64::min);
        let last = veh.iter().map(|x| x.1).fold(f64::NEG_INFINITY, f64::max);
        eprintln!(
            "harness clock: wall − SITL time spans {:.3} s over the log ({:.0} s of wall time)",
            last - first,
            veh[veh.len() - 1].0 - veh[0].0
        );
        recs.iter()
            .filter(|v| v["k"] == "hb" && v["sys"] == 1 && v["mode"].as_u64() == Some(mode))
            .filter_map(|v| {
                let t = v["t"].as_f64()?;
                let i = veh.partition_point(|x| x.0 < t).min(veh.len() - 1);
                // The nearer of the samples either side; the offset's smaller (the less
                // delayed) of the two.
                let j = i.saturating_sub(1);
                Some(t - veh[i].1.min(veh[j].1))
            })
            .collect()
    }

    /// The truth samples logged so far: (SITL time [s], body, NED position [m]).
    fn truth(&self) -> Vec<(f64, Body, [f64; 3])> {
        truth(&self.log)
    }
}

impl Drop for Harness {
    fn drop(&mut self) {
        stop_harness(&mut self.child);
    }
}

/// The hover's errors against the SITL's truth over the last `secs` of `f`'s track phase
/// (a hover at `HOVER_REF`, the load 1 m below), printed as "hover on {what}": mean
/// |x − x*| and mean 3D distance [m] of the vehicle and the load, and their sample counts.
struct HoverErrors {
    vx: f64,
    v3: f64,
    nv: usize,
    lx: f64,
    l3: f64,
    nl: usize,
}

/// The hover reference of these tests, NED [m].
const HOVER_REF: [f64; 3] = [0.0, 0.0, -1.5];

fn hover_errors(f: &Flight, h: &Harness, secs: f64, what: &str) -> HoverErrors {
    let (_, b) = f.phase_window("track").unwrap();
    let (t0, t1) = (b - secs - f.offset, b - f.offset);
    let truth = h.truth();
    let (vx, v3, nv) = hover_error(&truth, Body::Vehicle, HOVER_REF, t0, t1);
    let load_ref = [HOVER_REF[0], HOVER_REF[1], HOVER_REF[2] + 1.0];
    let (lx, l3, nl) = hover_error(&truth, Body::Load, load_ref, t0, t1);
    eprintln!(
        "hover on {what} (truth, {secs} s): mean |x - x*| vehicle {:.1} mm, load {:.1} mm; \
         mean 3D distance vehicle {:.1} mm, load {:.1} mm ({nv} / {nl} samples)",
        vx * 1e3,
        lx * 1e3,
        v3 * 1e3,
        l3 * 1e3
    );
    HoverErrors {
        vx,
        v3,
        nv,
        lx,
        l3,
        nl,
    }
}

/// The firmware and pymavlink (None: SKIPPED), a scratch folder with the test's configs
/// (`ardupilot.toml`: mocap; `autopilot.toml`: the vehicle from ArduCopter's EKF3), and a
/// started, EKF-ready SITL with its two ports.
fn setup() -> Option<(
    std::sync::MutexGuard<'static, ()>,
    tempfile::TempDir,
    Harness,
    u16,
    u16,
)> {
    // One SITL at a time (fixed ports), also when both tests run.
    static ONE_SITL: std::sync::Mutex<()> = std::sync::Mutex::new(());
    let one = ONE_SITL.lock().unwrap_or_else(|e| e.into_inner());
    let fw = firmware()?;
    let py = common::python_with("import pymavlink", "pymavlink")?;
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
    // The model: ArduPilot's payload drag (SIM_SlungPayload.cpp: C_D = SIM_SLUP_DRAG = 1.0 on
    // 0.07 m², ρ = 1.225 kg/m³; slung's default is Table 3's 1.2 on 0.0142 m²), and the
    // frame's linear drag, c_F = 0.35 kg/s, fitted to a figure-eight flown here (the
    // horizontal momentum balance of vehicle plus load, m a − f_T R z_F = −c_F ṙ − k_L |ṙ_L| ṙ_L,
    // least squares over 33 s: c_F 0.35–0.41 kg/s over two flights). Without them the
    // figure-eight tracked 44 / 41 mm (vehicle / load), lagging by 65 ms; with them 26 / 18.
    // The disturbance observer (fly's default) estimates from velocity differences, so its
    // noise grows with the position noise: at this mocap's σ (4 × an optical one's) its
    // time constant is 4 × the default's 0.5 s (at 0.5 s the 20 s hover's mean 3D distance
    // was 10–12 mm against 2–5 mm with the z integrator; the estimate's mean was 0 within
    // 0.02 m/s², its spread 0.06–0.09 m/s²).
    let common = "[fly.thrust]\ncurve = \"linear\"\nmax_thrust_n = 24.74\n\n\
                  [fly.offset_free]\ntime_constant_s = 2.0\nload = false\n\n\
                  [estimator]\nposition_sigma = 0.004\ngate_floor = 0.05\n\n\
                  [model]\nvehicle_drag = 0.35\nload_area = 0.07\n\
                  load_drag_coefficient = 1.0\nair_density = 1.225\n";
    let clock = if speed() == 1.0 {
        ""
    } else {
        "clock = \"vehicle\"\n"
    };
    std::fs::write(
        dir.path().join("ardupilot.toml"),
        format!("[fly]\n{clock}\n{common}"),
    )
    .unwrap();
    // The vehicle from ArduCopter's own EKF3 (LOCAL_POSITION_NED + ATTITUDE, on the SITL's
    // GPS); the load still from the test's mocap (the SITL's truth).
    std::fs::write(
        dir.path().join("autopilot.toml"),
        format!("[fly]\n{clock}vehicle_source = \"autopilot\"\n\n{common}"),
    )
    .unwrap();
    // The load from the payload's own telemetry (its GLOBAL_POSITION_INT from system 2,
    // SIM_SLUP_SYSID, through ArduCopter's routing; `[fly] payload_system_id` = 2 is the
    // default), fused with the model-based observer; the vehicle still from the test's mocap.
    std::fs::write(
        dir.path().join("payload.toml"),
        format!(
            "[fly]\n{clock}\n{}",
            common.replace("[estimator]\n", "[estimator]\nload_source = \"payload\"\n")
        ),
    )
    .unwrap();
    // The same, with ArduCopter's accelerometer fused as well (SCALED_IMU, asked for at
    // 50 Hz).
    std::fs::write(
        dir.path().join("payload_imu.toml"),
        format!(
            "[fly]\n{clock}\n{}",
            common.replace(
                "[estimator]\n",
                "[estimator]\nload_source = \"payload\"\naccel_sigma = 0.3\n"
            )
        ),
    )
    .unwrap();
    // What a new user knows of this vehicle: the masses (a scale), the cable (a tape) and
    // the hover thrust; not the frame's drag, the payload's, or the rate loop: slung's
    // defaults for those (Table 3: no vehicle drag, C_D 1.2 on 0.0142 m²).
    let nominal = "[fly.thrust]\ncurve = \"linear\"\nmax_thrust_n = 24.74\n\n\
                   [fly.offset_free]\ntime_constant_s = 2.0\nload = false\n\n\
                   [estimator]\nposition_sigma = 0.004\ngate_floor = 0.05\n";
    std::fs::write(
        dir.path().join("nominal.toml"),
        format!("[fly]\n{clock}\n{nominal}"),
    )
    .unwrap();
    let (port, mocap) = (free_udp_port(), free_udp_port());
    let h = Harness::start(&py, &fw, dir.path(), port, mocap);
    Some((one, dir, h, port, mocap))
}

/// Issue 14's "a vehicle that no one here modelled": 60 s of `--trajectory sysid` on
/// ArduCopter with the nominal config (`nominal.toml`: masses, cable and hover thrust
/// only), `slung identify` on its tlog, then the figure-eight with the nominal config and
/// with `--config nominal.toml --config identified.toml`, each against the SITL's truth
/// (reported, not bounded: see the README's ArduPilot section for what it showed). A fresh
/// SITL (about 2 minutes; `--ignored`: `cargo test --release --test system
/// ardupilot_sitl::sysid -- --ignored --nocapture`).
#[test]
#[ignore]
fn sysid_identifies_arducopter_and_flies_the_figure_eight_with_it() {
    let Some((_one, dir, h, port, mocap)) = setup() else {
        return;
    };
    let f = fly(
        dir.path(),
        "sysid",
        "nominal.toml",
        port,
        mocap,
        &["--arm", "--trajectory", "sysid", "--duration", "60"],
        None,
    );
    assert_full_sequence(&f, 1);
    std::thread::sleep(wall(4.0));
    let fragment = identify(dir.path(), "sysid.tlog", "nominal.toml");
    // fly's --config is the helper's (nominal.toml); identified.toml is layered over it.
    figure_eight_before_and_after(&fragment, |k, args| {
        let f = fly(
            dir.path(),
            &format!("figure8_{k}"),
            "nominal.toml",
            port,
            mocap,
            args,
            None,
        );
        assert_full_sequence(&f, k);
        eprintln!("with nominal.toml {:?}:", &args[5..]);
        figure_eight_report("ArduCopter", &f, &h.truth(), false);
        std::thread::sleep(wall(4.0));
    });
}

/// `load_source = "payload"` (issue 15): the full sequence on the payload's own telemetry,
/// ArduPilot's slung payload reporting GLOBAL_POSITION_INT at 10 Hz as system 2 through
/// ArduCopter's routing, converted by slung from ArduCopter's GPS_GLOBAL_ORIGIN and fused
/// with the observer; the vehicle from the test's mocap. The hover's sequence, then the
/// figure-eight's, on a fresh SITL (about 1.5 minutes; `--ignored`, one SITL at a time:
/// `cargo test --release --test system ardupilot_sitl::slung_flies_on -- --ignored
/// --nocapture`).
#[test]
#[ignore]
fn slung_flies_on_arducopters_own_payload_telemetry() {
    let Some((_one, dir, h, port, mocap)) = setup() else {
        return;
    };
    let f = fly(
        dir.path(),
        "payload_hover",
        "payload.toml",
        port,
        mocap,
        &["--arm", "--trajectory", "hover", "--duration", "15"],
        None,
    );
    assert_full_sequence(&f, 1);
    // The last 10 s of the 15 s hover.
    let e = hover_errors(
        &f,
        &h,
        10.0,
        "the payload's own telemetry (load_source = \"payload\")",
    );
    for l in f
        .stdout
        .lines()
        .filter(|l| l.contains("load samples") || l.contains("payload"))
    {
        eprintln!("  {l}");
    }
    assert!(e.nv > 400 && e.nl > 80, "{} {}", e.nv, e.nl);
    assert!(e.vx <= 0.010 && e.lx <= 0.010, "{} {}", e.vx, e.lx);
    // Then the 35 s figure-eight on the same telemetry, within the paper's 34.6 mm for both
    // bodies (the truth), as the CI flight on the test's mocap.
    std::thread::sleep(wall(4.0));
    let f = fly(
        dir.path(),
        "payload_figure8",
        "payload.toml",
        port,
        mocap,
        &["--arm", "--trajectory", "figure8", "--duration", "35"],
        None,
    );
    assert_full_sequence(&f, 2);
    for l in f
        .stdout
        .lines()
        .filter(|l| l.contains("load samples") || l.contains("observer:"))
    {
        eprintln!("  {l}");
    }
    figure_eight_report("ArduCopter", &f, &h.truth(), true);
}

/// The load from ArduCopter's own slung payload's telemetry (SIM_SLUP, 10 Hz), fused with
/// the observer: the 35 s figure-eight without, then with ArduCopter's accelerometer
/// (`accel_sigma` = 0.3 m/s²; fly asks for SCALED_IMU), each against the SITL's truth
/// (reported; the full sequence without a failsafe asserted, and the accelerometer's samples
/// fused in the second). A fresh SITL (about 2.5 minutes; `--ignored`: `cargo test
/// --release --test system ardupilot_sitl::the_payload_on -- --ignored --nocapture`).
#[test]
#[ignore]
fn the_payload_on_arducopter_with_and_without_its_accelerometer() {
    let Some((_one, dir, h, port, mocap)) = setup() else {
        return;
    };
    for (k, (name, config)) in [
        ("payload", "payload.toml"),
        ("payload_imu", "payload_imu.toml"),
    ]
    .into_iter()
    .enumerate()
    {
        if k > 0 {
            std::thread::sleep(wall(4.0));
        }
        let f = fly(
            dir.path(),
            name,
            config,
            port,
            mocap,
            &["--arm", "--trajectory", "figure8", "--duration", "35"],
            None,
        );
        assert_full_sequence(&f, k + 1);
        let obs = f
            .stdout
            .lines()
            .find(|l| l.starts_with("observer:"))
            .unwrap_or_else(|| panic!("no observer line: {}", f.stdout))
            .to_string();
        eprintln!("  {name}: {obs}");
        let accel: u64 = obs
            .split(" accelerometer updates")
            .next()
            .and_then(|s| s.rsplit(' ').next())
            .and_then(|n| n.parse().ok())
            .unwrap_or_else(|| panic!("{obs}"));
        if k == 0 {
            assert_eq!(accel, 0, "{obs}");
        } else {
            assert!(accel > 1000, "{obs}");
        }
        figure_eight_report(&format!("ArduCopter ({name})"), &f, &h.truth(), false);
    }
}

/// `vehicle_source = "autopilot"`: a 10 s hover on ArduCopter's EKF3, on a fresh SITL (about
/// 1.5 minutes; `--ignored`, one SITL at a time: `cargo test --release --test system
/// ardupilot_sitl:: -- --ignored`). Not in CI: the vehicle is in the EKF's frame and the
/// load in the truth's, and as the SITL's GPS wanders the two drift apart; after two earlier flights on the same
/// SITL the estimator re-initialised the vehicle 3 and 7 times and the stale-state failsafe
/// fired (twice out of two), while on a fresh SITL it flew (twice out of two: the vehicle
/// 17.7 mm mean |x − x*| from the truth, the load 7.8 mm).
#[test]
#[ignore]
fn slung_hovers_on_arducopters_own_ekf() {
    let Some((_one, dir, h, port, mocap)) = setup() else {
        return;
    };
    let f = fly(
        dir.path(),
        "ekf_hover",
        "autopilot.toml",
        port,
        mocap,
        &["--arm", "--trajectory", "hover", "--duration", "10"],
        None,
    );
    assert_eq!(f.failsafe(), None, "{}", f.stdout);
    assert!(
        f.stdout.contains("session: HandedOver(Land)"),
        "{}",
        f.stdout
    );
    // The last 7 s of the 10 s hover.
    let e = hover_errors(
        &f,
        &h,
        7.0,
        "ArduCopter's EKF3 (vehicle_source = \"autopilot\")",
    );
    assert!(e.nv > 250 && e.nl > 50, "{} {}", e.nv, e.nl);
    // GPS-grade, not mocap-grade: the EKF's own error is in it.
    assert!(e.vx <= 0.05 && e.v3 <= 0.10, "{} {}", e.vx, e.v3);
}

#[test]
fn slung_flies_the_real_arducopter_firmware() {
    let Some((_one, dir, h, port, mocap)) = setup() else {
        return;
    };
    // 1. Three full sequences in a row, no failsafe; the first hovers 20 s, the third flies
    //    the 35 s figure-eight.
    let runs = [
        (1, "ardupilot.toml", "hover", "20"),
        (2, "ardupilot.toml", "hover", "5"),
        (3, "ardupilot.toml", "figure8", "35"),
    ];
    for (k, cfg, trajectory, secs) in runs {
        let f = fly(
            dir.path(),
            &format!("sequence{k}"),
            cfg,
            port,
            mocap,
            &["--arm", "--trajectory", trajectory, "--duration", secs],
            None,
        );
        assert_full_sequence(&f, k);
        if k == 1 {
            let (a, b) = f.phase_window("track").unwrap();
            assert!(b - a > 19.0, "{a} {b}");
            // The last 15 s of the 20 s hover (the first seconds settle the ramp).
            let e = hover_errors(&f, &h, 15.0, "ArduCopter");
            assert!(e.nv > 600 && e.nl > 120, "{} {}", e.nv, e.nl);
            assert!(e.vx <= 0.010 && e.lx <= 0.010, "{} {}", e.vx, e.lx);
            assert!(e.v3 <= 0.010 && e.l3 <= 0.010, "{} {}", e.v3, e.l3);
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
        if trajectory == "figure8" {
            figure_eight_report("ArduCopter", &f, &h.truth(), true);
        }
        // ArduCopter disarms a few seconds after LAND touches down.
        std::thread::sleep(wall(4.0));
    }

    // 2. slung killed in a hover: ArduCopter's GUID_TIMEOUT hold, then a restarted slung
    //    lands it.
    killed_then_relanded(&dir, &h, port, mocap);

    // 3. Ctrl-C 3.5 s into a figure-eight, after all of that: slung stops along the path,
    //    holds and hands over to BRAKE, which holds the altitude; then a restarted slung
    //    lands it.
    ctrl_c(&dir, &h, port, mocap, "figure8", 3.5, 0.4);
    relanded(&dir, &h, port, mocap, "land_after_ctrl_c");
}

/// slung killed (SIGKILL) 3 s into a hover, on a fresh SITL (`--ignored`; the CI flight
/// does the same after its three sequences): see [`killed_then_relanded`].
#[test]
#[ignore]
fn killed_slung_guid_timeout_holds_on_arducopter() {
    let Some((_one, dir, h, port, mocap)) = setup() else {
        return;
    };
    killed_then_relanded(&dir, &h, port, mocap);
}

/// slung killed (SIGKILL) 3 s into a hover: after `GUID_TIMEOUT` (0.5 s) ArduCopter levels
/// and holds altitude where the hover was (within 0.3 m from 1 s to 6 s after the last
/// setpoint); then a restarted slung re-engages the airborne vehicle and lands it, below
/// 1 m/s at contact.
fn killed_then_relanded(dir: &tempfile::TempDir, h: &Harness, port: u16, mocap: u16) {
    let f = fly(
        dir.path(),
        "killed",
        "ardupilot.toml",
        port,
        mocap,
        &["--arm", "--trajectory", "hover", "--duration", "30"],
        Some(Signal {
            sig: "-KILL",
            pid: None,
            phase: Some("track"),
            after: wall(3.0),
        }),
    );
    let end = f.ticks.last().unwrap().0 - f.offset;
    std::thread::sleep(wall(7.0));
    let truth = h.truth();
    let (span, n) = altitude_span(&truth, end + 1.0, end + 6.0);
    let z: Vec<f64> = truth
        .iter()
        .filter(|s| s.1 == Body::Vehicle && s.0 >= end + 1.0 && s.0 <= end + 6.0)
        .map(|s| s.2[2])
        .collect();
    let z_mean = z.iter().sum::<f64>() / z.len().max(1) as f64;
    eprintln!(
        "killed: altitude span from 1 s to 6 s after the last setpoint {span:.4} m at a mean \
         z of {z_mean:.3} m NED ({n} samples)"
    );
    // The last setpoint acts for GUID_TIMEOUT, then ArduCopter's own altitude hold, which
    // starts from MOT_THST_HOVER: with copter.parm's 0.39 it sank up to 0.56 m, with the
    // 0.448 slung names at engage (the harness sets it) it held within a millimetre. The
    // bound is the hold (LOITER without RC descends at 2.3 m/s), in the air where
    // the hover was (1.5 m up), not on the ground.
    assert!(n > 200 && span <= 0.3, "{span} {n}");
    assert!(
        (z_mean + 1.5).abs() < 0.3,
        "held at z = {z_mean} m, not at the hover's -1.5 m"
    );

    // A restarted slung re-engages the airborne vehicle and lands it.
    relanded(dir, h, port, mocap, "land");
}

/// A slung started (`name`) on the airborne vehicle that ArduCopter holds re-engages it,
/// hovers 1 s and lands it without a failsafe, below 1 m/s at contact.
fn relanded(dir: &tempfile::TempDir, h: &Harness, port: u16, mocap: u16, name: &str) {
    let f = fly(
        dir.path(),
        name,
        "ardupilot.toml",
        port,
        mocap,
        &["--arm", "--trajectory", "hover", "--duration", "1"],
        None,
    );
    assert_eq!(f.failsafe(), None, "{}", f.stdout);
    assert!(
        f.stdout.contains("session: HandedOver(Land)"),
        "{}",
        f.stdout
    );
    std::thread::sleep(wall(4.0));
    let truth = h.truth();
    let vz = contact_speed(&truth);
    eprintln!("{name}: vertical speed before contact {vz:.2} m/s (down positive)");
    assert!(vz < 1.0, "{vz}");
}

/// The load's mocap drops out (the harness's SIGUSR1) 3.5 s into the figure-eight: slung's
/// stale-mocap failsafe hands over to BRAKE at speed (no stop: slung has no state to fly
/// on), which holds for `failsafe_hold_s` (3 s), then LAND (about 1.5 minutes,
/// `--ignored`: a fresh SITL of its own, beyond the CI budget).
#[test]
#[ignore]
fn a_load_dropout_holds_in_brake_on_arducopter() {
    let Some((_one, dir, h, port, mocap)) = setup() else {
        return;
    };
    let f = fly(
        dir.path(),
        "dropout",
        "ardupilot.toml",
        port,
        mocap,
        &["--arm", "--trajectory", "figure8", "--duration", "20"],
        Some(Signal {
            sig: "-USR1",
            pid: Some(h.child.id()),
            phase: Some("track"),
            after: wall(3.5),
        }),
    );
    let fs = f.failsafe().unwrap_or_default().to_string();
    assert!(
        fs.starts_with("stale mocap: no load sample"),
        "{}",
        f.stdout
    );
    let (hold_a, hold_b) = f.phase_window("failsafe_hold").expect("a failsafe hold");
    // LAND from about 1.5 m at 0.5 m/s.
    std::thread::sleep(wall(7.0));
    let truth = h.truth();
    let at = hold_trace(&truth, hold_a - f.offset);
    let (span, n) = altitude_span(&truth, hold_a - f.offset, hold_b - f.offset);
    let vz = contact_speed(&truth);
    eprintln!(
        "dropout: stale-mocap failsafe at {:.2} m/s; BRAKE's altitude span over the {:.1} s \
         hold before LAND {span:.3} m ({n} samples); landed at {vz:.2} m/s",
        at.speed,
        hold_b - hold_a
    );
    assert!(at.speed > 0.3, "failsafe at speed: {}", at.speed);
    assert!(n > 100 && span <= 0.3, "{span} {n}");
    assert!(vz < 1.0, "{vz}");
}

/// Ctrl-C `after_s` into the track of `trajectory`: slung stops the vehicle along its path
/// (1 m/s²), holds 1 s, and hands over to BRAKE; the altitude stays within 0.3 m from the
/// Ctrl-C to 5 s after the hand-over, and the vehicle is handed over nearly at rest.
fn ctrl_c(
    dir: &tempfile::TempDir,
    h: &Harness,
    port: u16,
    mocap: u16,
    trajectory: &str,
    after_s: f64,
    min_speed: f64,
) {
    let f = fly(
        dir.path(),
        &format!("ctrl_c_{trajectory}"),
        "ardupilot.toml",
        port,
        mocap,
        &["--arm", "--trajectory", trajectory, "--duration", "30"],
        Some(Signal {
            sig: "-INT",
            pid: None,
            phase: Some("track"),
            after: wall(after_s),
        }),
    );
    assert!(
        f.stdout.contains("session: HandedOver(Hold)"),
        "{}",
        f.stdout
    );
    let (stop_a, stop_b) = f.phase_window("stop").expect("a stop phase");
    let end_by_tlog = f.ticks.last().unwrap().0 - f.offset;
    std::thread::sleep(wall(6.0));
    let truth = h.truth();
    // The hand-over as the autopilot saw it (its switch to BRAKE, in the harness's log), and
    // the Ctrl-C that long before it on fly's clock.
    let end = *h.mode_entered(17).last().expect("BRAKE entered");
    let stop_len = stop_b - stop_a;
    let stop_a = end - (f.ticks.last().unwrap().0 - stop_a);
    eprintln!(
        "hand-over at SITL {end:.2} s (BRAKE entered); fly's tlog maps it to {end_by_tlog:.2} s"
    );
    let at_ctrl_c = hold_trace(&truth, stop_a);
    let hold = hold_trace(&truth, end);
    let (span, n) = altitude_span(&truth, stop_a, end + 5.0);
    eprintln!(
        "Ctrl-C ({trajectory}) at {:.2} m/s: stopped in {:.2} s; BRAKE took over at {:.2} m/s; altitude span \
         from Ctrl-C to 5 s after the hand-over {:.3} m ({n} samples); over those 5 s: span \
         {:.3} m, net sink {:.3} m, horizontal creep from 2 s to 5 s {:.3} m",
        at_ctrl_c.speed,
        stop_len,
        hold.speed,
        span,
        hold.span,
        hold.sink,
        hold.creep,
    );
    assert!(
        at_ctrl_c.speed >= min_speed,
        "Ctrl-C at speed: {}",
        at_ctrl_c.speed
    );
    assert!(hold.n > 200 && n > hold.n, "{} {n}", hold.n);
    // Measured 0.14–0.18 m/s from 0.57–0.99 (the load still swinging the vehicle a little
    // after the 1 s settle); BRAKE from the full speed is what the stop is there to avoid.
    assert!(
        hold.speed <= 0.5,
        "handed over nearly at rest: {} (from {})",
        hold.speed,
        at_ctrl_c.speed
    );
    assert!(span <= 0.3, "altitude span {span}");
    assert!(
        hold.sink.abs() <= 0.3 && hold.creep <= 0.3,
        "{} {}",
        hold.sink,
        hold.creep
    );
}

/// Ctrl-C 3.5 s into the figure-eight (about 0.6 m/s), and in a hover, on a fresh SITL
/// (`--ignored`; the CI flight does the figure-eight's after its other flights). Before
/// `setup` turned ArduCopter's input shaping off (`ATC_ACCEL_R_MAX` = `ATC_ACCEL_P_MAX` =
/// 0), the same Ctrl-C after the three sequences failed in one fresh-clone CI run of four
/// (1.68 m/s at the Ctrl-C, 1.62 m/s into BRAKE, the load's track re-initialised 16 times
/// in that flight): the vehicle swung with a load estimate it could not follow, as the
/// shaped pitch rate's oscillation does (FINDINGS.md, G).
#[test]
#[ignore]
fn ctrl_c_stops_then_brake_holds_on_arducopter() {
    let Some((_one, dir, h, port, mocap)) = setup() else {
        return;
    };
    ctrl_c(&dir, &h, port, mocap, "figure8", 3.5, 0.4);
    std::thread::sleep(wall(4.0));
    ctrl_c(&dir, &h, port, mocap, "hover", 3.0, 0.0);
}

/// The vehicle's vertical speed over the 10 samples (0.2 s) before its last touchdown
/// [m/s, down positive].
fn contact_speed(truth: &[(f64, Body, [f64; 3])]) -> f64 {
    let veh: Vec<&(f64, Body, [f64; 3])> = truth.iter().filter(|s| s.1 == Body::Vehicle).collect();
    let last = veh.len() - 1;
    let contact = (1..=last)
        .rev()
        .find(|&i| veh[i].2[2] < -0.05)
        .expect("an airborne sample");
    let (a, b) = (veh[contact.saturating_sub(10)], veh[contact]);
    (b.2[2] - a.2[2]) / (b.0 - a.0)
}
