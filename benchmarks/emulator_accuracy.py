"""How far each emulator's mean lies from the blind generator's runs at their hidden values, per feature.

For every single-effect hidden set of a campaign's records (``benchmarks/diagnosis_campaign.py``; noiseless
values, clogged runs left out), the emulator of the design with the nulls as extra replicates predicts the
features at the set's hidden parameter values; the error is divided by the feature's realisation sd (the
scatter of one run), and by that sd combined with the emulator's own predictive sd. An rms of the first near
1 is an emulator as good as one more run; the second near 1 is an emulator whose variance is honest.

Run::

    python benchmarks/emulator_accuracy.py benchmarks/results/diagnosis_campaign/runs.jsonl \\
        --out benchmarks/results/diagnosis_campaign/emulator_accuracy.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from sweeps.studies import rates
from sweeps.studies import sampling as dsg
from sweeps.studies.emulator import SURFACES


def accuracy(recs: dict, surface: str) -> dict:
    """Per feature: rms of (generator − emulator mean)/σ_real and /√(σ_real² + var_emu) over the single sets."""
    cfg = rates.Setting(surface=surface)
    st = rates.make_study(cfg, recs["design"], [r for r in recs["null"] if not r["node"]["failed"]])
    names = st.fm.names
    z_real, z_all, seeds = [], [], []
    for r in recs["hidden"]:
        if len(r["truth"]) != 1 or r["node"]["failed"] or r["node"].get("jammed"):
            continue
        f = np.array(st.fm.values(r["node"]["values"], censored_as_nan=True))
        u = st.u0.copy()
        for p, v in r["values"].items():
            u[st.params.index(p)] = dsg.to_u(p, v)
        mu, ve = st.emulator.predict(u[None])
        sd = np.sqrt(st.emulator.noise_var)
        if not np.all(np.isfinite(f[:-2])):  # a clogged discharge: its features are not a flow's
            continue
        z_real.append((f - mu[0]) / sd)
        z_all.append((f - mu[0]) / np.sqrt(sd**2 + ve[0]))
        seeds.append(r["seed"])
    zr, za = np.array(z_real), np.array(z_all)
    # the rolling features are deterministic (no realisation scatter): their z against σ_real is not a measure
    keep = [k for k, n in enumerate(names) if not n.startswith("t_roll")]
    return {"surface": surface, "sets": seeds,
            "rms_z_realisation": {names[k]: float(np.sqrt(np.nanmean(zr[:, k] ** 2))) for k in keep},
            "rms_z_with_emulator_variance": {names[k]: float(np.sqrt(np.nanmean(za[:, k] ** 2))) for k in keep}}


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs")
    ap.add_argument("--out", required=True)
    a = ap.parse_args(argv)
    recs = rates.load(a.runs)
    res = {s: accuracy(recs, s) for s in SURFACES}
    Path(a.out).write_text(json.dumps(res, indent=1))
    for s, r in res.items():
        print(s, "rms z (realisation sd):", {k: round(v, 2) for k, v in r["rms_z_realisation"].items()})
        both = r["rms_z_with_emulator_variance"]
        print(s, "rms z (with the emulator's sd):", {k: round(v, 2) for k, v in both.items()})
    return res


if __name__ == "__main__":
    main()
