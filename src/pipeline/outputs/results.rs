//! The run's results files: every record, in the rotating results-<UTC>.mcap files the run's
//! index.json lists (see [`ResultFiles`] for rotation and storage faults).

use std::collections::BTreeMap;

use super::{Finishing, Output, RunEnd, Tick};
use crate::config::RecordingSection;
use crate::pipeline::files::{ResultFiles, Shared};
use crate::recording::results::Record;

pub struct ResultsFile {
    w: Option<ResultFiles>,
}

impl ResultsFile {
    pub fn new(files: Shared, rec: &RecordingSection, meta: BTreeMap<String, String>) -> Self {
        Self {
            w: Some(ResultFiles::new(
                files,
                rec,
                super::records::schemas(),
                meta,
            )),
        }
    }
}

impl Output for ResultsFile {
    fn name(&self) -> &'static str {
        "results"
    }

    fn record(&mut self, r: &Record) {
        if let Some(w) = &mut self.w {
            w.write(r.clone());
        }
    }

    /// What waits in memory is retried.
    fn tick(&mut self, _t: &Tick) {
        if let Some(w) = &mut self.w {
            w.flush();
        }
    }

    /// The last file is finished with the run's summary as its `summary` metadata record.
    fn finish(mut self: Box<Self>, end: &RunEnd) -> Finishing {
        if let Some(w) = self.w.take() {
            w.finish(
                "summary",
                BTreeMap::from([("summary".into(), end.summary_json.clone())]),
            );
        }
        Box::pin(async {})
    }
}
