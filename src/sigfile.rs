//! Plain signal files: raw little-endian f32 (`.f32`, `.f32le`), one-column CSV and WAV in;
//! NumPy `.npy` arrays in and out. Every error names the file and what is wrong with it.

use std::io::{BufRead, BufReader, Read, Write};
use std::path::{Path, PathBuf};

/// Errors reading or writing signal files.
#[derive(Debug, thiserror::Error)]
pub enum SigFileError {
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{path}: file is empty")]
    Empty { path: PathBuf },
    #[error("{path}: {what}")]
    Format { path: PathBuf, what: String },
    #[error("{path}: unknown signal format '{ext}' (use .f32, .f32le, .csv or .wav)")]
    UnknownFormat { path: PathBuf, ext: String },
}

fn io_err(path: &Path) -> impl Fn(std::io::Error) -> SigFileError + '_ {
    move |source| SigFileError::Io { path: path.to_path_buf(), source }
}

fn format_err(path: &Path, what: impl Into<String>) -> SigFileError {
    SigFileError::Format { path: path.to_path_buf(), what: what.into() }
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
    let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase();
    let meta = std::fs::metadata(path).map_err(io_err(path))?;
    if meta.len() == 0 {
        return Err(SigFileError::Empty { path: path.to_path_buf() });
    }
    let sig = match ext.as_str() {
        "f32" | "f32le" | "raw" => read_f32le(path)?,
        "csv" | "txt" => read_csv(path)?,
        "wav" => read_wav(path)?,
        "npy" => Signal { samples: read_npy(path)?.1, rate_hz: None },
        _ => return Err(SigFileError::UnknownFormat { path: path.to_path_buf(), ext }),
    };
    if sig.samples.is_empty() {
        return Err(SigFileError::Empty { path: path.to_path_buf() });
    }
    Ok(sig)
}

fn read_f32le(path: &Path) -> Result<Signal, SigFileError> {
    let bytes = std::fs::read(path).map_err(io_err(path))?;
    if bytes.len() % 4 != 0 {
        return Err(format_err(path, format!("{} bytes is not a whole number of f32 samples", bytes.len())));
    }
    let samples = bytes.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]) as f64).collect();
    Ok(Signal { samples, rate_hz: None })
}

fn read_csv(path: &Path) -> Result<Signal, SigFileError> {
    let f = std::fs::File::open(path).map_err(io_err(path))?;
    let mut samples = Vec::new();
    for (i, line) in BufReader::new(f).lines().enumerate() {
        let line = line.map_err(io_err(path))?;
        let field = line.split(',').next().unwrap_or("").trim();
        if field.is_empty() || field.starts_with('#') {
            continue;
        }
        match field.parse::<f64>() {
            Ok(v) => samples.push(v),
            // A header line is allowed before the first number.
            Err(_) if samples.is_empty() && i == 0 => continue,
            Err(_) => return Err(format_err(path, format!("line {}: '{field}' is not a number", i + 1))),
        }
    }
    Ok(Signal { samples, rate_hz: None })
}

fn read_wav(path: &Path) -> Result<Signal, SigFileError> {
    let mut r = hound::WavReader::open(path).map_err(|e| format_err(path, format!("not a readable WAV file: {e}")))?;
    let spec = r.spec();
    let ch = spec.channels as usize;
    let all: Vec<f64> = match spec.sample_format {
        hound::SampleFormat::Float => r.samples::<f32>().map(|s| s.map(|v| v as f64)).collect::<Result<_, _>>(),
        hound::SampleFormat::Int => {
            let scale = 1.0 / (1u64 << (spec.bits_per_sample - 1)) as f64;
            r.samples::<i32>().map(|s| s.map(|v| v as f64 * scale)).collect::<Result<_, _>>()
        }
    }
    .map_err(|e| format_err(path, format!("bad WAV data: {e}")))?;
    // First channel; multi-channel selection arrives with `import`.
    let samples = all.iter().step_by(ch.max(1)).copied().collect();
    Ok(Signal { samples, rate_hz: Some(spec.sample_rate as f64) })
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

/// Write a C-order .npy array (format 1.0) of `shape` holding `data`.
///
/// # Panics
/// If `data.len()` is not the product of `shape`.
pub fn write_npy<T: NpyElement>(path: &Path, shape: &[usize], data: &[T]) -> Result<(), SigFileError> {
    assert_eq!(shape.iter().product::<usize>(), data.len(), "npy shape does not match data");
    let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    let shape_txt = if dims.len() == 1 { format!("({},)", dims[0]) } else { format!("({})", dims.join(", ")) };
    let mut header = format!("{{'descr': '{}', 'fortran_order': False, 'shape': {}, }}", T::DESCR, shape_txt);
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
    let mut bytes = Vec::new();
    std::fs::File::open(path).map_err(io_err(path))?.read_to_end(&mut bytes).map_err(io_err(path))?;
    if bytes.len() < 10 || &bytes[..6] != b"\x93NUMPY" {
        return Err(format_err(path, "not a .npy file (bad magic)"));
    }
    let (hlen, start) = match bytes[6] {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
        2 | 3 if bytes.len() >= 12 => (u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize, 12),
        v => return Err(format_err(path, format!("unsupported .npy version {v}"))),
    };
    let header = std::str::from_utf8(bytes.get(start..start + hlen).ok_or_else(|| format_err(path, "truncated .npy header"))?)
        .map_err(|_| format_err(path, "header is not text"))?;
    if header.contains("'fortran_order': True") {
        return Err(format_err(path, "Fortran-order arrays are not supported"));
    }
    let descr = header.split("'descr':").nth(1).and_then(|s| s.split('\'').nth(1)).unwrap_or("");
    let shape_txt = header.split("'shape':").nth(1).and_then(|s| s.split('(').nth(1)).and_then(|s| s.split(')').next()).unwrap_or("");
    let shape: Vec<usize> = shape_txt.split(',').map(str::trim).filter(|s| !s.is_empty()).map(|s| s.parse().map_err(|_| format_err(path, format!("bad shape '{shape_txt}'")))).collect::<Result<_, _>>()?;
    let body = &bytes[start + hlen..];
    let count: usize = shape.iter().product();
    let data: Vec<f64> = match descr {
        "<f8" => body.chunks_exact(8).map(|c| f64::from_le_bytes(c.try_into().unwrap())).collect(),
        "<f4" => body.chunks_exact(4).map(|c| f32::from_le_bytes(c.try_into().unwrap()) as f64).collect(),
        d => return Err(format_err(path, format!("unsupported dtype '{d}' (use <f8 or <f4)"))),
    };
    if data.len() != count {
        return Err(format_err(path, format!("shape {shape:?} needs {count} values, file has {}", data.len())));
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
        assert!(read_signal(&csv).unwrap_err().to_string().contains("line 2: 'abc'"));
        let raw = dir.join("a.f32");
        std::fs::write(&raw, [1.0f32.to_le_bytes(), (-0.5f32).to_le_bytes()].concat()).unwrap();
        assert_eq!(read_signal(&raw).unwrap().samples, vec![1.0, -0.5]);
        std::fs::write(&raw, [0u8; 5]).unwrap();
        assert!(read_signal(&raw).unwrap_err().to_string().contains("not a whole number"));
        std::fs::write(&raw, []).unwrap();
        assert!(matches!(read_signal(&raw), Err(SigFileError::Empty { .. })));
        assert!(read_signal(&dir.join("missing.f32")).unwrap_err().to_string().contains("missing.f32"));
        let wav = dir.join("a.wav");
        let spec = hound::WavSpec { channels: 1, sample_rate: 8000, bits_per_sample: 32, sample_format: hound::SampleFormat::Float };
        let mut w = hound::WavWriter::create(&wav, spec).unwrap();
        for v in [0.25f32, -0.5, 0.75] {
            w.write_sample(v).unwrap();
        }
        w.finalize().unwrap();
        let s = read_signal(&wav).unwrap();
        assert_eq!((s.samples, s.rate_hz), (vec![0.25, -0.5, 0.75], Some(8000.0)));
        std::fs::write(&wav, b"RIFFnotawav").unwrap();
        assert!(read_signal(&wav).unwrap_err().to_string().contains("not a readable WAV"));
        std::fs::remove_dir_all(&dir).ok();
    }
}
