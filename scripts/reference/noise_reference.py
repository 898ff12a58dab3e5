#!/usr/bin/python3
"""Reference values for core/noise (Allan variance, runs/normality tests, ACF/PACF, ARMA).

Run with Debian's interpreter (numpy 1.24, scipy 1.10, statsmodels 0.13):
    /usr/bin/python3 scripts/reference/noise_reference.py
writes tests/data/reference/noise.json. The input series are generated here with fixed
seeds and STORED in the JSON, so the C++ tests never regenerate them.
"""
import json
import os
import sys
import warnings

import numpy as np
import scipy
import scipy.stats
import statsmodels
from statsmodels.sandbox.stats.runs import runstest_1samp
from statsmodels.stats.stattools import jarque_bera
from statsmodels.tsa.arima.model import ARIMA
from statsmodels.tsa.arima_process import arma_generate_sample
from statsmodels.tsa.stattools import acf, pacf

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
OUT = os.path.join(ROOT, "tests", "data", "reference", "noise.json")


def rounded(x):
    # 12 significant digits keep the file small; the C++ side reads these stored values,
    # so the rounding is part of the input, not an error.
    return [float("%.12g" % v) for v in np.asarray(x, dtype=float)]


def adev_direct(rate, m, overlapping):
    """Allan variance by its definition (no cumulative-sum tricks)."""
    n = len(rate)
    if overlapping:
        # IEEE overlapping estimator: averages of m samples starting at every index.
        means = np.array([rate[k:k + m].mean() for k in range(n - m + 1)])
        d = means[m:] - means[:-m]
        return float(np.sum(d * d) / (2.0 * len(d)))
    k = n // m
    means = rate[:k * m].reshape(k, m).mean(axis=1)
    d = np.diff(means)
    return float(np.sum(d * d) / (2.0 * (k - 1)))


def main():
    warnings.simplefilter("ignore")
    out = {
        "generator": "scripts/reference/noise_reference.py",
        "versions": {"numpy": np.__version__, "scipy": scipy.__version__,
                     "statsmodels": statsmodels.__version__},
    }

    # ARMA(2,1) series, statsmodels sign convention x_n = 0.75 x_{n-1} - 0.25 x_{n-2}
    # + e_n + 0.4 e_{n-1}.
    rng = np.random.default_rng(20240611)
    ar_true, ma_true = [0.75, -0.25], [0.4]
    x = arma_generate_sample(np.r_[1, -np.array(ar_true)], np.r_[1, ma_true], 3000,
                             scale=1.0, distrvs=rng.standard_normal, burnin=500)
    x = np.array(rounded(x))
    out["arma_series"] = {"ar_true": ar_true, "ma_true": ma_true, "sigma2_true": 1.0,
                          "x": list(x)}
    fits = []
    for (p, q) in [(1, 0), (2, 0), (1, 1), (2, 1), (3, 2)]:
        res = ARIMA(x, order=(p, 0, q), trend="n").fit()
        params = np.asarray(res.params)
        fits.append({"p": p, "q": q, "ar": list(map(float, params[:p])),
                     "ma": list(map(float, params[p:p + q])), "sigma2": float(params[-1]),
                     "llf": float(res.llf), "aic": float(res.aic), "bic": float(res.bic),
                     "hqic": float(res.hqic)})
    out["arma_fits"] = fits
    out["arma_acf"] = {"nlags": 20, "acf": list(map(float, acf(x, nlags=20, fft=False))),
                       "pacf_yw": list(map(float, pacf(x, nlags=20, method="yw"))),
                       "pacf_ywm": list(map(float, pacf(x, nlags=20, method="ywm")))}

    # White noise with a non-zero mean: JB, runs test, ACF.
    w = np.array(rounded(0.3 + 2.0 * rng.standard_normal(2000)))
    jb, jbpv, skew, kurt = jarque_bera(w)
    z, pv = runstest_1samp(w, cutoff="median", correction=False)
    # A short trending sequence exercises the n < 50 branch with the continuity correction.
    short = np.array(rounded(np.arange(40) * 0.05 + rng.standard_normal(40)))
    zc, pvc = runstest_1samp(short, cutoff="median", correction=True)
    zn, pvn = runstest_1samp(short, cutoff="median", correction=False)
    out["white"] = {
        "x": list(w),
        "jarque_bera": {"jb": float(jb), "pvalue": float(jbpv), "skew": float(skew),
                        "kurtosis": float(kurt)},
        "runs_median": {"z": float(z), "pvalue": float(pv)},
        "acf": list(map(float, acf(w, nlags=10, fft=False))),
        "pacf_ywm": list(map(float, pacf(w, nlags=10, method="ywm"))),
    }
    out["short_trend"] = {"x": list(short),
                          "runs_corrected": {"z": float(zc), "pvalue": float(pvc)},
                          "runs_uncorrected": {"z": float(zn), "pvalue": float(pvn)}}

    # Allan variance by the definitions, on white + random-walk rate (tau0 = 0.01 s).
    tau0 = 0.01
    rw = np.cumsum(0.02 * rng.standard_normal(2048))
    rate = np.array(rounded(0.1 + rng.standard_normal(2048) + rw))
    ms = [1, 2, 4, 8, 16, 32, 64, 128, 256, 512]
    out["allan"] = {
        "tau0_s": tau0, "rate": list(rate), "m": ms,
        "avar_overlapping": [adev_direct(rate, m, True) for m in ms],
        "avar_non_overlapping": [adev_direct(rate, m, False) for m in ms],
    }

    # Chi-squared quantiles.
    qs = []
    for dof in [0.5, 1.0, 2.0, 3.7, 10.0, 51.0, 100.0, 1000.0, 25000.0]:
        for p in [1e-6, 0.005, 0.025, 0.16, 0.5, 0.84, 0.975, 0.995]:
            qs.append({"dof": dof, "p": p, "x": float(scipy.stats.chi2.ppf(p, dof))})
    out["chi2_ppf"] = qs
    out["norm_ppf"] = [{"p": p, "x": float(scipy.stats.norm.ppf(p))}
                       for p in [1e-300, 1e-12, 1e-6, 0.001, 0.02425, 0.1, 0.5, 0.7, 0.97575,
                                 0.999, 1 - 1e-9]]

    with open(OUT, "w") as f:
        json.dump(out, f, indent=None, separators=(",", ":"))
        f.write("\n")
    print("wrote", OUT, os.path.getsize(OUT), "bytes", file=sys.stderr)


if __name__ == "__main__":
    main()
