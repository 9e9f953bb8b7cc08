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
    format!(
        "{}/recordings/rotor_window_demo.f32",
        env!("CARGO_MANIFEST_DIR")
    )
}

#[test]
fn analyze_reports_band_and_orders_and_draws() {
    let d = tmp("ok");
    let (png, csv) = (d.join("s.png"), d.join("s.csv"));
    let o = bin()
        .args([
            "analyze",
            &demo(),
            "--rate",
            "8192",
            "--stop",
            "sd:0.1",
            "--threads",
            "2",
            "--json",
        ])
        .args([
            "--scalogram",
            png.to_str().unwrap(),
            "--spectrum",
            csv.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let w = &j["windows"][0];
    assert!(
        (w["speed_hz"].as_f64().unwrap() / 33.3 - 1.0).abs() < 1e-3,
        "speed {}",
        w["speed_hz"]
    );
    assert_eq!(w["speed_source"], "estimated");
    let cwt2 = w["orders_cwt"][1]["amplitude"].as_f64().unwrap();
    let fft2 = w["orders_fft"][1]["amplitude"].as_f64().unwrap();
    assert!(
        (cwt2 / 0.3 - 1.0).abs() < 0.05 && (fft2 / 0.3 - 1.0).abs() < 0.05,
        "2X {cwt2} {fft2}"
    );
    assert!(!w["band"]["chosen_imfs"].as_array().unwrap().is_empty());
    assert!(w["band"]["imfs"][0]["reason"].as_str().unwrap().len() > 10);
    // A PNG of sane size, and a CSV row per grid frequency.
    let bytes = std::fs::read(&png).unwrap();
    assert_eq!(&bytes[1..4], b"PNG");
    assert!(bytes.len() > 20_000, "scalogram only {} bytes", bytes.len());
    let lines = std::fs::read_to_string(&csv).unwrap().lines().count();
    assert_eq!(lines, 1 + 128);
    // A given speed is used as given.
    let o = bin()
        .args([
            "analyze",
            &demo(),
            "--rate",
            "8192",
            "--stop",
            "sd:0.1",
            "--rpm",
            "1998",
            "--json",
        ])
        .output()
        .unwrap();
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
        .args([
            "cwt",
            &demo(),
            "--rate",
            "8192",
            "--fmin",
            "10",
            "--fmax",
            "400",
            "--nfreq",
            "32",
            "--log",
            "--json",
            "--out",
            out.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let f: Vec<f64> = j["freqs_hz"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert_eq!(f.len(), 32);
    assert!(
        (f[0] - 10.0).abs() < 1e-9
            && (f[31] - 400.0).abs() < 1e-9
            && f.windows(2).all(|w| w[1] > w[0])
    );
    assert!(
        (f[1] / f[0] - f[31] / f[30]).abs() < 1e-9,
        "geometric spacing"
    );
    assert_eq!(j["coi_samples"].as_array().unwrap().len(), 32);
    let (shape, data) = rotorwatch::sigfile::read_npy(&out).unwrap();
    assert_eq!(shape, vec![32, 32768]);
    // The 1X ridge (33.3 Hz, amplitude 1) reads near 1 mid-window on its nearest row.
    let k = (0..32)
        .min_by(|&a, &b| (f[a] - 33.3).abs().total_cmp(&(f[b] - 33.3).abs()))
        .unwrap();
    let v = data[k * 32768 + 16384];
    assert!(v > 0.8 && v < 1.1, "1X row reads {v}");
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn bad_cwt_and_analyze_options_are_errors() {
    let d = tmp("bad");
    let out = d.join("w.npy");
    for (args, needle) in [
        (
            vec![
                "cwt",
                &demo(),
                "--rate",
                "8192",
                "--fmin",
                "10",
                "--fmax",
                "5000",
                "--nfreq",
                "4",
                "--out",
                out.to_str().unwrap(),
            ],
            "outside (0, 4096] Hz",
        ),
        (
            vec![
                "cwt",
                &demo(),
                "--rate",
                "8192",
                "--fmin",
                "10",
                "--fmax",
                "100",
                "--nfreq",
                "4",
                "--wavelet",
                "morlet",
                "--out",
                out.to_str().unwrap(),
            ],
            "cmorB-C",
        ),
        (
            vec!["analyze", &demo(), "--rate", "8192", "--rpm=-3"],
            "--rpm <RPM> = -3: must be in 1..=100000",
        ),
        (
            vec!["analyze", &demo(), "--rate", "8192", "--method", "emd"],
            "ceemdan or iceemdan",
        ),
    ] {
        let o = bin().args(&args).output().unwrap();
        let e = String::from_utf8_lossy(&o.stderr);
        assert!(
            !o.status.success() && e.contains(needle) && !e.contains("panicked"),
            "{args:?}: {e}"
        );
    }
    std::fs::remove_dir_all(&d).ok();
}

/// A reader that closes the pipe early (`| head`) ends the command quietly, not with a panic.
#[test]
fn a_closed_stdout_ends_cwt_and_analyze_quietly() {
    use std::process::Stdio;
    let d = tmp("pipe");
    let out = d.join("w.npy");
    for args in [
        vec![
            "cwt",
            &demo(),
            "--rate",
            "8192",
            "--fmin",
            "5",
            "--fmax",
            "500",
            "--nfreq",
            "64",
            "--out",
            out.to_str().unwrap(),
            "--json",
        ],
        vec![
            "analyze",
            &demo(),
            "--rate",
            "8192",
            "--stop",
            "sd:0.1",
            "--ensemble",
            "10",
        ],
    ] {
        let mut child = bin()
            .args(&args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        // The reader goes away before the command prints (its analysis takes far longer).
        drop(child.stdout.take());
        let o = child.wait_with_output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            !err.contains("panicked") && !err.contains("Broken pipe"),
            "{args:?}: {err}"
        );
    }
    let _ = std::fs::remove_dir_all(&d);
}

/// `--speed-range` takes MIN,MAX as the README writes it.
#[test]
fn speed_range_is_written_as_the_readme_says() {
    let o = bin()
        .args([
            "analyze",
            &demo(),
            "--rate",
            "8192",
            "--stop",
            "sd:0.1",
            "--ensemble",
            "10",
            "--speed-range",
            "300,12000",
            "--json",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = bin()
        .args(["analyze", &demo(), "--rate", "8192", "--speed-range", "300"])
        .output()
        .unwrap();
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("--speed-range must be MIN,MAX"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
}

/// The complex coefficients of a .npy written as complex64 (C order), by hand: the header is
/// what `write_npy` writes, checked here.
fn read_c8(path: &std::path::Path) -> (String, Vec<(f32, f32)>) {
    let b = std::fs::read(path).unwrap();
    assert_eq!(&b[..8], b"\x93NUMPY\x01\x00");
    let hlen = u16::from_le_bytes([b[8], b[9]]) as usize;
    let header = String::from_utf8(b[10..10 + hlen].to_vec()).unwrap();
    let data = b[10 + hlen..]
        .chunks_exact(8)
        .map(|c| {
            (
                f32::from_le_bytes(c[..4].try_into().unwrap()),
                f32::from_le_bytes(c[4..].try_into().unwrap()),
            )
        })
        .collect();
    (header, data)
}

#[test]
fn cwt_complex_reads_amplitude_and_phase_of_a_cosine() {
    let d = tmp("cwtc");
    let (rate, n, f, amp, phi) = (1024.0f64, 4096usize, 40.0f64, 0.7f64, 0.6f64);
    let sig = d.join("c.f32");
    let bytes: Vec<u8> = (0..n)
        .flat_map(|i| {
            ((amp * (2.0 * std::f64::consts::PI * f * i as f64 / rate + phi).cos()) as f32)
                .to_le_bytes()
        })
        .collect();
    std::fs::write(&sig, bytes).unwrap();
    let out = d.join("w.npy");
    let o = bin()
        .args([
            "cwt",
            sig.to_str().unwrap(),
            "--rate",
            "1024",
            "--fmin",
            "40",
            "--fmax",
            "40",
            "--nfreq",
            "1",
            "--complex",
            "--json",
            "--out",
            out.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(j["dtype"], "complex64");
    let (header, w) = read_c8(&out);
    assert!(
        header.contains("'<c8'") && header.contains("(1, 4096)"),
        "{header}"
    );
    assert_eq!(w.len(), n);
    // Away from the ends: A exp(i (2 pi f t + phi)), t from the first sample.
    for i in [1024, 2048, 3000] {
        let want = 2.0 * std::f64::consts::PI * f * i as f64 / rate + phi;
        let (re, im) = (w[i].0 as f64, w[i].1 as f64);
        assert!(
            (re.hypot(im) / amp - 1.0).abs() < 1e-3,
            "|W| at {i}: {}",
            re.hypot(im)
        );
        let dphi = (im.atan2(re) - want).rem_euclid(std::f64::consts::TAU);
        assert!(
            dphi.min(std::f64::consts::TAU - dphi) < 1e-3,
            "phase at {i} off by {dphi} rad"
        );
    }
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn analyze_with_a_daemon_config_reads_as_the_daemon_does() {
    let d = tmp("cfg");
    let cfg = d.join("daemon.toml");
    std::fs::write(&cfg, "[window]\nlength_s = 2.0\nhop_s = 2.0\n[analysis]\nensemble = 10\nstop = \"sd:0.1\"\nseed = 7\nridge = \"median\"\n").unwrap();
    let o = bin()
        .args([
            "analyze",
            &demo(),
            "--rate",
            "8192",
            "--config",
            cfg.to_str().unwrap(),
            "--json",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(j["settings_from"], cfg.to_str().unwrap());
    assert_eq!(
        (
            j["window_s"].as_f64(),
            j["ensemble"].as_u64(),
            j["seed"].as_u64(),
            j["stop_rule"].as_str(),
            j["ridge"].as_str()
        ),
        (Some(2.0), Some(10), Some(7), Some("sd:0.1"), Some("median"))
    );
    assert_eq!(
        j["windows"].as_array().unwrap().len(),
        2,
        "4 s in windows of the config's 2 s"
    );
    // A configuration with an unknown key is refused, naming it.
    std::fs::write(&cfg, "[analysis]\nensembel = 10\n").unwrap();
    let o = bin()
        .args([
            "analyze",
            &demo(),
            "--rate",
            "8192",
            "--config",
            cfg.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("ensembel") && err.contains("daemon.toml"),
        "{err}"
    );
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn analyze_reads_orders_against_the_keyphasor_of_a_recording() {
    let d = tmp("kp");
    let sc = d.join("kp.toml");
    std::fs::write(
        &sc,
        "name = \"kp\"\nseed = 3\nduration_s = 8.0\n[speed]\nrpm = 2000.0\n",
    )
    .unwrap();
    let rec = d.join("kp.mcap");
    let o = bin()
        .args([
            "simulate",
            sc.to_str().unwrap(),
            "-o",
            rec.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = bin()
        .args([
            "analyze",
            rec.to_str().unwrap(),
            "--channel",
            "disk2_x",
            "--ensemble",
            "10",
            "--stop",
            "sd:0.1",
            "--json",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    for w in j["windows"].as_array().unwrap() {
        let kp = &w["orders_keyphasor"];
        // 2000 rpm over 4 s: 133 marks, 132 whole revolutions at most.
        let revs = kp["revolutions"].as_u64().unwrap();
        assert!((125..=133).contains(&revs), "{revs} revolutions");
        // The same 1X as the window's FFT reads, by an independent route.
        let (k1, f1) = (
            kp["orders"][0]["amplitude"].as_f64().unwrap(),
            w["orders_fft"][0]["amplitude"].as_f64().unwrap(),
        );
        assert!(
            (k1 / f1 - 1.0).abs() < 0.02,
            "1X against the keyphasor {k1} vs FFT {f1}"
        );
        let lag = kp["orders"][0]["phase_lag_deg"].as_f64().unwrap();
        assert!((0.0..360.0).contains(&lag), "{lag}");
    }
    // At steady speed the phase against the keyphasor holds window to window, which the
    // window-centre phase of the FFT only does when the window holds whole revolutions.
    let lags: Vec<f64> = j["windows"]
        .as_array()
        .unwrap()
        .iter()
        .map(|w| {
            w["orders_keyphasor"]["orders"][0]["phase_lag_deg"]
                .as_f64()
                .unwrap()
        })
        .collect();
    let d_lag = (lags[1] - lags[0]).rem_euclid(360.0);
    assert!(d_lag.min(360.0 - d_lag) < 2.0, "1X lag {lags:?}");
    std::fs::remove_dir_all(&d).ok();
}
