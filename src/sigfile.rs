//! Plain signal files: raw little-endian f32 (`.f32`, `.f32le`), one-column CSV and WAV in;
//! NumPy `.npy` arrays in and out. Every error names the file and what is wrong with it.

use std::io::{BufReader, Read, Write};
use std::path::{Path, PathBuf};

/// Errors reading or writing signal files.
#[derive(Debug, thiserror::Error)]
pub enum SigFileError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: file is empty")]
    Empty { path: PathBuf },
    #[error("{path}: {what}")]
    Format { path: PathBuf, what: String },
    #[error("{path}: unknown signal format '{ext}' (use .f32, .f32le, .csv or .wav)")]
    UnknownFormat { path: PathBuf, ext: String },
}

fn io_err(path: &Path) -> impl Fn(std::io::Error) -> SigFileError + '_ {
    move |source| SigFileError::Io {
        path: path.to_path_buf(),
        source,
    }
}

fn format_err(path: &Path, what: impl Into<String>) -> SigFileError {
    SigFileError::Format {
        path: path.to_path_buf(),
        what: what.into(),
    }
}

/// Largest input file read, bytes (an hour of four 8192 Hz channels as CSV text is about 1.5 GB).
pub const MAX_INPUT_BYTES: u64 = 8 << 30;
/// Longest CSV line, bytes.
pub const MAX_LINE_BYTES: usize = 1 << 20;
/// Most a compressed .mat element may inflate to, bytes (64 M samples of f64).
pub const MAX_INFLATED_BYTES: u64 = 512 << 20;

/// Opens `path` for reading if it is a regular file (after symlinks) of at most
/// [`MAX_INPUT_BYTES`]: a device such as /dev/zero, a FIFO or a directory would never end or
/// never start.
fn open_regular(path: &Path) -> Result<std::fs::File, SigFileError> {
    let meta = std::fs::metadata(path).map_err(io_err(path))?;
    if !meta.is_file() {
        return Err(format_err(
            path,
            "not a regular file (a device, FIFO or directory); give a file",
        ));
    }
    if meta.len() > MAX_INPUT_BYTES {
        return Err(format_err(
            path,
            format!(
                "{} bytes, more than the {} GiB read at most",
                meta.len(),
                MAX_INPUT_BYTES >> 30
            ),
        ));
    }
    std::fs::File::open(path).map_err(io_err(path))
}

/// The whole of a regular file (see [`open_regular`]).
fn read_regular(path: &Path) -> Result<Vec<u8>, SigFileError> {
    let mut bytes = Vec::new();
    open_regular(path)?
        .read_to_end(&mut bytes)
        .map_err(io_err(path))?;
    Ok(bytes)
}

/// Lines of a text file, each at most [`MAX_LINE_BYTES`] (a longer one is an error naming it).
fn lines_bounded(
    path: &Path,
) -> Result<impl Iterator<Item = Result<String, SigFileError>> + '_, SigFileError> {
    let mut r = BufReader::new(open_regular(path)?);
    let mut n = 0usize;
    Ok(std::iter::from_fn(move || {
        let mut buf = Vec::new();
        n += 1;
        match std::io::BufRead::read_until(
            &mut (&mut r).take(MAX_LINE_BYTES as u64 + 1),
            b'\n',
            &mut buf,
        ) {
            Ok(0) => None,
            Ok(_) if buf.len() > MAX_LINE_BYTES && !buf.ends_with(b"\n") => Some(Err(format_err(
                path,
                format!("line {n} is longer than {} bytes", MAX_LINE_BYTES),
            ))),
            Ok(_) => {
                while buf.last().is_some_and(|&c| c == b'\n' || c == b'\r') {
                    buf.pop();
                }
                Some(Ok(String::from_utf8_lossy(&buf).into_owned()))
            }
            Err(e) => Some(Err(SigFileError::Io {
                path: path.to_path_buf(),
                source: e,
            })),
        }
    }))
}

/// A signal read from a file, with the sample rate when the file states one (WAV).
#[derive(Debug, Clone)]
pub struct Signal {
    pub samples: Vec<f64>,
    pub rate_hz: Option<f64>,
}

/// Read a one-channel signal, choosing the format by extension.
///
/// # Errors
/// [`SigFileError`] for a missing, empty, malformed or unknown file.
pub fn read_signal(path: &Path) -> Result<Signal, SigFileError> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .unwrap_or("")
        .to_ascii_lowercase();
    let meta = open_regular(path)?.metadata().map_err(io_err(path))?;
    if meta.len() == 0 {
        return Err(SigFileError::Empty {
            path: path.to_path_buf(),
        });
    }
    let sig = match ext.as_str() {
        "f32" | "f32le" | "raw" => read_f32le(path)?,
        "csv" | "txt" => read_csv(path)?,
        "wav" => read_wav(path)?,
        "npy" => Signal {
            samples: read_npy(path)?.1,
            rate_hz: None,
        },
        _ => {
            return Err(SigFileError::UnknownFormat {
                path: path.to_path_buf(),
                ext,
            })
        }
    };
    if sig.samples.is_empty() {
        return Err(SigFileError::Empty {
            path: path.to_path_buf(),
        });
    }
    Ok(sig)
}

fn read_f32le(path: &Path) -> Result<Signal, SigFileError> {
    let bytes = read_regular(path)?;
    if bytes.len() % 4 != 0 {
        return Err(format_err(
            path,
            format!("{} bytes is not a whole number of f32 samples", bytes.len()),
        ));
    }
    let samples = bytes
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]) as f64)
        .collect();
    Ok(Signal {
        samples,
        rate_hz: None,
    })
}

fn read_csv(path: &Path) -> Result<Signal, SigFileError> {
    let mut samples = Vec::new();
    for (i, line) in lines_bounded(path)?.enumerate() {
        let line = line?;
        let field = line.split(',').next().unwrap_or("").trim();
        if field.is_empty() || field.starts_with('#') {
            continue;
        }
        match field.parse::<f64>() {
            Ok(v) => samples.push(v),
            // A header line is allowed before the first number.
            Err(_) if samples.is_empty() && i == 0 => continue,
            Err(_) => {
                return Err(format_err(
                    path,
                    format!("line {}: '{field}' is not a number", i + 1),
                ))
            }
        }
    }
    Ok(Signal {
        samples,
        rate_hz: None,
    })
}

fn read_wav(path: &Path) -> Result<Signal, SigFileError> {
    // The first channel; `import` chooses among several.
    let (mut cols, rate) = read_wav_channels(path)?;
    Ok(Signal {
        samples: cols.swap_remove(0),
        rate_hz: Some(rate),
    })
}

/// Element types of .npy arrays handled here.
pub trait NpyElement: Copy {
    const DESCR: &'static str;
    fn write_le(self, out: &mut Vec<u8>);
}
impl NpyElement for f64 {
    const DESCR: &'static str = "<f8";
    fn write_le(self, out: &mut Vec<u8>) {
        out.extend_from_slice(&self.to_le_bytes());
    }
}
impl NpyElement for f32 {
    const DESCR: &'static str = "<f4";
    fn write_le(self, out: &mut Vec<u8>) {
        out.extend_from_slice(&self.to_le_bytes());
    }
}
/// numpy's complex64: real then imaginary part, each a little-endian f32.
impl NpyElement for rustfft::num_complex::Complex<f32> {
    const DESCR: &'static str = "<c8";
    fn write_le(self, out: &mut Vec<u8>) {
        out.extend_from_slice(&self.re.to_le_bytes());
        out.extend_from_slice(&self.im.to_le_bytes());
    }
}

/// Write a C-order .npy array (format 1.0) of `shape` holding `data`.
///
/// # Panics
/// If `data.len()` is not the product of `shape`.
pub fn write_npy<T: NpyElement>(
    path: &Path,
    shape: &[usize],
    data: &[T],
) -> Result<(), SigFileError> {
    assert_eq!(
        shape.iter().product::<usize>(),
        data.len(),
        "npy shape does not match data"
    );
    let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    let shape_txt = if dims.len() == 1 {
        format!("({},)", dims[0])
    } else {
        format!("({})", dims.join(", "))
    };
    let mut header = format!(
        "{{'descr': '{}', 'fortran_order': False, 'shape': {}, }}",
        T::DESCR,
        shape_txt
    );
    // Pad so that magic (6) + version (2) + length (2) + header is a multiple of 64.
    let total = 10 + header.len() + 1;
    header.push_str(&" ".repeat((64 - total % 64) % 64));
    header.push('\n');
    let mut out = Vec::with_capacity(10 + header.len() + data.len() * 8);
    out.extend_from_slice(b"\x93NUMPY\x01\x00");
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    for &v in data {
        v.write_le(&mut out);
    }
    let mut f = std::fs::File::create(path).map_err(io_err(path))?;
    f.write_all(&out).map_err(io_err(path))
}

/// Read a C-order .npy array of f64 or f32 as f64: its shape and data.
pub fn read_npy(path: &Path) -> Result<(Vec<usize>, Vec<f64>), SigFileError> {
    let bytes = read_regular(path)?;
    if bytes.len() < 10 || &bytes[..6] != b"\x93NUMPY" {
        return Err(format_err(path, "not a .npy file (bad magic)"));
    }
    let (hlen, start) = match bytes[6] {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
        2 | 3 if bytes.len() >= 12 => (
            u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize,
            12,
        ),
        v => return Err(format_err(path, format!("unsupported .npy version {v}"))),
    };
    let header = std::str::from_utf8(
        bytes
            .get(start..start + hlen)
            .ok_or_else(|| format_err(path, "truncated .npy header"))?,
    )
    .map_err(|_| format_err(path, "header is not text"))?;
    if header.contains("'fortran_order': True") {
        return Err(format_err(path, "Fortran-order arrays are not supported"));
    }
    let descr = header
        .split("'descr':")
        .nth(1)
        .and_then(|s| s.split('\'').nth(1))
        .unwrap_or("");
    let shape_txt = header
        .split("'shape':")
        .nth(1)
        .and_then(|s| s.split('(').nth(1))
        .and_then(|s| s.split(')').next())
        .unwrap_or("");
    let shape: Vec<usize> = shape_txt
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| {
            s.parse()
                .map_err(|_| format_err(path, format!("bad shape '{shape_txt}'")))
        })
        .collect::<Result<_, _>>()?;
    let body = &bytes[start + hlen..];
    let count: usize = shape.iter().product();
    let data: Vec<f64> = match descr {
        "<f8" => body
            .chunks_exact(8)
            .map(|c| f64::from_le_bytes(c.try_into().unwrap()))
            .collect(),
        "<f4" => body
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes(c.try_into().unwrap()) as f64)
            .collect(),
        d => {
            return Err(format_err(
                path,
                format!("unsupported dtype '{d}' (use <f8 or <f4)"),
            ))
        }
    };
    if data.len() != count {
        return Err(format_err(
            path,
            format!(
                "shape {shape:?} needs {count} values, file has {}",
                data.len()
            ),
        ));
    }
    Ok((shape, data))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn npy_round_trip_and_formats() {
        let dir = std::env::temp_dir().join(format!("rw-sigfile-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("a.npy");
        let data: Vec<f64> = (0..24).map(|i| i as f64 * 0.5).collect();
        write_npy(&p, &[2, 3, 4], &data).unwrap();
        assert_eq!(read_npy(&p).unwrap(), (vec![2, 3, 4], data.clone()));
        let csv = dir.join("a.csv");
        std::fs::write(&csv, "value\n1.5\n-2\n3e-1\n").unwrap();
        assert_eq!(read_signal(&csv).unwrap().samples, vec![1.5, -2.0, 0.3]);
        std::fs::write(&csv, "1\nabc\n").unwrap();
        assert!(read_signal(&csv)
            .unwrap_err()
            .to_string()
            .contains("line 2: 'abc'"));
        let raw = dir.join("a.f32");
        std::fs::write(
            &raw,
            [1.0f32.to_le_bytes(), (-0.5f32).to_le_bytes()].concat(),
        )
        .unwrap();
        assert_eq!(read_signal(&raw).unwrap().samples, vec![1.0, -0.5]);
        std::fs::write(&raw, [0u8; 5]).unwrap();
        assert!(read_signal(&raw)
            .unwrap_err()
            .to_string()
            .contains("not a whole number"));
        std::fs::write(&raw, []).unwrap();
        assert!(matches!(read_signal(&raw), Err(SigFileError::Empty { .. })));
        assert!(read_signal(&dir.join("missing.f32"))
            .unwrap_err()
            .to_string()
            .contains("missing.f32"));
        let wav = dir.join("a.wav");
        let spec = hound::WavSpec {
            channels: 1,
            sample_rate: 8000,
            bits_per_sample: 32,
            sample_format: hound::SampleFormat::Float,
        };
        let mut w = hound::WavWriter::create(&wav, spec).unwrap();
        for v in [0.25f32, -0.5, 0.75] {
            w.write_sample(v).unwrap();
        }
        w.finalize().unwrap();
        let s = read_signal(&wav).unwrap();
        assert_eq!(
            (s.samples, s.rate_hz),
            (vec![0.25, -0.5, 0.75], Some(8000.0))
        );
        std::fs::write(&wav, b"RIFFnotawav").unwrap();
        assert!(read_signal(&wav)
            .unwrap_err()
            .to_string()
            .contains("not a readable WAV"));
        std::fs::remove_dir_all(&dir).ok();
    }
}

/// A numeric variable of a MATLAB file, as f64 in column-major order.
#[derive(Debug, Clone, PartialEq)]
pub struct MatVariable {
    pub name: String,
    pub dims: Vec<usize>,
    pub data: Vec<f64>,
}

/// Read the real numeric arrays of a MATLAB v5 (level 5, "-v6" or "-v7") .mat file;
/// compressed elements are inflated, other classes (cells, structs, chars) are skipped.
///
/// # Errors
/// [`SigFileError`] naming the file for a missing file, a non-MAT file, or a malformed element.
pub fn read_mat(path: &Path) -> Result<Vec<MatVariable>, SigFileError> {
    let bytes = read_regular(path)?;
    if bytes.len() < 128 || !bytes.starts_with(b"MATLAB 5.0 MAT-file") {
        return Err(format_err(
            path,
            "not a MATLAB 5 .mat file (header text missing; v7.3 files are HDF5, save with -v7)",
        ));
    }
    if &bytes[126..128] != b"IM" {
        return Err(format_err(path, "big-endian .mat files are not supported"));
    }
    let mut vars = Vec::new();
    let mut off = 128;
    while off + 8 <= bytes.len() {
        let (ty, n) = (u32le(&bytes, off), u32le(&bytes, off + 4) as usize);
        let body = bytes.get(off + 8..off + 8 + n).ok_or_else(|| {
            format_err(
                path,
                format!("element at byte {off} runs past the end of the file"),
            )
        })?;
        match ty {
            14 => {
                if let Some(v) = parse_matrix(body)
                    .map_err(|e| format_err(path, format!("matrix at byte {off}: {e}")))?
                {
                    vars.push(v);
                }
            }
            15 => {
                let mut inflated = Vec::new();
                // Bounded: a zlib bomb fails at the limit, not after inflating all of it.
                std::io::Read::read_to_end(
                    &mut flate2::read::ZlibDecoder::new(body).take(MAX_INFLATED_BYTES + 1),
                    &mut inflated,
                )
                .map_err(|e| format_err(path, format!("compressed element at byte {off}: {e}")))?;
                if inflated.len() as u64 > MAX_INFLATED_BYTES {
                    return Err(format_err(
                        path,
                        format!(
                            "compressed element at byte {off} inflates past {} MiB",
                            MAX_INFLATED_BYTES >> 20
                        ),
                    ));
                }
                if inflated.len() >= 8 && u32le(&inflated, 0) == 14 {
                    let m = u32le(&inflated, 4) as usize;
                    let inner = inflated.get(8..8 + m).ok_or_else(|| {
                        format_err(
                            path,
                            format!("compressed element at byte {off} is truncated"),
                        )
                    })?;
                    if let Some(v) = parse_matrix(inner)
                        .map_err(|e| format_err(path, format!("matrix at byte {off}: {e}")))?
                    {
                        vars.push(v);
                    }
                }
            }
            _ => {}
        }
        off += 8 + n + if ty == 15 { 0 } else { (8 - n % 8) % 8 };
    }
    Ok(vars)
}

fn u32le(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]])
}

/// Subelements of a matrix: (type, data), handling the small-element format.
fn subelements(b: &[u8]) -> Result<Vec<(u32, &[u8])>, String> {
    let mut out = Vec::new();
    let mut off = 0;
    while off + 8 <= b.len() {
        let tag = u32le(b, off);
        if tag >> 16 != 0 {
            // Small data element: type and size in one word, data in the next four bytes.
            let (ty, n) = (tag & 0xffff, (tag >> 16) as usize);
            out.push((ty, &b[off + 4..off + 4 + n.min(4)]));
            off += 8;
        } else {
            let n = u32le(b, off + 4) as usize;
            let d = b
                .get(off + 8..off + 8 + n)
                .ok_or("subelement runs past the matrix")?;
            out.push((tag, d));
            off += 8 + n + (8 - n % 8) % 8;
        }
    }
    Ok(out)
}

fn parse_matrix(b: &[u8]) -> Result<Option<MatVariable>, String> {
    let subs = subelements(b)?;
    if subs.len() < 4 {
        return Ok(None);
    }
    let flags = subs[0].1;
    if flags.len() < 4 {
        return Err("array flags too short".into());
    }
    let class = flags[0];
    let complex = flags[1] & 0x08 != 0;
    // mxDOUBLE 6, mxSINGLE 7, integer classes 8..=15; anything else (cell, struct, char) skipped.
    if !(6..=15).contains(&class) || complex {
        return Ok(None);
    }
    let dims: Vec<usize> = subs[1]
        .1
        .chunks_exact(4)
        .map(|c| i32::from_le_bytes(c.try_into().unwrap()).max(0) as usize)
        .collect();
    let name = String::from_utf8_lossy(subs[2].1)
        .trim_end_matches('\0')
        .to_string();
    let (ty, d) = subs[3];
    // MATLAB may store a double array in a narrower type when its values fit.
    let data: Vec<f64> = match ty {
        1 => d.iter().map(|&v| v as i8 as f64).collect(),
        2 => d.iter().map(|&v| v as f64).collect(),
        3 => d
            .chunks_exact(2)
            .map(|c| i16::from_le_bytes([c[0], c[1]]) as f64)
            .collect(),
        4 => d
            .chunks_exact(2)
            .map(|c| u16::from_le_bytes([c[0], c[1]]) as f64)
            .collect(),
        5 => d
            .chunks_exact(4)
            .map(|c| i32::from_le_bytes(c.try_into().unwrap()) as f64)
            .collect(),
        6 => d
            .chunks_exact(4)
            .map(|c| u32::from_le_bytes(c.try_into().unwrap()) as f64)
            .collect(),
        7 => d
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes(c.try_into().unwrap()) as f64)
            .collect(),
        9 => d
            .chunks_exact(8)
            .map(|c| f64::from_le_bytes(c.try_into().unwrap()))
            .collect(),
        12 => d
            .chunks_exact(8)
            .map(|c| i64::from_le_bytes(c.try_into().unwrap()) as f64)
            .collect(),
        13 => d
            .chunks_exact(8)
            .map(|c| u64::from_le_bytes(c.try_into().unwrap()) as f64)
            .collect(),
        t => return Err(format!("variable '{name}': unsupported storage type {t}")),
    };
    let count: usize = dims.iter().product();
    if data.len() != count {
        return Err(format!(
            "variable '{name}': dims {dims:?} need {count} values, found {}",
            data.len()
        ));
    }
    Ok(Some(MatVariable { name, dims, data }))
}

/// Columns of a CSV file with a header line (names) or without (names "0", "1", ...).
pub fn read_csv_columns(path: &Path) -> Result<(Vec<String>, Vec<Vec<f64>>), SigFileError> {
    let mut names: Vec<String> = Vec::new();
    let mut cols: Vec<Vec<f64>> = Vec::new();
    for (i, line) in lines_bounded(path)?.enumerate() {
        let line = line?;
        if line.trim().is_empty() || line.starts_with('#') {
            continue;
        }
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        let parsed: Result<Vec<f64>, _> = fields.iter().map(|s| s.parse::<f64>()).collect();
        match parsed {
            Err(_) if cols.is_empty() && names.is_empty() => {
                names = fields.iter().map(|s| s.to_string()).collect()
            }
            Err(_) => {
                return Err(format_err(
                    path,
                    format!("line {}: not all fields are numbers: '{line}'", i + 1),
                ))
            }
            Ok(vals) => {
                if cols.is_empty() {
                    cols = vec![Vec::new(); vals.len()];
                    if names.is_empty() {
                        names = (0..vals.len()).map(|k| k.to_string()).collect();
                    }
                }
                if vals.len() != cols.len() {
                    return Err(format_err(
                        path,
                        format!(
                            "line {}: {} fields, expected {}",
                            i + 1,
                            vals.len(),
                            cols.len()
                        ),
                    ));
                }
                for (c, v) in cols.iter_mut().zip(vals) {
                    c.push(v);
                }
            }
        }
    }
    if cols.is_empty() {
        return Err(SigFileError::Empty {
            path: path.to_path_buf(),
        });
    }
    if names.len() != cols.len() {
        return Err(format_err(
            path,
            format!(
                "header has {} names for {} columns",
                names.len(),
                cols.len()
            ),
        ));
    }
    Ok((names, cols))
}

/// All channels of a WAV file and its rate.
pub fn read_wav_channels(path: &Path) -> Result<(Vec<Vec<f64>>, f64), SigFileError> {
    drop(open_regular(path)?);
    let mut r = hound::WavReader::open(path)
        .map_err(|e| format_err(path, format!("not a readable WAV file: {e}")))?;
    let spec = r.spec();
    let ch = spec.channels.max(1) as usize;
    let all: Vec<f64> = match spec.sample_format {
        hound::SampleFormat::Float => r
            .samples::<f32>()
            .map(|s| s.map(|v| v as f64))
            .collect::<Result<_, _>>(),
        hound::SampleFormat::Int => {
            let scale = 1.0 / (1u64 << (spec.bits_per_sample - 1)) as f64;
            r.samples::<i32>()
                .map(|s| s.map(|v| v as f64 * scale))
                .collect::<Result<_, _>>()
        }
    }
    .map_err(|e| format_err(path, format!("bad WAV data: {e}")))?;
    let cols = (0..ch)
        .map(|k| all.iter().skip(k).step_by(ch).copied().collect())
        .collect();
    Ok((cols, spec.sample_rate as f64))
}

#[cfg(test)]
mod mat_tests {
    use super::*;

    /// The CWRU recordings in ../shared/data/cwru when present (development and CI checkouts).
    fn cwru(name: &str) -> Option<PathBuf> {
        let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("../shared/data/cwru")
            .join(name);
        if p.exists() {
            Some(p)
        } else {
            eprintln!(
                "SKIPPED: {} is absent (the CWRU data is not shipped)",
                p.display()
            );
            None
        }
    }

    #[test]
    fn reads_the_cwru_files() {
        let Some(p) = cwru("normal_0_97.mat") else {
            return;
        };
        let vars = read_mat(&p).unwrap();
        let names: Vec<&str> = vars.iter().map(|v| v.name.as_str()).collect();
        assert_eq!(names, vec!["X097_DE_time", "X097_FE_time", "X097RPM"]);
        assert_eq!(vars[0].data.len(), 243938);
        assert_eq!(vars[2].data, vec![1796.0]);
        assert!(
            vars[0].data.iter().all(|v| v.is_finite()) && vars[0].data.iter().any(|&v| v != 0.0)
        );
    }

    #[test]
    fn bad_mat_and_csv_inputs_are_named() {
        let dir = std::env::temp_dir().join(format!("rw-mat-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("x.mat");
        std::fs::write(&p, b"definitely not matlab").unwrap();
        assert!(read_mat(&p)
            .unwrap_err()
            .to_string()
            .contains("not a MATLAB 5"));
        let c = dir.join("c.csv");
        std::fs::write(&c, "t,a,b\n0,1,2\n1,3,4\n").unwrap();
        let (names, cols) = read_csv_columns(&c).unwrap();
        assert_eq!(
            (names, cols),
            (
                vec!["t".to_string(), "a".into(), "b".into()],
                vec![vec![0.0, 1.0], vec![1.0, 3.0], vec![2.0, 4.0]]
            )
        );
        std::fs::write(&c, "1,2\n3\n").unwrap();
        assert!(read_csv_columns(&c)
            .unwrap_err()
            .to_string()
            .contains("line 2: 1 fields, expected 2"));
        std::fs::remove_dir_all(&dir).ok();
    }
}
