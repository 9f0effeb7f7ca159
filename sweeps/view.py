"""``tdem view``: the run of ``tdem run`` (same config, same outputs on disk), drawn live in a window.

The window (Taichi's ``ti.GUI``, X11 on Linux) shows the front view through the glass and the
side view, drawn by the off-screen renderer that writes the run's GIF frames
(:mod:`taichi_dem.render`), from the solver's own particle fields: each frame copies only the
positions, radii, active flags and the colouring field (tag or velocity). Above the
views: simulated time, particle count, mass flow and the real-time factor.

The view is a watcher of :class:`sweeps.run.ExchangerRun` and draws between its steps. The frame
rate adapts so that drawing costs at most a share ``b`` of the run's wall time (``draw_budget``,
:data:`DRAW_BUDGET` by default): after a frame that took ``d`` seconds the next one waits
``d (1 − b) / b`` seconds of computing (and at least ``1 / MAX_FPS``). Keys are read at each frame, so a
smaller budget also answers keys later; ``b = 1`` draws (and reads keys) at up to ``MAX_FPS``. What
drawing cost is written to ``summary.json`` (``view``).

Keys: space pause/resume, n (or →) one frame's steps then pause, c colour mode, g outlet gate
(during the discharge), s screenshot (``view_<t>s.png`` in the run folder), Esc / q / closing the
window ends the run like Ctrl-C: summary and checkpoint are written, ``--resume`` continues it.
"""

import os
import socket
import sys
import time

import numpy as np

from sweeps.live import RateMeter, factor_text

#: most of the run's wall time drawing may take
DRAW_BUDGET = 0.10
#: frames per second at most (a cheap frame does not need more)
MAX_FPS = 30.0
#: window refreshes per second while paused or holding the last frame
IDLE_FPS = 20.0
KEYS = "[space] pause  [n] step  [c] colour  [g] gate  [s] screenshot  [esc] quit"


def display_problem() -> str | None:
    """Why no window can be opened here, or None when an X display answers (Linux; elsewhere None)."""
    if not sys.platform.startswith("linux"):
        return None
    d = os.environ.get("DISPLAY", "")
    if not d:
        return "no display (DISPLAY is not set)"
    host, _, rest = d.rpartition(":")
    num = rest.split(".")[0]
    if not num.isdigit():
        return f"no display (DISPLAY={d!r} is not of the form host:N)"
    try:
        if host in ("", "unix"):
            with socket.socket(socket.AF_UNIX) as s:
                s.settimeout(2.0)
                s.connect(f"/tmp/.X11-unix/X{num}")
        else:
            socket.create_connection((host, 6000 + int(num)), timeout=2.0).close()
    except OSError as e:
        return f"no display (no X server answers at DISPLAY={d}: {e.strerror or e})"
    return None


#: colour modes, in the order key c cycles them (those of ExchangerRun.frame_colors; a thermal run adds
#: "temperature")
COLOR_MODES = ("band", "speed")


class LiveView:
    """A window that draws an :class:`~sweeps.run.ExchangerRun` as it advances (a run watcher).

    Parameters
    ----------
    run : sweeps.run.ExchangerRun
    height_px : int
        Height of the views in the window.
    color_by : str, optional
        First colour mode (default: the run's ``output.color_by``).
    gui_factory : callable, optional
        ``gui_factory(view, (width, height))`` returning a ``ti.GUI``-like window (tests).
    draw_budget : float, optional
        Share of the run's wall time drawing may take, in (0, 1] (default :data:`DRAW_BUDGET`).
    """

    def __init__(self, run, height_px: int = 480, color_by: str | None = None, gui_factory=None,
                 draw_budget: float | None = None):
        from taichi_dem import render
        from taichi_dem.errors import ConfigError

        draw_budget = DRAW_BUDGET if draw_budget is None else draw_budget
        if not 0.0 < draw_budget <= 1.0:
            raise ConfigError(f"draw_budget must be in (0, 1] (a share of the wall time), got {draw_budget}")
        self.draw_budget = float(draw_budget)
        self.run = run
        lo, hi = run.frame_bounds()
        self.front = render.Renderer((lo, hi), view="front", height_px=height_px)
        self.side = render.Renderer((lo, hi), view="side", height_px=height_px)
        seg_f, seg_s = run.wall_outlines()
        self.recorder = render.FrameRecorder(self.front, self.side, tubes=[(t.x, t.z, t.radius) for t in run.g.tubes],
                                             segments_front=seg_f, segments_side=seg_s, keep=False)
        self.modes = COLOR_MODES + (("temperature",) if run.thermal is not None else ())
        self.mode = color_by or run.cfg.output.color_by
        if self.mode not in self.modes:
            raise ValueError(f"color_by must be one of {list(self.modes)}, got {self.mode!r}")
        self.meter = RateMeter()
        self._gui_factory = gui_factory
        self.gui = None
        self.image = None  # the window's content, (H, W, 3) uint8, row 0 at the top
        self.header_px = 46
        # the colour bar's panel, reserved in every mode so the window keeps its size
        probe = np.zeros((height_px, 1, 3), np.uint8)
        self._bar_px = max(render.add_colorbar(probe, 0.0, 150.0, label).shape[1] - 1
                           for label in ("speed [mm/s]", "temperature [°C]"))
        self.paused = False
        self.closed = False
        self.frames = 0
        self.draw_s = 0.0
        self.paused_s = 0.0
        self._cost = 0.0  # wall seconds of the last frame
        self._last_end = -1e9
        self._step_once = False
        self._note = ""  # a one-off message in the header (e.g. a refused key)
        self._note_until = 0.0
        self.screenshots: list = []
        self._redraw_now = False

    # ------------------------------------------------------------------ drawing
    def frame_period(self) -> float:
        """Wall seconds of computing between frames that keep drawing within the budget."""
        return max(1.0 / MAX_FPS, self._cost * (1.0 - self.draw_budget) / self.draw_budget)

    def _colors(self, a):
        p = self.run.sim.particles
        tag = p.tag.to_numpy()[a] if self.mode == "band" else None
        vel = p.vel.to_numpy()[a] if self.mode == "speed" else None
        return self.run.frame_colors(self.mode, tag, vel, active=a)

    def header(self) -> str:
        run, sim = self.run, self.run.sim
        book = run.bookkeeping
        q_now = run.rows[-1]["mass_flow_gps"] if run.rows and book.phase == "discharge" else 0.0
        gate = "open" if run.outlet_open else "closed"
        f = self.meter.factor(recent=True)
        share = self.draw_share()
        state = "PAUSED  " if self.paused else ("" if run.status == "running" else f"{run.status.upper()}  ")
        lines = [
            f"{state}t = {sim.time:.3f} s  {book.phase}, gate {gate}   N = {sim.particles.count():,}   "
            f"Q = {q_now:.1f} g/s (mean {run.mean_mass_flow_gps():.1f})",
            f"real-time factor {factor_text(f)} wall s per simulated s   window {100 * share:.1f} % of it   "
            if f == f else "real-time factor: measuring   "
            f"colour: {self.mode}",
            self._note if self._note and time.perf_counter() < self._note_until else KEYS,
        ]
        return "\n".join(lines)

    def draw_share(self) -> float:
        """Fraction of the run's wall time (pauses excluded) spent drawing so far."""
        wall = self.meter.wall_s()
        return self.draw_s / wall if wall > 0 else 0.0

    def compose(self):
        """Render the current state into the window's image (header + front and side views)."""
        from taichi_dem import render

        p = self.run.sim.particles
        a = p.active.to_numpy().astype(bool)
        colors, self.recorder.colorbar = self._colors(a)
        img = self.recorder.capture(p.pos.to_numpy()[a], p.radius.to_numpy()[a], colors)
        w = self.front.width + 6 + self.side.width + self._bar_px
        canvas = np.full((self.header_px + img.shape[0], w, 3), 255, np.uint8)
        canvas[self.header_px:, : img.shape[1]] = img[:, :w]
        canvas[: self.header_px] = render.add_caption(canvas[: self.header_px], self.header())
        self.image = canvas
        return canvas

    def _show(self, path=None) -> None:
        if self.closed:
            return
        h, w = self.image.shape[:2]
        if self.gui is None:
            self.gui = self._open((w, h))
        self.gui.set_image(np.ascontiguousarray(self.image.transpose(1, 0, 2)[:, ::-1]))
        self.gui.show(os.fspath(path) if path else None)

    def _open(self, res):
        if self._gui_factory is not None:
            return self._gui_factory(self, res)
        import taichi as ti

        gui = ti.GUI(f"tdem view: {self.run.g.name}", res=res, background_color=0xFFFFFF)
        gui.fps_limit = None  # the view paces itself
        return gui

    def draw(self) -> None:
        """Compose a frame and put it in the window; its cost is booked against the budget."""
        t0 = time.perf_counter()
        self.compose()
        self._show()
        self._cost = time.perf_counter() - t0
        self._last_end = time.perf_counter()
        self.draw_s += self._cost
        self.frames += 1
        self._book()

    def _book(self) -> None:
        self.run.summary_extra["view"] = {
            "frames": self.frames, "draw_s": round(self.draw_s, 3), "paused_s": round(self.paused_s, 3),
            "draw_fraction": round(self.draw_share(), 4), "draw_budget": self.draw_budget,
            "screenshots": [os.fspath(p) for p in self.screenshots]}

    def screenshot(self, path=None):
        """Write the window's content as PNG (default ``view_<t>s.png`` in the run folder); the path."""
        if path is None:
            path = self.run.out / f"view_{self.run.sim.time:.3f}s.png"
        if self.image is None:
            self.compose()
        if self.gui is not None and not self.closed:
            self._show(path)  # the window's own screenshot of what it shows
        else:
            from taichi_dem import render

            render.write_png(self.image, path)
        self.screenshots.append(path)
        self._book()
        return path

    # ------------------------------------------------------------------ keys
    def handle_key(self, key: str) -> None:
        """Act on one key (``ti.GUI`` key names)."""
        k = key.lower() if len(key) == 1 else key
        if k == " ":
            self.paused = not self.paused
        elif k in ("n", "Right"):
            self.paused, self._step_once = True, True
        elif k == "c":
            self.mode = self.modes[(self.modes.index(self.mode) + 1) % len(self.modes)]
            self._redraw_now = True
        elif k == "g":
            if self.run.bookkeeping.phase != "discharge":
                self._say(f"the gate opens at the end of the fill (t = {self.run.cfg.run.settle_s:g} s)")
            else:
                self.run.set_outlet(not self.run.outlet_open)
        elif k == "s":
            self._say(f"saved {self.screenshot()}")
        elif k in ("Escape", "q", "WMClose"):
            self.close()

    def _say(self, text: str, seconds: float = 4.0) -> None:
        self._note, self._note_until = text, time.perf_counter() + seconds

    def close(self) -> None:
        """Close the window; the run ends at once, as after Ctrl-C (outputs kept, resumable)."""
        if not self.closed:
            self.closed = True
            self.run.stop(f"window closed by the user at t = {self.run.sim.time:.3f} s")
            if self.gui is not None:
                self.gui.running = False

    def shut(self) -> None:
        """Close the window (the run has ended)."""
        self.closed = True
        if self.gui is not None and hasattr(self.gui, "close"):
            self.gui.close()
        self.gui = None

    def _events(self) -> None:
        if self.gui is None or self.closed:
            return
        import taichi as ti

        for e in self.gui.get_events(ti.GUI.PRESS):
            self.handle_key(e.key)
        if not self.gui.running:
            self.close()

    def _idle(self) -> None:
        """While paused: keep the window alive and answer keys (time here is not the run's)."""
        t0 = time.perf_counter()
        self.meter.pause()
        self.compose()  # the state it stopped at, marked PAUSED
        while self.paused and not self.closed and not self._step_once:
            self._redraw_now = False
            self._events()
            if self._redraw_now or self._note:
                self.compose()
            self._show()
            time.sleep(1.0 / IDLE_FPS)
        self._step_once = False
        self.meter.resume()
        dt = time.perf_counter() - t0
        self.paused_s += dt
        self.run.timings["paused_s"] = self.run.timings.get("paused_s", 0.0) + dt
        self._book()

    # ------------------------------------------------------------------ the watcher
    def __call__(self, boundary: bool) -> None:
        if self.closed:
            return
        sim = self.run.sim
        self.meter.tick(sim.time, sim.steps)
        self._redraw_now = False
        if self.frames == 0 or time.perf_counter() - self._last_end >= self.frame_period() or self.paused:
            self.draw()
            self._events()
        if self.paused and not self.closed:
            self._idle()
        # called about twice per frame period, so a frame is never much late
        self.run.request_watch_steps(self.meter.steps_for(0.5 * self.frame_period()))

    def hold(self) -> None:
        """After the run: show its last state until the window is closed (keys still work)."""
        self.paused = False
        while not self.closed:
            self._redraw_now = False
            self._events()
            if self.closed:
                break
            if self._redraw_now or self._note:
                self.compose()
            self._show()
            time.sleep(1.0 / IDLE_FPS)


def view_run(cfg, out_dir, progress: bool = False, resume: bool = False, height_px: int = 480,
             color_by: str | None = None, screenshot=None, hold: bool = True, gui_factory=None,
             draw_budget: float | None = None) -> dict:
    """Run one exchanger discharge as :func:`sweeps.run.run_exchanger` does, drawn in a live window.

    Parameters
    ----------
    screenshot : path, optional
        Also write the last frame here (PNG) when the run ends.
    hold : bool
        Keep the window open on the last frame until it is closed.
    draw_budget : float, optional
        Share of the run's wall time drawing may take, in (0, 1] (:class:`LiveView`).

    Returns
    -------
    dict
        The summary (also in summary.json), with a ``view`` section: frames, drawing time and its
        share of the run's wall time.
    """
    from sweeps.run import ExchangerRun

    run = ExchangerRun(cfg, out_dir, progress=progress)
    view = LiveView(run, height_px=height_px, color_by=color_by, gui_factory=gui_factory, draw_budget=draw_budget)
    run.add_watcher(view)
    summary = run.execute(resume=resume)
    if not view.closed:
        view.draw()  # the last state, with the run's status
    if screenshot is not None:
        view.screenshot(screenshot)
    if hold:
        view.hold()
    view.shut()
    return summary
