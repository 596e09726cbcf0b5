//! The model-based observer (`[estimator] load_source = "observer"`, `model_filter`) in
//! `slung sim --sensors mocap`, on the figure-eight with the MPC (issue 15): against the
//! paper's 10.3 mm (load) and 34.6 mm (vehicle) mean |x − x*|, with the load untracked, at
//! low mocap rates, from a vehicle pose as coarse as an autopilot's own estimate, its
//! covariance against its own errors (NEES), and a cable length the config gets wrong.
//!
//! Solves run without a time limit (the figures depend on the data only). Each run is 35 s
//! of simulated time, about a second of wall time.

use slung::config::Config;
use slung::estimator::LoadSource;
use slung::mpc::{ControllerKind, FigureEight};
use slung::sim::{self, Sensors, CHI2_4_95};

/// The paper's flight-test figures (section 5.2), mean |x − x*| [mm].
const PAPER_LOAD_MM: f64 = 10.3;
const PAPER_VEHICLE_MM: f64 = 34.6;

fn run(cfg: &Config) -> sim::RunResult {
    let mut c = slung::cli::build_controller_untimed(cfg, ControllerKind::Mpc, "riccati").unwrap();
    sim::run_with(
        cfg,
        c.as_mut(),
        &FigureEight::default(),
        35.0,
        Sensors::Mocap,
    )
    .unwrap()
}

struct Fig {
    load_mm: f64,
    vehicle_mm: f64,
    load_pos_rms_mm: f64,
    swing_rms_deg: f64,
    max_swing_deg: f64,
    stale: u64,
}

fn figures(r: &sim::RunResult) -> Fig {
    let s = r.sensors.expect("a mocap run has a sensor report");
    Fig {
        load_mm: r.metrics.mean_abs_x_err_load_mm,
        vehicle_mm: r.metrics.mean_abs_x_err_vehicle_mm,
        load_pos_rms_mm: s.pos_rms_load * 1e3,
        swing_rms_deg: s.swing_rms_deg,
        max_swing_deg: r.metrics.max_swing_deg,
        stale: s.ticks_stale,
    }
}

fn print(name: &str, f: &Fig) {
    println!(
        "{name:<44} load {:6.2} mm  vehicle {:6.2} mm  | estimate: load position RMS {:6.1} mm, cable angle RMS {:5.2} deg; max swing {:4.1} deg, stale ticks {}",
        f.load_mm, f.vehicle_mm, f.load_pos_rms_mm, f.swing_rms_deg, f.max_swing_deg, f.stale
    );
}

/// Both bodies at `rate` Hz with σ = 3 mm (the estimator told so).
fn low_rate(rate: f64, model_filter: bool) -> Config {
    let mut cfg = Config::default();
    cfg.mocap.rate_hz = rate;
    cfg.mocap.position_sigma = 3e-3;
    cfg.estimator.position_sigma = 3e-3;
    cfg.estimator.model_filter = model_filter;
    cfg
}

#[test]
fn ten_hz_mocap_of_both_bodies_flies_within_the_papers_figures() {
    crate::common::yield_to_real_time();
    for rate in [200.0, 50.0, 20.0, 10.0] {
        for model_filter in [false, true] {
            let f = figures(&run(&low_rate(rate, model_filter)));
            let name = format!(
                "{rate:>3} Hz, sigma 3 mm, {}",
                if model_filter {
                    "observer (model_filter)"
                } else {
                    "tracks (default)"
                }
            );
            print(&name, &f);
            if rate == 10.0 {
                assert!(
                    f.load_mm <= PAPER_LOAD_MM && f.vehicle_mm <= PAPER_VEHICLE_MM,
                    "{name}: load {:.2} mm (paper {PAPER_LOAD_MM}), vehicle {:.2} mm (paper {PAPER_VEHICLE_MM})",
                    f.load_mm,
                    f.vehicle_mm
                );
                assert_eq!(f.stale, 0, "{name}: stale ticks");
                assert!(
                    f.max_swing_deg < 15.0,
                    "{name}: swing {:.1} deg",
                    f.max_swing_deg
                );
            }
        }
    }
}

#[test]
fn the_untracked_load_is_observed_from_the_vehicle_alone() {
    crate::common::yield_to_real_time();
    let tracked = figures(&run(&Config::default()));
    print("tracked load (200 Hz, 1 mm)", &tracked);
    let mut cfg = Config::default();
    cfg.estimator.load_source = LoadSource::Observer;
    let r = run(&cfg);
    let obs = figures(&r);
    print("load not tracked (observer), vehicle 200 Hz 1 mm", &obs);
    let st = r.sensors.unwrap().observer.expect("observer counters");
    println!("observer: {st:?}");
    assert_eq!(st.load_updates, 0, "no load sample may reach the observer");
    assert!(
        obs.load_pos_rms_mm <= 20.0,
        "load position RMS {:.1} mm > 2 cm",
        obs.load_pos_rms_mm
    );
    assert!(
        obs.swing_rms_deg <= 1.0,
        "cable angle RMS {:.2} deg > 1 deg",
        obs.swing_rms_deg
    );
    assert!(
        obs.load_mm <= PAPER_LOAD_MM,
        "closed loop: load {:.2} mm > the paper's {PAPER_LOAD_MM} mm",
        obs.load_mm
    );
    assert_eq!(obs.stale, 0);
}

#[test]
fn the_observer_flies_on_an_autopilot_grade_vehicle_pose() {
    crate::common::yield_to_real_time();
    // The vehicle as an autopilot's EKF reports it: 30 Hz, σ = 2 cm, 50 ms old on arrival
    // (stamped, so the estimator dates it); the load not tracked.
    let mut cfg = Config::default();
    cfg.mocap.rate_hz = 30.0;
    cfg.mocap.position_sigma = 0.02;
    cfg.mocap.latency = 0.05;
    cfg.estimator.position_sigma = 0.02;
    cfg.estimator.load_source = LoadSource::Observer;
    let f = figures(&run(&cfg));
    print("vehicle 30 Hz, 2 cm, 50 ms; load not tracked", &f);
    assert_eq!(f.stale, 0);
    assert!(f.max_swing_deg < 15.0, "swing {:.1} deg", f.max_swing_deg);
    assert!(f.load_mm < 3.0 * PAPER_LOAD_MM, "load {:.2} mm", f.load_mm);
    assert!(
        f.vehicle_mm < 2.0 * PAPER_VEHICLE_MM,
        "vehicle {:.2} mm",
        f.vehicle_mm
    );
}

/// Runs of the Monte-Carlo NEES test, and the start of its window [s]: the first seconds
/// carry the initial covariance (deliberately wide), which the test is not about.
const NEES_RUNS: u64 = 10;
const NEES_FROM_S: f64 = 5.0;

#[test]
fn the_observers_covariance_is_honest() {
    crate::common::yield_to_real_time();
    // The plant is shaken with exactly the process noise the observer assumes; then its
    // errors must be as large as its covariance says: NEES over (x_L, y_L, u_L, v_L), the
    // average of ten runs that differ only in their noise seeds against the 95 % bounds of
    // χ²(40)/10 (Bar-Shalom et al. §5.4.2: one run's errors stay correlated for seconds, so
    // its NEES wanders, and the fraction of its ticks within the χ²(4) interval is a weak
    // test: 89 % for the observer with the default seeds, 88–99 % over these ten).
    // The third: the load not tracked, the accelerometer fused (200 Hz, σ = 0.05 m/s², as
    // the observer is told).
    for (load_source, imu) in [
        (LoadSource::Observer, false),
        (LoadSource::Mocap, false),
        (LoadSource::Observer, true),
    ] {
        let mut cfg = Config::default();
        cfg.estimator.load_source = load_source;
        cfg.estimator.model_filter = true;
        if imu {
            cfg.sim.imu_rate_hz = 200.0;
            cfg.sim.imu_sigma = 0.05;
            cfg.estimator.accel_sigma = 0.05;
        }
        let load_source = format!("{load_source:?}{}", if imu { " + IMU" } else { "" });
        cfg.sim.accel_noise_psd = cfg.estimator.observer_accel_psd;
        cfg.sim.rate_noise_psd = cfg.estimator.observer_rate_psd;
        cfg.sim.load_accel_noise_psd = cfg.estimator.observer_load_accel_psd;
        let mut series = Vec::new();
        for seed in 1..=NEES_RUNS {
            let mut c = cfg.clone();
            c.sim.noise_seed = cfg.sim.noise_seed + seed;
            c.mocap.seed = cfg.mocap.seed + seed;
            let r = run(&c);
            let n = r.sensors.unwrap().nees.expect("NEES with the observer");
            assert!(n.ticks > 1000, "{} ticks", n.ticks);
            println!(
                "{load_source} seed {seed}: NEES mean {:.2}, {:.1} % of {} ticks within the 95 % chi2(4) interval [{}, {}]",
                n.mean,
                100.0 * n.in_bounds_95,
                n.ticks,
                CHI2_4_95.0,
                CHI2_4_95.1
            );
            series.push(r.nees_series);
        }
        let runs: Vec<&[(f64, f64)]> = series.iter().map(|s| s.as_slice()).collect();
        let m = slung::metrics::monte_carlo_nees(&runs, 4, NEES_FROM_S).unwrap();
        println!(
            "{load_source}: the {}-run average NEES from {NEES_FROM_S} s: mean {:.2} (4 if consistent); \
             within its 95 % bounds [{:.2}, {:.2}] at {:.1} % of {} times ({:.1} % below, {:.1} % above)",
            m.runs,
            m.mean,
            m.bounds.0,
            m.bounds.1,
            100.0 * m.within,
            m.times,
            100.0 * m.below,
            100.0 * m.above
        );
        assert!(m.times > 1000, "{} common times", m.times);
        assert!(
            (3.5..=4.5).contains(&m.mean),
            "{load_source}: mean NEES {:.2} outside [3.5, 4.5]",
            m.mean
        );
        // 95 % for a consistent filter; the ten runs' average still wanders over seconds.
        assert!(
            m.within >= 0.90 && m.below <= 0.05 && m.above <= 0.05,
            "{load_source}: {m:?}"
        );
    }
}

#[test]
fn a_cable_30_percent_longer_than_configured() {
    crate::common::yield_to_real_time();
    // The controller and the estimator believe l = 1.3 m; the plant's cable is 1.0 m.
    let mut cfg = Config::default();
    cfg.model.cable_length = 1.3;
    cfg.sim.plant = Some(slung::model::Params::default());
    // Load tracked: the cable check refuses every load sample, the load goes stale: the
    // failsafe's cue in fly.
    cfg.estimator.model_filter = true;
    let r = run(&cfg);
    let s = r.sensors.unwrap();
    println!(
        "tracked load, l +30 %: {} stale ticks of {}, {} rejected",
        s.ticks_stale,
        r.ticks.len(),
        s.rejected
    );
    assert!(
        s.ticks_stale as f64 > 0.9 * r.ticks.len() as f64,
        "a tracked load 0.3 m off the configured cable must go stale: {} of {} ticks",
        s.ticks_stale,
        r.ticks.len()
    );
    // Load not tracked, and the flight starts in the air (sim's hover): nothing measures l
    // (the take-off's lift-off watch never arms; see the MAVLink test below); the loop must
    // stay stable.
    cfg.estimator.load_source = LoadSource::Observer;
    let r = run(&cfg);
    let f = figures(&r);
    print("observer, configured l +30 %", &f);
    println!("observer: {:?}", r.sensors.unwrap().observer.unwrap());
    assert!(f.max_swing_deg < 15.0, "swing {:.1} deg", f.max_swing_deg);
    assert!(f.load_mm < 2.0 * PAPER_LOAD_MM, "load {:.2} mm", f.load_mm);
}

/// Over MAVLink, from the ground, the load not tracked: the config's cable is 30 % longer
/// than the SITL's (1.3 m against 1.0 m). The load's weight comes onto the vehicle 1.0 m
/// up, where the observer still believes it rests; the estimator's lift-off watch says so
/// and fly's failsafe holds, then lands, instead of flying a pendulum it does not have.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_cable_30_percent_longer_than_configured_is_caught_at_take_off() {
    let (r, reason) = take_off_untracked_with_cable(1.3).await;
    assert!(
        reason.starts_with("estimate: the load's weight came onto the vehicle")
            && reason.contains("cable_length is 1.30 m"),
        "{reason}"
    );
    // The weight came on with the vehicle 1.0 m up (the load rests 0.3 m beside it:
    // √(1 − 0.3²) = 0.95 m), caught within the watch's 0.2 s.
    assert_caught_at_take_off(&r, 0.9..1.1);
}

/// `slung demo --lockstep` with the load not tracked and `[model] cable_length` = `l` [m]
/// on the SITL's 1.0 m cable: the flight, and its failsafe's reason (empty if none), both
/// printed.
async fn take_off_untracked_with_cable(l: f64) -> (slung::demo::DemoResult, String) {
    let mut cfg = Config::default();
    cfg.model.cable_length = l;
    cfg.estimator.load_source = LoadSource::Observer;
    cfg.sitl.mocap.track_load = false;
    assert_eq!(cfg.sitl.params.cable_length, 1.0);
    let r = demo_lockstep(&cfg).await;
    let reason = r.report.failsafe.clone().unwrap_or_default();
    println!(
        "config l {l} m, plant 1.0 m, load not tracked: {reason}; phases {:?}; load lifted to {:.2} m",
        r.report.phases, r.max_load_height_m
    );
    (r, reason)
}

/// A take-off that the lift-off watch stopped: the height in its reason within `heights`
/// [m], then hold, land, disarmed, and the load never lifted (no fly-away with a load the
/// model gets wrong).
fn assert_caught_at_take_off(r: &slung::demo::DemoResult, heights: std::ops::Range<f64>) {
    use slung::fly::Phase;
    let reason = r.report.failsafe.clone().unwrap_or_default();
    let h: f64 = reason
        .split("vehicle ")
        .nth(1)
        .and_then(|s| s.split(" m above").next())
        .and_then(|s| s.parse().ok())
        .expect("a height in the reason");
    assert!(heights.contains(&h), "caught at {h} m: {reason}");
    let phases: Vec<Phase> = r.report.phases.iter().map(|p| p.1).collect();
    let i = phases.iter().position(|p| *p == Phase::Takeoff).unwrap();
    assert_eq!(
        &phases[i..],
        &[
            Phase::Takeoff,
            Phase::FailsafeHold,
            Phase::FailsafeLand,
            Phase::Done
        ],
        "{:?}",
        r.report.phases
    );
    assert!(r.disarmed, "landed and disarmed");
    assert!(
        r.max_load_height_m < 0.3,
        "the load stays on the ground: lifted to {:.2} m",
        r.max_load_height_m
    );
}

/// The other way round: the config's cable 30 % shorter than the SITL's (0.7 m against
/// 1.0 m), the load not tracked. The observer hangs the load at 0.75 m, where the real one
/// still rests: left alone, the flight went on with the load believed 0.3 m higher than it
/// hung, and "touched down" with it still 0.25 m up, before the side-step and the landing.
/// The lift-off watch sees the weight missing and fly's failsafe holds, then lands, the
/// load never lifted.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_cable_30_percent_shorter_than_configured_is_caught_at_take_off() {
    let (r, reason) = take_off_untracked_with_cable(0.7).await;
    assert!(
        reason.starts_with("estimate: the load's weight had not come onto the vehicle")
            && reason.contains("cable_length is 0.70 m")
            && reason.contains("the cable is longer than the config's"),
        "{reason}"
    );
    // Caught above where the observer hung the load (0.75 m) and below where the real one
    // lifts (0.95 m: it rests 0.3 m beside the vehicle).
    assert_caught_at_take_off(&r, 0.75..0.95);
}

/// `slung demo --lockstep` with `cfg`: the built-in SITL and fly on loopback UDP, the
/// 35 s figure-eight between take-off and landing.
async fn demo_lockstep(cfg: &Config) -> slung::demo::DemoResult {
    let dir = tempfile::tempdir().unwrap();
    let opts = slung::demo::DemoOptions {
        controller: slung::cli::build_controller_untimed(cfg, ControllerKind::Mpc, "riccati")
            .unwrap(),
        lqr: slung::cli::build_controller(cfg, ControllerKind::Lqr, "riccati").unwrap(),
        trajectory: Box::new(FigureEight::default()),
        duration_s: 35.0,
        out_dir: dir.path().to_path_buf(),
        status_line: false,
        lockstep: true,
        realtime: false,
    };
    slung::demo::run(cfg, opts, std::future::pending())
        .await
        .unwrap()
}

/// What every demo flight must show: the whole sequence without a failsafe, the load
/// lifted and set down, the vehicle disarmed, the observer never diverged, and the load
/// within the paper's figure on the figure-eight.
fn assert_clean_flight(r: &slung::demo::DemoResult) {
    assert_eq!(r.report.failsafe, None, "phases {:?}", r.report.phases);
    assert!(r.disarmed && r.load_lowered);
    assert!(r.max_load_height_m > 0.3, "the load was lifted");
    assert_eq!(r.report.estimator.observer.divergences, 0);
    assert!(
        r.metrics.mean_abs_x_err_load_mm <= PAPER_LOAD_MM,
        "load {:.2} mm",
        r.metrics.mean_abs_x_err_load_mm
    );
}

/// Over MAVLink: `slung demo --lockstep` (the built-in SITL and `fly` on loopback UDP) with
/// the SITL's mocap sending the vehicle only and fly's estimator on the observer: the full
/// sequence from the ground (take-off with the load resting beside the feet, the 35 s
/// figure-eight, lowering, side-step, landing) without a failsafe.
#[test]
fn the_demo_flies_the_untracked_load_over_mavlink() {
    crate::common::in_the_background(async {
        let mut cfg = Config::default();
        cfg.estimator.load_source = LoadSource::Observer;
        cfg.sitl.mocap.track_load = false;
        let r = demo_lockstep(&cfg).await;
        let e = &r.report.estimator;
        let truth = r.truth.expect("a lockstep demo has the truth's figures");
        println!(
        "demo, load not tracked: load {:.2} mm, vehicle {:.2} mm (the truth: {:.2} / {:.2} mm; the estimate's x RMS error {:.2} / {:.2} mm), max swing {:.1} deg, load lifted to {:.2} m; observer {:?}; load samples seen {}",
        r.metrics.mean_abs_x_err_load_mm,
        r.metrics.mean_abs_x_err_vehicle_mm,
        truth.mean_abs_x_err_load_mm,
        truth.mean_abs_x_err_vehicle_mm,
        truth.estimate_x_rms_load_mm,
        truth.estimate_x_rms_vehicle_mm,
        r.metrics.max_swing_deg,
        r.max_load_height_m,
        e.observer,
        e.load.accepted + e.load.pending
    );
        assert_clean_flight(&r);
        assert_eq!(
            e.load.accepted + e.load.pending,
            0,
            "no load sample was sent"
        );
        assert!(e.observer.vehicle_updates > 1000);
        // Margins to the divergence test's limits through take-off and landing.
        assert!(e.observer.nis_mean_max < cfg.estimator.observer_nis_limit / 3.0);
        assert!(e.observer.bias_max < cfg.estimator.observer_bias_limit / 2.0);
    })
}

/// The divergence test: a vehicle that does not do what it is commanded (here: hovering
/// still, level, while zero thrust or a steady roll rate is sent, as when the autopilot has
/// left offboard control) makes the observer's disturbance or its innovations implausible,
/// and the estimate stale within about a window; the same pose under the hover command
/// never does.
#[test]
fn an_observer_that_cannot_explain_the_vehicle_goes_stale() {
    use slung::estimator::{quaternion_from_euler, Estimator, Health, VehicleSample};
    use slung::model::{hover_input, Input, Params};
    let p = Params::default();
    let cfg = slung::estimator::EstimatorConfig {
        load_source: LoadSource::Observer,
        ..Default::default()
    };
    let window = cfg.observer_nis_window_s;
    let hover = hover_input(&p);
    for (name, u) in [
        ("hover", hover),
        ("zero thrust", Input::new(0.0, 0.0, 0.0, 0.0)),
        ("roll rate 0.5 rad/s", Input::new(0.5, 0.0, 0.0, hover[3])),
    ] {
        let mut est = Estimator::new(cfg.clone(), p).unwrap();
        let mut stale_at = None;
        for k in 0..(4.0 * 200.0) as usize {
            let t = k as f64 / 200.0;
            est.push_vehicle(&VehicleSample {
                t_stamp: Some(t),
                t_arrival: t,
                position: nalgebra::Vector3::new(0.0, 0.0, -2.0),
                quaternion: quaternion_from_euler(0.0, 0.0, 0.0),
                velocity: None,
            });
            est.note_command(t, &u);
            if let Some(e) = est.estimate(t, t) {
                if e.health == Health::Stale && stale_at.is_none() {
                    stale_at = Some(t);
                }
            }
        }
        let st = est.stats().observer;
        println!("{name}: stale at {stale_at:?} s, {st:?}");
        if name == "hover" {
            assert_eq!(stale_at, None);
            assert!(st.nis_mean_max < 2.0 && st.bias_max < 3.0, "{st:?}");
            assert!(st.disturbance_max < 0.1, "{st:?}");
        } else {
            let t = stale_at.unwrap_or_else(|| panic!("{name}: a still vehicle must go stale"));
            assert!(t <= 2.0 * window, "{name}: stale only at {t:.2} s");
            assert!(est.observer_diverged() && st.divergences == 1);
        }
    }
}

/// A payload that reports its own position like a small autopilot of its own
/// (GLOBAL_POSITION_INT: about 10 Hz, 1e-7° ≈ 1.1 cm), the vehicle by mocap at 200 Hz: the
/// observer fuses the coarse load samples with the vehicle's motion (`model_filter`), the
/// per-body tracks take them alone.
#[test]
fn a_payload_grade_load_is_fused_with_the_vehicles_motion() {
    crate::common::yield_to_real_time();
    let mut results = Vec::new();
    for model_filter in [false, true] {
        let mut cfg = Config::default();
        cfg.mocap.load_rate_hz = Some(10.0);
        cfg.mocap.load_position_sigma = Some(0.01);
        cfg.mocap.load_quantum_m = 0.011;
        cfg.estimator.load_position_sigma = Some(0.012);
        cfg.estimator.model_filter = model_filter;
        let f = figures(&run(&cfg));
        print(
            if model_filter {
                "payload 10 Hz 1 cm, observer fusing it"
            } else {
                "payload 10 Hz 1 cm, tracks"
            },
            &f,
        );
        assert_eq!(f.stale, 0);
        assert!(f.load_mm <= PAPER_LOAD_MM, "load {:.2} mm", f.load_mm);
        results.push(f);
    }
    let (tracks, fused) = (&results[0], &results[1]);
    assert!(fused.load_pos_rms_mm <= 20.0 && fused.swing_rms_deg <= 1.0);
    assert!(
        fused.load_pos_rms_mm < 0.7 * tracks.load_pos_rms_mm,
        "fused {:.1} mm against the tracks' {:.1} mm",
        fused.load_pos_rms_mm,
        tracks.load_pos_rms_mm
    );
}

/// `slung replay --config`: the recorded flight of `tests/data/flight.tlog` (built-in SITL,
/// load tracked by mocap) re-run with the observer, which ignores the load's samples: its
/// load estimate against the tracked state fly flew on, over the ticks with a taut cable.
#[test]
fn replay_reruns_a_tracked_flight_with_the_observer() {
    crate::common::yield_to_real_time();
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("observer.toml");
    std::fs::write(&cfg, "[estimator]\nload_source = \"observer\"\n").unwrap();
    let tlog = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/flight.tlog");
    let run = |extra: &[&std::ffi::OsStr]| -> serde_json::Value {
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_slung"))
            .arg("replay")
            .arg(tlog)
            .arg("--json")
            .args(extra)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        serde_json::from_slice(&out.stdout).unwrap()
    };
    let tracked = run(&[]);
    let observed = run(&["--config".as_ref(), cfg.as_os_str()]);
    let (t, o) = (&tracked["estimator"], &observed["estimator"]);
    println!("re-run as flown: {t}\nre-run with the observer: {o}");
    assert_eq!(t["load_source"], "mocap");
    assert_eq!(o["load_source"], "observer");
    let exact = t["rms_load_position_m"].as_f64().unwrap();
    assert!(exact < 1e-9, "the same estimator re-run: {exact}");
    assert!(o["taut_ticks"].as_u64().unwrap() > 1000);
    let rms = o["rms_load_position_m"].as_f64().unwrap();
    let max = o["max_load_position_m"].as_f64().unwrap();
    assert!(
        rms > 0.0 && rms <= 0.025,
        "observer's load RMS {rms:.4} m against the tracked load"
    );
    assert!(max <= 0.25, "max {max:.3} m (the lift-off transient)");
    assert!(o["rms_vehicle_position_m"].as_f64().unwrap() < 0.002);
}

/// ArduPilot's default SITL home, the local origin of the payload tests.
const CMAC: slung::model::geo::Geodetic = slung::model::geo::Geodetic {
    lat_deg: -35.363261,
    lon_deg: 149.16523,
    alt_m: 584.0,
};

/// The autopilot's (system 1) GPS_GLOBAL_ORIGIN at `g` (`home_ned` None), or its
/// HOME_POSITION at `g` with home at `home_ned` in the local frame.
fn origin_msg(
    g: &slung::model::geo::Geodetic,
    home_ned: Option<[f64; 3]>,
) -> slung::link::messages::Inbound {
    slung::link::messages::Inbound::GlobalOrigin(slung::link::messages::GlobalOrigin {
        sysid: 1,
        lat_deg: g.lat_deg,
        lon_deg: g.lon_deg,
        alt_m: g.alt_m,
        home_ned,
    })
}

/// A payload's GLOBAL_POSITION_INT at `g` from system `sysid` (component 35), at rest.
fn payload_msg(g: &slung::model::geo::Geodetic, sysid: u8) -> slung::link::messages::Inbound {
    slung::link::messages::Inbound::GlobalPosition(slung::link::messages::GlobalPositionInt {
        sysid,
        compid: 35,
        time_boot_ms: 0,
        lat_deg: g.lat_deg,
        lon_deg: g.lon_deg,
        alt_m: g.alt_m,
        velocity_ned: [0.0; 3],
    })
}

/// fly's routing of a payload's own telemetry (`load_source = "payload"`): its
/// GLOBAL_POSITION_INT is refused, by name, until the autopilot's local origin is known,
/// then put into that frame (GPS_GLOBAL_ORIGIN; HOME_POSITION with home's local position
/// otherwise), and dated by its arrival. Other systems' positions stay refused.
#[test]
fn the_payloads_position_is_put_into_the_autopilots_local_frame() {
    use slung::fly::intake::{Router, Taken};
    use slung::fly::rejects::Reject;
    use slung::model::geo::{self, Geodetic};
    let fly = slung::fly::config::FlyConfig::default();
    let mut router = Router::new(&fly, LoadSource::Payload);
    let origin = CMAC;
    let r_true = nalgebra::Vector3::new(3.0, -2.0, -1.25);
    let at = |r: &nalgebra::Vector3<f64>, sysid: u8| {
        let g = geo::geodetic(&origin, r);
        // As sent: 1e-7° and mm.
        let sent = Geodetic {
            lat_deg: (g.lat_deg * 1e7).round() * 1e-7,
            lon_deg: (g.lon_deg * 1e7).round() * 1e-7,
            alt_m: (g.alt_m * 1e3).round() * 1e-3,
        };
        payload_msg(&sent, sysid)
    };
    let p = fly.payload_system_id;
    // Without an origin fly asks for one, once a second (ArduCopter sends it unasked only
    // when it is set and on some mode changes); never with the load from mocap.
    assert!(router.origin_request_due(0.5));
    assert!(!router.origin_request_due(1.4));
    assert!(router.origin_request_due(1.5));
    let mut mocap_router = Router::new(&fly, LoadSource::Mocap);
    assert!(!mocap_router.origin_request_due(0.5));
    assert_eq!(
        router.take(1.0, p, &at(&r_true, p), Some(1)),
        Err(Reject::NoOrigin)
    );
    assert!(Reject::NoOrigin.as_str().contains("GPS_GLOBAL_ORIGIN"));
    // HOME_POSITION: home 1.5 m north of the origin.
    let home = geo::geodetic(&origin, &nalgebra::Vector3::new(1.5, 0.0, 0.0));
    let home_msg = origin_msg(&home, Some([1.5, 0.0, 0.0]));
    assert_eq!(router.take(1.1, 1, &home_msg, Some(1)), Ok(None));
    let Ok(Some(Taken::Load(l))) = router.take(1.2, p, &at(&r_true, p), Some(1)) else {
        panic!("a load sample once the origin is known")
    };
    assert!(
        !router.origin_request_due(5.0),
        "asked again with an origin"
    );
    assert!((l.position - r_true).norm() < 0.02, "{}", l.position);
    assert_eq!((l.t_stamp, l.t_arrival), (None, 1.2));
    // GPS_GLOBAL_ORIGIN is the frame's origin itself, and a later HOME_POSITION does not
    // move it.
    router
        .take(1.3, 1, &origin_msg(&origin, None), Some(1))
        .unwrap();
    let shifted = origin_msg(&home, Some([10.0, 0.0, 0.0]));
    router.take(1.4, 1, &shifted, Some(1)).unwrap();
    let Ok(Some(Taken::Load(l))) = router.take(1.5, p, &at(&r_true, p), Some(1)) else {
        panic!()
    };
    // 1e-7° is 1.1 cm north, 0.9 cm east here; the altitude's mm.
    assert!((l.position - r_true).norm() < 0.012, "{}", l.position);
    // Another system's position, or any origin not from the autopilot, is not used.
    assert_eq!(
        router.take(1.6, 7, &at(&r_true, 7), Some(1)),
        Err(Reject::VehicleSender)
    );
}

/// Over MAVLink: `slung demo --lockstep` with the SITL's mocap sending the vehicle only and
/// its payload reporting GLOBAL_POSITION_INT at 10 Hz (1e-7°, mm) under system 2, and the
/// autopilot sending GPS_GLOBAL_ORIGIN only when asked (as ArduCopter): fly asks for it,
/// and its estimator on `load_source = "payload"` fuses the payload with the vehicle's
/// motion through the whole sequence.
#[test]
fn the_demo_flies_on_the_payloads_own_telemetry() {
    crate::common::in_the_background(async {
        let mut cfg = Config::default();
        cfg.estimator.load_source = LoadSource::Payload;
        cfg.sitl.mocap.track_load = false;
        cfg.sitl.payload.enabled = true;
        let r = demo_lockstep(&cfg).await;
        let e = &r.report.estimator;
        let truth = r.truth.expect("a lockstep demo has the truth's figures");
        println!(
        "demo on the payload's telemetry: load {:.2} mm, vehicle {:.2} mm (the truth: {:.2} / {:.2} mm), max swing {:.1} deg; load samples {}; observer {:?}; refused before the origin {}",
        r.metrics.mean_abs_x_err_load_mm,
        r.metrics.mean_abs_x_err_vehicle_mm,
        truth.mean_abs_x_err_load_mm,
        truth.mean_abs_x_err_vehicle_mm,
        r.metrics.max_swing_deg,
        e.load.summary(),
        e.observer,
        r.report.rejected.no_origin
    );
        assert_clean_flight(&r);
        // Asked for at the first heartbeat: at most the samples of the first second wait.
        assert!(
            r.report.rejected.no_origin <= 10,
            "{}",
            r.report.rejected.no_origin
        );
        // 10 Hz over a flight of about a minute, nearly all of them used.
        assert!(e.load.accepted > 400, "{}", e.load.summary());
        assert!(e.observer.load_updates > 300, "{:?}", e.observer);
    })
}

/// The payload lands in the autopilot's own local frame: ArduPilot's flat-Earth offset, not
/// WGS-84's, once its HEARTBEAT says it is ArduPilot (10 m north, the two differ by 3.3 cm).
#[test]
fn the_payload_is_projected_as_the_autopilot_projects() {
    use slung::fly::intake::{Router, Taken};
    use slung::link::dialect::{MavState, MavType};
    use slung::link::messages::{AutopilotKind, HeartbeatInfo, Inbound};
    use slung::model::geo::Projection;
    let fly = slung::fly::config::FlyConfig::default();
    let r = nalgebra::Vector3::new(10.0, 4.0, -1.5);
    let payload = payload_msg(
        &Projection::ArduPilot.geodetic(&CMAC, &r),
        fly.payload_system_id,
    );
    let origin = origin_msg(&CMAC, None);
    let heartbeat = |autopilot| {
        Inbound::Heartbeat(HeartbeatInfo {
            sysid: 1,
            compid: 1,
            autopilot,
            vehicle_type: MavType::MAV_TYPE_QUADROTOR,
            base_mode: 0,
            armed: false,
            custom_mode: 0,
            system_status: MavState::MAV_STATE_STANDBY,
        })
    };
    let mut errors = Vec::new();
    for kind in [AutopilotKind::ArduPilot, AutopilotKind::NotAnAutopilot] {
        let mut router = Router::new(&fly, LoadSource::Payload);
        router.take(0.0, 1, &heartbeat(kind), Some(1)).unwrap();
        router.take(0.1, 1, &origin, Some(1)).unwrap();
        let Ok(Some(Taken::Load(l))) = router.take(0.2, fly.payload_system_id, &payload, Some(1))
        else {
            panic!()
        };
        errors.push((l.position - r).norm());
    }
    println!(
        "ArduPilot's projection: {:.2e} m off; WGS-84's: {:.4} m off",
        errors[0], errors[1]
    );
    assert!(errors[0] < 1e-6);
    assert!((0.025..0.045).contains(&errors[1]), "{}", errors[1]);
}

/// The autopilot's accelerometer as a measurement of the observer (`[estimator]
/// accel_sigma`; issue 15): its body x and y specific force is the cable's pull across the
/// thrust axis. In `slung sim` with a simulated IMU at 200 Hz (σ = 0.05 m/s², biased by
/// (0.08, −0.05) m/s², which the observer estimates), load not tracked, it makes the load's
/// estimate better by a fifth or more, on a 1 mm vehicle pose and on an autopilot-grade one.
#[test]
fn the_accelerometer_sharpens_the_untracked_loads_estimate() {
    crate::common::yield_to_real_time();
    let base = |autopilot_grade: bool| {
        let mut cfg = Config::default();
        cfg.estimator.load_source = LoadSource::Observer;
        if autopilot_grade {
            cfg.mocap.rate_hz = 30.0;
            cfg.mocap.position_sigma = 0.02;
            cfg.mocap.latency = 0.05;
            cfg.estimator.position_sigma = 0.02;
        }
        cfg
    };
    for (name, autopilot_grade) in [
        ("vehicle 200 Hz 1 mm", false),
        ("vehicle 30 Hz 2 cm 50 ms", true),
    ] {
        let without = figures(&run(&base(autopilot_grade)));
        let mut cfg = base(autopilot_grade);
        cfg.sim.imu_rate_hz = 200.0;
        cfg.sim.imu_sigma = 0.05;
        cfg.sim.imu_bias = [0.08, -0.05, 0.0];
        cfg.estimator.accel_sigma = 0.1;
        let r = run(&cfg);
        let with = figures(&r);
        print(&format!("{name}, no IMU"), &without);
        print(&format!("{name}, IMU fused"), &with);
        let o = r.sensors.unwrap().observer.unwrap();
        assert!(
            o.accel_updates > 6000,
            "{name}: {} accelerometer updates",
            o.accel_updates
        );
        assert_eq!((with.stale, o.divergences), (0, 0), "{name}");
        assert!(
            with.load_pos_rms_mm < 0.8 * without.load_pos_rms_mm,
            "{name}: load position RMS {:.1} mm with the IMU, {:.1} mm without",
            with.load_pos_rms_mm,
            without.load_pos_rms_mm
        );
        assert!(
            with.swing_rms_deg < 0.8 * without.swing_rms_deg,
            "{name}: cable angle RMS {:.2} deg with the IMU, {:.2} deg without",
            with.swing_rms_deg,
            without.swing_rms_deg
        );
        assert!(with.load_mm <= PAPER_LOAD_MM * if autopilot_grade { 1.5 } else { 1.0 });
    }
}

/// What the estimator takes as an accelerometer sample: nothing unless the observer fuses
/// it; a non-finite or out-of-range specific force is refused as such, a sample not after
/// the last as out of order.
#[test]
fn accelerometer_samples_are_screened() {
    use nalgebra::Vector3;
    use slung::estimator::{Estimator, ImuSample, Intake};
    use slung::model::Params;
    let s = |t: f64, f: Vector3<f64>| ImuSample {
        t_stamp: Some(t),
        t_arrival: t,
        specific_force: f,
    };
    let hover = Vector3::new(0.0, 0.0, -11.0);
    let mut off = Estimator::new(Default::default(), Params::default()).unwrap();
    assert_eq!(off.push_imu(&s(1.0, hover)), Intake::Ignored);
    let mut cfg = slung::estimator::EstimatorConfig {
        load_source: LoadSource::Observer,
        accel_sigma: 0.1,
        ..Default::default()
    };
    let mut e = Estimator::new(cfg.clone(), Params::default()).unwrap();
    assert_eq!(e.push_imu(&s(1.0, hover)), Intake::Accepted);
    assert_eq!(e.push_imu(&s(1.0, hover)), Intake::Duplicate);
    assert_eq!(e.push_imu(&s(0.9, hover)), Intake::OutOfOrder);
    for f in [
        Vector3::new(f64::NAN, 0.0, -9.8),
        Vector3::new(0.0, 0.0, -200.0),
    ] {
        assert_eq!(e.push_imu(&s(2.0, f)), Intake::RejectedNonFinite);
    }
    cfg.accel_sigma = -0.1;
    let err = Estimator::new(cfg, Params::default()).unwrap_err();
    assert!(err.to_string().contains("estimator.accel_sigma"), "{err}");
}

/// Over MAVLink: `slung demo --lockstep`, load not tracked, `accel_sigma` = 0.1: fly asks
/// the SITL's PX4 for HIGHRES_IMU (SET_MESSAGE_INTERVAL), which it streams at 50 Hz from
/// the plant's specific force, and the observer fuses it through the whole sequence.
#[test]
fn the_demo_flies_the_untracked_load_on_the_autopilots_accelerometer() {
    crate::common::in_the_background(async {
        let mut cfg = Config::default();
        cfg.estimator.load_source = LoadSource::Observer;
        cfg.estimator.accel_sigma = 0.1;
        cfg.sitl.mocap.track_load = false;
        let r = demo_lockstep(&cfg).await;
        let e = &r.report.estimator;
        let truth = r.truth.expect("a lockstep demo has the truth's figures");
        println!(
            "demo, load not tracked, IMU fused: load {:.2} mm, vehicle {:.2} mm (the truth: {:.2} / {:.2} mm; the estimate's x RMS error {:.2} / {:.2} mm), max swing {:.1} deg; observer {:?}",
            r.metrics.mean_abs_x_err_load_mm,
            r.metrics.mean_abs_x_err_vehicle_mm,
            truth.mean_abs_x_err_load_mm,
            truth.mean_abs_x_err_vehicle_mm,
            truth.estimate_x_rms_load_mm,
            truth.estimate_x_rms_vehicle_mm,
            r.metrics.max_swing_deg,
            e.observer,
        );
        assert_clean_flight(&r);
        // 35 s of figure-eight alone at 50 Hz; the take-off and landing (load resting)
        // are not fused.
        assert!(e.observer.accel_updates > 1750, "{:?}", e.observer);
        assert!(e.observer.nis_mean_max < cfg.estimator.observer_nis_limit / 3.0);
    })
}

/// Over MAVLink, the vehicle as coarse as an autopilot's own estimate (the SITL's mocap of
/// the vehicle only at 30 Hz, σ = 2 cm, 50 ms late), load not tracked: `slung demo
/// --lockstep` flies the whole sequence (take-off with the resting load, the figure-eight,
/// landing) without a failsafe, with the observer alone and with the SITL's accelerometer
/// fused as well, which makes the load's estimate better against the SITL's truth by a
/// fifth or more (measured: 18.4 → 10.2 mm RMS in x).
#[test]
fn the_demo_flies_the_untracked_load_on_an_autopilot_grade_pose() {
    crate::common::in_the_background(async {
        let mut estimate_rms = Vec::new();
        for imu in [false, true] {
            let mut cfg = Config::default();
            cfg.estimator.load_source = LoadSource::Observer;
            cfg.estimator.position_sigma = 0.02;
            cfg.sitl.mocap.track_load = false;
            cfg.sitl.mocap.rate_hz = 30.0;
            cfg.sitl.mocap.position_sigma = 0.02;
            cfg.sitl.mocap.latency = 0.05;
            // The pose's lag, as an autopilot's own would be known (its stamps are on its
            // clock; the mocap's here, whose smallest latency fly is told).
            cfg.fly.mocap_latency_s = 0.05;
            if imu {
                cfg.estimator.accel_sigma = 0.1;
            }
            let r = demo_lockstep(&cfg).await;
            let e = &r.report.estimator;
            let truth = r.truth.expect("a lockstep demo has the truth's figures");
            println!(
                "demo, vehicle 30 Hz 2 cm 50 ms, load not tracked{}: fly's estimate: load {:.2} mm, vehicle {:.2} mm; the truth: load {:.2} mm, vehicle {:.2} mm ({} ticks); the estimate's x RMS error: load {:.2} mm, vehicle {:.2} mm; max swing {:.1} deg; observer {:?}",
                if imu { ", IMU fused" } else { "" },
                r.metrics.mean_abs_x_err_load_mm,
                r.metrics.mean_abs_x_err_vehicle_mm,
                truth.mean_abs_x_err_load_mm,
                truth.mean_abs_x_err_vehicle_mm,
                truth.ticks,
                truth.estimate_x_rms_load_mm,
                truth.estimate_x_rms_vehicle_mm,
                r.metrics.max_swing_deg,
                e.observer,
            );
            assert_eq!(r.report.failsafe, None, "phases {:?}", r.report.phases);
            assert!(r.disarmed && r.load_lowered && r.max_load_height_m > 0.3);
            assert_eq!(e.observer.divergences, 0);
            assert!(r.metrics.max_swing_deg < 15.0);
            assert!(r.metrics.mean_abs_x_err_load_mm < 3.0 * PAPER_LOAD_MM);
            assert!(r.metrics.mean_abs_x_err_vehicle_mm < 2.0 * PAPER_VEHICLE_MM);
            assert_eq!(e.observer.accel_updates > 1000, imu, "{:?}", e.observer);
            estimate_rms.push(truth.estimate_x_rms_load_mm);
        }
        // The accelerometer sharpens the load's estimate against the truth (the closed
        // loop, the controller's, gains nothing from it: see the README).
        assert!(
            estimate_rms[1] < 0.8 * estimate_rms[0],
            "the load's estimate x RMS error: {:.2} mm with the IMU, {:.2} mm without",
            estimate_rms[1],
            estimate_rms[0]
        );
    })
}
