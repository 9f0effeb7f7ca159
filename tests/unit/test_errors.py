"""Bad input gets a clear error naming the parameter and the limit; blow-ups stop the run."""

import math

import numpy as np
import pytest

from taichi_dem import Interaction, Material, Plane, Simulation, SimulationError
from taichi_dem.errors import ConfigError
from taichi_dem.materials import rayleigh_time_step

MAT = Material("bead", 3628.0, 1e8, 0.28)
STEEL = Material("steel", 7800.0, 2e8, 0.3)


def sim_with(**kw):
    args = dict(materials=[MAT, STEEL], interactions=[Interaction("bead", "bead", 0.5, 0.3),
                                                        Interaction("bead", "steel", 0.5, 0.3)],
                capacity=3, precision="f64")
    args.update(kw)
    return Simulation(**args)


def test_time_step_above_stable_limit_is_refused_with_the_limit():
    t_r = rayleigh_time_step(0.002, MAT)
    sim = sim_with(dt=0.6 * t_r)
    sim.add_particles([[0, 0, 0]], 0.002, "bead")
    with pytest.raises(ConfigError, match=r"dt = .* exceeds the stable limit 0.5 × Rayleigh") as e:
        sim.run(steps=1)
    assert f"{0.5 * t_r:.4g}" in str(e.value)


def test_default_time_step_is_fraction_of_rayleigh():
    sim = sim_with()
    sim.add_particles([[0, 0, 0]], [0.002], "bead")
    sim.run(steps=1)
    assert sim.dt == pytest.approx(0.2 * rayleigh_time_step(0.002, MAT), rel=1e-12)


def test_capacity_overflow_names_capacity():
    sim = sim_with()
    with pytest.raises(ConfigError, match="capacity = 3"):
        sim.add_particles(np.zeros((4, 3)), 0.002, "bead")


def test_missing_wall_interaction_and_unknown_model():
    glass = Material("glass", 2500.0, 5e7, 0.2)
    sim = sim_with(materials=[MAT, STEEL, glass], walls=[Plane((0, 0, 0), (0, 0, 1), "glass")])
    with pytest.raises(ConfigError, match=r"\('bead', 'glass'\)"):
        sim.add_particles([[0, 0, 0.01]], 0.002, "bead")
    with pytest.raises(ConfigError, match="rolling model 'cdt'.*constant_torque"):
        sim_with(rolling_model="cdt")


def test_nan_stops_the_run():
    sim = sim_with()
    sim.add_particles([[0, 0, 0]], 0.002, "bead")
    sim.run(steps=2)
    sim.particles.vel[0] = [math.nan, 0, 0]
    with pytest.raises(SimulationError, match="non-finite state .* particle 0"):
        sim.run(steps=10)


def test_escaped_particle_stops_the_run():
    sim = sim_with(domain=((-0.01, -0.01, -0.01), (0.01, 0.01, 0.01)), gravity=(0, 0, 0))
    sim.add_particles([[0, 0, 0]], 0.002, "bead", velocity=[[5.0, 0, 0]])
    with pytest.raises(SimulationError, match="particle 0 escaped the domain"):
        sim.run(duration=0.01)


def test_corner_particle_touches_every_wall():
    # wall contacts live in the growing pair pool: no per-particle limit to overflow
    walls = [Plane((0, 0, 0), (0, 0, 1), "steel"), Plane((0, 0, 0), (1, 0, 0), "steel")]
    sim = sim_with(walls=walls, gravity=(0, 0, 0))
    sim.add_particles([[0.0019, 0, 0.0019]], 0.002, "bead")  # in the corner: touches both
    sim.run(steps=1)
    f = sim.particles.force[0].to_numpy()
    assert f[0] > 0 and f[2] > 0
