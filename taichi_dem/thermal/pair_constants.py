"""The per-material-pair constants the heat laws read."""

import taichi as ti


def heat_params_type():
    """Taichi struct of one pair's heat constants (f64: the heat pass accumulates in double).

    Members: ``k_contact`` 4 k_i k_j/(k_i + k_j) [W/(m K)]; ``a_scale`` (E*_sim/E*_real)^{1/3};
    ``w_solid`` column resistance per length through the solids, 1/k_i + 1/k_j (two spheres) or 1/k_p
    (a wall) [m K/W]; ``k_gas`` [W/(m K)] at ``t_gas`` [K] with exponent ``m_gas``; ``gap_min``
    L [m]; ``layer`` fluid-shell thickness f as a fraction of R.
    """
    f = ti.f64
    return ti.types.struct(k_contact=f, a_scale=f, w_solid=f, k_gas=f, t_gas=f, m_gas=f, gap_min=f, layer=f)
