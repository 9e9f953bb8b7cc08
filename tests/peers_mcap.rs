//! Our MCAP recordings against the Python mcap library with mcap-ros2-support: it decodes our
//! files with the ROS 2 decoder alone and gets identical samples; we read a file its writer made.

mod common;

use std::collections::BTreeMap;

use rotorwatch::recording::{RawMessage, RawReader, RawWriter, SampleBlock, SpeedSample};

fn tmp(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("rw-peers-mcap-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d.join(name)
}

#[test]
fn python_decodes_our_recording_identically() {
    let Some(py) = common::peer_python_or_skip("python_decodes_our_recording_identically") else {
        return;
    };
    let file = tmp("ours.mcap");
    let mut w = RawWriter::create(&file).unwrap();
    let x = w.add_samples("/rig1/disk2_x", &BTreeMap::new()).unwrap();
    let sp = w.add_speed("/rig1/speed").unwrap();
    let mut rng = rotorwatch::dsp::rng::Rng::new(11);
    let mut all = Vec::new();
    let mut blocks = Vec::new();
    for seq in 0..25u64 {
        let samples: Vec<f32> = (0..1024).map(|_| (1e-6 * rng.gaussian()) as f32).collect();
        all.extend_from_slice(&samples);
        let b = SampleBlock {
            sequence: seq,
            first_sample_time_ns: 7 + seq * 125_000_000,
            sample_rate_hz: 8192.0,
            sensor: "disk2_x".into(),
            location: "disk 2, horizontal".into(),
            units: "m".into(),
            samples,
        };
        w.write_block(x, &b).unwrap();
        blocks.push(b);
        w.write_speed(
            sp,
            seq,
            &SpeedSample {
                time_ns: 7 + seq * 125_000_000,
                speed_rpm: 1998.5,
                keyphasor_times_ns: vec![seq, seq + 1],
            },
        )
        .unwrap();
    }
    w.finish().unwrap();
    let out = tmp("decoded");
    let st = std::process::Command::new(&py)
        .arg(common::root().join("tests/peers/mcap_peers.py"))
        .args(["decode", file.to_str().unwrap(), out.to_str().unwrap()])
        .status()
        .unwrap();
    assert!(st.success(), "mcap_peers.py decode failed");
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("decoded.json")).unwrap()).unwrap();
    let t = &j["/rig1/disk2_x"];
    assert_eq!(t["schema"], "rotorwatch_msgs/msg/SampleBlock");
    let headers = t["headers"].as_array().unwrap();
    assert_eq!(headers.len(), blocks.len());
    for (h, b) in headers.iter().zip(&blocks) {
        assert_eq!(h["sequence"].as_u64().unwrap(), b.sequence);
        assert_eq!(
            h["first_sample_time_ns"].as_u64().unwrap(),
            b.first_sample_time_ns
        );
        assert_eq!(h["log_time"].as_u64().unwrap(), b.first_sample_time_ns);
        assert_eq!(h["sample_rate_hz"].as_f64().unwrap(), 8192.0);
        assert_eq!(
            (
                h["sensor"].as_str().unwrap(),
                h["location"].as_str().unwrap(),
                h["units"].as_str().unwrap()
            ),
            ("disk2_x", "disk 2, horizontal", "m")
        );
    }
    let decoded = rotorwatch::sigfile::read_npy(&out.join(t["npy"].as_str().unwrap()))
        .unwrap()
        .1;
    assert_eq!(decoded.len(), all.len());
    assert!(
        decoded.iter().zip(&all).all(|(a, b)| *a == *b as f64),
        "samples differ"
    );
    let s = &j["/rig1/speed"]["headers"];
    assert_eq!(s.as_array().unwrap().len(), 25);
    assert_eq!(s[3]["speed_rpm"].as_f64().unwrap(), 1998.5);
    assert_eq!(s[3]["keyphasor_times_ns"], serde_json::json!([3, 4]));
}

#[test]
fn we_read_a_recording_written_by_python() {
    let Some(py) = common::peer_python_or_skip("we_read_a_recording_written_by_python") else {
        return;
    };
    let file = tmp("python.mcap");
    let st = std::process::Command::new(&py)
        .arg(common::root().join("tests/peers/mcap_peers.py"))
        .args(["write", file.to_str().unwrap()])
        .status()
        .unwrap();
    assert!(st.success(), "mcap_peers.py write failed");
    let msgs: Vec<RawMessage> = RawReader::open(&file)
        .unwrap()
        .map(|m| m.unwrap())
        .collect();
    assert_eq!(msgs.len(), 20);
    for m in &msgs {
        let RawMessage::Block { topic, block } = m else {
            panic!("unexpected {m:?}")
        };
        let k: usize = topic.strip_prefix("/py/s").unwrap().parse().unwrap();
        assert_eq!(block.samples.len(), 512);
        assert_eq!(block.sample_rate_hz, 4096.0);
        for (i, v) in block.samples.iter().enumerate() {
            let n = block.sequence as usize * 512 + i;
            // numpy's and Rust's sin may differ in the last bit: one f32 ulp of slack.
            let want = (1e-6 * (0.01 * n as f64 + k as f64).sin()) as f32;
            assert!(
                (v - want).abs() <= f32::EPSILON * want.abs(),
                "{topic} block {} sample {i}: {v} vs {want}",
                block.sequence
            );
        }
    }
}
