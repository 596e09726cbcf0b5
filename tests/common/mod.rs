//! Helpers shared by the integration tests that drive third-party MAVLink peers in Python.

use std::path::PathBuf;
use std::process::Command;

/// The repository root.
#[allow(dead_code)]
pub fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The venv's Python (`SLUNG_PYTHON`, default `<repo>/.venv/bin/python`) if it runs the
/// Python statement `probe` (e.g. `import pymavlink`); otherwise `None` after printing
/// `SKIPPED: …` — or a panic when `CI` is set, where a missing peer is a failure.
#[allow(dead_code)]
pub fn python_with(probe: &str, what: &str) -> Option<PathBuf> {
    let py = std::env::var_os("SLUNG_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(".venv/bin/python"));
    let ok = Command::new(&py)
        .args(["-c", probe])
        .output()
        .map(|o| o.status.success())
        .unwrap_or(false);
    if ok {
        return Some(py);
    }
    let msg = format!(
        "python with {what} not found at {} (set SLUNG_PYTHON or run scripts/setup-venv.sh)",
        py.display()
    );
    if std::env::var_os("CI").is_some() {
        panic!("{msg}; CI is set, so this is a failure");
    }
    eprintln!("SKIPPED: {msg}");
    None
}

pub mod firmware;
pub mod fly;

/// Run the calling thread, and every thread and process it starts from now on, under
/// SCHED_IDLE: it gets only CPU that no normal thread wants. For the suite's CPU-bound
/// tests (lockstep flights, replays, fits, property tests), which share two cores with the
/// real-time flights (`cargo test` runs four tests at a time): at normal priority two of
/// them starve a real-time flight's 80 Hz (on a 2-core machine slower than the one the
/// bounds were set on, four real-time flights failed beside two busy loops and passed
/// beside two SCHED_IDLE ones). Any thread may lower itself so; where the OS refuses, the
/// test runs at normal priority and says so.
#[allow(dead_code)]
pub fn yield_to_real_time() {
    #[cfg(unix)]
    {
        use thread_priority::unix::{
            set_thread_priority_and_policy, thread_native_id, NormalThreadSchedulePolicy,
            ThreadSchedulePolicy,
        };
        if let Err(e) = set_thread_priority_and_policy(
            thread_native_id(),
            thread_priority::ThreadPriority::Min,
            ThreadSchedulePolicy::Normal(NormalThreadSchedulePolicy::Idle),
        ) {
            eprintln!("note: SCHED_IDLE refused ({e:?}); this test runs at normal priority");
        }
    }
}

/// Run an async test body on its own two-worker runtime whose threads (and the control
/// threads fly starts from them) run under SCHED_IDLE ([`yield_to_real_time`]): for
/// lockstep flights, which compute as fast as the CPU allows and need no wall clock.
#[allow(dead_code)]
pub fn in_the_background<F: std::future::Future>(body: F) -> F::Output {
    yield_to_real_time();
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .expect("a tokio runtime")
        .block_on(body)
}
