"""Taichi storage and contact geometry of the analytic walls (the specs: :mod:`taichi_dem.walls.specs`)."""


import numpy as np
import taichi as ti

from taichi_dem.walls.specs import Cylinder, Plane, Slot


def kind_counts(walls) -> tuple[int, int, int]:
    """(planes, cylinders, slots) among ``walls``; anything else is a TypeError."""
    unknown = [w for w in walls if not isinstance(w, (Plane, Cylinder, Slot))]
    if unknown:
        raise TypeError(f"walls must be Plane, Cylinder or Slot, got {unknown[0]!r}")
    return (sum(isinstance(w, Plane) for w in walls), sum(isinstance(w, Cylinder) for w in walls),
            sum(isinstance(w, Slot) for w in walls))


@ti.data_oriented
class WallSet:
    """All walls of a simulation, grouped by kind, with a global wall id per wall.

    Ids run planes first, then cylinders, then slots; ``names[id]`` and ``materials[id]``
    give each wall's name and material id.
    """

    def __init__(self, walls: list, material_index: dict[str, int], fp):
        self.n_planes, self.n_cyl, self.n_slots = kind_counts(walls)
        self._np_fp = np.float32 if fp == ti.f32 else np.float64
        self.count = self.n_planes + self.n_cyl + self.n_slots
        vec3 = ti.types.vector(3, fp)

        n = max(1, self.n_planes)
        self.pl_point, self.pl_normal = vec3.field(shape=n), vec3.field(shape=n)
        self.pl_u, self.pl_v = vec3.field(shape=n), vec3.field(shape=n)
        self.pl_half = ti.types.vector(2, fp).field(shape=n)
        self.pl_bounded = ti.field(ti.i32, shape=n)

        n = max(1, self.n_cyl)
        self.cy_center, self.cy_axis = vec3.field(shape=n), vec3.field(shape=n)
        self.cy_radius, self.cy_half_len = ti.field(fp, shape=n), ti.field(fp, shape=n)
        self.cy_inside = ti.field(ti.i32, shape=n)

        n = max(1, self.n_slots)
        self.sl_point, self.sl_normal = vec3.field(shape=n), vec3.field(shape=n)
        self.sl_u, self.sl_v = vec3.field(shape=n), vec3.field(shape=n)
        self.sl_half = ti.types.vector(2, fp).field(shape=n)
        self.sl_open, self.sl_floor = ti.field(ti.i32, shape=n), ti.field(ti.i32, shape=n)
        self.load(walls, material_index)

    def load(self, walls: list, material_index: dict[str, int]) -> None:
        """Hold ``walls``, as many of each kind as this set was made for (its kernels read the counts as
        compile-time constants), in place of the walls it held: every wall's entries are written."""
        counts = kind_counts(walls)
        if counts != (self.n_planes, self.n_cyl, self.n_slots):
            raise ValueError(f"walls: {counts} planes, cylinders and slots for a set of "
                             f"{(self.n_planes, self.n_cyl, self.n_slots)}")
        self.planes = [w for w in walls if isinstance(w, Plane)]
        self.cylinders = [w for w in walls if isinstance(w, Cylinder)]
        self.slots = [w for w in walls if isinstance(w, Slot)]
        self.ordered = self.planes + self.cylinders + self.slots
        self.names = [w.name or f"{type(w).__name__.lower()}{k}" for k, w in enumerate(self.ordered)]
        self.materials = [material_index[w.material] for w in self.ordered]
        # the entries as rows of the fields' precision (rounded by numpy as a write from Python rounds them)
        # and int32 rows, written by one kernel: an element written from Python compiles an accessor kernel
        # per field and component, about forty for a set, each paying LLVM once per shape of the arrays on
        # a machine without a cache
        pf, pi = np.zeros((max(1, self.n_planes), 14)), np.zeros((max(1, self.n_planes), 1), np.int32)
        for k, w in enumerate(self.planes):
            half = w.half_size if w.half_size is not None else (0.0, 0.0)
            pf[k] = np.concatenate([*(np.asarray(x, float) for x in w.frame()), np.asarray(half, float)])
            pi[k] = int(w.half_size is not None)
        cf, ci = np.zeros((max(1, self.n_cyl), 8)), np.zeros((max(1, self.n_cyl), 1), np.int32)
        for k, w in enumerate(self.cylinders):
            a = np.asarray(w.axis, float)
            cf[k] = np.concatenate([np.asarray(w.center, float), a / np.linalg.norm(a), [w.radius, 0.5 * w.length]])
            ci[k] = int(w.inside)
        sf, si = np.zeros((max(1, self.n_slots), 14)), np.zeros((max(1, self.n_slots), 2), np.int32)
        for k, w in enumerate(self.slots):
            sf[k] = np.concatenate([*(np.asarray(x, float) for x in w.frame()), [0.5 * w.width, 0.5 * w.length]])
            si[k] = (int(w.open), int(w.floor))
        fp = self._np_fp
        self._write(pf.astype(fp), pi, cf.astype(fp), ci, sf.astype(fp), si)

    @ti.kernel
    def _write(self, pf: ti.types.ndarray(), pi: ti.types.ndarray(), cf: ti.types.ndarray(),
               ci: ti.types.ndarray(), sf: ti.types.ndarray(), si: ti.types.ndarray()):
        # rows: planes point, normal, u, v, half sizes | bounded; cylinders centre, unit axis, radius,
        # half length | inside; slots point, normal, u, v, half width and length | open, floor
        for k in range(self.n_planes):
            _frame_row(pf, k, self.pl_point, self.pl_normal, self.pl_u, self.pl_v, self.pl_half)
            self.pl_bounded[k] = pi[k, 0]
        for k in range(self.n_cyl):
            self.cy_center[k] = _row(cf, k, 0, 3)
            self.cy_axis[k] = _row(cf, k, 3, 3)
            self.cy_radius[k] = cf[k, 6]
            self.cy_half_len[k] = cf[k, 7]
            self.cy_inside[k] = ci[k, 0]
        for k in range(self.n_slots):
            _frame_row(sf, k, self.sl_point, self.sl_normal, self.sl_u, self.sl_v, self.sl_half)
            self.sl_open[k] = si[k, 0]
            self.sl_floor[k] = si[k, 1]

    def reach_boxes(self, margin: float) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi), one row per wall id: centres outside a wall's box cannot be within
        ``margin`` − r of touching it (see :meth:`Plane.reach_box`)."""
        boxes = [w.reach_box(margin) for w in self.ordered] or [(np.zeros(3), np.zeros(3))]
        return np.array([b[0] for b in boxes]), np.array([b[1] for b in boxes])

    # -- host-side control -------------------------------------------------------------
    def slot_index(self, name: str) -> int:
        for k, w in enumerate(self.slots):
            if w.name == name:
                return k
        raise KeyError(f"no slot named {name!r}; slots: {[w.name for w in self.slots]}")

    def set_open(self, name: str, is_open: bool) -> None:
        self.sl_open[self.slot_index(name)] = int(is_open)

    def is_open(self, name: str) -> bool:
        return bool(self.sl_open[self.slot_index(name)])

    # -- contact geometry: (overlap δ, unit normal from particle centre to the wall) -----
    @ti.func
    def _from_point(self, d, r, delta, nvec):
        """Contact with the nearest solid point at offset d = centre − point: δ = r − |d|, normal −d/|d|
        (unchanged if the centre is on the point)."""
        dist = d.norm()
        if dist > 0.0:
            delta = r - dist
            nvec = -d / dist
        return delta, nvec

    @ti.func
    def _rect_gap(self, rel, r, normal, u, v, hu, hv):
        # One-sided rectangle: face contact over it, rim contact from the front outside it.
        h = rel.dot(normal)
        pu, pv = rel.dot(u), rel.dot(v)
        cu, cv = ti.math.clamp(pu, -hu, hu), ti.math.clamp(pv, -hv, hv)
        delta = -1.0
        nvec = -normal
        if pu == cu and pv == cv:
            if h > -r:
                delta = r - h
        elif h >= 0.0:
            delta, nvec = self._from_point(rel - cu * u - cv * v, r, delta, nvec)
        return delta, nvec

    @ti.func
    def gap(self, wid, p, r):
        """Overlap δ (negative: minus the gap) and contact normal of sphere (p, r) with wall id ``wid``
        (ids: planes, then cylinders, then slots)."""
        delta = -1.0
        nvec = ti.Vector([0.0, 0.0, 0.0])
        if wid < self.n_planes:
            delta, nvec = self.plane_gap(wid, p, r)
        elif wid < self.n_planes + self.n_cyl:
            delta, nvec = self.cylinder_gap(wid - self.n_planes, p, r)
        else:
            delta, nvec = self.slot_gap(wid - self.n_planes - self.n_cyl, p, r)
        return delta, nvec

    @ti.func
    def plane_gap(self, k, p, r):
        rel = p - self.pl_point[k]
        delta = -1.0
        nvec = -self.pl_normal[k]
        if self.pl_bounded[k] == 0:
            delta = r - rel.dot(self.pl_normal[k])
        else:
            h = self.pl_half[k]
            delta, nvec = self._rect_gap(rel, r, self.pl_normal[k], self.pl_u[k], self.pl_v[k], h[0], h[1])
        return delta, nvec

    @ti.func
    def cylinder_gap(self, k, p, r):
        a = self.cy_axis[k]
        rel = p - self.cy_center[k]
        t = rel.dot(a)
        radial = rel - t * a
        s = radial.norm()
        big_r, hl = self.cy_radius[k], self.cy_half_len[k]
        delta = -1.0
        nvec = a
        if self.cy_inside[k] == 0:
            if ti.abs(t) <= hl:
                if s > 0.0:
                    delta = r - (s - big_r)
                    nvec = -radial / s
            else:
                # Beyond an end: nearest point on the end disc (face or rim).
                tc = ti.math.clamp(t, -hl, hl)
                q = tc * a
                if s > big_r:
                    q += radial * (big_r / s)
                else:
                    q += radial
                delta, nvec = self._from_point(rel - q, r, delta, nvec)
        else:
            if ti.abs(t) <= hl and s > 0.0:
                delta = r - (big_r - s)
                nvec = radial / s
        return delta, nvec

    @ti.func
    def slot_gap(self, k, p, r):
        n = self.sl_normal[k]
        u, v = self.sl_u[k], self.sl_v[k]
        hw, hl = self.sl_half[k][0], self.sl_half[k][1]
        rel = p - self.sl_point[k]
        h = rel.dot(n)
        delta = -1.0
        nvec = -n
        if self.sl_open[k] == 0:
            if self.sl_floor[k] == 1:
                delta = r - h
            else:
                delta, nvec = self._rect_gap(rel, r, n, u, v, hw, hl)
        elif self.sl_floor[k] == 1:
            pu, pv = rel.dot(u), rel.dot(v)
            if ti.abs(pu) >= hw or ti.abs(pv) >= hl:
                delta = r - h
            else:
                # Inside the aperture: nearest solid point is on the nearest edge, at the rim
                # (centre above the floor) or on the aperture's side wall (below it).
                eu, ev = hw - ti.abs(pu), hl - ti.abs(pv)
                qu, qv = pu, pv
                if eu < ev:  # (sign(0) would be 0: a centred particle must still pick an edge)
                    qu = hw if pu >= 0.0 else -hw
                else:
                    qv = hl if pv >= 0.0 else -hl
                delta, nvec = self._from_point(rel - (qu * u + qv * v + ti.min(h, 0.0) * n), r, delta, nvec)
        return delta, nvec

    @ti.func
    def slot_discharges(self, k, p, r):
        """1 if the particle has passed the open aperture (centre one diameter below it)."""
        out = 0
        if self.sl_open[k] == 1:
            rel = p - self.sl_point[k]
            h = rel.dot(self.sl_normal[k])
            pu, pv = rel.dot(self.sl_u[k]), rel.dot(self.sl_v[k])
            if h < -2.0 * r and ti.abs(pu) <= self.sl_half[k][0] + r and ti.abs(pv) <= self.sl_half[k][1] + r:
                out = 1
        return out


@ti.func
def _row(a: ti.template(), k, first: ti.template(), n: ti.template()):
    """Columns ``first .. first + n - 1`` of row k of ``a``, as a vector."""
    return ti.Vector([a[k, first + m] for m in ti.static(range(n))])


@ti.func
def _frame_row(a: ti.template(), k, point: ti.template(), normal: ti.template(), u: ti.template(),
               v: ti.template(), half: ti.template()):
    """Entry k of a flat wall kind (planes, slots) from its row: point, normal, u, v, two half sizes."""
    point[k] = _row(a, k, 0, 3)
    normal[k] = _row(a, k, 3, 3)
    u[k] = _row(a, k, 6, 3)
    v[k] = _row(a, k, 9, 3)
    half[k] = _row(a, k, 12, 2)
