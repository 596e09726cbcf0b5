//! `slung demo`: the built-in SITL vehicle and `slung fly` in one process, over loopback
//! MAVLink on ephemeral ports. It flies the whole sequence (take off with the load resting
//! on the ground, the paper's figure-eight, lower the load, side-step, land), prints
//! progress, and writes a run folder: the tlog of every packet `fly` sent and received,
//! `trajectory.csv`, and the ground-track and x(t) figures of the figure-eight phase.
//!
//! The tracking figures are computed on the figure-eight phase from the state `fly`
//! controlled on (the mocap estimate, as in a flight test); the SITL's truth gives the
//! load's lift-off and touchdown.

use crate::config::Config;
use crate::fly::run::{FlyOptions, FlyReport, FlySettings};
use crate::fly::Phase;
use crate::metrics::{self, Metrics, RunInfo, Tick};
use crate::model::idx;
use crate::mpc::{Controller, Reference};
use crate::sitl::server::{Server, ServerOptions};
use crate::sitl::Snapshot;
use std::future::Future;
use std::path::PathBuf;
use thiserror::Error;
use tokio::sync::mpsc;

/// What the demo flies.
pub struct DemoOptions {
    /// The controller (MPC or LQR) and the LQR used by the solver failsafe.
    pub controller: Box<dyn Controller>,
    pub lqr: Box<dyn Controller>,
    /// The trajectory flown in the tracking phase.
    pub trajectory: Box<dyn Reference>,
    /// Length of the tracking phase [s].
    pub duration_s: f64,
    /// Run folder (created): `flight.tlog`, `trajectory.csv`, figures.
    pub out_dir: PathBuf,
    /// Print `fly`'s status line while flying.
    pub status_line: bool,
    /// Fly in lockstep with the SITL (see [`crate::link::lockstep`]): as fast as both
    /// compute, and the same flight every time.
    pub lockstep: bool,
    /// Raise fly's control thread to SCHED_FIFO ([`crate::fly::realtime`]).
    pub realtime: bool,
}

/// What the demo measured.
pub struct DemoResult {
    /// Figures of the tracking phase (same keys as `slung sim`).
    pub metrics: Metrics,
    /// The report of `fly`.
    pub report: FlyReport,
    /// Highest load height above ground during the flight, from the SITL's truth [m].
    pub max_load_height_m: f64,
    /// Whether the load was back on the ground (height < 2 cm) at the end, from the truth.
    pub load_lowered: bool,
    /// Whether the vehicle ended disarmed.
    pub disarmed: bool,
    /// The offset over the last 10 s of the tracking phase (`slung sim`'s `steady_state`).
    pub steady_state: Option<metrics::SteadyState>,
    /// Files written.
    pub files: Vec<PathBuf>,
    /// The tracking phase's figures from the SITL's truth, with `--lockstep` (where fly's
    /// clock is the plant's); `None` in real time. `metrics` is fly's own view: its
    /// estimate against the reference.
    pub truth: Option<TruthFigures>,
}

/// The tracking phase against the SITL's truth, over `ticks` of fly's ticks, each paired
/// with the plant's state at that plant time (within 5 ms): mean |x − x*| of the vehicle
/// and of the load (its x against the reference's, as in [`Metrics`]) [mm], and the RMS of
/// fly's estimate's x minus the truth's, for each body [mm] (NED).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct TruthFigures {
    pub mean_abs_x_err_vehicle_mm: f64,
    pub mean_abs_x_err_load_mm: f64,
    pub estimate_x_rms_vehicle_mm: f64,
    pub estimate_x_rms_load_mm: f64,
    pub ticks: usize,
}

/// Plant time [s], vehicle x and load x, NED [m]: the SITL's truth, decimated to
/// [`TRUTH_STEP_S`].
type TruthSample = (f64, f64, f64);
/// The spacing of the kept truth samples [s].
const TRUTH_STEP_S: f64 = 0.005;

/// [`TruthFigures`] of `track` (fly's ticks, re-based: plant time `t0` + their `t`) against
/// `truth` (in time order).
fn truth_figures(track: &[Tick], t0: f64, truth: &[TruthSample]) -> Option<TruthFigures> {
    let (mut ev, mut el, mut n) = (0.0, 0.0, 0usize);
    let (mut sv, mut sl) = (0.0, 0.0);
    for k in track {
        let t = t0 + k.t;
        let i = truth.partition_point(|s| s.0 < t);
        let near = [i.checked_sub(1), Some(i)]
            .into_iter()
            .flatten()
            .filter_map(|j| truth.get(j))
            .min_by(|a, b| (a.0 - t).abs().total_cmp(&(b.0 - t).abs()));
        if let Some(&(_, xv, xl)) = near.filter(|s| (s.0 - t).abs() <= TRUTH_STEP_S) {
            ev += (xv - k.x_ref[idx::X]).abs();
            el += (xl - k.x_ref[idx::X]).abs();
            sv += (k.x[idx::X] - xv).powi(2);
            sl += (k.x[idx::XL] - xl).powi(2);
            n += 1;
        }
    }
    (n > 0).then(|| TruthFigures {
        mean_abs_x_err_vehicle_mm: ev / n as f64 * 1e3,
        mean_abs_x_err_load_mm: el / n as f64 * 1e3,
        estimate_x_rms_vehicle_mm: (sv / n as f64).sqrt() * 1e3,
        estimate_x_rms_load_mm: (sl / n as f64).sqrt() * 1e3,
        ticks: n,
    })
}

/// Why the demo could not run.
#[derive(Debug, Error)]
pub enum DemoError {
    #[error("SITL: {0}")]
    Sitl(String),
    #[error("fly: {0}")]
    Fly(String),
    #[error("cannot write {path}: {message}")]
    Output { path: String, message: String },
}

fn out_err(p: &std::path::Path, e: impl ToString) -> DemoError {
    DemoError::Output {
        path: p.display().to_string(),
        message: e.to_string(),
    }
}

/// Fly the demo until the sequence ends, or until `shutdown` completes (then `fly` hands
/// the vehicle to the autopilot's hold/land mode first, as it would on a real vehicle).
pub async fn run(
    cfg: &Config,
    opts: DemoOptions,
    shutdown: impl Future<Output = ()> + Send,
) -> Result<DemoResult, DemoError> {
    // Not generic below: compiled once in the library (see `fly::run::run`).
    run_boxed(cfg, opts, Box::pin(shutdown)).await
}

async fn run_boxed(
    cfg: &Config,
    opts: DemoOptions,
    shutdown: std::pin::Pin<Box<dyn Future<Output = ()> + Send + '_>>,
) -> Result<DemoResult, DemoError> {
    std::fs::create_dir_all(&opts.out_dir).map_err(|e| out_err(&opts.out_dir, e))?;
    let tlog = opts.out_dir.join("flight.tlog");
    // The SITL listens on an ephemeral loopback port; `fly` sends to it.
    let (trace_tx, mut trace_rx) = mpsc::unbounded_channel::<Snapshot>();
    let mut sitl_cfg = cfg.sitl.clone();
    sitl_cfg.start_airborne = false;
    let server = Server::bind(
        sitl_cfg,
        ServerOptions {
            link: "udpin:127.0.0.1:0".into(),
            trace: Some(trace_tx),
            lockstep_step_s: opts.lockstep.then(|| cfg.controller.tick_s()),
            ..ServerOptions::default()
        },
    )
    .await
    .map_err(|e| DemoError::Sitl(e.to_string()))?;
    let port = server
        .local_addr()
        .ok_or_else(|| DemoError::Sitl("no local address".into()))?
        .port();
    let mut snaps = server.subscribe();
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let sitl_task = tokio::spawn(server.run(async {
        let _ = stop_rx.await;
    }));
    // Truth summary, folded as the snapshots arrive (about 1 kHz).
    let lockstep = opts.lockstep;
    let truth = tokio::spawn(async move {
        let (mut max_h, mut last) = (0.0f64, None::<Snapshot>);
        let mut kept: Vec<TruthSample> = Vec::new();
        while let Some(s) = trace_rx.recv().await {
            max_h = max_h.max(-s.state.r_load.z);
            // Kept only where fly's clock is the plant's (decimated: bounded by the flight).
            if lockstep && kept.last().is_none_or(|k| s.t >= k.0 + TRUTH_STEP_S) {
                kept.push((s.t, s.state.r.x, s.state.r_load.x));
            }
            last = Some(s);
        }
        (max_h, last, kept)
    });
    let (cname, sname) = (opts.controller.name(), opts.controller.solver_name());
    let tname = opts.trajectory.name();
    let settings = FlySettings {
        config: cfg.clone(),
        fly: cfg.fly.clone(),
        estimator: cfg.estimator.clone(),
    };
    let fly_opts = FlyOptions {
        connect: format!("udpout:127.0.0.1:{port}"),
        mocap: None,
        arm: true,
        duration_s: opts.duration_s,
        record: Some(tlog.clone()),
        forward_mocap: false,
        status_line: opts.status_line,
        controller: opts.controller,
        lqr: opts.lqr,
        trajectory: opts.trajectory,
        bound: None,
        signing: None,
        lockstep: opts.lockstep,
        realtime: opts.realtime,
        stop_forwarding: None,
    };
    let report = crate::fly::run::run(settings, fly_opts, shutdown)
        .await
        .map_err(|e| DemoError::Fly(e.to_string()));
    // After the hand-over the autopilot lands and disarms by itself: wait for that (at
    // most 20 s), then stop the SITL.
    if report.is_ok() {
        let _ = tokio::time::timeout(std::time::Duration::from_secs(20), async {
            while snaps.borrow_and_update().armed {
                if snaps.changed().await.is_err() {
                    break;
                }
            }
        })
        .await;
    }
    tokio::time::sleep(std::time::Duration::from_millis(200)).await;
    let _ = stop_tx.send(());
    let _ = sitl_task.await;
    let (max_h, last, kept) = truth.await.unwrap_or((0.0, None, Vec::new()));
    let report = report?;
    if report.tlog_dropped > 0 {
        tracing::warn!(
            "demo: {} packets were not recorded in flight.tlog (its queue was full: a disk slower than the link)",
            report.tlog_dropped
        );
    }

    // The tracking phase, re-based to the trajectory's own time.
    let t0 = report
        .ticks
        .iter()
        .zip(&report.tick_phases)
        .find(|(_, p)| **p == Phase::Track)
        .map(|(k, _)| k.t)
        .unwrap_or(0.0);
    let track: Vec<Tick> = report
        .ticks
        .iter()
        .zip(&report.tick_phases)
        .filter(|(_, p)| **p == Phase::Track)
        .map(|(k, _)| Tick { t: k.t - t0, ..*k })
        .collect();
    let info = RunInfo {
        controller: cname,
        solver: sname,
        trajectory: &tname,
        tick_s: cfg.controller.tick_s(),
        wall_s: report.ticks.last().map(|k| k.t).unwrap_or(0.0),
    };
    let m = metrics::compute(&track, &cfg.limits, &info);
    // `kept` is empty outside lockstep: no figures there.
    let truth_figures = truth_figures(&track, t0, &kept);
    let steady_state = metrics::steady_state(&track, cfg.model.cable_length, 10.0);
    let mut files = vec![tlog];
    let csv = opts.out_dir.join("trajectory.csv");
    crate::sim::output::write_csv(&csv, &report.ticks).map_err(|e| out_err(&csv, e))?;
    files.push(csv);
    let title = "demo over MAVLink (SITL)";
    files.extend(
        crate::plots::ground_track(&opts.out_dir, &track, title)
            .map_err(|e| out_err(&opts.out_dir, e))?,
    );
    files.extend(
        crate::plots::x_of_t(&opts.out_dir, &track, title)
            .map_err(|e| out_err(&opts.out_dir, e))?,
    );
    let (load_lowered, disarmed) = match last {
        Some(s) => (-s.state.r_load.z < 0.02, !s.armed),
        None => (false, false),
    };
    Ok(DemoResult {
        metrics: m,
        report,
        max_load_height_m: max_h,
        load_lowered,
        disarmed,
        steady_state,
        files,
        truth: truth_figures,
    })
}
