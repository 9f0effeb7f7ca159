"""Beverloo's law for a slot outlet, fitted to sweep results.

Slot of length L and width b (Beverloo et al. 1961; slot form as in Nedderman, *Statics and
Kinematics of Granular Materials*, 1992, §10)::

    W = C ρ_b √g (L − k d)(b − k d)^{3/2}

C (discharge coefficient) and k (empty-annulus factor, typically 1.3–2.9) are fitted by weighted
least squares over the flowing widths (``scipy.optimize.curve_fit``, bounded so that every fitted
width stays above k d), weighted by the runs' standard errors when given; the uncertainties are
the square roots of the fit's covariance, scaled by χ²/dof.
"""

import math

import numpy as np

#: largest empty-annulus factor searched (above the 1.3–2.9 of the literature)
K_MAX = 4.0


def slot_flow(b, L, d, rho_b, C, k, g=9.81):
    """Mass flow [kg/s] of a slot b × L [m] for particles of diameter d [m]."""
    b = np.asarray(b, float)
    return C * rho_b * math.sqrt(g) * np.clip(L - k * d, 0, None) * np.clip(b - k * d, 0, None) ** 1.5


def fit_slot(widths, flows, L, d, rho_b, errors=None, g=9.81) -> dict:
    """Fit C and k to (width [m], mass flow [kg/s]) points; needs three or more flowing widths.

    Returns {"ok", "C", "C_err", "k", "k_err", "residuals_kg_s", "chi2", "dof", "cov" (of (C, k)),
    "slot_length_m", "diameter_m", "bulk_density_kg_m3", "g_m_s2"}, or {"ok": False, "reason"} when there
    are too few flowing widths.
    """
    from scipy.optimize import curve_fit

    b = np.asarray(widths, float)
    w = np.asarray(flows, float)
    keep = np.isfinite(w) & (w > 0)
    if keep.sum() < 3:
        return {"ok": False, "reason": f"Beverloo fit needs >= 3 flowing widths, got {int(keep.sum())}"}
    b, w = b[keep], w[keep]
    sig = np.asarray(errors, float)[keep] if errors is not None else np.full(len(w), np.nan)
    sig = np.where(np.isfinite(sig) & (sig > 0), sig, max(1e-12, 0.05 * float(np.mean(w))))
    k_hi = min(K_MAX, 0.999 * b.min() / d)

    def model(bb, c, k):
        return slot_flow(bb, L, d, rho_b, c, k, g)

    # start from the middle of the k range, with the C that fits best there (the law is linear in C)
    k0 = 0.5 * k_hi
    f0 = model(b, 1.0, k0)
    c0 = float(np.sum(f0 * w / sig**2) / np.sum(f0 * f0 / sig**2))
    (c, k), cov = curve_fit(model, b, w, p0=(c0, k0), sigma=sig, absolute_sigma=False,
                            bounds=([0.0, 0.0], [np.inf, k_hi]))
    residuals = w - model(b, c, k)
    with np.errstate(invalid="ignore"):
        c_err, k_err = (float(v) for v in np.sqrt(np.diag(cov)))
    # the law's constants and the covariance go with the fit, so a plot can draw the curve and its band
    return {"ok": True, "C": float(c), "C_err": c_err, "k": float(k), "k_err": k_err,
            "residuals_kg_s": residuals.tolist(), "chi2": float(np.sum((residuals / sig) ** 2)),
            "dof": len(w) - 2, "cov": np.asarray(cov, float).tolist(), "slot_length_m": float(L),
            "diameter_m": float(d), "bulk_density_kg_m3": float(rho_b), "g_m_s2": float(g)}


def slot_flow_band(fit: dict, b) -> tuple[np.ndarray, np.ndarray | None]:
    """The fitted law W(b) [kg/s] at widths ``b`` [m] and its standard deviation from the covariance of
    (C, k), linearised (None when the covariance is not finite); ``fit`` as :func:`fit_slot` returns it.

    With s = b − k d: ∂W/∂C = W / C and ∂W/∂k = −C ρ_b √g d [s^{3/2} + 3/2 (L − k d) s^{1/2}];
    var W = J Σ Jᵀ, J = (∂W/∂C, ∂W/∂k).
    """
    b = np.asarray(b, float)
    c, k = fit["C"], fit["k"]
    L, d, rho, g = fit["slot_length_m"], fit["diameter_m"], fit["bulk_density_kg_m3"], fit.get("g_m_s2", 9.81)
    w = slot_flow(b, L, d, rho, c, k, g)
    cov = np.asarray(fit["cov"], float)
    if not np.all(np.isfinite(cov)):
        return w, None
    s = np.clip(b - k * d, 0, None)
    dw_dc = w / c if c > 0 else np.zeros_like(w)
    dw_dk = -c * rho * math.sqrt(g) * d * (s**1.5 + 1.5 * max(L - k * d, 0.0) * s**0.5)
    var = dw_dc**2 * cov[0, 0] + 2 * dw_dc * dw_dk * cov[0, 1] + dw_dk**2 * cov[1, 1]
    return w, np.sqrt(np.clip(var, 0, None))
