"""Receive rotorwatch alerts in Python with the iceoryx2 package (PyPI iceoryx2 0.10).

The daemon publishes `rotorwatch::AlertV2` samples on the service rotorwatch/<rig>/alert (see
src/ipc/mod.rs for the layout; it is a public contract) and notifies an event service of the same
name after each. This script waits for the service, then prints each alert as one JSON line.

    python examples/alerts_consumer.py --rig rig1 [--count N] [--wait-s S]
"""
import argparse
import os
import ctypes
import json
import sys
import time
from pathlib import Path

import iceoryx2 as iox2

# The vocabulary and the payload's layout, generated from the Rust tables (a test keeps the
# file equal to them): kinds, levels, defect and cause codes, the struct's fields.
VOCAB = json.loads(Path(__file__).with_name("alert_vocabulary.json").read_text())
PAYLOAD = VOCAB["payload"]
ALERT_HISTORY = PAYLOAD["history"]
KINDS = {k["code"]: k for k in VOCAB["kinds"]}
LEVELS = {l["code"]: l["name"] for l in VOCAB["levels"]}
DEFECTS = {d["code"]: d["name"] for d in VOCAB["defects"]}
CAUSES = {c["code"]: c["name"] for c in VOCAB["causes"]}
CTYPES = {"uint64": ctypes.c_uint64, "double": ctypes.c_double, "uint8": ctypes.c_uint8}
TEXT = {"channel", "rig"}


class AlertV2(ctypes.Structure):
    """Mirror of rotorwatch::ipc::AlertMsg (#[repr(C)]), built from the vocabulary's layout."""

    _fields_ = [(n, CTYPES[t] * c if c > 1 else CTYPES[t]) for n, t, c in PAYLOAD["fields"]]

    @staticmethod
    def type_name() -> str:
        return PAYLOAD["type_name"]


assert ctypes.sizeof(AlertV2) == PAYLOAD["size"]


def text(b) -> str:
    return bytes(b).split(b"\0", 1)[0].decode("utf-8", "replace")


def decoded(a: AlertV2, name: str):
    """A payload field as the alert's JSON has it (codes as names, IMFs as a list)."""
    v = getattr(a, name)
    if name in TEXT:
        return text(v)
    if name == "kind":
        return KINDS.get(v, {"name": "unknown"})["name"]
    if name == "level":
        return LEVELS.get(v, "unknown")
    if name == "defect":
        return DEFECTS.get(v, "unknown")
    if name == "cause":
        return CAUSES.get(v, "unknown")
    if name == "voted":
        return bool(v)
    if name == "imfs":
        return list(v[: a.imf_count])
    return v


def as_json(a: AlertV2) -> dict:
    """The header and the fields the alert's kind fills, as far as the payload carries them."""
    carried = {n for n, _, _ in PAYLOAD["fields"]}
    kind = KINDS.get(a.kind, {"fields": []})
    names = [f for f in VOCAB["header_fields"] + kind["fields"] if f in carried]
    return {n: decoded(a, n) for n in names}


def node_builder():
    """A node builder with the daemon's iceoryx2 configuration: the file ROTORWATCH_IPC_CONFIG
    names (the daemon's private prefix and root, e.g. /run/rotorwatch/iceoryx2.toml), else
    iceoryx2's defaults."""
    b = iox2.NodeBuilder.new()
    path = os.environ.get("ROTORWATCH_IPC_CONFIG")
    if path:
        b = b.config(iox2.config.from_file(iox2.FilePath.new(path)))
    return b

def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rig", default="rig1")
    ap.add_argument("--count", type=int, default=0)
    ap.add_argument("--wait-s", type=float, default=0.0)
    args = ap.parse_args()
    iox2.set_log_level_from_env_or(iox2.LogLevel.Error)
    node = node_builder().create(iox2.ServiceType.Ipc)
    name = iox2.ServiceName.new(f"rotorwatch/{args.rig}/alert")
    start = time.monotonic()
    while True:
        try:
            service = (
                node.service_builder(name)
                .publish_subscribe(AlertV2)
                .history_size(ALERT_HISTORY)
                .subscriber_max_buffer_size(ALERT_HISTORY)
                .enable_safe_overflow(True)
                .open()
            )
            break
        except Exception:
            if args.wait_s and time.monotonic() - start > args.wait_s:
                print(f"no service rotorwatch/{args.rig}/alert after {args.wait_s} s", file=sys.stderr)
                return 1
            time.sleep(0.1)
    subscriber = service.subscriber_builder().create()
    listener = node.service_builder(name).event().open_or_create().listener_builder().create()
    print(f"listening on rotorwatch/{args.rig}/alert", file=sys.stderr, flush=True)
    n = 0
    while True:
        while True:
            sample = subscriber.receive()
            if sample is None:
                break
            print(json.dumps(as_json(sample.payload().contents)), flush=True)
            n += 1
            if args.count and n >= args.count:
                return 0
        listener.timed_wait(iox2.Duration.from_millis(200))


if __name__ == "__main__":
    sys.exit(main())
