//! Helpers shared by integration tests: the repository paths and the peer venv.
#![allow(dead_code)]

use std::path::PathBuf;

/// Repository root.
pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Committed peer fixtures.
pub fn fixtures() -> PathBuf {
    root().join("tests/peers/fixtures")
}

/// The Python of the peer venv: `ROTORWATCH_PEERS_PYTHON`, else `.venv/bin/python` in the
/// repository (what `.ci/run` and `tests/peers/setup.sh` create).
pub fn peer_python() -> Option<PathBuf> {
    if let Ok(p) = std::env::var("ROTORWATCH_PEERS_PYTHON") {
        return Some(PathBuf::from(p));
    }
    let p = root().join(".venv/bin/python");
    p.exists().then_some(p)
}

/// Peer Python, or `None` after printing why the test is skipped. With
/// `ROTORWATCH_PEERS=required` (set by `.ci/run`) a missing venv fails the test instead.
pub fn peer_python_or_skip(test: &str) -> Option<PathBuf> {
    match peer_python() {
        Some(p) => Some(p),
        None => {
            let msg = format!(
                "{test}: SKIPPED: no peer venv (.venv/bin/python or ROTORWATCH_PEERS_PYTHON); create it with tests/peers/setup.sh"
            );
            if std::env::var("ROTORWATCH_PEERS").as_deref() == Ok("required") {
                panic!("{msg}, but ROTORWATCH_PEERS=required");
            }
            eprintln!("{msg}");
            None
        }
    }
}

/// Read a .npy fixture as (shape, f64 data).
pub fn npy(name: &str) -> (Vec<usize>, Vec<f64>) {
    rotorwatch::sigfile::read_npy(&fixtures().join(name)).unwrap_or_else(|e| panic!("fixture {name}: {e}"))
}

/// Rows of a 2-D array.
pub fn rows(shape: &[usize], data: &[f64]) -> Vec<Vec<f64>> {
    data.chunks(shape[1]).map(<[f64]>::to_vec).collect()
}
