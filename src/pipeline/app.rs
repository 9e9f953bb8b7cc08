//! Builds the stages from the configuration, wires them and runs them to the end of the source
//! or a shutdown signal (see the module docs of [`super`]). The logic lives in the stages.

use std::collections::{BTreeMap, VecDeque};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use tokio::sync::mpsc;

use super::analyzer::{Outcome, Pool, PoolSpec};
use super::dispatcher::{admit, already_running, Admit, Dispatcher};
use super::files::{Budget, RawFiles, RunFiles, StorageEvent};
pub use super::ingest::SourceSpec;
use super::shutdown::{signals, Phase, Shutdown};
use super::sinks::{
    load_baseline, save_baseline, AlertPublisher, Outputs, ResultsSink, SourceEvent,
};
use super::sources::{Capture, RawTap, SourceMsg};
use super::storage::{check_free, human_bytes, Lock, RunDir};
use super::supervisor::{Supervisor, WorkerTable};
use super::track::{Notice, Track, TrackInput, WindowInfo};
use super::windower::{Window, Windower};
use super::{unix_ns, DRAIN_TIMEOUT};
use crate::config::{RawMode, Settings};
use crate::dsp::ceemdan::CeemdanPlan;
use crate::ipc;
use crate::monitor::Tracker;
use crate::recording::index::RunIndex;

/// How often the disk budget is applied while running.
const BUDGET_INTERVAL: Duration = Duration::from_secs(10);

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
    let (settings, t_start, run_start_ns) = (spec.settings, Instant::now(), unix_ns());
    let cfg = &settings.config;
    let rig = cfg.daemon.rig.clone();
    // The rig lock first: a second daemon of this rig refuses before it touches iceoryx2 or any
    // file. It lives beside the baseline, the rig's one file that outlives runs.
    let lock_path = spec.baseline_path.with_file_name(format!("{rig}.lock"));
    if let Some(d) = lock_path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(d)
            .with_context(|| format!("{}: cannot create the baseline directory", d.display()))?;
    }
    let _rig_lock = Lock::acquire(&lock_path, &format!("rig '{rig}'"))?;
    // Refusals that need no file: an --out that holds files or lies in a running daemon's run
    // directory, a disk already below its floor.
    spec.run_dir.check()?;
    let first_dir = spec.run_dir.first();
    check_free(
        first_dir.parent().unwrap_or(Path::new(".")),
        cfg.recording.min_free_bytes,
        "recording.min_free_bytes",
    )?;
    ipc::init_logging()?;
    let private = match &cfg.daemon.ipc_runtime_config {
        Some(rt) => Some(
            ipc::private_config(cfg.daemon.ipc_config.as_deref(), rt)
                .map_err(|e| anyhow::anyhow!("daemon.ipc_runtime_config: {e}"))?,
        ),
        None => {
            if let Some(c) = &cfg.daemon.ipc_config {
                ipc::use_config(c)?;
            }
            None
        }
    };
    let cleaned = ipc::clean_stale();
    if cleaned > 0 {
        tracing::info!(
            nodes = cleaned,
            "Removed the stale resources of dead iceoryx2 nodes."
        );
    }
    anyhow::ensure!(
        ipc::running_daemon_pid(&rig).is_none(),
        "{}",
        already_running(&rig)
    );
    let _daemon_node = ipc::node(&ipc::daemon_node_name(&rig))?;
    if let Some(prefix) = &private {
        ipc::tighten_global_segment(prefix)?;
        tracing::info!(prefix, runtime_config = %cfg.daemon.ipc_runtime_config.as_ref().expect("set").display(), "iceoryx2: private prefix; consumers load the runtime config ({}).", ipc::CONFIG_ENV);
    }
    let shutdown = Shutdown::new();
    let mut summary = Summary {
        run_dir: first_dir.clone(),
        ..Default::default()
    };
    let (reset_tx, mut reset_rx) = mpsc::unbounded_channel();
    let signal_task = tokio::spawn(signals(shutdown.clone(), reset_tx.clone()));

    let (timebase, source_desc) = match &spec.source {
        SourceSpec::Twin(sc) => ("unix_ns", format!("twin scenario '{}'", sc.name)),
        SourceSpec::Replay(p) => ("recording", format!("replay of {}", p.display())),
        SourceSpec::Live => (
            "unix_ns",
            format!("live frames on {}", ipc::frame_service_name(&rig)),
        ),
    };
    // Source first: a live source fixes the channels and rate with its first frame.
    let (src_tx, mut src_rx) = mpsc::channel::<SourceMsg>(cfg.ring_frames());
    let overruns = Arc::new(AtomicU64::new(0));
    let (src_handle, shape_rx, raw_tx) =
        super::ingest::spawn(spec.source, cfg, shutdown.clone(), src_tx, overruns.clone())?;
    let mut wait = shutdown.clone();
    let (chans, rate) = tokio::select! {
        s = shape_rx => match s { Ok(s) => s?, Err(_) => return src_handle.join().map_err(|_| anyhow::anyhow!("the source thread panicked"))?.map(|_| summary) },
        _ = wait.reached(Phase::Draining) => { summary.stopped_by_signal = true; drop(raw_tx); let _ = src_handle.join(); return Ok(summary) }
    };
    let (n, hop) = cfg.window_samples(rate).map_err(anyhow::Error::msg)?;
    let analysed = cfg.analysed_channels(&chans).map_err(anyhow::Error::msg)?;
    let columns: Vec<String> = chans.iter().map(|c| c.name.clone()).collect();

    // Outputs (only now: a failed start leaves no run directory).
    let source_units: Vec<(String, crate::units::Unit)> = analysed
        .iter()
        .map(|a| {
            (
                a.clone(),
                chans
                    .iter()
                    .find(|c| &c.name == a)
                    .map_or_else(crate::units::Unit::metre, |c| {
                        crate::units::Unit::parse(&c.units)
                    }),
            )
        })
        .collect();
    // Channels integrated before the analysis (analysis.integrate) are judged, recorded and
    // printed in the integral's units.
    let integrate: Vec<Option<(f64, u32)>> = source_units
        .iter()
        .map(|(_, u)| {
            u.integrated(cfg.analysis.integrate)
                .map(|(_, order)| (u.si, order))
        })
        .collect();
    // Crack depth (opt-in): the analysed channels as the twin's outputs, checked before any file.
    let depth_outputs = match &spec.depth_scenario {
        Some(sc) => Some(super::depth::twin_outputs(sc, &analysed, &integrate, rate)?),
        None => None,
    };
    let units: Vec<(String, crate::units::Unit)> = source_units
        .iter()
        .map(|(n, u)| {
            (
                n.clone(),
                u.integrated(cfg.analysis.integrate)
                    .map_or_else(|| u.clone(), |(to, _)| to)
                    .with_amplitude(cfg.display.amplitude),
            )
        })
        .collect();
    for (((n, from), (_, to)), _) in source_units
        .iter()
        .zip(&units)
        .zip(&integrate)
        .filter(|(_, i)| i.is_some())
    {
        tracing::info!(channel = %n, "Integrating {} to {} (high-pass {} Hz) before the analysis.", from.name, to.name, cfg.analysis.integrate_highpass_hz);
    }
    let tracker = Tracker::new(
        cfg.tracker.clone(),
        load_baseline(&spec.baseline_path, cfg.tracker.band_rpm)?,
    )
    .with_bearing(cfg.bearing.clone())
    .with_units(units.clone());
    tracing::info!(baseline = %spec.baseline_path.display(), "Baseline: {} learned band(s).", tracker.baseline.learned_bands());
    let (n_workers, threads) = cfg.worker_layout();
    // /dev/shm before the first segment is mapped (see ipc::window_shm_bytes).
    let shm_need = ipc::window_shm_bytes(n_workers, columns.len(), n) + ipc::OTHER_SHM_BYTES;
    if let Some(free) = super::storage::free_bytes(Path::new("/dev/shm")) {
        anyhow::ensure!(
            free >= shm_need,
            "/dev/shm has {} free; rig '{rig}' needs about {} of shared memory ({n_workers} worker(s), {} channel(s) of {n} samples per window); enlarge /dev/shm (e.g. docker --shm-size) or use fewer workers or channels",
            human_bytes(free),
            human_bytes(shm_need),
            columns.len()
        );
    }
    let mut dispatcher = Dispatcher::create(&rig, n_workers, &columns, n)?;
    let alerts = AlertPublisher::create(&rig)?;
    let (run_dir, _run_lock) = spec.run_dir.claim()?;
    summary.run_dir = run_dir.clone();
    let meta = BTreeMap::from([
        ("rig".into(), rig.clone()),
        ("config".into(), toml::to_string(cfg)?),
        ("version".into(), env!("CARGO_PKG_VERSION").into()),
        ("run_start_unix_ns".into(), run_start_ns.to_string()),
        ("timebase".into(), timebase.into()),
        ("source".into(), source_desc.clone()),
        ("baseline".into(), spec.baseline_path.display().to_string()),
        ("channels".into(), serde_json::to_string(&chans.iter().map(|c| serde_json::json!({"name": c.name, "units": c.units, "location": c.location, "analysed": analysed.contains(&c.name)})).collect::<Vec<_>>())?),
    ]);
    let rec = &cfg.recording;
    let files = RunFiles::create(
        &run_dir,
        RunIndex::new(&rig, run_start_ns, timebase, &source_desc),
        Budget::of(rec),
    );
    files.lock().expect("run files").enforce(unix_ns());
    // The Foxglove live view (opt-in): the results records, live, on the same topics.
    let live = if cfg.live.foxglove_ws.is_empty() {
        None
    } else {
        let addr = crate::config::listen_addr("live.foxglove_ws", &cfg.live.foxglove_ws)
            .map_err(anyhow::Error::msg)?;
        let mut schemas = super::sinks::schemas();
        schemas.extend(crate::recording::results::builtin_schemas());
        let tap = (cfg.live.waveform_hz > 0.0)
            .then(|| super::live_view::WaveformTap::new(&chans, rate, cfg.live.waveform_hz));
        let view = super::live_view::LiveView::start(
            addr,
            &rig,
            schemas,
            &ResultsSink::topics(&analysed, cfg.analysis.scalograms),
            tap,
        )
        .await?;
        tracing::info!(%addr, port = view.port(), "Foxglove WebSocket live view listening.");
        Some(view)
    };
    // The fleet bridge (opt-in): alerts, orders and status over Zenoh.
    let fleet = match &cfg.fleet.zenoh {
        None => None,
        Some(z) => Some(
            super::fleet::FleetBridge::start(z, &cfg.fleet.site, &rig, &analysed, run_start_ns)
                .await?,
        ),
    };
    let fleet_tee = fleet.as_ref().map(|f| f.tee());
    let sink = ResultsSink::create(
        files.clone(),
        rec,
        &rig,
        cfg.analysis.scalograms,
        meta.clone(),
        units
            .iter()
            .map(|(n, u)| (n.clone(), u.name.clone()))
            .collect(),
    );
    let mut outputs = Outputs::new(sink.with_live(live).with_fleet(fleet_tee.clone()), alerts);
    let capture = Arc::new(Capture::default());
    let raw_files = || RawFiles::new(files.clone(), rec, &chans, meta.clone());
    let raw = match rec.raw {
        RawMode::Off => None,
        RawMode::Always => Some(RawTap::always(raw_files())),
        RawMode::OnAlert => {
            // The ring covers the pre-alert time plus how far the source can run ahead of the
            // judged windows (its ring, the windows in flight, slack).
            let ahead_s = cfg.window.ring_capacity_s
                + (cfg.workers.queue_windows + 2) as f64 * cfg.window.length_s
                + 30.0;
            Some(RawTap::on_alert(
                raw_files(),
                capture.clone(),
                ((rec.pre_alert_s + ahead_s) * 1e9) as u64,
            ))
        }
    };
    let _ = raw_tx.send(raw);

    // Workers share one CEEMDAN plan.
    let table = WorkerTable::new(Supervisor::new(
        n_workers,
        Duration::from_secs_f64(cfg.workers.stall_timeout_s),
    ));
    let (out_tx, mut out_rx) = mpsc::unbounded_channel::<Outcome>();
    let plan = Arc::new(CeemdanPlan::new(n, settings.ceemdan(threads))?);
    let depth_spec = spec
        .depth_scenario
        .zip(depth_outputs)
        .map(|(scenario, outputs)| super::depth::TableSpec {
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
        channels: analysed.clone(),
        scalograms: cfg.analysis.scalograms,
        silent_rms: units.iter().map(|(_, u)| cfg.tracker.floors(u).1).collect(),
        integrate: integrate.clone(),
        integrate_highpass_hz: cfg.analysis.integrate_highpass_hz,
        bearing: cfg.bearing.clone(),
        table: table.clone(),
        shutdown: shutdown.clone(),
        tx: out_tx,
    };
    let mut pool = Pool::start(pool_spec)?;
    tracing::info!(workers = n_workers, threads, channels = ?analysed, samples = n, hop, "Pipeline ready.");

    let mut windower = Windower::new(
        chans.len(),
        rate,
        n,
        hop,
        ipc::MAX_FRAME_SAMPLES.max(cfg.source.frame_samples),
    );
    let use_keyphasor = cfg.source.keyphasor;
    // Plant outputs (opt-in): the table the tracking outputs update and a Modbus TCP server.
    let (plant, plant_task) = if cfg.plant.modbus_tcp.is_empty() {
        (None, None)
    } else {
        let addr = crate::config::listen_addr("plant.modbus_tcp", &cfg.plant.modbus_tcp)
            .map_err(anyhow::Error::msg)?;
        let listener = tokio::net::TcpListener::bind(addr)
            .await
            .with_context(|| format!("plant.modbus_tcp: cannot listen on {addr}"))?;
        tracing::info!(%addr, "Modbus TCP server listening (plant outputs).");
        let table = Arc::new(std::sync::Mutex::new(super::plant::PlantTable::new(&units)));
        let task = tokio::spawn(super::plant::serve(
            listener,
            table.clone(),
            reset_tx.clone(),
        ));
        (Some(table), Some(task))
    };
    let mut track = Track::new(tracker, &rig, analysed).with_transients(cfg.transient.clone());
    if let Some(d) = depth_spec {
        let dir = spec
            .baseline_path
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or(Path::new("."))
            .to_path_buf();
        track = track.with_depth(super::depth::DepthTables::start(d, dir, &rig)?);
    }
    let (mut held, mut windows, mut out) = (VecDeque::<Window>::new(), Vec::new(), Vec::new());
    let (mut source_open, mut drain_until) = (true, None::<Instant>);
    let (mut last_counters, mut last_save, mut last_budget) =
        (Instant::now(), Instant::now(), Instant::now());
    // Data time of the latest sample seen: what counters and events are logged at (one clock).
    let mut data_now_ns = 0u64;
    let data_time = |d: u64| if d > 0 { d } else { unix_ns() };
    let mut tick = tokio::time::interval(Duration::from_millis(250));
    let counters = |o: &Outputs, t: &Track, w: &Windower| {
        o.counters(
            t.next_seq() + t.in_flight() as u64,
            overruns.load(Ordering::Relaxed),
            &w.counters,
            t_start.elapsed().as_secs_f64(),
            hop as f64 / rate,
        )
    };
    loop {
        while let Some(w) = held.pop_front() {
            match admit(
                track.in_flight(),
                cfg.workers.queue_windows,
                cfg.workers.overflow,
            ) {
                Admit::Hold => {
                    held.push_front(w);
                    break;
                }
                Admit::Drop => outputs.dropped(&w)?,
                Admit::Publish => {
                    let seq = dispatcher.publish(&w)?;
                    outputs.published(seq);
                    let info = WindowInfo {
                        seq,
                        start_s: (w.start_ns - w.source_start_ns) as f64 * 1e-9,
                        end_s: (w.end_ns() - w.source_start_ns) as f64 * 1e-9,
                        end_ns: w.end_ns(),
                        speed_rpm: w.speed_rpm,
                        slope_rpm_per_s: w.speed_slope(),
                    };
                    track.step(TrackInput::Published(info), unix_ns(), &mut out);
                }
            }
        }
        let origin = windower.source_start_ns().unwrap_or(0);
        for t in out.drain(..) {
            if let super::track::Tracked::Alert(a) = &t {
                if matches!(
                    a.kind,
                    super::alert::AlertKind::Raised | super::alert::AlertKind::Transient
                ) {
                    let at = |s: f64| origin + (s.max(0.0) * 1e9) as u64;
                    capture.keep(
                        at(a.start_s).saturating_sub((rec.pre_alert_s * 1e9) as u64),
                        at(a.end_s) + (rec.post_alert_s * 1e9) as u64,
                    );
                }
            }
            if let Some(p) = &plant {
                // A poisoned lock still holds a whole table: keep serving it.
                p.lock()
                    .unwrap_or_else(std::sync::PoisonError::into_inner)
                    .step(&t);
            }
            outputs.emit(t, origin)?;
        }
        table.lock().finished_below(track.next_seq());
        let draining = drain_until.is_some();
        if track.in_flight() == 0 && held.is_empty() && (draining || !source_open) {
            break;
        }
        tokio::select! {
            biased;
            _ = wait.reached(Phase::Draining), if !draining => {
                summary.stopped_by_signal = true;
                drain_until = Some(Instant::now() + DRAIN_TIMEOUT);
                held.clear();
                src_rx.close();
            }
            Some(o) = out_rx.recv() => track.step(TrackInput::Outcome(o), unix_ns(), &mut out),
            Some(()) = reset_rx.recv() => track.step(TrackInput::Reset, unix_ns(), &mut out),
            msg = src_rx.recv(), if source_open && held.is_empty() && !draining => match msg {
                None => source_open = false,
                Some(SourceMsg::Frame(mut f)) => {
                    if !use_keyphasor {
                        f.keyphasor_ns.clear();
                    }
                    data_now_ns = data_now_ns.max(f.first_sample_time_ns + (f.len() as f64 / f.rate_hz * 1e9) as u64);
                    outputs.sink.live_frame(&f);
                    let verdict = windower.step(&f, &mut windows);
                    held.extend(windows.drain(..));
                    if let Some((event, message)) = verdict.event(f.first_sample_time_ns) {
                        tracing::warn!(event, "{message}");
                        outputs.sink.source_event(&SourceEvent { event, message }, f.first_sample_time_ns)?;
                    }
                }
                Some(SourceMsg::Event { event, message, reset, silent }) => {
                    if reset {
                        windower.reset();
                    }
                    if silent {
                        track.step(TrackInput::Notice { before_seq: dispatcher.next_seq(), notice: Notice::Silent { reason: message.clone() } }, unix_ns(), &mut out);
                    }
                    outputs.sink.source_event(&SourceEvent { event, message }, data_time(data_now_ns))?;
                }
            },
            _ = tick.tick() => {
                outputs.connect_late_joiners();
                for (seq, reason) in pool.supervise()? {
                    track.step(TrackInput::Outcome(Outcome::Failed { seq, reason }), unix_ns(), &mut out);
                }
                if last_counters.elapsed().as_secs_f64() >= cfg.daemon.counters_interval_s {
                    last_counters = Instant::now();
                    let c = counters(&outputs, &track, &windower);
                    tracing::info!(windows_out = c.windows_out, failed = c.windows_failed, dropped = c.windows_dropped, overruns = c.source_overrun_frames, latency_s_p95 = c.latency_s_p95, "Counters.");
                    outputs.sink.counters(&c, data_time(data_now_ns))?;
                }
                // Storage: what waits in memory is retried, the budget applied now and then,
                // and every fault, resumption and deletion recorded (faults and resumptions
                // also as the `storage` state on the alert stream).
                outputs.sink.flush();
                if last_budget.elapsed() >= BUDGET_INTERVAL {
                    last_budget = Instant::now();
                    files.lock().expect("run files").enforce(unix_ns());
                }
                let (events, ok) = { let mut f = files.lock().expect("run files"); (f.take_events(), f.storage_ok()) };
                for e in events {
                    outputs.sink.storage_event(&e, data_time(data_now_ns));
                    match e {
                        StorageEvent::Fault { message, .. } => track.storage(false, &message, unix_ns(), &mut out),
                        StorageEvent::Resumed { message, .. } if ok => track.storage(true, &message, unix_ns(), &mut out),
                        _ => {}
                    }
                }
                if let Some(f) = &fleet_tee {
                    let (oldest, newest) = track.tracker.baseline.learned_times();
                    f.set_baseline(track.tracker.baseline.learned_bands(), oldest, newest);
                }
                if last_save.elapsed().as_secs_f64() >= cfg.daemon.baseline_save_interval_s {
                    last_save = Instant::now();
                    if let Err(e) = save_baseline(&spec.baseline_path, &track.tracker.baseline) {
                        tracing::error!(error = %format!("{e:#}"), "Baseline not saved; retrying at the next interval.");
                    }
                }
                if drain_until.is_some_and(|t| Instant::now() > t) {
                    track.fail_in_flight("shutdown before its analysis finished", unix_ns(), &mut out);
                }
            }
        }
    }

    // A transient still open at the end is finished with the run.
    track.finish(unix_ns(), &mut out);
    let origin = windower.source_start_ns().unwrap_or(0);
    for t in out.drain(..) {
        outputs.emit(t, origin)?;
    }
    // Drain: workers leave, the source ends, the files are finished, the baseline saved.
    shutdown.advance(Phase::Stopped);
    pool.join().await;
    drop(src_rx);
    signal_task.abort();
    if let Some(t) = plant_task {
        t.abort();
    }
    let src_result = src_handle
        .join()
        .map_err(|_| anyhow::anyhow!("the source thread panicked"))?;
    if let Err(e) = &src_result {
        tracing::error!(error = %format!("{e:#}"), "Source failed.");
    }
    let t = outputs.tally.clone();
    (
        summary.windows_done,
        summary.windows_failed,
        summary.windows_dropped,
        summary.alerts,
        summary.raised,
        summary.data_s,
    ) = (t.done, t.failed, t.dropped, t.alerts, t.raised, t.data_s);
    summary.windows_published = dispatcher.next_seq();
    summary.learned_bands = track.tracker.baseline.learned_bands();
    summary.wall_s = t_start.elapsed().as_secs_f64();
    let c = counters(&outputs, &track, &windower);
    let mut sink = outputs.sink;
    sink.counters(&c, data_time(data_now_ns))?;
    sink.finish(
        "summary",
        BTreeMap::from([("summary".into(), serde_json::to_string(&summary)?)]),
    );
    save_baseline(&spec.baseline_path, &track.tracker.baseline)?;
    if let Some(f) = fleet {
        drop(fleet_tee);
        f.finish(Duration::from_secs(5)).await;
    }
    src_result.map(|_| summary)
}
