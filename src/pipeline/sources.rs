//! The source stage for finite sources (the twin simulator and recording replays): a named thread
//! that reads frames, paces them (real time, or as fast as the pipeline takes them), records
//! them into the run's raw files when asked, and hands them to the windower over a bounded channel, which
//! is the backpressure: when the workers are behind, the windower stops taking frames, the
//! channel fills and this thread waits. The live source is in live.rs.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::Result;
use tokio::sync::mpsc;

use crate::config::Pace;
use crate::source::{Frame, SampleSource};

use super::files::RawFiles;

use super::shutdown::Shutdown;

/// What a source hands the windower.
#[derive(Debug)]
pub enum SourceMsg {
    Frame(Frame),
    /// A source event for the log and results (`/source`); `reset` discards the windower's
    /// partial window; `silent` turns every channel not-OK.
    Event {
        event: &'static str,
        message: String,
        reset: bool,
        silent: bool,
    },
}

/// The data-time span the raw recording must keep around raised alerts (`raw = "on_alert"`),
/// set by the main loop, read by the raw tap on the source thread. 0/0 until the first alert.
#[derive(Debug, Default)]
pub struct Capture {
    from_ns: AtomicU64,
    until_ns: AtomicU64,
}

impl Capture {
    /// Keep `[from_ns, until_ns]` (widening the span being captured, or starting a new one).
    pub fn keep(&self, from_ns: u64, until_ns: u64) {
        let (f, u) = (
            self.from_ns.load(Ordering::Acquire),
            self.until_ns.load(Ordering::Acquire),
        );
        // Overlapping the current span: widen it; otherwise a new span.
        let from = if u > 0 && from_ns <= u {
            f.min(from_ns)
        } else {
            from_ns
        };
        self.from_ns.store(from, Ordering::Release);
        self.until_ns.store(u.max(until_ns), Ordering::Release);
    }

    fn span(&self) -> (u64, u64) {
        (
            self.from_ns.load(Ordering::Acquire),
            self.until_ns.load(Ordering::Acquire),
        )
    }
}

/// Records what a source delivers into the run's rotating raw files: every frame
/// (`raw = "always"`), or only the frames around alerts (`"on_alert"`: a ring of the last
/// `keep_ns` of frames, written from [`Capture`]'s start when an alert asks for it, and on
/// until its end). Write failures are the raw files' to record; the source never stops for them.
pub struct RawTap {
    files: RawFiles,
    on_alert: Option<(Arc<Capture>, u64)>,
    ring: VecDeque<Frame>,
    written_through_ns: Option<u64>,
}

impl RawTap {
    pub fn always(files: RawFiles) -> Self {
        Self {
            files,
            on_alert: None,
            ring: VecDeque::new(),
            written_through_ns: None,
        }
    }

    /// `keep_ns`: how much data time the ring holds (the pre-alert time plus how far the source
    /// may run ahead of the judged windows).
    pub fn on_alert(files: RawFiles, capture: Arc<Capture>, keep_ns: u64) -> Self {
        Self {
            files,
            on_alert: Some((capture, keep_ns)),
            ring: VecDeque::new(),
            written_through_ns: None,
        }
    }

    pub fn write(&mut self, f: &Frame) -> Result<()> {
        let Some((capture, keep_ns)) = &self.on_alert else {
            self.files.write(f);
            return Ok(());
        };
        self.ring.push_back(f.clone());
        while self
            .ring
            .front()
            .is_some_and(|g| g.first_sample_time_ns + keep_ns < f.first_sample_time_ns)
        {
            self.ring.pop_front();
        }
        let (from, until) = capture.span();
        if until == 0 {
            return Ok(());
        }
        for g in &self.ring {
            let t = g.first_sample_time_ns;
            if t >= from && t <= until && self.written_through_ns.is_none_or(|w| t > w) {
                self.files.write(g);
                self.written_through_ns = Some(t);
            }
        }
        // Past the span: the capture file is finished (a later alert starts a new one).
        if f.first_sample_time_ns > until {
            self.files.close();
        }
        Ok(())
    }

    pub fn finish(mut self) -> Result<()> {
        self.files.close();
        Ok(())
    }
}

/// Runs a finite source to its end or to draining; returns the samples delivered per channel.
pub fn drive(
    mut src: Box<dyn SampleSource + Send>,
    pace: Pace,
    tx: mpsc::Sender<SourceMsg>,
    shutdown: Shutdown,
    mut raw: Option<RawTap>,
) -> Result<u64> {
    let span = tracing::info_span!("source");
    let _e = span.enter();
    let start = Instant::now();
    let mut first_ns = None;
    let mut total = 0u64;
    let result = (|| -> Result<()> {
        while !shutdown.draining() {
            let mut frame = Frame::default();
            let more = src.next_frame(&mut frame)?;
            while let Some(message) = src.take_notice() {
                let _ = tx.blocking_send(SourceMsg::Event {
                    event: "damaged",
                    message,
                    reset: false,
                    silent: false,
                });
            }
            if !more {
                break;
            }
            if pace == Pace::Realtime {
                let t0 = *first_ns.get_or_insert(frame.first_sample_time_ns);
                let due = Duration::from_nanos(frame.first_sample_time_ns.saturating_sub(t0))
                    + Duration::from_secs_f64(frame.len() as f64 / frame.rate_hz);
                if let Some(wait) = due.checked_sub(start.elapsed()) {
                    std::thread::sleep(wait);
                }
            }
            if let Some(r) = raw.as_mut() {
                r.write(&frame)?;
            }
            total += frame.len() as u64;
            if tx.blocking_send(SourceMsg::Frame(frame)).is_err() {
                break; // the pipeline is gone
            }
        }
        Ok(())
    })();
    if let Some(r) = raw {
        r.finish()?;
    }
    result.map(|_| total)
}
