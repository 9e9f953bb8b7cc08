//! `rotorwatch cwt`: the bare amplitude-true CWT of a signal file as an f32 .npy.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Result};
use clap::Args;
use rotorwatch::dsp::cwt::{frequency_grid, CwtPlan, CwtScratch, Morlet, Padding};
use rotorwatch::sigfile::write_npy;
use rustfft::FftPlanner;
use serde_json::json;

#[derive(Args, Debug)]
pub struct CwtArgs {
    /// Signal file: raw f32, one-column CSV, WAV or .npy.
    pub file: PathBuf,
    #[arg(value_parser = super::InRange(1.0, 1e7), long)]
    pub rate: Option<f64>,
    /// Lowest frequency, Hz.
    #[arg(value_parser = super::InRange(0.001, 1e6), long)]
    pub fmin: f64,
    /// Highest frequency, Hz (both ends are rows).
    #[arg(value_parser = super::InRange(0.001, 1e6), long)]
    pub fmax: f64,
    /// Number of frequency rows.
    #[arg(value_parser = super::InRange(1usize, 4096), long)]
    pub nfreq: usize,
    /// Geometric spacing (otherwise linear).
    #[arg(long)]
    pub log: bool,
    /// Complex Morlet as PyWavelets' cmorB-C (cmor8.0-1.0 is omega0 = 4 pi).
    #[arg(long, default_value = "cmor8.0-1.0")]
    pub wavelet: Morlet,
    /// Edge handling: reflect (mirror the ends) or none (circular, as fCWT).
    #[arg(long, default_value = "reflect", value_parser = ["reflect", "none"])]
    pub pad: String,
    /// Output .npy, f32 magnitudes of shape [nfreq, n], rows in ascending Hz.
    #[arg(long)]
    pub out: PathBuf,
    /// Write the complex coefficients (complex64) instead of magnitudes: for a cosine
    /// A cos(2 pi f t + phi) the ridge row reads A exp(i (2 pi f t + phi)), t from the first
    /// sample (PyWavelets' cwt reads the same phase, delayed by a fraction of a sample per row,
    /// and scaled by sqrt(scale) / 2).
    #[arg(long)]
    pub complex: bool,
    #[arg(long)]
    pub json: bool,
}

pub fn run(a: CwtArgs) -> Result<()> {
    let (x, rate) = super::load_signal(&a.file, a.rate)?;
    if !(a.fmin > 0.0 && a.fmax >= a.fmin) {
        bail!("need 0 < --fmin <= --fmax, got {} and {}", a.fmin, a.fmax);
    }
    let bytes = a.nfreq as u64 * x.len() as u64 * if a.complex { 8 } else { 4 };
    if bytes > 8 << 30 {
        bail!("{}: --nfreq {} rows of {} samples would be {:.1} GB of output, more than 8 GiB; cut the file or use fewer rows", a.file.display(), a.nfreq, x.len(), bytes as f64 / 1e9);
    }
    let freqs = frequency_grid(a.fmin, a.fmax, a.nfreq, a.log);
    let padding = if a.pad == "none" {
        Padding::None
    } else {
        Padding::Reflect
    };
    let t0 = Instant::now();
    let plan = CwtPlan::<f32>::new(
        x.len(),
        rate,
        &freqs,
        a.wavelet,
        padding,
        &mut FftPlanner::new(),
    )?;
    let plan_s = t0.elapsed().as_secs_f64();
    let t1 = Instant::now();
    let n = x.len();
    let transform_s = if a.complex {
        let mut out = vec![rustfft::num_complex::Complex::<f32>::new(0.0, 0.0); freqs.len() * n];
        plan.transform(&x, &mut CwtScratch::default(), |k, row| {
            out[k * n..(k + 1) * n].copy_from_slice(row)
        });
        let s = t1.elapsed().as_secs_f64();
        write_npy(&a.out, &[freqs.len(), n], &out)?;
        s
    } else {
        let mut out = vec![0.0f32; freqs.len() * n];
        plan.magnitudes(&x, &mut out, &mut CwtScratch::default());
        let s = t1.elapsed().as_secs_f64();
        write_npy(&a.out, &[freqs.len(), n], &out)?;
        s
    };
    let kind = if a.complex { "complex64" } else { "f32" };
    let coi_s: Vec<f64> = plan
        .coi_samples()
        .iter()
        .map(|&c| c as f64 / rate)
        .collect();
    if a.json {
        let j = json!({
            "file": a.file, "rate_hz": rate, "samples": x.len(), "wavelet": a.wavelet.to_string(), "omega0": a.wavelet.omega0(),
            "pad": a.pad, "fft_len": plan.fft_len(), "freqs_hz": freqs, "coi_samples": plan.coi_samples(), "coi_s": coi_s,
            "normalisation": "amplitude-true: a sine of amplitude A reads |W| = A on its ridge",
            "elapsed_s": {"plan": plan_s, "transform": transform_s}, "out": a.out, "shape": [freqs.len(), x.len()], "dtype": kind,
        });
        println!("{}", serde_json::to_string_pretty(&j)?);
    } else {
        println!(
            "{}: {} samples at {rate} Hz, {} rows {:.3}-{:.3} Hz ({}), {} (omega0 = {:.3}), pad {} (FFT length {}); plan {:.1} ms, transform {:.1} ms; wrote {} [{}, {}] {kind}",
            a.file.display(), x.len(), freqs.len(), a.fmin, a.fmax, if a.log { "log" } else { "linear" }, a.wavelet, a.wavelet.omega0(),
            a.pad, plan.fft_len(), plan_s * 1e3, transform_s * 1e3, a.out.display(), freqs.len(), x.len()
        );
        println!(
            "cone of influence: {:.3} s at {:.3} Hz to {:.4} s at {:.3} Hz",
            coi_s[0],
            freqs[0],
            coi_s[coi_s.len() - 1],
            freqs[freqs.len() - 1]
        );
    }
    Ok(())
}
