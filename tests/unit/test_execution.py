"""The execution modes compute the same steps, bit for bit; the GPU's atomic accumulation agrees.

"serial" (one thread, many steps per launch, serial neighbour builds), "threads" (persistent CPU
workers meeting at spin barriers) and "parallel" (one multi-threaded launch per phase, parallel
builds) share the force and integration functions and sum every particle's contacts in the same
order, so a seeded pour with rebuilds, wall contacts and discharge must give identical states.
"""

import os
import time

import numpy as np
import pytest

from taichi_dem import Interaction, Material, Simulation, neighbors
from taichi_dem.errors import ConfigError, SimulationError
from taichi_dem.runtime import reset
from tests.conftest import outlet_box

BEAD = Material("bead", 2500.0, 1e7, 0.25)
STEEL = Material("steel", 7800.0, 2e7, 0.3)
TWO_CORES = (os.cpu_count() or 1) >= 2


def pour(execution: str, n: int = 500, steps: int = 4000, accumulate: str = "auto"):
    reset()
    rng = np.random.default_rng(11)
    pos, r, walls = outlet_box(rng, n, 10, 0.005)
    sim = Simulation([BEAD, STEEL], [Interaction("bead", "bead", 0.5, 0.4, 0.05),
                                     Interaction("bead", "steel", 0.5, 0.4, 0.05)],
                     walls=walls, capacity=n, execution=execution, precision="f64",
                     accumulate=accumulate)
    sim.add_particles(pos, r, "bead", velocity=rng.normal(0.0, 0.05, (n, 3)) + [0.0, 0.0, -0.3])
    sim.run(steps=steps // 2)
    sim.set_gate("outlet", True)
    sim.run(steps=steps // 2)
    return sim


def boxed_sim(seed: int, n: int = 300, **kw):
    """A fresh runtime, a Simulation of the outlet box, and n particle positions and radii for it."""
    reset()
    rng = np.random.default_rng(seed)
    pos, r, walls = outlet_box(rng, n, 10, 0.005)
    sim = Simulation([BEAD, STEEL], [Interaction("bead", "bead", 0.5, 0.4, 0.05),
                                     Interaction("bead", "steel", 0.5, 0.4, 0.05)], walls=walls, **kw)
    return sim, pos, r


@pytest.fixture(scope="module")
def serial_run():
    sim = pour("serial")
    return sim.state(), sim.discharged(), sim.grid.builds


#: tries of a "threads" run whose probe finds the workers not running at once (a loaded machine)
THREADS_TRIES = 5


def pour_retrying(mode: str):
    """pour(mode); for "threads", retried while the probe finds the workers not running at once. If
    it never does: a failure under CI=true (the bit-identity of "threads" must be checked in CI,
    not skipped unseen), a skip elsewhere."""
    for k in range(THREADS_TRIES if mode == "threads" else 1):
        try:
            return pour(mode)
        except ConfigError as e:
            if mode != "threads":
                raise
            last = e
            time.sleep(0.5 * (k + 1))  # each try is a fresh runtime and a fresh probe
    msg = f"execution='threads' refused {THREADS_TRIES} times: {last}"
    if IN_CI:
        pytest.fail(msg + " (CI=true: not skipped)")
    pytest.skip(msg)


IN_CI = os.environ.get("CI", "").lower() == "true"


# the modes' bit-identity is a claim about several threads; "threads" also needs the cores free (its probe)
@pytest.mark.parametrize("mode", [pytest.param("parallel", marks=pytest.mark.all_threads),
                                  pytest.param("threads", marks=[pytest.mark.exclusive, pytest.mark.skipif(
                                      not TWO_CORES and not IN_CI, reason="threads needs two CPU workers")])])
def test_modes_agree_bit_for_bit(mode, serial_run):
    if mode == "threads":
        assert TWO_CORES, "CI=true: the threads bit-identity test needs two cores, this machine has one"
    s_ref, out_ref, builds = serial_run
    sim = pour_retrying(mode)
    assert sim.execution == mode
    s = sim.state()
    assert builds > 10 and sim.grid.builds == builds  # rebuilds happened, at the same steps
    assert len(out_ref) > 0  # particles left through the outlet
    np.testing.assert_array_equal(sim.discharged()["id"], out_ref["id"])
    for k in ("position", "velocity", "angular_velocity", "active"):
        np.testing.assert_array_equal(s[k], s_ref[k], err_msg=k)


def test_threads_refused_on_one_thread_and_bad_mode_named():
    reset()
    with pytest.raises(ConfigError, match="threads"):
        Simulation([BEAD], [Interaction("bead", "bead", 0.5, 0.4)], capacity=10, execution="threads", threads=1)
    with pytest.raises(ConfigError, match="execution"):
        Simulation([BEAD], [Interaction("bead", "bead", 0.5, 0.4)], capacity=10, execution="fast")
    reset()


def test_parallel_step_that_outruns_the_skin_stops_with_a_message():
    # one particle crosses more than skin/2 in a single step: the parallel kernel's flag must stop the run
    reset()
    sim = Simulation([BEAD], [Interaction("bead", "bead", 0.5, 0.4)], gravity=(0, 0, 0), capacity=2,
                     execution="parallel", skin=1e-4, dt=1e-6)
    sim.add_particles([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0]], 0.001, "bead", velocity=[[0.0, 0.0, 0.0], [200.0, 0, 0]])
    with pytest.raises(SimulationError, match="skin/2"):
        sim.run(steps=5)
    reset()


@pytest.mark.all_threads  # several threads adding to one accumulator
def test_atomic_accumulation_agrees_with_chunks():
    # the GPU's scheme (one accumulator, atomic adds), run on the CPU: the same physics, summed in
    # another order, so equal to rounding (f64, 600 steps of a pour with wall contacts)
    ref = pour("parallel", n=300, steps=600)
    assert ref.accumulate == "chunks"
    b = ref.state()  # before the next pour resets the runtime
    sim = pour("parallel", n=300, steps=600, accumulate="atomic")
    assert sim.atomic and sim.chunks == 1
    a = sim.state()
    assert np.abs(b["velocity"][b["active"]]).max() > 0.05  # moving: forces matter
    np.testing.assert_array_equal(a["active"], b["active"])
    np.testing.assert_allclose(a["position"], b["position"], rtol=0, atol=1e-9)
    with pytest.raises(ConfigError, match="accumulate"):
        Simulation([BEAD], [Interaction("bead", "bead", 0.5, 0.4)], capacity=10, accumulate="mirror")
    reset()


def test_checkpoint_taken_right_after_an_addition_resumes_bit_for_bit(tmp_path):
    # particles added since the last build have no rows yet and the forces are stale: both must
    # survive the checkpoint, and the resumed run must give the straight run's bits (its lists are
    # rebuilt at the load, the straight run's at the next step: the chunks must not depend on it)
    def fresh():
        return boxed_sim(5, capacity=400, precision="f64")

    sim, pos, r = fresh()
    sim.add_particles(pos[:250], r[:250], "bead")
    sim.run(steps=700)
    sim.add_particles(pos[250:] + [0.0, 0.0, 0.002], r[250:], "bead")  # no build yet
    path = tmp_path / "ck.npz"
    sim.save_checkpoint(path)
    sim.run(steps=700)
    ref = sim.state()
    sim2, _, _ = fresh()
    sim2.load_checkpoint(path)
    sim2.run(steps=700)
    s = sim2.state()
    assert ref["active"].sum() == 300
    for k in ("position", "velocity", "angular_velocity"):
        np.testing.assert_array_equal(s[k], ref[k], err_msg=k)
    reset()


def test_checkpoint_with_more_pairs_than_a_fresh_pool_loads(tmp_path, monkeypatch):
    # the loading run's first pool is replaced (destroyed) before any kernel has run: Taichi checks
    # the shapes of new vector fields at the next compile, which once read the freed pool (an
    # error or a segfault)
    def fresh():
        return boxed_sim(3, capacity=300, max_neighbors=1)

    sim, pos, r = fresh()
    sim.add_particles(pos, r, "bead")
    sim.run(steps=600)
    path = tmp_path / "ck.npz"
    sim.save_checkpoint(path)
    sim.run(steps=50)
    ref = sim.state()
    sim2, _, _ = fresh()
    caps = []  # the pools the load makes
    make_pool = neighbors.Pool.__init__

    def record(self, n, cap, fp):
        caps.append(int(cap))
        make_pool(self, n, cap, fp)

    monkeypatch.setattr(neighbors.Pool, "__init__", record)
    sim2.load_checkpoint(path)
    monkeypatch.undo()
    assert len(caps) == 2 and caps[1] > caps[0]  # the case: the first pool replaced at once
    sim2.run(steps=50)
    np.testing.assert_array_equal(sim2.state()["position"], ref["position"])
    reset()


@pytest.mark.parametrize("together", [True, False])
def test_auto_picks_serial_then_threads_then_parallel(together, monkeypatch):
    # the probe's answer is forced both ways (and the core count fixed), so the expectation does not
    # come from the code under test
    from taichi_dem import runtime
    from taichi_dem.simulation import SERIAL_CAPACITY

    asked = []

    def probe(n, *args, **kw):
        asked.append(n)
        return together

    monkeypatch.setattr(runtime, "workers_run_together", probe)
    monkeypatch.setattr(runtime, "usable_cores", lambda: 2)

    def make(capacity, threads, **kw):
        reset()
        return Simulation([BEAD], [Interaction("bead", "bead", 0.5, 0.4)], capacity=capacity, threads=threads, **kw)

    assert make(SERIAL_CAPACITY, 2).execution == "serial"
    assert make(SERIAL_CAPACITY + 1, 1).execution == "serial"
    assert not asked  # serial needs no probe
    assert make(SERIAL_CAPACITY + 1, 2).execution == ("threads" if together else "parallel")
    assert asked == [2]
    assert make(SERIAL_CAPACITY + 1, 2, accumulate="atomic").execution == "parallel"
    # more threads than usable cores: spinning workers would share one, so no "threads"
    assert make(SERIAL_CAPACITY + 1, 3).execution == "parallel"
    reset()
