//! The CWT against PyWavelets (cmor8.0-1.0, method 'fft') on a chirp plus tones.
//!
//! PyWavelets is L2-normalised, zero-pads, applies a one-sample box filter |sinc(pi f / fs)| to
//! the signal (it integrates the wavelet and differentiates with np.diff), and delays each row
//! by a scale-dependent fraction of a sample (it samples the wavelet from its lower bound; the
//! script measures each row's delay from PyWavelets' impulse response). The comparison maps the
//! normalisation (|W_ours| = 2 |W_pywt| / sqrt(scale)), gives our input the same zero padding,
//! box and row delays, then asks for 1e-3 relative agreement outside the cone of influence
//! wherever |W| is above 1 % of its maximum.

mod common;

use std::path::Path;

use rotorwatch::dsp::cwt::{CwtPlan, CwtScratch, Morlet, Padding};
use rustfft::num_complex::Complex;
use rustfft::FftPlanner;

fn check_against(dir: &Path, label: &str) {
    let x = rotorwatch::sigfile::read_npy(&dir.join("cwt_signal.npy"))
        .unwrap()
        .1;
    let (shape, pywt) = rotorwatch::sigfile::read_npy(&dir.join("cwt_pywt_abs.npy")).unwrap();
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("cwt_pywt.json")).unwrap()).unwrap();
    let fs = meta["fs_hz"].as_f64().unwrap();
    let freqs: Vec<f64> = meta["freqs_hz"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    let scales: Vec<f64> = meta["scales"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    let n = x.len();
    assert_eq!(shape, vec![freqs.len(), n]);
    let wav: Morlet = meta["wavelet"].as_str().unwrap().parse().unwrap();

    // Zero padding (as PyWavelets) wide enough that the circular transform is linear.
    let pad = (8.0 * wav.sigma_t(freqs[0]) * fs).ceil() as usize;
    let len = n + 2 * pad;
    let mut buf: Vec<Complex<f64>> = (0..len)
        .map(|i| {
            Complex::new(
                if (pad..pad + n).contains(&i) {
                    x[i - pad]
                } else {
                    0.0
                },
                0.0,
            )
        })
        .collect();
    // PyWavelets' box filter: a real sinc(f / fs) on every frequency.
    let mut planner = FftPlanner::<f64>::new();
    planner.plan_fft_forward(len).process(&mut buf);
    for (k, c) in buf.iter_mut().enumerate() {
        let f = if k <= len / 2 {
            k as f64
        } else {
            k as f64 - len as f64
        } / len as f64;
        let box_ = if f == 0.0 {
            1.0
        } else {
            (std::f64::consts::PI * f).sin() / (std::f64::consts::PI * f)
        };
        *c *= box_ / len as f64;
    }
    let delays: Vec<f64> = meta["delays_samples"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    let cone = CwtPlan::<f64>::new(n, fs, &freqs, wav, Padding::None, &mut planner).unwrap();
    let mut ours = vec![Vec::new(); freqs.len()];
    for (k, &f) in freqs.iter().enumerate() {
        // This row's input delayed by PyWavelets' measured delay for the row.
        let mut d: Vec<Complex<f64>> = buf
            .iter()
            .enumerate()
            .map(|(j, c)| {
                let fr = if j <= len / 2 {
                    j as f64
                } else {
                    j as f64 - len as f64
                } / len as f64;
                c * Complex::from_polar(1.0, -std::f64::consts::TAU * fr * delays[k])
            })
            .collect();
        planner.plan_fft_inverse(len).process(&mut d);
        let xk: Vec<f64> = d.iter().map(|c| c.re).collect();
        let plan = CwtPlan::<f64>::new(len, fs, &[f], wav, Padding::None, &mut planner).unwrap();
        plan.transform(&xk, &mut CwtScratch::default(), |_, row| {
            ours[k] = row[pad..pad + n].iter().map(|c| c.norm()).collect()
        });
    }
    let mapped: Vec<f64> = (0..freqs.len())
        .flat_map(|k| (0..n).map(move |b| (k, b)))
        .map(|(k, b)| 2.0 * pywt[k * n + b] / scales[k].sqrt())
        .collect();
    let max = mapped.iter().fold(0.0f64, |m, v| m.max(*v));
    let (mut worst, mut compared) = (0.0f64, 0usize);
    for k in 0..freqs.len() {
        for b in cone.valid_range(k) {
            let m = mapped[k * n + b];
            if m > 0.01 * max {
                worst = worst.max((ours[k][b] - m).abs() / m);
                compared += 1;
            }
        }
    }
    println!("{label}: {compared} values compared, worst relative difference {worst:.2e}");
    assert!(
        compared > 100_000,
        "{label}: too few values compared ({compared})"
    );
    assert!(
        worst < 1e-3,
        "{label}: worst relative difference {worst:.2e} >= 1e-3"
    );
}

#[test]
fn cwt_matches_pywavelets_fixture() {
    check_against(&common::fixtures(), "PyWavelets fixture");
}

#[test]
fn cwt_matches_live_pywavelets() {
    let Some(py) = common::peer_python_or_skip("cwt_matches_live_pywavelets") else {
        return;
    };
    let out = std::env::temp_dir().join(format!("rw-peers-cwt-{}", std::process::id()));
    let status = std::process::Command::new(&py)
        .arg(common::root().join("tests/peers/cwt_peers.py"))
        .args(["live", out.to_str().unwrap()])
        .status()
        .unwrap();
    assert!(status.success(), "tests/peers/cwt_peers.py live failed");
    check_against(&out, "PyWavelets live");
    std::fs::remove_dir_all(&out).ok();
}
