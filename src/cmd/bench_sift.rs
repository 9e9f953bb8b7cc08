//! `rotorwatch bench sift`: the kernels of one sift (extrema scan, envelope knots, a whole
//! Rilling sift) on signals of graded extrema density, so a change to a kernel can be timed on
//! its own and per knot. CEEMDAN's dense first stages sit at the top of the table.

use std::hint::black_box;
use std::time::Instant;

use anyhow::Result;
use clap::Args;
use rotorwatch::dsp::emd::{sift, sift_built, SiftBuild, SiftConfig, SiftScratch, StopRule};
use rotorwatch::dsp::extrema::{envelope_knots, find_extrema, EnvelopeKnots, Extrema};
use rotorwatch::dsp::synth::white_noise;

#[derive(Args, Debug)]
pub struct SiftBench {
    #[arg(value_parser = super::InRange(64usize, 1 << 22), long, default_value_t = 32768)]
    pub len: usize,
    /// Timed repeats per kernel; the median and the minimum are printed.
    #[arg(value_parser = super::InRange(1usize, 10_000), long, default_value_t = 200)]
    pub repeats: usize,
}

/// White noise smoothed `passes` times by a moving average of `width` samples.
fn smoothed(n: usize, width: usize, passes: usize) -> Vec<f64> {
    let mut x = white_noise(n, 7);
    for _ in 0..passes {
        let mut acc = 0.0;
        let mut y = vec![0.0; n];
        for i in 0..n {
            acc += x[i];
            if i >= width {
                acc -= x[i - width];
            }
            y[i] = acc / width as f64;
        }
        x = y;
    }
    x
}

/// A tone of `period` samples with a slow swing of its baseline.
fn tone(n: usize, period: f64) -> Vec<f64> {
    (0..n)
        .map(|i| {
            (i as f64 * std::f64::consts::TAU / period).sin() + 0.3 * (i as f64 * 0.0123).sin()
        })
        .collect()
}

/// (median, minimum) of `repeats` runs of `f`, in microseconds.
fn time(repeats: usize, mut f: impl FnMut()) -> (f64, f64) {
    f();
    let mut v: Vec<f64> = (0..repeats)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64() * 1e6
        })
        .collect();
    v.sort_by(f64::total_cmp);
    (v[v.len() / 2], v[0])
}

/// Extrema scan, envelope knots, and one whole sift through the dispatched entry points the
/// CEEMDAN loop calls.
fn kernels(x: &[f64], repeats: usize) -> [(f64, f64); 3] {
    let n = x.len();
    let mut ext = Extrema::default();
    let mut knots = EnvelopeKnots::default();
    let t_ext = time(repeats, || find_extrema(black_box(x), &mut ext));
    let t_knots = time(repeats, || {
        black_box(envelope_knots(x, &ext, 2, &mut knots));
    });
    // One Rilling sift as the CEEMDAN loop runs it: the input's extrema scan, the knots, then
    // the tiled envelopes, rule's pass with the subtraction and extrema scan of the result
    // (max_sifts stops it there).
    let cfg = SiftConfig {
        stop: StopRule::default(),
        max_sifts: 1,
        ..Default::default()
    };
    let mut scratch = SiftScratch::new(n);
    let mut h = x.to_vec();
    let copy = time(repeats, || h.copy_from_slice(black_box(x)));
    let t_sift = time(repeats, || {
        h.copy_from_slice(x);
        black_box(sift(&mut h, &cfg, &mut scratch));
    });
    [t_ext, t_knots, (t_sift.0 - copy.0, t_sift.1 - copy.1)]
}

pub fn run(a: SiftBench) -> Result<()> {
    anyhow::ensure!(
        a.len >= 64 && a.repeats >= 1,
        "--len >= 64 and --repeats >= 1"
    );
    let signals: Vec<(&str, Vec<f64>)> = vec![
        ("white noise", white_noise(a.len, 7)),
        ("noise, MA 4 x2", smoothed(a.len, 4, 2)),
        ("noise, MA 16 x2", smoothed(a.len, 16, 2)),
        ("noise, MA 256 x2", smoothed(a.len, 256, 2)),
        ("noise, MA 2048 x2", smoothed(a.len, 2048, 2)),
        // Narrowband, like a late mode: every piece long, so the SD pass takes the envelopes
        // in registers.
        ("tone, period 100", tone(a.len, 100.3)),
        ("tone, period 40", tone(a.len, 40.3)),
    ];
    println!(
        "one sift's kernels, {} samples, median / minimum of {} runs, microseconds",
        a.len, a.repeats
    );
    println!(
        "{:<18} {:>7} {:>15} {:>15} {:>15} {:>9}",
        "signal", "knots", "extrema", "knots", "whole sift", "ns/knot"
    );
    let mut ext = Extrema::default();
    for (name, x) in &signals {
        find_extrema(x, &mut ext);
        let m = ext.count();
        let [e, k, s] = kernels(x, a.repeats);
        let f = |t: (f64, f64)| format!("{:.1} / {:.1}", t.0, t.1);
        // Per knot: the whole sift (minimum) over the extrema; on sparse rows the per-sample
        // passes dominate it.
        println!(
            "{:<18} {:>7} {:>15} {:>15} {:>15} {:>9.2}",
            name,
            m,
            f(e),
            f(k),
            f(s),
            s.1 * 1e3 / m.max(1) as f64
        );
    }
    builds(&signals, a.repeats);
    Ok(())
}

/// The sift's builds side by side: each repeat runs one sift with every build in turn, so a
/// noisy machine slows them alike, and each build's time is given as the median of its ratio
/// to the AVX2 build's within the same repeat. All builds give the same bits (tested).
fn builds(signals: &[(&str, Vec<f64>)], repeats: usize) {
    let builds = SiftBuild::available();
    let Some(reference) = builds.iter().position(|&b| b == SiftBuild::Avx2) else {
        return;
    };
    println!("\none sift by build, interleaved per repeat: median us, and the median ratio to the AVX2 build's time in the same repeat");
    let head: Vec<String> = builds.iter().map(|b| format!("{b:?}")).collect();
    println!(
        "{:<18} {:<8} {}",
        "signal",
        "rule",
        head.iter().map(|h| format!("{h:>20}")).collect::<String>()
    );
    for (name, x) in signals {
        for (rule, stop) in [
            ("rilling", StopRule::default()),
            ("sd:0.1", StopRule::Sd(0.1)),
        ] {
            let cfg = SiftConfig {
                stop,
                max_sifts: 1,
                ..Default::default()
            };
            let mut scratch = SiftScratch::new(x.len());
            let mut h = x.to_vec();
            let mut times = vec![Vec::with_capacity(repeats); builds.len()];
            for r in 0..=repeats {
                for (i, &b) in builds.iter().enumerate() {
                    h.copy_from_slice(x);
                    let t = Instant::now();
                    black_box(sift_built(b, &mut h, &cfg, &mut scratch));
                    // The first round warms the caches and is not counted.
                    if r > 0 {
                        times[i].push(t.elapsed().as_secs_f64() * 1e6);
                    }
                }
            }
            let median = |mut v: Vec<f64>| {
                v.sort_by(f64::total_cmp);
                v[v.len() / 2]
            };
            let cells: String = (0..builds.len())
                .map(|i| {
                    let ratio = median(
                        times[i]
                            .iter()
                            .zip(&times[reference])
                            .map(|(t, r)| t / r)
                            .collect(),
                    );
                    format!(
                        "{:>20}",
                        format!("{:.1} ({:.3})", median(times[i].clone()), ratio)
                    )
                })
                .collect();
            println!("{:<18} {:<8} {}", name, rule, cells);
        }
    }
}
