"""An exchanger discharge run: fill with the outlet closed, open it, keep the bed full by
re-inserting discharged particles at the top, measure, and write the outputs.

Outputs in the run directory:
``config.toml`` (resolved), ``timeseries.csv`` (one row per sensor interval, flushed as
written), ``summary.json`` (status, steady-state means ± standard errors, packing fraction,
residence times, timings, version, seed), ``flow.gif`` (+ ``frames/`` if asked; else the frames wait in
``.frames/`` until the GIF is written), ``vtk/particles_*.vtu`` + ``vtk/particles.pvd`` (optional; the
collection ParaView opens as a time series), ``checkpoint.npz`` (end state; resumable), ``fill.npz`` (the settled
fill at the opening, when checkpoints are asked for: candidates that cannot change the fill start
from it), ``tracks.bin`` (glass-layer positions with persistent ids, when tracks are asked for).
"""

import copy
import csv
import json
import math
import shutil
import time as _time
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import numpy as np

import geometry as geo
from sweeps import frames as run_frames
from sweeps import start
from sweeps.config import RunConfig, to_toml
from sweeps.insertion import free_spots
from sweeps.sensors import AreaBox, TrackRecorder, area_velocities, batch_mean, mser_truncation
from sweeps.thermal import CELSIUS, ThermalSensors, thermal_model
from sweeps.vtk_series import VtkSeries
from taichi_dem import __version__
from taichi_dem.errors import ConfigError, SimulationError

BAND_COUNT = 4
SPEED_SCALE_MM_S = 50.0  # fixed colour scale of speed frames, so frames of a GIF compare
SERIES_AREAS = ("a", "b", "c", "d")
GIF_FPS = 10
#: a lattice fill starts at rest: the kinetic-energy settling criterion (run.settle_ke_j) is checked from here on
SETTLE_CHECK_FROM_S = 0.1


def load_geometry(cfg: RunConfig) -> "geo.ExchangerGeometry":
    """The run's exchanger geometry (preset or TOML path), with an outlet-width override."""
    g = geo.load_exchanger(cfg.run.geometry)
    if cfg.run.outlet_width_mm is not None:
        g = g.with_outlet_width(cfg.run.outlet_width_mm * 1e-3)
    d = 2 * cfg.particles.r_max
    if g.outlet_width < d:
        raise ConfigError(f"run.outlet_width_mm = {g.outlet_width * 1e3:.3g} mm is narrower than the largest "
                          f"particle (diameter {d * 1e3:.3g} mm)")
    return g


class FreeSpace:
    """Point-in-fluid-space test and region volumes for an exchanger (plain numpy)."""

    def __init__(self, g):
        self.g = g
        xl, xr = g.slot_edges
        self.xl, self.xr = xl, xr
        wh = g.wedge_height
        # left wedge line through (0, wh) and (xl, 0); unit normal pointing into the fluid
        self.nl = np.array([wh, xl]) / math.hypot(wh, xl)
        self.nr = np.array([-wh, g.width - xr]) / math.hypot(wh, g.width - xr)

    def clearance(self, x, z, r):
        """Mask of (x, z) points where a sphere of radius r fits (ignores y)."""
        g = self.g
        ok = (x >= r) & (x <= g.width - r) & (z >= r)
        ok &= (x * self.nl[0] + (z - g.wedge_height) * self.nl[1]) >= r
        ok &= ((x - g.width) * self.nr[0] + (z - g.wedge_height) * self.nr[1]) >= r
        for t in g.tubes:
            ok &= np.hypot(x - t.x, z - t.z) >= t.radius + r
        return ok

    def region_volume(self, z0, z1, h=2.5e-4):
        """Fluid volume between heights z0 and z1 [m³] (midpoint rule on an x–z grid)."""
        xs = np.arange(h / 2, self.g.width, h)
        zs = np.arange(z0 + h / 2, z1, h)
        x, z = np.meshgrid(xs, zs)
        return float(self.clearance(x, z, 0.0).sum() * h * h * self.g.depth)


class Sample(NamedTuple):
    """The particles at the last sensor sample, by slot (for displacement velocities)."""

    t: float
    position: np.ndarray
    generation: np.ndarray
    active: np.ndarray

    def renumbered(self, perm: np.ndarray) -> "Sample":
        return Sample(self.t, self.position[perm], self.generation[perm], self.active[perm])


@dataclass
class RunState:
    """Host-side bookkeeping of an exchanger run (saved with checkpoints)."""

    phase: str = "fill"
    t_open: float | None = None
    t_insert: np.ndarray | None = None
    generation: np.ndarray | None = None
    recycled: np.ndarray | None = None
    uid: np.ndarray | None = None  # persistent particle id per slot (follows sorts; new id on insertion)
    next_uid: int = 0
    pending: int = 0
    discharged_mass: float = 0.0
    discharged_count: int = 0
    last_discharge_t: float = 0.0
    residence: list = field(default_factory=list)
    residence_recycled: list = field(default_factory=list)
    lift_until: float = 0.0  # when the settling of the fill's current lift ends (a resume inside it finishes it)


class ExchangerRun:
    """Builds the Simulation for an exchanger and drives fill → discharge with recycling.

    Parameters
    ----------
    cfg : RunConfig
    out_dir : path
        Created if missing; existing outputs in it are overwritten.
    progress : bool
        Show a rich progress bar.
    """

    def __init__(self, cfg: RunConfig, out_dir, progress: bool = False):
        from taichi_dem import Interaction, Material, Simulation, walls_from_specs

        self.cfg = cfg
        self.out = Path(out_dir)
        self.out.mkdir(parents=True, exist_ok=True)
        self.progress = progress
        self.g = load_geometry(cfg)
        self.space = FreeSpace(self.g)
        self.rng = np.random.default_rng(cfg.run.seed)
        p, m, s = cfg.particles, cfg.model, cfg.model.stiffness_scale
        self.r = p.radius
        self.r_max = p.r_max
        mats = [
            Material("particle", p.density, p.youngs_modulus * s, p.poisson),
            Material("steel", cfg.materials.steel.density, cfg.materials.steel.youngs_modulus * s,
                     cfg.materials.steel.poisson),
            Material("glass", cfg.materials.glass.density, cfg.materials.glass.youngs_modulus * s,
                     cfg.materials.glass.poisson),
        ]
        inter = [Interaction("particle", other, c.restitution, c.friction, c.rolling_friction, c.rolling_damping,
                             c.cohesion)
                 for other, c in (("particle", m.particle_particle), ("steel", m.particle_steel),
                                  ("glass", m.particle_glass))]
        # Side walls reach above the top so a lattice fill (looser than the settled bed) fits.
        self.headroom = 0.45 * (self.g.height - self.g.wedge_height) + 4 * self.r_max
        specs = geo.wall_specs(self.g, gate_open=False, headroom=self.headroom)
        self.walls = walls_from_specs(specs)
        lo, hi = geo.bounding_box(self.g, headroom=self.headroom)
        margin = 4 * self.r_max
        self.domain = (np.array(lo) - margin, np.array(hi) + margin)
        self.start = None if cfg.run.start_from is None else start.check(cfg, cfg.run.start_from)
        if self.start is not None:
            if cfg.run.max_particles not in (None, self.start.capacity):
                raise ConfigError(f"run.max_particles = {cfg.run.max_particles} differs from the "
                                  f"{self.start.capacity} slots of run.start_from {self.start.path}")
            self.capacity = self.start.capacity
        else:
            self.capacity = cfg.run.max_particles or self._estimate_capacity()
        self.sim = Simulation(mats, inter, walls=self.walls, dt=cfg.run.dt, capacity=self.capacity,
                              arch=cfg.run.arch, precision=cfg.run.precision, rolling_model=m.rolling_model,
                              domain=self.domain, check_interval=200, execution=cfg.run.execution,
                              chunks=cfg.run.chunks,
                              thermal=thermal_model(cfg, self.g, [w.name for w in self.walls]))
        self.thermal = None if self.sim.heat is None else ThermalSensors(self.sim, self.g, cfg.thermal)
        self.areas = [AreaBox(k, b.x0, b.x1, b.z0, b.z1) for k, b in sorted(geo.velocity_areas(self.g).items())]
        self.bookkeeping = RunState()
        self.bookkeeping.t_insert = np.zeros(self.capacity)
        self.bookkeeping.generation = np.zeros(self.capacity, np.int64)
        self.bookkeeping.recycled = np.zeros(self.capacity, bool)
        self.bookkeeping.uid = np.full(self.capacity, -1, np.int64)
        self.tracks = None
        if cfg.output.track_interval_s > 0:
            # centres within 1.5 diameters of the glass: the glass layer and the one behind it
            self.tracks = TrackRecorder(self.out / "tracks.bin", band=3.0 * self.r_max)
        self.rows: list[dict] = []
        self.timings = {"fill_s": 0.0, "discharge_s": 0.0, "output_s": 0.0}
        self.sorts = 0  # sorts by cell so far, the last at sim time t_sorted
        self.t_sorted = 0.0
        self._t_start = _time.perf_counter()  # wall clock of the run's outputs (execute() restarts it)
        self.status = "running"
        self.message = ""
        self.last_sample: Sample | None = None  # the particles at the last sensor sample
        self._samplers: list = []
        self._watchers: list = []
        self._watch_requests: list[int] = []
        self.watch_steps = 10  # steps between watcher calls inside a chunk (the watchers adapt it)
        self.summary_extra: dict = {}  # sections watchers add to summary.json (e.g. "view")
        self._interval_mass = 0.0  # discharged since the last sample [kg]
        self._recorder = None
        self._vtk_series = None
        self._csv = None

    def add_sampler(self, fn) -> None:
        """Call ``fn(t_s, phase, position, velocity, radius)`` at every sensor sample after the first,
        with the particles present (and not recycled) over the whole sensor interval and their
        displacement velocities over it [m/s] (what the area velocities are measured from)."""
        self._samplers.append(fn)

    def add_watcher(self, fn) -> None:
        """Call ``fn(boundary)`` while the run advances: after each chunk's events (``boundary=True``)
        and every :attr:`watch_steps` steps inside a chunk (``boundary=False``). A watcher reads the
        state; the only changes it may make are :meth:`set_outlet` and :meth:`stop`. The time spent in
        watchers is kept out of the phases' timings (``timings_s.watch_s``)."""
        self._watchers.append(fn)

    def request_watch_steps(self, steps: int) -> None:
        """Ask for watcher calls every ``steps`` steps (from inside a watcher; the smallest request of a
        round of calls wins)."""
        self._watch_requests.append(max(1, int(steps)))

    def _notify(self, boundary: bool) -> None:
        t0 = _time.perf_counter()
        self._watch_requests = []
        for fn in self._watchers:
            fn(boundary)
        if self._watch_requests:
            self.watch_steps = min(self._watch_requests)
        self.timings["watch_s"] = self.timings.get("watch_s", 0.0) + _time.perf_counter() - t0

    def stop(self, message: str) -> None:
        """End the run as an interruption before its next steps (summary and checkpoint are written;
        ``tdem run --resume`` continues it)."""
        if self.status == "running":
            self.status = "interrupted"
            self.message = message

    def set_outlet(self, open_: bool) -> None:
        """Open or close the outlet gate during the discharge (the user's gate, e.g. from the live
        window). While it is closed the mass flow is zero and the jam clock is held."""
        if self.bookkeeping.phase != "discharge":
            raise ConfigError("the outlet gate opens at the end of the fill (run.settle_s)")
        if open_ and not self.outlet_open:
            self.bookkeeping.last_discharge_t = self.sim.time  # the jam clock restarts at reopening
        if not open_ and self.outlet_open:
            # The gate is a plane at z = 0 that appears at once: a particle whose centre is below one
            # radius above it would overlap it by up to its diameter and be shot out of the bed. The
            # gate cuts the stream there instead: those particles fall out, booked as discharged.
            self.collect_discharge()
            s = self.sim.state()
            cut = np.flatnonzero(s["active"] & (s["position"][:, 2] < s["radius"]))
            if len(cut):
                self.sim.remove_particles(cut)
                self._book_discharged(cut, s["mass"][cut], np.full(len(cut), self.sim.time))
        self.sim.set_gate("outlet", open_)

    @property
    def outlet_open(self) -> bool:
        """Whether the outlet gate is open now (a checkpoint keeps it)."""
        return self.sim.walls.is_open("outlet")

    # ------------------------------------------------------------------ filling
    def _estimate_capacity(self) -> int:
        if self.cfg.run.fill == "lattice":
            # the most this run holds at once: the lattice at the start, or a settled bed topped up
            # to the rim (at most random close packing, 0.64, of the particle space), 2 % spare; no
            # memory for slots that are never used. The lattice is drawn from a copy of the
            # generator: the run's own random stream is left as it is.
            z_top = self.g.height + self.headroom - 2 * self.r_max
            n = len(self.lattice_points(z_top, rng=copy.deepcopy(self.rng)))
            dense = 0.64 * self.g.free_volume() / (4 / 3 * math.pi * self.r**3)
            return int(1.02 * max(n, dense)) + 64
        v_p = 4 / 3 * math.pi * self.r**3
        lattice_vol = self.g.free_volume() + self.g.width * self.g.depth * self.headroom
        return int(1.15 * lattice_vol * (math.pi / 6) / v_p / 1.05**3) + 1000

    def _radii(self, n):
        return self.cfg.particles.draw_radii(n, self.rng)

    def _bands(self, z):
        return np.clip((z / self.g.height * BAND_COUNT).astype(int), 0, BAND_COUNT - 1)

    def lattice_points(self, z_top, rng=None):
        """Simple-cubic lattice (spacing 1.05 d_max, jittered) filling the fluid space up to z_top; the
        jitter is drawn from ``rng`` (default: the run's generator)."""
        s = 2 * self.r_max * 1.05
        rm = self.r_max
        xs = np.arange(rm * 1.02, self.g.width - rm, s)
        ys = np.arange(rm * 1.02, self.g.depth - rm, s)
        zs = np.arange(rm * 1.02, z_top, s)
        x, y, z = (a.ravel() for a in np.meshgrid(xs, ys, zs, indexing="ij"))
        jitter = 0.02 * rm * (self.rng if rng is None else rng).uniform(-1, 1, (len(x), 3))
        x, y, z = x + jitter[:, 0], y + jitter[:, 1], z + jitter[:, 2]
        ok = self.space.clearance(x, z, rm * 1.01) & (y >= rm) & (y <= self.g.depth - rm)
        return np.stack([x[ok], y[ok], z[ok]], 1)

    def fill(self, resumed: bool = False):
        """Fill with the outlet closed (lattice + settle, in lifts for a wide size distribution, or pour as the
        paper does) until t = settle_s (a resumed run continues where its checkpoint stopped)."""
        t_end = self.cfg.run.settle_s
        if self.cfg.run.fill == "lattice":
            if not resumed:
                self.add_lattice()
            if self.cfg.run.settle_ke_j is None:
                self.advance(max(0.0, t_end - self.sim.time), "fill")
            else:
                self._settle_until_still(t_end)
            if self.status == "running":
                self._fill_in_lifts()
        else:
            while self.sim.time < t_end - 1e-12 and self.status == "running":
                self._insert_top(10**9, velocity=-0.5)
                self.advance(min(0.02, t_end - self.sim.time), "fill")
        if self.status != "running":  # stopped while filling: keep the state as it is
            return
        self.strike_off()
        self._top_up()

    def _bed_surface(self) -> tuple[float, float]:
        """Heights [m] of the bed's surface (the 99th percentile of the particle centres) and of its highest
        particle centre."""
        s = self.sim.state()
        z = s["position"][s["active"], 2]
        return (float(np.percentile(z, 99)), float(z.max())) if len(z) else (0.0, 0.0)

    def _fill_in_lifts(self, max_lifts: int = 4) -> None:
        """Stack more lattices on a settled lattice that ends far below the rim, as a bin is filled in lifts.

        A lattice spaced for the largest particle holds E[r³]/r_max³ of the solids of a monosized one (0.50 at
        a uniform spread of 0.3), and the settled bed then fills half the rig, more than the top-up's random
        insertion can close. Below 0.9 the lattice is refilled above the settled bed, each lift settling for
        twice the fall time of its top layer, until the surface is within 4 r_max of the rim; a monosized fill
        is left as it is (its top-up closes the last layers)."""
        if self.cfg.particles.mean_cubed_radius / self.r_max**3 >= 0.9:
            return
        rm, z_top = self.r_max, self.g.height + self.headroom - 2 * self.r_max
        st = self.bookkeeping
        if st.lift_until > self.sim.time:  # resumed inside a lift: it lands before the bed is measured
            self.advance(st.lift_until - self.sim.time, "fill")
        for _ in range(max_lifts):
            z_surf, z_high = self._bed_surface()
            if z_surf >= self.g.height - 4 * rm or self.status != "running":
                break
            pts = self.lattice_points(z_top)
            pts = pts[pts[:, 2] > z_high + 2.1 * rm][: max(0, self.capacity - self.sim.particles.count())]
            if not len(pts):
                break
            self._add(pts)
            g = abs(float(self.sim.gravity[None][2]))
            st.lift_until = self.sim.time + 2.0 * math.sqrt(2.0 * (z_top - z_surf) / g)
            self.advance(st.lift_until - self.sim.time, "fill")

    def _settle_until_still(self, t_end: float) -> None:
        """Settle the lattice until the mean kinetic energy per particle is below ``run.settle_ke_j`` (checked
        at every sensor sample from ``SETTLE_CHECK_FROM_S``: a lattice starts at rest), or until t_end."""
        threshold, dt_check = self.cfg.run.settle_ke_j, self.cfg.output.sensor_interval_s
        while self.sim.time < t_end - 1e-12 and self.status == "running":
            self.advance(min(dt_check, t_end - self.sim.time), "fill")
            n = self.sim.particles.count()
            if self.sim.time >= SETTLE_CHECK_FROM_S and n and self.sim.kinetic_energy() / n < threshold:
                break

    def add_lattice(self) -> np.ndarray:
        """Fill the fluid space with a jittered lattice up to the top of the side walls; the slots."""
        return self._add(self.lattice_points(self.g.height + self.headroom - 2 * self.r_max))

    def open_outlet(self) -> None:
        """Open the gate of the slot: the discharge starts now."""
        self.sim.set_gate("outlet", True)
        self.bookkeeping.t_open = self.sim.time
        self.bookkeeping.last_discharge_t = self.sim.time
        self.bookkeeping.phase = "discharge"
        if self.thermal is not None:
            self.thermal.on_open()

    def _top_up(self, rounds: int = 8, settle_s: float = 0.04):
        """Fill the top layer until the bed reaches the rim (a settled lattice can end below it,
        e.g. in thin slices where walls loosen the packing): insert into free spots of the top
        slab, let them settle, repeat while more than 0.2 % of the bed still fits."""
        for _ in range(rounds):
            n = self._insert_top(10**9)
            if n <= 0.002 * self.sim.particles.count():
                break
            self.advance(settle_s, "fill")
            self.strike_off()

    def strike_off(self):
        """Remove particles above the rim (z > height), like levelling a filled beaker."""
        s = self.sim.state()
        over = np.flatnonzero(s["active"] & (s["position"][:, 2] > self.g.height - self.r))
        if len(over):
            self.sim.remove_particles(over)

    def _add(self, pts, velocity=0.0, recycled=False):
        if len(pts) == 0:
            return np.zeros(0, int)
        rad = self._radii(len(pts))
        tag = self._bands(pts[:, 2]) if not recycled else np.full(len(pts), BAND_COUNT - 1)
        idx = self.sim.add_particles(pts, rad, "particle", velocity=[0, 0, velocity], tag=tag)
        self.bookkeeping.t_insert[idx] = self.sim.time
        self.bookkeeping.generation[idx] += 1
        self.bookkeeping.recycled[idx] = recycled
        self.bookkeeping.uid[idx] = np.arange(self.bookkeeping.next_uid, self.bookkeeping.next_uid + len(idx))
        self.bookkeeping.next_uid += len(idx)
        return idx

    def _insert_top(self, n, velocity=0.0, recycled=False) -> int:
        """Insert up to n particles in free spots of the top slab; returns how many fit."""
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
        self._add(np.array(placed).reshape(-1, 3), velocity, recycled)
        return len(placed)

    # ------------------------------------------------------------------ running
    def advance(self, duration, phase):
        """Advance ``duration`` seconds in chunks between sensor/frame/recycle events."""
        sim = self.sim
        t_end = sim.time + duration
        self.bookkeeping.phase = phase
        while sim.time < t_end - 0.5 * sim.dt if sim.dt else sim.time < t_end:
            sim.prepare()  # dt is fixed at the first run
            dt = sim.dt
            t_next = min(t_end, self._next_event())
            steps = max(1, int(round((t_next - sim.time) / dt)))
            t0, w0 = _time.perf_counter(), self.timings.get("watch_s", 0.0)
            while steps > 0:  # watchers see the run every watch_steps steps
                k = min(steps, self.watch_steps) if self._watchers else steps
                sim.run(steps=k)
                steps -= k
                if steps > 0:
                    self._notify(False)
                    if self.status != "running":
                        break
            watched = self.timings.get("watch_s", 0.0) - w0
            self.timings[f"{phase}_s"] = self.timings.get(f"{phase}_s", 0.0) + _time.perf_counter() - t0 - watched
            self._events()
            if self._watchers:
                self._notify(True)
            if self.status != "running":
                return

    def mean_mass_flow_gps(self) -> float:
        """Mass discharged since the opening over the time since [g/s] (0 before the opening)."""
        if self.bookkeeping.t_open is None or self.sim.time <= self.bookkeeping.t_open:
            return 0.0
        return 1e3 * self.bookkeeping.discharged_mass / (self.sim.time - self.bookkeeping.t_open)

    def _next_event(self):
        o = self.cfg.output
        t = self.sim.time + 1e-12
        cands = [self._next_multiple(t, o.sensor_interval_s)]
        if o.frame_interval_s > 0:
            cands.append(self._next_multiple(t, o.frame_interval_s))
        if o.vtk_interval_s > 0:
            cands.append(self._next_multiple(t, o.vtk_interval_s))
        if o.checkpoint_interval_s > 0:
            cands.append(self._next_multiple(t, o.checkpoint_interval_s))
        if self.bookkeeping.phase == "discharge":
            cands.append(self._next_multiple(t, self.cfg.run.recycle_interval_s))
            if o.track_interval_s > 0:
                cands.append(self._next_multiple(t, o.track_interval_s))
        if self.cfg.run.sort_interval_s > 0:
            cands.append(self._next_multiple(t, self.cfg.run.sort_interval_s))
        return min(cands)

    @staticmethod
    def _next_multiple(t, step):
        return (math.floor(t / step + 1e-9) + 1) * step

    @staticmethod
    def _due(t, step, dt):
        if step <= 0:
            return False
        k = round(t / step)
        return abs(t - k * step) < 0.5 * dt + 1e-12

    def _events(self):
        sim, o = self.sim, self.cfg.output
        t, dt = sim.time, sim.dt
        self.collect_discharge()
        # sort before recycling: the re-inserted particles take the free slots after the sorted ones
        # (they enter at the top, the end of the cell order); each of the two builds its lists
        if self._due(t, self.cfg.run.sort_interval_s, dt):
            self.sort_by_cell()
        if self.bookkeeping.phase == "discharge" and self._due(t, self.cfg.run.recycle_interval_s, dt):
            self.recycle()
        t0 = _time.perf_counter()
        if self._due(t, o.sensor_interval_s, dt):
            self.sample()
        if self._due(t, o.frame_interval_s, dt):
            self._frame()
        if self._due(t, o.vtk_interval_s, dt):
            self._vtk()
        if self.bookkeeping.phase == "discharge" and self._due(t, o.track_interval_s, dt):
            s = self.sim.state()
            a = s["active"]
            self.tracks.record(t, self.bookkeeping.uid[a], s["position"][a], s["radius"][a])
        if self._due(t, o.checkpoint_interval_s, dt):
            self.checkpoint()
        self.timings["output_s"] += _time.perf_counter() - t0

    def collect_discharge(self):
        """Book the particles discharged since the last call (mass, residence times, pending recycles);
        a run with no discharge for ``run.jam_time_s`` after opening is jammed."""
        rec = self.sim.discharged()
        if len(rec):
            self._book_discharged(rec["id"], rec["mass"], rec["time"])
        book = self.bookkeeping
        if (book.phase == "discharge" and book.t_open is not None and self.outlet_open
                and self.sim.time - max(book.last_discharge_t, book.t_open) > self.cfg.run.jam_time_s):
            self.status = "jammed"
            self.message = (f"no particle left through the outlet for {self.cfg.run.jam_time_s} s "
                            f"(t = {self.sim.time:.3f} s): the outlet jammed")

    def _book_discharged(self, ids, mass, t) -> None:
        st = self.bookkeeping
        st.discharged_mass += float(mass.sum())
        st.discharged_count += len(ids)
        st.last_discharge_t = float(t.max())
        res = t - st.t_insert[ids]
        st.residence += res[~st.recycled[ids]].tolist()
        st.residence_recycled += res[st.recycled[ids]].tolist()
        st.pending += len(ids)
        self._interval_mass += float(mass.sum())
        if self.thermal is not None:
            self.thermal.on_discharge(ids, mass)

    def recycle(self):
        """Re-insert the discharged particles at the top (``run.recycle``), as many as fit."""
        if self.cfg.run.recycle and self.bookkeeping.pending > 0:
            self.bookkeeping.pending -= self._insert_top(self.bookkeeping.pending, recycled=True)

    def sort_by_cell(self):
        """Renumber the particles by grid cell (:meth:`Simulation.sort_by_cell`); the run's arrays
        indexed by slot follow."""
        t0 = _time.perf_counter()
        perm = self.sim.sort_by_cell()
        st = self.bookkeeping
        st.t_insert, st.generation, st.recycled = st.t_insert[perm], st.generation[perm], st.recycled[perm]
        st.uid = st.uid[perm]
        if self.last_sample is not None:
            self.last_sample = self.last_sample.renumbered(perm)
        self.timings["sort_s"] = self.timings.get("sort_s", 0.0) + _time.perf_counter() - t0
        self.sorts += 1
        self.t_sorted = self.sim.time

    def sample(self):
        """One row of ``timeseries.csv``: counts, mass flow, kinetic energy, area velocities."""
        s = self.sim.state()
        a = s["active"]
        t = self.sim.time
        gen = self.bookkeeping.generation
        last = self.last_sample
        tracked = last is not None and t > last.t
        if tracked:
            both = a & last.active & (gen == last.generation)
            v = (s["position"] - last.position) / (t - last.t)
        else:
            both = a
            v = s["velocity"]
        self.last_sample = Sample(t, s["position"].copy(), gen.copy(), a.copy())
        pos, rad, vel = s["position"][both], s["radius"][both], v[both]
        if tracked:
            for fn in self._samplers:
                fn(t, self.bookkeeping.phase, pos, vel, rad)
        av = area_velocities(pos, vel, rad, self.areas, self.g.depth)
        interval_mass = self._interval_mass
        self._interval_mass = 0.0
        dt_s = self.cfg.output.sensor_interval_s
        row = {
            "t_s": round(t, 9),
            "phase": self.bookkeeping.phase,
            "gate_open": int(self.outlet_open),
            "n_particles": int(a.sum()),
            "discharged_g": 1e3 * self.bookkeeping.discharged_mass,
            "mass_flow_gps": 1e3 * interval_mass / dt_s if self.bookkeeping.phase == "discharge" else 0.0,
            "kinetic_energy_j": self.sim.kinetic_energy(),
        }
        for k in SERIES_AREAS:
            vw, nw, vb, nb = av.get(k, (np.nan, 0, np.nan, 0))
            row[f"v_{k}_wall_mm_s"] = vw
            row[f"v_{k}_bulk_mm_s"] = vb
        speed = np.linalg.norm(vel, axis=1)
        row["stagnant_fraction"] = float(np.mean(speed < 5e-4)) if len(speed) else np.nan
        if self.thermal is not None:
            row.update(self.thermal.row())
        row["wall_time_s"] = round(_time.perf_counter() - self._t_start, 3)
        self.rows.append(row)
        if self._csv is None:
            self._csv_file = (self.out / "timeseries.csv").open("w", newline="")
            self._csv = csv.DictWriter(self._csv_file, fieldnames=list(row))
            self._csv.writeheader()
        self._csv.writerow(row)
        self._csv_file.flush()

    # ------------------------------------------------------------------ pictures & files
    def frame_bounds(self):
        """The box frames show [m]: the rig, with two particle radii below the slot and above the rim."""
        return (0.0, 0.0, -2 * self.r_max), (self.g.width, self.g.depth, self.g.height + 2 * self.r_max)

    def frame_colors(self, color_by: str, tag, velocity, active=None):
        """Particle colours of a frame, by dyed layer (``"band"``), by speed on the fixed scale
        (``"speed"``) or, in a thermal run, by temperature on the inlet-to-tube scale (``"temperature"``,
        of the slots ``active``), and the colour bar that goes with them ``(vmin, vmax, label)`` or None."""
        from taichi_dem import render

        if color_by == "temperature":
            if self.thermal is None:
                raise ValueError("color_by 'temperature' needs a thermal run ([thermal] enabled = true)")
            lo, hi = self.thermal.scale_C()
            return self.thermal.colors(active), (lo, hi, "temperature [°C]")
        if color_by == "speed":
            colors, _ = render.colors_by_speed(1e3 * np.linalg.norm(velocity, axis=1), vmax=SPEED_SCALE_MM_S)
            return colors, (0.0, SPEED_SCALE_MM_S, "speed [mm/s]")
        return render.colors_by_band(tag), None

    def wall_outlines(self):
        """The walls as line segments: (front view, x–z), (side view, y–z) [m]."""
        g = self.g
        xl, xr = g.slot_edges
        top = g.height
        front = [((0, top), (0, g.wedge_height)), ((0, g.wedge_height), (xl, 0)), ((xr, 0), (g.width, g.wedge_height)),
                 ((g.width, g.wedge_height), (g.width, top))]
        side = [((0, 0), (0, top)), ((g.depth, 0), (g.depth, top))]
        return front, side

    def _frame(self):
        if self.cfg.output.frame_interval_s <= 0:
            return
        self._ensure_recorder()
        s = self.sim.state()
        a = s["active"]
        colors, self._recorder.colorbar = self.frame_colors(self.cfg.output.color_by, s["tag"][a], s["velocity"][a])
        cap = f"t = {self.sim.time:.2f} s  N = {int(a.sum()):,}  Q = {self.mean_mass_flow_gps():.1f} g/s"
        self._recorder.capture(s["position"][a], s["radius"][a], colors, caption=cap)
        if self.thermal is not None:
            self._recorder_T.capture(s["position"][a], s["radius"][a], self.thermal.colors(a), caption=cap)

    def _ensure_recorder(self):
        from taichi_dem import render

        if self._recorder is None:
            lo, hi = self.frame_bounds()
            hpx = self.cfg.output.frame_height_px
            front = render.Renderer((lo, hi), view="front", height_px=hpx)
            side = render.Renderer((lo, hi), view="side", height_px=hpx)
            seg_f, seg_s = self.wall_outlines()
            frames_dir = run_frames.frames_dir(self.out, self.cfg.output.save_pngs)  # kept as they go, for resumes
            self._recorder = render.FrameRecorder(front, side, tubes=[(t.x, t.z, t.radius) for t in self.g.tubes],
                                                  segments_front=seg_f, segments_side=seg_s, frames_dir=frames_dir)
            if self.thermal is not None:
                self._recorder_T = self.thermal.recorder(front, side, [(t.x, t.z, t.radius) for t in self.g.tubes],
                                                         seg_f, seg_s)

    def _restore_outputs(self, frames: int | None) -> None:
        """A resumed run continues the frames of its GIF and its VTK series from the checkpoint's time."""
        if self.cfg.output.frame_interval_s > 0:
            self._ensure_recorder()
            if frames is None:  # a checkpoint that did not count its frames: the GIF's, all of them
                gif = self.out / "flow.gif"
                kept, note = (run_frames.gif_frames(gif, GIF_FPS) if gif.exists() else []), ""
                frames = len(kept)
            else:
                kept, note = run_frames.earlier_frames(self.out, frames, self.cfg.output.save_pngs, GIF_FPS)
            self._recorder.restore(kept, count=frames)
            if note:
                self.message += note
        if (self.out / "vtk" / "particles.pvd").exists():
            self._vtk_series = VtkSeries(self.out / "vtk")
            self._vtk_series.truncate(self.sim.time + 0.5 * (self.sim.dt or 0.0))

    def _vtk(self):
        if self._vtk_series is None:
            self._vtk_series = VtkSeries(self.out / "vtk")
        s = self.sim.state()
        a = s["active"]
        self._vtk_series.write(self.sim.time, s["position"][a], {"velocity": s["velocity"][a], "radius": s["radius"][a],
                                                                 "tag": s["tag"][a].astype(np.int32)})

    # ------------------------------------------------------------------ main
    def execute(self, resume: bool = False) -> dict:
        """Fill, open the outlet, discharge with recycling; always writes summary.json.

        ``resume=True`` continues from ``checkpoint.npz`` in the run folder (written at the end
        of every run and every ``output.checkpoint_interval_s``); the CSV is appended to.
        """
        self._t_start = _time.perf_counter()
        if resume:
            self._restore()
        else:
            (self.out / "config.toml").write_text(to_toml(self.cfg))
            if self.start is not None:
                self.start_from(self.start)
        self._t_sim_start = self.sim.time
        panel = None
        if self.progress:
            from sweeps.live import LivePanel

            panel = LivePanel(self)
            panel.start()
        try:
            if self.bookkeeping.phase == "fill":
                self.fill(resumed=resume)
                self.fill_state = {**self._bed_state(), "settled_at_s": self.sim.time}
            if self.bookkeeping.phase == "fill" and self.status == "running":
                self.open_outlet()
                if self.cfg.output.checkpoint_interval_s > 0:
                    shutil.copyfile(self.checkpoint(), self.out / "fill.npz")
            if self.status == "running":
                self.advance(max(0.0, self.bookkeeping.t_open + self.cfg.run.discharge_s - self.sim.time), "discharge")
            if self.status == "running":
                self.status = "ok"
        except KeyboardInterrupt:
            self.status = "interrupted"
            self.message = f"interrupted by the user at t = {self.sim.time:.3f} s"
        except SimulationError as e:
            self.status = "failed"
            self.message = str(e)
        finally:
            if panel is not None:
                panel.stop()
            summary = self.finish()
        if self.status == "failed":
            raise SimulationError(self.message)
        return summary

    def _bed_state(self) -> dict:
        s = self.sim.state()
        a = s["active"]
        pos, rad = s["position"][a], s["radius"][a]
        z0, z1 = self.g.wedge_height, self.g.height - 4 * self.r_max
        vol = self.space.region_volume(z0, z1)
        sel = (pos[:, 2] >= z0) & (pos[:, 2] < z1)
        phi = float(np.sum(4 / 3 * np.pi * rad[sel] ** 3) / vol) if vol > 0 else float("nan")
        solid = float(np.sum(4 / 3 * np.pi * rad**3))
        # over the slot: centres within the slot's width and 2 d_max above its plane. Particles there when
        # the outflow has stopped are an arch (a clog); an emptied bin leaves none there
        x0, x1 = self.g.slot_edges
        over = (pos[:, 0] >= x0) & (pos[:, 0] <= x1) & (pos[:, 2] >= 0) & (pos[:, 2] <= 4 * self.r_max)
        return {"particles": int(a.sum()), "packing_fraction": phi,
                "bulk_density_kg_m3": phi * self.cfg.particles.density,
                "mass_kg": solid * self.cfg.particles.density,
                "packing_fraction_free_volume": solid / self.g.free_volume(),
                "over_outlet": int(over.sum())}

    def steady_stats(self) -> dict:
        rows = [r for r in self.rows if r["phase"] == "discharge"]
        if len(rows) < 4:
            return {"detected": False, "reason": f"only {len(rows)} discharge samples"}
        q = np.array([r["mass_flow_gps"] for r in rows])
        k = mser_truncation(q)
        steady = rows[k:]
        out = {"detected": True, "start_s": steady[0]["t_s"], "end_s": steady[-1]["t_s"], "samples": len(steady),
               "start_after_opening_s": steady[0]["t_s"] - (self.bookkeeping.t_open or 0.0)}
        m, e, n = batch_mean([r["mass_flow_gps"] for r in steady])
        out["mass_flow_gps"] = {"mean": m, "stderr": e}
        m, e, n = batch_mean([r["n_particles"] for r in steady])
        out["particles"] = {"mean": m, "stderr": e}
        m, e, n = batch_mean([r["stagnant_fraction"] for r in steady])
        out["stagnant_fraction"] = {"mean": m, "stderr": e}
        areas = {}
        for a in SERIES_AREAS:
            if all(not np.isfinite(r[f"v_{a}_wall_mm_s"]) for r in steady):
                continue
            areas[a] = {}
            for layer in ("wall", "bulk"):
                m, e, n = batch_mean([r[f"v_{a}_{layer}_mm_s"] for r in steady])
                areas[a][layer] = {"mean": m, "stderr": e}
        out["area_velocity_mm_s"] = areas
        return out

    def finish(self) -> dict:
        if self._csv is not None:
            self._csv_file.close()
        gif = None
        if self._recorder is not None and self._recorder.count > 0:
            gif = self.out / "flow.gif"
            self._recorder.save_gif(gif, fps=GIF_FPS)
            run_frames.drop_cache(self.out)
            if self.thermal is not None:
                self._recorder_T.save_gif(self.out / "temperature.gif", fps=GIF_FPS)
        ckpt = None
        try:
            ckpt = self.checkpoint()
        except Exception as e:  # a broken state must not hide the summary
            ckpt = None
            self.message += f" (checkpoint not written: {e})"

        def stats(x):
            x = np.asarray(x)
            if len(x) == 0:
                return {"n": 0}
            return {"n": int(len(x)), "mean_s": float(x.mean()), "median_s": float(np.median(x)),
                    "p10_s": float(np.percentile(x, 10)), "p90_s": float(np.percentile(x, 90))}

        bed = self._bed_state() if self.sim.dt is not None else {}
        book = self.bookkeeping
        summary = {
            "tdem_version": __version__,
            "status": self.status,
            "message": self.message,
            "seed": self.cfg.run.seed,
            "geometry": {"name": self.g.name, "outlet_width_mm": self.g.outlet_width * 1e3,
                         "depth_mm": self.g.depth * 1e3, "tubes": len(self.g.tubes),
                         "free_volume_mm3": self.g.free_volume() * 1e9},
            "simulation": {"dt_s": self.sim.dt, "steps": self.sim.steps, "time_s": self.sim.time,
                           "capacity": self.capacity, "arch": self.cfg.run.arch,
                           "precision": self.cfg.run.precision, "stiffness_scale": self.cfg.model.stiffness_scale,
                           "neighbor_builds": self.sim.grid.builds if self.sim.grid else 0},
            "fill": getattr(self, "fill_state", None),
            "end": bed,
            "discharge": {"opened_at_s": book.t_open, "discharged_g": 1e3 * book.discharged_mass,
                          "last_outflow_s": book.last_discharge_t if book.discharged_count else None,
                          "discharged_particles": book.discharged_count},
            "steady": self.steady_stats(),
            "residence_time": {"recycled": stats(book.residence_recycled), "initial": stats(book.residence)},
            "outputs": {"timeseries": "timeseries.csv", "gif": gif.name if gif else None,
                        "checkpoint": ckpt.name if ckpt else None},
            "timings_s": {**{k: round(v, 3) for k, v in self.timings.items()},
                          "total": round(_time.perf_counter() - self._t_start, 3)},
            "real_time_factor": self.real_time_factor(),
            **self.summary_extra,
        }
        if self.thermal is not None:
            steady = summary["steady"]
            summary["thermal"] = self.thermal.summary(self.rows, steady.get("start_s"))
            summary["outputs"]["temperature_gif"] = "temperature.gif" if gif else None
        (self.out / "summary.json").write_text(json.dumps(summary, indent=2, default=_json_default))
        return summary

    def real_time_factor(self) -> float | None:
        """Wall seconds per simulated second of this execution (from its start, compilation and the
        watchers included, time the user paused excluded: ``timings["paused_s"]``); None before any
        time has been simulated."""
        sim_s = self.sim.time - getattr(self, "_t_sim_start", 0.0)
        if sim_s <= 0:
            return None
        wall = _time.perf_counter() - self._t_start - self.timings.get("paused_s", 0.0)
        return round(wall / sim_s, 3)

    def _host_state(self) -> dict:
        st = self.bookkeeping
        scalars = {"phase": st.phase, "t_open": st.t_open, "pending": st.pending,
                   "discharged_mass": st.discharged_mass, "discharged_count": st.discharged_count,
                   "last_discharge_t": st.last_discharge_t, "next_uid": st.next_uid, "lift_until": st.lift_until,
                   "sorts": self.sorts, "t_sorted": self.t_sorted,
                   "rng": self.rng.bit_generator.state,
                   "fill_state": getattr(self, "fill_state", None), "timings": self.timings,
                   "interval_mass": self._interval_mass,
                   "frames": 0 if self._recorder is None else self._recorder.count,
                   "last_sample_t": None if self.last_sample is None else self.last_sample.t,
                   "thermal": None if self.thermal is None else self.thermal.state()}
        last = {}
        if self.last_sample is not None:
            # the next sample's displacement velocities and mass flow span the resume
            last = {"last_position": self.last_sample.position, "last_generation": self.last_sample.generation,
                    "last_active": self.last_sample.active}
        return {**last, "t_insert": st.t_insert, "generation": st.generation, "recycled": st.recycled, "uid": st.uid,
                "residence": np.array(st.residence), "residence_recycled": np.array(st.residence_recycled),
                "host_json": np.array(json.dumps(scalars, default=_json_default))}

    def checkpoint(self) -> Path:
        """Write the full state (engine + run bookkeeping) to checkpoint.npz, atomically."""
        tmp = self.out / "checkpoint.tmp.npz"
        self.sim.save_checkpoint(tmp, extra=self._host_state())
        path = self.out / "checkpoint.npz"
        tmp.replace(path)
        return path

    def _load_state(self, path, start_temperature: float | None = None) -> tuple[dict, dict]:
        """Engine state and particle bookkeeping from a checkpoint: (its arrays, its host scalars)."""
        x = self.sim.load_checkpoint(path, start_temperature=start_temperature)
        st = self.bookkeeping
        st.t_insert, st.generation, st.recycled = x["t_insert"], x["generation"], x["recycled"].astype(bool)
        st.residence, st.residence_recycled = x["residence"].tolist(), x["residence_recycled"].tolist()
        h = json.loads(str(x["host_json"]))
        if "uid" in x:
            st.uid, st.next_uid = x["uid"], h["next_uid"]
        else:  # a checkpoint written before ids were kept: number the slots
            st.uid, st.next_uid = np.arange(len(st.t_insert), dtype=np.int64), len(st.t_insert)
        st.phase, st.t_open = h["phase"], h["t_open"]
        return x, h

    def start_from(self, state: "start.StartState") -> None:
        """Continue another run's discharge state (``run.start_from``) with this run's model: the particles,
        their insertion times and the opening time are the state's; the discharge counters, the outputs and
        the random stream (run.seed) are this run's own; with heat transfer every particle starts at the
        inlet temperature."""
        t_in = None if self.thermal is None else self.cfg.thermal.inlet_temperature_C + CELSIUS
        _, h = self._load_state(state.path, start_temperature=t_in)
        st = self.bookkeeping
        st.residence, st.residence_recycled = [], []
        st.pending, st.last_discharge_t = h["pending"], self.sim.time
        self.fill_state = h["fill_state"]
        self.sim.set_gate("outlet", True)
        if self.thermal is not None:
            self.thermal.start_now()

    def _restore(self) -> None:
        path = self.out / "checkpoint.npz"
        if not path.exists():
            raise ConfigError(f"cannot resume: no checkpoint.npz in {self.out}")
        x, h = self._load_state(path)
        st = self.bookkeeping
        if self.tracks is not None:
            self.tracks.truncate(self.sim.time)
        st.pending = h["pending"]
        # the count and time of the sorts carry on through a resume (summary.json, the bench's sort clock)
        self.sorts, self.t_sorted = h.get("sorts", self.sorts), h.get("t_sorted", self.t_sorted)
        st.discharged_mass, st.discharged_count = h["discharged_mass"], h["discharged_count"]
        st.last_discharge_t = h["last_discharge_t"]
        st.lift_until = h.get("lift_until", 0.0)
        self._interval_mass = h.get("interval_mass", 0.0)
        if h.get("last_sample_t") is not None and "last_position" in x:
            self.last_sample = Sample(h["last_sample_t"], x["last_position"], x["last_generation"],
                                      x["last_active"].astype(bool))
        self.rng.bit_generator.state = h["rng"]
        if self.thermal is not None and h.get("thermal") is not None:
            self.thermal.restore(h["thermal"])
        if h["fill_state"] is not None:
            self.fill_state = h["fill_state"]
        self.timings.update(h["timings"])
        self._restore_outputs(h.get("frames"))
        csv_path = self.out / "timeseries.csv"
        if csv_path.exists():
            with csv_path.open() as fh:
                for r in csv.DictReader(fh):
                    if float(r["t_s"]) <= self.sim.time + 1e-9:
                        self.rows.append({k: (v if k == "phase" else float(v)) for k, v in r.items()})
            # rewrite the CSV up to the checkpoint, then append
            with csv_path.open("w", newline="") as fh:
                w = csv.DictWriter(fh, fieldnames=list(self.rows[0]) if self.rows else [])
                if self.rows:
                    w.writeheader()
                    w.writerows(self.rows)
            if self.rows:
                self._csv_file = csv_path.open("a", newline="")
                self._csv = csv.DictWriter(self._csv_file, fieldnames=list(self.rows[0]))


def _json_default(o):
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(type(o))


def run_exchanger(cfg: RunConfig, out_dir, progress: bool = False, resume: bool = False) -> dict:
    """Run one exchanger discharge and return its summary (also written to summary.json).

    ``resume=True`` continues the run in ``out_dir`` from its checkpoint (``cfg`` may extend
    ``run.discharge_s``).
    """
    return ExchangerRun(cfg, out_dir, progress=progress).execute(resume=resume)
