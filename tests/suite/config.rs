//! The configuration file: the shipped default equals the paper's values, and every kind of
//! bad input gives an error that names the field.

use slung::config::Config;

fn err(text: &str) -> String {
    Config::from_toml_str(text, "test.toml")
        .unwrap_err()
        .to_string()
}

#[test]
fn default_toml_is_the_paper() {
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/config/default.toml"))
        .unwrap();
    let cfg = Config::from_toml_str(&text, "default.toml").unwrap();
    assert_eq!(cfg, Config::default());
    assert_eq!(cfg.model.g, 9.81);
    assert_eq!(cfg.controller.n_predict(), 50);
    assert_eq!(cfg.controller.n_control(), 50);
    assert!((cfg.model.hover_thrust() - 11.0853).abs() < 1e-4);
}

#[test]
fn unknown_key_is_an_error() {
    let e = err("[model]\nm_f = 0.93\ncable_lenght = 1.0\n");
    assert!(e.contains("unknown field `cable_lenght`"), "{e}");
    let e = err("[modle]\n");
    assert!(e.contains("unknown field `modle`"), "{e}");
}

#[test]
fn errors_name_the_bad_field() {
    let e = err("[limits]\nthrust_max = 10.0\n");
    assert!(e.contains("`limits.thrust_max` = 10"), "{e}");
    assert!(e.contains("hover thrust"), "{e}");
    let e = err("[model]\ncable_length = 0.0\n");
    assert!(e.contains("`model.cable_length` = 0: must be > 0"), "{e}");
    let e = err("[controller]\nprediction_horizon_s = 5.05\n");
    assert!(
        e.contains("`controller.prediction_horizon_s` = 5.05"),
        "{e}"
    );
    assert!(e.contains("whole number"), "{e}");
    let e = err("[controller]\nq_x = [0.1, 0.1, 1.0, 1e-6, 1e-6, 1e-6, 1e-6, -1e-6, 1e-6, 1.0, 1.0, 1e-6, 1e-6]\n");
    assert!(
        e.contains("`controller.q_x[7]` = -0.000001: must be >= 0"),
        "{e}"
    );
    let e = err("[controller]\nq_u = [0.01, nan, 0.01, 0.01]\n");
    assert!(
        e.contains("`controller.q_u[1]` = NaN: must be a finite number"),
        "{e}"
    );
    let e = err("[controller]\ncontrol_horizon_s = 6.0\n");
    assert!(
        e.contains("`controller.control_horizon_s` = 6: must not exceed"),
        "{e}"
    );
    let e = err("[model]\nm_f = \"heavy\"\n");
    assert!(e.contains("m_f"), "{e}");
}

#[test]
fn missing_file_is_named() {
    let e = Config::from_file(std::path::Path::new("/nonexistent/slung.toml"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("/nonexistent/slung.toml"), "{e}");
}

/// Cross-field rules: each error names the field, the value, the setting it conflicts with
/// and that setting's value (the limit).
#[test]
fn inconsistent_settings_are_rejected_naming_field_value_and_limit() {
    // fly's thrust model must reach Table 1's f_T,max, or commanded thrusts clip.
    let e = err("[fly.thrust]\nmax_thrust_n = 12.0\n");
    assert!(e.contains("`fly.thrust.max_thrust_n` = 12"), "{e}");
    assert!(e.contains("limits.thrust_max = 14 N"), "{e}");
    // Table 1's f_T,max below the hover thrust (m_F + m_L) g = 11.085 N.
    let e = err("[limits]\nthrust_max = 11.0\n");
    assert!(e.contains("`limits.thrust_max` = 11"), "{e}");
    assert!(e.contains("11.085 N"), "{e}");
    // The SITL's thrust model must exceed the hover thrust after its thrust_factor: with
    // 0.8, 11.085 / 0.8 = 13.86 N > 13.5 N.
    let e =
        err("[sitl.plant]\nthrust_factor = 0.8\n[sitl.autopilot.thrust]\nmax_thrust_n = 13.5\n");
    assert!(
        e.contains("`sitl.autopilot.thrust.max_thrust_n` = 13.5"),
        "{e}"
    );
    assert!(e.contains("13.86 N"), "{e}");
    // The figure-eight must lie inside fly's geofence: a = 3 m spans x = [-3, 3] m, inside
    // [-3.5, 3.5]; a = 3.6 m does not.
    assert!(Config::from_toml_str("[figure8]\namplitude = 3.0\n", "t").is_ok());
    let e = err("[figure8]\namplitude = 3.6\n");
    assert!(e.contains("`figure8.amplitude` = 3.6"), "{e}");
    assert!(e.contains("x = [-3.6, 3.6]"), "{e}");
    assert!(e.contains("fly.geofence_x_m = [-3.5, 3.5]"), "{e}");
    // In y the figure-eight spans centre ± a/2.
    let e = err("[figure8]\ncentre = [0.0, 2.6]\n");
    assert!(e.contains("`figure8.amplitude` = 2"), "{e}");
    assert!(e.contains("y = [1.6, 3.6]"), "{e}");
    assert!(e.contains("fly.geofence_y_m = [-3.5, 3.5]"), "{e}");
    let e = err("[hover]\nposition = [4.0, 0.0, -1.5]\n");
    assert!(e.contains("`hover.position[0]` = 4"), "{e}");
    assert!(e.contains("fly.geofence_x_m = [-3.5, 3.5]"), "{e}");
    // Below a height of l = 1 m the load rests on the ground.
    let e = err("[figure8]\nz = -0.8\n");
    assert!(e.contains("`figure8.z` = -0.8"), "{e}");
    assert!(e.contains("-model.cable_length = -1 m"), "{e}");
    let e = err("[model]\ncable_length = 1.6\n[fly]\nsidestep_m = [0.0, 0.9]\n");
    assert!(e.contains("`figure8.z` = -1.5"), "{e}");
    assert!(e.contains("-1.6 m"), "{e}");
    // Mocap rate vs the estimator's stale_after (0.2 s) and fly's mocap_max_age_s (0.5 s).
    let e = err("[mocap]\nrate_hz = 4.0\n");
    assert!(e.contains("`mocap.rate_hz` = 4"), "{e}");
    assert!(e.contains("0.25 s"), "{e}");
    assert!(e.contains("estimator.stale_after = 0.2 s"), "{e}");
    let e = err("[sitl.mocap]\nrate_hz = 2.0\n[estimator]\nstale_after = 1.0\n[fly]\nmocap_max_age_s = 0.4\n");
    assert!(e.contains("`sitl.mocap.rate_hz` = 2"), "{e}");
    assert!(e.contains("fly.mocap_max_age_s = 0.4 s"), "{e}");
    // The simulated mocap's delay vs the estimator's max_sample_age (0.5 s).
    let e = err("[mocap]\nlatency = 0.3\nlatency_jitter = 0.25\n");
    assert!(e.contains("`mocap.latency` = 0.3"), "{e}");
    assert!(e.contains("0.55 s"), "{e}");
    assert!(e.contains("estimator.max_sample_age = 0.5 s"), "{e}");
    // fly coasting a dropout longer than the estimator predicts forward.
    let e = err("[fly]\nmocap_max_age_s = 0.8\n");
    assert!(e.contains("`fly.mocap_max_age_s` = 0.8"), "{e}");
    assert!(e.contains("estimator.max_prediction = 0.5 s"), "{e}");
    assert!(Config::from_toml_str(
        "[fly]\nmocap_max_age_s = 0.8\n[estimator]\nmax_prediction = 1.0\n",
        "t"
    )
    .is_ok());
    // A link timeout not longer than the heartbeat period (1 Hz).
    let e = err("[fly.session]\nlink_timeout_s = 0.9\n");
    assert!(e.contains("`fly.session.link_timeout_s` = 0.9"), "{e}");
    assert!(e.contains("heartbeat period"), "{e}");
    assert!(e.contains("= 1 s"), "{e}");
    // The same rules apply when fly loads its settings.
    let e =
        slung::fly::run::FlySettings::from_toml_str("[fly]\nmocap_max_age_s = 0.8\n", "fly.toml")
            .unwrap_err()
            .to_string();
    assert!(
        e.contains("fly.toml") && e.contains("`fly.mocap_max_age_s` = 0.8"),
        "{e}"
    );
}

/// Out-of-range values, one per section, each naming field, value and the range.
#[test]
fn out_of_range_values_name_field_value_and_range() {
    for (toml, want) in [
        (
            "[sitl.uplink]\nloss = 1.0\n",
            "`sitl.uplink.loss` = 1: must be within [0, 1)",
        ),
        (
            "[sitl.downlink]\nlatency = -0.1\n",
            "`sitl.downlink.latency` = -0.1: must be within [0, 10]",
        ),
        (
            "[sitl.plant]\nrate_hz = 100.0\n",
            "`sitl.plant.rate_hz` = 100",
        ),
        (
            "[fly]\nmocap_max_age_s = 0.0\n",
            "`fly.mocap_max_age_s` = 0: must be within [0.01, 5]",
        ),
        (
            "[estimator]\nstale_after = 0.01\n",
            "`estimator.stale_after` = 0.01: must be >= coast_after = 0.05",
        ),
        (
            "[controller]\nupdate_rate_hz = 0.5\n",
            "`controller.update_rate_hz` = 0.5: must be within [1, 1000]",
        ),
        (
            "[limits]\nroll_max = 2.0\n",
            "`limits.roll_max` = 2: must be within [0.001, 1.5]",
        ),
    ] {
        let e = err(toml);
        assert!(e.contains(want), "{toml}: {e}");
    }
}

/// `--config A --config B`: B's keys override A's, tables merge key by key (so B may set
/// one key of a section A also sets), arrays are replaced whole; an error names the
/// files, or the one file whose syntax is bad.
#[test]
fn later_config_files_override_earlier_ones_key_by_key() {
    let layers = |a: &str, b: &str| {
        Config::from_toml_layers(&[
            ("mine.toml".to_string(), a.to_string()),
            ("identified.toml".to_string(), b.to_string()),
        ])
    };
    let cfg = layers(
        "[model]\nm_l = 0.25\ncable_length = 1.2\n[sim]\nwind_ned = [1.0, 2.0, 0.0]\n",
        "[model]\ncable_length = 1.15\n[sim]\nwind_ned = [0.5, 0.0, 0.0]\n",
    )
    .unwrap();
    assert_eq!(cfg.model.m_l, 0.25);
    assert_eq!(cfg.model.cable_length, 1.15);
    assert_eq!(cfg.sim.wind_ned, [0.5, 0.0, 0.0]);
    assert_eq!(cfg.model.m_f, Config::default().model.m_f);
    let e = layers("[model]\nm_l = 0.25\n", "[model]\nm_l = -1.0\n")
        .unwrap_err()
        .to_string();
    assert!(e.contains("mine.toml + identified.toml"), "{e}");
    assert!(e.contains("model.m_l"), "{e}");
    let e = layers("[model]\nm_l = 0.25\n", "[model\n")
        .unwrap_err()
        .to_string();
    assert!(e.starts_with("config file identified.toml:"), "{e}");
    let e = layers("[model]\nm_ll = 0.25\n", "")
        .unwrap_err()
        .to_string();
    assert!(e.contains("unknown field `m_ll`"), "{e}");
}

/// The offset-free settings are validated with the field's name.
#[test]
fn offset_free_settings_are_checked() {
    let e = err("[fly.offset_free]\ntime_constant_s = 0.0\n");
    assert!(e.contains("fly.offset_free.time_constant_s"), "{e}");
    let e = err("[sim]\nwind_ned = [0.0, 50.0, 0.0]\n");
    assert!(e.contains("sim.wind_ned[1]"), "{e}");
    let e = err("[sim.offset_free]\ntarget = \"both\"\n");
    assert!(e.contains("unknown variant `both`"), "{e}");
}
