"""How the steps of :mod:`taichi_dem.step` are launched on the machine: the execution modes.

* ``serial``: many whole steps per single-threaded launch (launch overhead would dominate small
  systems), the neighbour build's loops serialised too.
* ``threads``: many steps per launch on persistent CPU workers; each takes its chunks of particles
  and the workers meet at a spin barrier between the phases (no thread-pool wake-up per phase).
* ``parallel``: one launch per step, each phase one multi-threaded loop (the GPU's way).

Every mode sums each particle's forces in the same order for one chunk count, so they give the
same particle states bit for bit. The chunks (ranges of particles of equal work, one per thread)
are split here, only when the host has added, removed or renumbered particles.
"""

import numpy as np
import taichi as ti

from taichi_dem import runtime
from taichi_dem.errors import ConfigError
from taichi_dem.step import ONE_LAUNCH, THREAD_STRIDE, WORKERS

EXECUTIONS = ("auto", "serial", "threads", "parallel")
ACCUMULATIONS = ("auto", "chunks", "atomic")
#: capacity up to which execution="auto" runs single-threaded multi-step launches (docs/performance.md)
SERIAL_CAPACITY = 1000
#: spins of a barrier before the run is declared stuck (seconds at ~20 ns per spin)
BARRIER_SPINS = 1 << 30


def _on_cpu() -> bool:
    return runtime.actual_arch() in ("x64", "arm64")


def choose_execution(execution: str, accumulate: str, capacity: int, threads: int,
                     chunks: int | None = None) -> tuple[str, str]:
    """The (execution, accumulate) modes to run with, ``"auto"`` resolved; refuses what cannot run.

    ``auto`` execution: serial on the CPU up to ``SERIAL_CAPACITY`` particles of capacity or with one
    thread; else ``threads`` on the CPU when there are at least as many usable cores as threads,
    ``accumulate`` is not "atomic" and a probe sees the workers run at once (the probe pins the
    workers one per core: :func:`taichi_dem.runtime.workers_run_together`) and a fixed ``chunks`` is a
    multiple of the threads (each worker takes whole chunks); else ``parallel``.
    ``auto`` accumulation: one accumulator per chunk on the CPU, atomic adds on a GPU.
    """
    if execution not in EXECUTIONS:
        raise ConfigError(f"execution must be 'auto', 'serial', 'threads' or 'parallel', got {execution!r}")
    if execution == "auto":
        if _on_cpu() and (capacity <= SERIAL_CAPACITY or threads < 2):
            execution = "serial"
        elif (_on_cpu() and accumulate != "atomic" and threads <= runtime.usable_cores()
              and (chunks is None or chunks % threads == 0) and runtime.workers_run_together(threads)):
            execution = "threads"
        else:
            execution = "parallel"
    elif execution == "threads":
        if not _on_cpu():
            raise ConfigError(f"execution='threads' is for the CPU backend, not {runtime.actual_arch()}")
        if not 2 <= threads <= runtime.usable_cores():
            raise ConfigError(f"execution='threads' needs 2 <= threads <= {runtime.usable_cores()} usable cores "
                              f"(spinning workers must not share a core), got threads={threads}")
        if chunks is not None and chunks % threads:
            raise ConfigError(f"execution='threads' needs chunks a multiple of the threads ({threads}), "
                              f"got chunks={chunks}")
        if not runtime.workers_run_together(threads):
            raise ConfigError(f"execution='threads': the {threads} CPU workers did not run at the same time "
                              f"(probe); use 'serial' or 'parallel'")
    if accumulate not in ACCUMULATIONS:
        raise ConfigError(f"accumulate must be 'auto', 'chunks' or 'atomic', got {accumulate!r}")
    if accumulate == "auto":
        accumulate = "chunks" if _on_cpu() else "atomic"
    if accumulate == "atomic" and execution == "threads":
        raise ConfigError("accumulate='atomic' is for execution='parallel' or 'serial', not 'threads'")
    return execution, accumulate


@ti.data_oriented
class Barrier:
    """A spin barrier for the workers of one launch, and the exchange of their displacement maxima.

    The arrival counter and the stuck flag are an allocation of their own: a spinning worker polls
    their cache line, which must not hold data the others write (or it would keep stealing it).
    """

    def __init__(self, workers: int, fp):
        builder = ti.FieldsBuilder()
        self.arrivals = ti.field(ti.i32)
        self.stuck = ti.field(ti.i32)
        builder.place(self.arrivals, self.stuck)
        self._tree = builder.finalize()
        self.worker_d_now = ti.field(fp, shape=max(1, workers))
        self.worker_d_next = ti.field(fp, shape=max(1, workers))

    @ti.func
    def wait(self, target):
        """Spin until ``target`` arrivals at the counter (all workers at this barrier), or abort."""
        ti.atomic_add(self.arrivals[None], 1)
        spins = 0
        # atomic reads: a plain load of the counter could be hoisted out of the loop
        while ti.atomic_add(self.arrivals[None], 0) < target and ti.atomic_add(self.stuck[None], 0) == 0:
            spins += 1
            if spins > BARRIER_SPINS:
                self.stuck[None] = 1  # a worker never came: every worker leaves

    @ti.func
    def meet(self, arrivals, workers: ti.template()):
        """Barrier between the phases of a step for ``workers`` > 1 (none for one); the new count."""
        count = arrivals
        if ti.static(workers > 1):
            count += workers
            self.wait(count)
        return count

    @ti.func
    def all_max(self, d_now, d_next, worker, workers: ti.template(), arrivals):
        """The maxima of every worker's displacements (identical in all workers), and the new count."""
        count = arrivals
        now_max = d_now
        next_max = d_next
        if ti.static(workers > 1):
            self.worker_d_now[worker] = d_now
            self.worker_d_next[worker] = d_next
            count = self.meet(count, workers)
            # every worker reads all maxima before any can write the next step's (after the next barrier)
            for k in range(workers):
                now_max = ti.max(now_max, self.worker_d_now[k])
                next_max = ti.max(next_max, self.worker_d_next[k])
        return now_max, next_max, count


#: what a launch returns, one vector read back instead of a field read per flag (each a launch of its own
#: from Python): (steps done, lists due for a rebuild, a particle moved past skin/2, the workers stuck)
OUTCOME = ("steps", "rebuild_due", "moved_too_far", "stuck")


@ti.data_oriented
class Schedule:
    """The launches of one execution mode, and the chunks they split the particles into.

    Parameters
    ----------
    step : Step
    execution : {"serial", "threads", "parallel"}
    threads : int
        Workers of ``threads`` (1 otherwise).
    """

    def __init__(self, step, execution: str, threads: int, fp):
        self.step = step
        self.particles = step.particles
        self.execution = execution
        self.workers = threads if execution == "threads" else 1
        self.barrier = Barrier(self.workers, fp)
        self.steps_done = ti.field(ti.i32, shape=())
        self.split = step.split
        self.split_host = np.zeros(step.chunks + 1, np.int32)  # the chunks as the device holds them
        self.split_stale = True

    def reset(self) -> None:
        """No chunks split yet, as when new."""
        self.split_host = np.zeros(self.step.chunks + 1, np.int32)
        self.split.from_numpy(self.split_host)
        self.split_stale = True
        self.steps_done[None] = 0

    # ------------------------------------------------------------------ kernels
    @ti.kernel
    def launch_parallel(self, n: ti.i32, pool: ti.template(), dt: float, t_end: ti.f64, trigger: float,
                        half_skin: float, forces_only: ti.i32) -> ti.types.vector(4, ti.i32):
        # one step, each phase a parallel loop (three launches inside one kernel call); t_end: the
        # clock at the end of the step, stamped on discharged particles. Returns OUTCOME.
        self.step.rebuild_due[None] = 0
        self.step.moved_too_far[None] = 0
        self.step.phases(n, pool, dt, t_end, trigger, half_skin, forces_only, ONE_LAUNCH, 0, 1, self.barrier, 0)
        return ti.Vector([1, self.step.rebuild_due[None], self.step.moved_too_far[None], 0])

    @ti.kernel
    def launch_serial(self, n: ti.i32, pool: ti.template(), dt: float, t_start: ti.f64, nsteps: ti.i32,
                      trigger: float, half_skin: float, forces_only: ti.i32) -> ti.types.vector(4, ti.i32):
        # many whole steps in one single-threaded launch, until one is due to rebuild its lists;
        # forces_only=1: one force evaluation of the current state. Returns OUTCOME.
        s = 0
        go = True
        while go and (s < nsteps or forces_only == 1):
            t_now = t_start + ti.cast(s + 1, ti.f64) * dt
            due, far, _ = self.step.phases(n, pool, dt, t_now, trigger, half_skin, forces_only, WORKERS, 0, 1,
                                           self.barrier, 0)
            self.step.rebuild_due[None] = due
            self.step.moved_too_far[None] = far
            s += 1
            if due == 1 or forces_only == 1:
                go = False
        return ti.Vector([s, self.step.rebuild_due[None], self.step.moved_too_far[None], 0])

    @ti.kernel
    def launch_threads(self, n: ti.i32, pool: ti.template(), dt: float, t_start: ti.f64, nsteps: ti.i32,
                       trigger: float, half_skin: float, workers: ti.template()) -> ti.types.vector(4, ti.i32):
        # many whole steps in one launch on persistent workers (iterations THREAD_STRIDE apart of one
        # parallel loop), until one is due to rebuild its lists: every worker decides from the same
        # maxima. Returns OUTCOME; its last entry says whether the workers stopped meeting.
        self.barrier.arrivals[None] = 0
        self.barrier.stuck[None] = 0
        self.steps_done[None] = 0
        for tt in range(workers * THREAD_STRIDE):
            if tt % THREAD_STRIDE == 0:
                w = tt // THREAD_STRIDE
                arrivals = 0
                s = 0
                go = True
                due = 0
                far = 0
                while go and s < nsteps:
                    t_now = t_start + ti.cast(s + 1, ti.f64) * dt
                    due, far, arrivals = self.step.phases(n, pool, dt, t_now, trigger, half_skin, 0, WORKERS, w,
                                                          workers, self.barrier, arrivals)
                    s += 1
                    if due == 1 or self.barrier.stuck[None] != 0:
                        go = False
                if w == 0:
                    self.step.rebuild_due[None] = due
                    self.step.moved_too_far[None] = far
                    self.steps_done[None] = s
        return ti.Vector([self.steps_done[None], self.step.rebuild_due[None], self.step.moved_too_far[None],
                          self.barrier.stuck[None]])

    @ti.kernel
    def _row_work(self, n: ti.i32, pool: ti.template(), work: ti.template()):
        # a live particle's share of a step: its pool entries + 1
        for i in range(n):
            w = 0
            if self.particles.active[i] == 1:
                w = pool.start[i + 1] - pool.start[i] + 1
            work[i] = w

    # ------------------------------------------------------------------ host side
    def advance(self, pool, dt: float, time: float, nsteps: int, trigger: float, half_skin: float) -> tuple:
        """Up to ``nsteps`` steps from ``time`` without a rebuild: (steps done, rebuild due, moved too far)."""
        n = self.particles.high
        if self.execution == "serial":
            out = self.launch_serial(n, pool, dt, time, nsteps, trigger, half_skin, 0)
        elif self.execution == "threads":
            out = self.launch_threads(n, pool, dt, time, nsteps, trigger, half_skin, self.workers)
        else:
            out = self.launch_parallel(n, pool, dt, time + dt, trigger, half_skin, 0)
        o = dict(zip(OUTCOME, (int(v) for v in out), strict=True))
        if o["stuck"] != 0:
            return -1, False, False
        return o["steps"], bool(o["rebuild_due"]), bool(o["moved_too_far"])

    def evaluate_forces(self, pool, dt: float, time: float) -> None:
        """Forces of the current state with zero history increment (before the first step)."""
        n = self.particles.high
        if self.execution == "serial":
            self.launch_serial(n, pool, dt, time, 0, 1.0, 1.0, 1)
        else:
            self.launch_parallel(n, pool, dt, time, 1.0, 1.0, 1)

    def split_chunks(self, grid) -> None:
        """Split the slots 0 .. high into chunks of equal work (live particles and their pool entries),
        from lists built now (the caller's duty).

        The split is made only when the host added, removed or renumbered particles (a discharge
        through an outlet keeps it), each of which also asks for a build: the split comes from lists
        built at that step, in any run, so the summation order, and so the bits, do not depend on when
        the lists were last rebuilt (a resumed run rebuilds at once, the straight run later).
        Checkpoints keep the split for the same reason.
        """
        high = self.particles.high
        chunks = self.step.chunks
        self._row_work(high, grid.pool, grid.row_len)
        cum = np.cumsum(grid.row_len.to_numpy()[:high], dtype=np.int64)
        total = int(cum[-1]) if high else 0
        goals = (total * np.arange(1, chunks)) // chunks
        split = np.zeros(chunks + 1, np.int32)
        split[1:-1] = np.searchsorted(cum, goals, side="right") if high else 0
        split[-1] = high
        self.set_split(split)

    def split_current(self) -> bool:
        """True if the chunks were split for the particles as they are now."""
        return not self.split_stale and self.split_host[-1] == self.particles.high

    def set_split(self, split) -> None:
        self.split_host = np.asarray(split, np.int32).copy()
        self.split.from_numpy(self.split_host)
        self.split_stale = False
