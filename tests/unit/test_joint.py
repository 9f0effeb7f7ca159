"""The joint seed-rig calibration: the design and configs, the job runner's resume, and the posterior on a
response with a known answer."""

from __future__ import annotations

import math

import numpy as np
import pytest

from geometry.exchanger import load_exchanger
from sweeps.config import load_config
from sweeps.studies import joint, joint_fit


def test_design_fills_the_priors_and_is_reproducible():
    pts = joint.design()
    assert len(pts) == joint.DESIGN_POINTS
    assert pts == joint.design()
    for k, (lo, hi, _) in joint.PRIORS.items():
        v = np.array([p[k] for p in pts])
        assert np.all((v >= lo) & (v <= hi)), k
        # a space-filling design: every quarter of each range holds a point
        assert len(set(np.floor(4 * (v - lo) / (hi - lo)).astype(int))) == 4, k


def test_configs_load_and_set_the_stated_parameters(tmp_path):
    joint.write_configs(tmp_path)
    p = joint.points()["p03"]
    cfg = load_config(tmp_path / "configs" / "p03.toml")
    assert cfg.model.particle_glass.friction == pytest.approx(p["glass_mu_s"])
    assert cfg.model.particle_particle.rolling_friction == pytest.approx(p["pp_mu_r"])
    assert cfg.model.particle_steel.rolling_friction == joint.STEEL_MU_R
    assert cfg.run.settle_s + cfg.run.discharge_s == pytest.approx(joint.T_STATE + joint.CONTINUE_S)
    fill = load_config(tmp_path / "configs" / "fill.toml")
    assert fill.run.settle_s + fill.run.discharge_s == pytest.approx(joint.T_STATE)
    assert fill.run.start_from is None and cfg.run.start_from.endswith("state/checkpoint.npz")


def test_layout_moves_only_the_lower_pair(tmp_path):
    seed = load_exchanger("seed")
    path = tmp_path / "g.toml"
    path.write_text(joint.layout_geometry("gap25"))
    g = load_exchanger(path)
    lower = sorted(t.x for t in g.tubes if abs(t.z - 0.175) < 1e-9)
    assert lower == pytest.approx([0.0354, 0.1646])
    assert lower[0] - 0.0254 == pytest.approx(2.5 * seed.particle_diameter)
    upper = [(t.x, t.z) for t in g.tubes if t.z > 0.2]
    assert upper == [(t.x, t.z) for t in seed.tubes if t.z > 0.2]
    assert (g.width, g.outlet_width, g.height) == (seed.width, seed.outlet_width, seed.height)


def test_a_run_with_a_checkpoint_is_resumed(tmp_path):
    job = next(j for j in joint.jobs(tmp_path) if j.name == "p00")
    assert "--resume" not in joint.argv_of(job)
    (tmp_path / "runs" / "p00").mkdir(parents=True)
    (tmp_path / "runs" / "p00" / "checkpoint.npz").write_bytes(b"")
    argv = joint.argv_of(job)
    assert argv[1:4] == ("run", "--resume", str(tmp_path / "runs" / "p00"))
    assert job.after == ("fill",)


def _fake(theta_true: dict, noise: float, seed: int):
    """A campaign whose responses are known: linear in the scaled parameters plus one interaction."""
    rng = np.random.default_rng(seed)
    pts = joint.points()
    coef = {"mass_flow": (0, [0, 0, -40, 0, -15]), "v_a_wall": (0, [-2, -1, -2, 0, 0]),
            "v_b_wall": (0, [-1, 0, -2, -1, 0]), "v_c_wall": (0, [-1, 0, -1, 0, -1]),
            "v_d_wall": (0, [-1, 0, -1, 0, -1]), "bulk_density": (2100, [-20, 0, -40, -20, 0]),
            "repose_angle": (22, [0, 0, 4, 2, 1])}

    def f(row, x):
        c0, c = coef[row]
        inter = 10 * x[..., 2] * x[..., 4] if row == "mass_flow" else 0
        return c0 + np.asarray(x) @ np.array(c, float) + inter

    xb = joint_fit.scaled([joint.BASELINE])[0]
    data = {}
    for n, p in pts.items():
        x = joint_fit.scaled([p])[0]
        sh = {r: f(r, x) - f(r, xb) + (0 if n == "base" else rng.normal(0, noise)) for r in joint_fit.RIG_ROWS}
        data[n] = {"params": p, "mass_flow_shift": (sh["mass_flow"], noise),
                   "track_shift": {a: sh[f"v_{a}_wall"] for a in "abcd"},
                   "bulk_density": f("bulk_density", x) + rng.normal(0, 5), "repose_deg": f("repose_angle", x)
                   + rng.normal(0, 0.5)}
    xt = joint_fit.scaled([theta_true])[0]
    ref = {r: (f(r, xb), 0.3) for r in joint_fit.RIG_ROWS}
    meas = {r: (float(f(r, xt)), 0.3 if r in joint_fit.RIG_ROWS else (5.0 if r == "bulk_density" else 0.5))
            for r in joint_fit.ROWS}
    return data, ref, meas


def test_posterior_recovers_a_known_point():
    truth = {"glass_mu_s": 0.12, "glass_mu_r": 0.02, "pp_mu_s": 0.15, "pp_mu_r": 0.01, "steel_mu_s": 0.40}
    data, ref, meas = _fake(truth, noise=0.2, seed=3)
    emus = joint_fit.emulators(data)
    s = joint_fit.summarise(joint_fit.posterior(emus, ref, meas, n=2**13), meas)
    for k in ("glass_mu_s", "pp_mu_s", "steel_mu_s"):  # the parameters the fake responses pin down
        q = s["params"][k]
        assert q["q05"] <= truth[k] <= q["q95"], (k, q)
        lo, hi, _ = joint.PRIORS[k]
        assert q["q95"] - q["q05"] < 0.5 * (hi - lo), (k, q)
    assert s["chi2_best"]["all"] < 2 * len(joint_fit.ROWS)
    # the roll-test set is far from the truth here: its χ² is the larger
    far = joint_fit.posterior(emus, ref, meas, n=64, fixed=dict(joint.BASELINE))
    z2 = sum((far["mean"][r][0] - meas[r][0]) ** 2 / (far["var"][r][0] + meas[r][1] ** 2) for r in joint_fit.ROWS)
    assert z2 > 10 * s["chi2_best"]["all"]
    assert math.isfinite(s["effective_samples"])


def test_the_roll_test_set_scores_its_reference(tmp_path):
    """Through the emulators, the roll-test set's rig rows are its calibrated values (its shift is zero)."""
    truth = dict(joint.BASELINE)
    data, ref, meas = _fake(truth, noise=0.2, seed=4)
    emus = joint_fit.emulators(data)
    b = joint_fit.baseline_chi2(emus, ref, meas)
    for r in joint_fit.RIG_ROWS:  # the measurement is the truth, the reference is exact: z ≈ 0
        assert abs(b["z"][r]) < 1.5, (r, b["z"][r])
    res = {"roll_test_set": b, "all_rows": joint_fit.summarise(joint_fit.posterior(emus, ref, meas, n=512), meas)}
    res["rig_rows"] = res["all_rows"]
    paths = joint_fit.plot(res, tmp_path)
    assert all(p.stat().st_size > 5000 for p in paths)


def test_archived_nodes_change_only_what_their_configs_name():
    nodes = joint_fit.archived()
    steel = nodes["s13_steel045"]["params"]
    assert steel["steel_mu_s"] == pytest.approx(0.45)
    assert {k: v for k, v in steel.items() if k != "steel_mu_s"} == {
        k: v for k, v in joint.BASELINE.items() if k != "steel_mu_s"}
    both = nodes["s13_calmat"]["params"]
    assert (both["pp_mu_s"], both["pp_mu_r"]) == pytest.approx((0.10, 0.003))
    assert nodes["mat_pp_0.100_0.0030"]["repose_deg"] == pytest.approx(17.0, abs=0.01)
    for n in nodes.values():  # every node lies inside the priors
        for k, (lo, hi, _) in joint.PRIORS.items():
            assert lo <= n["params"][k] <= hi, (k, n["params"][k])


def test_a_finished_job_goes_to_the_store_and_comes_back(tmp_path):
    from sweeps.store import RunStore

    root, store = tmp_path / "c", RunStore(tmp_path / "store")
    joint.write_configs(root)
    job = next(j for j in joint.jobs(root) if j.name == "mat_p02")
    job.done.parent.mkdir(parents=True)
    job.done.write_text('{"repose_deg": 20.0}')
    joint.to_store(job, root, store)
    job.done.unlink()
    assert joint.from_store(job, root, store)
    assert job.done.read_text() == '{"repose_deg": 20.0}'
    other = next(j for j in joint.jobs(root) if j.name == "mat_p03")
    assert not joint.from_store(other, root, store)
    layout = next(j for j in joint.jobs(root) if j.name == "layout_gap25")
    assert joint.store_key(joint.jobs(root)[0], root) != joint.store_key(layout, root)
