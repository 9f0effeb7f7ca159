"""Oblique sphere–plane impact, Chung & Ooi (2011) test 4: 3.9 m/s, μ = 0.092, e = 0.98.

Gross sliding. Rigid-body theory with Coulomb friction: the contact slides throughout when
tan θ > 3.5 μ (1 + e) (θ from the normal; ≈ 32.5° here); then the tangential restitution
is e_t = v_t'/v_t = 1 − μ (1 + e)/tan θ and the rebound spin ω' R = 2.5 μ (1 + e) v_n.
Measured error 1e-5 (e_t) and 3e-4 (spin, the lever R − δ); tolerance 3e-3.

Sticking (2°, 5°, 10°, 20°), where the Mindlin stiffness S_t = 8 G* √(R δ) and the tangential
damping act and rigid-body theory has no answer: against ``tests/unit/impact_reference.py``, the
stated law integrated independently in numpy.

* Step for step: the reference run at the engine's own step and start is the same discrete law;
  measured agreement 2e-15 (f64 rounding). Tolerance 1e-9: far above rounding, far below any
  change of a term (halving the tangential damping moves the spin by 3e-3 at 20°, 10 % at 2°, and
  by 2-10 % at e = 0.5, which is run too).
* Converged: the slip at the start and end of the contact makes the step error first order (0.6 %
  in the spin at 2° at t_c/1500), so both the engine (t_c/1500, t_c/3000) and the reference
  (t_c/1000, t_c/2000) are extrapolated to Δt → 0 (Richardson, first order). Measured agreement
  ≤ 2.3e-5 (spin at 5°; un-extrapolated, the engine at t_c/1500 is 7e-3 off at 2°); tolerance 1e-4.
* Chung & Ooi test 4 trends: e_n = e at every angle; the rebound spin grows with θ through the
  sticking regime and falls with θ once sliding, so it peaks near the transition; at 20° e_t is
  below the rigid no-slip value 5/7 (the contact-point velocity reverses: the tangential spring
  gives back what it stored, Maw, Barber & Fawcett 1976) and above the sliding formula.
"""

import math

import numpy as np
import pytest

from taichi_dem import Interaction, Material, Plane, Simulation
from tests.unit.impact_reference import oblique_impact

MU, E, V, R = 0.092, 0.98, 3.9, 0.0025
RHO, YOUNG, NU, WALL_RATIO = 4000.0, 380e9, 0.23, 1e6
STICKING = (2.0, 5.0, 10.0, 20.0)
GAP = 1e-7
#: Hertz contact time of the impact, t_c = 2.87 (m² / (R E*² v))^{1/5} ≈ 7.5 µs
E_STAR = 1 / ((1 - NU**2) / YOUNG + (1 - NU**2) / (YOUNG * WALL_RATIO))
G_STAR = 1 / (2 * (2 - NU) * (1 + NU) / YOUNG + 2 * (2 - NU) * (1 + NU) / (YOUNG * WALL_RATIO))
MASS = RHO * 4 / 3 * math.pi * R**3
T_C = 2.87 * (MASS**2 / (R * E_STAR**2 * V)) ** 0.2


@pytest.fixture
def sim():
    mat = Material("al_oxide", RHO, YOUNG, NU)
    rigid = Material("rigid", 1000.0, YOUNG * WALL_RATIO, NU)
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
        assert e_n == pytest.approx(E, rel=1e-4)
        assert e_t == pytest.approx(1 - MU * (1 + E) / math.tan(t), rel=3e-3), theta
        assert spin == pytest.approx(2.5 * MU * (1 + E) / math.tan(t), rel=3e-3), theta


def impacts(angles, restitution, dt):
    """One sphere per angle, 10 mm apart on the plane, all in one run: (e_t, ω' R / v_t, e_n)."""
    mat = Material("al_oxide", RHO, YOUNG, NU)
    rigid = Material("rigid", 1000.0, YOUNG * WALL_RATIO, NU)
    sim = Simulation([mat, rigid], [Interaction("al_oxide", "al_oxide", restitution, MU),
                                    Interaction("al_oxide", "rigid", restitution, MU)],
                     walls=[Plane((0, 0, 0), (0, 0, 1), "rigid")], gravity=(0, 0, 0), dt=dt,
                     capacity=len(angles), precision="f64", rolling_model="none")
    t = np.radians(angles)
    n = len(t)
    pos = np.stack([np.zeros(n), 0.01 * np.arange(n), np.full(n, R + GAP)], 1)
    sim.add_particles(pos, R, "al_oxide", velocity=np.stack([V * np.sin(t), np.zeros(n), -V * np.cos(t)], 1))
    sim.run(steps=int(round(2.2 * T_C / dt)))  # contact ≈ t_c, then free flight
    s = sim.state()
    # the impact stays in its plane: nothing acts along y or turns about x or z
    assert np.all(s["velocity"][:n, 1] == 0.0) and np.all(s["angular_velocity"][:n, [0, 2]] == 0.0)
    vt, vn = V * np.sin(t), V * np.cos(t)
    return s["velocity"][:n, 0] / vt, s["angular_velocity"][:n, 1] * R / vt, s["velocity"][:n, 2] / vn


def reference(angles, restitution, **kw):
    r = oblique_impact(angles, radius=R, density=RHO, e_star=E_STAR, g_star=G_STAR, restitution=restitution,
                       mu=MU, speed=V, **kw)
    return r["e_t"], r["spin"], r["e_n"]


@pytest.mark.parametrize("restitution", [E, 0.5])
def test_sticking_regime_is_the_stated_law_step_for_step(restitution):
    dt = 2e-8
    got = impacts(STICKING, restitution, dt)
    want = reference(STICKING, restitution, step=dt, gap=GAP)
    for name, g, w in zip(("e_t", "spin", "e_n"), got, want, strict=True):
        np.testing.assert_allclose(g, w, rtol=1e-9, err_msg=name)


def test_sticking_regime_converges_to_the_law():
    runs = [impacts(STICKING, E, T_C / k) for k in (1500, 3000)]
    engine = [2 * b - a for a, b in zip(*runs, strict=True)]  # first-order Richardson: Δt → 0
    refs = [reference(STICKING, E, substeps=k) for k in (1000, 2000)]
    law = [2 * b - a for a, b in zip(*refs, strict=True)]
    for name, g, w in zip(("e_t", "spin", "e_n"), engine, law, strict=True):
        np.testing.assert_allclose(g, w, rtol=1e-4, err_msg=name)


def test_chung_ooi_4_trends():
    sliding = (35.0, 45.0, 60.0)
    angles = STICKING + sliding
    e_t, spin, e_n = impacts(angles, E, T_C / 1500)
    omega = spin * V * np.sin(np.radians(angles)) / R  # rebound spin [rad/s]
    np.testing.assert_allclose(e_n, E, rtol=1e-4)
    k = len(STICKING)
    assert np.all(np.diff(omega[:k + 1]) > 0)  # grows through sticking, up to the transition
    assert np.all(np.diff(omega[k:]) < 0)  # falls once sliding
    t20 = math.radians(20.0)
    assert 1 - MU * (1 + E) / math.tan(t20) < e_t[k - 1] < 5 / 7
