"""Temperatures follow their particles (sorts, checkpoints); bad thermal input is refused with a message."""

import numpy as np
import pytest

from taichi_dem import Plane, Simulation, ThermalModel, ThermalProperties, WallHeat
from taichi_dem.errors import ConfigError, SimulationError
from tests.physics.thermal_setup import R, interactions, materials, thermal


def bed(model, n=60, seed=0):
    rng = np.random.default_rng(seed)
    g = np.stack(np.meshgrid(np.arange(4), np.arange(4), np.arange(n // 16 + 1), indexing="ij"), -1).reshape(-1, 3)[:n]
    pos = (g + 0.5) * 2.05 * R + rng.normal(0, 0.02 * R, (n, 3))
    walls = [Plane((0, 0, 0), (0, 0, 1), "steel", name="floor")]
    sim = Simulation(materials(1e6), interactions(), walls=walls, capacity=n, precision="f64", thermal=model)
    idx = sim.add_particles(pos, R, "glass", tag=np.arange(n), temperature=rng.uniform(280, 320, n))
    return sim, idx


def test_sort_keeps_temperatures_with_their_particles():
    sim, _ = bed(ThermalModel(
        [ThermalProperties("glass", 1.0, 800.0), ThermalProperties("steel", 16.0, 500.0)],
        contact="none", gas_model="none"))
    sim.run(steps=20)
    before = dict(zip(sim.state()["tag"], sim.temperatures(), strict=True))
    sim.sort_by_cell()
    s = sim.state()
    after = sim.temperatures()
    for k in np.flatnonzero(s["active"]):
        assert after[k] == before[s["tag"][k]]


def test_checkpoint_restores_temperatures_and_wall_heat(tmp_path):
    from taichi_dem import runtime

    model = thermal(walls=[WallHeat("floor", "temperature", 350.0)], c_glass=1.0, interval=5)
    sim, _ = bed(model)
    sim.run(steps=100)
    sim.save_checkpoint(tmp_path / "c.npz")
    sim.run(steps=100)
    ref_t, ref_e = sim.temperatures(), sim.heat.wall_report()["floor"]["energy_J"]
    runtime.reset()
    again, _ = bed(model)
    again.load_checkpoint(tmp_path / "c.npz")
    again.run(steps=100)
    a = again.state()["active"]
    np.testing.assert_allclose(again.temperatures()[a], ref_t[a], rtol=1e-12)
    assert again.heat.wall_report()["floor"]["energy_J"] == pytest.approx(ref_e, rel=1e-12)


def test_temperature_without_a_thermal_model_is_refused():
    sim = Simulation(materials(1e6), interactions(), capacity=2)
    with pytest.raises(ConfigError, match="no thermal model"):
        sim.add_particles([[0, 0, 0]], R, "glass", temperature=300.0)


def test_missing_properties_and_unknown_walls_are_refused():
    with pytest.raises(ConfigError, match="no ThermalProperties for materials"):
        Simulation(materials(1e6), interactions(), capacity=2,
                   thermal=ThermalModel([ThermalProperties("glass", 1.0, 800.0)]))
    with pytest.raises(ConfigError, match="no wall of that name"):
        Simulation(materials(1e6), interactions(), capacity=2, thermal=thermal(walls=[WallHeat("roof", "adiabatic")]))
    with pytest.raises(ConfigError, match="mode must be one of"):
        WallHeat("floor", "cold")


def test_config_names_match_the_registries():
    from sweeps.thermal import CONTACT_MODELS, GAS_MODELS
    from taichi_dem.thermal import CONTACT, GAS

    assert set(CONTACT_MODELS) == set(CONTACT) and set(GAS_MODELS) == set(GAS)


def test_an_unstable_heat_step_stops_with_a_message():
    sim, _ = bed(thermal(c_glass=1e-9, interval=5))
    with pytest.raises(SimulationError, match="lower ThermalModel.interval"):
        sim.run(steps=50)
