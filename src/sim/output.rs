//! Run outputs: `trajectory.csv` and the human-readable summary.

use super::metrics::{Metrics, Tick};
use std::io::Write;
use std::path::Path;

/// Header of `trajectory.csv`. Units: s, m, m/s, rad, rad/s, N, ms; frames NED/FRD.
pub const CSV_HEADER: &str = "t,x,y,z,u,v,w,phi,theta,psi,x_l,y_l,u_l,v_l,z_l,\
x_ref,y_ref,z_ref,psi_ref,p_cmd,q_cmd,r_cmd,thrust_n,tension_n,swing_rad,solve_ms,iterations,status,fallback";

/// Write the per-tick record as CSV with a header row.
pub fn write_csv(path: &Path, ticks: &[Tick]) -> std::io::Result<()> {
    let mut w = std::io::BufWriter::new(std::fs::File::create(path)?);
    writeln!(w, "{CSV_HEADER}")?;
    for k in ticks {
        write!(w, "{:.4}", k.t)?;
        for v in k.x.iter() {
            write!(w, ",{v:.6}")?;
        }
        write!(
            w,
            ",{:.6},{:.6},{:.6},{:.6},{:.6}",
            k.z_load, k.x_ref[0], k.x_ref[1], k.x_ref[2], k.x_ref[8]
        )?;
        for v in k.u.iter() {
            write!(w, ",{v:.6}")?;
        }
        writeln!(
            w,
            ",{:.6},{:.6},{:.4},{},{},{}",
            k.tension,
            k.swing,
            k.solve_ms,
            k.iterations,
            k.status,
            u8::from(k.fallback)
        )?;
    }
    w.flush()
}

/// A short human-readable summary of the figures.
pub fn summary(m: &Metrics) -> String {
    format!(
        "controller {} (solver {}), trajectory {}, {:.1} s simulated in {:.2} s wall\n\
         mean |x - x*|   vehicle {:7.1} mm    load {:7.1} mm\n\
         lag             vehicle {:7.3} s     load {:7.3} s\n\
         max roll {:.1} deg, max pitch {:.1} deg, max swing {:.1} deg, constraint violations {}\n\
         compute per tick: median {:.3} ms, p99 {:.3} ms, max {:.3} ms; deadline misses {}",
        m.controller,
        m.solver,
        m.trajectory,
        m.duration_s,
        m.wall_s,
        m.mean_abs_x_err_vehicle_mm,
        m.mean_abs_x_err_load_mm,
        m.lag_vehicle_s,
        m.lag_load_s,
        m.max_roll_deg,
        m.max_pitch_deg,
        m.max_swing_deg,
        m.constraint_violations,
        m.solve_ms_median,
        m.solve_ms_p99,
        m.solve_ms_max,
        m.deadline_misses
    )
}
