//! Helpers shared by the end-to-end tests.

#![allow(dead_code, unreachable_pub)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The `corridor` binary under test.
pub fn corridor() -> Command {
    Command::new(env!("CARGO_BIN_EXE_corridor"))
}

/// Runs `corridor` with `args`, asserting success.
pub fn run_ok(args: &[&std::ffi::OsStr]) -> Output {
    let out = corridor().args(args).output().expect("corridor runs");
    assert!(
        out.status.success(),
        "corridor {args:?} failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

pub fn repo_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The Python of the test tools (`scripts/test` sets `CORRIDOR_PYTHON`). In
/// CI it must be there; elsewhere a cross-check is skipped with a note.
pub fn python() -> Option<PathBuf> {
    match std::env::var_os("CORRIDOR_PYTHON") {
        Some(p) => Some(PathBuf::from(p)),
        None => {
            assert!(
                std::env::var_os("CI").is_none(),
                "CI must run the Python cross-checks: use scripts/test (sets CORRIDOR_PYTHON)"
            );
            eprintln!("CORRIDOR_PYTHON not set: Python cross-check skipped (scripts/test sets it)");
            None
        }
    }
}

/// Runs a script of `scripts/crosscheck/` and parses its JSON output.
pub fn crosscheck(python: &Path, script: &str, args: &[&std::ffi::OsStr]) -> serde_json::Value {
    let out = Command::new(python)
        .arg(repo_root().join("scripts/crosscheck").join(script))
        .args(args)
        .output()
        .expect("python runs");
    assert!(
        out.status.success(),
        "{script}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("JSON from the script")
}
