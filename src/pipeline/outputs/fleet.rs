//! The fleet bridge (opt-in `[fleet] zenoh`): what a rig's daemon tells the rest of a lab or
//! plant over Zenoh, and the Zenoh session settings the daemon and `rotorwatch fleet` share.
//!
//! Key expressions, under `rotorwatch/<site>/<rig>`:
//! - `alert`: every alert, the `/alerts` record of results.mcap (reliable, congestion blocks
//!   rather than drops);
//! - `orders/<channel>`: every window's orders, the `/orders/<channel>` record (dropped under
//!   congestion: the next window brings newer ones);
//! - `status` (queryable): the rig's state, channels not OK, the last window, baseline age;
//! - `alive` (liveliness token): present while the daemon runs; it goes when the daemon stops
//!   or its session dies (at once when the kernel closes the socket, else within the lease).
//!
//! Every payload is a JSON envelope ([`envelope`]): `schema` (the results.mcap schema name of
//! `record`), `schema_version` ([`SCHEMA_VERSION`]), `site`, `rig`, `seq` (per rig, counting
//! every message sent, so a receiver sees a gap), `log_time_ns` (the record's MCAP log time),
//! `sent_ns` (Unix ns when the daemon handed it to Zenoh: a receiver's transport latency) and
//! `record`, byte for byte what results.mcap holds.
//!
//! [`FleetState`] is the stage (records in, messages and status out, no I/O); [`FleetBridge`]
//! the thin loop that owns the Zenoh session. The results sink never waits for the network:
//! messages go through a bounded queue and what does not fit is counted, not held.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use anyhow::{anyhow, Result};
use serde_json::{json, Value};
use tokio::sync::mpsc;

use crate::config::ZenohSection;
use crate::recording::results::Record;

use crate::pipeline::alert::{level_name, LEVELS};

/// Version of the envelope and of the status record.
pub const SCHEMA_VERSION: u32 = 1;
/// Messages the bridge holds for the network before it drops (and counts) the newest.
pub const QUEUE_MESSAGES: usize = 4096;

pub use crate::config::{check_zenoh, endpoint, is_key_chunk};

/// `rotorwatch/<site>/<rig>`.
pub fn prefix(site: &str, rig: &str) -> String {
    format!("rotorwatch/{site}/{rig}")
}

/// The Zenoh configuration of a session: `z.config`'s file if any, then mode, endpoints
/// (nothing listens unless `listen` names it: Zenoh's own peer default is every interface) and
/// scouting set from `z`.
pub fn zenoh_config(
    mode: &str,
    connect: &[String],
    listen: &[String],
    file: &str,
    multicast_scouting: bool,
) -> Result<zenoh::Config> {
    let mut c = if file.is_empty() {
        zenoh::Config::default()
    } else {
        zenoh::Config::from_file(file)
            .map_err(|e| anyhow!("{file}: not a Zenoh configuration: {e}"))?
    };
    let set = |c: &mut zenoh::Config, key: &str, v: Value| {
        c.insert_json5(key, &v.to_string())
            .map_err(|e| anyhow!("Zenoh configuration {key} = {v}: {e}"))
    };
    set(&mut c, "mode", json!(mode))?;
    set(
        &mut c,
        "connect/endpoints",
        json!(connect.iter().map(|e| endpoint(e)).collect::<Vec<_>>()),
    )?;
    set(
        &mut c,
        "listen/endpoints",
        json!(listen.iter().map(|e| endpoint(e)).collect::<Vec<_>>()),
    )?;
    set(
        &mut c,
        "scouting/multicast/enabled",
        json!(multicast_scouting),
    )?;
    Ok(c)
}

/// The envelope of a fleet message.
pub fn envelope(site: &str, rig: &str, seq: u64, sent_ns: u64, r: &Record) -> Value {
    json!({"schema": r.schema, "schema_version": SCHEMA_VERSION, "site": site, "rig": rig, "seq": seq, "log_time_ns": r.time_ns, "sent_ns": sent_ns, "record": r.value})
}

/// The JSON Schema of a status reply.
pub fn status_schema() -> Value {
    let num_or_null = json!({"type": ["number", "null"]});
    json!({"$schema": "https://json-schema.org/draft/2020-12/schema", "title": "rotorwatch.FleetStatus", "type": "object",
        "description": "A rig's status as its rotorwatch/<site>/<rig>/status queryable answers: state is the worst channel level; baseline ages in s from the oldest and newest learned band (null: learned before learning times were kept); times Unix ns",
        "properties": {"schema": {"const": "rotorwatch.FleetStatus"}, "schema_version": {"type": "integer"}, "site": {"type": "string"}, "rig": {"type": "string"},
            "state": {"type": "string", "enum": LEVELS.iter().map(|&l| level_name(l)).collect::<Vec<_>>()},
            "channels": {"type": "object"}, "channels_not_ok": {"type": "array", "items": {"type": "object", "properties": {"channel": {"type": "string"}, "reason": {"type": ["string", "null"]}}}},
            "last_window": {"type": ["object", "null"]}, "alerts": {"type": "integer"}, "last_alert": {"type": ["object", "null"]},
            "baseline": {"type": "object", "properties": {"learned_bands": {"type": "integer"}, "oldest_learned_unix_ns": num_or_null, "newest_learned_unix_ns": num_or_null, "age_s": num_or_null, "newest_age_s": num_or_null}},
            "messages_sent": {"type": "integer"}, "messages_dropped": {"type": "integer"}, "up_s": num_or_null, "time_ns": {"type": "integer"}},
        "required": ["schema", "schema_version", "site", "rig", "state", "channels_not_ok", "last_window", "baseline"]})
}

/// The JSON Schema of a fleet historian's `/fleet/rigs` record (a rig joined or left).
pub fn rig_event_schema() -> Value {
    json!({"$schema": "https://json-schema.org/draft/2020-12/schema", "title": "rotorwatch.FleetRigEvent", "type": "object",
        "properties": {"site": {"type": "string"}, "rig": {"type": "string"}, "alive": {"type": "boolean"}}, "required": ["site", "rig", "alive"], "additionalProperties": false})
}

/// One message for the network.
#[derive(Debug, Clone, PartialEq)]
pub struct Outgoing {
    pub key: String,
    pub payload: Vec<u8>,
    /// An alert (reliable, blocks under congestion) rather than orders (dropped).
    pub alert: bool,
}

#[derive(Debug, Clone, Default)]
struct ChannelStatus {
    level: usize,
    ok: bool,
    quality: Option<String>,
}

/// The stage: turns results records into fleet messages and keeps the rig's status.
#[derive(Debug)]
pub struct FleetState {
    site: String,
    rig: String,
    prefix: String,
    seq: u64,
    started_ns: u64,
    channels: Vec<(String, ChannelStatus)>,
    last_window: Option<Value>,
    alerts: u64,
    last_alert: Option<Value>,
    learned_bands: usize,
    learned_ns: (Option<u64>, Option<u64>),
    pub dropped: u64,
}

impl FleetState {
    pub fn new(site: &str, rig: &str, channels: &[String], started_ns: u64) -> Self {
        let channels = channels
            .iter()
            .map(|c| {
                (
                    c.clone(),
                    ChannelStatus {
                        level: 0,
                        ok: true,
                        quality: None,
                    },
                )
            })
            .collect();
        Self {
            site: site.into(),
            rig: rig.into(),
            prefix: prefix(site, rig),
            seq: 0,
            started_ns,
            channels,
            last_window: None,
            alerts: 0,
            last_alert: None,
            learned_bands: 0,
            learned_ns: (None, None),
            dropped: 0,
        }
    }

    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    /// One results record at `now_ns` (Unix): the message it makes for the fleet, if any, and
    /// the status it updates.
    pub fn step(&mut self, r: &Record, now_ns: u64) -> Option<Outgoing> {
        let topic = r.topic.as_str();
        if let Some(ch) = topic.strip_prefix("/tracker/") {
            if let Some((_, st)) = self.channels.iter_mut().find(|(n, _)| n == ch) {
                let level = r.value["level"]
                    .as_str()
                    .and_then(|l| LEVELS.iter().position(|&x| level_name(x) == l))
                    .unwrap_or(0);
                *st = ChannelStatus {
                    level,
                    ok: r.value["ok"].as_bool().unwrap_or(false),
                    quality: r.value["quality"].as_str().map(String::from),
                };
            }
            return None;
        }
        if topic == "/windows" {
            if r.value["status"] == "done" {
                self.last_window = Some(
                    json!({"seq": r.value["seq"], "end_s": r.value["end_s"], "data_time_ns": r.time_ns, "speed_rpm": r.value["speed_rpm"], "state": r.value["state"]}),
                );
            }
            return None;
        }
        let (key, alert) = if topic == "/alerts" {
            self.alerts += 1;
            self.last_alert = Some(
                json!({"sequence": r.value["sequence"], "channel": r.value["channel"], "kind": r.value["kind"], "level": r.value["level"], "data_time_ns": r.time_ns}),
            );
            (format!("{}/alert", self.prefix), true)
        } else if let Some(ch) = topic.strip_prefix("/orders/") {
            (format!("{}/orders/{ch}", self.prefix), false)
        } else {
            return None;
        };
        self.seq += 1;
        let payload = envelope(&self.site, &self.rig, self.seq, now_ns, r)
            .to_string()
            .into_bytes();
        Some(Outgoing {
            key,
            payload,
            alert,
        })
    }

    /// The baseline's learned bands and the oldest and newest learning times (Unix ns; bands
    /// learned by a version that kept no time count as unknown).
    pub fn set_baseline(
        &mut self,
        learned_bands: usize,
        oldest_ns: Option<u64>,
        newest_ns: Option<u64>,
    ) {
        self.learned_bands = learned_bands;
        self.learned_ns = (oldest_ns, newest_ns);
    }

    /// The answer to `status` at `now_ns` (Unix).
    pub fn status(&self, now_ns: u64) -> Value {
        let rig_level = self
            .channels
            .iter()
            .map(|(_, s)| s.level)
            .max()
            .unwrap_or(0);
        let not_ok: Vec<Value> = self
            .channels
            .iter()
            .filter(|(_, s)| !s.ok)
            .map(|(n, s)| json!({"channel": n, "reason": s.quality}))
            .collect();
        let age = |t: Option<u64>| t.map(|t| now_ns.saturating_sub(t) as f64 * 1e-9);
        let channels: serde_json::Map<String, Value> = self
            .channels
            .iter()
            .map(|(n, s)| {
                (
                    n.clone(),
                    json!({"level": level_name(LEVELS[s.level]), "ok": s.ok}),
                )
            })
            .collect();
        json!({"schema": "rotorwatch.FleetStatus", "schema_version": SCHEMA_VERSION, "site": self.site, "rig": self.rig,
            "state": level_name(LEVELS[rig_level]), "channels": channels, "channels_not_ok": not_ok,
            "last_window": self.last_window, "alerts": self.alerts, "last_alert": self.last_alert,
            "baseline": {"learned_bands": self.learned_bands, "oldest_learned_unix_ns": self.learned_ns.0, "newest_learned_unix_ns": self.learned_ns.1, "age_s": age(self.learned_ns.0), "newest_age_s": age(self.learned_ns.1)},
            "messages_sent": self.seq, "messages_dropped": self.dropped, "up_s": age(Some(self.started_ns)), "time_ns": now_ns})
    }
}

/// The sink's end of the bridge: feeds records in, never waits.
#[derive(Clone)]
pub struct FleetTee {
    state: Arc<Mutex<FleetState>>,
    tx: mpsc::Sender<Outgoing>,
}

impl FleetTee {
    pub fn publish(&self, r: &Record) {
        let mut st = self
            .state
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        if let Some(m) = st.step(r, crate::pipeline::unix_ns()) {
            if self.tx.try_send(m).is_err() {
                st.dropped += 1;
            }
        }
    }

    pub fn set_baseline(
        &self,
        learned_bands: usize,
        oldest_ns: Option<u64>,
        newest_ns: Option<u64>,
    ) {
        self.state
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .set_baseline(learned_bands, oldest_ns, newest_ns);
    }
}

/// The Zenoh session of a daemon: publishes what the tee queues, answers `status`, holds the
/// liveliness token.
pub struct FleetBridge {
    tee: FleetTee,
    task: tokio::task::JoinHandle<()>,
}

impl FleetBridge {
    /// Opens the session (errors name the `[fleet]` key) and starts the loop.
    pub async fn start(
        z: &ZenohSection,
        site: &str,
        rig: &str,
        channels: &[String],
        now_ns: u64,
    ) -> Result<Self> {
        use zenoh::bytes::Encoding;
        use zenoh::qos::{CongestionControl, Priority};
        let cfg = zenoh_config(
            &z.mode,
            &z.connect,
            &z.listen,
            &z.config,
            z.multicast_scouting,
        )?;
        let session = zenoh::open(cfg)
            .await
            .map_err(|e| anyhow!("fleet.zenoh: cannot open the Zenoh session: {e}"))?;
        let state = Arc::new(Mutex::new(FleetState::new(site, rig, channels, now_ns)));
        let p = prefix(site, rig);
        let err = |what: &str, e: zenoh::Error| anyhow!("fleet.zenoh: {what} {p}: {e}");
        let token = session
            .liveliness()
            .declare_token(format!("{p}/alive"))
            .await
            .map_err(|e| err("liveliness token", e))?;
        let status = session
            .declare_queryable(format!("{p}/status"))
            .await
            .map_err(|e| err("status queryable", e))?;
        let alerts = session
            .declare_publisher(format!("{p}/alert"))
            .congestion_control(CongestionControl::Block)
            .priority(Priority::DataHigh)
            .encoding(Encoding::APPLICATION_JSON)
            .await
            .map_err(|e| err("alert publisher", e))?;
        let (tx, mut rx) = mpsc::channel::<Outgoing>(QUEUE_MESSAGES);
        let st = state.clone();
        let status_key = format!("{p}/status");
        let task = tokio::spawn(async move {
            loop {
                tokio::select! {
                    m = rx.recv() => match m {
                        None => break,
                        Some(m) => {
                            let res = if m.alert { alerts.put(m.payload).await } else { session.put(&m.key, m.payload).congestion_control(CongestionControl::Drop).encoding(Encoding::APPLICATION_JSON).await };
                            if let Err(e) = res {
                                tracing::warn!(key = %m.key, error = %e, "Fleet: a message was not sent.");
                            }
                        }
                    },
                    q = status.recv_async() => if let Ok(q) = q {
                        let s = st.lock().unwrap_or_else(std::sync::PoisonError::into_inner).status(crate::pipeline::unix_ns()).to_string();
                        if let Err(e) = q.reply(&status_key, s).encoding(Encoding::APPLICATION_JSON).await {
                            tracing::debug!(error = %e, "Fleet: a status reply was not sent.");
                        }
                    },
                }
            }
            // Stopping: the token goes first so the fleet sees the rig leave, then the session.
            let _ = token.undeclare().await;
            let _ = session.close().await;
        });
        tracing::info!(prefix = %p, mode = %z.mode, connect = ?z.connect, listen = ?z.listen, "Fleet bridge on Zenoh.");
        Ok(Self {
            tee: FleetTee { state, tx },
            task,
        })
    }

    pub fn tee(&self) -> FleetTee {
        self.tee.clone()
    }

    /// Sends what is queued (the last alerts of a run included), then closes the session.
    /// Every tee must have been dropped.
    pub async fn finish(self, timeout: Duration) {
        let Self { tee, task } = self;
        drop(tee);
        if tokio::time::timeout(timeout, task).await.is_err() {
            tracing::warn!("Fleet: the Zenoh session did not close in {timeout:?}.");
        }
    }
}

impl super::Output for FleetBridge {
    fn name(&self) -> &'static str {
        "fleet"
    }

    fn record(&mut self, r: &Record) {
        self.tee.publish(r);
    }

    fn tick(&mut self, t: &super::Tick) {
        self.tee
            .set_baseline(t.learned_bands, t.learned_oldest_ns, t.learned_newest_ns);
    }

    /// Sends what is queued (the run's last alerts included), then closes the session.
    fn finish(self: Box<Self>, _end: &super::RunEnd) -> super::Finishing {
        Box::pin(FleetBridge::finish(*self, Duration::from_secs(5)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rec(topic: &str, v: Value) -> Record {
        let schema = match topic {
            "/alerts" => "rotorwatch.Alert",
            "/windows" => "rotorwatch.WindowRecord",
            t if t.starts_with("/tracker/") => "rotorwatch.TrackerRecord",
            _ => "rotorwatch.Orders",
        };
        Record::json(schema, topic, 7, v)
    }

    #[test]
    fn alerts_and_orders_go_out_in_envelopes_numbered_per_rig() {
        let mut s = FleetState::new("lab", "a", &["x".into(), "y".into()], 0);
        let a = s
            .step(&rec("/alerts", json!({"sequence": 1, "kind": "raised"})), 9)
            .unwrap();
        assert_eq!(a.key, "rotorwatch/lab/a/alert");
        assert!(a.alert);
        let o = s
            .step(&rec("/orders/x", json!({"speed_rpm": 2000.0})), 9)
            .unwrap();
        assert_eq!(
            (o.key.as_str(), o.alert),
            ("rotorwatch/lab/a/orders/x", false)
        );
        let e: Value = serde_json::from_slice(&o.payload).unwrap();
        assert_eq!(e["seq"], 2);
        assert_eq!(e["schema"], "rotorwatch.Orders");
        assert_eq!(e["schema_version"], SCHEMA_VERSION);
        assert_eq!(
            (e["log_time_ns"].as_u64(), e["sent_ns"].as_u64()),
            (Some(7), Some(9))
        );
        assert_eq!(
            e["record"],
            json!({"speed_rpm": 2000.0}),
            "the record unchanged"
        );
        // Spectra, scalograms and the rest stay home.
        assert!(s.step(&rec("/spectrum/x", json!({})), 9).is_none());
        assert!(s
            .step(&rec("/windows", json!({"status": "done", "seq": 3})), 9)
            .is_none());
    }

    #[test]
    fn status_names_the_worst_level_the_channels_not_ok_and_the_baseline_age() {
        let mut s = FleetState::new("lab", "a", &["x".into(), "y".into()], 0);
        let st = s.status(1_000_000_000);
        assert_eq!(st["state"], "learning");
        assert_eq!(st["channels_not_ok"], json!([]));
        assert_eq!(st["last_window"], Value::Null);
        s.step(
            &rec(
                "/tracker/x",
                json!({"level": "danger", "ok": true, "quality": null}),
            ),
            9,
        );
        s.step(
            &rec(
                "/tracker/y",
                json!({"level": "normal", "ok": false, "quality": "silent: rms 0 m"}),
            ),
            9,
        );
        s.step(&rec("/windows", json!({"status": "done", "seq": 4, "end_s": 20.0, "speed_rpm": 2000.0, "state": "steady"})), 9);
        s.step(
            &rec("/windows", json!({"status": "dropped", "seq": null})),
            9,
        );
        s.set_baseline(2, Some(2_000_000_000), Some(3_000_000_000));
        let st = s.status(12_000_000_000);
        assert_eq!(st["state"], "danger");
        assert_eq!(
            st["channels_not_ok"],
            json!([{"channel": "y", "reason": "silent: rms 0 m"}])
        );
        assert_eq!(
            st["last_window"]["seq"], 4,
            "a dropped window is not the last window"
        );
        assert_eq!(st["last_window"]["state"], "steady");
        assert_eq!(st["baseline"]["learned_bands"], 2);
        assert_eq!(st["baseline"]["age_s"], 10.0);
        assert_eq!(st["baseline"]["newest_age_s"], 9.0);
    }

    #[test]
    fn endpoints_and_sections_are_checked() {
        assert_eq!(endpoint("7447"), "tcp/127.0.0.1:7447");
        assert_eq!(endpoint("tls/host:7448"), "tls/host:7448");
        let mut z = ZenohSection::default();
        assert!(check_zenoh(&z).is_ok());
        z.mode = "router".into();
        assert_eq!(check_zenoh(&z).unwrap_err().key, "mode");
        z.mode = "client".into();
        assert_eq!(
            check_zenoh(&z).unwrap_err().key,
            "connect",
            "a client with nowhere to go"
        );
        z.connect = vec!["nonsense".into()];
        let e = check_zenoh(&z).unwrap_err();
        assert_eq!(
            (e.key.as_str(), e.value.as_str()),
            ("connect", "\"nonsense\"")
        );
        z.connect = vec!["tcp/127.0.0.1:7447".into()];
        assert!(check_zenoh(&z).is_ok());
        assert!(
            !is_key_chunk("a/b")
                && !is_key_chunk("*")
                && !is_key_chunk("")
                && is_key_chunk("rig-7_b")
        );
    }

    #[test]
    fn the_session_config_listens_nowhere_unless_told_and_scouts_no_multicast() {
        let get = |c: &zenoh::Config, k: &str| {
            serde_json::from_str::<Value>(&c.get_json(k).unwrap()).unwrap()
        };
        // Zenoh's own peer default listens on tcp/[::]:0, every interface.
        assert_eq!(
            get(&zenoh::Config::default(), "listen/endpoints")["peer"],
            json!(["tcp/[::]:0"])
        );
        let c = zenoh_config("peer", &[], &[], "", false).unwrap();
        assert_eq!(get(&c, "listen/endpoints"), json!([]));
        assert_eq!(get(&c, "scouting/multicast/enabled"), json!(false));
        let c = zenoh_config("peer", &[], &["7447".into()], "", false).unwrap();
        assert_eq!(get(&c, "listen/endpoints"), json!(["tcp/127.0.0.1:7447"]));
    }
}
