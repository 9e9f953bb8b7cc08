//! Builds the stages and outputs from the settings, wires them and hands them to the run loop
//! ([`super::driver`]) until the end of the source or a shutdown signal (see the module docs
//! of [`super`]). The logic lives in the stages; start-up checks in [`super::startup`].

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicU64;
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use tokio::sync::mpsc;

use super::analyzer::{Pool, PoolSpec};
use super::dispatcher::Dispatcher;
use super::driver::{Driver, Inputs, Stages};
pub use super::ingest::SourceSpec;
use super::outputs::alert_stream::AlertPublisher;
use super::outputs::OutputContext;
use super::shutdown::{signals, Phase, Shutdown};
use super::sources::SourceMsg;
use super::startup::{self, Analysed};
use super::storage::{load_baseline, RunDir};
use super::supervisor::{Supervisor, WorkerTable};
use super::track::Track;
use super::windower::Windower;
use super::{depth, unix_ns};
use crate::config::Settings;
use crate::dsp::ceemdan::CeemdanPlan;
use crate::ipc;
use crate::monitor::Tracker;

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

async fn run_async(spec: RunSpec) -> Result<Summary> {
    let (t_start, run_start_ns) = (Instant::now(), unix_ns());
    let RunSpec {
        settings,
        source,
        run_dir,
        baseline_path,
        depth_scenario,
    } = spec;
    let cfg = &settings.config;
    let rig = cfg.daemon.rig.clone();
    let _claims = startup::claim_rig(cfg, &run_dir, &baseline_path)?;
    let shutdown = Shutdown::new();
    let mut summary = Summary {
        run_dir: run_dir.first(),
        ..Default::default()
    };
    let (reset_tx, resets) = mpsc::unbounded_channel();
    let signal_task = tokio::spawn(signals(shutdown.clone(), reset_tx.clone()));
    let (timebase, source_desc) = startup::describe(&source, &rig);
    // Source first: a live source fixes the channels and rate with its first frame.
    let (src_tx, source_rx) = mpsc::channel::<SourceMsg>(cfg.ring_frames());
    let overruns = Arc::new(AtomicU64::new(0));
    let (src, shape_rx, raw_tx) =
        super::ingest::spawn(source, cfg, shutdown.clone(), src_tx, overruns.clone())?;
    let mut wait = shutdown.clone();
    let (chans, rate) = tokio::select! {
        s = shape_rx => match s { Ok(s) => s?, Err(_) => return src.join().map_err(|_| anyhow::anyhow!("the source thread panicked"))?.map(|_| summary) },
        _ = wait.reached(Phase::Draining) => { summary.stopped_by_signal = true; drop(raw_tx); let _ = src.join(); return Ok(summary) }
    };
    let (n, hop) = cfg.window_samples(rate).map_err(anyhow::Error::msg)?;
    let analysed = Analysed::of(cfg, &chans)?;
    // Crack depth (opt-in): the analysed channels as the twin's outputs, checked before any file.
    let depth_outputs = match &depth_scenario {
        Some(sc) => Some(depth::twin_outputs(
            sc,
            &analysed.names,
            &analysed.integrate,
            rate,
        )?),
        None => None,
    };
    let tracker = Tracker::new(
        cfg.tracker.clone(),
        load_baseline(&baseline_path, cfg.tracker.band_rpm)?,
    )
    .with_bearing(cfg.bearing.clone())
    .with_units(analysed.units.clone());
    tracing::info!(baseline = %baseline_path.display(), "Baseline: {} learned band(s).", tracker.baseline.learned_bands());
    let (n_workers, threads) = cfg.worker_layout();
    let columns: Vec<String> = chans.iter().map(|c| c.name.clone()).collect();
    startup::check_shm(&rig, n_workers, columns.len(), n)?;
    let dispatcher = Dispatcher::create(&rig, n_workers, &columns, n)?;
    let alert_stream = AlertPublisher::create(&rig)?;
    // Files only now: a failed start leaves no run directory.
    let (run_dir, _run_lock) = run_dir.claim()?;
    summary.run_dir = run_dir.clone();
    let desc = startup::RunDescription {
        rig: &rig,
        run_start_ns,
        timebase,
        source: &source_desc,
    };
    let meta = startup::metadata(cfg, &desc, &baseline_path, &chans, &analysed.names)?;
    let files = startup::run_files(cfg, &run_dir, &desc);
    let (raw, capture) = startup::raw_tap(cfg, &files, &chans, &meta);
    let ctx = OutputContext {
        cfg,
        rig: &rig,
        chans: &chans,
        units: &analysed.units,
        rate_hz: rate,
        run_start_ns,
        files: files.clone(),
        meta,
        capture,
        alert_stream,
        reset: reset_tx,
    };
    let outputs = super::outputs::build(ctx).await?;
    let _ = raw_tx.send(raw);

    // Workers share one CEEMDAN plan.
    let table = WorkerTable::new(Supervisor::new(
        n_workers,
        Duration::from_secs_f64(cfg.workers.stall_timeout_s),
    ));
    let (out_tx, outcomes) = mpsc::unbounded_channel();
    let plan = Arc::new(CeemdanPlan::new(n, settings.ceemdan(threads))?);
    let depth_spec = depth_scenario
        .zip(depth_outputs)
        .map(|(scenario, outputs)| depth::TableSpec {
            scenario,
            outputs,
            depths: cfg.depth.depths.clone(),
            plan: plan.clone(),
            ridge: cfg.analysis.ridge,
            n,
            analysis_key: format!("{:?}", settings.ceemdan(1)),
        });
    let pool_spec = PoolSpec {
        rig: rig.clone(),
        workers: n_workers,
        plan,
        rate_hz: rate,
        ridge: cfg.analysis.ridge,
        channels: analysed.names.clone(),
        scalograms: cfg.analysis.scalograms,
        silent_rms: analysed
            .units
            .iter()
            .map(|(_, u)| cfg.tracker.floors(u).1)
            .collect(),
        integrate: analysed.integrate.clone(),
        integrate_highpass_hz: cfg.analysis.integrate_highpass_hz,
        bearing: cfg.bearing.clone(),
        table: table.clone(),
        shutdown: shutdown.clone(),
        tx: out_tx,
    };
    let pool = Pool::start(pool_spec)?;
    tracing::info!(workers = n_workers, threads, channels = ?analysed.names, samples = n, hop, outputs = ?outputs.names(), "Pipeline ready.");

    let windower = Windower::new(
        chans.len(),
        rate,
        n,
        hop,
        ipc::MAX_FRAME_SAMPLES.max(cfg.source.frame_samples),
    );
    let mut track =
        Track::new(tracker, &rig, analysed.names).with_transients(cfg.transient.clone());
    if let Some(d) = depth_spec {
        let dir = baseline_path
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        track = track.with_depth(depth::DepthTables::start(d, dir.to_path_buf(), &rig)?);
    }
    let inputs = Inputs {
        source: source_rx,
        outcomes,
        resets,
        overruns,
    };
    let stages = Stages {
        windower,
        dispatcher,
        pool,
        table,
        track,
        outputs,
        files,
    };
    let mut driver = Driver::new(
        cfg,
        shutdown,
        inputs,
        stages,
        baseline_path,
        t_start,
        hop as f64 / rate,
    );
    let ran = driver.run().await;
    let finished = driver.finish(src, summary).await;
    signal_task.abort();
    ran.and(finished)
}
