"""The diagnosis' newer pieces against cases with known answers: the Gaussian-process surface (its nugget is the
scatter, its variance grows away from the nodes), the model-discrepancy term (a systematic offset of stated size
is not taken for a second cause) and the decision by posterior model probabilities. No DEM: a linear fake
emulator and drawn data; under a second.
"""

import math

import numpy as np
import pytest

from sweeps.studies.emulator import Emulator
from sweeps.studies.gp_surface import GPSurface
from sweeps.studies.selection import Problem, decide_by_evidence, model_posterior, score_candidate


def _design(rng, n_nodes=30, n_rep=8, d=2):
    x = np.vstack([rng.uniform(-1, 1, size=(n_nodes, d)), np.zeros((n_rep, d))])
    rep = np.arange(len(x)) >= n_nodes
    return x, rep


def test_gp_nugget_is_the_scatter_and_its_intervals_cover():
    """y = sin(2 x₀) + 0.3 x₁² + ε, σ = 0.05: the learned nugget's sd is within 40 % of σ, the mean's error at
    200 new points is within 2.5 predictive sd at 95 % of them or more (a quadratic in x₀ cannot follow the sine),
    and the variance at a far corner without nodes exceeds the variance at the replicated baseline."""
    rng = np.random.default_rng(3)
    x, rep = _design(rng)
    x = x[(np.abs(x[:, 0]) < 0.7) | rep]  # no nodes beyond |x₀| = 0.7
    rep = np.all(x == 0, 1)

    def truth(x):
        return np.sin(2 * x[:, 0]) + 0.3 * x[:, 1] ** 2

    y = truth(x) + 0.05 * rng.normal(size=len(x))
    s = GPSurface(x, y, rep)
    assert 0.6 * 0.05 < math.sqrt(s.noise_var) < 1.4 * 0.05
    xt = rng.uniform(-0.7, 0.7, size=(200, 2))
    m, v = s.predict(xt)
    assert np.mean(np.abs(m - truth(xt)) <= 2.5 * np.sqrt(v)) >= 0.95
    _, v_corner = s.predict(np.array([[1.0, 1.0]]))
    _, v_base = s.predict(np.zeros((1, 2)))
    assert v_corner[0] > 4 * v_base[0]
    assert s.summary()["surface"] == "gp"
    # the optimiser's restarts are seeded: the same data give the same surface
    again = GPSurface(x, y.copy(), rep)
    np.testing.assert_allclose(again.predict(xt)[0], m, rtol=1e-9, atol=1e-12)


def test_emulator_takes_either_surface_by_name():
    rng = np.random.default_rng(4)
    x, rep = _design(rng)
    F = np.stack([x[:, 0] + 0.02 * rng.normal(size=len(x)), x[:, 1] ** 2 + 0.02 * rng.normal(size=len(x))], 1)
    for name in ("quadratic", "gp"):
        em = Emulator(("a", "b"), [-1, -1], [1, 1], x, F, rep, surface=name)
        assert em.surfaces[0].summary()["surface"] == name
        mu, _ = em.predict(np.array([[0.5, 0.5]]))
        assert mu[0] == pytest.approx([0.5, 0.25], abs=0.05)
    with pytest.raises(ValueError, match="surface"):
        Emulator(("a", "b"), [-1, -1], [1, 1], x, F, rep, surface="spline")


class LinearFake:
    """Features f = A u (exact), realisation noise σ² I: an emulator with no error of its own."""

    def __init__(self, A, sd):
        self.A = np.asarray(A, float)
        self.noise_cov = sd**2 * np.eye(self.A.shape[0])

    def predict(self, u):
        u = np.atleast_2d(u)
        return u @ self.A.T, np.zeros((len(u), self.A.shape[0]))

    def near_failed(self, u):
        return False


#: effect a moves features 0 and 1 (a flow and a velocity), effect b moves feature 2 alone (a packing)
A = [[1.0, 0.0], [0.5, 0.0], [0.0, 1.0]]


def _score_all(pb):
    lo, hi = np.array([-1.0, -1.0]), np.array([1.0, 1.0])
    base = score_candidate(pb, [], lo, hi)
    res = []
    for name, members, idx in (("a", ["a"], [0]), ("b", ["b"], [1]), ("a+b", ["a", "b"], [0, 1])):
        r = score_candidate(pb, idx, lo, hi)
        r.update(name=name, members=members)
        res.append(r)
    return base, res


def test_a_stated_discrepancy_keeps_a_systematic_offset_from_naming_a_second_cause():
    """Data: effect a at u = 0.6 plus a systematic offset of the packing feature by 4 realisation sd (the model's
    fill lighter than the data's). Without a discrepancy term the pair a+b takes the posterior; with the stated
    discrepancy of that feature (sd 4 σ) the single a is the most probable and the pair is not named."""
    sd = 0.01
    f = np.array([0.6, 0.3, 4 * sd])
    cov_meas = 1e-8 * np.eye(3)
    answers = {}
    for label, disc in (("none", np.zeros((3, 3))), ("stated", np.diag([0.0, 0.0, (4 * sd) ** 2]))):
        pb = Problem(f, cov_meas + disc, np.zeros(3), LinearFake(A, sd), np.zeros(2))
        base, res = _score_all(pb)
        post = model_posterior(base, res)
        answers[label] = (post, decide_by_evidence(res, base, post, baseline_floor=0.5))
    post, d = answers["none"]
    assert d["name"] == "a+b" and post["a+b"] > 0.9
    post, d = answers["stated"]
    assert post["a"] > 2 * post["a+b"] and d["name"] != "a+b" and "a" in ([d["name"]] + d["tied"])


def test_evidence_decision_names_a_single_ties_two_and_needs_nothing_for_the_baseline():
    sd = 0.01
    cases = {"a": np.array([0.5, 0.25, 0.0]), "baseline": np.array([0.004, -0.003, 0.002])}
    for truth, f in cases.items():
        pb = Problem(f, 1e-8 * np.eye(3), np.zeros(3), LinearFake(A, sd), np.zeros(2))
        base, res = _score_all(pb)
        post = model_posterior(base, res)
        d = decide_by_evidence(res, base, post, baseline_floor=0.5)
        assert (d["name"] or "baseline") == truth, d
        assert sum(post.values()) == pytest.approx(1.0)
    # two effects that move the same single feature the same way cannot be told apart: ambiguous, both listed
    same = [[1.0, 1.0]]
    pb = Problem(np.array([0.5]), 1e-8 * np.eye(1), np.zeros(1), LinearFake(same, sd), np.zeros(2))
    base, res = _score_all(pb)
    d = decide_by_evidence([r for r in res if r["name"] != "a+b"], base,
                           model_posterior(base, [r for r in res if r["name"] != "a+b"]), baseline_floor=0.5)
    assert d["status"] == "ambiguous" and set(d["tied"]) == {"a", "b"}


def test_the_level_prior_moves_the_posterior_as_bayes_rule_says():
    """Halving the pair level's prior against the single's halves the pair's posterior odds; a prior with a
    missing or non-positive level is refused."""
    pb = Problem(np.array([0.6, 0.3, 0.04]), 1e-8 * np.eye(3), np.zeros(3), LinearFake(A, 0.01), np.zeros(2))
    base, res = _score_all(pb)
    even = model_posterior(base, res)
    less = model_posterior(base, res, {"baseline": 1.0, "single": 1.0, "pair": 0.5})
    assert (less["a+b"] / less["a"]) == pytest.approx(0.5 * even["a+b"] / even["a"], rel=1e-9)
    assert sum(less.values()) == pytest.approx(1.0)
    for bad in ({"baseline": 1.0, "single": 1.0}, {"baseline": 1.0, "single": 1.0, "pair": 0.0}):
        with pytest.raises(ValueError, match="model prior"):
            model_posterior(base, res, bad)
