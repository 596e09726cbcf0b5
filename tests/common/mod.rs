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
