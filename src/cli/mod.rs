//! The command line (clap): parses arguments, loads the configuration, builds what each
//! subcommand needs from the library, and prints. The top layer: nothing imports it.
//!
//! - [`args`]: the subcommands' arguments;
//! - `offline`: `sim`, `control` and `replay` (no network);
//! - `flight`: `sitl`, `fly` and `demo` (the async runtime, MAVLink);
//! - here: the entry point, the errors, and the controller builders the tests share.

mod args;
mod flight;
mod offline;

pub use args::*;
use flight::{run_demo, run_fly, run_sitl};
use offline::{run_control, run_identify, run_replay, run_sim};

use crate::config::{Config, LoadError};
use crate::mpc::{self, reference, Controller, ControllerKind};
use clap::{Parser, Subcommand};
use std::path::Path;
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
    /// Identify the vehicle from a recorded flight (fly `--trajectory sysid` first): the
    /// rate loop, cable length, load mass and drag, and the thrust map, with
    /// uncertainties; writes identified.toml, a config fragment, and fit figures.
    Identify(IdentifyArgs),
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
    Plot(#[from] crate::plots::PlotError),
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

impl From<mpc::build::BuildError> for CliError {
    fn from(e: mpc::build::BuildError) -> Self {
        match e {
            mpc::build::BuildError::UnknownSolver(name) => CliError::Usage(format!(
                "--solver {name}: unknown QP solver; available: {}",
                SOLVERS.join(", ")
            )),
            mpc::build::BuildError::Setup(why) => CliError::Controller(why),
        }
    }
}

/// Build the controller named on the command line ([`mpc::build::controller`], with the
/// solver's wall-clock limit).
pub fn build_controller(
    cfg: &Config,
    kind: ControllerKind,
    solver: &str,
) -> Result<Box<dyn Controller>, CliError> {
    build_from(cfg, kind, solver, mpc::build::SolveTime::Limited)
}

/// As [`build_controller`], without the solver's wall-clock limit: for `slung replay`,
/// whose results must depend on the data only.
pub fn build_controller_untimed(
    cfg: &Config,
    kind: ControllerKind,
    solver: &str,
) -> Result<Box<dyn Controller>, CliError> {
    build_from(cfg, kind, solver, mpc::build::SolveTime::Unlimited)
}

fn build_from(
    cfg: &Config,
    kind: ControllerKind,
    solver: &str,
    time: mpc::build::SolveTime,
) -> Result<Box<dyn Controller>, CliError> {
    let (model, limits, weights) = (&cfg.model, &cfg.limits, &cfg.controller);
    Ok(mpc::build::controller(
        model, limits, weights, kind, solver, time,
    )?)
}

/// The QP backends `--solver` accepts.
pub use mpc::build::SOLVERS;

/// Build the QP backend named by `--solver`.
pub fn build_solver(
    problem: &mpc::MpcProblem,
    name: &str,
) -> Result<Box<dyn mpc::QpSolver>, CliError> {
    Ok(mpc::build::solver(problem, name)?)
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
        Some(Command::Identify(a)) => run_identify(a),
        None => run_demo(DemoArgs::default()),
    }
}
