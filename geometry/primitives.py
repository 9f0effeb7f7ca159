"""Analytic wall descriptions for the DEM engine.

Frame: x = width (0 ... W), y = depth (0 ... D; y = 0 is the glass front wall), z = height (0 at the slot
plane, ``height`` at the open top); gravity -z; SI units. Every spec is a plain dict of floats/tuples
so that the engine can convert it to its own analytic walls without importing this package's types.

Key sets (exact):

* ``plane``: kind, name, point, normal, material, u_axis, half_size. A half-space whose solid is on the
  side opposite to ``normal`` (the normal points into the particle space). With ``half_size`` the
  plane is a bounded rectangle centred at ``point`` with in-plane axes u = ``u_axis`` and
  v = normal x u, half extents (hu, hv).
* ``cylinder``: kind, name, center, axis, radius, length, material, inside. A finite solid cylinder
  centred at ``center``; particles stay outside it (``inside`` is False).
* ``slot``: kind, name, point, normal, u_axis, width, length, material, open, floor. A floor half-space with a
  rectangular aperture ``width`` (along u) by ``length`` (along v = normal x u) centred at ``point``;
  with ``open`` False the floor is solid.
"""

from __future__ import annotations

import math

from geometry.exchanger import ExchangerGeometry

Vec = tuple[float, float, float]


def _unit(v: Vec) -> Vec:
    n = math.sqrt(sum(c * c for c in v))
    return (v[0] / n, v[1] / n, v[2] / n)


def _plane(name: str, point: Vec, normal: Vec, material: str, u_axis: Vec | None = None,
           half_size: tuple[float, float] | None = None) -> dict:
    return {
        "kind": "plane",
        "name": name,
        "point": tuple(float(c) for c in point),
        "normal": _unit(normal),
        "material": material,
        "u_axis": None if u_axis is None else _unit(u_axis),
        "half_size": None if half_size is None else (float(half_size[0]), float(half_size[1])),
    }


def wall_specs(geom: ExchangerGeometry, gate_open: bool = False, headroom: float = 0.05,
               lid_height: float | None = None) -> list[dict]:
    """Analytic walls of the exchanger for the engine.

    Parameters
    ----------
    geom : ExchangerGeometry
        The exchanger.
    gate_open : bool
        Whether the outlet slot is open (False: solid floor, for filling).
    headroom : float
        How far [m] the side walls extend above ``geom.height``, so that particles poured in above the
        top stay between them.
    lid_height : float or None
        If given, add a steel plane ``"lid"`` at that z with normal -z (closes the top for fills).

    Returns
    -------
    list of dict
        Front (glass, y = 0, +y) and back (y = D, -y) unbounded planes; left (x = 0, +x) and right
        (x = W, -x) side walls bounded to z in [wedge_height, height + headroom]; the two wedge walls as
        bounded rectangles from the side walls at wedge_height to the slot edges; the slot at z = 0; one
        cylinder per tube; and the optional lid.
    """
    w, d, h, wh = geom.width, geom.depth, geom.height, geom.wedge_height
    top = h + headroom
    xl, xr = geom.slot_edges
    steel = geom.wall_material
    specs = [
        _plane("front", (0.5 * w, 0.0, 0.5 * h), (0.0, 1.0, 0.0), geom.front_material),
        _plane("back", (0.5 * w, d, 0.5 * h), (0.0, -1.0, 0.0), steel),
        # u along y, so v = n x u is +-z: half sizes are (depth/2, wall height/2).
        _plane("left", (0.0, 0.5 * d, 0.5 * (wh + top)), (1.0, 0.0, 0.0), steel,
               (0.0, 1.0, 0.0), (0.5 * d, 0.5 * (top - wh))),
        _plane("right", (w, 0.5 * d, 0.5 * (wh + top)), (-1.0, 0.0, 0.0), steel,
               (0.0, 1.0, 0.0), (0.5 * d, 0.5 * (top - wh))),
    ]
    # Wedge walls: from (0, wh) to (xl, 0) and from (w, wh) to (xr, 0); normals point up and inwards.
    seg = math.hypot(xl, wh)
    specs.append(_plane("wedge_left", (0.5 * xl, 0.5 * d, 0.5 * wh), (wh, 0.0, xl), steel,
                        (0.0, 1.0, 0.0), (0.5 * d, 0.5 * seg)))
    specs.append(_plane("wedge_right", (0.5 * (w + xr), 0.5 * d, 0.5 * wh), (-wh, 0.0, w - xr), steel,
                        (0.0, 1.0, 0.0), (0.5 * d, 0.5 * math.hypot(w - xr, wh))))
    specs.append({
        "kind": "slot",
        "name": "outlet",
        "point": (0.5 * w, 0.5 * d, 0.0),
        "normal": (0.0, 0.0, 1.0),
        "u_axis": (1.0, 0.0, 0.0),
        "width": float(geom.outlet_width),
        "length": float(geom.outlet_depth),
        "material": steel,
        "open": bool(gate_open),
        # the wedge walls' lower edges are the slot's lips, so no floor of its own unless the
        # slot is shorter than the depth (then the floor beside it is solid)
        "floor": bool(geom.outlet_depth < geom.depth - 1e-12),
    })
    for i, t in enumerate(geom.tubes):
        specs.append({
            "kind": "cylinder",
            "name": f"tube{i}",
            "center": (float(t.x), 0.5 * d, float(t.z)),
            "axis": (0.0, 1.0, 0.0),
            "radius": float(t.radius),
            "length": float(d),
            "material": geom.tube_material,
            "inside": False,
        })
    if lid_height is not None:
        specs.append(_plane("lid", (0.5 * w, 0.5 * d, float(lid_height)), (0.0, 0.0, -1.0), steel))
    return specs


def bounding_box(geom: ExchangerGeometry, headroom: float = 0.0) -> tuple[Vec, Vec]:
    """Axis-aligned box ((x0, y0, z0), (x1, y1, z1)) [m] holding the exchanger.

    Includes 3 particle diameters below the slot plane for the discharge stream and ``headroom`` above
    the top.
    """
    below = 3.0 * geom.particle_diameter
    return ((0.0, 0.0, -below), (float(geom.width), float(geom.depth), float(geom.height + headroom)))
