"""A Gaussian-process surface of one feature over the design, with a learned nugget (the realisation scatter).

Model, per feature f and design node k (parameters scaled to x ∈ [−1, 1] by their ranges, only those that can act
on the feature's experiment)::

    f_k = b(x_k)ᵀ β + g(x_k) + ε_k,   g ~ GP(0, s² exp(−½ Σ_j (x_j − x'_j)² / ℓ_j²)),   ε_k ~ N(0, σ²)

b(x) = [1, x_j] (a plane: the trend; β by least squares), g a squared-exponential process with one length
per parameter (ARD) for what the plane misses (curvature, interactions), and ε the realisation scatter of
one run, the nugget (Rasmussen & Williams 2006, *Gaussian Processes for Machine Learning*, sec. 2.2 and 5.4).
s², ℓ_j and σ² maximise the marginal likelihood of the plane's residuals (scikit-learn's
``GaussianProcessRegressor`` with a ``WhiteKernel``; L-BFGS-B from the initial guess and two seeded restarts, so
a fit is reproducible). The baseline replicates enter as nodes: they pin σ² and the mean at the baseline.

Prediction at x: mean b(x)ᵀβ + E[g(x)], and the emulator's own variance (of the mean response, not of a
new realisation) Var[g(x)] + σ² b(x)ᵀ(BᵀB)⁻¹b(x) (the process' and the plane's coefficients'): it grows away
from the nodes, so a fit where the design is thin is wide, not wrong. A new realisation at x scatters by σ²
on top of that (:attr:`noise_var`).

Why beside the quadratic (:class:`sweeps.studies.emulator.FeatureSurface`): the quadratic's additive form
cannot follow a response that bends with two parameters at once, and its errors along one candidate's axis
then come from the nodes far off that axis; the process follows the nodes near the point it predicts.
"""

from __future__ import annotations

import math
import warnings

import numpy as np

#: bounds of the scaled length scales (a range is 2 long) and of the nugget and amplitude (in units of the
#: residuals' variance)
LENGTH_BOUNDS = (0.1, 20.0)
NUGGET_BOUNDS = (1e-10, 10.0)
AMPLITUDE_BOUNDS = (1e-3, 1e3)
RESTARTS = 2


class GPSurface:
    """The Gaussian-process surface of one feature (see the module docstring); the interface of the quadratic's."""

    kind = "gp"

    def __init__(self, x: np.ndarray, y: np.ndarray, replicate: np.ndarray, err2: np.ndarray | None = None,
                 active: np.ndarray | None = None):
        from sklearn.exceptions import ConvergenceWarning
        from sklearn.gaussian_process import GaussianProcessRegressor
        from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel

        self.active = np.ones(x.shape[1], bool) if active is None else np.asarray(active, bool)
        xa = x[:, self.active]
        ok = np.isfinite(y)
        self.n = int(ok.sum())
        d = xa.shape[1]
        X, Y = xa[ok], y[ok]
        B = self._plane(X)
        self.p = B.shape[1]
        if self.n < self.p + 2:
            raise ValueError(f"{self.n} working design nodes for a plane of {self.p} terms and a process: too few")
        self.beta, *_ = np.linalg.lstsq(B, Y, rcond=None)
        r = Y - B @ self.beta
        self.resid_ms = float(r @ r / (self.n - self.p))
        self.unit = math.sqrt(self.resid_ms) or 1.0
        reps = y[ok & replicate]
        self.rep_var = float(np.var(reps, ddof=1)) if len(reps) > 1 else 0.0
        self.replicates = int(len(reps))
        self.run_var = float(np.nanmedian(err2[ok])) if err2 is not None and np.any(np.isfinite(err2[ok])) else 0.0
        floor = (1e-6 * (np.ptp(Y) + abs(float(np.mean(Y))) + 1e-30)) ** 2
        kernel = (ConstantKernel(1.0, AMPLITUDE_BOUNDS) * RBF(np.ones(max(d, 1)), LENGTH_BOUNDS)
                  + WhiteKernel(0.1, NUGGET_BOUNDS))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            self.gp = GaussianProcessRegressor(kernel, n_restarts_optimizer=RESTARTS, random_state=0)
            self.gp.fit(X if d else np.zeros((self.n, 1)), r / self.unit)
        k = self.gp.kernel_
        self.lengths = np.atleast_1d(k.k1.k2.length_scale).astype(float)
        self.amplitude_var = float(k.k1.k1.constant_value) * self.unit**2
        self.real_var = max(float(k.k2.noise_level) * self.unit**2, floor)
        self.noise_var = self.real_var
        self.ginv = np.linalg.pinv(B.T @ B)

    @staticmethod
    def _plane(xa: np.ndarray) -> np.ndarray:
        return np.hstack([np.ones((len(xa), 1)), xa])

    def predict(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Mean and the emulator's variance (of the mean response, not of a new realisation) at points x."""
        xa = np.atleast_2d(x)[:, self.active]
        mean, var = np.full(len(xa), np.nan), np.full(len(xa), np.nan)
        ok = np.all(np.isfinite(xa), 1)  # a fit that failed (NaN parameters) predicts NaN, as the quadratic does
        if ok.any():
            B = self._plane(xa[ok])
            m, sd = self.gp.predict(xa[ok] if xa.shape[1] else np.zeros((int(ok.sum()), 1)), return_std=True)
            latent = np.maximum((sd * self.unit) ** 2 - self.real_var, 0.0)  # sklearn's sd includes the nugget
            h = np.einsum("ij,jk,ik->i", B, self.ginv, B)
            mean[ok], var[ok] = B @ self.beta + m * self.unit, latent + self.real_var * h
        return mean, var

    def summary(self) -> dict:
        return {"surface": self.kind, "nodes": self.n, "terms": self.p, "noise_sd": math.sqrt(self.noise_var),
                "replicate_sd": math.sqrt(self.rep_var), "residual_sd": math.sqrt(self.resid_ms),
                "run_sd": math.sqrt(self.run_var), "process_sd": math.sqrt(self.amplitude_var),
                "length_scales": [float(v) for v in self.lengths], "replicates": self.replicates}
