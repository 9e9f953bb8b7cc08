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

import iceoryx2 as iox2

NAME_LEN = 32
ALERT_HISTORY = 256
KINDS = {1: "raised", 2: "cleared", 3: "not_ok", 4: "ok", 5: "learned", 6: "failed_window", 7: "bearing", 8: "learning", 9: "transient", 10: "depth"}
DEFECTS = {0: None, 1: "outer_race", 2: "inner_race", 3: "rolling_element", 4: "cage"}
CAUSES = {0: None, 1: "crack", 2: "misalignment", 3: "unbalance"}
LEVELS = {0: "learning", 1: "normal", 2: "alert", 3: "danger"}


class AlertV2(ctypes.Structure):
    """Mirror of rotorwatch::ipc::AlertMsg (#[repr(C)], 216 bytes)."""

    _fields_ = [
        ("sequence", ctypes.c_uint64),
        ("window_seq", ctypes.c_uint64),
        ("decision_time_ns", ctypes.c_uint64),
        ("data_time_ns", ctypes.c_uint64),
        ("start_s", ctypes.c_double),
        ("end_s", ctypes.c_double),
        ("rpm", ctypes.c_double),
        ("amp_1x", ctypes.c_double),
        ("amp_2x", ctypes.c_double),
        ("phase_2x_deg", ctypes.c_double),
        ("baseline_2x", ctypes.c_double),
        ("baseline_2x_phase_deg", ctypes.c_double),
        ("deviation", ctypes.c_double),
        ("radius", ctypes.c_double),
        ("ratio", ctypes.c_double),
        ("fft_2x", ctypes.c_double),
        ("imfs", ctypes.c_uint8 * 16),
        ("imf_count", ctypes.c_uint8),
        ("kind", ctypes.c_uint8),
        ("level", ctypes.c_uint8),
        ("voted", ctypes.c_uint8),
        ("defect", ctypes.c_uint8),
        ("cause", ctypes.c_uint8),
        ("_pad", ctypes.c_uint8 * 2),
        ("channel", ctypes.c_uint8 * NAME_LEN),
        ("rig", ctypes.c_uint8 * NAME_LEN),
    ]

    @staticmethod
    def type_name() -> str:
        return "rotorwatch::AlertV2"


assert ctypes.sizeof(AlertV2) == 216


def text(b) -> str:
    return bytes(b).split(b"\0", 1)[0].decode("utf-8", "replace")


def as_json(a: AlertV2) -> dict:
    return {
        "sequence": a.sequence, "rig": text(a.rig), "channel": text(a.channel), "voted": bool(a.voted),
        "kind": KINDS.get(a.kind, "unknown"), "level": LEVELS.get(a.level, "unknown"),
        "window_seq": a.window_seq, "decision_time_ns": a.decision_time_ns, "data_time_ns": a.data_time_ns, "start_s": a.start_s, "end_s": a.end_s, "rpm": a.rpm,
        "amp_1x": a.amp_1x, "amp_2x": a.amp_2x, "baseline_2x": a.baseline_2x,
        "deviation": a.deviation, "radius": a.radius, "ratio": a.ratio, "fft_2x": a.fft_2x,
        "imfs": list(a.imfs[: a.imf_count]), "defect": DEFECTS.get(a.defect, "unknown"),
        "cause": CAUSES.get(a.cause, "unknown"),
    }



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
