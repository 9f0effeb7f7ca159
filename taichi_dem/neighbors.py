"""Dense uniform grid and Verlet neighbour lists with per-contact history, each pair stored once.

Build (every time a particle has moved more than half the skin since the last build):

1. bounding box of the active particles; cells of size ≥ 2 r_max + skin (enlarged only if the
   box would need more cells than the budget, which keeps a sparse cloud cheap and stays exact);
2. counting sort: count per cell, serial prefix sum, scatter of particle ids;
3. the history of every contact that holds one (nonzero spring) is set aside in a *stash* (the
   pool's per-entry partner buffers, free between steps);
4. each particle i gets a row in one pool (CSR: ``start[i] .. start[i+1]``): first the walls
   within the skin (key ``wid − WALL_KEY``, negative), then every j > i with
   |x_i − x_j| < r_i + r_j + skin, sorted by j; each entry holds the tangential spring ft and
   the rolling spring mr *as felt by i* (the partner feels exactly −ft, −mr). One sweep over
   the cells finds the rows (into a scratch array, each row where an atomic cursor put it), a
   scan gives the CSR offsets, and a placing pass copies the rows there; history comes back
   from the stash by key, except for pairs with a particle added since (``fresh``);
5. a *mirror* row per particle j lists the pool entries where j is the partner, sorted by
   owner.

The force pass computes each pair once, by its owner i, which also writes the force and torque
on the partner j into the entry's buffer; j then adds the buffers of its mirror row, in owner
order. Every particle sums its contacts in a fixed order (m g, walls, partners j > i, then
partners j < i), so results do not depend on thread scheduling, and no atomics are needed.

Buffers: the pool grows (reallocated) when a build needs more entries; nothing is lost because
the stash (in the old pool) is filled before the new rows are written. The cell arrays grow when
the box needs more cells.
"""


import math

import numpy as np
import taichi as ti

#: pool keys of wall entries are wid − WALL_KEY (negative, in wall-id order before any partner)
WALL_KEY = 64


def _grow(needed: int, quantum: int) -> int:
    """A capacity ≥ 1.25 × needed in multiples of ``quantum`` (few distinct sizes: few recompiles)."""
    return quantum * int(math.ceil(1.25 * needed / quantum))


@ti.data_oriented
class Pool:
    """CSR rows of owned entries (key, ft, mr), the mirror rows and the per-entry partner buffer.

    ``fa``, ``fb`` (force and torque on the partner, written by the owner's force pass and read
    back by the partner within the same step) are dead between steps; a build borrows them,
    with ``mp`` (rebuilt last), as the stash of the histories it carries over: key in ``mp``,
    ft in ``fa``, mr in ``fb``. The stash never needs more entries than the pool holds.
    """

    def __init__(self, n_particles: int, cap: int, fp):
        self.cap = int(cap)
        vec3 = ti.types.vector(3, fp)
        self.fsize = 4 if fp == ti.f32 else 8
        self.n = int(n_particles)
        self.start = ti.field(ti.i32, shape=self.n + 1)
        self.mstart = ti.field(ti.i32, shape=self.n + 1)
        # one spare entry: a loop condition may read one past a row's end
        self.key = ti.field(ti.i32, shape=self.cap + 1)
        self.ft = vec3.field(shape=self.cap + 1)  # tangential spring force on the owner [N]
        self.mr = vec3.field(shape=self.cap + 1)  # rolling spring torque on the owner [N m]
        self.mp = ti.field(ti.i32, shape=self.cap + 1)  # mirror: pool entry (build: stash key)
        self.tmp = ti.field(ti.i32, shape=self.cap + 1)  # build: rows as the sweep wrote them
        self.fa = vec3.field(shape=self.cap + 1)  # force on the partner [N] (build: stash ft)
        self.fb = vec3.field(shape=self.cap + 1)  # torque on the partner [N m] (build: stash mr)

    @property
    def nbytes(self) -> int:
        return 8 * (self.n + 1) + (self.cap + 1) * (12 + 12 * self.fsize)


@ti.data_oriented
class NeighborGrid:
    """Cell arrays and the pair pool."""

    def __init__(self, state, walls, fp, skin: float, max_neighbors: int = 16, serial: bool = False):
        self.state = state
        # serial: every build loop serialised (kernels' `ser`): for small systems a thread-pool
        # launch costs more than the loop
        self.serial = bool(serial)
        self.walls = walls
        self.fp = fp
        self.skin = float(skin)
        self.skin_f = ti.field(fp, shape=())  # a field, not a constant: a new skin needs no recompile
        self.skin_f[None] = self.skin
        self.reach_f = ti.field(fp, shape=())  # walls nearer than this get an entry
        self.reach_f[None] = self.skin + 1e-9
        # per wall: the box outside which no centre is within the reach (set at each build, for
        # the largest radius so far)
        self.wall_lo = ti.Vector.field(3, fp, shape=max(1, walls.count))
        self.wall_hi = ti.Vector.field(3, fp, shape=max(1, walls.count))
        self._box_margin = None
        cap = state.capacity
        self.quantum = max(64, cap // 2)
        # initial pool: max_neighbors / 4 entries per particle (a pair is held once: half the
        # neighbours, and about half of those touch); grows at a build that needs more
        self.pool = Pool(cap, max(64, cap * max(1, int(max_neighbors)) // 4), fp)
        self.cnt = ti.field(ti.i32, shape=cap)
        self.sstart = ti.field(ti.i32, shape=cap + 1)
        self.sorted_ids = ti.field(ti.i32, shape=cap)
        self.cell_of = ti.field(ti.i32, shape=cap)
        self.tpos = ti.field(ti.i32, shape=cap)  # where the sweep put each row in Pool.tmp
        self.cursor = ti.field(ti.i32, shape=())
        self.needed = ti.field(ti.i32, shape=())  # longest row of the last sweep
        self.k_row = 32  # local array of the sweep (compile-time size, grows)
        self.lo = ti.Vector.field(3, fp, shape=())
        self.hi = ti.Vector.field(3, fp, shape=())
        self.cell_size = ti.field(fp, shape=())
        self.dims = ti.Vector.field(3, ti.i32, shape=())
        self.max_cells = max(4096, 8 * cap)
        self._alloc_cells(1024)
        self.builds = 0
        self.grows = 0

    def _alloc_cells(self, n: int) -> None:
        self.n_cell_cap = int(n)
        self.cell_count = ti.field(ti.i32, shape=self.n_cell_cap)
        self.cell_start = ti.field(ti.i32, shape=self.n_cell_cap + 1)
        self.cell_fill = ti.field(ti.i32, shape=self.n_cell_cap)

    @property
    def nbytes(self) -> int:
        """Bytes allocated: pool (stash included), per-particle arrays and cells."""
        return (self.pool.nbytes + 4 * (5 * self.state.capacity + 1)
                + 4 * (3 * self.n_cell_cap + 1))

    # -- kernels -----------------------------------------------------------------------
    @ti.kernel
    def _bbox(self, n: ti.i32, ser: ti.template()):
        big = 1e30
        self.lo[None] = ti.Vector([big, big, big])
        self.hi[None] = ti.Vector([-big, -big, -big])
        if ti.static(ser):
            ti.loop_config(serialize=True)
        for i in range(n):
            if self.state.active[i] == 1:
                ti.atomic_min(self.lo[None], self.state.pos[i])
                ti.atomic_max(self.hi[None], self.state.pos[i])

    @ti.func
    def cell_coord(self, p):
        c = ti.cast(ti.floor((p - self.lo[None]) / self.cell_size[None]), ti.i32)
        return ti.math.clamp(c, 0, self.dims[None] - 1)

    @ti.func
    def cell_id(self, c):
        d = self.dims[None]
        return c[0] + d[0] * (c[1] + d[1] * c[2])

    @ti.kernel
    def _count(self, n: ti.i32, ncell: ti.i32, cc: ti.template(), ser: ti.template()):
        if ti.static(ser):
            ti.loop_config(serialize=True)
        for c in range(ncell):
            cc[c] = 0
        if ti.static(ser):
            ti.loop_config(serialize=True)
        for i in range(n):
            if self.state.active[i] == 1:
                c = self.cell_id(self.cell_coord(self.state.pos[i]))
                self.cell_of[i] = c
                ti.atomic_add(cc[c], 1)

    @ti.kernel
    def _prefix(self, ncell: ti.i32, cc: ti.template(), cs: ti.template(), cf: ti.template()):
        ti.loop_config(serialize=True)
        for c in range(ncell):
            cs[c + 1] = cs[c] + cc[c]
            cf[c] = cs[c]

    @ti.kernel
    def _scan(self, n: ti.i32, cnt: ti.template(), out: ti.template()) -> ti.i32:
        # out[i] = cnt[0] + … + cnt[i−1]; returns the total
        out[0] = 0
        ti.loop_config(serialize=True)
        for i in range(n):
            out[i + 1] = out[i] + cnt[i]
        return out[n]

    @ti.kernel
    def _scatter(self, n: ti.i32, cf: ti.template(), ser: ti.template()):
        if ti.static(ser):
            ti.loop_config(serialize=True)
        for i in range(n):
            if self.state.active[i] == 1:
                slot = ti.atomic_add(cf[self.cell_of[i]], 1)
                self.sorted_ids[slot] = i

    @ti.func
    def _keep(self, L, p):
        """Entry p holds a history worth carrying (nonzero, partner still alive)."""
        f = L.ft[p]
        m = L.mr[p]
        nz = 0
        for d in ti.static(range(3)):
            if f[d] != 0.0 or m[d] != 0.0:
                nz = 1
        k = L.key[p]
        if k >= 0:
            if self.state.active[k] == 0:
                nz = 0
        return nz

    @ti.kernel
    def _stash_count(self, n: ti.i32, L: ti.template(), ser: ti.template()):
        if ti.static(ser):
            ti.loop_config(serialize=True)
        for i in range(n):
            c = 0
            if self.state.active[i] == 1 and self.state.fresh[i] == 0:
                for p in range(L.start[i], L.start[i + 1]):
                    c += self._keep(L, p)
            self.cnt[i] = c

    @ti.kernel
    def _stash_fill(self, n: ti.i32, L: ti.template(), ser: ti.template()):
        # into L's own partner buffers (mp, fa, fb): other fields than the ones read
        if ti.static(ser):
            ti.loop_config(serialize=True)
        for i in range(n):
            if self.cnt[i] > 0:
                s = self.sstart[i]
                for p in range(L.start[i], L.start[i + 1]):
                    if self._keep(L, p) == 1:
                        L.mp[s] = L.key[p]
                        L.fa[s] = L.ft[p]
                        L.fb[s] = L.mr[p]
                        s += 1

    @ti.func
    def _wall_near(self, k, p, r):
        """1 if wall id k is within the reach of a particle at p, radius r."""
        wl = self.walls
        near = 0
        # most walls are far from most particles: the exact gap only inside the wall's reach box
        if all(p >= self.wall_lo[k]) and all(p <= self.wall_hi[k]):
            d = -1.0
            nv = ti.Vector([0.0, 0.0, 0.0])
            if k < wl.n_planes:
                d, nv = wl.plane_gap(k, p, r)
            elif k < wl.n_planes + wl.n_cyl:
                d, nv = wl.cylinder_gap(k - wl.n_planes, p, r)
            else:
                d, nv = wl.slot_gap(k - wl.n_planes - wl.n_cyl, p, r)
            # between builds no particle moves more than skin/2 and every gap is 1-Lipschitz in
            # position, so a wall beyond the reach cannot be touched before the next build
            near = ti.select(d > -self.reach_f[None], 1, 0)
        return near

    @ti.kernel
    def _sweep(self, n: ti.i32, cs: ti.template(), L: ti.template(), K: ti.template(), ser: ti.template()):
        """The one pass over the cells: each particle's row (walls within the reach, then every
        j > i with |x_i − x_j| < r_i + r_j + skin, sorted) is gathered in a local array of K ids
        and copied to ``L.tmp`` at a place reserved with an atomic cursor (the place does not
        matter: the rows are put in particle order by :meth:`_place`). Rows longer than K, or a
        pool too small for all, are only counted; the host then grows and sweeps again."""
        self.cursor[None] = 0
        self.needed[None] = 0
        if ti.static(ser):
            ti.loop_config(serialize=True)
        for i in range(n):
            c = 0
            if self.state.active[i] == 1:
                buf = ti.Vector([0] * K, dt=ti.i32)
                pi = self.state.pos[i]
                ri = self.state.radius[i]
                for k in range(self.walls.count):
                    buf[ti.min(c, K - 1)] = k - WALL_KEY
                    c += self._wall_near(k, pi, ri)
                w = c
                ci = self.cell_coord(pi)
                skin = self.skin_f[None]
                d = self.dims[None]
                # the 27 cells as 9 runs of 3 cells along x, which are neighbours in the sorted ids:
                # a few long loops instead of 27 of ~2 candidates, each ending in a mispredicted branch
                x0 = ti.max(ci[0] - 1, 0)
                x1 = ti.min(ci[0] + 1, d[0] - 1)
                for dz, dy in ti.ndrange((-1, 2), (-1, 2)):
                    cy = ci[1] + dy
                    cz = ci[2] + dz
                    if 0 <= cy < d[1] and 0 <= cz < d[2]:
                        base = d[0] * (cy + d[1] * cz)
                        for q in range(cs[base + x0], cs[base + x1 + 1]):
                            # branch-free: j > i is a coin toss the branch predictor loses
                            j = self.sorted_ids[q]
                            cut = ri + self.state.radius[j] + skin
                            near = (j > i) & ((self.state.pos[j] - pi).norm_sqr() < cut * cut)
                            buf[ti.min(c, K - 1)] = j
                            c += ti.select(near, 1, 0)
                if c > K:  # rare: an atomic per particle on one shared line would cost more than the row
                    ti.atomic_max(self.needed[None], c)
                else:
                    # insertion sort of the partners by id: a fixed summation order
                    for a in range(w + 1, c):
                        key = buf[a]
                        b = a - 1
                        while b >= w:
                            if buf[b] <= key:
                                break
                            buf[b + 1] = buf[b]
                            b -= 1
                        buf[b + 1] = key
                    at = ti.atomic_add(self.cursor[None], c)
                    self.tpos[i] = at
                    if at + c <= L.cap:
                        for a in range(c):
                            L.tmp[at + a] = buf[a]
            self.cnt[i] = c

    @ti.kernel
    def _place(self, n: ti.i32, L: ti.template(), S: ti.template(), ser: ti.template()):
        # S: the pool whose partner buffers hold the stash (L itself, or the old pool if L grew)
        if ti.static(ser):
            ti.loop_config(serialize=True)
        for i in range(n):
            if self.state.active[i] == 1:
                # rows into particle order; history carried by key (old and new rows both sorted:
                # one merge pass)
                at = self.tpos[i] - L.start[i]
                q = self.sstart[i]
                q1 = self.sstart[i + 1]
                for p in range(L.start[i], L.start[i + 1]):
                    k = L.tmp[at + p]
                    L.key[p] = k
                    L.ft[p] = ti.Vector([0.0, 0.0, 0.0])
                    L.mr[p] = ti.Vector([0.0, 0.0, 0.0])
                    while q < q1 and S.mp[q] < k:
                        q += 1
                    if q < q1 and S.mp[q] == k:
                        if k < 0 or self.state.fresh[k] == 0:
                            L.ft[p] = S.fa[q]
                            L.mr[p] = S.fb[q]

    @ti.kernel
    def _mirror_count(self, n: ti.i32, L: ti.template(), ser: ti.template()):
        if ti.static(ser):
            ti.loop_config(serialize=True)
        for i in range(n):
            self.cnt[i] = 0
        if ti.static(ser):
            ti.loop_config(serialize=True)
        for i in range(n):
            for p in range(L.start[i], L.start[i + 1]):
                k = L.key[p]
                if k >= 0:
                    ti.atomic_add(self.cnt[k], 1)

    @ti.kernel
    def _mirror_fill(self, n: ti.i32, L: ti.template(), ser: ti.template()):
        if ti.static(ser):
            ti.loop_config(serialize=True)
        for i in range(n):
            self.cnt[i] = L.mstart[i]
        if ti.static(ser):
            ti.loop_config(serialize=True)
        for i in range(n):
            for p in range(L.start[i], L.start[i + 1]):
                k = L.key[p]
                if k >= 0:
                    s = ti.atomic_add(self.cnt[k], 1)
                    L.mp[s] = p
        if ti.static(ser):
            ti.loop_config(serialize=True)
        for j in range(n):
            # the fill order above depends on scheduling: sort by entry (= by owner)
            a0 = L.mstart[j]
            for a in range(a0 + 1, L.mstart[j + 1]):
                kp = L.mp[a]
                b = a - 1
                while b >= a0 and L.mp[b] > kp:
                    L.mp[b + 1] = L.mp[b]
                    b -= 1
                L.mp[b + 1] = kp

    @ti.kernel
    def _commit(self, n: ti.i32, ser: ti.template()):
        if ti.static(ser):
            ti.loop_config(serialize=True)
        for i in range(n):
            self.state.pos_build[i] = self.state.pos[i]
            self.state.fresh[i] = 0

    # -- host side -----------------------------------------------------------------------
    def build(self, r_max: float) -> None:
        """Rebuild the pair pool for the active particles (history preserved)."""
        n = self.state.high
        # 10 µm more than the reach: rounding of the f32 box test stays on the safe side
        margin = float(r_max) + float(self.reach_f[None]) + 1e-5
        if margin != self._box_margin:
            lo, hi = self.walls.reach_boxes(margin)
            dtype = np.float32 if self.fp == ti.f32 else np.float64
            self.wall_lo.from_numpy(lo.astype(dtype))
            self.wall_hi.from_numpy(hi.astype(dtype))
            self._box_margin = margin
        self._bbox(n, self.serial)
        lo, hi = self.lo[None].to_numpy(), self.hi[None].to_numpy()
        if not np.all(np.isfinite(lo)) or np.any(lo > hi):  # no active particle
            lo, hi = np.zeros(3), np.zeros(3)
        cell = 2.0 * r_max + self.skin
        ext = np.maximum(hi - lo, 0.0) + 1e-9
        if np.prod(np.floor(ext / cell) + 1) > self.max_cells:
            # enlarge cells so the box fits the budget; the 27-cell search stays exact
            cell = max(cell, float(np.cbrt(np.prod(ext + cell) / self.max_cells)) * 1.01)
        dims = (np.floor(ext / cell) + 1).astype(np.int64)
        while np.prod(dims) > self.max_cells:
            cell *= 1.1
            dims = (np.floor(ext / cell) + 1).astype(np.int64)
        ncell = int(np.prod(dims))
        if ncell > self.n_cell_cap:
            self._alloc_cells(max(ncell, int(1.5 * self.n_cell_cap)))
        self.lo[None] = lo
        self.cell_size[None] = cell
        self.dims[None] = dims.astype(np.int32)
        self.cell_start[0] = 0
        self._count(n, ncell, self.cell_count, self.serial)
        self._prefix(ncell, self.cell_count, self.cell_start, self.cell_fill)
        self._scatter(n, self.cell_fill, self.serial)
        # set the histories aside (at most one per old entry: they fit), then rewrite the pool
        old = self.pool
        self._stash_count(n, old, self.serial)
        self._scan(n, self.cnt, self.sstart)
        self._stash_fill(n, old, self.serial)
        while True:
            self._sweep(n, self.cell_start, self.pool, self.k_row, self.serial)
            need, total = int(self.needed[None]), int(self.cursor[None])
            if need <= self.k_row and total <= self.pool.cap:
                break
            if need > self.k_row:  # a longer row than the local array holds: recompile, larger
                self.k_row = 16 * int(math.ceil(1.25 * need / 16))
            if total > self.pool.cap:  # the stash stays in the old pool
                self.pool = Pool(self.state.capacity, _grow(total, self.quantum), self.fp)
                self.grows += 1
        self._scan(n, self.cnt, self.pool.start)
        self._place(n, self.pool, old, self.serial)
        self._mirror_count(n, self.pool, self.serial)
        self._scan(n, self.cnt, self.pool.mstart)
        self._mirror_fill(n, self.pool, self.serial)
        self._commit(n, self.serial)
        self.builds += 1

    def load_rows(self, start: np.ndarray, key: np.ndarray, ft: np.ndarray, mr: np.ndarray) -> None:
        """Install saved rows (a checkpoint); the next build carries their history."""
        total = int(start[-1])
        if total > self.pool.cap:
            self.pool = Pool(self.state.capacity, _grow(total, self.quantum), self.fp)
        L = self.pool
        s = np.full(L.n + 1, total, np.int32)
        s[: len(start)] = start
        L.start.from_numpy(s)
        for field, arr in ((L.key, key), (L.ft, ft), (L.mr, mr)):
            full = np.zeros(field.shape + tuple(arr.shape[1:]), arr.dtype)
            full[:total] = arr[:total]
            field.from_numpy(full)

    def rows_numpy(self, high: int) -> dict[str, np.ndarray]:
        """The owned rows of particles [0, high): start (high + 1), key, ft, mr (start[-1] entries)."""
        L = self.pool
        start = L.start.to_numpy()[: high + 1]
        total = int(start[-1]) if high > 0 else 0
        return {"start": start, "key": L.key.to_numpy()[:total], "ft": L.ft.to_numpy()[:total],
                "mr": L.mr.to_numpy()[:total]}

    def entry(self, i: int, j: int) -> int | None:
        """Pool index of the pair (i, j) (held by min(i, j)), or None (for tests)."""
        a, b = min(i, j), max(i, j)
        s0, s1 = int(self.pool.start[a]), int(self.pool.start[a + 1])
        keys = self.pool.key.to_numpy()[s0:s1]
        hits = np.flatnonzero(keys == b)
        return s0 + int(hits[0]) if len(hits) else None

    def pairs_numpy(self) -> set[tuple[int, int]]:
        """The current pair list as a set of (i, j) with i < j (for tests)."""
        r = self.rows_numpy(self.state.high)
        out = set()
        for i in range(self.state.high):
            for k in r["key"][r["start"][i]: r["start"][i + 1]]:
                if k >= 0:
                    out.add((i, int(k)))
        return out
