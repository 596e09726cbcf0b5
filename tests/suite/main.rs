//! The integration suite: every integration test that needs no process-wide state of its
//! own, in one test binary (one link instead of one per file, and libtest runs tests from
//! all of them side by side: `cargo test` runs test binaries one after the other). Each
//! module was a file of its own under `tests/`; run one with its module path, for example
//! `cargo test --release --test suite observer::` (or a single test by its full path).
//!
//! Kept out, each in a binary of its own: `estimator_alloc` and `fastqp_alloc` (a counting
//! global allocator), `security` (a process-wide tracing subscriber whose log it reads, and
//! a soak that runs alone), and the real-firmware flights `ardupilot_sitl` and `px4_sitl`
//! (fixed ports, and flights that must not share the two cores with the suite).

#[path = "../common/mod.rs"]
mod common;

mod cli;
mod config;
mod demo;
mod estimator;
mod estimator_fuzz;
mod estimator_mocap;
mod fastqp;
mod fly_cli;
mod fly_faults;
mod fly_logic;
mod fly_on_autopilot;
mod fly_run;
mod fly_session;
mod fly_speed;
mod fly_timesync;
mod hostile_input;
mod identify;
mod identify_sim;
mod link_conn;
mod link_golden;
mod link_messages;
mod link_prop;
mod link_tlog;
mod lockstep;
mod lqr;
mod mavsdk_interop;
mod model;
mod mpc;
mod observer;
mod offset_free;
mod replay;
mod replay_damaged;
mod sim_mocap;
mod sitl_ardupilot;
mod sitl_autopilot;
mod sitl_golden;
mod sitl_plant;
mod sitl_server;
mod sitl_vehicle;
mod solve_ahead;
