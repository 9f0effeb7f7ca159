"""Candidates that continue one saved state (``run.start_from``), each against the baseline's continuation.

A candidate that changes a contact parameter but not the geometry can start from the calibrated run's
steady discharge; the baseline is the same state continued with the calibrated set. Both share the bed they
start from, so their difference is free of the fill-to-fill scatter (the trajectories still part within a
fraction of a second, so the interval-to-interval scatter is not removed).

* :func:`paired` — per column of ``timeseries.csv`` (mass flow, the areas' wall and bulk box means): the
  means over the sensor intervals at t >= t0 and, per candidate, the mean of (candidate − baseline) over the
  same intervals with the standard error of that paired mean.
* :func:`score` — what a candidate's shift does to the residuals of the calibrated prediction: the
  calibrated values plus the candidate's paired shift, against the measurements, as z and χ² over the
  observables (σ = the table's, measurement ⊕ prediction). Shifts of several candidates add (linear
  superposition, to first order); a sum is a hypothesis for a combined run to check, not a result.
"""

from __future__ import annotations

import csv
import itertools
import math

import numpy as np

COLUMNS = ["mass_flow_gps"] + [f"v_{a}_{layer}_mm_s" for a in "abcd" for layer in ("wall", "bulk")]


def read_series(path, t0: float) -> dict[str, np.ndarray]:
    """The columns of a run's ``timeseries.csv`` at t >= t0 [s]."""
    with open(path, newline="") as fh:
        rows = [r for r in csv.DictReader(fh) if float(r["t_s"]) >= t0 - 1e-9]
    return {c: np.array([float(r[c]) for r in rows]) for c in COLUMNS}


def paired(t0: float, base, candidates) -> dict:
    """Means of the baseline and paired differences (mean, standard error) of each candidate (module doc)."""
    b = read_series(base, t0)
    out = {"window_from_s": t0, "baseline": str(base), "baseline_means": {c: float(b[c].mean()) for c in COLUMNS},
           "candidates": {}}
    for path in candidates:
        x = read_series(path, t0)
        m = min(len(x[COLUMNS[0]]), len(b[COLUMNS[0]]))
        diff = {c: x[c][:m] - b[c][:m] for c in COLUMNS}
        out["candidates"][str(path)] = {
            "intervals": m, "means": {c: float(x[c][:m].mean()) for c in COLUMNS},
            "paired_difference": {c: (float(d.mean()), float(d.std(ddof=1) / np.sqrt(m))) for c, d in diff.items()}}
    return out


def changed_keys(base_cfg, cand_cfg) -> tuple[str, ...]:
    """The model keys (``pair.key``) a candidate's run config changes against the baseline's."""
    b, c = base_cfg.to_dict()["model"], cand_cfg.to_dict()["model"]
    out = []
    for k in sorted(set(b) | set(c)):
        if isinstance(b.get(k), dict):
            out += [f"{k}.{kk}" for kk in sorted(b[k]) if b[k][kk] != c[k][kk]]
        elif b.get(k) != c.get(k):
            out.append(k)
    return tuple(out)


def score(calibrated: dict[str, tuple[float, float]], measured: dict[str, tuple[float, float]],
          shifts: dict[str, dict[str, float]], max_members: int = 2,
          params: dict[str, tuple[str, ...]] | None = None) -> list[dict]:
    """z and χ² of the calibrated prediction shifted by each candidate and each sum of up to ``max_members``.

    Parameters
    ----------
    calibrated : {observable: (value, σ_pred)}
    measured : {observable: (value, σ_meas)}
    shifts : {candidate: {observable: shift}}
        Every candidate must give every observable of ``calibrated``.
    params : {candidate: the parameters it changes}
        Sums of candidates that change one parameter (two values of it) are left out.

    Returns rows sorted by χ², the calibrated prediction itself ("calibrated", no shift) among them.
    """
    names = list(calibrated)
    rows = []
    params = params or {}

    def distinct(combo):
        keys = [k for c in combo for k in params.get(c, (c,))]
        return len(keys) == len(set(keys))

    combos = [()] + [c for k in range(1, max_members + 1) for c in itertools.combinations(sorted(shifts), k)
                     if distinct(c)]
    for combo in combos:
        zs = {}
        for n in names:
            v = calibrated[n][0] + sum(shifts[c][n] for c in combo)
            zs[n] = (v - measured[n][0]) / math.hypot(measured[n][1], calibrated[n][1])
        rows.append({"candidate": "+".join(combo) or "calibrated", "members": list(combo), "z": zs,
                     "chi2": float(sum(z * z for z in zs.values())), "n": len(names)})
    rows.sort(key=lambda r: r["chi2"])
    return rows
