"""Conduction through the solid contact spot (Batchelor & O'Brien 1977).

For two spheres pressed into a circular contact of radius a, each isothermal away from the spot,
the steady heat flow from j to i is (Batchelor & O'Brien 1977, Proc. R. Soc. A 355:313; used by
Chaudhuri et al. 2006, Chem. Eng. Sci. 61:6348, by EDEM and by LIGGGHTS ``heat/gran/conduction``)::

    Q = 4 k_i k_j / (k_i + k_j) · a · (T_j − T_i)            (conductance G_c = 4 k_i k_j a / (k_i + k_j))

A wall is the body j with its own conductivity, held at its surface temperature.

Reduced stiffness. Hertz gives ``a = (3 F R* / (4 E*))^{1/3}`` at force F, and with the simulated
overlap ``a_sim = √(R* δ)``. The forces in a slow dense bed are set by its weight and do not
depend on the stiffness, so the real contact carries the same force with the real modulus:
``a_real = (3 F R* / (4 E*_real))^{1/3} = a_sim (E*_sim / E*_real)^{1/3}`` (the force-based
correction of Morris et al. 2016, Int. J. Heat Mass Transfer 103:1250; LIGGGHTS'
``area_correction`` with ``youngsModulusOriginal`` scales the area a² by the same ratio to the
2/3). The ratio is precomputed per material pair (``p.a_scale``). Collisional contacts (a rapid flow)
would call for Zhou's ``(E*_sim/E*_real)^{1/5}`` instead; in a moving bed nearly every contact is
enduring, so the static form is the one used.
"""

import taichi as ti


@ti.func
def contact_batchelor_obrien(delta, r_star, p):
    """Conductance G_c [W/K] of a contact of overlap ``delta`` [m] (≤ 0: none) and effective radius
    ``r_star`` [m]: ``G_c = p.k_contact · a_sim · p.a_scale``, ``a_sim = √(R* δ)``,
    ``p.k_contact = 4 k_i k_j / (k_i + k_j)``, ``p.a_scale = (E*_sim / E*_real)^{1/3}``."""
    g = ti.cast(0.0, ti.f64)
    if delta > 0.0:
        g = p.k_contact * p.a_scale * ti.sqrt(r_star * delta)
    return g


@ti.func
def contact_none(delta, r_star, p):
    """No conduction through the contact spot."""
    return ti.cast(0.0, ti.f64)
