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
