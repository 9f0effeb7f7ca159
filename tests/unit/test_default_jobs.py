"""How many worker processes a sweep or a diagnosis runs side by side when ``--jobs`` is not given
(:func:`sweeps.executors.default_jobs`), and that the commands hand that executor on. No simulation runs here:
the thread budget is replaced, and the commands stop at the call that would run the cases."""

import pytest
from typer.testing import CliRunner

from sweeps import executors
from sweeps.cli import app
from sweeps.executors import Pool, Serial, default_jobs, make_executor
from taichi_dem import runtime

runner = CliRunner()


def test_cpu_threads_is_the_budget_set_else_the_usable_cores():
    before = runtime.cpu_threads()
    try:
        runtime.set_cpu_threads(3)
        assert runtime.cpu_threads() == 3
        runtime.set_cpu_threads(None)
        assert runtime.cpu_threads() == runtime.usable_cores()
    finally:
        runtime.set_cpu_threads(before)


@pytest.fixture
def budget(monkeypatch):
    """Set the CPU threads this process may use, as a pool worker's share or a machine's cores would."""

    def set_budget(n):
        monkeypatch.setattr(runtime, "cpu_threads", lambda: n)

    return set_budget


@pytest.mark.parametrize("threads, runs, arch, expected", [
    (2, 8, "cpu", 2),  # one per core
    (4, 3, "cpu", 3),  # no more than there are runs
    (2, 1, "cpu", 1),  # one run: here, one after the other
    (1, 8, "cpu", 1),  # a pool worker's share of one core
    (6, None, None, 6),  # runs not known beforehand (a diagnosis' design)
    (8, 8, "cuda", 1),  # one device
])
def test_default_jobs(budget, threads, runs, arch, expected):
    budget(threads)
    assert default_jobs(runs, arch) == expected


def test_make_executor_without_jobs(budget):
    budget(2)
    ex = make_executor(None, runs=5)
    assert isinstance(ex, Pool) and ex.workers == 2 and ex.threads == max(1, executors.usable_cores() // 2)
    assert isinstance(make_executor(None, runs=1), Serial)
    assert isinstance(make_executor(1, runs=5), Serial)  # --jobs 1 as asked
    assert isinstance(make_executor(3, runs=1), Pool)  # --jobs N as asked
    budget(1)
    assert isinstance(make_executor(None, runs=5), Serial)


class _Stop(Exception):
    pass


@pytest.fixture
def sweep_executor(monkeypatch):
    """The executor a sweep command hands to ``run_cases``, recorded; the sweep stops there."""
    import sweeps.design

    got = []

    def fake(cases, out, executor=None, **kw):
        got.append((len(cases), executor))
        raise _Stop

    monkeypatch.setattr(sweeps.design, "run_cases", fake)
    return got


@pytest.mark.parametrize("threads, extra, workers", [
    (2, [], 2), (1, [], 1), (2, ["--jobs", "1"], 1), (2, ["--widths", "12"], 1), (2, ["--arch", "cuda"], 1),
])
def test_sweep_runs_one_case_per_core_by_default(budget, sweep_executor, tmp_path, threads, extra, workers):
    budget(threads)
    args = ["sweep", "outlet", "-g", "mini", "--no-store", "--out", str(tmp_path / "o")]
    res = runner.invoke(app, args + (extra if "--widths" in extra else ["--widths", "9,12,16"] + extra))
    assert isinstance(res.exception, _Stop), res.output
    ((cases, ex),) = sweep_executor
    assert ex.workers == workers and isinstance(ex, Pool if workers > 1 else Serial)


def test_diagnose_runs_its_design_side_by_side_by_default(budget, monkeypatch, tmp_path):
    import sweeps.studies.commands as commands

    got = []

    def fake(*a, executor=None, **kw):
        got.append(executor)
        raise _Stop

    monkeypatch.setattr(commands, "cmd_diagnose", fake)
    budget(2)
    for extra in ([], ["--jobs", "1"]):
        res = runner.invoke(app, ["diagnose", "seed_experiment", "--no-store", "--out", str(tmp_path / "o"), *extra])
        assert isinstance(res.exception, _Stop), res.output
    pool, serial = got
    assert isinstance(pool, Pool) and pool.workers == 2
    assert serial is None  # one after the other in this process, as before
