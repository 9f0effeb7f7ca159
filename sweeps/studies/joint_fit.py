"""The joint calibration's analysis: what each campaign run gives, the emulators, the posterior, the table.

Observables (seven rows, the raw measurements of ``assets/data/seed_experiment.toml``):

* the rig's mass flow and the four tracked velocities (the camera operator, :func:`run_tracks`): a design
  point's *shift* is its continuation minus the baseline continuation from the same state (the flow as the
  paired mean over the sensor intervals, the tracks as the stitched track means), both over
  t ≥ :data:`WINDOW_FROM_S`; its prediction is the roll-test set's calibrated value over three fills
  (``assets/seed_study/table.json``, σ_ref its prediction σ) plus the emulated shift;
* the beaker's bulk density and the repose pot's angle, each run at every design point (absolute values).

Emulator: one :class:`sweeps.studies.gp_surface.GPSurface` per row over the five parameters scaled to
[−1, 1] by their priors (a plane plus an ARD squared-exponential process with a learned nugget).

Posterior over the uniform priors (:data:`sweeps.studies.joint.PRIORS`), on a scrambled Sobol sample of
:data:`POSTERIOR_SAMPLES` points, with the Gaussian likelihood

    −2 ln L(θ) = Σ_rows (m_r − μ_r(θ))² / s_r²(θ) + ln s_r²(θ),
    s_r² = σ_meas,r² + σ_ref,r² + v_emu,r(θ)  (rig rows),   σ_meas,r² + σ_noise,r² + v_emu,r(θ)  (material rows)

(σ_noise the nugget: one pot or beaker is one realisation). The best point is the sample of highest
posterior weight; χ² there is Σ z² with z = (μ_r − m_r)/s_r over the rig's five rows and over all seven.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from sweeps.studies import joint

ROWS = ("mass_flow", "v_a_wall", "v_b_wall", "v_c_wall", "v_d_wall", "bulk_density", "repose_angle")
RIG_ROWS = ROWS[:5]
#: the first 0.15 s of a continuation (3 sensor intervals) is its transient from the baseline's state
WINDOW_FROM_S = joint.T_STATE + 0.15
POSTERIOR_SAMPLES = 2**15
GROUPS = {"glass": ("glass_mu_s", "glass_mu_r"), "particle-particle": ("pp_mu_s", "pp_mu_r"),
          "steel": ("steel_mu_s",)}


def scaled(points: list[dict[str, float]]) -> np.ndarray:
    """Parameters scaled to [−1, 1] by their prior ranges."""
    lo = np.array([v[0] for v in joint.PRIORS.values()])
    hi = np.array([v[1] for v in joint.PRIORS.values()])
    x = np.array([[p[k] for k in joint.PRIORS] for p in points], float)
    return 2 * (x - lo) / (hi - lo) - 1


def collect(root: Path, lag_s: float = 0.1) -> dict:
    """Every finished run's observables (module doc), by point name."""
    from sweeps.studies.continuations import paired
    from sweeps.studies.seed_study import run_tracks

    root = Path(root)
    pts = joint.points(root)
    base = root / "runs" / "base"
    done = [n for n in pts if (root / "runs" / n / "summary.json").exists()]
    cmp = paired(WINDOW_FROM_S, base / "timeseries.csv", [root / "runs" / n / "timeseries.csv" for n in done])
    tr = {n: run_tracks(root / "runs" / n, lag_s=lag_s, t_from=WINDOW_FROM_S) for n in done}
    out = {}
    for n in pts:
        row: dict = {"params": pts[n]}
        if n in done:
            c = cmp["candidates"][str(root / "runs" / n / "timeseries.csv")]
            row["intervals"] = c["intervals"]
            row["mass_flow_gps"] = c["means"]["mass_flow_gps"]
            row["mass_flow_shift"] = c["paired_difference"]["mass_flow_gps"]
            row["flow_sample_sd"] = float(np.std(_flow(root / "runs" / n), ddof=1))
            row["stagnant_fraction"] = _stagnant(root / "runs" / n)
            row["tracks_mm_s"] = {a: g["stitched"]["v_mean_mm_s"] for a, g in tr[n]["gaps"].items()}
            row["track_sd_mm_s"] = {a: g["stitched"]["v_sd_mm_s"] for a, g in tr[n]["gaps"].items()}
        mat = root / "materials" / f"{n}.json"
        if mat.exists():
            m = json.loads(mat.read_text())
            row["repose_deg"], row["bulk_density"] = m["repose_deg"], m["beaker"]["bulk_density"]
        out[n] = row
    for n in done:
        out[n]["track_shift"] = {a: out[n]["tracks_mm_s"][a] - out["base"]["tracks_mm_s"][a] for a in "abcd"}
    return out


#: continuations of fill 13 (docs/seed_study.md, step 4): their paired shifts, scored like the campaign's
ARCHIVED_CONTINUATIONS = "assets/seed_study/continued/s13_t2.65.json"
#: material tests run before the campaign with the same procedure and seed (μs, μr between particles)
ARCHIVED_MATERIALS = ("assets/seed_study/pp_rolling_full.json", "assets/seed_study/pp_rolling_full_mus0.1.json")
_KEY_OF = {v[2]: k for k, v in joint.PRIORS.items()}


def archived(assets: Path = Path(".")) -> dict:
    """The nodes of earlier runs: fill 13's continuations (one or two parameters changed from the roll-test
    set, window t ≥ 2.65 s of a 0.6 s continuation, as the campaign's) and the particle–particle scans of the
    repose pot and the beaker (glass and steel at the roll-test set)."""
    from sweeps.config import load_config

    out = {}
    cont = json.loads((assets / ARCHIVED_CONTINUATIONS).read_text())
    for name, c in cont["candidates"].items():
        cfg = load_config(assets / f"assets/seed_study/continued/config_{name}_s13.toml").to_dict()["model"]
        params = dict(joint.BASELINE)
        for key in c["changes"]:
            pair, k = key.split(".")
            params[_KEY_OF[key]] = float(cfg[pair][k])
        sh = c["shift"]
        out[f"s13_{name}"] = {"params": params, "source": ARCHIVED_CONTINUATIONS,
                              "mass_flow_shift": (sh["mass_flow"], c["box_paired_difference"]["mass_flow_gps"][1]),
                              "track_shift": {a: sh[f"v_{a}_wall"] for a in "abcd"}}
    for path in ARCHIVED_MATERIALS:
        for r in json.loads((assets / path).read_text())["runs"]:
            params = dict(joint.BASELINE, pp_mu_r=float(r["mu_r_pp"]), pp_mu_s=float(r.get("mu_s_pp", 0.268)))
            name = f"mat_pp_{params['pp_mu_s']:.3f}_{params['pp_mu_r']:.4f}"
            out[name] = {"params": params, "source": path, "repose_deg": r["repose_deg"],
                         "bulk_density": r["beaker"]["bulk_density"]}
    return out


def _stagnant(run: Path) -> dict:
    """Mean and largest share of the glass layer standing still (sensor intervals at t ≥ the window)."""
    import csv

    with (run / "timeseries.csv").open() as fh:
        v = [float(r["stagnant_fraction"]) for r in csv.DictReader(fh) if float(r["t_s"]) >= WINDOW_FROM_S - 1e-9]
    return {"mean": float(np.mean(v)), "max": float(np.max(v))}


def as_run(data: dict, ref: dict, meas: dict, emus: dict) -> list[dict]:
    """Every node with the rig's rows scored as it ran (the reference plus its own shifts, σ_meas ⊕ σ_ref,
    no emulator term) and, where it has them, its material tests (σ_meas ⊕ the nugget), best first."""
    out = []
    for n, r in data.items():
        if "track_shift" not in r:
            continue
        z = {k: (ref[k][0] + _value(r, k) - meas[k][0]) / math.hypot(meas[k][1], ref[k][1]) for k in RIG_ROWS}
        if "bulk_density" in r:
            z.update({k: (_value(r, k) - meas[k][0]) / math.hypot(meas[k][1], math.sqrt(emus[k].noise_var))
                      for k in ("bulk_density", "repose_angle")})
        out.append({"node": n, "params": r["params"], "z": z, "chi2_rig": float(sum(z[k] ** 2 for k in RIG_ROWS)),
                    "chi2_all": float(sum(v * v for v in z.values())) if len(z) == len(ROWS) else float("nan")})
    return sorted(out, key=lambda x: x["chi2_rig"])


def arching(data: dict) -> dict:
    """Intermittency against the particle–particle rolling resistance over the campaign's continuations:
    each run's sd of the 0.05 s flow samples and its largest stagnant share, with Spearman's ρ."""
    from scipy.stats import spearmanr

    runs = [(r["params"]["pp_mu_r"], r["flow_sample_sd"], r["stagnant_fraction"]["max"])
            for r in data.values() if "flow_sample_sd" in r]
    x, sd, stag = (np.array(c) for c in zip(*runs, strict=True))
    return {"runs": len(runs), "pp_mu_r": x.tolist(), "flow_sample_sd": sd.tolist(), "stagnant_max": stag.tolist(),
            "spearman_sd": float(spearmanr(x, sd).statistic), "spearman_stagnant": float(spearmanr(x, stag).statistic)}


def track_ratios(data: dict, meas: dict, assets: Path = Path(".")) -> dict:
    """The ratios v_c/v_a and v_b/v_d of the tracked velocities at every node, against the measured ones.

    c and d are the gaps between a tube and the steel side wall, a and b the gaps between tubes: what moves
    one against the other is where the tubes stand, so a ratio that no contact set brings to the
    measurement points at the layout. Archived continuations give their baseline's tracks plus their shift."""
    cont = json.loads((assets / ARCHIVED_CONTINUATIONS).read_text())
    base13 = cont["baseline_track_mean_mm_s"]
    nodes = {}
    for n, r in data.items():
        if "tracks_mm_s" in r:
            t = r["tracks_mm_s"]
        elif "track_shift" in r and n.startswith("s13_"):
            t = {a: base13[a] + r["track_shift"][a] for a in "abcd"}
        else:
            continue
        nodes[n] = {"c/a": t["c"] / t["a"], "b/d": t["b"] / t["d"]}

    def ratio(x, y):
        v = meas[x][0] / meas[y][0]
        return v, v * math.hypot(meas[x][1] / meas[x][0], meas[y][1] / meas[y][0])

    out = {"measured": {"c/a": ratio("v_c_wall", "v_a_wall"), "b/d": ratio("v_b_wall", "v_d_wall")},
           "nodes": nodes}
    for k in ("c/a", "b/d"):
        v = [x[k] for x in nodes.values()]
        out[k] = {"min": float(min(v)), "max": float(max(v)), "n": len(v)}
    return out


def _flow(run: Path) -> np.ndarray:
    from sweeps.studies.continuations import read_series

    return read_series(run / "timeseries.csv", WINDOW_FROM_S)["mass_flow_gps"]


def reference(table_rows: list[dict], case: str = "tdem calibrated") -> dict[str, tuple[float, float]]:
    """The roll-test set's calibrated prediction of the rig's rows: (value, σ_pred), tracks where given."""
    rows = {r["name"]: r for r in table_rows}
    out = {}
    for name in RIG_ROWS:
        entries = rows[name]["cases"][case]
        e = next((x for x in entries if x["kind"] == "tracks"), entries[0])
        out[name] = (e["value"], e["sigma_pred"])
    return out


def measured(mset) -> dict[str, tuple[float, float]]:
    """The seven rows' measurements (value, σ), the angle in degrees."""
    out = {}
    for name in ROWS:
        o = mset[name]
        v, s = float(o.value), float(o.uncertainty)
        out[name] = (math.degrees(v), math.degrees(s)) if name == "repose_angle" and v < 1.0 else (v, s)
    return out


def targets(data: dict) -> dict[str, tuple[list[str], np.ndarray]]:
    """Per row: the points that give it and their values (shifts for the rig's rows)."""
    out = {}
    for row in ROWS:
        names = [n for n, r in data.items() if _has(r, row)]
        out[row] = (names, np.array([_value(data[n], row) for n in names], float))
    return out


def _value(r: dict, row: str) -> float:
    if row == "mass_flow":
        return r["mass_flow_shift"][0]
    if row in ("bulk_density", "repose_angle"):
        return r["bulk_density" if row == "bulk_density" else "repose_deg"]
    return r["track_shift"][row[2]]


def _has(r: dict, row: str) -> bool:
    return ("bulk_density" in r) if row in ("bulk_density", "repose_angle") else ("track_shift" in r)


def emulators(data: dict) -> dict:
    """One GP surface per row over the points that give it."""
    from sweeps.studies.gp_surface import GPSurface

    out = {}
    for row, (names, y) in targets(data).items():
        x = scaled([data[n]["params"] for n in names])
        out[row] = GPSurface(x, y, replicate=np.array([n == "base" for n in names]))
    return out


def predict(emus: dict, ref: dict, theta: np.ndarray) -> tuple[dict, dict]:
    """Per row, the predicted mean and the prediction variance (reference or nugget ⊕ emulator) at scaled θ."""
    mean, var = {}, {}
    for row, e in emus.items():
        m, v = e.predict(theta)
        if row in RIG_ROWS:
            mean[row], var[row] = ref[row][0] + m, ref[row][1] ** 2 + v
        else:
            mean[row], var[row] = m, e.noise_var + v
    return mean, var


def posterior(emus: dict, ref: dict, meas: dict, rows=ROWS, fixed: dict | None = None,
              n: int = POSTERIOR_SAMPLES, seed: int = 0) -> dict:
    """Posterior weights on a Sobol sample of the priors (``fixed``: parameters held at a value)."""
    from scipy.stats import qmc

    names = list(joint.PRIORS)
    u = qmc.Sobol(d=len(names), scramble=True, seed=seed).random(n)
    theta = 2 * u - 1
    for k, v in (fixed or {}).items():
        lo, hi, _ = joint.PRIORS[k]
        theta[:, names.index(k)] = 2 * (v - lo) / (hi - lo) - 1
    mean, var = predict(emus, ref, theta)
    m2 = np.zeros(n)
    for r in rows:
        s2 = var[r] + meas[r][1] ** 2
        m2 += (meas[r][0] - mean[r]) ** 2 / s2 + np.log(s2)
    w = np.exp(-0.5 * (m2 - m2.min()))
    w /= w.sum()
    return {"theta": theta, "weights": w, "mean": mean, "var": var, "m2": m2, "rows": list(rows)}


def unscale(theta: np.ndarray) -> dict[str, np.ndarray]:
    return {k: lo + (hi - lo) * (theta[..., i] + 1) / 2 for i, (k, (lo, hi, _)) in enumerate(joint.PRIORS.items())}


def _quantile(x: np.ndarray, w: np.ndarray, q: float) -> float:
    i = np.argsort(x)
    c = np.cumsum(w[i])
    return float(x[i][np.searchsorted(c, q)])


def summarise(post: dict, meas: dict) -> dict:
    """Parameter means, 90 % intervals and the best point; the table at the best point and the
    posterior-predictive mean and sd of every row; χ² over the rig's rows and all rows at the best point."""
    w, th = post["weights"], post["theta"]
    p = unscale(th)
    best = int(np.argmax(w))
    params = {k: {"mean": float(w @ v), "sd": float(math.sqrt(max(w @ v**2 - (w @ v) ** 2, 0.0))),
                  "q05": _quantile(v, w, 0.05), "q95": _quantile(v, w, 0.95), "best": float(v[best])}
              for k, v in p.items()}
    table = {}
    for r in ROWS:
        m, v = post["mean"][r], post["var"][r]
        pm = float(w @ m)
        psd = math.sqrt(max(float(w @ (v + m**2)) - pm**2, 0.0))
        s = math.sqrt(v[best] + meas[r][1] ** 2)
        table[r] = {"measured": meas[r], "best": float(m[best]), "best_sigma_pred": float(math.sqrt(v[best])),
                    "z_best": float((m[best] - meas[r][0]) / s), "predictive_mean": pm, "predictive_sd": psd,
                    "z_predictive": float((pm - meas[r][0]) / math.hypot(psd, meas[r][1]))}
    chi2 = {"rig": float(sum(table[r]["z_best"] ** 2 for r in RIG_ROWS)),
            "all": float(sum(table[r]["z_best"] ** 2 for r in ROWS))}
    ess = float(1.0 / np.sum(w**2))
    return {"rows": post["rows"], "params": params, "table": table, "chi2_best": chi2,
            "effective_samples": ess}


def group_gain(emus: dict, ref: dict, meas: dict) -> dict:
    """χ² over the rig's rows at the best point when only one parameter group varies (others at the
    roll-test set's values), against the roll-test set itself."""
    out = {}
    base = {k: v for k, v in joint.BASELINE.items()}
    for g, members in GROUPS.items():
        fixed = {k: v for k, v in base.items() if k not in members}
        post = posterior(emus, ref, meas, rows=RIG_ROWS, fixed=fixed)
        s = summarise(post, meas)
        out[g] = {"chi2_rig": s["chi2_best"]["rig"], "best": {k: s["params"][k]["best"] for k in members}}
    return out


def baseline_chi2(emus: dict, ref: dict, meas: dict) -> dict:
    """χ² of the roll-test set itself through the emulators (rig rows and all rows), the check against 63.6."""
    post = posterior(emus, ref, meas, n=1, fixed=dict(joint.BASELINE))
    z = {r: float((post["mean"][r][0] - meas[r][0]) / math.sqrt(post["var"][r][0] + meas[r][1] ** 2)) for r in ROWS}
    return {"rig": sum(z[r] ** 2 for r in RIG_ROWS), "all": sum(v * v for v in z.values()), "z": z}


def analyse(root: Path, table_json: Path = Path("assets/seed_study/table.json"), with_archive: bool = True) -> dict:
    """The campaign's result: data, emulators' summaries, the posterior over all rows and over the rig's
    rows alone, each group's gain, and the roll-test set's χ² through the emulators. ``with_archive`` adds
    the earlier runs' nodes (:func:`archived`); the posterior without them is reported beside."""
    from sweeps.studies.data import load_measurements

    data = collect(root)
    ref = reference(json.loads(Path(table_json).read_text()))
    meas = measured(load_measurements("seed_experiment"))
    nodes = {**data, **archived()} if with_archive else data
    emus = emulators(nodes)
    out = {"data": nodes, "reference": ref, "measured": meas,
           "emulators": {r: e.summary() for r, e in emus.items()},
           "roll_test_set": baseline_chi2(emus, ref, meas),
           "all_rows": summarise(posterior(emus, ref, meas), meas),
           "rig_rows": summarise(posterior(emus, ref, meas, rows=RIG_ROWS), meas),
           "groups": group_gain(emus, ref, meas), "arching": arching(data),
           "track_ratios": track_ratios(nodes, meas), "as_run": as_run(nodes, ref, meas, emus)}
    if with_archive:
        try:
            plain = emulators(data)
        except ValueError as e:  # too few campaign nodes yet for a surface of their own
            out["campaign_only"] = {"error": str(e)}
        else:
            out["campaign_only"] = {"all_rows": summarise(posterior(plain, ref, meas), meas),
                                    "rig_rows": summarise(posterior(plain, ref, meas, rows=RIG_ROWS), meas)}
    return out


#: the emulators' predictions at each round's points, recorded when the round is set (before they run)
PREDICTED = "rounds_predicted.json"
#: the fresh fills' window, as the roll-test set's fills (docs/seed_study.md): 1 s after the opening
FRESH_FROM_S = 1.5


def check(root: Path, result: dict, lag_s: float = 0.1) -> dict:
    """The rounds' points as run, against the predictions made for them before they ran, and the fresh fills.

    * ``rounds``: each round's point (a continuation from the campaign's state and the material tests): the
      rig's rows as the reference plus its paired shifts, z against the measurement with σ_meas ⊕ σ_ref
      (rig) or σ_meas ⊕ the nugget (materials), no emulator term; and ``z_emulator``, its distance from the
      prediction recorded when the round was set (:data:`PREDICTED`);
    * ``fresh``: the fresh fills at ``best.json``'s point (:func:`fresh_rows`), with the material tests of
      the round that chose it.
    """
    root = Path(root)
    meas = {k: tuple(v) for k, v in result["measured"].items()}
    ref = {k: tuple(v) for k, v in result["reference"].items()}
    out: dict = {}
    runs = root / "runs"
    path = root / PREDICTED
    predicted = json.loads(path.read_text()) if path.exists() else {}
    mats_noise = {r: result["emulators"][r]["noise_sd"] for r in ("bulk_density", "repose_angle")}
    out["rounds"] = {}
    for name, pred in predicted.items():
        row = result["data"].get(name, {})
        if "track_shift" not in row:
            continue
        rows = {}
        for r in ROWS:
            if r in RIG_ROWS:
                v = ref[r][0] + _value(row, r)
                sig = ref[r][1]
            elif "bulk_density" in row:
                v, sig = _value(row, r), mats_noise[r]
            else:
                continue
            rows[r] = {"value": v, "predicted": pred[r][0], "predicted_sd": pred[r][1],
                       "z": (v - meas[r][0]) / math.hypot(meas[r][1], sig),
                       "z_emulator": (v - pred[r][0]) / math.hypot(pred[r][1], sig)}
        out["rounds"][name] = {"params": row["params"], "rows": rows,
                               "chi2": {"rig": float(sum(rows[r]["z"] ** 2 for r in RIG_ROWS)),
                                        "all": float(sum(x["z"] ** 2 for x in rows.values())), "rows": len(rows)}}
    fresh = sorted(p for p in runs.glob("best_fill_s*") if (p / "summary.json").exists())
    if fresh:
        out["fresh"] = fresh_rows(fresh, meas, lag_s=lag_s)
    if "fresh" in out and out["rounds"]:  # the fresh fills' point is a round's: its material tests
        mat = next((v["rows"] for v in out["rounds"].values()
                    if v["params"] == joint.best_point(root) and "bulk_density" in v["rows"]), {})
        z = {r: out["fresh"]["rows"][r]["z"] for r in RIG_ROWS}
        z.update({r: mat[r]["z"] for r in ("bulk_density", "repose_angle") if r in mat})
        out["fresh"]["chi2"] = {"rig": float(sum(z[r] ** 2 for r in RIG_ROWS)),
                                "all": float(sum(v**2 for v in z.values())), "rows": len(z)}
    return out


def fresh_rows(runs: list[Path], meas: dict, spread: dict | None = None, lag_s: float = 0.1) -> dict:
    """The rig's rows of fresh fills over t ≥ :data:`FRESH_FROM_S`: per fill the mass flow, the stitched track
    means and the bulk density after the fill; their mean, the spread between fills, and z of the mean with
    σ_pred = sd/√n ⊕ the one-track sd (tracks). ``spread`` gives the between-fill sd per row to use where
    the fills are too few to show their own (one fill)."""
    from sweeps.studies.seed_study import run_tracks, window_summary

    per = []
    for f in runs:
        w = window_summary(f, FRESH_FROM_S)
        g = run_tracks(f, lag_s=lag_s, t_from=FRESH_FROM_S)["gaps"]
        per.append({"run": f.name, "mass_flow": w["steady"]["mass_flow_gps"]["mean"],
                    "bulk_density_after_fill": w["fill"]["bulk_density_kg_m3"],
                    "tracks": {a: g[a]["stitched"]["v_mean_mm_s"] for a in "abcd"},
                    "track_sd": {a: g[a]["stitched"]["v_sd_mm_s"] for a in "abcd"}})
    n = len(per)
    rows = {}
    for r in RIG_ROWS:
        vals = np.array([p["mass_flow"] if r == "mass_flow" else p["tracks"][r[2]] for p in per])
        sd = float(vals.std(ddof=1)) if n > 1 else float("nan")
        between = sd if n > 1 else (spread or {}).get(r, 0.0)
        one = 0.0 if r == "mass_flow" else float(np.mean([p["track_sd"][r[2]] for p in per]))
        sig = math.sqrt(one**2 + between**2 / n)
        rows[r] = {"values": vals.tolist(), "mean": float(vals.mean()), "sd": sd, "sigma_pred": sig,
                   "z": float((vals.mean() - meas[r][0]) / math.hypot(meas[r][1], sig))}
    return {"fills": per, "rows": rows, "bulk_density_after_fill": [p["bulk_density_after_fill"] for p in per],
            "chi2_rig": float(sum(rows[r]["z"] ** 2 for r in RIG_ROWS))}


def layout(root: Path, result: dict, table_rows: list[dict]) -> dict:
    """Each layout fill scored on the rig's rows beside the roll-test set's fills in the standard layout,
    with the between-fill spread of those fills (the headline table's sd) for a single fill."""
    meas = {k: tuple(v) for k, v in result["measured"].items()}
    rows = {r["name"]: r for r in table_rows}
    spread = {}
    for r in RIG_ROWS:
        e = rows[r]["cases"]["tdem calibrated"]
        spread[r] = next((x for x in e if x["kind"] == "tracks"), e[0])["sd"]
    out = {}
    for name in joint.LAYOUTS:
        run = Path(root) / "runs" / f"layout_{name}"
        if (run / "summary.json").exists():
            out[name] = fresh_rows([run], meas, spread=spread)
    return out


def plot(result: dict, fig_dir: Path) -> list[Path]:
    """The posterior's marginals (all rows, rig rows) and the z of every row for the roll-test set, the best
    point and the posterior predictive."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    fig, axes = plt.subplots(1, len(joint.PRIORS), figsize=(3.0 * len(joint.PRIORS), 2.6))
    for ax, k in zip(axes, joint.PRIORS, strict=True):
        lo, hi, _ = joint.PRIORS[k]
        for key, colour in (("all_rows", "C0"), ("rig_rows", "C1")):
            q = result[key]["params"][k]
            ax.errorbar([q["mean"]], [0.6 if key == "all_rows" else 0.4],
                        xerr=[[q["mean"] - q["q05"]], [q["q95"] - q["mean"]]], fmt="o", color=colour,
                        label="all seven rows" if key == "all_rows" else "rig rows only")
            ax.plot([q["best"]], [0.6 if key == "all_rows" else 0.4], "x", color="k")
        ax.axvline(joint.BASELINE[k], color="0.5", ls=":", label="roll-test set")
        ax.set_xlim(lo, hi)
        ax.set_ylim(0, 1)
        ax.set_yticks([])
        ax.set_xlabel(k)
    axes[0].legend(fontsize=7, loc="upper left")
    fig.suptitle("posterior mean and 90 % interval (x: best point)", fontsize=9)
    fig.tight_layout()
    paths.append(fig_dir / "seed_joint_posterior.png")
    fig.savefig(paths[-1], dpi=120)
    plt.close(fig)

    tab = result["all_rows"]["table"]
    series = [("roll-test set", result["roll_test_set"]["z"]),
              ("best point, emulated", {r: tab[r]["z_best"] for r in ROWS}),
              ("posterior predictive", {r: tab[r]["z_predictive"] for r in ROWS})]
    chk = result.get("check", {})
    for name, rnd in chk.get("rounds", {}).items():
        series.append((f"{name}, as run", {r: v["z"] for r, v in rnd["rows"].items()}))
    if "fresh" in chk:
        series.append(("best, fresh fills", {r: chk["fresh"]["rows"][r]["z"] for r in RIG_ROWS}))
    fig, ax = plt.subplots(figsize=(8, 3.2))
    x = np.arange(len(ROWS))
    width = 0.8 / len(series)
    for i, (label, z) in enumerate(series):
        ax.bar(x - 0.4 + (i + 0.5) * width, [z.get(r, np.nan) for r in ROWS], width, label=label)
    ax.axhspan(-2, 2, color="0.9", zorder=0)
    ax.set_xticks(x, [r.replace("_wall", "") for r in ROWS], fontsize=8)
    ax.set_ylabel("z = (pred − meas)/σ")
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    paths.append(fig_dir / "seed_joint_z.png")
    fig.savefig(paths[-1], dpi=120)
    plt.close(fig)

    if "track_ratios" in result:
        paths.append(_ratio_plot(result, fig_dir / "seed_joint_ratios.png"))
    return paths


def _ratio_plot(result: dict, path: Path) -> Path:
    import matplotlib.pyplot as plt

    tr = result["track_ratios"]
    fig, ax = plt.subplots(figsize=(5, 4))
    nodes = tr["nodes"]
    ax.plot([v["c/a"] for v in nodes.values()], [v["b/d"] for v in nodes.values()], "o", color="C0", ms=4,
            label=f"contact sets, standard layout ({len(nodes)})")
    base = nodes.get("base")
    if base:
        ax.plot([base["c/a"]], [base["b/d"]], "s", color="k", label="roll-test set")
    for i, (name, lay) in enumerate(result.get("layout", {}).items()):
        t = lay["fills"][0]["tracks"]
        ax.plot([t["c"] / t["a"]], [t["b"] / t["d"]], "^", color=f"C{i + 1}", ms=8, label=f"layout {name}")
    m = tr["measured"]
    ax.errorbar([m["c/a"][0]], [m["b/d"][0]], xerr=[m["c/a"][1]], yerr=[m["b/d"][1]], fmt="*", color="r", ms=12,
                label="measured")
    ax.set_xlabel("v_c / v_a (tracks)")
    ax.set_ylabel("v_b / v_d (tracks)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def markdown(result: dict) -> str:
    """The result's tables in Markdown (docs/seed_study.md): the nodes, the posterior, the predictive table,
    the rounds as run, the fresh fills, the ratios."""
    lines = []
    names = list(joint.PRIORS)
    lines += ["| run | " + " | ".join(names) + " | flow [g/s] | Δflow | a | b | c | d [mm/s, tracks] | repose [°] "
              "| beaker [kg/m³] |", "|" + "---|" * (len(names) + 9)]
    for n, r in result["data"].items():
        if "tracks_mm_s" not in r:
            continue
        t, sh = r["tracks_mm_s"], r["mass_flow_shift"]
        par = " | ".join(f"{r['params'][k]:.4f}" if "mu_r" in k else f"{r['params'][k]:.3f}" for k in names)
        mat = f"{r.get('repose_deg', float('nan')):.1f} | {r.get('bulk_density', float('nan')):.0f}"
        lines.append(f"| {n} | {par} | {r['mass_flow_gps']:.1f} | {sh[0]:+.1f} ± {sh[1]:.1f} | "
                     + " | ".join(f"{t[a]:.2f}" for a in "abcd") + f" | {mat} |")
    lines += ["", "| parameter | prior | posterior mean ± sd | 90 % interval | best point "
              "| rig rows only: mean, 90 % |",
              "|---|---|---|---|---|---|"]
    for k in names:
        q, g = result["all_rows"]["params"][k], result["rig_rows"]["params"][k]
        lo, hi, _ = joint.PRIORS[k]
        lines.append(f"| {k} | {lo:g}–{hi:g} | {q['mean']:.3f} ± {q['sd']:.3f} | {q['q05']:.3f}–{q['q95']:.3f} | "
                     f"{q['best']:.3f} | {g['mean']:.3f}, {g['q05']:.3f}–{g['q95']:.3f} |")
    lines += ["", "| row | measured | roll-test set (z) | emulated at the best point (z) | posterior predictive (z) |",
              "|---|---|---|---|---|"]
    tab = result["all_rows"]["table"]
    for r in ROWS:
        t = tab[r]
        z0 = result["roll_test_set"]["z"][r]
        lines.append(f"| {r} | {t['measured'][0]:.2f} ± {t['measured'][1]:.2f} | {z0:+.1f} | "
                     f"{t['best']:.2f} ± {t['best_sigma_pred']:.2f} ({t['z_best']:+.1f}) | "
                     f"{t['predictive_mean']:.2f} ± {t['predictive_sd']:.2f} ({t['z_predictive']:+.1f}) |")
    lines += ["", "| node | χ² rig (5 rows) | χ² all (7 rows) | z: flow, a, b, c, d, beaker, repose |",
              "|---|---|---|---|"]
    for x in result["as_run"]:
        lines.append(f"| {x['node']} | {x['chi2_rig']:.1f} | {x['chi2_all']:.1f} | "
                     + ", ".join(f"{x['z'][k]:+.1f}" for k in ROWS if k in x["z"]) + " |")
    rounds = result.get("check", {}).get("rounds", {})
    if rounds:
        lines += ["", "| row | " + " | ".join(f"{n}: run (z), predicted before" for n in rounds) + " |",
                  "|---|" + "---|" * len(rounds)]
        for r in ROWS:
            cells = []
            for rnd in rounds.values():
                x = rnd["rows"].get(r)
                cells.append("—" if x is None else f"{x['value']:.2f} ({x['z']:+.1f}), {x['predicted']:.2f} ± "
                             f"{x['predicted_sd']:.2f}")
            lines.append(f"| {r} | " + " | ".join(cells) + " |")
        lines.append("| χ² rig / all | " + " | ".join(f"{v['chi2']['rig']:.1f} / {v['chi2']['all']:.1f}"
                                                     for v in rounds.values()) + " |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> None:
    """``ROOT OUT_JSON [FIG_DIR] [--round K] [--write-best]``: analyse the campaign in ROOT (``python -m
    sweeps.studies.joint_fit``). ``--round K`` adds the all-rows posterior's best point and mean to
    ROOT/rounds.json as ``rK_best`` and ``rK_mean`` (the campaign's next runs); ``--write-best`` writes
    ROOT/best.json, the best point, which the fresh fills check (:mod:`sweeps.studies.joint`)."""
    import sys

    argv = list(sys.argv[1:] if argv is None else argv)
    write_best = "--write-best" in argv
    rnd = int(argv[argv.index("--round") + 1]) if "--round" in argv else None
    if rnd is not None:
        i = argv.index("--round")
        argv = argv[:i] + argv[i + 2:]
    argv = [a for a in argv if a != "--write-best"]
    if len(argv) < 2:
        raise SystemExit(main.__doc__)
    res = analyse(Path(argv[0]))
    best = {k: q["best"] for k, q in res["all_rows"]["params"].items()}
    if write_best:
        Path(argv[0], "best.json").write_text(json.dumps({"params": best, "from": "all_rows"}, indent=2))
    if rnd is not None:
        path = Path(argv[0], joint.ROUNDS)
        rounds = json.loads(path.read_text()) if path.exists() else {}
        new = {f"r{rnd}_best": best, f"r{rnd}_mean": {k: q["mean"] for k, q in res["all_rows"]["params"].items()}}
        rounds.update(new)
        path.write_text(json.dumps(rounds, indent=2))
        emus = emulators(res["data"])
        ref = {k: tuple(v) for k, v in res["reference"].items()}
        pp = Path(argv[0], PREDICTED)
        predicted = json.loads(pp.read_text()) if pp.exists() else {}
        for name, point in new.items():
            m, v = predict(emus, ref, scaled([point]))
            predicted[name] = {r: (float(m[r][0]), float(math.sqrt(v[r][0]))) for r in ROWS}
        pp.write_text(json.dumps(predicted, indent=2))
    res["check"] = check(Path(argv[0]), res)
    res["layout"] = layout(Path(argv[0]), res, json.loads(Path("assets/seed_study/table.json").read_text()))
    out = Path(argv[1])
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=2, default=float))
    if len(argv) > 2:
        plot(res, Path(argv[2]))
    out.with_suffix(".md").write_text(markdown(res))
    for key in ("all_rows", "rig_rows"):
        s = res[key]
        print(key, "chi2 at best", s["chi2_best"], "ESS", round(s["effective_samples"], 1))
        for k, q in s["params"].items():
            print(f"  {k}: mean {q['mean']:.4f} 90% [{q['q05']:.4f}, {q['q95']:.4f}] best {q['best']:.4f}")
        for r, t in s["table"].items():
            print(f"  {r}: meas {t['measured'][0]:.2f} best {t['best']:.2f} (z {t['z_best']:+.2f}) "
                  f"pred {t['predictive_mean']:.2f} ± {t['predictive_sd']:.2f}")
    print("roll-test set chi2 via emulators", res["roll_test_set"]["rig"], res["roll_test_set"]["all"])
    print("check", json.dumps(res["check"], indent=1, default=float)[:3000])
    print("layout", json.dumps(res["layout"], indent=1, default=float)[:2000])
    print("groups", res["groups"])


if __name__ == "__main__":
    main()

