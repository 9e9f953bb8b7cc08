//! `rotorwatch estimate RUN_DIR`: the crack depth a recorded run's raised crack alert points
//! to, from its channels' 2X change over the last judged windows against a sensitivity table
//! built on the twin ([`super::depth`]).

use anyhow::Result;
use clap::Args;
use rotorwatch::monitor::depth::mean_change;
use rotorwatch::monitor::Vector;
use rotorwatch::twin::sim::Simulator;

use super::depth::sensitivity_tables;
use super::{plan, Common};

#[derive(Args, Debug)]
pub struct EstimateArgs {
    /// A run directory (`run --out`).
    pub run_dir: std::path::PathBuf,
    /// The rig's twin scenario whose model builds the sensitivity table (default: the run's
    /// own `source.scenario` for a twin run, else the embedded default rig).
    #[arg(long)]
    pub scenario: Option<String>,
    /// Judged windows at the run's end whose change is fitted (the depth now).
    #[arg(value_parser = crate::cmd::InRange(1usize, 10_000), long, default_value_t = 5)]
    pub windows: usize,
    /// Ensemble size of the table's analysis (default: the run's `analysis.ensemble`).
    #[arg(value_parser = crate::cmd::InRange(2usize, 1000), long)]
    pub ensemble: Option<usize>,
    /// Depths of the sensitivity table, as `study depth --table-depths`.
    #[arg(value_parser = crate::cmd::InRange(0.0, 0.5), long, value_delimiter = ',', default_value = "0.025,0.05,0.075,0.1,0.125,0.15,0.175,0.2,0.225,0.25,0.3,0.35,0.4,0.45,0.5")]
    pub table_depths: Vec<f64>,
    #[arg(value_parser = crate::cmd::InRange(0.0, 10.0), long, default_value_t = 0.1)]
    pub model_rel: f64,
    #[arg(long)]
    pub json: bool,
}

/// `rotorwatch estimate RUN_DIR`: the crack depth a run's raised crack alert points to, from
/// the change of its channels' 2X over the last judged windows against the twin's table.
pub fn estimate(a: EstimateArgs) -> Result<()> {
    let run = crate::cmd::figures::RunData::load(&a.run_dir)?;
    let raised: Vec<&serde_json::Value> = run
        .raised()
        .into_iter()
        .filter(|x| x["voted"] != true)
        .collect();
    anyhow::ensure!(
        !raised.is_empty(),
        "{}: no raised crack alert to estimate a depth for",
        a.run_dir.display()
    );
    let cfg = &run.config;
    let scenario = a.scenario.clone().unwrap_or_else(|| {
        if cfg.source.kind == rotorwatch::config::SourceKind::Twin {
            cfg.source.scenario.clone()
        } else {
            "default".into()
        }
    });
    let base = crate::cmd::run::resolve_scenario(&scenario)?;
    let sim = Simulator::new(&base)?;
    let names: Vec<String> = rotorwatch::source::SampleSource::channels(&sim)
        .iter()
        .map(|c| c.name.clone())
        .collect();
    // The channels that raised, in the twin's outputs, with their last judged windows.
    // An alert's data time is its window's end on the source clock: the tracker record's log time.
    let first_ns = raised
        .iter()
        .filter_map(|x| x["data_time_ns"].as_u64())
        .min();
    let mut chans = Vec::new();
    let mut observed = Vec::new();
    let mut sd = Vec::new();
    let mut used = Vec::new();
    let mut rpm = f64::NAN;
    for ch in raised
        .iter()
        .filter_map(|x| x["channel"].as_str())
        .collect::<std::collections::BTreeSet<_>>()
    {
        let Some(idx) = names.iter().position(|n| n == ch) else {
            anyhow::bail!("{}: channel {ch} is not an output of the twin scenario {scenario:?} ({}); give --scenario", a.run_dir.display(), names.join(", "))
        };
        let recs = run
            .topics
            .get(&format!("/tracker/{ch}"))
            .map(Vec::as_slice)
            .unwrap_or_default();
        let judged: Vec<&(u64, serde_json::Value)> = recs
            .iter()
            .filter(|(t, r)| {
                first_ns.is_some_and(|f| *t >= f) && r["ok"] == true && !r["baseline_2x"].is_null()
            })
            .collect();
        let last = &judged[judged.len().saturating_sub(a.windows)..];
        anyhow::ensure!(
            !last.is_empty(),
            "{}: channel {ch} has no judged window after its alert",
            a.run_dir.display()
        );
        // The sequential rule's implied change where it judged, else the 2X less its baseline.
        let change = |r: &serde_json::Value| -> (Vector, &'static str) {
            match r["seq_change"].as_array() {
                Some(c) if c.len() == 2 => (
                    Vector::new(c[0].as_f64().unwrap_or(0.0), c[1].as_f64().unwrap_or(0.0)),
                    "sequential",
                ),
                _ => {
                    let v2 = Vector::new(
                        r["v2"][0].as_f64().unwrap_or(0.0),
                        r["v2"][1].as_f64().unwrap_or(0.0),
                    );
                    let b = Vector::from_polar(
                        r["baseline_2x"].as_f64().unwrap_or(0.0),
                        r["baseline_2x_phase_deg"]
                            .as_f64()
                            .unwrap_or(0.0)
                            .to_radians(),
                    );
                    (v2 - b, "baseline")
                }
            }
        };
        let cs: Vec<(Vector, &str)> = last.iter().map(|(_, r)| change(r)).collect();
        let (m, e) = mean_change(&cs.iter().map(|c| c.0).collect::<Vec<_>>());
        rpm = last
            .iter()
            .filter_map(|(_, r)| r["rpm"].as_f64())
            .sum::<f64>()
            / cs.len() as f64;
        chans.push((ch.to_string(), idx));
        observed.push(m);
        sd.push(e);
        used.push((cs.len(), cs.iter().filter(|c| c.1 == "sequential").count()));
    }
    let mut common = Common {
        seeds: 1,
        ensemble: a.ensemble.unwrap_or(cfg.analysis.ensemble),
        decimate: 1,
        antithetic: cfg.analysis.antithetic && a.ensemble.is_none(),
        noise_seed: cfg.analysis.seed,
        json: a.json,
    };
    if common.antithetic && common.ensemble % 2 == 1 {
        common.antithetic = false;
    }
    let plan = plan(&common)?;
    let idx: Vec<usize> = chans.iter().map(|c| c.1).collect();
    let table = sensitivity_tables(
        &base,
        &idx,
        &[rpm],
        &a.table_depths,
        77,
        &plan,
        cfg.analysis.ridge,
        1,
    )?
    .remove(0);
    let e = table.estimate(&observed, &sd, a.model_rel);
    let v = serde_json::json!({"run_dir": a.run_dir, "scenario": scenario, "rpm": rpm, "channels": chans.iter().map(|c| &c.0).collect::<Vec<_>>(),
        "observed_change": observed.iter().map(|c| [c.re, c.im]).collect::<Vec<_>>(), "sd": sd, "windows": used.iter().map(|u| u.0).collect::<Vec<_>>(), "sequential_windows": used.iter().map(|u| u.1).collect::<Vec<_>>(), "estimate": e, "table": table, "ensemble": common.ensemble});
    if a.json {
        println!("{}", serde_json::to_string_pretty(&v)?);
        return Ok(());
    }
    for (i, (ch, _)) in chans.iter().enumerate() {
        let how = if used[i].1 == used[i].0 {
            "the sequential rule's implied change"
        } else if used[i].1 == 0 {
            "2X less its baseline"
        } else {
            "implied change and 2X less baseline"
        };
        println!("{ch}: 2X change {:.1} nm at {:.0} deg (+- {:.1} nm), mean of the last {} judged windows ({how})", 1e9 * observed[i].norm(), observed[i].arg().to_degrees(), 1e9 * sd[i], used[i].0);
    }
    match e {
        Some(e) => println!("crack depth {:.1} % of the diameter (95 % interval {:.1}-{:.1} %) at {rpm:.0} rpm, misfit {:.2} per degree of freedom{}, table from scenario {scenario:?} at I = {}", 100.0 * e.depth, 100.0 * e.lo, 100.0 * e.hi, e.misfit, if e.beyond_table { "; at the table's deepest: the crack may be deeper" } else { "" }, common.ensemble),
        None => println!("no estimate (the table has fewer than two depths)"),
    }
    Ok(())
}
