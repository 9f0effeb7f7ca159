"""Conduction through the gas between neighbouring surfaces (particle–fluid–particle).

Parallel-column model (Cheng, Yu & Zulli 1999, Int. J. Heat Mass Transfer 42:2599; Zhou, Yu & Zulli
2009, AIChE J. 55:868; the sphere–plane case is Schlünder's wall-to-particle coefficient, VDI Heat
Atlas, ch. M5 / M7). Heat flows parallel to the line of centres through annular columns of radius r:
in each column through the solid from the sphere's equatorial plane to its surface (length
``u = √(R² − r²)``) and across the gas between the surfaces, whose width is ``n (R − u) + s`` for
two spheres at surface gap s (``n = 2``) or a sphere at gap s from a plane (``n = 1``). The gas
width is lengthened by ``L``, the modified mean free path plus the surface roughness (Schlünder's
``l + δ``), which keeps the conductance of touching surfaces finite (Knudsen regime near the
contact). Integrating the column conductance over ``0 ≤ r ≤ r_c``::

    G_g = ∫ 2π r dr / (w_s u + (n (R − u) + L + s) / k_g)
        = 2π [ (A / B²) ln((A − B u_c) / (A − B R)) − (R − u_c) / B ],
    A = (n R + L + s) / k_g,   B = n / k_g − w_s,   u_c = √(R² − r_c²)

with ``w_s = 1/k_i + 1/k_j`` for two spheres and ``1/k_p`` against a wall (the wall's surface at
its own temperature). Unequal spheres use ``R = 2 R*`` (the same gap curvature near the axis). The
columns stop where the fluid shells of thickness ``f R`` around the bodies stop overlapping (Rong &
Horio 1999; Zhou et al. 2009 use f = 0.4): ``r_c² = ((1 + f) R)² − (R + s/n)²``, capped at R. For
``w_s → 0`` (isothermal spheres) and ``s = 0``, ``n = 1``, ``r_c = R`` this is Schlünder's
``α_wp = 4 k_g/d [(1 + 2L/d) ln(1 + d/(2L)) − 1]`` times the projected area π R².

The gas conductivity is that of air at the local temperature, ``k_g = k_ref (T / T_ref)^m``
(``p.k_gas``, ``p.t_gas``, ``p.m_gas``; the defaults fit air's tables within 2 % over 273–600 K).
"""

import taichi as ti

PI = 3.141592653589793


@ti.func
def column_integral(a_coef, b_coef, big_r, u_c):
    """2π [(A/B²) ln((A − B u_c)/(A − B R)) − (R − u_c)/B] (see the module docstring)."""
    return 2.0 * PI * ((a_coef / (b_coef * b_coef)) * ti.log((a_coef - b_coef * u_c) / (a_coef - b_coef * big_r))
                       - (big_r - u_c) / b_coef)


@ti.func
def gas_conductivity(t_gas, p):
    """k_g(T) = k_ref (T / T_ref)^m [W/(m K)]."""
    return p.k_gas * ti.pow(ti.max(t_gas, 1.0) / p.t_gas, p.m_gas)


@ti.func
def _gas_gap(gap, big_r, sides, t_gas, p, w_solid):
    """The column integral over the gas between the surfaces and the fluid shells, with solid column
    resistance ``w_solid`` [m K/W]; zero beyond the shells."""
    s = ti.max(gap, 0.0)
    outer = (1.0 + p.layer) * big_r
    half = big_r + s / sides
    g = ti.cast(0.0, ti.f64)
    if half < outer:
        k_g = gas_conductivity(t_gas, p)
        r_c2 = ti.min(outer * outer - half * half, big_r * big_r)
        u_c = ti.sqrt(ti.max(big_r * big_r - r_c2, 0.0))
        g = column_integral((sides * big_r + p.gap_min + s) / k_g, sides / k_g - w_solid, big_r, u_c)
    return g


@ti.func
def gas_gap_column(gap, big_r, sides, t_gas, p):
    """Gas-gap conductance G_g [W/K] at surface gap ``gap`` [m] (≤ 0: touching, counted as 0) for
    the equivalent radius ``big_r`` [m] (R of a sphere at a wall, 2R* for two spheres), ``sides`` n
    (2 for two spheres, 1 for a wall) and gas temperature ``t_gas`` [K]. Zero beyond the fluid shells."""
    return _gas_gap(gap, big_r, sides, t_gas, p, p.w_solid)


@ti.func
def gas_gap_isothermal(gap, big_r, sides, t_gas, p):
    """The same integral with isothermal solids (``w_s = 0``): for a sphere at a wall, touching, this
    is Schlünder's α_wp (VDI Heat Atlas) times π R². It leaves out the particle's own resistance,
    which a lumped particle temperature cannot carry elsewhere; the bounding case."""
    return _gas_gap(gap, big_r, sides, t_gas, p, 0.0)


@ti.func
def gas_gap_none(gap, big_r, sides, t_gas, p):
    """No conduction through the gas (vacuum)."""
    return ti.cast(0.0, ti.f64)
