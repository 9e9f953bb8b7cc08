use super::*;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("rw-rec-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d.join(name)
}

/// Three sensors x `blocks` blocks of 1024 samples at 8192 Hz, and a speed channel.
fn write_run(path: &Path, blocks: u64) -> Vec<RawMessage> {
    let mut w = RawWriter::create(path).unwrap();
    let sensors = [
        ("disk2_x", "disk 2, horizontal", "m"),
        ("disk2_y", "disk 2, vertical", "m"),
        ("bearing_acc", "bearing 2 housing", "m/s^2"),
    ];
    let chans: Vec<_> = sensors
        .iter()
        .map(|(s, _, _)| {
            w.add_samples(&format!("/rig1/{s}"), &BTreeMap::new())
                .unwrap()
        })
        .collect();
    let speed = w.add_speed("/rig1/speed").unwrap();
    w.write_metadata(
        "run",
        BTreeMap::from([("rig".to_string(), "rig1".to_string())]),
    )
    .unwrap();
    let mut rng = crate::dsp::rng::Rng::new(4);
    let mut written = Vec::new();
    for seq in 0..blocks {
        let t0 = 1_000_000_000 + seq * 1024 * 1_000_000_000 / 8192;
        for (k, (s, loc, units)) in sensors.iter().enumerate() {
            let block = SampleBlock {
                sequence: seq,
                first_sample_time_ns: t0,
                sample_rate_hz: 8192.0,
                sensor: s.to_string(),
                location: loc.to_string(),
                units: units.to_string(),
                samples: (0..1024).map(|_| rng.gaussian() as f32).collect(),
            };
            w.write_block(chans[k], &block).unwrap();
            written.push(RawMessage::Block {
                topic: format!("/rig1/{s}"),
                block,
            });
        }
        let sp = SpeedSample {
            time_ns: t0,
            speed_rpm: 1998.0,
            keyphasor_times_ns: vec![t0 + 5, t0 + 30_030_030],
        };
        w.write_speed(speed, seq, &sp).unwrap();
        written.push(RawMessage::Speed {
            topic: "/rig1/speed".into(),
            speed: sp,
        });
    }
    w.finish().unwrap();
    written
}

#[test]
fn round_trip_gives_identical_samples_and_times() {
    let p = tmp("rt.mcap");
    let written = write_run(&p, 40);
    let read: Vec<RawMessage> = RawReader::open(&p).unwrap().map(|m| m.unwrap()).collect();
    assert_eq!(read, written);
}

#[test]
fn truncated_file_yields_complete_chunks_then_an_error() {
    let p = tmp("full.mcap");
    // About 4 MB of barely compressible samples: several 1 MiB chunks.
    let written = write_run(&p, 300);
    let bytes = std::fs::read(&p).unwrap();
    let cut = tmp("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).unwrap();
    let mut ok = Vec::new();
    let mut err = None;
    for m in RawReader::open(&cut).unwrap() {
        match m {
            Ok(m) => ok.push(m),
            Err(e) => {
                err = Some(e.to_string());
                break;
            }
        }
    }
    assert!(
        ok.len() > written.len() / 3 && ok.len() < written.len(),
        "read {} of {}",
        ok.len(),
        written.len()
    );
    assert_eq!(
        &ok[..],
        &written[..ok.len()],
        "what is read is what was written"
    );
    let e = err.expect("a truncated file ends with an error");
    assert!(e.contains("cut.mcap"), "{e}");
}

#[test]
fn not_mcap_and_missing_files_are_clear_errors() {
    let p = tmp("not.mcap");
    std::fs::write(&p, b"this is not an mcap file at all").unwrap();
    // Refused at open, saying what the file is.
    let e = RawReader::open(&p).err().unwrap().to_string();
    assert!(
        e.contains("not.mcap") && e.contains("not an MCAP file: it starts with \"this is \""),
        "{e}"
    );
    let empty = tmp("empty.mcap");
    std::fs::write(&empty, b"").unwrap();
    let e = RawReader::open(&empty).err().unwrap().to_string();
    assert!(e.contains("empty file (0 bytes)"), "{e}");
    let e = RawReader::open(&tmp("missing.mcap"))
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("missing.mcap"), "{e}");
}

/// Byte ranges of the chunk records' compressed `records` fields in an MCAP file.
fn chunk_payloads(bytes: &[u8]) -> Vec<std::ops::Range<usize>> {
    let u64_at = |i: usize| u64::from_le_bytes(bytes[i..i + 8].try_into().unwrap()) as usize;
    let u32_at = |i: usize| u32::from_le_bytes(bytes[i..i + 4].try_into().unwrap()) as usize;
    let (mut i, mut out) = (8, Vec::new());
    while i + 9 <= bytes.len() {
        let (op, len) = (bytes[i], u64_at(i + 1));
        if op == 0x06 {
            // start, end, uncompressed size (u64 each), uncompressed CRC (u32), compression
            // (u32 length + text), records (u64 length + bytes).
            let c = i + 9 + 24 + 4;
            let r = c + 4 + u32_at(c);
            out.push(r + 8..r + 8 + u64_at(r));
        }
        if op == 0x0F {
            break; // data end
        }
        i += 9 + len;
    }
    out
}

#[test]
fn a_flipped_bit_in_any_chunk_skips_that_chunk_names_it_and_reads_on() {
    let p = tmp("flip.mcap");
    let written = write_run(&p, 300);
    let bytes = std::fs::read(&p).unwrap();
    let chunks = chunk_payloads(&bytes);
    assert!(chunks.len() >= 3, "{} chunks", chunks.len());
    for (k, c) in chunks.iter().enumerate() {
        let mut bad = bytes.clone();
        // A bit in the middle of the chunk: raw f32 samples barely compress, so without a CRC
        // check this would decode as a changed sample.
        bad[(c.start + c.end) / 2] ^= 0x10;
        let q = tmp(&format!("flip{k}.mcap"));
        std::fs::write(&q, &bad).unwrap();
        let (mut before, mut after, mut errors) = (Vec::new(), Vec::new(), Vec::new());
        for m in RawReader::open(&q).unwrap() {
            match m {
                Ok(m) if errors.is_empty() => before.push(m),
                Ok(m) => after.push(m),
                Err(e) => errors.push(e),
            }
        }
        assert_eq!(errors.len(), 1, "chunk {k}: {errors:?}");
        assert!(
            !errors[0].ends_reading(),
            "chunk {k}: reading goes on past a damaged chunk"
        );
        let e = errors[0].to_string();
        assert!(
            e.contains(q.to_str().unwrap()) && e.contains("CRC"),
            "chunk {k}: {e}"
        );
        // What is read is exactly what was written, less one contiguous run: the chunk.
        assert_eq!(
            before,
            written[..before.len()],
            "chunk {k}: before the damage"
        );
        assert_eq!(
            after,
            written[written.len() - after.len()..],
            "chunk {k}: after the damage"
        );
        let lost = written.len() - before.len() - after.len();
        assert!(lost < written.len() / 2, "chunk {k}: {lost} messages lost");
        if lost > 0 {
            // Named from the message index after the chunk, with counts.
            let speed_lost = written[before.len()..before.len() + lost]
                .iter()
                .filter(|m| matches!(m, RawMessage::Speed { .. }))
                .count();
            assert!(
                e.contains("/rig1/disk2_x")
                    && e.contains(&format!("/rig1/speed {speed_lost} message(s)")),
                "chunk {k}: {e}"
            );
        } else {
            // The first chunk holds only the schemas and channels: they come from the summary.
            assert_eq!(k, 0, "chunk {k}: {e}");
        }
        if k + 1 < chunks.len() {
            assert!(!after.is_empty(), "chunk {k}: later chunks are read");
        }
    }
}

#[test]
fn a_damaged_record_length_resyncs_at_the_next_chunk() {
    let p = tmp("len.mcap");
    let written = write_run(&p, 300);
    let mut bytes = std::fs::read(&p).unwrap();
    let chunks = chunk_payloads(&bytes);
    // The second chunk's record length (opcode at 9 + 24 + 4 + 4 + 4 + 8 bytes before its
    // records: "zstd" names the compression) declares a terabyte.
    let op = chunks[1].start - 8 - 4 - 4 - 4 - 24 - 9;
    assert_eq!(bytes[op], 0x06);
    bytes[op + 1..op + 9].copy_from_slice(&(1u64 << 40).to_le_bytes());
    let q = tmp("len-bad.mcap");
    std::fs::write(&q, &bytes).unwrap();
    let all: Vec<_> = RawReader::open(&q).unwrap().collect();
    let errors: Vec<String> = all
        .iter()
        .filter_map(|m| m.as_ref().err().map(|e| e.to_string()))
        .collect();
    assert_eq!(errors.len(), 1, "{errors:?}");
    assert!(
        errors[0].contains(&format!("byte {op}"))
            && errors[0].contains("skipped to the next intact chunk"),
        "{}",
        errors[0]
    );
    let good: Vec<_> = all.into_iter().filter_map(Result::ok).collect();
    assert!(
        good.len() > written.len() / 2 && good.len() < written.len(),
        "{} of {}",
        good.len(),
        written.len()
    );
    assert_eq!(
        good.last(),
        written.last(),
        "the chunks after the damaged one are read"
    );
}

#[test]
fn a_declared_record_length_past_the_limit_is_an_error_not_an_allocation() {
    for declared in [1u64 << 40, u64::MAX, (MAX_RECORD_BYTES as u64) + 1] {
        let mut b = b"\x89MCAP0\r\n".to_vec();
        b.push(0x01); // header record
        b.extend_from_slice(&declared.to_le_bytes());
        b.resize(90, 0);
        let q = tmp("huge.mcap");
        std::fs::write(&q, &b).unwrap();
        let got: Vec<_> = RawReader::open(&q).unwrap().collect();
        assert_eq!(got.len(), 1, "one error, then the end");
        let e = got[0].as_ref().unwrap_err().to_string();
        assert!(e.contains("huge.mcap"), "{declared}: {e}");
    }
}
