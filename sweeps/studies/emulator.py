"""Emulator: one quadratic response surface per feature over the design, with a noise term.

Model, per feature f and design node k (parameters u_k scaled to x ∈ [−1, 1] by their ranges)::

    f_k = b(x_k)ᵀ β + ε_k,   ε_k ~ N(0, σ_f²) independent (each node is its own fill seed)

with b(x) = [1, x_j, x_j²] over the parameters that can act on the feature's experiment (an
additive quadratic; a sphere on a steel bar sees μr and cohesion, not glass friction) and the cross
terms x_i x_j added only when the design has at least twice as many distinct working points as a full
quadratic has coefficients (replicates of one point fix its mean, not the shape), and the squares dropped (a
plane) when fewer than 4 residual degrees of freedom would be left. β by least squares; the
prediction at x has mean b(x)ᵀβ and variance
MS_res b(x)ᵀ(BᵀB)⁻¹b(x) + σ²_misfit (the emulator's own uncertainty: its coefficients', which shrinks with
the number of nodes, and its lack of fit), and a NEW realisation at x scatters by σ_f² on top of that.

Noise terms: the realisation scatter of one run and the emulator's misfit are kept apart. The residuals
of the fit are split into the replicates' pure error (R − 1 dof) and the lack of fit (the rest), and an F
test decides (:meth:`FeatureSurface._split`): when the lack of fit is not significant at 5 %, all residuals
are realisation scatter and pooled (σ_f² = the residual mean square); when it is, σ_f² is the replicates'
variance and the misfit's variance (MS_lof − MS_pe) is the emulator's own: it joins the prediction's
variance, never the data's scatter; it is 0 at the replicated baseline (the replicates pin the fit there) and
grows as 1 − exp(−d²/(2ℓ²)) with the scaled distance d from it (ℓ = a quarter of a range,
:data:`MISFIT_LENGTH`). A deterministic feature (one sphere on a bar) has no scatter (a floor
of 1e-6 of the feature's spread keeps the algebra regular), only misfit. (iii) The median squared
within-run error the runs report (batch means of a short window: a noisy estimate) stands in when the fit
has fewer than 3 residual degrees of freedom.

Why a quadratic and not a Gaussian process: with 15–25 single-seed nodes whose realisation noise is of the
order of the effects, a GP's length scales and nugget are poorly determined, while the responses over the
physical ranges (log flow, log velocity ratios, packing, 1/t²) are smooth and monotone or single-bowed; the
quadratic's predictive variance is then exact under its assumptions and cheap. Lack of fit shows in (ii).

Features of one run share its realisation: their noise covariance is a correlation within each run times
each feature's σ_f; from the baseline replicates shrunk by Ledoit–Wolf when there are at least twice as many
as the run has features, else from the surfaces' residuals over the nodes shrunk towards the identity by K/n
(:meth:`Emulator._noise_covariance`); features of different runs are independent.

Failed nodes (a run raised) and jammed discharges (no flow: NaN features) are left out of the fit of the
features they lack and kept in :attr:`Emulator.failed_u`, so a fit landing among them can be flagged.
"""

from __future__ import annotations

import itertools
import math

import numpy as np

#: the scaled distance (a parameter's range is 2) over which the emulator's misfit grows from 0 at the replicated
#: baseline to its full variance: a quarter of a range
MISFIT_LENGTH = 0.5


def basis(x: np.ndarray, cross: bool, square: bool = True) -> np.ndarray:
    """Rows b(x) for points x (n x d): 1, x_j, then x_j² (``square``) and x_i x_j (``cross``)."""
    x = np.atleast_2d(x)
    cols = [np.ones(len(x))] + [x[:, j] for j in range(x.shape[1])]
    if square:
        cols += [x[:, j] ** 2 for j in range(x.shape[1])]
    if cross:
        cols += [x[:, i] * x[:, j] for i, j in itertools.combinations(range(x.shape[1]), 2)]
    return np.stack(cols, 1)


def ledoit_wolf_correlation(X: np.ndarray) -> tuple[np.ndarray, float]:
    """The correlation of the rows of X (samples x variables), shrunk towards the identity by the Ledoit–Wolf
    intensity (Ledoit & Wolf 2004, J. Multivariate Anal. 88:365, "A well-conditioned estimator for
    large-dimensional covariance matrices"), computed on the standardised deviations.

    With Z the standardised deviations (n x p) and S = ZᵀZ/n: m = tr S / p, d² = ‖S − m I‖²_F / p,
    b̄² = Σ_k ‖z_k z_kᵀ − S‖²_F / (n² p), b² = min(b̄², d²); S* = (b²/d²) m I + (1 − b²/d²) S, rescaled to unit
    diagonal. Returns (correlation, the intensity b²/d²)."""
    Z = X - X.mean(0)
    sd = Z.std(0)
    Z = Z / np.where(sd > 0, sd, 1.0)
    n, p = Z.shape
    S = Z.T @ Z / n
    m = np.trace(S) / p
    d2 = float(np.sum((S - m * np.eye(p)) ** 2) / p)
    b2 = float(sum(np.sum((np.outer(z, z) - S) ** 2) for z in Z) / (n * n * p))
    lam = 1.0 if d2 <= 0 else min(b2, d2) / d2
    C = lam * m * np.eye(p) + (1 - lam) * S
    dg = np.sqrt(np.diag(C))
    return C / np.outer(dg, dg), float(lam)


class FeatureSurface:
    """The quadratic surface of one feature (see the module docstring)."""

    kind = "quadratic"

    def __init__(self, x: np.ndarray, y: np.ndarray, replicate: np.ndarray, err2: np.ndarray | None = None,
                 active: np.ndarray | None = None):
        self.active = np.ones(x.shape[1], bool) if active is None else np.asarray(active, bool)
        x = x[:, self.active]
        ok = np.isfinite(y)
        self.n = int(ok.sum())
        d = x.shape[1]
        p_full = 1 + 2 * d + d * (d - 1) // 2
        # cross terms are counted against distinct points: replicates of one point fix its mean and the
        # scatter, not the shape
        self.points = len(np.unique(np.round(x[ok], 12), axis=0)) if self.n else 0
        self.cross = self.points >= 2 * p_full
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
        self.real_var, self.lof_var, self.lof_p = self._split(res, len(reps), floor)
        # the runs' batch-mean errors (from a handful of batches) only stand in when the fit has too few dof
        if self.n - self.p < 3:
            self.real_var = max(self.real_var, self.run_var)
        self.noise_var = self.real_var
        self.x0 = x[ok & replicate][0] if np.any(ok & replicate) else None
        self.ginv = np.linalg.pinv(B.T @ B)
        self.replicates = int(len(reps))

    def _split(self, res: np.ndarray, n_rep: int, floor: float) -> tuple[float, float, float]:
        """(realisation variance, lack-of-fit variance, p of the lack-of-fit test) from the pure error of the
        replicates and the residuals (Draper & Smith, Applied Regression Analysis, 3rd ed., sec. 2.1).

        SS_res = SS_pe + SS_lof with SS_pe = (R − 1) s²_rep; F = MS_lof / MS_pe on (N − p − R + 1, R − 1) dof.
        Not significant at 5 %: the residuals are realisation scatter too, and all of it is pooled (MS_res);
        significant: the realisation variance is the pure error's and the misfit's variance MS_lof − MS_pe is the
        emulator's own, added to its predictive variance and never to the data's scatter."""
        from scipy.stats import f as f_dist

        ss_res = float(res @ res)
        df_pe = n_rep - 1
        df_lof = self.n - self.p - df_pe
        ms_pe = self.rep_var
        if df_pe < 1 or df_lof < 1:
            return max(self.resid_ms, ms_pe, floor), 0.0, math.nan
        ss_lof = max(ss_res - df_pe * ms_pe, 0.0)
        ms_lof = ss_lof / df_lof
        if ms_pe <= floor:  # a deterministic feature (one sphere on a bar): no scatter, only misfit
            return floor, max(ms_lof - floor, 0.0), 0.0
        p = float(f_dist.sf(ms_lof / ms_pe, df_lof, df_pe))
        if p >= 0.05:
            return max(self.resid_ms, floor), 0.0, p
        return max(ms_pe, floor), max(ms_lof - ms_pe, 0.0), p

    def predict(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Mean and the emulator's variance (of the mean response, not of a new realisation) at points x."""
        xa = np.atleast_2d(x)[:, self.active]
        B = basis(xa, self.cross, self.square)
        h = np.einsum("ij,jk,ik->i", B, self.ginv, B)
        return B @ self.beta, max(self.resid_ms, self.real_var) * h + self.lof_var * self.taper(xa)

    def taper(self, xa: np.ndarray) -> np.ndarray:
        """The share of the misfit's variance at points xa (active, scaled): 0 at the replicated baseline, where
        the replicates pin the fit, 1 − exp(−d²/(2ℓ²)) at a scaled distance d from it (ℓ = :data:`MISFIT_LENGTH`)."""
        if self.x0 is None:
            return np.ones(len(xa))
        d2 = np.sum((xa - self.x0) ** 2, 1)
        return 1.0 - np.exp(-0.5 * d2 / MISFIT_LENGTH**2)

    def summary(self) -> dict:
        return {"surface": self.kind, "nodes": self.n, "terms": self.p, "square_terms": self.square,
                "cross_terms": self.cross,
                "noise_sd": math.sqrt(self.noise_var), "replicate_sd": math.sqrt(self.rep_var),
                "residual_sd": math.sqrt(self.resid_ms), "run_sd": math.sqrt(self.run_var),
                "misfit_sd": math.sqrt(self.lof_var), "misfit_p": self.lof_p,
                "replicates": self.replicates}


#: the surfaces an emulator can fit per feature, by name
SURFACES = ("quadratic", "gp")


def surface_class(name: str):
    """The surface class of a name of :data:`SURFACES` (the process' lives in :mod:`sweeps.studies.gp_surface`)."""
    if name == "gp":
        from sweeps.studies.gp_surface import GPSurface

        return GPSurface
    return FeatureSurface


class Emulator:
    """Surfaces of all features over the design's parameters (u in the parameters' search scale): the quadratic of
    this module or (``surface="gp"``) a Gaussian process (:mod:`sweeps.studies.gp_surface`)."""

    def __init__(self, params, lo, hi, u: np.ndarray, F: np.ndarray, replicate: np.ndarray,
                 err2: np.ndarray | None = None, failed: np.ndarray | None = None,
                 active: np.ndarray | None = None, groups: list[str] | None = None, surface: str = "quadratic"):
        if surface not in SURFACES:
            raise ValueError(f"surface must be one of {', '.join(SURFACES)}, got {surface!r}")
        self.params = tuple(params)
        self.surface = surface
        self.lo, self.hi = np.asarray(lo, float), np.asarray(hi, float)
        x = self.scale(u)
        cls = surface_class(surface)
        self.surfaces = [cls(x, F[:, i], replicate, None if err2 is None else err2[:, i],
                             None if active is None else active[i])
                         for i in range(F.shape[1])]
        self.noise_cov = self._noise_covariance(x, F, groups, np.asarray(replicate, bool))
        self.failed_u = u[failed] if failed is not None and np.any(failed) else np.zeros((0, len(self.params)))
        self.working_u = u[~failed] if failed is not None else u

    def _noise_covariance(self, x: np.ndarray, F: np.ndarray, groups: list[str] | None,
                          replicate: np.ndarray) -> np.ndarray:
        """Realisation covariance of the features of one run, each feature's realisation sd times a correlation
        within each run (``groups``: features of one experiment run share its realisation; different runs are
        independent). The correlation: from the baseline replicates' deviations from their mean, shrunk by
        Ledoit–Wolf (:func:`ledoit_wolf`), when there are at least twice as many replicates as the group has
        features; else from the surfaces' residuals over the nodes, shrunk towards the identity by K/n."""
        K = F.shape[1]
        sd = np.sqrt([s.noise_var for s in self.surfaces])
        corr = np.eye(K)
        self.shrinkage: dict[str, float] = {}
        groups = groups or ["all"] * K
        for g in dict.fromkeys(groups):
            idx = [k for k in range(K) if groups[k] == g and self.surfaces[k].rep_var > 0]
            if len(idx) < 2:
                continue
            reps = replicate & np.all(np.isfinite(F[:, idx]), 1)
            if reps.sum() >= 2 * len(idx):
                c, lam = ledoit_wolf_correlation(F[reps][:, idx])
                corr[np.ix_(idx, idx)] = c
                self.shrinkage[g] = lam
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
            self.shrinkage[g] = lam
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
