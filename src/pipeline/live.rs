//! The live source: the daemon subscribes to `rotorwatch/<rig>/frames` ([`FrameHeader`], the
//! public `rotorwatch::FrameV1` contract) that any acquisition process publishes.
//!
//! [`FrameCheck`] is the synchronous core: it validates each frame against the run's shape (the
//! first frame's rate and channel set, which the pipeline was built for), so a frame whose rate
//! or channels change is rejected with both values named and never mixed into a window; it
//! notices a publisher that restarted (sequence back to 0) or lost frames (a jump). [`LiveSource`]
//! is the thin loop: it answers each publisher's hello on `rotorwatch/<rig>/frames/ready`
//! (so the publisher's first frame is not lost), turns a publisher silent for
//! `source.live_timeout_s` into a `silent` event (every channel not-OK; the daemon keeps waiting)
//! and hands frames to the windower without ever blocking the acquisition: when the pipeline
//! is behind, frames are counted as overruns and dropped. Source events (rare) wait for room, so
//! a not-OK notice is never lost.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::Result;
use iceoryx2::port::update_connections::UpdateConnections;
use tokio::sync::mpsc;

use crate::ipc::{self, FrameHeader};
use crate::source::{ChannelInfo, Frame};

use super::shutdown::Shutdown;
use super::sources::{RawTap, SourceMsg};

/// The shape every frame of a run must have.
#[derive(Debug, Clone, PartialEq)]
pub struct RunShape {
    pub rate_hz: f64,
    pub channels: Vec<ChannelInfo>,
}

/// A frame that passed the check, with what it says about its publisher.
#[derive(Debug, Clone, PartialEq)]
pub struct Checked {
    pub frame: Frame,
    /// The publisher restarted (its sequence went back to 0): discard partial windows.
    pub restarted: Option<String>,
    /// Frames were lost before this one (a jump in the sequence).
    pub lost: Option<String>,
}

fn names(h: &FrameHeader) -> Vec<ChannelInfo> {
    (0..h.channels as usize)
        .map(|k| ChannelInfo {
            name: ipc::name_str(&h.channel_names[k]),
            units: ipc::name_str(&h.units[k]),
            location: ipc::name_str(&h.locations[k]),
        })
        .collect()
}

fn list(c: &[ChannelInfo]) -> String {
    c.iter()
        .map(|c| format!("{} ({})", c.name, c.units))
        .collect::<Vec<_>>()
        .join(", ")
}

/// Validates frames against the run's shape; see the module docs.
#[derive(Debug, Default)]
pub struct FrameCheck {
    pub shape: Option<RunShape>,
    next_seq: Option<u64>,
}

impl FrameCheck {
    /// A frame whose header and payload are consistent, as a [`Frame`]; `Err` names what is wrong.
    pub fn check(&mut self, h: &FrameHeader, payload: &[f32]) -> Result<Checked, String> {
        if h.version != ipc::FRAME_VERSION {
            return Err(format!(
                "frame {}: version {} (this daemon reads version {})",
                h.sequence,
                h.version,
                ipc::FRAME_VERSION
            ));
        }
        let (c, n) = (h.channels as usize, h.samples as usize);
        if !(1..=ipc::MAX_CHANNELS).contains(&c) {
            return Err(format!(
                "frame {}: {c} channels (1..={} allowed)",
                h.sequence,
                ipc::MAX_CHANNELS
            ));
        }
        if !(1..=ipc::MAX_FRAME_SAMPLES).contains(&n) {
            return Err(format!(
                "frame {}: {n} samples per channel (1..={} allowed)",
                h.sequence,
                ipc::MAX_FRAME_SAMPLES
            ));
        }
        if payload.len() != c * n {
            return Err(format!(
                "frame {}: payload of {} values, the header says {c} channels x {n} samples",
                h.sequence,
                payload.len()
            ));
        }
        if !(h.rate_hz.is_finite() && h.rate_hz > 0.0) {
            return Err(format!("frame {}: rate_hz = {}", h.sequence, h.rate_hz));
        }
        if h.keyphasor_count as usize > ipc::MAX_FRAME_KEYPHASOR {
            return Err(format!(
                "frame {}: keyphasor_count = {} (at most {})",
                h.sequence,
                h.keyphasor_count,
                ipc::MAX_FRAME_KEYPHASOR
            ));
        }
        let chans = names(h);
        // Row k of the run comes from row order[k] of this frame: the same channels in another
        // order (another publisher) are mapped by name and units; another set is rejected.
        let order: Vec<usize> = match &self.shape {
            None => {
                self.shape = Some(RunShape {
                    rate_hz: h.rate_hz,
                    channels: chans.clone(),
                });
                (0..c).collect()
            }
            Some(s) => {
                if (s.rate_hz - h.rate_hz).abs() > 1e-9 * s.rate_hz {
                    return Err(format!("frame {} rejected: its rate changed from {} Hz to {} Hz mid-run (restart the daemon for a new rate)", h.sequence, s.rate_hz, h.rate_hz));
                }
                let order: Option<Vec<usize>> = s
                    .channels
                    .iter()
                    .map(|want| {
                        chans
                            .iter()
                            .position(|got| got.name == want.name && got.units == want.units)
                    })
                    .collect();
                match order {
                    Some(o) if chans.len() == s.channels.len() => o,
                    _ => return Err(format!("frame {} rejected: its channels changed from [{}] to [{}] mid-run (restart the daemon for a new channel set)", h.sequence, list(&s.channels), list(&chans))),
                }
            }
        };
        let (mut restarted, mut lost) = (None, None);
        match self.next_seq {
            Some(next) if h.sequence == 0 && next > 0 => {
                restarted = Some(format!(
                    "the frame publisher restarted (sequence back to 0 after {})",
                    next - 1
                ))
            }
            Some(next) if h.sequence > next => {
                lost = Some(format!(
                    "{} frame(s) lost before frame {}",
                    h.sequence - next,
                    h.sequence
                ))
            }
            _ => {}
        }
        self.next_seq = Some(h.sequence + 1);
        let speed = if h.speed_rpm.is_finite() && h.speed_rpm > 0.0 {
            h.speed_rpm
        } else {
            0.0
        };
        let frame = Frame {
            first_sample_time_ns: h.first_sample_time_ns,
            rate_hz: h.rate_hz,
            samples: order
                .iter()
                .map(|&k| payload[k * n..(k + 1) * n].to_vec())
                .collect(),
            speed_rpm: speed,
            keyphasor_ns: h.keyphasor_ns[..h.keyphasor_count as usize].to_vec(),
        };
        Ok(Checked {
            frame,
            restarted,
            lost,
        })
    }
}

type FrameSubscriber = iceoryx2::port::subscriber::Subscriber<ipc::Svc, [f32], FrameHeader>;

/// The daemon's end of `rotorwatch/<rig>/frames`.
pub struct LiveSource {
    rig: String,
    subscriber: FrameSubscriber,
    listener: iceoryx2::port::listener::Listener<ipc::Svc>,
    ready: iceoryx2::port::notifier::Notifier<ipc::Svc>,
    check: FrameCheck,
    first: Option<Checked>,
    _node: iceoryx2::node::Node<ipc::Svc>,
}

impl LiveSource {
    /// Subscribes and waits for the first valid frame (it fixes the run's rate and channels).
    /// Returns `None` if the run is stopped first.
    pub fn open(rig: &str, shutdown: &Shutdown) -> Result<Option<Self>> {
        let node = ipc::node(&format!("rotorwatch-{rig}-live"))?;
        let service = ipc::frame_service(&node, rig)?;
        let subscriber = service
            .subscriber_builder()
            .create()
            .map_err(|e| ipc::err("frame subscriber", e))?;
        let listener = ipc::event_service(&node, &ipc::frame_service_name(rig))?
            .listener_builder()
            .create()
            .map_err(|e| ipc::err("frame listener", e))?;
        let ready = ipc::event_service(&node, &ipc::frame_ready_name(rig))?
            .notifier_builder()
            .create()
            .map_err(|e| ipc::err("frame ready notifier", e))?;
        let mut me = Self {
            rig: rig.into(),
            subscriber,
            listener,
            ready,
            check: FrameCheck::default(),
            first: None,
            _node: node,
        };
        tracing::info!(service = %ipc::frame_service_name(rig), "Waiting for the first frame.");
        let mut last_note = Instant::now();
        while !shutdown.draining() {
            if let Some(c) = me.receive_one()? {
                me.first = Some(c);
                return Ok(Some(me));
            }
            if last_note.elapsed() > Duration::from_secs(30) {
                last_note = Instant::now();
                tracing::info!(service = %ipc::frame_service_name(rig), "Still waiting for the first frame.");
            }
        }
        Ok(None)
    }

    pub fn shape(&self) -> &RunShape {
        self.check
            .shape
            .as_ref()
            .expect("a live source is open only after its first frame")
    }

    /// Waits up to 50 ms for events, answers hellos, and returns the next valid frame if any.
    /// Invalid frames are logged and dropped here (the run has no shape yet to report them to).
    fn receive_one(&mut self) -> Result<Option<Checked>> {
        let _ = self.wait_events(Duration::from_millis(50));
        match self.next_sample()? {
            Some(Ok(c)) => Ok(Some(c)),
            Some(Err(m)) => {
                tracing::warn!(rig = %self.rig, "{m}");
                Ok(None)
            }
            None => Ok(None),
        }
    }

    /// Waits for frame events; a hello is answered after connecting to its publisher.
    fn wait_events(&mut self, timeout: Duration) -> Result<()> {
        let mut hello = false;
        let _ = self.listener.timed_wait(
            |id| {
                if id.id.as_value() == ipc::FRAME_HELLO {
                    hello = true;
                }
            },
            timeout,
        );
        if hello {
            self.subscriber
                .update_connections()
                .map_err(|e| ipc::err("frame subscriber connections", e))?;
            let _ = self.ready.notify();
        }
        Ok(())
    }

    fn next_sample(&mut self) -> Result<Option<Result<Checked, String>>> {
        match self
            .subscriber
            .receive()
            .map_err(|e| ipc::err("receive frame", e))?
        {
            Some(s) => Ok(Some(self.check.check(s.user_header(), s.payload()))),
            None => Ok(None),
        }
    }

    /// Runs until draining: frames to `tx` (never blocking), faults as events.
    pub fn run(
        mut self,
        tx: mpsc::Sender<SourceMsg>,
        shutdown: Shutdown,
        timeout: Duration,
        overruns: Arc<AtomicU64>,
        mut raw: Option<RawTap>,
    ) -> Result<u64> {
        let span = tracing::info_span!("live", rig = %self.rig);
        let _e = span.enter();
        let mut last = Instant::now();
        let mut silent = false;
        let mut total = 0u64;
        let event =
            |event: &'static str, message: String, reset: bool, silent: bool| SourceMsg::Event {
                event,
                message,
                reset,
                silent,
            };
        let mut pending = self.first.take();
        let result = (|| -> Result<()> {
            while !shutdown.draining() {
                let got = match pending.take() {
                    Some(c) => Some(Ok(c)),
                    None => {
                        let got = self.next_sample()?;
                        if got.is_none() {
                            self.wait_events(Duration::from_millis(50))?;
                        }
                        got
                    }
                };
                match got {
                    None => {
                        if !silent && last.elapsed() > timeout {
                            silent = true;
                            let m = format!("no frame on {} for {:.1} s: every channel is not OK; waiting for the publisher", ipc::frame_service_name(&self.rig), timeout.as_secs_f64());
                            tracing::warn!("{m}");
                            let _ = tx.blocking_send(event("silent", m, true, true));
                        }
                    }
                    Some(Err(m)) => {
                        tracing::error!("{m}");
                        if tx
                            .blocking_send(event("rejected", m, false, false))
                            .is_err()
                        {
                            break;
                        }
                    }
                    Some(Ok(c)) => {
                        last = Instant::now();
                        if silent {
                            silent = false;
                            let m =
                                format!("frames on {} again", ipc::frame_service_name(&self.rig));
                            tracing::info!("{m}");
                            let _ = tx.blocking_send(event("resumed", m, false, false));
                        }
                        if let Some(m) = c.restarted {
                            tracing::warn!("{m}");
                            let _ = tx.blocking_send(event("restarted", m, true, false));
                        }
                        if let Some(m) = c.lost {
                            tracing::warn!("{m}");
                            let _ = tx.blocking_send(event("gap", m, false, false));
                        }
                        if let Some(r) = raw.as_mut() {
                            r.write(&c.frame)?;
                        }
                        total += c.frame.len() as u64;
                        match tx.try_send(SourceMsg::Frame(c.frame)) {
                            Ok(()) => {}
                            // The acquisition cannot wait: the overrun is counted, never hidden.
                            Err(mpsc::error::TrySendError::Full(_)) => {
                                overruns.fetch_add(1, Ordering::Relaxed);
                            }
                            Err(mpsc::error::TrySendError::Closed(_)) => break,
                        }
                    }
                }
            }
            Ok(())
        })();
        if let Some(r) = raw {
            r.finish()?;
        }
        result.map(|_| total)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header(seq: u64, rate: f64, chans: &[&str]) -> FrameHeader {
        let mut h = FrameHeader {
            channels: chans.len() as u32,
            samples: 4,
            sequence: seq,
            first_sample_time_ns: 1_700_000_000_000_000_000 + seq * 4_000_000,
            rate_hz: rate,
            speed_rpm: 1200.0,
            keyphasor_count: 1,
            ..Default::default()
        };
        h.keyphasor_ns[0] = h.first_sample_time_ns + 1;
        for (k, c) in chans.iter().enumerate() {
            h.channel_names[k] = ipc::name_bytes(c);
            h.units[k] = ipc::fixed("m");
        }
        h
    }

    #[test]
    fn frames_become_channel_rows_with_speed_and_marks() {
        let mut c = FrameCheck::default();
        let h = header(0, 1000.0, &["x", "y"]);
        let got = c
            .check(&h, &[1.0, 2.0, 3.0, 4.0, -1.0, -2.0, -3.0, -4.0])
            .unwrap();
        assert_eq!(
            got.frame.samples,
            vec![vec![1.0, 2.0, 3.0, 4.0], vec![-1.0, -2.0, -3.0, -4.0]]
        );
        assert_eq!(
            (got.frame.speed_rpm, got.frame.keyphasor_ns.clone()),
            (1200.0, vec![h.first_sample_time_ns + 1])
        );
        assert_eq!(
            c.shape.as_ref().unwrap().channels[1],
            ChannelInfo {
                name: "y".into(),
                units: "m".into(),
                location: String::new()
            }
        );
    }

    #[test]
    fn a_rate_or_channel_change_is_rejected_naming_both() {
        let mut c = FrameCheck::default();
        c.check(&header(0, 1000.0, &["x", "y"]), &[0.0; 8]).unwrap();
        let e = c
            .check(&header(1, 2000.0, &["x", "y"]), &[0.0; 8])
            .unwrap_err();
        assert!(e.contains("1000 Hz") && e.contains("2000 Hz"), "{e}");
        let e = c
            .check(&header(1, 1000.0, &["x", "z"]), &[0.0; 8])
            .unwrap_err();
        assert!(
            e.contains("x (m), y (m)") && e.contains("x (m), z (m)"),
            "{e}"
        );
        let e = c.check(&header(1, 1000.0, &["x"]), &[0.0; 4]).unwrap_err();
        assert!(e.contains("to [x (m)]"), "{e}");
        // The same channels in another order are mapped by name.
        let got = c
            .check(
                &header(1, 1000.0, &["y", "x"]),
                &[1.0, 1.0, 1.0, 1.0, 2.0, 2.0, 2.0, 2.0],
            )
            .unwrap();
        assert_eq!(got.frame.samples, vec![vec![2.0; 4], vec![1.0; 4]]);
        // The run's shape is unchanged: the right frames still pass.
        assert!(c.check(&header(1, 1000.0, &["x", "y"]), &[0.0; 8]).is_ok());
    }

    #[test]
    fn a_restart_and_lost_frames_are_noticed() {
        let mut c = FrameCheck::default();
        for s in 0..3 {
            let r = c.check(&header(s, 1000.0, &["x"]), &[0.0; 4]).unwrap();
            assert!(r.restarted.is_none() && r.lost.is_none());
        }
        let r = c.check(&header(0, 1000.0, &["x"]), &[0.0; 4]).unwrap();
        assert!(r.restarted.unwrap().contains("after 2"));
        let r = c.check(&header(5, 1000.0, &["x"]), &[0.0; 4]).unwrap();
        assert!(r.lost.unwrap().starts_with("4 frame(s) lost"));
    }

    #[test]
    fn inconsistent_headers_are_errors_naming_the_field() {
        let mut c = FrameCheck::default();
        let e = c
            .check(&header(0, 1000.0, &["x", "y"]), &[0.0; 7])
            .unwrap_err();
        assert!(e.contains("payload of 7 values"), "{e}");
        let mut h = header(0, f64::NAN, &["x"]);
        assert!(c
            .check(&h, &[0.0; 4])
            .unwrap_err()
            .contains("rate_hz = NaN"));
        h.rate_hz = 1000.0;
        h.version = 9;
        assert!(c.check(&h, &[0.0; 4]).unwrap_err().contains("version 9"));
        h.version = ipc::FRAME_VERSION;
        h.keyphasor_count = 1000;
        assert!(c
            .check(&h, &[0.0; 4])
            .unwrap_err()
            .contains("keyphasor_count = 1000"));
        h.keyphasor_count = 0;
        h.channels = 0;
        assert!(c.check(&h, &[]).unwrap_err().contains("0 channels"));
        // None of these fixed the run's shape.
        assert!(c.shape.is_none());
    }
}
