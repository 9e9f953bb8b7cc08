//! `rotorwatch study cause`: is a raised alert's first-ranked cause right? Twin runs of the
//! three changes that move a rotor's 1X or 2X (a growing crack, a growing coupling
//! misalignment, an unbalance change) on several rig assemblies, seeds and speeds, judged by
//! the daemon's tracking stage; the confusion table of the first raised alert's cause.

use std::time::Instant;

use anyhow::{Context, Result};
use clap::Args;
use rotorwatch::config::DaemonConfig;
use rotorwatch::monitor::cause::Cause;
use rotorwatch::pipeline::alert::AlertKind;

use super::records::{judge_alerts, load_runs, track, RunRecord};
use super::{parallel, plan, Common, RigArgs, RuleArg, SPEEDS};

#[derive(Args, Debug)]
pub struct CauseArgs {
    #[command(flatten)]
    pub common: Common,
    #[command(flatten)]
    pub rig: RigArgs,
    /// Rig assemblies, taken in turn by the seeds (seed s runs on the s-th, cycling).
    #[arg(value_parser = crate::cmd::InRange(0u64, u64::MAX), long, value_delimiter = ',', default_value = "1,2,3,7,9")]
    pub assemblies: Vec<u64>,
    /// Windows before the change begins (the baseline and the sequential model learn first).
    #[arg(value_parser = crate::cmd::InRange(1usize, 10_000), long, default_value_t = 28)]
    pub onset_window: usize,
    /// Windows after the onset that a run lasts.
    #[arg(value_parser = crate::cmd::InRange(1usize, 10_000), long, default_value_t = 20)]
    pub after_windows: usize,
    /// Crack depth the growing crack reaches (ratio of the diameter), at `--ramp-s` after onset.
    #[arg(value_parser = crate::cmd::InRange(0.0, 0.5), long, default_value_t = 0.3)]
    pub crack_depth: f64,
    /// Factor the misalignment's forces reach (from 1) at `--ramp-s` after onset.
    #[arg(value_parser = crate::cmd::InRange(1.0, 100.0), long, default_value_t = 2.0)]
    pub misalignment_factor: f64,
    /// Mass added at the unbalance disk, as a share of the twin's unbalance mass (over 1 s;
    /// seed s puts it 36 + 72 s degrees, modulo 360, ahead of the original).
    #[arg(value_parser = crate::cmd::InRange(0.0, 10.0), long, default_value_t = 0.4)]
    pub unbalance_share: f64,
    /// Time the crack and the misalignment take to grow, s.
    #[arg(value_parser = crate::cmd::InRange(0.1, 10_000.0), long, default_value_t = 60.0)]
    pub ramp_s: f64,
    /// Daemon configuration whose [tracker] section and analysis.ridge are used.
    #[arg(long)]
    pub config: Option<std::path::PathBuf>,
    /// The 2X rule (default: the --config's `tracker.rule`).
    #[arg(long, value_enum)]
    pub rule: Option<RuleArg>,
    /// Save every run's windows to this new file, one JSON line per run.
    #[arg(long, conflicts_with = "from_observations")]
    pub observations: Option<std::path::PathBuf>,
    /// Judge the runs saved by `--observations` instead of running the twin and the analysis.
    #[arg(long)]
    pub from_observations: Option<std::path::PathBuf>,
}

/// One run's job: speed, change, seed, assembly.
type Job = (f64, Cause, u64, u64);

fn run_suite(a: &CauseArgs, cfg: &DaemonConfig) -> Result<Vec<RunRecord>> {
    let plan = plan(&a.common)?;
    let mut saved = match &a.observations {
        Some(p) => Some(
            rotorwatch::recording::create_new(p)
                .with_context(|| format!("--observations {}: needs a new file", p.display()))?,
        ),
        None => None,
    };
    anyhow::ensure!(!a.assemblies.is_empty(), "--assemblies: give at least one");
    let mut jobs: Vec<Job> = Vec::new();
    for s in 1..=a.common.seeds {
        let asm = a.assemblies[(s as usize - 1) % a.assemblies.len()];
        for &rpm in &SPEEDS {
            for c in Cause::ROTOR {
                jobs.push((rpm, c, 2000 + s, asm));
            }
        }
    }
    let windows = a.onset_window + a.after_windows;
    let t = a.onset_window as f64 * 4.0;
    let runs = parallel(
        &jobs,
        &plan,
        cfg.analysis.ridge,
        a.common.decimate,
        |&(rpm, change, seed, asm), an| {
            let mut sc = a.rig.scenario_on(asm, rpm, 0.0, seed, windows as f64 * 4.0);
            match change {
                Cause::Crack => sc.crack.growth = vec![[t, 0.0], [t + a.ramp_s, a.crack_depth]],
                Cause::Misalignment => {
                    sc.interference.misalignment.growth =
                        vec![[t, 1.0], [t + a.ramp_s, a.misalignment_factor]]
                }
                Cause::Unbalance => {
                    sc.unbalance_change.growth = vec![
                        [t, 0.0],
                        [t + 1.0, a.unbalance_share * sc.twin.unbalance.mass_kg],
                    ];
                    sc.unbalance_change.phase_deg = (36.0 + 72.0 * seed as f64) % 360.0;
                }
                // Not among the jobs (Cause::ROTOR): the bearing scenarios are studied apart.
                Cause::Bearing => {}
            }
            let records = track(&sc, an, windows)?;
            tracing::info!(rpm, ?change, seed, assembly = asm, "run done");
            Ok(RunRecord {
                rpm,
                depth: if change == Cause::Crack {
                    a.crack_depth
                } else {
                    0.0
                },
                seed,
                assembly: asm,
                onset: Some(a.onset_window),
                change: Some(change),
                windows: records,
            })
        },
    )?;
    if let (Some(w), Some(p)) = (saved.as_mut(), &a.observations) {
        use std::io::Write;
        for r in &runs {
            writeln!(w, "{}", serde_json::to_string(r)?)
                .with_context(|| format!("--observations {}", p.display()))?;
        }
        w.sync_all()
            .with_context(|| format!("--observations {}", p.display()))?;
    }
    Ok(runs)
}

pub fn run(a: CauseArgs) -> Result<()> {
    let t0 = Instant::now();
    let mut cfg = match &a.config {
        Some(p) => DaemonConfig::load(p)?,
        None => DaemonConfig::default(),
    };
    if let Some(r) = a.rule {
        cfg.tracker.rule = r.into();
    }
    cfg.validate("--rule")?;
    let runs = match &a.from_observations {
        Some(src) => {
            let runs = load_runs(src)?;
            anyhow::ensure!(
                runs.iter().all(|r| r.change.is_some()),
                "--from-observations {}: a run without a change: not a suite of `study cause`",
                src.display()
            );
            runs
        }
        None => run_suite(&a, &cfg)?,
    };
    let mut rows = Vec::new();
    // confusion[truth][reported]: reported 0..3 the causes, 3 no alert.
    let mut confusion = [[0usize; 4]; 3];
    for r in &runs {
        let change = r.change.expect("checked");
        let onset = r.onset.unwrap_or(0) as u64;
        let alerts = judge_alerts(r, &cfg.tracker);
        let first = alerts
            .iter()
            .filter(|x| x.kind == AlertKind::Raised && !x.voted)
            .min_by_key(|x| x.window_seq);
        let early = alerts
            .iter()
            .any(|x| x.kind == AlertKind::Raised && x.window_seq < onset);
        let reported = first.and_then(|x| x.cause.first()).map(|c| c.cause);
        let col = reported
            .and_then(|c| Cause::ROTOR.iter().position(|&k| k == c))
            .unwrap_or(3);
        confusion[Cause::ROTOR
            .iter()
            .position(|&c| c == change)
            .expect("a cause")][col] += 1;
        rows.push(serde_json::json!({
            "rpm": r.rpm, "change": change, "seed": r.seed, "assembly": r.assembly,
            "first_raised_window": first.map(|x| x.window_seq), "delay_windows": first.map(|x| x.window_seq as i64 - onset as i64 + 1),
            "alarm_before_onset": early, "channel": first.map(|x| x.channel.clone()),
            "cause": first.map(|x| x.cause.clone()), "evidence": first.map(|x| x.evidence.clone()),
            "right": reported == Some(change),
        }));
    }
    let total: usize = runs.len();
    let right: usize = (0..3).map(|i| confusion[i][i]).sum();
    let mis_as_crack = confusion[1][0];
    let table: Vec<serde_json::Value> = Cause::ROTOR
        .iter()
        .enumerate()
        .map(|(i, c)| serde_json::json!({"truth": c, "crack": confusion[i][0], "misalignment": confusion[i][1], "unbalance": confusion[i][2], "no_alert": confusion[i][3]}))
        .collect();
    let v = serde_json::json!({
        "confusion": table, "right": right, "runs": total, "right_fraction": right as f64 / total.max(1) as f64,
        "misalignment_reported_as_crack": mis_as_crack, "runs_detail": rows, "tracker": cfg.tracker,
        "crack_depth": a.crack_depth, "misalignment_factor": a.misalignment_factor, "unbalance_share": a.unbalance_share, "ramp_s": a.ramp_s,
        "ensemble": a.common.ensemble, "from_observations": a.from_observations, "wall_s": t0.elapsed().as_secs_f64(),
    });
    if a.common.json {
        println!("{}", serde_json::to_string_pretty(&v)?);
        return Ok(());
    }
    println!("first-ranked cause of each run's first raised alert ({} runs; rows: the change, columns: the cause reported)", total);
    println!(
        "{:>14} {:>7} {:>13} {:>10} {:>9}",
        "change", "crack", "misalignment", "unbalance", "no alert"
    );
    for (i, c) in Cause::ROTOR.iter().enumerate() {
        println!(
            "{:>14} {:>7} {:>13} {:>10} {:>9}",
            c.name(),
            confusion[i][0],
            confusion[i][1],
            confusion[i][2],
            confusion[i][3]
        );
    }
    println!(
        "right: {right}/{total} ({:.1} %); misalignment reported as a crack first: {mis_as_crack}",
        100.0 * right as f64 / total.max(1) as f64
    );
    println!("{:.0} s", t0.elapsed().as_secs_f64());
    Ok(())
}
