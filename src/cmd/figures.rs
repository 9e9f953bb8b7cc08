//! The figures of a run directory, for `rotorwatch report` (all of them, with an index.html)
//! and `rotorwatch plot` (one kind, optionally one channel).
//!
//! From the results files: the 2X trend against time and, when the speed moved, against rpm;
//! the steady 2X polar with the acceptance ellipse and the danger boundary (the decision rule,
//! drawn); each channel's last transient as Bode (2X/3X against the baseline transient's
//! tolerance band, 1X, phase lag) and polar plots; the waterfall of the CWT spectra along time
//! or speed, orders marked. From the raw files, for the window of the first raised alert (else
//! the last window): scalograms, IMFs, and the orbit raw, in the rotor band and filtered to 1X
//! with the keyphasor marks and the direction of travel. The first bearing alert's envelope
//! spectrum.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use clap::{Args, ValueEnum};
use rotorwatch::config::DaemonConfig;
use rotorwatch::dsp::analysis::{Speed, WindowAnalyzer};
use rotorwatch::dsp::cwt::{frequency_grid, CwtPlan, CwtScratch, Morlet, Padding};
use rotorwatch::dsp::orders::SpeedSource;
use rotorwatch::dsp::select::SelectConfig;
use rotorwatch::plot::{self, LineChart, Panel, Series, Waterfall, WaterfallRow};
use rotorwatch::recording::index::{files_of, FileKind};
use rotorwatch::recording::RawMessage;
use rotorwatch::units::{Amplitude, Unit};
use rustfft::num_complex::Complex;
use rustfft::FftPlanner;
use serde_json::Value;

pub type Topics = BTreeMap<String, Vec<(u64, Value)>>;

/// One kind of figure.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Figure {
    /// 2X against time (and against rpm when the speed moved), baseline and boundaries.
    Trend,
    /// The steady 2X vector path around its baseline, with the acceptance ellipse and danger boundary.
    Polar,
    /// Each channel's last transient: Bode amplitude (2X/3X against the baseline's band, 1X), phase lag, and 2X polar.
    Bode,
    /// CWT spectra along time or speed, orders 1X..4X marked.
    Waterfall,
    /// Scalograms of the raw signal and the rotor band for one window.
    Scalogram,
    /// The IMFs of that window, the rotor band marked.
    Imfs,
    /// The orbit of an x/y pair: raw, rotor band, and filtered to 1X, keyphasor marks and direction.
    Orbit,
    /// The first bearing alert's envelope spectrum.
    Envelope,
}

pub const ALL: [Figure; 8] = [
    Figure::Trend,
    Figure::Polar,
    Figure::Bode,
    Figure::Waterfall,
    Figure::Scalogram,
    Figure::Imfs,
    Figure::Orbit,
    Figure::Envelope,
];

#[derive(Args, Debug)]
pub struct PlotArgs {
    /// Run directory (its index.json lists the results and raw files).
    pub run_dir: PathBuf,
    /// Which figure.
    #[arg(long, value_enum)]
    pub figure: Figure,
    /// Only this channel (default: every channel that has the figure).
    #[arg(long)]
    pub channel: Option<String>,
    /// Output directory for the PNGs.
    #[arg(short = 'o', long)]
    pub out: PathBuf,
    /// Amplitude convention of the figures (default: the run's `display.amplitude`).
    #[arg(long, value_enum)]
    pub amplitude: Option<Amplitude>,
}

pub fn plot_cmd(a: PlotArgs) -> Result<()> {
    let run = RunData::load(&a.run_dir)?.with_amplitude(a.amplitude);
    std::fs::create_dir_all(&a.out)
        .with_context(|| format!("{}: cannot create", a.out.display()))?;
    let figs = draw(&run, &a.out, &[a.figure], a.channel.as_deref())?;
    if figs.is_empty() {
        let name = a
            .figure
            .to_possible_value()
            .map_or_else(|| format!("{:?}", a.figure), |v| v.get_name().to_string());
        bail!(
            "{}: no {name} figure to draw{} (see `rotorwatch plot --help` for what each needs)",
            a.run_dir.display(),
            a.channel
                .as_ref()
                .map_or(String::new(), |c| format!(" for channel {c}"))
        );
    }
    for (file, caption) in &figs {
        println!("{}: {caption}", a.out.join(file).display());
    }
    Ok(())
}

/// The label and factor of amplitudes in figures: the display unit and the convention, always
/// named ("um 0-pk", "um pk-pk").
fn amplitude_label(unit: &Unit) -> (String, f64) {
    let (label, k) = unit.amplitude_display();
    match unit.amplitude {
        Amplitude::ZeroPeak => (format!("{label} 0-pk"), k),
        Amplitude::PeakPeak => (label, k),
    }
}

/// What a run directory's results files say, read once.
pub struct RunData {
    pub run_dir: PathBuf,
    pub topics: Topics,
    /// The source clock's origin, ns: windows carry their span from it (s) and their end as
    /// log time (Unix ns for live and twin runs), so figures count seconds from the source's start.
    pub origin_ns: u64,
    pub meta: BTreeMap<String, String>,
    /// The run's configuration (its metadata), else the defaults.
    pub config: DaemonConfig,
    /// How amplitudes are drawn and printed (the run's `display.amplitude` unless overridden).
    pub amplitude: Amplitude,
}

impl RunData {
    pub fn load(run: &Path) -> Result<Self> {
        let topics = read_topics(run)?;
        let origin_ns = topics
            .get("/windows")
            .and_then(|w| w.first())
            .map_or(0, |(t, w)| {
                t.saturating_sub((w["end_s"].as_f64().unwrap_or(0.0) * 1e9).round() as u64)
            });
        let meta = run_metadata(run);
        let config = meta
            .get("config")
            .and_then(|c| DaemonConfig::parse(c, "the run's recorded configuration").ok())
            .unwrap_or_default();
        let amplitude = config.display.amplitude;
        Ok(Self {
            run_dir: run.into(),
            topics,
            origin_ns,
            meta,
            config,
            amplitude,
        })
    }

    /// Draws and prints amplitudes in `a` when given.
    pub fn with_amplitude(mut self, a: Option<Amplitude>) -> Self {
        self.amplitude = a.unwrap_or(self.amplitude);
        self
    }

    /// Seconds from the source's start of a log time.
    pub fn t(&self, log_ns: u64) -> f64 {
        (log_ns as i128 - self.origin_ns as i128) as f64 * 1e-9
    }

    pub fn alerts(&self) -> Vec<&Value> {
        self.topics
            .get("/alerts")
            .map(|v| v.iter().map(|x| &x.1).collect())
            .unwrap_or_default()
    }

    pub fn raised(&self) -> Vec<&Value> {
        self.alerts()
            .into_iter()
            .filter(|x| x["kind"] == "raised")
            .collect()
    }

    /// The unit of channel `ch` as its tracker records name it (metres for records from before
    /// units were recorded, and for channels without records).
    pub fn unit_of(&self, ch: &str) -> Unit {
        self.topics
            .get(&format!("/tracker/{ch}"))
            .and_then(|r| r.first())
            .and_then(|r| r.1["units"].as_str())
            .map_or_else(Unit::metre, Unit::parse)
            .with_amplitude(self.amplitude)
    }

    /// Channels with tracker records, filtered to `only`.
    fn channels(&self, only: Option<&str>) -> Vec<String> {
        self.topics
            .keys()
            .filter_map(|t| t.strip_prefix("/tracker/"))
            .filter(|c| only.is_none_or(|o| o == *c))
            .map(String::from)
            .collect()
    }

    fn done_windows(&self) -> Vec<&Value> {
        self.topics
            .get("/windows")
            .map(|v| {
                v.iter()
                    .map(|x| &x.1)
                    .filter(|w| w["status"] == "done")
                    .collect()
            })
            .unwrap_or_default()
    }
}

/// Every JSON message of a run's results files (in index order), by topic, with its log time.
fn read_topics(run: &Path) -> Result<Topics> {
    let mut out: Topics = BTreeMap::new();
    for path in files_of(run, FileKind::Results)? {
        let data =
            std::fs::read(&path).with_context(|| format!("{}: cannot read", path.display()))?;
        for m in mcap::MessageStream::new(&data)
            .with_context(|| format!("{}: not an MCAP file", path.display()))?
        {
            let m = m.with_context(|| format!("{}: damaged", path.display()))?;
            if let Ok(v) = serde_json::from_slice::<Value>(&m.data) {
                out.entry(m.channel.topic.clone())
                    .or_default()
                    .push((m.log_time, v));
            }
        }
    }
    Ok(out)
}

/// The `run` metadata of the run's first results file (source, config, version, start time).
fn run_metadata(run: &Path) -> BTreeMap<String, String> {
    let Some(first) = files_of(run, FileKind::Results)
        .ok()
        .and_then(|f| f.into_iter().next())
    else {
        return BTreeMap::new();
    };
    let Ok(data) = std::fs::read(&first) else {
        return BTreeMap::new();
    };
    let Ok(reader) = mcap::read::LinearReader::new(&data) else {
        return BTreeMap::new();
    };
    for r in reader.flatten() {
        if let mcap::records::Record::Metadata(m) = r {
            if m.name == "run" {
                return m.metadata;
            }
        }
    }
    BTreeMap::new()
}

/// The rate, each channel's samples and the keyphasor marks of a span of a raw recording.
type RawSpan = (f64, BTreeMap<String, Vec<f64>>, Vec<f64>);

/// Samples of every channel of a run's raw recording in [t0, t1) s from `origin_ns`, and the
/// keyphasor marks in it (s from `origin_ns`).
fn raw_window(files: &[PathBuf], origin_ns: u64, t0: f64, t1: f64) -> Result<RawSpan> {
    let mut rate = 0.0;
    let mut out: BTreeMap<String, Vec<f64>> = BTreeMap::new();
    let mut marks = Vec::new();
    let mut damage = Vec::new();
    let s = |ns: u64| (ns as i128 - origin_ns as i128) as f64 * 1e-9;
    for path in files {
        damage.extend(rotorwatch::recording::read_intact(path, |m| match m {
            RawMessage::Block { block, .. } => {
                rate = block.sample_rate_hz;
                let s0 = s(block.first_sample_time_ns);
                for (i, v) in block.samples.iter().enumerate() {
                    let t = s0 + i as f64 / rate;
                    if t >= t0 - 0.5 / rate && t < t1 - 0.5 / rate {
                        out.entry(block.sensor.clone()).or_default().push(*v as f64);
                    }
                }
            }
            RawMessage::Speed { speed, .. } => marks.extend(
                speed
                    .keyphasor_times_ns
                    .iter()
                    .map(|&m| s(m))
                    .filter(|m| (t0..t1).contains(m)),
            ),
        })?);
    }
    for e in &damage {
        // A raw recording cut by a kill -9 or with a damaged chunk: its intact part still draws.
        eprintln!("warning: {e}");
    }
    marks.sort_by(f64::total_cmp);
    marks.dedup();
    Ok((rate, out, marks))
}

fn chart<'a>(
    title: &'a str,
    x_desc: &'a str,
    y_desc: &'a str,
    series: Vec<Series>,
    markers: Vec<(f64, f64, String)>,
) -> LineChart<'a> {
    LineChart {
        title,
        x_desc,
        y_desc,
        series,
        scatter: vec![],
        markers,
        x_range: None,
        y_range: None,
        equal_axes: false,
    }
}

/// Points of the ellipse with semi-axes `a`, `b` (major axis at `angle_deg`) about `c`.
fn ellipse(c: (f64, f64), a: f64, b: f64, angle_deg: f64) -> Vec<(f64, f64)> {
    let (s, co) = angle_deg.to_radians().sin_cos();
    (0..=120)
        .map(|i| {
            let t = i as f64 / 120.0 * std::f64::consts::TAU;
            let (x, y) = (a * t.cos(), b * t.sin());
            (c.0 + co * x - s * y, c.1 + s * x + co * y)
        })
        .collect()
}

/// An arrowhead at `p[i]` pointing along the path (its size a fraction of the path's extent).
fn arrowhead(p: &[(f64, f64)], i: usize) -> Vec<(f64, f64)> {
    if p.len() < 3 {
        return vec![];
    }
    let i = i.clamp(1, p.len() - 2);
    let (dx, dy) = (p[i + 1].0 - p[i - 1].0, p[i + 1].1 - p[i - 1].1);
    let n = dx.hypot(dy);
    if n == 0.0 {
        return vec![];
    }
    let extent = p
        .iter()
        .fold(0.0f64, |m, q| m.max(q.0.abs()).max(q.1.abs()));
    let len = 0.18 * extent;
    let (ux, uy) = (dx / n, dy / n);
    let back = |turn: f64| {
        let (s, c) = turn.to_radians().sin_cos();
        (
            p[i].0 - len * (c * ux - s * uy),
            p[i].1 - len * (s * ux + c * uy),
        )
    };
    vec![back(28.0), p[i], back(-28.0)]
}

/// `x` band-passed to `lo_hz..hi_hz` in the frequency domain (a raised-cosine edge of 20 % of
/// the band each side), the mean removed.
fn band_pass(x: &[f64], rate_hz: f64, lo_hz: f64, hi_hz: f64) -> Vec<f64> {
    let n = x.len();
    let mut buf: Vec<Complex<f64>> = x.iter().map(|&v| Complex::new(v, 0.0)).collect();
    let mut planner = FftPlanner::<f64>::new();
    planner.plan_fft_forward(n).process(&mut buf);
    let edge = 0.2 * (hi_hz - lo_hz).max(rate_hz / n as f64);
    for (k, c) in buf.iter_mut().enumerate() {
        let f = k.min(n - k) as f64 * rate_hz / n as f64;
        let g = if f < lo_hz - edge || f > hi_hz + edge {
            0.0
        } else if f < lo_hz {
            0.5 * (1.0 + ((lo_hz - f) / edge * std::f64::consts::PI).cos())
        } else if f > hi_hz {
            0.5 * (1.0 + ((f - hi_hz) / edge * std::f64::consts::PI).cos())
        } else {
            1.0
        };
        *c *= g / n as f64;
    }
    planner.plan_fft_inverse(n).process(&mut buf);
    buf.iter().map(|c| c.re).collect()
}

/// Draws the figures of `which` for `only` (or every channel) into `out`: (file, caption).
pub fn draw(
    run: &RunData,
    out: &Path,
    which: &[Figure],
    only: Option<&str>,
) -> Result<Vec<(String, String)>> {
    let mut figures = Vec::new();
    for &f in which {
        match f {
            Figure::Trend => trend(run, out, only, &mut figures)?,
            Figure::Polar => polar_steady(run, out, only, &mut figures)?,
            Figure::Bode => transients(run, out, only, &mut figures)?,
            Figure::Waterfall => waterfall(run, out, only, &mut figures)?,
            Figure::Envelope => envelope(run, out, only, &mut figures)?,
            Figure::Scalogram | Figure::Imfs | Figure::Orbit => {}
        }
    }
    let window: Vec<Figure> = which
        .iter()
        .copied()
        .filter(|f| matches!(f, Figure::Scalogram | Figure::Imfs | Figure::Orbit))
        .collect();
    if !window.is_empty() {
        window_detail(run, out, &window, only, &mut figures)?;
    }
    Ok(figures)
}

/// The speed span of a channel's records, rpm: a trend against rpm when it exceeds two bands.
fn rpm_span(recs: &[(u64, Value)]) -> f64 {
    let rpm = recs
        .iter()
        .filter_map(|r| r.1["rpm"].as_f64())
        .filter(|r| *r > 0.0);
    let (lo, hi) = rpm.fold((f64::INFINITY, 0.0f64), |(a, b), r| (a.min(r), b.max(r)));
    (hi - lo).max(0.0)
}

fn trend(
    run: &RunData,
    out: &Path,
    only: Option<&str>,
    figures: &mut Vec<(String, String)>,
) -> Result<()> {
    let danger = run.config.tracker.danger_factor;
    for ch in run.channels(only) {
        let recs = &run.topics[&format!("/tracker/{ch}")];
        let unit = run.unit_of(&ch);
        let (label, k) = amplitude_label(&unit);
        let shown = |v: &Value| v.as_f64().map(|x| x * k);
        let pts = |key: &str, f: f64| -> Vec<(f64, f64)> {
            recs.iter()
                .filter_map(|r| shown(&r.1[key]).map(|v| (run.t(r.0), v * f)))
                .collect()
        };
        let raised: Vec<&Value> = run
            .raised()
            .into_iter()
            .filter(|x| x["channel"] == ch.as_str())
            .collect();
        let markers = raised
            .iter()
            .map(|x| {
                (
                    x["end_s"].as_f64().unwrap_or(0.0),
                    x["deviation"].as_f64().unwrap_or(0.0) * k,
                    format!(" {}", x["level"].as_str().unwrap_or("")),
                )
            })
            .collect();
        let file = format!("trend_{ch}.png");
        let series = vec![
            Series {
                label: "2X amplitude".into(),
                points: pts("amp_2x", 1.0),
                color: plot::GREEN_,
            },
            Series {
                label: "baseline 2X".into(),
                points: pts("baseline_2x", 1.0),
                color: plot::GREY_,
            },
            Series {
                label: "2X vector change".into(),
                points: pts("deviation", 1.0),
                color: plot::BLUE_,
            },
            Series {
                label: "alert boundary in its direction".into(),
                points: pts("radius", 1.0),
                color: plot::ORANGE_,
            },
            Series {
                label: "danger boundary".into(),
                points: pts("radius", danger),
                color: plot::RED_,
            },
        ];
        plot::line_chart_png(
            &out.join(&file),
            &chart(
                &format!("{ch}: 2X of the rotor band against its baseline"),
                "time (s, window end)",
                &format!("2X ({label})"),
                series,
                markers,
            ),
        )?;
        figures.push((file, format!("{ch}: 2X amplitude and baseline, the 2X vector's change from its baseline against the alert and danger radii; dots are raised alerts")));
        // Against speed when the speed moved: a 2X that rises with speed is not a crack's.
        let span = rpm_span(recs);
        if span > 2.0 * run.config.tracker.band_rpm {
            let by_rpm = |key: &str| -> Vec<(f64, f64)> {
                recs.iter()
                    .filter_map(|r| Some((r.1["rpm"].as_f64()?, shown(&r.1[key])?)))
                    .collect()
            };
            let markers = raised
                .iter()
                .map(|x| {
                    (
                        x["rpm"].as_f64().unwrap_or(0.0),
                        x["amp_2x"].as_f64().unwrap_or(0.0) * k,
                        format!(" {}", x["level"].as_str().unwrap_or("")),
                    )
                })
                .collect();
            let file = format!("trend_rpm_{ch}.png");
            let (title, yd) = (
                format!("{ch}: 2X against speed, one dot per window"),
                format!("2X ({label})"),
            );
            let mut lc = chart(&title, "speed (rpm)", &yd, vec![], markers);
            lc.scatter = vec![
                Series {
                    label: "2X amplitude".into(),
                    points: by_rpm("amp_2x"),
                    color: plot::GREEN_,
                },
                Series {
                    label: "baseline 2X of the band".into(),
                    points: by_rpm("baseline_2x"),
                    color: plot::GREY_,
                },
            ];
            plot::line_chart_png(&out.join(&file), &lc)?;
            figures.push((file, format!("{ch}: the trend against speed (the speed spanned {span:.0} rpm): each window's 2X and its band's baseline 2X (the 1X is in the Bode plots); dots are raised alerts")));
        }
    }
    Ok(())
}

/// The 2X vector (re, im) of a tracker record's baseline, in display units.
fn baseline_vec(r: &Value, k: f64) -> Option<(f64, f64)> {
    let (a, p) = (
        r["baseline_2x"].as_f64()?,
        r["baseline_2x_phase_deg"].as_f64()?.to_radians(),
    );
    Some((a * p.cos() * k, a * p.sin() * k))
}

fn polar_steady(
    run: &RunData,
    out: &Path,
    only: Option<&str>,
    figures: &mut Vec<(String, String)>,
) -> Result<()> {
    let danger = run.config.tracker.danger_factor;
    for ch in run.channels(only) {
        let recs = &run.topics[&format!("/tracker/{ch}")];
        let unit = run.unit_of(&ch);
        let (label, k) = amplitude_label(&unit);
        // The band of the last judged window: its baseline and boundary.
        let Some(last) = recs.iter().rev().find(|r| r.1["acceptance"].is_object()) else {
            continue;
        };
        let (Some(c), acc) = (baseline_vec(&last.1, k), &last.1["acceptance"]) else {
            continue;
        };
        let (a, b, ang) = (
            acc["semi_major"].as_f64().unwrap_or(0.0) * k,
            acc["semi_minor"].as_f64().unwrap_or(0.0) * k,
            acc["angle_deg"].as_f64().unwrap_or(0.0),
        );
        let same = |r: &&(u64, Value)| baseline_vec(&r.1, k) == Some(c);
        let path: Vec<(f64, f64)> = recs
            .iter()
            .filter(same)
            .filter_map(|r| Some((r.1["v2"][0].as_f64()? * k, r.1["v2"][1].as_f64()? * k)))
            .collect();
        let raised_at: Vec<f64> = run
            .raised()
            .iter()
            .filter(|x| x["channel"] == ch.as_str())
            .filter_map(|x| x["end_s"].as_f64())
            .collect();
        let raised: Vec<(f64, f64, String)> = recs
            .iter()
            .filter(same)
            .filter(|r| raised_at.iter().any(|e| (e - run.t(r.0)).abs() < 1e-3))
            .filter_map(|r| {
                Some((
                    r.1["v2"][0].as_f64()? * k,
                    r.1["v2"][1].as_f64()? * k,
                    format!(" {}", r.1["level"].as_str().unwrap_or("")),
                ))
            })
            .collect();
        let rpm = last.1["rpm"].as_f64().unwrap_or(0.0);
        let mut markers = vec![(c.0, c.1, " baseline".to_string())];
        markers.extend(raised);
        let series = vec![
            Series {
                label: "alert boundary (acceptance ellipse)".into(),
                points: ellipse(c, a, b, ang),
                color: plot::ORANGE_,
            },
            Series {
                label: format!("danger boundary ({danger} x)"),
                points: ellipse(c, danger * a, danger * b, ang),
                color: plot::RED_,
            },
            // The origin, so the vector's length reads off the plot.
            Series {
                label: String::new(),
                points: vec![(0.0, 0.0), (c.0, c.1)],
                color: plot::GREY_,
            },
        ];
        let file = format!("polar_steady_{ch}.png");
        let (title, xd, yd) = (
            format!("{ch}: 2X polar at {rpm:.0} rpm against the learned baseline"),
            format!("2X re ({label})"),
            format!("2X im ({label})"),
        );
        let mut lc = chart(&title, &xd, &yd, series, markers);
        // The windows the band was learned from (no baseline yet, at the band's speed).
        let half = 0.5 * run.config.tracker.band_rpm;
        let learning: Vec<(f64, f64)> = recs
            .iter()
            .filter(|r| {
                r.1["level"] == "learning"
                    && r.1["rpm"].as_f64().is_some_and(|x| (x - rpm).abs() <= half)
            })
            .filter_map(|r| Some((r.1["v2"][0].as_f64()? * k, r.1["v2"][1].as_f64()? * k)))
            .collect();
        lc.scatter = vec![
            Series {
                label: "learning windows".into(),
                points: learning,
                color: plot::GREY_,
            },
            Series {
                label: "2X vector per judged window".into(),
                points: path.clone(),
                color: plot::BLUE_,
            },
        ];
        lc.equal_axes = true;
        plot::line_chart_png(&out.join(&file), &lc)?;
        figures.push((file, format!("{ch}: the decision rule, drawn: the 2X vector of the {} windows judged in the {rpm:.0} rpm band (phase against the window's reference), grey the windows it was learned from, its learned baseline (grey line from the origin), the acceptance ellipse (alert when the vector leaves it) and the danger boundary ({danger} times it); labelled dots are raised alerts", path.len())));
    }
    Ok(())
}

fn transients(
    run: &RunData,
    out: &Path,
    only: Option<&str>,
    figures: &mut Vec<(String, String)>,
) -> Result<()> {
    for (topic, recs) in run
        .topics
        .iter()
        .filter(|(t, _)| t.starts_with("/transient/"))
    {
        let Some((_, rec)) = recs.last() else {
            continue;
        };
        let ch = topic.trim_start_matches("/transient/");
        if only.is_some_and(|o| o != ch) {
            continue;
        }
        let unit = run.unit_of(ch);
        let (label, k) = amplitude_label(&unit);
        let bins = rec["bins"].as_array().cloned().unwrap_or_default();
        let vec = |b: &Value, key: &str| {
            (
                b[key][0].as_f64().unwrap_or(0.0) * k,
                b[key][1].as_f64().unwrap_or(0.0) * k,
            )
        };
        let amp = |key: &str| {
            bins.iter()
                .map(|b| {
                    let (re, im) = vec(b, key);
                    (b["rpm"].as_f64().unwrap_or(0.0), re.hypot(im))
                })
                .collect::<Vec<_>>()
        };
        // Phase lag unwrapped along the speed (a line, not a comb of 0/360 jumps), its start
        // within (-180, 180].
        let lag = |key: &str| {
            let mut out: Vec<(f64, f64)> = Vec::with_capacity(bins.len());
            for b in &bins {
                let (re, im) = vec(b, key);
                let mut p = -im.atan2(re).to_degrees();
                if let Some(&(_, q)) = out.last() {
                    p += 360.0 * ((q - p) / 360.0).round();
                }
                out.push((b["rpm"].as_f64().unwrap_or(0.0), p));
            }
            let shift = out.first().map_or(0.0, |f| 360.0 * (f.1 / 360.0).round());
            out.into_iter()
                .map(|(r, p)| (r, p - shift))
                .collect::<Vec<_>>()
        };
        let dir = rec["direction"].as_str().unwrap_or("").replace('_', "-");
        let verdict = &rec["verdict"];
        let half = verdict["half_critical"]["rpm"].as_f64();
        let file = format!("bode_{ch}.png");
        let markers = half
            .map(|r| {
                vec![(
                    r,
                    verdict["half_critical"]["amp_2x"].as_f64().unwrap_or(0.0) * k,
                    " half critical".to_string(),
                )]
            })
            .unwrap_or_default();
        // Against the baseline transient when it was judged: the 2X as judged (slow-roll
        // compensated when configured) inside the baseline's tolerance band.
        let judged: Vec<&Value> = verdict["bins"]
            .as_array()
            .map(|v| v.iter().collect())
            .unwrap_or_default();
        let jb = |f: &dyn Fn(&Value) -> f64| {
            judged
                .iter()
                .map(|b| (b["rpm"].as_f64().unwrap_or(0.0), f(b) * k))
                .collect::<Vec<_>>()
        };
        let num = |b: &Value, key: &str| b[key].as_f64().unwrap_or(0.0);
        let (series, against) = if judged.is_empty() {
            (vec![Series { label: "2X".into(), points: amp("v2"), color: plot::RED_ }, Series { label: "3X".into(), points: amp("v3"), color: plot::GREY_ }], String::from("no baseline transient to judge it against (it became the baseline, or none was learned)"))
        } else {
            (
                vec![
                    Series { label: "2X (as judged)".into(), points: jb(&|b| num(b, "amp_2x")), color: plot::RED_ },
                    Series { label: "baseline 2X".into(), points: jb(&|b| num(b, "baseline_2x")), color: plot::GREEN_ },
                    Series { label: "baseline +- tolerance".into(), points: jb(&|b| num(b, "baseline_2x") + num(b, "tolerance")), color: plot::ORANGE_ },
                    Series { label: String::new(), points: jb(&|b| (num(b, "baseline_2x") - num(b, "tolerance")).max(0.0)), color: plot::ORANGE_ },
                    Series { label: "3X".into(), points: amp("v3"), color: plot::GREY_ },
                ],
                format!("against the healthy {dir}'s 2X and its tolerance band (a bin departs when its 2X vector is further than the tolerance from the baseline's){}", verdict["departs_rpm"].as_f64().map_or(String::from("; it never departs"), |r| format!("; it departs at {r:.0} rpm"))),
            )
        };
        plot::line_chart_png(
            &out.join(&file),
            &chart(
                &format!("{ch}: Bode plot of the {dir}, 2X and 3X amplitude"),
                "speed (rpm)",
                &format!("amplitude ({label})"),
                series,
                markers,
            ),
        )?;
        figures.push((file, format!("{ch}: Bode amplitude of the {dir}, 2X and 3X per {} rpm bin, from each revolution against the keyphasor, {against}{}", rec["bin_rpm"], half.map_or(String::new(), |r| format!("; the dot marks the 2X read near half the first critical, {r:.0} rpm")))));
        let file = format!("bode_1x_{ch}.png");
        plot::line_chart_png(
            &out.join(&file),
            &chart(
                &format!("{ch}: Bode plot of the {dir}, 1X amplitude"),
                "speed (rpm)",
                &format!("amplitude ({label})"),
                vec![Series {
                    label: "1X".into(),
                    points: amp("v1"),
                    color: plot::BLUE_,
                }],
                vec![],
            ),
        )?;
        figures.push((
            file,
            format!("{ch}: Bode amplitude of the {dir}, 1X: its peak is the first critical speed"),
        ));
        let file = format!("bode_phase_{ch}.png");
        plot::line_chart_png(
            &out.join(&file),
            &chart(
                &format!("{ch}: Bode plot of the {dir}, phase lag"),
                "speed (rpm)",
                "phase lag (deg, unwrapped)",
                vec![
                    Series {
                        label: "1X".into(),
                        points: lag("v1"),
                        color: plot::BLUE_,
                    },
                    Series {
                        label: "2X".into(),
                        points: lag("v2"),
                        color: plot::RED_,
                    },
                ],
                vec![],
            ),
        )?;
        figures.push((file, format!("{ch}: Bode phase lag of the {dir} (degrees the vibration peak lags the keyphasor mark, per order)")));
        let file = format!("polar_{ch}.png");
        let path: Vec<(f64, f64)> = bins.iter().map(|b| vec(b, "v2")).collect();
        let ends = [bins.first(), bins.last()]
            .iter()
            .flatten()
            .map(|b| {
                let (re, im) = vec(b, "v2");
                (
                    re,
                    im,
                    format!(" {:.0} rpm", b["rpm"].as_f64().unwrap_or(0.0)),
                )
            })
            .collect();
        let (xd, yd) = (format!("2X re ({label})"), format!("2X im ({label})"));
        let title = format!("{ch}: polar plot of the 2X through the {dir}");
        let mut lc = chart(
            &title,
            &xd,
            &yd,
            vec![Series {
                label: "2X vector per speed bin".into(),
                points: path,
                color: plot::RED_,
            }],
            ends,
        );
        lc.equal_axes = true;
        plot::line_chart_png(&out.join(&file), &lc)?;
        figures.push((file, format!("{ch}: the 2X vector's path through the {dir} (phase against the keyphasor), its first and last speed marked")));
    }
    Ok(())
}

/// At most this many spectra in a waterfall (evenly picked from a long run).
const WATERFALL_ROWS: usize = 400;

fn waterfall(
    run: &RunData,
    out: &Path,
    only: Option<&str>,
    figures: &mut Vec<(String, String)>,
) -> Result<()> {
    for ch in run.channels(only) {
        let Some(spectra) = run.topics.get(&format!("/spectrum/{ch}")) else {
            continue;
        };
        let tracker = &run.topics[&format!("/tracker/{ch}")];
        let rpm_at = |t: u64| {
            tracker
                .iter()
                .find(|r| r.0 == t)
                .and_then(|r| r.1["rpm"].as_f64())
        };
        let unit = run.unit_of(&ch);
        let (label, k) = amplitude_label(&unit);
        let step = spectra.len().div_ceil(WATERFALL_ROWS).max(1);
        let picked: Vec<(f64, f64, Vec<f64>, Vec<f64>)> = spectra
            .iter()
            .step_by(step)
            .filter_map(|(t, s)| {
                let f: Vec<f64> = s["freqs_hz"]
                    .as_array()?
                    .iter()
                    .filter_map(Value::as_f64)
                    .collect();
                let v: Vec<f64> = s["cwt_raw"]
                    .as_array()?
                    .iter()
                    .filter_map(Value::as_f64)
                    .map(|v| v * k)
                    .collect();
                Some((run.t(*t), rpm_at(*t)?, f, v))
            })
            .collect();
        if picked.len() < 2 {
            continue;
        }
        // Along speed when it moved (a run-up's orders are then vertical lines), else time.
        let by_rpm = rpm_span(tracker) > 2.0 * run.config.tracker.band_rpm;
        let mut rows: Vec<(f64, f64, Vec<f64>, Vec<f64>)> = picked
            .into_iter()
            .map(|(t, r, f, v)| (if by_rpm { r } else { t }, r, f, v))
            .collect();
        rows.sort_by(|a, b| a.0.total_cmp(&b.0));
        let ys: Vec<f64> = rows.iter().map(|r| r.0).collect();
        let edge = |i: usize| {
            if i == 0 {
                ys[0] - 0.5 * (ys[1] - ys[0])
            } else if i == ys.len() {
                ys[i - 1] + 0.5 * (ys[i - 1] - ys[i - 2])
            } else {
                0.5 * (ys[i - 1] + ys[i])
            }
        };
        let orders = (1..=4)
            .map(|o| {
                (
                    format!("{o}X"),
                    rows.iter().map(|r| (o as f64 * r.1 / 60.0, r.0)).collect(),
                )
            })
            .collect();
        let wf_rows = rows
            .iter()
            .enumerate()
            .map(|(i, r)| WaterfallRow {
                y0: edge(i),
                y1: edge(i + 1).max(edge(i) + 1e-9),
                freqs_hz: r.2.clone(),
                values: r.3.clone(),
            })
            .collect();
        let file = format!("waterfall_{ch}.png");
        let title = format!(
            "{ch}: waterfall of the raw signal's CWT spectrum, {}",
            if by_rpm { "along speed" } else { "along time" }
        );
        plot::waterfall_png(
            &out.join(&file),
            &Waterfall {
                title: &title,
                y_desc: if by_rpm {
                    "speed (rpm)"
                } else {
                    "time (s, window end)"
                },
                unit: &label,
                rows: wf_rows,
                orders,
            },
        )?;
        figures.push((file, format!("{ch}: waterfall of {} window spectra (time-averaged CWT magnitude of the raw signal, 0.25X to 6X) {}; white lines mark the orders 1X to 4X; colour in dB re the largest magnitude", rows.len(), if by_rpm { "sorted by speed" } else { "along time" })));
    }
    Ok(())
}

fn envelope(
    run: &RunData,
    out: &Path,
    only: Option<&str>,
    figures: &mut Vec<(String, String)>,
) -> Result<()> {
    let Some(b) = run
        .alerts()
        .into_iter()
        .find(|x| x["kind"] == "bearing" && only.is_none_or(|o| x["channel"] == o))
    else {
        return Ok(());
    };
    let ch = b["channel"].as_str().unwrap_or("");
    let end_s = b["end_s"].as_f64().unwrap_or(f64::NAN);
    let at = |r: &&(u64, Value)| (run.t(r.0) - end_s).abs() < 1e-3;
    let Some((_, rec)) = run
        .topics
        .get(&format!("/bearing/{ch}"))
        .and_then(|v| v.iter().find(at))
        .filter(|r| r.1["ses"].is_array())
    else {
        return Ok(());
    };
    let f1 = rec["rpm"].as_f64().unwrap_or(0.0) / 60.0;
    let df = rec["ses_df_hz"].as_f64().unwrap_or(1.0);
    let ses: Vec<f64> = rec["ses"]
        .as_array()
        .into_iter()
        .flatten()
        .filter_map(|v| v.as_f64())
        .collect();
    if f1 <= 0.0 || ses.is_empty() {
        return Ok(());
    }
    let points: Vec<(f64, f64)> = ses
        .iter()
        .enumerate()
        .skip(1)
        .map(|(k, &v)| (k as f64 * df / f1, v))
        .collect();
    let top = ses.iter().skip(1).copied().fold(0.0, f64::max);
    let defect = b["defect"].as_str().unwrap_or("");
    let family = rec["families"]
        .as_array()
        .into_iter()
        .flatten()
        .find(|f| f["defect"] == defect);
    let lines: Vec<&Value> = family
        .and_then(|f| f["lines"].as_array())
        .into_iter()
        .flatten()
        .collect();
    // The defect orders first, so the spectrum draws over them.
    let mut series: Vec<Series> = lines
        .iter()
        .map(|l| l["order"].as_f64().unwrap_or(0.0))
        .map(|x| Series {
            label: String::new(),
            points: vec![(x, 0.0), (x, top)],
            color: plot::ORANGE_,
        })
        .collect();
    series.push(Series {
        label: "squared envelope spectrum".into(),
        points,
        color: plot::BLUE_,
    });
    let markers = lines
        .iter()
        .map(|l| {
            let x = l["freq_hz"].as_f64().unwrap_or(0.0) / f1;
            let y = ses
                .get((x * f1 / df).round() as usize)
                .copied()
                .unwrap_or(0.0);
            (
                x,
                y,
                format!(
                    " {} {:.0} dB",
                    l["label"].as_str().unwrap_or(""),
                    l["level_db"].as_f64().unwrap_or(0.0)
                ),
            )
        })
        .collect();
    let file = "envelope.png".to_string();
    let title = format!(
        "{ch}: envelope spectrum at {:.0} s, {} defect (band {:.0}-{:.0} Hz)",
        end_s,
        defect.replace('_', " "),
        rec["band_lo_hz"].as_f64().unwrap_or(0.0),
        rec["band_hi_hz"].as_f64().unwrap_or(0.0)
    );
    let mut lc = chart(
        &title,
        "order of the shaft speed",
        "modulation (of the mean squared envelope)",
        series,
        markers,
    );
    lc.y_range = Some((0.0, top * 1.1));
    plot::line_chart_png(&out.join(&file), &lc)?;
    figures.push((file, format!("{ch}: squared envelope spectrum of the first bearing alert's window; orange lines are the {} defect orders, dots the peaks read there with their level over the local floor", defect.replace('_', " "))));
    Ok(())
}

/// The x/y channel pairs (`<p>_x`, `<p>_y`) among `names`.
fn xy_pair<'a>(names: impl Iterator<Item = &'a String> + Clone) -> Option<(String, String)> {
    names
        .clone()
        .filter_map(|n| n.strip_suffix("_x"))
        .find(|p| names.clone().any(|m| *m == format!("{p}_y")))
        .map(|p| (format!("{p}_x"), format!("{p}_y")))
}

fn window_detail(
    run: &RunData,
    out: &Path,
    which: &[Figure],
    only: Option<&str>,
    figures: &mut Vec<(String, String)>,
) -> Result<()> {
    let raw = files_of(&run.run_dir, FileKind::Raw).unwrap_or_default();
    let windows = run.done_windows();
    let raised = run.raised();
    let span =
        |w: &Value, a: &str, b: &str| (w[a].as_f64().unwrap_or(0.0), w[b].as_f64().unwrap_or(4.0));
    let pick = raised
        .iter()
        .find(|x| only.is_none_or(|o| x["channel"] == o))
        .map(|x| span(x, "start_s", "end_s"))
        .or_else(|| windows.last().map(|w| span(w, "start_s", "end_s")));
    let (false, Some((t0, t1))) = (raw.is_empty(), pick) else {
        return Ok(());
    };
    let (rate, chans, marks) = raw_window(&raw, run.origin_ns, t0, t1)?;
    let speed_rpm = windows
        .iter()
        .find(|w| w["start_s"].as_f64() == Some(t0))
        .and_then(|w| w["speed_rpm"].as_f64())
        .unwrap_or(0.0);
    let tracked: Vec<&String> = chans
        .keys()
        .filter(|n| run.topics.contains_key(&format!("/tracker/{n}")))
        .collect();
    let settings = run.config.validate("the run's configuration")?;
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let analyse = |x: &[f64]| -> Result<rotorwatch::dsp::analysis::WindowAnalysis> {
        let mut an = WindowAnalyzer::new(
            x.len(),
            rate,
            settings.ceemdan(threads),
            SelectConfig::default(),
            Morlet::default(),
        )?;
        let speed = if speed_rpm > 0.0 {
            Speed::Known {
                hz: speed_rpm / 60.0,
                source: SpeedSource::Channel,
            }
        } else {
            Speed::Estimate {
                min_hz: 2.0,
                max_hz: 250.0,
            }
        };
        Ok(an.analyze(x, speed, None)?)
    };
    if let Some(name) = tracked
        .iter()
        .find(|n| only.is_none_or(|o| o == n.as_str()))
        .filter(|_| {
            which
                .iter()
                .any(|f| matches!(f, Figure::Scalogram | Figure::Imfs))
        })
    {
        let x = &chans[name.as_str()];
        let w = analyse(x)?;
        let f = w.speed_hz;
        let unit = run.unit_of(name);
        let (label, k) = amplitude_label(&unit);
        if which.contains(&Figure::Scalogram) {
            let freqs = frequency_grid((0.25 * f).max(1.0), (rate / 2.5).min(1200.0), 96, true);
            let plan = CwtPlan::<f32>::new(
                x.len(),
                rate,
                &freqs,
                Morlet::default(),
                Padding::Reflect,
                &mut FftPlanner::new(),
            )?;
            let mut scratch = CwtScratch::default();
            let cols = 800;
            let mut m = vec![0.0f32; freqs.len() * x.len()];
            // In the channel's display unit (um, mm/s, g): the colour bar's 0 dB reads in it.
            let mut panel = |sig: &[f64], title: String| {
                plan.magnitudes(sig, &mut m, &mut scratch);
                (
                    plot::downsample_rows(&m, freqs.len(), x.len(), cols)
                        .into_iter()
                        .map(|v| v * k as f32)
                        .collect::<Vec<f32>>(),
                    title,
                )
            };
            let (raw_v, raw_t) = panel(
                x,
                format!(
                    "{name}: raw signal, {:.1}-{:.1} s, {:.0} rpm",
                    t0,
                    t1,
                    f * 60.0
                ),
            );
            let (band_v, band_t) = panel(
                &w.band,
                format!(
                    "{name}: rotor band (IMFs {:?}) from CEEMDAN",
                    w.selection.chosen.iter().map(|c| c + 1).collect::<Vec<_>>()
                ),
            );
            let coi: Vec<usize> = plan
                .coi_samples()
                .iter()
                .map(|&c| c * cols / x.len())
                .collect();
            let file = format!("scalograms_{name}.png");
            plot::scalogram_png(
                &out.join(&file),
                &[
                    Panel {
                        title: raw_t,
                        freqs_hz: &freqs,
                        values: &raw_v,
                        cols,
                        t0_s: t0,
                        t1_s: t1,
                        coi_cols: coi.clone(),
                    },
                    Panel {
                        title: band_t,
                        freqs_hz: &freqs,
                        values: &band_v,
                        cols,
                        t0_s: t0,
                        t1_s: t1,
                        coi_cols: coi,
                    },
                ],
                &label,
            )?;
            figures.push((file, format!("Scalograms of {name} for the window {t0:.0}-{t1:.0} s: the raw signal and the rotor band the CEEMDAN-CWT reads 1X and 2X from; colour in dB re the largest magnitude ({} dB shown), faded inside the cone of influence", plot::HEAT_RANGE_DB)));
        }
        if which.contains(&Figure::Imfs) {
            // IMFs, each scaled to its own peak and stacked.
            let step = (x.len() / 2000).max(1);
            let series: Vec<Series> = w
                .decomposition
                .imfs
                .iter()
                .enumerate()
                .map(|(k, imf)| {
                    let peak = imf
                        .iter()
                        .fold(0.0f64, |a, v| a.max(v.abs()))
                        .max(f64::MIN_POSITIVE);
                    let chosen = w.selection.chosen.contains(&k);
                    Series {
                        // IMFs numbered from 1, as in the paper and `analyze`.
                        label: if chosen {
                            format!("IMF {} (rotor band)", k + 1)
                        } else {
                            String::new()
                        },
                        points: imf
                            .iter()
                            .enumerate()
                            .step_by(step)
                            .map(|(i, v)| {
                                (t0 + i as f64 / rate, -((k + 1) as f64) + 0.45 * v / peak)
                            })
                            .collect(),
                        color: if chosen { plot::RED_ } else { plot::BLUE_ },
                    }
                })
                .collect();
            let file = format!("imfs_{name}.png");
            plot::line_chart_png(
                &out.join(&file),
                &chart(
                    &format!(
                        "{name}: IMFs of the window (IMF k at -k, from 1, each scaled to its peak)"
                    ),
                    "time (s)",
                    "- IMF index",
                    series,
                    vec![],
                ),
            )?;
            figures.push((
                file,
                format!("IMFs of {name} for the same window; red: the chosen rotor band"),
            ));
        }
    }
    if !which.contains(&Figure::Orbit) {
        return Ok(());
    }
    let Some((cx, cy)) =
        xy_pair(tracked.iter().copied()).filter(|(x, y)| only.is_none_or(|o| o == x || o == y))
    else {
        return Ok(());
    };
    let (xs, ys) = (&chans[&cx], &chans[&cy]);
    let n = xs.len().min(ys.len());
    if n < 64 {
        return Ok(());
    }
    let (wx, wy) = (analyse(&xs[..n])?, analyse(&ys[..n])?);
    let f = wx.speed_hz;
    let unit = run.unit_of(&cx);
    let (label, k) = unit.display();
    let rev = (rate / f).round() as usize;
    // Three revolutions at the window's middle, away from its edges: the 1X band-pass rings
    // for about 1 / (0.3 X), three revolutions, and the CEEMDAN band has its own end effects.
    let from = (n / 2).saturating_sub(3 * rev / 2);
    let end = (from + 3 * rev + 1).min(n);
    let centred = |s: &[f64]| {
        let m = s[from..end].iter().sum::<f64>() / (end - from) as f64;
        s[from..end]
            .iter()
            .map(|v| (v - m) * k)
            .collect::<Vec<f64>>()
    };
    let xy = |a: Vec<f64>, b: Vec<f64>| a.into_iter().zip(b).collect::<Vec<(f64, f64)>>();
    let raw_o = xy(centred(xs), centred(ys));
    let band_o = xy(centred(&wx.band), centred(&wy.band));
    let one_x = xy(
        centred(&band_pass(&xs[..n], rate, 0.85 * f, 1.15 * f)),
        centred(&band_pass(&ys[..n], rate, 0.85 * f, 1.15 * f)),
    );
    // Keyphasor marks over the plotted revolutions, as sample indices into them.
    let at: Vec<usize> = marks
        .iter()
        .map(|m| ((m - t0) * rate).round() as i64 - from as i64)
        .filter(|i| *i >= 0 && (*i as usize) < end - from)
        .map(|i| i as usize)
        .collect();
    // Direction of travel: the sign of the orbit's enclosed area (positive: x toward y).
    let area: f64 = one_x
        .windows(2)
        .map(|p| p[0].0 * p[1].1 - p[1].0 * p[0].1)
        .sum();
    let travel = if area >= 0.0 {
        "counter-clockwise, x toward y"
    } else {
        "clockwise, y toward x"
    };
    let kp = |o: &[(f64, f64)]| {
        at.iter()
            .map(|&i| (o[i].0, o[i].1, " KP".to_string()))
            .collect::<Vec<_>>()
    };
    let (xd, yd) = (format!("{cx} ({label})"), format!("{cy} ({label})"));
    for (file, title, curves, marks_on, caption) in [
        (
            format!("orbit_{}.png", cx.trim_end_matches("_x")),
            format!("{}: orbit, raw and rotor band, 3 revolutions at {:.1} s", cx.trim_end_matches("_x"), t0 + from as f64 / rate),
            vec![Series { label: "raw (about its mean)".into(), points: raw_o.clone(), color: plot::GREY_ }, Series { label: "rotor band (CEEMDAN)".into(), points: band_o.clone(), color: plot::BLUE_ }],
            &band_o,
            "the raw displacement and its CEEMDAN rotor band (where the 2X inner loop of a breathing crack shows)",
        ),
        (
            format!("orbit_1x_{}.png", cx.trim_end_matches("_x")),
            format!("{}: orbit filtered to 1X ({:.1} Hz), 3 revolutions at {:.1} s", cx.trim_end_matches("_x"), f, t0 + from as f64 / rate),
            vec![Series { label: "1X (0.85-1.15 X band-pass)".into(), points: one_x.clone(), color: plot::RED_ }],
            &one_x,
            "filtered to 1X (a zero-phase band-pass 0.85X-1.15X)",
        ),
    ] {
        let mut series = curves;
        series.push(Series { label: format!("direction of travel ({travel})"), points: arrowhead(marks_on, marks_on.len() / 3), color: plot::BLACK_ });
        let mut lc = chart(&title, &xd, &yd, series, kp(marks_on));
        lc.equal_axes = true;
        plot::line_chart_png(&out.join(&file), &lc)?;
        figures.push((file, format!("Orbit of {cx}/{cy}, {caption}; KP dots: the keyphasor mark each revolution; the arrow shows the direction the orbit is travelled ({travel}), which for a 1X orbit is the rotation's direction when the whirl is forward")));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn band_pass_keeps_the_band_and_drops_the_rest() {
        let rate = 1024.0;
        let x: Vec<f64> = (0..4096)
            .map(|i| {
                let t = i as f64 / rate;
                (2.0 * std::f64::consts::PI * 20.0 * t).sin()
                    + 0.5 * (2.0 * std::f64::consts::PI * 40.0 * t).sin()
            })
            .collect();
        let y = band_pass(&x, rate, 17.0, 23.0);
        let want: Vec<f64> = (0..4096)
            .map(|i| (2.0 * std::f64::consts::PI * 20.0 * i as f64 / rate).sin())
            .collect();
        let err = y
            .iter()
            .zip(&want)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(err < 1e-9, "1X band-pass error {err}");
    }

    #[test]
    fn ellipse_has_its_axes_where_asked() {
        let p = ellipse((1.0, 2.0), 3.0, 1.0, 90.0);
        let far = p
            .iter()
            .map(|q| (q.0 - 1.0).hypot(q.1 - 2.0))
            .fold(0.0, f64::max);
        assert!((far - 3.0).abs() < 1e-9);
        // The major axis along +y: its far point has x = 1.
        let top = p.iter().max_by(|a, b| a.1.total_cmp(&b.1)).unwrap();
        assert!(
            (top.0 - 1.0).abs() < 1e-6 && (top.1 - 5.0).abs() < 1e-6,
            "{top:?}"
        );
    }

    #[test]
    fn pairs_are_found_by_suffix() {
        let names: Vec<String> = ["bearing_acc", "disk2_x", "disk1_y", "disk2_y"]
            .map(String::from)
            .to_vec();
        assert_eq!(
            xy_pair(names.iter()),
            Some(("disk2_x".into(), "disk2_y".into()))
        );
        let names: Vec<String> = ["disk1_x", "disk2_y"].map(String::from).to_vec();
        assert_eq!(xy_pair(names.iter()), None);
    }

    #[test]
    fn arrowhead_points_along_the_path() {
        let p: Vec<(f64, f64)> = (0..10).map(|i| (i as f64, 0.0)).collect();
        let a = arrowhead(&p, 5);
        assert_eq!(a[1], (5.0, 0.0));
        // Both barbs trail behind the tip.
        assert!(
            a[0].0 < 5.0 && a[2].0 < 5.0 && a[0].1 * a[2].1 < 0.0,
            "{a:?}"
        );
    }
}
