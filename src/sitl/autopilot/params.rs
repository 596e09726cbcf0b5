//! The parameter protocol (PARAM_REQUEST_READ by name or index, PARAM_REQUEST_LIST,
//! PARAM_SET answered with PARAM_VALUE) over the few parameters offboard control reads.
//! ArduPilot's integer parameters travel C-cast in the float (its
//! MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST), in ArduPilot's own units (cm/s, cm).

use super::modes::Personality;
use super::settings::{AutopilotSettings, ATC_ACCEL_MAX_RADSS};
use super::{Autopilot, Outgoing};
use crate::link::messages as m;
use crate::link::session::ardupilot::radss_from_cdss;
use mavlink::dialects::ardupilotmega::MavParamType;

/// The live parameter values (settable over PARAM_SET), SI units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct ParamValues {
    /// PX4 `COM_OF_LOSS_T` [s].
    pub com_of_loss_t: f64,
    /// PX4 `COM_OBL_RC_ACT` (see [`AutopilotSettings::com_obl_rc_act`]).
    pub com_obl_rc_act: u8,
    /// PX4 `MPC_LAND_SPEED` [m/s].
    pub mpc_land_speed: f64,
    /// PX4 `MPC_THR_HOVER` [-].
    pub mpc_thr_hover: f64,
    pub guid_options: u32,
    /// [s]
    pub guid_timeout: f64,
    pub atc_angle_boost: u8,
    /// [rad/s²], 0 = off
    pub atc_accel_r_max: f64,
    /// [rad/s²], 0 = off
    pub atc_accel_p_max: f64,
    /// [V]
    pub mot_bat_volt_max: f64,
    /// [V]
    pub mot_bat_volt_min: f64,
    pub mot_thst_hover: f64,
    pub mot_thst_expo: f64,
    pub fs_gcs_enable: u8,
    /// [m/s]
    pub pilot_speed_up: f64,
    /// [m/s], 0 = pilot_speed_up
    pub pilot_speed_dn: f64,
    /// [s]
    pub disarm_delay: f64,
    /// [m/s]
    pub land_speed: f64,
    /// [m/s], 0 = WPNAV_SPEED_DN
    pub land_speed_high: f64,
    /// [m]
    pub land_alt_low: f64,
}

/// ArduCopter's `WPNAV_SPEED_DN` default, LAND's fast descent when `LAND_SPEED_HIGH` = 0 [m/s].
pub const WPNAV_SPEED_DN: f64 = 1.5;
/// ArduCopter's `WPNAV_SPEED_UP` default [m/s].
pub const WPNAV_SPEED_UP: f64 = 2.5;

impl ParamValues {
    pub fn from_settings(s: &AutopilotSettings) -> Self {
        ParamValues {
            com_of_loss_t: s.offboard_loss_timeout,
            com_obl_rc_act: s.com_obl_rc_act,
            mpc_land_speed: s.mpc_land_speed,
            mpc_thr_hover: s.mpc_thr_hover,
            guid_options: s.guid_options,
            guid_timeout: s.guid_timeout,
            atc_angle_boost: s.atc_angle_boost,
            atc_accel_r_max: s.atc_accel_r_max,
            atc_accel_p_max: s.atc_accel_p_max,
            mot_bat_volt_max: s.mot_bat_volt_max,
            mot_bat_volt_min: s.mot_bat_volt_min,
            mot_thst_hover: s.mot_thst_hover,
            mot_thst_expo: s.mot_thst_expo,
            fs_gcs_enable: s.fs_gcs_enable,
            pilot_speed_up: s.pilot_speed_up,
            pilot_speed_dn: s.pilot_speed_dn,
            disarm_delay: s.disarm_delay,
            land_speed: s.land_speed,
            land_speed_high: s.land_speed_high,
            land_alt_low: s.land_alt_low,
        }
    }

    /// ArduCopter's pilot descent rate at zero throttle: `PILOT_SPEED_DN`, or
    /// `PILOT_SPEED_UP` when that is 0 [m/s].
    pub fn pilot_descent(&self) -> f64 {
        if self.pilot_speed_dn > 0.0 {
            self.pilot_speed_dn
        } else {
            self.pilot_speed_up
        }
    }

    /// LAND's descent speed at height `h` [m] above the ground [m/s].
    pub fn land_descent(&self, h: f64) -> f64 {
        if h > self.land_alt_low {
            if self.land_speed_high > 0.0 {
                self.land_speed_high
            } else {
                WPNAV_SPEED_DN
            }
        } else {
            self.land_speed
        }
    }
}

/// An int32 parameter as PX4 sends it: its bytes in the float field.
fn bytewise(v: i32) -> f32 {
    f32::from_bits(v as u32)
}

pub(super) fn param_name(id: &[u8]) -> String {
    let end = id.iter().position(|b| *b == 0).unwrap_or(id.len());
    String::from_utf8_lossy(&id[..end]).into_owned()
}

use MavParamType::{
    MAV_PARAM_TYPE_INT16 as I16, MAV_PARAM_TYPE_INT32 as I32, MAV_PARAM_TYPE_INT8 as I8,
    MAV_PARAM_TYPE_REAL32 as F32,
};

impl Autopilot {
    /// The parameters this SITL knows, in index order: (name, value as sent, type).
    pub(super) fn param_table(&self) -> Vec<(&'static str, f32, MavParamType)> {
        let p = &self.params;
        let cm = |v: f64| (v * 100.0).round() as f32;
        // rad/s² as ArduPilot's cdeg/s².
        let cdss = |v: f64| (v.to_degrees() * 100.0).round() as f32;
        match self.settings.personality {
            // PX4 sends integers bytewise (the int32's bytes in the float).
            Personality::Px4 => vec![
                ("COM_OF_LOSS_T", p.com_of_loss_t as f32, F32),
                ("COM_OBL_RC_ACT", bytewise(p.com_obl_rc_act as i32), I32),
                // No RC in this SITL: no RC-loss exceptions, PX4's default action (Return).
                ("COM_RCL_EXCEPT", bytewise(0), I32),
                ("NAV_RCL_ACT", bytewise(2), I32),
                ("MPC_LAND_SPEED", p.mpc_land_speed as f32, F32),
                ("MPC_THR_HOVER", p.mpc_thr_hover as f32, F32),
            ],
            Personality::Ardupilot => vec![
                ("GUID_OPTIONS", p.guid_options as f32, I32),
                ("GUID_TIMEOUT", p.guid_timeout as f32, F32),
                ("ATC_ANGLE_BOOST", p.atc_angle_boost as f32, I8),
                ("ATC_ACCEL_R_MAX", cdss(p.atc_accel_r_max), F32),
                ("ATC_ACCEL_P_MAX", cdss(p.atc_accel_p_max), F32),
                ("MOT_BAT_VOLT_MAX", p.mot_bat_volt_max as f32, F32),
                ("MOT_BAT_VOLT_MIN", p.mot_bat_volt_min as f32, F32),
                ("MOT_THST_HOVER", p.mot_thst_hover as f32, F32),
                ("MOT_THST_EXPO", p.mot_thst_expo as f32, F32),
                ("FS_GCS_ENABLE", p.fs_gcs_enable as f32, I8),
                ("PILOT_SPEED_UP", cm(p.pilot_speed_up), I16),
                ("PILOT_SPEED_DN", cm(p.pilot_speed_dn), I16),
                ("DISARM_DELAY", p.disarm_delay.round() as f32, I8),
                ("LAND_SPEED", cm(p.land_speed), I16),
                ("LAND_SPEED_HIGH", cm(p.land_speed_high), I16),
                ("LAND_ALT_LOW", cm(p.land_alt_low), I16),
            ],
        }
    }

    /// Set parameter `name` from the float of a PARAM_SET (C-cast for ArduPilot's
    /// integers, bytewise for PX4's). Non-finite values are ignored; values are kept within
    /// the ranges `AutopilotSettings::validate` allows.
    pub(super) fn set_param(&mut self, name: &str, v: f32) {
        if name == "COM_OBL_RC_ACT" {
            let i = v.to_bits() as i32;
            if (0..=7).contains(&i) {
                self.params.com_obl_rc_act = i as u8;
            }
            return;
        }
        if !v.is_finite() {
            return;
        }
        let v = v as f64;
        let cm = |v: f64, lo: f64, hi: f64| (v.round() / 100.0).clamp(lo, hi);
        // ArduPilot's cdeg/s² (0 to 180000) as rad/s².
        let radss = |v: f64| radss_from_cdss(v).clamp(0.0, ATC_ACCEL_MAX_RADSS);
        let p = &mut self.params;
        match name {
            "COM_OF_LOSS_T" => p.com_of_loss_t = v.clamp(0.05, 60.0),
            "MPC_LAND_SPEED" => p.mpc_land_speed = v.clamp(0.1, 5.0),
            "MPC_THR_HOVER" => p.mpc_thr_hover = v.clamp(0.1, 0.8),
            "GUID_TIMEOUT" => p.guid_timeout = v.clamp(0.1, 5.0),
            "GUID_OPTIONS" if v >= 0.0 => p.guid_options = v as u32,
            "ATC_ANGLE_BOOST" => p.atc_angle_boost = u8::from(v as i64 != 0),
            "ATC_ACCEL_R_MAX" => p.atc_accel_r_max = radss(v),
            "ATC_ACCEL_P_MAX" => p.atc_accel_p_max = radss(v),
            "MOT_BAT_VOLT_MAX" => p.mot_bat_volt_max = v.clamp(0.0, 100.0),
            "MOT_BAT_VOLT_MIN" => p.mot_bat_volt_min = v.clamp(0.0, 100.0),
            "MOT_THST_HOVER" => p.mot_thst_hover = v.clamp(0.125, 0.6875),
            "MOT_THST_EXPO" => p.mot_thst_expo = v.clamp(-1.0, 1.0),
            "FS_GCS_ENABLE" => p.fs_gcs_enable = (v as i64).clamp(0, 7) as u8,
            "PILOT_SPEED_UP" => p.pilot_speed_up = cm(v, 0.5, 10.0),
            "PILOT_SPEED_DN" => p.pilot_speed_dn = cm(v, 0.0, 10.0),
            "DISARM_DELAY" => p.disarm_delay = ((v as i64).clamp(0, 127)) as f64,
            "LAND_SPEED" => p.land_speed = cm(v, 0.05, 5.0),
            "LAND_SPEED_HIGH" => p.land_speed_high = cm(v, 0.0, 5.0),
            "LAND_ALT_LOW" => p.land_alt_low = cm(v, 1.0, 100.0),
            _ => {}
        }
    }

    /// The current value of parameter `name` as ArduPilot/PX4 report it (ArduPilot's
    /// units: cm/s for speeds, cm for LAND_ALT_LOW).
    pub fn param(&self, name: &str) -> Option<f32> {
        self.param_table()
            .into_iter()
            .find(|p| p.0 == name)
            .map(|p| p.1)
    }

    /// The names of the parameters, in index order.
    pub fn param_names(&self) -> Vec<&'static str> {
        self.param_table().into_iter().map(|p| p.0).collect()
    }

    pub(super) fn param_value(&self, name: &str) -> Option<Outgoing> {
        let table = self.param_table();
        let count = table.len() as u16;
        let (i, (n, v, ty)) = table.into_iter().enumerate().find(|(_, p)| p.0 == name)?;
        m::param_value(n, v, ty, count, i as u16)
            .ok()
            .map(|msg| self.out(msg))
    }

    /// PARAM_REQUEST_READ: by index when `index` ≥ 0, else by name.
    pub(super) fn param_read(&self, index: i16, id: &[u8]) -> Option<Outgoing> {
        let table = self.param_table();
        let name = if index >= 0 {
            table.get(index as usize).map(|p| p.0)?
        } else {
            let n = param_name(id);
            table.iter().find(|p| p.0 == n).map(|p| p.0)?
        };
        self.param_value(name)
    }

    /// PARAM_REQUEST_LIST: every parameter.
    pub(super) fn param_list(&self) -> Vec<Outgoing> {
        self.param_names()
            .into_iter()
            .filter_map(|n| self.param_value(n))
            .collect()
    }

    /// PARAM_SET: set and answer with PARAM_VALUE; unknown names get no answer.
    pub(super) fn param_set(&mut self, id: &[u8], v: f32) -> Option<Outgoing> {
        let name = param_name(id);
        let n = self.param_names().into_iter().find(|n| *n == name)?;
        self.set_param(n, v);
        self.param_value(n)
    }
}
