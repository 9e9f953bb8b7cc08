//! The results file of a run (`results.mcap`): alerts, per-window orders, spectra, scalograms
//! and run metadata. Small and quick to query, apart from the raw samples.
//!
//! Every channel is JSON with a JSON Schema (`jsonschema`), which Foxglove shows natively:
//! - JSON topics whose schema the caller registers (the pipeline's `/alerts`, `/tracker/*`,
//!   `/windows`, `/counters`, `/source`), and `foxglove.Log` lines (`/alerts/log`, for the Log
//!   panel);
//! - `/orders/<channel>` (`rotorwatch.Orders`): 1X..4X from the raw FFT and from CEEMDAN-CWT,
//!   the chosen IMFs, and baseline and ratio when a tracker provides them;
//! - `/spectrum/<channel>` (`rotorwatch.Spectrum`): the time-averaged CWT magnitude of a window
//!   with its frequency axis (Foxglove's Plot panel plots the arrays by index);
//! - `/scalogram/<channel>` (`foxglove.RawImage`, `mono16`, little-endian): the window's
//!   scalogram, rows from the highest frequency down, on a fixed full scale (the daemon fixes it
//!   per channel and run, so a growing 2X draws brighter from window to window);
//! - run metadata (config, versions, rig, sensors) as MCAP metadata records.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use serde_json::json;

use super::RecordingError;
use crate::dsp::orders::OrderReading;

/// Results chunks are small: 256 KiB keeps the loss on a kill to a few seconds of results.
const RESULTS_CHUNK_BYTES: u64 = 256 << 10;

fn order_json(o: &OrderReading) -> serde_json::Value {
    json!({"order": o.order, "freq_hz": o.freq_hz, "amplitude": o.amplitude, "phase_deg": o.phase_deg, "coherence": o.coherence})
}

/// The schemas every results file carries (orders, spectra, foxglove.Log, foxglove.RawImage).
pub fn builtin_schemas() -> [(&'static str, serde_json::Value); 4] {
    [
        ("rotorwatch.Orders", schema_orders()),
        ("rotorwatch.Spectrum", schema_spectrum()),
        ("foxglove.Log", schema_log()),
        ("foxglove.RawImage", schema_raw_image()),
    ]
}

fn schema_orders() -> serde_json::Value {
    let order = json!({"type": "object", "properties": {"order": {"type": "integer"}, "freq_hz": {"type": "number"}, "amplitude": {"type": "number"}, "phase_deg": {"type": "number"}, "coherence": {"type": "number"}}});
    json!({"type": "object", "title": "rotorwatch.Orders", "properties": {
        "time_ns": {"type": "integer"}, "window_start_s": {"type": "number"}, "speed_rpm": {"type": "number"},
        "fft": {"type": "array", "items": order}, "cwt": {"type": "array", "items": order},
        "chosen_imfs": {"type": "array", "items": {"type": "integer"}},
        "baseline_2x": {"type": ["number", "null"]}, "ratio": {"type": ["number", "null"]}}})
}

fn schema_spectrum() -> serde_json::Value {
    let arr = json!({"type": "array", "items": {"type": "number"}});
    json!({"type": "object", "title": "rotorwatch.Spectrum", "properties": {"time_ns": {"type": "integer"}, "freqs_hz": arr, "cwt_raw": arr, "cwt_rotor_band": arr}})
}

fn schema_time() -> serde_json::Value {
    json!({"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}})
}

fn schema_log() -> serde_json::Value {
    json!({"type": "object", "title": "foxglove.Log", "properties": {"timestamp": schema_time(), "level": {"type": "integer"},
        "message": {"type": "string"}, "name": {"type": "string"}, "file": {"type": "string"}, "line": {"type": "integer"}}})
}

fn schema_raw_image() -> serde_json::Value {
    json!({"type": "object", "title": "foxglove.RawImage", "properties": {"timestamp": schema_time(), "frame_id": {"type": "string"},
        "width": {"type": "integer"}, "height": {"type": "integer"}, "encoding": {"type": "string"}, "step": {"type": "integer"},
        "data": {"type": "string", "contentEncoding": "base64"}}})
}

fn stamp(ns: u64) -> serde_json::Value {
    json!({"sec": ns / 1_000_000_000, "nsec": ns % 1_000_000_000})
}

/// Standard base64 (RFC 4648) of `b`, for JSON byte fields.
pub fn base64(b: &[u8]) -> String {
    const T: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut s = String::with_capacity(b.len().div_ceil(3) * 4);
    for c in b.chunks(3) {
        let v = (c[0] as u32) << 16
            | (*c.get(1).unwrap_or(&0) as u32) << 8
            | *c.get(2).unwrap_or(&0) as u32;
        for (k, shift) in [18, 12, 6, 0].iter().enumerate() {
            s.push(if k <= c.len() {
                T[(v >> shift) as usize & 63] as char
            } else {
                '='
            });
        }
    }
    s
}

/// One message of a results file, built before it is written (so it can wait in memory while
/// the disk is full): the schema it was registered under, topic, data time (MCAP log time) and
/// the JSON.
#[derive(Debug, Clone, PartialEq)]
pub struct Record {
    pub schema: &'static str,
    pub topic: String,
    pub time_ns: u64,
    pub value: serde_json::Value,
}

impl Record {
    pub fn json(schema: &'static str, topic: &str, time_ns: u64, value: serde_json::Value) -> Self {
        Self {
            schema,
            topic: topic.into(),
            time_ns,
            value,
        }
    }

    /// A `foxglove.Log` line on `topic` (levels: 2 info, 3 warning, 4 error).
    pub fn log(
        topic: &str,
        time_ns: u64,
        level: u8,
        message: &str,
        name: &str,
        file: &str,
    ) -> Self {
        Self::json(
            "foxglove.Log",
            topic,
            time_ns,
            json!({"timestamp": stamp(time_ns), "level": level, "message": message, "name": name, "file": file, "line": 0}),
        )
    }

    /// One window's orders on `/orders/<channel>`.
    #[allow(clippy::too_many_arguments)]
    pub fn orders(
        channel: &str,
        time_ns: u64,
        window_start_s: f64,
        speed_rpm: f64,
        fft: &[OrderReading],
        cwt: &[OrderReading],
        chosen_imfs: &[usize],
        baseline_2x: Option<f64>,
        ratio: Option<f64>,
    ) -> Self {
        let v = json!({"time_ns": time_ns, "window_start_s": window_start_s, "speed_rpm": speed_rpm,
            "fft": fft.iter().map(order_json).collect::<Vec<_>>(), "cwt": cwt.iter().map(order_json).collect::<Vec<_>>(),
            "chosen_imfs": chosen_imfs, "baseline_2x": baseline_2x, "ratio": ratio});
        Self::json(
            "rotorwatch.Orders",
            &format!("/orders/{channel}"),
            time_ns,
            v,
        )
    }

    /// A window's time-averaged CWT spectra on `/spectrum/<channel>`.
    pub fn spectrum(
        channel: &str,
        time_ns: u64,
        freqs_hz: &[f64],
        cwt_raw: &[f64],
        cwt_band: &[f64],
    ) -> Self {
        Self::json(
            "rotorwatch.Spectrum",
            &format!("/spectrum/{channel}"),
            time_ns,
            json!({"time_ns": time_ns, "freqs_hz": freqs_hz, "cwt_raw": cwt_raw, "cwt_rotor_band": cwt_band}),
        )
    }

    /// A scalogram as a mono16 image on `/scalogram/<channel>`: `values` row-major
    /// `[rows, cols]` with rows ascending in frequency, `full_scale` (same units) at 65535 and
    /// clipped above; drawn highest frequency on top.
    pub fn scalogram(
        channel: &str,
        time_ns: u64,
        values: &[f32],
        rows: usize,
        cols: usize,
        full_scale: f32,
    ) -> Self {
        let full = full_scale.max(f32::MIN_POSITIVE);
        let mut px = Vec::with_capacity(2 * rows * cols);
        for r in (0..rows).rev() {
            for v in &values[r * cols..(r + 1) * cols] {
                px.extend(((65535.0 * v / full).round().clamp(0.0, 65535.0) as u16).to_le_bytes());
            }
        }
        let v = json!({"timestamp": stamp(time_ns), "frame_id": channel, "width": cols, "height": rows, "encoding": "mono16", "step": 2 * cols, "data": base64(&px)});
        Self::json(
            "foxglove.RawImage",
            &format!("/scalogram/{channel}"),
            time_ns,
            v,
        )
    }
}

/// Writer of a run's results file.
pub struct ResultsWriter {
    path: PathBuf,
    w: mcap::Writer<BufWriter<File>>,
    schemas: BTreeMap<&'static str, u16>,
    channels: BTreeMap<String, u16>,
    seq: BTreeMap<u16, u32>,
}

impl ResultsWriter {
    /// Create `path`, replacing it (a file the user named).
    pub fn create(path: &Path) -> Result<Self, RecordingError> {
        let f = File::create(path).map_err(|source| RecordingError::Io {
            path: path.into(),
            source,
        })?;
        Self::from_file(path, f)
    }

    /// Create `path`, which must not exist (the daemon's own files), mode 0640.
    pub fn create_new(path: &Path) -> Result<Self, RecordingError> {
        let f = super::create_new(path).map_err(|source| RecordingError::Io {
            path: path.into(),
            source,
        })?;
        Self::from_file(path, f)
    }

    fn from_file(path: &Path, f: File) -> Result<Self, RecordingError> {
        let me = |source| RecordingError::Mcap {
            path: path.into(),
            source,
        };
        let mut w = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .chunk_size(Some(RESULTS_CHUNK_BYTES))
            .create(BufWriter::new(f))
            .map_err(me)?;
        let mut schemas = BTreeMap::new();
        for (name, s) in builtin_schemas() {
            let id = w
                .add_schema(name, "jsonschema", s.to_string().as_bytes())
                .map_err(me)?;
            schemas.insert(name, id);
        }
        Ok(ResultsWriter {
            path: path.into(),
            w,
            schemas,
            channels: BTreeMap::new(),
            seq: BTreeMap::new(),
        })
    }

    fn send(
        &mut self,
        schema: &'static str,
        topic: &str,
        time_ns: u64,
        v: &serde_json::Value,
    ) -> Result<(), RecordingError> {
        let me = |source| RecordingError::Mcap {
            path: self.path.clone(),
            source,
        };
        let id = match self.channels.get(topic) {
            Some(&id) => id,
            None => {
                let id = self
                    .w
                    .add_channel(self.schemas[schema], topic, "json", &BTreeMap::new())
                    .map_err(|source| RecordingError::Mcap {
                        path: self.path.clone(),
                        source,
                    })?;
                self.channels.insert(topic.to_string(), id);
                id
            }
        };
        let seq = self.seq.entry(id).or_insert(0);
        *seq += 1;
        // log_time is the data time; publish_time when it was written (wall clock).
        let header = mcap::records::MessageHeader {
            channel_id: id,
            sequence: *seq,
            log_time: time_ns,
            publish_time: super::wall_ns(),
        };
        let res = self
            .w
            .write_to_known_channel(&header, v.to_string().as_bytes());
        res.map_err(me)
    }

    /// Registers a JSON Schema under `name` (its `title`) for [`ResultsWriter::write_json`].
    pub fn add_schema(
        &mut self,
        name: &'static str,
        schema: &serde_json::Value,
    ) -> Result<(), RecordingError> {
        let id = self
            .w
            .add_schema(name, "jsonschema", schema.to_string().as_bytes());
        let id = id.map_err(|source| RecordingError::Mcap {
            path: self.path.clone(),
            source,
        })?;
        self.schemas.insert(name, id);
        Ok(())
    }

    /// A JSON message on `topic` with the schema registered as `schema`.
    ///
    /// # Panics
    /// If `schema` was never registered (a programming error).
    pub fn write_json(
        &mut self,
        schema: &'static str,
        topic: &str,
        time_ns: u64,
        v: &serde_json::Value,
    ) -> Result<(), RecordingError> {
        self.send(schema, topic, time_ns, v)
    }

    pub fn write(&mut self, r: &Record) -> Result<(), RecordingError> {
        self.send(r.schema, &r.topic, r.time_ns, &r.value)
    }

    pub fn write_log(
        &mut self,
        topic: &str,
        time_ns: u64,
        level: u8,
        message: &str,
        name: &str,
        file: &str,
    ) -> Result<(), RecordingError> {
        self.write(&Record::log(topic, time_ns, level, message, name, file))
    }

    #[allow(clippy::too_many_arguments)]
    pub fn write_orders(
        &mut self,
        channel: &str,
        time_ns: u64,
        window_start_s: f64,
        speed_rpm: f64,
        fft: &[OrderReading],
        cwt: &[OrderReading],
        chosen_imfs: &[usize],
        baseline_2x: Option<f64>,
        ratio: Option<f64>,
    ) -> Result<(), RecordingError> {
        self.write(&Record::orders(
            channel,
            time_ns,
            window_start_s,
            speed_rpm,
            fft,
            cwt,
            chosen_imfs,
            baseline_2x,
            ratio,
        ))
    }

    pub fn write_spectrum(
        &mut self,
        channel: &str,
        time_ns: u64,
        freqs_hz: &[f64],
        cwt_raw: &[f64],
        cwt_band: &[f64],
    ) -> Result<(), RecordingError> {
        self.write(&Record::spectrum(
            channel, time_ns, freqs_hz, cwt_raw, cwt_band,
        ))
    }

    pub fn write_scalogram(
        &mut self,
        channel: &str,
        time_ns: u64,
        values: &[f32],
        rows: usize,
        cols: usize,
        full_scale: f32,
    ) -> Result<(), RecordingError> {
        self.write(&Record::scalogram(
            channel, time_ns, values, rows, cols, full_scale,
        ))
    }

    /// Run metadata (config, versions, rig, sensor locations).
    pub fn write_metadata(
        &mut self,
        name: &str,
        entries: BTreeMap<String, String>,
    ) -> Result<(), RecordingError> {
        let m = mcap::records::Metadata {
            name: name.into(),
            metadata: entries,
        };
        let res = self.w.write_metadata(&m);
        res.map_err(|source| RecordingError::Mcap {
            path: self.path.clone(),
            source,
        })
    }

    pub fn finish(mut self) -> Result<(), RecordingError> {
        let res = self.w.finish();
        res.map(|_| ()).map_err(|source| RecordingError::Mcap {
            path: self.path.clone(),
            source,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn base64_matches_rfc4648() {
        assert_eq!(base64(b""), "");
        assert_eq!(base64(b"f"), "Zg==");
        assert_eq!(base64(b"fo"), "Zm8=");
        assert_eq!(base64(b"foo"), "Zm9v");
        assert_eq!(base64(b"foobar"), "Zm9vYmFy");
    }

    #[test]
    fn results_read_back_as_json_with_their_schemas() {
        let p = std::env::temp_dir().join(format!("rw-results-{}.mcap", std::process::id()));
        let mut w = ResultsWriter::create(&p).unwrap();
        w.write_metadata("run", BTreeMap::from([("rig".into(), "rig1".into())]))
            .unwrap();
        let o = OrderReading {
            order: 2,
            freq_hz: 66.6,
            amplitude: 0.3,
            phase_deg: 10.0,
            coherence: 1.0,
        };
        w.write_orders(
            "disk2_x",
            5,
            0.0,
            1998.0,
            &[o],
            &[o],
            &[4, 5],
            Some(0.25),
            Some(1.2),
        )
        .unwrap();
        w.write_spectrum("disk2_x", 5, &[10.0, 20.0], &[0.1, 0.2], &[0.0, 0.2])
            .unwrap();
        w.write_scalogram("disk2_x", 5, &[0.0, 2.0, 0.5, 0.25], 2, 2, 1.0)
            .unwrap();
        w.add_schema(
            "rotorwatch.Test",
            &json!({"type": "object", "title": "rotorwatch.Test"}),
        )
        .unwrap();
        w.write_json("rotorwatch.Test", "/alerts", 9, &json!({"amp_2x": 0.5}))
            .unwrap();
        w.write_log(
            "/alerts/log",
            9,
            3,
            "2X vector left its acceptance region",
            "rotorwatch/rig1",
            "disk2_x",
        )
        .unwrap();
        w.finish().unwrap();
        let f = std::io::BufReader::new(File::open(&p).unwrap());
        let mut seen = BTreeMap::new();
        for m in mcap::io::MessageReader::new(f) {
            let m = m.unwrap();
            let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
            let schema = m.channel.schema.as_ref().unwrap();
            assert_eq!(schema.encoding, "jsonschema");
            seen.insert(m.channel.topic.clone(), (schema.name.clone(), v));
        }
        assert_eq!(seen["/alerts"].1["amp_2x"], 0.5);
        assert_eq!(seen["/alerts/log"].0, "foxglove.Log");
        assert_eq!(seen["/alerts/log"].1["level"], 3);
        assert_eq!(seen["/orders/disk2_x"].1["cwt"][0]["amplitude"], 0.3);
        assert_eq!(seen["/spectrum/disk2_x"].1["freqs_hz"][1], 20.0);
        let img = &seen["/scalogram/disk2_x"].1;
        assert_eq!(
            (
                img["width"].as_u64(),
                img["height"].as_u64(),
                img["encoding"].as_str(),
                img["step"].as_u64()
            ),
            (Some(2), Some(2), Some("mono16"), Some(4))
        );
        // Highest frequency row first: [0.5, 0.25] then [0.0, 2.0] on a full scale of 1 (2.0
        // clips), little-endian.
        let px: Vec<u8> = [32768u16, 16384, 0, 65535]
            .iter()
            .flat_map(|v| v.to_le_bytes())
            .collect();
        assert_eq!(img["data"], base64(&px));
        std::fs::remove_file(&p).ok();
    }
}
