//! The command line (clap): parses arguments, loads the configuration, builds what each
//! subcommand needs from the library, and prints. The top layer: nothing imports it.

use crate::config::{Config, LoadError};
use crate::mpc::{self, reference, Controller, ControllerKind};
use crate::sim;
use clap::{Args, Parser, Subcommand};
use std::path::{Path, PathBuf};
use thiserror::Error;

/// Offboard MPC for a multirotor carrying a heavy slung load (Notter et al., 2016).
///
/// Units are SI; frames are NED inertial (z down, height = −z) and FRD body.
#[derive(Debug, Parser)]
#[command(name = "slung", version, about, long_about = None)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Option<Command>,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Closed loop in process (no network): the paper's simulation of section 4.
    Sim(SimArgs),
    /// Evaluate the controller once at a given state and time, for diagnosis.
    Control(ControlArgs),
    /// Serve the built-in simulated vehicle (plant + PX4/ArduPilot autopilot) over MAVLink.
    Sitl(SitlArgs),
    /// The built-in demo (the default): SITL and `fly` in one process over loopback
    /// MAVLink, flying take-off with the load, the figure-eight, lowering and landing.
    Demo(DemoArgs),
    /// Fly a PX4 or ArduPilot vehicle with the slung load over MAVLink (offboard control).
    Fly(FlyArgs),
    /// Re-run the estimator and a controller on a recorded flight (.tlog), open loop, and
    /// report tracking, recomputed vs recorded commands, phases, failsafes and the link.
    Replay(ReplayArgs),
}

#[derive(Debug, Args)]
pub struct ReplayArgs {
    /// The tlog (from `slung fly --record`, pymavlink, MAVProxy, QGroundControl).
    pub file: PathBuf,
    /// Controller re-run on the data.
    #[arg(long, value_enum, default_value = "mpc")]
    pub controller: ControllerKind,
    /// QP solver backend for the MPC.
    #[arg(long, default_value = "riccati")]
    pub solver: String,
    /// TOML configuration (the one flown, or other weights to compare).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// The reference: `figure8`, `hover`, or a CSV file. Default: the trajectory that
    /// `slung fly` recorded in the tlog, else the config's figure8. fly's tick records give
    /// its start; for other tlogs it is aligned by --t0 or by best fit.
    #[arg(long)]
    pub trajectory: Option<String>,
    /// Start of the trajectory on the replay clock [s] (tlogs without fly's tick records).
    #[arg(long, allow_hyphen_values = true)]
    pub t0: Option<f64>,
    /// Feed the controller the re-run estimator's state instead of the recorded one.
    #[arg(long)]
    pub reestimate: bool,
    /// Threads that solve the recorded ticks (default: one per core; 1 = this thread).
    /// The report is the same, byte for byte, for any number. Files with fly's tick
    /// records only, without --reestimate (otherwise each command feeds the next state).
    #[arg(long, value_parser = clap::value_parser!(u16).range(1..=256))]
    pub jobs: Option<u16>,
    /// Print exactly one line of JSON (the `slung sim` keys plus replay's sections).
    #[arg(long)]
    pub json: bool,
    /// Write trajectory.csv and the figures here.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Write one CSV per message type here.
    #[arg(long)]
    pub csv: Option<PathBuf>,
}

#[derive(Debug, Args)]
pub struct DemoArgs {
    /// Controller: the constrained MPC (section 3) or the LQR baseline (section 4.1).
    #[arg(long, value_enum, default_value = "mpc")]
    pub controller: ControllerKind,
    /// QP solver backend for the MPC.
    #[arg(long, default_value = "riccati")]
    pub solver: String,
    /// Reference of the tracking phase: `figure8`, `hover`, or a CSV file.
    #[arg(long, default_value = "figure8")]
    pub trajectory: String,
    /// Length of the tracking phase [s].
    #[arg(long, default_value_t = 35.0)]
    pub duration: f64,
    /// TOML configuration (`[sitl]` configures the simulated vehicle, `[fly]` the flight).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Run folder for the tlog, trajectory.csv and the figures.
    #[arg(long, default_value = "runs/demo")]
    pub out: PathBuf,
    /// Print exactly one line of JSON (the `slung sim` keys, on the tracking phase).
    #[arg(long)]
    pub json: bool,
    /// Simulated autopilot: PX4 (default) or ArduPilot (with GUID_OPTIONS = 8, thrust as
    /// thrust, ATC_ANGLE_BOOST = 0 and MOT_BAT_VOLT_MAX = 0, so that `fly` accepts it).
    #[arg(long, value_enum, default_value = "px4")]
    pub autopilot: AutopilotArg,
}

impl Default for DemoArgs {
    fn default() -> Self {
        DemoArgs {
            controller: ControllerKind::Mpc,
            solver: "riccati".into(),
            trajectory: "figure8".into(),
            duration: 35.0,
            config: None,
            out: PathBuf::from("runs/demo"),
            json: false,
            autopilot: AutopilotArg::Px4,
        }
    }
}

/// Autopilot personality of the SITL.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum AutopilotArg {
    Px4,
    Ardupilot,
}

#[derive(Debug, Args)]
pub struct SitlArgs {
    /// Vehicle link, in the mavlink address syntax (`udpout:HOST:PORT`, `udpin:HOST:PORT`).
    /// The default is where PX4's own SITL sends, and where `slung fly` listens.
    #[arg(long, default_value = crate::sitl::server::DEFAULT_LINK)]
    pub connect: String,
    /// Behave like PX4 (default) or ArduPilot.
    #[arg(long, value_enum)]
    pub autopilot: Option<AutopilotArg>,
    /// TOML configuration file; the `[sitl]` section configures the vehicle.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Send the mocap stream (ATT_POS_MOCAP) to this address instead of the vehicle link.
    #[arg(long)]
    pub mocap_out: Option<String>,
    /// Start hovering at the figure-eight's first point with the load hanging still.
    #[arg(long)]
    pub start_airborne: bool,
    /// Run the plant clock K times faster than real time (the peer must honour the same
    /// clock; `slung demo` does).
    #[arg(long)]
    pub speed: Option<f64>,
    /// Obey commands and setpoints only from this GCS system id (repeat for several;
    /// default: `[sitl.autopilot] gcs_sysids`, empty = any). Others are counted and logged.
    #[arg(long = "gcs-sysid", value_name = "ID")]
    pub gcs_sysid: Vec<u8>,
    #[command(flatten)]
    pub signing: SigningArgs,
}

/// MAVLink 2 signing options of `fly` and `sitl`. The key is never given on the command
/// line itself: it is read from a file or from the environment.
#[derive(Debug, Args, Clone, Default)]
pub struct SigningArgs {
    /// Sign our frames and verify incoming ones with the key in this file: 64 hex digits
    /// (32 bytes), readable by the owner only. Without it the key comes from the
    /// environment variable SLUNG_SIGNING_KEY (64 hex digits), else from `[signing]
    /// key_file`; no key at all: unsigned.
    #[arg(long, value_name = "PATH")]
    pub signing_key_file: Option<PathBuf>,
    /// Link id stamped on our signed frames [default: 1 for fly, 0 for sitl, or `[signing]
    /// link_id`].
    #[arg(long, value_name = "N")]
    pub signing_link_id: Option<u8>,
    /// With a key: accept unsigned frames too. Default: reject every unsigned frame except
    /// RADIO_STATUS, as the MAVLink signing spec allows.
    #[arg(long)]
    pub accept_unsigned: bool,
}

impl SigningArgs {
    /// The signing configuration (flags over SLUNG_SIGNING_KEY over `[signing]`); logs a
    /// warning for a key file readable by others.
    pub fn resolve(
        &self,
        section: &crate::link::signing::SigningSettings,
        default_link_id: u8,
    ) -> Result<Option<crate::link::signing::SigningConfig>, CliError> {
        let (cfg, warnings) = crate::link::signing::resolve(
            self.signing_key_file.as_deref(),
            self.signing_link_id,
            self.accept_unsigned,
            section,
            default_link_id,
        )
        .map_err(CliError::Usage)?;
        for w in warnings {
            tracing::warn!("{w}");
            eprintln!("warning: {w}");
        }
        Ok(cfg)
    }
}

#[derive(Debug, Args)]
pub struct FlyArgs {
    /// Vehicle link: `udpin:HOST:PORT`, `udpout:HOST:PORT`, `tcpout:HOST:PORT` or
    /// `serial:PORT:BAUD`.
    #[arg(long, default_value = "udpin:0.0.0.0:14540")]
    pub connect: String,
    /// Separate motion-capture link (ATT_POS_MOCAP); mocap may also arrive on the vehicle link.
    #[arg(long)]
    pub mocap: Option<String>,
    /// Arm the vehicle (MAV_CMD_COMPONENT_ARM_DISARM). Without it slung never arms: the
    /// pilot arms.
    #[arg(long)]
    pub arm: bool,
    /// Reference: `figure8` (eq. 39), `hover`, or a CSV file of `t,x,y,z[,yaw]` rows.
    #[arg(long, default_value = "figure8")]
    pub trajectory: String,
    /// How long the trajectory is flown [s].
    #[arg(long, default_value_t = 35.0)]
    pub duration: f64,
    /// Controller: the constrained MPC (section 3) or the LQR baseline (section 4.1).
    #[arg(long, value_enum, default_value = "mpc")]
    pub controller: ControllerKind,
    /// QP solver backend for the MPC.
    #[arg(long, default_value = "riccati")]
    pub solver: String,
    /// TOML configuration: the sections of config/default.toml plus `[fly]` and `[estimator]`.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Record every packet in and out to this .tlog (pymavlink / MAVExplorer readable).
    #[arg(long)]
    pub record: Option<PathBuf>,
    /// Forward the vehicle's mocap pose to the autopilot as ODOMETRY (for PX4's EKF2).
    #[arg(long)]
    pub forward_mocap: bool,
    /// No status line on stderr.
    #[arg(long)]
    pub quiet: bool,
    #[command(flatten)]
    pub signing: SigningArgs,
}

/// Options shared by the commands that build a controller.
#[derive(Debug, Args, Clone)]
pub struct ControllerArgs {
    /// Controller: the LQR baseline (section 4.1) or the constrained MPC (section 3).
    #[arg(long, value_enum, default_value = "lqr")]
    pub controller: ControllerKind,
    /// QP solver backend for the MPC: `riccati` (structure-exploiting interior point,
    /// the default) or `clarabel` (general sparse interior point).
    #[arg(long, default_value = "riccati")]
    pub solver: String,
    /// Reference: `figure8` (eq. 39), `hover`, or a CSV file of `t,x,y,z[,yaw]` rows.
    #[arg(long, default_value = "figure8")]
    pub trajectory: String,
    /// TOML configuration file (defaults: the paper's values, see config/default.toml).
    #[arg(long)]
    pub config: Option<PathBuf>,
}

#[derive(Debug, Args)]
pub struct SimArgs {
    #[command(flatten)]
    pub common: ControllerArgs,
    /// Simulated duration [s].
    #[arg(long, default_value_t = 35.0)]
    pub duration: f64,
    /// Output folder for trajectory.csv and the figures (default `runs/sim` when not --json).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print exactly one line of JSON with the metrics, and nothing else on stdout.
    #[arg(long)]
    pub json: bool,
    /// Feedback: the ideal plant state (paper section 4), or the truth through the
    /// simulated mocap (`[mocap]`) and the estimator (`[estimator]`).
    #[arg(long, value_enum, default_value = "ideal")]
    pub sensors: sim::Sensors,
}

#[derive(Debug, Args)]
pub struct ControlArgs {
    #[command(flatten)]
    pub common: ControllerArgs,
    /// The state x, y, z, u, v, w, phi, theta, psi, xL, yL, uL, vL (SI, radians, NED/FRD).
    #[arg(long, allow_hyphen_values = true)]
    pub state: String,
    /// Time along the reference [s].
    #[arg(long, default_value_t = 0.0)]
    pub time: f64,
}

/// Why a command failed. Printed as one line naming what was wrong.
#[derive(Debug, Error)]
pub enum CliError {
    #[error(transparent)]
    Config(#[from] LoadError),
    #[error(transparent)]
    Reference(#[from] reference::CsvError),
    #[error("{0}")]
    Usage(String),
    #[error("{0}")]
    Controller(String),
    #[error("fly: {0}")]
    Fly(String),
    #[error(transparent)]
    Plot(#[from] sim::plots::PlotError),
    #[error("cannot write {path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> CliError + '_ {
    move |source| CliError::Io {
        path: path.display().to_string(),
        source,
    }
}

/// Build the controller named on the command line.
pub fn build_controller(
    cfg: &Config,
    kind: ControllerKind,
    solver: &str,
) -> Result<Box<dyn Controller>, CliError> {
    match kind {
        ControllerKind::Lqr => {
            let lqr = mpc::Lqr::new(
                &cfg.model,
                &cfg.limits,
                &cfg.controller.q_x,
                &cfg.controller.q_u,
            )
            .map_err(|e| CliError::Controller(e.to_string()))?;
            Ok(Box::new(mpc::LqrController::new(lqr, cfg.limits)))
        }
        ControllerKind::Mpc => {
            let lqr = mpc::Lqr::new(
                &cfg.model,
                &cfg.limits,
                &cfg.controller.q_x,
                &cfg.controller.q_u,
            )
            .map_err(|e| CliError::Controller(e.to_string()))?;
            let problem = mpc::config::mpc_problem(&cfg.model, &cfg.limits, &cfg.controller);
            let backend = build_solver(&problem, solver)?;
            Ok(Box::new(mpc::MpcController::new(
                problem,
                backend,
                lqr,
                cfg.limits,
                cfg.controller.fallback_plan_s,
            )))
        }
    }
}

/// As [`build_controller`], without the solver's wall-clock limit: for `slung replay`,
/// whose results must depend on the data only.
pub fn build_controller_untimed(
    cfg: &Config,
    kind: ControllerKind,
    solver: &str,
) -> Result<Box<dyn Controller>, CliError> {
    if kind == ControllerKind::Lqr {
        return build_controller(cfg, kind, solver);
    }
    let lqr = mpc::Lqr::new(
        &cfg.model,
        &cfg.limits,
        &cfg.controller.q_x,
        &cfg.controller.q_u,
    )
    .map_err(|e| CliError::Controller(e.to_string()))?;
    let mut problem = mpc::config::mpc_problem(&cfg.model, &cfg.limits, &cfg.controller);
    problem.time_limit_s = f64::INFINITY;
    let backend = build_solver(&problem, solver)?;
    Ok(Box::new(mpc::MpcController::new(
        problem,
        backend,
        lqr,
        cfg.limits,
        cfg.controller.fallback_plan_s,
    )))
}

/// The QP backends `--solver` accepts.
pub const SOLVERS: [&str; 2] = ["clarabel", "riccati"];

/// Build the QP backend named by `--solver`.
pub fn build_solver(
    problem: &mpc::MpcProblem,
    name: &str,
) -> Result<Box<dyn mpc::QpSolver>, CliError> {
    match name {
        "clarabel" => Ok(Box::new(
            mpc::clarabel_qp::ClarabelQp::new(problem)
                .map_err(|e| CliError::Controller(e.to_string()))?,
        )),
        "riccati" => Ok(Box::new(mpc::riccati::RiccatiQp::new(problem))),
        other => Err(CliError::Usage(format!(
            "--solver {other}: unknown QP solver; available: {}",
            SOLVERS.join(", ")
        ))),
    }
}

fn run_sim(a: SimArgs) -> Result<(), CliError> {
    let cfg = Config::load(a.common.config.as_deref())?;
    if !(a.duration.is_finite() && a.duration > 0.0 && a.duration <= 3600.0) {
        return Err(CliError::Usage(format!(
            "--duration {}: must be within (0, 3600] s",
            a.duration
        )));
    }
    let reference = reference::from_name(&a.common.trajectory, &cfg.figure8, &cfg.hover)?;
    let mut controller = build_controller(&cfg, a.common.controller, &a.common.solver)?;
    let result = sim::run_with(
        &cfg,
        controller.as_mut(),
        reference.as_ref(),
        a.duration,
        a.sensors,
    )
    .map_err(|e| CliError::Controller(e.to_string()))?;
    let out = match (&a.out, a.json) {
        (Some(d), _) => Some(d.clone()),
        (None, false) => Some(PathBuf::from("runs/sim")),
        (None, true) => None,
    };
    let mut written = Vec::new();
    if let Some(dir) = &out {
        std::fs::create_dir_all(dir).map_err(io_err(dir))?;
        let csv = dir.join("trajectory.csv");
        sim::output::write_csv(&csv, &result.ticks).map_err(io_err(&csv))?;
        written.push(csv);
        let title = format!(
            "{} on {}",
            result.metrics.controller.to_uppercase(),
            result.metrics.trajectory
        );
        written.extend(sim::plots::ground_track(dir, &result.ticks, &title)?);
        written.extend(sim::plots::x_of_t(dir, &result.ticks, &title)?);
    }
    if a.json {
        let mut v = serde_json::to_value(&result.metrics).expect("metrics serialise");
        v["sensors"] = serde_json::to_value(a.sensors).expect("serialise");
        if let Some(s) = &result.sensors {
            v["estimator"] = serde_json::to_value(s).expect("serialise");
        }
        println!("{v}");
    } else {
        println!("{}", sim::output::summary(&result.metrics));
        if let Some(s) = &result.sensors {
            println!(
                "estimator: velocity RMS vehicle {:.1} cm/s, load {:.1} cm/s; {} samples rejected",
                s.vel_rms_vehicle * 100.0,
                s.vel_rms_load * 100.0,
                s.rejected
            );
        }
        for p in written {
            println!("wrote {}", p.display());
        }
    }
    Ok(())
}

/// Parse `--state`: 13 comma-separated finite numbers.
pub fn parse_state(s: &str) -> Result<crate::model::State, CliError> {
    let names = [
        "x", "y", "z", "u", "v", "w", "phi", "theta", "psi", "xL", "yL", "uL", "vL",
    ];
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    if parts.len() != 13 {
        return Err(CliError::Usage(format!(
            "--state needs 13 comma-separated values ({}), got {}",
            names.join(","),
            parts.len()
        )));
    }
    let mut x = crate::model::State::zeros();
    for (i, p) in parts.iter().enumerate() {
        let v: f64 = p.parse().map_err(|_| {
            CliError::Usage(format!("--state: {} = `{p}` is not a number", names[i]))
        })?;
        if !v.is_finite() {
            return Err(CliError::Usage(format!(
                "--state: {} = `{p}` is not finite",
                names[i]
            )));
        }
        x[i] = v;
    }
    Ok(x)
}

fn run_control(a: ControlArgs) -> Result<(), CliError> {
    let cfg = Config::load(a.common.config.as_deref())?;
    let x = parse_state(&a.state)?;
    if !a.time.is_finite() {
        return Err(CliError::Usage(format!(
            "--time {}: must be finite",
            a.time
        )));
    }
    let reference = reference::from_name(&a.common.trajectory, &cfg.figure8, &cfg.hover)?;
    let mut controller = build_controller(&cfg, a.common.controller, &a.common.solver)?;
    let started = std::time::Instant::now();
    let cmd = controller.compute(a.time, &x, reference.as_ref());
    let solve_ms = started.elapsed().as_secs_f64() * 1e3;
    let out = serde_json::json!({
        "p": cmd.u[0],
        "q": cmd.u[1],
        "r": cmd.u[2],
        "thrust_n": cmd.u[3],
        "status": cmd.status.as_str(),
        "iterations": cmd.iterations,
        "solve_ms": solve_ms,
        "fallback": cmd.fallback,
        "controller": controller.name(),
        "solver": controller.solver_name(),
    });
    println!("{out}");
    Ok(())
}

fn run_sitl(a: SitlArgs) -> Result<(), CliError> {
    let cfg = Config::load(a.config.as_deref())?;
    let mut sc = cfg.sitl.clone();
    if let Some(p) = a.autopilot {
        sc.autopilot.personality = match p {
            AutopilotArg::Px4 => crate::sitl::autopilot::Personality::Px4,
            AutopilotArg::Ardupilot => crate::sitl::autopilot::Personality::Ardupilot,
        };
    }
    if a.start_airborne {
        sc.start_airborne = true;
    }
    if let Some(k) = a.speed {
        sc.speed = k;
    }
    if !a.gcs_sysid.is_empty() {
        sc.autopilot.gcs_sysids = a.gcs_sysid.clone();
    }
    sc.validate("sitl")
        .map_err(|e| CliError::Usage(e.to_string()))?;
    let signing = a
        .signing
        .resolve(&cfg.signing, crate::link::signing::SITL_DEFAULT_LINK_ID)?;
    init_logging();
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .map_err(|e| CliError::Controller(format!("cannot start the async runtime: {e}")))?;
    rt.block_on(async move {
        let mut opts = crate::sitl::server::ServerOptions {
            link: a.connect.clone(),
            mocap_out: a.mocap_out.clone(),
            ..Default::default()
        };
        opts.link_options.signing = signing.clone();
        let server = crate::sitl::server::Server::bind(sc, opts)
            .await
            .map_err(|e| CliError::Controller(e.to_string()))?;
        eprintln!(
            "slung sitl: serving on {} (local {}){}; Ctrl-C to stop",
            a.connect,
            server
                .local_addr()
                .map(|x| x.to_string())
                .unwrap_or_else(|| "?".into()),
            match &signing {
                Some(s) => format!(
                    ", signed (link id {}, unsigned frames {})",
                    s.link_id,
                    match s.unsigned {
                        crate::link::signing::UnsignedPolicy::Reject => "rejected",
                        crate::link::signing::UnsignedPolicy::Accept => "accepted",
                    }
                ),
                None => ", unsigned".into(),
            }
        );
        server
            .run(async {
                let _ = tokio::signal::ctrl_c().await;
            })
            .await
            .map(|_| ())
            .map_err(|e| CliError::Controller(e.to_string()))
    })
}

/// `tracing` logs on stderr, filtered by `RUST_LOG` (default `info`).
fn init_logging() {
    let _ = tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .try_init();
}

/// The runtime of `fly` and `demo`: two workers for the I/O tasks (the solve has its own
/// thread).
fn flight_runtime() -> Result<tokio::runtime::Runtime, CliError> {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .map_err(|e| CliError::Fly(e.to_string()))
}

fn run_fly(a: FlyArgs) -> Result<(), CliError> {
    use crate::fly::run::{FlyOptions, FlySettings};
    let settings = FlySettings::load(a.config.as_deref())?;
    if !(a.duration.is_finite() && a.duration > 0.0 && a.duration <= 3600.0) {
        return Err(CliError::Usage(format!(
            "--duration {}: must be within (0, 3600] s",
            a.duration
        )));
    }
    let cfg = &settings.config;
    let trajectory = reference::from_name(&a.trajectory, &cfg.figure8, &cfg.hover)?;
    let controller = build_controller(cfg, a.controller, &a.solver)?;
    let lqr = build_controller(cfg, ControllerKind::Lqr, &a.solver)?;
    init_logging();
    let signing = a
        .signing
        .resolve(&cfg.signing, crate::link::signing::FLY_DEFAULT_LINK_ID)?;
    let opts = FlyOptions {
        connect: a.connect,
        mocap: a.mocap,
        arm: a.arm,
        duration_s: a.duration,
        record: a.record.clone(),
        forward_mocap: a.forward_mocap,
        status_line: !a.quiet,
        controller,
        lqr,
        trajectory,
        bound: None,
        signing,
    };
    let rt = flight_runtime()?;
    let report = rt
        .block_on(crate::fly::run::run(settings, opts, async {
            let _ = tokio::signal::ctrl_c().await;
        }))
        .map_err(|e| CliError::Fly(e.to_string()))?;
    let phases: Vec<String> = report
        .phases
        .iter()
        .map(|(t, p)| format!("{} @ {t:.1} s", p.as_str()))
        .collect();
    println!("phases: {}", phases.join(" -> "));
    println!("session: {}", report.session);
    if let Some(f) = &report.failsafe {
        println!("failsafe: {f}");
    }
    println!(
        "setpoints sent: {}, refused: {}, control overruns: {}",
        report.setpoints_sent, report.commands_refused, report.overruns
    );
    println!("{}", report.rejected.summary());
    println!("vehicle samples: {}", report.estimator.vehicle.summary());
    println!("load samples: {}", report.estimator.load.summary());
    if let (Some(p), Some(n)) = (&a.record, report.tlog_records) {
        println!("wrote {} ({n} packets)", p.display());
    }
    if let Some(m) = report.session.strip_prefix("Failed(") {
        return Err(CliError::Fly(
            m.trim_end_matches(')').trim_matches('"').to_string(),
        ));
    }
    Ok(())
}

fn run_demo(a: DemoArgs) -> Result<(), CliError> {
    let mut cfg = Config::load(a.config.as_deref())?;
    if a.autopilot == AutopilotArg::Ardupilot {
        cfg.sitl.autopilot.personality = crate::sitl::autopilot::Personality::Ardupilot;
        let ap = &mut cfg.sitl.autopilot;
        ap.guid_options |= 8;
        // Thrust as thrust all the way to the motors: no angle boost, no battery-voltage
        // compensation (fly requires both off).
        ap.atc_angle_boost = 0;
        ap.mot_bat_volt_max = 0.0;
        // The rates fly flies with, until fly requests them itself (SET_MESSAGE_INTERVAL):
        // ArduPilot's defaults are 10 Hz ATTITUDE and no LOCAL_POSITION_NED.
        ap.rates.attitude_hz.get_or_insert(50.0);
        ap.rates.local_position_hz.get_or_insert(30.0);
    }
    if !(a.duration.is_finite() && a.duration > 0.0 && a.duration <= 3600.0) {
        return Err(CliError::Usage(format!(
            "--duration {}: must be within (0, 3600] s",
            a.duration
        )));
    }
    let trajectory = reference::from_name(&a.trajectory, &cfg.figure8, &cfg.hover)?;
    let controller = build_controller(&cfg, a.controller, &a.solver)?;
    let lqr = build_controller(&cfg, ControllerKind::Lqr, &a.solver)?;
    if !a.json {
        init_logging();
        eprintln!(
            "slung demo: SITL + fly over loopback MAVLink; take-off with the load, {} for {} s, lower, land. Ctrl-C hands over to the autopilot.",
            a.trajectory, a.duration
        );
    }
    let rt = flight_runtime()?;
    let opts = crate::demo::DemoOptions {
        controller,
        lqr,
        trajectory,
        duration_s: a.duration,
        out_dir: a.out.clone(),
        status_line: !a.json,
    };
    let r = rt
        .block_on(crate::demo::run(&cfg, opts, async {
            let _ = tokio::signal::ctrl_c().await;
        }))
        .map_err(|e| CliError::Fly(e.to_string()))?;
    let phases: Vec<String> = r
        .report
        .phases
        .iter()
        .map(|(t, p)| format!("{} @ {t:.1} s", p.as_str()))
        .collect();
    if a.json {
        let mut v = serde_json::to_value(&r.metrics).expect("metrics serialise");
        v["max_load_height_m"] = r.max_load_height_m.into();
        v["load_lowered"] = r.load_lowered.into();
        v["disarmed"] = r.disarmed.into();
        v["failsafe"] = r.report.failsafe.clone().into();
        v["setpoints_sent"] = r.report.setpoints_sent.into();
        v["phases"] = phases.into();
        v["sensors"] = "mocap".into();
        println!("{v}");
    } else {
        let m = &r.metrics;
        println!("phases: {}", phases.join(" -> "));
        if let Some(f) = &r.report.failsafe {
            println!("failsafe: {f}");
        }
        println!("session: {}", r.report.session);
        println!(
            "figure-eight phase over MAVLink ({} s, {} / {}):",
            m.duration_s, m.controller, m.solver
        );
        println!(
            "  {:<34} {:>10}",
            "mean |x - x*| vehicle",
            format!("{:.1} mm", m.mean_abs_x_err_vehicle_mm)
        );
        println!(
            "  {:<34} {:>10}",
            "mean |x_L - x*| load",
            format!("{:.1} mm", m.mean_abs_x_err_load_mm)
        );
        println!("  {:<34} {:>10}", "lag vehicle / load", lag_text(m));
        println!(
            "  {:<34} {:>10}",
            "max roll / pitch",
            format!("{:.1} / {:.1} deg", m.max_roll_deg, m.max_pitch_deg)
        );
        println!(
            "  {:<34} {:>10}",
            "max swing",
            format!("{:.1} deg", m.max_swing_deg)
        );
        println!(
            "  {:<34} {:>10}",
            "constraint violations", m.constraint_violations
        );
        println!(
            "  {:<34} {:>10}",
            "solve median / p99",
            format!("{:.2} / {:.2} ms", m.solve_ms_median, m.solve_ms_p99)
        );
        println!("  {:<34} {:>10}", "deadline misses", m.deadline_misses);
        println!("  {:<34} {:>10}", "setpoints sent", r.report.setpoints_sent);
        println!(
            "  {:<34} {:>10}",
            "load lifted to / lowered",
            format!(
                "{:.2} m / {}",
                r.max_load_height_m,
                if r.load_lowered { "yes" } else { "no" }
            )
        );
        println!(
            "  {:<34} {:>10}",
            "disarmed at the end",
            if r.disarmed { "yes" } else { "no" }
        );
        for f in &r.files {
            println!("wrote {}", f.display());
        }
    }
    Ok(())
}

/// "vehicle / load s" of the lag, or why there is none: it is measured after the first 8 s
/// of tracking (`sim::metrics::lag`), so a shorter phase has none (null in JSON).
fn lag_text(m: &crate::sim::metrics::Metrics) -> String {
    if m.lag_vehicle_s.is_finite() && m.lag_load_s.is_finite() {
        format!("{:.2} / {:.2} s", m.lag_vehicle_s, m.lag_load_s)
    } else {
        "n/a (needs over 8 s of tracking)".to_string()
    }
}

fn run_replay(a: ReplayArgs) -> Result<(), CliError> {
    use crate::replay::{self, Alignment, Parallel, ReplayOptions};
    let cfg = Config::load(a.config.as_deref())?;
    let trajectory = match &a.trajectory {
        Some(name) => Some(reference::from_name(name, &cfg.figure8, &cfg.hover)?),
        None => None,
    };
    if let Some(t0) = a.t0 {
        if !t0.is_finite() {
            return Err(CliError::Usage(format!("--t0 {t0}: must be finite")));
        }
    }
    let controller = build_controller_untimed(&cfg, a.controller, &a.solver)?;
    let lqr = build_controller_untimed(&cfg, ControllerKind::Lqr, &a.solver)?;
    let jobs = match a.jobs {
        Some(j) if j == 0 || usize::from(j) > replay::MAX_JOBS => {
            return Err(CliError::Usage(format!(
                "--jobs {j}: must be within [1, {}]",
                replay::MAX_JOBS
            )))
        }
        Some(j) => usize::from(j),
        None => std::thread::available_parallelism().map_or(1, |n| n.get()),
    };
    let (kind, solver, worker_cfg) = (a.controller, a.solver.clone(), cfg.clone());
    let started = std::time::Instant::now();
    let reader = crate::link::tlog::TlogReader::open(&a.file)
        .map_err(|e| CliError::Usage(format!("cannot read {}: {e}", a.file.display())))?;
    let (records, counts) = reader.read_all();
    let r = replay::replay(
        &records,
        counts,
        ReplayOptions {
            config: cfg.clone(),
            controller,
            lqr,
            trajectory,
            alignment: a.t0.map(Alignment::Given).unwrap_or(Alignment::BestFit),
            reestimate: a.reestimate,
            parallel: (jobs > 1).then(|| Parallel {
                jobs,
                build: Box::new(move || {
                    // Built once above from the same config and names: cannot fail here.
                    let build = |kind| {
                        build_controller_untimed(&worker_cfg, kind, &solver)
                            .expect("controller built once already")
                    };
                    (build(kind), build(ControllerKind::Lqr))
                }),
            }),
        },
    );
    let wall = started.elapsed().as_secs_f64();
    let mut files = Vec::new();
    if let Some(dir) = &a.out {
        files.extend(
            replay::write_outputs(&r, dir, &format!("replay of {}", a.file.display()))
                .map_err(CliError::Controller)?,
        );
    }
    if let Some(dir) = &a.csv {
        files.extend(replay::csv::export(&records, dir).map_err(io_err(dir))?);
    }
    // Wall-clock figures go to stderr only: the JSON stays byte-identical.
    eprintln!(
        "replay: {} ticks of a {:.1} s flight in {:.3} s ({:.0}x real time)",
        r.ticks.len(),
        r.link.span_s,
        wall,
        r.link.span_s / wall.max(1e-9)
    );
    if a.json {
        println!("{}", r.to_json());
        return Ok(());
    }
    let m = &r.metrics;
    let c = &r.commands;
    println!("reference: {}", r.reference);
    println!("state: {}", r.state_source);
    println!(
        "tracking ({} s, {} / {}): mean |x - x*| vehicle {:.1} mm, load {:.1} mm; lag {}; max roll {:.1} pitch {:.1} swing {:.1} deg; violations {}",
        m.duration_s, m.controller, m.solver, m.mean_abs_x_err_vehicle_mm, m.mean_abs_x_err_load_mm,
        lag_text(m), m.max_roll_deg, m.max_pitch_deg, m.max_swing_deg,
        m.constraint_violations
    );
    println!(
        "commands: {} compared, {} without a recorded one; max |d| p {:.2e} q {:.2e} r {:.2e} rad/s, thrust {:.2e}; mean {:.2e} {:.2e} {:.2e} {:.2e}",
        c.compared, c.unmatched, c.max_abs[0], c.max_abs[1], c.max_abs[2], c.max_abs[3],
        c.mean_abs[0], c.mean_abs[1], c.mean_abs[2], c.mean_abs[3]
    );
    match c.first_fly_fallback_t {
        _ if r.tick_records == 0 => println!(
            "  (no tick records from slung fly: the commands were recomputed from the estimator's state, against another controller's)"
        ),
        Some(t) => println!(
            "  fly's controller fell back on {} ticks (first at {t:.2} s: its solve hit the wall-clock limit or failed; replay solves untimed); before that, {} ticks: max |d| {:.2e} {:.2e} {:.2e} {:.2e}",
            c.fly_fallback_ticks, c.compared_before_fallback, c.max_abs_before_fallback[0],
            c.max_abs_before_fallback[1], c.max_abs_before_fallback[2], c.max_abs_before_fallback[3]
        ),
        None => println!("  fly's controller never fell back: every tick is comparable"),
    }
    let ph: Vec<String> = r
        .phases
        .iter()
        .map(|e| format!("{} @ {:.1} s", e.what, e.t))
        .collect();
    println!(
        "phases: {}",
        if ph.is_empty() {
            "- (no tick records)".into()
        } else {
            ph.join(" -> ")
        }
    );
    for e in &r.modes {
        println!("mode @ {:.1} s: {}", e.t, e.what);
    }
    if r.failsafes.is_empty() {
        println!("failsafes: none");
    }
    for e in &r.failsafes {
        println!("failsafe @ {:.1} s: {}", e.t, e.what);
    }
    println!(
        "estimator re-run vs recorded state: {} ticks, max |dp| vehicle {:.4} m, load {:.4} m",
        r.estimator.ticks, r.estimator.max_vehicle_position_m, r.estimator.max_load_position_m
    );
    println!(
        "link: {:.1} s, lost {} ({:.2} %)",
        r.link.span_s,
        r.link.lost,
        100.0 * r.link.loss_ratio
    );
    for (name, s) in &r.link.per_message {
        println!(
            "  {name:<28} {:>7} msgs {:>8.1} Hz  max gap {:.3} s  gaps {}",
            s.count, s.rate_hz, s.max_gap_s, s.gaps
        );
    }
    for s in &r.link.senders {
        println!(
            "  sender {}/{}: received {}, lost {}, duplicates {}, resets {}",
            s.sysid, s.compid, s.received, s.lost, s.duplicates, s.resets
        );
    }
    let k = &r.counts;
    println!(
        "tlog: {} records, bad CRC {}, unknown {}, undecodable {}, garbage {} bytes in {} resyncs, little-endian {}, implausible timestamps {}, truncated tail {}",
        k.records, k.bad_crc, k.unknown_msg, k.parse_errors, k.garbage_bytes, k.resyncs,
        k.little_endian, k.implausible_timestamps, k.truncated_tail
    );
    let z = &r.rejected_stamps;
    println!(
        "timestamps refused (records left out): {} (zero {}, out of range {}, off the neighbours' trend {}); tick records off trend {}",
        z.total(), z.zero, z.out_of_range, z.off_trend, r.rejected_tick_records
    );
    for f in files {
        println!("wrote {}", f.display());
    }
    Ok(())
}

/// Entry point of the binary.
pub fn main() -> Result<(), CliError> {
    let cli = Cli::parse();
    match cli.command {
        Some(Command::Sim(a)) => run_sim(a),
        Some(Command::Control(a)) => run_control(a),
        Some(Command::Sitl(a)) => run_sitl(a),
        Some(Command::Fly(a)) => run_fly(a),
        Some(Command::Demo(a)) => run_demo(a),
        Some(Command::Replay(a)) => run_replay(a),
        None => run_demo(DemoArgs::default()),
    }
}
