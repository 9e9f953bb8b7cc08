//! `rotorwatch decompose`: window a signal file and decompose every window with one plan.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result};
use clap::Args;
use rotorwatch::dsp::ceemdan::CeemdanPlan;
use rotorwatch::dsp::emd::{emd, Decomposition};
use rotorwatch::dsp::stats::{mean_frequency_hz, rms};
use rotorwatch::sigfile::write_npy;
use serde_json::json;

use super::DecompositionOpts;

#[derive(Args, Debug)]
pub struct DecomposeArgs {
    #[command(flatten)]
    pub input: super::SignalInput,
    /// Window length in seconds; every window shares one plan.
    #[arg(value_parser = super::InRange(0.01, 600.0), long, default_value_t = 4.0)]
    pub window_s: f64,
    #[command(flatten)]
    pub opts: DecompositionOpts,
    /// Output .npy of f64, shape [windows, rows, n]: IMFs, then the residue in the last row.
    #[arg(long)]
    pub out: PathBuf,
    /// Print JSON instead of tables.
    #[arg(long)]
    pub json: bool,
}

pub fn run(a: DecomposeArgs) -> Result<()> {
    let l = a.input.load()?;
    let (samples, rate) = (l.samples, l.rate);
    let file = a.input.file.display();
    let (n, windows) = super::windowing(&a.input.file, samples.len(), rate, a.window_s)?;
    let skipped = samples.len() - windows * n;

    let t0 = Instant::now();
    let plan = match a.opts.ceemdan() {
        Some(c) => Some(CeemdanPlan::new(n, c).context("building the CEEMDAN plan")?),
        None => None,
    };
    let plan_s = t0.elapsed().as_secs_f64();
    let mut results: Vec<Decomposition> = Vec::with_capacity(windows);
    let mut per_window_s = Vec::with_capacity(windows);
    let t1 = Instant::now();
    let progress = super::Progress::new(windows, "window");
    for w in 0..windows {
        let x = &samples[w * n..(w + 1) * n];
        let tw = Instant::now();
        let d = match &plan {
            Some(p) => p.decompose(x),
            None => emd(x, &a.opts.sift(), a.opts.max_imfs),
        }
        .with_context(|| {
            format!(
                "{file}: window {w} ({:.3}-{:.3} s)",
                (w * n) as f64 / rate,
                ((w + 1) * n) as f64 / rate
            )
        })?;
        per_window_s.push(tw.elapsed().as_secs_f64());
        tracing::debug!(window = w, imfs = d.count(), "Window decomposed.");
        results.push(d);
        progress.step();
    }
    drop(progress);
    let decompose_s = t1.elapsed().as_secs_f64();

    let rows = results.iter().map(|d| d.count()).max().unwrap_or(0) + 1;
    let mut data = vec![0.0f64; windows * rows * n];
    for (w, d) in results.iter().enumerate() {
        let base = w * rows * n;
        for (k, m) in d.imfs.iter().enumerate() {
            data[base + k * n..base + (k + 1) * n].copy_from_slice(m);
        }
        data[base + (rows - 1) * n..base + rows * n].copy_from_slice(&d.residue);
    }
    write_npy(&a.out, &[windows, rows, n], &data)?;

    let summaries: Vec<serde_json::Value> = results
        .iter()
        .enumerate()
        .map(|(w, d)| window_json(w, d, rate, n, per_window_s[w]))
        .collect();
    if a.json {
        let out = json!({
            "file": a.input.file, "rate_hz": rate, "window_s": a.window_s, "samples_per_window": n,
            "windows": summaries, "skipped_tail_samples": skipped,
            "method": a.opts.method, "stop_rule": a.opts.stop.to_string(), "max_sifts": a.opts.max_sifts,
            "ensemble": a.opts.ensemble, "noise": a.opts.noise, "seed": a.opts.seed, "threads": a.opts.threads(),
            "elapsed_s": {"plan": plan_s, "decompose": decompose_s, "per_window": per_window_s},
            "plan_envelopes": plan.as_ref().map(|p| p.plan_envelopes()),
            "out": a.out, "shape": [windows, rows, n],
        });
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        println!(
            "{file}: {windows} window(s) of {n} samples at {rate} Hz, method {} stop {} (max {} sifts), I = {}, eps0 = {}, seed {}, {} thread(s)",
            a.opts.method, a.opts.stop, a.opts.max_sifts, a.opts.ensemble, a.opts.noise, a.opts.seed, a.opts.threads()
        );
        for s in &summaries {
            print_window(s);
        }
        if skipped > 0 {
            println!(
                "skipped a trailing partial window of {skipped} samples ({:.3} s)",
                skipped as f64 / rate
            );
        }
        println!("plan {plan_s:.3} s, decomposition {decompose_s:.3} s; wrote {} [{windows}, {rows}, {n}]", a.out.display());
    }
    Ok(())
}

/// Per-window summary: per IMF its RMS, energy share, mean frequency and sifts.
pub fn window_json(
    w: usize,
    d: &Decomposition,
    rate: f64,
    n: usize,
    elapsed_s: f64,
) -> serde_json::Value {
    let energies: Vec<f64> = d
        .imfs
        .iter()
        .map(|m| m.iter().map(|v| v * v).sum::<f64>())
        .collect();
    let total: f64 = energies.iter().sum::<f64>() + d.residue.iter().map(|v| v * v).sum::<f64>();
    let imfs: Vec<serde_json::Value> = d
        .imfs
        .iter()
        .enumerate()
        .map(|(k, m)| {
            json!({"index": k + 1, "rms": rms(m), "energy_share": energies[k] / total,
                   "mean_freq_hz": mean_frequency_hz(m, rate), "sifts": d.sifts_per_imf[k]})
        })
        .collect();
    json!({"index": w, "start_s": (w * n) as f64 / rate, "imf_count": d.count(), "imfs": imfs,
           "residue_rms": rms(&d.residue), "envelopes": d.envelopes, "elapsed_s": elapsed_s})
}

pub fn print_window(s: &serde_json::Value) {
    println!(
        "window {} (start {:.3} s): {} IMFs, {} envelopes, {:.3} s",
        s["index"],
        s["start_s"].as_f64().unwrap_or(0.0),
        s["imf_count"],
        s["envelopes"],
        s["elapsed_s"].as_f64().unwrap_or(0.0)
    );
    println!(
        "  {:>4} {:>12} {:>8} {:>14} {:>8}",
        "IMF", "RMS", "energy", "mean freq Hz", "sifts"
    );
    for m in s["imfs"].as_array().into_iter().flatten() {
        println!(
            "  {:>4} {:>12.5e} {:>7.2}% {:>14.2} {:>8.1}",
            m["index"],
            m["rms"].as_f64().unwrap_or(0.0),
            100.0 * m["energy_share"].as_f64().unwrap_or(0.0),
            m["mean_freq_hz"].as_f64().unwrap_or(0.0),
            m["sifts"].as_f64().unwrap_or(0.0)
        );
    }
    println!(
        "  {:>4} {:>12.5e}",
        "res",
        s["residue_rms"].as_f64().unwrap_or(0.0)
    );
}
