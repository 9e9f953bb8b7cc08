//! Running speed and order amplitudes (1X, 2X, 3X, 4X), two ways.
//!
//! - **Raw FFT**: Hann window, amplitude-corrected (2 |X| / sum w), read at the exact order
//!   frequency as the windowed DTFT there. That is the limit of interpolating a zero-padded FFT,
//!   so off-bin orders read without scalloping loss.
//! - **CEEMDAN-CWT**: the complex Morlet CWT of the rotor-band signal at the order frequency,
//!   amplitude = mean |W| over the samples outside the cone of influence, phase from the
//!   demodulated ridge `W(b) exp(-j w (b - centre))` averaged there. [`Ridge::Median`] takes
//!   medians over time instead (of |W|, and of the demodulated ridge's real and imaginary
//!   parts): a burst that lifts the ridge for less than half the window then moves the reading
//!   little, where a mean, and the FFT, take in all of its energy near the order.
//!
//! Phases are at the window centre, cosine convention: `x = A cos(2 pi f (t - t_c) + phase)`.
//! A symmetric window gives the centre phase without the error a slightly wrong speed would
//! add when referring it to the window start (2 pi k df T / 2).
//!
//! Speed comes from a speed channel or keyphasor pulses when the data has them; otherwise it is
//! estimated from the signal: a harmonic score over the configured speed range (power at 1X..4X
//! minus power at the half orders, so neither a subharmonic nor the 2X wins), then refined to a
//! small fraction of a bin by golden-section search on the summed order power.

use std::f64::consts::TAU;

use rustfft::num_complex::Complex;
use rustfft::FftPlanner;

use super::cwt::{CwtPlan, CwtScratch, Morlet, Padding};
use super::stats::median;

/// Amplitude and phase of one order.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OrderReading {
    /// The order k of kX.
    pub order: u32,
    /// k times the running speed, Hz.
    pub freq_hz: f64,
    /// Amplitude in the signal's units.
    pub amplitude: f64,
    /// Phase at the window centre, degrees in (-180, 180], cosine convention.
    pub phase_deg: f64,
    /// How steady the component is over the window, 0..1: for the CWT, |mean of the
    /// demodulated ridge| / mean |ridge| (medians for [`Ridge::Median`]; about 1 for a line of
    /// constant frequency, small for a broadband floor whose phase wanders); 1 for the FFT,
    /// which cannot tell.
    pub coherence: f64,
}

/// How the CWT ridge of an order is summarised over the time outside the cone of influence.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Ridge {
    /// Mean over time: for a steady line, the same as the FFT's reading.
    #[default]
    Mean,
    /// Median over time: robust to bursts that cover less than half the window.
    Median,
}

impl std::str::FromStr for Ridge {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "mean" => Ok(Ridge::Mean),
            "median" => Ok(Ridge::Median),
            _ => Err(format!(
                "unknown ridge reading {s:?}: expected \"mean\" or \"median\""
            )),
        }
    }
}

/// Where the running speed came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SpeedSource {
    Channel,
    Keyphasor,
    Estimated,
}

impl SpeedSource {
    /// The word users see: "channel", "keyphasor", "estimated".
    pub fn name(self) -> &'static str {
        match self {
            SpeedSource::Channel => "channel",
            SpeedSource::Keyphasor => "keyphasor",
            SpeedSource::Estimated => "estimated",
        }
    }
}

/// Hann window (periodic), its sum, and the DTFT of the windowed signal at any frequency.
#[derive(Debug, Clone, Default)]
pub struct WindowedSignal {
    pub rate_hz: f64,
    windowed: Vec<f64>,
    sum_w: f64,
}

impl WindowedSignal {
    pub fn new(x: &[f64], rate_hz: f64) -> Self {
        let mut w = WindowedSignal {
            rate_hz,
            windowed: Vec::new(),
            sum_w: 0.0,
        };
        w.set(x, rate_hz);
        w
    }

    /// Window `x` in place of the present signal (the buffer reused).
    pub fn set(&mut self, x: &[f64], rate_hz: f64) {
        let n = x.len();
        let mean = x.iter().sum::<f64>() / n as f64;
        let mut sum_w = 0.0;
        self.windowed.clear();
        self.windowed.extend(x.iter().enumerate().map(|(i, &v)| {
            let w = 0.5 - 0.5 * (TAU * i as f64 / n as f64).cos();
            sum_w += w;
            w * (v - mean)
        }));
        (self.rate_hz, self.sum_w) = (rate_hz, sum_w);
    }

    /// Complex amplitude at `freq_hz` referred to the window centre: `A e^{j phase}`.
    pub fn phasor(&self, freq_hz: f64) -> Complex<f64> {
        let n = self.windowed.len();
        let w = TAU * freq_hz / self.rate_hz;
        let centre = (n as f64) / 2.0;
        // Rotate a unit phasor sample by sample (renormalised every 1024 to bound drift).
        let step = Complex::from_polar(1.0, -w);
        let mut rot = Complex::from_polar(1.0, w * centre);
        let mut acc = Complex::new(0.0, 0.0);
        for (i, &v) in self.windowed.iter().enumerate() {
            acc += rot * v;
            rot *= step;
            if i % 1024 == 1023 {
                rot /= rot.norm();
            }
        }
        acc * (2.0 / self.sum_w)
    }

    /// Summed power of orders 1..=4 at running speed `f`.
    fn order_power(&self, f: f64) -> f64 {
        (1..=4).map(|k| self.phasor(k as f64 * f).norm_sqr()).sum()
    }
}

fn reading(order: u32, freq_hz: f64, z: Complex<f64>) -> OrderReading {
    OrderReading {
        order,
        freq_hz,
        amplitude: z.norm(),
        phase_deg: wrap_deg(z.arg().to_degrees()),
        coherence: 1.0,
    }
}

/// Wrap an angle to (-180, 180] degrees.
pub fn wrap_deg(a: f64) -> f64 {
    let mut v = a % 360.0;
    if v <= -180.0 {
        v += 360.0;
    } else if v > 180.0 {
        v -= 360.0;
    }
    v
}

/// Orders `1..=max_order` of the raw window by the Hann-windowed DTFT (see the module docs).
pub fn fft_orders(x: &[f64], rate_hz: f64, speed_hz: f64, max_order: u32) -> Vec<OrderReading> {
    let mut out = Vec::new();
    fft_orders_into(
        x,
        rate_hz,
        speed_hz,
        max_order,
        &mut WindowedSignal::default(),
        &mut out,
    );
    out
}

/// [`fft_orders`] into `out`, windowing into `ws` (both buffers reused).
pub fn fft_orders_into(
    x: &[f64],
    rate_hz: f64,
    speed_hz: f64,
    max_order: u32,
    ws: &mut WindowedSignal,
    out: &mut Vec<OrderReading>,
) {
    ws.set(x, rate_hz);
    out.clear();
    out.extend(
        (1..=max_order).map(|k| reading(k, k as f64 * speed_hz, ws.phasor(k as f64 * speed_hz))),
    );
}

/// What [`cwt_orders_into`] keeps between windows: the ridge rows' CWT plan (re-planned in
/// place when the speed moves) and its buffers.
#[derive(Debug, Default)]
pub struct CwtOrders {
    plan: Option<CwtPlan<f32>>,
    scratch: CwtScratch<f32>,
    freqs: Vec<f64>,
    mags: Vec<f64>,
    res: Vec<f64>,
    ims: Vec<f64>,
}

/// Orders of `band` (the rotor-band signal) from the CWT ridge at each order frequency,
/// summarised by `ridge` outside the cone of influence. Orders above Nyquist, or whose cone
/// covers the whole window, are left out.
pub fn cwt_orders(
    band: &[f64],
    rate_hz: f64,
    speed_hz: f64,
    max_order: u32,
    wavelet: Morlet,
    ridge: Ridge,
    planner: &mut FftPlanner<f32>,
) -> Vec<OrderReading> {
    let mut out = Vec::new();
    cwt_orders_into(
        band,
        rate_hz,
        speed_hz,
        max_order,
        wavelet,
        ridge,
        planner,
        &mut CwtOrders::default(),
        &mut out,
    );
    out
}

/// [`cwt_orders`] into `out`, with the plan and buffers of `ws` (nothing allocated once they
/// have grown, whatever the speed).
#[allow(clippy::too_many_arguments)]
pub fn cwt_orders_into(
    band: &[f64],
    rate_hz: f64,
    speed_hz: f64,
    max_order: u32,
    wavelet: Morlet,
    ridge: Ridge,
    planner: &mut FftPlanner<f32>,
    ws: &mut CwtOrders,
    out: &mut Vec<OrderReading>,
) {
    out.clear();
    let CwtOrders {
        plan,
        scratch,
        freqs,
        mags,
        res,
        ims,
    } = ws;
    freqs.clear();
    freqs.extend(
        (1..=max_order)
            .map(|k| k as f64 * speed_hz)
            .filter(|&f| f < rate_hz / 2.0),
    );
    let planned = match plan {
        Some(p) => p.replan(
            band.len(),
            rate_hz,
            freqs,
            wavelet,
            Padding::Reflect,
            planner,
        ),
        None => CwtPlan::<f32>::new(
            band.len(),
            rate_hz,
            freqs,
            wavelet,
            Padding::Reflect,
            planner,
        )
        .map(|p| *plan = Some(p)),
    };
    let (Ok(()), Some(plan)) = (planned, plan.as_ref()) else {
        return;
    };
    let centre = band.len() as f64 / 2.0;
    plan.transform(band, scratch, |k, row| {
        let r = plan.valid_range(k);
        if r.is_empty() {
            return;
        }
        let w = TAU * freqs[k] / rate_hz;
        // (|W|, W demodulated to the window centre) per sample.
        let demodulated = r.map(|b| {
            let c = Complex::new(row[b].re as f64, row[b].im as f64);
            (
                c.norm(),
                c * Complex::from_polar(1.0, -w * (b as f64 - centre)),
            )
        });
        let (mag, z) = match ridge {
            Ridge::Mean => {
                let (mut mag, mut z, mut n) = (0.0, Complex::new(0.0, 0.0), 0.0);
                for (m, c) in demodulated {
                    mag += m;
                    z += c;
                    n += 1.0;
                }
                (mag / n, z / n)
            }
            Ridge::Median => {
                mags.clear();
                res.clear();
                ims.clear();
                for (m, c) in demodulated {
                    mags.push(m);
                    res.push(c.re);
                    ims.push(c.im);
                }
                (median(mags), Complex::new(median(res), median(ims)))
            }
        };
        let mut rd = reading(k as u32 + 1, freqs[k], z);
        rd.amplitude = mag;
        rd.coherence = if mag > 0.0 {
            (z.norm() / mag).min(1.0)
        } else {
            0.0
        };
        out.push(rd);
    });
}

/// The buffers of [`line_excess_db`]: the window's Hann spectrum and the floor's bins.
#[derive(Debug, Default)]
pub struct LineScratch {
    pub spectrum: Vec<Complex<f64>>,
    fft: Vec<Complex<f64>>,
    floor: Vec<f64>,
}

/// How far the line at `freq_hz` stands above its neighbouring spectral floor, dB: the largest
/// Hann-spectrum magnitude within one bin of it over the median magnitude of the bins within
/// +-0.5 `speed_hz` of it (those within 0.1 `speed_hz` left out). A sinusoid over white noise
/// reads its SNR per bin; a broadband floor (bearing impulses, rubs) reads a few dB, whatever
/// its level. `scratch` receives the window's Hann spectrum (reused across calls).
pub fn line_excess_db(
    x: &[f64],
    rate_hz: f64,
    freq_hz: f64,
    speed_hz: f64,
    planner: &mut FftPlanner<f64>,
    scratch: &mut LineScratch,
) -> f64 {
    let LineScratch {
        spectrum,
        fft,
        floor,
    } = scratch;
    let n = x.len();
    if n < 16 || freq_hz + 0.5 * speed_hz >= rate_hz / 2.0 || speed_hz <= 0.0 {
        return 0.0;
    }
    let mean = x.iter().sum::<f64>() / n as f64;
    spectrum.clear();
    spectrum.extend(x.iter().enumerate().map(|(i, &v)| {
        Complex::new(
            (v - mean) * (0.5 - 0.5 * (TAU * i as f64 / n as f64).cos()),
            0.0,
        )
    }));
    let plan = planner.plan_fft_forward(n);
    fft.resize(plan.get_inplace_scratch_len(), Complex::new(0.0, 0.0));
    plan.process_with_scratch(spectrum, fft);
    let df = rate_hz / n as f64;
    let bin = |f: f64| (f / df).round() as isize;
    let k = bin(freq_hz);
    let peak = (k - 1..=k + 1)
        .filter(|&j| j > 0)
        .map(|j| spectrum[j as usize].norm())
        .fold(0.0, f64::max);
    let (near, far) = (bin(0.1 * speed_hz).max(3), bin(0.5 * speed_hz).max(8));
    floor.clear();
    floor.extend(
        (k - far..=k + far)
            .filter(|&j| j > 0 && (j - k).abs() > near && (j as usize) < n / 2)
            .map(|j| spectrum[j as usize].norm()),
    );
    let fl = median(floor);
    if fl > 0.0 && peak > 0.0 {
        20.0 * (peak / fl).log10()
    } else {
        0.0
    }
}

/// Mean running speed in Hz from keyphasor pulse times (s) inside a window, or `None` with
/// fewer than two pulses.
pub fn speed_from_keyphasor(pulse_times_s: &[f64]) -> Option<f64> {
    if pulse_times_s.len() < 2 {
        return None;
    }
    let span = pulse_times_s[pulse_times_s.len() - 1] - pulse_times_s[0];
    (span > 0.0).then(|| (pulse_times_s.len() - 1) as f64 / span)
}

/// A speed estimated from the signal.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpeedEstimate {
    pub speed_hz: f64,
    /// Summed power at 1X..4X over the power of the window (0..1): how much of the signal the
    /// harmonic family explains.
    pub harmonic_fraction: f64,
}

/// Estimate the running speed of `x` within `[min_hz, max_hz]`; `None` when no harmonic family
/// stands out (the best candidate explains under 1 % of the window's power).
pub fn estimate_speed(x: &[f64], rate_hz: f64, min_hz: f64, max_hz: f64) -> Option<SpeedEstimate> {
    let n = x.len();
    let ws = WindowedSignal::new(x, rate_hz);
    // Coarse score on a zero-padded FFT power spectrum (4x: a quarter-bin grid).
    let n_fft = (4 * n).next_power_of_two();
    let mut buf: Vec<Complex<f64>> = ws.windowed.iter().map(|&v| Complex::new(v, 0.0)).collect();
    buf.resize(n_fft, Complex::new(0.0, 0.0));
    FftPlanner::new().plan_fft_forward(n_fft).process(&mut buf);
    let scale = 2.0 / ws.sum_w;
    let p: Vec<f64> = buf[..n_fft / 2]
        .iter()
        .map(|c| (c * scale).norm_sqr())
        .collect();
    let df = rate_hz / n_fft as f64;
    // Interpolated peak power near frequency f (max over +-1 fine bin).
    let at = |f: f64| -> f64 {
        let i = (f / df).round() as isize;
        (i - 1..=i + 1)
            .filter(|&j| j >= 0 && (j as usize) < p.len())
            .map(|j| p[j as usize])
            .fold(0.0, f64::max)
    };
    let max_hz = max_hz.min(rate_hz / 8.0);
    // Noise floor: median power over the bins the orders can fall on.
    let (lo, hi) = (
        (min_hz / df) as usize,
        ((4.5 * max_hz / df) as usize).min(p.len() - 1),
    );
    let mut sorted: Vec<f64> = p[lo.min(hi)..=hi].to_vec();
    sorted.sort_by(f64::total_cmp);
    let floor = sorted[sorted.len() / 2].max(f64::MIN_POSITIVE);
    // A line, not leakage: the local maximum near f stands above the floor and four times
    // above the spectrum two unpadded bins away on both sides (the Hann main lobe's edge).
    let line = |f: f64| -> bool {
        let v = at(f);
        v > 10.0 * floor && v > 4.0 * at(f - 8.0 * df) && v > 4.0 * at(f + 8.0 * df)
    };
    // Best candidate with a harmonic family (the fundamental and at least one more order), and
    // best with the fundamental alone, taken only when no family exists (a pure unbalance sine).
    // Requiring the fundamental keeps the 2X from winning; requiring a family keeps a
    // resonance (one line, no harmonics) from winning.
    let (mut family, mut single) = ((f64::NEG_INFINITY, 0.0), (f64::NEG_INFINITY, 0.0));
    let mut f = min_hz.max(df);
    while f <= max_hz {
        if line(f) {
            let orders: [f64; 4] = std::array::from_fn(|k| at((k + 1) as f64 * f));
            let halves: f64 = (1..=4).map(|k| at((k as f64 - 0.5) * f)).sum();
            let score = orders.iter().sum::<f64>() - halves;
            let slot = if (2..=4).any(|k| line(k as f64 * f)) {
                &mut family
            } else {
                &mut single
            };
            if score > slot.0 {
                *slot = (score, f);
            }
        }
        f += df;
    }
    let best = if family.0.is_finite() { family } else { single };
    if !best.0.is_finite() {
        return None;
    }
    // Golden-section refinement of the summed order power on exact DTFTs.
    let (mut a, mut b) = (best.1 - df, best.1 + df);
    let g = (5f64.sqrt() - 1.0) / 2.0;
    let (mut c, mut d) = (b - g * (b - a), a + g * (b - a));
    let (mut fc, mut fd) = (ws.order_power(c), ws.order_power(d));
    while (b - a) > 1e-9 * best.1 {
        if fc > fd {
            b = d;
            d = c;
            fd = fc;
            c = b - g * (b - a);
            fc = ws.order_power(c);
        } else {
            a = c;
            c = d;
            fc = fd;
            d = a + g * (b - a);
            fd = ws.order_power(d);
        }
    }
    let speed_hz = 0.5 * (a + b);
    // A sinusoid of amplitude A carries A^2 / 2 of the window's variance.
    let variance = super::stats::std(x).powi(2).max(f64::MIN_POSITIVE);
    let harmonic_fraction = (ws.order_power(speed_hz) / 2.0 / variance).min(1.0);
    if harmonic_fraction < 0.01 {
        return None;
    }
    Some(SpeedEstimate {
        speed_hz,
        harmonic_fraction,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dsp::rng::Rng;

    /// A signal with known orders: amplitudes `amps`, phases `phases_deg` at the window centre.
    fn orders_signal(
        n: usize,
        fs: f64,
        f1: f64,
        amps: &[f64],
        phases_deg: &[f64],
        noise: f64,
        seed: u64,
    ) -> Vec<f64> {
        let mut rng = Rng::new(seed);
        let tc = n as f64 / 2.0 / fs;
        (0..n)
            .map(|i| {
                let t = i as f64 / fs - tc;
                amps.iter()
                    .zip(phases_deg)
                    .enumerate()
                    .map(|(k, (a, p))| a * (TAU * (k + 1) as f64 * f1 * t + p.to_radians()).cos())
                    .sum::<f64>()
                    + noise * rng.gaussian()
            })
            .collect()
    }

    /// A line reads its SNR per bin against the direct expectation; impulses that put the same
    /// energy near 2X as a broadband floor do not read as a line.
    #[test]
    fn line_excess_tells_a_line_from_a_floor() {
        let (n, fs, f1) = (32768, 8192.0, 2000.0 / 60.0);
        let (mut planner, mut buf) = (FftPlanner::new(), LineScratch::default());
        let x = orders_signal(n, fs, f1, &[1.0, 0.05], &[0.0, 30.0], 0.05, 4);
        // Hann: a line of amplitude A peaks at A sum(w) / 2 = A n / 4; noise of SD s has a
        // Rayleigh median s sqrt(n sum w^2 ln 2) = s sqrt(0.375 n ln 2) per bin.
        let want =
            20.0 * (0.05 * n as f64 / 4.0 / (0.05 * (0.375 * n as f64 * 2f64.ln()).sqrt())).log10();
        let got = line_excess_db(&x, fs, 2.0 * f1, f1, &mut planner, &mut buf);
        assert!(
            (got - want).abs() < 2.0,
            "2X line {got:.1} dB, expected {want:.1} dB"
        );
        let mut rng = Rng::new(7);
        let mut y: Vec<f64> = (0..n).map(|_| 0.01 * rng.gaussian()).collect();
        let mut i = 100;
        while i < n {
            y[i] += 5.0;
            i += 200 + (rng.uniform() * 150.0) as usize;
        }
        let floor = line_excess_db(&y, fs, 2.0 * f1, f1, &mut planner, &mut buf);
        assert!(floor < 8.0, "impulses read as a line: {floor:.1} dB");
    }

    fn assert_orders(label: &str, got: &[OrderReading], amps: &[f64], phases: &[f64]) {
        for (r, (a, p)) in got.iter().zip(amps.iter().zip(phases)) {
            assert!(
                (r.amplitude / a - 1.0).abs() < 0.01,
                "{label} {}X amplitude {} vs {a}",
                r.order,
                r.amplitude
            );
            assert!(
                wrap_deg(r.phase_deg - p).abs() < 2.0,
                "{label} {}X phase {} vs {p}",
                r.order,
                r.phase_deg
            );
        }
    }

    /// A steady 2X line plus decaying bursts at the 2X frequency with random phases (impacts
    /// ringing in the rotor band), covering under half the window.
    #[test]
    fn median_ridge_reads_a_line_under_bursts_that_the_mean_and_the_fft_take_in() {
        let (n, fs, f1) = (32768, 8192.0, 33.3);
        let (amps, phases) = ([1.0, 0.3], [30.0, -75.0]);
        let mut x = orders_signal(n, fs, f1, &amps, &phases, 0.01, 9);
        let mut rng = Rng::new(5);
        let f2 = 2.0 * f1;
        for burst in 0..6 {
            let start = (burst as f64 + 0.3 + 0.4 * rng.uniform()) * n as f64 / 6.0;
            let phase = TAU * rng.uniform();
            // A ring 10x the 2X line, decaying with a 40 ms time constant.
            for (i, v) in x.iter_mut().enumerate().skip(start as usize) {
                let t = (i as f64 - start) / fs;
                *v += 3.0 * (-t / 0.04).exp() * (TAU * f2 * t + phase).cos();
            }
        }
        let mut planner = FftPlanner::new();
        let median = cwt_orders(
            &x,
            fs,
            f1,
            2,
            Morlet::default(),
            Ridge::Median,
            &mut planner,
        );
        let mean = cwt_orders(&x, fs, f1, 2, Morlet::default(), Ridge::Mean, &mut planner);
        let fft = fft_orders(&x, fs, f1, 2);
        let err = |r: &OrderReading| {
            (Complex::from_polar(r.amplitude, r.phase_deg.to_radians())
                - Complex::from_polar(0.3, (-75.0f64).to_radians()))
            .norm()
                / 0.3
        };
        assert!(err(&median[1]) < 0.05, "median 2X {:?}", median[1]);
        assert!(
            err(&mean[1]) > 4.0 * err(&median[1]) && err(&fft[1]) > 4.0 * err(&median[1]),
            "median {:.3} mean {:.3} fft {:.3}",
            err(&median[1]),
            err(&mean[1]),
            err(&fft[1])
        );
        // The 1X line, far from the bursts' band, reads alike either way.
        assert_orders("median 1X", &median[..1], &amps[..1], &phases[..1]);
        // On a clean signal the two readings agree.
        let clean = orders_signal(n, fs, f1, &amps, &phases, 0.01, 9);
        assert_orders(
            "median clean",
            &cwt_orders(
                &clean,
                fs,
                f1,
                2,
                Morlet::default(),
                Ridge::Median,
                &mut planner,
            ),
            &amps,
            &phases,
        );
        assert_eq!("median".parse::<Ridge>(), Ok(Ridge::Median));
        assert!("medain".parse::<Ridge>().unwrap_err().contains("medain"));
    }

    #[test]
    fn fft_and_cwt_orders_with_and_without_a_speed_channel() {
        let (n, fs) = (32768, 8192.0);
        let amps = [1.0, 0.3, 0.1, 0.05];
        let phases = [30.0, -75.0, 160.0, 5.0];
        let mut planner = FftPlanner::new();
        for (seed, f1) in [(1u64, 16.7), (2, 33.3), (3, 50.0), (4, 41.13)] {
            let x = orders_signal(n, fs, f1, &amps, &phases, 0.01, seed);
            // With a speed channel (the exact speed).
            assert_orders(
                &format!("fft {f1} Hz given"),
                &fft_orders(&x, fs, f1, 4),
                &amps,
                &phases,
            );
            assert_orders(
                &format!("cwt {f1} Hz given"),
                &cwt_orders(&x, fs, f1, 4, Morlet::default(), Ridge::Mean, &mut planner),
                &amps,
                &phases,
            );
            // Without: speed estimated from the signal.
            let est = estimate_speed(&x, fs, 5.0, 200.0).unwrap();
            assert!(
                (est.speed_hz / f1 - 1.0).abs() < 1e-4,
                "estimate {} vs {f1}",
                est.speed_hz
            );
            assert!(
                est.harmonic_fraction > 0.99,
                "the orders are nearly all of the signal: {}",
                est.harmonic_fraction
            );
            assert_orders(
                &format!("fft {f1} Hz estimated"),
                &fft_orders(&x, fs, est.speed_hz, 4),
                &amps,
                &phases,
            );
            assert_orders(
                &format!("cwt {f1} Hz estimated"),
                &cwt_orders(
                    &x,
                    fs,
                    est.speed_hz,
                    4,
                    Morlet::default(),
                    Ridge::Mean,
                    &mut planner,
                ),
                &amps,
                &phases,
            );
        }
    }

    #[test]
    fn speed_estimate_does_not_lock_onto_a_strong_2x_or_a_resonance() {
        let (n, fs) = (32768, 8192.0);
        for (seed, f1) in [(5u64, 16.7), (6, 25.0), (7, 33.3), (8, 47.9)] {
            // 2X three times the 1X, plus a strong resonance with no harmonics.
            let mut x = orders_signal(
                n,
                fs,
                f1,
                &[0.3, 1.0, 0.1, 0.05],
                &[0.0, 40.0, 80.0, 120.0],
                0.05,
                seed,
            );
            for (i, v) in x.iter_mut().enumerate() {
                *v += 1.5 * (TAU * 137.0 * i as f64 / fs).sin();
            }
            let est = estimate_speed(&x, fs, 5.0, 200.0).unwrap();
            assert!(
                (est.speed_hz / f1 - 1.0).abs() < 1e-3,
                "{f1} Hz: estimated {}",
                est.speed_hz
            );
        }
        // Noise alone has no harmonic family.
        let noise: Vec<f64> = crate::dsp::synth::white_noise(n, 3);
        assert!(estimate_speed(&noise, fs, 5.0, 200.0).is_none());
    }

    #[test]
    fn keyphasor_speed_and_phase_wrapping() {
        let pulses: Vec<f64> = (0..10).map(|i| 0.1 + i as f64 / 33.3).collect();
        assert!((speed_from_keyphasor(&pulses).unwrap() - 33.3).abs() < 1e-9);
        assert_eq!(speed_from_keyphasor(&[1.0]), None);
        assert_eq!(wrap_deg(190.0), -170.0);
        assert_eq!(wrap_deg(-180.0), 180.0);
        assert_eq!(wrap_deg(720.0 + 5.0), 5.0);
    }
}
