"""Blind diagnosis on DEM data: hidden effects in data from fill seeds the diagnosis never uses.

Every case goes through ONE call, :func:`run` (the same layout, observables, candidates, design and options
for all; no case knows its answer). The layout (:mod:`sweeps.studies.blindset`): the mini rig's discharge
(mass flow, the settled fill's packing, wall and bulk velocities in two boxes), the flow of the same fill
through a 16 mm slot, and one sphere on the steel bar at 2.7° and 4.0°, with 2 % "measurement" noise
(0.5 % on the packing, 1.5 % on the rolling times) on top of the data's own realisation scatter.

The diagnosis uses fill seeds 0 .. 3 (replicates) and 1000 .. 1019 (design nodes); each data set is one
simulation with the hidden value from another seed (2101 onwards, 10000 onwards for the self-test;
controls too: independent realisations of the baseline, never the diagnosis' own runs). The design's runs
are shared by all cases through a session-wide cache on disk (``.pytest_cache``, namespaced by a hash of the
engine's and the experiments' sources, so a changed simulator never reuses old runs; ``TDEM_BLIND_CACHE``
points it elsewhere).

The full diagnosis (the five-effect version and the self-test): all five candidates and their pairs, 4
replicates + 20 design nodes (the smallest design whose surfaces keep their square terms with room to
spare: 11 coefficients, 24 runs).

* ``slow``, the five-effect version: five hidden effects at moderate strength: glass-wall friction 0.268 ->
  0.10 (seen through the discharge's wall/bulk velocity ratios), rolling resistance 0.001 -> 0.006, the
  outlet 2.25 mm narrower, cohesion 4·10⁴ J/m³ (the range's upper bound) and a size spread of 0.25; two
  controls; and a two-effect set (glass friction and rolling resistance together), which must not be forced
  into one cause. 24 + 8 runs of both slot widths, about 14 minutes of one core: more than the suite's
  budget leaves.
* ``slow``, the four-effect version: the same layout, data sets and call with four candidates (glass-wall
  friction, rolling resistance, size spread and the outlet, and their pairs; cohesion is left to the
  five-effect version) on 4 replicates + 12 nodes: the four effects' sets, both controls and the two-effect
  set. 16 + 7 runs of both slot widths, about 9 minutes of one core.
* default run, the smaller version: two candidates (glass-wall friction and rolling resistance, and their
  pair) on 4 replicates + 6 nodes: the glass and rolling sets, the two-effect set and one control. 10 + 4
  runs of both slot widths.
* ``slow``, the error rates (:mod:`sweeps.studies.rates`): the campaign of ``benchmarks/diagnosis_campaign.py``
  (8 replicates + 20 nodes, 40 null realisations that set the thresholds, 30 controls and 40 hidden sets from
  the blind generator, values drawn from the prior), read from ``TDEM_CAMPAIGN`` (its JSON lines) or run here
  (about an hour of one core); the issue's targets. The default run holds the same harness on fake
  experiments (``tests/unit/test_rates.py``): a DEM null of even 20 realisations costs more than the suite's
  budget leaves.
* ``slow``: the self-test (:mod:`sweeps.studies.selftest`): each of the five candidates hidden at 3 σ and
  6 σ of the design's emulator on its most sensitive feature, and two controls (seeds 10000 onwards); the
  confusion matrix of docs/diagnose.md.
"""

import hashlib
import os
from pathlib import Path

import pytest

from sweeps.studies import blindset
from sweeps.studies.diagnose import coverage, diagnose
from sweeps.studies.evalcache import EvalCache
from sweeps.studies.sampling import diagnosis_seeds
from sweeps.studies.selftest import markdown, self_test, synthetic_set

OPTS = {"candidates": None, "replicates": 4, "design_points": 20}
#: the four-effect version (``slow``): four candidates (and their pairs), a quadratic over four parameters
#: (9 coefficients, 16 runs)
OPTS_FOUR = {"candidates": ["glass_wall_friction", "rolling_resistance", "size_spread", "outlet_width"],
             "replicates": 4, "design_points": 12}
#: the default run's version: two candidates (and their pair), a quadratic over two parameters
OPTS_SMALL = {"candidates": ["glass_wall_friction", "rolling_resistance"], "replicates": 4, "design_points": 6}


def _source_hash() -> str:
    """A hash of everything that makes a run: the engine, the geometry, the exchanger run and the experiments."""
    import geometry
    import sweeps
    import taichi_dem

    root = Path(sweeps.__file__).parent
    files = [p for pkg in (taichi_dem, geometry) for p in sorted(Path(pkg.__file__).parent.rglob("*.py"))]
    files += sorted(root.glob("*.py")) + [root / "studies" / "experiments.py", root / "studies" / "fills.py"]
    h = hashlib.sha256()
    for p in files:
        h.update(p.read_bytes())
    return h.hexdigest()[:12]


@pytest.fixture(scope="session")
def blind_cache(request):
    where = os.environ.get("TDEM_BLIND_CACHE")
    path = Path(where) if where else request.config.cache.mkdir(f"tdem-blind-{_source_hash()}")
    return EvalCache(path)


def case(hidden: dict, seed: int, cache, opts: dict = OPTS) -> dict:
    """The data set of one case: a simulation with ``hidden`` on from fill seed ``seed`` + measurement noise."""
    assert seed not in diagnosis_seeds(0, opts["replicates"], opts["design_points"])
    return synthetic_set(blindset.layout(), blindset.MODEL, hidden, "small", seed, cache, blindset.REL_SIGMA,
                         name=f"blind_{seed}")


def run(data: dict, cache, opts: dict = OPTS) -> dict:
    """THE diagnosis call, the same for every case of a version."""
    return diagnose(data, blindset.MODEL, size="small", seed=0, cache=cache, **opts)


def summary(r):
    return (r["cause"], [(c["name"], round(c["score"], 1), c["consistent"]) for c in r["candidates"][:6]],
            {k: round(v["z_baseline"], 2) for k, v in r["features"].items()})


# ------------------------------------------------------------------------------------------ slow: five effects
CASES = {"glass": ({"particle_glass.friction": 0.10}, 2101, "glass_wall_friction"),
         "rolling": ({"all.rolling_friction": 0.006}, 2102, "rolling_resistance"),
         "outlet": ({"apparatus.outlet_delta_mm": -2.25}, 2103, "outlet_width"),
         "cohesion": ({"all.cohesion": 4e4}, 2104, "cohesion"),
         "spread": ({"particles.size_spread": 0.25}, 2105, "size_spread"),
         "control_a": ({}, 11100, None),
         "control_b": ({}, 11101, None),
         "pair": ({"particle_glass.friction": 0.10, "all.rolling_friction": 0.006}, 2107, None)}
EFFECTS = ("glass", "rolling", "outlet", "cohesion", "spread")


@pytest.fixture(scope="module")
def results(blind_cache):
    return {k: (h, t, run(case(h, s, blind_cache), blind_cache)) for k, (h, s, t) in CASES.items()}


@pytest.mark.slow
@pytest.mark.parametrize("key", ["control_a", "control_b"])
def test_control_needs_no_cause(results, key):
    r = results[key][2]
    assert r["cause"]["status"] == "no cause needed", summary(r)


def outcome(key, results) -> str:
    hidden, truth, r = results[key]
    c = r["cause"]
    if c["status"] == "cause found" and c["name"] == truth:
        return "right" if coverage(r, hidden) else "right, interval misses"
    if c["status"] == "ambiguous" and truth in c["tied"]:
        return "ambiguous with the truth"
    return f"{c['status']}: {c['name']}"


def ambiguous_at_most_once(results, effects):
    out = {k: outcome(k, results) for k in effects}
    assert sum(v == "ambiguous with the truth" for v in out.values()) <= 1, out


def not_forced_into_one(results):
    c = results["pair"][2]["cause"]
    assert not (c["status"] == "cause found" and "+" not in c["name"]), summary(results["pair"][2])


def design_is_shared(results):
    runs = [r["runs"] for _, _, r in results.values()]
    assert all(n == 0 for n in runs[1:]), runs  # the later sets only read the design from the cache


@pytest.mark.slow
@pytest.mark.parametrize("key", [
    "glass", "rolling", "spread", "cohesion",
    pytest.param("outlet", marks=pytest.mark.xfail(strict=True, reason=(
        "the outlet against four other effects: with five candidates on 20 nodes outlet_width does not beat "
        "the baseline by the naming margin held out, so the set gets 'no cause needed' (with four candidates "
        "on 12 nodes it is named); docs/diagnose.md, 'What the method cannot tell apart'")))])
def test_hidden_effect_named_with_its_interval(results, key):
    """Named with a 95 % interval that covers it, or reported ambiguous with the true cause among the tied
    (which :func:`test_at_most_one_effect_ambiguous` allows once)."""
    assert outcome(key, results) in ("right", "ambiguous with the truth"), summary(results[key][2])


@pytest.mark.slow
def test_at_most_one_effect_ambiguous(results):
    ambiguous_at_most_once(results, EFFECTS)


@pytest.mark.slow
def test_two_effects_not_forced_into_one(results):
    not_forced_into_one(results)


@pytest.mark.slow
def test_design_is_shared(results):
    design_is_shared(results)


# ------------------------------------------------------------------------------------------ slow: four effects
FOUR_CASES = {k: CASES[k] for k in ("glass", "rolling", "outlet", "spread", "control_a", "control_b", "pair")}
FOUR_EFFECTS = ("glass", "rolling", "outlet", "spread")


@pytest.fixture(scope="module")
def four_results(blind_cache):
    return {k: (h, t, run(case(h, s, blind_cache, OPTS_FOUR), blind_cache, OPTS_FOUR))
            for k, (h, s, t) in FOUR_CASES.items()}


@pytest.mark.slow
@pytest.mark.parametrize("key", ["control_a", "control_b"])
def test_four_control_needs_no_cause(four_results, key):
    r = four_results[key][2]
    assert r["cause"]["status"] == "no cause needed", summary(r)


@pytest.mark.slow
@pytest.mark.parametrize("key", FOUR_EFFECTS)
def test_four_effect_named_with_its_interval(four_results, key):
    assert outcome(key, four_results) in ("right", "ambiguous with the truth"), summary(four_results[key][2])


@pytest.mark.slow
def test_four_at_most_one_effect_ambiguous(four_results):
    ambiguous_at_most_once(four_results, FOUR_EFFECTS)


@pytest.mark.slow
def test_four_two_effects_not_forced_into_one(four_results):
    not_forced_into_one(four_results)


# ------------------------------------------------------------------------------------------ default: smaller
SMALL_CASES = {k: CASES[k] for k in ("glass", "rolling", "pair", "control_a")}


@pytest.fixture(scope="module")
def small_results(blind_cache):
    return {k: (h, t, run(case(h, s, blind_cache, OPTS_SMALL), blind_cache, OPTS_SMALL))
            for k, (h, s, t) in SMALL_CASES.items()}


def test_small_control_needs_no_cause(small_results):
    r = small_results["control_a"][2]
    assert r["cause"]["status"] == "no cause needed", summary(r)


@pytest.mark.parametrize("key", ["glass", "rolling"])
def test_small_effect_named_with_its_interval(small_results, key):
    assert outcome(key, small_results) == "right", summary(small_results[key][2])


def test_small_two_effects_not_forced_into_one(small_results):
    not_forced_into_one(small_results)


def test_small_design_is_shared(small_results):
    design_is_shared(small_results)


# ------------------------------------------------------------------------------------------ slow: self-test
@pytest.fixture(scope="module")
def full_results(blind_cache):
    return self_test(blindset.layout(), blindset.MODEL, size="small", strengths=(3.0, 6.0), controls=2,
                     seed=0, data_seed=10_000, cache=blind_cache,
                     **{k: v for k, v in OPTS.items() if k != "candidates"})


@pytest.mark.slow
def test_full_controls_need_no_cause(full_results):
    assert full_results["matrix"]["control"]["right"] == 2, full_results["matrix"]


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason=(
    "the self-test's strengths are set by the design's own emulator, whose '6 σ' can move the data far less "
    "than 6 σ (glass friction, size spread), and size spread and cohesion share the fill's packing, so not "
    "every 6 σ effect is named or tied; the matrix is in docs/diagnose.md"))
def test_full_effects_at_6_sigma_named_or_at_most_one_ambiguous(full_results):
    strong = [c for c in full_results["cases"] if c["truth"] and c["strength"] == 6.0]
    assert len(strong) == 5
    tied = [c for c in strong if c["outcome"] == "ambiguous_with_truth"]
    assert all(c["outcome"] in ("right", "ambiguous_with_truth") for c in strong), markdown(full_results)
    assert len(tied) <= 1, markdown(full_results)
    assert all(c["covered"] for c in strong if c["outcome"] == "right"), markdown(full_results)


# ------------------------------------------------------------------------------------------ slow: error rates
@pytest.fixture(scope="module")
def campaign_rates():
    """The measured configuration (the Gaussian-process emulator, the t likelihood, the decision by evidence) on
    the third round's sets: ``TDEM_CAMPAIGN`` (the design and the nulls) and ``TDEM_CAMPAIGN_SETS`` (the sets,
    e.g. benchmarks/results/diagnosis_campaign/runs.jsonl and sets3.jsonl), or the campaign run here."""
    from sweeps.studies import rates

    cfg = rates.Setting(surface="gp", nu=4.0, decision="evidence")
    where, sets = os.environ.get("TDEM_CAMPAIGN"), os.environ.get("TDEM_CAMPAIGN_SETS")
    recs = rates.load(where) if where else rates.records(cfg, replicates=8, design_points=20, nulls=40, controls=60,
                                                          hidden=60, control_seed=32000, hidden_seed=42000)
    if sets:
        other = rates.load(sets)
        recs["control"], recs["hidden"] = other["control"], other["hidden"]
    return rates.analyse(cfg, recs)


@pytest.mark.slow
def test_rates_false_cause_on_controls(campaign_rates):
    """At least 30 controls that set no threshold; false causes at most 5 %, upper 95 % limit at most 15 %."""
    from sweeps.studies.rates import markdown

    fc = campaign_rates["table"]["controls"]["false_cause"]
    assert fc["n"] >= 30 and fc["rate"] <= 0.05 and fc["wilson95"][1] <= 0.15, markdown(campaign_rates)


@pytest.mark.slow
def test_rates_named_when_carried(campaign_rates):
    """The right cause named or tied in at least 70 % of the sets carried at 3 σ or more."""
    from sweeps.studies.rates import markdown

    assert campaign_rates["table"]["hidden_3sigma"]["named_or_tied"]["rate"] >= 0.7, markdown(campaign_rates)


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason=(
    "measured (benchmarks/results/diagnosis_campaign/rates3_gp_t4_evidence.md): coverage 18 of 29 (62 %, "
    "Wilson 95 %: 44-77 %): the emulator's mean is off at rolling resistance near its range's top, size spread "
    "above 0.2 and the pairs; docs/diagnose.md, 'A third round'"))
def test_rates_intervals_cover(campaign_rates):
    """The true values inside the 95 % intervals in at least 85 % of the sets whose cause was named or tied."""
    from sweeps.studies.rates import markdown

    assert campaign_rates["table"]["coverage"]["rate"] >= 0.85, markdown(campaign_rates)
