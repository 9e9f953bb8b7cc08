//! EMD and CEEMDAN against PyEMD and emd on the foundation issue's rotor-like window.
//!
//! The fixtures in tests/peers/fixtures were written by tests/peers/emd_peers.py; the live test
//! reruns the peers' EMD when the peer venv exists (always in CI).

mod common;

use rotorwatch::dsp::ceemdan::{CeemdanConfig, CeemdanPlan, Formulation};
use rotorwatch::dsp::emd::{emd, SiftConfig, StopRule};
use rotorwatch::dsp::select::{imfs_peaking_in, sum_of};
use rotorwatch::dsp::stats::{correlation, tone_amplitude};

const FS: f64 = 8192.0;
const F1: f64 = 33.3;

fn window() -> Vec<f64> {
    common::npy("rotor_window.npy").1
}

fn ours_fixed10(x: &[f64]) -> Vec<Vec<f64>> {
    let cfg = SiftConfig {
        stop: StopRule::Fixed(10),
        max_sifts: 50,
        nbsym: 2,
    };
    emd(x, &cfg, Some(5)).unwrap().imfs
}

fn check_emd_against(name: &str, peer: &[Vec<f64>], ours: &[Vec<f64>]) {
    assert_eq!(peer.len(), 5, "{name}: expected 5 IMFs");
    for (k, (p, o)) in peer.iter().zip(ours).enumerate() {
        let c = correlation(p, o);
        println!("EMD IMF {} vs {name}: correlation {c:.5}", k + 1);
        assert!(
            c >= 0.99,
            "IMF {} vs {name}: correlation {c:.4} < 0.99",
            k + 1
        );
    }
}

#[test]
fn emd_matches_pyemd_and_emd_fixtures() {
    let x = window();
    let ours = ours_fixed10(&x);
    for (name, file) in [
        ("PyEMD", "pyemd_emd_fixed10.npy"),
        ("emd", "emd_sift_fixed10.npy"),
    ] {
        let (shape, data) = common::npy(file);
        check_emd_against(name, &common::rows(&shape, &data), &ours);
    }
}

#[test]
fn emd_matches_live_peers() {
    let Some(py) = common::peer_python_or_skip("emd_matches_live_peers") else {
        return;
    };
    let out = std::env::temp_dir().join(format!("rw-peers-emd-{}", std::process::id()));
    let status = std::process::Command::new(&py)
        .arg(common::root().join("tests/peers/emd_peers.py"))
        .args(["live", out.to_str().unwrap()])
        .status()
        .expect("running the peer script");
    assert!(status.success(), "tests/peers/emd_peers.py live failed");
    let ours = ours_fixed10(&window());
    for (name, file) in [
        ("PyEMD (live)", "pyemd_emd_fixed10.npy"),
        ("emd (live)", "emd_sift_fixed10.npy"),
    ] {
        let (shape, data) = rotorwatch::sigfile::read_npy(&out.join(file)).unwrap();
        check_emd_against(name, &common::rows(&shape, &data), &ours);
    }
    std::fs::remove_dir_all(&out).ok();
}

/// 1X and 2X of the band sum (IMFs peaking in 0.5X..4.5X), and its correlation with the truth.
fn band_reading(imfs: &[Vec<f64>], rotor: &[f64]) -> (f64, f64, f64, Vec<usize>) {
    let chosen = imfs_peaking_in(imfs, FS, 0.5 * F1, 4.5 * F1);
    let s = sum_of(imfs, &chosen, rotor.len());
    (
        tone_amplitude(&s, FS, F1),
        tone_amplitude(&s, FS, 2.0 * F1),
        correlation(&s, rotor),
        chosen,
    )
}

#[test]
fn ceemdan_band_sum_keeps_1x_and_2x_like_the_peers() {
    let x = window();
    let rotor = common::npy("rotor_window_rotor.npy").1;
    let peers: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(common::fixtures().join("ceemdan_peers.json")).unwrap(),
    )
    .unwrap();
    let best_peer = |key: &str| {
        peers["peers"]
            .as_object()
            .unwrap()
            .values()
            .map(|p| p[key].as_f64().unwrap())
            .fold(f64::INFINITY, f64::min)
    };
    for formulation in [Formulation::Ceemdan, Formulation::Iceemdan] {
        for stop in [StopRule::RILLING, StopRule::Sd(0.1)] {
            let cfg = CeemdanConfig {
                formulation,
                threads: 2,
                seed: 1,
                sift: SiftConfig {
                    stop,
                    ..Default::default()
                },
                ..Default::default()
            };
            let d = CeemdanPlan::new(x.len(), cfg)
                .unwrap()
                .decompose(&x)
                .unwrap();
            let (a1, a2, corr, chosen) = band_reading(&d.imfs, &rotor);
            let (e1, e2) = ((a1 - 1.0).abs(), (a2 / 0.3 - 1.0).abs());
            println!("{formulation:?} {stop}: band IMFs {chosen:?}, 1X {a1:.4} ({:.2}%), 2X {a2:.4} ({:.2}%), corr {corr:.4}", 100.0 * e1, 100.0 * e2);
            assert!(
                e1 < 0.05 && e2 < 0.05,
                "{formulation:?} {stop}: 1X error {e1:.4}, 2X error {e2:.4}"
            );
            if stop == StopRule::Sd(0.1) {
                // emd's own rule: as well as the better peer, within the spread over seeds
                // (about 0.1 percentage point).
                assert!(
                    e1 <= best_peer("err_1x") + 0.0025 && e2 <= best_peer("err_2x") + 0.0025,
                    "{formulation:?} {stop} worse than the peers"
                );
            }
        }
    }
}
