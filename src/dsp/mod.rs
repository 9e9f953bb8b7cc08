//! Pure numeric kernels: no I/O, no logging, no runtime crates.
//!
//! - [`spline`]: not-a-knot cubic splines on the sample grid (EMD envelopes).
//! - [`extrema`]: extrema, zero crossings and mirror extension at the ends.
//! - [`emd`]: sifting with selectable stop rules, plain EMD.
//! - [`ceemdan`]: CEEMDAN and improved CEEMDAN with a reusable noise plan.
//! - [`cwt`]: amplitude-true complex Morlet CWT through the FFT, cone of influence, ridges.
//! - [`orders`]: running speed and 1X..4X from the raw FFT and from the CWT ridge.
//! - [`keyphasor`]: the shaft angle from the keyphasor marks; order readings against it.
//! - [`select`]: automatic rotor-band (IMF) selection.
//! - [`analysis`]: one window end to end (decompose, select, read orders).
//! - [`bearing`]: bearing-defect orders, kurtogram band, squared envelope spectrum.
//! - [`transient`]: order tracking per revolution against the keyphasor, speed bins.
//! - [`resample`]: band-limited resampling by any ratio (Kaiser-windowed sinc, 90 dB stopband).
//! - [`stats`], [`rng`], [`synth`]: statistics, seeded noise, synthetic test signals.

pub mod analysis;
pub mod bearing;
pub mod ceemdan;
pub mod cwt;
pub mod emd;
pub mod extrema;
pub mod integrate;
pub mod keyphasor;
pub mod orders;
pub mod resample;
pub mod rng;
pub mod select;
pub mod spline;
pub mod stats;
pub mod synth;
pub mod transient;

#[cfg(test)]
mod tests_decomposition;
