//! The tracker's data: what one channel's analysis of a window gives it ([`Observation`]),
//! what it says of the window ([`Assessment`], with the acceptance boundary it judged by) and
//! of a change of state ([`Event`], [`EventKind`]), and a channel's alarm [`Level`].

use serde::{Deserialize, Serialize};

use super::{cause, BearingVerdict, Vector};
use crate::dsp::bearing::{BearingReading, Defect};

/// Alarm level of a channel (ordered).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Level {
    /// Baseline for the band still being learned.
    Learning,
    Normal,
    Alert,
    Danger,
}

/// What one channel's analysis of one window gave.
#[derive(Debug, Clone, PartialEq)]
pub struct Observation {
    pub window_seq: u64,
    pub start_s: f64,
    pub end_s: f64,
    pub rpm: f64,
    /// 1X, 2X and 3X of the rotor band (CEEMDAN-CWT), phase referenced (see module docs), m.
    pub v1: Vector,
    pub v2: Vector,
    pub v3: Vector,
    /// Raw-FFT 2X amplitude, m (for comparison).
    pub fft_2x: f64,
    /// Coherence of the rotor band's 2X ridge over the window (0..1).
    pub coherence_2x: f64,
    /// The raw 2X line over its neighbouring spectral floor, dB.
    pub line_db_2x: f64,
    /// The bearing analysis of the window, when it ran.
    pub bearing: Option<BearingReading>,
    pub imfs: Vec<usize>,
    /// `Err(reason)` when the window's data is bad.
    pub quality: Result<(), String>,
}

/// A change of a channel's (or the voted rig's) state, with its evidence.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Event {
    pub channel: String,
    pub kind: EventKind,
    pub level: Level,
    /// The rig-level x/y vote rather than one channel (`channel` is then `x+y`).
    pub voted: bool,
    pub window_seq: u64,
    pub start_s: f64,
    pub end_s: f64,
    pub rpm: f64,
    pub amp_1x: f64,
    pub amp_2x: f64,
    pub phase_2x_deg: f64,
    pub baseline_2x: f64,
    pub baseline_2x_phase_deg: f64,
    /// |2X - baseline 2X|, m.
    pub deviation: f64,
    /// The alert radius it was judged against, m.
    pub radius: f64,
    /// 2X / 1X of the window.
    pub ratio: f64,
    pub fft_2x: f64,
    pub imfs: Vec<usize>,
    /// The bearing defect a `bearing` event names.
    pub defect: Option<Defect>,
    /// What a raised level rests on, one reading per line.
    pub evidence: Vec<String>,
    /// A raised level's causes, most likely first ([`cause`]); empty for other events.
    pub cause: Vec<cause::RankedCause>,
    pub message: String,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum EventKind {
    /// A level was raised (alert or danger).
    Raised,
    /// A raised level cleared (after hysteresis, or on reset).
    Cleared,
    /// The channel's data turned bad: alarms suppressed.
    NotOk,
    /// The channel's data is good again.
    Ok,
    /// The baseline of a speed band finished learning.
    Learned,
    /// A speed without a learned band: its band starts learning.
    Learning,
    /// A run-up or coast-down departed from the healthy one.
    Transient,
    /// A bearing defect was named (its level raised to alert or danger).
    Bearing,
}

/// Per-window assessment of one channel (also what results files record).
#[derive(Debug, Clone, PartialEq)]
pub struct Assessment {
    pub level: Level,
    pub ok: bool,
    pub deviation: Option<f64>,
    pub radius: Option<f64>,
    pub baseline_2x: Option<Vector>,
    /// False when the window's 2X was not judged because it is not a line.
    pub line_2x: bool,
    /// The bearing verdict of the window (None: not analysed, or the band still learning).
    pub bearing: Option<BearingVerdict>,
    /// The channel's bearing level.
    pub bearing_level: Level,
    /// The alert boundary about the baseline 2X (the decision rule, for polar plots); the
    /// danger boundary is it scaled by `danger_factor`.
    pub acceptance: Option<AcceptanceEllipse>,
    /// The sequential rule's evidence after the window, innovation SDs (None: not judged).
    pub seq_statistic: Option<f64>,
    /// The permanent change of the 2X vector this window's innovation implies (None: not
    /// judged, or a model that cannot see one).
    pub seq_change: Option<Vector>,
}

/// An acceptance boundary about the baseline 2X vector: semi-axes in the channel's units, the
/// major axis at `angle_deg` (a circle has equal axes).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AcceptanceEllipse {
    pub semi_major: f64,
    pub semi_minor: f64,
    pub angle_deg: f64,
}
