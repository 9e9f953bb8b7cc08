//! Worker threads: each subscribes to the window service and takes its share of the work units
//! (one analysed channel of one window: unit seq x channels + c goes to worker unit % workers),
//! running CEEMDAN-CWT on each. Splitting windows by channel keeps the latency of a window near
//! one channel's analysis time when there are several workers.

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::{Duration, Instant};

use rustfft::FftPlanner;

use crate::dsp::analysis::{Speed, WindowAnalyzer};
use crate::dsp::cwt::{frequency_grid, CwtPlan, CwtScratch, Morlet, Padding};
use crate::dsp::orders::{OrderReading, SpeedSource};
use crate::ipc;

use super::app::Shared;

/// What one channel of one window gave.
#[derive(Debug, Clone)]
pub struct ChannelOutcome {
    pub name: String,
    pub quality: Result<(), String>,
    pub fft: Vec<OrderReading>,
    pub cwt: Vec<OrderReading>,
    pub imfs: Vec<usize>,
    pub spectrum_hz: Vec<f64>,
    pub spectrum_raw: Vec<f64>,
    pub spectrum_band: Vec<f64>,
    /// Rotor-band scalogram [rows, cols], rows ascending in frequency.
    pub scalogram: Vec<f32>,
}

/// A worker's report: one channel of one window (the work unit), or a failed window.
#[derive(Debug)]
pub enum Outcome {
    Unit { seq: u64, channel: usize, outcome: ChannelOutcome, processing_s: f64, worker: usize },
    Failed { seq: u64, reason: String },
}

pub const SCALOGRAM_ROWS: usize = 48;
pub const SCALOGRAM_COLS: usize = 256;

pub struct WorkerCtx {
    pub id: usize,
    pub workers: usize,
    pub generation: u64,
    pub rig: String,
    pub analyzer: WindowAnalyzer,
    /// Channels to analyse (names in the window).
    pub channels: Vec<String>,
    pub scalograms: bool,
    pub shared: Arc<Shared>,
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

struct Spectra {
    plan: Option<CwtPlan<f32>>,
    scratch: CwtScratch<f32>,
}

pub fn run(mut ctx: WorkerCtx) {
    let id = ctx.id;
    if let Err(e) = worker_loop(&mut ctx) {
        tracing::error!("worker {id}: {e}");
    }
}

fn worker_loop(ctx: &mut WorkerCtx) -> Result<(), ipc::IpcError> {
    let node = ipc::node(&format!("rotorwatch-{}-worker{}-{}", ctx.rig, ctx.id, ctx.generation))?;
    let service = ipc::window_service(&node, &ctx.rig)?;
    let subscriber = service.subscriber_builder().create().map_err(|e| ipc::err("window subscriber", e))?;
    let events = ipc::event_service(&node, &ipc::window_service_name(&ctx.rig))?;
    let listener = events.listener_builder().create().map_err(|e| ipc::err("window listener", e))?;
    // Ready handshake: the subscriber has received once, so the publisher sees it connected.
    let _ = subscriber.receive();
    let _ = ctx.ready.send(ctx.id);
    let mut spectra = Spectra { plan: None, scratch: CwtScratch::default() };
    let mut previous: Vec<Option<Vec<usize>>> = vec![None; ctx.channels.len()];
    let mut buf: Vec<Vec<f64>> = Vec::new();
    loop {
        if ctx.shared.stop_workers.load(Ordering::SeqCst) || ctx.shared.retired(ctx.id, ctx.generation) {
            return Ok(());
        }
        let _ = listener.timed_wait(|_| {}, Duration::from_millis(50));
        loop {
            let sample = match subscriber.receive() {
                Ok(Some(s)) => s,
                Ok(None) => break,
                Err(e) => return Err(ipc::err("receive window", e)),
            };
            let w = sample.payload();
            let seq = w.sequence;
            let nch = ctx.channels.len() as u64;
            let mine: Vec<usize> = (0..ctx.channels.len()).filter(|&c| (seq * nch + c as u64) % ctx.workers as u64 == ctx.id as u64).collect();
            if mine.is_empty() || !ctx.shared.wanted(seq) {
                continue;
            }
            let n = w.samples as usize;
            let rate = w.rate_hz;
            let speed_rpm = w.speed_rpm;
            let names: Vec<String> = (0..w.channels as usize).map(|k| ipc::name_str(&w.channel_names[k])).collect();
            buf.resize_with(ctx.channels.len(), Vec::new);
            let mut missing = Vec::new();
            for &i in &mine {
                buf[i].clear();
                match names.iter().position(|n| *n == ctx.channels[i]) {
                    Some(k) => buf[i].extend(w.data[k][..n].iter().map(|&v| v as f64)),
                    None => missing.push(i),
                }
            }
            drop(sample);
            ctx.shared.set_busy(ctx.id, ctx.generation, Some(seq));
            let fault = injected(seq);
            let mut outcomes = Vec::new();
            let result = catch_unwind(AssertUnwindSafe(|| {
                match fault {
                    Some("panic") => panic!("injected fault at window {seq}"),
                    Some(_) => std::thread::sleep(Duration::from_secs(3600)),
                    None => {}
                }
                for &i in &mine {
                    let t0 = Instant::now();
                    let ch = &ctx.channels[i];
                    let o = if missing.contains(&i) {
                        bad(ch, "channel missing from the window".into())
                    } else {
                        analyze_channel(&mut ctx.analyzer, &mut spectra, ch, &buf[i], rate, speed_rpm, previous[i].as_deref(), ctx.scalograms)
                    };
                    if o.quality.is_ok() {
                        previous[i] = Some(o.imfs.clone());
                    }
                    outcomes.push((i, o, t0.elapsed().as_secs_f64()));
                }
            }));
            ctx.shared.set_busy(ctx.id, ctx.generation, None);
            if ctx.shared.retired(ctx.id, ctx.generation) {
                // Replaced while stalled: the supervisor already recorded this window.
                return Ok(());
            }
            let reports: Vec<Outcome> = match result {
                Ok(()) => outcomes.into_iter().map(|(channel, outcome, processing_s)| Outcome::Unit { seq, channel, outcome, processing_s, worker: ctx.id }).collect(),
                Err(p) => {
                    let msg = p.downcast_ref::<String>().cloned().or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string())).unwrap_or_else(|| "panic".into());
                    vec![Outcome::Failed { seq, reason: format!("worker {} panicked: {msg}", ctx.id) }]
                }
            };
            for outcome in reports {
                if ctx.tx.send(outcome).is_err() {
                    return Ok(());
                }
            }
        }
    }
}

fn bad(ch: &str, reason: String) -> ChannelOutcome {
    ChannelOutcome { name: ch.into(), quality: Err(reason), fft: vec![], cwt: vec![], imfs: vec![], spectrum_hz: vec![], spectrum_raw: vec![], spectrum_band: vec![], scalogram: vec![] }
}

#[allow(clippy::too_many_arguments)]
fn analyze_channel(an: &mut WindowAnalyzer, sp: &mut Spectra, ch: &str, x: &[f64], rate: f64, speed_rpm: f64, previous: Option<&[usize]>, scalograms: bool) -> ChannelOutcome {
    if let Some(i) = x.iter().position(|v| !v.is_finite()) {
        return bad(ch, format!("non-finite sample at index {i}"));
    }
    let mean = x.iter().sum::<f64>() / x.len() as f64;
    let rms = (x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / x.len() as f64).sqrt();
    if rms < 1e-12 || rms == 0.0 {
        return bad(ch, format!("silent channel (RMS {rms:.3e})"));
    }
    let speed = if speed_rpm > 0.0 { Speed::Known { hz: speed_rpm / 60.0, source: SpeedSource::Channel } } else { Speed::Estimate { min_hz: 2.0, max_hz: 250.0 } };
    let a = match an.analyze(x, speed, previous) {
        Ok(a) => a,
        Err(e) => return bad(ch, e.to_string()),
    };
    let f = a.speed_hz;
    let freqs = frequency_grid((0.25 * f).max(1.0), (6.0 * f).min(rate / 2.5), SCALOGRAM_ROWS, true);
    let rebuild = sp.plan.as_ref().is_none_or(|p| p.freqs() != freqs.as_slice() || p.len() != x.len());
    if rebuild {
        sp.plan = CwtPlan::new(x.len(), rate, &freqs, Morlet::default(), Padding::Reflect, &mut FftPlanner::new()).ok();
    }
    let (mut raw, mut band_s, mut scal) = (vec![], vec![], vec![]);
    if let Some(plan) = &sp.plan {
        raw = plan.row_mean_abs(x, &mut sp.scratch);
        band_s = plan.row_mean_abs(&a.band, &mut sp.scratch);
        if scalograms {
            let mut m = vec![0.0f32; SCALOGRAM_ROWS * x.len()];
            plan.magnitudes(&a.band, &mut m, &mut sp.scratch);
            scal = crate::plot::downsample_rows(&m, SCALOGRAM_ROWS, x.len(), SCALOGRAM_COLS);
        }
    }
    ChannelOutcome { name: ch.into(), quality: Ok(()), fft: a.fft, cwt: a.cwt, imfs: a.selection.chosen, spectrum_hz: freqs, spectrum_raw: raw, spectrum_band: band_s, scalogram: scal }
}
