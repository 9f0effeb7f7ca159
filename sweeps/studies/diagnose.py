"""Diagnosis: which missing physics (if any) explains a model's residuals against measured data.

Procedure
---------
1. **Baseline.** Predict every observable with the given model (:func:`sweeps.studies.validate.predict`):
   z_i = (p_i − m_i)/σ_i with σ_i² = σ_meas,i² + σ_pred,i² (σ_pred: the simulation's own statistical error,
   e.g. the batch-mean error of a discharge; at the grid points below, interpolated like the response; with
   ``replicates`` > 1 the baseline is the mean of that many seeds and their spread is σ_pred's floor),
   χ²₀ = Σ z_i². Observables with |z_i| > 2 are listed as *off*. The baseline is *acceptable* — answer
   ``"no cause needed"``, no candidate fitted — when χ²₀ ≤ the 95 % quantile of χ²(n) and max |z_i| ≤ the
   Šidák 5 % bound for n observables (Φ⁻¹(½ + ½·0.95^(1/n)): 2.57 for n = 5). (A plain "any |z| > 2" rule
   would flag a third of all correct models with seven observables.)
2. **Candidates** (:data:`CANDIDATES`). Each candidate's response is evaluated ONCE on a small grid of its
   parameter(s) (``budget_per_candidate`` points: the baseline value plus points spanning the declared bounds
   in the parameter's scale, see :func:`candidate_grid`; a tensor grid for several parameters), every
   observable at every grid point. The response between grid points is piecewise-linear in the parameter's
   scale u, per observable (a rolling time is interpolated as 1/t², which is linear in μr:
   a ∝ sin θ − √2 μr cos θ; a mass flow or a velocity as x^(2/3), which is linear in the outlet width by
   Beverloo's slot law). All fits below use this interpolant and cost no further DEM runs.

   *Leave-one-out over observables:* for each observable j, the parameters are fitted (min Σ_{i≠j} z_i², a
   dense scan of u then Nelder–Mead, with a 1e-6 pull to the baseline so a flat response stays there) and
   z_j is predicted at that fit. Held-out error: ``heldout_error = mean_j z_j²`` (the baseline's is the mean of
   its own z_j², it has nothing to fit). Score (AIC-like)::

       score = Σ_j z_j,held-out² + 2 · n_params          (baseline: Σ_j z_j² + 0)

   The candidate is also fitted on all observables (value ± err from the curvature of the interpolated χ²,
   Δχ² = 1: cov(u) = 2 H⁻¹) and is *consistent* when its residuals at that fit are acceptable in the sense
   of step 1 with n − n_params degrees of freedom.
3. **Cause** = the best-scoring candidate if its score is below the baseline's score (its held-out Σz² beats
   the baseline's by more than its penalty) and it is consistent; else ``"none explains the residuals"``.
4. **Gain**: z and relative error per observable before (baseline) and after (the cause's full fit,
   interpolated), RMS z overall and held-out.

Evaluations are cached by (experiment, setup, model, size, seed) (:class:`sweeps.studies.validate.EvalCache`); pass
``cache=`` a dict or a directory to share the candidates' grid responses between diagnoses.

JSON schema of :func:`diagnose` (all numbers SI unless a key says ``_unit``)::

    {"set": str, "size": str, "seed": int, "replicates": int, "model": {...}, "penalty_per_parameter": 2.0,
     "baseline": {"observables": {name: {"measured", "uncertainty", "predicted", "predicted_err", "z",
                                         "relative_error",
                                         "unit", "si_unit"}},
                  "chi2": float, "n": int, "chi2_per_n": float, "chi2_p95": float, "z_max95": float,
                  "off": [names with |z| > 2], "heldout_error": mean z², "score": Σ z²},
     "candidates": [{"name", "doc", "n_params", "parameters": {param: {"value", "err"}},
                     "heldout_error_before", "heldout_error_after", "heldout_z": {name: z},
                     "score", "consistent": bool, "z_fit": {name: z}, "grid": {"params": [...],
                     "points": [[u...]], "runs": int}}, ...]   (sorted by score, best first),
     "cause": {"name": str | None, "status": "cause found" | "none explains the residuals" |
               "no cause needed", "evidence": str},
     "gain": {"observables": {name: {"z_before", "z_after", "relative_before", "relative_after"}},
              "rms_z_before", "rms_z_after", "heldout_rms_before", "heldout_rms_after"} | null,
     "runs": int (new experiment runs), "cache_hits": int, "elapsed_s": float}

Adding a candidate
------------------
Add a :class:`Candidate` to :data:`CANDIDATES` with a name, its parameter names (each must be in
:data:`sweeps.studies.calibrate.PARAMETERS`, which declares bounds and scale; add it there if new, and make the
experiments read it) and a docstring-like ``doc`` saying which physics it represents.
"""

from __future__ import annotations

import itertools
import math
import time
from dataclasses import dataclass

import numpy as np

from sweeps.studies.calibrate import PARAMETERS, apply, current_value
from sweeps.studies.validate import EvalCache, as_set, compare, predict


@dataclass(frozen=True)
class Candidate:
    """A candidate missing effect: the parameters that switch it on and the physics it stands for.

    ``acts_on(experiment, setup) -> bool`` says which runs the effect can change at all (physics, not
    fitting: glass friction cannot change an experiment without glass). The other runs keep the baseline
    prediction and cost no simulation; a candidate that acts on no run of a set is not tried.
    """

    name: str
    params: tuple[str, ...]
    doc: str
    acts_on: object = None

    def acts(self, experiment: str, setup: dict) -> bool:
        return True if self.acts_on is None else bool(self.acts_on(experiment, setup))


def _has_glass(experiment: str, setup: dict) -> bool:
    """Runs with a glass surface: the exchanger's front wall, a glass beaker, bar or pot."""
    return (experiment == "discharge"
            or (experiment == "beaker" and setup.get("beaker_material", "glass") == "glass")
            or (experiment == "rolling" and setup.get("bar_material", "steel") == "glass")
            or (experiment == "repose" and setup.get("pot_material", "steel") == "glass"))


def _has_outlet(experiment: str, setup: dict) -> bool:
    return experiment == "discharge"


#: the candidate causes, by name
CANDIDATES: dict[str, Candidate] = {c.name: c for c in (
    Candidate("glass_wall_friction", ("particle_glass.friction",), acts_on=_has_glass, doc=
              "Sliding friction at the glass front wall differs from the bulk's (scratched / charged glass): "
              "slows the wall layer the camera sees relative to the bulk and lowers the flow."),
    Candidate("rolling_resistance", ("all.rolling_friction",),
              "Rolling resistance μr of all contacts (surface roughness, asphericity): sets the rolling time "
              "on the bar, raises repose and slows shear zones."),
    Candidate("size_spread", ("particles.size_spread",),
              "Polydispersity: radii uniform in r (1 ± spread) instead of monosized; changes packing, "
              "wall layering and flow rate."),
    Candidate("cohesion", ("all.cohesion",),
              "Cohesion (moisture, electrostatics; SJKR k_c π R* δ) at particle-particle and particle-wall "
              "contacts: lowers the flow, loosens packing, adds normal load in rolling."),
    Candidate("outlet_width", ("apparatus.outlet_delta_mm",), acts_on=_has_outlet, doc=
              "Effective outlet width ≠ nominal (burrs / roughness at the lips, a misread gap): scales the "
              "flow rate and all velocities together, nothing else."),
)}

PENALTY = 2.0  # per fitted parameter, on the summed held-out z² (AIC-like)
Z_OFF = 2.0


#: quantities interpolated as x^(2/3): Beverloo's slot law W ∝ (outlet − k d) makes Q^(2/3) (and the
#: velocities, ∝ Q) linear in the outlet width
_BEVERLOO = ("mass_flow", "velocity")


def _to_y(quantity: str, x: np.ndarray) -> np.ndarray:
    """Interpolation variable: rolling times as 1/t² (∝ acceleration, linear in μr; t = inf -> 0); flows and
    velocities as sign(x)|x|^(2/3) (linear in the outlet width by Beverloo); others as they are."""
    x = np.asarray(x, float)
    if quantity == "rolling_time":
        with np.errstate(divide="ignore"):
            return np.where(np.isfinite(x) & (x > 0), 1.0 / np.where(x > 0, x, 1.0) ** 2, 0.0)
    if quantity in _BEVERLOO:
        return np.sign(x) * np.abs(x) ** (2.0 / 3.0)
    return x


def _from_y(quantity: str, y):
    if quantity == "rolling_time":
        return 1.0 / math.sqrt(y) if y > 0 else math.inf
    if quantity in _BEVERLOO:
        return math.copysign(abs(y) ** 1.5, y)
    return float(y)


def chi2_p95(n: int) -> float:
    """95 % quantile of χ²(n)."""
    from scipy.stats import chi2

    return float(chi2.ppf(0.95, max(int(n), 1)))


def z_max95(n: int) -> float:
    """|z| that one of n independent standard normals exceeds with probability 5 % (Šidák)."""
    from scipy.stats import norm

    return float(norm.ppf(0.5 + 0.5 * 0.95 ** (1.0 / max(int(n), 1))))


def acceptable(z: dict[str, float], dof: int) -> bool:
    """Residuals consistent with noise: Σz² ≤ χ²₉₅(dof) and max |z| ≤ :func:`z_max95` (n = len(z))."""
    chi2 = sum(v * v for v in z.values())
    return chi2 <= chi2_p95(dof) and max((abs(v) for v in z.values()), default=0.0) <= z_max95(len(z))


def candidate_grid(params: tuple[str, ...], model: dict | None, n_points: int) -> list[np.ndarray]:
    """Per-parameter grid in u (scale units): the baseline value plus points spanning the bounds.

    With k parameters each axis gets max(2, round(n_points^(1/k))) points. Two points: the baseline and the
    bound farther from it. More: if the baseline lies inside the bounds (more than 10 % of the range from
    both), the baseline plus points evenly spaced over [lo, hi] (both sides covered); if it sits at or near a
    bound, points evenly spaced from the baseline to the far bound, so that no grid point is a near-copy of
    the baseline (two runs that differ only by the simulation's chaos would read as a steep response).
    """
    k = len(params)
    per = max(2, int(round(n_points ** (1.0 / k))))
    axes = []
    for p in params:
        d = PARAMETERS[p]
        lo, hi = d.to_u(d.lo), d.to_u(d.hi)
        u0 = d.to_u(d.clip(current_value(p, model)))
        far = lo if abs(u0 - lo) > abs(hi - u0) else hi
        if per == 2:
            pts = [u0, far]
        elif min(u0 - lo, hi - u0) > 0.1 * (hi - lo):
            pts = [u0] + list(np.linspace(lo, hi, per - 1))
        else:
            pts = list(np.linspace(u0, far, per))
        pts = np.unique(np.round(pts, 12))
        axes.append(pts)
    return axes


class Response:
    """Interpolated responses of the observables over a candidate's grid (piecewise-linear in u)."""

    def __init__(self, axes, values: dict[str, np.ndarray], quantities: dict[str, str]):
        from scipy.interpolate import RegularGridInterpolator

        self.axes = axes
        self.quantities = quantities
        self.lo = np.array([a[0] for a in axes])
        self.hi = np.array([a[-1] for a in axes])
        self.f = {n: RegularGridInterpolator(tuple(axes), _to_y(quantities[n], v), method="linear")
                  for n, v in values.items()}

    def __call__(self, u) -> dict[str, float]:
        u = np.clip(np.asarray(u, float), self.lo, self.hi)
        return {n: _from_y(self.quantities[n], float(f(u[None, :])[0])) for n, f in self.f.items()}


def _z(pred: dict, meas: dict, names) -> dict[str, float]:
    """z = (p − m)/sqrt(σ_meas² + σ_pred²), σ_pred = ``pred[name + ".err"]`` (0 if absent); 1e3 if p is not finite."""
    out = {}
    for n in names:
        p = pred[n]
        m, s = meas[n]
        sp = pred.get(n + ".err", 0.0)
        s = math.hypot(s, sp) if math.isfinite(sp) else s
        out[n] = (p - m) / s if math.isfinite(p) else 1e3
    return out


def _fit(resp: Response, meas: dict, names: list[str], u0: np.ndarray) -> np.ndarray:
    """u minimising Σ_{names} z² on the interpolant (dense scan, then Nelder–Mead), pulled weakly to u0."""
    span = np.where(resp.hi > resp.lo, resp.hi - resp.lo, 1.0)

    def obj(u):
        z = _z(resp(u), meas, names)
        return sum(v * v for v in z.values()) + 1e-6 * float(np.sum(((u - u0) / span) ** 2))

    k = len(u0)
    n_scan = 201 if k == 1 else max(5, int(round(2000 ** (1.0 / k))))
    grids = [np.linspace(a, b, n_scan) for a, b in zip(resp.lo, resp.hi, strict=False)]
    best, best_u = math.inf, u0
    for pt in itertools.product(*grids):
        v = obj(np.array(pt))
        if v < best:
            best, best_u = v, np.array(pt)
    from scipy.optimize import minimize

    r = minimize(lambda u: obj(np.clip(u, resp.lo, resp.hi)), best_u, method="Nelder-Mead",
                 options={"xatol": 1e-6 * float(np.max(span)), "fatol": 1e-9, "maxiter": 400})
    u = np.clip(r.x, resp.lo, resp.hi)
    return u if obj(u) <= best else best_u


def _errors(resp: Response, meas: dict, names: list[str], u: np.ndarray) -> np.ndarray:
    """σ_u from the finite-difference Hessian of the interpolated χ² (Δχ² = 1: cov = 2 H⁻¹); NaN if not > 0."""
    k = len(u)
    h = 0.02 * np.where(resp.hi > resp.lo, resp.hi - resp.lo, 1.0)

    def c(x):
        x = np.clip(x, resp.lo, resp.hi)
        return sum(v * v for v in _z(resp(x), meas, names).values())

    H = np.zeros((k, k))
    for i in range(k):
        for j in range(k):
            ei, ej = np.eye(k)[i] * h[i], np.eye(k)[j] * h[j]
            H[i, j] = (c(u + ei + ej) - c(u + ei - ej) - c(u - ei + ej) + c(u - ei - ej)) / (4 * h[i] * h[j])
    try:
        if np.any(np.linalg.eigvalsh(H) <= 0):
            return np.full(k, np.nan)
        return np.sqrt(np.diag(2 * np.linalg.inv(H)))
    except np.linalg.LinAlgError:
        return np.full(k, np.nan)


def acted_names(cand: Candidate, ms) -> list[str]:
    """Observables of runs the candidate's physics can change (see :class:`Candidate`)."""
    out = []
    for exp, setup in ms.runs():
        if cand.acts(exp, setup):
            out += [r["name"] for r in setup["observables"]]
    return out


def evaluate_candidate(cand: Candidate, ms, model: dict | None, size: str, seed: int, cache: EvalCache,
                       experiments, n_points: int, meas: dict, penalty: float = PENALTY,
                       base_pred: dict | None = None,
                       err_floor: dict | None = None) -> dict:
    """Grid responses, leave-one-out held-out errors, full fit and score of one candidate (see module doc).

    ``base_pred``: the baseline prediction to use at the baseline grid node (the replicate mean);
    ``err_floor``: per observable, the least σ_pred of one run (the replicates' spread).
    """
    names = ms.names()
    quantities = {o.name: o.quantity for o in ms.observables}
    axes = candidate_grid(cand.params, model, n_points)
    shape = tuple(len(a) for a in axes)
    values = {n: np.zeros(shape) for n in names}
    errs = {n + ".err": np.zeros(shape) for n in names}  # the simulation's own σ at each grid point
    misses0 = cache.misses
    acted = acted_names(cand, ms)
    fixed = [n for n in names if n not in acted]
    base = predict(ms, model, None, size, seed, cache, experiments, names=fixed) if fixed else {}
    for idx in itertools.product(*(range(s) for s in shape)):
        vals = {p: PARAMETERS[p].from_u(axes[i][idx[i]]) for i, p in enumerate(cand.params)}
        at_base = all(math.isclose(vals[p], PARAMETERS[p].clip(current_value(p, model)), rel_tol=1e-9,
                                   abs_tol=1e-12) for p in cand.params)
        m, k = apply(model, None, vals)
        if at_base and base_pred is not None:
            pred = base_pred  # the replicate mean, already run
        else:
            try:
                pred = dict(base, **predict(ms, m, k, size, seed, cache, experiments, names=acted))
            except Exception:  # noqa: BLE001  (a failed simulation at a grid point: that response is unknown)
                if at_base:
                    raise  # the baseline itself failed
                pred = dict(base, **{n: math.nan for n in acted})
        for n in names:
            values[n][idx] = pred[n]
            e = float(pred.get(n + ".err", 0.0))
            e = e if math.isfinite(e) else 0.0
            errs[n + ".err"][idx] = max(e, (err_floor or {}).get(n, 0.0))
    resp = Response(axes, dict(values, **errs), dict(quantities, **{n: "err" for n in errs}))
    u0 = np.array([PARAMETERS[p].to_u(PARAMETERS[p].clip(current_value(p, model))) for p in cand.params])
    z_base = _z(resp(u0), meas, names)
    heldout = {}
    for j in names:
        rest = [n for n in names if n != j]
        u = _fit(resp, meas, rest, u0) if rest else u0
        heldout[j] = _z(resp(u), meas, [j])[j]
    u_all = _fit(resp, meas, names, u0)
    z_fit = _z(resp(u_all), meas, names)
    sig = _errors(resp, meas, names, u_all)
    params = {}
    for i, p in enumerate(cand.params):
        d = PARAMETERS[p]
        x = d.from_u(u_all[i])
        params[p] = {"value": x, "err": float(sig[i] * (x * math.log(10) if d.scale == "log" else 1.0))}
    n = len(names)
    consistent = acceptable(z_fit, n - len(cand.params))
    return {"name": cand.name, "doc": cand.doc, "n_params": len(cand.params), "parameters": params,
            "heldout_error_before": sum(z_base[j] ** 2 for j in names) / n,
            "heldout_error_after": sum(v * v for v in heldout.values()) / n,
            "heldout_z": heldout, "score": sum(v * v for v in heldout.values()) + penalty * len(cand.params),
            "consistent": consistent, "z_fit": z_fit,
            "predicted_fit": resp(u_all),
            "grid": {"params": list(cand.params), "points": [list(map(float, a)) for a in axes],
                     "runs": cache.misses - misses0}}


def diagnose(mset, model: dict | None = None, size: str = "full", seed: int = 0, budget_per_candidate: int = 4,
             candidates: list[str] | dict | None = None, cache=None, experiments=None,
             penalty: float = PENALTY, replicates: int = 1) -> dict:
    """Name the candidate effect that explains the residuals of ``model`` against ``mset`` (module doc).

    Parameters
    ----------
    mset : MeasurementSet, path, name or dict
    model : dict, optional
        The baseline ``[model]`` table.
    size, seed
        Passed to every experiment.
    budget_per_candidate : int
        Grid points (experiment evaluations) per candidate, the baseline value included.
    replicates : int
        Baseline runs with seeds ``seed … seed + replicates − 1``. With more than one, the baseline
        prediction is their mean, and each observable's σ_pred of ONE run is at least the replicates' sample
        standard deviation (realisation-to-realisation spread, e.g. of a fill, that a run's batch-mean error
        does not see); the mean's own σ_pred is that over √replicates.
    candidates : list of names, dict of Candidate, or None
        Default: all of :data:`CANDIDATES`.
    cache : dict, directory or EvalCache, optional
        Shared evaluations (see :class:`sweeps.studies.validate.EvalCache`).
    experiments : mapping, optional
        Experiment name -> function (default :data:`sweeps.studies.experiments.EXPERIMENTS`).
    penalty : float
        Added to a candidate's summed held-out z² per fitted parameter.

    Returns
    -------
    dict
        See the module docstring for the schema.
    """
    ms = as_set(mset)
    cache = cache if isinstance(cache, EvalCache) else EvalCache(cache)
    t0 = time.perf_counter()
    misses0, hits0 = cache.misses, cache.hits
    if candidates is None:
        cands = list(CANDIDATES.values())
    elif isinstance(candidates, dict):
        cands = list(candidates.values())
    else:
        cands = [CANDIDATES[c] for c in candidates]
    names = ms.names()
    n = len(names)
    pred0 = predict(ms, model, None, size, seed, cache, experiments)
    floor: dict[str, float] = {}
    if replicates > 1:
        reps = [pred0] + [predict(ms, model, None, size, seed + r, cache, experiments) for r in range(1, replicates)]
        for nm in names:
            xs = np.array([p[nm] for p in reps], float)
            floor[nm] = float(np.std(xs, ddof=1)) if np.all(np.isfinite(xs)) else 0.0
            one = max(float(np.mean([p.get(nm + ".err", 0.0) for p in reps])), floor[nm])
            pred0 = dict(pred0, **{nm: float(np.mean(xs)), nm + ".err": one / math.sqrt(replicates)})
    rows0 = compare(ms, pred0)
    meas = {o.name: (o.value_si, o.uncertainty_si) for o in ms.observables}  # σ_pred comes with each prediction
    z0 = {k: r["z"] for k, r in rows0.items()}
    chi2 = float(sum(v * v for v in z0.values()))
    off = [k for k, v in z0.items() if abs(v) > Z_OFF]
    p95, zmax = chi2_p95(n), z_max95(n)
    baseline = {"observables": {k: {x: r[x] for x in ("measured", "uncertainty", "predicted", "predicted_err", "z",
                                                       "relative_error", "unit", "si_unit")}
                                for k, r in rows0.items()},
                "chi2": chi2, "n": n, "chi2_per_n": chi2 / n, "chi2_p95": p95, "z_max95": zmax, "off": off,
                "heldout_error": chi2 / n, "score": chi2}
    out = {"set": ms.name, "size": size, "seed": int(seed), "replicates": int(replicates), "model": dict(model or {}),
           "penalty_per_parameter": penalty, "baseline": baseline, "candidates": [], "gain": None}
    if acceptable(z0, n):
        out["cause"] = {"name": None, "status": "no cause needed",
                        "evidence": f"χ² = {chi2:.3g} ≤ χ²₉₅({n}) = {p95:.3g} and max |z| = "
                                    f"{max(abs(v) for v in z0.values()):.2f} ≤ {zmax:.2f} (5 % for {n} "
                                    f"observables): the baseline is consistent with the data"}
    else:
        res = [evaluate_candidate(c, ms, model, size, seed, cache, experiments, budget_per_candidate, meas,
                                  penalty, base_pred=pred0 if replicates > 1 else None, err_floor=floor)
               for c in cands if acted_names(c, ms)]
        res.sort(key=lambda r: r["score"])
        out["candidates"] = res
        best = res[0] if res else None
        if best is not None and best["score"] < chi2 and best["consistent"]:
            pv = ", ".join(f"{p} = {v['value']:.4g} ± {v['err']:.2g}" for p, v in best["parameters"].items())
            runner = (f"; next: {res[1]['name']} (score {res[1]['score']:.3g})" if len(res) > 1 else "")
            out["cause"] = {"name": best["name"], "status": "cause found",
                            "evidence": f"held-out Σz² {chi2:.3g} -> {best['score'] - penalty * best['n_params']:.3g}"
                                        f" (+{penalty:g}/parameter: score {best['score']:.3g} < baseline {chi2:.3g})"
                                        f"; residuals consistent with noise at {pv}{runner}"}
            zf = best["z_fit"]
            pf = best["predicted_fit"]
            obs = {k: {"z_before": z0[k], "z_after": zf[k], "relative_before": rows0[k]["relative_error"],
                       "relative_after": (pf[k] - meas[k][0]) / abs(meas[k][0]) if meas[k][0] else math.nan}
                   for k in names}
            out["gain"] = {"observables": obs, "rms_z_before": math.sqrt(chi2 / n),
                           "rms_z_after": math.sqrt(sum(v * v for v in zf.values()) / n),
                           "heldout_rms_before": math.sqrt(chi2 / n),
                           "heldout_rms_after": math.sqrt(best["heldout_error_after"])}
        else:
            why = ("no candidate" if best is None else
                   f"best {best['name']}: score {best['score']:.3g} vs baseline {chi2:.3g}, consistent="
                   f"{best['consistent']}")
            out["cause"] = {"name": None, "status": "none explains the residuals", "evidence": why}
    out["runs"] = cache.misses - misses0
    out["cache_hits"] = cache.hits - hits0
    out["elapsed_s"] = time.perf_counter() - t0
    return out


def markdown(result: dict) -> str:
    """A short Markdown report of a diagnosis."""
    b = result["baseline"]
    lines = [f"# Diagnosis: {result['set']}", "", f"size = {result['size']}, seed = {result['seed']}, "
             f"{result['runs']} runs, {result['elapsed_s']:.1f} s", "", "## Baseline", "",
             "| observable | measured | ± σ | predicted | z |", "|---|---|---|---|---|"]
    for k, r in b["observables"].items():
        lines.append(f"| {k} | {r['measured']:.4g} | {r['uncertainty']:.2g} | {r['predicted']:.4g} | "
                     f"{r['z']:+.2f} |")
    lines += ["", f"χ² = {b['chi2']:.3g}, n = {b['n']}, χ²₉₅ = {b['chi2_p95']:.3g}; off: {b['off']}", ""]
    if result["candidates"]:
        lines += ["## Candidates", "", "| candidate | parameters | held-out mean z² before | after | score |",
                  "|---|---|---|---|---|"]
        for c in result["candidates"]:
            pv = ", ".join(f"{p} = {v['value']:.4g} ± {v['err']:.2g}" for p, v in c["parameters"].items())
            lines.append(f"| {c['name']} | {pv} | {c['heldout_error_before']:.3g} | {c['heldout_error_after']:.3g}"
                         f" | {c['score']:.3g} |")
        lines.append("")
    c = result["cause"]
    lines += ["## Cause", "", f"**{c['name'] or c['status']}** — {c['evidence']}", ""]
    g = result.get("gain")
    if g:
        lines += ["## Gain", "", "| observable | z before | z after | rel. before | rel. after |",
                  "|---|---|---|---|---|"]
        for k, r in g["observables"].items():
            lines.append(f"| {k} | {r['z_before']:+.2f} | {r['z_after']:+.2f} | {100 * r['relative_before']:+.1f} % |"
                         f" {100 * r['relative_after']:+.1f} % |")
        lines += ["", f"RMS z {g['rms_z_before']:.3g} -> {g['rms_z_after']:.3g}; held-out RMS z "
                  f"{g['heldout_rms_before']:.3g} -> {g['heldout_rms_after']:.3g}", ""]
    return "\n".join(lines)
