//! `rotorwatch bench pipeline`: how many 8192 Hz channels one daemon keeps live in real time.
//!
//! Runs the real processes: one `rotorwatch run --live` daemon and one `rotorwatch feed`
//! publishing a recording made here from twin runs (disk-2 x and y of each, different seeds) at
//! real-time pace, all channels analysed (iCEEMDAN, I = 100, the daemon's default stop rule, 4 s
//! windows every 4 s, the default workers: one per core). A live source cannot wait, so a daemon
//! that falls behind shows it as overruns and dropped windows. Reports those, the latency from a
//! window's publication to its judged result (median and p95, first window excluded as warm-up)
//! and the daemon's peak RSS.

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use clap::Args;

#[derive(Args, Debug)]
pub struct PipelineBench {
    /// Displacement channels of the one daemon (1..=32).
    #[arg(value_parser = super::InRange(1usize, 32), long, default_value_t = 8)]
    pub channels: usize,
    /// Windows per rig (after the first, which warms up and is not counted).
    #[arg(value_parser = super::InRange(1usize, 10_000), long, default_value_t = 8)]
    pub windows: usize,
    /// Ensemble size I.
    #[arg(value_parser = super::InRange(2usize, 1000), long, default_value_t = 100)]
    pub ensemble: usize,
    /// The daemon's members in antithetic noise pairs (`analysis.antithetic`).
    #[arg(long)]
    pub antithetic: bool,
}

/// `channels` displacement channels at 2000 rpm: disk-2 x and y of twin runs with seeds 11, 12, ...
fn recording(path: &Path, channels: usize, secs: f64) -> Result<()> {
    use rotorwatch::recording::{RawWriter, SampleBlock, SpeedSample};
    use rotorwatch::source::{Frame, SampleSource};
    use rotorwatch::twin::scenario::Scenario;
    use rotorwatch::twin::sim::Simulator;
    let mut sims: Vec<Simulator> = (0..channels.div_ceil(2))
        .map(|k| {
            let mut sc = Scenario::default();
            sc.speed.rpm = 2000.0;
            sc.seed = 11 + k as u64;
            sc.duration_s = secs;
            Simulator::new(&sc)
        })
        .collect::<Result<_, _>>()?;
    let mut w = RawWriter::create(path)?;
    let names: Vec<String> = (0..channels)
        .map(|c| format!("r{}_{}", c / 2, if c % 2 == 0 { "x" } else { "y" }))
        .collect();
    let ids = names
        .iter()
        .map(|n| {
            w.add_samples(
                &format!("/{n}"),
                &std::collections::BTreeMap::from([
                    ("sensor".to_string(), n.clone()),
                    ("units".to_string(), "m".to_string()),
                ]),
            )
        })
        .collect::<Result<Vec<_>, _>>()?;
    let speed = w.add_speed("/speed")?;
    let mut frames = vec![Frame::default(); sims.len()];
    let mut seq = 0;
    'outer: loop {
        for (s, f) in sims.iter_mut().zip(frames.iter_mut()) {
            if !s.next_frame(f)? {
                break 'outer;
            }
        }
        for (c, name) in names.iter().enumerate() {
            let f = &frames[c / 2];
            w.write_block(
                ids[c],
                &SampleBlock {
                    sequence: seq,
                    first_sample_time_ns: f.first_sample_time_ns,
                    sample_rate_hz: f.rate_hz,
                    sensor: name.clone(),
                    location: String::new(),
                    units: "m".into(),
                    samples: f.samples[c % 2].clone(),
                },
            )?;
        }
        let f = &frames[0];
        w.write_speed(
            speed,
            seq,
            &SpeedSample {
                time_ns: f.first_sample_time_ns,
                speed_rpm: f.speed_rpm,
                keyphasor_times_ns: f.keyphasor_ns.clone(),
            },
        )?;
        seq += 1;
    }
    w.finish()?;
    Ok(())
}

/// A `/proc/<pid>/status` memory line (`VmHWM:`, `VmRSS:`), MB.
pub fn status_mb(pid: u32, key: &str) -> Option<f64> {
    let s = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let line = s.lines().find(|l| l.starts_with(key))?;
    line.split_whitespace()
        .nth(1)?
        .parse::<f64>()
        .ok()
        .map(|kb| kb / 1024.0)
}

/// The JSON messages of `topic` in a results file.
fn records_of(results: &Path, topic: &str) -> Result<Vec<serde_json::Value>> {
    let data = std::fs::read(results).with_context(|| format!("{}", results.display()))?;
    let mut out = Vec::new();
    for m in mcap::MessageStream::new(&data)? {
        let m = m?;
        if m.channel.topic == topic {
            out.push(serde_json::from_slice(&m.data)?);
        }
    }
    Ok(out)
}

pub fn run(b: PipelineBench) -> Result<()> {
    anyhow::ensure!(
        (1..=rotorwatch::ipc::MAX_CHANNELS).contains(&b.channels),
        "--channels {}: 1..={}",
        b.channels,
        rotorwatch::ipc::MAX_CHANNELS
    );
    anyhow::ensure!(b.windows >= 2, "--windows >= 2");
    let dir = std::env::temp_dir().join(format!("rw_bench_pipeline_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir)?;
    let secs = 4.0 * (b.windows + 1) as f64;
    let rec = dir.join("channels.mcap");
    recording(&rec, b.channels, secs)?;
    let config = dir.join("bench_config.toml");
    std::fs::write(&config, format!("[recording]\nraw = \"off\"\n[source]\nkind = \"live\"\nlive_timeout_s = 30.0\n[analysis]\nensemble = {}\nantithetic = {}\nscalograms = true\n", b.ensemble, b.antithetic))?;
    let exe = std::env::current_exe()?;
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let rig = format!("bench{}", std::process::id() % 100000);
    println!("bench pipeline: {} channels in one daemon, live frames at real time from `rotorwatch feed`, 4 s windows every 4 s, I = {}{}, stop sd:0.1, {cores} worker(s) on {cores} core(s), {} windows", b.channels, b.ensemble, if b.antithetic { " in antithetic pairs" } else { "" }, b.windows + 1);
    let t0 = Instant::now();
    let out = dir.join("run");
    let mut daemon = Command::new(&exe)
        .args([
            "run",
            "--config",
            config.to_str().unwrap(),
            "--rig",
            &rig,
            "--out",
            out.to_str().unwrap(),
            "--baseline",
            dir.join("b.json").to_str().unwrap(),
        ])
        .env("ROTORWATCH_LOG", "warn")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()?;
    let mut feed = Command::new(&exe)
        .args([
            "feed",
            rec.to_str().unwrap(),
            "--rig",
            &rig,
            "--pace",
            "realtime",
            "--wait-s",
            "60",
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()?;
    let mut peak = 0.0f64;
    let mut fed_at = None;
    // Poll the daemon's peak RSS; stop it a few seconds after the feeder is done (its last
    // windows drain on SIGTERM).
    while daemon.try_wait()?.is_none() {
        if let Some(m) = status_mb(daemon.id(), "VmHWM:") {
            peak = peak.max(m);
        }
        if fed_at.is_none() && feed.try_wait()?.is_some() {
            fed_at = Some(Instant::now());
        }
        if fed_at.is_some_and(|t| t.elapsed() > Duration::from_secs(3)) {
            let _ = Command::new("kill")
                .args(["-TERM", &daemon.id().to_string()])
                .status();
            fed_at = Some(Instant::now() + Duration::from_secs(3600));
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    let _ = feed.wait();
    let (mut w, mut counters) = (Vec::new(), Vec::new());
    for results in rotorwatch::recording::index::files_of(
        &out,
        rotorwatch::recording::index::FileKind::Results,
    )? {
        w.extend(records_of(&results, "/windows")?);
        counters.extend(records_of(&results, "/counters")?);
    }
    let (mut lat, mut proc_s, mut dropped, mut failed, mut done) =
        (Vec::new(), Vec::new(), 0, 0, 0);
    for (k, x) in w.iter().enumerate() {
        match x["status"].as_str() {
            Some("done") => {
                done += 1;
                if k > 0 {
                    lat.push(x["latency_s"].as_f64().unwrap_or(f64::NAN));
                    proc_s.push(x["processing_s"].as_f64().unwrap_or(f64::NAN));
                }
            }
            Some("dropped") => dropped += 1,
            _ => failed += 1,
        }
    }
    let overruns = counters
        .last()
        .and_then(|c| c["source_overrun_frames"].as_u64())
        .unwrap_or(0);
    let pct = rotorwatch::dsp::stats::percentile;
    println!("windows: {done} analysed, {dropped} dropped, {failed} failed (of {} expected); source overruns {overruns} frames; wall {:.1} s", b.windows + 1, t0.elapsed().as_secs_f64());
    println!(
        "latency publication -> result: p50 {:.3} s, p95 {:.3} s, max {:.3} s",
        pct(&lat, 0.5),
        pct(&lat, 0.95),
        pct(&lat, 1.0)
    );
    println!(
        "processing per work unit (one channel of one window): p50 {:.3} s, p95 {:.3} s",
        pct(&proc_s, 0.5),
        pct(&proc_s, 0.95)
    );
    println!("peak RSS of the daemon: {peak:.0} MB");
    // A short run can drop nothing while falling behind (the queue absorbs it): real time also
    // needs every window judged before the next one is complete, so latency cannot grow.
    let hop_s = 4.0;
    let work_s = b.channels as f64 * pct(&proc_s, 0.5) / cores as f64;
    println!("work per window: {} channels x {:.3} s / {cores} worker(s) = {work_s:.2} s of the {hop_s} s hop", b.channels, pct(&proc_s, 0.5));
    let keeps_up = pct(&lat, 1.0) < hop_s;
    let realtime =
        dropped == 0 && failed == 0 && overruns == 0 && done == b.windows + 1 && keeps_up;
    println!(
        "{} channels {} live in real time by one daemon{}",
        b.channels,
        if realtime {
            "sustained"
        } else {
            "NOT sustained"
        },
        if keeps_up {
            ""
        } else {
            " (a window's result came after the next window: the queue grows)"
        }
    );
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}
