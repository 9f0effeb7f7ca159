"""Shared set-ups of the thermal tests: glass beads and a steel wall, reduced stiffness for speed."""

import numpy as np

from taichi_dem import Gas, Interaction, Material, Simulation, ThermalModel, ThermalProperties

R = 2.0e-3  # bead radius [m]
E_REAL_GLASS = 6.3e10
E_REAL_STEEL = 2.0e11
K_GLASS = 1.0  # W/(m K)
K_STEEL = 16.0


def materials(e_sim: float):
    return [Material("glass", 2500.0, e_sim, 0.25), Material("steel", 7800.0, e_sim, 0.30)]


def interactions():
    return [Interaction("glass", "glass", 0.1, 0.3), Interaction("glass", "steel", 0.1, 0.3)]


def thermal(walls=(), gas_model="column", c_glass=800.0, interval=10, real=True, gas=None):
    return ThermalModel(
        [ThermalProperties("glass", K_GLASS, c_glass, E_REAL_GLASS if real else None),
         ThermalProperties("steel", K_STEEL, 500.0, E_REAL_STEEL if real else None)],
        walls=list(walls), gas_model=gas_model, interval=interval, gas=gas or Gas())


def box_bed(n, side, walls, model, e_sim=1e7, seed=0, settle_s=0.25, capacity=None):
    """``n`` beads of radius 0.9–1.1 R poured on a jittered lattice into a box of ``side`` lattice
    columns a side (walls given: floor and four sides), settled for ``settle_s``."""
    rng = np.random.default_rng(seed)
    r = rng.uniform(0.9 * R, 1.1 * R, n)
    pitch = 2.3 * R
    g = np.stack(np.meshgrid(np.arange(side), np.arange(side), np.arange(n // side**2 + 1), indexing="ij"),
                 -1).reshape(-1, 3)[:n]
    pos = (g + 0.5) * pitch + rng.normal(0.0, 0.05 * R, (n, 3))
    sim = Simulation(materials(e_sim), interactions(), walls=walls, capacity=capacity or n, precision="f64",
                     thermal=model)
    sim.add_particles(pos, r, "glass")
    sim.run(duration=settle_s)
    return sim
