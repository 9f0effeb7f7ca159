"""The Beverloo slot fit recovers the coefficients it was given (synthetic flows, known C and k)."""

import numpy as np

from sweeps.beverloo import fit_slot, slot_flow

L, D, RHO_B, G = 0.08, 0.004, 2150.0, 9.81


def test_exact_points_give_the_coefficients_back():
    b = np.array([8e-3, 10e-3, 12e-3, 16e-3, 20e-3])
    w = slot_flow(b, L, D, RHO_B, 0.58, 1.5, G)
    fit = fit_slot(b, w, L, D, RHO_B, errors=0.01 * w)
    assert fit["ok"]
    assert abs(fit["C"] - 0.58) < 1e-6 and abs(fit["k"] - 1.5) < 1e-5
    assert max(abs(r) for r in fit["residuals_kg_s"]) < 1e-9


def test_noisy_points_scatter_as_the_quoted_errors_say():
    rng = np.random.default_rng(3)
    b = np.linspace(7e-3, 20e-3, 8)
    w0 = slot_flow(b, L, D, RHO_B, 0.6, 1.8, G)
    err = 0.02 * w0
    fits = [fit_slot(b, w0 + rng.normal(0.0, err), L, D, RHO_B, errors=err) for _ in range(40)]
    for key, true in (("C", 0.6), ("k", 1.8)):
        est = np.array([f[key] for f in fits])
        quoted = np.sqrt(np.mean([f[key + "_err"] ** 2 for f in fits]))
        # unbiased within 3 standard errors of the mean of 40 fits
        assert abs(est.mean() - true) < 3 * est.std(ddof=1) / np.sqrt(len(est))
        # the quoted error (scaled by χ²/dof, 6 dof) is the scatter of the fits, within what 40 fits can tell
        assert 0.7 < est.std(ddof=1) / quoted < 1.4


def test_too_few_flowing_widths_is_a_reason_not_a_fit():
    fit = fit_slot([8e-3, 10e-3, 12e-3], [0.1, 0.0, np.nan], L, D, RHO_B)
    assert not fit["ok"] and "3 flowing widths" in fit["reason"]
