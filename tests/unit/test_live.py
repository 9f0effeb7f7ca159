"""The rate meter (real-time factor, steps/s) against hand-made clocks, and the live panel's fields
on a real mini run."""

import math

import pytest

from sweeps.live import LivePanel, RateMeter, factor_text, panel_fields


class Clock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


def test_rate_meter_factor_and_steps_per_second():
    c = Clock()
    m = RateMeter(window_s=5.0, clock=c)
    assert math.isnan(m.factor()) and m.steps_for(1.0) == 1  # no rate before two ticks
    m.tick(0.0, 0)
    # 2 s of wall per 0.01 s of flow (1000 steps of 1e-5 s) for 10 s: factor 200, 500 steps/s
    for k in range(1, 6):
        c.t += 2.0
        m.tick(0.01 * k, 1000 * k)
    assert m.factor() == pytest.approx(200.0)
    assert m.steps_per_s() == pytest.approx(500.0)
    # the flow gets twice as expensive: the recent factor follows within the window, the overall lags
    for k in range(6, 11):
        c.t += 4.0
        m.tick(0.01 * k, 1000 * k)
    assert m.factor(recent=True) == pytest.approx(400.0)
    assert m.factor() == pytest.approx(30.0 / 0.1)
    assert m.steps_for(0.5) == 125  # 250 steps/s now


def test_factor_text():
    assert [factor_text(x) for x in (0.5, 63.24, 999.4, 2673.2, float("nan"))] == ["0.5", "63.2", "999", "2,673", "-"]


def test_rate_meter_leaves_pauses_out():
    c = Clock()
    m = RateMeter(clock=c)
    m.tick(0.0, 0)
    c.t += 1.0
    m.pause()
    c.t += 50.0  # the user looks at a paused window
    m.resume()
    c.t += 1.0
    m.tick(0.02, 400)
    assert m.paused_s == pytest.approx(50.0)
    assert m.wall_s() == pytest.approx(2.0)
    assert m.factor() == pytest.approx(100.0)


def _mini_run(tmp_path, **run):
    from sweeps.config import load_config
    from sweeps.run import ExchangerRun

    cfg = load_config(overrides={"run": {"geometry": "mini", "seed": 2, "settle_s": 0.05, "discharge_s": 0.05, **run},
                                 "output": {"frame_interval_s": 0.0}})
    return ExchangerRun(cfg, tmp_path / "run")


def test_panel_fields_show_the_runs_figures(tmp_path):
    from rich.console import Console

    r = _mini_run(tmp_path)
    c = Clock()
    meter = RateMeter(clock=c)
    r.add_lattice()
    meter.tick(r.sim.time, r.sim.steps)
    r.advance(0.01, "fill")
    c.t += 3.0
    meter.tick(r.sim.time, r.sim.steps)
    f = panel_fields(r, meter)
    assert set(f) == {"phase", "time", "particles", "mass flow", "discharged", "steps/s", "real-time factor", "wall"}
    assert f["phase"] == "fill"
    assert f["time"].startswith(f"{r.sim.time:.3f} s of 0.05 s fill")
    assert f["particles"] == f"{r.sim.particles.count():,}"
    assert f["steps/s"] == f"{r.sim.steps / 3.0:,.0f}"
    assert f["real-time factor"].startswith(f"{factor_text(3.0 / r.sim.time)} wall s per simulated s now")
    # ETA: the recent factor times what is left of fill and discharge
    left = 0.05 - r.sim.time + 0.05
    assert f["wall"] == f"3 s, about {3.0 / r.sim.time * left:.0f} s to go"

    r.open_outlet()
    r.advance(0.05, "discharge")  # two sensor samples: a mass flow row
    f = panel_fields(r, meter)
    q = r.rows[-1]["mass_flow_gps"]
    assert f["phase"] == "discharge"
    assert f["mass flow"] == f"{q:.1f} g/s now, {r.mean_mass_flow_gps():.1f} g/s since opening"
    assert f["discharged"].startswith(f"{1e3 * r.bookkeeping.discharged_mass:.1f} g")
    r.set_outlet(False)
    assert panel_fields(r, meter)["phase"] == "discharge (gate closed)"

    # the panel is a watcher: it ticks its meter and renders these fields
    console = Console(record=True, width=140, force_terminal=False)
    panel = LivePanel(r, console=console)
    panel.start()
    r.set_outlet(True)
    r.advance(0.01, "discharge")
    panel.stop()
    text = console.export_text()
    for label in ("particles", "mass flow", "steps/s", "real-time factor", f"{r.sim.particles.count():,}"):
        assert label in text
    assert r.timings["watch_s"] > 0
