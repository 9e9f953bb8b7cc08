//! `rotorwatch decompose` and `rotorwatch run` through the real binary: outputs, JSON, and the
//! error messages for bad input (never a panic).

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_rotorwatch"))
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("rw-cli-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn write_f32(path: &Path, x: &[f64]) {
    let bytes: Vec<u8> = x.iter().flat_map(|&v| (v as f32).to_le_bytes()).collect();
    std::fs::write(path, bytes).unwrap();
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn decompose_writes_windows_imfs_and_json() {
    let d = tmp("ok");
    let input = d.join("x.f32");
    // 2.5 windows of 0.5 s at 1000 Hz: two windows and a skipped tail.
    let x: Vec<f64> = (0..1250).map(|i| (i as f64 * 0.3).sin() + 0.5 * (i as f64 * 0.03).sin()).collect();
    write_f32(&input, &x);
    let out = d.join("imfs.npy");
    let o = bin()
        .args(["decompose", input.to_str().unwrap(), "--rate", "1000", "--window-s", "0.5", "--ensemble", "8", "--stop", "sd:0.1", "--json", "--out", out.to_str().unwrap()])
        .arg("--threads=2")
        .env("ROTORWATCH_LOG", "warn")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(j["windows"].as_array().unwrap().len(), 2);
    assert_eq!(j["skipped_tail_samples"], 250);
    assert_eq!(j["stop_rule"], "sd:0.1");
    let w0 = &j["windows"][0];
    assert!(w0["imf_count"].as_u64().unwrap() >= 2);
    assert!(w0["envelopes"].as_u64().unwrap() > 0);
    assert!(w0["imfs"][0]["sifts"].as_f64().unwrap() >= 1.0);
    assert!(j["elapsed_s"]["plan"].is_number() && j["elapsed_s"]["decompose"].is_number());
    let (shape, data) = rotorwatch::sigfile::read_npy(&out).unwrap();
    let rows = j["windows"].as_array().unwrap().iter().map(|w| w["imf_count"].as_u64().unwrap() as usize).max().unwrap() + 1;
    assert_eq!(shape, vec![2, rows, 500]);
    // Each window's rows (IMFs, zero padding, residue last) rebuild the input (read as f32).
    for w in 0..2 {
        for j in [0, 123, 499] {
            let s: f64 = (0..rows).map(|r| data[(w * rows + r) * 500 + j]).sum();
            let want = x[w * 500 + j] as f32 as f64;
            assert!((s - want).abs() < 1e-9, "window {w} sample {j}: {s} vs {want}");
        }
    }
    std::fs::remove_dir_all(&d).ok();
}

fn fails_with(args: &[&str], needle: &str) {
    let o = bin().arg("decompose").args(args).env("ROTORWATCH_LOG", "warn").output().unwrap();
    let e = stderr(&o);
    assert!(!o.status.success(), "expected failure for {args:?}");
    assert!(!e.contains("panicked"), "panic for {args:?}: {e}");
    assert!(e.contains(needle), "for {args:?} expected '{needle}' in: {e}");
}

#[test]
fn bad_input_gets_clear_errors() {
    let d = tmp("bad");
    let out = d.join("o.npy");
    let o = out.to_str().unwrap();
    let missing = d.join("missing.f32");
    fails_with(&[missing.to_str().unwrap(), "--rate", "100", "--out", o], "missing.f32: No such file");
    let empty = d.join("empty.f32");
    std::fs::write(&empty, []).unwrap();
    fails_with(&[empty.to_str().unwrap(), "--rate", "100", "--out", o], "file is empty");
    let nan = d.join("nan.csv");
    std::fs::write(&nan, "1\n2\nnan\n4\n").unwrap();
    fails_with(&[nan.to_str().unwrap(), "--rate", "100", "--window-s", "0.01", "--out", o], "sample 2");
    let short = d.join("short.f32");
    write_f32(&short, &[1.0, 2.0, 3.0]);
    fails_with(&[short.to_str().unwrap(), "--rate", "100", "--out", o], "shorter than one window");
    fails_with(&[short.to_str().unwrap(), "--rate", "0", "--out", o], "--rate must be a positive");
    let flat = d.join("flat.f32");
    write_f32(&flat, &[0.25; 400]);
    fails_with(&[flat.to_str().unwrap(), "--rate", "100", "--out", o], "constant");
    fails_with(&[flat.to_str().unwrap(), "--rate", "100", "--stop", "sd:-2", "--out", o], "sd:-2");
    fails_with(&[flat.to_str().unwrap(), "--rate", "100", "--ensemble", "1", "--out", o], "ensemble must be >= 2");
    let unknown = d.join("x.bin");
    std::fs::write(&unknown, [1u8; 8]).unwrap();
    fails_with(&[unknown.to_str().unwrap(), "--rate", "100", "--out", o], "unknown signal format");
    // An absurd ensemble is refused with the memory it would take, before any allocation.
    let demo = format!("{}/recordings/rotor_window_demo.f32", env!("CARGO_MANIFEST_DIR"));
    fails_with(&[&demo, "--rate", "8192", "--ensemble", "1000000000", "--out", o], "ensemble 1000000000 at 32768 samples needs a noise plan of about");
    std::fs::remove_dir_all(&d).ok();
}

/// Options that used to abort on an allocation or hang: a message naming the option instead.
#[test]
fn absurd_rates_frequencies_and_scenarios_are_refused() {
    let d = tmp("absurd");
    let demo = format!("{}/recordings/rotor_window_demo.f32", env!("CARGO_MANIFEST_DIR"));
    let csv = d.join("x.csv");
    std::fs::write(&csv, "value\n1\n2\n3\n").unwrap();
    let out = d.join("o.mcap");
    for (args, needle) in [
        (vec!["import", csv.to_str().unwrap(), "--input-rate", "1e9", "-o", out.to_str().unwrap()], "--input-rate must be 1..=1e7 Hz, got 1000000000"),
        (vec!["import", csv.to_str().unwrap(), "--input-rate", "1e-300", "-o", out.to_str().unwrap()], "--input-rate must be"),
        (vec!["import", csv.to_str().unwrap(), "--input-rate", "8192", "--output-rate", "0.001", "-o", out.to_str().unwrap()], "--output-rate must be 256..=1e6 Hz, got 0.001"),
        (vec!["cwt", &demo, "--rate", "8192", "--fmin", "0.0001", "--fmax", "100", "--nfreq", "4", "--out", d.join("w.npy").to_str().unwrap()], "is too low for a 32768-sample signal"),
    ] {
        let o = bin().args(&args).env("ROTORWATCH_LOG", "warn").output().unwrap();
        let e = stderr(&o);
        assert!(!o.status.success() && !e.contains("panicked") && e.contains(needle), "{args:?}: {e}");
    }
    // Inputs that never end or inflate without bound.
    let zero = d.join("zero.csv");
    std::os::unix::fs::symlink("/dev/zero", &zero).unwrap();
    let long = d.join("long.csv");
    std::fs::write(&long, vec![b'1'; 2 << 20]).unwrap();
    let bomb = d.join("bomb.mat");
    {
        use std::io::Write;
        let mut mat = b"MATLAB 5.0 MAT-file, zlib bomb".to_vec();
        mat.resize(116, b' ');
        mat.extend_from_slice(&[0; 8]);
        mat.extend_from_slice(&[0x00, 0x01, b'I', b'M']);
        let mut z = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::best());
        let zeros = vec![0u8; 1 << 20];
        for _ in 0..600 {
            z.write_all(&zeros).unwrap();
        }
        let body = z.finish().unwrap();
        mat.extend_from_slice(&15u32.to_le_bytes());
        mat.extend_from_slice(&(body.len() as u32).to_le_bytes());
        mat.extend_from_slice(&body);
        std::fs::write(&bomb, mat).unwrap();
    }
    for (args, needle) in [
        (vec!["decompose", zero.to_str().unwrap(), "--rate", "100", "--out", d.join("o.npy").to_str().unwrap()], "not a regular file"),
        (vec!["decompose", long.to_str().unwrap(), "--rate", "100", "--out", d.join("o.npy").to_str().unwrap()], "line 1 is longer than"),
        (vec!["import", bomb.to_str().unwrap(), "--input-rate", "8192", "-o", out.to_str().unwrap()], "inflates past 512 MiB"),
    ] {
        let o = Command::new("sh").arg("-c").arg(format!("ulimit -v 2097152; exec {} {}", env!("CARGO_BIN_EXE_rotorwatch"), args.join(" "))).env("ROTORWATCH_LOG", "warn").output().unwrap();
        let e = stderr(&o);
        assert!(!o.status.success() && !e.contains("panicked") && e.contains(needle), "{args:?}: {e}");
    }
    let sc = d.join("runin.toml");
    std::fs::write(&sc, "name = \"x\"\nrun_in_s = 1e12\n").unwrap();
    let o = bin().args(["simulate", sc.to_str().unwrap(), "-o", out.to_str().unwrap()]).env("ROTORWATCH_LOG", "warn").output().unwrap();
    let e = stderr(&o);
    assert!(!o.status.success() && e.contains("run_in_s"), "{e}");
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn demo_decomposes_the_built_in_window() {
    let o = bin().args(["demo", "--stop", "sd:0.1", "--threads", "2"]).env("ROTORWATCH_LOG", "warn").output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("Rotor band"), "{text}");
}
