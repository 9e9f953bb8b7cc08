//! Recordings through the real binary: CWRU import and inspection, export, and every kind of
//! bad input with its message (never a panic).

mod common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use rotorwatch::recording::{RawWriter, SampleBlock, SpeedSample};

fn bin() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_rotorwatch"));
    c.env("ROTORWATCH_LOG", "warn");
    c
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("rw-recs-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d.join(name)
}

fn cwru(name: &str) -> Option<PathBuf> {
    let p = common::root().join("../shared/data/cwru").join(name);
    if p.exists() {
        Some(p)
    } else {
        eprintln!(
            "SKIPPED: {} is absent (CWRU data is present in CI and development checkouts only)",
            p.display()
        );
        None
    }
}

/// `inspect --json` of `p`, whose exit status must match the verdict (0 clean, 1 problems, 2
/// unreadable).
fn inspect_json(p: &Path) -> serde_json::Value {
    let o = bin()
        .args(["inspect", p.to_str().unwrap(), "--json"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!err.contains("panicked"), "{err}");
    let v: serde_json::Value =
        serde_json::from_slice(&o.stdout).unwrap_or_else(|e| panic!("{e}: {err}"));
    let code = match v["verdict"].as_str() {
        Some("clean") => 0,
        Some("problems") => 1,
        Some("unreadable") => 2,
        other => panic!("verdict {other:?}"),
    };
    assert_eq!(o.status.code(), Some(code), "{v}\n{err}");
    v
}

#[test]
fn cwru_recordings_import_inspect_and_show_1x() {
    for name in ["normal_0_97.mat", "48k_Drive_End_IR007_0_109.mat"] {
        let Some(src) = cwru(name) else { return };
        let out = tmp(&format!("{name}.mcap"));
        let o = bin()
            .args([
                "import",
                src.to_str().unwrap(),
                "--input-rate",
                "48000",
                "--units",
                "g",
                "-o",
                out.to_str().unwrap(),
            ])
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let j = inspect_json(&out);
        assert!(
            (j["duration_s"].as_f64().unwrap() - 5.08).abs() < 0.01,
            "{}",
            j["duration_s"]
        );
        assert_eq!(j["speed_rpm"]["min"].as_f64().unwrap(), 1796.0);
        assert_eq!(j["speed_rpm"]["max"].as_f64().unwrap(), 1796.0);
        assert_eq!(j["channels"].as_array().unwrap().len(), 2);
        assert_eq!(j["channels"][0]["rate_hz"].as_f64().unwrap(), 8192.0);
        assert_eq!(
            j["problems"].as_array().unwrap().len(),
            0,
            "{}",
            j["problems"]
        );
    }
    // The healthy file's spectrum has its 1X line at 29.9 Hz (1796 rpm / 60 = 29.93 Hz).
    let out = tmp("normal_0_97.mat.mcap");
    let npy = tmp("de.npy");
    let o = bin()
        .args([
            "export",
            out.to_str().unwrap(),
            "--channel",
            "X097_DE",
            "--npy",
            npy.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let x = rotorwatch::sigfile::read_npy(&npy).unwrap().1;
    let ws = rotorwatch::dsp::orders::WindowedSignal::new(&x, 8192.0);
    let (best_f, _) = (2500..3500)
        .map(|k| k as f64 * 0.01)
        .map(|f| (f, ws.phasor(f).norm()))
        .fold((0.0, 0.0), |a, b| if b.1 > a.1 { b } else { a });
    println!("strongest line in 25-35 Hz: {best_f:.2} Hz");
    assert!((best_f - 29.93).abs() < 0.15, "1X at {best_f} Hz");
}

fn write(path: &Path, blocks: &[(u64, f64, Vec<f32>)], with_speed: bool) {
    let mut w = RawWriter::create(path).unwrap();
    let ch = w.add_samples("/rig/x", &BTreeMap::new()).unwrap();
    let sp = w.add_speed("/rig/speed").unwrap();
    for (seq, (t_ns, rate, samples)) in blocks.iter().enumerate() {
        w.write_block(
            ch,
            &SampleBlock {
                sequence: seq as u64,
                first_sample_time_ns: *t_ns,
                sample_rate_hz: *rate,
                sensor: "x".into(),
                location: "".into(),
                units: "m".into(),
                samples: samples.clone(),
            },
        )
        .unwrap();
        if with_speed {
            w.write_speed(
                sp,
                seq as u64,
                &SpeedSample {
                    time_ns: *t_ns,
                    speed_rpm: 2000.0,
                    keyphasor_times_ns: vec![],
                },
            )
            .unwrap();
        }
    }
    w.finish().unwrap();
}

fn steady(n: usize) -> Vec<(u64, f64, Vec<f32>)> {
    (0..n)
        .map(|k| (k as u64 * 125_000_000, 8192.0, vec![0.5; 1024]))
        .collect()
}

fn problems(p: &Path) -> Vec<String> {
    inspect_json(p)["problems"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap().to_string())
        .collect()
}

#[test]
fn inspect_names_gaps_rate_changes_nan_and_missing_speed() {
    // A 1 s gap after 2 s.
    let mut b = steady(40);
    for blk in &mut b[16..] {
        blk.0 += 1_000_000_000;
    }
    let p = tmp("gap.mcap");
    write(&p, &b, true);
    let pr = problems(&p);
    assert!(
        pr.iter().any(|s| s == "/rig/x: gap of 1.000 s at 2.000 s"),
        "{pr:?}"
    );
    // A rate change mid-file.
    let mut b = steady(20);
    for blk in &mut b[10..] {
        blk.1 = 4096.0;
    }
    let p = tmp("rate.mcap");
    write(&p, &b, true);
    assert!(
        problems(&p)
            .iter()
            .any(|s| s.contains("rate changes from 8192 Hz to 4096 Hz at 1.250 s")),
        "{:?}",
        problems(&p)
    );
    // NaN samples, and no speed channel.
    let mut b = steady(8);
    b[3].2[100] = f32::NAN;
    let p = tmp("nan.mcap");
    write(&p, &b, false);
    let pr = problems(&p);
    assert!(
        pr.iter()
            .any(|s| s.starts_with("/rig/x: 1 non-finite sample(s), the first at 0.387")),
        "{pr:?}"
    );
    let notes = inspect_json(&p)["notes"].clone();
    assert!(
        notes
            .as_array()
            .unwrap()
            .iter()
            .any(|s| s.as_str().unwrap().starts_with("no speed channel")),
        "{notes}"
    );
}

#[test]
fn broken_files_get_clear_messages() {
    let good = tmp("good.mcap");
    write(&good, &steady(400), true);
    let bytes = std::fs::read(&good).unwrap();
    let cases: Vec<(&str, Vec<u8>, &str)> = vec![
        (
            "truncated.mcap",
            bytes[..bytes.len() / 2].to_vec(),
            "read stopped",
        ),
        (
            "badmagic.mcap",
            [b"\x89XYZ".as_slice(), &bytes[4..]].concat(),
            "not an MCAP file",
        ),
        ("zero.mcap", vec![], "empty file (0 bytes)"),
        (
            "text.mcap",
            b"channel,value\n1,2\n".to_vec(),
            "not an MCAP file: it starts with \\\"channel,\\\"",
        ),
    ];
    for (name, data, needle) in cases {
        let p = tmp(name);
        std::fs::write(&p, data).unwrap();
        let o = bin()
            .args(["inspect", p.to_str().unwrap(), "--json"])
            .output()
            .unwrap();
        let (out, err) = (
            String::from_utf8_lossy(&o.stdout),
            String::from_utf8_lossy(&o.stderr),
        );
        assert!(!err.contains("panicked"), "{name}: {err}");
        assert!(
            out.contains(needle) && out.contains(name),
            "{name}: {out}{err}"
        );
        // Damaged is 1 (a report of what was read), unreadable 2; never 0.
        let want = if name == "truncated.mcap" { 1 } else { 2 };
        assert_eq!(o.status.code(), Some(want), "{name}: {out}{err}");
    }
    // A flipped bit in a chunk: the CRC check skips that chunk and inspect names it (exit 1),
    // with the gap it leaves, and reads the rest.
    let mut flipped = bytes.clone();
    let &(at, len) = chunk_offsets(&bytes).last().unwrap();
    flipped[at + len / 2] ^= 0x04;
    let p = tmp("flipped.mcap");
    std::fs::write(&p, &flipped).unwrap();
    let j = inspect_json(&p);
    assert_eq!(j["verdict"], "problems", "{j}");
    let first = j["problems"][0].as_str().unwrap();
    assert!(
        first.contains("CRC") && first.contains("bytes skipped") && first.contains("/rig/x"),
        "{j}"
    );
    let huge = tmp("huge.mcap");
    let mut h = b"\x89MCAP0\r\n\x01".to_vec();
    h.extend_from_slice(&(1u64 << 40).to_le_bytes());
    h.resize(90, 0);
    std::fs::write(&huge, &h).unwrap();
    // Every reader of recordings, under a 1 GiB address-space limit: a clear refusal naming the
    // file (inspect: exit 2, unreadable; the others: exit 1), no allocation of what it declares.
    let (h, out) = (
        huge.display().to_string(),
        tmp("huge-out").display().to_string(),
    );
    for (cmd, code) in [
        (format!("inspect {h}"), 2),
        (format!("export {h} --channel x --npy {out}.npy"), 1),
        (format!("analyze {h}"), 1),
        (format!("decompose {h} --out {out}.npy"), 1),
        (
            format!("run --replay {h} --pace max --rig hugefile --out {out} --baseline {out}.json"),
            1,
        ),
    ] {
        let o = Command::new("sh")
            .arg("-c")
            .arg(format!(
                "ulimit -v 1048576; exec {} {cmd}",
                env!("CARGO_BIN_EXE_rotorwatch")
            ))
            .env("ROTORWATCH_LOG", "warn")
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(
            o.status.code(),
            Some(code),
            "{cmd}: a 90-byte file declaring 1 TiB: {err}"
        );
        assert!(
            err.contains("huge.mcap")
                && !err.contains("memory allocation")
                && !err.contains("panicked"),
            "{cmd}: {err}"
        );
    }
    // A chunk deleted whole: inspect names the gap it leaves and the data section's CRC.
    let noisy = tmp("noisy-del.mcap");
    let mut rng = rotorwatch::dsp::rng::Rng::new(3);
    write(
        &noisy,
        &(0..1200)
            .map(|k| {
                (
                    k as u64 * 125_000_000,
                    8192.0,
                    (0..1024).map(|_| rng.gaussian() as f32).collect(),
                )
            })
            .collect::<Vec<_>>(),
        true,
    );
    let b = std::fs::read(&noisy).unwrap();
    let chunks = chunk_offsets(&b);
    let (at, len) = chunks[chunks.len() / 2];
    let cut = tmp("deleted-chunk.mcap");
    std::fs::write(&cut, [&b[..at], &b[at + len..]].concat()).unwrap();
    let pr = problems(&cut);
    assert!(
        pr.iter().any(|p| p.contains("/rig/x: gap of"))
            && pr.iter().any(|p| p.contains("data section's CRC")),
        "{pr:?}"
    );
    // A truncated file still reports what it read before the cut, and every reader uses it.
    let j = inspect_json(&tmp("truncated.mcap"));
    let intact = j["channels"][0]["samples"].as_u64().unwrap();
    assert!(intact > 100_000, "{}", j["channels"]);
    let npy = tmp("truncated.npy");
    let o = bin()
        .args([
            "export",
            tmp("truncated.mcap").to_str().unwrap(),
            "--channel",
            "x",
            "--npy",
            npy.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        o.status.success()
            && err.contains(&format!("exporting the {intact} samples that read intact")),
        "{err}"
    );
    // An MCAP file with another schema.
    let p = tmp("other.mcap");
    let mut w = mcap::WriteOptions::new()
        .create(std::io::BufWriter::new(std::fs::File::create(&p).unwrap()))
        .unwrap();
    let s = w
        .add_schema("geometry_msgs/msg/Point", "ros2msg", b"float64 x")
        .unwrap();
    let c = w.add_channel(s, "/point", "cdr", &BTreeMap::new()).unwrap();
    w.write_to_known_channel(
        &mcap::records::MessageHeader {
            channel_id: c,
            sequence: 0,
            log_time: 0,
            publish_time: 0,
        },
        &[0, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0],
    )
    .unwrap();
    w.finish().unwrap();
    let pr = problems(&p);
    assert!(
        pr.iter()
            .any(|s| s.contains("/point has schema 'geometry_msgs/msg/Point'")),
        "{pr:?}"
    );
    // Export of an unknown channel names the ones there are.
    let o = bin()
        .args([
            "export",
            good.to_str().unwrap(),
            "--channel",
            "nope",
            "--csv",
            tmp("x.csv").to_str().unwrap(),
        ])
        .output()
        .unwrap();
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && e.contains("no channel 'nope'") && e.contains("/rig/x"),
        "{e}"
    );
}

/// Offsets of the chunk records (opcode 0x06) in an MCAP file's data section.
fn chunk_offsets(b: &[u8]) -> Vec<(usize, usize)> {
    let (mut i, mut out) = (8, Vec::new());
    while i + 9 <= b.len() && b[i] != 0x0F {
        let len = u64::from_le_bytes(b[i + 1..i + 9].try_into().unwrap()) as usize;
        if b[i] == 0x06 {
            out.push((i, 9 + len));
        }
        i += 9 + len;
    }
    out
}

#[test]
fn a_bit_flip_in_any_chunk_is_named_by_inspect_with_exit_1() {
    let p = tmp("noisy.mcap");
    let mut rng = rotorwatch::dsp::rng::Rng::new(9);
    let blocks: Vec<_> = (0..600)
        .map(|k| {
            (
                k as u64 * 125_000_000,
                8192.0,
                (0..1024).map(|_| rng.gaussian() as f32).collect(),
            )
        })
        .collect();
    write(&p, &blocks, true);
    let bytes = std::fs::read(&p).unwrap();
    let chunks = chunk_offsets(&bytes);
    assert!(chunks.len() >= 3, "{chunks:?}");
    for (k, &(at, len)) in chunks.iter().enumerate() {
        // A bit in the chunk's last quarter: inside its compressed records.
        let mut b = bytes.clone();
        b[at + len * 3 / 4] ^= 0x02;
        let q = tmp(&format!("noisy-flip{k}.mcap"));
        std::fs::write(&q, &b).unwrap();
        let j = inspect_json(&q);
        assert_eq!(j["verdict"], "problems", "chunk {k}: {j}");
        let named = j["problems"].as_array().unwrap().iter().any(|p| {
            p.as_str()
                .unwrap()
                .contains(&format!("byte {at}: a chunk fails"))
        });
        assert!(named, "chunk {k} at byte {at}: {}", j["problems"]);
    }
}

#[test]
fn kill_9_while_writing_loses_at_most_one_chunk() {
    let p = tmp("killed.mcap");
    // Ten hours of four channels take many seconds to write: kill the writer part-way.
    let mut child = bin()
        .args([
            "bench",
            "recording",
            "--minutes",
            "600",
            "--keep",
            p.to_str().unwrap(),
        ])
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Follow the writer's progress, then kill it (SIGKILL) once 2400 blocks per channel (5 min
    // of data) were handed to it.
    let mut lines = std::io::BufRead::lines(std::io::BufReader::new(child.stdout.take().unwrap()));
    let mut handed = 0u64;
    for line in lines.by_ref() {
        let line = line.unwrap();
        if let Some(n) = line
            .strip_prefix("written ")
            .and_then(|r| r.split(' ').next())
            .and_then(|n| n.parse::<u64>().ok())
        {
            handed = n;
            if n >= 2400 {
                break;
            }
        }
    }
    child.kill().unwrap();
    child.wait().unwrap();
    // Blocks handed over before the last report: a lower bound on what the writer had.
    let size = std::fs::metadata(&p).unwrap().len();
    let mut samples = 0u64;
    let mut next_seq = std::collections::BTreeMap::<String, u64>::new();
    let mut ended_with_error = false;
    for m in rotorwatch::recording::RawReader::open(&p).unwrap() {
        match m {
            Ok(rotorwatch::recording::RawMessage::Block { topic, block }) => {
                let want = next_seq.entry(topic.clone()).or_insert(0);
                assert_eq!(
                    block.sequence, *want,
                    "{topic}: blocks read back in order, none missing"
                );
                *want += 1;
                samples += block.samples.len() as u64;
            }
            Ok(_) => {}
            Err(_) => {
                ended_with_error = true;
                break;
            }
        }
    }
    assert!(
        ended_with_error,
        "a killed writer leaves an unfinished file"
    );
    // What is lost is the tail after the last complete record (opcode, u64 length, body): at
    // most the chunk being written (1 MiB of samples before compression).
    let bytes = std::fs::read(&p).unwrap();
    let mut end = 8; // magic
    while end + 9 <= bytes.len() {
        let len = u64::from_le_bytes(bytes[end + 1..end + 9].try_into().unwrap()) as usize;
        if end + 9 + len > bytes.len() {
            break;
        }
        end += 9 + len;
    }
    let tail = size as usize - end;
    // Data lost: what the writer had been handed but is not in a complete chunk. A 1 MiB chunk
    // holds 1 MiB / (4 bytes x 1024 samples + headers), about 63 blocks per channel of four.
    // The writer reports after every block; it may write a few more before the kill lands,
    // which this count misses, so the bound is checked with no margin.
    let read_blocks = samples / 1024 / 4;
    let lost_blocks = handed.saturating_sub(read_blocks);
    println!("handed {handed} blocks per channel, read back {read_blocks}; lost {lost_blocks} blocks per channel ({:.1} s); incomplete tail {tail} bytes", lost_blocks as f64 * 1024.0 / 8192.0);
    assert!(read_blocks > 1000, "read back only {read_blocks} blocks");
    assert!(
        lost_blocks <= 64,
        "lost {lost_blocks} blocks per channel, more than one chunk"
    );
}

/// Issue 45 item 3: no command writes onto one of its own inputs (the same file, or a link to
/// it), an existing output is replaced only with --force, and then whole.
#[test]
fn export_and_import_never_overwrite_their_inputs_and_replace_only_with_force() {
    let rec = tmp("own_input.mcap");
    write(&rec, &steady(3), true);
    let original = std::fs::read(&rec).unwrap();
    let refused = |args: &[&str], what: &str| {
        let o = bin().args(args).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && err.contains(what), "{args:?}: {err}");
    };
    let r = rec.to_str().unwrap();
    for flag in ["--csv", "--npy"] {
        refused(&["export", r, "--channel", "x", flag, r], "is the input");
        refused(
            &["export", r, "--channel", "x", flag, r, "--force"],
            "is the input",
        );
    }
    let link = tmp("own_input_link.mcap");
    let _ = std::fs::remove_file(&link);
    std::os::unix::fs::symlink(&rec, &link).unwrap();
    refused(
        &[
            "export",
            r,
            "--channel",
            "x",
            "--csv",
            link.to_str().unwrap(),
            "--force",
        ],
        "is the input",
    );
    assert_eq!(
        std::fs::read(&rec).unwrap(),
        original,
        "the recording is untouched"
    );
    // An existing output: refused without --force, replaced whole with it.
    let csv = tmp("own_out.csv");
    std::fs::write(&csv, "keep me\n").unwrap();
    let c = csv.to_str().unwrap();
    refused(&["export", r, "--channel", "x", "--csv", c], "pass --force");
    assert_eq!(std::fs::read_to_string(&csv).unwrap(), "keep me\n");
    let o = bin()
        .args(["export", r, "--channel", "x", "--csv", c, "--force"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = std::fs::read_to_string(&csv).unwrap();
    assert!(
        text.starts_with("time_s,value\n") && text.lines().count() > 3,
        "{text}"
    );
    // import onto its own CSV, and onto an existing recording.
    let src = tmp("own_in.csv");
    std::fs::write(&src, "x\n1.0\n2.0\n3.0\n4.0\n").unwrap();
    let s = src.to_str().unwrap();
    refused(
        &["import", s, "--input-rate", "8192", "-o", s, "--force"],
        "is the input",
    );
    assert_eq!(
        std::fs::read_to_string(&src).unwrap(),
        "x\n1.0\n2.0\n3.0\n4.0\n"
    );
    refused(
        &["import", s, "--input-rate", "8192", "-o", r],
        "pass --force",
    );
    assert_eq!(std::fs::read(&rec).unwrap(), original);
    let dir = rec.parent().unwrap();
    let partial = std::fs::read_dir(dir)
        .unwrap()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().ends_with(".partial"))
        .count();
    assert_eq!(partial, 0, "no temporary file is left behind");
}
