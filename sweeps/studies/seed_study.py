"""The seed study end to end: calibrate on the material tests, predict the rig, compare with the data.

Steps (each a function; ``python -m sweeps.studies.seed_study <step>`` runs one and writes JSON):

1. ``materials``: the roll test gives the rolling resistance on steel by the rigid-body V-groove theory
   (:func:`sweeps.studies.experiments.mu_r_from_rolling_time`), checked by the DEM roll; the bar angle's ±0.1°
   and the stopwatch's ±0.3 s are propagated. The repose pot (a steel cylinder, diameter ASSUMED 120 mm =
   30 d, :func:`sweeps.studies.experiments.run_repose`) is run over particle–particle friction to find the μs
   that gives 15°; the beaker (:func:`sweeps.studies.experiments.run_beaker`) checks the packing. Nothing is tuned
   on the discharge here.
2. ``rig``: the full-scale runs' summaries (means over realisations, their spread) and the camera
   operator on their glass-layer tracks (:mod:`sweeps.studies.tracks`) against Table 1 and Table 3.
"""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

import numpy as np

import geometry as geo
from sweeps.config import load_config
from sweeps.sensors import read_tracks
from sweeps.studies.data import load_measurements
from sweeps.studies.experiments import EXPERIMENTS, mu_r_from_rolling_time
from sweeps.studies.tracks import (
    TapeGap,
    direct_transits,
    displacement_pool,
    glass_layer,
    sample_times,
    stitched_transits,
    summarise,
)

AREAS = ("a", "b", "c", "d")

#: the particle pairs a rolling resistance from the roll test is given to (the code's EPSD law takes
#: M_max = μr R* F_n with R* the pair's effective radius, as LIGGGHTS; the roll test sets it on steel)
PAIRS = ("particle_particle", "particle_steel", "particle_glass")


def model_with(mu_r: float, mu_s_pp: float | None = None, mu_r_pp: float | None = None) -> dict:
    """The paper's parameter set with μr on every pair and, optionally, particle–particle friction and a
    particle–particle μr of its own."""
    m = {p: {"rolling_friction": float(mu_r)} for p in PAIRS}
    if mu_s_pp is not None:
        m["particle_particle"]["friction"] = float(mu_s_pp)
    if mu_r_pp is not None:
        m["particle_particle"]["rolling_friction"] = float(mu_r_pp)
    return m


def repose_deg(model: dict, mset, size: str, seed: int) -> tuple[float, float]:
    """(angle [deg], wall time [s]) of the repose pot of ``mset``'s repose observable under ``model``."""
    setup = {**mset.apparatus(), **dict(mset["repose_angle"].setup)}
    t0 = time.perf_counter()
    a = EXPERIMENTS["repose"](model, setup, size=size, seed=seed)["repose_angle"]
    return math.degrees(a), time.perf_counter() - t0


def pp_rolling_scan(mu_r_pp_values, mu_r: float, mset=None, size: str = "full", seed: int = 0, log=print,
                    mu_s_pp: float | None = None) -> dict:
    """The repose pot and the beaker with the roll test's μr on the steel and glass pairs and a lower
    particle–particle μr (and optionally particle–particle friction ``mu_s_pp``): the hypothesis that the
    pair no material test measured rolls and slides more freely."""
    mset = mset or load_measurements("seed_experiment")
    o = mset["repose_angle"]
    rows = []
    for v in mu_r_pp_values:
        m = model_with(mu_r, mu_s_pp, mu_r_pp=v)
        deg, wall_s = repose_deg(m, mset, size, seed)
        row = {"mu_r_pp": float(v), "mu_s_pp": m["particle_particle"].get("friction", 0.268),
               "repose_deg": deg, "repose_wall_s": wall_s, "beaker": beaker_check(m, mset, size=size, seed=seed)}
        rows.append(row)
        log(f"mu_r_pp {v:.4f}, mu_s_pp {row['mu_s_pp']:.3f}: repose {row['repose_deg']:.2f} deg "
            f"({row['repose_wall_s']:.0f} s), beaker "
            f"{row['beaker']['bulk_density']:.0f} kg/m3 (z {row['beaker']['z']:+.1f})")
    return {"size": size, "mu_r_steel_glass": mu_r, "repose_measured_deg": o.value, "repose_sigma_deg": o.uncertainty,
            "runs": rows}


def roll_calibration(mset=None, dem_check: bool = True) -> dict:
    """μr on steel from the roll test, with the angle and time uncertainties propagated.

    σ(μr)² = (∂μr/∂θ σθ)² + (∂μr/∂t σt)², derivatives by central differences of the exact inverse.
    The DEM check rolls the sphere with the fitted μr (``size="small"``: 0.1 m, extrapolated with the
    fitted constant acceleration, exact for the rigid-body theory).
    """
    mset = mset or load_measurements("seed_experiment")
    o = mset["rolling_time"]
    t, st = o.value, o.uncertainty
    length = float(o.setup["bar_length_mm"]) * 1e-3
    th = math.radians(float(o.setup["angle_deg"]))
    sth = math.radians(float(o.setup["angle_uncertainty_deg"]))
    flange = math.radians(float(o.setup.get("flange_angle_deg", 90.0)))

    def mu(t_, th_):
        return mu_r_from_rolling_time(t_, length, th_, flange)

    m0 = mu(t, th)
    d_th = 0.5 * (mu(t, th + sth) - mu(t, th - sth))
    d_t = 0.5 * (mu(t + st, th) - mu(t - st, th))
    out = {"mu_r": m0, "sigma_from_angle": abs(d_th), "sigma_from_time": abs(d_t),
           "sigma": math.hypot(d_th, d_t), "paper_mu_R": 2 * length / t**2 / (2 * 9.81 * math.cos(th)),
           "stopping_limit": math.tan(th) * math.cos(0.5 * (math.pi - flange))}
    if dem_check:
        t0 = time.perf_counter()
        setup = {**mset.apparatus(), **dict(o.setup)}
        res = EXPERIMENTS["rolling"](model_with(m0), setup, size="small")
        out["dem_rolling_time_s"] = res["rolling_time"]
        out["dem_wall_s"] = time.perf_counter() - t0
    return out


def repose_scan(mu_s_values, mu_r: float, mset=None, size: str = "full", seed: int = 0, log=print) -> dict:
    """Repose angle in the pot for each particle–particle friction; the μs that gives the measured angle.

    Every run: the pot of :func:`sweeps.studies.experiments.run_repose` (steel, diameter 30 d unless the set gives
    one), μr on every pair, the other parameters the paper's. The μs at the measured angle is interpolated
    linearly between the two bracketing runs (NaN if none brackets it); its σ is the measured angle's σ
    through the local slope.
    """
    mset = mset or load_measurements("seed_experiment")
    o = mset["repose_angle"]
    rows = []
    for mu_s in mu_s_values:
        deg, wall_s = repose_deg(model_with(mu_r, mu_s), mset, size, seed)
        rows.append({"mu_s_pp": float(mu_s), "repose_deg": deg, "wall_s": wall_s})
        log(f"repose: mu_s_pp {mu_s:.3f} -> {rows[-1]['repose_deg']:.2f} deg ({rows[-1]['wall_s']:.0f} s)")
    rows.sort(key=lambda r: r["mu_s_pp"])
    target, sig = o.value, o.uncertainty
    fit = {"mu_s_pp": math.nan, "sigma": math.nan}
    for lo, hi in zip(rows, rows[1:], strict=False):
        a0, a1 = lo["repose_deg"], hi["repose_deg"]
        if min(a0, a1) <= target <= max(a0, a1) and a1 != a0:
            slope = (a1 - a0) / (hi["mu_s_pp"] - lo["mu_s_pp"])
            fit = {"mu_s_pp": lo["mu_s_pp"] + (target - a0) / slope, "sigma": abs(sig / slope)}
            break
    return {"size": size, "mu_r": mu_r, "measured_deg": target, "sigma_deg": sig, "runs": rows, "fit": fit,
            "pot": "steel cylinder on a steel floor, diameter 30 d = 120 mm (ASSUMED: the study gives none)"}


def beaker_check(model: dict, mset=None, size: str = "full", seed: int = 0) -> dict:
    """Bulk density of the virtual beaker against the measured 2191.4 ± 21.9 kg/m³."""
    mset = mset or load_measurements("seed_experiment")
    o = mset["bulk_density"]
    setup = {**mset.apparatus(), **dict(o.setup)}
    t0 = time.perf_counter()
    res = EXPERIMENTS["beaker"](model, setup, size=size, seed=seed)
    rho = res["bulk_density"]
    return {"size": size, "bulk_density": rho, "packing_fraction": rho / float(mset.particles["density"]),
            "measured": o.value, "sigma": o.uncertainty, "z": (rho - o.value) / o.uncertainty,
            "wall_s": time.perf_counter() - t0}


def tape_gaps(mset, g) -> dict[str, TapeGap]:
    """Table 3's tape positions, each in the x-window of its named gap (tube surface to tube or wall)."""
    boxes = geo.velocity_areas(g)
    out = {}
    for a in AREAS:
        raw = mset[f"v_{a}_wall"].raw
        out[a] = TapeGap(a, float(raw["L1_mm"]) * 1e-3, float(raw["L2_mm"]) * 1e-3, boxes[a].x0, boxes[a].x1)
    return out


def run_tracks(run_dir, mset=None, lag_s: float = 0.1, n_tracks: int = 400, seed: int = 0,
               n_paths: int = 6, t_from: float | None = None) -> dict:
    """The camera operator on one run's glass-layer tracks, over its steady window.

    For every Table 3 gap: the direct tracks (L1 to L2 inside the recording), the stitched tracks
    (displacements over ``lag_s`` drawn per 4 mm cell) and, as a check of the stitching where both exist,
    direct and stitched tracks over a short tape distance from the same L1 (a third of what the box
    velocity covers in the recorded window). ``t_from`` overrides the start of the window (default: the
    run's detected steady start), for runs whose upper bed is still starting to move after the outlet flow
    has settled.
    """
    run_dir = Path(run_dir)
    mset = mset or load_measurements("seed_experiment")
    summary = json.loads((run_dir / "summary.json").read_text())
    # the geometry the run was made with (a preset or a TOML path, with its outlet override)
    cfg = load_config(run_dir / "config.toml")
    g = cfg.exchanger()
    if t_from is None:
        st = summary["steady"]
        t_from = st["start_s"] if st.get("detected") else summary["discharge"]["opened_at_s"]
    rec = read_tracks(run_dir / "tracks.bin")
    rec = glass_layer(rec[rec["t_s"] >= t_from - 1e-9])
    times = sample_times(rec)
    if len(times) < 3:
        raise ValueError(f"{run_dir}: only {len(times)} track samples in the steady window")
    dt = float(np.median(np.diff(times)))
    lag = max(1, int(round(lag_s / dt)))
    pool = displacement_pool(rec, lag=lag)
    window = float(times[-1] - times[0])
    out = {"run": str(run_dir), "geometry": Path(cfg.run.geometry).stem, "t_from_s": float(t_from),
           "window_s": window, "samples": int(len(times)),
           "lag_s": lag * dt, "pool": len(pool), "gaps": {}}
    out["field"] = velocity_field(pool, g)
    box = summary["steady"].get("area_velocity_mm_s", {})
    for a, gap in tape_gaps(mset, g).items():
        direct = direct_transits(rec, gap, g.height)
        st, paths = stitched_transits(pool, gap, g.height, n_tracks=n_tracks, seed=seed, return_paths=n_paths)
        v_box = box.get(a, {}).get("wall", {}).get("mean", float("nan"))
        dl = max(4e-3, v_box * 1e-3 * window / 3) if math.isfinite(v_box) else 4e-3
        short = TapeGap(a, gap.L1, gap.L1 + dl, gap.x0, gap.x1)
        sd, ss = direct_transits(rec, short, g.height), stitched_transits(pool, short, g.height, n_tracks, seed)
        out["gaps"][a] = {
            "L1_mm": gap.L1 * 1e3, "L2_mm": gap.L2 * 1e3, "x_mm": [gap.x0 * 1e3, gap.x1 * 1e3],
            "direct": summarise(direct, gap), "stitched": summarise(st, gap),
            "box_wall_mm_s": v_box, "box_bulk_mm_s": box.get(a, {}).get("bulk", {}).get("mean", float("nan")),
            "short_check": {"dL_mm": dl * 1e3, "direct": summarise(sd, short), "stitched": summarise(ss, short)},
            "paths_mm": [np.round(1e3 * p[:, 1:], 2).tolist() for p in paths],
        }
    return out


def velocity_field(pool, g, cell: float = 5e-3) -> dict:
    """Mean downward glass-layer velocity [mm/s] per x–z cell from the pool's displacements (NaN: empty)."""
    nx, nz = int(math.ceil(g.width / cell)), int(math.ceil(g.height / cell))
    ix = np.clip((pool.x / cell).astype(int), 0, nx - 1)
    iz = np.clip((pool.z / cell).astype(int), 0, nz - 1)
    k = ix * nz + iz
    n = np.bincount(k, minlength=nx * nz)
    v = np.bincount(k, weights=-1e3 * pool.dz / pool.dt, minlength=nx * nz)
    with np.errstate(invalid="ignore", divide="ignore"):
        f = np.where(n >= 3, v / np.maximum(n, 1), np.nan).reshape(nx, nz)
    return {"cell_mm": cell * 1e3, "z0_mm": 0.0, "z1_mm": nz * cell * 1e3,
            "v_mm_s": [[None if not math.isfinite(x) else round(float(x), 3) for x in col] for col in f]}


def realisations(values) -> dict:
    """Mean over realisations and their sample standard deviation (NaN for one)."""
    v = np.asarray([x for x in values if x is not None and math.isfinite(x)], float)
    if len(v) == 0:
        return {"mean": float("nan"), "sd": float("nan"), "n": 0}
    return {"mean": float(v.mean()), "sd": float(v.std(ddof=1)) if len(v) > 1 else float("nan"), "n": int(len(v))}


def window_summary(run_dir, t_from: float) -> dict:
    """The run's summary with its steady statistics recomputed over t ≥ ``t_from`` from timeseries.csv.

    The detected (MSER-5) window is kept as ``steady_mser``; ``steady`` holds the batch means ± standard
    errors of the same quantities over the later window, for runs whose outlet flow settles before the
    upper bed has started to move.
    """
    import csv

    from sweeps.sensors import batch_mean

    run_dir = Path(run_dir)
    summary = json.loads((run_dir / "summary.json").read_text())
    with (run_dir / "timeseries.csv").open() as fh:
        rows = [r for r in csv.DictReader(fh) if r["phase"] == "discharge" and float(r["t_s"]) >= t_from - 1e-9]
    if len(rows) < 2:
        raise ValueError(f"{run_dir}: {len(rows)} discharge samples at t >= {t_from} s")

    def bm(key):
        m, e, _ = batch_mean([float(r[key]) for r in rows])
        return {"mean": m, "stderr": e}

    st = {"detected": True, "start_s": float(rows[0]["t_s"]), "end_s": float(rows[-1]["t_s"]), "samples": len(rows),
          "window": f"t >= {t_from} s", "mass_flow_gps": bm("mass_flow_gps"), "particles": bm("n_particles"),
          "stagnant_fraction": bm("stagnant_fraction"),
          "area_velocity_mm_s": {a: {layer: bm(f"v_{a}_{layer}_mm_s") for layer in ("wall", "bulk")} for a in AREAS}}
    summary["steady_mser"], summary["steady"] = summary["steady"], st
    return summary


def continued(t0: float, base_run, cand_runs, table_rows: list[dict], lag_s: float = 0.1,
              case: str = "tdem calibrated") -> dict:
    """Candidates continued from one calibrated state, scored on the real data's residuals.

    Each run (baseline and candidates, folders of ``tdem run`` with ``start_from`` the same checkpoint and
    tracks recorded) gives, over t >= t0: the mass flow's paired difference to the baseline
    (:func:`sweeps.studies.continuations.paired`) and the camera operator's stitched track mean per gap
    (:func:`run_tracks`). A candidate's shift of an area velocity is its track mean minus the baseline's,
    of the mass flow its paired difference. :func:`sweeps.studies.continuations.score` applies each shift,
    and each sum of two, to the prediction of the table's ``case`` (the set the runs continue; tracks;
    ``table_rows`` as in ``table.json``) against the measurements.
    """
    from sweeps.studies.continuations import changed_keys, paired, score

    base_run, cand_runs = Path(base_run), [Path(c) for c in cand_runs]
    base_cfg = load_config(base_run / "config.toml")
    params = {c.name: changed_keys(base_cfg, load_config(c / "config.toml")) for c in cand_runs}
    cmp = paired(t0, base_run / "timeseries.csv", [c / "timeseries.csv" for c in cand_runs])
    tracks = {r.name: run_tracks(r, lag_s=lag_s, t_from=t0) for r in [base_run, *cand_runs]}
    track_mean = {k: {a: g["stitched"]["v_mean_mm_s"] for a, g in t["gaps"].items()} for k, t in tracks.items()}
    shifts, cands = {}, {}
    for c in cand_runs:
        pd = cmp["candidates"][str(c / "timeseries.csv")]["paired_difference"]
        sh = {"mass_flow": pd["mass_flow_gps"][0]}
        sh.update({f"v_{a}_wall": track_mean[c.name][a] - track_mean[base_run.name][a] for a in "abcd"})
        shifts[c.name] = sh
        cands[c.name] = {"changes": list(params[c.name]),
                         "intervals": cmp["candidates"][str(c / "timeseries.csv")]["intervals"],
                         "box_paired_difference": pd, "track_mean_mm_s": track_mean[c.name], "shift": sh}
    rows = {r["name"]: r for r in table_rows}
    cal, meas = {}, {}
    for name in ("mass_flow", "v_a_wall", "v_b_wall", "v_c_wall", "v_d_wall"):
        entries = rows[name]["cases"][case]
        e = next((x for x in entries if x["kind"] == "tracks"), entries[0])
        cal[name], meas[name] = (e["value"], e["sigma_pred"]), tuple(rows[name]["measured"])
    return {"t_from_s": t0, "baseline": base_run.name, "case": case, "baseline_box_means": cmp["baseline_means"],
            "baseline_track_mean_mm_s": track_mean[base_run.name], "candidates": cands,
            "calibrated": cal, "measured": meas, "scores": score(cal, meas, shifts, params=params)}


def _write(obj, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(obj, indent=2))


def _step_materials(argv: list[str], out: Path) -> None:
    size = argv[2] if len(argv) > 2 else "full"
    roll = roll_calibration()
    res = {"roll": roll}
    _write(res, out / f"materials_{size}.json")
    print(json.dumps(roll, indent=2))
    res["repose"] = repose_scan([0.268, 0.15, 0.08], roll["mu_r"], size=size)
    _write(res, out / f"materials_{size}.json")
    mu_s = res["repose"]["fit"]["mu_s_pp"]
    res["beaker"] = {"paper": beaker_check(model_with(0.001), size=size),
                     "calibrated": beaker_check(model_with(roll["mu_r"], mu_s if math.isfinite(mu_s) else None),
                                                size=size)}
    _write(res, out / f"materials_{size}.json")


def _step_beaker(argv: list[str], out: Path) -> None:
    # the beaker check alone: the calibrated set (μr of the roll test) on two fills, the paper's on one
    size = argv[2] if len(argv) > 2 else "full"
    mu_r = roll_calibration(dem_check=False)["mu_r"]
    res = {"mu_r": mu_r, "calibrated": [], "paper": []}
    for seed in (0, 1):
        res["calibrated"].append(beaker_check(model_with(mu_r), size=size, seed=seed))
        _write(res, out / f"beaker_{size}.json")
        print("calibrated", seed, res["calibrated"][-1])
    res["paper"].append(beaker_check(model_with(0.001), size=size, seed=0))
    _write(res, out / f"beaker_{size}.json")
    print("paper", res["paper"][-1])


def _step_pp_rolling(argv: list[str], out: Path) -> None:
    # python -m sweeps.studies.seed_study pp_rolling OUT_DIR [full|small] [MU_R_PP,...] [MU_S_PP]
    size = argv[2] if len(argv) > 2 else "full"
    values = [float(x) for x in argv[3].split(",")] if len(argv) > 3 else [0.01, 0.003]
    mu_s_pp = float(argv[4]) if len(argv) > 4 else None
    mu_r = roll_calibration(dem_check=False)["mu_r"]
    tag = "" if mu_s_pp is None else f"_mus{mu_s_pp:g}"
    res = None
    for v in values:  # written after each value: a long scan keeps what it finished
        one = pp_rolling_scan([v], mu_r, size=size, mu_s_pp=mu_s_pp)
        res = one if res is None else {**res, "runs": res["runs"] + one["runs"]}
        _write(res, out / f"pp_rolling_{size}{tag}.json")


def _step_continued(argv: list[str], out: Path) -> None:
    # python -m sweeps.studies.seed_study continued OUT_JSON T0 BASE_RUN CAND_RUN... [--case NAME]
    # (the table of the report, table.json, in OUT_JSON's folder or the one above; NAME: its case that
    # the runs continue, default "tdem calibrated")
    t0, runs, case = float(argv[2]), argv[3:], "tdem calibrated"
    if "--case" in runs:
        i = runs.index("--case")
        case, runs = runs[i + 1], runs[:i] + runs[i + 2:]
    table = next(p for p in (out.parent / "table.json", out.parent.parent / "table.json") if p.exists())
    res = continued(t0, runs[0], runs[1:], json.loads(table.read_text()), case=case)
    _write(res, out)
    for r in res["scores"]:
        zs = "  ".join(f"{k} {v:+.1f}" for k, v in r["z"].items())
        print(f"{r['candidate']:>24}  chi2 {r['chi2']:7.1f}  {zs}")


def _step_tracks(argv: list[str], out: Path) -> None:
    runs, t_from, lags = argv[2:], None, (0.1, 0.25)
    if "--from" in runs:
        i = runs.index("--from")
        t_from, runs = float(runs[i + 1]), runs[:i] + runs[i + 2:]
    if "--lags" in runs:
        i = runs.index("--lags")
        lags, runs = tuple(float(x) for x in runs[i + 1].split(",")), runs[:i] + runs[i + 2:]
    for run in runs:
        for k, lag in enumerate(lags):
            res = run_tracks(run, lag_s=lag, t_from=t_from)
            tag = "" if k == 0 else f"_lag{lag:g}"
            _write(res, out / f"tracks_{Path(run).name}{tag}.json")
            for a, r in res["gaps"].items():
                print(Path(run).name, lag, a, r["direct"], r["stitched"], r["box_wall_mm_s"])


def _step_window(argv: list[str], out: Path) -> None:
    t_from = float(argv[2])
    for run in argv[3:]:
        _write(window_summary(run, t_from), out / f"summary_{Path(run).name}.json")


def _step_report(argv: list[str], out: Path) -> None:
    from sweeps.studies import seed_report as rep

    assets = Path(argv[2]) if len(argv) > 2 else Path("assets/seed_study")
    res = rep.build(assets, out)
    print(res["table_md"])


#: the study's steps, by the name the command line gives
STEPS = {"materials": _step_materials, "beaker": _step_beaker, "pp_rolling": _step_pp_rolling,
         "continued": _step_continued, "tracks": _step_tracks, "window": _step_window, "report": _step_report}


def main(argv=None) -> None:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv:
        raise SystemExit("usage: python -m sweeps.studies.seed_study materials OUT_DIR [full|small]\n"
                         "       python -m sweeps.studies.seed_study beaker OUT_DIR [full|small]\n"
                         "       python -m sweeps.studies.seed_study pp_rolling OUT_DIR [full|small] [MU_R_PP,...] "
                         "[MU_S_PP]\n"
                         "       python -m sweeps.studies.seed_study continued OUT_JSON T0 BASE_RUN CAND_RUN...\n"
                         "       python -m sweeps.studies.seed_study tracks OUT_DIR RUN_DIR...\n"
                         "       python -m sweeps.studies.seed_study window OUT_DIR T_FROM RUN_DIR...\n"
                         "       python -m sweeps.studies.seed_study report FIG_DIR [ASSET_DIR]")
    step, out = argv[0], Path(argv[1])
    if step not in STEPS:
        raise SystemExit(f"unknown step {step!r}")
    STEPS[step](argv, out)


if __name__ == "__main__":
    main()
