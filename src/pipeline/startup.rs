//! What a run checks and claims before its stages start, in the order that leaves nothing
//! behind when a check fails: the rig lock, the run directory and the disk, iceoryx2 (its
//! configuration, stale nodes, a daemon already running), /dev/shm for the rig's segments;
//! then, once the run directory is claimed, its files: the results metadata, the run index
//! and the raw recording's tap; and what the run's stages are built from (the source's shape,
//! the tracker with its baseline, the worker pool).

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;
use std::time::Duration;

use anyhow::{Context, Result};
use tokio::sync::mpsc;

use super::analyzer::{Outcome, Pool, PoolSpec};
use super::app::RunSpec;
use super::depth;
use super::dispatcher::already_running;
use super::files::{Budget, RawFiles, RunFiles, Shared};
use super::ingest::SourceSpec;
use super::shutdown::Shutdown;
use super::sources::{Capture, RawTap};
use super::storage::{check_free, free_bytes, human_bytes, load_baseline, Lock, RunDir};
use super::supervisor::{Supervisor, WorkerTable};
use super::unix_ns;
use crate::config::{DaemonConfig, RawMode};
use crate::dsp::ceemdan::CeemdanPlan;
use crate::ipc;
use crate::monitor::Tracker;
use crate::recording::index::RunIndex;
use crate::source::ChannelInfo;
use crate::units::Unit;

/// What a run holds for its whole length once claimed: the rig lock and the daemon's
/// iceoryx2 node (which tells other processes that a daemon of the rig runs).
pub struct Claims {
    _rig_lock: Lock,
    _daemon_node: iceoryx2::node::Node<ipc::Svc>,
}

/// The rig lock first: a second daemon of this rig refuses before it touches iceoryx2 or any
/// file. It lives beside the baseline, the rig's one file that outlives runs. Then the
/// refusals that need no file (an --out that holds files or lies in a running daemon's run
/// directory, a disk already below its floor) and iceoryx2.
pub fn claim_rig(cfg: &DaemonConfig, run_dir: &RunDir, baseline_path: &Path) -> Result<Claims> {
    let rig = &cfg.daemon.rig;
    let lock_path = baseline_path.with_file_name(format!("{rig}.lock"));
    if let Some(d) = lock_path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(d)
            .with_context(|| format!("{}: cannot create the baseline directory", d.display()))?;
    }
    let rig_lock = Lock::acquire(&lock_path, &format!("rig '{rig}'"))?;
    run_dir.check()?;
    let first_dir = run_dir.first();
    let parent = first_dir.parent().unwrap_or(Path::new("."));
    check_free(
        parent,
        cfg.recording.min_free_bytes,
        "recording.min_free_bytes",
    )?;
    let daemon_node = start_ipc(cfg)?;
    Ok(Claims {
        _rig_lock: rig_lock,
        _daemon_node: daemon_node,
    })
}

/// iceoryx2's configuration (a private prefix with `daemon.ipc_runtime_config`), stale nodes
/// removed, a running daemon of the rig refused, and the daemon's own node.
fn start_ipc(cfg: &DaemonConfig) -> Result<iceoryx2::node::Node<ipc::Svc>> {
    let rig = &cfg.daemon.rig;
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
        ipc::running_daemon_pid(rig).is_none(),
        "{}",
        already_running(rig)
    );
    let node = ipc::node(&ipc::daemon_node_name(rig))?;
    if let Some(prefix) = &private {
        ipc::tighten_global_segment(prefix)?;
        let rt = cfg.daemon.ipc_runtime_config.as_ref().expect("set");
        tracing::info!(prefix, runtime_config = %rt.display(), "iceoryx2: private prefix; consumers load the runtime config ({}).", ipc::CONFIG_ENV);
    }
    Ok(node)
}

/// The source's timebase and a description of it, for the run's index and metadata.
pub fn describe(source: &SourceSpec, rig: &str) -> (&'static str, String) {
    match source {
        SourceSpec::Twin(sc) => ("unix_ns", format!("twin scenario '{}'", sc.name)),
        SourceSpec::Replay(p) => ("recording", format!("replay of {}", p.display())),
        SourceSpec::Live => (
            "unix_ns",
            format!("live frames on {}", ipc::frame_service_name(rig)),
        ),
    }
}

/// /dev/shm before the first segment is mapped (see [`ipc::window_shm_bytes`]).
pub fn check_shm(rig: &str, workers: usize, channels: usize, n: usize) -> Result<()> {
    let need = ipc::window_shm_bytes(workers, channels, n) + ipc::OTHER_SHM_BYTES;
    if let Some(free) = free_bytes(Path::new("/dev/shm")) {
        anyhow::ensure!(
            free >= need,
            "/dev/shm has {} free; rig '{rig}' needs about {} of shared memory ({workers} worker(s), {channels} channel(s) of {n} samples per window); enlarge /dev/shm (e.g. docker --shm-size) or use fewer workers or channels",
            human_bytes(free),
            human_bytes(need),
        );
    }
    Ok(())
}

/// The analysed channels: their names, how each is integrated before the analysis, and the
/// units they are judged, recorded and printed in.
pub struct Analysed {
    pub names: Vec<String>,
    /// Per channel: integrated (its source unit's SI factor and the order), or not.
    pub integrate: Vec<Option<(f64, u32)>>,
    /// Per channel, the display unit (the integral's with `analysis.integrate`).
    pub units: Vec<(String, Unit)>,
}

impl Analysed {
    pub fn of(cfg: &DaemonConfig, chans: &[ChannelInfo]) -> Result<Self> {
        let names = cfg.analysed_channels(chans).map_err(anyhow::Error::msg)?;
        let source_units: Vec<Unit> = names
            .iter()
            .map(|a| {
                chans
                    .iter()
                    .find(|c| &c.name == a)
                    .map_or_else(Unit::metre, |c| Unit::parse(&c.units))
            })
            .collect();
        let to = cfg.analysis.integrate;
        let integrate = source_units
            .iter()
            .map(|u| u.integrated(to).map(|(_, order)| (u.si, order)))
            .collect();
        let mut units = Vec::new();
        for (n, from) in names.iter().zip(&source_units) {
            let judged = from.integrated(to).map(|(u, _)| u);
            if let Some(u) = &judged {
                tracing::info!(channel = %n, "Integrating {} to {} (high-pass {} Hz) before the analysis.", from.name, u.name, cfg.analysis.integrate_highpass_hz);
            }
            let unit = judged.unwrap_or_else(|| from.clone());
            units.push((n.clone(), unit.with_amplitude(cfg.display.amplitude)));
        }
        Ok(Self {
            names,
            integrate,
            units,
        })
    }
}

/// What a run is, for its index and the results metadata.
pub struct RunDescription<'a> {
    pub rig: &'a str,
    pub run_start_ns: u64,
    pub timebase: &'static str,
    pub source: &'a str,
}

/// The results files' metadata: rig, configuration, version, clock, source, baseline and
/// channels (what `report` and `inspect` read).
pub fn metadata(
    cfg: &DaemonConfig,
    d: &RunDescription,
    baseline_path: &Path,
    chans: &[ChannelInfo],
    analysed: &[String],
) -> Result<BTreeMap<String, String>> {
    let channels: Vec<_> = chans
        .iter()
        .map(|c| serde_json::json!({"name": c.name, "units": c.units, "location": c.location, "analysed": analysed.contains(&c.name)}))
        .collect();
    Ok(BTreeMap::from([
        ("rig".into(), d.rig.to_string()),
        ("config".into(), toml::to_string(cfg)?),
        ("version".into(), env!("CARGO_PKG_VERSION").into()),
        ("run_start_unix_ns".into(), d.run_start_ns.to_string()),
        ("timebase".into(), d.timebase.into()),
        ("source".into(), d.source.to_string()),
        ("baseline".into(), baseline_path.display().to_string()),
        ("channels".into(), serde_json::to_string(&channels)?),
    ]))
}

/// The run directory's files (index, budget), with the budget applied at once.
pub fn run_files(cfg: &DaemonConfig, run_dir: &Path, d: &RunDescription) -> Shared {
    let index = RunIndex::new(d.rig, d.run_start_ns, d.timebase, d.source);
    let files = RunFiles::create(run_dir, index, Budget::of(&cfg.recording));
    files.lock().expect("run files").enforce(unix_ns());
    files
}

/// The capture raised alerts extend, with the seconds kept before and after an alert.
pub type CaptureSpec = (Arc<Capture>, f64, f64);

/// The raw recording's tap for the source thread (`recording.raw`), and with "on_alert" the
/// capture alerts extend: (capture, pre-alert s, post-alert s).
pub fn raw_tap(
    cfg: &DaemonConfig,
    files: &Shared,
    chans: &[ChannelInfo],
    meta: &BTreeMap<String, String>,
) -> (Option<RawTap>, Option<CaptureSpec>) {
    let rec = &cfg.recording;
    let raw_files = || RawFiles::new(files.clone(), rec, chans, meta.clone());
    match rec.raw {
        RawMode::Off => (None, None),
        RawMode::Always => (Some(RawTap::always(raw_files())), None),
        RawMode::OnAlert => {
            // The ring covers the pre-alert time plus how far the source can run ahead of the
            // judged windows (its ring, the windows in flight, slack).
            let ahead_s = cfg.window.ring_capacity_s
                + (cfg.workers.queue_windows + 2) as f64 * cfg.window.length_s
                + 30.0;
            let capture = Arc::new(Capture::default());
            let ring_ns = ((rec.pre_alert_s + ahead_s) * 1e9) as u64;
            let tap = RawTap::on_alert(raw_files(), capture.clone(), ring_ns);
            (
                Some(tap),
                Some((capture, rec.pre_alert_s, rec.post_alert_s)),
            )
        }
    }
}

/// What the source's first word fixes: channels, rate, window and hop, the analysed channels.
pub struct Shape {
    pub chans: Vec<ChannelInfo>,
    pub rate: f64,
    pub n: usize,
    pub hop: usize,
    pub analysed: Analysed,
    /// The analysed channels as the twin's outputs (`[depth]`), checked before any file.
    pub depth_outputs: Option<Vec<usize>>,
}

impl Shape {
    pub fn of(spec: &RunSpec, chans: Vec<ChannelInfo>, rate: f64) -> Result<Self> {
        let cfg = &spec.settings.config;
        let (n, hop) = cfg.window_samples(rate).map_err(anyhow::Error::msg)?;
        let analysed = Analysed::of(cfg, &chans)?;
        let depth_outputs = match &spec.depth_scenario {
            Some(sc) => Some(depth::twin_outputs(
                sc,
                &analysed.names,
                &analysed.integrate,
                rate,
            )?),
            None => None,
        };
        Ok(Self {
            chans,
            rate,
            n,
            hop,
            analysed,
            depth_outputs,
        })
    }
}

/// The tracker with the rig's baseline (loaded, or new).
pub fn tracker(spec: &RunSpec, analysed: &Analysed) -> Result<Tracker> {
    let cfg = &spec.settings.config;
    let baseline = load_baseline(&spec.baseline_path, cfg.tracker.band_rpm)?;
    let tracker = Tracker::new(cfg.tracker.clone(), baseline)
        .with_bearing(cfg.bearing.clone())
        .with_units(analysed.units.clone());
    tracing::info!(baseline = %spec.baseline_path.display(), "Baseline: {} learned band(s).", tracker.baseline.learned_bands());
    Ok(tracker)
}

/// The worker pool on one shared CEEMDAN plan, its table and outcomes, and the depth tables'
/// spec on the same plan (`[depth]`).
pub struct Workers {
    pub pool: Pool,
    pub table: WorkerTable,
    pub outcomes: mpsc::UnboundedReceiver<Outcome>,
    pub depth: Option<depth::TableSpec>,
}

pub fn workers(
    spec: &RunSpec,
    s: &Shape,
    n_workers: usize,
    threads: usize,
    shutdown: &Shutdown,
) -> Result<Workers> {
    let (settings, cfg) = (&spec.settings, &spec.settings.config);
    let stall = Duration::from_secs_f64(cfg.workers.stall_timeout_s);
    let table = WorkerTable::new(Supervisor::new(n_workers, stall));
    let (out_tx, outcomes) = mpsc::unbounded_channel();
    let plan = Arc::new(CeemdanPlan::new(s.n, settings.ceemdan(threads))?);
    let depth_spec = spec
        .depth_scenario
        .clone()
        .zip(s.depth_outputs.clone())
        .map(|(scenario, outputs)| depth::TableSpec {
            scenario,
            outputs,
            depths: cfg.depth.depths.clone(),
            plan: plan.clone(),
            ridge: cfg.analysis.ridge,
            n: s.n,
            analysis_key: format!("{:?}", settings.ceemdan(1)),
        });
    let a = &s.analysed;
    let pool = Pool::start(PoolSpec {
        rig: cfg.daemon.rig.clone(),
        workers: n_workers,
        plan,
        rate_hz: s.rate,
        ridge: cfg.analysis.ridge,
        channels: a.names.clone(),
        scalograms: cfg.analysis.scalograms,
        silent_rms: a
            .units
            .iter()
            .map(|(_, u)| cfg.tracker.floors(u).1)
            .collect(),
        integrate: a.integrate.clone(),
        integrate_highpass_hz: cfg.analysis.integrate_highpass_hz,
        bearing: cfg.bearing.clone(),
        table: table.clone(),
        shutdown: shutdown.clone(),
        tx: out_tx,
    })?;
    Ok(Workers {
        pool,
        table,
        outcomes,
        depth: depth_spec,
    })
}
