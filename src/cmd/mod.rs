//! One module per subcommand; each is a thin shell over the library.

pub mod bench;
pub mod decompose;
pub mod demo;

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
