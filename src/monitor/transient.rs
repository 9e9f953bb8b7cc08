//! Machine state and transients: what the speed says the machine is doing, and the judgement of
//! run-ups and coast-downs against a healthy one. Pure: windows and revolutions in, records and
//! verdicts out.
//!
//! - **State** per window ([`StateMachine`]): `stopped` below `stopped_rpm`, `slow_roll` below
//!   `slow_roll_rpm`, else `run_up` / `coast_down` when the speed changes faster than
//!   `transient_rpm_per_s` and `steady` once it changes slower than `steady_rpm_per_s` (between
//!   the two the state holds: hysteresis). The rate of change is the least-squares slope of the
//!   window's revolution speeds (keyphasor), else the change from the previous window. A window
//!   of unknown speed (0 rpm: no speed channel or keyphasor) is steady: it is judged as before.
//!   Only steady windows go to the speed-band tracker.
//! - **Transient record** ([`TransientRecord`]): while the machine runs up or coasts down, every
//!   revolution's 1X/2X/3X vectors ([`crate::dsp::transient`]) collect in `bin_rpm` speed bins:
//!   the Bode and polar data of the transient, written when it ends. Slow-roll vectors (the
//!   revolutions of the slow-roll windows just before, mean per order) are kept with it and,
//!   with `slow_roll_compensation`, subtracted from every bin before judging: the runout a
//!   proximity probe reads at slow roll (scratches, shaft bow) is not vibration.
//! - **Judgement** ([`judge`]): the first transient of a channel in each direction that spans
//!   `min_span_rpm` becomes that direction's baseline. A later one is compared bin by bin in the
//!   speed range both cover: a bin departs when |2X - baseline 2X| exceeds
//!   max(`rel_tolerance` x |baseline 2X|, `abs_tolerance_m`, `sigma` x the standard error of the
//!   two bins' means); the transient departs at the first of `depart_bins` departing bins in a
//!   row (danger: `danger_factor` times the tolerance), and the verdict names that speed, the
//!   worst bin, and the bins near half the first critical speed, where a breathing crack's 2X
//!   resonates. The first critical is `first_critical_rpm` when set, else the baseline's 1X
//!   peak inside its range; failing that the baseline's 2X peak is taken as half of it.

use serde::{Deserialize, Serialize};

use crate::dsp::transient::{Phasor, Revolution, SpeedBins, ORDERS};
use crate::ranges::KeyError;

/// The `[transient]` settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TransientConfig {
    /// Record and judge run-ups and coast-downs.
    pub enabled: bool,
    /// Below this the machine is stopped, rpm.
    pub stopped_rpm: f64,
    /// Below this (and above stopped) it is in slow roll, rpm.
    pub slow_roll_rpm: f64,
    /// A speed changing faster than this is a run-up or coast-down, rpm/s.
    pub transient_rpm_per_s: f64,
    /// ... and slower than this steady again, rpm/s.
    pub steady_rpm_per_s: f64,
    /// Width of a transient's speed bins, rpm.
    pub bin_rpm: f64,
    /// A transient spanning less is recorded but neither learned nor judged, rpm.
    pub min_span_rpm: f64,
    /// Tolerance of a bin's 2X relative to the baseline 2X there.
    pub rel_tolerance: f64,
    /// Least tolerance, m.
    pub abs_tolerance_m: f64,
    /// Tolerance in standard errors of the two bins' mean 2X.
    pub sigma: f64,
    /// Departing bins in a row for the transient to depart.
    pub depart_bins: usize,
    /// Danger beyond this many tolerances (over `depart_bins` bins in a row).
    pub danger_factor: f64,
    /// First critical speed, rpm (0: from the baseline's own 1X peak, e.g. `twin modes` gives it
    /// for the twin).
    pub first_critical_rpm: f64,
    /// Subtract the slow-roll 1X/2X/3X vectors (displacement probes).
    pub slow_roll_compensation: bool,
}

impl Default for TransientConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            stopped_rpm: 60.0,
            slow_roll_rpm: 600.0,
            transient_rpm_per_s: 5.0,
            steady_rpm_per_s: 2.0,
            bin_rpm: 10.0,
            min_span_rpm: 500.0,
            rel_tolerance: 0.2,
            abs_tolerance_m: 0.05e-6,
            sigma: 4.0,
            depart_bins: 3,
            danger_factor: 2.0,
            first_critical_rpm: 0.0,
            slow_roll_compensation: true,
        }
    }
}

impl TransientConfig {
    /// The checks that tie keys together; the first problem as a [`KeyError`].
    pub fn validate(&self) -> Result<(), KeyError> {
        let bad = |k: &str, v: String, r: &str| {
            Err(KeyError::new(format!("transient.{k}"), v, r.to_string()))
        };
        if self.stopped_rpm >= self.slow_roll_rpm {
            return bad(
                "stopped_rpm",
                format!(
                    "{} (slow_roll_rpm {})",
                    self.stopped_rpm, self.slow_roll_rpm
                ),
                "must be below slow_roll_rpm",
            );
        }
        if self.steady_rpm_per_s > self.transient_rpm_per_s {
            return bad(
                "steady_rpm_per_s",
                format!(
                    "{} (transient_rpm_per_s {})",
                    self.steady_rpm_per_s, self.transient_rpm_per_s
                ),
                "must not exceed transient_rpm_per_s (the hysteresis runs between them)",
            );
        }
        Ok(())
    }
}

/// What the machine is doing over a window.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MachineState {
    Stopped,
    SlowRoll,
    RunUp,
    CoastDown,
    Steady,
}

impl MachineState {
    pub fn name(self) -> &'static str {
        match self {
            MachineState::Stopped => "stopped",
            MachineState::SlowRoll => "slow_roll",
            MachineState::RunUp => "run_up",
            MachineState::CoastDown => "coast_down",
            MachineState::Steady => "steady",
        }
    }
    pub fn is_transient(self) -> bool {
        matches!(self, MachineState::RunUp | MachineState::CoastDown)
    }
}

/// The machine state from window to window.
#[derive(Debug, Clone)]
pub struct StateMachine {
    cfg: TransientConfig,
    state: MachineState,
    prev: Option<(f64, f64)>,
}

impl StateMachine {
    pub fn new(cfg: TransientConfig) -> Self {
        Self {
            cfg,
            state: MachineState::Steady,
            prev: None,
        }
    }

    pub fn state(&self) -> MachineState {
        self.state
    }

    /// The state of a window centred at `t_s` with mean speed `rpm` (0: unknown) and, when the
    /// keyphasor gave it, the speed's slope over the window, rpm/s.
    pub fn step(&mut self, t_s: f64, rpm: f64, slope: Option<f64>) -> MachineState {
        let prev = self.prev.replace((t_s, rpm));
        if rpm <= 0.0 {
            self.state = MachineState::Steady;
            return self.state;
        }
        let slope = slope
            .or_else(|| {
                prev.filter(|p| t_s > p.0 && p.1 > 0.0)
                    .map(|p| (rpm - p.1) / (t_s - p.0))
            })
            .unwrap_or(0.0);
        let c = &self.cfg;
        self.state = if rpm < c.stopped_rpm {
            MachineState::Stopped
        } else if rpm < c.slow_roll_rpm {
            MachineState::SlowRoll
        } else if slope > c.transient_rpm_per_s
            || (self.state == MachineState::RunUp && slope > c.steady_rpm_per_s)
        {
            MachineState::RunUp
        } else if slope < -c.transient_rpm_per_s
            || (self.state == MachineState::CoastDown && slope < -c.steady_rpm_per_s)
        {
            MachineState::CoastDown
        } else if matches!(self.state, MachineState::Stopped | MachineState::SlowRoll)
            && slope.abs() > c.steady_rpm_per_s
        {
            // Leaving slow roll while still accelerating (or decelerating into it).
            if slope > 0.0 {
                MachineState::RunUp
            } else {
                MachineState::CoastDown
            }
        } else {
            MachineState::Steady
        };
        self.state
    }
}

/// Direction of a transient.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Direction {
    RunUp,
    CoastDown,
}

impl Direction {
    pub fn of(s: MachineState) -> Option<Self> {
        match s {
            MachineState::RunUp => Some(Direction::RunUp),
            MachineState::CoastDown => Some(Direction::CoastDown),
            _ => None,
        }
    }
    pub fn name(self) -> &'static str {
        match self {
            Direction::RunUp => "run-up",
            Direction::CoastDown => "coast-down",
        }
    }
    pub fn key(self) -> &'static str {
        match self {
            Direction::RunUp => "run_up",
            Direction::CoastDown => "coast_down",
        }
    }
}

/// One speed bin of a transient record: mean 1X, 2X, 3X vectors as [re, im] (0-pk, the
/// channel's units, phase against the keyphasor), the 2X scatter of its revolutions.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BinRecord {
    pub rpm: f64,
    pub revolutions: usize,
    pub v1: [f64; 2],
    pub v2: [f64; 2],
    pub v3: [f64; 2],
    pub sd_2x: f64,
}

impl BinRecord {
    pub fn vector(&self, k: usize) -> Phasor {
        let v = [self.v1, self.v2, self.v3][k];
        Phasor::new(v[0], v[1])
    }
}

/// What a transient's phases are read against.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum PhaseRef {
    /// The keyphasor mark (shaft angle 0 at the mark).
    #[default]
    #[serde(rename = "keyphasor")]
    Keyphasor,
    /// Each revolution's own 1X (no keyphasor; revolutions from the speed signal): the 1X on
    /// the real axis, the 2X's phase less twice the 1X's.
    #[serde(rename = "1x")]
    OneX,
}

impl PhaseRef {
    pub fn name(self) -> &'static str {
        match self {
            PhaseRef::Keyphasor => "keyphasor",
            PhaseRef::OneX => "1x",
        }
    }
}

/// A whole run-up or coast-down of one channel.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TransientRecord {
    pub channel: String,
    pub direction: Direction,
    /// What the phases are against (older baselines: the keyphasor).
    #[serde(default)]
    pub reference: PhaseRef,
    pub start_s: f64,
    pub end_s: f64,
    pub bin_rpm: f64,
    /// Mean 1X, 2X, 3X of the slow-roll revolutions before it, when there were any (only
    /// against a keyphasor: compensation needs the runout's phase against the shaft).
    pub slow_roll: Option<[[f64; 2]; ORDERS]>,
    /// Ascending in speed.
    pub bins: Vec<BinRecord>,
}

impl TransientRecord {
    /// Lowest and highest bin speed, rpm.
    pub fn span_rpm(&self) -> (f64, f64) {
        (
            self.bins.first().map_or(0.0, |b| b.rpm),
            self.bins.last().map_or(0.0, |b| b.rpm),
        )
    }

    /// This record with its phases against each bin's 1X (what a record read without a
    /// keyphasor is compared in); itself when it already is.
    pub fn against_1x(&self) -> TransientRecord {
        let mut r = self.clone();
        if r.reference == PhaseRef::OneX {
            return r;
        }
        for b in &mut r.bins {
            let u = b.vector(0);
            if u.norm() > 0.0 {
                let u = u.conj() / u.norm();
                let turn = |v: [f64; 2], k: i32| {
                    let p = Phasor::new(v[0], v[1]) * u.powi(k);
                    [p.re, p.im]
                };
                (b.v1, b.v2, b.v3) = (turn(b.v1, 1), turn(b.v2, 2), turn(b.v3, 3));
            }
        }
        r.reference = PhaseRef::OneX;
        r.slow_roll = None;
        r
    }

    /// Bin `k`'s vector of order `order` (0 = 1X), slow-roll compensated when asked.
    fn compensated(&self, b: &BinRecord, order: usize, compensate: bool) -> Phasor {
        let sr = self
            .slow_roll
            .filter(|_| compensate)
            .map_or(Phasor::new(0.0, 0.0), |s| {
                Phasor::new(s[order][0], s[order][1])
            });
        b.vector(order) - sr
    }
}

/// A transient being recorded.
#[derive(Debug, Clone)]
pub struct OpenTransient {
    pub channel: String,
    pub direction: Direction,
    pub start_s: f64,
    pub end_s: f64,
    pub reference: PhaseRef,
    slow_roll: Option<[Phasor; ORDERS]>,
    bins: SpeedBins,
}

impl OpenTransient {
    pub fn new(
        channel: &str,
        direction: Direction,
        start_s: f64,
        bin_rpm: f64,
        slow_roll: Option<[Phasor; ORDERS]>,
    ) -> Self {
        Self {
            channel: channel.into(),
            direction,
            start_s,
            end_s: start_s,
            reference: PhaseRef::Keyphasor,
            slow_roll,
            bins: SpeedBins::new(bin_rpm),
        }
    }

    /// Adds a window's revolutions, read against `reference`. Once one window comes without a
    /// keyphasor the whole record turns to phases against the 1X (the bins so far by their
    /// mean 1X), so a keyphasor that fails part-way leaves a record that is still comparable.
    pub fn add(&mut self, revs: &[Revolution], reference: PhaseRef, end_s: f64) {
        if reference == PhaseRef::OneX && self.reference == PhaseRef::Keyphasor {
            self.bins.bins.values_mut().for_each(|b| b.against_1x());
            self.reference = PhaseRef::OneX;
            self.slow_roll = None;
        }
        match self.reference {
            PhaseRef::OneX if reference == PhaseRef::Keyphasor => {
                revs.iter().for_each(|r| self.bins.add(&r.against_1x()))
            }
            _ => revs.iter().for_each(|r| self.bins.add(r)),
        }
        self.end_s = end_s;
    }

    pub fn finish(self) -> TransientRecord {
        let pair = |v: Phasor| [v.re, v.im];
        let bins = self
            .bins
            .bins
            .values()
            .map(|b| BinRecord {
                rpm: b.key as f64 * self.bins.width_rpm,
                revolutions: b.revolutions,
                v1: pair(b.mean(0)),
                v2: pair(b.mean(1)),
                v3: pair(b.mean(2)),
                sd_2x: b.scatter_2x(),
            })
            .collect();
        TransientRecord {
            channel: self.channel,
            direction: self.direction,
            reference: self.reference,
            start_s: self.start_s,
            end_s: self.end_s,
            bin_rpm: self.bins.width_rpm,
            slow_roll: self.slow_roll.map(|s| s.map(pair)),
            bins,
        }
    }
}

/// Mean per order of slow-roll revolutions.
#[derive(Debug, Clone, Default)]
pub struct SlowRoll {
    n: usize,
    sum: [Phasor; ORDERS],
}

impl SlowRoll {
    pub fn add(&mut self, revs: &[Revolution]) {
        for r in revs {
            self.n += 1;
            for (s, v) in self.sum.iter_mut().zip(r.v) {
                *s += v;
            }
        }
    }
    pub fn mean(&self) -> Option<[Phasor; ORDERS]> {
        (self.n > 0).then(|| self.sum.map(|s| s / self.n as f64))
    }
}

/// One bin compared with the baseline.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct BinDeparture {
    pub rpm: f64,
    /// |2X|, m, of this transient and of the baseline (compensated as judged).
    pub amp_2x: f64,
    pub baseline_2x: f64,
    /// |2X - baseline 2X|, m, and the tolerance it was judged against.
    pub deviation: f64,
    pub tolerance: f64,
}

impl BinDeparture {
    pub fn q(&self) -> f64 {
        self.deviation / self.tolerance
    }
}

/// A transient judged against its baseline.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TransientVerdict {
    /// Bins compared (the speed range both transients cover).
    pub compared: usize,
    /// Bins of this transient outside the baseline's range.
    pub outside: usize,
    /// Where it departs (the first of `depart_bins` departing bins in a row).
    pub departs_rpm: Option<f64>,
    pub danger: bool,
    /// The bin of the largest deviation relative to its tolerance.
    pub worst: Option<BinDeparture>,
    /// First critical speed used, rpm, and where it came from.
    pub critical_rpm: Option<f64>,
    pub critical_from: &'static str,
    /// The bin of the largest relative deviation within 5 % of half the first critical speed.
    pub half_critical: Option<BinDeparture>,
    /// Every compared bin, ascending in speed: the baseline 2X and its tolerance band as
    /// judged (what the report's Bode plot draws).
    pub bins: Vec<BinDeparture>,
}

/// The first critical speed for `base`: configured, or the 1X peak inside the baseline's range
/// (a peak at either end is no resonance), or twice its 2X peak.
pub fn first_critical(
    cfg: &TransientConfig,
    base: &TransientRecord,
) -> (Option<f64>, &'static str) {
    if cfg.first_critical_rpm > 0.0 {
        return (Some(cfg.first_critical_rpm), "configured");
    }
    let interior = |order: usize| {
        let n = base.bins.len();
        let (i, _) = base
            .bins
            .iter()
            .enumerate()
            .map(|(i, b)| {
                (
                    i,
                    base.compensated(b, order, cfg.slow_roll_compensation)
                        .norm(),
                )
            })
            .fold((0, f64::MIN), |a, b| if b.1 > a.1 { b } else { a });
        (n >= 10 && i > n / 20 && i + n / 20 + 1 < n).then(|| base.bins[i].rpm)
    };
    if let Some(c) = interior(0) {
        return (Some(c), "the baseline's 1X peak");
    }
    if let Some(h) = interior(1) {
        return (Some(2.0 * h), "twice the baseline's 2X peak");
    }
    (
        None,
        "none: neither the 1X nor the 2X of the baseline peaks inside its range",
    )
}

/// Judges `cur` against the baseline `base` of the same channel and direction; `abs_tolerance`
/// is the least tolerance in the channel's units.
///
/// A record read without a keyphasor is compared with the other one turned to phases against
/// the 1X too (and without slow-roll compensation, which needs the keyphasor).
pub fn judge(
    cfg: &TransientConfig,
    base: &TransientRecord,
    cur: &TransientRecord,
    abs_tolerance: f64,
) -> TransientVerdict {
    let turned;
    let (base, cur) = if base.reference == cur.reference {
        (base, cur)
    } else {
        turned = (base.against_1x(), cur.against_1x());
        (&turned.0, &turned.1)
    };
    let comp = cfg.slow_roll_compensation && cur.reference == PhaseRef::Keyphasor;
    let mut compared = Vec::new();
    let mut outside = 0;
    for b in &cur.bins {
        let Some(r) = base
            .bins
            .iter()
            .find(|r| (r.rpm - b.rpm).abs() < 0.5 * cur.bin_rpm.min(base.bin_rpm))
        else {
            outside += 1;
            continue;
        };
        let (v, w) = (cur.compensated(b, 1, comp), base.compensated(r, 1, comp));
        let se = (b.sd_2x.powi(2) / b.revolutions.max(1) as f64
            + r.sd_2x.powi(2) / r.revolutions.max(1) as f64)
            .sqrt();
        let tolerance = (cfg.rel_tolerance * w.norm())
            .max(abs_tolerance)
            .max(cfg.sigma * se);
        compared.push(BinDeparture {
            rpm: b.rpm,
            amp_2x: v.norm(),
            baseline_2x: w.norm(),
            deviation: (v - w).norm(),
            tolerance,
        });
    }
    let bins = compared.clone();
    // In the direction of travel.
    if cur.direction == Direction::CoastDown {
        compared.reverse();
    }
    let run_start = |limit: f64| {
        let k = cfg.depart_bins.max(1);
        compared
            .windows(k)
            .find(|w| w.iter().all(|d| d.q() > limit))
            .map(|w| w[0].rpm)
    };
    let departs_rpm = run_start(1.0);
    let danger = run_start(cfg.danger_factor).is_some();
    let worst = compared
        .iter()
        .copied()
        .max_by(|a, b| a.q().total_cmp(&b.q()));
    let (critical_rpm, critical_from) = first_critical(cfg, base);
    let half_critical = critical_rpm.and_then(|c| {
        compared
            .iter()
            .copied()
            .filter(|d| (d.rpm / (0.5 * c) - 1.0).abs() <= 0.05)
            .max_by(|a, b| a.q().total_cmp(&b.q()))
    });
    TransientVerdict {
        compared: compared.len(),
        outside,
        departs_rpm,
        danger,
        worst,
        critical_rpm,
        critical_from,
        half_critical,
        bins,
    }
}

/// What a finished transient does to the baseline and the alarms: the first of its channel and
/// direction that spans `min_span_rpm` is learned (a `learned` event); a later one is judged (a
/// `transient` event when it departs). None for a transient too short to count, or one that
/// departs nowhere (its verdict is in its record either way).
///
/// `unit` is the channel's: `abs_tolerance_m` holds for displacement channels; other channels
/// are judged by the relative and statistical tolerances alone.
pub fn conclude(
    cfg: &TransientConfig,
    baseline: &mut super::Baseline,
    rec: &TransientRecord,
    unit: &crate::units::Unit,
) -> (Option<TransientVerdict>, Option<super::Event>) {
    let (lo, hi) = rec.span_rpm();
    if rec.bins.is_empty() || hi - lo < cfg.min_span_rpm {
        return (None, None);
    }
    let ch = &rec.channel;
    let u = |v: f64| unit.show(v);
    let abs_tolerance = if unit.quantity == crate::units::Quantity::Displacement {
        unit.from_si(cfg.abs_tolerance_m)
    } else {
        0.0
    };
    let event = |kind, level, message: String, evidence: Vec<String>, at: Option<&BinDeparture>| {
        super::Event {
            channel: ch.clone(),
            kind,
            level,
            voted: false,
            window_seq: 0,
            start_s: rec.start_s,
            end_s: rec.end_s,
            rpm: at.map_or(hi, |d| d.rpm),
            amp_1x: 0.0,
            amp_2x: at.map_or(0.0, |d| d.amp_2x),
            phase_2x_deg: 0.0,
            baseline_2x: at.map_or(0.0, |d| d.baseline_2x),
            baseline_2x_phase_deg: 0.0,
            deviation: at.map_or(0.0, |d| d.deviation),
            radius: at.map_or(0.0, |d| d.tolerance),
            ratio: 0.0,
            fft_2x: 0.0,
            imfs: vec![],
            defect: None,
            evidence,
            cause: vec![],
            message,
        }
    };
    let kind = match rec.reference {
        PhaseRef::Keyphasor => &mut baseline.transients,
        PhaseRef::OneX => &mut baseline.transients_1x,
    };
    let stored = kind.entry(ch.clone()).or_default();
    let Some(base) = stored.get(&rec.direction) else {
        let (critical, from) = first_critical(cfg, rec);
        let peak2 = rec
            .bins
            .iter()
            .max_by(|a, b| a.vector(1).norm().total_cmp(&b.vector(1).norm()));
        let crit = critical.map_or(format!("first critical {from}"), |c| {
            format!("first critical {c:.0} rpm ({from})")
        });
        let msg = format!(
            "{ch}: transient baseline learned from the {} {lo:.0}-{hi:.0} rpm ({} bins of {:.0} rpm{}); {crit}; 2X peak {} at {:.0} rpm",
            rec.direction.name(),
            rec.bins.len(),
            rec.bin_rpm,
            if rec.reference == PhaseRef::OneX { ", phases against the 1X: no keyphasor" } else { "" },
            u(peak2.map_or(0.0, |b| b.vector(1).norm())),
            peak2.map_or(0.0, |b| b.rpm)
        );
        stored.insert(rec.direction, rec.clone());
        return (
            None,
            Some(event(
                super::EventKind::Learned,
                super::Level::Normal,
                msg,
                vec![],
                None,
            )),
        );
    };
    let v = judge(cfg, base, rec, abs_tolerance);
    let Some(at) = v.departs_rpm else {
        return (Some(v), None);
    };
    let level = if v.danger {
        super::Level::Danger
    } else {
        super::Level::Alert
    };
    let half = v.half_critical.map_or(String::new(), |h| {
        format!("; near half the first critical ({:.0} rpm, {}) at {:.0} rpm: 2X {} against {} in the baseline ({:.1} tolerances)", 0.5 * v.critical_rpm.unwrap_or(0.0), v.critical_from, h.rpm, u(h.amp_2x), u(h.baseline_2x), h.q())
    });
    let worst = v.worst.expect("a departure has a worst bin");
    let msg = format!(
        "{ch}: transient {} in the {}: the 2X departs from the healthy {} at {at:.0} rpm ({} bins in a row beyond tolerance); largest at {:.0} rpm: 2X {} against {} ({:.1} tolerances){half}",
        if v.danger { "DANGER" } else { "ALERT" },
        rec.direction.name(),
        rec.direction.name(),
        cfg.depart_bins,
        worst.rpm,
        u(worst.amp_2x),
        u(worst.baseline_2x),
        worst.q()
    );
    let evidence = vec![
        format!("{} bins of {:.0} rpm compared, {} outside the baseline's {:.0}-{:.0} rpm", v.compared, rec.bin_rpm, v.outside, base.span_rpm().0, base.span_rpm().1),
        format!("tolerance per bin: max({} x baseline 2X, {}, {} standard errors)", cfg.rel_tolerance, u(abs_tolerance), cfg.sigma),
        format!("slow-roll compensation {}", if cfg.slow_roll_compensation && rec.slow_roll.is_some() && rec.reference == PhaseRef::Keyphasor { "applied" } else { "not applied" }),
        match rec.reference {
            PhaseRef::Keyphasor => "phases against the keyphasor".to_string(),
            PhaseRef::OneX => "phases against the 1X: no keyphasor, revolutions from the speed channel locked to the 1X; judged against the baseline read the same way".to_string(),
        },
    ];
    let shown = v.half_critical.unwrap_or(worst);
    (
        Some(v),
        Some(event(
            super::EventKind::Transient,
            level,
            msg,
            evidence,
            Some(&shown),
        )),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg() -> TransientConfig {
        TransientConfig::default()
    }

    fn judge_m(
        c: &TransientConfig,
        base: &TransientRecord,
        cur: &TransientRecord,
    ) -> TransientVerdict {
        judge(c, base, cur, c.abs_tolerance_m)
    }

    #[test]
    fn state_follows_the_speed_with_hysteresis() {
        let mut m = StateMachine::new(cfg());
        let s: Vec<MachineState> = [
            (0.0, 0.0, None),
            (4.0, 30.0, None),
            (8.0, 300.0, None),
            (12.0, 1000.0, Some(60.0)),
            (16.0, 1200.0, Some(3.0)),
            (20.0, 1210.0, Some(1.0)),
            (24.0, 1212.0, Some(3.0)),
            (28.0, 1100.0, Some(-30.0)),
            (32.0, 1090.0, Some(-2.5)),
            (36.0, 1090.0, Some(0.0)),
        ]
        .iter()
        .map(|&(t, r, s)| m.step(t, r, s))
        .collect();
        use MachineState::*;
        // Unknown speed is steady; 3 rpm/s keeps a run-up going but does not start one.
        assert_eq!(
            s,
            vec![
                Steady, Stopped, SlowRoll, RunUp, RunUp, Steady, Steady, CoastDown, CoastDown,
                Steady
            ]
        );
        // Without a keyphasor slope, the change from the previous window counts.
        let mut m = StateMachine::new(cfg());
        assert_eq!(
            [
                m.step(0.0, 2000.0, None),
                m.step(4.0, 2100.0, None),
                m.step(8.0, 2102.0, None)
            ],
            [Steady, RunUp, Steady]
        );
    }

    fn record(
        dir: Direction,
        amp2: impl Fn(f64) -> f64,
        slow_roll: Option<[[f64; 2]; 3]>,
    ) -> TransientRecord {
        let bins = (100..=700)
            .map(|k| {
                let rpm = k as f64 * 10.0;
                // 1X resonance at 5600 rpm.
                let a1 = 1e-6 / ((1.0 - (rpm / 5600.0).powi(2)).abs() + 0.02);
                BinRecord {
                    rpm,
                    revolutions: 6,
                    v1: [a1, 0.0],
                    v2: [amp2(rpm), 0.0],
                    v3: [0.0, 0.0],
                    sd_2x: 0.02e-6,
                }
            })
            .collect();
        TransientRecord {
            channel: "x".into(),
            direction: dir,
            reference: PhaseRef::Keyphasor,
            start_s: 0.0,
            end_s: 90.0,
            bin_rpm: 10.0,
            slow_roll,
            bins,
        }
    }

    /// `r` with the phases a rotor through its critical has: the 1X lagging by up to 180 deg
    /// through 5600 rpm, the 2X through 2800 rpm, each against the keyphasor.
    fn phased(mut r: TransientRecord) -> TransientRecord {
        for b in &mut r.bins {
            let lag =
                |c: f64| std::f64::consts::FRAC_PI_2 * (1.0 + ((b.rpm - c) / 150.0).tanh()) + 0.4;
            let turn = |v: [f64; 2], a: f64| {
                let p = Phasor::new(v[0], v[1]) * Phasor::from_polar(1.0, -a);
                [p.re, p.im]
            };
            (b.v1, b.v2) = (turn(b.v1, lag(5600.0)), turn(b.v2, lag(2800.0) + 1.1));
        }
        r
    }

    #[test]
    fn without_a_keyphasor_the_2x_is_judged_against_the_1x_and_departs_the_same() {
        let base = phased(record(Direction::RunUp, healthy, None));
        // Read without a keyphasor: each bin's phases against its 1X.
        let same = phased(record(Direction::RunUp, |r| healthy(r) * 1.05, None)).against_1x();
        assert_eq!(same.reference, PhaseRef::OneX);
        assert!(same
            .bins
            .iter()
            .all(|b| b.v1[1].abs() < 1e-18 && b.v1[0] > 0.0));
        let v = judge_m(&cfg(), &base, &same);
        assert_eq!((v.departs_rpm, v.compared), (None, 601));
        let crack = phased(record(
            Direction::RunUp,
            |r| healthy(r) + 10e-6 * (-((r - 2750.0) / 80.0).powi(2)).exp(),
            None,
        ))
        .against_1x();
        let v = judge_m(&cfg(), &base, &crack);
        let d = v.departs_rpm.expect("departs");
        assert!((2500.0..2800.0).contains(&d), "departs at {d}");
        // Against the 1X the phase moves with the 2X's own: a 2X turned by 90 deg departs though
        // its amplitude is the baseline's.
        let mut turned = same.clone();
        turned
            .bins
            .iter_mut()
            .for_each(|b| b.v2 = [-b.v2[1], b.v2[0]]);
        assert!(judge_m(&cfg(), &base, &turned).departs_rpm.is_some());
        // Slow-roll compensation needs the keyphasor: a 1X-referenced record carries none.
        let with_sr = TransientRecord {
            slow_roll: Some([[0.0, 0.0], [0.3e-6, 0.0], [0.0, 0.0]]),
            ..phased(record(Direction::RunUp, healthy, None))
        };
        assert_eq!(with_sr.against_1x().slow_roll, None);
    }

    fn healthy(rpm: f64) -> f64 {
        0.5e-6 + 8e-6 * (-((rpm - 2800.0) / 60.0).powi(2)).exp()
    }

    #[test]
    fn a_2x_resonance_grown_near_half_critical_departs_there_and_a_healthy_repeat_does_not() {
        let base = record(Direction::RunUp, healthy, None);
        let same = record(Direction::RunUp, |r| healthy(r) * 1.05, None);
        let v = judge_m(&cfg(), &base, &same);
        assert_eq!(
            (v.departs_rpm, v.danger, v.compared, v.outside),
            (None, false, 601, 0)
        );
        assert_eq!(
            (v.critical_rpm, v.critical_from),
            (Some(5600.0), "the baseline's 1X peak")
        );
        let crack = record(
            Direction::RunUp,
            |r| healthy(r) + 10e-6 * (-((r - 2750.0) / 80.0).powi(2)).exp(),
            None,
        );
        let v = judge_m(&cfg(), &base, &crack);
        let d = v.departs_rpm.expect("departs");
        assert!((2500.0..2800.0).contains(&d), "departs at {d}");
        assert!(v.danger);
        let h = v.half_critical.unwrap();
        assert!((2660.0..=2940.0).contains(&h.rpm) && h.q() > 2.0, "{h:?}");
        // A coast-down departs at the high-speed end of the change.
        let (bd, cd) = (
            record(Direction::CoastDown, healthy, None),
            TransientRecord {
                direction: Direction::CoastDown,
                ..crack
            },
        );
        let d = judge_m(&cfg(), &bd, &cd).departs_rpm.unwrap();
        assert!(d > 2750.0 && d < 3000.0, "coast-down departs at {d}");
    }

    #[test]
    fn slow_roll_runout_is_subtracted_when_compensating() {
        // The same rotor with 0.3 um more runout at 2X: a bias at every speed.
        let sr = Some([[0.0, 0.0], [0.3e-6, 0.0], [0.0, 0.0]]);
        let base = record(Direction::RunUp, healthy, Some([[0.0; 2]; 3]));
        let bowed = record(Direction::RunUp, |r| healthy(r) + 0.3e-6, sr);
        assert_eq!(judge_m(&cfg(), &base, &bowed).departs_rpm, None);
        let off = TransientConfig {
            slow_roll_compensation: false,
            ..cfg()
        };
        assert!(judge_m(&off, &base, &bowed).departs_rpm.is_some());
    }

    #[test]
    fn the_critical_comes_from_config_the_1x_peak_or_the_2x_peak() {
        let base = record(Direction::RunUp, healthy, None);
        assert_eq!(
            first_critical(
                &TransientConfig {
                    first_critical_rpm: 5000.0,
                    ..cfg()
                },
                &base
            )
            .0,
            Some(5000.0)
        );
        let mut no_1x = base.clone();
        no_1x
            .bins
            .iter_mut()
            .for_each(|b| b.v1 = [1e-6 * b.rpm / 7000.0, 0.0]);
        assert_eq!(
            first_critical(&cfg(), &no_1x),
            (Some(5600.0), "twice the baseline's 2X peak")
        );
        no_1x.bins.iter_mut().for_each(|b| b.v2 = [1e-7, 0.0]);
        assert_eq!(first_critical(&cfg(), &no_1x).0, None);
    }

    #[test]
    fn validation_names_the_key() {
        let e = TransientConfig {
            steady_rpm_per_s: 9.0,
            ..cfg()
        }
        .validate()
        .unwrap_err();
        assert_eq!(e.key, "transient.steady_rpm_per_s");
        assert_eq!(
            TransientConfig {
                stopped_rpm: 700.0,
                ..cfg()
            }
            .validate()
            .unwrap_err()
            .key,
            "transient.stopped_rpm"
        );
    }
}
