//! Crack depth from the twin: a sensitivity table of the crack's 2X change vector per channel
//! over depth at one speed, and the depth whose change best fits an observed one. Pure; the
//! table's entries come from twin runs (`rotorwatch study depth`).
//!
//! A breathing crack adds a 2X force that the rest of the rig's 2X sources do not change
//! (superposition on the linear rotor): the change of the 2X vector against the healthy
//! baseline, read against the keyphasor, is the crack's own response. On the twin it is the
//! same on every rig assembly to a few per cent (assemblies 1, 2 and 7 at 5 and 10 %: within
//! 8 % in amplitude and 6 deg in phase), and it grows steeply with depth (about as depth^2.3 at
//! 2000 rpm), so amplitude and phase on two channels pin the depth down well.

use serde::{Deserialize, Serialize};

use super::Vector;
use crate::ranges::KeyError;

/// `[depth]`: crack depth from the twin for raised crack alerts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DepthSection {
    /// Estimate the depth of a raised crack alert (off by default: the table costs seconds of
    /// CPU per speed band, once per twin config).
    pub enabled: bool,
    /// The rig's twin scenario (a file, a name in config/scenarios/ or "default"); "" is the
    /// source's own scenario when the source is the twin. The analysed channels must be its
    /// outputs by name.
    pub scenario: String,
    /// Crack depths of the table, ratio of the shaft diameter, ascending in (0, 0.5].
    pub depths: Vec<f64>,
}

impl Default for DepthSection {
    fn default() -> Self {
        Self {
            enabled: false,
            scenario: String::new(),
            depths: vec![
                0.025, 0.05, 0.075, 0.1, 0.125, 0.15, 0.175, 0.2, 0.225, 0.25, 0.3, 0.35, 0.4,
                0.45, 0.5,
            ],
        }
    }
}

impl DepthSection {
    pub fn validate(&self) -> Result<(), KeyError> {
        let d = &self.depths;
        if d.is_empty()
            || d.iter().any(|&x| !(x > 0.0 && x <= 0.5))
            || d.windows(2).any(|w| w[0] >= w[1])
        {
            return Err(KeyError::new(
                "depth.depths".into(),
                format!("{d:?}"),
                "must be at least one depth in (0, 0.5], ascending".into(),
            ));
        }
        Ok(())
    }
}

/// The crack's 2X change per channel at one speed, over increasing depths.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SensitivityTable {
    pub rpm: f64,
    /// Crack depths, ratio of the shaft diameter, ascending; the first is 0.
    pub depths: Vec<f64>,
    /// changes[channel][depth]: the 2X vector at that depth less the one at depth 0, [re, im],
    /// in the channel's units.
    pub changes: Vec<Vec<[f64; 2]>>,
}

/// A depth estimate with its interval.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DepthEstimate {
    /// Ratio of the shaft diameter.
    pub depth: f64,
    /// The depths whose misfit is within the 95 % chi-square bound of the best one's.
    pub lo: f64,
    pub hi: f64,
    /// The best misfit per degree of freedom (about 1 when the model and the errors fit).
    pub misfit: f64,
    /// True when the best depth is the table's largest: the crack may be deeper.
    pub beyond_table: bool,
}

/// The mean of a channel's per-window 2X changes and its SD of the mean, at least 2 % of the
/// change (what a window or two cannot tell). `changes` is not empty.
pub fn mean_change(changes: &[Vector]) -> (Vector, f64) {
    let n = changes.len() as f64;
    let m = changes.iter().sum::<Vector>() / n;
    let var = if changes.len() > 1 {
        changes.iter().map(|v| (v - m).norm_sqr()).sum::<f64>() / (n - 1.0)
    } else {
        0.0
    };
    (m, (var / n).sqrt().max(0.02 * m.norm()))
}

impl SensitivityTable {
    /// The table's change of channel `c` at depth `d`, linear between its depths.
    pub fn change_at(&self, c: usize, d: f64) -> Vector {
        let (ds, ch) = (&self.depths, &self.changes[c]);
        let at = |i: usize| Vector::new(ch[i][0], ch[i][1]);
        if d <= ds[0] {
            return at(0);
        }
        for i in 1..ds.len() {
            if d <= ds[i] {
                let w = (d - ds[i - 1]) / (ds[i] - ds[i - 1]);
                return at(i - 1) * (1.0 - w) + at(i) * w;
            }
        }
        at(ds.len() - 1)
    }

    /// The depth whose changes best fit `observed` (one per channel, in the table's order)
    /// with each channel's error SD `sd` (m) and a relative model error `model_rel` of the
    /// table's change (what assemblies and the analysis move it by). Searched on a grid of
    /// 0.1 % of the diameter; the interval is where the misfit stays within 5.99 (chi-square,
    /// 2 degrees of freedom, 95 %) of the best.
    pub fn estimate(
        &self,
        observed: &[Vector],
        sd: &[f64],
        model_rel: f64,
    ) -> Option<DepthEstimate> {
        if observed.len() != self.changes.len()
            || sd.len() != observed.len()
            || self.depths.len() < 2
        {
            return None;
        }
        let top = *self.depths.last()?;
        let steps = (top / 0.001).round() as usize;
        let cost = |d: f64| -> f64 {
            (0..observed.len())
                .map(|c| {
                    let t = self.change_at(c, d);
                    let var = sd[c] * sd[c] + (model_rel * t.norm()).powi(2);
                    (observed[c] - t).norm_sqr() / var.max(f64::MIN_POSITIVE)
                })
                .sum()
        };
        let grid: Vec<(f64, f64)> = (0..=steps)
            .map(|i| (i as f64 * top / steps as f64, 0.0))
            .map(|(d, _)| (d, cost(d)))
            .collect();
        let &(best, min) = grid.iter().min_by(|a, b| a.1.total_cmp(&b.1))?;
        let within: Vec<f64> = grid
            .iter()
            .filter(|g| g.1 <= min + 5.99)
            .map(|g| g.0)
            .collect();
        let dof = (2 * observed.len()).saturating_sub(1).max(1) as f64;
        Some(DepthEstimate {
            depth: best,
            lo: within.first().copied().unwrap_or(best),
            hi: within.last().copied().unwrap_or(best),
            misfit: min / dof,
            beyond_table: best >= top - 1e-12,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A table whose change grows as depth^2.3 along 90 deg on x and 0 deg on y.
    fn table() -> SensitivityTable {
        let depths: Vec<f64> = (0..=20).map(|i| i as f64 * 0.025).collect();
        let amp = |d: f64| 3.5e-8 * (d / 0.1).powf(2.3);
        let changes = vec![
            depths.iter().map(|&d| [0.0, amp(d)]).collect(),
            depths.iter().map(|&d| [amp(d), 0.0]).collect(),
        ];
        SensitivityTable {
            rpm: 2000.0,
            depths,
            changes,
        }
    }

    #[test]
    fn a_change_read_off_the_table_gives_its_depth_back() {
        let t = table();
        for d in [0.1, 0.15, 0.2, 0.3, 0.4] {
            let obs = [t.change_at(0, d), t.change_at(1, d)];
            let e = t.estimate(&obs, &[1e-9, 1e-9], 0.1).unwrap();
            assert!((e.depth - d).abs() < 0.0015, "{d}: {e:?}");
            assert!(e.lo <= d && d <= e.hi && !e.beyond_table, "{d}: {e:?}");
            assert!(e.misfit < 1e-6, "{e:?}");
        }
    }

    #[test]
    fn the_interval_widens_with_the_error_and_a_wrong_phase_fits_badly() {
        let t = table();
        let obs = [t.change_at(0, 0.1), t.change_at(1, 0.1)];
        let tight = t.estimate(&obs, &[1e-9, 1e-9], 0.05).unwrap();
        let loose = t.estimate(&obs, &[1e-8, 1e-8], 0.05).unwrap();
        assert!(
            loose.hi - loose.lo > tight.hi - tight.lo,
            "{tight:?} {loose:?}"
        );
        // The same amplitudes 180 deg away: no depth explains them.
        let wrong = [-obs[0], -obs[1]];
        let e = t.estimate(&wrong, &[1e-9, 1e-9], 0.05).unwrap();
        assert!(e.misfit > 10.0, "{e:?}");
    }

    #[test]
    fn a_change_beyond_the_table_says_so_and_bad_shapes_give_none() {
        let t = table();
        let big = [t.change_at(0, 0.5) * 3.0, t.change_at(1, 0.5) * 3.0];
        assert!(t.estimate(&big, &[1e-9, 1e-9], 0.1).unwrap().beyond_table);
        assert!(t.estimate(&big[..1], &[1e-9], 0.1).is_none());
        // Linear between the table's depths.
        let mid = t.change_at(1, 0.0125);
        assert!((mid.re - 0.5 * t.changes[1][1][0]).abs() < 1e-20);
    }
}
