//! Order tracking per revolution, for run-ups and coast-downs: the 1X, 2X and 3X vectors of
//! every whole shaft revolution between consecutive keyphasor marks, and the speed bins that
//! collect them into a transient's Bode and polar data.
//!
//! A revolution's vectors are a DFT over exactly that revolution, at the shaft angle the
//! keyphasor gives (`theta` rises by 2 pi from one mark to the next): each order sits on a bin
//! however fast the speed changes from one revolution to the next, which a fixed-length window
//! cannot offer during a run-up. Convention as in the steady analysis: `x = |v| cos(k theta +
//! arg v)`, amplitude 0-pk in the channel's units, `theta` the shaft angle from the mark.
//!
//! Without a keyphasor, [`marks_from_speed`] integrates a speed signal to marks of the right
//! spacing but arbitrary origin, and [`revolutions_locked_to_1x`] reads the revolutions between
//! them moved to the signal's own 1X, phases against each revolution's 1X.

use std::f64::consts::TAU;

use rustfft::num_complex::Complex;

/// Orders tracked: 1X, 2X, 3X.
pub const ORDERS: usize = 3;

pub type Phasor = Complex<f64>;

/// One revolution's order vectors.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Revolution {
    /// Middle of the revolution, s from the first sample of the data it was read from.
    pub t_s: f64,
    /// Speed over the revolution, rpm.
    pub rpm: f64,
    /// 1X..3X.
    pub v: [Phasor; ORDERS],
}

/// The revolutions of `x` (sampled at `rate_hz`) between consecutive `marks`, which are the
/// keyphasor positions in samples from `x[0]` (fractional, ascending). Revolutions not wholly
/// inside `x` are skipped. Appends to `out`.
///
/// The shaft angle inside a revolution is the quadratic through it and its neighbouring mark
/// (the speed changing linearly over two revolutions), and each order's Fourier integral over
/// exactly 2 pi of it is taken by the trapezoidal rule with the ends interpolated: spectrally
/// accurate for a periodic signal, so neither a fractional revolution length nor a run-up
/// leaks one order into another.
pub fn revolutions(x: &[f64], rate_hz: f64, marks: &[f64], out: &mut Vec<Revolution>) {
    revolutions_with(x, rate_hz, marks, &mut Vec::new(), out);
}

/// The buffers of the per-revolution analysis, reused across windows by a worker.
#[derive(Debug, Default)]
pub struct RevolutionScratch {
    nodes: Vec<(f64, f64)>,
    marks: Vec<f64>,
    moved: Vec<f64>,
    revs: Vec<Revolution>,
    phase: Vec<f64>,
    smooth: Vec<f64>,
    /// Marks (samples from the window's start) a caller converts into.
    pub input: Vec<f64>,
}

/// [`revolutions`] with the integration nodes' buffer `nodes`.
fn revolutions_with(
    x: &[f64],
    rate_hz: f64,
    marks: &[f64],
    nodes: &mut Vec<(f64, f64)>,
    out: &mut Vec<Revolution>,
) {
    if x.len() < 2 {
        return;
    }
    let last = (x.len() - 1) as f64;
    let at = |s: f64| {
        let i = (s.floor() as usize).min(x.len() - 2);
        let f = s - i as f64;
        x[i] * (1.0 - f) + x[i + 1] * f
    };
    for k in 0..marks.len().saturating_sub(1) {
        let (a, b) = (marks[k], marks[k + 1]);
        if !(a >= 0.0 && b - a >= 8.0 && b <= last) {
            continue;
        }
        // Three marks 2 pi apart: this revolution's and a neighbour's (the next, else the one
        // before), when it is a plausible revolution (within 20 % of this one's length).
        let near = |m: f64| {
            ((m - a).abs() / (b - a) - 1.0).abs() < 0.2
                || ((m - b).abs() / (b - a) - 1.0).abs() < 0.2
        };
        let third = marks
            .get(k + 2)
            .copied()
            .filter(|&c| near(c))
            .map(|c| (c, 2.0))
            .or_else(|| {
                k.checked_sub(1)
                    .map(|j| marks[j])
                    .filter(|&c| near(c))
                    .map(|c| (c, -1.0))
            });
        let theta = |s: f64| match third {
            // Lagrange quadratic through (a, 0), (b, 2 pi), (c, r 2 pi).
            Some((c, r)) => {
                TAU * ((s - a) * (s - c) / ((b - a) * (b - c))
                    + r * (s - a) * (s - b) / ((c - a) * (c - b)))
            }
            None => TAU * (s - a) / (b - a),
        };
        nodes.clear();
        nodes.push((0.0, at(a)));
        let first = a.floor() as usize + 1;
        for i in first..=(b.ceil() as usize - 1) {
            if (i as f64) < b {
                nodes.push((theta(i as f64), x[i]));
            }
        }
        nodes.push((TAU, at(b)));
        let integral = |m: f64| {
            let f = |&(th, v): &(f64, f64)| Phasor::from_polar(v, -m * th);
            nodes
                .windows(2)
                .map(|w| (f(&w[0]) + f(&w[1])) * (0.5 * (w[1].0 - w[0].0)))
                .sum::<Phasor>()
        };
        // The mean (m = 0) leaves the orders untouched over a whole period: no need to remove it.
        let mut v = [Phasor::new(0.0, 0.0); ORDERS];
        for (k, vk) in v.iter_mut().enumerate() {
            *vk = integral((k + 1) as f64) / std::f64::consts::PI;
        }
        out.push(Revolution {
            t_s: 0.5 * (a + b) / rate_hz,
            rpm: 60.0 * rate_hz / (b - a),
            v,
        });
    }
}

impl Revolution {
    /// This revolution with its phases against its own 1X instead of the mark: order k turned
    /// by -k arg(1X), so the 1X lies on the real axis and the 2X's phase is the one a keyphasor
    /// would give less twice the 1X's. What a transient reads without a keyphasor.
    pub fn against_1x(mut self) -> Self {
        let n = self.v[0].norm();
        if n > 0.0 {
            let u = self.v[0].conj() / n;
            let mut turn = Phasor::new(1.0, 0.0);
            for v in &mut self.v {
                turn *= u;
                *v *= turn;
            }
        }
        self
    }
}

/// The revolutions of `x` between marks derived from the speed ([`marks_from_speed`], in
/// samples from `x[0]`), locked to the signal's own 1X: a first pass reads each revolution's
/// 1X phase against the derived marks, every mark moves to where the (unwrapped, smoothed over
/// 5 revolutions) 1X phase is zero, and a second pass reads the revolutions between the moved
/// marks, phases against each one's 1X ([`Revolution::against_1x`]). Why: without a keyphasor
/// the derived marks' origin is wherever a window starts, and what is not synchronous with the
/// shaft (the free vibration while a run-up passes a critical, hundreds of um there) leaks into
/// each order by an amount that depends on where a revolution starts; locked to the 1X, the
/// revolutions start at the same phase of the rotor's response whenever the speed repeats, so
/// two run-ups read the same. Appends to `out`.
pub fn revolutions_locked_to_1x(x: &[f64], rate_hz: f64, marks: &[f64], out: &mut Vec<Revolution>) {
    revolutions_locked_to_1x_with(x, rate_hz, marks, &mut RevolutionScratch::default(), out);
}

/// [`revolutions`] (`locked` false) or [`revolutions_locked_to_1x`] with the buffers of `s`:
/// nothing allocated once they have grown. Appends to `out`.
pub fn revolutions_into(
    x: &[f64],
    rate_hz: f64,
    marks: &[f64],
    locked: bool,
    s: &mut RevolutionScratch,
    out: &mut Vec<Revolution>,
) {
    if locked {
        revolutions_locked_to_1x_with(x, rate_hz, marks, s, out);
    } else {
        revolutions_with(x, rate_hz, marks, &mut s.nodes, out);
    }
}

fn revolutions_locked_to_1x_with(
    x: &[f64],
    rate_hz: f64,
    marks: &[f64],
    s: &mut RevolutionScratch,
    out: &mut Vec<Revolution>,
) {
    s.marks.clear();
    s.marks.extend_from_slice(marks);
    // Twice: the first move takes out the origin, the second what the first phase reading
    // still had of where its revolutions started.
    for _ in 0..2 {
        s.revs.clear();
        revolutions_with(x, rate_hz, &s.marks, &mut s.nodes, &mut s.revs);
        if s.revs.len() < 2 {
            break;
        }
        moved_to_1x(s, rate_hz);
        std::mem::swap(&mut s.marks, &mut s.moved);
    }
    s.revs.clear();
    revolutions_with(x, rate_hz, &s.marks, &mut s.nodes, &mut s.revs);
    out.extend(s.revs.iter().map(|&r| r.against_1x()));
}

/// `s.marks` (samples) each moved to where the 1X of `s.revs` (read between them) has phase
/// zero, into `s.moved`.
fn moved_to_1x(s: &mut RevolutionScratch, rate_hz: f64) {
    let RevolutionScratch {
        marks,
        moved,
        revs,
        phase,
        smooth,
        ..
    } = s;
    // Each revolution's 1X phase, unwrapped, then a 5-revolution running mean.
    phase.clear();
    phase.extend(revs.iter().map(|r| r.v[0].arg()));
    for k in 1..phase.len() {
        let d = phase[k] - phase[k - 1];
        phase[k] -= TAU * (d / TAU).round();
    }
    smooth.clear();
    smooth.extend((0..phase.len()).map(|k| {
        let (a, b) = (k.saturating_sub(2), (k + 3).min(phase.len()));
        phase[a..b].iter().sum::<f64>() / (b - a) as f64
    }));
    // x1 = A cos(theta + phi): the 1X phase is zero at theta = -phi, i.e. phi / 2 pi of a
    // revolution before the mark; each mark moves by its nearest revolution's phase. A
    // revolution's middle, in samples, is t_s * rate_hz.
    let mid = |k: usize| revs[k].t_s * rate_hz;
    moved.clear();
    moved.extend(marks.iter().filter_map(|&m| {
        let k = revs
            .partition_point(|r| r.t_s * rate_hz < m)
            .min(revs.len() - 1);
        let k = if k > 0 && (mid(k - 1) - m).abs() < (mid(k) - m).abs() {
            k - 1
        } else {
            k
        };
        let len = 60.0 * rate_hz / revs[k].rpm;
        ((mid(k) - m).abs() <= len).then(|| m - smooth[k] / TAU * len)
    }));
}

/// Once-per-revolution marks derived from a speed signal when there is no keyphasor: `knots`
/// are (time s, rpm) at ascending times (frame centres), the speed linear between them and
/// beyond the ends; the shaft angle is its integral from `t0_s` (angle 0 there), and a mark is
/// at `t0_s` and every whole revolution after it up to `t1_s`. Their origin is arbitrary, so phases
/// against them mean nothing (take [`Revolution::against_1x`]); their spacing is the
/// revolutions' true length, which is what the per-revolution integral needs. Empty when a
/// knot's speed is not positive or above [`crate::units::MAX_SPEED_RPM`] (the marks stay
/// bounded by the window's length whatever a source reports).
pub fn marks_from_speed(knots: &[(f64, f64)], t0_s: f64, t1_s: f64) -> Vec<f64> {
    let mut out = Vec::new();
    if knots.is_empty()
        || knots
            .iter()
            .any(|k| !(k.1 > 0.0 && k.1 <= crate::units::MAX_SPEED_RPM && k.0.is_finite()))
        || t1_s <= t0_s
    {
        return out;
    }
    // Piecewise-linear speed in rev/s over [t0, t1], extended linearly beyond the end knots
    // (half a frame: a run-up keeps its slope there), held with a single knot.
    let hz = |t: f64| {
        let n = knots.len();
        let i = knots.partition_point(|k| k.0 <= t).clamp(1, n.max(2) - 1);
        let r = if n == 1 {
            knots[0].1
        } else {
            let (a, b) = (knots[i - 1], knots[i]);
            (a.1 + (b.1 - a.1) * (t - a.0) / (b.0 - a.0)).max(0.5 * a.1.min(b.1))
        };
        r / 60.0
    };
    out.push(t0_s);
    let mut ts: Vec<f64> = vec![t0_s];
    ts.extend(knots.iter().map(|k| k.0).filter(|&t| t > t0_s && t < t1_s));
    ts.push(t1_s);
    let mut revs = 0.0;
    let mut next = 1.0;
    for w in ts.windows(2) {
        let (a, b) = (w[0], w[1]);
        let (fa, fb) = (hz(a), hz(b));
        let slope = (fb - fa) / (b - a);
        let seg = 0.5 * (fa + fb) * (b - a);
        // Solve revs + fa s + slope s^2 / 2 = next for s in [0, b - a].
        while revs + seg >= next {
            let need = next - revs;
            let s = if slope.abs() < 1e-12 {
                need / fa
            } else {
                (-fa + (fa * fa + 2.0 * slope * need).max(0.0).sqrt()) / slope
            };
            out.push(a + s.clamp(0.0, b - a));
            next += 1.0;
        }
        revs += seg;
    }
    out
}

/// The speed's rate of change over marks `marks_s` (s), rpm/s: the least-squares slope of each
/// revolution's speed against its middle time. None with fewer than three revolutions.
pub fn speed_slope(marks_s: &[f64]) -> Option<f64> {
    let pts: Vec<(f64, f64)> = marks_s
        .windows(2)
        .filter(|w| w[1] > w[0])
        .map(|w| (0.5 * (w[0] + w[1]), 60.0 / (w[1] - w[0])))
        .collect();
    if pts.len() < 3 {
        return None;
    }
    let n = pts.len() as f64;
    let (mt, mr) = (
        pts.iter().map(|p| p.0).sum::<f64>() / n,
        pts.iter().map(|p| p.1).sum::<f64>() / n,
    );
    let sxx: f64 = pts.iter().map(|p| (p.0 - mt).powi(2)).sum();
    let sxy: f64 = pts.iter().map(|p| (p.0 - mt) * (p.1 - mr)).sum();
    (sxx > 0.0).then(|| sxy / sxx)
}

/// One speed bin of a transient: the revolutions whose speed rounds to `key x width`.
#[derive(Debug, Clone, PartialEq)]
pub struct SpeedBin {
    pub key: i64,
    pub revolutions: usize,
    sum: [Phasor; ORDERS],
    /// Sum of |2X|^2 (for the scatter about the mean).
    sq2: f64,
}

impl SpeedBin {
    pub fn new(key: i64) -> Self {
        Self {
            key,
            revolutions: 0,
            sum: [Phasor::new(0.0, 0.0); ORDERS],
            sq2: 0.0,
        }
    }
    pub fn add(&mut self, r: &Revolution) {
        self.revolutions += 1;
        for (s, v) in self.sum.iter_mut().zip(r.v) {
            *s += v;
        }
        self.sq2 += r.v[1].norm_sqr();
    }
    /// Turns the bin's sums to phases against its mean 1X (see [`Revolution::against_1x`]):
    /// for a transient whose keyphasor went missing part-way, so its bins stay comparable.
    pub fn against_1x(&mut self) {
        let m = self.mean(0);
        if m.norm() > 0.0 {
            let u = m.conj() / m.norm();
            let mut turn = Phasor::new(1.0, 0.0);
            for s in &mut self.sum {
                turn *= u;
                *s *= turn;
            }
        }
    }
    /// Mean vector of order `k` (0 = 1X).
    pub fn mean(&self, k: usize) -> Phasor {
        self.sum[k] / self.revolutions.max(1) as f64
    }
    /// RMS distance of the revolutions' 2X vectors from their mean.
    pub fn scatter_2x(&self) -> f64 {
        if self.revolutions < 2 {
            return 0.0;
        }
        let n = self.revolutions as f64;
        ((self.sq2 - n * self.mean(1).norm_sqr()).max(0.0) / (n - 1.0)).sqrt()
    }
}

/// Speed bins keyed by `round(rpm / width)`.
#[derive(Debug, Clone, PartialEq)]
pub struct SpeedBins {
    pub width_rpm: f64,
    pub bins: std::collections::BTreeMap<i64, SpeedBin>,
}

impl SpeedBins {
    pub fn new(width_rpm: f64) -> Self {
        Self {
            width_rpm,
            bins: Default::default(),
        }
    }
    pub fn key(&self, rpm: f64) -> i64 {
        (rpm / self.width_rpm).round() as i64
    }
    pub fn add(&mut self, r: &Revolution) {
        let k = self.key(r.rpm);
        self.bins
            .entry(k)
            .or_insert_with(|| SpeedBin::new(k))
            .add(r);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A linear run-up: shaft angle theta(t) = 2 pi (f0 t + a t^2 / 2); returns the signal and
    /// the marks (theta = 2 pi k) in samples.
    fn run_up(
        f0: f64,
        a: f64,
        rate: f64,
        secs: f64,
        orders: &[(f64, f64)],
    ) -> (Vec<f64>, Vec<f64>) {
        let n = (secs * rate) as usize;
        let theta = |t: f64| TAU * (f0 * t + 0.5 * a * t * t);
        let x = (0..n).map(|i| {
            let th = theta(i as f64 / rate);
            0.3 + orders
                .iter()
                .enumerate()
                .map(|(k, &(amp, ph))| amp * ((k + 1) as f64 * th + ph).cos())
                .sum::<f64>()
        });
        let mut marks = vec![];
        for k in 0.. {
            // Solve f0 t + a t^2 / 2 = k for t.
            let t = if a == 0.0 {
                k as f64 / f0
            } else {
                (-f0 + (f0 * f0 + 2.0 * a * k as f64).sqrt()) / a
            };
            if t * rate >= n as f64 {
                break;
            }
            marks.push(t * rate);
        }
        (x.collect(), marks)
    }

    #[test]
    fn revolution_vectors_read_each_order_through_a_fast_run_up() {
        // 20 -> 60 Hz in 4 s (600 rpm/s, far faster than any rig's run-up).
        let want = [(2.0, 0.4), (0.5, -1.2), (0.2, 2.5)];
        let (x, marks) = run_up(20.0, 10.0, 8192.0, 4.0, &want);
        let mut revs = vec![];
        revolutions(&x, 8192.0, &marks, &mut revs);
        assert_eq!(revs.len(), marks.len() - 1);
        for r in &revs {
            for (k, &(amp, ph)) in want.iter().enumerate() {
                let got = r.v[k];
                assert!(
                    (got.norm() - amp).abs() < 0.01 * amp,
                    "order {} at {:.0} rpm: {} vs {amp}",
                    k + 1,
                    r.rpm,
                    got.norm()
                );
                assert!(
                    (got.arg() - ph).abs() < 0.02,
                    "order {} phase {} vs {ph}",
                    k + 1,
                    got.arg()
                );
            }
        }
        // The first revolution's mean speed: 1 / t1 with 20 t1 + 5 t1^2 = 1.
        let t1 = (-20.0 + (400.0f64 + 20.0).sqrt()) / 10.0;
        assert!((revs[0].rpm - 60.0 / t1).abs() < 0.01, "{}", revs[0].rpm);
        let s = speed_slope(&marks.iter().map(|m| m / 8192.0).collect::<Vec<_>>()).unwrap();
        assert!((s - 600.0).abs() < 1.0, "slope {s} rpm/s");
    }

    #[test]
    fn revolutions_outside_the_data_are_skipped_and_bins_collect_the_rest() {
        let (x, marks) = run_up(30.0, 0.0, 8192.0, 1.0, &[(1.0, 0.0), (0.1, 0.0)]);
        let mut revs = vec![];
        let shifted: Vec<f64> = std::iter::once(-5.0)
            .chain(marks.iter().copied())
            .chain([x.len() as f64 + 3.0])
            .collect();
        revolutions(&x, 8192.0, &shifted, &mut revs);
        assert_eq!(revs.len(), marks.len() - 1);
        let mut bins = SpeedBins::new(10.0);
        revs.iter().for_each(|r| bins.add(r));
        assert_eq!(bins.bins.len(), 1);
        let b = &bins.bins[&180];
        assert_eq!(b.revolutions, revs.len());
        assert!((b.mean(1).norm() - 0.1).abs() < 1e-3 && b.scatter_2x() < 1e-3);
        assert_eq!(speed_slope(&[0.0, 0.1]), None);
    }

    #[test]
    fn marks_from_the_speed_give_the_orders_against_the_1x_through_a_run_up() {
        // 20 -> 40 Hz in 4 s; the speed known only as each 0.125 s frame's mean (a linear ramp's
        // mean is its centre value).
        let want = [(2.0, 0.4), (0.5, -1.2), (0.2, 2.5)];
        let (x, marks) = run_up(20.0, 5.0, 8192.0, 4.0, &want);
        let knots: Vec<(f64, f64)> = (0..32)
            .map(|k| {
                let t = 0.0625 + 0.125 * k as f64;
                (t, 60.0 * (20.0 + 5.0 * t))
            })
            .collect();
        // From the same origin the marks are the keyphasor's.
        let derived = marks_from_speed(&knots, 0.0, 4.0);
        assert!(
            (derived.len() as i64 - marks.len() as i64).abs() <= 1,
            "{} vs {}",
            derived.len(),
            marks.len()
        );
        // Same revolution lengths as the true marks, to well under a sample.
        let lengths = |m: &[f64]| m.windows(2).map(|w| w[1] - w[0]).collect::<Vec<_>>();
        let (dl, tl) = (
            lengths(&derived.iter().map(|t| t * 8192.0).collect::<Vec<_>>()),
            lengths(&marks),
        );
        for (d, t) in dl.iter().zip(&tl) {
            assert!((d - t).abs() < 0.05 * 8192.0 / 1200.0, "{d} vs {t} samples");
        }
        // The angle's origin is arbitrary: start part-way into a revolution.
        let derived = marks_from_speed(&knots, 0.0131, 4.0);
        let mut revs = vec![];
        revolutions(
            &x,
            8192.0,
            &derived.iter().map(|t| t * 8192.0).collect::<Vec<_>>(),
            &mut revs,
        );
        assert!(revs.len() > 100);
        for r in revs.iter().map(|r| r.against_1x()) {
            assert!(r.v[0].arg().abs() < 1e-12);
            for (k, &(amp, ph)) in want.iter().enumerate() {
                let rel = Phasor::from_polar(1.0, ph - (k + 1) as f64 * want[0].1);
                assert!(
                    (r.v[k].norm() - amp).abs() < 0.01 * amp,
                    "order {} at {:.0} rpm: {}",
                    k + 1,
                    r.rpm,
                    r.v[k].norm()
                );
                assert!(
                    (r.v[k] / r.v[k].norm() - rel).norm() < 0.02,
                    "order {} phase {} vs {}",
                    k + 1,
                    r.v[k].arg(),
                    rel.arg()
                );
            }
        }
        // A bin turned to its 1X agrees with the revolutions turned one by one.
        let (mut kp, mut onex) = (SpeedBins::new(10.0), SpeedBins::new(10.0));
        let mut kp_revs = vec![];
        revolutions(&x, 8192.0, &marks, &mut kp_revs);
        kp_revs.iter().for_each(|r| kp.add(r));
        kp_revs.iter().for_each(|r| onex.add(&r.against_1x()));
        for (b, o) in kp.bins.values_mut().zip(onex.bins.values()) {
            b.against_1x();
            assert!(
                (b.mean(1) - o.mean(1)).norm() < 1e-3 * o.mean(1).norm(),
                "{} vs {}",
                b.mean(1),
                o.mean(1)
            );
        }
        assert!(marks_from_speed(&[(0.0, 0.0)], 0.0, 1.0).is_empty());
    }

    #[test]
    fn locked_to_the_1x_the_revolutions_do_not_depend_on_where_the_marks_start() {
        // A run-up through 30 Hz with a free vibration at 31.5 Hz, 5 % of the 1X, beside a
        // small 2X: what a critical speed passage looks like.
        let (rate, n) = (8192.0, 4 * 8192);
        let (f0, a) = (28.0, 1.0);
        let theta = |t: f64| TAU * (f0 * t + 0.5 * a * t * t);
        let x: Vec<f64> = (0..n)
            .map(|i| {
                let t = i as f64 / rate;
                (theta(t) + 0.3).cos()
                    + 0.01 * (2.0 * theta(t) - 0.7).cos()
                    + 0.05 * (TAU * 31.5 * t).cos()
            })
            .collect();
        let knots: Vec<(f64, f64)> = (0..32)
            .map(|k| {
                let t = 0.0625 + 0.125 * k as f64;
                (t, 60.0 * (f0 + a * t))
            })
            .collect();
        let read = |origin: f64, locked: bool| {
            let m: Vec<f64> = marks_from_speed(&knots, origin, 4.0)
                .iter()
                .map(|t| t * rate)
                .collect();
            let mut out = vec![];
            if locked {
                revolutions_locked_to_1x(&x, rate, &m, &mut out);
            } else {
                revolutions(&x, rate, &m, &mut out);
                out.iter_mut().for_each(|r| *r = r.against_1x());
            }
            let mut bins = SpeedBins::new(10.0);
            out.iter().for_each(|r| bins.add(r));
            bins
        };
        // The 2X of each 10 rpm bin read from two origins a third of a revolution apart.
        let spread = |locked: bool| {
            let (p, q) = (read(0.0, locked), read(0.012, locked));
            p.bins
                .iter()
                .filter_map(|(k, b)| q.bins.get(k).map(|c| (b.mean(1) - c.mean(1)).norm()))
                .fold(0.0, f64::max)
        };
        let (free, locked) = (spread(false), spread(true));
        assert!(
            locked < 0.25 * free,
            "2X spread between origins: locked {locked:.2e}, unlocked {free:.2e}"
        );
        let p = read(0.0, true);
        assert!(p
            .bins
            .values()
            .all(|b| b.mean(0).arg().abs() < 1e-9 && (b.mean(0).norm() - 1.0).abs() < 0.2));
    }
}
