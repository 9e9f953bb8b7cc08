//! The alert: one type, one level vocabulary. Every shape an alert takes is derived here from
//! [`Alert`]: the iceoryx2 payload ([`AlertMsg`], `rotorwatch::AlertV2`), the JSON that
//! results.mcap's `/alerts` holds and `rotorwatch alerts` prints (with its JSON Schema), and the
//! `foxglove.Log` line on `/alerts/log`.
//!
//! - `kind`: what happened: `raised` (a level was entered), `cleared`, `not_ok` (the channel's
//!   data turned bad, its alarms suppressed), `ok` (good again), `learned` (a speed band's
//!   baseline finished), `failed_window` (a window could not be analysed; channel `*`),
//!   `bearing` (a bearing defect named: `defect` says which, `evidence` the envelope lines),
//!   `learning` (a steady speed without a learned band: its band starts learning),
//!   `transient` (a run-up or coast-down departed from the healthy one: `rpm` is where it
//!   departs most near half the first critical, or most overall; `message` names both speeds).
//! - `evidence`: what a raised level rests on, one reading per line (for a crack alert the 2X
//!   line's excess over its floor, the ridge coherence, FFT and CWT 2X, the deviation); not
//!   carried by the iceoryx2 payload, like `message`.
//! - `level`: the channel's alarm level after the event: `learning`, `normal`, `alert`, `danger`.
//!   A `not_ok` or `ok` event carries the level the channel keeps (a latched danger stays
//!   danger); only `raised` enters it, which is what the log severity follows.
//! - `voted`: the event is the x/y vote of two channels (`channel` is then `x+y`).
//! - `imfs`: the IMFs of the rotor band, numbered from 1 as in the paper and `analyze`.
//! - `cause`: a `raised` (or `explained`) alert's causes, most likely first: crack,
//!   misalignment, unbalance or bearing,
//!   each with its share of the evidence, its misfit (chi2 for dof) and the readings it rests
//!   on ([`crate::monitor::cause`]); the iceoryx2 payload carries the first cause's code (its
//!   share, misfit and evidence are then null and empty).

use serde::{Deserialize, Serialize};

use crate::dsp::bearing::Defect;
use crate::ipc::{self, AlertMsg};
use crate::monitor::cause::{Cause, RankedCause};
use crate::monitor::vocabulary;
pub use crate::monitor::vocabulary::{level_code, level_from_code, level_name, AlertKind};
use crate::monitor::{Event, Level};

/// The channel name of storage-state alerts.
pub const STORAGE_CHANNEL: &str = "storage";

/// Every level, lowest first (the vocabulary's order).
pub const LEVELS: [Level; 4] = {
    let mut all = [Level::Learning; 4];
    let mut i = 0;
    while i < all.len() {
        all[i] = vocabulary::LEVELS[i].level;
        i += 1;
    }
    all
};

/// One alert: a header (the run's sequence, the rig, when it was decided and what data it is
/// about, the depth estimate of a `depth` alert, the numbers' convention) and the event it
/// reports ([`Event`]: channel, kind, level, window, readings, evidence, causes, message), read
/// through as `alert.channel` and the like. Amplitudes in m (the channel's SI units), phases in
/// degrees against the keyphasor (or the 1X without one), times of the window in s from the
/// start of the source.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Alert {
    /// Per run, from 1.
    pub sequence: u64,
    pub rig: String,
    /// When the decision was made: wall-clock Unix time, ns.
    pub decision_time_ns: u64,
    /// The data it is about: the end of the window on the source clock, ns (Unix ns for live and
    /// twin sources, the recording's clock for a replay); set when the alert is emitted.
    pub data_time_ns: u64,
    /// A `depth` alert's crack depth from the twin's sensitivity table (`[depth]`), ratio of the
    /// shaft diameter with its 95 % interval; null for every other kind. Not carried by the
    /// iceoryx2 payload, which says only that a `depth` alert came.
    #[serde(default)]
    pub depth_estimate: Option<crate::monitor::depth::DepthEstimate>,
    /// What the numbers mean ([`ALERT_CONVENTION`]), so a consumer of the JSON need not guess.
    #[serde(default = "convention")]
    pub convention: String,
    /// What happened. `message`, `evidence` and the causes' shares and evidence are not carried
    /// by the iceoryx2 payload (empty or null when read from it).
    #[serde(flatten)]
    pub event: Event,
}

impl std::ops::Deref for Alert {
    type Target = Event;
    fn deref(&self) -> &Event {
        &self.event
    }
}

impl std::ops::DerefMut for Alert {
    fn deref_mut(&mut self) -> &mut Event {
        &mut self.event
    }
}

/// The amplitude and phase convention of every alert's numbers.
pub const ALERT_CONVENTION: &str = "amp_1x, amp_2x, baseline_2x, deviation, radius, fft_2x: 0-pk in the channel's units (SI: m, m/s, m/s^2, or g); phase_2x_deg, baseline_2x_phase_deg: arg(v) in degrees in x = |v| cos(k theta + arg v), theta the shaft angle from the keyphasor mark (the 2X against the 1X without one), the phase lag is -arg(v); start_s, end_s from the source's start";

fn convention() -> String {
    ALERT_CONVENTION.into()
}

/// The code in [`AlertMsg::defect`]: 0 none, then [`Defect::ALL`] from 1.
pub fn defect_code(d: Option<Defect>) -> u8 {
    d.and_then(|d| Defect::ALL.iter().position(|&x| x == d))
        .map_or(0, |i| i as u8 + 1)
}

fn defect_from_code(c: u8) -> Result<Option<Defect>, u8> {
    match c {
        0 => Ok(None),
        _ => Defect::ALL.get(c as usize - 1).copied().map(Some).ok_or(c),
    }
}

impl Alert {
    /// The alert of a tracker event.
    pub fn from_event(sequence: u64, rig: &str, e: &Event, time_ns: u64) -> Self {
        Alert {
            sequence,
            rig: rig.into(),
            decision_time_ns: time_ns,
            data_time_ns: 0,
            depth_estimate: None,
            convention: convention(),
            event: e.clone(),
        }
    }

    /// An alert about the run rather than a channel's vibration: no readings, only what happened.
    #[allow(clippy::too_many_arguments)]
    fn event_only(
        sequence: u64,
        rig: &str,
        channel: &str,
        kind: AlertKind,
        level: Level,
        window_seq: u64,
        start_s: f64,
        end_s: f64,
        message: String,
        time_ns: u64,
    ) -> Self {
        let event = Event::about(channel, kind, level, (window_seq, start_s, end_s), message);
        Self::from_event(sequence, rig, &event, time_ns)
    }

    /// A window that could not be analysed.
    #[allow(clippy::too_many_arguments)]
    pub fn failed_window(
        sequence: u64,
        rig: &str,
        window_seq: u64,
        start_s: f64,
        end_s: f64,
        level: Level,
        reason: &str,
        time_ns: u64,
    ) -> Self {
        let message = format!("window {window_seq} ({start_s:.1}-{end_s:.1} s) failed: {reason}");
        Self::event_only(
            sequence,
            rig,
            "*",
            AlertKind::FailedWindow,
            level,
            window_seq,
            start_s,
            end_s,
            message,
            time_ns,
        )
    }

    /// The state of the run's storage (channel `storage`): `not_ok` when writing results or
    /// raw data fails (analysis and alerts go on), `ok` when it resumes.
    #[allow(clippy::too_many_arguments)]
    pub fn storage(
        sequence: u64,
        rig: &str,
        ok: bool,
        window_seq: u64,
        end_s: f64,
        level: Level,
        message: &str,
        time_ns: u64,
    ) -> Self {
        let kind = if ok { AlertKind::Ok } else { AlertKind::NotOk };
        Self::event_only(
            sequence,
            rig,
            STORAGE_CHANNEL,
            kind,
            level,
            window_seq,
            end_s,
            end_s,
            message.into(),
            time_ns,
        )
    }

    /// The iceoryx2 payload.
    pub fn to_msg(&self) -> AlertMsg {
        let mut imfs = [0u8; 16];
        for (i, &k) in self.imfs.iter().take(16).enumerate() {
            imfs[i] = k.min(255) as u8;
        }
        AlertMsg {
            sequence: self.sequence,
            window_seq: self.window_seq,
            decision_time_ns: self.decision_time_ns,
            data_time_ns: self.data_time_ns,
            start_s: self.start_s,
            end_s: self.end_s,
            rpm: self.rpm,
            amp_1x: self.amp_1x,
            amp_2x: self.amp_2x,
            phase_2x_deg: self.phase_2x_deg,
            baseline_2x: self.baseline_2x,
            baseline_2x_phase_deg: self.baseline_2x_phase_deg,
            deviation: self.deviation,
            radius: self.radius,
            ratio: self.ratio,
            fft_2x: self.fft_2x,
            imfs,
            imf_count: self.imfs.len().min(16) as u8,
            kind: self.kind.code(),
            level: level_code(self.level),
            voted: u8::from(self.voted),
            defect: defect_code(self.defect),
            cause: Cause::code(self.cause.first().map(|c| c.cause)),
            _pad: [0; 2],
            channel: ipc::name_bytes(&self.channel),
            rig: ipc::name_bytes(&self.rig),
        }
    }

    /// The alert an iceoryx2 payload carries (without its message), or why it is not one.
    pub fn from_msg(m: &AlertMsg) -> Result<Self, String> {
        let kind = AlertKind::from_code(m.kind)
            .ok_or_else(|| format!("alert {}: unknown kind code {}", m.sequence, m.kind))?;
        let level = level_from_code(m.level)
            .ok_or_else(|| format!("alert {}: unknown level code {}", m.sequence, m.level))?;
        let event = Event {
            channel: ipc::name_str(&m.channel),
            voted: m.voted != 0,
            kind,
            level,
            window_seq: m.window_seq,
            start_s: m.start_s,
            end_s: m.end_s,
            rpm: m.rpm,
            amp_1x: m.amp_1x,
            amp_2x: m.amp_2x,
            phase_2x_deg: m.phase_2x_deg,
            baseline_2x: m.baseline_2x,
            baseline_2x_phase_deg: m.baseline_2x_phase_deg,
            deviation: m.deviation,
            radius: m.radius,
            ratio: m.ratio,
            fft_2x: m.fft_2x,
            imfs: m.imfs[..(m.imf_count as usize).min(16)]
                .iter()
                .map(|&k| k as usize)
                .collect(),
            defect: defect_from_code(m.defect)
                .map_err(|c| format!("alert {}: unknown defect code {c}", m.sequence))?,
            evidence: vec![],
            // The payload names the first cause only; its share and evidence stay in the files.
            cause: Cause::from_code(m.cause)
                .map_err(|c| format!("alert {}: unknown cause code {c}", m.sequence))?
                .map(|cause| RankedCause {
                    cause,
                    share: f64::NAN,
                    chi2: f64::NAN,
                    dof: 0,
                    evidence: String::new(),
                })
                .into_iter()
                .collect(),
            message: String::new(),
        };
        Ok(Alert {
            decision_time_ns: m.decision_time_ns,
            data_time_ns: m.data_time_ns,
            ..Self::from_event(m.sequence, &ipc::name_str(&m.rig), &event, 0)
        })
    }

    pub fn to_json(&self) -> serde_json::Value {
        serde_json::to_value(self).expect("an alert serialises")
    }

    /// foxglove.Log severity: 2 info, 3 warning, 4 error. Only a raised level or a failed window
    /// warns; a channel that is merely in a latched level when its data comes back does not.
    pub fn log_level(&self) -> u8 {
        match (self.kind, self.level) {
            (AlertKind::Raised | AlertKind::Bearing | AlertKind::Transient, Level::Danger) => 4,
            (AlertKind::Raised | AlertKind::Bearing | AlertKind::Transient, _)
            | (AlertKind::NotOk, _)
            | (AlertKind::FailedWindow, _) => 3,
            _ => 2,
        }
    }

    /// The JSON Schema of [`Alert::to_json`] (draft 2020-12), title `rotorwatch.Alert`.
    pub fn json_schema() -> serde_json::Value {
        let num = serde_json::json!({"type": "number"});
        let mut props = serde_json::Map::new();
        for k in [
            "start_s",
            "end_s",
            "rpm",
            "amp_1x",
            "amp_2x",
            "phase_2x_deg",
            "baseline_2x",
            "baseline_2x_phase_deg",
            "deviation",
            "radius",
            "ratio",
            "fft_2x",
        ] {
            props.insert(k.into(), num.clone());
        }
        for k in ["sequence", "window_seq", "decision_time_ns", "data_time_ns"] {
            props.insert(
                k.into(),
                serde_json::json!({"type": "integer", "minimum": 0}),
            );
        }
        props.insert("rig".into(), serde_json::json!({"type": "string"}));
        props.insert("channel".into(), serde_json::json!({"type": "string"}));
        props.insert("message".into(), serde_json::json!({"type": "string"}));
        props.insert("voted".into(), serde_json::json!({"type": "boolean"}));
        props.insert("kind".into(), serde_json::json!({"type": "string", "enum": AlertKind::ALL.iter().map(|k| k.name()).collect::<Vec<_>>()}));
        props.insert("level".into(), serde_json::json!({"type": "string", "enum": LEVELS.iter().map(|&l| level_name(l)).collect::<Vec<_>>()}));
        props.insert(
            "imfs".into(),
            serde_json::json!({"type": "array", "items": {"type": "integer", "minimum": 1}}),
        );
        props.insert("defect".into(), serde_json::json!({"type": ["string", "null"], "enum": ["outer_race", "inner_race", "rolling_element", "cage", null]}));
        props.insert(
            "evidence".into(),
            serde_json::json!({"type": "array", "items": {"type": "string"}}),
        );
        let cause = serde_json::json!({"type": "object", "properties": {
            "cause": {"type": "string", "enum": Cause::ALL.iter().map(|c| c.name()).collect::<Vec<_>>()},
            "share": {"type": ["number", "null"]}, "chi2": {"type": ["number", "null"]}, "dof": {"type": "integer", "minimum": 0}, "evidence": {"type": "string"}},
            "required": ["cause", "share", "chi2", "dof", "evidence"], "additionalProperties": false});
        props.insert(
            "cause".into(),
            serde_json::json!({"type": "array", "items": cause}),
        );
        let bound = serde_json::json!({"type": "number", "minimum": 0});
        props.insert("depth_estimate".into(), serde_json::json!({"type": ["object", "null"], "properties": {
            "depth": bound, "lo": bound, "hi": bound, "misfit": bound, "beyond_table": {"type": "boolean"}},
            "required": ["depth", "lo", "hi", "misfit", "beyond_table"], "additionalProperties": false}));
        props.insert("convention".into(), serde_json::json!({"type": "string"}));
        let required: Vec<String> = props.keys().cloned().collect();
        serde_json::json!({"$schema": "https://json-schema.org/draft/2020-12/schema", "title": "rotorwatch.Alert", "type": "object", "properties": props, "required": required, "additionalProperties": false})
    }
}

/// The alert vocabulary for consumers in other languages (examples/alert_vocabulary.json):
/// the kinds with their codes, meanings and fields, the levels, defect and cause codes, and
/// the iceoryx2 payload's type name, size and layout.
pub fn vocabulary_json() -> serde_json::Value {
    use serde_json::json;
    let kinds: Vec<_> = vocabulary::KINDS
        .iter()
        .map(|k| json!({"name": k.name, "code": k.code, "description": k.description, "fields": k.fields}))
        .collect();
    let levels: Vec<_> = vocabulary::LEVELS
        .iter()
        .map(|l| json!({"name": l.name, "code": l.code}))
        .collect();
    let coded = |names: Vec<serde_json::Value>| -> Vec<serde_json::Value> {
        std::iter::once(json!({"name": null, "code": 0}))
            .chain(
                names
                    .into_iter()
                    .zip(1u8..)
                    .map(|(n, c)| json!({"name": n, "code": c})),
            )
            .collect()
    };
    let layout: Vec<_> = ipc::ALERT_MSG_LAYOUT
        .iter()
        .map(|(n, t, c)| json!([n, t, c]))
        .collect();
    json!({
        "generated_by": "cargo test (pipeline::alert): keep equal to monitor::vocabulary and ipc::ALERT_MSG_LAYOUT",
        "header_fields": vocabulary::HEADER_FIELDS,
        "kinds": kinds,
        "levels": levels,
        "defects": coded(Defect::ALL.iter().map(|d| json!(d)).collect()),
        "causes": coded(Cause::ALL.iter().map(|c| json!(c.name())).collect()),
        "payload": {
            "service": "rotorwatch/<rig>/alert",
            "type_name": "rotorwatch::AlertV2",
            "size": std::mem::size_of::<AlertMsg>(),
            "history": ipc::ALERT_HISTORY,
            "fields": layout,
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn event() -> Event {
        Event {
            channel: "disk2_x".into(),
            kind: AlertKind::Raised,
            level: Level::Danger,
            voted: false,
            window_seq: 7,
            start_s: 28.0,
            end_s: 32.0,
            rpm: 2000.0,
            amp_1x: 4e-6,
            amp_2x: 1e-6,
            phase_2x_deg: 30.0,
            baseline_2x: 0.5e-6,
            baseline_2x_phase_deg: 10.0,
            deviation: 0.6e-6,
            radius: 0.1e-6,
            ratio: 0.25,
            fft_2x: 0.9e-6,
            imfs: vec![3, 4],
            defect: None,
            evidence: vec!["2X line 30 dB".into()],
            cause: vec![
                RankedCause {
                    cause: Cause::Crack,
                    share: 0.9,
                    chi2: 20.0,
                    dof: 24,
                    evidence: "crack: an own 2X".into(),
                },
                RankedCause {
                    cause: Cause::Misalignment,
                    share: 0.1,
                    chi2: 60.0,
                    dof: 30,
                    evidence: "misalignment".into(),
                },
            ],
            message: "m".into(),
        }
    }

    #[test]
    fn every_shape_derives_from_the_one_alert() {
        let a = Alert::from_event(3, "rig1", &event(), 99);
        assert_eq!(a.imfs, vec![3, 4], "the event's IMFs, numbered from 1");
        let back = Alert::from_msg(&a.to_msg()).unwrap();
        // The payload carries the first cause's code only: its share and misfit come back null.
        assert_eq!(
            back.cause
                .iter()
                .map(|c| (c.cause, c.share.is_nan()))
                .collect::<Vec<_>>(),
            vec![(Cause::Crack, true)]
        );
        let (mut x, mut y) = (back.clone(), a.clone());
        x.cause.clear();
        (y.message, y.evidence, y.cause) = (String::new(), vec![], vec![]);
        assert_eq!(x, y, "the payload carries all else");
        let again: Alert = serde_json::from_value(back.to_json()).unwrap();
        assert_eq!(
            (again.cause.len(), again.cause[0].chi2.is_nan()),
            (1, true),
            "a null share reads back"
        );
        let b = Alert::from_event(
            4,
            "rig1",
            &Event {
                kind: AlertKind::Bearing,
                defect: Some(Defect::InnerRace),
                ..event()
            },
            99,
        );
        assert_eq!(
            Alert::from_msg(&b.to_msg()).unwrap().defect,
            Some(Defect::InnerRace)
        );
        assert_eq!(b.to_json()["defect"], "inner_race");
        let j = a.to_json();
        assert_eq!(
            (j["kind"].as_str(), j["level"].as_str()),
            (Some("raised"), Some("danger"))
        );
        let parsed: Alert = serde_json::from_value(j.clone()).unwrap();
        assert_eq!(parsed, a);
        // The schema names every field the JSON has, and nothing else.
        let schema = Alert::json_schema();
        let props = schema["properties"].as_object().unwrap();
        assert_eq!(
            props.keys().collect::<Vec<_>>(),
            j.as_object().unwrap().keys().collect::<Vec<_>>()
        );
        for k in AlertKind::ALL {
            assert_eq!(AlertKind::from_code(k.code()), Some(k));
        }
        for l in LEVELS {
            assert_eq!(level_from_code(level_code(l)), Some(l));
        }
    }

    #[test]
    fn data_ok_again_in_a_latched_danger_is_info_not_a_new_danger() {
        let ok = Alert::from_event(
            1,
            "r",
            &Event {
                kind: AlertKind::Ok,
                ..event()
            },
            0,
        );
        assert_eq!(
            (ok.kind, ok.level, ok.log_level()),
            (AlertKind::Ok, Level::Danger, 2)
        );
        let raised = Alert::from_event(2, "r", &event(), 0);
        assert_eq!(raised.log_level(), 4);
        assert_eq!(
            Alert::failed_window(3, "r", 4, 16.0, 20.0, Level::Normal, "worker 0 panicked", 0)
                .log_level(),
            3
        );
    }

    #[test]
    fn a_payload_with_unknown_codes_is_an_error_naming_the_code() {
        let mut m = Alert::from_event(3, "rig1", &event(), 99).to_msg();
        m.kind = 42;
        assert!(Alert::from_msg(&m).unwrap_err().contains("42"));
        let mut m = Alert::from_event(3, "rig1", &event(), 99).to_msg();
        m.cause = 7;
        assert!(Alert::from_msg(&m).unwrap_err().contains("cause code 7"));
    }

    /// `path` (from the crate root) holds `want`; otherwise `path.new` is written with it.
    fn generated(path: &str, want: &str) {
        let full = format!("{}/{path}", env!("CARGO_MANIFEST_DIR"));
        if std::fs::read_to_string(&full).unwrap_or_default() != want {
            std::fs::write(format!("{full}.new"), want).unwrap();
            panic!("{path} differs from the vocabulary: {path}.new is what it says");
        }
    }

    #[test]
    fn the_generated_vocabulary_files_are_the_tables() {
        generated("docs/alert-kinds.md", &vocabulary::kinds_markdown());
        let json = serde_json::to_string_pretty(&vocabulary_json()).unwrap() + "\n";
        generated("examples/alert_vocabulary.json", &json);
        // Every field a kind lists is a field of the alert.
        let schema = Alert::json_schema();
        for k in &vocabulary::KINDS {
            for f in k.fields.iter().chain(vocabulary::HEADER_FIELDS) {
                assert!(
                    schema["properties"].get(*f).is_some(),
                    "{}: no field {f}",
                    k.name
                );
            }
        }
    }
}
