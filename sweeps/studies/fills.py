"""Settled fills kept for the discharges of one process that start from them (``run.start_from``).

A discharge at an outlet width other than the apparatus' own starts from the fill made at the apparatus'
own width: the fill is taken with the gate shut, so the slot's width cannot change it beyond the lips,
and a second width then costs only its discharge. Its result is the same whether the fill comes from
the discharge at the nominal width run just before (which keeps its ``fill.npz`` here) or is made anew
(a fill without a discharge): the key holds everything the fill depends on (geometry, particles, model,
wall materials, the run's fill and settling settings, the seed) and nothing else.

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


def key(geometry, run: dict, particles, model, materials) -> str:
    """The key of a fill: ``geometry`` (a preset name or a geometry block), the run's settings (those in
    :data:`DISCHARGE_ONLY` left out) and the particles, model and wall materials (dataclasses)."""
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


def put(k: str, run_dir: Path) -> Path:
    """Keep the fill of the run in ``run_dir`` (its ``fill.npz`` and ``config.toml``) under key ``k``."""
    global _root
    if _root is None:
        _root = tempfile.TemporaryDirectory(prefix="tdem_fills_")
        atexit.register(_root.cleanup)
    dest = Path(_root.name) / k
    dest.mkdir(exist_ok=True)
    for name in ("fill.npz", "config.toml"):
        shutil.copyfile(Path(run_dir) / name, dest / name)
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
