"""Plots drawn from small result files written here: each PNG opens, has its stated size and is not blank."""

import csv
import json

import numpy as np
import pytest
from PIL import Image
from typer.testing import CliRunner

from sweeps import plots
from sweeps.beverloo import fit_slot, slot_flow, slot_flow_band
from sweeps.design import COLUMNS

# matplotlib's default colours: C0 blue, C1 orange (the fit), C3 red (jammed)
C1 = (255, 127, 14)
C3 = (214, 39, 40)


def _image(path, kind):
    im = Image.open(path)
    im.load()
    assert im.format == "PNG"
    assert im.size == plots.pixel_size(kind)
    a = np.asarray(im.convert("RGB"))
    assert a.std() > 10, "blank image"
    assert len(np.unique(a.reshape(-1, 3), axis=0)) > 20, "hardly any colours"
    return a


def _has_colour(a, rgb, n=30, tol=12):
    return int(np.sum(np.all(np.abs(a.astype(int) - rgb) <= tol, axis=-1))) >= n


def _write_csv(path, rows, columns=None):
    columns = columns or list(rows[0])
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=columns)
        w.writeheader()
        w.writerows(rows)


def write_run(d, n=40, t_open=0.6):
    d.mkdir(parents=True, exist_ok=True)
    rows = []
    for k in range(n):
        t = 0.05 * (k + 1)
        dis = t > t_open
        rows.append({"t_s": t, "phase": "discharge" if dis else "fill", "n_particles": 2300 + (k % 3),
                     "mass_flow_gps": (100 + 5 * np.sin(k)) if dis else 0.0,
                     "kinetic_energy_j": 1e-3 * np.exp(-t) + 1e-6})
    _write_csv(d / "timeseries.csv", rows)
    (d / "summary.json").write_text(json.dumps({
        "status": "ok", "geometry": {"name": "mini", "outlet_width_mm": 12.0}, "discharge": {"opened_at_s": t_open},
        "steady": {"detected": True, "start_s": 1.0, "end_s": 2.0, "mass_flow_gps": {"mean": 100.0, "stderr": 1.5}}}))


def write_outlet_sweep(d):
    d.mkdir(parents=True, exist_ok=True)
    L, dp, rho = 0.016, 0.004, 2200.0
    widths = [6.0, 9.0, 12.0, 16.0, 20.0]
    rng = np.random.default_rng(0)
    rows = []
    for b in widths:
        jam = b < 7
        q = 0.0 if jam else 1e3 * slot_flow(b * 1e-3, L, dp, rho, 0.6, 1.4) * (1 + 0.03 * rng.normal())
        rows.append({**{c: "" for c in COLUMNS}, "case": f"outlet_{b:g}mm", "geometry": "mini", "outlet_width_mm": b,
                     "status": "jammed" if jam else "ok", "mass_flow_gps": q, "mass_flow_err_gps": 0.03 * q})
    _write_csv(d / "sweep.csv", rows, COLUMNS)
    ok = [r for r in rows if r["status"] == "ok"]
    fit = fit_slot([r["outlet_width_mm"] * 1e-3 for r in ok], [r["mass_flow_gps"] * 1e-3 for r in ok], L=L, d=dp,
                   rho_b=rho, errors=[r["mass_flow_err_gps"] * 1e-3 for r in ok])
    fit["jammed_widths_mm"] = [6.0]
    (d / "beverloo.json").write_text(json.dumps(fit))
    return fit


def write_tube_sweep(d):
    d.mkdir(parents=True, exist_ok=True)
    rows = []
    for k, (geom, tubes) in enumerate((("mini", 2), ("mini_no_tubes", 0))):
        r = {**{c: "" for c in COLUMNS}, "case": f"tubes_{geom}", "geometry": geom, "outlet_width_mm": 12.0,
             "tubes": tubes, "status": "ok", "mass_flow_gps": 110 + 10 * k, "mass_flow_err_gps": 2.0,
             "stagnant_fraction": 0.2 - 0.1 * k}
        for a in "abcd":
            r[f"v_{a}_wall_mm_s"], r[f"v_{a}_bulk_mm_s"] = 3.0 + k, 4.0 + k
        rows.append(r)
    _write_csv(d / "sweep.csv", rows, COLUMNS)


def write_validation(d):
    d.mkdir(parents=True, exist_ok=True)
    obs = {"mass_flow": {"measured": 0.1, "uncertainty": 0.005, "predicted": 0.11, "predicted_err": 0.002,
                         "unit": "g/s", "measured_unit": 100.0, "uncertainty_unit": 5.0, "predicted_unit": 110.0,
                         "z": 1.9},
           "bulk_density": {"measured": 2200.0, "uncertainty": 20.0, "predicted": 2150.0, "predicted_err": 0.0,
                            "unit": "kg/m3", "measured_unit": 2200.0, "uncertainty_unit": 20.0,
                            "predicted_unit": 2150.0, "z": -2.5},
           "rolling_time": {"measured": 11.6, "uncertainty": 0.3, "predicted": float("inf"), "predicted_err": 0.0,
                            "unit": "s", "measured_unit": 11.6, "uncertainty_unit": 0.3,
                            "predicted_unit": float("inf"), "z": 1e3}}
    (d / "validation.json").write_text(json.dumps({"set": "test_set", "size": "small", "seed": 0, "observables": obs,
                                                   "chi2": 1e6, "n": 3, "chi2_per_n": 3.3e5}))


def write_diagnosis(d):
    d.mkdir(parents=True, exist_ok=True)
    feats = {f"f{k}": {"z_baseline": z} for k, z in enumerate((3.0, -1.0, 0.5, 4.0))}
    cands = [{"name": n, "score": s, "delta_score": s - 40.0, "params": {f"{n}.p": {"value": 0.1, "ci95": [0.05, 0.2]}},
              "z_fit": {f: 0.3 * z for f, z in zip(feats, (1.0, -1.0, 0.2, 0.4), strict=True)}}
             for n, s in (("rolling", 20.0), ("friction", 31.0), ("rolling+friction", 22.0))]
    (d / "diagnosis.json").write_text(json.dumps({
        "set": "test_set", "size": "small", "runs": 20, "margin": 4.0, "margin_baseline": 4.0, "features": feats,
        "baseline": {"score": 40.0}, "candidates": cands,
        "cause": {"status": "cause found", "name": "rolling", "tied": [], "evidence": "x"}}))


def test_run_plot(tmp_path):
    write_run(tmp_path)
    a = _image(plots.plot_run(tmp_path), "run")
    assert (tmp_path / "timeseries.png").exists()
    assert _has_colour(a, C1)  # the steady mean line


def test_thermal_run_plot_adds_duty_and_h(tmp_path):
    write_run(tmp_path)
    rows = list(csv.DictReader((tmp_path / "timeseries.csv").open()))
    for k, r in enumerate(rows):
        for j in range(2):
            r[f"duty_tube{j}_W"], r[f"h_tube{j}_W_m2K"] = 5.0 + j + 0.1 * k, 47.0 + j
    _write_csv(tmp_path / "timeseries.csv", rows)
    _image(plots.plot_run(tmp_path), "run_thermal")


def test_thermal_sweep_plot(tmp_path):
    write_tube_sweep(tmp_path)
    rows = list(csv.DictReader((tmp_path / "sweep.csv").open()))
    for k, r in enumerate(rows):
        r.update(duty_W=9.8 - k, duty_err_W=0.1, h_mean_W_m2K=47.0 - k, T_out_mean_C=20.1, T_out_std_C=0.2,
                 design_score_W_m=60.0 - k)
    _write_csv(tmp_path / "sweep.csv", rows, COLUMNS)
    _image(plots.plot_sweep(tmp_path), "tubes")
    a = _image(tmp_path / "sweep_thermal.png", "sweep_thermal")
    assert _has_colour(a, C3, n=200)  # the duty bars


def test_run_plot_without_summary(tmp_path):  # a run still going: no summary.json yet
    write_run(tmp_path)
    (tmp_path / "summary.json").unlink()
    _image(plots.plot_run(tmp_path), "run")


def test_outlet_sweep_plot_has_fit_band_and_jammed_marker(tmp_path):
    fit = write_outlet_sweep(tmp_path)
    assert fit["ok"]
    a = _image(plots.plot_sweep(tmp_path), "outlet")
    assert _has_colour(a, C1, n=200)  # the fit's curve and band
    assert _has_colour(a, C3)  # jammed width


def test_outlet_sweep_plot_without_a_fit(tmp_path):
    write_outlet_sweep(tmp_path)
    (tmp_path / "beverloo.json").write_text(json.dumps({"ok": False, "reason": "needs >= 3 flowing widths"}))
    _image(plots.plot_outlet_sweep(tmp_path), "outlet")


def test_tube_sweep_plot(tmp_path):
    write_tube_sweep(tmp_path)
    _image(plots.plot_sweep(tmp_path), "tubes")


def test_validation_plot(tmp_path):
    write_validation(tmp_path)
    a = _image(plots.plot_validation(tmp_path), "validation")
    assert _has_colour(a, C3)  # |z| >= 2 bars


def test_diagnosis_plot(tmp_path):
    write_diagnosis(tmp_path)
    _image(plots.plot_diagnosis(tmp_path), "diagnosis")


def test_band_matches_sampled_parameters():
    """The linearised 1 σ band against the spread of the law over (C, k) drawn from the fit's covariance."""
    fit = {"C": 0.6, "k": 1.4, "cov": [[0.01**2, -0.5 * 0.01 * 0.05], [-0.5 * 0.01 * 0.05, 0.05**2]],
           "slot_length_m": 0.016, "diameter_m": 0.004, "bulk_density_kg_m3": 2200.0}
    b = np.array([0.009, 0.012, 0.02])
    w, sd = slot_flow_band(fit, b)
    draws = np.random.default_rng(1).multivariate_normal([fit["C"], fit["k"]], fit["cov"], 20000)
    ws = np.array([slot_flow(b, 0.016, 0.004, 2200.0, c, k) for c, k in draws])
    np.testing.assert_allclose(w, slot_flow(b, 0.016, 0.004, 2200.0, 0.6, 1.4))
    np.testing.assert_allclose(sd, ws.std(axis=0), rtol=0.05)


def test_plot_folder_and_command(tmp_path):
    from sweeps.cli import app

    write_outlet_sweep(tmp_path / "sweep")
    write_run(tmp_path / "sweep" / "outlet_9mm")
    write_validation(tmp_path / "v")
    res = CliRunner().invoke(app, ["plot", str(tmp_path)])
    assert res.exit_code == 0, res.output
    for p, kind in (("sweep/sweep.png", "outlet"), ("sweep/outlet_9mm/timeseries.png", "run"),
                    ("v/validation.png", "validation")):
        _image(tmp_path / p, kind)
    empty = tmp_path / "empty"
    empty.mkdir()
    res = CliRunner().invoke(app, ["plot", str(empty)])
    assert res.exit_code == 2 and "nothing to plot" in res.output


@pytest.mark.parametrize("kind", sorted(plots.SIZES))
def test_pixel_sizes_are_whole(kind):
    w, h = plots.pixel_size(kind)
    assert w > 300 and h > 300
