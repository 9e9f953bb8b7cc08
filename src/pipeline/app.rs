//! Builds and runs the stages (see the module docs of [`super`]).

use std::collections::{BTreeMap, VecDeque};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use anyhow::{Context, Result};
use ringbuf::traits::{Consumer, Observer, Producer, Split};
use ringbuf::HeapRb;
use tokio::sync::mpsc;

use super::worker::{self, ChannelOutcome, Outcome, WorkerCtx, SCALOGRAM_COLS, SCALOGRAM_ROWS};
use super::DRAIN_TIMEOUT;
use crate::config::{DaemonConfig, Overflow, Pace};
use crate::dsp::analysis::WindowAnalyzer;
use crate::dsp::ceemdan::CeemdanPlan;
use crate::dsp::cwt::Morlet;
use crate::dsp::select::SelectConfig;
use crate::ipc::{self, AlertMsg, WindowMsg};
use crate::monitor::{referenced, Baseline, Event, EventKind, Level, Observation, Tracker, Vector};
use crate::recording::results::{AlertRecord, ResultsWriter};
use crate::recording::{RawWriter, SampleBlock, SpeedSample};
use crate::source::{Frame, SampleSource};

pub enum SourceSpec {
    Twin(Box<crate::twin::scenario::Scenario>),
    Replay(PathBuf),
}

pub struct RunSpec {
    pub config: DaemonConfig,
    pub source: SourceSpec,
    pub run_dir: PathBuf,
    pub baseline_path: PathBuf,
}

#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct Summary {
    pub run_dir: PathBuf,
    pub windows_published: u64,
    pub windows_done: u64,
    pub windows_failed: u64,
    pub windows_dropped: u64,
    pub alerts: u64,
    pub raised: u64,
    pub learned_bands: usize,
    pub stopped_by_signal: bool,
    pub wall_s: f64,
    pub data_s: f64,
}

#[derive(Debug, Default)]
struct Slot {
    generation: u64,
    busy: Option<(u64, Instant)>,
}

/// State the stages share.
pub struct Shared {
    pub shutdown: AtomicBool,
    pub stop_workers: AtomicBool,
    source_done: AtomicBool,
    windower_done: AtomicBool,
    published: AtomicU64,
    finished: AtomicU64,
    slots: Mutex<Vec<Slot>>,
    /// Windows already recorded as failed (a replacement worker must not analyse them again).
    abandoned: Mutex<std::collections::BTreeSet<u64>>,
}

impl Shared {
    pub fn retired(&self, id: usize, generation: u64) -> bool {
        self.slots.lock().map(|s| s[id].generation != generation).unwrap_or(true)
    }
    /// Whether a window still needs a worker: not finished in order and not abandoned.
    pub fn wanted(&self, seq: u64) -> bool {
        seq >= self.finished.load(Ordering::SeqCst) && !self.abandoned.lock().map(|a| a.contains(&seq)).unwrap_or(false)
    }
    pub fn set_busy(&self, id: usize, generation: u64, seq: Option<u64>) {
        if let Ok(mut s) = self.slots.lock() {
            if s[id].generation == generation {
                s[id].busy = seq.map(|q| (q, Instant::now()));
            }
        }
    }
}

struct FrameMeta {
    t0_ns: u64,
    n: usize,
    speed_rpm: f64,
    marks: Vec<u64>,
}

/// A window whose every unit is in (or that failed), waiting for its turn in order.
enum Finished {
    Done { channels: Vec<ChannelOutcome>, processing_s: f64, workers: Vec<usize> },
    Failed { reason: String },
}

struct WindowMeta {
    start_ns: u64,
    rate_hz: f64,
    n: usize,
    speed_rpm: f64,
    marks: Vec<u64>,
    published: Instant,
}

fn unix_ns() -> u64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_nanos() as u64)
}

/// The source stage: frames into one SPSC ring per channel (and metadata alongside), paced.
#[allow(clippy::too_many_arguments)]
fn source_thread(
    mut src: Box<dyn SampleSource + Send>,
    mut prods: Vec<ringbuf::HeapProd<f32>>,
    meta: std::sync::mpsc::Sender<FrameMeta>,
    pace: Pace,
    shared: Arc<Shared>,
    mut raw: Option<RawWriter>,
    overruns: Arc<AtomicU64>,
    live: bool,
) -> Result<u64> {
    let chans = src.channels().to_vec();
    let ids = match raw.as_mut() {
        Some(w) => {
            let ids = chans
                .iter()
                .map(|c| w.add_samples(&format!("/{}", c.name), &BTreeMap::from([("sensor".to_string(), c.name.clone()), ("units".to_string(), c.units.clone())])))
                .collect::<Result<Vec<_>, _>>()?;
            Some((ids, w.add_speed("/speed")?))
        }
        None => None,
    };
    let start = Instant::now();
    let mut frame = Frame::default();
    let mut total = 0u64;
    let mut seq = 0u64;
    let result = (|| -> Result<()> {
        while !shared.shutdown.load(Ordering::SeqCst) {
            if !src.next_frame(&mut frame)? {
                break;
            }
            if pace == Pace::Realtime {
                let due = Duration::from_nanos(frame.first_sample_time_ns) + Duration::from_secs_f64(frame.len() as f64 / frame.rate_hz);
                if let Some(wait) = due.checked_sub(start.elapsed()) {
                    std::thread::sleep(wait);
                }
            }
            for (p, s) in prods.iter_mut().zip(&frame.samples) {
                let mut done = 0;
                while done < s.len() {
                    done += p.push_slice(&s[done..]);
                    if done < s.len() {
                        if live || shared.shutdown.load(Ordering::SeqCst) {
                            // A live source cannot wait: the overrun is counted, never hidden.
                            overruns.fetch_add((s.len() - done) as u64, Ordering::Relaxed);
                            break;
                        }
                        std::thread::sleep(Duration::from_millis(2));
                    }
                }
            }
            let _ = meta.send(FrameMeta { t0_ns: frame.first_sample_time_ns, n: frame.len(), speed_rpm: frame.speed_rpm, marks: frame.keyphasor_ns.clone() });
            if let (Some(w), Some((ids, speed))) = (raw.as_mut(), ids.as_ref()) {
                for (k, c) in chans.iter().enumerate() {
                    let b = SampleBlock { sequence: seq, first_sample_time_ns: frame.first_sample_time_ns, sample_rate_hz: frame.rate_hz, sensor: c.name.clone(), location: c.location.clone(), units: c.units.clone(), samples: frame.samples[k].clone() };
                    w.write_block(ids[k], &b)?;
                }
                w.write_speed(*speed, seq, &SpeedSample { time_ns: frame.first_sample_time_ns, speed_rpm: frame.speed_rpm, keyphasor_times_ns: frame.keyphasor_ns.clone() })?;
            }
            total += frame.len() as u64;
            seq += 1;
        }
        Ok(())
    })();
    shared.source_done.store(true, Ordering::SeqCst);
    if let Some(w) = raw {
        w.finish()?;
    }
    result.map(|_| total)
}

/// Mean speed of the frames overlapping [t0, t1) and the marks inside it.
fn window_speed(frames: &VecDeque<FrameMeta>, t0: u64, t1: u64, rate: f64) -> f64 {
    let (mut sum, mut w) = (0.0, 0.0);
    for f in frames {
        let f1 = f.t0_ns + (f.n as f64 / rate * 1e9) as u64;
        let overlap = f1.min(t1).saturating_sub(f.t0_ns.max(t0)) as f64;
        if overlap > 0.0 && f.speed_rpm > 0.0 {
            sum += f.speed_rpm * overlap;
            w += overlap;
        }
    }
    if w > 0.0 {
        sum / w
    } else {
        0.0
    }
}

fn level_code(l: Level) -> u8 {
    match l {
        Level::Learning => ipc::level::LEARNING,
        Level::Normal => ipc::level::NORMAL,
        Level::Alert => ipc::level::ALERT,
        Level::Danger => ipc::level::DANGER,
    }
}

fn kind_code(k: EventKind) -> u8 {
    match k {
        EventKind::Raised => ipc::kind::RAISED,
        EventKind::Cleared => ipc::kind::CLEARED,
        EventKind::NotOk => ipc::kind::NOT_OK,
        EventKind::Ok => ipc::kind::OK,
        EventKind::Learned => ipc::kind::LEARNED,
    }
}

pub fn kind_name(k: u8) -> &'static str {
    match k {
        ipc::kind::RAISED => "raised",
        ipc::kind::CLEARED => "cleared",
        ipc::kind::NOT_OK => "not_ok",
        ipc::kind::OK => "ok",
        ipc::kind::LEARNED => "learned",
        _ => "failed_window",
    }
}

pub fn level_name(l: u8) -> &'static str {
    match l {
        ipc::level::LEARNING => "learning",
        ipc::level::NORMAL => "normal",
        ipc::level::ALERT => "alert",
        _ => "danger",
    }
}

fn alert_msg(seq: u64, rig: &str, e: &Event) -> AlertMsg {
    let mut imfs = [0u8; 16];
    for (i, &k) in e.imfs.iter().take(16).enumerate() {
        imfs[i] = k.min(255) as u8;
    }
    AlertMsg {
        sequence: seq,
        window_seq: e.window_seq,
        time_ns: unix_ns(),
        start_s: e.start_s,
        end_s: e.end_s,
        rpm: e.rpm,
        amp_1x: e.amp_1x,
        amp_2x: e.amp_2x,
        phase_2x_deg: e.phase_2x_deg,
        baseline_2x: e.baseline_2x,
        baseline_2x_phase_deg: e.baseline_2x_phase_deg,
        deviation: e.deviation,
        radius: e.radius,
        ratio: e.ratio,
        fft_2x: e.fft_2x,
        imfs,
        imf_count: e.imfs.len().min(16) as u8,
        kind: kind_code(e.kind),
        level: level_code(e.level),
        _pad: [0; 5],
        channel: ipc::name_bytes(&e.channel),
        rig: ipc::name_bytes(rig),
    }
}

/// The JSON line `rotorwatch alerts` prints and results.mcap's `/alerts` holds.
pub fn alert_json(a: &AlertMsg) -> serde_json::Value {
    serde_json::json!({
        "sequence": a.sequence, "rig": ipc::name_str(&a.rig), "channel": ipc::name_str(&a.channel),
        "kind": kind_name(a.kind), "level": level_name(a.level), "window_seq": a.window_seq, "time_ns": a.time_ns,
        "start_s": a.start_s, "end_s": a.end_s, "rpm": a.rpm, "amp_1x": a.amp_1x, "amp_2x": a.amp_2x,
        "phase_2x_deg": a.phase_2x_deg, "baseline_2x": a.baseline_2x, "baseline_2x_phase_deg": a.baseline_2x_phase_deg,
        "deviation": a.deviation, "radius": a.radius, "ratio": a.ratio, "fft_2x": a.fft_2x,
        "imfs": &a.imfs[..a.imf_count as usize],
    })
}

fn save_baseline(path: &Path, b: &Baseline) -> Result<()> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).with_context(|| format!("{}: cannot create", dir.display()))?;
    }
    let tmp = path.with_extension("json.tmp");
    std::fs::write(&tmp, b.to_json()).with_context(|| format!("{}: cannot write", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("{}: cannot replace", path.display()))?;
    Ok(())
}

/// Runs the daemon to the end of its source or a shutdown signal.
pub fn run(spec: RunSpec) -> Result<Summary> {
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(1).enable_all().build().context("tokio runtime")?;
    rt.block_on(run_async(spec))
}

async fn run_async(spec: RunSpec) -> Result<Summary> {
    let cfg = spec.config;
    let rig = cfg.daemon.rig.clone();
    let t_start = Instant::now();
    ipc::init_logging();
    let cleaned = ipc::clean_stale();
    if cleaned > 0 {
        tracing::info!("removed the stale resources of {cleaned} dead iceoryx2 node(s)");
    }
    std::fs::create_dir_all(&spec.run_dir).with_context(|| format!("{}: cannot create the run directory", spec.run_dir.display()))?;

    // Source.
    let (src, live): (Box<dyn SampleSource + Send>, bool) = match &spec.source {
        SourceSpec::Twin(sc) => {
            let mut sim = crate::twin::sim::Simulator::new(sc).context("building the twin")?;
            sim.set_frame_len(cfg.source.frame_samples);
            (Box::new(sim), false)
        }
        SourceSpec::Replay(p) => (Box::new(super::replay::ReplaySource::open(p, cfg.source.frame_samples, cfg.source.loop_replay)?), false),
    };
    let rate = src.rate_hz();
    let (n, hop) = cfg.window_samples(rate).map_err(anyhow::Error::msg)?;
    let chans = src.channels().to_vec();
    anyhow::ensure!(chans.len() <= ipc::MAX_CHANNELS, "the source has {} channels; the window service carries at most {}", chans.len(), ipc::MAX_CHANNELS);
    let analysed: Vec<String> = if cfg.window.channels.is_empty() { chans.iter().filter(|c| c.units == "m").map(|c| c.name.clone()).collect() } else { cfg.window.channels.clone() };
    for a in &analysed {
        anyhow::ensure!(chans.iter().any(|c| &c.name == a), "window.channels names {a:?}, which the source does not have (it has {:?})", chans.iter().map(|c| &c.name).collect::<Vec<_>>());
    }
    anyhow::ensure!(!analysed.is_empty(), "no channel to analyse: the source has no displacement (m) channel; name them in window.channels");

    // Baseline.
    let baseline = match std::fs::read_to_string(&spec.baseline_path) {
        Ok(text) => {
            let b = Baseline::from_json(&text, &spec.baseline_path.display().to_string(), cfg.tracker.band_rpm)?;
            tracing::info!("baseline {} loaded: {} learned band(s)", spec.baseline_path.display(), b.learned_bands());
            b
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Baseline::new(cfg.tracker.band_rpm),
        Err(e) => return Err(e).with_context(|| format!("{}: cannot read the baseline", spec.baseline_path.display())),
    };
    let mut tracker = Tracker::new(cfg.tracker.clone(), baseline);

    // Outputs.
    let results_path = spec.run_dir.join("results.mcap");
    let mut results = ResultsWriter::create(&results_path)?;
    results.write_metadata("run", BTreeMap::from([("rig".into(), rig.clone()), ("config".into(), toml::to_string(&cfg)?), ("version".into(), env!("CARGO_PKG_VERSION").into())]))?;
    let raw = if cfg.daemon.write_raw { Some(RawWriter::create(&spec.run_dir.join("raw.mcap"))?) } else { None };

    // iceoryx2 services of this process.
    let node = ipc::node(&format!("rotorwatch-{rig}-daemon"))?;
    let win_service = ipc::window_service(&node, &rig)?;
    let win_events = ipc::event_service(&node, &ipc::window_service_name(&rig))?;
    let win_pub = win_service.publisher_builder().max_loaned_samples(2).create().map_err(|e| ipc::err("window publisher", e))?;
    let win_notifier = win_events.notifier_builder().create().map_err(|e| ipc::err("window notifier", e))?;
    let alert_service = ipc::alert_service(&node, &rig)?;
    let alert_events = ipc::event_service(&node, &ipc::alert_service_name(&rig))?;
    let alert_pub = alert_service.publisher_builder().create().map_err(|e| ipc::err("alert publisher", e))?;
    let alert_notifier = alert_events.notifier_builder().create().map_err(|e| ipc::err("alert notifier", e))?;

    // Workers share one CEEMDAN plan.
    let (n_workers, threads) = cfg.worker_layout();
    let plan = Arc::new(CeemdanPlan::new(n, cfg.ceemdan(threads))?);
    let shared = Arc::new(Shared {
        shutdown: AtomicBool::new(false),
        stop_workers: AtomicBool::new(false),
        source_done: AtomicBool::new(false),
        windower_done: AtomicBool::new(false),
        published: AtomicU64::new(0),
        finished: AtomicU64::new(0),
        slots: Mutex::new((0..n_workers).map(|_| Slot::default()).collect()),
        abandoned: Mutex::new(Default::default()),
    });
    let (out_tx, mut out_rx) = mpsc::unbounded_channel::<Outcome>();
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    let spawn_worker = |id: usize, generation: u64| {
        let ctx = WorkerCtx {
            id,
            workers: n_workers,
            generation,
            rig: rig.clone(),
            analyzer: WindowAnalyzer::with_plan(plan.clone(), rate, SelectConfig::default(), Morlet::default()).with_ridge(cfg.analysis.ridge),
            channels: analysed.clone(),
            scalograms: cfg.analysis.scalograms,
            shared: shared.clone(),
            tx: out_tx.clone(),
            ready: ready_tx.clone(),
        };
        std::thread::Builder::new().name(format!("rw-worker{id}")).spawn(move || worker::run(ctx))
    };
    let mut handles: Vec<Option<std::thread::JoinHandle<()>>> = (0..n_workers).map(|i| spawn_worker(i, 0).map(Some)).collect::<std::io::Result<_>>()?;
    for _ in 0..n_workers {
        ready_rx.recv_timeout(Duration::from_secs(20)).context("a worker did not come up")?;
    }
    tracing::info!("{n_workers} worker(s) x {threads} thread(s), {} channel(s) analysed: {:?}; windows of {n} samples every {hop}", analysed.len(), analysed);

    // Source thread and rings.
    let ring_cap = ((cfg.window.ring_capacity_s * rate) as usize).max(n + hop);
    let (mut prods, mut conss) = (Vec::new(), Vec::new());
    for _ in &chans {
        let (p, c) = HeapRb::<f32>::new(ring_cap).split();
        prods.push(p);
        conss.push(c);
    }
    let (meta_tx, meta_rx) = std::sync::mpsc::channel::<FrameMeta>();
    let overruns = Arc::new(AtomicU64::new(0));
    let src_handle = {
        let (shared, overruns) = (shared.clone(), overruns.clone());
        let pace = cfg.source.pace;
        std::thread::Builder::new().name("rw-source".into()).spawn(move || source_thread(src, prods, meta_tx, pace, shared, raw, overruns, live))?
    };

    // Signals.
    let mut sigterm = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())?;
    let mut sigint = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::interrupt())?;
    let mut sigusr1 = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::user_defined1())?;

    // Windower state.
    let names: Vec<[u8; ipc::NAME_LEN]> = chans.iter().map(|c| ipc::name_bytes(&c.name)).collect();
    let mut acc: Vec<Vec<f32>> = vec![Vec::with_capacity(ring_cap); chans.len()];
    let mut acc_start: u64 = 0; // sample index of acc[..][0]
    let mut skip: u64 = 0; // samples still to discard when the hop exceeds the window
    let mut frames: VecDeque<FrameMeta> = VecDeque::new();
    let mut marks: VecDeque<u64> = VecDeque::new();
    let mut metas: BTreeMap<u64, WindowMeta> = BTreeMap::new();
    let mut pending: BTreeMap<u64, Finished> = BTreeMap::new();
    let mut partial: BTreeMap<u64, Vec<Option<(ChannelOutcome, f64, usize)>>> = BTreeMap::new();
    let mut next_seq: u64 = 0;
    let mut summary = Summary { run_dir: spec.run_dir.clone(), ..Default::default() };
    let mut alert_seq = 0u64;
    let mut proc_times: Vec<f64> = Vec::new();
    let mut latencies: Vec<f64> = Vec::new();
    let mut last_counters = Instant::now();
    let mut last_save = Instant::now();
    let mut shutdown_at: Option<Instant> = None;
    let mut tick = tokio::time::interval(Duration::from_millis(5));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);

    let publish_alert = |e: &Event, seq: &mut u64, results: &mut ResultsWriter| -> Result<()> {
        *seq += 1;
        let msg = alert_msg(*seq, &rig, e);
        let sample = alert_pub.loan_uninit().map_err(|e| ipc::err("alert loan", e))?;
        sample.write_payload(msg).send().map_err(|e| ipc::err("alert send", e))?;
        let _ = alert_notifier.notify();
        let level = match (e.kind, e.level) {
            (EventKind::NotOk, _) => "not_ok",
            (_, Level::Danger) => "danger",
            (EventKind::Raised, _) => "alert",
            _ => "info",
        };
        results.write_alert(&AlertRecord {
            time_ns: (e.end_s * 1e9) as u64,
            rig: rig.clone(),
            channel: e.channel.clone(),
            level: level.into(),
            window_start_s: e.start_s,
            window_end_s: e.end_s,
            speed_rpm: e.rpm,
            amp_1x: e.amp_1x,
            amp_2x: e.amp_2x,
            baseline_2x: e.baseline_2x,
            ratio: e.ratio,
            chosen_imfs: e.imfs.clone(),
            message: e.message.clone(),
        })?;
        results.write_record("/alerts/full", (e.end_s * 1e9) as u64, &alert_json(&msg))?;
        Ok(())
    };

    loop {
        tokio::select! {
            _ = sigterm.recv() => { tracing::info!("SIGTERM: draining"); shared.shutdown.store(true, Ordering::SeqCst); summary.stopped_by_signal = true; }
            _ = sigint.recv() => { tracing::info!("SIGINT: draining"); shared.shutdown.store(true, Ordering::SeqCst); summary.stopped_by_signal = true; }
            _ = sigusr1.recv() => {
                for e in tracker.reset() { publish_alert(&e, &mut alert_seq, &mut results)?; summary.alerts += 1; }
            }
            Some(o) = out_rx.recv() => match o {
                Outcome::Unit { seq, channel, outcome, processing_s, worker } if seq >= next_seq => {
                    let units = partial.entry(seq).or_insert_with(|| vec![None; analysed.len()]);
                    units[channel] = Some((outcome, processing_s, worker));
                    if units.iter().all(Option::is_some) {
                        let units = partial.remove(&seq).unwrap_or_default();
                        let processing_s = units.iter().flatten().map(|u| u.1).fold(0.0, f64::max);
                        let workers = units.iter().flatten().map(|u| u.2).collect();
                        let channels = units.into_iter().flatten().map(|u| u.0).collect();
                        // A failure recorded by the supervisor stands.
                        pending.entry(seq).or_insert(Finished::Done { channels, processing_s, workers });
                    }
                }
                Outcome::Failed { seq, reason } if seq >= next_seq => {
                    partial.remove(&seq);
                    pending.entry(seq).or_insert(Finished::Failed { reason });
                }
                _ => {}
            },
            _ = tick.tick() => {}
        }
        if shared.shutdown.load(Ordering::SeqCst) && shutdown_at.is_none() {
            shutdown_at = Some(Instant::now());
        }

        // Windower: rings into the accumulators, then whole windows out.
        while let Ok(f) = meta_rx.try_recv() {
            marks.extend(f.marks.iter().copied());
            frames.push_back(f);
        }
        // Take no more than the next window needs: while the workers are behind, the rings fill
        // and the source waits (or, for a live source, counts its overruns).
        let room = (n + hop).saturating_sub(acc[0].len());
        let avail = conss.iter().map(|c| c.occupied_len()).min().unwrap_or(0).min(room);
        if avail > 0 {
            for (c, a) in conss.iter_mut().zip(acc.iter_mut()) {
                let old = a.len();
                a.resize(old + avail, 0.0);
                let got = c.pop_slice(&mut a[old..]);
                debug_assert_eq!(got, avail);
            }
        }
        if skip > 0 && !acc[0].is_empty() {
            let k = (skip as usize).min(acc[0].len());
            for a in &mut acc {
                a.drain(..k);
            }
            acc_start += k as u64;
            skip -= k as u64;
        }
        while !shared.shutdown.load(Ordering::SeqCst) && acc[0].len() >= n && skip == 0 {
            let in_flight = shared.published.load(Ordering::SeqCst) - shared.finished.load(Ordering::SeqCst);
            let start_ns = (acc_start as f64 / rate * 1e9).round() as u64;
            let end_ns = ((acc_start + n as u64) as f64 / rate * 1e9).round() as u64;
            if in_flight >= cfg.workers.queue_windows as u64 {
                if cfg.workers.overflow == Overflow::Block {
                    break;
                }
                summary.windows_dropped += 1;
                results.write_record("/windows", end_ns, &serde_json::json!({"status": "dropped", "start_s": start_ns as f64 * 1e-9, "end_s": end_ns as f64 * 1e-9, "reason": "queue full (overflow = drop_newest)"}))?;
                tracing::warn!("window at {:.1} s dropped: {in_flight} windows in flight", start_ns as f64 * 1e-9);
            } else {
                let seq = shared.published.load(Ordering::SeqCst);
                let speed = window_speed(&frames, start_ns, end_ns, rate);
                let wmarks: Vec<u64> = marks.iter().copied().filter(|&m| m >= start_ns && m < end_ns).take(ipc::MAX_KEYPHASOR).collect();
                let mut sample = win_pub.loan_uninit().map_err(|e| ipc::err("window loan", e))?;
                // SAFETY: every field of the payload is written below before assume_init; the
                // data rows past `channels` and samples past `n` are zeroed.
                let sample = unsafe {
                    let p: *mut WindowMsg = sample.payload_mut().as_mut_ptr();
                    std::ptr::addr_of_mut!((*p).sequence).write(seq);
                    std::ptr::addr_of_mut!((*p).start_time_ns).write(start_ns);
                    std::ptr::addr_of_mut!((*p).rate_hz).write(rate);
                    std::ptr::addr_of_mut!((*p).speed_rpm).write(speed);
                    std::ptr::addr_of_mut!((*p).samples).write(n as u32);
                    std::ptr::addr_of_mut!((*p).channels).write(chans.len() as u32);
                    std::ptr::addr_of_mut!((*p).keyphasor_count).write(wmarks.len() as u32);
                    std::ptr::addr_of_mut!((*p)._pad0).write(0);
                    let kp = &mut *std::ptr::addr_of_mut!((*p).keyphasor_ns);
                    kp.fill(0);
                    kp[..wmarks.len()].copy_from_slice(&wmarks);
                    let nm = &mut *std::ptr::addr_of_mut!((*p).channel_names);
                    *nm = [[0; ipc::NAME_LEN]; ipc::MAX_CHANNELS];
                    nm[..names.len()].copy_from_slice(&names);
                    let data = &mut *std::ptr::addr_of_mut!((*p).data);
                    for (k, row) in data.iter_mut().enumerate() {
                        if k < acc.len() {
                            row[..n].copy_from_slice(&acc[k][..n]);
                            row[n..].fill(0.0);
                        } else {
                            row.fill(0.0);
                        }
                    }
                    sample.assume_init()
                };
                sample.send().map_err(|e| ipc::err("window send", e))?;
                let _ = win_notifier.notify();
                shared.published.fetch_add(1, Ordering::SeqCst);
                metas.insert(seq, WindowMeta { start_ns, rate_hz: rate, n, speed_rpm: speed, marks: wmarks, published: Instant::now() });
            }
            let k = hop.min(n);
            for a in &mut acc {
                a.drain(..k);
            }
            acc_start += k as u64;
            skip = (hop - k) as u64;
            // Keep only the metadata later windows can still need.
            let keep_from = (acc_start as f64 / rate * 1e9) as u64;
            while frames.front().is_some_and(|f| f.t0_ns + (f.n as f64 / rate * 1e9) as u64 <= keep_from) {
                frames.pop_front();
            }
            while marks.front().is_some_and(|&m| m < keep_from) {
                marks.pop_front();
            }
        }
        if shared.source_done.load(Ordering::SeqCst) && conss.iter().all(|c| c.is_empty()) && acc[0].len() < n {
            shared.windower_done.store(true, Ordering::SeqCst);
        }

        // Supervision: stalled or dead workers.
        let stall = Duration::from_secs_f64(cfg.workers.stall_timeout_s);
        let mut replace = Vec::new();
        {
            let mut slots = shared.slots.lock().map_err(|_| anyhow::anyhow!("worker table poisoned"))?;
            for (id, s) in slots.iter_mut().enumerate() {
                let dead = handles[id].as_ref().is_some_and(|h| h.is_finished()) && !shared.stop_workers.load(Ordering::SeqCst);
                let stalled = s.busy.is_some_and(|(_, t)| t.elapsed() > stall);
                if dead || stalled {
                    if let Some((seq, _)) = s.busy.take() {
                        let why = if stalled { format!("worker {id} stalled for more than {} s", cfg.workers.stall_timeout_s) } else { format!("worker {id} died") };
                        partial.remove(&seq);
                        pending.insert(seq, Finished::Failed { reason: why });
                        if let Ok(mut a) = shared.abandoned.lock() {
                            a.insert(seq);
                        }
                    }
                    s.generation += 1;
                    replace.push((id, s.generation, stalled));
                }
            }
        }
        for (id, generation, stalled) in replace {
            tracing::error!("worker {id} {}: replacing it", if stalled { "stalled" } else { "died" });
            // A stalled thread cannot be stopped: it is detached and exits when it wakes.
            let _ = handles[id].take();
            handles[id] = Some(spawn_worker(id, generation)?);
            let _ = ready_rx.recv_timeout(Duration::from_secs(20));
        }

        // Results in window order.
        while let Some(o) = pending.remove(&next_seq) {
            let meta = metas.remove(&next_seq);
            let now_ns = meta.as_ref().map_or(0, |m| m.start_ns + (m.n as f64 / m.rate_hz * 1e9) as u64);
            match o {
                Finished::Failed { reason } => {
                    let seq = next_seq;
                    summary.windows_failed += 1;
                    tracing::error!("window {seq} failed: {reason}");
                    results.write_record("/windows", now_ns, &serde_json::json!({"seq": seq, "status": "failed", "reason": reason, "start_s": meta.as_ref().map(|m| m.start_ns as f64 * 1e-9)}))?;
                }
                Finished::Done { channels, processing_s, workers } => {
                    let seq = next_seq;
                    summary.windows_done += 1;
                    proc_times.push(processing_s);
                    let m = meta.as_ref().expect("a finished window was published");
                    let latency = m.published.elapsed().as_secs_f64();
                    latencies.push(latency);
                    let (t0, t1) = (m.start_ns as f64 * 1e-9, (m.start_ns as f64 + m.n as f64 / m.rate_hz * 1e9) * 1e-9);
                    let centre = m.start_ns + (m.n as f64 / m.rate_hz * 0.5e9) as u64;
                    let mut events = Vec::new();
                    let mut last_obs = None;
                    for c in &channels {
                        let speed_hz = c.fft.first().map_or(m.speed_rpm / 60.0, |o| o.freq_hz);
                        let (v1, v2) = referenced(&c.cwt, &m.marks, centre, speed_hz);
                        let obs = Observation { window_seq: seq, start_s: t0, end_s: t1, rpm: speed_hz * 60.0, v1, v2, fft_2x: c.fft.get(1).map_or(0.0, |o| o.amplitude), coherence_2x: c.cwt.get(1).map_or(0.0, |o| o.coherence), imfs: c.imfs.clone(), quality: c.quality.clone() };
                        let a = tracker.observe(&c.name, &obs, &mut events);
                        write_channel(&mut results, c, now_ns, t0, &obs, &a, cfg.analysis.scalograms)?;
                        last_obs = Some(obs);
                    }
                    if cfg.tracker.xy_vote && channels.len() >= 2 {
                        if let Some(e) = last_obs.as_ref().and_then(|o| tracker.vote(&channels[0].name, &channels[1].name, o)) {
                            events.push(e);
                        }
                    }
                    for e in &events {
                        // With voting, channel-level raises are evidence only; the voted event alerts.
                        if cfg.tracker.xy_vote && e.kind == EventKind::Raised && !e.channel.contains('+') {
                            continue;
                        }
                        if e.kind == EventKind::Raised {
                            summary.raised += 1;
                            tracing::warn!("{}", e.message);
                        } else {
                            tracing::info!("{}", e.message);
                        }
                        publish_alert(e, &mut alert_seq, &mut results)?;
                        summary.alerts += 1;
                    }
                    results.write_record("/windows", now_ns, &serde_json::json!({"seq": seq, "status": "done", "workers": workers, "start_s": t0, "end_s": t1, "speed_rpm": m.speed_rpm, "processing_s": processing_s, "latency_s": latency}))?;
                }
            }
            summary.data_s = (acc_start as f64 / rate).max(summary.data_s);
            next_seq += 1;
            shared.finished.fetch_add(1, Ordering::SeqCst);
        }

        // Counters and the baseline, periodically.
        if last_counters.elapsed().as_secs_f64() >= cfg.daemon.counters_interval_s {
            last_counters = Instant::now();
            let c = counters(&summary, &shared, &proc_times, &latencies, t_start, hop as f64 / rate, overruns.load(Ordering::Relaxed));
            tracing::info!("counters: {c}");
            results.write_record("/counters", (acc_start as f64 / rate * 1e9) as u64, &c)?;
        }
        if last_save.elapsed().as_secs_f64() >= cfg.daemon.baseline_save_interval_s {
            last_save = Instant::now();
            save_baseline(&spec.baseline_path, &tracker.baseline)?;
        }

        // The end: source finished (or shutdown) and every published window accounted for.
        let published = shared.published.load(Ordering::SeqCst);
        let all_done = next_seq == published;
        let source_over = shared.windower_done.load(Ordering::SeqCst) || shared.shutdown.load(Ordering::SeqCst);
        if source_over && all_done {
            break;
        }
        if let Some(t) = shutdown_at {
            if t.elapsed() > DRAIN_TIMEOUT {
                for seq in next_seq..published {
                    pending.entry(seq).or_insert(Finished::Failed { reason: "shutdown before its analysis finished".into() });
                }
            }
        }
    }

    shared.stop_workers.store(true, Ordering::SeqCst);
    shared.shutdown.store(true, Ordering::SeqCst);
    for h in handles.into_iter().flatten() {
        // Workers notice within one listener timeout; a stalled one is left behind.
        let deadline = Instant::now() + Duration::from_secs(2);
        while !h.is_finished() && Instant::now() < deadline {
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
        if h.is_finished() {
            let _ = h.join();
        }
    }
    let src_result = src_handle.join().map_err(|_| anyhow::anyhow!("the source thread panicked"))?;
    if let Err(e) = &src_result {
        tracing::error!("source: {e:#}");
    }
    summary.windows_published = shared.published.load(Ordering::SeqCst);
    summary.learned_bands = tracker.baseline.learned_bands();
    summary.wall_s = t_start.elapsed().as_secs_f64();
    let c = counters(&summary, &shared, &proc_times, &latencies, t_start, hop as f64 / rate, overruns.load(Ordering::Relaxed));
    results.write_record("/counters", (summary.data_s * 1e9) as u64, &c)?;
    results.write_metadata("summary", BTreeMap::from([("summary".into(), serde_json::to_string(&summary)?)]))?;
    results.finish()?;
    save_baseline(&spec.baseline_path, &tracker.baseline)?;
    drop((alert_pub, alert_notifier, win_pub, win_notifier));
    src_result.map(|_| summary)
}

fn counters(s: &Summary, shared: &Shared, proc_times: &[f64], latencies: &[f64], t0: Instant, hop_s: f64, overruns: u64) -> serde_json::Value {
    let pct = |v: &[f64], q: f64| {
        let mut v = v.to_vec();
        v.sort_by(f64::total_cmp);
        if v.is_empty() {
            0.0
        } else {
            v[((v.len() - 1) as f64 * q).round() as usize]
        }
    };
    let wall = t0.elapsed().as_secs_f64();
    serde_json::json!({
        "windows_in": shared.published.load(Ordering::SeqCst), "windows_out": s.windows_done, "windows_failed": s.windows_failed,
        "windows_dropped": s.windows_dropped, "alerts": s.alerts, "source_overrun_samples": overruns,
        "processing_s_p50": pct(proc_times, 0.5), "processing_s_max": pct(proc_times, 1.0),
        "latency_s_p50": pct(latencies, 0.5), "latency_s_p95": pct(latencies, 0.95),
        "real_time_factor": if wall > 0.0 { s.windows_done as f64 * hop_s / wall } else { 0.0 },
    })
}

fn write_channel(results: &mut ResultsWriter, c: &ChannelOutcome, time_ns: u64, t0: f64, obs: &Observation, a: &crate::monitor::Assessment, scalograms: bool) -> Result<()> {
    let ratio = (obs.v1.norm() > 0.0).then(|| obs.v2.norm() / obs.v1.norm());
    if c.quality.is_ok() {
        results.write_orders(&c.name, time_ns, t0, obs.rpm, &c.fft, &c.cwt, &c.imfs, a.baseline_2x.map(|b| b.norm()), ratio)?;
        if !c.spectrum_hz.is_empty() {
            results.write_spectrum(&c.name, time_ns, &c.spectrum_hz, &c.spectrum_raw, &c.spectrum_band)?;
        }
        if scalograms && c.scalogram.len() == SCALOGRAM_ROWS * SCALOGRAM_COLS {
            results.write_scalogram(&c.name, time_ns, &c.scalogram, SCALOGRAM_ROWS, SCALOGRAM_COLS)?;
        }
    }
    let deg = |v: Vector| v.im.atan2(v.re).to_degrees();
    results.write_record(
        &format!("/tracker/{}", c.name),
        time_ns,
        &serde_json::json!({"level": a.level, "ok": a.ok, "quality": c.quality.as_ref().err(), "rpm": obs.rpm, "amp_1x": obs.v1.norm(), "amp_2x": obs.v2.norm(), "phase_2x_deg": deg(obs.v2),
            "baseline_2x": a.baseline_2x.map(|b| b.norm()), "baseline_2x_phase_deg": a.baseline_2x.map(deg), "deviation": a.deviation, "radius": a.radius, "fft_2x": obs.fft_2x, "coherence_2x": obs.coherence_2x, "line_2x": a.line_2x, "imfs": c.imfs}),
    )?;
    Ok(())
}
