"""`tdem demo --thermal` and the [thermal] config block, via typer's CliRunner (mini preset, CPU)."""

import csv
import json

import imageio.v3 as iio
import pytest
from typer.testing import CliRunner

from sweeps.cli import app
from sweeps.config import load_config
from taichi_dem.errors import ConfigError

runner = CliRunner()
SHORT = ["--settle", "0.15", "--duration", "0.2", "--quiet"]


def test_thermal_run_writes_temperature_gif_and_duty(tmp_path):
    # what `tdem demo --thermal` runs, with a shorter fill
    cfg = tmp_path / "thermal.toml"
    cfg.write_text("[thermal]\nenabled = true\nframe_max_C = 30.0\n")
    out = tmp_path / "run"
    res = runner.invoke(app, ["run", "-g", "mini", "-c", str(cfg), "--out", str(out), *SHORT])
    assert res.exit_code == 0, res.output
    assert "heat duty" in res.output and "tube0" in res.output
    s = json.loads((out / "summary.json").read_text())
    th = s["thermal"]
    # 150 °C tubes in a 20 °C bed: each passes heat into it
    for name in ("tube0", "tube1"):
        assert th["tubes"][name]["duty_W"]["mean"] > 0
        assert th["tubes"][name]["h_W_m2K"]["mean"] > 0
    bal = th["energy_balance"]
    assert bal["walls_J"] > 0
    assert abs(bal["residual_relative"]) < 1e-6  # bookkeeping: tubes = bed gain + heat carried out
    with (out / "timeseries.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    for col in ("duty_W", "duty_tube0_W", "h_tube0_W_m2K", "T_out_mean_C", "T_out_std_C", "T_bed_mean_C"):
        assert col in rows[0]
    frames = iio.imread(out / "temperature.gif", index=None)
    assert frames.shape[0] >= 3
    # resumed from its checkpoint, the run's energy books stay closed
    res = runner.invoke(app, ["run", "--resume", str(out), "--duration", "0.3", "--quiet"])
    assert res.exit_code == 0, res.output
    th2 = json.loads((out / "summary.json").read_text())["thermal"]
    assert th2["energy_balance"]["walls_J"] > bal["walls_J"]
    assert abs(th2["energy_balance"]["residual_relative"]) < 1e-6
    assert th2["outlet_all"]["n"] >= th["outlet_all"]["n"]


@pytest.mark.parametrize("thermal, message", [
    ({"enabled": True, "tube_temprature_C": 100.0}, "thermal.tube_temprature_C"),
    ({"tube_condition": "hot"}, "tube_condition"),
    ({"inlet_temperature_C": -300.0}, "inlet_temperature_C"),
    ({"particle_conductivity_W_mK": 0.0}, "particle_conductivity_W_mK"),
    ({"interval_steps": 0}, "interval_steps"),
    ({"tube_conditions": ["temperature", "boil"]}, "tube_conditions"),
    ({"gas_model": "vargas"}, "gas_model"),
    ({"radiation": "grey"}, "radiation"),
])
def test_bad_thermal_config_is_refused_naming_the_key(thermal, message):
    with pytest.raises(ConfigError, match=message):
        load_config(overrides={"thermal": thermal})


def test_tube_values_must_match_the_tubes():
    cfg = load_config(overrides={"thermal": {"enabled": True, "tube_values": [100.0, 120.0, 140.0]}})
    with pytest.raises(ConfigError, match="tube_values has 3 entries; the geometry has 2 tubes"):
        cfg.thermal.tube_conditions_for(2)


def test_each_tube_its_own_condition():
    cfg = load_config(overrides={"thermal": {"tube_conditions": ["temperature", "flux"],
                                             "tube_values": [100.0, 500.0]}})
    assert cfg.thermal.tube_conditions_for(2) == [("temperature", 373.15), ("flux", 500.0)]


def test_sweep_row_reads_the_thermal_summary_and_is_empty_without_it():
    import math

    from sweeps.thermal import SWEEP_COLUMNS, sweep_row, sweep_text

    stat = {"mean": 4.0, "stderr": 0.5, "samples": 10}
    th = {"duty_W": {"mean": 9.0, "stderr": 0.2, "samples": 10},
          "tubes": {"tube0": {"h_W_m2K": {"mean": 40.0}}, "tube1": {"h_W_m2K": {"mean": 50.0}}},
          "outlet_all": {"mean_C": 21.0, "std_C": 0.5}, "design_score_W_m": 60.0, "x": stat}
    row = sweep_row({"thermal": th})
    assert row == {"duty_W": 9.0, "duty_err_W": 0.2, "h_mean_W_m2K": 45.0, "T_out_mean_C": 21.0,
                   "T_out_std_C": 0.5, "design_score_W_m": 60.0}
    assert "duty 9.00 W" in sweep_text(row)
    empty = sweep_row({})
    assert list(empty) == SWEEP_COLUMNS and all(math.isnan(v) for v in empty.values())
    assert sweep_text(empty) == ""
