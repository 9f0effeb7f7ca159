"""Plain functions behind ``tdem validate / calibrate / diagnose / selftest / experiment`` (the CLI wires them in).

Each takes the parsed arguments and an output folder, runs the library, writes JSON + Markdown into the
folder and returns a short text summary. A model file is a TOML with a ``[model]`` table like a run
config's (``[model.particle_glass] friction = 0.5``); ``None`` means the defaults of
:class:`sweeps.config.ModelConfig`. ``observables`` restricts a set to some of its observables (names).

* ``cmd_validate(data, model, out, size, seed)`` -> ``validation.json``, ``validation.md``
* ``cmd_calibrate(data, params, observables, budget, model, out, size, seed)`` -> ``calibration.json/.md``
* ``cmd_diagnose(data, model, out, size, seed, observables, cache, replicates, design_points, margin, pairs,
  data_realisations, margin_baseline, chi2_bound, nu)`` -> ``diagnosis.json/.md``
* ``cmd_selftest(out, size, seed, cache, replicates, design_points, margin, pairs, strengths, controls,
  data_seed, candidates)`` -> ``selftest.json/.md`` (error rates of the diagnosis)
* every command takes ``arch`` (None: the CPU), the backend of every virtual experiment it runs
* ``cmd_validate``, ``cmd_calibrate`` and ``cmd_diagnose`` record the rig they ran in the JSON's ``apparatus``
  (:func:`sweeps.studies.validate.apparatus_used`) and, where ``size="small"`` swaps the set's apparatus for the
  mini rig, pass one line saying so to ``log`` (a callable, e.g. ``print``) before any run
* ``store``: a :class:`sweeps.store.RunStore` (or None) the evaluations are looked up in and stored to
* ``cmd_experiment(name, params, out, size, seed)`` -> ``experiment.json``: ``params`` are ``k=v`` strings;
  a dotted key sets the model (``particle_glass.friction=0.5``, ``all.rolling_friction=0.03``) or a setup
  knob (``particles.size_spread=0.1``, ``apparatus.outlet_delta_mm=-1``), a plain key sets the experiment's
  setup (``angle_deg=3``).
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path


def load_model(path: str | None) -> dict:
    """The ``[model]`` table of a TOML file (validated by :class:`sweeps.config.ModelConfig`)."""
    if not path:
        return {}
    from sweeps.config import ModelConfig, from_dict, read_toml

    d = read_toml(path, what="model file").get("model", {})
    from_dict(ModelConfig, dict(d), "model")
    return d


def _set(data: str, observables: list[str] | None):
    from sweeps.studies.validate import as_set

    ms = as_set(data)
    if observables:
        ms = dataclasses.replace(ms, observables=tuple(ms[n] for n in observables))
    return ms


def _write(out: Path, stem: str, result: dict, md: str) -> None:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / f"{stem}.json").write_text(json.dumps(result, indent=2, default=float) + "\n")
    (out / f"{stem}.md").write_text(md)


def _say_apparatus(ms, size: str, log) -> dict:
    """The apparatus record of a set run at ``size``; its one-line note to ``log`` when the rig is swapped."""
    from sweeps.studies.validate import apparatus_note, apparatus_used

    app = apparatus_used(ms, size)
    note = apparatus_note(ms.name, app)
    if note and log is not None:
        log(note)
    return app


def _cache(cache, store):
    """An evaluation cache (a folder of its own or in memory) backed by the run store ``store``."""
    from sweeps.studies.evalcache import EvalCache

    return EvalCache(cache, runs=store)


def cmd_validate(data: str, model: str | None, out: Path, size: str = "full", seed: int = 0,
                 observables: list[str] | None = None, store=None, arch: str | None = None, log=None) -> str:
    from sweeps.studies.experiments import with_arch
    from sweeps.studies.validate import validate, write_report

    ms, model_tables = _set(data, observables), load_model(model)
    _say_apparatus(ms, size, log)
    r = validate(ms, model_tables, size=size, seed=seed, cache=_cache(None, store), experiments=with_arch(arch))
    write_report(r, out)
    worst = max(r["observables"].items(), key=lambda kv: abs(kv[1]["z"]))
    return (f"{r['set']}: χ²/n = {r['chi2_per_n']:.3g} over {r['n']} observables, worst {worst[0]} "
            f"z = {worst[1]['z']:+.2f}; {r['runs']} runs, {r['elapsed_s']:.0f} s -> {out}/validation.md")


def cmd_calibrate(data: str, params: list[str], observables: list[str] | None = None, budget: int = 20,
                  model: str | None = None, out: Path = Path("calibration"), size: str = "full",
                  seed: int = 0, store=None, arch: str | None = None, log=None) -> str:
    from sweeps.studies.calibrate import calibrate, markdown
    from sweeps.studies.experiments import with_arch

    ms, model_tables = _set(data, None), load_model(model)
    app = _say_apparatus(_set(ms, observables), size, log)
    r = calibrate(ms, params, observables, budget, model_tables, size=size, seed=seed,
                  cache=_cache(None, store), experiments=with_arch(arch))
    r["apparatus"] = app
    _write(out, "calibration", r, markdown(r))
    vals = ", ".join(f"{p} = {v['value']:.4g} ± {v['err']:.2g}" for p, v in r["values"].items())
    return (f"{r['set']}: {vals}; χ² {r['chi2_before']:.3g} -> {r['chi2_after']:.3g}; {r['evaluations']} "
            f"evaluations, {r['elapsed_s']:.0f} s -> {out}/calibration.md")


def cmd_diagnose(data: str, model: str | None = None, out: Path = Path("diagnosis"), size: str = "full",
                 seed: int = 0, observables: list[str] | None = None, cache: str | None = None,
                 replicates: int = 4, design_points: int = 20, margin: float = 4.0, pairs: bool = True,
                 data_realisations: float = 1.0, store=None, arch: str | None = None, executor=None,
                 candidates: list[str] | None = None, log=None, margin_baseline: float | None = None,
                 chi2_bound: float | None = None, nu: float | None = None, method: dict | None = None) -> str:
    """``tdem diagnose``: ``method`` holds ``diagnose``'s surface, decision, baseline_floor and discrepancy."""
    from sweeps.studies.diagnose import diagnose, markdown
    from sweeps.studies.experiments import with_arch

    ms, model_tables = _set(data, observables), load_model(model)
    _say_apparatus(ms, size, log)
    r = diagnose(ms, model_tables, size=size, seed=seed, candidates=candidates, cache=_cache(cache, store),
                 replicates=replicates, design_points=design_points, margin=margin, pairs=pairs,
                 data_realisations=data_realisations, experiments=with_arch(arch), executor=executor,
                 chi2_bound=chi2_bound, nu=nu, **(method or {}),
                 **({} if margin_baseline is None else {"margin_baseline": margin_baseline}))
    _write(out, "diagnosis", r, markdown(r))
    c = r["cause"]
    what = c["name"] or (f"ambiguous between {' and '.join(c['tied'])}" if c["status"] == "ambiguous" else c["status"])
    return f"{r['set']}: {what} — {c['evidence']} ({r['runs']} runs, {r['elapsed_s']:.0f} s)"


def cmd_selftest(out: Path = Path("selftest"), size: str = "small", seed: int = 0, cache: str | None = None,
                 replicates: int = 4, design_points: int = 20, margin: float = 4.0, pairs: bool = True,
                 strengths: tuple[float, ...] = (3.0, 6.0), controls: int = 2, data_seed: int = 10_000,
                 candidates: list[str] | None = None, store=None, arch: str | None = None,
                 reference_design_points: int | None = None) -> str:
    """The diagnosis' error rates on the mini-rig layout (:mod:`sweeps.studies.selftest`)."""
    from sweeps.studies import blindset
    from sweeps.studies.experiments import with_arch
    from sweeps.studies.selftest import markdown, self_test

    r = self_test(blindset.layout(), blindset.MODEL, size=size, candidates=candidates, strengths=strengths,
                  controls=controls, seed=seed, data_seed=data_seed, cache=_cache(cache, store), replicates=replicates,
                  design_points=design_points, reference_design_points=reference_design_points, margin=margin,
                  pairs=pairs, experiments=with_arch(arch))
    _write(out, "selftest", r, markdown(r))
    right = sum(row["right"] for row in r["matrix"].values())
    return (f"self-test: {right} of {len(r['cases'])} sets right; 95 % interval covers {r['coverage']['covered']} of "
            f"{r['coverage']['of']}; {r['elapsed_s']:.0f} s -> {out}/selftest.md")


def cmd_experiment(name: str, params: list[str] | None = None, out: Path = Path("experiment"), size: str = "full",
                   seed: int = 0, arch: str | None = None) -> str:
    from sweeps.studies.calibrate import apply
    from sweeps.studies.experiments import EXPERIMENTS
    from sweeps.studies.validate import apply_knobs

    if name not in EXPERIMENTS:
        raise ValueError(f"unknown experiment {name!r}; known: {sorted(EXPERIMENTS)}")
    dotted, setup = {}, {}
    for kv in params or []:
        k, _, v = kv.partition("=")
        try:
            val = float(v)
        except ValueError:
            val = v
        (dotted if "." in k else setup)[k] = val
    model, knobs = apply({}, None, dotted)
    t0 = time.perf_counter()
    res = EXPERIMENTS[name](model, apply_knobs(setup, knobs), size=size, seed=seed, arch=arch or "cpu")
    r = {"experiment": name, "size": size, "seed": seed, "model": model, "setup": setup, "knobs": knobs,
         "result": res, "elapsed_s": time.perf_counter() - t0}
    Path(out).mkdir(parents=True, exist_ok=True)
    (Path(out) / "experiment.json").write_text(json.dumps(r, indent=2, default=float) + "\n")
    return f"{name} ({size}): " + ", ".join(f"{k} = {v:.4g}" for k, v in res.items()) + f" ({r['elapsed_s']:.0f} s)"
