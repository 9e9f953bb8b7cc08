//! Rotor-band selection: which IMFs carry the rotor's own motion.
//!
//! The paper picks IMF7 or IMF8 by eye. A single IMF does not hold the whole 2X (1X and 2X are
//! an octave apart, and EMD modes are about an octave wide), so the rotor band is a run of
//! adjacent IMFs: the IMF with the most energy in the rotor's band (0.5X to 4.5X by default) and
//! its neighbours while most of their energy lies in that band and they hold a few per cent of
//! it. Their sum is analysed, and every IMF's figures and the reason for its choice are
//! reported.
//!
//! What is steady window to window at steady speed is the band sum and its readings. The IMF
//! indices themselves can shift: how EMD splits two tones an octave apart between adjacent modes
//! depends on their relative phase, so 1X may sit mostly in one IMF in one window and in its
//! neighbour in the next. The run of adjacent IMFs follows the energy, and hysteresis on the
//! previous window's choice keeps a neighbour near a threshold from flickering.

/// Rotor band in orders of the running speed, and how much of an IMF must lie in it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SelectConfig {
    /// Lower band edge in orders (default 0.5X).
    pub lo_order: f64,
    /// Upper band edge in orders (default 4.5X).
    pub hi_order: f64,
    /// Least fraction of a neighbour IMF's energy in the band for it to join (default 0.5).
    pub min_fraction: f64,
    /// Least share of all in-band energy a neighbour must hold to join (default 0.02): one
    /// that holds less cannot change the readings, and leaving it out keeps the choice steady.
    pub min_share: f64,
}

impl Default for SelectConfig {
    fn default() -> Self {
        SelectConfig {
            lo_order: 0.5,
            hi_order: 4.5,
            min_fraction: 0.5,
            min_share: 0.02,
        }
    }
}

/// What the selection saw in one IMF.
#[derive(Debug, Clone, PartialEq)]
pub struct ImfBand {
    /// IMF index from 0 (IMF1 is index 0).
    pub index: usize,
    /// Frequency of the IMF's largest spectral line, Hz.
    pub peak_hz: f64,
    /// Fraction of the IMF's energy inside the rotor band.
    pub in_band_fraction: f64,
    /// Share of all in-band energy (over all IMFs) that this IMF holds.
    pub band_energy_share: f64,
    pub chosen: bool,
    pub reason: BandReason,
}

/// Why an IMF was or was not chosen; its text (`Display`) is what the reports print. A value,
/// not a string, so a worker's selection allocates nothing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum BandReason {
    /// The IMF with the most rotor-band energy (`pct` % of its energy in `lo_hz..hi_hz`).
    Seed {
        pct: f64,
        lo_hz: f64,
        hi_hz: f64,
        peak_hz: f64,
    },
    /// A neighbour that joined, holding at least `min_fraction` in band.
    Adjacent {
        pct: f64,
        lo_hz: f64,
        hi_hz: f64,
        min_fraction: f64,
    },
    /// In band, but under `min_share` of the rotor-band energy.
    UnderShare { pct: f64, min_share: f64 },
    /// In band, but not next to the chosen run.
    NotAdjacent { pct: f64 },
    /// Mostly outside the band.
    OutOfBand {
        pct: f64,
        lo_hz: f64,
        hi_hz: f64,
        peak_hz: f64,
    },
}

impl std::fmt::Display for BandReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match *self {
            BandReason::Seed { pct, lo_hz, hi_hz, peak_hz } => write!(f, "most rotor-band energy; {pct:.0}% of its energy in {lo_hz:.1}-{hi_hz:.1} Hz, peak {peak_hz:.1} Hz"),
            BandReason::Adjacent { pct, lo_hz, hi_hz, min_fraction } => write!(f, "adjacent, {pct:.0}% of its energy in {lo_hz:.1}-{hi_hz:.1} Hz (>= {:.0}%)", 100.0 * min_fraction),
            BandReason::UnderShare { pct, min_share } => write!(f, "{pct:.0}% in band but under {:.0}% of the rotor-band energy", 100.0 * min_share),
            BandReason::NotAdjacent { pct } => write!(f, "{pct:.0}% in band but not adjacent to the chosen run"),
            BandReason::OutOfBand { pct, lo_hz, hi_hz, peak_hz } => write!(f, "only {pct:.0}% of its energy in {lo_hz:.1}-{hi_hz:.1} Hz, peak {peak_hz:.1} Hz"),
        }
    }
}

/// The rotor band: chosen IMF indices (ascending, adjacent) and per-IMF evidence.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct BandSelection {
    pub band_hz: (f64, f64),
    pub chosen: Vec<usize>,
    pub imfs: Vec<ImfBand>,
}

/// The buffers of [`select_rotor_band_into`]: the FFT planner and an IMF's spectrum.
pub struct SelectScratch {
    planner: rustfft::FftPlanner<f64>,
    fft: Vec<rustfft::num_complex::Complex<f64>>,
    fft_scratch: Vec<rustfft::num_complex::Complex<f64>>,
    power: Vec<f64>,
    /// Per IMF: (peak Hz, in-band fraction, in-band energy).
    stats: Vec<(f64, f64, f64)>,
}

impl Default for SelectScratch {
    fn default() -> Self {
        SelectScratch {
            planner: rustfft::FftPlanner::new(),
            fft: Vec::new(),
            fft_scratch: Vec::new(),
            power: Vec::new(),
            stats: Vec::new(),
        }
    }
}

/// Choose the rotor band of `imfs` at running speed `speed_hz` (see the module docs).
///
/// `previous` is the last window's choice on the same channel, if any: an IMF it holds stays
/// while it keeps 0.8 of `min_fraction` and half of `min_share`, while a new one needs the full
/// thresholds. That hysteresis keeps a neighbour near a threshold from flickering in and out.
pub fn select_rotor_band(
    imfs: &[Vec<f64>],
    rate_hz: f64,
    speed_hz: f64,
    cfg: &SelectConfig,
    previous: Option<&[usize]>,
) -> BandSelection {
    let mut out = BandSelection::default();
    select_rotor_band_into(
        imfs,
        rate_hz,
        speed_hz,
        cfg,
        previous,
        &mut SelectScratch::default(),
        &mut out,
    );
    out
}

/// [`select_rotor_band`] into `out` with the buffers of `scratch` (both reused: nothing is
/// allocated once they have grown).
pub fn select_rotor_band_into(
    imfs: &[Vec<f64>],
    rate_hz: f64,
    speed_hz: f64,
    cfg: &SelectConfig,
    previous: Option<&[usize]>,
    scratch: &mut SelectScratch,
    out: &mut BandSelection,
) {
    let (lo, hi) = (cfg.lo_order * speed_hz, cfg.hi_order * speed_hz);
    let SelectScratch {
        planner,
        fft,
        fft_scratch,
        power,
        stats,
    } = scratch;
    stats.clear();
    for m in imfs {
        power_spectrum_into(m, planner, fft, fft_scratch, power);
        let p = &power[..];
        let df = rate_hz / m.len() as f64;
        let total: f64 = p.iter().sum();
        let inside: f64 = p
            .iter()
            .enumerate()
            .filter(|(k, _)| (lo..=hi).contains(&(*k as f64 * df)))
            .map(|(_, v)| v)
            .sum();
        let peak = (1..p.len())
            .max_by(|&a, &b| p[a].total_cmp(&p[b]))
            .unwrap_or(0) as f64
            * df;
        stats.push((peak, if total > 0.0 { inside / total } else { 0.0 }, inside));
    }
    let all_inside: f64 = stats.iter().map(|s| s.2).sum();
    let chosen = &mut out.chosen;
    chosen.clear();
    if let Some(seed) = (0..imfs.len())
        .max_by(|&a, &b| stats[a].2.total_cmp(&stats[b].2))
        .filter(|_| all_inside > 0.0)
    {
        let joins = |k: usize| {
            let held = previous.is_some_and(|p| p.contains(&k));
            let (f, sh) = if held {
                (0.8 * cfg.min_fraction, 0.5 * cfg.min_share)
            } else {
                (cfg.min_fraction, cfg.min_share)
            };
            stats[k].1 >= f && stats[k].2 >= sh * all_inside
        };
        let mut i = seed;
        while i > 0 && joins(i - 1) {
            i -= 1;
        }
        let mut j = seed;
        while j + 1 < imfs.len() && joins(j + 1) {
            j += 1;
        }
        chosen.extend(i..=j);
    }
    let seed = chosen
        .iter()
        .copied()
        .max_by(|&a, &b| stats[a].2.total_cmp(&stats[b].2));
    out.imfs.clear();
    out.imfs.extend(
        stats
            .iter()
            .enumerate()
            .map(|(i, &(peak_hz, frac, inside))| {
                let is = chosen.contains(&i);
                let pct = 100.0 * frac;
                let reason = if Some(i) == seed {
                    BandReason::Seed {
                        pct,
                        lo_hz: lo,
                        hi_hz: hi,
                        peak_hz,
                    }
                } else if is {
                    BandReason::Adjacent {
                        pct,
                        lo_hz: lo,
                        hi_hz: hi,
                        min_fraction: cfg.min_fraction,
                    }
                } else if frac >= cfg.min_fraction && inside < cfg.min_share * all_inside {
                    BandReason::UnderShare {
                        pct,
                        min_share: cfg.min_share,
                    }
                } else if frac >= cfg.min_fraction {
                    BandReason::NotAdjacent { pct }
                } else {
                    BandReason::OutOfBand {
                        pct,
                        lo_hz: lo,
                        hi_hz: hi,
                        peak_hz,
                    }
                };
                ImfBand {
                    index: i,
                    peak_hz,
                    in_band_fraction: frac,
                    band_energy_share: if all_inside > 0.0 {
                        inside / all_inside
                    } else {
                        0.0
                    },
                    chosen: is,
                    reason,
                }
            }),
    );
    out.band_hz = (lo, hi);
}

/// [`super::stats::power_spectrum`] into `out`, planning with `planner` and transforming in `fft`.
fn power_spectrum_into(
    x: &[f64],
    planner: &mut rustfft::FftPlanner<f64>,
    fft: &mut Vec<rustfft::num_complex::Complex<f64>>,
    scratch: &mut Vec<rustfft::num_complex::Complex<f64>>,
    out: &mut Vec<f64>,
) {
    let n = x.len();
    let m = super::stats::mean(x);
    fft.clear();
    fft.extend(
        x.iter()
            .map(|&v| rustfft::num_complex::Complex::new(v - m, 0.0)),
    );
    let plan = planner.plan_fft_forward(n);
    scratch.resize(
        plan.get_inplace_scratch_len(),
        rustfft::num_complex::Complex::new(0.0, 0.0),
    );
    plan.process_with_scratch(fft, scratch);
    out.clear();
    out.extend(fft[..n / 2 + 1].iter().map(|c| c.norm_sqr()));
}

/// Indices of the IMFs whose power-spectrum peak lies in `[lo_hz, hi_hz]` (the simple rule the
/// peer comparison uses).
pub fn imfs_peaking_in(imfs: &[Vec<f64>], rate_hz: f64, lo_hz: f64, hi_hz: f64) -> Vec<usize> {
    imfs.iter()
        .enumerate()
        .filter(|(_, m)| {
            let f = super::stats::peak_frequency_hz(m, rate_hz);
            f >= lo_hz && f <= hi_hz
        })
        .map(|(i, _)| i)
        .collect()
}

/// Sum of the selected IMFs.
pub fn sum_of(imfs: &[Vec<f64>], chosen: &[usize], len: usize) -> Vec<f64> {
    let mut out = Vec::new();
    sum_into(imfs, chosen, len, &mut out);
    out
}

/// [`sum_of`] into `out` (its buffer reused).
pub fn sum_into(imfs: &[Vec<f64>], chosen: &[usize], len: usize, out: &mut Vec<f64>) {
    out.clear();
    out.resize(len, 0.0);
    for &i in chosen {
        for (o, v) in out.iter_mut().zip(&imfs[i]) {
            *o += v;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dsp::ceemdan::{CeemdanConfig, CeemdanPlan};
    use crate::dsp::cwt::Morlet;
    use crate::dsp::emd::{SiftConfig, StopRule};
    use crate::dsp::orders::{cwt_orders, Ridge};
    use crate::dsp::stats::correlation;
    use crate::dsp::synth::{rotor_window, RotorWindowSpec};
    use rustfft::FftPlanner;

    #[test]
    fn rotor_band_reads_2x_within_5_percent_over_seeds_and_speeds() {
        // Known rotor component (1X..4X), bearing bursts, resonance and noise, 20 seeds at each
        // of 1000, 2000 and 3000 rpm. SD 0.1 keeps the suite fast; the band and readings hold
        // for the Rilling rule too (checked in the peer test on the window).
        let cfg = CeemdanConfig {
            threads: 2,
            sift: SiftConfig {
                stop: StopRule::Sd(0.1),
                ..Default::default()
            },
            ..Default::default()
        };
        let plan = CeemdanPlan::new(32768, cfg).unwrap();
        let mut planner = FftPlanner::new();
        let mut worst = (0.0f64, 1.0f64);
        for rpm in [1000.0, 2000.0, 3000.0] {
            let spec = RotorWindowSpec {
                speed_hz: rpm / 60.0,
                ..Default::default()
            };
            let mut chosen_sets: Vec<Vec<usize>> = Vec::new();
            let mut readings = Vec::new();
            for seed in 0..20 {
                let w = rotor_window(&spec, 500 + seed);
                let d = plan.decompose(&w.signal).unwrap();
                let sel = select_rotor_band(
                    &d.imfs,
                    w.rate_hz,
                    w.speed_hz,
                    &SelectConfig::default(),
                    chosen_sets.last().map(|c| &c[..]),
                );
                let band = sum_of(&d.imfs, &sel.chosen, w.signal.len());
                let corr = correlation(&band, &w.rotor);
                let orders = cwt_orders(
                    &band,
                    w.rate_hz,
                    w.speed_hz,
                    4,
                    Morlet::default(),
                    Ridge::Mean,
                    &mut planner,
                );
                let err2 = (orders[1].amplitude / w.orders[1] - 1.0).abs();
                assert!(
                    err2 < 0.05,
                    "{rpm} rpm seed {seed}: 2X {} vs {}; band {:?}",
                    orders[1].amplitude,
                    w.orders[1],
                    sel.chosen
                );
                assert!(
                    corr >= 0.95,
                    "{rpm} rpm seed {seed}: band-sum correlation {corr}"
                );
                worst = (worst.0.max(err2), worst.1.min(corr));
                chosen_sets.push(sel.chosen.clone());
                readings.push(orders[1].amplitude);
            }
            // Steady window to window: the band's 2X reading stays within 5 % of its median.
            let mut sorted = readings.clone();
            sorted.sort_by(f64::total_cmp);
            let median = sorted[10];
            let spread = readings
                .iter()
                .map(|r| (r / median - 1.0).abs())
                .fold(0.0, f64::max);
            let same = chosen_sets
                .iter()
                .map(|a| chosen_sets.iter().filter(|b| *b == a).count())
                .max()
                .unwrap();
            eprintln!("{rpm} rpm: 2X spread {:.2}% about the median; the most common IMF set in {same} of 20 windows", 100.0 * spread);
            assert!(spread < 0.05, "{rpm} rpm: 2X readings {readings:?}");
        }
        eprintln!(
            "worst 2X error {:.2}%, worst correlation {:.4}",
            100.0 * worst.0,
            worst.1
        );
    }

    #[test]
    fn selection_reports_its_reasons() {
        let n = 8192;
        let fs = 1024.0;
        let tone = |f: f64| {
            (0..n)
                .map(|i| (std::f64::consts::TAU * f * i as f64 / fs).sin())
                .collect::<Vec<_>>()
        };
        let imfs = vec![tone(300.0), tone(60.0), tone(20.0), tone(3.0)];
        let sel = select_rotor_band(&imfs, fs, 20.0, &SelectConfig::default(), None);
        assert_eq!(sel.chosen, vec![1, 2]);
        let reason = |k: usize| sel.imfs[k].reason.to_string();
        assert!(reason(1).contains("adjacent") || reason(1).contains("most"));
        assert!(reason(0).starts_with("only 0%"));
        assert!(!sel.imfs[3].chosen);
        assert!((sel.band_hz.0 - 10.0).abs() < 1e-12 && (sel.band_hz.1 - 90.0).abs() < 1e-12);
    }
}
