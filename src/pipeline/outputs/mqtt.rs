//! MQTT (`[mqtt]`, opt-in): every alert as its JSON (the `/alerts` record's) on
//! `rotorwatch/<site>/<rig>/alert` at QoS 1, and the daemon's state, retained, on
//! `rotorwatch/<site>/<rig>/status` (`running` every `status_interval_s`, `stopped` at a
//! clean exit, `offline` as the broker's last will when the daemon vanishes).
//!
//! Delivery: an alert stays in this output's outbox until the broker acknowledges it
//! (PUBACK). The client keeps no session: after any reconnection every alert not yet
//! acknowledged is published again, in sequence order, so a broker that goes away and comes
//! back loses none that were handed to it, and the ones that came while it was away follow.
//! That is at-least-once: a subscriber may see an alert twice (a PUBACK lost on the way) and
//! tells them apart by `sequence`. The outbox holds at most `queue_alerts`; past it the newest
//! are dropped and counted in the log.

use std::collections::{BTreeMap, HashMap, VecDeque};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use rumqttc::{AsyncClient, Event, EventLoop, LastWill, MqttOptions, Outgoing, Packet, QoS};
use tokio::sync::mpsc;

use super::{Finishing, Output, RunEnd, Tick};
use crate::config::MqttSection;
use crate::pipeline::alert::level_name;
use crate::pipeline::track::Tracked;

/// How long a clean exit waits for the broker to acknowledge what is queued.
const FINISH_TIMEOUT: Duration = Duration::from_secs(5);
/// Between reconnection attempts.
const RECONNECT: Duration = Duration::from_secs(1);

enum ToTask {
    Alert { seq: u64, json: Vec<u8> },
    Status(Vec<u8>),
}

pub struct MqttOutput {
    tx: mpsc::UnboundedSender<ToTask>,
    task: tokio::task::JoinHandle<()>,
    rig: String,
    site: String,
    status_every: Duration,
    last_status: Option<Instant>,
    alerts: u64,
    raised: u64,
    levels: BTreeMap<String, &'static str>,
}

/// `rotorwatch/<site>/<rig>`.
pub fn prefix(site: &str, rig: &str) -> String {
    format!("rotorwatch/{site}/{rig}")
}

fn options(cfg: &MqttSection, rig: &str, will: Vec<u8>) -> Result<MqttOptions> {
    let (host, port) = cfg
        .broker_addr()
        .map_err(|e| anyhow::anyhow!("mqtt.broker = {:?}: {e}", cfg.broker))?;
    let id = match cfg.client_id.as_str() {
        "" => format!("rotorwatch-{}-{rig}", cfg.site),
        id => id.to_string(),
    };
    let mut o = MqttOptions::new(id, host, port);
    o.set_keep_alive(Duration::from_secs_f64(cfg.keep_alive_s))
        .set_clean_session(true)
        .set_last_will(LastWill::new(
            format!("{}/status", prefix(&cfg.site, rig)),
            will,
            QoS::AtLeastOnce,
            true,
        ));
    if !cfg.username.is_empty() {
        let password = match cfg.password_file.as_str() {
            "" => String::new(),
            f => std::fs::read_to_string(f)
                .with_context(|| format!("mqtt.password_file = {f:?}: cannot read"))?
                .lines()
                .next()
                .unwrap_or("")
                .to_string(),
        };
        o.set_credentials(cfg.username.clone(), password);
    }
    if cfg.tls {
        let read = |key: &str, f: &str| {
            std::fs::read(f).with_context(|| format!("mqtt.{key} = {f:?}: cannot read"))
        };
        let ca = read("ca_file", &cfg.ca_file)?;
        let client_auth = match cfg.cert_file.as_str() {
            "" => None,
            cert => Some((read("cert_file", cert)?, read("key_file", &cfg.key_file)?)),
        };
        // rustls' ring provider (already in the tree for Zenoh's TLS); once per process.
        // Deprecated for its lack of post-quantum key exchange; aws-lc-rs, which has it, is a
        // C/CMake build of minutes on 2 cores, and ring is what Zenoh's TLS already uses here.
        #[allow(deprecated)]
        let _ = rustls::crypto::ring::default_provider().install_default();
        o.set_transport(rumqttc::Transport::tls(ca, client_auth, None));
    }
    Ok(o)
}

impl MqttOutput {
    /// Starts the client; it connects (and reconnects) in the background, so a broker that is
    /// not up yet does not stop the run.
    pub fn start(cfg: &MqttSection, rig: &str) -> Result<Self> {
        let will =
            serde_json::json!({"rig": rig, "site": cfg.site, "state": "offline"}).to_string();
        let opts = options(cfg, rig, will.into_bytes())?;
        let (client, eventloop) = AsyncClient::new(opts, 64);
        let (tx, rx) = mpsc::unbounded_channel();
        let p = prefix(&cfg.site, rig);
        let link = Link {
            client,
            alert_topic: format!("{p}/alert"),
            status_topic: format!("{p}/status"),
            outbox: BTreeMap::new(),
            limit: cfg.queue_alerts,
            dropped: 0,
            next: 0,
            awaiting: VecDeque::new(),
            by_pkid: HashMap::new(),
            status: None,
            status_sent: true,
            connected: false,
            complained: None,
        };
        tracing::info!(broker = %cfg.broker, topics = %format!("{p}/alert, {p}/status"), tls = cfg.tls, "MQTT output.");
        Ok(Self {
            tx,
            task: tokio::spawn(link.run(eventloop, rx)),
            rig: rig.into(),
            site: cfg.site.clone(),
            status_every: Duration::from_secs_f64(cfg.status_interval_s),
            last_status: None,
            alerts: 0,
            raised: 0,
            levels: BTreeMap::new(),
        })
    }

    fn status(&self, state: &str) -> Vec<u8> {
        serde_json::json!({
            "rig": self.rig, "site": self.site, "state": state, "time_ns": crate::pipeline::unix_ns(),
            "alerts": self.alerts, "raised": self.raised, "levels": self.levels,
        })
        .to_string()
        .into_bytes()
    }
}

impl Output for MqttOutput {
    fn name(&self) -> &'static str {
        "mqtt"
    }

    fn tracked(&mut self, t: &Tracked, _origin_ns: u64) -> Result<()> {
        match t {
            Tracked::Alert(a) => {
                self.alerts += 1;
                self.raised += u64::from(a.kind == crate::pipeline::alert::AlertKind::Raised);
                let json = a.to_json().to_string().into_bytes();
                let _ = self.tx.send(ToTask::Alert {
                    seq: a.sequence,
                    json,
                });
            }
            Tracked::Window(w) => {
                for (c, a) in &w.channels {
                    self.levels.insert(c.name.clone(), level_name(a.level));
                }
            }
            _ => {}
        }
        Ok(())
    }

    fn tick(&mut self, _t: &Tick) {
        if self
            .last_status
            .is_none_or(|t| t.elapsed() >= self.status_every)
        {
            self.last_status = Some(Instant::now());
            let _ = self.tx.send(ToTask::Status(self.status("running")));
        }
    }

    /// The retained status says `stopped`; what is queued is sent (within 5 s), then the
    /// client disconnects.
    fn finish(self: Box<Self>, _end: &RunEnd) -> Finishing {
        let _ = self.tx.send(ToTask::Status(self.status("stopped")));
        let Self { tx, task, .. } = *self;
        drop(tx);
        Box::pin(async move {
            if tokio::time::timeout(FINISH_TIMEOUT + Duration::from_secs(1), task)
                .await
                .is_err()
            {
                tracing::warn!("MQTT: the client did not finish in time.");
            }
        })
    }
}

/// What the background task keeps: the outbox of unacknowledged alerts and what was handed
/// to the client in this connection.
struct Link {
    client: AsyncClient,
    alert_topic: String,
    status_topic: String,
    /// Alerts by sequence, until acknowledged.
    outbox: BTreeMap<u64, Vec<u8>>,
    limit: usize,
    dropped: u64,
    /// The first sequence not yet handed to the client in this connection.
    next: u64,
    /// Publishes handed to the client, in order, waiting for their packet id (None: status).
    awaiting: VecDeque<Option<u64>>,
    by_pkid: HashMap<u16, u64>,
    status: Option<Vec<u8>>,
    status_sent: bool,
    connected: bool,
    /// When a failure to connect was last logged (at most once a minute).
    complained: Option<Instant>,
}

impl Link {
    async fn run(mut self, mut eventloop: EventLoop, mut rx: mpsc::UnboundedReceiver<ToTask>) {
        let mut open = true;
        let mut deadline: Option<tokio::time::Instant> = None;
        loop {
            self.hand_over();
            if !open && self.outbox.is_empty() && self.status_sent && self.awaiting.is_empty() {
                break;
            }
            let until =
                deadline.unwrap_or_else(|| tokio::time::Instant::now() + Duration::from_secs(3600));
            tokio::select! {
                m = rx.recv(), if open => match m {
                    Some(ToTask::Alert { seq, json }) => self.queue(seq, json),
                    Some(ToTask::Status(s)) => (self.status, self.status_sent) = (Some(s), false),
                    None => {
                        open = false;
                        deadline = Some(tokio::time::Instant::now() + FINISH_TIMEOUT);
                    }
                },
                ev = eventloop.poll() => self.event(ev).await,
                _ = tokio::time::sleep_until(until), if deadline.is_some() => {
                    tracing::warn!(unacknowledged = self.outbox.len(), "MQTT: alerts not acknowledged by the broker at exit.");
                    break;
                }
            }
        }
        if self.dropped > 0 {
            tracing::warn!(
                dropped = self.dropped,
                "MQTT: alerts dropped while the outbox was full."
            );
        }
        if self.connected {
            let _ = self.client.try_disconnect();
            // Let the event loop send the DISCONNECT.
            let _ = tokio::time::timeout(Duration::from_millis(500), async {
                while !matches!(
                    eventloop.poll().await,
                    Ok(Event::Outgoing(Outgoing::Disconnect)) | Err(_)
                ) {}
            })
            .await;
        }
    }

    fn queue(&mut self, seq: u64, json: Vec<u8>) {
        if self.outbox.len() >= self.limit {
            self.dropped += 1;
            return;
        }
        self.outbox.insert(seq, json);
    }

    /// Hands the status and every alert not yet handed over to the client, in order.
    fn hand_over(&mut self) {
        if !self.connected {
            return;
        }
        if let (false, Some(s)) = (self.status_sent, &self.status) {
            if self
                .client
                .try_publish(&self.status_topic, QoS::AtLeastOnce, true, s.clone())
                .is_ok()
            {
                self.status_sent = true;
                self.awaiting.push_back(None);
            }
        }
        let pending: Vec<(u64, Vec<u8>)> = self
            .outbox
            .range(self.next..)
            .map(|(k, v)| (*k, v.clone()))
            .collect();
        for (seq, json) in pending {
            if self
                .client
                .try_publish(&self.alert_topic, QoS::AtLeastOnce, false, json)
                .is_err()
            {
                // The client's queue is full: the rest goes after the next event.
                break;
            }
            self.awaiting.push_back(Some(seq));
            self.next = seq + 1;
        }
    }

    async fn event(&mut self, ev: Result<Event, rumqttc::ConnectionError>) {
        match ev {
            Ok(Event::Incoming(Packet::ConnAck(_))) => {
                // A new session: everything not acknowledged goes again, from the oldest.
                tracing::info!(queued = self.outbox.len(), "MQTT: connected to the broker.");
                self.connected = true;
                self.awaiting.clear();
                self.by_pkid.clear();
                self.next = 0;
                self.status_sent = self.status.is_none();
            }
            Ok(Event::Outgoing(Outgoing::Publish(pkid))) => {
                if let Some(Some(seq)) = self.awaiting.pop_front() {
                    self.by_pkid.insert(pkid, seq);
                }
            }
            Ok(Event::Incoming(Packet::PubAck(ack))) => {
                if let Some(seq) = self.by_pkid.remove(&ack.pkid) {
                    self.outbox.remove(&seq);
                }
            }
            Ok(_) => {}
            Err(e) => {
                if self.connected {
                    tracing::warn!(error = %e, queued = self.outbox.len(), "MQTT: lost the broker; reconnecting.");
                } else if self
                    .complained
                    .is_none_or(|t| t.elapsed() >= Duration::from_secs(60))
                {
                    self.complained = Some(Instant::now());
                    tracing::warn!(error = %e, queued = self.outbox.len(), "MQTT: cannot reach the broker; retrying every second.");
                }
                self.connected = false;
                tokio::time::sleep(RECONNECT).await;
            }
        }
    }
}
