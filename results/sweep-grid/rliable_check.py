"""Recomputes the aggregate metrics of report/report.json with rliable itself (rliable 1.2.0,
numpy 2.4.6, pandas 2.3.3) after np.random.seed(0), as `isa report` seeds its bootstrap by
default, and prints the largest difference: 0.0 for every metric and bound on 2026-12-17.
    /tmp/venv/bin/python results/sweep-grid/rliable_check.py   (from the repository root)
"""
import json
import numpy as np
from rliable import library as rly, metrics

r = json.load(open("results/sweep-grid/report/report.json"))
tasks = ["navigation", "shooting"]

def mat(m):
    return np.array([[f["final_success_rate"] for f in r["tasks"][t][m]["finals"]] for t in tasks]).T

def agg(x):
    return np.array([metrics.aggregate_median(x), metrics.aggregate_iqm(x),
                     metrics.aggregate_mean(x), metrics.aggregate_optimality_gap(x)])

worst = 0.0
for m in ["ippo", "isa"]:
    np.random.seed(0)
    p, ci = rly.get_interval_estimates({m: mat(m)}, agg, reps=50000)
    for k, name in enumerate(["median", "iqm", "mean", "optimality_gap"]):
        e = r["aggregates"][m][name]
        worst = max(worst, abs(p[m][k] - e["point"]), abs(ci[m][0][k] - e["lo"]), abs(ci[m][1][k] - e["hi"]))
np.random.seed(0)
p, ci = rly.get_interval_estimates({"x": [mat("ippo"), mat("isa")]},
                                   lambda x, y: metrics.probability_of_improvement(x, y), reps=50000)
e = r["probability_of_improvement"][0]["p"]
worst = max(worst, abs(p["x"] - e["point"]), abs(ci["x"][0] - e["lo"]), abs(ci["x"][1] - e["hi"]))
print("largest difference from rliable:", float(worst))
