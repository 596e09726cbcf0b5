//! slung: a ground-station offboard controller for a multirotor carrying a heavy slung
//! load, after Notter et al. (2016). See README.md for the tour.
//!
//! Layering: `model` and `link` are the ground floor; `mpc`, `estimator` and `sitl` build
//! on `model` (and `sitl` on `link`); `sim`, `fly` and `replay` compose them; `cli` sits on
//! top. Units are SI. Frames: NED inertial (z down, height = −z), FRD body.
//!
//! Docs give units in brackets (`[s]`, `[m]`, `[rad/s]`, `[N]`), which rustdoc would take
//! for links to items named `s`, `m`, …; the lint is off for that reason alone.
#![allow(rustdoc::broken_intra_doc_links)]
// No unsafe code here: memory safety is the compiler's, which is also why the CI fuzz smoke
// runs without AddressSanitizer (scripts/fuzz-smoke.sh, FUZZ_SANITIZER).
#![forbid(unsafe_code)]

#[cfg(feature = "cli")]
pub mod cli;
pub mod config;
pub mod demo;
pub mod estimator;
pub mod fly;
pub mod identify;
pub mod link;
pub mod metrics;
pub mod model;
pub mod mpc;
pub mod plots;
pub mod replay;
pub mod sim;
pub mod sitl;
pub mod validate;
