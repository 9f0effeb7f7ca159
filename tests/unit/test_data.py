"""Measurement sets: the shipped sets load, values follow from their raw readings, and every validation
error names the offending key (sweeps/studies/data.py)."""

import copy
import math
import tomllib

import numpy as np
import pytest

from sweeps.studies.data import DATA_DIR, EXPERIMENT_NAMES, DataError, load_measurements, measurement_set_from_dict


def raw(name="seed_experiment"):
    return tomllib.loads((DATA_DIR / f"{name}.toml").read_text())


def test_shipped_sets_load():
    exp = load_measurements("seed_experiment")
    sim = load_measurements(DATA_DIR / "seed_paper_simulation.toml")
    assert exp.kind == "measured" and sim.kind == "simulation"
    assert set(exp.by_experiment()) == set(EXPERIMENT_NAMES)
    assert len(exp.by_experiment()["discharge"]) == 5
    assert sim["mass_flow"].value_si == pytest.approx(0.13316)
    assert sim["v_b_wall"].value == 6.5 and sim["v_b_wall"].uncertainty == 0.5
    # observables of one discharge setup share one run; the run carries all their requests
    runs = dict(exp.runs())
    assert len(runs["discharge"]["observables"]) == 5 and runs["discharge"]["outlet_width_mm"] == 8.8
    assert runs["rolling"]["bar_length_mm"] == 1319.0 and runs["rolling"]["geometry"] == "seed"


def test_experiment_names_match_registry():
    from sweeps.studies.experiments import EXPERIMENTS

    assert tuple(EXPERIMENTS) == EXPERIMENT_NAMES


def test_values_follow_from_raw_readings():
    s = load_measurements("seed_experiment")
    q = s["mass_flow"]
    rates = np.array(q.raw["rate_gps"])
    assert q.value == pytest.approx(rates.mean(), abs=0.005)
    assert q.uncertainty == pytest.approx(rates.std(ddof=1) / math.sqrt(3), abs=0.005)
    assert np.allclose(np.array(q.raw["mass_g"]) / np.array(q.raw["time_s"]), rates, atol=0.03)
    for a in "abcd":
        o = s[f"v_{a}_wall"]
        dl, t = o.raw["L2_mm"] - o.raw["L1_mm"], o.raw["t_s"]
        assert o.value == pytest.approx(dl / t, abs=1e-4)
        assert o.uncertainty == pytest.approx(dl / t * math.hypot(math.sqrt(2) / dl, 0.5 / t), abs=5e-4)
        assert o.setup["area"] == a and o.setup["layer"] == "wall"
    b = s["bulk_density"]
    assert b.value == pytest.approx(b.raw["mass_g"] / b.raw["bulk_volume_ml"] * 1e3, rel=1e-6)
    p = s["particle_density"]
    assert p.value == pytest.approx(p.raw["mass_g"] / (p.raw["bulk_volume_ml"] - p.raw["water_ml"]) * 1e3, abs=0.01)


def test_unit_conversion_to_si():
    s = load_measurements("seed_experiment")
    assert s["mass_flow"].value_si == pytest.approx(0.1408) and s["mass_flow"].si_unit == "kg/s"
    assert s["v_a_wall"].value_si == pytest.approx(9.0909e-3) and s["v_a_wall"].uncertainty_si == pytest.approx(
        0.433e-3)
    assert s["repose_angle"].value_si == pytest.approx(math.radians(15)) and s["repose_angle"].si_unit == "rad"
    d = raw()
    d["observable"][0].update(value=0.1408, uncertainty=0.00103, unit="kg/s")
    d["observable"][1].update(value=0.90909, uncertainty=0.0433, unit="cm/s")
    d["observable"][5].update(value=2.1914, uncertainty=0.0219, unit="g/cm3")
    d["observable"][8].update(value=11600, uncertainty=300, unit="ms")
    t = measurement_set_from_dict(d)
    for name in ("mass_flow", "v_a_wall", "bulk_density", "rolling_time"):
        assert t[name].value_si == pytest.approx(s[name].value_si)
        assert t[name].uncertainty_si == pytest.approx(s[name].uncertainty_si)


def edit(fn):
    d = copy.deepcopy(raw())
    fn(d)
    return d


@pytest.mark.parametrize("change, key", [
    (lambda d: d["observable"][0].update(colour="red"), "colour"),
    (lambda d: d["observable"][0].pop("uncertainty"), "observable.uncertainty"),
    (lambda d: d["observable"][0].update(uncertainty=0.0), "observable.uncertainty"),
    (lambda d: d["observable"][1].update(unit="m/s2"), "observable.unit"),
    (lambda d: d["observable"][0].update(unit="mm/s"), "observable.unit"),
    (lambda d: d["observable"][7].update(experiment="tilt_table"), "observable.experiment"),
    (lambda d: d["observable"][7].update(experiment="discharge"), "observable.experiment"),
    (lambda d: d["observable"][0].update(quantity="temperature"), "observable.quantity"),
    (lambda d: d["observable"][1]["setup"].update(area="e"), "setup.area"),
    (lambda d: d["observable"][1]["setup"].pop("layer"), "setup.layer"),
    (lambda d: d["observable"][1]["setup"].update(x_mm=[10.0, 20.0], z_mm=[5.0, 30.0]), "not both"),
    (lambda d: d["observable"][1]["setup"].update(x_mm=[30.0, 20.0], z_mm=[5.0, 30.0]) or
     d["observable"][1]["setup"].pop("area"), "setup.x_mm"),
    (lambda d: d["observable"][0]["setup"].update(flow_mm=3.0), "setup.'flow_mm'"),
    (lambda d: d["observable"][8]["setup"].update(bar_material="wood"), "setup.bar_material"),
    (lambda d: d["particles"].update(colour="grey"), "particles.'colour'"),
    (lambda d: d["particles"].pop("diameter_mm"), "particles.diameter_mm"),
    (lambda d: d["apparatus"].update(geometry="no_such_rig"), "apparatus.geometry"),
    (lambda d: d["apparatus"].update(geometry={"width_mm": 100.0}), "missing key"),
    (lambda d: d.update(extra={}), "extra"),
    (lambda d: d["observable"][2].update(name="v_a_wall"), "duplicate"),
    (lambda d: d["observable"][8].update(censored="maybe"), "observable.censored"),
    (lambda d: d["particles"].update(size_spread=1.5), "particles.size_spread"),
    (lambda d: d["particles"].update(size_distribution="lognormal"), "particles.size_distribution"),
    (lambda d: d["observable"][0]["setup"].update(window_s=[2.0, 1.0]), "setup.window_s"),
    (lambda d: d["observable"][0]["setup"].update(window_s=3.0), "setup.window_s"),
    (lambda d: d["observable"][0]["setup"].update(recycle="no"), "setup.recycle"),
    (lambda d: d["observable"][0]["setup"].update(settle_s=-1.0), "setup.settle_s"),
])
def test_validation_errors_name_the_key(change, key):
    with pytest.raises(DataError, match=key.replace(".", r"\.").replace("(", r"\(")):
        measurement_set_from_dict(edit(change))
    assert issubclass(DataError, ValueError)


def test_geometry_block_and_explicit_box():
    g = tomllib.loads((DATA_DIR.parent / "exchanger" / "mini.toml").read_text())

    def change(d):
        d["apparatus"]["geometry"] = g
        d["observable"][1]["setup"] = {"x_mm": [30.0, 50.0], "z_mm": [60.0, 80.0], "layer": "bulk"}

    s = measurement_set_from_dict(edit(change))
    assert s.geometry["width_mm"] == 80.0 and len(s.geometry["tubes"]) == 2
    assert s["v_a_wall"].setup["x_mm"] == (30.0, 50.0)
    app = s.apparatus()
    assert isinstance(app["geometry"], dict) and app["geometry"]["tubes"][0]["radius_mm"] == 8.0
    bad = edit(change)
    bad["apparatus"]["geometry"]["wall_material"] = "wood"
    with pytest.raises(DataError, match="wall_material"):
        measurement_set_from_dict(bad)


def test_censored_values_size_spread_and_discharge_window():
    def change(d):
        d["observable"][8].update(value=30.0, uncertainty=1.0, censored="above", note="did not arrive in 30 s")
        d["particles"].update(size_spread=0.1, size_distribution="uniform_radius")
        d["observable"][0]["setup"].update(window_s=[1.0, 4.0], recycle=False, settle_s=0.8)

    s = measurement_set_from_dict(edit(change))
    assert s["rolling_time"].censored == "above" and s["mass_flow"].censored == ""
    assert s.particles["size_spread"] == 0.1
    # the flow's own averaging window makes it a run of its own, apart from the velocities'
    runs = [setup for exp, setup in s.runs() if exp == "discharge"]
    assert len(runs) == 2 and any(r.get("window_s") == (1.0, 4.0) and r["recycle"] is False for r in runs)


def test_window_stats_average_a_fixed_window(tmp_path):
    import csv

    from sweeps.studies.experiments import window_stats

    p = tmp_path / "timeseries.csv"
    cols = ["t_s", "phase", "mass_flow_gps", "n_particles"] + [f"v_{a}_{lay}_mm_s" for a in "abcd"
                                                                 for lay in ("wall", "bulk")]
    with p.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=cols)
        w.writeheader()
        for k in range(60):
            t = 0.5 + 0.05 * k
            q = 100.0 if t < 1.0 else 50.0  # a transient, then 50 g/s
            w.writerow({"t_s": t, "phase": "discharge", "mass_flow_gps": q, "n_particles": 1000,
                        **{c: 2.0 for c in cols[4:]}})
    st = window_stats(p, 0.5, [1.0, 2.0])
    assert st["detected"] and st["mass_flow_gps"]["mean"] == pytest.approx(50.0)
    assert st["start_s"] == pytest.approx(1.5) and st["end_s"] == pytest.approx(2.5)
    assert st["area_velocity_mm_s"]["a"]["wall"]["mean"] == pytest.approx(2.0)
    assert not window_stats(p, 0.5, [10.0, 11.0])["detected"]


def test_missing_file():
    with pytest.raises(DataError, match="no measurement set"):
        load_measurements("nope")
