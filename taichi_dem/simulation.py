"""The Simulation: particles, walls, contact laws and the time loop.

One step (velocity Verlet, kick–drift–kick, for translation and rotation of spheres)::

    v += ½ Δt F/m,  ω += ½ Δt T/I,  x += Δt v        (kick–drift)
    rebuild neighbour lists if any particle moved more than skin/2
    F = m g + Σ walls + Σ neighbours,  T likewise     (each pair computed once, by its owner;
                                                       the partner's share into the owner
                                                       chunk's accumulator, no atomics on the CPU)
    v += ½ Δt F/m,  ω += ½ Δt T/I                    (kick), then outlet discharge

Second order for the conservative part; damping forces use the half-step velocity, as in
LAMMPS and LIGGGHTS. Default Δt = 0.2 T_R (Rayleigh time of the smallest particle); a Δt
above 0.5 T_R is refused.
"""


import math
import time as _time

import numpy as np
import taichi as ti

from taichi_dem import runtime
from taichi_dem.contact import get_law
from taichi_dem.contact.params import fill_pair_field, pair_params_type
from taichi_dem.errors import ConfigError, SimulationError
from taichi_dem.materials import Interaction, Material, PairTable, rayleigh_time_step
from taichi_dem.neighbors import WALL_KEY, NeighborGrid
from taichi_dem.state import ParticleState
from taichi_dem.walls.wallset import WallSet

#: default time step as a fraction of the Rayleigh time (DEM practice: 0.1–0.3)
DT_SAFETY = 0.2
#: largest accepted time step as a fraction of the Rayleigh time
DT_LIMIT = 0.5
#: neighbour lists are rebuilt when a particle would get within this fraction of skin/2
REBUILD_MARGIN = 1e-3
#: capacity up to which execution="auto" runs single-threaded multi-step launches (a packed box on
#: 2 threads: "threads" 13.6-14.1 M particle-steps/s at 1,000 particles, serial 7.2-7.5)
SERIAL_CAPACITY = 1000
#: iterations of the outer loop per worker in the "threads" kernel: Taichi's CPU range-for hands
#: out chunks of at most 512 iterations, so iterations G apart always fall in different tasks
THREAD_STRIDE = 4096
#: spins of a barrier before the run is declared stuck (seconds at ~20 ns per spin)
BARRIER_SPINS = 1 << 30
#: entries of a neighbour row listed per block by the force pass's branch-free sweep (a local array)
ROW_BLOCK = 32


@ti.func
def _rotate_into_plane(h, n):
    """Project a history vector onto the plane normal to n, keeping its length."""
    hp = h - h.dot(n) * n
    mp2 = hp.norm_sqr()
    out = hp
    if mp2 > 0.0:  # zero for a new contact: no work
        out = hp * ti.sqrt(h.norm_sqr() / mp2)  # one root instead of two
    return out


@ti.data_oriented
class Simulation:
    """A DEM simulation of spheres among analytic walls.

    Parameters
    ----------
    materials : list of Material
        Particle and wall materials.
    interactions : list of Interaction
        Coefficients for each pair of materials that can touch (particle–particle and
        particle–wall); a missing pair is an error.
    walls : list of Plane, Cylinder, Slot
    gravity : 3-vector [m/s²]
    dt : float or None
        Time step [s]. None: ``DT_SAFETY`` × Rayleigh time of the smallest particle, fixed at
        the first run. A value above ``DT_LIMIT`` × Rayleigh time is refused.
    capacity : int
        Maximum number of particles alive at once.
    arch : {"cpu", "cuda", "vulkan", "metal"}
    precision : {"f32", "f64"}
    contact_model : str
        Name in :data:`taichi_dem.contact.NORMAL_TANGENTIAL` (``"hertz_mindlin"``).
    rolling_model : str
        Name in :data:`taichi_dem.contact.ROLLING`: ``"none"``, ``"constant_torque"`` (type A)
        or ``"epsd"`` (type C, default).
    skin : float or None
        Verlet skin [m]; None: 0.25 × the largest diameter (fixed at the first run).
    domain : ((x0, y0, z0), (x1, y1, z1)) or None
        If given, a particle leaving this box stops the run (escaped particle).
    max_neighbors : int
        Sizes the initial pair pool (max_neighbors / 4 entries per particle; it grows when needed).
        Wall contacts are held in the same pool, so their number per particle has no limit.
    check_interval : int
        Steps between NaN / escape checks.
    execution : {"auto", "serial", "threads", "parallel"}
        "serial" runs many steps per single-threaded kernel launch, neighbour builds included;
        "parallel" one multi-threaded launch per phase (three a step); "threads" many steps per
        launch on ``threads`` persistent CPU workers that split the particles and meet at spin
        barriers (no thread-pool wake-up per phase, which costs ~0.1 ms a loop on this VM). "auto":
        serial on the CPU up to 1,000 particles of capacity or with one thread; else "threads"
        on the CPU when there are at least as many usable cores as threads, ``accumulate`` is not
        "atomic" and a probe sees the workers run at once (the probe pins the workers one per
        core); else "parallel" (the GPU). Measured on a 2-core VM only (SMT and many-core machines
        untested): bench20k on 2 threads gave 10.5 M particle-steps/s with "threads", 6.6-6.8 M
        with "parallel". A spinning worker stalls while the other is descheduled, so "parallel"
        may be the better choice on a machine shared with other busy processes. Every mode sums
        each particle's forces in the same order (for one chunk count, see ``accumulate``): the
        particle states are identical (the clock
        ``time`` is summed per step in "parallel" and per launch in the others, so discharge
        times agree to rounding only).
    threads : int or None
        CPU threads (None: all cores).
    accumulate : {"auto", "chunks", "atomic"}
        How the partner's share of a pair reaches it. "chunks" (the CPU default): one
        accumulator per chunk of particles, a chunk per thread, no atomics; the bits depend on
        the chunk count (the threads) only, not on the execution mode. "atomic" (the GPU
        default): one accumulator, atomic adds, summation order left to the hardware.
    """

    def __init__(
        self,
        materials: list[Material],
        interactions: list[Interaction],
        walls: list | tuple = (),
        gravity=(0.0, 0.0, -9.81),
        dt: float | None = None,
        capacity: int = 1000,
        arch: str = "cpu",
        precision: str = "f32",
        contact_model: str = "hertz_mindlin",
        rolling_model: str = "epsd",
        skin: float | None = None,
        domain=None,
        max_neighbors: int = 16,
        check_interval: int = 100,
        execution: str = "auto",
        threads: int | None = None,
        accumulate: str = "auto",
    ):
        runtime.ensure(arch, precision, threads)
        self.arch, self.precision = arch, precision
        self.fp = runtime.PRECISIONS[precision]
        self.table = PairTable(list(materials), list(interactions))
        self.contact_model, self.rolling_model = contact_model, rolling_model
        self._law = get_law("normal_tangential", contact_model)
        self._rolling = get_law("rolling", rolling_model)
        if dt is not None and not dt > 0:
            raise ConfigError(f"dt must be > 0 s, got {dt}")
        self._dt_requested = dt
        self.dt: float | None = None
        if skin is not None and not skin >= 0:
            raise ConfigError(f"skin must be >= 0 m, got {skin}")
        self._skin_requested = skin
        if check_interval < 1:
            raise ConfigError(f"check_interval must be >= 1, got {check_interval}")
        self.check_interval = int(check_interval)
        if execution not in ("auto", "serial", "threads", "parallel"):
            raise ConfigError(f"execution must be 'auto', 'serial', 'threads' or 'parallel', got {execution!r}")
        n_threads = int(threads or runtime.pool_threads())
        if execution == "auto":
            on_cpu = runtime.actual_arch() in ("x64", "arm64")
            if on_cpu and (capacity <= SERIAL_CAPACITY or n_threads < 2):
                execution = "serial"
            elif (on_cpu and accumulate != "atomic" and n_threads <= runtime.usable_cores()
                  and runtime.workers_run_together(n_threads)):
                execution = "threads"
            else:
                execution = "parallel"
        elif execution == "threads":
            if runtime.actual_arch() not in ("x64", "arm64"):
                raise ConfigError(f"execution='threads' is for the CPU backend, not {runtime.actual_arch()}")
            if not 2 <= n_threads <= runtime.usable_cores():
                raise ConfigError(f"execution='threads' needs 2 <= threads <= {runtime.usable_cores()} usable cores "
                                  f"(spinning workers must not share a core), got threads={n_threads}")
            if not runtime.workers_run_together(n_threads):
                raise ConfigError(f"execution='threads': the {n_threads} CPU workers did not run at the same time "
                                  f"(probe); use 'serial' or 'parallel'")
        self.execution = execution
        self.serial = execution == "serial"
        self.n_threads = n_threads if execution == "threads" else 1
        # Force accumulation. CPU: the particles are split into ``chunks`` ranges of equal work
        # (one per pool thread), each swept in slot order by one thread, which adds the partner's
        # share of each pair into the chunk's own accumulator (plain loads and stores: no other
        # thread writes it); a last pass sums a particle's own rows and the chunks' accumulators
        # in chunk order. The summation order depends on the chunk count only, so every
        # execution mode gives the same bits for the same count. GPU:
        # one accumulator with atomic adds (the order is the hardware's).
        if accumulate not in ("auto", "chunks", "atomic"):
            raise ConfigError(f"accumulate must be 'auto', 'chunks' or 'atomic', got {accumulate!r}")
        if accumulate == "auto":
            accumulate = "chunks" if runtime.actual_arch() in ("x64", "arm64") else "atomic"
        if accumulate == "atomic" and execution == "threads":
            raise ConfigError("accumulate='atomic' is for execution='parallel' or 'serial', not 'threads'")
        self.accumulate = accumulate
        self.atomic = accumulate == "atomic"
        self.chunks = 1 if self.atomic else n_threads
        self.domain = None
        if domain is not None:
            lo, hi = (np.asarray(domain[0], float), np.asarray(domain[1], float))
            if lo.shape != (3,) or hi.shape != (3,) or np.any(hi <= lo):
                raise ConfigError(f"domain must be ((x0,y0,z0),(x1,y1,z1)) with x1 > x0 etc., got {domain}")
            self.domain = (lo, hi)

        self.walls = WallSet(list(walls), self.table.index, self.fp)
        for w in self.walls.ordered:
            self.table.material(w.material)
        self.particles = ParticleState(capacity, self.fp)
        self.capacity = self.particles.capacity

        nm = len(self.table.materials)
        self.pair = pair_params_type(self.fp).field(shape=(nm, nm))
        fill_pair_field(self.pair, self.table)
        self.wall_mat = ti.field(ti.i32, shape=max(1, self.walls.count))
        for k, m in enumerate(self.walls.materials):
            self.wall_mat[k] = m
        self.gravity = ti.Vector.field(3, self.fp, shape=())
        self.gravity[None] = np.asarray(gravity, float)

        if self.walls.count > 31:
            raise ConfigError(f"at most 31 walls are supported, got {self.walls.count}")

        self.disp = ti.field(self.fp, shape=2)  # max displacement since build: now, after next drift
        self.flags = ti.field(ti.i32, shape=4)  # 0 rebuild due, 1 first NaN, 2 first escape, 3 moved > skin/2
        # "threads" kernel: barrier counter, abort flag, steps done; particle split; per-worker displacements
        # (counter and abort flag at [16], [17]: a cache line of their own, not shared with hot
        # data like the gravity or wall counts, which the spinning worker would keep stealing)
        self.bar = ti.field(ti.i32, shape=48)
        self.split = ti.field(ti.i32, shape=self.chunks + 1)  # chunk k: particles split[k] .. split[k+1]
        vec3 = ti.types.vector(3, self.fp)
        # partner shares of force and torque, per chunk; zero between steps (the last pass clears them)
        self.acc_f = vec3.field(shape=(self.chunks, self.capacity))
        self.acc_t = vec3.field(shape=(self.chunks, self.capacity))
        self.tdisp = ti.field(self.fp, shape=(self.n_threads, 2))
        self.rm_count = ti.field(ti.i32, shape=())
        self.rm_id = ti.field(ti.i32, shape=self.capacity)
        self.rm_tag = ti.field(ti.i32, shape=self.capacity)
        self.rm_slot = ti.field(ti.i32, shape=self.capacity)
        self.rm_time = ti.field(ti.f64, shape=self.capacity)
        self.rm_mass = ti.field(ti.f64, shape=self.capacity)

        self._split_np = np.zeros(self.chunks + 1, np.int32)  # the chunks as the device holds them
        self._split_dirty = True
        self._max_neighbors = int(max_neighbors)
        self.grid: NeighborGrid | None = None
        self._need_build = True
        self._forces_valid = False
        self._r_max = 0.0
        self._r_min_by_mat: dict[int, float] = {}
        self._discharged: list[np.ndarray] = []
        self.time = 0.0
        self.steps = 0
        self.timings = {"build": 0.0, "forces": 0.0, "integrate": 0.0, "checks": 0.0}

    # ------------------------------------------------------------------ particles
    def add_particles(self, position, radius, material: str, velocity=None, angular_velocity=None,
                      tag=None) -> np.ndarray:
        """Add spheres of one material in free slots; returns their indices.

        ``radius`` is a scalar or one value per particle (polydisperse); ``tag`` is an integer
        per particle kept for colouring and tracking.
        """
        mat = self.table.material(material)
        mid = self.table.index[material]
        for w in self.walls.ordered:
            self.table.require(material, w.material)
        self.table.require(material, material)
        rad = np.asarray(radius, dtype=float)
        if self.dt is not None:
            t_r = rayleigh_time_step(float(np.min(rad)), mat)
            if self.dt > DT_LIMIT * t_r:
                raise ConfigError(
                    f"dt = {self.dt:.4g} s exceeds the stable limit {DT_LIMIT} × Rayleigh time = "
                    f"{DT_LIMIT * t_r:.4g} s for the new particles (radius {float(np.min(rad)):.4g} m)"
                )
        idx = self.particles.add(position, radius, mat.density, mid, velocity, angular_velocity, tag)
        if len(idx):
            self._r_max = max(self._r_max, float(np.max(rad)))
            self._r_min_by_mat[mid] = min(self._r_min_by_mat.get(mid, np.inf), float(np.min(rad)))
            self._need_build = True
            self._forces_valid = False
            self._split_dirty = True
        return idx

    def remove_particles(self, indices) -> None:
        """Deactivate particles (their slots become free for later additions)."""
        self.particles.remove(indices)
        self._forces_valid = False
        self._split_dirty = True
        self._need_build = True  # the chunks are split from lists built now

    # ------------------------------------------------------------------ time step
    def rayleigh_time(self) -> float:
        """Smallest Rayleigh time over the particles added so far [s]."""
        if not self._r_min_by_mat:
            raise ConfigError("no particles: the Rayleigh time step needs at least one particle")
        return min(rayleigh_time_step(r, self.table.materials[m]) for m, r in self._r_min_by_mat.items())

    def _resolve(self) -> None:
        if self.dt is None:
            t_r = self.rayleigh_time()
            if self._dt_requested is None:
                self.dt = DT_SAFETY * t_r
            else:
                if self._dt_requested > DT_LIMIT * t_r:
                    raise ConfigError(
                        f"dt = {self._dt_requested:.4g} s exceeds the stable limit {DT_LIMIT} × Rayleigh "
                        f"time = {DT_LIMIT * t_r:.4g} s (T_R = {t_r:.4g} s); use dt <= {DT_LIMIT * t_r:.4g}"
                    )
                self.dt = float(self._dt_requested)
        if self.grid is None:
            skin = self._skin_requested
            if skin is None:
                skin = 0.25 * 2.0 * self._r_max
            self.grid = NeighborGrid(self.particles, self.walls, self.fp, skin, self._max_neighbors,
                                     serial=self.serial)

    # ------------------------------------------------------------------ kernels
    @ti.func
    def _resolve_contact(self, delta, n, vi, vj, wi, wj, li, lj, r_star, m_star, i_roll, p, ft_old, mr_old, dt):
        """Force and torque on body i, torque on body j, from one contact; the updated histories."""
        vc = vi - vj + (li * wi + lj * wj).cross(n)
        rate = vc.dot(n)  # dδ/dt > 0 approaching (n points from i to j)
        vt = vc - rate * n
        ft0 = _rotate_into_plane(ft_old, n)
        mr0 = _rotate_into_plane(mr_old, n)
        fn, ft, ft_hist, kn = self._law(delta, rate, vt, ft0, r_star, m_star, p, dt)
        wrel = wi - wj
        wr = wrel - wrel.dot(n) * n
        mr, mr_hist = self._rolling(wr, mr0, fn, kn, r_star, i_roll, p, dt)
        force = -fn * n + ft
        lever = n.cross(ft)
        torque = li * lever + mr
        torque_j = lj * lever - mr  # j feels −force at −lj n, and −mr
        return force, torque, torque_j, ft_hist, mr_hist

    @ti.func
    def _wall_entry(self, i, L, p, pi, ri, dt):
        """Force and torque on particle i from the wall of pool entry p (history in the entry)."""
        st = self.particles
        wl = self.walls
        wid = L.key[p] + WALL_KEY
        d = -1.0
        nv = ti.Vector([0.0, 0.0, 0.0])
        if wid < wl.n_planes:  # wall ids: planes, cylinders, slots
            d, nv = wl.plane_gap(wid, pi, ri)
        elif wid < wl.n_planes + wl.n_cyl:
            d, nv = wl.cylinder_gap(wid - wl.n_planes, pi, ri)
        else:
            d, nv = wl.slot_gap(wid - wl.n_planes - wl.n_cyl, pi, ri)
        f = ti.Vector([0.0, 0.0, 0.0])
        t = ti.Vector([0.0, 0.0, 0.0])
        if d > 0.0:
            m = st.mass[i]
            p_ = self.pair[st.material[i], self.wall_mat[wid]]
            zero = ti.Vector([0.0, 0.0, 0.0])
            f, t, tj, fh, mh = self._resolve_contact(
                d, nv, st.vel[i], zero, st.omega[i], zero, ri - d, 0.0, ri, m,
                st.inertia[i] + m * ri * ri, p_, L.ft[p], L.mr[p], dt)
            L.ft[p] = fh
            L.mr[p] = mh
        else:  # contact open: history dropped
            L.ft[p] = ti.Vector([0.0, 0.0, 0.0])
            L.mr[p] = ti.Vector([0.0, 0.0, 0.0])
        return f, t

    @ti.func
    def _walls_i(self, i, L, pi, ri, dt):
        """Force and torque on particle i from the walls near it, and the row's first partner entry.

        Wall entries (key < 0) lead every row, so the scan stops at the first partner instead of
        reading the whole row twice (at 20k particles the scan alone cost a third of the walls' time).
        """
        f = ti.Vector([0.0, 0.0, 0.0])
        t = ti.Vector([0.0, 0.0, 0.0])
        p = L.start[i]
        p1 = L.start[i + 1]
        # no short-circuit `and` in Taichi: key[p1] may be read, the pool's spare entry covers it
        while p < p1 and L.key[p] < 0:
            df, dm = self._wall_entry(i, L, p, pi, ri, dt)
            f += df
            t += dm
            p += 1
        return f, t, p

    @ti.func
    def _pair(self, j, dvec, d2, ri, vi, wi, mi, ii, mat_i, ft_old, mr_old, dt):
        """Contact of particle i (radius, velocity, spin, mass, inertia about the centre + m r² and
        material, read once per row by the caller) with particle j at centre offset dvec
        (|dvec|² = d2 < (ri + rj)²): (touching, force on i, torque on i, torque on j, ft_new,
        mr_new); j feels −force. All zero when not touching (rounding, or coincident centres)."""
        st = self.particles
        touching = 0
        df = ti.Vector([0.0, 0.0, 0.0])
        dm = ti.Vector([0.0, 0.0, 0.0])
        dmj = ti.Vector([0.0, 0.0, 0.0])
        fh = ti.Vector([0.0, 0.0, 0.0])
        mh = ti.Vector([0.0, 0.0, 0.0])
        rj = st.radius[j]
        dist = ti.sqrt(d2)
        delta = ri + rj - dist
        if delta > 0.0 and dist > 0.0:
            touching = 1
            nv = dvec / dist
            mj = st.mass[j]
            r_star = ri * rj / (ri + rj)
            m_star = mi * mj / (mi + mj)
            ij = st.inertia[j] + mj * rj * rj
            i_roll = ii * ij / (ii + ij)
            p = self.pair[mat_i, st.material[j]]
            df, dm, dmj, fh, mh = self._resolve_contact(
                delta, nv, vi, st.vel[j], wi, st.omega[j],
                ri - 0.5 * delta, rj - 0.5 * delta, r_star, m_star, i_roll, p,
                ft_old, mr_old, dt)
        return touching, df, dm, dmj, fh, mh

    @ti.func
    def _forces_own(self, i, L, k, dt):
        """Pass 1 for particle i of chunk k: m g + walls + its own row's partners j > i, each pair
        computed here once; the partner's share goes to chunk k's accumulator (atomically on a GPU).

        The row is read in blocks of ``ROW_BLOCK`` entries, twice: a branch-free sweep lists the
        entries within reach (and clears the others' histories), then the contact law runs on the
        listed ones. About half of the entries are within the skin only, at random: one loop with
        an `if touching` mispredicted that branch so often that it took a fifth of the force pass.
        The sums run in row order as before."""
        st = self.particles
        if st.active[i] == 1:
            mi = st.mass[i]
            f = mi * self.gravity[None]
            t = ti.Vector([0.0, 0.0, 0.0])
            pi = st.pos[i]
            ri = st.radius[i]
            df, dm, p0 = self._walls_i(i, L, pi, ri, dt)
            f += df
            t += dm
            # i's own values once per row: the pool writes below may alias them for the compiler
            vi = st.vel[i]
            wi = st.omega[i]
            ii = st.inertia[i] + mi * ri * ri
            mat_i = st.material[i]
            p1 = L.start[i + 1]
            near = ti.Vector([0] * ROW_BLOCK, dt=ti.i32)
            b = p0
            while b < p1:
                b1 = ti.min(b + ROW_BLOCK, p1)
                cnt = 0
                for p in range(b, b1):
                    j = L.key[p]
                    dvec = st.pos[j] - pi
                    rs = ri + st.radius[j]
                    inside = ti.select(st.active[j] == 1 and dvec.norm_sqr() < rs * rs, 1, 0)
                    near[cnt] = p
                    cnt += inside
                    keep = ti.cast(inside, self.fp)  # out of reach: history dropped (× 0, no branch)
                    L.ft[p] = L.ft[p] * keep
                    L.mr[p] = L.mr[p] * keep
                for c in range(cnt):
                    p = near[c]
                    j = L.key[p]  # once: the history stores below may alias the key for the compiler
                    dvec = st.pos[j] - pi
                    touching, df2, dm2, dmj, fh, mh = self._pair(j, dvec, dvec.norm_sqr(), ri, vi, wi, mi, ii,
                                                                 mat_i, L.ft[p], L.mr[p], dt)
                    L.ft[p] = fh  # zero when the contact is open: history dropped
                    L.mr[p] = mh
                    if touching == 1:
                        f += df2
                        t += dm2
                        if ti.static(self.atomic):
                            ti.atomic_add(self.acc_f[0, j], -df2)
                            ti.atomic_add(self.acc_t[0, j], dmj)
                        else:
                            # only this chunk's thread writes row k: a plain load and store (`+=` on a
                            # field in a parallel loop compiles to an atomic compare-and-swap loop)
                            self.acc_f[k, j] = self.acc_f[k, j] - df2
                            self.acc_t[k, j] = self.acc_t[k, j] + dmj
                b = b1
            st.force[i] = f
            st.torque[i] = t

    @ti.func
    def _forces_gather(self, i):
        """Pass 2 for particle i: add the shares of the pairs held by partners j < i, chunk by
        chunk, and clear the accumulators for the next step."""
        st = self.particles
        f = st.force[i]
        t = st.torque[i]
        zero = ti.Vector([0.0, 0.0, 0.0])
        for k in ti.static(range(self.chunks)):
            f += self.acc_f[k, i]
            t += self.acc_t[k, i]
            self.acc_f[k, i] = zero
            self.acc_t[k, i] = zero
        st.force[i] = f
        st.torque[i] = t

    @ti.func
    def _forces_chunk(self, L, k, dt):
        """Pass 1 over chunk k, in slot order (the order of the sums in its accumulator)."""
        for i in range(self.split[k], self.split[k + 1]):
            self._forces_own(i, L, k, dt)

    @ti.func
    def _kick_drift_i(self, i, dt):
        # loads and stores, not `+=`: inside the "threads" kernel's worker loop (not indexed by i)
        # `+=` on a field compiles to an atomic compare-and-swap per component, which made that
        # mode's integration 7-18× slower than a serial loop's
        st = self.particles
        v = st.vel[i] + 0.5 * dt * st.force[i] / st.mass[i]
        st.vel[i] = v
        st.omega[i] = st.omega[i] + 0.5 * dt * st.torque[i] / st.inertia[i]
        st.pos[i] = st.pos[i] + dt * v

    @ti.func
    def _kick_end_i(self, i, dt, t_now):
        """Second half kick, outlet discharge; returns (displacement since the last build now,
        displacement after the next drift), which decide whether to rebuild before it."""
        st = self.particles
        st.vel[i] = st.vel[i] + 0.5 * dt * st.force[i] / st.mass[i]  # not `+=`: see _kick_drift_i
        st.omega[i] = st.omega[i] + 0.5 * dt * st.torque[i] / st.inertia[i]
        for k in range(self.walls.n_slots):
            if st.active[i] == 1 and self.walls.slot_discharges(k, st.pos[i], st.radius[i]) == 1:
                st.active[i] = 0
                m = ti.atomic_add(self.rm_count[None], 1)
                if m < self.capacity:
                    self.rm_id[m] = i
                    self.rm_tag[m] = st.tag[i]
                    self.rm_slot[m] = k
                    self.rm_time[m] = t_now
                    self.rm_mass[m] = st.mass[i]
        d_now = 0.0
        d_next = 0.0
        if st.active[i] == 1:
            d_now = (st.pos[i] - st.pos_build[i]).norm()
            x_next = st.pos[i] + dt * (st.vel[i] + 0.5 * dt * st.force[i] / st.mass[i])
            d_next = (x_next - st.pos_build[i]).norm()
        return d_now, d_next

    @ti.kernel
    def _step_parallel(self, n: ti.i32, L: ti.template(), dt: float, t_now: ti.f64, forces_only: ti.i32,
                       half_skin: float, trigger: float) -> ti.i32:
        # three parallel loops = three launches inside one kernel call (kick–drift; owners'
        # pairs, a chunk per thread; partner shares + kick); forces_only=1 evaluates the forces of the current state
        # with zero history increment (run set-up). Returns bit 1 set if the next drift would take
        # a particle past ``trigger`` (rebuild), bit 2 if one has already moved more than ``half_skin``.
        # No float atomic_max over the particles: two threads bouncing one cache line cost more
        # than the whole integration; a flag set by plain stores (all write the same value) is free.
        # every loop at the kernel's top level: a loop inside an `if` would run serially
        self.flags[0] = 0
        self.flags[3] = 0
        for i in range(n):
            if forces_only == 0 and self.particles.active[i] == 1:
                self._kick_drift_i(i, dt)
        if ti.static(self.atomic):
            for i in range(n):
                self._forces_own(i, L, 0, dt * (1 - forces_only))
        else:
            # a chunk per task: Taichi hands out up to 512 iterations per task, so iterations
            # THREAD_STRIDE apart fall in different ones (a small range may go to one thread)
            for kk in range(self.chunks * THREAD_STRIDE):
                if kk % THREAD_STRIDE == 0:
                    self._forces_chunk(L, kk // THREAD_STRIDE, dt * (1 - forces_only))
        for i in range(n):
            if self.particles.active[i] == 1:
                self._forces_gather(i)
                if forces_only == 0:
                    d_now, d_next = self._kick_end_i(i, dt, t_now)
                    if d_next > trigger:
                        self.flags[0] = 1
                    if d_now > half_skin:
                        self.flags[3] = 1
        return self.flags[0] | (2 * self.flags[3])

    @ti.func
    def _sync(self, gen, nt: ti.template()):
        """Barrier between the phases of a step for nt > 1 workers (none for one); the new count."""
        g = gen
        if ti.static(nt > 1):
            g += nt
            self._barrier(g)
        return g

    @ti.func
    def _step_block(self, L, dt, t_now, forces_only, w, nt: ti.template(), gen):
        """One step of worker w of nt: its chunks' particles (drift | own pairs | partner shares +
        kick, a barrier between the phases); forces_only=1: one force evaluation of the current
        state with zero history increment. Returns the displacement maxima of all workers (now,
        after the next drift) and the barrier count."""
        c0 = w * (self.chunks // nt)
        c1 = c0 + self.chunks // nt
        lo = self.split[c0]
        hi = self.split[c1]
        if forces_only == 0:
            for i in range(lo, hi):
                if self.particles.active[i] == 1:
                    self._kick_drift_i(i, dt)
        g = self._sync(gen, nt)
        for k in range(c0, c1):
            self._forces_chunk(L, k, dt * (1 - forces_only))
        g = self._sync(g, nt)
        d_now_max = 0.0
        d_next_max = 0.0
        for i in range(lo, hi):
            if self.particles.active[i] == 1:
                self._forces_gather(i)
                if forces_only == 0:
                    d_now, d_next = self._kick_end_i(i, dt, t_now)
                    d_now_max = ti.max(d_now_max, d_now)
                    d_next_max = ti.max(d_next_max, d_next)
        if ti.static(nt > 1):
            self.tdisp[w, 0] = d_now_max
            self.tdisp[w, 1] = d_next_max
            g = self._sync(g, nt)
            # every worker reads all maxima before any can write the next step's (after the next barrier)
            for k in range(nt):
                d_now_max = ti.max(d_now_max, self.tdisp[k, 0])
                d_next_max = ti.max(d_next_max, self.tdisp[k, 1])
        return d_now_max, d_next_max, g

    @ti.kernel
    def _steps_serial(self, n: ti.i32, L: ti.template(), dt: float, t0: ti.f64, nsteps: ti.i32,
                      half_skin: float, forces_only: ti.i32) -> ti.i32:
        # Small systems: many whole steps in one single-threaded launch (launch overhead would
        # dominate); stops early when the next drift would take a particle past skin/2.
        # forces_only=1: one force evaluation of the current state, zero history increment.
        s = 0
        go = True
        while go and (s < nsteps or forces_only == 1):
            t_now = t0 + ti.cast(s + 1, ti.f64) * dt
            d_now_max, d_next_max, g = self._step_block(L, dt, t_now, forces_only, 0, 1, 0)
            self.disp[0] = d_now_max
            self.disp[1] = d_next_max
            s += 1
            if d_next_max > half_skin or forces_only == 1:
                go = False
        return s

    @ti.func
    def _barrier(self, target):
        """Spin until ``target`` arrivals at the counter (all workers at this barrier), or abort."""
        ti.atomic_add(self.bar[16], 1)
        spins = 0
        # atomic reads: a plain load of the counter could be hoisted out of the loop
        while ti.atomic_add(self.bar[16], 0) < target and ti.atomic_add(self.bar[17], 0) == 0:
            spins += 1
            if spins > BARRIER_SPINS:
                self.bar[17] = 1  # stuck (a worker never came): every worker leaves

    @ti.kernel
    def _steps_threads(self, n: ti.i32, L: ti.template(), dt: float, t0: ti.f64, nsteps: ti.i32,
                       half_skin: float, nt: ti.template()) -> ti.i32:
        # Many whole steps in one launch on nt persistent workers: worker w owns the particles of
        # its chunks and the workers meet at a spin barrier between the phases of a
        # step, which the one-launch-per-phase scheme pays for with a thread-pool wake-up each.
        # Stops when the next drift would take a particle past skin/2 (all workers take the same
        # decision from the same maxima).
        self.bar[16] = 0
        self.bar[17] = 0
        self.bar[2] = 0
        for tt in range(nt * THREAD_STRIDE):
            if tt % THREAD_STRIDE == 0:
                w = tt // THREAD_STRIDE
                gen = 0
                s = 0
                go = True
                d_now_max = 0.0
                d_next_max = 0.0
                while go and s < nsteps:
                    t_now = t0 + ti.cast(s + 1, ti.f64) * dt
                    d_now_max, d_next_max, gen = self._step_block(L, dt, t_now, 0, w, nt, gen)
                    s += 1
                    if d_next_max > half_skin or self.bar[17] != 0:
                        go = False
                if w == 0:
                    self.disp[0] = d_now_max
                    self.disp[1] = d_next_max
                    self.bar[2] = s
        return self.bar[2] - 1000000 * self.bar[17]

    @ti.kernel
    def _profile_part(self, n: ti.i32, L: ti.template(), dt: float, part: ti.template()):
        # Benchmark only: one phase of a step on its own, to time it (see sweeps.bench).
        st = self.particles
        for i in range(n):
            if st.active[i] == 1:
                if ti.static(part == "walls"):
                    f, t, _ = self._walls_i(i, L, st.pos[i], st.radius[i], 0.0)
                    st.force[i] = f
                    st.torque[i] = t

    @ti.kernel
    def _contact_count(self, n: ti.i32, L: ti.template()) -> ti.i32:
        st = self.particles
        c = 0
        for i in range(n):
            if st.active[i] == 1:
                for p in range(L.start[i], L.start[i + 1]):
                    j = L.key[p]
                    if j >= 0:
                        if st.active[j] == 1 and (st.pos[j] - st.pos[i]).norm() < st.radius[i] + st.radius[j]:
                            c += 1
        return c

    def contact_count(self) -> int:
        """Number of touching particle pairs now."""
        self._setup()
        return int(self._contact_count(self.particles.high, self.grid.pool))

    @ti.kernel
    def _check_k(self, n: ti.i32, use_domain: ti.i32, lo: ti.types.vector(3, ti.f64),
                 hi: ti.types.vector(3, ti.f64)):
        st = self.particles
        for i in range(n):
            if st.active[i] == 1:
                p = st.pos[i]
                v = st.vel[i]
                w = st.omega[i]
                bad = False
                for d in ti.static(range(3)):
                    if not (ti.abs(p[d]) < 1e30 and ti.abs(v[d]) < 1e30 and ti.abs(w[d]) < 1e30):
                        bad = True  # NaN compares false
                if bad:
                    ti.atomic_min(self.flags[1], i)
                elif use_domain == 1:
                    for d in ti.static(range(3)):
                        if p[d] < lo[d] or p[d] > hi[d]:
                            ti.atomic_min(self.flags[2], i)

    # ------------------------------------------------------------------ running
    def _setup(self) -> None:
        self._resolve()
        if self._need_build:
            self._build()
        self._chunk()
        if not self._forces_valid:
            # initial forces with zero history increment: repeated setups do not advance history
            n, dt = self.particles.high, self.dt
            if self.serial:
                self._steps_serial(n, self.grid.pool, dt, self.time, 0, 1.0, 1)
            else:
                self._step_parallel(n, self.grid.pool, dt, self.time, 1, 1.0, 1.0)
            self._forces_valid = True

    @ti.kernel
    def _row_work(self, n: ti.i32, L: ti.template()):
        # a live particle's share of a step: its pool entries + 1
        for i in range(n):
            w = 0
            if self.particles.active[i] == 1:
                w = L.start[i + 1] - L.start[i] + 1
            self.grid.cnt[i] = w

    def _chunk(self) -> None:
        """Split the slots 0 .. high into ``chunks`` ranges of equal work (live particles and
        their pool entries, from a neighbour build made now).

        Only when the host added, removed or renumbered particles (a discharge through an outlet
        keeps the split), each of which also asks for a build: the split is made from lists built
        at that step, in any run, so the summation order, and so the bits, do not depend on when
        the lists were last rebuilt (a resumed run rebuilds at once, the straight run later).
        Checkpoints keep the split for the same reason.
        """
        high = self.particles.high
        if not self._split_dirty and self._split_np[-1] == high:
            return
        if self._need_build or self.grid.rows != high:
            self._build()
        self._row_work(high, self.grid.pool)
        cum = np.cumsum(self.grid.cnt.to_numpy()[:high], dtype=np.int64)
        total = int(cum[-1]) if high else 0
        goals = (total * np.arange(1, self.chunks)) // self.chunks
        split = np.zeros(self.chunks + 1, np.int32)
        split[1:-1] = np.searchsorted(cum, goals, side="right") if high else 0
        split[-1] = high
        self._set_split(split)

    def _set_split(self, split) -> None:
        self._split_np = np.asarray(split, np.int32).copy()
        self.split.from_numpy(self._split_np)
        self._split_dirty = False

    def _build(self) -> None:
        t0 = _time.perf_counter()
        self.grid.build(self._r_max)
        self._need_build = False
        self.timings["build"] += _time.perf_counter() - t0

    def _advance(self, nsteps: int) -> int:
        """Advance up to ``nsteps`` whole steps without a rebuild; returns the steps done."""
        if self._need_build or self._split_dirty or not self._forces_valid:
            self._setup()  # particles added or removed by a run() callback
        n = self.particles.high
        dt = self.dt
        half = 0.5 * self.grid.skin
        # rebuild a little before skin/2 is reached: the predicted next drift and the real one
        # differ by rounding, which must never push a particle past skin/2 unnoticed
        trigger = half * (1.0 - REBUILD_MARGIN)
        if self.execution == "serial":
            done = int(self._steps_serial(n, self.grid.pool, dt, self.time, nsteps, trigger, 0))
        elif self.execution == "threads":
            done = int(self._steps_threads(n, self.grid.pool, dt, self.time, nsteps, trigger, self.n_threads))
            if done < 0:
                raise SimulationError(
                    f"the {self.n_threads} CPU workers of execution='threads' stopped meeting at their barrier "
                    f"(t = {self.time:.6g} s); run with execution='parallel'")
        if self.execution == "parallel":
            code = int(self._step_parallel(n, self.grid.pool, dt, self.time + dt, 0, half, trigger))
            done = 1
            far, due = code & 2, code & 1
        else:  # the multi-step kernels leave the maxima: two scalar reads, once per many steps
            far, due = self.disp[0] > half, self.disp[1] > trigger
        self.time += done * dt  # simulated time is kept in float64 whatever the precision
        self.steps += done
        if far:
            s = self.particles.to_numpy()
            a = s["active"]
            d_now = float(np.max(np.linalg.norm(s["position"][a] - self.particles.pos_build.to_numpy()[a], axis=1)))
            raise SimulationError(
                f"a particle moved {d_now:.3g} m since the last neighbour build, more than skin/2 = "
                f"{half:.3g} m within one step (t = {self.time:.6g} s); raise skin or lower dt"
            )
        if due:
            self._build()
        return done

    def step(self) -> None:
        """Advance one time step."""
        self._setup()
        self._advance(1)

    def run(self, steps: int | None = None, duration: float | None = None, callback=None,
            callback_interval: int = 0) -> None:
        """Advance ``steps`` time steps, or ``duration`` seconds of simulated time.

        ``callback(sim)`` is called every ``callback_interval`` steps (0: never). NaN state,
        an escaped particle or an overflowing buffer raise :class:`SimulationError`; outputs the
        caller wrote before stay as they are.
        """
        if (steps is None) == (duration is None):
            raise ConfigError("run() needs exactly one of steps= or duration=")
        self._setup()
        if duration is not None:
            if duration < 0:
                raise ConfigError(f"duration must be >= 0 s, got {duration}")
            steps = int(round(duration / self.dt))
        if steps < 0:
            raise ConfigError(f"steps must be >= 0, got {steps}")
        t0 = _time.perf_counter()
        done = 0
        next_check = self.check_interval
        next_cb = callback_interval if callback is not None and callback_interval > 0 else None
        while done < steps:
            stop = min(steps, next_check, next_cb if next_cb is not None else steps)
            done += self._advance(stop - done)
            if done >= next_check or done == steps:
                self.check()
                next_check = done + self.check_interval
            if next_cb is not None and done >= next_cb:
                callback(self)
                next_cb = done + callback_interval
        ti.sync()
        self.timings["integrate"] += _time.perf_counter() - t0

    def check(self) -> None:
        """Raise SimulationError on NaN or escaped particles."""
        t0 = _time.perf_counter()
        cap = self.capacity
        self.flags[1] = cap
        self.flags[2] = cap
        use = self.domain is not None
        lo, hi = self.domain if use else (np.zeros(3), np.zeros(3))
        self._check_k(self.particles.high, int(use), lo, hi)
        self._drain()
        f = self.flags.to_numpy()
        self.timings["checks"] += _time.perf_counter() - t0
        if f[1] < cap:
            i = int(f[1])
            raise SimulationError(
                f"non-finite state at t = {self.time:.6g} s (step {self.steps}), particle {i}: "
                f"position {self.particles.pos[i].to_numpy()}, velocity {self.particles.vel[i].to_numpy()}; "
                f"the time step dt = {self.dt:.4g} s may be too large for the stiffness or speeds"
            )
        if f[2] < cap:
            i = int(f[2])
            raise SimulationError(
                f"particle {i} escaped the domain {self.domain[0].tolist()}–{self.domain[1].tolist()} m "
                f"at t = {self.time:.6g} s (step {self.steps}); position {self.particles.pos[i].to_numpy()}"
            )

    def _drain(self) -> None:
        m = int(self.rm_count[None])
        if m == 0:
            return
        if m > self.capacity:
            raise SimulationError(f"discharge log overflow: {m} removals > capacity {self.capacity}")
        rec = np.zeros(m, dtype=[("id", "i4"), ("tag", "i4"), ("slot", "i4"), ("time", "f8"), ("mass", "f8")])
        rec["id"] = self.rm_id.to_numpy()[:m]
        rec["tag"] = self.rm_tag.to_numpy()[:m]
        rec["slot"] = self.rm_slot.to_numpy()[:m]
        rec["time"] = self.rm_time.to_numpy()[:m]
        rec["mass"] = self.rm_mass.to_numpy()[:m]
        rec.sort(order=["time", "id"])
        self._discharged.append(rec)
        self.rm_count[None] = 0

    def discharged(self) -> np.ndarray:
        """Particles removed through open slots since the last call: id, tag, slot, time, mass."""
        self._drain()
        out = (np.concatenate(self._discharged) if self._discharged else
               np.zeros(0, dtype=[("id", "i4"), ("tag", "i4"), ("slot", "i4"), ("time", "f8"), ("mass", "f8")]))
        self._discharged = []
        return out

    # ------------------------------------------------------------------ memory order
    def sort_by_cell(self) -> np.ndarray:
        """Renumber the particles in the order of their grid cell, for memory locality.

        A flowing bed scatters neighbours in memory: slots freed at the outlet are refilled at the
        top, so the partners of a particle end up anywhere in the arrays (LAMMPS sorts its atoms by
        bin for the same reason, ``atom_modify sort``). After the sort the active particles hold
        slots ``0 .. n−1`` in the order of their cell in the grid of the last neighbour build (x
        fastest, as the sweep visits the cells; ties by old slot), and the free slots follow. The
        neighbour build that follows is done at once.

        Every particle array moves with its particle (forces too: the step goes on from them);
        contact histories move with their pairs, a pair whose owner (lower slot) changes is held by
        the other partner with its springs negated (the partner feels −ft, −mr). Removal records
        not yet read by :meth:`discharged` are renumbered. The trajectory is the same physics; the
        bits differ from an unsorted run, as each particle's forces are summed in another order.

        Returns
        -------
        perm : int array (capacity,)
            New slot ``k`` holds the particle that was in slot ``perm[k]``: apply it to any host
            array indexed by slot (``a = a[perm]``).
        """
        self._setup()  # a current build: its cell grid orders the sort
        g, st = self.grid, self.particles
        cap, high = self.capacity, st.high
        act = st.active.to_numpy().astype(bool)
        pos = st.pos.to_numpy().astype(np.float64)
        lo, cs = g.lo[None].to_numpy().astype(np.float64), float(g.cell_size[None])
        dims = g.dims[None].to_numpy().astype(np.int64)
        c = np.clip(np.floor((pos - lo) / cs), 0, dims - 1).astype(np.int64)
        cid = np.where(act, c[:, 0] + dims[0] * (c[:, 1] + dims[1] * c[:, 2]), np.iinfo(np.int64).max)
        perm = np.lexsort((np.arange(cap), cid))
        inv = np.empty(cap, np.int64)
        inv[perm] = np.arange(cap)
        n_act = int(act.sum())
        # contact histories by pair, renumbered; entries of removed particles are dropped
        r = g.rows_numpy(high)
        owner = np.repeat(np.arange(high), np.diff(r["start"]))
        key = r["key"].astype(np.int64)
        ft, mr = r["ft"].copy(), r["mr"].copy()
        partner = key >= 0
        keep = act[owner] & (~partner | act[np.where(partner, key, 0)])
        owner, key, ft, mr, partner = owner[keep], key[keep], ft[keep], mr[keep], partner[keep]
        new_owner = inv[owner]
        new_key = np.where(partner, inv[np.where(partner, key, 0)], key)
        flip = partner & (new_key < new_owner)
        new_owner[flip], new_key[flip] = new_key[flip], new_owner[flip]
        ft[flip] *= -1
        mr[flip] *= -1
        order = np.lexsort((new_key, new_owner))  # rows: walls (negative keys) first, partners by id
        start = np.zeros(n_act + 1, np.int64)
        np.cumsum(np.bincount(new_owner, minlength=n_act)[:n_act], out=start[1:])
        for k in self._PARTICLE_FIELDS:
            f = getattr(st, k)
            f.from_numpy(f.to_numpy()[perm])
        st.high = n_act
        self._split_dirty = True
        g.load_rows(start.astype(np.int32), new_key[order].astype(np.int32), ft[order], mr[order])
        # build now, not at the next run: a sort from a run() callback must leave consistent rows
        self._build()
        for rec in self._discharged:
            rec["id"] = inv[rec["id"]]
        m = int(self.rm_count[None])
        if m:
            ids = self.rm_id.to_numpy()
            ids[:m] = inv[ids[:m]]
            self.rm_id.from_numpy(ids)
        return perm

    # ------------------------------------------------------------------ checkpoints
    _PARTICLE_FIELDS = ("pos", "vel", "omega", "force", "torque", "pos_build", "radius", "mass", "inertia",
                        "material", "active", "tag", "fresh")

    def save_checkpoint(self, path, extra: dict | None = None) -> None:
        """Write the full state (particles, contact histories, gates, clock) to an .npz file."""
        self._drain()
        a = {f"p_{k}": getattr(self.particles, k).to_numpy() for k in self._PARTICLE_FIELDS}
        a.update(gates=self.walls.sl_open.to_numpy(), clock=np.array([self.time, self.steps]),
                 dt=np.array(np.nan if self.dt is None else self.dt), high=np.array(self.particles.high),
                 r_max=np.array(self._r_max),
                 r_min=np.array([[m, r] for m, r in self._r_min_by_mat.items()]).reshape(-1, 2),
                 forces_valid=np.array(self._forces_valid),
                 **({} if self._split_dirty else {"split": self._split_np}))
        if self.grid is not None:
            r = self.grid.rows_numpy(self.particles.high)
            a.update(nb_start=r["start"], nb_key=r["key"], nb_ft=r["ft"], nb_mr=r["mr"],
                     skin=np.array(self.grid.skin))
        for k, v in (extra or {}).items():
            a[f"x_{k}"] = np.asarray(v)
        np.savez_compressed(path, **a)

    def load_checkpoint(self, path) -> dict:
        """Restore a state written by :meth:`save_checkpoint` (same capacity, walls, materials).

        Returns the ``extra`` arrays that were saved with it.
        """
        d = np.load(path)
        if d["p_pos"].shape[0] != self.capacity:
            raise ConfigError(f"checkpoint capacity {d['p_pos'].shape[0]} != Simulation capacity {self.capacity}")
        for k in self._PARTICLE_FIELDS:
            getattr(self.particles, k).from_numpy(d[f"p_{k}"])
        self.walls.sl_open.from_numpy(d["gates"])
        self.time, self.steps = float(d["clock"][0]), int(d["clock"][1])
        self.particles.high = int(d["high"])
        self._r_max = float(d["r_max"])
        self._r_min_by_mat = {int(m): float(r) for m, r in d["r_min"]}
        self._split_dirty = True
        if "split" in d and len(d["split"]) == self.chunks + 1 and int(d["split"][-1]) == self.particles.high:
            self._set_split(d["split"])  # the run's own chunks: the same summation order, the same bits
        if np.isfinite(d["dt"]):
            self.dt = float(d["dt"])
        if "nb_j" in d or "ws_id" in d:
            raise ConfigError(f"{path} was written by an older tdem (fixed neighbour slots); rerun it")
        if "nb_key" in d:
            self._skin_requested = float(d["skin"])
            self.grid = None
            self._resolve()
            self.grid.load_rows(d["nb_start"], d["nb_key"], d["nb_ft"], d["nb_mr"])
            self._need_build = True  # rebuild (history is carried) to refresh the wall entries
            # the saved forces, unless the run had added particles since it last evaluated them
            self._forces_valid = bool(d["forces_valid"]) if "forces_valid" in d else True
        return {k[2:]: d[k] for k in d.files if k.startswith("x_")}

    # ------------------------------------------------------------------ control & output
    def set_interaction(self, interaction: Interaction) -> None:
        """Replace the coefficients of one material pair (takes effect at the next step)."""
        self.table.require(interaction.a, interaction.b)
        self.table.by_key[interaction.key] = interaction
        fill_pair_field(self.pair, self.table)

    def set_gate(self, name: str = "outlet", open: bool = True) -> None:
        """Open or close the gate of the slot called ``name``."""
        self.walls.set_open(name, open)
        self._need_build = True  # a closing gate brings new wall contacts: refresh wall candidates

    def state(self) -> dict[str, np.ndarray]:
        """Numpy copies of the particle arrays over all slots (see ``active``)."""
        s = self.particles.to_numpy()
        s["id"] = np.arange(self.capacity)
        return s

    def kinetic_energy(self) -> float:
        """Translational + rotational kinetic energy of the active particles [J]."""
        s = self.particles.to_numpy()
        a = s["active"]
        m = s["mass"][a]
        inertia = 0.4 * m * s["radius"][a] ** 2
        return float(0.5 * np.sum(m * np.sum(s["velocity"][a] ** 2, 1))
                     + 0.5 * np.sum(inertia * np.sum(s["angular_velocity"][a] ** 2, 1)))

    @property
    def n_active(self) -> int:
        return self.particles.count()

    def memory_bytes(self) -> int:
        """Bytes allocated for the particle state, neighbour grid, contact history (pair pool) and the
        chunks' force accumulators."""
        grid = self.grid.nbytes if self.grid is not None else 0
        acc = 2 * 3 * (4 if self.precision == "f32" else 8) * self.chunks * self.capacity
        return ParticleState.BYTES_PER_PARTICLE[self.precision] * self.capacity + grid + acc

    def memory_bytes_per_slot(self) -> int:
        """:meth:`memory_bytes` per particle slot (per live particle: divide by the count instead)."""
        return int(math.ceil(self.memory_bytes() / self.capacity))

    def __repr__(self) -> str:
        return (f"Simulation(particles={self.n_active}/{self.capacity}, walls={self.walls.count}, "
                f"t={self.time:.6g} s, dt={self.dt}, arch={self.arch}, precision={self.precision})")

