//! `rotorwatch report RUN_DIR -o DIR`: the figures a rig engineer looks at after a run, with an
//! index.html linking them.
//!
//! From the run's results files (in its index's order): the 2X trend of each channel (amplitude and baseline, the 2X vector's
//! deviation against the alert and danger radii, alerts marked). From its raw files, when present, for
//! the window of the first raised alert (else the last window): scalograms of the raw signal and
//! of the rotor band, the IMFs with the chosen ones marked, and the disk-2 orbit.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::Args;
use rotorwatch::config::DaemonConfig;
use rotorwatch::dsp::analysis::{Speed, WindowAnalyzer};
use rotorwatch::dsp::cwt::{frequency_grid, CwtPlan, CwtScratch, Morlet, Padding};
use rotorwatch::dsp::orders::SpeedSource;
use rotorwatch::dsp::select::SelectConfig;
use rotorwatch::plot::{self, LineChart, Panel, Series};
use rotorwatch::recording::index::{files_of, FileKind};
use rotorwatch::recording::RawMessage;
use rotorwatch::units::Unit;
use rustfft::FftPlanner;

#[derive(Args, Debug)]
pub struct ReportArgs {
    /// Run directory (its index.json lists the results and raw files).
    pub run_dir: PathBuf,
    /// Output directory for the PNGs and index.html.
    #[arg(short = 'o', long)]
    pub out: PathBuf,
}

/// Every JSON message of a run's results files (in index order), by topic, with its log time.
fn read_topics(run: &Path) -> Result<BTreeMap<String, Vec<(u64, serde_json::Value)>>> {
    let mut out: BTreeMap<String, Vec<(u64, serde_json::Value)>> = BTreeMap::new();
    for path in files_of(run, FileKind::Results)? {
        let data = std::fs::read(&path).with_context(|| format!("{}: cannot read", path.display()))?;
        for m in mcap::MessageStream::new(&data).with_context(|| format!("{}: not an MCAP file", path.display()))? {
            let m = m.with_context(|| format!("{}: damaged", path.display()))?;
            if let Ok(v) = serde_json::from_slice::<serde_json::Value>(&m.data) {
                out.entry(m.channel.topic.clone()).or_default().push((m.log_time, v));
            }
        }
    }
    Ok(out)
}

fn esc(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;")
}

/// One line for the whole run: the highest level any crack, transient or bearing alert raised.
fn verdict(alerts: &[&serde_json::Value]) -> String {
    let rank = |l: &str| ["normal", "alert", "danger"].iter().position(|x| *x == l).unwrap_or(0);
    let raised: Vec<&&serde_json::Value> = alerts.iter().filter(|x| matches!(x["kind"].as_str(), Some("raised" | "transient" | "bearing"))).collect();
    let top = raised.iter().map(|x| rank(x["level"].as_str().unwrap_or(""))).max();
    // The earliest alert of the highest level.
    match raised.iter().filter(|x| Some(rank(x["level"].as_str().unwrap_or(""))) == top).min_by(|a, b| a["end_s"].as_f64().unwrap_or(0.0).total_cmp(&b["end_s"].as_f64().unwrap_or(0.0))) {
        None => "normal: no crack, transient or bearing alert".into(),
        Some(top) => {
            let what = match top["kind"].as_str() {
                Some("bearing") => format!("bearing {} defect", top["defect"].as_str().unwrap_or("").replace('_', " ")),
                Some("transient") => "a run-up or coast-down departed from the healthy one".into(),
                _ => "2X moved from its baseline (crack suspected)".into(),
            };
            let chans: std::collections::BTreeSet<&str> = raised.iter().filter_map(|x| x["channel"].as_str()).collect();
            format!("{}: {what}, first on {} at {:.0} s ({} raised alert(s) on {})", top["level"].as_str().unwrap_or("").to_uppercase(), top["channel"].as_str().unwrap_or(""), top["end_s"].as_f64().unwrap_or(0.0), raised.len(), chans.into_iter().collect::<Vec<_>>().join(", "))
        }
    }
}

/// The `run` metadata of the run's first results file (source, config, version, start time).
fn run_metadata(run: &Path) -> BTreeMap<String, String> {
    let Some(first) = files_of(run, FileKind::Results).ok().and_then(|f| f.into_iter().next()) else { return BTreeMap::new() };
    let Ok(data) = std::fs::read(&first) else { return BTreeMap::new() };
    let Ok(reader) = mcap::read::LinearReader::new(&data) else { return BTreeMap::new() };
    for r in reader.flatten() {
        if let mcap::records::Record::Metadata(m) = r {
            if m.name == "run" {
                return m.metadata;
            }
        }
    }
    BTreeMap::new()
}

/// Every judged window (the last 500 of a long run): time, speed, machine state and each
/// channel's 2X, its change against the radius, and its level.
fn window_table(topics: &BTreeMap<String, Vec<(u64, serde_json::Value)>>) -> String {
    let windows: Vec<&(u64, serde_json::Value)> = topics.get("/windows").map(|w| w.iter().filter(|w| w.1["status"] == "done").collect()).unwrap_or_default();
    let chans: Vec<&str> = topics.keys().filter_map(|t| t.strip_prefix("/tracker/")).collect();
    let from = windows.len().saturating_sub(500);
    let mut h = format!("<h2>Windows</h2>\n<p>{} judged window(s){}</p>\n<table border=\"1\"><tr><th>window</th><th>time (s)</th><th>rpm</th><th>state</th>", windows.len(), if from > 0 { "; the last 500 shown" } else { "" });
    for c in &chans {
        h.push_str(&format!("<th>{c}: 2X</th><th>change / radius</th><th>level</th>"));
    }
    h.push_str("</tr>\n");
    for (t, w) in &windows[from..] {
        h.push_str(&format!("<tr><td>{}</td><td>{:.1}-{:.1}</td><td>{:.0}</td><td>{}</td>", w["seq"], w["start_s"].as_f64().unwrap_or(0.0), w["end_s"].as_f64().unwrap_or(0.0), w["speed_rpm"].as_f64().unwrap_or(0.0), w["state"].as_str().unwrap_or("-")));
        for c in &chans {
            let unit = unit_of(topics, c);
            match topics.get(&format!("/tracker/{c}")).and_then(|r| r.iter().find(|r| r.0 == *t)) {
                Some((_, r)) => {
                    let ratio = r["deviation"].as_f64().zip(r["radius"].as_f64()).map_or("-".to_string(), |(d, q)| format!("{:.2}", d / q));
                    h.push_str(&format!("<td>{}</td><td>{ratio}</td><td>{}</td>", unit.show(r["amp_2x"].as_f64().unwrap_or(0.0)), r["level"].as_str().unwrap_or("")));
                }
                None => h.push_str("<td>-</td><td>-</td><td>-</td>"),
            }
        }
        h.push_str("</tr>\n");
    }
    h.push_str("</table>\n");
    h
}

/// The unit of channel `ch` as its tracker records name it (metres for records from before
/// units were recorded, and for channels without records).
fn unit_of(topics: &BTreeMap<String, Vec<(u64, serde_json::Value)>>, ch: &str) -> Unit {
    topics.get(&format!("/tracker/{ch}")).and_then(|r| r.first()).and_then(|r| r.1["units"].as_str()).map_or_else(Unit::metre, Unit::parse)
}

/// Samples of every channel of a run's raw recording in [t0, t1) s from `origin_ns`.
fn raw_window(files: &[PathBuf], origin_ns: u64, t0: f64, t1: f64) -> Result<(f64, BTreeMap<String, Vec<f64>>)> {
    let mut rate = 0.0;
    let mut out: BTreeMap<String, Vec<f64>> = BTreeMap::new();
    let mut damage = Vec::new();
    for path in files {
    damage.extend(rotorwatch::recording::read_intact(path, |m| {
        if let RawMessage::Block { block, .. } = m {
            rate = block.sample_rate_hz;
            let s0 = (block.first_sample_time_ns as i128 - origin_ns as i128) as f64 * 1e-9;
            for (i, v) in block.samples.iter().enumerate() {
                let t = s0 + i as f64 / rate;
                if t >= t0 - 0.5 / rate && t < t1 - 0.5 / rate {
                    out.entry(block.sensor.clone()).or_default().push(*v as f64);
                }
            }
        }
    })?);
    }
    for e in &damage {
        // A raw recording cut by a kill -9 or with a damaged chunk: its intact part still draws.
        eprintln!("warning: {e}");
    }
    Ok((rate, out))
}

pub fn run(a: ReportArgs) -> Result<()> {
    let topics = read_topics(&a.run_dir)?;
    // The source clock's origin: windows carry their span from it (s) and their end as log time
    // (Unix ns for live and twin runs), so the figures count seconds from the source's start.
    let origin_ns = topics.get("/windows").and_then(|w| w.first()).map_or(0, |(t, w)| t.saturating_sub((w["end_s"].as_f64().unwrap_or(0.0) * 1e9).round() as u64));
    std::fs::create_dir_all(&a.out).with_context(|| format!("{}: cannot create", a.out.display()))?;
    let mut figures: Vec<(String, String)> = Vec::new();
    let alerts: Vec<&serde_json::Value> = topics.get("/alerts").map(|v| v.iter().map(|x| &x.1).collect()).unwrap_or_default();
    let raised: Vec<&&serde_json::Value> = alerts.iter().filter(|x| x["kind"] == "raised").collect();
    // 2X trend per channel.
    for (topic, recs) in topics.iter().filter(|(t, _)| t.starts_with("/tracker/")) {
        let ch = topic.trim_start_matches("/tracker/");
        let t = |r: &(u64, serde_json::Value)| (r.0 as i128 - origin_ns as i128) as f64 * 1e-9;
        let unit = unit_of(&topics, ch);
        let (label, k) = unit.display();
        let shown = |v: &serde_json::Value| v.as_f64().map(|x| x * k);
        let pts = |key: &str, f: f64| -> Vec<(f64, f64)> { recs.iter().filter_map(|r| shown(&r.1[key]).map(|v| (t(r), v * f))).collect() };
        let markers = raised.iter().filter(|x| x["channel"] == ch).map(|x| (x["end_s"].as_f64().unwrap_or(0.0), x["deviation"].as_f64().unwrap_or(0.0) * k, format!(" {}", x["level"].as_str().unwrap_or("")))).collect();
        let file = format!("trend_{ch}.png");
        plot::line_chart_png(
            &a.out.join(&file),
            &LineChart {
                title: &format!("{ch}: 2X of the rotor band against its baseline"),
                x_desc: "time (s, window end)",
                y_desc: &format!("2X, 0-pk ({label})"),
                series: vec![
                    Series { label: "2X amplitude".into(), points: pts("amp_2x", 1.0), color: plot::GREEN_ },
                    Series { label: "baseline 2X".into(), points: pts("baseline_2x", 1.0), color: plot::GREY_ },
                    Series { label: "2X vector change".into(), points: pts("deviation", 1.0), color: plot::BLUE_ },
                    Series { label: "alert boundary in its direction".into(), points: pts("radius", 1.0), color: plot::ORANGE_ },
                    Series { label: "danger boundary".into(), points: pts("radius", DaemonConfig::default().tracker.danger_factor), color: plot::RED_ },
                ],
                markers,
                x_range: None,
                y_range: None,
                equal_axes: false,
            },
        )?;
        figures.push((file, format!("{ch}: 2X amplitude and baseline, the 2X vector's change from its baseline against the alert and danger radii; dots are raised alerts")));
    }
    // Bode (amplitude and phase lag against speed) and polar (2X vector path) of each channel's
    // last transient.
    for (topic, recs) in topics.iter().filter(|(t, _)| t.starts_with("/transient/")) {
        let Some((_, rec)) = recs.last() else { continue };
        let ch = topic.trim_start_matches("/transient/");
        let unit = unit_of(&topics, ch);
        let (label, k) = unit.display();
        let bins = rec["bins"].as_array().cloned().unwrap_or_default();
        let vec = |b: &serde_json::Value, key: &str| (b[key][0].as_f64().unwrap_or(0.0) * k, b[key][1].as_f64().unwrap_or(0.0) * k);
        let amp = |key: &str| bins.iter().map(|b| { let (re, im) = vec(b, key); (b["rpm"].as_f64().unwrap_or(0.0), re.hypot(im)) }).collect::<Vec<_>>();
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
            out.into_iter().map(|(r, p)| (r, p - shift)).collect::<Vec<_>>()
        };
        let dir = rec["direction"].as_str().unwrap_or("").replace('_', "-");
        let verdict = &rec["verdict"];
        let half = verdict["half_critical"]["rpm"].as_f64();
        let file = format!("bode_{ch}.png");
        let markers = half.map(|r| vec![(r, verdict["half_critical"]["amp_2x"].as_f64().unwrap_or(0.0) * k, " half critical".to_string())]).unwrap_or_default();
        // 2X and 3X apart from the 1X: through the critical the 1X is orders of magnitude larger.
        plot::line_chart_png(&a.out.join(&file), &LineChart { title: &format!("{ch}: Bode plot of the {dir}, 2X and 3X amplitude"), x_desc: "speed (rpm)", y_desc: &format!("0-pk ({label})"), series: vec![Series { label: "2X".into(), points: amp("v2"), color: plot::RED_ }, Series { label: "3X".into(), points: amp("v3"), color: plot::GREY_ }], markers, x_range: None, y_range: None, equal_axes: false })?;
        figures.push((file, format!("{ch}: Bode amplitude of the {dir}, 2X and 3X per {} rpm bin, from each revolution against the keyphasor{}", rec["bin_rpm"], half.map_or(String::new(), |r| format!("; the dot marks the 2X read near half the first critical, {r:.0} rpm")))));
        let file = format!("bode_1x_{ch}.png");
        plot::line_chart_png(&a.out.join(&file), &LineChart { title: &format!("{ch}: Bode plot of the {dir}, 1X amplitude"), x_desc: "speed (rpm)", y_desc: &format!("0-pk ({label})"), series: vec![Series { label: "1X".into(), points: amp("v1"), color: plot::BLUE_ }], markers: vec![], x_range: None, y_range: None, equal_axes: false })?;
        figures.push((file, format!("{ch}: Bode amplitude of the {dir}, 1X: its peak is the first critical speed")));
        let file = format!("bode_phase_{ch}.png");
        plot::line_chart_png(&a.out.join(&file), &LineChart { title: &format!("{ch}: Bode plot of the {dir}, phase lag"), x_desc: "speed (rpm)", y_desc: "phase lag (deg, unwrapped)", series: vec![Series { label: "1X".into(), points: lag("v1"), color: plot::BLUE_ }, Series { label: "2X".into(), points: lag("v2"), color: plot::RED_ }], markers: vec![], x_range: None, y_range: None, equal_axes: false })?;
        figures.push((file, format!("{ch}: Bode phase lag of the {dir} (degrees the vibration peak lags the keyphasor mark, per order)")));
        let file = format!("polar_{ch}.png");
        let path: Vec<(f64, f64)> = bins.iter().map(|b| vec(b, "v2")).collect();
        let ends = [bins.first(), bins.last()].iter().flatten().map(|b| { let (re, im) = vec(b, "v2"); (re, im, format!(" {:.0} rpm", b["rpm"].as_f64().unwrap_or(0.0))) }).collect();
        plot::line_chart_png(&a.out.join(&file), &LineChart { title: &format!("{ch}: polar plot of the 2X through the {dir}"), x_desc: &format!("2X re ({label})"), y_desc: &format!("2X im ({label})"), series: vec![Series { label: "2X vector per speed bin".into(), points: path, color: plot::RED_ }], markers: ends, x_range: None, y_range: None, equal_axes: true })?;
        figures.push((file, format!("{ch}: the 2X vector's path through the {dir} (phase against the keyphasor), its first and last speed marked")));
    }
    // One window in detail from raw.mcap.
    let raw = files_of(&a.run_dir, FileKind::Raw).unwrap_or_default();
    let windows: Vec<&serde_json::Value> = topics.get("/windows").map(|v| v.iter().map(|x| &x.1).filter(|w| w["status"] == "done").collect()).unwrap_or_default();
    let pick = raised.first().map(|x| (x["start_s"].as_f64().unwrap_or(0.0), x["end_s"].as_f64().unwrap_or(4.0))).or_else(|| windows.last().map(|w| (w["start_s"].as_f64().unwrap_or(0.0), w["end_s"].as_f64().unwrap_or(4.0))));
    if let (true, Some((t0, t1))) = (!raw.is_empty(), pick) {
        let (rate, chans) = raw_window(&raw, origin_ns, t0, t1)?;
        let speed_rpm = windows.iter().find(|w| w["start_s"].as_f64() == Some(t0)).and_then(|w| w["speed_rpm"].as_f64()).unwrap_or(0.0);
        let disp: Vec<(&String, &Vec<f64>)> = chans.iter().filter(|(n, _)| topics.contains_key(&format!("/tracker/{n}"))).collect();
        if let Some((name, x)) = disp.first() {
            let settings = DaemonConfig::default().validate("defaults")?;
            let mut an = WindowAnalyzer::new(x.len(), rate, settings.ceemdan(std::thread::available_parallelism().map_or(1, |n| n.get())), SelectConfig::default(), Morlet::default())?;
            let speed = if speed_rpm > 0.0 { Speed::Known { hz: speed_rpm / 60.0, source: SpeedSource::Channel } } else { Speed::Estimate { min_hz: 2.0, max_hz: 250.0 } };
            let w = an.analyze(x, speed, None)?;
            let f = w.speed_hz;
            let freqs = frequency_grid((0.25 * f).max(1.0), (rate / 2.5).min(1200.0), 96, true);
            let plan = CwtPlan::<f32>::new(x.len(), rate, &freqs, Morlet::default(), Padding::Reflect, &mut FftPlanner::new())?;
            let mut scratch = CwtScratch::default();
            let cols = 800;
            let mut m = vec![0.0f32; freqs.len() * x.len()];
            // In the channel's display unit (um, mm/s, g): metres would tick 0.0 everywhere.
            let unit = unit_of(&topics, name);
            let (label, k) = unit.display();
            let mut panel = |sig: &[f64], title: String| {
                plan.magnitudes(sig, &mut m, &mut scratch);
                (plot::downsample_rows(&m, freqs.len(), x.len(), cols).into_iter().map(|v| v * k as f32).collect::<Vec<f32>>(), title)
            };
            let (raw_v, raw_t) = panel(x, format!("{name}: raw signal, {:.1}-{:.1} s, {:.0} rpm", t0, t1, f * 60.0));
            let (band_v, band_t) = panel(&w.band, format!("{name}: rotor band (IMFs {:?}) from CEEMDAN", w.selection.chosen));
            let coi: Vec<usize> = plan.coi_samples().iter().map(|&c| c * cols / x.len()).collect();
            let file = "scalograms.png".to_string();
            plot::scalogram_png(
                &a.out.join(&file),
                &[
                    Panel { title: raw_t, freqs_hz: &freqs, values: &raw_v, cols, t0_s: t0, t1_s: t1, coi_cols: coi.clone() },
                    Panel { title: band_t, freqs_hz: &freqs, values: &band_v, cols, t0_s: t0, t1_s: t1, coi_cols: coi },
                ],
                label,
            )?;
            figures.push((file, format!("Scalograms of {name} for the window {t0:.0}-{t1:.0} s: the raw signal and the rotor band the CEEMDAN-CWT reads 1X and 2X from")));
            // IMFs, each scaled to its own peak and stacked.
            let step = (x.len() / 2000).max(1);
            let series: Vec<Series> = w
                .decomposition
                .imfs
                .iter()
                .enumerate()
                .map(|(k, imf)| {
                    let peak = imf.iter().fold(0.0f64, |a, v| a.max(v.abs())).max(f64::MIN_POSITIVE);
                    let chosen = w.selection.chosen.contains(&k);
                    Series {
                        // IMFs numbered from 1, as in the paper and `analyze`.
                        label: if chosen { format!("IMF {} (rotor band)", k + 1) } else { String::new() },
                        points: imf.iter().enumerate().step_by(step).map(|(i, v)| (t0 + i as f64 / rate, -((k + 1) as f64) + 0.45 * v / peak)).collect(),
                        color: if chosen { plot::RED_ } else { plot::BLUE_ },
                    }
                })
                .collect();
            let file = "imfs.png".to_string();
            plot::line_chart_png(&a.out.join(&file), &LineChart { title: &format!("{name}: IMFs of the window (IMF k at -k, from 1, each scaled to its peak)"), x_desc: "time (s)", y_desc: "- IMF index", series, markers: vec![], x_range: None, y_range: None, equal_axes: false })?;
            figures.push((file, format!("IMFs of {name} for the same window; red: the chosen rotor band")));
            // Orbit from the x/y pair.
            if let (Some(xs), Some(ys)) = (chans.get("disk2_x"), chans.get("disk2_y")) {
                let rev = (rate / f).round() as usize;
                let n = xs.len().min(ys.len());
                let from = n.saturating_sub(3 * rev + 1);
                let (mx, my) = (xs[from..n].iter().sum::<f64>() / (n - from) as f64, ys[from..n].iter().sum::<f64>() / (n - from) as f64);
                let points = (from..n).map(|i| ((xs[i] - mx) * 1e6, (ys[i] - my) * 1e6)).collect();
                let file = "orbit.png".to_string();
                plot::line_chart_png(&a.out.join(&file), &LineChart { title: &format!("disk-2 orbit, last 3 revolutions before {t1:.0} s"), x_desc: "x (um)", y_desc: "y (um)", series: vec![Series { label: String::new(), points, color: plot::BLUE_ }], markers: vec![], x_range: None, y_range: None, equal_axes: true })?;
                figures.push((file, "Whirl orbit of disk 2 (raw displacement about its mean)".into()));
            }
        }
    }
    // The first bearing alert's envelope spectrum, the named defect's lines marked.
    if let Some(b) = alerts.iter().find(|x| x["kind"] == "bearing") {
        let ch = b["channel"].as_str().unwrap_or("");
        let end_s = b["end_s"].as_f64().unwrap_or(f64::NAN);
        let at = |r: &&(u64, serde_json::Value)| ((r.0 as i128 - origin_ns as i128) as f64 * 1e-9 - end_s).abs() < 1e-3;
        if let Some((_, rec)) = topics.get(&format!("/bearing/{ch}")).and_then(|v| v.iter().find(at)).filter(|r| r.1["ses"].is_array()) {
            let f1 = rec["rpm"].as_f64().unwrap_or(0.0) / 60.0;
            let df = rec["ses_df_hz"].as_f64().unwrap_or(1.0);
            let ses: Vec<f64> = rec["ses"].as_array().into_iter().flatten().filter_map(|v| v.as_f64()).collect();
            if f1 > 0.0 && !ses.is_empty() {
                let points: Vec<(f64, f64)> = ses.iter().enumerate().skip(1).map(|(k, &v)| (k as f64 * df / f1, v)).collect();
                let top = ses.iter().skip(1).copied().fold(0.0, f64::max);
                let defect = b["defect"].as_str().unwrap_or("");
                let family = rec["families"].as_array().into_iter().flatten().find(|f| f["defect"] == defect);
                let lines: Vec<&serde_json::Value> = family.and_then(|f| f["lines"].as_array()).into_iter().flatten().collect();
                // The defect orders first, so the spectrum draws over them.
                let mut series: Vec<Series> = lines.iter().map(|l| l["order"].as_f64().unwrap_or(0.0)).map(|x| Series { label: String::new(), points: vec![(x, 0.0), (x, top)], color: plot::ORANGE_ }).collect();
                series.push(Series { label: "squared envelope spectrum".into(), points, color: plot::BLUE_ });
                let markers = lines.iter().map(|l| {
                    let x = l["freq_hz"].as_f64().unwrap_or(0.0) / f1;
                    let y = ses.get((x * f1 / df).round() as usize).copied().unwrap_or(0.0);
                    (x, y, format!(" {} {:.0} dB", l["label"].as_str().unwrap_or(""), l["level_db"].as_f64().unwrap_or(0.0)))
                }).collect();
                let file = "envelope.png".to_string();
                let title = format!("{ch}: envelope spectrum at {:.0} s, {} defect (band {:.0}-{:.0} Hz)", end_s, defect.replace('_', " "), rec["band_lo_hz"].as_f64().unwrap_or(0.0), rec["band_hi_hz"].as_f64().unwrap_or(0.0));
                plot::line_chart_png(&a.out.join(&file), &LineChart { title: &title, x_desc: "order of the shaft speed", y_desc: "modulation (of the mean squared envelope)", series, markers, x_range: None, y_range: Some((0.0, top * 1.1)), equal_axes: false })?;
                figures.push((file, format!("{ch}: squared envelope spectrum of the first bearing alert's window; orange lines are the {} defect orders, dots the peaks read there with their level over the local floor", defect.replace('_', " "))));
            }
        }
    }
    let summary = topics.get("/counters").and_then(|v| v.last()).map(|c| c.1.clone()).unwrap_or_default();
    let mut html = String::from("<!doctype html>\n<html><head><meta charset=\"utf-8\"><title>rotorwatch report</title></head><body>\n");
    html.push_str(&format!("<h1>rotorwatch report: {}</h1>\n", esc(&a.run_dir.display().to_string())));
    html.push_str(&format!("<p><b>Verdict: {}</b></p>\n", esc(&verdict(&alerts))));
    let meta = run_metadata(&a.run_dir);
    let m = |k: &str| meta.get(k).map_or("(not recorded)".to_string(), |v| esc(v));
    let start = meta.get("run_start_unix_ns").and_then(|v| v.parse::<u64>().ok()).map_or("(not recorded)".into(), rotorwatch::recording::index::utc_name);
    html.push_str(&format!("<p>source: {}; rig: {}; rotorwatch {}; started {start}; baseline: {}</p>\n", m("source"), m("rig"), m("version"), m("baseline")));
    if let Some(cfg) = meta.get("config") {
        html.push_str(&format!("<details><summary>configuration</summary><pre>{}</pre></details>\n", esc(cfg)));
    }
    html.push_str(&format!("<p>windows analysed {}, failed {}, dropped {}; alerts {} ({} raised)</p>\n", summary["windows_out"], summary["windows_failed"], summary["windows_dropped"], alerts.len(), raised.len()));
    html.push_str("<table border=\"1\"><tr><th>channel</th><th>kind</th><th>level</th><th>window (s)</th><th>rpm</th><th>2X (0-pk)</th><th>baseline 2X</th><th>change</th><th>defect</th></tr>\n");
    for x in &alerts {
        let unit = unit_of(&topics, x["channel"].as_str().unwrap_or(""));
        let v = |k: &str| unit.show(x[k].as_f64().unwrap_or(0.0));
        html.push_str(&format!("<tr><td>{}</td><td>{}</td><td>{}</td><td>{:.0}-{:.0}</td><td>{:.0}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>\n", x["channel"].as_str().unwrap_or(""), x["kind"].as_str().unwrap_or(""), x["level"].as_str().unwrap_or(""), x["start_s"].as_f64().unwrap_or(0.0), x["end_s"].as_f64().unwrap_or(0.0), x["rpm"].as_f64().unwrap_or(0.0), v("amp_2x"), v("baseline_2x"), v("deviation"), x["defect"].as_str().unwrap_or("").replace('_', " ")));
    }
    html.push_str("</table>\n");
    html.push_str(&window_table(&topics));
    for (file, caption) in &figures {
        html.push_str(&format!("<figure><img src=\"{file}\" alt=\"{file}\" style=\"max-width:100%\"><figcaption>{caption}</figcaption></figure>\n"));
    }
    // Counts the images that loaded once the page has (what the browser test reads).
    html.push_str("<script>window.addEventListener('load', () => { const i = [...document.images]; document.body.dataset.imagesLoaded = i.filter(x => x.complete && x.naturalWidth > 0).length + '/' + i.length; });</script>\n");
    html.push_str("</body></html>\n");
    std::fs::write(a.out.join("index.html"), html)?;
    println!("{}: {} figure(s), index.html", a.out.display(), figures.len());
    Ok(())
}
