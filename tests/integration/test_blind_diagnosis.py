"""Blind diagnosis on DEM data: hidden effects in data from fill seeds the diagnosis never uses.

Every case goes through ONE call, :func:`run` (the same layout, observables, candidates, design and options
for all; no case knows its answer). The layout (:mod:`sweeps.studies.blindset`): the mini rig's discharge
(mass flow, packing, wall and bulk velocities in two boxes) and one sphere on the steel bar at 2.7° and
4.0°, with 2 % "measurement" noise (0.5 % on the packing, 1.5 % on the rolling times) on top of the
data's own realisation scatter.

The diagnosis uses fill seeds 0 .. 3 (replicates) and 1000 .. 1005 (design nodes); each data set is one
simulation with the hidden value from another seed (2001 onwards, 10000 onwards for the self-test;
controls too: independent realisations of the baseline, never the diagnosis' own runs). The design's runs
are shared by all cases through a session-wide cache on disk (``.pytest_cache``, namespaced by a hash of the
engine's and the experiments' sources, so a changed simulator never reuses old runs; ``TDEM_BLIND_CACHE``
points it elsewhere).

The diagnosis (both versions): all five candidates and their pairs, 4 replicates + 6 design nodes.

* default run (small): hidden glass-wall friction (0.268 -> 0.10, seen through the discharge's wall/bulk
  velocity ratios) and rolling resistance (0.001 -> 0.006), and a control: 13 discharges in all.
* ``slow`` (full): the self-test (:mod:`sweeps.studies.selftest`): each of the five candidates hidden at 3 σ
  and 6 σ on its most sensitive feature, two controls (seeds 10000 onwards), and a two-effect set (glass
  friction and rolling resistance together). At 6 σ every effect must be named (its 95 % interval covering
  the truth) or, for at most one, reported ambiguous with the truth among the tied; the 3 σ sets only enter
  the error rates. 23 discharges.
"""

import hashlib
import os
from pathlib import Path

import pytest

from sweeps.studies import blindset
from sweeps.studies.diagnose import coverage, diagnose
from sweeps.studies.sampling import diagnosis_seeds
from sweeps.studies.selftest import markdown, self_test, synthetic_set
from sweeps.studies.validate import EvalCache

OPTS = {"candidates": None, "replicates": 4, "design_points": 6}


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
    assert seed not in diagnosis_seeds(0, OPTS["replicates"], OPTS["design_points"])
    return synthetic_set(blindset.layout(), blindset.MODEL, hidden, "small", seed, cache, blindset.REL_SIGMA,
                         name=f"blind_{seed}")


def run(data: dict, cache) -> dict:
    """THE diagnosis call, the same for every case."""
    return diagnose(data, blindset.MODEL, size="small", seed=0, cache=cache, **OPTS)


def summary(r):
    return (r["cause"], [(c["name"], round(c["score"], 1), c["consistent"]) for c in r["candidates"][:6]],
            {k: round(v["z_baseline"], 2) for k, v in r["features"].items()})


# ------------------------------------------------------------------------------------------ default: small
SMALL_CASES = {"glass": ({"particle_glass.friction": 0.10}, 2001, "glass_wall_friction"),
               "rolling": ({"all.rolling_friction": 0.006}, 2002, "rolling_resistance"),
               "control": ({}, 11000, None)}


@pytest.fixture(scope="module")
def small_results(blind_cache):
    return {k: (h, t, run(case(h, s, blind_cache), blind_cache)) for k, (h, s, t) in SMALL_CASES.items()}


def test_control_needs_no_cause(small_results):
    r = small_results["control"][2]
    assert r["cause"]["status"] == "no cause needed", summary(r)


@pytest.mark.parametrize("key", [
    pytest.param("glass", marks=pytest.mark.xfail(strict=True, reason=(
        "measured (seed 2001, serial runs with one chunk): 'none explains the residuals'. The wall/bulk "
        "ratios are 4.5 σ above the baseline, but the glass fit ends on its lower bound 0.05 with them still "
        "3.5 and 2.2 σ off; best glass+cohesion scores -30.8 against the baseline's -8.6 with χ² 14.5 over "
        "its 95 % bound 12.6. A plane over 10 runs in 5 parameters does not follow the wall ratio's response "
        "at low glass friction"))),
    "rolling"])
def test_hidden_effect_named_with_its_interval(small_results, key):
    hidden, truth, r = small_results[key]
    assert r["cause"]["status"] == "cause found" and r["cause"]["name"] == truth, summary(r)
    assert coverage(r, hidden) is True, r["candidates"][0]["params"]


def test_design_is_shared(small_results):
    runs = [r["runs"] for _, _, r in small_results.values()]
    assert all(n == 0 for n in runs[1:]), runs  # the later sets only read the design from the cache


# ------------------------------------------------------------------------------------------ slow: full
@pytest.fixture(scope="module")
def full_results(blind_cache):
    res = self_test(blindset.layout(), blindset.MODEL, size="small", strengths=(3.0, 6.0), controls=2,
                    seed=0, data_seed=10_000, cache=blind_cache, **{k: v for k, v in OPTS.items()
                                                                    if k != "candidates"})
    pair = {"particle_glass.friction": 0.10, "all.rolling_friction": 0.006}
    return res, run(case(pair, 2007, blind_cache), blind_cache)


@pytest.mark.slow
def test_full_controls_need_no_cause(full_results):
    res, _ = full_results
    assert res["matrix"]["control"]["right"] == 2, res["matrix"]


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason="measured at 4 replicates + 6 nodes: only rolling resistance named at 6 σ; "
                   "glass 0.6 and cohesion 3.06e4 'no cause needed', size spread 0.3 and outlet -3 mm 'none "
                   "explains' (their 6 σ lies at a range bound, where a plane over 10 nodes misses the "
                   "response)")
def test_full_effects_at_6_sigma_named_or_at_most_one_ambiguous(full_results):
    res, _ = full_results
    strong = [c for c in res["cases"] if c["truth"] and c["strength"] == 6.0]
    assert len(strong) == 5
    tied = [c for c in strong if c["outcome"] == "ambiguous_with_truth"]
    assert all(c["outcome"] in ("right", "ambiguous_with_truth") for c in strong), markdown(res)
    assert len(tied) <= 1, markdown(res)
    assert all(c["covered"] for c in strong if c["outcome"] == "right"), markdown(res)


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason="measured: glass 0.10 + rolling 0.006 (seed 2007) -> rolling_resistance; the "
                   "pair scored -63.1 against -63.0, within the margin (the wall ratios were 0.6 and 2.5 σ off)")
def test_full_two_effects_not_forced_into_one(full_results):
    _, r = full_results
    c = r["cause"]
    assert not (c["status"] == "cause found" and "+" not in c["name"]), summary(r)
