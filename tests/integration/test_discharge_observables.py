"""The discharge experiment's observables of a measurement set (sweeps/studies/experiments.py): a batch
discharge that clogs, the fill state, a discrete size distribution, the settling criterion and depth bands,
on small slices of a wedge hopper (seconds each), against what the run itself recorded and against
geometry."""

import json
import math

import numpy as np
import pytest

from sweeps.studies import fills
from sweeps.studies.experiments import run_discharge

#: a wedge hopper slice 40 × 12 × 60 mm, no tubes, glass front: a few hundred 4 mm particles
SLICE = {"name": "slice40", "width_mm": 40.0, "depth_mm": 12.0, "height_mm": 60.0, "wedge_height_mm": 20.0,
         "outlet_width_mm": 16.0, "particle_diameter_mm": 4.0, "front_material": "glass"}
MODEL = {"stiffness_scale": 1e-5}


def test_batch_discharge_clogs_with_a_discrete_psd(tmp_path):
    # a 6.5 mm slot is 1.5-1.8 particle diameters: some particles leave, then an arch forms over it
    setup = {"geometry": {**SLICE, "outlet_width_mm": 6.5},
             "particles": {"diameter_mm": 4.0, "size_distribution": "discrete", "psd_diameters_mm": [3.6, 4.4],
                           "psd_number_fractions": [0.5, 0.5]},
             "settle_s": 0.2, "discharge_s": 1.0, "recycle": False, "jam_time_s": 0.15, "out_dir": str(tmp_path),
             "observables": [{"name": q, "quantity": q} for q in ("clogged", "clog_time", "discharged_mass",
                                                                   "fill_particle_count", "fill_mass",
                                                                   "fill_packing_fraction")]}
    out = run_discharge(MODEL, setup, size="full", seed=3)
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["status"] == "jammed" and s["end"]["over_outlet"] > 0 and s["discharge"]["discharged_particles"] > 0, s
    assert out["clogged"] == 1.0
    t_open, t_last = s["discharge"]["opened_at_s"], s["discharge"]["last_outflow_s"]
    assert out["clog_time"] == pytest.approx(t_last - t_open) and 0 <= out["clog_time"] < 1.0
    assert out["discharged_mass"] == pytest.approx(1e-3 * s["discharge"]["discharged_g"])
    # the fill's mass from its two classes: n_small m(3.6) + n_large m(4.4), with n_small + n_large = n
    m = [3628.14 * math.pi / 6 * (d * 1e-3) ** 3 for d in (3.6, 4.4)]
    n = out["fill_particle_count"]
    n_large = (out["fill_mass"] - n * m[0]) / (m[1] - m[0])
    assert n_large == pytest.approx(round(n_large), abs=1e-3 * n) and 0.3 * n < n_large < 0.7 * n
    phi = out["fill_packing_fraction"]
    assert 0.40 < phi < 0.64, phi  # a settled thin slice: its walls loosen the packing
    assert s["fill"]["packing_fraction_free_volume"] == pytest.approx(phi)


def test_a_wider_outlet_starts_from_the_fill_of_the_apparatus_own(tmp_path):
    """A discharge through a wider slot continues the fill made over the apparatus' own (the gate shut);
    the result is the same whether that fill was kept from the discharge at the apparatus' own width or made
    anew; a narrower slot fills anew (its wedge walls would cut into the particles at the lips)."""
    base = {"geometry": SLICE, "particles": {"diameter_mm": 4.0}, "settle_s": 0.15, "discharge_s": 0.2}
    obs = [{"name": "q", "quantity": "mass_flow"}, {"name": "n", "quantity": "fill_particle_count"}]

    def discharge(name, **setup):
        out = tmp_path / name
        res = run_discharge(MODEL, {**base, **setup, "observables": obs, "out_dir": str(out)}, size="full", seed=5)
        return res, (out / "config.toml").read_text()

    fills.clear()
    nominal, _ = discharge("nominal")
    wide, cfg = discharge("wide", outlet_width_mm=20.0)
    assert "start_from" in cfg
    assert wide["n"] == nominal["n"]  # the same fill
    assert wide["q"] > 1.2 * nominal["q"] > 0, (wide, nominal)
    fills.clear()
    again, _ = discharge("again", outlet_width_mm=20.0)
    assert again == wide
    _, cfg = discharge("narrow", outlet_width_mm=12.0)
    assert "start_from" not in cfg


def test_settling_criterion_and_depth_bands(tmp_path):
    box = {"x_mm": [0.0, 40.0], "z_mm": [25.0, 50.0]}
    setup = {"geometry": SLICE, "particles": {"diameter_mm": 4.0}, "settle_s": 1.0, "settle_ke_j": 1e-8,
             "discharge_s": 0.4, "out_dir": str(tmp_path),
             "observables": [{"name": "near", "quantity": "velocity", **box, "y_mm": [0.0, 4.0]},
                             {"name": "far", "quantity": "velocity", **box, "y_mm": [4.0, 12.0]},
                             {"name": "all", "quantity": "velocity", **box, "y_mm": [0.0, 12.0]},
                             {"name": "n", "quantity": "fill_particle_count"}]}
    out = run_discharge(MODEL, setup, size="full", seed=1)
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["status"] == "ok", s["message"]
    # the fill stopped at the criterion, well before settle_s
    assert 0.1 <= s["fill"]["settled_at_s"] < 0.9, s["fill"]
    assert s["discharge"]["opened_at_s"] == pytest.approx(s["fill"]["settled_at_s"], abs=1e-3)
    for k in ("near", "far", "all"):
        assert np.isfinite(out[k]) and out[k] > 0, out
    # the band over the whole depth lies between the near and the far band (a count-weighted mean of them)
    assert min(out["near"], out["far"]) - 1e-9 <= out["all"] <= max(out["near"], out["far"]) + 1e-9
    assert out["n"] == s["fill"]["particles"]


def test_wide_size_spread_fills_to_the_rim_and_resumes_inside_a_lift(tmp_path, monkeypatch):
    """A lattice spaced for the largest particle holds E[r³]/r_max³ = 0.50 of the solids at a uniform spread of
    0.3; filled in lifts, the mini rig's bed (140 mm tall) still reaches the rim: the same fill mass as a
    monosized bed within 10 % (the two differ only by packing, a few per cent) and a packing over the free
    volume above 0.5. A run interrupted while a lift is falling and resumed fills the same bed, bit for bit."""
    from sweeps.config import load_config
    from sweeps.run import ExchangerRun, run_exchanger
    from taichi_dem import runtime

    mono = run_discharge(MODEL, {"settle_s": 0.3, "discharge_s": 0.02, "recycle": False,
                                 "particles": {"diameter_mm": 4.0},
                                 "observables": [{"name": "m", "quantity": "fill_mass"}]}, size="small", seed=4)

    def cfg():
        return load_config(overrides={
            "run": {"geometry": "mini", "seed": 5, "settle_s": 0.3, "discharge_s": 0.02, "execution": "serial",
                    "chunks": 1},
            "particles": {"size_spread": 0.3}, "model": MODEL, "output": {"frame_interval_s": 0.0}})

    straight = run_exchanger(cfg(), tmp_path / "straight")["fill"]
    assert straight["mass_kg"] == pytest.approx(mono["m"], rel=0.10), (straight, mono)
    assert straight["packing_fraction_free_volume"] > 0.5, straight
    assert straight["settled_at_s"] > 0.3 + 0.1  # it took a lift
    runtime.reset()
    original, seen = ExchangerRun.sample, {}

    def interrupt_in_a_lift(self):
        original(self)
        if self.sim.time > 0.35 and self.bookkeeping.lift_until > self.sim.time + 0.05 and not seen:
            seen["t"] = self.sim.time
            raise KeyboardInterrupt

    monkeypatch.setattr(ExchangerRun, "sample", interrupt_in_a_lift)
    assert run_exchanger(cfg(), tmp_path / "split")["status"] == "interrupted" and seen
    monkeypatch.setattr(ExchangerRun, "sample", original)
    runtime.reset()
    resumed = ExchangerRun(cfg(), tmp_path / "split").execute(resume=True)["fill"]
    assert resumed == straight, (seen, resumed, straight)
