#!/usr/bin/env python3
"""CWT speed side by side: fCWT (PyPI fcwt, one thread, Morlet(2.0) = omega0 4 pi, log scales,
normalised) against `rotorwatch bench cwt`, 256 frequencies 5-2000 Hz over 32768 samples at
8192 Hz, plans built once, distinct windows, medians. fcwt needs Debian's libfftw3-single3.
fcwt with two threads spin-waits on a busy 2-core machine, so one thread is compared.

    .venv/bin/python tests/peers/bench_cwt_side_by_side.py [--windows 20]
"""
import argparse
import json
import os
import statistics
import subprocess
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--windows", type=int, default=20)
    a = ap.parse_args()
    import fcwt

    fs, n, nf = 8192.0, 32768, 256
    rng = np.random.default_rng(3)
    t = np.arange(n) / fs
    wins = [(np.sin(2 * np.pi * 33.3 * t + rng.uniform(0, 6)) + 0.3 * rng.standard_normal(n)).astype(np.float32) for _ in range(a.windows)]
    morl = fcwt.Morlet(2.0)
    scales = fcwt.Scales(morl, fcwt.FCWT_LOGSCALES, int(fs), 5.0, 2000.0, nf)
    f = fcwt.FCWT(morl, 1, False, True)
    out = np.zeros((nf, n), dtype=np.complex64)
    f.cwt(wins[0], scales, out)  # warm
    ts = []
    for w in wins:
        t0 = time.perf_counter()
        f.cwt(w, scales, out)
        ts.append(time.perf_counter() - t0)
    fc_ms = statistics.median(ts) * 1e3
    exe = os.path.join(ROOT, "target", "release", "rotorwatch")
    r = json.loads(subprocess.run([exe, "bench", "cwt", "--windows", str(a.windows), "--json"], check=True, capture_output=True, text=True).stdout)
    print(f"{'CWT, 256 log frequencies 5-2000 Hz, 32768 samples, one thread':<64} {'median ms':>9}")
    print(f"{'fCWT (complex output, no padding)':<64} {fc_ms:>9.1f}")
    print(f"{'256 inverse FFTs of 32768 f32 (rustfft), the floor':<64} {r['ifft_floor_ms']:>9.1f}")
    for row in r["results"]:
        print(f"{'rotorwatch magnitudes, pad ' + row['pad'] + ' (FFT length ' + str(row['fft_len']) + ')':<64} {row['median_ms']:>9.1f}")
    for row in r["results"]:
        print(f"ratio fCWT / rotorwatch pad {row['pad']}: {fc_ms / row['median_ms']:.2f}x")


if __name__ == "__main__":
    main()
