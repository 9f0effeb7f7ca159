"""Oblique sphere–plane impact, Chung & Ooi (2011) test 4: 3.9 m/s, μ = 0.092, e = 0.98.

Rigid-body theory with Coulomb friction: the contact slides throughout when
tan θ > 3.5 μ (1 + e) (θ from the normal; ≈ 32.5° here); then the tangential restitution
is e_t = v_t'/v_t = 1 − μ (1 + e)/tan θ and the rebound spin ω' R = 2.5 μ (1 + e) v_n.
Below the transition the tangential impulse stays under the Coulomb bound, so e_t exceeds
that formula; for any impulse ω' R = 2.5 (v_t − v_t') (angular impulse = R × linear impulse).
"""

import math

import pytest

from taichi_dem import Interaction, Material, Plane, Simulation

MU, E, V, R = 0.092, 0.98, 3.9, 0.0025


@pytest.fixture
def sim():
    mat = Material("al_oxide", 4000.0, 380e9, 0.23)
    rigid = Material("rigid", 1000.0, 380e15, 0.23)
    return Simulation([mat, rigid], [Interaction("al_oxide", "al_oxide", E, MU),
                                     Interaction("al_oxide", "rigid", E, MU)],
                      walls=[Plane((0, 0, 0), (0, 0, 1), "rigid")], gravity=(0, 0, 0), dt=2e-8,
                      capacity=1, precision="f64", rolling_model="none")


def rebound(sim, theta_deg):
    t = math.radians(theta_deg)
    vn, vt = V * math.cos(t), V * math.sin(t)
    idx = sim.add_particles([[0, 0, R + 1e-7]], R, "al_oxide", velocity=[[vt, 0, -vn]])
    sim.run(steps=2000)  # contact ≈ 700 steps, then free flight
    i = int(idx[0])
    v, w = sim.particles.vel[i].to_numpy(), sim.particles.omega[i].to_numpy()
    sim.remove_particles(idx)
    return v[0] / vt, w[1] * R / vt, v[2] / vn, t


def test_gross_sliding_regime(sim):
    for theta in (35, 45, 60, 80):
        e_t, spin, e_n, t = rebound(sim, theta)
        assert e_n == pytest.approx(E, rel=0.01)
        assert e_t == pytest.approx(1 - MU * (1 + E) / math.tan(t), rel=0.03), theta
        assert spin == pytest.approx(2.5 * MU * (1 + E) / math.tan(t), rel=0.03), theta


def test_sticking_regime(sim):
    for theta in (5, 10, 20):
        e_t, spin, _, t = rebound(sim, theta)
        assert e_t > 1 - MU * (1 + E) / math.tan(t) + 0.05, theta  # below the Coulomb bound
        assert spin == pytest.approx(2.5 * (1 - e_t), rel=0.01), theta
