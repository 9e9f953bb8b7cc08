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
//! bit is an error naming the file, never a changed sample. A damaged chunk is skipped and
//! named, and reading goes on after it; a truncated file ends the reading with everything
//! before the cut delivered.

pub mod cdr;
pub mod index;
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
        Ok(SpeedSample {
            time_ns: r.u64("time_ns")?,
            speed_rpm: r.f64("speed_rpm")?,
            keyphasor_times_ns: r.u64_seq("keyphasor_times_ns")?,
        })
    }
}

/// Errors writing or reading recordings; each names the file and, where it applies, the topic
/// and the message time.
#[derive(Debug, thiserror::Error)]
pub enum RecordingError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: {source}")]
    Mcap {
        path: PathBuf,
        source: mcap::McapError,
    },
    #[error("{path}: topic {topic} at {time_ns} ns: {source}")]
    Decode {
        path: PathBuf,
        topic: String,
        time_ns: u64,
        source: CdrError,
    },
    #[error("{path}: topic {topic} has schema '{schema}' (encoding '{encoding}'), not a rotorwatch recording schema")]
    UnknownSchema {
        path: PathBuf,
        topic: String,
        schema: String,
        encoding: String,
    },
    /// Part of the file was skipped (a damaged chunk, say); reading goes on after it.
    #[error("{path}: byte {at_byte}: {what}")]
    Skipped {
        path: PathBuf,
        at_byte: u64,
        what: String,
    },
    /// A record inside an intact chunk that does not parse; reading goes on after it.
    #[error("{path}: {what}")]
    Malformed { path: PathBuf, what: String },
    /// Not an MCAP recording at all: empty, a directory, or another kind of file.
    #[error("{path}: {what}")]
    NotMcap { path: PathBuf, what: String },
}

impl RecordingError {
    /// Whether reading stops here (a truncated or unreadable file), or goes on with the next
    /// record (a skipped chunk, a message that does not decode, a channel of another schema).
    pub fn ends_reading(&self) -> bool {
        matches!(
            self,
            RecordingError::Io { .. }
                | RecordingError::Mcap { .. }
                | RecordingError::NotMcap { .. }
        )
    }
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

/// Unix time now, ns (MCAP publish times).
pub fn wall_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

/// Writes `path` atomically and durably, mode 0640: a synced temporary file beside it renamed
/// over it, then the directory synced, so a crash or power loss leaves the old file or the new
/// one, never a torn one.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    use std::io::Write;
    use std::os::unix::fs::OpenOptionsExt;
    let dir = path
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(".tmp");
    let tmp = dir.join(name);
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .create(true)
        .truncate(true)
        .mode(0o640)
        .open(&tmp)?;
    f.write_all(bytes)?;
    f.sync_all()?;
    std::fs::rename(&tmp, path)?;
    File::open(dir)?.sync_all()
}

/// A file a command writes where the user said (`-o`, `--csv`, `--npy`): never one of the
/// command's own inputs (the same file by device and inode, through links too), an existing
/// file only when the user says so (`--force`), and always whole: the data goes to a new
/// temporary file beside it ([`OutputFile::tmp`]), which [`OutputFile::commit`] renames over
/// it. Dropped uncommitted (an error on the way), the temporary file goes and the old file
/// stays as it was.
pub struct OutputFile {
    path: PathBuf,
    tmp: PathBuf,
    committed: bool,
}

impl OutputFile {
    /// Claims `path` for the command reading `inputs`; the error says why not.
    pub fn claim(path: &Path, inputs: &[&Path], force: bool) -> Result<Self, String> {
        use std::os::unix::fs::MetadataExt;
        if let Ok(m) = std::fs::metadata(path) {
            for i in inputs {
                if std::fs::metadata(i).is_ok_and(|n| n.dev() == m.dev() && n.ino() == m.ino()) {
                    return Err(format!(
                        "{}: is the input {} (the same file): write the output elsewhere",
                        path.display(),
                        i.display()
                    ));
                }
            }
            if !m.is_file() {
                return Err(format!("{}: exists and is not a file", path.display()));
            }
            if !force {
                return Err(format!(
                    "{}: exists; pass --force to replace it",
                    path.display()
                ));
            }
        }
        let dir = path
            .parent()
            .filter(|d| !d.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        let name = path.file_name().unwrap_or_default().to_string_lossy();
        let tmp = dir.join(format!(".{name}.{}.partial", std::process::id()));
        let _ = std::fs::remove_file(&tmp);
        Ok(Self {
            path: path.to_path_buf(),
            tmp,
            committed: false,
        })
    }

    /// Where to write the data.
    pub fn tmp(&self) -> &Path {
        &self.tmp
    }

    /// The file the user named.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The data written to [`OutputFile::tmp`] becomes the file: synced, renamed over it, the
    /// directory synced.
    pub fn commit(mut self) -> std::io::Result<()> {
        File::open(&self.tmp)?.sync_all()?;
        std::fs::rename(&self.tmp, &self.path)?;
        self.committed = true;
        let dir = self
            .path
            .parent()
            .filter(|d| !d.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        File::open(dir)?.sync_all()
    }
}

impl Drop for OutputFile {
    fn drop(&mut self) {
        if !self.committed {
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

/// Creates `path` for writing: a new file (never an existing one), mode 0640.
pub fn create_new(path: &Path) -> std::io::Result<File> {
    use std::os::unix::fs::OpenOptionsExt;
    std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(0o640)
        .open(path)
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
    /// Create `path` (replacing it: a file the user named), zstd-chunked at [`CHUNK_BYTES`].
    pub fn create(path: &Path) -> Result<Self, RecordingError> {
        let f = File::create(path).map_err(|source| RecordingError::Io {
            path: path.into(),
            source,
        })?;
        Self::from_file(path, f)
    }

    /// Create `path`, which must not exist (the daemon's own files), mode 0640.
    pub fn create_new(path: &Path) -> Result<Self, RecordingError> {
        let f = create_new(path).map_err(|source| RecordingError::Io {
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
            .chunk_size(Some(CHUNK_BYTES))
            .profile("ros2")
            .create(BufWriter::new(f))
            .map_err(me)?;
        let block_schema = w
            .add_schema(SAMPLE_BLOCK_NAME, "ros2msg", SAMPLE_BLOCK_SCHEMA.as_bytes())
            .map_err(me)?;
        let speed_schema = w
            .add_schema(SPEED_NAME, "ros2msg", SPEED_SCHEMA.as_bytes())
            .map_err(me)?;
        Ok(RawWriter {
            path: path.into(),
            w,
            block_schema,
            speed_schema,
        })
    }

    fn me(&self) -> impl Fn(mcap::McapError) -> RecordingError + '_ {
        |source| RecordingError::Mcap {
            path: self.path.clone(),
            source,
        }
    }

    /// A sample channel on `topic`; `metadata` describes the sensor (shown by MCAP tools).
    pub fn add_samples(
        &mut self,
        topic: &str,
        metadata: &BTreeMap<String, String>,
    ) -> Result<ChannelId, RecordingError> {
        let id = self
            .w
            .add_channel(self.block_schema, topic, "cdr", metadata)
            .map_err(|source| RecordingError::Mcap {
                path: self.path.clone(),
                source,
            })?;
        Ok(ChannelId(id))
    }

    /// A speed channel on `topic`.
    pub fn add_speed(&mut self, topic: &str) -> Result<ChannelId, RecordingError> {
        let id = self
            .w
            .add_channel(self.speed_schema, topic, "cdr", &BTreeMap::new())
            .map_err(|source| RecordingError::Mcap {
                path: self.path.clone(),
                source,
            })?;
        Ok(ChannelId(id))
    }

    fn write(
        &mut self,
        ch: ChannelId,
        time_ns: u64,
        sequence: u64,
        data: &[u8],
    ) -> Result<(), RecordingError> {
        // log_time is the data time; publish_time when it was written (wall clock).
        let header = mcap::records::MessageHeader {
            channel_id: ch.0,
            sequence: sequence as u32,
            log_time: time_ns,
            publish_time: wall_ns(),
        };
        self.w
            .write_to_known_channel(&header, data)
            .map_err(|source| RecordingError::Mcap {
                path: self.path.clone(),
                source,
            })
    }

    /// Write a block; its log time is the first sample's time.
    pub fn write_block(&mut self, ch: ChannelId, b: &SampleBlock) -> Result<(), RecordingError> {
        self.write(ch, b.first_sample_time_ns, b.sequence, &b.encode())
    }

    pub fn write_speed(
        &mut self,
        ch: ChannelId,
        sequence: u64,
        s: &SpeedSample,
    ) -> Result<(), RecordingError> {
        self.write(ch, s.time_ns, sequence, &s.encode())
    }

    /// Run metadata (config, versions, rig, sensor locations) as an MCAP metadata record.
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
        res.map_err(self.me())
    }

    /// Finish the file: last chunk, summary and footer. Always call it.
    pub fn finish(mut self) -> Result<(), RecordingError> {
        let res = self.w.finish();
        res.map(|_| ()).map_err(|source| RecordingError::Mcap {
            path: self.path.clone(),
            source,
        })
    }
}

/// One decoded message of a raw recording.
#[derive(Debug, Clone, PartialEq)]
pub enum RawMessage {
    Block { topic: String, block: SampleBlock },
    Speed { topic: String, speed: SpeedSample },
}

/// Messages of one channel that a skipped chunk held, from the message index after it.
#[derive(Debug, Clone, PartialEq)]
pub struct Lost {
    pub topic: String,
    pub messages: u64,
    pub first_ns: u64,
    pub last_ns: u64,
}

fn describe_lost(lost: &[Lost], declared: Option<(u64, u64)>) -> String {
    if lost.is_empty() {
        return match declared {
            Some((0, 0)) => " (no message index follows it, and it declares no messages)".into(),
            Some((a, b)) => format!(
                " (no message index follows it; it declares messages from {a} ns to {b} ns)"
            ),
            None => String::new(),
        };
    }
    let parts: Vec<String> = lost
        .iter()
        .map(|l| {
            format!(
                "{} {} message(s) {} ns to {} ns",
                l.topic, l.messages, l.first_ns, l.last_ns
            )
        })
        .collect();
    format!(" holding {}", parts.join(", "))
}

/// Streaming reader of a raw recording: messages in file order, memory bounded by a chunk.
///
/// The top-level framing is walked here, each record's declared length checked against the
/// bytes left in the file and [`MAX_RECORD_BYTES`] before anything is allocated. Each chunk is
/// decompressed and its CRC checked by the mcap crate's sans-io [`mcap::sans_io::LinearReader`]
/// before any of its messages is handed out. The record kinds a recording needs (schema,
/// channel, message, and the message index that says what a chunk held) are parsed here with
/// every length checked; every other record is skipped unparsed, so no length a damaged file
/// declares inside one is ever allocated (the fuzz harness found a metadata record whose
/// string declared 3.7 GB).
///
/// Recovery follows `mcap recover`: a chunk that fails its CRC or does not decompress is
/// skipped and reported ([`RecordingError::Skipped`], naming the byte, what failed and, from
/// the message index after it, each channel's messages and time range that were lost), and
/// reading goes on with the next record; a record whose declared length is impossible is
/// skipped by searching for the next chunk. Items that are errors for which
/// [`RecordingError::ends_reading`] is false are followed by more messages; a truncated file
/// or a read error ends the iteration.
pub struct RawReader {
    path: PathBuf,
    file: BufReader<File>,
    /// Bytes in the file when it was opened, and the offset of the next byte read.
    len: u64,
    pos: u64,
    /// CRC of the data section so far; `None` once damage made it meaningless.
    data_crc: Option<crc32fast::Hasher>,
    /// Schema id -> (name, encoding).
    schemas: BTreeMap<u16, (String, String)>,
    /// Channel id -> (topic, schema id, message encoding).
    channels: BTreeMap<u16, (String, u16, String)>,
    /// Channels whose messages cannot be read (unknown schema): reported once.
    unreadable: std::collections::BTreeSet<u16>,
    /// A skipped chunk whose message indexes are still being read.
    lost: Option<PendingSkip>,
    pending: std::collections::VecDeque<Result<RawMessage, RecordingError>>,
    started: bool,
    done: bool,
}

struct PendingSkip {
    at_byte: u64,
    what: String,
    declared: Option<(u64, u64)>,
    lost: Vec<Lost>,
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
        self.take(4)
            .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }
    fn u64(&mut self) -> Option<u64> {
        self.take(8)
            .map(|b| u64::from_le_bytes(b.try_into().expect("8 bytes")))
    }
    fn string(&mut self) -> Option<String> {
        let n = self.u32()? as usize;
        self.take(n)
            .map(|b| String::from_utf8_lossy(b).into_owned())
    }
}

const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";
const OP_HEADER: u8 = 0x01;
const OP_FOOTER: u8 = 0x02;
const OP_SCHEMA: u8 = 0x03;
const OP_CHANNEL: u8 = 0x04;
const OP_MESSAGE: u8 = 0x05;
const OP_CHUNK: u8 = 0x06;
const OP_MESSAGE_INDEX: u8 = 0x07;
const OP_DATA_END: u8 = 0x0F;
/// Opcodes MCAP defines run to 0x0F; 0x80 and up are private to an application.
const OP_LAST_DEFINED: u8 = 0x0F;
const OP_FIRST_PRIVATE: u8 = 0x80;

/// The chunk header fields that frame it: (start ns, end ns, uncompressed bytes), when the
/// record's bytes `body` (after opcode and length) are a plausible chunk of `len` bytes.
fn chunk_frame(body: &[u8], len: u64) -> Option<(u64, u64, u64)> {
    let mut f = Fields(body);
    let (start, end, usize_, _crc) = (f.u64()?, f.u64()?, f.u64()?, f.u32()?);
    let clen = f.u32()? as usize;
    let compression = f.take(clen)?;
    let csize = f.u64()?;
    let header = 8 + 8 + 8 + 4 + 4 + clen as u64 + 8;
    (matches!(compression, b"" | b"zstd" | b"lz4")
        && start <= end
        && usize_ <= MAX_RECORD_BYTES as u64
        && header.checked_add(csize) == Some(len))
    .then_some((start, end, usize_))
}

impl RawReader {
    pub fn open(path: &Path) -> Result<Self, RecordingError> {
        let io = |source| RecordingError::Io {
            path: path.into(),
            source,
        };
        let mut f = File::open(path).map_err(io)?;
        let meta = f.metadata().map_err(io)?;
        let len = meta.len();
        let not = |what: String| RecordingError::NotMcap {
            path: path.into(),
            what,
        };
        if meta.is_dir() {
            return Err(not("is a directory, not an MCAP recording".into()));
        }
        if meta.is_file() && len == 0 {
            return Err(not("empty file (0 bytes), not an MCAP recording".into()));
        }
        {
            use std::io::Read;
            let mut head = [0u8; 8];
            let n = (&mut f).take(8).read(&mut head).map_err(io)?;
            if n < 8 || &head != MAGIC {
                let seen: String = head[..n]
                    .iter()
                    .map(|&b| {
                        if b == b' ' || b.is_ascii_graphic() {
                            (b as char).to_string()
                        } else {
                            format!("\\x{b:02x}")
                        }
                    })
                    .collect();
                return Err(not(format!("not an MCAP file: it starts with \"{seen}\" ({n} byte(s) read), an MCAP file with \"\\x89MCAP0\\r\\n\"")));
            }
        }
        let mut r = RawReader {
            path: path.into(),
            file: BufReader::with_capacity(1 << 16, f),
            len,
            pos: 0,
            data_crc: None,
            schemas: BTreeMap::new(),
            channels: BTreeMap::new(),
            unreadable: Default::default(),
            lost: None,
            pending: Default::default(),
            started: false,
            done: false,
        };
        r.load_summary_channels()?;
        r.seek(0)?;
        Ok(r)
    }

    /// Schemas and channels from the summary section, when the file has an intact one: a
    /// damaged chunk that held a channel's definition then costs only its own messages.
    fn load_summary_channels(&mut self) -> Result<(), RecordingError> {
        use std::io::Read;
        const FOOTER: u64 = 9 + 8 + 8 + 4 + 8;
        if self.len < 8 + FOOTER {
            return Ok(());
        }
        self.seek(self.len - FOOTER)?;
        let mut foot = [0u8; FOOTER as usize];
        if self.file.read_exact(&mut foot).is_err() || foot[0] != OP_FOOTER || &foot[29..] != MAGIC
        {
            return Ok(());
        }
        let summary_start = u64::from_le_bytes(foot[9..17].try_into().expect("8 bytes"));
        let saved_crc = u32::from_le_bytes(foot[25..29].try_into().expect("4 bytes"));
        let end = self.len - FOOTER;
        if summary_start < 8
            || summary_start >= end
            || end - summary_start > MAX_RECORD_BYTES as u64
        {
            return Ok(());
        }
        self.seek(summary_start)?;
        let mut summary = vec![0u8; (end - summary_start) as usize];
        if self.file.read_exact(&mut summary).is_err() {
            return Ok(());
        }
        // The summary CRC covers the summary and the footer up to the CRC itself.
        let mut h = crc32fast::Hasher::new();
        h.update(&summary);
        h.update(&foot[..25]);
        if saved_crc != 0 && h.finalize() != saved_crc {
            return Ok(());
        }
        let mut f = Fields(&summary);
        while let (Some(op), Some(len)) = (f.take(1).map(|b| b[0]), f.u64()) {
            let Some(body) = usize::try_from(len).ok().and_then(|n| f.take(n)) else {
                break;
            };
            if op == OP_SCHEMA || op == OP_CHANNEL {
                let _ = parse_record(
                    &self.path,
                    op,
                    body,
                    &mut self.schemas,
                    &mut self.channels,
                    &mut self.unreadable,
                );
            }
        }
        Ok(())
    }

    fn fatal(&self, what: String) -> RecordingError {
        damaged(&self.path, what)
    }

    /// Fill `buf` from the file; Ok(false) at a clean end of file before the first byte.
    fn fill(&mut self, buf: &mut [u8]) -> Result<bool, RecordingError> {
        use std::io::Read;
        let mut got = 0;
        while got < buf.len() {
            match self.file.read(&mut buf[got..]) {
                Ok(0) if got == 0 => return Ok(false),
                Ok(0) => {
                    return Err(self.fatal(format!(
                    "the file ends at byte {} inside a record (truncated, or cut while being read)",
                    self.pos + got as u64
                )))
                }
                Ok(n) => got += n,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(source) => {
                    return Err(RecordingError::Io {
                        path: self.path.clone(),
                        source,
                    })
                }
            }
        }
        if let Some(h) = &mut self.data_crc {
            h.update(buf);
        }
        self.pos += buf.len() as u64;
        Ok(true)
    }

    fn seek(&mut self, to: u64) -> Result<(), RecordingError> {
        use std::io::Seek;
        self.file
            .seek(std::io::SeekFrom::Start(to))
            .map_err(|source| RecordingError::Io {
                path: self.path.clone(),
                source,
            })?;
        self.pos = to;
        Ok(())
    }

    /// The offset of the next plausible chunk record after `from`, if any; the file position
    /// is left there. Reads the rest of the file at most once, 1 MiB at a time.
    fn find_chunk(&mut self, from: u64) -> Result<Option<u64>, RecordingError> {
        use std::io::Read;
        // Opcode, length and a chunk header with a compression name of up to 8 bytes.
        const SIG: usize = 9 + 32 + 8 + 8;
        self.data_crc = None;
        self.seek(from)?;
        let mut buf: Vec<u8> = Vec::with_capacity((1 << 20) + SIG);
        let mut base = from;
        loop {
            let old = buf.len();
            buf.resize(old + (1 << 20), 0);
            let n = loop {
                match self.file.read(&mut buf[old..]) {
                    Ok(n) => break n,
                    Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                    Err(source) => {
                        return Err(RecordingError::Io {
                            path: self.path.clone(),
                            source,
                        })
                    }
                }
            };
            buf.truncate(old + n);
            let eof = n == 0;
            let scan_to = if eof {
                buf.len()
            } else {
                buf.len().saturating_sub(SIG)
            };
            for i in 0..scan_to {
                if buf[i] != OP_CHUNK || i + 9 > buf.len() {
                    continue;
                }
                let at = base + i as u64;
                let len = u64::from_le_bytes(buf[i + 1..i + 9].try_into().expect("8 bytes"));
                let fits = len <= MAX_RECORD_BYTES as u64 && at + 9 + len <= self.len;
                if fits && chunk_frame(&buf[i + 9..(i + SIG).min(buf.len())], len).is_some() {
                    self.seek(at)?;
                    return Ok(Some(at));
                }
            }
            if eof {
                return Ok(None);
            }
            buf.drain(..scan_to);
            base += scan_to as u64;
        }
    }

    /// Read the next top-level record into `pending` (or end the iteration).
    fn step(&mut self) -> Result<(), RecordingError> {
        if !self.started {
            self.started = true;
            let mut m = [0u8; 8];
            self.data_crc = Some(crc32fast::Hasher::new());
            if !self.fill(&mut m).is_ok_and(|some| some) || &m != MAGIC {
                return Err(
                    self.fatal("not an MCAP file: it does not start with the MCAP magic".into())
                );
            }
        }
        let at = self.pos;
        // The data section's CRC covers every byte before the data-end record.
        let crc_before = self.data_crc.clone();
        let mut head = [0u8; 9];
        if !self.fill(&mut head)? {
            return Err(self.fatal(format!("the file ends at byte {at} without its data-end record and footer (truncated, e.g. by a kill -9)")));
        }
        let op = head[0];
        let len = u64::from_le_bytes(head[1..].try_into().expect("8 bytes"));
        let left = self.len.saturating_sub(self.pos);
        if len > left || len > MAX_RECORD_BYTES as u64 {
            let why = if len > left {
                format!("declares {len} bytes where {left} remain")
            } else {
                format!("declares {len} bytes, over the {MAX_RECORD_BYTES}-byte limit")
            };
            self.flush_lost();
            return match self.find_chunk(at + 1)? {
                Some(next) => {
                    self.pending.push_back(Err(RecordingError::Skipped { path: self.path.clone(), at_byte: at, what: format!("a record (opcode 0x{op:02x}) {why}: {} bytes skipped to the next intact chunk", next - at) }));
                    Ok(())
                }
                None => Err(self.fatal(format!("a record at byte {at} (opcode 0x{op:02x}) {why}, and no intact chunk follows (truncated or damaged from there)"))),
            };
        }
        if op != OP_MESSAGE_INDEX {
            self.flush_lost();
        }
        if op == OP_DATA_END {
            self.data_crc = None;
            let crc = crc_before.map(|h| h.finalize());
            let mut body = vec![0u8; len as usize];
            self.fill(&mut body)?;
            let saved = Fields(&body).u32().unwrap_or(0);
            if let Some(computed) = crc.filter(|&c| saved != 0 && c != saved) {
                self.pending.push_back(Err(RecordingError::Skipped { path: self.path.clone(), at_byte: at, what: format!("the data section's CRC is {computed:08x}, the file says {saved:08x}: a record outside the chunks is damaged") }));
            }
            // The summary after it repeats what was read; nothing more is needed.
            self.done = true;
            return Ok(());
        }
        if op == OP_FOOTER {
            self.done = true;
            return Ok(());
        }
        let mut body = vec![0u8; len as usize];
        self.fill(&mut body)?;
        match op {
            OP_CHUNK => self.chunk(at, &body),
            OP_MESSAGE_INDEX => {
                if let Some(skip) = &mut self.lost {
                    let mut f = Fields(&body);
                    if let (Some(ch), Some(n)) = (f.u16(), f.u32()) {
                        let times: Vec<u64> = (0..n / 16)
                            .map_while(|_| f.u64().zip(f.u64()).map(|(t, _offset)| t))
                            .collect();
                        if let (Some(first), Some(last)) = (times.iter().min(), times.iter().max())
                        {
                            let topic = self
                                .channels
                                .get(&ch)
                                .map_or_else(|| format!("channel {ch}"), |c| c.0.clone());
                            skip.lost.push(Lost {
                                topic,
                                messages: times.len() as u64,
                                first_ns: *first,
                                last_ns: *last,
                            });
                        }
                    }
                }
            }
            OP_HEADER => {}
            OP_SCHEMA | OP_CHANNEL | OP_MESSAGE => {
                let r = parse_record(
                    &self.path,
                    op,
                    &body,
                    &mut self.schemas,
                    &mut self.channels,
                    &mut self.unreadable,
                );
                if let Some(r) = r {
                    self.pending.push_back(r);
                }
            }
            op if op > OP_LAST_DEFINED && op < OP_FIRST_PRIVATE => {
                // Not a record MCAP defines: a damaged opcode (perhaps a chunk's).
                self.data_crc = None;
                self.pending.push_back(Err(RecordingError::Skipped { path: self.path.clone(), at_byte: at, what: format!("a record with opcode 0x{op:02x}, which MCAP does not define: {} bytes skipped", 9 + len) }));
            }
            // Attachments, metadata, indexes, statistics, private records: not needed.
            _ => {}
        }
        Ok(())
    }

    /// Decode one chunk record's messages, or note it as skipped.
    fn chunk(&mut self, at: u64, body: &[u8]) {
        let declared = chunk_frame(body, body.len() as u64);
        let opts = read_options()
            .with_skip_start_magic(true)
            .with_skip_end_magic(true);
        let mut sub = mcap::sans_io::LinearReader::new_with_options(opts);
        let mut fed = false;
        let mut out = Vec::new();
        let failure = loop {
            match sub.next_event() {
                None => break None,
                Some(Err(e)) => break Some(e.to_string()),
                Some(Ok(mcap::sans_io::LinearReadEvent::ReadRequest(_))) if !fed => {
                    fed = true;
                    let n = 9 + body.len();
                    let buf = sub.insert(n);
                    buf[0] = OP_CHUNK;
                    buf[1..9].copy_from_slice(&(body.len() as u64).to_le_bytes());
                    buf[9..].copy_from_slice(body);
                    sub.notify_read(n);
                }
                Some(Ok(mcap::sans_io::LinearReadEvent::ReadRequest(_))) => sub.notify_read(0),
                Some(Ok(mcap::sans_io::LinearReadEvent::Record { opcode, data })) => {
                    if let Some(r) = parse_record(
                        &self.path,
                        opcode,
                        data,
                        &mut self.schemas,
                        &mut self.channels,
                        &mut self.unreadable,
                    ) {
                        out.push(r);
                    }
                }
            }
        };
        match failure {
            // Prevalidated: a chunk that fails hands out none of its messages.
            Some(what) if out.is_empty() => {
                self.data_crc = None;
                self.lost = Some(PendingSkip {
                    at_byte: at,
                    what: format!("a chunk fails ({what}): {} bytes skipped", 9 + body.len()),
                    declared: declared.map(|(a, b, _)| (a, b)),
                    lost: vec![],
                });
            }
            Some(what) => {
                self.pending.extend(out);
                self.pending.push_back(Err(RecordingError::Skipped {
                    path: self.path.clone(),
                    at_byte: at,
                    what: format!("the end of a chunk fails: {what}"),
                }));
            }
            None => self.pending.extend(out),
        }
    }

    fn flush_lost(&mut self) {
        if let Some(s) = self.lost.take() {
            let what = format!("{}{}", s.what, describe_lost(&s.lost, s.declared));
            self.pending.push_back(Err(RecordingError::Skipped {
                path: self.path.clone(),
                at_byte: s.at_byte,
                what,
            }));
        }
    }
}

/// Parse a schema, channel or message record; a message comes back decoded (or as the error
/// that names it).
fn parse_record(
    path: &Path,
    opcode: u8,
    data: &[u8],
    schemas: &mut BTreeMap<u16, (String, String)>,
    channels: &mut BTreeMap<u16, (String, u16, String)>,
    unreadable: &mut std::collections::BTreeSet<u16>,
) -> Option<Result<RawMessage, RecordingError>> {
    let mut f = Fields(data);
    let bad = |what: String| {
        Some(Err(RecordingError::Malformed {
            path: path.into(),
            what,
        }))
    };
    match opcode {
        OP_SCHEMA => match (f.u16(), f.string(), f.string()) {
            (Some(id), Some(name), Some(encoding)) => {
                schemas.insert(id, (name, encoding));
                None
            }
            _ => bad(format!(
                "a schema record of {} bytes is malformed",
                data.len()
            )),
        },
        OP_CHANNEL => match (f.u16(), f.u16(), f.string(), f.string()) {
            (Some(id), Some(schema), Some(topic), Some(enc)) => {
                channels.insert(id, (topic, schema, enc));
                None
            }
            _ => bad(format!(
                "a channel record of {} bytes is malformed",
                data.len()
            )),
        },
        OP_MESSAGE => {
            let (Some(ch), Some(_seq), Some(log_time), Some(_publish)) =
                (f.u16(), f.u32(), f.u64(), f.u64())
            else {
                return bad(format!(
                    "a message record of {} bytes is malformed",
                    data.len()
                ));
            };
            if unreadable.contains(&ch) {
                return None;
            }
            let Some((topic, schema_id, enc)) = channels.get(&ch) else {
                unreadable.insert(ch);
                return bad(format!("a message at {log_time} ns names channel {ch}, which no channel record defines (its messages are skipped)"));
            };
            let (schema, encoding) = schemas.get(schema_id).cloned().unwrap_or_default();
            let decode_err = |source| RecordingError::Decode {
                path: path.into(),
                topic: topic.clone(),
                time_ns: log_time,
                source,
            };
            Some(match (schema.as_str(), enc.as_str()) {
                (SAMPLE_BLOCK_NAME, "cdr") => SampleBlock::decode(f.0)
                    .map(|block| RawMessage::Block {
                        topic: topic.clone(),
                        block,
                    })
                    .map_err(decode_err),
                (SPEED_NAME, "cdr") => SpeedSample::decode(f.0)
                    .map(|speed| RawMessage::Speed {
                        topic: topic.clone(),
                        speed,
                    })
                    .map_err(decode_err),
                _ => {
                    unreadable.insert(ch);
                    Err(RecordingError::UnknownSchema {
                        path: path.into(),
                        topic: topic.clone(),
                        schema,
                        encoding,
                    })
                }
            })
        }
        _ => None,
    }
}

/// Every intact message of `path`, to `f`, in file order, and every problem met on the way
/// (skipped chunks, undecodable messages, and last the damage that ended the read, if any).
/// A file that yields no message at all and ends in damage is an error.
pub fn read_intact(
    path: &Path,
    mut f: impl FnMut(RawMessage),
) -> Result<Vec<RecordingError>, RecordingError> {
    let mut any = false;
    let mut problems = Vec::new();
    for m in RawReader::open(path)? {
        match m {
            Ok(m) => {
                any = true;
                f(m);
            }
            Err(e) if !e.ends_reading() => problems.push(e),
            Err(e) if any || !problems.is_empty() => {
                problems.push(e);
                break;
            }
            Err(e) => return Err(e),
        }
    }
    Ok(problems)
}

/// A record that does not parse: an error naming the file.
fn damaged(path: &Path, what: String) -> RecordingError {
    RecordingError::Mcap {
        path: path.into(),
        source: mcap::McapError::Io(std::io::Error::new(std::io::ErrorKind::InvalidData, what)),
    }
}

impl Iterator for RawReader {
    type Item = Result<RawMessage, RecordingError>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            if let Some(item) = self.pending.pop_front() {
                return Some(item);
            }
            if self.done {
                self.flush_lost();
                return self.pending.pop_front();
            }
            if let Err(e) = self.step() {
                self.done = true;
                self.flush_lost();
                self.pending.push_back(Err(e));
            }
        }
    }
}

#[cfg(test)]
mod tests;
