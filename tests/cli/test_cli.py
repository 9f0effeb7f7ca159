"""CLI smoke runs on the tiny "mini" presets (CPU), via typer's CliRunner."""

import csv
import json

import imageio.v3 as iio
import pytest
from PIL import Image
from typer.testing import CliRunner

from sweeps import plots
from sweeps.cli import app

runner = CliRunner()
SHORT = ["--settle", "0.15", "--duration", "0.35", "--quiet"]
TIMESERIES_COLUMNS = ["t_s", "phase", "gate_open", "n_particles", "discharged_g", "mass_flow_gps",
                      "kinetic_energy_j", *[f"v_{a}_{w}_mm_s" for a in "abcd" for w in ("wall", "bulk")],
                      "stagnant_fraction", "wall_time_s"]


def invoke(*args):
    res = runner.invoke(app, [str(a) for a in args])
    return res


def test_help_lists_commands():
    res = invoke("--help")
    assert res.exit_code == 0
    for cmd in ("demo", "run", "sweep", "geometry"):
        assert cmd in res.output


def test_run_writes_csv_summary_and_gif(tmp_path):
    out = tmp_path / "run"
    res = invoke("run", "-g", "mini", "--seed", "3", "--out", out, *SHORT)
    assert res.exit_code == 0, res.output
    with (out / "timeseries.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0]) == TIMESERIES_COLUMNS
    assert any(r["phase"] == "discharge" for r in rows)
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "ok" and s["seed"] == 3 and s["tdem_version"]
    assert s["discharge"]["discharged_particles"] > 0
    assert 0.4 < s["fill"]["packing_fraction"] < 0.7
    assert (out / "config.toml").exists() and (out / "checkpoint.npz").exists()
    frames = iio.imread(out / "flow.gif", index=None)
    assert frames.shape[0] >= 3


def test_sweep_outlet_flow_grows_with_width_and_resumes(tmp_path):
    out = tmp_path / "sweep"
    res = invoke("sweep", "outlet", "--widths", "9,16", "-g", "mini", "--out", out, *SHORT)
    assert res.exit_code == 0, res.output
    with (out / "sweep.csv").open() as fh:
        rows = {r["case"]: r for r in csv.DictReader(fh)}
    assert set(rows) == {"outlet_9mm", "outlet_16mm"}
    q9, q16 = float(rows["outlet_9mm"]["mass_flow_gps"]), float(rows["outlet_16mm"]["mass_flow_gps"])
    assert q16 > 1.5 * q9 > 0
    assert "needs >= 3 flowing widths" in res.output  # two widths: the fit says why it cannot fit
    for case in rows:
        assert (out / case / "flow.gif").exists()
    assert Image.open(out / "sweep.png").size == plots.pixel_size("outlet")  # drawn at the end of the command
    again = invoke("sweep", "outlet", "--widths", "9,16", "-g", "mini", "--out", out, *SHORT)
    assert again.exit_code == 0 and again.output.count("finished before, skipped") == 2


def test_sweep_tubes(tmp_path):
    out = tmp_path / "tubes"
    # the rows and their status are the claim, not a steady flow: a short discharge is enough
    res = invoke("sweep", "tubes", "--arrangement", "mini,mini_no_tubes", "--out", out,
                 "--settle", "0.15", "--duration", "0.05", "--quiet")
    assert res.exit_code == 0, res.output
    with (out / "sweep.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert [r["tubes"] for r in rows] == ["2", "0"]
    assert all(r["status"] == "ok" for r in rows)


@pytest.mark.parametrize(
    "args, message",
    [(["run", "-g", "mini", "--outlet-width", "3"], "outlet_width"),
     (["sweep", "outlet", "--widths", "8,abc", "-g", "mini"], "--widths"),
     (["run", "-g", "no_such_preset"], "no_such_preset")],
)
def test_bad_input_is_refused_with_a_message(tmp_path, args, message):
    res = invoke(*args, "--out", tmp_path / "x")
    assert res.exit_code == 2
    assert message in res.output


def test_unknown_config_key_is_refused(tmp_path):
    cfg = tmp_path / "bad.toml"
    cfg.write_text('[run]\ngeometry = "mini"\nsetle_s = 0.1\n')
    res = invoke("run", "-c", cfg, "--out", tmp_path / "x")
    assert res.exit_code == 2 and "run.setle_s" in res.output


def test_unknown_execution_mode_is_refused(tmp_path):
    cfg = tmp_path / "bad.toml"
    cfg.write_text('[run]\ngeometry = "mini"\nexecution = "fast"\n')
    res = invoke("run", "-c", cfg, "--out", tmp_path / "x")
    assert res.exit_code == 2 and "run.execution" in res.output


def test_geometry_commands(tmp_path):
    res = invoke("geometry", "info", "seed")
    assert res.exit_code == 0 and "5,075,028.03 mm3" in res.output
    stl = tmp_path / "seed.stl"
    assert invoke("geometry", "export", "seed", "--out", stl).exit_code == 0
    assert stl.stat().st_size > 1000


def test_experiment_and_validate_commands(tmp_path):
    res = invoke("experiment", "rolling", "--size", "small", "--param", "all.rolling_friction=0.03",
                 "--out", tmp_path / "e")
    assert res.exit_code == 0, res.output
    assert "rolling_time" in res.output
    res = invoke("validate", "seed_experiment", "--observables", "rolling_time", "--size", "small",
                 "--out", tmp_path / "v")
    assert res.exit_code == 0, res.output
    report = json.loads((tmp_path / "v" / "validation.json").read_text())
    assert (tmp_path / "v" / "validation.md").exists()
    assert Image.open(tmp_path / "v" / "validation.png").size == plots.pixel_size("validation")
    obs = report["observables"]["rolling_time"]
    assert obs["predicted"] < 0.5 * obs["measured"]  # the paper's mu_r = 0.001 rolls far too fast
    bad = invoke("validate", "no_such_set", "--out", tmp_path / "x")
    assert bad.exit_code == 2
