//! Scaffolding for closed-loop tests of `slung fly`'s [`run`] against the built-in SITL
//! [`Server`] over real loopback UDP on ephemeral ports: start (and restart) a SITL with
//! its true state traced at 100 Hz, build the fly options, fly, read the tlog back, and
//! check the flight envelope (Table 1) on the truth and on the wire.
//!
//! Frames and units as everywhere: NED [m], FRD body rates [rad/s], thrust [N] (on the wire
//! normalised to [0, 1] by the linear 14 N model).

#![allow(dead_code)]

use mavlink::dialects::ardupilotmega::MavMessage;
use slung::cli::build_controller;
use slung::config::Config;
use slung::fly::run::{run, FlyError, FlyOptions, FlyReport, FlySettings};
use slung::fly::Phase;
use slung::link::tlog::{TlogReader, TlogRecord};
use slung::metrics::Tick;
use slung::model::Limits;
use slung::mpc::{ControllerKind, Hover, Reference};
use slung::sitl::server::{Server, ServerOptions, SitlError};
use slung::sitl::{Sim, SitlConfig, Snapshot};
use std::path::Path;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio::sync::{oneshot, watch};
use tokio::task::JoinHandle;

/// One traced SITL sample: wall time since the test's epoch [s] (plant time in lockstep,
/// where fly's clock is the plant's) and the snapshot.
#[derive(Debug, Clone, Copy)]
pub struct Traced {
    pub wall: f64,
    pub snap: Snapshot,
}

/// A running SITL server.
pub struct Sitl {
    /// Its UDP port on 127.0.0.1.
    pub port: u16,
    /// The newest snapshot.
    pub snap: watch::Receiver<Snapshot>,
    trace: Arc<Mutex<Vec<Traced>>>,
    stop: oneshot::Sender<()>,
    task: JoinHandle<Result<Sim, SitlError>>,
    monitor: JoinHandle<()>,
}

/// Start a SITL on `link` (e.g. `udpin:127.0.0.1:0`, or a fixed port freed a moment ago:
/// the bind is retried for up to 2 s while the old socket closes). `epoch` dates the trace.
pub async fn start_sitl(cfg: SitlConfig, link: &str, epoch: Instant) -> Sitl {
    start_sitl_with(cfg, link, epoch, false).await
}

/// [`start_sitl`], in lockstep at fly's 80 Hz when `lockstep` (the trace then dated by
/// plant time, which is fly's clock).
pub async fn start_sitl_with(cfg: SitlConfig, link: &str, epoch: Instant, lockstep: bool) -> Sitl {
    let (trace_tx, mut trace_rx) = tokio::sync::mpsc::unbounded_channel::<Snapshot>();
    let mut tries = 0;
    let server = loop {
        match Server::bind(
            cfg.clone(),
            ServerOptions {
                link: link.into(),
                trace: Some(trace_tx.clone()),
                lockstep_step_s: lockstep.then_some(1.0 / 80.0),
                ..ServerOptions::default()
            },
        )
        .await
        {
            Ok(s) => break s,
            Err(e) if tries < 40 => {
                tries += 1;
                eprintln!("sitl bind {link}: {e}; retrying");
                tokio::time::sleep(Duration::from_millis(50)).await;
            }
            Err(e) => panic!("sitl bind {link}: {e}"),
        }
    };
    drop(trace_tx);
    let port = server.local_addr().map(|a| a.port()).unwrap_or(0);
    let snap = server.subscribe();
    let trace = Arc::new(Mutex::new(Vec::new()));
    let monitor = {
        let trace = trace.clone();
        tokio::spawn(async move {
            let mut last = f64::NEG_INFINITY;
            while let Some(s) = trace_rx.recv().await {
                if s.t >= last + 0.01 {
                    last = s.t;
                    let wall = if lockstep {
                        s.t
                    } else {
                        epoch.elapsed().as_secs_f64()
                    };
                    trace.lock().unwrap().push(Traced { wall, snap: s });
                }
            }
        })
    };
    let (stop, stop_rx) = oneshot::channel::<()>();
    let task = tokio::spawn(server.run(async {
        let _ = stop_rx.await;
    }));
    Sitl {
        port,
        snap,
        trace,
        stop,
        task,
        monitor,
    }
}

impl Sitl {
    /// The newest snapshot.
    pub fn last(&self) -> Snapshot {
        *self.snap.borrow()
    }

    /// Stop the server (its socket closes) and return the trace.
    pub async fn stop(self) -> Vec<Traced> {
        let _ = self.stop.send(());
        let _ = self.task.await;
        let _ = self.monitor.await;
        let t = self.trace.lock().unwrap().clone();
        t
    }

    /// Wait until `pred` holds for a snapshot, at most `timeout`; the wall time it took.
    pub async fn wait_for(
        &mut self,
        timeout: Duration,
        pred: impl Fn(&Snapshot) -> bool,
    ) -> Option<Duration> {
        let start = Instant::now();
        tokio::time::timeout(timeout, async {
            loop {
                if pred(&self.snap.borrow_and_update()) {
                    break;
                }
                if self.snap.changed().await.is_err() {
                    std::future::pending::<()>().await;
                }
            }
        })
        .await
        .ok()
        .map(|_| start.elapsed())
    }
}

/// A SITL that starts hovering at its start position with the load hanging still (armed,
/// holding position: `start_airborne`).
pub fn airborne() -> SitlConfig {
    SitlConfig {
        start_airborne: true,
        ..SitlConfig::default()
    }
}

/// [`airborne`], with the mocap samples of both bodies lost from plant time `start` for
/// `duration` [s].
pub fn airborne_with_dropout(start: f64, duration: f64) -> SitlConfig {
    let mut c = airborne();
    c.mocap.dropout_windows = vec![slung::sitl::mocap::DropoutWindow {
        start,
        duration,
        vehicle: true,
        load: true,
    }];
    c
}

/// Fly options for `connect` with the given controller; the riccati solver for the MPC and
/// the LQR baseline as the solver failsafe, so solver timing on a loaded 2-core machine does
/// not enter these tests.
pub fn fly_options(
    connect: String,
    controller: ControllerKind,
    trajectory: Box<dyn Reference>,
    duration_s: f64,
    tlog: &Path,
) -> FlyOptions {
    let cfg = Config::default();
    FlyOptions {
        connect,
        mocap: None,
        arm: false,
        duration_s,
        record: Some(tlog.to_path_buf()),
        forward_mocap: false,
        status_line: false,
        controller: build_controller(&cfg, controller, "riccati").unwrap(),
        lqr: build_controller(&cfg, ControllerKind::Lqr, "riccati").unwrap(),
        trajectory,
        bound: None,
        signing: None,
        lockstep: false,
        realtime: false,
        stop_forwarding: None,
    }
}

/// [`fly_options`] for `connect` with the LQR hovering (fly's default trajectory) for up to
/// 60 s, recording `tlog`.
pub fn hover_options(connect: String, tlog: &Path) -> FlyOptions {
    fly_options(
        connect,
        ControllerKind::Lqr,
        Box::new(Hover::default()),
        60.0,
        tlog,
    )
}

/// A finished flight against one SITL.
pub struct Flown {
    pub report: FlyReport,
    /// The SITL's last snapshot, 300 ms after fly returned.
    pub last: Snapshot,
    /// The SITL's true state at 100 Hz; `wall` on the same epoch as `fly_start`.
    pub trace: Vec<Traced>,
    /// Wall time of the start of `run` since the epoch [s]: fly's report times are
    /// seconds since then.
    pub fly_start: f64,
    pub records: Vec<TlogRecord>,
}

/// The fly time [s] at which `report` first entered `phase`.
pub fn phase_at(report: &FlyReport, phase: Phase) -> Option<f64> {
    report.phases.iter().find(|p| p.1 == phase).map(|p| p.0)
}

/// The phases of `report` in order.
pub fn phases(report: &FlyReport) -> Vec<Phase> {
    report.phases.iter().map(|p| p.1).collect()
}

impl Flown {
    /// The fly time [s] at which `phase` was first entered.
    pub fn phase_at(&self, phase: Phase) -> Option<f64> {
        phase_at(&self.report, phase)
    }

    /// The phases in order.
    pub fn phases(&self) -> Vec<Phase> {
        phases(&self.report)
    }

    /// The control ticks flown in `phase`, in order.
    pub fn ticks_in(&self, phase: Phase) -> Vec<&Tick> {
        self.report
            .ticks
            .iter()
            .zip(&self.report.tick_phases)
            .filter(|(_, p)| **p == phase)
            .map(|(t, _)| t)
            .collect()
    }

    /// Truth samples within fly times [a, b].
    pub fn truth_between(&self, a: f64, b: f64) -> Vec<Snapshot> {
        self.trace
            .iter()
            .filter(|s| s.wall >= self.fly_start + a && s.wall <= self.fly_start + b)
            .map(|s| s.snap)
            .collect()
    }
}

/// Fly with `settings` and the options `opts` builds for `connect` against a fresh SITL
/// running `sitl` (it listens on an ephemeral port; `connect` is `udpout:127.0.0.1:PORT`;
/// the options must record a tlog), Ctrl-C after `stop_after_s` of fly's clock. The
/// trajectory starts as soon as the ramp ends (`settle_s` = 0). In lockstep with the SITL
/// (see `slung::link::lockstep`): fly's clock is plant time, and the flight takes as long
/// as the two compute.
pub async fn fly_against(
    sitl: SitlConfig,
    settings: FlySettings,
    stop_after_s: f64,
    opts: impl FnOnce(String) -> FlyOptions,
) -> Flown {
    fly_against_with(sitl, settings, stop_after_s, true, opts).await
}

/// [`fly_against`] on the wall clock (real time), for what only real time shows.
pub async fn fly_against_realtime(
    sitl: SitlConfig,
    settings: FlySettings,
    stop_after_s: f64,
    opts: impl FnOnce(String) -> FlyOptions,
) -> Flown {
    fly_against_with(sitl, settings, stop_after_s, false, opts).await
}

async fn fly_against_with(
    sitl: SitlConfig,
    settings: FlySettings,
    stop_after_s: f64,
    lockstep: bool,
    opts: impl FnOnce(String) -> FlyOptions,
) -> Flown {
    let mut settings = settings;
    settings.fly.settle_s = 0.0;
    let epoch = Instant::now();
    let server = start_sitl_with(sitl, "udpin:127.0.0.1:0", epoch, lockstep).await;
    let mut opts = opts(format!("udpout:127.0.0.1:{}", server.port));
    opts.lockstep = lockstep;
    let tlog = opts.record.clone().expect("the options record a tlog");
    let fly_start = if lockstep {
        0.0
    } else {
        epoch.elapsed().as_secs_f64()
    };
    // Ctrl-C after `stop_after_s` of fly's clock: plant time in lockstep.
    let mut snap = server.snap.clone();
    let shutdown = async move {
        if lockstep {
            while snap.borrow_and_update().t < stop_after_s {
                if snap.changed().await.is_err() {
                    std::future::pending::<()>().await;
                }
            }
        } else {
            tokio::time::sleep(Duration::from_secs_f64(stop_after_s)).await;
        }
    };
    let report = tokio::time::timeout(
        Duration::from_secs_f64(stop_after_s + 10.0),
        run(settings, opts, shutdown),
    )
    .await
    .expect("fly ends after the shutdown")
    .expect("fly runs");
    // Let the SITL show where the vehicle went after the stream stopped: 300 ms of plant
    // time (in lockstep the SITL runs on in real time once fly no longer answers).
    let mut server = server;
    if lockstep {
        let end = server.last().t + 0.3;
        server
            .wait_for(Duration::from_secs(5), |s| s.t >= end)
            .await
            .expect("the SITL runs on after fly stops");
    } else {
        tokio::time::sleep(Duration::from_millis(300)).await;
    }
    let last = server.last();
    let trace = server.stop().await;
    Flown {
        report,
        last,
        trace,
        fly_start,
        records: read_tlog(&tlog),
    }
}

/// [`fly_against`] a fresh SITL running `sitl` with the [`fly_options`] for `controller`,
/// `trajectory`, `duration_s` and `tlog`, Ctrl-C after `stop_after_s`.
pub async fn fly_with(
    sitl: SitlConfig,
    settings: FlySettings,
    controller: ControllerKind,
    trajectory: Box<dyn Reference>,
    duration_s: f64,
    stop_after_s: f64,
    tlog: &Path,
) -> Flown {
    fly_against(sitl, settings, stop_after_s, |connect| {
        fly_options(connect, controller, trajectory, duration_s, tlog)
    })
    .await
}

/// Print `report`'s phases, events, failsafe and session (shown when a test fails).
pub fn print_report(report: &FlyReport) {
    eprintln!(
        "phases {:?}\nevents {:#?}\nfailsafe {:?}\nsession {}",
        report.phases, report.events, report.failsafe, report.session
    );
}

/// Check the stale-mocap failsafe of `f`, flown with `settings`, whose mocap stopped at plant
/// time `dropout_s` [s]: the failsafe is "stale mocap …", the hold came `mocap_max_age_s`
/// after the dropout (± 0.3 s; the plant clock runs ≈ 10–30 ms ahead of fly's, the SITL
/// starting first) and the land `failsafe_hold_s` after the hold (± 0.1 s). Returns the fly
/// times [s] of the hold and the land.
pub fn check_stale_mocap_failsafe(f: &Flown, settings: &FlySettings, dropout_s: f64) -> (f64, f64) {
    let r = &f.report;
    assert!(
        r.failsafe
            .as_deref()
            .unwrap_or("")
            .starts_with("stale mocap"),
        "{:?}",
        r.failsafe
    );
    let hold = f.phase_at(Phase::FailsafeHold).expect("hold");
    let land = f.phase_at(Phase::FailsafeLand).expect("land");
    assert!(
        (hold - dropout_s - settings.fly.mocap_max_age_s).abs() < 0.3,
        "hold when the newest sample is mocap_max_age_s old: {hold}"
    );
    assert!(
        (land - hold - settings.fly.failsafe_hold_s).abs() < 0.1,
        "land failsafe_hold_s later: {land}"
    );
    (hold, land)
}

/// Read a tlog back; it must read clean.
pub fn read_tlog(tlog: &Path) -> Vec<TlogRecord> {
    let (records, counts) = TlogReader::open(tlog).unwrap().read_all();
    assert!(counts.is_clean(), "tlog reads back clean: {counts:?}");
    records
}

/// `run` on `connect`, retried while the address is still held by a socket that is
/// closing (a restarted controller binding the port of the one that died).
pub async fn run_retrying_bind(
    settings: FlySettings,
    make_opts: impl Fn() -> FlyOptions,
    shutdown: impl std::future::Future<Output = ()> + Send,
) -> FlyReport {
    tokio::pin!(shutdown);
    for _ in 0..40 {
        match run(settings.clone(), make_opts(), &mut shutdown).await {
            Ok(r) => return r,
            Err(FlyError::Link(e)) => {
                eprintln!("fly bind: {e}; retrying");
                tokio::time::sleep(Duration::from_millis(50)).await;
            }
            Err(e) => panic!("fly: {e}"),
        }
    }
    panic!("fly never bound");
}

/// The flight envelope seen on the truth.
#[derive(Debug, Clone, Copy, Default)]
pub struct Envelope {
    pub samples: usize,
    pub max_roll: f64,
    pub max_pitch: f64,
    pub z_min: f64,
    pub z_max: f64,
    /// Largest horizontal distance from `centre` [m].
    pub max_horizontal: f64,
}

/// Check the truth against Table 1 (`limits`): every state finite, z within [z_min, z_max],
/// |φ|, |θ| ≤ roll_max, pitch_max (+ `attitude_margin`, for a SITL failsafe controller we do
/// not command); returns the envelope. `centre` is the point the horizontal distance is
/// measured from.
pub fn check_envelope(
    truth: &[Snapshot],
    limits: &Limits,
    attitude_margin: f64,
    centre: [f64; 3],
) -> Envelope {
    let e = envelope(truth, centre);
    assert!(
        e.max_roll <= limits.roll_max + attitude_margin,
        "|roll| {} > Table 1 {} (+{attitude_margin}): {e:?}",
        e.max_roll,
        limits.roll_max
    );
    assert!(
        e.max_pitch <= limits.pitch_max + attitude_margin,
        "|pitch| {} > Table 1 {} (+{attitude_margin}): {e:?}",
        e.max_pitch,
        limits.pitch_max
    );
    assert!(
        e.z_min >= limits.z_min && e.z_max <= limits.z_max,
        "z in [{}, {}] leaves Table 1 [{}, {}]",
        e.z_min,
        e.z_max,
        limits.z_min,
        limits.z_max
    );
    e
}

/// The envelope of `truth` (every state asserted finite), without the Table 1 checks.
pub fn envelope(truth: &[Snapshot], centre: [f64; 3]) -> Envelope {
    let mut e = Envelope {
        samples: truth.len(),
        z_min: f64::INFINITY,
        z_max: f64::NEG_INFINITY,
        ..Envelope::default()
    };
    for s in truth {
        let st = &s.state;
        let all =
            st.r.iter()
                .chain(st.v_body.iter())
                .chain(st.euler.iter())
                .chain(st.rates.iter())
                .chain(st.r_load.iter())
                .chain(st.v_load.iter())
                .chain(s.cmd.iter());
        for v in all {
            assert!(v.is_finite(), "non-finite truth at t = {}: {s:?}", s.t);
        }
        e.max_roll = e.max_roll.max(st.euler.x.abs());
        e.max_pitch = e.max_pitch.max(st.euler.y.abs());
        e.z_min = e.z_min.min(st.r.z);
        e.z_max = e.z_max.max(st.r.z);
        let d = ((st.r.x - centre[0]).powi(2) + (st.r.y - centre[1]).powi(2)).sqrt();
        e.max_horizontal = e.max_horizontal.max(d);
    }
    assert!(e.samples > 0, "no truth samples");
    e
}

/// Every SET_ATTITUDE_TARGET fly sent: type_mask 128, finite, |rates| ≤ rate_max and the
/// normalised thrust in [thrust_min, thrust_max] / 14 N (the linear model). Returns how many.
pub fn check_setpoints_on_the_wire(records: &[TlogRecord], limits: &Limits) -> usize {
    let mut n = 0;
    for r in records {
        if let MavMessage::SET_ATTITUDE_TARGET(d) = &r.msg {
            n += 1;
            assert_eq!(d.type_mask.bits(), 128, "type_mask");
            for w in [d.body_roll_rate, d.body_pitch_rate, d.body_yaw_rate] {
                assert!(
                    w.is_finite() && (w.abs() as f64) <= limits.rate_max + 1e-6,
                    "rate {w} on the wire"
                );
            }
            let f = d.thrust as f64 * 14.0;
            assert!(
                d.thrust.is_finite()
                    && f >= limits.thrust_min - 1e-4
                    && f <= limits.thrust_max + 1e-4,
                "thrust {} on the wire",
                d.thrust
            );
        }
    }
    n
}

/// Horizontal and vertical error of the truth from `p` over `truth`: (worst 3-D, mean 3-D).
pub fn error_from(truth: &[Snapshot], p: [f64; 3]) -> (f64, f64) {
    let errs: Vec<f64> = truth
        .iter()
        .map(|s| {
            ((s.state.r.x - p[0]).powi(2)
                + (s.state.r.y - p[1]).powi(2)
                + (s.state.r.z - p[2]).powi(2))
            .sqrt()
        })
        .collect();
    let worst = errs.iter().copied().fold(0.0, f64::max);
    let mean = errs.iter().sum::<f64>() / errs.len().max(1) as f64;
    (worst, mean)
}

/// Threads of this process named `name` (Linux: /proc/self/task/*/comm); 0 elsewhere.
pub fn threads_named(name: &str) -> usize {
    std::fs::read_dir("/proc/self/task")
        .map(|d| {
            d.filter_map(|e| e.ok())
                .filter(|e| {
                    std::fs::read_to_string(e.path().join("comm"))
                        .map(|c| c.trim() == name)
                        .unwrap_or(false)
                })
                .count()
        })
        .unwrap_or(0)
}

/// Fly the figure-eight `f8` in lockstep against `sitl` with `cfg` (its `[fly]` and
/// `[estimator]`; the MPC on riccati, the LQR as its failsafe, both under `cfg`'s limits)
/// for `duration_s` of track: the tracking figures of the Track phase, on fly's estimate.
/// A failsafe fails the test.
pub async fn figure_eight_track(
    sitl: SitlConfig,
    cfg: Config,
    f8: slung::mpc::FigureEight,
    duration_s: f64,
) -> slung::metrics::Metrics {
    let dir = tempfile::tempdir().unwrap();
    let tlog = dir.path().join("f8.tlog");
    let settings = FlySettings {
        fly: cfg.fly.clone(),
        estimator: cfg.estimator.clone(),
        config: cfg.clone(),
    };
    let f = fly_against(sitl, settings, duration_s + 4.0, |connect| {
        let mut o = fly_options(
            connect,
            ControllerKind::Mpc,
            Box::new(f8),
            duration_s,
            &tlog,
        );
        o.controller = build_controller(&cfg, ControllerKind::Mpc, "riccati").unwrap();
        o.lqr = build_controller(&cfg, ControllerKind::Lqr, "riccati").unwrap();
        o
    })
    .await;
    assert!(f.report.failsafe.is_none(), "{:?}", f.report.failsafe);
    let track: Vec<Tick> = f.ticks_in(Phase::Track).into_iter().copied().collect();
    let info = slung::metrics::RunInfo {
        controller: "mpc",
        solver: "riccati",
        trajectory: "figure8",
        tick_s: cfg.controller.tick_s(),
        wall_s: 0.0,
    };
    slung::metrics::compute(&track, &cfg.limits, &info)
}
