#!/usr/bin/python3
"""Timing references for tests/bench/allan_bench.cc and arma_bench.cc.

    /usr/bin/python3 scripts/bench/noise_compare.py [--full-arima]

* NumPy cumulative-sum overlapping ADEV (the usual vectorised implementation, as in
  allantools' oadev): octave τ on 1.8 M samples; 16-per-decade τ (~100) on 5.76 M samples.
* statsmodels 0.13 ARIMA(3,0,2) (trend='n', default statespace MLE) on 36 000 samples of the
  same ARMA(3,2) process as arma_bench.cc, scaled ×10 to 360 000 (the Kalman filter cost is
  linear in N and the iteration count barely depends on N); --full-arima fits all 360 000
  (about ten times longer).
"""
import argparse
import time
import warnings

import numpy as np


def gyro_rate(n, seed=1):
    rng = np.random.default_rng(seed)
    walk = np.cumsum(1e-6 * rng.standard_normal(n) * 1e-3)
    return 0.01 + 1e-3 * rng.standard_normal(n) + walk


def oadev_cumsum(rate, ms):
    theta = np.concatenate(([0.0], np.cumsum(rate - rate.mean())))
    n = len(rate)
    out = []
    for m in ms:
        d = theta[2 * m:] - 2.0 * theta[m:n + 1 - m] + theta[:n + 1 - 2 * m]
        out.append(np.sqrt(np.dot(d, d) / (2.0 * m * m * len(d))))
    return out


def log_spaced(max_m, per_decade):
    k = int(np.floor(np.log10(max_m) * per_decade + 1e-9)) + 1
    ms = np.unique(np.round(10.0 ** (np.arange(k) / per_decade)).astype(np.int64))
    return ms[ms <= max_m]


def best_of(fn, repeats):
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def arma32(n, seed=7):
    rng = np.random.default_rng(seed)
    e = 1e-3 * rng.standard_normal(n + 1000)
    x = np.zeros(n + 1000)
    for t in range(3, n + 1000):
        x[t] = 0.5 * x[t-1] + 0.2 * x[t-2] - 0.1 * x[t-3] + e[t] + 0.4 * e[t-1] + 0.1 * e[t-2]
    return x[1000:]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--full-arima", action="store_true")
    args = ap.parse_args()

    x = gyro_rate(1_800_000)
    ms = [2 ** k for k in range(int(np.log2(len(x) // 2)) + 1)]
    t = best_of(lambda: oadev_cumsum(x, ms), 5)
    print(f"numpy oadev octave 1.8M samples, {len(ms)} tau: {t * 1e3:.1f} ms")

    x = gyro_rate(5_760_000)
    ms = log_spaced(len(x) // 2, 16)
    t = best_of(lambda: oadev_cumsum(x, ms), 3)
    print(f"numpy oadev log-spaced 5.76M samples, {len(ms)} tau: {t * 1e3:.1f} ms")

    from statsmodels.tsa.arima.model import ARIMA
    warnings.simplefilter("ignore")
    n = 360_000 if args.full_arima else 36_000
    y = arma32(n)
    t0 = time.perf_counter()
    res = ARIMA(y, order=(3, 0, 2), trend="n").fit()
    t = time.perf_counter() - t0
    scale = 1 if args.full_arima else 10
    print(f"statsmodels ARIMA(3,0,2) on {n} samples: {t:.2f} s (llf {res.llf:.2f}); "
          f"scaled to 360000: {t * scale:.1f} s")


if __name__ == "__main__":
    main()
