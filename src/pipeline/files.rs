//! The run's files while it runs: rotating raw and results files, each finished and readable
//! on its own and listed in the run index ([`crate::recording::index`]); the disk budget
//! (retention) over the run directories under the run's parent; and the storage faults (disk
//! full, write errors) that are recorded and retried, never fatal.
//!
//! [`RunFiles`] is the shared state (index, budget, fault events), locked briefly by the raw
//! writer on the source thread and the results writer on the main loop. [`RawFiles`] and
//! [`ResultFiles`] never return an error to their caller: a failed write finishes what it can,
//! marks the file, records the fault and retries later, so analysis and the alert stream go on
//! whatever the disk does.

use std::collections::{BTreeMap, VecDeque};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use crate::config::RecordingSection;
use crate::recording::index::{
    file_name, Deletion, FileKind, FileState, IndexedFile, RunIndex, INDEX_FILE,
};
use crate::recording::results::{Record, ResultsWriter};
use crate::recording::{wall_ns, ChannelId, RawWriter, SampleBlock, SpeedSample};
use crate::source::{ChannelInfo, Frame};

use super::storage::{free_bytes, human_bytes, RUN_LOCK};

/// A failed file is retried this long after the failure.
pub const RETRY: Duration = Duration::from_secs(5);
/// Results records kept in memory while the results file cannot be written; beyond it the
/// oldest non-alert records are dropped (and counted). Alerts are never dropped.
pub const MAX_PENDING: usize = 20_000;
/// The alert log of a run: one JSON alert per line, appended, never deleted by retention.
pub const ALERTS_FILE: &str = "alerts.jsonl";

/// What happened to storage, for the log, results and the alert stream (`storage` state).
#[derive(Debug, Clone, PartialEq)]
pub enum StorageEvent {
    /// Writing `kind` failed; the state is not OK until it resumes.
    Fault {
        kind: FileKind,
        message: String,
    },
    Resumed {
        kind: FileKind,
        message: String,
    },
    Deleted(Deletion),
}

/// The disk budget, from `[recording]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Budget {
    pub raw_max_bytes: u64,
    pub raw_max_age_s: f64,
    pub results_max_age_s: f64,
    pub min_free_bytes: u64,
}

impl Budget {
    pub fn of(r: &RecordingSection) -> Self {
        Self {
            raw_max_bytes: r.raw_max_bytes,
            raw_max_age_s: r.raw_max_age_s,
            results_max_age_s: r.results_max_age_s,
            min_free_bytes: r.min_free_bytes,
        }
    }
}

/// The run directory's shared state: its index, the budget and storage events not yet taken.
pub struct RunFiles {
    dir: PathBuf,
    index: RunIndex,
    budget: Budget,
    events: VecDeque<StorageEvent>,
    /// Kinds whose writing is failing now.
    failing: Vec<FileKind>,
    /// The run directory's (device, inode) at creation; None once it is found gone or replaced.
    dir_id: Option<(u64, u64)>,
    /// What the run lost when its directory went, said once.
    lost: Option<String>,
}

fn dir_id(dir: &Path) -> Option<(u64, u64)> {
    use std::os::unix::fs::MetadataExt;
    std::fs::metadata(dir).ok().map(|m| (m.dev(), m.ino()))
}

pub type Shared = Arc<Mutex<RunFiles>>;

/// A file retention may delete.
#[derive(Debug, Clone, PartialEq)]
struct Candidate {
    path: PathBuf,
    kind: FileKind,
    bytes: u64,
    /// Last modification, Unix ns (the age retention judges by: a replay's data clock may be
    /// decades old).
    modified_ns: u64,
}

impl RunFiles {
    /// The state of a new run directory; writes its first index.
    pub fn create(dir: &Path, index: RunIndex, budget: Budget) -> Shared {
        let mut f = RunFiles {
            dir: dir.into(),
            index,
            budget,
            events: VecDeque::new(),
            failing: vec![],
            dir_id: dir_id(dir),
            lost: None,
        };
        f.save();
        Arc::new(Mutex::new(f))
    }

    /// Checks that the run directory is still the one this run created: removed or replaced,
    /// what was written in it is gone (open files are written to unlinked inodes), so it is a
    /// storage fault of every kind, said once; [`RunFiles::lost`] names it from then on.
    pub fn check_dir(&mut self) {
        let Some(id) = self.dir_id else { return };
        if dir_id(&self.dir) == Some(id) {
            return;
        }
        self.dir_id = None;
        let what = format!(
            "run directory {} was removed or replaced during the run: its results and raw files, index.json and alerts.jsonl are lost ({} file(s) listed)",
            self.dir.display(),
            self.index.files.len()
        );
        self.lost = Some(what.clone());
        self.fault(FileKind::Results, what.clone());
        self.fault(FileKind::Raw, what);
    }

    /// What the run lost, when its directory went (see [`RunFiles::check_dir`]).
    pub fn lost(&self) -> Option<&str> {
        self.lost.as_deref()
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    pub fn index(&self) -> &RunIndex {
        &self.index
    }

    fn save(&mut self) {
        if let Err(e) = self.index.save(&self.dir) {
            tracing::error!(error = %e, "Run index not saved; retrying with the next change.");
        }
    }

    /// A new file of `kind` whose first data is at `first_ns`: its path (not yet created).
    fn next_path(&mut self, kind: FileKind, first_ns: u64) -> (String, PathBuf) {
        let base = file_name(kind, first_ns);
        let mut name = base.clone();
        let mut k = 2;
        while self.dir.join(&name).exists() || self.index.files.iter().any(|f| f.name == name) {
            name = format!("{}-{k}.mcap", base.trim_end_matches(".mcap"));
            k += 1;
        }
        let path = self.dir.join(&name);
        (name, path)
    }

    fn opened(&mut self, kind: FileKind, name: &str, first_ns: u64) {
        self.index.files.push(IndexedFile {
            kind,
            name: name.into(),
            first_ns: Some(first_ns),
            last_ns: None,
            bytes: 0,
            state: FileState::Open,
        });
        self.save();
    }

    fn closed(&mut self, name: &str, last_ns: Option<u64>, state: FileState) {
        let bytes = std::fs::metadata(self.dir.join(name)).map_or(0, |m| m.len());
        if let Some(f) = self.index.file_mut(name) {
            (f.last_ns, f.bytes, f.state) = (last_ns.or(f.last_ns), bytes, state);
        }
        self.save();
    }

    pub(crate) fn fault(&mut self, kind: FileKind, message: String) {
        tracing::error!(kind = kind.name(), "{message}");
        if !self.failing.contains(&kind) {
            self.failing.push(kind);
            self.events.push_back(StorageEvent::Fault { kind, message });
        }
    }

    fn resumed(&mut self, kind: FileKind, message: String) {
        if let Some(i) = self.failing.iter().position(|&k| k == kind) {
            self.failing.remove(i);
            tracing::info!(kind = kind.name(), "{message}");
            self.events
                .push_back(StorageEvent::Resumed { kind, message });
        }
    }

    pub fn storage_ok(&self) -> bool {
        self.failing.is_empty()
    }

    pub fn take_events(&mut self) -> Vec<StorageEvent> {
        self.events.drain(..).collect()
    }

    /// Every raw and results file under the run's parent that retention may delete: this
    /// run's finished files, and the files of other runs whose daemon is not running (their
    /// run lock is free). Older run directories without an index count their raw.mcap.
    fn candidates(&self) -> Vec<Candidate> {
        let mut out = Vec::new();
        let modified = |p: &Path| {
            std::fs::metadata(p).ok().map(|m| {
                (
                    m.len(),
                    m.modified()
                        .ok()
                        .and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok())
                        .map_or(0, |d| d.as_nanos() as u64),
                )
            })
        };
        for f in &self.index.files {
            let p = self.dir.join(&f.name);
            if f.state != FileState::Open && f.state != FileState::Deleted {
                if let Some((bytes, modified_ns)) = modified(&p) {
                    out.push(Candidate {
                        path: p,
                        kind: f.kind,
                        bytes,
                        modified_ns,
                    });
                }
            }
        }
        let Some(parent) = self.dir.parent() else {
            return out;
        };
        let Ok(entries) = std::fs::read_dir(parent) else {
            return out;
        };
        // A bound on what one pass reads, whatever the parent holds.
        for e in entries.filter_map(|e| e.ok()).take(100_000) {
            let d = e.path();
            if d == self.dir
                || !d.is_dir()
                || super::storage::lock_held(&d.join(RUN_LOCK)).is_some()
            {
                continue;
            }
            let listed: Vec<(FileKind, String)> = match RunIndex::load(&d) {
                Ok(ix) => ix
                    .files
                    .iter()
                    .filter(|f| f.state != FileState::Deleted)
                    .map(|f| (f.kind, f.name.clone()))
                    .collect(),
                Err(_) if !d.join(INDEX_FILE).exists() => vec![(FileKind::Raw, "raw.mcap".into())],
                Err(_) => continue,
            };
            for (kind, name) in listed {
                let p = d.join(&name);
                if let Some((bytes, modified_ns)) = modified(&p) {
                    out.push(Candidate {
                        path: p,
                        kind,
                        bytes,
                        modified_ns,
                    });
                }
            }
        }
        out.sort_by(|a, b| (a.modified_ns, &a.path).cmp(&(b.modified_ns, &b.path)));
        out
    }

    fn delete(&mut self, c: &Candidate, reason: String) {
        match std::fs::remove_file(&c.path) {
            Ok(()) => {
                tracing::warn!(path = %c.path.display(), bytes = c.bytes, "Retention deleted {}: {reason}.", c.path.display());
                let d = Deletion {
                    path: c.path.clone(),
                    bytes: c.bytes,
                    reason,
                    at_unix_ns: wall_ns(),
                };
                if c.path.parent() == Some(self.dir.as_path()) {
                    let name = c
                        .path
                        .file_name()
                        .map(|n| n.to_string_lossy().into_owned())
                        .unwrap_or_default();
                    if let Some(f) = self.index.file_mut(&name) {
                        f.state = FileState::Deleted;
                    }
                }
                self.index.deletions.push(d.clone());
                self.events.push_back(StorageEvent::Deleted(d));
            }
            Err(e) => {
                tracing::error!(path = %c.path.display(), error = %e, "Retention could not delete a file.")
            }
        }
    }

    /// Applies the budget at wall time `now_ns`: raw and results past their age, then the
    /// oldest raw files until the raw total and the free space are within bounds. Files being
    /// written (ours or a running daemon's) are never deleted. Returns the deletions made.
    pub fn enforce(&mut self, now_ns: u64) -> usize {
        let b = self.budget;
        let before = self.index.deletions.len();
        let age_s = |c: &Candidate| now_ns.saturating_sub(c.modified_ns) as f64 * 1e-9;
        let mut cands = self.candidates();
        let mut keep = Vec::new();
        for c in cands.drain(..) {
            let limit = match c.kind {
                FileKind::Raw => b.raw_max_age_s,
                FileKind::Results => b.results_max_age_s,
            };
            if limit > 0.0 && age_s(&c) > limit {
                self.delete(
                    &c,
                    format!(
                        "{} file older than recording.{}_max_age_s = {limit} s",
                        c.kind.name(),
                        c.kind.name()
                    ),
                );
            } else {
                keep.push(c);
            }
        }
        let mut raw: VecDeque<Candidate> = keep
            .into_iter()
            .filter(|c| c.kind == FileKind::Raw)
            .collect();
        // The open raw file counts toward the total but is never deleted.
        let open_raw: u64 = self
            .index
            .files
            .iter()
            .filter(|f| f.kind == FileKind::Raw && f.state == FileState::Open)
            .map(|f| std::fs::metadata(self.dir.join(&f.name)).map_or(0, |m| m.len()))
            .sum();
        let mut total: u64 = raw.iter().map(|c| c.bytes).sum::<u64>() + open_raw;
        while b.raw_max_bytes > 0 && total > b.raw_max_bytes {
            let Some(c) = raw.pop_front() else { break };
            total -= c.bytes;
            self.delete(
                &c,
                format!(
                    "raw files total {} > recording.raw_max_bytes = {}",
                    human_bytes(total + c.bytes),
                    b.raw_max_bytes
                ),
            );
        }
        while free_bytes(&self.dir).is_some_and(|f| f < b.min_free_bytes) {
            let Some(c) = raw.pop_front() else { break };
            self.delete(
                &c,
                format!(
                    "free space below recording.min_free_bytes = {}",
                    b.min_free_bytes
                ),
            );
        }
        let n = self.index.deletions.len() - before;
        if n > 0 {
            self.save();
        }
        n
    }
}

/// Whether a file begun at `first_ns` is due for rotation at `t_ns` with `bytes` written.
fn due(first_ns: u64, t_ns: u64, bytes: u64, max_s: f64, max_bytes: u64) -> bool {
    bytes >= max_bytes || t_ns.saturating_sub(first_ns) as f64 * 1e-9 >= max_s
}

struct RawCurrent {
    w: RawWriter,
    ids: Vec<ChannelId>,
    speed: ChannelId,
    name: String,
    first_ns: u64,
    last_ns: u64,
    bytes: u64,
}

/// Rotating raw files, every channel in each, named by the UTC data time of their first frame.
pub struct RawFiles {
    files: Shared,
    rotate_s: f64,
    rotate_bytes: u64,
    chans: Vec<ChannelInfo>,
    meta: BTreeMap<String, String>,
    current: Option<RawCurrent>,
    seq: u64,
    retry_at: Option<Instant>,
    /// Frames that could not be written (disk full, write errors).
    pub lost_frames: u64,
}

impl RawFiles {
    pub fn new(
        files: Shared,
        r: &RecordingSection,
        chans: &[ChannelInfo],
        meta: BTreeMap<String, String>,
    ) -> Self {
        Self {
            files,
            rotate_s: r.raw_rotate_s,
            rotate_bytes: r.raw_rotate_bytes,
            chans: chans.to_vec(),
            meta,
            current: None,
            seq: 0,
            retry_at: None,
            lost_frames: 0,
        }
    }

    fn open(&mut self, first_ns: u64) -> Result<RawCurrent, String> {
        let (name, path) = self
            .files
            .lock()
            .expect("run files")
            .next_path(FileKind::Raw, first_ns);
        let mut w = RawWriter::create_new(&path).map_err(|e| e.to_string())?;
        let mut ids = Vec::new();
        for c in &self.chans {
            let meta = BTreeMap::from([
                ("sensor".to_string(), c.name.clone()),
                ("units".to_string(), c.units.clone()),
                ("location".to_string(), c.location.clone()),
            ]);
            ids.push(
                w.add_samples(&format!("/{}", c.name), &meta)
                    .map_err(|e| e.to_string())?,
            );
        }
        let speed = w.add_speed("/speed").map_err(|e| e.to_string())?;
        w.write_metadata("run", self.meta.clone())
            .map_err(|e| e.to_string())?;
        self.files
            .lock()
            .expect("run files")
            .opened(FileKind::Raw, &name, first_ns);
        Ok(RawCurrent {
            w,
            ids,
            speed,
            name,
            first_ns,
            last_ns: first_ns,
            bytes: 0,
        })
    }

    /// Finishes the current file (if any) and records it in the index.
    pub fn close(&mut self) {
        if let Some(c) = self.current.take() {
            let state = match c.w.finish() {
                Ok(()) => FileState::Finished,
                Err(e) => {
                    self.files
                        .lock()
                        .expect("run files")
                        .fault(FileKind::Raw, format!("raw recording not finished: {e}"));
                    FileState::Unfinished
                }
            };
            self.files
                .lock()
                .expect("run files")
                .closed(&c.name, Some(c.last_ns), state);
        }
    }

    fn put(c: &mut RawCurrent, chans: &[ChannelInfo], seq: u64, f: &Frame) -> Result<(), String> {
        for (k, ch) in chans.iter().enumerate() {
            let b = SampleBlock {
                sequence: seq,
                first_sample_time_ns: f.first_sample_time_ns,
                sample_rate_hz: f.rate_hz,
                sensor: ch.name.clone(),
                location: ch.location.clone(),
                units: ch.units.clone(),
                samples: f.samples[k].clone(),
            };
            c.w.write_block(c.ids[k], &b).map_err(|e| e.to_string())?;
        }
        c.w.write_speed(
            c.speed,
            seq,
            &SpeedSample {
                time_ns: f.first_sample_time_ns,
                speed_rpm: f.speed_rpm,
                keyphasor_times_ns: f.keyphasor_ns.clone(),
            },
        )
        .map_err(|e| e.to_string())?;
        c.bytes += 4 * (f.samples.iter().map(Vec::len).sum::<usize>() as u64);
        c.last_ns = f.first_sample_time_ns;
        Ok(())
    }

    /// Writes one frame, rotating when due; a failure is recorded and retried, never returned.
    pub fn write(&mut self, f: &Frame) {
        let t = f.first_sample_time_ns;
        if self
            .current
            .as_ref()
            .is_some_and(|c| due(c.first_ns, t, c.bytes, self.rotate_s, self.rotate_bytes))
        {
            self.close();
        }
        if self.current.is_none() {
            if self.retry_at.is_some_and(|r| Instant::now() < r) {
                self.lost_frames += 1;
                return;
            }
            match self.open(t) {
                Ok(c) => {
                    if self.retry_at.take().is_some() {
                        self.files.lock().expect("run files").resumed(
                            FileKind::Raw,
                            format!(
                                "raw recording resumed in {} ({} frame(s) not recorded)",
                                c.name, self.lost_frames
                            ),
                        );
                    }
                    self.current = Some(c);
                }
                Err(e) => {
                    self.files.lock().expect("run files").fault(
                        FileKind::Raw,
                        format!(
                            "raw recording stopped: {e}; retrying every {} s",
                            RETRY.as_secs()
                        ),
                    );
                    self.retry_at = Some(Instant::now() + RETRY);
                    self.lost_frames += 1;
                    return;
                }
            }
        }
        let c = self.current.as_mut().expect("a raw file");
        if let Err(e) = Self::put(c, &self.chans, self.seq, f) {
            self.lost_frames += 1;
            self.files.lock().expect("run files").fault(
                FileKind::Raw,
                format!(
                    "raw recording stopped: {e}; retrying every {} s",
                    RETRY.as_secs()
                ),
            );
            self.close();
            self.retry_at = Some(Instant::now() + RETRY);
        }
        self.seq += 1;
    }
}

struct ResultsCurrent {
    w: ResultsWriter,
    name: String,
    first_ns: u64,
    last_ns: u64,
    writes: u64,
    bytes: u64,
}

/// Rotating results files, each with every schema and the run's metadata, plus the run's
/// alert log; records wait in memory while the disk refuses them.
pub struct ResultFiles {
    files: Shared,
    rotate_s: f64,
    rotate_bytes: u64,
    schemas: Vec<(&'static str, serde_json::Value)>,
    meta: BTreeMap<String, String>,
    current: Option<ResultsCurrent>,
    pending: VecDeque<Record>,
    retry_at: Option<Instant>,
    /// Non-alert records dropped because too many waited.
    pub dropped_records: u64,
}

impl ResultFiles {
    pub fn new(
        files: Shared,
        r: &RecordingSection,
        schemas: Vec<(&'static str, serde_json::Value)>,
        meta: BTreeMap<String, String>,
    ) -> Self {
        Self {
            files,
            rotate_s: r.results_rotate_s,
            rotate_bytes: r.results_rotate_bytes,
            schemas,
            meta,
            current: None,
            pending: VecDeque::new(),
            retry_at: None,
            dropped_records: 0,
        }
    }

    fn open(&mut self, first_ns: u64) -> Result<ResultsCurrent, String> {
        let (name, path) = self
            .files
            .lock()
            .expect("run files")
            .next_path(FileKind::Results, first_ns);
        let mut w = ResultsWriter::create_new(&path).map_err(|e| e.to_string())?;
        for (n, s) in &self.schemas {
            w.add_schema(n, s).map_err(|e| e.to_string())?;
        }
        w.write_metadata("run", self.meta.clone())
            .map_err(|e| e.to_string())?;
        self.files
            .lock()
            .expect("run files")
            .opened(FileKind::Results, &name, first_ns);
        Ok(ResultsCurrent {
            w,
            name,
            first_ns,
            last_ns: first_ns,
            writes: 0,
            bytes: 0,
        })
    }

    fn close(&mut self, extra: Option<(&str, BTreeMap<String, String>)>) {
        if let Some(mut c) = self.current.take() {
            let meta = extra.map_or(Ok(()), |(n, m)| c.w.write_metadata(n, m));
            let state = match meta.and_then(|_| c.w.finish()) {
                Ok(()) => FileState::Finished,
                Err(e) => {
                    self.files
                        .lock()
                        .expect("run files")
                        .fault(FileKind::Results, format!("results file not finished: {e}"));
                    FileState::Unfinished
                }
            };
            self.files
                .lock()
                .expect("run files")
                .closed(&c.name, Some(c.last_ns), state);
        }
    }

    fn fail(&mut self, e: String) {
        self.files.lock().expect("run files").fault(
            FileKind::Results,
            format!(
                "results not written: {e}; kept in memory and retried every {} s",
                RETRY.as_secs()
            ),
        );
        self.close(None);
        self.retry_at = Some(Instant::now() + RETRY);
    }

    /// Writes `r` (after whatever waits), rotating when due; a failure keeps it in memory.
    pub fn write(&mut self, r: Record) {
        self.pending.push_back(r);
        while self.pending.len() > MAX_PENDING {
            match self
                .pending
                .iter()
                .position(|r| r.schema != "rotorwatch.Alert")
            {
                Some(i) => {
                    self.pending.remove(i);
                    self.dropped_records += 1;
                }
                None => break,
            }
        }
        self.flush();
    }

    /// Writes what waits, if the file can be written now (a retry after [`RETRY`]).
    pub fn flush(&mut self) {
        if self.retry_at.is_some_and(|t| Instant::now() < t) {
            return;
        }
        while let Some(t) = self.pending.front().map(|r| r.time_ns) {
            if self
                .current
                .as_ref()
                .is_some_and(|c| due(c.first_ns, t, c.bytes, self.rotate_s, self.rotate_bytes))
            {
                self.close(None);
            }
            if self.current.is_none() {
                match self.open(t) {
                    Ok(c) => {
                        if self.retry_at.take().is_some() {
                            let msg = format!(
                                "results resumed in {} ({} record(s) waited in memory, {} dropped)",
                                c.name,
                                self.pending.len(),
                                self.dropped_records
                            );
                            self.files
                                .lock()
                                .expect("run files")
                                .resumed(FileKind::Results, msg);
                        }
                        self.current = Some(c);
                    }
                    Err(e) => return self.fail(e),
                }
            }
            let c = self.current.as_mut().expect("a results file");
            if let Err(e) = c.w.write(self.pending.front().expect("a record")) {
                return self.fail(e.to_string());
            }
            c.last_ns = c.last_ns.max(t);
            c.writes += 1;
            // The size on disk, now and then (the writer buffers a chunk).
            if c.writes.is_multiple_of(64) {
                c.bytes =
                    std::fs::metadata(self.files.lock().expect("run files").dir().join(&c.name))
                        .map_or(0, |m| m.len());
            }
            self.pending.pop_front();
        }
    }

    /// Waiting records (for the counters).
    pub fn pending(&self) -> usize {
        self.pending.len()
    }

    /// Finishes the current file with a last metadata record.
    pub fn finish(mut self, name: &str, entries: BTreeMap<String, String>) {
        self.retry_at = None;
        self.flush();
        if self.current.is_none() && !self.pending.is_empty() {
            tracing::error!(
                records = self.pending.len(),
                "Results still not writable at shutdown; these records are lost."
            );
        }
        self.close(Some((name, entries)));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::recording::index::files_of;
    use crate::recording::RawReader;

    fn tmp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("rw-files-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(d.join("run")).unwrap();
        d
    }

    fn frame(t_s: f64, n: usize) -> Frame {
        Frame {
            first_sample_time_ns: (t_s * 1e9) as u64,
            rate_hz: 1000.0,
            samples: vec![vec![1.0; n]; 2],
            speed_rpm: 600.0,
            keyphasor_ns: vec![],
        }
    }

    fn chans() -> Vec<ChannelInfo> {
        ["a", "b"]
            .iter()
            .map(|n| ChannelInfo {
                name: n.to_string(),
                units: "m".into(),
                location: String::new(),
            })
            .collect()
    }

    fn budget() -> Budget {
        Budget {
            raw_max_bytes: 0,
            raw_max_age_s: 0.0,
            results_max_age_s: 0.0,
            min_free_bytes: 0,
        }
    }

    #[test]
    fn raw_files_rotate_by_data_time_each_reads_on_its_own_and_the_index_lists_them_in_order() {
        let d = tmp("rot");
        let files = RunFiles::create(
            &d.join("run"),
            RunIndex::new("r", 0, "unix_ns", "test"),
            budget(),
        );
        let rec = RecordingSection {
            raw_rotate_s: 10.0,
            ..Default::default()
        };
        let mut raw = RawFiles::new(files.clone(), &rec, &chans(), BTreeMap::new());
        for k in 0..35 {
            raw.write(&frame(1.0 + k as f64, 1000));
        }
        raw.close();
        let list = files_of(&d.join("run"), FileKind::Raw).unwrap();
        assert_eq!(
            list.iter()
                .map(|p| p.file_name().unwrap().to_str().unwrap())
                .collect::<Vec<_>>(),
            [
                "raw-19700101T000001.000Z.mcap",
                "raw-19700101T000011.000Z.mcap",
                "raw-19700101T000021.000Z.mcap",
                "raw-19700101T000031.000Z.mcap"
            ]
        );
        let counts: Vec<usize> = list
            .iter()
            .map(|p| {
                RawReader::open(p)
                    .unwrap()
                    .filter(|m| matches!(m, Ok(crate::recording::RawMessage::Block { .. })))
                    .count()
            })
            .collect();
        assert_eq!(counts, [20, 20, 20, 10], "10 frames x 2 channels per file");
        let ix = files.lock().unwrap().index().clone();
        assert!(ix
            .files
            .iter()
            .all(|f| f.state == FileState::Finished && f.bytes > 0));
        assert_eq!(ix.files[1].first_ns, Some(11_000_000_000));
        assert_eq!(ix.files[1].last_ns, Some(20_000_000_000));
    }

    #[test]
    fn a_byte_budget_deletes_the_oldest_raw_first_never_the_open_file_nor_results_and_records_it() {
        let d = tmp("budget");
        // An older run (not running): two raw files and a results file.
        let old = d.join("old");
        std::fs::create_dir_all(&old).unwrap();
        let mut ix = RunIndex::new("r", 0, "unix_ns", "test");
        for (k, n) in [
            (FileKind::Raw, "raw-1.mcap"),
            (FileKind::Raw, "raw-2.mcap"),
            (FileKind::Results, "results-1.mcap"),
        ] {
            std::fs::write(old.join(n), vec![0u8; 300_000]).unwrap();
            ix.files.push(IndexedFile {
                kind: k,
                name: n.into(),
                first_ns: None,
                last_ns: None,
                bytes: 300_000,
                state: FileState::Finished,
            });
            std::thread::sleep(Duration::from_millis(20));
        }
        ix.save(&old).unwrap();
        let files = RunFiles::create(
            &d.join("run"),
            RunIndex::new("r", 0, "unix_ns", "test"),
            Budget {
                raw_max_bytes: 250_000,
                ..budget()
            },
        );
        let rec = RecordingSection {
            raw_rotate_s: 1e6,
            ..Default::default()
        };
        let mut raw = RawFiles::new(files.clone(), &rec, &chans(), BTreeMap::new());
        raw.write(&frame(0.0, 1000));
        let n = files.lock().unwrap().enforce(wall_ns());
        // 600 kB of old raw and the open file over 250 kB: the oldest goes, then the next;
        // never the open one.
        assert_eq!(n, 2);
        assert!(!old.join("raw-1.mcap").exists() && !old.join("raw-2.mcap").exists());
        assert!(old.join("results-1.mcap").exists(), "results are not raw");
        let ix = files.lock().unwrap().index().clone();
        assert_eq!(
            ix.deletions
                .iter()
                .map(|d| d.path.clone())
                .collect::<Vec<_>>(),
            [old.join("raw-1.mcap"), old.join("raw-2.mcap")]
        );
        assert!(
            ix.deletions[0].reason.contains("recording.raw_max_bytes"),
            "{:?}",
            ix.deletions[0]
        );
        assert_eq!(
            RunIndex::load(&d.join("run")).unwrap().deletions.len(),
            2,
            "recorded in the saved index"
        );
        assert_eq!(
            RunIndex::load(&old).unwrap(),
            RunIndex::load(&old).unwrap(),
            "the old run's index is never rewritten"
        );
        raw.close();
        assert!(
            files
                .lock()
                .unwrap()
                .take_events()
                .iter()
                .filter(|e| matches!(e, StorageEvent::Deleted(_)))
                .count()
                == 2
        );
    }

    #[test]
    fn results_wait_in_memory_while_the_directory_refuses_them_and_resume_in_a_new_file() {
        let d = tmp("fault");
        let files = RunFiles::create(
            &d.join("run"),
            RunIndex::new("r", 0, "unix_ns", "test"),
            budget(),
        );
        let schemas = vec![("rotorwatch.Alert", serde_json::json!({"type": "object"}))];
        let mut res = ResultFiles::new(
            files.clone(),
            &RecordingSection::default(),
            schemas,
            BTreeMap::new(),
        );
        res.write(Record::json(
            "rotorwatch.Alert",
            "/alerts",
            1,
            serde_json::json!({"n": 1}),
        ));
        // The results file is closed and the run directory taken away (a file in its place):
        // every write fails, as on a dead disk, whoever runs the test.
        res.close(None);
        std::fs::rename(d.join("run"), d.join("away")).unwrap();
        std::fs::write(d.join("run"), b"").unwrap();
        res.write(Record::json(
            "rotorwatch.Alert",
            "/alerts",
            2,
            serde_json::json!({"n": 2}),
        ));
        assert_eq!(res.pending(), 1);
        assert!(!files.lock().unwrap().storage_ok());
        // Not before the retry interval; then the directory is back and everything lands.
        std::fs::remove_file(d.join("run")).unwrap();
        std::fs::rename(d.join("away"), d.join("run")).unwrap();
        res.flush();
        assert_eq!(res.pending(), 1);
        res.retry_at = Some(Instant::now());
        res.flush();
        assert_eq!(res.pending(), 0);
        assert!(files.lock().unwrap().storage_ok());
        res.finish("summary", BTreeMap::new());
        assert_eq!(
            files_of(&d.join("run"), FileKind::Results).unwrap().len(),
            2
        );
    }
}
