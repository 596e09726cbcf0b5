//! What `slung fly` takes from a received message for its estimator, pure: the sender
//! allow-lists ([`screen`]), the routing of mocap poses (ATT_POS_MOCAP, ODOMETRY, VISION_POSITION_ESTIMATE from the mocap ids) or,
//! with `vehicle_source = "autopilot"`, of the autopilot's own pose (its ODOMETRY in the
//! local NED frame, or, until one comes, LOCAL_POSITION_NED joined with ATTITUDE), the mapping of their stamps onto the ground
//! clock ([`ClockMap`]), the body rates of ATTITUDE, and the autopilot's accelerometer
//! (HIGHRES_IMU, SCALED_IMU; on its boot clock, for the observer's `accel_sigma`). `fly`'s I/O loop and `slung
//! replay` share it, so a replay feeds its estimator exactly what `fly`'s was fed.
//!
//! With `[estimator] load_source = "payload"`, the load's position is the payload's own
//! GLOBAL_POSITION_INT (from `[fly] payload_system_id`), put into the autopilot's local
//! NED frame through its GPS_GLOBAL_ORIGIN (or, failing that, HOME_POSITION and home's
//! local position), with the autopilot's own projection ([`Projection`], from its
//! HEARTBEAT); until an origin has arrived such samples are refused, by name
//! ([`Reject::NoOrigin`]). They carry the payload's own boot time, so they are dated by
//! their arrival.
//!
//! Heights with `vehicle_source = "autopilot"`: an autopilot's local origin need not be on
//! the ground (PX4's EKF2 put the ground at z = +1.5 to +2.2 m NED on its SIH, its
//! barometer's offset), and slung's geofence, references and take-off all take z = 0 to
//! be the ground. So while the autopilot reports itself disarmed (on the ground), the
//! router takes the z of its local pose as the ground's, and subtracts the last such z
//! from every position in the autopilot's frame (the vehicle's pose and the payload's
//! converted positions): heights are then above the take-off point, x and y stay the
//! autopilot's. The shift freezes when the autopilot arms. It is not applied when the load
//! comes from mocap (mocap and the autopilot must then share a frame, as when the EKF
//! fuses the mocap), nor when fly never saw the vehicle disarmed (started in the air):
//! then z is the autopilot's own, and [`Router::take_note`] says so.
//!
//! Input: a decoded message, its header's system id and its arrival time on the ground
//! clock [s]. Frames: NED inertial, FRD body.

use super::clock::ClockMap;
use super::config::{FlyConfig, VehicleSource};
use super::rejects::{screen, AllowList, Reject};
use crate::estimator::{Estimator, ImuSample, LoadSample, LoadSource, VehicleSample};
use crate::link::messages::{AutopilotKind, Inbound, PoseFrame, VelocityFrame};
use crate::model::attitude::unit_quaternion;
use crate::model::geo::{Geodetic, Projection};
use nalgebra::Vector3;

/// One thing for the estimator.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Taken {
    /// A pose of the vehicle (NED position, FRD→NED quaternion).
    Vehicle(VehicleSample),
    /// A position of the load (NED).
    Load(LoadSample),
    /// Body rates measured by the autopilot (FRD) [rad/s], at the arrival time [s].
    Rates(f64, Vector3<f64>),
    /// The vehicle's mocap pose (NED, FRD→NED) while its estimate comes from the autopilot
    /// (`vehicle_source = "autopilot"`): not fused; the estimator places the load samples
    /// of the same mocap frame relative to it ([`Estimator::note_vehicle_mocap`]), and
    /// `--forward-mocap` sends it so that the autopilot's EKF fuses it and its estimate
    /// shares the mocap's frame.
    MocapOnly(VehicleSample),
    /// The autopilot's accelerometer (HIGHRES_IMU, SCALED_IMU): specific force, FRD.
    Imu(ImuSample),
}

impl Taken {
    /// Hand it to the estimator.
    pub fn apply(&self, est: &mut Estimator) {
        match self {
            Taken::Vehicle(v) => {
                est.push_vehicle(v);
            }
            Taken::Load(l) => {
                est.push_load(l);
            }
            Taken::Rates(t, w) => {
                est.note_attitude_rates(*t, *w);
            }
            Taken::MocapOnly(v) => est.note_vehicle_mocap(v),
            Taken::Imu(i) => {
                est.push_imu(i);
            }
        }
    }
}

/// The routing state: the ids, the mocap clock, the autopilot's boot clock and its last
/// attitude.
#[derive(Debug, Clone)]
pub struct Router {
    /// The mocap ids (the autopilot's is given with each message).
    allow: AllowList,
    /// `vehicle_source = "autopilot"`: the vehicle's pose is the autopilot's, not mocap's.
    from_autopilot: bool,
    /// Mocap stamps onto the ground clock (with `[fly] mocap_latency_s`).
    mocap_clock: ClockMap,
    /// The autopilot's boot clock onto the ground clock.
    autopilot_clock: ClockMap,
    /// The autopilot's last ATTITUDE: time_boot_ms and quaternion.
    attitude: Option<(u32, [f64; 4])>,
    /// `load_source = "payload"`: the payload's system id.
    payload_system: Option<u8>,
    /// The autopilot's local NED origin, and whether it came from GPS_GLOBAL_ORIGIN (which
    /// a HOME_POSITION does not replace).
    origin: Option<(Geodetic, bool)>,
    /// How the autopilot maps geodetic positions into its local frame (from its
    /// HEARTBEAT's autopilot type; WGS-84 before it, or for another autopilot).
    projection: Projection,
    /// When the origin was last asked for (ground clock [s]).
    origin_asked: Option<f64>,
    /// Heights above the take-off point (module documentation): vehicle from the
    /// autopilot, load not from mocap.
    to_ground: bool,
    /// The autopilot's local z of the ground, NED [m]: its last pose while disarmed.
    ground_z: Option<f64>,
    /// The autopilot's armed state, from its last HEARTBEAT.
    armed: Option<bool>,
    /// A note for fly's log and events, once ([`Router::take_note`]).
    note: Option<String>,
    /// Whether the note on the ground reference was made.
    noted: bool,
    /// The autopilot's ODOMETRY (local NED) has come: its LOCAL_POSITION_NED is not used
    /// (PX4 sends both, of the same estimate at the same time).
    odometry_seen: bool,
}

/// How often the origin is asked for while it is unknown [s].
pub const ORIGIN_REQUEST_S: f64 = 1.0;

/// The messages that give the autopilot's local origin, asked for in this order with
/// MAV_CMD_REQUEST_MESSAGE: GPS_GLOBAL_ORIGIN (49), HOME_POSITION (242).
pub const ORIGIN_MESSAGES: [u32; 2] = [49, 242];

/// How far apart a LOCAL_POSITION_NED and the ATTITUDE it is joined with may be, in
/// autopilot time [ms].
const JOIN_MS: u32 = 50;

impl Router {
    /// The routing of `[fly]`, for the estimator's `load_source`.
    pub fn new(fly: &FlyConfig, load_source: LoadSource) -> Self {
        let payload_system = (load_source == LoadSource::Payload).then_some(fly.payload_system_id);
        Router {
            allow: AllowList {
                mocap_system: fly.mocap_system_id,
                vehicle_component: fly.vehicle_component_id,
                load_component: fly.load_component_id,
                autopilot_system: None,
                payload_system,
            },
            from_autopilot: fly.vehicle_source == VehicleSource::Autopilot,
            mocap_clock: ClockMap::with_latency(fly.mocap_latency_s),
            autopilot_clock: ClockMap::default(),
            attitude: None,
            payload_system,
            origin: None,
            projection: Projection::Wgs84,
            origin_asked: None,
            to_ground: fly.vehicle_source == VehicleSource::Autopilot
                && load_source != LoadSource::Mocap,
            ground_z: None,
            armed: None,
            note: None,
            noted: false,
            odometry_seen: false,
        }
    }

    /// With `vehicle_source = "autopilot"` (load not from mocap): the autopilot's local z
    /// of the ground the vehicle stood on, NED [m], subtracted from its positions; `None`
    /// before the vehicle was seen disarmed, or without the shift.
    pub fn ground_z(&self) -> Option<f64> {
        self.ground_z
    }

    /// What the router has to say for fly's log, once: the ground reference it froze when
    /// the autopilot armed, or that it has none.
    pub fn take_note(&mut self) -> Option<String> {
        self.note.take()
    }

    /// A position in the autopilot's local frame, NED [m], as fly uses it: with the
    /// shift, z above the ground the vehicle stood on (learnt while disarmed).
    fn above_ground(&mut self, p: [f64; 3], learn: bool) -> [f64; 3] {
        if !self.to_ground {
            return p;
        }
        if learn && self.armed == Some(false) && p[2].is_finite() {
            self.ground_z = Some(p[2]);
        }
        if learn && self.armed == Some(true) && !self.noted {
            self.noted = true;
            self.note = Some(match self.ground_z {
                Some(z) => format!(
                    "vehicle_source = autopilot: heights are above the take-off point, the \
                     autopilot's local z {z:+.2} m NED (its pose while disarmed)"
                ),
                None => "vehicle_source = autopilot: the vehicle was armed before fly saw it on \
                         the ground; heights are the autopilot's local z, not above the take-off \
                         point (the geofence and the take-off assume the ground at z = 0)"
                    .to_string(),
            });
        }
        [p[0], p[1], p[2] - self.ground_z.unwrap_or(0.0)]
    }

    /// Whether to ask the autopilot for its local origin at `t` [s]
    /// ([`ORIGIN_MESSAGES`]): with `load_source = "payload"`, while no origin is known,
    /// every [`ORIGIN_REQUEST_S`]. ArduCopter sends GPS_GLOBAL_ORIGIN and HOME_POSITION
    /// only when they are set, on some mode changes, or when asked; a controller started
    /// after its EKF has an origin would otherwise wait for one forever.
    pub fn origin_request_due(&mut self, t: f64) -> bool {
        if self.payload_system.is_none() || self.origin.is_some() {
            return false;
        }
        if self
            .origin_asked
            .is_some_and(|a| t - a < ORIGIN_REQUEST_S && t >= a)
        {
            return false;
        }
        self.origin_asked = Some(t);
        true
    }

    /// The autopilot's local NED origin, once GPS_GLOBAL_ORIGIN or HOME_POSITION told it.
    pub fn origin(&self) -> Option<Geodetic> {
        self.origin.map(|o| o.0)
    }

    /// What `inbound` from system `sysid` (its header's), arrived at `t` [s], gives the
    /// estimator (`Ok(None)`: nothing), or why it was refused: a sender the allow-lists
    /// refuse, or a stamp the clock map finds implausible. `autopilot` is the discovered
    /// autopilot's system id.
    pub fn take(
        &mut self,
        t: f64,
        sysid: u8,
        inbound: &Inbound,
        autopilot: Option<u8>,
    ) -> Result<Option<Taken>, Reject> {
        self.allow.autopilot_system = autopilot;
        screen(&self.allow, sysid, inbound)?;
        let (mocap_system, vehicle_component, load_component) = (
            self.allow.mocap_system,
            self.allow.vehicle_component,
            self.allow.load_component,
        );
        let sample = |ts: Option<f64>, p: [f64; 3], q: [f64; 4]| VehicleSample {
            t_stamp: ts,
            t_arrival: t,
            position: Vector3::from(p),
            quaternion: q,
            velocity: None,
        };
        let vehicle = |ts, p, q| Some(Taken::Vehicle(sample(ts, p, q)));
        // The autopilot's own pose, with its EKF's velocity (NED; the estimator screens it).
        let autopilot_vehicle = |ts, p, q, v: Option<Vector3<f64>>| {
            Some(Taken::Vehicle(VehicleSample {
                velocity: v,
                ..sample(ts, p, q)
            }))
        };
        let mocap_vehicle = |sysid: u8, compid: u8| {
            sysid == mocap_system && compid == vehicle_component && !self.from_autopilot
        };
        Ok(match inbound {
            Inbound::Mocap(m) if m.sysid == mocap_system => {
                // Every sample of the mocap's clock teaches the clock map, also the
                // vehicle's when the vehicle's pose comes from the autopilot.
                let ts = self.mocap_time(m.time_usec, t)?;
                if m.compid == vehicle_component {
                    let v = sample(ts, m.position_ned, m.q);
                    Some(match self.from_autopilot {
                        true => Taken::MocapOnly(v),
                        false => Taken::Vehicle(v),
                    })
                } else if m.compid == load_component && self.payload_system.is_none() {
                    Some(Taken::Load(LoadSample {
                        t_stamp: ts,
                        t_arrival: t,
                        position: Vector3::from(m.position_ned),
                    }))
                } else {
                    None
                }
            }
            Inbound::Odometry(o) if mocap_vehicle(o.sysid, o.compid) => {
                vehicle(self.mocap_time(o.time_usec, t)?, o.position, o.q)
            }
            Inbound::Vision(v) if mocap_vehicle(v.sysid, v.compid) => {
                vehicle(self.mocap_time(v.time_usec, t)?, v.position_ned, v.q)
            }
            Inbound::Attitude(a) if Some(a.sysid) == autopilot => {
                self.attitude = Some((a.time_boot_ms, a.q));
                Some(Taken::Rates(t, Vector3::from(a.body_rates)))
            }
            Inbound::LocalPosition(lp)
                if self.from_autopilot && Some(lp.sysid) == autopilot && !self.odometry_seen =>
            {
                match self.attitude {
                    Some((ta, q)) if lp.time_boot_ms.abs_diff(ta) <= JOIN_MS => {
                        let ts = self.autopilot_time(u64::from(lp.time_boot_ms) * 1000, t)?;
                        let p = self.above_ground(lp.position_ned, true);
                        autopilot_vehicle(ts, p, q, Some(Vector3::from(lp.velocity_ned)))
                    }
                    _ => None,
                }
            }
            Inbound::Odometry(o)
                if self.from_autopilot
                    && Some(o.sysid) == autopilot
                    && o.frame == PoseFrame::LocalNed =>
            {
                // ODOMETRY carries pose and attitude of one instant: once it comes,
                // LOCAL_POSITION_NED (the same estimate, joined with ATTITUDE) is not used.
                self.odometry_seen = true;
                let ts = self.autopilot_time(o.time_usec, t)?;
                let p = self.above_ground(o.position, true);
                let v = o.velocity.map(|v| match o.velocity_frame {
                    VelocityFrame::Local => Vector3::from(v),
                    // PX4 sends its ODOMETRY's velocity in the body frame.
                    VelocityFrame::BodyFrd => unit_quaternion(&o.q) * Vector3::from(v),
                });
                autopilot_vehicle(ts, p, o.q, v)
            }
            Inbound::Imu(i) if Some(i.sysid) == autopilot => Some(Taken::Imu(ImuSample {
                t_stamp: self.autopilot_time(i.time_usec, t)?,
                t_arrival: t,
                specific_force: Vector3::from(i.specific_force_frd),
            })),
            Inbound::Heartbeat(h) if Some(h.sysid) == autopilot => {
                self.armed = Some(h.armed);
                self.projection = match h.autopilot {
                    AutopilotKind::ArduPilot => Projection::ArduPilot,
                    AutopilotKind::Px4 => Projection::Px4,
                    _ => Projection::Wgs84,
                };
                None
            }
            Inbound::GlobalOrigin(g) if Some(g.sysid) == autopilot => {
                let point = Geodetic {
                    lat_deg: g.lat_deg,
                    lon_deg: g.lon_deg,
                    alt_m: g.alt_m,
                };
                match g.home_ned {
                    None => self.origin = Some((point, true)),
                    Some(h) if !matches!(self.origin, Some((_, true))) => {
                        // Home lies at `h` in the local frame: the origin at −h from home.
                        let back = -Vector3::from(h);
                        self.origin = Some((self.projection.geodetic(&point, &back), false));
                    }
                    Some(_) => {}
                }
                None
            }
            Inbound::GlobalPosition(g) if self.payload_system == Some(g.sysid) => {
                let Some((origin, _)) = self.origin else {
                    return Err(Reject::NoOrigin);
                };
                let r = self.projection.ned(
                    &origin,
                    &Geodetic {
                        lat_deg: g.lat_deg,
                        lon_deg: g.lon_deg,
                        alt_m: g.alt_m,
                    },
                );
                let r = self.above_ground([r.x, r.y, r.z], false);
                Some(Taken::Load(LoadSample {
                    t_stamp: None,
                    t_arrival: t,
                    position: Vector3::from(r),
                }))
            }
            _ => None,
        })
    }

    fn mocap_time(&mut self, stamp_us: u64, t: f64) -> Result<Option<f64>, Reject> {
        self.mocap_clock
            .map(stamp_us, t)
            .map_err(|_| Reject::ImplausibleTime)
    }

    fn autopilot_time(&mut self, stamp_us: u64, t: f64) -> Result<Option<f64>, Reject> {
        self.autopilot_clock
            .map(stamp_us, t)
            .map_err(|_| Reject::ImplausibleTime)
    }
}
