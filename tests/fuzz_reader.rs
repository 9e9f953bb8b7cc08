//! A structure-aware mutation fuzzer over the recording reader and `inspect`, on real
//! recordings: `rotorwatch simulate` output, a CWRU file imported (when ../shared/data is
//! there) and an MCAP written by Python's mcap library (when the peer venv is there).
//!
//! Each mutant is read to its end by `RawReader` and inspected; a panic is a failure, a message
//! read that the original file does not hold (silent corruption) is a failure, and the
//! whole process runs under an address-space limit (2 GiB), so an allocation a file declares
//! cannot go through unnoticed: it would abort the test. Mutations follow the MCAP structure
//! (records are opcode + u64 length): bit flips, bytes set, truncation, ranges duplicated or
//! deleted, record lengths replaced by huge or off-by-a-few values, records swapped.
//!
//! Cases per input: `ROTORWATCH_FUZZ_CASES` (default 1500, about 20 s here); the long run is
//! `ROTORWATCH_FUZZ_CASES=35000 cargo test --release --test fuzz_reader -- --nocapture`
//! (three inputs: 105 000 mutants). A crash found becomes a committed input in
//! tests/fuzz_regressions/ (each is read in every run).

mod common;

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::process::Command;

use rotorwatch::recording::{inspect::inspect, RawMessage, RawReader};

/// Offsets of the records after the magic (opcode at the offset, u64 length after it).
fn records(b: &[u8]) -> Vec<usize> {
    let (mut i, mut out) = (8, Vec::new());
    while i + 9 <= b.len() {
        out.push(i);
        let len = u64::from_le_bytes(b[i + 1..i + 9].try_into().unwrap());
        match (i as u64).checked_add(9).and_then(|v| v.checked_add(len)) {
            Some(next) if next <= b.len() as u64 => i = next as usize,
            _ => break,
        }
    }
    out
}

fn mutate(base: &[u8], rng: &mut common::Rng) -> Vec<u8> {
    let mut b = base.to_vec();
    let recs = records(&b);
    for _ in 0..1 + rng.below(3) {
        if b.is_empty() {
            break;
        }
        let pick = rng.below(8);
        if common::mutate_bytes_once(&mut b, rng, pick, 4096) {
            continue;
        }
        match pick {
            5 | 6 if !recs.is_empty() => {
                // A record's declared length: huge, or a few bytes off.
                let r = recs[rng.below(recs.len())];
                if r + 9 <= b.len() {
                    let old = u64::from_le_bytes(b[r + 1..r + 9].try_into().unwrap());
                    let new = match rng.below(4) {
                        0 => u64::MAX - rng.below(16) as u64,
                        1 => 1 << (30 + rng.below(30)),
                        2 => old.wrapping_add(rng.below(17) as u64).wrapping_sub(8),
                        _ => 0,
                    };
                    b[r + 1..r + 9].copy_from_slice(&new.to_le_bytes());
                }
            }
            _ if recs.len() >= 2 => {
                // Two adjacent records swapped.
                let k = rng.below(recs.len() - 1);
                let (a, c) = (recs[k], recs[k + 1]);
                let end = recs.get(k + 2).copied().unwrap_or(b.len()).min(b.len());
                if a < c && c < end {
                    let (first, second) = (b[a..c].to_vec(), b[c..end].to_vec());
                    b.splice(a..end, second.into_iter().chain(first));
                }
            }
            _ => {}
        }
    }
    b
}

/// A message's identity: its every field, hashed.
fn key(m: &RawMessage) -> u64 {
    use std::hash::{Hash, Hasher};
    let mut h = std::collections::hash_map::DefaultHasher::new();
    format!("{m:?}").hash(&mut h);
    h.finish()
}

/// Reads `path` to its end and inspects it; returns the messages read, as keys.
fn read_all(path: &Path) -> Vec<u64> {
    let keys = RawReader::open(path)
        .map(|r| r.filter_map(Result::ok).map(|m| key(&m)).collect())
        .unwrap_or_default();
    let _ = inspect(path);
    keys
}

fn bin() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_rotorwatch"));
    c.env("ROTORWATCH_LOG", "warn");
    c
}

/// The real recordings the mutants come from.
fn inputs(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let sc = dir.join("short.toml");
    std::fs::write(
        &sc,
        "name = \"fuzz\"\nseed = 3\nduration_s = 8.0\n[speed]\nrpm = 2000.0\n",
    )
    .unwrap();
    let sim = dir.join("sim.mcap");
    assert!(bin()
        .args([
            "simulate",
            sc.to_str().unwrap(),
            "-o",
            sim.to_str().unwrap()
        ])
        .status()
        .unwrap()
        .success());
    out.push(sim);
    let cwru = common::root().join("../shared/data/cwru/normal_0_97.mat");
    if cwru.exists() {
        let p = dir.join("cwru.mcap");
        assert!(bin()
            .args([
                "import",
                cwru.to_str().unwrap(),
                "--input-rate",
                "48000",
                "--units",
                "g",
                "-o",
                p.to_str().unwrap()
            ])
            .status()
            .unwrap()
            .success());
        // A few seconds are enough to carry every record kind; keep mutants quick to read.
        out.push(p);
    } else {
        eprintln!("fuzz_reader: no CWRU data here (../shared/data): that input is skipped");
    }
    if let Some(py) = common::peer_python_or_skip("fuzz input written by Python's mcap") {
        let p = dir.join("python.mcap");
        assert!(Command::new(py)
            .arg(common::root().join("tests/peers/mcap_peers.py"))
            .args(["write", p.to_str().unwrap()])
            .status()
            .unwrap()
            .success());
        out.push(p);
    }
    out
}

#[test]
fn mutants_of_real_recordings_never_crash_the_reader_or_inspect() {
    let dir = std::env::temp_dir().join(format!("rw_fuzz_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let bases = inputs(&dir);
    // After the inputs are made (the child processes inherit no limit from here).
    common::limit_address_space(2 << 30);
    let cases: usize = std::env::var("ROTORWATCH_FUZZ_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1500);
    // Committed regressions first.
    let reg = common::root().join("tests/fuzz_regressions");
    for e in std::fs::read_dir(&reg).into_iter().flatten().flatten() {
        catch_unwind(|| read_all(&e.path()))
            .unwrap_or_else(|_| panic!("regression {} panics", e.path().display()));
    }
    let mutant = dir.join("mutant.mcap");
    let (mut total, mut crashes) = (0usize, Vec::new());
    for (k, base) in bases.iter().enumerate() {
        let bytes = std::fs::read(base).unwrap();
        let intact = read_all(base);
        let known: std::collections::HashSet<u64> = intact.iter().copied().collect();
        let mut rng = common::Rng(0x9E37_79B9_7F4A_7C15 ^ (k as u64 + 1));
        let (mut full, mut partial) = (0, 0);
        for case in 0..cases {
            let m = mutate(&bytes, &mut rng);
            std::fs::write(&mutant, &m).unwrap();
            match catch_unwind(AssertUnwindSafe(|| read_all(&mutant))) {
                Ok(got) => {
                    // No silent corruption: every message read is one the file really holds.
                    if let Some(i) = got.iter().position(|g| !known.contains(g)) {
                        let keep = reg.join(format!(
                            "changed_{}_{case}.mcap",
                            base.file_stem().unwrap().to_string_lossy()
                        ));
                        std::fs::create_dir_all(&reg).unwrap();
                        std::fs::write(&keep, &m).unwrap();
                        panic!("mutant {case} of {}: message {i} read is not in the original; saved {}", base.display(), keep.display());
                    }
                    if got == intact {
                        full += 1
                    } else {
                        partial += 1
                    }
                }
                Err(_) => {
                    let keep = reg.join(format!(
                        "crash_{}_{case}.mcap",
                        base.file_stem().unwrap().to_string_lossy()
                    ));
                    std::fs::create_dir_all(&reg).unwrap();
                    std::fs::write(&keep, &m).unwrap();
                    crashes.push(keep);
                }
            }
            total += 1;
        }
        eprintln!("{}: {cases} mutants ({} bytes, {} messages intact): {full} read whole, {partial} in part", base.display(), bytes.len(), intact.len());
    }
    eprintln!("{total} mutants, {} crashes", crashes.len());
    assert!(crashes.is_empty(), "crashing inputs saved: {crashes:?}");
    let _ = std::fs::remove_dir_all(&dir);
}
