//! The tracker of one rig ([`Tracker`]): per channel and speed band, the baseline learned or
//! loaded, each window's 2X judged by the window and sequential rules and its 1X by the 1X
//! rule, M of N, hysteresis and latching, the bearing level beside them, not-OK on bad data,
//! x/y voting, and the ranked causes of a raised level. The method is in the docs of
//! [`crate::monitor`].

use std::collections::VecDeque;

use super::bearing::{self, BearingRules, BearingStats, BearingVerdict};
use super::{
    cause, sequential, Acceptance, AcceptanceEllipse, Assessment, BandStats, Baseline, Event,
    EventKind, Level, Observation, TrackerConfig, Vector,
};
use crate::dsp::bearing::{BearingReading, Defect};

/// A bearing event before it becomes an [`Event`].
struct BearingEvent {
    kind: EventKind,
    level: Level,
    defect: Option<Defect>,
    evidence: Vec<String>,
    message: String,
}

#[derive(Debug, Clone)]
struct ChannelState {
    level: Level,
    ok: bool,
    /// Level each recent window reached on its own (at most n).
    recent: VecDeque<Level>,
    calm: usize,
    /// The sequential rule's state.
    seq: sequential::SeqState,
    /// Level each recent window's 1X reached (at most n).
    recent1: VecDeque<Level>,
    /// The last n good windows: sequence number, band and 1X-3X, for the cause ranking.
    last: VecDeque<(u64, i64, [Vector; 3])>,
    /// Bearing states: per recent window (at most n), None when no family exceeded, else the
    /// part the window named (None: unclear).
    parts: VecDeque<Option<Option<Defect>>>,
    /// Bearing states of housing sensors: the recent windows (at most n) whose bearing
    /// analysis saw a defect or impacts, with what it saw (the cause ranking's bearing evidence).
    seen: VecDeque<(u64, String)>,
    /// Crack states: a rise the cause ranking gave to a bearing defect was announced; cleared
    /// once the channel's windows are calm again.
    explained: bool,
    /// The level before the last raise (what a raise given to a bearing defect returns to).
    before: Level,
}

/// Records the level a window reached on its own in `recent`; returns the level M of the last
/// N reach.
fn m_of_n(recent: &mut VecDeque<Level>, reached: Level, m: usize, n: usize) -> Level {
    recent.push_back(reached);
    while recent.len() > n {
        recent.pop_front();
    }
    let count = |l: Level| recent.iter().filter(|&&r| r >= l).count();
    if count(Level::Danger) >= m {
        Level::Danger
    } else if count(Level::Alert) >= m {
        Level::Alert
    } else {
        Level::Normal
    }
}

impl ChannelState {
    fn new() -> Self {
        Self {
            level: Level::Learning,
            ok: true,
            recent: VecDeque::new(),
            calm: 0,
            seq: Default::default(),
            recent1: VecDeque::new(),
            last: VecDeque::new(),
            parts: VecDeque::new(),
            seen: VecDeque::new(),
            explained: false,
            before: Level::Learning,
        }
    }

    fn m_of_n(&mut self, reached: Level, m: usize, n: usize) -> Level {
        m_of_n(&mut self.recent, reached, m, n)
    }

    /// Clears the windows behind a raised level (on clearing or reset).
    fn forget(&mut self) {
        self.recent.clear();
        self.recent1.clear();
        self.seq.clear();
    }

    /// Keeps window `o` of `band` among the channel's last `n` good windows.
    fn remember(&mut self, o: &Observation, band: i64, n: usize) {
        self.last
            .push_back((o.window_seq, band, [o.v1, o.v2, o.v3]));
        while self.last.len() > n {
            self.last.pop_front();
        }
    }

    /// The levels a judged window points to (the window rule's and the 1X rule's M of N, the
    /// sequential rule's evidence); counts the window calm or not for the hysteresis.
    fn targets(
        &mut self,
        cfg: &TrackerConfig,
        r: &WindowReading,
        seq: Option<&sequential::SeqReading>,
        x1: &OneXReading,
    ) -> Targets {
        let reached = if r.q > cfg.danger_factor {
            Level::Danger
        } else if r.q > 1.0 {
            Level::Alert
        } else {
            Level::Normal
        };
        let window = if cfg.rule.window() {
            self.m_of_n(reached, cfg.m, cfg.n)
        } else {
            Level::Normal
        };
        let seq_stat = seq.map(|r| r.statistic);
        // Evidence measures how sure the change is, not how large: the sequential rule raises
        // an alert; danger is the window rule's magnitude.
        let seq_target = if seq_stat.is_some_and(|s| s > cfg.seq_h) {
            Level::Alert
        } else {
            Level::Normal
        };
        let one_x = if x1.judged {
            let reached = if x1.q > 1.0 {
                Level::Alert
            } else {
                Level::Normal
            };
            m_of_n(&mut self.recent1, reached, cfg.m, cfg.n)
        } else {
            Level::Normal
        };
        let calm = (!cfg.rule.window() || r.q <= cfg.hysteresis)
            && (!cfg.rule.sequential() || seq_stat.is_none_or(|s| s < 0.5 * cfg.seq_h))
            && x1.q <= cfg.hysteresis;
        self.calm = if calm { self.calm + 1 } else { 0 };
        Targets {
            window,
            seq: seq_target,
            one_x,
            all: window.max(seq_target).max(one_x),
        }
    }

    /// Moves the level on after judged window `j`: raised to its target (with the event and
    /// its evidence), or, not latching, cleared after `clear_windows` calm windows.
    fn settle(&mut self, cfg: &TrackerConfig, w: &Window, j: &Judgement, events: &mut Vec<Event>) {
        let r = &j.window;
        if self.calm >= cfg.clear_windows {
            self.explained = false;
        }
        if j.targets.all > self.level {
            self.before = self.level;
            self.level = j.targets.all;
            self.calm = 0;
            events.push(raised_event(cfg, w, j));
        } else if self.level >= Level::Alert && !cfg.latch && self.calm >= cfg.clear_windows {
            self.level = Level::Normal;
            self.forget();
            events.push(w.ev(
                EventKind::Cleared,
                Level::Normal,
                r.dev,
                r.radius,
                Some(r.base),
                format!("{}: cleared after {} calm windows", w.ch, cfg.clear_windows),
            ));
        }
    }
}

/// How the crack rules judge a channel of quantity `q`: what its 2X can and cannot mean.
pub fn crack_judgement(q: crate::units::Quantity) -> &'static str {
    use crate::units::Quantity::*;
    match q {
        Displacement | Other => "shaft displacement: its 2X is judged for cracks as the CEEMDAN-CWT method reads it, and the 1X rule judges it",
        Velocity | Acceleration => "housing sensor: its 2X is judged for cracks, but a 2X change while its bearing analysis sees a defect or impacts is given to the bearing (bearing impacts, looseness and the housing's own response move a housing 2X too), so a crack is called only on evidence the bearing cannot explain (a shaft probe's or a clean housing sensor's own 2X); the 1X rule does not judge it",
    }
}

/// The tracker of one rig: baseline and alarm state per channel.
pub struct Tracker {
    cfg: TrackerConfig,
    /// Each channel's unit (metres when not named).
    units: std::collections::BTreeMap<String, crate::units::Unit>,
    bearing: BearingRules,
    pub baseline: Baseline,
    channels: Vec<(String, ChannelState)>,
    /// Bearing level per channel, in `channels` order.
    bearing_states: Vec<ChannelState>,
    voted: Level,
}

fn deg(v: Vector) -> f64 {
    v.im.atan2(v.re).to_degrees()
}

/// What a Learned event says of a band's sequential model.
fn describe_model(
    m: &sequential::ArModel,
    band: i64,
    cfg: &TrackerConfig,
    u: &dyn Fn(f64) -> String,
) -> String {
    let (s1, s2, ang) = m.innovation_axes();
    let coef = m
        .coef
        .iter()
        .map(|a| format!("{a:.3}"))
        .collect::<Vec<_>>()
        .join(", ");
    format!(
        "sequential model learned for {:.0}-{:.0} rpm, fitted to {} windows: 2X mean {} at {:.0} deg, order {} [{coef}], innovation SD {} along {ang:.0} deg and {} across, a permanent change carried at {:.2}",
        band as f64 - 0.5 * cfg.band_rpm,
        band as f64 + 0.5 * cfg.band_rpm,
        m.rows,
        u(m.mean().norm()),
        deg(m.mean()),
        m.order(),
        u(s1),
        u(s2),
        m.step_gain()
    )
}

/// The evidence line of the sequential rule's reading.
fn seq_evidence(
    r: &sequential::SeqReading,
    m: &sequential::ArModel,
    cfg: &TrackerConfig,
    u: &dyn Fn(f64) -> String,
) -> String {
    let change = r.implied_change.map_or(
        "no permanent change visible to the model".to_string(),
        |c| {
            format!(
                "implied permanent change {} at {:.0} deg",
                u(c.norm()),
                deg(c)
            )
        },
    );
    format!(
        "sequential rule: evidence {:.1} against a threshold of {:.1} (CUSUM reference {:.1} SD); this window's 2X is {} from the order-{} prediction {} at {:.0} deg ({:.1} innovation SDs); {change}",
        r.statistic,
        cfg.seq_h,
        cfg.seq_k,
        u(r.innovation.norm()),
        m.order(),
        u(r.predicted.norm()),
        deg(r.predicted),
        r.innovation_sd
    )
}

/// The event of channel `ch`'s observation `o`.
#[allow(clippy::too_many_arguments)]
fn event_of(
    ch: &str,
    o: &Observation,
    kind: EventKind,
    level: Level,
    dev: f64,
    radius: f64,
    base: Option<Vector>,
    message: String,
) -> Event {
    Event {
        channel: ch.to_string(),
        kind,
        level,
        voted: false,
        window_seq: o.window_seq,
        start_s: o.start_s,
        end_s: o.end_s,
        rpm: o.rpm,
        amp_1x: o.v1.norm(),
        amp_2x: o.v2.norm(),
        phase_2x_deg: deg(o.v2),
        baseline_2x: base.map_or(0.0, |b| b.norm()),
        baseline_2x_phase_deg: base.map_or(0.0, deg),
        deviation: dev,
        radius,
        ratio: if o.v1.norm() > 0.0 {
            o.v2.norm() / o.v1.norm()
        } else {
            0.0
        },
        fft_2x: o.fft_2x,
        imfs: o.imfs.iter().map(|k| k + 1).collect(),
        defect: None,
        evidence: vec![],
        cause: vec![],
        message,
    }
}

/// The assessment of a window that no rule judged: its level and data quality, and the
/// bearing's.
fn unjudged(
    level: Level,
    ok: bool,
    bearing: Option<BearingVerdict>,
    bearing_level: Level,
) -> Assessment {
    Assessment {
        level,
        ok,
        deviation: None,
        radius: None,
        baseline_2x: None,
        line_2x: true,
        bearing,
        bearing_level,
        acceptance: None,
        seq_statistic: None,
        seq_change: None,
    }
}

/// One channel's window as the steps of [`Tracker::observe`] see it.
struct Window<'a> {
    ch: &'a str,
    o: &'a Observation,
    /// The window's speed band.
    band: i64,
    unit: crate::units::Unit,
    /// The window's 2X is a line (coherent, and standing above its spectral floor).
    line_2x: bool,
    /// The sequential model's least innovation SD from the channel's least acceptance radius.
    seq_floor: f64,
}

impl Window<'_> {
    /// An event of this window ([`event_of`]).
    fn ev(
        &self,
        kind: EventKind,
        level: Level,
        dev: f64,
        radius: f64,
        base: Option<Vector>,
        message: String,
    ) -> Event {
        event_of(self.ch, self.o, kind, level, dev, radius, base, message)
    }

    /// `v` in the channel's unit.
    fn u(&self, v: f64) -> String {
        self.unit.show(v)
    }
}

/// The window rule's reading of a window's 2X against its band's acceptance region.
#[derive(Debug, Clone, Copy)]
struct WindowReading {
    /// The band's baseline 2X.
    base: Vector,
    /// |2X - baseline 2X|.
    dev: f64,
    /// The deviation in units of the acceptance boundary in its direction (0 for a 2X that is
    /// not a line).
    q: f64,
    /// That boundary's distance from the baseline in the deviation's direction.
    radius: f64,
    acceptance: AcceptanceEllipse,
}

/// The 1X rule's reading of a window's 1X against a circle about the band's baseline 1X.
#[derive(Debug, Clone, Copy)]
struct OneXReading {
    /// The rule judges this window (on, the band's 1X learned, not an accelerometer).
    judged: bool,
    base: Vector,
    /// 1X - baseline 1X.
    change: Vector,
    radius: f64,
    /// |change| / radius (0 when not judged).
    q: f64,
}

/// The levels a judged window points its channel to: each rule's, and the highest.
#[derive(Debug, Clone, Copy)]
struct Targets {
    window: Level,
    seq: Level,
    one_x: Level,
    all: Level,
}

/// A window of a learned band through the rules: their readings and the levels they point to.
struct Judgement {
    window: WindowReading,
    seq: Option<sequential::SeqReading>,
    /// The band's sequential model after the window.
    model: Option<sequential::ArModel>,
    one_x: OneXReading,
    targets: Targets,
}

/// The window rule's reading of the window's 2X.
fn window_reading(cfg: &TrackerConfig, w: &Window, stats: &BandStats) -> WindowReading {
    let base = stats.mean2();
    let d = w.o.v2 - base;
    let dev = d.norm();
    let floor = (cfg.rel_radius * base.norm()).max(cfg.floors(&w.unit).0);
    // q: the deviation in units of the acceptance boundary in its direction; radius: that
    // boundary's distance from the baseline in the deviation's direction, m.
    let (q, radius, acceptance) = match cfg.acceptance {
        Acceptance::Circle => {
            let r = (cfg.scatter_factor * stats.scatter2()).max(floor);
            (
                dev / r,
                r,
                AcceptanceEllipse {
                    semi_major: r,
                    semi_minor: r,
                    angle_deg: 0.0,
                },
            )
        }
        Acceptance::Ellipse => {
            let ax = stats.scatter_axes();
            let (a, b) = (
                (cfg.scatter_factor * ax.sd_major).max(floor),
                (cfg.scatter_factor * ax.sd_minor).max(floor),
            );
            let along = d * ax.major.conj();
            let q = ((along.re / a).powi(2) + (along.im / b).powi(2)).sqrt();
            (
                q,
                if q > 0.0 { dev / q } else { b },
                AcceptanceEllipse {
                    semi_major: a,
                    semi_minor: b,
                    angle_deg: deg(ax.major),
                },
            )
        }
    };
    WindowReading {
        base,
        dev,
        // A 2X that is not a line counts as inside the region.
        q: if w.line_2x { q } else { 0.0 },
        radius,
        acceptance,
    }
}

/// The 1X rule's reading of the window's 1X.
fn one_x_reading(cfg: &TrackerConfig, w: &Window, stats: &BandStats) -> OneXReading {
    // Not on accelerometers: their rotor-band 1X is the low end of an acceleration
    // spectrum, which bearing impulses and the structure move (the CWRU faults do).
    let judged = cfg.judge_1x
        && stats.h1.n >= cfg.learn_windows
        && w.unit.quantity != crate::units::Quantity::Acceleration;
    let (base, change) = (stats.h1.mean(), w.o.v1 - stats.h1.mean());
    let radius = (cfg.scatter_factor * stats.h1.rms())
        .max(cfg.rel_radius_1x * base.norm())
        .max(cfg.floors(&w.unit).0);
    OneXReading {
        judged,
        base,
        change,
        radius,
        q: if judged { change.norm() / radius } else { 0.0 },
    }
}

/// The event of a judged window that raised its channel's level to `j.targets.all`.
fn raised_event(cfg: &TrackerConfig, w: &Window, j: &Judgement) -> Event {
    let r = &j.window;
    let (level, msg) = (j.targets.all, raise_message(cfg, w, j));
    Event {
        evidence: raise_evidence(cfg, w, j),
        ..w.ev(EventKind::Raised, level, r.dev, r.radius, Some(r.base), msg)
    }
}

/// What a raise rests on, one reading per line: the 2X line, then each rule that judged.
fn raise_evidence(cfg: &TrackerConfig, w: &Window, j: &Judgement) -> Vec<String> {
    let (o, u) = (w.o, |v: f64| w.u(v));
    let WindowReading { dev, q, radius, .. } = j.window;
    let OneXReading {
        judged: judge_1x,
        base: b1,
        change: d1,
        radius: r1,
        q: q1,
    } = j.one_x;
    let Targets {
        window: window_target,
        one_x: target_1x,
        all: target,
        ..
    } = j.targets;
    let mut evidence = vec![
        format!(
            "2X line {:.1} dB above the neighbouring spectral floor (least {:.1} dB)",
            o.line_db_2x, cfg.min_line_db_2x
        ),
        format!(
            "2X ridge coherence {:.2} (least {:.2})",
            o.coherence_2x, cfg.min_coherence_2x
        ),
        format!(
            "2X amplitude: raw FFT {}, CEEMDAN-CWT rotor band {}",
            u(o.fft_2x),
            u(o.v2.norm())
        ),
    ];
    if cfg.rule.window() {
        evidence.push(format!("window rule: deviation {} against an acceptance radius of {} in its direction ({:.2} times), {} of {} windows{}", u(dev), u(radius), q, cfg.m, cfg.n, if window_target == target { "" } else { " (not reached)" }));
    }
    if let (Some(r), Some(m)) = (j.seq, j.model.as_ref()) {
        evidence.push(seq_evidence(&r, m, cfg, &u));
    }
    if judge_1x {
        evidence.push(format!("1X rule: 1X {} at {:.0} deg moved {} from its baseline {} at {:.0} deg ({:.0} %) against a radius of {} ({q1:.2} times), {} of {} windows{}", u(o.v1.norm()), deg(o.v1), u(d1.norm()), u(b1.norm()), deg(b1), 100.0 * d1.norm() / b1.norm().max(f64::MIN_POSITIVE), u(r1), cfg.m, cfg.n, if target_1x == target { "" } else { " (not reached)" }));
    }
    evidence
}

/// A raise's message, by the rule that raised it: the window rule, else the 1X rule, else the
/// sequential rule.
fn raise_message(cfg: &TrackerConfig, w: &Window, j: &Judgement) -> String {
    let (ch, o, u) = (w.ch, w.o, |v: f64| w.u(v));
    let WindowReading {
        base, dev, radius, ..
    } = j.window;
    let OneXReading {
        base: b1,
        change: d1,
        radius: r1,
        ..
    } = j.one_x;
    let Targets {
        window: window_target,
        seq: seq_target,
        all: target,
        ..
    } = j.targets;
    if window_target == target {
        format!(
            "{ch}: {} at {:.0} rpm: 2X {} at {:.0} deg moved {} from its baseline {} at {:.0} deg (acceptance radius in that direction {}, {} of {} windows)",
            if target == Level::Danger { "DANGER" } else { "ALERT" },
            o.rpm,
            u(o.v2.norm()),
            deg(o.v2),
            u(dev),
            u(base.norm()),
            deg(base),
            u(radius),
            cfg.m,
            cfg.n
        )
    } else if seq_target < target {
        format!("{ch}: ALERT at {:.0} rpm: 1X {} at {:.0} deg moved {} from its baseline {} at {:.0} deg (radius {}, {} of {} windows); 2X {} from its baseline", o.rpm, u(o.v1.norm()), deg(o.v1), u(d1.norm()), u(b1.norm()), deg(b1), u(r1), cfg.m, cfg.n, u(dev))
    } else {
        let r = j.seq.expect("the sequential rule raised");
        let change = r.implied_change.map_or(String::new(), |c| {
            format!(
                ": a permanent change of about {} at {:.0} deg",
                u(c.norm()),
                deg(c)
            )
        });
        format!("{ch}: ALERT at {:.0} rpm: 2X {} at {:.0} deg departs from its predicted breathing{change} (sequential evidence {:.1} over {:.1})", o.rpm, u(o.v2.norm()), deg(o.v2), r.statistic, cfg.seq_h)
    }
}

/// Adds a window's bearing scores to a band still learning them; once learned, their summary.
fn learn_bearing_scores(
    stats: &mut BearingStats,
    r: &BearingReading,
    learn_windows: usize,
) -> Option<String> {
    stats.add_reading(r);
    if stats.n < learn_windows {
        return None;
    }
    stats.learned = true;
    let fams = Defect::ALL
        .iter()
        .enumerate()
        .map(|(k, d)| {
            format!(
                "{} {:.1} +- {:.1} dB",
                d.name(),
                stats.mean_db[k],
                stats.sd_db(k)
            )
        })
        .collect::<Vec<_>>()
        .join(", ");
    Some(format!(
        "bearing envelope scores learned from {learn_windows} windows: {fams}"
    ))
}

/// The bearing event of channel `ch`'s level raised to `level` by verdict `v` of reading `r`
/// (judged against the band's scores `base`), naming `part` (None: the part is unclear, for
/// `why`).
#[allow(clippy::too_many_arguments)]
fn bearing_raised(
    ch: &str,
    o: &Observation,
    level: Level,
    r: &BearingReading,
    v: &BearingVerdict,
    base: Option<&BearingStats>,
    part: Option<Defect>,
    why: &str,
) -> BearingEvent {
    let lead = v.defect;
    let lines = lead.and_then(|d| r.family(d)).map_or(String::new(), |f| {
        f.lines
            .iter()
            .map(|l| {
                let shared = if l.shared { " shared" } else { "" };
                format!("{} {:.1} dB{shared}", l.label, l.level_db)
            })
            .collect::<Vec<_>>()
            .join(", ")
    });
    let k = lead
        .and_then(|d| Defect::ALL.iter().position(|&x| x == d))
        .unwrap_or(0);
    let (score, threshold) = v.families[k];
    if lead.is_none() {
        let message = format!("{ch}: bearing {} at {:.0} rpm: bearing defect, part unclear ({why}; band {:.0}-{:.0} Hz, crest factor {:.1})", if level == Level::Danger { "DANGER" } else { "ALERT" }, o.rpm, r.band_lo_hz, r.band_hi_hz, r.crest);
        return BearingEvent {
            kind: EventKind::Bearing,
            level,
            defect: None,
            evidence: bearing::evidence(r, v, base),
            message,
        };
    }
    let what = match (part, lead) {
        (Some(d), _) => format!("{} defect", d.name()),
        (None, Some(d)) => format!(
            "bearing defect, part unclear ({why}); strongest: {} lines",
            d.name()
        ),
        (None, None) => format!("bearing defect, part unclear ({why})"),
    };
    let judged = if base.is_some() {
        "a threshold"
    } else {
        "the absolute threshold (no learned band)"
    };
    let message = format!("{ch}: bearing {} at {:.0} rpm: {what}: envelope score {score:.1} dB over {judged} of {threshold:.1} dB ({lines}; band {:.0}-{:.0} Hz, kurtosis {:.1})", if level == Level::Danger { "DANGER" } else { "ALERT" }, o.rpm, r.band_lo_hz, r.band_hi_hz, r.kurtosis);
    BearingEvent {
        kind: EventKind::Bearing,
        level,
        defect: part,
        evidence: bearing::evidence(r, v, base),
        message,
    }
}

/// The part an alert names from its windows' (see [`ChannelState::parts`]): the one every
/// window that named a part named; else None and why.
fn agreed_part(
    parts: &VecDeque<Option<Option<Defect>>>,
    v: &BearingVerdict,
) -> (Option<Defect>, String) {
    let named: Vec<Defect> = parts.iter().flatten().flatten().copied().collect();
    match named.first() {
        Some(&p) if named.iter().all(|&x| x == p) => (Some(p), String::new()),
        Some(_) => {
            let mut names: Vec<&str> = named.iter().map(|d| d.name()).collect();
            names.sort();
            names.dedup();
            (None, format!("its windows named {}", names.join(" and ")))
        }
        None => (
            None,
            v.unclear
                .clone()
                .unwrap_or_else(|| "no window separated a part".into()),
        ),
    }
}

impl Tracker {
    pub fn new(cfg: TrackerConfig, baseline: Baseline) -> Self {
        Self {
            cfg,
            units: Default::default(),
            bearing: BearingRules::default(),
            baseline,
            channels: Vec::new(),
            bearing_states: Vec::new(),
            voted: Level::Learning,
        }
    }

    /// The tracker with each channel's unit (floors and messages follow it).
    pub fn with_units(
        mut self,
        units: impl IntoIterator<Item = (String, crate::units::Unit)>,
    ) -> Self {
        self.units = units.into_iter().collect();
        self
    }

    /// Channel `ch`'s unit.
    pub fn unit(&self, ch: &str) -> crate::units::Unit {
        self.units
            .get(ch)
            .cloned()
            .unwrap_or_else(crate::units::Unit::metre)
    }

    /// The tracker judging bearing readings by `rules`.
    pub fn with_bearing(mut self, rules: BearingRules) -> Self {
        self.bearing = rules;
        self
    }

    pub fn bearing_rules(&self) -> &BearingRules {
        &self.bearing
    }

    /// Current bearing level of a channel.
    pub fn bearing_level(&self, ch: &str) -> Option<Level> {
        self.channels
            .iter()
            .position(|c| c.0 == ch)
            .map(|i| self.bearing_states[i].level)
    }

    pub fn config(&self) -> &TrackerConfig {
        &self.cfg
    }

    fn state(&mut self, ch: &str) -> usize {
        if let Some(i) = self.channels.iter().position(|c| c.0 == ch) {
            return i;
        }
        self.channels.push((ch.to_string(), ChannelState::new()));
        self.bearing_states.push(ChannelState::new());
        self.channels.len() - 1
    }

    /// Current level of a channel.
    pub fn level(&self, ch: &str) -> Option<Level> {
        self.channels.iter().find(|c| c.0 == ch).map(|c| c.1.level)
    }

    pub fn is_ok(&self, ch: &str) -> Option<bool> {
        self.channels.iter().find(|c| c.0 == ch).map(|c| c.1.ok)
    }

    /// Clears latched levels (back to normal, or learning where the band is not learned).
    pub fn reset(&mut self) -> Vec<Event> {
        let mut out = Vec::new();
        let names: Vec<String> = self.channels.iter().map(|c| c.0.clone()).collect();
        let crack = self
            .channels
            .iter_mut()
            .map(|(n, st)| (n.clone(), "latched alarm reset", st));
        let bearing = names
            .into_iter()
            .zip(&mut self.bearing_states)
            .map(|(n, st)| (n, "latched bearing alarm reset", st));
        for (name, what, st) in crack.chain(bearing) {
            if st.level >= Level::Alert {
                st.level = Level::Normal;
                st.forget();
                let message = format!("{name}: {what}");
                let (kind, level) = (EventKind::Cleared, Level::Normal);
                out.push(Event::about(&name, kind, level, (0, 0.0, 0.0), message));
            }
        }
        self.voted = Level::Normal.min(self.voted);
        out
    }

    /// Applies a window's data quality: bad data turns the channel not-OK (alarms suppressed, the
    /// level kept) and returns its assessment; good data after bad turns it OK again.
    fn quality(
        &mut self,
        i: usize,
        ch: &str,
        o: &Observation,
        events: &mut Vec<Event>,
    ) -> Option<Assessment> {
        if let Err(reason) = &o.quality {
            let st = &mut self.channels[i].1;
            if st.ok {
                st.ok = false;
                events.push(event_of(
                    ch,
                    o,
                    EventKind::NotOk,
                    st.level,
                    0.0,
                    0.0,
                    None,
                    format!("{ch}: not OK ({reason}); alarms suppressed"),
                ));
            }
            return Some(unjudged(
                st.level,
                false,
                None,
                self.bearing_states[i].level,
            ));
        }
        if !self.channels[i].1.ok {
            self.channels[i].1.ok = true;
            let level = self.channels[i].1.level;
            events.push(event_of(
                ch,
                o,
                EventKind::Ok,
                level,
                0.0,
                0.0,
                None,
                format!("{ch}: data OK again"),
            ));
        }
        None
    }

    /// A window the speed bands do not judge (the machine is not steady): its data quality
    /// still turns the channel not-OK or OK; nothing is learned or judged.
    pub fn hold(&mut self, ch: &str, o: &Observation, events: &mut Vec<Event>) -> Assessment {
        let i = self.state(ch);
        if let Some(a) = self.quality(i, ch, o, events) {
            return a;
        }
        let level = self.channels[i].1.level;
        unjudged(level, true, None, self.bearing_states[i].level)
    }

    /// Judges one channel's observation; returns its assessment and pushes events.
    pub fn observe(&mut self, ch: &str, o: &Observation, events: &mut Vec<Event>) -> Assessment {
        let cfg = self.cfg.clone();
        let i = self.state(ch);
        let unit = self.unit(ch);
        if let Some(a) = self.quality(i, ch, o, events) {
            return a;
        }
        let w = Window {
            ch,
            o,
            band: self.baseline.band_of(ch, o.rpm),
            line_2x: o.coherence_2x >= cfg.min_coherence_2x && o.line_db_2x >= cfg.min_line_db_2x,
            seq_floor: cfg.seq_abs_fraction * cfg.floors(&unit).0,
            unit,
        };
        self.announce_band(i, &w, events);
        let (bearing, bearing_learned) = self.observe_bearing(i, &w, events);
        let bearing_level = self.bearing_states[i].level;
        let st = &mut self.channels[i].1;
        st.remember(o, w.band, cfg.n);
        let stats = self.baseline.band_mut(ch, w.band);
        // The 1X and 3X scatter: learned with the band, or from the next windows of a band
        // loaded from an older file.
        if stats.h1.n < cfg.learn_windows {
            stats.h1.add(o.v1);
            stats.h3.add(o.v3);
        }
        if !stats.learned {
            let level = Self::learn_band(&cfg, &w, stats, st, bearing_learned, events);
            return unjudged(level, true, bearing, bearing_level);
        }
        if let Some(b) = bearing_learned {
            // The 2X band was learned before (a version 2 baseline): the bearing scores now are.
            let (level, msg) = (st.level.max(Level::Normal), format!("{ch}: {b}"));
            events.push(w.ev(EventKind::Learned, level, 0.0, 0.0, None, msg));
        }
        let j = Self::judge(&cfg, &w, stats, st, events);
        st.settle(&cfg, &w, &j, events);
        let r = &j.window;
        Assessment {
            level: st.level,
            ok: true,
            deviation: Some(r.dev),
            radius: Some(r.radius),
            baseline_2x: Some(r.base),
            line_2x: w.line_2x,
            bearing,
            bearing_level,
            acceptance: Some(r.acceptance),
            seq_statistic: j.seq.map(|s| s.statistic),
            seq_change: j.seq.and_then(|s| s.implied_change),
        }
    }

    /// The bearing part of the window ([`Tracker::judge_bearing`]) with its events pushed:
    /// the verdict, and a summary when the band's bearing baseline was just learned.
    fn observe_bearing(
        &mut self,
        i: usize,
        w: &Window,
        events: &mut Vec<Event>,
    ) -> (Option<BearingVerdict>, Option<String>) {
        let (verdict, out, learned) = self.judge_bearing(i, w.ch, w.o, w.band);
        for b in out {
            events.push(Event {
                defect: b.defect,
                evidence: b.evidence,
                ..w.ev(b.kind, b.level, 0.0, 0.0, None, b.message)
            });
        }
        (verdict, learned)
    }

    /// A speed without a band of the channel: says so once, as the band starts learning.
    fn announce_band(&self, i: usize, w: &Window, events: &mut Vec<Event>) {
        let (ch, band) = (w.ch, w.band);
        if self
            .baseline
            .channels
            .get(ch)
            .is_some_and(|m| m.contains_key(&band))
        {
            return;
        }
        let centres = self.baseline.learned_centres(ch);
        let half = 0.5 * self.cfg.band_rpm;
        let range = match (centres.first(), centres.last()) {
            (Some(&lo), Some(&hi)) => format!(
                "outside the learned range {:.0}-{:.0} rpm",
                lo as f64 - half,
                hi as f64 + half
            ),
            _ => "no band learned yet".to_string(),
        };
        let st = &self.channels[i].1;
        let level = if st.level >= Level::Alert {
            st.level
        } else {
            Level::Learning
        };
        let bearing = if w.o.bearing.is_some() && self.bearing.enabled {
            if self.bearing.absolute_db > 0.0 {
                format!("; until then its bearing envelope is judged against the absolute {:.1} dB (no healthy scores at this speed)", self.bearing.absolute_db.max(self.bearing.min_score_db))
            } else {
                "; until then its bearing envelope is not judged (bearing.absolute_db = 0)".into()
            }
        } else {
            String::new()
        };
        events.push(w.ev(EventKind::Learning, level, 0.0, 0.0, None, format!("{ch}: no baseline for {:.0} rpm ({range}): learning the band {:.0}-{:.0} rpm from {} windows{bearing}", w.o.rpm, band as f64 - half, band as f64 + half, self.cfg.learn_windows)));
    }

    /// A window of a band still learning: adds it to the baseline (and the sequential rule's
    /// series) and announces the baseline and the model as each is learned (the baseline with
    /// the band's bearing summary, `bearing_learned`). Returns the channel's level.
    fn learn_band(
        cfg: &TrackerConfig,
        w: &Window,
        stats: &mut BandStats,
        st: &mut ChannelState,
        bearing_learned: Option<String>,
        events: &mut Vec<Event>,
    ) -> Level {
        let (ch, o, band) = (w.ch, w.o, w.band);
        stats.add(o.v1, o.v2);
        let seq_learned = if cfg.rule.sequential() {
            Self::learn_sequential(cfg, stats, &mut st.seq, band, o, w.line_2x, w.seq_floor)
        } else {
            None
        };
        if stats.n >= cfg.learn_windows {
            stats.learned = true;
            let (m2, ax) = (stats.mean2(), stats.scatter_axes());
            if st.level == Level::Learning {
                st.level = Level::Normal;
            }
            let bearing = bearing_learned.map_or(String::new(), |b| format!("; {b}"));
            let u = |v: f64| w.u(v);
            events.push(w.ev(EventKind::Learned, Level::Normal, 0.0, 0.0, Some(m2), format!("{ch}: baseline learned for {:.0}-{:.0} rpm from {} windows: 2X {} at {:.0} deg, scatter SD {} along {:.0} deg and {} across{bearing}", band as f64 - 0.5 * cfg.band_rpm, band as f64 + 0.5 * cfg.band_rpm, cfg.learn_windows, u(m2.norm()), deg(m2), u(ax.sd_major), deg(ax.major), u(ax.sd_minor))));
        }
        if let Some(m) = seq_learned {
            let level = st.level.max(Level::Normal);
            let msg = format!("{ch}: {}", describe_model(&m, band, cfg, &|v| w.u(v)));
            events.push(w.ev(EventKind::Learned, level, 0.0, 0.0, Some(m.mean()), msg));
        }
        if st.level >= Level::Alert {
            st.level
        } else {
            Level::Learning
        }
    }

    /// A window of a learned band through the rules: the sequential rule steps, the window
    /// and 1X rules read it, and the channel's M of N and calm count move on.
    fn judge(
        cfg: &TrackerConfig,
        w: &Window,
        stats: &mut BandStats,
        st: &mut ChannelState,
        events: &mut Vec<Event>,
    ) -> Judgement {
        let seq = if cfg.rule.sequential() {
            Self::step_sequential(cfg, w, stats, st, events)
        } else {
            None
        };
        let window = window_reading(cfg, w, stats);
        let one_x = one_x_reading(cfg, w, stats);
        if st.level == Level::Learning {
            st.level = Level::Normal;
        }
        let targets = st.targets(cfg, &window, seq.as_ref(), &one_x);
        Judgement {
            window,
            seq,
            model: stats.ar.clone(),
            one_x,
            targets,
        }
    }

    /// The sequential rule on a learned band: the window judged against the band's model, a
    /// gap where its 2X is not a line, or the model still learning (a band learned by the
    /// window rule first, or from an older baseline file). Returns the reading when judged.
    fn step_sequential(
        cfg: &TrackerConfig,
        w: &Window,
        stats: &mut BandStats,
        st: &mut ChannelState,
        events: &mut Vec<Event>,
    ) -> Option<sequential::SeqReading> {
        let o = w.o;
        match &stats.ar {
            Some(m) if w.line_2x => {
                st.seq
                    .step(m, w.band, o.window_seq, o.v2, cfg.seq_k, cfg.seq_clip)
            }
            Some(_) => {
                st.seq.gap();
                None
            }
            None => {
                let learned = Self::learn_sequential(
                    cfg,
                    stats,
                    &mut st.seq,
                    w.band,
                    o,
                    w.line_2x,
                    w.seq_floor,
                );
                if let Some(m) = learned {
                    let level = st.level.max(Level::Normal);
                    let msg = format!("{}: {}", w.ch, describe_model(&m, w.band, cfg, &|v| w.u(v)));
                    events.push(w.ev(EventKind::Learned, level, 0.0, 0.0, Some(m.mean()), msg));
                }
                None
            }
        }
    }

    /// Adds a window to the band's 2X series for the sequential rule and fits the model once
    /// the series holds `seq_learn_windows`; returns the model when it was just fitted. A
    /// window whose 2X is not a line is left out (the fit then uses only rows with consecutive
    /// predecessors). The series is kept at most four times that long, so a band whose windows
    /// never line up stays bounded.
    fn learn_sequential(
        cfg: &TrackerConfig,
        stats: &mut BandStats,
        st: &mut sequential::SeqState,
        band: i64,
        o: &Observation,
        line_2x: bool,
        abs_floor: f64,
    ) -> Option<sequential::ArModel> {
        if stats.ar.is_some() || !line_2x {
            return None;
        }
        stats.seq.push((o.window_seq, [o.v2.re, o.v2.im]));
        if stats.seq.len() > 4 * cfg.seq_learn_windows {
            stats.seq.remove(0);
        }
        if stats.seq.len() < cfg.seq_learn_windows {
            return None;
        }
        let series: Vec<(u64, Vector)> = stats
            .seq
            .iter()
            .map(|&(k, v)| (k, Vector::new(v[0], v[1])))
            .collect();
        let mean = series.iter().map(|s| s.1).sum::<Vector>() / series.len() as f64;
        let floor = (cfg.seq_rel_sd * mean.norm()).max(abs_floor);
        let m = sequential::fit(&series, cfg.seq_max_order, floor)?;
        // The prediction of the next window starts from the series' last windows.
        st.prime(band, &series[series.len() - m.order()..]);
        stats.ar = Some(m.clone());
        Some(m)
    }

    /// The bearing part of [`Tracker::observe`]: learns the band's scores or judges the
    /// reading, and steps the channel's bearing level (M of N, latching as the 2X's). Returns
    /// the verdict, the events, and a summary when the band's bearing baseline was just learned.
    fn judge_bearing(
        &mut self,
        i: usize,
        ch: &str,
        o: &Observation,
        band: i64,
    ) -> (Option<BearingVerdict>, Vec<BearingEvent>, Option<String>) {
        let Some(r) = o.bearing.as_ref().filter(|_| self.bearing.enabled) else {
            return (None, vec![], None);
        };
        let cfg = &self.cfg;
        let stats = self.baseline.bearing_mut(ch, band);
        let mut learned = None;
        if !stats.learned {
            learned = learn_bearing_scores(stats, r, cfg.learn_windows);
            let st = &mut self.bearing_states[i];
            if learned.is_some() && st.level == Level::Learning {
                st.level = Level::Normal;
            }
            if self.bearing.absolute_db <= 0.0 {
                return (None, vec![], learned);
            }
        }
        let base = (stats.learned && learned.is_none()).then(|| stats.clone());
        let v = bearing::judge(&self.bearing, base.as_ref(), r);
        let housing = matches!(
            self.units.get(ch).map(|u| u.quantity),
            Some(crate::units::Quantity::Acceleration | crate::units::Quantity::Velocity)
        );
        let reached = match v.defect {
            Some(_) if v.danger => Level::Danger,
            Some(_) => Level::Alert,
            None if v.impacts && housing => Level::Alert,
            None => Level::Normal,
        };
        let st = &mut self.bearing_states[i];
        let target = st.m_of_n(reached, cfg.m, cfg.n);
        st.calm = if reached == Level::Normal {
            st.calm + 1
        } else {
            0
        };
        st.parts.push_back(v.defect.map(|_| v.named));
        while st.parts.len() > cfg.n {
            st.parts.pop_front();
        }
        let seen = if v.defect.is_some() || st.level >= Level::Alert {
            let lead = v.defect.map_or("bearing", |d| d.name());
            Some(format!("{ch}'s bearing analysis: {lead} lines over their threshold by {:.1} dB, bearing level {:?}, kurtosis {:.2}", v.margin_db, st.level.max(reached), r.kurtosis))
        } else if v.impulsive && base.is_some() {
            Some(format!("{ch}'s kurtosis {:.2} and band spectral kurtosis {:.2} rose above the healthy band's", r.kurtosis, r.band_kurtosis))
        } else {
            None
        };
        if let Some(s) = seen.filter(|_| housing) {
            st.seen.push_back((o.window_seq, s));
        }
        while st
            .seen
            .front()
            .is_some_and(|w| w.0 + cfg.n as u64 <= o.window_seq)
        {
            st.seen.pop_front();
        }
        let mut out = Vec::new();
        if target > st.level.max(Level::Normal) {
            st.level = target;
            st.calm = 0;
            let (part, why) = agreed_part(&st.parts, &v);
            out.push(bearing_raised(
                ch,
                o,
                target,
                r,
                &v,
                base.as_ref(),
                part,
                &why,
            ));
        } else if st.level >= Level::Alert && !cfg.latch && st.calm >= cfg.clear_windows {
            st.level = Level::Normal;
            st.recent.clear();
            st.parts.clear();
            out.push(BearingEvent {
                kind: EventKind::Cleared,
                level: Level::Normal,
                defect: None,
                evidence: vec![],
                message: format!(
                    "{ch}: bearing cleared after {} windows without a defect line",
                    cfg.clear_windows
                ),
            });
        } else if st.level == Level::Learning {
            st.level = Level::Normal;
        }
        (Some(v), out, learned)
    }

    /// Ranks the causes of each raised crack level among `events` (channel or voted) from the
    /// last n windows (`tracker.n`) up to the event's, of every channel judged in them in one
    /// learned band ([`cause`]): fills `cause`, adds one evidence line per cause and names the
    /// first in the message. A channel's raise whose first cause is a bearing defect is no
    /// crack alert: the channel keeps its level from before, and the raise turns into one
    /// `explained` event per episode (later ones are dropped). Call it once all the window's
    /// channels are observed, before [`Tracker::vote`] (a voted raise is ranked by a second
    /// call; events already ranked are left alone).
    pub fn attribute(&mut self, events: &mut Vec<Event>) {
        let mut drop = Vec::new();
        for (idx, e) in events.iter_mut().enumerate() {
            if e.kind != EventKind::Raised || !e.cause.is_empty() {
                continue;
            }
            e.cause = self.rank_causes(e);
            if let Some(c) = e.cause.first() {
                e.message += &format!(
                    "; likely cause: {} ({:.0} % of the evidence)",
                    c.cause.name(),
                    100.0 * c.share
                );
            }
            e.evidence.extend(
                e.cause
                    .iter()
                    .map(|c| format!("cause {:.0} %: {}", 100.0 * c.share, c.evidence)),
            );
            let bearing_first = e
                .cause
                .first()
                .is_some_and(|c| c.cause == cause::Cause::Bearing);
            let Some(st) = self
                .channels
                .iter_mut()
                .find(|(n, _)| *n == e.channel)
                .map(|c| &mut c.1)
                .filter(|_| bearing_first && !e.voted)
            else {
                continue;
            };
            st.level = st.before;
            if st.explained {
                drop.push(idx);
            } else {
                st.explained = true;
                e.kind = EventKind::Explained;
                e.level = st.level;
                e.message = format!(
                    "{}: no crack alert, the change is given to the bearing defect its bearing analysis sees: the crack rule's {}",
                    e.channel,
                    e.message.replacen(&format!("{}: ", e.channel), "", 1)
                );
            }
        }
        for idx in drop.into_iter().rev() {
            events.remove(idx);
        }
    }

    /// The cause ranking of raise `e` (see [`Tracker::attribute`]).
    fn rank_causes(&self, e: &Event) -> Vec<cause::RankedCause> {
        // The windows: the raising channel's last good ones in the band of its latest (the
        // voted event's: the first channel's).
        let owner = self
            .channels
            .iter()
            .find(|(n, _)| *n == e.channel)
            .or(self.channels.first());
        let Some((_, own)) = owner else {
            return vec![];
        };
        let Some(&(_, band, _)) = own.last.iter().rev().find(|w| w.0 <= e.window_seq) else {
            return vec![];
        };
        let seqs: Vec<u64> = own
            .last
            .iter()
            .filter(|w| w.0 <= e.window_seq && w.1 == band)
            .map(|w| w.0)
            .collect();
        let chans: Vec<cause::ChannelChange> = self
            .channels
            .iter()
            .zip(&self.bearing_states)
            .filter_map(|((name, st), bs)| {
                let stats = self.baseline.channels.get(name)?.get(&band)?;
                let windows: Vec<[Vector; 3]> = seqs
                    .iter()
                    .filter_map(|&k| {
                        st.last
                            .iter()
                            .find(|w| w.0 == k && w.1 == band)
                            .map(|w| w.2)
                    })
                    .collect();
                let bearing = bs
                    .seen
                    .iter()
                    .rev()
                    .find(|w| seqs.contains(&w.0))
                    .map(|w| w.1.clone());
                (st.ok && stats.learned && stats.h1.n >= 2 && windows.len() == seqs.len()).then(
                    || cause::ChannelChange {
                        channel: name.clone(),
                        baseline: [stats.h1.mean(), stats.mean2(), stats.h3.mean()],
                        cov: [
                            stats.h1.covariance(),
                            stats.covariance2(),
                            stats.h3.covariance(),
                        ],
                        windows,
                        bearing,
                    },
                )
            })
            .collect();
        cause::rank(&chans, self.cfg.cause_model_rel)
    }

    /// Rig-level level with x/y voting: the lower of the two channels' levels (not-OK channels
    /// cannot vote for an alarm). Returns an event when the voted level rises or clears.
    pub fn vote(&mut self, x: &str, y: &str, last: &Observation) -> Option<Event> {
        let get = |c: &str| {
            self.channels.iter().find(|s| s.0 == c).map(|s| {
                if s.1.ok {
                    s.1.level
                } else {
                    Level::Normal
                }
            })
        };
        let (lx, ly) = (get(x)?, get(y)?);
        let v = lx.min(ly).max(Level::Normal);
        if v == self.voted {
            return None;
        }
        let raised = v > self.voted && v >= Level::Alert;
        let cleared = v < self.voted && self.voted >= Level::Alert;
        self.voted = v;
        (raised || cleared).then(|| Event {
            channel: format!("{x}+{y}"),
            kind: if raised {
                EventKind::Raised
            } else {
                EventKind::Cleared
            },
            level: v,
            voted: true,
            window_seq: last.window_seq,
            start_s: last.start_s,
            end_s: last.end_s,
            rpm: last.rpm,
            amp_1x: last.v1.norm(),
            amp_2x: last.v2.norm(),
            phase_2x_deg: deg(last.v2),
            baseline_2x: 0.0,
            baseline_2x_phase_deg: 0.0,
            deviation: 0.0,
            radius: 0.0,
            ratio: if last.v1.norm() > 0.0 {
                last.v2.norm() / last.v1.norm()
            } else {
                0.0
            },
            fft_2x: last.fft_2x,
            imfs: last.imfs.iter().map(|k| k + 1).collect(),
            defect: None,
            evidence: vec![],
            cause: vec![],
            message: format!("{x}+{y}: voted {v:?}"),
        })
    }
}
