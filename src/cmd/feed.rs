//! `rotorwatch feed`: a separate process that publishes a recording or the twin as live frames
//! on `rotorwatch/<rig>/frames` (`FrameV1`), the stand-in DAQ for tests and demos. A vendor
//! acquisition loop does the same with its own samples (see examples/daq_publisher.py).

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use clap::Args;
use rotorwatch::ipc::{self, FrameHeader};
use rotorwatch::pipeline::replay::ReplaySource;
use rotorwatch::pipeline::unix_ns;
use rotorwatch::source::{Frame, SampleSource};

#[derive(Args, Debug)]
pub struct FeedArgs {
    /// Raw MCAP recording to publish (as `run --replay` reads it).
    #[arg(conflicts_with = "scenario", required_unless_present = "scenario")]
    pub file: Option<PathBuf>,
    /// Twin scenario to publish instead: a file, a name in config/scenarios/, or "default".
    #[arg(long)]
    pub scenario: Option<String>,
    /// Rig name (service rotorwatch/<rig>/frames).
    #[arg(long, default_value = "rig1")]
    pub rig: String,
    /// `realtime`: each frame when its last sample is due; `max`: as fast as possible (a daemon
    /// that falls behind loses frames and counts them).
    #[arg(long, value_enum, default_value = "realtime")]
    pub pace: rotorwatch::config::Pace,
    /// With `--pace realtime`, play this many times faster than real time.
    #[arg(value_parser = super::InRange(0.01, 1000.0), long, default_value_t = 1.0)]
    pub speedup: f64,
    /// Samples per channel per frame.
    #[arg(value_parser = super::InRange(16usize, 65536), long, default_value_t = 1024)]
    pub frame_samples: usize,
    /// Start the recording again at its end (runs until stopped).
    #[arg(long)]
    pub r#loop: bool,
    /// Give up after this long without a subscriber, s (default: wait forever).
    #[arg(value_parser = super::InRange(0.0, 86400.0), long)]
    pub wait_s: Option<f64>,
}

pub fn run(a: FeedArgs) -> Result<()> {
    anyhow::ensure!(
        a.speedup.is_finite() && (0.01..=1000.0).contains(&a.speedup),
        "--speedup must be 0.01..=1000, got {}",
        a.speedup
    );
    anyhow::ensure!(
        (16..=ipc::MAX_FRAME_SAMPLES).contains(&a.frame_samples),
        "--frame-samples must be 16..={}, got {}",
        ipc::MAX_FRAME_SAMPLES,
        a.frame_samples
    );
    if let Some(w) = a.wait_s {
        anyhow::ensure!(
            w.is_finite() && w >= 0.0,
            "--wait-s must be a number of seconds >= 0, got {w}"
        );
    }
    let mut src: Box<dyn SampleSource> = match (&a.file, &a.scenario) {
        (Some(f), _) => Box::new(ReplaySource::open(f, a.frame_samples, a.r#loop)?),
        (None, Some(s)) => {
            let sc = super::run::resolve_scenario(s)?;
            let mut sim =
                rotorwatch::twin::sim::Simulator::new(&sc).context("building the twin")?;
            sim.set_frame_len(a.frame_samples);
            Box::new(sim)
        }
        (None, None) => anyhow::bail!("give a recording or --scenario"),
    };
    let chans = src.channels().to_vec();
    anyhow::ensure!(
        chans.len() <= ipc::MAX_CHANNELS,
        "the source has {} channels; a frame carries at most {}",
        chans.len(),
        ipc::MAX_CHANNELS
    );
    ipc::init_logging()?;
    let node = ipc::node(&format!("rotorwatch-{}-feed-{}", a.rig, std::process::id()))?;
    let service = ipc::frame_service(&node, &a.rig)?;
    let publisher = service
        .publisher_builder()
        .initial_max_slice_len(chans.len() * a.frame_samples)
        .create()
        .map_err(|e| ipc::err("frame publisher", e))?;
    let events = ipc::event_service(&node, &ipc::frame_service_name(&a.rig))?;
    let notifier = events
        .notifier_builder()
        .create()
        .map_err(|e| ipc::err("frame notifier", e))?;
    let ready = ipc::event_service(&node, &ipc::frame_ready_name(&a.rig))?
        .listener_builder()
        .create()
        .map_err(|e| ipc::err("frame ready listener", e))?;

    // Hello until a subscriber has connected to this publisher, so no frame is lost at start.
    let (t_wait, mut said) = (Instant::now(), false);
    loop {
        let _ =
            notifier.notify_with_custom_event_id(iceoryx2::prelude::EventId::new(ipc::FRAME_HELLO));
        let mut answered = false;
        let _ = ready.timed_wait(|_| answered = true, Duration::from_millis(100));
        if answered {
            break;
        }
        if !said {
            said = true;
            eprintln!(
                "waiting for a subscriber of {}",
                ipc::frame_service_name(&a.rig)
            );
        }
        if a.wait_s.is_some_and(|w| t_wait.elapsed().as_secs_f64() > w) {
            anyhow::bail!(
                "no subscriber of {} after {} s",
                ipc::frame_service_name(&a.rig),
                a.wait_s.unwrap_or(0.0)
            );
        }
    }
    eprintln!(
        "publishing {} channel(s) at {} Hz on {}",
        chans.len(),
        src.rate_hz(),
        ipc::frame_service_name(&a.rig)
    );

    // Frames are stamped on the wall clock: sample 0 of the source is now.
    let (epoch0, start) = (unix_ns(), Instant::now());
    let mut header = FrameHeader {
        channels: chans.len() as u32,
        ..Default::default()
    };
    for (k, c) in chans.iter().enumerate() {
        header.channel_names[k] = ipc::name_bytes(&c.name);
        header.units[k] = ipc::fixed(&c.units);
        header.locations[k] = ipc::fixed(&c.location);
    }
    let (mut frame, mut first_ns, mut seq, mut data) = (Frame::default(), None, 0u64, Vec::new());
    while src.next_frame(&mut frame)? {
        let n = frame.len();
        let t0 = *first_ns.get_or_insert(frame.first_sample_time_ns);
        let rel = frame.first_sample_time_ns.saturating_sub(t0);
        if a.pace == rotorwatch::config::Pace::Realtime {
            let due =
                Duration::from_secs_f64((rel as f64 * 1e-9 + n as f64 / frame.rate_hz) / a.speedup);
            if let Some(wait) = due.checked_sub(start.elapsed()) {
                std::thread::sleep(wait);
            }
        }
        header.sequence = seq;
        header.samples = n as u32;
        header.rate_hz = frame.rate_hz;
        header.speed_rpm = frame.speed_rpm;
        header.first_sample_time_ns = epoch0 + rel;
        let marks: Vec<u64> = frame
            .keyphasor_ns
            .iter()
            .map(|&m| epoch0 + m.saturating_sub(t0))
            .take(ipc::MAX_FRAME_KEYPHASOR)
            .collect();
        header.keyphasor_count = marks.len() as u32;
        header.keyphasor_ns[..marks.len()].copy_from_slice(&marks);
        data.clear();
        for s in &frame.samples {
            data.extend_from_slice(s);
        }
        let mut sample = publisher
            .loan_slice_uninit(data.len())
            .map_err(|e| ipc::err("frame loan", e))?;
        *sample.user_header_mut() = header;
        sample
            .write_from_slice(&data)
            .send()
            .map_err(|e| ipc::err("frame send", e))?;
        let _ =
            notifier.notify_with_custom_event_id(iceoryx2::prelude::EventId::new(ipc::FRAME_SENT));
        seq += 1;
    }
    eprintln!("published {seq} frames");
    Ok(())
}
