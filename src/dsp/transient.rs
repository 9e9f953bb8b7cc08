//! Order tracking per revolution, for run-ups and coast-downs: the 1X, 2X and 3X vectors of
//! every whole shaft revolution between consecutive keyphasor marks, and the speed bins that
//! collect them into a transient's Bode and polar data.
//!
//! A revolution's vectors are a DFT over exactly that revolution, at the shaft angle the
//! keyphasor gives (`theta` rises by 2 pi from one mark to the next): each order sits on a bin
//! however fast the speed changes from one revolution to the next, which a fixed-length window
//! cannot offer during a run-up. Convention as in the steady analysis: `x = |v| cos(k theta +
//! arg v)`, amplitude 0-pk in the channel's units, `theta` the shaft angle from the mark.

use std::f64::consts::TAU;

use rustfft::num_complex::Complex;

/// Orders tracked: 1X, 2X, 3X.
pub const ORDERS: usize = 3;

pub type Phasor = Complex<f64>;

/// One revolution's order vectors.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Revolution {
    /// Middle of the revolution, s from the first sample of the data it was read from.
    pub t_s: f64,
    /// Speed over the revolution, rpm.
    pub rpm: f64,
    /// 1X..3X.
    pub v: [Phasor; ORDERS],
}

/// The revolutions of `x` (sampled at `rate_hz`) between consecutive `marks`, which are the
/// keyphasor positions in samples from `x[0]` (fractional, ascending). Revolutions not wholly
/// inside `x` are skipped. Appends to `out`.
///
/// The shaft angle inside a revolution is the quadratic through it and its neighbouring mark
/// (the speed changing linearly over two revolutions), and each order's Fourier integral over
/// exactly 2 pi of it is taken by the trapezoidal rule with the ends interpolated: spectrally
/// accurate for a periodic signal, so neither a fractional revolution length nor a run-up
/// leaks one order into another.
pub fn revolutions(x: &[f64], rate_hz: f64, marks: &[f64], out: &mut Vec<Revolution>) {
    if x.len() < 2 {
        return;
    }
    let last = (x.len() - 1) as f64;
    let at = |s: f64| {
        let i = (s.floor() as usize).min(x.len() - 2);
        let f = s - i as f64;
        x[i] * (1.0 - f) + x[i + 1] * f
    };
    let mut nodes: Vec<(f64, f64)> = Vec::new();
    for k in 0..marks.len().saturating_sub(1) {
        let (a, b) = (marks[k], marks[k + 1]);
        if !(a >= 0.0 && b - a >= 8.0 && b <= last) {
            continue;
        }
        // Three marks 2 pi apart: this revolution's and a neighbour's (the next, else the one
        // before), when it is a plausible revolution (within 20 % of this one's length).
        let near = |m: f64| ((m - a).abs() / (b - a) - 1.0).abs() < 0.2 || ((m - b).abs() / (b - a) - 1.0).abs() < 0.2;
        let third = marks.get(k + 2).copied().filter(|&c| near(c)).map(|c| (c, 2.0)).or_else(|| k.checked_sub(1).map(|j| marks[j]).filter(|&c| near(c)).map(|c| (c, -1.0)));
        let theta = |s: f64| match third {
            // Lagrange quadratic through (a, 0), (b, 2 pi), (c, r 2 pi).
            Some((c, r)) => TAU * ((s - a) * (s - c) / ((b - a) * (b - c)) + r * (s - a) * (s - b) / ((c - a) * (c - b))),
            None => TAU * (s - a) / (b - a),
        };
        nodes.clear();
        nodes.push((0.0, at(a)));
        let first = a.floor() as usize + 1;
        for i in first..=(b.ceil() as usize - 1) {
            if (i as f64) < b {
                nodes.push((theta(i as f64), x[i]));
            }
        }
        nodes.push((TAU, at(b)));
        let integral = |m: f64| {
            let f = |&(th, v): &(f64, f64)| Phasor::from_polar(v, -m * th);
            nodes.windows(2).map(|w| (f(&w[0]) + f(&w[1])) * (0.5 * (w[1].0 - w[0].0))).sum::<Phasor>()
        };
        // The mean (m = 0) leaves the orders untouched over a whole period: no need to remove it.
        let mut v = [Phasor::new(0.0, 0.0); ORDERS];
        for (k, vk) in v.iter_mut().enumerate() {
            *vk = integral((k + 1) as f64) / std::f64::consts::PI;
        }
        out.push(Revolution { t_s: 0.5 * (a + b) / rate_hz, rpm: 60.0 * rate_hz / (b - a), v });
    }
}

/// The speed's rate of change over marks `marks_s` (s), rpm/s: the least-squares slope of each
/// revolution's speed against its middle time. None with fewer than three revolutions.
pub fn speed_slope(marks_s: &[f64]) -> Option<f64> {
    let pts: Vec<(f64, f64)> = marks_s.windows(2).filter(|w| w[1] > w[0]).map(|w| (0.5 * (w[0] + w[1]), 60.0 / (w[1] - w[0]))).collect();
    if pts.len() < 3 {
        return None;
    }
    let n = pts.len() as f64;
    let (mt, mr) = (pts.iter().map(|p| p.0).sum::<f64>() / n, pts.iter().map(|p| p.1).sum::<f64>() / n);
    let sxx: f64 = pts.iter().map(|p| (p.0 - mt).powi(2)).sum();
    let sxy: f64 = pts.iter().map(|p| (p.0 - mt) * (p.1 - mr)).sum();
    (sxx > 0.0).then(|| sxy / sxx)
}

/// One speed bin of a transient: the revolutions whose speed rounds to `key x width`.
#[derive(Debug, Clone, PartialEq)]
pub struct SpeedBin {
    pub key: i64,
    pub revolutions: usize,
    sum: [Phasor; ORDERS],
    /// Sum of |2X|^2 (for the scatter about the mean).
    sq2: f64,
}

impl SpeedBin {
    pub fn new(key: i64) -> Self {
        Self { key, revolutions: 0, sum: [Phasor::new(0.0, 0.0); ORDERS], sq2: 0.0 }
    }
    pub fn add(&mut self, r: &Revolution) {
        self.revolutions += 1;
        for (s, v) in self.sum.iter_mut().zip(r.v) {
            *s += v;
        }
        self.sq2 += r.v[1].norm_sqr();
    }
    /// Mean vector of order `k` (0 = 1X).
    pub fn mean(&self, k: usize) -> Phasor {
        self.sum[k] / self.revolutions.max(1) as f64
    }
    /// RMS distance of the revolutions' 2X vectors from their mean.
    pub fn scatter_2x(&self) -> f64 {
        if self.revolutions < 2 {
            return 0.0;
        }
        let n = self.revolutions as f64;
        ((self.sq2 - n * self.mean(1).norm_sqr()).max(0.0) / (n - 1.0)).sqrt()
    }
}

/// Speed bins keyed by `round(rpm / width)`.
#[derive(Debug, Clone, PartialEq)]
pub struct SpeedBins {
    pub width_rpm: f64,
    pub bins: std::collections::BTreeMap<i64, SpeedBin>,
}

impl SpeedBins {
    pub fn new(width_rpm: f64) -> Self {
        Self { width_rpm, bins: Default::default() }
    }
    pub fn key(&self, rpm: f64) -> i64 {
        (rpm / self.width_rpm).round() as i64
    }
    pub fn add(&mut self, r: &Revolution) {
        let k = self.key(r.rpm);
        self.bins.entry(k).or_insert_with(|| SpeedBin::new(k)).add(r);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A linear run-up: shaft angle theta(t) = 2 pi (f0 t + a t^2 / 2); returns the signal and
    /// the marks (theta = 2 pi k) in samples.
    fn run_up(f0: f64, a: f64, rate: f64, secs: f64, orders: &[(f64, f64)]) -> (Vec<f64>, Vec<f64>) {
        let n = (secs * rate) as usize;
        let theta = |t: f64| TAU * (f0 * t + 0.5 * a * t * t);
        let x = (0..n).map(|i| {
            let th = theta(i as f64 / rate);
            0.3 + orders.iter().enumerate().map(|(k, &(amp, ph))| amp * ((k + 1) as f64 * th + ph).cos()).sum::<f64>()
        });
        let mut marks = vec![];
        for k in 0.. {
            // Solve f0 t + a t^2 / 2 = k for t.
            let t = if a == 0.0 { k as f64 / f0 } else { (-f0 + (f0 * f0 + 2.0 * a * k as f64).sqrt()) / a };
            if t * rate >= n as f64 {
                break;
            }
            marks.push(t * rate);
        }
        (x.collect(), marks)
    }

    #[test]
    fn revolution_vectors_read_each_order_through_a_fast_run_up() {
        // 20 -> 60 Hz in 4 s (600 rpm/s, far faster than any rig's run-up).
        let want = [(2.0, 0.4), (0.5, -1.2), (0.2, 2.5)];
        let (x, marks) = run_up(20.0, 10.0, 8192.0, 4.0, &want);
        let mut revs = vec![];
        revolutions(&x, 8192.0, &marks, &mut revs);
        assert_eq!(revs.len(), marks.len() - 1);
        for r in &revs {
            for (k, &(amp, ph)) in want.iter().enumerate() {
                let got = r.v[k];
                assert!((got.norm() - amp).abs() < 0.01 * amp, "order {} at {:.0} rpm: {} vs {amp}", k + 1, r.rpm, got.norm());
                assert!((got.arg() - ph).abs() < 0.02, "order {} phase {} vs {ph}", k + 1, got.arg());
            }
        }
        // The first revolution's mean speed: 1 / t1 with 20 t1 + 5 t1^2 = 1.
        let t1 = (-20.0 + (400.0f64 + 20.0).sqrt()) / 10.0;
        assert!((revs[0].rpm - 60.0 / t1).abs() < 0.01, "{}", revs[0].rpm);
        let s = speed_slope(&marks.iter().map(|m| m / 8192.0).collect::<Vec<_>>()).unwrap();
        assert!((s - 600.0).abs() < 1.0, "slope {s} rpm/s");
    }

    #[test]
    fn revolutions_outside_the_data_are_skipped_and_bins_collect_the_rest() {
        let (x, marks) = run_up(30.0, 0.0, 8192.0, 1.0, &[(1.0, 0.0), (0.1, 0.0)]);
        let mut revs = vec![];
        let shifted: Vec<f64> = std::iter::once(-5.0).chain(marks.iter().copied()).chain([x.len() as f64 + 3.0]).collect();
        revolutions(&x, 8192.0, &shifted, &mut revs);
        assert_eq!(revs.len(), marks.len() - 1);
        let mut bins = SpeedBins::new(10.0);
        revs.iter().for_each(|r| bins.add(r));
        assert_eq!(bins.bins.len(), 1);
        let b = &bins.bins[&180];
        assert_eq!(b.revolutions, revs.len());
        assert!((b.mean(1).norm() - 0.1).abs() < 1e-3 && b.scatter_2x() < 1e-3);
        assert_eq!(speed_slope(&[0.0, 0.1]), None);
    }
}
