//! Band-limited resampling by any ratio: a Kaiser-windowed sinc evaluated at each output time.
//!
//! Passband to 0.40 of the lower of the two rates, stopband from 0.50 of it (the lower rate's
//! Nyquist), Kaiser window for 90 dB of stopband attenuation: content above the new Nyquist is
//! removed, not folded back. The kernel is tabulated at 2048 phases per input sample with linear
//! interpolation between them, which keeps the table's own error near -130 dB.
//!
//! [`Decimator`] is the streaming form for an integer factor (the live view's waveform): the
//! same kernel at integer offsets, fed frame by frame, giving exactly what
//! [`Resampler::process`] gives on the whole signal.

use std::f64::consts::PI;

/// Stopband attenuation the design targets, dB.
pub const STOPBAND_DB: f64 = 90.0;
const PHASES: usize = 2048;

/// A resampler from `in_hz` to `out_hz`.
#[derive(Debug, Clone)]
pub struct Resampler {
    ratio: f64,
    half_width: usize,
    /// Kernel at offsets k / PHASES input samples, k = 0..=half_width * PHASES.
    table: Vec<f64>,
}

fn bessel_i0(x: f64) -> f64 {
    let (mut sum, mut term, mut k) = (1.0, 1.0, 1.0);
    while term > 1e-17 * sum {
        term *= (x / (2.0 * k)).powi(2);
        sum += term;
        k += 1.0;
    }
    sum
}

impl Resampler {
    /// # Panics
    /// If a rate is not positive and finite.
    pub fn new(in_hz: f64, out_hz: f64) -> Self {
        assert!(
            in_hz > 0.0 && out_hz > 0.0 && in_hz.is_finite() && out_hz.is_finite(),
            "rates must be positive"
        );
        let low = in_hz.min(out_hz);
        // In cycles per input sample.
        let cutoff = 0.45 * low / in_hz;
        let transition = 0.10 * low / in_hz;
        let beta = 0.1102 * (STOPBAND_DB - 8.7);
        let taps = ((STOPBAND_DB - 7.95) / (2.285 * 2.0 * PI * transition)).ceil();
        let half_width = (taps / 2.0).ceil() as usize + 1;
        let norm = bessel_i0(beta);
        let table = (0..=half_width * PHASES)
            .map(|k| {
                let t = k as f64 / PHASES as f64;
                let sinc = if t == 0.0 {
                    2.0 * cutoff
                } else {
                    (2.0 * PI * cutoff * t).sin() / (PI * t)
                };
                let r = t / half_width as f64;
                let w = if r >= 1.0 {
                    0.0
                } else {
                    bessel_i0(beta * (1.0 - r * r).sqrt()) / norm
                };
                sinc * w
            })
            .collect();
        Resampler {
            ratio: in_hz / out_hz,
            half_width,
            table,
        }
    }

    fn kernel(&self, t: f64) -> f64 {
        let p = t.abs() * PHASES as f64;
        let i = p as usize;
        if i + 1 >= self.table.len() {
            return 0.0;
        }
        let f = p - i as f64;
        self.table[i] + f * (self.table[i + 1] - self.table[i])
    }

    /// Input samples each output sample reaches on either side.
    pub fn half_width(&self) -> usize {
        self.half_width
    }

    /// Resample a whole signal. Output sample j is at input time j * in/out; samples outside the
    /// input count as zero (the first and last `half_width` outputs feel the edges).
    pub fn process(&self, x: &[f64]) -> Vec<f64> {
        let mut out = Vec::new();
        self.process_into(x, &mut out);
        out
    }

    /// [`Resampler::process`] into `out` (its allocation reused).
    pub fn process_into(&self, x: &[f64], out: &mut Vec<f64>) {
        let n_out = ((x.len() as f64) / self.ratio).floor() as usize;
        let hw = self.half_width as isize;
        out.clear();
        out.extend((0..n_out).map(|j| {
            let t = j as f64 * self.ratio;
            let c = t.floor() as isize;
            let mut acc = 0.0;
            for i in (c - hw + 1).max(0)..=(c + hw).min(x.len() as isize - 1) {
                acc += x[i as usize] * self.kernel(t - i as f64);
            }
            acc
        }));
    }
}

/// Streaming decimation by an integer factor with the [`Resampler`]'s kernel. Output j is the
/// band-limited input at sample j * factor; it comes out once `half_width` samples after that
/// point have arrived (the delay of a live display). Memory is the kernel's span, whatever the
/// frames.
#[derive(Debug, Clone)]
pub struct Decimator {
    factor: usize,
    half_width: usize,
    /// taps[d] = kernel(d - half_width), d = 0..2 half_width.
    taps: Vec<f64>,
    buf: Vec<f64>,
    /// Input index of buf[0], and the next output's index.
    base: usize,
    next: usize,
}

impl Decimator {
    /// # Panics
    /// If `factor` is 0.
    pub fn new(factor: usize) -> Self {
        assert!(factor >= 1, "a decimation factor is at least 1");
        let r = Resampler::new(factor as f64, 1.0);
        let hw = r.half_width;
        let taps = (0..2 * hw)
            .map(|d| r.kernel(d as f64 - hw as f64))
            .collect();
        Decimator {
            factor,
            half_width: hw,
            taps,
            buf: Vec::with_capacity(4 * hw),
            base: 0,
            next: 0,
        }
    }

    pub fn factor(&self) -> usize {
        self.factor
    }

    /// Input samples an output waits for after its own time.
    pub fn half_width(&self) -> usize {
        self.half_width
    }

    /// Outputs produced so far (the next one's index).
    pub fn produced(&self) -> usize {
        self.next
    }

    /// Starts again at input index 0 (after a gap: the stream is another signal).
    pub fn reset(&mut self) {
        self.buf.clear();
        self.base = 0;
        self.next = 0;
    }

    /// Takes `x` (the next input samples) and appends every output now complete to `out`.
    pub fn step(&mut self, x: &[f32], out: &mut Vec<f32>) {
        let hw = self.half_width;
        self.buf.extend(x.iter().map(|&v| f64::from(v)));
        let end = self.base + self.buf.len();
        loop {
            let c = self.next * self.factor;
            if c + hw >= end {
                break;
            }
            // Input before index 0 counts as zero, as in `Resampler::process`.
            let lo = (c + 1).saturating_sub(hw).max(self.base);
            let mut acc = 0.0;
            for i in lo..=c + hw {
                acc += self.buf[i - self.base] * self.taps[c + hw - i];
            }
            out.push(acc as f32);
            self.next += 1;
        }
        let keep = (self.next * self.factor + 1).saturating_sub(hw);
        if keep > self.base {
            let k = (keep - self.base).min(self.buf.len());
            self.buf.drain(..k);
            self.base += k;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dsp::stats::tone_amplitude;

    #[test]
    fn the_streaming_decimator_gives_what_the_whole_signal_resampler_gives() {
        let mut rng = crate::dsp::rng::Rng::new(3);
        let x: Vec<f32> = (0..20000)
            .map(|i| {
                ((i as f64 * 0.013).sin() + 0.3 * (i as f64 * 2.1).sin() + 0.1 * rng.gaussian())
                    as f32
            })
            .collect();
        let xf: Vec<f64> = x.iter().map(|&v| f64::from(v)).collect();
        for factor in [1usize, 3, 8] {
            let want = Resampler::new(factor as f64, 1.0).process(&xf);
            let mut d = Decimator::new(factor);
            let (mut got, mut at) = (Vec::new(), 0);
            // Frames of uneven sizes, one of them empty.
            for len in [0usize, 1, 7, 1024, 333].iter().cycle() {
                if at >= x.len() {
                    break;
                }
                let end = (at + len).min(x.len());
                d.step(&x[at..end], &mut got);
                at = end;
                assert!(
                    d.buf.len() <= 2 * d.half_width() + 1024 + factor,
                    "bounded: {}",
                    d.buf.len()
                );
            }
            // Everything but the last half width (still waiting for its right side).
            let ready = (x.len() - d.half_width()).div_ceil(factor);
            assert_eq!(got.len(), ready, "factor {factor}");
            for (j, (g, w)) in got.iter().zip(&want).enumerate() {
                assert_eq!(*g, *w as f32, "factor {factor}, output {j}");
            }
        }
    }

    #[test]
    fn the_decimator_stops_what_would_alias() {
        let (fs, m) = (8192.0, 8usize);
        let out = fs / m as f64;
        let decimated = |f: f64| {
            let mut d = Decimator::new(m);
            let mut y = Vec::new();
            let x: Vec<f32> = (0..8192 * 4)
                .map(|i| (2.0 * PI * f * i as f64 / fs).sin() as f32)
                .collect();
            d.step(&x, &mut y);
            y[d.half_width()..]
                .iter()
                .map(|&v| f64::from(v))
                .collect::<Vec<f64>>()
        };
        assert!((tone_amplitude(&decimated(33.3), out, 33.3) - 1.0).abs() < 2e-3);
        // 900 Hz folds to 124 Hz at 1024 Hz: at least 80 dB down.
        let db = 20.0 * tone_amplitude(&decimated(900.0), out, 124.0).log10();
        assert!(db < -80.0, "{db:.1} dB");
    }

    fn tone(n: usize, fs: f64, f: f64) -> Vec<f64> {
        (0..n)
            .map(|i| (2.0 * PI * f * i as f64 / fs).sin())
            .collect()
    }

    #[test]
    fn passes_the_passband_and_stops_above_the_new_nyquist() {
        let (fin, fout) = (48000.0, 8192.0);
        let r = Resampler::new(fin, fout);
        let n = 48000 * 2;
        let trim = |y: Vec<f64>| y[r.half_width()..y.len() - r.half_width()].to_vec();
        // Passband: a 1 kHz tone keeps its amplitude.
        let y = trim(r.process(&tone(n, fin, 1000.0)));
        assert!((tone_amplitude(&y, fout, 1000.0) - 1.0).abs() < 1e-3);
        // Stopband: tones above 4096 Hz would alias to 8192 - f; they must be 80 dB down.
        for f in [4300.0, 5000.0, 7000.0, 12000.0] {
            let y = trim(r.process(&tone(n, fin, f)));
            let alias = (fout - f % fout).abs().min(f % fout);
            let a = tone_amplitude(&y, fout, alias);
            let db = 20.0 * a.log10();
            assert!(db < -80.0, "{f} Hz: alias at {alias} Hz is {db:.1} dB");
        }
    }

    #[test]
    fn upsampling_and_equal_rates_keep_tones() {
        let r = Resampler::new(1000.0, 2500.0);
        let y = r.process(&tone(4000, 1000.0, 100.0));
        let hw = 3 * r.half_width();
        assert!((tone_amplitude(&y[hw..y.len() - hw], 2500.0, 100.0) - 1.0).abs() < 1e-3);
        let r = Resampler::new(8192.0, 8192.0);
        let x = tone(8192, 8192.0, 300.0);
        let y = r.process(&x);
        let worst = x[200..8000]
            .iter()
            .zip(&y[200..8000])
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(worst < 1e-4, "{worst}");
    }
}
