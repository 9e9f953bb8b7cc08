//! The daemon's configuration (config/rotorwatch.toml): one struct per section, defaults for
//! every key, unknown keys rejected, and [`DaemonConfig::validate`] as the single validation path
//! that both `rotorwatch check-config` and start-up use.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::dsp::ceemdan::{CeemdanConfig, Formulation};
use crate::dsp::emd::{SiftConfig, StopRule};
use crate::dsp::orders::Ridge;
use crate::monitor::TrackerConfig;
use crate::ranges::{int, real, KeyError, KeyRange};

#[derive(Default, Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DaemonConfig {
    pub daemon: DaemonSection,
    pub source: SourceSection,
    pub window: WindowSection,
    pub analysis: AnalysisSection,
    pub workers: WorkersSection,
    pub recording: RecordingSection,
    pub tracker: TrackerConfig,
    /// Bearing-defect analysis and its judgement (see `monitor::bearing`).
    pub bearing: crate::monitor::BearingRules,
    /// Machine state, run-ups and coast-downs (see `monitor::transient`).
    pub transient: crate::monitor::transient::TransientConfig,
    pub display: DisplaySection,
    pub plant: PlantSection,
    pub live: LiveSection,
    pub fleet: FleetSection,
    /// Crack depth from the twin for raised crack alerts (see `pipeline::depth`).
    pub depth: crate::monitor::depth::DepthSection,
    /// Alerts and status to an MQTT broker (see `pipeline::outputs::mqtt`).
    pub mqtt: MqttSection,
}

/// The address a listener key names: "PORT" is on loopback, "HOST:PORT" where it says.
pub fn listen_addr(key: &str, s: &str) -> Result<std::net::SocketAddr, String> {
    let t = s.trim();
    if let Ok(port) = t.parse::<u16>() {
        return Ok(std::net::SocketAddr::from(([127, 0, 0, 1], port)));
    }
    t.parse()
        .map_err(|e| format!("{key} = {s:?}: not a port or HOST:PORT address ({e})"))
}

/// Live view for Foxglove (opt-in).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LiveSection {
    /// Foxglove WebSocket server: "" (off, the default), a port ("8765": on loopback) or
    /// HOST:PORT. It publishes the topics of results.mcap with the same schemas while the run goes.
    pub foxglove_ws: String,
    /// The raw waveform on `/waveform/<ch>`, decimated to about this rate, Hz (the nearest whole
    /// factor of the source rate); 0: not sent.
    pub waveform_hz: f64,
}

impl Default for LiveSection {
    fn default() -> Self {
        Self {
            foxglove_ws: String::new(),
            waveform_hz: 1024.0,
        }
    }
}

/// Outputs for a plant's control system (see `pipeline::plant` for the register map).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlantSection {
    /// Modbus TCP server: "" (off, the default), a port ("5020": on loopback) or HOST:PORT
    /// ("0.0.0.0:502" listens on every interface: only where the network is the plant's).
    pub modbus_tcp: String,
    /// Modbus connections served at once; more are refused at accept (a PLC or SCADA poller
    /// holds one or two).
    pub max_connections: u32,
}

impl Default for PlantSection {
    fn default() -> Self {
        Self {
            modbus_tcp: String::new(),
            max_connections: 16,
        }
    }
}

/// The fleet bridge (opt-in): alerts, orders, status and liveliness over Zenoh (see
/// `pipeline::fleet` for the key expressions).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FleetSection {
    /// The site the rig belongs to: keys are `rotorwatch/<site>/<daemon.rig>/...`.
    pub site: String,
    /// The Zenoh session; absent: no fleet bridge (the default).
    pub zenoh: Option<ZenohSection>,
}

impl Default for FleetSection {
    fn default() -> Self {
        Self {
            site: "lab".into(),
            zenoh: None,
        }
    }
}

/// A Zenoh session's settings. Nothing listens unless `listen` says so, and multicast scouting
/// (UDP) is off unless turned on: peers are found on the explicit endpoints.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ZenohSection {
    /// "peer" (the default) or "client" (a client needs `connect`: a router or a peer).
    pub mode: String,
    /// Endpoints to connect to, e.g. "tcp/10.0.0.5:7447" or "tls/fleet.example:7448".
    pub connect: Vec<String>,
    /// Endpoints to listen on; a bare port ("7447") is tcp on loopback.
    pub listen: Vec<String>,
    /// A Zenoh configuration file (JSON5): TLS certificates, access control, lease. `mode`,
    /// `connect`, `listen` and scouting here override what it says.
    pub config: String,
    /// Zenoh's multicast scouting (UDP 224.0.0.224:7446): off, endpoints are explicit.
    pub multicast_scouting: bool,
}

impl Default for ZenohSection {
    fn default() -> Self {
        Self {
            mode: "peer".into(),
            connect: vec![],
            listen: vec![],
            config: String::new(),
            multicast_scouting: false,
        }
    }
}

/// Alerts and status to an MQTT broker (opt-in): every alert as its JSON on
/// `rotorwatch/<site>/<rig>/alert` (QoS 1), the daemon's state retained on
/// `rotorwatch/<site>/<rig>/status` (QoS 1; "offline" as the broker's last will).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MqttSection {
    /// The broker: "" (off, the default), a port ("1883": on loopback) or HOST:PORT.
    pub broker: String,
    /// The site in the topics (1-24 of [A-Za-z0-9_-]).
    pub site: String,
    /// The client id; "" is `rotorwatch-<site>-<rig>`.
    pub client_id: String,
    /// A username for the broker; "" logs in anonymously.
    pub username: String,
    /// A file holding the password (its first line), readable by the daemon alone; "" none.
    pub password_file: String,
    /// TLS to the broker, checked against `ca_file` (PEM).
    pub tls: bool,
    pub ca_file: String,
    /// The client's certificate and key (PEM) for mutual TLS; both or neither.
    pub cert_file: String,
    pub key_file: String,
    /// MQTT keep-alive, s.
    pub keep_alive_s: f64,
    /// How often the retained status is refreshed, s.
    pub status_interval_s: f64,
    /// Alerts held while the broker is away or has not acknowledged them; past it the newest
    /// are dropped (and counted in the log).
    pub queue_alerts: usize,
}

impl Default for MqttSection {
    fn default() -> Self {
        Self {
            broker: String::new(),
            site: "lab".into(),
            client_id: String::new(),
            username: String::new(),
            password_file: String::new(),
            tls: false,
            ca_file: String::new(),
            cert_file: String::new(),
            key_file: String::new(),
            keep_alive_s: 30.0,
            status_interval_s: 10.0,
            queue_alerts: 10_000,
        }
    }
}

impl MqttSection {
    /// The broker's host and port: a bare port is on loopback.
    pub fn broker_addr(&self) -> Result<(String, u16), String> {
        let t = self.broker.trim();
        if let Ok(port) = t.parse::<u16>() {
            return Ok(("127.0.0.1".into(), port));
        }
        match t.rsplit_once(':') {
            Some((host, port)) if !host.is_empty() => port
                .parse::<u16>()
                .map(|p| (host.trim_matches(['[', ']']).to_string(), p))
                .map_err(|e| format!("not a port or HOST:PORT ({e})")),
            _ => Err("not a port or HOST:PORT".into()),
        }
    }

    /// The first problem as (key under `mqtt.`, value, reason).
    pub fn check(&self) -> Result<(), KeyError> {
        let bad = |k: &str, v: &str, r: &str| {
            Err(KeyError::new(
                k.to_string(),
                format!("{v:?}"),
                r.to_string(),
            ))
        };
        if self.broker.is_empty() {
            return Ok(());
        }
        if let Err(reason) = self.broker_addr() {
            return bad("broker", &self.broker, &reason);
        }
        if !is_key_chunk(&self.site) {
            return bad(
                "site",
                &self.site,
                "must be 1-24 characters of [A-Za-z0-9_-]",
            );
        }
        if !self.password_file.is_empty() && self.username.is_empty() {
            return bad("password_file", &self.password_file, "needs mqtt.username");
        }
        if self.cert_file.is_empty() != self.key_file.is_empty() {
            return bad(
                "cert_file",
                &self.cert_file,
                "needs mqtt.key_file (both or neither)",
            );
        }
        let files = !self.ca_file.is_empty() || !self.cert_file.is_empty();
        if !self.tls && files {
            return bad(
                "tls",
                "false",
                "ca_file and cert_file are used only with mqtt.tls = true",
            );
        }
        if self.tls && self.ca_file.is_empty() {
            return bad(
                "ca_file",
                "",
                "mqtt.tls needs the broker's CA certificate (PEM)",
            );
        }
        for (k, f) in [
            ("password_file", &self.password_file),
            ("ca_file", &self.ca_file),
            ("cert_file", &self.cert_file),
            ("key_file", &self.key_file),
        ] {
            if !f.is_empty() && !Path::new(f).is_file() {
                return bad(k, f, "no such file");
            }
        }
        Ok(())
    }
}

/// How values are printed for people: messages, the log, the report and figures. JSON records
/// are unaffected (always 0-pk, and they say so).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DisplaySection {
    /// Amplitude convention: "0-pk" (default) or "pk-pk" (twice the 0-pk, the proximity-probe
    /// habit for displacement).
    pub amplitude: crate::units::Amplitude,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DaemonSection {
    /// Names the iceoryx2 services: rotorwatch/<rig>/window, rotorwatch/<rig>/alert.
    pub rig: String,
    /// Parent of the run directories (one per run, named by start time).
    pub out_dir: PathBuf,
    /// Baseline file, kept across runs (default: <out_dir>/../baselines/<rig>.json).
    pub baseline_file: Option<PathBuf>,
    /// How often the baseline is saved while running, s (and always on shutdown).
    pub baseline_save_interval_s: f64,
    /// How often counters are logged and written to results.mcap, s.
    pub counters_interval_s: f64,
    /// iceoryx2 configuration the daemon starts from (root path, prefix); none: iceoryx2's own
    /// lookup (./config/iceoryx2.toml, ~/.config/iceoryx2/, /etc/iceoryx2/, else /tmp/iceoryx2).
    pub ipc_config: Option<PathBuf>,
    /// Where the daemon writes its private iceoryx2 configuration (the prefix made unique to
    /// this start) for consumers (`ROTORWATCH_IPC_CONFIG`); none: the configuration is used as
    /// it is.
    pub ipc_runtime_config: Option<PathBuf>,
}

/// What the run records of its source.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RawMode {
    /// No raw recording.
    Off,
    /// Every sample, into rotating raw files.
    Always,
    /// Only around alerts: the last `recording.pre_alert_s` are kept in memory and written,
    /// with the following `recording.post_alert_s`, when an alert is raised.
    OnAlert,
}

/// The run's files on disk: rotation of the raw and results files, and the disk budget that
/// retention enforces over the run directories under the run's parent directory (oldest raw
/// first; results kept longest; baselines and alerts are never deleted). Sizes in bytes,
/// ages and durations in s; 0 means no limit where noted.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RecordingSection {
    pub raw: RawMode,
    /// A new raw file after this much data time, s, or this many bytes.
    pub raw_rotate_s: f64,
    pub raw_rotate_bytes: u64,
    /// A new results file after this much data time, s, or this many bytes.
    pub results_rotate_s: f64,
    pub results_rotate_bytes: u64,
    /// Raw bytes kept over all runs under the parent directory; oldest raw files are deleted
    /// first (0: no limit).
    pub raw_max_bytes: u64,
    /// Raw files older than this are deleted, s (0: kept).
    pub raw_max_age_s: f64,
    /// Results files older than this are deleted, s (0: kept); alerts are kept in
    /// alerts.jsonl of each run, which is never deleted.
    pub results_max_age_s: f64,
    /// Free space below this on the run's filesystem: oldest raw files are deleted, and
    /// start-up is refused if there is still less.
    pub min_free_bytes: u64,
    /// `raw = "on_alert"`: data kept from before the raised window, and after the alert, s.
    pub pre_alert_s: f64,
    pub post_alert_s: f64,
}

impl Default for RecordingSection {
    fn default() -> Self {
        Self {
            raw: RawMode::Always,
            raw_rotate_s: 3600.0,
            raw_rotate_bytes: 1 << 30,
            results_rotate_s: 86400.0,
            results_rotate_bytes: 1 << 30,
            raw_max_bytes: 50 << 30,
            raw_max_age_s: 7.0 * 86400.0,
            results_max_age_s: 0.0,
            min_free_bytes: 1 << 30,
            pre_alert_s: 60.0,
            post_alert_s: 120.0,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SourceKind {
    /// The digital twin simulator (`source.scenario`).
    Twin,
    /// A raw MCAP recording (`source.replay`).
    Replay,
    /// Frames that an acquisition process publishes on `rotorwatch/<rig>/frames` (`FrameV1`).
    Live,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum Pace {
    /// Deliver samples at the rate they were recorded or simulated.
    Realtime,
    /// As fast as the pipeline takes them (backpressure from the workers).
    Max,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SourceSection {
    pub kind: SourceKind,
    /// Twin scenario: a file, a name in config/scenarios/, or "default" (embedded in the binary).
    pub scenario: String,
    /// Recording to replay (kind = "replay").
    pub replay: Option<PathBuf>,
    pub pace: Pace,
    /// Start a replay again at its end (runs until stopped).
    pub loop_replay: bool,
    /// Samples per source frame (twin and replay).
    pub frame_samples: usize,
    /// A live publisher silent this long turns every channel not-OK (the daemon keeps
    /// waiting), s.
    pub live_timeout_s: f64,
    /// Read the source's keyphasor marks; false ignores them (a failed or erratic probe): the
    /// revolutions of transients then come from the speed channel and every phase is read
    /// against the 1X. The raw recording keeps the marks either way.
    pub keyphasor: bool,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WindowSection {
    pub length_s: f64,
    pub hop_s: f64,
    /// Channels analysed; empty: every channel in metres (displacement).
    pub channels: Vec<String>,
    /// Samples buffered between the source and the windower, s of 8192 Hz frames (see
    /// [`DaemonConfig::ring_frames`]).
    pub ring_capacity_s: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AnalysisSection {
    /// "iceemdan" or "ceemdan".
    pub method: String,
    pub ensemble: usize,
    pub noise: f64,
    /// Sifting stop rule (as `decompose --stop`).
    pub stop: String,
    pub max_sifts: u32,
    /// Fixed IMF count before the residue; 0: as many as the signal has. The default 10 keeps
    /// the rotor band of any speed above about 300 rpm (IMF k of a 4 s window at 8192 Hz centres
    /// near 8192 / 2^(k+2) Hz) and caps the shared noise plan at 10 stages (131 MB instead of
    /// 197 MB for I = 100); IMFs before the cap are the same as without it.
    pub max_imfs: usize,
    pub seed: u64,
    /// Ensemble members in antithetic noise pairs (+w, -w), half the realisations stored; the
    /// ensemble must be even. Off by default (the paper's independent members); see README
    /// "Antithetic noise pairs" for what it was validated on and the trade.
    pub antithetic: bool,
    /// How the CWT ridge of each order is read over the window: "mean" (for a steady line the
    /// same as the FFT) or "median" (robust to impacts and bursts that cover under half the
    /// window; see `rotorwatch study paper --case impacts`).
    pub ridge: Ridge,
    /// Write a scalogram of each window's rotor band to results.mcap.
    pub scalograms: bool,
    /// Integrate acceleration channels (and, for "displacement", velocity channels) in the
    /// frequency domain before the analysis, so their 2X reads like a proximity probe's:
    /// "none" (judged in their own units), "velocity" or "displacement".
    pub integrate: Integrate,
    /// The integration's high-pass corner, Hz: flat above it, zero below half of it (a
    /// raised cosine between); it keeps drift out of the 1 / f gain.
    pub integrate_highpass_hz: f64,
}

pub use crate::units::Integrate;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Overflow {
    /// Hold the source until a worker frees a slot (replays, simulator); a live source's ring
    /// buffer then fills and its overruns are counted.
    Block,
    /// Skip the new window and count it as dropped.
    DropNewest,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WorkersSection {
    /// Worker threads; 0: one per core.
    pub count: usize,
    /// Ensemble threads per worker; count x threads never exceeds the cores.
    pub threads_per_worker: usize,
    /// Windows published but not yet finished, at most (1..=8).
    pub queue_windows: usize,
    pub overflow: Overflow,
    /// A worker busy on one window longer than this is stalled: the window is recorded as
    /// failed and the worker replaced, s.
    pub stall_timeout_s: f64,
}

impl Default for DaemonSection {
    fn default() -> Self {
        Self {
            rig: "rig1".into(),
            out_dir: "recordings/runs".into(),
            baseline_file: None,
            baseline_save_interval_s: 60.0,
            counters_interval_s: 10.0,
            ipc_config: None,
            ipc_runtime_config: None,
        }
    }
}

impl Default for SourceSection {
    fn default() -> Self {
        Self {
            kind: SourceKind::Twin,
            scenario: "default".into(),
            replay: None,
            pace: Pace::Realtime,
            loop_replay: false,
            frame_samples: 1024,
            live_timeout_s: 2.0,
            keyphasor: true,
        }
    }
}

impl Default for WindowSection {
    fn default() -> Self {
        Self {
            length_s: 4.0,
            hop_s: 4.0,
            channels: Vec::new(),
            ring_capacity_s: 16.0,
        }
    }
}

impl Default for AnalysisSection {
    fn default() -> Self {
        Self {
            method: "iceemdan".into(),
            ensemble: 100,
            noise: 0.2,
            stop: "sd:0.1".into(),
            max_sifts: 50,
            max_imfs: 10,
            seed: 1,
            antithetic: false,
            ridge: Ridge::Mean,
            scalograms: true,
            integrate: Integrate::None,
            integrate_highpass_hz: 5.0,
        }
    }
}

impl Default for WorkersSection {
    fn default() -> Self {
        Self {
            count: 0,
            threads_per_worker: 1,
            queue_windows: 4,
            overflow: Overflow::Block,
            stall_timeout_s: 60.0,
        }
    }
}

/// A validated configuration, typed for the runtime: what [`DaemonConfig::validate`] returns and
/// the pipeline takes.
#[derive(Debug, Clone, PartialEq)]
pub struct Settings {
    pub config: DaemonConfig,
    /// The decomposition (method, stop rule, ensemble) with one ensemble thread.
    pub decomposition: CeemdanConfig,
}

impl Settings {
    /// The decomposition with `threads` ensemble threads.
    pub fn ceemdan(&self, threads: usize) -> CeemdanConfig {
        CeemdanConfig {
            threads,
            ..self.decomposition.clone()
        }
    }
}

/// A configuration problem, naming the file, the key and the value.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("{path}: cannot read: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}: {message}")]
    Parse { path: String, message: String },
    #[error("{path}: {key} = {value}: {reason}")]
    Invalid {
        path: String,
        key: String,
        value: String,
        reason: String,
    },
}

/// Every numeric key's documented range (docs/ranges.md is printed from it). Ranges that
/// depend on another key or on the source's rate are checked after these, in
/// [`DaemonConfig::validate`] and at start-up.
pub const RANGES: &[KeyRange] = &[
    real("daemon.baseline_save_interval_s", 0.1, 86400.0, "s"),
    real("daemon.counters_interval_s", 0.1, 86400.0, "s"),
    int("source.frame_samples", 16, 65536),
    real("source.live_timeout_s", 0.1, 3600.0, "s"),
    // At 8192 Hz, 1024..=32768 samples: what the window service carries. A source at another
    // rate is checked at start-up, naming its rate.
    real("window.length_s", 0.125, 4.0, "s"),
    // And at most 4 x window.length_s.
    real("window.hop_s", 0.01, 16.0, "s"),
    // And at least window.length_s + window.hop_s; 600 s of 32 channels at 8192 Hz is 629 MB.
    real("window.ring_capacity_s", 1.0, 600.0, "s"),
    int("analysis.ensemble", 2, 1000),
    real("analysis.noise", 0.001, 2.0, "x std"),
    real("analysis.integrate_highpass_hz", 0.1, 500.0, "Hz"),
    int("analysis.max_sifts", 1, 1000),
    int("analysis.max_imfs", 0, 20),
    int("workers.count", 0, crate::ipc::MAX_WORKERS as u64),
    int("workers.threads_per_worker", 1, 64),
    int("workers.queue_windows", 1, crate::ipc::WINDOW_BUFFER as u64),
    real("workers.stall_timeout_s", 1.0, 86400.0, "s"),
    real("recording.raw_rotate_s", 1.0, 7.0 * 86400.0, "s"),
    int("recording.raw_rotate_bytes", 1 << 20, 1 << 40),
    real("recording.results_rotate_s", 1.0, 366.0 * 86400.0, "s"),
    int("recording.results_rotate_bytes", 1 << 20, 1 << 40),
    int("recording.raw_max_bytes", 0, 1 << 50),
    real("recording.raw_max_age_s", 0.0, 10.0 * 366.0 * 86400.0, "s"),
    real(
        "recording.results_max_age_s",
        0.0,
        100.0 * 366.0 * 86400.0,
        "s",
    ),
    int("recording.min_free_bytes", 0, 1 << 50),
    // At most the 600 s of memory [`crate::pipeline::capture`] budgets per channel.
    real("recording.pre_alert_s", 0.0, 600.0, "s"),
    real("recording.post_alert_s", 0.0, 86400.0, "s"),
    real("tracker.band_rpm", 1.0, 2000.0, "rpm"),
    int("tracker.learn_windows", 2, 1000),
    real("tracker.scatter_factor", 0.0, 100.0, ""),
    real("tracker.rel_radius", 0.0, 10.0, ""),
    real("tracker.abs_radius_m", 0.0, 1e-3, "m"),
    real("tracker.abs_radius_mps", 0.0, 1.0, "m/s"),
    real("tracker.abs_radius_mps2", 0.0, 1000.0, "m/s^2"),
    real("tracker.danger_factor", 1.01, 100.0, ""),
    int("tracker.m", 1, 64),
    int("tracker.n", 1, 64),
    int("tracker.clear_windows", 1, 1000),
    real("tracker.hysteresis", 0.01, 1.0, ""),
    real("tracker.silent_rms_m", 0.0, 1e-3, "m"),
    real("tracker.silent_rms_mps", 0.0, 1.0, "m/s"),
    real("tracker.silent_rms_mps2", 0.0, 1000.0, "m/s^2"),
    real("tracker.min_coherence_2x", 0.0, 0.99, ""),
    real("tracker.min_line_db_2x", 0.0, 60.0, "dB"),
    int("tracker.seq_learn_windows", 4, 10_000),
    int("tracker.seq_max_order", 0, 8),
    real("tracker.seq_rel_sd", 0.0, 1.0, ""),
    real("tracker.seq_abs_fraction", 0.0, 10.0, ""),
    real("tracker.seq_k", 0.0, 100.0, ""),
    real("tracker.seq_h", 0.1, 1e4, ""),
    real("tracker.seq_clip", 0.1, 1e4, ""),
    real("tracker.rel_radius_1x", 0.0, 10.0, ""),
    real("tracker.cause_model_rel", 0.0, 10.0, ""),
    int("plant.max_connections", 1, 1024),
    real("bearing.rise_db", 0.0, 60.0, "dB"),
    real("bearing.sd_factor", 0.0, 100.0, ""),
    real("bearing.min_score_db", 0.0, 60.0, "dB"),
    real("bearing.absolute_db", 0.0, 100.0, "dB"),
    real("bearing.separation_db", 0.0, 60.0, "dB"),
    int("bearing.balls", 3, 200),
    // And less than bearing.pitch_diameter_m.
    real("bearing.ball_diameter_m", 1e-4, 1.0, "m"),
    real("bearing.pitch_diameter_m", 1e-3, 10.0, "m"),
    real("bearing.contact_angle_deg", 0.0, 80.0, "deg"),
    real("transient.stopped_rpm", 0.0, 10000.0, "rpm"),
    real("transient.slow_roll_rpm", 1.0, 20000.0, "rpm"),
    real("transient.transient_rpm_per_s", 0.01, 10000.0, "rpm/s"),
    real("transient.steady_rpm_per_s", 0.0, 10000.0, "rpm/s"),
    real("transient.bin_rpm", 1.0, 1000.0, "rpm"),
    real("transient.min_span_rpm", 0.0, 100000.0, "rpm"),
    real("transient.rel_tolerance", 0.0, 10.0, ""),
    real("transient.abs_tolerance_m", 0.0, 1e-3, "m"),
    real("transient.sigma", 0.0, 100.0, ""),
    int("transient.depart_bins", 1, 1000),
    real("transient.danger_factor", 1.01, 100.0, ""),
    real("transient.first_critical_rpm", 0.0, 200000.0, "rpm"),
    real("live.waveform_hz", 0.0, 100000.0, "Hz"),
    real("mqtt.keep_alive_s", 5.0, 3600.0, "s"),
    real("mqtt.status_interval_s", 1.0, 3600.0, "s"),
    int("mqtt.queue_alerts", 1, 1_000_000),
];

/// Largest window the shared-memory layout carries, samples per channel.
pub const MAX_WINDOW_SAMPLES: usize = crate::ipc::MAX_SAMPLES;

impl DaemonConfig {
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let p = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
            path: p.clone(),
            source,
        })?;
        Self::parse(&text, &p)
    }

    pub fn parse(text: &str, path: &str) -> Result<Self, ConfigError> {
        let c: DaemonConfig = toml::from_str(text).map_err(|e| ConfigError::Parse {
            path: path.into(),
            message: e.to_string(),
        })?;
        c.validate(path)?;
        Ok(c)
    }

    /// Worker count after "0 = one per core", and threads per worker capped so that their
    /// product never exceeds the cores.
    pub fn worker_layout(&self) -> (usize, usize) {
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        let workers = if self.workers.count == 0 {
            cores.min(crate::ipc::MAX_WORKERS)
        } else {
            self.workers.count
        };
        let threads = self
            .workers
            .threads_per_worker
            .min((cores / workers).max(1));
        (workers, threads)
    }

    /// Frames the source may run ahead of the windower: `window.ring_capacity_s` of
    /// `source.frame_samples`-sample frames at 8192 Hz. Memory is this times the frame's
    /// samples, channels and 4 bytes, whatever the source's rate.
    pub fn ring_frames(&self) -> usize {
        ((self.window.ring_capacity_s * 8192.0 / self.source.frame_samples as f64).ceil() as usize)
            .max(2)
    }

    /// The decomposition these settings name, if they are valid.
    fn decomposition(&self) -> Result<CeemdanConfig, KeyError> {
        let a = &self.analysis;
        let formulation = match a.method.as_str() {
            "iceemdan" => Formulation::Iceemdan,
            "ceemdan" => Formulation::Ceemdan,
            m => {
                return Err(KeyError::new(
                    "analysis.method".into(),
                    format!("{m:?}"),
                    "must be \"iceemdan\" or \"ceemdan\"".into(),
                ))
            }
        };
        let stop: StopRule = a.stop.parse().map_err(|e: String| {
            KeyError::new("analysis.stop".into(), format!("{:?}", a.stop), e)
        })?;
        let c = CeemdanConfig {
            formulation,
            ensemble: a.ensemble,
            noise: a.noise,
            seed: a.seed,
            sift: SiftConfig {
                stop,
                max_sifts: a.max_sifts,
                ..Default::default()
            },
            max_imfs: (a.max_imfs > 0).then_some(a.max_imfs),
            threads: 1,
            antithetic: a.antithetic,
        };
        if a.antithetic && !a.ensemble.is_multiple_of(2) {
            return Err(KeyError::new(
                "analysis.antithetic".into(),
                "true".into(),
                format!("needs an even analysis.ensemble, got {}", a.ensemble),
            ));
        }
        c.validate().map_err(|e| {
            KeyError::new(
                "analysis".to_string(),
                format!("ensemble {} noise {}", a.ensemble, a.noise),
                e.to_string(),
            )
        })?;
        Ok(c)
    }

    /// The one validation path (start-up and `check-config`): the typed settings the runtime
    /// takes, or the first problem naming the file, key and value.
    pub fn validate(&self, path: &str) -> Result<Settings, ConfigError> {
        let bad = |key: &str, value: String, reason: &str| {
            Err(ConfigError::Invalid {
                path: path.into(),
                key: key.into(),
                value,
                reason: reason.into(),
            })
        };
        let d = &self.daemon;
        if d.rig.is_empty()
            || d.rig.len() > 24
            || !d
                .rig
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
        {
            return bad(
                "daemon.rig",
                format!("{:?}", d.rig),
                "must be 1-24 characters of [A-Za-z0-9_-]",
            );
        }
        if let Err(KeyError { key, value, reason }) = crate::ranges::check(self, RANGES) {
            return bad(&key, value, &reason);
        }
        let s = &self.source;
        if s.kind == SourceKind::Replay && s.replay.is_none() {
            return bad(
                "source.replay",
                "(none)".into(),
                "a replay source needs a recording",
            );
        }
        for (key, v) in [
            ("plant.modbus_tcp", &self.plant.modbus_tcp),
            ("live.foxglove_ws", &self.live.foxglove_ws),
        ] {
            if !v.is_empty() {
                if let Err(reason) = listen_addr(key, v) {
                    return bad(key, format!("{v:?}"), &reason);
                }
            }
        }
        let f = &self.fleet;
        if !is_key_chunk(&f.site) {
            return bad(
                "fleet.site",
                format!("{:?}", f.site),
                "must be 1-24 characters of [A-Za-z0-9_-]",
            );
        }
        if let Some(z) = &f.zenoh {
            if let Err(KeyError { key, value, reason }) = check_zenoh(z) {
                return bad(&format!("fleet.zenoh.{key}"), value, &reason);
            }
        }
        if let Err(KeyError { key, value, reason }) = self.mqtt.check() {
            return bad(&format!("mqtt.{key}"), value, &reason);
        }
        let w = &self.window;
        if w.hop_s > 4.0 * w.length_s {
            return bad(
                "window.hop_s",
                w.hop_s.to_string(),
                "must be at most 4 x window.length_s",
            );
        }
        if w.channels.len() > crate::ipc::MAX_CHANNELS {
            return bad(
                "window.channels",
                format!("{:?}", w.channels),
                &format!("at most {} channels", crate::ipc::MAX_CHANNELS),
            );
        }
        if w.ring_capacity_s < w.length_s + w.hop_s {
            return bad(
                "window.ring_capacity_s",
                w.ring_capacity_s.to_string(),
                "must hold at least one window and one hop (window.length_s + window.hop_s)",
            );
        }
        let decomposition = match self.decomposition() {
            Ok(d) => d,
            Err(KeyError { key, value, reason }) => return bad(&key, value, &reason),
        };
        // The noise plan is the daemon's largest allocation: estimated here for 8192 Hz windows,
        // so check-config refuses what start-up could not build.
        // Each worker holds its own plan.
        let (workers, _) = self.worker_layout();
        let plan =
            crate::dsp::ceemdan::plan_bytes((w.length_s * 8192.0).round() as usize, &decomposition);
        let need = plan.saturating_mul(workers as u64);
        if need > crate::dsp::ceemdan::MAX_PLAN_BYTES {
            return bad("analysis.ensemble", self.analysis.ensemble.to_string(), &format!("needs noise plans of about {:.1} GB ({workers} worker(s) x {:.2} GB for {} s windows at 8192 Hz, analysis.max_imfs = {}), more than {:.0} GB", need as f64 / 1e9, plan as f64 / 1e9, w.length_s, self.analysis.max_imfs, crate::dsp::ceemdan::MAX_PLAN_BYTES as f64 / 1e9));
        }
        if let Err(KeyError { key, value, reason }) = self.tracker.validate() {
            return bad(&key, value, &reason);
        }
        if let Err(KeyError { key, value, reason }) = self.transient.validate() {
            return bad(&key, value, &reason);
        }
        if let Err(KeyError { key, value, reason }) = self.bearing.validate() {
            return bad(&key, value, &reason);
        }
        if let Err(KeyError { key, value, reason }) = self.depth.validate() {
            return bad(&key, value, &reason);
        }
        if self.depth.enabled && self.depth.scenario.is_empty() && s.kind != SourceKind::Twin {
            return bad(
                "depth.scenario",
                "\"\"".into(),
                "depth.enabled needs the rig's twin scenario when the source is not the twin",
            );
        }
        Ok(Settings {
            config: self.clone(),
            decomposition,
        })
    }

    /// The channels to analyse among the source's: `window.channels`, or every displacement (m)
    /// channel.
    pub fn analysed_channels(
        &self,
        source: &[crate::source::ChannelInfo],
    ) -> Result<Vec<String>, String> {
        let names = || {
            source
                .iter()
                .map(|c| c.name.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        };
        if source.len() > crate::ipc::MAX_CHANNELS {
            return Err(format!(
                "the source has {} channels; a window carries at most {}",
                source.len(),
                crate::ipc::MAX_CHANNELS
            ));
        }
        // Default: every displacement channel, or every channel when there is none (an
        // accelerometer recording).
        let displacement: Vec<String> = source
            .iter()
            .filter(|c| {
                crate::units::Unit::parse(&c.units).quantity == crate::units::Quantity::Displacement
            })
            .map(|c| c.name.clone())
            .collect();
        let analysed: Vec<String> = if !self.window.channels.is_empty() {
            self.window.channels.clone()
        } else if displacement.is_empty() {
            source.iter().map(|c| c.name.clone()).collect()
        } else {
            displacement
        };
        if let Some(a) = analysed
            .iter()
            .find(|a| !source.iter().any(|c| &c.name == *a))
        {
            return Err(format!(
                "window.channels names {a:?}, which the source does not have (it has {})",
                names()
            ));
        }
        if analysed.is_empty() {
            return Err("no channel to analyse: the source has no channels".to_string());
        }
        Ok(analysed)
    }

    /// Samples per window at `rate_hz`, checked against the shared-memory layout.
    pub fn window_samples(&self, rate_hz: f64) -> Result<(usize, usize), String> {
        let n = (self.window.length_s * rate_hz).round() as usize;
        let hop = (self.window.hop_s * rate_hz).round() as usize;
        if n > MAX_WINDOW_SAMPLES {
            return Err(format!("window.length_s = {} at {rate_hz} Hz is {n} samples; the window service carries at most {MAX_WINDOW_SAMPLES}", self.window.length_s));
        }
        if n < 1024 || hop == 0 {
            return Err(format!(
                "window.length_s = {} at {rate_hz} Hz is {n} samples; at least 1024 are needed",
                self.window.length_s
            ));
        }
        Ok((n, hop))
    }
}

/// Configurations that set one key to a value, with the keys it depends on moved to fit:
/// what the tests drive every range's ends through (check-config and the daemon).
pub mod extremes {
    /// Keys other keys must follow for one value to be valid (a short ring needs a window and
    /// a hop that fit in it).
    pub fn companions(key: &str, value: f64) -> Vec<(&'static str, f64)> {
        match (key, value) {
            ("window.length_s", v) if v < 1.0 => vec![("window.hop_s", v)],
            ("window.hop_s", v) if v > 4.0 => vec![("window.ring_capacity_s", 4.0 + v)],
            ("window.ring_capacity_s", v) if v < 8.0 => {
                vec![("window.length_s", v / 2.0), ("window.hop_s", v / 2.0)]
            }
            ("tracker.m", v) => vec![("tracker.n", v.max(3.0))],
            ("tracker.n", v) if v < 2.0 => vec![("tracker.m", v.max(1.0))],
            ("bearing.ball_diameter_m", v) if v.is_finite() => {
                vec![("bearing.pitch_diameter_m", (2.0 * v).clamp(1e-3, 10.0))]
            }
            ("bearing.pitch_diameter_m", v) if v.is_finite() => {
                vec![("bearing.ball_diameter_m", (0.25 * v).clamp(1e-4, 1.0))]
            }
            // One worker: the plans of one per core would outgrow the memory limit on a big host.
            ("analysis.ensemble", _) => vec![("workers.count", 1.0)],
            ("transient.stopped_rpm", v) if v.is_finite() => {
                vec![("transient.slow_roll_rpm", (v + 1.0).clamp(600.0, 20000.0))]
            }
            ("transient.slow_roll_rpm", v) if v.is_finite() => {
                vec![("transient.stopped_rpm", (0.5 * v).clamp(0.0, 60.0))]
            }
            ("transient.steady_rpm_per_s", v) if v.is_finite() => {
                vec![("transient.transient_rpm_per_s", v.clamp(5.0, 10000.0))]
            }
            ("transient.transient_rpm_per_s", v) if v.is_finite() => {
                vec![("transient.steady_rpm_per_s", v.clamp(0.0, 2.0))]
            }
            _ => vec![],
        }
    }

    /// The configuration `base` (TOML) with `key` = `value` and its companions.
    pub fn with_key(base: &str, key: &str, value: f64, integer: bool) -> String {
        let mut t: toml::Table = toml::from_str(base).expect("a TOML base");
        for (k, v) in std::iter::once((key, value)).chain(companions(key, value)) {
            let (section, name) = k.split_once('.').expect("section.key");
            let whole =
                (integer && k == key) || matches!(k, "tracker.n" | "tracker.m" | "workers.count");
            let v = if whole {
                toml::Value::Integer(v as i64)
            } else {
                toml::Value::Float(v)
            };
            t.entry(section)
                .or_insert_with(|| toml::Value::Table(toml::Table::new()))
                .as_table_mut()
                .expect("a section")
                .insert(name.into(), v);
        }
        toml::to_string(&t).expect("TOML")
    }
}

/// A valid key chunk for a site or rig: 1-24 of [A-Za-z0-9_-] (no Zenoh wildcards or `/`).
pub fn is_key_chunk(s: &str) -> bool {
    !s.is_empty()
        && s.len() <= 24
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
}

/// An endpoint as written in a config: a bare port is tcp on loopback.
pub fn endpoint(s: &str) -> String {
    let t = s.trim();
    match t.parse::<u16>() {
        Ok(port) => format!("tcp/127.0.0.1:{port}"),
        Err(_) => t.to_string(),
    }
}

/// Checks a Zenoh section: (key, value, reason) of the first problem.
pub fn check_zenoh(z: &ZenohSection) -> Result<(), KeyError> {
    if !matches!(z.mode.as_str(), "peer" | "client") {
        return Err(KeyError::new(
            "mode".into(),
            format!("{:?}", z.mode),
            "must be \"peer\" or \"client\"".into(),
        ));
    }
    if z.mode == "client" && z.connect.is_empty() {
        return Err(KeyError::new(
            "connect".into(),
            "[]".into(),
            "a client needs a router or peer to connect to".into(),
        ));
    }
    for (key, list) in [("connect", &z.connect), ("listen", &z.listen)] {
        for e in list {
            if let Err(err) = endpoint(e).parse::<zenoh::config::EndPoint>() {
                return Err(KeyError::new(
                    key.into(),
                    format!("{e:?}"),
                    format!("not a Zenoh endpoint such as tcp/HOST:PORT ({err})"),
                ));
            }
        }
    }
    if !z.config.is_empty() && !std::path::Path::new(&z.config).is_file() {
        return Err(KeyError::new(
            "config".into(),
            format!("{:?}", z.config),
            "no such Zenoh configuration file".into(),
        ));
    }
    Ok(())
}

/// docs/ranges.md: every range table of the crate, gathered here (config is the layer that
/// knows every section).
pub fn ranges_page() -> String {
    format!(
        "# Ranges of numeric settings\n\nPrinted from the tables in the source (`config::RANGES`, \
         `twin::scenario::RANGES`, `twin::config::RANGES`); `check-config`, start-up and `simulate` \
         refuse a value outside them, naming the file, the key and the \
         value. In the daemon configuration, keys tied to others are checked after these:\n\n\
         - `window.hop_s` at most 4 x `window.length_s`; `window.ring_capacity_s` at least \
         `window.length_s + window.hop_s`; `tracker.m` at most `tracker.n`; some tracker radius \
         above 0.\n\
         - A window must be 1024..=32768 samples at the source's rate (the table's `window.length_s` \
         is that at 8192 Hz; a source at another rate is checked at start-up).\n\
         - Memory: the workers' noise plans (`analysis.ensemble` x (`analysis.max_imfs` + 1) x \
         window samples x 4 bytes, per worker; half with `analysis.antithetic`) at most 8 GB; \
         `analysis.ensemble` even with `analysis.antithetic`; the frames buffered ahead of the \
         windower are `window.ring_capacity_s` of 8192 Hz samples per channel (600 s of 32 \
         channels is 629 MB).\n\n## Daemon configuration (config/rotorwatch.toml)\n\n{}\n\
         ## Scenarios (config/scenarios/*.toml)\n\nAlso: speed points and crack growth times increasing, \
         speeds at most `twin.bearing.table_max_rpm`, `crack.element` at most `twin.shaft.elements`, \
         `interference.foundation.freq_hz` below `rate_hz / 4`; `unbalance_change.growth` and \
         `interference.misalignment.growth` times increasing, added mass 0-10 kg, misalignment factor 0-100.\n\n{}\n\
         ## The twin (`[twin]` of a scenario, or a `rotorwatch twin` file)\n\nAlso: disk and bearing \
         nodes on the shaft, bearing nodes increasing, a disk's bore less than its outer diameter, \
         the pitch diameter above the ball diameter, a Jones-Harris bearing's preload above 0, at \
         most 10000 bearing-table rows, a pedestal with mass has stiffness, `unbalance.disk` names a \
         disk.\n\n{}",
        crate::ranges::markdown(RANGES),
        crate::ranges::markdown(crate::twin::scenario::RANGES),
        crate::ranges::markdown(crate::twin::config::RANGES)
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_range_is_accepted_at_both_ends_and_refused_beyond_naming_the_key() {
        for r in RANGES {
            for v in [r.min, r.max] {
                let text = extremes::with_key("", r.key, v, r.integer);
                DaemonConfig::parse(&text, "c.toml").unwrap_or_else(|e| {
                    panic!("{} = {v} is in the documented range: {e}\n{text}", r.key)
                });
            }
            let step = if r.integer {
                1.0
            } else {
                (r.max - r.min) * 1e-3
            };
            for v in [r.min - step, r.max + step, f64::NAN, f64::INFINITY] {
                if r.integer && (v < 0.0 || !v.is_finite()) {
                    continue; // not a value of an unsigned key: serde refuses it as a type error
                }
                let e = DaemonConfig::parse(&extremes::with_key("", r.key, v, r.integer), "c.toml")
                    .expect_err(&format!("{} = {v}", r.key))
                    .to_string();
                assert!(
                    e.contains(r.key) && e.contains("c.toml"),
                    "{} = {v}: {e}",
                    r.key
                );
            }
        }
    }

    #[test]
    fn the_ranges_page_is_the_tables() {
        let page = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/docs/ranges.md"))
            .unwrap_or_default();
        if page != ranges_page() {
            std::fs::write(
                concat!(env!("CARGO_MANIFEST_DIR"), "/docs/ranges.md.new"),
                ranges_page(),
            )
            .unwrap();
            panic!("docs/ranges.md differs from the tables: docs/ranges.md.new is what they say");
        }
    }

    #[test]
    fn an_mqtt_section_is_checked_key_by_key() {
        let parse = |extra: &str| DaemonConfig::parse(&format!("[mqtt]\n{extra}"), "m.toml");
        assert!(parse("broker = \"1883\"").is_ok());
        assert!(parse("broker = \"mqtt.plant.example:8883\"").is_ok());
        for (toml, key) in [
            ("broker = \"mqtt.plant.example\"", "mqtt.broker"),
            ("broker = \"1883\"\nsite = \"a/b\"", "mqtt.site"),
            (
                "broker = \"1883\"\npassword_file = \"/etc/hostname\"",
                "mqtt.password_file",
            ),
            ("broker = \"1883\"\ntls = true", "mqtt.ca_file"),
            (
                "broker = \"1883\"\nusername = \"u\"\npassword_file = \"/no/such/file\"",
                "mqtt.password_file",
            ),
            ("broker = \"1883\"\nkeep_alive_s = 1.0", "mqtt.keep_alive_s"),
        ] {
            let e = parse(toml).unwrap_err().to_string();
            assert!(e.contains("m.toml") && e.contains(key), "{toml}: {e}");
        }
    }

    #[test]
    fn defaults_validate_and_errors_name_the_key() {
        DaemonConfig::default().validate("x").unwrap();
        let e = DaemonConfig::parse("[workers]\ncount = 100\n", "c.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("c.toml") && e.contains("workers.count") && e.contains("100"),
            "{e}"
        );
        let e = DaemonConfig::parse("[analysis]\nstop = \"bogus\"\n", "c.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("analysis.stop"), "{e}");
        assert_eq!(
            DaemonConfig::parse("[display]\namplitude = \"pk-pk\"\n", "c.toml")
                .unwrap()
                .display
                .amplitude,
            crate::units::Amplitude::PeakPeak
        );
        let e = DaemonConfig::parse("[plant]\nmodbus_tcp = \"plc:502\"\n", "c.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("plant.modbus_tcp") && e.contains("plc:502"),
            "{e}"
        );
        let e = DaemonConfig::parse("[display]\namplitude = \"rms\"\n", "c.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("amplitude = \"rms\"") && e.contains("expected `0-pk` or `pk-pk`"),
            "{e}"
        );
        assert_eq!(
            DaemonConfig::parse("[analysis]\nridge = \"median\"\n", "c.toml")
                .unwrap()
                .analysis
                .ridge,
            Ridge::Median
        );
        let e = DaemonConfig::parse("[analysis]\nridge = \"medain\"\n", "c.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("c.toml") && e.contains("ridge") && e.contains("medain"),
            "{e}"
        );
        let e = DaemonConfig::parse("[window]\nlenght_s = 4\n", "c.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("lenght_s"), "{e}");
        let e = DaemonConfig::parse("[tracker]\nm = 5\nn = 3\n", "c.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("tracker.m"), "{e}");
        // Values that used to pass and then abort or hang at start-up.
        for (text, key) in [
            ("[analysis]\nensemble = 1000000000\n", "analysis.ensemble"),
            (
                "[analysis]\nensemble = 51\nantithetic = true\n",
                "analysis.antithetic",
            ),
            (
                "[workers]\nstall_timeout_s = 1e300\n",
                "workers.stall_timeout_s",
            ),
            (
                "[window]\nring_capacity_s = 3e19\n",
                "window.ring_capacity_s",
            ),
            ("[source]\nlive_timeout_s = nan\n", "source.live_timeout_s"),
        ] {
            let e = DaemonConfig::parse(text, "c.toml").unwrap_err().to_string();
            assert!(e.contains(key), "{text}: {e}");
        }
    }
}
