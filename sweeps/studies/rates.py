"""How often the diagnosis is right: a measured null, then error rates with intervals on a blind generator.

Roles of the runs (fill seeds never shared between roles; ``benchmarks/diagnosis_campaign.py`` makes them):

* **design** (seeds 0 .. and 1000 ..): the diagnosis' own design, on its own path;
* **null** (seeds 20000 ..): baseline realisations on the design's path, with the design's noise model
  (Gaussian, σ from the noiseless value). They join the design as baseline replicates (the realisation
  covariance) and set the two thresholds; they report no error rate. Each null is diagnosed by an emulator
  fitted WITHOUT it (leave one out), so its statistics are those of an unseen realisation:

  - the **"no cause needed" bound** B: the largest baseline χ² among the nulls (and the consistency bound of
    every fit);
  - the **naming threshold** M (``margin_baseline``): the largest gain of the best candidate (single or
    pair) over the baseline, baseline score − best score, among the nulls;
  - the **baseline floor** P₀ (``baseline_floor``, for ``decision="evidence"``): the smallest posterior
    probability of the baseline among the nulls.

  Under exchangeability a new null exceeds the largest of n with probability 1/(n + 1) (2.4 % for n = 40), so
  each is a one-sided bound at about 97.6 %, chosen (before any control was seen) below the 5 % target
  because the false-cause target's upper 95 % limit (15 % on 30 controls) is met only with no false cause.
* **control** (seeds 30000 ..) and **hidden** (seeds 40000 ..): the blind generator
  (:mod:`sweeps.studies.generator`), every set through :func:`diagnose_set`, the same call with the same
  options and the measured thresholds. They set nothing.

Outcomes (:func:`sweeps.studies.selftest.outcome`): right / wrong / ambiguous with the truth tied /
ambiguous without / none. The false-cause rate on controls counts every named or tied cause (wrong and
ambiguous). Interval coverage: over every hidden set whose true cause was named or tied, whether the true
candidate's 95 % credible intervals contain every hidden value. A set's strength: the largest |z| of its
features against the baseline's prediction (what the data carry, noise included).

Rates carry Wilson score 95 % intervals (Wilson 1927, J. Am. Stat. Assoc. 22:209, "Probable inference, the
law of succession, and statistical inference"; :func:`wilson`).

Run::

    python -m sweeps.studies.rates runs/diagnosis_campaign/runs.jsonl --out runs/diagnosis_campaign/rates.json
"""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sweeps.studies import blindset
from sweeps.studies import sampling as dsg
from sweeps.studies.diagnose import CANDIDATES, Study, diagnose, study_from_nodes
from sweeps.studies.evalcache import EvalCache
from sweeps.studies.generator import CONTROL_SEED, HIDDEN_SEED, noisy_set, plan, run_job
from sweeps.studies.selftest import outcome
from sweeps.studies.validate import as_set

Z95 = 1.959963984540054
KINDS = ("right", "wrong", "ambiguous_with_truth", "ambiguous_without", "none")


def wilson(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a binomial rate k/n: (k + z²/2)/(n + z²) ± z √(k(n − k)/n + z²/4)/(n + z²)."""
    if n <= 0:
        return (math.nan, math.nan)
    mid = (k + z * z / 2) / (n + z * z)
    half = z * math.sqrt(k * (n - k) / n + z * z / 4) / (n + z * z)
    return (max(0.0, mid - half), min(1.0, mid + half))


def load(path) -> dict[str, list[dict]]:
    """The campaign's records by kind (design, null, control, hidden), in the order of their first record; a
run recorded more than once (a failed run tried again) counts by its last record."""
    last: dict[tuple, dict] = {}
    for line in Path(path).read_text().splitlines():
        if line.strip():
            r = json.loads(line)
            last[(r["kind"], r["seed"])] = r
    out: dict[str, list[dict]] = {"design": [], "null": [], "control": [], "hidden": []}
    for r in last.values():
        out[r["kind"]].append(r)
    out["design"].sort(key=lambda r: (not r["replicate"], r["seed"]))
    return out


@dataclass(frozen=True)
class Setting:
    """What every set of one campaign shares: the layout, the baseline model, the size, the candidates (None:
    all), the experiments (None: the DEM's) and the relative measurement σ of each quantity."""

    layout: dict = field(default_factory=blindset.layout)
    model: dict = field(default_factory=lambda: dict(blindset.MODEL))
    size: str = "small"
    candidates: tuple | None = None
    experiments: dict | None = None
    rel_sigma: dict = field(default_factory=lambda: dict(blindset.REL_SIGMA))
    nu: float | None = None  # the Student-t likelihood's dof (None: Gaussian)
    surface: str = "quadratic"  # the emulator's surfaces (sweeps.studies.emulator.SURFACES)
    decision: str = "margins"  # how the cause is named (sweeps.studies.diagnose.DECISIONS)
    discrepancy: dict | None = None  # the model-discrepancy term's relative sds per quantity
    model_prior: dict | None = None  # the levels' prior (sweeps.studies.selection.MODEL_PRIOR when None)

    @property
    def ms(self):
        return as_set(self.layout)


def make_study(cfg: Setting, design: list[dict], nulls: list[dict]) -> Study:
    """The emulator of the design's runs with the null realisations as further baseline replicates."""
    params = tuple(design[0]["params"])
    u0 = dsg.baseline_u(params, cfg.model)
    u = np.array([r["u"] for r in design] + [u0] * len(nulls))
    seeds = np.array([r["seed"] for r in design] + [r["seed"] for r in nulls])
    rep = np.array([r["replicate"] for r in design] + [True] * len(nulls))
    des = dsg.Design(params, u, seeds, rep)
    return study_from_nodes(cfg.ms, cfg.model, cfg.candidates and list(cfg.candidates), des,
                            [r["node"] for r in design + nulls], cfg.surface)


def diagnose_set(cfg: Setting, data: dict, st: Study, bound: float | None, margin: float | None,
                 floor: float | None = None) -> dict:
    """THE call every control and hidden set goes through (one set of options for all): the null's bound, and its
    naming threshold (``margin``, for the margins' decision) or baseline floor (``floor``, for the evidence's)."""
    opts = {} if margin is None else {"margin_baseline": margin}
    if floor is not None:
        opts["baseline_floor"] = min(1.0, max(floor, 1e-300))
    return diagnose(data, cfg.model, size=cfg.size, seed=0, study=st, chi2_bound=bound, nu=cfg.nu,
                    decision=cfg.decision, discrepancy=cfg.discrepancy, model_prior=cfg.model_prior,
                    candidates=cfg.candidates and list(cfg.candidates),
                    replicates=int(st.design.replicate.sum()), design_points=int((~st.design.replicate).sum()),
                    **opts)


def null_statistics(cfg: Setting, design: list[dict], nulls: list[dict]) -> list[dict]:
    """Per null realisation (left out of the emulator): its baseline χ² and the best candidate's gain."""
    out = []
    for j, r in enumerate(nulls):
        st = make_study(cfg, design, nulls[:j] + nulls[j + 1:])
        d = noisy_set(cfg.layout, r["node"]["values"], cfg.rel_sigma, r["seed"], heavy=False,
                      name=f"null_{r['seed']}")
        res = diagnose_set(cfg, d, st, None, None)
        best = min(res["candidates"], key=lambda c: c["score"])
        out.append({"seed": r["seed"], "chi2": res["baseline"]["chi2"], "chi2_p95": res["baseline"]["chi2_p95"],
                    "gain": res["baseline"]["score"] - best["score"], "best": best["name"],
                    "baseline_posterior": res["baseline"]["posterior"]})
    return out


def thresholds(stats: list[dict]) -> dict:
    """The bound B, the naming threshold M and the baseline floor P₀: the largest of the nulls' χ² and gains and
    the smallest of their baseline posteriors (module docstring)."""
    c = np.array([s["chi2"] for s in stats])
    g = np.array([s["gain"] for s in stats])
    p0 = np.array([s["baseline_posterior"] for s in stats])
    return {"n": len(stats), "chi2_bound": float(c.max()), "margin_baseline": float(g.max()),
            "baseline_floor": float(p0.min()),
            "chi2_quantiles": {q: float(np.quantile(c, q)) for q in (0.5, 0.9, 0.95)},
            "gain_quantiles": {q: float(np.quantile(g, q)) for q in (0.5, 0.9, 0.95)},
            "chi2_p95_reference": float(stats[0]["chi2_p95"]) if stats else math.nan,
            "exceed_chi2_p95": int(np.sum(c > stats[0]["chi2_p95"])) if stats else 0}


def truth_name(rec: dict) -> str | None:
    return "+".join(rec["truth"]) if rec["truth"] else None


def covered(res: dict, truth: str, values: dict) -> bool:
    """Whether the true candidate's 95 % intervals (in this result) contain every hidden value."""
    c = next((x for x in res["candidates"] if x["name"] == truth), None)
    return c is not None and all(c["params"][p]["ci95"][0] <= v <= c["params"][p]["ci95"][1]
                                 for p, v in values.items())


def evaluate(cfg: Setting, st: Study, recs: list[dict], th: dict) -> list[dict]:
    """Every control and hidden set through :func:`diagnose_set`; one row each."""
    rows = []
    for r in recs:
        name = truth_name(r)
        if r["node"]["failed"]:
            rows.append({"seed": r["seed"], "truth": name, "outcome": "failed run", "values": r["values"]})
            continue
        d = noisy_set(cfg.layout, r["node"]["values"], cfg.rel_sigma, r["seed"], heavy=True,
                      name=f"{r['kind']}_{r['seed']}")
        res = diagnose_set(cfg, d, st, th["chi2_bound"], th["margin_baseline"], th["baseline_floor"])
        zs = [abs(v["z_baseline"]) for v in res["features"].values() if math.isfinite(v["z_baseline"])]
        oc = outcome(res, name)
        rows.append({"seed": r["seed"], "kind": r["kind"], "truth": name, "values": r["values"],
                     "restitution": r["restitution"], "outcome": oc, "status": res["cause"]["status"],
                     "named": res["cause"]["name"], "tied": res["cause"]["tied"],
                     "strength": max(zs) if zs else math.nan,
                     "evidence_best": max([("baseline", res["baseline"]["posterior"])]
                                          + [(c["name"], c["posterior"]) for c in res["candidates"]],
                                          key=lambda t: t[1])[0],
                     "covered": (covered(res, name, r["values"]) if name and oc in ("right", "ambiguous_with_truth")
                                 else None),
                     "fit": next(({p: v["value"] for p, v in c["params"].items()} for c in res["candidates"]
                                  if c["name"] == (res["cause"]["name"] or name)), None)})
    return rows


def table(rows: list[dict]) -> dict:
    """Counts with Wilson intervals: controls (right, false cause, none), hidden sets by outcome (all, and
    those carried at 3 σ or more), and coverage."""
    ctl = [r for r in rows if r.get("kind") == "control"]
    hid = [r for r in rows if r.get("kind") == "hidden"]

    def rate(k, n):
        return {"k": k, "n": n, "rate": k / n if n else math.nan, "wilson95": wilson(k, n)}

    false = sum(r["outcome"] in ("wrong", "ambiguous_without") for r in ctl)
    out = {"controls": {"right": rate(sum(r["outcome"] == "right" for r in ctl), len(ctl)),
                        "false_cause": rate(false, len(ctl)),
                        "none": rate(sum(r["outcome"] == "none" for r in ctl), len(ctl))}}
    for label, sub in (("hidden", hid), ("hidden_3sigma", [r for r in hid if r["strength"] >= 3])):
        out[label] = {k: rate(sum(r["outcome"] == k for r in sub), len(sub)) for k in KINDS}
        out[label]["named_or_tied"] = rate(sum(r["outcome"] in ("right", "ambiguous_with_truth") for r in sub),
                                           len(sub))
    # model choice by evidence alone (posterior model probabilities, stated level priors), for comparison
    out["evidence_right"] = {"controls": rate(sum(r.get("evidence_best") == "baseline" for r in ctl), len(ctl)),
                             "hidden": rate(sum(r.get("evidence_best") == r["truth"] for r in hid), len(hid))}
    cv = [r["covered"] for r in hid if r.get("covered") is not None]
    out["coverage"] = rate(int(sum(cv)), len(cv))
    out["failed_runs"] = sum(r["outcome"] == "failed run" for r in rows)
    return out


def records(cfg: Setting, replicates: int, design_points: int, nulls: int, controls: int, hidden: int,
            control_seed: int = CONTROL_SEED, hidden_seed: int = HIDDEN_SEED) -> dict:
    """A campaign run here, in memory (:func:`sweeps.studies.generator.plan`), as :func:`load` reads one."""
    cands = dict(CANDIDATES) if cfg.candidates is None else {n: CANDIDATES[n] for n in cfg.candidates}
    cache = EvalCache()
    out: dict[str, list[dict]] = {"design": [], "null": [], "control": [], "hidden": []}
    for job in plan(cfg.model, cands, replicates, design_points, nulls, controls, hidden, control_seed, hidden_seed):
        try:
            node = run_job(cfg.ms, job, cfg.model, cfg.size, cache, cfg.experiments)
        except Exception as e:  # noqa: BLE001  (a failed run is recorded, as the campaign's file does)
            node = {"values": {}, "failed": ["all"], "jammed": False, "error": repr(e)}
        out[job["kind"]].append({**job, "node": node})
    return out


def analyse(cfg: Setting, recs: dict) -> dict:
    """The whole analysis of a campaign's records: null statistics, thresholds, rows and the table."""
    nulls = [r for r in recs["null"] if not r["node"]["failed"]]
    stats = null_statistics(cfg, recs["design"], nulls)
    th = thresholds(stats)
    st = make_study(cfg, recs["design"], nulls)
    rows = evaluate(cfg, st, recs["control"] + recs["hidden"], th)
    return {"null": stats, "thresholds": th, "rows": rows, "table": table(rows),
            "design": {"replicates": int(st.design.replicate.sum()), "nodes": int((~st.design.replicate).sum())}}


def _ci(r: dict) -> str:
    lo, hi = r["wilson95"]
    return f"{r['k']} of {r['n']} ({100 * r['rate']:.0f} %; 95 %: {100 * lo:.0f}–{100 * hi:.0f} %)" if r["n"] else "—"


def markdown(res: dict) -> str:
    """The null's thresholds, the rates with their intervals and one line per set, as Markdown."""
    th, t = res["thresholds"], res["table"]
    lines = [f"Null ({th['n']} realisations, each left out of the emulator): baseline χ² median "
             f"{th['chi2_quantiles'][0.5]:.1f}, 95 % {th['chi2_quantiles'][0.95]:.1f}, largest {th['chi2_bound']:.1f} "
             f"(χ²₉₅ of the features: {th['chi2_p95_reference']:.1f}, exceeded by {th['exceed_chi2_p95']}); best "
             f"candidate's gain median {th['gain_quantiles'][0.5]:.1f}, 95 % {th['gain_quantiles'][0.95]:.1f}, "
             f"largest {th['margin_baseline']:.1f}.", "",
             "| rate | count (Wilson 95 %) |", "|---|---|",
             f"| controls: no cause needed | {_ci(t['controls']['right'])} |",
             f"| controls: false cause (named or tied) | {_ci(t['controls']['false_cause'])} |",
             f"| controls: none explains | {_ci(t['controls']['none'])} |"]
    for label, key in (("hidden", "hidden"), ("hidden, carried at ≥ 3 σ", "hidden_3sigma")):
        for k in (*KINDS, "named_or_tied"):
            lines.append(f"| {label}: {k.replace('_', ' ')} | {_ci(t[key][k])} |")
    ev = t["evidence_right"]
    lines += [f"| coverage of the true value (named or tied) | {_ci(t['coverage'])} |",
              f"| by evidence alone: controls with the baseline most probable | {_ci(ev['controls'])} |",
              f"| by evidence alone: hidden sets with the truth most probable | {_ci(ev['hidden'])} |",
              "", "| set (seed) | hidden | strength (max \\|z\\|) | answer | outcome | covered |",
              "|---|---|---|---|---|---|"]
    for r in res["rows"]:
        hv = ", ".join(f"{p.split('.')[-1]} {v:.3g}" for p, v in r["values"].items()) or "—"
        if r["outcome"] == "failed run":
            lines.append(f"| {r.get('kind', '')} ({r['seed']}) | {hv} | — | — | failed run | — |")
            continue
        what = r["named"] or (" / ".join(r["tied"]) if r["status"] == "ambiguous" else r["status"])
        cov = "—" if r["covered"] is None else ("yes" if r["covered"] else "no")
        lines.append(f"| {r['kind']} ({r['seed']}) | {r['truth'] or 'control'}: {hv} | {r['strength']:.1f} | {what} "
                     f"| {r['outcome']} | {cov} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", help="the campaign's JSON lines (benchmarks/diagnosis_campaign.py)")
    ap.add_argument("--out", required=True, help="the analysis as JSON (and beside it the same name .md)")
    ap.add_argument("--sets", default=None, help="controls and hidden sets from another file (a second round)")
    ap.add_argument("--nu", type=float, default=None, help="Student-t likelihood's dof (default: Gaussian)")
    ap.add_argument("--surface", default="quadratic", help="the emulator's surfaces: quadratic or gp")
    ap.add_argument("--decision", default="margins", help="how a cause is named: margins or evidence")
    ap.add_argument("--discrepancy", default=None, help='JSON: quantity -> relative sd of the model\'s discrepancy')
    ap.add_argument("--model-prior", default=None, help='JSON: {"baseline", "single", "pair"} -> prior weight')
    ap.add_argument("--rig", choices=("mini", "slice"), default="mini")
    ap.add_argument("--candidates", default=None, help="comma-separated candidate names (default: all five)")
    a = ap.parse_args(argv)
    recs = load(a.runs)
    if a.sets:
        other = load(a.sets)
        recs["control"], recs["hidden"] = other["control"], other["hidden"]
    cands = tuple(t.strip() for t in a.candidates.split(",")) if a.candidates else None
    rig = ({"layout": blindset.slice_layout(), "model": {}, "size": "full"} if a.rig == "slice" else {})
    res = analyse(Setting(nu=a.nu, surface=a.surface, decision=a.decision, candidates=cands,
                          discrepancy=json.loads(a.discrepancy) if a.discrepancy else None,
                          model_prior=json.loads(a.model_prior) if a.model_prior else None, **rig), recs)
    Path(a.out).write_text(json.dumps(res, indent=1, default=float))
    Path(a.out).with_suffix(".md").write_text(markdown(res))
    print(json.dumps({"thresholds": res["thresholds"], "table": res["table"]}, indent=1, default=float))


if __name__ == "__main__":
    main()
