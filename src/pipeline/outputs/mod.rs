//! Everything a run emits to, behind one interface.
//!
//! An [`Output`] takes what the tracking stage judged ([`Output::tracked`]: windows, alerts,
//! failures, transients), the results records encoded from it once ([`Output::record`], the
//! shapes results.mcap's topics hold), the source's frames ([`Output::frame`]), a periodic
//! [`Output::tick`], and [`Output::finish`] at shutdown. [`Outputs`] is the one owner that fans
//! each of these out to every output, in the order they were built, and tallies the run.
//! [`build`] makes every output from the configuration in one place; an output that is not
//! configured is not built.
//!
//! The outputs, one file each:
//! - [`results`]: the run's rotating results-<UTC>.mcap files (every record);
//! - [`alert_log`]: alerts.jsonl, one JSON line per alert;
//! - [`alert_stream`]: the iceoryx2 alert stream `rotorwatch/<rig>/alert`;
//! - [`capture`]: the raw recording's on-alert capture (`recording.raw = "on_alert"`);
//! - [`live_view`]: the Foxglove WebSocket live view (`[live]`);
//! - [`fleet`]: the Zenoh fleet bridge (`[fleet]`);
//! - [`plant`]: the Modbus TCP plant table (`[plant]`);
//! - [`mqtt`]: alerts and status to an MQTT broker (`[mqtt]`).
//!
//! A new output is a file here that implements [`Output`], plus one line in [`build`].

pub mod alert_log;
pub mod alert_stream;
pub mod capture;
pub mod fleet;
pub mod live_view;
pub mod mqtt;
pub mod plant;
pub mod records;
pub mod results;

use std::collections::BTreeMap;
use std::future::Future;
use std::pin::Pin;
use std::sync::Arc;
use std::time::Instant;

use anyhow::Result;

use super::alert::AlertKind;
use super::files::{Shared, StorageEvent};
use super::sources::Capture;
use super::track::Tracked;
use super::windower::{Window, WindowerCounters};
use crate::config::{listen_addr, DaemonConfig};
use crate::recording::results::Record;
use crate::source::{ChannelInfo, Frame};
use crate::units::Unit;
use records::{Counters, RecordEncoder, SourceEvent};

/// What an output's finish waits for (a network output drains its queue).
pub type Finishing = Pin<Box<dyn Future<Output = ()>>>;

/// The state the periodic tick reports.
#[derive(Debug, Clone, Default)]
pub struct Tick {
    /// Speed bands with a learned baseline, and the oldest and newest learning times, Unix ns.
    pub learned_bands: usize,
    pub learned_oldest_ns: Option<u64>,
    pub learned_newest_ns: Option<u64>,
}

/// How the run ended: the summary the results file closes with.
pub struct RunEnd {
    pub summary_json: String,
}

/// One thing a run emits to. Every method has a default that ignores its input, so an output
/// implements what it carries.
pub trait Output {
    /// What the output is, for logs ("results", "live view").
    fn name(&self) -> &'static str;

    /// One output of the tracking stage; an alert's `data_time_ns` is set, `origin_ns` is the
    /// source clock's origin (the window times of `t` count from it).
    fn tracked(&mut self, _t: &Tracked, _origin_ns: u64) -> Result<()> {
        Ok(())
    }

    /// One results record, encoded once for every output that carries records.
    fn record(&mut self, _r: &Record) {}

    /// One source frame as it arrives.
    fn frame(&mut self, _f: &Frame) {}

    /// The periodic tick (every 250 ms): retries, late joiners, status.
    fn tick(&mut self, _t: &Tick) {}

    /// Finishes at shutdown: files closed, queues drained. The future is awaited before the
    /// run returns.
    fn finish(self: Box<Self>, _end: &RunEnd) -> Finishing {
        Box::pin(async {})
    }
}

/// What a run has produced so far.
#[derive(Debug, Clone, Default)]
pub struct Tally {
    pub done: u64,
    pub failed: u64,
    pub dropped: u64,
    pub alerts: u64,
    pub raised: u64,
    /// End of the last judged window, s from the source's start.
    pub data_s: f64,
    pub processing_s: Vec<f64>,
    pub latency_s: Vec<f64>,
}

/// The one owner of a run's outputs: encodes what comes once and hands it to each, in order.
pub struct Outputs {
    encoder: RecordEncoder,
    outputs: Vec<Box<dyn Output>>,
    published_at: BTreeMap<u64, Instant>,
    pub tally: Tally,
}

impl Outputs {
    pub fn new(encoder: RecordEncoder, outputs: Vec<Box<dyn Output>>) -> Self {
        Self {
            encoder,
            outputs,
            published_at: BTreeMap::new(),
            tally: Tally::default(),
        }
    }

    /// The outputs' names, in order.
    pub fn names(&self) -> Vec<&'static str> {
        self.outputs.iter().map(|o| o.name()).collect()
    }

    /// Hands every record encoded so far to every output.
    fn fan_out(&mut self) {
        for r in self.encoder.take() {
            for o in &mut self.outputs {
                o.record(&r);
            }
        }
    }

    /// Window `seq` was just published (its latency counts from now).
    pub fn published(&mut self, seq: u64) {
        self.published_at.insert(seq, Instant::now());
    }

    /// A window skipped because the queue was full.
    pub fn dropped(&mut self, w: &Window) {
        let (t0, t1) = (w.start_s(), w.end_s());
        tracing::warn!(start_s = t0, "Window dropped: the queue is full.");
        self.tally.dropped += 1;
        self.encoder.dropped(
            t0,
            t1,
            w.end_ns(),
            w.speed_rpm,
            "queue full (overflow = drop_newest)",
        );
        self.fan_out();
    }

    /// One output of the tracking stage; `origin_ns` is the source clock's origin (alerts are
    /// logged on the source clock).
    pub fn emit(&mut self, mut t: Tracked, origin_ns: u64) -> Result<()> {
        match &mut t {
            Tracked::Window(w) => {
                let latency = self
                    .published_at
                    .remove(&w.info.seq)
                    .map_or(0.0, |t| t.elapsed().as_secs_f64());
                self.tally.done += 1;
                self.tally.data_s = self.tally.data_s.max(w.info.end_s);
                self.tally.processing_s.push(w.processing_s);
                self.tally.latency_s.push(latency);
                self.encoder.window(w, latency);
            }
            Tracked::Failed { info, reason } => {
                self.published_at.remove(&info.seq);
                self.tally.failed += 1;
                tracing::error!(window = info.seq, %reason, "Window failed.");
                self.encoder.failed(info, reason);
            }
            Tracked::Transient(tr) => {
                let (rec, verdict) = &**tr;
                let at = origin_ns + (rec.end_s.max(0.0) * 1e9).round() as u64;
                self.encoder.transient(rec, verdict.as_ref(), at);
            }
            Tracked::Alert(a) => {
                // One clock: the alert names the data it is about on the source clock.
                a.data_time_ns = origin_ns + (a.end_s.max(0.0) * 1e9).round() as u64;
                if a.kind == AlertKind::Raised {
                    self.tally.raised += 1;
                    tracing::warn!(channel = %a.channel, kind = a.kind.name(), "{}", a.message);
                } else {
                    tracing::info!(channel = %a.channel, kind = a.kind.name(), "{}", a.message);
                }
                self.tally.alerts += 1;
                self.encoder.alert(a, a.data_time_ns);
            }
        }
        for o in &mut self.outputs {
            o.tracked(&t, origin_ns)?;
        }
        self.fan_out();
        Ok(())
    }

    /// A source frame.
    pub fn frame(&mut self, f: &Frame) {
        for o in &mut self.outputs {
            o.frame(f);
        }
    }

    /// What the source reported, on `/source`.
    pub fn source_event(&mut self, e: &SourceEvent, time_ns: u64) {
        self.encoder.source_event(e, time_ns);
        self.fan_out();
    }

    /// A storage fault, resumption or deletion, on `/storage`.
    pub fn storage_event(&mut self, e: &StorageEvent, time_ns: u64) {
        self.encoder.storage_event(e, time_ns);
        self.fan_out();
    }

    /// The counters, on `/counters`.
    pub fn counters_record(&mut self, c: &Counters, time_ns: u64) {
        self.encoder.counters(c, time_ns);
        self.fan_out();
    }

    pub fn tick(&mut self, t: &Tick) {
        for o in &mut self.outputs {
            o.tick(t);
        }
    }

    /// Finishes every output in order.
    pub async fn finish(self, end: RunEnd) {
        for o in self.outputs {
            o.finish(&end).await;
        }
    }

    /// The counters now.
    pub fn counters(
        &self,
        windows_in: u64,
        overruns: u64,
        w: &WindowerCounters,
        wall_s: f64,
        hop_s: f64,
    ) -> Counters {
        let (t, pct) = (&self.tally, crate::dsp::stats::percentile);
        Counters {
            windows_in,
            windows_out: t.done,
            windows_failed: t.failed,
            windows_dropped: t.dropped,
            alerts: t.alerts,
            source_overrun_frames: overruns,
            gaps: w.gaps,
            late_frames: w.late_frames,
            rejected_frames: w.rejected_frames,
            processing_s_p50: pct(&t.processing_s, 0.5),
            processing_s_max: pct(&t.processing_s, 1.0),
            latency_s_p50: pct(&t.latency_s, 0.5),
            latency_s_p95: pct(&t.latency_s, 0.95),
            real_time_factor: t.done as f64 * hop_s / wall_s.max(1e-9),
        }
    }
}

/// What the outputs are built from, beyond the configuration.
pub struct OutputContext<'a> {
    pub cfg: &'a DaemonConfig,
    pub rig: &'a str,
    /// Every source channel, and the analysed ones with their (display) units.
    pub chans: &'a [ChannelInfo],
    pub units: &'a [(String, Unit)],
    pub rate_hz: f64,
    pub run_start_ns: u64,
    pub files: Shared,
    /// The results files' metadata (rig, config, channels, ...).
    pub meta: BTreeMap<String, String>,
    /// The raw recording's capture (with `raw = "on_alert"`).
    pub capture: Option<(Arc<Capture>, f64, f64)>,
    /// The iceoryx2 alert stream, created before the run directory was claimed.
    pub alert_stream: alert_stream::AlertPublisher,
    /// Where a plant output sends a reset request.
    pub reset: tokio::sync::mpsc::UnboundedSender<()>,
}

/// Every configured output of a run, in the order they take each event.
pub async fn build(c: OutputContext<'_>) -> Result<Outputs> {
    let cfg = c.cfg;
    let analysed: Vec<String> = c.units.iter().map(|(n, _)| n.clone()).collect();
    let unit_names = c
        .units
        .iter()
        .map(|(n, u)| (n.clone(), u.name.clone()))
        .collect();
    let encoder = RecordEncoder::new(c.rig, cfg.analysis.scalograms, unit_names);
    let mut out: Vec<Box<dyn Output>> = Vec::new();
    if let Some((capture, pre_s, post_s)) = c.capture {
        out.push(Box::new(capture::AlertCapture::new(capture, pre_s, post_s)));
    }
    if !cfg.plant.modbus_tcp.is_empty() {
        let addr =
            listen_addr("plant.modbus_tcp", &cfg.plant.modbus_tcp).map_err(anyhow::Error::msg)?;
        out.push(Box::new(
            plant::PlantOutput::start(
                addr,
                cfg.plant.max_connections as usize,
                c.units,
                c.reset.clone(),
            )
            .await?,
        ));
    }
    out.push(Box::new(c.alert_stream));
    out.push(Box::new(alert_log::AlertLog::new(c.files.clone())));
    out.push(Box::new(results::ResultsFile::new(
        c.files.clone(),
        &cfg.recording,
        c.meta,
    )));
    if !cfg.live.foxglove_ws.is_empty() {
        let addr =
            listen_addr("live.foxglove_ws", &cfg.live.foxglove_ws).map_err(anyhow::Error::msg)?;
        let tap = (cfg.live.waveform_hz > 0.0)
            .then(|| live_view::WaveformTap::new(c.chans, c.rate_hz, cfg.live.waveform_hz));
        let view = live_view::LiveView::start(
            addr,
            c.rig,
            records::all_schemas(),
            &RecordEncoder::topics(&analysed, cfg.analysis.scalograms),
            tap,
        )
        .await?;
        tracing::info!(%addr, port = view.port(), "Foxglove WebSocket live view listening.");
        out.push(Box::new(view));
    }
    if let Some(z) = &cfg.fleet.zenoh {
        let bridge =
            fleet::FleetBridge::start(z, &cfg.fleet.site, c.rig, &analysed, c.run_start_ns).await?;
        out.push(Box::new(bridge));
    }
    if !cfg.mqtt.broker.is_empty() {
        out.push(Box::new(mqtt::MqttOutput::start(&cfg.mqtt, c.rig)?));
    }
    Ok(Outputs::new(encoder, out))
}
