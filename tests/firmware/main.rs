//! The real-firmware flights, in one test binary: ArduCopter 4.7 SITL with ArduPilot's own
//! slung payload (`ardupilot_sitl`, issue 17) and PX4 v1.15 SITL on SIH (`px4_sitl`,
//! issue 18). Each module's header says what it flies and which environment variable
//! finds its firmware; without it, its tests print SKIPPED and pass, except under `CI`.
//!
//! One binary so that the two autopilots fly side by side (libtest's two threads): the
//! ArduCopter flight (about 110 s) beside the PX4 flights (about 130 s, one PX4 at a time),
//! instead of one after the other. Each module still runs one flight of its own at a time
//! (ArduCopter's fixed ports; PX4's load on two cores), and the two share no port:
//! ArduCopter's TCP 5760–5763 and PX4's UDP ports of instance N (14540 + N and up), the
//! mocap on ephemeral ports. Side by side here (six runs, three of them fresh-clone CI)
//! both passed, every figure within its test's bounds. Run one with its module path, for
//! example `cargo test --release --test firmware px4_sitl::`.

#[path = "../common/mod.rs"]
mod common;

mod ardupilot_sitl;
mod px4_sitl;
