"""Taichi initialisation in one place: backend and floating-point precision.

Taichi has one global runtime per process. :func:`ensure` initialises it on first use and
re-initialises only when a different backend or precision is requested (which invalidates
fields created before, so a process normally uses one setting).
"""

from __future__ import annotations

import taichi as ti

from taichi_dem.errors import ConfigError

ARCHS = {"cpu": "cpu", "cuda": "cuda", "vulkan": "vulkan", "metal": "metal", "gpu": "gpu"}
PRECISIONS = {"f32": ti.f32, "f64": ti.f64}

_current: tuple | None = None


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
    global _current
    if arch not in ARCHS:
        raise ConfigError(f"arch must be one of {sorted(ARCHS)}, got {arch!r}")
    if precision not in PRECISIONS:
        raise ConfigError(f"precision must be one of {sorted(PRECISIONS)}, got {precision!r}")
    if _current is not None and _current[:2] == (arch, precision) and (threads is None or _current[2] == threads):
        return
    if _current is not None:
        ti.reset()
    kw = {} if threads is None else {"cpu_max_num_threads": int(threads)}
    ti.init(
        arch=getattr(ti, ARCHS[arch]),
        default_fp=PRECISIONS[precision],
        default_ip=ti.i32,
        offline_cache=True,
        log_level=ti.WARN,
        **kw,
    )
    _current = (arch, precision, threads)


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
    global _current
    if _current is not None:
        ti.reset()
    _current = None
