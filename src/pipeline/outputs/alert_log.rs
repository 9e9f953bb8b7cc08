//! The run's alert log, alerts.jsonl in the run directory: every alert as one JSON line (the
//! `/alerts` record's JSON), appended as it comes.

use std::collections::VecDeque;
use std::time::Instant;

use anyhow::Result;

use super::{Output, Tick};
use crate::pipeline::files::{Shared, ALERTS_FILE, RETRY};
use crate::pipeline::track::Tracked;
use crate::recording::index::FileKind;

/// The run's alert log, alerts.jsonl: one JSON line per alert, appended as it comes (kept by
/// retention). A line the disk refuses waits in memory (alerts are never dropped) and is
/// retried every [`RETRY`].
pub struct AlertLog {
    files: Shared,
    pending: VecDeque<String>,
    retry_at: Option<Instant>,
}

impl AlertLog {
    pub fn new(files: Shared) -> Self {
        Self {
            files,
            pending: VecDeque::new(),
            retry_at: None,
        }
    }

    /// Appends one alert's JSON line.
    pub fn line(&mut self, json: String) {
        self.pending.push_back(json);
        self.retry_at = None;
        self.flush();
    }

    /// Writes what waits, if the file takes it now (a retry after [`RETRY`]).
    pub fn flush(&mut self) {
        use std::io::Write;
        if self.pending.is_empty() || self.retry_at.is_some_and(|t| Instant::now() < t) {
            return;
        }
        let path = self
            .files
            .lock()
            .expect("run files")
            .dir()
            .join(ALERTS_FILE);
        let open = || {
            use std::os::unix::fs::OpenOptionsExt;
            std::fs::OpenOptions::new()
                .append(true)
                .create(true)
                .mode(0o640)
                .open(&path)
        };
        let res = open().and_then(|mut f| {
            let text: String = self.pending.iter().map(|l| format!("{l}\n")).collect();
            f.write_all(text.as_bytes())
        });
        match res {
            Ok(()) => {
                self.pending.clear();
                self.retry_at = None;
            }
            Err(e) => {
                self.retry_at = Some(Instant::now() + RETRY);
                self.files.lock().expect("run files").fault(
                    FileKind::Results,
                    format!("{}: {e}; alerts kept in memory", path.display()),
                )
            }
        }
    }
}

impl Output for AlertLog {
    fn name(&self) -> &'static str {
        "alert log"
    }

    fn tracked(&mut self, t: &Tracked, _origin_ns: u64) -> Result<()> {
        if let Tracked::Alert(a) = t {
            self.line(a.to_json().to_string());
        }
        Ok(())
    }

    fn tick(&mut self, _t: &Tick) {
        self.flush();
    }
}
