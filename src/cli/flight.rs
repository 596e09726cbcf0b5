//! `slung sitl`, `slung fly` and `slung demo`: the subcommands that fly over MAVLink, on a
//! tokio runtime (the solve has its own thread).

use super::offline::lag_text;
use super::*;

pub(super) fn run_sitl(a: SitlArgs) -> Result<(), CliError> {
    let cfg = Config::load_all(&a.config)?;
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
            lockstep_step_s: a.lockstep.then(|| cfg.controller.tick_s()),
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
        let sim = server
            .run(async {
                let _ = tokio::signal::ctrl_c().await;
            })
            .await
            .map_err(|e| CliError::Controller(e.to_string()))?;
        eprintln!("{}", sitl_summary(&sim));
        Ok(())
    })
}

/// What `slung sitl` says as it stops: plant time, setpoints obeyed and refused, and (PX4)
/// whether the GCS answered the TIMESYNC requests as PX4 needs them to date forwarded poses.
fn sitl_summary(sim: &crate::sitl::vehicle::Sim) -> String {
    let c = sim.autopilot().counters();
    let mut s = format!(
        "slung sitl: stopped at plant time {:.1} s; setpoints obeyed {}, refused {} (sender {}, \
         target {}, malformed {})",
        sim.time(),
        c.setpoints_obeyed,
        c.rejected_sender + c.rejected_target + c.rejected_setpoint,
        c.rejected_sender,
        c.rejected_target,
        c.rejected_setpoint
    );
    if let Some(ts) = sim.autopilot().timesync() {
        use crate::sitl::autopilot::timesync::{CONVERGED_AFTER, MAX_RTT_S};
        s.push_str(&format!(
            "\nslung sitl: PX4 timesync: {} requests, {} answered, {} within {:.0} ms ({}), \
             longest round trip {:.1} ms",
            ts.requests,
            ts.answers,
            ts.kept,
            MAX_RTT_S * 1e3,
            if ts.kept >= CONVERGED_AFTER {
                "enough for PX4 to date forwarded poses by them"
            } else {
                "too few for PX4 to date forwarded poses by them: it dates them by arrival"
            },
            ts.max_rtt_s * 1e3
        ));
    }
    s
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
/// thread); with `realtime`, each worker raised to SCHED_FIFO where the OS permits (the
/// first refusal warned about, once).
fn flight_runtime(realtime: bool) -> Result<tokio::runtime::Runtime, CliError> {
    let mut b = tokio::runtime::Builder::new_multi_thread();
    b.worker_threads(2).enable_all();
    if realtime {
        static WARNED: std::sync::Once = std::sync::Once::new();
        b.on_thread_start(|| {
            if let Err(e) = crate::fly::realtime::raise_current_thread() {
                WARNED.call_once(|| {
                    tracing::warn!("--realtime: the I/O threads stay at normal priority: {e}")
                });
            }
        });
    }
    b.build().map_err(|e| CliError::Fly(e.to_string()))
}

pub(super) fn run_fly(a: FlyArgs) -> Result<(), CliError> {
    use crate::fly::run::{FlyOptions, FlySettings};
    let settings = FlySettings::load_all(&a.config)?;
    if !(a.duration.is_finite() && a.duration > 0.0 && a.duration <= 3600.0) {
        return Err(CliError::Usage(format!(
            "--duration {}: must be within (0, 3600] s",
            a.duration
        )));
    }
    let cfg = &settings.config;
    let settings_solve_ahead = settings.fly.solve_ahead;
    let trajectory = reference::from_name(&a.trajectory, &cfg.figure8, &cfg.hover)?;
    // In lockstep the vehicle's clock waits for the solve: no wall-clock limit, so that a
    // lockstep flight depends on its data only (a busy machine would otherwise cut a
    // solve short, fall back, and change the flight).
    let controller = if a.lockstep {
        build_controller_untimed(cfg, a.controller, &a.solver)?
    } else {
        build_controller(cfg, a.controller, &a.solver)?
    };
    let lqr = build_controller(cfg, ControllerKind::Lqr, &a.solver)?;
    init_logging();
    if let Some(len) = trajectory.duration().filter(|len| a.duration + 1e-9 < *len) {
        tracing::warn!(
            "--duration {} s flies only part of the {} reference ({len} s): pass --duration {len}",
            a.duration,
            trajectory.name()
        );
    }
    if settings.fly.vehicle_source == crate::fly::config::VehicleSource::Autopilot
        && settings.estimator.command_delay == 0.0
    {
        tracing::warn!(
            "vehicle_source = \"autopilot\" with [estimator] command_delay = 0: the autopilot's pose comes at about 30 Hz, and on a vehicle whose body rates answer late the hover can go unstable (PX4 SIH: 144 mm and ±25° of roll without it, 20–26 mm with it); set it to what `slung identify` reports (τ + the dead time; PX4 SIH 0.088 s)"
        );
    }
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
        lockstep: a.lockstep,
        realtime: a.realtime,
        stop_forwarding: None,
    };
    let rt = flight_runtime(a.realtime)?;
    let report = rt
        .block_on(async {
            // Ctrl-C, counted: the first stops the flight (the hand-over), a second stops
            // the mocap forwarding that may go on after it.
            let (tx, rx) = tokio::sync::watch::channel(0u32);
            tokio::spawn(async move {
                while tokio::signal::ctrl_c().await.is_ok() {
                    tx.send_modify(|n| *n += 1);
                }
            });
            let nth = |n: u32| {
                let mut rx = rx.clone();
                async move {
                    let _ = rx.wait_for(|&k| k >= n).await;
                }
            };
            let opts = FlyOptions {
                stop_forwarding: Some(Box::pin(nth(2))),
                ..opts
            };
            crate::fly::run::run(settings, opts, nth(1)).await
        })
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
    if report.model_fallback_ticks > 0 {
        println!(
            "estimate: {} ticks on each body's own track (the model's prediction from the \
             samples was not finite)",
            report.model_fallback_ticks
        );
    }
    if settings_solve_ahead {
        println!(
            "solve ahead: {} of {} controller ticks corrected from their ahead solve (the others solved after their sample)",
            report.ahead_ticks,
            report.ticks.len()
        );
    }
    if let Some(l) = &report.latency {
        println!("{}", l.summary());
    }
    if let Some(f) = &report.forwarded {
        println!(
            "mocap forwarded after the hand-over: {} poses over {:.1} s, until {}",
            f.poses,
            f.seconds,
            f.ended.as_str()
        );
    }
    if report.timesyncs_answered > 0 {
        println!(
            "timesync: {} of the autopilot's requests answered",
            report.timesyncs_answered
        );
    }
    println!("{}", report.rejected.summary());
    println!("vehicle samples: {}", report.estimator.vehicle.summary());
    println!("load samples: {}", report.estimator.load.summary());
    if report.estimator.observer.starts > 0 {
        println!("observer: {}", report.estimator.observer.summary());
    }
    if let (Some(p), Some(n)) = (&a.record, report.tlog_records) {
        println!("wrote {} ({n} packets)", p.display());
        if report.tlog_dropped > 0 {
            println!(
                "warning: {} packets were not recorded: the tlog's queue was full (a disk slower than the link); replay will count them as lost",
                report.tlog_dropped
            );
        }
    }
    if let Some(m) = report.session.strip_prefix("Failed(") {
        return Err(CliError::Fly(
            m.trim_end_matches(')').trim_matches('"').to_string(),
        ));
    }
    Ok(())
}

pub(super) fn run_demo(a: DemoArgs) -> Result<(), CliError> {
    let mut cfg = Config::load_all(&a.config)?;
    if a.autopilot == AutopilotArg::Ardupilot {
        cfg.sitl.autopilot.personality = crate::sitl::autopilot::Personality::Ardupilot;
        let ap = &mut cfg.sitl.autopilot;
        ap.guid_options |= 8;
        // Thrust as thrust all the way to the motors: no angle boost, no battery-voltage
        // compensation (fly requires both off); body rates as sent: no input shaping (fly
        // warns otherwise).
        ap.atc_angle_boost = 0;
        ap.mot_bat_volt_max = 0.0;
        ap.atc_accel_r_max = 0.0;
        ap.atc_accel_p_max = 0.0;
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
    // Lockstep: untimed solves, as for `fly --lockstep` (above).
    let controller = if a.lockstep {
        build_controller_untimed(&cfg, a.controller, &a.solver)?
    } else {
        build_controller(&cfg, a.controller, &a.solver)?
    };
    let lqr = build_controller(&cfg, ControllerKind::Lqr, &a.solver)?;
    if !a.json {
        init_logging();
        eprintln!(
            "slung demo: SITL + fly over loopback MAVLink; take-off with the load, {} for {} s, lower, land. Ctrl-C hands over to the autopilot.",
            a.trajectory, a.duration
        );
    }
    let rt = flight_runtime(a.realtime)?;
    let opts = crate::demo::DemoOptions {
        controller,
        lqr,
        trajectory,
        duration_s: a.duration,
        out_dir: a.out.clone(),
        status_line: !a.json,
        lockstep: a.lockstep,
        realtime: a.realtime,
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
        v["ahead_ticks"] = r.report.ahead_ticks.into();
        v["latency"] = serde_json::to_value(r.report.latency).expect("latency serialises");
        v["phases"] = phases.into();
        v["sensors"] = "mocap".into();
        v["steady_state"] = serde_json::to_value(r.steady_state).expect("serialise");
        v["offset_free"] = serde_json::to_value(r.report.disturbance).expect("serialise");
        v["truth"] = serde_json::to_value(r.truth).expect("serialise");
        if r.report.estimator.observer.starts > 0 {
            v["observer"] =
                serde_json::to_value(r.report.estimator.observer).expect("observer serialises");
        }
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
        if let Some(t) = &r.truth {
            println!(
                "  {:<34} {:>10}",
                "the SITL's truth: vehicle / load",
                format!(
                    "{:.1} / {:.1} mm",
                    t.mean_abs_x_err_vehicle_mm, t.mean_abs_x_err_load_mm
                )
            );
            println!(
                "  {:<34} {:>10}",
                "estimate x RMS error vehicle / load",
                format!(
                    "{:.1} / {:.1} mm",
                    t.estimate_x_rms_vehicle_mm, t.estimate_x_rms_load_mm
                )
            );
        }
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
        if let Some(l) = &r.report.latency {
            println!(
                "  {:<34} {:>10}",
                "command latency p50 / p99 / max",
                format!(
                    "{:.2} / {:.2} / {:.2} ms",
                    l.arrival_p50_ms, l.arrival_p99_ms, l.arrival_max_ms
                )
            );
        }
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
