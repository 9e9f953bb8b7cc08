//! The runtime: stages built from the configuration, supervised, drained on shutdown.
//!
//! ```text
//! source thread --(ringbuf SPSC per channel + frame metadata)--> windower (tokio task)
//!   --(iceoryx2 rotorwatch/<rig>/window, zero-copy)--> N worker threads (CEEMDAN-CWT per
//!   channel: the work unit is one channel of one window)
//!   --(tokio mpsc)--> results task: in-order tracker, results.mcap, rotorwatch/<rig>/alert
//! ```
//! - Backpressure: at most `workers.queue_windows` windows are published and unfinished; beyond
//!   that the windower waits (`overflow = "block"`, the source then blocks on its full ring) or
//!   skips the window and records it as dropped (`"drop_newest"`). Nothing is lost untraced.
//! - Supervision: a worker's panic is caught per window (the window is recorded as failed); a
//!   worker busy longer than `workers.stall_timeout_s` has its window recorded as failed and is
//!   replaced (the stalled thread's late result is discarded); a worker thread that dies is
//!   replaced.
//! - Shutdown (SIGINT/SIGTERM): the source stops, in-flight windows drain (at most
//!   [`DRAIN_TIMEOUT`]; the rest are recorded as failed), MCAP files are finished, the baseline
//!   is saved. SIGUSR1 resets latched alarms.

pub mod app;
pub mod replay;
mod worker;

pub use app::{run, RunSpec, SourceSpec, Summary};

/// Longest wait for in-flight windows after a shutdown signal.
pub const DRAIN_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(7);
