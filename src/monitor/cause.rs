//! The cause behind a raised 1X or 2X change: crack, coupling misalignment or unbalance,
//! ranked, each with the readings it rests on. Pure: the last few windows of every channel of
//! the rig and their band's baseline in, the ranking out.
//!
//! What separates the three physically, on the vectors against the keyphasor:
//! - **Misalignment** grows or shrinks the coupling's own reaction forces, whose direction is
//!   fixed by the coupling's geometry: the healthy 2X and 3X (mostly the misalignment's on a
//!   rig that has one) are scaled, phases kept, on every channel alike, and the 1X is left
//!   alone. The same scaling is the misalignment's breathing the rig had before the change,
//!   so every hypothesis allows it: per window, one real scale of the 2X and one of the 3X,
//!   common to all channels (each harmonic breathes on its own).
//! - **Unbalance** adds an own 1X change per channel; the 2X and 3X keep their baseline
//!   (but for that scaling).
//! - **A breathing crack** adds its own 2X, and with it its own 3X and 1X (which may still be
//!   below what a few windows resolve), at phases set by where the crack lies against the
//!   keyphasor and gravity, not the coupling: a 2X change off the baseline 2X's line, on
//!   every channel. Its four forms (own 2X; with 3X; with 1X; with both) make the crack family.
//! - The own changes persist from a change point inside the windows, which is fitted.
//!
//! Each hypothesis' misfit is a chi-squared of the residual vectors against the band's learned
//! one-window scatter of that order, widened by a model error proportional to the change the
//! hypothesis posits (`model_rel`; a misalignment need not leave the 1X exactly as it was).
//! The shares are Bayesian information criterion weights, exp(-(chi2 + p ln N) / 2)
//! normalised (p parameters, N readings; the crack family's forms summed): about each cause's
//! posterior probability with equal priors, which prefers the simpler cause unless the data
//! need the other, so a misalignment's growth is not called a crack on a few windows' noise.
//! - **A bearing defect** on a housing sensor (accelerometer, velocity pickup) moves that
//!   sensor's 1X-3X too: its impacts pass the contact's nonlinearity and ring the housing,
//!   which a 2X read off the housing cannot tell from the shaft's own. Offered where a housing
//!   channel's bearing analysis saw a defect or impacts in the windows ([`ChannelChange::bearing`]):
//!   own changes of the crack's four forms on those channels only, the others unchanged. Where
//!   every changed channel is such a channel the two fit alike, and the observed defect ranks
//!   first (ties go to it): a crack is only called on evidence the bearing cannot explain, a
//!   shaft probe's or a clean housing sensor's own 2X.
//!
//! Other causes of a 2X change (rubs, looseness, a misalignment that changes its kind) are not
//! modelled: they rank as a crack, and the evidence lines let an engineer question that.

use serde::{Deserialize, Serialize};

use super::Vector;

/// A cause of a 1X or 2X vector change.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Cause {
    Crack,
    Misalignment,
    Unbalance,
    Bearing,
}

impl Cause {
    pub const ALL: [Cause; 4] = [
        Cause::Crack,
        Cause::Misalignment,
        Cause::Unbalance,
        Cause::Bearing,
    ];

    /// The rotor's own changes (what the twin's cause study simulates).
    pub const ROTOR: [Cause; 3] = [Cause::Crack, Cause::Misalignment, Cause::Unbalance];

    pub fn name(self) -> &'static str {
        match self {
            Cause::Crack => "crack",
            Cause::Misalignment => "misalignment",
            Cause::Unbalance => "unbalance",
            Cause::Bearing => "bearing",
        }
    }

    /// The code in the iceoryx2 payload: 0 none, then [`Cause::ALL`] from 1.
    pub fn code(c: Option<Cause>) -> u8 {
        c.and_then(|c| Cause::ALL.iter().position(|&x| x == c))
            .map_or(0, |i| i as u8 + 1)
    }

    /// The cause of a payload code (`Err(code)` for an unknown one).
    pub fn from_code(code: u8) -> Result<Option<Cause>, u8> {
        match code {
            0 => Ok(None),
            k => Cause::ALL.get(k as usize - 1).map(|&c| Some(c)).ok_or(k),
        }
    }
}

/// One cause of a ranking: its share of the evidence (the shares sum to 1) and what it rests on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RankedCause {
    pub cause: Cause,
    /// NaN (null in JSON) when not known: an alert read from the iceoryx2 payload.
    #[serde(deserialize_with = "null_is_nan")]
    pub share: f64,
    /// The hypothesis' misfit, chi-squared, and its degrees of freedom.
    #[serde(deserialize_with = "null_is_nan")]
    pub chi2: f64,
    pub dof: usize,
    pub evidence: String,
}

/// serde_json writes NaN as null: read it back as NaN.
fn null_is_nan<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// A channel's band baseline of the 1X, 2X and 3X, their one-window scatter covariances
/// [re re, re im, im im], and the recent windows' 1X-3X (oldest first; every channel of a
/// ranking has the same windows).
#[derive(Debug, Clone, PartialEq)]
pub struct ChannelChange {
    pub channel: String,
    pub baseline: [Vector; 3],
    pub cov: [[f64; 3]; 3],
    pub windows: Vec<[Vector; 3]>,
    /// A housing sensor whose bearing analysis saw a defect or impacts in these windows: what
    /// it saw.
    pub bearing: Option<String>,
}

/// Least scatter of an order, relative to its baseline amplitude (what the analysis resolves),
/// so that a band learned from identical windows still has a finite chi-squared.
const FLOOR_REL: f64 = 0.005;

/// The weight (inverse covariance) of order h of channel `c`, widened isotropically by
/// `extra` (the expected |error|^2 of a model error, split over both components): (a, b, c)
/// of [[a, b], [b, c]]^-1 times its determinant, and the determinant.
fn weight(c: &ChannelChange, h: usize, extra: f64) -> ([f64; 3], f64) {
    let floor = (FLOOR_REL * c.baseline[h].norm()).powi(2) + 1e-300;
    let add = 0.5 * (extra + floor);
    let [a, b, d] = c.cov[h];
    let (a, d) = (a + add, d + add);
    ([d, -b, a], a * d - b * b)
}

/// u^T W v for order h of channel `c`.
fn form(u: Vector, v: Vector, c: &ChannelChange, h: usize, extra: f64) -> f64 {
    let ([p, q, r], det) = weight(c, h, extra);
    (p * u.re * v.re + q * (u.re * v.im + u.im * v.re) + r * u.im * v.im) / det
}

fn ratio(v: Vector, b: Vector) -> String {
    if b.norm() > 0.0 {
        let r = v / b;
        format!(
            "{:.0} % at {:+.0} deg",
            100.0 * r.norm(),
            r.im.atan2(r.re).to_degrees()
        )
    } else {
        "from zero".into()
    }
}

/// One hypothesis fitted: the scale of the 2X and 3X per window (1 + s_k[h - 1] scales order
/// h: the misalignment's growth and breathing, each harmonic's own), the persistent own change
/// per channel and order from window `from` on, and the misfit.
struct Fit {
    s: Vec<[f64; 2]>,
    own: Vec<[Vector; 3]>,
    from: usize,
    chi2: f64,
}

/// Fits "order h (2X, 3X) of window k is the baseline's scaled by 1 + s_k[h - 1] on every
/// channel (the misalignment's growth and breathing), plus a persistent own change of the
/// orders `own_orders` (0-based) per channel from window `from` on" by alternating weighted
/// least squares (the problem is linear; a few passes reach its minimum), and its chi-squared
/// with the model error `e2` times the size of the change each part posits.
fn fit_from(
    chans: &[ChannelChange],
    own_orders: &[usize],
    on: &[bool],
    from: usize,
    e2: f64,
) -> Fit {
    let k = chans[0].windows.len();
    let zero = Vector::new(0.0, 0.0);
    let mut own = vec![[zero; 3]; chans.len()];
    let mut s = vec![[0.0; 2]; k];
    let passes = if own_orders.is_empty() { 1 } else { 16 };
    for _ in 0..passes {
        for (j, sj) in s.iter_mut().enumerate() {
            let on = if j >= from { 1.0 } else { 0.0 };
            for h in 1..3 {
                let (mut num, mut den) = (0.0, 0.0);
                for (c, d) in chans.iter().zip(&own) {
                    num += form(
                        c.baseline[h],
                        c.windows[j][h] - c.baseline[h] - on * d[h],
                        c,
                        h,
                        0.0,
                    );
                    den += form(c.baseline[h], c.baseline[h], c, h, 0.0);
                }
                sj[h - 1] = if den > 0.0 { num / den } else { 0.0 };
            }
        }
        for ((c, d), _) in chans.iter().zip(own.iter_mut()).zip(on).filter(|(_, &m)| m) {
            for &h in own_orders {
                d[h] = (from..k)
                    .map(|j| {
                        c.windows[j][h]
                            - c.baseline[h]
                            - if h == 0 { 0.0 } else { s[j][h - 1] } * c.baseline[h]
                    })
                    .sum::<Vector>()
                    / (k - from) as f64;
            }
        }
    }
    // The misalignment's change is its mean 2X scale: its model error on the 1X follows that,
    // not each window's breathing.
    let mean_s = s.iter().map(|x| x[0]).sum::<f64>() / k as f64;
    let mut chi2 = 0.0;
    for (c, d) in chans.iter().zip(&own) {
        // An own 1X change of relative size r moves the 2X and 3X by e r of theirs (the 1X
        // amplitude changes the bearings' working point).
        let r1 = if c.baseline[0].norm() > 0.0 {
            d[0].norm() / c.baseline[0].norm()
        } else {
            0.0
        };
        for (j, sj) in s.iter().enumerate() {
            let on = if j >= from { 1.0 } else { 0.0 };
            for h in 0..3 {
                let scaled = if h == 0 { 0.0 } else { sj[h - 1] };
                let r = c.windows[j][h] - c.baseline[h] - scaled * c.baseline[h] - on * d[h];
                let size = if h == 0 {
                    mean_s * mean_s
                } else {
                    scaled * scaled + on * r1 * r1
                };
                chi2 += form(r, r, c, h, e2 * size * c.baseline[h].norm_sqr());
            }
        }
    }
    Fit { s, own, from, chi2 }
}

/// [`fit_from`] with the own change's first window fitted too (a step inside the windows); own
/// changes on the channels `on` marks.
fn fit(chans: &[ChannelChange], own_orders: &[usize], on: &[bool], e2: f64) -> Fit {
    let k = chans[0].windows.len();
    let starts = if own_orders.is_empty() { 0..1 } else { 0..k };
    starts
        .map(|from| fit_from(chans, own_orders, on, from, e2))
        .min_by(|a, b| a.chi2.total_cmp(&b.chi2))
        .expect("at least one window")
}

type Form = (Fit, usize, Vec<usize>);

/// The form of least information criterion among `forms` (BIC chi2 + p ln N).
fn best_form(forms: &[Form], ln_n: f64) -> Option<&Form> {
    let bic = |f: &Form| f.0.chi2 + f.1 as f64 * ln_n;
    forms.iter().min_by(|a, b| bic(a).total_cmp(&bic(b)))
}

/// The ranking of the causes of the change `chans` show, most likely first (see the module
/// docs); empty without a channel or a window, or when the channels' windows differ in number.
/// `model_rel` is the model error relative to the change each cause posits.
pub fn rank(chans: &[ChannelChange], model_rel: f64) -> Vec<RankedCause> {
    let k = chans.first().map_or(0, |c| c.windows.len());
    if k == 0 || chans.iter().any(|c| c.windows.len() != k) {
        return vec![];
    }
    let n = chans.len();
    let e2 = model_rel * model_rel;
    let readings = 6 * n * k;
    let ln_n = (readings as f64).ln();
    // The own change's first window is a parameter too, when there is a choice.
    let step = usize::from(k > 1);
    let bic = |f: &Fit, p: usize| f.chi2 + p as f64 * ln_n;
    // A crack's own change always has a 2X; its 1X and 3X may be below what the windows
    // resolve yet: each form is a model of the crack family, and the family's weight is theirs
    // summed (model averaging), its evidence the best form's.
    // Parameters: the 2X and 3X scales of every window, the own changes, their first window.
    let all = vec![true; n];
    let flagged: Vec<bool> = chans.iter().map(|c| c.bearing.is_some()).collect();
    let n_flagged = flagged.iter().filter(|&&f| f).count();
    let params =
        |own: &[usize], m: usize| 2 * k + 2 * m * own.len() + if own.is_empty() { 0 } else { step };
    let fitted = |own: &[usize]| (fit(chans, own, &all, e2), params(own, n), own.to_vec());
    const FORMS: [&[usize]; 4] = [&[1], &[1, 2], &[0, 1], &[0, 1, 2]];
    let crack_forms: Vec<Form> = FORMS.iter().map(|o| fitted(o)).collect();
    // The bearing's forms: the crack's, on the flagged channels only (the same fits, computed
    // the same way, where every channel is flagged).
    let bearing_forms: Vec<Form> = if n_flagged == 0 {
        vec![]
    } else if n_flagged == n {
        FORMS.iter().map(|o| fitted(o)).collect()
    } else {
        FORMS
            .iter()
            .map(|o| {
                (
                    fit(chans, o, &flagged, e2),
                    params(o, n_flagged),
                    o.to_vec(),
                )
            })
            .collect()
    };
    let (mis, unb) = (fitted(&[]), fitted(&[0]));
    let (crack, crack_p, crack_orders) = best_form(&crack_forms, ln_n).expect("four forms");
    let best = crack_forms
        .iter()
        .chain(&bearing_forms)
        .chain([&mis, &unb])
        .map(|(f, p, _)| bic(f, *p))
        .fold(f64::INFINITY, f64::min);
    let weight = |f: &Fit, p: usize| (-0.5 * (bic(f, p) - best)).exp();
    let family = |forms: &[Form]| forms.iter().map(|(f, p, _)| weight(f, *p)).sum::<f64>();
    let w = [
        family(&crack_forms),
        weight(&mis.0, mis.1),
        weight(&unb.0, unb.1),
        family(&bearing_forms),
    ];
    let total: f64 = w.iter().sum();
    let dof = [readings - *crack_p, readings - mis.1, readings - unb.1];
    let (mis, unb) = (&mis.0, &unb.0);
    let own = |f: &Fit, h: usize| {
        chans
            .iter()
            .zip(&f.own)
            .map(|(c, d)| format!("{} {}", c.channel, ratio(d[h], c.baseline[h])))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let scale = |f: &Fit| {
        let (lo, hi) =
            f.s.iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), x| {
                    (l.min(x[0]), h.max(x[0]))
                });
        if k == 1 {
            format!("{:.2}", 1.0 + lo)
        } else {
            format!("{:.2} to {:.2}", 1.0 + lo, 1.0 + hi)
        }
    };
    let mut evidence = vec![
        format!(
            "crack: an own 2X{}{} persisting over the last {} of {k} window(s): 2X {}, 3X {}, 1X {} of the baseline's, over the 2X scaled by {} (chi2 {:.1} for {} degrees of freedom; a scaled misalignment alone misfits by {:.1}, an own 1X change by {:.1})",
            if crack_orders.contains(&2) { " and 3X" } else { "" },
            if crack_orders.contains(&0) { " and 1X" } else { "" },
            k - crack.from,
            own(crack, 1),
            own(crack, 2),
            own(crack, 0),
            scale(crack),
            crack.chi2,
            dof[0],
            mis.chi2,
            unb.chi2
        ),
        format!("misalignment: the 2X of every channel scaled by {} with its phase kept, the 3X likewise by its own scale, the 1X unchanged: chi2 {:.1} for {} degrees of freedom", scale(mis), mis.chi2, dof[1]),
        format!("unbalance: an own 1X change ({}), the 2X and 3X unchanged but for their scaling (2X {}): chi2 {:.1} for {} degrees of freedom", own(unb, 0), scale(unb), unb.chi2, dof[2]),
    ];
    let mut fits = vec![(crack.chi2, dof[0]), (mis.chi2, dof[1]), (unb.chi2, dof[2])];
    if let Some((b, bp, _)) = best_form(&bearing_forms, ln_n) {
        let seen: Vec<&str> = chans.iter().filter_map(|c| c.bearing.as_deref()).collect();
        let clean: Vec<&str> = chans
            .iter()
            .filter(|c| c.bearing.is_none())
            .map(|c| c.channel.as_str())
            .collect();
        let rest = if clean.is_empty() {
            "every channel of the change is a housing sensor with bearing evidence, where a crack's 2X and the bearing's cannot be told apart, so the observed defect ranks first".to_string()
        } else {
            format!("{} left without an own change", clean.join(", "))
        };
        evidence.push(format!("bearing: the changes on the housing sensors whose bearing analysis saw a defect or impacts ({}), {rest}: chi2 {:.1} for {} degrees of freedom", seen.join("; "), b.chi2, readings - *bp));
        fits.push((b.chi2, readings - *bp));
    }
    let mut out: Vec<RankedCause> = Cause::ALL
        .iter()
        .zip(fits)
        .zip(evidence)
        .zip(w)
        .map(|(((&cause, (chi2, dof)), evidence), w)| RankedCause {
            cause,
            share: w / total,
            chi2,
            dof,
            evidence,
        })
        .collect();
    // Ties go to the bearing: its defect is observed, a crack only inferred.
    out.sort_by(|a, b| {
        b.share
            .total_cmp(&a.share)
            .then((b.cause == Cause::Bearing).cmp(&(a.cause == Cause::Bearing)))
    });
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two channels whose baseline 1X, 2X, 3X are fixed, three windows each changed by `d`
    /// (per channel, per order), the 2X and 3X breathing by +-20 % from window to window.
    fn rig(d: [[Vector; 3]; 2]) -> Vec<ChannelChange> {
        let b = [
            [
                Vector::new(10.0, 0.0),
                Vector::new(1.0, 0.5),
                Vector::new(0.3, -0.1),
            ],
            [
                Vector::new(0.0, 10.0),
                Vector::new(-0.5, 1.0),
                Vector::new(0.1, 0.3),
            ],
        ];
        (0..2)
            .map(|c| ChannelChange {
                channel: ["x", "y"][c].into(),
                baseline: b[c],
                cov: std::array::from_fn(|h| {
                    let sd = 0.02 * b[c][h].norm();
                    [sd * sd / 2.0, 0.0, sd * sd / 2.0]
                }),
                windows: [0.2, -0.2, 0.1]
                    .iter()
                    .map(|&m| {
                        std::array::from_fn(|h| {
                            b[c][h] * if h == 0 { 1.0 } else { 1.0 + m } + d[c][h]
                        })
                    })
                    .collect(),
                bearing: None,
            })
            .collect()
    }

    /// A crack's own change on both channels: the 2X turned 80 deg from the baseline's, the 3X
    /// and 1X changed too (no common scaling).
    fn own_crack_change() -> [[Vector; 3]; 2] {
        let base = rig([[Vector::new(0.0, 0.0); 3]; 2]);
        let turn = |c: usize, h: usize, k: f64, deg: f64| {
            k * base[c].baseline[h] * Vector::from_polar(1.0, deg.to_radians())
        };
        std::array::from_fn(|c| {
            [
                turn(c, 0, 0.1, 0.0),
                turn(c, 1, 0.3, 80.0),
                turn(c, 2, 0.3, 150.0),
            ]
        })
    }

    fn first(r: &[RankedCause]) -> Cause {
        r[0].cause
    }

    #[test]
    fn a_scaled_misalignment_ranks_first_and_the_shares_sum_to_one() {
        let base = rig([[Vector::new(0.0, 0.0); 3]; 2]);
        let d: [[Vector; 3]; 2] = std::array::from_fn(|c| {
            std::array::from_fn(|h| {
                if h == 0 {
                    Vector::new(0.0, 0.0)
                } else {
                    0.3 * base[c].baseline[h]
                }
            })
        });
        let r = rank(&rig(d), 0.1);
        assert_eq!(first(&r), Cause::Misalignment, "{r:?}");
        assert!((r.iter().map(|x| x.share).sum::<f64>() - 1.0).abs() < 1e-12);
        assert!(
            r[0].evidence.contains("scaled by 1.10 to 1.50"),
            "{}",
            r[0].evidence
        );
    }

    /// A crack's change on two channels: ranked a crack; with a bearing defect seen on one of
    /// them, still a crack (the other channel's own 2X is what the bearing cannot explain);
    /// with one seen on both, the bearing (the two fit alike, and the defect is observed).
    #[test]
    fn a_change_on_housing_sensors_with_a_bearing_defect_is_the_bearings() {
        let mut chans = rig(own_crack_change());
        assert_eq!(first(&rank(&chans, 0.1)), Cause::Crack);
        assert!(rank(&chans, 0.1).iter().all(|c| c.cause != Cause::Bearing));
        chans[0].bearing = Some("x's bearing analysis: outer race".into());
        let r = rank(&chans, 0.1);
        assert_eq!(first(&r), Cause::Crack, "{r:?}");
        assert!(r
            .iter()
            .any(|c| c.cause == Cause::Bearing
                && c.evidence.contains("y left without an own change")));
        chans[1].bearing = Some("y's bearing analysis: outer race".into());
        let r = rank(&chans, 0.1);
        assert_eq!(first(&r), Cause::Bearing, "{r:?}");
        let share = |c: Cause| r.iter().find(|x| x.cause == c).unwrap().share;
        assert_eq!(share(Cause::Bearing), share(Cause::Crack));
        assert!((r.iter().map(|x| x.share).sum::<f64>() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn a_1x_change_alone_is_unbalance() {
        let z = Vector::new(0.0, 0.0);
        let r = rank(
            &rig([
                [Vector::new(2.0, 3.0), z, z],
                [Vector::new(-3.0, 2.0), z, z],
            ]),
            0.1,
        );
        assert_eq!(first(&r), Cause::Unbalance, "{r:?}");
        assert!(
            r[0].evidence.contains("x 36 % at +56 deg"),
            "{}",
            r[0].evidence
        );
    }

    #[test]
    fn a_change_at_its_own_phase_is_a_crack_and_an_anti_parallel_2x_is_told_by_the_3x() {
        let base = rig([[Vector::new(0.0, 0.0); 3]; 2]);
        let turn = |c: usize, h: usize, k: f64, deg: f64| {
            k * base[c].baseline[h] * Vector::from_polar(1.0, deg.to_radians())
        };
        assert_eq!(first(&rank(&rig(own_crack_change()), 0.1)), Cause::Crack);
        // The 2X straight against the baseline's (s < 0 fits it), the 3X not: still a crack.
        let d = std::array::from_fn(|c| {
            [
                turn(c, 0, 0.1, 0.0),
                turn(c, 1, 0.4, 180.0),
                turn(c, 2, 0.4, 83.0),
            ]
        });
        assert_eq!(first(&rank(&rig(d), 0.1)), Cause::Crack);
        // Without the 3X and 1X evidence the same 2X is a shrinking misalignment.
        let d = std::array::from_fn(|c| {
            [
                Vector::new(0.0, 0.0),
                turn(c, 1, 0.4, 180.0),
                turn(c, 2, 0.4, 180.0),
            ]
        });
        assert_eq!(first(&rank(&rig(d), 0.1)), Cause::Misalignment);
        assert!(rank(&[], 0.1).is_empty());
        let mut none = rig([[Vector::new(0.0, 0.0); 3]; 2]);
        none[1].windows.pop();
        assert!(
            rank(&none, 0.1).is_empty(),
            "channels with different windows are not ranked"
        );
    }

    #[test]
    fn payload_codes_round_trip() {
        for c in [
            None,
            Some(Cause::Crack),
            Some(Cause::Misalignment),
            Some(Cause::Unbalance),
        ] {
            assert_eq!(Cause::from_code(Cause::code(c)), Ok(c));
        }
        assert_eq!(Cause::from_code(9), Err(9));
    }
}
