//! Everything iceoryx2: service names, the `#[repr(C)]` message layouts (a public contract for
//! other processes), and the one place each service's QoS is defined so both sides agree.
//!
//! Services of rig `<rig>`:
//! - `rotorwatch/<rig>/frames` (publish-subscribe, header [`FrameHeader`] `rotorwatch::FrameV1`
//!   and a slice of f32, buffer [`FRAME_BUFFER`]) plus an event service of the same name: the live
//!   input, published by any acquisition process (`rotorwatch feed`, `examples/daq_publisher.py`),
//!   with a ready handshake on `rotorwatch/<rig>/frames/ready` (see [`FRAME_HELLO`]).
//! - `rotorwatch/<rig>/window` (publish-subscribe, header [`WindowHeader`] `rotorwatch::WindowV2`
//!   and a slice of f32 sized for the rig's channels, history [`WINDOW_HISTORY`], buffer
//!   [`WINDOW_BUFFER`], at most [`MAX_WORKERS`] + 2 subscribers) plus an event service of the same
//!   name notified after each window: one 4 s window of every channel of the rig, zero-copy.
//! - `rotorwatch/<rig>/alert` (publish-subscribe, [`AlertMsg`], type name `rotorwatch::AlertV2`,
//!   history [`ALERT_HISTORY`] for late joiners) plus an event service of the same name.
//!
//! All ports are `ipc_threadsafe` (Send), which interoperates with plain `ipc` and with the
//! iceoryx2 Python package. Nodes are built with signal handling disabled: the daemon's tokio
//! runtime owns SIGINT/SIGTERM.

use iceoryx2::prelude::*;

pub type Svc = ipc_threadsafe::Service;

/// Channels a window or a frame carries at most.
pub const MAX_CHANNELS: usize = 32;
/// Samples per channel a window carries at most.
pub const MAX_SAMPLES: usize = 32768;
/// Keyphasor marks a window carries at most (1024 in 4 s is 15 360 rpm).
pub const MAX_KEYPHASOR: usize = 1024;
/// Keyphasor marks a frame carries at most.
pub const MAX_FRAME_KEYPHASOR: usize = 256;
/// Samples per channel a frame carries at most.
pub const MAX_FRAME_SAMPLES: usize = 65536;
pub const NAME_LEN: usize = 32;
pub const UNITS_LEN: usize = 16;
/// Alerts kept for subscribers that join late.
pub const ALERT_HISTORY: usize = 256;
/// Window buffer per subscriber (the in-flight bound, `workers.queue_windows`, is enforced
/// before publishing and may not exceed it).
pub const WINDOW_BUFFER: usize = 8;
/// Windows kept for a subscriber that joins late: a replacement worker picks up the windows its
/// stalled predecessor had queued.
pub const WINDOW_HISTORY: usize = 8;
pub const MAX_WORKERS: usize = 8;
/// Frames a daemon's live subscriber buffers (8 s of 125 ms frames).
pub const FRAME_BUFFER: usize = 64;
/// Version field of [`FrameHeader`].
pub const FRAME_VERSION: u32 = 1;

/// The header of one window of every channel (`rotorwatch::WindowV2`); the payload is a slice of
/// f32, channel-major: `channels x samples` values, channel k at `[k * samples, (k + 1) * samples)`,
/// in the units of the source (m for displacement, m/s^2 or g for acceleration).
/// Layout (little-endian, 8-byte aligned, 9 272 bytes): sequence u64 (per run, from 0),
/// start_time_ns u64 (time of the first sample on the source clock: Unix ns for a live source,
/// the recording's clock for a replay, from 0 for the twin), source_start_ns u64 (time of the
/// source's first sample, same clock), rate_hz f64, speed_rpm f64 (mean over the window; 0 if
/// unknown), samples u32 (per channel, at most [`MAX_SAMPLES`]), channels u32 (at most
/// [`MAX_CHANNELS`]), keyphasor_count u32, marks_from_speed u32 (1: the marks are derived from the frames' speed,
/// no keyphasor, their origin arbitrary), keyphasor_ns [u64; 1024] (marks inside
/// the window, same clock), channel_names [[u8; 32]; 32] (NUL-padded UTF-8).
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("rotorwatch::WindowV2")]
pub struct WindowHeader {
    pub sequence: u64,
    pub start_time_ns: u64,
    pub source_start_ns: u64,
    pub rate_hz: f64,
    pub speed_rpm: f64,
    pub samples: u32,
    pub channels: u32,
    pub keyphasor_count: u32,
    pub marks_from_speed: u32,
    pub keyphasor_ns: [u64; MAX_KEYPHASOR],
    pub channel_names: [[u8; NAME_LEN]; MAX_CHANNELS],
}

impl Default for WindowHeader {
    fn default() -> Self {
        Self {
            sequence: 0,
            start_time_ns: 0,
            source_start_ns: 0,
            rate_hz: 0.0,
            speed_rpm: 0.0,
            samples: 0,
            channels: 0,
            keyphasor_count: 0,
            marks_from_speed: 0,
            keyphasor_ns: [0; MAX_KEYPHASOR],
            channel_names: [[0; NAME_LEN]; MAX_CHANNELS],
        }
    }
}

/// The header of one acquisition frame (`rotorwatch::FrameV1`), the live input's public contract:
/// any acquisition process publishes these on `rotorwatch/<rig>/frames`. The payload is a slice
/// of f32, channel-major: `channels x samples` values, channel k at `[k * samples, (k + 1) *
/// samples)`, in the channel's `units`.
/// Layout (little-endian, 8-byte aligned, 4 656 bytes):
/// - version u32 (= 1), channels u32 (1..=32), samples u32 (per channel, 1..=65536),
///   keyphasor_count u32 (0..=256);
/// - sequence u64 (per publisher, from 0, +1 per frame; a publisher that restarts starts again at 0);
/// - first_sample_time_ns u64 (time of the first sample, ns since the Unix epoch; sample i of the
///   frame is at first_sample_time_ns + i / rate_hz);
/// - rate_hz f64 (samples per second per channel, the same for every channel);
/// - speed_rpm f64 (mean shaft speed over the frame; 0 or NaN if the DAQ has no speed input);
/// - keyphasor_ns [u64; 256] (once-per-revolution marks inside the frame, same clock; the first
///   `keyphasor_count` are meaningful);
/// - channel_names [[u8; 32]; 32], units [[u8; 16]; 32] ("m", "m/s^2", "g"), locations
///   [[u8; 32]; 32] (all NUL-padded UTF-8; the first `channels` rows are meaningful).
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("rotorwatch::FrameV1")]
pub struct FrameHeader {
    pub version: u32,
    pub channels: u32,
    pub samples: u32,
    pub keyphasor_count: u32,
    pub sequence: u64,
    pub first_sample_time_ns: u64,
    pub rate_hz: f64,
    pub speed_rpm: f64,
    pub keyphasor_ns: [u64; MAX_FRAME_KEYPHASOR],
    pub channel_names: [[u8; NAME_LEN]; MAX_CHANNELS],
    pub units: [[u8; UNITS_LEN]; MAX_CHANNELS],
    pub locations: [[u8; NAME_LEN]; MAX_CHANNELS],
}

impl Default for FrameHeader {
    fn default() -> Self {
        Self {
            version: FRAME_VERSION,
            channels: 0,
            samples: 0,
            keyphasor_count: 0,
            sequence: 0,
            first_sample_time_ns: 0,
            rate_hz: 0.0,
            speed_rpm: 0.0,
            keyphasor_ns: [0; MAX_FRAME_KEYPHASOR],
            channel_names: [[0; NAME_LEN]; MAX_CHANNELS],
            units: [[0; UNITS_LEN]; MAX_CHANNELS],
            locations: [[0; NAME_LEN]; MAX_CHANNELS],
        }
    }
}

// Alert kind and level codes ([`AlertMsg::kind`], [`AlertMsg::level`]) are the vocabulary's:
// [`crate::monitor::vocabulary`].

/// One alert with its evidence. Layout (216 bytes, 8-byte aligned): sequence u64 (per run, from
/// 1), window_seq u64, decision_time_ns u64 (wall-clock Unix time the decision was made),
/// data_time_ns u64 (end of the window it is about, on the source clock: Unix ns for live and
/// twin sources, the recording's clock for a replay), then f64: start_s, end_s (window time
/// range from the start of the source), rpm, amp_1x, amp_2x (m), phase_2x_deg,
/// baseline_2x (m), baseline_2x_phase_deg, deviation (|2X - baseline| m), radius (alert radius
/// m), ratio (2X/1X), fft_2x (raw FFT 2X, m); then imfs [u8; 16] (rotor-band IMFs, numbered
/// from 1), imf_count u8, kind u8 and level u8 (codes of [`crate::monitor::vocabulary`]), voted u8 (1: the x/y vote
/// of two channels), defect u8 (a `bearing` alert's defect: 0 none, 1 outer race, 2 inner
/// race, 3 rolling element, 4 cage), cause u8 (a raised alert's first-ranked cause: 0 none,
/// 1 crack, 2 misalignment, 3 unbalance), _pad [u8; 2], channel [u8; 32], rig [u8; 32]
/// (NUL-padded). Built from
/// `pipeline::alert::Alert`, the one alert type.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("rotorwatch::AlertV2")]
pub struct AlertMsg {
    pub sequence: u64,
    pub window_seq: u64,
    pub decision_time_ns: u64,
    pub data_time_ns: u64,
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
    pub voted: u8,
    /// Bearing defect of a `bearing` alert: 0 none, 1 outer race, 2 inner race, 3 rolling
    /// element, 4 cage.
    pub defect: u8,
    /// A raised alert's first-ranked cause: 0 none, 1 crack, 2 misalignment, 3 unbalance (a
    /// former pad byte, so consumers of the earlier layout read on unchanged).
    pub cause: u8,
    pub _pad: [u8; 2],
    pub channel: [u8; NAME_LEN],
    pub rig: [u8; NAME_LEN],
}

/// [`AlertMsg`]'s fields in order, as (name, C type, count): what a consumer in another
/// language mirrors (examples/alert_vocabulary.json carries it to Python). A test checks every
/// offset and size against the struct.
pub const ALERT_MSG_LAYOUT: &[(&str, &str, usize)] = &[
    ("sequence", "uint64", 1),
    ("window_seq", "uint64", 1),
    ("decision_time_ns", "uint64", 1),
    ("data_time_ns", "uint64", 1),
    ("start_s", "double", 1),
    ("end_s", "double", 1),
    ("rpm", "double", 1),
    ("amp_1x", "double", 1),
    ("amp_2x", "double", 1),
    ("phase_2x_deg", "double", 1),
    ("baseline_2x", "double", 1),
    ("baseline_2x_phase_deg", "double", 1),
    ("deviation", "double", 1),
    ("radius", "double", 1),
    ("ratio", "double", 1),
    ("fft_2x", "double", 1),
    ("imfs", "uint8", 16),
    ("imf_count", "uint8", 1),
    ("kind", "uint8", 1),
    ("level", "uint8", 1),
    ("voted", "uint8", 1),
    ("defect", "uint8", 1),
    ("cause", "uint8", 1),
    ("_pad", "uint8", 2),
    ("channel", "uint8", NAME_LEN),
    ("rig", "uint8", NAME_LEN),
];

const _: () = assert!(std::mem::size_of::<AlertMsg>() == 216);
const _: () = assert!(
    std::mem::size_of::<WindowHeader>() == 56 + 8 * MAX_KEYPHASOR + NAME_LEN * MAX_CHANNELS
);
const _: () = assert!(
    std::mem::size_of::<FrameHeader>()
        == 48 + 8 * MAX_FRAME_KEYPHASOR + (2 * NAME_LEN + UNITS_LEN) * MAX_CHANNELS
);

/// NUL-padded fixed-width name (cut at a character boundary if longer).
pub fn name_bytes(s: &str) -> [u8; NAME_LEN] {
    fixed(s)
}

/// NUL-padded fixed-width UTF-8 of `s`, cut at a character boundary to fit.
pub fn fixed<const N: usize>(s: &str) -> [u8; N] {
    let mut b = [0u8; N];
    let mut n = s.len().min(N);
    while !s.is_char_boundary(n) {
        n -= 1;
    }
    b[..n].copy_from_slice(&s.as_bytes()[..n]);
    b
}

/// True when the NUL-padded name `b` is `name` (no allocation, unlike [`name_str`]).
pub fn name_is(b: &[u8], name: &str) -> bool {
    let end = b.iter().position(|&c| c == 0).unwrap_or(b.len());
    &b[..end] == name.as_bytes()
}

pub fn name_str(b: &[u8]) -> String {
    let end = b.iter().position(|&c| c == 0).unwrap_or(b.len());
    String::from_utf8_lossy(&b[..end]).into_owned()
}

pub fn window_service_name(rig: &str) -> String {
    format!("rotorwatch/{rig}/window")
}

pub fn frame_service_name(rig: &str) -> String {
    format!("rotorwatch/{rig}/frames")
}

/// The event a live subscriber notifies once it is connected to a new frame publisher.
pub fn frame_ready_name(rig: &str) -> String {
    format!("rotorwatch/{rig}/frames/ready")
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
    IpcError {
        what: what.into(),
        message: format!("{e:?}"),
    }
}

/// Quietens iceoryx2's own logging unless IOX2_LOG_LEVEL asks for more, and loads the iceoryx2
/// configuration named by [`CONFIG_ENV`] (if set) before any node is built.
pub fn init_logging() -> Result<(), IpcError> {
    set_log_level_from_env_or(LogLevel::Error);
    match std::env::var_os(CONFIG_ENV) {
        // A named configuration that cannot be loaded is an error, never a silent fall-back to
        // iceoryx2's defaults (which would look for another daemon).
        Some(p) => use_config(std::path::Path::new(&p)).map_err(|e| IpcError {
            what: CONFIG_ENV.into(),
            message: e.to_string(),
        }),
        None => Ok(()),
    }
}

/// Environment variable naming the iceoryx2 configuration file every rotorwatch process (and
/// the Python examples) loads: the one the daemon wrote with its private prefix (see
/// [`private_config`]), e.g. /run/rotorwatch/iceoryx2.toml.
pub const CONFIG_ENV: &str = "ROTORWATCH_IPC_CONFIG";

/// Makes `path` this process's iceoryx2 configuration (before any node is built; a second call
/// is ignored by iceoryx2 with a warning).
pub fn use_config(path: &std::path::Path) -> Result<(), IpcError> {
    let s = path
        .to_str()
        .ok_or_else(|| err(path.display().to_string(), "not UTF-8"))?;
    let fp =
        FilePath::new(s.as_bytes()).map_err(|e| err(format!("{s}: iceoryx2 config path"), e))?;
    Config::setup_global_config_from_file(&fp).map_err(|e| {
        err(
            format!("{s}: iceoryx2 config (not readable or not an iceoryx2 config)"),
            e,
        )
    })?;
    Ok(())
}

/// The daemon's private iceoryx2 configuration: `base` (a file, or iceoryx2's defaults) with
/// its prefix made unique to this start (`<prefix><16 hex>_`), so no other local user can
/// create, before the service starts, a segment it would have to open (iceoryx2 creates its
/// global management segment mode 0666 whoever asks first). Written to `runtime` (0640, in a
/// directory made 0750) for the consumers, then used by this process. Returns the prefix.
pub fn private_config(
    base: Option<&std::path::Path>,
    runtime: &std::path::Path,
) -> Result<String, IpcError> {
    let mut c = match base {
        Some(b) => {
            let s = b
                .to_str()
                .ok_or_else(|| err(b.display().to_string(), "not UTF-8"))?;
            Config::from_file(&FilePath::new(s.as_bytes()).map_err(|e| err(s, e))?)
                .map_err(|e| err(format!("{s}: iceoryx2 config"), e))?
        }
        None => Config::default(),
    };
    let mut rnd = [0u8; 8];
    std::fs::File::open("/dev/urandom")
        .and_then(|mut f| std::io::Read::read_exact(&mut f, &mut rnd))
        .map_err(|e| err("/dev/urandom", e))?;
    let prefix = format!(
        "{}{}_",
        c.global.prefix,
        rnd.iter().map(|b| format!("{b:02x}")).collect::<String>()
    );
    c.global.prefix = FileName::new(prefix.as_bytes())
        .map_err(|e| err(format!("iceoryx2 prefix {prefix}"), e))?;
    // The root path (static service files, node directories) must be ours too.
    let root = std::path::PathBuf::from(c.global.root_path().to_string());
    for d in [
        runtime.parent().unwrap_or(std::path::Path::new(".")),
        root.as_path(),
    ] {
        std::fs::create_dir_all(d).map_err(|e| err(d.display().to_string(), e))?;
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(d, std::fs::Permissions::from_mode(0o750))
            .map_err(|e| err(format!("{}: chmod 0750", d.display()), e))?;
    }
    let text = toml::to_string(&c).map_err(|e| err("iceoryx2 config", e))?;
    crate::recording::write_atomic(runtime, text.as_bytes())
        .map_err(|e| err(runtime.display().to_string(), e))?;
    use_config(runtime)?;
    Ok(prefix)
}

/// Narrows iceoryx2's global management segment of `prefix` (created 0666) to 0600 once this
/// process has built its first node: no other user can then write the node counter in it.
pub fn tighten_global_segment(prefix: &str) -> Result<(), IpcError> {
    use std::os::unix::fs::{MetadataExt, PermissionsExt};
    let Ok(entries) = std::fs::read_dir("/dev/shm") else {
        return Ok(());
    };
    for e in entries.filter_map(|e| e.ok()) {
        let name = e.file_name().to_string_lossy().into_owned();
        if name.starts_with(prefix) && name.ends_with(".global_mgmt") {
            let p = e.path();
            let m = std::fs::metadata(&p).map_err(|x| err(p.display().to_string(), x))?;
            // SAFETY: geteuid has no preconditions.
            let me = unsafe { libc::geteuid() };
            if m.uid() != me {
                return Err(err(
                    p.display().to_string(),
                    format!("owned by uid {}, not this service (uid {me})", m.uid()),
                ));
            }
            std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o600))
                .map_err(|x| err(format!("{}: chmod 0600", p.display()), x))?;
        }
    }
    Ok(())
}

pub fn node(name: &str) -> Result<Node<Svc>, IpcError> {
    let n: NodeName = name
        .try_into()
        .map_err(|e| err(format!("node name {name}"), e))?;
    NodeBuilder::new()
        .name(&n)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Svc>()
        .map_err(|e| err("create node", e))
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
    s.try_into()
        .map_err(|e| err(format!("service name {s}"), e))
}

pub type WindowService =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<Svc, [f32], WindowHeader>;
pub type FrameService =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<Svc, [f32], FrameHeader>;
pub type AlertService =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<Svc, AlertMsg, ()>;
pub type EventService = iceoryx2::service::port_factory::event::PortFactory<Svc>;

/// The window service of a daemon with `workers` workers, with its QoS defined here only. Room
/// for twice the workers' subscribers: a replacement subscribes while the stalled worker it
/// replaces still holds its port. Shared memory is preallocated per subscriber slot, so the
/// bound follows the pool, not [`MAX_WORKERS`].
pub fn window_service(
    node: &Node<Svc>,
    rig: &str,
    workers: usize,
) -> Result<WindowService, IpcError> {
    node.service_builder(&service_name(&window_service_name(rig))?)
        .publish_subscribe::<[f32]>()
        .user_header::<WindowHeader>()
        .max_publishers(1)
        .max_subscribers(2 * workers.max(1))
        .subscriber_max_buffer_size(WINDOW_BUFFER)
        .subscriber_max_borrowed_samples(1)
        .history_size(WINDOW_HISTORY)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(|e| err(window_service_name(rig), e))
}

/// Loans the window publisher holds at most (the window being written and one spare).
pub const WINDOW_LOANS: usize = 2;

/// Shared memory the window publisher maps for `workers` workers and windows of `channels` x
/// `samples`, bytes: iceoryx2 preallocates every sample a subscriber slot can buffer or borrow,
/// the history and the publisher's loans, each the header plus the slice. Checked against
/// /dev/shm before the first segment is mapped: tmpfs allocates on first touch, so a segment
/// larger than what is free maps fine and then kills the process with SIGBUS.
pub fn window_shm_bytes(workers: usize, channels: usize, samples: usize) -> u64 {
    let slots = 2 * workers.max(1) * (WINDOW_BUFFER + 1) + WINDOW_HISTORY + WINDOW_LOANS;
    let sample = std::mem::size_of::<WindowHeader>() + 4 * channels * samples;
    (slots * sample) as u64
}

/// Shared memory of the alert publisher and the services' management segments, bytes (a
/// generous bound: the alert samples are 208 bytes).
pub const OTHER_SHM_BYTES: u64 = 8 << 20;

/// The live frame service (see [`FrameHeader`]), with its QoS defined here only: a publisher
/// never blocks (a subscriber that falls behind loses its oldest frames, which the daemon sees
/// as a gap in `sequence` and counts); two publishers at most, so a restarted DAQ whose dead
/// predecessor is not yet cleaned up can still connect.
pub fn frame_service(node: &Node<Svc>, rig: &str) -> Result<FrameService, IpcError> {
    node.service_builder(&service_name(&frame_service_name(rig))?)
        .publish_subscribe::<[f32]>()
        .user_header::<FrameHeader>()
        .max_publishers(2)
        .max_subscribers(4)
        .subscriber_max_buffer_size(FRAME_BUFFER)
        .subscriber_max_borrowed_samples(2)
        .history_size(0)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(|e| err(frame_service_name(rig), e))
}

/// Event ids on the frame event service (`rotorwatch/<rig>/frames`, see [`event_service`]): a
/// publisher notifies [`FRAME_HELLO`] every 100 ms until a subscriber answers on
/// `rotorwatch/<rig>/frames/ready` (the subscriber has then connected to it, so no frame is lost
/// at start), then [`FRAME_SENT`] after each frame.
pub const FRAME_SENT: usize = 1;
pub const FRAME_HELLO: usize = 2;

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
        Err(
            iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError::DoesNotExist,
        ) => Ok(None),
        Err(e) => Err(err(alert_service_name(rig), e)),
    }
}

/// The event service paired with a publish-subscribe service of the same name.
pub fn event_service(node: &Node<Svc>, name: &str) -> Result<EventService, IpcError> {
    node.service_builder(&service_name(name)?)
        .event()
        .max_notifiers(4)
        .max_listeners(MAX_WORKERS + 16)
        .open_or_create()
        .map_err(|e| err(format!("{name} (event)"), e))
}

/// The name of the node a daemon of `rig` holds for its whole run.
pub fn daemon_node_name(rig: &str) -> String {
    format!("rotorwatch-{rig}-daemon")
}

/// The pid of a live daemon of `rig`, if one runs on this host.
pub fn running_daemon_pid(rig: &str) -> Option<u32> {
    use iceoryx2::node::NodeView;
    let want = daemon_node_name(rig);
    let mut pid = None;
    let _ = Node::<Svc>::list(Config::global_config(), |state| {
        if let NodeState::Alive(view) = &state {
            if view
                .details()
                .as_ref()
                .is_some_and(|d| d.name().as_str() == want)
            {
                pid = view.id().pid::<Svc>().ok().map(|p| p.value() as u32);
                return CallbackProgression::Stop;
            }
        }
        CallbackProgression::Continue
    });
    pid
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::mem::offset_of;

    #[test]
    fn the_alert_layout_table_is_the_struct() {
        let offsets = [
            offset_of!(AlertMsg, sequence),
            offset_of!(AlertMsg, window_seq),
            offset_of!(AlertMsg, decision_time_ns),
            offset_of!(AlertMsg, data_time_ns),
            offset_of!(AlertMsg, start_s),
            offset_of!(AlertMsg, end_s),
            offset_of!(AlertMsg, rpm),
            offset_of!(AlertMsg, amp_1x),
            offset_of!(AlertMsg, amp_2x),
            offset_of!(AlertMsg, phase_2x_deg),
            offset_of!(AlertMsg, baseline_2x),
            offset_of!(AlertMsg, baseline_2x_phase_deg),
            offset_of!(AlertMsg, deviation),
            offset_of!(AlertMsg, radius),
            offset_of!(AlertMsg, ratio),
            offset_of!(AlertMsg, fft_2x),
            offset_of!(AlertMsg, imfs),
            offset_of!(AlertMsg, imf_count),
            offset_of!(AlertMsg, kind),
            offset_of!(AlertMsg, level),
            offset_of!(AlertMsg, voted),
            offset_of!(AlertMsg, defect),
            offset_of!(AlertMsg, cause),
            offset_of!(AlertMsg, _pad),
            offset_of!(AlertMsg, channel),
            offset_of!(AlertMsg, rig),
        ];
        assert_eq!(offsets.len(), ALERT_MSG_LAYOUT.len());
        let size = |t: &str| match t {
            "uint64" | "double" => 8,
            "uint8" => 1,
            other => panic!("unknown type {other}"),
        };
        // Each field follows the one before with no hidden padding, to the struct's end.
        let mut at = 0;
        for ((name, ty, count), off) in ALERT_MSG_LAYOUT.iter().zip(offsets) {
            assert_eq!(at, off, "{name}");
            at += size(ty) * count;
        }
        assert_eq!(at, std::mem::size_of::<AlertMsg>());
    }
}
