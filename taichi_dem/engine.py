"""The arrays and kernels of a Simulation, kept for the next Simulation of the same shape.

Taichi instantiates the kernels of a ``data_oriented`` object for that object and the fields it holds: a
new Simulation with new arrays runs Taichi's front end for every kernel again (seconds), even where the
offline cache spares the machine-code step. So the parts of a Simulation that hold arrays and kernels
(particle state, walls, pair constants, gravity, contact laws, step, schedule, neighbour grid) are an
:class:`Engine`, held in a pool by its *shape*: everything that its kernels read as a compile-time constant
or that sizes an array (:func:`shape_key`). A new Simulation borrows a free engine of its shape, or makes
one; it is free again once that Simulation is gone (garbage collected), never while it lives.

A borrowed engine is reset before use: every particle slot zeroed, the walls, pair constants, wall
materials and gravity written anew, accumulators, discharge log, flags and chunks cleared, the neighbour
grid emptied with the new skin. Every value a kernel reads that can differ between two Simulations of one
shape is a field (time step, gravity, skin, material pair constants, wall geometry, gate states) or a
kernel argument, so a run on a reused engine gives the bits of a run on a new one. The neighbour grid keeps
the largest pair pool and cell arrays it had (they grow when a build needs more; their size changes no
result). The heat-transfer pass (``thermal``) is made anew for each Simulation.

The pool belongs to the Taichi runtime: :func:`taichi_dem.runtime.reset` (and a re-initialisation) empties it.
"""

import gc
import threading
import weakref

import numpy as np
import taichi as ti

from taichi_dem import runtime
from taichi_dem.contact.forces import ContactForces
from taichi_dem.contact.params import fill_pair_field, pair_params_type
from taichi_dem.neighbors import NeighborGrid
from taichi_dem.schedule import Schedule
from taichi_dem.state import ParticleState
from taichi_dem.step import Step
from taichi_dem.walls.wallset import WallSet


def shape_key(precision: str, capacity: int, wall_counts: tuple, n_materials: int, contact_model: str,
              rolling_model: str, execution: str, workers: int, chunks: int, atomic: bool) -> tuple:
    """What makes two Simulations' kernels the same: array sizes and the kernels' compile-time constants.

    ``capacity`` sizes the particle arrays and bounds the discharge log; ``wall_counts`` (planes, cylinders,
    slots) are loop bounds and id ranges of the wall kernels; ``n_materials`` sizes the pair table; the
    laws are compiled in; ``execution`` picks the launches and serialises the builds; ``workers`` is the
    spin barrier's count; ``chunks`` and ``atomic`` fix the accumulators and the force sums' order."""
    return (precision, int(capacity), tuple(int(c) for c in wall_counts), int(n_materials), contact_model,
            rolling_model, execution, int(workers), int(chunks), bool(atomic))


@ti.kernel
def _write_constants(wall_material: ti.template(), gravity: ti.template(), mats: ti.types.ndarray(),
                     g: ti.types.ndarray()):
    # one kernel for both: written from Python, each element would compile an accessor kernel of its own
    for k in range(wall_material.shape[0]):
        wall_material[k] = mats[k]
    gravity[None] = ti.Vector([g[0], g[1], g[2]])


class Engine:
    """The field-owning parts of one Simulation shape (see the module docstring)."""

    def __init__(self, key: tuple, walls: list, material_index: dict, fp, capacity: int, n_materials: int,
                 contact_model: str, rolling_model: str, execution: str, workers: int, chunks: int,
                 atomic: bool):
        self.key = key
        self.generation = runtime.generation()
        self.fp = fp
        self.serial = execution == "serial"
        self.particles = ParticleState(capacity, fp)
        self.walls = WallSet(walls, material_index, fp)
        self.pair = pair_params_type(fp).field(shape=(n_materials, n_materials))
        self.wall_material = ti.field(ti.i32, shape=max(1, self.walls.count))
        self.gravity = ti.Vector.field(3, fp, shape=())
        self.forces = ContactForces(self.particles, self.walls, self.pair, self.wall_material,
                                    contact_model, rolling_model)
        split = ti.field(ti.i32, shape=chunks + 1)  # chunk k: particles split[k] .. split[k+1]
        self.step = Step(self.particles, self.walls, self.forces, self.gravity, chunks, atomic, split, fp)
        self.schedule = Schedule(self.step, execution, workers, fp)
        self.grid: NeighborGrid | None = None

    def reset(self, walls: list, table, gravity) -> None:
        """Make the engine as new for a Simulation of ``walls``, material ``table`` and ``gravity``."""
        self.particles.reset()
        self.walls.load(walls, table.index)
        fill_pair_field(self.pair, table)
        mats = np.zeros(self.wall_material.shape[0], np.int32)
        mats[: self.walls.count] = self.walls.materials
        g = np.asarray(gravity, np.float32 if self.fp == ti.f32 else np.float64)
        _write_constants(self.wall_material, self.gravity, mats, g)
        self.step.reset()
        self.schedule.reset()

    def neighbor_grid(self, skin: float, max_neighbors: int) -> NeighborGrid:
        """The engine's neighbour grid, emptied, with this skin (made at the first call)."""
        if self.grid is None:
            self.grid = NeighborGrid(self.particles, self.walls, self.fp, skin, max_neighbors, serial=self.serial)
        else:
            self.grid.reset(skin, max_neighbors)
        return self.grid


class _Pool:
    """Engines by shape key; each either free or lent to one living Simulation."""

    def __init__(self):
        self._lock = threading.Lock()
        self._generation = None
        self._free: dict[tuple, list[Engine]] = {}
        self._lent: dict[tuple, int] = {}
        self.made = 0  # engines made in this runtime
        self.reused = 0  # engines lent again

    def _current(self) -> None:
        g = runtime.generation()
        if g != self._generation:  # a new runtime: the arrays of the old one are gone
            self._free.clear()
            self._lent.clear()
            self._generation = g
            self.made = self.reused = 0

    def borrow(self, owner, key: tuple, make) -> Engine:
        """A free engine of ``key`` (else ``make()``), lent to ``owner`` until it is garbage collected."""
        with self._lock:
            self._current()
            busy = not self._free.get(key) and self._lent.get(key)
        if busy:
            gc.collect()  # a dropped Simulation in a reference cycle gives its engine back now
        with self._lock:
            self._current()
            free = self._free.get(key)
            engine = free.pop() if free else None
            if engine is not None:
                self.reused += 1
                self._lent[key] = self._lent.get(key, 0) + 1
        if engine is None:
            engine = make()
            with self._lock:
                self._current()
                self.made += 1
                self._lent[key] = self._lent.get(key, 0) + 1
        weakref.finalize(owner, self._give_back, engine).atexit = False
        return engine

    def _give_back(self, engine: Engine) -> None:
        with self._lock:
            if engine.generation != self._generation:
                return
            self._lent[engine.key] -= 1
            self._free.setdefault(engine.key, []).append(engine)

    def counts(self) -> dict:
        """Engines made and lent again in this runtime, and how many are free and lent now."""
        with self._lock:
            self._current()
            return {"made": self.made, "reused": self.reused, "free": sum(len(v) for v in self._free.values()),
                    "lent": sum(self._lent.values())}


POOL = _Pool()


def counts() -> dict:
    """Engines of this runtime: ``made``, ``reused`` (lent again), ``free`` and ``lent`` now."""
    return POOL.counts()
