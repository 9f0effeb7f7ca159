"""The EPSD rolling spring (Ai et al. 2011 type C, LIGGGHTS ``epsd``) against its stated constants.

Sphere of radius R, mass m on a flat wall, resting at the Hertz overlap δ of its weight, so that the
secant normal stiffness is k_n = F_el/δ and the rolling stiffness k_r = 2.25 k_n μr² R² (R* = R for
a wall). Below the cap μr R F_n the spring is linear:

* static: a torque M held by the spring turns the sphere by φ = M/k_r. The torque comes from a
  slope (gravity tilted by θ, tan θ < μr): the friction force m g sin θ acts at the contact point,
  l = R − δ from the centre, so M = l m g sin θ and F_el = m g cos θ;
* rocking: the sphere rolls to and fro about its contact point, inertia I_c = I + m R² = 7/5 m R²,
  period T = 2π √(I_c/k_r) if the contact point stays put. It is held by the tangential spring
  S_t = 8 G* √(R δ), 1000× stiffer than k_r/R², so the rocking is the slow mode of two degrees of
  freedom, centre x and rotation φ with slip s = x − l φ:
      m ẍ = −S_t s − c_t ṡ,    I φ̈ = l (S_t s + c_t ṡ) − k_r φ − c_r φ̇
  (c_t the Mindlin damping, c_r = η_r 2 √(I_c k_r) the EPSD dashpot), whose complex eigenvalue
  λ gives the period 2π/Im λ and the log decrement per period 2π (−Re λ)/Im λ; the slow mode's
  period is T to 1e-3 and its decrement 2π η_r/√(1 − η_r²) to 3e-3 (the coupling);
* damping: η_r sets the decay as stated (the same eigenvalue, with η_r = 0.05).

Measured errors (f64, dt = 0.2 T_R ≈ T/1600): static angle 7e-8; period 1e-6 undamped, 1e-4 damped;
decrement 1e-4. Tolerances: 1e-5 for the angle (a 20 % change of one of the spring's terms is
2e5 times that), 5e-4 for periods and decrements (5× the damped case's error). E = 1e8 Pa
(reduced), which enters only through the coupling, which the two-mode model includes.
"""

import math

import numpy as np
import pytest

from taichi_dem import Interaction, Material, Plane, Simulation

G, R, RHO, MU_R = 9.81, 0.002, 3628.0, 0.05
BEAD = Material("bead", RHO, 1e8, 0.28)
STEEL = Material("steel", 7800.0, 2e8, 0.30)
E_PAIR = 0.5  # restitution (sets the tangential damping c_t)
MASS = RHO * 4 / 3 * math.pi * R**3
E_STAR = 1 / ((1 - BEAD.poisson**2) / BEAD.youngs_modulus + (1 - STEEL.poisson**2) / STEEL.youngs_modulus)
G_STAR = 1 / sum(2 * (2 - m.poisson) * (1 + m.poisson) / m.youngs_modulus for m in (BEAD, STEEL))
I_CONTACT = 1.4 * MASS * R * R


def hertz_overlap(force):
    return (force / (4 / 3 * E_STAR * math.sqrt(R))) ** (2 / 3)


def rolling_stiffness(force):
    """k_r = 2.25 k_n μr² R², k_n = F_el/δ at the overlap that carries ``force``."""
    return 2.25 * force / hertz_overlap(force) * MU_R**2 * R**2


def rocking_mode(eta_r):
    """(period, log decrement per period) of the slow mode of the two-degree-of-freedom model."""
    f = MASS * G
    d = hertz_overlap(f)
    lever = R - d
    s_t = 8 * G_STAR * math.sqrt(R * d)
    k_r = rolling_stiffness(f)
    beta = math.log(E_PAIR) / math.sqrt(math.log(E_PAIR) ** 2 + math.pi**2)
    c_t = -2 * math.sqrt(5 / 6) * beta * math.sqrt(s_t * MASS)
    c_r = eta_r * 2 * math.sqrt(I_CONTACT * k_r)
    m = np.diag([MASS, 0.4 * MASS * R * R])
    k = np.array([[s_t, -s_t * lever], [-s_t * lever, s_t * lever**2 + k_r]])
    c = np.array([[c_t, -c_t * lever], [-c_t * lever, c_t * lever**2 + c_r]])
    a = np.block([[np.zeros((2, 2)), np.eye(2)], [-np.linalg.solve(m, k), -np.linalg.solve(m, c)]])
    lam = np.linalg.eigvals(a)
    lam = lam[lam.imag > 0]
    slow = lam[np.argmin(lam.imag)]
    return 2 * math.pi / slow.imag, 2 * math.pi * -slow.real / slow.imag


def resting(eta_r, theta_deg=0.0, spin=0.0):
    """A sphere at its static overlap on a (tilted-gravity) flat, optionally rolling at ``spin``."""
    t = math.radians(theta_deg)
    sim = Simulation([BEAD, STEEL], [Interaction("bead", "bead", E_PAIR, 0.6, MU_R, eta_r),
                                     Interaction("bead", "steel", E_PAIR, 0.6, MU_R, eta_r)],
                     walls=[Plane((0, 0, 0), (0, 0, 1), "steel")], capacity=1, precision="f64",
                     gravity=(G * math.sin(t), 0, -G * math.cos(t)), rolling_model="epsd")
    z0 = R - hertz_overlap(MASS * G * math.cos(t))
    sim.add_particles([[0, 0, z0]], R, "bead", velocity=[[spin * (R - (R - z0)), 0, 0]],
                      angular_velocity=[[0, spin, 0]])
    return sim


def spin_history(sim, steps):
    out = []
    sim.run(steps=steps, callback=lambda s: out.append(s.particles.omega[0][1]), callback_interval=1)
    return np.array(out)


def test_static_rotation_is_torque_over_rolling_stiffness():
    theta = math.degrees(math.atan(0.5 * MU_R))  # half the torque the cap allows
    sim = resting(eta_r=0.5, theta_deg=theta)
    w = spin_history(sim, 8000)  # ~6 rocking periods at 50 % of critical damping: settled to 1e-6
    phi = np.sum(w) * sim.dt
    t = math.radians(theta)
    f_el = MASS * G * math.cos(t)
    torque = (R - hertz_overlap(f_el)) * MASS * G * math.sin(t)
    assert abs(w[-1]) < 1e-6 * abs(w).max()  # at rest
    assert phi == pytest.approx(torque / rolling_stiffness(f_el), rel=1e-5)


def _peaks(w, dt):
    """Times and values of the local maxima of w (parabolic refinement)."""
    k = np.flatnonzero((w[1:-1] > w[:-2]) & (w[1:-1] >= w[2:])) + 1
    a, b, c = w[k - 1], w[k], w[k + 1]
    off = 0.5 * (a - c) / (a - 2 * b + c)
    return (k + off) * dt, b - 0.25 * (a - c) * off


def _rocking(eta_r, periods=4):
    k_r = rolling_stiffness(MASS * G)
    period = 2 * math.pi * math.sqrt(I_CONTACT / k_r)
    # amplitude: a rotation of 20 % of the one the cap allows, δ/(2.25 μr R)
    phi0 = 0.2 * hertz_overlap(MASS * G) / (2.25 * MU_R * R)
    sim = resting(eta_r, spin=phi0 * 2 * math.pi / period)
    sim.run(steps=0)  # fixes the default time step
    w = spin_history(sim, int(periods * period / sim.dt))
    return period, _peaks(w, sim.dt)


def test_undamped_rocking_has_the_spring_period():
    period, (t, _) = _rocking(eta_r=0.0)
    assert len(t) >= 2
    assert rocking_mode(0.0)[0] == pytest.approx(period, rel=1.5e-3)  # the slow mode is the rolling one
    assert np.mean(np.diff(t)) == pytest.approx(rocking_mode(0.0)[0], rel=5e-4)


def test_rolling_damping_is_the_stated_ratio():
    eta = 0.05
    _, (t, a) = _rocking(eta_r=eta)
    assert len(t) >= 3
    period, decrement = rocking_mode(eta)
    assert decrement == pytest.approx(2 * math.pi * eta / math.sqrt(1 - eta**2), rel=3e-3)
    assert np.mean(np.diff(t)) == pytest.approx(period, rel=5e-4)
    assert np.mean(np.log(a[:-1] / a[1:])) == pytest.approx(decrement, rel=5e-4)
