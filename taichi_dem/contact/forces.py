"""One contact turned into forces: the chosen laws applied to a particle pair or a particle and a wall.

For a contact of overlap δ along the unit normal n (from body i towards body j), the relative velocity
of the contact points is ``v_c = v_i − v_j + (l_i ω_i + l_j ω_j) × n`` (l: distance from each centre
to the contact point), split into ``v_n = v_c·n`` and ``v_t = v_c − v_n n``. The stored tangential and
rolling histories are first rotated into the current tangent plane (their length kept, LIGGGHTS
``tangential_history``); then the normal–tangential law gives ``F_n``, ``F_t`` and the rolling law
the torque ``M_r`` from the relative spin's tangential part. Body i feels ``F = −F_n n + F_t`` and
``T_i = l_i n × F_t + M_r``; body j feels ``−F`` and ``T_j = l_j n × F_t − M_r``.

Walls are bodies of infinite mass and radius at rest: ``R* = R``, ``m* = m``, ``l_j = 0``.
"""

import taichi as ti

from taichi_dem.contact import get_law
from taichi_dem.neighbors import WALL_KEY


@ti.func
def rotate_into_plane(h, n):
    """Project a history vector onto the plane normal to n, keeping its length."""
    hp = h - h.dot(n) * n
    mp2 = hp.norm_sqr()
    out = hp
    if mp2 > 0.0:  # zero for a new contact: no work
        out = hp * ti.sqrt(h.norm_sqr() / mp2)  # one root instead of two
    return out


@ti.data_oriented
class ContactForces:
    """The contact laws of a simulation, applied to its particles and walls.

    Parameters
    ----------
    particles : ParticleState
    walls : WallSet
    pair : struct field (n_materials, n_materials)
        The constants of each material pair (:func:`taichi_dem.contact.params.pair_params_type`).
    wall_material : i32 field
        Material id of each wall, by wall id.
    contact_model, rolling_model : str
        Names in the registries of :mod:`taichi_dem.contact`.
    """

    def __init__(self, particles, walls, pair, wall_material, contact_model: str, rolling_model: str):
        self.particles = particles
        self.walls = walls
        self.pair = pair
        self.wall_material = wall_material
        self.normal_tangential = get_law("normal_tangential", contact_model)
        self.rolling = get_law("rolling", rolling_model)

    @ti.func
    def contact(self, delta, n, vi, vj, wi, wj, li, lj, r_star, m_star, i_roll, p, ft_old, mr_old, dt):
        """Force and torque on body i, torque on body j, from one contact; the updated histories."""
        vc = vi - vj + (li * wi + lj * wj).cross(n)
        rate = vc.dot(n)  # dδ/dt > 0 approaching (n points from i to j)
        vt = vc - rate * n
        ft0 = rotate_into_plane(ft_old, n)
        mr0 = rotate_into_plane(mr_old, n)
        fn, ft, ft_hist, kn = self.normal_tangential(delta, rate, vt, ft0, r_star, m_star, p, dt)
        wrel = wi - wj
        wr = wrel - wrel.dot(n) * n
        mr, mr_hist = self.rolling(wr, mr0, fn, kn, r_star, i_roll, p, dt)
        force = -fn * n + ft
        lever = n.cross(ft)
        torque = li * lever + mr
        torque_j = lj * lever - mr  # j feels −force at −lj n, and −mr
        return force, torque, torque_j, ft_hist, mr_hist

    @ti.func
    def wall_entry(self, i, pool, e, pos_i, r_i, dt):
        """Force and torque on particle i from the wall of pool entry e (history in the entry)."""
        state = self.particles
        walls = self.walls
        wid = pool.key[e] + WALL_KEY
        gap, normal = walls.gap(wid, pos_i, r_i)
        f = ti.Vector([0.0, 0.0, 0.0])
        t = ti.Vector([0.0, 0.0, 0.0])
        if gap > 0.0:
            m = state.mass[i]
            p = self.pair[state.material[i], self.wall_material[wid]]
            zero = ti.Vector([0.0, 0.0, 0.0])
            f, t, _, ft_new, mr_new = self.contact(
                gap, normal, state.vel[i], zero, state.omega[i], zero, r_i - gap, 0.0, r_i, m,
                state.inertia[i] + m * r_i * r_i, p, pool.ft[e], pool.mr[e], dt)
            pool.ft[e] = ft_new
            pool.mr[e] = mr_new
        else:  # contact open: history dropped
            pool.ft[e] = ti.Vector([0.0, 0.0, 0.0])
            pool.mr[e] = ti.Vector([0.0, 0.0, 0.0])
        return f, t

    @ti.func
    def walls_of(self, i, pool, pos_i, r_i, dt):
        """Force and torque on particle i from the walls near it, and the row's first partner entry.

        Wall entries (key < 0) lead every row, so the scan stops at the first partner instead of
        reading the whole row twice (at 20k particles the scan alone cost a third of the walls' time).
        """
        f = ti.Vector([0.0, 0.0, 0.0])
        t = ti.Vector([0.0, 0.0, 0.0])
        e = pool.start[i]
        row_end = pool.start[i + 1]
        # no short-circuit `and` in Taichi: key[row_end] may be read, the pool's spare entry covers it
        while e < row_end and pool.key[e] < 0:
            df, dm = self.wall_entry(i, pool, e, pos_i, r_i, dt)
            f += df
            t += dm
            e += 1
        return f, t, e

    @ti.func
    def pair_contact(self, j, offset, dist2, r_i, v_i, w_i, m_i, inertia_i, mat_i, ft_old, mr_old, dt):
        """Contact of particle i (radius, velocity, spin, mass, inertia about the contact point
        ``I + m r²`` and material, read once per row by the caller) with particle j at centre offset
        ``offset`` (|offset|² = dist2 < (r_i + r_j)²): (touching, force on i, torque on i, torque on j,
        ft_new, mr_new); j feels −force. All zero when not touching (rounding, or coincident centres)."""
        state = self.particles
        touching = 0
        df = ti.Vector([0.0, 0.0, 0.0])
        dm = ti.Vector([0.0, 0.0, 0.0])
        dm_j = ti.Vector([0.0, 0.0, 0.0])
        ft_new = ti.Vector([0.0, 0.0, 0.0])
        mr_new = ti.Vector([0.0, 0.0, 0.0])
        r_j = state.radius[j]
        dist = ti.sqrt(dist2)
        delta = r_i + r_j - dist
        if delta > 0.0 and dist > 0.0:
            touching = 1
            normal = offset / dist
            m_j = state.mass[j]
            r_star = r_i * r_j / (r_i + r_j)
            m_star = m_i * m_j / (m_i + m_j)
            inertia_j = state.inertia[j] + m_j * r_j * r_j
            i_roll = inertia_i * inertia_j / (inertia_i + inertia_j)
            p = self.pair[mat_i, state.material[j]]
            df, dm, dm_j, ft_new, mr_new = self.contact(
                delta, normal, v_i, state.vel[j], w_i, state.omega[j],
                r_i - 0.5 * delta, r_j - 0.5 * delta, r_star, m_star, i_roll, p,
                ft_old, mr_old, dt)
        return touching, df, dm, dm_j, ft_new, mr_new
