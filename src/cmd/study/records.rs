//! A suite's runs as it saves them (`--observations`): per window and channel, what the
//! tracker judges. Here they are made (the twin and the window analysis), judged through the
//! daemon's tracking stage, and loaded back, so that rules built later can judge the same runs.

use anyhow::{Context, Result};
use rotorwatch::dsp::analysis::WindowAnalyzer;
use rotorwatch::monitor::depth::SensitivityTable;
use rotorwatch::monitor::{Baseline, Observation, Tracker, TrackerConfig, Vector};
use rotorwatch::pipeline::analyzer::ChannelResult;
use rotorwatch::pipeline::depth::DepthTables;
use rotorwatch::pipeline::track::{judge_track, Track, WindowInfo};
use rotorwatch::twin::scenario::Scenario;
use serde::{Deserialize, Serialize};

use super::WINDOW;

/// One channel of one window as a suite saves it (`--observations`): what the tracker judges,
/// and the rotor band's 1X-4X against the keyphasor, so that rules built later can be judged on
/// the same runs without running the twin and the analysis again.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq)]
pub(super) struct ChannelRecord {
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
pub(super) struct WindowRecord {
    rpm: f64,
    /// Channels x and y.
    pub(super) ch: Vec<ChannelRecord>,
}

/// One run of a suite: its job and its windows.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq)]
pub(super) struct RunRecord {
    pub(super) rpm: f64,
    /// Crack depth after the onset (0: a healthy run).
    pub(super) depth: f64,
    pub(super) seed: u64,
    pub(super) assembly: u64,
    /// The window the crack appears in (a crack run), or the change of a cause run begins.
    pub(super) onset: Option<usize>,
    /// What changes from the onset in a cause run (`study cause`); none in a detection suite.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub(super) change: Option<rotorwatch::monitor::cause::Cause>,
    pub(super) windows: Vec<WindowRecord>,
}

pub(super) const CHANNELS: [&str; 2] = ["x", "y"];

impl WindowRecord {
    pub(super) fn info(&self, k: usize) -> WindowInfo {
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
    pub(super) fn observation(&self, info: &WindowInfo) -> Observation {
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
/// its records. The tracking stage judges them after
/// ([`judge_saved`](super::detection::judge_saved)); the crack's levels do not read the
/// bearing analysis, so it is left out.
pub(super) fn track(
    sc: &Scenario,
    an: &mut WindowAnalyzer,
    windows: usize,
) -> Result<Vec<WindowRecord>> {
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
pub(super) fn judge_alerts(
    run: &RunRecord,
    tracker: &TrackerConfig,
) -> Vec<rotorwatch::pipeline::alert::Alert> {
    judge_alerts_with(run, tracker, None)
}

/// [`judge_alerts`], each raised crack alert followed by its depth alert from `tables` when given.
pub(super) fn judge_alerts_with(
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

/// The runs a suite saved with `--observations`.
pub(super) fn load_runs(path: &std::path::Path) -> Result<Vec<RunRecord>> {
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
pub(super) fn detection_runs(path: &std::path::Path) -> Result<Vec<RunRecord>> {
    let runs = load_runs(path)?;
    anyhow::ensure!(
        runs.iter().all(|r| r.change.is_none()),
        "--from-observations {}: a suite of `study cause`, not of `study detection`",
        path.display()
    );
    Ok(runs)
}
