"""Analytic walls: the plain-Python specs (:mod:`.specs`) and their Taichi storage and contact
geometry (:mod:`.wallset`, imported on use so that reading specs does not load Taichi)."""

from taichi_dem.walls.specs import Cylinder, Plane, Slot, walls_from_specs

__all__ = ["Cylinder", "Plane", "Slot", "walls_from_specs"]
