"""Peer for benches/condition_vs_scipy.rs: the same EMG chain in scipy, one core.

    python3 condition_scipy.py data.f64 channels samples fs out.f64

Reads channels x samples little-endian doubles, runs per channel: mean removal, 4th-order
20-450 Hz Butterworth band-pass (sosfiltfilt, odd padding), full-wave rectification, 4th-order
6 Hz low-pass (sosfiltfilt, even padding); writes the envelopes and prints
`scipy_seconds <s>` (chain only, not I/O; best of at least three runs and one second) and the versions.
"""
import sys
import time

import numpy as np
import scipy
from scipy import signal

path, channels, samples, fs, out = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), float(sys.argv[4]), sys.argv[5]
x = np.fromfile(path, dtype="<f8").reshape(channels, samples)
band = signal.butter(4, [20.0, 450.0], btype="bandpass", output="sos", fs=fs)
low = signal.butter(4, 6.0, btype="lowpass", output="sos", fs=fs)
best = float("inf")
# Best of at least three runs and one second, as the Rust side times itself.
runs, started = 0, time.perf_counter()
while runs < 3 or time.perf_counter() - started < 1.0:
    start = time.perf_counter()
    env = np.empty_like(x)
    for c in range(channels):
        y = signal.sosfiltfilt(band, x[c] - x[c].mean())
        env[c] = signal.sosfiltfilt(low, np.abs(y), padtype="even")
    best = min(best, time.perf_counter() - start)
    runs += 1
elapsed = best
env.astype("<f8").tofile(out)
print(f"scipy {scipy.__version__}, numpy {np.__version__}")
print(f"scipy_seconds {elapsed:.4f}")
