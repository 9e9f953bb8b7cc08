//! Mutation fuzzing of every other input rotorwatch reads: signal files (CSV, WAV, .npy, raw
//! f32, MATLAB .mat) and the TOML of daemon configurations and scenarios.
//!
//! Signal files get byte mutations (bit flips, bytes set, truncation, ranges duplicated or
//! deleted, header fields replaced by huge values) and, for CSV, text ones (long lines, huge
//! and non-finite numbers). TOML gets token mutations: a number replaced by an extreme (0, -1,
//! 1e300, nan, inf, the largest integers), a line deleted, duplicated or swapped. Every mutant
//! must give a value or an error, never a panic; the process runs under a 2 GiB address-space
//! limit, so an allocation a file declares cannot pass unnoticed. A configuration that
//! validates must also size its start-up (rings, windows, noise plans) without a panic.
//!
//! Cases per input: `ROTORWATCH_FUZZ_CASES` (default 1500, as the recording fuzzer).

mod common;

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};

use rotorwatch::config::DaemonConfig;
use rotorwatch::sigfile;
use rotorwatch::twin::scenario::Scenario;

fn cases() -> usize {
    std::env::var("ROTORWATCH_FUZZ_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1500)
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("rw_fuzz_inputs_{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d.join(name)
}

/// Byte mutations, with 4- and 8-byte fields (lengths, counts, dimensions) replaced by huge
/// values where the header is.
fn mutate_bytes(base: &[u8], rng: &mut common::Rng) -> Vec<u8> {
    let mut b = base.to_vec();
    for _ in 0..1 + rng.below(3) {
        if b.is_empty() {
            break;
        }
        let pick = rng.below(7);
        if common::mutate_bytes_once(&mut b, rng, pick, 512) {
            continue;
        }
        // A header field: anywhere in the first 256 bytes.
        let i = rng.below(b.len().min(256));
        let v: [u8; 8] = [u64::MAX, 1 << 40, 1 << 31, 0x7FFF_FFFF, 0][rng.below(5)].to_le_bytes();
        let n = if rng.below(2) == 0 { 4 } else { 8 };
        let end = (i + n).min(b.len());
        b[i..end].copy_from_slice(&v[..end - i]);
    }
    b
}

/// Text mutations of a CSV: a field replaced by an extreme, a very long line, a line lost.
fn mutate_csv(base: &str, rng: &mut common::Rng) -> Vec<u8> {
    let mut lines: Vec<String> = base.lines().map(String::from).collect();
    match rng.below(4) {
        0 => {
            let k = rng.below(lines.len());
            lines[k] = [
                "nan",
                "inf",
                "-1e309",
                "1e308",
                "",
                ",,,",
                "0x10",
                "1,2,3,4,5,6,7,8,9",
            ][rng.below(8)]
            .into();
        }
        1 => {
            let k = rng.below(lines.len());
            lines[k] = "9".repeat([10, 1000, 2 << 20][rng.below(3)]);
        }
        2 => {
            let k = rng.below(lines.len());
            lines.remove(k);
        }
        _ => return mutate_bytes(base.as_bytes(), rng),
    }
    lines.join("\n").into_bytes()
}

/// A 16-bit PCM WAV of `ch` channels.
fn wav(ch: u16, frames: usize) -> Vec<u8> {
    let data = frames * ch as usize * 2;
    let mut b = Vec::new();
    b.extend_from_slice(b"RIFF");
    b.extend_from_slice(&(36 + data as u32).to_le_bytes());
    b.extend_from_slice(b"WAVEfmt ");
    b.extend_from_slice(&16u32.to_le_bytes());
    b.extend_from_slice(&1u16.to_le_bytes());
    b.extend_from_slice(&ch.to_le_bytes());
    b.extend_from_slice(&8192u32.to_le_bytes());
    b.extend_from_slice(&(8192 * ch as u32 * 2).to_le_bytes());
    b.extend_from_slice(&(ch * 2).to_le_bytes());
    b.extend_from_slice(&16u16.to_le_bytes());
    b.extend_from_slice(b"data");
    b.extend_from_slice(&(data as u32).to_le_bytes());
    for i in 0..frames * ch as usize {
        b.extend_from_slice(&(((i as f64 * 0.1).sin() * 20000.0) as i16).to_le_bytes());
    }
    b
}

/// Reads `path` with every reader that takes its kind; true when something was read.
fn read_any(path: &Path) -> bool {
    let ext = path.extension().unwrap().to_str().unwrap();
    let ok = sigfile::read_signal(path).is_ok();
    match ext {
        "csv" => sigfile::read_csv_columns(path).is_ok() || ok,
        "wav" => sigfile::read_wav_channels(path).is_ok() || ok,
        "mat" => sigfile::read_mat(path).is_ok(),
        _ => ok,
    }
}

#[test]
fn mutants_of_signal_files_and_settings_never_crash_their_readers() {
    // The seeds, written before the limit.
    let csv_text: String = std::iter::once("time_s,x_m,y_m".to_string())
        .chain((0..400).map(|i| {
            format!(
                "{},{},{}",
                i as f64 / 8192.0,
                (i as f64 * 0.1).sin(),
                (i as f64 * 0.2).cos()
            )
        }))
        .collect::<Vec<_>>()
        .join("\n");
    let npy = tmp("seed.npy");
    sigfile::write_npy(
        &npy,
        &[512],
        &(0..512).map(|i| i as f64).collect::<Vec<_>>(),
    )
    .unwrap();
    let mut seeds: Vec<(&str, Vec<u8>)> = vec![
        ("csv", csv_text.clone().into_bytes()),
        ("wav", wav(2, 512)),
        ("npy", std::fs::read(&npy).unwrap()),
        (
            "f32",
            (0..512).flat_map(|i| (i as f32).to_le_bytes()).collect(),
        ),
    ];
    let mat = common::root().join("../shared/data/cwru/normal_0_97.mat");
    if mat.exists() {
        seeds.push(("mat", std::fs::read(&mat).unwrap()));
    } else {
        eprintln!("fuzz_inputs: no CWRU .mat here (../shared/data): that seed is skipped");
    }
    let configs: Vec<(PathBuf, String)> =
        std::iter::once(common::root().join("config/rotorwatch.toml"))
            .chain(
                [
                    "default.toml",
                    "crack40_2000_impacts.toml",
                    "runup_crack40.toml",
                ]
                .iter()
                .map(|n| common::root().join("config/scenarios").join(n)),
            )
            .map(|p| {
                let t = std::fs::read_to_string(&p).unwrap();
                (p, t)
            })
            .collect();
    common::limit_address_space(2 << 30);

    let n = cases();
    let mut rng = common::Rng(0x51_6E_A1);
    for (ext, seed) in &seeds {
        let p = tmp(&format!("mutant.{ext}"));
        let mut read = 0;
        let cases = n;
        for case in 0..cases {
            let m = if *ext == "csv" {
                mutate_csv(&csv_text, &mut rng)
            } else {
                mutate_bytes(seed, &mut rng)
            };
            std::fs::write(&p, &m).unwrap();
            match catch_unwind(AssertUnwindSafe(|| read_any(&p))) {
                Ok(r) => read += r as usize,
                Err(_) => {
                    let keep = common::root()
                        .join(format!("tests/fuzz_regressions/crash_{ext}_{case}.{ext}"));
                    std::fs::write(&keep, &m).unwrap();
                    panic!("{ext} mutant {case} panics; saved {}", keep.display());
                }
            }
        }
        eprintln!("{ext}: {cases} mutants, {read} still read");
    }

    const EXTREMES: [&str; 12] = [
        "0",
        "-1",
        "1e300",
        "-1e300",
        "nan",
        "inf",
        "-inf",
        "18446744073709551615",
        "9223372036854775807",
        "1e-300",
        "\"x\"",
        "[]",
    ];
    for (path, text) in &configs {
        let is_config = path.ends_with("rotorwatch.toml");
        let (mut valid, mut refused) = (0, 0);
        for case in 0..n {
            let mut lines: Vec<String> = text.lines().map(String::from).collect();
            for _ in 0..1 + rng.below(2) {
                let k = rng.below(lines.len());
                match rng.below(5) {
                    0 | 1 => {
                        // A value replaced by an extreme.
                        if let Some((key, _)) = lines[k].split_once('=') {
                            lines[k] = format!("{key}= {}", EXTREMES[rng.below(EXTREMES.len())]);
                        }
                    }
                    2 => {
                        lines.remove(k);
                    }
                    3 => {
                        let l = lines[k].clone();
                        lines.insert(k, l);
                    }
                    _ => {
                        let j = rng.below(lines.len());
                        lines.swap(k, j);
                    }
                }
                if lines.is_empty() {
                    break;
                }
            }
            let m = lines.join("\n");
            let r = catch_unwind(AssertUnwindSafe(|| {
                if is_config {
                    DaemonConfig::parse(&m, "mutant.toml")
                        .map(|c| {
                            // What start-up sizes from it.
                            let _ = (
                                c.ring_frames(),
                                c.worker_layout(),
                                c.window_samples(8192.0),
                                c.window_samples(1e6),
                            );
                        })
                        .is_ok()
                } else {
                    toml::from_str::<Scenario>(&m)
                        .ok()
                        .is_some_and(|s| s.validate().is_ok())
                }
            }));
            match r {
                Ok(true) => valid += 1,
                Ok(false) => refused += 1,
                Err(_) => {
                    let keep = common::root()
                        .join(format!("tests/fuzz_regressions/crash_toml_{case}.toml"));
                    std::fs::write(&keep, &m).unwrap();
                    panic!(
                        "mutant {case} of {} panics; saved {}",
                        path.display(),
                        keep.display()
                    );
                }
            }
        }
        eprintln!(
            "{}: {n} mutants, {valid} valid, {refused} refused",
            path.display()
        );
    }
    let _ = std::fs::remove_dir_all(npy.parent().unwrap());
}
