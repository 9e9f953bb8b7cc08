//! The source stage for finite sources (the twin simulator and recording replays): a named thread
//! that reads frames, paces them (real time, or as fast as the pipeline takes them), records
//! them into raw.mcap when asked, and hands them to the windower over a bounded channel, which
//! is the backpressure: when the workers are behind, the windower stops taking frames, the
//! channel fills and this thread waits. The live source is in live.rs.

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use anyhow::Result;
use tokio::sync::mpsc;

use crate::config::Pace;
use crate::recording::{ChannelId, RawWriter, SampleBlock, SpeedSample};
use crate::source::{ChannelInfo, Frame, SampleSource};

use super::shutdown::Shutdown;

/// What a source hands the windower.
#[derive(Debug)]
pub enum SourceMsg {
    Frame(Frame),
    /// A source event for the log and results (`/source`); `reset` discards the windower's
    /// partial window; `silent` turns every channel not-OK.
    Event { event: &'static str, message: String, reset: bool, silent: bool },
}

/// Records what a source delivers into raw.mcap.
pub struct RawTap {
    w: RawWriter,
    ids: Vec<ChannelId>,
    speed: ChannelId,
    chans: Vec<ChannelInfo>,
    seq: u64,
}

impl RawTap {
    pub fn new(mut w: RawWriter, chans: &[ChannelInfo]) -> Result<Self> {
        let ids = chans
            .iter()
            .map(|c| w.add_samples(&format!("/{}", c.name), &BTreeMap::from([("sensor".to_string(), c.name.clone()), ("units".to_string(), c.units.clone()), ("location".to_string(), c.location.clone())])))
            .collect::<Result<Vec<_>, _>>()?;
        let speed = w.add_speed("/speed")?;
        Ok(Self { w, ids, speed, chans: chans.to_vec(), seq: 0 })
    }

    pub fn write(&mut self, f: &Frame) -> Result<()> {
        for (k, c) in self.chans.iter().enumerate() {
            let b = SampleBlock { sequence: self.seq, first_sample_time_ns: f.first_sample_time_ns, sample_rate_hz: f.rate_hz, sensor: c.name.clone(), location: c.location.clone(), units: c.units.clone(), samples: f.samples[k].clone() };
            self.w.write_block(self.ids[k], &b)?;
        }
        self.w.write_speed(self.speed, self.seq, &SpeedSample { time_ns: f.first_sample_time_ns, speed_rpm: f.speed_rpm, keyphasor_times_ns: f.keyphasor_ns.clone() })?;
        self.seq += 1;
        Ok(())
    }

    pub fn finish(self) -> Result<()> {
        Ok(self.w.finish()?)
    }
}

/// Runs a finite source to its end or to draining; returns the samples delivered per channel.
pub fn drive(mut src: Box<dyn SampleSource + Send>, pace: Pace, tx: mpsc::Sender<SourceMsg>, shutdown: Shutdown, mut raw: Option<RawTap>) -> Result<u64> {
    let span = tracing::info_span!("source");
    let _e = span.enter();
    let start = Instant::now();
    let mut first_ns = None;
    let mut total = 0u64;
    let result = (|| -> Result<()> {
        while !shutdown.draining() {
            let mut frame = Frame::default();
            let more = src.next_frame(&mut frame)?;
            while let Some(message) = src.take_notice() {
                let _ = tx.blocking_send(SourceMsg::Event { event: "damaged", message, reset: false, silent: false });
            }
            if !more {
                break;
            }
            if pace == Pace::Realtime {
                let t0 = *first_ns.get_or_insert(frame.first_sample_time_ns);
                let due = Duration::from_nanos(frame.first_sample_time_ns.saturating_sub(t0)) + Duration::from_secs_f64(frame.len() as f64 / frame.rate_hz);
                if let Some(wait) = due.checked_sub(start.elapsed()) {
                    std::thread::sleep(wait);
                }
            }
            if let Some(r) = raw.as_mut() {
                r.write(&frame)?;
            }
            total += frame.len() as u64;
            if tx.blocking_send(SourceMsg::Frame(frame)).is_err() {
                break; // the pipeline is gone
            }
        }
        Ok(())
    })();
    if let Some(r) = raw {
        r.finish()?;
    }
    result.map(|_| total)
}

