"""The wall count is bounded by the pool's key range (wall id − WALL_KEY < 0): the last wall of the
largest set still acts, and one more is refused with the limit in the message."""

import math

import pytest

from taichi_dem import Interaction, Material, Plane, Simulation
from taichi_dem.errors import ConfigError
from taichi_dem.materials import effective_youngs
from taichi_dem.simulation import MAX_WALLS

R, RHO, G = 0.002, 3628.0, 9.81
BEAD = Material("bead", RHO, 1e8, 0.28)
STEEL = Material("steel", 7800.0, 2e8, 0.30)


def walls(n):
    # n - 1 bounded plates far away, then the floor the sphere rests on (the highest wall id)
    far = [Plane((1.0 + 0.01 * k, 0, 0), (0, 0, 1), "steel", u_axis=(1, 0, 0), half_size=(0.001, 0.001))
           for k in range(n - 1)]
    return far + [Plane((0, 0, 0), (0, 0, 1), "steel", u_axis=(1, 0, 0), half_size=(0.1, 0.1))]


def make(n):
    return Simulation([BEAD, STEEL], [Interaction("bead", "bead", 0.3, 0.5), Interaction("bead", "steel", 0.3, 0.5)],
                      walls=walls(n), capacity=1, precision="f64")


def test_the_last_of_max_walls_holds_a_sphere_at_its_hertz_overlap():
    sim = make(MAX_WALLS)
    sim.add_particles([[0, 0, R * 1.01]], R, "bead")
    sim.run(duration=0.2)
    delta = (RHO * 4 / 3 * math.pi * R**3 * G / (4 / 3 * effective_youngs(BEAD, STEEL) * math.sqrt(R))) ** (2 / 3)
    assert R - sim.state()["position"][0, 2] == pytest.approx(delta, rel=0.01)


def test_one_wall_more_is_refused_naming_the_limit():
    with pytest.raises(ConfigError, match=f"at most {MAX_WALLS} walls"):
        make(MAX_WALLS + 1)
