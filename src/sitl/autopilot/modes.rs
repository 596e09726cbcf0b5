//! Personalities, flight modes and their MAVLink encodings (HEARTBEAT custom_mode,
//! DO_SET_MODE parameters).

use serde::{Deserialize, Serialize};

/// Which autopilot the SITL imitates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Personality {
    /// PX4: MAV_AUTOPILOT_PX4 (12), OFFBOARD mode, `COM_OF_LOSS_T`.
    #[default]
    Px4,
    /// ArduPilot Copter: MAV_AUTOPILOT_ARDUPILOTMEGA (3), GUIDED_NOGPS, `GUID_OPTIONS`.
    Ardupilot,
}

/// Flight modes, independent of their encoding. What each does depends on the personality:
/// PX4's hold modes all hold position (no RC in this SITL, PX4 holds on sticks centred);
/// ArduPilot's follow ArduCopter with the RC throttle at minimum (see each variant).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FlightMode {
    /// PX4 STABILIZED (main 7): holds position. ArduPilot STABILIZE (0): throttle at
    /// minimum, so the motors idle and the vehicle falls.
    Stabilized,
    /// PX4 ALTCTL (main 2): holds position. ArduPilot ALT_HOLD (2): level, no horizontal
    /// hold, climb rate from the throttle at minimum: descends at `PILOT_SPEED_DN`.
    AltHold,
    /// PX4 POSCTL (main 3): holds position. ArduPilot LOITER (5): holds horizontal
    /// position and descends at `PILOT_SPEED_DN` (throttle at minimum).
    Position,
    /// PX4 AUTO.LOITER (main 4, sub 3) / ArduPilot BRAKE (17): holds position and altitude.
    Hold,
    /// PX4 OFFBOARD (main 6) / ArduPilot GUIDED_NOGPS (20): obeys SET_ATTITUDE_TARGET.
    Offboard,
    /// ArduPilot GUIDED (4): obeys SET_POSITION_TARGET_LOCAL_NED (position or velocity);
    /// holds where it entered until the first target. Not a PX4 mode here.
    Guided,
    /// PX4 AUTO.LAND (main 4, sub 6) / ArduPilot LAND (9): descends and disarms.
    Land,
}

/// PX4 main modes (custom_mode bits 16–23).
pub mod px4 {
    pub const MAIN_MANUAL: u8 = 1;
    pub const MAIN_ALTCTL: u8 = 2;
    pub const MAIN_POSCTL: u8 = 3;
    pub const MAIN_AUTO: u8 = 4;
    pub const MAIN_OFFBOARD: u8 = 6;
    pub const MAIN_STABILIZED: u8 = 7;
    /// AUTO sub modes (custom_mode bits 24–31).
    pub const SUB_AUTO_LOITER: u8 = 3;
    pub const SUB_AUTO_LAND: u8 = 6;
    /// custom_mode for a main and sub mode.
    pub fn custom_mode(main: u8, sub: u8) -> u32 {
        ((main as u32) << 16) | ((sub as u32) << 24)
    }
}

/// ArduPilot Copter mode numbers (custom_mode).
pub mod ardupilot {
    pub const STABILIZE: u32 = 0;
    pub const ALT_HOLD: u32 = 2;
    pub const GUIDED: u32 = 4;
    pub const LOITER: u32 = 5;
    pub const LAND: u32 = 9;
    pub const BRAKE: u32 = 17;
    pub const GUIDED_NOGPS: u32 = 20;
    /// `GUID_OPTIONS` bit 3: SET_ATTITUDE_TARGET thrust is thrust, not a climb rate.
    pub const GUID_OPTIONS_THRUST_AS_THRUST: u32 = 1 << 3;
}

impl FlightMode {
    /// HEARTBEAT custom_mode for `personality`.
    pub fn custom_mode(self, personality: Personality) -> u32 {
        use FlightMode::*;
        match personality {
            Personality::Px4 => match self {
                Stabilized => px4::custom_mode(px4::MAIN_STABILIZED, 0),
                AltHold => px4::custom_mode(px4::MAIN_ALTCTL, 0),
                Position => px4::custom_mode(px4::MAIN_POSCTL, 0),
                // PX4 never enters Guided (from_set_mode refuses it); report a hold.
                Hold | Guided => px4::custom_mode(px4::MAIN_AUTO, px4::SUB_AUTO_LOITER),
                Offboard => px4::custom_mode(px4::MAIN_OFFBOARD, 0),
                Land => px4::custom_mode(px4::MAIN_AUTO, px4::SUB_AUTO_LAND),
            },
            Personality::Ardupilot => match self {
                Stabilized => ardupilot::STABILIZE,
                AltHold => ardupilot::ALT_HOLD,
                Position => ardupilot::LOITER,
                Hold => ardupilot::BRAKE,
                Offboard => ardupilot::GUIDED_NOGPS,
                Guided => ardupilot::GUIDED,
                Land => ardupilot::LAND,
            },
        }
    }

    /// Decode DO_SET_MODE's param2 (custom main mode / ArduPilot mode) and param3 (PX4
    /// sub mode). `None` for a mode this SITL does not fly.
    pub fn from_set_mode(personality: Personality, param2: f32, param3: f32) -> Option<Self> {
        if !param2.is_finite() || !param3.is_finite() {
            return None;
        }
        use FlightMode::*;
        match personality {
            Personality::Px4 => match (param2 as u8, param3 as u8) {
                (px4::MAIN_MANUAL, _) | (px4::MAIN_STABILIZED, _) => Some(Stabilized),
                (px4::MAIN_ALTCTL, _) => Some(AltHold),
                (px4::MAIN_POSCTL, _) => Some(Position),
                (px4::MAIN_AUTO, px4::SUB_AUTO_LOITER) => Some(Hold),
                (px4::MAIN_AUTO, px4::SUB_AUTO_LAND) => Some(Land),
                (px4::MAIN_OFFBOARD, _) => Some(Offboard),
                _ => None,
            },
            Personality::Ardupilot => match param2 as u32 {
                ardupilot::STABILIZE => Some(Stabilized),
                ardupilot::ALT_HOLD => Some(AltHold),
                ardupilot::LOITER => Some(Position),
                ardupilot::BRAKE => Some(Hold),
                ardupilot::GUIDED_NOGPS => Some(Offboard),
                ardupilot::GUIDED => Some(Guided),
                ardupilot::LAND => Some(Land),
                _ => None,
            },
        }
    }
}
