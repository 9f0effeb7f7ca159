"""Beverloo's law for a slot outlet, fitted to sweep results.

Slot of length L and width b (Beverloo et al. 1961; slot form as in Nedderman, *Statics and
Kinematics of Granular Materials*, 1992, §10)::

    W = C ρ_b √g (L − k d)(b − k d)^{3/2}

C (discharge coefficient) and k (empty-annulus factor, typically 1.3–2.9) are fitted by
least squares over the flowing widths; uncertainties from the covariance of the fit,
weighted by the runs' standard errors when given.
"""

import math

import numpy as np


def slot_flow(b, L, d, rho_b, C, k, g=9.81):
    """Mass flow [kg/s] of a slot b × L [m] for particles of diameter d [m]."""
    b = np.asarray(b, float)
    return C * rho_b * math.sqrt(g) * np.clip(L - k * d, 0, None) * np.clip(b - k * d, 0, None) ** 1.5


def fit_slot(widths, flows, L, d, rho_b, errors=None, g=9.81) -> dict:
    """Fit C and k to (width [m], mass flow [kg/s]) points; needs three or more flowing widths.

    Returns {"ok", "C", "C_err", "k", "k_err", "residuals", "reason"}.
    """
    b = np.asarray(widths, float)
    w = np.asarray(flows, float)
    keep = np.isfinite(w) & (w > 0)
    if keep.sum() < 3:
        return {"ok": False, "reason": f"Beverloo fit needs >= 3 flowing widths, got {int(keep.sum())}"}
    b, w = b[keep], w[keep]
    sig = np.asarray(errors, float)[keep] if errors is not None else np.full(len(w), np.nan)
    sig = np.where(np.isfinite(sig) & (sig > 0), sig, max(1e-12, 0.05 * float(np.mean(w))))
    # grid over k (the model is linear in C for fixed k), then refine
    best = None
    for k in np.linspace(0.0, min(4.0, 0.999 * b.min() / d), 801):
        f = slot_flow(b, L, d, rho_b, 1.0, k, g)
        if np.any(f <= 0):
            continue
        wt = 1 / sig**2
        c = np.sum(wt * f * w) / np.sum(wt * f * f)
        chi2 = np.sum(wt * (w - c * f) ** 2)
        if best is None or chi2 < best[0]:
            best = (chi2, c, k)
    if best is None:
        return {"ok": False, "reason": "no k keeps every fitted width above k d"}
    chi2, c, k = best
    # covariance from the Jacobian at the optimum
    eps = 1e-6

    def model(cc, kk):
        return slot_flow(b, L, d, rho_b, cc, kk, g)

    jac = np.column_stack([(model(c * (1 + eps), k) - model(c, k)) / (c * eps),
                           (model(c, k + eps) - model(c, k - eps)) / (2 * eps)]) / sig[:, None]
    dof = max(1, len(w) - 2)
    scale = chi2 / dof if len(w) > 2 else 1.0
    try:
        cov = np.linalg.inv(jac.T @ jac) * max(scale, 1e-300)
        c_err, k_err = float(np.sqrt(cov[0, 0])), float(np.sqrt(cov[1, 1]))
    except np.linalg.LinAlgError:
        c_err = k_err = float("nan")
    return {"ok": True, "C": float(c), "C_err": c_err, "k": float(k), "k_err": k_err,
            "residuals_kg_s": (w - model(c, k)).tolist(), "chi2": float(chi2), "dof": dof}
