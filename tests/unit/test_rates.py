"""The error-rate harness (:mod:`sweeps.studies.rates`) on fake experiments: a measured null, a perturbed
generator, hidden values drawn from the prior, controls; and its statistics (Wilson, Ledoit–Wolf, the
lack-of-fit split of the emulator's residuals).

The fakes are those of ``tests/unit/test_diagnose.py`` (the mini rig's noise levels, smooth responses), with
the generator's nuisances given an effect: restitution moves the flow level by 2 % per unit and the f64
state by 0.3 %, a model discrepancy the design's path does not have. A few seconds.
"""

import math

import numpy as np
import pytest

from sweeps.studies import blindset, rates
from sweeps.studies.diagnose import CANDIDATES
from sweeps.studies.emulator import FeatureSurface, ledoit_wolf_correlation
from sweeps.studies.generator import CONTROL_SEED, HIDDEN_SEED, NULL_SEED, noisy_set, plan
from tests.unit.test_diagnose import FAKE, fake_discharge

TWO = ("glass_wall_friction", "rolling_resistance")


def perturbable_discharge(model, setup, size="full", seed=0):
    out = fake_discharge(model, setup, size, seed)
    e = model.get("particle_particle", {}).get("restitution", 0.5)
    f = (1 + 0.02 * (e - 0.5)) * (1.003 if setup.get("precision") == "f64" else 1.0)
    return {k: v if k.endswith(".err") or "packing" in k else v * f for k, v in out.items()}


CFG = rates.Setting(layout=blindset.layout("fake_rates"), model={}, size="full", candidates=TWO,
                    experiments={**FAKE, "discharge": perturbable_discharge})


@pytest.fixture(scope="module")
def campaign():
    recs = rates.records(CFG, replicates=4, design_points=8, nulls=20, controls=10, hidden=8)
    return recs, rates.analyse(CFG, recs)


def test_wilson_interval_against_known_values():
    # Wilson (1927): 0 of 30 -> upper 0.1135; 5 of 10 -> 0.2366 .. 0.7634
    assert rates.wilson(0, 30)[0] == 0.0 and rates.wilson(0, 30)[1] == pytest.approx(0.11351, abs=1e-4)
    lo, hi = rates.wilson(5, 10)
    assert lo == pytest.approx(0.23659, abs=1e-4) and hi == pytest.approx(0.76341, abs=1e-4)
    assert all(math.isnan(x) for x in rates.wilson(0, 0))


def test_ledoit_wolf_shrinks_little_with_many_samples_and_much_with_few():
    rng = np.random.default_rng(3)
    C = np.array([[1.0, 0.8], [0.8, 1.0]])
    many = rng.multivariate_normal([0, 0], C, 4000)
    c, lam = ledoit_wolf_correlation(many)
    assert lam < 0.05 and c[0, 1] == pytest.approx(0.8, abs=0.03)
    assert np.allclose(np.diag(c), 1.0)
    few = rng.normal(size=(5, 6))  # independent: the sample correlation of 5 rows is noise
    c, lam = ledoit_wolf_correlation(few)
    assert lam > 0.3 and np.all(np.linalg.eigvalsh(c) > 0)


def test_misfit_is_the_emulators_variance_not_the_datas_scatter():
    """A curve a plane cannot follow, sampled with pure error 0.01 at 10 replicates: the realisation
    variance stays the replicates', the misfit becomes the prediction's own variance."""
    rng = np.random.default_rng(0)
    x = np.concatenate([np.zeros(10), np.linspace(-1, 1, 7)])[:, None]
    y = 3 * np.abs(x[:, 0]) ** 3 + 0.01 * rng.normal(size=len(x))
    rep = np.arange(len(x)) < 10
    s = FeatureSurface(x, y, rep)
    assert s.real_var == pytest.approx(s.rep_var) and s.lof_var > 10 * s.rep_var and s.lof_p < 0.05
    _, v = s.predict(np.array([[1.0], [0.0]]))
    assert v[0] >= (1 - math.exp(-2)) * s.lof_var  # the misfit's share at a half range from the baseline
    assert v[1] < 0.1 * s.lof_var  # the replicated baseline: the replicates pin the fit
    flat = FeatureSurface(x, 0.5 * x[:, 0] + 0.01 * rng.normal(size=len(x)), rep)  # no misfit: pooled
    assert flat.lof_var == 0.0 and flat.real_var == pytest.approx(flat.resid_ms)


def test_plan_splits_the_seeds_by_role():
    jobs = plan({}, {n: CANDIDATES[n] for n in TWO}, 4, 8, 20, 10, 8)
    seeds = {k: {j["seed"] for j in jobs if j["kind"] == k} for k in ("design", "null", "control", "hidden")}
    assert seeds["null"] == set(range(NULL_SEED, NULL_SEED + 20))
    assert seeds["control"] == set(range(CONTROL_SEED, CONTROL_SEED + 10))
    assert seeds["hidden"] == set(range(HIDDEN_SEED, HIDDEN_SEED + 8))
    assert not set.intersection(*seeds.values()) and not seeds["design"] & (seeds["null"] | seeds["hidden"])
    hidden = [j for j in jobs if j["kind"] == "hidden"]
    assert [j["truth"] for j in hidden][-1] == list(TWO)  # the pair
    from sweeps.studies.sampling import RANGES

    for j in hidden:  # drawn within the prior's ranges, the nuisance within 0.5 ± 0.1
        assert all(RANGES[p].lo <= v <= RANGES[p].hi for p, v in j["values"].items())
        assert 0.4 <= j["restitution"] <= 0.6


def test_heavy_noise_reports_sigma_from_the_noisy_value():
    lay = blindset.layout("n")
    vals = {o["name"]: 1.0 for o in lay["observable"]}
    d = noisy_set(lay, vals, blindset.REL_SIGMA, 5, heavy=True, name="n")
    o = d["observable"][0]
    assert o["uncertainty"] == pytest.approx(blindset.REL_SIGMA[o["quantity"]] * abs(o["value"]))
    g = noisy_set(lay, vals, blindset.REL_SIGMA, 5, heavy=False, name="n")["observable"][0]
    assert g["uncertainty"] == pytest.approx(blindset.REL_SIGMA[g["quantity"]] * 1.0 / 1e-3)  # 1 kg/s in g/s


def test_thresholds_are_the_nulls_and_the_nulls_report_no_rate(campaign):
    recs, res = campaign
    th = res["thresholds"]
    assert th["n"] == 20
    assert th["margin_baseline"] == max(s["gain"] for s in res["null"])
    assert th["chi2_bound"] == max(s["chi2"] for s in res["null"])
    assert {r["seed"] for r in res["rows"]}.isdisjoint(s["seed"] for s in res["null"])
    assert res["design"] == {"replicates": 24, "nodes": 8}  # the nulls join the replicates


def test_controls_and_hidden_sets_through_the_blind_generator(campaign):
    """The rates on the fakes: few false causes on controls, the carried effects named, intervals covering."""
    _, res = campaign
    t = res["table"]
    assert t["controls"]["false_cause"]["n"] == 10 and t["controls"]["false_cause"]["k"] <= 1, res["rows"]
    strong = t["hidden_3sigma"]
    n = strong["named_or_tied"]["n"]
    assert n >= 5 and strong["named_or_tied"]["k"] >= n - 1, res["rows"]
    assert t["coverage"]["n"] >= 5 and t["coverage"]["k"] >= t["coverage"]["n"] - 2, res["rows"]
    lo, hi = t["controls"]["false_cause"]["wilson95"]
    assert lo <= t["controls"]["false_cause"]["rate"] <= hi


def test_student_t_likelihood_and_its_held_out_conditional():
    """The t density equals scipy's multivariate t; ln p(f) − ln p(f₋ₖ) is the held-out conditional (for the
    Gaussian and the t alike); one feature far off costs the t less than the Gaussian."""
    from scipy.stats import multivariate_t

    from sweeps.studies.selection import Problem

    rng = np.random.default_rng(1)
    A = rng.normal(size=(4, 4))
    S = A @ A.T + 4 * np.eye(4)
    f = np.array([0.3, -1.0, 0.5, 40.0])
    mu, SS = np.zeros((1, 4)), S[None]
    every = np.ones(4, bool)
    for nu in (None, 4.0):
        pb = Problem(f, np.zeros((4, 4)), np.zeros(4), None, np.zeros(0), nu=nu)
        for k in range(4):
            keep = every.copy()
            keep[k] = False
            assert pb.heldout(mu, SS, k)[0] == pytest.approx(pb.loglik(mu, SS, every)[0] - pb.loglik(mu, SS, keep)[0])
    t = Problem(f, np.zeros((4, 4)), np.zeros(4), None, np.zeros(0), nu=4.0)
    assert t.loglik(mu, SS, every)[0] == pytest.approx(multivariate_t(np.zeros(4), S, df=4).logpdf(f))
    g = Problem(f, np.zeros((4, 4)), np.zeros(4), None, np.zeros(0))
    assert t.heldout(mu, SS, 3)[0] > g.heldout(mu, SS, 3)[0]
    with pytest.raises(ValueError, match="nu"):
        Problem(f, np.zeros((4, 4)), np.zeros(4), None, np.zeros(0), nu=0.0)


@pytest.fixture(scope="module")
def evidence(campaign):
    """The same records analysed by the Gaussian-process emulator, the t likelihood and the evidence decision."""
    import dataclasses

    recs, _ = campaign
    cfg = dataclasses.replace(CFG, surface="gp", nu=4.0, decision="evidence")
    return rates.analyse(cfg, recs)


def test_the_evidence_decision_through_the_same_harness(evidence):
    """Its baseline floor is the nulls' smallest baseline posterior; on the fakes it keeps the controls clean and
    names (or ties) the carried effects, with covering intervals."""
    th, t = evidence["thresholds"], evidence["table"]
    assert th["baseline_floor"] == min(s["baseline_posterior"] for s in evidence["null"])
    assert 0 < th["baseline_floor"] < 1
    assert t["controls"]["false_cause"]["n"] == 10 and t["controls"]["false_cause"]["k"] <= 1, evidence["rows"]
    strong = t["hidden_3sigma"]
    n = strong["named_or_tied"]["n"]
    assert n >= 5 and strong["named_or_tied"]["k"] >= n - 1, evidence["rows"]
    assert t["coverage"]["n"] >= 5 and t["coverage"]["k"] >= t["coverage"]["n"] - 2, evidence["rows"]
