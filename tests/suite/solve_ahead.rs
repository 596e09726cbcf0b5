//! `[fly] solve_ahead` (issue 16's command latency): each tick's QP solved before its
//! sample, on the estimator's prediction, and corrected through the MPC's stage-0 gain K₀
//! when the sample comes. The gain is the real solver's sensitivity; a flight solved ahead
//! tracks as one solved at each tick; its tlog replays to the commands flown. Plant time,
//! SI, NED.

use super::replay::{first_difference, run_replay_jobs};
use nalgebra::Vector3;
use slung::cli::{build_controller, build_controller_untimed};
use slung::config::Config;
use slung::demo::{self, DemoOptions, DemoResult};
use slung::fly::record::AHEAD_ARRAY_ID;
use slung::link::tlog::TlogReader;
use slung::link::MavMessage;
use slung::model::{self, idx, NX};
use slung::mpc::{ControllerKind, FigureEight, Hover};

/// K₀ against the solver itself: the command's change for a small change of each state
/// component, at a hover where no bound is active, by central differences of full QP
/// solves (Riccati and Clarabel backends).
#[test]
fn the_feedback_gain_is_the_solvers_own_sensitivity() {
    let cfg = Config::default();
    let hover = Hover::default();
    let x0 = model::hover_state(Vector3::new(0.05, -0.03, -1.45));
    for solver in ["riccati", "clarabel"] {
        let mut c = build_controller_untimed(&cfg, ControllerKind::Mpc, solver).unwrap();
        let k = c.feedback_gain().expect("the MPC has a gain");
        let mut worst = 0.0f64;
        for j in 0..NX {
            // A step of 1 mm, 1 mm/s or 1 mrad.
            let h = 1e-3;
            let (mut xp, mut xm) = (x0, x0);
            xp[j] += h;
            xm[j] -= h;
            let up = c.compute(1.0, &xp, &hover);
            let um = c.compute(1.0, &xm, &hover);
            assert_eq!(up.status.as_str(), "solved", "{solver}");
            let fd = (up.u - um.u) / (2.0 * h);
            let col = k.column(j);
            let scale = k.amax();
            let err = (fd - col).amax() / scale;
            worst = worst.max(err);
            assert!(
                err < 1e-3,
                "{solver}: state {j}: finite difference {fd:?}, K₀ {col:?} (relative {err:e})"
            );
        }
        eprintln!("{solver}: K₀ against the solver's own differences: worst {worst:e} of max |K₀|");
    }
    // The LQR's gain is its law's: u = u₀ − K (x − x*).
    let lqr = build_controller(&cfg, ControllerKind::Lqr, "riccati").unwrap();
    let k = lqr.feedback_gain().unwrap();
    let mut l = build_controller(&cfg, ControllerKind::Lqr, "riccati").unwrap();
    let mut dx = model::State::zeros();
    dx[idx::X] = 0.01;
    let du = l.compute(1.0, &(x0 + dx), &hover).u - l.compute(1.0, &x0, &hover).u;
    assert!((du - k * dx).amax() < 1e-9, "{du:?} {:?}", k * dx);
}

/// One demo (the full sequence, a `duration_s` figure-eight) in lockstep, untimed.
async fn lockstep_demo(cfg: &Config, dir: &std::path::Path, duration_s: f64) -> DemoResult {
    let opts = DemoOptions {
        controller: build_controller_untimed(cfg, ControllerKind::Mpc, "riccati").unwrap(),
        lqr: build_controller_untimed(cfg, ControllerKind::Lqr, "riccati").unwrap(),
        trajectory: Box::new(FigureEight::default()),
        duration_s,
        out_dir: dir.to_path_buf(),
        status_line: false,
        lockstep: true,
        realtime: false,
    };
    demo::run(cfg, opts, std::future::pending()).await.unwrap()
}

/// The same lockstep flight solved at each tick and solved ahead: the same tracking, to
/// 0.5 mm (the bound between the lockstep and the real-time demo); almost every
/// tick corrected from its ahead solve, and each correction the command a solve at the
/// tick gives; and replay, which solves each recorded ahead QP again and corrects it to
/// the recorded state, reproduces every command flown.
#[test]
fn a_flight_solved_ahead_tracks_as_one_solved_at_each_tick_and_replays_exactly() {
    crate::common::in_the_background(async {
        let (dir_at, dir_ahead) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
        let at_tick = Config::default();
        let mut ahead = Config::default();
        ahead.fly.solve_ahead = true;
        let (a, b) = tokio::join!(
            lockstep_demo(&at_tick, dir_at.path(), 4.0),
            lockstep_demo(&ahead, dir_ahead.path(), 4.0)
        );
        let (ma, mb) = (&a.metrics, &b.metrics);
        eprintln!(
        "at each tick: vehicle {:.3} mm, load {:.3} mm, max pitch {:.2}°; ahead: {:.3} / {:.3} mm, {:.2}°; {} of {} ticks corrected",
        ma.mean_abs_x_err_vehicle_mm,
        ma.mean_abs_x_err_load_mm,
        ma.max_pitch_deg,
        mb.mean_abs_x_err_vehicle_mm,
        mb.mean_abs_x_err_load_mm,
        mb.max_pitch_deg,
        b.report.ahead_ticks,
        b.report.ticks.len()
    );
        for r in [&a, &b] {
            assert!(r.report.failsafe.is_none(), "{:?}", r.report.failsafe);
            assert!(r.disarmed && r.load_lowered);
        }
        assert_eq!(a.report.ahead_ticks, 0);
        // Only a tick whose reference segment or cable state changed solves afresh.
        let n = b.report.ticks.len() as u64;
        assert!(
            b.report.ahead_ticks * 100 >= n * 95,
            "{} of {n}",
            b.report.ahead_ticks
        );
        assert!(
            (ma.mean_abs_x_err_vehicle_mm - mb.mean_abs_x_err_vehicle_mm).abs() <= 0.5
                && (ma.mean_abs_x_err_load_mm - mb.mean_abs_x_err_load_mm).abs() <= 0.5,
            "{ma:?}\n{mb:?}"
        );
        assert_eq!(mb.constraint_violations, ma.constraint_violations);

        // Replay: the recorded ahead solves, re-solved and corrected, give the commands flown,
        // on one thread and on two.
        let bytes = std::fs::read(dir_ahead.path().join("flight.tlog")).unwrap();
        let (records, counts) = TlogReader::from_bytes(bytes).read_all();
        let fig =
            || -> Option<Box<dyn slung::mpc::Reference>> { Some(Box::new(FigureEight::default())) };
        let seq = run_replay_jobs(&ahead, &records, counts.clone(), fig(), false, 1);
        let c = &seq.commands;
        eprintln!("replayed: {c:?}");
        assert_eq!(c.compared, b.report.ticks.len(), "{c:?}");
        // The report says how many ticks fly solved ahead and corrected.
        assert_eq!(seq.ahead_ticks.1 as u64, b.report.ahead_ticks);
        assert!(seq.ahead_ticks.0 >= seq.ahead_ticks.1 && seq.ahead_ticks.0 > 0);
        assert_eq!(
            seq.to_json()["ahead_ticks"]["corrected"],
            b.report.ahead_ticks
        );
        assert!(c.max_abs.iter().all(|d| *d <= 1e-5), "{c:?}");
        let par = run_replay_jobs(&ahead, &records, counts.clone(), fig(), false, 2);
        assert_eq!(first_difference(&par, &seq), None);
        assert_eq!(par.to_json().to_string(), seq.to_json().to_string());
        // In lockstep a tick runs exactly when its ahead solve predicted, and no bound is
        // active on this flight: the corrected command is the one a solve from the tick's own
        // state gives, to the solver's tolerance (the same file replayed without its ahead
        // records solves each tick afresh, and matches the commands flown as closely).
        let stripped: Vec<_> = records
        .iter()
        .filter(
            |r| !matches!(&r.msg, MavMessage::DEBUG_FLOAT_ARRAY(d) if d.array_id == AHEAD_ARRAY_ID),
        )
        .cloned()
        .collect();
        assert!(stripped.len() + 1000 < records.len());
        let fresh = run_replay_jobs(&ahead, &stripped, counts, fig(), false, 1);
        eprintln!("without the ahead records: {:?}", fresh.commands);
        assert_eq!(fresh.ahead_ticks, (0, 0));
        let worst = seq
            .ticks
            .iter()
            .zip(&fresh.ticks)
            .map(|(x, y)| (x.u - y.u).amax())
            .fold(0.0, f64::max);
        assert_eq!(seq.ticks.len(), fresh.ticks.len());
        assert!(worst < 1e-6, "corrected against solved afresh: {worst}");
    })
}
