"""Sorting the particles by grid cell renumbers them and changes nothing else.

A seeded pour into a box with an outlet, its particles added in scrambled slot order (so the sort
has work to do), each with a unique tag. After ``sort_by_cell`` every particle array must be the
old one permuted, the active particles first and in cell order, every contact history the old one
(the same pair by tags, springs negated where the owner changed), and the removal records still
point at the removed particles. Then the sorted and an unsorted copy, stepped on together, must
agree to rounding: in f64 the summation order alone differs (
observed 6e-17 m after 500 steps; tolerance 1e-12 m on 1 mm beads).
"""

import numpy as np
import pytest

from sweeps.config import load_config
from taichi_dem import Interaction, Material, Simulation
from taichi_dem.errors import ConfigError
from taichi_dem.runtime import reset
from tests.conftest import outlet_box

BEAD = Material("bead", 2500.0, 1e7, 0.25)
STEEL = Material("steel", 7800.0, 2e7, 0.3)


def pour(n=300, fresh=True):
    if fresh:
        reset()
    rng = np.random.default_rng(5)
    pos, r, walls = outlet_box(rng, n, 8, 0.006)
    sim = Simulation([BEAD, STEEL], [Interaction("bead", "bead", 0.5, 0.4, 0.05),
                                     Interaction("bead", "steel", 0.5, 0.4, 0.05)],
                     walls=walls, capacity=n, execution="serial", precision="f64")
    scramble = rng.permutation(n)
    v = rng.normal(0.0, 0.05, (n, 3)) + [0.0, 0.0, -0.3]
    sim.add_particles(pos[scramble], r[scramble], "bead", velocity=v[scramble], tag=np.arange(n))
    sim.run(steps=1500)
    sim.set_gate("outlet", True)
    sim.run(steps=1400)
    return sim


def histories(sim):
    """{(tag_a, tag_b) or (tag, wall key): (ft, mr) as felt by the lower tag} for nonzero springs."""
    tag = sim.state()["tag"]
    r = sim.grid.rows_numpy(sim.particles.high)
    owner = np.repeat(np.arange(sim.particles.high), np.diff(r["start"]))
    out = {}
    for o, k, f, m in zip(owner, r["key"], r["ft"], r["mr"], strict=True):
        if np.any(f) or np.any(m):
            if k < 0:
                out[(int(tag[o]), int(k))] = (f, m)
            else:
                a, b = int(tag[o]), int(tag[k])
                out[(a, b) if a < b else (b, a)] = (f, m) if a < b else (-f, -m)
    return out


def test_sort_renumbers_state_histories_and_records():
    sim = pour()
    ref = pour(fresh=False)  # same seed, same runtime: the unsorted twin
    s0, h0 = sim.state(), histories(sim)
    n_out = int((~s0["active"]).sum())
    assert n_out > 0 and len(h0) > 100  # particles left, contacts with springs exist
    g = sim.grid  # the grid of the last build orders the sort (the sort then builds anew)
    lo, cs, d = g.lo[None].to_numpy(), g.cell_size[None], g.dims[None].to_numpy()
    perm = sim.sort_by_cell()
    s1 = sim.state()
    assert sorted(perm) == list(range(sim.capacity))
    for k in ("position", "velocity", "angular_velocity", "radius", "mass", "tag", "active"):
        np.testing.assert_array_equal(s1[k], s0[k][perm], err_msg=k)
    n_act = int(s1["active"].sum())
    assert s1["active"][:n_act].all() and sim.particles.high == n_act
    # active particles in nondecreasing cell order of that grid
    c = np.clip(np.floor((s1["position"][:n_act] - lo) / cs), 0, d - 1).astype(int)
    cid = c[:, 0] + d[0] * (c[:, 1] + d[1] * c[:, 2])
    assert np.all(np.diff(cid) >= 0)
    h1 = histories(sim)  # after the build the sort ends with, which carried the renumbered histories
    assert h1.keys() == h0.keys()
    for k in h0:
        np.testing.assert_array_equal(h1[k][0], h0[k][0])
        np.testing.assert_array_equal(h1[k][1], h0[k][1])
    # stepping on: the sorted copy and the unsorted twin agree to rounding, by tag
    sim.run(steps=500)
    ref.run(steps=500)
    a, b = sim.state(), ref.state()
    out_a, out_b = sim.discharged(), ref.discharged()
    np.testing.assert_array_equal(np.sort(out_a["tag"]), np.sort(out_b["tag"]))
    assert np.all(a["tag"][out_a["id"]] == out_a["tag"])  # records point at the removed particles
    ia = np.argsort(np.where(a["active"], a["tag"], 1 << 30))
    ib = np.argsort(np.where(b["active"], b["tag"], 1 << 30))
    n = int(a["active"].sum())
    assert n == int(b["active"].sum())
    np.testing.assert_allclose(a["position"][ia[:n]], b["position"][ib[:n]], rtol=0, atol=1e-12)
    # sorts from inside run() (a callback every 100 steps): the removal records of the run are renumbered
    # in the device buffer, and the rows are rebuilt before the next step
    sim.run(steps=600, callback=lambda s: s.sort_by_cell(), callback_interval=100)
    ref.run(steps=600)
    a, b = sim.state(), ref.state()
    out_a, out_b = sim.discharged(), ref.discharged()
    assert len(out_a) > 0
    np.testing.assert_array_equal(np.sort(out_a["tag"]), np.sort(out_b["tag"]))
    assert np.all(a["tag"][out_a["id"]] == out_a["tag"])
    ia = np.argsort(np.where(a["active"], a["tag"], 1 << 30))
    ib = np.argsort(np.where(b["active"], b["tag"], 1 << 30))
    n = int(a["active"].sum())
    np.testing.assert_allclose(a["position"][ia[:n]], b["position"][ib[:n]], rtol=0, atol=1e-12)
    reset()


def test_sort_interval_is_checked():
    with pytest.raises(ConfigError, match="run.sort_interval_s"):
        load_config(overrides={"run": {"sort_interval_s": -0.1}})
