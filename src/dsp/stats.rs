//! Small statistics shared by the kernels and their tests: mean, median, standard deviation,
//! correlation, RMS, and the spectral mean frequency of a signal.

use rustfft::{num_complex::Complex, FftPlanner};

/// Arithmetic mean (0 for an empty slice).
pub fn mean(x: &[f64]) -> f64 {
    if x.is_empty() {
        0.0
    } else {
        x.iter().sum::<f64>() / x.len() as f64
    }
}

/// Median: the middle value, or the mean of the two middle values for an even length (NaN for
/// an empty slice). Reorders `v` (a selection, O(n), not a sort).
pub fn median(v: &mut [f64]) -> f64 {
    let n = v.len();
    if n == 0 {
        return f64::NAN;
    }
    let (below, &mut upper, _) = v.select_nth_unstable_by(n / 2, f64::total_cmp);
    if n % 2 == 1 {
        upper
    } else {
        0.5 * (below.iter().copied().fold(f64::NEG_INFINITY, f64::max) + upper)
    }
}

/// Population standard deviation (numpy's default, ddof = 0).
/// The `q` quantile (0..=1) of `x` by the nearest rank (`round((len - 1) q)` of the sorted
/// values); 0 for an empty slice.
pub fn percentile(x: &[f64], q: f64) -> f64 {
    if x.is_empty() {
        return 0.0;
    }
    let mut v = x.to_vec();
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q.clamp(0.0, 1.0)).round() as usize]
}

pub fn std(x: &[f64]) -> f64 {
    let m = mean(x);
    (x.iter().map(|v| (v - m) * (v - m)).sum::<f64>() / x.len().max(1) as f64).sqrt()
}

/// Root mean square.
pub fn rms(x: &[f64]) -> f64 {
    (x.iter().map(|v| v * v).sum::<f64>() / x.len().max(1) as f64).sqrt()
}

/// Pearson correlation; 0 when either side is constant.
pub fn correlation(a: &[f64], b: &[f64]) -> f64 {
    let (ma, mb) = (mean(a), mean(b));
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for (x, y) in a.iter().zip(b) {
        sab += (x - ma) * (y - mb);
        saa += (x - ma) * (x - ma);
        sbb += (y - mb) * (y - mb);
    }
    if saa == 0.0 || sbb == 0.0 {
        0.0
    } else {
        sab / (saa * sbb).sqrt()
    }
}

/// Power spectrum `|X_k|^2` for `k = 0..=n/2` of the mean-removed signal.
pub fn power_spectrum(x: &[f64]) -> Vec<f64> {
    let n = x.len();
    let m = mean(x);
    let mut buf: Vec<Complex<f64>> = x.iter().map(|&v| Complex::new(v - m, 0.0)).collect();
    FftPlanner::new().plan_fft_forward(n).process(&mut buf);
    buf[..n / 2 + 1].iter().map(|c| c.norm_sqr()).collect()
}

/// Power-weighted mean frequency in Hz (the spectral centroid).
pub fn mean_frequency_hz(x: &[f64], rate_hz: f64) -> f64 {
    let p = power_spectrum(x);
    let total: f64 = p.iter().sum();
    if total == 0.0 {
        return 0.0;
    }
    let df = rate_hz / x.len() as f64;
    p.iter()
        .enumerate()
        .map(|(k, &v)| k as f64 * df * v)
        .sum::<f64>()
        / total
}

/// Frequency in Hz of the largest power-spectrum bin (DC excluded).
pub fn peak_frequency_hz(x: &[f64], rate_hz: f64) -> f64 {
    let p = power_spectrum(x);
    let k = (1..p.len())
        .max_by(|&a, &b| p[a].total_cmp(&p[b]))
        .unwrap_or(0);
    k as f64 * rate_hz / x.len() as f64
}

/// Amplitude of the sinusoid at `freq_hz` by least squares on sine and cosine over the whole
/// signal: exact for a tone that completes whole cycles, near-exact for long signals.
pub fn tone_amplitude(x: &[f64], rate_hz: f64, freq_hz: f64) -> f64 {
    let w = std::f64::consts::TAU * freq_hz / rate_hz;
    let (mut ss, mut cc, mut sc, mut xs, mut xc) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for (i, &v) in x.iter().enumerate() {
        let (s, c) = (w * i as f64).sin_cos();
        ss += s * s;
        cc += c * c;
        sc += s * c;
        xs += v * s;
        xc += v * c;
    }
    let det = ss * cc - sc * sc;
    let a = (xs * cc - xc * sc) / det;
    let b = (xc * ss - xs * sc) / det;
    (a * a + b * b).sqrt()
}

/// P(X <= k) for X ~ Binomial(n, p), summed in logs (exact enough for n up to 10^5).
fn binomial_cdf(k: u64, n: u64, p: f64) -> f64 {
    if p <= 0.0 {
        return 1.0;
    }
    if p >= 1.0 {
        return if k >= n { 1.0 } else { 0.0 };
    }
    let (lp, lq) = (p.ln(), (-p).ln_1p());
    let mut log_c = 0.0; // ln C(n, i)
    let mut sum = 0.0;
    for i in 0..=k.min(n) {
        if i > 0 {
            log_c += ((n - i + 1) as f64).ln() - (i as f64).ln();
        }
        sum += (log_c + i as f64 * lp + (n - i) as f64 * lq).exp();
    }
    sum.min(1.0)
}

/// The root of a decreasing `f` on [lo, hi] where it crosses `target`, by bisection.
fn bisect_decreasing(f: impl Fn(f64) -> f64, target: f64, mut lo: f64, mut hi: f64) -> f64 {
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if f(mid) > target {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// Clopper-Pearson (exact) two-sided interval at `confidence` (e.g. 0.95) for a proportion of
/// `k` successes in `n` trials; `(0, 1)` for no trials.
pub fn clopper_pearson(k: u64, n: u64, confidence: f64) -> (f64, f64) {
    if n == 0 {
        return (0.0, 1.0);
    }
    let alpha = 1.0 - confidence;
    // Lower: P(X >= k | p) = alpha / 2, i.e. P(X <= k - 1 | p) = 1 - alpha / 2.
    let lo = if k == 0 {
        0.0
    } else {
        bisect_decreasing(|p| binomial_cdf(k - 1, n, p), 1.0 - alpha / 2.0, 0.0, 1.0)
    };
    // Upper: P(X <= k | p) = alpha / 2.
    let hi = if k >= n {
        1.0
    } else {
        bisect_decreasing(|p| binomial_cdf(k, n, p), alpha / 2.0, 0.0, 1.0)
    };
    (lo, hi)
}

/// One-sided upper confidence bound at `confidence` on a Poisson mean after observing `k`
/// events (for k = 0 at 95 %: -ln 0.05 = 3.00, the "rule of three").
pub fn poisson_upper(k: u64, confidence: f64) -> f64 {
    let cdf = |mu: f64| -> f64 {
        let mut term = (-mu).exp();
        let mut sum = term;
        for i in 1..=k {
            term *= mu / i as f64;
            sum += term;
        }
        sum
    };
    bisect_decreasing(cdf, 1.0 - confidence, 0.0, 10.0 * (k as f64 + 10.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exact_intervals_match_published_values() {
        // Clopper-Pearson 95 %: 0/10 -> (0, 0.3085), 10/10 -> (0.6915, 1), 5/10 -> (0.1871, 0.8129)
        // (the values scipy.stats.binomtest(k, n).proportion_ci(method="exact") gives).
        let close = |a: f64, b: f64| (a - b).abs() < 5e-5;
        let (l, h) = clopper_pearson(0, 10, 0.95);
        assert!(l == 0.0 && close(h, 0.30850), "{h}");
        let (l, h) = clopper_pearson(10, 10, 0.95);
        assert!(close(l, 0.69150) && h == 1.0, "{l}");
        let (l, h) = clopper_pearson(5, 10, 0.95);
        assert!(close(l, 0.18709) && close(h, 0.81291), "{l} {h}");
        assert_eq!(clopper_pearson(0, 0, 0.95), (0.0, 1.0));
        // Poisson one-sided 95 %: 0 -> 2.9957, 1 -> 4.7439, 5 -> 10.5130 (chi2.ppf(0.95, 2k+2) / 2).
        assert!((poisson_upper(0, 0.95) - 2.99573).abs() < 1e-4);
        assert!((poisson_upper(1, 0.95) - 4.74386).abs() < 1e-4);
        assert!((poisson_upper(5, 0.95) - 10.51303).abs() < 1e-4);
    }

    #[test]
    fn basics() {
        assert_eq!(mean(&[1.0, 2.0, 3.0]), 2.0);
        assert_eq!(median(&mut [3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(&mut [4.0, 1.0, 3.0, 2.0]), 2.5);
        assert!(median(&mut []).is_nan());
        assert!((std(&[1.0, 3.0]) - 1.0).abs() < 1e-15);
        assert!((correlation(&[1.0, 2.0, 3.0], &[2.0, 4.0, 6.5]) - 0.9986).abs() < 1e-3);
        let x: Vec<f64> = (0..8192)
            .map(|i| 0.7 * (std::f64::consts::TAU * 100.0 * i as f64 / 8192.0 + 0.3).sin())
            .collect();
        assert!((tone_amplitude(&x, 8192.0, 100.0) - 0.7).abs() < 1e-12);
        assert!((mean_frequency_hz(&x, 8192.0) - 100.0).abs() < 1e-6);
        assert_eq!(peak_frequency_hz(&x, 8192.0), 100.0);
    }
}
