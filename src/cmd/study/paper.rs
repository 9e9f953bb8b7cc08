//! `rotorwatch study paper`: the paper's comparison on the twin. The disk-2 vertical 2X of
//! healthy and 40 % cracked rotors, one 4 s window per seed at each speed, read by CEEMDAN-CWT
//! (the ridge's mean and its median) and by the raw FFT; the contrast of the two groups'
//! amplitudes and of their vectors against the keyphasor.

use std::time::Instant;

use anyhow::Result;
use clap::Args;
use rotorwatch::dsp::analysis::Speed;
use rotorwatch::dsp::orders::{cwt_orders, Ridge, SpeedSource};
use rotorwatch::monitor::{referenced, Vector};
use rotorwatch::twin::sim::Simulator;
use serde::Serialize;

use super::stats::{contrast, vector_contrast, Stat};
use super::{parallel, plan, Common, RigArgs, SPEEDS, WINDOW};

#[derive(Args, Debug)]
pub struct PaperArgs {
    #[command(flatten)]
    pub common: Common,
    #[command(flatten)]
    pub rig: RigArgs,
}

#[derive(Serialize)]
struct PaperSpeed {
    rpm: f64,
    contrast_cwt: f64,
    contrast_fft: f64,
    /// The 2X *vectors* (phase against the keyphasor): distance between the group means in
    /// units of the pooled scatter (Mahalanobis), the two-dimensional form of the contrast.
    vector_contrast_cwt: f64,
    vector_contrast_fft: f64,
    healthy_2x_cwt: Stat,
    cracked_2x_cwt: Stat,
    healthy_2x_fft: Stat,
    cracked_2x_fft: Stat,
    /// The same rotor band's CWT ridge read by its median over time (`analysis.ridge =
    /// "median"`) instead of the mean (the daemon's default, the `_cwt` fields).
    cwt_median: Method,
    seeds: u64,
}

#[derive(Serialize)]
struct Method {
    contrast: f64,
    vector_contrast: f64,
    healthy_2x: Stat,
    cracked_2x: Stat,
}

impl Method {
    fn of(h: &[Vector], c: &[Vector]) -> Self {
        let (ha, ca) = (amplitudes(h), amplitudes(c));
        Method {
            contrast: contrast(&ha, &ca),
            vector_contrast: vector_contrast(h, c),
            healthy_2x: Stat::of(&ha),
            cracked_2x: Stat::of(&ca),
        }
    }
}

fn amplitudes(v: &[Vector]) -> Vec<f64> {
    v.iter().map(|x| x.norm()).collect()
}

pub(super) fn paper(a: PaperArgs) -> Result<()> {
    let t0 = Instant::now();
    let plan = plan(&a.common)?;
    let jobs: Vec<(f64, f64, u64)> = SPEEDS
        .iter()
        .flat_map(|&r| {
            [0.0, 0.4]
                .into_iter()
                .flat_map(move |d| (1..=a.common.seeds).map(move |s| (r, d, s)))
        })
        .collect();
    // One 4 s window of the vertical displacement at disk 2 per scenario, taken at a time drawn
    // from the seed within one period of the misalignment's slow fluctuation (20 s): repeated
    // measurements of one rig at different moments.
    let res = parallel(
        &jobs,
        &plan,
        Ridge::Mean,
        a.common.decimate,
        |&(rpm, depth, seed), an| {
            let mut sc = a.rig.scenario(rpm, depth, seed, 4.0);
            sc.run_in_s = 1.0
                + sc.interference.misalignment.fluctuation_period_s
                    * rotorwatch::dsp::rng::Rng::stream(seed, 0x57d).uniform();
            let mut sim = Simulator::new(&sc)?;
            let mut marks = Vec::new();
            let y = sim.next_samples(WINDOW, 1, &mut marks);
            let speed_hz = rpm / 60.0;
            let w = an.analyze(
                &y,
                Speed::Known {
                    hz: speed_hz,
                    source: SpeedSource::Channel,
                },
                None,
            )?;
            let median = cwt_orders(
                &w.band,
                w.rate_hz,
                speed_hz,
                2,
                an.wavelet,
                Ridge::Median,
                an.planner(),
            );
            let centre_ns = (WINDOW as f64 / 8192.0 * 0.5e9).round() as u64;
            let v2 = |o: &[_]| referenced(o, &marks, centre_ns, speed_hz)[1];
            Ok([v2(&w.cwt), v2(&w.fft), v2(&median)])
        },
    )?;
    let mut speeds = Vec::new();
    for &rpm in &SPEEDS {
        let pick = |d: f64, k: usize| -> Vec<Vector> {
            jobs.iter()
                .zip(&res)
                .filter(|(j, _)| j.0 == rpm && j.1 == d)
                .map(|(_, r)| r[k])
                .collect()
        };
        let [cwt, fft, median] = [0, 1, 2].map(|k| Method::of(&pick(0.0, k), &pick(0.4, k)));
        speeds.push(PaperSpeed {
            rpm,
            contrast_cwt: cwt.contrast,
            contrast_fft: fft.contrast,
            vector_contrast_cwt: cwt.vector_contrast,
            vector_contrast_fft: fft.vector_contrast,
            healthy_2x_cwt: cwt.healthy_2x,
            cracked_2x_cwt: cwt.cracked_2x,
            healthy_2x_fft: fft.healthy_2x,
            cracked_2x_fft: fft.cracked_2x,
            cwt_median: median,
            seeds: a.common.seeds,
        });
    }
    if a.common.json {
        // Every window's 2X, so two analyses of the same scenarios can be compared window by window.
        let windows: Vec<_> = jobs.iter().zip(&res).map(|(&(rpm, depth, seed), r)| serde_json::json!({ "rpm": rpm, "depth": depth, "seed": seed, "cwt_2x_um": r[0].norm() * 1e6, "fft_2x_um": r[1].norm() * 1e6, "cwt_median_2x_um": r[2].norm() * 1e6 })).collect();
        let v = serde_json::json!({ "speeds": speeds, "windows": windows, "rig": a.rig.json(), "ensemble": a.common.ensemble, "antithetic": a.common.antithetic, "noise_seed": a.common.noise_seed, "decimate": a.common.decimate, "wall_s": t0.elapsed().as_secs_f64() });
        println!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        println!("paper study ({:?} interference, assembly {}): healthy vs 40 % crack, disk-2 vertical, one 4 s window per seed, {} seeds, I = {}", a.rig.case, a.rig.assembly_seed, a.common.seeds, a.common.ensemble);
        println!(
            "{:>6} {:>13} {:>22} {:>22} {:>9} {:>9}",
            "rpm", "method", "healthy 2X (um)", "cracked 2X (um)", "contrast", "vector"
        );
        let f = |x: Stat| format!("{:.3} +- {:.3}", x.mean_um, x.sd_um);
        for s in &speeds {
            let rows = [
                (
                    "CWT (mean)",
                    s.healthy_2x_cwt,
                    s.cracked_2x_cwt,
                    s.contrast_cwt,
                    s.vector_contrast_cwt,
                ),
                (
                    "CWT (median)",
                    s.cwt_median.healthy_2x,
                    s.cwt_median.cracked_2x,
                    s.cwt_median.contrast,
                    s.cwt_median.vector_contrast,
                ),
                (
                    "raw FFT",
                    s.healthy_2x_fft,
                    s.cracked_2x_fft,
                    s.contrast_fft,
                    s.vector_contrast_fft,
                ),
            ];
            for (name, h, c, k, v) in rows {
                println!(
                    "{:>6} {name:>13} {:>22} {:>22} {k:>9.2} {v:>9.1}",
                    s.rpm,
                    f(h),
                    f(c)
                );
            }
        }
        println!("contrast: of the 2X amplitude; vector: of the 2X vector against the keyphasor (Mahalanobis distance of the group means)");
        println!("{:.0} s", t0.elapsed().as_secs_f64());
    }
    Ok(())
}
