//! `rotorwatch report RUN_DIR -o DIR`: every figure of a run (see `figures`) with an
//! index.html: the verdict line, run metadata (source, rig, version, start, baseline, config),
//! the alerts, a per-window table, and the figures with their captions.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;

use super::figures::{self, RunData, Topics};

#[derive(Args, Debug)]
pub struct ReportArgs {
    /// Run directory (its index.json lists the results and raw files).
    pub run_dir: PathBuf,
    /// Output directory for the PNGs and index.html.
    #[arg(short = 'o', long)]
    pub out: PathBuf,
    /// Amplitude convention of the page and figures (default: the run's `display.amplitude`).
    #[arg(long, value_enum)]
    pub amplitude: Option<rotorwatch::units::Amplitude>,
}

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// One line for the whole run: the highest level any crack, transient or bearing alert raised.
fn verdict(alerts: &[&serde_json::Value]) -> String {
    let rank = |l: &str| {
        ["normal", "alert", "danger"]
            .iter()
            .position(|x| *x == l)
            .unwrap_or(0)
    };
    let raised: Vec<&&serde_json::Value> = alerts
        .iter()
        .filter(|x| matches!(x["kind"].as_str(), Some("raised" | "transient" | "bearing")))
        .collect();
    let top = raised
        .iter()
        .map(|x| rank(x["level"].as_str().unwrap_or("")))
        .max();
    // The earliest alert of the highest level.
    match raised
        .iter()
        .filter(|x| Some(rank(x["level"].as_str().unwrap_or(""))) == top)
        .min_by(|a, b| {
            a["end_s"]
                .as_f64()
                .unwrap_or(0.0)
                .total_cmp(&b["end_s"].as_f64().unwrap_or(0.0))
        }) {
        None => "normal: no crack, transient or bearing alert".into(),
        Some(top) => {
            let what = match top["kind"].as_str() {
                Some("bearing") => format!(
                    "bearing {} defect",
                    top["defect"].as_str().unwrap_or("").replace('_', " ")
                ),
                Some("transient") => "a run-up or coast-down departed from the healthy one".into(),
                _ => "2X moved from its baseline (crack suspected)".into(),
            };
            let chans: std::collections::BTreeSet<&str> = raised
                .iter()
                .filter_map(|x| x["channel"].as_str())
                .collect();
            format!(
                "{}: {what}, first on {} at {:.0} s ({} raised alert(s) on {})",
                top["level"].as_str().unwrap_or("").to_uppercase(),
                top["channel"].as_str().unwrap_or(""),
                top["end_s"].as_f64().unwrap_or(0.0),
                raised.len(),
                chans.into_iter().collect::<Vec<_>>().join(", ")
            )
        }
    }
}

/// Every judged window (the last 500 of a long run): time, speed, machine state and each
/// channel's 2X, its change against the radius, and its level.
fn window_table(run: &RunData) -> String {
    let topics: &Topics = &run.topics;
    let windows: Vec<&(u64, serde_json::Value)> = topics
        .get("/windows")
        .map(|w| w.iter().filter(|w| w.1["status"] == "done").collect())
        .unwrap_or_default();
    let chans: Vec<&str> = topics
        .keys()
        .filter_map(|t| t.strip_prefix("/tracker/"))
        .collect();
    let from = windows.len().saturating_sub(500);
    let mut h = format!("<h2>Windows</h2>\n<p>{} judged window(s){}</p>\n<table border=\"1\"><tr><th>window</th><th>time (s)</th><th>rpm</th><th>state</th>", windows.len(), if from > 0 { "; the last 500 shown" } else { "" });
    for c in &chans {
        h.push_str(&format!(
            "<th>{c}: 2X</th><th>change / radius</th><th>level</th>"
        ));
    }
    h.push_str("</tr>\n");
    for (t, w) in &windows[from..] {
        h.push_str(&format!(
            "<tr><td>{}</td><td>{:.1}-{:.1}</td><td>{:.0}</td><td>{}</td>",
            w["seq"],
            w["start_s"].as_f64().unwrap_or(0.0),
            w["end_s"].as_f64().unwrap_or(0.0),
            w["speed_rpm"].as_f64().unwrap_or(0.0),
            w["state"].as_str().unwrap_or("-")
        ));
        for c in &chans {
            let unit = run.unit_of(c);
            match topics
                .get(&format!("/tracker/{c}"))
                .and_then(|r| r.iter().find(|r| r.0 == *t))
            {
                Some((_, r)) => {
                    let ratio = r["deviation"]
                        .as_f64()
                        .zip(r["radius"].as_f64())
                        .map_or("-".to_string(), |(d, q)| format!("{:.2}", d / q));
                    h.push_str(&format!(
                        "<td>{}</td><td>{ratio}</td><td>{}</td>",
                        unit.show(r["amp_2x"].as_f64().unwrap_or(0.0)),
                        r["level"].as_str().unwrap_or("")
                    ));
                }
                None => h.push_str("<td>-</td><td>-</td><td>-</td>"),
            }
        }
        h.push_str("</tr>\n");
    }
    h.push_str("</table>\n");
    h
}

pub fn run(a: ReportArgs) -> Result<()> {
    let run = RunData::load(&a.run_dir)?.with_amplitude(a.amplitude);
    std::fs::create_dir_all(&a.out)
        .with_context(|| format!("{}: cannot create", a.out.display()))?;
    let figures = figures::draw(&run, &a.out, &figures::ALL, None)?;
    let topics = &run.topics;
    let alerts = run.alerts();
    let raised = run.raised();
    let summary = topics
        .get("/counters")
        .and_then(|v| v.last())
        .map(|c| c.1.clone())
        .unwrap_or_default();
    let mut html = String::from("<!doctype html>\n<html><head><meta charset=\"utf-8\"><title>rotorwatch report</title></head><body>\n");
    html.push_str(&format!(
        "<h1>rotorwatch report: {}</h1>\n",
        esc(&a.run_dir.display().to_string())
    ));
    html.push_str(&format!(
        "<p><b>Verdict: {}</b></p>\n",
        esc(&verdict(&alerts))
    ));
    let meta = &run.meta;
    let m = |k: &str| meta.get(k).map_or("(not recorded)".to_string(), |v| esc(v));
    let start = meta
        .get("run_start_unix_ns")
        .and_then(|v| v.parse::<u64>().ok())
        .map_or(
            "(not recorded)".into(),
            rotorwatch::recording::index::utc_name,
        );
    html.push_str(&format!(
        "<p>source: {}; rig: {}; rotorwatch {}; started {start}; baseline: {}</p>\n",
        m("source"),
        m("rig"),
        m("version"),
        m("baseline")
    ));
    if let Some(cfg) = meta.get("config") {
        html.push_str(&format!(
            "<details><summary>configuration</summary><pre>{}</pre></details>\n",
            esc(cfg)
        ));
    }
    html.push_str(&format!(
        "<p>windows analysed {}, failed {}, dropped {}; alerts {} ({} raised)</p>\n",
        summary["windows_out"],
        summary["windows_failed"],
        summary["windows_dropped"],
        alerts.len(),
        raised.len()
    ));
    html.push_str(&format!("<p>Amplitudes {}{}; the Bode figures' phases are lags in degrees behind the keyphasor mark (against the 1X without one). The run's JSON records are 0-pk whatever this page shows.</p>\n", run.amplitude.name(), if run.amplitude == rotorwatch::units::Amplitude::PeakPeak { " (twice the 0-pk of each order)" } else { "" }));
    html.push_str("<table border=\"1\"><tr><th>channel</th><th>kind</th><th>level</th><th>window (s)</th><th>rpm</th><th>2X</th><th>baseline 2X</th><th>change</th><th>defect</th><th>cause (share of the evidence)</th><th>crack depth (95 % interval)</th></tr>\n");
    for x in &alerts {
        let unit = run.unit_of(x["channel"].as_str().unwrap_or(""));
        let v = |k: &str| unit.show(x[k].as_f64().unwrap_or(0.0));
        // A raised alert's ranked causes; each one's evidence line on hover.
        let cause = x["cause"]
            .as_array()
            .into_iter()
            .flatten()
            .map(|c| {
                format!(
                    "<span title=\"{}\">{} {:.0} %</span>",
                    esc(c["evidence"].as_str().unwrap_or("")),
                    c["cause"].as_str().unwrap_or(""),
                    100.0 * c["share"].as_f64().unwrap_or(f64::NAN)
                )
            })
            .collect::<Vec<_>>()
            .join(", ");
        // A raised crack alert's depth from the twin's table ([depth]), in % of the diameter.
        let e = &x["depth_estimate"];
        let depth = e["depth"].as_f64().map_or(String::new(), |d| {
            format!(
                "{:.1} % ({:.1}-{:.1} %){}",
                100.0 * d,
                100.0 * e["lo"].as_f64().unwrap_or(f64::NAN),
                100.0 * e["hi"].as_f64().unwrap_or(f64::NAN),
                if e["beyond_table"] == true {
                    ", at the table's deepest"
                } else {
                    ""
                }
            )
        });
        html.push_str(&format!("<tr><td>{}</td><td>{}</td><td>{}</td><td>{:.0}-{:.0}</td><td>{:.0}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{cause}</td><td>{depth}</td></tr>\n", x["channel"].as_str().unwrap_or(""), x["kind"].as_str().unwrap_or(""), x["level"].as_str().unwrap_or(""), x["start_s"].as_f64().unwrap_or(0.0), x["end_s"].as_f64().unwrap_or(0.0), x["rpm"].as_f64().unwrap_or(0.0), v("amp_2x"), v("baseline_2x"), v("deviation"), x["defect"].as_str().unwrap_or("").replace('_', " ")));
    }
    html.push_str("</table>\n");
    html.push_str(&window_table(&run));
    for (file, caption) in &figures {
        html.push_str(&format!("<figure><img src=\"{file}\" alt=\"{file}\" style=\"max-width:100%\"><figcaption>{caption}</figcaption></figure>\n"));
    }
    // Counts the images that loaded once the page has (what the browser test reads).
    html.push_str("<script>window.addEventListener('load', () => { const i = [...document.images]; document.body.dataset.imagesLoaded = i.filter(x => x.complete && x.naturalWidth > 0).length + '/' + i.length; });</script>\n");
    html.push_str("</body></html>\n");
    std::fs::write(a.out.join("index.html"), html)?;
    println!(
        "{}: {} figure(s), index.html",
        a.out.display(),
        figures.len()
    );
    Ok(())
}
