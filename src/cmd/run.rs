//! `rotorwatch run`: the daemon, and `rotorwatch check-config`.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::Args;
use rotorwatch::config::{DaemonConfig, Pace, SourceKind};
use rotorwatch::pipeline::storage::RunDir;
use rotorwatch::pipeline::{self, RunSpec, SourceSpec};
use rotorwatch::twin::scenario::Scenario;

/// The default scenario, compiled in so `rotorwatch run` works from any directory.
pub const DEFAULT_SCENARIO: &str = include_str!("../../config/scenarios/default.toml");

#[derive(Args, Debug)]
pub struct RunArgs {
    /// Daemon configuration (TOML, config/rotorwatch.toml documents every key).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Twin scenario: a file, a name in config/scenarios/, or "default" (embedded).
    #[arg(long)]
    pub scenario: Option<String>,
    /// Replay this raw MCAP recording instead of running the twin.
    #[arg(long, conflicts_with = "scenario")]
    pub replay: Option<PathBuf>,
    /// Pace of the twin or the replay.
    #[arg(long, value_enum)]
    pub pace: Option<Pace>,
    /// Run directory (default: a new one under daemon.out_dir).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Rig name (services rotorwatch/<rig>/window and /alert).
    #[arg(long)]
    pub rig: Option<String>,
    /// Analyse the live frames an acquisition process publishes on rotorwatch/<rig>/frames.
    #[arg(long, conflicts_with_all = ["scenario", "replay"])]
    pub live: bool,
    /// Replay in a loop until stopped.
    #[arg(long)]
    pub r#loop: bool,
    /// Baseline file (default: daemon.baseline_file, else <out_dir>/../baselines/<rig>.json).
    #[arg(long)]
    pub baseline: Option<PathBuf>,
}

#[derive(Args, Debug)]
pub struct CheckConfigArgs {
    pub file: PathBuf,
}

pub fn load_config(path: Option<&Path>) -> Result<DaemonConfig> {
    Ok(match path {
        Some(p) => DaemonConfig::load(p)?,
        None => DaemonConfig::default(),
    })
}

/// A scenario by file, by name under config/scenarios/, or the embedded default.
pub fn resolve_scenario(s: &str) -> Result<Scenario> {
    if s == "default" {
        return super::simulate::parse_scenario(DEFAULT_SCENARIO, "embedded default scenario");
    }
    let p = Path::new(s);
    if p.exists() {
        return super::simulate::load_scenario(p);
    }
    let named = Path::new("config/scenarios").join(format!("{s}.toml"));
    if named.exists() {
        return super::simulate::load_scenario(&named);
    }
    anyhow::bail!("scenario {s:?}: neither a file nor a name in config/scenarios/ (or \"default\")")
}

fn utc_stamp() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs()) as i64;
    let (days, rem) = (secs.div_euclid(86400), secs.rem_euclid(86400));
    let (y, m, d) = rotorwatch::recording::index::civil(days);
    format!(
        "{y:04}{m:02}{d:02}-{:02}{:02}{:02}",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}

pub fn run(a: RunArgs) -> Result<()> {
    let mut cfg = load_config(a.config.as_deref())?;
    if let Some(r) = &a.rig {
        cfg.daemon.rig = r.clone();
    }
    if let Some(p) = a.pace {
        cfg.source.pace = p;
    }
    if a.r#loop {
        cfg.source.loop_replay = true;
    }
    if let Some(r) = &a.replay {
        cfg.source.kind = SourceKind::Replay;
        cfg.source.replay = Some(r.clone());
    }
    if a.live {
        cfg.source.kind = SourceKind::Live;
    }
    if let Some(s) = &a.scenario {
        cfg.source.kind = SourceKind::Twin;
        cfg.source.scenario = s.clone();
    }
    let settings = cfg.validate(
        a.config
            .as_ref()
            .map_or("command line", |p| p.to_str().unwrap_or("config")),
    )?;
    let source = match cfg.source.kind {
        SourceKind::Twin => SourceSpec::Twin(Box::new(resolve_scenario(&cfg.source.scenario)?)),
        SourceKind::Replay => SourceSpec::Replay(
            cfg.source
                .replay
                .clone()
                .context("source.replay: a replay source needs a recording")?,
        ),
        SourceKind::Live => SourceSpec::Live,
    };
    let run_dir = match &a.out {
        Some(p) => RunDir::Exact(p.clone()),
        None => RunDir::Unique {
            parent: cfg.daemon.out_dir.clone(),
            stem: format!("{}-{}", utc_stamp(), cfg.daemon.rig),
        },
    };
    let baseline_path = a
        .baseline
        .clone()
        .or_else(|| cfg.daemon.baseline_file.clone())
        .unwrap_or_else(|| {
            cfg.daemon
                .out_dir
                .parent()
                .unwrap_or(Path::new("."))
                .join("baselines")
                .join(format!("{}.json", cfg.daemon.rig))
        });
    // Nothing the run writes may be the recording it replays: its run directory is new (an
    // --out that holds files is refused at start), so only the baseline can be.
    if let SourceSpec::Replay(input) = &source {
        if let (Ok(i), Ok(b)) = (
            std::fs::canonicalize(input),
            std::fs::canonicalize(&baseline_path),
        ) {
            anyhow::ensure!(
                i != b,
                "{}: the replayed recording is this run's baseline too; give another --baseline",
                input.display()
            );
        }
    }
    let what = match &source {
        SourceSpec::Twin(sc) => format!("twin scenario '{}' ({} s)", sc.name, sc.duration_s),
        SourceSpec::Replay(p) => format!("replay of {}", p.display()),
        SourceSpec::Live => format!(
            "live frames on {}",
            rotorwatch::ipc::frame_service_name(&cfg.daemon.rig)
        ),
    };
    let pace = if cfg.source.pace == Pace::Realtime {
        "realtime"
    } else {
        "max"
    };
    tracing::info!(rig = %cfg.daemon.rig, pace, run_dir = %run_dir.first().display(), baseline = %baseline_path.display(), "Starting: {what}.");
    let first = run_dir.first();
    // The rig's twin for crack depth: depth.scenario, else the source's own (validated).
    let depth_scenario = match (&cfg.depth, &source) {
        (d, _) if !d.enabled => None,
        (d, SourceSpec::Twin(sc)) if d.scenario.is_empty() => Some((**sc).clone()),
        (d, _) => Some(resolve_scenario(&d.scenario).context("depth.scenario")?),
    };
    let window_s = settings.config.window.length_s;
    let s = pipeline::run(RunSpec {
        settings,
        source,
        run_dir,
        baseline_path: baseline_path.clone(),
        depth_scenario,
    })
    .with_context(|| format!("run {}", first.display()))?;
    let run_dir = s.run_dir.clone();
    if s.windows_published == 0 && !s.stopped_by_signal {
        tracing::warn!(window_s = window_s, "No window was analysed: the source ended before a {window_s} s window (window.length_s) filled.");
        eprintln!("rotorwatch: no window was analysed: the source ended before a {window_s} s window (window.length_s) filled; use shorter windows for a recording this short");
    }
    println!(
        "rotorwatch: {} windows ({} analysed, {} failed, {} dropped), {} alerts ({} raised), {} learned speed band(s){}",
        s.windows_published,
        s.windows_done,
        s.windows_failed,
        s.windows_dropped,
        s.alerts,
        s.raised,
        s.learned_bands,
        if s.stopped_by_signal { ", stopped by signal" } else { "" }
    );
    let count = |k| rotorwatch::recording::index::files_of(&run_dir, k).map_or(0, |f| f.len());
    use rotorwatch::recording::index::FileKind;
    println!(
        "outputs: {} ({} results file(s), {} raw file(s), index.json, alerts.jsonl), baseline {}",
        run_dir.display(),
        count(FileKind::Results),
        count(FileKind::Raw),
        baseline_path.display()
    );
    println!("{:.1} s of data in {:.1} s", s.data_s, s.wall_s);
    Ok(())
}

pub fn check_config(a: CheckConfigArgs) -> Result<()> {
    let cfg = DaemonConfig::load(&a.file)?;
    if cfg.source.kind == SourceKind::Twin {
        resolve_scenario(&cfg.source.scenario)
            .with_context(|| format!("{}: source.scenario", a.file.display()))?;
    }
    println!("{}: OK", a.file.display());
    // The channels' units come from the source at start-up (`rotorwatch run` names each); what
    // each kind means for the crack rules:
    use rotorwatch::units::Quantity;
    println!("crack judgement by sensor kind (the run's first lines name each channel's):");
    for (kind, q) in [
        ("displacement (m)", Quantity::Displacement),
        (
            "velocity (m/s), acceleration (m/s^2, g)",
            Quantity::Acceleration,
        ),
    ] {
        println!("  {kind}: {}", rotorwatch::monitor::crack_judgement(q));
    }
    Ok(())
}
