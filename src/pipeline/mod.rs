//! The runtime: stages built from the configuration, wired by [`app`], drained on shutdown.
//!
//! ```text
//! source thread (ingest.rs: twin | replay: sources.rs; live iceoryx2 frames: live.rs)
//!   --(bounded tokio mpsc of frames: the backpressure)--> windower.rs (Windower::step)
//!   --> dispatcher.rs (admission, iceoryx2 rotorwatch/<rig>/window: WindowV2, zero-copy)
//!   --> N worker threads (analyzer.rs: CEEMDAN-CWT per channel, phase-referenced observation;
//!       the work unit is one channel of one window), watched by supervisor.rs
//!   --(tokio mpsc)--> track.rs (Track::step: in-order reassembly, tracker, x/y vote, alerts;
//!       opt-in crack depth alerts from the twin tables the rw-depth thread builds: depth.rs)
//!   --> outputs/ (one Output trait, fanned out by Outputs: results.mcap, alerts.jsonl, the
//!       iceoryx2 alert stream rotorwatch/<rig>/alert, the raw capture; opt-in: the Modbus TCP
//!       plant table, the Foxglove live view, the Zenoh fleet bridge)
//! ```
//! Each stage is a file with a synchronous core and unit tests; `app.rs` builds the stages and
//! runs the one loop (a tokio task) that drives the windower, dispatcher, tracking and outputs;
//! the source and the workers are named OS threads. [`shutdown::Shutdown`] is the one shutdown
//! type: SIGINT/SIGTERM move the run to draining (sources stop, in-flight windows finish within
//! [`DRAIN_TIMEOUT`], the rest are recorded as failed), then stopped (workers leave); MCAP files
//! are finished and the baseline saved. SIGUSR1 resets latched alarms.
//!
//! Stage dependencies run one way, with no circle: ingest -> live -> sources (frames and the raw
//! tap); dispatcher -> windower; analyzer -> supervisor, shutdown; outputs -> track -> analyzer;
//! track -> depth; alert is the leaf every output derives from; app uses them all.

pub mod alert;
pub mod analyzer;
pub mod app;
pub mod depth;
pub mod dispatcher;
pub mod driver;
pub mod files;
pub mod ingest;
pub mod live;
pub mod outputs;
pub mod replay;
pub mod shutdown;
pub mod sources;
pub mod startup;
pub mod storage;
pub mod supervisor;
pub mod track;
pub mod windower;

pub use app::{run, RunSpec, SourceSpec, Summary};
pub use outputs::{fleet, live_view, plant};

/// Longest wait for in-flight windows after a shutdown signal.
pub const DRAIN_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(7);

/// Unix time now, ns.
pub fn unix_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}
