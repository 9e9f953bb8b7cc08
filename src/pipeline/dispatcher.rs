//! The dispatcher: windows out to the worker pool over `rotorwatch/<rig>/window` (header
//! `rotorwatch::WindowV2` plus a slice of every channel's samples, written in place into shared
//! memory), with the backpressure policy.
//!
//! At most `workers.queue_windows` windows are published and not yet judged. Beyond that a
//! window is held (`overflow = "block"`: the windower stops taking frames, so a replay or the
//! twin waits and a live source counts overruns) or dropped and recorded (`"drop_newest"`).
//! [`admit`] is that decision; [`Dispatcher::publish`] the thin iceoryx2 part.

use anyhow::Result;

use crate::config::Overflow;
use crate::ipc::{self, WindowHeader};

use super::windower::Window;

/// What to do with a window that is ready.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Admit {
    Publish,
    /// Keep it until a window is judged.
    Hold,
    /// Skip it and record it as dropped.
    Drop,
}

pub fn admit(in_flight: usize, queue_windows: usize, overflow: Overflow) -> Admit {
    if in_flight < queue_windows {
        Admit::Publish
    } else if overflow == Overflow::Block {
        Admit::Hold
    } else {
        Admit::Drop
    }
}

type WindowPublisher = iceoryx2::port::publisher::Publisher<ipc::Svc, [f32], WindowHeader>;

pub struct Dispatcher {
    publisher: WindowPublisher,
    notifier: iceoryx2::port::notifier::Notifier<ipc::Svc>,
    names: Vec<[u8; ipc::NAME_LEN]>,
    next_seq: u64,
    _node: iceoryx2::node::Node<ipc::Svc>,
}

impl Dispatcher {
    /// The window publisher for `channels` of `samples` each.
    pub fn create(rig: &str, workers: usize, channels: &[String], samples: usize) -> Result<Self> {
        anyhow::ensure!(
            channels.len() <= ipc::MAX_CHANNELS,
            "the source has {} channels; a window carries at most {}",
            channels.len(),
            ipc::MAX_CHANNELS
        );
        let node = ipc::node(&format!("rotorwatch-{rig}-windows"))?;
        let service = ipc::window_service(&node, rig, workers)?;
        let events = ipc::event_service(&node, &ipc::window_service_name(rig))?;
        let publisher = match service
            .publisher_builder()
            .initial_max_slice_len(channels.len() * samples)
            .max_loaned_samples(ipc::WINDOW_LOANS)
            .create()
        {
            Ok(p) => p,
            Err(iceoryx2::port::publisher::PublisherCreateError::ExceedsMaxSupportedPublishers) => {
                anyhow::bail!("{}", already_running(rig))
            }
            Err(e) => return Err(ipc::err("window publisher", e).into()),
        };
        let notifier = events
            .notifier_builder()
            .create()
            .map_err(|e| ipc::err("window notifier", e))?;
        Ok(Self {
            publisher,
            notifier,
            names: channels.iter().map(|c| ipc::name_bytes(c)).collect(),
            next_seq: 0,
            _node: node,
        })
    }

    /// The sequence the next published window gets.
    pub fn next_seq(&self) -> u64 {
        self.next_seq
    }

    /// Publishes `w` as the next window; returns its sequence.
    pub fn publish(&mut self, w: &Window) -> Result<u64> {
        let seq = self.next_seq;
        let mut sample = self
            .publisher
            .loan_slice_uninit(w.data.len())
            .map_err(|e| ipc::err("window loan", e))?;
        let h = sample.user_header_mut();
        h.sequence = seq;
        h.start_time_ns = w.start_ns;
        h.source_start_ns = w.source_start_ns;
        h.rate_hz = w.rate_hz;
        h.speed_rpm = w.speed_rpm;
        h.samples = w.n as u32;
        h.channels = self.names.len() as u32;
        h.keyphasor_count = w.marks.len().min(ipc::MAX_KEYPHASOR) as u32;
        h.keyphasor_ns[..h.keyphasor_count as usize]
            .copy_from_slice(&w.marks[..h.keyphasor_count as usize]);
        h.marks_from_speed = u32::from(w.marks_from_speed);
        h.channel_names[..self.names.len()].copy_from_slice(&self.names);
        let sample = sample.write_from_slice(&w.data);
        sample.send().map_err(|e| ipc::err("window send", e))?;
        let _ = self.notifier.notify();
        self.next_seq += 1;
        Ok(seq)
    }
}

/// What a second daemon for a running rig is told.
pub fn already_running(rig: &str) -> String {
    let pid = crate::ipc::running_daemon_pid(rig);
    match pid {
        Some(p) => format!(
            "rig '{rig}' is already running (pid {p}); stop it first or choose another --rig"
        ),
        None => format!("rig '{rig}' is already running; stop it first or choose another --rig"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn windows_are_held_or_dropped_only_when_the_queue_is_full() {
        assert_eq!(admit(3, 4, Overflow::Block), Admit::Publish);
        assert_eq!(admit(4, 4, Overflow::Block), Admit::Hold);
        assert_eq!(admit(4, 4, Overflow::DropNewest), Admit::Drop);
        assert_eq!(admit(0, 1, Overflow::DropNewest), Admit::Publish);
    }
}
