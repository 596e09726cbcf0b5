//! The arguments of each subcommand (clap derive), with their defaults and units.

use super::CliError;
use crate::mpc::ControllerKind;
use crate::sim;
use clap::Args;
use std::path::PathBuf;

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
    /// Repeatable: later files override the keys of earlier ones.
    #[arg(long)]
    pub config: Vec<PathBuf>,
    /// The reference: `figure8`, `hover`, `sysid`, or a CSV file. Default: the trajectory that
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
pub struct IdentifyArgs {
    /// The tlog: `slung fly --record`, or any with both bodies' ATT_POS_MOCAP, the
    /// SET_ATTITUDE_TARGET setpoints and the autopilot's ATTITUDE.
    pub file: PathBuf,
    /// TOML configuration: the ids of the mocap bodies and the GCS, the nominal values to
    /// compare with, the load area and the air density. Repeatable: later files override.
    #[arg(long)]
    pub config: Vec<PathBuf>,
    /// Total mass of vehicle and load, m_F + m_L, from a scale [kg] (default: the config's).
    #[arg(long)]
    pub total_mass: Option<f64>,
    /// Write identified.toml and the fit figures here (default `runs/identify`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print exactly one line of JSON instead of the text report.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Args)]
pub struct DemoArgs {
    /// Controller: the constrained MPC (section 3) or the LQR baseline (section 4.1).
    #[arg(long, value_enum, default_value = "mpc")]
    pub controller: ControllerKind,
    /// QP solver backend for the MPC.
    #[arg(long, default_value = "riccati")]
    pub solver: String,
    /// Reference of the tracking phase: `figure8`, `hover`, `sysid`, or a CSV file.
    #[arg(long, default_value = "figure8")]
    pub trajectory: String,
    /// Length of the tracking phase [s].
    #[arg(long, default_value_t = 35.0)]
    pub duration: f64,
    /// TOML configuration (`[sitl]` configures the simulated vehicle, `[fly]` the flight).
    /// Repeatable: later files override the keys of earlier ones.
    #[arg(long)]
    pub config: Vec<PathBuf>,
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
    /// Lockstep: the SITL advances one control step at a time and waits for fly to answer
    /// each, so the flight runs as fast as the two compute (and the same flight twice).
    #[arg(long)]
    pub lockstep: bool,
    /// Raise fly's control and I/O threads to the real-time policy SCHED_FIFO where the OS
    /// permits (CAP_SYS_NICE or `ulimit -r`); warns where it does not.
    #[arg(long)]
    pub realtime: bool,
}

impl Default for DemoArgs {
    fn default() -> Self {
        DemoArgs {
            controller: ControllerKind::Mpc,
            solver: "riccati".into(),
            trajectory: "figure8".into(),
            duration: 35.0,
            config: Vec::new(),
            out: PathBuf::from("runs/demo"),
            json: false,
            autopilot: AutopilotArg::Px4,
            lockstep: false,
            realtime: false,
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
    /// Repeatable: later files override the keys of earlier ones.
    #[arg(long)]
    pub config: Vec<PathBuf>,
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
    /// Lockstep with `slung fly --lockstep`: advance the plant one control step (`[controller]
    /// rate`, 1/80 s by default) at a time, each after fly has answered the last (TIMESYNC
    /// handshake). Without an answer for 0.5 s the plant runs on in real time.
    #[arg(long)]
    pub lockstep: bool,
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
    /// Reference: `figure8` (eq. 39), `hover`, `sysid` (the identification flight, 60 s), or a CSV file of `t,x,y,z[,yaw]` rows.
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
    /// Repeatable: later files override the keys of earlier ones.
    #[arg(long)]
    pub config: Vec<PathBuf>,
    /// Record every packet in and out to this .tlog (pymavlink / MAVExplorer readable).
    #[arg(long)]
    pub record: Option<PathBuf>,
    /// Forward the vehicle's mocap pose to the autopilot as ODOMETRY (for PX4's EKF2).
    #[arg(long)]
    pub forward_mocap: bool,
    /// No status line on stderr.
    #[arg(long)]
    pub quiet: bool,
    /// Lockstep with `slung sitl --lockstep`: fly's clock is the SITL's plant time, set by
    /// its markers (TIMESYNC), and each control tick answers one. For the built-in SITL
    /// only, never for a real vehicle.
    #[arg(long)]
    pub lockstep: bool,
    /// Raise the control and I/O threads to the real-time policy SCHED_FIFO where the OS
    /// permits (CAP_SYS_NICE or `ulimit -r`); warns where it does not.
    #[arg(long)]
    pub realtime: bool,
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
    /// Reference: `figure8` (eq. 39), `hover`, `sysid` (the identification flight, 60 s), or a CSV file of `t,x,y,z[,yaw]` rows.
    #[arg(long, default_value = "figure8")]
    pub trajectory: String,
    /// TOML configuration file (defaults: the paper's values, see config/default.toml).
    /// Repeatable: later files override the keys of earlier ones.
    #[arg(long)]
    pub config: Vec<PathBuf>,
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
    /// Write the flight as a MAVLink tlog for `slung identify`: the poses fed to the
    /// controller (ATT_POS_MOCAP), the setpoints (SET_ATTITUDE_TARGET) and the plant's body
    /// rates (ATTITUDE), on the simulated clock.
    #[arg(long)]
    pub tlog: Option<PathBuf>,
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
