//! Ingest: the source thread of a run. It builds the configured source (the twin, a replay or
//! the live frames), reports the source's channels and rate (a live source knows them only with
//! its first frame), takes its raw.mcap tap, then runs [`super::sources::drive`] or
//! [`LiveSource::run`] until the source ends or the run drains.

use std::path::PathBuf;
use std::sync::atomic::AtomicU64;
use std::sync::Arc;
use std::time::Duration;

use anyhow::{Context, Result};
use tokio::sync::mpsc;

use super::live::LiveSource;
use super::shutdown::Shutdown;
use super::sources::{drive, RawTap, SourceMsg};
use crate::config::DaemonConfig;
use crate::source::{ChannelInfo, SampleSource};

/// Where the samples come from.
pub enum SourceSpec {
    Twin(Box<crate::twin::scenario::Scenario>),
    Replay(PathBuf),
    Live,
}

pub type SourceThread = std::thread::JoinHandle<Result<u64>>;
/// The source's channels and rate, once known (a live source's first frame).
pub type ShapeReceiver = tokio::sync::oneshot::Receiver<Result<(Vec<ChannelInfo>, f64)>>;
/// Where the run hands the source thread its raw recording's tap, once its files exist.
pub type RawTapSender = std::sync::mpsc::Sender<Option<RawTap>>;

/// Starts the source thread of `spec`; it reports its channels and rate, then waits for its raw tap.
pub fn spawn(
    spec: SourceSpec,
    cfg: &DaemonConfig,
    shutdown: Shutdown,
    tx: mpsc::Sender<SourceMsg>,
    overruns: Arc<AtomicU64>,
) -> Result<(SourceThread, ShapeReceiver, RawTapSender)> {
    let (shape_tx, shape_rx) = tokio::sync::oneshot::channel();
    let (raw_tx, raw_rx) = std::sync::mpsc::channel::<Option<RawTap>>();
    let (frame_samples, looping, pace, rig, timeout) = (
        cfg.source.frame_samples,
        cfg.source.loop_replay,
        cfg.source.pace,
        cfg.daemon.rig.clone(),
        Duration::from_secs_f64(cfg.source.live_timeout_s),
    );
    let h =
        std::thread::Builder::new()
            .name("rw-source".into())
            .spawn(move || -> Result<u64> {
                let finite: Box<dyn SampleSource + Send> = match spec {
                    SourceSpec::Twin(sc) => {
                        let mut sim =
                            crate::twin::sim::Simulator::new(&sc).context("building the twin")?;
                        sim.set_frame_len(frame_samples);
                        // Acquisition time: the twin's samples are on Unix time from now, whole ms.
                        sim.set_epoch_ns(super::unix_ns() / 1_000_000 * 1_000_000);
                        Box::new(sim)
                    }
                    SourceSpec::Replay(p) => Box::new(super::replay::ReplaySource::open(
                        &p,
                        frame_samples,
                        looping,
                    )?),
                    SourceSpec::Live => {
                        let Some(live) = LiveSource::open(&rig, &shutdown)? else {
                            return Ok(0);
                        };
                        let _ = shape_tx
                            .send(Ok((live.shape().channels.clone(), live.shape().rate_hz)));
                        let raw = raw_rx.recv().ok().flatten();
                        return live.run(tx, shutdown, timeout, overruns, raw);
                    }
                };
                let _ = shape_tx.send(Ok((finite.channels().to_vec(), finite.rate_hz())));
                let raw = raw_rx.recv().ok().flatten();
                drive(finite, pace, tx, shutdown, raw)
            })?;
    Ok((h, shape_rx, raw_tx))
}
