//! Offset-free MPC over MAVLink on the figure-eight (issue 14): `slung fly` in lockstep
//! with the built-in SITL, whose plant makes 15 % less thrust than commanded and has a
//! 2 m/s wind blowing north on its load (the hover's disturbances in `fly_run.rs`), none of
//! which the controller's model has. The same check in `slung sim` is
//! `sim_mocap::offset_free_mpc_flies_the_figure_eight_under_wind_as_well_as_undisturbed`.
//! Units SI; NED.

use crate::common::fly::*;
use slung::config::Config;
use slung::mpc::FigureEight;

/// The figure-eight (35 s of track, fly's defaults: the disturbance observer on) under the
/// wind and the thrust deficit: the load's mean |x − x*| within 1.2 × the undisturbed
/// figure-eight's. Without the observer (printed for the record, and checked worse) the
/// thrust deficit and the drag drag it off.
#[test]
fn offset_free_flies_the_figure_eight_under_wind_and_a_thrust_deficit_over_mavlink() {
    crate::common::in_the_background(async {
        let disturbed = || {
            let mut s = airborne();
            s.plant.thrust_factor = 0.85;
            s.plant.wind_ned = [2.0, 0.0, 0.0];
            s
        };
        let observer = Config::default();
        assert!(observer.fly.offset_free.enabled, "fly's default");
        let mut neither = observer.clone();
        neither.fly.offset_free.enabled = false;
        let f8 = FigureEight::default();
        let (calm, of, none) = tokio::join!(
            figure_eight_track(airborne(), observer.clone(), f8, 35.0),
            figure_eight_track(disturbed(), observer, f8, 35.0),
            figure_eight_track(disturbed(), neither, f8, 35.0),
        );
        for (name, m) in [
            ("undisturbed", &calm),
            ("disturbed, observer", &of),
            ("disturbed, no correction", &none),
        ] {
            eprintln!(
                "{name}: load {:.2} mm, vehicle {:.2} mm, lag load {:.3} s",
                m.mean_abs_x_err_load_mm, m.mean_abs_x_err_vehicle_mm, m.lag_load_s
            );
        }
        assert!(
            of.mean_abs_x_err_load_mm <= 1.2 * calm.mean_abs_x_err_load_mm,
            "disturbed {} mm against undisturbed {} mm",
            of.mean_abs_x_err_load_mm,
            calm.mean_abs_x_err_load_mm
        );
        assert!(
            none.mean_abs_x_err_load_mm > 2.0 * of.mean_abs_x_err_load_mm,
            "no correction {} mm against the observer's {} mm",
            none.mean_abs_x_err_load_mm,
            of.mean_abs_x_err_load_mm
        );
    })
}
