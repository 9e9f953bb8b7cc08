//! The live view: a Foxglove WebSocket server (the Foxglove SDK, opt-in `[live] foxglove_ws`)
//! publishing what results.mcap records, on the same topics with the same JSON schemas, while
//! the run goes: orders, spectra, scalograms (foxglove.RawImage), tracker records, alerts (and
//! their foxglove.Log lines), counters, transients.
//!
//! [`LiveView::publish`] takes each results [`Record`] as the results sink writes it (one path:
//! what Foxglove shows live is what the file holds). The per-channel topics the run will write
//! are advertised at start, so a client that connects before the first window misses nothing.
//! The SDK runs the server on the daemon's tokio runtime; messages go out on its own context
//! (no global state, no MCAP sink of the SDK).

use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::sync::Arc;

use anyhow::{anyhow, Result};
use foxglove::{ChannelBuilder, Context, PartialMetadata, RawChannel, Schema, WebSocketServer, WebSocketServerHandle};

use crate::recording::results::Record;

pub struct LiveView {
    ctx: Arc<Context>,
    server: WebSocketServerHandle,
    schemas: BTreeMap<&'static str, String>,
    channels: BTreeMap<String, Arc<RawChannel>>,
}

impl LiveView {
    /// Starts the server on `addr` named after `rig`, with `schemas` (name -> JSON Schema) and
    /// `topics` (topic, schema name) advertised at once.
    pub async fn start(addr: SocketAddr, rig: &str, schemas: Vec<(&'static str, serde_json::Value)>, topics: &[(String, &'static str)]) -> Result<Self> {
        let ctx = Context::new();
        let server = WebSocketServer::new()
            .name(format!("rotorwatch {rig}"))
            .bind(addr.ip().to_string(), addr.port())
            .context(&ctx)
            .start()
            .await
            .map_err(|e| anyhow!("live.foxglove_ws: cannot listen on {addr}: {e}"))?;
        let mut me = Self { ctx, server, schemas: schemas.into_iter().map(|(n, s)| (n, s.to_string())).collect(), channels: BTreeMap::new() };
        for (topic, schema) in topics {
            me.channel(topic, schema)?;
        }
        Ok(me)
    }

    /// The port it listens on.
    pub fn port(&self) -> u16 {
        self.server.port()
    }

    fn channel(&mut self, topic: &str, schema: &'static str) -> Result<Arc<RawChannel>> {
        if let Some(c) = self.channels.get(topic) {
            return Ok(c.clone());
        }
        let data = self.schemas.get(schema).cloned().unwrap_or_else(|| "{}".into());
        let c = ChannelBuilder::new(topic)
            .message_encoding("json")
            .schema(Schema::new(schema, "jsonschema", data.into_bytes()))
            .context(&self.ctx)
            .build_raw()
            .map_err(|e| anyhow!("live view: topic {topic}: {e}"))?;
        self.channels.insert(topic.to_string(), c.clone());
        Ok(c)
    }

    /// Sends one results record to every subscribed client, stamped with its log time.
    pub fn publish(&mut self, r: &Record) {
        match self.channel(&r.topic, r.schema) {
            Ok(c) => {
                if c.has_sinks() {
                    let bytes = serde_json::to_vec(&r.value).expect("a JSON value serialises");
                    c.log_with_meta(&bytes, PartialMetadata { log_time: Some(r.time_ns) });
                }
            }
            Err(e) => tracing::warn!(error = %e, "Live view: a topic could not be advertised."),
        }
    }
}

impl Drop for LiveView {
    fn drop(&mut self) {
        for c in self.channels.values() {
            c.close();
        }
    }
}
