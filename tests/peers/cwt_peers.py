#!/usr/bin/env python3
"""CWT cross-check fixtures against PyWavelets (cmor8.0-1.0, method 'fft').

    .venv/bin/python tests/peers/cwt_peers.py fixtures      # regenerate the committed fixture
    .venv/bin/python tests/peers/cwt_peers.py live OUT_DIR  # the same, into OUT_DIR (CI)

Signal: 4 s at 2048 Hz, a linear chirp 20-400 Hz (amplitude 1) plus tones at 50 Hz (0.5) and
300 Hz (0.3). 48 log-spaced frequencies 10-500 Hz, scale = C fs / f. PyWavelets is L2-normalised
(|W| grows with sqrt(scale)) and zero-pads; the Rust test maps |W_ours| = 2 |W_pywt| / sqrt(scale)
and zero-pads its own input the same way. PyWavelets also convolves with the integrated wavelet
and differentiates with np.diff, which is a one-sample box filter on the signal,
|sinc(pi f / fs)| (0.4 % low at 100 Hz here, 9 % at 480 Hz): the Rust test applies the same box
to its input. This script checks the mapping, box included, on unit cosines.
PyWavelets' defaults are too coarse for a 1e-3 comparison at 1 % of the maximum: it samples the
integrated wavelet on 2^precision points and resamples it per scale by truncated indices, a time
jitter whose spurious response is about 1e-4 of the signal's amplitude at precision 18 and near
1e-2 at the default 12. Precision 24 lowers it below 1e-5, and the wavelet is taken on +-16
(envelope exp(-32)) instead of +-8 (exp(-8)): the same Gaussian, computed accurately. Measured
on this signal: worst difference 6.6e-3 at precision 18, 1.1e-3 at 22, 4.8e-4 at 24.
PyWavelets samples the wavelet on a grid from its lower bound, so each row comes out delayed by
a fraction of a sample that depends on the scale; harmless for tones, visible on a chirp. Each
row's delay is measured here from PyWavelets' own response to a unit impulse (the phase of psi at
the impulse) and recorded, and the Rust test delays its rows by the same amounts.
"""
import json
import os
import sys

import numpy as np
import pywt

FS = 2048.0
N = 8192
WAVELET = "cmor8.0-1.0"
PRECISION = 24
BOUND = 16.0


def wavelet():
    w = pywt.ContinuousWavelet(WAVELET)
    w.lower_bound, w.upper_bound = -BOUND, BOUND
    return w
HERE = os.path.dirname(os.path.abspath(__file__))


def signal():
    t = np.arange(N) / FS
    chirp = np.sin(2 * np.pi * (20 * t + 0.5 * (400 - 20) / 4.0 * t ** 2))
    return chirp + 0.5 * np.sin(2 * np.pi * 50 * t + 0.3) + 0.3 * np.sin(2 * np.pi * 300 * t + 1.1)


def main():
    mode = sys.argv[1] if len(sys.argv) > 1 else "fixtures"
    out = os.path.join(HERE, "fixtures") if mode == "fixtures" else sys.argv[2]
    os.makedirs(out, exist_ok=True)
    freqs = np.geomspace(10.0, 500.0, 48)
    scales = 1.0 * FS / freqs  # C = 1
    # The normalisation mapping, box included, checked on unit cosines (mid-window values).
    t = np.arange(N) / FS
    worst = 0.0
    for f in (10.0, 100.0, 480.0):
        s = FS / f
        c, _ = pywt.cwt(np.cos(2 * np.pi * f * t), [s], wavelet(), sampling_period=1 / FS, method="fft", precision=PRECISION)
        box = np.sinc(f / FS)  # numpy's sinc is sin(pi x) / (pi x)
        mapped = 2 * np.abs(c[0, N // 2]) / np.sqrt(s) / box
        worst = max(worst, abs(mapped - 1))
    assert worst < 1e-3, f"mapping 2|W| / (sqrt(s) sinc(f/fs)) is off by {worst} on unit cosines"
    mapped = 1.0 + worst
    x = signal()
    coefs, f_out = pywt.cwt(x, scales, wavelet(), sampling_period=1 / FS, method="fft", precision=PRECISION)
    assert np.allclose(f_out, freqs, rtol=1e-9), "pywt frequencies differ from the grid"
    # Per-row delay in samples, from the impulse response: W(b) ~ psi((b - n0 - tau) / s).
    imp = np.zeros(N)
    imp[N // 2] = 1.0
    ci, _ = pywt.cwt(imp, scales, wavelet(), sampling_period=1 / FS, method="fft", precision=PRECISION)
    delays = [float(-np.angle(ci[k, N // 2]) * scales[k] / (2 * np.pi)) for k in range(len(scales))]
    np.save(os.path.join(out, "cwt_signal.npy"), x)
    np.save(os.path.join(out, "cwt_pywt_abs.npy"), np.abs(coefs).astype(np.float32))
    with open(os.path.join(out, "cwt_pywt.json"), "w") as f:
        json.dump({"fs_hz": FS, "wavelet": WAVELET, "freqs_hz": freqs.tolist(), "scales": scales.tolist(), "delays_samples": delays,
                   "pywt_version": pywt.__version__, "precision": PRECISION, "bounds": [-BOUND, BOUND], "unit_cosine_mapped": float(mapped)}, f, indent=2)
    print(f"{mode}: PyWavelets {pywt.__version__} CWT of {N} samples x {len(freqs)} rows written to {out}")


if __name__ == "__main__":
    main()
