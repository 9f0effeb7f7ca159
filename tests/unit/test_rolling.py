"""Rolling of a sphere on a plane, against rigid-body mechanics (Ai et al. 2011 checks).

A solid sphere (I = 2/5 m R²) rolling without slip under a resisting torque M_r = μr R F_n
on a plane inclined at θ accelerates at a = g (sin θ − μr cos θ) / (1 + I/(m R²))
= 5/7 g (sin θ − μr cos θ); on a flat (θ = 0) it decelerates uniformly at 5/7 μr g. The
EPSD (type C) model holds the sphere at rest while tan θ ≤ μr.
The slope is modelled by tilting gravity; stiffness is reduced (E = 1e8 Pa) for speed,
which does not enter these rigid-body results.

Measured errors of the fitted accelerations (f64): 1.2e-4 on the incline, 9e-5 on the flat (both
models), 5.1e-4 once the EPSD sphere rolls (the fit starts while its spring still unloads);
tolerances 5e-4, 5e-4 and 2e-3 (about 4×). The held sphere moves 2.4e-4 R (the elastic rolling and
tangential springs, checked exactly in test_epsd_spring.py) at a speed of 1e-14 m/s.
"""

import math

import numpy as np
import pytest

from taichi_dem import Interaction, Material, Plane, Simulation
from tests.conftest import record

G, R, RHO = 9.81, 0.002, 3628.0


def make(rolling_model, mu_r, theta_deg, mu_s=0.6):
    mat = Material("bead", RHO, 1e8, 0.28)
    steel = Material("steel", 7800.0, 2e8, 0.30)
    t = math.radians(theta_deg)
    sim = Simulation([mat, steel], [Interaction("bead", "bead", 0.5, mu_s, mu_r),
                                    Interaction("bead", "steel", 0.5, mu_s, mu_r)],
                     walls=[Plane((0, 0, 0), (0, 0, 1), "steel")],
                     gravity=(G * math.sin(t), 0, -G * math.cos(t)), capacity=1, precision="f64",
                     rolling_model=rolling_model)
    # start at the static Hertz overlap so there is no bounce
    from taichi_dem.materials import effective_youngs

    m = RHO * 4 / 3 * math.pi * R**3
    delta = (m * G * math.cos(t) / (4 / 3 * effective_youngs(mat, steel) * math.sqrt(R))) ** (2 / 3)
    return sim, R - delta


def fit_acceleration(sim, z0, steps, v0=0.0):
    sim.add_particles([[0, 0, z0]], R, "bead", velocity=[[v0, 0, 0]], angular_velocity=[[0, v0 / R, 0]])
    x = record(sim, steps, lambda s: s.particles.pos[0].to_numpy()[0])
    t = sim.dt * np.arange(1, steps + 1)
    keep = t > 0.2 * t[-1]  # skip the start, where an EPSD spring is still loading
    return 2 * np.polyfit(t[keep], x[keep], 2)[0], x


def test_incline_without_rolling_resistance():
    theta = 20.0
    sim, z0 = make("none", 0.0, theta)
    a, _ = fit_acceleration(sim, z0, 4000)
    assert a == pytest.approx(G * math.sin(math.radians(theta)) / 1.4, rel=5e-4)


@pytest.mark.parametrize("model", ["constant_torque", "epsd"])
def test_flat_rolling_decelerates_uniformly(model):
    mu_r = 0.05
    sim, z0 = make(model, mu_r, 0.0)
    a, x = fit_acceleration(sim, z0, 4000, v0=0.3)
    assert a == pytest.approx(-5 / 7 * mu_r * G, rel=5e-4)


def test_epsd_holds_sphere_while_tan_theta_below_mu_r():
    mu_r = 0.3
    sim, z0 = make("epsd", mu_r, math.degrees(math.atan(0.2)))
    _, x = fit_acceleration(sim, z0, 4000)
    assert abs(x[-1] - x[0]) < 1e-3 * R  # static: only the elastic rolling spring deflects
    assert abs(sim.particles.vel[0].to_numpy()[0]) < 1e-9


def test_epsd_rolls_once_tan_theta_exceeds_mu_r():
    mu_r = 0.3
    theta = math.degrees(math.atan(0.45))
    sim, z0 = make("epsd", mu_r, theta)
    a, _ = fit_acceleration(sim, z0, 4000)
    t = math.radians(theta)
    assert a == pytest.approx(5 / 7 * G * (math.sin(t) - mu_r * math.cos(t)), rel=2e-3)


def test_constant_torque_at_rest_stays_at_rest_and_keeps_no_history(tmp_path):
    # type A at zero rolling velocity has no direction: no torque (not 0/0), and the model keeps no
    # rolling spring, so none is stored
    sim, z0 = make("constant_torque", 0.05, 0.0)
    sim.add_particles([[0, 0, z0]], R, "bead")
    sim.run(steps=2000)
    s = sim.state()
    assert np.all(np.isfinite(s["angular_velocity"][0])) and np.abs(s["angular_velocity"][0]).max() < 1e-12
    sim.save_checkpoint(tmp_path / "ck.npz")
    mr = np.load(tmp_path / "ck.npz")["nb_mr"]
    assert mr.size and np.all(mr == 0.0)
