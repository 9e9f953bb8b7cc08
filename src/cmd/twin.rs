//! `rotorwatch twin modes|bearing|static|orbit`: the rotor model's own figures.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use rotorwatch::plot::{self, LineChart, Series};
use rotorwatch::twin::config::TwinConfig;
use rotorwatch::twin::modal::{self, ModeKind, Whirl};
use rotorwatch::twin::report;
use rotorwatch::twin::rotor::Rotor;

#[derive(Subcommand, Debug)]
pub enum TwinCommand {
    /// Natural frequencies (whirl, damping, shape), critical speeds, optional Campbell diagram.
    Modes(ModesArgs),
    /// Contact angles and stiffness of the bearing against axial load at 0, 6000, 10000 rpm.
    Bearing(ModelArgs),
    /// Gravity sag along the shaft and the bearing loads.
    Static(ModelArgs),
    /// The whirl orbit at disk 2 over a few revolutions of a scenario.
    Orbit(super::simulate::OrbitArgs),
}

#[derive(Args, Debug)]
pub struct ModelArgs {
    /// Twin model file (TOML; defaults for every key left out).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
}

#[derive(Args, Debug)]
pub struct ModesArgs {
    #[command(flatten)]
    pub model: ModelArgs,
    /// Shaft speed, rpm.
    #[arg(value_parser = super::InRange(0.0, 12000.0), long, default_value_t = 0.0)]
    pub rpm: f64,
    /// How many modes to list.
    #[arg(value_parser = super::InRange(1usize, 1000), long, default_value_t = 12)]
    pub count: usize,
    /// Write the Campbell diagram (0 to --max-rpm) to this PNG.
    #[arg(long)]
    pub campbell: Option<PathBuf>,
    /// Highest speed searched for critical speeds and drawn, rpm.
    #[arg(value_parser = super::InRange(1.0, 100000.0), long, default_value_t = 12000.0)]
    pub max_rpm: f64,
}

/// Reads a twin model file; every error names the file.
pub fn load_config(path: Option<&Path>) -> Result<TwinConfig> {
    let Some(path) = path else {
        return Ok(TwinConfig::default());
    };
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("{}: cannot read", path.display()))?;
    let c: TwinConfig = toml::from_str(&text)
        .with_context(|| format!("{}: invalid twin config", path.display()))?;
    c.validate()
        .with_context(|| format!("{}", path.display()))?;
    Ok(c)
}

pub fn run(cmd: TwinCommand) -> Result<()> {
    match cmd {
        TwinCommand::Modes(a) => modes(a),
        TwinCommand::Bearing(a) => bearing(a),
        TwinCommand::Static(a) => statics(a),
        TwinCommand::Orbit(a) => super::simulate::orbit(a),
    }
}

fn whirl_str(w: Whirl) -> &'static str {
    match w {
        Whirl::Forward => "forward",
        Whirl::Backward => "backward",
    }
}

fn modes(a: ModesArgs) -> Result<()> {
    anyhow::ensure!(
        a.rpm.is_finite() && a.rpm >= 0.0,
        "--rpm {}: must be a speed >= 0",
        a.rpm
    );
    anyhow::ensure!(
        a.max_rpm.is_finite() && a.max_rpm > 0.0,
        "--max-rpm {}: must be positive",
        a.max_rpm
    );
    let rotor = Rotor::new(&load_config(a.model.config.as_deref())?)?;
    let r = report::modes(&rotor, a.rpm, a.count, a.max_rpm)?;
    if a.model.json {
        println!("{}", serde_json::to_string_pretty(&r)?);
    } else {
        println!(
            "modes at {} rpm (damping beta {:.3e} s)",
            r.rpm, r.damping_beta_s
        );
        println!(
            "{:>3} {:>10} {:>9} {:>11} {:>8} {:>5}  disk amplitudes",
            "#", "kind", "whirl", "freq (Hz)", "zeta", "peak"
        );
        for (i, m) in r.modes.iter().enumerate() {
            let kind = format!("{:?}", m.kind).to_lowercase();
            let whirl = if m.kind == ModeKind::Lateral {
                whirl_str(m.whirl)
            } else {
                "-"
            };
            let disks: Vec<String> = m
                .disk_amplitudes
                .iter()
                .map(|d| format!("{d:.2}"))
                .collect();
            println!(
                "{:>3} {:>10} {:>9} {:>11.3} {:>8.4} {:>5}  {}",
                i + 1,
                kind,
                whirl,
                m.freq_hz,
                m.zeta,
                m.peak_node,
                disks.join(" ")
            );
        }
        println!("critical speeds (synchronous, up to {} rpm):", a.max_rpm);
        for c in &r.critical_speeds {
            println!(
                "  mode {} {:>8}: {:.0} rpm",
                c.order,
                whirl_str(c.whirl),
                c.rpm
            );
        }
    }
    if let Some(png) = &a.campbell {
        campbell_png(&rotor, png, a.max_rpm, &r.critical_speeds)?;
        eprintln!("Campbell diagram: {}", png.display());
    }
    Ok(())
}

fn campbell_png(
    rotor: &Rotor,
    png: &Path,
    max_rpm: f64,
    crit: &[modal::CriticalSpeed],
) -> Result<()> {
    let steps = 48;
    let rpms: Vec<f64> = (0..=steps)
        .map(|i| max_rpm * i as f64 / steps as f64)
        .collect();
    let data = modal::campbell(rotor, &rpms, 16)?;
    let mut series = Vec::new();
    for whirl in [Whirl::Forward, Whirl::Backward] {
        for k in 0..3 {
            let points: Vec<(f64, f64)> = rpms
                .iter()
                .zip(&data)
                .filter_map(|(&r, ms)| ms.iter().filter(|m| m.1 == whirl).nth(k).map(|m| (r, m.0)))
                .collect();
            let label = if k == 0 {
                format!("{} whirl", whirl_str(whirl))
            } else {
                String::new()
            };
            let color = if whirl == Whirl::Forward {
                plot::BLUE_
            } else {
                plot::RED_
            };
            series.push(Series {
                label,
                points,
                color,
            });
        }
    }
    series.push(Series {
        label: "1X".into(),
        points: vec![(0.0, 0.0), (max_rpm, max_rpm / 60.0)],
        color: plot::GREY_,
    });
    series.push(Series {
        label: "2X".into(),
        points: vec![(0.0, 0.0), (max_rpm, 2.0 * max_rpm / 60.0)],
        color: plot::GREEN_,
    });
    let markers = crit
        .iter()
        .map(|c| (c.rpm, c.rpm / 60.0, format!(" {:.0} rpm", c.rpm)))
        .collect();
    let ytop = series
        .iter()
        .flat_map(|s| s.points.iter().map(|p| p.1))
        .fold(0.0, f64::max);
    plot::line_chart_png(
        png,
        &LineChart {
            scatter: vec![],
            title: "Campbell diagram: lateral modes",
            x_desc: "shaft speed (rpm)",
            y_desc: "natural frequency (Hz)",
            series,
            markers,
            x_range: Some((0.0, max_rpm)),
            y_range: Some((0.0, ytop * 1.05)),
            equal_axes: false,
        },
    )?;
    Ok(())
}

fn bearing(a: ModelArgs) -> Result<()> {
    let c = load_config(a.config.as_deref())?;
    let loads = [2.0, 5.0, 10.0, 20.0, 40.0, 60.0, 80.0, 100.0, 150.0, 200.0];
    let curves = report::bearing_curves(&c, &[0.0, 6000.0, 10000.0], &loads)?;
    if a.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&serde_json::json!({ "curves": curves }))?
        );
        return Ok(());
    }
    println!(
        "{} balls of {:.3} mm on a {:.3} mm pitch, free contact angle {:.1} deg",
        c.bearing.balls,
        c.bearing.ball_diameter_m * 1e3,
        c.bearing.pitch_diameter_m * 1e3,
        c.bearing.free_contact_angle_deg
    );
    for cu in &curves {
        println!("{} rpm:", cu.rpm);
        println!(
            "  {:>8} {:>9} {:>9} {:>12} {:>12} {:>12}",
            "Fa (N)", "a_i (deg)", "a_o (deg)", "k_a (N/m)", "k_r (N/m)", "k_t (Nm/rad)"
        );
        for p in &cu.points {
            println!(
                "  {:>8.1} {:>9.3} {:>9.3} {:>12.4e} {:>12.4e} {:>12.4e}",
                p.axial_load_n,
                p.inner_angle_deg,
                p.outer_angle_deg,
                p.axial_stiffness_n_per_m,
                p.radial_stiffness_n_per_m,
                p.tilt_stiffness_nm_per_rad
            );
        }
    }
    Ok(())
}

fn statics(a: ModelArgs) -> Result<()> {
    let rotor = Rotor::new(&load_config(a.config.as_deref())?)?;
    let r = report::statics(&rotor)?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&r)?);
        return Ok(());
    }
    println!(
        "{:>5} {:>8} {:>12} {:>14}",
        "node", "z (mm)", "sag (um)", "vs bearings"
    );
    for n in &r.nodes {
        println!(
            "{:>5} {:>8.1} {:>12.3} {:>14.3}",
            n.node,
            n.position_m * 1e3,
            n.sag_m * 1e6,
            n.sag_rel_bearings_m * 1e6
        );
    }
    println!(
        "bearing loads (N, up on the shaft): {:.3} {:.3}",
        r.bearing_loads_n[0], r.bearing_loads_n[1]
    );
    Ok(())
}
