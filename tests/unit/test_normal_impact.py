"""Normal impacts against Hertz theory: Chung & Ooi (2011) tests 1, 2 and 3.

Hertz (see Johnson, Contact Mechanics, §11.4) for a collision at relative normal speed v:
    δ_max = (15 m* v² / (16 E* √R*))^{2/5},  F_max = 4/3 E* √R* δ_max^{3/2},
    t_c = 2.87 (m*² / (R* E*² v))^{1/5}.
Tests 1 and 2 at a step of t_c/1000: measured errors of δ_max and F_max ≤ 1.1e-6 (tolerance 1e-5);
t_c is counted in whole steps, so it is off by up to one step, 1e-3 (tolerance 2e-3, two steps); the
elastic rebound speed 1e-8 (tolerance 1e-6). Test 3 at t_c/2000: the damping force uses the
half-step velocity, a first-order error, largest at the strongest damping (e = 0.1: 1.25e-3, 4× that
at t_c/500); tolerance 2.5e-3.
"""

import math

import numpy as np
import pytest

from taichi_dem import Interaction, Material, Plane, Simulation
from taichi_dem.materials import effective_youngs
from tests.conftest import record

RIGID = 1e6  # a "rigid" wall: E_wall = 1e6 × E_particle (its compliance is 1e-6 of the particle's)


def hertz(m_star, r_star, e_star, v):
    d_max = (15 * m_star * v**2 / (16 * e_star * math.sqrt(r_star))) ** 0.4
    f_max = 4 / 3 * e_star * math.sqrt(r_star) * d_max**1.5
    t_c = 2.87 * (m_star**2 / (r_star * e_star**2 * v)) ** 0.2
    return d_max, f_max, t_c


def sphere_mass(rho, r):
    return rho * 4 / 3 * math.pi * r**3


@pytest.mark.parametrize(
    "mat",
    [Material("glass", 2800.0, 48e9, 0.20), Material("limestone", 2500.0, 20e9, 0.25)],
    ids=lambda m: m.name,
)
def test_chung_ooi_1_sphere_sphere(mat):
    r, v = 0.01, 10.0
    m = sphere_mass(mat.density, r)
    d_max, f_max, t_c = hertz(m / 2, r / 2, effective_youngs(mat, mat), 2 * v)
    sim = Simulation([mat], [Interaction(mat.name, mat.name, 1.0, 0.0)], gravity=(0, 0, 0),
                     dt=t_c / 1000, capacity=2, precision="f64")
    sim.add_particles([[0, 0, 0], [2 * r + 1e-5, 0, 0]], r, mat.name, velocity=[[v, 0, 0], [-v, 0, 0]])
    data = record(sim, 1400, lambda s: (
        2 * r - np.linalg.norm(s.particles.pos[1].to_numpy() - s.particles.pos[0].to_numpy()),
        np.linalg.norm(s.particles.force[0].to_numpy())))
    overlap, force = data[:, 0], data[:, 1]
    assert overlap.max() == pytest.approx(d_max, rel=1e-5)
    assert force.max() == pytest.approx(f_max, rel=1e-5)
    assert np.count_nonzero(overlap > 0) * sim.dt == pytest.approx(t_c, rel=2e-3)


@pytest.mark.parametrize(
    "mat",
    [Material("al_alloy", 2699.0, 70e9, 0.30), Material("mg_alloy", 1800.0, 40e9, 0.35)],
    ids=lambda m: m.name,
)
def test_chung_ooi_2_sphere_rigid_plane(mat):
    r, v = 0.1, 0.2
    wall = Material("rigid", 1000.0, mat.youngs_modulus * RIGID, mat.poisson)
    m = sphere_mass(mat.density, r)
    d_max, f_max, t_c = hertz(m, r, effective_youngs(mat, wall), v)
    sim = Simulation([mat, wall], [Interaction(mat.name, mat.name, 1.0, 0.0),
                                   Interaction(mat.name, "rigid", 1.0, 0.0)],
                     walls=[Plane((0, 0, 0), (0, 0, 1), "rigid")], gravity=(0, 0, 0),
                     dt=t_c / 1000, capacity=1, precision="f64")
    sim.add_particles([[0, 0, r + 1e-6]], r, mat.name, velocity=[[0, 0, -v]])
    data = record(sim, 1300, lambda s: (r - s.particles.pos[0].to_numpy()[2],
                                        np.linalg.norm(s.particles.force[0].to_numpy())))
    overlap, force = data[:, 0], data[:, 1]
    assert overlap.max() == pytest.approx(d_max, rel=1e-5)
    assert force.max() == pytest.approx(f_max, rel=1e-5)
    assert np.count_nonzero(overlap > 0) * sim.dt == pytest.approx(t_c, rel=2e-3)
    assert sim.particles.vel[0].to_numpy()[2] == pytest.approx(v, rel=1e-6)  # e = 1: elastic


@pytest.mark.parametrize(
    "mat",
    [Material("al_oxide", 4000.0, 380e9, 0.23), Material("cast_iron", 7000.0, 100e9, 0.25)],
    ids=lambda m: m.name,
)
def test_chung_ooi_3_restitution_recovered(mat):
    r, v = 0.0025, 3.9
    wall = Material("rigid", 1000.0, mat.youngs_modulus * RIGID, mat.poisson)
    m = sphere_mass(mat.density, r)
    _, _, t_c = hertz(m, r, effective_youngs(mat, wall), v)
    sim = Simulation([mat, wall], [Interaction(mat.name, mat.name, 0.5, 0.0),
                                   Interaction(mat.name, "rigid", 0.5, 0.0)],
                     walls=[Plane((0, 0, 0), (0, 0, 1), "rigid")], gravity=(0, 0, 0),
                     dt=t_c / 2000, capacity=1, precision="f64")
    for e in (0.1, 0.3, 0.5, 0.7, 0.9):
        sim.set_interaction(Interaction(mat.name, "rigid", e, 0.0))
        idx = sim.add_particles([[0, 0, r + 1e-6]], r, mat.name, velocity=[[0, 0, -v]])
        sim.run(steps=6000)  # contact lasts < 2000 steps; the sphere is then in free flight
        v_out = sim.particles.vel[int(idx[0])].to_numpy()[2]
        assert v_out / v == pytest.approx(e, rel=2.5e-3), f"e = {e}"
        sim.remove_particles(idx)
