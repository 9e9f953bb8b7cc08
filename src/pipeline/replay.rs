//! Replay of a raw MCAP recording as a [`SampleSource`]: every channel at one rate, frames of
//! equal length, speed and keyphasor marks from the recording's speed topic.
//!
//! Each channel is kept as contiguous stretches on the recording's clock. A hole in any
//! channel (a chunk the reader skipped, a gap in the recording) makes the next frame start
//! after it, so the windower sees the jump and discards the window across it: samples from
//! either side of a hole are never joined into one window, and channels never slip against
//! each other.

use std::collections::VecDeque;
use std::path::{Path, PathBuf};

use crate::recording::index::{files_of, FileKind};
use crate::recording::{inspect::inspect, RawMessage, RawReader};
use crate::source::{ChannelInfo, Frame, SampleSource, SourceError};

/// A contiguous run of one channel's samples.
struct Stretch {
    /// Time of the stretch's first sample, ns (loop offset included).
    start_ns: u64,
    /// Samples already handed out or dropped from its front.
    taken: u64,
    samples: VecDeque<f32>,
}

/// One channel's stretches, oldest first.
#[derive(Default)]
struct Lane {
    stretches: VecDeque<Stretch>,
    /// Time the next block should start at to continue the last stretch, ns.
    next_ns: Option<f64>,
}

impl Lane {
    fn front_ns(&self, rate_hz: f64) -> Option<f64> {
        self.stretches
            .front()
            .map(|s| s.start_ns as f64 + (s.taken as f64 / rate_hz * 1e9).round())
    }
    fn front_len(&self) -> usize {
        self.stretches.front().map_or(0, |s| s.samples.len())
    }
    /// A frame can be cut from the front: it holds `frame_len` samples or ends at a hole.
    fn settled(&self, frame_len: usize) -> bool {
        self.front_len() >= frame_len || self.stretches.len() > 1
    }
    /// Drop `n` samples from the front stretch.
    fn drop_front(&mut self, n: usize) {
        if let Some(s) = self.stretches.front_mut() {
            let n = n.min(s.samples.len());
            s.samples.drain(..n);
            s.taken += n as u64;
        }
    }
    /// Add a block starting at `t_ns`; samples before the end of what is held (an overlap)
    /// are dropped. Returns how many were dropped.
    fn push(&mut self, t_ns: u64, samples: Vec<f32>, rate_hz: f64) -> usize {
        let period_ns = 1e9 / rate_hz;
        let t = t_ns as f64;
        let (mut skip, contiguous) = match self.next_ns {
            Some(n) if (t - n).abs() <= 0.5 * period_ns => (0, true),
            Some(n) if t < n => (((n - t) / period_ns).round() as usize, true),
            _ => (0, false),
        };
        skip = skip.min(samples.len());
        if skip == samples.len() {
            return skip;
        }
        let end = t + samples.len() as f64 * period_ns;
        if contiguous && !self.stretches.is_empty() {
            self.stretches
                .back_mut()
                .expect("a stretch")
                .samples
                .extend(&samples[skip..]);
        } else {
            self.stretches.push_back(Stretch {
                start_ns: t_ns,
                taken: 0,
                samples: samples.into(),
            });
        }
        self.next_ns = Some(self.next_ns.map_or(end, |n| n.max(end)));
        skip
    }
}

pub struct ReplaySource {
    /// The recording's files in order (one, or a run directory's raw files from its index),
    /// and the one being read.
    files: Vec<PathBuf>,
    file: usize,
    path: PathBuf,
    channels: Vec<ChannelInfo>,
    topics: Vec<String>,
    rate_hz: f64,
    frame_len: usize,
    reader: RawReader,
    lanes: Vec<Lane>,
    speed_rpm: f64,
    marks: VecDeque<u64>,
    eof: bool,
    looping: bool,
    /// Time added to every timestamp on each loop, so time keeps increasing.
    loop_offset_ns: u64,
    /// Data span of this pass (first block start, last block end), ns: a loop continues after it.
    pass_ns: Option<(u64, u64)>,
    notices: VecDeque<String>,
}

/// How far one channel may run ahead of another before the replay ends, s.
const MAX_SKEW_S: f64 = 30.0;

fn err(path: &Path, m: impl ToString) -> SourceError {
    SourceError {
        source_name: path.display().to_string(),
        message: m.to_string(),
    }
}

impl ReplaySource {
    /// Opens a recording: a raw MCAP file, or a run directory (its raw files in index order,
    /// read as one recording).
    pub fn open(input: &Path, frame_len: usize, looping: bool) -> Result<Self, SourceError> {
        let files = files_of(input, FileKind::Raw).map_err(|e| err(input, e))?;
        let path = files[0].as_path();
        let ins = inspect(path).map_err(|e| err(path, e))?;
        if ins.channels.is_empty() {
            return Err(err(path, "no sample channels in the recording"));
        }
        // The rate the recording starts at: a rate that changes later ends the replay there.
        let rate_hz = ins.channels[0].first_rate_hz;
        if let Some(c) = ins
            .channels
            .iter()
            .find(|c| (c.first_rate_hz - rate_hz).abs() > 1e-9 * rate_hz)
        {
            return Err(err(path, format!("channel {} is at {} Hz, {} at {} Hz: replay needs one rate (resample on import)", c.topic, c.first_rate_hz, ins.channels[0].topic, rate_hz)));
        }
        let channels = ins
            .channels
            .iter()
            .map(|c| ChannelInfo {
                name: c.sensor.clone(),
                units: c.units.clone(),
                location: String::new(),
            })
            .collect();
        let topics = ins
            .channels
            .iter()
            .map(|c| c.topic.clone())
            .collect::<Vec<_>>();
        let n = topics.len();
        Ok(Self {
            files: files.clone(),
            file: 0,
            path: path.into(),
            channels,
            topics,
            rate_hz,
            frame_len,
            reader: RawReader::open(path).map_err(|e| err(path, e))?,
            lanes: (0..n).map(|_| Lane::default()).collect(),
            speed_rpm: 0.0,
            marks: VecDeque::new(),
            eof: false,
            looping,
            loop_offset_ns: 0,
            pass_ns: None,
            notices: VecDeque::new(),
        })
    }

    fn notice(&mut self, m: String) {
        tracing::warn!("{m}");
        self.notices.push_back(m);
    }

    fn fill(&mut self) -> Result<(), SourceError> {
        while !self.eof && !self.lanes.iter().all(|l| l.settled(self.frame_len)) {
            let held = self
                .lanes
                .iter()
                .map(|l| l.stretches.iter().map(|s| s.samples.len()).sum::<usize>())
                .max()
                .unwrap_or(0);
            if held as f64 > MAX_SKEW_S * self.rate_hz {
                // One channel runs on while another has stopped: end where they stop sharing
                // time, rather than hold the rest of the file in memory.
                let starved: Vec<&str> = self
                    .lanes
                    .iter()
                    .zip(&self.topics)
                    .filter(|(l, _)| !l.settled(self.frame_len))
                    .map(|(_, t)| t.as_str())
                    .collect();
                self.notice(format!("{}: {} has no samples for {MAX_SKEW_S} s while other channels go on; replayed up to there", self.path.display(), starved.join(", ")));
                self.eof = true;
                break;
            }
            match self.reader.next() {
                None if self.file + 1 < self.files.len() => {
                    // The next file of the run: the same recording, continued.
                    self.file += 1;
                    self.path = self.files[self.file].clone();
                    self.reader = RawReader::open(&self.path).map_err(|e| err(&self.path, e))?;
                }
                None => match self.pass_ns {
                    Some((a, b)) if self.looping && b > a => {
                        self.file = 0;
                        self.path = self.files[0].clone();
                        self.reader =
                            RawReader::open(&self.path).map_err(|e| err(&self.path, e))?;
                        self.loop_offset_ns += b - a;
                        self.pass_ns = None;
                    }
                    _ => self.eof = true,
                },
                Some(Err(e)) if !e.ends_reading() => self.notice(format!(
                    "{e}; the replay goes on after it, and no window spans the hole"
                )),
                Some(Err(e)) => {
                    // A truncated recording: keep every intact chunk already read.
                    self.notice(format!("{e}; replayed what was read before it"));
                    self.eof = true;
                }
                Some(Ok(RawMessage::Block { topic, block }))
                    if (block.sample_rate_hz - self.rate_hz).abs() > 1e-9 * self.rate_hz =>
                {
                    // Never mix rates into one window: the replay ends where the rate changes.
                    self.notice(format!("{}: {topic} changes rate from {} Hz to {} Hz at {} ns; replayed up to there (import it at one rate)", self.path.display(), self.rate_hz, block.sample_rate_hz, block.first_sample_time_ns));
                    self.eof = true;
                }
                Some(Ok(RawMessage::Block { topic, block })) => {
                    if let Some(i) = self.topics.iter().position(|t| *t == topic) {
                        let end = block.first_sample_time_ns
                            + (block.samples.len() as f64 / self.rate_hz * 1e9).round() as u64;
                        self.pass_ns = Some(
                            self.pass_ns
                                .map_or((block.first_sample_time_ns, end), |(a, b)| {
                                    (a.min(block.first_sample_time_ns), b.max(end))
                                }),
                        );
                        let t = block.first_sample_time_ns + self.loop_offset_ns;
                        let dropped = self.lanes[i].push(t, block.samples, self.rate_hz);
                        if dropped > 0 {
                            self.notice(format!("{}: {topic}: {dropped} sample(s) at {t} ns repeat samples already replayed (an overlap) and were dropped", self.path.display()));
                        }
                    }
                }
                Some(Ok(RawMessage::Speed { speed, .. })) => {
                    self.speed_rpm = speed.speed_rpm;
                    self.marks.extend(
                        speed
                            .keyphasor_times_ns
                            .iter()
                            .map(|t| t + self.loop_offset_ns),
                    );
                }
            }
        }
        Ok(())
    }

    /// Bring every channel's front to one time, the latest front among them: samples before it
    /// have no counterpart in some channel (a hole there). Returns that time, or `None` when a
    /// channel has nothing left.
    fn align(&mut self) -> Result<Option<f64>, SourceError> {
        let half = 0.5e9 / self.rate_hz;
        loop {
            self.fill()?;
            for l in &mut self.lanes {
                while l.front_len() == 0 && l.stretches.len() > 1 {
                    l.stretches.pop_front();
                }
            }
            if self.lanes.iter().any(|l| l.front_len() == 0) {
                if self.eof {
                    return Ok(None);
                }
                continue;
            }
            let fronts: Vec<f64> = self
                .lanes
                .iter()
                .map(|l| l.front_ns(self.rate_hz).expect("a stretch"))
                .collect();
            let t = fronts.iter().copied().fold(f64::MIN, f64::max);
            if fronts.iter().all(|f| t - f <= half) {
                return Ok(Some(fronts[0]));
            }
            for (l, f) in self.lanes.iter_mut().zip(&fronts) {
                l.drop_front(((t - f) / (2.0 * half)).round() as usize);
            }
        }
    }
}

impl SampleSource for ReplaySource {
    fn channels(&self) -> &[ChannelInfo] {
        &self.channels
    }

    fn rate_hz(&self) -> f64 {
        self.rate_hz
    }

    fn take_notice(&mut self) -> Option<String> {
        self.notices.pop_front()
    }

    fn next_frame(&mut self, out: &mut Frame) -> Result<bool, SourceError> {
        let Some(t0) = self.align()? else {
            return Ok(false);
        };
        let n = self
            .lanes
            .iter()
            .map(Lane::front_len)
            .min()
            .unwrap_or(0)
            .min(self.frame_len);
        // Time is the sample count from the stretch's first sample, on the recording's clock
        // (the one its keyphasor marks are on); a simulated run starts at 0, so its replay
        // lines its windows up with the live run's.
        out.first_sample_time_ns = t0 as u64;
        out.rate_hz = self.rate_hz;
        out.samples.resize_with(self.lanes.len(), Vec::new);
        for (l, s) in self.lanes.iter_mut().zip(out.samples.iter_mut()) {
            s.clear();
            s.extend(
                l.stretches
                    .front_mut()
                    .expect("a stretch")
                    .samples
                    .drain(..n),
            );
            l.stretches.front_mut().expect("a stretch").taken += n as u64;
        }
        // Marks go out with their own times as soon as they are read (a speed record follows
        // its blocks); the windower places them by time.
        out.keyphasor_ns.clear();
        out.keyphasor_ns.extend(self.marks.drain(..));
        out.speed_rpm = self.speed_rpm;
        Ok(true)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_lane_joins_contiguous_blocks_and_splits_at_a_hole() {
        let mut l = Lane::default();
        let r = 1000.0; // 1 ms per sample
        assert_eq!(l.push(0, vec![1.0; 10], r), 0);
        assert_eq!(l.push(10_000_000, vec![2.0; 10], r), 0);
        assert_eq!(l.stretches.len(), 1);
        assert_eq!(l.front_len(), 20);
        // 5 ms missing: a new stretch.
        assert_eq!(l.push(25_000_000, vec![3.0; 10], r), 0);
        assert_eq!(l.stretches.len(), 2);
        // An overlap of 4 samples is dropped; the rest continues the stretch.
        assert_eq!(l.push(31_000_000, vec![4.0; 10], r), 4);
        assert_eq!(l.stretches[1].samples.len(), 16);
        l.drop_front(5);
        assert_eq!(l.front_ns(r), Some(5_000_000.0));
    }

    /// A bit flipped in any chunk of a three-channel recording: the replay says so, goes on
    /// after the hole, and every frame holds, channel by channel, exactly the samples recorded
    /// at its times (nothing spliced across the hole, no channel slipping against another).
    #[test]
    fn a_flip_in_any_chunk_leaves_a_hole_and_every_frame_true_to_the_recording() {
        use crate::recording::{RawWriter, SampleBlock, SpeedSample};
        use std::collections::BTreeMap;
        let dir = std::env::temp_dir().join(format!("rw-replay-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("rec.mcap");
        let mut w = RawWriter::create(&p).unwrap();
        let names = ["x", "y", "acc"];
        let ids: Vec<_> = names
            .iter()
            .map(|n| w.add_samples(&format!("/r/{n}"), &BTreeMap::new()).unwrap())
            .collect();
        let sp = w.add_speed("/r/speed").unwrap();
        // Sample k of channel c is a value that names both, so any slip or splice shows.
        let value = |c: usize, k: u64| (c as f64 * 1e6 + k as f64) as f32 + 0.25;
        for seq in 0..320u64 {
            let t = seq * 125_000_000;
            for (c, id) in ids.iter().enumerate() {
                let s = (0..1024)
                    .map(|i| value(c, seq * 1024 + i))
                    .collect::<Vec<_>>();
                w.write_block(
                    *id,
                    &SampleBlock {
                        sequence: seq,
                        first_sample_time_ns: t,
                        sample_rate_hz: 8192.0,
                        sensor: names[c].into(),
                        location: String::new(),
                        units: "m".into(),
                        samples: s,
                    },
                )
                .unwrap();
            }
            w.write_speed(
                sp,
                seq,
                &SpeedSample {
                    time_ns: t,
                    speed_rpm: 1200.0,
                    keyphasor_times_ns: vec![],
                },
            )
            .unwrap();
        }
        w.finish().unwrap();
        let bytes = std::fs::read(&p).unwrap();
        // Chunk records with messages (the first holds only schemas and channels).
        let mut chunks = Vec::new();
        let mut i = 8;
        while i + 9 <= bytes.len() && bytes[i] != 0x0F {
            let len = u64::from_le_bytes(bytes[i + 1..i + 9].try_into().unwrap()) as usize;
            if bytes[i] == 0x06 && len > 4096 {
                chunks.push((i, 9 + len));
            }
            i += 9 + len;
        }
        assert!(chunks.len() >= 3, "{chunks:?}");
        for (k, &(at, len)) in chunks.iter().enumerate() {
            let mut b = bytes.clone();
            b[at + len / 2] ^= 0x01;
            let q = dir.join(format!("flip{k}.mcap"));
            std::fs::write(&q, &b).unwrap();
            let mut src = ReplaySource::open(&q, 1024, false).unwrap();
            // The replay's channel order is its own (by topic): map it to ours.
            let order: Vec<usize> = src
                .channels()
                .iter()
                .map(|ch| names.iter().position(|n| *n == ch.name).unwrap())
                .collect();
            let mut f = Frame::default();
            let (mut frames, mut jumps, mut notices, mut next) = (0, 0, Vec::new(), None::<u64>);
            while src.next_frame(&mut f).unwrap() {
                while let Some(n) = src.take_notice() {
                    notices.push(n);
                }
                let k0 = (f.first_sample_time_ns as f64 * 8192.0 / 1e9).round() as u64;
                for (j, s) in f.samples.iter().enumerate() {
                    let c = order[j];
                    for (i, v) in s.iter().enumerate() {
                        assert_eq!(
                            *v,
                            value(c, k0 + i as u64),
                            "chunk {k}: channel {c} at sample {}",
                            k0 + i as u64
                        );
                    }
                }
                if next.is_some_and(|n| n != f.first_sample_time_ns) {
                    jumps += 1;
                }
                next =
                    Some(f.first_sample_time_ns + (f.len() as f64 / 8192.0 * 1e9).round() as u64);
                frames += 1;
            }
            notices.extend(std::iter::from_fn(|| src.take_notice()));
            // The flip is caught by the chunk's CRC or, when it lands in zstd's own framing, by the
            // decompressor: which one depends on the compressed bytes, which move with the
            // recording's wall-clock metadata.
            assert!(
                notices
                    .iter()
                    .any(|n| (n.contains("CRC") || n.contains("decompression"))
                        && n.contains(&format!("byte {at}"))),
                "chunk {k}: {notices:?}"
            );
            // The first chunk's loss makes the replay start later; the last's ends it early.
            if k > 0 && k + 1 < chunks.len() {
                assert_eq!(jumps, 1, "chunk {k}: one hole, then the replay goes on");
            }
            assert!(frames > 100 && frames < 320, "chunk {k}: {frames} frames");
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
}
