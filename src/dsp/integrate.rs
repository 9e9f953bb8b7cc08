//! Integration of a window in the frequency domain: acceleration to velocity or displacement,
//! velocity to displacement, so an accelerometer's 2X reads like a proximity probe's.
//!
//! X(f) is divided by (j 2 pi f)^order and high-passed: zero below half the corner, a
//! raised-cosine rise to the corner, flat above. The corner is stated (config
//! `analysis.integrate_highpass_hz`) because it sets what the integral keeps: without it the
//! 1 / f^order gain turns sensor drift and 1/f noise into a wandering line. The FFT is circular,
//! so a window that does not hold whole periods of a line leaks at its two ends, where the CWT's
//! cone of influence already excludes the samples. Planned once per window length.

use std::sync::Arc;

use rustfft::num_complex::Complex;
use rustfft::{Fft, FftPlanner};

pub struct Integrator {
    n: usize,
    rate_hz: f64,
    highpass_hz: f64,
    forward: Arc<dyn Fft<f64>>,
    inverse: Arc<dyn Fft<f64>>,
    buf: Vec<Complex<f64>>,
    scratch: Vec<Complex<f64>>,
}

impl Integrator {
    pub fn new(n: usize, rate_hz: f64, highpass_hz: f64) -> Self {
        let mut planner = FftPlanner::new();
        let (forward, inverse) = (planner.plan_fft_forward(n), planner.plan_fft_inverse(n));
        let len = forward
            .get_inplace_scratch_len()
            .max(inverse.get_inplace_scratch_len());
        Self {
            n,
            rate_hz,
            highpass_hz,
            forward,
            inverse,
            buf: vec![Complex::new(0.0, 0.0); n],
            scratch: vec![Complex::new(0.0, 0.0); len],
        }
    }

    pub fn len(&self) -> usize {
        self.n
    }

    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    pub fn rate_hz(&self) -> f64 {
        self.rate_hz
    }

    /// The high-pass gain at `f_hz`.
    fn highpass(&self, f_hz: f64) -> f64 {
        let (lo, hi) = (0.5 * self.highpass_hz, self.highpass_hz);
        if f_hz <= lo {
            0.0
        } else if f_hz >= hi {
            1.0
        } else {
            0.5 * (1.0 - ((f_hz - lo) / (hi - lo) * std::f64::consts::PI).cos())
        }
    }

    /// `x` times `scale` (to SI), integrated `order` times (1 or 2), into `out` (resized to n).
    ///
    /// # Panics
    /// If `x.len()` is not the planned length.
    pub fn run(&mut self, x: &[f64], scale: f64, order: u32, out: &mut Vec<f64>) {
        assert_eq!(x.len(), self.n, "signal length differs from the plan");
        let n = self.n;
        for (b, &v) in self.buf.iter_mut().zip(x) {
            *b = Complex::new(v * scale, 0.0);
        }
        self.forward
            .process_with_scratch(&mut self.buf, &mut self.scratch);
        let df = self.rate_hz / n as f64;
        // Bin k > n/2 is frequency -(n - k) df: 1 / (j w)^order holds for negative w too.
        for k in 0..n {
            let f = if k <= n / 2 {
                k as f64 * df
            } else {
                -((n - k) as f64) * df
            };
            let g = self.highpass(f.abs());
            self.buf[k] = if g == 0.0 {
                Complex::new(0.0, 0.0)
            } else {
                let jw = Complex::new(0.0, 2.0 * std::f64::consts::PI * f);
                self.buf[k] * g / jw.powu(order) / n as f64
            };
        }
        // The Nyquist bin of an even length has no sign: keep the result real.
        if n.is_multiple_of(2) {
            self.buf[n / 2] = Complex::new(self.buf[n / 2].re, 0.0);
        }
        self.inverse
            .process_with_scratch(&mut self.buf, &mut self.scratch);
        out.clear();
        out.extend(self.buf.iter().map(|c| c.re));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const TAU: f64 = std::f64::consts::TAU;

    /// Whole periods in the window: the integral is exact.
    #[test]
    fn a_sine_of_acceleration_integrates_to_its_displacement_and_velocity() {
        let (n, rate) = (8192usize, 2048.0);
        let (a, f) = (3.0, 33.25); // 133 periods in 4 s
        let w = TAU * f;
        // x = a sin(w t): acceleration -a w^2 sin(w t) in g.
        let g = 9.80665;
        let acc: Vec<f64> = (0..n)
            .map(|i| -a * w * w * (w * i as f64 / rate).sin() / g)
            .collect();
        let mut it = Integrator::new(n, rate, 5.0);
        let mut out = Vec::new();
        it.run(&acc, g, 2, &mut out);
        let err = (0..n)
            .map(|i| (out[i] - a * (w * i as f64 / rate).sin()).abs())
            .fold(0.0, f64::max);
        assert!(err < 1e-9 * a, "displacement error {err}");
        it.run(&acc, g, 1, &mut out);
        let err = (0..n)
            .map(|i| (out[i] - a * w * (w * i as f64 / rate).cos()).abs())
            .fold(0.0, f64::max);
        assert!(err < 1e-9 * a * w, "velocity error {err}");
    }

    #[test]
    fn the_highpass_removes_what_is_below_it_and_keeps_what_is_above() {
        let (n, rate) = (8192usize, 2048.0);
        // 1 Hz drift (4 periods) and a 40 Hz line (160 periods), as velocity.
        let v: Vec<f64> = (0..n)
            .map(|i| {
                let t = i as f64 / rate;
                5.0 * (TAU * t).sin() + (TAU * 40.0 * t).cos()
            })
            .collect();
        let mut it = Integrator::new(n, rate, 10.0);
        let mut out = Vec::new();
        it.run(&v, 1.0, 1, &mut out);
        let want = |t: f64| (TAU * 40.0 * t).sin() / (TAU * 40.0);
        let err = (0..n)
            .map(|i| (out[i] - want(i as f64 / rate)).abs())
            .fold(0.0, f64::max);
        assert!(err < 1e-12, "drift left in: {err}");
        // A slow reference: the gain between the corner's half and the corner is a raised cosine.
        assert_eq!((it.highpass(4.9), it.highpass(10.0)), (0.0, 1.0));
        assert!((it.highpass(7.5) - 0.5).abs() < 1e-12);
    }
}
