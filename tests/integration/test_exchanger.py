"""Exchanger runs on the small presets: stiffness independence, interruption, recycling."""

import csv
import json

import numpy as np
import pytest

from sweeps.config import load_config
from sweeps.run import ExchangerRun, Sample, run_exchanger

#: Stated margin: the steady mass flow may change by at most this fraction (plus 3 combined
#: standard errors of the two short runs) when the stiffness is quadrupled.
#: What these two checks can resolve: one 0.5 s realisation per case on the mini preset, so the
#: noise term is the within-run standard error of each flow, not a spread of replicates, and the
#: bound is 10 % + 3 σ of the pair. They catch a jam, a blow-up or a change of the flow by tens of per
#: cent; they do not show that stiffness or precision leave the flow unchanged at the few-per-cent
#: level a user would notice. That needs replicate runs (independent fills, their means and spread)
#: per case, which costs more than the suite's time allows; it belongs in a validation sweep.
STIFFNESS_MARGIN = 0.10
#: the same margin for f32 (default) against f64
PRECISION_MARGIN = 0.10


def mini(**run):
    base = {"geometry": "mini", "settle_s": 0.25, "discharge_s": 0.8}
    base.update(run)
    return load_config(overrides={"run": base, "output": {"frame_interval_s": 0.0}})


def _steady_flow(cfg, out):
    s = run_exchanger(cfg, out)
    assert s["status"] == "ok" and s["steady"]["detected"]
    return s["steady"]["mass_flow_gps"]


# 14 mm slot (3.5 d) instead of the preset's 12 mm (3 d): a 3 d slot can jam on a chance arch (seen once
# at 4e-4 after a change of summation order: 15 particles out, then none), which is no stiffness effect
FLOW_CASE = {"outlet_width_mm": 14.0, "discharge_s": 0.5}


@pytest.fixture(scope="module")
def reference_flow(tmp_path_factory):
    """The default model (f32, stiffness 1e-4) on the flow case, shared by the comparisons below."""
    return _steady_flow(mini(**FLOW_CASE), tmp_path_factory.mktemp("reference"))


def _same_flow(a, b, margin):
    noise = 3 * np.hypot(a["stderr"], b["stderr"])
    return abs(a["mean"] - b["mean"]) <= margin * a["mean"] + noise


def test_mass_flow_does_not_depend_on_reduced_stiffness(tmp_path, reference_flow):
    b = _steady_flow(mini(**FLOW_CASE).replace(model={"stiffness_scale": 4e-4}), tmp_path / "k4e-4")
    assert _same_flow(reference_flow, b, STIFFNESS_MARGIN), (reference_flow, b)


def test_f32_default_gives_the_f64_mass_flow(tmp_path, reference_flow):
    # f32 is the default for speed; the same run in f64 must give the same steady flow within the margin
    b = _steady_flow(mini(precision="f64", **FLOW_CASE), tmp_path / "f64")
    assert _same_flow(reference_flow, b, PRECISION_MARGIN), (reference_flow, b)


def test_recycling_keeps_the_bed_full_and_counts_residence(tmp_path):
    s = run_exchanger(mini(discharge_s=0.6), tmp_path / "r")
    n_fill = s["fill"]["particles"]
    # the top-up filled the bed to the rim, not until the slots ran out (capacity is sized to the run)
    assert n_fill < 0.97 * s["simulation"]["capacity"]
    assert s["discharge"]["discharged_particles"] > 50
    assert abs(s["steady"]["particles"]["mean"] - n_fill) < 0.03 * n_fill
    assert s["residence_time"]["initial"]["n"] > 0
    rows = (tmp_path / "r" / "timeseries.csv").read_text().splitlines()
    assert len(rows) > 10


def test_sort_keeps_run_arrays_with_their_particles(tmp_path):
    # the run's arrays indexed by slot (insertion time, generation, recycled, the last sample) must
    # be permuted with the particles
    r = ExchangerRun(mini(settle_s=0.1, discharge_s=0.15, sort_interval_s=0.05), tmp_path / "s")
    r.execute()
    assert r.sorts >= 5 and r.t_sorted > 0.2  # every 0.05 s of the fill and the discharge
    st = r.bookkeeping
    st.t_insert = np.arange(r.capacity, dtype=float)  # a distinct value per slot: it reads back the permutation
    before = r.sim.state()
    slots = np.arange(r.capacity)
    r.last_sample = Sample(r.sim.time, before["position"].copy(), slots.copy(), slots % 3 == 0)
    gen, rec = st.generation.copy(), st.recycled.copy()
    r.sort_by_cell()
    perm = st.t_insert.astype(int)
    assert sorted(perm) == list(range(r.capacity)) and not np.array_equal(perm, np.arange(r.capacity))
    after = r.sim.state()
    np.testing.assert_array_equal(after["position"], before["position"][perm])
    np.testing.assert_array_equal(st.generation, gen[perm])
    np.testing.assert_array_equal(st.recycled, rec[perm])
    np.testing.assert_array_equal(r.last_sample.position, before["position"][perm])
    np.testing.assert_array_equal(r.last_sample.generation, perm)
    np.testing.assert_array_equal(r.last_sample.active, perm % 3 == 0)


def test_interrupt_keeps_outputs(tmp_path, monkeypatch):
    calls = {"n": 0}
    original = ExchangerRun.sample

    def sample_then_interrupt(self):
        original(self)
        calls["n"] += 1
        if calls["n"] == 8:
            raise KeyboardInterrupt

    monkeypatch.setattr(ExchangerRun, "sample", sample_then_interrupt)
    out = tmp_path / "i"
    s = run_exchanger(mini().replace(output={"frame_interval_s": 0.05}), out)
    assert s["status"] == "interrupted"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "interrupted"
    assert len((out / "timeseries.csv").read_text().splitlines()) == 1 + 8
    assert (out / "flow.gif").exists() and (out / "checkpoint.npz").exists()


def test_outlet_narrower_than_particle_is_refused(tmp_path):
    from geometry import GeometryError

    with pytest.raises(GeometryError, match="outlet_width"):
        run_exchanger(mini(outlet_width_mm=3.0), tmp_path / "n")


def test_resume_from_checkpoint_continues_exactly(tmp_path):
    from taichi_dem import runtime

    straight = ExchangerRun(mini(discharge_s=0.3), tmp_path / "straight")
    straight.execute()
    ref = straight.sim.state()["position"]
    runtime.reset()
    run_exchanger(mini(discharge_s=0.15), tmp_path / "split")
    runtime.reset()
    resumed = ExchangerRun(mini(discharge_s=0.3), tmp_path / "split")
    s = resumed.execute(resume=True)
    assert s["status"] == "ok"
    assert resumed.sim.time == pytest.approx(straight.sim.time)
    # rebuild timing differs after a resume, the physics does not: same bits
    assert np.array_equal(resumed.sim.state()["position"], ref)
    t = [float(line.split(",")[0]) for line in (tmp_path / "split" / "timeseries.csv").read_text().splitlines()[1:]]
    assert all(b > a for a, b in zip(t, t[1:], strict=False))
    # the samples that span the resume (displacement velocities, mass flow) read as in the straight run
    def rows(run):
        with (tmp_path / run / "timeseries.csv").open() as fh:
            return [{k: (v if k == "phase" else float(v)) for k, v in r.items() if k != "wall_time_s"}
                    for r in csv.DictReader(fh)]
    assert rows("split") == rows("straight")


def test_pour_fill_speed_frames_and_vtk_snapshots(tmp_path):
    import imageio.v3 as iio
    import meshio

    cfg = mini(fill="pour", settle_s=0.3, discharge_s=0.15).replace(
        output={"frame_interval_s": 0.1, "color_by": "speed", "vtk_interval_s": 0.2})
    s = run_exchanger(cfg, tmp_path / "p")
    assert s["status"] == "ok"
    assert s["fill"]["particles"] > 300  # the paper's way: injected at the top with the outlet closed
    vtus = sorted((tmp_path / "p" / "vtk").glob("*.vtu"))
    assert len(vtus) >= 2  # every 0.2 s of fill (plus its top-up) and discharge
    m = meshio.read(vtus[-1])
    assert {"velocity", "radius", "tag"} <= set(m.point_data) and len(m.points) > 300
    frames = iio.imread(tmp_path / "p" / "flow.gif", index=None)
    assert frames.shape[0] >= 4


def test_a_larger_capacity_changes_no_bit_of_a_run(tmp_path):
    """Free slots beyond the particles (a sweep's shared capacity, sweeps.design.shared_capacity) change nothing:
    the same fill, discharge, recycling and sorts give the same positions and the same time series."""
    from sweeps.filling import capacity_of

    cfg = mini(settle_s=0.1, discharge_s=0.2, sort_interval_s=0.04, recycle_interval_s=0.02)
    cap = capacity_of(cfg)
    a = ExchangerRun(cfg, tmp_path / "a")
    assert a.capacity == cap
    a.execute()
    b = ExchangerRun(cfg.replace(run={"max_particles": cap + 300}), tmp_path / "b")
    b.execute()
    assert b.capacity == cap + 300 and a.sorts == b.sorts >= 5
    pa, pb = a.sim.state(), b.sim.state()
    active = pa["active"].astype(bool)
    np.testing.assert_array_equal(pb["active"][:cap].astype(bool), active)
    assert not pb["active"][cap:].any()
    np.testing.assert_array_equal(pa["position"][active], pb["position"][:cap][active])

    def series(folder):
        rows = list(csv.DictReader((folder / "timeseries.csv").open()))
        return [{k: v for k, v in r.items() if "wall" not in k} for r in rows]

    assert series(tmp_path / "a") == series(tmp_path / "b")
