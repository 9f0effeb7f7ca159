"""Contact and gas-gap conduction against theory.

Two beads stacked on an adiabatic floor, at rest under gravity: the upper one presses on the lower
with its weight F = m g, so Hertz with the real modulus gives the real contact radius
``a = (3 F R* / (4 E*_real))^{1/3}`` and Batchelor–O'Brien the conductance ``G = 4 k k/(k + k) a``.
The temperature difference of two equal beads then decays as ``ΔT_n = ΔT_0 (1 − 2 G dt_h/(m c))^n``
(explicit Euler, exact for the scheme). The beads' overlap settles to the Hertz value to 1e-4
(restitution 0.1, 0.15 s), so the measured G matches to 1e-3 (tolerance 3e-3).

Reduced stiffness: the simulated modulus changes the overlap, not the force; with the force-based
correction the conductance must not depend on it. E_sim = 1e7, 1e8, 1e9 Pa (real 63 GPa): equal to
the analytic value within 3e-3 each. Without the correction it would scale as E_sim^{-1/3} (a factor
4.6 over this range), which the last check confirms.

Gas gap: the law's closed form against a numerical quadrature (scipy.integrate.quad) of its defining
integral, for two spheres and sphere–wall, touching and at a gap, to 1e-9.
"""

import math

import pytest
from scipy.integrate import quad

from taichi_dem import Plane, WallHeat
from taichi_dem.materials import effective_youngs
from tests.physics.thermal_setup import E_REAL_GLASS, K_GLASS, R, interactions, materials, thermal

G_ACC = 9.81


def stacked_pair(e_sim, real=True, c=1e-3):
    from taichi_dem import Simulation

    model = thermal(walls=[WallHeat("floor", "adiabatic")], gas_model="none", c_glass=c, real=real)
    sim = Simulation(materials(e_sim), interactions(), walls=[Plane((0, 0, 0), (0, 0, 1), "steel", name="floor")],
                     capacity=2, precision="f64", thermal=model)
    sim.add_particles([[0, 0, R], [0, 0, 3 * R]], R, "glass")
    sim.run(duration=0.15)
    return sim


def measured_conductance(sim, passes=20):
    """G from the decay of ΔT over ``passes`` heat passes (equal beads, Euler: ΔT ← ΔT (1 − 2 G dt_h/(m c)))."""
    sim.heat.set_temperature([0, 1], [300.0, 400.0])
    sim.run(steps=passes * sim.heat.model.interval)
    t = sim.temperatures()[:2]
    m = float(sim.state()["mass"][1])
    c = float(sim.heat.heat_capacity[0])
    dt_h = sim.heat.model.interval * sim.dt
    ratio = (t[1] - t[0]) / 100.0
    return (1.0 - ratio ** (1.0 / passes)) * m * c / (2.0 * dt_h)


def analytic_conductance(m):
    glass = materials(1e7)[0]
    real = type(glass)("g", glass.density, E_REAL_GLASS, glass.poisson)
    e_real = effective_youngs(real, real)
    a = (3.0 * m * G_ACC * (R / 2) / (4.0 * e_real)) ** (1.0 / 3.0)
    return 4.0 * K_GLASS * K_GLASS / (2 * K_GLASS) * a


@pytest.mark.parametrize("e_sim", [1e7, 1e8, 1e9])
def test_contact_conductance_matches_batchelor_obrien_at_any_stiffness(e_sim):
    sim = stacked_pair(e_sim)
    m = float(sim.state()["mass"][1])
    assert measured_conductance(sim) == pytest.approx(analytic_conductance(m), rel=3e-3)


def test_uncorrected_radius_depends_on_stiffness():
    g = [measured_conductance(stacked_pair(e, real=False)) for e in (1e7, 1e9)]
    assert g[0] / g[1] == pytest.approx(100 ** (1 / 3), rel=1e-2)


def column_quadrature(gap, big_r, sides, k_g, w_s, gap_min, layer):
    outer = (1 + layer) * big_r
    half = big_r + gap / sides
    r_c = math.sqrt(min(outer**2 - half**2, big_r**2))

    def integrand(r):
        u = math.sqrt(big_r**2 - r**2)
        return 2 * math.pi * r / (w_s * u + (sides * (big_r - u) + gap_min + gap) / k_g)

    return quad(integrand, 0.0, r_c, limit=200, epsabs=0, epsrel=1e-12)[0]


def gas_law(gap, sides, t=350.0):
    """G_g of the registered law, evaluated in a kernel (f64)."""
    import taichi as ti

    from taichi_dem import runtime
    from taichi_dem.thermal import get_law
    from taichi_dem.thermal.pair_constants import heat_params_type

    runtime.ensure("cpu", "f64")
    law = get_law("gas", "column")
    p = heat_params_type().field(shape=())
    p[None] = dict(k_contact=0.0, a_scale=1.0, w_solid=(2.0 if sides == 2 else 1.0) / K_GLASS, k_gas=0.0241,
                   t_gas=273.15, m_gas=0.85, gap_min=1e-6, layer=0.4)
    out = ti.field(ti.f64, shape=())

    @ti.kernel
    def run(gap_: ti.f64, sides_: ti.f64, t_: ti.f64):
        out[None] = law(gap_, R, sides_, t_, p[None])

    run(gap, float(sides), t)
    return float(out[None])


@pytest.mark.parametrize("gap", [0.0, 2e-5, 3e-4])
@pytest.mark.parametrize("sides", [1, 2])
def test_gas_gap_closed_form_equals_its_integral(gap, sides):
    w_s = 2.0 / K_GLASS if sides == 2 else 1.0 / K_GLASS
    k_g = 0.0241 * (350.0 / 273.15) ** 0.85
    assert gas_law(gap, sides) == pytest.approx(column_quadrature(gap, R, sides, k_g, w_s, 1e-6, 0.4), rel=1e-9)


@pytest.mark.parametrize("sides", [1, 2])
def test_gas_gap_ends_where_the_fluid_shells_part(sides):
    edge = 0.4 * R * sides  # surfaces this far apart: the shells of thickness 0.4 R just touch
    assert gas_law(0.999 * edge, sides) > 0.0
    assert gas_law(1.001 * edge, sides) == 0.0
