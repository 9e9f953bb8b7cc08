//! The rotor model against ROSS (ross-rotordynamics) on the same rotor with linear 1e7 N/m bearings
//! in series with the pedestals: lateral natural frequencies at 0 and 3000 rpm, first forward
//! critical speed, unbalance response at disk 2, static sag at disk 2.
//!
//! Uses the committed fixture (tests/peers/fixtures/ross_twin.json); with the peer venv it first
//! regenerates it with tests/peers/ross_peers.py and checks against the fresh one.

mod common;

use rotorwatch::twin::beam::{X, Y};
use rotorwatch::twin::config::TwinConfig;
use rotorwatch::twin::modal::{self, ModeKind, Whirl};
use rotorwatch::twin::report;
use rotorwatch::twin::rotor::{dof, Rotor};
use serde_json::Value;

fn model() -> Rotor {
    let text =
        std::fs::read_to_string(common::root().join("tests/peers/twin_linear.toml")).unwrap();
    let c: TwinConfig = toml::from_str(&text).unwrap();
    Rotor::new(&c).unwrap()
}

fn rel(a: f64, b: f64) -> f64 {
    (a / b - 1.0).abs()
}

fn check(fx: &Value) {
    let rotor = model();
    let beta = fx["beta_s"].as_f64().unwrap();
    assert!(
        rel(rotor.damping_beta_s, beta) < 1e-5,
        "fixture built with beta {beta}, model has {}",
        rotor.damping_beta_s
    );
    for rpm in ["0", "3000"] {
        let peer = fx["modes"][rpm].as_array().unwrap();
        let ours: Vec<_> = modal::modes(&rotor, rpm.parse().unwrap(), 24)
            .unwrap()
            .into_iter()
            .filter(|m| m.kind == ModeKind::Lateral)
            .collect();
        assert!(peer.len() >= 8 && ours.len() >= 8);
        for (k, (p, o)) in peer.iter().zip(&ours).take(8).enumerate() {
            let f = p["freq_hz"].as_f64().unwrap();
            let e = rel(o.freq_hz, f);
            eprintln!(
                "{rpm} rpm lateral {k}: ours {:.3} Hz {:?}, ROSS {f:.3} Hz {} ({:.3} %)",
                o.freq_hz,
                o.whirl,
                p["whirl"],
                e * 100.0
            );
            assert!(e < 0.01, "{rpm} rpm mode {k}: {} vs ROSS {f}", o.freq_hz);
            if rpm != "0" {
                let w = if o.whirl == Whirl::Forward {
                    "forward"
                } else {
                    "backward"
                };
                assert_eq!(p["whirl"].as_str().unwrap(), w, "{rpm} rpm mode {k} whirl");
            }
        }
    }
    let crit = modal::critical_speeds(&rotor, 1, 12000.0).unwrap();
    let first = crit.iter().find(|c| c.whirl == Whirl::Forward).unwrap().rpm;
    let peer = fx["first_forward_critical_rpm"].as_f64().unwrap();
    eprintln!("first forward critical: ours {first:.1} rpm, ROSS {peer:.1} rpm");
    assert!(rel(first, peer) < 0.01);
    let node = rotor.measured_node();
    for rpm in ["1000", "2000", "3000"] {
        let x = modal::unbalance_response(&rotor, rpm.parse().unwrap()).unwrap();
        for (axis, d) in [("x_m", X), ("y_m", Y)] {
            let p = fx["unbalance_disk2"][rpm][axis].as_f64().unwrap();
            let o = x[dof(node, d)].norm();
            eprintln!(
                "unbalance {rpm} rpm {axis}: ours {o:.4e}, ROSS {p:.4e} ({:.3} %)",
                rel(o, p) * 100.0
            );
            assert!(rel(o, p) < 0.02);
        }
    }
    let st = report::statics(&rotor).unwrap();
    let peer = fx["static_sag_disk2_m"].as_f64().unwrap();
    eprintln!(
        "static sag at disk 2 (vs bearings): ours {:.4e}, ROSS {peer:.4e}",
        st.disk2_sag_rel_bearings_m
    );
    assert!(rel(st.disk2_sag_rel_bearings_m, peer) < 0.01);
}

#[test]
fn twin_matches_committed_ross_fixture() {
    let text = std::fs::read_to_string(common::fixtures().join("ross_twin.json")).unwrap();
    check(&serde_json::from_str(&text).unwrap());
}

#[test]
fn twin_matches_ross_run_now() {
    let Some(py) = common::peer_python_or_skip("twin_matches_ross_run_now") else {
        return;
    };
    let dir = std::env::temp_dir().join(format!("rw_ross_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let beta = format!("{:.6e}", model().damping_beta_s);
    let out = std::process::Command::new(py)
        .arg(common::root().join("tests/peers/ross_peers.py"))
        .arg(&dir)
        .arg(&beta)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "ross_peers.py failed (is ross-rotordynamics in the venv?): {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = std::fs::read_to_string(dir.join("ross_twin.json")).unwrap();
    check(&serde_json::from_str(&text).unwrap());
    let _ = std::fs::remove_dir_all(&dir);
}
