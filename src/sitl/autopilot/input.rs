//! Incoming messages: commands (arm, modes, message intervals, capabilities), attitude
//! and position setpoints, time sync, the parameter protocol and REQUEST_DATA_STREAM; each
//! screened by the GCS allow-list and the target ids first.

use super::modes::{FlightMode, Personality};
use super::telemetry::Stream;
use super::{Autopilot, GuidedTarget, Outgoing, RateSetpoint};
use crate::link::messages as m;
use crate::sitl::plant::PlantState;
use mavlink::dialects::ardupilotmega::{
    AttitudeTargetTypemask, MavCmd, MavMessage, MavModeFlag, MavProtocolCapability, MavResult,
    MavSeverity, AUTOPILOT_VERSION_DATA, COMMAND_LONG_DATA, SET_ATTITUDE_TARGET_DATA,
    SET_POSITION_TARGET_LOCAL_NED_DATA, TIMESYNC_DATA,
};
use mavlink::MavHeader;
use nalgebra::Vector3;

impl Autopilot {
    /// Handle one incoming message from `from` at plant time `t` [s], with the plant
    /// `state` as the autopilot's estimate. Returns the replies.
    #[allow(deprecated)] // REQUEST_DATA_STREAM: superseded, but ArduPilot still obeys it.
    pub fn handle(
        &mut self,
        t: f64,
        from: &MavHeader,
        msg: &MavMessage,
        state: &PlantState,
    ) -> Vec<Outgoing> {
        self.t = t;
        let mut out = Vec::new();
        let needs_gcs = matches!(
            msg,
            MavMessage::COMMAND_LONG(_)
                | MavMessage::COMMAND_INT(_)
                | MavMessage::SET_ATTITUDE_TARGET(_)
                | MavMessage::SET_POSITION_TARGET_LOCAL_NED(_)
                | MavMessage::PARAM_SET(_)
                | MavMessage::PARAM_REQUEST_READ(_)
                | MavMessage::PARAM_REQUEST_LIST(_)
                | MavMessage::REQUEST_DATA_STREAM(_)
        );
        if needs_gcs && !self.sender_allowed(from) {
            self.counters.rejected_sender += 1;
            return out;
        }
        match msg {
            MavMessage::COMMAND_LONG(c) => {
                if !self.addressed(c.target_system, c.target_component, true) {
                    self.counters.rejected_target += 1;
                    return out;
                }
                self.command(t, from, c, state, &mut out);
            }
            MavMessage::COMMAND_INT(c) => {
                if !self.addressed(c.target_system, c.target_component, true) {
                    self.counters.rejected_target += 1;
                    return out;
                }
                // Same command set as COMMAND_LONG; x, y, z carry params 5–7.
                let long = COMMAND_LONG_DATA {
                    param1: c.param1,
                    param2: c.param2,
                    param3: c.param3,
                    param4: c.param4,
                    param5: c.x as f32,
                    param6: c.y as f32,
                    param7: c.z,
                    command: c.command,
                    target_system: c.target_system,
                    target_component: c.target_component,
                    confirmation: 0,
                };
                self.command(t, from, &long, state, &mut out);
            }
            MavMessage::SET_ATTITUDE_TARGET(sp) => self.setpoint(t, sp),
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(sp) => self.position_target(t, from, sp),
            // Time sync (MAVSDK, MAVROS): answer a request with our clock, the plant time.
            MavMessage::TIMESYNC(ts) if ts.tc1 == 0 => {
                out.push(self.out(MavMessage::TIMESYNC(TIMESYNC_DATA {
                    tc1: (t.max(0.0) * 1e9) as i64,
                    ts1: ts.ts1,
                    target_system: from.system_id.min(255) as u8,
                    target_component: from.component_id,
                })));
            }
            // An answer to one of PX4's own requests.
            MavMessage::TIMESYNC(ts) => {
                if let Some(r) = self.timesync.as_mut() {
                    r.answer(t, ts.tc1, ts.ts1);
                }
            }
            MavMessage::PARAM_REQUEST_READ(r) => {
                if !self.addressed(r.target_system, r.target_component, false) {
                    self.counters.rejected_target += 1;
                    return out;
                }
                out.extend(self.param_read(r.param_index, &r.param_id[..]));
            }
            MavMessage::PARAM_REQUEST_LIST(r) => {
                if !self.addressed(r.target_system, r.target_component, false) {
                    self.counters.rejected_target += 1;
                    return out;
                }
                out.extend(self.param_list());
            }
            MavMessage::PARAM_SET(s) => {
                if !self.addressed(s.target_system, s.target_component, false) {
                    self.counters.rejected_target += 1;
                    return out;
                }
                out.extend(self.param_set(&s.param_id[..], s.param_value));
            }
            MavMessage::REQUEST_DATA_STREAM(r) => {
                if !self.addressed(r.target_system, r.target_component, true) {
                    self.counters.rejected_target += 1;
                    return out;
                }
                self.request_data_stream(r.req_stream_id as u8, r.req_message_rate, r.start_stop);
            }
            _ => {}
        }
        out
    }

    fn ack(&self, from: &MavHeader, command: MavCmd, result: MavResult) -> Outgoing {
        self.out(m::command_ack(
            command,
            result,
            m::Target {
                system: from.system_id.min(255) as u8,
                component: from.component_id,
            },
        ))
    }

    fn command(
        &mut self,
        t: f64,
        from: &MavHeader,
        c: &COMMAND_LONG_DATA,
        state: &PlantState,
        out: &mut Vec<Outgoing>,
    ) {
        use MavResult::*;
        let result = match c.command {
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM => {
                if c.param1 == 1.0 && !self.armed && self.in_preflight() {
                    // The preflight checks still fail: refused, with the autopilot's words
                    // after the ACK (as PX4 v1.15 sends them).
                    let (result, text) = match self.settings.personality {
                        Personality::Px4 => (
                            MAV_RESULT_TEMPORARILY_REJECTED,
                            "Arming denied: Resolve system health failures first\t",
                        ),
                        Personality::Ardupilot => {
                            (MAV_RESULT_FAILED, "PreArm: simulated preflight checks")
                        }
                    };
                    out.push(self.ack(from, c.command, result));
                    self.refusals = self.refusals.wrapping_add(1);
                    for msg in m::text_messages(
                        self.refusals.max(1),
                        MavSeverity::MAV_SEVERITY_CRITICAL,
                        text,
                    ) {
                        out.push(self.out(msg));
                    }
                    return;
                }
                if c.param1 == 1.0 {
                    if !self.armed {
                        self.armed = true;
                        self.landed_since = None;
                        if self.mode != FlightMode::Offboard {
                            self.set_mode(self.mode, state);
                        }
                    }
                    MAV_RESULT_ACCEPTED
                } else if c.param1 == 0.0 {
                    if Self::landed(state) || c.param2 == 21196.0 {
                        self.armed = false;
                        MAV_RESULT_ACCEPTED
                    } else {
                        MAV_RESULT_DENIED
                    }
                } else {
                    MAV_RESULT_DENIED
                }
            }
            MavCmd::MAV_CMD_DO_SET_MODE => {
                let custom = c.param1.is_finite()
                    && (c.param1 as u32)
                        & MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED.bits() as u32
                        != 0;
                match FlightMode::from_set_mode(self.settings.personality, c.param2, c.param3) {
                    None => MAV_RESULT_UNSUPPORTED,
                    Some(_) if !custom => MAV_RESULT_DENIED,
                    Some(FlightMode::Offboard)
                        if self.settings.personality == Personality::Px4 && !self.stream_ok(t) =>
                    {
                        MAV_RESULT_TEMPORARILY_REJECTED
                    }
                    Some(m) => {
                        self.failsafe_since = None;
                        self.set_mode(m, state);
                        MAV_RESULT_ACCEPTED
                    }
                }
            }
            MavCmd::MAV_CMD_NAV_LAND => {
                self.failsafe_since = None;
                self.set_mode(FlightMode::Land, state);
                MAV_RESULT_ACCEPTED
            }
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL => {
                if self.set_message_interval(c.param1, c.param2) {
                    MAV_RESULT_ACCEPTED
                } else {
                    MAV_RESULT_DENIED
                }
            }
            MavCmd::MAV_CMD_REQUEST_MESSAGE => {
                if !c.param1.is_finite() {
                    MAV_RESULT_DENIED
                } else {
                    match c.param1 as u32 {
                        148 => {
                            out.push(self.ack(from, c.command, MAV_RESULT_ACCEPTED));
                            out.push(self.autopilot_version());
                            return;
                        }
                        // GPS_GLOBAL_ORIGIN, where an origin is simulated (the payload's).
                        49 => match self.origin {
                            Some(o) => {
                                out.push(self.ack(from, c.command, MAV_RESULT_ACCEPTED));
                                out.push(self.out(crate::sitl::payload::gps_global_origin(&o, t)));
                                return;
                            }
                            None => MAV_RESULT_DENIED,
                        },
                        id => match Stream::from_msg_id(id) {
                            Some(s) => {
                                out.push(self.ack(from, c.command, MAV_RESULT_ACCEPTED));
                                out.extend(self.sample(s, t, state));
                                return;
                            }
                            None => MAV_RESULT_UNSUPPORTED,
                        },
                    }
                }
            }
            #[allow(deprecated)] // MAVSDK still sends it (520).
            MavCmd::MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES => {
                out.push(self.ack(from, c.command, MAV_RESULT_ACCEPTED));
                out.push(self.autopilot_version());
                return;
            }
            _ => MAV_RESULT_UNSUPPORTED,
        };
        out.push(self.ack(from, c.command, result));
    }

    fn autopilot_version(&self) -> Outgoing {
        use MavProtocolCapability as C;
        let (enc, ver) = match self.settings.personality {
            Personality::Px4 => (
                C::MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE,
                0x010E_00FF,
            ),
            Personality::Ardupilot => (C::MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST, 0x0405_00FF),
        };
        self.out(MavMessage::AUTOPILOT_VERSION(AUTOPILOT_VERSION_DATA {
            capabilities: C::MAV_PROTOCOL_CAPABILITY_MAVLINK2
                | C::MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
                | C::MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | C::MAV_PROTOCOL_CAPABILITY_MISSION_INT
                | enc,
            uid: 0x5C17_0000_0000_0001,
            flight_sw_version: ver,
            ..AUTOPILOT_VERSION_DATA::DEFAULT
        }))
    }

    fn setpoint(&mut self, t: f64, sp: &SET_ATTITUDE_TARGET_DATA) {
        if !self.addressed(sp.target_system, sp.target_component, false) {
            self.counters.rejected_target += 1;
            return;
        }
        use AttitudeTargetTypemask as M;
        let m = sp.type_mask;
        let rates_used = !m.intersects(
            M::ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
                | M::ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
                | M::ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE,
        );
        let ok_mask = m.contains(M::ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE)
            && rates_used
            && !m.intersects(
                M::ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE
                    | M::ATTITUDE_TARGET_TYPEMASK_THRUST_BODY_SET,
            );
        let vals = [
            sp.body_roll_rate,
            sp.body_pitch_rate,
            sp.body_yaw_rate,
            sp.thrust,
        ];
        if !ok_mask || vals.iter().any(|v| !v.is_finite()) {
            self.counters.rejected_setpoint += 1;
            return;
        }
        let rm = self.settings.rate_max;
        let rsp = RateSetpoint {
            rates: Vector3::new(
                (sp.body_roll_rate as f64).clamp(-rm, rm),
                (sp.body_pitch_rate as f64).clamp(-rm, rm),
                (sp.body_yaw_rate as f64).clamp(-rm, rm),
            ),
            thrust_norm: (sp.thrust as f64).clamp(0.0, 1.0),
        };
        let in_mode = self.mode == FlightMode::Offboard;
        if in_mode {
            self.counters.setpoints_obeyed += 1;
        } else {
            self.counters.setpoints_outside_offboard += 1;
            // ArduPilot drops SET_ATTITUDE_TARGET outside the guided modes.
            if self.settings.personality == Personality::Ardupilot {
                return;
            }
        }
        let continuous = matches!(self.last_setpoint, Some((last, _))
            if t - last <= 1.0 / self.settings.offboard_min_rate_hz);
        if !continuous {
            self.stream_start = Some(t);
        }
        self.last_setpoint = Some((t, rsp));
    }

    /// ArduPilot GUIDED: SET_POSITION_TARGET_LOCAL_NED with a position or a velocity
    /// (decoded and validated by `link::messages`). PX4 ignores it here.
    fn position_target(
        &mut self,
        t: f64,
        from: &MavHeader,
        d: &SET_POSITION_TARGET_LOCAL_NED_DATA,
    ) {
        if self.settings.personality != Personality::Ardupilot {
            return;
        }
        if !self.addressed(d.target_system, d.target_component, false) {
            self.counters.rejected_target += 1;
            return;
        }
        let Ok(info) = m::decode_set_position_target(from, d) else {
            self.counters.rejected_setpoint += 1;
            return;
        };
        if self.mode != FlightMode::Guided {
            self.counters.setpoints_outside_offboard += 1;
            return;
        }
        self.counters.setpoints_obeyed += 1;
        if let Some(yaw) = info.yaw {
            self.hold_yaw = yaw;
        }
        self.guided_target = Some(match info.target {
            m::LocalTarget::Position(p) => GuidedTarget::Position {
                position: Vector3::from(p),
                yaw: info.yaw,
            },
            m::LocalTarget::Velocity(v) => GuidedTarget::Velocity {
                velocity: Vector3::from(v),
                yaw: info.yaw,
                since: t,
            },
        });
    }
}
