//! Rotor-band selection: which IMFs carry the rotor's own motion.
//!
//! The rotor's 1X and 2X are an octave apart, so no single IMF holds both; the rotor band is the
//! set of IMFs whose spectral peak lies between about 0.5X and 4.5X, and their sum is analysed.

use super::stats::peak_frequency_hz;

/// Indices of the IMFs whose power-spectrum peak lies in `[lo_hz, hi_hz]`.
pub fn imfs_peaking_in(imfs: &[Vec<f64>], rate_hz: f64, lo_hz: f64, hi_hz: f64) -> Vec<usize> {
    imfs.iter()
        .enumerate()
        .filter(|(_, m)| {
            let f = peak_frequency_hz(m, rate_hz);
            f >= lo_hz && f <= hi_hz
        })
        .map(|(i, _)| i)
        .collect()
}

/// Sum of the selected IMFs.
pub fn sum_of(imfs: &[Vec<f64>], chosen: &[usize], len: usize) -> Vec<f64> {
    let mut out = vec![0.0; len];
    for &i in chosen {
        for (o, v) in out.iter_mut().zip(&imfs[i]) {
            *o += v;
        }
    }
    out
}
