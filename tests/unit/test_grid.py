"""The dense-grid Verlet list finds exactly the pairs brute force finds; history handling."""

import math

import numpy as np
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from taichi_dem import Interaction, Material, Plane, Simulation
from taichi_dem.runtime import reset

MAT = Material("m", 2500.0, 1e7, 0.25)


def brute_force(pos, rad, skin):
    d = np.linalg.norm(pos[:, None, :] - pos[None, :, :], axis=2)
    cut = rad[:, None] + rad[None, :] + skin
    i, j = np.nonzero(np.triu(d < cut, k=1))
    return set(zip(i.tolist(), j.tolist(), strict=False))


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(n=st.integers(2, 400), ratio=st.floats(1.0, 4.0), box=st.floats(0.01, 0.08),
       skin_frac=st.floats(0.0, 0.5), seed=st.integers(0, 2**31 - 1), start_k=st.sampled_from([2, 16]))
def test_grid_equals_brute_force(n, ratio, box, skin_frac, seed, start_k):
    reset()
    rng = np.random.default_rng(seed)
    r_min = 0.001
    rad = rng.uniform(r_min, r_min * ratio, n)
    pos = rng.uniform(0, box, (n, 3))
    pos[: n // 10] += 10 * box  # a far cluster makes the box sparse
    skin = skin_frac * 2 * rad.max()
    # one capacity for all examples: array shapes are compile-time constants in Taichi
    sim = Simulation([MAT], [Interaction("m", "m", 0.5, 0.3)], capacity=405, skin=skin,
                     max_neighbors=start_k, precision="f64")
    idx = sim.add_particles(pos, rad, "m")
    # deactivate a few: removed particles must not appear
    gone = idx[rng.random(n) < 0.1]
    sim.remove_particles(gone)
    sim.prepare()
    alive = np.setdiff1d(idx, gone)
    expect = {(int(alive[a]), int(alive[b])) for a, b in brute_force(pos[alive], rad[alive], skin)}
    assert sim.grid.pairs_numpy() == expect


def entry(sim, i, j):
    """Pool index of the pair (i, j) (held by min(i, j)), or None."""
    return sim.grid.entry(i, j)


def test_history_follows_partner_through_rebuilds():
    r = 0.001
    sim = Simulation([MAT], [Interaction("m", "m", 0.5, 0.5)], gravity=(0, 0, 0), capacity=8,
                     skin=0.2 * r, precision="f64")
    sim.add_particles([[0, 0, 0], [0.1, 0, 0], [1.999 * r, 0, 0]], r, "m")  # 0 touches 2
    sim.prepare()
    a = entry(sim, 0, 2)
    sim.grid.pool.ft[a] = [0.0, 1.0, 2.0]
    sim.grid.pool.mr[a] = [0.0, 3.0, 4.0]
    # particle 1 moves next to 0: the sorted row becomes [1, 2] and the history must follow j = 2
    sim.particles.pos[1] = [-1.999 * r, 0, 0]
    sim.grid.build(sim.r_max)
    assert entry(sim, 0, 1) == entry(sim, 0, 2) - 1
    a = entry(sim, 0, 2)
    assert np.array_equal(sim.grid.pool.ft[a].to_numpy(), [0.0, 1.0, 2.0])
    assert np.array_equal(sim.grid.pool.mr[a].to_numpy(), [0.0, 3.0, 4.0])
    assert not sim.grid.pool.ft[entry(sim, 0, 1)].to_numpy().any()
    # a particle recycled into slot 2 is a new partner: its pair history starts from zero
    sim.remove_particles([2])
    sim.add_particles([[1.999 * r, 0, 0]], r, "m")
    sim.grid.build(sim.r_max)
    assert not sim.grid.pool.ft[entry(sim, 0, 2)].to_numpy().any()


def test_history_dropped_when_contact_opens():
    r = 0.001
    sim = Simulation([MAT], [Interaction("m", "m", 0.5, 0.5)], gravity=(0, 0, 0), capacity=2,
                     skin=0.5 * r, precision="f64")
    sim.add_particles([[0, 0, 0], [1.999 * r, 0, 0]], r, "m", velocity=[[0, 0.01, 0], [0, -0.01, 0]])
    sim.run(steps=5)
    a = entry(sim, 0, 1)
    assert np.abs(sim.grid.pool.ft[a].to_numpy()).max() > 0  # shearing contact loads the spring
    sim.particles.pos[1] = [2.1 * r, 0, 0]  # still a neighbour (within the skin), no longer touching
    sim.run(steps=1)
    assert entry(sim, 0, 1) is not None
    assert not sim.grid.pool.ft[entry(sim, 0, 1)].to_numpy().any()


def test_pool_grows_and_keeps_history():
    # a dense cluster needs more entries than the initial pool: it grows, histories survive
    r = 0.001
    rng = np.random.default_rng(3)
    pos = rng.uniform(0, 6 * r, (60, 3))
    sim = Simulation([MAT], [Interaction("m", "m", 0.5, 0.5)], gravity=(0, 0, 0), capacity=100,
                     skin=0.5 * r, max_neighbors=1, precision="f64")
    sim.add_particles([[0, 0, 0], [1.999 * r, 0, 0]], r, "m", velocity=[[0, 0.01, 0], [0, -0.01, 0]])
    sim.run(steps=5)
    ft = sim.grid.pool.ft[entry(sim, 0, 1)].to_numpy()
    assert np.abs(ft).max() > 0
    cap0 = sim.grid.pool.cap
    sim.add_particles(pos + [0.0, 0.0, 20 * r], r, "m")
    sim.grid.build(sim.r_max)
    assert sim.grid.pool.cap > cap0 and sim.grid.grows >= 1
    assert np.array_equal(sim.grid.pool.ft[entry(sim, 0, 1)].to_numpy(), ft)


def test_long_rows_grow_the_sweep_buffer():
    # a big sphere among many small ones has more partners than the sweep's first local array
    reset()
    rng = np.random.default_rng(5)
    u = rng.normal(size=(60, 3))
    small = u / np.linalg.norm(u, axis=1)[:, None] * rng.uniform(0.0056, 0.0075, (60, 1))
    pos = np.vstack([[0.0, 0.0, 0.0], small])
    rad = np.r_[0.005, np.full(len(small), 0.001)]
    sim = Simulation([MAT], [Interaction("m", "m", 0.5, 0.3)], gravity=(0, 0, 0), capacity=len(pos),
                     skin=0.002, precision="f64")
    sim.add_particles(pos, rad, "m")
    k0 = 32
    sim.prepare()
    assert sim.grid.row_cap > k0
    assert sim.grid.pairs_numpy() == brute_force(pos, rad, 0.002)


def test_wall_reach_boxes_skip_no_wall_within_reach():
    """The sweep tests a wall's exact gap only inside its reach box: the wall entries must be the
    ones an unfiltered sweep finds, for every wall kind (boxes are conservative)."""
    from taichi_dem import Cylinder, Plane, Slot

    reset()
    rng = np.random.default_rng(7)
    s3 = 1 / np.sqrt(3)
    walls = [Plane((0, 0, 0), (0, 0, 1), "m"), Plane((0.05, 0, 0), (-1, 0, 0), "m"),
             Plane((0.02, 0.02, 0.02), (s3, s3, s3), "m"),  # tilted, unbounded: no box
             Plane((0.03, 0.02, 0.03), (0.6, 0, 0.8), "m", u_axis=(0, 1, 0), half_size=(0.008, 0.006)),
             Cylinder((0.025, 0.025, 0.02), (0.3, 1.0, 0.2), 0.006, 0.02, "m"),
             Cylinder((0.02, 0.02, 0.03), (0, 0, 1), 0.01, 0.02, "m", inside=True),
             Slot((0.03, 0.03, 0.045), (0, 0, -1), (1, 0, 0), 0.01, 0.02, "m", name="top", floor=True),
             Slot((0.01, 0.04, 0.01), (0, 0, 1), (1, 0, 0), 0.008, 0.01, "m", name="gate", floor=False)]
    sim = Simulation([MAT], [Interaction("m", "m", 0.5, 0.3)], walls=walls, capacity=3000, skin=0.0015,
                     gravity=(0, 0, 0), precision="f32")
    sim.add_particles(rng.uniform(-0.005, 0.055, (3000, 3)), 0.001, "m")
    sim.prepare()
    g = sim.grid

    def wall_rows():
        r = g.rows_numpy(sim.particles.high)
        return [tuple(r["key"][r["start"][i]:r["start"][i + 1]][r["key"][r["start"][i]:r["start"][i + 1]] < 0])
                for i in range(sim.particles.high)]

    boxed = wall_rows()
    lo, hi = g.walls.reach_boxes(g._box_margin)
    pos = sim.state()["position"]
    inside = np.all((pos[:, None, :] >= lo[None]) & (pos[:, None, :] <= hi[None]), axis=2)
    assert inside.mean() < 0.5  # the boxes do skip most particle-wall tests
    g.walls.reach_boxes = lambda m: (np.full((len(walls), 3), -1e30), np.full((len(walls), 3), 1e30))
    g._box_margin = None
    g.build(sim.r_max)
    assert wall_rows() == boxed
    assert sum(len(w) for w in boxed) > 300  # many wall entries of every kind were compared


def _histories(sim):
    """{(owner, key): (ft, mr)} of every pool entry holding a nonzero spring."""
    r = sim.grid.rows_numpy(sim.particles.high)
    owner = np.repeat(np.arange(sim.particles.high), np.diff(r["start"]))
    out = {}
    for o, k, f, m in zip(owner, r["key"], r["ft"], r["mr"], strict=True):
        if f.any() or m.any():
            out[(int(o), int(k))] = (f.copy(), m.copy())
    return out


@settings(max_examples=6, deadline=None, phases=[Phase.generate])
@given(seed=st.integers(0, 2**31 - 1), shift=st.floats(0.0, 3.0), grow=st.booleans())
def test_build_carries_every_history_in_place(seed, shift, grow):
    # The build compacts the histories to the pool's front and writes the new rows over them from
    # the back: rows shrink, grow and move. Every history must land on its pair in the new rows,
    # and only there: nonzero springs on every entry (walls too), particles moved by up to `shift`
    # radii (pairs leave and join rows), some removed, some re-added (fresh: no history). `grow`: a
    # pool sized from one entry per particle, grown at the first build (tight, 15 % headroom).
    reset()
    rng = np.random.default_rng(seed)
    r = 0.001
    n = 300
    pos = rng.uniform(0, 16 * r, (n, 3))
    sim = Simulation([MAT], [Interaction("m", "m", 0.5, 0.3)], walls=[Plane((0, 0, 0), (0, 0, 1), "m")],
                     gravity=(0, 0, 0), capacity=n, skin=0.5 * r, max_neighbors=1 if grow else 16,
                     precision="f64")
    sim.add_particles(pos, rng.uniform(0.8 * r, r, n), "m")
    sim.prepare()
    rows = sim.grid.rows_numpy(n)
    m = len(rows["key"])
    sim.grid.load_rows(rows["start"], rows["key"], rng.normal(size=(m, 3)), rng.normal(size=(m, 3)))
    before = _histories(sim)
    assert len(before) == m
    s = sim.particles.to_numpy()
    sim.particles.pos.from_numpy((s["position"] + rng.uniform(-shift * r, shift * r, (n, 3))).astype(np.float64))
    gone = rng.choice(n, 20, replace=False)
    sim.remove_particles(gone)
    back = sim.add_particles(rng.uniform(0, 16 * r, (10, 3)), r, "m")  # into freed slots: fresh
    sim.grid.build(sim.r_max)
    after = _histories(sim)
    alive = np.ones(n, bool)
    alive[gone] = False
    alive[back] = True
    fresh = np.zeros(n, bool)
    fresh[back] = True
    r2 = sim.grid.rows_numpy(n)
    owner = np.repeat(np.arange(n), np.diff(r2["start"]))
    expect = {}
    for o, k in zip(owner.tolist(), r2["key"].tolist(), strict=True):
        ok = not fresh[o] and (k < 0 or (alive[k] and not fresh[k]))
        if ok and (o, k) in before:
            expect[(o, k)] = before[(o, k)]
    assert after.keys() == expect.keys()
    for pk, (f, mm) in expect.items():
        assert np.array_equal(after[pk][0], f) and np.array_equal(after[pk][1], mm), pk
    assert len(expect) > 0.3 * len(before) or shift > 1.0  # the test carries many histories


def test_long_row_forces_are_hertz_for_every_partner():
    # a big sphere owns a row of 52 partners, more than the force pass lists per block (ROW_BLOCK =
    # 32): every 4th lies within the skin but does not touch, and carries a history that must be
    # dropped; each touching one must get the Hertz force of its own overlap (at rest: no damping,
    # friction or rolling), F = 4/3 E* sqrt(R*) δ^1.5, and the big one their sum reversed
    reset()
    big, small, n = 0.005, 0.001, 52
    k = np.arange(n) + 0.5  # Fibonacci sphere: neighbours ~3 mm apart, no small–small contact
    z = 1.0 - 2.0 * k / n
    phi = np.pi * (1.0 + 5 ** 0.5) * k
    u = np.c_[np.sqrt(1 - z * z) * np.cos(phi), np.sqrt(1 - z * z) * np.sin(phi), z]
    far = np.arange(n) % 4 == 3
    delta = np.where(far, -2e-4, np.linspace(2e-6, 6e-5, n))  # far ones: a 0.2 mm gap, within the skin
    pos = np.vstack([[0.0, 0.0, 0.0], u * (big + small - delta)[:, None]])
    sim = Simulation([MAT], [Interaction("m", "m", 0.5, 0.5, 0.1)], gravity=(0, 0, 0), capacity=n + 1,
                     skin=0.0005, precision="f64")
    sim.add_particles(pos, np.r_[big, np.full(n, small)], "m")
    sim.prepare()
    rows = sim.grid.rows_numpy(1)
    assert list(rows["key"][: rows["start"][1]]) == list(range(1, n + 1))  # one row holds all 52
    pool = sim.grid.pool
    for j in np.nonzero(far)[0]:  # stale springs on the open contacts, across both blocks
        pool.ft[int(j)] = [1e-4, 2e-4, 0.0]
        pool.mr[int(j)] = [0.0, 0.0, 3e-7]
    sim.invalidate_forces()
    sim.prepare()  # forces again, zero history increment
    f = sim.particles.force.to_numpy()[: n + 1]
    e_star = MAT.youngs_modulus / (2.0 * (1.0 - MAT.poisson ** 2))
    r_star = big * small / (big + small)
    hertz = np.where(far, 0.0, 4.0 / 3.0 * e_star * np.sqrt(r_star) * np.clip(delta, 0, None) ** 1.5)
    np.testing.assert_allclose(f[1:], u * hertz[:, None], rtol=1e-9, atol=1e-12 * hertz.max())
    np.testing.assert_allclose(f[0], -(u * hertz[:, None]).sum(0), rtol=0, atol=1e-9 * hertz.max())
    assert not pool.ft.to_numpy()[: n][far].any() and not pool.mr.to_numpy()[: n][far].any()
    reset()


def test_lists_are_rebuilt_as_often_as_the_skin_needs():
    # a falling sphere: a rebuild is due when its next drift would take it past skin/2 from where the
    # lists were built, so after a fall of D the rebuilds number D/(skin/2), give or take one (a rebuild
    # every step is slow, a late one misses contacts)
    sim = Simulation([MAT], [Interaction("m", "m", 0.5, 0.4)], capacity=1, precision="f64", dt=1e-5, skin=1e-3)
    sim.add_particles([[0.0, 0.0, 0.0]], 0.001, "m", velocity=[[0.0, 0.0, -1.0]])
    sim.run(steps=2000)
    fall = -float(sim.state()["position"][0, 2])
    step = (1.0 + 9.81 * 0.02) * 1e-5  # the longest drift
    half = 0.5e-3
    rebuilds = sim.grid.builds - 1  # the first build is at the start
    assert math.floor(fall / half) <= rebuilds <= fall / (half * (1 - 1e-3) - step) + 1
