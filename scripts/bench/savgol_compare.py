#!/usr/bin/python3
"""Times SciPy's savgol_filter (window 301, order 4: smoothing + first derivative) on the
same length as tests/bench/savgol_bench.cc, so the ratio to our streaming filter can be
reported. Run with Debian's interpreter (scipy 1.10):

    /usr/bin/python3 scripts/bench/savgol_compare.py [--samples N] [--repeats R]

Prints samples/s from wall-clock and from process CPU time (best of R runs each); compare
with the items_per_second of BM_StreamingSavgolSmoothAndDerivative.
"""
import argparse
import time

import numpy as np
import scipy
from scipy import signal


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--samples", type=int, default=1 << 20)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    x = np.random.default_rng(1).standard_normal(args.samples)
    best_wall = best_cpu = float("inf")
    for _ in range(args.repeats):
        w0, c0 = time.perf_counter(), time.process_time()
        y = signal.savgol_filter(x, 301, 4, mode="interp")
        dy = signal.savgol_filter(x, 301, 4, deriv=1, delta=1e-3, mode="interp")
        w1, c1 = time.perf_counter(), time.process_time()
        best_wall, best_cpu = min(best_wall, w1 - w0), min(best_cpu, c1 - c0)
    assert y.shape == dy.shape == x.shape
    print(f"scipy {scipy.__version__} savgol_filter 301/4 smooth+deriv, {args.samples} samples")
    print(f"wall: {args.samples / best_wall / 1e6:.2f} M samples/s (best {best_wall * 1e3:.1f} ms)")
    print(f"cpu:  {args.samples / best_cpu / 1e6:.2f} M samples/s (best {best_cpu * 1e3:.1f} ms)")


if __name__ == "__main__":
    main()
