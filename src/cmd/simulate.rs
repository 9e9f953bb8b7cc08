//! `rotorwatch simulate SCENARIO -o OUT.mcap` and `rotorwatch twin orbit SCENARIO`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::Args;
use rotorwatch::dsp::orders::fft_orders;
use rotorwatch::plot::{self, LineChart, Series};
use rotorwatch::recording::{RawWriter, SampleBlock, SpeedSample};
use rotorwatch::source::{Frame, SampleSource};
use rotorwatch::twin::orbit::turning_number;
use rotorwatch::twin::scenario::Scenario;
use rotorwatch::twin::sim::Simulator;

/// Reads and validates a scenario file; every error names the file.
pub fn load_scenario(path: &Path) -> Result<Scenario> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("{}: cannot read scenario", path.display()))?;
    parse_scenario(&text, &path.display().to_string())
}

pub fn parse_scenario(text: &str, name: &str) -> Result<Scenario> {
    let sc: Scenario = toml::from_str(text).with_context(|| format!("{name}: invalid scenario"))?;
    sc.validate().with_context(|| name.to_string())?;
    Ok(sc)
}

#[derive(Args, Debug)]
pub struct SimulateArgs {
    /// Scenario file (config/scenarios/*.toml).
    pub scenario: PathBuf,
    /// Output MCAP recording.
    #[arg(short = 'o', long)]
    pub out: PathBuf,
    /// Override the scenario's duration, s.
    #[arg(value_parser = super::InRange(0.01, 1e7), long)]
    pub duration: Option<f64>,
    /// Override the scenario's seed.
    #[arg(value_parser = super::InRange(0u64, u64::MAX), long)]
    pub seed: Option<u64>,
}

pub fn simulate(a: SimulateArgs) -> Result<()> {
    let mut sc = load_scenario(&a.scenario)?;
    if let Some(d) = a.duration {
        sc.duration_s = d;
    }
    if let Some(s) = a.seed {
        sc.seed = s;
    }
    sc.validate()
        .with_context(|| a.scenario.display().to_string())?;
    let t0 = std::time::Instant::now();
    let mut sim = Simulator::new(&sc)?;
    let setup = t0.elapsed().as_secs_f64();
    let n = write_recording(&mut sim, &sc, &a.out)?;
    let secs = t0.elapsed().as_secs_f64() - setup;
    eprintln!(
        "{}: {} s of '{}' ({} samples x 3 channels), set-up and run-in {:.2} s, output {:.2} s ({:.0}x real time)",
        a.out.display(),
        sc.duration_s,
        sc.name,
        n,
        setup,
        secs,
        sc.duration_s / secs.max(1e-9)
    );
    Ok(())
}

/// Writes every frame of `src` to a raw MCAP recording with the scenario as metadata.
pub fn write_recording(src: &mut Simulator, sc: &Scenario, out: &Path) -> Result<u64> {
    let mut w = RawWriter::create(out)?;
    let chans = src.channels().to_vec();
    let ids = chans
        .iter()
        .map(|c| {
            w.add_samples(
                &format!("/{}", c.name),
                &BTreeMap::from([
                    ("sensor".to_string(), c.name.clone()),
                    ("units".to_string(), c.units.clone()),
                ]),
            )
        })
        .collect::<Result<Vec<_>, _>>()?;
    let speed = w.add_speed("/speed")?;
    w.write_metadata(
        "scenario",
        BTreeMap::from([
            ("name".to_string(), sc.name.clone()),
            ("seed".to_string(), sc.seed.to_string()),
            ("toml".to_string(), toml::to_string(sc)?),
        ]),
    )?;
    let mut frame = Frame::default();
    let mut seq = 0u64;
    let mut total = 0u64;
    while src.next_frame(&mut frame)? {
        for (k, c) in chans.iter().enumerate() {
            let b = SampleBlock {
                sequence: seq,
                first_sample_time_ns: frame.first_sample_time_ns,
                sample_rate_hz: frame.rate_hz,
                sensor: c.name.clone(),
                location: c.location.clone(),
                units: c.units.clone(),
                samples: std::mem::take(&mut frame.samples[k]),
            };
            w.write_block(ids[k], &b)?;
            frame.samples[k] = b.samples;
        }
        w.write_speed(
            speed,
            seq,
            &SpeedSample {
                time_ns: frame.first_sample_time_ns,
                speed_rpm: frame.speed_rpm,
                keyphasor_times_ns: frame.keyphasor_ns.clone(),
            },
        )?;
        total += frame.len() as u64;
        seq += 1;
    }
    w.finish()?;
    Ok(total)
}

#[derive(Args, Debug)]
pub struct OrbitArgs {
    pub scenario: PathBuf,
    /// Orbit figure (PNG).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Revolutions drawn.
    #[arg(value_parser = super::InRange(1usize, 10_000), long, default_value_t = 3)]
    pub revolutions: usize,
    /// Print JSON (orbit points in um, orders, turning number).
    #[arg(long)]
    pub json: bool,
}

pub fn orbit(a: OrbitArgs) -> Result<()> {
    let mut sc = load_scenario(&a.scenario)?;
    anyhow::ensure!(
        (1..=100).contains(&a.revolutions),
        "--revolutions {}: must be 1..=100",
        a.revolutions
    );
    let rpm = sc.rpm_at(0.0);
    anyhow::ensure!(
        rpm > 0.0,
        "{}: the orbit needs a running shaft (speed 0 rpm at t = 0)",
        a.scenario.display()
    );
    let rev = (sc.rate_hz * 60.0 / rpm).round() as usize;
    // A whole number of revolutions, at least one second for the orders.
    let n = (a.revolutions * rev).max(sc.rate_hz as usize);
    sc.duration_s = n as f64 / sc.rate_hz;
    let mut sim = Simulator::new(&sc)?;
    let (mut x, mut y) = (Vec::with_capacity(n), Vec::with_capacity(n));
    for _ in 0..n {
        let (v, _) = sim.next_sample();
        x.push(v[0]);
        y.push(v[1]);
    }
    let f = rpm / 60.0;
    let ox = fft_orders(&x, sc.rate_hz, f, 3);
    let oy = fft_orders(&y, sc.rate_hz, f, 3);
    let tail = a.revolutions * rev + 1;
    let (xs, ys) = (&x[n.saturating_sub(tail)..], &y[n.saturating_sub(tail)..]);
    let one = &x[n - rev - 1..];
    let turning = turning_number(one, &y[n - rev - 1..]);
    let (xm, ym) = (
        xs.iter().sum::<f64>() / xs.len() as f64,
        ys.iter().sum::<f64>() / ys.len() as f64,
    );
    let um = |v: &[f64], m: f64| v.iter().map(|s| (s - m) * 1e6).collect::<Vec<f64>>();
    if let Some(png) = &a.out {
        let points = um(xs, xm).into_iter().zip(um(ys, ym)).collect();
        let title = format!(
            "{}: disk-2 orbit at {:.0} rpm, {} rev (turning number {})",
            sc.name, rpm, a.revolutions, turning
        );
        plot::line_chart_png(
            png,
            &LineChart {
                scatter: vec![],
                title: &title,
                x_desc: "horizontal x (um, about the mean)",
                y_desc: "vertical y (um, about the mean)",
                series: vec![Series {
                    label: String::new(),
                    points,
                    color: plot::BLUE_,
                }],
                markers: vec![],
                x_range: None,
                y_range: None,
                equal_axes: true,
            },
        )?;
        eprintln!("orbit: {}", png.display());
    }
    let amp = |o: &[rotorwatch::dsp::orders::OrderReading]| {
        o.iter().map(|r| r.amplitude * 1e6).collect::<Vec<f64>>()
    };
    if a.json {
        let v = serde_json::json!({
            "scenario": sc.name, "rpm": rpm, "revolutions": a.revolutions,
            "turning_number": turning, "inner_loop": turning.abs() >= 2,
            "orders_x_um": amp(&ox), "orders_y_um": amp(&oy),
            "x_um": um(xs, xm), "y_um": um(ys, ym),
        });
        println!("{v}");
    } else {
        println!(
            "{} at {:.0} rpm: 1X/2X/3X x {:?} um, y {:?} um; turning number {} ({})",
            sc.name,
            rpm,
            amp(&ox),
            amp(&oy),
            turning,
            if turning.abs() >= 2 {
                "inner loop"
            } else {
                "no inner loop"
            }
        );
    }
    Ok(())
}
