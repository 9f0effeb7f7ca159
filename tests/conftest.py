"""Shared test fixtures.

Every test starts with a fresh Taichi runtime: kernels compiled by earlier tests are then
loaded from Taichi's offline cache instead of being compiled again for each new Simulation.

The suite runs in pytest-xdist workers, one per core (``-n auto`` in pyproject.toml; ``-p no:xdist`` or
``-n 0`` runs it in one process). Much of a test's time is Taichi's single-threaded kernel front end,
so the workers, one CPU thread each, share the cores better than one process with a thread per core.
A test marked ``all_threads`` runs on as many CPU threads as the machine has cores (a claim about several
threads: the force sums of two threads, their bit-identity), beside the other workers' tests. A test
marked ``exclusive`` needs the cores free as well (the spin-barrier probe of ``execution="threads"``
refuses to run when its workers cannot run at once): it takes a lock that every other test shares, so it
waits for the tests running in the other workers and they wait for it, and it gets every core.
"""

import contextlib
import fcntl
import os
import tempfile

import numpy as np
import pytest

WORKER = os.environ.get("PYTEST_XDIST_WORKER")
_WORKERS = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))


def pytest_configure(config):
    config.addinivalue_line("markers", "exclusive: runs with no other test at the same time, on every core")
    config.addinivalue_line("markers", "all_threads: runs on a CPU thread per core, beside the other tests")
    if WORKER is not None:
        from taichi_dem import runtime

        runtime.set_cpu_threads(max(1, runtime.usable_cores() // _WORKERS))


#: test files that take minutes, in the order they are handed to the workers (the longest first, so that
#: no worker is left with one at the end while the others are idle); the other files follow in their order
LONG_FILES = ("test_blind_diagnosis.py", "test_exchanger.py", "test_cli.py", "test_executors.py")


def pytest_collection_modifyitems(config, items):
    rank = {name: k for k, name in enumerate(LONG_FILES)}
    items.sort(key=lambda it: rank.get(it.path.name, len(LONG_FILES)))  # stable: the rest keep their order


@contextlib.contextmanager
def _machine_lock(exclusive: bool):
    """Locks shared by the workers of one pytest run: a test holds the machine lock shared, an ``exclusive`` one
    holds it alone. Every test passes a turnstile first, which an exclusive test holds while it waits,
    so that the other workers' next tests cannot keep it waiting for ever."""
    if WORKER is None:
        yield
        return
    base = os.path.join(tempfile.gettempdir(), f"tdem-pytest-{os.environ.get('PYTEST_XDIST_TESTRUNUID', 'x')}")
    with open(base + ".turnstile", "a") as gate, open(base + ".lock", "a") as machine:
        fcntl.flock(gate, fcntl.LOCK_EX)
        try:
            fcntl.flock(machine, fcntl.LOCK_EX if exclusive else fcntl.LOCK_SH)
        finally:
            if not exclusive:
                fcntl.flock(gate, fcntl.LOCK_UN)
        try:
            yield
        finally:
            fcntl.flock(machine, fcntl.LOCK_UN)
            if exclusive:
                fcntl.flock(gate, fcntl.LOCK_UN)


@pytest.hookimpl(wrapper=True)
def pytest_runtest_protocol(item, nextitem):
    exclusive = item.get_closest_marker("exclusive") is not None
    threads = exclusive or item.get_closest_marker("all_threads") is not None
    with _machine_lock(exclusive):
        if not (threads and WORKER is not None):
            return (yield)
        from taichi_dem import runtime

        runtime.set_cpu_threads(None)  # every core, as in a one-process run
        try:
            return (yield)
        finally:
            runtime.set_cpu_threads(max(1, runtime.usable_cores() // _WORKERS))


@pytest.fixture(autouse=True, scope="session")
def private_run_store(tmp_path_factory):
    """The default run store (the user's cache) points into the session's temporary folder: tests neither
    read results stored by earlier sessions nor leave any behind."""
    mp = pytest.MonkeyPatch()
    mp.setenv("XDG_CACHE_HOME", str(tmp_path_factory.mktemp("cache")))
    yield
    mp.undo()


@pytest.fixture(autouse=True)
def fresh_taichi():
    from taichi_dem import runtime

    runtime.reset()
    yield


def record(sim, steps, probe):
    """Run ``steps`` steps one at a time and return ``np.array([probe(sim) for each step])``."""
    out = []
    sim.run(steps=steps, callback=lambda s: out.append(probe(s)), callback_interval=1)
    return np.array(out)


def outlet_box(rng, n, side, slot_half):
    """Beads of radius 0.8–1.2 mm on a jittered lattice of ``side`` × ``side`` columns, 2 mm above the
    floor of a box with four steel side walls and a closed square slot outlet of half-width
    ``slot_half`` [m] in its floor: (positions, radii, walls). Draws radii, then jitter, from rng."""
    from taichi_dem import Plane, Slot

    r = rng.uniform(0.0008, 0.0012, n)
    g = np.stack(np.meshgrid(np.arange(side), np.arange(side), np.arange(n // side**2 + 1), indexing="ij"),
                 -1).reshape(-1, 3)[:n]
    pos = (g + 0.5) * 0.0026 + rng.normal(0.0, 1e-4, (n, 3)) + [0.0, 0.0, 0.002]
    L = side * 0.0026
    walls = [Slot((L / 2, L / 2, 0.0), (0, 0, 1), (1, 0, 0), slot_half, slot_half, "steel", name="outlet"),
             Plane((0, 0, 0), (1, 0, 0), "steel"), Plane((L, 0, 0), (-1, 0, 0), "steel"),
             Plane((0, 0, 0), (0, 1, 0), "steel"), Plane((0, L, 0), (0, -1, 0), "steel")]
    return pos, r, walls
