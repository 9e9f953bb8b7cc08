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
    let x: Vec<f64> = (0..1250)
        .map(|i| (i as f64 * 0.3).sin() + 0.5 * (i as f64 * 0.03).sin())
        .collect();
    write_f32(&input, &x);
    let out = d.join("imfs.npy");
    let o = bin()
        .args([
            "decompose",
            input.to_str().unwrap(),
            "--rate",
            "1000",
            "--window-s",
            "0.5",
            "--ensemble",
            "8",
            "--stop",
            "sd:0.1",
            "--json",
            "--out",
            out.to_str().unwrap(),
        ])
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
    let rows = j["windows"]
        .as_array()
        .unwrap()
        .iter()
        .map(|w| w["imf_count"].as_u64().unwrap() as usize)
        .max()
        .unwrap()
        + 1;
    assert_eq!(shape, vec![2, rows, 500]);
    // Each window's rows (IMFs, zero padding, residue last) rebuild the input (read as f32).
    for w in 0..2 {
        for j in [0, 123, 499] {
            let s: f64 = (0..rows).map(|r| data[(w * rows + r) * 500 + j]).sum();
            let want = x[w * 500 + j] as f32 as f64;
            assert!(
                (s - want).abs() < 1e-9,
                "window {w} sample {j}: {s} vs {want}"
            );
        }
    }
    std::fs::remove_dir_all(&d).ok();
}

fn fails_with(args: &[&str], needle: &str) {
    let o = bin()
        .arg("decompose")
        .args(args)
        .env("ROTORWATCH_LOG", "warn")
        .output()
        .unwrap();
    let e = stderr(&o);
    assert!(!o.status.success(), "expected failure for {args:?}");
    assert!(!e.contains("panicked"), "panic for {args:?}: {e}");
    assert!(
        e.contains(needle),
        "for {args:?} expected '{needle}' in: {e}"
    );
}

#[test]
fn bad_input_gets_clear_errors() {
    let d = tmp("bad");
    let out = d.join("o.npy");
    let o = out.to_str().unwrap();
    let missing = d.join("missing.f32");
    fails_with(
        &[missing.to_str().unwrap(), "--rate", "100", "--out", o],
        "missing.f32: No such file",
    );
    let empty = d.join("empty.f32");
    std::fs::write(&empty, []).unwrap();
    fails_with(
        &[empty.to_str().unwrap(), "--rate", "100", "--out", o],
        "file is empty",
    );
    let nan = d.join("nan.csv");
    std::fs::write(&nan, "1\n2\nnan\n4\n").unwrap();
    fails_with(
        &[
            nan.to_str().unwrap(),
            "--rate",
            "100",
            "--window-s",
            "0.01",
            "--out",
            o,
        ],
        "sample 2",
    );
    let short = d.join("short.f32");
    write_f32(&short, &[1.0, 2.0, 3.0]);
    fails_with(
        &[short.to_str().unwrap(), "--rate", "100", "--out", o],
        "shorter than one window",
    );
    fails_with(
        &[short.to_str().unwrap(), "--rate", "0", "--out", o],
        "--rate <RATE> = 0: must be in",
    );
    let flat = d.join("flat.f32");
    write_f32(&flat, &[0.25; 400]);
    fails_with(
        &[flat.to_str().unwrap(), "--rate", "100", "--out", o],
        "constant",
    );
    fails_with(
        &[
            flat.to_str().unwrap(),
            "--rate",
            "100",
            "--stop",
            "sd:-2",
            "--out",
            o,
        ],
        "sd:-2",
    );
    fails_with(
        &[
            flat.to_str().unwrap(),
            "--rate",
            "100",
            "--ensemble",
            "1",
            "--out",
            o,
        ],
        "--ensemble <ENSEMBLE> = 1: must be in 2..=100000",
    );
    let unknown = d.join("x.bin");
    std::fs::write(&unknown, [1u8; 8]).unwrap();
    fails_with(
        &[unknown.to_str().unwrap(), "--rate", "100", "--out", o],
        "unknown signal format",
    );
    // An absurd ensemble is refused with the memory it would take, before any allocation.
    let demo = format!(
        "{}/recordings/rotor_window_demo.f32",
        env!("CARGO_MANIFEST_DIR")
    );
    fails_with(
        &[
            &demo,
            "--rate",
            "8192",
            "--ensemble",
            "1000000000",
            "--out",
            o,
        ],
        "--ensemble <ENSEMBLE> = 1000000000: must be in 2..=100000",
    );
    fails_with(
        &[&demo, "--rate", "8192", "--ensemble", "100000", "--out", o],
        "ensemble 100000 at 32768 samples needs a noise plan of about",
    );
    std::fs::remove_dir_all(&d).ok();
}

/// `rotorwatch ARGS` under a 2 GiB address-space limit: an allocation a file, option or
/// setting declares cannot pass unnoticed.
fn limited(args: &[&str]) -> std::process::Output {
    let quoted: Vec<String> = args.iter().map(|a| format!("'{a}'")).collect();
    Command::new("sh")
        .arg("-c")
        .arg(format!(
            "ulimit -v 2097152; exec {} {}",
            env!("CARGO_BIN_EXE_rotorwatch"),
            quoted.join(" ")
        ))
        .env("ROTORWATCH_LOG", "warn")
        .output()
        .unwrap()
}

/// One test class per kind of hostile input that once aborted, hung or was silently misread:
/// options, signal files, settings (daemon configuration, scenario). Each gets a message naming
/// the option, file or key and the value, the documented exit status (2: a usage error found
/// while parsing options; 1: anything found later), no panic, and runs under an address-space
/// limit.
#[test]
fn hostile_options_files_and_settings_get_a_named_refusal_and_the_right_exit_status() {
    let d = tmp("absurd");
    let demo = format!(
        "{}/recordings/rotor_window_demo.f32",
        env!("CARGO_MANIFEST_DIR")
    );
    let csv = d.join("x.csv");
    std::fs::write(&csv, "value\n1\n2\n3\n").unwrap();
    let thousand = d.join("thousand.csv");
    std::fs::write(
        &thousand,
        format!(
            "value\n{}",
            (0..1000).map(|i| format!("{i}\n")).collect::<String>()
        ),
    )
    .unwrap();
    let out = d.join("o.mcap");
    let p = |x: &std::path::Path| x.to_str().unwrap().to_string();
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
    // A WAV whose data chunk declares 4 GiB of a 44-byte file.
    let wav = d.join("huge.wav");
    let mut w = b"RIFF\xff\xff\xff\xffWAVEfmt \x10\x00\x00\x00\x01\x00\x01\x00\x00\x20\x00\x00\x00\x40\x00\x00\x02\x00\x10\x00data".to_vec();
    w.extend_from_slice(&u32::MAX.to_le_bytes());
    std::fs::write(&wav, &w).unwrap();
    // Settings beyond their documented ranges.
    let cfg = |name: &str, text: &str| {
        let f = d.join(name);
        std::fs::write(&f, text).unwrap();
        p(&f)
    };
    let ring = cfg("ring.toml", "[window]\nring_capacity_s = 3e19\n");
    let stall = cfg("stall.toml", "[workers]\nstall_timeout_s = 1e300\n");
    let ens = cfg("ens.toml", "[analysis]\nensemble = 1000000000\n");
    let plan = cfg(
        "plan.toml",
        "[analysis]\nensemble = 1000\nmax_imfs = 20\n[workers]\ncount = 8\n",
    );
    let runin = cfg("runin.toml", "name = \"x\"\nrun_in_s = 1e12\n");
    let force = cfg(
        "force.toml",
        "name = \"x\"\n[interference.impacts]\nforce_n = 1e300\n",
    );
    let nodes = cfg(
        "nodes.toml",
        "name = \"x\"\n[twin.shaft]\nelements = 1000000\n",
    );
    let (o, rep) = (p(&out), p(&d.join("w.npy")));
    let cases: Vec<(Vec<&str>, i32, &str)> = vec![
        (
            vec![
                "import",
                csv.to_str().unwrap(),
                "--input-rate",
                "1e9",
                "-o",
                &o,
            ],
            2,
            "--input-rate <INPUT_RATE> = 1e9: must be in 1..=10000000",
        ),
        (
            vec![
                "import",
                csv.to_str().unwrap(),
                "--input-rate",
                "1e-300",
                "-o",
                &o,
            ],
            2,
            "--input-rate <INPUT_RATE> = 1e-300: must be in",
        ),
        (
            vec![
                "import",
                csv.to_str().unwrap(),
                "--input-rate",
                "8192",
                "--output-rate",
                "0.001",
                "-o",
                &o,
            ],
            2,
            "--output-rate <OUTPUT_RATE> = 0.001: must be in 256..=1000000",
        ),
        (
            vec![
                "import",
                thousand.to_str().unwrap(),
                "--input-rate",
                "1",
                "--output-rate",
                "1000000",
                "-o",
                &o,
            ],
            1,
            "more than 4 GiB",
        ),
        (
            vec![
                "cwt", &demo, "--rate", "8192", "--fmin", "0.0001", "--fmax", "100", "--nfreq",
                "4", "--out", &rep,
            ],
            2,
            "--fmin <FMIN> = 0.0001: must be in",
        ),
        (
            vec![
                "cwt", &demo, "--rate", "8192", "--fmin", "0.002", "--fmax", "100", "--nfreq", "4",
                "--out", &rep,
            ],
            1,
            "is too low for a 32768-sample signal",
        ),
        (
            vec!["alerts", "--wait-s", "nan"],
            2,
            "--wait-s <WAIT_S> = nan: must be in",
        ),
        (
            vec![
                "decompose",
                zero.to_str().unwrap(),
                "--rate",
                "100",
                "--out",
                &rep,
            ],
            1,
            "not a regular file",
        ),
        (
            vec![
                "decompose",
                long.to_str().unwrap(),
                "--rate",
                "100",
                "--out",
                &rep,
            ],
            1,
            "line 1 is longer than",
        ),
        (
            vec![
                "import",
                bomb.to_str().unwrap(),
                "--input-rate",
                "8192",
                "-o",
                &o,
            ],
            1,
            "inflates past 512 MiB",
        ),
        (
            vec!["decompose", wav.to_str().unwrap(), "--out", &rep],
            1,
            "huge.wav",
        ),
        (
            vec!["check-config", &ring],
            1,
            "window.ring_capacity_s = 3e19: must be in 1..=600 s",
        ),
        (
            vec!["check-config", &stall],
            1,
            "workers.stall_timeout_s = 1e300: must be in 1..=86400 s",
        ),
        (
            vec!["run", "--config", &ens, "--rig", "hostile"],
            1,
            "analysis.ensemble = 1000000000: must be in 2..=1000",
        ),
        (vec!["check-config", &plan], 1, "needs noise plans of about"),
        (
            vec!["simulate", &runin, "-o", &o],
            1,
            "run_in_s = 1e12: must be in 0..=600 s",
        ),
        (
            vec!["simulate", &force, "-o", &o],
            1,
            "interference.impacts.force_n = 1e300: must be in 0..=100000 N",
        ),
        (
            vec!["simulate", &nodes, "-o", &o],
            1,
            "shaft.elements = 1000000: must be in 2..=200",
        ),
    ];
    for (args, code, needle) in cases {
        let out = limited(&args);
        let e = stderr(&out);
        assert!(
            !e.contains("panicked") && !e.contains("memory allocation"),
            "{args:?}: {e}"
        );
        assert!(e.contains(needle), "{args:?}: expected '{needle}' in: {e}");
        assert_eq!(out.status.code(), Some(code), "{args:?}: {e}");
    }
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn demo_decomposes_the_built_in_window() {
    let o = bin()
        .args(["demo", "--stop", "sd:0.1", "--threads", "2"])
        .env("ROTORWATCH_LOG", "warn")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("Rotor band"), "{text}");
}
