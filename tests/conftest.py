"""Shared test fixtures.

Every test starts with a fresh Taichi runtime: kernels compiled by earlier tests are then
loaded from Taichi's offline cache instead of being compiled again for each new Simulation.
"""

import numpy as np
import pytest


@pytest.fixture(autouse=True, scope="session")
def private_run_store(tmp_path_factory):
    """The default run store (the user's cache) points into the session's temporary folder: tests neither
    read results stored by earlier sessions nor leave any behind."""
    mp = pytest.MonkeyPatch()
    mp.setenv("XDG_CACHE_HOME", str(tmp_path_factory.mktemp("cache")))
    yield
    mp.undo()


@pytest.fixture(autouse=True)
def fresh_taichi():
    from taichi_dem import runtime

    runtime.reset()
    yield


def record(sim, steps, probe):
    """Run ``steps`` steps one at a time and return ``np.array([probe(sim) for each step])``."""
    out = []
    sim.run(steps=steps, callback=lambda s: out.append(probe(s)), callback_interval=1)
    return np.array(out)


def outlet_box(rng, n, side, slot_half):
    """Beads of radius 0.8–1.2 mm on a jittered lattice of ``side`` × ``side`` columns, 2 mm above the
    floor of a box with four steel side walls and a closed square slot outlet of half-width
    ``slot_half`` [m] in its floor: (positions, radii, walls). Draws radii, then jitter, from rng."""
    from taichi_dem import Plane, Slot

    r = rng.uniform(0.0008, 0.0012, n)
    g = np.stack(np.meshgrid(np.arange(side), np.arange(side), np.arange(n // side**2 + 1), indexing="ij"),
                 -1).reshape(-1, 3)[:n]
    pos = (g + 0.5) * 0.0026 + rng.normal(0.0, 1e-4, (n, 3)) + [0.0, 0.0, 0.002]
    L = side * 0.0026
    walls = [Slot((L / 2, L / 2, 0.0), (0, 0, 1), (1, 0, 0), slot_half, slot_half, "steel", name="outlet"),
             Plane((0, 0, 0), (1, 0, 0), "steel"), Plane((L, 0, 0), (-1, 0, 0), "steel"),
             Plane((0, 0, 0), (0, 1, 0), "steel"), Plane((0, L, 0), (0, -1, 0), "steel")]
    return pos, r, walls
