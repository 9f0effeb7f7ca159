"""Collisions conserve momentum; elastic frictionless ones conserve kinetic energy.

Kinetic energy here is translational plus rotational, ½ m v² + ½ (2/5 m r²) ω², computed from the
state (not by the engine's own ``kinetic_energy``, which is checked against it).
"""

import numpy as np
import pytest

from taichi_dem import Interaction, Material, Simulation

MAT = Material("glass", 2800.0, 48e9, 0.20)


def momenta(sim):
    s = sim.state()
    a = s["active"]
    m, x, v, w = s["mass"][a], s["position"][a], s["velocity"][a], s["angular_velocity"][a]
    inertia = 0.4 * m * s["radius"][a] ** 2
    p = (m[:, None] * v).sum(0)
    ang = (m[:, None] * np.cross(x, v)).sum(0) + (inertia[:, None] * w).sum(0)
    return p, ang


def kinetic_energy(sim):
    """(translational, rotational) kinetic energy of the active particles [J]."""
    s = sim.state()
    a = s["active"]
    m, r = s["mass"][a], s["radius"][a]
    return (0.5 * float(np.sum(m * np.sum(s["velocity"][a] ** 2, 1))),
            0.5 * float(np.sum(0.4 * m * r**2 * np.sum(s["angular_velocity"][a] ** 2, 1))))


@pytest.mark.parametrize("rolling", ["epsd", "constant_torque"])
def test_oblique_polydisperse_collision_conserves_momentum(rolling):
    # unequal spheres, off-centre impact with friction, damping and rolling resistance
    sim = Simulation([MAT], [Interaction("glass", "glass", 0.6, 0.4, 0.05)], gravity=(0, 0, 0),
                     dt=2e-8, capacity=2, precision="f64", rolling_model=rolling)
    sim.add_particles([[0, 0, 0], [0.0152, 0.006, 0.002]], [0.01, 0.006], "glass",
                      velocity=[[3, 0.5, 0], [-4, 0, 0.3]], angular_velocity=[[0, 0, 200], [50, -30, 0]])
    p0, l0 = momenta(sim)
    k0 = sum(kinetic_energy(sim))
    assert kinetic_energy(sim)[1] > 0.05 * k0  # the spins carry a share worth counting
    sim.run(steps=6000)
    p1, l1 = momenta(sim)
    scale_p = np.abs(sim.state()["mass"][:2]).sum() * 5.0
    assert np.allclose(p1, p0, atol=1e-10 * scale_p)
    assert np.allclose(l1, l0, atol=1e-9 * scale_p * 0.02)
    k1 = sum(kinetic_energy(sim))
    assert k1 < 0.99 * k0  # the collision did happen and dissipated, rotation counted
    assert sim.kinetic_energy() == pytest.approx(k1, rel=1e-12)


def test_elastic_frictionless_collision_conserves_energy():
    sim = Simulation([MAT], [Interaction("glass", "glass", 1.0, 0.0)], gravity=(0, 0, 0),
                     dt=2e-8, capacity=2, precision="f64")
    sim.add_particles([[0, 0, 0], [0.0162, 0.004, 0.0]], [0.01, 0.006], "glass",
                      velocity=[[3, 0, 0], [-4, 0, 0]])
    k0 = sum(kinetic_energy(sim))
    sim.run(steps=15000)  # contact at ≈ 0.1 ms, lasting ≈ 0.05 ms; 0.3 ms in all
    v = sim.state()["velocity"][:2]
    assert not np.allclose(v[0], [3, 0, 0])  # they collided
    trans, rot = kinetic_energy(sim)
    assert rot == 0.0  # frictionless: no torque
    assert trans + rot == pytest.approx(k0, rel=1e-6)
