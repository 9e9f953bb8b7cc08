//! `rotorwatch study depth`: the crack depth of each judged crack run of a saved detection
//! suite, from the change of its 2X against a sensitivity table built on the twin (the crack's
//! own 2X response per depth and speed); the table is the `estimate` command's too.

use std::sync::Arc;
use std::time::Instant;

use anyhow::Result;
use clap::Args;
use rotorwatch::config::DaemonConfig;
use rotorwatch::dsp::ceemdan::CeemdanPlan;
use rotorwatch::dsp::orders::Ridge;
use rotorwatch::monitor::depth::{mean_change, DepthEstimate, SensitivityTable};
use rotorwatch::monitor::{Baseline, Tracker, TrackerConfig, Vector};
use rotorwatch::pipeline::alert::AlertKind;
use rotorwatch::twin::scenario::Scenario;

use super::records::{detection_runs, judge_alerts_with, RunRecord, CHANNELS};
use super::{parallel, plan, Common, RuleArg, WINDOW};

#[derive(Args, Debug)]
pub struct DepthArgs {
    #[command(flatten)]
    pub common: Common,
    /// A suite saved by `study detection --observations`: its crack runs are estimated.
    #[arg(long)]
    pub from_observations: std::path::PathBuf,
    /// Depths of the sensitivity table (ratio of the diameter; 0 is added), ascending.
    #[arg(value_parser = crate::cmd::InRange(0.0, 0.5), long, value_delimiter = ',', default_value = "0.025,0.05,0.075,0.1,0.125,0.15,0.175,0.2,0.225,0.25,0.3,0.35,0.4,0.45,0.5")]
    pub table_depths: Vec<f64>,
    /// The rule whose raised alert is estimated.
    #[arg(long, value_enum, default_value_t = RuleArg::Sequential)]
    pub rule: RuleArg,
    /// Relative error of the table's change (assemblies and the analysis move it), in the fit.
    #[arg(value_parser = crate::cmd::InRange(0.0, 10.0), long, default_value_t = 0.1)]
    pub model_rel: f64,
    /// Seed of the table's twin runs (the suite's seeds are not used).
    #[arg(value_parser = crate::cmd::InRange(0u64, u64::MAX), long, default_value_t = 77)]
    pub table_seed: u64,
}

/// The sensitivity table at `rpm` from twin runs without interference (the crack's own 2X
/// response): per channel, the second window's 2X at each depth less the one at depth 0.
#[allow(clippy::too_many_arguments)]
pub(super) fn sensitivity_tables(
    base: &Scenario,
    chans: &[usize],
    speeds: &[f64],
    depths: &[f64],
    seed: u64,
    plan: &Arc<CeemdanPlan>,
    ridge: Ridge,
    decimate: usize,
) -> Result<Vec<SensitivityTable>> {
    use rotorwatch::pipeline::depth::{crack_2x, table_depths, table_of};
    let ds = table_depths(depths);
    anyhow::ensure!(
        ds.windows(2).all(|w| w[0] < w[1]),
        "--table-depths must ascend"
    );
    let jobs: Vec<(f64, f64)> = speeds
        .iter()
        .flat_map(|&rpm| ds.iter().map(move |&d| (rpm, d)))
        .collect();
    let v2 = parallel(&jobs, plan, ridge, decimate, |&(rpm, d), an| {
        crack_2x(base, chans, rpm, d, seed, WINDOW, an)
    })?;
    Ok(speeds
        .iter()
        .enumerate()
        .map(|(i, &rpm)| table_of(rpm, ds.clone(), &v2[i * ds.len()..(i + 1) * ds.len()]))
        .collect())
}

/// The change a judged run shows per channel: [`mean_change`] of the sequential rule's implied
/// changes from the raised window to the run's end.
fn observed_change(
    run: &RunRecord,
    tracker: &TrackerConfig,
) -> Option<(usize, Vec<Vector>, Vec<f64>)> {
    let mut t = Tracker::new(tracker.clone(), Baseline::new(tracker.band_rpm));
    let mut events = Vec::new();
    let mut changes: Vec<Vec<(usize, Vector)>> = vec![Vec::new(); CHANNELS.len()];
    for (k, w) in run.windows.iter().enumerate() {
        let info = w.info(k);
        for (c, ch) in w.ch.iter().enumerate() {
            let a = t.observe(CHANNELS[c], &ch.observation(&info), &mut events);
            if let Some(v) = a.seq_change {
                changes[c].push((k, v));
            }
        }
    }
    let first = events
        .iter()
        .filter(|e| e.kind == rotorwatch::monitor::EventKind::Raised)
        .map(|e| e.window_seq as usize)
        .min()?;
    let mut mean = Vec::new();
    let mut sd = Vec::new();
    for ch in &changes {
        let after: Vec<Vector> = ch
            .iter()
            .filter(|(k, _)| *k >= first)
            .map(|c| c.1)
            .collect();
        if after.is_empty() {
            return None;
        }
        let (m, e) = mean_change(&after);
        mean.push(m);
        sd.push(e);
    }
    Some((first, mean, sd))
}

pub(super) fn depth(a: DepthArgs) -> Result<()> {
    let t0 = Instant::now();
    let runs: Vec<RunRecord> = detection_runs(&a.from_observations)?
        .into_iter()
        .filter(|r| r.depth > 0.0)
        .collect();
    anyhow::ensure!(
        !runs.is_empty(),
        "--from-observations {}: no crack runs",
        a.from_observations.display()
    );
    let tracker = TrackerConfig {
        rule: a.rule.into(),
        ..DaemonConfig::default().tracker
    };
    let mut speeds: Vec<f64> = runs.iter().map(|r| r.rpm).collect();
    speeds.sort_by(f64::total_cmp);
    speeds.dedup();
    let plan = plan(&a.common)?;
    let tables = sensitivity_tables(
        &Scenario::default(),
        &[0, 1],
        &speeds,
        &a.table_depths,
        a.table_seed,
        &plan,
        DaemonConfig::default().analysis.ridge,
        a.common.decimate,
    )?;
    let mut rows = Vec::new();
    for r in &runs {
        let table = tables
            .iter()
            .find(|t| t.rpm == r.rpm)
            .expect("a table per speed");
        let within = |e: &DepthEstimate| (e.depth - r.depth).abs() <= 0.05 + 1e-9;
        let mut row = match observed_change(r, &tracker) {
            Some((first, obs, sd)) => {
                let e = table.estimate(&obs, &sd, a.model_rel);
                serde_json::json!({"rpm": r.rpm, "assembly": r.assembly, "seed": r.seed, "depth": r.depth, "raised_window": first, "estimate": e,
                    "within_5pp": e.as_ref().map(within), "interval_holds": e.map(|e| e.lo <= r.depth && r.depth <= e.hi)})
            }
            None => {
                serde_json::json!({"rpm": r.rpm, "assembly": r.assembly, "seed": r.seed, "depth": r.depth, "raised_window": null, "estimate": null})
            }
        };
        // What the daemon's first depth alert carries: the raise's first windows.
        let alert = judge_alerts_with(r, &tracker, Some(tables.clone()))
            .into_iter()
            .find(|x| x.kind == AlertKind::Depth && x.depth_estimate.is_some());
        let e = alert.as_ref().and_then(|x| x.depth_estimate);
        row["alert_window"] = serde_json::json!(alert.map(|x| x.window_seq));
        row["alert_estimate"] = serde_json::json!(e);
        row["alert_within_5pp"] = serde_json::json!(e.as_ref().map(within));
        rows.push(row);
    }
    let mut depths: Vec<f64> = runs.iter().map(|r| r.depth).collect();
    depths.sort_by(f64::total_cmp);
    depths.dedup();
    let summary: Vec<serde_json::Value> = depths
        .iter()
        .map(|&d| {
            let of: Vec<&serde_json::Value> = rows.iter().filter(|r| r["depth"].as_f64() == Some(d)).collect();
            let judged: Vec<&&serde_json::Value> = of.iter().filter(|r| !r["estimate"].is_null()).collect();
            let within = judged.iter().filter(|r| r["within_5pp"] == true).count();
            let holds = judged.iter().filter(|r| r["interval_holds"] == true).count();
            let est: Vec<f64> = judged.iter().filter_map(|r| r["estimate"]["depth"].as_f64()).collect();
            let (lo, hi) = est.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &e| (l.min(e), h.max(e)));
            let alerts: Vec<f64> = of.iter().filter_map(|r| r["alert_estimate"]["depth"].as_f64()).collect();
            let alert_within = of.iter().filter(|r| r["alert_within_5pp"] == true).count();
            let (alo, ahi) = alerts.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &e| (l.min(e), h.max(e)));
            serde_json::json!({"depth": d, "runs": of.len(), "judged": judged.len(), "within_5pp": within, "interval_holds": holds, "estimates_min": lo, "estimates_max": hi,
                "alerts": alerts.len(), "alert_within_5pp": alert_within, "alert_estimates_min": alo, "alert_estimates_max": ahi})
        })
        .collect();
    let judged: usize = summary
        .iter()
        .map(|s| s["judged"].as_u64().unwrap_or(0) as usize)
        .sum();
    let within: usize = summary
        .iter()
        .map(|s| s["within_5pp"].as_u64().unwrap_or(0) as usize)
        .sum();
    let alerts: usize = summary
        .iter()
        .map(|s| s["alerts"].as_u64().unwrap_or(0) as usize)
        .sum();
    let alert_within: usize = summary
        .iter()
        .map(|s| s["alert_within_5pp"].as_u64().unwrap_or(0) as usize)
        .sum();
    let v = serde_json::json!({"tables": tables, "runs": rows, "summary": summary, "judged": judged, "within_5pp": within, "alerts": alerts, "alert_within_5pp": alert_within, "rule": tracker.rule, "model_rel": a.model_rel, "ensemble": a.common.ensemble, "table_seed": a.table_seed, "from_observations": a.from_observations, "wall_s": t0.elapsed().as_secs_f64()});
    if a.common.json {
        println!("{}", serde_json::to_string_pretty(&v)?);
        return Ok(());
    }
    for t in &tables {
        let amp = |c: usize, i: usize| Vector::new(t.changes[c][i][0], t.changes[c][i][1]).norm();
        let line = t
            .depths
            .iter()
            .enumerate()
            .skip(1)
            .map(|(i, d)| {
                format!(
                    "{:.1} %: {:.1}/{:.1} nm",
                    100.0 * d,
                    1e9 * amp(0, i),
                    1e9 * amp(1, i)
                )
            })
            .collect::<Vec<_>>()
            .join(", ");
        println!("table at {:.0} rpm (2X change x/y): {line}", t.rpm);
    }
    println!("depth | runs | judged | estimate within +-5 pp | interval holds | estimates | alerts' estimate within +-5 pp | alerts' estimates");
    let pct = |s: &serde_json::Value, k: &str| 100.0 * s[k].as_f64().unwrap_or(f64::NAN);
    for s in &summary {
        println!(
            "{:.1} % | {} | {} | {} | {} | {:.1}-{:.1} % | {} of {} | {:.1}-{:.1} %",
            pct(s, "depth"),
            s["runs"],
            s["judged"],
            s["within_5pp"],
            s["interval_holds"],
            pct(s, "estimates_min"),
            pct(s, "estimates_max"),
            s["alert_within_5pp"],
            s["alerts"],
            pct(s, "alert_estimates_min"),
            pct(s, "alert_estimates_max")
        );
    }
    println!("{within} of {judged} judged runs within +-5 pp (mean change from the raise to the run's end); the depth alerts' estimate (the raised window and the next 4): {alert_within} of {alerts}; {:.0} s", t0.elapsed().as_secs_f64());
    Ok(())
}
