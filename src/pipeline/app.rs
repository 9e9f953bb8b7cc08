//! Builds the stages and outputs from the settings, wires them and hands them to the run loop
//! ([`super::driver`]) until the end of the source or a shutdown signal (see the module docs
//! of [`super`]). The logic lives in the stages; start-up checks in [`super::startup`].

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicU64;
use std::sync::Arc;
use std::time::Instant;

use anyhow::{Context, Result};
use tokio::sync::mpsc;

use super::analyzer::Outcome;
use super::dispatcher::Dispatcher;
use super::driver::{Driver, Inputs, Stages};
pub use super::ingest::SourceSpec;
use super::outputs::alert_stream::AlertPublisher;
use super::outputs::OutputContext;
use super::shutdown::{signals, Phase, Shutdown};
use super::sources::SourceMsg;
use super::startup::{self, workers, Shape};
use super::storage::{Lock, RunDir};
use super::track::Track;
use super::windower::Windower;
use super::{depth, unix_ns};
use crate::config::Settings;
use crate::ipc;

pub struct RunSpec {
    pub settings: Settings,
    pub source: SourceSpec,
    /// Claimed (created exclusively) only once every start-up check has passed.
    pub run_dir: RunDir,
    pub baseline_path: PathBuf,
    /// The rig's twin model for crack depth (`[depth]` enabled), else None.
    pub depth_scenario: Option<crate::twin::scenario::Scenario>,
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

/// Runs the daemon to the end of its source or a shutdown signal.
pub fn run(spec: RunSpec) -> Result<Summary> {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .context("tokio runtime")?;
    let span = tracing::info_span!("pipeline", rig = %spec.settings.config.daemon.rig);
    rt.block_on(tracing::Instrument::instrument(run_async(spec), span))
}

async fn run_async(mut spec: RunSpec) -> Result<Summary> {
    let (t_start, run_start_ns) = (Instant::now(), unix_ns());
    let cfg = &spec.settings.config;
    let rig = cfg.daemon.rig.clone();
    let _claims = startup::claim_rig(cfg, &spec.run_dir, &spec.baseline_path)?;
    let shutdown = Shutdown::new();
    let mut summary = Summary {
        run_dir: spec.run_dir.first(),
        ..Default::default()
    };
    let (reset_tx, resets) = mpsc::unbounded_channel();
    let signal_task = tokio::spawn(signals(shutdown.clone(), reset_tx.clone()));
    let (timebase, source_desc) = startup::describe(&spec.source, &rig);
    // Source first: a live source fixes the channels and rate with its first frame.
    let (src_tx, source_rx) = mpsc::channel::<SourceMsg>(cfg.ring_frames());
    let overruns = Arc::new(AtomicU64::new(0));
    let source = std::mem::replace(&mut spec.source, SourceSpec::Live);
    let (src, shape_rx, raw_tx) =
        super::ingest::spawn(source, cfg, shutdown.clone(), src_tx, overruns.clone())?;
    let mut wait = shutdown.clone();
    let (chans, rate) = tokio::select! {
        s = shape_rx => match s { Ok(s) => s?, Err(_) => return src.join().map_err(|_| anyhow::anyhow!("the source thread panicked"))?.map(|_| summary) },
        _ = wait.reached(Phase::Draining) => { summary.stopped_by_signal = true; drop(raw_tx); let _ = src.join(); return Ok(summary) }
    };
    let desc = startup::RunDescription {
        rig: &rig,
        run_start_ns,
        timebase,
        source: &source_desc,
    };
    let shape = Shape::of(&spec, chans, rate)?;
    let built = build(&spec, &shape, &desc, &shutdown, reset_tx, raw_tx).await?;
    summary.run_dir = built.run_dir;
    let _run_lock = built.run_lock;
    let inputs = Inputs {
        source: source_rx,
        outcomes: built.outcomes,
        resets,
        overruns,
    };
    let hop_s = shape.hop as f64 / rate;
    let path = spec.baseline_path.clone();
    let mut driver = Driver::new(cfg, shutdown, inputs, built.stages, path, t_start, hop_s);
    let ran = driver.run().await;
    let finished = driver.finish(src, summary).await;
    signal_task.abort();
    ran.and(finished)
}

/// The run's stages and outputs, and its run directory with the lock that marks it in use.
struct Built {
    stages: Stages,
    outcomes: mpsc::UnboundedReceiver<Outcome>,
    run_dir: PathBuf,
    run_lock: Lock,
}

/// Every stage and output of the run. The run directory is claimed only once every check that
/// needs no file has passed: a failed start leaves none.
async fn build(
    spec: &RunSpec,
    s: &Shape,
    desc: &startup::RunDescription<'_>,
    shutdown: &Shutdown,
    reset: mpsc::UnboundedSender<()>,
    raw_tx: super::ingest::RawTapSender,
) -> Result<Built> {
    let (cfg, rig) = (&spec.settings.config, desc.rig);
    let tracker = startup::tracker(spec, &s.analysed)?;
    let (n_workers, threads) = cfg.worker_layout();
    let columns: Vec<String> = s.chans.iter().map(|c| c.name.clone()).collect();
    startup::check_shm(rig, n_workers, columns.len(), s.n)?;
    let dispatcher = Dispatcher::create(rig, n_workers, &columns, s.n)?;
    let alert_stream = AlertPublisher::create(rig)?;
    let (run_dir, run_lock) = spec.run_dir.claim()?;
    let meta = startup::metadata(cfg, desc, &spec.baseline_path, &s.chans, &s.analysed.names)?;
    let files = startup::run_files(cfg, &run_dir, desc);
    let (raw, capture) = startup::raw_tap(cfg, &files, &s.chans, &meta);
    let ctx = OutputContext {
        cfg,
        rig,
        chans: &s.chans,
        units: &s.analysed.units,
        rate_hz: s.rate,
        run_start_ns: desc.run_start_ns,
        files: files.clone(),
        meta,
        capture,
        alert_stream,
        reset,
    };
    let outputs = super::outputs::build(ctx).await?;
    let _ = raw_tx.send(raw);
    let w = workers(spec, s, n_workers, threads, shutdown)?;
    for (name, unit) in &s.analysed.units {
        let judged = crate::monitor::crack_judgement(unit.quantity);
        tracing::info!(channel = %name, unit = %unit.name, "Channel {name} ({}): {judged}.", unit.name);
    }
    tracing::info!(workers = n_workers, threads, channels = ?s.analysed.names, samples = s.n, hop = s.hop, outputs = ?outputs.names(), "Pipeline ready.");
    let frame_max = ipc::MAX_FRAME_SAMPLES.max(cfg.source.frame_samples);
    let windower = Windower::new(s.chans.len(), s.rate, s.n, s.hop, frame_max);
    let names = s.analysed.names.clone();
    let mut track = Track::new(tracker, rig, names).with_transients(cfg.transient.clone());
    if let Some(d) = w.depth {
        let dir = spec
            .baseline_path
            .parent()
            .filter(|p| !p.as_os_str().is_empty());
        let dir = dir.unwrap_or(Path::new(".")).to_path_buf();
        track = track.with_depth(depth::DepthTables::start(d, dir, rig)?);
    }
    let stages = Stages {
        windower,
        dispatcher,
        pool: w.pool,
        table: w.table,
        track,
        outputs,
        files,
    };
    Ok(Built {
        stages,
        outcomes: w.outcomes,
        run_dir,
        run_lock,
    })
}
