//! The windower: frames of every channel in, whole analysis windows out.
//!
//! Samples go into one fixed-capacity ring per channel (bounded whatever the source does); a
//! window is `n` samples of every channel, the next one starts `hop` samples later (a hop longer
//! than the window skips the samples between). Time is the source's clock: the first frame fixes
//! the origin of a contiguous stretch, and sample k of it is at origin + k / rate.
//! - A frame that starts later than the next expected sample by more than half a sample period
//!   is a gap: the partial window is discarded (a window never spans a gap) and a new stretch
//!   starts at the frame.
//! - A frame that starts earlier (late, repeated or out of order) is dropped and counted.
//! - A frame at another rate, with another channel count, or longer than the ring allows is
//!   rejected with a message naming both values; nothing of it enters a window.
//!
//! Each window carries the mean speed of the frames that overlap it (weighted by the overlap;
//! frames without a speed do not count) and the keyphasor marks inside it. A window without a
//! single mark whose frames all carry a speed gets marks derived from that speed instead
//! ([`crate::dsp::transient::marks_from_speed`], flagged `marks_from_speed`): revolutions of
//! the right length for the transient analysis, phases then read against the 1X.

use std::collections::VecDeque;

use ringbuf::traits::{Consumer, Observer, Producer, Split};
use ringbuf::{HeapCons, HeapProd, HeapRb};

use crate::source::Frame;

/// One analysis window of every channel.
#[derive(Debug, Clone, PartialEq)]
pub struct Window {
    /// Time of the first sample on the source clock, ns.
    pub start_ns: u64,
    /// Time of the source's first sample, same clock, ns.
    pub source_start_ns: u64,
    pub rate_hz: f64,
    /// Samples per channel.
    pub n: usize,
    /// Mean shaft speed over the window, rpm (0: unknown).
    pub speed_rpm: f64,
    /// Keyphasor marks inside the window, ns (same clock).
    pub marks: Vec<u64>,
    /// The marks are derived from the frames' speeds (no keyphasor): their origin is arbitrary.
    pub marks_from_speed: bool,
    /// Channel-major samples, `channels x n`.
    pub data: Vec<f32>,
}

impl Window {
    pub fn channels(&self) -> usize {
        self.data.len() / self.n.max(1)
    }
    pub fn channel(&self, k: usize) -> &[f32] {
        &self.data[k * self.n..(k + 1) * self.n]
    }
    /// Time just past the last sample, ns.
    pub fn end_ns(&self) -> u64 {
        self.start_ns + samples_ns(self.n as u64, self.rate_hz)
    }
    /// The first sample's time from the source's start, s.
    pub fn start_s(&self) -> f64 {
        (self.start_ns - self.source_start_ns) as f64 * 1e-9
    }
    /// The time just past the last sample from the source's start, s.
    pub fn end_s(&self) -> f64 {
        (self.end_ns() - self.source_start_ns) as f64 * 1e-9
    }
    /// The speed's slope over the window's revolutions, rpm/s (None with under 3 revolutions).
    pub fn speed_slope(&self) -> Option<f64> {
        let t: Vec<f64> = self
            .marks
            .iter()
            .map(|&m| m.saturating_sub(self.start_ns) as f64 * 1e-9)
            .collect();
        crate::dsp::transient::speed_slope(&t)
    }
}

/// What became of a frame.
#[derive(Debug, Clone, PartialEq)]
pub enum Verdict {
    /// Taken into the current stretch.
    Taken,
    /// Taken after a gap of `missing_s` seconds; the partial window before it was discarded.
    AfterGap { missing_s: f64 },
    /// Dropped: it starts `early_s` seconds before the next expected sample.
    Late { early_s: f64 },
    /// Rejected: nothing of it was used.
    Rejected(String),
}

impl Verdict {
    /// The source event this verdict is (`/source`), if any, for a frame starting at `t0_ns`.
    pub fn event(&self, t0_ns: u64) -> Option<(&'static str, String)> {
        match self {
            Verdict::Taken => None,
            Verdict::AfterGap { missing_s } => Some(("gap", format!("{missing_s:.3} s missing before the frame at {t0_ns} ns; the partial window was discarded"))),
            Verdict::Late { early_s } => Some(("late", format!("frame at {t0_ns} ns is {early_s:.3} s before the next expected sample: dropped"))),
            Verdict::Rejected(m) => Some(("rejected", m.clone())),
        }
    }
}

/// Counters since the start.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct WindowerCounters {
    pub frames: u64,
    pub gaps: u64,
    pub late_frames: u64,
    pub rejected_frames: u64,
    pub windows: u64,
    /// Frames whose speed was NaN, infinite, negative or above [`MAX_SPEED_RPM`] (not used).
    pub bad_speeds: u64,
}

use crate::units::MAX_SPEED_RPM;

/// A frame's speed as the windows use it: 0 (unknown) for a reading no shaft gives (NaN,
/// infinite, negative, above [`MAX_SPEED_RPM`]), counted in `bad` and named once in the log.
pub fn usable_speed(rpm: f64, bad: &mut u64) -> f64 {
    if rpm == 0.0 || (rpm > 0.0 && rpm <= MAX_SPEED_RPM) {
        return rpm;
    }
    if *bad == 0 {
        tracing::warn!(speed_rpm = rpm, "Speed reading {rpm} rpm is not a shaft's (NaN, negative or above {MAX_SPEED_RPM} rpm): such frames are judged without a speed.");
    }
    *bad += 1;
    0.0
}

struct FrameSpan {
    t0_ns: u64,
    n: usize,
    speed_rpm: f64,
}

pub struct Windower {
    n: usize,
    hop: usize,
    rate_hz: f64,
    max_frame: usize,
    rings: Vec<(HeapProd<f32>, HeapCons<f32>)>,
    /// Time of the source's first sample.
    source_start_ns: Option<u64>,
    /// Origin of the current stretch and samples taken in it so far.
    stretch_ns: u64,
    stretch_samples: u64,
    /// Stretch index of the ring's first sample.
    ring_start: u64,
    /// Samples still to discard (a hop longer than the window).
    skip: u64,
    spans: VecDeque<FrameSpan>,
    marks: VecDeque<u64>,
    pub counters: WindowerCounters,
}

/// `stretch_samples` before the first frame and after [`Windower::reset`].
const NO_STRETCH: u64 = u64::MAX;

fn samples_ns(k: u64, rate_hz: f64) -> u64 {
    (k as f64 / rate_hz * 1e9).round() as u64
}

impl Windower {
    /// Windows of `n` samples every `hop` of `channels` channels at `rate_hz`, from frames of at
    /// most `max_frame` samples.
    ///
    /// # Panics
    /// If `n`, `hop`, `channels` or `max_frame` is zero or the rate is not positive.
    pub fn new(channels: usize, rate_hz: f64, n: usize, hop: usize, max_frame: usize) -> Self {
        assert!(
            n > 0 && hop > 0 && channels > 0 && max_frame > 0 && rate_hz > 0.0,
            "windower: bad geometry"
        );
        let rings = (0..channels)
            .map(|_| HeapRb::<f32>::new(n + max_frame).split())
            .collect();
        Self {
            n,
            hop,
            rate_hz,
            max_frame,
            rings,
            source_start_ns: None,
            stretch_ns: 0,
            stretch_samples: NO_STRETCH,
            ring_start: 0,
            skip: 0,
            spans: VecDeque::new(),
            marks: VecDeque::new(),
            counters: WindowerCounters::default(),
        }
    }

    /// Time of the source's first sample, once a frame was taken.
    pub fn source_start_ns(&self) -> Option<u64> {
        self.source_start_ns
    }

    fn held(&self) -> usize {
        self.rings[0].1.occupied_len()
    }

    fn time_of(&self, k: u64) -> u64 {
        self.stretch_ns + samples_ns(k, self.rate_hz)
    }

    fn restart(&mut self, t0_ns: u64) {
        for (_, c) in &mut self.rings {
            c.clear();
        }
        self.spans.clear();
        self.marks.clear();
        self.stretch_ns = t0_ns;
        self.stretch_samples = 0;
        self.ring_start = 0;
        self.skip = 0;
    }

    /// Discards the partial window (a source that stalled or restarted): the next frame starts a
    /// new stretch wherever it is.
    pub fn reset(&mut self) {
        self.restart(0);
        self.stretch_samples = NO_STRETCH;
    }

    /// Takes one frame and appends the windows it completes to `out`.
    pub fn step(&mut self, frame: &Frame, out: &mut Vec<Window>) -> Verdict {
        self.counters.frames += 1;
        let reject = |me: &mut Self, m: String| {
            me.counters.rejected_frames += 1;
            Verdict::Rejected(m)
        };
        if (frame.rate_hz - self.rate_hz).abs() > 1e-9 * self.rate_hz {
            return reject(
                self,
                format!(
                    "frame at {} Hz, but this run is at {} Hz",
                    frame.rate_hz, self.rate_hz
                ),
            );
        }
        if frame.samples.len() != self.rings.len() {
            return reject(
                self,
                format!(
                    "frame of {} channels, but this run has {}",
                    frame.samples.len(),
                    self.rings.len()
                ),
            );
        }
        let len = frame.len();
        if frame.samples.iter().any(|s| s.len() != len) {
            return reject(self, "frame channels of different lengths".into());
        }
        if len == 0 {
            return Verdict::Taken;
        }
        if len > self.max_frame {
            return reject(
                self,
                format!(
                    "frame of {len} samples, at most {} are taken",
                    self.max_frame
                ),
            );
        }
        self.source_start_ns
            .get_or_insert(frame.first_sample_time_ns);
        let mut verdict = Verdict::Taken;
        if self.stretch_samples == NO_STRETCH {
            self.restart(frame.first_sample_time_ns);
        } else {
            let expected = self.time_of(self.stretch_samples) as i128;
            let dt = frame.first_sample_time_ns as i128 - expected;
            let half = (0.5e9 / self.rate_hz) as i128;
            if dt > half {
                self.counters.gaps += 1;
                verdict = Verdict::AfterGap {
                    missing_s: dt as f64 * 1e-9,
                };
                self.restart(frame.first_sample_time_ns);
            } else if dt < -half {
                self.counters.late_frames += 1;
                return Verdict::Late {
                    early_s: -dt as f64 * 1e-9,
                };
            }
        }
        let mut from = 0;
        if self.skip > 0 {
            from = (self.skip as usize).min(len);
            self.skip -= from as u64;
            self.ring_start += from as u64;
        }
        for ((p, _), s) in self.rings.iter_mut().zip(&frame.samples) {
            let pushed = p.push_slice(&s[from..]);
            debug_assert_eq!(pushed, len - from, "the ring holds a window plus a frame");
        }
        let t0 = self.time_of(self.stretch_samples);
        self.stretch_samples += len as u64;
        let speed = usable_speed(frame.speed_rpm, &mut self.counters.bad_speeds);
        self.spans.push_back(FrameSpan {
            t0_ns: t0,
            n: len,
            speed_rpm: speed,
        });
        self.marks.extend(frame.keyphasor_ns.iter().copied());
        while self.held() >= self.n {
            out.push(self.cut());
            let drop = self.hop.min(self.held());
            for (_, c) in &mut self.rings {
                c.skip(drop);
            }
            self.ring_start += drop as u64;
            self.skip = (self.hop - drop) as u64;
            self.prune();
        }
        verdict
    }

    fn cut(&mut self) -> Window {
        let (t0, t1) = (
            self.time_of(self.ring_start),
            self.time_of(self.ring_start + self.n as u64),
        );
        let mut data = Vec::with_capacity(self.n * self.rings.len());
        for (_, c) in &self.rings {
            let (a, b) = c.as_slices();
            let k = a.len().min(self.n);
            data.extend_from_slice(&a[..k]);
            data.extend_from_slice(&b[..self.n - k]);
        }
        let (mut sum, mut w) = (0.0, 0.0);
        for f in &self.spans {
            let f1 = f.t0_ns + samples_ns(f.n as u64, self.rate_hz);
            let overlap = f1.min(t1).saturating_sub(f.t0_ns.max(t0)) as f64;
            if overlap > 0.0 && f.speed_rpm > 0.0 {
                sum += f.speed_rpm * overlap;
                w += overlap;
            }
        }
        self.counters.windows += 1;
        let mut marks: Vec<u64> = self
            .marks
            .iter()
            .copied()
            .filter(|&m| m >= t0 && m < t1)
            .take(crate::ipc::MAX_KEYPHASOR)
            .collect();
        let mut marks_from_speed = false;
        if marks.is_empty() {
            marks = self.speed_marks(t0, t1);
            marks_from_speed = !marks.is_empty();
        }
        Window {
            start_ns: t0,
            source_start_ns: self.source_start_ns.unwrap_or(t0),
            rate_hz: self.rate_hz,
            n: self.n,
            speed_rpm: if w > 0.0 { sum / w } else { 0.0 },
            marks,
            marks_from_speed,
            data,
        }
    }

    /// Marks over [t0, t1) derived from the speeds of the frames overlapping it (each frame's
    /// speed at its centre), when every one of them has a speed; else none.
    fn speed_marks(&self, t0: u64, t1: u64) -> Vec<u64> {
        let frames: Vec<&FrameSpan> = self
            .spans
            .iter()
            .filter(|f| f.t0_ns < t1 && f.t0_ns + samples_ns(f.n as u64, self.rate_hz) > t0)
            .collect();
        if frames.is_empty() || frames.iter().any(|f| f.speed_rpm <= 0.0) {
            return vec![];
        }
        let s = |ns: u64| (ns - t0) as f64 * 1e-9;
        let knots: Vec<(f64, f64)> = frames
            .iter()
            .map(|f| {
                (
                    (f.t0_ns as f64 - t0 as f64) * 1e-9 + 0.5 * f.n as f64 / self.rate_hz,
                    f.speed_rpm,
                )
            })
            .collect();
        crate::dsp::transient::marks_from_speed(&knots, 0.0, s(t1))
            .into_iter()
            .map(|t| t0 + (t * 1e9).round() as u64)
            .filter(|&m| m < t1)
            .take(crate::ipc::MAX_KEYPHASOR)
            .collect()
    }

    /// Keeps only the frame spans and marks later windows can still need.
    fn prune(&mut self) {
        let keep_from = self.time_of(self.ring_start);
        while self
            .spans
            .front()
            .is_some_and(|f| f.t0_ns + samples_ns(f.n as u64, self.rate_hz) <= keep_from)
        {
            self.spans.pop_front();
        }
        while self.marks.front().is_some_and(|&m| m < keep_from) {
            self.marks.pop_front();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const RATE: f64 = 1000.0;

    /// A frame of `len` samples whose values are their global sample index (channel 1: negated).
    fn frame(first: u64, len: usize) -> Frame {
        Frame {
            first_sample_time_ns: samples_ns(first, RATE),
            rate_hz: RATE,
            samples: vec![
                (first..first + len as u64).map(|k| k as f32).collect(),
                (first..first + len as u64).map(|k| -(k as f32)).collect(),
            ],
            speed_rpm: 600.0,
            keyphasor_ns: (first..first + len as u64)
                .filter(|k| k % 100 == 0)
                .map(|k| samples_ns(k, RATE))
                .collect(),
        }
    }

    fn run(w: &mut Windower, frames: &[Frame]) -> (Vec<Window>, Vec<Verdict>) {
        let mut out = Vec::new();
        let v = frames.iter().map(|f| w.step(f, &mut out)).collect();
        (out, v)
    }

    #[test]
    fn hop_shorter_than_the_window_overlaps_windows() {
        let mut w = Windower::new(2, RATE, 400, 100, 64);
        let frames: Vec<Frame> = (0..20).map(|k| frame(k * 50, 50)).collect();
        let (out, _) = run(&mut w, &frames);
        // 1000 samples: windows start at 0, 100, ..., 600.
        assert_eq!(out.len(), 7);
        for (i, win) in out.iter().enumerate() {
            let s0 = i as u64 * 100;
            assert_eq!(win.start_ns, samples_ns(s0, RATE));
            assert_eq!(win.channel(0)[0], s0 as f32);
            assert_eq!(win.channel(0)[399], (s0 + 399) as f32);
            assert_eq!(win.channel(1)[7], -((s0 + 7) as f32));
            assert_eq!(
                win.marks,
                (s0..s0 + 400)
                    .filter(|k| k % 100 == 0)
                    .map(|k| samples_ns(k, RATE))
                    .collect::<Vec<_>>()
            );
            assert_eq!(win.speed_rpm, 600.0);
        }
    }

    #[test]
    fn hop_longer_than_the_window_skips_between_windows() {
        let mut w = Windower::new(2, RATE, 100, 250, 64);
        let frames: Vec<Frame> = (0..20).map(|k| frame(k * 33, 33)).collect();
        let (out, _) = run(&mut w, &frames);
        let starts: Vec<f32> = out.iter().map(|w| w.channel(0)[0]).collect();
        assert_eq!(starts, vec![0.0, 250.0, 500.0]);
    }

    #[test]
    fn a_gap_discards_the_partial_window_and_restarts_at_the_frame() {
        let mut w = Windower::new(2, RATE, 100, 100, 64);
        // 0..150, then a gap of 50 samples, then 200..500.
        let mut frames: Vec<Frame> = (0..3).map(|k| frame(k * 50, 50)).collect();
        frames.extend((4..10).map(|k| frame(k * 50, 50)));
        let (out, v) = run(&mut w, &frames);
        assert_eq!(v[3], Verdict::AfterGap { missing_s: 0.05 });
        let starts: Vec<f32> = out.iter().map(|w| w.channel(0)[0]).collect();
        // The window 100..200 would span the gap: it is never made.
        assert_eq!(starts, vec![0.0, 200.0, 300.0, 400.0]);
        assert_eq!(out[1].start_ns, samples_ns(200, RATE));
        assert_eq!(out[1].source_start_ns, 0);
        assert_eq!(w.counters.gaps, 1);
    }

    #[test]
    fn late_and_repeated_frames_are_dropped_and_counted() {
        let mut w = Windower::new(2, RATE, 100, 100, 64);
        let frames = vec![
            frame(0, 50),
            frame(50, 50),
            frame(50, 50),
            frame(10, 50),
            frame(100, 50),
            frame(150, 50),
        ];
        let (out, v) = run(&mut w, &frames);
        assert!(matches!(v[2], Verdict::Late { .. }) && matches!(v[3], Verdict::Late { .. }));
        assert_eq!(w.counters.late_frames, 2);
        assert_eq!(out.len(), 2);
        assert_eq!(
            out[1].channel(0),
            (100..200).map(|k| k as f32).collect::<Vec<_>>().as_slice()
        );
    }

    #[test]
    fn a_rate_or_channel_change_is_rejected_and_never_mixed_in() {
        let mut w = Windower::new(2, RATE, 100, 100, 64);
        let mut other_rate = frame(50, 50);
        other_rate.rate_hz = 2000.0;
        let mut one_channel = frame(50, 50);
        one_channel.samples.pop();
        let frames = vec![frame(0, 50), other_rate, one_channel, frame(50, 50)];
        let (out, v) = run(&mut w, &frames);
        match &v[1] {
            Verdict::Rejected(m) => assert!(m.contains("2000 Hz") && m.contains("1000 Hz"), "{m}"),
            other => panic!("{other:?}"),
        }
        match &v[2] {
            Verdict::Rejected(m) => assert!(m.contains("1 channels") && m.contains("has 2"), "{m}"),
            other => panic!("{other:?}"),
        }
        assert_eq!(out.len(), 1);
        assert_eq!(
            out[0].channel(0),
            (0..100).map(|k| k as f32).collect::<Vec<_>>().as_slice()
        );
        assert_eq!(w.counters.rejected_frames, 2);
    }

    #[test]
    fn speed_is_the_overlap_weighted_mean_of_frames_with_a_speed() {
        let mut w = Windower::new(2, RATE, 100, 100, 64);
        let mut f = vec![frame(0, 50), frame(50, 25), frame(75, 25)];
        f[0].speed_rpm = 600.0;
        f[1].speed_rpm = 900.0;
        f[2].speed_rpm = f64::NAN; // no speed: not counted
        let (out, _) = run(&mut w, &f);
        assert!(
            (out[0].speed_rpm - (600.0 * 50.0 + 900.0 * 25.0) / 75.0).abs() < 1e-9,
            "{}",
            out[0].speed_rpm
        );
    }

    #[test]
    fn reset_starts_a_new_stretch_at_the_next_frame() {
        let mut w = Windower::new(2, RATE, 100, 100, 64);
        let (out, _) = run(&mut w, &[frame(0, 50)]);
        assert!(out.is_empty());
        w.reset();
        // A publisher restarted on another clock: no gap, no late frame, a fresh stretch.
        let (out, v) = run(&mut w, &[frame(5, 50), frame(55, 50)]);
        assert_eq!(v, vec![Verdict::Taken, Verdict::Taken]);
        assert_eq!(out.len(), 1);
        assert_eq!(out[0].channel(0)[0], 5.0);
    }

    #[test]
    fn without_a_keyphasor_the_frames_speeds_give_the_marks() {
        // 600 -> 1200 rpm over 4 s in 0.1 s frames, no marks: a revolution every 100 ms at first,
        // every 50 ms at the end.
        let mut w = Windower::new(2, RATE, 4000, 4000, 100);
        let mut frames: Vec<Frame> = (0..40).map(|k| frame(100 * k, 100)).collect();
        for (k, f) in frames.iter_mut().enumerate() {
            f.keyphasor_ns.clear();
            f.speed_rpm = 600.0 + 150.0 * (0.1 * k as f64 + 0.05);
        }
        let (out, _) = run(&mut w, &frames);
        let win = &out[0];
        assert!(win.marks_from_speed);
        // Revolutions: the integral of 10 + 2.5 t Hz over 4 s is 60.
        assert!(
            (win.marks.len() as i64 - 60).abs() <= 1,
            "{} marks",
            win.marks.len()
        );
        let gaps: Vec<f64> = win
            .marks
            .windows(2)
            .map(|m| (m[1] - m[0]) as f64 * 1e-9)
            .collect();
        assert!(
            (gaps[0] - 0.1).abs() < 0.002 && (gaps[gaps.len() - 1] - 0.05).abs() < 0.002,
            "{:?}",
            (gaps[0], gaps.last())
        );
        let slope = win.speed_slope().expect("a slope");
        assert!((slope - 150.0).abs() < 3.0, "{slope} rpm/s");
        // One frame without a speed: no marks rather than wrong ones; real marks win.
        frames[3].speed_rpm = 0.0;
        let (out, _) = run(&mut Windower::new(2, RATE, 4000, 4000, 100), &frames);
        assert!(out[0].marks.is_empty() && !out[0].marks_from_speed);
        let (out, _) = run(
            &mut Windower::new(2, RATE, 400, 400, 100),
            &[
                frame(0, 100),
                frame(100, 100),
                frame(200, 100),
                frame(300, 100),
            ],
        );
        assert!(!out[0].marks_from_speed && out[0].marks.len() == 4);
    }
}
