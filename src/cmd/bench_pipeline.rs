//! `rotorwatch bench pipeline`: how many 8192 Hz channels the daemon keeps in real time.
//!
//! Runs the real daemon: one `rotorwatch run` process per rig of four displacement channels
//! (a replay at real-time pace of a recording made here from two twin runs: disk-2 x and y of
//! each), all four analysed (iCEEMDAN, I = 100, the daemon's default stop rule, 4 s windows every
//! 4 s, the default workers: one per core), rigs started a fraction of the hop apart so their
//! windows are staggered. Reports dropped and failed windows, the latency from a window's last
//! sample to its published result (median and p95 over every window of every rig) and the peak
//! RSS of each daemon and their sum.

use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use clap::Args;

#[derive(Args, Debug)]
pub struct PipelineBench {
    /// Channels in total (four per rig).
    #[arg(long, default_value_t = 8)]
    pub channels: usize,
    /// Windows per rig (after the first, which warms up and is not counted).
    #[arg(long, default_value_t = 8)]
    pub windows: usize,
    /// Ensemble size I.
    #[arg(long, default_value_t = 100)]
    pub ensemble: usize,
    /// Start all rigs together instead of staggered by hop / rigs.
    #[arg(long)]
    pub aligned: bool,
}

/// Disk-2 x and y of two twin runs (different seeds and speeds) as one four-channel recording.
fn four_channel_recording(path: &Path, secs: f64) -> Result<()> {
    use rotorwatch::recording::{RawWriter, SampleBlock, SpeedSample};
    use rotorwatch::source::{Frame, SampleSource};
    use rotorwatch::twin::scenario::Scenario;
    use rotorwatch::twin::sim::Simulator;
    let sims: Vec<Simulator> = [(2000.0, 11u64), (2000.0, 12)]
        .iter()
        .map(|&(rpm, seed)| {
            let mut sc = Scenario::default();
            sc.speed.rpm = rpm;
            sc.seed = seed;
            sc.duration_s = secs;
            Simulator::new(&sc)
        })
        .collect::<Result<_, _>>()?;
    let mut w = RawWriter::create(path)?;
    let names = ["a_x", "a_y", "b_x", "b_y"];
    let ids = names.iter().map(|n| w.add_samples(&format!("/{n}"), &std::collections::BTreeMap::from([("sensor".to_string(), n.to_string()), ("units".to_string(), "m".to_string())]))).collect::<Result<Vec<_>, _>>()?;
    let speed = w.add_speed("/speed")?;
    let (mut fa, mut fb) = (Frame::default(), Frame::default());
    let mut sims = sims.into_iter();
    let (mut a, mut b) = (sims.next().unwrap(), sims.next().unwrap());
    let mut seq = 0;
    while a.next_frame(&mut fa)? && b.next_frame(&mut fb)? {
        for (k, samples) in [&fa.samples[0], &fa.samples[1], &fb.samples[0], &fb.samples[1]].into_iter().enumerate() {
            w.write_block(ids[k], &SampleBlock { sequence: seq, first_sample_time_ns: fa.first_sample_time_ns, sample_rate_hz: fa.rate_hz, sensor: names[k].into(), location: String::new(), units: "m".into(), samples: samples.clone() })?;
        }
        w.write_speed(speed, seq, &SpeedSample { time_ns: fa.first_sample_time_ns, speed_rpm: fa.speed_rpm, keyphasor_times_ns: fa.keyphasor_ns.clone() })?;
        seq += 1;
    }
    w.finish()?;
    Ok(())
}

fn vm_hwm_mb(pid: u32) -> Option<f64> {
    let s = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let line = s.lines().find(|l| l.starts_with("VmHWM:"))?;
    line.split_whitespace().nth(1)?.parse::<f64>().ok().map(|kb| kb / 1024.0)
}

fn windows_of(results: &Path) -> Result<Vec<serde_json::Value>> {
    let data = std::fs::read(results).with_context(|| format!("{}", results.display()))?;
    let mut out = Vec::new();
    for m in mcap::MessageStream::new(&data)? {
        let m = m?;
        if m.channel.topic == "/windows" {
            out.push(serde_json::from_slice(&m.data)?);
        }
    }
    Ok(out)
}

pub fn run(b: PipelineBench) -> Result<()> {
    anyhow::ensure!(b.channels >= 4 && b.channels % 4 == 0, "--channels {}: a multiple of 4 (four per rig)", b.channels);
    anyhow::ensure!(b.windows >= 2, "--windows >= 2");
    let rigs = b.channels / 4;
    let dir = std::env::temp_dir().join(format!("rw_bench_pipeline_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir)?;
    let secs = 4.0 * (b.windows + 1) as f64;
    let recording = dir.join("four_channels.mcap");
    four_channel_recording(&recording, secs)?;
    let config = dir.join("bench_config.toml");
    std::fs::write(&config, format!("[daemon]\nwrite_raw = false\n[analysis]\nensemble = {}\nscalograms = true\n", b.ensemble))?;
    let exe = std::env::current_exe()?;
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    println!("bench pipeline: {} channels = {rigs} rig(s) x 4, 4 s windows every 4 s, I = {}, stop sd:0.1, {cores} worker(s) per rig on {cores} core(s), {} windows per rig, {}", b.channels, b.ensemble, b.windows, if b.aligned { "aligned" } else { "staggered" });
    let t0 = Instant::now();
    let mut children: Vec<(Child, f64)> = Vec::new();
    for r in 0..rigs {
        if r > 0 && !b.aligned {
            std::thread::sleep(Duration::from_secs_f64(4.0 / rigs as f64));
        }
        let out = dir.join(format!("rig{r}"));
        let child = Command::new(&exe)
            .args(["run", "--config", config.to_str().unwrap(), "--replay", recording.to_str().unwrap(), "--pace", "realtime", "--rig", &format!("bench{}r{r}", std::process::id() % 10000)])
            .args(["--out", out.to_str().unwrap(), "--baseline", dir.join(format!("b{r}.json")).to_str().unwrap()])
            .env("ROTORWATCH_LOG", "warn")
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()?;
        children.push((child, 0.0));
    }
    // Poll each daemon's peak RSS until it exits.
    loop {
        let mut running = 0;
        for (c, peak) in &mut children {
            if c.try_wait()?.is_none() {
                running += 1;
                if let Some(m) = vm_hwm_mb(c.id()) {
                    *peak = peak.max(m);
                }
            }
        }
        if running == 0 {
            break;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    let (mut lat, mut proc_s, mut dropped, mut failed, mut done) = (Vec::new(), Vec::new(), 0, 0, 0);
    for r in 0..rigs {
        let w = windows_of(&dir.join(format!("rig{r}/results.mcap")))?;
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
    }
    let pct = |v: &mut Vec<f64>, q: f64| {
        v.sort_by(f64::total_cmp);
        if v.is_empty() { f64::NAN } else { v[((v.len() - 1) as f64 * q).round() as usize] }
    };
    let peaks: Vec<f64> = children.iter().map(|c| c.1).collect();
    println!("windows: {done} analysed, {dropped} dropped, {failed} failed (of {} expected), wall {:.1} s", rigs * (b.windows + 1), t0.elapsed().as_secs_f64());
    println!("latency last sample -> result: p50 {:.3} s, p95 {:.3} s, max {:.3} s", pct(&mut lat.clone(), 0.5), pct(&mut lat.clone(), 0.95), pct(&mut lat, 1.0));
    println!("processing per channel and window: p50 {:.3} s, p95 {:.3} s", pct(&mut proc_s.clone(), 0.5), pct(&mut proc_s, 0.95));
    println!("peak RSS per daemon: {:?} MB, sum {:.0} MB", peaks.iter().map(|p| p.round()).collect::<Vec<_>>(), peaks.iter().sum::<f64>());
    let realtime = dropped == 0 && failed == 0 && done == rigs * (b.windows + 1);
    println!("{} channels {} in real time", b.channels, if realtime { "sustained" } else { "NOT sustained" });
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}
