"""Blind diagnosis on DEM data: hidden effects in data from fill seeds the diagnosis never uses.

Every case goes through ONE call, :func:`run` (the same layout, observables, candidates, design and options
for all; no case knows its answer). The layout (:mod:`sweeps.studies.blindset`): the mini rig's discharge
(mass flow, packing, wall and bulk velocities in two boxes) and one sphere on the steel bar at 2.7° and
4.0°, with 2–3 % "measurement" noise on top of the data's own realisation scatter.

The diagnosis uses fill seeds 0 .. R + N − 1 (replicates, design nodes); each data set is one simulation
with the hidden value from a seed of 2001 onwards (controls too: independent realisations of the baseline,
never the diagnosis' own runs). The design's runs are shared by all cases through a session-wide cache on
disk (``.pytest_cache``, namespaced by a hash of the engine's and the experiments' sources, so a changed
simulator never reuses old runs; ``TDEM_BLIND_CACHE`` points it elsewhere).

* default run (small): candidates glass-wall friction, outlet width and rolling resistance; 3 replicates +
  8 nodes; hidden glass friction and a wider outlet, and a control. 14 discharges.
* ``slow`` (full): all five candidates and pairs; 4 replicates + 16 nodes; four hidden effects (glass
  friction seen through the discharge, rolling resistance, size spread, outlet width), two controls and a
  two-effect set. 27 discharges.
"""

import hashlib
import os
from pathlib import Path

import pytest

from sweeps.studies import blindset
from sweeps.studies.diagnose import coverage, diagnose
from sweeps.studies.selftest import synthetic_set
from sweeps.studies.validate import EvalCache

SMALL = {"candidates": ["glass_wall_friction", "outlet_width", "rolling_resistance"], "replicates": 3,
         "design_points": 8}
FULL = {"candidates": None, "replicates": 4, "design_points": 16}


def _source_hash() -> str:
    """A hash of everything that makes a run: the engine, the geometry, the exchanger run and the experiments."""
    import geometry
    import sweeps
    import taichi_dem

    root = Path(sweeps.__file__).parent
    files = [p for pkg in (taichi_dem, geometry) for p in sorted(Path(pkg.__file__).parent.rglob("*.py"))]
    files += [root / "run.py", root / "sensors.py", root / "config.py", root / "studies" / "experiments.py"]
    h = hashlib.sha256()
    for p in files:
        h.update(p.read_bytes())
    return h.hexdigest()[:12]


@pytest.fixture(scope="session")
def blind_cache(request):
    where = os.environ.get("TDEM_BLIND_CACHE")
    path = Path(where) if where else request.config.cache.mkdir(f"tdem-blind-{_source_hash()}")
    return EvalCache(path)


def case(hidden: dict, seed: int, cache) -> dict:
    """The data set of one case: a simulation with ``hidden`` on from fill seed ``seed`` + measurement noise."""
    assert seed >= 2000  # never one of the diagnosis' seeds
    return synthetic_set(blindset.layout(), blindset.MODEL, hidden, "small", seed, cache, blindset.REL_SIGMA,
                         name=f"blind_{seed}")


def run(data: dict, cache, opts: dict) -> dict:
    """THE diagnosis call, the same for every case of a version."""
    return diagnose(data, blindset.MODEL, size="small", seed=0, cache=cache, **opts)


def summary(r):
    return (r["cause"], [(c["name"], round(c["score"], 1), c["consistent"]) for c in r["candidates"][:6]],
            {k: round(v["z_baseline"], 2) for k, v in r["features"].items()})


def named_or_tied(r, truth):
    c = r["cause"]
    return c["name"] == truth or (c["status"] == "ambiguous" and truth in c["tied"])


# ------------------------------------------------------------------------------------------ default: small
@pytest.fixture(scope="module")
def small_results(blind_cache):
    cases = {"glass": ({"particle_glass.friction": 0.10}, 2001),
             "outlet": ({"apparatus.outlet_delta_mm": 1.5}, 2004),
             "control": ({}, 2005)}
    return {k: (h, run(case(h, s, blind_cache), blind_cache, SMALL)) for k, (h, s) in cases.items()}


def test_small_control_needs_no_cause(small_results):
    _, r = small_results["control"]
    assert r["cause"]["status"] == "no cause needed", summary(r)


@pytest.mark.parametrize("key,truth", [("glass", "glass_wall_friction"), ("outlet", "outlet_width")])
def test_small_hidden_effect_named_with_its_interval(small_results, key, truth):
    hidden, r = small_results[key]
    assert r["cause"]["status"] == "cause found" and r["cause"]["name"] == truth, summary(r)
    assert coverage(r, hidden) is True, r["candidates"][0]["params"]


def test_small_design_is_shared(small_results):
    runs = [r["runs"] for _, r in small_results.values()]
    assert all(n == 0 for n in runs[1:]), runs  # the later sets only read the design from the cache


# ------------------------------------------------------------------------------------------ slow: full
FULL_CASES = {"glass": ({"particle_glass.friction": 0.10}, 2001, "glass_wall_friction"),
              "rolling": ({"all.rolling_friction": 0.006}, 2002, "rolling_resistance"),
              "spread": ({"particles.size_spread": 0.2}, 2003, "size_spread"),
              "outlet": ({"apparatus.outlet_delta_mm": 1.5}, 2004, "outlet_width")}


@pytest.fixture(scope="module")
def full_results(blind_cache):
    out = {k: (h, t, run(case(h, s, blind_cache), blind_cache, FULL)) for k, (h, s, t) in FULL_CASES.items()}
    for k, s in (("control1", 2005), ("control2", 2006)):
        out[k] = ({}, None, run(case({}, s, blind_cache), blind_cache, FULL))
    pair = {"particle_glass.friction": 0.10, "all.rolling_friction": 0.006}
    out["pair"] = (pair, None, run(case(pair, 2007, blind_cache), blind_cache, FULL))
    return out


@pytest.mark.slow
def test_full_controls_need_no_cause(full_results):
    for k in ("control1", "control2"):
        r = full_results[k][2]
        assert r["cause"]["name"] is None and r["cause"]["status"] != "ambiguous", (k, summary(r))


@pytest.mark.slow
def test_full_hidden_effects_named_or_at_most_one_ambiguous(full_results):
    named, tied = [], []
    for k in FULL_CASES:
        hidden, truth, r = full_results[k]
        assert named_or_tied(r, truth), (k, summary(r))
        if r["cause"]["status"] == "cause found":
            named.append(k)
            assert coverage(r, hidden) is True, (k, r["candidates"][0]["params"])
        else:
            tied.append(k)
    assert len(tied) <= 1, tied


@pytest.mark.slow
def test_full_two_effects_not_forced_into_one(full_results):
    r = full_results["pair"][2]
    c = r["cause"]
    assert not (c["status"] == "cause found" and "+" not in c["name"]), summary(r)
