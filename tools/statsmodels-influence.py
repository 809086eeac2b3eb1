#!/usr/bin/env python3
"""Reference influence measures for tests/stats_influence.rs (dev-time only).

Fits the full quadratic model to the study's Box-Behnken runs (tests/data/table5_bbd_runs.csv,
coded with the README's centres and half-ranges) and its reduced model (eq. 13's terms) by
ordinary least squares in statsmodels, and writes statsmodels' OLSInfluence measures per run
to tests/data/table5_influence_statsmodels.csv at full precision (repr of the float).

    python3 -m venv /tmp/sm && /tmp/sm/bin/pip install statsmodels pandas
    /tmp/sm/bin/python tools/statsmodels-influence.py
"""
import csv
import itertools
import os

import numpy as np
import statsmodels
import statsmodels.api as sm
from statsmodels.stats.outliers_influence import OLSInfluence

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CENTRE = {"x1": 0.46, "x4": 0.30, "x8": 0.38, "x11": 0.32}
HALF = {"x1": 0.08, "x4": 0.10, "x8": 0.14, "x11": 0.06}
FACTORS = ["x1", "x4", "x8", "x11"]
# The terms of the study's reduced model, eq. 13 (tests/stats_common EQ13).
REDUCED = ["x1", "x4", "x8", "x11", "x1*x8", "x4*x8", "x4*x11", "x8*x11",
           "x4^2", "x8^2", "x11^2"]


def columns(coded, terms):
    cols = [np.ones(len(coded["x1"]))]
    for t in terms:
        if t.endswith("^2"):
            cols.append(coded[t[:-2]] ** 2)
        elif "*" in t:
            a, b = t.split("*")
            cols.append(coded[a] * coded[b])
        else:
            cols.append(coded[t])
    return np.column_stack(cols)


def main():
    with open(os.path.join(ROOT, "tests/data/table5_bbd_runs.csv")) as f:
        rows = list(csv.DictReader(f))
    y = np.array([float(r["stacking_angle_deg"]) for r in rows])
    coded = {k: np.array([(float(r[k]) - CENTRE[k]) / HALF[k] for r in rows]) for k in FACTORS}
    full = FACTORS + [f"{a}*{b}" for a, b in itertools.combinations(FACTORS, 2)] + [
        f"{k}^2" for k in FACTORS
    ]
    out = os.path.join(ROOT, "tests/data/table5_influence_statsmodels.csv")
    with open(out, "w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(["model", "run", "leverage", "resid_studentized_internal",
                    "resid_studentized_external", "cooks_distance", "dffits"])
        for name, terms in [("full", full), ("reduced", REDUCED)]:
            res = sm.OLS(y, columns(coded, terms)).fit()
            inf = OLSInfluence(res)
            for i in range(len(y)):
                w.writerow([name, i + 1, repr(float(inf.hat_matrix_diag[i])),
                            repr(float(inf.resid_studentized_internal[i])),
                            repr(float(inf.resid_studentized_external[i])),
                            repr(float(inf.cooks_distance[0][i])),
                            repr(float(inf.dffits[0][i]))])
    print("wrote", out, "with statsmodels", statsmodels.__version__)


if __name__ == "__main__":
    main()
