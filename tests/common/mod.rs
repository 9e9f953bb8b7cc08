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
    rotorwatch::sigfile::read_npy(&fixtures().join(name))
        .unwrap_or_else(|e| panic!("fixture {name}: {e}"))
}

/// Rows of a 2-D array.
pub fn rows(shape: &[usize], data: &[f64]) -> Vec<Vec<f64>> {
    data.chunks(shape[1]).map(<[f64]>::to_vec).collect()
}

/// xorshift64*: the fuzzers' deterministic generator, no crate.
pub struct Rng(pub u64);

impl Rng {
    pub fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    pub fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

/// Limit this process's address space (a fuzzer's): an allocation a file declares then aborts
/// the test instead of passing unnoticed.
pub fn limit_address_space(bytes: u64) {
    let lim = libc::rlimit {
        rlim_cur: bytes,
        rlim_max: bytes,
    };
    // SAFETY: setrlimit with a valid struct has no memory-safety preconditions.
    let rc = unsafe { libc::setrlimit(libc::RLIMIT_AS, &lim) };
    assert_eq!(rc, 0, "setrlimit");
}

/// One byte-level mutation of `b` (a bit flipped, a byte set, a cut, a range of up to `span`
/// bytes duplicated or deleted); `false` when the pick was none of these (the caller's own).
pub fn mutate_bytes_once(b: &mut Vec<u8>, rng: &mut Rng, pick: usize, span: usize) -> bool {
    if b.is_empty() {
        return true;
    }
    match pick {
        0 => {
            let i = rng.below(b.len());
            b[i] ^= 1 << rng.below(8);
        }
        1 => {
            let i = rng.below(b.len());
            b[i] = [0x00, 0xFF, 0x7F, 0x80][rng.below(4)];
        }
        2 => b.truncate(rng.below(b.len())),
        3 => {
            let (i, n) = (rng.below(b.len()), rng.below(span));
            let dup = b[i..(i + n).min(b.len())].to_vec();
            b.splice(i..i, dup);
        }
        4 => {
            let (i, n) = (rng.below(b.len()), rng.below(span));
            let end = (i + n).min(b.len());
            b.drain(i..end);
        }
        _ => return false,
    }
    true
}

/// Runs `c` to its end, killing it (SIGKILL) if it outlives `secs`: a command that should be
/// refused at once must fail the test, not hang it.
pub fn output_within(c: &mut std::process::Command, secs: f64) -> std::process::Output {
    use std::process::Stdio;
    let child = c
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn");
    let pid = child.id();
    let (tx, rx) = std::sync::mpsc::channel::<()>();
    let watchdog = std::thread::spawn(move || {
        if rx
            .recv_timeout(std::time::Duration::from_secs_f64(secs))
            .is_err()
        {
            let _ = std::process::Command::new("kill")
                .args(["-9", &pid.to_string()])
                .status();
        }
    });
    let out = child.wait_with_output().expect("wait");
    let _ = tx.send(());
    let _ = watchdog.join();
    out
}

/// The rotorwatch binary, logging at info, without injected faults.
pub fn bin() -> std::process::Command {
    let mut c = std::process::Command::new(env!("CARGO_BIN_EXE_rotorwatch"));
    c.env("ROTORWATCH_LOG", "info")
        .env_remove("ROTORWATCH_FAULT");
    c
}

/// A `secs` twin scenario at 2000 rpm (seed 5) whose crack appears at `crack_at` s and is 40 %
/// deep a moment later, written as `short.toml` in `d`.
pub fn short_scenario(d: &std::path::Path, secs: f64, crack_at: f64) -> PathBuf {
    let p = d.join("short.toml");
    std::fs::write(
        &p,
        format!("name = \"short\"\nseed = 5\nduration_s = {secs}\n[speed]\nrpm = 2000.0\n[crack]\ngrowth = [[{crack_at}, 0.0], [{}, 0.4]]\n", crack_at + 0.01),
    )
    .unwrap();
    p
}
