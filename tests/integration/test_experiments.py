"""Virtual experiments at size="small" (sweeps/studies/experiments.py), against theory where there is one.

Each run takes seconds to ~25 s on a busy 2-core machine (kernels compile on a process's first run).
"""

import math

import pytest

from sweeps.studies.experiments import (
    EXPERIMENTS,
    mu_r_from_rolling_time,
    run_beaker,
    run_repose,
    run_rolling,
    v_groove_acceleration,
)

SEED_BAR = {"bar_length_mm": 1319.0, "angle_deg": 2.7}


def contact(mu_s=0.268, mu_r=0.001, e=0.5):
    return {"restitution": e, "friction": mu_s, "rolling_friction": mu_r}


def model(mu_s=0.268, mu_r=0.001, rolling_model="epsd"):
    c = contact(mu_s, mu_r)
    return {"rolling_model": rolling_model, "particle_particle": c, "particle_steel": c, "particle_glass": c}


def test_registry():
    assert set(EXPERIMENTS) == {"rolling", "repose", "beaker", "discharge"}


def test_rolling_without_resistance_matches_v_groove_theory():
    # a = g sin θ / (1 + I/(m r_eff²)), r_eff = R cos 45°: g sin θ / 1.8 (not the flat-plate 1.4)
    out = run_rolling(model(rolling_model="none"), SEED_BAR, size="small")
    theta = math.radians(2.7)
    a = 9.81 * math.sin(theta) / (1 + 0.4 / math.cos(math.pi / 4) ** 2)
    assert a == pytest.approx(v_groove_acceleration(theta))
    assert out["rolling_acceleration"] == pytest.approx(a, rel=0.02)
    assert out["rolling_time"] == pytest.approx(math.sqrt(2 * 1.319 / a), rel=0.02)


def test_rolling_time_grows_with_rolling_friction():
    times = [run_rolling(model(mu_r=mu), SEED_BAR, size="small")["rolling_time"] for mu in (0.0, 0.01, 0.03)]
    assert times[0] < times[1] < times[2]
    # with resistance: a = g (sin θ − √2 μr cos θ) / 1.8 (two contacts at 45°)
    theta = math.radians(2.7)
    assert times[2] == pytest.approx(math.sqrt(2 * 1.319 / v_groove_acceleration(theta, 0.03)), rel=0.03)
    # the paper's μ_R = a / (2 g cos θ) = 0.001 does not reproduce its own 11.6 s: that needs μr ≈ 0.031
    assert mu_r_from_rolling_time(11.6, 1.319, theta) == pytest.approx(0.0308, abs=0.0005)


def test_beaker_packing_fraction():
    # Poured (dropped) and settled at the paper's friction, struck off below the surface. Random loose to
    # close packing of monosized spheres is 0.55-0.64. The small beaker is 10 d wide: its nearly empty
    # wall layer takes a larger share, and a dropped frictional bed is loose, so it sits near the low end
    # (~0.56 measured); the seed beaker gave 0.604.
    out = run_beaker(model(), {"particles": {"diameter_mm": 4.0, "density": 3628.14}}, size="small")
    assert 0.55 < out["packing_fraction"] < 0.64
    assert out["bulk_density"] == pytest.approx(out["packing_fraction"] * 3628.14)


def test_repose_angle_increases_with_friction():
    low = run_repose(model(mu_s=0.1, mu_r=0.001), {}, size="small")["repose_angle"]
    high = run_repose(model(mu_s=0.5, mu_r=0.05), {}, size="small")["repose_angle"]
    assert high > low
    assert math.radians(3) < low < math.radians(35)
    assert math.radians(10) < high < math.radians(45)
