//! Synthetic test signals with known parts: the rotor-like test window of the foundation
//! issue and white noise. Used by tests, benchmarks and the demo; every part is returned so a
//! check can compare against the truth.

use super::rng::Rng;
use std::f64::consts::TAU;

/// Parts of a rotor-like window: rotor orders, bearing bursts, a resonance and noise.
#[derive(Debug, Clone)]
pub struct RotorWindow {
    pub rate_hz: f64,
    /// Running speed (1X) in Hz.
    pub speed_hz: f64,
    /// Amplitudes of 1X..4X.
    pub orders: [f64; 4],
    /// The rotor component: sum of 1X..4X.
    pub rotor: Vec<f64>,
    /// Everything else: bursts, resonance and noise.
    pub interference: Vec<f64>,
    /// The whole signal, `rotor + interference`.
    pub signal: Vec<f64>,
}

/// Options of [`rotor_window`]; defaults are the foundation issue's test window.
#[derive(Debug, Clone)]
pub struct RotorWindowSpec {
    pub rate_hz: f64,
    pub len: usize,
    pub speed_hz: f64,
    pub orders: [f64; 4],
    /// Amplitude of the decaying bursts near `burst_hz`, repeating at `burst_rep_hz`.
    pub burst_amp: f64,
    pub burst_hz: f64,
    pub burst_rep_hz: f64,
    /// Amplitude of the amplitude-modulated resonance at `resonance_hz`.
    pub resonance_amp: f64,
    pub resonance_hz: f64,
    /// Signal-to-noise ratio of the white noise against the rotor component, dB.
    pub snr_db: f64,
}

impl Default for RotorWindowSpec {
    fn default() -> Self {
        RotorWindowSpec {
            rate_hz: 8192.0,
            len: 32768,
            speed_hz: 33.3,
            orders: [1.0, 0.3, 0.1, 0.05],
            burst_amp: 0.2,
            burst_hz: 1200.0,
            burst_rep_hz: 120.0,
            resonance_amp: 0.1,
            resonance_hz: 350.0,
            snr_db: 20.0,
        }
    }
}

/// Generate a rotor-like window; `seed` fixes the phases and the noise.
pub fn rotor_window(spec: &RotorWindowSpec, seed: u64) -> RotorWindow {
    let mut rng = Rng::new(seed);
    let fs = spec.rate_hz;
    let n = spec.len;
    let phases: Vec<f64> = (0..4).map(|_| rng.uniform() * TAU).collect();
    let rotor: Vec<f64> = (0..n)
        .map(|i| {
            let t = i as f64 / fs;
            (0..4)
                .map(|k| {
                    spec.orders[k] * (TAU * (k + 1) as f64 * spec.speed_hz * t + phases[k]).sin()
                })
                .sum()
        })
        .collect();
    let rotor_power = rotor.iter().map(|v| v * v).sum::<f64>() / n as f64;
    let noise_sd = (rotor_power / 10f64.powf(spec.snr_db / 10.0)).sqrt();
    let burst_phase = rng.uniform() * TAU;
    let mod_phase = rng.uniform() * TAU;
    let period = fs / spec.burst_rep_hz;
    let jitter: Vec<f64> = (0..(n as f64 / period) as usize + 2)
        .map(|_| (rng.uniform() - 0.5) * 0.1 * period)
        .collect();
    let interference: Vec<f64> = (0..n)
        .map(|i| {
            let t = i as f64 / fs;
            // Decaying bursts (bearing impacts ringing a structural mode), slightly jittered.
            let k = (i as f64 / period).floor() as usize;
            let start = k as f64 * period + jitter[k];
            let dt = (i as f64 - start) / fs;
            let burst = if dt >= 0.0 {
                spec.burst_amp
                    * (-dt * 600.0).exp()
                    * (TAU * spec.burst_hz * dt + burst_phase).sin()
            } else {
                0.0
            };
            let res = spec.resonance_amp
                * (1.0 + 0.5 * (TAU * 2.0 * t + mod_phase).sin())
                * (TAU * spec.resonance_hz * t).sin();
            burst + res
        })
        .collect();
    let interference: Vec<f64> = interference
        .into_iter()
        .map(|v| v + noise_sd * rng.gaussian())
        .collect();
    let signal = rotor
        .iter()
        .zip(&interference)
        .map(|(a, b)| a + b)
        .collect();
    RotorWindow {
        rate_hz: fs,
        speed_hz: spec.speed_hz,
        orders: spec.orders,
        rotor,
        interference,
        signal,
    }
}

/// Unit-variance white Gaussian noise.
pub fn white_noise(n: usize, seed: u64) -> Vec<f64> {
    let mut rng = Rng::new(seed);
    (0..n).map(|_| rng.gaussian()).collect()
}
