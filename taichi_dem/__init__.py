"""tdem engine: a Taichi discrete element method solver for granular flow.

The public names are loaded lazily (PEP 562) so that ``tdem --help`` and the plain-Python
parts (materials, wall specs) do not pay for importing Taichi.
"""

from __future__ import annotations

__version__ = "0.1.0"

_LAZY = {
    "Material": "taichi_dem.materials",
    "Interaction": "taichi_dem.materials",
    "Plane": "taichi_dem.walls",
    "Cylinder": "taichi_dem.walls",
    "Slot": "taichi_dem.walls",
    "walls_from_specs": "taichi_dem.walls",
    "Simulation": "taichi_dem.simulation",
    "SimulationError": "taichi_dem.errors",
    "rayleigh_time_step": "taichi_dem.materials",
    "ThermalModel": "taichi_dem.thermal.model",
    "ThermalProperties": "taichi_dem.thermal.model",
    "WallHeat": "taichi_dem.thermal.model",
    "Gas": "taichi_dem.thermal.model",
}

__all__ = sorted(_LAZY) + ["__version__"]


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'taichi_dem' has no attribute {name!r}")
