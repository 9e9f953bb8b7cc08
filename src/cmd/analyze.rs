//! `rotorwatch analyze`: per window, the rotor band chosen and 1X..4X from the raw FFT and from
//! CEEMDAN-CWT; optionally a scalogram PNG and a spectrum CSV.

use std::io::Write;
use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use clap::Args;
use rotorwatch::dsp::analysis::{Speed, WindowAnalysis, WindowAnalyzer};
use rotorwatch::dsp::bearing::{BearingGeometry, BearingReading, EnvelopePlan};
use rotorwatch::dsp::cwt::{frequency_grid, CwtPlan, CwtScratch, Morlet, Padding};
use rotorwatch::dsp::orders::{OrderReading, Ridge, SpeedSource, WindowedSignal};
use rotorwatch::dsp::select::SelectConfig;
use rotorwatch::plot::{downsample_rows, scalogram_png, Panel};
use rustfft::FftPlanner;
use serde_json::{json, Value};

use super::DecompositionOpts;

#[derive(Args, Debug)]
pub struct AnalyzeArgs {
    #[command(flatten)]
    pub input: super::SignalInput,
    /// Running speed in rpm (otherwise the recording's speed channel, else estimated per window).
    #[arg(value_parser = super::InRange(1.0, 100000.0), long)]
    pub rpm: Option<f64>,
    /// Speed search range for the estimate, rpm.
    #[arg(value_parser = super::InRange(1.0, 100000.0), long, default_value = "300,12000", value_delimiter = ',')]
    pub speed_range: Vec<f64>,
    #[arg(value_parser = super::InRange(0.125, 600.0), long, default_value_t = 4.0)]
    pub window_s: f64,
    #[command(flatten)]
    pub opts: DecompositionOpts,
    /// Complex Morlet for the CWT (PyWavelets' cmorB-C).
    #[arg(long, default_value = "cmor8.0-1.0")]
    pub wavelet: Morlet,
    /// How the CWT ridge is read over the window: mean, or median (robust to bursts).
    #[arg(long, default_value = "mean")]
    pub ridge: Ridge,
    /// Write a scalogram PNG (raw signal and rotor band) of window --plot-window.
    #[arg(long)]
    pub scalogram: Option<PathBuf>,
    #[arg(value_parser = super::InRange(0usize, 1_000_000), long, default_value_t = 0)]
    pub plot_window: usize,
    /// Write the time-averaged CWT spectra (raw and rotor band) and the raw FFT amplitude, per
    /// window, as CSV.
    #[arg(long)]
    pub spectrum: Option<PathBuf>,
    /// Units of the signal, for labels.
    #[arg(long, default_value = "signal units")]
    pub units: String,
    /// The bearing the sensor sits on (its defect orders): `7200c` (the twin's), `6205` (the
    /// CWRU rig's drive end), or BALLS,BALL_DIAMETER_M,PITCH_DIAMETER_M,CONTACT_ANGLE_DEG.
    #[arg(long, default_value = "7200c", value_parser = parse_bearing)]
    pub bearing: BearingGeometry,
    /// A daemon configuration (TOML): its analysis settings (window.length_s, [analysis]
    /// method, ensemble, noise, stop rule, seed, max IMFs, ridge) replace --window-s, the
    /// decomposition flags, --wavelet and --ridge, so the windows read as the daemon reads them.
    #[arg(long)]
    pub config: Option<PathBuf>,
    #[arg(long)]
    pub json: bool,
}

fn parse_bearing(s: &str) -> Result<BearingGeometry, String> {
    let g = match s.to_ascii_lowercase().as_str() {
        "7200c" => BearingGeometry::default(),
        "6205" => BearingGeometry::skf_6205(),
        other => {
            let v: Vec<&str> = other.split(',').collect();
            let num = |i: usize| {
                v[i].trim()
                    .parse::<f64>()
                    .map_err(|e| format!("--bearing {s:?}: field {} ({:?}): {e}", i + 1, v[i]))
            };
            if v.len() != 4 {
                return Err(format!("--bearing {s:?}: expected 7200c, 6205 or BALLS,BALL_DIAMETER_M,PITCH_DIAMETER_M,CONTACT_ANGLE_DEG"));
            }
            let balls = v[0]
                .trim()
                .parse::<u32>()
                .map_err(|e| format!("--bearing {s:?}: balls {:?}: {e}", v[0]))?;
            BearingGeometry {
                balls,
                ball_diameter_m: num(1)?,
                pitch_diameter_m: num(2)?,
                contact_angle_deg: num(3)?,
            }
        }
    };
    let ok = g.balls >= 3
        && g.ball_diameter_m > 0.0
        && g.contact_angle_deg.is_finite()
        && (0.0..=80.0).contains(&g.contact_angle_deg);
    g.validate()
        .map_err(|e| format!("--bearing {s:?}: {} = {} {}", e.key, e.value, e.reason))?;
    if !ok {
        return Err(format!("--bearing {s:?}: need at least 3 balls, a positive ball diameter and a contact angle of 0-80 deg"));
    }
    Ok(g)
}

fn print_bearing(b: &BearingReading, line_db_2x: f64) {
    println!("  2X line {line_db_2x:.1} dB above its spectral floor; bearing: envelope band {:.0}-{:.0} Hz (spectral kurtosis {:.2}), kurtosis {:.2}, crest {:.2}, cage comb {:.1} dB", b.band_lo_hz, b.band_hi_hz, b.band_kurtosis, b.kurtosis, b.crest, b.comb_db);
    for f in &b.families {
        let lines = f
            .lines
            .iter()
            .map(|l| format!("{} {:.1} dB", l.label, l.level_db))
            .collect::<Vec<_>>()
            .join(", ");
        println!(
            "    {:<16} score {:>5.1} dB: {lines}",
            f.defect.name(),
            f.score_db
        );
    }
}

fn orders_json(o: &[OrderReading]) -> Value {
    Value::Array(o.iter().map(|r| json!({"order": r.order, "freq_hz": r.freq_hz, "amplitude": r.amplitude, "phase_deg": r.phase_deg})).collect())
}

/// 1X..3X against the keyphasor: the mean of each revolution's vector between consecutive
/// marks inside the window (phase as lag in degrees, 0-360, behind the mark).
/// The revolutions used and, per order, (order, amplitude, phase lag in degrees).
type KeyphasorOrders = (usize, Vec<(usize, f64, f64)>);

fn keyphasor_orders(seg: &[f64], rate: f64, marks: &[f64]) -> Option<KeyphasorOrders> {
    let mut revs = Vec::new();
    rotorwatch::dsp::transient::revolutions(seg, rate, marks, &mut revs);
    if revs.is_empty() {
        return None;
    }
    let orders = (0..rotorwatch::dsp::transient::ORDERS)
        .map(|k| {
            let m = revs
                .iter()
                .map(|r| r.v[k])
                .sum::<rustfft::num_complex::Complex<f64>>()
                / revs.len() as f64;
            (k + 1, m.norm(), (-m.arg().to_degrees()).rem_euclid(360.0))
        })
        .collect();
    Some((revs.len(), orders))
}

fn window_json(w: usize, start_s: f64, a: &WindowAnalysis, b: &Option<BearingReading>) -> Value {
    let imfs: Vec<Value> = a
        .selection
        .imfs
        .iter()
        .map(|m| json!({"imf": m.index + 1, "peak_hz": m.peak_hz, "in_band_fraction": m.in_band_fraction, "band_energy_share": m.band_energy_share, "chosen": m.chosen, "reason": m.reason.to_string()}))
        .collect();
    json!({
        "index": w, "start_s": start_s, "speed_hz": a.speed_hz, "speed_rpm": a.speed_hz * 60.0,
        "speed_source": a.speed_source.name(), "imf_count": a.decomposition.count(),
        "band": {"lo_hz": a.selection.band_hz.0, "hi_hz": a.selection.band_hz.1, "chosen_imfs": a.selection.chosen.iter().map(|i| i + 1).collect::<Vec<_>>(), "imfs": imfs},
        "orders_fft": orders_json(&a.fft), "orders_cwt": orders_json(&a.cwt), "line_db_2x": a.line_db_2x, "bearing": b,
    })
}

fn print_window(w: usize, start_s: f64, len_s: f64, a: &WindowAnalysis, units: &str) {
    let chosen: Vec<usize> = a.selection.chosen.iter().map(|i| i + 1).collect();
    println!(
        "window {w} ({start_s:.3}-{:.3} s): speed {:.3} Hz = {:.1} rpm ({}); rotor band {:.1}-{:.1} Hz: IMFs {chosen:?} of {}",
        start_s + len_s, a.speed_hz, a.speed_hz * 60.0, a.speed_source.name(), a.selection.band_hz.0, a.selection.band_hz.1, a.decomposition.count()
    );
    for m in &a.selection.imfs {
        println!(
            "  IMF {:>2} {} peak {:>8.1} Hz  {}",
            m.index + 1,
            if m.chosen { "*" } else { " " },
            m.peak_hz,
            m.reason
        );
    }
    println!(
        "  {:>5} {:>9} {:>13} {:>9} {:>13} {:>9}",
        "order",
        "freq Hz",
        format!("FFT ({units} 0-pk)"),
        "FFT deg",
        format!("CWT ({units} 0-pk)"),
        "CWT deg"
    );
    for (f, c) in a
        .fft
        .iter()
        .zip(a.cwt.iter().map(Some).chain(std::iter::repeat(None)))
    {
        let (ca, cp) = c.map_or(("-".to_string(), "-".to_string()), |c| {
            (
                format!("{:.5e}", c.amplitude),
                format!("{:.1}", c.phase_deg),
            )
        });
        println!(
            "  {:>4}X {:>9.3} {:>13.5e} {:>9.1} {:>13} {:>9}",
            f.order, f.freq_hz, f.amplitude, f.phase_deg, ca, cp
        );
    }
}

pub fn run(a: AnalyzeArgs) -> Result<()> {
    let loaded = a.input.load()?;
    let (x, rate) = (loaded.samples, loaded.rate);
    let threads = a
        .opts
        .threads
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    // The settings the windows are read with: a daemon configuration's, or the flags'.
    let (window_s, cfg, ridge, wavelet) = match &a.config {
        Some(path) => {
            let s = rotorwatch::config::DaemonConfig::load(path)?
                .validate(&path.display().to_string())?;
            (
                s.config.window.length_s,
                s.ceemdan(threads),
                s.config.analysis.ridge,
                Morlet::default(),
            )
        }
        None => (
            a.window_s,
            a.opts
                .ceemdan()
                .context("analyze needs --method ceemdan or iceemdan")?,
            a.ridge,
            a.wavelet,
        ),
    };
    let method = match cfg.formulation {
        rotorwatch::dsp::ceemdan::Formulation::Ceemdan => "ceemdan",
        rotorwatch::dsp::ceemdan::Formulation::Iceemdan => "iceemdan",
    };
    let (n, windows) = super::windowing(&a.input.file, x.len(), rate, window_s)?;
    anyhow::ensure!(
        a.speed_range.len() == 2,
        "--speed-range must be MIN,MAX rpm, got {} value(s)",
        a.speed_range.len()
    );
    let (lo_rpm, hi_rpm) = (a.speed_range[0], a.speed_range[1]);
    if !(lo_rpm > 0.0 && hi_rpm > lo_rpm) {
        bail!("--speed-range must be MIN,MAX rpm with 0 < MIN < MAX, got {lo_rpm},{hi_rpm}");
    }
    let speed = match a.rpm.or(loaded.speed_rpm) {
        Some(r) => Speed::Known {
            hz: r / 60.0,
            source: SpeedSource::Channel,
        },
        None => Speed::Estimate {
            min_hz: lo_rpm / 60.0,
            max_hz: hi_rpm / 60.0,
        },
    };
    let mut analyzer = WindowAnalyzer::new(n, rate, cfg.clone(), SelectConfig::default(), wavelet)?
        .with_ridge(ridge);
    let mut results = Vec::with_capacity(windows);
    let mut bearings = Vec::with_capacity(windows);
    let mut keyphasor = Vec::with_capacity(windows);
    // The bearing analysis needs 64 samples a window at least.
    let mut envelope = (n >= 64).then(|| EnvelopePlan::new(n, rate));
    let defect_orders = a.bearing.orders();
    let mut previous: Option<Vec<usize>> = None;
    let progress = super::Progress::new(windows, "window");
    for w in 0..windows {
        let seg = &x[w * n..(w + 1) * n];
        let r = analyzer
            .analyze(seg, speed, previous.as_deref())
            .with_context(|| {
                format!(
                    "{}: window {w} ({:.3}-{:.3} s)",
                    a.input.file.display(),
                    (w * n) as f64 / rate,
                    ((w + 1) * n) as f64 / rate
                )
            })?;
        previous = Some(r.selection.chosen.clone());
        bearings.push(
            envelope
                .as_mut()
                .map(|p| p.analyze(seg, r.speed_hz, &defect_orders)),
        );
        let marks: Vec<f64> = loaded
            .keyphasor
            .iter()
            .map(|m| m - (w * n) as f64)
            .filter(|m| (0.0..n as f64).contains(m))
            .collect();
        keyphasor.push(keyphasor_orders(seg, rate, &marks));
        results.push(r);
        progress.step();
    }
    drop(progress);
    let len_s = n as f64 / rate;
    if a.json {
        let ws: Vec<Value> = results
            .iter()
            .zip(&bearings)
            .zip(&keyphasor)
            .enumerate()
            .map(|(w, ((r, b), kp))| {
                let mut j = window_json(w, w as f64 * len_s, r, b);
                j["orders_keyphasor"] = kp.as_ref().map_or(Value::Null, |(revs, o)| json!({"revolutions": revs, "orders": o.iter().map(|(k, amp, lag)| json!({"order": k, "amplitude": amp, "phase_lag_deg": lag})).collect::<Vec<_>>()}));
                j
            })
            .collect();
        let j = json!({"file": a.input.file, "rate_hz": rate, "window_s": window_s, "settings_from": a.config.as_ref().map_or("flags".to_string(), |p| p.display().to_string()), "method": method, "stop_rule": cfg.sift.stop.to_string(),
            "ensemble": cfg.ensemble, "noise": cfg.noise, "seed": cfg.seed, "wavelet": wavelet.to_string(), "ridge": format!("{ridge:?}").to_lowercase(), "units": a.units,
            "phase_reference": "orders_fft, orders_cwt: window centre, cosine (x = A cos(2 pi f (t - t_c) + phase)); orders_keyphasor: lag in degrees behind the keyphasor mark, 0-360 (x = A cos(k theta - lag), theta the shaft angle from the mark)", "amplitude": "0-pk",
            "windows": ws, "skipped_tail_samples": x.len() - windows * n});
        println!("{}", serde_json::to_string_pretty(&j)?);
    } else {
        for (w, ((r, b), kp)) in results.iter().zip(&bearings).zip(&keyphasor).enumerate() {
            print_window(w, w as f64 * len_s, len_s, r, &a.units);
            if let Some((revs, o)) = kp {
                let v: Vec<String> = o
                    .iter()
                    .map(|(k, amp, lag)| format!("{k}X {amp:.5e} lag {lag:.1} deg"))
                    .collect();
                println!(
                    "  against the keyphasor ({revs} revolutions): {}",
                    v.join(", ")
                );
            }
            if let Some(b) = b {
                print_bearing(b, r.line_db_2x);
            }
        }
    }
    let fmin = (0.25 * results[0].speed_hz).max(1.0);
    let fmax = (0.4 * rate).min(1500.0);
    let grid = frequency_grid(fmin, fmax, 128, true);
    let mut planner = FftPlanner::<f32>::new();
    let plan = CwtPlan::<f32>::new(n, rate, &grid, wavelet, Padding::Reflect, &mut planner)?;
    let mut scratch = CwtScratch::default();
    if let Some(path) = &a.spectrum {
        let mut f = std::io::BufWriter::new(
            std::fs::File::create(path)
                .with_context(|| format!("{}: cannot create", path.display()))?,
        );
        writeln!(f, "window,freq_hz,cwt_raw,cwt_rotor_band,fft_raw")?;
        for (w, r) in results.iter().enumerate() {
            let seg = &x[w * n..(w + 1) * n];
            let raw = plan.row_mean_abs(seg, &mut scratch);
            let band = plan.row_mean_abs(&r.band, &mut scratch);
            let ws = WindowedSignal::new(seg, rate);
            for (k, fr) in grid.iter().enumerate() {
                writeln!(
                    f,
                    "{w},{fr:.6},{:.6e},{:.6e},{:.6e}",
                    raw[k],
                    band[k],
                    ws.phasor(*fr).norm()
                )?;
            }
        }
        f.flush()?;
        if !a.json {
            println!(
                "wrote the spectra of {windows} window(s) to {}",
                path.display()
            );
        }
    }
    if let Some(path) = &a.scalogram {
        let w = a.plot_window;
        if w >= windows {
            bail!("--plot-window {w}: the file has {windows} window(s)");
        }
        let seg = &x[w * n..(w + 1) * n];
        let cols = 800.min(n);
        let mut raw = vec![0.0f32; grid.len() * n];
        plan.magnitudes(seg, &mut raw, &mut scratch);
        let mut band = vec![0.0f32; grid.len() * n];
        plan.magnitudes(&results[w].band, &mut band, &mut scratch);
        let coi_cols: Vec<usize> = plan
            .coi_samples()
            .iter()
            .map(|&c| (c * cols).div_ceil(n))
            .collect();
        let (t0, t1) = (w as f64 * len_s, (w + 1) as f64 * len_s);
        let chosen: Vec<usize> = results[w].selection.chosen.iter().map(|i| i + 1).collect();
        let raw_d = downsample_rows(&raw, grid.len(), n, cols);
        let band_d = downsample_rows(&band, grid.len(), n, cols);
        let panels = [
            Panel {
                title: format!(
                    "raw signal, window {w} ({:.0} rpm)",
                    results[w].speed_hz * 60.0
                ),
                freqs_hz: &grid,
                values: &raw_d,
                cols,
                t0_s: t0,
                t1_s: t1,
                coi_cols: coi_cols.clone(),
            },
            Panel {
                title: format!("rotor band: IMFs {chosen:?}"),
                freqs_hz: &grid,
                values: &band_d,
                cols,
                t0_s: t0,
                t1_s: t1,
                coi_cols,
            },
        ];
        scalogram_png(path, &panels, &a.units)?;
        if !a.json {
            println!(
                "wrote the scalogram of window {w} to {} (faded: inside the cone of influence)",
                path.display()
            );
        }
    }
    Ok(())
}
