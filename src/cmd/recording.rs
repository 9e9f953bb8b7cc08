//! `rotorwatch import`, `inspect` and `export`: recordings in and out of the MCAP format.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use clap::Args;
use rotorwatch::dsp::resample::Resampler;
use rotorwatch::recording::inspect::inspect;
use rotorwatch::recording::{OutputFile, RawMessage, RawWriter, SampleBlock, SpeedSample};
use rotorwatch::sigfile::{read_csv_columns, read_mat, read_wav_channels, write_npy};

/// Samples per written block (125 ms at 8192 Hz).
const BLOCK: usize = 1024;

#[derive(Args, Debug)]
pub struct ImportArgs {
    /// CSV (columns), WAV (channels) or MATLAB v5 .mat (variables).
    pub file: PathBuf,
    /// Input sample rate, Hz (CSV and .mat; WAV files carry theirs).
    #[arg(value_parser = super::InRange(1.0, 1e7), long)]
    pub input_rate: Option<f64>,
    /// Output sample rate, Hz.
    #[arg(value_parser = super::InRange(256.0, 1e6), long, default_value_t = 8192.0)]
    pub output_rate: f64,
    /// NAME=SOURCE: CSV column name or index, WAV channel index, .mat variable name. Default:
    /// every CSV column, every WAV channel, every .mat variable ending in _time.
    #[arg(long = "channel")]
    pub channels: Vec<String>,
    /// Running speed, rpm (a .mat variable ending in RPM is used otherwise).
    #[arg(value_parser = super::InRange(0.0, 100000.0), long)]
    pub rpm: Option<f64>,
    /// Units of the samples, for the channel headers.
    #[arg(long, default_value = "")]
    pub units: String,
    #[arg(short = 'o', long = "out")]
    pub out: PathBuf,
    /// Replace OUT when it exists (never the input itself).
    #[arg(long)]
    pub force: bool,
}

pub fn import(a: ImportArgs) -> Result<()> {
    let target = OutputFile::claim(&a.out, &[&a.file], a.force).map_err(anyhow::Error::msg)?;
    let name = a.file.display().to_string();
    let ext = a
        .file
        .extension()
        .and_then(|e| e.to_str())
        .unwrap_or("")
        .to_ascii_lowercase();
    type Sources = Vec<(String, Vec<f64>)>;
    let (sources, rate, mut rpm): (Sources, Option<f64>, Option<f64>) = match ext.as_str() {
        "csv" | "txt" => {
            let (names, cols) = read_csv_columns(&a.file)?;
            let pick = |src: &str| -> Result<Vec<f64>> {
                let i = names
                    .iter()
                    .position(|n| n == src)
                    .or_else(|| src.parse::<usize>().ok().filter(|&i| i < cols.len()));
                i.map(|i| cols[i].clone()).with_context(|| {
                    format!("{name}: no column '{src}' (columns: {})", names.join(", "))
                })
            };
            let chosen = if a.channels.is_empty() {
                names
                    .iter()
                    .map(|n| (n.clone(), pick(n)))
                    .collect::<Vec<_>>()
            } else {
                parse_channels(&a.channels)?
                    .into_iter()
                    .map(|(n, s)| (n, pick(&s)))
                    .collect()
            };
            (
                chosen
                    .into_iter()
                    .map(|(n, r)| r.map(|c| (n, c)))
                    .collect::<Result<_>>()?,
                a.input_rate,
                None,
            )
        }
        "wav" => {
            let (cols, r) = read_wav_channels(&a.file)?;
            if a.input_rate.is_some_and(|ir| ir != r) {
                bail!(
                    "{name}: --input-rate {} disagrees with the WAV header's {r} Hz",
                    a.input_rate.unwrap()
                );
            }
            let chosen = if a.channels.is_empty() {
                (0..cols.len())
                    .map(|k| (format!("ch{k}"), k.to_string()))
                    .collect()
            } else {
                parse_channels(&a.channels)?
            };
            let mut out = Vec::new();
            for (n, s) in chosen {
                let k: usize = s
                    .parse()
                    .ok()
                    .filter(|&k| k < cols.len())
                    .with_context(|| {
                        format!("{name}: channel '{s}' is not an index below {}", cols.len())
                    })?;
                out.push((n, cols[k].clone()));
            }
            (out, Some(r), None)
        }
        "mat" => {
            let vars = read_mat(&a.file)?;
            let rpm = vars
                .iter()
                .find(|v| v.name.ends_with("RPM") && v.data.len() == 1)
                .map(|v| v.data[0]);
            let chosen = if a.channels.is_empty() {
                vars.iter()
                    .filter(|v| v.name.ends_with("_time"))
                    .map(|v| (v.name.trim_end_matches("_time").to_string(), v.name.clone()))
                    .collect()
            } else {
                parse_channels(&a.channels)?
            };
            let mut out = Vec::new();
            for (n, s) in chosen {
                let v = vars.iter().find(|v| v.name == s).with_context(|| {
                    format!(
                        "{name}: no variable '{s}' (variables: {})",
                        vars.iter()
                            .map(|v| v.name.as_str())
                            .collect::<Vec<_>>()
                            .join(", ")
                    )
                })?;
                out.push((n, v.data.clone()));
            }
            (out, a.input_rate, rpm)
        }
        _ => bail!("{name}: unknown input format '{ext}' (use .csv, .wav or .mat)"),
    };
    if let Some(r) = a.rpm {
        rpm = Some(r);
    }
    let rate = rate.with_context(|| format!("{name}: --input-rate is required for this format"))?;
    // A WAV header's rate has not been through --input-rate's range.
    if !(rate.is_finite() && (1.0..=1e7).contains(&rate)) {
        bail!("{name}: the input rate {rate} Hz must be in 1..=1e7 Hz");
    }
    if sources.is_empty() {
        bail!("{name}: no channel to import");
    }
    for (n, c) in &sources {
        if let Some((i, v)) = c.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            bail!(
                "{name}: channel {n} sample {i} (t = {:.6} s) is {v}",
                i as f64 / rate
            );
        }
    }
    // Memory of the resampled channels, estimated before any is made: upsampling a small file
    // by a large ratio would otherwise take memory out of all proportion.
    let out_samples: f64 = sources
        .iter()
        .map(|(_, c)| c.len() as f64 * a.output_rate / rate)
        .sum();
    if out_samples * 8.0 > (4u64 << 30) as f64 {
        bail!("{name}: resampling from {rate} Hz to --output-rate {} Hz makes {:.1} GB of samples ({out_samples:.3e} in all), more than 4 GiB; import fewer channels or a shorter stretch", a.output_rate, out_samples * 8.0 / 1e9);
    }
    let resampler = Resampler::new(rate, a.output_rate);
    let bar = indicatif::ProgressBar::new(sources.len() as u64).with_message("resampling");
    let resampled: Vec<(String, Vec<f64>)> = sources
        .into_iter()
        .map(|(n, c)| {
            let r = if rate == a.output_rate {
                c
            } else {
                resampler.process(&c)
            };
            bar.inc(1);
            (n, r)
        })
        .collect();
    bar.finish_and_clear();
    let mut w = RawWriter::create_new(target.tmp())?;
    let mut meta = BTreeMap::from([
        ("source".to_string(), name.clone()),
        ("input_rate_hz".to_string(), rate.to_string()),
        ("output_rate_hz".to_string(), a.output_rate.to_string()),
        (
            "resampler".to_string(),
            format!(
                "Kaiser-windowed sinc, {} dB design stopband",
                rotorwatch::dsp::resample::STOPBAND_DB
            ),
        ),
        (
            "rotorwatch_version".to_string(),
            env!("CARGO_PKG_VERSION").to_string(),
        ),
    ]);
    if let Some(r) = rpm {
        meta.insert("rpm".into(), r.to_string());
    }
    w.write_metadata("import", meta)?;
    let ids: Vec<_> = resampled
        .iter()
        .map(|(n, _)| {
            w.add_samples(
                &format!("/{n}"),
                &BTreeMap::from([("sensor".to_string(), n.clone())]),
            )
        })
        .collect::<Result<_, _>>()?;
    let speed = rpm.map(|_| w.add_speed("/speed")).transpose()?;
    let len = resampled.iter().map(|(_, c)| c.len()).min().unwrap_or(0);
    for (k, start) in (0..len).step_by(BLOCK).enumerate() {
        let end = (start + BLOCK).min(len);
        let t0 = (start as f64 * 1e9 / a.output_rate).round() as u64;
        for ((n, c), id) in resampled.iter().zip(&ids) {
            let b = SampleBlock {
                sequence: k as u64,
                first_sample_time_ns: t0,
                sample_rate_hz: a.output_rate,
                sensor: n.clone(),
                location: String::new(),
                units: a.units.clone(),
                samples: c[start..end].iter().map(|&v| v as f32).collect(),
            };
            w.write_block(*id, &b)?;
        }
        if let (Some(ch), Some(r)) = (speed, rpm) {
            w.write_speed(
                ch,
                k as u64,
                &SpeedSample {
                    time_ns: t0,
                    speed_rpm: r,
                    keyphasor_times_ns: vec![],
                },
            )?;
        }
    }
    w.finish()?;
    target
        .commit()
        .with_context(|| format!("{}: cannot write", a.out.display()))?;
    println!(
        "{name}: {} channel(s), {:.3} s at {rate} Hz resampled to {} Hz, {} samples each, speed {}; wrote {}",
        resampled.len(), len as f64 / a.output_rate, a.output_rate, len, rpm.map_or("none".into(), |r| format!("{r} rpm")), a.out.display()
    );
    Ok(())
}

fn parse_channels(specs: &[String]) -> Result<Vec<(String, String)>> {
    specs
        .iter()
        .map(|s| {
            s.split_once('=')
                .map(|(n, src)| (n.trim().to_string(), src.trim().to_string()))
                .filter(|(n, src)| !n.is_empty() && !src.is_empty())
                .with_context(|| format!("--channel '{s}': expected NAME=SOURCE"))
        })
        .collect()
}

#[derive(Args, Debug)]
pub struct InspectArgs {
    /// A raw recording, or a run directory (its raw files in index order, each inspected).
    pub file: PathBuf,
    #[arg(long)]
    pub json: bool,
}

/// Exit status: 0 clean, 1 problems found, 2 unreadable (the `verdict` of `--json`); for a run
/// directory, the worst of its files.
pub fn inspect_cmd(a: InspectArgs) -> Result<()> {
    if a.file.is_dir() {
        use rotorwatch::recording::index::{files_of, FileKind};
        let files = files_of(&a.file, FileKind::Raw).map_err(|e| super::Exit {
            code: 2,
            message: e.to_string(),
        })?;
        let mut worst = 0;
        let mut reports = Vec::new();
        for f in &files {
            let code = match inspect_cmd(InspectArgs {
                file: f.clone(),
                json: a.json,
            }) {
                Ok(()) => 0,
                Err(e) => {
                    let code = e.downcast_ref::<super::Exit>().map_or(2, |x| x.code);
                    eprintln!("{e}");
                    code
                }
            };
            worst = worst.max(code);
            reports.push(code);
        }
        println!(
            "{}: {} raw file(s), {} clean",
            a.file.display(),
            files.len(),
            reports.iter().filter(|&&c| c == 0).count()
        );
        return if worst == 0 {
            Ok(())
        } else {
            Err(super::Exit {
                code: worst,
                message: format!(
                    "{}: {} of {} raw file(s) with problems",
                    a.file.display(),
                    reports.iter().filter(|&&c| c > 0).count(),
                    files.len()
                ),
            }
            .into())
        };
    }
    let r = inspect(&a.file).map_err(|e| super::Exit {
        code: 2,
        message: e.to_string(),
    })?;
    let verdict = || match r.verdict {
        "clean" => Ok(()),
        v => Err(super::Exit {
            code: if v == "unreadable" { 2 } else { 1 },
            message: format!("{}: {v}: {}", a.file.display(), r.problems.join("; ")),
        }
        .into()),
    };
    if a.json {
        println!("{}", serde_json::to_string_pretty(&r)?);
        return verdict();
    }
    println!(
        "{}: {:.3} s, {} channel(s)",
        a.file.display(),
        r.duration_s,
        r.channels.len()
    );
    for c in &r.channels {
        println!(
            "  {:<24} {:>9.1} Hz {:>10} samples {:>9.3} s  {}  gaps {} overlaps {}",
            c.topic,
            c.rate_hz,
            c.samples,
            c.duration_s,
            if c.units.is_empty() { "-" } else { &c.units },
            c.gaps.len(),
            c.overlaps.len()
        );
    }
    match r.speed_rpm {
        Some(s) => println!("  speed {:.1}-{:.1} rpm", s.min, s.max),
        None => println!("  speed: none"),
    }
    for p in &r.problems {
        println!("  problem: {p}");
    }
    for n in &r.notes {
        println!("  note: {n}");
    }
    verdict()
}

#[derive(Args, Debug)]
pub struct ExportArgs {
    /// A raw recording (with --channel), or a run directory or results file (with --topic).
    pub file: PathBuf,
    /// Channel: its topic (with or without the leading /) or sensor name.
    #[arg(long, required_unless_present = "topic", conflicts_with = "topic")]
    pub channel: Option<String>,
    /// A results topic to CSV, one row per record (per speed bin for `/transient/<ch>`):
    /// e.g. /tracker/disk2_x (the 1X/2X trend), /orders/disk2_x, /transient/disk2_x, /alerts.
    #[arg(long)]
    pub topic: Option<String>,
    #[arg(long, conflicts_with = "npy")]
    pub csv: Option<PathBuf>,
    #[arg(long)]
    pub npy: Option<PathBuf>,
    /// Replace the --csv or --npy file when it exists (never an input).
    #[arg(long)]
    pub force: bool,
}

/// Flattens one JSON record into `row` as (column, text): nested objects by `a.b`, arrays of
/// orders by their order (`fft.2x.amplitude`), [re, im] pairs as `v2.re` and `v2.im`, short
/// numeric arrays by index; long arrays and long strings (spectra, image data) are left out.
fn flatten(prefix: &str, v: &serde_json::Value, row: &mut Vec<(String, String)>) {
    use serde_json::Value;
    let key = |k: &str| {
        if prefix.is_empty() {
            k.to_string()
        } else {
            format!("{prefix}.{k}")
        }
    };
    match v {
        Value::Object(m) => m.iter().for_each(|(k, x)| flatten(&key(k), x, row)),
        Value::Array(a) if a.iter().all(|x| x.get("order").is_some()) && !a.is_empty() => {
            for x in a {
                flatten(
                    &format!("{prefix}.{}x", x["order"]),
                    &serde_json::json!(x.as_object().map(|o| o
                        .iter()
                        .filter(|(k, _)| *k != "order")
                        .map(|(k, v)| (k.clone(), v.clone()))
                        .collect::<serde_json::Map<_, _>>())),
                    row,
                );
            }
        }
        Value::Array(a)
            if a.len() == 2
                && a.iter().all(Value::is_number)
                && ["v1", "v2", "v3"].iter().any(|n| prefix.ends_with(n)) =>
        {
            row.push((format!("{prefix}.re"), a[0].to_string()));
            row.push((format!("{prefix}.im"), a[1].to_string()));
        }
        Value::Array(a) if a.len() <= 8 && a.iter().all(|x| !x.is_object() && !x.is_array()) => {
            row.push((
                prefix.to_string(),
                a.iter()
                    .map(|x| x.as_str().map_or_else(|| x.to_string(), String::from))
                    .collect::<Vec<_>>()
                    .join(";"),
            ));
        }
        Value::Array(_) => {}
        Value::String(t) if t.len() > 512 => {}
        Value::String(t) => row.push((prefix.to_string(), t.clone())),
        Value::Null => row.push((prefix.to_string(), String::new())),
        x => row.push((prefix.to_string(), x.to_string())),
    }
}

fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// `export --topic`: a results topic of a run directory (every results file in its index's
/// order) or of one results file, to CSV.
fn export_topic(a: &ExportArgs, topic: &str) -> Result<()> {
    use rotorwatch::recording::index::{files_of, FileKind};
    let out = a
        .csv
        .as_ref()
        .context("--topic writes CSV: give --csv OUT")?;
    let files = if a.file.is_dir() {
        files_of(&a.file, FileKind::Results)?
    } else {
        vec![a.file.clone()]
    };
    let want = format!("/{}", topic.trim_start_matches('/'));
    let (mut rows, mut seen) = (
        Vec::<Vec<(String, String)>>::new(),
        std::collections::BTreeSet::new(),
    );
    for path in &files {
        let data =
            std::fs::read(path).with_context(|| format!("{}: cannot read", path.display()))?;
        for m in mcap::MessageStream::new(&data)
            .with_context(|| format!("{}: not an MCAP file", path.display()))?
        {
            let m = m.with_context(|| format!("{}: damaged", path.display()))?;
            seen.insert(m.channel.topic.clone());
            if m.channel.topic != want {
                continue;
            }
            let v: serde_json::Value = serde_json::from_slice(&m.data).with_context(|| {
                format!("{}: {want}: a record that is not JSON", path.display())
            })?;
            let mut base = vec![("log_time_ns".to_string(), m.log_time.to_string())];
            // A transient: one row per speed bin, the record's own fields on each.
            match v.get("bins").and_then(|b| b.as_array()) {
                Some(bins) => {
                    let mut head = v.clone();
                    head.as_object_mut().map(|o| o.remove("bins"));
                    flatten("", &head, &mut base);
                    for b in bins {
                        let mut row = base.clone();
                        flatten("bin", b, &mut row);
                        rows.push(row);
                    }
                }
                None => {
                    flatten("", &v, &mut base);
                    rows.push(base);
                }
            }
        }
    }
    if rows.is_empty() {
        bail!(
            "{}: no records on {want} (topics: {})",
            a.file.display(),
            seen.into_iter().collect::<Vec<_>>().join(", ")
        );
    }
    let mut columns: Vec<String> = Vec::new();
    for r in &rows {
        for (k, _) in r {
            if !columns.contains(k) {
                columns.push(k.clone());
            }
        }
    }
    let target = OutputFile::claim(
        out,
        &files.iter().map(|p| p.as_path()).collect::<Vec<_>>(),
        a.force,
    )
    .map_err(anyhow::Error::msg)?;
    let mut f = std::io::BufWriter::new(
        rotorwatch::recording::create_new(target.tmp())
            .with_context(|| format!("{}: cannot create", out.display()))?,
    );
    writeln!(
        f,
        "{}",
        columns
            .iter()
            .map(|c| csv_field(c))
            .collect::<Vec<_>>()
            .join(",")
    )?;
    for r in &rows {
        let line: Vec<String> = columns
            .iter()
            .map(|c| {
                r.iter()
                    .find(|(k, _)| k == c)
                    .map_or(String::new(), |(_, v)| csv_field(v))
            })
            .collect();
        writeln!(f, "{}", line.join(","))?;
    }
    f.flush()?;
    drop(f);
    target
        .commit()
        .with_context(|| format!("{}: cannot write", out.display()))?;
    println!(
        "exported {} rows of {want} ({} columns) to {}",
        rows.len(),
        columns.len(),
        out.display()
    );
    Ok(())
}

pub fn export(a: ExportArgs) -> Result<()> {
    if let Some(t) = a.topic.clone() {
        return export_topic(&a, &t);
    }
    let channel = a.channel.clone().unwrap_or_default();
    let Some(out) = a.csv.as_ref().or(a.npy.as_ref()) else {
        bail!("give --csv OUT or --npy OUT");
    };
    // Claimed before the recording is read: a refused output costs nothing.
    let target = OutputFile::claim(out, &[&a.file], a.force).map_err(anyhow::Error::msg)?;
    let want = channel.trim_start_matches('/');
    let mut times = Vec::new();
    let mut values = Vec::new();
    let mut topics = std::collections::BTreeSet::new();
    let damage = rotorwatch::recording::read_intact(&a.file, |m| {
        if let RawMessage::Block { topic, block } = m {
            topics.insert(topic.clone());
            if topic.trim_start_matches('/') == want || block.sensor == want {
                let dt = 1.0 / block.sample_rate_hz;
                let t0 = block.first_sample_time_ns as f64 * 1e-9;
                for (i, v) in block.samples.iter().enumerate() {
                    times.push(t0 + i as f64 * dt);
                    values.push(*v as f64);
                }
            }
        }
    })?;
    for e in &damage {
        eprintln!("warning: {e}");
    }
    if !damage.is_empty() {
        // Each sample keeps its own time, so a skipped stretch shows as a jump in the times.
        eprintln!(
            "warning: exporting the {} samples that read intact",
            values.len()
        );
    }
    if values.is_empty() {
        bail!(
            "{}: no channel '{}' (channels: {})",
            a.file.display(),
            channel,
            topics.into_iter().collect::<Vec<_>>().join(", ")
        );
    }
    if a.csv.is_some() {
        let mut f = std::io::BufWriter::new(
            rotorwatch::recording::create_new(target.tmp())
                .with_context(|| format!("{}: cannot create", out.display()))?,
        );
        writeln!(f, "time_s,value")?;
        for (t, v) in times.iter().zip(&values) {
            writeln!(f, "{t:.9},{v:e}")?;
        }
        f.flush()?;
    } else {
        write_npy(target.tmp(), &[values.len()], &values)?;
    }
    target
        .commit()
        .with_context(|| format!("{}: cannot write", out.display()))?;
    println!("exported {} samples of {}", values.len(), channel);
    Ok(())
}
