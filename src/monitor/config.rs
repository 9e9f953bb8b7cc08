//! The tracker's configuration, the daemon configuration's `[tracker]` section: the
//! acceptance region, the rules that judge the 2X and the 1X, M of N, hysteresis and latching,
//! the not-OK floors, the sequential rule's model and CUSUM, and the cause ranking's model
//! error; their defaults and the checks that tie keys together. Each key's own range is in the
//! daemon configuration's table (`config::RANGES`), which the docs' range page is printed from.

use crate::ranges::KeyError;
use serde::{Deserialize, Serialize};

/// Shape of the acceptance region around the baseline 2X vector.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Acceptance {
    /// Ellipse on the principal axes of the learned scatter.
    Ellipse,
    /// Circle from the RMS scatter.
    Circle,
}

/// Which rules judge the 2X vector.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Rule {
    /// Each window against the acceptance region, M of N (the paper's single-window judgement).
    Window,
    /// The sequential rule ([`sequential`](super::sequential)): the breathing predicted,
    /// evidence accumulated.
    Sequential,
    /// Both: the higher level of the two.
    Both,
}

impl Rule {
    pub fn window(self) -> bool {
        self != Rule::Sequential
    }
    pub fn sequential(self) -> bool {
        self != Rule::Window
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrackerConfig {
    /// Width of a speed band, rpm.
    pub band_rpm: f64,
    /// Shape of the acceptance region.
    pub acceptance: Acceptance,
    /// Good windows per band that form its baseline.
    pub learn_windows: usize,
    /// Acceptance radius (ellipse: semi-axis) in units of the learned 2X scatter (SD).
    pub scatter_factor: f64,
    /// Least acceptance radius (semi-axis) relative to the baseline 2X amplitude.
    pub rel_radius: f64,
    /// Least acceptance radius (semi-axis) of a displacement channel, m (what the probe and the
    /// analysis resolve).
    pub abs_radius_m: f64,
    /// ... of a velocity channel, m/s.
    pub abs_radius_mps: f64,
    /// ... of an acceleration channel, m/s^2.
    pub abs_radius_mps2: f64,
    /// Danger radius relative to the alert radius.
    pub danger_factor: f64,
    /// M of N windows to raise a level.
    pub m: usize,
    pub n: usize,
    /// Windows in a row inside the hysteresis radius to clear a level.
    pub clear_windows: usize,
    /// Clearing radius relative to the acceptance radius (< 1).
    pub hysteresis: f64,
    /// Raised levels stay until reset.
    pub latch: bool,
    /// Rig-level alarm only when both x and y channels agree.
    pub xy_vote: bool,
    /// A displacement channel's window whose RMS is below this is silent (not-OK), m.
    pub silent_rms_m: f64,
    /// ... a velocity channel's, m/s.
    pub silent_rms_mps: f64,
    /// ... an acceleration channel's, m/s^2.
    pub silent_rms_mps2: f64,
    /// Least coherence of the 2X ridge for the window's 2X to be judged (0 judges every window).
    pub min_coherence_2x: f64,
    /// Least excess of the raw 2X line over its neighbouring spectral floor for the window's 2X
    /// to be judged, dB (0 judges every window).
    pub min_line_db_2x: f64,
    /// The rules that judge the 2X vector.
    pub rule: Rule,
    /// Windows of a band (from its first) the sequential rule's model is fitted to.
    pub seq_learn_windows: usize,
    /// Highest autoregressive order the sequential rule's model may take.
    pub seq_max_order: usize,
    /// Least innovation SD relative to the baseline 2X amplitude (what the analysis resolves
    /// from window to window).
    pub seq_rel_sd: f64,
    /// Least innovation SD as a share of the channel's least acceptance radius
    /// (`abs_radius_m` and its kin).
    pub seq_abs_fraction: f64,
    /// CUSUM reference k, innovation SDs: shifts below it are not accumulated.
    pub seq_k: f64,
    /// CUSUM threshold h, innovation SDs.
    pub seq_h: f64,
    /// Longest whitened innovation the CUSUM takes, innovation SDs: one window's impact adds
    /// at most this less seq_k.
    pub seq_clip: f64,
    /// Judge the 1X vector too (an unbalance change moves the 1X alone): a circle about the
    /// baseline 1X of radius max(scatter_factor x RMS 1X scatter, rel_radius_1x x |baseline
    /// 1X|, the channel's least radius), M of N; it raises alert, never danger. Displacement
    /// and velocity channels only: an accelerometer's rotor-band 1X moves with bearing faults.
    pub judge_1x: bool,
    /// Least 1X acceptance radius relative to the baseline 1X amplitude.
    pub rel_radius_1x: f64,
    /// Model error of the cause ranking ([`cause`](super::cause)) relative to the change each
    /// cause posits.
    pub cause_model_rel: f64,
}

impl Default for TrackerConfig {
    fn default() -> Self {
        Self {
            band_rpm: 50.0,
            acceptance: Acceptance::Ellipse,
            learn_windows: 8,
            scatter_factor: 4.0,
            rel_radius: 0.1,
            abs_radius_m: 0.02e-6,
            abs_radius_mps: 1e-5,
            abs_radius_mps2: 1e-3,
            danger_factor: 2.0,
            m: 2,
            n: 3,
            clear_windows: 3,
            hysteresis: 0.8,
            latch: true,
            xy_vote: false,
            silent_rms_m: 1e-9,
            silent_rms_mps: 1e-7,
            silent_rms_mps2: 1e-5,
            min_coherence_2x: 0.5,
            min_line_db_2x: 10.0,
            rule: Rule::Window,
            seq_learn_windows: 16,
            seq_max_order: 3,
            seq_rel_sd: 0.005,
            seq_abs_fraction: 0.05,
            seq_k: 1.0,
            seq_h: 10.0,
            seq_clip: 4.0,
            judge_1x: true,
            rel_radius_1x: 0.2,
            cause_model_rel: 0.1,
        }
    }
}

impl TrackerConfig {
    /// The least acceptance radius and the silence floor for a channel in `unit`, in that unit
    /// (a unit of no known quantity takes the displacement floors as they are).
    pub fn floors(&self, unit: &crate::units::Unit) -> (f64, f64) {
        use crate::units::Quantity::*;
        let (r, s) = match unit.quantity {
            Displacement | Other => (self.abs_radius_m, self.silent_rms_m),
            Velocity => (self.abs_radius_mps, self.silent_rms_mps),
            Acceleration => (self.abs_radius_mps2, self.silent_rms_mps2),
        };
        if unit.quantity == Other {
            (r, s)
        } else {
            (unit.from_si(r), unit.from_si(s))
        }
    }

    /// The checks that tie keys together; the first problem as a [`KeyError`]. Each key's own
    /// range is in the daemon configuration's table (`config::RANGES`).
    pub fn validate(&self) -> Result<(), KeyError> {
        let bad = |k: &str, v: String, r: &str| {
            Err(KeyError::new(format!("tracker.{k}"), v, r.to_string()))
        };
        if self.m > self.n {
            return bad("m", format!("{} of {}", self.m, self.n), "need m <= n");
        }
        if self.scatter_factor == 0.0 && self.rel_radius == 0.0 && self.abs_radius_m == 0.0 {
            return bad(
                "abs_radius_m",
                "0".into(),
                "some acceptance radius must be positive",
            );
        }
        if self.rule.sequential() && self.seq_clip <= self.seq_k {
            return bad(
                "seq_clip",
                self.seq_clip.to_string(),
                &format!("need more than seq_k = {}", self.seq_k),
            );
        }
        // An order-p fit needs rows beyond its p + 2 parameters.
        if self.rule.sequential() && self.seq_learn_windows < 2 * self.seq_max_order + 4 {
            return bad(
                "seq_learn_windows",
                self.seq_learn_windows.to_string(),
                &format!(
                    "need at least 2 x seq_max_order + 4 = {}",
                    2 * self.seq_max_order + 4
                ),
            );
        }
        Ok(())
    }
}
