#!/usr/bin/python3
"""Reference autocovariances for the simulator's coloured gyro noise (tests/core/sim).

statsmodels' ArmaProcess takes lag polynomials: ar = [1, -a1, -a2, ...], ma = [1, b1, ...],
which is the sign convention of positioning-math.md §8 (x_n = sum a_i x_{n-i} + e_n +
sum b_j e_{n-j}) written as polynomials. The simulator must reproduce these autocovariances.
Run with Debian's /usr/bin/python3 (numpy 1.24, statsmodels 0.13):
    /usr/bin/python3 scripts/reference/sim_arma_reference.py > tests/data/reference/sim_arma_acovf.json
"""
import json

import numpy as np
import statsmodels
from statsmodels.tsa.arima_process import ArmaProcess

MODELS = [
    {"name": "arma21", "ar": [0.6, -0.2], "ma": [0.4], "sigma2": 1e-4},
    {"name": "arma32", "ar": [0.5, -0.3, 0.1], "ma": [0.3, -0.2], "sigma2": 4e-5},
]
LAGS = 6

out = {"generator": "scripts/reference/sim_arma_reference.py",
       "statsmodels": statsmodels.__version__, "models": []}
for m in MODELS:
    proc = ArmaProcess(np.r_[1.0, -np.array(m["ar"])], np.r_[1.0, np.array(m["ma"])])
    acovf = proc.acovf(LAGS) * m["sigma2"]
    out["models"].append({**m, "p": len(m["ar"]), "q": len(m["ma"]),
                          "acovf": [float(v) for v in acovf]})
print(json.dumps(out, indent=1))
