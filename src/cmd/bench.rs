//! `rotorwatch bench ...`: speed on distinct synthetic windows, plan built once, medians
//! printed with the stop rule that produced them, and the quality checks of the same schedule.

use std::time::Instant;

use anyhow::Result;
use clap::{Args, Subcommand};
use rotorwatch::dsp::ceemdan::{CeemdanConfig, CeemdanPlan, CeemdanWorkspace, Formulation};
use rotorwatch::dsp::emd::{SiftConfig, StopRule};
use rotorwatch::dsp::select::{imfs_peaking_in, sum_of};
use rotorwatch::dsp::stats::{median, tone_amplitude};
use rotorwatch::dsp::synth::{rotor_window, RotorWindowSpec};
use serde_json::json;

#[derive(Subcommand, Debug)]
pub enum BenchCommand {
    /// CEEMDAN per-window time on distinct rotor-like windows, per stop rule and thread count.
    Ceemdan(CeemdanBench),
    /// CWT magnitudes per window (plan built once, distinct windows), with and without padding.
    Cwt(CwtBench),
    /// Write and then stream back a raw MCAP recording (default 1 hour, 4 channels, 8192 Hz).
    Recording(RecordingBench),
    /// The twin simulator: 4 s of output with the breathing crack after the run-in, one core.
    Twin(TwinBench),
    /// The daemon end to end: channels sustained in real time, latency, peak RSS.
    Pipeline(super::bench_pipeline::PipelineBench),
    /// N daemons publishing over Zenoh on loopback to one `rotorwatch fleet`: what arrives,
    /// latency, messages per second, the fleet's memory.
    Fleet(super::bench_fleet::FleetBench),
    /// One sift's kernels (extrema, knots, spline pair, whole sift) by extrema density.
    Sift(super::bench_sift::SiftBench),
    /// The daemon for many simulated hours: RSS, open files, /dev/shm, files and bytes on disk
    /// after each hour, each checked against its bound.
    Soak(super::bench_soak::SoakBench),
}

#[derive(Args, Debug)]
pub struct TwinBench {
    /// Repeats per case (the median is printed).
    #[arg(value_parser = super::InRange(1usize, 1000), long, default_value_t = 5)]
    pub repeats: usize,
    /// Output seconds per run.
    #[arg(value_parser = super::InRange(0.1, 3600.0), long, default_value_t = 4.0)]
    pub seconds: f64,
}

fn twin_bench(a: TwinBench) -> Result<()> {
    use rotorwatch::twin::scenario::{Breathing, Scenario};
    use rotorwatch::twin::sim::Simulator;
    anyhow::ensure!(
        a.repeats >= 1 && a.seconds > 0.0,
        "--repeats >= 1 and --seconds > 0"
    );
    let cases: Vec<(&str, Scenario)> = {
        let base = |depth: f64, inter: bool, breathing: Breathing| {
            let mut sc = Scenario::default();
            sc.speed.rpm = 2000.0;
            sc.crack.depth_ratio = depth;
            sc.crack.breathing = breathing;
            sc.interference.enabled = inter;
            sc.duration_s = a.seconds;
            sc
        };
        vec![
            ("healthy, no interference", base(0.0, false, Breathing::Ccl)),
            (
                "40 % crack, response-dependent breathing",
                base(0.4, false, Breathing::Ccl),
            ),
            (
                "40 % crack, breathing + interference",
                base(0.4, true, Breathing::Ccl),
            ),
            (
                "40 % crack, Mayes breathing + interference",
                base(0.4, true, Breathing::Mayes),
            ),
        ]
    };
    println!("twin simulator, {} s of output at 8192 Hz (1 step per sample), 2000 rpm, one thread, median of {}", a.seconds, a.repeats);
    println!(
        "{:<44} {:>12} {:>12} {:>10}",
        "case", "set-up+run-in", "output", "x real time"
    );
    for (name, sc) in cases {
        let (mut setup, mut out) = (Vec::new(), Vec::new());
        for _ in 0..a.repeats {
            let t0 = Instant::now();
            let mut sim = Simulator::new(&sc)?;
            setup.push(t0.elapsed().as_secs_f64());
            let t1 = Instant::now();
            let mut acc = 0.0;
            while sim.remaining() > 0 {
                acc += sim.next_sample().0[0];
            }
            out.push(t1.elapsed().as_secs_f64());
            std::hint::black_box(acc);
        }
        let (s, o) = (median(&mut setup), median(&mut out));
        println!(
            "{:<44} {:>11.3}s {:>11.3}s {:>10.1}",
            name,
            s,
            o,
            a.seconds / o
        );
    }
    Ok(())
}

#[derive(Args, Debug)]
pub struct RecordingBench {
    #[arg(value_parser = super::InRange(0.1, 1440.0), long, default_value_t = 60.0)]
    pub minutes: f64,
    #[arg(value_parser = super::InRange(1usize, 32), long, default_value_t = 4)]
    pub channels: usize,
    #[arg(value_parser = super::InRange(256.0, 1e6), long, default_value_t = 8192.0)]
    pub rate: f64,
    /// Folder for the temporary file (removed afterwards).
    #[arg(long)]
    pub dir: Option<std::path::PathBuf>,
    /// Write to this file and keep it, writing only (no read-back).
    #[arg(long)]
    pub keep: Option<std::path::PathBuf>,
}

#[derive(Args, Debug)]
pub struct CwtBench {
    #[arg(value_parser = super::InRange(1usize, 10_000), long, default_value_t = 20)]
    pub windows: usize,
    #[arg(value_parser = super::InRange(64usize, 1 << 22), long, default_value_t = 32768)]
    pub len: usize,
    #[arg(value_parser = super::InRange(1usize, 4096), long, default_value_t = 256)]
    pub nfreq: usize,
    #[arg(value_parser = super::InRange(0.001, 1e6), long, default_value_t = 5.0)]
    pub fmin: f64,
    #[arg(value_parser = super::InRange(0.001, 1e6), long, default_value_t = 2000.0)]
    pub fmax: f64,
    #[arg(long)]
    pub json: bool,
}

#[derive(Args, Debug)]
pub struct CeemdanBench {
    /// Distinct windows timed per configuration (different noise each).
    #[arg(value_parser = super::InRange(1usize, 10_000), long, default_value_t = 5)]
    pub windows: usize,
    /// Comma-separated stop rules.
    #[arg(
        long,
        default_value = "rilling,sd:0.1,snumber:4",
        value_delimiter = ','
    )]
    pub rules: Vec<StopRule>,
    /// Comma-separated thread counts.
    #[arg(value_parser = super::InRange(1usize, 256), long, default_value = "1,2", value_delimiter = ',')]
    pub threads: Vec<usize>,
    #[arg(value_parser = super::InRange(2usize, 1000), long, default_value_t = 100)]
    pub ensemble: usize,
    #[arg(value_parser = super::InRange(0.001, 10.0), long, default_value_t = 0.2)]
    pub noise: f64,
    #[arg(value_parser = super::InRange(64usize, 1 << 22), long, default_value_t = 32768)]
    pub len: usize,
    #[arg(value_parser = super::InRange(1u32, 10_000), long, default_value_t = 50)]
    pub max_sifts: u32,
    /// Members in antithetic noise pairs (half the realisations; the ensemble must be even).
    #[arg(long)]
    pub antithetic: bool,
    /// iceemdan or ceemdan.
    #[arg(long, default_value = "iceemdan", value_parser = ["iceemdan", "ceemdan"])]
    pub method: String,
    #[arg(long)]
    pub json: bool,
}

pub fn run(b: BenchCommand) -> Result<()> {
    match b {
        BenchCommand::Ceemdan(c) => ceemdan(c),
        BenchCommand::Cwt(c) => cwt(c),
        BenchCommand::Recording(r) => recording(r),
        BenchCommand::Twin(t) => twin_bench(t),
        BenchCommand::Pipeline(p) => super::bench_pipeline::run(p),
        BenchCommand::Fleet(f) => super::bench_fleet::run(f),
        BenchCommand::Sift(s) => super::bench_sift::run(s),
        BenchCommand::Soak(s) => super::bench_soak::run(s),
    }
}

/// Peak resident set since the last reset, in MB (Linux; `None` elsewhere).
fn peak_rss_mb() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmHWM:"))?;
    line.split_whitespace()
        .nth(1)?
        .parse::<f64>()
        .ok()
        .map(|kb| kb / 1024.0)
}

/// Reset the peak-RSS counter so each configuration is measured on its own (Linux).
fn reset_peak_rss() {
    let _ = std::fs::write("/proc/self/clear_refs", "5");
}

fn cwt(c: CwtBench) -> Result<()> {
    use rotorwatch::dsp::cwt::{frequency_grid, CwtPlan, CwtScratch, Morlet, Padding};
    use rustfft::num_complex::Complex;
    use rustfft::FftPlanner;
    let spec = RotorWindowSpec {
        len: c.len,
        ..Default::default()
    };
    let windows: Vec<Vec<f64>> = (0..c.windows.max(1))
        .map(|k| rotor_window(&spec, 2000 + k as u64).signal)
        .collect();
    let freqs = frequency_grid(c.fmin, c.fmax, c.nfreq, true);
    let mut planner = FftPlanner::<f32>::new();
    let mut out = vec![0.0f32; c.nfreq * c.len];
    let mut rows = Vec::new();
    // The floor: one inverse FFT per row of the unpadded length, nothing else.
    let ifft = planner.plan_fft_inverse(c.len);
    let mut buf = vec![Complex::new(0.0f32, 0.0); c.len];
    let mut scratch = vec![Complex::new(0.0f32, 0.0); ifft.get_inplace_scratch_len()];
    let mut floor = Vec::new();
    for _ in 0..windows.len() {
        let t = Instant::now();
        for _ in 0..c.nfreq {
            ifft.process_with_scratch(&mut buf, &mut scratch);
        }
        floor.push(t.elapsed().as_secs_f64());
    }
    let floor_ms = median(&mut floor) * 1e3;
    for (name, pad) in [("none", Padding::None), ("reflect", Padding::Reflect)] {
        let t0 = Instant::now();
        let plan = CwtPlan::<f32>::new(
            c.len,
            spec.rate_hz,
            &freqs,
            Morlet::default(),
            pad,
            &mut planner,
        )?;
        let plan_ms = t0.elapsed().as_secs_f64() * 1e3;
        let mut s = CwtScratch::default();
        plan.magnitudes(&windows[0], &mut out, &mut s); // warm the scratch and the output
        let mut times = Vec::new();
        for w in &windows {
            let t = Instant::now();
            plan.magnitudes(w, &mut out, &mut s);
            times.push(t.elapsed().as_secs_f64());
        }
        let med_ms = median(&mut times) * 1e3;
        rows.push(json!({"pad": name, "fft_len": plan.fft_len(), "plan_ms": plan_ms, "median_ms": med_ms, "ratio_to_ifft_floor": med_ms / floor_ms, "times_ms": times.iter().map(|t| t * 1e3).collect::<Vec<_>>()}));
    }
    // The daemon's per-window CWT work besides the ridges, at 2000 rpm (48 rows 8.3-200 Hz):
    // the raw and rotor-band spectra and the 48 x 256 scalogram thumbnail, as it was (three
    // passes and a [48, n] matrix) and as it is (two passes, the band's in one).
    let grid = frequency_grid(8.33, 200.0, 48, true);
    let plan = CwtPlan::<f32>::new(
        c.len,
        spec.rate_hz,
        &grid,
        Morlet::default(),
        Padding::Reflect,
        &mut planner,
    )?;
    let mut s = CwtScratch::default();
    let (mut three, mut two, mut env) = (Vec::new(), Vec::new(), Vec::new());
    let (mut means, mut thumb) = (Vec::new(), Vec::new());
    for w in &windows {
        let t = Instant::now();
        let raw = plan.row_mean_abs(w, &mut s);
        let band = plan.row_mean_abs(w, &mut s);
        let mut m = vec![0.0f32; grid.len() * c.len];
        plan.magnitudes(w, &mut m, &mut s);
        let th = rotorwatch::plot::downsample_rows(&m, grid.len(), c.len, 256);
        three.push(t.elapsed().as_secs_f64());
        std::hint::black_box((raw, band, th));
        let t = Instant::now();
        let raw = plan.row_mean_abs(w, &mut s);
        plan.mean_abs_and_thumbnail(w, 256, &mut means, &mut thumb, &mut s);
        two.push(t.elapsed().as_secs_f64());
        std::hint::black_box((raw, &means, &thumb));
        let t = Instant::now();
        let mut raw = Vec::new();
        plan.envelope_means_and_thumbnail(w, 0, &mut raw, &mut thumb, &mut s);
        plan.envelope_means_and_thumbnail(w, 256, &mut means, &mut thumb, &mut s);
        env.push(t.elapsed().as_secs_f64());
        std::hint::black_box((raw, &means, &thumb));
    }
    let (three_ms, two_ms, env_ms) = (
        median(&mut three) * 1e3,
        median(&mut two) * 1e3,
        median(&mut env) * 1e3,
    );
    if c.json {
        println!(
            "{}",
            serde_json::to_string_pretty(
                &json!({"bench": "cwt", "len": c.len, "nfreq": c.nfreq, "fmin_hz": c.fmin, "fmax_hz": c.fmax, "wavelet": "cmor8.0-1.0", "threads": 1, "ifft_floor_ms": floor_ms, "results": rows, "daemon_spectra_ms": {"three_passes": three_ms, "two_passes": two_ms, "envelopes": env_ms}})
            )?
        );
    } else {
        println!("CWT bench: {} samples, {} log-spaced rows {}-{} Hz, cmor8.0-1.0, f32, one thread, {} distinct windows, plan built once", c.len, c.nfreq, c.fmin, c.fmax, windows.len());
        println!(
            "floor: {} inverse FFTs of {} f32 samples: {floor_ms:.1} ms (median)",
            c.nfreq, c.len
        );
        for r in &rows {
            println!("pad {:<8} FFT length {:>6}: median {:>6.1} ms per window ({:.2}x the floor), plan {:.1} ms", r["pad"].as_str().unwrap(), r["fft_len"], r["median_ms"].as_f64().unwrap(), r["ratio_to_ifft_floor"].as_f64().unwrap(), r["plan_ms"].as_f64().unwrap());
        }
        println!("daemon spectra and thumbnail per channel-window (48 rows): three passes and a [48, n] matrix {three_ms:.1} ms, two passes {two_ms:.1} ms ({:.2}x), from the rows' envelopes (the daemon's) {env_ms:.1} ms ({:.2}x)", three_ms / two_ms, three_ms / env_ms);
    }
    Ok(())
}

fn recording(b: RecordingBench) -> Result<()> {
    use rotorwatch::recording::{RawMessage, RawReader, RawWriter, SampleBlock};
    use std::collections::BTreeMap;
    let dir = b.dir.clone().unwrap_or_else(std::env::temp_dir);
    let path = b
        .keep
        .clone()
        .unwrap_or_else(|| dir.join(format!("rotorwatch-bench-{}.mcap", std::process::id())));
    let block = 1024usize;
    let blocks = (b.minutes * 60.0 * b.rate / block as f64).ceil() as u64;
    // A rotor-like signal with noise: sines plus a little randomness, as f32 (barely compresses).
    let mut rng = rotorwatch::dsp::rng::Rng::new(1);
    // 4096 distinct blocks (16 MB), beyond zstd's window, so nothing repeats within its reach.
    let pattern: Vec<Vec<f32>> = (0..4096)
        .map(|_| {
            (0..block)
                .map(|i| ((i as f64 * 0.025).sin() * 1e-5 + 1e-7 * rng.gaussian()) as f32)
                .collect()
        })
        .collect();
    let t0 = Instant::now();
    let mut w = RawWriter::create(&path)?;
    let ids: Vec<_> = (0..b.channels)
        .map(|k| w.add_samples(&format!("/bench/ch{k}"), &BTreeMap::new()))
        .collect::<Result<_, _>>()?;
    let mut stdout = std::io::stdout();
    for seq in 0..blocks {
        if b.keep.is_some() {
            // Progress for a test that kills the writer: blocks handed to the writer so far.
            use std::io::Write;
            let _ = writeln!(stdout, "written {} blocks per channel", seq);
            let _ = stdout.flush();
        }
        let t = (seq as f64 * block as f64 * 1e9 / b.rate) as u64;
        for (k, id) in ids.iter().enumerate() {
            let samples = pattern[(seq as usize * 7 + k) % pattern.len()].clone();
            w.write_block(
                *id,
                &SampleBlock {
                    sequence: seq,
                    first_sample_time_ns: t,
                    sample_rate_hz: b.rate,
                    sensor: format!("ch{k}"),
                    location: String::new(),
                    units: "m".into(),
                    samples,
                },
            )?;
        }
    }
    w.finish()?;
    let write_s = t0.elapsed().as_secs_f64();
    let bytes = std::fs::metadata(&path)?.len();
    if b.keep.is_some() {
        println!("wrote {} ({bytes} bytes) in {write_s:.2} s", path.display());
        return Ok(());
    }
    reset_peak_rss();
    let t1 = Instant::now();
    let mut samples = 0u64;
    for m in RawReader::open(&path)? {
        if let RawMessage::Block { block, .. } = m? {
            samples += block.samples.len() as u64;
        }
    }
    let read_s = t1.elapsed().as_secs_f64();
    std::fs::remove_file(&path).ok();
    let span_s = blocks as f64 * block as f64 / b.rate;
    println!(
        "recording bench: {:.0} min x {} channels at {} Hz ({} samples, {:.0} MB on disk, zstd, 1 MiB chunks)",
        span_s / 60.0, b.channels, b.rate, samples, bytes as f64 / 1e6
    );
    println!("write {write_s:.2} s = {:.0}x real time; read {read_s:.2} s = {:.0}x real time (target 200x each)", span_s / write_s, span_s / read_s);
    println!(
        "peak RSS while streaming the file back: {} MB (the file is {:.0} MB)",
        peak_rss_mb().map_or("n/a".into(), |r| format!("{r:.0}")),
        bytes as f64 / 1e6
    );
    if samples != blocks * block as u64 * b.channels as u64 {
        anyhow::bail!(
            "read back {samples} samples, wrote {}",
            blocks * block as u64 * b.channels as u64
        );
    }
    Ok(())
}

fn ceemdan(c: CeemdanBench) -> Result<()> {
    let formulation = if c.method == "ceemdan" {
        Formulation::Ceemdan
    } else {
        Formulation::Iceemdan
    };
    let spec = RotorWindowSpec {
        len: c.len,
        ..Default::default()
    };
    let windows: Vec<_> = (0..c.windows.max(1))
        .map(|k| rotor_window(&spec, 1000 + k as u64))
        .collect();
    let max_threads = c.threads.iter().copied().max().unwrap_or(1).max(1);
    let mut rows = Vec::new();
    if !c.json {
        println!(
            "CEEMDAN bench: {:?}, {} samples, I = {}{}, eps0 = {}, {} distinct windows, plan built once per rule",
            formulation,
            c.len,
            c.ensemble,
            if c.antithetic { " in antithetic pairs" } else { "" },
            c.noise,
            windows.len()
        );
        println!(
            "{:<14} {:>7} {:>10} {:>10} {:>8} {:>12} {:>10} {:>11} {:>9} {:>9} {:>9}",
            "rule",
            "threads",
            "plan s",
            "median s",
            "RT x",
            "envelopes",
            "sifts",
            "ns/smp/sift",
            "RSS MB",
            "1X err%",
            "2X err%"
        );
    }
    for &rule in &c.rules {
        reset_peak_rss();
        let cfg = CeemdanConfig {
            formulation,
            ensemble: c.ensemble,
            noise: c.noise,
            seed: 7,
            sift: SiftConfig {
                stop: rule,
                max_sifts: c.max_sifts,
                ..Default::default()
            },
            max_imfs: None,
            threads: max_threads,
            antithetic: c.antithetic,
        };
        let t0 = Instant::now();
        let mut plan = CeemdanPlan::new(c.len, cfg)?;
        let plan_s = t0.elapsed().as_secs_f64();
        for &threads in &c.threads {
            plan.set_threads(threads.max(1));
            let mut ws = CeemdanWorkspace::default();
            let mut times = Vec::new();
            let mut envelopes = Vec::new();
            let mut sifts = Vec::new();
            let (mut e1, mut e2) = (0.0f64, 0.0f64);
            let mut imf_counts = Vec::new();
            for w in &windows {
                let t = Instant::now();
                let d = plan.decompose_with(&w.signal, &mut ws)?;
                times.push(t.elapsed().as_secs_f64());
                envelopes.push(d.envelopes as f64);
                // Mean sifts per member, per IMF, over the ensemble: every sift the window ran.
                sifts.push(d.sifts_per_imf.iter().sum::<f64>() * c.ensemble as f64);
                imf_counts.push(d.count());
                let band = imfs_peaking_in(&d.imfs, w.rate_hz, 0.5 * w.speed_hz, 4.5 * w.speed_hz);
                let s = sum_of(&d.imfs, &band, c.len);
                e1 = e1.max((tone_amplitude(&s, w.rate_hz, w.speed_hz) / w.orders[0] - 1.0).abs());
                e2 = e2.max(
                    (tone_amplitude(&s, w.rate_hz, 2.0 * w.speed_hz) / w.orders[1] - 1.0).abs(),
                );
            }
            let med = median(&mut times);
            let window_s = c.len as f64 / spec.rate_hz;
            let rss = peak_rss_mb();
            let env = median(&mut envelopes);
            // The kernels' speed apart from how many sifts a rule asks for: time over the
            // samples sifted (per-window medians of both).
            let sift_count = median(&mut sifts);
            let ns_per = med * 1e9 / (sift_count * c.len as f64);
            if !c.json {
                println!(
                    "{:<14} {:>7} {:>10.3} {:>10.3} {:>8.1} {:>12.0} {:>10.0} {:>11.2} {:>9} {:>9.2} {:>9.2}",
                    rule.to_string(), threads, plan_s, med, window_s / med, env, sift_count, ns_per,
                    rss.map_or("n/a".into(), |r| format!("{r:.0}")), 100.0 * e1, 100.0 * e2
                );
            }
            rows.push(json!({"rule": rule.to_string(), "threads": threads, "plan_s": plan_s, "median_s": med,
                "times_s": times, "real_time_factor": window_s / med, "envelopes_median": env, "sifts_median": sift_count, "ns_per_sample_per_sift": ns_per, "imfs": imf_counts,
                "peak_rss_mb": rss, "band_sum_max_err_1x": e1, "band_sum_max_err_2x": e2,
                "noise_mb": plan.noise_bytes() as f64 / 1e6}));
        }
    }
    if c.json {
        println!(
            "{}",
            serde_json::to_string_pretty(
                &json!({"bench": "ceemdan", "method": c.method, "len": c.len, "ensemble": c.ensemble, "noise": c.noise, "results": rows})
            )?
        );
    } else {
        println!(
            "RSS is the process peak since the rule's plan was built (noise modes stored as f32)."
        );
    }
    Ok(())
}
