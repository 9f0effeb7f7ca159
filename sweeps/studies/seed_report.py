"""The seed study's table and figures, from the JSON the study steps wrote.

Inputs (all small, committed under ``assets/seed_study/``): the run summaries (``summary_<run>.json``),
the camera operator's results (``tracks_<run>.json``) and the material tests (``materials_<size>.json``).
The table compares, per observable, the measurement, the paper's simulation, tdem with the paper's
parameters, tdem calibrated on the material tests and tdem after the diagnosis, each with its z-score
z = (pred − meas)/sqrt(σ_meas² + σ_pred²).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

import geometry as geo
from sweeps.studies.data import load_measurements

AREAS = ("a", "b", "c", "d")
#: the paper's simulation (Table 4 ranges as midpoint ± half range; mass flow and count as reported)
PAPER_SIM = {"mass_flow": (133.16, 0.0), "particles": (94650, 0.0),
             "v_a_wall": (10.0, 1.0), "v_b_wall": (6.5, 0.5), "v_c_wall": (1.5, 0.5), "v_d_wall": (5.5, 0.5)}


def z(pred: float, sig_pred: float, meas: float, sig_meas: float) -> float:
    sp = sig_pred if math.isfinite(sig_pred) else 0.0
    return (pred - meas) / math.sqrt(sig_meas**2 + sp**2)


def realisations(values) -> tuple[float, float, int]:
    v = np.asarray([x for x in values if x is not None and math.isfinite(x)], float)
    if len(v) == 0:
        return math.nan, math.nan, 0
    return float(v.mean()), float(v.std(ddof=1)) if len(v) > 1 else math.nan, int(len(v))


def _sigma_mean(sd: float, stderrs) -> float:
    se = np.asarray([x for x in stderrs if x is not None and math.isfinite(x)], float)
    within = math.sqrt(float(np.sum(se**2))) / len(se) if len(se) else math.nan
    between = sd / math.sqrt(len(se)) if math.isfinite(sd) and len(se) > 1 else math.nan
    return float(np.nanmax([within, between])) if math.isfinite(within) or math.isfinite(between) else math.nan


def case_values(summaries: list[dict], tracks: list[dict | None]) -> dict:
    """Per observable: (mean, σ_pred, realisation sd, n, kind) over the runs of one case.

    Mass flow and boxes: mean over runs; σ_pred = the larger of realisation sd / √n and the within-run
    standard errors combined, √(Σ se²) / n (two fills estimate a spread poorly). Velocities: the track
    operator's mean camera velocity where tracks exist (σ_pred = one-track sd ⊕ realisation sd/√n: the
    measurement is one track), and the glass-layer box mean.
    """
    out = {}
    q = [s["steady"]["mass_flow_gps"]["mean"] for s in summaries]
    m, sd, n = realisations(q)
    se = _sigma_mean(sd, [s["steady"]["mass_flow_gps"]["stderr"] for s in summaries])
    out["mass_flow"] = (m, se, sd, n, "steady mean")
    m, sd, n = realisations([s["fill"]["particles"] for s in summaries])
    out["particles"] = (m, sd / math.sqrt(n) if n > 1 else 0.0, sd, n, "after fill")
    m, sd, n = realisations([s["fill"]["bulk_density_kg_m3"] for s in summaries])
    out["rig_bulk_density"] = (m, sd / math.sqrt(n) if n > 1 else 0.0, sd, n, "rig after fill")
    for a in AREAS:
        key = f"v_{a}_wall"
        box = [s["steady"]["area_velocity_mm_s"].get(a, {}).get("wall", {}).get("mean", math.nan) for s in summaries]
        mb, sdb, nb = realisations(box)
        seb = _sigma_mean(sdb, [s["steady"]["area_velocity_mm_s"].get(a, {}).get("wall", {}).get("stderr", math.nan)
                                for s in summaries])
        out[key + "_box"] = (mb, seb, sdb, nb, "box")
        tr = [t["gaps"][a]["stitched"] for t in tracks if t is not None and "v_mean_mm_s" in t["gaps"][a]["stitched"]]
        if tr:
            mt, sdt, nt = realisations([t["v_mean_mm_s"] for t in tr])
            one = float(np.mean([t["v_sd_mm_s"] for t in tr]))
            sig = math.hypot(one, sdt / math.sqrt(nt) if nt > 1 else 0.0)
            out[key] = (mt, sig, sdt, nt, "tracks")
    return out


def table_rows(mset, cases: dict[str, dict]) -> list[dict]:
    """One row per observable: measured, paper's simulation and every case with z."""
    rows = []
    for name in ("mass_flow", "particles", "v_a_wall", "v_b_wall", "v_c_wall", "v_d_wall"):
        meas = (mset[name].value, mset[name].uncertainty) if name in mset.names() else (math.nan, math.nan)
        row = {"name": name, "measured": meas, "paper_sim": PAPER_SIM.get(name, (math.nan, math.nan)), "cases": {}}
        for cname, vals in cases.items():
            for key in (name, name + "_box"):
                if key in vals:
                    m, sp, sd, n, kind = vals[key]
                    zz = z(m, sp, *meas) if math.isfinite(meas[0]) else math.nan
                    row["cases"].setdefault(cname, []).append({"value": m, "sigma_pred": sp, "sd": sd, "n": n,
                                                               "kind": kind, "z": zz})
        rows.append(row)
    return rows


def _fmt(x, nd=2):
    if x is None or not math.isfinite(x):
        return "—"
    return f"{x:,.{nd}f}"


def markdown(rows: list[dict], case_names: list[str]) -> str:
    head = "| observable | measured | paper's simulation | " + " | ".join(case_names) + " |"
    lines = [head, "|" + "---|" * (3 + len(case_names))]
    for r in rows:
        nd = 0 if r["name"] == "particles" else 2
        ps, ms = r["paper_sim"], r["measured"]
        zp = f" z={_fmt(z(ps[0], ps[1], *ms), 1)}" if math.isfinite(ms[0]) else ""
        cells = [r["name"], f"{_fmt(ms[0], nd)} ± {_fmt(ms[1], nd)}",
                 f"{_fmt(ps[0], nd)}" + (f" ± {_fmt(ps[1], nd)}" if ps[1] else "") + zp]
        for c in case_names:
            parts = []
            for e in r["cases"].get(c, []):
                sd = f", sd {_fmt(e['sd'], nd)} (n={e['n']})" if e["n"] > 1 else " (n=1)"
                parts.append(f"{_fmt(e['value'], nd)} [{e['kind']}{sd}] z={_fmt(e['z'], 1)}")
            cells.append("<br>".join(parts) if parts else "not run")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def plot_measured_vs_predicted(rows: list[dict], case_names: list[str], path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [r["name"] for r in rows if r["name"] != "particles"]
    fig, axes = plt.subplots(1, len(names), figsize=(2.3 * len(names), 3.4))
    for ax, name in zip(axes, names, strict=True):
        r = next(x for x in rows if x["name"] == name)
        xs, labels = [], []
        m, s = r["measured"]
        ax.errorbar([0], [m], yerr=[s], fmt="ks", capsize=3)
        xs.append(0)
        labels.append("measured")
        ps = r["paper_sim"]
        ax.errorbar([1], [ps[0]], yerr=[ps[1]], fmt="o", color="grey", capsize=3)
        labels.append("paper sim")
        k = 2
        for ci, c in enumerate(case_names):
            for e in r["cases"].get(c, []):
                mk = "D" if e["kind"] == "tracks" else "o"
                ax.errorbar([k], [e["value"]], yerr=[e["sigma_pred"] if math.isfinite(e["sigma_pred"]) else 0],
                            fmt=mk, color=f"C{ci}", capsize=3)
                labels.append(f"{c}\n({e['kind']})")
                k += 1
        ax.set_xticks(range(k))
        ax.set_xticklabels(labels, rotation=70, fontsize=6)
        ax.axhline(m, color="k", lw=0.5, ls=":")
        ax.set_title(name, fontsize=8)
    axes[0].set_ylabel("g/s (mass flow), mm/s (velocities)", fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


def plot_velocity_map(tracks: dict, field: dict, geometry_name: str, path: Path) -> Path:
    """Glass-layer downward velocity map with tubes, the velocity boxes, the tape lines and stitched tracks."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle, Rectangle

    g = geo.load_exchanger(geometry_name)  # a preset name or a TOML path
    fig, ax = plt.subplots(figsize=(4.6, 8.0))
    v = np.array(field["v_mm_s"], float)
    im = ax.imshow(v.T, origin="lower", extent=[0, g.width * 1e3, field["z0_mm"], field["z1_mm"]],
                   cmap="viridis", vmin=0, vmax=np.nanpercentile(v, 98), aspect="equal")
    fig.colorbar(im, ax=ax, shrink=0.6, label="glass-layer downward velocity [mm/s]")
    for t in g.tubes:
        ax.add_patch(Circle((t.x * 1e3, t.z * 1e3), t.radius * 1e3, color="0.6"))
    xl, xr = g.slot_edges
    ax.plot([0, xl * 1e3], [g.wedge_height * 1e3, 0], "k-", [g.width * 1e3, xr * 1e3], [g.wedge_height * 1e3, 0], "k-")
    for a, b in geo.velocity_areas(g).items():
        ax.add_patch(Rectangle((b.x0 * 1e3, b.z0 * 1e3), (b.x1 - b.x0) * 1e3, (b.z1 - b.z0) * 1e3, fill=False,
                               ec="w", ls="--", lw=0.8))
        ax.text(b.x0 * 1e3 + 1, b.z1 * 1e3 - 8, f"{a} box", color="w", fontsize=6)
    H = g.height * 1e3
    for a, r in tracks["gaps"].items():
        x0, x1 = r["x_mm"]
        for L, st in ((r["L1_mm"], "-"), (r["L2_mm"], ":")):
            ax.plot([x0, x1], [H - L, H - L], "r" + st, lw=1)
        ax.text(x1 + 1, H - r["L1_mm"], a, color="r", fontsize=8)
        for p in r["paths_mm"]:
            p = np.array(p)
            ax.plot(p[:, 0], p[:, 1], "-", color="orange", lw=0.6)
    ax.set_xlim(0, g.width * 1e3)
    ax.set_ylim(0, H)
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("z [mm]  (tape L = 430 − z)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


def load_case(asset_dir: Path, runs: list[str]) -> tuple[list[dict], list[dict | None]]:
    sums, trs = [], []
    for r in runs:
        sums.append(json.loads((asset_dir / f"summary_{r}.json").read_text()))
        p = asset_dir / f"tracks_{r}.json"
        trs.append(json.loads(p.read_text()) if p.exists() else None)
    return sums, trs


def measurement_set():
    return load_measurements("seed_experiment")


#: the cases of the table: name -> run names under the asset folder (summary_<run>.json)
CASES = {"tdem paper params": ["paper_s1"], "tdem calibrated": ["cal_s11", "cal_s12", "cal_s13"],
         "tdem pairs 120 mm": ["spacing120"], "tdem calibrated, all material tests": ["calmat_s11"]}


#: the continued candidates scored on the residuals (``python -m sweeps.studies.seed_study continued``)
CONTINUED = "continued/s13_t2.65.json"


def after_diagnosis(cont: dict) -> tuple[str, dict]:
    """The case "after the diagnosis": the calibrated prediction shifted by the best-scoring candidate that
    was run (a sum of two runs' shifts is a hypothesis, left out; a combination enters as a run of its own),
    whatever it is (the calibrated prediction itself when no candidate lowers χ²). Returns (its name, values
    in :func:`case_values`' form; σ_pred = the calibrated one, with the mass flow's paired standard error
    added)."""
    best = next(r for r in cont["scores"] if len(r["members"]) <= 1)
    vals = {}
    for name, (v, sp) in cont["calibrated"].items():
        shift, var = 0.0, sp**2
        for c in best["members"]:
            cand = cont["candidates"][c]
            shift += cand["shift"][name]
            if name == "mass_flow":
                var += cand["box_paired_difference"]["mass_flow_gps"][1] ** 2
        kind = "tracks" if name.startswith("v_") else "steady mean"
        what = "no candidate lowers χ²" if not best["members"] else f"calibrated + {best['candidate']}"
        vals[name] = (v + shift, math.sqrt(var), math.nan, 1, f"{kind}, {what}")
    return best["candidate"], vals


def _geometry_source(name: str, asset_dir: Path) -> str:
    """A preset name as it is; a layout candidate's TOML from the asset folder, where the study keeps it."""
    p = asset_dir / f"{name}.toml"
    return str(p) if p.exists() else name


def build(asset_dir, fig_dir, cases: dict | None = None) -> dict:
    """Table (markdown + JSON) and the two figures from the committed study assets."""
    asset_dir, fig_dir = Path(asset_dir), Path(fig_dir)
    cases = cases or CASES
    mset = measurement_set()
    vals = {}
    for c, runs in cases.items():
        have = [r for r in runs if (asset_dir / f"summary_{r}.json").exists()]
        if have:
            vals[c] = case_values(*load_case(asset_dir, have))
    cont_path = asset_dir / CONTINUED
    if cont_path.exists():
        _, vals["tdem after diagnosis"] = after_diagnosis(json.loads(cont_path.read_text()))
    rows = table_rows(mset, vals)
    names = list(vals)
    md = markdown(rows, names)
    (asset_dir / "table.json").write_text(json.dumps(rows, indent=2, default=float))
    figs = [plot_measured_vs_predicted(rows, names, fig_dir / "seed_study_measured_vs_predicted.png")]
    for runs in cases.values():
        for r in runs:
            p = asset_dir / f"tracks_{r}.json"
            if p.exists():
                t = json.loads(p.read_text())
                figs.append(plot_velocity_map(t, t["field"], _geometry_source(t.get("geometry", "seed"), asset_dir),
                                              fig_dir / f"seed_study_velocity_map_{r}.png"))
                break
    return {"rows": rows, "table_md": md, "figures": [str(f) for f in figs]}
