//! MAVLink over UDP/TCP/serial (tokio): connections with a pinned peer, message encoding and
//! validated decoding, the vehicle session, setpoint streaming, mocap input, and `.tlog`
//! record and read. Ground floor: imports nothing from `model`.
//!
//! - [`frame`]: sans-I/O framing (CRC, resync, classification of bad input), MAVLink 2 encode.
//! - [`messages`]: typed, validated decode of what we receive; encoders for what we send.
//! - [`thrust`]: newtons ↔ normalised thrust.
//! - [`signing`]: MAVLink 2 signing and verification.
//! - [`lockstep`]: the lockstep handshake of `sitl --lockstep` and `fly --lockstep` (TIMESYNC).
//! - [`timesync`]: answering an autopilot's TIMESYNC requests (its clock sync) outside lockstep.
//! - [`conn`]: async connections (`udpin:`, `udpout:`, `tcpout:`, `serial:`) with stats.
//! - [`tlog`]: `.tlog` writer, tolerant reader, and a recorder thread.
//! - [`seq`]: packet loss from sequence numbers, per sender.
//! - [`reject`]: rate-limited reporting of rejected input (counters in, log lines out).
//!
//! The dialect is ardupilotmega (which includes common), re-exported as [`dialect`].

pub mod conn;
pub mod frame;
pub mod lockstep;
pub mod messages;
pub mod reject;
pub mod seq;
pub mod session;
pub mod signing;
pub mod thrust;
pub mod timesync;
pub mod tlog;

/// The MAVLink dialect we speak.
pub use mavlink::dialects::ardupilotmega as dialect;
pub use mavlink::dialects::ardupilotmega::MavMessage;
pub use mavlink::MavHeader;
