"""Particle snapshots for ParaView: one VTK unstructured grid (``.vtu``, written by meshio) per snapshot and a
collection file (``.pvd``) that lists them with their simulated times, so ParaView opens a run as one time
series (File > Open ``particles.pvd``).

The collection is rewritten after every snapshot, to a temporary name then renamed, so it is valid at any
moment: a run killed midway leaves a collection of the snapshots it wrote. :meth:`VtkSeries.truncate` drops
the snapshots after a time (a run resumed from an earlier checkpoint writes them again).
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np


def read_pvd(path) -> list[tuple[float, str]]:
    """(time [s], file name relative to the collection) of each data set of a ``.pvd`` collection."""
    root = ET.parse(path).getroot()
    return [(float(ds.get("timestep")), ds.get("file")) for ds in root.iter("DataSet")]


def write_pvd(path, entries) -> None:
    """Write a ``.pvd`` collection of (time [s], file name) entries, atomically."""
    path = Path(path)
    root = ET.Element("VTKFile", type="Collection", version="0.1", byte_order="LittleEndian")
    coll = ET.SubElement(root, "Collection")
    for t, name in entries:
        ET.SubElement(coll, "DataSet", timestep=repr(float(t)), group="", part="0", file=name)
    ET.indent(root)
    tmp = path.with_name(f".{path.name}.tmp")
    ET.ElementTree(root).write(tmp, encoding="utf-8", xml_declaration=True)
    os.replace(tmp, path)


class VtkSeries:
    """The snapshots of one run in ``folder``: ``<stem>_00000.vtu``, ... and ``<stem>.pvd``.

    An existing collection in the folder is continued.
    """

    def __init__(self, folder, stem: str = "particles"):
        self.dir = Path(folder)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.stem = stem
        self.pvd = self.dir / f"{stem}.pvd"
        self.entries: list[tuple[float, str]] = read_pvd(self.pvd) if self.pvd.exists() else []

    def write(self, t: float, points: np.ndarray, point_data: dict) -> Path:
        """Write one snapshot at simulated time ``t`` [s] (particles as VTK vertices) and list it."""
        import meshio

        name = f"{self.stem}_{len(self.entries):05d}.vtu"
        tmp = self.dir / f".{name}.tmp.vtu"
        cells = [("vertex", np.arange(len(points)).reshape(-1, 1))]
        meshio.write_points_cells(str(tmp), np.asarray(points, float), cells, point_data=point_data)
        os.replace(tmp, self.dir / name)
        self.entries.append((float(t), name))
        write_pvd(self.pvd, self.entries)
        return self.dir / name

    def truncate(self, t: float, tol: float = 1e-9) -> None:
        """Drop the snapshots after time ``t`` [s] (their files too)."""
        keep = [e for e in self.entries if e[0] <= t + tol]
        for _, name in self.entries[len(keep):]:
            (self.dir / name).unlink(missing_ok=True)
        self.entries = keep
        write_pvd(self.pvd, self.entries)
