"""Shared test fixtures.

Every test starts with a fresh Taichi runtime: kernels compiled by earlier tests are then
loaded from Taichi's offline cache instead of being compiled again for each new Simulation.
"""

import numpy as np
import pytest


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
