"""Hidden sets from a simulator that is not the design's, and the draws of simulation-based calibration.

The diagnosis' design runs one path: the lattice fill, the f32 state, restitution 0.5, Gaussian
"measurement" noise whose σ comes from the noiseless value. Data made the same way test the method on its
own model (an inverse crime: Kaipio & Somersalo 2005, ch. 2). The generator here differs from that path
in ways chosen before any result was seen (docs/diagnose.md, "The blind generator"):

* **f64 state** (``run.precision = "f64"``, :func:`sweeps.studies.experiments.run_discharge_f64`): another
  discretisation of every discharge; the rolling runs are f64 in the design too;
* **restitution nuisance**: every contact pair's normal restitution drawn per set uniform in 0.5 ± 0.1 (not a
  candidate; the design keeps 0.5); it reaches the rolling runs too, so their results are the set's own;
* **heavier-tailed noise**: Student-t with ν = 3 degrees of freedom, scaled to the stated relative σ, and the
  σ reported computed from the noisy value (as an experimenter quotes a relative error of what was read).

Controls (nothing hidden) carry the same nuisances. Hidden values are drawn from the candidates' prior: uniform
in each parameter's search scale u over its range (:data:`sweeps.studies.sampling.RANGES`), the prior the
diagnosis' posterior uses (Talts et al. 2018, arXiv 1804.06788: simulation-based calibration).
"""

from __future__ import annotations

import copy
import math

import numpy as np

from sweeps.studies import sampling as dsg
from sweeps.studies.calibrate import apply
from sweeps.studies.data import QUANTITIES
from sweeps.studies.evalcache import EvalCache

#: the design's restitution and the half-width of the generator's nuisance around it
RESTITUTION = 0.5
RESTITUTION_SPREAD = 0.1
#: degrees of freedom of the generator's Student-t noise (variance ν/(ν−2) = 3 before scaling)
NOISE_DOF = 3.0
#: what a rolling time that did not roll is recorded as (the bar's time cap) [s]
NOT_ROLLED_S = 60.0


class _F64:
    """A discharge function run with ``precision = "f64"`` in its setup."""

    def __init__(self, fn):
        self.fn = fn

    def __call__(self, model, setup, size="full", seed=0, **kw):
        return self.fn(model, {**setup, "precision": "f64"}, size, seed, **kw)


def perturbed_experiments(experiments=None) -> dict:
    """The experiments of the generator: the discharge in f64, the rest as the design's (default
    :data:`sweeps.studies.experiments.EXPERIMENTS`)."""
    from sweeps.studies.experiments import EXPERIMENTS, run_discharge_f64

    if experiments is None:
        return {**EXPERIMENTS, "discharge": run_discharge_f64}
    return {**experiments, "discharge": _F64(experiments["discharge"])}


def draw_values(rng: np.random.Generator, params) -> dict[str, float]:
    """Values of ``params`` drawn uniform in their search scale u over their ranges (the diagnosis' prior)."""
    lo, hi = dsg.u_bounds(params)
    return {p: dsg.from_u(p, float(rng.uniform(a, b))) for p, a, b in zip(params, lo, hi, strict=True)}


def simulate(ms, model: dict | None, values: dict[str, float], size: str, seed: int, perturbed: bool,
             restitution: float = RESTITUTION, cache: EvalCache | None = None, experiments=None) -> dict:
    """The noiseless observables (SI) of one realisation with ``values`` on (fill seed ``seed``).

    ``perturbed``: the generator's path (f64 state, the given restitution on all pairs); else the design's
    own (:func:`sweeps.studies.sampling.evaluate_node`). Returns ``{"values", "failed", "jammed"}``.
    """
    cache = cache if cache is not None else EvalCache()
    m = dict(model or {})
    exps = experiments
    if perturbed:
        m, _ = apply(m, None, {"all.restitution": float(restitution)})
        exps = perturbed_experiments(experiments)
    ps = tuple(values)
    u = np.array([dsg.to_u(p, v) for p, v in values.items()])
    return dsg.evaluate_node(ms, m, ps, u, size, seed, cache, exps)


def noisy_set(layout: dict, values: dict[str, float], rel_sigma: dict, seed: int, heavy: bool,
              name: str) -> dict:
    """A measurement-set dict from noiseless observables: noise at ``rel_sigma`` of each value, Gaussian with σ
    from the noiseless value (the design's path) or (``heavy``) Student-t (ν = :data:`NOISE_DOF`, scaled to that
    σ) with σ reported from the noisy value. A jammed run's flow and velocities are not measured; a sphere that
    did not roll is a censored time at :data:`NOT_ROLLED_S`."""
    rng = np.random.default_rng([int(seed), 7])
    d = copy.deepcopy(layout)
    d["set"] = dict(d["set"], name=name)
    keep = []
    for o in d["observable"]:
        p = values.get(o["name"], math.nan)
        f = QUANTITIES[o["quantity"]][1][o["unit"]]
        if not math.isfinite(p) or p == 0:
            if p == math.inf:
                o["value"], o["uncertainty"], o["censored"] = NOT_ROLLED_S / f, 1.0 / f, "above"
                keep.append(o)
            continue
        rel = rel_sigma[o["quantity"]]
        if heavy:
            t = rng.standard_t(NOISE_DOF) / math.sqrt(NOISE_DOF / (NOISE_DOF - 2.0))
            v = p + rel * abs(p) * t
            o["value"], o["uncertainty"] = v / f, rel * abs(v) / f
        else:
            o["uncertainty"] = rel * abs(p) / f
            o["value"] = p / f + o["uncertainty"] * rng.normal()
        keep.append(o)
    d["observable"] = keep
    return d


#: first fill seeds of the null realisations, the controls and the hidden sets
NULL_SEED, CONTROL_SEED, HIDDEN_SEED = 20_000, 30_000, 40_000


def _nuisance(rng) -> float:
    return float(rng.uniform(RESTITUTION - RESTITUTION_SPREAD, RESTITUTION + RESTITUTION_SPREAD))


def plan(model: dict | None, candidates: dict, replicates: int, design_points: int, nulls: int, controls: int,
         hidden: int, control_seed: int = CONTROL_SEED, hidden_seed: int = HIDDEN_SEED,
         pairs: int | None = None) -> list[dict]:
    """The runs of a campaign (:mod:`sweeps.studies.rates`), in order: the design (replicates, nodes), the nulls,
    then hidden sets and controls in turn (the first control first of all: a failure of the generator's path
    shows at once). A hidden set's candidates: the singles in turn, then each pair once (``pairs``: how many
    pairs at most; default as many as there are, or ``hidden``); its values drawn from the prior
    (:func:`draw_values`) and its restitution from the nuisance's range, from its own seed."""
    import itertools

    params = tuple(p for c in candidates.values() for p in c.params)
    des = dsg.make_design(params, model, design_points, replicates)
    jobs = [{"kind": "design", "seed": int(des.seeds[i]), "replicate": bool(des.replicate[i]),
             "params": list(params), "u": des.u[i].tolist()} for i in range(des.n)]
    jobs += [{"kind": "null", "seed": NULL_SEED + i} for i in range(nulls)]
    singles = [[c] for c in candidates]
    combos = [list(p) for p in itertools.combinations(candidates, 2)]
    n_pair = min(len(combos) if pairs is None else int(pairs), hidden)
    n_single = hidden - n_pair
    models = [singles[i % len(singles)] for i in range(n_single)] + combos[:n_pair]
    hid, ctl = [], []
    for i, names in enumerate(models):
        rng = np.random.default_rng([hidden_seed + i, 11])
        ps = [p for n in names for p in candidates[n].params]
        hid.append({"kind": "hidden", "seed": hidden_seed + i, "truth": names, "values": draw_values(rng, ps),
                    "restitution": _nuisance(rng)})
    for i in range(controls):
        rng = np.random.default_rng([control_seed + i, 11])
        ctl.append({"kind": "control", "seed": control_seed + i, "truth": [], "values": {},
                    "restitution": _nuisance(rng)})
    for a, b in itertools.zip_longest(hid, ctl):
        jobs += [x for x in (a, b) if x is not None]
    return [j for j in jobs if j["seed"] == control_seed] + [j for j in jobs if j["seed"] != control_seed]


def run_job(ms, job: dict, model: dict | None, size: str, cache: EvalCache, experiments=None) -> dict:
    """One run of :func:`plan`: a design node on the design's path, a null on it, a control or hidden set on
    the generator's."""
    if job["kind"] == "design":
        return dsg.evaluate_node(ms, model, job["params"], np.array(job["u"]), size, job["seed"], cache,
                                 experiments)
    if job["kind"] == "null":
        return simulate(ms, model, {}, size, job["seed"], perturbed=False, cache=cache, experiments=experiments)
    return simulate(ms, model, job["values"], size, job["seed"], perturbed=True, restitution=job["restitution"],
                    cache=cache, experiments=experiments)
