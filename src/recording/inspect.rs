//! Validation of a raw recording, streamed: per channel its rate, samples, duration, gaps,
//! overlaps, out-of-order blocks and non-finite samples; the speed range; and every problem
//! found, named by channel and by time from the start of the file.

use std::collections::BTreeMap;
use std::path::Path;

use super::{RawMessage, RawReader, RecordingError};

/// A stretch where samples are missing (a gap) or repeated (an overlap).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Interval {
    /// Seconds from the start of the file.
    pub at_s: f64,
    pub length_s: f64,
}

/// What one sample channel holds.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ChannelReport {
    pub topic: String,
    pub sensor: String,
    pub units: String,
    /// The rate of the last block (see `first_rate_hz` when it changes).
    pub rate_hz: f64,
    /// The rate of the first block, Hz.
    pub first_rate_hz: f64,
    pub samples: u64,
    pub blocks: u64,
    pub start_s: f64,
    pub duration_s: f64,
    pub gaps: Vec<Interval>,
    pub overlaps: Vec<Interval>,
    pub out_of_order: u64,
    pub non_finite: u64,
}

/// Min and max running speed, rpm.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct SpeedRange {
    pub min: f64,
    pub max: f64,
}

/// The report of `rotorwatch inspect`.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Inspection {
    pub duration_s: f64,
    pub channels: Vec<ChannelReport>,
    pub speed_rpm: Option<SpeedRange>,
    /// Damage and inconsistencies: read errors (truncation, CRC), gaps, overlaps, rate changes,
    /// out-of-order blocks, non-finite samples, negative or absurd speeds.
    pub problems: Vec<String>,
    /// Facts that are not damage (no speed channel).
    pub notes: Vec<String>,
    /// "clean", "problems" or "unreadable" (nothing could be read): `inspect` exits 0, 1 or 2.
    pub verdict: &'static str,
}

pub use crate::units::MAX_SPEED_RPM;

struct State {
    r: ChannelReport,
    first_ns: u64,
    next_ns: Option<f64>,
    last_seq: Option<u64>,
    end_ns: f64,
    first_bad_ns: Option<u64>,
    rate_changes: Vec<(u64, f64, f64)>,
}

/// Inspect `path`. A read error (a truncated file, say) after some messages is reported as a
/// problem with what was read before it; only a file that cannot be opened is an error.
pub fn inspect(path: &Path) -> Result<Inspection, RecordingError> {
    let mut chans: BTreeMap<String, State> = BTreeMap::new();
    let mut speed: Option<SpeedRange> = None;
    let mut speed_seen = false;
    let mut bad_speeds: Vec<(u64, f64)> = Vec::new();
    let mut problems = Vec::new();
    let mut t0: Option<u64> = None;
    // A file that is no recording at all is reported as unreadable, with what it is.
    let messages: Box<dyn Iterator<Item = Result<RawMessage, RecordingError>>> =
        match RawReader::open(path) {
            Ok(r) => Box::new(r),
            Err(e @ RecordingError::NotMcap { .. }) => Box::new(std::iter::once(Err(e))),
            Err(e) => return Err(e),
        };
    for m in messages {
        let m = match m {
            Ok(m) => m,
            Err(e) if !e.ends_reading() => {
                problems.push(e.to_string());
                continue;
            }
            Err(e) => {
                problems.push(format!("read stopped: {e}"));
                break;
            }
        };
        match m {
            RawMessage::Speed { speed: s, .. } => {
                speed_seen = true;
                t0 = Some(t0.map_or(s.time_ns, |t| t.min(s.time_ns)));
                if !(s.speed_rpm.is_finite() && (0.0..=MAX_SPEED_RPM).contains(&s.speed_rpm)) {
                    bad_speeds.push((s.time_ns, s.speed_rpm));
                } else {
                    speed = Some(speed.map_or(
                        SpeedRange {
                            min: s.speed_rpm,
                            max: s.speed_rpm,
                        },
                        |r| SpeedRange {
                            min: r.min.min(s.speed_rpm),
                            max: r.max.max(s.speed_rpm),
                        },
                    ));
                }
            }
            RawMessage::Block { topic, block: b } => {
                t0 = Some(t0.map_or(b.first_sample_time_ns, |t| t.min(b.first_sample_time_ns)));
                let st = chans.entry(topic.clone()).or_insert_with(|| State {
                    r: ChannelReport {
                        topic: topic.clone(),
                        sensor: b.sensor.clone(),
                        units: b.units.clone(),
                        rate_hz: b.sample_rate_hz,
                        first_rate_hz: b.sample_rate_hz,
                        samples: 0,
                        blocks: 0,
                        start_s: 0.0,
                        duration_s: 0.0,
                        gaps: vec![],
                        overlaps: vec![],
                        out_of_order: 0,
                        non_finite: 0,
                    },
                    first_ns: b.first_sample_time_ns,
                    next_ns: None,
                    last_seq: None,
                    end_ns: 0.0,
                    first_bad_ns: None,
                    rate_changes: vec![],
                });
                if b.sample_rate_hz != st.r.rate_hz {
                    st.rate_changes
                        .push((b.first_sample_time_ns, st.r.rate_hz, b.sample_rate_hz));
                    st.r.rate_hz = b.sample_rate_hz;
                }
                let t = b.first_sample_time_ns as f64;
                let period_ns = 1e9 / b.sample_rate_hz;
                if st.last_seq.is_some_and(|s| b.sequence <= s)
                    || st
                        .next_ns
                        .is_some_and(|n| t < n - 1.5 * b.samples.len() as f64 * period_ns)
                {
                    st.r.out_of_order += 1;
                } else if let Some(next) = st.next_ns {
                    let d = t - next;
                    if d > 0.5 * period_ns {
                        st.r.gaps.push(Interval {
                            at_s: next,
                            length_s: d * 1e-9,
                        });
                    } else if d < -0.5 * period_ns {
                        st.r.overlaps.push(Interval {
                            at_s: t,
                            length_s: -d * 1e-9,
                        });
                    }
                }
                st.last_seq = Some(st.last_seq.map_or(b.sequence, |s| s.max(b.sequence)));
                let end = t + b.samples.len() as f64 * period_ns;
                st.next_ns = Some(st.next_ns.map_or(end, |n| n.max(end)));
                st.end_ns = st.end_ns.max(end);
                st.first_ns = st.first_ns.min(b.first_sample_time_ns);
                st.r.samples += b.samples.len() as u64;
                st.r.blocks += 1;
                let bad = b.samples.iter().filter(|v| !v.is_finite()).count() as u64;
                if bad > 0 && st.first_bad_ns.is_none() {
                    let i = b.samples.iter().position(|v| !v.is_finite()).unwrap();
                    st.first_bad_ns = Some(b.first_sample_time_ns + (i as f64 * period_ns) as u64);
                }
                st.r.non_finite += bad;
            }
        }
    }
    let t0 = t0.unwrap_or(0) as f64;
    let rel = |ns: f64| (ns - t0) * 1e-9;
    let mut channels = Vec::new();
    let mut end = t0;
    for (_, mut st) in chans {
        st.r.start_s = rel(st.first_ns as f64);
        st.r.duration_s = (st.end_ns - st.first_ns as f64) * 1e-9;
        end = end.max(st.end_ns);
        for g in &mut st.r.gaps {
            g.at_s = rel(g.at_s);
            problems.push(format!(
                "{}: gap of {:.3} s at {:.3} s",
                st.r.topic, g.length_s, g.at_s
            ));
        }
        for o in &mut st.r.overlaps {
            o.at_s = rel(o.at_s);
            problems.push(format!(
                "{}: overlap of {:.3} s at {:.3} s",
                st.r.topic, o.length_s, o.at_s
            ));
        }
        for (at, from, to) in &st.rate_changes {
            problems.push(format!(
                "{}: rate changes from {from} Hz to {to} Hz at {:.3} s",
                st.r.topic,
                rel(*at as f64)
            ));
        }
        if st.r.out_of_order > 0 {
            problems.push(format!(
                "{}: {} block(s) out of order",
                st.r.topic, st.r.out_of_order
            ));
        }
        if let Some(at) = st.first_bad_ns {
            problems.push(format!(
                "{}: {} non-finite sample(s), the first at {:.4} s",
                st.r.topic,
                st.r.non_finite,
                rel(at as f64)
            ));
        }
        channels.push(st.r);
    }
    if let Some(&(at, v)) = bad_speeds.first() {
        problems.push(format!("speed: {} value(s) negative, non-finite or above {MAX_SPEED_RPM} rpm, the first {v} rpm at {:.3} s (not used)", bad_speeds.len(), rel(at as f64)));
    }
    let mut notes = Vec::new();
    if !speed_seen {
        notes.push("no speed channel: speeds will be estimated from the signal".into());
    }
    if channels.is_empty() {
        problems.push("no sample channel".into());
    }
    let verdict = if problems.is_empty() {
        "clean"
    } else if channels.is_empty() && !speed_seen {
        "unreadable"
    } else {
        "problems"
    };
    Ok(Inspection {
        duration_s: rel(end).max(0.0),
        channels,
        speed_rpm: speed,
        problems,
        notes,
        verdict,
    })
}
