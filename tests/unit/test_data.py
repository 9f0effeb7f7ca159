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
    (lambda d: d["observable"][0]["setup"].update(settle_ke_j=0.0), "setup.settle_ke_j"),
    (lambda d: d["observable"][1]["setup"].update(y_mm=[0.0, 4.0]), "either layer or a depth band"),
    (lambda d: d["observable"][1]["setup"].pop("layer") and d["observable"][1]["setup"].update(y_mm=[4.0, 2.0]),
     "setup.y_mm"),
    (lambda d: d["observable"][0]["setup"].update(y_mm=[0.0, 4.0]), "setup.y_mm: only a velocity"),
    (lambda d: d["observable"][0].update(quantity="clog_time", unit="s"), "setup.recycle = false"),
    (lambda d: d["observable"][0].update(quantity="clogged", unit="1", value=0.5) or
     d["observable"][0]["setup"].update(recycle=False), "clogged observable must be 1"),
    (lambda d: d["particles"].update(size_distribution="discrete"), "psd_diameters_mm"),
    (lambda d: d["particles"].update(size_distribution="discrete", psd_diameters_mm=[3.8, 4.2],
                                     psd_number_fractions=[0.5, 0.6]), "sum to 1"),
    (lambda d: d["particles"].update(psd_diameters_mm=[3.8, 4.2]), "size_distribution = 'discrete'"),
    (lambda d: d["apparatus"].update(materials={"wood": {}}), "apparatus.materials.'wood'"),
    (lambda d: d["apparatus"].update(materials={"glass": {"youngs_modulus": -1.0}}),
     "apparatus.materials.glass.youngs_modulus"),
    (lambda d: d["apparatus"].update(materials={"glass": {"hardness": 1.0}}), "apparatus.materials.glass.'hardness'"),
    (lambda d: d.update(model={"rolling_model": "magic"}), "model.rolling_model"),
    (lambda d: d.update(model={"contact_model": "linear_spring"}), "model.contact_model"),
    (lambda d: d.update(model={"damping": 0.1}), "model.'damping'"),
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


def test_depth_bands_clogging_fill_state_psd_moduli_and_model():
    """What the data are, said in the set: every new block loads, converts and reaches the experiments."""
    def change(d):
        d["observable"][1]["setup"] = {"area": "a", "y_mm": [0.0, 4.0]}
        d["observable"][2]["setup"] = {"area": "a", "y_mm": [12.0, 20.0]}
        d["observable"] += [
            {"name": "n_fill", "quantity": "fill_particle_count", "value": 89000.0, "uncertainty": 500.0,
             "unit": "particles", "experiment": "discharge", "setup": {"settle_ke_j": 1e-9, "settle_s": 2.0}},
            {"name": "m_fill", "quantity": "fill_mass", "value": 11000.0, "uncertainty": 50.0, "unit": "g",
             "experiment": "discharge", "setup": {"settle_ke_j": 1e-9, "settle_s": 2.0}},
            {"name": "clog", "quantity": "clogged", "value": 1.0, "uncertainty": 0.5, "unit": "1",
             "experiment": "discharge", "setup": {"recycle": False, "outlet_width_mm": 7.0, "jam_time_s": 2.0}},
            {"name": "t_clog", "quantity": "clog_time", "value": 12.0, "uncertainty": 0.5, "unit": "s",
             "experiment": "discharge", "setup": {"recycle": False, "outlet_width_mm": 7.0, "jam_time_s": 2.0}},
            {"name": "m_clog", "quantity": "discharged_mass", "value": 850.0, "uncertainty": 5.0, "unit": "g",
             "experiment": "discharge", "censored": "above",
             "setup": {"recycle": False, "outlet_width_mm": 7.0, "jam_time_s": 2.0}}]
        d["particles"].update(size_distribution="discrete", psd_diameters_mm=[3.8, 4.0, 4.2],
                              psd_number_fractions=[0.25, 0.5, 0.25])
        d["apparatus"]["materials"] = {"glass": {"youngs_modulus": 70e9, "poisson": 0.23}}
        d["model"] = {"contact_model": "hertz_mindlin", "rolling_model": "constant_torque",
                      "stiffness_scale": 1e-3}

    s = measurement_set_from_dict(edit(change))
    assert s["v_a_wall"].setup["y_mm"] == (0.0, 4.0) and "layer" not in s["v_a_wall"].setup
    from sweeps.studies.features import feature_map

    # two depth bands of one area: the near band against the deep one is a feature of its own
    assert "wall_ratio:a:y0-4" in feature_map(s).names
    assert s["m_fill"].value_si == pytest.approx(11.0) and s["m_clog"].value_si == pytest.approx(0.85)
    assert s["m_clog"].censored == "above"
    runs = {tuple(sorted(r["name"] for r in setup["observables"])): setup for _, setup in s.runs()}
    clog = runs[("clog", "m_clog", "t_clog")]  # the batch discharge is one run of its own
    assert clog["recycle"] is False and clog["jam_time_s"] == 2.0
    assert runs[("m_fill", "n_fill")]["settle_ke_j"] == 1e-9
    app = s.apparatus()
    assert app["materials"] == {"glass": {"youngs_modulus": 70e9, "poisson": 0.23}}
    assert app["particles"]["psd_number_fractions"] == [0.25, 0.5, 0.25]
    from sweeps.studies.data import merge_model
    from sweeps.studies.experiments import _materials, _particles

    # the caller's model wins over the set's; the set's fills what the caller leaves
    assert merge_model(s, {"rolling_model": "epsd"}) == {"rolling_model": "epsd", "stiffness_scale": 1e-3}
    pc, mats = _particles(app), _materials(app)
    assert pc.size_distribution == "discrete" and pc.r_max == pytest.approx(2.1e-3)
    assert mats.glass.youngs_modulus == 70e9 and mats.glass.density == 2500.0  # density: the default
    assert mats.steel.youngs_modulus == 200e9


def test_discrete_psd_draws_its_number_fractions():
    from sweeps.config import ParticlesConfig

    pc = ParticlesConfig(size_distribution="discrete", psd_diameters_mm=(3.0, 5.0), psd_number_fractions=(0.2, 0.8))
    r = pc.draw_radii(20000, np.random.default_rng(1))
    assert set(np.unique(r)) == {1.5e-3, 2.5e-3}
    frac = float(np.mean(r == 2.5e-3))
    assert abs(frac - 0.8) < 4 * math.sqrt(0.8 * 0.2 / 20000)  # binomial, 4 σ
    # the uniform law is what it was: the same stream of draws, radii r (1 ± spread)
    u = ParticlesConfig(size_spread=0.1).draw_radii(5, np.random.default_rng(3))
    assert np.allclose(u, 2e-3 * (1 + 0.1 * np.random.default_rng(3).uniform(-1, 1, 5)))
    assert ParticlesConfig(size_spread=0.1).r_max == pytest.approx(2.2e-3)


def test_band_velocity_against_brute_force():
    from sweeps.sensors import AreaBox, band_velocity

    rng = np.random.default_rng(0)
    pos = rng.uniform([0, 0, 0], [0.08, 0.02, 0.14], (5000, 3))
    vel = rng.normal(size=(5000, 3))
    box = AreaBox("b", 0.01, 0.05, 0.03, 0.09)
    v, n = band_velocity(pos, vel, box, 0.004, 0.008)
    sel = [i for i in range(5000) if 0.01 <= pos[i, 0] <= 0.05 and 0.03 <= pos[i, 2] <= 0.09
           and 0.004 <= pos[i, 1] <= 0.008]
    assert n == len(sel) and v == pytest.approx(-1e3 * vel[sel, 2].mean(), rel=1e-12)
    assert math.isnan(band_velocity(pos, vel, box, 0.03, 0.04)[0])


def test_clog_values_tell_a_clog_from_an_emptied_bin():
    from sweeps.studies.experiments import clog_values, fill_values

    base = {"discharge": {"opened_at_s": 0.5, "last_outflow_s": 3.25, "discharged_g": 420.0}}
    clog = clog_values({**base, "status": "jammed", "end": {"over_outlet": 7}})
    assert clog == {"clogged": 1.0, "clog_time": pytest.approx(2.75), "discharged_mass": pytest.approx(0.42)}
    empty = clog_values({**base, "status": "jammed", "end": {"over_outlet": 0}})
    flowing = clog_values({**base, "status": "ok", "end": {"over_outlet": 30}})
    for v in (empty, flowing):  # did not clog: the time and mass are above the observation
        assert v["clogged"] == 0.0 and v["clog_time"] == math.inf and v["discharged_mass"] == math.inf
    f = fill_values({"fill": {"particles": 900, "mass_kg": 0.11, "packing_fraction_free_volume": 0.58}})
    assert f == {"fill_particle_count": 900.0, "fill_mass": 0.11, "fill_packing_fraction": 0.58}


@pytest.mark.parametrize("kw", [{"size_spread": 0.3},
                                {"size_distribution": "discrete", "psd_diameters_mm": (3.0, 5.0),
                                 "psd_number_fractions": (0.2, 0.8)}])
def test_mean_cubed_radius_against_the_draws(kw):
    """E[r³] (closed form: r³ (1 + s²) uniform in r; Σ f r³ discrete) against the mean of 2·10⁵ draws, 4 σ."""
    from sweeps.config import ParticlesConfig

    pc = ParticlesConfig(**kw)
    r3 = pc.draw_radii(200_000, np.random.default_rng(2)) ** 3
    assert abs(pc.mean_cubed_radius - r3.mean()) < 4 * r3.std() / math.sqrt(len(r3))
