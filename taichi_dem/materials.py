"""Materials, pair interactions and the effective contact constants derived from them.

Plain Python (no Taichi): the numbers computed here are what the kernels read.

Effective quantities of a contact between bodies i and j (a wall has R, m → ∞ and its own E, ν):

    1/E* = (1 − νi²)/Ei + (1 − νj²)/Ej
    1/G* = 2(2 − νi)(1 + νi)/Ei + 2(2 − νj)(1 + νj)/Ej
    β    = ln e / sqrt(ln² e + π²)          (damping ratio from the coefficient of restitution e)

as used by EDEM and LIGGGHTS for Hertz–Mindlin (Tsuji et al. 1992, Powder Technol. 71:239;
DEM Solutions, EDEM theory reference guide).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from taichi_dem.errors import ConfigError


@dataclass(frozen=True)
class Material:
    """An isotropic elastic material (particles or walls), SI units.

    Parameters
    ----------
    name : str
        Unique name; walls and particles refer to materials by name.
    density : float
        Mass density ρ [kg/m³]. Ignored for walls.
    youngs_modulus : float
        E [Pa]. Reduced values are common for speed; say so in the run's config.
    poisson : float
        Poisson's ratio ν, in (−1, 0.5).
    """

    name: str
    density: float
    youngs_modulus: float
    poisson: float

    def __post_init__(self):
        if not self.name:
            raise ConfigError("Material.name must be a non-empty string")
        if not self.density > 0:
            raise ConfigError(f"Material {self.name!r}: density must be > 0 kg/m³, got {self.density}")
        if not self.youngs_modulus > 0:
            raise ConfigError(
                f"Material {self.name!r}: youngs_modulus must be > 0 Pa, got {self.youngs_modulus}"
            )
        if not -1.0 < self.poisson < 0.5:
            raise ConfigError(f"Material {self.name!r}: poisson must be in (-1, 0.5), got {self.poisson}")

    @property
    def shear_modulus(self) -> float:
        """G = E / (2 (1 + ν)) [Pa]."""
        return self.youngs_modulus / (2.0 * (1.0 + self.poisson))


@dataclass(frozen=True)
class Interaction:
    """Contact coefficients for a pair of materials (order does not matter).

    Parameters
    ----------
    a, b : str
        Material names.
    restitution : float
        Normal coefficient of restitution e in (0, 1]; also sets the tangential damping
        (EDEM convention: one β for both directions).
    friction : float
        Coulomb sliding friction μs ≥ 0.
    rolling_friction : float
        Rolling resistance coefficient μr ≥ 0 (dimensionless; torque limit μr R* Fn).
    rolling_damping : float
        Viscous rolling damping ratio ηr ≥ 0 of the EPSD model (Ai et al. 2011 use 0.3).
    cohesion : float
        Cohesion energy density k_c ≥ 0 [J/m³] of the simplified JKR model (LIGGGHTS ``sjkr``):
        an attractive normal force k_c · A over the contact area A = π R* δ while in contact.
    """

    a: str
    b: str
    restitution: float
    friction: float
    rolling_friction: float = 0.0
    rolling_damping: float = 0.3
    cohesion: float = 0.0

    def __post_init__(self):
        tag = f"Interaction({self.a!r}, {self.b!r})"
        if not self.cohesion >= 0.0:
            raise ConfigError(f"{tag}: cohesion must be >= 0 J/m3, got {self.cohesion}")
        if not 0.0 < self.restitution <= 1.0:
            raise ConfigError(f"{tag}: restitution must be in (0, 1], got {self.restitution}")
        if not self.friction >= 0.0:
            raise ConfigError(f"{tag}: friction must be >= 0, got {self.friction}")
        if not self.rolling_friction >= 0.0:
            raise ConfigError(f"{tag}: rolling_friction must be >= 0, got {self.rolling_friction}")
        if not self.rolling_damping >= 0.0:
            raise ConfigError(f"{tag}: rolling_damping must be >= 0, got {self.rolling_damping}")

    @property
    def key(self) -> frozenset:
        return frozenset((self.a, self.b))


def damping_ratio(restitution: float) -> float:
    """β = ln e / sqrt(ln² e + π²), in [−1, 0]; e = 1 gives 0 (no damping)."""
    if restitution >= 1.0:
        return 0.0
    le = math.log(restitution)
    return le / math.sqrt(le * le + math.pi * math.pi)


def effective_youngs(mi: Material, mj: Material) -> float:
    """E* from 1/E* = (1 − νi²)/Ei + (1 − νj²)/Ej."""
    return 1.0 / ((1 - mi.poisson**2) / mi.youngs_modulus + (1 - mj.poisson**2) / mj.youngs_modulus)


def effective_shear(mi: Material, mj: Material) -> float:
    """G* from 1/G* = 2(2 − νi)(1 + νi)/Ei + 2(2 − νj)(1 + νj)/Ej."""
    return 1.0 / (
        2 * (2 - mi.poisson) * (1 + mi.poisson) / mi.youngs_modulus
        + 2 * (2 - mj.poisson) * (1 + mj.poisson) / mj.youngs_modulus
    )


def rayleigh_time_step(radius: float, material: Material) -> float:
    """Rayleigh wave time T_R = π R sqrt(ρ/G) / (0.1631 ν + 0.8766) [s].

    The time a Rayleigh surface wave needs to cross a particle (Li et al. 2005, Comput. Methods
    Appl. Mech. Eng.; EDEM guide); the usual DEM time-step bound, taken over the smallest
    particle of each material.
    """
    return (
        math.pi
        * radius
        * math.sqrt(material.density / material.shear_modulus)
        / (0.1631 * material.poisson + 0.8766)
    )


class PairTable:
    """Symmetric table of contact constants indexed by material id.

    Parameters
    ----------
    materials : list of Material
    interactions : list of Interaction
        Every pair that can touch must be given; a missing pair is an error when it is needed
        (see :meth:`require`), so a misspelt material never silently gets zero friction.
    """

    FIELDS = ("e_star", "g_star", "beta", "mu_s", "mu_r", "eta_r", "k_coh")

    def __init__(self, materials: list[Material], interactions: list[Interaction]):
        names = [m.name for m in materials]
        if len(set(names)) != len(names):
            raise ConfigError(f"materials: duplicate names in {names}")
        self.materials = list(materials)
        self.index = {n: k for k, n in enumerate(names)}
        self.by_key: dict[frozenset, Interaction] = {}
        for it in interactions:
            for n in (it.a, it.b):
                if n not in self.index:
                    raise ConfigError(f"Interaction({it.a!r}, {it.b!r}): unknown material {n!r}; known: {names}")
            if it.key in self.by_key:
                raise ConfigError(f"Interaction({it.a!r}, {it.b!r}) given twice")
            self.by_key[it.key] = it

    def material(self, name: str) -> Material:
        if name not in self.index:
            raise ConfigError(f"unknown material {name!r}; known: {list(self.index)}")
        return self.materials[self.index[name]]

    def require(self, a: str, b: str) -> Interaction:
        self.material(a)
        self.material(b)
        it = self.by_key.get(frozenset((a, b)))
        if it is None:
            raise ConfigError(f"no Interaction given for materials ({a!r}, {b!r}), which can touch")
        return it

    def rows(self) -> dict[tuple[int, int], dict[str, float]]:
        """Constants for every defined pair, both orders: {(i, j): {field: value}}."""
        out = {}
        for it in self.by_key.values():
            ma, mb = self.material(it.a), self.material(it.b)
            row = {
                "e_star": effective_youngs(ma, mb),
                "g_star": effective_shear(ma, mb),
                "beta": damping_ratio(it.restitution),
                "mu_s": it.friction,
                "mu_r": it.rolling_friction,
                "eta_r": it.rolling_damping,
                "k_coh": it.cohesion,
            }
            ia, ib = self.index[it.a], self.index[it.b]
            out[(ia, ib)] = row
            out[(ib, ia)] = row
        return out
