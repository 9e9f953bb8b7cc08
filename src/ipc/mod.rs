//! Everything iceoryx2: service names, the `#[repr(C)]` message layouts (a public contract for
//! other processes), and the one place each service's QoS is defined so both sides agree.
//!
//! Services of rig `<rig>`:
//! - `rotorwatch/<rig>/window` (publish-subscribe, [`WindowMsg`], type name
//!   `rotorwatch::WindowV1`, history [`WINDOW_HISTORY`], buffer [`WINDOW_BUFFER`], at most
//!   [`MAX_WORKERS`] + 2 subscribers; the publisher preallocates about 53 MB of /dev/shm) plus an event service of the same name notified after
//!   each window: one 4 s window of every channel of the rig, zero-copy.
//! - `rotorwatch/<rig>/alert` (publish-subscribe, [`AlertMsg`], type name `rotorwatch::AlertV1`,
//!   history [`ALERT_HISTORY`] for late joiners) plus an event service of the same name.
//!
//! All ports are `ipc_threadsafe` (Send), which interoperates with plain `ipc` and with the
//! iceoryx2 Python package. Nodes are built with signal handling disabled: the daemon's tokio
//! runtime owns SIGINT/SIGTERM.

use iceoryx2::prelude::*;

pub type Svc = ipc_threadsafe::Service;

pub const MAX_CHANNELS: usize = 4;
pub const MAX_SAMPLES: usize = 32768;
pub const MAX_KEYPHASOR: usize = 1024;
pub const NAME_LEN: usize = 32;
/// Alerts kept for subscribers that join late.
pub const ALERT_HISTORY: usize = 256;
/// Window buffer per subscriber (the in-flight bound, `workers.queue_windows`, is enforced
/// before publishing and may not exceed it).
pub const WINDOW_BUFFER: usize = 8;
/// Windows kept for a subscriber that joins late: a replacement worker picks up the windows its
/// stalled predecessor had queued.
pub const WINDOW_HISTORY: usize = 8;
pub const MAX_WORKERS: usize = 8;

/// One window of all channels. Layout (little-endian, 8-byte aligned, 532 656 bytes):
/// sequence u64, start_time_ns u64 (time of the first sample since the start of the source),
/// rate_hz f64, speed_rpm f64 (mean over the window; 0 if unknown), samples u32 (per channel),
/// channels u32, keyphasor_count u32, _pad0 u32, keyphasor_ns [u64; 1024] (marks inside the
/// window, same clock as start_time_ns), channel_names [[u8; 32]; 4] (NUL-padded UTF-8),
/// data [[f32; 32768]; 4] (channel-major; only the first `samples` of the first `channels` rows
/// are meaningful), in the units of the source (m for displacement, m/s^2 for acceleration).
#[repr(C)]
#[derive(Debug, ZeroCopySend)]
#[type_name("rotorwatch::WindowV1")]
pub struct WindowMsg {
    pub sequence: u64,
    pub start_time_ns: u64,
    pub rate_hz: f64,
    pub speed_rpm: f64,
    pub samples: u32,
    pub channels: u32,
    pub keyphasor_count: u32,
    pub _pad0: u32,
    pub keyphasor_ns: [u64; MAX_KEYPHASOR],
    pub channel_names: [[u8; NAME_LEN]; MAX_CHANNELS],
    pub data: [[f32; MAX_SAMPLES]; MAX_CHANNELS],
}

/// Alert kinds ([`AlertMsg::kind`]).
pub mod kind {
    pub const RAISED: u8 = 1;
    pub const CLEARED: u8 = 2;
    pub const NOT_OK: u8 = 3;
    pub const OK: u8 = 4;
    pub const LEARNED: u8 = 5;
    pub const FAILED_WINDOW: u8 = 6;
}

/// Alert levels ([`AlertMsg::level`]).
pub mod level {
    pub const LEARNING: u8 = 0;
    pub const NORMAL: u8 = 1;
    pub const ALERT: u8 = 2;
    pub const DANGER: u8 = 3;
}

/// One alert with its evidence. Layout (208 bytes, 8-byte aligned): sequence u64 (per run, from
/// 1), window_seq u64, time_ns u64 (Unix time of emission), then f64: start_s, end_s (window time
/// range from the start of the source), rpm, amp_1x, amp_2x (m), phase_2x_deg,
/// baseline_2x (m), baseline_2x_phase_deg, deviation (|2X - baseline| m), radius (alert radius
/// m), ratio (2X/1X), fft_2x (raw FFT 2X, m); then imfs [u8; 16] (chosen IMF indices, 0-based),
/// imf_count u8, kind u8, level u8, _pad [u8; 5], channel [u8; 32], rig [u8; 32] (NUL-padded).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("rotorwatch::AlertV1")]
pub struct AlertMsg {
    pub sequence: u64,
    pub window_seq: u64,
    pub time_ns: u64,
    pub start_s: f64,
    pub end_s: f64,
    pub rpm: f64,
    pub amp_1x: f64,
    pub amp_2x: f64,
    pub phase_2x_deg: f64,
    pub baseline_2x: f64,
    pub baseline_2x_phase_deg: f64,
    pub deviation: f64,
    pub radius: f64,
    pub ratio: f64,
    pub fft_2x: f64,
    pub imfs: [u8; 16],
    pub imf_count: u8,
    pub kind: u8,
    pub level: u8,
    pub _pad: [u8; 5],
    pub channel: [u8; NAME_LEN],
    pub rig: [u8; NAME_LEN],
}

const _: () = assert!(std::mem::size_of::<AlertMsg>() == 208);
const _: () = assert!(std::mem::size_of::<WindowMsg>() == 48 + 8 * MAX_KEYPHASOR + NAME_LEN * MAX_CHANNELS + 4 * MAX_SAMPLES * MAX_CHANNELS);

/// NUL-padded fixed-width name.
pub fn name_bytes(s: &str) -> [u8; NAME_LEN] {
    let mut b = [0u8; NAME_LEN];
    let src = s.as_bytes();
    let n = src.len().min(NAME_LEN);
    b[..n].copy_from_slice(&src[..n]);
    b
}

pub fn name_str(b: &[u8]) -> String {
    let end = b.iter().position(|&c| c == 0).unwrap_or(b.len());
    String::from_utf8_lossy(&b[..end]).into_owned()
}

pub fn window_service_name(rig: &str) -> String {
    format!("rotorwatch/{rig}/window")
}

pub fn alert_service_name(rig: &str) -> String {
    format!("rotorwatch/{rig}/alert")
}

#[derive(Debug, thiserror::Error)]
#[error("iceoryx2: {what}: {message}")]
pub struct IpcError {
    pub what: String,
    pub message: String,
}

pub fn err(what: impl Into<String>, e: impl std::fmt::Debug) -> IpcError {
    IpcError { what: what.into(), message: format!("{e:?}") }
}

/// Quietens iceoryx2's own logging unless IOX2_LOG_LEVEL asks for more.
pub fn init_logging() {
    set_log_level_from_env_or(LogLevel::Error);
}

pub fn node(name: &str) -> Result<Node<Svc>, IpcError> {
    let n: NodeName = name.try_into().map_err(|e| err(format!("node name {name}"), e))?;
    NodeBuilder::new().name(&n).signal_handling_mode(SignalHandlingMode::Disabled).create::<Svc>().map_err(|e| err("create node", e))
}

/// Removes the shared memory and files of nodes whose processes died (kill -9). Returns how many.
pub fn clean_stale() -> usize {
    let mut dead = Vec::new();
    let _ = Node::<Svc>::list(Config::global_config(), |state| {
        if let NodeState::Dead(view) = state {
            dead.push(view);
        }
        CallbackProgression::Continue
    });
    let n = dead.len();
    for view in dead {
        let _ = view.try_remove_stale_resources();
    }
    n
}

fn service_name(s: &str) -> Result<ServiceName, IpcError> {
    s.try_into().map_err(|e| err(format!("service name {s}"), e))
}

pub type WindowService = iceoryx2::service::port_factory::publish_subscribe::PortFactory<Svc, WindowMsg, ()>;
pub type AlertService = iceoryx2::service::port_factory::publish_subscribe::PortFactory<Svc, AlertMsg, ()>;
pub type EventService = iceoryx2::service::port_factory::event::PortFactory<Svc>;

/// The window service, with its QoS defined here only.
pub fn window_service(node: &Node<Svc>, rig: &str) -> Result<WindowService, IpcError> {
    node.service_builder(&service_name(&window_service_name(rig))?)
        .publish_subscribe::<WindowMsg>()
        .max_publishers(1)
        .max_subscribers(MAX_WORKERS + 2)
        .subscriber_max_buffer_size(WINDOW_BUFFER)
        .subscriber_max_borrowed_samples(1)
        .history_size(WINDOW_HISTORY)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(|e| err(window_service_name(rig), e))
}

pub fn alert_service(node: &Node<Svc>, rig: &str) -> Result<AlertService, IpcError> {
    node.service_builder(&service_name(&alert_service_name(rig))?)
        .publish_subscribe::<AlertMsg>()
        .max_publishers(1)
        .max_subscribers(16)
        .subscriber_max_buffer_size(ALERT_HISTORY)
        .history_size(ALERT_HISTORY)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(|e| err(alert_service_name(rig), e))
}

/// Opens the alert service only if it exists (consumers wait for the daemon).
pub fn open_alert_service(node: &Node<Svc>, rig: &str) -> Result<Option<AlertService>, IpcError> {
    match node
        .service_builder(&service_name(&alert_service_name(rig))?)
        .publish_subscribe::<AlertMsg>()
        .subscriber_max_buffer_size(ALERT_HISTORY)
        .history_size(ALERT_HISTORY)
        .enable_safe_overflow(true)
        .open()
    {
        Ok(s) => Ok(Some(s)),
        Err(iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError::DoesNotExist) => Ok(None),
        Err(e) => Err(err(alert_service_name(rig), e)),
    }
}

/// The event service paired with a publish-subscribe service of the same name.
pub fn event_service(node: &Node<Svc>, name: &str) -> Result<EventService, IpcError> {
    node.service_builder(&service_name(name)?).event().max_notifiers(4).max_listeners(MAX_WORKERS + 16).open_or_create().map_err(|e| err(format!("{name} (event)"), e))
}
