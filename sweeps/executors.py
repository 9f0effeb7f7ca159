"""Executors: one way to run a list of independent jobs, on three backends.

* :class:`Serial`: one after the other in this process.
* :class:`Pool`: a local pool of ``jobs`` worker processes (spawned, so each has its own Taichi runtime), each
  on its share of the cores (Taichi ``cpu_max_num_threads`` = usable cores // jobs).
* :class:`Dask`: an existing ``distributed`` cluster at ``address``, one job per task. A worker runs one tdem
  job at a time (Taichi has one runtime per process) on as many CPU threads as the worker has (``--nthreads``).

Every backend keeps its processes across jobs: the serial one is this process, the pool's workers live as
long as the :class:`Pool` (across its :meth:`~Executor.run` calls, until :meth:`Pool.close` or a worker dies),
and Dask's workers are the cluster's. Taichi compiles a kernel once per process and per shape of arrays
(:mod:`taichi_dem.engine`), so the jobs that a worker runs after its first one of a shape skip that compilation,
unless they tear the Taichi runtime down themselves.

A job is a module-level function and its keyword arguments (:class:`Job`). Whatever happens to it comes back
as an :class:`Outcome`, in job order, and is handed to ``on_done`` the moment it finishes, so a caller can keep
each result before the next one arrives:

* the function returned: ``ok``;
* it raised: not ok, ``error`` holds the exception (not retried: the same inputs fail the same way);
* its worker process died (killed, out of memory, a crash in native code): it is run again on a fresh worker,
  at most ``retries`` times; after that ``lost``. The pool starts a new pool when one breaks; Dask reschedules
  the tasks of a lost worker itself (``distributed.scheduler.allowed-failures``) and ``retries`` covers the rest.

A job must not depend on which backend runs it: the exchanger jobs of :mod:`sweeps.design` fix the chunk count of
the force sums in their configs (``run.chunks``), so one thread or two give the same bits.
"""

from __future__ import annotations

import os
import threading
import time
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

DEFAULT_RETRIES = 2


@dataclass(frozen=True)
class Job:
    """``fn(**kwargs)`` under a name (the sweep case); ``fn`` must be importable by name in a worker.

    ``code``: the :func:`sweeps.store.code_version` the job's key was made with; a worker running other code
    refuses the job (its result would be stored under a key that does not describe it)."""

    name: str
    fn: Callable[..., Any]
    kwargs: dict = field(default_factory=dict)
    code: dict | None = None


@dataclass
class Outcome:
    """What became of a job. ``value`` is the function's return value when ``ok``."""

    name: str
    ok: bool
    value: Any = None
    error: str = ""
    lost: bool = False
    attempts: int = 1
    wall_s: float = 0.0
    worker: str = ""
    code: dict | None = None

    @property
    def status(self) -> str:
        return "done" if self.ok else ("lost" if self.lost else "error")


def usable_cores() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


_one_at_a_time = threading.Lock()  # one Taichi runtime per process: jobs of one process never overlap


def call(job: Job, threads: int | None = None) -> Outcome:
    """Run one job here: set this process's CPU threads, catch what it raises (KeyboardInterrupt excepted)."""
    from sweeps.store import code_version
    from taichi_dem import runtime

    with _one_at_a_time:
        if threads is not None:
            runtime.set_cpu_threads(threads)
        t0 = time.perf_counter()
        where = f"{os.uname().nodename}:{os.getpid()}"
        if job.code is not None and job.code != code_version():
            return Outcome(job.name, False, error=f"the worker {where} runs other code ({code_version()}) than the "
                           f"job was made for ({job.code})", worker=where, code=code_version())
        try:
            value = job.fn(**job.kwargs)
        except Exception as e:  # noqa: BLE001  (a failed run is a result)
            tb = traceback.extract_tb(e.__traceback__)
            at = f" (at {tb[-1].filename}:{tb[-1].lineno})" if tb else ""
            return Outcome(job.name, False, error=f"{type(e).__name__}: {e}{at}", wall_s=time.perf_counter() - t0,
                           worker=where, code=code_version())
        return Outcome(job.name, True, value, wall_s=time.perf_counter() - t0, worker=where, code=code_version())


OnDone = Callable[[int, Outcome], None]


class Executor:
    """Runs jobs; :meth:`run` returns their outcomes in job order and calls ``on_done(index, outcome)`` as
    each finishes (in the caller's thread)."""

    name = "executor"
    workers = 1

    def run(self, jobs: Sequence[Job], on_done: OnDone | None = None) -> list[Outcome]:
        raise NotImplementedError

    def describe(self) -> str:
        return self.name


class Serial(Executor):
    """One job after another in this process, on all its cores."""

    name = "serial"

    def run(self, jobs, on_done=None):
        out = []
        for i, job in enumerate(jobs):
            o = call(job)
            out.append(o)
            if on_done:
                on_done(i, o)
        return out


def _init_worker(threads: int) -> None:
    from taichi_dem import runtime

    runtime.set_cpu_threads(threads)


class Pool(Executor):
    """A local pool of ``jobs`` spawned worker processes, each on ``threads`` CPU threads.

    The workers are started at the first :meth:`run` and serve every job of every later one (no worker is
    retired after a number of tasks), until :meth:`close` (or the end of a ``with`` block, or of the process);
    a pool that breaks (a worker died) is replaced by a new one.

    Parameters
    ----------
    jobs : int
        Worker processes (>= 1).
    threads : int or None
        CPU threads per worker (None: usable cores // jobs, at least 1).
    retries : int
        Times a job whose worker died is run again.
    """

    name = "pool"

    def __init__(self, jobs: int, threads: int | None = None, retries: int = DEFAULT_RETRIES):
        if jobs < 1:
            raise ValueError(f"--jobs must be >= 1, got {jobs}")
        self.workers = int(jobs)
        self.threads = int(threads) if threads else max(1, usable_cores() // self.workers)
        self.retries = int(retries)
        self._ex = None  # the long-lived pool of self.workers processes

    def describe(self) -> str:
        return f"pool of {self.workers} processes × {self.threads} threads"

    def _new_pool(self, workers: int):
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        return ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"),
                                   initializer=_init_worker, initargs=(self.threads,))

    def close(self) -> None:
        """Stop the worker processes (a later :meth:`run` starts new ones)."""
        if self._ex is not None:
            self._ex.shutdown(wait=True, cancel_futures=True)
            self._ex = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def _round(self, jobs, idx, results, attempts, on_done, alone: bool = False) -> list[int]:
        """Run ``jobs[idx]`` on the long-lived pool (``alone``: on a pool of one worker of their own); the
        indices whose pool broke under them."""
        from concurrent.futures import as_completed
        from concurrent.futures.process import BrokenProcessPool

        broken: list[int] = []
        if alone:
            ex = self._new_pool(1)
        else:
            if self._ex is None:
                self._ex = self._new_pool(self.workers)
            ex = self._ex
        try:
            futs = {ex.submit(call, jobs[i], self.threads): i for i in idx}
            for f in as_completed(futs):
                i = futs[f]
                try:
                    o = f.result()
                except BrokenProcessPool:
                    broken.append(i)
                    continue
                o.attempts = attempts[i]
                results[i] = o
                if on_done:
                    on_done(i, o)
        except BaseException:
            if not alone:
                self.close()  # e.g. KeyboardInterrupt: the jobs still queued are cancelled
            raise
        finally:
            if alone:
                ex.shutdown(wait=True, cancel_futures=True)
        if broken and not alone:
            self.close()  # a broken pool takes no more jobs: the next round starts a new one
        return sorted(broken)

    def run(self, jobs, on_done=None):
        results: list[Outcome | None] = [None] * len(jobs)
        attempts = dict.fromkeys(range(len(jobs)), 1)
        broken = self._round(jobs, list(range(len(jobs))), results, attempts, on_done) if jobs else []
        # a dead worker takes every job of its pool down with it, and which job killed it is not known: each
        # is run again alone, so that only a job's own deaths count against its retries
        for i in broken:
            while True:
                if attempts[i] > self.retries:
                    results[i] = Outcome(jobs[i].name, False, error="lost: its worker process died "
                                         f"{attempts[i]} times", lost=True, attempts=attempts[i])
                    if on_done:
                        on_done(i, results[i])
                    break
                attempts[i] += 1
                if not self._round(jobs, [i], results, attempts, on_done, alone=True):
                    break
        return results


class Dask(Executor):
    """Jobs as tasks on a running ``distributed`` cluster (``address``: ``tcp://host:8786``, or a Client).

    Each task runs :func:`call` on a worker, on the worker's ``nthreads`` CPU threads; the cluster must have
    tdem (this code version) installed. ``retries``: reruns of a task whose worker was lost.
    """

    name = "dask"

    def __init__(self, address, retries: int = DEFAULT_RETRIES, timeout_s: float = 10.0):
        self.address = address
        self.retries = int(retries)
        self.timeout_s = timeout_s

    def describe(self) -> str:
        return f"dask cluster {self.address if isinstance(self.address, str) else 'client'}"

    def _client(self):
        from distributed import Client

        if not isinstance(self.address, str):
            return self.address, False
        try:
            return Client(self.address, timeout=self.timeout_s), True
        except (OSError, TimeoutError) as e:
            raise ValueError(f"--scheduler: no Dask scheduler reachable at {self.address!r} ({e})") from None

    def run(self, jobs, on_done=None):
        from distributed import as_completed

        client, own = self._client()
        try:
            self.workers = max(1, len(client.scheduler_info().get("workers", {})))
            futs = [client.submit(_dask_call, job, key=f"tdem-{i}-{job.name}-{os.getpid()}-{time.time_ns()}",
                                  retries=self.retries, pure=False) for i, job in enumerate(jobs)]
            index = {f.key: i for i, f in enumerate(futs)}
            results: list[Outcome | None] = [None] * len(jobs)
            for f in as_completed(futs):
                i = index[f.key]
                try:
                    o = f.result()
                except Exception as e:  # noqa: BLE001  (KilledWorker: lost more often than allowed; a comm error)
                    o = Outcome(jobs[i].name, False, error=f"lost: {type(e).__name__}: {e}", lost=True)
                results[i] = o
                if on_done:
                    on_done(i, o)
                f.release()
            return results
        finally:
            if own:
                client.close()


def _dask_call(job: Job) -> Outcome:
    from distributed import get_worker

    try:
        threads = int(get_worker().state.nthreads)
    except (ValueError, AttributeError):
        threads = None
    return call(job, threads)


def default_jobs(runs: int | None = None, arch: str | None = None) -> int:
    """Worker processes when ``--jobs`` is not given: one per CPU thread this process may use
    (:func:`taichi_dem.runtime.cpu_threads`: its cores, or its share of them in a pool), at most one per run.

    A sweep's cases run single-threaded (:func:`sweeps.design.resolve`), and so do the runs of a ``small``
    diagnosis: one after the other they would leave every core but one idle, side by side they give the same
    bits. The runs of a ``full`` one take the cores they are given (``execution = "auto"``): side by side each
    gets its share, where one after the other each had all of them (the same physics, summed in another order).
    One on a GPU (``arch`` other than ``cpu``): the runs would share one device.
    """
    from taichi_dem import runtime

    if arch not in (None, "cpu"):
        return 1
    n = runtime.cpu_threads()
    return max(1, min(n, runs) if runs is not None else n)


def make_executor(jobs: int | None = None, scheduler: str | None = None, retries: int = DEFAULT_RETRIES,
                  runs: int | None = None, arch: str | None = None) -> Executor:
    """The executor of the ``--jobs`` / ``--scheduler`` options (``--scheduler`` wins); ``jobs`` None: as many
    as :func:`default_jobs` gives for ``runs`` runs on ``arch``."""
    if scheduler:
        return Dask(scheduler, retries=retries)
    if jobs is None:
        jobs = default_jobs(runs, arch)
    if jobs < 1:
        raise ValueError(f"--jobs must be >= 1, got {jobs}")
    return Pool(jobs, retries=retries) if jobs > 1 else Serial()


def run_jobs(jobs: Sequence[Job], executor: Executor | None = None, on_done: OnDone | None = None,
             progress: bool = False, title: str = "runs", line: Callable[[int, Outcome], str] | None = None,
             log=None) -> list[Outcome]:
    """Run ``jobs`` on ``executor`` (default serial) with one rich progress display over all of them.

    ``line(i, outcome)`` is the text printed as each finishes (default: name, status, wall time); ``log`` prints
    it when there is no display.
    """
    executor = executor or Serial()
    line = line or (lambda i, o: f"{o.name}: {o.status}, {o.wall_s:.1f} s" + (f" ({o.error})" if o.error else ""))
    if not progress:
        def done(i, o):
            if on_done:
                on_done(i, o)
            if log:
                log(line(i, o))

        return executor.run(jobs, done)
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    with Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                  TextColumn("{task.fields[failed]} failed"), TimeElapsedColumn()) as bar:
        task = bar.add_task(f"{title} ({executor.describe()})", total=len(jobs), failed=0)
        failed = 0

        def done(i, o):
            nonlocal failed
            if on_done:
                on_done(i, o)
            failed += not o.ok
            bar.console.print(line(i, o))
            bar.update(task, advance=1, failed=failed)

        return executor.run(jobs, done)
