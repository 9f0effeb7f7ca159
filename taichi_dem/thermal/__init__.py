"""Heat transfer between particles and walls: laws as pure Taichi functions, picked by name.

Two registries, as for the contact laws (:mod:`taichi_dem.contact`):

* ``CONTACT``: conduction through the solid contact spot, ``f(delta, r_star, p) → G_c`` [W/K];
* ``GAS``: conduction through the gas gap, ``f(gap, big_r, sides, t_gas, p) → G_g`` [W/K].

``p`` is a :func:`taichi_dem.thermal.pair_constants.heat_params_type` struct of the material pair (or of the
particle material and a wall's material). The heat pass (:mod:`taichi_dem.thermal.heat`) runs as its
own kernel over the engine's pair lists and wall entries after the force step, every
``ThermalModel.interval`` steps, so the flow step's kernels are the same with heat transfer off.

Radiation is not modelled (``ThermalModel.radiation = "none"``, the only choice): at bed temperatures
below ~600 K its share of the wall-to-bed coefficient for mm particles is a few per cent (VDI Heat
Atlas, M7).

Adding a law: write the ``@ti.func`` with the signature above, its formula and source in the
docstring; add it to the dict below; add an analytic test in ``tests/physics``.
"""

from taichi_dem.errors import ConfigError
from taichi_dem.thermal.conduction import contact_batchelor_obrien, contact_none
from taichi_dem.thermal.gas_gap import gas_gap_column, gas_gap_isothermal, gas_gap_none

CONTACT = {"batchelor_obrien": contact_batchelor_obrien, "none": contact_none}
GAS = {"column": gas_gap_column, "isothermal": gas_gap_isothermal, "none": gas_gap_none}
RADIATION = ("none",)


def get_law(kind: str, name: str):
    """The law ``name`` of registry ``kind`` ("contact" or "gas")."""
    table = {"contact": CONTACT, "gas": GAS}[kind]
    if name not in table:
        raise ConfigError(f"unknown thermal {kind} model {name!r}; choose one of {sorted(table)}")
    return table[name]
