"""Scoring logic of sweeps.studies.diagnose with fake (linear) experiments: no DEM, runs in about a second.

The fake experiments respond linearly to the candidate parameters (rolling: the acceleration, so 1/t², is
linear in μr as in the V-groove theory), so the true cause is known.
"""

import math

import numpy as np
import pytest

from sweeps.studies.calibrate import calibrate
from sweeps.studies.diagnose import CANDIDATES, Candidate, diagnose
from sweeps.studies.validate import EvalCache, validate


def _knobs(model, setup):
    pp, pg = model.get("particle_particle", {}), model.get("particle_glass", {})
    return {"g": pg.get("friction", 0.268) - 0.268, "r": pp.get("rolling_friction", 0.001) - 0.001,
            "c": pp.get("cohesion", 0.0) / 1e5, "d": setup.get("outlet_delta_mm", 0.0),
            "s": setup.get("particles", {}).get("size_spread", 0.0)}


def fake_discharge(model, setup, size="full", seed=0):
    k = _knobs(model, setup)
    base = 1 + 0.1 * k["d"] - 0.1 * k["c"]
    v = {"mass_flow": 0.1 * (base - 0.1 * k["g"]), "v_a_wall": 0.05 * (base - 0.4 * k["g"]),
         "v_a_bulk": 0.05 * (base - 0.05 * k["g"]), "v_c_wall": 0.03 * (base - 0.5 * k["g"]),
         "v_c_bulk": 0.03 * base}
    return {q["name"]: v[q["name"]] for q in setup["observables"]}


def fake_beaker(model, setup, size="full", seed=0):
    k = _knobs(model, setup)
    return {q["name"]: 2200.0 * (1 - 0.05 * k["c"]) for q in setup["observables"]}


def fake_rolling(model, setup, size="full", seed=0):
    k = _knobs(model, setup)
    theta = math.radians(setup.get("angle_deg", 2.7))
    a = 9.81 * (math.sin(theta) - math.sqrt(2) * (k["r"] + 0.001) * math.cos(theta)) / 1.8 * (1 - 0.1 * k["c"])
    t = math.sqrt(2 * 1.319 / a) if a > 0 else math.inf
    return {q["name"]: t for q in setup["observables"]}


FAKE = {"discharge": fake_discharge, "beaker": fake_beaker, "rolling": fake_rolling}


def _obs(name, quantity, unit, experiment, setup):
    return {"name": name, "quantity": quantity, "value": 1.0, "uncertainty": 1.0, "unit": unit,
            "experiment": experiment, "setup": setup}


OBS = [_obs("mass_flow", "mass_flow", "kg/s", "discharge", {}),
       *[_obs(f"v_{a}_{lay}", "velocity", "m/s", "discharge", {"area": a, "layer": lay})
         for a in "ac" for lay in ("wall", "bulk")],
       _obs("bulk_density", "bulk_density", "kg/m3", "beaker", {}),
       _obs("t_roll_27", "rolling_time", "s", "rolling", {"angle_deg": 2.7}),
       _obs("t_roll_40", "rolling_time", "s", "rolling", {"angle_deg": 4.0})]


def synthetic(model=None, knobs=None, rel_sigma=0.01, seed=1):
    """A measurement-set dict generated from the fake experiments, with Gaussian noise at the stated σ."""
    from sweeps.studies.calibrate import apply

    d = {"set": {"name": "synthetic"}, "apparatus": {"geometry": "mini"}, "particles": {"diameter_mm": 4.0},
         "observable": [dict(o, setup=dict(o["setup"])) for o in OBS]}
    m, k = apply({}, None, dict(model or {}, **(knobs or {})))
    res = validate(d, m, knobs=k, experiments=FAKE)
    rng = np.random.default_rng(seed)
    for o in d["observable"]:
        p = res["observables"][o["name"]]["predicted"]
        o["uncertainty"] = rel_sigma * abs(p)
        o["value"] = p + o["uncertainty"] * rng.normal()
    return d


def test_true_cause_is_named():
    d = synthetic({"particle_glass.friction": 0.8})
    r = diagnose(d, {}, experiments=FAKE, budget_per_candidate=4)
    assert r["baseline"]["off"]
    assert r["cause"]["name"] == "glass_wall_friction", r["cause"]
    best = r["candidates"][0]
    assert best["parameters"]["particle_glass.friction"]["value"] == pytest.approx(0.8, abs=0.05)
    assert best["parameters"]["particle_glass.friction"]["err"] > 0
    assert best["heldout_error_after"] < best["heldout_error_before"]
    assert r["gain"]["rms_z_after"] < r["gain"]["rms_z_before"]


def test_rolling_and_outlet_causes():
    r = diagnose(synthetic({"all.rolling_friction": 0.015}), {}, experiments=FAKE)
    assert r["cause"]["name"] == "rolling_resistance"
    assert r["candidates"][0]["parameters"]["all.rolling_friction"]["value"] == pytest.approx(0.015, abs=0.002)
    r = diagnose(synthetic(knobs={"apparatus.outlet_delta_mm": -1.3}), {}, experiments=FAKE)
    assert r["cause"]["name"] == "outlet_width"


def test_control_needs_no_cause():
    r = diagnose(synthetic(), {}, experiments=FAKE)
    assert r["cause"]["status"] == "no cause needed"
    assert r["candidates"] == [] and r["runs"] == 4  # discharge, beaker, two bar angles


def test_penalty_prefers_fewer_parameters():
    # the second parameter (size spread) changes nothing in the fakes: the 2-parameter candidate fits as well
    cands = {"glass_wall_friction": CANDIDATES["glass_wall_friction"],
             "glass_and_spread": Candidate("glass_and_spread", ("particle_glass.friction", "particles.size_spread"),
                                           "test only")}
    r = diagnose(synthetic({"particle_glass.friction": 0.8}), {}, experiments=FAKE, candidates=cands,
                 budget_per_candidate=9)
    by = {c["name"]: c for c in r["candidates"]}
    assert r["cause"]["name"] == "glass_wall_friction"
    assert by["glass_and_spread"]["n_params"] == 2
    assert by["glass_and_spread"]["score"] > by["glass_wall_friction"]["score"]


def test_no_candidate_explains_unrelated_residual():
    d = synthetic()
    d["observable"][5]["value"] *= 1.5  # bulk density off; only cohesion moves it, and then flow too
    r = diagnose(d, {}, experiments=FAKE, candidates=["glass_wall_friction", "outlet_width"])
    assert r["cause"]["status"] == "none explains the residuals"


def test_cache_shares_evaluations(tmp_path):
    cache = EvalCache(tmp_path)
    diagnose(synthetic({"particle_glass.friction": 0.8}), {}, experiments=FAKE, cache=cache)
    n = len(cache.data)
    r = diagnose(synthetic({"all.rolling_friction": 0.015}), {}, experiments=FAKE, cache=str(tmp_path))
    assert r["runs"] == 0 and len(EvalCache(tmp_path).data) == n


def test_calibrate_one_and_two_parameters():
    d = synthetic({"particle_glass.friction": 0.7}, rel_sigma=0.002)
    r = calibrate(d, ["particle_glass.friction"], budget=12, experiments=FAKE)
    v = r["values"]["particle_glass.friction"]
    assert v["value"] == pytest.approx(0.7, abs=0.01) and 0 < v["err"] < 0.05
    assert r["evaluations"] <= 12 and r["chi2_after"] < r["chi2_before"]
    d = synthetic({"particle_glass.friction": 0.6}, {"apparatus.outlet_delta_mm": -1.0}, rel_sigma=0.002)
    r = calibrate(d, ["particle_glass.friction", "apparatus.outlet_delta_mm"], budget=60, experiments=FAKE)
    assert r["evaluations"] <= 60
    assert r["values"]["apparatus.outlet_delta_mm"]["value"] == pytest.approx(-1.0, abs=0.1)
    assert r["values"]["particle_glass.friction"]["value"] == pytest.approx(0.6, abs=0.05)


def test_replicates_floor_sigma_with_realisation_spread():
    # a fake discharge whose flow LEVEL depends on the seed (±5 %) while it reports a tiny batch error: one
    # realisation against data from another looks "off"; three replicates see the spread and need no cause
    def noisy(model, setup, size="full", seed=0):
        out = fake_discharge(model, setup, size, seed)
        level = 1 + 0.05 * np.random.default_rng(100 + seed).normal()
        return dict({k: v * level for k, v in out.items()}, **{k + ".err": 1e-4 * abs(v) for k, v in out.items()})

    fakes = dict(FAKE, discharge=noisy)
    d = {"set": {"name": "reps"}, "apparatus": {"geometry": "mini"}, "particles": {"diameter_mm": 4.0},
         "observable": [dict(o, setup=dict(o["setup"])) for o in OBS[:5]]}
    truth = validate(d, {}, seed=7, experiments=fakes)["observables"]  # "data": another realisation
    for o in d["observable"]:
        o["value"], o["uncertainty"] = truth[o["name"]]["predicted"], 0.005 * abs(truth[o["name"]]["predicted"])
    one = diagnose(d, {}, experiments=fakes, candidates=["outlet_width"])
    three = diagnose(d, {}, experiments=fakes, candidates=["outlet_width"], replicates=3)
    assert one["cause"]["status"] != "no cause needed"
    assert three["cause"]["status"] == "no cause needed", three["baseline"]
    assert three["replicates"] == 3 and three["runs"] == 3
    b = three["baseline"]["observables"]["mass_flow"]
    levels = [1 + 0.05 * np.random.default_rng(100 + s).normal() for s in range(3)]
    assert b["predicted"] == pytest.approx(0.1 * np.mean(levels), rel=1e-12)
    assert b["predicted_err"] == pytest.approx(0.1 * np.std(levels, ddof=1) / math.sqrt(3), rel=1e-9)
