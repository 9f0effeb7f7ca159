"""Contact laws as pure Taichi functions, picked by name from one registry.

A contact is assembled from two sub-models, in the manner of LAMMPS GRANULAR:

* a **normal–tangential** law ``f(delta, delta_rate, v_t, ft_old, r_star, m_star, p, dt)``
  returning ``(fn, ft, ft_hist, kn)``: repulsive normal force magnitude along the contact normal,
  tangential force on body i, the new tangential history, and the secant normal stiffness
  ``F_el/δ`` that rolling laws use;
* a **rolling** law ``f(omega_r, mr_old, fn, kn, r_star, i_roll, p, dt)`` returning
  ``(torque, mr_hist)``: rolling-resistance torque on body i and the new rolling history.

``p`` is a :func:`taichi_dem.contact.params.pair_params_type` struct of the material pair.

Adding a law: (1) write the ``@ti.func`` with the signature above in a module of this
package, with its formula and source in the docstring; (2) add it to the dict below;
(3) add an analytic test in ``tests/unit``. Kernels select it with ``ti.static``; nothing
else dispatches on the name.
"""

from taichi_dem.contact.hertz_mindlin import hertz_mindlin
from taichi_dem.contact.rolling import rolling_constant_torque, rolling_epsd, rolling_none
from taichi_dem.errors import ConfigError

NORMAL_TANGENTIAL = {"hertz_mindlin": hertz_mindlin}
ROLLING = {
    "none": rolling_none,
    "constant_torque": rolling_constant_torque,  # Ai et al. (2011) type A
    "epsd": rolling_epsd,  # Ai et al. (2011) type C, LIGGGHTS "epsd"
}


def get_law(kind: str, name: str):
    """The law ``name`` of registry ``kind`` ("normal_tangential" or "rolling")."""
    table = {"normal_tangential": NORMAL_TANGENTIAL, "rolling": ROLLING}[kind]
    if name not in table:
        raise ConfigError(f"unknown {kind} model {name!r}; choose one of {sorted(table)}")
    return table[name]
