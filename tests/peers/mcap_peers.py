#!/usr/bin/env python3
"""MCAP interop with the Python mcap library and mcap-ros2-support.

    mcap_peers.py decode FILE.mcap OUT_DIR   # decode our recording with the ROS 2 decoder alone,
                                            # write per topic the samples (f32 .npy) and the
                                            # block headers (JSON) for the Rust test to compare
    mcap_peers.py write FILE.mcap            # write a recording with Python's ros2 writer, using
                                            # our schemas, for the Rust reader

The Python writer's content is deterministic: 2 sensors x 10 blocks of 512 samples,
samples[i] = 1e-6 * sin(0.01 * (block * 512 + i) + k) for sensor k.
"""
import json
import os
import sys

import numpy as np
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory


def decode(path, out):
    os.makedirs(out, exist_ok=True)
    topics = {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, message, msg in reader.iter_decoded_messages():
            t = topics.setdefault(channel.topic, {"schema": schema.name, "headers": [], "samples": []})
            if schema.name == "rotorwatch_msgs/msg/SampleBlock":
                t["headers"].append({"sequence": msg.sequence, "first_sample_time_ns": msg.first_sample_time_ns, "sample_rate_hz": msg.sample_rate_hz,
                                     "sensor": msg.sensor, "location": msg.location, "units": msg.units, "log_time": message.log_time})
                t["samples"].append(np.asarray(msg.samples, dtype=np.float32))
            else:
                t["headers"].append({"time_ns": msg.time_ns, "speed_rpm": msg.speed_rpm, "keyphasor_times_ns": list(msg.keyphasor_times_ns)})
    summary = {}
    for i, (topic, t) in enumerate(sorted(topics.items())):
        if t["samples"]:
            np.save(os.path.join(out, f"topic{i}.npy"), np.concatenate(t["samples"]))
        summary[topic] = {"schema": t["schema"], "headers": t["headers"], "npy": f"topic{i}.npy" if t["samples"] else None}
    with open(os.path.join(out, "decoded.json"), "w") as f:
        json.dump(summary, f)
    print(f"decoded {sum(len(t['headers']) for t in topics.values())} messages on {len(topics)} topics from {path}")


def write(path):
    from mcap_ros2.writer import Writer

    here = os.path.dirname(os.path.abspath(__file__))
    sys.path.insert(0, here)
    schemas = {}
    # Our schema texts, read from the Rust source so there is one definition.
    src = open(os.path.join(here, "..", "..", "src", "recording", "mod.rs")).read()
    for name, const in [("rotorwatch_msgs/msg/SampleBlock", "SAMPLE_BLOCK_SCHEMA"), ("rotorwatch_msgs/msg/Speed", "SPEED_SCHEMA")]:
        body = src.split(f"pub const {const}: &str = \"\\\n", 1)[1].split("\";", 1)[0]
        schemas[name] = body
    with open(path, "wb") as f:
        w = Writer(f)
        block = w.register_msgdef("rotorwatch_msgs/msg/SampleBlock", schemas["rotorwatch_msgs/msg/SampleBlock"])
        for b in range(10):
            for k in range(2):
                t0 = 5_000_000_000 + b * 512 * 1_000_000_000 // 4096
                n = np.arange(b * 512, (b + 1) * 512)
                samples = (1e-6 * np.sin(0.01 * n + k)).astype(np.float32)
                w.write_message(f"/py/s{k}", block, {"sequence": b, "first_sample_time_ns": t0, "sample_rate_hz": 4096.0, "sensor": f"s{k}",
                                                     "location": "python", "units": "m", "samples": samples.tolist()}, log_time=t0, publish_time=t0, sequence=b)
        w.finish()
    print(f"wrote {path} with Python's mcap ros2 writer")


if __name__ == "__main__":
    if sys.argv[1] == "decode":
        decode(sys.argv[2], sys.argv[3])
    elif sys.argv[1] == "write":
        write(sys.argv[2])
    else:
        sys.exit("usage: mcap_peers.py decode FILE OUT_DIR | write FILE")
