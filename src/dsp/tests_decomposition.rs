//! Behavioural tests of the decompositions as a whole: completeness as a property, the dyadic
//! filter bank on white noise under every stop rule, and tone separation.

use proptest::prelude::*;

use super::ceemdan::{CeemdanConfig, CeemdanPlan, Formulation};
use super::emd::{emd, Decomposition, SiftConfig, StopRule};
use super::stats::{correlation, mean_frequency_hz};
use super::synth::white_noise;

const RULES: [StopRule; 4] = [
    StopRule::RILLING,
    StopRule::SNumber(4),
    StopRule::Sd(0.1),
    StopRule::Fixed(10),
];

fn rebuild_error(x: &[f64], d: &Decomposition) -> f64 {
    let scale = x.iter().fold(1.0f64, |a, v| a.max(v.abs()));
    (0..x.len())
        .map(|j| (d.imfs.iter().map(|m| m[j]).sum::<f64>() + d.residue[j] - x[j]).abs())
        .fold(0.0, f64::max)
        / scale
}

/// Random signals and structured ones: plateaus (quantised values), steps, spikes, tones.
fn signal() -> impl Strategy<Value = Vec<f64>> {
    let random = prop::collection::vec(-1e3..1e3f64, 16..400);
    let structured =
        (16usize..400, 0.01..1.0f64, 0u8..4, any::<u64>()).prop_map(|(n, w, kind, seed)| {
            let noise = white_noise(n, seed);
            (0..n)
                .map(|i| {
                    let t = i as f64;
                    match kind {
                        0 => ((t * w).sin() * 3.0).round(), // plateaus
                        1 => (if i < n / 2 { 1.0 } else { -2.0 }) + 0.01 * noise[i], // a step
                        2 => {
                            if i % 37 == 0 {
                                50.0
                            } else {
                                noise[i]
                            }
                        } // spikes
                        _ => (t * w).sin() + 0.3 * (t * w * 7.3).sin() + 1e-3 * t, // tones and trend
                    }
                })
                .collect()
        });
    prop_oneof![random, structured].prop_filter("not constant", |x| x.iter().any(|&v| v != x[0]))
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 96, ..ProptestConfig::default() })]

    #[test]
    fn emd_is_complete(x in signal(), rule in 0usize..4) {
        let d = emd(&x, &SiftConfig { stop: RULES[rule], ..Default::default() }, None).unwrap();
        prop_assert!(rebuild_error(&x, &d) < 1e-12);
    }

    #[test]
    fn ceemdan_is_complete(x in signal(), rule in 0usize..4, improved in any::<bool>(), max_imfs in prop::option::of(1usize..5)) {
        let formulation = if improved { Formulation::Iceemdan } else { Formulation::Ceemdan };
        let cfg = CeemdanConfig { formulation, ensemble: 4, sift: SiftConfig { stop: RULES[rule], ..Default::default() }, max_imfs, ..Default::default() };
        let d = CeemdanPlan::new(x.len(), cfg).unwrap().decompose(&x).unwrap();
        prop_assert!(rebuild_error(&x, &d) < 1e-12);
        if let Some(k) = max_imfs { prop_assert!(d.count() <= k); }
    }
}

/// Mean frequency of IMF k averaged over realisations, for the first `k` IMFs.
fn mean_freqs(decs: &[Decomposition], k: usize) -> Vec<f64> {
    (0..k)
        .map(|i| {
            decs.iter()
                .map(|d| mean_frequency_hz(&d.imfs[i], 1.0))
                .sum::<f64>()
                / decs.len() as f64
        })
        .collect()
}

fn assert_ratios(label: &str, f: &[f64], range: std::ops::RangeInclusive<f64>) {
    for w in f.windows(2) {
        let ratio = w[0] / w[1];
        assert!(
            range.contains(&ratio),
            "{label}: mean frequencies {f:?}, ratio {ratio:.2} outside {range:?}"
        );
    }
}

fn assert_dyadic(label: &str, f: &[f64]) {
    assert_ratios(label, f, 1.6..=2.6);
}

#[test]
fn white_noise_emd_is_a_dyadic_filter_bank_under_every_rule() {
    // Flandrin, Rilling and Goncalves (2004); Wu and Huang (2004): successive IMFs of white
    // noise halve their mean frequency. IMFs 2..6 (IMF 1 holds the whole upper band).
    for rule in RULES {
        let decs: Vec<_> = (0..12)
            .map(|s| {
                emd(
                    &white_noise(8192, 100 + s),
                    &SiftConfig {
                        stop: rule,
                        ..Default::default()
                    },
                    Some(7),
                )
                .unwrap()
            })
            .collect();
        let f = mean_freqs(&decs, 6);
        assert_dyadic(&format!("EMD {rule}"), &f[1..]);
    }
}

#[test]
fn white_noise_ceemdan_is_a_dyadic_filter_bank_under_every_rule() {
    for rule in RULES {
        for formulation in [Formulation::Ceemdan, Formulation::Iceemdan] {
            let cfg = CeemdanConfig {
                formulation,
                ensemble: 20,
                sift: SiftConfig {
                    stop: rule,
                    ..Default::default()
                },
                max_imfs: Some(7),
                threads: 2,
                ..Default::default()
            };
            let plan = CeemdanPlan::new(8192, cfg).unwrap();
            let decs: Vec<_> = (0..3)
                .map(|s| plan.decompose(&white_noise(8192, 200 + s)).unwrap())
                .collect();
            let f = mean_freqs(&decs, 6);
            let label = format!("{formulation:?} {rule}");
            match formulation {
                Formulation::Iceemdan => assert_dyadic(&label, &f[1..]),
                // Torres' CEEMDAN re-adds the just-removed noise band at every stage, which
                // narrows its upper modes (ratios about 1.5-1.8 here): the spurious-mode
                // behaviour that Colominas et al. (2014) removed. Still an ordered filter bank.
                Formulation::Ceemdan => assert_ratios(&label, &f[1..], 1.4..=2.6),
            }
        }
    }
}

#[test]
fn tones_and_trend_land_in_their_own_imfs() {
    let n = 8192;
    let fast: Vec<f64> = (0..n).map(|i| (i as f64 * 0.6).sin()).collect();
    let slow: Vec<f64> = (0..n).map(|i| 0.7 * (i as f64 * 0.045).sin()).collect();
    let trend: Vec<f64> = (0..n).map(|i| 5e-4 * i as f64).collect();
    let x: Vec<f64> = (0..n).map(|i| fast[i] + slow[i] + trend[i]).collect();
    for rule in RULES {
        for formulation in [Formulation::Ceemdan, Formulation::Iceemdan] {
            let cfg = CeemdanConfig {
                formulation,
                ensemble: 100,
                sift: SiftConfig {
                    stop: rule,
                    ..Default::default()
                },
                threads: 2,
                ..Default::default()
            };
            let d = CeemdanPlan::new(n, cfg).unwrap().decompose(&x).unwrap();
            let best = |t: &[f64]| {
                (0..d.count())
                    .max_by(|&a, &b| {
                        correlation(&d.imfs[a], t).total_cmp(&correlation(&d.imfs[b], t))
                    })
                    .unwrap()
            };
            let (i_fast, i_slow) = (best(&fast), best(&slow));
            let label = format!("{formulation:?} {rule}");
            // Torres' CEEMDAN leaves more noise in its modes than the improved form (measured
            // 0.988-0.996 here against >= 0.994 for iCEEMDAN): it is held to 0.98.
            let min = if formulation == Formulation::Iceemdan {
                0.99
            } else {
                0.98
            };
            assert!(i_fast < i_slow, "{label}: tones out of order");
            assert!(
                correlation(&d.imfs[i_fast], &fast) >= min,
                "{label}: fast tone {}",
                correlation(&d.imfs[i_fast], &fast)
            );
            assert!(
                correlation(&d.imfs[i_slow], &slow) >= min,
                "{label}: slow tone {}",
                correlation(&d.imfs[i_slow], &slow)
            );
            // The trend is what lies below the slow tone.
            let mut rest = d.residue.clone();
            for m in &d.imfs[i_slow + 1..] {
                rest.iter_mut().zip(m).for_each(|(r, v)| *r += v);
            }
            assert!(
                correlation(&rest, &trend) >= min,
                "{label}: trend {}",
                correlation(&rest, &trend)
            );
        }
    }
}
