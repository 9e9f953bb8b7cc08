//! The analyzer stage: worker threads that subscribe to the window service and each take their
//! share of the work units (one analysed channel of one window: unit seq x channels + c goes to
//! worker unit % workers), running CEEMDAN-CWT on each and returning a finished per-channel
//! [`ChannelResult`]: its orders, spectra and the [`Observation`] the tracker judges, phases
//! already referenced to the keyphasor marks the window carries. Splitting windows by channel
//! keeps a window's latency near one channel's analysis time when there are several workers.
//!
//! [`Analyzer::analyze`] is the synchronous core (no iceoryx2), also what `study detection`
//! runs; [`run`] is the thin loop around it.

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::time::{Duration, Instant};

use crate::dsp::analysis::{Speed, WindowAnalysis, WindowAnalyzer};
use crate::dsp::bearing::{BearingReading, EnvelopePlan};
use crate::dsp::cwt::{frequency_grid_into, CwtPlan, CwtScratch, Morlet, Padding};
use crate::dsp::integrate::Integrator;
use crate::dsp::orders::{OrderReading, SpeedSource};
use crate::dsp::transient::{Revolution, RevolutionScratch};
use crate::ipc::{self, WindowHeader};
use crate::monitor::transient::PhaseRef;
use crate::monitor::{referenced, BearingRules, Observation, QualityFault, Vector};

use super::shutdown::Shutdown;
use super::supervisor::WorkerTable;

pub const SCALOGRAM_ROWS: usize = 48;
pub const SCALOGRAM_COLS: usize = 256;

/// What one channel of one window gave.
#[derive(Debug, Clone)]
pub struct ChannelResult {
    pub name: String,
    /// What the tracker judges (quality `Err` when the data was bad).
    pub obs: Observation,
    pub fft: Vec<OrderReading>,
    pub cwt: Vec<OrderReading>,
    pub spectrum_hz: Vec<f64>,
    pub spectrum_raw: Vec<f64>,
    pub spectrum_band: Vec<f64>,
    /// Rotor-band scalogram [rows, cols], rows ascending in frequency.
    pub scalogram: Vec<f32>,
    /// The raw channel's 1X-3X per whole revolution between the window's keyphasor marks (the
    /// transient analysis; empty without marks).
    pub revolutions: Vec<Revolution>,
    /// What the revolutions' phases are against (the 1X when the marks came from the speed).
    pub revolutions_reference: PhaseRef,
}

impl ChannelResult {
    /// The result of an observation alone (no orders or spectra to record).
    pub fn of(name: &str, obs: Observation) -> Self {
        Self {
            name: name.into(),
            obs,
            fft: vec![],
            cwt: vec![],
            spectrum_hz: vec![],
            spectrum_raw: vec![],
            spectrum_band: vec![],
            scalogram: vec![],
            revolutions: vec![],
            revolutions_reference: PhaseRef::Keyphasor,
        }
    }

    /// A result with nothing in it yet, for [`Analyzer::analyze_into`] to fill.
    pub fn empty() -> Self {
        Self::of(
            "",
            Observation {
                window_seq: 0,
                start_s: 0.0,
                end_s: 0.0,
                rpm: 0.0,
                v1: Vector::new(0.0, 0.0),
                v2: Vector::new(0.0, 0.0),
                v3: Vector::new(0.0, 0.0),
                fft_2x: 0.0,
                coherence_2x: 0.0,
                line_db_2x: 0.0,
                bearing: None,
                imfs: vec![],
                quality: Ok(()),
            },
        )
    }
}

/// A worker's report: one channel of one window (the work unit), or a failed window.
#[derive(Debug)]
pub enum Outcome {
    Unit {
        seq: u64,
        channel: usize,
        result: Box<ChannelResult>,
        processing_s: f64,
        worker: usize,
    },
    Failed {
        seq: u64,
        reason: String,
    },
}

/// Where a window sits in time: its index, its span from the source's start, its centre on
/// the source clock (what phases are referenced at) and the keyphasor marks inside it (or
/// marks derived from the speed, which only the per-revolution analysis reads).
#[derive(Debug, Clone, Copy)]
pub struct WindowPlace<'a> {
    pub seq: u64,
    pub start_s: f64,
    pub end_s: f64,
    pub centre_ns: u64,
    pub marks: &'a [u64],
    pub marks_from_speed: bool,
}

impl WindowPlace<'_> {
    /// The keyphasor marks phases may be read against: none when they came from the speed.
    pub fn keyphasor(&self) -> &[u64] {
        if self.marks_from_speed {
            &[]
        } else {
            self.marks
        }
    }
}

/// The tracker's observation of one analysed channel: the rotor band's 1X, 2X and 3X against
/// the keyphasor (or against the 1X without one). One function for the daemon and the
/// studies.
pub fn observation(at: &WindowPlace, a: &WindowAnalysis) -> Observation {
    let mut obs = ChannelResult::empty().obs;
    observation_into(at, a, &mut obs);
    obs
}

/// [`observation`] into `obs`, its IMF list's buffer reused (its bearing reading is left as
/// it was).
fn observation_into(at: &WindowPlace, a: &WindowAnalysis, obs: &mut Observation) {
    let [v1, v2, v3] = referenced(&a.cwt, at.keyphasor(), at.centre_ns, a.speed_hz);
    (
        obs.window_seq,
        obs.start_s,
        obs.end_s,
        obs.rpm,
        obs.v1,
        obs.v2,
        obs.v3,
    ) = (at.seq, at.start_s, at.end_s, a.speed_hz * 60.0, v1, v2, v3);
    obs.fft_2x = a.fft.get(1).map_or(0.0, |o| o.amplitude);
    obs.coherence_2x = a.cwt.get(1).map_or(0.0, |o| o.coherence);
    obs.line_db_2x = a.line_db_2x;
    obs.imfs.clear();
    obs.imfs.extend_from_slice(&a.selection.chosen);
    obs.quality = Ok(());
}

fn bad(ch: &str, at: &WindowPlace, speed_rpm: f64, fault: QualityFault) -> ChannelResult {
    let obs = Observation {
        window_seq: at.seq,
        start_s: at.start_s,
        end_s: at.end_s,
        rpm: speed_rpm,
        v1: Vector::new(0.0, 0.0),
        v2: Vector::new(0.0, 0.0),
        v3: Vector::new(0.0, 0.0),
        fft_2x: 0.0,
        coherence_2x: 0.0,
        line_db_2x: 0.0,
        bearing: None,
        imfs: vec![],
        quality: Err(fault),
    };
    ChannelResult::of(ch, obs)
}

/// The revolutions of a window's channel `x` between its keyphasor marks; with marks from the
/// speed, locked to the 1X and with phases against each revolution's 1X.
pub fn revolutions_of(x: &[f64], rate_hz: f64, at: &WindowPlace) -> Vec<Revolution> {
    let mut out = Vec::new();
    revolutions_into(x, rate_hz, at, &mut RevolutionScratch::default(), &mut out);
    out
}

/// [`revolutions_of`] into `out` (cleared first) with the buffers of `s`.
fn revolutions_into(
    x: &[f64],
    rate_hz: f64,
    at: &WindowPlace,
    s: &mut RevolutionScratch,
    out: &mut Vec<Revolution>,
) {
    // Marks in samples from x[0]; the window's centre is x.len() / 2 samples in.
    let half = x.len() as f64 / 2.0;
    let mut marks = std::mem::take(&mut s.input);
    marks.clear();
    marks.extend(
        at.marks
            .iter()
            .map(|&m| (m as i128 - at.centre_ns as i128) as f64 * 1e-9 * rate_hz + half),
    );
    out.clear();
    crate::dsp::transient::revolutions_into(x, rate_hz, &marks, at.marks_from_speed, s, out);
    s.input = marks;
}

/// The bearing analysis of a window for channel `name` when the rules enable it: `plan` is
/// (re)built for the window's length and rate. One function for the daemon and the studies.
pub fn bearing_reading(
    plan: &mut Option<EnvelopePlan>,
    rules: &BearingRules,
    name: &str,
    x: &[f64],
    rate_hz: f64,
    speed_hz: f64,
) -> Option<BearingReading> {
    let mut out = None;
    bearing_reading_into(plan, rules, name, x, rate_hz, speed_hz, &mut out);
    out
}

/// [`bearing_reading`] into `out`, a previous reading's buffers reused.
fn bearing_reading_into(
    plan: &mut Option<EnvelopePlan>,
    rules: &BearingRules,
    name: &str,
    x: &[f64],
    rate_hz: f64,
    speed_hz: f64,
    out: &mut Option<BearingReading>,
) {
    if !rules.enabled || speed_hz <= 0.0 || x.len() < 64 {
        *out = None;
        return;
    }
    if plan
        .as_ref()
        .is_none_or(|p| p.len() != x.len() || p.rate_hz() != rate_hz)
    {
        *plan = Some(EnvelopePlan::new(x.len(), rate_hz));
    }
    let Some(p) = plan.as_mut() else { return };
    let orders = rules.geometry_of(name).orders();
    match out {
        Some(r) => p.analyze_into(x, speed_hz, &orders, r),
        None => *out = Some(p.analyze(x, speed_hz, &orders)),
    }
}

/// One worker's analysis state: the window analyzer (sharing the pool's CEEMDAN plan), the CWT
/// plan of the spectra (re-planned in place when the speed moves), the bearing analysis, each
/// channel's previous rotor band, and the buffers a window's analysis reuses (so a worker
/// allocates nothing per window but the result it hands on: tests/alloc_per_window.rs).
pub struct Analyzer {
    pub window: WindowAnalyzer,
    pub scalograms: bool,
    /// Per analysed channel: an RMS below this is silent (tracker.silent_rms_m, _mps, _mps2 in
    /// the channel's units).
    pub silent_rms: Vec<f64>,
    pub bearing: BearingRules,
    envelope: Option<EnvelopePlan>,
    spectra: Option<CwtPlan<f32>>,
    freqs: Vec<f64>,
    scratch: CwtScratch<f32>,
    analysis: WindowAnalysis,
    revolutions: RevolutionScratch,
    previous: Vec<Option<Vec<usize>>>,
    /// Per channel: integrate (SI factor, order) before the analysis.
    integrate: Vec<Option<(f64, u32)>>,
    integrate_highpass_hz: f64,
    integrator: Option<Integrator>,
    integrated: Vec<f64>,
}

impl Analyzer {
    pub fn new(
        window: WindowAnalyzer,
        channels: usize,
        scalograms: bool,
        silent_rms: Vec<f64>,
        bearing: BearingRules,
    ) -> Self {
        Self {
            window,
            scalograms,
            silent_rms,
            bearing,
            envelope: None,
            spectra: None,
            freqs: Vec::new(),
            scratch: CwtScratch::default(),
            analysis: WindowAnalysis::default(),
            revolutions: RevolutionScratch::default(),
            previous: vec![None; channels],
            integrate: vec![None; channels],
            integrate_highpass_hz: 5.0,
            integrator: None,
            integrated: Vec::new(),
        }
    }

    /// Integrates the channels marked in `integrate` (their unit's SI factor and the order)
    /// before the analysis, high-passed at `highpass_hz`.
    pub fn with_integration(
        mut self,
        integrate: Vec<Option<(f64, u32)>>,
        highpass_hz: f64,
    ) -> Self {
        self.integrate = integrate;
        self.integrate_highpass_hz = highpass_hz;
        self
    }

    /// Analyses channel `index` (named `name`) of a window.
    pub fn analyze(
        &mut self,
        index: usize,
        name: &str,
        x: &[f64],
        rate: f64,
        speed_rpm: f64,
        at: &WindowPlace,
    ) -> ChannelResult {
        let mut out = ChannelResult::empty();
        self.analyze_into(index, name, x, rate, speed_rpm, at, &mut out);
        out
    }

    /// [`Analyzer::analyze`] into `out`, whose buffers are reused: once they and the worker's
    /// have grown, a window of good data allocates nothing (a bad one allocates its reason).
    #[allow(clippy::too_many_arguments)]
    pub fn analyze_into(
        &mut self,
        index: usize,
        name: &str,
        x: &[f64],
        rate: f64,
        speed_rpm: f64,
        at: &WindowPlace,
        out: &mut ChannelResult,
    ) {
        if let Some(i) = x.iter().position(|v| !v.is_finite()) {
            *out = bad(name, at, speed_rpm, QualityFault::NonFinite { index: i });
            return;
        }
        // The bearing envelope reads the sensor as it is (an impact's ringing is high-frequency
        // acceleration); everything else reads the integral when one is asked for.
        let sensor = x;
        let x: &[f64] = match self.integrate.get(index).copied().flatten() {
            Some((scale, order)) => {
                if self
                    .integrator
                    .as_ref()
                    .is_none_or(|p| p.len() != x.len() || p.rate_hz() != rate)
                {
                    self.integrator =
                        Some(Integrator::new(x.len(), rate, self.integrate_highpass_hz));
                }
                let mut out = std::mem::take(&mut self.integrated);
                self.integrator
                    .as_mut()
                    .expect("planned above")
                    .run(x, scale, order, &mut out);
                self.integrated = out;
                &self.integrated
            }
            None => x,
        };
        let mean = x.iter().sum::<f64>() / x.len() as f64;
        let rms = (x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / x.len() as f64).sqrt();
        let floor = self.silent_rms.get(index).copied().unwrap_or(0.0);
        if rms < floor || rms == 0.0 {
            *out = bad(name, at, speed_rpm, QualityFault::Silent { rms, floor });
            return;
        }
        let speed = if speed_rpm > 0.0 {
            Speed::Known {
                hz: speed_rpm / 60.0,
                source: SpeedSource::Channel,
            }
        } else {
            Speed::Estimate {
                min_hz: 2.0,
                max_hz: 250.0,
            }
        };
        let a = &mut self.analysis;
        if let Err(e) = self
            .window
            .analyze_into(x, speed, self.previous[index].as_deref(), a)
        {
            *out = bad(name, at, speed_rpm, QualityFault::Analysis(e.to_string()));
            return;
        }
        match &mut self.previous[index] {
            Some(p) => p.clone_from(&a.selection.chosen),
            p => *p = Some(a.selection.chosen.clone()),
        }
        let f = a.speed_hz;
        frequency_grid_into(
            (0.25 * f).max(1.0),
            (6.0 * f).min(rate / 2.5),
            SCALOGRAM_ROWS,
            true,
            &mut self.freqs,
        );
        let planner = self.window.planner();
        let planned = match &mut self.spectra {
            Some(p) => p.replan(
                x.len(),
                rate,
                &self.freqs,
                Morlet::default(),
                Padding::Reflect,
                planner,
            ),
            None => CwtPlan::new(
                x.len(),
                rate,
                &self.freqs,
                Morlet::default(),
                Padding::Reflect,
                planner,
            )
            .map(|p| self.spectra = Some(p)),
        };
        out.spectrum_raw.clear();
        out.spectrum_band.clear();
        out.scalogram.clear();
        if let (Ok(()), Some(plan)) = (planned, &self.spectra) {
            // The spectra and the thumbnail are read from the rows' envelopes, sampled every
            // few samples, not the full rows: one pass over the band's rows gives its spectrum
            // and the thumbnail, with no [rows, n] matrix.
            let cols = if self.scalograms { SCALOGRAM_COLS } else { 0 };
            plan.envelope_means_and_thumbnail(
                x,
                0,
                &mut out.spectrum_raw,
                &mut out.scalogram,
                &mut self.scratch,
            );
            plan.envelope_means_and_thumbnail(
                &a.band,
                cols,
                &mut out.spectrum_band,
                &mut out.scalogram,
                &mut self.scratch,
            );
        }
        out.spectrum_hz.clone_from(&self.freqs);
        observation_into(at, a, &mut out.obs);
        bearing_reading_into(
            &mut self.envelope,
            &self.bearing,
            name,
            sensor,
            rate,
            a.speed_hz,
            &mut out.obs.bearing,
        );
        revolutions_into(x, rate, at, &mut self.revolutions, &mut out.revolutions);
        out.name.clear();
        out.name.push_str(name);
        out.fft.clone_from(&a.fft);
        out.cwt.clone_from(&a.cwt);
        out.revolutions_reference = if at.marks_from_speed {
            PhaseRef::OneX
        } else {
            PhaseRef::Keyphasor
        };
    }
}

pub struct WorkerCtx {
    pub id: usize,
    pub workers: usize,
    pub generation: u64,
    pub rig: String,
    pub analyzer: Analyzer,
    /// Channels to analyse (names in the window).
    pub channels: Vec<String>,
    pub table: WorkerTable,
    pub shutdown: Shutdown,
    pub tx: tokio::sync::mpsc::UnboundedSender<Outcome>,
    pub ready: std::sync::mpsc::Sender<usize>,
}

/// A fault to inject for tests of the supervision (`ROTORWATCH_FAULT=panic@SEQ,stall@SEQ`).
fn injected(seq: u64) -> Option<&'static str> {
    let spec = std::env::var("ROTORWATCH_FAULT").ok()?;
    for part in spec.split(',') {
        let (what, at) = part.split_once('@')?;
        if at.trim().parse::<u64>().ok() == Some(seq) {
            return match what.trim() {
                "panic" => Some("panic"),
                "stall" => Some("stall"),
                _ => None,
            };
        }
    }
    None
}

pub fn run(mut ctx: WorkerCtx) {
    let span = tracing::info_span!("worker", id = ctx.id, generation = ctx.generation);
    let _e = span.enter();
    if let Err(e) = worker_loop(&mut ctx) {
        tracing::error!(error = %e, "Worker stopped.");
    }
}

/// The window's place in time from its header.
fn place(h: &WindowHeader) -> (f64, f64, u64) {
    let dur_ns = (h.samples as f64 / h.rate_hz * 1e9).round() as u64;
    let t0 = h.start_time_ns.saturating_sub(h.source_start_ns) as f64 * 1e-9;
    (t0, t0 + dur_ns as f64 * 1e-9, h.start_time_ns + dur_ns / 2)
}

fn worker_loop(ctx: &mut WorkerCtx) -> Result<(), ipc::IpcError> {
    let node = ipc::node(&format!(
        "rotorwatch-{}-worker{}-{}",
        ctx.rig, ctx.id, ctx.generation
    ))?;
    let service = ipc::window_service(&node, &ctx.rig, ctx.workers)?;
    let subscriber = service
        .subscriber_builder()
        .create()
        .map_err(|e| ipc::err("window subscriber", e))?;
    let events = ipc::event_service(&node, &ipc::window_service_name(&ctx.rig))?;
    let listener = events
        .listener_builder()
        .create()
        .map_err(|e| ipc::err("window listener", e))?;
    // Ready handshake: the subscriber has received once, so the publisher sees it connected.
    let _ = subscriber.receive();
    let _ = ctx.ready.send(ctx.id);
    let nch = ctx.channels.len();
    let mut buf: Vec<Vec<f64>> = vec![Vec::new(); nch];
    // The analysis fills this one result in place; what is handed on is a copy of it. The
    // other per-window lists are reused too.
    let mut result = ChannelResult::empty();
    let (mut mine, mut missing, mut marks, mut results) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    loop {
        if ctx.shutdown.stopped() || ctx.table.lock().retired(ctx.id, ctx.generation) {
            return Ok(());
        }
        let _ = listener.timed_wait(|_| {}, Duration::from_millis(50));
        loop {
            let sample = match subscriber.receive() {
                Ok(Some(s)) => s,
                Ok(None) => break,
                Err(e) => return Err(ipc::err("receive window", e)),
            };
            let h = *sample.user_header();
            let seq = h.sequence;
            mine.clear();
            mine.extend(
                (0..nch).filter(|&c| {
                    (seq * nch as u64 + c as u64) % ctx.workers as u64 == ctx.id as u64
                }),
            );
            if mine.is_empty() || !ctx.table.lock().wanted(seq) {
                continue;
            }
            let n = h.samples as usize;
            let data = sample.payload();
            let names = &h.channel_names[..(h.channels as usize).min(ipc::MAX_CHANNELS)];
            missing.clear();
            for &i in &mine {
                buf[i].clear();
                match names.iter().position(|n| ipc::name_is(n, &ctx.channels[i])) {
                    Some(k) if data.len() >= (k + 1) * n => {
                        buf[i].extend(data[k * n..(k + 1) * n].iter().map(|&v| v as f64))
                    }
                    _ => missing.push(i),
                }
            }
            drop(sample);
            marks.clear();
            marks.extend_from_slice(
                &h.keyphasor_ns[..(h.keyphasor_count as usize).min(ipc::MAX_KEYPHASOR)],
            );
            let (start_s, end_s, centre_ns) = place(&h);
            let at = WindowPlace {
                seq,
                start_s,
                end_s,
                centre_ns,
                marks: &marks,
                marks_from_speed: h.marks_from_speed != 0,
            };
            ctx.table
                .lock()
                .begin(ctx.id, ctx.generation, seq, Instant::now());
            let fault = injected(seq);
            results.clear();
            let outcome = catch_unwind(AssertUnwindSafe(|| {
                match fault {
                    Some("panic") => panic!("injected fault at window {seq}"),
                    Some(_) => std::thread::sleep(Duration::from_secs(3600)),
                    None => {}
                }
                for &i in &mine {
                    let t0 = Instant::now();
                    let ch = &ctx.channels[i];
                    if missing.contains(&i) {
                        result = bad(ch, &at, h.speed_rpm, QualityFault::Missing);
                    } else {
                        ctx.analyzer.analyze_into(
                            i,
                            ch,
                            &buf[i],
                            h.rate_hz,
                            h.speed_rpm,
                            &at,
                            &mut result,
                        );
                    }
                    results.push((i, result.clone(), t0.elapsed().as_secs_f64()));
                }
            }));
            let retired = {
                let mut t = ctx.table.lock();
                t.end(ctx.id, ctx.generation);
                t.retired(ctx.id, ctx.generation)
            };
            if retired {
                // Replaced while stalled: the supervisor already recorded this window.
                return Ok(());
            }
            let sent = match outcome {
                Ok(()) => results.drain(..).all(|(channel, r, processing_s)| {
                    ctx.tx
                        .send(Outcome::Unit {
                            seq,
                            channel,
                            result: Box::new(r),
                            processing_s,
                            worker: ctx.id,
                        })
                        .is_ok()
                }),
                Err(p) => {
                    let msg = p
                        .downcast_ref::<String>()
                        .cloned()
                        .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
                        .unwrap_or_else(|| "panic".into());
                    ctx.tx
                        .send(Outcome::Failed {
                            seq,
                            reason: format!("worker {} panicked: {msg}", ctx.id),
                        })
                        .is_ok()
                }
            };
            if !sent {
                return Ok(());
            }
        }
    }
}

/// What every worker of a pool shares: how to build one.
#[derive(Clone)]
pub struct PoolSpec {
    pub rig: String,
    pub workers: usize,
    pub plan: std::sync::Arc<crate::dsp::ceemdan::CeemdanPlan>,
    pub rate_hz: f64,
    pub ridge: crate::dsp::orders::Ridge,
    pub channels: Vec<String>,
    pub scalograms: bool,
    /// Per analysed channel, in its units.
    pub silent_rms: Vec<f64>,
    /// Per analysed channel: integrated before the analysis (its unit's SI factor and the
    /// order), or not.
    pub integrate: Vec<Option<(f64, u32)>>,
    pub integrate_highpass_hz: f64,
    pub bearing: BearingRules,
    pub table: WorkerTable,
    pub shutdown: Shutdown,
    pub tx: tokio::sync::mpsc::UnboundedSender<Outcome>,
}

impl PoolSpec {
    /// Starts worker `id` of `generation` on its own thread; it reports its id on `ready` once
    /// subscribed.
    pub fn spawn(
        &self,
        id: usize,
        generation: u64,
        ready: std::sync::mpsc::Sender<usize>,
    ) -> std::io::Result<std::thread::JoinHandle<()>> {
        use crate::dsp::{cwt::Morlet, select::SelectConfig};
        let window = WindowAnalyzer::with_plan(
            self.plan.clone(),
            self.rate_hz,
            SelectConfig::default(),
            Morlet::default(),
        )
        .with_ridge(self.ridge);
        let analyzer = Analyzer::new(
            window,
            self.channels.len(),
            self.scalograms,
            self.silent_rms.clone(),
            self.bearing.clone(),
        )
        .with_integration(self.integrate.clone(), self.integrate_highpass_hz);
        let ctx = WorkerCtx {
            id,
            workers: self.workers,
            generation,
            rig: self.rig.clone(),
            analyzer,
            channels: self.channels.clone(),
            table: self.table.clone(),
            shutdown: self.shutdown.clone(),
            tx: self.tx.clone(),
            ready,
        };
        std::thread::Builder::new()
            .name(format!("rw-worker{id}"))
            .spawn(move || run(ctx))
    }
}

/// The worker pool: its threads, supervised through the [`WorkerTable`].
pub struct Pool {
    spec: PoolSpec,
    handles: Vec<Option<std::thread::JoinHandle<()>>>,
    ready: std::sync::mpsc::Receiver<usize>,
    ready_tx: std::sync::mpsc::Sender<usize>,
}

impl Pool {
    /// Starts every worker and waits until each has subscribed.
    pub fn start(spec: PoolSpec) -> anyhow::Result<Self> {
        let (ready_tx, ready) = std::sync::mpsc::channel();
        let handles = (0..spec.workers)
            .map(|i| spec.spawn(i, 0, ready_tx.clone()).map(Some))
            .collect::<std::io::Result<_>>()?;
        for _ in 0..spec.workers {
            anyhow::Context::context(
                ready.recv_timeout(Duration::from_secs(20)),
                "a worker did not come up",
            )?;
        }
        Ok(Self {
            spec,
            handles,
            ready,
            ready_tx,
        })
    }

    /// Replaces stalled and dead workers; returns the windows that failed with them.
    pub fn supervise(&mut self) -> anyhow::Result<Vec<(u64, String)>> {
        let stopping = self.spec.shutdown.stopped();
        let dead: Vec<bool> = self
            .handles
            .iter()
            .map(|h| h.as_ref().is_some_and(|h| h.is_finished()) && !stopping)
            .collect();
        let replacements = self.spec.table.lock().step(Instant::now(), &dead);
        let mut failed = Vec::new();
        for r in replacements {
            tracing::error!(worker = r.worker, "Worker stalled or died: replacing it.");
            failed.extend(r.failed);
            // A stalled thread cannot be stopped: it is detached and exits when it wakes.
            self.handles[r.worker] = Some(self.spec.spawn(
                r.worker,
                r.generation,
                self.ready_tx.clone(),
            )?);
            let _ = self.ready.recv_timeout(Duration::from_secs(20));
        }
        Ok(failed)
    }

    /// Joins the workers that leave within 2 s each (a stalled one is left behind).
    pub async fn join(self) {
        for h in self.handles.into_iter().flatten() {
            let deadline = Instant::now() + Duration::from_secs(2);
            while !h.is_finished() && Instant::now() < deadline {
                tokio::time::sleep(Duration::from_millis(10)).await;
            }
            if h.is_finished() {
                let _ = h.join();
            }
        }
    }
}
