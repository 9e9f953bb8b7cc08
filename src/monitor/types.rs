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
    /// `Err(fault)` when the window's data is bad.
    pub quality: Result<(), QualityFault>,
}

/// Why a channel's window cannot be judged: the channel turns not-OK, its alarms suppressed.
/// [`QualityFault::code`] tells consumers the kinds apart (`/tracker/<ch>` `quality_fault`);
/// the message (`quality`) says the values.
#[derive(Debug, Clone, PartialEq)]
pub enum QualityFault {
    /// A sample is NaN or infinite (its index in the window).
    NonFinite { index: usize },
    /// The channel's RMS is below its silence floor (both in the channel's units).
    Silent { rms: f64, floor: f64 },
    /// The window does not hold the channel.
    Missing,
    /// The live source stopped sending (its reason).
    SourceSilent(String),
    /// The analysis could not read the window (its reason).
    Analysis(String),
}

impl QualityFault {
    /// Every code, in the order of the variants.
    pub const CODES: [&'static str; 5] = [
        "non_finite",
        "silent",
        "missing",
        "source_silent",
        "analysis",
    ];

    pub fn code(&self) -> &'static str {
        Self::CODES[match self {
            QualityFault::NonFinite { .. } => 0,
            QualityFault::Silent { .. } => 1,
            QualityFault::Missing => 2,
            QualityFault::SourceSilent(_) => 3,
            QualityFault::Analysis(_) => 4,
        }]
    }
}

impl std::fmt::Display for QualityFault {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            QualityFault::NonFinite { index } => write!(f, "non-finite sample at index {index}"),
            QualityFault::Silent { rms, floor } => {
                write!(f, "silent channel (RMS {rms:.3e} below {floor:.1e})")
            }
            QualityFault::Missing => write!(f, "channel missing from the window"),
            QualityFault::SourceSilent(r) | QualityFault::Analysis(r) => write!(f, "{r}"),
        }
    }
}

/// A change of a channel's (or the voted rig's) state, with its evidence: the body of every
/// alert (`pipeline::alert::Alert` adds the header), amplitudes in the channel's units (SI),
/// phases in degrees, the window's times in s from the source's start.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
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
    /// The rotor band's IMFs, numbered from 1 as in the paper and `analyze`.
    pub imfs: Vec<usize>,
    /// The bearing defect a `bearing` event names.
    pub defect: Option<Defect>,
    /// What a raised level rests on, one reading per line.
    pub evidence: Vec<String>,
    /// A raised level's causes, most likely first ([`cause`]); empty for other events.
    #[serde(default)]
    pub cause: Vec<cause::RankedCause>,
    /// Human-readable.
    pub message: String,
}

impl Event {
    /// An event that carries no readings: only what happened, to which channel, when.
    pub fn about(
        channel: &str,
        kind: EventKind,
        level: Level,
        window: (u64, f64, f64),
        message: String,
    ) -> Self {
        let (window_seq, start_s, end_s) = window;
        Event {
            channel: channel.into(),
            kind,
            level,
            voted: false,
            window_seq,
            start_s,
            end_s,
            rpm: 0.0,
            amp_1x: 0.0,
            amp_2x: 0.0,
            phase_2x_deg: 0.0,
            baseline_2x: 0.0,
            baseline_2x_phase_deg: 0.0,
            deviation: 0.0,
            radius: 0.0,
            ratio: 0.0,
            fft_2x: 0.0,
            imfs: vec![],
            defect: None,
            evidence: vec![],
            cause: vec![],
            message,
        }
    }
}

/// What an event says happened: the alert vocabulary's kinds ([`super::vocabulary`]); the
/// tracker emits all but `failed_window` and `depth`, which the runtime adds.
pub type EventKind = super::vocabulary::AlertKind;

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
