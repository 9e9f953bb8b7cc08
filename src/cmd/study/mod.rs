//! `rotorwatch study paper|detection|depth|cause`: detection quality, crack depth and the ranked
//! cause on twin scenarios; and `rotorwatch estimate`, the crack depth of a recorded run.
//!
//! The studies run the daemon's kernels directly (simulator, CEEMDAN-CWT window analysis,
//! tracker) without the IPC plumbing, over every core, one scenario per job.
//!
//! This module holds the command line (the subcommands and the options they share: the
//! analysis, the rig, the rule) and the runner of jobs over the cores. One module per study:
//! [`paper`], [`detection`], [`depth`], [`cause`]; [`records`] holds a suite's saved runs (how
//! they are made, judged and loaded), [`stats`] the statistics of the tables, [`figures`] the
//! PNG figures, and [`estimate`] the `estimate` command.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};

use anyhow::Result;
use clap::{Args, Subcommand};
use rotorwatch::config::DaemonConfig;
use rotorwatch::dsp::analysis::WindowAnalyzer;
use rotorwatch::dsp::ceemdan::CeemdanPlan;
use rotorwatch::dsp::cwt::Morlet;
use rotorwatch::dsp::orders::Ridge;
use rotorwatch::dsp::select::SelectConfig;
use rotorwatch::monitor::Rule;
use rotorwatch::twin::scenario::{Impacts, Scenario};
use serde::Serialize;

mod cause;
mod depth;
mod detection;
mod estimate;
mod figures;
mod paper;
mod records;
mod stats;

pub use estimate::{estimate, EstimateArgs};

#[derive(Subcommand, Debug)]
pub enum StudyCommand {
    /// The paper's comparison: 2X of healthy vs 40 % cracked, CEEMDAN-CWT vs raw FFT.
    Paper(paper::PaperArgs),
    /// Detection delay, false alarms and the smallest depth detected, with the tracker.
    Detection(detection::DetectionArgs),
    /// Crack depth from the twin: a sensitivity table of the crack's 2X change per speed, and
    /// the depth it gives for each judged crack run of a saved suite.
    Depth(depth::DepthArgs),
    /// The cause behind a raised alert: twin runs with a growing crack, a growing coupling
    /// misalignment and an unbalance change, judged by the tracker; the confusion table of
    /// the alert's first-ranked cause.
    Cause(cause::CauseArgs),
}

#[derive(Args, Debug)]
pub struct Common {
    /// Seeds per case.
    #[arg(value_parser = super::InRange(1u64, 1000), long, default_value_t = 20)]
    pub seeds: u64,
    /// Ensemble size I (the daemon's default is 100).
    #[arg(value_parser = super::InRange(2usize, 1000), long, default_value_t = 100)]
    pub ensemble: usize,
    /// Research: decimate each window by this whole factor before CEEMDAN (1, the default, is
    /// the paper's full-rate method; the daemon always runs it). Failed its validation: see
    /// docs/benchmarks.md.
    #[arg(value_parser = super::InRange(1usize, 32), long, default_value_t = 1)]
    pub decimate: usize,
    /// Members in antithetic noise pairs (`analysis.antithetic`; the ensemble must be even).
    #[arg(long)]
    pub antithetic: bool,
    /// Seed of the CEEMDAN noise (`analysis.seed`, the daemon's default 1): another seed shows
    /// how far the method's own noise moves a reading.
    #[arg(value_parser = super::InRange(0u64, u64::MAX), long, default_value_t = 1)]
    pub noise_seed: u64,
    #[arg(long)]
    pub json: bool,
}

/// The rig the scenarios run on: interference case and assembly.
#[derive(Args, Debug)]
pub struct RigArgs {
    /// Interference: `default` (the twin's defaults, the paper's rig), or `impacts` (the
    /// defaults plus intermittent impacts on disk 2, bursts that reach the 2X band).
    #[arg(long, value_enum, default_value_t = Case::Default)]
    pub case: Case,
    /// Peak force of each impact, N, for `--case impacts` (default: the twin's, 50 N).
    #[arg(value_parser = super::InRange(0.0, 1e5), long)]
    pub impact_force_n: Option<f64>,
    /// Rig assembly: the seed of the misalignment's harmonic and fluctuation phases (the
    /// twin's default is 1); healthy and cracked runs share it.
    #[arg(value_parser = super::InRange(0u64, u64::MAX), long, default_value_t = 1)]
    pub assembly_seed: u64,
    /// Without the twin's outer-race defect of bearing 2 (on by default, as in the twin's
    /// defaults): the crack suites with and without a bearing fault, side by side.
    #[arg(long)]
    pub no_bearing_defect: bool,
}

impl RigArgs {
    /// The impacts the case switches on, if any.
    fn impacts(&self) -> Option<Impacts> {
        (self.case == Case::Impacts).then(|| Impacts {
            enabled: true,
            force_n: self.impact_force_n.unwrap_or(Impacts::default().force_n),
            ..Impacts::default()
        })
    }

    /// A scenario on this rig.
    fn scenario(&self, rpm: f64, depth: f64, seed: u64, secs: f64) -> Scenario {
        self.scenario_on(self.assembly_seed, rpm, depth, seed, secs)
    }

    /// A scenario on this rig built as assembly `assembly`.
    fn scenario_on(&self, assembly: u64, rpm: f64, depth: f64, seed: u64, secs: f64) -> Scenario {
        let mut sc = Scenario::default();
        if let Some(i) = self.impacts() {
            sc.interference.impacts = i;
        }
        sc.interference.misalignment.assembly_seed = assembly;
        sc.interference.bearing_defect.enabled = !self.no_bearing_defect;
        sc.speed.rpm = rpm;
        sc.crack.depth_ratio = depth;
        sc.seed = seed;
        sc.duration_s = secs;
        sc
    }

    fn json(&self) -> serde_json::Value {
        serde_json::json!({ "case": self.case, "impacts": self.impacts(), "assembly_seed": self.assembly_seed, "bearing_defect": !self.no_bearing_defect })
    }
}

#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Case {
    Default,
    Impacts,
}

/// `tracker.rule` on the command line.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum RuleArg {
    Window,
    Sequential,
    Both,
}

impl From<RuleArg> for Rule {
    fn from(r: RuleArg) -> Self {
        match r {
            RuleArg::Window => Rule::Window,
            RuleArg::Sequential => Rule::Sequential,
            RuleArg::Both => Rule::Both,
        }
    }
}

pub fn run(c: StudyCommand) -> Result<()> {
    match c {
        StudyCommand::Paper(a) => paper::paper(a),
        StudyCommand::Detection(a) => detection::detection(a),
        StudyCommand::Depth(a) => depth::depth(a),
        StudyCommand::Cause(a) => cause::run(a),
    }
}

const SPEEDS: [f64; 3] = [1000.0, 2000.0, 3000.0];
const WINDOW: usize = 32768;

fn plan(c: &Common) -> Result<Arc<CeemdanPlan>> {
    let mut cfg = DaemonConfig::default();
    cfg.analysis.ensemble = c.ensemble;
    cfg.analysis.antithetic = c.antithetic;
    cfg.analysis.seed = c.noise_seed;
    anyhow::ensure!(
        WINDOW.is_multiple_of(c.decimate),
        "--decimate {}: must divide the {WINDOW}-sample window",
        c.decimate
    );
    Ok(Arc::new(CeemdanPlan::new(
        WINDOW / c.decimate,
        cfg.validate("--ensemble")?.ceemdan(1),
    )?))
}

/// Runs `jobs` over every core, each with its own analyzer on the shared plan.
fn parallel<J: Sync, R: Send>(
    jobs: &[J],
    plan: &Arc<CeemdanPlan>,
    ridge: Ridge,
    decimate: usize,
    f: impl Fn(&J, &mut WindowAnalyzer) -> Result<R> + Sync,
) -> Result<Vec<R>> {
    let threads = std::thread::available_parallelism()
        .map_or(1, |n| n.get())
        .min(jobs.len().max(1));
    let next = AtomicUsize::new(0);
    let progress = super::Progress::new(jobs.len(), "study job");
    let out: Mutex<Vec<Option<Result<R>>>> = Mutex::new((0..jobs.len()).map(|_| None).collect());
    std::thread::scope(|s| {
        for _ in 0..threads {
            s.spawn(|| {
                let mut an = WindowAnalyzer::with_plan(
                    plan.clone(),
                    8192.0,
                    SelectConfig::default(),
                    Morlet::default(),
                )
                .with_ridge(ridge)
                .with_decimation(decimate);
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    if i >= jobs.len() {
                        break;
                    }
                    let r = f(&jobs[i], &mut an);
                    out.lock().unwrap_or_else(|e| e.into_inner())[i] = Some(r);
                    progress.step();
                }
            });
        }
    });
    out.into_inner()
        .unwrap_or_else(|e| e.into_inner())
        .into_iter()
        .map(|r| r.expect("every job ran"))
        .collect()
}
