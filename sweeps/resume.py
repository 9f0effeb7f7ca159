"""The config of a resumed run: the one saved in its folder, which options given with ``--resume`` must agree with.

A resumed run continues the state in its checkpoint, so everything that made that state stays as it was:
an option that would change it (``-c``, ``--geometry``, ``--outlet-width``, ``--arch``, ``--seed``,
``--settle``, ``--out``) and differs from the saved config is refused with an error naming it, rather than
ignored. ``--duration`` may extend (or shorten) the discharge.
"""

from __future__ import annotations

from pathlib import Path

from sweeps.config import RunConfig, load_config
from taichi_dem.errors import ConfigError

#: option -> the run-section key it sets
RUN_OPTIONS = {"--geometry": "geometry", "--outlet-width": "outlet_width_mm", "--arch": "arch", "--seed": "seed",
               "--settle": "settle_s"}


def _diff(a: dict, b: dict, where: str = "") -> str | None:
    """The first dotted key whose value differs between two config dicts (None when they agree)."""
    for k in sorted(set(a) | set(b)):
        path = f"{where}.{k}" if where else k
        x, y = a.get(k), b.get(k)
        if isinstance(x, dict) and isinstance(y, dict):
            d = _diff(x, y, path)
            if d:
                return d
        elif x != y:
            return path
    return None


def resume_config(folder, duration: float | None = None, config=None, out=None, **given) -> RunConfig:
    """The saved config of the run in ``folder``, its discharge time set to ``duration`` when given.

    ``config`` (a TOML path), ``out`` and ``given`` (the run options of :data:`RUN_OPTIONS` by their key,
    e.g. ``seed=3``; None: not given) are checked against the saved config; one that differs raises a
    ConfigError naming the option, the value given and the saved one.
    """
    folder = Path(folder)
    saved_path = folder / "config.toml"
    if not saved_path.exists():
        raise ConfigError(f"--resume: no config.toml in {folder}")
    saved = load_config(saved_path)
    hint = "a resumed run keeps its saved config (only --duration may change): leave it out, or start a new run"
    if out is not None and Path(out).resolve() != folder.resolve():
        raise ConfigError(f"--out {out} conflicts with --resume {folder}: a resumed run writes into its own folder")
    for opt, key in RUN_OPTIONS.items():
        v = given.get(key)
        if v is None:
            continue
        s = getattr(saved.run, key)
        same = (float(v) == float(s)) if isinstance(v, (int, float)) and isinstance(s, (int, float)) else v == s
        if not same:
            raise ConfigError(f"{opt} {v} conflicts with the saved config of {folder} (run.{key} = {s!r}); {hint}")
    if config is not None:
        d_given, d_saved = load_config(config).to_dict(), saved.to_dict()
        for d in (d_given, d_saved):
            d["run"].pop("discharge_s")
        key = _diff(d_given, d_saved)
        if key:
            raise ConfigError(f"-c {config} conflicts with the saved config of {folder} at {key}; {hint}")
    return saved if duration is None else saved.replace(run={"discharge_s": float(duration)})
