use proptest::prelude::*;

use super::*;

fn obs(seq: u64, v2: Vector) -> Observation {
    Observation {
        window_seq: seq,
        start_s: seq as f64 * 4.0,
        end_s: seq as f64 * 4.0 + 4.0,
        rpm: 2000.0,
        v1: Vector::new(3e-6, 0.0),
        v2,
        v3: Vector::new(0.0, 0.0),
        fft_2x: v2.norm(),
        coherence_2x: 0.99,
        line_db_2x: 30.0,
        bearing: None,
        imfs: vec![5, 6],
        quality: Ok(()),
    }
}

fn learned(cfg: TrackerConfig) -> Tracker {
    let mut t = Tracker::new(cfg.clone(), Baseline::new(cfg.band_rpm));
    let mut ev = Vec::new();
    for k in 0..cfg.learn_windows {
        // Healthy 2X of 0.7 um with a little scatter.
        let j = 0.01e-6 * ((k as f64) * 1.7).sin();
        t.observe(
            "x",
            &obs(k as u64, Vector::new(0.7e-6 + j, 0.1e-6 - j)),
            &mut ev,
        );
    }
    assert!(ev.iter().any(|e| e.kind == EventKind::Learned));
    t
}

#[test]
fn a_2x_vector_change_alerts_even_when_the_amplitude_falls() {
    let mut t = learned(TrackerConfig::default());
    let mut ev = Vec::new();
    // Same amplitude range, opposite phase: the amplitude barely changes, the vector moves 1.4 um.
    for k in 0..3 {
        t.observe("x", &obs(100 + k, Vector::new(-0.6e-6, -0.1e-6)), &mut ev);
    }
    let raised: Vec<_> = ev.iter().filter(|e| e.kind == EventKind::Raised).collect();
    assert!(!raised.is_empty(), "{ev:?}");
    assert!(raised[0].amp_2x < raised[0].baseline_2x, "amplitude fell");
    assert_eq!(raised[0].window_seq, 101, "2 of 3 windows");
    assert_eq!(t.level("x"), Some(Level::Danger));
}

#[test]
fn a_2x_that_is_not_a_line_is_not_judged() {
    let mut t = learned(TrackerConfig::default());
    let mut ev = Vec::new();
    for k in 0..4 {
        let mut o = obs(100 + k, Vector::new(-0.6e-6, -0.1e-6));
        o.coherence_2x = 0.3;
        let a = t.observe("x", &o, &mut ev);
        assert!(!a.line_2x && a.level == Level::Normal, "{a:?}");
    }
    assert!(ev.iter().all(|e| e.kind != EventKind::Raised), "{ev:?}");
    // The same vectors as lines raise the alarm.
    for k in 0..2 {
        t.observe("x", &obs(200 + k, Vector::new(-0.6e-6, -0.1e-6)), &mut ev);
    }
    assert!(ev.iter().any(|e| e.kind == EventKind::Raised));
}

#[test]
fn bad_data_turns_not_ok_and_suppresses_alarms() {
    let mut t = learned(TrackerConfig::default());
    let mut ev = Vec::new();
    for k in 0..5 {
        let mut o = obs(200 + k, Vector::new(5e-6, 0.0));
        o.quality = Err(QualityFault::NonFinite { index: 7 });
        let a = t.observe("x", &o, &mut ev);
        assert!(!a.ok);
    }
    assert_eq!(ev.iter().filter(|e| e.kind == EventKind::NotOk).count(), 1);
    assert!(ev.iter().all(|e| e.kind != EventKind::Raised));
    t.observe("x", &obs(300, Vector::new(0.7e-6, 0.1e-6)), &mut ev);
    assert_eq!(ev.last().unwrap().kind, EventKind::Ok);
}

#[test]
fn latched_until_reset_or_cleared_with_hysteresis() {
    for latch in [true, false] {
        let mut t = learned(TrackerConfig {
            latch,
            ..TrackerConfig::default()
        });
        let mut ev = Vec::new();
        for k in 0..3 {
            t.observe("x", &obs(10 + k, Vector::new(3e-6, 0.0)), &mut ev);
        }
        for k in 0..5 {
            t.observe("x", &obs(20 + k, Vector::new(0.7e-6, 0.1e-6)), &mut ev);
        }
        let cleared = ev.iter().any(|e| e.kind == EventKind::Cleared);
        assert_eq!(cleared, !latch, "latch {latch}: {ev:?}");
        if latch {
            assert!(t.level("x").unwrap() >= Level::Alert);
            assert_eq!(t.reset().len(), 1);
            assert_eq!(t.level("x"), Some(Level::Normal));
        }
    }
}

#[test]
fn baseline_survives_a_json_round_trip_and_rejects_other_files() {
    let t = learned(TrackerConfig::default());
    let text = t.baseline.to_json();
    let b = Baseline::from_json(&text, "b.json", 50.0).unwrap();
    assert_eq!(b, t.baseline);
    assert!(matches!(
        Baseline::from_json(&text, "b.json", 25.0),
        Err(BaselineError::BandMismatch { .. })
    ));
    let e = Baseline::from_json(
        "{\"format\": \"x\", \"version\": 9, \"band_rpm\": 50, \"channels\": {}}",
        "b.json",
        50.0,
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("b.json") && e.contains("version 9"), "{e}");
}

#[test]
fn xy_vote_needs_both_channels() {
    let mut t = learned(TrackerConfig::default());
    let mut ev = Vec::new();
    for k in 0..8 {
        t.observe("y", &obs(k, Vector::new(0.7e-6, 0.1e-6)), &mut ev);
    }
    for k in 0..3 {
        let o = obs(50 + k, Vector::new(3e-6, 0.0));
        t.observe("x", &o, &mut ev);
        t.observe("y", &obs(50 + k, Vector::new(0.7e-6, 0.1e-6)), &mut ev);
        assert!(t.vote("x", "y", &o).is_none());
    }
    let o = obs(60, Vector::new(3e-6, 0.0));
    for k in 0..3 {
        t.observe("y", &obs(60 + k, Vector::new(3e-6, 0.0)), &mut ev);
    }
    let v = t.vote("x", "y", &o).unwrap();
    assert_eq!(v.kind, EventKind::Raised);
}

/// Slow reference for the ellipse: the Mahalanobis distance from the sample covariance of the
/// learned vectors, inverted with nalgebra, scaled so that the boundary is at `factor` SDs
/// (no floors).
fn mahalanobis(learned: &[Vector], v: Vector, factor: f64) -> f64 {
    let n = learned.len() as f64;
    let mean = learned.iter().sum::<Vector>() / n;
    let mut cov = nalgebra::Matrix2::<f64>::zeros();
    for x in learned {
        let d = nalgebra::Vector2::new(x.re - mean.re, x.im - mean.im);
        cov += d * d.transpose() / (n - 1.0);
    }
    let d = nalgebra::Vector2::new(v.re - mean.re, v.im - mean.im);
    (d.transpose() * cov.try_inverse().unwrap() * d)[(0, 0)].sqrt() / factor
}

#[test]
fn ellipse_follows_the_learned_scatter_and_a_circle_does_not() {
    // A 2X of 0.7 um whose amplitude breathes by +-0.1 um (scatter along its own direction)
    // with 2 nm of noise across it.
    let dir = Vector::from_polar(1.0, 0.6);
    let learn: Vec<Vector> = (0..12)
        .map(|k| {
            dir * Vector::new(
                0.7e-6 + 0.1e-6 * (k as f64 * 2.1).sin(),
                2e-9 * (k as f64 * 3.7).cos(),
            )
        })
        .collect();
    let mut out = Vec::new();
    for acceptance in [Acceptance::Ellipse, Acceptance::Circle] {
        let cfg = TrackerConfig {
            acceptance,
            learn_windows: learn.len(),
            rel_radius: 0.0,
            abs_radius_m: 1e-12,
            ..TrackerConfig::default()
        };
        let mut t = Tracker::new(cfg.clone(), Baseline::new(cfg.band_rpm));
        let mut ev = Vec::new();
        for (k, v) in learn.iter().enumerate() {
            t.observe("x", &obs(k as u64, *v), &mut ev);
        }
        // Along the scatter by 0.15 um (inside 4 SD), across it by 0.05 um.
        let along = t.observe("x", &obs(50, dir * Vector::new(0.85e-6, 0.0)), &mut ev);
        let across = t.observe("x", &obs(51, dir * Vector::new(0.7e-6, 0.05e-6)), &mut ev);
        let q = |a: &Assessment| a.deviation.unwrap() / a.radius.unwrap();
        if acceptance == Acceptance::Ellipse {
            for (a, v) in [
                (&along, dir * Vector::new(0.85e-6, 0.0)),
                (&across, dir * Vector::new(0.7e-6, 0.05e-6)),
            ] {
                let want = mahalanobis(&learn, v, cfg.scatter_factor);
                assert!((q(a) - want).abs() <= 1e-9 * want, "{} vs {want}", q(a));
            }
        }
        out.push((q(&along), q(&across)));
    }
    let ((ea, ex), (ca, cx)) = (out[0], out[1]);
    assert!(ea < 1.0 && ex > 3.0, "ellipse: along {ea}, across {ex}");
    assert!(ca < 1.0 && cx < 1.0, "circle: along {ca}, across {cx}");
}

#[test]
fn version_1_baselines_load_as_isotropic_with_their_bands_centred() {
    let text = r#"{"format": "rotorwatch-baseline", "version": 1, "band_rpm": 50.0, "channels": {"x": {"40": {"n": 8, "learned": true, "mean1": [1e-6, 0.0], "mean2": [5e-7, 0.0], "m2": 7e-14}}}}"#;
    let b = Baseline::from_json(text, "old.json", 50.0).unwrap();
    // Band index 40 of 50 rpm (2000-2050 rpm) is the band centred at 2025 rpm.
    let ax = b.channels["x"][&2025].scatter_axes();
    assert_eq!(b.version, baseline::VERSION);
    assert_eq!(
        (
            b.band_of("x", 2049.0),
            b.band_of("x", 2001.0),
            b.band_of("x", 1999.0),
            b.band_of("x", 2051.0)
        ),
        (2025, 2025, 1999, 2051)
    );
    // The RMS distance of 0.1 um splits evenly over the two axes.
    assert!(
        (ax.sd_major - ax.sd_minor).abs() < 1e-15
            && (ax.sd_major - 1e-7 / 2f64.sqrt()).abs() < 1e-12,
        "{ax:?}"
    );
}

/// The reference model of the alarm rule: levels per window from the deviation, M of N raise,
/// latch. Written as plainly as possible.
fn model(devs: &[f64], radius: f64, cfg: &TrackerConfig) -> Vec<Level> {
    let mut level = Level::Normal;
    let mut hist: Vec<Level> = Vec::new();
    let mut calm = 0;
    let mut out = Vec::new();
    for &d in devs {
        // Same units and operations as the tracker, so boundaries round alike.
        let q = d * 1e-6 / radius;
        let r = if q > cfg.danger_factor {
            Level::Danger
        } else if q > 1.0 {
            Level::Alert
        } else {
            Level::Normal
        };
        hist.push(r);
        let last: Vec<Level> = hist.iter().rev().take(cfg.n).cloned().collect();
        let c = |l: Level| last.iter().filter(|&&x| x >= l).count();
        let target = if c(Level::Danger) >= cfg.m {
            Level::Danger
        } else if c(Level::Alert) >= cfg.m {
            Level::Alert
        } else {
            Level::Normal
        };
        calm = if q <= cfg.hysteresis { calm + 1 } else { 0 };
        if target > level {
            level = target;
            calm = 0;
        } else if level >= Level::Alert && !cfg.latch && calm >= cfg.clear_windows {
            level = Level::Normal;
            hist.clear();
        }
        out.push(level);
    }
    out
}

proptest! {
    #[test]
    fn tracker_follows_the_reference_model(devs in prop::collection::vec(0.0f64..4.0, 1..60), m in 1usize..4, extra in 0usize..3, latch: bool, circle: bool) {
        let acceptance = if circle { Acceptance::Circle } else { Acceptance::Ellipse };
        let cfg = TrackerConfig { m, n: m + extra, latch, acceptance, scatter_factor: 0.0, rel_radius: 0.0, abs_radius_m: 1e-6, ..TrackerConfig::default() };
        let mut t = Tracker::new(cfg.clone(), Baseline::new(cfg.band_rpm));
        let mut ev = Vec::new();
        // A baseline at exactly 1 um with no scatter: the radius is abs_radius_m = 1 um.
        for k in 0..cfg.learn_windows {
            t.observe("x", &obs(k as u64, Vector::new(1e-6, 0.0)), &mut ev);
        }
        let want = model(&devs, 1e-6, &cfg);
        for (k, d) in devs.iter().enumerate() {
            let a = t.observe("x", &obs(100 + k as u64, Vector::new(1e-6, d * 1e-6)), &mut ev);
            prop_assert_eq!(a.level, want[k], "window {}", k);
        }
    }
}

fn with_bearing(o: Observation, outer_db: f64) -> Observation {
    use crate::dsp::bearing::{BearingReading, Defect, FamilyReading};
    let families = Defect::ALL
        .iter()
        .map(|&defect| FamilyReading {
            defect,
            score_db: if defect == Defect::OuterRace {
                outer_db
            } else {
                5.0
            },
            lines: vec![],
        })
        .collect();
    Observation {
        bearing: Some(BearingReading {
            band_lo_hz: 1000.0,
            band_hi_hz: 2000.0,
            band_kurtosis: 0.1,
            // A defect strikes: its windows are impulsive.
            kurtosis: if outer_db > 12.0 { 6.0 } else { 3.0 },
            crest: 3.5,
            comb_db: 5.0,
            families,
            ses: vec![],
            ses_df_hz: 0.25,
        }),
        ..o
    }
}

/// The bearing level is learned with the 2X baseline, raised by M of N windows whose outer-race
/// score exceeds its threshold, named, and independent of the 2X level; reset clears it.
#[test]
fn a_rising_outer_race_family_raises_one_bearing_event_and_leaves_the_2x_alone() {
    let cfg = TrackerConfig::default();
    let mut t = Tracker::new(cfg.clone(), Baseline::new(cfg.band_rpm));
    let mut ev = Vec::new();
    for k in 0..cfg.learn_windows {
        let j = 0.01e-6 * ((k as f64) * 1.7).sin();
        t.observe(
            "x",
            &with_bearing(
                obs(k as u64, Vector::new(0.7e-6 + j, 0.1e-6 - j)),
                6.0 + 0.3 * (k % 3) as f64,
            ),
            &mut ev,
        );
    }
    let learned: Vec<_> = ev.iter().filter(|e| e.kind == EventKind::Learned).collect();
    assert_eq!(
        learned.len(),
        1,
        "one learned event carries both baselines: {ev:?}"
    );
    assert!(
        learned[0]
            .message
            .contains("bearing envelope scores learned"),
        "{}",
        learned[0].message
    );
    ev.clear();
    // Inside the threshold (about 6.3 + 6 = 12.3 dB): nothing.
    t.observe(
        "x",
        &with_bearing(obs(20, Vector::new(0.7e-6, 0.1e-6)), 11.0),
        &mut ev,
    );
    assert!(ev.is_empty(), "{ev:?}");
    for k in 21..24 {
        t.observe(
            "x",
            &with_bearing(obs(k, Vector::new(0.7e-6, 0.1e-6)), 17.0),
            &mut ev,
        );
    }
    let bearing: Vec<_> = ev.iter().filter(|e| e.kind == EventKind::Bearing).collect();
    assert_eq!(bearing.len(), 1, "{ev:?}");
    assert_eq!(
        (bearing[0].defect, bearing[0].level, bearing[0].window_seq),
        (
            Some(crate::dsp::bearing::Defect::OuterRace),
            Level::Alert,
            22
        )
    );
    assert!(!bearing[0].evidence.is_empty());
    assert_eq!(
        (t.level("x"), t.bearing_level("x")),
        (Some(Level::Normal), Some(Level::Alert))
    );
    assert!(
        !ev.iter().any(|e| e.kind == EventKind::Raised),
        "a bearing defect is not a 2X change: {ev:?}"
    );
    let cleared = t.reset();
    assert!(
        cleared.iter().any(|e| e.message.contains("bearing")),
        "{cleared:?}"
    );
    assert_eq!(t.bearing_level("x"), Some(Level::Normal));
}

/// A 2X outside the region whose line does not stand above its spectral floor is not judged.
#[test]
fn a_2x_that_is_not_a_line_over_its_floor_is_not_judged() {
    let mut t = learned(TrackerConfig::default());
    let mut ev = Vec::new();
    for k in 0..3 {
        let a = t.observe(
            "x",
            &Observation {
                line_db_2x: 4.0,
                ..obs(100 + k, Vector::new(-0.6e-6, -0.1e-6))
            },
            &mut ev,
        );
        assert!(!a.line_2x);
    }
    assert!(!ev.iter().any(|e| e.kind == EventKind::Raised), "{ev:?}");
    for k in 3..6 {
        t.observe("x", &obs(100 + k, Vector::new(-0.6e-6, -0.1e-6)), &mut ev);
    }
    let raised = ev
        .iter()
        .find(|e| e.kind == EventKind::Raised)
        .expect("a line outside the region raises");
    assert!(
        raised.evidence[0].starts_with("2X line 30.0 dB"),
        "{:?}",
        raised.evidence
    );
}

/// A misalignment-like breathing 2X: 0.7 um mean, swinging +-30 % along one line over five
/// windows, with 1 nm of analysis noise.
fn breathing_2x(k: u64) -> Vector {
    let line = Vector::from_polar(1.0, 0.3);
    let noise = 1e-9 * ((k as f64 * 12.9898).sin() * 43758.5453).fract();
    Vector::new(0.7e-6, 0.1e-6)
        + line * (0.21e-6 * (std::f64::consts::TAU * k as f64 / 5.0).sin())
        + Vector::new(noise, -noise)
}

/// Runs `rule` over 40 healthy breathing windows, then 20 with `step` added; the raises.
fn run_rule(rule: Rule, step: Vector) -> (Vec<Event>, Tracker) {
    let cfg = TrackerConfig {
        rule,
        ..Default::default()
    };
    let mut t = Tracker::new(cfg.clone(), Baseline::new(cfg.band_rpm));
    let mut ev = Vec::new();
    for k in 0..60u64 {
        let v = breathing_2x(k) + if k >= 40 { step } else { Vector::new(0.0, 0.0) };
        t.observe("x", &obs(k, v), &mut ev);
    }
    (ev, t)
}

#[test]
fn the_sequential_rule_predicts_the_breathing_and_finds_a_step_the_window_rule_accepts() {
    // A permanent change of 3 % of the 2X along the breathing line: a tenth of the swing.
    let step = Vector::from_polar(0.021e-6, 0.3);
    let (ev, t) = run_rule(Rule::Sequential, Vector::new(0.0, 0.0));
    assert!(
        ev.iter().all(|e| e.kind != EventKind::Raised),
        "healthy: {ev:?}"
    );
    let learned: Vec<_> = ev
        .iter()
        .filter(|e| e.kind == EventKind::Learned && e.message.contains("sequential model"))
        .collect();
    assert_eq!(learned.len(), 1, "{ev:?}");
    assert!(
        learned[0].message.contains("order 2"),
        "{}",
        learned[0].message
    );
    let m = t.baseline.channels["x"]
        .values()
        .next()
        .unwrap()
        .ar
        .clone()
        .unwrap();
    assert_eq!(m.rows, 14, "16 windows, 2 before the first row");

    let (ev, t) = run_rule(Rule::Sequential, step);
    let raised: Vec<_> = ev.iter().filter(|e| e.kind == EventKind::Raised).collect();
    assert_eq!(raised.len(), 1, "{ev:?}");
    // 8 SDs a window, clipped to 4: 3 a window over the reference, 10 in the fourth.
    assert_eq!(raised[0].window_seq, 43, "{:?}", raised[0]);
    assert_eq!(
        raised[0].level,
        Level::Alert,
        "evidence raises alert, not danger"
    );
    assert!(
        raised[0]
            .message
            .contains("departs from its predicted breathing"),
        "{}",
        raised[0].message
    );
    assert!(
        raised[0]
            .evidence
            .iter()
            .any(|l| l.starts_with("sequential rule: evidence")),
        "{:?}",
        raised[0].evidence
    );
    assert_eq!(t.level("x"), Some(Level::Alert));

    // The window rule accepts the whole swing, and the step with it.
    let (ev, _) = run_rule(Rule::Window, step);
    assert!(ev.iter().all(|e| e.kind != EventKind::Raised), "{ev:?}");
    // Both: the sequential rule's raise, the window rule's reading beside it.
    let (ev, _) = run_rule(Rule::Both, step);
    let raised: Vec<_> = ev.iter().filter(|e| e.kind == EventKind::Raised).collect();
    assert_eq!(raised.len(), 1);
    assert!(
        raised[0]
            .evidence
            .iter()
            .any(|l| l.starts_with("window rule:") && l.ends_with("(not reached)")),
        "{:?}",
        raised[0].evidence
    );
}

#[test]
fn the_sequential_model_is_saved_with_the_baseline_and_judges_after_a_reload() {
    let (_, t) = run_rule(Rule::Sequential, Vector::new(0.0, 0.0));
    let text = t.baseline.to_json();
    let b = Baseline::from_json(&text, "b.json", 50.0).unwrap();
    assert_eq!(b, t.baseline);
    let cfg = TrackerConfig {
        rule: Rule::Sequential,
        ..Default::default()
    };
    let mut t2 = Tracker::new(cfg, b);
    let mut ev = Vec::new();
    // A restart: the first windows refill the prediction, then the step is found.
    let mut stats = vec![];
    for k in 100..115u64 {
        let a = t2.observe(
            "x",
            &obs(k, breathing_2x(k) + Vector::from_polar(0.021e-6, 0.3)),
            &mut ev,
        );
        stats.push(a.seq_statistic);
    }
    assert!(
        stats[0].is_none() && stats[1].is_none() && stats[2].is_some(),
        "{stats:?}"
    );
    assert!(ev.iter().any(|e| e.kind == EventKind::Raised), "{ev:?}");
}

#[test]
fn a_baseline_without_a_sequential_model_learns_one_after_its_window_baseline() {
    let (_, t) = run_rule(Rule::Window, Vector::new(0.0, 0.0));
    assert!(t.baseline.channels["x"]
        .values()
        .all(|s| s.ar.is_none() && s.seq.is_empty()));
    let cfg = TrackerConfig {
        rule: Rule::Sequential,
        ..Default::default()
    };
    let mut t2 = Tracker::new(cfg, t.baseline.clone());
    let mut ev = Vec::new();
    for k in 100..116u64 {
        t2.observe("x", &obs(k, breathing_2x(k)), &mut ev);
    }
    assert!(
        ev.iter()
            .any(|e| e.kind == EventKind::Learned && e.message.contains("sequential model")),
        "{ev:?}"
    );
}

#[test]
fn the_sequential_rule_needs_enough_learning_windows_for_its_order() {
    let cfg = TrackerConfig {
        rule: Rule::Sequential,
        seq_learn_windows: 9,
        seq_max_order: 3,
        ..Default::default()
    };
    let e = cfg.validate().unwrap_err();
    assert_eq!(e.key, "tracker.seq_learn_windows");
    assert!(TrackerConfig {
        rule: Rule::Window,
        ..cfg
    }
    .validate()
    .is_ok());
}

/// Two channels learned from windows with a little scatter in every order; then `changed`
/// gives each later window's (x, y) observation.
fn two_channel_run(changed: impl Fn(u64, &str) -> Observation) -> (Tracker, Vec<Event>) {
    let cfg = TrackerConfig::default();
    let mut t = Tracker::new(cfg.clone(), Baseline::new(cfg.band_rpm));
    let mut ev = Vec::new();
    for k in 0..cfg.learn_windows as u64 {
        let j = 0.01 * ((k as f64) * 1.7).sin();
        for (ch, turn) in [("x", Vector::new(1.0, 0.0)), ("y", Vector::new(0.0, 1.0))] {
            let o = Observation {
                v1: turn * Vector::new(3e-6 * (1.0 + j), 0.0),
                v2: turn * Vector::new(0.7e-6 * (1.0 + j), 0.1e-6),
                v3: turn * Vector::new(0.2e-6 * (1.0 - j), -0.05e-6),
                ..obs(k, Vector::new(0.0, 0.0))
            };
            t.observe(ch, &o, &mut ev);
        }
    }
    ev.clear();
    for k in 20..24 {
        let mut window = Vec::new();
        for ch in ["x", "y"] {
            t.observe(ch, &changed(k, ch), &mut window);
        }
        t.attribute(&mut window);
        ev.extend(window);
    }
    (t, ev)
}

#[test]
fn a_1x_change_alone_raises_the_1x_rule_and_ranks_unbalance_first() {
    let (t, ev) = two_channel_run(|k, ch| {
        let turn = if ch == "x" {
            Vector::new(1.0, 0.0)
        } else {
            Vector::new(0.0, 1.0)
        };
        // A balance weight moved: the 1X 40 % larger at 60 deg; the 2X and 3X as learned.
        Observation {
            v1: turn
                * Vector::new(3e-6, 0.0)
                * (Vector::new(1.0, 0.0) + Vector::from_polar(0.4, 60f64.to_radians())),
            v2: turn * Vector::new(0.7e-6, 0.1e-6),
            v3: turn * Vector::new(0.2e-6, -0.05e-6),
            ..obs(k, Vector::new(0.0, 0.0))
        }
    });
    let raised: Vec<_> = ev.iter().filter(|e| e.kind == EventKind::Raised).collect();
    assert_eq!(
        raised.len(),
        2,
        "both channels, at the second changed window: {ev:?}"
    );
    assert!(
        raised
            .iter()
            .all(|e| e.window_seq == 21 && e.level == Level::Alert && e.message.contains(": 1X ")),
        "{raised:?}"
    );
    assert_eq!(
        raised[0].cause[0].cause,
        cause::Cause::Unbalance,
        "{:?}",
        raised[0].cause
    );
    assert!(
        raised[0].message.contains("likely cause: unbalance")
            && raised[0].evidence.iter().any(|l| l.starts_with("1X rule:")),
        "{raised:?}"
    );
    assert_eq!(
        t.level("x"),
        Some(Level::Alert),
        "the 1X rule raises alert, never danger"
    );
}

#[test]
fn a_2x_change_at_its_own_phase_ranks_crack_and_the_2x_scaled_ranks_misalignment() {
    let run = |own: bool| {
        two_channel_run(move |k, ch| {
            let turn = if ch == "x" {
                Vector::new(1.0, 0.0)
            } else {
                Vector::new(0.0, 1.0)
            };
            let b2 = turn * Vector::new(0.7e-6, 0.1e-6);
            let b3 = turn * Vector::new(0.2e-6, -0.05e-6);
            let (v2, v3) = if own {
                (
                    b2 + turn * Vector::new(0.0, 0.3e-6),
                    b3 + turn * Vector::new(0.05e-6, 0.05e-6),
                )
            } else {
                (b2 * 1.6, b3 * 1.6)
            };
            Observation {
                v1: turn * Vector::new(3e-6, 0.0),
                v2,
                v3,
                ..obs(k, v2)
            }
        })
        .1
    };
    for (own, want) in [
        (true, cause::Cause::Crack),
        (false, cause::Cause::Misalignment),
    ] {
        let ev = run(own);
        let raised: Vec<_> = ev.iter().filter(|e| e.kind == EventKind::Raised).collect();
        assert!(!raised.is_empty(), "{ev:?}");
        for e in raised {
            assert_eq!(e.cause[0].cause, want, "{:?}", e.cause);
            assert!((e.cause.iter().map(|c| c.share).sum::<f64>() - 1.0).abs() < 1e-9);
        }
    }
}
