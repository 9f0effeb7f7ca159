"""Sweeps: one run folder per case, one summary CSV with a row per case, resumable.

A case whose folder already holds a ``summary.json`` with status ``ok`` or ``jammed`` is
skipped (its row is read back), so an interrupted sweep resumes where it stopped.
"""

import csv
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sweeps.config import RunConfig
from sweeps.thermal import SWEEP_COLUMNS, sweep_row

COLUMNS = [
    "case", "geometry", "outlet_width_mm", "tubes", "status", "mass_flow_gps", "mass_flow_err_gps",
    "particles", "packing_fraction", "stagnant_fraction",
    *[f"v_{a}_{layer}_mm_s" for a in "abcd" for layer in ("wall", "bulk")],
    "steady_start_s", "wall_time_s", "gif", *SWEEP_COLUMNS,
]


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
    }
    for a in "abcd":
        for layer in ("wall", "bulk"):
            row[f"v_{a}_{layer}_mm_s"] = areas.get(a, {}).get(layer, {}).get("mean", np.nan)
    row.update(sweep_row(summary))
    return row


def run_cases(cases: list[Case], out_dir, progress: bool = False, log=print) -> list[dict]:
    """Run every case (skipping finished ones) and write ``sweep.csv``; returns the rows."""
    from sweeps.run import run_exchanger
    from taichi_dem import runtime
    from taichi_dem.errors import SimulationError

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for case in cases:
        folder = out / case.name
        done = folder / "summary.json"
        if done.exists():
            summary = json.loads(done.read_text())
            if summary.get("status") in ("ok", "jammed"):
                log(f"[sweep] {case.name}: finished before, skipped")
                rows.append(_row(case, summary, folder))
                continue
        log(f"[sweep] {case.name}: running")
        runtime.reset()  # a new shape of arrays; earlier kernels go to the offline cache
        try:
            summary = run_exchanger(case.cfg, folder, progress=progress)
        except SimulationError:
            summary = json.loads(done.read_text())
        rows.append(_row(case, summary, folder))
        _write_csv(out / "sweep.csv", rows)
    _write_csv(out / "sweep.csv", rows)
    return rows


def _write_csv(path: Path, rows: list[dict]) -> None:
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=COLUMNS)
        w.writeheader()
        for r in rows:
            w.writerow(r)


def outlet_cases(base: RunConfig, widths_mm: list[float]) -> list[Case]:
    return [Case(f"outlet_{w:g}mm", base.replace(run={"outlet_width_mm": float(w)})) for w in widths_mm]


def tube_cases(base: RunConfig, presets: list[str]) -> list[Case]:
    return [Case(f"tubes_{p}", base.replace(run={"geometry": p})) for p in presets]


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
