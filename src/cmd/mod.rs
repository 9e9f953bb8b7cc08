//! One module per subcommand; each is a thin shell over the library.

pub mod alerts;
pub mod analyze;
pub mod bench;
pub mod bench_fleet;
pub mod bench_pipeline;
pub mod bench_sift;
pub mod bench_soak;
pub mod cwt;
pub mod decompose;
pub mod demo;
pub mod feed;
pub mod figures;
pub mod fleet;
pub mod recording;
pub mod report;
pub mod run;
pub mod simulate;
pub mod study;
pub mod twin;

use std::path::Path;

use anyhow::{bail, Result};
use rotorwatch::sigfile::read_signal;

/// An error that ends a command with a given exit status (e.g. `inspect`: 1 problems found,
/// 2 unreadable); other errors exit 1.
#[derive(Debug, thiserror::Error)]
#[error("{message}")]
pub struct Exit {
    pub code: u8,
    pub message: String,
}

/// Progress of long offline work on stderr: a bar on a terminal, a line per step otherwise
/// (a log or CI keeps a record without control codes).
pub struct Progress {
    bar: Option<indicatif::ProgressBar>,
    what: &'static str,
    total: usize,
    done: std::sync::atomic::AtomicUsize,
}

impl Progress {
    pub fn new(total: usize, what: &'static str) -> Self {
        let bar = std::io::IsTerminal::is_terminal(&std::io::stderr())
            .then(|| indicatif::ProgressBar::new(total as u64).with_message(what));
        Self {
            bar,
            what,
            total,
            done: std::sync::atomic::AtomicUsize::new(0),
        }
    }

    /// One step done (callable from several threads).
    pub fn step(&self) {
        let k = self.done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
        match &self.bar {
            Some(b) => b.inc(1),
            None if self.total > 1 => eprintln!("{} {k}/{}", self.what, self.total),
            None => {}
        }
    }
}

impl Drop for Progress {
    fn drop(&mut self) {
        if let Some(b) = &self.bar {
            b.finish_and_clear();
        }
    }
}

/// A number option's documented range, checked as it is parsed: `--help` lists it (as the
/// one "possible value" `MIN..=MAX`), and a value outside it, NaN or infinite, is a usage
/// error naming the option and the value (exit 2) before anything is read or allocated.
#[derive(Clone, Copy, Debug)]
pub struct InRange<T>(pub T, pub T);

impl<T> clap::builder::TypedValueParser for InRange<T>
where
    T: std::str::FromStr + PartialOrd + std::fmt::Display + Copy + Send + Sync + 'static,
    T::Err: std::fmt::Display,
{
    type Value = T;

    fn parse_ref(
        &self,
        cmd: &clap::Command,
        arg: Option<&clap::Arg>,
        value: &std::ffi::OsStr,
    ) -> Result<T, clap::Error> {
        let name = arg.map_or_else(|| "value".to_string(), |a| a.to_string());
        let usage = |m: String| {
            clap::Error::raw(clap::error::ErrorKind::ValueValidation, format!("{m}\n"))
                .with_cmd(cmd)
        };
        let text = value.to_string_lossy();
        let v: T = text
            .trim()
            .parse()
            .map_err(|e| usage(format!("{name}: '{text}' is not a number here ({e})")))?;
        // NaN fails both comparisons.
        if !(v >= self.0 && v <= self.1) {
            return Err(usage(format!(
                "{name} = {text}: must be in {}..={}",
                self.0, self.1
            )));
        }
        Ok(v)
    }

    fn possible_values(
        &self,
    ) -> Option<Box<dyn Iterator<Item = clap::builder::PossibleValue> + '_>> {
        Some(Box::new(std::iter::once(
            clap::builder::PossibleValue::new(format!("{}..={}", self.0, self.1)),
        )))
    }
}

/// The input of commands that read one signal: a file, its rate, and for MCAP the channel.
#[derive(Args, Debug, Clone)]
pub struct SignalInput {
    /// Signal file: raw little-endian f32 (.f32/.f32le), one-column CSV, WAV, .npy or an MCAP
    /// recording.
    pub file: std::path::PathBuf,
    /// Sample rate in Hz (WAV and MCAP files carry their own).
    #[arg(value_parser = InRange(1.0, 1e7), long)]
    pub rate: Option<f64>,
    /// MCAP recordings: the channel (topic or sensor name; default the first).
    #[arg(long)]
    pub channel: Option<String>,
}

impl SignalInput {
    pub fn load(&self) -> Result<Loaded> {
        load(&self.file, self.rate, self.channel.as_deref())
    }
}

/// A signal loaded for analysis, with the recording's mean speed when it has one.
pub struct Loaded {
    pub samples: Vec<f64>,
    pub rate: f64,
    pub speed_rpm: Option<f64>,
    /// The recording's keyphasor marks inside the samples, in samples from the first
    /// (fractional, ascending; empty without a keyphasor).
    pub keyphasor: Vec<f64>,
}

/// One channel of an MCAP recording (`channel`: topic, with or without `/`, or sensor name;
/// default the first sample channel), its rate, and the mean of its speed channel.
fn load_mcap(file: &Path, channel: Option<&str>) -> Result<Loaded> {
    use rotorwatch::recording::RawMessage;
    // Contiguous stretches of the chosen channel, (first sample time ns, samples): a hole (a
    // skipped chunk, a gap in the recording) is never spliced over.
    let mut stretches: Vec<(u64, Vec<f64>)> = Vec::new();
    let (mut rate, mut chosen, mut next_ns) = (None::<f64>, None::<String>, None::<f64>);
    let (mut rpm_sum, mut rpm_n) = (0.0, 0usize);
    let mut marks_ns: Vec<u64> = Vec::new();
    let mut topics = std::collections::BTreeSet::new();
    let mut bad_rate = None;
    let problems = rotorwatch::recording::read_intact(file, |m| match m {
        RawMessage::Block { topic, block } => {
            topics.insert(topic.clone());
            let matches = match (channel, &chosen) {
                (Some(c), _) => {
                    topic.trim_start_matches('/') == c.trim_start_matches('/') || block.sensor == c
                }
                (None, None) => true,
                (None, Some(t)) => *t == topic,
            };
            if matches && bad_rate.is_none() {
                if rate.is_some_and(|r| r != block.sample_rate_hz) {
                    bad_rate = Some(format!("{}: channel {topic} changes rate to {} Hz at {} ns; `rotorwatch inspect` shows the problems", file.display(), block.sample_rate_hz, block.first_sample_time_ns));
                    return;
                }
                let period_ns = 1e9 / block.sample_rate_hz;
                let t = block.first_sample_time_ns as f64;
                if next_ns.is_none_or(|n| (t - n).abs() > 0.5 * period_ns) {
                    stretches.push((block.first_sample_time_ns, Vec::new()));
                }
                next_ns = Some(t + block.samples.len() as f64 * period_ns);
                rate = Some(block.sample_rate_hz);
                chosen.get_or_insert(topic);
                stretches
                    .last_mut()
                    .expect("a stretch")
                    .1
                    .extend(block.samples.iter().map(|&v| v as f64));
            }
        }
        RawMessage::Speed { speed, .. } => {
            if speed.speed_rpm.is_finite() && speed.speed_rpm > 0.0 {
                rpm_sum += speed.speed_rpm;
                rpm_n += 1;
            }
            marks_ns.extend(&speed.keyphasor_times_ns);
        }
    })?;
    if let Some(m) = bad_rate {
        bail!("{m}");
    }
    for e in &problems {
        // A truncated or damaged file: its intact parts are usable, as inspect and replay read
        // them.
        eprintln!("warning: {e}");
    }
    let Some(rate) = rate else {
        bail!(
            "{}: no channel {} (channels: {})",
            file.display(),
            channel.unwrap_or("with samples"),
            topics.into_iter().collect::<Vec<_>>().join(", ")
        );
    };
    let n_stretches = stretches.len();
    let (first_ns, samples) = stretches
        .into_iter()
        .max_by_key(|s| s.1.len())
        .expect("a channel with samples has a stretch");
    if n_stretches > 1 {
        eprintln!("warning: {}: channel {} has {n_stretches} stretches with holes between them; using the longest, {:.3} s from {first_ns} ns", file.display(), chosen.unwrap_or_default(), samples.len() as f64 / rate);
    }
    marks_ns.sort_unstable();
    marks_ns.dedup();
    let keyphasor = marks_ns
        .iter()
        .map(|&m| (m as f64 - first_ns as f64) * 1e-9 * rate)
        .filter(|&p| p >= 0.0 && p < samples.len() as f64)
        .collect();
    Ok(Loaded {
        samples,
        rate,
        speed_rpm: (rpm_n > 0).then(|| rpm_sum / rpm_n as f64),
        keyphasor,
    })
}

/// Read a signal file and settle its rate: `--rate`, or the file's own (WAV header, MCAP
/// channel), never both disagreeing; reject a bad rate and non-finite samples with the file and
/// sample named.
pub fn load_signal(file: &Path, rate: Option<f64>) -> Result<(Vec<f64>, f64)> {
    let l = load(file, rate, None)?;
    Ok((l.samples, l.rate))
}

/// As [`load_signal`], choosing an MCAP channel and returning the recording's speed.
pub fn load(file: &Path, rate: Option<f64>, channel: Option<&str>) -> Result<Loaded> {
    let name = file.display();
    let is_mcap = file
        .extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case("mcap"));
    let (sig, speed_rpm, keyphasor) = if is_mcap {
        let l = load_mcap(file, channel)?;
        (
            rotorwatch::sigfile::Signal {
                samples: l.samples,
                rate_hz: Some(l.rate),
            },
            l.speed_rpm,
            l.keyphasor,
        )
    } else {
        if let Some(c) = channel {
            bail!("{name}: --channel {c} applies to MCAP recordings only");
        }
        (read_signal(file)?, None, Vec::new())
    };
    let rate = match (rate, sig.rate_hz) {
        (Some(r), Some(w)) if r != w => {
            bail!("{name}: --rate {r} Hz disagrees with the file's own {w} Hz")
        }
        (Some(r), _) | (None, Some(r)) => r,
        (None, None) => bail!("{name}: --rate is required for this format"),
    };
    // A file's own rate (WAV header, MCAP block) has not been through --rate's range.
    if !(1.0..=1e7).contains(&rate) {
        bail!("{name}: a rate of {rate} Hz is outside 1..=1e7 Hz");
    }
    if let Some((i, v)) = sig.samples.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        bail!(
            "{name}: sample {i} (t = {:.6} s) is {v}; clean or cut the file first",
            i as f64 / rate
        );
    }
    Ok(Loaded {
        samples: sig.samples,
        rate,
        speed_rpm,
        keyphasor,
    })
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
    #[arg(value_parser = InRange(2usize, 100_000), long, default_value_t = 100)]
    pub ensemble: usize,
    /// Noise amplitude eps0, relative to the signal's standard deviation.
    #[arg(value_parser = InRange(1e-6, 10.0), long, default_value_t = 0.2)]
    pub noise: f64,
    /// Seed of the noise realisations.
    #[arg(value_parser = InRange(0u64, u64::MAX), long, default_value_t = 0)]
    pub seed: u64,
    /// Sifting stop rule: rilling, rilling:T1,T2,ALPHA, snumber:S, sd:T, fixed:N.
    #[arg(long, default_value = "rilling")]
    pub stop: StopRule,
    /// Maximum sifts per IMF, whatever the rule.
    #[arg(value_parser = InRange(1u32, 10_000), long, default_value_t = 50)]
    pub max_sifts: u32,
    /// Threads over ensemble members (default: all cores).
    #[arg(value_parser = InRange(1usize, 256), long)]
    pub threads: Option<usize>,
    /// Fixed number of IMFs before the residue (default: as many as the signal has).
    #[arg(value_parser = InRange(1usize, 64), long)]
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
            antithetic: false,
        })
    }

    pub fn sift(&self) -> SiftConfig {
        SiftConfig {
            stop: self.stop,
            max_sifts: self.max_sifts,
            ..Default::default()
        }
    }

    pub fn threads(&self) -> usize {
        self.threads
            .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
    }
}
