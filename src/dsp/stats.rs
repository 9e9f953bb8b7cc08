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
    p.iter().enumerate().map(|(k, &v)| k as f64 * df * v).sum::<f64>() / total
}

/// Frequency in Hz of the largest power-spectrum bin (DC excluded).
pub fn peak_frequency_hz(x: &[f64], rate_hz: f64) -> f64 {
    let p = power_spectrum(x);
    let k = (1..p.len()).max_by(|&a, &b| p[a].total_cmp(&p[b])).unwrap_or(0);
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn basics() {
        assert_eq!(mean(&[1.0, 2.0, 3.0]), 2.0);
        assert_eq!(median(&mut [3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(&mut [4.0, 1.0, 3.0, 2.0]), 2.5);
        assert!(median(&mut []).is_nan());
        assert!((std(&[1.0, 3.0]) - 1.0).abs() < 1e-15);
        assert!((correlation(&[1.0, 2.0, 3.0], &[2.0, 4.0, 6.5]) - 0.9986).abs() < 1e-3);
        let x: Vec<f64> = (0..8192).map(|i| 0.7 * (std::f64::consts::TAU * 100.0 * i as f64 / 8192.0 + 0.3).sin()).collect();
        assert!((tone_amplitude(&x, 8192.0, 100.0) - 0.7).abs() < 1e-12);
        assert!((mean_frequency_hz(&x, 8192.0) - 100.0).abs() < 1e-6);
        assert_eq!(peak_frequency_hz(&x, 8192.0), 100.0);
    }
}
