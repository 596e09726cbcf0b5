//! Mocap attitude: unit quaternions (w, x, y, z) to the ZYX Euler angles of eq. (1). The
//! conversions live in [`crate::model::attitude`], shared with the SITL and the MPC.

pub use crate::model::attitude::{
    euler_from_quaternion, normalised, quaternion_angle, quaternion_from_euler, wrap_angle,
    Quaternion,
};
