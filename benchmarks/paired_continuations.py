"""Candidates that continue one saved state (``run.start_from``), each against the baseline's continuation.

    python benchmarks/paired_continuations.py T0 BASE/timeseries.csv CAND1/timeseries.csv [CAND2/...]

For every column (mass flow, the areas' wall and bulk velocities): the means over the sensor intervals at
t >= T0 [s], and per candidate the mean of (candidate − baseline) over the same intervals with the standard
error of that paired mean. The runs start from the same bed, so the differences are free of the fill-to-fill
scatter; the trajectories part within a fraction of a second, so the interval-to-interval scatter is not.
JSON on standard output.
"""

import csv
import json
import sys

import numpy as np

COLUMNS = ["mass_flow_gps"] + [f"v_{a}_{layer}_mm_s" for a in "abcd" for layer in ("wall", "bulk")]


def read(path: str, t0: float) -> dict[str, np.ndarray]:
    with open(path, newline="") as fh:
        rows = [r for r in csv.DictReader(fh) if float(r["t_s"]) >= t0 - 1e-9]
    return {c: np.array([float(r[c]) for r in rows]) for c in COLUMNS}


def compare(t0: float, base: str, candidates: list[str]) -> dict:
    b = read(base, t0)
    out = {"window_from_s": t0, "baseline": base, "baseline_means": {c: float(b[c].mean()) for c in COLUMNS},
           "candidates": {}}
    for path in candidates:
        x = read(path, t0)
        m = min(len(x[COLUMNS[0]]), len(b[COLUMNS[0]]))
        diff = {c: x[c][:m] - b[c][:m] for c in COLUMNS}
        out["candidates"][path] = {
            "intervals": m, "means": {c: float(x[c][:m].mean()) for c in COLUMNS},
            "paired_difference": {c: (float(d.mean()), float(d.std(ddof=1) / np.sqrt(m))) for c, d in diff.items()}}
    return out


if __name__ == "__main__":
    if len(sys.argv) < 4:
        sys.exit(__doc__)
    print(json.dumps(compare(float(sys.argv[1]), sys.argv[2], sys.argv[3:]), indent=1))
