//! Simulator scenarios: speed profile, crack, interference, the rotor model, seed and length.
//!
//! A scenario is a TOML file (config/scenarios/*.toml). Every key has a default, unknown keys are
//! rejected and [`Scenario::validate`] is the one range check.

use serde::{Deserialize, Serialize};

use crate::ranges::{int, real, KeyRange};

use super::config::{ConfigError, TwinConfig};
use crate::ranges::KeyError;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Scenario {
    pub name: String,
    pub description: String,
    /// Seed of every random part (noise, foundation, bearing-defect jitter).
    pub seed: u64,
    /// Output length after the run-in, s.
    pub duration_s: f64,
    /// Simulated and discarded before output, s.
    pub run_in_s: f64,
    /// Output rate, Hz.
    pub rate_hz: f64,
    /// Integration steps per output sample.
    pub substeps: usize,
    pub speed: SpeedProfile,
    pub crack: CrackScenario,
    pub unbalance_change: UnbalanceChange,
    pub interference: Interference,
    pub twin: TwinConfig,
}

/// A change of the rotor's unbalance during the run (a balance weight lost or moved, a deposit
/// building up): a mass added at the unbalance disk at `twin.unbalance.radius_m`, `phase_deg`
/// ahead of the original unbalance, piecewise-linear in time [[t_s, mass_kg], ...] (empty:
/// none). It moves the 1X vector and leaves the 2X alone: the negative the crack suites need.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct UnbalanceChange {
    pub growth: Vec<[f64; 2]>,
    pub phase_deg: f64,
}

/// Shaft speed: a constant `rpm`, or piecewise-linear `points` [[t_s, rpm], ...] (held before the
/// first and after the last point).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SpeedProfile {
    pub rpm: f64,
    pub points: Vec<[f64; 2]>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Breathing {
    /// Response-dependent: open part from the sign of the bending stress (crack closure line).
    Ccl,
    /// Mayes cosine function of the crack angle against gravity's tension side.
    Mayes,
    /// Always fully open (a notch).
    Open,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ModeIIIForm {
    Dimarogonas,
    Unit,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CrackScenario {
    /// Depth / shaft diameter; 0 is healthy.
    pub depth_ratio: f64,
    /// Piecewise-linear depth against time [[t_s, depth_ratio], ...]; overrides `depth_ratio`.
    pub growth: Vec<[f64; 2]>,
    /// The cracked element, 1-based (element k joins nodes k and k+1).
    pub element: usize,
    /// Crack position along the element from its first node, 0..1.
    pub position_ratio: f64,
    /// Angle of the crack mouth in the rotating frame from the unbalance, deg.
    pub angle_deg: f64,
    pub breathing: Breathing,
    pub mode_iii: ModeIIIForm,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Interference {
    /// Master switch: false turns off everything below, noise included.
    pub enabled: bool,
    pub misalignment: Misalignment,
    pub bearing_defect: BearingDefect,
    pub foundation: Foundation,
    pub noise: Noise,
    pub impacts: Impacts,
}

/// Coupling misalignment: forward-rotating forces at 2X, 3X, 4X on node 1, scaled with speed
/// from `reference_rpm` by `speed_exponent` (0: constant force), their amplitude fluctuating
/// slowly.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Misalignment {
    pub enabled: bool,
    /// Force amplitudes at 2X, 3X, 4X at the reference speed, N.
    pub force_n: [f64; 3],
    pub reference_rpm: f64,
    /// Relative depth and period of the slow amplitude fluctuation.
    pub fluctuation_depth: f64,
    pub fluctuation_period_s: f64,
    /// Seed of the harmonics' phases and fluctuation phases: one rig assembly. It is not the
    /// scenario's seed, so healthy and cracked runs of one rig share their misalignment, as the
    /// paper's healthy and cracked experiments on one rig do.
    pub assembly_seed: u64,
    /// Force scaling with speed: (rpm / reference_rpm)^speed_exponent.
    pub speed_exponent: f64,
    /// A misalignment growing (or corrected) during the run: a factor on `force_n`,
    /// piecewise-linear in time [[t_s, factor], ...] (empty: 1 throughout).
    pub growth: Vec<[f64; 2]>,
}

/// Outer-race defect of bearing 2: half-sine force pulses on its pedestal at the ball-pass
/// frequency, with seeded timing jitter.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BearingDefect {
    pub enabled: bool,
    pub impulse_n: f64,
    pub pulse_ms: f64,
    /// Standard deviation of each pulse's timing, as a fraction of the period.
    pub jitter: f64,
    /// When the defect appears, s from the start (0: present from the start).
    pub onset_s: f64,
}

/// Intermittent impacts on disk 2 (debris or a loose part striking, a light intermittent rub):
/// half-sine force pulses at Poisson-distributed times, each in a radial direction drawn at
/// random. Off by default: the paper's rig shows no such bursts, but rigs do, and they are
/// where a time-frequency reading and an FFT part ways (`rotorwatch study paper`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Impacts {
    pub enabled: bool,
    /// Mean impacts per second, Hz.
    pub rate_hz: f64,
    /// Peak force of one pulse, N.
    pub force_n: f64,
    /// Duration of one pulse, ms.
    pub pulse_ms: f64,
}

/// Foundation sway seen by the displacement probes: a lightly damped mode driven by noise.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Foundation {
    pub enabled: bool,
    pub freq_hz: f64,
    pub damping_ratio: f64,
    /// RMS sway per direction, m.
    pub rms_m: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Noise {
    pub enabled: bool,
    pub displacement_rms_m: f64,
    pub acceleration_rms_m_per_s2: f64,
}

impl Default for Scenario {
    fn default() -> Self {
        Self {
            name: "default".into(),
            description: String::new(),
            seed: 1,
            duration_s: 8.0,
            run_in_s: 1.0,
            rate_hz: 8192.0,
            substeps: 1,
            speed: SpeedProfile::default(),
            crack: CrackScenario::default(),
            unbalance_change: UnbalanceChange::default(),
            interference: Interference::default(),
            twin: TwinConfig::default(),
        }
    }
}

impl Default for SpeedProfile {
    fn default() -> Self {
        Self {
            rpm: 2000.0,
            points: Vec::new(),
        }
    }
}

impl Default for CrackScenario {
    fn default() -> Self {
        Self {
            depth_ratio: 0.0,
            growth: Vec::new(),
            element: 5,
            position_ratio: 0.5,
            angle_deg: 0.0,
            breathing: Breathing::Ccl,
            mode_iii: ModeIIIForm::Dimarogonas,
        }
    }
}

impl Default for Interference {
    fn default() -> Self {
        Self {
            enabled: true,
            misalignment: Misalignment::default(),
            bearing_defect: BearingDefect::default(),
            foundation: Foundation::default(),
            noise: Noise::default(),
            impacts: Impacts::default(),
        }
    }
}

impl Default for Misalignment {
    fn default() -> Self {
        Self {
            enabled: true,
            force_n: [0.115, 0.022, 0.06],
            reference_rpm: 2000.0,
            fluctuation_depth: 0.3,
            fluctuation_period_s: 20.0,
            assembly_seed: 1,
            speed_exponent: 0.0,
            growth: Vec::new(),
        }
    }
}

impl Default for BearingDefect {
    fn default() -> Self {
        Self {
            enabled: true,
            impulse_n: 15.0,
            pulse_ms: 0.25,
            jitter: 0.02,
            onset_s: 0.0,
        }
    }
}

impl Default for Impacts {
    fn default() -> Self {
        Self {
            enabled: false,
            rate_hz: 0.5,
            force_n: 50.0,
            pulse_ms: 2.0,
        }
    }
}

impl Default for Foundation {
    fn default() -> Self {
        Self {
            enabled: true,
            freq_hz: 15.0,
            damping_ratio: 0.03,
            rms_m: 0.25e-6,
        }
    }
}

impl Default for Noise {
    fn default() -> Self {
        Self {
            enabled: true,
            displacement_rms_m: 0.08e-6,
            acceleration_rms_m_per_s2: 0.05,
        }
    }
}

/// Every numeric key's documented range (docs/ranges.md is printed from it; the twin's own
/// keys, under `[twin]`, are in [`super::config::RANGES`]); the checks that tie keys together
/// follow in [`Scenario::validate`].
pub const RANGES: &[KeyRange] = &[
    real("duration_s", 0.01, 1e7, "s"),
    real("run_in_s", 0.0, 600.0, "s"),
    real("rate_hz", 256.0, 1e6, "Hz"),
    int("substeps", 1, 64),
    real("speed.rpm", 0.0, 12000.0, "rpm"),
    real("crack.depth_ratio", 0.0, 0.5, ""),
    int("crack.element", 1, 200),
    real("crack.position_ratio", 0.0, 1.0, ""),
    real("crack.angle_deg", -360.0, 360.0, "deg"),
    real("unbalance_change.phase_deg", -360.0, 360.0, "deg"),
    real("interference.misalignment.force_n[*]", 0.0, 1e4, "N"),
    real(
        "interference.misalignment.reference_rpm",
        1.0,
        12000.0,
        "rpm",
    ),
    real("interference.misalignment.fluctuation_depth", 0.0, 0.99, ""),
    real(
        "interference.misalignment.fluctuation_period_s",
        0.01,
        1e6,
        "s",
    ),
    real("interference.misalignment.speed_exponent", 0.0, 3.0, ""),
    real("interference.bearing_defect.impulse_n", 0.0, 1e4, "N"),
    real("interference.bearing_defect.pulse_ms", 0.01, 10.0, "ms"),
    real("interference.bearing_defect.jitter", 0.0, 0.49, ""),
    real("interference.bearing_defect.onset_s", 0.0, 1e9, "s"),
    real("interference.impacts.rate_hz", 0.001, 1000.0, "Hz"),
    real("interference.impacts.force_n", 0.0, 1e5, "N"),
    real("interference.impacts.pulse_ms", 0.01, 100.0, "ms"),
    real("interference.foundation.freq_hz", 0.1, 1e5, "Hz"),
    real("interference.foundation.damping_ratio", 0.001, 0.99, ""),
    real("interference.foundation.rms_m", 0.0, 1e-2, "m"),
    real("interference.noise.displacement_rms_m", 0.0, 1e-2, "m"),
    real(
        "interference.noise.acceleration_rms_m_per_s2",
        0.0,
        1e4,
        "m/s^2",
    ),
];

fn err(key: &str, value: impl ToString, reason: &str) -> ConfigError {
    ConfigError {
        key: key.into(),
        value: value.to_string(),
        reason: reason.into(),
    }
}

fn check(key: &str, v: f64, ok: bool, reason: &str) -> Result<(), ConfigError> {
    if v.is_finite() && ok {
        Ok(())
    } else {
        Err(err(key, v, reason))
    }
}

impl Scenario {
    /// The twin's checks, each key's range ([`RANGES`]), then the checks that tie keys
    /// together.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.twin.validate()?;
        crate::ranges::check(self, RANGES)
            .map_err(|KeyError { key, value, reason }| ConfigError { key, value, reason })?;
        let mut last_t = f64::NEG_INFINITY;
        for (i, p) in self.speed.points.iter().enumerate() {
            check(
                &format!("speed.points[{i}][0]"),
                p[0],
                p[0] > last_t,
                "times must increase",
            )?;
            check(
                &format!("speed.points[{i}][1]"),
                p[1],
                p[1] >= 0.0 && p[1] <= self.twin.bearing.table_max_rpm,
                "must be in [0, bearing.table_max_rpm] rpm",
            )?;
            last_t = p[0];
        }
        let c = &self.crack;
        let mut last_t = f64::NEG_INFINITY;
        for (i, p) in c.growth.iter().enumerate() {
            check(
                &format!("crack.growth[{i}][0]"),
                p[0],
                p[0] > last_t,
                "times must increase",
            )?;
            check(
                &format!("crack.growth[{i}][1]"),
                p[1],
                (0.0..=0.5).contains(&p[1]),
                "depth must be in [0, 0.5]",
            )?;
            last_t = p[0];
        }
        let profiles: [(&str, &[[f64; 2]], f64, &str); 2] = [
            (
                "unbalance_change.growth",
                &self.unbalance_change.growth,
                10.0,
                "added mass must be in [0, 10] kg",
            ),
            (
                "interference.misalignment.growth",
                &self.interference.misalignment.growth,
                100.0,
                "factor must be in [0, 100]",
            ),
        ];
        for (key, points, max, reason) in profiles {
            let mut last_t = f64::NEG_INFINITY;
            for (i, p) in points.iter().enumerate() {
                check(
                    &format!("{key}[{i}][0]"),
                    p[0],
                    p[0] > last_t,
                    "times must increase",
                )?;
                check(
                    &format!("{key}[{i}][1]"),
                    p[1],
                    (0.0..=max).contains(&p[1]),
                    reason,
                )?;
                last_t = p[0];
            }
        }
        if c.element > self.twin.shaft.elements {
            return Err(err(
                "crack.element",
                c.element,
                &format!(
                    "must be 1..={} (twin.shaft.elements)",
                    self.twin.shaft.elements
                ),
            ));
        }
        let f = &self.interference.foundation;
        check(
            "interference.foundation.freq_hz",
            f.freq_hz,
            f.freq_hz < self.rate_hz / 4.0,
            "must be below rate_hz / 4",
        )?;
        Ok(())
    }

    /// Speed at time `t` (s from the start of output; the run-in holds the first speed).
    pub fn rpm_at(&self, t: f64) -> f64 {
        piecewise(&self.speed.points, t).unwrap_or(self.speed.rpm)
    }

    /// Lowest and highest speed of the run, rpm.
    pub fn speed_range(&self) -> (f64, f64) {
        if self.speed.points.is_empty() {
            return (self.speed.rpm, self.speed.rpm);
        }
        self.speed
            .points
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
                (lo.min(p[1]), hi.max(p[1]))
            })
    }

    /// Crack depth ratio at time `t`.
    pub fn depth_at(&self, t: f64) -> f64 {
        piecewise(&self.crack.growth, t).unwrap_or(self.crack.depth_ratio)
    }

    /// Added unbalance mass at time `t`, kg.
    pub fn added_unbalance_at(&self, t: f64) -> f64 {
        piecewise(&self.unbalance_change.growth, t).unwrap_or(0.0)
    }

    /// Factor on the misalignment forces at time `t`.
    pub fn misalignment_factor_at(&self, t: f64) -> f64 {
        piecewise(&self.interference.misalignment.growth, t).unwrap_or(1.0)
    }

    /// Whether anything changes with time (speed, depth, unbalance or misalignment).
    pub fn is_stationary(&self) -> bool {
        let flat = |p: &[[f64; 2]]| p.windows(2).all(|w| w[0][1] == w[1][1]);
        flat(&self.speed.points)
            && flat(&self.crack.growth)
            && flat(&self.unbalance_change.growth)
            && flat(&self.interference.misalignment.growth)
    }
}

fn piecewise(points: &[[f64; 2]], t: f64) -> Option<f64> {
    let first = points.first()?;
    if t <= first[0] {
        return Some(first[1]);
    }
    for w in points.windows(2) {
        if t <= w[1][0] {
            let f = (t - w[0][0]) / (w[1][0] - w[0][0]);
            return Some(w[0][1] + f * (w[1][1] - w[0][1]));
        }
    }
    points.last().map(|p| p[1])
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Keys other keys must follow for one value of `key` to be valid.
    fn companions(key: &str, v: f64) -> Vec<(&'static str, toml::Value)> {
        let f = toml::Value::Float;
        match key {
            "interference.foundation.freq_hz" if v > 1000.0 => vec![("rate_hz", f(4.0 * v + 1.0))],
            "crack.element" | "twin.disks[*].node" | "twin.bearing.nodes[*]" if v > 12.0 => {
                vec![("twin.shaft.elements", toml::Value::Integer(200))]
            }
            "twin.disks[*].bore_m" => vec![("twin.disks[*].outer_diameter_m", f(v + 1.0))],
            "twin.disks[*].outer_diameter_m" if v < 0.02 => vec![("twin.disks[*].bore_m", f(0.0))],
            "twin.bearing.pitch_diameter_m" if v < 0.01 => {
                vec![("twin.bearing.ball_diameter_m", f(v / 2.0))]
            }
            "twin.bearing.ball_diameter_m" if v > 0.01 => {
                vec![("twin.bearing.pitch_diameter_m", f(2.0 * v))]
            }
            "twin.pedestal.stiffness_n_per_m" if v == 0.0 => {
                vec![("twin.pedestal.mass_kg", f(0.0))]
            }
            "twin.bearing.preload_n" if v == 0.0 => {
                vec![("twin.bearing.kind", toml::Value::String("linear".into()))]
            }
            "twin.bearing.table_step_rpm" if v < 10.0 => {
                vec![("twin.bearing.table_max_rpm", f(100.0 * v))]
            }
            "twin.bearing.table_max_rpm" if v < 1000.0 => vec![
                ("twin.bearing.table_step_rpm", f(v / 10.0)),
                ("speed.rpm", f(v)),
            ],
            "twin.shaft.elements" if v < 3.0 => vec![
                (
                    "twin.bearing.nodes",
                    toml::Value::Array(vec![toml::Value::Integer(1), toml::Value::Integer(3)]),
                ),
                ("crack.element", toml::Value::Integer(1)),
                (
                    "twin.disks",
                    toml::Value::Array(vec![toml::toml! { node = 2 }.into()]),
                ),
                ("twin.unbalance.disk", toml::Value::Integer(1)),
            ],
            "twin.unbalance.disk" if v > 2.0 => vec![(
                "twin.disks",
                toml::Value::Array(
                    (1..=v as i64)
                        .map(|_| toml::toml! { node = 2 }.into())
                        .collect::<Vec<toml::Value>>(),
                ),
            )],
            _ => vec![],
        }
    }

    /// The default scenario's TOML with `key` set to `v` (a list key: its first element at a
    /// minimum, its last at a maximum), and with its companions when `fit`.
    fn with_key(key: &str, v: toml::Value, at_max: bool, fit: bool) -> Scenario {
        let mut root = toml::Value::try_from(Scenario::default()).unwrap();
        let mut set = |key: &str, v: toml::Value| {
            let mut node = &mut root;
            let parts: Vec<&str> = key.split('.').collect();
            for (i, part) in parts.iter().enumerate() {
                let last = i + 1 == parts.len();
                let (name, each) = part
                    .strip_suffix("[*]")
                    .map_or((*part, false), |n| (n, true));
                let entry = node
                    .as_table_mut()
                    .unwrap()
                    .entry(name)
                    .or_insert(toml::Value::Table(Default::default()));
                node = if each {
                    let a = entry.as_array_mut().unwrap();
                    let k = if at_max { a.len() - 1 } else { 0 };
                    &mut a[k]
                } else {
                    entry
                };
                if last {
                    *node = v.clone();
                }
            }
        };
        set(key, v.clone());
        let x = v.as_float().or(v.as_integer().map(|i| i as f64)).unwrap();
        for (k, c) in companions(key, x).into_iter().filter(|_| fit) {
            set(k, c);
        }
        toml::from_str(&toml::to_string(&root).unwrap()).unwrap()
    }

    #[test]
    fn every_range_is_valid_at_both_ends_and_refused_beyond_naming_the_key() {
        let twin = super::super::config::RANGES
            .iter()
            .map(|r| (format!("twin.{}", r.key), *r));
        let all: Vec<(String, KeyRange)> = RANGES
            .iter()
            .map(|r| (r.key.to_string(), *r))
            .chain(twin)
            .collect();
        let value = |r: &KeyRange, v: f64| {
            if r.integer {
                toml::Value::Integer(v as i64)
            } else {
                toml::Value::Float(v)
            }
        };
        for (key, r) in &all {
            for (v, at_max) in [(r.min, false), (r.max, true)] {
                let s = with_key(key, value(r, v), at_max, true);
                s.validate()
                    .unwrap_or_else(|e| panic!("{key} = {v} is in its documented range: {e}"));
            }
            let step = if r.integer {
                1.0
            } else {
                (r.max - r.min) * 1e-3
            };
            for (v, at_max) in [
                (r.min - step, false),
                (r.max + step, true),
                (f64::NAN, true),
            ] {
                if r.integer && !(v >= 0.0) {
                    continue; // not a value of an unsigned key: serde refuses it as a type error
                }
                // Beyond the range, the other keys keep their defaults: the error is this key's.
                let e = with_key(key, value(r, v), at_max, false)
                    .validate()
                    .expect_err(&format!("{key} = {v}"));
                let bare = key.trim_start_matches("twin.").replace("[*]", "");
                // disks[0].mass_kg names disks[*].mass_kg.
                let named: String = e
                    .key
                    .split('[')
                    .enumerate()
                    .map(|(i, p)| {
                        if i == 0 {
                            p
                        } else {
                            p.split_once(']').map_or(p, |q| q.1)
                        }
                    })
                    .collect();
                assert!(named.ends_with(&bare), "{key} = {v}: {e}");
            }
        }
    }

    #[test]
    fn profiles_interpolate_and_hold() {
        let s: Scenario = toml::from_str("[speed]\npoints = [[0.0, 0.0], [10.0, 1000.0]]\n[crack]\ngrowth = [[5.0, 0.0], [6.0, 0.4]]\n").unwrap();
        s.validate().unwrap();
        assert_eq!(s.rpm_at(-1.0), 0.0);
        assert_eq!(s.rpm_at(5.0), 500.0);
        assert_eq!(s.rpm_at(20.0), 1000.0);
        assert!((s.depth_at(5.5) - 0.2).abs() < 1e-12);
        assert!(!s.is_stationary());
        let s: Scenario = toml::from_str("[unbalance_change]\ngrowth = [[2.0, 0.0], [4.0, 1e-3]]\n[interference.misalignment]\ngrowth = [[1.0, 1.0], [3.0, 2.0]]\n").unwrap();
        s.validate().unwrap();
        assert!(!s.is_stationary());
        assert_eq!(
            (
                s.added_unbalance_at(0.0),
                s.added_unbalance_at(3.0),
                s.added_unbalance_at(9.0)
            ),
            (0.0, 0.5e-3, 1e-3)
        );
        assert_eq!(
            (
                s.misalignment_factor_at(0.0),
                s.misalignment_factor_at(2.0),
                s.misalignment_factor_at(9.0)
            ),
            (1.0, 1.5, 2.0)
        );
        assert_eq!(Scenario::default().misalignment_factor_at(5.0), 1.0);
        let bad: Scenario =
            toml::from_str("[interference.misalignment]\ngrowth = [[1.0, 1.0], [0.5, 2.0]]\n")
                .unwrap();
        assert_eq!(
            bad.validate().unwrap_err().key,
            "interference.misalignment.growth[1][0]"
        );
        let bad: Scenario = toml::from_str("[unbalance_change]\ngrowth = [[1.0, -1.0]]\n").unwrap();
        assert_eq!(
            bad.validate().unwrap_err().key,
            "unbalance_change.growth[0][1]"
        );
    }

    #[test]
    fn bad_values_are_named() {
        let s: Scenario = toml::from_str("[crack]\ndepth_ratio = 0.7\n").unwrap();
        assert_eq!(s.validate().unwrap_err().key, "crack.depth_ratio");
        assert!(toml::from_str::<Scenario>("[crack]\ndepht_ratio = 0.7\n")
            .unwrap_err()
            .to_string()
            .contains("depht_ratio"));
    }
}
