//! `rotorwatch demo`: decompose the built-in rotor demo window with the
//! default improved CEEMDAN and show which IMFs carry the rotor's 1X and 2X.

use std::time::Instant;

use anyhow::Result;
use clap::Args;
use rotorwatch::dsp::ceemdan::CeemdanPlan;
use rotorwatch::dsp::select::{imfs_peaking_in, sum_of};
use rotorwatch::dsp::stats::tone_amplitude;
use rotorwatch::dsp::synth::{rotor_window, RotorWindowSpec};

use super::decompose::{print_window, window_json};
use super::DecompositionOpts;

#[derive(Args, Debug)]
pub struct RunArgs {
    #[command(flatten)]
    pub opts: DecompositionOpts,
}

pub fn run(a: RunArgs) -> Result<()> {
    let spec = RotorWindowSpec::default();
    let w = rotor_window(&spec, 1);
    let cfg = a.opts.ceemdan().unwrap_or_default();
    println!(
        "Demo window: 4 s at {} Hz, 1X = {} Hz with 1X..4X = {:?}, bearing bursts near {} Hz, a {} Hz resonance, {} dB SNR noise.",
        spec.rate_hz, spec.speed_hz, spec.orders, spec.burst_hz, spec.resonance_hz, spec.snr_db
    );
    let t0 = Instant::now();
    let plan = CeemdanPlan::new(w.signal.len(), cfg.clone())?;
    let plan_s = t0.elapsed().as_secs_f64();
    let t1 = Instant::now();
    let d = plan.decompose(&w.signal)?;
    let dec_s = t1.elapsed().as_secs_f64();
    println!("{:?} stop {} I = {} eps0 = {} on {} thread(s): plan {plan_s:.2} s, decomposition {dec_s:.2} s", cfg.formulation, cfg.sift.stop, cfg.ensemble, cfg.noise, cfg.threads);
    print_window(&window_json(0, &d, spec.rate_hz, w.signal.len(), dec_s));
    let band = imfs_peaking_in(
        &d.imfs,
        spec.rate_hz,
        0.5 * spec.speed_hz,
        4.5 * spec.speed_hz,
    );
    let sum = sum_of(&d.imfs, &band, w.signal.len());
    let a1 = tone_amplitude(&sum, spec.rate_hz, spec.speed_hz);
    let a2 = tone_amplitude(&sum, spec.rate_hz, 2.0 * spec.speed_hz);
    println!(
        "Rotor band (IMFs peaking in 0.5X-4.5X): {:?}; 1X {a1:.4} (true {}), 2X {a2:.4} (true {})",
        band.iter().map(|i| i + 1).collect::<Vec<_>>(),
        spec.orders[0],
        spec.orders[1]
    );
    Ok(())
}
