"""Triangle meshes of the exchanger (trimesh) for volume checks, visualisation and STL export.

The fluid (particle) space is a prism: the convex x-z cross-section (box minus the two wedge triangles)
with circular holes for the tubes, extruded over the depth. It is built with manifold3d's 2-D
``CrossSection.extrude``, which gives the same solid as the 3-D boolean box - wedge prisms - cylinders
but exactly and without a boolean of curved solids. manifold3d is also the engine trimesh itself uses
for booleans.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import trimesh

from geometry.exchanger import ExchangerGeometry


def _manifold3d():
    try:
        import manifold3d
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError("geometry.mesh needs the 'manifold3d' package (pip install manifold3d)") from exc
    return manifold3d


def equal_area_radius(radius: float, sections: int) -> float:
    """Circumradius of a regular ``sections``-gon whose area equals pi * radius**2.

    An inscribed n-gon under-estimates the tube area by about (2 pi / n)^2 / 6; scaling the vertices
    out by this factor makes the mesh volume match the analytic free volume to rounding error.
    """
    n = sections
    return radius * math.sqrt(2.0 * math.pi / (n * math.sin(2.0 * math.pi / n)))


def cross_section_contours(geom: ExchangerGeometry, sections: int = 128,
                           equal_area: bool = True) -> list[np.ndarray]:
    """x-z contours of the free cross-section: the outer polygon (CCW) and one CW polygon per tube."""
    contours = [np.asarray(geom.cross_section(), dtype=float)]
    theta = -np.arange(sections) * (2.0 * np.pi / sections)  # clockwise: holes under the positive fill
    for t in geom.tubes:
        r = equal_area_radius(t.radius, sections) if equal_area else t.radius
        contours.append(np.column_stack([t.x + r * np.cos(theta), t.z + r * np.sin(theta)]))
    return contours


def fluid_mesh(geom: ExchangerGeometry, sections: int = 128, equal_area: bool = True) -> trimesh.Trimesh:
    """Watertight mesh of the particle space (box - wedge prisms - tubes), in metres.

    Parameters
    ----------
    geom : ExchangerGeometry
        The exchanger.
    sections : int
        Polygon segments per tube circle.
    equal_area : bool
        Use equal-area polygons for the tubes (True) rather than inscribed ones.

    Returns
    -------
    trimesh.Trimesh
        Outward normals (pointing out of the particle space, into the walls).
    """
    m3d = _manifold3d()
    # Work in mm: CrossSection snaps coordinates to a fixed absolute precision (~1e-8 units).
    contours = [1000.0 * c for c in cross_section_contours(geom, sections, equal_area)]
    # The Positive fill rule makes the clockwise tube contours holes. manifold3d 4 dropped the
    # FillRule argument and always fills Positive; 3.x takes it explicitly (its default is the same).
    fill_rule = getattr(m3d, "FillRule", None)
    section = m3d.CrossSection(contours) if fill_rule is None else m3d.CrossSection(contours, fill_rule.Positive)
    mesh = section.extrude(1000.0 * geom.depth).to_mesh64()
    uvw = np.asarray(mesh.vert_properties, dtype=float)[:, :3] / 1000.0
    # Local (u, v, w) = (x, z, extrusion). (u, v, w) -> (u, D - w, v) is a proper rotation plus a shift,
    # so the outward orientation survives.
    verts = np.column_stack([uvw[:, 0], geom.depth - uvw[:, 2], uvw[:, 1]])
    out = trimesh.Trimesh(verts, np.asarray(mesh.tri_verts, dtype=np.int64), process=True)
    if out.volume < 0.0:  # defensive: keep outward normals whatever the library's convention
        out.invert()
    return out


def mesh_volume(geom: ExchangerGeometry, sections: int = 128, equal_area: bool = True) -> float:
    """Volume [m^3] of :func:`fluid_mesh`; compare with ``geom.free_volume()``."""
    return float(fluid_mesh(geom, sections, equal_area).volume)


def wall_mesh(geom: ExchangerGeometry, sections: int = 128, include_front: bool = True) -> trimesh.Trimesh:
    """Surface mesh of the walls and tubes that bound the particle space (open top, open slot).

    It is the boundary of :func:`fluid_mesh` without the top opening and without the slot aperture;
    where the slot is shorter than the depth, the solid floor strips beside it are added. Normals point
    into the particle space. ``include_front=False`` drops the glass wall (y = 0), for looking in.
    """
    fm = fluid_mesh(geom, sections)
    centers = fm.triangles_center
    normals = fm.face_normals
    tol = 1e-9 * max(geom.width, geom.height, geom.depth)
    drop = (normals[:, 2] > 0.5) & (np.abs(centers[:, 2] - geom.height) < tol)  # top opening
    drop |= (normals[:, 2] < -0.5) & (np.abs(centers[:, 2]) < tol)  # slot plane between the slot edges
    if not include_front:
        drop |= (normals[:, 1] < -0.5) & (np.abs(centers[:, 1]) < tol)
    parts = [trimesh.Trimesh(fm.vertices, fm.faces[~drop], process=True)]
    xl, xr = geom.slot_edges
    strip = 0.5 * (geom.depth - geom.outlet_depth)
    if strip > tol:
        for y0 in (0.0, geom.depth - strip):
            v = np.array([[xl, y0, 0.0], [xr, y0, 0.0], [xr, y0 + strip, 0.0], [xl, y0 + strip, 0.0]])
            parts.append(trimesh.Trimesh(v, [[0, 2, 1], [0, 3, 2]], process=False))  # outward = -z
    walls = trimesh.util.concatenate(parts)
    walls.invert()  # normals into the particle space
    return walls


def export_stl(geom: ExchangerGeometry, path: str | Path, sections: int = 128) -> Path:
    """Write an STL of the walls and tubes (in metres) to ``path``; return the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    wall_mesh(geom, sections).export(path, file_type="stl")
    return path
