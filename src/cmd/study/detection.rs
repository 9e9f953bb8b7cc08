//! `rotorwatch study detection`: healthy runs, and crack runs in which a crack of each depth
//! appears mid-run, on every speed and assembly, judged by the tracker with one or more 2X
//! rules: detection delay, false alarms, and the probability of detection within 10 windows
//! per depth with its exact interval. A suite's windows can be saved and judged again by other
//! rules (`--observations`, `--from-observations`).

use std::sync::Mutex;
use std::time::Instant;

use anyhow::{Context, Result};
use clap::Args;
use rotorwatch::config::DaemonConfig;
use rotorwatch::monitor::{Rule, TrackerConfig};
use rotorwatch::pipeline::alert::AlertKind;

use super::figures::{pod_figure, rules_figure};
use super::records::{detection_runs, judge_alerts, track, RunRecord};
use super::stats::pod_table;
use super::{parallel, plan, Common, RigArgs, RuleArg, SPEEDS};

#[derive(Args, Debug)]
pub struct DetectionArgs {
    #[command(flatten)]
    pub common: Common,
    #[command(flatten)]
    pub rig: RigArgs,
    /// Crack depths (ratio of the diameter) that appear mid-run.
    #[arg(value_parser = crate::cmd::InRange(0.0, 0.5), long, value_delimiter = ',', default_value = "0.4,0.2,0.1,0.05")]
    pub depths: Vec<f64>,
    /// Added to every seed number, to extend a suite with new runs.
    #[arg(value_parser = crate::cmd::InRange(0u64, u64::MAX), long, default_value_t = 0)]
    pub seed_offset: u64,
    /// Healthy runs per speed (default: --seeds).
    #[arg(value_parser = crate::cmd::InRange(0u64, 1000), long)]
    pub healthy_seeds: Option<u64>,
    /// Length of each healthy run, minutes.
    #[arg(value_parser = crate::cmd::InRange(0.1, 1440.0), long, default_value_t = 10.0)]
    pub healthy_minutes: f64,
    /// Windows of a crack run before its onset (the baseline learns from the first ones).
    #[arg(value_parser = crate::cmd::InRange(1usize, 10_000), long, default_value_t = ONSET)]
    pub onset_window: usize,
    /// Windows after the onset that a crack run lasts.
    #[arg(value_parser = crate::cmd::InRange(1usize, 10_000), long, default_value_t = 10)]
    pub after_windows: usize,
    /// Daemon configuration whose [tracker] section and analysis.ridge are used (default: the
    /// daemon's defaults).
    #[arg(long)]
    pub config: Option<std::path::PathBuf>,
    /// The 2X rules to judge the same runs with, each on its own (default: the --config's
    /// `tracker.rule`, or the daemon's). With several, the output has each rule's tables and
    /// --figure draws their pooled curves side by side.
    #[arg(long, value_enum, value_delimiter = ',')]
    pub rules: Vec<RuleArg>,
    /// Rig assemblies to run every case on (default: --assembly-seed alone); the probability of
    /// detection is pooled over them and the speeds, and given per assembly.
    #[arg(value_parser = crate::cmd::InRange(0u64, u64::MAX), long, value_delimiter = ',')]
    pub assemblies: Vec<u64>,
    /// Write the probability-of-detection figure (detected within 10 windows against depth, per
    /// assembly and pooled, with the pooled 95 % Clopper-Pearson interval) to this new PNG.
    #[arg(long)]
    pub figure: Option<std::path::PathBuf>,
    /// Draw --figure from a suite's saved `--json` output instead of running one.
    #[arg(long, requires = "figure")]
    pub from_json: Option<std::path::PathBuf>,
    /// Save every run's windows (the rotor band's 1X-4X vectors, coherences, line excess) to
    /// this new file, one JSON line per run, for `--from-observations`.
    #[arg(long, conflicts_with = "from_observations")]
    pub observations: Option<std::path::PathBuf>,
    /// Judge the runs saved by `--observations` again with the tracker of --config instead of
    /// running the twin and the analysis (the suite's own flags then only set the output).
    #[arg(long)]
    pub from_observations: Option<std::path::PathBuf>,
}

/// Windows before a crack run's onset by default: 8 learn the baseline, 4 more are healthy.
const ONSET: usize = 12;

/// A run's job: (rpm, depth (0 = healthy), seed, assembly).
type Job = (f64, f64, u64, u64);

/// A run's verdict: the first raised window (index), if any, how many raises, and its length.
struct Verdict {
    first: Option<usize>,
    raised: usize,
    windows: usize,
}

pub(super) fn detection(a: DetectionArgs) -> Result<()> {
    let t0 = Instant::now();
    // Checked before hours of work: a file rotorwatch did not create is never overwritten.
    if let Some(p) = a.figure.as_ref().filter(|p| p.exists()) {
        anyhow::bail!("--figure {}: exists; give a new path", p.display());
    }
    if let (Some(src), Some(fig)) = (&a.from_json, &a.figure) {
        let text = std::fs::read_to_string(src)
            .with_context(|| format!("--from-json {}", src.display()))?;
        let v: serde_json::Value = serde_json::from_str(&text)
            .with_context(|| format!("--from-json {}: not JSON", src.display()))?;
        // The tables are made again from the per-speed counts, as the suite made them.
        let speeds = |x: &serde_json::Value| x["speeds"].as_array().cloned().unwrap_or_default();
        let all = speeds(&v);
        let depths: Vec<f64> = all
            .first()
            .and_then(|s| s["depths"].as_array())
            .into_iter()
            .flatten()
            .filter_map(|d| d["depth"].as_f64())
            .collect();
        anyhow::ensure!(
            !depths.is_empty(),
            "--from-json {}: no per-speed depths (the output of `study detection --json`)",
            src.display()
        );
        let per: Vec<(u64, serde_json::Value)> = v["assemblies"]
            .as_array()
            .into_iter()
            .flatten()
            .filter_map(|x| Some((x["assembly"].as_u64()?, pod_table(&speeds(x), &depths))))
            .collect();
        return pod_figure(fig, &pod_table(&all, &depths), &per);
    }
    let cfg = match &a.config {
        Some(p) => DaemonConfig::load(p)?,
        None => DaemonConfig::default(),
    };
    let rules: Vec<Rule> = if a.rules.is_empty() {
        vec![cfg.tracker.rule]
    } else {
        a.rules.iter().map(|&r| r.into()).collect()
    };
    let trackers: Vec<TrackerConfig> = rules
        .iter()
        .map(|&rule| TrackerConfig {
            rule,
            ..cfg.tracker.clone()
        })
        .collect();
    for t in &trackers {
        let mut c = cfg.clone();
        c.tracker = t.clone();
        c.validate("--rules")?;
    }
    let runs = match &a.from_observations {
        Some(src) => detection_runs(src)?,
        None => run_suite(&a, &cfg, &trackers[0])?,
    };
    let jobs: Vec<Job> = runs
        .iter()
        .map(|r| (r.rpm, r.depth, r.seed, r.assembly))
        .collect();
    let onset = runs.iter().find_map(|r| r.onset).unwrap_or(a.onset_window);
    anyhow::ensure!(
        runs.iter().all(|r| r.onset.is_none_or(|o| o == onset)),
        "the crack runs have different onsets"
    );
    let depths: Vec<f64> = if a.from_observations.is_some() {
        let mut d: Vec<f64> = jobs.iter().map(|j| j.1).filter(|&d| d > 0.0).collect();
        d.sort_by(|x, y| y.total_cmp(x));
        d.dedup();
        d
    } else {
        a.depths.clone()
    };
    let mut assemblies: Vec<u64> = jobs.iter().map(|j| j.3).collect();
    assemblies.sort_unstable();
    assemblies.dedup();
    // Each rule judges the same saved windows.
    let mut per_rule = Vec::new();
    for t in &trackers {
        let res: Vec<Verdict> = runs.iter().map(|r| judge_saved(r, t)).collect();
        let out = per_speed(&jobs, &res, &depths, onset, &|_: &Job| true);
        let mut per_assembly = Vec::new();
        let mut assembly_pods = Vec::new();
        for &asm in &assemblies {
            let speeds = per_speed(&jobs, &res, &depths, onset, &|j: &Job| j.3 == asm);
            let pod = pod_table(&speeds, &depths);
            per_assembly.push(serde_json::json!({"assembly": asm, "speeds": speeds, "pod": pod}));
            assembly_pods.push((asm, pod));
        }
        let pod = pod_table(&out, &depths);
        per_rule.push((t, out, per_assembly, assembly_pods, pod));
    }
    if let Some(path) = &a.figure {
        if per_rule.len() == 1 {
            pod_figure(path, &per_rule[0].4, &per_rule[0].3)?;
        } else {
            let pooled: Vec<(String, serde_json::Value)> = per_rule
                .iter()
                .map(|r| (format!("{} rule", rule_name(r.0.rule)), r.4.clone()))
                .collect();
            rules_figure(path, &pooled, assemblies.len())?;
        }
    }
    let first = &per_rule[0];
    let rules_json: Vec<serde_json::Value> = per_rule.iter().map(|(t, out, per_assembly, _, pod)| serde_json::json!({"rule": t.rule, "speeds": out, "assemblies": per_assembly, "pod": pod})).collect();
    let v = serde_json::json!({"speeds": first.1, "assemblies": first.2, "pod": first.4, "rules": rules_json, "tracker": first.0, "ridge": cfg.analysis.ridge, "rig": a.rig.json(), "seeds": a.common.seeds, "ensemble": a.common.ensemble, "antithetic": a.common.antithetic, "noise_seed": a.common.noise_seed, "decimate": a.common.decimate, "onset_window": onset, "from_observations": a.from_observations, "wall_s": t0.elapsed().as_secs_f64()});
    if a.common.json {
        println!("{}", serde_json::to_string_pretty(&v)?);
        return Ok(());
    }
    for (t, out, _, _, pod) in &per_rule {
        if per_rule.len() > 1 {
            println!("== {} rule", rule_name(t.rule));
        }
        for s in out {
            println!(
                "{} rpm: {} false alarm(s) in {:.2} h of healthy running",
                s["rpm"],
                s["false_alarms"],
                s["healthy_hours"].as_f64().unwrap_or(0.0)
            );
            for d in s["depths"].as_array().into_iter().flatten() {
                println!("  depth {}: detected {}/{} (within 10 windows {}), max delay {} windows, alarms before onset {}", d["depth"], d["detected"], d["runs"], d["within_10"], d["delay_windows_max"], d["alarm_before_onset"]);
            }
            println!(
                "  smallest depth detected within 10 windows in every run: {}",
                s["smallest_depth_detected_within_10"]
            );
        }
        println!("probability of detection within 10 windows, pooled over {} assembly(ies) and the speeds (95 % Clopper-Pearson):", assemblies.len());
        for p in pod["depths"].as_array().into_iter().flatten() {
            println!(
                "  depth {}: {}/{} = {:.3} [{:.3}, {:.3}]",
                p["depth"],
                p["within_10"],
                p["runs"],
                p["pod"].as_f64().unwrap_or(f64::NAN),
                p["ci95"][0].as_f64().unwrap_or(f64::NAN),
                p["ci95"][1].as_f64().unwrap_or(f64::NAN)
            );
        }
        let hours = pod["healthy_hours"].as_f64().unwrap_or(0.0);
        if hours > 0.0 {
            println!("false alarms: {} in {hours:.2} h of healthy running, rate 95 % upper bound {:.3} per hour", pod["false_alarms"], pod["false_alarms_per_hour_upper95"].as_f64().unwrap_or(f64::NAN));
        } else {
            println!("false alarms: no healthy runs");
        }
    }
    println!("{:.0} s", t0.elapsed().as_secs_f64());
    Ok(())
}

/// The rule's configuration name.
fn rule_name(r: Rule) -> String {
    serde_json::to_value(r)
        .ok()
        .and_then(|v| v.as_str().map(String::from))
        .unwrap_or_default()
}

/// A run judged through the daemon's tracking stage with `tracker`: its raises.
fn judge_saved(run: &RunRecord, tracker: &TrackerConfig) -> Verdict {
    let raised: Vec<u64> = judge_alerts(run, tracker)
        .iter()
        .filter(|a| a.kind == AlertKind::Raised)
        .map(|a| a.window_seq)
        .collect();
    Verdict {
        first: raised.iter().min().map(|&k| k as usize),
        raised: raised.len(),
        windows: run.windows.len(),
    }
}

/// Runs the suite `a` describes over every core: each run's records and verdict. With
/// `--observations`, each run is appended to that new file as it finishes.
fn run_suite(
    a: &DetectionArgs,
    cfg: &DaemonConfig,
    tracker: &TrackerConfig,
) -> Result<Vec<RunRecord>> {
    let plan = plan(&a.common)?;
    let mut saved = match &a.observations {
        Some(p) => Some(std::io::BufWriter::new(
            rotorwatch::recording::create_new(p)
                .with_context(|| format!("--observations {}: needs a new file", p.display()))?,
        )),
        None => None,
    };
    let crack_windows = a.onset_window + a.after_windows;
    let healthy_windows = ((a.healthy_minutes * 60.0) / 4.0).round().max(1.0) as usize;
    let assemblies = if a.assemblies.is_empty() {
        vec![a.rig.assembly_seed]
    } else {
        a.assemblies.clone()
    };
    // Seed-major order, so that a suite stopped early has covered every speed alike.
    let mut jobs: Vec<Job> = Vec::new();
    for s in 1..=a.healthy_seeds.unwrap_or(a.common.seeds) {
        for &asm in &assemblies {
            for &rpm in &SPEEDS {
                jobs.push((rpm, 0.0, 1000 + a.seed_offset + s, asm));
            }
        }
    }
    for s in 1..=a.common.seeds {
        for &asm in &assemblies {
            for &rpm in &SPEEDS {
                for &d in &a.depths {
                    jobs.push((rpm, d, a.seed_offset + s, asm));
                }
            }
        }
    }
    let sink = Mutex::new((saved.as_mut(), None::<std::io::Error>));
    let res = parallel(
        &jobs,
        &plan,
        cfg.analysis.ridge,
        a.common.decimate,
        |&(rpm, depth, seed, asm), an| {
            let records = if depth == 0.0 {
                let sc = a
                    .rig
                    .scenario_on(asm, rpm, 0.0, seed, healthy_windows as f64 * 4.0);
                track(&sc, an, healthy_windows)?
            } else {
                let mut sc = a
                    .rig
                    .scenario_on(asm, rpm, 0.0, seed, crack_windows as f64 * 4.0);
                let t = a.onset_window as f64 * 4.0;
                sc.crack.growth = vec![[t, 0.0], [t + 0.01, depth]];
                track(&sc, an, crack_windows)?
            };
            let run = RunRecord {
                rpm,
                depth,
                seed,
                assembly: asm,
                onset: (depth > 0.0).then_some(a.onset_window),
                change: None,
                windows: records,
            };
            // One line per finished run (the first rule's verdict), so a long suite shows progress
            // and partial results.
            let v = judge_saved(&run, tracker);
            tracing::info!(rpm, depth, seed, assembly = asm, first_raised_window = ?v.first, raised = v.raised, "run done");
            let mut g = sink.lock().unwrap_or_else(|e| e.into_inner());
            let (file, failed) = &mut *g;
            if let (Some(w), None) = (file.as_mut(), failed.as_ref()) {
                use std::io::Write;
                let line = serde_json::to_string(&run)?;
                if let Err(e) = writeln!(w, "{line}").and_then(|_| w.flush()) {
                    *failed = Some(e);
                }
            }
            Ok(run)
        },
    )?;
    let (_, err) = sink.into_inner().unwrap_or_else(|e| e.into_inner());
    if let (Some(e), Some(p)) = (err, &a.observations) {
        anyhow::bail!("--observations {}: {e}", p.display());
    }
    Ok(res)
}

/// Detection and false alarms per speed over the jobs `keep` selects.
fn per_speed(
    jobs: &[Job],
    res: &[Verdict],
    depths: &[f64],
    onset: usize,
    keep: &dyn Fn(&Job) -> bool,
) -> Vec<serde_json::Value> {
    let mut out = Vec::new();
    for &rpm in &SPEEDS {
        let sel = |d: f64| {
            jobs.iter()
                .zip(res)
                .filter(move |(j, _)| keep(j) && j.0 == rpm && j.1 == d)
                .map(|(_, r)| r)
        };
        let healthy: Vec<&Verdict> = sel(0.0).collect();
        let alarms: usize = healthy.iter().map(|r| r.raised).sum();
        let hours = healthy
            .iter()
            .fold(0.0, |h, r| h + r.windows as f64 * 4.0 / 3600.0);
        let mut per_depth = Vec::new();
        for &d in depths {
            let runs: Vec<Option<usize>> = sel(d).map(|r| r.first).collect();
            let delays: Vec<Option<i64>> = runs
                .iter()
                .map(|f| f.map(|k| k as i64 - onset as i64 + 1))
                .collect();
            let early = delays.iter().filter(|d| d.is_some_and(|d| d <= 0)).count();
            let detected: Vec<i64> = delays
                .iter()
                .flatten()
                .copied()
                .filter(|&d| d > 0)
                .collect();
            let within10 = detected.iter().filter(|&&d| d <= 10).count();
            let max_delay = detected.iter().copied().max();
            per_depth.push(serde_json::json!({"depth": d, "runs": runs.len(), "detected": detected.len(), "within_10": within10,
                "alarm_before_onset": early, "delay_windows_max": max_delay, "delay_windows": delays}));
        }
        let smallest = per_depth
            .iter()
            // A depth without runs is not a detection.
            .filter(|v| {
                v["runs"].as_u64() > Some(0)
                    && v["within_10"].as_u64() == v["runs"].as_u64()
                    && v["alarm_before_onset"] == 0
            })
            .map(|v| v["depth"].as_f64().unwrap())
            .fold(f64::NAN, f64::min);
        out.push(serde_json::json!({"rpm": rpm, "healthy_runs": healthy.len(), "healthy_hours": hours, "false_alarms": alarms,
            "false_alarms_per_hour": alarms as f64 / hours, "depths": per_depth,
            "smallest_depth_detected_within_10": if smallest.is_nan() { serde_json::Value::Null } else { smallest.into() }}));
    }
    out
}
