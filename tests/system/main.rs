//! The system tests, in one test binary: whole processes flown against each other, each
//! needing something of its own that the suite's modules must not share.
//! - `ardupilot_sitl` (issue 17): ArduCopter 4.7 SITL with ArduPilot's own slung payload;
//! - `px4_sitl` (issue 18): PX4 v1.15 SITL on SIH;
//! - `security` (issue 8): MAVLink 2 signing, rogue senders and the soak of 10⁵ hostile
//!   datagrams, with a process-wide log subscriber that the soak reads.
//!
//! The firmware modules' headers say what they fly and which environment variable finds
//! their firmware; without it, their tests print SKIPPED and pass, except under `CI`.
//!
//! One binary so that these fly side by side (`cargo test` runs binaries one after the
//! other): the ArduCopter flight (about 110 s) beside the PX4 flights (about 110 s, one PX4
//! at a time) beside the security tests (about 45 s), instead of one after the other. Each
//! module still runs one flight of its own at a time where it must (ArduCopter's fixed
//! ports; PX4's load on two cores; the soak apart from the other security flights), and
//! they share no port: ArduCopter's TCP 5760–5763, PX4's UDP ports of instance N (14540 + N
//! and up), everything else on ephemeral ports. The firmware flights run as child
//! processes (`slung fly`, the harnesses), so the log subscriber sees only the security
//! tests' own fly and SITL. Run one module with its path, for example
//! `cargo test --release --test system px4_sitl::`.

#[path = "../common/mod.rs"]
mod common;

mod ardupilot_sitl;
mod px4_sitl;
mod security;
