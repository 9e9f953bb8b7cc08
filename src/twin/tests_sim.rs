//! Simulator physics, convergence and the orbit's inner loop.

use super::scenario::Scenario;
use super::sim::Simulator;
use crate::dsp::orders::fft_orders;

/// 1X and 2X amplitude (m) of disk-2 x and y over `seconds` of output.
pub fn orders_of(sc: &Scenario, seconds: f64) -> [[f64; 2]; 2] {
    let mut sim = Simulator::new(sc).unwrap();
    let n = (seconds * sc.rate_hz) as usize;
    let (mut x, mut y) = (Vec::with_capacity(n), Vec::with_capacity(n));
    for _ in 0..n {
        let (v, _) = sim.next_sample();
        x.push(v[0]);
        y.push(v[1]);
    }
    let f = sc.rpm_at(0.0) / 60.0;
    let ox = fft_orders(&x, sc.rate_hz, f, 2);
    let oy = fft_orders(&y, sc.rate_hz, f, 2);
    [
        [ox[0].amplitude, ox[1].amplitude],
        [oy[0].amplitude, oy[1].amplitude],
    ]
}

pub fn quiet(rpm: f64, depth: f64) -> Scenario {
    let mut sc = Scenario::default();
    sc.speed.rpm = rpm;
    sc.crack.depth_ratio = depth;
    sc.interference.enabled = false;
    sc
}

fn record(sc: &Scenario, seconds: f64) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let mut sim = Simulator::new(sc).unwrap();
    let n = (seconds * sc.rate_hz) as usize;
    let (mut x, mut y, mut a) = (
        Vec::with_capacity(n),
        Vec::with_capacity(n),
        Vec::with_capacity(n),
    );
    for _ in 0..n {
        let (v, _) = sim.next_sample();
        x.push(v[0]);
        y.push(v[1]);
        a.push(v[2]);
    }
    (x, y, a)
}

#[test]
fn two_x_grows_with_depth_without_misalignment() {
    for rpm in [1000.0, 2000.0, 3000.0] {
        let o: Vec<_> = [0.0, 0.2, 0.4]
            .iter()
            .map(|&d| orders_of(&quiet(rpm, d), 2.0))
            .collect();
        for axis in 0..2 {
            let (h, c20, c40) = (o[0][axis][1], o[1][axis][1], o[2][axis][1]);
            assert!(
                c40 > 1.5 * c20 && c20 > 10.0 * h,
                "{rpm} rpm axis {axis}: 2X healthy {h:e}, 20 % {c20:e}, 40 % {c40:e}"
            );
        }
        // A 40 % crack gives a 2X of the order of a micrometre.
        let c40 = o[2][1][1];
        assert!(
            (0.1e-6..5e-6).contains(&c40),
            "{rpm} rpm: 40 % 2X {c40:e} m"
        );
    }
}

fn half_critical_rpm() -> f64 {
    let r = crate::twin::rotor::Rotor::new(&Scenario::default().twin).unwrap();
    let c = crate::twin::modal::critical_speeds(&r, 1, 12000.0).unwrap();
    c.iter()
        .find(|c| c.whirl == crate::twin::modal::Whirl::Forward)
        .unwrap()
        .rpm
        / 2.0
}

#[test]
fn two_x_peaks_near_half_the_first_critical_in_a_run_up() {
    let half = half_critical_rpm();
    let mut sc = quiet(0.0, 0.4);
    let (r0, r1, secs) = (0.6 * half, 1.4 * half, 40.0);
    sc.speed.points = vec![[0.0, r0], [secs, r1]];
    sc.duration_s = secs;
    let (x, y, _) = record(&sc, secs);
    let win = 2048;
    let (mut best, mut best_rpm) = (0.0, 0.0);
    for k in 0..x.len() / win {
        let t_mid = (k as f64 + 0.5) * win as f64 / sc.rate_hz;
        let rpm = sc.rpm_at(t_mid);
        let seg = k * win..(k + 1) * win;
        let ax = fft_orders(&x[seg.clone()], sc.rate_hz, rpm / 60.0, 2)[1].amplitude;
        let ay = fft_orders(&y[seg], sc.rate_hz, rpm / 60.0, 2)[1].amplitude;
        if ax + ay > best {
            best = ax + ay;
            best_rpm = rpm;
        }
    }
    assert!(
        (best_rpm / half - 1.0).abs() < 0.06,
        "2X peaks at {best_rpm:.0} rpm, half critical {half:.0} rpm"
    );
}

fn has_inner_loop(x: &[f64], y: &[f64]) -> bool {
    super::orbit::turning_number(x, y).abs() >= 2
}

#[test]
fn orbit_of_a_40pct_crack_near_half_critical_has_an_inner_loop() {
    let rpm = half_critical_rpm();
    let rev = (8192.0 * 60.0 / rpm).round() as usize;
    for (depth, expect) in [(0.4, true), (0.0, false)] {
        let (x, y, _) = record(&quiet(rpm, depth), 1.0);
        let (x, y) = (&x[x.len() - rev - 2..], &y[y.len() - rev - 2..]);
        assert_eq!(
            has_inner_loop(x, y),
            expect,
            "depth {depth} at {rpm:.0} rpm"
        );
    }
}

#[test]
fn healthy_rotor_with_misalignment_shows_2x_3x_4x() {
    let mut sc = Scenario::default();
    sc.speed.rpm = 2000.0;
    let (x, _, _) = record(&sc, 4.0);
    let o = fft_orders(&x, sc.rate_hz, 2000.0 / 60.0, 4);
    let ratio = o[1].amplitude / o[0].amplitude;
    assert!((0.15..0.4).contains(&ratio), "2X/1X {ratio}");
    // Each harmonic stands well above the noise around it (at 2.5X, 3.5X).
    let floor = fft_orders(&x, sc.rate_hz, 2000.0 / 60.0 / 2.0, 9);
    let noise = (floor[4].amplitude + floor[6].amplitude) / 2.0;
    for k in 1..4 {
        assert!(
            o[k].amplitude > 5.0 * noise,
            "{}X {:e} vs floor {noise:e}",
            k + 1,
            o[k].amplitude
        );
    }
}

#[test]
fn halving_the_time_step_changes_1x_and_2x_by_less_than_half_a_percent() {
    let a = orders_of(&quiet(2000.0, 0.4), 2.0);
    let mut sc = quiet(2000.0, 0.4);
    sc.substeps = 2;
    let b = orders_of(&sc, 2.0);
    for axis in 0..2 {
        for k in 0..2 {
            let e = (a[axis][k] / b[axis][k] - 1.0).abs();
            assert!(
                e < 0.005,
                "axis {axis} order {}: {:e} vs {:e} ({:.3} %)",
                k + 1,
                a[axis][k],
                b[axis][k],
                e * 100.0
            );
        }
    }
}

#[test]
fn bearing_defect_shows_in_acceleration_and_is_faint_in_displacement() {
    let band = |v: &[f64]| {
        // Energy in 800-1500 Hz, by the DTFT on a coarse grid.
        let w = crate::dsp::orders::WindowedSignal::new(v, 8192.0);
        (0..70)
            .map(|k| w.phasor(800.0 + 10.0 * k as f64).norm_sqr())
            .sum::<f64>()
            .sqrt()
    };
    let mut on = quiet(2000.0, 0.0);
    on.interference.enabled = true;
    on.interference.misalignment.enabled = false;
    on.interference.foundation.enabled = false;
    on.interference.noise.enabled = false;
    let mut off = on.clone();
    off.interference.bearing_defect.enabled = false;
    let (x_on, _, a_on) = record(&on, 1.0);
    let (x_off, _, a_off) = record(&off, 1.0);
    assert!(
        band(&a_on) > 20.0 * band(&a_off),
        "accel band {} vs {}",
        band(&a_on),
        band(&a_off)
    );
    let one_x = fft_orders(&x_on, 8192.0, 2000.0 / 60.0, 1)[0].amplitude;
    let rms_diff = (x_on
        .iter()
        .zip(&x_off)
        .map(|(a, b)| (a - b).powi(2))
        .sum::<f64>()
        / x_on.len() as f64)
        .sqrt();
    assert!(
        rms_diff < 0.05 * one_x,
        "defect in displacement {rms_diff:e} vs 1X {one_x:e}"
    );
}

#[test]
fn impacts_arrive_as_poisson_pulses_and_leave_the_rest_as_it_was() {
    // No run-in, so that the first impact falls inside the recorded samples.
    let off = Scenario {
        duration_s: 4.0,
        run_in_s: 0.0,
        ..Default::default()
    };
    let mut on = off.clone();
    on.interference.impacts.enabled = true;
    on.interference.impacts.rate_hz = 2.0;
    let (x_off, y_off, _) = record(&off, 4.0);
    let (x_on, y_on, _) = record(&on, 4.0);
    // Impacts have their own random stream: until the first one the samples are identical.
    let first = x_on
        .iter()
        .zip(&x_off)
        .position(|(a, b)| a != b)
        .expect("an impact in 4 s at 2 per second");
    assert!(first > 0);
    assert_eq!(x_on[..first], x_off[..first]);
    assert_eq!(y_on[..first], y_off[..first]);
    // Count the impacts as the onsets of large excursions of the difference (each 2 ms pulse of
    // 50 N moves disk 2 by tens of um; the rings decay within about 0.2 s at the default damping).
    let d: Vec<f64> = x_on
        .iter()
        .zip(&x_off)
        .zip(y_on.iter().zip(&y_off))
        .map(|((a, b), (c, e))| ((a - b).powi(2) + (c - e).powi(2)).sqrt())
        .collect();
    let peak = d.iter().copied().fold(0.0, f64::max);
    assert!(peak > 5e-6, "impact response {peak:e} m");
    // A sensible count for 4 s at 2 per second (Poisson: 8 +- 2.8).
    let mut onsets = 0;
    let mut quiet_for = usize::MAX;
    for &v in &d {
        if v > 0.3 * peak && quiet_for > 200 {
            onsets += 1;
        }
        quiet_for = if v > 0.3 * peak {
            0
        } else {
            quiet_for.saturating_add(1)
        };
    }
    assert!((2..=16).contains(&onsets), "{onsets} impact onsets in 4 s");
    // Same seed, same impacts.
    assert_eq!(record(&on, 4.0).0, x_on);
    let mut bad = on.clone();
    bad.interference.impacts.pulse_ms = 0.0;
    assert_eq!(
        bad.validate().unwrap_err().key,
        "interference.impacts.pulse_ms"
    );
}

#[test]
fn mayes_breathing_and_open_crack_also_give_2x() {
    let h = orders_of(&quiet(2000.0, 0.0), 1.0)[1][1];
    for b in [
        super::scenario::Breathing::Mayes,
        super::scenario::Breathing::Open,
    ] {
        let mut sc = quiet(2000.0, 0.4);
        sc.crack.breathing = b;
        let o = orders_of(&sc, 1.0);
        // An always-open crack is an asymmetric shaft: 2X from gravity too, but no breathing.
        assert!(
            o[1][1] > 10.0 * h,
            "{b:?}: 2X {:e} vs healthy {h:e}",
            o[1][1]
        );
    }
}

#[test]
fn same_seed_same_samples_other_seed_other_noise() {
    let mut sc = Scenario {
        duration_s: 0.25,
        run_in_s: 0.1,
        ..Default::default()
    };
    let a = record(&sc, 0.2);
    let b = record(&sc, 0.2);
    assert_eq!(a, b);
    sc.seed = 2;
    let c = record(&sc, 0.2);
    assert_ne!(a.0, c.0);
}

/// 1X and 2X amplitude of disk-2 x over the output's first and last `each` seconds of `total`.
fn orders_early_and_late(sc: &Scenario, total: f64, each: f64) -> [[f64; 2]; 2] {
    let (x, _, _) = record(sc, total);
    let n = (each * sc.rate_hz) as usize;
    let f = sc.rpm_at(0.0) / 60.0;
    [&x[..n], &x[x.len() - n..]].map(|part| {
        let o = fft_orders(part, sc.rate_hz, f, 2);
        [o[0].amplitude, o[1].amplitude]
    })
}

#[test]
fn an_unbalance_change_moves_1x_and_leaves_2x_and_a_growing_misalignment_moves_2x_and_leaves_1x() {
    // Misalignment on alone, steady in amplitude, so only the scenario's change moves the orders.
    let base = || {
        let mut sc = Scenario::default();
        sc.speed.rpm = 2000.0;
        let i = &mut sc.interference;
        i.bearing_defect.enabled = false;
        i.foundation.enabled = false;
        i.noise.enabled = false;
        i.misalignment.fluctuation_depth = 0.0;
        sc
    };
    // The same mass again, 90 degrees on: 1X rises by about sqrt(2).
    let mut sc = base();
    sc.unbalance_change.growth = vec![[1.0, 0.0], [1.2, sc.twin.unbalance.mass_kg]];
    sc.unbalance_change.phase_deg = 90.0;
    let [early, late] = orders_early_and_late(&sc, 4.0, 1.0);
    let (r1, r2) = (late[0] / early[0], late[1] / early[1]);
    assert!(
        (1.3..1.5).contains(&r1) && (r2 - 1.0).abs() < 0.02,
        "unbalance change: 1X x{r1:.3}, 2X x{r2:.3}"
    );
    // The coupling misalignment doubling: 2X about doubles, 1X stays.
    let mut sc = base();
    sc.interference.misalignment.growth = vec![[1.0, 1.0], [1.2, 2.0]];
    let [early, late] = orders_early_and_late(&sc, 4.0, 1.0);
    let (r1, r2) = (late[0] / early[0], late[1] / early[1]);
    assert!(
        (r1 - 1.0).abs() < 0.02 && (1.8..2.2).contains(&r2),
        "misalignment growth: 1X x{r1:.3}, 2X x{r2:.3}"
    );
}
