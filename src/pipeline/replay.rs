//! Replay of a raw MCAP recording as a [`SampleSource`]: every channel at one rate, frames of
//! equal length, speed and keyphasor marks from the recording's speed topic.

use std::collections::VecDeque;
use std::path::{Path, PathBuf};

use crate::recording::{inspect::inspect, RawMessage, RawReader};
use crate::source::{ChannelInfo, Frame, SampleSource, SourceError};

pub struct ReplaySource {
    path: PathBuf,
    channels: Vec<ChannelInfo>,
    topics: Vec<String>,
    rate_hz: f64,
    frame_len: usize,
    reader: RawReader,
    queues: Vec<VecDeque<f32>>,
    speed_rpm: f64,
    marks: VecDeque<u64>,
    eof: bool,
    looping: bool,
    /// Time added to every timestamp on each loop, so time keeps increasing.
    loop_offset_ns: u64,
    duration_ns: u64,
    emitted: u64,
    /// Time of the recording's first sample (its own clock, which the speed marks share).
    origin_ns: Option<u64>,
    notice: Option<String>,
}

fn err(path: &Path, m: impl ToString) -> SourceError {
    SourceError { source_name: path.display().to_string(), message: m.to_string() }
}

impl ReplaySource {
    pub fn open(path: &Path, frame_len: usize, looping: bool) -> Result<Self, SourceError> {
        let ins = inspect(path).map_err(|e| err(path, e))?;
        if ins.channels.is_empty() {
            return Err(err(path, "no sample channels in the recording"));
        }
        // The rate the recording starts at: a rate that changes later ends the replay there.
        let rate_hz = ins.channels[0].first_rate_hz;
        if let Some(c) = ins.channels.iter().find(|c| (c.first_rate_hz - rate_hz).abs() > 1e-9 * rate_hz) {
            return Err(err(path, format!("channel {} is at {} Hz, {} at {} Hz: replay needs one rate (resample on import)", c.topic, c.first_rate_hz, ins.channels[0].topic, rate_hz)));
        }
        let channels = ins.channels.iter().map(|c| ChannelInfo { name: c.sensor.clone(), units: c.units.clone(), location: String::new() }).collect();
        let topics = ins.channels.iter().map(|c| c.topic.clone()).collect::<Vec<_>>();
        let n = topics.len();
        Ok(Self {
            path: path.into(),
            channels,
            topics,
            rate_hz,
            frame_len,
            reader: RawReader::open(path).map_err(|e| err(path, e))?,
            queues: vec![VecDeque::new(); n],
            speed_rpm: 0.0,
            marks: VecDeque::new(),
            eof: false,
            looping,
            loop_offset_ns: 0,
            duration_ns: (ins.duration_s * 1e9).round() as u64,
            emitted: 0,
            origin_ns: None,
            notice: None,
        })
    }

    fn fill(&mut self) -> Result<(), SourceError> {
        while !self.eof && self.queues.iter().any(|q| q.len() < self.frame_len) {
            match self.reader.next() {
                None => {
                    if self.looping && self.duration_ns > 0 {
                        self.reader = RawReader::open(&self.path).map_err(|e| err(&self.path, e))?;
                        self.loop_offset_ns += self.duration_ns;
                    } else {
                        self.eof = true;
                    }
                }
                Some(Err(e)) => {
                    // A truncated or damaged recording: keep every intact chunk already read.
                    let m = format!("{e}; replayed what was read before it ({:.3} s)", self.emitted as f64 / self.rate_hz + self.queues.iter().map(VecDeque::len).min().unwrap_or(0) as f64 / self.rate_hz);
                    tracing::warn!("{m}");
                    self.notice = Some(m);
                    self.eof = true;
                }
                Some(Ok(RawMessage::Block { topic, block })) if (block.sample_rate_hz - self.rate_hz).abs() > 1e-9 * self.rate_hz => {
                    // Never mix rates into one window: the replay ends where the rate changes.
                    let m = format!("{}: {topic} changes rate from {} Hz to {} Hz at {} ns; replayed up to there (import it at one rate)", self.path.display(), self.rate_hz, block.sample_rate_hz, block.first_sample_time_ns);
                    tracing::warn!("{m}");
                    self.notice = Some(m);
                    self.eof = true;
                }
                Some(Ok(RawMessage::Block { topic, block })) => {
                    if let Some(i) = self.topics.iter().position(|t| *t == topic) {
                        self.origin_ns.get_or_insert(block.first_sample_time_ns);
                        self.queues[i].extend(block.samples);
                    }
                }
                Some(Ok(RawMessage::Speed { speed, .. })) => {
                    self.speed_rpm = speed.speed_rpm;
                    self.marks.extend(speed.keyphasor_times_ns.iter().map(|t| t + self.loop_offset_ns));
                }
            }
        }
        Ok(())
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
        self.notice.take()
    }

    fn next_frame(&mut self, out: &mut Frame) -> Result<bool, SourceError> {
        self.fill()?;
        let n = self.queues.iter().map(VecDeque::len).min().unwrap_or(0).min(self.frame_len);
        if n == 0 {
            return Ok(false);
        }
        // Time follows the sample count from the recording's first sample, on the recording's
        // clock (the one its keyphasor marks are on); a simulated run starts at 0, so its replay
        // lines its windows up with the live run's.
        let t0 = self.origin_ns.unwrap_or(0) + (self.emitted as f64 / self.rate_hz * 1e9).round() as u64;
        out.first_sample_time_ns = t0;
        out.rate_hz = self.rate_hz;
        out.samples.resize_with(self.queues.len(), Vec::new);
        for (q, s) in self.queues.iter_mut().zip(out.samples.iter_mut()) {
            s.clear();
            s.extend(q.drain(..n));
        }
        // Marks go out with their own times as soon as they are read (a speed record follows
        // its blocks); the windower places them by time.
        out.keyphasor_ns.clear();
        out.keyphasor_ns.extend(self.marks.drain(..));
        out.speed_rpm = self.speed_rpm;
        self.emitted += n as u64;
        Ok(true)
    }
}
