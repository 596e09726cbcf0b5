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
    /// Fly a PX4 or ArduPilot vehicle with the slung load over MAVLink (offboard control).
    Fly(FlyArgs),
    /// The built-in SITL and `fly` in one process over loopback UDP: take off with the load,
    /// fly the figure-eight, lower the load, land. The default command.
    Demo(DemoArgs),
}

#[derive(Debug, Args)]
pub struct DemoArgs {
    /// How long the figure-eight is flown [s].
    #[arg(long, default_value_t = 35.0)]
    pub duration: f64,
    /// Controller: the constrained MPC or the LQR baseline.
    #[arg(long, value_enum, default_value = "mpc")]
    pub controller: ControllerKind,
    /// QP solver backend for the MPC.
    #[arg(long, default_value = "clarabel")]
    pub solver: String,
    /// Simulated autopilot: `px4` or `ardupilot` (with GUID_OPTIONS = 8).
    #[arg(long, default_value = "px4")]
    pub autopilot: String,
    /// TOML configuration (sections of config/default.toml plus `[fly]`, `[estimator]`).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Run folder: demo.tlog, trajectory.csv and the figures.
    #[arg(long, default_value = "runs/demo")]
    pub out: PathBuf,
    /// Print exactly one line of JSON with the metrics of the figure-eight phase.
    #[arg(long)]
    pub json: bool,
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
    #[arg(long, default_value = "clarabel")]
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
}

/// Options shared by the commands that build a controller.
#[derive(Debug, Args, Clone)]
pub struct ControllerArgs {
    /// Controller: the LQR baseline (section 4.1) or the constrained MPC (section 3).
    #[arg(long, value_enum, default_value = "lqr")]
    pub controller: ControllerKind,
    /// QP solver backend for the MPC.
    #[arg(long, default_value = "clarabel")]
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

/// The QP backends `--solver` accepts.
pub const SOLVERS: [&str; 1] = ["clarabel"];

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
    sc.validate("sitl")
        .map_err(|e| CliError::Usage(e.to_string()))?;
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .map_err(|e| CliError::Controller(format!("cannot start the async runtime: {e}")))?;
    rt.block_on(async move {
        let opts = crate::sitl::server::ServerOptions {
            link: a.connect.clone(),
            mocap_out: a.mocap_out.clone(),
            ..Default::default()
        };
        let server = crate::sitl::server::Server::bind(sc, opts)
            .await
            .map_err(|e| CliError::Controller(e.to_string()))?;
        eprintln!(
            "slung sitl: serving on {} (local {}); Ctrl-C to stop",
            a.connect,
            server
                .local_addr()
                .map(|x| x.to_string())
                .unwrap_or_else(|| "?".into())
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
    let _ = tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .try_init();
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
    };
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .map_err(|e| CliError::Fly(e.to_string()))?;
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
    use crate::fly::run::{FlyOptions, FlySettings};
    use crate::fly::Phase;
    use crate::sitl::server::{Server, ServerOptions};
    let settings = FlySettings::load(a.config.as_deref())?;
    if !(a.duration.is_finite() && a.duration > 0.0 && a.duration <= 600.0) {
        return Err(CliError::Usage(format!(
            "--duration {}: must be within (0, 600] s",
            a.duration
        )));
    }
    // The simulated vehicle of `[sitl]` (its own "true" parameters, faults and mocap).
    let mut sitl = settings.config.sitl.clone();
    sitl.autopilot.personality = match a.autopilot.as_str() {
        "px4" => crate::sitl::Personality::Px4,
        "ardupilot" => {
            sitl.autopilot.guid_options = 8;
            crate::sitl::Personality::Ardupilot
        }
        other => {
            return Err(CliError::Usage(format!(
                "--autopilot {other}: expected px4 or ardupilot"
            )))
        }
    };
    let cfg = settings.config.clone();
    let trajectory = reference::from_name("figure8", &cfg.figure8, &cfg.hover)?;
    let traj_name = trajectory.name();
    let controller = build_controller(&cfg, a.controller, &a.solver)?;
    let controller_name = controller.name();
    let solver_name = controller.solver_name();
    let lqr = build_controller(&cfg, ControllerKind::Lqr, &a.solver)?;
    std::fs::create_dir_all(&a.out).map_err(io_err(&a.out))?;
    let tlog = a.out.join("demo.tlog");
    if !a.json {
        let _ = tracing_subscriber::fmt()
            .with_writer(std::io::stderr)
            .with_env_filter(
                tracing_subscriber::EnvFilter::try_from_default_env()
                    .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
            )
            .try_init();
    }
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .map_err(|e| CliError::Fly(e.to_string()))?;
    let duration = a.duration;
    let json = a.json;
    let tlog_fly = tlog.clone();
    let wall = std::time::Instant::now();
    let report = rt.block_on(async move {
        let server = Server::bind(
            sitl,
            ServerOptions {
                link: "udpin:127.0.0.1:0".into(),
                ..ServerOptions::default()
            },
        )
        .await
        .map_err(|e| CliError::Fly(e.to_string()))?;
        let port = server
            .local_addr()
            .map(|a| a.port())
            .ok_or_else(|| CliError::Fly("SITL has no local address".into()))?;
        let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
        let sitl_task = tokio::spawn(server.run(async {
            let _ = stop_rx.await;
        }));
        let opts = FlyOptions {
            connect: format!("udpout:127.0.0.1:{port}"),
            mocap: None,
            // A simulation: arming is what the demo is for.
            arm: true,
            duration_s: duration,
            record: Some(tlog_fly),
            forward_mocap: false,
            status_line: !json,
            controller,
            lqr,
            trajectory,
            bound: None,
        };
        let r = crate::fly::run::run(settings, opts, async {
            let _ = tokio::signal::ctrl_c().await;
        })
        .await
        .map_err(|e| CliError::Fly(e.to_string()));
        // Let the autopilot's land mode finish before the SITL stops.
        tokio::time::sleep(std::time::Duration::from_secs(2)).await;
        let _ = stop_tx.send(());
        let _ = sitl_task.await;
        r
    })?;
    // The figure-eight phase, with time from its start.
    let t0 = report
        .phases
        .iter()
        .find(|p| p.1 == Phase::Track)
        .map(|p| p.0);
    let Some(t0) = t0 else {
        return Err(CliError::Fly(format!(
            "the demo never reached the figure-eight: phases {:?}, session {}, failsafe {:?}",
            report.phases, report.session, report.failsafe
        )));
    };
    let ticks: Vec<sim::metrics::Tick> = report
        .ticks
        .iter()
        .zip(&report.tick_phases)
        .filter(|(_, p)| **p == Phase::Track)
        .map(|(t, _)| sim::metrics::Tick { t: t.t - t0, ..*t })
        .collect();
    let metrics = sim::metrics::compute(
        &ticks,
        &cfg.limits,
        &sim::metrics::RunInfo {
            controller: controller_name,
            solver: solver_name,
            trajectory: &traj_name,
            tick_s: cfg.controller.tick_s(),
            wall_s: wall.elapsed().as_secs_f64(),
        },
    );
    let csv = a.out.join("trajectory.csv");
    sim::output::write_csv(&csv, &ticks).map_err(io_err(&csv))?;
    let title = format!(
        "{} over MAVLink on {}",
        controller_name.to_uppercase(),
        traj_name
    );
    let mut written = vec![tlog, csv];
    written.extend(sim::plots::ground_track(&a.out, &ticks, &title)?);
    written.extend(sim::plots::x_of_t(&a.out, &ticks, &title)?);
    if a.json {
        let mut v = serde_json::to_value(&metrics).expect("metrics serialise");
        // The controller saw the SITL's mocap through the estimator, over MAVLink.
        v["sensors"] = serde_json::to_value(sim::Sensors::Mocap).expect("serialise");
        println!("{v}");
    } else {
        let phases: Vec<String> = report
            .phases
            .iter()
            .map(|(t, p)| format!("{} @ {t:.1} s", p.as_str()))
            .collect();
        println!("phases: {}", phases.join(" -> "));
        if let Some(f) = &report.failsafe {
            println!("failsafe: {f}");
        }
        println!("{}", sim::output::summary(&metrics));
        for p in written {
            println!("wrote {}", p.display());
        }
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
        // The default: the loopback demo (SITL + fly over UDP), as the README's quick start.
        None => run_demo(DemoArgs {
            duration: 35.0,
            controller: ControllerKind::Mpc,
            solver: "clarabel".into(),
            autopilot: "px4".into(),
            config: None,
            out: PathBuf::from("runs/demo"),
            json: false,
        }),
    }
}
