"""Model choice: which candidate (one effect, two at once, or none) predicts held-out features best.

Likelihood. For parameters u of a candidate (the others at the baseline), the features of the data are
Gaussian, f ~ N(μ(u), Σ(u)), with μ the emulator's mean and

    Σ(u) = Σ_meas + c · Σ_noise + diag(var_emu(u))

Σ_meas the data's measurement covariance (:mod:`.features`), Σ_noise the realisation covariance of one run
(:mod:`.emulator`, correlated within a run; c = 1 for a data set that is one realisation, 1/n for the mean
of n, 0 when its uncertainties already include it) and var_emu the emulator's own uncertainty. A censored
feature (a bound) contributes log Φ((bound − μ)/s) instead of a Gaussian term (it comes from a run of its
own, so it is taken as independent of the others).

Robust option (``nu``): the plain features' density is the multivariate Student-t of scale matrix Σ(u) with
ν degrees of freedom instead of the Gaussian (Lange, Little & Taylor 1989, J. Am. Stat. Assoc. 84:881), and a
held-out feature's density the t conditional on the others (ν + K − 1 dof, its scale widened by the others'
Mahalanobis distance): one feature far off weighs less than under a Gaussian.

Posterior. u uniform over the candidate's physical ranges (:data:`sweeps.studies.sampling.RANGES`), on a grid
(121 points in one dimension, 41² in two). The fitted value is the posterior median with 68 % and 95 %
central credible intervals; a 95 % interval that reaches a range bound is reported (``at_bound``).

Score (K-fold over features, K = their number). For each feature k: fit on all the others (posterior
given f₋ₖ) and predict f_k (the posterior-predictive density, the conditional Gaussian averaged over that
posterior)::

    score = −2 Σ_k ln p(f_k | f₋ₖ)

No penalty is added: a parameter the other features do not pin down spreads the prediction of the held-out
one over its range, which lowers that density by itself (Occam's factor). The baseline's score is the same
with u fixed at the baseline. Weights w_i ∝ exp(−score_i / 2) over the baseline and all candidates.

Decision (margin Δ = 4 between candidates, a weight ratio of e² ≈ 7.4; Δ₀ = 6 over the baseline, e³ ≈ 20,
because the best of many candidates beats a correct baseline by chance more often than any one does):

* a two-effect candidate counts only if it beats both of its single effects by Δ₀ (else the simpler is
  kept): adding a second effect to one is the same choice as adding the first to the baseline, and the
  best of the pairs that contain the true effect beats it by chance as the best of all candidates beats a
  correct baseline;
* **no cause needed** when no candidate beats the baseline by Δ₀ and the baseline's χ² at its own
  prediction is below the 95 % quantile of χ²(K) (else **none explains the residuals**);
* else the best candidate is the **cause found** when it beats every other counted candidate by Δ and its
  own fit leaves χ² below the 95 % quantile of χ²(K − n_params); it is **ambiguous between A and B** when
  another is within Δ, with the feature that would separate them (the largest difference of their
  predictions at their fits relative to σ; when no feature of the set separates them by 2 σ, the
  candidates' stated signatures say which measurement would); it is **none explains the residuals** when
  its fit leaves residuals.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
from scipy.special import gammaln, log_ndtr, logsumexp
from scipy.stats import chi2 as chi2_dist

MARGIN = 4.0
#: the margin over the baseline is larger: the best of 15 candidates beats a correct baseline by more than 4
#: in about 1 of 8 control sets of the fake-experiment self-test (the look-elsewhere effect), by more than 6
#: in about 1 of 24
MARGIN_BASELINE = 6.0
GRID_1D = 121
GRID_2D = 41


def _grid(lo, hi, k: int) -> np.ndarray:
    n = GRID_1D if k == 1 else GRID_2D
    axes = [np.linspace(a, b, n) for a, b in zip(lo, hi, strict=True)]
    return np.array(list(itertools.product(*axes))) if k else np.zeros((1, 0))


class Problem:
    """Data features, their covariance and censoring, and the emulator: what every candidate is scored on."""

    def __init__(self, f, cov_meas, censored, emulator, u0, noise_factor: float = 1.0,
                 chi2_bound: float | None = None, nu: float | None = None):
        self.f = np.asarray(f, float)
        self.cov_meas = np.asarray(cov_meas, float)
        self.cens = np.asarray(censored, float)
        self.em = emulator
        self.u0 = np.asarray(u0, float)
        self.c = float(noise_factor)
        self.chi2_bound = None if chi2_bound is None else float(chi2_bound)
        if nu is not None and not nu > 0:
            raise ValueError(f"nu (the Student-t likelihood's degrees of freedom) must be > 0, got {nu}")
        self.nu = None if nu is None else float(nu)
        self.K = len(self.f)
        self.plain = self.cens == 0

    def full_u(self, idx, sub: np.ndarray) -> np.ndarray:
        u = np.tile(self.u0, (len(sub), 1))
        if len(idx):
            u[:, idx] = sub
        return u

    def moments(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Mean (G x K) and covariance (G x K x K) of the data's features at parameter points u (G x P)."""
        mu, ve = self.em.predict(u)
        S = np.broadcast_to(self.cov_meas + self.c * self.em.noise_cov, (len(u), self.K, self.K)).copy()
        d = np.arange(self.K)
        S[:, d, d] += ve
        return mu, S

    def loglik(self, mu, S, keep: np.ndarray) -> np.ndarray:
        """ln p(f[keep]) per grid point: a Gaussian over the plain features, log Φ for the censored."""
        g = keep & self.plain
        out = np.zeros(len(mu))
        if g.any():
            r = self.f[g] - mu[:, g]
            Sg = S[:, g][:, :, g]
            L = np.linalg.cholesky(Sg)
            z = np.linalg.solve(L, r[..., None])[..., 0]
            logdet = np.sum(np.log(np.diagonal(L, axis1=1, axis2=2)), 1)
            out += -logdet + self._log_kernel(np.sum(z * z, 1), int(g.sum()))
        for k in np.where(keep & ~self.plain)[0]:
            s = np.sqrt(S[:, k, k])
            out += log_ndtr(self.cens[k] * (mu[:, k] - self.f[k]) / s)  # P(true beyond the bound)
        return out

    def heldout(self, mu, S, k: int) -> np.ndarray:
        """ln p(f_k | f₋ₖ, u) per grid point (the conditional Gaussian, or log Φ for a censored f_k)."""
        rest = self.plain.copy()
        rest[k] = False
        if not self.plain[k]:
            s = np.sqrt(S[:, k, k])
            return log_ndtr(self.cens[k] * (mu[:, k] - self.f[k]) / s)
        q, n_rest = np.zeros(len(mu)), int(rest.sum())
        if rest.any():
            Srr = S[:, rest][:, :, rest]
            Skr = S[:, k, rest]
            rr = self.f[rest] - mu[:, rest]
            w = np.linalg.solve(Srr, Skr[..., None])[..., 0]
            m = mu[:, k] + np.sum(w * rr, 1)
            v = S[:, k, k] - np.sum(w * Skr, 1)
            if self.nu is not None:
                q = np.sum(rr * np.linalg.solve(Srr, rr[..., None])[..., 0], 1)
        else:
            m, v = mu[:, k], S[:, k, k]
        if self.nu is None:
            return -0.5 * (self.f[k] - m) ** 2 / v - 0.5 * np.log(2 * math.pi * v)
        # the conditional of a multivariate t: a t with ν + n_rest dof, scale² v (ν + q)/(ν + n_rest)
        d = self.nu + n_rest
        s2 = v * (self.nu + q) / d
        return (gammaln((d + 1) / 2) - gammaln(d / 2) - 0.5 * np.log(d * math.pi * s2)
                - 0.5 * (d + 1) * np.log1p((self.f[k] - m) ** 2 / (d * s2)))

    def _log_kernel(self, q: np.ndarray, k: int) -> np.ndarray:
        """ln density of k plain features with squared Mahalanobis distance q, less ln|L| (Cholesky factor):
        Gaussian, or with ``nu`` the multivariate t of scale matrix Σ."""
        if self.nu is None:
            return -0.5 * q - 0.5 * k * math.log(2 * math.pi)
        nu = self.nu
        return (gammaln((nu + k) / 2) - gammaln(nu / 2) - 0.5 * k * math.log(nu * math.pi)
                - 0.5 * (nu + k) * np.log1p(q / nu))

    def chi2_at(self, u: np.ndarray) -> tuple[float, np.ndarray]:
        """χ² and per-feature z of the plain features at one point u (z from the diagonal of Σ)."""
        mu, S = self.moments(np.atleast_2d(u))
        g = self.plain
        r = self.f[g] - mu[0, g]
        c2 = float(r @ np.linalg.solve(S[0][np.ix_(g, g)], r))
        z = np.full(self.K, np.nan)
        z[g] = (mu[0, g] - self.f[g]) / np.sqrt(np.diagonal(S[0])[g])
        return c2, z

    def predict_at(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        mu, S = self.moments(np.atleast_2d(u))
        return mu[0], np.sqrt(np.diagonal(S[0]))


def score_candidate(pb: Problem, idx: list[int], lo: np.ndarray, hi: np.ndarray) -> dict:
    """K-fold score, posterior and fit of the candidate that frees the parameters ``idx`` (see module doc)."""
    sub = _grid(lo[idx], hi[idx], len(idx))
    u = pb.full_u(idx, sub)
    mu, S = pb.moments(u)
    every = np.ones(pb.K, bool)
    ll_all = pb.loglik(mu, S, every)
    per = np.zeros(pb.K)
    for k in range(pb.K):
        keep = every.copy()
        keep[k] = False
        lw = pb.loglik(mu, S, keep) if len(idx) else np.zeros(1)
        lw = lw - logsumexp(lw)
        per[k] = float(logsumexp(lw + pb.heldout(mu, S, k)))
    post = np.exp(ll_all - logsumexp(ll_all))
    out = {"score": float(-2 * per.sum()), "heldout_logp": per,
           "log_evidence": float(logsumexp(ll_all) - math.log(len(u)))}
    if len(idx):
        params = []
        for j, i in enumerate(idx):
            vals = sub[:, j]
            order = np.argsort(vals, kind="stable")
            xs, ws = vals[order], post[order]
            cdf = np.cumsum(ws)
            xu = np.unique(xs)
            cu = np.array([cdf[xs <= x][-1] for x in xu])

            def q(p, xu=xu, cu=cu):
                return float(np.interp(p, cu, xu))

            step = (hi[i] - lo[i]) / ((GRID_1D if len(idx) == 1 else GRID_2D) - 1)
            lo95, hi95 = q(0.025), q(0.975)
            params.append({"median_u": q(0.5), "ci68_u": [q(0.16), q(0.84)], "ci95_u": [lo95, hi95],
                           "at_bound": bool(lo95 <= lo[i] + step or hi95 >= hi[i] - step)})
        u_fit = pb.u0.copy()
        u_fit[idx] = [p["median_u"] for p in params]
        u_map = u[int(np.argmax(ll_all))]
        # the fit reported is the posterior median; the consistency test uses the better of median and MAP
        c_med, z_med = pb.chi2_at(u_fit)
        c_map, _ = pb.chi2_at(u_map)
        out.update(params=params, u_fit=u_fit, u_map=u_map, chi2=min(c_med, c_map), z_fit=z_med,
                   near_failed=pb.em.near_failed(u_fit))
    else:
        c, z = pb.chi2_at(pb.u0)
        out.update(params=[], u_fit=pb.u0.copy(), u_map=pb.u0.copy(), chi2=c, z_fit=z, near_failed=False)
    out["chi2_p95"] = (pb.chi2_bound if pb.chi2_bound is not None
                       else float(chi2_dist.ppf(0.95, max(1, int(pb.plain.sum()) - len(idx)))))
    out["consistent"] = bool(out["chi2"] <= out["chi2_p95"])
    return out


def separating_feature(pb: Problem, a: dict, b: dict, names: list[str]) -> tuple[str, float]:
    """The feature where the predictions of two fits differ most relative to the data's σ, and by how much."""
    ma, sa = pb.predict_at(a["u_fit"])
    mb, sb = pb.predict_at(b["u_fit"])
    d = np.abs(ma - mb) / np.sqrt(0.5 * (sa**2 + sb**2))
    k = int(np.argmax(d))
    return names[k], float(d[k])


def decide(results: list[dict], baseline: dict, margin: float = MARGIN,
           margin_baseline: float = MARGIN_BASELINE) -> dict:
    """Apply the decision rules of the module docstring to scored candidates.

    ``results``: dicts with ``name``, ``members`` (names of the single effects it combines; one for a single),
    ``score``, ``consistent``. Returns ``{"status", "name", "tied", "counted", "weights"}``.
    """
    by = {r["name"]: r for r in results}
    counted = []
    for r in results:
        if len(r["members"]) > 1:
            singles = [by[m]["score"] for m in r["members"] if m in by]
            if singles and r["score"] > min(singles) - margin_baseline:
                continue
        counted.append(r)
    allscores = np.array([baseline["score"]] + [r["score"] for r in results])
    lw = -0.5 * allscores
    w = np.exp(lw - logsumexp(lw))
    weights = {"baseline": float(w[0]), **{r["name"]: float(x) for r, x in zip(results, w[1:], strict=True)}}
    counted.sort(key=lambda r: r["score"])
    out = {"weights": weights, "counted": [r["name"] for r in counted], "tied": []}
    if not counted or counted[0]["score"] > baseline["score"] - margin_baseline:
        if baseline["consistent"]:
            return dict(out, status="no cause needed", name=None)
        return dict(out, status="none explains the residuals", name=None)
    best = counted[0]
    tied = [r["name"] for r in counted[1:] if r["score"] < best["score"] + margin]
    if tied:
        return dict(out, status="ambiguous", name=None, tied=[best["name"]] + tied)
    if not best["consistent"]:
        return dict(out, status="none explains the residuals", name=None, tied=[best["name"]])
    return dict(out, status="cause found", name=best["name"])


#: prior probabilities of the three levels of model (the baseline, one effect, two effects), each level's share
#: split equally between its models: a pair is penalised through its prior (10 pairs share what 5 singles do)
MODEL_PRIOR = {"baseline": 1 / 3, "single": 1 / 3, "pair": 1 / 3}


def model_posterior(baseline: dict, results: list[dict], prior: dict | None = None) -> dict[str, float]:
    """Posterior model probabilities from each model's log evidence (``log_evidence``: the likelihood averaged
    over the uniform prior of its parameters on the grid) and the level priors :data:`MODEL_PRIOR`."""
    prior = dict(prior or MODEL_PRIOR)
    if set(prior) != set(MODEL_PRIOR) or not all(v > 0 for v in prior.values()):
        raise ValueError(f"model prior: positive weights for exactly {', '.join(MODEL_PRIOR)}, got {prior}")
    total = sum(prior.values())
    prior = {k: v / total for k, v in prior.items()}
    n_single = sum(len(r["members"]) == 1 for r in results) or 1
    n_pair = sum(len(r["members"]) > 1 for r in results) or 1
    names = ["baseline"] + [r["name"] for r in results]
    lp = [math.log(prior["baseline"]) + baseline["log_evidence"]]
    for r in results:
        lvl = prior["single"] / n_single if len(r["members"]) == 1 else prior["pair"] / n_pair
        lp.append(math.log(lvl) + r["log_evidence"])
    lp = np.array(lp)
    w = np.exp(lp - logsumexp(lp))
    return {n: float(x) for n, x in zip(names, w, strict=True)}


#: the evidence decision (:func:`decide_by_evidence`): the share of the posterior beyond the baseline that the
#: models named must hold together, and how many models an answer may list before it names nothing
CREDIBLE_SHARE = 0.8
MAX_TIED = 3


def decide_by_evidence(results: list[dict], baseline: dict, posterior: dict[str, float], baseline_floor: float,
                       share: float = CREDIBLE_SHARE, max_tied: int = MAX_TIED) -> dict:
    """Model choice by posterior model probabilities (:func:`model_posterior`) instead of score margins.

    * **no cause needed** when the baseline's posterior is at least ``baseline_floor`` (measured on baseline
      realisations: the smallest they gave) and its χ² is within the bound, else **none explains the residuals**;
    * else the smallest set of candidates (singles and pairs, most probable first) that holds ``share`` of the
      posterior beyond the baseline: one candidate is the **cause found** (**none explains the residuals** when
      its fit leaves χ² above the bound); two to ``max_tied`` are **ambiguous** between them; more, and the
      data single out no cause: **none explains the residuals**.

    A pair is penalised by its prior (:data:`MODEL_PRIOR`: ten pairs share what five singles do) and by the
    Occam factor of its second parameter in the evidence, not by a margin.
    Returns ``{"status", "name", "tied", "counted", "weights", "credible"}``.
    """
    by = {r["name"]: r for r in results}
    out = {"weights": dict(posterior), "counted": [r["name"] for r in results], "tied": [], "credible": []}
    if posterior["baseline"] >= baseline_floor or not results:
        return dict(out, status="no cause needed" if baseline["consistent"] else "none explains the residuals",
                    name=None)
    rest = max(1.0 - posterior["baseline"], 1e-300)
    ranked = sorted((r["name"] for r in results), key=lambda n: -posterior[n])
    held, credible = 0.0, []
    for name in ranked:
        credible.append(name)
        held += posterior[name] / rest
        if held >= share:
            break
    out["credible"] = credible
    if len(credible) == 1:
        if not by[credible[0]]["consistent"]:
            return dict(out, status="none explains the residuals", name=None, tied=credible)
        return dict(out, status="cause found", name=credible[0])
    if len(credible) <= max_tied:
        return dict(out, status="ambiguous", name=None, tied=credible)
    return dict(out, status="none explains the residuals", name=None, tied=[])
