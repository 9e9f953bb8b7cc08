#!/usr/bin/env python3
"""Time CEEMDAN I = 100, eps0 = 0.2 on the same 32768-sample rotor window, side by side:
emd's complete_ensemble_sift (SD 0.1, its default rule), PyEMD's CEEMDAN with a small ensemble
(scaled to I = 100; its cost is linear in I), and rotorwatch under each stop rule on one and two
threads. Prints medians and ratios. Run from the repository root after `cargo build --release`:

    .venv/bin/python tests/peers/bench_side_by_side.py [--repeats 3] [--pyemd-trials 5]
"""
import argparse
import json
import os
import statistics
import subprocess
import tempfile
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))


def timed(fn, repeats):
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--pyemd-trials", type=int, default=5)
    ap.add_argument("--skip-emd", action="store_true")
    a = ap.parse_args()
    x = np.load(os.path.join(HERE, "fixtures", "rotor_window.npy"))
    tmp = tempfile.mkdtemp()
    f32 = os.path.join(tmp, "w.f32")
    x.astype("<f4").tofile(f32)
    rows = []
    if not a.skip_emd:
        import emd
        t = timed(lambda: emd.sift.complete_ensemble_sift(x, nensembles=100, ensemble_noise=0.2, max_imfs=7), 1)
        rows.append(("emd complete_ensemble_sift (SD 0.1), 1 process", t))
    from PyEMD import CEEMDAN
    k = a.pyemd_trials
    t = timed(lambda: CEEMDAN(trials=k, epsilon=0.2, parallel=False).ceemdan(x), 1) * 100 / k
    rows.append((f"PyEMD CEEMDAN (its Cauchy-type rule), I = {k} scaled to 100", t))
    exe = os.path.join(ROOT, "target", "release", "rotorwatch")
    ours = {}
    for stop in ["sd:0.1", "rilling", "snumber:4"]:
        for threads in [1, 2]:
            # Plan time is excluded: the plan is built once per daemon start.
            ts = []
            for _ in range(a.repeats):
                out = subprocess.run([exe, "decompose", f32, "--rate", "8192", "--stop", stop, "--threads", str(threads),
                                      "--json", "--out", os.path.join(tmp, "o.npy")], check=True, capture_output=True, text=True)
                ts.append(json.loads(out.stdout)["elapsed_s"]["decompose"])
            ours[(stop, threads)] = statistics.median(ts)
            rows.append((f"rotorwatch iceemdan {stop}, {threads} thread(s)", ours[(stop, threads)]))
    print(f"{'CEEMDAN, I = 100, eps0 = 0.2, 32768 samples':<66} {'median s':>9}")
    for name, t in rows:
        print(f"{name:<66} {t:>9.3f}")
    peer = {n: t for n, t in rows if not n.startswith("rotorwatch")}
    for n, t in peer.items():
        for (stop, threads), o in ours.items():
            if threads == 1:
                print(f"ratio {n.split(' (')[0]} / rotorwatch {stop} 1 thread: {t / o:.1f}x")


if __name__ == "__main__":
    main()
