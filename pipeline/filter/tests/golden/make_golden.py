"""Golden vectors for emgpipe-condition's filter module, produced by scipy.

Command that produced scipy_filters.json (run from this folder):

    python3 make_golden.py > scipy_filters.json

with the versions recorded in the file's "versions" entry. Values are written with repr(), so
every double round-trips exactly.
"""
import json
import sys

import numpy as np
import scipy
from scipy import signal

rng = np.random.default_rng(20150101)

butter_cases = [
    # (order, btype, critical frequencies in Hz, fs)
    (1, "lowpass", 6.0, 1000.0),
    (2, "lowpass", 6.0, 1000.0),
    (4, "lowpass", 6.0, 2000.0),
    (5, "lowpass", 100.0, 1000.0),
    (8, "lowpass", 300.0, 2000.0),
    (3, "highpass", 10.0, 1000.0),
    (4, "highpass", 20.0, 2000.0),
    (2, "bandpass", [10.0, 400.0], 1000.0),
    (3, "bandpass", [20.0, 450.0], 2000.0),
    (4, "bandpass", [20.0, 450.0], 2000.0),
    (2, "bandstop", [45.0, 55.0], 1000.0),
    (3, "bandstop", [48.0, 52.0], 2000.0),
]

out = {"versions": {"python": sys.version.split()[0], "numpy": np.__version__, "scipy": scipy.__version__},
       "butter": [], "iirnotch": [], "sosfiltfilt": [], "sosfilt_zi": [], "savgol": [], "mean": []}

for order, btype, wn, fs in butter_cases:
    sos = signal.butter(order, wn, btype=btype, output="sos", fs=fs)
    out["butter"].append({"order": order, "btype": btype, "wn": wn, "fs": fs, "sos": sos.tolist()})

for f0, q, fs in [(50.0, 30.0, 2000.0), (60.0, 35.0, 1000.0), (50.0, 5.0, 1000.0)]:
    b, a = signal.iirnotch(f0, q, fs=fs)
    out["iirnotch"].append({"f0": f0, "q": q, "fs": fs, "b": b.tolist(), "a": a.tolist()})

def filtfilt_case(name, sos_spec, x, padlen=None, padtype="odd"):
    order, btype, wn, fs = sos_spec
    sos = signal.butter(order, wn, btype=btype, output="sos", fs=fs)
    y = signal.sosfiltfilt(sos, x, padlen=padlen, padtype=padtype)
    out["sosfiltfilt"].append({"name": name, "order": order, "btype": btype, "wn": wn, "fs": fs,
                               "padlen": padlen, "padtype": padtype, "x": list(map(float, x)), "y": y.tolist()})

noise = rng.standard_normal(1500)
filtfilt_case("bandpass 20-450 Hz, order 4, noise", (4, "bandpass", [20.0, 450.0], 2000.0), noise)
filtfilt_case("lowpass 6 Hz, order 4, rectified noise", (4, "lowpass", 6.0, 2000.0), np.abs(noise))
filtfilt_case("lowpass 6 Hz, order 3 (one first-order section), noise", (3, "lowpass", 6.0, 1000.0), noise)
filtfilt_case("highpass 20 Hz, order 4, noise plus offset", (4, "highpass", 20.0, 2000.0), noise + 0.3)
filtfilt_case("bandstop 45-55 Hz, order 2, noise", (2, "bandstop", [45.0, 55.0], 1000.0), noise[:700])
filtfilt_case("lowpass, explicit padlen 0", (2, "lowpass", 50.0, 1000.0), noise[:300], padlen=0)
filtfilt_case("lowpass, explicit padlen 40", (2, "lowpass", 50.0, 1000.0), noise[:300], padlen=40)
# Shortest signal scipy accepts at the default padlen (3 * 9 = 27 for 4 sections): 28 samples.
filtfilt_case("bandpass order 4, shortest allowed signal", (4, "bandpass", [20.0, 450.0], 2000.0), noise[:28])
filtfilt_case("lowpass order 4, constant signal", (4, "lowpass", 6.0, 2000.0), np.full(200, 2.5))
step = np.concatenate((np.zeros(300), np.ones(300)))
filtfilt_case("lowpass order 4, step", (4, "lowpass", 10.0, 1000.0), step)
impulse = np.zeros(400); impulse[200] = 1.0
filtfilt_case("bandpass order 2, impulse", (2, "bandpass", [10.0, 100.0], 1000.0), impulse)
# Even (mirror) extension, which the envelope low-pass uses at segment edges.
filtfilt_case("lowpass 6 Hz, order 4, rectified noise, even padding", (4, "lowpass", 6.0, 2000.0), np.abs(noise), padtype="even")
filtfilt_case("lowpass 6 Hz, order 4, step, even padding, padlen 50", (4, "lowpass", 10.0, 1000.0), step, padlen=50, padtype="even")
filtfilt_case("lowpass order 2, rectified noise, constant padding", (2, "lowpass", 50.0, 1000.0), np.abs(noise[:300]), padtype="constant")

for spec in [(4, "bandpass", [20.0, 450.0], 2000.0), (3, "lowpass", 6.0, 1000.0)]:
    order, btype, wn, fs = spec
    sos = signal.butter(order, wn, btype=btype, output="sos", fs=fs)
    out["sosfilt_zi"].append({"order": order, "btype": btype, "wn": wn, "fs": fs, "zi": signal.sosfilt_zi(sos).tolist()})

# Savitzky-Golay smoothing and derivatives, scipy's default mode='interp' edges.
angle = 0.8 * np.sin(2 * np.pi * 0.7 * np.arange(400) / 1000.0) + 0.002 * noise[:400]
for window, polyorder, deriv, delta, x in [
    (51, 3, 0, 0.001, angle), (51, 3, 1, 0.001, angle), (51, 3, 2, 0.001, angle),
    (21, 2, 1, 0.01, noise[:120]), (7, 4, 3, 0.5, noise[:40]), (101, 5, 1, 0.001, angle),
]:
    y = signal.savgol_filter(x, window, polyorder, deriv=deriv, delta=delta, mode="interp")
    out["savgol"].append({"window": window, "polyorder": polyorder, "deriv": deriv, "delta": delta,
                          "x": list(map(float, x)), "y": y.tolist()})

# numpy's mean (pairwise summation, then division by n): lengths around its 8-wide unrolling
# and 128-sample blocks, and a large offset under small values.
for n in [1, 5, 8, 9, 127, 128, 129, 300, 1000, 2049]:
    x = rng.standard_normal(n) * 1e-3 + 0.7
    out["mean"].append({"x": list(map(float, x)), "sum": float(np.add.reduce(x)), "mean": float(np.mean(x))})

json.dump(out, sys.stdout, indent=None)
print()
