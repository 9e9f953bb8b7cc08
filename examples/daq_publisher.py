"""Publish live frames to a rotorwatch daemon with the iceoryx2 package (PyPI iceoryx2 0.10).

A stand-in for an acquisition process: it reads a CSV (one column per channel, a header line of
channel names), a WAV or a NumPy .npy ([channels, samples] or [samples, channels]) file and
publishes it at real time as `rotorwatch::FrameV1` frames on rotorwatch/<rig>/frames, which a
daemon with `source.kind = "live"` (or `rotorwatch run --live`) analyses. The layout is a public
contract, documented field by field in src/ipc/mod.rs and the README. With a vendor SDK, replace
`frames()` with the SDK's read loop: each call gives `samples` values of every channel.

    python examples/daq_publisher.py FILE --rate 8192 [--rig rig1] [--units m] [--rpm 2000]
        [--frame-samples 1024] [--speedup 1] [--wait-s S]
"""
import argparse
import os
import csv
import ctypes
import sys
import time
import wave

import numpy as np
import iceoryx2 as iox2

NAME_LEN = 32
UNITS_LEN = 16
MAX_CHANNELS = 32
MAX_FRAME_KEYPHASOR = 256
FRAME_VERSION = 1
FRAME_SENT = 1
FRAME_HELLO = 2


class FrameV1(ctypes.Structure):
    """Mirror of rotorwatch::ipc::FrameHeader (#[repr(C)], 4656 bytes)."""

    _fields_ = [
        ("version", ctypes.c_uint32),
        ("channels", ctypes.c_uint32),
        ("samples", ctypes.c_uint32),
        ("keyphasor_count", ctypes.c_uint32),
        ("sequence", ctypes.c_uint64),
        ("first_sample_time_ns", ctypes.c_uint64),
        ("rate_hz", ctypes.c_double),
        ("speed_rpm", ctypes.c_double),
        ("keyphasor_ns", ctypes.c_uint64 * MAX_FRAME_KEYPHASOR),
        ("channel_names", (ctypes.c_uint8 * NAME_LEN) * MAX_CHANNELS),
        ("units", (ctypes.c_uint8 * UNITS_LEN) * MAX_CHANNELS),
        ("locations", (ctypes.c_uint8 * NAME_LEN) * MAX_CHANNELS),
    ]

    @staticmethod
    def type_name() -> str:
        return "rotorwatch::FrameV1"


assert ctypes.sizeof(FrameV1) == 4656


def put(field, text: str, width: int) -> None:
    raw = text.encode("utf-8")[:width]
    ctypes.memmove(field, raw + b"\0" * (width - len(raw)), width)


def load(path: str, rate: float):
    """(names, rate, data [channels, samples] float32) of a CSV, WAV or .npy file."""
    if path.endswith(".npy"):
        a = np.load(path).astype(np.float32)
        a = a if a.shape[0] <= MAX_CHANNELS else a.T
        return [f"ch{k}" for k in range(a.shape[0])], rate, a
    if path.endswith(".wav"):
        with wave.open(path) as w:
            n, c, width = w.getnframes(), w.getnchannels(), w.getsampwidth()
            kind = {2: np.int16, 4: np.int32}[width]
            a = np.frombuffer(w.readframes(n), dtype=kind).reshape(-1, c).T.astype(np.float32)
            return [f"ch{k}" for k in range(c)], float(w.getframerate()), a / np.iinfo(kind).max
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    names = rows[0]
    return names, rate, np.array(rows[1:], dtype=np.float32).T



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
    ap.add_argument("file")
    ap.add_argument("--rate", type=float, default=8192.0, help="sample rate, Hz (CSV, .npy)")
    ap.add_argument("--rig", default="rig1")
    ap.add_argument("--units", default="m", help="units of every channel (m, m/s^2, g)")
    ap.add_argument("--rpm", type=float, default=0.0, help="shaft speed, rpm (0: unknown)")
    ap.add_argument("--frame-samples", type=int, default=1024)
    ap.add_argument("--speedup", type=float, default=1.0)
    ap.add_argument("--wait-s", type=float, default=0.0, help="give up without a subscriber (0: wait forever)")
    args = ap.parse_args()
    names, rate, data = load(args.file, args.rate)
    channels, total = data.shape
    if not 1 <= channels <= MAX_CHANNELS:
        print(f"{args.file}: {channels} channels (1..{MAX_CHANNELS} allowed)", file=sys.stderr)
        return 2

    iox2.set_log_level_from_env_or(iox2.LogLevel.Error)
    node = node_builder().signal_handling_mode(iox2.SignalHandlingMode.Disabled).create(iox2.ServiceType.Ipc)
    name = f"rotorwatch/{args.rig}/frames"
    # The QoS must match the daemon's (src/ipc/mod.rs, frame_service).
    service = (
        node.service_builder(iox2.ServiceName.new(name))
        .publish_subscribe(iox2.Slice[ctypes.c_float])
        .user_header(FrameV1)
        .max_publishers(2)
        .max_subscribers(4)
        .subscriber_max_buffer_size(64)
        .subscriber_max_borrowed_samples(2)
        .history_size(0)
        .enable_safe_overflow(True)
        .open_or_create()
    )
    publisher = service.publisher_builder().initial_max_slice_len(channels * args.frame_samples).create()
    events = node.service_builder(iox2.ServiceName.new(name)).event().max_notifiers(4).max_listeners(24).open_or_create()
    notifier = events.notifier_builder().create()
    ready = node.service_builder(iox2.ServiceName.new(name + "/ready")).event().max_notifiers(4).max_listeners(24).open_or_create().listener_builder().create()

    # Hello until the daemon has connected to this publisher (no frame is lost at start).
    t_wait = time.monotonic()
    said = False
    while True:
        notifier.notify_with_custom_event_id(iox2.EventId.new(FRAME_HELLO))
        if ready.timed_wait(iox2.Duration.from_millis(100)):
            break
        if not said:
            print(f"waiting for a subscriber of {name}", file=sys.stderr)
            said = True
        if args.wait_s > 0 and time.monotonic() - t_wait > args.wait_s:
            print(f"no subscriber of {name} after {args.wait_s} s", file=sys.stderr)
            return 1

    header = FrameV1()
    header.version = FRAME_VERSION
    header.channels = channels
    header.rate_hz = rate
    header.speed_rpm = args.rpm
    for k, n in enumerate(names):
        put(header.channel_names[k], n, NAME_LEN)
        put(header.units[k], args.units, UNITS_LEN)
    epoch0 = time.time_ns()
    start = time.monotonic()
    seq = 0
    for first in range(0, total - args.frame_samples + 1, args.frame_samples):
        block = np.ascontiguousarray(data[:, first : first + args.frame_samples])
        due = (first + args.frame_samples) / rate / args.speedup
        wait = due - (time.monotonic() - start)
        if wait > 0:
            time.sleep(wait)
        header.sequence = seq
        header.samples = args.frame_samples
        header.first_sample_time_ns = epoch0 + round(first / rate * 1e9)
        sample = publisher.loan_slice_uninit(block.size)
        ctypes.memmove(sample.user_header(), ctypes.byref(header), ctypes.sizeof(FrameV1))
        ctypes.memmove(sample.payload().as_ptr(), block.ctypes.data, block.nbytes)
        sample.assume_init().send()
        notifier.notify_with_custom_event_id(iox2.EventId.new(FRAME_SENT))
        seq += 1
    print(f"published {seq} frames", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
