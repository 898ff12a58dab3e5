#!/usr/bin/python3
"""Reference values for core/signal (Savitzky-Golay, Butterworth, Welch) from SciPy.

Run with Debian's interpreter (numpy 1.24, scipy 1.10):
    /usr/bin/python3 scripts/reference/signal_reference.py
It writes tests/data/reference/signal.json, read by tests/core/signal/*_test.cc.

Inputs are deterministic (fixed-seed numpy Generator) and rounded to 6 decimals before use,
so the JSON stores them exactly in a few characters and C++ parses the same doubles.
Outputs are stored with repr() precision (17 significant digits).
"""
import json
import os

import numpy as np
import scipy
import sympy
from scipy import optimize, signal

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
OUT = os.path.join(ROOT, "tests", "data", "reference", "signal.json")


def tolist(a):
    return [float(v) for v in np.asarray(a).ravel()]


def make_input(n, fs, seed):
    """Two sinusoids, a ramp and white noise, rounded to 6 decimals (exact in JSON)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / fs
    x = (1.5 * np.sin(2 * np.pi * 2.5 * t) + 0.4 * np.sin(2 * np.pi * 37.0 * t + 0.3)
         + 0.2 * t + 0.1 * rng.standard_normal(n))
    return np.round(x, 6)


def exact_savgol_coeffs(window, order, deriv, delta, pos):
    """savgol_coeffs(..., use='dot') in rational arithmetic, rounded once to double.

    SciPy solves the least-squares problem by SVD on the unscaled Vandermonde matrix
    (entries up to 150**4 = 5e8 for window 301), which costs it ~8 significant digits; the
    exact values are the oracle and SciPy's are kept to show the difference.
    """
    if deriv > order:
        return np.zeros(window)
    xs = [sympy.Integer(k - pos) for k in range(window)]
    a = sympy.Matrix([[x**j for x in xs] for j in range(order + 1)])
    y = sympy.zeros(order + 1, 1)
    y[deriv] = sympy.factorial(deriv) / sympy.Rational(delta)**deriv
    c = a.T * (a * a.T).LUsolve(y)
    return np.array([float(v) for v in c])


def savgol_section():
    coeff_cases = [
        # window, order, deriv, delta, pos (None = centre)
        (5, 2, 0, 1.0, None),
        (7, 3, 1, 0.5, None),
        (11, 4, 2, 0.1, 3),
        (9, 2, 0, 1.0, 0),
        (9, 2, 1, 1.0, 8),
        (21, 5, 3, 0.01, 17),
        (301, 4, 0, 1.0, None),
        (301, 4, 1, 0.001, None),
        (301, 4, 0, 1.0, 10),
        (301, 4, 1, 0.001, 290),
        (13, 12, 0, 1.0, None),
        (3, 0, 0, 1.0, None),
    ]
    coeffs = []
    for w, o, d, delta, pos in coeff_cases:
        p = w // 2 if pos is None else pos
        c = signal.savgol_coeffs(w, o, deriv=d, delta=delta, pos=pos, use="dot")
        coeffs.append({"window": w, "order": o, "deriv": d, "delta": delta, "pos": p,
                       "coeffs": tolist(exact_savgol_coeffs(w, o, d, delta, p)),
                       # SciPy's own values only for short windows (file size).
                       "scipy_coeffs": tolist(c) if w < 100 else None})

    x_long = make_input(2000, 1000.0, 1)
    x_short = make_input(60, 20.0, 2)
    filter_cases = [
        # name, input, window, order, deriv, delta
        ("long_smooth", "long", 301, 4, 0, 1.0),
        ("long_deriv1", "long", 301, 4, 1, 0.001),
        ("short_w7_o2", "short", 7, 2, 0, 1.0),
        ("short_w11_o3_d2", "short", 11, 3, 2, 0.05),
        ("short_w9_o4_d1", "short", 9, 4, 1, 0.05),
    ]
    inputs = {"long": x_long, "short": x_short}
    filters = []
    for name, inp, w, o, d, delta in filter_cases:
        x = inputs[inp]
        y_scipy = signal.savgol_filter(x, w, o, deriv=d, delta=delta, mode="interp")
        # Interior recomputed with the exact coefficients (see exact_savgol_coeffs); the
        # edges stay SciPy's np.polyfit fit, which scales its columns and is accurate.
        m = w // 2
        y = y_scipy.copy()
        y[m:len(x) - m] = np.correlate(x, exact_savgol_coeffs(w, o, d, delta, m), "valid")
        filters.append({"name": name, "input": inp, "window": w, "order": o, "deriv": d,
                        "delta": delta, "output": tolist(y),
                        "scipy_interior_max_abs_deviation": float(np.abs(y - y_scipy).max())})

    # -3 dB point of the centred order-4 / 301 smoother at 1 kHz, from its response.
    c = exact_savgol_coeffs(301, 4, 0, 1.0, 150)
    def gain_minus(f):
        _, h = signal.freqz(c, worN=[f], fs=1000.0)
        return abs(h[0]) - 1 / np.sqrt(2)
    fc = optimize.brentq(gain_minus, 1.0, 20.0, xtol=1e-12)
    return {"coeffs": coeffs, "inputs": {k: tolist(v) for k, v in inputs.items()},
            "filters": filters, "cutoff_4_301_1khz_hz": fc}


def butter_section():
    fs = 1000.0
    wn = {"lowpass": 50.0, "highpass": 20.0, "bandpass": [40.0, 120.0],
          "bandstop": [2.0, 3.0]}
    designs = []
    for btype, w in wn.items():
        for order in range(1, 7):
            sos = signal.butter(order, w, btype=btype, fs=fs, output="sos")
            designs.append({"btype": btype, "order": order, "wn_hz": w, "fs_hz": fs,
                            "sos": [tolist(row) for row in sos]})
    # Wider band-stop designs (better conditioned) for the filtered-output checks.
    x = make_input(300, fs, 3)
    filter_cases = [("lowpass", 1, 50.0), ("lowpass", 4, 50.0), ("highpass", 3, 20.0),
                    ("bandpass", 5, [40.0, 120.0]), ("bandstop", 4, [2.0, 3.0]),
                    ("bandstop", 2, [100.0, 200.0])]
    filters = []
    for btype, order, w in filter_cases:
        sos = signal.butter(order, w, btype=btype, fs=fs, output="sos")
        filters.append({"btype": btype, "order": order, "wn_hz": w, "fs_hz": fs,
                        "sos": [tolist(row) for row in sos],
                        "zi": [tolist(row) for row in signal.sosfilt_zi(sos)],
                        "sosfilt": tolist(signal.sosfilt(sos, x)),
                        "sosfiltfilt": tolist(signal.sosfiltfilt(sos, x))})
    return {"designs": designs, "input": tolist(x), "filters": filters}


def welch_section():
    fs = 1000.0
    x = make_input(3000, fs, 4)
    cases = [
        # nperseg, noverlap (None = half), detrend, scaling, window
        (256, None, "constant", "density", "hann"),
        (512, 384, "constant", "density", "hann"),
        (300, None, "constant", "density", "hann"),   # not a power of two (Bluestein)
        (250, 100, False, "spectrum", "boxcar"),
        (1024, None, "constant", "spectrum", "hann"),
    ]
    out = []
    for nperseg, noverlap, detrend, scaling, window in cases:
        f, p = signal.welch(x, fs=fs, window=window, nperseg=nperseg, noverlap=noverlap,
                            detrend=detrend, scaling=scaling)
        out.append({"nperseg": nperseg,
                    "noverlap": (nperseg // 2 if noverlap is None else noverlap),
                    "detrend": ("none" if detrend is False else detrend), "scaling": scaling,
                    "window": window, "fs_hz": fs, "freq_hz": tolist(f), "psd": tolist(p)})
    return {"input": tolist(x), "cases": out}


def main():
    doc = {"generator": "scripts/reference/signal_reference.py",
           "numpy": np.__version__, "scipy": scipy.__version__,
           "savgol": savgol_section(), "butter": butter_section(), "welch": welch_section()}
    os.makedirs(os.path.dirname(OUT), exist_ok=True)
    with open(OUT, "w") as fh:
        json.dump(doc, fh, separators=(",", ":"))
    print(f"wrote {OUT} ({os.path.getsize(OUT)} bytes)")


if __name__ == "__main__":
    main()
