"""The thermal model of a simulation, in plain Python: material properties, gas, wall conditions.

Units SI: conductivity W/(m K), heat capacity J/(kg K), temperatures K, heat flux W/m².
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from taichi_dem.errors import ConfigError
from taichi_dem.materials import Material, effective_youngs

#: wall boundary conditions
WALL_MODES = ("adiabatic", "temperature", "flux")


@dataclass(frozen=True)
class ThermalProperties:
    """Thermal properties of one material (particles or walls).

    Parameters
    ----------
    material : str
        Name of a :class:`taichi_dem.Material` of the simulation.
    conductivity : float
        k [W/(m K)], > 0.
    heat_capacity : float
        Specific heat c [J/(kg K)], > 0 (unused for walls).
    youngs_modulus_real : float or None
        The material's real Young's modulus [Pa] when the simulated one is reduced; it corrects the
        contact radius (:mod:`taichi_dem.thermal.conduction`). None: the simulated one is real.
    """

    material: str
    conductivity: float
    heat_capacity: float = 1000.0
    youngs_modulus_real: float | None = None

    def __post_init__(self):
        tag = f"ThermalProperties({self.material!r})"
        if not self.conductivity > 0:
            raise ConfigError(f"{tag}: conductivity must be > 0 W/(m K), got {self.conductivity}")
        if not self.heat_capacity > 0:
            raise ConfigError(f"{tag}: heat_capacity must be > 0 J/(kg K), got {self.heat_capacity}")
        if self.youngs_modulus_real is not None and not self.youngs_modulus_real > 0:
            raise ConfigError(f"{tag}: youngs_modulus_real must be > 0 Pa, got {self.youngs_modulus_real}")


@dataclass(frozen=True)
class Gas:
    """The interstitial gas: k_g(T) = conductivity (T / reference_temperature)^exponent.

    Defaults: air at 1 bar (k = 0.0241 W/(m K) at 273.15 K, exponent 0.85: within 2 % of the tables
    over 273–600 K). ``min_gap`` L [m]: the modified mean free path (≈ 0.27 µm for air at 300 K, 1 bar)
    plus the surface roughness (Schlünder's l + δ), which bounds the gas conductance of a contact.
    ``layer``: thickness of the fluid shell around a particle as a fraction of its radius (0.4, Zhou
    et al. 2009); gaps wider than the shells overlap conduct nothing.
    """

    conductivity: float = 0.0241
    reference_temperature: float = 273.15
    exponent: float = 0.85
    min_gap: float = 1.0e-6
    layer: float = 0.4

    def __post_init__(self):
        for name in ("conductivity", "reference_temperature", "min_gap", "layer"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"Gas.{name} must be > 0, got {getattr(self, name)}")


@dataclass(frozen=True)
class WallHeat:
    """Thermal condition of one wall (by name): ``adiabatic``; ``temperature`` ``value`` [K] at its
    surface; ``flux`` ``value`` [W/m²] into the bed over its whole area (cylinders and bounded planes),
    the surface temperature found each heat pass so that the contacts carry that power."""

    wall: str
    mode: str = "adiabatic"
    value: float = 0.0

    def __post_init__(self):
        if self.mode not in WALL_MODES:
            raise ConfigError(f"WallHeat({self.wall!r}).mode must be one of {WALL_MODES}, got {self.mode!r}")
        if self.mode == "temperature" and not self.value > 0:
            raise ConfigError(f"WallHeat({self.wall!r}): temperature must be > 0 K, got {self.value}")
        if not math.isfinite(self.value):
            raise ConfigError(f"WallHeat({self.wall!r}).value must be finite")


@dataclass(frozen=True)
class ThermalModel:
    """Heat transfer of a simulation.

    Parameters
    ----------
    properties : list of ThermalProperties
        One per material of the simulation (particles and walls).
    walls : list of WallHeat
        Conditions of named walls; walls not listed are adiabatic.
    contact, gas_model : str
        Names in :data:`taichi_dem.thermal.CONTACT` and :data:`taichi_dem.thermal.GAS`.
    radiation : str
        ``"none"`` (the only choice; see :mod:`taichi_dem.thermal`).
    gas : Gas
    initial_temperature : float
        Temperature of particles added without one [K].
    interval : int
        Flow steps per heat pass (explicit Euler over ``interval × dt``; the run stops with a message if
        that is unstable for a particle, ``dt_heat ΣG / (m c) > 1``).
    """

    properties: list = field(default_factory=list)
    walls: list = field(default_factory=list)
    contact: str = "batchelor_obrien"
    gas_model: str = "column"
    radiation: str = "none"
    gas: Gas = field(default_factory=Gas)
    initial_temperature: float = 293.15
    interval: int = 50

    def __post_init__(self):
        if self.radiation != "none":
            raise ConfigError(f"ThermalModel.radiation must be 'none' (not modelled), got {self.radiation!r}")
        if not self.initial_temperature > 0:
            raise ConfigError(f"ThermalModel.initial_temperature must be > 0 K, got {self.initial_temperature}")
        if int(self.interval) < 1:
            raise ConfigError(f"ThermalModel.interval must be >= 1 step, got {self.interval}")
        names = [p.material for p in self.properties]
        if len(set(names)) != len(names):
            raise ConfigError(f"ThermalModel.properties: duplicate materials in {names}")
        walls = [w.wall for w in self.walls]
        if len(set(walls)) != len(walls):
            raise ConfigError(f"ThermalModel.walls: duplicate walls in {walls}")

    def props_by_material(self, materials: list[Material]) -> list[ThermalProperties]:
        """The properties in the order of ``materials``; a material without them is an error."""
        by = {p.material: p for p in self.properties}
        known = [m.name for m in materials]
        for n in by:
            if n not in known:
                raise ConfigError(f"ThermalProperties({n!r}): no such material; known: {known}")
        missing = [m.name for m in materials if m.name not in by]
        if missing:
            raise ConfigError(f"ThermalModel: no ThermalProperties for materials {missing}")
        k_g = self.gas.conductivity
        for m in materials:
            if by[m.name].conductivity < 2.0 * k_g:
                raise ConfigError(f"ThermalProperties({m.name!r}).conductivity = {by[m.name].conductivity} "
                                  f"W/(m K) must be >= 2 × the gas conductivity ({2 * k_g:.4g}) for the gas-gap model")
        return [by[m.name] for m in materials]


def pair_row(mi: Material, mj: Material, ti_: ThermalProperties, tj: ThermalProperties, gas: Gas,
             wall: bool) -> dict[str, float]:
    """The heat constants of a particle of (mi, ti_) touching a particle (``wall`` False) or a wall of
    (mj, tj) (see :func:`taichi_dem.thermal.pair_constants.heat_params_type`)."""
    ki, kj = ti_.conductivity, tj.conductivity
    e_sim = effective_youngs(mi, mj)
    real_i = Material(mi.name, mi.density, ti_.youngs_modulus_real or mi.youngs_modulus, mi.poisson)
    real_j = Material(mj.name, mj.density, tj.youngs_modulus_real or mj.youngs_modulus, mj.poisson)
    e_real = effective_youngs(real_i, real_j)
    return {"k_contact": 4.0 * ki * kj / (ki + kj), "a_scale": (e_sim / e_real) ** (1.0 / 3.0),
            "w_solid": 1.0 / ki if wall else 1.0 / ki + 1.0 / kj, "k_gas": gas.conductivity,
            "t_gas": gas.reference_temperature, "m_gas": gas.exponent, "gap_min": gas.min_gap,
            "layer": gas.layer}
