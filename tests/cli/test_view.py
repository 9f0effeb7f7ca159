"""`tdem view`: the live window under a virtual X server (Xvfb), its keys through a scripted window,
and the one-line refusal without a display."""

import csv
import json
import os
import shutil
import subprocess
import time
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest
from typer.testing import CliRunner

from sweeps.cli import app

runner = CliRunner()
SHORT = ["-g", "mini", "--seed", "4", "--settle", "0.05", "--duration", "0.1", "--quiet"]
# 6 mm beads (and a slot of 3 of them) on the mini rig: ~650 particles, so a run is mostly start-up
COARSE = "[run]\noutlet_width_mm = 18.0\n[particles]\ndiameter_mm = 6.0\n"
R_MAX = 0.003
HEIGHT_PX = 360
STEEL = np.array([150, 156, 166])


@pytest.fixture(scope="module")
def xvfb():
    """A private X display (":N") from Xvfb, or a skip saying why there is none."""
    exe = shutil.which("Xvfb")
    if exe is None:
        pytest.skip("Xvfb is not installed (apt-get install xvfb; .ci/run installs it)")
    for n in range(140, 160):
        if os.path.exists(f"/tmp/.X11-unix/X{n}") or os.path.exists(f"/tmp/.X{n}-lock"):
            continue
        proc = subprocess.Popen([exe, f":{n}", "-screen", "0", "1280x1024x24", "-nolisten", "tcp"],
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        for _ in range(100):
            if os.path.exists(f"/tmp/.X11-unix/X{n}") or proc.poll() is not None:
                break
            time.sleep(0.05)
        if proc.poll() is None:
            yield f":{n}"
            proc.terminate()
            proc.wait(10)
            return
    pytest.skip("Xvfb did not start on any of the displays :140-:159")


def _rows(path):
    with (path / "timeseries.csv").open() as fh:
        return list(csv.DictReader(fh))


def test_view_draws_the_rig_and_runs_what_tdem_run_runs(tmp_path, xvfb):
    import geometry as geo

    out, shot = tmp_path / "view", tmp_path / "shot.png"
    (tmp_path / "coarse.toml").write_text(COARSE)
    short = ["-c", str(tmp_path / "coarse.toml"), *SHORT]
    res = runner.invoke(app, ["view", *short, "--out", str(out), "--screenshot", str(shot), "--no-hold",
                              "--height-px", str(HEIGHT_PX)], env={"DISPLAY": xvfb})
    assert res.exit_code == 0, res.output
    assert "real-time factor" in res.output
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "ok"
    v = s["view"]
    assert v["frames"] >= 3
    # the budget is 10 % of the run; the first frames come before any cost is known, and a short run
    # under load is noisy: a loose bound that a window drawing every step would break
    assert v["draw_fraction"] < 0.3
    assert s["real_time_factor"] > 0

    img = iio.imread(shot)[..., :3].astype(int)
    g = geo.load_exchanger("mini")
    r_max = R_MAX  # no size spread
    scale = HEIGHT_PX / (g.height + 4 * r_max)  # the frame shows two radii below the slot and above the rim
    header = img.shape[0] - HEIGHT_PX
    assert 20 < header < 100  # the text lines above the views
    assert img.std() > 30  # not blank
    # the tube discs are where the geometry puts them: steel grey at each projected centre
    for t in g.tubes:
        col, row = int(t.x * scale), header + int((g.height + 2 * r_max - t.z) * scale)
        assert np.abs(img[row, col] - STEEL).max() <= 3, (t, img[row, col])
        # and the disc ends at the tube's radius: no steel a third of a radius outside it, all round
        for ang in np.linspace(0.0, 2 * np.pi, 12, endpoint=False):
            rr = 1.33 * t.radius * scale
            ring = img[row + int(rr * np.sin(ang)), col + int(rr * np.cos(ang))]
            assert np.abs(ring - STEEL).max() > 10, (t, ang, ring)
    # dyed layers: the brown bottom band fills the hopper's wedge
    brown = np.array([139, 90, 43])
    wedge = img[header + int((g.height + 2 * r_max - 0.5 * g.wedge_height) * scale)]
    assert (np.abs(wedge - brown).max(axis=1) < 60).sum() > 10

    # the same run as `tdem run`: the same series on disk (wall times aside)
    ref = tmp_path / "run"
    res = runner.invoke(app, ["run", *short, "--out", str(ref)])
    assert res.exit_code == 0, res.output
    a, b = _rows(out), _rows(ref)
    assert len(a) == len(b) > 2
    for ra, rb in zip(a, b, strict=True):
        for k in ra:
            if k != "wall_time_s":
                assert ra[k] == rb[k] or abs(float(ra[k]) - float(rb[k])) <= 1e-9 * max(1.0, abs(float(rb[k]))), k


class ScriptedWindow:
    """A ti.GUI stand-in: presses the keys ``script(view)`` returns at each event poll."""

    running = True

    def __init__(self, script, view):
        self.script, self.view, self.shown, self.saved = script, view, 0, []

    def set_image(self, img):
        self.last = img

    def show(self, file=None):
        self.shown += 1
        if file:
            iio.imwrite(file, np.ascontiguousarray(self.last[:, ::-1].transpose(1, 0, 2)))
            self.saved.append(Path(file))

    def get_events(self, *_filter):
        class E:
            def __init__(self, k):
                self.key = k

        return [E(k) for k in self.script(self.view)]


def test_view_keys_colour_gate_screenshot_and_close(tmp_path):
    """Keys through a scripted window (no X server): colour mode, screenshot, gate shut and reopened,
    pause and single step, then Esc, which ends the run like Ctrl-C with its outputs kept."""
    from sweeps.config import load_config
    from sweeps.view import view_run

    done = []

    def script(view):
        run = view.run
        book = run.bookkeeping
        if not done:
            done.append("g-fill")
            return ["g", "c"]  # the gate is refused while filling; colour by speed
        if book.phase == "discharge" and "close" not in done:
            done.append("close")
            return ["g", "s"]
        if "close" in done and "open" not in done and run.sim.time > book.t_open + 0.03:
            done.append("open")
            view.reopened_at = run.sim.time
            return ["g"]
        if "open" in done and "pause" not in done and run.rows[-1]["t_s"] > view.reopened_at:
            done.append("pause")  # once a sample has seen the gate open again
            return [" "]
        if "pause" in done and "step" not in done:
            done.append("step")
            return ["n"]  # one frame's steps, paused again
        if "step" in done and "quit" not in done:
            done.append("quit")
            return ["Escape"]
        return []

    (tmp_path / "coarse.toml").write_text(COARSE)
    cfg = load_config(tmp_path / "coarse.toml",
                      overrides={"run": {"geometry": "mini", "seed": 5, "settle_s": 0.05, "discharge_s": 0.3},
                                 "output": {"frame_interval_s": 0.0, "sensor_interval_s": 0.01}})
    out = tmp_path / "keys"
    # keys are read at each frame: a budget of 1 reads them at up to 30 frames/s of wall time, so that the
    # script's six steps fall inside the discharge on a loaded machine too (at 0.1 they did not)
    s = view_run(cfg, out, gui_factory=lambda view, res: ScriptedWindow(script, view), hold=False,
                 height_px=HEIGHT_PX, draw_budget=1.0)
    assert done == ["g-fill", "close", "open", "pause", "step", "quit"]
    assert s["status"] == "interrupted" and "window closed" in s["message"]
    assert (out / "checkpoint.npz").exists() and (out / "summary.json").exists()
    assert s["simulation"]["time_s"] < 0.05 + 0.4 + 0.3  # it stopped before the discharge's end
    v = s["view"]
    assert len(v["screenshots"]) == 1 and Path(v["screenshots"][0]).exists()
    assert v["paused_s"] > 0 and s["timings_s"]["paused_s"] == pytest.approx(v["paused_s"], abs=1e-3)
    gates = [int(r["gate_open"]) for r in _rows(out) if r["phase"] == "discharge"]
    assert 0 in gates and gates[-1] == 1  # shut for a while, then open again
    closed_q = [float(r["mass_flow_gps"]) for r in _rows(out) if r["phase"] == "discharge" and r["gate_open"] == "0"]
    assert len(closed_q) >= 2 and closed_q[-1] == 0.0  # nothing leaves a shut gate (once the falling ones are out)
    shot = iio.imread(v["screenshots"][0])
    assert shot.shape[0] > HEIGHT_PX and shot.std() > 30


def test_view_refuses_a_draw_budget_outside_0_1():
    from sweeps.view import LiveView
    from taichi_dem.errors import ConfigError

    for b in (0.0, 1.5):
        with pytest.raises(ConfigError, match=r"draw_budget must be in \(0, 1\]"):
            LiveView(None, draw_budget=b)
    res = runner.invoke(app, ["view", "-g", "mini", "--draw-budget", "2"], env={"DISPLAY": None})
    assert res.exit_code == 2 and "--draw-budget" in res.output


def test_view_without_display_says_so_in_one_line():
    res = runner.invoke(app, ["view", "-g", "mini"], env={"DISPLAY": None})
    assert res.exit_code == 1
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and "no display" in lines[0] and "`tdem run`" in lines[0]
    res = runner.invoke(app, ["view", "-g", "mini"], env={"DISPLAY": ":987"})
    assert res.exit_code == 1 and "no X server answers at DISPLAY=:987" in res.output


def test_view_colours_a_thermal_run_by_temperature(tmp_path):
    """A thermal run adds the colour mode "temperature" (key c cycles through it); its colours are the
    particles' temperatures on the inlet-to-tube scale, so the particles nearest the hot tubes stand out."""
    from sweeps.config import load_config
    from sweeps.view import view_run

    seen = {}

    def script(view):
        run = view.run
        seen.setdefault("modes", view.modes)
        if run.bookkeeping.phase == "discharge" and run.sim.time > run.bookkeeping.t_open + 0.05:
            seen["view"] = view
            return ["Escape"]
        return []

    (tmp_path / "coarse.toml").write_text(COARSE)
    cfg = load_config(tmp_path / "coarse.toml",
                      overrides={"run": {"geometry": "mini", "seed": 5, "settle_s": 0.05, "discharge_s": 0.3},
                                 "output": {"frame_interval_s": 0.0}, "thermal": {"enabled": True}})
    view_run(cfg, tmp_path / "th", gui_factory=lambda view, res: ScriptedWindow(script, view), hold=False,
             height_px=HEIGHT_PX, color_by="temperature", draw_budget=1.0)
    assert seen["modes"] == ("band", "speed", "temperature")
    run = seen["view"].run
    s = run.sim.state()
    a = s["active"]
    colors, bar = run.frame_colors("temperature", None, None, active=a)
    assert bar[2] == "temperature [°C]" and bar[:2] == run.thermal.scale_C()
    # the warmest particle's colour differs from the coldest's, and it sits at a tube
    t = run.sim.temperatures()[a]
    hot, cold = int(np.argmax(t)), int(np.argmin(t))
    assert t[hot] > t[cold] and not np.array_equal(colors[hot], colors[cold])
    pos, rad = s["position"][a][hot], s["radius"][a][hot]
    gap = min(np.hypot(pos[0] - tb.x, pos[2] - tb.z) - tb.radius - rad for tb in run.g.tubes)
    assert gap < 2 * rad
