//! The results records: what the tracking stage judged, and the run's events, encoded once
//! ([`RecordEncoder`]) as the records results.mcap holds and the live view and fleet carry.
//!
//! Results topics, each JSON with a real JSON Schema ([`schemas`]):
//! - `/alerts` (`rotorwatch.Alert`, see [`Alert`]) and `/alerts/log` (`foxglove.Log`);
//! - `/orders/<ch>`, `/spectrum/<ch>`, `/scalogram/<ch>` (see the results writer; the
//!   scalogram's mono16 full scale is fixed per channel and run at 4x the first window's
//!   largest magnitude and written once on `/scalogram/<ch>/scale`,
//!   `rotorwatch.ScalogramScale`, in the channel's units);
//! - `/tracker/<ch>` (`rotorwatch.TrackerRecord`): every window's observation (1X, 2X, 3X vectors
//!   `v1`, `v2`, `v3` as [re, im] in the channel's `units`, 0-pk, exactly what the tracker judged) and
//!   assessment of the channel, with the alert boundary drawn in polar plots (`acceptance`:
//!   semi-axes and major-axis angle about the baseline 2X; the danger boundary is it times
//!   `tracker.danger_factor`);
//! - `/windows` (`rotorwatch.WindowRecord`): every window's fate (done, failed, dropped) and
//!   the machine state over it;
//! - `/transient/<ch>` (`rotorwatch.TransientRecord`): each finished run-up or coast-down: its
//!   1X/2X/3X vectors per speed bin (the Bode and polar data), slow-roll vectors, and the
//!   verdict against the healthy transient when it was judged;
//! - `/counters` (`rotorwatch.Counters`): throughput, latency, drops, source faults;
//! - `/source` (`rotorwatch.SourceEvent`): what the source reported (gaps, late or rejected
//!   frames, a silent or restarted live publisher, a damaged recording);
//! - `/storage` (`rotorwatch.StorageEvent`): write faults, resumptions and retention deletions.
//!
//! MCAP log times are data times on the source clock (Unix ns for live and twin sources, the
//! recording's own clock for a replay); publish times are when the record was written.

use std::collections::BTreeMap;

use serde::Serialize;
use serde_json::json;

use crate::monitor::{Assessment, QualityFault, Vector};
use crate::recording::results::Record;

use crate::pipeline::files::StorageEvent;

use crate::pipeline::alert::{level_name, Alert, LEVELS};
use crate::pipeline::analyzer::{SCALOGRAM_COLS, SCALOGRAM_ROWS};
use crate::pipeline::track::{TrackedWindow, WindowInfo};

/// How a transient record's vectors read (also in every record).
pub const TRANSIENT_CONVENTION: &str = "v1, v2, v3: the 1X, 2X, 3X vector [re, im] of a speed bin, amplitude 0-pk in the channel's units, phase arg(v) in x = |v| cos(k theta + arg v) with theta the shaft angle from the keyphasor mark (the phase lag is -arg(v)), or, with reference \"1x\" (no keyphasor), from each revolution's 1X: v1 real and positive, arg(v2) the 2X's phase less twice the 1X's; sd_2x: RMS scatter of the bin's revolutions' 2X about their mean";

/// One window's record on `/windows`.
#[derive(Debug, Clone, Serialize)]
pub struct WindowRecord {
    pub seq: Option<u64>,
    pub status: &'static str,
    pub start_s: f64,
    pub end_s: f64,
    pub speed_rpm: f64,
    /// Machine state (`stopped`, `slow_roll`, `run_up`, `coast_down`, `steady`); null when the
    /// window was not judged.
    pub state: Option<&'static str>,
    pub workers: Vec<usize>,
    pub processing_s: Option<f64>,
    pub latency_s: Option<f64>,
    pub reason: Option<String>,
}

/// The run's counters on `/counters` and in the log.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Counters {
    pub windows_in: u64,
    pub windows_out: u64,
    pub windows_failed: u64,
    pub windows_dropped: u64,
    pub alerts: u64,
    pub source_overrun_frames: u64,
    pub gaps: u64,
    pub late_frames: u64,
    pub rejected_frames: u64,
    pub processing_s_p50: f64,
    pub processing_s_max: f64,
    pub latency_s_p50: f64,
    pub latency_s_p95: f64,
    pub real_time_factor: f64,
}

/// A source event on `/source`.
#[derive(Debug, Clone, Serialize)]
pub struct SourceEvent {
    pub event: &'static str,
    pub message: String,
}

fn num() -> serde_json::Value {
    json!({"type": "number"})
}
fn opt_num() -> serde_json::Value {
    json!({"type": ["number", "null"]})
}
/// A phase-referenced vector as [re, im], m.
fn pair() -> serde_json::Value {
    json!({"type": "array", "items": {"type": "number"}, "minItems": 2, "maxItems": 2})
}
fn count() -> serde_json::Value {
    json!({"type": "integer", "minimum": 0})
}

fn object(title: &str, props: serde_json::Value) -> serde_json::Value {
    let required: Vec<String> = props
        .as_object()
        .map(|o| o.keys().cloned().collect())
        .unwrap_or_default();
    json!({"$schema": "https://json-schema.org/draft/2020-12/schema", "title": title, "type": "object", "properties": props, "required": required, "additionalProperties": false})
}

/// `schema` with a top-level description: the convention of its numbers, for whoever opens
/// the file without this README.
fn described(mut schema: serde_json::Value, description: &str) -> serde_json::Value {
    schema["description"] = description.into();
    schema
}

/// The amplitude and phase convention of `/tracker/<ch>` records.
pub const TRACKER_CONVENTION: &str = "amp_1x, amp_2x, baseline_2x, deviation, radius, fft_2x, v1, v2, v3, acceptance: 0-pk in the record's units (amplitude: \"0-pk\"); v1, v2, v3 (the 1X, 2X, 3X) as [re, im]; phase_2x_deg, baseline_2x_phase_deg: arg(v) in degrees in x = |v| cos(k theta + arg v), theta the shaft angle from the keyphasor mark (the 2X against the 1X without one), so the phase lag is -arg(v); seq_statistic: the sequential rule's evidence after the window, innovation SDs (null when that rule did not judge it); seq_change: the permanent change of v2 its innovation implies, [re, im]";

/// The JSON Schemas of the topics written here, by name.
pub fn schemas() -> Vec<(&'static str, serde_json::Value)> {
    let levels: Vec<&str> = LEVELS.iter().map(|&l| level_name(l)).collect();
    let mut faults: Vec<serde_json::Value> =
        QualityFault::CODES.iter().map(|&c| c.into()).collect();
    faults.push(serde_json::Value::Null);
    vec![
        ("rotorwatch.Alert", Alert::json_schema()),
        (
            "rotorwatch.TrackerRecord",
            described(
                object(
                    "rotorwatch.TrackerRecord",
                    json!({"units": {"type": "string"}, "amplitude": {"type": "string", "enum": ["0-pk"]}, "level": {"type": "string", "enum": levels}, "ok": {"type": "boolean"}, "quality": {"type": ["string", "null"]}, "quality_fault": {"type": ["string", "null"], "enum": faults}, "rpm": num(), "amp_1x": num(), "amp_2x": num(), "phase_2x_deg": num(),
                    "baseline_2x": opt_num(), "baseline_2x_phase_deg": opt_num(), "deviation": opt_num(), "radius": opt_num(), "fft_2x": num(), "coherence_2x": num(), "line_db_2x": num(), "line_2x": {"type": "boolean"}, "bearing_level": {"type": "string", "enum": levels.clone()},
                    "imfs": {"type": "array", "items": {"type": "integer", "minimum": 1}}, "v1": pair(), "v2": pair(), "v3": pair(), "seq_statistic": opt_num(), "seq_change": {"type": ["array", "null"], "items": num(), "minItems": 2, "maxItems": 2},
                    "acceptance": {"type": ["object", "null"], "properties": {"semi_major": num(), "semi_minor": num(), "angle_deg": num()}, "required": ["semi_major", "semi_minor", "angle_deg"], "additionalProperties": false}}),
                ),
                TRACKER_CONVENTION,
            ),
        ),
        (
            "rotorwatch.BearingRecord",
            object(
                "rotorwatch.BearingRecord",
                json!({"rpm": num(), "band_lo_hz": num(), "band_hi_hz": num(), "band_kurtosis": num(), "kurtosis": num(), "crest": num(), "comb_db": num(), "ses_df_hz": num(),
                    "families": {"type": "array", "items": {"type": "object", "properties": {"defect": {"type": "string", "enum": ["outer_race", "inner_race", "rolling_element", "cage"]}, "score_db": num(),
                        "lines": {"type": "array", "items": {"type": "object", "properties": {"label": {"type": "string"}, "order": num(), "freq_hz": num(), "level_db": num(), "shared": {"type": "boolean"}}}}}}},
                    "level": {"type": "string", "enum": levels.clone()}, "defect": {"type": ["string", "null"]}, "named": {"type": ["string", "null"]}, "unclear": {"type": ["string", "null"]}, "impulsive": {"type": ["boolean", "null"]}, "impacts": {"type": ["boolean", "null"]}, "margin_db": opt_num(), "thresholds_db": {"type": ["array", "null"], "items": opt_num()},
                    "ses": {"type": ["array", "null"], "items": num()}}),
            ),
        ),
        (
            "rotorwatch.WindowRecord",
            object(
                "rotorwatch.WindowRecord",
                json!({"seq": {"type": ["integer", "null"], "minimum": 0}, "status": {"type": "string", "enum": ["done", "failed", "dropped"]}, "start_s": num(), "end_s": num(), "speed_rpm": num(), "state": {"type": ["string", "null"], "enum": ["stopped", "slow_roll", "run_up", "coast_down", "steady", null]},
                    "workers": {"type": "array", "items": count()}, "processing_s": opt_num(), "latency_s": opt_num(), "reason": {"type": ["string", "null"]}}),
            ),
        ),
        (
            "rotorwatch.Counters",
            object(
                "rotorwatch.Counters",
                json!({"windows_in": count(), "windows_out": count(), "windows_failed": count(), "windows_dropped": count(), "alerts": count(), "source_overrun_frames": count(), "gaps": count(), "late_frames": count(), "rejected_frames": count(),
                    "processing_s_p50": num(), "processing_s_max": num(), "latency_s_p50": num(), "latency_s_p95": num(), "real_time_factor": num()}),
            ),
        ),
        (
            "rotorwatch.TransientRecord",
            described(
                object(
                    "rotorwatch.TransientRecord",
                    json!({"channel": {"type": "string"}, "direction": {"type": "string", "enum": ["run_up", "coast_down"]}, "reference": {"type": "string", "enum": ["keyphasor", "1x"]}, "start_s": num(), "end_s": num(), "bin_rpm": num(),
                    "slow_roll": {"type": ["array", "null"], "items": pair(), "minItems": 3, "maxItems": 3},
                    "bins": {"type": "array", "items": object("bin", json!({"rpm": num(), "revolutions": count(), "v1": pair(), "v2": pair(), "v3": pair(), "sd_2x": num()}))},
                    "verdict": {"type": ["object", "null"]}, "convention": {"type": "string"}}),
                ),
                TRANSIENT_CONVENTION,
            ),
        ),
        (
            "rotorwatch.ScalogramScale",
            object(
                "rotorwatch.ScalogramScale",
                json!({"channel": {"type": "string"}, "full_scale": num(), "units": {"type": "string"}}),
            ),
        ),
        (
            "rotorwatch.StorageEvent",
            object(
                "rotorwatch.StorageEvent",
                json!({"event": {"type": "string", "enum": ["fault", "resumed", "deleted"]}, "kind": {"type": ["string", "null"], "enum": ["raw", "results", null]}, "message": {"type": "string"}, "path": {"type": ["string", "null"]}, "bytes": {"type": ["integer", "null"], "minimum": 0}}),
            ),
        ),
        (
            "rotorwatch.SourceEvent",
            object(
                "rotorwatch.SourceEvent",
                json!({"event": {"type": "string", "enum": ["gap", "late", "rejected", "silent", "resumed", "restarted", "overrun", "damaged"]}, "message": {"type": "string"}}),
            ),
        ),
    ]
}

/// Every schema a results record can carry: [`schemas`] and the built-in ones (orders,
/// spectra, scalograms, logs) the results writer defines.
pub fn all_schemas() -> Vec<(&'static str, serde_json::Value)> {
    let mut s = schemas();
    s.extend(crate::recording::results::builtin_schemas());
    s
}

/// A window's `/bearing/<ch>` record: the reading, its verdict, and the squared envelope
/// spectrum when a defect was seen (what the report plots; kept out of other windows to keep
/// the files small).
pub fn bearing_record(
    rpm: f64,
    b: &crate::dsp::bearing::BearingReading,
    a: &Assessment,
) -> serde_json::Value {
    let mut rec = to_value(b);
    let v = a.bearing.as_ref();
    let seen = v.is_some_and(|v| v.defect.is_some());
    // Infinite thresholds (not judged) are null in JSON.
    let thresholds = v.map(|v| {
        v.families
            .iter()
            .map(|f| f.1.is_finite().then_some(f.1))
            .collect::<Vec<_>>()
    });
    let o = rec.as_object_mut().expect("a reading is an object");
    o.insert("rpm".into(), rpm.into());
    o.insert("level".into(), level_name(a.bearing_level).into());
    o.insert("defect".into(), to_value(&v.and_then(|v| v.defect)));
    o.insert("named".into(), to_value(&v.and_then(|v| v.named)));
    o.insert(
        "unclear".into(),
        to_value(&v.and_then(|v| v.unclear.clone())),
    );
    o.insert("impulsive".into(), to_value(&v.map(|v| v.impulsive)));
    o.insert("impacts".into(), to_value(&v.map(|v| v.impacts)));
    o.insert(
        "margin_db".into(),
        to_value(&v.map(|v| v.margin_db).filter(|m| m.is_finite())),
    );
    o.insert("thresholds_db".into(), to_value(&thresholds));
    o.insert(
        "ses".into(),
        if seen {
            to_value(&b.ses)
        } else {
            serde_json::Value::Null
        },
    );
    rec
}

/// Encodes what the tracking stage judged (and the run's events) as results records, the one
/// shape every output that carries records takes (results.mcap, the live view, the fleet).
pub struct RecordEncoder {
    rig: String,
    scalograms: bool,
    /// Each analysed channel's unit as the source names it.
    units: BTreeMap<String, String>,
    /// Each channel's scalogram full scale, fixed by its first window for the run.
    scalogram_scale: BTreeMap<String, f32>,
    /// Records encoded and not yet taken by [`RecordEncoder::take`].
    ready: Vec<Record>,
}

fn to_value<T: Serialize>(v: &T) -> serde_json::Value {
    serde_json::to_value(v).expect("records serialise")
}

impl RecordEncoder {
    pub fn new(rig: &str, scalograms: bool, units: BTreeMap<String, String>) -> Self {
        Self {
            rig: rig.into(),
            scalograms,
            units,
            scalogram_scale: BTreeMap::new(),
            ready: Vec::new(),
        }
    }

    /// The records encoded since the last call, in order.
    pub fn take(&mut self) -> std::vec::Drain<'_, Record> {
        self.ready.drain(..)
    }

    /// The topics (and schemas) a run with `channels` writes per channel and once: what the
    /// live view advertises before the first window.
    pub fn topics(channels: &[String], scalograms: bool) -> Vec<(String, &'static str)> {
        let mut t: Vec<(String, &'static str)> = vec![
            ("/alerts".into(), "rotorwatch.Alert"),
            ("/alerts/log".into(), "foxglove.Log"),
            ("/windows".into(), "rotorwatch.WindowRecord"),
            ("/counters".into(), "rotorwatch.Counters"),
        ];
        for c in channels {
            t.extend([
                (format!("/orders/{c}"), "rotorwatch.Orders"),
                (format!("/spectrum/{c}"), "rotorwatch.Spectrum"),
                (format!("/tracker/{c}"), "rotorwatch.TrackerRecord"),
            ]);
            if scalograms {
                t.push((format!("/scalogram/{c}"), "foxglove.RawImage"));
            }
        }
        t
    }

    fn put(&mut self, r: Record) {
        self.ready.push(r);
    }

    pub fn alert(&mut self, a: &Alert, log_time_ns: u64) {
        let j = a.to_json();
        self.put(Record::json("rotorwatch.Alert", "/alerts", log_time_ns, j));
        self.put(Record::log(
            "/alerts/log",
            log_time_ns,
            a.log_level(),
            &a.message,
            &format!("rotorwatch/{}", self.rig),
            &a.channel,
        ));
    }

    pub fn window(&mut self, w: &TrackedWindow, latency_s: f64) {
        let t = w.info.end_ns;
        let deg = |v: Vector| v.im.atan2(v.re).to_degrees();
        for (c, a) in &w.channels {
            let obs = &c.obs;
            let imfs: Vec<usize> = obs.imfs.iter().map(|k| k + 1).collect();
            if obs.quality.is_ok() {
                let ratio = (obs.v1.norm() > 0.0).then(|| obs.v2.norm() / obs.v1.norm());
                self.put(Record::orders(
                    &c.name,
                    t,
                    w.info.start_s,
                    obs.rpm,
                    &c.fft,
                    &c.cwt,
                    &imfs,
                    a.baseline_2x.map(|b| b.norm()),
                    ratio,
                ));
                if !c.spectrum_hz.is_empty() {
                    self.put(Record::spectrum(
                        &c.name,
                        t,
                        &c.spectrum_hz,
                        &c.spectrum_raw,
                        &c.spectrum_band,
                    ));
                }
                if self.scalograms && c.scalogram.len() == SCALOGRAM_ROWS * SCALOGRAM_COLS {
                    let full = match self.scalogram_scale.get(&c.name) {
                        Some(&f) => f,
                        None => {
                            // 4x the first window's largest magnitude: a 2X that grows fourfold
                            // still draws below full scale.
                            let f = 4.0
                                * c.scalogram
                                    .iter()
                                    .fold(0.0f32, |m, v| m.max(*v))
                                    .max(f32::MIN_POSITIVE);
                            self.scalogram_scale.insert(c.name.clone(), f);
                            let units = self
                                .units
                                .get(&c.name)
                                .cloned()
                                .unwrap_or_else(|| "m".into());
                            self.put(Record::json(
                                "rotorwatch.ScalogramScale",
                                &format!("/scalogram/{}/scale", c.name),
                                t,
                                json!({"channel": c.name, "full_scale": f, "units": units}),
                            ));
                            f
                        }
                    };
                    self.put(Record::scalogram(
                        &c.name,
                        t,
                        &c.scalogram,
                        SCALOGRAM_ROWS,
                        SCALOGRAM_COLS,
                        full,
                    ));
                }
            }
            let units = self.units.get(&c.name).map_or("m", String::as_str);
            let rec = json!({"units": units, "amplitude": "0-pk", "level": level_name(a.level), "ok": a.ok, "quality": obs.quality.as_ref().err().map(|q| q.to_string()), "quality_fault": obs.quality.as_ref().err().map(|q| q.code()), "rpm": obs.rpm, "amp_1x": obs.v1.norm(), "amp_2x": obs.v2.norm(), "phase_2x_deg": deg(obs.v2),
                "baseline_2x": a.baseline_2x.map(|b| b.norm()), "baseline_2x_phase_deg": a.baseline_2x.map(deg), "deviation": a.deviation, "radius": a.radius, "fft_2x": obs.fft_2x, "coherence_2x": obs.coherence_2x, "line_db_2x": obs.line_db_2x, "line_2x": a.line_2x, "bearing_level": level_name(a.bearing_level), "imfs": imfs,
                "v1": [obs.v1.re, obs.v1.im], "v2": [obs.v2.re, obs.v2.im], "v3": [obs.v3.re, obs.v3.im], "seq_statistic": a.seq_statistic, "seq_change": a.seq_change.map(|c| [c.re, c.im]),
                "acceptance": a.acceptance.map(|e| json!({"semi_major": e.semi_major, "semi_minor": e.semi_minor, "angle_deg": e.angle_deg}))});
            self.put(Record::json(
                "rotorwatch.TrackerRecord",
                &format!("/tracker/{}", c.name),
                t,
                rec,
            ));
            if let Some(b) = &obs.bearing {
                self.put(Record::json(
                    "rotorwatch.BearingRecord",
                    &format!("/bearing/{}", c.name),
                    t,
                    bearing_record(obs.rpm, b, a),
                ));
            }
        }
        let rec = WindowRecord {
            seq: Some(w.info.seq),
            status: "done",
            start_s: w.info.start_s,
            end_s: w.info.end_s,
            speed_rpm: w.info.speed_rpm,
            state: Some(w.state.name()),
            workers: w.workers.clone(),
            processing_s: Some(w.processing_s),
            latency_s: Some(latency_s),
            reason: None,
        };
        self.record("rotorwatch.WindowRecord", "/windows", t, &rec)
    }

    /// A finished transient on `/transient/<ch>`, logged at its end (`time_ns`).
    pub fn transient(
        &mut self,
        rec: &crate::monitor::transient::TransientRecord,
        verdict: Option<&crate::monitor::transient::TransientVerdict>,
        time_ns: u64,
    ) {
        let mut v = to_value(rec);
        let o = v.as_object_mut().expect("a record is an object");
        o.insert("verdict".into(), to_value(&verdict));
        o.insert("convention".into(), TRANSIENT_CONVENTION.into());
        self.put(Record::json(
            "rotorwatch.TransientRecord",
            &format!("/transient/{}", rec.channel),
            time_ns,
            v,
        ));
    }

    pub fn failed(&mut self, info: &WindowInfo, reason: &str) {
        let rec = WindowRecord {
            seq: Some(info.seq),
            status: "failed",
            start_s: info.start_s,
            end_s: info.end_s,
            speed_rpm: info.speed_rpm,
            state: None,
            workers: vec![],
            processing_s: None,
            latency_s: None,
            reason: Some(reason.into()),
        };
        self.record("rotorwatch.WindowRecord", "/windows", info.end_ns, &rec)
    }

    pub fn dropped(&mut self, start_s: f64, end_s: f64, end_ns: u64, speed_rpm: f64, reason: &str) {
        let rec = WindowRecord {
            seq: None,
            status: "dropped",
            start_s,
            end_s,
            speed_rpm,
            state: None,
            workers: vec![],
            processing_s: None,
            latency_s: None,
            reason: Some(reason.into()),
        };
        self.record("rotorwatch.WindowRecord", "/windows", end_ns, &rec)
    }

    pub fn counters(&mut self, c: &Counters, time_ns: u64) {
        self.record("rotorwatch.Counters", "/counters", time_ns, c)
    }

    pub fn source_event(&mut self, e: &SourceEvent, time_ns: u64) {
        self.record("rotorwatch.SourceEvent", "/source", time_ns, e)
    }

    /// A storage event on `/storage`.
    pub fn storage_event(&mut self, e: &StorageEvent, time_ns: u64) {
        let v = match e {
            StorageEvent::Fault { kind, message } => {
                json!({"event": "fault", "kind": kind.name(), "message": message, "path": null, "bytes": null})
            }
            StorageEvent::Resumed { kind, message } => {
                json!({"event": "resumed", "kind": kind.name(), "message": message, "path": null, "bytes": null})
            }
            StorageEvent::Deleted(d) => {
                json!({"event": "deleted", "kind": null, "message": d.reason, "path": d.path.display().to_string(), "bytes": d.bytes})
            }
        };
        self.put(Record::json(
            "rotorwatch.StorageEvent",
            "/storage",
            time_ns,
            v,
        ));
    }

    fn record<T: Serialize>(&mut self, schema: &'static str, topic: &str, time_ns: u64, v: &T) {
        self.put(Record::json(schema, topic, time_ns, to_value(v)));
    }
}

#[cfg(test)]
mod tests {

    #[test]
    fn the_shipped_foxglove_layout_reads_topics_the_live_view_advertises() {
        let layout: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(concat!(
                env!("CARGO_MANIFEST_DIR"),
                "/deploy/foxglove-layout.json"
            ))
            .unwrap(),
        )
        .unwrap();
        let chans: Vec<crate::source::ChannelInfo> = ["disk2_x", "disk2_y"]
            .map(|n| crate::source::ChannelInfo {
                name: n.into(),
                units: "m".into(),
                location: String::new(),
            })
            .to_vec();
        let mut advertised: Vec<String> = RecordEncoder::topics(&["disk2_x".to_string()], true)
            .into_iter()
            .map(|t| t.0)
            .collect();
        advertised.extend(
            super::super::live_view::WaveformTap::new(&chans, 8192.0, 1024.0)
                .topics()
                .into_iter()
                .map(|t| t.0),
        );
        let mut used = Vec::new();
        for panel in layout["configById"].as_object().unwrap().values() {
            for v in [
                &panel["topicToRender"],
                &panel["imageMode"]["imageTopic"],
                &panel["topicPath"],
            ] {
                used.extend(v.as_str().map(String::from));
            }
            used.extend(
                panel["paths"]
                    .as_array()
                    .into_iter()
                    .flatten()
                    .filter_map(|p| p["value"].as_str())
                    .map(|p| p.split('.').next().unwrap().to_string()),
            );
        }
        assert!(used.len() >= 8, "{used:?}");
        for t in &used {
            assert!(
                advertised.contains(t),
                "the layout reads {t}, which the live view does not advertise: {advertised:?}"
            );
        }
    }

    use super::*;
}
