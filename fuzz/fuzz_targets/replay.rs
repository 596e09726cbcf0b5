//! Fuzz the whole replay pipeline (issue 13): arbitrary bytes → the tolerant tlog reader →
//! the stamp screen and the stream rebuilding → the estimator → the controller (riccati MPC
//! and LQR, untimed, as `slung replay` runs them) → the report (JSON), and on some inputs
//! the `--out` figures and `--csv` files, written into a temporary folder.
//!
//! The first byte of the input chooses the options, the second the `--t0`; the rest is
//! the file. Inputs are capped at 8 KiB (`-max_len`, set by `scripts/fuzz-smoke.sh`): about
//! 90 records, enough for every path (tick records, the trajectory text, best fit), and
//! cheap enough to run many. Run with libFuzzer's per-input `-timeout` at a few seconds
//! (`scripts/fuzz-smoke.sh` passes FUZZ_TIMEOUT, 10 s by default; CI runs it at 5 s): every
//! stage must be bounded by the amount of input, so a hang is a failure.
//!
//! Invariants checked:
//! - no panic, and the report serialises to JSON that parses back;
//! - the replayed ticks are bounded by the records (at most 81 per record: the ticks of a
//!   file without commands come at most 1 s after a record, 80 Hz);
//! - every replayed tick time is finite, and every refused stamp is counted.

#![no_main]

use libfuzzer_sys::fuzz_target;
use slung::config::Config;
use slung::link::tlog::TlogReader;
use slung::mpc::build::{controller, SolveTime};
use slung::mpc::ControllerKind;
use slung::replay::{self, Alignment, Parallel, ReplayOptions};

fuzz_target!(|data: &[u8]| {
    let (opts, t0, file) = match data {
        [a, b, rest @ ..] => (*a, *b, rest),
        _ => return,
    };
    let cfg = Config::default();
    let (records, counts) = TlogReader::from_bytes(file.to_vec()).read_all();
    let n = records.len();
    let build = |k| {
        controller(
            &cfg.model,
            &cfg.limits,
            &cfg.controller,
            k,
            "riccati",
            SolveTime::Unlimited,
        )
        .expect("default controller")
    };
    let worker_cfg = cfg.clone();
    let r = replay::replay(
        &records,
        counts,
        ReplayOptions {
            config: cfg.clone(),
            // The MPC on an eighth of the inputs: a solve costs ~1 ms under the sanitizer,
            // the LQR microseconds, and every stage before and after is the same.
            controller: build(if opts & 64 != 0 && opts & 128 != 0 && t0 & 1 != 0 {
                ControllerKind::Mpc
            } else {
                ControllerKind::Lqr
            }),
            lqr: build(ControllerKind::Lqr),
            trajectory: (opts & 2 != 0)
                .then(|| Box::new(slung::mpc::Hover::default()) as Box<dyn slung::mpc::Reference>),
            alignment: if opts & 4 != 0 {
                Alignment::Given(t0 as f64 * 0.5 - 10.0)
            } else {
                Alignment::BestFit
            },
            reestimate: opts & 1 != 0,
            parallel: (opts & 16 != 0).then(|| Parallel {
                jobs: 2,
                build: Box::new(move || {
                    let b = |k| {
                        controller(
                            &worker_cfg.model,
                            &worker_cfg.limits,
                            &worker_cfg.controller,
                            k,
                            "riccati",
                            SolveTime::Unlimited,
                        )
                        .unwrap()
                    };
                    (b(ControllerKind::Lqr), b(ControllerKind::Lqr))
                }),
            }),
        },
    );
    assert!(
        r.ticks.len() <= 81 * n + 1,
        "{} ticks from {n} records",
        r.ticks.len()
    );
    assert!(r.ticks.iter().all(|k| k.t.is_finite()));
    assert!(r.rejected_stamps.total() <= n as u64);
    let text = r.to_json().to_string();
    let back: serde_json::Value = serde_json::from_str(&text).expect("the report is JSON");
    assert_eq!(
        back["tlog"]["rejected_stamps"]["zero"],
        r.rejected_stamps.zero
    );

    // The writers on about one input in 16 (the figures' raster encoding, a fixed cost
    // of ~2 s under the sanitizer whatever the input, would otherwise be most of the run).
    if opts & 128 != 0 && opts & (8 | 32) != 0 && t0 < 32 {
        let dir = std::env::temp_dir().join(format!("slung-fuzz-replay-{}", std::process::id()));
        if opts & 8 != 0 {
            // Figures may refuse data they cannot draw (an error, never a panic).
            let _ = replay::write_outputs(&r, &dir.join("out"), "fuzz");
        }
        if opts & 32 != 0 {
            let _ = replay::csv::export(&records, &dir.join("csv"));
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
});
