"""Analytic walls: planes (optionally bounded rectangles), finite cylinders, slot outlets.

Every wall has its own material and each particle keeps its own contact history per wall.
A wall's contact geometry is a pure function of the particle centre p and radius r that
returns the overlap δ (> 0 in contact) and the unit contact normal pointing from the particle
centre towards the wall; the force law is the same as between particles with R* = R, m* = m.

Conventions
-----------
* ``normal`` of a plane or slot points *into* the particle space; the solid is behind it.
* A bounded plane is a one-sided rectangle centred at ``point`` with in-plane axes
  u = ``u_axis`` and v = normal × u and half extents ``half_size`` = (hu, hv); outside the
  rectangle a particle in front of the plane touches its rim (edge contact).
* A cylinder is a solid of radius ``radius`` and length ``length`` centred at ``center``
  along ``axis`` (particles outside, e.g. a heating tube); ``inside=True`` makes it a
  container (particles inside, open ends).
* A slot is a floor plane with a rectangular aperture of ``width`` (along u) × ``length``
  (along v) centred at ``point`` and a gate. With ``floor=True`` the plane outside the
  aperture is solid and the aperture has a rim and side walls; with ``floor=False`` (a hopper
  whose own walls form the slot's lips) only the closed gate is solid. Particles whose centre
  is more than one diameter below the open aperture are removed and reported.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from taichi_dem.errors import ConfigError

Vec = tuple[float, float, float]


def _unit(v, what: str) -> np.ndarray:
    a = np.asarray(v, dtype=float).reshape(3)
    n = float(np.linalg.norm(a))
    if not np.isfinite(n) or n == 0.0:
        raise ConfigError(f"{what} must be a non-zero finite 3-vector, got {v}")
    return a / n


def _vec(v, what: str) -> np.ndarray:
    a = np.asarray(v, dtype=float).reshape(3)
    if not np.all(np.isfinite(a)):
        raise ConfigError(f"{what} must be finite, got {v}")
    return a


def _in_plane_axis(normal: np.ndarray, u_axis, what: str) -> np.ndarray:
    if u_axis is None:
        trial = np.array([1.0, 0.0, 0.0]) if abs(normal[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    else:
        trial = _unit(u_axis, f"{what}.u_axis")
    u = trial - trial.dot(normal) * normal
    if np.linalg.norm(u) < 1e-9:
        raise ConfigError(f"{what}.u_axis must not be parallel to the normal, got {u_axis}")
    return u / np.linalg.norm(u)


#: an unbounded side of a reach box [m]
UNBOUNDED = 1e30


def _half_space_box(point, normal, margin: float):
    """Reach box of an unbounded plane: a half-infinite slab if the normal is along an axis
    (contact needs the centre at most ``margin`` in front of the plane; behind it always touches),
    else all of space."""
    lo, hi = np.full(3, -UNBOUNDED), np.full(3, UNBOUNDED)
    a = int(np.argmax(np.abs(normal)))
    if abs(abs(normal[a]) - 1.0) < 1e-12:
        if normal[a] > 0:
            hi[a] = point[a] + margin
        else:
            lo[a] = point[a] - margin
    return lo, hi


def _rect_box(point, u, v, hu: float, hv: float, margin: float):
    """Axis-aligned box around a rectangle (centre, half extents along u and v), grown by ``margin``."""
    ext = hu * np.abs(u) + hv * np.abs(v)
    return point - ext - margin, point + ext + margin


@dataclass(frozen=True)
class Plane:
    """Half-space wall, or a one-sided rectangle when ``half_size`` is given."""

    point: Vec
    normal: Vec
    material: str
    name: str = ""
    u_axis: Vec | None = None
    half_size: tuple[float, float] | None = None

    def __post_init__(self):
        _vec(self.point, "Plane.point")
        _unit(self.normal, "Plane.normal")
        if self.half_size is not None and not all(h > 0 for h in self.half_size):
            raise ConfigError(f"Plane {self.name!r}: half_size must be > 0, got {self.half_size}")

    def frame(self):
        n = _unit(self.normal, "Plane.normal")
        u = _in_plane_axis(n, self.u_axis, f"Plane {self.name!r}")
        return _vec(self.point, "Plane.point"), n, u, np.cross(n, u)

    def reach_box(self, margin: float):
        """(lo, hi) of an axis-aligned box holding every centre whose gap to this wall exceeds
        −(margin − r) for radius r (margin = r_max + reach); outside it no contact is possible."""
        p, n, u, v = self.frame()
        if self.half_size is None:
            return _half_space_box(p, n, margin)
        return _rect_box(p, u, v, self.half_size[0], self.half_size[1], margin)


@dataclass(frozen=True)
class Cylinder:
    """Finite solid cylinder (particles outside), or a container with ``inside=True``."""

    center: Vec
    axis: Vec
    radius: float
    length: float
    material: str
    name: str = ""
    inside: bool = False

    def __post_init__(self):
        _vec(self.center, "Cylinder.center")
        _unit(self.axis, "Cylinder.axis")
        if not self.radius > 0:
            raise ConfigError(f"Cylinder {self.name!r}: radius must be > 0 m, got {self.radius}")
        if not self.length > 0:
            raise ConfigError(f"Cylinder {self.name!r}: length must be > 0 m, got {self.length}")

    def reach_box(self, margin: float):
        """See :meth:`Plane.reach_box`: the box of the two end discs, grown by ``margin``; all of
        space for a container, whose solid reaches out radially without end."""
        if self.inside:
            return np.full(3, -UNBOUNDED), np.full(3, UNBOUNDED)
        a = _unit(self.axis, "Cylinder.axis")
        c = _vec(self.center, "Cylinder.center")
        disc = self.radius * np.sqrt(np.clip(1.0 - a * a, 0.0, 1.0))
        ends = np.stack([c - 0.5 * self.length * a, c + 0.5 * self.length * a])
        return ends.min(0) - disc - margin, ends.max(0) + disc + margin


@dataclass(frozen=True)
class Slot:
    """Floor plane with a rectangular outlet aperture and a gate (``open``)."""

    point: Vec
    normal: Vec
    u_axis: Vec
    width: float
    length: float
    material: str
    name: str = "outlet"
    open: bool = False
    floor: bool = True

    def __post_init__(self):
        _vec(self.point, "Slot.point")
        _unit(self.normal, "Slot.normal")
        if not self.width > 0:
            raise ConfigError(f"Slot {self.name!r}: width must be > 0 m, got {self.width}")
        if not self.length > 0:
            raise ConfigError(f"Slot {self.name!r}: length must be > 0 m, got {self.length}")

    def frame(self):
        n = _unit(self.normal, "Slot.normal")
        u = _in_plane_axis(n, self.u_axis, f"Slot {self.name!r}")
        return _vec(self.point, "Slot.point"), n, u, np.cross(n, u)

    def reach_box(self, margin: float):
        """See :meth:`Plane.reach_box`; open or closed alike (the gate changes while running): a
        floor is an unbounded plane whose aperture walls reach down without end, a floorless slot
        only its gate rectangle."""
        p, n, u, v = self.frame()
        if self.floor:
            return _half_space_box(p, n, margin)
        return _rect_box(p, u, v, 0.5 * self.width, 0.5 * self.length, margin)


_SPEC_TYPES = {"plane": Plane, "cylinder": Cylinder, "slot": Slot}


def walls_from_specs(specs: list[dict]) -> list:
    """Convert plain wall dicts (from :mod:`geometry.primitives`) into wall objects.

    Each dict has ``kind`` in {"plane", "cylinder", "slot"} and the dataclass's fields;
    unknown keys are errors.
    """
    out = []
    for s in specs:
        s = dict(s)
        kind = s.pop("kind", None)
        if kind not in _SPEC_TYPES:
            raise ConfigError(f"wall kind must be one of {sorted(_SPEC_TYPES)}, got {kind!r}")
        cls = _SPEC_TYPES[kind]
        allowed = set(cls.__dataclass_fields__)
        extra = set(s) - allowed
        if extra:
            raise ConfigError(
                f"{kind} wall {s.get('name', '')!r}: unknown keys {sorted(extra)}; allowed {sorted(allowed)}")
        out.append(cls(**s))
    return out
