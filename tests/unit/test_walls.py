"""Analytic walls: resting heights against Hertz statics, bounded planes, slot gate and discharge.

A sphere at rest under gravity on a wall sits at overlap δ = (m g / (4/3 E* √R))^{2/3}
(walls use R* = R, the flat-wall approximation of LIGGGHTS' primitive walls). Measured after 0.3 s
(f64): 2.5e-12 of δ on a plane, 1.1e-11 on a cylinder, 1e-11 inside a container; tolerance 1e-6
of δ (the rest state's residual oscillation is far below it; a 1e-6 change of E* moves δ by 7e-7).
"""

import math

import numpy as np
import pytest

from taichi_dem import Cylinder, Interaction, Material, Plane, Simulation, Slot
from taichi_dem.materials import effective_youngs

R, RHO, G = 0.002, 3628.0, 9.81
BEAD = Material("bead", RHO, 1e8, 0.28)
STEEL = Material("steel", 7800.0, 2e8, 0.30)
GLASS = Material("glass", 2500.0, 5e7, 0.22)
MASS = RHO * 4 / 3 * math.pi * R**3


def static_overlap(wall_mat, g=G):
    return (MASS * g / (4 / 3 * effective_youngs(BEAD, wall_mat) * math.sqrt(R))) ** (2 / 3)


def make(walls, **kw):
    inter = [Interaction("bead", "bead", 0.3, 0.5), Interaction("bead", "steel", 0.3, 0.5, 0.05),
             Interaction("bead", "glass", 0.3, 0.3, 0.05)]
    return Simulation([BEAD, STEEL, GLASS], inter, walls=walls, capacity=4, precision="f64", **kw)


def test_rests_on_plane_at_hertz_overlap():
    sim = make([Plane((0, 0, 0), (0, 0, 1), "steel")])
    sim.add_particles([[0, 0, R * 1.01]], R, "bead")
    sim.run(duration=0.3)
    z = sim.state()["position"][0, 2]
    assert R - z == pytest.approx(static_overlap(STEEL), rel=1e-6)


def test_rests_on_tilted_cylinder_with_its_own_material():
    axis = np.array([1.0, 1.0, 0.0]) / math.sqrt(2)  # horizontal but not along a grid axis
    sim = make([Cylinder((0, 0, 0), axis, 0.0254, 0.08, "glass", name="tube")])
    sim.add_particles([[0, 0, 0.0254 + R * 1.01]], R, "bead")
    sim.run(duration=0.3)
    p = sim.state()["position"][0]
    assert abs(p[0]) < 1e-9 and abs(p[1]) < 1e-9
    assert 0.0254 + R - p[2] == pytest.approx(static_overlap(GLASS), rel=1e-6)


@pytest.mark.parametrize("end", [1, -1])
def test_rests_on_each_end_disc_of_a_cylinder(end):
    # gravity along the axis presses the sphere onto one flat end of a finite solid cylinder (the
    # nearest point on an end disc, off its axis), so δ is the flat-wall Hertz overlap
    sim = make([Cylinder((0, 0, 0), (0, 0, 1), 0.01, 0.02, "steel")], gravity=(0, 0, -end * G))
    sim.add_particles([[0.004, 0.0, end * (0.01 + R * 1.01)]], R, "bead")
    sim.run(duration=0.3)
    z = sim.state()["position"][0, 2]
    assert end * z - 0.01 == pytest.approx(R - static_overlap(STEEL), rel=1e-6)


def test_particle_inside_container_cylinder_rests_on_its_wall():
    # gravity along −x presses the sphere onto the inside of a vertical pot of radius 20 mm
    sim = make([Cylinder((0, 0, 0), (0, 0, 1), 0.02, 0.05, "steel", inside=True)], gravity=(-G, 0, 0))
    sim.add_particles([[-0.02 + R * 1.01, 0, 0]], R, "bead")
    sim.run(duration=0.3)
    x = sim.state()["position"][0, 0]
    assert x - (-0.02 + R) == pytest.approx(-static_overlap(STEEL), rel=1e-6)


def test_bounded_plane_holds_inside_and_lets_pass_outside():
    rect = Plane((0, 0, 0), (0, 0, 1), "steel", u_axis=(1, 0, 0), half_size=(0.01, 0.01))
    sim = make([rect])
    sim.add_particles([[0.005, 0, R * 1.01], [0.015, 0, R * 1.01]], R, "bead")
    sim.run(duration=0.2)
    z = sim.state()["position"][:2, 2]
    assert R - z[0] == pytest.approx(static_overlap(STEEL), rel=1e-6)
    assert z[1] < -0.1  # missed the rectangle: free fall, ½ g t² ≈ 0.2 m


def test_slot_gate_holds_then_discharges_and_reports():
    walls = [Slot((0, 0, 0), (0, 0, 1), (1, 0, 0), 0.012, 0.012, "steel", name="outlet", floor=False)]
    sim = make(walls)
    idx = sim.add_particles([[0, 0, R * 1.01]], R, "bead", tag=7)
    sim.run(duration=0.1)
    assert R - sim.state()["position"][0, 2] == pytest.approx(static_overlap(STEEL), rel=1e-6)
    assert len(sim.discharged()) == 0
    t_open = sim.time
    sim.set_gate("outlet", open=True)
    sim.run(duration=0.1)
    out = sim.discharged()
    assert len(out) == 1 and out["id"][0] == idx[0] and out["tag"][0] == 7
    assert out["mass"][0] == pytest.approx(MASS, rel=1e-12)
    # discharged when the centre is 2 R below the plane: a free fall of 3 R − δ from rest
    drop = 3 * R - static_overlap(STEEL)
    assert out["time"][0] - t_open == pytest.approx(math.sqrt(2 * drop / G), abs=2 * sim.dt)
    assert not sim.state()["active"][idx[0]]


def test_slot_floor_outside_aperture_is_solid():
    walls = [Slot((0, 0, 0), (0, 0, 1), (1, 0, 0), 0.012, 0.012, "steel", open=True, floor=True)]
    sim = make(walls)
    sim.add_particles([[0.02, 0, R * 1.01], [0.0, 0.0, R * 1.01]], R, "bead")
    sim.run(duration=0.2)
    s = sim.state()
    assert R - s["position"][0, 2] == pytest.approx(static_overlap(STEEL), rel=1e-6)
    assert not s["active"][1] and len(sim.discharged()) == 1


def test_cohesion_deepens_resting_overlap_as_sjkr_predicts():
    # m g + k_c π R δ = 4/3 E* √R δ^{3/2}  (Hertz + simplified-JKR attraction), solved for δ
    from scipy.optimize import brentq

    k_c = 2e5  # J/m3
    sim = Simulation([BEAD, STEEL], [Interaction("bead", "bead", 0.3, 0.5),
                                     Interaction("bead", "steel", 0.3, 0.5, 0.05, cohesion=k_c)],
                     walls=[Plane((0, 0, 0), (0, 0, 1), "steel")], capacity=1, precision="f64")
    sim.add_particles([[0, 0, R * 1.01]], R, "bead")
    sim.run(duration=0.3)
    e = effective_youngs(BEAD, STEEL)
    delta = brentq(lambda d: 4 / 3 * e * math.sqrt(R) * d**1.5 - MASS * G - k_c * math.pi * R * d, 1e-12, 1e-3)
    assert delta > 1.2 * static_overlap(STEEL)  # the attraction matters at this k_c
    assert R - sim.state()["position"][0, 2] == pytest.approx(delta, rel=0.01)
