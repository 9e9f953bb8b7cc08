//! Bearing-defect judgement: per channel and speed band, the healthy score of each defect
//! family's envelope lines ([`crate::dsp::bearing`]), learned with the 2X baseline over the same
//! windows; a family whose score rises above it names the defect.
//!
//! A window reaches the alert level when a family's score exceeds
//! max(baseline mean + max(sd_factor x SD, rise_db), min_score_db): it rose against this rig's
//! own healthy envelope, and two of its lines stand clear of the SES floor. Danger when the rise
//! is twice that. Without a learned baseline only `absolute_db` judges (a family that far above
//! the floor is a defect whatever the baseline: a bearing damaged before monitoring began). M of
//! N, latching and clearing follow the tracker's settings. When several families exceed, the
//! one that exceeds most leads; the alert lists every family's lines against the baseline.
//!
//! A family over its threshold says the bearing changed; which part is a second question, and
//! a window names a part only when its evidence separates it:
//! - the window is impulsive: its raw kurtosis or its band's spectral kurtosis stands above the
//!   healthy band's (by `sd_factor` SDs and at least [`IMPULSE_RISE`]; without a learned band,
//!   above [`KURTOSIS_ABS`] or [`BAND_SK_ABS`]). A localised defect strikes; lines at defect
//!   orders without impacts are modulation, which a worn or a rolling element's defect also
//!   makes, so they do not say where;
//! - the leading family exceeds its threshold by at least `separation_db`, and by that much
//!   more than any other family;
//! - it is not the cage alone: a rolling element carries its defect round at the cage rate, so
//!   cage lines alone do not tell a cage from a rolling element.
//!
//! Otherwise the alert says "bearing defect, part unclear" with the lines seen. An alert names a
//! part when the windows of its M of N that named one all named the same.
//!
//! On a housing sensor, impacts alone also reach the alert level, part unclear: no family over
//! its threshold, but the raw kurtosis [`IMPACT_RISE`] (and `sd_factor` SDs) above the learned
//! band's, in M of N windows (a damaged race whose lines the envelope does not resolve).

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::dsp::bearing::{BearingGeometry, BearingReading, Defect};
use crate::ranges::KeyError;

/// The `[bearing]` rules.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BearingRules {
    /// Run the bearing analysis and judge it.
    pub enabled: bool,
    /// Least rise of a family's score over its healthy mean to count, dB.
    pub rise_db: f64,
    /// Rise in units of the learned SD of the family's score.
    pub sd_factor: f64,
    /// Least score (a family's second-strongest line over the SES floor) to name a defect, dB.
    pub min_score_db: f64,
    /// A score this high is a defect without a learned band (a speed or load never learned, or
    /// a bearing damaged before monitoring began); 0: never, dB.
    pub absolute_db: f64,
    /// The leading family's margin over its threshold must exceed every other family's by
    /// this much for a window to name the part, dB.
    pub separation_db: f64,
    /// The bearing every channel sits on (default: the twin's 7200C, 8 balls of 4.76 mm on a
    /// 20 mm pitch at 15 deg; the CWRU rig's SKF 6205: balls = 9, ball_diameter_m = 0.00794,
    /// pitch_diameter_m = 0.03904, contact_angle_deg = 0): rolling elements.
    pub balls: u32,
    /// Rolling-element diameter, m.
    pub ball_diameter_m: f64,
    /// Pitch diameter, m.
    pub pitch_diameter_m: f64,
    /// Contact angle, degrees.
    pub contact_angle_deg: f64,
    /// Channels on another bearing: `[bearing.channels.<name>]` with the same four keys.
    pub channels: BTreeMap<String, BearingGeometry>,
}

impl Default for BearingRules {
    fn default() -> Self {
        let g = BearingGeometry::default();
        Self {
            enabled: true,
            rise_db: 6.0,
            sd_factor: 4.0,
            min_score_db: 10.0,
            absolute_db: 20.0,
            separation_db: 3.0,
            balls: g.balls,
            ball_diameter_m: g.ball_diameter_m,
            pitch_diameter_m: g.pitch_diameter_m,
            contact_angle_deg: g.contact_angle_deg,
            channels: BTreeMap::new(),
        }
    }
}

impl BearingRules {
    /// The bearing channel `ch` sits on.
    pub fn geometry_of(&self, ch: &str) -> BearingGeometry {
        self.channels
            .get(ch)
            .cloned()
            .unwrap_or_else(|| self.common())
    }

    /// The geometry of the `[bearing]` keys.
    fn common(&self) -> BearingGeometry {
        BearingGeometry {
            balls: self.balls,
            ball_diameter_m: self.ball_diameter_m,
            pitch_diameter_m: self.pitch_diameter_m,
            contact_angle_deg: self.contact_angle_deg,
        }
    }

    /// The first geometry no bearing has, its key under `bearing.` (or
    /// `bearing.channels.<ch>.`).
    pub fn validate(&self) -> Result<(), KeyError> {
        self.common().validate().map_err(|e| e.under("bearing"))?;
        for (ch, g) in &self.channels {
            g.validate()
                .map_err(|e| e.under(&format!("bearing.channels.{ch}")))?;
        }
        Ok(())
    }
}

/// Least rise of the raw kurtosis or the band's spectral kurtosis over the healthy band's
/// for a window to count as impulsive.
pub const IMPULSE_RISE: f64 = 0.5;

/// Least rise of the raw kurtosis over the learned band's for impacts alone to be a defect
/// (with no family over its threshold): a sustained rise that large is bearing damage whose
/// lines the envelope does not resolve.
pub const IMPACT_RISE: f64 = 1.0;

/// Without a learned band: a raw kurtosis above this is impulsive (3 for Gaussian noise).
pub const KURTOSIS_ABS: f64 = 3.5;

/// Without a learned band: a band spectral kurtosis above this is impulsive (0 for Gaussian
/// noise; the kurtogram's largest of its bands reads up to about 0.7 on healthy CWRU windows).
pub const BAND_SK_ABS: f64 = 1.0;

/// Healthy statistics of the families' scores in one band (Welford), in [`Defect::ALL`] order,
/// and of the impulsiveness (raw kurtosis, band spectral kurtosis).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct BearingStats {
    pub n: usize,
    pub learned: bool,
    pub mean_db: [f64; 4],
    pub m2_db: [f64; 4],
    /// Windows in the impulsiveness statistics (0 in a baseline written before they were kept).
    #[serde(default)]
    pub impulse_n: usize,
    #[serde(default)]
    pub impulse_mean: [f64; 2],
    #[serde(default)]
    pub impulse_m2: [f64; 2],
}

impl BearingStats {
    pub fn add(&mut self, scores: [f64; 4]) {
        self.n += 1;
        let k = self.n as f64;
        for (i, &s) in scores.iter().enumerate() {
            let d = s - self.mean_db[i];
            self.mean_db[i] += d / k;
            self.m2_db[i] += d * (s - self.mean_db[i]);
        }
    }

    /// Adds a window's scores and impulsiveness.
    pub fn add_reading(&mut self, r: &BearingReading) {
        self.add(scores(r));
        self.impulse_n += 1;
        let k = self.impulse_n as f64;
        for (i, v) in [r.kurtosis, r.band_kurtosis].into_iter().enumerate() {
            let d = v - self.impulse_mean[i];
            self.impulse_mean[i] += d / k;
            self.impulse_m2[i] += d * (v - self.impulse_mean[i]);
        }
    }

    /// Sample SD of the raw kurtosis (0) or the band spectral kurtosis (1).
    fn impulse_sd(&self, i: usize) -> f64 {
        if self.impulse_n < 2 {
            0.0
        } else {
            (self.impulse_m2[i].max(0.0) / (self.impulse_n - 1) as f64).sqrt()
        }
    }

    /// The raw kurtosis and band spectral kurtosis above which a window is impulsive.
    pub fn impulse_thresholds(&self, sd_factor: f64) -> Option<[f64; 2]> {
        (self.impulse_n >= 2).then(|| {
            [0, 1]
                .map(|i| self.impulse_mean[i] + (sd_factor * self.impulse_sd(i)).max(IMPULSE_RISE))
        })
    }

    /// Sample SD of family `i`'s score, dB.
    pub fn sd_db(&self, i: usize) -> f64 {
        if self.n < 2 {
            0.0
        } else {
            (self.m2_db[i].max(0.0) / (self.n - 1) as f64).sqrt()
        }
    }
}

/// The scores of a reading in [`Defect::ALL`] order.
pub fn scores(r: &BearingReading) -> [f64; 4] {
    Defect::ALL.map(|d| r.family(d).map_or(0.0, |f| f.score_db))
}

/// One window's bearing verdict on a channel.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BearingVerdict {
    /// The family that exceeds its threshold most, if any.
    pub defect: Option<Defect>,
    /// The part the window's evidence separates (see the module docs): `defect`, or None.
    pub named: Option<Defect>,
    /// Why a detected defect's part is unclear.
    pub unclear: Option<String>,
    /// The window's raw kurtosis or band spectral kurtosis is above the healthy band's.
    pub impulsive: bool,
    /// No family exceeds, but the raw kurtosis stands [`IMPACT_RISE`] (and `sd_factor` SDs)
    /// above the learned band's: impacts without defect lines (judged on housing sensors).
    pub impacts: bool,
    /// Its score minus its threshold, dB (negative: inside).
    pub margin_db: f64,
    /// Danger: the rise is twice the alert threshold's.
    pub danger: bool,
    /// Per family: (score, threshold) in dB, [`Defect::ALL`] order; threshold infinite when not
    /// judged.
    pub families: [(f64, f64); 4],
}

/// Judges a reading against the band's statistics (None: not learned).
pub fn judge(
    rules: &BearingRules,
    stats: Option<&BearingStats>,
    r: &BearingReading,
) -> BearingVerdict {
    let s = scores(r);
    let mut families = [(0.0, f64::INFINITY); 4];
    let mut best: Option<(Defect, f64, bool)> = None;
    for (i, d) in Defect::ALL.into_iter().enumerate() {
        let (threshold, rise_base) = match stats.filter(|b| b.learned) {
            Some(b) => {
                let t = (b.mean_db[i] + (rules.sd_factor * b.sd_db(i)).max(rules.rise_db))
                    .max(rules.min_score_db);
                (t, b.mean_db[i])
            }
            None if rules.absolute_db > 0.0 => (rules.absolute_db.max(rules.min_score_db), 0.0),
            None => (f64::INFINITY, 0.0),
        };
        families[i] = (s[i], threshold);
        let margin = s[i] - threshold;
        if margin > 0.0 && best.is_none_or(|b| margin > b.1) {
            let danger = s[i] - rise_base > 2.0 * (threshold - rise_base);
            best = Some((d, margin, danger));
        }
    }
    let margin_db = best.map_or_else(
        || {
            families
                .iter()
                .map(|(s, t)| s - t)
                .fold(f64::NEG_INFINITY, f64::max)
        },
        |b| b.1,
    );
    let learned = stats.filter(|b| b.learned);
    let limits = learned
        .and_then(|b| b.impulse_thresholds(rules.sd_factor))
        .unwrap_or([KURTOSIS_ABS, BAND_SK_ABS]);
    let impulsive = r.kurtosis > limits[0] || r.band_kurtosis > limits[1];
    // Impacts alone: the raw kurtosis well above the learned band's (the classic kurtosis
    // detector of bearing damage), whatever the envelope lines say.
    let impact_limit = learned
        .filter(|b| b.impulse_n >= 2)
        .map(|b| b.impulse_mean[0] + (rules.sd_factor * b.impulse_sd(0)).max(IMPACT_RISE));
    let impacts = best.is_none() && impact_limit.is_some_and(|l| r.kurtosis > l);
    let (named, unclear) = match best {
        None if impacts => (
            None,
            Some(format!(
                "impacts without defect lines: kurtosis {:.2} above the healthy band's limit {:.2}",
                r.kurtosis,
                impact_limit.unwrap_or(0.0)
            )),
        ),
        None => (None, None),
        Some((d, margin, _)) => {
            let runner = Defect::ALL
                .iter()
                .zip(&families)
                .filter(|(&x, _)| x != d)
                .map(|(&x, (s, t))| (x, s - t))
                .max_by(|a, b| a.1.total_cmp(&b.1));
            if !impulsive {
                (None, Some(format!("no impacts: kurtosis {:.2} (limit {:.2}) and band spectral kurtosis {:.2} (limit {:.2}) are as healthy, so the lines may be modulation rather than a localised defect", r.kurtosis, limits[0], r.band_kurtosis, limits[1])))
            } else if d == Defect::Cage {
                (None, Some("cage-rate lines alone: a rolling element's defect turns at the cage rate too".to_string()))
            } else if margin < rules.separation_db {
                (None, Some(format!("the {} lines exceed their threshold by only {margin:.1} dB (naming needs {:.1} dB)", d.name(), rules.separation_db)))
            } else if let Some((x, m)) = runner.filter(|r| margin - r.1 < rules.separation_db) {
                (None, Some(format!("{} lines within {:.1} dB of the {}'s ({:+.1} dB against {:+.1} dB over their thresholds)", x.name(), rules.separation_db, d.name(), m, margin)))
            } else {
                (Some(d), None)
            }
        }
    };
    BearingVerdict {
        defect: best.map(|b| b.0),
        named,
        unclear,
        impulsive,
        impacts,
        margin_db,
        danger: best.is_some_and(|b| b.2),
        families,
    }
}

/// The evidence lines of a verdict: each judged family's lines and score against its threshold.
pub fn evidence(
    r: &BearingReading,
    v: &BearingVerdict,
    stats: Option<&BearingStats>,
) -> Vec<String> {
    let mut out = vec![format!("envelope band {:.0}-{:.0} Hz (spectral kurtosis {:.2}), kurtosis {:.2}, crest factor {:.2}, cage comb {:.1} dB{}", r.band_lo_hz, r.band_hi_hz, r.band_kurtosis, r.kurtosis, r.crest, r.comb_db, if v.impulsive { ", impulsive" } else { "" })];
    for (i, f) in r.families.iter().enumerate() {
        let lines = f
            .lines
            .iter()
            .map(|l| {
                let shared = if l.shared { " (shared)" } else { "" };
                format!(
                    "{} {:.1} Hz {:.1} dB{shared}",
                    l.label, l.freq_hz, l.level_db
                )
            })
            .collect::<Vec<_>>()
            .join(", ");
        let base = stats
            .filter(|b| b.learned)
            .map_or("no baseline".to_string(), |b| {
                format!("baseline {:.1} +- {:.1} dB", b.mean_db[i], b.sd_db(i))
            });
        let (score, t) = v.families[i];
        out.push(format!(
            "{}: score {score:.1} dB (threshold {}; {base}): {lines}",
            f.defect.name(),
            if t.is_finite() {
                format!("{t:.1} dB")
            } else {
                "none".into()
            }
        ));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dsp::bearing::FamilyReading;

    fn reading(s: [f64; 4]) -> BearingReading {
        BearingReading {
            band_lo_hz: 1000.0,
            band_hi_hz: 2000.0,
            band_kurtosis: 0.1,
            kurtosis: 3.0,
            crest: 3.5,
            comb_db: 4.0,
            families: Defect::ALL
                .iter()
                .zip(s)
                .map(|(&defect, score_db)| FamilyReading {
                    defect,
                    score_db,
                    lines: vec![],
                })
                .collect(),
            ses: vec![],
            ses_df_hz: 0.25,
        }
    }

    #[test]
    fn welford_matches_the_two_pass_statistics() {
        let xs = [
            [3.0, 4.0, 1.0, 0.0],
            [5.0, 2.0, 1.5, 0.5],
            [4.0, 3.0, 0.5, 0.2],
            [6.5, 3.5, 1.0, 0.1],
        ];
        let mut st = BearingStats::default();
        for x in xs {
            st.add(x);
        }
        for i in 0..4 {
            let v: Vec<f64> = xs.iter().map(|x| x[i]).collect();
            let m = v.iter().sum::<f64>() / 4.0;
            let sd = (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / 3.0).sqrt();
            assert!((st.mean_db[i] - m).abs() < 1e-12 && (st.sd_db(i) - sd).abs() < 1e-12);
        }
    }

    #[test]
    fn a_family_that_rises_past_its_threshold_is_named() {
        let rules = BearingRules::default();
        let mut st = BearingStats::default();
        for k in 0..8 {
            st.add([4.0 + 0.1 * k as f64, 3.0, 2.0, 1.0]);
        }
        st.learned = true;
        // Inside: 4.35 + max(4 SD, 6) < 10 dB floor, so 9.9 is not a defect.
        assert_eq!(
            judge(&rules, Some(&st), &reading([9.9, 3.0, 2.0, 1.0])).defect,
            None
        );
        let v = judge(&rules, Some(&st), &reading([12.0, 3.0, 15.0, 1.0]));
        assert_eq!(v.defect, Some(Defect::RollingElement), "{v:?}");
        assert!(!v.danger);
        assert!(judge(&rules, Some(&st), &reading([4.0, 3.0, 30.0, 1.0])).danger);
        // Not learned: no verdict with absolute_db off.
        let off = BearingRules {
            absolute_db: 0.0,
            ..rules.clone()
        };
        assert_eq!(
            judge(&off, None, &reading([40.0, 3.0, 2.0, 1.0])).defect,
            None
        );
        let abs = BearingRules {
            absolute_db: 25.0,
            ..rules
        };
        assert_eq!(
            judge(&abs, None, &reading([40.0, 3.0, 2.0, 1.0])).defect,
            Some(Defect::OuterRace)
        );
        let e = evidence(
            &reading([40.0, 3.0, 2.0, 1.0]),
            &judge(&abs, None, &reading([40.0, 3.0, 2.0, 1.0])),
            None,
        );
        assert!(
            e[1].contains("outer race: score 40.0 dB (threshold 25.0 dB; no baseline)"),
            "{e:?}"
        );
    }

    fn impulsive(mut r: BearingReading) -> BearingReading {
        r.kurtosis = 6.0;
        r
    }

    /// A part is named only when the window is impulsive, the leading family stands clear of
    /// its threshold and of every other family, and it is not the cage alone.
    #[test]
    fn a_part_is_named_only_when_the_evidence_separates_it() {
        let rules = BearingRules::default();
        let mut st = BearingStats::default();
        for k in 0..8 {
            let mut r = reading([4.0 + 0.1 * k as f64, 3.0, 2.0, 1.0]);
            r.kurtosis = 3.0 + 0.01 * k as f64;
            st.add_reading(&r);
        }
        st.learned = true;
        // Thresholds: 10 dB (the floor) for every family.
        let named = |s: [f64; 4], imp: bool| {
            let r = reading(s);
            let v = judge(&rules, Some(&st), &if imp { impulsive(r) } else { r });
            (v.defect, v.named, v.unclear.is_some())
        };
        let outer = Some(Defect::OuterRace);
        assert_eq!(named([20.0, 3.0, 2.0, 1.0], true), (outer, outer, false));
        // The same lines without impacts: detected, the part unclear.
        assert_eq!(named([20.0, 3.0, 2.0, 1.0], false), (outer, None, true));
        // Barely over its threshold, or with another family as high: unclear.
        assert_eq!(named([11.0, 3.0, 2.0, 1.0], true), (outer, None, true));
        assert_eq!(named([20.0, 18.5, 2.0, 1.0], true), (outer, None, true));
        // Cage lines alone never name the cage.
        let cage = Some(Defect::Cage);
        assert_eq!(named([4.0, 3.0, 2.0, 25.0], true), (cage, None, true));
        // Impacts without lines: kurtosis 1.0 over the healthy 3.0 and no family over.
        let mut r = reading([4.0, 3.0, 2.0, 1.0]);
        r.kurtosis = 4.5;
        let v = judge(&rules, Some(&st), &r);
        assert!(
            v.impacts && v.defect.is_none() && v.unclear.is_some(),
            "{v:?}"
        );
        r.kurtosis = 3.5;
        assert!(!judge(&rules, Some(&st), &r).impacts);
        // Without a learned band the impulsiveness limits are absolute.
        let v = judge(&rules, None, &impulsive(reading([30.0, 3.0, 2.0, 1.0])));
        assert_eq!((v.defect, v.named), (outer, outer));
        let v = judge(&rules, None, &reading([30.0, 3.0, 2.0, 1.0]));
        assert_eq!((v.defect, v.named), (outer, None));
    }
}
