//! The tracking stage: per-channel results of the workers in, judged windows and alerts out, in
//! window order. [`Track::step`] is synchronous and the daemon's only tracking path; `study
//! detection` drives the same step.
//!
//! - Reassembly: a window is complete when every analysed channel's unit is in, or failed (by a
//!   worker's caught panic or by the supervisor); windows are judged strictly in sequence, so
//!   results that arrive out of order wait for their predecessors.
//! - Tracking: each channel's observation goes to the [`Tracker`] (baseline per speed band,
//!   acceptance region, M of N, latching); with `tracker.xy_vote` the first two channels vote and
//!   only the voted event raises an alert (the channels' own raises are evidence, kept in their
//!   `/tracker` records).
//! - Notices from the source (a live publisher gone silent) take their place in the sequence:
//!   they apply once every window published before them is judged, and turn every channel
//!   not-OK; the next good window turns it OK again.
//! - Machine state ([`crate::monitor::transient`]): each window's state from its speed and the
//!   speed's slope over its revolutions. Steady windows go to the speed-band tracker; in a
//!   run-up or coast-down every channel's revolutions collect into a transient record, which is
//!   learned or judged when the transient ends (or the run does: [`Track::finish`]); slow-roll
//!   windows keep the slow-roll vectors the next transient is compensated with. Windows that
//!   are not steady still turn channels not-OK on bad data.
//! - Crack depth (`[depth]`): a raised crack alert is followed, [`DEPTH_WINDOWS`] windows on,
//!   by a `depth` alert fitting the mean 2X change to the twin's table ([`super::depth`]).
//! - Every event becomes one [`Alert`], numbered from 1 per run.

use std::collections::BTreeMap;

use crate::monitor::transient::{
    self, Direction, MachineState, OpenTransient, SlowRoll, StateMachine, TransientConfig,
    TransientRecord, TransientVerdict,
};
use crate::monitor::{Assessment, EventKind, Level, Observation, QualityFault, Tracker, Vector};

use crate::monitor::cause::Cause;
use crate::monitor::depth::mean_change;

use super::alert::Alert;
use super::analyzer::{ChannelResult, Outcome};
use super::depth::DepthTables;

/// A window the dispatcher published.
#[derive(Debug, Clone, PartialEq)]
pub struct WindowInfo {
    pub seq: u64,
    pub start_s: f64,
    pub end_s: f64,
    /// Time just past the window's last sample, source clock, ns.
    pub end_ns: u64,
    pub speed_rpm: f64,
    /// The speed's rate of change over the window's revolutions, rpm/s (None: no keyphasor).
    pub slope_rpm_per_s: Option<f64>,
}

/// What the source reports between windows.
#[derive(Debug, Clone, PartialEq)]
pub enum Notice {
    /// No frame for this long: every channel is not OK until data returns.
    Silent { reason: String },
}

#[derive(Debug)]
pub enum TrackInput {
    Published(WindowInfo),
    Outcome(Outcome),
    /// Applies after every window with a sequence below `before_seq`.
    Notice {
        before_seq: u64,
        notice: Notice,
    },
    /// Clear latched levels (SIGUSR1).
    Reset,
}

/// A judged window.
#[derive(Debug)]
pub struct TrackedWindow {
    pub info: WindowInfo,
    pub state: MachineState,
    pub channels: Vec<(ChannelResult, Assessment)>,
    /// Longest unit of the window, s.
    pub processing_s: f64,
    pub workers: Vec<usize>,
}

/// One channel of a window as its worker finished it: the result, the seconds it took, the
/// worker.
type ChannelDone = (ChannelResult, f64, usize);

// An alert is the large variant; they are few and short-lived, so it is kept inline.
#[allow(clippy::large_enum_variant)]
#[derive(Debug)]
pub enum Tracked {
    Window(Box<TrackedWindow>),
    Failed {
        info: WindowInfo,
        reason: String,
    },
    Alert(Alert),
    /// A finished run-up or coast-down of one channel, with its verdict when it was judged.
    Transient(Box<(TransientRecord, Option<TransientVerdict>)>),
}

enum Finished {
    Done {
        channels: Vec<ChannelResult>,
        processing_s: f64,
        workers: Vec<usize>,
    },
    Failed {
        reason: String,
    },
}

/// Windows of 2X change a depth alert averages, the raised one first (`rotorwatch estimate`'s
/// default): one window's change carries the misalignment's breathing and, right after a step,
/// the sequential model's lag; five average both out.
pub const DEPTH_WINDOWS: usize = 5;

/// A raised crack alert whose depth is being collected.
struct PendingDepth {
    raised: Alert,
    /// Indices into the stage's channels.
    channels: Vec<usize>,
    band: i64,
    /// Per channel, the 2X change of each window from the raised one.
    changes: Vec<Vec<Vector>>,
}

pub struct Track {
    pub tracker: Tracker,
    rig: String,
    channels: Vec<String>,
    xy_vote: bool,
    infos: BTreeMap<u64, WindowInfo>,
    partial: BTreeMap<u64, Vec<Option<ChannelDone>>>,
    finished: BTreeMap<u64, Finished>,
    notices: BTreeMap<u64, Vec<Notice>>,
    next_seq: u64,
    alert_seq: u64,
    last_end_s: f64,
    transient_cfg: TransientConfig,
    machine: StateMachine,
    /// Per channel (in `channels` order): the transient being recorded, the slow-roll vectors.
    open: Vec<Option<OpenTransient>>,
    slow_roll: Vec<SlowRoll>,
    /// The twin's depth tables (`[depth]`), when enabled, and the raised alerts awaiting theirs.
    depth: Option<DepthTables>,
    pending_depth: Vec<PendingDepth>,
}

impl Track {
    pub fn new(tracker: Tracker, rig: &str, channels: Vec<String>) -> Self {
        let xy_vote = tracker.config().xy_vote;
        let n = channels.len();
        let tc = TransientConfig::default();
        Self {
            tracker,
            rig: rig.into(),
            channels,
            xy_vote,
            infos: BTreeMap::new(),
            partial: BTreeMap::new(),
            finished: BTreeMap::new(),
            notices: BTreeMap::new(),
            next_seq: 0,
            alert_seq: 0,
            last_end_s: 0.0,
            machine: StateMachine::new(tc.clone()),
            transient_cfg: tc,
            open: vec![None; n],
            slow_roll: vec![SlowRoll::default(); n],
            depth: None,
            pending_depth: Vec::new(),
        }
    }

    /// The stage with these transient settings.
    pub fn with_transients(mut self, cfg: TransientConfig) -> Self {
        self.machine = StateMachine::new(cfg.clone());
        self.transient_cfg = cfg;
        self
    }

    /// Raised crack alerts are followed by their depth from `tables`; the tables of the bands
    /// already learned are asked for now, so they are built while the run starts.
    pub fn with_depth(mut self, mut tables: DepthTables) -> Self {
        for ch in &self.channels {
            for band in self.tracker.baseline.learned_centres(ch) {
                tables.want(band);
            }
        }
        self.depth = Some(tables);
        self
    }

    /// The channels (indices into `channels`) and band a raised crack event's depth is read on:
    /// both voting channels for a vote, else its own; None when depth is off or the event is
    /// not a crack's.
    fn depth_channels(&self, e: &crate::monitor::Event) -> Option<(Vec<usize>, i64)> {
        self.depth.as_ref()?;
        if e.kind != EventKind::Raised
            || e.defect.is_some()
            || e.cause.first().is_some_and(|c| c.cause != Cause::Crack)
        {
            return None;
        }
        let which: Vec<usize> = if e.voted {
            vec![0, 1]
        } else {
            self.channels
                .iter()
                .position(|n| *n == e.channel)
                .into_iter()
                .collect()
        };
        let first = self.channels.get(*which.first()?)?;
        Some((which, self.tracker.baseline.band_of(first, e.rpm)))
    }

    /// Adds the window's 2X change per channel (`now`, in `channels` order) to each pending
    /// depth and alerts those with [`DEPTH_WINDOWS`] of them.
    fn collect_depths(
        &mut self,
        now: &[Option<Vector>],
        window: (u64, f64, f64),
        now_ns: u64,
        out: &mut Vec<Tracked>,
    ) {
        for p in &mut self.pending_depth {
            for (k, changes) in p.channels.iter().zip(p.changes.iter_mut()) {
                changes.extend(now.get(*k).copied().flatten());
            }
        }
        let (done, rest): (Vec<PendingDepth>, Vec<PendingDepth>) =
            std::mem::take(&mut self.pending_depth)
                .into_iter()
                .partition(|p| p.changes.iter().all(|c| c.len() >= DEPTH_WINDOWS));
        self.pending_depth = rest;
        for p in done {
            self.depth_alert(p, Some(window), now_ns, out);
        }
    }

    /// The depth alert of `p`, about the last window it read (`window`: sequence, start and end,
    /// s; None keeps the raise's): the mean change per channel over its windows against the
    /// band's table (each mean's SD from the windows' spread, at least 2 % of it).
    fn depth_alert(
        &mut self,
        p: PendingDepth,
        window: Option<(u64, f64, f64)>,
        now_ns: u64,
        out: &mut Vec<Tracked>,
    ) {
        let Some(tables) = self.depth.as_mut() else {
            return;
        };
        let used: Vec<usize> = (0..p.channels.len())
            .filter(|&i| !p.changes[i].is_empty())
            .collect();
        if used.is_empty() {
            return;
        }
        let (observed, sd): (Vec<Vector>, Vec<f64>) =
            used.iter().map(|&i| mean_change(&p.changes[i])).unzip();
        let chans: Vec<usize> = used.iter().map(|&i| p.channels[i]).collect();
        let windows = used.iter().map(|&i| p.changes[i].len()).min().unwrap_or(0);
        let mut a = p.raised;
        let raised_seq = a.sequence;
        a.kind = super::alert::AlertKind::Depth;
        a.decision_time_ns = now_ns;
        if let Some((seq, start_s, end_s)) = window {
            (a.window_seq, a.start_s, a.end_s) = (seq, start_s, end_s);
        }
        match tables.estimate(p.band, &chans, &observed, &sd) {
            Ok(e) => {
                a.message = format!("{}: crack depth {:.1} % of the diameter (95 % interval {:.1}-{:.1} %){}, from its 2X change over {windows} window(s) after alert {raised_seq} against the twin's table at {} rpm", a.channel, 100.0 * e.depth, 100.0 * e.lo, 100.0 * e.hi, if e.beyond_table { ", at the table's deepest: it may be deeper" } else { "" }, p.band);
                a.depth_estimate = Some(e);
            }
            Err(err) => {
                a.message = format!(
                    "{}: no crack depth for alert {raised_seq}: {err}",
                    a.channel
                )
            }
        }
        self.alert_seq += 1;
        a.sequence = self.alert_seq;
        out.push(Tracked::Alert(a));
    }

    /// The end of the run: every transient still open is finished (recorded, learned or
    /// judged).
    pub fn finish(&mut self, now_ns: u64, out: &mut Vec<Tracked>) {
        for k in 0..self.channels.len() {
            self.close(k, now_ns, out);
        }
        // A run that ends before a raise has its depth windows: the depth from those it has.
        for p in std::mem::take(&mut self.pending_depth) {
            self.depth_alert(p, None, now_ns, out);
        }
    }

    /// Finishes channel `k`'s open transient, if any.
    fn close(&mut self, k: usize, now_ns: u64, out: &mut Vec<Tracked>) {
        let Some(t) = self.open[k].take() else { return };
        let rec = t.finish();
        let unit = self.tracker.unit(&rec.channel);
        let (verdict, event) =
            transient::conclude(&self.transient_cfg, &mut self.tracker.baseline, &rec, &unit);
        out.push(Tracked::Transient(Box::new((rec, verdict))));
        if let Some(e) = event {
            let a = self.alert(&e, now_ns);
            out.push(Tracked::Alert(a));
        }
    }

    /// The next window to be judged: every one below it is.
    pub fn next_seq(&self) -> u64 {
        self.next_seq
    }

    /// Windows published and not yet judged.
    pub fn in_flight(&self) -> usize {
        self.infos.len()
    }

    pub fn alerts_sent(&self) -> u64 {
        self.alert_seq
    }

    /// Takes one input; appends what it completes to `out`. `now_ns` stamps the alerts.
    pub fn step(&mut self, input: TrackInput, now_ns: u64, out: &mut Vec<Tracked>) {
        match input {
            TrackInput::Published(info) => {
                self.infos.insert(info.seq, info);
            }
            TrackInput::Outcome(Outcome::Unit {
                seq,
                channel,
                result,
                processing_s,
                worker,
            }) if seq >= self.next_seq && channel < self.channels.len() => {
                let units = self
                    .partial
                    .entry(seq)
                    .or_insert_with(|| vec![None; self.channels.len()]);
                units[channel] = Some((*result, processing_s, worker));
                if units.iter().all(Option::is_some) {
                    let units: Vec<_> = self
                        .partial
                        .remove(&seq)
                        .unwrap_or_default()
                        .into_iter()
                        .flatten()
                        .collect();
                    let processing_s = units.iter().map(|u| u.1).fold(0.0, f64::max);
                    let workers = units.iter().map(|u| u.2).collect();
                    let channels = units.into_iter().map(|u| u.0).collect();
                    // A failure recorded by the supervisor stands.
                    self.finished.entry(seq).or_insert(Finished::Done {
                        channels,
                        processing_s,
                        workers,
                    });
                }
            }
            TrackInput::Outcome(Outcome::Failed { seq, reason }) if seq >= self.next_seq => {
                self.partial.remove(&seq);
                self.finished
                    .entry(seq)
                    .or_insert(Finished::Failed { reason });
            }
            TrackInput::Outcome(_) => {}
            TrackInput::Notice { before_seq, notice } => self
                .notices
                .entry(before_seq.max(self.next_seq))
                .or_default()
                .push(notice),
            TrackInput::Reset => {
                for e in self.tracker.reset() {
                    out.push(Tracked::Alert(self.alert(&e, now_ns)));
                }
            }
        }
        self.drain(now_ns, out);
    }

    /// Every window still in flight fails with `reason` (shutdown before it finished).
    pub fn fail_in_flight(&mut self, reason: &str, now_ns: u64, out: &mut Vec<Tracked>) {
        let seqs: Vec<u64> = self.infos.keys().copied().collect();
        for seq in seqs {
            self.finished.entry(seq).or_insert(Finished::Failed {
                reason: reason.into(),
            });
        }
        self.drain(now_ns, out);
    }

    /// A storage-state alert (see [`Alert::storage`]), numbered in the run's alert sequence.
    pub fn storage(&mut self, ok: bool, message: &str, now_ns: u64, out: &mut Vec<Tracked>) {
        self.alert_seq += 1;
        out.push(Tracked::Alert(Alert::storage(
            self.alert_seq,
            &self.rig,
            ok,
            self.next_seq,
            self.last_end_s,
            crate::monitor::Level::Normal,
            message,
            now_ns,
        )));
    }

    fn alert(&mut self, e: &crate::monitor::Event, now_ns: u64) -> Alert {
        if e.kind == EventKind::Learned && e.defect.is_none() && !e.voted && now_ns > 0 {
            // The band's learning time: what the fleet status reports as the baseline's age.
            let b = &mut self.tracker.baseline;
            let band = b.band_of(&e.channel, e.rpm);
            if let Some(s) = b
                .channels
                .get_mut(&e.channel)
                .and_then(|m| m.get_mut(&band))
                .filter(|s| s.learned && s.learned_unix_ns.is_none())
            {
                s.learned_unix_ns = Some(now_ns);
            }
        }
        if e.kind == EventKind::Learned && e.defect.is_none() && !e.voted {
            if let Some(t) = self.depth.as_mut() {
                t.want(self.tracker.baseline.band_of(&e.channel, e.rpm));
            }
        }
        self.alert_seq += 1;
        Alert::from_event(self.alert_seq, &self.rig, e, now_ns)
    }

    fn drain(&mut self, now_ns: u64, out: &mut Vec<Tracked>) {
        loop {
            if let Some(notices) = self.notices.remove(&self.next_seq) {
                for n in notices {
                    self.apply(n, now_ns, out);
                }
            }
            let Some(info) = self.infos.get(&self.next_seq).cloned() else {
                break;
            };
            let Some(f) = self.finished.remove(&self.next_seq) else {
                break;
            };
            self.infos.remove(&self.next_seq);
            self.last_end_s = info.end_s;
            match f {
                Finished::Failed { reason } => {
                    let level = self
                        .channels
                        .iter()
                        .filter_map(|c| self.tracker.level(c))
                        .max()
                        .unwrap_or(Level::Learning);
                    self.alert_seq += 1;
                    out.push(Tracked::Alert(Alert::failed_window(
                        self.alert_seq,
                        &self.rig,
                        info.seq,
                        info.start_s,
                        info.end_s,
                        level,
                        &reason,
                        now_ns,
                    )));
                    out.push(Tracked::Failed { info, reason });
                }
                Finished::Done {
                    channels,
                    processing_s,
                    workers,
                } => self.judge(info, channels, processing_s, workers, now_ns, out),
            }
            self.next_seq += 1;
        }
    }

    fn judge(
        &mut self,
        info: WindowInfo,
        channels: Vec<ChannelResult>,
        processing_s: f64,
        workers: Vec<usize>,
        now_ns: u64,
        out: &mut Vec<Tracked>,
    ) {
        let before = self.machine.state();
        let state = if self.transient_cfg.enabled {
            self.machine.step(
                0.5 * (info.start_s + info.end_s),
                info.speed_rpm,
                info.slope_rpm_per_s,
            )
        } else {
            MachineState::Steady
        };
        let mut events = Vec::new();
        let mut closed = Vec::new();
        let mut judged = Vec::with_capacity(channels.len());
        for c in channels {
            let k = self.channels.iter().position(|n| *n == c.name).unwrap_or(0);
            let direction = Direction::of(state);
            if self.open[k]
                .as_ref()
                .is_some_and(|t| Some(t.direction) != direction)
            {
                self.close(k, now_ns, &mut closed);
            }
            let a = match state {
                MachineState::Steady => self.tracker.observe(&c.name, &c.obs, &mut events),
                _ => {
                    if let Some(d) = direction.filter(|_| c.obs.quality.is_ok()) {
                        let (cfg, sr) = (&self.transient_cfg, &mut self.slow_roll[k]);
                        let t = self.open[k].get_or_insert_with(|| {
                            OpenTransient::new(
                                &c.name,
                                d,
                                info.start_s,
                                cfg.bin_rpm,
                                std::mem::take(sr).mean(),
                            )
                        });
                        t.add(&c.revolutions, c.revolutions_reference, info.end_s);
                    } else if state == MachineState::SlowRoll && c.obs.quality.is_ok() {
                        if before != MachineState::SlowRoll {
                            self.slow_roll[k] = SlowRoll::default();
                        }
                        self.slow_roll[k].add(&c.revolutions);
                    }
                    self.tracker.hold(&c.name, &c.obs, &mut events)
                }
            };
            judged.push((c, a));
        }
        // Channel raises first: one given to a bearing defect leaves its channel's level as it
        // was, which the vote then reads.
        self.tracker.attribute(&mut events);
        for (c, a) in judged.iter_mut() {
            if let Some(level) = self.tracker.level(&c.name) {
                a.level = level;
            }
        }
        if self.xy_vote && judged.len() >= 2 {
            let last = &judged[judged.len() - 1].0.obs;
            if let Some(e) = self
                .tracker
                .vote(&judged[0].0.name, &judged[1].0.name, last)
            {
                events.push(e);
            }
        }
        self.tracker.attribute(&mut events);
        // The 2X change of each channel for depths (the sequential rule's implied change where it
        // judged, else the 2X less its baseline: as `rotorwatch estimate` reads a run).
        let changes: Vec<Option<Vector>> = match self.depth {
            Some(_) => self
                .channels
                .iter()
                .map(|n| {
                    judged
                        .iter()
                        .find(|(c, _)| c.name == *n)
                        .filter(|(_, a)| a.ok)
                        .and_then(|(c, a)| {
                            a.seq_change.or_else(|| a.baseline_2x.map(|b| c.obs.v2 - b))
                        })
                })
                .collect(),
            None => Vec::new(),
        };
        let window = (info.seq, info.start_s, info.end_s);
        out.push(Tracked::Window(Box::new(TrackedWindow {
            info,
            state,
            channels: judged,
            processing_s,
            workers,
        })));
        out.append(&mut closed);
        for e in &events {
            // With voting, the channels' own raises are evidence; the voted event alerts.
            if self.xy_vote && e.kind == EventKind::Raised && !e.voted {
                continue;
            }
            let a = self.alert(e, now_ns);
            if let Some((channels, band)) = self.depth_channels(e) {
                let n = channels.len();
                self.pending_depth.push(PendingDepth {
                    raised: a.clone(),
                    channels,
                    band,
                    changes: vec![Vec::new(); n],
                });
            }
            out.push(Tracked::Alert(a));
        }
        if self.depth.is_some() {
            self.collect_depths(&changes, window, now_ns, out);
        }
    }

    fn apply(&mut self, n: Notice, now_ns: u64, out: &mut Vec<Tracked>) {
        let Notice::Silent { reason } = n;
        let mut events = Vec::new();
        for ch in self.channels.clone() {
            let obs = Observation {
                window_seq: self.next_seq,
                start_s: self.last_end_s,
                end_s: self.last_end_s,
                rpm: 0.0,
                v1: Vector::new(0.0, 0.0),
                v2: Vector::new(0.0, 0.0),
                v3: Vector::new(0.0, 0.0),
                fft_2x: 0.0,
                coherence_2x: 0.0,
                line_db_2x: 0.0,
                bearing: None,
                imfs: vec![],
                quality: Err(QualityFault::SourceSilent(reason.clone())),
            };
            self.tracker.observe(&ch, &obs, &mut events);
        }
        for e in &events {
            let a = self.alert(e, now_ns);
            out.push(Tracked::Alert(a));
        }
    }
}

/// Judges a whole sequence of windows' per-channel results as the daemon does and returns the
/// alerts (stamped 0). `study detection` and the daemon-equivalence test run this.
pub fn judge_sequence(
    tracker: Tracker,
    rig: &str,
    channels: Vec<String>,
    windows: Vec<(WindowInfo, Vec<ChannelResult>)>,
) -> Vec<Alert> {
    judge_track(Track::new(tracker, rig, channels), windows)
}

/// [`judge_sequence`] through a stage already built (with depth tables, say).
pub fn judge_track(mut t: Track, windows: Vec<(WindowInfo, Vec<ChannelResult>)>) -> Vec<Alert> {
    let mut out = Vec::new();
    for (info, results) in windows {
        let seq = info.seq;
        t.step(TrackInput::Published(info), 0, &mut out);
        for (channel, r) in results.into_iter().enumerate() {
            t.step(
                TrackInput::Outcome(Outcome::Unit {
                    seq,
                    channel,
                    result: Box::new(r),
                    processing_s: 0.0,
                    worker: 0,
                }),
                0,
                &mut out,
            );
        }
    }
    t.finish(0, &mut out);
    out.into_iter()
        .filter_map(|t| {
            if let Tracked::Alert(a) = t {
                Some(a)
            } else {
                None
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::monitor::{Baseline, TrackerConfig};
    use crate::pipeline::alert::AlertKind;

    const CH: [&str; 2] = ["x", "y"];

    fn info(seq: u64) -> WindowInfo {
        WindowInfo {
            seq,
            start_s: 4.0 * seq as f64,
            end_s: 4.0 * (seq + 1) as f64,
            end_ns: (seq + 1) * 4_000_000_000,
            speed_rpm: 2000.0,
            slope_rpm_per_s: None,
        }
    }

    /// A unit whose 2X is `amp2` at 0 deg (1X 5 um); quality bad if `amp2` is NaN.
    fn unit(seq: u64, channel: usize, amp2: f64) -> TrackInput {
        let i = info(seq);
        let quality = if amp2.is_nan() {
            Err(QualityFault::NonFinite { index: 0 })
        } else {
            Ok(())
        };
        let obs = Observation {
            window_seq: seq,
            start_s: i.start_s,
            end_s: i.end_s,
            rpm: 2000.0,
            v1: Vector::new(5e-6, 0.0),
            v2: Vector::new(if amp2.is_nan() { 0.0 } else { amp2 }, 0.0),
            v3: Vector::new(0.0, 0.0),
            fft_2x: 0.0,
            coherence_2x: 1.0,
            line_db_2x: 30.0,
            bearing: None,
            imfs: vec![3],
            quality,
        };
        let result = ChannelResult::of(CH[channel], obs);
        TrackInput::Outcome(Outcome::Unit {
            seq,
            channel,
            result: Box::new(result),
            processing_s: 0.1,
            worker: channel,
        })
    }

    fn track(vote: bool) -> Track {
        let cfg = TrackerConfig {
            xy_vote: vote,
            learn_windows: 4,
            ..Default::default()
        };
        Track::new(
            Tracker::new(cfg.clone(), Baseline::new(cfg.band_rpm)),
            "rig",
            CH.iter().map(|s| s.to_string()).collect(),
        )
    }

    /// Feeds windows whose 2X per channel is given, in order; returns the alerts.
    fn feed(t: &mut Track, amps: &[[f64; 2]]) -> Vec<Alert> {
        let mut out = Vec::new();
        for (k, a) in amps.iter().enumerate() {
            let seq = t.next_seq().max(k as u64);
            t.step(TrackInput::Published(info(seq)), 0, &mut out);
            for c in 0..2 {
                t.step(unit(seq, c, a[c]), 0, &mut out);
            }
        }
        alerts(out)
    }

    fn alerts(out: Vec<Tracked>) -> Vec<Alert> {
        out.into_iter()
            .filter_map(|t| {
                if let Tracked::Alert(a) = t {
                    Some(a)
                } else {
                    None
                }
            })
            .collect()
    }

    /// Baseline scatter around 1 um (learn 4), then the given 2X.
    fn healthy() -> Vec<[f64; 2]> {
        [1.0, 1.01, 0.99, 1.0]
            .iter()
            .map(|&a| [a * 1e-6, a * 1e-6])
            .collect()
    }

    #[test]
    fn with_voting_only_the_voted_event_raises_an_alert() {
        let mut amps = healthy();
        // x alone moves: no alert with voting; then y follows: one voted alert.
        amps.extend([[3e-6, 1e-6], [3e-6, 1e-6], [3e-6, 1e-6]]);
        let mut t = track(true);
        let a = feed(&mut t, &amps);
        assert!(a.iter().all(|a| a.kind != AlertKind::Raised), "{a:?}");
        let b = feed(&mut t, &[[3e-6, 3e-6], [3e-6, 3e-6]]);
        let raised: Vec<_> = b.iter().filter(|a| a.kind == AlertKind::Raised).collect();
        assert_eq!(raised.len(), 1, "{b:?}");
        assert!(raised[0].voted && raised[0].channel == "x+y");
        // Without voting the channel itself alerts.
        let mut t = track(false);
        let mut amps = healthy();
        amps.extend([[3e-6, 1e-6], [3e-6, 1e-6]]);
        let a = feed(&mut t, &amps);
        assert!(
            a.iter()
                .any(|a| a.kind == AlertKind::Raised && a.channel == "x" && !a.voted),
            "{a:?}"
        );
    }

    /// A table whose change grows linearly along 0 deg on both channels: 10 um per unit depth.
    fn depth_track(vote: bool) -> Track {
        use crate::monitor::depth::SensitivityTable;
        let depths: Vec<f64> = (0..=10).map(|i| i as f64 * 0.05).collect();
        let ch: Vec<[f64; 2]> = depths.iter().map(|&d| [1e-5 * d, 0.0]).collect();
        track(vote).with_depth(DepthTables::ready(vec![SensitivityTable {
            rpm: 2000.0,
            depths,
            changes: vec![ch.clone(), ch],
        }]))
    }

    #[test]
    fn a_raised_crack_gets_its_depth_alert_from_five_windows_or_at_the_end_from_fewer() {
        // 2X from 1 um to 3 um: a change of 2 um, depth 0.2 on the table.
        let mut amps = healthy();
        amps.extend([[3e-6, 3e-6]; 6]);
        let a = feed(&mut depth_track(true), &amps);
        let raised: Vec<&Alert> = a.iter().filter(|a| a.kind == AlertKind::Raised).collect();
        let depth: Vec<&Alert> = a.iter().filter(|a| a.kind == AlertKind::Depth).collect();
        assert_eq!((raised.len(), depth.len()), (1, 1), "{a:?}");
        let (r, d) = (raised[0], depth[0]);
        assert!(r.voted && d.voted && d.channel == r.channel && r.depth_estimate.is_none());
        assert_eq!(
            d.window_seq,
            r.window_seq + DEPTH_WINDOWS as u64 - 1,
            "the raised window and four more"
        );
        let e = d.depth_estimate.unwrap();
        assert!(
            (e.depth - 0.2).abs() < 0.002 && e.lo <= 0.2 && 0.2 <= e.hi && !e.beyond_table,
            "{e:?}"
        );
        assert!(
            d.message.contains("crack depth 20.0 %")
                && d.message.contains(&format!("alert {}", r.sequence)),
            "{}",
            d.message
        );
        assert_eq!(
            a.iter().map(|a| a.sequence).collect::<Vec<_>>(),
            (1..=a.len() as u64).collect::<Vec<_>>(),
            "numbered in the run's sequence"
        );

        // The run ends two windows after the raise: the depth from what it has, at the end.
        let mut t = depth_track(false);
        let mut amps = healthy();
        amps.extend([[3e-6, 1e-6]; 3]);
        let mut a = feed(&mut t, &amps);
        assert!(
            a.iter()
                .any(|a| a.kind == AlertKind::Raised && a.channel == "x")
                && a.iter().all(|a| a.kind != AlertKind::Depth),
            "{a:?}"
        );
        let mut out = Vec::new();
        t.finish(0, &mut out);
        a = alerts(out);
        assert_eq!(a.len(), 1, "{a:?}");
        assert!(
            a[0].kind == AlertKind::Depth
                && a[0].channel == "x"
                && (a[0].depth_estimate.unwrap().depth - 0.2).abs() < 0.002,
            "{a:?}"
        );

        // Without tables no depth alert; with a table of another speed, a depth alert that says why.
        let mut amps = healthy();
        amps.extend([[3e-6, 3e-6]; 6]);
        assert!(feed(&mut track(true), &amps)
            .iter()
            .all(|a| a.kind != AlertKind::Depth && a.depth_estimate.is_none()));
        let mut t = track(true).with_depth(DepthTables::ready(vec![]));
        let d: Vec<Alert> = feed(&mut t, &amps)
            .into_iter()
            .filter(|a| a.kind == AlertKind::Depth)
            .collect();
        assert!(
            d.len() == 1
                && d[0].depth_estimate.is_none()
                && d[0].message.contains("no table for the 2000 rpm band"),
            "{d:?}"
        );
    }

    #[test]
    fn data_ok_after_a_danger_keeps_the_level_and_is_not_a_new_raise() {
        let mut amps = healthy();
        amps.extend([[9e-6, 1e-6], [9e-6, 1e-6], [f64::NAN, 1e-6], [9e-6, 1e-6]]);
        let mut t = track(false);
        let a = feed(&mut t, &amps);
        let kinds: Vec<(&str, AlertKind, Level)> = a
            .iter()
            .filter(|a| a.channel == "x")
            .map(|a| (a.channel.as_str(), a.kind, a.level))
            .collect();
        assert_eq!(
            kinds,
            vec![
                ("x", AlertKind::Learning, Level::Learning),
                ("x", AlertKind::Learned, Level::Normal),
                ("x", AlertKind::Raised, Level::Danger),
                ("x", AlertKind::NotOk, Level::Danger),
                ("x", AlertKind::Ok, Level::Danger)
            ]
        );
        let ok = a.iter().find(|a| a.kind == AlertKind::Ok).unwrap();
        assert_eq!(ok.log_level(), 2, "OK again is information");
        // Alerts are numbered from 1 without gaps.
        assert_eq!(
            a.iter().map(|a| a.sequence).collect::<Vec<_>>(),
            (1..=a.len() as u64).collect::<Vec<_>>()
        );
    }

    #[test]
    fn results_out_of_order_are_judged_in_window_order() {
        let mut t = track(false);
        let mut out = Vec::new();
        for s in 0..3 {
            t.step(TrackInput::Published(info(s)), 0, &mut out);
        }
        // Window 2 then 1 then 0 arrive; y of 0 last.
        for inp in [
            unit(2, 0, 1e-6),
            unit(2, 1, 1e-6),
            unit(1, 1, 1e-6),
            unit(1, 0, 1e-6),
            unit(0, 0, 1e-6),
        ] {
            t.step(inp, 0, &mut out);
        }
        assert!(out.is_empty(), "nothing before window 0 is complete");
        t.step(unit(0, 1, 1e-6), 0, &mut out);
        let seqs: Vec<u64> = out
            .iter()
            .filter_map(|t| {
                if let Tracked::Window(w) = t {
                    Some(w.info.seq)
                } else {
                    None
                }
            })
            .collect();
        assert_eq!(seqs, vec![0, 1, 2]);
        assert_eq!(t.in_flight(), 0);
        // A late duplicate of a judged window is ignored.
        t.step(unit(1, 0, 1e-6), 0, &mut out);
        assert_eq!(t.next_seq(), 3);
    }

    #[test]
    fn a_failed_window_is_an_alert_and_its_late_units_are_ignored() {
        let mut t = track(false);
        let mut out = Vec::new();
        t.step(TrackInput::Published(info(0)), 0, &mut out);
        t.step(unit(0, 0, 1e-6), 0, &mut out);
        t.step(
            TrackInput::Outcome(Outcome::Failed {
                seq: 0,
                reason: "worker 1 stalled for more than 60 s".into(),
            }),
            7,
            &mut out,
        );
        t.step(unit(0, 1, 1e-6), 0, &mut out);
        let a = alerts(out);
        assert_eq!(a.len(), 1);
        assert_eq!(
            (a[0].kind, a[0].channel.as_str(), a[0].decision_time_ns),
            (AlertKind::FailedWindow, "*", 7)
        );
        assert!(a[0].message.contains("stalled"));
    }

    #[test]
    fn a_silent_source_turns_channels_not_ok_after_the_windows_before_it() {
        let mut t = track(false);
        let mut out = Vec::new();
        t.step(TrackInput::Published(info(0)), 0, &mut out);
        t.step(
            TrackInput::Notice {
                before_seq: 1,
                notice: Notice::Silent {
                    reason: "no frame for 5 s".into(),
                },
            },
            0,
            &mut out,
        );
        assert!(out.is_empty(), "waits for window 0");
        t.step(unit(0, 0, 1e-6), 0, &mut out);
        t.step(unit(0, 1, 1e-6), 0, &mut out);
        let a = alerts(out);
        // Window 0 starts learning its band; then the silence.
        assert_eq!(
            a.iter()
                .map(|a| (a.channel.as_str(), a.kind))
                .collect::<Vec<_>>(),
            vec![
                ("x", AlertKind::Learning),
                ("y", AlertKind::Learning),
                ("x", AlertKind::NotOk),
                ("y", AlertKind::NotOk)
            ]
        );
        assert!(a[2].message.contains("no frame for 5 s"));
        let b = feed(&mut t, &[[1e-6, 1e-6]]);
        assert_eq!(
            b.iter().map(|a| a.kind).collect::<Vec<_>>(),
            vec![AlertKind::Ok, AlertKind::Ok]
        );
    }
}
