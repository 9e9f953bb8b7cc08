//! The run loop: the one tokio task that takes the source's frames to the windower, admits and
//! publishes windows to the workers, steps the tracking stage with their outcomes, hands what
//! it emits to the outputs, and on a periodic tick supervises workers, writes counters,
//! applies the disk budget and saves the baseline. [`Driver::finish`] drains it in order.

use std::collections::VecDeque;
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::Result;
use tokio::sync::mpsc;

use super::alert::AlertKind;
use super::analyzer::{Outcome, Pool};
use super::dispatcher::{admit, Admit, Dispatcher};
use super::files::{Shared, StorageEvent};
use super::ingest::SourceThread;
use super::outputs::records::{Counters, SourceEvent};
use super::outputs::{Outputs, RunEnd, Tick};
use super::shutdown::{Phase, Shutdown};
use super::sources::SourceMsg;
use super::storage::save_baseline;
use super::supervisor::WorkerTable;
use super::track::{Notice, Track, TrackInput, Tracked, WindowInfo};
use super::windower::{Window, Windower};
use super::{unix_ns, DRAIN_TIMEOUT};
use crate::config::DaemonConfig;

/// How often the disk budget is applied while running.
const BUDGET_INTERVAL: Duration = Duration::from_secs(10);

/// The channels into the loop.
pub struct Inputs {
    pub source: mpsc::Receiver<SourceMsg>,
    pub outcomes: mpsc::UnboundedReceiver<Outcome>,
    pub resets: mpsc::UnboundedReceiver<()>,
    /// Frames the source could not queue (a live source's ring overran).
    pub overruns: Arc<AtomicU64>,
}

/// The stages the loop drives.
pub struct Stages {
    pub windower: Windower,
    pub dispatcher: Dispatcher,
    pub pool: Pool,
    pub table: WorkerTable,
    pub track: Track,
    pub outputs: Outputs,
    pub files: Shared,
}

/// What the loop woke for.
enum Wake {
    Drain,
    Outcome(Outcome),
    Reset,
    Source(Option<SourceMsg>),
    Tick,
}

pub struct Driver<'a> {
    cfg: &'a DaemonConfig,
    shutdown: Shutdown,
    inputs: Inputs,
    s: Stages,
    baseline_path: PathBuf,
    t_start: Instant,
    hop_s: f64,
    held: VecDeque<Window>,
    out: Vec<Tracked>,
    source_open: bool,
    drain_until: Option<Instant>,
    last_counters: Instant,
    last_save: Instant,
    last_budget: Instant,
    /// Data time of the latest sample seen: what counters and events are logged at (one clock).
    data_now_ns: u64,
    pub stopped_by_signal: bool,
}

impl<'a> Driver<'a> {
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        cfg: &'a DaemonConfig,
        shutdown: Shutdown,
        inputs: Inputs,
        stages: Stages,
        baseline_path: PathBuf,
        t_start: Instant,
        hop_s: f64,
    ) -> Self {
        let now = Instant::now();
        Self {
            cfg,
            shutdown,
            inputs,
            s: stages,
            baseline_path,
            t_start,
            hop_s,
            held: VecDeque::new(),
            out: Vec::new(),
            source_open: true,
            drain_until: None,
            last_counters: now,
            last_save: now,
            last_budget: now,
            data_now_ns: 0,
            stopped_by_signal: false,
        }
    }

    fn data_time(&self) -> u64 {
        if self.data_now_ns > 0 {
            self.data_now_ns
        } else {
            unix_ns()
        }
    }

    fn step(&mut self, input: TrackInput) {
        self.s.track.step(input, unix_ns(), &mut self.out);
    }

    /// Publishes the windows held back while the queue was full, as far as it admits them.
    fn admit_held(&mut self) -> Result<()> {
        while let Some(w) = self.held.pop_front() {
            let (in_flight, queue) = (self.s.track.in_flight(), self.cfg.workers.queue_windows);
            match admit(in_flight, queue, self.cfg.workers.overflow) {
                Admit::Hold => {
                    self.held.push_front(w);
                    break;
                }
                Admit::Drop => self.s.outputs.dropped(&w),
                Admit::Publish => {
                    let seq = self.s.dispatcher.publish(&w)?;
                    self.s.outputs.published(seq);
                    let info = WindowInfo {
                        seq,
                        start_s: w.start_s(),
                        end_s: w.end_s(),
                        end_ns: w.end_ns(),
                        speed_rpm: w.speed_rpm,
                        slope_rpm_per_s: w.speed_slope(),
                    };
                    self.step(TrackInput::Published(info));
                }
            }
        }
        Ok(())
    }

    /// Hands what the tracking stage emitted to the outputs. A band just learned is saved at
    /// once: what took minutes of healthy running to learn must survive a kill -9 that comes
    /// before the periodic save.
    fn emit(&mut self) -> Result<()> {
        let origin = self.s.windower.source_start_ns().unwrap_or(0);
        let mut learned = false;
        for t in std::mem::take(&mut self.out) {
            learned |= matches!(&t, Tracked::Alert(a) if a.kind == AlertKind::Learned);
            self.s.outputs.emit(t, origin)?;
        }
        if learned {
            self.save_baseline();
        }
        Ok(())
    }

    /// Saves the baseline now (a failure is logged; the next interval retries).
    fn save_baseline(&mut self) {
        self.last_save = Instant::now();
        if let Err(e) = save_baseline(&self.baseline_path, &self.s.track.tracker.baseline) {
            tracing::error!(error = %format!("{e:#}"), "Baseline not saved; retrying at the next interval.");
        }
    }

    /// Runs to the end of the source, or of the drain after a shutdown signal.
    pub async fn run(&mut self) -> Result<()> {
        let mut wait = self.shutdown.clone();
        let mut tick = tokio::time::interval(Duration::from_millis(250));
        loop {
            self.admit_held()?;
            self.emit()?;
            self.s.table.lock().finished_below(self.s.track.next_seq());
            let draining = self.drain_until.is_some();
            let idle = self.s.track.in_flight() == 0 && self.held.is_empty();
            if idle && (draining || !self.source_open) {
                return Ok(());
            }
            let take_source = self.source_open && self.held.is_empty() && !draining;
            let wake = tokio::select! {
                biased;
                _ = wait.reached(Phase::Draining), if !draining => Wake::Drain,
                Some(o) = self.inputs.outcomes.recv() => Wake::Outcome(o),
                Some(()) = self.inputs.resets.recv() => Wake::Reset,
                msg = self.inputs.source.recv(), if take_source => Wake::Source(msg),
                _ = tick.tick() => Wake::Tick,
            };
            match wake {
                Wake::Drain => {
                    self.stopped_by_signal = true;
                    self.drain_until = Some(Instant::now() + DRAIN_TIMEOUT);
                    self.held.clear();
                    self.inputs.source.close();
                }
                Wake::Outcome(o) => self.step(TrackInput::Outcome(o)),
                Wake::Reset => self.step(TrackInput::Reset),
                Wake::Source(msg) => self.source(msg),
                Wake::Tick => self.tick()?,
            }
        }
    }

    fn source(&mut self, msg: Option<SourceMsg>) {
        match msg {
            None => self.source_open = false,
            Some(SourceMsg::Frame(mut f)) => {
                if !self.cfg.source.keyphasor {
                    f.keyphasor_ns.clear();
                }
                let end_ns = f.first_sample_time_ns + (f.len() as f64 / f.rate_hz * 1e9) as u64;
                self.data_now_ns = self.data_now_ns.max(end_ns);
                self.s.outputs.frame(&f);
                let mut windows = Vec::new();
                let verdict = self.s.windower.step(&f, &mut windows);
                self.held.extend(windows);
                if let Some((event, message)) = verdict.event(f.first_sample_time_ns) {
                    tracing::warn!(event, "{message}");
                    let e = SourceEvent { event, message };
                    self.s.outputs.source_event(&e, f.first_sample_time_ns);
                }
            }
            Some(SourceMsg::Event {
                event,
                message,
                reset,
                silent,
            }) => {
                if reset {
                    self.s.windower.reset();
                }
                if silent {
                    let before_seq = self.s.dispatcher.next_seq();
                    let notice = Notice::Silent {
                        reason: message.clone(),
                    };
                    self.step(TrackInput::Notice { before_seq, notice });
                }
                let at = self.data_time();
                self.s
                    .outputs
                    .source_event(&SourceEvent { event, message }, at);
            }
        }
    }

    fn counters(&self) -> Counters {
        let (t, o) = (&self.s.track, &self.s.outputs);
        o.counters(
            t.next_seq() + t.in_flight() as u64,
            self.inputs.overruns.load(Ordering::Relaxed),
            &self.s.windower.counters,
            self.t_start.elapsed().as_secs_f64(),
            self.hop_s,
        )
    }

    fn tick(&mut self) -> Result<()> {
        for (seq, reason) in self.s.pool.supervise()? {
            self.step(TrackInput::Outcome(Outcome::Failed { seq, reason }));
        }
        if self.last_counters.elapsed().as_secs_f64() >= self.cfg.daemon.counters_interval_s {
            self.last_counters = Instant::now();
            let c = self.counters();
            tracing::info!(
                windows_out = c.windows_out,
                failed = c.windows_failed,
                dropped = c.windows_dropped,
                overruns = c.source_overrun_frames,
                latency_s_p95 = c.latency_s_p95,
                "Counters."
            );
            let at = self.data_time();
            self.s.outputs.counters_record(&c, at);
        }
        let baseline = &self.s.track.tracker.baseline;
        let (oldest, newest) = baseline.learned_times();
        let t = Tick {
            learned_bands: baseline.learned_bands(),
            learned_oldest_ns: oldest,
            learned_newest_ns: newest,
        };
        self.s.outputs.tick(&t);
        self.storage();
        if self.last_save.elapsed().as_secs_f64() >= self.cfg.daemon.baseline_save_interval_s {
            self.save_baseline();
        }
        if self.drain_until.is_some_and(|t| Instant::now() > t) {
            let reason = "shutdown before its analysis finished";
            self.s
                .track
                .fail_in_flight(reason, unix_ns(), &mut self.out);
        }
        Ok(())
    }

    /// Storage: the budget applied now and then, and every fault, resumption and deletion
    /// recorded (faults and resumptions also as the `storage` state on the alert stream).
    fn storage(&mut self) {
        if self.last_budget.elapsed() >= BUDGET_INTERVAL {
            self.last_budget = Instant::now();
            self.s.files.lock().expect("run files").enforce(unix_ns());
        }
        let (events, ok) = {
            let mut f = self.s.files.lock().expect("run files");
            f.check_dir();
            (f.take_events(), f.storage_ok())
        };
        let at = self.data_time();
        for e in events {
            self.s.outputs.storage_event(&e, at);
            match e {
                StorageEvent::Fault { message, .. } => {
                    self.s
                        .track
                        .storage(false, &message, unix_ns(), &mut self.out)
                }
                StorageEvent::Resumed { message, .. } if ok => {
                    self.s
                        .track
                        .storage(true, &message, unix_ns(), &mut self.out)
                }
                _ => {}
            }
        }
    }

    /// Drains the run: a transient still open ends with it, workers leave, the source ends,
    /// the outputs finish and the baseline is saved. `summary` is completed from the tally.
    pub async fn finish(
        mut self,
        source: SourceThread,
        mut summary: super::app::Summary,
    ) -> Result<super::app::Summary> {
        self.s.track.finish(unix_ns(), &mut self.out);
        self.emit()?;
        self.shutdown.advance(Phase::Stopped);
        let Stages {
            dispatcher,
            pool,
            track,
            mut outputs,
            windower,
            ..
        } = self.s;
        pool.join().await;
        drop(self.inputs.source);
        let src_result = source
            .join()
            .map_err(|_| anyhow::anyhow!("the source thread panicked"))?;
        if let Err(e) = &src_result {
            tracing::error!(error = %format!("{e:#}"), "Source failed.");
        }
        let t = outputs.tally.clone();
        summary.windows_done = t.done;
        summary.windows_failed = t.failed;
        summary.windows_dropped = t.dropped;
        summary.alerts = t.alerts;
        summary.raised = t.raised;
        summary.data_s = t.data_s;
        summary.windows_published = dispatcher.next_seq();
        summary.learned_bands = track.tracker.baseline.learned_bands();
        summary.wall_s = self.t_start.elapsed().as_secs_f64();
        summary.stopped_by_signal |= self.stopped_by_signal;
        let c = outputs.counters(
            track.next_seq() + track.in_flight() as u64,
            self.inputs.overruns.load(Ordering::Relaxed),
            &windower.counters,
            summary.wall_s,
            self.hop_s,
        );
        let at = if self.data_now_ns > 0 {
            self.data_now_ns
        } else {
            unix_ns()
        };
        outputs.counters_record(&c, at);
        let summary_json = serde_json::to_string(&summary)?;
        outputs.finish(RunEnd { summary_json }).await;
        save_baseline(&self.baseline_path, &track.tracker.baseline)?;
        let lost = {
            let mut f = self.s.files.lock().expect("run files");
            f.check_dir();
            f.lost().map(String::from)
        };
        if let Some(lost) = lost {
            anyhow::bail!(
                "{lost}; the baseline was saved to {}",
                self.baseline_path.display()
            );
        }
        src_result.map(|_| summary)
    }
}
