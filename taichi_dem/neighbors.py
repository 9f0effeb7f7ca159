"""Dense uniform grid and Verlet neighbour lists with per-contact history, each pair stored once.

Build (every time a particle has moved more than half the skin since the last build):

1. bounding box of the active particles; cells of size ≥ 2 r_max + skin (enlarged only if the
   box would need more cells than the budget, which keeps a sparse cloud cheap and stays exact);
2. counting sort: count per cell, serial prefix sum, scatter of particle ids;
3. one sweep over the cells finds each particle's new row into a scratch array (``Pool.sweep_keys``,
   each row where an atomic cursor put it): first the walls within the skin (key
   ``wid − WALL_KEY``, negative), then every j > i with |x_i − x_j| < r_i + r_j + skin, sorted
   by j;
4. the histories worth carrying (nonzero springs of live pairs whose partner is still in the new
   row; none for a particle added since the last build, ``added_since_build``) are compacted to the front of
   the pool, in row order (one serial forward pass: every entry moves to a place at or before
   its own, so it works in place);
5. a scan of the new row lengths gives the CSR offsets ``start[i] .. start[i+1]``, and one
   serial backward pass writes the rows there, merging in the compacted histories by key.
   Every carried history is in its new row and every row is at least as long as its share of
   the histories, so each write lands at or after the histories still to be read.

Each entry holds the tangential spring ft and the rolling spring mr *as felt by i* (the partner
feels exactly −ft, −mr). Histories are never held twice, which keeps the pool at key, ft, mr and
the sweep's scratch key per entry (no stash, no mirror rows).

Buffers: the pool grows (reallocated) when a build needs more entries; the histories are then
compacted from the old pool into the new one. The cell arrays grow when the box needs more cells.
"""


import math

import numpy as np
import taichi as ti

#: pool keys of wall entries are wid − WALL_KEY (negative, in wall-id order before any partner)
WALL_KEY = 64


def _grow(needed: int, quantum: int) -> int:
    """A capacity ≥ 1.15 × needed in multiples of ``quantum`` (few distinct sizes: few recompiles).

    15 % covers the slow drift of a bed's entry count in a run (a discharge with recycling stays
    within a few %); a fill grows the pool a few times on its way up."""
    return quantum * int(math.ceil(1.15 * needed / quantum))


@ti.data_oriented
class Pool:
    """CSR rows of owned entries: key, tangential spring ft, rolling spring mr; the sweep's scratch keys."""

    def __init__(self, n_particles: int, cap: int, fp):
        self.cap = int(cap)
        self.fsize = 4 if fp == ti.f32 else 8
        self.n = int(n_particles)
        # a tree of its own, freed when a larger pool replaces this one (``destroy``)
        fb = ti.FieldsBuilder()
        self.start = ti.field(ti.i32)
        fb.dense(ti.i, self.n + 1).place(self.start)
        self.key = ti.field(ti.i32)
        self.ft = ti.Vector.field(3, fp)  # tangential spring force on the owner [N]
        self.mr = ti.Vector.field(3, fp)  # rolling spring torque on the owner [N m]
        self.sweep_keys = ti.field(ti.i32)  # build: the rows as the sweep wrote them
        for f in (self.key, self.ft, self.mr, self.sweep_keys):  # one array each (struct of arrays)
            # one spare entry: a loop condition may read one past a row's end
            fb.dense(ti.i, self.cap + 1).place(f)
        self._tree = fb.finalize()
        # Taichi checks new vector fields' shapes at its next materialisation (a compile or a sync):
        # do it now, while they live; a pool destroyed before one (a checkpoint's rows replace the
        # first pool at once) left that check reading freed memory (an error or a segfault)
        ti.sync()

    def destroy(self) -> None:
        """Free the arrays (Taichi keeps fields until their tree is destroyed)."""
        if self._tree is not None:
            self._tree.destroy()
            self._tree = None

    @property
    def nbytes(self) -> int:
        return 4 * (self.n + 1) + (self.cap + 1) * (8 + 6 * self.fsize)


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
        self.skin_f = ti.field(fp, shape=())  # a field, not a constant: a new skin needs no recompile
        self.reach_f = ti.field(fp, shape=())  # walls nearer than this get an entry
        # per wall: the box outside which no centre is within the reach (set at each build, for
        # the largest radius so far)
        self.wall_lo = ti.Vector.field(3, fp, shape=max(1, walls.count))
        self.wall_hi = ti.Vector.field(3, fp, shape=max(1, walls.count))
        cap = state.capacity
        self.quantum = max(64, cap // 8)
        self.pool = None
        # entries of each particle's new row (the sweep's); free between builds, when the schedule
        # uses it as scratch for the work of each row
        self.row_len = ti.field(ti.i32, shape=cap)
        self.kept_start = ti.field(ti.i32, shape=cap + 1)  # build: row offsets of the histories kept
        self.sorted_ids = ti.field(ti.i32, shape=cap)
        self.cell_of = ti.field(ti.i32, shape=cap)
        self.sweep_at = ti.field(ti.i32, shape=cap)  # where the sweep put each row in Pool.sweep_keys
        self.cursor = ti.field(ti.i32, shape=())
        self.needed = ti.field(ti.i32, shape=())  # longest row of the last sweep
        self.row_cap = 32  # local array of the sweep (compile-time size, grows)
        self.lo = ti.Vector.field(3, fp, shape=())
        self.hi = ti.Vector.field(3, fp, shape=())
        self.cell_size = ti.field(fp, shape=())
        self.dims = ti.Vector.field(3, ti.i32, shape=())
        self.max_cells = max(4096, 8 * cap)
        self._alloc_cells(1024)
        self.reset(skin, max_neighbors)

    def reset(self, skin: float, max_neighbors: int = 16) -> None:
        """No rows, no builds, the skin ``skin``: the grid as new, for a new run on the same state arrays.

        The pool is made with max_neighbors / 4 entries per particle (a pair is held once: half the
        neighbours, and about half of those touch), or the larger pool this grid already has is kept (as are
        its cell arrays and the sweep's local row size): a pool grows at a build that needs more, so its
        size changes no result, and keeping the arrays keeps the kernels compiled for them."""
        self.skin = float(skin)
        self.skin_f[None] = self.skin
        self.reach_f[None] = self.skin + 1e-9
        self._box_margin = None
        cap = self.state.capacity
        initial = max(64, cap * max(1, int(max_neighbors)) // 4)
        if self.pool is None or self.pool.cap < initial:
            if self.pool is not None:
                self.pool.destroy()
            self.pool = Pool(cap, initial, self.fp)
        self.builds = 0
        self.rows = 0  # particles [0, rows) have rows in the pool (the rest: none yet, whatever it holds)
        self.grows = 0

    def _alloc_cells(self, n: int) -> None:
        self.n_cell_cap = int(n)
        self.cell_count = ti.field(ti.i32, shape=self.n_cell_cap)
        self.cell_start = ti.field(ti.i32, shape=self.n_cell_cap + 1)
        self.cell_fill = ti.field(ti.i32, shape=self.n_cell_cap)

    @property
    def nbytes(self) -> int:
        """Bytes allocated: pool (scratch keys included), per-particle arrays and cells."""
        return (self.pool.nbytes + 4 * (5 * self.state.capacity + 1)
                + 4 * (3 * self.n_cell_cap + 1))

    # -- kernels -----------------------------------------------------------------------
    @ti.kernel
    def _bbox(self, n: ti.i32, ser: ti.template()) -> ti.types.vector(6, ti.f64):
        """The active particles' box, (lo, hi); lo > hi when there are none."""
        big = 1e30
        self.lo[None] = ti.Vector([big, big, big])
        self.hi[None] = ti.Vector([-big, -big, -big])
        if ti.static(ser):
            ti.loop_config(serialize=True)
        for i in range(n):
            if self.state.active[i] == 1:
                ti.atomic_min(self.lo[None], self.state.pos[i])
                ti.atomic_max(self.hi[None], self.state.pos[i])
        lo, hi = ti.cast(self.lo[None], ti.f64), ti.cast(self.hi[None], ti.f64)
        return ti.Vector([lo[0], lo[1], lo[2], hi[0], hi[1], hi[2]])

    @ti.func
    def cell_coord(self, p):
        c = ti.cast(ti.floor((p - self.lo[None]) / self.cell_size[None]), ti.i32)
        return ti.math.clamp(c, 0, self.dims[None] - 1)

    @ti.func
    def cell_id(self, c):
        d = self.dims[None]
        return c[0] + d[0] * (c[1] + d[1] * c[2])

    @ti.kernel
    def _bin(self, n: ti.i32, ncell: ti.i32, lo: ti.types.vector(3, ti.f64), cell: ti.f64,
             dims: ti.types.vector(3, ti.i32), counts: ti.template(), starts: ti.template(), fill: ti.template(),
             ser: ti.template()):
        """Steps 1-2 in one launch (a launch from Python costs more than these loops on a small system): the
        grid's box corner, cell size and dimensions, then the counting sort of the particles by cell."""
        self.lo[None] = ti.cast(lo, self.fp)
        self.cell_size[None] = ti.cast(cell, self.fp)
        self.dims[None] = dims
        starts[0] = 0
        self._count(n, ncell, counts, ser)
        self._prefix(ncell, counts, starts, fill)
        self._scatter(n, fill, ser)

    @ti.func
    def _count(self, n, ncell, counts: ti.template(), ser: ti.template()):
        if ti.static(ser):
            ti.loop_config(serialize=True)
        for c in range(ncell):
            counts[c] = 0
        if ti.static(ser):
            ti.loop_config(serialize=True)
        for i in range(n):
            if self.state.active[i] == 1:
                c = self.cell_id(self.cell_coord(self.state.pos[i]))
                self.cell_of[i] = c
                ti.atomic_add(counts[c], 1)

    @ti.func
    def _prefix(self, ncell, counts: ti.template(), starts: ti.template(), fill: ti.template()):
        ti.loop_config(serialize=True)
        for c in range(ncell):
            starts[c + 1] = starts[c] + counts[c]
            fill[c] = starts[c]

    @ti.func
    def _scan(self, n, lengths: ti.template(), out: ti.template()):
        # out[i] = lengths[0] + … + lengths[i−1]
        out[0] = 0
        ti.loop_config(serialize=True)
        for i in range(n):
            out[i + 1] = out[i] + lengths[i]

    @ti.func
    def _scatter(self, n, fill: ti.template(), ser: ti.template()):
        if ti.static(ser):
            ti.loop_config(serialize=True)
        for i in range(n):
            if self.state.active[i] == 1:
                slot = ti.atomic_add(fill[self.cell_of[i]], 1)
                self.sorted_ids[slot] = i

    @ti.func
    def _wall_near(self, k, p, r):
        """1 if wall id k is within the reach of a particle at p, radius r."""
        wl = self.walls
        near = 0
        # most walls are far from most particles: the exact gap only inside the wall's reach box
        if all(p >= self.wall_lo[k]) and all(p <= self.wall_hi[k]):
            d, nv = wl.gap(k, p, r)
            # between builds no particle moves more than skin/2 and every gap is 1-Lipschitz in
            # position, so a wall beyond the reach cannot be touched before the next build
            near = ti.select(d > -self.reach_f[None], 1, 0)
        return near

    @ti.kernel
    def _sweep(self, n: ti.i32, cell_start: ti.template(), pool: ti.template(), row_cap: ti.template(),
               ser: ti.template()) -> ti.types.vector(2, ti.i32):
        """The one pass over the cells: each particle's row (walls within the reach, then every
        j > i with |x_i − x_j| < r_i + r_j + skin, sorted) is gathered in a local array of ``row_cap`` ids
        and copied to ``pool.sweep_keys`` at a place reserved with an atomic cursor (the place does not
        matter: the rows are put in particle order by :meth:`_expand`). Rows longer than row_cap, or a
        pool too small for all, are only counted; the host then grows and sweeps again. Returns (the
        longest row, if longer than row_cap, else 0; the entries of all rows)."""
        self.cursor[None] = 0
        self.needed[None] = 0
        if ti.static(ser):
            ti.loop_config(serialize=True)
        for i in range(n):
            c = 0
            if self.state.active[i] == 1:
                # one spare entry past row_cap: a candidate is written at min(c, row_cap) before it is
                # counted, so once a row holds row_cap entries the candidates after it land in the spare
                # entry, not on the last kept one
                buf = ti.Vector([0] * (row_cap + 1), dt=ti.i32)
                pi = self.state.pos[i]
                ri = self.state.radius[i]
                for k in range(self.walls.count):
                    buf[ti.min(c, row_cap)] = k - WALL_KEY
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
                        for q in range(cell_start[base + x0], cell_start[base + x1 + 1]):
                            # branch-free: j > i is a coin toss the branch predictor loses
                            j = self.sorted_ids[q]
                            cut = ri + self.state.radius[j] + skin
                            near = (j > i) & ((self.state.pos[j] - pi).norm_sqr() < cut * cut)
                            buf[ti.min(c, row_cap)] = j
                            c += ti.select(near, 1, 0)
                if c > row_cap:  # rare: an atomic per particle on one shared line would cost more than the row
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
                    self.sweep_at[i] = at
                    if at + c <= pool.cap:
                        for a in range(c):
                            pool.sweep_keys[at + a] = buf[a]
            self.row_len[i] = c
        return ti.Vector([self.needed[None], self.cursor[None]])

    @ti.kernel
    def _finish(self, n: ti.i32, rows: ti.i32, src: ti.template(), dst: ti.template(), ser: ti.template()):
        """Steps 4-5 and the build's positions in one launch: the histories carried, the CSR offsets, the
        new rows with their histories, and every particle's position at this build."""
        self._compact(n, rows, src, dst)
        self._scan(n, self.row_len, dst.start)
        self._expand(n, dst)
        self._commit(n, ser)

    @ti.func
    def _compact(self, n, rows, src: ti.template(), dst: ti.template()):
        """The histories to carry, from ``src``'s rows (particles below ``rows`` have one) to the front of
        ``dst`` in row order (``kept_start`` their row offsets, their count in ``kept_start[n]``). Kept: a
        nonzero spring, owner and partner alive and not added since the last build, and the partner in the
        owner's new row (the sweep's, in ``dst.sweep_keys``). Serial and forward, so that ``dst`` may be
        ``src``: entry p moves to a place <= p. (A particle not added since the last build is below ``rows``;
        the bound keeps a reset grid from reading the rows its pool held for an earlier Simulation.)"""
        h = 0
        ti.loop_config(serialize=True)
        for i in range(n):
            self.kept_start[i] = h
            if i < rows and self.state.active[i] == 1 and self.state.added_since_build[i] == 0:
                a = self.sweep_at[i]
                a1 = a + self.row_len[i]
                for p in range(src.start[i], src.start[i + 1]):
                    k = src.key[p]
                    f = src.ft[p]
                    m = src.mr[p]
                    nz = 0
                    for d in ti.static(range(3)):
                        if f[d] != 0.0 or m[d] != 0.0:
                            nz = 1
                    if k >= 0:
                        if self.state.active[k] == 0 or self.state.added_since_build[k] == 1:
                            nz = 0
                    # both rows are sorted by key: one merge walk (sweep_keys has a spare entry past any row)
                    while a < a1 and dst.sweep_keys[a] < k:
                        a += 1
                    if nz == 1 and a < a1 and dst.sweep_keys[a] == k:
                        dst.key[h] = k
                        dst.ft[h] = f
                        dst.mr[h] = m
                        h += 1
        self.kept_start[n] = h

    @ti.func
    def _expand(self, n, dst: ti.template()):
        """Write the new rows (keys from ``dst.sweep_keys``) at their CSR offsets, with the compacted
        histories merged in by key. Serial, last row first and each row from its end: the write
        to entry p comes after every read of a history at p or beyond (a row's histories are a
        subset of its keys, and ``start[i] >= kept_start[i]``)."""
        zero = ti.Vector([0.0, 0.0, 0.0])
        ti.loop_config(serialize=True)
        for r in range(n):
            i = n - 1 - r
            q0 = self.kept_start[i]
            q = self.kept_start[i + 1] - 1
            s0 = dst.start[i]
            at = self.sweep_at[i] - s0  # scratch index of entry p: at + p
            p = dst.start[i + 1] - 1
            while p >= s0:
                k = dst.sweep_keys[at + p]
                f = zero
                m = zero
                if q >= q0:
                    if dst.key[q] == k:
                        f = dst.ft[q]
                        m = dst.mr[q]
                        q -= 1
                dst.key[p] = k
                dst.ft[p] = f
                dst.mr[p] = m
                p -= 1

    @ti.func
    def _commit(self, n, ser: ti.template()):
        if ti.static(ser):
            ti.loop_config(serialize=True)
        for i in range(n):
            self.state.pos_build[i] = self.state.pos[i]
            self.state.added_since_build[i] = 0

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
        box = np.asarray(self._bbox(n, self.serial), dtype=np.float64)
        lo, hi = box[:3], box[3:]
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
        self._bin(n, ncell, lo, float(cell), dims.astype(np.int32), self.cell_count, self.cell_start,
                  self.cell_fill, self.serial)
        old = self.pool
        while True:
            need, total = (int(v) for v in self._sweep(n, self.cell_start, self.pool, self.row_cap, self.serial))
            if need <= self.row_cap and total <= self.pool.cap:
                break
            if need > self.row_cap:  # a longer row than the local array holds: recompile, larger
                self.row_cap = 16 * int(math.ceil(1.25 * need / 16))
            if total > self.pool.cap:  # the histories are compacted from the old pool into the new
                if self.pool is not old:
                    self.pool.destroy()
                self.pool = Pool(self.state.capacity, _grow(total, self.quantum), self.fp)
                self.grows += 1
        self._finish(n, self.rows, old, self.pool, self.serial)
        if old is not self.pool:
            old.destroy()
        self.builds += 1
        self.rows = n

    def load_rows(self, start: np.ndarray, key: np.ndarray, ft: np.ndarray, mr: np.ndarray) -> None:
        """Install saved rows (a checkpoint); the next build carries their history."""
        total = int(start[-1])
        if total > self.pool.cap:
            self.pool.destroy()
            self.pool = Pool(self.state.capacity, _grow(total, self.quantum), self.fp)
        pool = self.pool
        self.rows = len(start) - 1
        s = np.full(pool.n + 1, total, np.int32)
        s[: len(start)] = start
        pool.start.from_numpy(s)
        for field, arr in ((pool.key, key), (pool.ft, ft), (pool.mr, mr)):
            full = np.zeros(field.shape + tuple(arr.shape[1:]), arr.dtype)
            full[:total] = arr[:total]
            field.from_numpy(full)

    def rows_numpy(self, high: int) -> dict[str, np.ndarray]:
        """The owned rows of particles [0, high): start (high + 1), key, ft, mr (start[-1] entries).

        Particles at or past the last build's count (added since) have empty rows."""
        pool = self.pool
        rows = min(self.rows, high)
        start = np.empty(high + 1, np.int32)
        start[: rows + 1] = pool.start.to_numpy()[: rows + 1]
        start[rows + 1:] = start[rows]
        total = int(start[-1]) if high > 0 else 0
        return {"start": start, "key": pool.key.to_numpy()[:total], "ft": pool.ft.to_numpy()[:total],
                "mr": pool.mr.to_numpy()[:total]}

    @ti.kernel
    def _touching_pairs(self, n: ti.i32, pool: ti.template()) -> ti.i32:
        state = self.state
        c = 0
        for i in range(n):
            if state.active[i] == 1:
                for e in range(pool.start[i], pool.start[i + 1]):
                    j = pool.key[e]
                    if j >= 0:
                        reach = state.radius[i] + state.radius[j]
                        if state.active[j] == 1 and (state.pos[j] - state.pos[i]).norm() < reach:
                            c += 1
        return c

    def contact_count(self) -> int:
        """Number of touching particle pairs in the lists (built for the current state by the caller)."""
        return int(self._touching_pairs(self.state.high, self.pool))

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
