#!/usr/bin/env python3
"""Cross-check fixtures for rotorwatch's EMD and CEEMDAN against PyEMD and emd.

Regenerate the committed fixtures (takes about 5 minutes: PyEMD's CEEMDAN with I = 100 is slow):
    .venv/bin/python tests/peers/emd_peers.py fixtures
Live EMD check used by the Rust peer test (a few seconds):
    .venv/bin/python tests/peers/emd_peers.py live OUT_DIR

The test window is the foundation issue's: 4 s at 8192 Hz, 1X = 33.3 Hz with 1X..4X amplitudes
1.0, 0.3, 0.1, 0.05, decaying bursts near 1.2 kHz repeating at about 120 Hz (amplitude 0.2), an
amplitude-modulated 350 Hz resonance (0.1) and white noise at 20 dB SNR against the rotor part.

Settings are matched, not defaulted: EMD uses exactly 10 sifts per IMF (PyEMD FIXE=10, emd
stop_method='fixed'), cubic splines and Rilling-style mirroring of 2 extrema (the default of
both). CEEMDAN uses eps0 = 0.2 explicitly (PyEMD's default is 0.005) and I = 100; emd needs
max_imfs (its complete_ensemble_sift fails without it when a stage outruns the noise modes).
"""
import json
import os
import sys
import time

import numpy as np

FS = 8192.0
N = 32768
F1 = 33.3
ORDERS = [1.0, 0.3, 0.1, 0.05]
HERE = os.path.dirname(os.path.abspath(__file__))
FIX = os.path.join(HERE, "fixtures")


def rotor_window(seed=2026):
    rng = np.random.default_rng(seed)
    t = np.arange(N) / FS
    phases = rng.uniform(0, 2 * np.pi, 4)
    rotor = sum(a * np.sin(2 * np.pi * (k + 1) * F1 * t + phases[k]) for k, a in enumerate(ORDERS))
    period = FS / 120.0
    starts = np.arange(0, N + period, period) + rng.uniform(-0.05, 0.05, int(N / period) + 2)[: len(np.arange(0, N + period, period))] * period
    bursts = np.zeros(N)
    ph = rng.uniform(0, 2 * np.pi)
    for s in starts:
        i0 = int(np.ceil(s))
        if i0 >= N:
            break
        dt = (np.arange(i0, N) - s) / FS
        seg = dt < 0.02
        bursts[i0:][seg] += 0.2 * np.exp(-600 * dt[seg]) * np.sin(2 * np.pi * 1200 * dt[seg] + ph)
    res = 0.1 * (1 + 0.5 * np.sin(2 * np.pi * 2 * t + rng.uniform(0, 2 * np.pi))) * np.sin(2 * np.pi * 350 * t)
    noise_sd = np.sqrt(np.mean(rotor ** 2) / 10 ** (20 / 10))
    x = rotor + bursts + res + noise_sd * rng.standard_normal(N)
    return x, rotor


def tone_amp(x, f):
    t = np.arange(len(x)) / FS
    a = np.column_stack([np.sin(2 * np.pi * f * t), np.cos(2 * np.pi * f * t)])
    c, *_ = np.linalg.lstsq(a, x, rcond=None)
    return float(np.hypot(*c))


def peak_hz(m):
    p = np.abs(np.fft.rfft(m - m.mean())) ** 2
    return float(np.argmax(p[1:]) + 1) * FS / len(m)


def band_sum(imfs):
    chosen = [i for i, m in enumerate(imfs) if 0.5 * F1 <= peak_hz(m) <= 4.5 * F1]
    s = np.sum([imfs[i] for i in chosen], axis=0) if chosen else np.zeros(N)
    return s, chosen


def emd_peers(x):
    from PyEMD import EMD
    import emd

    pe = EMD(FIXE=10, nbsym=2, spline_kind="cubic", extrema_detection="simple")
    pyemd_imfs = pe.emd(x, max_imf=5)[:5]
    emd_imfs = emd.sift.sift(x, max_imfs=5, imf_opts={"stop_method": "fixed", "max_iters": 10}).T[:5]
    return np.asarray(pyemd_imfs), np.asarray(emd_imfs)


def write_npy(name, arr, out):
    np.save(os.path.join(out, name), np.ascontiguousarray(arr))


def main():
    mode = sys.argv[1] if len(sys.argv) > 1 else "fixtures"
    if mode == "live":
        out = sys.argv[2]
        os.makedirs(out, exist_ok=True)
        x = np.load(os.path.join(FIX, "rotor_window.npy"))
        a, b = emd_peers(x)
        write_npy("pyemd_emd_fixed10.npy", a, out)
        write_npy("emd_sift_fixed10.npy", b, out)
        print(f"live: PyEMD and emd EMD of the committed window written to {out}")
        return
    os.makedirs(FIX, exist_ok=True)
    x, rotor = rotor_window()
    write_npy("rotor_window.npy", x, FIX)
    write_npy("rotor_window_rotor.npy", rotor, FIX)
    a, b = emd_peers(x)
    write_npy("pyemd_emd_fixed10.npy", a.astype(np.float32), FIX)
    write_npy("emd_sift_fixed10.npy", b.astype(np.float32), FIX)
    summary = {"fs_hz": FS, "speed_hz": F1, "orders": ORDERS, "peers": {}}
    import PyEMD
    import emd

    summary["versions"] = {"PyEMD": getattr(PyEMD, "__version__", "?"), "emd": emd.__version__, "numpy": np.__version__}
    t0 = time.time()
    out = emd.sift.complete_ensemble_sift(x, nensembles=100, ensemble_noise=0.2, max_imfs=7, noise_seed=1)
    imfs = (out[0] if isinstance(out, tuple) else out).T
    t_emd = time.time() - t0
    t0 = time.time()
    from PyEMD import CEEMDAN

    ce = CEEMDAN(trials=100, epsilon=0.2, parallel=False, seed=1)
    pimfs = ce.ceemdan(x)
    t_py = time.time() - t0
    for name, im, secs in [("emd.complete_ensemble_sift", imfs, t_emd), ("PyEMD.CEEMDAN", pimfs, t_py)]:
        s, chosen = band_sum(list(im))
        a1, a2 = tone_amp(s, F1), tone_amp(s, 2 * F1)
        summary["peers"][name] = {
            "imfs": len(im), "band_imfs": chosen, "amp_1x": a1, "amp_2x": a2,
            "err_1x": abs(a1 / ORDERS[0] - 1), "err_2x": abs(a2 / ORDERS[1] - 1),
            "corr_rotor": float(np.corrcoef(s, rotor)[0, 1]), "seconds": secs,
        }
        write_npy(f"band_sum_{name.split('.')[0].lower()}.npy", s.astype(np.float32), FIX)
    with open(os.path.join(FIX, "ceemdan_peers.json"), "w") as f:
        json.dump(summary, f, indent=2)
    print(json.dumps(summary, indent=2))


if __name__ == "__main__":
    main()
