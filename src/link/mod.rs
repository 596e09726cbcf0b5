//! MAVLink over UDP/TCP/serial (tokio): connections with a pinned peer, message encoding and
//! validated decoding, the vehicle session, setpoint streaming, mocap input, and `.tlog`
//! record and read. Ground floor: imports nothing from `model`.
