//! Pure condition-monitoring state machines: the healthy baseline per speed band, the alarm
//! rules that judge each window's 2X and 1X vectors against it, and the ranked cause of a
//! raised level. Observation in, decision out; no I/O.
//!
//! Practice followed (API 670 / ISO 20816 trending of 1X and 2X vectors):
//! - Baseline per speed band (default 50 rpm) and channel: the mean 1X, 2X and 3X vectors
//!   (amplitude and phase against the keyphasor, or against 1X without one) and their
//!   scatter, learned over the first `learn_windows` good windows of the band, or loaded.
//! - Acceptance region around the baseline 2X vector (the change of the 2X *vector* is judged, not
//!   its amplitude: a crack's 2X adds to a misalignment 2X as a vector and can even lower the
//!   amplitude). Default, an ellipse on the principal axes of the learned 2X scatter with
//!   semi-axes max(scatter_factor x SD along the axis, rel_radius x |baseline 2X|, abs_radius_m):
//!   interference such as a misalignment 2X that breathes in amplitude scatters the vector along
//!   one line, and a circle wide enough for that line hides changes across it. Or a circle of
//!   radius max(scatter_factor x RMS scatter, rel_radius x |baseline 2X|, abs_radius_m). A window
//!   is judged by its normalised distance q (1 on the boundary); danger beyond `danger_factor`.
//! - Or, with `rule = "sequential"` or `"both"`, the sequential rule ([`sequential`]): the
//!   band's healthy 2X series predicted by an autoregressive model (a misalignment's breathing
//!   is predictable), each window's innovation accumulated in a CUSUM, an alert when the
//!   evidence for a permanent change passes its threshold. It finds changes far inside the
//!   window rule's floor; it raises alert, never danger.
//! - Time delay M of N: a level is entered when M of the last N windows reach it. Hysteresis: it
//!   clears only after `clear_windows` windows in a row inside `hysteresis` times the radius.
//!   Latching: a raised level stays until [`Tracker::reset`].
//! - A 2X that is not a line is not judged: a window whose 2X ridge coherence (see
//!   [`crate::dsp::orders::OrderReading::coherence`]) is below `min_coherence_2x`, or whose raw
//!   2X stands less than `min_line_db_2x` above its neighbouring spectral floor
//!   ([`crate::dsp::orders::line_excess_db`]), reads a broadband floor (bearing-fault impulses,
//!   rubs) rather than a twice-per-revolution component, and counts as inside the acceptance
//!   region; its assessment says so. A raised alert lists what it rests on: the 2X line's excess
//!   over the floor, the ridge coherence, and the FFT and CEEMDAN-CWT 2X readings side by side.
//! - The 1X rule (`judge_1x`): a circle about the band's baseline 1X, M of N, alert only: an
//!   unbalance change moves the 1X alone. Not on accelerometers, whose rotor-band 1X bearing
//!   faults move.
//! - A raised level's causes ([`cause`]): crack, misalignment or unbalance, ranked from the
//!   last n windows of every channel ([`Tracker::attribute`], once a window's channels are all
//!   observed), each with its share of the evidence and what it rests on.
//! - Bearing defects are judged beside the 2X, on the same windows and bands ([`bearing`]):
//!   a `bearing` event names the defect with its envelope lines against the baseline. It has
//!   its own level per channel; it never raises or suppresses the crack level.
//! - Optional x/y voting: the rig-level alarm is the lower of the two channels' levels.
//! - Not-OK: a window whose data is bad (NaN, silent, analysis failed) or missing puts its
//!   channel in not-OK, which suppresses its alarms and is reported as such.

pub mod baseline;
pub mod bearing;
pub mod cause;
pub mod depth;
pub mod sequential;
pub mod transient;
pub mod vocabulary;

mod config;
mod tracker;
mod types;

pub use crate::dsp::keyphasor::{referenced, referenced_orders, shaft_angle_deg};
pub use baseline::{BandStats, Baseline, BaselineError, ScatterAxes, VecStats, Vector};
pub use bearing::{BearingRules, BearingVerdict};
pub use config::{Acceptance, Rule, TrackerConfig};
pub use tracker::{crack_judgement, Tracker};
pub use types::{
    AcceptanceEllipse, Assessment, Event, EventKind, Level, Observation, QualityFault,
};

#[cfg(test)]
mod tests;
