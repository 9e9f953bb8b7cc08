//! Where a crack moves the 2X vector relative to the interference's scatter, on the twin:
//! the healthy 2X scatter's principal axes at one speed (default interference, phases against the
//! keyphasor, the daemon's analysis) and the components of a cracked run's mean 2X change along
//! and across the major axis.
//!
//! `cargo run --release --example scatter_2x -- RPM [DEPTH=0.2] [WINDOWS=25] [SEED=1]`
use std::sync::Arc;

use rotorwatch::config::DaemonConfig;
use rotorwatch::dsp::analysis::{Speed, WindowAnalyzer};
use rotorwatch::dsp::ceemdan::CeemdanPlan;
use rotorwatch::dsp::cwt::Morlet;
use rotorwatch::dsp::orders::SpeedSource;
use rotorwatch::dsp::select::SelectConfig;
use rotorwatch::monitor::{referenced, BandStats, Vector};
use rotorwatch::twin::scenario::Scenario;
use rotorwatch::twin::sim::Simulator;

const WINDOW: usize = 32768;

/// The 2X scatter of the vertical disk-2 displacement over `windows` 4 s windows.
fn scatter(
    an: &mut WindowAnalyzer,
    rpm: f64,
    depth: f64,
    windows: usize,
    seed: u64,
) -> anyhow::Result<BandStats> {
    let mut sc = Scenario::default();
    sc.speed.rpm = rpm;
    sc.crack.depth_ratio = depth;
    sc.seed = seed;
    sc.duration_s = windows as f64 * 4.0;
    let mut sim = Simulator::new(&sc)?;
    let mut stats = BandStats::default();
    let mut prev: Option<Vec<usize>> = None;
    for k in 0..windows {
        let mut marks = Vec::new();
        let y = sim.next_samples(WINDOW, 1, &mut marks);
        let w = an.analyze(
            &y,
            Speed::Known {
                hz: rpm / 60.0,
                source: SpeedSource::Channel,
            },
            prev.as_deref(),
        )?;
        prev = Some(w.selection.chosen.clone());
        let [v1, v2, _] = referenced(
            &w.cwt,
            &marks,
            ((4.0 * k as f64 + 2.0) * 1e9) as u64,
            rpm / 60.0,
        );
        stats.add(v1, v2);
    }
    Ok(stats)
}

fn main() -> anyhow::Result<()> {
    let arg = |i: usize, d: f64| {
        std::env::args()
            .nth(i)
            .map_or(Ok(d), |s| s.parse::<f64>())
            .map_err(|e| anyhow::anyhow!("argument {i}: {e}"))
    };
    let (rpm, depth, windows, seed) = (
        arg(1, 2000.0)?,
        arg(2, 0.2)?,
        arg(3, 25.0)? as usize,
        arg(4, 1.0)? as u64,
    );
    let plan = Arc::new(CeemdanPlan::new(
        WINDOW,
        DaemonConfig::default().validate("defaults")?.ceemdan(2),
    )?);
    let mut an =
        WindowAnalyzer::with_plan(plan, 8192.0, SelectConfig::default(), Morlet::default());
    let healthy = scatter(&mut an, rpm, 0.0, windows, seed)?;
    let cracked = scatter(&mut an, rpm, depth, windows, seed)?;
    let ax = healthy.scatter_axes();
    let d: Vector = (cracked.mean2() - healthy.mean2()) * ax.major.conj();
    println!("{rpm} rpm, disk-2 vertical, {windows} windows, seed {seed}");
    println!(
        "healthy 2X {:.3} um; scatter SD {:.4} um along the major axis, {:.4} um across",
        healthy.mean2().norm() * 1e6,
        ax.sd_major * 1e6,
        ax.sd_minor * 1e6
    );
    println!("{:.0} % crack: mean 2X moved {:.3} um: {:.3} um along, {:.3} um across ({:.1} % of the change's energy across)", depth * 100.0, d.norm() * 1e6, d.re * 1e6, d.im * 1e6, 100.0 * d.im * d.im / d.norm_sqr());
    Ok(())
}
