//! `rotorwatch fleet`: many rigs' alerts and states in one place, over Zenoh.
//!
//! Subscribes to `--key` (default `rotorwatch/**`: every site and rig), follows the rigs'
//! liveliness tokens, asks their `status` queryables when they appear, after each of their
//! alerts and every `--table-s`,
//! and prints one line per alert and a table of rig states (`--json`: one JSON object per
//! line for machines). `--record FILE.mcap` is a fleet historian: every alert, orders and
//! status record received, under `/<site>/<rig>/...` with results.mcap's schemas.
//!
//! [`FleetView`] is the stage (messages in, lines and the table out); `run` is the thin loop
//! around the Zenoh session. What arrives from the network is checked: a payload that is not a
//! rotorwatch envelope is reported with its key and skipped, never trusted.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Duration;

use anyhow::{anyhow, Context, Result};
use clap::Args;
use rotorwatch::pipeline::fleet::{self, SCHEMA_VERSION};
use rotorwatch::pipeline::unix_ns;
use serde_json::{json, Value};

#[derive(Args, Debug)]
pub struct FleetArgs {
    /// Zenoh endpoints to connect to (repeatable), e.g. tcp/10.0.0.5:7447 or tls/host:7448; a
    /// bare port is tcp on loopback.
    #[arg(long)]
    pub connect: Vec<String>,
    /// Endpoints to listen on (repeatable): rigs connect here. Nothing listens unless given.
    #[arg(long)]
    pub listen: Vec<String>,
    /// Zenoh mode: peer, client, or router (routes between everything connected to it: one per
    /// site, in place of a zenohd).
    #[arg(long, default_value = "peer", value_parser = ["peer", "client", "router"])]
    pub mode: String,
    /// Key expression to follow.
    #[arg(long, default_value = "rotorwatch/**")]
    pub key: String,
    /// A Zenoh configuration file (JSON5) for TLS, access control or the lease; --mode,
    /// --connect, --listen override it.
    #[arg(long)]
    pub zenoh_config: Option<PathBuf>,
    /// Zenoh multicast scouting (UDP): off unless asked for.
    #[arg(long)]
    pub multicast_scouting: bool,
    /// One JSON object per line (alerts, rigs joining and leaving, status, tables).
    #[arg(long)]
    pub json: bool,
    /// Print every orders message too.
    #[arg(long)]
    pub orders: bool,
    /// Record what arrives to this MCAP file (a new file: an existing one is never replaced).
    #[arg(long)]
    pub record: Option<PathBuf>,
    /// Seconds between status queries and tables.
    #[arg(value_parser = super::InRange(0.2, 86400.0), long, default_value_t = 10.0)]
    pub table_s: f64,
    /// Stop after this many seconds (default: until SIGINT or SIGTERM).
    #[arg(value_parser = super::InRange(0.1, 1e7), long)]
    pub duration_s: Option<f64>,
}

/// One rig as the fleet knows it.
#[derive(Debug, Clone, Default)]
pub struct Rig {
    pub alive: bool,
    pub status: Option<Value>,
    pub alerts: u64,
    pub orders: u64,
    /// The last envelope sequence number seen, and messages missing between those seen.
    pub last_seq: u64,
    pub missed: u64,
    pub last_alert: Option<String>,
}

/// What one received message was.
#[derive(Debug, Clone, PartialEq)]
pub enum Received {
    Alert {
        site: String,
        rig: String,
        envelope: Value,
    },
    Orders {
        site: String,
        rig: String,
        channel: String,
        envelope: Value,
    },
}

/// The stage: the fleet's rigs from what arrives.
#[derive(Debug, Default)]
pub struct FleetView {
    pub rigs: BTreeMap<(String, String), Rig>,
    pub changed: bool,
}

/// `rotorwatch/<site>/<rig>/<rest>` split, when it is one of ours.
pub fn split_key(key: &str) -> Option<(&str, &str, &str)> {
    let rest = key.strip_prefix("rotorwatch/")?;
    let mut it = rest.splitn(3, '/');
    let (site, rig, tail) = (it.next()?, it.next()?, it.next()?);
    (fleet::is_key_chunk(site) && fleet::is_key_chunk(rig)).then_some((site, rig, tail))
}

impl FleetView {
    fn rig(&mut self, site: &str, rig: &str) -> &mut Rig {
        self.rigs
            .entry((site.to_string(), rig.to_string()))
            .or_default()
    }

    /// A sample on `key`: the envelope checked against its key, the rig's counters updated.
    pub fn message(&mut self, key: &str, payload: &[u8]) -> Result<Received, String> {
        let (site, rig, tail) = split_key(key)
            .ok_or_else(|| format!("{key}: not a rotorwatch/<site>/<rig>/... key"))?;
        let e: Value =
            serde_json::from_slice(payload).map_err(|err| format!("{key}: not JSON ({err})"))?;
        if e["schema_version"].as_u64() != Some(SCHEMA_VERSION as u64) {
            return Err(format!(
                "{key}: schema_version {} (this rotorwatch reads {SCHEMA_VERSION})",
                e["schema_version"]
            ));
        }
        if e["site"] != site || e["rig"] != rig {
            return Err(format!("{key}: envelope names {}/{}", e["site"], e["rig"]));
        }
        let seq = e["seq"].as_u64().ok_or_else(|| format!("{key}: no seq"))?;
        if !e["record"].is_object() {
            return Err(format!("{key}: no record"));
        }
        let r = self.rig(site, rig);
        // A restarted daemon counts from 1 again.
        if seq > r.last_seq + 1 && r.last_seq > 0 {
            r.missed += seq - r.last_seq - 1;
        }
        r.last_seq = seq;
        let out = if tail == "alert" {
            r.alerts += 1;
            r.last_alert = Some(format!(
                "{} {} {}",
                e["record"]["channel"].as_str().unwrap_or("?"),
                e["record"]["level"].as_str().unwrap_or("?"),
                e["record"]["kind"].as_str().unwrap_or("?")
            ));
            self.changed = true;
            Received::Alert {
                site: site.into(),
                rig: rig.into(),
                envelope: e,
            }
        } else if let Some(ch) = tail.strip_prefix("orders/") {
            r.orders += 1;
            Received::Orders {
                site: site.into(),
                rig: rig.into(),
                channel: ch.into(),
                envelope: e,
            }
        } else {
            return Err(format!("{key}: not an alert or orders key"));
        };
        Ok(out)
    }

    /// A liveliness token `rotorwatch/<site>/<rig>/alive` appeared or went: the rig, if it
    /// changed.
    pub fn liveliness(&mut self, key: &str, alive: bool) -> Option<(String, String)> {
        let (site, rig, tail) = split_key(key)?;
        if tail != "alive" {
            return None;
        }
        let r = self.rig(site, rig);
        if r.alive == alive {
            return None;
        }
        r.alive = alive;
        self.changed = true;
        Some((site.into(), rig.into()))
    }

    /// A status reply.
    pub fn status(&mut self, key: &str, payload: &[u8]) -> Result<Value, String> {
        let (site, rig, _) = split_key(key)
            .ok_or_else(|| format!("{key}: not a rotorwatch/<site>/<rig>/status key"))?;
        let v: Value =
            serde_json::from_slice(payload).map_err(|e| format!("{key}: not JSON ({e})"))?;
        if v["schema"] != "rotorwatch.FleetStatus" || v["site"] != site || v["rig"] != rig {
            return Err(format!("{key}: not the status of {site}/{rig}"));
        }
        let r = self.rig(site, rig);
        if r.status
            .as_ref()
            .map(|s| (&s["state"], &s["channels_not_ok"]))
            != Some((&v["state"], &v["channels_not_ok"]))
        {
            self.changed = true;
        }
        self.rig(site, rig).status = Some(v.clone());
        Ok(v)
    }

    /// The table as JSON rows.
    pub fn rows(&self) -> Vec<Value> {
        self.rigs
            .iter()
            .map(|((site, rig), r)| {
                let s = r.status.as_ref();
                let not_ok: Vec<Value> = s.and_then(|s| s["channels_not_ok"].as_array()).map_or(vec![], |a| a.iter().map(|c| c["channel"].clone()).collect());
                json!({"site": site, "rig": rig, "alive": r.alive, "state": s.map(|s| s["state"].clone()), "machine": s.map(|s| s["last_window"]["state"].clone()),
                    "speed_rpm": s.map(|s| s["last_window"]["speed_rpm"].clone()), "channels_not_ok": not_ok, "last_window": s.map(|s| s["last_window"]["seq"].clone()),
                    "baseline_age_s": s.map(|s| s["baseline"]["age_s"].clone()), "alerts": r.alerts, "orders": r.orders, "missed": r.missed, "last_alert": r.last_alert})
            })
            .collect()
    }

    /// The table for people.
    pub fn table(&self) -> String {
        let cell = |v: &Value| match v {
            Value::Null => "-".to_string(),
            Value::String(s) => s.clone(),
            Value::Number(n) => n.as_f64().map_or(n.to_string(), |f| {
                if f.fract() == 0.0 {
                    format!("{f:.0}")
                } else {
                    format!("{f:.1}")
                }
            }),
            Value::Array(a) if a.is_empty() => "-".into(),
            Value::Array(a) => a
                .iter()
                .map(|x| x.as_str().unwrap_or("?").to_string())
                .collect::<Vec<_>>()
                .join(","),
            v => v.to_string(),
        };
        let age = |v: &Value| v.as_f64().map_or("-".into(), human_age);
        let mut lines = vec![format!(
            "{:<24} {:<5} {:<8} {:<10} {:>6} {:<12} {:>7} {:>9} {:>6}  {}",
            "SITE/RIG",
            "ALIVE",
            "STATE",
            "MACHINE",
            "RPM",
            "NOT OK",
            "WINDOW",
            "BASELINE",
            "ALERTS",
            "LAST ALERT"
        )];
        for r in self.rows() {
            lines.push(format!(
                "{:<24} {:<5} {:<8} {:<10} {:>6} {:<12} {:>7} {:>9} {:>6}  {}",
                format!("{}/{}", cell(&r["site"]), cell(&r["rig"])),
                if r["alive"] == true { "yes" } else { "NO" },
                cell(&r["state"]),
                cell(&r["machine"]),
                r["speed_rpm"]
                    .as_f64()
                    .map_or("-".into(), |f| format!("{f:.0}")),
                cell(&r["channels_not_ok"]),
                cell(&r["last_window"]),
                age(&r["baseline_age_s"]),
                cell(&r["alerts"]),
                cell(&r["last_alert"])
            ));
        }
        lines.join("\n")
    }
}

fn human_age(s: f64) -> String {
    match s {
        s if s < 120.0 => format!("{s:.0} s"),
        s if s < 7200.0 => format!("{:.0} min", s / 60.0),
        s if s < 172_800.0 => format!("{:.1} h", s / 3600.0),
        s => format!("{:.1} d", s / 86400.0),
    }
}

/// The fleet historian: what arrives, in an MCAP file with results.mcap's schemas.
struct Historian {
    w: rotorwatch::recording::results::ResultsWriter,
    names: Vec<&'static str>,
}

impl Historian {
    fn create(path: &std::path::Path) -> Result<Self> {
        let mut w = rotorwatch::recording::results::ResultsWriter::create_new(path)
            .with_context(|| format!("{}: the fleet historian needs a new file", path.display()))?;
        let mut names = vec![];
        for (name, s) in rotorwatch::pipeline::outputs::records::schemas()
            .into_iter()
            .chain([
                ("rotorwatch.FleetStatus", fleet::status_schema()),
                ("rotorwatch.FleetRigEvent", fleet::rig_event_schema()),
            ])
        {
            w.add_schema(name, &s)?;
            names.push(name);
        }
        names.extend(rotorwatch::recording::results::builtin_schemas().map(|(n, _)| n));
        Ok(Self { w, names })
    }

    fn write(&mut self, schema: &str, topic: &str, time_ns: u64, v: &Value) -> Result<()> {
        let Some(&name) = self.names.iter().find(|&&n| n == schema) else {
            return Err(anyhow!(
                "{topic}: schema {schema:?} is not one this rotorwatch knows; not recorded"
            ));
        };
        Ok(self.w.write_json(name, topic, time_ns, v)?)
    }
}

/// What the status task hands the loop.
type StatusReply = (String, Vec<u8>);

async fn ask_status(
    session: zenoh::Session,
    selector: String,
    tx: tokio::sync::mpsc::Sender<StatusReply>,
) {
    match session.get(&selector).timeout(Duration::from_secs(3)).await {
        Ok(replies) => {
            while let Ok(reply) = replies.recv_async().await {
                if let Ok(s) = reply.result() {
                    let _ = tx
                        .send((
                            s.key_expr().to_string(),
                            s.payload().to_bytes().into_owned(),
                        ))
                        .await;
                }
            }
        }
        Err(e) => tracing::warn!(%selector, error = %e, "Fleet: status query failed."),
    }
}

pub fn run(a: FleetArgs) -> Result<()> {
    if a.connect.is_empty() && a.listen.is_empty() && !a.multicast_scouting {
        anyhow::bail!("give --connect ENDPOINT (a router or a rig) or --listen ENDPOINT (rigs connect here), e.g. --listen 7447; multicast scouting is off unless --multicast-scouting");
    }
    for e in a.connect.iter().chain(&a.listen) {
        fleet::endpoint(e)
            .parse::<zenoh::config::EndPoint>()
            .map_err(|err| anyhow!("{e:?}: not a Zenoh endpoint such as tcp/HOST:PORT ({err})"))?;
    }
    zenoh::key_expr::KeyExpr::try_from(a.key.as_str())
        .map_err(|e| anyhow!("--key {:?}: not a key expression ({e})", a.key))?;
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .context("tokio runtime")?;
    rt.block_on(run_async(a))
}

async fn run_async(a: FleetArgs) -> Result<()> {
    use std::io::Write;
    use tokio::signal::unix::{signal, SignalKind};
    use zenoh::sample::SampleKind;
    let file = a
        .zenoh_config
        .as_ref()
        .map(|p| p.display().to_string())
        .unwrap_or_default();
    let cfg = fleet::zenoh_config(&a.mode, &a.connect, &a.listen, &file, a.multicast_scouting)?;
    let mut historian = a.record.as_deref().map(Historian::create).transpose()?;
    let session = zenoh::open(cfg)
        .await
        .map_err(|e| anyhow!("cannot open the Zenoh session: {e}"))?;
    let sub = session
        .declare_subscriber(&a.key)
        .await
        .map_err(|e| anyhow!("subscriber {}: {e}", a.key))?;
    let live = session
        .liveliness()
        .declare_subscriber(&a.key)
        .history(true)
        .await
        .map_err(|e| anyhow!("liveliness subscriber {}: {e}", a.key))?;
    let (status_tx, mut status_rx) = tokio::sync::mpsc::channel::<StatusReply>(1024);
    let (mut term, mut int) = (
        signal(SignalKind::terminate())?,
        signal(SignalKind::interrupt())?,
    );
    let mut tick = tokio::time::interval(Duration::from_secs_f64(a.table_s));
    let deadline = a
        .duration_s
        .map(|d| tokio::time::Instant::now() + Duration::from_secs_f64(d));
    let until = async move {
        match deadline {
            Some(t) => tokio::time::sleep_until(t).await,
            None => std::future::pending().await,
        }
    };
    tokio::pin!(until);
    eprintln!(
        "fleet: following {} (mode {}, connect {:?}, listen {:?})",
        a.key, a.mode, a.connect, a.listen
    );
    let mut view = FleetView::default();
    let mut out = std::io::stdout().lock();
    let mut bad = 0u64;
    let mut report_bad = |msg: String| {
        bad += 1;
        // The first few and then every thousandth: a flood of bad input does not flood the log.
        if bad <= 10 || bad.is_multiple_of(1000) {
            tracing::warn!(skipped = bad, "Fleet: {msg}");
        }
    };
    let record = |h: &mut Option<Historian>, schema: &str, topic: String, t: u64, v: &Value| {
        if let Some(h) = h {
            if let Err(e) = h.write(schema, &topic, t, v) {
                tracing::warn!(error = %format!("{e:#}"), "Fleet historian: a record was not written.");
            }
        }
    };
    loop {
        tokio::select! {
            biased;
            _ = term.recv() => break,
            _ = int.recv() => break,
            _ = &mut until => break,
            s = sub.recv_async() => {
                let Ok(s) = s else { break };
                let now = unix_ns();
                let key = s.key_expr().to_string();
                match view.message(&key, &s.payload().to_bytes()) {
                    Ok(Received::Alert { site, rig, envelope }) => {
                        let r = &envelope["record"];
                        if a.json {
                            writeln!(out, "{}", json!({"event": "alert", "received_ns": now, "key": key, "envelope": envelope}))?;
                        } else {
                            writeln!(out, "{} {site}/{rig} {} {} {}: {}", rotorwatch::recording::index::utc_text(now), r["channel"].as_str().unwrap_or("?"), r["level"].as_str().unwrap_or("?").to_uppercase(), r["kind"].as_str().unwrap_or("?"), r["message"].as_str().unwrap_or(""))?;
                        }
                        record(&mut historian, envelope["schema"].as_str().unwrap_or(""), format!("/{site}/{rig}/alerts"), envelope["log_time_ns"].as_u64().unwrap_or(now), r);
                        // The rig's state changed: its row follows now, not at the next tick.
                        tokio::spawn(ask_status(session.clone(), format!("{}/status", fleet::prefix(&site, &rig)), status_tx.clone()));
                    }
                    Ok(Received::Orders { site, rig, channel, envelope }) => {
                        if a.orders {
                            if a.json {
                                writeln!(out, "{}", json!({"event": "orders", "received_ns": now, "key": key, "envelope": envelope}))?;
                            } else {
                                let c = &envelope["record"]["cwt"];
                                let amp = |k: usize| c[k]["amplitude"].as_f64().map_or("-".into(), |v| format!("{:.3e}", v));
                                writeln!(out, "{} {site}/{rig} {channel} orders {:.0} rpm 1X {} 2X {}", rotorwatch::recording::index::utc_text(now), envelope["record"]["speed_rpm"].as_f64().unwrap_or(0.0), amp(0), amp(1))?;
                            }
                        }
                        record(&mut historian, envelope["schema"].as_str().unwrap_or(""), format!("/{site}/{rig}/orders/{channel}"), envelope["log_time_ns"].as_u64().unwrap_or(now), &envelope["record"]);
                    }
                    Err(e) => report_bad(e),
                }
            }
            s = live.recv_async() => {
                let Ok(s) = s else { break };
                let now = unix_ns();
                let key = s.key_expr().to_string();
                let alive = s.kind() == SampleKind::Put;
                if let Some((site, rig)) = view.liveliness(&key, alive) {
                    if a.json {
                        writeln!(out, "{}", json!({"event": if alive { "joined" } else { "left" }, "site": site, "rig": rig, "received_ns": now}))?;
                    } else {
                        writeln!(out, "{} {site}/{rig} {}", rotorwatch::recording::index::utc_text(now), if alive { "joined" } else { "LEFT (its liveliness token is gone)" })?;
                    }
                    record(&mut historian, "rotorwatch.FleetRigEvent", "/fleet/rigs".into(), now, &json!({"site": site, "rig": rig, "alive": alive}));
                    if alive {
                        tokio::spawn(ask_status(session.clone(), format!("{}/status", fleet::prefix(&site, &rig)), status_tx.clone()));
                    }
                }
            }
            Some((key, payload)) = status_rx.recv() => {
                let now = unix_ns();
                match view.status(&key, &payload) {
                    Ok(v) => {
                        if a.json {
                            writeln!(out, "{}", json!({"event": "status", "received_ns": now, "key": key, "status": v}))?;
                        }
                        if let Some((site, rig, _)) = split_key(&key) {
                            record(&mut historian, "rotorwatch.FleetStatus", format!("/{site}/{rig}/status"), now, &v);
                        }
                    }
                    Err(e) => report_bad(e),
                }
            }
            _ = tick.tick() => {
                tokio::spawn(ask_status(session.clone(), status_selector(&a.key), status_tx.clone()));
                if view.changed {
                    view.changed = false;
                    if a.json {
                        writeln!(out, "{}", json!({"event": "table", "time_ns": unix_ns(), "rigs": view.rows()}))?;
                    } else if !view.rigs.is_empty() {
                        writeln!(out, "{}", view.table())?;
                    }
                }
            }
        }
        out.flush()?;
    }
    if a.json {
        writeln!(
            out,
            "{}",
            json!({"event": "table", "time_ns": unix_ns(), "rigs": view.rows()})
        )?;
    } else {
        writeln!(out, "{}", view.table())?;
    }
    out.flush()?;
    if let Some(h) = historian {
        h.w.finish()?;
        eprintln!(
            "fleet: recorded to {}",
            a.record
                .as_deref()
                .unwrap_or(std::path::Path::new(""))
                .display()
        );
    }
    let _ = session.close().await;
    Ok(())
}

/// The selector asking every status under `key`.
fn status_selector(key: &str) -> String {
    match key.strip_suffix("/**") {
        Some(base) => format!("{base}/**/status"),
        None => key.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn env(site: &str, rig: &str, seq: u64, record: Value) -> Vec<u8> {
        json!({"schema": "rotorwatch.Alert", "schema_version": SCHEMA_VERSION, "site": site, "rig": rig, "seq": seq, "log_time_ns": 1, "record": record}).to_string().into_bytes()
    }

    #[test]
    fn messages_are_checked_against_their_key_and_gaps_counted() {
        let mut v = FleetView::default();
        let r = v
            .message(
                "rotorwatch/lab/a/alert",
                &env(
                    "lab",
                    "a",
                    1,
                    json!({"channel": "x", "level": "alert", "kind": "raised"}),
                ),
            )
            .unwrap();
        assert!(matches!(r, Received::Alert { ref rig, .. } if rig == "a"));
        v.message("rotorwatch/lab/a/orders/x", &env("lab", "a", 4, json!({})))
            .unwrap();
        let a = &v.rigs[&("lab".into(), "a".into())];
        assert_eq!((a.alerts, a.orders, a.missed), (1, 1, 2));
        assert_eq!(a.last_alert.as_deref(), Some("x alert raised"));
        // Hostile or foreign input is named and refused.
        assert!(v
            .message("rotorwatch/lab/a/alert", b"{not json")
            .unwrap_err()
            .contains("rotorwatch/lab/a/alert: not JSON"));
        assert!(v
            .message("rotorwatch/lab/b/alert", &env("lab", "a", 5, json!({})))
            .unwrap_err()
            .contains("envelope names"));
        assert!(v.message("other/x/y/alert", b"{}").is_err());
        assert!(v
            .message("rotorwatch/lab/a/alert", br#"{"schema_version": 99}"#)
            .unwrap_err()
            .contains("schema_version 99"));
        assert!(v
            .message("rotorwatch/lab/a/alert", &env("lab", "a", 6, json!(null)))
            .unwrap_err()
            .contains("no record"));
    }

    #[test]
    fn liveliness_and_status_build_the_table() {
        let mut v = FleetView::default();
        assert_eq!(
            v.liveliness("rotorwatch/lab/a/alive", true),
            Some(("lab".into(), "a".into()))
        );
        assert_eq!(
            v.liveliness("rotorwatch/lab/a/alive", true),
            None,
            "no change, no line"
        );
        let st = fleet::FleetState::new("lab", "a", &["x".into()], 0).status(5);
        v.status("rotorwatch/lab/a/status", st.to_string().as_bytes())
            .unwrap();
        assert!(
            v.status("rotorwatch/lab/b/status", st.to_string().as_bytes())
                .is_err(),
            "a status must be its key's rig"
        );
        let rows = v.rows();
        assert_eq!(rows[0]["state"], "learning");
        assert_eq!(rows[0]["alive"], true);
        assert_eq!(
            v.liveliness("rotorwatch/lab/a/alive", false),
            Some(("lab".into(), "a".into()))
        );
        let t = v.table();
        assert!(
            t.lines().nth(1).unwrap().starts_with("lab/a") && t.contains(" NO "),
            "{t}"
        );
    }

    #[test]
    fn status_is_asked_under_the_key() {
        assert_eq!(status_selector("rotorwatch/**"), "rotorwatch/**/status");
        assert_eq!(
            status_selector("rotorwatch/lab/**"),
            "rotorwatch/lab/**/status"
        );
        assert_eq!(
            split_key("rotorwatch/lab/a/orders/x"),
            Some(("lab", "a", "orders/x"))
        );
        assert_eq!(split_key("rotorwatch/l*b/a/alert"), None);
        assert!(human_age(90.0) == "90 s" && human_age(3.0 * 86400.0) == "3.0 d");
    }
}
