//! The simulated motion capture (`sitl::mocap`) against its settings: rate, noise σ,
//! latency and stamps, dropouts, outlier fraction and size, the camera-volume border,
//! duplicates, determinism from the seed, and config validation.

use nalgebra::Vector3;
use slung::model::{self, Params};
use slung::sitl::mocap::{CameraVolume, DropoutWindow, Mocap, MocapConfig, MocapFrame};

const DT: f64 = 1.0 / 400.0;

/// Vehicle at `r(t)`, level, the load 1 m below; observed at 400 Hz for `secs` seconds.
fn collect(cfg: MocapConfig, secs: f64, r: impl Fn(f64) -> Vector3<f64>) -> Vec<MocapFrame> {
    let p = Params::default();
    let mut m = Mocap::new(cfg).unwrap();
    let mut out = Vec::new();
    let n = (secs / DT).round() as usize;
    for k in 0..=n {
        let t = k as f64 * DT;
        let x = model::hover_state(r(t));
        m.observe_state(t, &x, &p);
        while let Some(f) = m.poll(t) {
            out.push(f);
        }
    }
    // Drain what is still in flight.
    while let Some(f) = m.poll(f64::INFINITY) {
        out.push(f);
    }
    out
}

fn still(_t: f64) -> Vector3<f64> {
    Vector3::new(0.5, -0.2, -1.5)
}

#[test]
fn rate_noise_latency_and_stamps() {
    let cfg = MocapConfig {
        latency: 0.02,
        ..MocapConfig::default()
    };
    let frames = collect(cfg.clone(), 10.0, still);
    // 200 Hz over 10 s, both ends included.
    assert_eq!(frames.len(), 2001);
    let (mut s2, mut n) = (0.0, 0);
    for f in &frames {
        assert_eq!(
            f.t_stamp,
            Some(f.t_true),
            "stamped with the plant time it was true"
        );
        assert!((f.t_delivery - f.t_true - 0.02).abs() < 1e-12);
        let v = f.vehicle.unwrap();
        let e = v.position - still(0.0);
        let el = f.load.unwrap() - (still(0.0) + Vector3::new(0.0, 0.0, 1.0));
        s2 += e.norm_squared() + el.norm_squared();
        n += 6;
        assert!(!f.vehicle_outlier && !f.load_outlier && !f.duplicate);
    }
    let sigma = (s2 / n as f64).sqrt();
    assert!((sigma - 1e-3).abs() < 0.05e-3, "measured σ {sigma}");
    // Consecutive stamps 5 ms apart, delivered in order.
    for w in frames.windows(2) {
        assert!((w[1].t_true - w[0].t_true - 0.005).abs() < 1e-9);
        assert!(w[1].t_delivery >= w[0].t_delivery);
    }
    assert_eq!(frames[2].time_usec(), Some(10_000));
    let unstamped = collect(
        MocapConfig {
            stamped: false,
            ..cfg
        },
        0.1,
        still,
    );
    assert!(unstamped
        .iter()
        .all(|f| f.t_stamp.is_none() && f.time_usec().is_none()));
}

#[test]
fn deterministic_from_the_seed() {
    let cfg = MocapConfig {
        outlier_fraction: 0.05,
        dropout_probability: 0.05,
        latency_jitter: 0.01,
        duplicate_fraction: 0.05,
        ..MocapConfig::default()
    };
    let a = collect(cfg.clone(), 2.0, still);
    let b = collect(cfg.clone(), 2.0, still);
    assert_eq!(a, b);
    let c = collect(MocapConfig { seed: 2, ..cfg }, 2.0, still);
    assert_ne!(a, c);
}

#[test]
fn noise_does_not_depend_on_the_fault_settings() {
    // Separate random streams: switching outliers on changes only the outlier samples.
    let clean = collect(MocapConfig::default(), 5.0, still);
    let dirty = collect(
        MocapConfig {
            outlier_fraction: 0.02,
            ..MocapConfig::default()
        },
        5.0,
        still,
    );
    assert_eq!(clean.len(), dirty.len());
    for (c, d) in clean.iter().zip(&dirty) {
        if !d.vehicle_outlier {
            assert_eq!(c.vehicle, d.vehicle);
        }
        if !d.load_outlier {
            assert_eq!(c.load, d.load);
        }
    }
}

#[test]
fn outliers_have_the_configured_fraction_and_size() {
    let cfg = MocapConfig {
        outlier_fraction: 0.01,
        outlier_min: 0.3,
        outlier_max: 1.0,
        ..MocapConfig::default()
    };
    let frames = collect(cfg, 100.0, still);
    let mut n = 0;
    for f in &frames {
        if f.vehicle_outlier {
            n += 1;
            let d = (f.vehicle.unwrap().position - still(0.0)).norm();
            assert!((0.29..=1.01).contains(&d), "outlier size {d}");
        }
        if f.load_outlier {
            n += 1;
            let d = (f.load.unwrap() - still(0.0) - Vector3::new(0.0, 0.0, 1.0)).norm();
            assert!((0.29..=1.01).contains(&d), "outlier size {d}");
        }
    }
    // 2 × 20001 samples at 1 %: 400 ± 4σ (σ ≈ 20).
    assert!((320..=480).contains(&n), "{n} outliers");
}

#[test]
fn dropouts_random_and_scheduled() {
    let cfg = MocapConfig {
        dropout_windows: vec![DropoutWindow {
            start: 1.0,
            duration: 0.3,
            vehicle: true,
            load: false,
        }],
        ..MocapConfig::default()
    };
    let frames = collect(cfg, 2.0, still);
    for f in &frames {
        let in_window = f.t_true >= 1.0 && f.t_true < 1.3;
        assert_eq!(f.vehicle.is_none(), in_window, "at {}", f.t_true);
        assert!(f.load.is_some());
    }
    let frames = collect(
        MocapConfig {
            dropout_probability: 0.1,
            ..MocapConfig::default()
        },
        50.0,
        still,
    );
    let lost = frames.iter().filter(|f| f.vehicle.is_none()).count() as f64;
    // Frames with both bodies lost are not delivered at all (p = 1 %).
    let total = 10_001.0;
    let frac = (lost + (total - frames.len() as f64)) / total;
    assert!((frac - 0.1).abs() < 0.015, "lost fraction {frac}");
}

#[test]
fn camera_volume_border_is_spurious_and_outside_is_unseen() {
    let vol = CameraVolume {
        min: [-2.0, -2.0, -3.0],
        max: [2.0, 2.0, 0.5],
        border: 0.3,
        spurious_fraction: 0.5,
        spurious_min: 0.05,
        spurious_max: 0.2,
    };
    let cfg = MocapConfig {
        volume: Some(vol),
        ..MocapConfig::default()
    };
    // Fly along x from the middle through the border band and out of the volume.
    let frames = collect(cfg, 3.0, |t| Vector3::new(t, 0.0, -1.5));
    let (mut border, mut spurious) = (0, 0);
    for f in &frames {
        let x = f.t_true;
        if x > 2.0 {
            assert!(f.vehicle.is_none(), "seen outside the volume at x = {x}");
        } else if x > 1.7 {
            border += 1;
            spurious += f.vehicle_outlier as i32;
        } else {
            assert!(!f.vehicle_outlier, "spurious in the middle at x = {x}");
        }
    }
    assert!(border > 50);
    let frac = spurious as f64 / border as f64;
    assert!((0.3..0.7).contains(&frac), "spurious fraction {frac}");
}

#[test]
fn jitter_reorders_and_duplicates_repeat() {
    let cfg = MocapConfig {
        latency: 0.005,
        latency_jitter: 0.012,
        duplicate_fraction: 0.1,
        ..MocapConfig::default()
    };
    let frames = collect(cfg, 5.0, still);
    let reordered = frames
        .windows(2)
        .filter(|w| w[1].t_true < w[0].t_true)
        .count();
    assert!(reordered > 100, "{reordered} reorderings");
    let dups: Vec<_> = frames.iter().filter(|f| f.duplicate).collect();
    assert!(
        (60..=140).contains(&dups.len()),
        "{} duplicates",
        dups.len()
    );
    for d in dups {
        let orig = frames
            .iter()
            .find(|f| !f.duplicate && f.t_true == d.t_true)
            .expect("the original");
        assert_eq!(orig.vehicle, d.vehicle);
        assert!(d.t_delivery >= orig.t_delivery);
    }
}

#[test]
fn config_is_validated_and_strict() {
    assert!(MocapConfig::default().validate("mocap").is_ok());
    let bad = MocapConfig {
        outlier_max: 0.1,
        ..MocapConfig::default()
    };
    let e = Mocap::new(bad).unwrap_err();
    assert_eq!(e.field, "mocap.outlier_max");
    let bad = MocapConfig {
        rate_hz: f64::NAN,
        ..MocapConfig::default()
    };
    assert_eq!(bad.validate("mocap").unwrap_err().field, "mocap.rate_hz");
    let parsed: MocapConfig = toml::from_str(
        "rate_hz = 100.0\n[[dropout_windows]]\nstart = 2.0\nduration = 0.3\n[volume]\nmin = [-1.0, -1.0, -2.0]\nmax = [1.0, 1.0, 0.0]\nborder = 0.2\nspurious_fraction = 0.1\nspurious_min = 0.05\nspurious_max = 0.3\n",
    )
    .unwrap();
    assert_eq!(parsed.rate_hz, 100.0);
    assert!(parsed.dropout_windows[0].vehicle && parsed.dropout_windows[0].load);
    assert!(parsed.validate("mocap").is_ok());
    let err = toml::from_str::<MocapConfig>("rate = 100.0\n").unwrap_err();
    assert!(err.to_string().contains("rate"), "{err}");
    let s = toml::to_string(&parsed).unwrap();
    assert_eq!(toml::from_str::<MocapConfig>(&s).unwrap(), parsed);
}
