//! `slung identify` on identification flights over MAVLink: `slung fly --trajectory sysid`
//! in lockstep with the built-in SITL, whose plant is the mismatched vehicle (m_L
//! +40 %, l +15 %, C_D·A_L ×3, thrust gain −15 %, τ = 0.05 s, 20 ms command latency, 1 mm
//! mocap noise), or the config's own. Each identified value is checked against the plant's
//! truth: within 5 % (τ and L within 5 ms, C_D·A_L within 20 %), with its 95 % interval
//! covering the truth. Units SI.

use crate::common::fly::*;
use slung::cli::build_controller;
use slung::config::Config;
use slung::fly::run::FlySettings;
use slung::identify::{identify, Estimate, IdentifyError, IdentifyOptions};
use slung::link::tlog::TlogRecord;
use slung::link::MavMessage;
use slung::mpc::{ControllerKind, Hover, Sysid};
use slung::sitl::SitlConfig;

/// Both the SITL's autopilot and fly's config map u = 1 to 20 N: the mismatched plant,
/// 15 % weaker and 0.08 kg heavier, must still hover (a 14 N vehicle would not).
const MAX_THRUST_N: f64 = 20.0;

fn sitl(mismatched: bool) -> SitlConfig {
    let mut c = airborne();
    c.autopilot.thrust.max_thrust_n = MAX_THRUST_N;
    c.mocap.position_sigma = 0.001;
    if mismatched {
        // 2 m up: the 1.15 m cable's load then clears the floor at the doublet's lowest.
        c.start_position = [0.0, 0.0, -2.0];
        c.params.m_l = 0.2 * 1.4;
        c.params.cable_length = 1.15;
        c.params.load_drag_coefficient *= 3.0;
        c.plant.thrust_factor = 0.85;
        c.plant.rate_time_constant = 0.05;
        c.uplink.latency = 0.02;
        // The SITL's own hold (before OFFBOARD) has no integrator: told the plant's
        // effective mass, it holds instead of sinking.
        c.autopilot.hold_mass = (c.params.m_f + c.params.m_l) / c.plant.thrust_factor;
    }
    c
}

fn config() -> Config {
    let mut cfg = Config::default();
    cfg.fly.thrust.max_thrust_n = MAX_THRUST_N;
    // Table 1's f_T,max for this vehicle: 14 N would leave the mismatched plant no margin
    // (it hovers at 11.9 N delivered, 14 N asked).
    cfg.limits.thrust_max = 18.0;
    cfg
}

/// fly's settings from `cfg`. The cable is not known to the default 0.1 m (the mismatched
/// one is 0.15 m longer): the estimator's cable check must let the load's poses through.
fn settings(mut cfg: Config) -> FlySettings {
    cfg.estimator.cable_tolerance = 0.3;
    FlySettings {
        fly: cfg.fly.clone(),
        estimator: cfg.estimator.clone(),
        config: cfg,
    }
}

/// Fly `trajectory` for `duration_s` in lockstep against `sitl`; the tlog's records.
async fn flight(sitl: SitlConfig, sysid: bool, duration_s: f64) -> Vec<TlogRecord> {
    let start = sitl.start_position;
    let dir = tempfile::tempdir().unwrap();
    let tlog = dir.path().join("flight.tlog");
    let settings = settings(config());
    let f = fly_against(sitl, settings, duration_s + 4.0, |connect| {
        let trajectory: Box<dyn slung::mpc::Reference> = if sysid {
            Box::new(Sysid {
                centre: start,
                ..Sysid::default()
            })
        } else {
            Box::new(Hover {
                position: start,
                yaw: 0.0,
            })
        };
        let mut o = fly_options(connect, ControllerKind::Mpc, trajectory, duration_s, &tlog);
        // The controllers under this vehicle's limits.
        let cfg = config();
        o.controller = build_controller(&cfg, ControllerKind::Mpc, "riccati").unwrap();
        o.lqr = build_controller(&cfg, ControllerKind::Lqr, "riccati").unwrap();
        o
    })
    .await;
    print_report(&f.report);
    // SLUNG_TEST_KEEP=DIR keeps the tlog (for `slung identify` by hand).
    if let Some(keep) = std::env::var_os("SLUNG_TEST_KEEP") {
        let name = format!("identify-{}.tlog", if sysid { "sysid" } else { "hover" });
        let _ = std::fs::create_dir_all(&keep);
        let _ = std::fs::copy(&tlog, std::path::Path::new(&keep).join(name));
    }
    assert!(f.report.failsafe.is_none(), "{:?}", f.report.failsafe);
    f.records
}

/// `e` within `rel` of `truth` (relative), its 95 % interval covering the truth.
fn check(name: &str, e: &Estimate, truth: f64, rel: f64) {
    eprintln!("{name}: {} (truth {truth})", e.summary());
    assert!(e.identifiable, "{name}: {:?}", e.reason);
    assert!(
        (e.value - truth).abs() <= rel * truth.abs(),
        "{name}: {} against {truth} (±{} %)",
        e.value,
        rel * 100.0
    );
    assert!(
        e.ci95[0] <= truth && truth <= e.ci95[1],
        "{name}: the 95 % interval {:?} misses {truth}",
        e.ci95
    );
}

/// `e` within `tol` of `truth` (absolute) [s].
fn check_abs(name: &str, e: &Estimate, truth: f64, tol: f64) {
    eprintln!("{name}: {} (truth {truth})", e.summary());
    assert!(e.identifiable, "{name}: {:?}", e.reason);
    assert!(
        (e.value - truth).abs() <= tol,
        "{name}: {} against {truth} (±{tol})",
        e.value
    );
}

/// `slung identify` on `records` with `cfg`, the total mass weighed: the plant's (`truth`).
/// Its summary printed.
fn identify_weighed(
    records: &[TlogRecord],
    cfg: &Config,
    truth: &SitlConfig,
) -> slung::identify::Identified {
    let p = &truth.params;
    let r = identify(
        records,
        cfg,
        &IdentifyOptions {
            total_mass: Some(p.m_f + p.m_l),
            source: "test".into(),
        },
    )
    .unwrap();
    eprintln!("{}", r.summary());
    r
}

/// The plant's 400 Hz step: a command acts from the first plant step after it arrives,
/// up to 2.5 ms later (the matched flight's dead time is this alone).
const PLANT_STEP_S: f64 = 1.0 / 400.0;

/// The mismatched plant's 60 s sysid flight, flown once for the two tests that read it
/// (the second waits for the first's).
async fn mismatched_sysid() -> &'static [TlogRecord] {
    static RECORDS: tokio::sync::OnceCell<Vec<TlogRecord>> = tokio::sync::OnceCell::const_new();
    RECORDS.get_or_init(|| flight(sitl(true), true, 60.0)).await
}

#[test]
fn sixty_seconds_of_sysid_identify_the_mismatched_vehicle() {
    crate::common::in_the_background(async {
        let truth = sitl(true);
        let records = mismatched_sysid().await;
        let cfg = config();
        let p = &truth.params;
        let total = p.m_f + p.m_l;
        let r = identify(
            records,
            &cfg,
            &IdentifyOptions {
                total_mass: Some(total),
                source: "test".into(),
            },
        )
        .unwrap();
        eprintln!("{}", r.summary());
        check("m_L", &r.m_l, p.m_l, 0.05);
        check("m_F", &r.m_f, p.m_f, 0.05);
        check("l", &r.cable_length, p.cable_length, 0.05);
        check(
            "thrust gain",
            &r.thrust.gain_n,
            MAX_THRUST_N * truth.plant.thrust_factor,
            0.05,
        );
        assert!(
            !r.thrust.quadratic_n.identifiable,
            "the plant's map is linear"
        );
        // The sysid chirp drives the load past 1.5 m/s: its drag is identifiable.
        assert!(r.load_speed_max >= 1.5, "{}", r.load_speed_max);
        check(
            "C_D·A_L",
            &r.drag_area,
            p.load_drag_coefficient * p.load_area,
            0.2,
        );
        check_abs("τ", &r.rate_tau, truth.plant.rate_time_constant, 0.005);
        // The plant's frame has no drag of its own: c_F ≈ 0 (a grid point's acceleration noise
        // over the flight's speeds puts its standard error near 0.006 kg/s).
        check_abs("c_F", &r.vehicle_drag, 0.0, 0.02);
        check_abs(
            "L",
            &r.latency,
            truth.uplink.latency + 0.5 * PLANT_STEP_S,
            0.005,
        );
        // The mass ratio from the swing frequency too.
        check("m_L/M (swing)", &r.mass_ratio_swing, p.m_l / total, 0.05);
        // The fragment flies: it parses over the config, and holds the identified values.
        let toml = r.to_toml(&cfg, "test");
        // Over this vehicle's own config (an 18 N limit, which the identified 17 N of full
        // throttle cannot reach: the fragment lowers it).
        let mine = "[limits]\nthrust_max = 18.0\n[fly.thrust]\nmax_thrust_n = 20.0\n";
        let layered = Config::from_toml_layers(&[
            ("mine.toml".into(), mine.into()),
            ("identified.toml".into(), toml.clone()),
        ])
        .unwrap_or_else(|e| panic!("{e}\n{toml}"));
        assert!((layered.model.m_l - r.m_l.value).abs() < 1e-3, "{toml}");
        assert!((layered.model.cable_length - r.cable_length.value).abs() < 1e-3);
        assert!((layered.fly.thrust.max_thrust_n - r.thrust.gain_n.value).abs() < 1e-3);
        assert!(layered.limits.thrust_max <= r.thrust.gain_n.value, "{toml}");
        let delay = r.latency.value + r.rate_tau.value;
        assert!(
            (layered.estimator.command_delay - delay).abs() < 1e-3,
            "{toml}"
        );
    })
}

#[test]
fn sysid_on_the_matched_vehicle_gives_back_the_config() {
    crate::common::in_the_background(async {
        let truth = sitl(false);
        let records = flight(truth.clone(), true, 60.0).await;
        let cfg = config();
        // The total mass from the config, as it is right here.
        let r = identify(&records, &cfg, &IdentifyOptions::default()).unwrap();
        eprintln!("{}", r.summary());
        let p = &cfg.model;
        check("m_L", &r.m_l, p.m_l, 0.05);
        check("l", &r.cable_length, p.cable_length, 0.05);
        check("thrust gain", &r.thrust.gain_n, MAX_THRUST_N, 0.05);
        check(
            "C_D·A_L",
            &r.drag_area,
            p.load_drag_coefficient * p.load_area,
            0.2,
        );
        check_abs("τ", &r.rate_tau, truth.plant.rate_time_constant, 0.005);
        // The plant's frame has no drag of its own: c_F ≈ 0 (a grid point's acceleration noise
        // over the flight's speeds puts its standard error near 0.006 kg/s).
        check_abs("c_F", &r.vehicle_drag, 0.0, 0.02);
        check_abs("L", &r.latency, 0.5 * PLANT_STEP_S, 0.005);
        // identified.toml: the drag coefficient is a pure number, the length in metres.
        let toml = r.to_toml(&cfg, "test");
        let key = |k: &str| {
            toml.lines()
                .find(|l| l.starts_with(&format!("{k} = ")))
                .unwrap_or_else(|| panic!("no {k} in {toml}"))
                .to_string()
        };
        let cd = key("load_drag_coefficient");
        assert!(!cd.contains('m'), "{cd}");
        assert!(key("cable_length").ends_with(" m"), "{toml}");
    })
}

/// A load that the vehicle hardly feels (2 g on the plant against the config's 0.2 kg; PX4's
/// SIH test flies a virtual load that pulls nothing): the load swings, its pull is far
/// below the config's, too small to fix to 10 %, and identify says so (not that the load
/// hardly swung), its interval covering the truth; the cable and the thrust are identified
/// as ever, and identified.toml leaves m_l out, saying why.
#[test]
fn a_load_the_vehicle_hardly_feels_is_reported_as_such() {
    crate::common::in_the_background(async {
        let mut truth = sitl(false);
        truth.params.m_l = 0.002;
        // No drag on so light a load (its drag per mass would be 100 × the config's).
        truth.params.load_drag_coefficient = 0.0;
        let records = flight(truth.clone(), true, 60.0).await;
        let cfg = config();
        let p = &truth.params;
        let r = identify_weighed(&records, &cfg, &truth);
        assert!(!r.mass_ratio.identifiable);
        let why = r.mass_ratio.reason.clone().unwrap();
        assert!(
            why.starts_with("the vehicle feels far less pull than the config's m_L/M = 0.17"),
            "{why}"
        );
        let mu = p.m_l / (p.m_f + p.m_l);
        assert!(
            r.mass_ratio.ci95[0] <= mu && mu <= r.mass_ratio.ci95[1],
            "{:?} misses {mu}",
            r.mass_ratio.ci95
        );
        assert_eq!(r.m_l.reason.as_deref(), Some(why.as_str()));
        check("l", &r.cable_length, p.cable_length, 0.05);
        check("thrust gain", &r.thrust.gain_n, MAX_THRUST_N, 0.05);
        let toml = r.to_toml(&cfg, "test");
        assert!(
            toml.contains("# m_l: the vehicle feels far less pull"),
            "{toml}"
        );
        assert!(!toml.contains("\nm_l ="), "{toml}");
    })
}

/// A thrust map that is not the config's straight line: the SITL's autopilot turns the
/// normalised thrust u into f_T = 14 u + 6 u² N (20 N at u = 1, as the config's linear map
/// says, but 12 % weaker at the config's hover), fly flies on the linear map (its offset-free
/// MPC takes up the difference). 60 s of sysid: the quadratic term is significant and
/// identified, its interval covering the truth, and identified.toml carries the curve.
/// Measured: over u in [0.61, 0.65] c₂ 6.69 ± 0.71 N and c₁ 13.56 N (their errors cancel
/// at the hover; 20.26 N at u = 1): the interval's low end, 5.98, is near the truth, since
/// so narrow a range leaves c₁ and c₂ strongly correlated.
#[test]
fn a_curved_thrust_map_is_identified() {
    crate::common::in_the_background(async {
        let (c1, c2) = (14.0, 6.0);
        let mut truth = sitl(false);
        truth.autopilot.thrust = slung::link::thrust::ThrustModel::polynomial(vec![0.0, c1, c2]);
        let records = flight(truth.clone(), true, 60.0).await;
        let cfg = config();
        let r = identify_weighed(&records, &cfg, &truth);
        let t = &r.thrust;
        eprintln!(
            "thrust sent over u in [{:.3}, {:.3}]; c1 {:.3} N (truth {c1})",
            t.u_range[0], t.u_range[1], t.quadratic_c1_n
        );
        check("c₂", &t.quadratic_n, c2, 0.25);
        assert!(
            (t.quadratic_c1_n - c1).abs() <= 0.1 * c1,
            "c₁ {} against {c1}",
            t.quadratic_c1_n
        );
        // At the thrust it hovered on, the fitted curve is the truth's within 1 %.
        let p = &truth.params;
        let f_hover = (p.m_f + p.m_l) * p.g;
        let u_h = (-c1 + (c1 * c1 + 4.0 * c2 * f_hover).sqrt()) / (2.0 * c2);
        let fitted = t.quadratic_c1_n * u_h + t.quadratic_n.value * u_h * u_h;
        assert!(
            (fitted - f_hover).abs() <= 0.01 * f_hover,
            "the fit gives {fitted:.3} N at u = {u_h:.3}, the truth {f_hover:.3} N"
        );
        let toml = r.to_toml(&cfg, "test");
        assert!(toml.contains("curve = \"polynomial\""), "{toml}");
    })
}

/// A hover excites too little: the drag and the thrust's curve are reported as not
/// identifiable, with the reason, and left out of identified.toml; a tlog without the
/// load's poses is refused with a message naming what is missing.
#[test]
fn a_hover_says_what_it_cannot_identify_and_why() {
    crate::common::in_the_background(async {
        let records = flight(sitl(false), false, 8.0).await;
        let cfg = config();
        let r = identify(&records, &cfg, &IdentifyOptions::default()).unwrap();
        eprintln!("{}", r.summary());
        assert!(!r.drag_area.identifiable);
        let why = r.drag_area.reason.as_deref().unwrap();
        assert!(
            why.contains("reached only") && why.contains("1.5 m/s"),
            "{why}"
        );
        assert!(r.drag_area.std_error.is_finite() || r.drag_area.value.is_nan());
        let toml = r.to_toml(&cfg, "hover");
        assert!(
            toml.lines()
                .any(|l| l.starts_with("# load_drag_coefficient: the load reached only")),
            "{toml}"
        );
        assert!(!toml
            .lines()
            .any(|l| l.starts_with("load_drag_coefficient =")));
        // Nor the mass ratio, by either fit; and a hover is not "a load that pulls
        // nothing" (it said so when its wide interval happened to fall under half the
        // config's ratio: 0.40 ± 0.087).
        assert!(!r.mass_ratio.identifiable && !r.mass_ratio_swing.identifiable);
        let why = r.mass_ratio.reason.as_deref().unwrap();
        assert!(why.starts_with("the load hardly swung"), "{why}");
        let why = r.mass_ratio_swing.reason.as_deref().unwrap();
        assert!(
            why.starts_with("the load hardly swung") || why.contains("does not fix m_L/M"),
            "{why}"
        );
        // The cable length needs no excitation.
        check("l", &r.cable_length, cfg.model.cable_length, 0.01);

        // Damaged stamps (a vehicle pose dated 300 000 years on, one dated 0): dropped and
        // said, the rest identified as before, in no longer than the records take.
        let mut damaged = records.clone();
        let mut hit = 0;
        for rec in damaged.iter_mut() {
            if let MavMessage::ATT_POS_MOCAP(d) = &mut rec.msg {
                if rec.header.component_id == 1 {
                    hit += 1;
                    if hit == 500 {
                        d.time_usec = u64::MAX / 2;
                    } else if hit == 900 {
                        d.time_usec = 0;
                    }
                }
            }
        }
        let started = std::time::Instant::now();
        let rd = identify(&damaged, &cfg, &IdentifyOptions::default()).unwrap();
        let took = started.elapsed().as_secs_f64();
        assert!(
            rd.clock
                .iter()
                .any(|n| n.starts_with("2 mocap poses dropped")),
            "{:?}",
            rd.clock
        );
        assert!((rd.cable_length.value - r.cable_length.value).abs() < 1e-4);
        assert!(
            rd.counts.grid_points + 2 >= r.counts.grid_points,
            "{:?} {:?}",
            rd.counts,
            r.counts
        );
        eprintln!("identify of the damaged hover: {took:.2} s");

        let no_load: Vec<TlogRecord> = records
            .iter()
            .filter(|r| {
                !(matches!(r.msg, MavMessage::ATT_POS_MOCAP(_)) && r.header.component_id == 2)
            })
            .cloned()
            .collect();
        let e = identify(&no_load, &cfg, &IdentifyOptions::default()).unwrap_err();
        assert!(matches!(e, IdentifyError::NoLoad { .. }));
        assert_eq!(
        e.to_string(),
        "the tlog has no load pose (ATT_POS_MOCAP from system 200, component 2): the load cannot be identified"
    );
        let e = identify(
            &records,
            &cfg,
            &IdentifyOptions {
                total_mass: Some(-1.0),
                source: String::new(),
            },
        )
        .unwrap_err();
        assert_eq!(
            e.to_string(),
            "--total-mass -1: must be a mass within (0, 100] kg"
        );
    })
}

/// Fly the figure-eight (at 2 m height) in lockstep against `sitl` with `cfg` (the cable
/// tolerance loosened, as for the sysid flights) for 30 s; the tracking figures of its
/// Track phase.
async fn figure_eight(sitl: SitlConfig, mut cfg: Config) -> slung::metrics::Metrics {
    cfg.estimator.cable_tolerance = 0.3;
    let f8 = slung::mpc::FigureEight {
        z: -2.0,
        ..slung::mpc::FigureEight::default()
    };
    figure_eight_track(sitl, cfg, f8, 30.0).await
}

/// The paper's flight-test gap (section 5.2: a lag of under 0.5 s, put down to the load's
/// drag), closed: the figure-eight on the mismatched plant with the config `slung
/// identify` wrote from a sysid flight flies as with the plant's true values. Printed for
/// the record: the nominal config on the same plant (offset-free MPC on, fly's default)
/// and the config's own vehicle.
#[test]
fn the_identified_config_closes_the_flight_test_gap() {
    crate::common::in_the_background(async {
        let records = mismatched_sysid().await;
        let nominal = config();
        let mut matched_sitl = sitl(false);
        matched_sitl.start_position = [0.0, 0.0, -2.0];
        let truth = sitl(true);
        let r = identify(
            records,
            &nominal,
            &IdentifyOptions {
                total_mass: Some(truth.params.m_f + truth.params.m_l),
                source: "sysid".into(),
            },
        )
        .unwrap();
        let fragment = r.to_toml(&nominal, "sysid");
        let mine = "[limits]\nthrust_max = 18.0\n[fly.thrust]\nmax_thrust_n = 20.0\n";
        let identified = Config::from_toml_layers(&[
            ("mine.toml".into(), mine.into()),
            ("identified.toml".into(), fragment.clone()),
        ])
        .unwrap();
        // The matched figure: this plant flown with its true values in the config.
        let mut exact = identified.clone();
        exact.model.m_f = truth.params.m_f;
        exact.model.m_l = truth.params.m_l;
        exact.model.cable_length = truth.params.cable_length;
        exact.model.load_drag_coefficient = truth.params.load_drag_coefficient;
        exact.fly.thrust.max_thrust_n = MAX_THRUST_N * truth.plant.thrust_factor;
        exact.limits.thrust_max = 16.9;
        exact.estimator.command_delay = truth.uplink.latency + truth.plant.rate_time_constant;
        let (before, after, matched, paper) = tokio::join!(
            figure_eight(sitl(true), nominal.clone()),
            figure_eight(sitl(true), identified),
            figure_eight(sitl(true), exact),
            figure_eight(matched_sitl, nominal.clone()),
        );
        for (name, m) in [
            ("nominal config", &before),
            ("identified.toml", &after),
            ("true values", &matched),
            ("the config's own vehicle", &paper),
        ] {
            eprintln!(
                "{name}: load {:.1} mm, vehicle {:.1} mm, lag load {:.3} s, vehicle {:.3} s",
                m.mean_abs_x_err_load_mm,
                m.mean_abs_x_err_vehicle_mm,
                m.lag_load_s,
                m.lag_vehicle_s
            );
        }
        eprintln!("{fragment}");
        // identified.toml flies as the true values do: the load's error within 10 %, and the
        // same lag (0.020 s for both here: the bound of 0.02 s, met to its 3rd digit).
        assert!(
            after.mean_abs_x_err_load_mm <= 1.1 * matched.mean_abs_x_err_load_mm,
            "identified {} mm against the true values' {} mm",
            after.mean_abs_x_err_load_mm,
            matched.mean_abs_x_err_load_mm
        );
        assert!(
            (after.lag_load_s - matched.lag_load_s).abs() <= 0.005 && after.lag_load_s <= 0.021,
            "lag {} against the true values' {}",
            after.lag_load_s,
            matched.lag_load_s
        );
    })
}

/// A frame with its own linear drag, c_F = 0.35 kg/s (what ArduCopter's SITL frame needed,
/// fitted by hand there: `tests/system/ardupilot_sitl.rs`), on the mismatched plant: 60 s of
/// sysid identify it within 5 %, the interval covering it, and the rest as without it.
#[test]
fn a_frame_with_its_own_drag_is_identified() {
    crate::common::in_the_background(async {
        let mut truth = sitl(true);
        truth.params.vehicle_drag = 0.35;
        let records = flight(truth.clone(), true, 60.0).await;
        let cfg = config();
        let p = &truth.params;
        let r = identify_weighed(&records, &cfg, &truth);
        check("c_F", &r.vehicle_drag, 0.35, 0.05);
        check("m_L", &r.m_l, p.m_l, 0.05);
        check(
            "thrust gain",
            &r.thrust.gain_n,
            MAX_THRUST_N * truth.plant.thrust_factor,
            0.05,
        );
        // The fragment carries it.
        let toml = r.to_toml(&cfg, "test");
        assert!(toml.contains("vehicle_drag = 0.3"), "{toml}");
    })
}
