//! rotorwatch: live shaft-crack monitoring for rotating machinery with CEEMDAN-CWT.
//!
//! A breathing transverse crack adds a twice-per-revolution (2X) component to a rotor's
//! vibration. rotorwatch decomposes each window with CEEMDAN, picks the modes that carry the
//! rotor's own motion and tracks their 2X against a healthy baseline.
//!
//! # Layout
//! - [`dsp`]: pure numeric kernels (splines, extrema, EMD, CEEMDAN, statistics, test signals).
//!   No I/O, no logging, no runtime crates; planned once and run many times.
//! - [`units`]: a channel's physical units, SI scale and printed prefix (um, mm/s, g).
//! - [`source`]: the sample-source trait (frames of all channels, speed, keyphasor) ingest reads.
//! - [`sigfile`]: plain signal files in and NumPy arrays out (raw f32, CSV, WAV, .npy).
//! - [`plot`]: PNG figures (scalograms) with an embedded font.
//! - [`recording`]: the MCAP recording format (CDR sample blocks), writer and streaming reader.
//! - [`config`]: the daemon configuration (TOML), one validation path.
//! - [`ranges`]: documented ranges of numeric keys, checked and printed from one table.
//! - [`ipc`]: iceoryx2 services, the window and alert message layouts (public contract).
//! - [`pipeline`]: the runtime (source thread, windower, worker pool, results and alerts).
//! - [`monitor`]: pure baseline and alarm state machines (observation in, decision out).
//! - [`twin`]: pure finite-element digital twin of the double-disk rotor on ball bearings.

// Numeric code reads `!(x > 0.0)` on purpose (NaN fails the check) and indexes several
// arrays by one loop counter where an iterator chain would hide the maths.
#![allow(clippy::neg_cmp_op_on_partial_ord, clippy::needless_range_loop)]

pub mod config;
pub mod dsp;
pub mod ipc;
pub mod monitor;
pub mod pipeline;
pub mod plot;
pub mod ranges;
pub mod recording;
pub mod sigfile;
pub mod source;
pub mod twin;
pub mod units;
