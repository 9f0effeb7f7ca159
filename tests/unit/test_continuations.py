"""Paired continuations and their scoring on residuals (sweeps/studies/continuations.py), on made-up series
with known answers."""

import csv
import math

import numpy as np
import pytest

from sweeps.config import load_config
from sweeps.studies.continuations import COLUMNS, changed_keys, paired, score


def write_series(path, t, cols):
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=["t_s", *COLUMNS])
        w.writeheader()
        for k, tk in enumerate(t):
            w.writerow({"t_s": tk, **{c: cols[c][k] for c in COLUMNS}})


def test_paired_difference_and_its_standard_error(tmp_path):
    t = 2.0 + 0.05 * np.arange(20)
    rng = np.random.default_rng(0)
    base = {c: 100 + rng.normal(0, 5, 20) for c in COLUMNS}
    d = rng.normal(3.0, 1.0, 20)  # the candidate's shift, interval by interval
    cand = {c: base[c] + d for c in COLUMNS}
    write_series(tmp_path / "b.csv", t, base)
    write_series(tmp_path / "c.csv", t, cand)
    r = paired(2.5, tmp_path / "b.csv", [tmp_path / "c.csv"])
    keep = t >= 2.5 - 1e-9
    c = r["candidates"][str(tmp_path / "c.csv")]
    assert c["intervals"] == keep.sum() == 10
    m, se = c["paired_difference"]["mass_flow_gps"]
    assert m == pytest.approx(d[keep].mean()) and se == pytest.approx(d[keep].std(ddof=1) / math.sqrt(10))
    assert r["baseline_means"]["v_a_wall_mm_s"] == pytest.approx(base["v_a_wall_mm_s"][keep].mean())


def test_score_adds_shifts_and_skips_two_values_of_one_parameter():
    cal = {"q": (100.0, 3.0), "v": (4.0, 0.0)}
    meas = {"q": (110.0, 4.0), "v": (5.0, 0.5)}
    shifts = {"lo": {"q": 10.0, "v": 0.0}, "hi": {"q": -10.0, "v": 0.0}, "g": {"q": 0.0, "v": 1.0}}
    rows = score(cal, meas, shifts, params={"lo": ("s.f",), "hi": ("s.f",), "g": ("g.f",)})
    by = {r["candidate"]: r for r in rows}
    assert "hi+lo" not in by  # two values of one parameter are not a pair
    assert by["calibrated"]["z"] == {"q": pytest.approx(-10 / 5), "v": pytest.approx(-2.0)}
    assert by["g+lo"]["chi2"] == pytest.approx(0.0) and rows[0]["candidate"] == "g+lo"
    assert by["hi"]["z"]["q"] == pytest.approx(-20 / 5)


def test_changed_keys_name_the_model_parameters(tmp_path):
    a, b = tmp_path / "a.toml", tmp_path / "b.toml"
    a.write_text("[model.particle_steel]\nrolling_friction = 0.03\n")
    b.write_text("[model.particle_steel]\nrolling_friction = 0.03\nfriction = 0.45\n[model]\nrolling_model = 'epsd'\n")
    assert changed_keys(load_config(a), load_config(b)) == ("particle_steel.friction",)


def test_after_diagnosis_takes_the_best_run_not_a_sum():
    from sweeps.studies.seed_report import after_diagnosis

    cal, meas = {"mass_flow": (100.0, 3.0), "v_c_wall": (3.0, 0.4)}, {"mass_flow": (110.0, 1.0), "v_c_wall": (1.5, 0.1)}
    cands = {"a": {"shift": {"mass_flow": 6.0, "v_c_wall": -0.5},
                   "box_paired_difference": {"mass_flow_gps": (6.0, 4.0)}},
             "b": {"shift": {"mass_flow": 4.0, "v_c_wall": -1.0},
                   "box_paired_difference": {"mass_flow_gps": (4.0, 2.0)}}}
    cont = {"calibrated": cal, "measured": meas, "candidates": cands,
            "scores": score(cal, meas, {k: v["shift"] for k, v in cands.items()})}
    assert cont["scores"][0]["candidate"] == "a+b"  # the sum fits best, but it was not run
    name, vals = after_diagnosis(cont)
    assert name == "b"
    assert vals["mass_flow"][0] == pytest.approx(104.0) and vals["mass_flow"][1] == pytest.approx(math.hypot(3, 2))
    assert vals["v_c_wall"][0] == pytest.approx(2.0) and vals["v_c_wall"][1] == pytest.approx(0.4)
