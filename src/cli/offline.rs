//! `slung sim`, `slung control` and `slung replay`: the subcommands without a network.

use super::*;
use crate::sim;
use std::path::PathBuf;

pub(super) fn run_sim(a: SimArgs) -> Result<(), CliError> {
    let cfg = Config::load_all(&a.common.config)?;
    if !(a.duration.is_finite() && a.duration > 0.0 && a.duration <= 3600.0) {
        return Err(CliError::Usage(format!(
            "--duration {}: must be within (0, 3600] s",
            a.duration
        )));
    }
    let reference = reference::from_name(&a.common.trajectory, &cfg.figure8, &cfg.hover)?;
    let mut controller = build_controller(&cfg, a.common.controller, &a.common.solver)?;
    let mut tlog = match &a.tlog {
        Some(path) => {
            let file = std::fs::File::create(path).map_err(io_err(path))?;
            Some(sim::tlog::SimTlog::new(file, &cfg))
        }
        None => None,
    };
    let result = sim::run_recorded(
        &cfg,
        controller.as_mut(),
        reference.as_ref(),
        a.duration,
        a.sensors,
        tlog.as_mut(),
    )
    .map_err(|e| CliError::Controller(e.to_string()))?;
    let tlog_note = match (tlog, &a.tlog) {
        (Some(w), Some(path)) => {
            let skipped = w.skipped();
            let records = w.finish().map_err(io_err(path))?;
            let left_out = if skipped > 0 {
                format!(" ({skipped} left out: their values did not fit the messages)")
            } else {
                String::new()
            };
            Some(format!(
                "wrote {} ({records} records{left_out})",
                path.display()
            ))
        }
        _ => None,
    };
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
        written.extend(crate::plots::ground_track(dir, &result.ticks, &title)?);
        written.extend(crate::plots::x_of_t(dir, &result.ticks, &title)?);
    }
    let steady = crate::metrics::steady_state(&result.ticks, cfg.model.cable_length, 10.0);
    if a.json {
        let mut v = serde_json::to_value(&result.metrics).expect("metrics serialise");
        v["sensors"] = serde_json::to_value(a.sensors).expect("serialise");
        if let Some(s) = &result.sensors {
            v["estimator"] = serde_json::to_value(s).expect("serialise");
        }
        v["steady_state"] = serde_json::to_value(steady).expect("serialise");
        v["offset_free"] = serde_json::to_value(result.disturbance).expect("serialise");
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
        if let Some(s) = &steady {
            println!(
                "last {:.0} s: offset vehicle {:.1} mm, load {:.1} mm (mean |error| {:.1} / {:.1} mm)",
                s.window_s,
                s.vehicle_m * 1e3,
                s.load_m * 1e3,
                s.vehicle_mean_abs_m * 1e3,
                s.load_mean_abs_m * 1e3
            );
        }
        if let Some(d) = &result.disturbance {
            println!(
                "disturbance estimate: vehicle ({:.3}, {:.3}, {:.3}) m/s² NED, load ({:.3}, {:.3}) m/s²",
                d.vehicle[0], d.vehicle[1], d.vehicle[2], d.load[0], d.load[1]
            );
        }
        for p in written {
            println!("wrote {}", p.display());
        }
    }
    if let Some(note) = tlog_note {
        // On stderr under --json, whose stdout is its one line.
        if a.json {
            eprintln!("{note}");
        } else {
            println!("{note}");
        }
    }
    Ok(())
}

pub(super) fn run_control(a: ControlArgs) -> Result<(), CliError> {
    let cfg = Config::load_all(&a.common.config)?;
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

/// "vehicle / load s" of the lag, or why there is none: it is measured after the first 8 s
/// of tracking (`sim::metrics::lag`), so a shorter phase has none (null in JSON).
pub(super) fn lag_text(m: &crate::metrics::Metrics) -> String {
    if m.lag_vehicle_s.is_finite() && m.lag_load_s.is_finite() {
        format!("{:.2} / {:.2} s", m.lag_vehicle_s, m.lag_load_s)
    } else {
        "n/a (needs over 8 s of tracking)".to_string()
    }
}

pub(super) fn run_replay(a: ReplayArgs) -> Result<(), CliError> {
    use crate::replay::{self, Alignment, Parallel, ReplayOptions};
    let cfg = Config::load_all(&a.config)?;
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
    if let Some(l) = &r.latency {
        println!("{}", l.summary());
    }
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
    if r.ahead_ticks.0 > 0 {
        println!(
            "  fly solved {} ticks ahead ([fly] solve_ahead) and corrected {} of them from the ahead solve; replay did the same",
            r.ahead_ticks.0, r.ahead_ticks.1
        );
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
    let e = &r.estimator;
    println!(
        "estimator re-run (load source {:?}) vs recorded state: {} ticks, vehicle |dp| max {:.4} m, RMS {:.4} m; load (x_L, y_L) over {} taut ticks max {:.4} m, RMS {:.4} m",
        e.load_source,
        e.ticks,
        e.max_vehicle_position_m,
        e.rms_vehicle_position_m,
        e.taut_ticks,
        e.max_load_position_m,
        e.rms_load_position_m
    );
    println!("  vehicle samples: {}", e.stats.vehicle.summary());
    println!("  load samples: {}", e.stats.load.summary());
    println!(
        "link: {:.1} s, lost {} ({:.2} %) from the autopilot and the mocap",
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
            "  sender {}/{}: received {}, lost {}, duplicates {}, resets {}{}",
            s.sysid,
            s.compid,
            s.received,
            s.lost,
            s.duplicates,
            s.resets,
            if s.routed {
                " (routed onto the link: its gaps include what was not forwarded here; not in the loss above)"
            } else {
                ""
            }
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

pub(super) fn run_identify(a: IdentifyArgs) -> Result<(), CliError> {
    use crate::identify::{self, IdentifyOptions};
    let cfg = Config::load_all(&a.config)?;
    let reader = crate::link::tlog::TlogReader::open(&a.file)
        .map_err(|e| CliError::Usage(format!("cannot read {}: {e}", a.file.display())))?;
    let (records, _) = reader.read_all();
    let source = a.file.display().to_string();
    let opts = IdentifyOptions {
        total_mass: a.total_mass,
        source: source.clone(),
    };
    let started = std::time::Instant::now();
    let r =
        identify::identify(&records, &cfg, &opts).map_err(|e| CliError::Usage(e.to_string()))?;
    eprintln!(
        "identify: {} records in {:.2} s",
        records.len(),
        started.elapsed().as_secs_f64()
    );
    let dir = a
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("runs/identify"));
    std::fs::create_dir_all(&dir).map_err(io_err(&dir))?;
    let toml_path = dir.join("identified.toml");
    std::fs::write(&toml_path, r.to_toml(&cfg, &source)).map_err(io_err(&toml_path))?;
    let mut files = vec![toml_path];
    files.extend(r.write_figures(&dir).map_err(CliError::Controller)?);
    if a.json {
        println!("{}", r.to_json());
        return Ok(());
    }
    print!("{}", r.summary());
    for f in files {
        println!("wrote {}", f.display());
    }
    Ok(())
}
