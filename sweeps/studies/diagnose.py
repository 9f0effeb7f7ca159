"""Diagnosis: which missing physics (one effect, two at once, or none) explains a model's residuals.

Procedure
---------
1. **Features** (:mod:`sweeps.studies.features`): the observables are mapped (invertibly) onto
   near-independent features — per discharge the flow level ln Q, the wall/bulk velocity ratios, the
   boxes' shares of the flow; rolling times as 1/t²; the rest as they are — with the data's measurement
   covariance.
2. **Design** (:mod:`sweeps.studies.sampling`): ``replicates`` runs of the baseline model with independent
   fill seeds and a space-filling (scrambled Halton) set of ``design_points`` nodes over ALL candidates'
   parameters within their physical ranges, each node one run with its own seed. Runs are cached
   (:class:`sweeps.studies.evalcache.EvalCache`): data sets diagnosed with the same layout, model and seed
   share them.
3. **Emulator** (:mod:`sweeps.studies.emulator`): a quadratic surface per feature over the design, with
   a noise term (the realisation scatter of one run: the larger of the replicates' variance and the fit's
   residual mean square) and the surface's own predictive variance.
   Failed, jammed or clogging runs (flow below a quarter of the replicates') are data: left out of the
   surfaces of the features they lack or cannot be fitted with, and a fit among them is flagged.
   ``surface="gp"``: a Gaussian process per feature instead (:mod:`sweeps.studies.gp_surface`: a plane, an
   ARD process and a learned nugget).
4. **Model choice** (:mod:`sweeps.studies.selection`): every single candidate and every pair of them is
   scored by K-fold prediction over the features (fit on all but one, predict it; the posterior-predictive
   log density, no added penalty); weights ∝ exp(−score/2). A cause is named only when it beats the
   baseline by ``margin_baseline`` and the runner-up by ``margin``; else "ambiguous between A and B" with
   the feature that would separate them, or "no cause needed" (no candidate beats the baseline by
   ``margin_baseline`` and the baseline is consistent with the data under the same noise model), or "none
   explains the residuals".
   ``chi2_bound`` and ``margin_baseline`` may come from a measured null (:mod:`sweeps.studies.rates`:
   baseline realisations diagnosed like data) instead of χ²₉₅ and the hand-set margin; each model's log
   evidence and posterior probability under stated priors are reported beside the decision.
   ``decision="evidence"`` decides by those posterior probabilities instead
   (:func:`sweeps.studies.selection.decide_by_evidence`: the smallest set of candidates holding 80 % of the
   posterior beyond the baseline, the baseline's floor ``baseline_floor`` measured on a null), and
   ``discrepancy`` adds a stated model-discrepancy term to the measurement covariance.
5. **Fit**: posterior median with 68 % / 95 % credible intervals over the physical range; a fit whose
   interval reaches a bound says so. Gain: the features' z before (baseline) and after (fit).

JSON schema of :func:`diagnose` (parameter values in their own units)::

    {"set", "size", "apparatus" (:func:`sweeps.studies.validate.apparatus_used`), "seed", "model", "replicates",
     "design_points", "margin", "margin_baseline", "data_realisations", "chi2_bound", "nu", "discrepancy",
     "surface", "decision", "baseline_floor", "model_prior",
     "features": {name: {"kind", "measured", "sigma_meas", "noise_sd", "predicted_baseline",
                         "sigma_baseline", "z_baseline", "censored"}},
     "observables": {name: {"measured", "uncertainty", "replicate_mean", "replicate_sd", "z", "unit"}},
     "design": {"params", "nodes": [{"u": {p: value}, "seed", "replicate", "failed", "jammed"}],
                "emulator": {feature: {"nodes", "terms", "noise_sd", "replicate_sd", "residual_sd", ...}}},
     "baseline": {"score", "chi2", "chi2_p95", "consistent", "weight"},
     "candidates": [{"name", "members", "params": {p: {"value", "ci68", "ci95", "at_bound"}}, "score",
                     "delta_score", "weight", "chi2", "chi2_p95", "consistent", "near_failed",
                     "heldout_logp": {feature: lnp}, "z_fit": {feature: z}}],   (best score first)
     "cause": {"status": "cause found" | "ambiguous" | "no cause needed" | "none explains the residuals",
               "name": str | None, "tied": [...], "separating": {"feature", "difference_sigma", "hint"} | None,
               "evidence": str},
     "gain": {feature: {"z_before", "z_after"}} | None,
     "runs", "cache_hits", "elapsed_s"}

Adding a candidate
------------------
Add a :class:`Candidate` to :data:`CANDIDATES`: its parameter (a name of :data:`sweeps.studies.calibrate.PARAMETERS`,
with a physical range in :data:`sweeps.studies.sampling.RANGES`; make the experiments read it and say in
:func:`sweeps.studies.sampling.acts` which experiments it can change), what physics it stands for, and its
signature: the measurement that shows it most directly.
"""

from __future__ import annotations

import itertools
import math
import time
from dataclasses import dataclass

import numpy as np
from scipy.stats import chi2 as chi2_dist

from sweeps.studies import sampling as dsg
from sweeps.studies.emulator import Emulator
from sweeps.studies.evalcache import EvalCache
from sweeps.studies.features import dtransform, feature_map, measured
from sweeps.studies.selection import (
    MARGIN,
    MARGIN_BASELINE,
    Problem,
    decide,
    decide_by_evidence,
    model_posterior,
    score_candidate,
    separating_feature,
)
from sweeps.studies.validate import apparatus_note, apparatus_used, as_set


@dataclass(frozen=True)
class Candidate:
    """A candidate missing effect: the parameters that switch it on, the physics, the signature."""

    name: str
    params: tuple[str, ...]
    doc: str
    signature: str = ""


#: the candidate causes, by name
CANDIDATES: dict[str, Candidate] = {c.name: c for c in (
    Candidate("glass_wall_friction", ("particle_glass.friction",),
              "Sliding friction at the glass front wall differs from the bulk's (scratched / charged glass): "
              "slows the wall layer the camera sees relative to the bulk.",
              "the wall/bulk velocity ratio of a discharge (a camera at the glass and a bulk measurement), or a "
              "slide of one sphere down a glass V"),
    Candidate("rolling_resistance", ("all.rolling_friction",),
              "Rolling resistance μr of all contacts (surface roughness, asphericity): slows a rolling sphere, "
              "raises repose, slows shear zones.",
              "the rolling time of one sphere on the bar (at two inclinations)"),
    Candidate("size_spread", ("particles.size_spread",),
              "Polydispersity: radii uniform in r (1 ± spread) instead of monosized; denser packing, weaker "
              "wall layering.",
              "the packing fraction (of the bed or of a beaker) and a sieve analysis"),
    Candidate("cohesion", ("all.cohesion",),
              "Cohesion (moisture, electrostatics; SJKR k_c π R* δ) at particle-particle and particle-wall "
              "contacts: lowers the flow, loosens packing.",
              "the packing fraction, and the flow against outlet width (cohesion bends the Beverloo line)"),
    Candidate("outlet_width", ("apparatus.outlet_delta_mm",),
              "Effective outlet width ≠ nominal (burrs / roughness at the lips, a misread gap): scales the flow "
              "and every velocity together, nothing else.",
              "the flow at a second outlet width (Beverloo: Q^(2/3) linear in the width), or a gauge of the slot"),
)}


def chi2_p95(n: int) -> float:
    """95 % quantile of χ² with n degrees of freedom."""
    return float(chi2_dist.ppf(0.95, n))


def _feature_errors(fm, node: dict) -> np.ndarray:
    """Within-run σ of each feature at one node, from the runs' ``<name>.err`` (batch means), squared."""
    v = node["values"]
    out = np.zeros(len(fm))
    for i, f in enumerate(fm.features):
        s = 0.0
        for n, c in f.terms:
            e = v.get(n + ".err", 0.0)
            x = v.get(n, math.nan)
            if not (math.isfinite(e) and math.isfinite(x)) or x == 0:
                continue
            s += (c * dtransform(fm.quantities[n], x) * e) ** 2
        out[i] = s
    return out


#: the ways of naming a cause (``diagnose(decision=...)``)
DECISIONS = ("margins", "evidence")
#: the baseline's posterior at or above which the evidence decision needs no cause, when none was measured
BASELINE_FLOOR = 0.5

#: a discharge whose flow is below this fraction of the replicates' mean is clogging, not flowing
CLOG_FRACTION = 0.25


def _clogged(fm, F: np.ndarray, replicate: np.ndarray, i: int) -> list[str]:
    """The discharge setups (feature groups) in which node i clogs: its flow level (or its flow against
    another width's) below ``CLOG_FRACTION`` of the replicates' mean. Intermittent clogging is a different
    regime from the flow a quadratic surface follows: those nodes are kept as data (jammed / clogged) but not
    fitted."""
    out = []
    for k, ft in enumerate(fm.features):
        if ft.kind not in ("level", "width_ratio"):
            continue
        ref = np.nanmean(F[replicate, k])
        if np.isfinite(F[i, k]) and F[i, k] < ref + math.log(CLOG_FRACTION):
            out.append(ft.setup)
    return out


def _touches(fm, ft, groups: list[str]) -> bool:
    """Whether a feature is, or reads an observable of, one of the setups ``groups``."""
    return ft.setup in groups or any(fm.owner.get(n) in groups for n, _ in ft.terms)


def _active(fm, ms, params) -> np.ndarray:
    """features x params: whether the parameter can act on the experiment of the feature's observables."""
    where = {}
    for exp, setup in ms.runs():
        for r in setup["observables"]:
            where[r["name"]] = (exp, setup)
    return np.array([[any(dsg.acts(p, *where[n]) for n, _ in f.terms) for p in params] for f in fm.features])


def _candidates(candidates) -> list[Candidate]:
    if candidates is None:
        return list(CANDIDATES.values())
    if isinstance(candidates, dict):
        return list(candidates.values())
    check_candidates(candidates)
    return [CANDIDATES[c] for c in candidates]


def check_candidates(names) -> None:
    """Raise ValueError unless ``names`` is a non-empty list of names of :data:`CANDIDATES`."""
    unknown = [c for c in names if c not in CANDIDATES]
    if unknown or not names:
        raise ValueError(f"candidates: {', '.join(unknown) or 'none given'} not among {', '.join(CANDIDATES)}")


@dataclass
class Study:
    """What every data set of one layout shares: features, candidates, design, its runs and the emulator."""

    fm: object
    cands: list
    params: tuple
    lo: np.ndarray
    hi: np.ndarray
    u0: np.ndarray
    design: object
    nodes: list
    emulator: Emulator


def prepare(ms, model, size, seed, candidates, cache, experiments, replicates, design_points,
            design_seed=0, executor=None, surface: str = "quadratic") -> Study:
    """Run (or read from the cache) the design of a layout and fit the emulator (steps 1–3 of the module doc)."""
    if replicates < 2:
        raise ValueError(f"replicates must be >= 2 (their scatter is part of the noise model), got {replicates}")
    if design_points < 0:
        raise ValueError(f"design_points must be >= 0, got {design_points}")
    params = _params(ms, candidates)
    des = dsg.make_design(params, model, design_points, replicates, seed, design_seed)
    nodes = dsg.run_design(ms, model, des, size, cache, experiments, executor)
    return study_from_nodes(ms, model, candidates, des, nodes, surface)


def _params(ms, candidates) -> tuple:
    """The parameters of the candidates that can act on the set's experiments."""
    cands = [c for c in _candidates(candidates) if any(dsg.acts(p, e, s) for p in c.params for e, s in ms.runs())]
    return tuple(dict.fromkeys(p for c in cands for p in c.params))


def study_from_nodes(ms, model, candidates, des, nodes: list[dict], surface: str = "quadratic") -> Study:
    """The emulator of a design whose nodes were run (:func:`sweeps.studies.sampling.evaluate_node`'s dicts, in
    the order of ``des``): features, clogging, failed nodes and the surfaces (steps 1 and 3 of the module doc).
    ``des`` may hold more baseline replicates than :func:`prepare` makes (any fill seeds); ``surface`` names the
    emulator's surfaces (:data:`sweeps.studies.emulator.SURFACES`)."""
    fm = feature_map(ms)
    cands = [c for c in _candidates(candidates) if any(dsg.acts(p, e, s) for p in c.params for e, s in ms.runs())]
    params = _params(ms, candidates)
    if tuple(des.params) != params:
        raise ValueError(f"design parameters {tuple(des.params)} differ from the candidates' {params}")
    lo, hi = dsg.u_bounds(params)
    u0 = dsg.baseline_u(params, model)
    nodes = [dict(nd) for nd in nodes]
    F = np.array([fm.values(nd["values"], censored_as_nan=True) for nd in nodes])
    err2 = np.array([_feature_errors(fm, nd) for nd in nodes])
    for i, nd in enumerate(nodes):
        nd["clogged"] = _clogged(fm, F, des.replicate, i)
        for k, ft in enumerate(fm.features):
            if _touches(fm, ft, nd["clogged"]):
                F[i, k] = np.nan
    failed = np.array([bool(nd["failed"]) or nd["jammed"] or bool(nd["clogged"]) for nd in nodes])
    em = Emulator(params, lo, hi, des.u, F, des.replicate, err2, failed, _active(fm, ms, params),
                  [f.setup for f in fm.features], surface)
    return Study(fm, cands, params, lo, hi, u0, des, nodes, em)


def _score_all(pb, cands, params, lo, hi, pairs: bool) -> list[dict]:
    """Each candidate, and each pair of candidates with no parameter in common, scored on the problem."""
    scored = []
    singles = [(c.name, [c.name], [params.index(p) for p in c.params]) for c in cands]
    combos = list(singles)
    if pairs:
        for (na, _, ia), (nb, _, ib) in itertools.combinations(singles, 2):
            if not set(ia) & set(ib):
                combos.append((f"{na}+{nb}", [na, nb], ia + ib))
    for name, members, idx in combos:
        r = score_candidate(pb, idx, lo, hi)
        r.update(name=name, members=members, idx=idx)
        scored.append(r)
    return scored


def _feature_report(pb, fm, f, cov, cens, em, u0, base) -> dict:
    """Per feature: measured, its σ, the realisation noise, the baseline's prediction and z."""
    mu0, sd0 = pb.predict_at(u0)
    features = {}
    for k, ft in enumerate(fm.features):
        features[ft.name] = {"kind": ft.kind, "measured": float(f[k]), "sigma_meas": float(math.sqrt(cov[k, k])),
                             "noise_sd": float(math.sqrt(em.noise_var[k])), "predicted_baseline": float(mu0[k]),
                             "sigma_baseline": float(sd0[k]), "z_baseline": float(base["z_fit"][k]),
                             "censored": float(cens[k])}
    return features


def _observable_report(ms, nodes, des) -> dict:
    """Per observable: measured, the baseline replicates' mean and sd, and z."""
    reps = [nd["values"] for nd, r in zip(nodes, des.replicate, strict=True) if r]
    observables = {}
    for o in ms.observables:
        xs = np.array([v.get(o.name, math.nan) for v in reps], float)
        m, s = float(np.mean(xs)), float(np.std(xs, ddof=1)) if len(xs) > 1 else 0.0
        observables[o.name] = {"measured": o.value_si, "uncertainty": o.uncertainty_si, "replicate_mean": m,
                               "replicate_sd": s, "z": (m - o.value_si) / math.hypot(o.uncertainty_si, s)
                               if math.isfinite(m) else math.nan, "unit": o.si_unit}
    return observables


def _phys(p: str, u) -> float:
    return dsg.from_u(p, float(u))


def _candidate_report(scored: list[dict], params, base: dict, choice: dict, names) -> list[dict]:
    """The scored candidates, best first, with their parameters in physical units and intervals."""
    cand_out = []
    for r in sorted(scored, key=lambda r: r["score"]):
        ps = {}
        for j, i in enumerate(r["idx"]):
            p = params[i]
            q = r["params"][j]
            ps[p] = {"value": _phys(p, q["median_u"]), "ci68": [_phys(p, x) for x in q["ci68_u"]],
                     "ci95": [_phys(p, x) for x in q["ci95_u"]], "at_bound": q["at_bound"]}
        cand_out.append({"name": r["name"], "members": r["members"], "params": ps, "score": r["score"],
                         "delta_score": r["score"] - base["score"], "weight": choice["weights"][r["name"]],
                         "chi2": r["chi2"], "chi2_p95": r["chi2_p95"], "consistent": r["consistent"],
                         "near_failed": r["near_failed"], "counted": r["name"] in choice["counted"],
                         "log_evidence": r["log_evidence"], "posterior": choice["posterior"][r["name"]],
                         "heldout_logp": dict(zip(names, map(float, r["heldout_logp"]), strict=True)),
                         "z_fit": dict(zip(names, map(float, r["z_fit"]), strict=True))})
    return cand_out


def _cause(choice: dict, by: dict, cand_out: list[dict], base: dict, pb, cands, names, margin: float,
           margin_baseline: float) -> dict:
    """The answer: its status, the named or tied candidates, the evidence in words and, when two candidates tie,
    the feature that would separate them."""
    cause = {"status": choice["status"], "name": choice["name"], "tied": choice["tied"], "separating": None}
    best = cand_out[0] if cand_out else None
    lead = f"baseline score {base['score']:.1f}"
    if choice["status"] == "ambiguous":
        a, b = by[choice["tied"][0]], by[choice["tied"][1]]
        feat, d = separating_feature(pb, a, b, names)
        hint = "; ".join(f"{c.name}: {c.signature}" for c in cands if c.name in a["members"] + b["members"])
        cause["separating"] = {"feature": feat, "difference_sigma": d,
                               "hint": hint if d < 2 else f"{feat} differs by {d:.1f} σ between the two fits"}
        cause["evidence"] = (f"ambiguous between {' and '.join(choice['tied'])}: scores "
                             + ", ".join(format(by[n]["score"], ".1f") for n in choice["tied"])
                             + f" within Δ = {margin:g} "
                             f"({lead}); " + (f"{feat} separates them by {d:.1f} σ" if d >= 2 else
                                              f"no feature of this set separates them by 2 σ (best {feat}, "
                                              f"{d:.1f} σ): measure {hint}"))
    elif choice["status"] == "cause found":
        c = next(x for x in cand_out if x["name"] == choice["name"])
        runner = next((x for x in cand_out if x["name"] != c["name"] and x["counted"]), None)
        pv = ", ".join(f"{p} = {v['value']:.4g} (95 %: {v['ci95'][0]:.4g} – {v['ci95'][1]:.4g})"
                       + (" AT A BOUND of its range" if v["at_bound"] else "") for p, v in c["params"].items())
        cause["evidence"] = (f"score {c['score']:.1f} vs {lead}" + (f" and runner-up {runner['name']} "
                             f"{runner['score']:.1f}" if runner else "") + f" (margin {margin:g}); {pv}; χ² at the "
                             f"fit {c['chi2']:.1f} ≤ {c['chi2_p95']:.1f}" + (" — the fit lies among failed / jammed "
                                                                             "runs" if c["near_failed"] else ""))
    elif choice["status"] == "no cause needed":
        cause["evidence"] = (f"no candidate beats the {lead} by {margin_baseline:g} (best "
                             f"{best['name'] if best else '-'} {best['score'] if best else math.nan:.1f}); χ² at the "
                             f"baseline {base['chi2']:.1f} ≤ {base['chi2_p95']:.1f}")
    else:
        cause["evidence"] = (f"best {best['name'] if best else '-'} ({best['score'] if best else math.nan:.1f}, χ² "
                             f"at its fit {best['chi2'] if best else math.nan:.1f}) vs {lead} (χ² {base['chi2']:.1f},"
                             f" 95 % bound {base['chi2_p95']:.1f}): residuals remain")
    return cause


def _posterior_words(choice: dict, posterior: dict, floor: float) -> str:
    """What the evidence decision read: the baseline's posterior against its floor, and the shares of the
    posterior beyond the baseline that the credible candidates hold."""
    words = f"baseline posterior {posterior['baseline']:.2f} (floor {floor:.2f})"
    rest = 1.0 - posterior["baseline"]
    if choice.get("credible") and rest > 0:
        words += "; beyond it " + ", ".join(f"{n} {posterior[n] / rest:.2f}" for n in choice["credible"])
    return words + "; "


def _design_report(params, des, nodes, em, names) -> dict:
    """The design's nodes (parameters, seed, replicate, failed / jammed / clogged) and the emulator's surfaces."""
    return {"params": list(params),
            "nodes": [{"u": {p: _phys(p, x) for p, x in zip(params, des.u[i], strict=True)},
                       "seed": int(des.seeds[i]), "replicate": bool(des.replicate[i]),
                       "failed": nodes[i]["failed"], "jammed": nodes[i]["jammed"],
                       "clogged": bool(nodes[i]["clogged"])}
                      for i in range(des.n)],
            "emulator": {n: s.summary() for n, s in zip(names, em.surfaces, strict=True)}}


def diagnose(mset, model: dict | None = None, size: str = "full", seed: int = 0, candidates=None, cache=None,
             experiments=None, replicates: int = 4, design_points: int = 20, pairs: bool = True,
             margin: float = MARGIN, data_realisations: float = 1.0, design_seed: int = 0,
             margin_baseline: float = MARGIN_BASELINE, executor=None, chi2_bound: float | None = None,
             study: Study | None = None, nu: float | None = None, discrepancy: dict | None = None,
             surface: str = "quadratic", decision: str = "margins", baseline_floor: float = BASELINE_FLOOR,
             model_prior: dict | None = None) -> dict:
    """Name the effect (or two) that explains the residuals of ``model`` against ``mset`` (module doc).

    Parameters
    ----------
    mset : MeasurementSet, path, name or dict
    model : dict, optional
        The baseline ``[model]`` table.
    size : {"full", "small"}
        Passed to every experiment.
    seed : int
        Base fill seed: the replicates run with ``seed .. seed + replicates − 1``, the design nodes with
        ``seed + 1000 ..`` (:func:`sweeps.studies.sampling.diagnosis_seeds`). Data meant to test the diagnosis
        must come from other seeds.
    candidates : list of names, dict of Candidate, or None
        Default: all of :data:`CANDIDATES`.
    cache : dict, directory or EvalCache, optional
        Shared evaluations: sets with the same layout reuse the design's runs.
    experiments : mapping, optional
        Experiment name -> function (default :data:`sweeps.studies.experiments.EXPERIMENTS`).
    replicates : int
        Baseline runs with independent seeds (at least 2: their scatter is part of the noise term).
    design_points : int
        Space-filling (scrambled Halton) nodes over the candidates' parameters.
    pairs : bool
        Also score every two candidates at once.
    margin : float
        Δscore a cause must win by over the runner-up candidate.
    margin_baseline : float
        Δscore the best candidate must win by over the baseline before any cause is named, and a pair by
        over each of its single effects.
    data_realisations : float
        How many independent realisations (fills) the data average: the realisation scatter of the data is
        σ²_noise / n; 0 when the data's uncertainties already include it.
    design_seed : int
        Seed of the scrambled Halton sequence.
    executor : sweeps.executors.Executor, optional
        Runs the design's nodes side by side (``--jobs``, ``--scheduler``); default one after the other here.
    chi2_bound : float, optional
        The "no cause needed" bound on the baseline's χ² and the consistency bound of every fit, measured on
        baseline realisations (:mod:`sweeps.studies.rates`); default the 95 % quantile of χ²(K − n_params).
    nu : float, optional
        Score with a Student-t likelihood of ν degrees of freedom (:class:`sweeps.studies.selection.Problem`);
        default Gaussian.
    discrepancy : dict, optional
        The model-discrepancy term (Kennedy & O'Hagan 2001, J. R. Stat. Soc. B 63:425, sec. 4.3): a systematic
        error δ of the model common to every candidate, Gaussian with zero mean and a stated relative sd per
        quantity (``{"fill_packing_fraction": 0.007}``: the model's packing trusted to 0.7 %). δ does not depend
        on the parameters, so it integrates out analytically: Σ_δ = J diag((τ_q |y|)²) Jᵀ joins the measurement
        covariance, and a systematic offset of that size is not taken for a second cause. Default none.
    surface : {"quadratic", "gp"}
        The emulator's surface per feature (:data:`sweeps.studies.emulator.SURFACES`).
    decision : {"margins", "evidence"}
        Name the cause by the K-fold scores and their margins (:func:`sweeps.studies.selection.decide`) or by
        the posterior model probabilities (:func:`sweeps.studies.selection.decide_by_evidence`).
    baseline_floor : float
        With ``decision="evidence"``: the baseline's posterior at or above which no cause is needed (measured on
        baseline realisations by :mod:`sweeps.studies.rates`).
    model_prior : dict, optional
        The prior of the three levels of model, ``{"baseline", "single", "pair"}`` (normalised; each level's
        share split equally between its models); default :data:`sweeps.studies.selection.MODEL_PRIOR`.
    study : Study, optional
        A design already run and fitted (:func:`study_from_nodes`); then ``replicates``, ``design_points``,
        ``seed`` and ``design_seed`` only label the result.

    Returns
    -------
    dict
        See the module docstring for the schema.
    """
    if data_realisations < 0:
        raise ValueError(f"data_realisations must be >= 0, got {data_realisations}")
    if decision not in DECISIONS:
        raise ValueError(f"decision must be one of {', '.join(DECISIONS)}, got {decision!r}")
    if not 0 < baseline_floor <= 1:
        raise ValueError(f"baseline_floor must be in (0, 1], got {baseline_floor}")
    ms = as_set(mset)
    cache = cache if isinstance(cache, EvalCache) else EvalCache(cache)
    t0 = time.perf_counter()
    misses0, hits0 = cache.misses, cache.hits
    st = study if study is not None else prepare(ms, model, size, seed, candidates, cache, experiments, replicates,
                                                 design_points, design_seed, executor, surface)
    fm, cands, params, lo, hi, u0, des, nodes, em = (st.fm, st.cands, st.params, st.lo, st.hi, st.u0, st.design,
                                                     st.nodes, st.emulator)
    f, cov, cens = measured(ms, fm)
    cov = cov + discrepancy_covariance(ms, fm, discrepancy)
    noise_factor = 0.0 if data_realisations == 0 else 1.0 / data_realisations
    pb = Problem(f, cov, cens, em, u0, noise_factor, chi2_bound, nu)

    base = score_candidate(pb, [], lo, hi)
    scored = _score_all(pb, cands, params, lo, hi, pairs)
    posterior = model_posterior(base, scored, model_prior)
    if decision == "evidence":
        choice = decide_by_evidence(scored, base, posterior, baseline_floor)
    else:
        choice = decide(scored, dict(base), margin, margin_baseline)

    names = fm.names
    features = _feature_report(pb, fm, f, cov, cens, em, u0, base)
    observables = _observable_report(ms, nodes, des)

    cand_out = _candidate_report(scored, params, base, dict(choice, posterior=posterior), names)
    by = {r["name"]: r for r in scored}
    cause = _cause(choice, by, cand_out, base, pb, cands, names, margin, margin_baseline)
    if decision == "evidence":
        cause["evidence"] = _posterior_words(choice, posterior, baseline_floor) + cause["evidence"]
    gain = None
    if choice["status"] == "cause found":
        zf = by[choice["name"]]["z_fit"]
        gain = {n: {"z_before": float(base["z_fit"][k]), "z_after": float(zf[k])} for k, n in enumerate(names)}
    return {"set": ms.name, "size": size, "apparatus": apparatus_used(ms, size), "seed": int(seed),
            "model": dict(model or {}), "replicates": replicates,
            "design_points": design_points, "margin": margin, "margin_baseline": margin_baseline,
            "data_realisations": data_realisations, "chi2_bound": chi2_bound, "nu": nu,
            "discrepancy": dict(discrepancy or {}), "surface": surface, "decision": decision,
            "baseline_floor": baseline_floor if decision == "evidence" else None,
            "model_prior": model_prior,
            "features": features, "observables": observables,
            "design": _design_report(params, des, nodes, em, names),
            "baseline": {"score": base["score"], "chi2": base["chi2"], "chi2_p95": base["chi2_p95"],
                         "consistent": base["consistent"], "weight": choice["weights"]["baseline"],
                         "log_evidence": base["log_evidence"], "posterior": posterior["baseline"]},
            "candidates": cand_out, "cause": cause, "gain": gain,
            "runs": cache.misses - misses0, "cache_hits": cache.hits - hits0, "elapsed_s": time.perf_counter() - t0}


def discrepancy_covariance(ms, fm, discrepancy: dict | None) -> np.ndarray:
    """Σ_δ of the features from relative sds per quantity (``diagnose(discrepancy=...)``); zeros for none."""
    from sweeps.studies.data import QUANTITIES

    K = len(fm)
    if not discrepancy:
        return np.zeros((K, K))
    for q, v in discrepancy.items():
        if q not in QUANTITIES:
            raise ValueError(f"discrepancy: unknown quantity {q!r} (one of {', '.join(QUANTITIES)})")
        if not (math.isfinite(float(v)) and 0 <= float(v) < 1):
            raise ValueError(f"discrepancy[{q!r}] must be a relative sd in [0, 1), got {v}")
    obs = {o.name: (o.value_si if math.isfinite(o.value_si) else 1.0) for o in ms.observables}
    sig = {o.name: float(discrepancy.get(o.quantity, 0.0)) * abs(obs[o.name]) for o in ms.observables}
    return fm.covariance(obs, sig)


def coverage(result: dict, truth: dict[str, float], level: str = "ci95") -> bool | None:
    """Whether the named cause's interval covers the true values (None when no single cause was named)."""
    c = next((x for x in result["candidates"] if x["name"] == result["cause"]["name"]), None)
    if c is None:
        return None
    return all(p in truth and c["params"][p][level][0] <= truth[p] <= c["params"][p][level][1] for p in c["params"])


def markdown(result: dict) -> str:
    """A short Markdown report of a diagnosis."""
    note = apparatus_note(result["set"], result["apparatus"]) if "apparatus" in result else None
    lines = [f"# Diagnosis: {result['set']}", "",
             f"size = {result['size']}, seed = {result['seed']}, {result['replicates']} replicates + "
             f"{result['design_points']} design nodes, {result['runs']} new runs, {result['elapsed_s']:.1f} s", "",
             *([note, ""] if note else []),
             "## Features", "", "| feature | measured | σ meas | σ realisation | baseline | z |",
             "|---|---|---|---|---|---|"]
    for k, r in result["features"].items():
        lines.append(f"| {k} | {r['measured']:.4g} | {r['sigma_meas']:.2g} | {r['noise_sd']:.2g} | "
                     f"{r['predicted_baseline']:.4g} | {r['z_baseline']:+.2f} |")
    b = result["baseline"]
    lines += ["", f"Baseline: score {b['score']:.1f}, χ² {b['chi2']:.1f} (95 %: {b['chi2_p95']:.1f}), weight "
              f"{b['weight']:.3g}", "", "## Candidates", "",
              "| candidate | parameters (median, 95 % interval) | score | Δ vs baseline | weight | χ² at fit |",
              "|---|---|---|---|---|---|"]
    for c in result["candidates"]:
        pv = "; ".join(f"{p} = {v['value']:.4g} [{v['ci95'][0]:.4g}, {v['ci95'][1]:.4g}]"
                       + (" (bound)" if v["at_bound"] else "") for p, v in c["params"].items())
        lines.append(f"| {c['name']} | {pv} | {c['score']:.1f} | {c['delta_score']:+.1f} | {c['weight']:.3g} | "
                     f"{c['chi2']:.1f} |")
    c = result["cause"]
    title = c["name"] or (f"ambiguous between {' and '.join(c['tied'])}" if c["status"] == "ambiguous" else c["status"])
    lines += ["", "## Cause", "", f"**{title}** — {c['evidence']}", ""]
    if result.get("gain"):
        lines += ["## Gain", "", "| feature | z before | z after |", "|---|---|---|"]
        lines += [f"| {k} | {r['z_before']:+.2f} | {r['z_after']:+.2f} |" for k, r in result["gain"].items()]
        lines.append("")
    return "\n".join(lines)

