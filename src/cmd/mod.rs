//! One module per subcommand; each is a thin shell over the library.

pub mod analyze;
pub mod bench;
pub mod cwt;
pub mod decompose;
pub mod demo;
pub mod recording;

use std::path::Path;

use anyhow::{bail, Result};
use rotorwatch::sigfile::read_signal;

/// Read a signal file and settle its rate: `--rate`, or the WAV header's, never both
/// disagreeing; reject a bad rate and non-finite samples with the file and sample named.
pub fn load_signal(file: &Path, rate: Option<f64>) -> Result<(Vec<f64>, f64)> {
    let sig = read_signal(file)?;
    let name = file.display();
    let rate = match (rate, sig.rate_hz) {
        (Some(r), Some(w)) if r != w => bail!("{name}: --rate {r} Hz disagrees with the WAV header's {w} Hz"),
        (Some(r), _) | (None, Some(r)) => r,
        (None, None) => bail!("{name}: --rate is required for this format"),
    };
    if !(rate > 0.0 && rate.is_finite()) {
        bail!("--rate must be a positive number of Hz, got {rate}");
    }
    if let Some((i, v)) = sig.samples.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        bail!("{name}: sample {i} (t = {:.6} s) is {v}; clean or cut the file first", i as f64 / rate);
    }
    Ok((sig.samples, rate))
}

/// Samples per window and the number of whole windows, or a clear error.
pub fn windowing(file: &Path, total: usize, rate: f64, window_s: f64) -> Result<(usize, usize)> {
    if !(window_s > 0.0 && window_s.is_finite()) {
        bail!("--window-s must be a positive number of seconds, got {window_s}");
    }
    let n = (window_s * rate).round() as usize;
    if n < rotorwatch::dsp::emd::MIN_LEN {
        bail!("--window-s {window_s} at {rate} Hz gives {n} samples per window; at least {} are needed", rotorwatch::dsp::emd::MIN_LEN);
    }
    if total < n {
        bail!("{}: {total} samples ({:.3} s at {rate} Hz) is shorter than one window of {n} samples (--window-s {window_s})", file.display(), total as f64 / rate);
    }
    Ok((n, total / n))
}

use clap::Args;
use rotorwatch::dsp::ceemdan::{CeemdanConfig, Formulation};
use rotorwatch::dsp::emd::{SiftConfig, StopRule};

/// Decomposition options shared by the commands that decompose.
#[derive(Args, Debug, Clone)]
pub struct DecompositionOpts {
    /// iceemdan (Colominas 2014), ceemdan (Torres 2011, the paper's) or emd.
    #[arg(long, default_value = "iceemdan", value_parser = ["iceemdan", "ceemdan", "emd"])]
    pub method: String,
    /// Ensemble size I.
    #[arg(long, default_value_t = 100)]
    pub ensemble: usize,
    /// Noise amplitude eps0, relative to the signal's standard deviation.
    #[arg(long, default_value_t = 0.2)]
    pub noise: f64,
    /// Seed of the noise realisations.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Sifting stop rule: rilling, rilling:T1,T2,ALPHA, snumber:S, sd:T, fixed:N.
    #[arg(long, default_value = "rilling")]
    pub stop: StopRule,
    /// Maximum sifts per IMF, whatever the rule.
    #[arg(long, default_value_t = 50)]
    pub max_sifts: u32,
    /// Threads over ensemble members (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Fixed number of IMFs before the residue (default: as many as the signal has).
    #[arg(long)]
    pub max_imfs: Option<usize>,
}

impl DecompositionOpts {
    /// The CEEMDAN configuration, or `None` for plain EMD.
    pub fn ceemdan(&self) -> Option<CeemdanConfig> {
        let formulation = match self.method.as_str() {
            "ceemdan" => Formulation::Ceemdan,
            "iceemdan" => Formulation::Iceemdan,
            _ => return None,
        };
        Some(CeemdanConfig {
            formulation,
            ensemble: self.ensemble,
            noise: self.noise,
            seed: self.seed,
            sift: self.sift(),
            max_imfs: self.max_imfs,
            threads: self.threads(),
        })
    }

    pub fn sift(&self) -> SiftConfig {
        SiftConfig { stop: self.stop, max_sifts: self.max_sifts, ..Default::default() }
    }

    pub fn threads(&self) -> usize {
        self.threads.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
    }
}
