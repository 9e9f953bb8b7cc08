//! `rotorwatch twin modes|bearing|static` with the default Jones-Harris bearings, run as a binary.

use std::process::Command;

fn rw(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_rotorwatch"))
        .args(args)
        .output()
        .unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into(),
        String::from_utf8_lossy(&out.stderr).into(),
    )
}

#[test]
fn modes_json_critical_speed_and_campbell_png() {
    let png = std::env::temp_dir().join(format!("rw_campbell_{}.png", std::process::id()));
    let (ok, out, err) = rw(&[
        "twin",
        "modes",
        "--rpm",
        "3000",
        "--json",
        "--campbell",
        png.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["rpm"], 3000.0);
    let modes = v["modes"].as_array().unwrap();
    let lateral: Vec<_> = modes.iter().filter(|m| m["kind"] == "lateral").collect();
    assert!(lateral.len() >= 4);
    assert!(
        lateral.iter().any(|m| m["whirl"] == "forward")
            && lateral.iter().any(|m| m["whirl"] == "backward")
    );
    for m in &lateral {
        assert!(m["freq_hz"].as_f64().unwrap() > 0.0 && m["zeta"].as_f64().unwrap() > 0.0);
    }
    let crit = v["critical_speeds"].as_array().unwrap();
    let first = crit
        .iter()
        .find(|c| c["whirl"] == "forward" && c["order"] == 1)
        .unwrap()["rpm"]
        .as_f64()
        .unwrap();
    // A light shaft between stiff bearings: near 5200 rpm (1e7 N/m linear bearings give 5229).
    assert!(
        (5000.0..6000.0).contains(&first),
        "first forward critical {first} rpm"
    );
    let size = std::fs::metadata(&png).unwrap().len();
    assert!(size > 10_000, "Campbell PNG of {size} bytes");
    let _ = std::fs::remove_file(&png);
}

#[test]
fn bearing_curves_and_statics_json() {
    let (ok, out, err) = rw(&["twin", "bearing", "--json"]);
    assert!(ok, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    let curves = v["curves"].as_array().unwrap();
    assert_eq!(
        curves
            .iter()
            .map(|c| c["rpm"].as_f64().unwrap())
            .collect::<Vec<_>>(),
        vec![0.0, 6000.0, 10000.0]
    );
    for c in curves {
        let p = c["points"].as_array().unwrap();
        let ai: Vec<f64> = p
            .iter()
            .map(|p| p["inner_angle_deg"].as_f64().unwrap())
            .collect();
        let ao: Vec<f64> = p
            .iter()
            .map(|p| p["outer_angle_deg"].as_f64().unwrap())
            .collect();
        // Heavy axial load: both angles settle above the free angle, and the gap speed opens at
        // light load closes as the load rises.
        let gap = |i: usize| ai[i] - ao[i];
        assert!(
            gap(p.len() - 1) < 0.15 && *ao.last().unwrap() > 15.0,
            "{ai:?} {ao:?}"
        );
        assert!(gap(p.len() - 1) <= gap(0) + 1e-9);
        if c["rpm"] == 10000.0 {
            assert!(
                ai[0] - ao[0] > 2.0,
                "light load at speed separates the angles: {} {}",
                ai[0],
                ao[0]
            );
        }
    }
    let (ok, out, err) = rw(&["twin", "static", "--json"]);
    assert!(ok, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    let loads: Vec<f64> = v["bearing_loads_n"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    // Shaft 0.278 kg + two 0.49 kg disks, symmetric: 6.17 N per bearing.
    let total = 9.81 * (7850.0 * std::f64::consts::PI * 0.005f64.powi(2) * 0.45 + 0.98);
    assert!(
        (loads[0] + loads[1] - total).abs() < 1e-3 * total,
        "{loads:?} vs {total}"
    );
    assert!(v["disk2_sag_m"].as_f64().unwrap() < 0.0);
}

#[test]
fn bad_twin_config_names_file_and_key() {
    let p = std::env::temp_dir().join(format!("rw_twin_bad_{}.toml", std::process::id()));
    std::fs::write(&p, "[shaft]\nelements = 1\n").unwrap();
    let (ok, _, err) = rw(&["twin", "static", "--config", p.to_str().unwrap()]);
    assert!(!ok);
    assert!(
        err.contains("shaft.elements") && err.contains(p.to_str().unwrap()),
        "{err}"
    );
    std::fs::write(&p, "[shaft]\ndiameter = 1\n").unwrap();
    let (ok, _, err) = rw(&["twin", "static", "--config", p.to_str().unwrap()]);
    assert!(!ok && err.contains("diameter"), "{err}");
    let _ = std::fs::remove_file(&p);
}

#[test]
fn simulate_writes_a_readable_recording_with_speed_and_keyphasor() {
    use rotorwatch::recording::{RawMessage, RawReader};
    let root = env!("CARGO_MANIFEST_DIR");
    let out = std::env::temp_dir().join(format!("rw_sim_{}.mcap", std::process::id()));
    let sc = format!("{root}/config/scenarios/crack40_2000.toml");
    let (ok, _, err) = rw(&[
        "simulate",
        &sc,
        "-o",
        out.to_str().unwrap(),
        "--duration",
        "2",
    ]);
    assert!(ok, "{err}");
    let mut samples = std::collections::BTreeMap::<String, usize>::new();
    let mut marks = Vec::new();
    for m in RawReader::open(&out).unwrap() {
        match m.unwrap() {
            RawMessage::Block { topic, block } => {
                assert!(block.samples.iter().all(|v| v.is_finite() && v.abs() < 1e3));
                *samples.entry(topic).or_default() += block.samples.len();
            }
            RawMessage::Speed { speed, .. } => {
                assert_eq!(speed.speed_rpm, 2000.0);
                marks.extend(speed.keyphasor_times_ns);
            }
        }
    }
    assert_eq!(samples.len(), 3, "{samples:?}");
    assert!(samples.values().all(|&n| n == 2 * 8192), "{samples:?}");
    // One keyphasor mark per revolution, 30 ms apart at 2000 rpm.
    assert!((65..=67).contains(&marks.len()), "{} marks", marks.len());
    for w in marks.windows(2) {
        assert!(((w[1] - w[0]) as f64 - 30e6).abs() < 0.2e6, "{:?}", w);
    }
    let _ = std::fs::remove_file(&out);
}

#[test]
fn orbit_json_finds_the_inner_loop_near_half_critical() {
    let root = env!("CARGO_MANIFEST_DIR");
    let png = std::env::temp_dir().join(format!("rw_orbit_{}.png", std::process::id()));
    for (file, want) in [
        ("crack40_halfcrit_quiet", true),
        ("healthy_2000_quiet", false),
    ] {
        let sc = format!("{root}/config/scenarios/{file}.toml");
        let (ok, out, err) = rw(&[
            "twin",
            "orbit",
            &sc,
            "--json",
            "--out",
            png.to_str().unwrap(),
        ]);
        assert!(ok, "{err}");
        let v: serde_json::Value = serde_json::from_str(&out).unwrap();
        assert_eq!(
            v["inner_loop"], want,
            "{file}: turning number {}",
            v["turning_number"]
        );
        assert!(std::fs::metadata(&png).unwrap().len() > 5000);
    }
    let _ = std::fs::remove_file(&png);
}

#[test]
fn every_scenario_file_parses_and_validates() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/config/scenarios");
    let mut n = 0;
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.extension().and_then(|x| x.to_str()) != Some("toml") {
            continue;
        }
        let text = std::fs::read_to_string(&p).unwrap();
        let sc: rotorwatch::twin::scenario::Scenario =
            toml::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        sc.validate()
            .unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        assert_eq!(
            format!("{}.toml", sc.name),
            p.file_name().unwrap().to_str().unwrap(),
            "name matches file"
        );
        n += 1;
    }
    assert!(n >= 22, "{n} scenarios");
}
