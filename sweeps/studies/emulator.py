"""Emulator: one quadratic response surface per feature over the design, with a noise term.

Model, per feature f and design node k (parameters u_k scaled to x ∈ [−1, 1] by their ranges)::

    f_k = b(x_k)ᵀ β + ε_k,   ε_k ~ N(0, σ_f²) independent (each node is its own fill seed)

with b(x) = [1, x_j, x_j²] over the parameters that can act on the feature's experiment (an
additive quadratic; a sphere on a steel bar sees μr and cohesion, not glass friction) and the cross
terms x_i x_j added only when the design has at least twice as many working nodes as a full quadratic
has coefficients, and the squares dropped (a plane) when fewer than 4 residual degrees of freedom would be
left. β by least squares; the prediction at x has mean b(x)ᵀβ and variance
σ_f² b(x)ᵀ(BᵀB)⁻¹b(x) (the emulator's own uncertainty, which shrinks with the number of nodes), and a
NEW realisation at x scatters by σ_f² on top of that.

Noise term σ_f²: the larger of (i) the replicates' sample variance at the baseline (pure realisation
scatter, R − 1 degrees of freedom) and (ii) the fit's residual mean square (realisation scatter plus lack of
fit, N − p degrees of freedom); both already contain each run's within-run noise. (iii) The median squared
within-run error the runs report (batch means of a short window: a noisy estimate) joins the maximum only
when the fit has fewer than 3 residual degrees of freedom.
For a deterministic feature (one sphere on a bar) all three are ~0; a floor of 1e-6 of the feature's
spread keeps the algebra regular.

Why a quadratic and not a Gaussian process: with 15–25 single-seed nodes whose realisation noise is of the
order of the effects, a GP's length scales and nugget are poorly determined, while the responses over the
physical ranges (log flow, log velocity ratios, packing, 1/t²) are smooth and monotone or single-bowed; the
quadratic's predictive variance is then exact under its assumptions and cheap. Lack of fit shows in (ii).

Features of one run share its realisation: their noise covariance is the correlation of the surfaces'
residuals over the nodes, within each run, shrunk towards the identity by K/n (:meth:`Emulator._noise_covariance`);
features of different runs are independent.

Failed nodes (a run raised) and jammed discharges (no flow: NaN features) are left out of the fit of the
features they lack and kept in :attr:`Emulator.failed_u`, so a fit landing among them can be flagged.
"""

from __future__ import annotations

import itertools
import math

import numpy as np


def basis(x: np.ndarray, cross: bool, square: bool = True) -> np.ndarray:
    """Rows b(x) for points x (n x d): 1, x_j, then x_j² (``square``) and x_i x_j (``cross``)."""
    x = np.atleast_2d(x)
    cols = [np.ones(len(x))] + [x[:, j] for j in range(x.shape[1])]
    if square:
        cols += [x[:, j] ** 2 for j in range(x.shape[1])]
    if cross:
        cols += [x[:, i] * x[:, j] for i, j in itertools.combinations(range(x.shape[1]), 2)]
    return np.stack(cols, 1)


class FeatureSurface:
    """The quadratic surface of one feature (see the module docstring)."""

    def __init__(self, x: np.ndarray, y: np.ndarray, replicate: np.ndarray, err2: np.ndarray | None = None,
                 active: np.ndarray | None = None):
        self.active = np.ones(x.shape[1], bool) if active is None else np.asarray(active, bool)
        x = x[:, self.active]
        ok = np.isfinite(y)
        self.n = int(ok.sum())
        d = x.shape[1]
        p_full = 1 + 2 * d + d * (d - 1) // 2
        self.cross = self.n >= 2 * p_full
        self.square = self.n >= 2 * d + 1 + 4  # at least 4 residual degrees of freedom, else a plane
        B = basis(x[ok], self.cross, self.square)
        self.p = B.shape[1]
        if self.n < self.p + 1:
            raise ValueError(f"{self.n} working design nodes for a {self.p}-term surface: too few")
        self.beta, *_ = np.linalg.lstsq(B, y[ok], rcond=None)
        res = y[ok] - B @ self.beta
        self.resid_ms = float(res @ res / (self.n - self.p))
        reps = y[ok & replicate]
        self.rep_var = float(np.var(reps, ddof=1)) if len(reps) > 1 else 0.0
        e2 = err2[ok] if err2 is not None else np.zeros(1)
        # the median: a nearly stopped run's batch error, relative to its tiny velocities, is huge
        self.run_var = float(np.nanmedian(e2)) if np.any(np.isfinite(e2)) else 0.0
        floor = (1e-6 * (np.ptp(y[ok]) + abs(float(np.mean(y[ok]))) + 1e-30)) ** 2
        # the replicates and the residuals see the whole realisation scatter, within-run noise included; the
        # runs' batch-mean errors (from a handful of batches) only stand in when those have too few dof
        few = self.n - self.p < 3
        self.noise_var = max(self.resid_ms, self.rep_var, self.run_var if few else 0.0, floor)
        self.ginv = np.linalg.pinv(B.T @ B)
        self.replicates = int(len(reps))

    def predict(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Mean and the emulator's variance (of the mean response, not of a new realisation) at points x."""
        B = basis(np.atleast_2d(x)[:, self.active], self.cross, self.square)
        return B @ self.beta, self.noise_var * np.einsum("ij,jk,ik->i", B, self.ginv, B)

    def summary(self) -> dict:
        return {"nodes": self.n, "terms": self.p, "square_terms": self.square, "cross_terms": self.cross,
                "noise_sd": math.sqrt(self.noise_var), "replicate_sd": math.sqrt(self.rep_var),
                "residual_sd": math.sqrt(self.resid_ms), "run_sd": math.sqrt(self.run_var),
                "replicates": self.replicates}


class Emulator:
    """Surfaces of all features over the design's parameters (u in the parameters' search scale)."""

    def __init__(self, params, lo, hi, u: np.ndarray, F: np.ndarray, replicate: np.ndarray,
                 err2: np.ndarray | None = None, failed: np.ndarray | None = None,
                 active: np.ndarray | None = None, groups: list[str] | None = None):
        self.params = tuple(params)
        self.lo, self.hi = np.asarray(lo, float), np.asarray(hi, float)
        x = self.scale(u)
        self.surfaces = [FeatureSurface(x, F[:, i], replicate, None if err2 is None else err2[:, i],
                                        None if active is None else active[i])
                         for i in range(F.shape[1])]
        self.noise_cov = self._noise_covariance(x, F, groups)
        self.failed_u = u[failed] if failed is not None and np.any(failed) else np.zeros((0, len(self.params)))
        self.working_u = u[~failed] if failed is not None else u

    def _noise_covariance(self, x: np.ndarray, F: np.ndarray, groups: list[str] | None) -> np.ndarray:
        """Realisation covariance of the features of one run: the correlation of the surfaces' residuals
        over the nodes where all are known, within each run (``groups``: features of one experiment run
        share its realisation; different runs are independent), shrunk towards the identity by K/n (a
        correlation from a handful of nodes is noisy), scaled by each feature's noise variance."""
        K = F.shape[1]
        sd = np.sqrt([s.noise_var for s in self.surfaces])
        corr = np.eye(K)
        groups = groups or ["all"] * K
        for g in dict.fromkeys(groups):
            idx = [k for k in range(K) if groups[k] == g]
            if len(idx) < 2:
                continue
            ok = np.all(np.isfinite(F[:, idx]), 1)
            n = int(ok.sum())
            if n < len(idx) + 2:
                continue
            R = np.stack([F[ok, k] - self.surfaces[k].predict(x[ok])[0] for k in idx], 1)
            c = np.corrcoef(R, rowvar=False)
            if not np.all(np.isfinite(c)):
                continue
            lam = min(1.0, max(0.2, len(idx) / n))
            corr[np.ix_(idx, idx)] = (1 - lam) * c + lam * np.eye(len(idx))
        return corr * np.outer(sd, sd)

    def scale(self, u: np.ndarray) -> np.ndarray:
        half = np.where(self.hi > self.lo, 0.5 * (self.hi - self.lo), 1.0)
        return (np.atleast_2d(u) - 0.5 * (self.hi + self.lo)) / half

    @property
    def noise_var(self) -> np.ndarray:
        return np.array([s.noise_var for s in self.surfaces])

    def predict(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(mean, emulator variance), each points x features."""
        x = self.scale(u)
        out = [s.predict(x) for s in self.surfaces]
        return np.stack([o[0] for o in out], 1), np.stack([o[1] for o in out], 1)

    def near_failed(self, u: np.ndarray) -> bool:
        """Whether u is nearer (in scaled units) to a failed / jammed node than to any working node."""
        if not len(self.failed_u):
            return False
        x = self.scale(u)[0]
        df = np.min(np.linalg.norm(self.scale(self.failed_u) - x, axis=1))
        dw = np.min(np.linalg.norm(self.scale(self.working_u) - x, axis=1)) if len(self.working_u) else math.inf
        return bool(df < dw)
