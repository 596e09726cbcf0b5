//! `slung identify` on identification flights in `slung sim` (no network): 60 s of
//! `--trajectory sysid` with `--sensors mocap` (1 mm), written by `sim::run_recorded` as a
//! tlog, then identified as a flown one is. The plant is the mismatched vehicle
//! (`[sim.plant]` m_L +40 %, l +15 %, C_D·A_L ×3; `[sim] thrust_factor` 0.85 on the world's
//! `[sim.thrust]` map, `rate_time_constant_s` 0.05 s, `command_latency_s` 0.02 s), or the
//! config's own with a 0.02 s rate loop. Each value within 5 % of the plant's (τ and L
//! within 5 ms, C_D·A_L within 20 %), its 95 % interval covering the truth, τ's and L's
//! too; the mass ratio both from the tension's pull and from the swing frequency. Then the paper's flight-test gap in sim: the figure-eight with the identified
//! config flies as with the plant's true values. The same checks over MAVLink are in
//! `identify.rs`. Units SI.

use slung::cli::build_controller;
use slung::config::Config;
use slung::identify::{identify, Estimate, IdentifyOptions};
use slung::link::thrust::ThrustModel;
use slung::link::tlog::{TlogReader, TlogRecord};
use slung::mpc::{ControllerKind, Sysid};
use slung::sim::{self, tlog::SimTlog, Sensors};

/// u = 1 gives 20 N in the config's belief and in the world's map.
const MAX_THRUST_N: f64 = 20.0;

/// The config a user starts from (the belief), with the world as `slung sim` flies it.
fn nominal() -> Config {
    let mut c = Config::default();
    c.fly.thrust.max_thrust_n = MAX_THRUST_N;
    c.sim.thrust = Some(ThrustModel::linear(MAX_THRUST_N));
    // Table 1's f_T,max for this vehicle (the mismatched one hovers at 14 N asked).
    c.limits.thrust_max = 18.0;
    c.mocap.position_sigma = 0.001;
    // 2 m up: the 1.15 m cable's load clears the floor at the doublet's lowest.
    c.hover.position = [0.0, 0.0, -2.0];
    c.figure8.z = -2.0;
    // The mismatched cable is 0.15 m longer than the config's: let its poses through.
    c.estimator.cable_tolerance = 0.3;
    // fly's default (on), so the 15 % weak plant holds its height.
    c.sim.offset_free.enabled = true;
    c
}

/// The mismatched plant under the nominal belief.
fn mismatched() -> Config {
    let mut c = nominal();
    let mut p = c.model;
    p.m_l *= 1.4;
    p.cable_length *= 1.15;
    p.load_drag_coefficient *= 3.0;
    c.sim.plant = Some(p);
    c.sim.thrust_factor = 0.85;
    c.sim.rate_time_constant_s = 0.05;
    c.sim.command_latency_s = 0.02;
    c
}

/// The config's own vehicle, with a 0.02 s rate loop (the SITL's default).
fn matched() -> Config {
    let mut c = nominal();
    c.sim.rate_time_constant_s = 0.02;
    c
}

/// `cfg`'s plant (`[sim.plant]`, else `[model]`).
fn plant(cfg: &Config) -> slung::model::Params {
    cfg.sim.plant.unwrap_or(cfg.model)
}

/// 60 s of sysid in `slung sim` on `cfg`, MPC (riccati), mocap sensors: the tlog's records,
/// written to a file and read back as `slung identify` reads one.
fn sysid_records(cfg: &Config) -> Vec<TlogRecord> {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("sysid.tlog");
    let mut w = SimTlog::new(std::fs::File::create(&path).unwrap(), cfg);
    let reference = Sysid {
        centre: cfg.hover.position,
        ..Sysid::default()
    };
    let mut mpc = build_controller(cfg, ControllerKind::Mpc, "riccati").unwrap();
    let r = sim::run_recorded(
        cfg,
        mpc.as_mut(),
        &reference,
        60.0,
        Sensors::Mocap,
        Some(&mut w),
    )
    .unwrap();
    assert_eq!(w.skipped(), 0, "every record fits its message");
    let written = w.finish().unwrap();
    let m = &r.metrics;
    eprintln!(
        "sysid: {written} records; vehicle {:.1} mm, load {:.1} mm, max swing {:.1}°",
        m.mean_abs_x_err_vehicle_mm, m.mean_abs_x_err_load_mm, m.max_swing_deg
    );
    let (records, counts) = TlogReader::open(&path).unwrap().read_all();
    assert!(counts.is_clean(), "{counts:?}");
    assert_eq!(records.len() as u64, written);
    records
}

/// `e` within `tol` of `truth` (relative to it, or absolute), its 95 % interval covering
/// the truth.
fn check(name: &str, e: &Estimate, truth: f64, tol: f64, relative: bool) {
    eprintln!("{name}: {} (truth {truth})", e.summary());
    assert!(e.identifiable, "{name}: {:?}", e.reason);
    let bound = if relative { tol * truth.abs() } else { tol };
    assert!(
        (e.value - truth).abs() <= bound,
        "{name}: {} against {truth} (±{bound})",
        e.value
    );
    assert!(
        e.ci95[0] <= truth && truth <= e.ci95[1],
        "{name}: the 95 % interval {:?} misses {truth}",
        e.ci95
    );
}

/// identify on `cfg`'s sysid flight, the total mass weighed (the plant's); every value
/// against the plant's truth.
fn identified_against_the_plant(cfg: &Config) -> slung::identify::Identified {
    let records = sysid_records(cfg);
    let p = plant(cfg);
    let r = identify(
        &records,
        cfg,
        &IdentifyOptions {
            total_mass: Some(p.m_f + p.m_l),
            source: "sim".into(),
        },
    )
    .unwrap();
    eprintln!("{}", r.summary());
    check("m_L", &r.m_l, p.m_l, 0.05, true);
    check("m_F", &r.m_f, p.m_f, 0.05, true);
    check("l", &r.cable_length, p.cable_length, 0.05, true);
    let gain = MAX_THRUST_N * cfg.sim.thrust_factor;
    check("thrust gain", &r.thrust.gain_n, gain, 0.05, true);
    assert!(
        !r.thrust.quadratic_n.identifiable,
        "the world's map is linear"
    );
    assert!(r.load_speed_max >= 1.5, "{}", r.load_speed_max);
    let area = p.load_drag_coefficient * p.load_area;
    check("C_D·A_L", &r.drag_area, area, 0.2, true);
    check("τ", &r.rate_tau, cfg.sim.rate_time_constant_s, 0.005, false);
    check("L", &r.latency, cfg.sim.command_latency_s, 0.005, false);
    check("c_F", &r.vehicle_drag, 0.0, 0.02, false);
    // The mass ratio again, from the swing frequency: within 5 % and covered, and the
    // free swing's frequency √((g / l)(1 + m_L / m_F)) / 2π within 1 %.
    let mu = p.m_l / (p.m_f + p.m_l);
    check("m_L/M (swing)", &r.mass_ratio_swing, mu, 0.05, true);
    let f_s = (p.g / p.cable_length * (1.0 + p.m_l / p.m_f)).sqrt() / std::f64::consts::TAU;
    check("free swing", &r.swing_frequency, f_s, 0.01, true);
    let agree = r.mass_ratio_agreement().unwrap();
    assert!(agree.starts_with("the two mass ratios agree"), "{agree}");
    r
}

#[test]
fn sixty_seconds_of_sysid_in_sim_identify_the_mismatched_vehicle() {
    crate::common::yield_to_real_time();
    identified_against_the_plant(&mismatched());
}

#[test]
fn sysid_in_sim_on_the_matched_vehicle_gives_back_the_config() {
    crate::common::yield_to_real_time();
    identified_against_the_plant(&matched());
}

/// The figure-eight (35 s, mocap sensors) on `cfg`: the tracking figures.
fn figure_eight(cfg: &Config) -> slung::metrics::Metrics {
    let mut mpc = build_controller(cfg, ControllerKind::Mpc, "riccati").unwrap();
    sim::run_with(cfg, mpc.as_mut(), &cfg.figure8, 35.0, Sensors::Mocap)
        .unwrap()
        .metrics
}

/// The paper's flight-test gap (section 5.2), closed in `slung sim`: the mismatched plant
/// flown with `--config nominal --config identified.toml` flies as with its true values
/// (the load's error within 10 %, the same lag, ≤ 0.02 s). The nominal config's figures
/// are printed for the record (offset-free on, as in fly, takes up much of the mismatch).
#[test]
fn in_sim_the_identified_config_closes_the_flight_test_gap() {
    crate::common::yield_to_real_time();
    let world = mismatched();
    let p = plant(&world);
    let records = sysid_records(&world);
    let r = identify(
        &records,
        &world,
        &IdentifyOptions {
            total_mass: Some(p.m_f + p.m_l),
            source: "sysid".into(),
        },
    )
    .unwrap();
    let fragment = r.to_toml(&world, "sysid");
    // The world as TOML under the fragment, as `--config world.toml --config
    // identified.toml` layers them.
    let base = toml::to_string(&world).unwrap();
    let identified = Config::from_toml_layers(&[
        ("world.toml".into(), base),
        ("identified.toml".into(), fragment.clone()),
    ])
    .unwrap_or_else(|e| panic!("{e}\n{fragment}"));
    assert_eq!(
        identified.sim, world.sim,
        "the fragment leaves the world alone"
    );
    let mut exact = world.clone();
    exact.model = p;
    exact.fly.thrust.max_thrust_n = MAX_THRUST_N * world.sim.thrust_factor;
    exact.limits.thrust_max = 16.9;
    exact.estimator.command_delay = world.sim.command_latency_s + world.sim.rate_time_constant_s;
    let before = figure_eight(&world);
    let after = figure_eight(&identified);
    let truth = figure_eight(&exact);
    for (name, m) in [
        ("nominal config", &before),
        ("identified.toml", &after),
        ("true values", &truth),
    ] {
        eprintln!(
            "{name}: load {:.2} mm, vehicle {:.2} mm, lag load {:.3} s, vehicle {:.3} s",
            m.mean_abs_x_err_load_mm, m.mean_abs_x_err_vehicle_mm, m.lag_load_s, m.lag_vehicle_s
        );
    }
    assert!(
        (after.mean_abs_x_err_load_mm - truth.mean_abs_x_err_load_mm).abs()
            <= 0.1 * truth.mean_abs_x_err_load_mm,
        "identified {} mm against the true values' {} mm",
        after.mean_abs_x_err_load_mm,
        truth.mean_abs_x_err_load_mm
    );
    assert!(
        (after.lag_load_s - truth.lag_load_s).abs() <= 0.005 && after.lag_load_s <= 0.021,
        "lag {} against the true values' {}",
        after.lag_load_s,
        truth.lag_load_s
    );
}
