//! The sequential 2X rule: a model of the healthy 2X vector's slow variation, and evidence for
//! a permanent change accumulated over windows. Pure; the tracker drives it.
//!
//! A coupling misalignment's 2X breathes: its amplitude swings slowly (the twin's by 30 % over
//! 20 s), so the healthy 2X vector wanders far along one line and a one-window rule has to
//! accept that whole line. That line hides a small crack's 2X. Its swing is predictable,
//! though. The rule fits an autoregressive model to the band's learned 2X series,
//!
//!   z_k = c + a_1 z_(k-1) + ... + a_p z_(k-p) + e_k,
//!
//! with real coefficients shared by the vector's two components and a complex intercept (a
//! sampled sinusoid about a mean obeys this exactly for p = 2). The order p (0 to
//! `seq_max_order`) is chosen by BIC, with the residuals read no finer than the floor. A
//! permanent change d of the 2X vector shows in every innovation after it as (1 - sum a) d,
//! while the breathing is predicted away. Each window's innovation is whitened by the learned
//! innovation covariance: the leave-one-out (PRESS) residuals of the fit, so the estimate is
//! out-of-sample, floored at `seq_rel_sd` of the baseline 2X and a share of the channel's least
//! radius. A multivariate CUSUM (Crosier 1988) then sums the whitened innovations:
//!
//!   C = |S + g|,  S = 0 if C <= k, else (S + g)(1 - k / C),
//!
//! and raises when |S| exceeds h. Each g is first clipped to length `clip` (winsorised): an
//! impact or rub that lifts one window's 2X, and the two predictions it then spoils, add at
//! most clip - k each and in changing directions, while a permanent change adds up window after
//! window. A shift of the innovations by delta SD raises in about h / (min(delta, clip) - k)
//! windows. Under Gaussian innovations the in-control average run length of
//! k = 1 in two dimensions grows about 6x per unit of h (simulated: 1.1e3 windows at h = 4,
//! 6.8e3 at 5, 4.2e4 at 6), so the default h = 10 is of the order of 1e7 windows (years of 4 s
//! windows) per channel. Real innovations have heavier tails; the false-alarm rate measured
//! on the twin's healthy hours is in the README ("Smaller cracks: the sequential rule").

use std::collections::VecDeque;

use serde::{Deserialize, Serialize};

use super::Vector;

/// The learned model of a band's healthy 2X series.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ArModel {
    /// a_1..a_p (empty: the 2X is its mean plus white innovations).
    pub coef: Vec<f64>,
    /// c, [re, im], m.
    pub intercept: [f64; 2],
    /// The model's mean c / (1 - sum a), [re, im], m (the learned mean when the sum is 1).
    pub mean: [f64; 2],
    /// Innovation covariance after the floor, [xx, xy, yy], m^2.
    pub cov: [f64; 3],
    /// Windows the fit used (each with p consecutive ones before it).
    pub rows: usize,
}

impl ArModel {
    pub fn order(&self) -> usize {
        self.coef.len()
    }

    /// 1 - sum a: the share of a permanent change that every later innovation carries.
    pub fn step_gain(&self) -> f64 {
        1.0 - self.coef.iter().sum::<f64>()
    }

    pub fn mean(&self) -> Vector {
        Vector::new(self.mean[0], self.mean[1])
    }

    /// The one-step prediction from `past` (newest first, at least p of them).
    pub fn predict(&self, past: impl Iterator<Item = Vector>) -> Vector {
        let c = Vector::new(self.intercept[0], self.intercept[1]);
        c + self
            .coef
            .iter()
            .zip(past)
            .map(|(&a, z)| z * a)
            .sum::<Vector>()
    }

    /// Principal SDs of the innovations (major, minor), m, and the major axis' angle, degrees.
    pub fn innovation_axes(&self) -> (f64, f64, f64) {
        let (l1, l2, ang) = eig2(self.cov);
        (l1.max(0.0).sqrt(), l2.max(0.0).sqrt(), ang.to_degrees())
    }

    /// The innovation `e` in units of its SD along the covariance's axes (whitened).
    pub fn whiten(&self, e: Vector) -> [f64; 2] {
        let (s1, s2, ang) = self.innovation_axes();
        let u = Vector::from_polar(1.0, ang.to_radians());
        let along = e * u.conj();
        [
            along.re / s1.max(f64::MIN_POSITIVE),
            along.im / s2.max(f64::MIN_POSITIVE),
        ]
    }
}

/// Fits the model to `series` (window sequence number, 2X vector), oldest first; rows use only
/// windows whose p predecessors are the consecutive windows before them. Returns `None` when
/// no order has enough rows (more rows than parameters, at least 4). `floor_sd` is the least
/// innovation SD, m, per component.
pub fn fit(series: &[(u64, Vector)], max_order: usize, floor_sd: f64) -> Option<ArModel> {
    let floor2 = floor_sd * floor_sd;
    let mut best: Option<(f64, ArModel)> = None;
    for p in 0..=max_order {
        let Some((model, rss, n)) = fit_order(series, p, floor2) else {
            continue;
        };
        // BIC over the 2n scalar residuals, read no finer than the floor; p + 2 parameters.
        let m = 2.0 * n as f64;
        let bic = m * (rss / m).max(floor2).ln() + (p + 2) as f64 * m.ln();
        if best.as_ref().is_none_or(|(b, _)| bic < *b) {
            best = Some((bic, model));
        }
    }
    best.map(|(_, m)| m)
}

/// Least squares at order p: the model, the PRESS residuals' sum of squares and the rows.
fn fit_order(series: &[(u64, Vector)], p: usize, floor2: f64) -> Option<(ArModel, f64, usize)> {
    use nalgebra::{DMatrix, DVector};
    let rows: Vec<usize> = (p..series.len())
        .filter(|&k| (1..=p).all(|i| series[k - i].0 + i as u64 == series[k].0))
        .collect();
    let n = rows.len();
    let params = p + 2;
    if n < 4 || 2 * n <= params + 1 {
        return None;
    }
    // Two rows per window (re, im); columns a_1..a_p, c_re, c_im.
    let mut a = DMatrix::<f64>::zeros(2 * n, params);
    let mut y = DVector::<f64>::zeros(2 * n);
    for (r, &k) in rows.iter().enumerate() {
        for part in 0..2 {
            let get = |v: Vector| if part == 0 { v.re } else { v.im };
            let row = 2 * r + part;
            for i in 1..=p {
                a[(row, i - 1)] = get(series[k - i].1);
            }
            a[(row, p + part)] = 1.0;
            y[row] = get(series[k].1);
        }
    }
    let ata = a.transpose() * &a;
    let inv = ata.try_inverse()?;
    let x = &inv * a.transpose() * &y;
    // PRESS residuals e_i / (1 - h_ii): each window's error when the fit leaves it out.
    let mut press = Vec::with_capacity(n);
    for r in 0..n {
        let mut e = [0.0; 2];
        for (part, ep) in e.iter_mut().enumerate() {
            let row = 2 * r + part;
            let ar = a.row(row);
            let h = (ar * &inv * ar.transpose())[(0, 0)];
            let res = y[row] - (ar * &x)[(0, 0)];
            *ep = res / (1.0 - h).max(1e-3);
        }
        press.push(e);
    }
    let dof = n as f64;
    let (mut xx, mut xy, mut yy) = (0.0, 0.0, 0.0);
    for e in &press {
        xx += e[0] * e[0];
        xy += e[0] * e[1];
        yy += e[1] * e[1];
    }
    let rss = xx + yy;
    let cov = floor_cov([xx / dof, xy / dof, yy / dof], floor2);
    let coef: Vec<f64> = (0..p).map(|i| x[i]).collect();
    let intercept = [x[p], x[p + 1]];
    let gain = 1.0 - coef.iter().sum::<f64>();
    let mean = if gain.abs() > 1e-6 {
        [intercept[0] / gain, intercept[1] / gain]
    } else {
        let m = rows.iter().map(|&k| series[k].1).sum::<Vector>() / n as f64;
        [m.re, m.im]
    };
    Some((
        ArModel {
            coef,
            intercept,
            mean,
            cov,
            rows: n,
        },
        rss,
        n,
    ))
}

/// Eigenvalues (larger first) and the first one's axis angle (rad) of the symmetric 2 x 2
/// matrix [[xx, xy], [xy, yy]], in closed form.
fn eig2([a, b, d]: [f64; 3]) -> (f64, f64, f64) {
    let mid = 0.5 * (a + d);
    let half = (0.25 * (a - d) * (a - d) + b * b).sqrt();
    (mid + half, mid - half, 0.5 * (2.0 * b).atan2(a - d))
}

/// The covariance with each principal variance raised to at least `floor2`.
fn floor_cov(c: [f64; 3], floor2: f64) -> [f64; 3] {
    let (l1, l2, ang) = eig2(c);
    let (l1, l2) = (l1.max(floor2), l2.max(floor2));
    let (cs, sn) = (ang.cos(), ang.sin());
    [
        l1 * cs * cs + l2 * sn * sn,
        (l1 - l2) * cs * sn,
        l1 * sn * sn + l2 * cs * cs,
    ]
}

/// One channel's running state of the rule.
#[derive(Debug, Clone, Default)]
pub struct SeqState {
    /// The band the state belongs to.
    pub band: Option<i64>,
    /// Recent judged windows of the band (sequence number, 2X), newest last.
    history: VecDeque<(u64, Vector)>,
    /// The CUSUM vector, in innovation SDs.
    s: [f64; 2],
}

/// What the rule read in one window.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SeqReading {
    /// The 2X vector the model predicted, m.
    pub predicted: Vector,
    /// z - predicted, m.
    pub innovation: Vector,
    /// |innovation| in SDs (whitened).
    pub innovation_sd: f64,
    /// |S| after the window.
    pub statistic: f64,
    /// The permanent change of the 2X vector the innovation implies, innovation / (1 - sum a),
    /// m (None when the model cannot see a permanent change: sum a near 1).
    pub implied_change: Option<Vector>,
}

impl SeqState {
    /// Steps the rule with window `seq`'s 2X `z` of `band`. Returns the reading when the
    /// window could be judged (p consecutive windows before it); a window of another band
    /// starts the state afresh.
    pub fn step(
        &mut self,
        model: &ArModel,
        band: i64,
        seq: u64,
        z: Vector,
        k: f64,
        clip: f64,
    ) -> Option<SeqReading> {
        if self.band != Some(band) {
            *self = SeqState {
                band: Some(band),
                ..Default::default()
            };
        }
        let p = model.order();
        // A gap breaks the prediction: only consecutive windows feed it.
        if self
            .history
            .back()
            .is_some_and(|&(last, _)| last + 1 != seq)
        {
            self.history.clear();
        }
        let ready = self.history.len() >= p;
        let reading = ready.then(|| {
            let predicted = model.predict(self.history.iter().rev().map(|h| h.1));
            let innovation = z - predicted;
            let g = model.whiten(innovation);
            let len = (g[0] * g[0] + g[1] * g[1]).sqrt();
            let scale = if len > clip { clip / len } else { 1.0 };
            let t = [self.s[0] + g[0] * scale, self.s[1] + g[1] * scale];
            let c = (t[0] * t[0] + t[1] * t[1]).sqrt();
            self.s = if c <= k {
                [0.0, 0.0]
            } else {
                [t[0] * (1.0 - k / c), t[1] * (1.0 - k / c)]
            };
            let gain = model.step_gain();
            SeqReading {
                predicted,
                innovation,
                innovation_sd: len,
                statistic: (self.s[0] * self.s[0] + self.s[1] * self.s[1]).sqrt(),
                implied_change: (gain.abs() > 0.05).then(|| innovation / gain),
            }
        });
        self.history.push_back((seq, z));
        while self.history.len() > p.max(1) {
            self.history.pop_front();
        }
        reading
    }

    /// Starts the state of `band` with the windows before the first one to judge (oldest
    /// first).
    pub fn prime(&mut self, band: i64, past: &[(u64, Vector)]) {
        *self = SeqState {
            band: Some(band),
            history: past.iter().copied().collect(),
            ..Default::default()
        };
    }

    /// A window of the band that is not judged (bad data, no 2X line): the prediction restarts
    /// after it; the evidence so far is kept.
    pub fn gap(&mut self) {
        self.history.clear();
    }

    /// Forgets the evidence (after a reset).
    pub fn clear(&mut self) {
        self.s = [0.0, 0.0];
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dsp::rng::Rng;

    /// A breathing 2X: mean, a sinusoid of period `period` windows along `dir`, noise `sd`.
    fn breathing(n: usize, period: f64, sd: f64, seed: u64) -> Vec<(u64, Vector)> {
        let mut rng = Rng::new(seed);
        let (mean, dir) = (Vector::new(1e-6, 0.5e-6), Vector::from_polar(1.0, 0.7));
        (0..n)
            .map(|k| {
                (
                    k as u64,
                    mean + dir * (0.3e-6 * (std::f64::consts::TAU * k as f64 / period + 0.4).sin())
                        + Vector::new(rng.gaussian() * sd, rng.gaussian() * sd),
                )
            })
            .collect()
    }

    #[test]
    fn a_sampled_sinusoid_is_fitted_as_order_two_with_its_frequency_and_mean() {
        let s = breathing(16, 5.0, 1e-10, 1);
        let m = fit(&s, 3, 1e-9).unwrap();
        assert_eq!(m.order(), 2, "{m:?}");
        // x_k = 2 cos(w) x_(k-1) - x_(k-2).
        assert!(
            (m.coef[0] - 2.0 * (std::f64::consts::TAU / 5.0).cos()).abs() < 1e-3,
            "{m:?}"
        );
        assert!((m.coef[1] + 1.0).abs() < 1e-3, "{m:?}");
        assert!(
            (m.mean() - Vector::new(1e-6, 0.5e-6)).norm() < 1e-9,
            "{m:?}"
        );
        // The floor holds: no innovation SD below it.
        let (s1, s2, _) = m.innovation_axes();
        assert!(s1 >= 1e-9 * 0.999 && s2 >= 1e-9 * 0.999, "{s1} {s2}");
    }

    #[test]
    fn white_scatter_is_fitted_as_order_zero_about_its_mean() {
        let mut rng = Rng::new(3);
        let s: Vec<(u64, Vector)> = (0..24)
            .map(|k| {
                (
                    k,
                    Vector::new(1e-6 + 2e-9 * rng.gaussian(), 2e-9 * rng.gaussian()),
                )
            })
            .collect();
        let m = fit(&s, 3, 1e-10).unwrap();
        assert_eq!(m.order(), 0, "{m:?}");
        let (s1, s2, _) = m.innovation_axes();
        assert!(s1 > 1e-9 && s1 < 4e-9 && s2 > 0.5e-9, "{s1} {s2}");
    }

    #[test]
    fn rows_need_consecutive_predecessors_and_too_few_give_no_model() {
        // Every other window missing: no row of order 1 or 2; order 0 still fits.
        let s: Vec<(u64, Vector)> = breathing(24, 5.0, 1e-9, 2)
            .into_iter()
            .filter(|(k, _)| k % 2 == 0)
            .collect();
        let m = fit(&s, 2, 1e-9).unwrap();
        assert_eq!(m.order(), 0);
        assert!(fit(&s[..3], 2, 1e-9).is_none());
    }

    /// Runs the rule over `s` after a fit on its first `learn` windows; the statistic per window.
    fn run(s: &[(u64, Vector)], learn: usize, k: f64) -> Vec<f64> {
        let m = fit(&s[..learn], 3, 2e-9).unwrap();
        let mut st = SeqState::default();
        for &(seq, z) in &s[learn - m.order()..learn] {
            st.step(&m, 2000, seq, z, k, 4.0);
        }
        s[learn..]
            .iter()
            .map(|&(seq, z)| st.step(&m, 2000, seq, z, k, 4.0).unwrap().statistic)
            .collect()
    }

    #[test]
    fn the_breathing_is_predicted_away_and_a_step_along_its_line_accumulates() {
        let mut s = breathing(200, 5.0, 1e-9, 4);
        let quiet = run(&s, 16, 1.0);
        assert!(
            quiet.iter().all(|&x| x < 8.0),
            "max {}",
            quiet.iter().cloned().fold(0.0, f64::max)
        );
        // A permanent change of 3 % of the mean 2X along the breathing line, a tenth of the swing.
        let step = Vector::from_polar(0.034e-6, 0.7);
        for v in &mut s[100..] {
            v.1 += step;
        }
        let st = run(&s, 16, 1.0);
        let first = st.iter().position(|&x| x > 8.0).map(|i| i + 16);
        assert!(first.is_some_and(|f| (100..104).contains(&f)), "{first:?}");
        // One window lifted far off (an impact) is not a permanent change.
        let mut s = breathing(200, 5.0, 1e-9, 4);
        s[100].1 += Vector::new(0.3e-6, 0.2e-6);
        let st = run(&s, 16, 1.0);
        assert!(
            st.iter().all(|&x| x < 8.0),
            "max {}",
            st.iter().cloned().fold(0.0, f64::max)
        );
        // The one-window rule's line is the swing's: +-0.21 um SD along it; the step is 0.16 of that.
        assert!(step.norm() < 0.2 * 0.3e-6 / 2f64.sqrt());
    }

    #[test]
    fn a_gap_restarts_the_prediction_and_another_band_the_state() {
        let s = breathing(40, 5.0, 1e-9, 5);
        let m = fit(&s[..16], 3, 2e-9).unwrap();
        let mut st = SeqState::default();
        assert!(
            st.step(&m, 2000, 16, s[16].1, 1.0, 4.0).is_none(),
            "no past yet"
        );
        assert!(st.step(&m, 2000, 17, s[17].1, 1.0, 4.0).is_none());
        assert!(st.step(&m, 2000, 18, s[18].1, 1.0, 4.0).is_some());
        // Window 19 missing: 20 cannot be predicted.
        assert!(st.step(&m, 2000, 20, s[20].1, 1.0, 4.0).is_none());
        st.s = [5.0, 0.0];
        st.step(&m, 2050, 21, s[21].1, 1.0, 4.0);
        assert_eq!(st.s, [0.0, 0.0]);
        assert_eq!(st.band, Some(2050));
    }

    #[test]
    fn floor_cov_raises_only_the_small_axis() {
        let c = floor_cov([4.0, 0.0, 0.01], 1.0);
        assert!(
            (c[0] - 4.0).abs() < 1e-12 && (c[2] - 1.0).abs() < 1e-12 && c[1].abs() < 1e-12,
            "{c:?}"
        );
        let r = floor_cov([2.0, 1.0, 2.0], 0.5);
        assert!(
            (r[0] - 2.0).abs() < 1e-12 && (r[1] - 1.0).abs() < 1e-12,
            "{r:?}"
        );
    }
}
