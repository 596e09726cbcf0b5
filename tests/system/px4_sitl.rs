//! `slung fly` against the real PX4 firmware (issue 18): PX4 v1.15 SITL with its SIH
//! physics, started by `scripts/px4/sitl.py` (a fresh working directory, parameters set
//! through PX4's own shell, SIH's ground truth at 100 Hz, and a virtual load hanging from
//! it: a pendulum on a 1 m cable that pulls nothing), fed to slung as ATT_POS_MOCAP, both
//! bodies stamped with the PX4 time at which they were true.
//!
//! PX4 runs at twice real time (`PX4_SIM_SPEED_FACTOR` = 2; `SLUNG_PX4_SPEED` sets it)
//! and slung flies on PX4's clock (`[fly] clock = "vehicle"`); every figure below is in
//! PX4's time.
//!
//! The firmware is found through `SLUNG_PX4_DIR` (the folder with `bin/px4` and `etc/`;
//! `.ci/run` sets it to `../shared/px4`). Without it the tests print SKIPPED and pass,
//! except under `CI`. Each test runs its own PX4 instance (`-i N`: its own ports), but
//! they fly one at a time (a lock): side by side on a 2-core CI machine, at twice real
//! time, fly fell behind the vehicle's clock (ci-main35: 90 of 363 ticks late, the load's
//! samples stale 0.517 s, a failsafe).
//!
//! - `slung_flies_the_real_px4_firmware` (about 90 s at speed 2): slung started 3 s after
//!   PX4 boots waits for PX4's preflight checks (37–39 s) and says why, then three full
//!   sequences in a row (take-off with the resting load, hover, lower, side-step,
//!   AUTO.LAND, disarm) with no failsafe; the first hovers 15 s within 10 mm (truth). Then,
//!   on the same PX4, slung killed (SIGKILL) in a hover: PX4's offboard-loss failsafe with
//!   its defaults and no RC goes to POSCTL and descends at MPC_LAND_SPEED to the ground,
//!   then disarms: measured.
//! - `when_slung_is_killed_px4_ends_as_its_defaults_say` (ignored: the kill alone, on a
//!   fresh PX4; the first test flies it after its sequences, which saves a PX4 boot).
//! - `ctrl_c_holds_on_px4_on_the_forwarded_mocap` (about 40 s; ignored in the suite,
//!   `.ci/run` runs it alone after it, off the cores the ArduCopter flights use): Ctrl-C
//!   mid-figure-eight on vision alone (`EKF2_EVP_NOISE` = 0.01 m), the mocap forwarded on
//!   after the hand-over; AUTO.LOITER holds the altitude within 0.3 m for 10 s, then a
//!   restarted slung lands.
//! - `slung_hovers_on_px4s_own_estimate_of_the_forwarded_mocap` (ignored: see there):
//!   `vehicle_source = "autopilot"`, EKF2 on the forwarded mocap alone; the full sequence,
//!   a 15 s hover within 10 mm (truth).
//! - `sysid_identifies_px4_sih_and_flies_the_figure_eight_with_it` (ignored: reported, not
//!   bounded): `--trajectory sysid`, `slung identify`, and the figure-eight with the config
//!   and with the identified config.
//! - `the_forwarded_mocap_is_what_px4s_ekf2_fuses` (about 25 s, after the first): with GPS off in
//!   EKF2 and the height from vision, PX4's own LOCAL_POSITION_NED goes to the pose
//!   `--forward-mocap` sends, 3.6 m from where the vehicle started (a mocap origin
//!   elsewhere), on the ground.

use crate::common;
use crate::common::firmware::*;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// The firmware folder, or `None` (SKIPPED) when the variable is unset outside CI.
fn firmware() -> Option<PathBuf> {
    firmware_dir(
        "SLUNG_PX4_DIR",
        "bin/px4",
        "the folder of a PX4 SITL build with bin/px4 and etc/: see the README's PX4 section",
    )
}

/// How fast PX4 runs (`PX4_SIM_SPEED_FACTOR`): `SLUNG_PX4_SPEED`, default 2. At any speed
/// but 1, slung flies on the vehicle's clock (`[fly] clock = "vehicle"`: PX4's ATTITUDE
/// time), as it must against a simulator that runs faster than real time.
fn speed() -> f64 {
    speed_from_env("SLUNG_PX4_SPEED", "a speed factor")
}

/// The test's config: SIH's vehicle (SIH_MASS 1.0 kg, 4 × SIH_T_MAX = 20 N, thrust linear
/// in the normalised command) and the harness's virtual load (0.05 kg on 1.0 m). The load
/// pulls nothing on SIH, so the masses add up to SIH's 1.0 kg: the hover thrust slung
/// expects is the one SIH needs.
const PX4_TOML: &str = "[model]\nm_f = 0.95\nm_l = 0.05\ncable_length = 1.0\n\n\
                        [fly.thrust]\ncurve = \"linear\"\nmax_thrust_n = 20.0\n";

/// Write `dir/name`: [`PX4_TOML`] with `fly_lines` in its `[fly]` table, and the vehicle's
/// clock when PX4 runs faster than real time.
fn write_config(dir: &Path, name: &str, fly_lines: &str) {
    let clock = if speed() == 1.0 {
        ""
    } else {
        "clock = \"vehicle\"\n"
    };
    let text = format!("[fly]\n{clock}{fly_lines}\n{PX4_TOML}");
    std::fs::write(dir.join(name), text).unwrap();
}

/// The harness process (PX4's parent); stopped on drop.
struct Harness {
    child: Child,
    log: PathBuf,
    /// When PX4 was started (the harness's STARTED line).
    started: Instant,
    /// PX4's MAVLink system id (instance + 1).
    sysid: u64,
}

impl Harness {
    fn start(
        py: &Path,
        fw: &Path,
        dir: &Path,
        instance: u16,
        mocap: u16,
        params: &[&str],
        offset: Option<[f64; 3]>,
    ) -> Self {
        let log = dir.join("truth.jsonl");
        let mut cmd = Command::new(py);
        cmd.arg(common::repo().join("scripts/px4/sitl.py"))
            .args(["-i", &instance.to_string()])
            .args(["--mocap", &format!("127.0.0.1:{mocap}")])
            .arg("--log")
            .arg(&log)
            .arg("--quiet")
            .env("PX4_DIR", fw)
            .env("PX4_SIM_SPEED_FACTOR", speed().to_string())
            .env("MAVLINK20", "1")
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit());
        for p in params {
            cmd.args(["--param", p]);
        }
        // Without GPS in EKF2, an EKF origin (SIH's own start point), or PX4 refuses AUTO.LOITER
        // and AUTO.LAND ("currently not available"), as on any vision-only vehicle.
        if params.contains(&"EKF2_GPS_CTRL=0") {
            cmd.arg("--ekf-origin=47.397742,8.545594,488.0");
        }
        if let Some(o) = offset {
            cmd.arg(format!("--mocap-offset={},{},{}", o[0], o[1], o[2]));
        }
        let t0 = Instant::now();
        let mut child = cmd.spawn().expect("start scripts/px4/sitl.py");
        let out = child.stdout.take().unwrap();
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(out).lines().map_while(Result::ok) {
                eprintln!("px4 harness {instance}: {line}");
                if line.starts_with("STARTED") {
                    let _ = tx.send(());
                }
            }
        });
        rx.recv_timeout(Duration::from_secs(60))
            .expect("PX4 SITL did not start within 60 s");
        // PX4 booted about when its process started: the harness's STARTED comes once the
        // truth flows and the parameters are set (about 1.5 s in).
        Harness {
            child,
            log,
            started: t0,
            sysid: instance as u64 + 1,
        }
    }

    /// The harness's heartbeat records: (harness time [s], armed).
    fn armed_changes(&self) -> Vec<(f64, bool)> {
        log_records(&self.log, "hb")
            .iter()
            .filter_map(|v| Some((v["t"].as_f64()?, v["armed"].as_bool()?)))
            .collect()
    }

    /// PX4's heartbeat changes on PX4's clock: (PX4 time [s], custom_mode, armed,
    /// system_status). The harness logs them on its own clock; each is dated by the truth
    /// sample logged nearest to it, which carries both clocks.
    fn heartbeats(&self) -> Vec<(f64, u64, bool, u64)> {
        let both: Vec<(f64, f64)> = log_records(&self.log, "veh")
            .iter()
            .filter_map(|v| Some((v["t"].as_f64()?, v["tb"].as_f64()?)))
            .collect();
        if both.is_empty() {
            return Vec::new();
        }
        let tb = |t: f64| {
            let k = both.partition_point(|s| s.0 < t).min(both.len() - 1);
            both[k].1 + (t - both[k].0) * speed()
        };
        log_records(&self.log, "hb")
            .iter()
            .filter_map(|v| {
                Some((
                    tb(v["t"].as_f64()?),
                    v["mode"].as_u64()?,
                    v["armed"].as_bool()?,
                    v["status"].as_u64()?,
                ))
            })
            .collect()
    }

    /// Wait until PX4 has disarmed after its landing (it disarms by itself, COM_DISARM_LAND).
    fn wait_disarmed(&self, timeout: Duration) {
        let t = Instant::now();
        while t.elapsed() < timeout {
            if self.armed_changes().last().is_some_and(|c| !c.1) {
                return;
            }
            std::thread::sleep(Duration::from_millis(200));
        }
        panic!(
            "PX4 (system {}) did not disarm within {timeout:?}",
            self.sysid
        );
    }

    /// PX4's LOCAL_POSITION_NED as logged by the harness: (PX4 time [s], NED [m]).
    fn local_position(&self) -> Vec<(f64, [f64; 3])> {
        log_records(&self.log, "lpos")
            .iter()
            .filter_map(|v| {
                let p = v["ned"].as_array()?;
                Some((
                    v["tb"].as_f64()?,
                    [p[0].as_f64()?, p[1].as_f64()?, p[2].as_f64()?],
                ))
            })
            .collect()
    }
}

impl Drop for Harness {
    fn drop(&mut self) {
        stop_harness(&mut self.child);
        // SLUNG_TEST_KEEP=DIR keeps the harness's log (truth, EKF2's position, heartbeats)
        // beside the flights' tlogs, as px4-<instance>.jsonl.
        if let Some(keep) = std::env::var_os("SLUNG_TEST_KEEP") {
            let to = Path::new(&keep).join(format!("px4-{}.jsonl", self.sysid - 1));
            let _ = std::fs::create_dir_all(&keep);
            if std::fs::copy(&self.log, &to).is_ok() {
                eprintln!("px4 harness: kept {}", to.display());
            }
        }
    }
}

/// The firmware and pymavlink (None: SKIPPED), a scratch folder with `px4.toml`, a started
/// PX4 instance `instance` with `params`, and the mocap port.
fn setup(instance: u16, params: &[&str]) -> Option<(tempfile::TempDir, Harness, u16)> {
    setup_with(instance, params, None)
}

/// [`setup`], the mocap shifted by `offset` (NED [m]) where given.
fn setup_with(
    instance: u16,
    params: &[&str],
    offset: Option<[f64; 3]>,
) -> Option<(tempfile::TempDir, Harness, u16)> {
    let fw = firmware()?;
    let py = common::python_with("import pymavlink", "pymavlink")?;
    let dir = tempfile::tempdir().unwrap();
    write_config(dir.path(), "px4.toml", "");
    let mocap = free_udp_port();
    let h = Harness::start(&py, &fw, dir.path(), instance, mocap, params, offset);
    Some((dir, h, mocap))
}

/// One PX4 flight at a time: each is fly against PX4 running at `speed()` × real time,
/// whose ticks must keep up with the vehicle's clock. Three side by side on a 2-core CI
/// machine left fly 90 of 363 ticks late at 2× and its load samples stale (ci-main35).
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Take the one-flight-at-a-time lock (a panicked holder does not poison the others).
fn one_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner())
}

/// PX4's offboard link for instance N sends to 127.0.0.1:14540 + N.
fn vehicle_port(instance: u16) -> u16 {
    14540 + instance
}

#[test]
fn slung_flies_the_real_px4_firmware() {
    let _one = one_at_a_time();
    const INSTANCE: u16 = 7;
    let Some((dir, h, mocap)) = setup(INSTANCE, &[]) else {
        return;
    };
    // Started as a user would: 3 s (PX4's time) after PX4 boots, long before its preflight
    // checks pass.
    let at = Duration::from_secs_f64(3.0 / speed());
    std::thread::sleep(at.saturating_sub(h.started.elapsed()));
    let hover_ref = [0.0, 0.0, -1.5];
    for (k, secs) in [(1, "15"), (2, "5"), (3, "5")] {
        let f = fly(
            dir.path(),
            &format!("sequence{k}"),
            "px4.toml",
            vehicle_port(INSTANCE),
            mocap,
            &["--arm", "--trajectory", "hover", "--duration", secs],
            None,
        );
        assert_full_sequence(&f, k);
        if k == 1 {
            // It waited for PX4, and said why.
            let waited = f
                .stderr
                .lines()
                .find(|l| l.contains("waiting for PX4 to be ready to arm"));
            let waited = waited.expect("slung said it was waiting for PX4");
            assert!(waited.contains("system_status UNINIT"), "{waited}");
            assert!(!f.stderr.contains("rejected ARM"), "{}", f.stderr);
            for l in f.stderr.lines().filter(|l| l.contains("PX4 says")) {
                eprintln!("  {l}");
            }
            let (a, b) = f.phase_window("track").unwrap();
            assert!(b - a > 14.0, "{a} {b}");
            // The last 12 s of the 15 s hover (the first seconds settle the ramp).
            let (t0, t1) = (b - 12.0 - f.offset, b - f.offset);
            let truth = truth(&h.log);
            let (vx, v3, nv) = hover_error(&truth, Body::Vehicle, hover_ref, t0, t1);
            let load_ref = [hover_ref[0], hover_ref[1], hover_ref[2] + 1.0];
            let (lx, l3, nl) = hover_error(&truth, Body::Load, load_ref, t0, t1);
            eprintln!(
                "hover on PX4 SIH (truth, 12 s): mean |x - x*| vehicle {:.1} mm, load {:.1} mm; \
                 mean 3D distance vehicle {:.1} mm, load {:.1} mm ({nv} / {nl} samples)",
                vx * 1e3,
                lx * 1e3,
                v3 * 1e3,
                l3 * 1e3
            );
            assert!(nv > 1000 && nl > 1000, "{nv} {nl}");
            assert!(vx <= 0.010, "vehicle {vx} m");
            let rate =
                |ts: &[f64]| ts.iter().filter(|&&t| t >= a && t < b).count() as f64 / (b - a);
            eprintln!(
                "telemetry on slung's link: ATTITUDE {:.1} Hz, LOCAL_POSITION_NED {:.1} Hz",
                rate(&f.attitude),
                rate(&f.local_position)
            );
        }
        h.wait_disarmed(Duration::from_secs(30));
    }
    // Then slung killed in a hover, on the same PX4 (one boot fewer than a fresh one):
    // PX4's offboard-loss failsafe, measured.
    killed_px4_ends_as_its_defaults_say(&dir, &h, INSTANCE, mocap);
}

/// `vehicle_source = "autopilot"` on PX4: slung flies on PX4's own estimate (its
/// ODOMETRY, or LOCAL_POSITION_NED with ATTITUDE), the load from mocap. The two must share
/// one frame, so EKF2 fuses the mocap that `--forward-mocap` sends, on vision alone (GPS off,
/// the height from vision, set at boot, with an EKF origin). The full sequence with a 15 s
/// hover, measured against SIH's truth.
///
/// Ignored: it flies, but not within the bound. Its first run here (PX4 at 2×) armed 10 s
/// after boot with EKF2's position still (-1.89, -3.57, 0.01) m against the forwarded
/// (0, 0, 0), and slung's geofence failed safe at take-off; so fly now waits until the two
/// agree within 0.1 m ([`slung::fly::agreement`]). Then (one run): it waited 14 s (488 m,
/// 3.55 m, 48.9 m, then 0.10 m apart as EKF2 converged), flew the full sequence with no
/// failsafe, on PX4's pose at 30.6 Hz, but the 15 s hover was 128.5 mm (vehicle) and 313.2
/// mm (load) in truth, with EKF2 73 mm from SIH's truth on average: on vision alone EKF2 on
/// SIH is not a 10 mm estimate, and fly flies where EKF2 says the vehicle is. With the load
/// placed by its offset from the vehicle's mocap (no more cable rejections): 122–242 mm in
/// four runs, EKF2 61–103 mm off, the vehicle in a ±0.3 m limit cycle (README, PX4 section).
/// That cycle was fly's: on the 30 Hz pose, a prediction that let the commands act at once
/// led SIH's late rates (τ + dead time 0.088 s) into ±25° of roll at saturated rates. With
/// `[estimator] command_delay` = 0.088 s (identify's), `EKF2_EVP_NOISE` = 0.01 m and EKF2's
/// velocity fused: 16.8–26.2 mm in six runs, EKF2 35.5–41.8 mm from the truth; the 10 mm
/// is EKF2's to reach, not fly's. Three more runs ended in the load gate's failsafe (hold,
/// land), all while fly still answered PX4's TIMESYNC on a clock that changed its rate
/// (none in the two since it answers only on a steady one). Then EKF2 told SIH's IMU noise
/// (`EKF2_ACC_NOISE`, `EKF2_GYR_NOISE`, below) with its output predictor's time constants
/// at 0.1 s, and PX4's ODOMETRY asked at 100 Hz (`[fly] autopilot_pose_hz`; PX4 sends 30
/// Hz): 9.3–16.9 mm over nine runs (median 11.8 mm, two within the bound), EKF2 17.0–19.3
/// mm from the truth; with the body rates weighed 0.2, 8.3–12.4 mm over six runs (median
/// 9.0, four within the bound; README, PX4 section).
#[test]
#[ignore]
fn slung_hovers_on_px4s_own_estimate_of_the_forwarded_mocap() {
    let _one = one_at_a_time();
    const INSTANCE: u16 = 5;
    let Some((dir, h, mocap)) = setup(
        INSTANCE,
        &[
            "EKF2_GPS_CTRL=0",
            "EKF2_HGT_REF=3",
            "EKF2_EVP_NOISE=0.01",
            // SIH's own IMU noise (sih.cpp: 0.5 / 1.7 / 1.4 m/s² and 0.14 / 0.07 / 0.03
            // rad/s per sample, body x / y / z), which EKF2's defaults (0.35, 0.015)
            // understate; and the output predictor's time constants at their lower end, so
            // that its IMU-propagated position leans on the fused vision sooner.
            "EKF2_ACC_NOISE=1.0",
            "EKF2_GYR_NOISE=0.05",
            "EKF2_TAU_POS=0.1",
            "EKF2_TAU_VEL=0.1",
        ],
    ) else {
        return;
    };
    write_config(
        dir.path(),
        "autopilot.toml",
        "vehicle_source = \"autopilot\"\n",
    );
    // The commands' delay as `slung identify` measured it on SIH (τ + dead time): on the
    // autopilot's 30 Hz pose the hover is unstable without it (fly_on_autopilot::). And
    // the body rates weighed 0.2 (the paper's Q_u: 0.01), so that the controller answers
    // less of EKF2's noise: 8.3–12.4 mm (median 9.0, six runs) against 9.3–16.9 mm (median
    // 11.8, nine runs) with the paper's 0.01 (README, PX4 section).
    let path = dir.path().join("autopilot.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    std::fs::write(
        &path,
        format!(
            "{text}\n[estimator]\ncommand_delay = 0.088\n\n\
             [controller]\nq_u = [0.2, 0.2, 0.2, 0.01]\n"
        ),
    )
    .unwrap();
    let f = fly(
        dir.path(),
        "autopilot",
        "autopilot.toml",
        vehicle_port(INSTANCE),
        mocap,
        &[
            "--arm",
            "--forward-mocap",
            "--trajectory",
            "hover",
            "--duration",
            "15",
        ],
        None,
    );
    assert_full_sequence(&f, 1);
    let hover_ref = [0.0, 0.0, -1.5];
    let (a, b) = f.phase_window("track").unwrap();
    assert!(b - a > 14.0, "{a} {b}");
    let (t0, t1) = (b - 12.0 - f.offset, b - f.offset);
    let truth = truth(&h.log);
    let (vx, v3, nv) = hover_error(&truth, Body::Vehicle, hover_ref, t0, t1);
    let load_ref = [hover_ref[0], hover_ref[1], hover_ref[2] + 1.0];
    let (lx, l3, nl) = hover_error(&truth, Body::Load, load_ref, t0, t1);
    // EKF2's estimate against the truth over the same window.
    let lpos = h.local_position();
    let veh: Vec<&(f64, Body, [f64; 3])> = truth
        .iter()
        .filter(|s| s.1 == Body::Vehicle && s.0 >= t0 && s.0 <= t1)
        .collect();
    let ekf_err: Vec<f64> = lpos
        .iter()
        .filter(|l| l.0 >= t0 && l.0 <= t1)
        .filter_map(|l| {
            let k = veh
                .partition_point(|s| s.0 < l.0)
                .min(veh.len().checked_sub(1)?);
            let v = veh[k].2;
            Some(((0..3).map(|i| (l.1[i] - v[i]).powi(2)).sum::<f64>()).sqrt())
        })
        .collect();
    let ekf_mean = ekf_err.iter().sum::<f64>() / ekf_err.len().max(1) as f64;
    eprintln!(
        "hover on PX4's own estimate (vision only, mocap forwarded; truth, 12 s): mean |x - x*| \
         vehicle {:.1} mm, load {:.1} mm; mean 3D distance vehicle {:.1} mm, load {:.1} mm \
         ({nv} / {nl} samples); EKF2 from the truth: mean {:.1} mm over {} estimates",
        vx * 1e3,
        lx * 1e3,
        v3 * 1e3,
        l3 * 1e3,
        ekf_mean * 1e3,
        ekf_err.len()
    );
    // Flown on PX4's pose, ODOMETRY at the 100 Hz fly asks for (PX4 sends 30 Hz unless
    // asked), not on the mocap: the mocap carries no velocity, PX4's ODOMETRY does. fly's
    // counts: "vehicle samples: N accepted (M with the sender's velocity), …".
    let line = f
        .stdout
        .lines()
        .find_map(|l| l.strip_prefix("vehicle samples: "))
        .unwrap_or_else(|| panic!("no vehicle sample count: {}", f.stdout));
    let number = |from: &str| -> f64 {
        from.split(' ')
            .next()
            .and_then(|n| n.parse().ok())
            .unwrap_or_else(|| panic!("no count in {line:?}"))
    };
    let accepted = number(line);
    let with_velocity = number(line.split("accepted (").nth(1).unwrap_or(""));
    let span = f.ticks.last().map_or(0.0, |t| t.0) - f.ticks.first().map_or(0.0, |t| t.0);
    eprintln!(
        "{accepted} vehicle samples accepted over {span:.1} s ({:.1} Hz), {with_velocity} \
         with PX4's velocity",
        accepted / span
    );
    assert!(
        f.stderr
            .contains("requested PX4's pose (ODOMETRY) at 100 Hz"),
        "{}",
        f.stderr
    );
    assert!(
        (70.0..130.0).contains(&(accepted / span)) && with_velocity > 0.5 * accepted,
        "{line} over {span} s"
    );
    // fly answered PX4's TIMESYNC requests (once its clock followed PX4's).
    assert!(
        f.stdout.contains("timesync: ")
            && f.stdout.contains("of the autopilot's requests answered"),
        "{}",
        f.stdout
    );
    assert!(nv > 1000 && nl > 1000, "{nv} {nl}");
    assert!(ekf_err.len() > 100, "{} EKF2 estimates", ekf_err.len());
    assert!(vx <= 0.010, "vehicle {vx} m");
    h.wait_disarmed(Duration::from_secs(30));
}

#[test]
fn the_forwarded_mocap_is_what_px4s_ekf2_fuses() {
    let _one = one_at_a_time();
    const INSTANCE: u16 = 8;
    // No GPS in EKF2, the height from vision: only the forwarded pose can place it. The
    // mocap frame's origin is 3 m south and 2 m east of the vehicle's start (the harness
    // adds (3, -2, 0) to both bodies), so PX4's estimate must move there if it fuses the
    // pose, and stays near its start (or wanders: no aiding at all) if not.
    let offset = [3.0, -2.0, 0.0];
    let Some((dir, h, mocap)) = setup_with(
        INSTANCE,
        &["EKF2_GPS_CTRL=0", "EKF2_HGT_REF=3"],
        Some(offset),
    ) else {
        return;
    };
    // On the ground, not armed: fly forwards the vehicle's pose as soon as PX4 is found,
    // and waits for a pilot who never arms; Ctrl-C after 45 s (EKF2 takes about 10 s to
    // converge on it: it weighs the pose with EKF2_EVP_NOISE, 0.1 m).
    let f = fly(
        dir.path(),
        "forward",
        "px4.toml",
        vehicle_port(INSTANCE),
        mocap,
        &[
            "--forward-mocap",
            "--trajectory",
            "hover",
            "--duration",
            "5",
        ],
        Some(Signal {
            sig: "-INT",
            pid: None,
            phase: None,
            after: Duration::from_secs_f64(45.0 / speed()),
        }),
    );
    assert_eq!(f.failsafe(), None, "{}", f.stdout);
    // PX4's own LOCAL_POSITION_NED over the last 2 s against the forwarded pose (the
    // truth plus the offset).
    let lpos = h.local_position();
    let t_end = lpos.last().expect("LOCAL_POSITION_NED logged").0;
    let truth: Vec<(f64, [f64; 3])> = truth(&h.log)
        .into_iter()
        .filter(|s| s.1 == Body::Vehicle)
        .map(|s| (s.0, s.2))
        .collect();
    let at = |t: f64| {
        let k = truth.partition_point(|s| s.0 < t).min(truth.len() - 1);
        let p = truth[k].1;
        [p[0] + offset[0], p[1] + offset[1], p[2] + offset[2]]
    };
    let last: Vec<&(f64, [f64; 3])> = lpos.iter().filter(|s| s.0 >= t_end - 2.0).collect();
    assert!(last.len() > 50, "{} samples", last.len());
    let (mut eh, mut ev) = (0.0, 0.0);
    for (t, p) in &last {
        let q = at(*t);
        eh += (p[0] - q[0]).hypot(p[1] - q[1]);
        ev += (p[2] - q[2]).abs();
    }
    let n = last.len() as f64;
    let p = last.last().unwrap().1;
    eprintln!(
        "EKF2 on the forwarded mocap (GPS off, height from vision, mocap origin offset \
         {offset:?} m): PX4's LOCAL_POSITION_NED at ({:.2}, {:.2}, {:.2}) m; over the last \
         2 s ({n} samples) mean horizontal distance from the forwarded pose {:.0} mm, \
         vertical {:.0} mm",
        p[0],
        p[1],
        p[2],
        eh / n * 1e3,
        ev / n * 1e3
    );
    // 3.6 m from where it started: it follows the forwarded pose.
    assert!(eh / n < 0.15 && ev / n < 0.15, "{} {}", eh / n, ev / n);
}

/// PX4 v1.15's `COM_OBL_RC_ACT` = 0 (Position mode), its default, in POSCTL's custom_mode.
const PX4_POSCTL: u64 = 3 << 16;

/// slung killed (SIGKILL) in a hover, on a fresh PX4 (`--ignored`; the CI flight does the
/// same after its three sequences): see [`killed_px4_ends_as_its_defaults_say`].
#[test]
#[ignore]
fn when_slung_is_killed_px4_ends_as_its_defaults_say() {
    let _one = one_at_a_time();
    const INSTANCE: u16 = 9;
    let Some((dir, h, mocap)) = setup(INSTANCE, &[]) else {
        return;
    };
    killed_px4_ends_as_its_defaults_say(&dir, &h, INSTANCE, mocap);
}

/// PX4's own offboard-loss failsafe with its defaults (COM_OF_LOSS_T 1 s, COM_OBL_RC_ACT
/// 0) and no RC, after slung is killed (SIGKILL) 5 s into a hover: measured, as the README
/// documents it. slung warns about exactly this at engage (COM_OBL_RC_ACT = 0 is no hold
/// without RC). PX4 goes to POSCTL after about COM_OF_LOSS_T, descends below 1 m/s
/// (MPC_LAND_SPEED) to the ground and disarms.
fn killed_px4_ends_as_its_defaults_say(
    dir: &tempfile::TempDir,
    h: &Harness,
    instance: u16,
    mocap: u16,
) {
    let f = fly(
        dir.path(),
        "killed",
        "px4.toml",
        vehicle_port(instance),
        mocap,
        &["--arm", "--trajectory", "hover", "--duration", "60"],
        Some(Signal {
            sig: "-KILL",
            pid: None,
            phase: Some("track"),
            after: Duration::from_secs(5),
        }),
    );
    assert!(
        f.stderr
            .contains("PX4 COM_OBL_RC_ACT = 0: on offboard loss PX4 switches to Position"),
        "the warning at engage"
    );
    // The last tick fly recorded: the kill, on PX4's clock.
    let killed = f.ticks.last().unwrap().0 - f.offset;
    h.wait_disarmed(Duration::from_secs(30));
    let hb = h.heartbeats();
    let fs = hb
        .iter()
        .find(|b| b.0 > killed && b.3 == 5)
        .expect("PX4 reported its failsafe (MAV_STATE_CRITICAL)");
    let disarmed = hb
        .iter()
        .find(|b| b.0 > killed && !b.2)
        .expect("PX4 disarmed")
        .0;
    let truth: Vec<(f64, [f64; 3])> = truth(&h.log)
        .into_iter()
        .filter(|s| s.1 == Body::Vehicle)
        .map(|s| (s.0, s.2))
        .collect();
    let z_at = |t: f64| truth[truth.partition_point(|s| s.0 < t).min(truth.len() - 1)].1[2];
    // The vertical speed over 0.5 s windows from the kill to the touchdown.
    let down: Vec<&(f64, [f64; 3])> = truth
        .iter()
        .filter(|s| s.0 >= killed && s.0 <= disarmed)
        .collect();
    let touchdown = down
        .iter()
        .find(|s| s.1[2] > -0.02)
        .map(|s| s.0)
        .expect("it came down");
    let vz = |t: f64| (z_at(t + 0.25) - z_at(t - 0.25)) / 0.5;
    let vz_max = down
        .iter()
        .filter(|s| s.0 < touchdown)
        .map(|s| vz(s.0))
        .fold(0.0, f64::max);
    let contact = vz(touchdown - 0.3);
    eprintln!(
        "slung killed on PX4 (defaults, no RC): failsafe after {:.2} s into mode {:#x} \
         (POSCTL {:#x}); from z = {:.2} m down at up to {vz_max:.2} m/s, {contact:.2} m/s \
         just before touchdown {:.1} s after the kill; disarmed {:.1} s after the kill",
        fs.0 - killed,
        fs.1,
        PX4_POSCTL,
        z_at(killed),
        touchdown - killed,
        disarmed - killed
    );
    assert_eq!(
        fs.1, PX4_POSCTL,
        "Position mode, as COM_OBL_RC_ACT = 0 says"
    );
    assert!((0.8..2.5).contains(&(fs.0 - killed)), "COM_OF_LOSS_T = 1 s");
    // MPC_LAND_SPEED = 0.7 m/s: a descent, not a fall.
    assert!(vz_max < 1.0, "{vz_max}");
}

/// PX4 v1.15's AUTO.LOITER (main mode AUTO = 4, sub-mode LOITER = 3) in custom_mode.
const PX4_AUTO_LOITER: u64 = (4 << 16) | (3 << 24);

/// Ctrl-C 3.5 s into the figure-eight on vision alone: GPS off in EKF2 (`EKF2_GPS_CTRL=0`),
/// its height from vision (`EKF2_HGT_REF=3`), the forwarded pose weighed as the 1 mm it is
/// rather than EKF2's 0.1 m default (`EKF2_EVP_NOISE=0.01`), all set before EKF2 starts,
/// an EKF origin set (without one PX4 refuses AUTO.LOITER), and the mocap forwarded
/// (`--forward-mocap`).
/// slung stops along its path, hands over to AUTO.LOITER and goes on forwarding the pose
/// (`forward_after_handover_s` = 12 s here), on which PX4's hold flies: the altitude stays
/// within 0.3 m for 10 s (the bound). Then the planned landing: a restarted slung
/// re-engages the airborne vehicle and lands it, and PX4 disarms (about 40 s; beside the
/// others).
///
/// Measured 0.141–0.172 m (six runs, three of them beside the rest of `system`; horizontal
/// creep 0.06–0.26 m over 3 s). Run by `.ci/run` on its own after the suite: in one of
/// four runs of the whole of `system` with it, the ArduCopter flight beside it failed its
/// Ctrl-C hold's bound (alone, and in the three other runs, it passed).
/// With `EKF2_EVP_NOISE` at its default 0.1 m the same hold spanned 0.281 and 0.295 m (two
/// runs), inside the bound by only 2–7 %, and the test was kept out of CI. What it also
/// took: with GPS on (EKF2 fusing GPS and vision) EKF2 was 0.4–0.6 m off the pose in
/// height in flight and the hold spanned 0.30–1.07 m (five runs); with the parameters set
/// only once PX4 ran, EKF2 kept the barometer as its height reference (2.5 m off) and PX4
/// was never ready ("vertical velocity unstable"); without an origin PX4 answered the hold
/// "Switching to Hold is currently not available" (TEMPORARILY_REJECTED), which the
/// session now turns into a landing at once.
#[test]
#[ignore]
fn ctrl_c_holds_on_px4_on_the_forwarded_mocap() {
    let _one = one_at_a_time();
    // At most 9: PX4's offboard link for instance N sends to 14540 + N only up to N = 9
    // (px4-rc.mavlink sends every instance above 9 to 14549, instance 9's port).
    const INSTANCE: u16 = 6;
    let Some((dir, h, mocap)) = setup(
        INSTANCE,
        &["EKF2_GPS_CTRL=0", "EKF2_HGT_REF=3", "EKF2_EVP_NOISE=0.01"],
    ) else {
        return;
    };
    write_config(
        dir.path(),
        "forward.toml",
        "forward_after_handover_s = 12.0\n",
    );
    let f = fly(
        dir.path(),
        "ctrl_c",
        "forward.toml",
        vehicle_port(INSTANCE),
        mocap,
        &[
            "--arm",
            "--forward-mocap",
            "--trajectory",
            "figure8",
            "--duration",
            "30",
        ],
        Some(Signal {
            sig: "-INT",
            pid: None,
            phase: Some("track"),
            after: Duration::from_secs_f64(3.5 / speed()),
        }),
    );
    assert!(
        f.stdout.contains("session: HandedOver(Hold)"),
        "{}",
        f.stdout
    );
    let forwarded = f
        .stdout
        .lines()
        .find(|l| l.starts_with("mocap forwarded after the hand-over"))
        .unwrap_or_else(|| panic!("forwarding after the hand-over: {}", f.stdout));
    assert!(
        forwarded.contains("until forward_after_handover_s ran out"),
        "{forwarded}"
    );
    // The Ctrl-C (the stop's start) and PX4's switch to AUTO.LOITER, on PX4's clock.
    let (stop_a, _) = f.phase_window("stop").expect("a stop phase");
    let ctrl_c = stop_a - f.offset;
    let loiter = h
        .heartbeats()
        .iter()
        .find(|b| b.0 > ctrl_c && b.1 == PX4_AUTO_LOITER)
        .expect("PX4 entered AUTO.LOITER")
        .0;
    let truth = truth(&h.log);
    let at_ctrl_c = hold_trace(&truth, ctrl_c);
    let (span, n) = altitude_span(&truth, loiter, loiter + 10.0);
    let hold = hold_trace(&truth, loiter);
    eprintln!(
        "Ctrl-C on PX4 (figure-eight, vision only: mocap forwarded, GPS off, EKF2_HGT_REF = vision) at {:.2} m/s; \
         AUTO.LOITER {:.2} s after it at {:.2} m/s; altitude span over the 10 s hold {span:.3} \
         m ({n} samples), horizontal creep from 2 s to 5 s {:.3} m; {forwarded}",
        at_ctrl_c.speed,
        loiter - ctrl_c,
        hold.speed,
        hold.creep
    );
    let lpos = h.local_position();
    for k in -2..=12 {
        let t = loiter + k as f64;
        let v = truth
            .iter()
            .filter(|s| s.1 == Body::Vehicle)
            .min_by(|a, b| (a.0 - t).abs().total_cmp(&(b.0 - t).abs()))
            .unwrap();
        let l = lpos
            .iter()
            .min_by(|a, b| (a.0 - t).abs().total_cmp(&(b.0 - t).abs()))
            .map(|x| x.1)
            .unwrap_or([f64::NAN; 3]);
        eprintln!(
            "  {k:+} s: truth ({:.3}, {:.3}, {:.3}), EKF2 ({:.3}, {:.3}, {:.3})",
            v.2[0], v.2[1], v.2[2], l[0], l[1], l[2]
        );
    }
    assert!(
        at_ctrl_c.speed > 0.3,
        "Ctrl-C at speed: {}",
        at_ctrl_c.speed
    );
    assert!(n > 500, "{n} truth samples over the hold");
    assert!(span <= 0.3, "altitude span {span} m over the 10 s hold");

    // The planned landing: a restarted slung finds the vehicle airborne, re-engages, lands
    // it, and forwards the pose until PX4 disarms.
    let f = fly(
        dir.path(),
        "land",
        "forward.toml",
        vehicle_port(INSTANCE),
        mocap,
        &[
            "--arm",
            "--forward-mocap",
            "--trajectory",
            "hover",
            "--duration",
            "1",
        ],
        None,
    );
    assert_eq!(f.failsafe(), None, "{}", f.stdout);
    assert!(
        f.stdout.contains("session: HandedOver(Land)"),
        "{}",
        f.stdout
    );
    assert!(
        f.stdout.contains("until the autopilot disarmed"),
        "{}",
        f.stdout
    );
    h.wait_disarmed(Duration::from_secs(30));
}

/// Issue 18's figure-eight, and issue 14's "a vehicle that no one here modelled", on PX4:
/// 60 s of `--trajectory sysid` on SIH with the test's nominal config (SIH's mass and
/// thrust, the virtual load: what a new user knows), `slung identify` on its tlog, then the
/// 35 s figure-eight with the nominal config and with `--config px4.toml --config
/// identified.toml`, each against SIH's truth (reported, not bounded: see the README's PX4
/// section for what it showed). SIH's vehicle has a linear drag (`SIH_KDV`, 1 N/(m/s)) that
/// the nominal model lacks, and its virtual load pulls nothing on it. A fresh PX4 (about
/// 2 minutes at 2×; `--ignored`: `cargo test --release --test system px4_sitl::sysid --
/// --ignored --nocapture`).
#[test]
#[ignore]
fn sysid_identifies_px4_sih_and_flies_the_figure_eight_with_it() {
    let _one = one_at_a_time();
    const INSTANCE: u16 = 4;
    let Some((dir, h, mocap)) = setup(INSTANCE, &[]) else {
        return;
    };
    let f = fly(
        dir.path(),
        "sysid",
        "px4.toml",
        vehicle_port(INSTANCE),
        mocap,
        &["--arm", "--trajectory", "sysid", "--duration", "60"],
        None,
    );
    assert_full_sequence(&f, 1);
    h.wait_disarmed(Duration::from_secs(30));
    let fragment = identify(dir.path(), "sysid.tlog", "px4.toml");
    let errors = figure_eight_before_and_after(&fragment, |k, args| {
        let f = fly(
            dir.path(),
            &format!("figure8_{k}"),
            "px4.toml",
            vehicle_port(INSTANCE),
            mocap,
            args,
            None,
        );
        assert_full_sequence(&f, k);
        eprintln!("with px4.toml {:?}:", &args[5..]);
        let e = figure_eight_report("PX4 SIH", &f, &truth(&h.log), false);
        h.wait_disarmed(Duration::from_secs(30));
        e
    });
    eprintln!(
        "figure-eight on PX4 SIH, mean |x - x*| vehicle / load: nominal {:.1} / {:.1} mm, \
         identified {:.1} / {:.1} mm (paper 34.6 / 10.3)",
        errors[0].0 * 1e3,
        errors[0].1 * 1e3,
        errors[1].0 * 1e3,
        errors[1].1 * 1e3
    );
}
