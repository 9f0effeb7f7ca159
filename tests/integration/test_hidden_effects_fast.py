"""Hidden effects, the default-run version: synthetic data FROM THE SIMULATOR, three effects and a control.

Each test switches one effect on inside the test, predicts the observables with the simulator, adds
Gaussian noise at the stated uncertainties and hands only that measurement set (plus the baseline model)
to :func:`sweeps.studies.diagnose.diagnose`, which tries EVERY candidate of its registry. Required:
the named cause is the hidden effect, its held-out error goes down and the overall RMS z goes down; the
control (no effect) needs no cause.

Observables, size "small", and why each hidden effect has a signature:
* rolling: the rolling times of one sphere on the steel angle-iron bar at 2.7° and 4.0° (deterministic).
  Hidden rolling resistance μr 0.012 slows them; the other candidates barely act on one sphere.
* slide: the same V of two plates in glass, 500 mm at 45° and 55°, where the sphere slides
  (tan θ > 3.18 μ) with a = g (sin θ − √2 μ cos θ): an inclined-plane wall-friction test. Hidden glass
  friction 0.15 (vs 0.268) shortens both; only glass friction acts on glass and not on the steel bar.
* discharge: the mini rig (0.3 s settling, 0.4 s discharge): mass flow and the glass-wall and bulk
  velocities in two boxes spanning the rig's width above and below the tubes, each with the run's
  batch-mean error as σ_pred. Hidden outlet 2 mm wider than nominal raises the flow and every velocity
  together (Beverloo).
None of the hidden values is on the candidates' grids, whose responses are computed once per set layout and
shared through a module-scoped cache. Grids have 2 points (the baseline and the far bound; rolling times as
1/t² and flows as Q^(2/3) are linear in μr and in the outlet width) except for the glass set, which needs
3 to see the side below the baseline friction. Cost: 6 discharge runs and a few dozen single-sphere runs for
diagnosis, 1 discharge run for the data (outlet; the control's data are the baseline's own runs plus noise).

Tried and NOT used, see the closing note of issue 4: glass friction through the mini discharge's wall/bulk
velocities. Its signal (wall/bulk velocity ratio +12 % at μ 0.10) is real, but the flow LEVEL of a 1 s
discharge of this 2,400-particle rig moves by ±7 % between realisations, common to all its observables, and
treated as independent errors that noise let cohesion or size spread tie with glass friction.

"""

import copy

import numpy as np
import pytest

from sweeps.studies.calibrate import apply
from sweeps.studies.diagnose import diagnose
from sweeps.studies.validate import EvalCache, validate

BASE: dict = {}  # baseline model: ModelConfig defaults (μs 0.268, μr 0.001, no cohesion, monosized)
# The data and the diagnosis use the same fill seed. Two fills of the 2,400-particle mini rig differ by more
# than their batch-mean errors (seeds 0 and 1: 55.7 ± 3.4 vs 66.2 ± 3.7 g/s), a realisation-to-realisation
# spread that σ_pred does not carry; the same fill isolates the hidden effect (the runs still diverge by chaos).
GEN_SEED = DIAG_SEED = 0
ROLL = [{"name": f"t_roll_{k}", "quantity": "rolling_time", "unit": "s", "experiment": "rolling",
         "setup": {"bar_length_mm": 1319.0, "angle_deg": ang, "bar_material": "steel"}}
        for k, ang in (("27", 2.7), ("40", 4.0))]
# the same V of two plates, of glass and steep: the sphere slides (tan θ > 3.18 μ), a = g (sin θ − √2 μ cos θ)
SLIDE = [{"name": f"t_slide_{ang}", "quantity": "rolling_time", "unit": "s", "experiment": "rolling",
          "setup": {"bar_length_mm": 500.0, "angle_deg": float(ang), "bar_material": "glass"}} for ang in (45, 55)]
# velocity boxes over the whole rig width, above and below the tube row (x, z in mm; tubes at z 80-98)
BOX = {"up": ([0.0, 80.0], [105.0, 135.0]), "low": ([0.0, 80.0], [45.0, 75.0])}
DIS = [{"name": "mass_flow", "quantity": "mass_flow", "unit": "g/s", "experiment": "discharge",
        "setup": {"discharge_s": 0.4}}] + [
    {"name": f"v_{b}_{lay}", "quantity": "velocity", "unit": "mm/s", "experiment": "discharge",
     "setup": {"discharge_s": 0.4, "x_mm": x, "z_mm": z, "layer": lay}}
    for b, (x, z) in BOX.items() for lay in ("wall", "bulk")]
REL_SIGMA = {"rolling_time": 0.015, "mass_flow": 0.02, "velocity": 0.025}  # "measurement" noise


def synthetic(observables, hidden: dict, seed: int, gen_cache) -> dict:
    """A measurement-set dict from the simulator with ``hidden`` on, noisy at the stated σ."""
    d = {"set": {"name": f"synthetic_{'_'.join(hidden) or 'control'}", "kind": "simulation"},
         "apparatus": {"geometry": "mini"}, "particles": {"diameter_mm": 4.0},
         "observable": [dict(copy.deepcopy(o), value=1.0, uncertainty=1.0) for o in observables]}
    m, k = apply(BASE, None, hidden)
    pred = validate(d, m, size="small", seed=GEN_SEED, knobs=k, cache=gen_cache)["observables"]
    rng = np.random.default_rng(seed)
    for o in d["observable"]:
        p = pred[o["name"]]["predicted_unit"]
        o["uncertainty"] = REL_SIGMA[o["quantity"]] * abs(p)
        o["value"] = p + o["uncertainty"] * rng.normal()
    return d


@pytest.fixture(scope="module")
def cache():
    return EvalCache({})  # the candidates' grid responses, shared by all diagnoses


@pytest.fixture(scope="module")
def gen_cache():
    return EvalCache({})  # the data generation's own runs, never seen by diagnose


def run(observables, hidden, seed, cache, gen_cache, budget=2):
    return diagnose(synthetic(observables, hidden, seed, gen_cache), BASE, size="small", seed=DIAG_SEED,
                    budget_per_candidate=budget, cache=cache)


def check(r, name):
    table = [(c["name"], round(c["score"], 2), c["consistent"]) for c in r["candidates"]]
    assert r["cause"]["name"] == name, (r["cause"], table, r["baseline"]["observables"])
    best = r["candidates"][0]
    assert best["heldout_error_after"] < best["heldout_error_before"], table  # positive held-out gain
    assert r["gain"]["rms_z_after"] < r["gain"]["rms_z_before"]
    assert r["gain"]["heldout_rms_after"] < r["gain"]["heldout_rms_before"]


def test_control_needs_no_cause(cache, gen_cache):
    # nothing is hidden, so the data may come from the diagnosis' own cache: the same runs, plus noise
    r = run(ROLL + DIS, {}, 20, cache, cache)
    assert r["cause"]["status"] == "no cause needed", r["baseline"]


def test_hidden_rolling_resistance(cache, gen_cache):
    r = run(ROLL, {"all.rolling_friction": 0.012}, 21, cache, gen_cache)
    check(r, "rolling_resistance")
    assert r["candidates"][0]["parameters"]["all.rolling_friction"]["value"] == pytest.approx(0.012, abs=0.004)


def test_hidden_glass_wall_friction(cache, gen_cache):
    r = run(ROLL + SLIDE, {"particle_glass.friction": 0.15}, 22, cache, gen_cache, budget=3)
    check(r, "glass_wall_friction")
    assert r["candidates"][0]["parameters"]["particle_glass.friction"]["value"] == pytest.approx(0.15, abs=0.03)


def test_hidden_outlet_width(cache, gen_cache):
    r = run(DIS, {"apparatus.outlet_delta_mm": 2.0}, 23, cache, gen_cache)
    check(r, "outlet_width")
    assert r["candidates"][0]["parameters"]["apparatus.outlet_delta_mm"]["value"] == pytest.approx(2.0, abs=1.0)
