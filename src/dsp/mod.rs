//! Pure numeric kernels: no I/O, no logging, no runtime crates.
//!
//! - [`spline`]: not-a-knot cubic splines on the sample grid (EMD envelopes).
//! - [`extrema`]: extrema, zero crossings and mirror extension at the ends.
//! - [`emd`]: sifting with selectable stop rules, plain EMD.
//! - [`ceemdan`]: CEEMDAN and improved CEEMDAN with a reusable noise plan.
//! - [`stats`], [`rng`], [`synth`]: statistics, seeded noise, synthetic test signals.

pub mod ceemdan;
pub mod cwt;
pub mod emd;
pub mod extrema;
pub mod orders;
pub mod rng;
pub mod select;
pub mod spline;
pub mod stats;
pub mod synth;

#[cfg(test)]
mod tests_decomposition;
