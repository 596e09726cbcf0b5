//! The plant command in each mode: the obeyed setpoint (with ArduPilot's angle boost and
//! battery-voltage compensation on thrust-as-thrust), and the internal hold/land
//! controller standing in for the autopilot's own position and altitude loops.
//!
//! ArduPilot without RC has its throttle stick at minimum: STABILIZE idles the motors,
//! ALT_HOLD and LOITER descend at the pilot's full descent rate, BRAKE holds, LAND
//! descends at `LAND_SPEED`, GUIDED_NOGPS obeys attitude/rate targets and, after
//! `GUID_TIMEOUT` without one, levels and holds its altitude. PX4's hold modes all hold
//! position (unchanged).

use super::modes::{ardupilot, FlightMode, Personality};
use super::params::{ParamValues, WPNAV_SPEED_DN, WPNAV_SPEED_UP};
use super::telemetry::wrap_pi;
use super::Autopilot;
use crate::model::Input;
use crate::sitl::plant::PlantState;
use nalgebra::Vector3;

const G: f64 = 9.81;

/// What the internal controller tracks horizontally.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum Horizontal {
    /// Hold this NED position's x, y [m].
    Position(Vector3<f64>),
    /// Track this NED velocity's x, y [m/s].
    Velocity(Vector3<f64>),
    /// Level attitude, no horizontal loop (ArduPilot ALT_HOLD, GUIDED_NOGPS timed out).
    Level,
}

/// What the internal controller tracks vertically.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum Vertical {
    /// Hold NED z [m].
    Hold(f64),
    /// Track NED vertical velocity, down positive [m/s].
    Rate(f64),
    /// Track a ramped NED vertical velocity [m/s] with its acceleration [m/s²] fed forward
    /// (ArduPilot's shaped climb-rate targets).
    Ramp(f64, f64),
}

/// A target of ArduPilot GUIDED (SET_POSITION_TARGET_LOCAL_NED, LOCAL_NED frame).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum GuidedTarget {
    /// Hold this NED position [m], heading `yaw` [rad] if given.
    Position {
        position: Vector3<f64>,
        yaw: Option<f64>,
    },
    /// Fly this NED velocity [m/s] (received at plant time `since` [s]; after
    /// `GUID_TIMEOUT` without a new one ArduCopter stops: velocity 0).
    Velocity {
        velocity: Vector3<f64>,
        yaw: Option<f64>,
        since: f64,
    },
}

/// ArduCopter's angle boost on thrust-as-thrust: 1/cos(tilt), the tilt's cosine limited
/// to ≥ 0.5 (at most 2×, a tilt of 60°). ArduPilot's own `get_throttle_boosted` divides
/// by the cosine of the target thrust angle clamped to ≥ 0.1 and fades the boost out
/// beyond 84° of actual tilt; this SITL, whose rate setpoints carry no attitude target,
/// uses the actual roll and pitch.
pub fn angle_boost(roll: f64, pitch: f64) -> f64 {
    1.0 / (roll.cos() * pitch.cos()).max(0.5)
}

/// ArduCopter's battery-voltage compensation gain 1/lift_max
/// (`AP_MotorsMulticopter::update_lift_max_from_batt_voltage`): with
/// v = clamp(V, max(V_min, 0.6 V_max), V_max) / V_max (the 0.5 Hz filter at steady state,
/// the voltage being constant here), lift_max = v (1 − e) + e v², e = `MOT_THST_EXPO`.
/// 1 when `MOT_BAT_VOLT_MAX` ≤ 0, `MOT_BAT_VOLT_MIN` ≥ `MOT_BAT_VOLT_MAX`, or V below a
/// quarter of `MOT_BAT_VOLT_MIN` (no battery), as in ArduPilot. 12.6 V with 12.8 V max
/// and expo 0.65: 1.0263.
pub fn battery_compensation(voltage: f64, volt_min: f64, volt_max: f64, expo: f64) -> f64 {
    if volt_max <= 0.0 || volt_min >= volt_max || voltage < 0.25 * volt_min {
        return 1.0;
    }
    let vmin = volt_min.max(0.6 * volt_max);
    let v = voltage.clamp(vmin, volt_max) / volt_max;
    let e = expo.clamp(-1.0, 1.0);
    let lift_max = v * (1.0 - e) + e * v * v;
    if lift_max > 0.0 {
        1.0 / lift_max
    } else {
        1.0
    }
}

impl ParamValues {
    /// The factor ArduCopter applies to thrust-as-thrust on its way to the motors at this
    /// attitude and battery voltage: angle boost × battery-voltage compensation.
    pub fn thrust_gain(&self, roll: f64, pitch: f64, voltage: f64) -> f64 {
        let boost = if self.atc_angle_boost != 0 {
            angle_boost(roll, pitch)
        } else {
            1.0
        };
        boost
            * battery_compensation(
                voltage,
                self.mot_bat_volt_min,
                self.mot_bat_volt_max,
                self.mot_thst_expo,
            )
    }
}

impl Autopilot {
    /// The factor between the commanded and the delivered normalised thrust of
    /// SET_ATTITUDE_TARGET at plant `state` (before the clamp to [0, 1]): ArduPilot's
    /// angle boost and battery-voltage compensation, 1 for PX4.
    pub fn thrust_gain(&self, state: &PlantState) -> f64 {
        match self.settings.personality {
            Personality::Px4 => 1.0,
            Personality::Ardupilot => {
                self.params
                    .thrust_gain(state.euler.x, state.euler.y, self.settings.battery_voltage)
            }
        }
    }

    /// The plant command now.
    pub(super) fn control(&mut self, state: &PlantState, dt: f64) -> Input {
        if !self.armed {
            return Input::zeros();
        }
        match self.settings.personality {
            Personality::Px4 => self.control_px4(state, dt),
            Personality::Ardupilot => self.control_ardupilot(state, dt),
        }
    }

    fn control_px4(&mut self, state: &PlantState, dt: f64) -> Input {
        match self.mode {
            FlightMode::Offboard => match self.last_setpoint {
                Some((last, sp)) if self.t - last <= self.params.com_of_loss_t => Input::new(
                    sp.rates.x,
                    sp.rates.y,
                    sp.rates.z,
                    self.settings.thrust_newtons(sp.thrust_norm),
                ),
                _ => self.hold_here(state, dt),
            },
            FlightMode::Land => {
                if Self::landed(state) {
                    return Input::zeros();
                }
                let v = Vertical::Rate(self.params.land_speed);
                self.law(state, Horizontal::Position(self.hold_target), v, dt)
            }
            // POSCTL after an offboard loss, no RC: down at MPC_LAND_SPEED.
            FlightMode::Position if self.no_rc_descent => {
                if Self::landed(state) {
                    return Input::zeros();
                }
                let v = Vertical::Rate(self.params.mpc_land_speed);
                self.law(state, Horizontal::Position(self.hold_target), v, dt)
            }
            _ => self.hold_here(state, dt),
        }
    }

    /// Hold `hold_target`, idling when holding on the ground.
    fn hold_here(&mut self, state: &PlantState, dt: f64) -> Input {
        if self.hold_target.z > -0.1 && Self::landed(state) {
            return Input::zeros();
        }
        let h = Horizontal::Position(self.hold_target);
        self.law(state, h, Vertical::Hold(self.hold_target.z), dt)
    }

    fn control_ardupilot(&mut self, state: &PlantState, dt: f64) -> Input {
        let landed = Self::landed(state);
        if self.mode != FlightMode::Offboard {
            self.rates_shaped = None;
        }
        match self.mode {
            // Throttle at minimum: the motors idle (ground idle thrust taken as 0), the
            // attitude loop levels.
            FlightMode::Stabilized => {
                let mut u = self.level_rates(state);
                u[3] = 0.0;
                u
            }
            FlightMode::AltHold | FlightMode::Position if landed => Input::zeros(),
            FlightMode::AltHold => {
                let v = self.shaped_rate(state, self.params.pilot_descent(), dt);
                self.law(state, Horizontal::Level, v, dt)
            }
            FlightMode::Position => {
                let v = self.shaped_rate(state, self.params.pilot_descent(), dt);
                self.law(state, Horizontal::Position(self.hold_target), v, dt)
            }
            FlightMode::Hold => self.hold_here(state, dt),
            FlightMode::Land => {
                if landed {
                    return Input::zeros();
                }
                let v = self.shaped_rate(state, self.params.land_descent(-state.r.z), dt);
                self.law(state, Horizontal::Position(self.hold_target), v, dt)
            }
            FlightMode::Guided => self.guided(state, landed, dt),
            FlightMode::Offboard => self.guided_nogps(state, landed, dt),
        }
    }

    /// GUIDED_NOGPS: the last attitude/rate target while it is fresh; without one (none
    /// since entering, or none for `GUID_TIMEOUT`) level, heading held, climb rate 0
    /// (altitude held where the timeout found it). Landed without positive thrust or
    /// climb: motors idle.
    fn guided_nogps(&mut self, state: &PlantState, landed: bool, dt: f64) -> Input {
        match self.fresh_setpoint() {
            Some(sp) => {
                self.level_hold_z = None;
                let thrust_as_thrust =
                    self.params.guid_options & ardupilot::GUID_OPTIONS_THRUST_AS_THRUST != 0;
                let f_t = if thrust_as_thrust {
                    if landed && sp.thrust_norm <= 0.0 {
                        return Input::zeros();
                    }
                    let gain = self.thrust_gain(state);
                    self.settings
                        .thrust_newtons((sp.thrust_norm * gain).clamp(0.0, 1.0))
                } else {
                    // Thrust is a climb rate: 0.5 = hold, 1 = WPNAV_SPEED_UP, 0 =
                    // WPNAV_SPEED_DN (ArduCopter's handle_set_attitude_target).
                    let climb = if sp.thrust_norm >= 0.5 {
                        (sp.thrust_norm - 0.5) * 2.0 * WPNAV_SPEED_UP
                    } else {
                        (sp.thrust_norm - 0.5) * 2.0 * WPNAV_SPEED_DN
                    };
                    if landed && climb <= 0.0 {
                        return Input::zeros();
                    }
                    self.vertical_thrust(state, -climb)
                };
                let rates = self.shape_rates(state, &sp.rates, dt);
                Input::new(rates.x, rates.y, rates.z, f_t)
            }
            None => {
                self.rates_shaped = None;
                if landed {
                    return Input::zeros();
                }
                let z = match self.level_hold_z {
                    Some(z) => z,
                    None => {
                        self.hold_yaw = state.euler.z;
                        self.init_vertical(state);
                        *self.level_hold_z.insert(state.r.z)
                    }
                };
                self.law(state, Horizontal::Level, Vertical::Hold(z), dt)
            }
        }
    }

    /// ArduCopter's input shaping of body-rate targets (`input_rate_bf_roll_pitch_yaw` with
    /// rate feed-forward on, `input_shaping_ang_vel` without a time constant): the roll and
    /// pitch rate targets move toward the commanded `rates` (FRD [rad/s]) by at most
    /// `ATC_ACCEL_R_MAX` and `ATC_ACCEL_P_MAX` times `dt` [s] per step, from the vehicle's
    /// own rates when rate control starts; 0 = unshaped. Yaw is passed through
    /// (`ATC_ACCEL_Y_MAX` is not simulated).
    fn shape_rates(&mut self, state: &PlantState, rates: &Vector3<f64>, dt: f64) -> Vector3<f64> {
        let prev = *self.rates_shaped.get_or_insert(state.rates);
        let slew = |prev: f64, cmd: f64, accel_max: f64| {
            if accel_max > 0.0 {
                cmd.clamp(prev - accel_max * dt, prev + accel_max * dt)
            } else {
                cmd
            }
        };
        let out = Vector3::new(
            slew(prev.x, rates.x, self.params.atc_accel_r_max),
            slew(prev.y, rates.y, self.params.atc_accel_p_max),
            rates.z,
        );
        self.rates_shaped = Some(out);
        out
    }

    /// GUIDED: hold where it entered until a target arrives, then the position target,
    /// or the velocity target until `GUID_TIMEOUT` without a new one (then stop). Landed:
    /// idle (ArduCopter needs a take-off command there, not simulated).
    fn guided(&mut self, state: &PlantState, landed: bool, dt: f64) -> Input {
        if landed {
            return Input::zeros();
        }
        match self.guided_target {
            None => self.law(
                state,
                Horizontal::Position(self.hold_target),
                Vertical::Hold(self.hold_target.z),
                dt,
            ),
            Some(GuidedTarget::Position { position, .. }) => self.law(
                state,
                Horizontal::Position(position),
                Vertical::Hold(position.z),
                dt,
            ),
            Some(GuidedTarget::Velocity {
                velocity, since, ..
            }) => {
                let v = if self.t - since > self.params.guid_timeout {
                    Vector3::zeros()
                } else {
                    velocity
                };
                let vz = self.shaped_rate(state, v.z, dt);
                self.law(state, Horizontal::Velocity(v), vz, dt)
            }
        }
    }

    /// ArduPilot's vertical rate target `vz` (NED, down positive) [m/s], reached from the
    /// vehicle's vertical speed at entry with at most `PILOT_ACCEL_Z` (2.5 m/s², ArduCopter's
    /// default), as its position controller shapes it.
    fn shaped_rate(&mut self, state: &PlantState, vz: f64, dt: f64) -> Vertical {
        const PILOT_ACCEL_Z: f64 = 2.5;
        let cur = *self.vz_shaped.get_or_insert(state.v_ned().z);
        let step = PILOT_ACCEL_Z * dt;
        let next = cur + (vz - cur).clamp(-step, step);
        self.vz_shaped = Some(next);
        let a_ff = if dt > 0.0 { (next - cur) / dt } else { 0.0 };
        Vertical::Ramp(next, a_ff)
    }

    /// Start the vertical loop from the thrust now being flown, as ArduCopter's
    /// `init_U_controller` starts from the current throttle: the integrator that makes
    /// [`Self::law`] give the previous command's thrust at zero error (0 on the ground).
    pub(super) fn init_vertical(&mut self, state: &PlantState) {
        self.z_int = if self.last_thrust > 0.0 && !Self::landed(state) {
            let tilt = (state.euler.x.cos() * state.euler.y.cos()).max(0.5);
            (G - self.last_thrust * tilt / self.settings.hold_mass).clamp(-5.0, 5.0)
        } else {
            0.0
        };
    }

    /// Rates that level the vehicle and hold the heading, thrust 0.
    fn level_rates(&self, state: &PlantState) -> Input {
        let rm = self.settings.rate_max;
        let k_att = 6.0;
        Input::new(
            (-k_att * state.euler.x).clamp(-rm, rm),
            (-k_att * state.euler.y).clamp(-rm, rm),
            (2.0 * wrap_pi(self.hold_yaw - state.euler.z)).clamp(-rm, rm),
            0.0,
        )
    }

    /// Thrust [N] that tracks a vertical velocity `vz_ref` (NED, down positive) [m/s].
    fn vertical_thrust(&self, state: &PlantState, vz_ref: f64) -> f64 {
        let v = state.v_ned();
        let a_z = 3.0 * (vz_ref - v.z);
        let tilt = (state.euler.x.cos() * state.euler.y.cos()).max(0.5);
        (self.settings.hold_mass * (G - a_z) / tilt).clamp(0.0, self.settings.thrust.max_thrust_n())
    }

    /// Cascaded hold controller: position PD (or velocity P, or level) → acceleration →
    /// tilt → body rates (P), and thrust from the vertical acceleration, with an
    /// integrator in the vertical loop (the mass hanging on the vehicle changes when the
    /// load touches down or lifts off).
    pub(super) fn law(
        &mut self,
        state: &PlantState,
        horizontal: Horizontal,
        vertical: Vertical,
        dt: f64,
    ) -> Input {
        let v = state.v_ned();
        let mut a = match horizontal {
            Horizontal::Position(p) => {
                let e = p - state.r;
                Vector3::new(1.2 * e.x - 1.8 * v.x, 1.2 * e.y - 1.8 * v.y, 0.0)
            }
            Horizontal::Velocity(vr) => Vector3::new(1.8 * (vr.x - v.x), 1.8 * (vr.y - v.y), 0.0),
            Horizontal::Level => Vector3::zeros(),
        };
        let (a_z, di) = match vertical {
            Vertical::Rate(vd) => (3.0 * (vd - v.z), 2.0 * (vd - v.z)),
            Vertical::Ramp(vd, a_ff) => (a_ff + 3.0 * (vd - v.z), 2.0 * (vd - v.z)),
            Vertical::Hold(z) => {
                let e_z = z - state.r.z;
                (2.5 * e_z - 3.0 * v.z, 1.0 * e_z)
            }
        };
        self.z_int = (self.z_int + di * dt).clamp(-5.0, 5.0);
        a.z = a_z + self.z_int;
        let ah = (a.x * a.x + a.y * a.y).sqrt();
        if ah > 3.0 {
            a.x *= 3.0 / ah;
            a.y *= 3.0 / ah;
        }
        a.z = a.z.clamp(-4.0, 4.0);
        let (sp, cp) = state.euler.z.sin_cos();
        // Acceleration in the heading frame → small-angle tilt.
        let a_fwd = cp * a.x + sp * a.y;
        let a_right = -sp * a.x + cp * a.y;
        let lim = 0.35;
        let theta_ref = (-a_fwd / G).clamp(-lim, lim);
        let phi_ref = (a_right / G).clamp(-lim, lim);
        let k_att = 6.0;
        let p = k_att * (phi_ref - state.euler.x);
        let q = k_att * (theta_ref - state.euler.y);
        let r = 2.0 * wrap_pi(self.hold_yaw - state.euler.z);
        let rm = self.settings.rate_max;
        let tilt = (state.euler.x.cos() * state.euler.y.cos()).max(0.5);
        let f_t = (self.settings.hold_mass * (G - a.z) / tilt)
            .clamp(0.0, self.settings.thrust.max_thrust_n());
        Input::new(p.clamp(-rm, rm), q.clamp(-rm, rm), r.clamp(-rm, rm), f_t)
    }

    pub(super) fn landed(state: &PlantState) -> bool {
        state.r.z >= -0.02 && state.v_ned().norm() < 0.1
    }
}
