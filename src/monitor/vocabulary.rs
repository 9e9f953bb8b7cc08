//! The alert vocabulary, written once: every alert kind with its name, its code in the
//! iceoryx2 payload, what it means and which of the alert's fields it fills ([`KINDS`]), and
//! the levels with their names and codes ([`LEVELS`]). The JSON Schema's enums, the payload's
//! codes, the docs' table (docs/alert-kinds.md) and the Python consumer's vocabulary
//! (examples/alert_vocabulary.json) are all generated from these tables.

use serde::{Deserialize, Serialize};

use super::Level;

/// What an alert says happened.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AlertKind {
    Raised,
    Cleared,
    NotOk,
    Ok,
    Learned,
    FailedWindow,
    Bearing,
    Learning,
    Transient,
    Depth,
    Explained,
}

/// One alert kind: its name (JSON), code (iceoryx2 payload), meaning and the fields it fills
/// beyond the header every alert has ([`HEADER_FIELDS`]); the others keep their zero values.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KindSpec {
    pub kind: AlertKind,
    pub name: &'static str,
    pub code: u8,
    pub description: &'static str,
    pub fields: &'static [&'static str],
}

/// Fields every alert fills.
pub const HEADER_FIELDS: &[&str] = &[
    "sequence",
    "rig",
    "channel",
    "kind",
    "level",
    "window_seq",
    "decision_time_ns",
    "data_time_ns",
    "start_s",
    "end_s",
    "message",
    "convention",
];

/// The window's readings, which every kind that the tracker emits for a channel fills.
const READINGS: [&str; 7] = [
    "rpm",
    "amp_1x",
    "amp_2x",
    "phase_2x_deg",
    "ratio",
    "fft_2x",
    "imfs",
];
const BASELINE: [&str; 4] = [
    "baseline_2x",
    "baseline_2x_phase_deg",
    "deviation",
    "radius",
];

macro_rules! fields {
    ($($group:expr),* ; $($f:literal),*) => {{
        const N: usize = 0 $(+ $group.len())* $(+ { let _ = $f; 1 })*;
        const F: [&str; N] = {
            let mut out = [""; N];
            let mut i = 0;
            $(
                let g = $group;
                let mut j = 0;
                while j < g.len() {
                    out[i] = g[j];
                    i += 1;
                    j += 1;
                }
            )*
            $(
                out[i] = $f;
                i += 1;
            )*
            let _ = i;
            out
        };
        &F
    }};
}

/// Every alert kind, in code order.
pub const KINDS: [KindSpec; 11] = [
    KindSpec {
        kind: AlertKind::Raised,
        name: "raised",
        code: 1,
        description: "A level was entered (alert or danger): the 2X left its baseline's acceptance region, or the sequential rule's evidence crossed its threshold. `cause` ranks crack, misalignment, unbalance and (on housing sensors with bearing evidence) bearing; `evidence` lists what the level rests on.",
        fields: fields!(READINGS, BASELINE; "voted", "evidence", "cause"),
    },
    KindSpec {
        kind: AlertKind::Cleared,
        name: "cleared",
        code: 2,
        description: "A level was left: the channel is back in its acceptance region long enough, or latched alarms were reset (SIGUSR1, the Modbus reset coil).",
        fields: fields!(READINGS, BASELINE; "voted"),
    },
    KindSpec {
        kind: AlertKind::NotOk,
        name: "not_ok",
        code: 3,
        description: "The channel's data turned bad (silent, clipped, out of range; channel `storage`: results or raw data cannot be written): its alarms are suppressed, its level kept.",
        fields: fields!(READINGS;),
    },
    KindSpec {
        kind: AlertKind::Ok,
        name: "ok",
        code: 4,
        description: "The channel's data (or storage) is good again; the level it keeps is reported, a latched danger stays danger.",
        fields: fields!(READINGS;),
    },
    KindSpec {
        kind: AlertKind::Learned,
        name: "learned",
        code: 5,
        description: "A speed band's healthy baseline finished learning (its 2X and scatter), or a sequential or transient model was learned.",
        fields: fields!(READINGS; "baseline_2x", "baseline_2x_phase_deg"),
    },
    KindSpec {
        kind: AlertKind::FailedWindow,
        name: "failed_window",
        code: 6,
        description: "A window could not be analysed (a worker failed or stalled, or the run stopped first); channel `*`.",
        fields: &[],
    },
    KindSpec {
        kind: AlertKind::Bearing,
        name: "bearing",
        code: 7,
        description: "A rolling-element bearing defect: `defect` names the part when the envelope lines separate it, `evidence` lists the lines.",
        fields: fields!(READINGS; "defect", "evidence"),
    },
    KindSpec {
        kind: AlertKind::Learning,
        name: "learning",
        code: 8,
        description: "A steady speed without a learned band: the band starts learning.",
        fields: fields!(READINGS;),
    },
    KindSpec {
        kind: AlertKind::Transient,
        name: "transient",
        code: 9,
        description: "A run-up or coast-down departed from the healthy one: `rpm` is where it departs most near half the first critical speed, or most overall.",
        fields: fields!(READINGS, BASELINE; "evidence"),
    },
    KindSpec {
        kind: AlertKind::Depth,
        name: "depth",
        code: 10,
        description: "A raised crack's depth from the twin's sensitivity table (`[depth]`), with the interval of the depths that fit.",
        fields: fields!(READINGS, BASELINE; "depth_estimate"),
    },
    KindSpec {
        kind: AlertKind::Explained,
        name: "explained",
        code: 11,
        description: "The crack rule would have entered a level, but the cause ranking gives the change to a bearing defect seen on the same housing sensor: no crack alert. `cause` ranks the causes, `evidence` says what the bearing analysis saw; said once per episode.",
        fields: fields!(READINGS, BASELINE; "evidence", "cause"),
    },
];

impl AlertKind {
    pub const ALL: [AlertKind; 11] = {
        let mut all = [AlertKind::Raised; 11];
        let mut i = 0;
        while i < KINDS.len() {
            all[i] = KINDS[i].kind;
            i += 1;
        }
        all
    };

    /// This kind's row of [`KINDS`].
    pub fn spec(self) -> &'static KindSpec {
        KINDS
            .iter()
            .find(|s| s.kind == self)
            .expect("every kind has a row")
    }

    pub fn name(self) -> &'static str {
        self.spec().name
    }

    /// The code in the iceoryx2 payload's `kind`.
    pub fn code(self) -> u8 {
        self.spec().code
    }

    pub fn from_code(c: u8) -> Option<Self> {
        KINDS.iter().find(|s| s.code == c).map(|s| s.kind)
    }
}

/// One alarm level: its name (JSON) and code (iceoryx2 payload).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LevelSpec {
    pub level: Level,
    pub name: &'static str,
    pub code: u8,
}

/// Every level, lowest first.
pub const LEVELS: [LevelSpec; 4] = [
    LevelSpec {
        level: Level::Learning,
        name: "learning",
        code: 0,
    },
    LevelSpec {
        level: Level::Normal,
        name: "normal",
        code: 1,
    },
    LevelSpec {
        level: Level::Alert,
        name: "alert",
        code: 2,
    },
    LevelSpec {
        level: Level::Danger,
        name: "danger",
        code: 3,
    },
];

fn level_spec(l: Level) -> &'static LevelSpec {
    LEVELS
        .iter()
        .find(|s| s.level == l)
        .expect("every level has a row")
}

pub fn level_name(l: Level) -> &'static str {
    level_spec(l).name
}

pub fn level_code(l: Level) -> u8 {
    level_spec(l).code
}

pub fn level_from_code(c: u8) -> Option<Level> {
    LEVELS.iter().find(|s| s.code == c).map(|s| s.level)
}

pub fn level_from_name(n: &str) -> Option<Level> {
    LEVELS.iter().find(|s| s.name == n).map(|s| s.level)
}

/// The docs' table of alert kinds (docs/alert-kinds.md).
pub fn kinds_markdown() -> String {
    let mut s = String::from(
        "# Alert kinds\n\nGenerated from `monitor::vocabulary::KINDS` (a test keeps this page equal to \
         it). Every alert carries the header fields ",
    );
    s += &HEADER_FIELDS
        .iter()
        .map(|f| format!("`{f}`"))
        .collect::<Vec<_>>()
        .join(", ");
    s += "; each kind fills the fields listed, the rest keep their zero values (0, empty, null).\n\n";
    s += "| kind | code | meaning | fields |\n|---|---|---|---|\n";
    for k in &KINDS {
        let fields = if k.fields.is_empty() {
            "(header only)".to_string()
        } else {
            k.fields
                .iter()
                .map(|f| format!("`{f}`"))
                .collect::<Vec<_>>()
                .join(", ")
        };
        s += &format!(
            "| `{}` | {} | {} | {} |\n",
            k.name, k.code, k.description, fields
        );
    }
    s += "\n## Levels\n\n| level | code |\n|---|---|\n";
    for l in &LEVELS {
        s += &format!("| `{}` | {} |\n", l.name, l.code);
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn codes_and_names_are_unique_and_round_trip() {
        for (i, k) in KINDS.iter().enumerate() {
            assert_eq!(k.code as usize, i + 1, "codes in order from 1");
            assert_eq!(AlertKind::from_code(k.code), Some(k.kind));
            assert_eq!(k.kind.name(), k.name);
            let json = serde_json::to_value(k.kind).unwrap();
            assert_eq!(json, k.name, "serde's name is the table's");
            assert!(!k.description.is_empty());
            let mut f = k.fields.to_vec();
            f.sort();
            f.dedup();
            assert_eq!(f.len(), k.fields.len(), "{}: a field listed twice", k.name);
            assert!(k.fields.iter().all(|f| !HEADER_FIELDS.contains(f)));
        }
        assert_eq!(AlertKind::from_code(0), None);
        assert_eq!(AlertKind::from_code(KINDS.len() as u8 + 1), None);
        for l in &LEVELS {
            assert_eq!(level_from_code(level_code(l.level)), Some(l.level));
            assert_eq!(level_from_name(level_name(l.level)), Some(l.level));
        }
    }
}
