"""Hidden effects, the default-run version: cheap observables, synthetic data FROM THE SIMULATOR.

Each test switches one effect on inside the test, predicts the observables with the simulator, adds
Gaussian noise at the stated uncertainties and hands only that measurement set (plus the baseline
model) to :func:`sweeps.diagnose.diagnose`, which tries every candidate of its registry. Required:
the named cause is the hidden effect and the held-out error goes down; the control (no effect) needs
no cause.

Observables (size "small"): the rolling times of one sphere on the steel angle-iron bar at 2.7° and
4.0°. Only rolling resistance can explain a slower roll; glass friction and the outlet width act on no
run here and are not tried, and cohesion and size spread are tried and must lose. The hidden value
(μr 0.012) is off the candidates' 3-point grids, whose responses are computed once and shared through a
module-scoped cache.

This is the smaller version kept in the default run. The three-effect version (glass friction, outlet
width, rolling resistance on the mini discharge) is test_hidden_effects.py (slow). A cheap three-effect
design with rolling + repose in steel and glass pots + beaker packing was tried here and does NOT yet
pass:
* leave-one-out scoring cannot credit a parameter that only one observable constrains;
* glass-pot repose did not respond to glass friction;
* small-beaker packing moved less than 2σ for spread 0.15 and cohesion 1e5.
See the closing note of the issue.
"""

import copy

import numpy as np
import pytest

from sweeps.calibrate import apply
from sweeps.diagnose import diagnose
from sweeps.validate import EvalCache, validate

BASE: dict = {}  # baseline model: ModelConfig defaults (μs 0.268, μr 0.001, no cohesion, monosized)
OBS = [{"name": f"t_roll_{k}", "quantity": "rolling_time", "unit": "s", "experiment": "rolling",
        "setup": {"bar_length_mm": 1319.0, "angle_deg": ang, "bar_material": "steel"}}
       for k, ang in (("27", 2.7), ("40", 4.0))]
SIGMA = {"rolling_time": ("rel", 0.015), "packing_fraction": ("abs", 0.003), "repose_angle": ("abs", 0.5)}


def synthetic(hidden: dict, seed: int, gen_cache) -> dict:
    d = {"set": {"name": f"synthetic_{'_'.join(hidden) or 'control'}", "kind": "simulation"},
         "apparatus": {"geometry": "mini"}, "particles": {"diameter_mm": 4.0},
         "observable": [dict(copy.deepcopy(o), value=1.0, uncertainty=1.0) for o in OBS]}
    m, k = apply(BASE, None, hidden)
    pred = validate(d, m, size="small", knobs=k, cache=gen_cache)["observables"]
    rng = np.random.default_rng(seed)
    for o in d["observable"]:
        p = pred[o["name"]]["predicted_unit"]
        kind, s = SIGMA[o["quantity"]]
        o["uncertainty"] = s * abs(p) if kind == "rel" else s
        o["value"] = p + o["uncertainty"] * rng.normal()
    return d


@pytest.fixture(scope="module")
def cache():
    return EvalCache({})


@pytest.fixture(scope="module")
def gen_cache():
    return EvalCache({})  # the data generation's own runs, never seen by diagnose


def run(hidden, seed, cache, gen_cache):
    return diagnose(synthetic(hidden, seed, gen_cache), BASE, size="small", budget_per_candidate=3, cache=cache)


def check(r, name):
    assert r["cause"]["name"] == name, (r["cause"], [(c["name"], round(c["score"], 2)) for c in r["candidates"]],
                                        r["baseline"]["observables"])
    best = r["candidates"][0]
    assert best["heldout_error_after"] < best["heldout_error_before"]
    assert r["gain"]["rms_z_after"] < r["gain"]["rms_z_before"]


def test_control_needs_no_cause(cache, gen_cache):
    r = run({}, 20, cache, gen_cache)
    assert r["cause"]["status"] == "no cause needed", r["baseline"]


def test_hidden_rolling_resistance(cache, gen_cache):
    r = run({"all.rolling_friction": 0.012}, 21, cache, gen_cache)
    check(r, "rolling_resistance")
    assert r["candidates"][0]["parameters"]["all.rolling_friction"]["value"] == pytest.approx(0.012, abs=0.004)
