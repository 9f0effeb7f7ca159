"""Taichi initialisation in one place: backend and floating-point precision.

Taichi has one global runtime per process. :func:`ensure` initialises it on first use and
re-initialises only when a different backend or precision is requested (which invalidates
fields created before, so a process normally uses one setting).
"""

import os

import taichi as ti

from taichi_dem.errors import ConfigError

ARCHS = {"cpu": "cpu", "cuda": "cuda", "vulkan": "vulkan", "metal": "metal", "gpu": "gpu"}
PRECISIONS = {"f32": ti.f32, "f64": ti.f64}

_current: tuple | None = None
_generation = 0  # counts the runtimes this process has started and torn down (fields die with each)
_default_threads: int | None = None  # CPU threads when ensure() is given none (set_cpu_threads)


def set_cpu_threads(threads: int | None) -> None:
    """CPU threads for this process's runtime when :func:`ensure` is given none (None: all cores).

    A worker of a process pool that runs several tdem processes on one machine calls this with its
    share of the cores before its first run; takes effect at the next (re-)initialisation.
    """
    global _default_threads
    _default_threads = None if threads is None else max(1, int(threads))


def _memoise_debug_positions() -> None:
    """Make Taichi's front end format each source excerpt of its debug information once per process.

    For every AST node of every kernel it instantiates, Taichi 1.x formats the node's place in the source
    (file, line, the line and a caret line, wrapped by ``textwrap``) for the error messages of that
    kernel; a kernel of a new :class:`~taichi_dem.Simulation` (a new ``data_oriented`` instance, new
    fields) is instantiated anew, so the same strings are made again for every Simulation, a sizeable
    part of the front end's time. The string depends only on the node's place in its function's
    source, the key here; the messages are the same. Left as it is where Taichi's context lacks the
    attributes it reads (another Taichi version).
    """
    try:
        from taichi.lang.ast.ast_transformer_utils import ASTTransformerContext
    except ImportError:
        return
    original = getattr(ASTTransformerContext, "get_pos_info", None)
    if original is None or getattr(original, "_tdem_memo", False):
        return
    memo: dict = {}

    def get_pos_info(ctx, node):
        try:
            body = getattr(node, "body", None)
            key = (ctx.file, ctx.lineno_offset, ctx.func.func.__code__, ctx.indent, type(node).__name__,
                   node.lineno, node.end_lineno, node.col_offset, node.end_col_offset,
                   body[0].lineno if body else None, ctx.src[node.lineno - 1])
        except (AttributeError, IndexError, TypeError):
            return original(ctx, node)
        msg = memo.get(key)
        if msg is None:
            msg = memo[key] = original(ctx, node)
        return msg

    get_pos_info._tdem_memo = True
    get_pos_info._tdem_original = original
    ASTTransformerContext.get_pos_info = get_pos_info


def ensure(arch: str = "cpu", precision: str = "f32", threads: int | None = None) -> None:
    """Initialise Taichi for ``arch`` and ``precision`` unless it already is.

    Parameters
    ----------
    arch : {"cpu", "cuda", "vulkan", "metal", "gpu"}
        Backend. ``cpu`` is the default everywhere; a GPU backend that is not available
        makes Taichi fall back to the CPU (Taichi prints a warning).
    precision : {"f32", "f64"}
        Default floating-point type of all fields and kernel arithmetic.
    threads : int or None
        CPU threads (None: Taichi's default, all cores). Re-initialises when it changes.
    """
    global _current, _generation
    threads = threads if threads is not None else _default_threads
    if arch not in ARCHS:
        raise ConfigError(f"arch must be one of {sorted(ARCHS)}, got {arch!r}")
    if precision not in PRECISIONS:
        raise ConfigError(f"precision must be one of {sorted(PRECISIONS)}, got {precision!r}")
    if _current is not None and _current[:2] == (arch, precision) and (threads is None or _current[2] == threads):
        return
    if _current is not None:
        ti.reset()
    _memoise_debug_positions()
    kw = {} if threads is None else {"cpu_max_num_threads": int(threads)}
    before = _thread_ids()
    ti.init(
        arch=getattr(ti, ARCHS[arch]),
        default_fp=PRECISIONS[precision],
        default_ip=ti.i32,
        offline_cache=True,
        log_level=ti.WARN,
        **kw,
    )
    _workers.clear()
    _workers.update(_thread_ids() - before)
    _current = (arch, precision, threads)
    _generation += 1


_workers: set[int] = set()  # ids of the threads ti.init started (Taichi's CPU workers)


def _thread_ids() -> set[int]:
    try:
        return {int(t) for t in os.listdir("/proc/self/task")}
    except OSError:  # not Linux
        return set()


def cpu_threads() -> int:
    """CPU threads this process may use: those set by :func:`set_cpu_threads`, else its usable cores."""
    return _default_threads or usable_cores()


def pool_threads() -> int:
    """Threads of Taichi's CPU pool: the ``threads`` given to :func:`ensure`, else all cores."""
    return (_current[2] if _current and _current[2] else None) or _default_threads or os.cpu_count() or 1


def usable_cores() -> int:
    """CPU cores this process may run on (its affinity mask, e.g. under taskset)."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def _pin(tids: set[int]) -> None:
    """Pin Taichi's CPU workers one per core, round robin.

    Only where execution="threads" is asked for, or weighed by execution="auto" (the probe pins
    first, whatever it then finds): left free, Linux may wake two workers on one core
    (wake-affine) and leave them there for milliseconds, and a worker spinning at a barrier then
    holds the core its partner waits for, which can nearly double the time of a step. Not done
    for serial runs: two single-threaded tdem processes would be pinned to the same core. Two
    multi-threaded tdem processes on one machine do share their pinned cores.
    """
    if not tids or not hasattr(os, "sched_setaffinity"):
        return
    cpus = sorted(os.sched_getaffinity(0))
    for k, t in enumerate(sorted(tids)):
        try:
            os.sched_setaffinity(t, {cpus[k % len(cpus)]})
        except OSError:
            pass  # the thread is gone, or pinning is not allowed: stay unpinned


_together: dict = {}


def workers_run_together(n: int, stride: int = 4096) -> bool:
    """True if ``n`` tasks of one CPU range-for run at the same time (a spin-barrier probe).

    Each of n iterations ``stride`` apart (always in different tasks) checks in at a counter and
    waits, a bounded number of spins, for all n; the answer is cached per runtime. Pins Taichi's
    workers one per core first (see :func:`_pin`).
    """
    key = (_current, int(n))
    if key in _together:
        return _together[key]
    # Taichi starts its compile workers first and its CPU thread pool last (pool_threads() of them;
    # thread ids grow in creation order): pin the pool
    _pin(set(sorted(_workers)[-pool_threads():]))
    cnt = ti.field(ti.i32, shape=2)

    @ti.kernel
    def probe(c: ti.template(), nt: ti.i32, g: ti.i32, spins: ti.i32):
        c[0] = 0
        c[1] = 0
        for tt in range(nt * g):
            if tt % g == 0:
                ti.atomic_add(c[0], 1)
                k = 0
                while k < spins and ti.atomic_add(c[0], 0) < nt:
                    k += 1
                if k < spins:
                    ti.atomic_add(c[1], 1)

    probe(cnt, int(n), int(stride), 1 << 26)
    ok = int(cnt[1]) == n
    _together[key] = ok
    return ok


def generation() -> int:
    """A number that changes whenever the runtime is started or torn down (its fields with it)."""
    return _generation


def kernel_instances() -> int:
    """Kernel instances compiled in this runtime so far (each a pass of Taichi's front end; the offline
    cache may still spare the machine-code step): a count that tells whether a run compiled anything."""
    return sum(len(k.compiled_kernels) for k in ti.lang.impl.get_runtime().kernels)


def current() -> tuple | None:
    """The (arch, precision, threads) Taichi is initialised with, or None."""
    return _current


def actual_arch() -> str:
    """Name of the backend Taichi really runs on (after any fallback)."""
    return str(ti.lang.impl.current_cfg().arch).split(".")[-1]


def reset() -> None:
    """Tear the Taichi runtime down; the next :func:`ensure` starts a new one.

    Every field and Simulation created before becomes invalid. Kernels compiled so far are
    written to Taichi's offline cache on teardown, so a later Simulation of the same shape
    loads them instead of compiling again (a new Simulation in the same runtime recompiles).
    Sweeps and tests call this between independent runs.
    """
    global _current, _generation
    if _current is not None:
        ti.reset()
        _generation += 1
    _current = None
    _together.clear()
