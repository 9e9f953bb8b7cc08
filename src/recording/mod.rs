//! Everything MCAP: the recording format for vibration runs, its writer and streaming reader.
//!
//! # Format (raw recordings)
//! One channel per sensor, message encoding `cdr`, schema `rotorwatch_msgs/msg/SampleBlock`
//! (encoding `ros2msg`, text in [`SAMPLE_BLOCK_SCHEMA`]): blocks of consecutive samples (about
//! 1024 = 125 ms at 8192 Hz) with the first sample's time, the rate, the sensor's name,
//! location and units, and a per-channel sequence number. The speed channel uses
//! `rotorwatch_msgs/msg/Speed` ([`SPEED_SCHEMA`]): rpm at a time, and keyphasor pulse times where
//! there are any. Every message decodes with a ROS 2 CDR decoder alone (Foxglove, Python's
//! mcap-ros2-support); run metadata goes into MCAP metadata records.
//!
//! Files are chunked with zstd, 1 MiB chunks: a writer killed mid-run loses at most the chunk in
//! progress (about 6-8 s of four 8192 Hz channels); every complete chunk reads back.
//!
//! Reading trusts nothing a file declares: [`RawReader`] streams from a plain file handle (no
//! memory map, so a file truncated while it is read is a read error, not a SIGBUS), refuses any
//! record or chunk whose declared length or decompressed size exceeds [`MAX_RECORD_BYTES`]
//! before allocating it, and verifies every chunk's CRC and the data section's CRC, so a flipped
//! bit is an error naming the file, never a changed sample. Reading stops at the first damage;
//! everything before it has been delivered.

pub mod cdr;
pub mod inspect;
pub mod results;

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufReader, BufWriter};
use std::path::{Path, PathBuf};

use cdr::{CdrError, CdrReader, CdrWriter};

/// Schema name of sample blocks.
pub const SAMPLE_BLOCK_NAME: &str = "rotorwatch_msgs/msg/SampleBlock";
/// ros2msg text of sample blocks.
pub const SAMPLE_BLOCK_SCHEMA: &str = "\
# Consecutive samples of one sensor.
uint64 sequence               # per channel, from 0, +1 per block
uint64 first_sample_time_ns   # time of samples[0], ns (Unix epoch, or run start for simulations)
float64 sample_rate_hz
string sensor                 # e.g. disk2_x
string location               # e.g. disk 2, horizontal
string units                  # e.g. m, m/s^2, g
float32[] samples
";
/// Schema name of speed messages.
pub const SPEED_NAME: &str = "rotorwatch_msgs/msg/Speed";
/// ros2msg text of speed messages.
pub const SPEED_SCHEMA: &str = "\
# Running speed at a time, with the keyphasor pulses since the previous message.
uint64 time_ns
float64 speed_rpm
uint64[] keyphasor_times_ns
";
/// Chunk size of written files, bytes.
pub const CHUNK_BYTES: u64 = 1 << 20;

/// A block of samples of one sensor.
#[derive(Debug, Clone, PartialEq)]
pub struct SampleBlock {
    pub sequence: u64,
    pub first_sample_time_ns: u64,
    pub sample_rate_hz: f64,
    pub sensor: String,
    pub location: String,
    pub units: String,
    pub samples: Vec<f32>,
}

impl SampleBlock {
    pub fn encode(&self) -> Vec<u8> {
        let mut w = CdrWriter::new();
        w.u64(self.sequence);
        w.u64(self.first_sample_time_ns);
        w.f64(self.sample_rate_hz);
        w.string(&self.sensor);
        w.string(&self.location);
        w.string(&self.units);
        w.f32_seq(&self.samples);
        w.finish()
    }

    pub fn decode(b: &[u8]) -> Result<Self, CdrError> {
        let mut r = CdrReader::new(b)?;
        Ok(SampleBlock {
            sequence: r.u64("sequence")?,
            first_sample_time_ns: r.u64("first_sample_time_ns")?,
            sample_rate_hz: r.f64("sample_rate_hz")?,
            sensor: r.string("sensor")?,
            location: r.string("location")?,
            units: r.string("units")?,
            samples: r.f32_seq("samples")?,
        })
    }
}

/// Running speed at a time.
#[derive(Debug, Clone, PartialEq)]
pub struct SpeedSample {
    pub time_ns: u64,
    pub speed_rpm: f64,
    pub keyphasor_times_ns: Vec<u64>,
}

impl SpeedSample {
    pub fn encode(&self) -> Vec<u8> {
        let mut w = CdrWriter::new();
        w.u64(self.time_ns);
        w.f64(self.speed_rpm);
        w.u64_seq(&self.keyphasor_times_ns);
        w.finish()
    }

    pub fn decode(b: &[u8]) -> Result<Self, CdrError> {
        let mut r = CdrReader::new(b)?;
        Ok(SpeedSample { time_ns: r.u64("time_ns")?, speed_rpm: r.f64("speed_rpm")?, keyphasor_times_ns: r.u64_seq("keyphasor_times_ns")? })
    }
}

/// Errors writing or reading recordings; each names the file and, where it applies, the topic
/// and the message time.
#[derive(Debug, thiserror::Error)]
pub enum RecordingError {
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{path}: {source}")]
    Mcap { path: PathBuf, source: mcap::McapError },
    #[error("{path}: topic {topic} at {time_ns} ns: {source}")]
    Decode { path: PathBuf, topic: String, time_ns: u64, source: CdrError },
    #[error("{path}: topic {topic} has schema '{schema}' (encoding '{encoding}'), not a rotorwatch recording schema")]
    UnknownSchema { path: PathBuf, topic: String, schema: String, encoding: String },
}

/// Largest record (or chunk, compressed or decompressed) a reader accepts: 64 MiB, 64 times
/// the chunks rotorwatch writes; a larger declared size is an error, not an allocation.
pub const MAX_RECORD_BYTES: usize = 64 << 20;

/// Reader options for every MCAP file rotorwatch reads: bounded records, and each chunk's CRC
/// checked before any of its messages is handed out (checked only at the chunk's end, the
/// messages of a damaged chunk would already have been delivered).
pub fn read_options() -> mcap::sans_io::LinearReaderOptions {
    mcap::sans_io::LinearReaderOptions::default()
        .with_record_length_limit(MAX_RECORD_BYTES)
        .with_validate_chunk_crcs(true)
        .with_prevalidate_chunk_crcs(true)
        .with_validate_data_section_crc(true)
}

/// Writer of raw recordings (one MCAP file).
pub struct RawWriter {
    path: PathBuf,
    w: mcap::Writer<BufWriter<File>>,
    block_schema: u16,
    speed_schema: u16,
}

/// A channel of a [`RawWriter`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ChannelId(u16);

impl RawWriter {
    /// Create `path` (replacing it), zstd-chunked at [`CHUNK_BYTES`].
    pub fn create(path: &Path) -> Result<Self, RecordingError> {
        let f = File::create(path).map_err(|source| RecordingError::Io { path: path.into(), source })?;
        let me = |source| RecordingError::Mcap { path: path.into(), source };
        let mut w = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .chunk_size(Some(CHUNK_BYTES))
            .profile("ros2")
            .create(BufWriter::new(f))
            .map_err(me)?;
        let block_schema = w.add_schema(SAMPLE_BLOCK_NAME, "ros2msg", SAMPLE_BLOCK_SCHEMA.as_bytes()).map_err(me)?;
        let speed_schema = w.add_schema(SPEED_NAME, "ros2msg", SPEED_SCHEMA.as_bytes()).map_err(me)?;
        Ok(RawWriter { path: path.into(), w, block_schema, speed_schema })
    }

    fn me(&self) -> impl Fn(mcap::McapError) -> RecordingError + '_ {
        |source| RecordingError::Mcap { path: self.path.clone(), source }
    }

    /// A sample channel on `topic`; `metadata` describes the sensor (shown by MCAP tools).
    pub fn add_samples(&mut self, topic: &str, metadata: &BTreeMap<String, String>) -> Result<ChannelId, RecordingError> {
        let id = self.w.add_channel(self.block_schema, topic, "cdr", metadata).map_err(|source| RecordingError::Mcap { path: self.path.clone(), source })?;
        Ok(ChannelId(id))
    }

    /// A speed channel on `topic`.
    pub fn add_speed(&mut self, topic: &str) -> Result<ChannelId, RecordingError> {
        let id = self.w.add_channel(self.speed_schema, topic, "cdr", &BTreeMap::new()).map_err(|source| RecordingError::Mcap { path: self.path.clone(), source })?;
        Ok(ChannelId(id))
    }

    fn write(&mut self, ch: ChannelId, time_ns: u64, sequence: u64, data: &[u8]) -> Result<(), RecordingError> {
        let header = mcap::records::MessageHeader { channel_id: ch.0, sequence: sequence as u32, log_time: time_ns, publish_time: time_ns };
        self.w.write_to_known_channel(&header, data).map_err(|source| RecordingError::Mcap { path: self.path.clone(), source })
    }

    /// Write a block; its log time is the first sample's time.
    pub fn write_block(&mut self, ch: ChannelId, b: &SampleBlock) -> Result<(), RecordingError> {
        self.write(ch, b.first_sample_time_ns, b.sequence, &b.encode())
    }

    pub fn write_speed(&mut self, ch: ChannelId, sequence: u64, s: &SpeedSample) -> Result<(), RecordingError> {
        self.write(ch, s.time_ns, sequence, &s.encode())
    }

    /// Run metadata (config, versions, rig, sensor locations) as an MCAP metadata record.
    pub fn write_metadata(&mut self, name: &str, entries: BTreeMap<String, String>) -> Result<(), RecordingError> {
        let m = mcap::records::Metadata { name: name.into(), metadata: entries };
        let res = self.w.write_metadata(&m);
        res.map_err(self.me())
    }

    /// Finish the file: last chunk, summary and footer. Always call it.
    pub fn finish(mut self) -> Result<(), RecordingError> {
        let res = self.w.finish();
        res.map(|_| ()).map_err(|source| RecordingError::Mcap { path: self.path.clone(), source })
    }
}

/// A raw recording split across files `raw-0000.mcap`, `raw-0001.mcap`, ... in a directory,
/// a new file begun when the current one passes `max_bytes` of samples or `max_s` of data
/// (raw data is about 450 MB an hour for four channels and barely compresses). Every file holds
/// all channels and reads on its own.
pub struct RotatingRawWriter {
    dir: PathBuf,
    max_bytes: u64,
    max_s: f64,
    index: usize,
    current: RawWriter,
    file_bytes: u64,
    file_start_ns: Option<u64>,
    specs: Vec<(String, BTreeMap<String, String>, bool)>,
    ids: Vec<ChannelId>,
    files: Vec<PathBuf>,
}

impl RotatingRawWriter {
    pub fn create(dir: &Path, max_bytes: u64, max_s: f64) -> Result<Self, RecordingError> {
        std::fs::create_dir_all(dir).map_err(|source| RecordingError::Io { path: dir.into(), source })?;
        let first = dir.join("raw-0000.mcap");
        Ok(RotatingRawWriter { dir: dir.into(), max_bytes, max_s, index: 0, current: RawWriter::create(&first)?, file_bytes: 0, file_start_ns: None, specs: vec![], ids: vec![], files: vec![first] })
    }

    fn add(&mut self, topic: &str, meta: &BTreeMap<String, String>, speed: bool) -> Result<ChannelId, RecordingError> {
        let id = if speed { self.current.add_speed(topic)? } else { self.current.add_samples(topic, meta)? };
        self.specs.push((topic.into(), meta.clone(), speed));
        self.ids.push(id);
        Ok(ChannelId(self.ids.len() as u16 - 1))
    }

    /// A sample channel; the id is stable across files.
    pub fn add_samples(&mut self, topic: &str, meta: &BTreeMap<String, String>) -> Result<ChannelId, RecordingError> {
        self.add(topic, meta, false)
    }

    pub fn add_speed(&mut self, topic: &str) -> Result<ChannelId, RecordingError> {
        self.add(topic, &BTreeMap::new(), true)
    }

    fn rotate_if_due(&mut self, time_ns: u64) -> Result<(), RecordingError> {
        let start = *self.file_start_ns.get_or_insert(time_ns);
        if self.file_bytes < self.max_bytes && (time_ns.saturating_sub(start) as f64) * 1e-9 < self.max_s {
            return Ok(());
        }
        self.index += 1;
        let path = self.dir.join(format!("raw-{:04}.mcap", self.index));
        let old = std::mem::replace(&mut self.current, RawWriter::create(&path)?);
        old.finish()?;
        self.files.push(path);
        self.ids.clear();
        for (topic, meta, speed) in &self.specs {
            let id = if *speed { self.current.add_speed(topic)? } else { self.current.add_samples(topic, meta)? };
            self.ids.push(id);
        }
        self.file_bytes = 0;
        self.file_start_ns = Some(time_ns);
        Ok(())
    }

    pub fn write_block(&mut self, ch: ChannelId, b: &SampleBlock) -> Result<(), RecordingError> {
        self.rotate_if_due(b.first_sample_time_ns)?;
        self.file_bytes += 4 * b.samples.len() as u64;
        self.current.write_block(self.ids[ch.0 as usize], b)
    }

    pub fn write_speed(&mut self, ch: ChannelId, sequence: u64, s: &SpeedSample) -> Result<(), RecordingError> {
        self.rotate_if_due(s.time_ns)?;
        self.current.write_speed(self.ids[ch.0 as usize], sequence, s)
    }

    /// Finish the last file; returns every file written, in order.
    pub fn finish(self) -> Result<Vec<PathBuf>, RecordingError> {
        self.current.finish()?;
        Ok(self.files)
    }
}

/// One decoded message of a raw recording.
#[derive(Debug, Clone, PartialEq)]
pub enum RawMessage {
    Block { topic: String, block: SampleBlock },
    Speed { topic: String, speed: SpeedSample },
}

/// Streaming reader of a raw recording: messages in file order, memory bounded by a chunk. A
/// truncated or damaged file yields every intact chunk's messages, then an error.
///
/// The MCAP framing (records, chunks, decompression, CRCs) is the mcap crate's sans-io
/// [`mcap::sans_io::LinearReader`] with [`read_options`]; the three record kinds a recording
/// needs (schema, channel, message) are parsed here with every length checked against the
/// record, and every other record is skipped unparsed, so no length field a damaged file
/// declares inside a record is ever allocated (the fuzz harness found a metadata record whose
/// string declared 3.7 GB).
pub struct RawReader {
    path: PathBuf,
    file: BufReader<File>,
    reader: mcap::sans_io::LinearReader,
    /// Schema id -> (name, encoding).
    schemas: BTreeMap<u16, (String, String)>,
    /// Channel id -> (topic, schema id, message encoding).
    channels: BTreeMap<u16, (String, u16, String)>,
    done: bool,
}

/// A little-endian cursor over one record's bytes; every read is checked against its end.
struct Fields<'a>(&'a [u8]);

impl<'a> Fields<'a> {
    fn take(&mut self, n: usize) -> Option<&'a [u8]> {
        (n <= self.0.len()).then(|| {
            let (a, b) = self.0.split_at(n);
            self.0 = b;
            a
        })
    }
    fn u16(&mut self) -> Option<u16> {
        self.take(2).map(|b| u16::from_le_bytes([b[0], b[1]]))
    }
    fn u32(&mut self) -> Option<u32> {
        self.take(4).map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }
    fn u64(&mut self) -> Option<u64> {
        self.take(8).map(|b| u64::from_le_bytes(b.try_into().expect("8 bytes")))
    }
    fn string(&mut self) -> Option<String> {
        let n = self.u32()? as usize;
        self.take(n).map(|b| String::from_utf8_lossy(b).into_owned())
    }
}

const OP_SCHEMA: u8 = 0x03;
const OP_CHANNEL: u8 = 0x04;
const OP_MESSAGE: u8 = 0x05;

impl RawReader {
    pub fn open(path: &Path) -> Result<Self, RecordingError> {
        let f = File::open(path).map_err(|source| RecordingError::Io { path: path.into(), source })?;
        Ok(RawReader { path: path.into(), file: BufReader::new(f), reader: mcap::sans_io::LinearReader::new_with_options(read_options()), schemas: BTreeMap::new(), channels: BTreeMap::new(), done: false })
    }
}

/// Every intact message of `path`, to `f`, in file order. A file damaged or truncated after its
/// first message gives what came before the damage and `Ok(Some(the damage))`; one that yields
/// nothing readable is an error.
pub fn read_intact(path: &Path, mut f: impl FnMut(RawMessage)) -> Result<Option<RecordingError>, RecordingError> {
    let mut any = false;
    for m in RawReader::open(path)? {
        match m {
            Ok(m) => {
                any = true;
                f(m);
            }
            Err(e) if any => return Ok(Some(e)),
            Err(e) => return Err(e),
        }
    }
    Ok(None)
}

/// A record that does not parse: an error naming the file.
fn damaged(path: &Path, what: String) -> RecordingError {
    RecordingError::Mcap { path: path.into(), source: mcap::McapError::Io(std::io::Error::new(std::io::ErrorKind::InvalidData, what)) }
}

impl Iterator for RawReader {
    type Item = Result<RawMessage, RecordingError>;

    fn next(&mut self) -> Option<Self::Item> {
        use std::io::Read;
        if self.done {
            return None;
        }
        let item = loop {
            let (opcode, data) = match self.reader.next_event() {
                None => {
                    self.done = true;
                    return None;
                }
                Some(Err(source)) => break Err(RecordingError::Mcap { path: self.path.clone(), source }),
                Some(Ok(mcap::sans_io::LinearReadEvent::ReadRequest(need))) => {
                    let read = loop {
                        match self.file.read(self.reader.insert(need)) {
                            Ok(n) => break Ok(n),
                            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                            Err(source) => break Err(source),
                        }
                    };
                    match read {
                        Ok(n) => self.reader.notify_read(n),
                        Err(source) => break Err(RecordingError::Io { path: self.path.clone(), source }),
                    }
                    continue;
                }
                Some(Ok(mcap::sans_io::LinearReadEvent::Record { opcode, data })) => (opcode, data),
            };
            let mut f = Fields(data);
            match opcode {
                OP_SCHEMA => match (f.u16(), f.string(), f.string()) {
                    (Some(id), Some(name), Some(encoding)) => {
                        self.schemas.insert(id, (name, encoding));
                    }
                    _ => break Err(damaged(&self.path, format!("a schema record of {} bytes is malformed", data.len()))),
                },
                OP_CHANNEL => match (f.u16(), f.u16(), f.string(), f.string()) {
                    (Some(id), Some(schema), Some(topic), Some(enc)) => {
                        self.channels.insert(id, (topic, schema, enc));
                    }
                    _ => break Err(damaged(&self.path, format!("a channel record of {} bytes is malformed", data.len()))),
                },
                OP_MESSAGE => {
                    let (Some(ch), Some(_seq), Some(log_time), Some(_publish)) = (f.u16(), f.u32(), f.u64(), f.u64()) else {
                        break Err(damaged(&self.path, format!("a message record of {} bytes is malformed", data.len())));
                    };
                    let Some((topic, schema_id, enc)) = self.channels.get(&ch) else {
                        break Err(damaged(&self.path, format!("a message at {log_time} ns names channel {ch}, which no channel record defines")));
                    };
                    let (schema, encoding) = self.schemas.get(schema_id).cloned().unwrap_or_default();
                    let topic = topic.clone();
                    let decode_err = |source| RecordingError::Decode { path: self.path.clone(), topic: topic.clone(), time_ns: log_time, source };
                    break match (schema.as_str(), enc.as_str()) {
                        (SAMPLE_BLOCK_NAME, "cdr") => SampleBlock::decode(f.0).map(|block| RawMessage::Block { topic: topic.clone(), block }).map_err(decode_err),
                        (SPEED_NAME, "cdr") => SpeedSample::decode(f.0).map(|speed| RawMessage::Speed { topic: topic.clone(), speed }).map_err(decode_err),
                        _ => Err(RecordingError::UnknownSchema { path: self.path.clone(), topic, schema, encoding }),
                    };
                }
                // Header, metadata, attachments, indexes, statistics: not needed, not parsed.
                _ => {}
            }
        };
        if item.is_err() {
            self.done = true;
        }
        Some(item)
    }
}

#[cfg(test)]
mod tests;
