"""Filling the exchanger with the outlet closed: a jittered lattice that settles (in lifts for a wide size
distribution) or a pour from the top, then a strike-off at the rim and a top-up of the top layer.

:class:`Inserter` puts particles into the rig (at given points, or into free spots of the top slab, which is
also how recycled particles come back); :class:`Filler` runs the fill with it.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable

import numpy as np

from sweeps.dem_setup import settle
from sweeps.insertion import free_spots

#: dyed layers of the fill (the particles' ``tag``), counted from the slot up
BAND_COUNT = 4
#: a lattice fill starts at rest: the kinetic-energy settling criterion (run.settle_ke_j) is checked from here on
SETTLE_CHECK_FROM_S = 0.1
#: lattice spacing over the largest diameter
LATTICE_SPACING = 1.05


def headroom(g, r_max: float) -> float:
    """How far the side walls reach above the rim [m]: a lattice fill, looser than the settled bed, fits below."""
    return 0.45 * (g.height - g.wedge_height) + 4 * r_max


def lattice_points(g, space, r_max: float, z_top: float, rng) -> np.ndarray:
    """Simple-cubic lattice (spacing 1.05 d_max, jittered by ±2 % of r_max from ``rng``) filling the particle
    space of ``g`` up to ``z_top`` [m]; the points, (n, 3)."""
    s = 2 * r_max * LATTICE_SPACING
    rm = r_max
    xs = np.arange(rm * 1.02, g.width - rm, s)
    ys = np.arange(rm * 1.02, g.depth - rm, s)
    zs = np.arange(rm * 1.02, z_top, s)
    x, y, z = (a.ravel() for a in np.meshgrid(xs, ys, zs, indexing="ij"))
    jitter = 0.02 * rm * rng.uniform(-1, 1, (len(x), 3))
    x, y, z = x + jitter[:, 0], y + jitter[:, 1], z + jitter[:, 2]
    ok = space.clearance(x, z, rm * 1.01) & (y >= rm) & (y <= g.depth - rm)
    return np.stack([x[ok], y[ok], z[ok]], 1)


#: capacities are rounded up to a multiple of 2**(bit length - CAPACITY_BITS): at most 1/64 more slots
CAPACITY_BITS = 7


def round_capacity(n: int) -> int:
    """``n`` slots rounded up to the next of a few sizes (steps of 1/128 to 1/64 of the size).

    The capacity is part of a Simulation's shape (:mod:`taichi_dem.engine`): runs whose estimates differ by a
    few particles (another outlet width, as the nodes of a diagnosis design have) then share one shape, so a
    warm process reuses its compiled kernels and the offline cache serves the next process. Free slots change
    no result (``tests/integration/test_exchanger.py``).
    """
    n = max(1, int(n))
    step = 1 << max(0, n.bit_length() - CAPACITY_BITS)
    return -(-n // step) * step


def estimate_capacity(cfg, g, space, headroom: float, rng) -> int:
    """Slots a run needs: the most particles it holds at once, with a margin, rounded (:func:`round_capacity`).

    A lattice fill holds the most either at the start (the lattice up to the top of the side walls) or as a
    settled bed topped up to the rim (at most random close packing, 0.64, of the particle space); 2 % spare. The
    lattice is drawn from a copy of ``rng``, so the run's own random stream is left as it is. A pour fills a
    looser lattice volume, with 15 % spare.
    """
    p = cfg.particles
    r, r_max = p.radius, p.r_max
    if cfg.run.fill == "lattice":
        z_top = g.height + headroom - 2 * r_max
        n = len(lattice_points(g, space, r_max, z_top, copy.deepcopy(rng)))
        dense = 0.64 * g.free_volume() / (4 / 3 * math.pi * r**3)
        return round_capacity(int(1.02 * max(n, dense)) + 64)
    v_p = 4 / 3 * math.pi * r**3
    lattice_vol = g.free_volume() + g.width * g.depth * headroom
    return round_capacity(int(1.15 * lattice_vol * (math.pi / 6) / v_p / LATTICE_SPACING**3) + 1000)


def capacity_of(cfg) -> int:
    """The slots :class:`sweeps.run.ExchangerRun` gives a run of ``cfg`` that neither starts from another state
    nor sets ``run.max_particles``: :func:`estimate_capacity` on its geometry and seed."""
    import geometry as geo

    g = cfg.exchanger()
    return estimate_capacity(cfg, g, geo.FreeSpace(g), headroom(g, cfg.particles.r_max),
                             np.random.default_rng(cfg.run.seed))


class Inserter:
    """Puts particles into the rig and records them in the run's bookkeeping.

    Parameters
    ----------
    sim : taichi_dem.Simulation
    g : geometry.ExchangerGeometry
    space : geometry.FreeSpace
    particles : sweeps.config.ParticlesConfig
        The size distribution new particles are drawn from.
    book : sweeps.bookkeeping.RunState
    rng : numpy.random.Generator
        The run's random stream (radii, insertion points).
    capacity : int
        The Simulation's slots.
    """

    def __init__(self, sim, g, space, particles, book, rng, capacity: int):
        self.sim, self.g, self.space, self.particles = sim, g, space, particles
        self.book, self.rng, self.capacity = book, rng, capacity
        self.r_max = particles.r_max

    def bands(self, z: np.ndarray) -> np.ndarray:
        """The dyed layer of each height [m] (``BAND_COUNT`` equal bands of the rig's height)."""
        return np.clip((z / self.g.height * BAND_COUNT).astype(int), 0, BAND_COUNT - 1)

    def add(self, pts, velocity: float = 0.0, recycled: bool = False) -> np.ndarray:
        """Add particles at ``pts`` [m] with vertical velocity ``velocity`` [m/s]; their slots. Recycled particles
        join the top band."""
        if len(pts) == 0:
            return np.zeros(0, int)
        rad = self.particles.draw_radii(len(pts), self.rng)
        tag = self.bands(pts[:, 2]) if not recycled else np.full(len(pts), BAND_COUNT - 1)
        idx = self.sim.add_particles(pts, rad, "particle", velocity=[0, 0, velocity], tag=tag)
        self.book.inserted(idx, self.sim.time, recycled)
        return idx

    def insert_top(self, n: int, velocity: float = 0.0, recycled: bool = False) -> int:
        """Insert up to n particles in free spots of the top slab (lowest first); how many fit."""
        if n <= 0:
            return 0
        g, rm = self.g, self.r_max
        s = self.sim.state()
        z = s["position"][s["active"], 2]
        # the slab reaches down to the bed's surface when the bed has sunk below the top layer, so
        # recycling refills the bed instead of finding the top layer full and the holes below it unreachable
        top = z[z > g.height - 20 * rm]
        z_surf = float(np.percentile(top, 90)) if len(top) > 20 else g.height - 20 * rm
        z_lo, z_hi = min(g.height - 6 * rm, z_surf - 2 * rm), g.height - rm
        a = s["active"] & (s["position"][:, 2] > z_lo - 2 * rm)
        tries = min(20 * n, 20000)
        cand = np.column_stack([self.rng.uniform(rm, g.width - rm, tries), self.rng.uniform(rm, g.depth - rm, tries),
                                self.rng.uniform(z_lo, z_hi, tries)])
        cand = cand[np.argsort(cand[:, 2])]  # lowest first: fill the holes of the surface
        ok = self.space.clearance(cand[:, 0], cand[:, 2], rm)
        placed = free_spots(s["position"][a], cand[ok], 2 * rm, n)
        free = self.capacity - self.sim.particles.count()
        placed = placed[: max(0, free)]
        self.add(np.array(placed).reshape(-1, 3), velocity, recycled)
        return len(placed)


class Filler:
    """The fill of an exchanger run, with the outlet closed, until ``run.settle_s``.

    Parameters
    ----------
    cfg : sweeps.config.RunConfig
    inserter : Inserter
    headroom : float
        How far the side walls reach above the rim [m] (a lattice, looser than the settled bed, fits below).
    advance : callable
        ``advance(duration_s)``: the run's clock with its events (sensors, frames, sorts).
    running : callable
        Whether the run goes on (False after an interruption or a jam).
    """

    def __init__(self, cfg, inserter: Inserter, headroom: float, advance: Callable[[float], None],
                 running: Callable[[], bool]):
        self.cfg, self.ins, self.headroom = cfg, inserter, headroom
        self.sim, self.g, self.book = inserter.sim, inserter.g, inserter.book
        self.r, self.r_max = cfg.particles.radius, cfg.particles.r_max
        self.advance, self.running = advance, running

    def lattice_points(self, z_top: float) -> np.ndarray:
        """The jittered lattice up to ``z_top`` [m], its jitter drawn from the run's generator."""
        return lattice_points(self.g, self.ins.space, self.r_max, z_top, self.ins.rng)

    def fill(self, resumed: bool = False) -> None:
        """Fill until t = settle_s (a resumed run continues where its checkpoint stopped): lattice + settle, in
        lifts for a wide size distribution, or pour as the paper does; then strike off and top up."""
        t_end = self.cfg.run.settle_s
        if self.cfg.run.fill == "lattice":
            if not resumed:
                self.add_lattice()
            if self.cfg.run.settle_ke_j is None:
                self.advance(max(0.0, t_end - self.sim.time))
            elif self.sim.time < t_end - 1e-12:
                t0 = self.sim.time
                settle(lambda d: self.advance(min(d, t_end - self.sim.time)), self.sim, self.cfg.run.settle_ke_j,
                       SETTLE_CHECK_FROM_S - t0, t_end - t0, self.cfg.output.sensor_interval_s, self.running)
            if self.running():
                self.fill_in_lifts()
        else:
            while self.sim.time < t_end - 1e-12 and self.running():
                self.ins.insert_top(10**9, velocity=-0.5)
                self.advance(min(0.02, t_end - self.sim.time))
        if not self.running():  # stopped while filling: keep the state as it is
            return
        self.strike_off()
        self.top_up()

    def add_lattice(self) -> np.ndarray:
        """Fill the particle space with a jittered lattice up to the top of the side walls; the slots."""
        return self.ins.add(self.lattice_points(self.g.height + self.headroom - 2 * self.r_max))

    def bed_surface(self) -> tuple[float, float]:
        """Heights [m] of the bed's surface (the 99th percentile of the particle centres) and of its highest
        particle centre."""
        s = self.sim.state()
        z = s["position"][s["active"], 2]
        return (float(np.percentile(z, 99)), float(z.max())) if len(z) else (0.0, 0.0)

    def fill_in_lifts(self, max_lifts: int = 4) -> None:
        """Stack more lattices on a settled lattice that ends far below the rim, as a bin is filled in lifts.

        A lattice spaced for the largest particle holds E[r³]/r_max³ of the solids of a monosized one (0.50 at
        a uniform spread of 0.3), and the settled bed then fills half the rig, more than the top-up's random
        insertion can close. Below 0.9 the lattice is refilled above the settled bed, each lift settling for
        twice the fall time of its top layer, until the surface is within 4 r_max of the rim; a monosized fill
        is left as it is (its top-up closes the last layers)."""
        if self.cfg.particles.mean_cubed_radius / self.r_max**3 >= 0.9:
            return
        rm, z_top = self.r_max, self.g.height + self.headroom - 2 * self.r_max
        st = self.book
        if st.lift_until > self.sim.time:  # resumed inside a lift: it lands before the bed is measured
            self.advance(st.lift_until - self.sim.time)
        for _ in range(max_lifts):
            z_surf, z_high = self.bed_surface()
            if z_surf >= self.g.height - 4 * rm or not self.running():
                break
            pts = self.lattice_points(z_top)
            pts = pts[pts[:, 2] > z_high + 2.1 * rm][: max(0, self.ins.capacity - self.sim.particles.count())]
            if not len(pts):
                break
            self.ins.add(pts)
            g = abs(float(self.sim.gravity[None][2]))
            st.lift_until = self.sim.time + 2.0 * math.sqrt(2.0 * (z_top - z_surf) / g)
            self.advance(st.lift_until - self.sim.time)

    def top_up(self, rounds: int = 8, settle_s: float = 0.04) -> None:
        """Fill the top layer until the bed reaches the rim (a settled lattice can end below it, e.g. in thin
        slices where walls loosen the packing): insert into free spots of the top slab, let them settle, repeat
        while more than 0.2 % of the bed still fits."""
        for _ in range(rounds):
            n = self.ins.insert_top(10**9)
            if n <= 0.002 * self.sim.particles.count():
                break
            self.advance(settle_s)
            self.strike_off()

    def strike_off(self) -> None:
        """Remove particles above the rim (z > height - r), like levelling a filled beaker."""
        s = self.sim.state()
        over = np.flatnonzero(s["active"] & (s["position"][:, 2] > self.g.height - self.r))
        if len(over):
            self.sim.remove_particles(over)
