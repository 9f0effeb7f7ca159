"""Sweeps: one run folder per case, one summary CSV with a row per case, resumable.

A case whose folder already holds a ``summary.json`` with status ``ok`` or ``jammed`` is
skipped (its row is read back), so an interrupted sweep resumes where it stopped; a case whose
result is in the run store (:mod:`sweeps.store`) is copied from there. The runs go to an executor
(:mod:`sweeps.executors`: serial, a local process pool or a Dask cluster).
"""

import csv
import json
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sweeps.config import RunConfig
from sweeps.thermal import SWEEP_COLUMNS, sweep_row

COLUMNS = [
    "case", "geometry", "outlet_width_mm", "tubes", "status", "mass_flow_gps", "mass_flow_err_gps",
    "particles", "packing_fraction", "stagnant_fraction",
    *[f"v_{a}_{layer}_mm_s" for a in "abcd" for layer in ("wall", "bulk")],
    "steady_start_s", "wall_time_s", "gif", "message", *SWEEP_COLUMNS,
]
FINISHED = ("ok", "jammed")  # statuses a case is done with (read back, stored); others run again


@dataclass(frozen=True)
class Case:
    name: str
    cfg: RunConfig


def _row(case: Case, summary: dict, folder: Path) -> dict:
    st = summary.get("steady", {})
    areas = st.get("area_velocity_mm_s", {})
    row = {
        "case": case.name,
        "geometry": summary["geometry"]["name"],
        "outlet_width_mm": summary["geometry"]["outlet_width_mm"],
        "tubes": summary["geometry"]["tubes"],
        "status": summary["status"],
        "mass_flow_gps": st.get("mass_flow_gps", {}).get("mean", np.nan) if summary["status"] == "ok" else 0.0,
        "mass_flow_err_gps": st.get("mass_flow_gps", {}).get("stderr", np.nan),
        "particles": st.get("particles", {}).get("mean", np.nan),
        "packing_fraction": (summary.get("end") or {}).get("packing_fraction", np.nan),
        "stagnant_fraction": st.get("stagnant_fraction", {}).get("mean", np.nan),
        "steady_start_s": st.get("start_s", np.nan),
        "wall_time_s": summary["timings_s"]["total"],
        "gif": str(folder / summary["outputs"]["gif"]) if summary["outputs"].get("gif") else "",
        "message": summary.get("message", ""),
    }
    for a in "abcd":
        for layer in ("wall", "bulk"):
            row[f"v_{a}_{layer}_mm_s"] = areas.get(a, {}).get(layer, {}).get("mean", np.nan)
    row.update(sweep_row(summary))
    return row


def resolve(cfg: RunConfig) -> RunConfig:
    """The config as a sweep runs it, so a case gives the same bits whichever executor runs it.

    On the CPU, ``run.execution = "auto"`` picks by the threads a process has ("threads" on all cores of a
    serial sweep, "serial" on a pool worker's one core), and the modes do not give the same bits; the chunk
    count of the force sums follows the threads too. A sweep therefore runs each case single-threaded
    (``execution = "serial"``, ``chunks = 1``) unless the config sets them, and gets its speed from running
    cases side by side (``--jobs``, ``--scheduler``). The case's ``config.toml`` holds the resolved values, so
    ``tdem run -c`` repeats it exactly. GPU runs are left as configured (atomic sums, order not fixed).
    """
    if cfg.run.arch != "cpu":
        return cfg
    execution = "serial" if cfg.run.execution == "auto" else cfg.run.execution
    chunks = cfg.run.chunks or (1 if execution == "serial" else None)
    if chunks is None:
        from sweeps.executors import usable_cores

        chunks = usable_cores()
    return cfg.replace(run={"execution": execution, "chunks": chunks})


def shared_capacity(cases: list[Case]) -> list[Case]:
    """The cases with one capacity, the largest any of them needs, as ``run.max_particles`` where none is set.

    A Simulation's capacity is part of its shape (:mod:`taichi_dem.engine`): in one process the cases of one
    shape borrow one engine's compiled kernels, where capacities a few slots apart would each pay Taichi's front
    end again. Free slots beyond the particles change no bit (``tests/unit/test_engine_pool.py``,
    ``tests/integration/test_exchanger.py``), so the shared capacity changes no result. A case that starts from
    another state keeps that state's capacity.
    """
    from sweeps.filling import capacity_of

    free = [i for i, c in enumerate(cases) if c.cfg.run.max_particles is None and c.cfg.run.start_from is None]
    if len(free) < 2:
        return cases
    cap = max(capacity_of(cases[i].cfg) for i in free)
    return [Case(c.name, c.cfg.replace(run={"max_particles": cap})) if i in free else c for i, c in enumerate(cases)]


def exchanger_job(cfg: RunConfig, out_dir: str | None = None, checkpoint: bool = False,
                  steady_heat: dict | None = None) -> dict:
    """One exchanger run, as an executor job: ``{"summary": dict, "files": {name: bytes}, "steady": dict}``.

    ``out_dir`` None (a remote worker): the run goes to a temporary folder and its result files come back as
    bytes (``checkpoint.npz`` too when ``checkpoint``). A run stopped by :class:`SimulationError` (NaN, escaped
    particle, stuck barrier) returns the summary it wrote (status ``failed``, its message). ``steady_heat``
    (a dict of :func:`sweeps.heat_steady.heat_command.heat_command` options, or None): record the section field
    and solve the steady heat model on the finished run (``steady``: its result, :mod:`sweeps.heat_steady`).
    """
    import tempfile

    from sweeps.run import run_exchanger
    from taichi_dem.errors import SimulationError

    tmp = tempfile.TemporaryDirectory(prefix="tdem_job_") if out_dir is None else None
    folder = Path(tmp.name if tmp else out_dir)
    try:
        # no runtime.reset() around the run: a worker keeps its compiled engines (taichi_dem.engine), and the
        # next case of the same shape (shared_capacity) borrows one instead of compiling again
        try:
            if steady_heat is None:
                summary = run_exchanger(cfg, folder)
            else:
                from sweeps.heat_steady.flow_record import record_discharge

                summary = record_discharge(cfg, folder)
        except SimulationError:
            summary = json.loads((folder / "summary.json").read_text())
        steady = None
        if steady_heat is not None:
            from sweeps.heat_steady.sweep_steady import steady_result

            steady = (steady_result(folder, steady_heat) if summary.get("status") == "ok"
                      else {"error": f"the run ended {summary.get('status')}"})
        files = {}
        if tmp is not None:
            names = list(RESULT_FILES) + (["checkpoint.npz"] if checkpoint else [])
            files = {n: (folder / n).read_bytes() for n in names if (folder / n).is_file()}
        return {"summary": summary, "files": files, "steady": steady}
    finally:
        if tmp is not None:
            tmp.cleanup()


#: files of a run kept in the store and sent back by remote workers (the checkpoint on request)
RESULT_FILES = ("summary.json", "timeseries.csv", "config.toml", "flow.gif")


def _finished(folder: Path) -> dict | None:
    done = folder / "summary.json"
    if done.exists():
        try:
            summary = json.loads(done.read_text())
        except ValueError:
            return None
        if summary.get("status") in FINISHED:
            return summary
    return None


def _failed_row(case: Case, status: str, message: str, wall_s: float) -> dict:

    try:
        g = case.cfg.exchanger()
        geom = {"geometry": g.name, "outlet_width_mm": g.outlet_width * 1e3, "tubes": len(g.tubes)}
    except (ValueError, OSError):
        geom = {"geometry": case.cfg.run.geometry, "outlet_width_mm": case.cfg.run.outlet_width_mm, "tubes": ""}
    row = dict.fromkeys(COLUMNS, np.nan)
    row.update(case=case.name, **geom, status=status, mass_flow_gps=0.0, wall_time_s=round(wall_s, 3), gif="",
               message=message)
    return row


def _earlier(case: Case, folder: Path, store, key: str | None, log, steady_heat: dict | None) -> dict | None:
    """The row of a case done before (its folder's finished summary, or the store's copy); None: run it.

    With ``steady_heat`` the case needs its recorded section field, which the store does not keep: a folder
    without it, or a store hit, is run again."""
    from sweeps.heat_steady.flow_record import FIELD_FILE
    from sweeps.heat_steady.sweep_steady import read_result, steady_result, steady_row

    summary = _finished(folder)
    if summary is not None and (steady_heat is None or (folder / FIELD_FILE).is_file()):
        log(f"[sweep] {case.name}: finished before, skipped")
        row = _row(case, summary, folder)
        if steady_heat is not None:
            row.update(steady_row(read_result(folder) or steady_result(folder, steady_heat)))
        return row
    if store is None or steady_heat is not None:
        return None
    hit = store.get(key)
    if hit is None:
        return None
    folder.mkdir(parents=True, exist_ok=True)
    for f in RESULT_FILES:
        if (hit / f).is_file():
            shutil.copyfile(hit / f, folder / f)
    log(f"[sweep] {case.name}: from the store ({hit})")
    return _row(case, json.loads((hit / "summary.json").read_text()), folder)


def run_cases(cases: list[Case], out_dir, progress: bool = False, log=print, executor=None, store=None,
              checkpoint: bool = False, steady_heat: dict | None = None) -> list[dict]:
    """Run every case and write ``sweep.csv`` (a row per case, in case order); returns the rows.

    A case whose folder holds a finished summary, or whose result is in ``store`` (a
    :class:`sweeps.store.RunStore`, or None), is not run again. The rest go to ``executor``
    (:mod:`sweeps.executors`; default serial); each result is written to its folder, the store and
    ``sweep.csv`` as it arrives. A run that fails (crash, NaN, lost worker) is a row with its status and
    message. ``checkpoint``: keep each run's checkpoint in the store too. ``steady_heat`` (a dict of the heat
    command's options, ``{}`` for the sweep's defaults; None: off): each case also records its section field and
    gets the steady heat model's columns (:data:`sweeps.heat_steady.sweep_steady.STEADY_COLUMNS`).
    """
    from sweeps.executors import Dask, Job, Serial, run_jobs
    from sweeps.heat_steady.sweep_steady import STEADY_COLUMNS, steady_row
    from sweeps.store import code_version, make_key, run_key_inputs

    executor = executor or Serial()
    remote = isinstance(executor, Dask)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    columns = COLUMNS + (STEADY_COLUMNS if steady_heat is not None else [])
    cases = shared_capacity([Case(c.name, resolve(c.cfg)) for c in cases])
    rows: dict[int, dict] = {}
    keys: dict[int, str] = {}
    jobs, index = [], []
    for i, case in enumerate(cases):
        folder = out / case.name
        keys[i] = make_key("exchanger", run_key_inputs(case.cfg)) if store is not None else None
        row = _earlier(case, folder, store, keys[i], log, steady_heat)
        if row is not None:
            rows[i] = row
            continue
        jobs.append(Job(case.name, exchanger_job, {"cfg": case.cfg, "out_dir": None if remote else str(folder),
                                                   "checkpoint": checkpoint, "steady_heat": steady_heat},
                        code=code_version()))
        index.append(i)
    _write_csv(out / "sweep.csv", [rows[k] for k in sorted(rows)], columns)
    interrupted = []

    def done(j: int, o) -> None:
        i = index[j]
        case, folder = cases[i], out / cases[i].name
        if not o.ok:
            rows[i] = _failed_row(case, "lost" if o.lost else "failed", o.error, o.wall_s)
        elif o.code != code_version():
            rows[i] = _failed_row(case, "failed", f"the worker runs other code ({o.code}) than this "
                                  f"process ({code_version()})", o.wall_s)
        else:
            summary = o.value["summary"]
            folder.mkdir(parents=True, exist_ok=True)
            for name, data in o.value["files"].items():
                (folder / name).write_bytes(data)
            rows[i] = _row(case, summary, folder)
            if steady_heat is not None:
                rows[i].update(steady_row(o.value.get("steady")))
            if store is not None and summary["status"] in FINISHED:
                names = list(RESULT_FILES) + (["checkpoint.npz"] if checkpoint else [])
                store.put(keys[i], files={n: folder / n for n in names if (folder / n).is_file()},
                          inputs={"case": case.name})
            if summary["status"] == "interrupted":
                interrupted.append(case.name)
        _write_csv(out / "sweep.csv", [rows[k] for k in sorted(rows)], columns)
        if interrupted:
            raise KeyboardInterrupt

    def line(j, o):
        r = rows[index[j]]
        msg = f" ({r['message']})" if r.get("message") else ""
        return f"[sweep] {r['case']}: {r['status']}, {r['mass_flow_gps']:.1f} g/s, {o.wall_s:.0f} s{msg}"

    if jobs:
        run_jobs(jobs, executor, done, progress=progress, title="sweep", line=line, log=log)
    rows_all = [rows[k] for k in sorted(rows)]
    _write_csv(out / "sweep.csv", rows_all, columns)
    return rows_all


def _write_csv(path: Path, rows: list[dict], columns: list[str] = COLUMNS) -> None:
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=columns)
        w.writeheader()
        for r in rows:
            w.writerow(r)


def outlet_cases(base: RunConfig, widths_mm: list[float]) -> list[Case]:
    return [Case(f"outlet_{w:g}mm", base.replace(run={"outlet_width_mm": float(w)})) for w in widths_mm]


def tube_cases(base: RunConfig, presets: list[str]) -> list[Case]:
    # a TOML path names its case by its file name (a folder name, not a path into another folder)
    return [Case(f"tubes_{Path(p).stem}", base.replace(run={"geometry": p})) for p in presets]


def beverloo_report(rows: list[dict], cfg: RunConfig) -> dict:
    """Fit the slot law to the flowing widths of an outlet sweep."""
    from geometry import load_exchanger
    from sweeps.beverloo import fit_slot

    g = load_exchanger(cfg.run.geometry)
    flowing = [r for r in rows if r["status"] == "ok" and np.isfinite(r["mass_flow_gps"]) and r["mass_flow_gps"] > 0]
    jammed = [r["outlet_width_mm"] for r in rows if r["status"] == "jammed"]
    dens = [r["packing_fraction"] * cfg.particles.density for r in flowing]
    rho_b = float(np.mean(dens)) if dens else cfg.particles.density * 0.6
    fit = fit_slot([r["outlet_width_mm"] * 1e-3 for r in flowing], [r["mass_flow_gps"] * 1e-3 for r in flowing],
                   L=g.outlet_depth, d=2 * cfg.particles.radius, rho_b=rho_b,
                   errors=[r["mass_flow_err_gps"] * 1e-3 for r in flowing])
    fit["bulk_density_kg_m3"] = rho_b
    fit["jammed_widths_mm"] = jammed
    return fit
