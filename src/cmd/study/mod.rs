//! `rotorwatch study paper|detection|depth|cause`: detection quality, crack depth and the ranked
//! cause on twin scenarios.
//!
//! Both run the daemon's kernels directly (simulator, CEEMDAN-CWT window analysis, tracker)
//! without the IPC plumbing, over every core, one scenario per job.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Instant;

use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use rotorwatch::config::DaemonConfig;
use rotorwatch::dsp::analysis::{Speed, WindowAnalyzer};
use rotorwatch::dsp::ceemdan::CeemdanPlan;
use rotorwatch::dsp::cwt::Morlet;
use rotorwatch::dsp::orders::{cwt_orders, Ridge, SpeedSource};
use rotorwatch::dsp::select::SelectConfig;
use rotorwatch::monitor::depth::{mean_change, DepthEstimate, SensitivityTable};
use rotorwatch::monitor::{
    referenced, Baseline, Observation, Rule, Tracker, TrackerConfig, Vector,
};
use rotorwatch::pipeline::alert::AlertKind;
use rotorwatch::pipeline::analyzer::ChannelResult;
use rotorwatch::pipeline::depth::DepthTables;
use rotorwatch::pipeline::track::{judge_track, Track, WindowInfo};
use rotorwatch::twin::scenario::{Impacts, Scenario};
use rotorwatch::twin::sim::Simulator;
use serde::{Deserialize, Serialize};

#[derive(Subcommand, Debug)]
pub enum StudyCommand {
    /// The paper's comparison: 2X of healthy vs 40 % cracked, CEEMDAN-CWT vs raw FFT.
    Paper(PaperArgs),
    /// Detection delay, false alarms and the smallest depth detected, with the tracker.
    Detection(DetectionArgs),
    /// Crack depth from the twin: a sensitivity table of the crack's 2X change per speed, and
    /// the depth it gives for each judged crack run of a saved suite.
    Depth(DepthArgs),
    /// The cause behind a raised alert: twin runs with a growing crack, a growing coupling
    /// misalignment and an unbalance change, judged by the tracker; the confusion table of
    /// the alert's first-ranked cause.
    Cause(cause::CauseArgs),
}

mod cause;

#[derive(Args, Debug)]
pub struct DepthArgs {
    #[command(flatten)]
    pub common: Common,
    /// A suite saved by `study detection --observations`: its crack runs are estimated.
    #[arg(long)]
    pub from_observations: std::path::PathBuf,
    /// Depths of the sensitivity table (ratio of the diameter; 0 is added), ascending.
    #[arg(value_parser = super::InRange(0.0, 0.5), long, value_delimiter = ',', default_value = "0.025,0.05,0.075,0.1,0.125,0.15,0.175,0.2,0.225,0.25,0.3,0.35,0.4,0.45,0.5")]
    pub table_depths: Vec<f64>,
    /// The rule whose raised alert is estimated.
    #[arg(long, value_enum, default_value_t = RuleArg::Sequential)]
    pub rule: RuleArg,
    /// Relative error of the table's change (assemblies and the analysis move it), in the fit.
    #[arg(value_parser = super::InRange(0.0, 10.0), long, default_value_t = 0.1)]
    pub model_rel: f64,
    /// Seed of the table's twin runs (the suite's seeds are not used).
    #[arg(value_parser = super::InRange(0u64, u64::MAX), long, default_value_t = 77)]
    pub table_seed: u64,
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

#[derive(Args, Debug)]
pub struct PaperArgs {
    #[command(flatten)]
    pub common: Common,
    #[command(flatten)]
    pub rig: RigArgs,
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

#[derive(Args, Debug)]
pub struct DetectionArgs {
    #[command(flatten)]
    pub common: Common,
    #[command(flatten)]
    pub rig: RigArgs,
    /// Crack depths (ratio of the diameter) that appear mid-run.
    #[arg(value_parser = super::InRange(0.0, 0.5), long, value_delimiter = ',', default_value = "0.4,0.2,0.1,0.05")]
    pub depths: Vec<f64>,
    /// Added to every seed number, to extend a suite with new runs.
    #[arg(value_parser = super::InRange(0u64, u64::MAX), long, default_value_t = 0)]
    pub seed_offset: u64,
    /// Healthy runs per speed (default: --seeds).
    #[arg(value_parser = super::InRange(0u64, 1000), long)]
    pub healthy_seeds: Option<u64>,
    /// Length of each healthy run, minutes.
    #[arg(value_parser = super::InRange(0.1, 1440.0), long, default_value_t = 10.0)]
    pub healthy_minutes: f64,
    /// Windows of a crack run before its onset (the baseline learns from the first ones).
    #[arg(value_parser = super::InRange(1usize, 10_000), long, default_value_t = ONSET)]
    pub onset_window: usize,
    /// Windows after the onset that a crack run lasts.
    #[arg(value_parser = super::InRange(1usize, 10_000), long, default_value_t = 10)]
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
    #[arg(value_parser = super::InRange(0u64, u64::MAX), long, value_delimiter = ',')]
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

pub fn run(c: StudyCommand) -> Result<()> {
    match c {
        StudyCommand::Paper(a) => paper(a),
        StudyCommand::Detection(a) => detection(a),
        StudyCommand::Depth(a) => depth(a),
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

#[derive(Serialize)]
struct PaperSpeed {
    rpm: f64,
    contrast_cwt: f64,
    contrast_fft: f64,
    /// The 2X *vectors* (phase against the keyphasor): distance between the group means in
    /// units of the pooled scatter (Mahalanobis), the two-dimensional form of the contrast.
    vector_contrast_cwt: f64,
    vector_contrast_fft: f64,
    healthy_2x_cwt: Stat,
    cracked_2x_cwt: Stat,
    healthy_2x_fft: Stat,
    cracked_2x_fft: Stat,
    /// The same rotor band's CWT ridge read by its median over time (`analysis.ridge =
    /// "median"`) instead of the mean (the daemon's default, the `_cwt` fields).
    cwt_median: Method,
    seeds: u64,
}

#[derive(Serialize)]
struct Method {
    contrast: f64,
    vector_contrast: f64,
    healthy_2x: Stat,
    cracked_2x: Stat,
}

impl Method {
    fn of(h: &[Vector], c: &[Vector]) -> Self {
        let (ha, ca) = (amplitudes(h), amplitudes(c));
        Method {
            contrast: contrast(&ha, &ca),
            vector_contrast: vector_contrast(h, c),
            healthy_2x: Stat::of(&ha),
            cracked_2x: Stat::of(&ca),
        }
    }
}

fn amplitudes(v: &[Vector]) -> Vec<f64> {
    v.iter().map(|x| x.norm()).collect()
}

#[derive(Serialize, Clone, Copy)]
struct Stat {
    mean_um: f64,
    sd_um: f64,
}

impl Stat {
    fn of(v: &[f64]) -> Self {
        let (m, s) = stat(v);
        Stat {
            mean_um: m * 1e6,
            sd_um: s * 1e6,
        }
    }
}

fn stat(v: &[f64]) -> (f64, f64) {
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    let var = v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0).max(1.0);
    (m, var.sqrt())
}

/// Mahalanobis distance between the means of two groups of vectors with their pooled
/// covariance (the contrast of two clusters in the 2X plane).
fn vector_contrast(h: &[Vector], c: &[Vector]) -> f64 {
    let moments = |v: &[Vector]| {
        let n = v.len() as f64;
        let m = v.iter().sum::<Vector>() / n;
        let mut s = nalgebra::Matrix2::<f64>::zeros();
        for x in v {
            let d = nalgebra::Vector2::new(x.re - m.re, x.im - m.im);
            s += d * d.transpose() / (n - 1.0).max(1.0);
        }
        (m, s)
    };
    let ((mh, sh), (mc, sc)) = (moments(h), moments(c));
    let d = nalgebra::Vector2::new(mc.re - mh.re, mc.im - mh.im);
    match ((sh + sc) / 2.0).try_inverse() {
        Some(inv) => (d.transpose() * inv * d)[(0, 0)].max(0.0).sqrt(),
        None => f64::INFINITY,
    }
}

fn contrast(h: &[f64], c: &[f64]) -> f64 {
    let ((mh, sh), (mc, sc)) = (stat(h), stat(c));
    let pooled = ((sh * sh + sc * sc) / 2.0).sqrt();
    (mc - mh) / pooled.max(1e-300)
}

fn paper(a: PaperArgs) -> Result<()> {
    let t0 = Instant::now();
    let plan = plan(&a.common)?;
    let jobs: Vec<(f64, f64, u64)> = SPEEDS
        .iter()
        .flat_map(|&r| {
            [0.0, 0.4]
                .into_iter()
                .flat_map(move |d| (1..=a.common.seeds).map(move |s| (r, d, s)))
        })
        .collect();
    // One 4 s window of the vertical displacement at disk 2 per scenario, taken at a time drawn
    // from the seed within one period of the misalignment's slow fluctuation (20 s): repeated
    // measurements of one rig at different moments.
    let res = parallel(
        &jobs,
        &plan,
        Ridge::Mean,
        a.common.decimate,
        |&(rpm, depth, seed), an| {
            let mut sc = a.rig.scenario(rpm, depth, seed, 4.0);
            sc.run_in_s = 1.0
                + sc.interference.misalignment.fluctuation_period_s
                    * rotorwatch::dsp::rng::Rng::stream(seed, 0x57d).uniform();
            let mut sim = Simulator::new(&sc)?;
            let mut marks = Vec::new();
            let y = sim.next_samples(WINDOW, 1, &mut marks);
            let speed_hz = rpm / 60.0;
            let w = an.analyze(
                &y,
                Speed::Known {
                    hz: speed_hz,
                    source: SpeedSource::Channel,
                },
                None,
            )?;
            let median = cwt_orders(
                &w.band,
                w.rate_hz,
                speed_hz,
                2,
                an.wavelet,
                Ridge::Median,
                an.planner(),
            );
            let centre_ns = (WINDOW as f64 / 8192.0 * 0.5e9).round() as u64;
            let v2 = |o: &[_]| referenced(o, &marks, centre_ns, speed_hz)[1];
            Ok([v2(&w.cwt), v2(&w.fft), v2(&median)])
        },
    )?;
    let mut speeds = Vec::new();
    for &rpm in &SPEEDS {
        let pick = |d: f64, k: usize| -> Vec<Vector> {
            jobs.iter()
                .zip(&res)
                .filter(|(j, _)| j.0 == rpm && j.1 == d)
                .map(|(_, r)| r[k])
                .collect()
        };
        let [cwt, fft, median] = [0, 1, 2].map(|k| Method::of(&pick(0.0, k), &pick(0.4, k)));
        speeds.push(PaperSpeed {
            rpm,
            contrast_cwt: cwt.contrast,
            contrast_fft: fft.contrast,
            vector_contrast_cwt: cwt.vector_contrast,
            vector_contrast_fft: fft.vector_contrast,
            healthy_2x_cwt: cwt.healthy_2x,
            cracked_2x_cwt: cwt.cracked_2x,
            healthy_2x_fft: fft.healthy_2x,
            cracked_2x_fft: fft.cracked_2x,
            cwt_median: median,
            seeds: a.common.seeds,
        });
    }
    if a.common.json {
        // Every window's 2X, so two analyses of the same scenarios can be compared window by window.
        let windows: Vec<_> = jobs.iter().zip(&res).map(|(&(rpm, depth, seed), r)| serde_json::json!({ "rpm": rpm, "depth": depth, "seed": seed, "cwt_2x_um": r[0].norm() * 1e6, "fft_2x_um": r[1].norm() * 1e6, "cwt_median_2x_um": r[2].norm() * 1e6 })).collect();
        let v = serde_json::json!({ "speeds": speeds, "windows": windows, "rig": a.rig.json(), "ensemble": a.common.ensemble, "antithetic": a.common.antithetic, "noise_seed": a.common.noise_seed, "decimate": a.common.decimate, "wall_s": t0.elapsed().as_secs_f64() });
        println!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        println!("paper study ({:?} interference, assembly {}): healthy vs 40 % crack, disk-2 vertical, one 4 s window per seed, {} seeds, I = {}", a.rig.case, a.rig.assembly_seed, a.common.seeds, a.common.ensemble);
        println!(
            "{:>6} {:>13} {:>22} {:>22} {:>9} {:>9}",
            "rpm", "method", "healthy 2X (um)", "cracked 2X (um)", "contrast", "vector"
        );
        let f = |x: Stat| format!("{:.3} +- {:.3}", x.mean_um, x.sd_um);
        for s in &speeds {
            let rows = [
                (
                    "CWT (mean)",
                    s.healthy_2x_cwt,
                    s.cracked_2x_cwt,
                    s.contrast_cwt,
                    s.vector_contrast_cwt,
                ),
                (
                    "CWT (median)",
                    s.cwt_median.healthy_2x,
                    s.cwt_median.cracked_2x,
                    s.cwt_median.contrast,
                    s.cwt_median.vector_contrast,
                ),
                (
                    "raw FFT",
                    s.healthy_2x_fft,
                    s.cracked_2x_fft,
                    s.contrast_fft,
                    s.vector_contrast_fft,
                ),
            ];
            for (name, h, c, k, v) in rows {
                println!(
                    "{:>6} {name:>13} {:>22} {:>22} {k:>9.2} {v:>9.1}",
                    s.rpm,
                    f(h),
                    f(c)
                );
            }
        }
        println!("contrast: of the 2X amplitude; vector: of the 2X vector against the keyphasor (Mahalanobis distance of the group means)");
        println!("{:.0} s", t0.elapsed().as_secs_f64());
    }
    Ok(())
}

/// One channel of one window as a suite saves it (`--observations`): what the tracker judges,
/// and the rotor band's 1X-4X against the keyphasor, so that rules built later can be judged on
/// the same runs without running the twin and the analysis again.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq)]
struct ChannelRecord {
    /// 1X..4X of the rotor band (CEEMDAN-CWT) against the keyphasor at the window centre,
    /// [re, im], m.
    v: Vec<[f64; 2]>,
    /// 1X..4X amplitudes of the raw window (FFT), m.
    fft: Vec<f64>,
    /// Ridge coherence of 1X..4X.
    coherence: Vec<f64>,
    line_db_2x: f64,
    imfs: Vec<usize>,
}

#[derive(Serialize, Deserialize, Clone, Debug, PartialEq)]
struct WindowRecord {
    rpm: f64,
    /// Channels x and y.
    ch: Vec<ChannelRecord>,
}

/// One run of a suite: its job and its windows.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq)]
struct RunRecord {
    rpm: f64,
    /// Crack depth after the onset (0: a healthy run).
    depth: f64,
    seed: u64,
    assembly: u64,
    /// The window the crack appears in (a crack run), or the change of a cause run begins.
    onset: Option<usize>,
    /// What changes from the onset in a cause run (`study cause`); none in a detection suite.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    change: Option<rotorwatch::monitor::cause::Cause>,
    windows: Vec<WindowRecord>,
}

const CHANNELS: [&str; 2] = ["x", "y"];

impl WindowRecord {
    fn info(&self, k: usize) -> WindowInfo {
        WindowInfo {
            seq: k as u64,
            start_s: 4.0 * k as f64,
            end_s: 4.0 * (k + 1) as f64,
            end_ns: (4.0 * (k + 1) as f64 * 1e9) as u64,
            speed_rpm: self.rpm,
            slope_rpm_per_s: None,
        }
    }
}

impl ChannelRecord {
    /// The tracker's observation of the record (no bearing reading: the crack's levels do not
    /// read it).
    fn observation(&self, info: &WindowInfo) -> Observation {
        let vec = |k: usize| {
            self.v
                .get(k)
                .map_or(Vector::new(0.0, 0.0), |v| Vector::new(v[0], v[1]))
        };
        Observation {
            window_seq: info.seq,
            start_s: info.start_s,
            end_s: info.end_s,
            rpm: info.speed_rpm,
            v1: vec(0),
            v2: vec(1),
            v3: vec(2),
            fft_2x: self.fft.get(1).copied().unwrap_or(0.0),
            coherence_2x: self.coherence.get(1).copied().unwrap_or(0.0),
            line_db_2x: self.line_db_2x,
            bearing: None,
            imfs: self.imfs.clone(),
            quality: Ok(()),
        }
    }
}

/// One run through the twin and the window analysis, as the daemon's workers analyse windows:
/// its records. The tracking stage judges them after ([`judge_saved`]); the crack's levels do
/// not read the bearing analysis, so it is left out.
fn track(sc: &Scenario, an: &mut WindowAnalyzer, windows: usize) -> Result<Vec<WindowRecord>> {
    track_channels(sc, an, windows, &[0, 1])
}

/// [`track`] of the simulator's channels `chans` (indices into its outputs).
fn track_channels(
    sc: &Scenario,
    an: &mut WindowAnalyzer,
    windows: usize,
    chans: &[usize],
) -> Result<Vec<WindowRecord>> {
    let mut records = Vec::with_capacity(windows);
    rotorwatch::pipeline::depth::twin_windows(sc, an, WINDOW, windows, chans, |_, w| {
        let ch = w
            .channels
            .iter()
            .map(|(w, v)| ChannelRecord {
                v: v.iter().map(|v| [v.re, v.im]).collect(),
                fft: w.fft.iter().map(|o| o.amplitude).collect(),
                coherence: w.cwt.iter().map(|o| o.coherence).collect(),
                line_db_2x: w.line_db_2x,
                imfs: w.selection.chosen.clone(),
            })
            .collect();
        records.push(WindowRecord { rpm: w.rpm, ch });
        Ok(())
    })?;
    Ok(records)
}

/// A run's alerts through the daemon's tracking stage with `tracker`.
fn judge_alerts(
    run: &RunRecord,
    tracker: &TrackerConfig,
) -> Vec<rotorwatch::pipeline::alert::Alert> {
    judge_alerts_with(run, tracker, None)
}

/// [`judge_alerts`], each raised crack alert followed by its depth alert from `tables` when given.
fn judge_alerts_with(
    run: &RunRecord,
    tracker: &TrackerConfig,
    tables: Option<Vec<SensitivityTable>>,
) -> Vec<rotorwatch::pipeline::alert::Alert> {
    let names: Vec<String> = CHANNELS.iter().map(|s| s.to_string()).collect();
    let judged = run
        .windows
        .iter()
        .enumerate()
        .map(|(k, w)| {
            let info = w.info(k);
            let results =
                w.ch.iter()
                    .zip(&names)
                    .map(|(c, n)| ChannelResult::of(n, c.observation(&info)))
                    .collect();
            (info, results)
        })
        .collect();
    let mut track = Track::new(
        Tracker::new(tracker.clone(), Baseline::new(tracker.band_rpm)),
        "study",
        names,
    );
    if let Some(t) = tables {
        track = track.with_depth(DepthTables::ready(t));
    }
    judge_track(track, judged)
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

fn detection(a: DetectionArgs) -> Result<()> {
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

/// A POD table's depths that have runs.
fn pod_rows(pod: &serde_json::Value) -> Vec<serde_json::Value> {
    pod["depths"]
        .as_array()
        .into_iter()
        .flatten()
        .filter(|d| d["runs"].as_u64() > Some(0))
        .cloned()
        .collect()
}

/// A POD row's depth, % of the diameter.
fn depth_pct(d: &serde_json::Value) -> f64 {
    100.0 * d["depth"].as_f64().unwrap_or(0.0)
}

/// The rules' figure: each rule's detected fraction against depth pooled over the speeds and
/// assemblies, with its 95 % interval ends as dots.
fn rules_figure(
    path: &std::path::Path,
    pooled: &[(String, serde_json::Value)],
    assemblies: usize,
) -> Result<()> {
    use rotorwatch::plot::{self, LineChart, Series};
    let (rows, x) = (pod_rows, depth_pct);
    let colors = [plot::BLUE_, plot::ORANGE_, plot::GREEN_, plot::RED_];
    let mut series = Vec::new();
    let mut scatter = Vec::new();
    for ((label, pod), &color) in pooled.iter().zip(colors.iter().cycle()) {
        let mut pts: Vec<(f64, f64)> = rows(pod)
            .iter()
            .map(|d| (x(d), d["pod"].as_f64().unwrap_or(0.0)))
            .collect();
        pts.sort_by(|a, b| a.0.total_cmp(&b.0));
        series.push(Series {
            label: label.clone(),
            points: pts,
            color,
        });
        let ends: Vec<(f64, f64)> = rows(pod)
            .iter()
            .flat_map(|d| {
                [
                    (x(d), d["ci95"][0].as_f64().unwrap_or(0.0)),
                    (x(d), d["ci95"][1].as_f64().unwrap_or(1.0)),
                ]
            })
            .collect();
        scatter.push(Series {
            label: format!("{label}, 95 % interval"),
            points: ends,
            color,
        });
    }
    let title = format!("Probability of detection within 10 windows ({assemblies} assemblies x 1000, 2000, 3000 rpm pooled)");
    let chart = LineChart {
        title: &title,
        x_desc: "crack depth, % of diameter",
        y_desc: "detected fraction",
        series,
        scatter,
        markers: vec![],
        x_range: None,
        y_range: Some((-0.02, 1.02)),
        equal_axes: false,
    };
    plot::line_chart_png(path, &chart).map_err(|e| anyhow::anyhow!("{e}"))?;
    Ok(())
}

/// A run's job: (rpm, depth (0 = healthy), seed, assembly).
type Job = (f64, f64, u64, u64);

/// A run's verdict: the first raised window (index), if any, how many raises, and its length.
struct Verdict {
    first: Option<usize>,
    raised: usize,
    windows: usize,
}

/// Windows before a crack run's onset by default: 8 learn the baseline, 4 more are healthy.
const ONSET: usize = 12;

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

/// The runs a suite saved with `--observations`.
fn load_runs(path: &std::path::Path) -> Result<Vec<RunRecord>> {
    use std::io::{BufRead, Read};
    let name = || format!("--from-observations {}", path.display());
    let f = std::fs::File::open(path).with_context(name)?;
    let mut reader = std::io::BufReader::new(f);
    let mut runs = Vec::new();
    let mut buf = Vec::new();
    for i in 1.. {
        buf.clear();
        // A line is read no further than the longest run a suite writes (a day of windows is
        // about 20 MB), whatever the file holds.
        let n = reader
            .by_ref()
            .take(MAX_RUN_LINE as u64 + 1)
            .read_until(b'\n', &mut buf)
            .with_context(|| format!("{}: line {i}", name()))?;
        if n == 0 {
            break;
        }
        anyhow::ensure!(
            buf.len() <= MAX_RUN_LINE,
            "{}: line {i}: longer than {MAX_RUN_LINE} bytes: not a saved run",
            name()
        );
        let line = std::str::from_utf8(&buf)
            .with_context(|| format!("{}: line {i}: not UTF-8", name()))?;
        if line.trim().is_empty() {
            continue;
        }
        let run: RunRecord = serde_json::from_str(line)
            .with_context(|| format!("{}: line {i}: not a saved run", name()))?;
        anyhow::ensure!(
            run.windows.iter().all(|w| w.ch.len() == CHANNELS.len()),
            "{}: line {i}: a window without {} channels",
            name(),
            CHANNELS.len()
        );
        runs.push(run);
    }
    anyhow::ensure!(!runs.is_empty(), "{}: no runs", name());
    Ok(runs)
}

/// The longest line [`load_runs`] reads, bytes.
const MAX_RUN_LINE: usize = 64 << 20;

/// The runs of a saved detection suite (a `study cause` suite is refused: its runs are not
/// healthy or cracked).
fn detection_runs(path: &std::path::Path) -> Result<Vec<RunRecord>> {
    let runs = load_runs(path)?;
    anyhow::ensure!(
        runs.iter().all(|r| r.change.is_none()),
        "--from-observations {}: a suite of `study cause`, not of `study detection`",
        path.display()
    );
    Ok(runs)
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

/// Probability of detection within 10 windows per depth, pooled over the speeds (and whatever
/// `speeds` pooled), with exact 95 % intervals; and the false-alarm rate's 95 % upper bound.
/// A run alarmed before the onset counts as not detected.
fn pod_table(speeds: &[serde_json::Value], depths: &[f64]) -> serde_json::Value {
    use rotorwatch::dsp::stats::{clopper_pearson, poisson_upper};
    let u = |v: &serde_json::Value| v.as_u64().unwrap_or(0);
    let rows: Vec<_> = depths
        .iter()
        .enumerate()
        .map(|(i, &d)| {
            let (k, n) = speeds.iter().fold((0, 0), |(k, n), s| (k + u(&s["depths"][i]["within_10"]), n + u(&s["depths"][i]["runs"])));
            let (lo, hi) = clopper_pearson(k, n, 0.95);
            serde_json::json!({"depth": d, "within_10": k, "runs": n, "pod": if n > 0 { k as f64 / n as f64 } else { f64::NAN }, "ci95": [lo, hi]})
        })
        .collect();
    let alarms: u64 = speeds.iter().map(|s| u(&s["false_alarms"])).sum();
    let hours: f64 = speeds
        .iter()
        .map(|s| s["healthy_hours"].as_f64().unwrap_or(0.0))
        .sum();
    serde_json::json!({"depths": rows, "false_alarms": alarms, "healthy_hours": hours,
        "false_alarms_per_hour_upper95": if hours > 0.0 { poisson_upper(alarms, 0.95) / hours } else { f64::INFINITY }})
}

/// The POD figure: detected fraction against depth pooled over everything (drawn first, so the
/// assemblies' curves show on it) and per assembly pooled over the speeds, 95 % interval ends of
/// the pooled figure as dots.
fn pod_figure(
    path: &std::path::Path,
    pooled: &serde_json::Value,
    per_assembly: &[(u64, serde_json::Value)],
) -> Result<()> {
    use rotorwatch::plot::{self, LineChart, Series};
    let (rows, x) = (pod_rows, depth_pct);
    let curve = |pod: &serde_json::Value| {
        rows(pod)
            .iter()
            .map(|d| (x(d), d["pod"].as_f64().unwrap_or(0.0)))
            .collect::<Vec<_>>()
    };
    let mut series = vec![Series {
        label: "pooled".into(),
        points: curve(pooled),
        color: plot::BLACK_,
    }];
    let colors = [
        plot::BLUE_,
        plot::GREEN_,
        plot::ORANGE_,
        plot::RED_,
        plot::GREY_,
    ];
    for ((asm, pod), &color) in per_assembly.iter().zip(colors.iter().cycle()) {
        series.push(Series {
            label: format!("assembly {asm}"),
            points: curve(pod),
            color,
        });
    }
    let ends: Vec<(f64, f64)> = rows(pooled)
        .iter()
        .flat_map(|d| {
            [
                (x(d), d["ci95"][0].as_f64().unwrap_or(0.0)),
                (x(d), d["ci95"][1].as_f64().unwrap_or(1.0)),
            ]
        })
        .collect();
    let scatter = vec![Series {
        label: "pooled 95 % interval".into(),
        points: ends,
        color: plot::GREY_,
    }];
    let chart = LineChart {
        title: "Probability of detection within 10 windows (1000, 2000, 3000 rpm pooled)",
        x_desc: "crack depth, % of diameter",
        y_desc: "detected fraction",
        series,
        scatter,
        markers: vec![],
        x_range: None,
        y_range: Some((-0.02, 1.02)),
        equal_axes: false,
    };
    plot::line_chart_png(path, &chart).map_err(|e| anyhow::anyhow!("{e}"))?;
    Ok(())
}

/// The sensitivity table at `rpm` from twin runs without interference (the crack's own 2X
/// response): per channel, the second window's 2X at each depth less the one at depth 0.
fn sensitivity_tables(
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

fn depth(a: DepthArgs) -> Result<()> {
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

#[derive(Args, Debug)]
pub struct EstimateArgs {
    /// A run directory (`run --out`).
    pub run_dir: std::path::PathBuf,
    /// The rig's twin scenario whose model builds the sensitivity table (default: the run's
    /// own `source.scenario` for a twin run, else the embedded default rig).
    #[arg(long)]
    pub scenario: Option<String>,
    /// Judged windows at the run's end whose change is fitted (the depth now).
    #[arg(value_parser = super::InRange(1usize, 10_000), long, default_value_t = 5)]
    pub windows: usize,
    /// Ensemble size of the table's analysis (default: the run's `analysis.ensemble`).
    #[arg(value_parser = super::InRange(2usize, 1000), long)]
    pub ensemble: Option<usize>,
    /// Depths of the sensitivity table, as `study depth --table-depths`.
    #[arg(value_parser = super::InRange(0.0, 0.5), long, value_delimiter = ',', default_value = "0.025,0.05,0.075,0.1,0.125,0.15,0.175,0.2,0.225,0.25,0.3,0.35,0.4,0.45,0.5")]
    pub table_depths: Vec<f64>,
    #[arg(value_parser = super::InRange(0.0, 10.0), long, default_value_t = 0.1)]
    pub model_rel: f64,
    #[arg(long)]
    pub json: bool,
}

/// `rotorwatch estimate RUN_DIR`: the crack depth a run's raised crack alert points to, from
/// the change of its channels' 2X over the last judged windows against the twin's table.
pub fn estimate(a: EstimateArgs) -> Result<()> {
    let run = super::figures::RunData::load(&a.run_dir)?;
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
    let base = super::run::resolve_scenario(&scenario)?;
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
