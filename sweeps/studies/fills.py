"""Settled fills kept for the discharges of one process that start from them (``run.start_from``).

A discharge through a slot wider than the apparatus' own (a second width of a measurement set) starts
from the fill made over the apparatus' own slot (:func:`sweeps.studies.experiments.run_discharge`): the
fill is taken with the gate shut; widening the slot moves the wedge walls' lower ends outward, which opens
a gap at the lips under the particles resting there (it never cuts into them), and the second width then
costs only its discharge and shares the first one's realisation of the bed. Its result is the same whether
the fill comes from the discharge over the apparatus' own slot run just before (which keeps its
``fill.npz`` here) or is made anew (a fill without a discharge): the key holds everything the fill depends
on (geometry, particles, model, wall materials, the slot it is made over, the run's fill and settling
settings, the seed) and nothing else.

The fills live in one temporary folder per process, removed at exit; the newest :data:`KEEP` are kept
(a full-scale fill is a few MB).
"""

from __future__ import annotations

import atexit
import dataclasses
import hashlib
import json
import shutil
import tempfile
from collections import OrderedDict
from pathlib import Path

#: fills kept per process, newest first
KEEP = 8

#: run settings that act only after the gate opens: left out of a fill's key
DISCHARGE_ONLY = frozenset({"discharge_s", "outlet_width_mm", "recycle", "jam_time_s"})

_root: tempfile.TemporaryDirectory | None = None
_index: OrderedDict[str, Path] = OrderedDict()


def key(geometry: str, run: dict, particles, model, materials) -> str:
    """The key of a fill.

    Parameters
    ----------
    geometry : str
        A preset name, or the text of a geometry file.
    run : dict
        The run's ``[run]`` settings and the slot width the fill is made over; those in
        :data:`DISCHARGE_ONLY` are left out.
    particles, model, materials : dataclasses
        ``ParticlesConfig``, ``ModelConfig``, ``MaterialsConfig``.

    Returns
    -------
    str
        20 hex digits.
    """
    blob = {"geometry": geometry, "run": {k: v for k, v in run.items() if k not in DISCHARGE_ONLY},
            "particles": dataclasses.asdict(particles), "model": dataclasses.asdict(model),
            "materials": dataclasses.asdict(materials)}
    return hashlib.sha256(json.dumps(blob, sort_keys=True, default=str).encode()).hexdigest()[:20]


def get(k: str) -> Path | None:
    """The folder (``fill.npz`` and the ``config.toml`` that made it) of a kept fill, or None."""
    p = _index.get(k)
    if p is None or not (p / "fill.npz").is_file():
        return None
    _index.move_to_end(k)
    return p


def put(k: str, run_dir: Path, geometry_file: Path | None = None) -> Path:
    """Keep the fill of the run in ``run_dir`` (its ``fill.npz`` and ``config.toml``) under key ``k``;
    returns the folder it is kept in. ``geometry_file``: a geometry file that goes with the run (a geometry
    block written into its folder), kept with it and named by the kept config instead."""
    global _root
    if _root is None:
        _root = tempfile.TemporaryDirectory(prefix="tdem_fills_")
        atexit.register(_root.cleanup)
    run_dir, dest = Path(run_dir), Path(_root.name) / k
    dest.mkdir(exist_ok=True)
    shutil.copyfile(run_dir / "fill.npz", dest / "fill.npz")
    config = (run_dir / "config.toml").read_text()
    if geometry_file is not None:
        shutil.copyfile(geometry_file, dest / "geometry.toml")
        config = config.replace(f'"{geometry_file}"', f'"{dest / "geometry.toml"}"')
    (dest / "config.toml").write_text(config)
    _index[k] = dest
    _index.move_to_end(k)
    while len(_index) > KEEP:
        _, old = _index.popitem(last=False)
        shutil.rmtree(old, ignore_errors=True)
    return dest


def clear() -> None:
    """Forget every kept fill (the next discharge at another width makes its own)."""
    while _index:
        _, old = _index.popitem()
        shutil.rmtree(old, ignore_errors=True)
