//! `rotorwatch bench soak`: the daemon run for many simulated hours (the twin, default
//! interference, a crack grown at 60 % of the run so that samples after it judge its effect),
//! sampled every simulated quarter hour: resident memory, open file descriptors, the daemon's
//! shared memory, files and bytes on disk. Each must stay within
//! its bound (memory and descriptors flat after the first hour, raw data under its budget);
//! the command exits non-zero when one does not.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use clap::Args;
use rotorwatch::config::Pace;
use rotorwatch::recording::index::{FileKind, RunIndex};

#[derive(Args, Debug)]
pub struct SoakBench {
    /// Simulated hours.
    #[arg(long, default_value_t = 24, value_parser = super::InRange(1u64, 24 * 366))]
    pub hours: u64,
    /// "max" (as fast as the workers go) or "realtime".
    #[arg(long, value_enum, default_value = "max")]
    pub pace: Pace,
    /// CEEMDAN ensemble size of the soak's analysis (the pipeline, files and memory are what
    /// is soaked; with 8 an hour of data takes about 5 min on two cores, bound by the twin).
    #[arg(long, default_value_t = 8, value_parser = super::InRange(2u64, 1000))]
    pub ensemble: u64,
    /// Raw bytes kept (recording.raw_max_bytes): the budget retention holds the disk to.
    #[arg(long, default_value_t = 2 << 30, value_parser = super::InRange(1u64 << 20, 1 << 50))]
    pub raw_max_bytes: u64,
    /// Keep the soak's directory here (default: a temporary one, removed at the end).
    #[arg(long)]
    pub dir: Option<PathBuf>,
}

/// One sample of the daemon's resources.
#[derive(Debug, Clone, serde::Serialize)]
struct Sample {
    hour: f64,
    wall_s: f64,
    rss_mb: f64,
    fds: usize,
    shm_mb: f64,
    files: usize,
    disk_mb: f64,
    raw_mb: f64,
}

fn rss_mb(pid: u32) -> f64 {
    std::fs::read_to_string(format!("/proc/{pid}/status"))
        .ok()
        .and_then(|s| {
            s.lines().find_map(|l| {
                l.strip_prefix("VmRSS:")
                    .and_then(|v| v.split_whitespace().next()?.parse::<f64>().ok())
            })
        })
        .map_or(0.0, |kb| kb / 1024.0)
}

fn fds(pid: u32) -> usize {
    std::fs::read_dir(format!("/proc/{pid}/fd")).map_or(0, |d| d.count())
}

/// Shared memory the daemon maps from /dev/shm (its iceoryx2 segments), MB: its own, whatever
/// other processes on the host put there.
fn shm_mb(pid: u32) -> f64 {
    let maps = std::fs::read_to_string(format!("/proc/{pid}/maps")).unwrap_or_default();
    let bytes: u64 = maps
        .lines()
        .filter(|l| {
            l.split_whitespace()
                .nth(5)
                .is_some_and(|p| p.starts_with("/dev/shm/"))
        })
        .filter_map(|l| {
            let (a, b) = l.split_whitespace().next()?.split_once('-')?;
            Some(u64::from_str_radix(b, 16).ok()? - u64::from_str_radix(a, 16).ok()?)
        })
        .sum();
    bytes as f64 / 1e6
}

/// (files, bytes, raw bytes) under `dir`, recursively.
fn disk(dir: &Path) -> (usize, u64, u64) {
    let (mut n, mut b, mut raw) = (0, 0, 0);
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d)
            .into_iter()
            .flatten()
            .filter_map(|e| e.ok())
        {
            let Ok(m) = e.metadata() else { continue };
            if m.is_dir() {
                stack.push(e.path());
            } else {
                n += 1;
                b += m.len();
                if e.file_name().to_string_lossy().starts_with("raw-") {
                    raw += m.len();
                }
            }
        }
    }
    (n, b, raw)
}

pub fn run(s: SoakBench) -> Result<()> {
    let (dir, temporary) = match &s.dir {
        Some(d) => (d.clone(), false),
        None => (
            std::env::temp_dir().join(format!("rw_soak_{}", std::process::id())),
            true,
        ),
    };
    std::fs::create_dir_all(&dir).with_context(|| format!("{}: cannot create", dir.display()))?;
    let secs = s.hours as f64 * 3600.0;
    let scenario = dir.join("soak.toml");
    // The default scenario's rotor and interference, run for the soak's length, crack late.
    std::fs::write(&scenario, format!("name = \"soak\"\nseed = 11\nduration_s = {secs}\n[speed]\nrpm = 2000.0\n[crack]\ngrowth = [[{}, 0.0], [{}, 0.4]]\n", 0.6 * secs, 0.6 * secs + 60.0))?;
    let config = dir.join("soak_config.toml");
    std::fs::write(&config, format!("[analysis]\nensemble = {}\n[recording]\nraw_rotate_s = 900.0\nraw_max_bytes = {}\nmin_free_bytes = 0\n", s.ensemble, s.raw_max_bytes))?;
    let run_dir = dir.join("runs/soak");
    let pace = if s.pace == Pace::Max {
        "max"
    } else {
        "realtime"
    };
    let exe = std::env::current_exe()?;
    let mut child = Command::new(exe)
        .args([
            "run",
            "--config",
            config.to_str().unwrap_or_default(),
            "--scenario",
            scenario.to_str().unwrap_or_default(),
            "--pace",
            pace,
            "--rig",
            &format!("soak{}", std::process::id() % 100000),
        ])
        .args([
            "--out",
            run_dir.to_str().unwrap_or_default(),
            "--baseline",
            dir.join("baseline.json").to_str().unwrap_or_default(),
        ])
        .env("ROTORWATCH_LOG", "warn")
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(dir.join("daemon.log"))?)
        .spawn()
        .context("starting the daemon")?;
    let pid = child.id();
    let t0 = Instant::now();
    println!("soak: {} simulated hour(s) at pace {pace}, ensemble {}, raw budget {} MB; daemon pid {pid}, log {}", s.hours, s.ensemble, s.raw_max_bytes / 1_000_000, dir.join("daemon.log").display());
    println!(
        "{:>5} {:>9} {:>8} {:>5} {:>8} {:>6} {:>9} {:>8}",
        "hour", "wall_s", "rss_MB", "fds", "shm_MB", "files", "disk_MB", "raw_MB"
    );
    let mut samples: Vec<Sample> = Vec::new();
    let sample = |hour: f64| {
        let (files, bytes, raw) = disk(&dir.join("runs"));
        Sample {
            hour,
            wall_s: t0.elapsed().as_secs_f64(),
            rss_mb: rss_mb(pid),
            fds: fds(pid),
            shm_mb: shm_mb(pid),
            files,
            disk_mb: bytes as f64 / 1e6,
            raw_mb: raw as f64 / 1e6,
        }
    };
    // A simulated quarter hour has passed when the next raw file (one per quarter) is opened.
    let status = loop {
        if let Some(st) = child.try_wait()? {
            break st;
        }
        let begun = RunIndex::load(&run_dir).map_or(0, |ix| {
            ix.files.iter().filter(|f| f.kind == FileKind::Raw).count()
        });
        while samples.len() < begun.saturating_sub(1) {
            let x = sample((samples.len() + 1) as f64 * 0.25);
            println!(
                "{:>5.2} {:>9.0} {:>8.1} {:>5} {:>8.1} {:>6} {:>9.1} {:>8.1}",
                x.hour, x.wall_s, x.rss_mb, x.fds, x.shm_mb, x.files, x.disk_mb, x.raw_mb
            );
            samples.push(x);
        }
        std::thread::sleep(Duration::from_millis(500));
    };
    let end = disk(&dir.join("runs"));
    if !status.success() {
        bail!(
            "the daemon failed ({status}); see {}",
            dir.join("daemon.log").display()
        );
    }
    let alerts = std::fs::read_to_string(run_dir.join("alerts.jsonl")).unwrap_or_default();
    let raised = alerts
        .lines()
        .filter(|l| l.contains("\"kind\":\"raised\""))
        .count();
    println!("done: {:.0} s wall for {} simulated hour(s) ({:.0}x real time), {} raised alert(s), {} file(s), {:.1} MB on disk", t0.elapsed().as_secs_f64(), s.hours, secs / t0.elapsed().as_secs_f64(), raised, end.0, end.1 as f64 / 1e6);
    let mut bad = Vec::new();
    // Memory is judged from hour 1 on (the first hour fills the plan, rings and baseline).
    let first = samples.iter().find(|x| x.hour >= 1.0).or(samples.first());
    if samples.len() < 2 {
        bad.push(format!(
            "only {} sample(s): the soak ended before its resources could be compared",
            samples.len()
        ));
    }
    if let (Some(first), Some(last)) = (first, samples.last()) {
        if last.rss_mb > 1.05 * first.rss_mb {
            bad.push(format!(
                "RSS grew from {:.1} MB (hour {}) to {:.1} MB (hour {}), more than 5 %",
                first.rss_mb, first.hour, last.rss_mb, last.hour
            ));
        }
        let (fmin, fmax) = samples
            .iter()
            .fold((usize::MAX, 0), |(a, b), x| (a.min(x.fds), b.max(x.fds)));
        if fmax > fmin + 2 {
            bad.push(format!("open files went from {fmin} to {fmax}"));
        }
        if last.shm_mb > first.shm_mb * 1.01 + 1.0 {
            bad.push(format!(
                "/dev/shm use grew from {:.1} MB to {:.1} MB",
                first.shm_mb, last.shm_mb
            ));
        }
    }
    // Raw data under its budget (plus the hour being written, which is never deleted).
    let hour_mb = samples
        .iter()
        .map(|x| x.raw_mb)
        .fold(0.0, f64::max)
        .min(s.raw_max_bytes as f64 / 1e6);
    if let Some(x) = samples
        .iter()
        .find(|x| x.raw_mb > s.raw_max_bytes as f64 / 1e6 + hour_mb)
    {
        bad.push(format!(
            "raw data {:.1} MB at hour {} over the {} MB budget",
            x.raw_mb,
            x.hour,
            s.raw_max_bytes / 1_000_000
        ));
    }
    if raised == 0 {
        bad.push("the late crack raised no alert".into());
    }
    std::fs::write(
        dir.join("soak.json"),
        serde_json::to_string_pretty(&samples)?,
    )?;
    if temporary && bad.is_empty() {
        let _ = std::fs::remove_dir_all(&dir);
    }
    if !bad.is_empty() {
        bail!("soak out of bounds: {}", bad.join("; "));
    }
    if let (Some(f), Some(l)) = (first, samples.last()) {
        println!("RSS {:.1} MB at hour {:.2}, {:.1} MB at hour {:.2} ({:+.1} %); open files {}..{}; /dev/shm {:.1} -> {:.1} MB", f.rss_mb, f.hour, l.rss_mb, l.hour, 100.0 * (l.rss_mb / f.rss_mb - 1.0), samples.iter().map(|x| x.fds).min().unwrap_or(0), samples.iter().map(|x| x.fds).max().unwrap_or(0), f.shm_mb, l.shm_mb);
    }
    println!("within bounds: RSS within 5 % of hour 1, open files and /dev/shm flat, raw data under its budget");
    Ok(())
}
