//! The live view: a Foxglove WebSocket server (the Foxglove SDK, opt-in `[live] foxglove_ws`)
//! publishing what results.mcap records, on the same topics with the same JSON schemas, while
//! the run goes: orders, spectra, scalograms (foxglove.RawImage), tracker records, alerts (and
//! their foxglove.Log lines), counters, transients; and the raw waveform of every source
//! channel, decimated (anti-aliased) to `[live] waveform_hz`, on `/waveform/<ch>`
//! (`rotorwatch.Waveform`, half a second a message: a Plot panel in index mode draws it as a
//! scope trace). The waveform goes to the live view only: the raw recording keeps the full rate.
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
use foxglove::{
    ChannelBuilder, Context, PartialMetadata, RawChannel, Schema, WebSocketServer,
    WebSocketServerHandle,
};

use crate::dsp::resample::Decimator;
use crate::recording::results::Record;
use crate::source::{ChannelInfo, Frame};

/// Seconds of decimated waveform in one `/waveform/<ch>` message.
pub const WAVEFORM_BLOCK_S: f64 = 0.5;

/// The JSON Schema of `/waveform/<ch>`.
pub fn waveform_schema() -> serde_json::Value {
    serde_json::json!({"$schema": "https://json-schema.org/draft/2020-12/schema", "title": "rotorwatch.Waveform", "type": "object",
        "description": "A block of one source channel's raw signal, low-passed (Kaiser-windowed sinc, 90 dB stopband from the new Nyquist) and decimated: samples[k] is at time_ns + k / rate_hz s, in the channel's units",
        "properties": {"channel": {"type": "string"}, "time_ns": {"type": "integer"}, "rate_hz": {"type": "number"}, "units": {"type": "string"}, "samples": {"type": "array", "items": {"type": "number"}}},
        "required": ["channel", "time_ns", "rate_hz", "units", "samples"], "additionalProperties": false})
}

/// The stage that turns source frames into decimated waveform blocks (no I/O).
#[derive(Debug)]
pub struct WaveformTap {
    in_hz: f64,
    out_hz: f64,
    block: usize,
    channels: Vec<(String, String, Decimator, Vec<f32>)>,
    /// Time of input sample 0 of the current stream, and where the next frame should start.
    t0_ns: Option<u64>,
    expect_ns: u64,
    emitted: usize,
}

impl WaveformTap {
    /// A tap on `channels` at `in_hz`, decimated by the whole factor nearest `in_hz / out_hz`.
    pub fn new(channels: &[ChannelInfo], in_hz: f64, out_hz: f64) -> Self {
        let factor = ((in_hz / out_hz).round() as usize).max(1);
        let out_hz = in_hz / factor as f64;
        let block = ((WAVEFORM_BLOCK_S * out_hz).round() as usize).max(1);
        let channels = channels
            .iter()
            .map(|c| {
                (
                    c.name.clone(),
                    c.units.clone(),
                    Decimator::new(factor),
                    Vec::with_capacity(block),
                )
            })
            .collect();
        Self {
            in_hz,
            out_hz,
            block,
            channels,
            t0_ns: None,
            expect_ns: 0,
            emitted: 0,
        }
    }

    pub fn out_hz(&self) -> f64 {
        self.out_hz
    }

    /// The topics it writes.
    pub fn topics(&self) -> Vec<(String, &'static str)> {
        self.channels
            .iter()
            .map(|c| (format!("/waveform/{}", c.0), "rotorwatch.Waveform"))
            .collect()
    }

    /// One frame: every block now complete. A frame that does not follow the last one (a gap,
    /// a restarted source, another rate) starts a new stream.
    pub fn step(&mut self, f: &Frame, out: &mut Vec<Record>) {
        let period_ns = 1e9 / self.in_hz;
        let follows = self.t0_ns.is_some()
            && (f.first_sample_time_ns as f64 - self.expect_ns as f64).abs() <= 0.5 * period_ns
            && (f.rate_hz - self.in_hz).abs() < 1e-9 * self.in_hz;
        if !follows {
            for c in &mut self.channels {
                c.2.reset();
                c.3.clear();
            }
            self.t0_ns = Some(f.first_sample_time_ns);
            self.emitted = 0;
            if (f.rate_hz - self.in_hz).abs() >= 1e-9 * self.in_hz {
                // A source at another rate is rejected upstream; draw nothing rather than wrong.
                self.t0_ns = None;
                return;
            }
        }
        self.expect_ns = f.first_sample_time_ns + (f.len() as f64 * period_ns).round() as u64;
        let t0 = self.t0_ns.unwrap_or(0);
        let mut ready = 0;
        for (c, x) in self.channels.iter_mut().zip(&f.samples) {
            c.2.step(x, &mut c.3);
            ready = c.3.len();
        }
        while ready >= self.block {
            let t = t0 + (self.emitted as f64 * 1e9 / self.out_hz).round() as u64;
            for c in &mut self.channels {
                let v = serde_json::json!({"channel": c.0, "time_ns": t, "rate_hz": self.out_hz, "units": c.1, "samples": &c.3[..self.block]});
                out.push(Record::json(
                    "rotorwatch.Waveform",
                    &format!("/waveform/{}", c.0),
                    t,
                    v,
                ));
                c.3.drain(..self.block);
            }
            self.emitted += self.block;
            ready -= self.block;
        }
    }
}

pub struct LiveView {
    ctx: Arc<Context>,
    server: WebSocketServerHandle,
    schemas: BTreeMap<&'static str, String>,
    channels: BTreeMap<String, Arc<RawChannel>>,
    waveform: Option<WaveformTap>,
    blocks: Vec<Record>,
}

impl LiveView {
    /// Starts the server on `addr` named after `rig`, with `schemas` (name -> JSON Schema) and
    /// `topics` (topic, schema name) advertised at once.
    /// With `waveform`, source frames ([`LiveView::frame`]) go out decimated too.
    pub async fn start(
        addr: SocketAddr,
        rig: &str,
        mut schemas: Vec<(&'static str, serde_json::Value)>,
        topics: &[(String, &'static str)],
        waveform: Option<WaveformTap>,
    ) -> Result<Self> {
        schemas.push(("rotorwatch.Waveform", waveform_schema()));
        let ctx = Context::new();
        let server = WebSocketServer::new()
            .name(format!("rotorwatch {rig}"))
            .bind(addr.ip().to_string(), addr.port())
            .context(&ctx)
            .start()
            .await
            .map_err(|e| anyhow!("live.foxglove_ws: cannot listen on {addr}: {e}"))?;
        let wave_topics = waveform.as_ref().map_or(vec![], WaveformTap::topics);
        let mut me = Self {
            ctx,
            server,
            schemas: schemas
                .into_iter()
                .map(|(n, s)| (n, s.to_string()))
                .collect(),
            channels: BTreeMap::new(),
            waveform,
            blocks: Vec::new(),
        };
        for (topic, schema) in topics.iter().chain(&wave_topics) {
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
        let data = self
            .schemas
            .get(schema)
            .cloned()
            .unwrap_or_else(|| "{}".into());
        let c = ChannelBuilder::new(topic)
            .message_encoding("json")
            .schema(Schema::new(schema, "jsonschema", data.into_bytes()))
            .context(&self.ctx)
            .build_raw()
            .map_err(|e| anyhow!("live view: topic {topic}: {e}"))?;
        self.channels.insert(topic.to_string(), c.clone());
        Ok(c)
    }

    /// One source frame: its decimated waveform blocks, once complete, to subscribed clients.
    pub fn frame(&mut self, f: &Frame) {
        let Some(tap) = &mut self.waveform else {
            return;
        };
        let mut blocks = std::mem::take(&mut self.blocks);
        tap.step(f, &mut blocks);
        for r in blocks.drain(..) {
            self.publish(&r);
        }
        self.blocks = blocks;
    }

    /// Sends one results record to every subscribed client, stamped with its log time.
    pub fn publish(&mut self, r: &Record) {
        match self.channel(&r.topic, r.schema) {
            Ok(c) => {
                if c.has_sinks() {
                    let bytes = serde_json::to_vec(&r.value).expect("a JSON value serialises");
                    c.log_with_meta(
                        &bytes,
                        PartialMetadata {
                            log_time: Some(r.time_ns),
                        },
                    );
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

impl super::Output for LiveView {
    fn name(&self) -> &'static str {
        "live view"
    }

    fn record(&mut self, r: &Record) {
        self.publish(r);
    }

    fn frame(&mut self, f: &Frame) {
        LiveView::frame(self, f);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(t_ns: u64, n: usize, k0: usize) -> Frame {
        let x: Vec<f32> = (k0..k0 + n)
            .map(|k| (2.0 * std::f64::consts::PI * 33.3 * k as f64 / 8192.0).sin() as f32)
            .collect();
        Frame {
            first_sample_time_ns: t_ns,
            rate_hz: 8192.0,
            samples: vec![x.clone(), x.iter().map(|v| 2.0 * v).collect()],
            speed_rpm: 2000.0,
            keyphasor_ns: vec![],
        }
    }

    #[test]
    fn the_tap_sends_half_second_blocks_on_the_source_clock_and_restarts_after_a_gap() {
        let chans = [
            ChannelInfo {
                name: "x".into(),
                units: "m".into(),
                location: String::new(),
            },
            ChannelInfo {
                name: "y".into(),
                units: "m".into(),
                location: String::new(),
            },
        ];
        let mut tap = WaveformTap::new(&chans, 8192.0, 1000.0);
        assert_eq!(tap.out_hz(), 1024.0, "the nearest whole factor, 8");
        let (mut out, t0) = (Vec::new(), 1_000_000_000u64);
        let per = 1e9 / 8192.0;
        for k in 0..16 {
            tap.step(
                &frame(
                    t0 + (k as f64 * 1024.0 * per).round() as u64,
                    1024,
                    k * 1024,
                ),
                &mut out,
            );
        }
        // 2 s in: three blocks of 512 per channel (the fourth waits for the kernel's right side).
        assert_eq!(out.len(), 6);
        assert_eq!(out[0].topic, "/waveform/x");
        assert_eq!(out[1].topic, "/waveform/y");
        let times: Vec<u64> = out.iter().step_by(2).map(|r| r.time_ns).collect();
        assert_eq!(
            times,
            vec![t0, t0 + 500_000_000, t0 + 1_000_000_000],
            "each block at its first sample's time"
        );
        let s = |r: &Record| {
            r.value["samples"]
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_f64().unwrap())
                .collect::<Vec<_>>()
        };
        assert_eq!(s(&out[2]).len(), 512);
        // The decimated tone keeps its amplitude (y is twice x).
        let peak = s(&out[4]).iter().fold(0.0f64, |m, v| m.max(v.abs()));
        assert!((peak - 1.0).abs() < 0.01, "{peak}");
        assert!((s(&out[5])[100] - 2.0 * s(&out[4])[100]).abs() < 1e-6);
        // A gap: a new stream from the new frame's time.
        out.clear();
        let t1 = t0 + 60_000_000_000;
        for k in 0..8 {
            tap.step(
                &frame(
                    t1 + (k as f64 * 1024.0 * per).round() as u64,
                    1024,
                    k * 1024,
                ),
                &mut out,
            );
        }
        assert_eq!(out[0].time_ns, t1);
        assert_eq!(out.len(), 2, "one block per channel 1 s after the gap");
    }
}
