//! `rotorwatch analyze` and `rotorwatch cwt` through the real binary.

use std::path::PathBuf;
use std::process::Command;

fn bin() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_rotorwatch"));
    c.env("ROTORWATCH_LOG", "warn");
    c
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("rw-an-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn demo() -> String {
    format!("{}/recordings/rotor_window_demo.f32", env!("CARGO_MANIFEST_DIR"))
}

#[test]
fn analyze_reports_band_and_orders_and_draws() {
    let d = tmp("ok");
    let (png, csv) = (d.join("s.png"), d.join("s.csv"));
    let o = bin()
        .args(["analyze", &demo(), "--rate", "8192", "--stop", "sd:0.1", "--threads", "2", "--json"])
        .args(["--scalogram", png.to_str().unwrap(), "--spectrum", csv.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let w = &j["windows"][0];
    assert!((w["speed_hz"].as_f64().unwrap() / 33.3 - 1.0).abs() < 1e-3, "speed {}", w["speed_hz"]);
    assert_eq!(w["speed_source"], "estimated");
    let cwt2 = w["orders_cwt"][1]["amplitude"].as_f64().unwrap();
    let fft2 = w["orders_fft"][1]["amplitude"].as_f64().unwrap();
    assert!((cwt2 / 0.3 - 1.0).abs() < 0.05 && (fft2 / 0.3 - 1.0).abs() < 0.05, "2X {cwt2} {fft2}");
    assert!(!w["band"]["chosen_imfs"].as_array().unwrap().is_empty());
    assert!(w["band"]["imfs"][0]["reason"].as_str().unwrap().len() > 10);
    // A PNG of sane size, and a CSV row per grid frequency.
    let bytes = std::fs::read(&png).unwrap();
    assert_eq!(&bytes[1..4], b"PNG");
    assert!(bytes.len() > 20_000, "scalogram only {} bytes", bytes.len());
    let lines = std::fs::read_to_string(&csv).unwrap().lines().count();
    assert_eq!(lines, 1 + 128);
    // A given speed is used as given.
    let o = bin().args(["analyze", &demo(), "--rate", "8192", "--stop", "sd:0.1", "--rpm", "1998", "--json"]).output().unwrap();
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(j["windows"][0]["speed_source"], "channel");
    assert!((j["windows"][0]["speed_rpm"].as_f64().unwrap() - 1998.0).abs() < 1e-9);
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn cwt_writes_rows_in_ascending_hz_with_the_cone() {
    let d = tmp("cwt");
    let out = d.join("w.npy");
    let o = bin()
        .args(["cwt", &demo(), "--rate", "8192", "--fmin", "10", "--fmax", "400", "--nfreq", "32", "--log", "--json", "--out", out.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let f: Vec<f64> = j["freqs_hz"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
    assert_eq!(f.len(), 32);
    assert!((f[0] - 10.0).abs() < 1e-9 && (f[31] - 400.0).abs() < 1e-9 && f.windows(2).all(|w| w[1] > w[0]));
    assert!((f[1] / f[0] - f[31] / f[30]).abs() < 1e-9, "geometric spacing");
    assert_eq!(j["coi_samples"].as_array().unwrap().len(), 32);
    let (shape, data) = rotorwatch::sigfile::read_npy(&out).unwrap();
    assert_eq!(shape, vec![32, 32768]);
    // The 1X ridge (33.3 Hz, amplitude 1) reads near 1 mid-window on its nearest row.
    let k = (0..32).min_by(|&a, &b| (f[a] - 33.3).abs().total_cmp(&(f[b] - 33.3).abs())).unwrap();
    let v = data[k * 32768 + 16384];
    assert!(v > 0.8 && v < 1.1, "1X row reads {v}");
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn bad_cwt_and_analyze_options_are_errors() {
    let d = tmp("bad");
    let out = d.join("w.npy");
    for (args, needle) in [
        (vec!["cwt", &demo(), "--rate", "8192", "--fmin", "10", "--fmax", "5000", "--nfreq", "4", "--out", out.to_str().unwrap()], "outside (0, 4096] Hz"),
        (vec!["cwt", &demo(), "--rate", "8192", "--fmin", "10", "--fmax", "100", "--nfreq", "4", "--wavelet", "morlet", "--out", out.to_str().unwrap()], "cmorB-C"),
        (vec!["analyze", &demo(), "--rate", "8192", "--rpm=-3"], "--rpm <RPM> = -3: must be in 1..=100000"),
        (vec!["analyze", &demo(), "--rate", "8192", "--method", "emd"], "ceemdan or iceemdan"),
    ] {
        let o = bin().args(&args).output().unwrap();
        let e = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && e.contains(needle) && !e.contains("panicked"), "{args:?}: {e}");
    }
    std::fs::remove_dir_all(&d).ok();
}

/// A reader that closes the pipe early (`| head`) ends the command quietly, not with a panic.
#[test]
fn a_closed_stdout_ends_cwt_and_analyze_quietly() {
    use std::process::Stdio;
    let d = tmp("pipe");
    let out = d.join("w.npy");
    for args in [vec!["cwt", &demo(), "--rate", "8192", "--fmin", "5", "--fmax", "500", "--nfreq", "64", "--out", out.to_str().unwrap(), "--json"], vec!["analyze", &demo(), "--rate", "8192", "--stop", "sd:0.1", "--ensemble", "10"]] {
        let mut child = bin().args(&args).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap();
        // The reader goes away before the command prints (its analysis takes far longer).
        drop(child.stdout.take());
        let o = child.wait_with_output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!err.contains("panicked") && !err.contains("Broken pipe"), "{args:?}: {err}");
    }
    let _ = std::fs::remove_dir_all(&d);
}

/// `--speed-range` takes MIN,MAX as the README writes it.
#[test]
fn speed_range_is_written_as_the_readme_says() {
    let o = bin().args(["analyze", &demo(), "--rate", "8192", "--stop", "sd:0.1", "--ensemble", "10", "--speed-range", "300,12000", "--json"]).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = bin().args(["analyze", &demo(), "--rate", "8192", "--speed-range", "300"]).output().unwrap();
    assert!(String::from_utf8_lossy(&o.stderr).contains("--speed-range must be MIN,MAX"), "{}", String::from_utf8_lossy(&o.stderr));
}
