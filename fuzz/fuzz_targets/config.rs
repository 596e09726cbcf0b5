//! Fuzz the configuration loaders on arbitrary UTF-8: `Config::from_toml_str` (every
//! section, `[sitl]` included: the SITL has no loader of its own) and
//! `FlySettings::from_toml_str`.
//!
//! Invariants checked:
//! - no panic, whatever the text;
//! - an `Ok` config passes `validate()` again, and so do its sections as `fly` and
//!   `Estimator::new` use them;
//! - the two loaders agree: `FlySettings` loads exactly when `Config` does, and holds the
//!   same sections;
//! - an `Ok` config serialised back to TOML loads again to the same config;
//! - every error names something (non-empty message).

#![no_main]

use libfuzzer_sys::fuzz_target;
use slung::config::Config;
use slung::estimator::Estimator;
use slung::fly::run::FlySettings;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let cfg = Config::from_toml_str(text, "fuzz.toml");
    let fly = FlySettings::from_toml_str(text, "fuzz.toml");
    match (&cfg, &fly) {
        (Ok(c), Ok(f)) => {
            c.validate().expect("a loaded Config validates");
            f.validate().expect("loaded FlySettings validate");
            assert_eq!(&f.config, c);
            assert_eq!(f.fly, c.fly);
            assert_eq!(f.estimator, c.estimator);
            Estimator::new(c.estimator.clone(), c.model).expect("a loaded estimator config");
            // Serialise and load again: the same configuration.
            let back = toml::to_string(c).expect("a loaded Config serialises");
            let again = Config::from_toml_str(&back, "round-trip.toml")
                .unwrap_or_else(|e| panic!("re-loading the serialised config: {e}\n{back}"));
            // Debug text compares every field bit for bit (NaN-safe).
            assert_eq!(format!("{c:?}"), format!("{again:?}"));
        }
        (Err(a), Err(b)) => {
            assert!(!a.to_string().is_empty());
            assert_eq!(a.to_string(), b.to_string());
        }
        (a, b) => panic!(
            "loaders disagree: Config {:?}, FlySettings {:?}",
            a.as_ref().err().map(|e| e.to_string()),
            b.as_ref().err().map(|e| e.to_string())
        ),
    }
});
