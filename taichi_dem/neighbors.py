"""Dense uniform grid and Verlet neighbour lists with per-contact history.

Build (every time a particle has moved more than half the skin since the last build):

1. bounding box of the active particles; cells of size ≥ 2 r_max + skin (enlarged only if the
   box would need more cells than the budget, which keeps a sparse cloud cheap and stays exact);
2. counting sort: count per cell, serial prefix sum, scatter of particle ids;
3. for each particle, the 27 surrounding cells give every j ≠ i with |x_i − x_j| < r_i + r_j + skin.
   The list is *full* (each pair appears for both partners) and sorted by j, so each particle
   sums its own forces in a fixed order: results do not depend on thread scheduling, and no
   atomics are needed in the force loop;
4. history (tangential spring, rolling spring) is carried from the old list by partner id,
   except for particles added since (``fresh``), whose pairs start from zero.

Buffers: a particle with more than ``max_neighbors`` neighbours makes the lists grow
(reallocated, history kept); the cell arrays grow when the box needs more cells.
"""


import math

import numpy as np
import taichi as ti


@ti.data_oriented
class PairList:
    """Per-particle neighbour slots: partner id and contact history."""

    def __init__(self, capacity: int, max_neighbors: int, fp):
        self.k = int(max_neighbors)
        vec3 = ti.types.vector(3, fp)
        self.count = ti.field(ti.i32, shape=capacity)
        self.j = ti.field(ti.i32, shape=(capacity, self.k))
        self.ft = vec3.field(shape=(capacity, self.k))  # tangential spring force on i [N]
        self.mr = vec3.field(shape=(capacity, self.k))  # rolling spring torque on i [N m]

    @property
    def bytes_per_particle(self) -> int:
        fsize = 4 if self.ft.dtype == ti.f32 else 8
        return 4 + self.k * (4 + 6 * fsize)


@ti.data_oriented
class NeighborGrid:
    """Cell arrays, the current pair list and a scratch list for rebuilding it."""

    def __init__(self, state, fp, skin: float, max_neighbors: int = 16):
        self.state = state
        self.fp = fp
        self.skin = float(skin)
        self.skin_f = ti.field(fp, shape=())  # a field, not a constant: a new skin needs no recompile
        self.skin_f[None] = self.skin
        cap = state.capacity
        self.cur = PairList(cap, max_neighbors, fp)
        self.new = PairList(cap, max_neighbors, fp)
        self.sorted_ids = ti.field(ti.i32, shape=cap)
        self.cell_of = ti.field(ti.i32, shape=cap)
        self.needed = ti.field(ti.i32, shape=())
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
    def bytes_per_particle(self) -> int:
        return self.cur.bytes_per_particle + self.new.bytes_per_particle + 8

    # -- kernels -----------------------------------------------------------------------
    @ti.kernel
    def _bbox(self, n: ti.i32):
        big = 1e30
        self.lo[None] = ti.Vector([big, big, big])
        self.hi[None] = ti.Vector([-big, -big, -big])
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
    def _count(self, n: ti.i32, ncell: ti.i32, cc: ti.template()):
        for c in range(ncell):
            cc[c] = 0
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
    def _scatter(self, n: ti.i32, cf: ti.template()):
        for i in range(n):
            if self.state.active[i] == 1:
                slot = ti.atomic_add(cf[self.cell_of[i]], 1)
                self.sorted_ids[slot] = i

    @ti.kernel
    def _pairs(self, n: ti.i32, cs: ti.template(), old: ti.template(), new: ti.template()):
        self.needed[None] = 0
        for i in range(n):
            if self.state.active[i] == 1:
                pi = self.state.pos[i]
                ri = self.state.radius[i]
                ci = self.cell_coord(pi)
                cnt = 0
                for dz, dy, dx in ti.ndrange((-1, 2), (-1, 2), (-1, 2)):
                    c = ci + ti.Vector([dx, dy, dz])
                    if all(c >= 0) and all(c < self.dims[None]):
                        cid = self.cell_id(c)
                        for s in range(cs[cid], cs[cid + 1]):
                            j = self.sorted_ids[s]
                            cut = ri + self.state.radius[j] + self.skin_f[None]
                            if j != i and (self.state.pos[j] - pi).norm_sqr() < cut * cut:
                                if cnt < new.k:
                                    new.j[i, cnt] = j
                                cnt += 1
                ti.atomic_max(self.needed[None], cnt)
                m = ti.min(cnt, new.k)
                new.count[i] = m
                # insertion sort by partner id: a fixed summation order makes runs reproducible
                for a in range(1, m):
                    key = new.j[i, a]
                    b = a - 1
                    while b >= 0 and new.j[i, b] > key:
                        new.j[i, b + 1] = new.j[i, b]
                        b -= 1
                    new.j[i, b + 1] = key
                # carry history by partner id (both lists sorted: one merge pass)
                q = 0
                no = old.count[i]
                for a in range(m):
                    j = new.j[i, a]
                    new.ft[i, a] = ti.Vector([0.0, 0.0, 0.0])
                    new.mr[i, a] = ti.Vector([0.0, 0.0, 0.0])
                    while q < no and old.j[i, q] < j:
                        q += 1
                    if q < no and old.j[i, q] == j and self.state.fresh[i] == 0 and self.state.fresh[j] == 0:
                        new.ft[i, a] = old.ft[i, q]
                        new.mr[i, a] = old.mr[i, q]
            else:
                new.count[i] = 0

    @ti.kernel
    def _commit(self, n: ti.i32, src: ti.template(), dst: ti.template()):
        for i in range(n):
            m = src.count[i]
            dst.count[i] = m
            for a in range(m):
                dst.j[i, a] = src.j[i, a]
                dst.ft[i, a] = src.ft[i, a]
                dst.mr[i, a] = src.mr[i, a]
            self.state.pos_build[i] = self.state.pos[i]
            self.state.fresh[i] = 0

    # -- host side -----------------------------------------------------------------------
    def build(self, r_max: float) -> None:
        """Rebuild the pair list for the active particles (history preserved)."""
        n = self.state.high
        self._bbox(n)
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
        self._count(n, ncell, self.cell_count)
        self._prefix(ncell, self.cell_count, self.cell_start, self.cell_fill)
        self._scatter(n, self.cell_fill)
        self._pairs(n, self.cell_start, self.cur, self.new)
        needed = int(self.needed[None])
        if needed > self.new.k:
            # grow both lists; rebuild from the current list so history is kept
            k = 8 * int(math.ceil(needed * 1.25 / 8))  # few distinct sizes: few recompiles
            self.new = PairList(self.state.capacity, k, self.fp)
            self._pairs(n, self.cell_start, self.cur, self.new)
            self.cur = PairList(self.state.capacity, k, self.fp)
            self.grows += 1
        self._commit(n, self.new, self.cur)
        self.builds += 1

    def pairs_numpy(self) -> set[tuple[int, int]]:
        """The current pair list as a set of (i, j) with i < j (for tests)."""
        cnt = self.cur.count.to_numpy()
        jj = self.cur.j.to_numpy()
        out = set()
        for i in np.flatnonzero(cnt):
            for j in jj[i, : cnt[i]]:
                out.add((min(i, int(j)), max(i, int(j))))
        return out
