//! The run index (`index.json` in a run directory): every raw and results file the run wrote,
//! in order, with its data-time span, size and state, plus the files retention deleted. Readers
//! (`report`, `inspect`, `run --replay`) take a run directory and read its files in index order
//! through [`files_of`].
//!
//! The index is rewritten atomically (a synced temporary file renamed over it) whenever a file is
//! opened, finished or deleted, so a crash leaves the last complete index; a file the index
//! still lists as `open` after a crash is readable up to its last complete chunk.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::RecordingError;

pub const INDEX_FILE: &str = "index.json";
/// An index larger than this is refused unread (a year of hourly raw files is about 2 MB).
const MAX_INDEX_BYTES: u64 = 64 << 20;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FileKind {
    Raw,
    Results,
}

impl FileKind {
    pub fn name(self) -> &'static str {
        match self {
            FileKind::Raw => "raw",
            FileKind::Results => "results",
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FileState {
    /// Being written (or the run died while writing it: readable to its last chunk).
    Open,
    Finished,
    /// A write failed (disk full, I/O error) and it could not be finished: readable to its last
    /// complete chunk.
    Unfinished,
    /// Deleted by retention (see [`RunIndex::deletions`]).
    Deleted,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IndexedFile {
    pub kind: FileKind,
    /// File name inside the run directory.
    pub name: String,
    /// Data time of the first and last message, Unix ns (or the recording's clock on a replay).
    pub first_ns: Option<u64>,
    pub last_ns: Option<u64>,
    pub bytes: u64,
    pub state: FileState,
}

/// A file deleted by retention: what, why and when (wall clock, Unix ns).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Deletion {
    pub path: PathBuf,
    pub bytes: u64,
    pub reason: String,
    pub at_unix_ns: u64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunIndex {
    pub format: String,
    pub version: u32,
    pub rig: String,
    /// Wall-clock start of the run, Unix ns.
    pub run_start_unix_ns: u64,
    /// What the data times are: "unix_ns" (live and twin sources) or "recording" (a replay
    /// keeps its recording's own clock).
    pub timebase: String,
    pub source: String,
    pub files: Vec<IndexedFile>,
    /// Files (of this run or older runs under the same parent) that this run's retention deleted.
    pub deletions: Vec<Deletion>,
}

impl RunIndex {
    pub fn new(rig: &str, run_start_unix_ns: u64, timebase: &str, source: &str) -> Self {
        Self {
            format: "rotorwatch.run_index".into(),
            version: 1,
            rig: rig.into(),
            run_start_unix_ns,
            timebase: timebase.into(),
            source: source.into(),
            files: vec![],
            deletions: vec![],
        }
    }

    pub fn load(dir: &Path) -> Result<Self, RecordingError> {
        let path = dir.join(INDEX_FILE);
        let io = |source| RecordingError::Io {
            path: path.clone(),
            source,
        };
        let len = std::fs::metadata(&path).map_err(io)?.len();
        if len > MAX_INDEX_BYTES {
            return Err(RecordingError::Malformed {
                path: path.clone(),
                what: format!("the run index is {len} bytes, more than {MAX_INDEX_BYTES}"),
            });
        }
        let text = std::fs::read_to_string(&path).map_err(io)?;
        let ix: RunIndex = serde_json::from_str(&text).map_err(|e| RecordingError::Malformed {
            path: path.clone(),
            what: format!("not a run index: {e}"),
        })?;
        if ix.format != "rotorwatch.run_index" || ix.version != 1 {
            return Err(RecordingError::Malformed { path, what: format!("run index format {:?} version {}, this rotorwatch reads rotorwatch.run_index 1", ix.format, ix.version) });
        }
        Ok(ix)
    }

    /// Writes `dir/index.json` atomically and durably (0640).
    pub fn save(&self, dir: &Path) -> Result<(), RecordingError> {
        let text = serde_json::to_string_pretty(self).expect("the index serialises");
        super::write_atomic(&dir.join(INDEX_FILE), text.as_bytes()).map_err(|source| {
            RecordingError::Io {
                path: dir.join(INDEX_FILE),
                source,
            }
        })
    }

    pub fn file_mut(&mut self, name: &str) -> Option<&mut IndexedFile> {
        self.files.iter_mut().find(|f| f.name == name)
    }
}

/// The files of `kind` that `path` names, in order: the file itself, or for a run directory
/// the files its index lists (that still exist), or for an older run directory without an
/// index its single `raw.mcap` / `results.mcap`.
pub fn files_of(path: &Path, kind: FileKind) -> Result<Vec<PathBuf>, RecordingError> {
    if !path.is_dir() {
        return Ok(vec![path.to_path_buf()]);
    }
    if !path.join(INDEX_FILE).exists() {
        let single = path.join(format!("{}.mcap", kind.name()));
        if single.exists() {
            return Ok(vec![single]);
        }
        return Err(RecordingError::Malformed {
            path: path.into(),
            what: format!(
                "a directory without a run index ({INDEX_FILE}) or {}.mcap",
                kind.name()
            ),
        });
    }
    let ix = RunIndex::load(path)?;
    let files: Vec<PathBuf> = ix
        .files
        .iter()
        .filter(|f| f.kind == kind && f.state != FileState::Deleted)
        .map(|f| path.join(&f.name))
        .filter(|p| p.exists())
        .collect();
    if files.is_empty() {
        return Err(RecordingError::Malformed {
            path: path.into(),
            what: format!("the run index lists no {} file that exists", kind.name()),
        });
    }
    Ok(files)
}

/// `kind-YYYYMMDDTHHMMSS.mmmZ.mcap` for a file whose first data is at `t_ns` (Unix ns).
pub fn file_name(kind: FileKind, t_ns: u64) -> String {
    format!("{}-{}.mcap", kind.name(), utc_name(t_ns))
}

/// `YYYYMMDDTHHMMSS.mmmZ` of Unix ns (before 2001 it is a recording's own clock, still sortable).
pub fn utc_name(t_ns: u64) -> String {
    let secs = (t_ns / 1_000_000_000) as i64;
    let ms = (t_ns / 1_000_000) % 1000;
    let (days, rem) = (secs.div_euclid(86400), secs.rem_euclid(86400));
    let (y, m, d) = civil(days);
    format!(
        "{y:04}{m:02}{d:02}T{:02}{:02}{:02}.{ms:03}Z",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}

/// `YYYY-MM-DDTHH:MM:SS.mmmZ` of Unix ns, for people.
pub fn utc_text(t_ns: u64) -> String {
    let n = utc_name(t_ns);
    format!(
        "{}-{}-{}T{}:{}:{}Z",
        &n[0..4],
        &n[4..6],
        &n[6..8],
        &n[9..11],
        &n[11..13],
        &n[13..19]
    )
}

/// Civil date of days since 1970-01-01 (Howard Hinnant's algorithm).
pub fn civil(days: i64) -> (i64, i64, i64) {
    let z = days + 719468;
    let era = z.div_euclid(146097);
    let doe = z - era * 146097;
    let yoe = (doe - doe / 1460 + doe / 36524 - doe / 146096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    (yoe + era * 400 + i64::from(m <= 2), m, d)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_sort_by_time_and_read_as_utc() {
        assert_eq!(
            utc_text(1_700_000_000_123_000_000),
            "2023-11-14T22:13:20.123Z"
        );
        assert_eq!(utc_name(0), "19700101T000000.000Z");
        // 2026-12-16 23:35:59.123 UTC.
        assert_eq!(utc_name(1_797_464_159_123_000_000), "20261216T233559.123Z");
        assert!(file_name(FileKind::Raw, 5_000_000_000) < file_name(FileKind::Raw, 60_000_000_000));
        assert_eq!(civil(-1), (1969, 12, 31));
        assert_eq!(civil(11016), (2000, 2, 29));
    }

    #[test]
    fn an_index_round_trips_lists_existing_files_in_order_and_refuses_garbage() {
        let d = std::env::temp_dir().join(format!("rw-index-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        let mut ix = RunIndex::new("rig1", 7, "unix_ns", "twin");
        for (k, n, s) in [
            (FileKind::Raw, "raw-a.mcap", FileState::Finished),
            (FileKind::Results, "results-a.mcap", FileState::Open),
            (FileKind::Raw, "raw-b.mcap", FileState::Deleted),
            (FileKind::Raw, "raw-c.mcap", FileState::Open),
        ] {
            ix.files.push(IndexedFile {
                kind: k,
                name: n.into(),
                first_ns: Some(1),
                last_ns: None,
                bytes: 0,
                state: s,
            });
            std::fs::write(d.join(n), b"").unwrap();
        }
        ix.save(&d).unwrap();
        assert_eq!(RunIndex::load(&d).unwrap(), ix);
        use std::os::unix::fs::PermissionsExt;
        assert_eq!(
            std::fs::metadata(d.join(INDEX_FILE))
                .unwrap()
                .permissions()
                .mode()
                & 0o777,
            0o640
        );
        assert_eq!(
            files_of(&d, FileKind::Raw).unwrap(),
            vec![d.join("raw-a.mcap"), d.join("raw-c.mcap")]
        );
        assert_eq!(
            files_of(&d.join("raw-a.mcap"), FileKind::Raw).unwrap(),
            vec![d.join("raw-a.mcap")]
        );
        std::fs::write(d.join(INDEX_FILE), b"{\"format\": 3}").unwrap();
        let e = files_of(&d, FileKind::Raw).unwrap_err().to_string();
        assert!(
            e.contains("index.json") && e.contains("not a run index"),
            "{e}"
        );
        let _ = std::fs::remove_dir_all(&d);
    }
}
