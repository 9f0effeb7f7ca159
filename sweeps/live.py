"""What a run shows while it computes: a rate meter (steps per second, real-time factor) and the
rich live panel of ``tdem run``.

The real-time factor is wall-clock seconds per simulated second: 1 is real time, 60 means a
second of flow takes a minute to compute. The meter reports it over the whole run and over the
last few seconds of wall time (what the flow costs now: a settled bed and a discharging one do
not cost the same).
"""

import time
from collections import deque

#: wall seconds between updates of the panel
PANEL_PERIOD_S = 0.5


class RateMeter:
    """Simulated time and steps against the wall clock, with time the user paused taken out.

    Parameters
    ----------
    window_s : float
        Wall seconds the recent rates are taken over.
    clock : callable
        Wall clock in seconds (tests pass a fake one).
    """

    def __init__(self, window_s: float = 5.0, clock=time.perf_counter):
        self.window_s = float(window_s)
        self.clock = clock
        self.paused_s = 0.0
        self._start = None  # (wall, sim time, steps) of the first tick
        self._ticks: deque = deque()
        self._pause_start = None

    def tick(self, sim_time: float, steps: int) -> None:
        """Record the run's clock and step count now."""
        w = self.clock() - self.paused_s
        if self._start is None:
            self._start = (w, sim_time, steps)
        self._ticks.append((w, sim_time, steps))
        while len(self._ticks) > 2 and w - self._ticks[1][0] >= self.window_s:
            self._ticks.popleft()

    def pause(self) -> None:
        """Stop counting wall time (until :meth:`resume`)."""
        if self._pause_start is None:
            self._pause_start = self.clock()

    def resume(self) -> None:
        if self._pause_start is not None:
            self.paused_s += self.clock() - self._pause_start
            self._pause_start = None

    @staticmethod
    def _rates(a, b) -> tuple[float, float]:
        dw, ds, dn = b[0] - a[0], b[1] - a[1], b[2] - a[2]
        factor = dw / ds if ds > 0 else float("nan")
        sps = dn / dw if dw > 0 else float("nan")
        return factor, sps

    def factor(self, recent: bool = False) -> float:
        """Real-time factor, wall s per simulated s (NaN before time has advanced)."""
        if len(self._ticks) < 2:
            return float("nan")
        return self._rates(self._ticks[0] if recent else self._start, self._ticks[-1])[0]

    def steps_per_s(self, recent: bool = True) -> float:
        if len(self._ticks) < 2:
            return float("nan")
        return self._rates(self._ticks[0] if recent else self._start, self._ticks[-1])[1]

    def wall_s(self) -> float:
        """Wall seconds since the first tick, pauses excluded."""
        return 0.0 if self._start is None else self._ticks[-1][0] - self._start[0]

    def steps_for(self, wall_s: float, most: int = 100_000) -> int:
        """Steps that take about ``wall_s`` at the recent rate (1 until a rate is known)."""
        sps = self.steps_per_s()
        if not sps > 0:
            return 1
        return max(1, min(most, int(sps * wall_s)))


def panel_fields(run, meter: RateMeter) -> dict[str, str]:
    """The figures the live panel shows, as labelled strings (the panel's content, testable).

    Parameters
    ----------
    run : sweeps.run.ExchangerRun
    meter : RateMeter
        Ticked by the caller.
    """
    sim, book, cfg = run.sim, run.bookkeeping, run.cfg
    t = sim.time
    if book.t_open is None:  # the fill ends at settle_s plus the top-up rounds that level the bed
        clock = f"{t:.3f} s of {cfg.run.settle_s:g} s fill"
        left = max(0.0, cfg.run.settle_s - t) + cfg.run.discharge_s
    else:
        clock = f"{t:.3f} s, {t - book.t_open:.3f} of {cfg.run.discharge_s:g} s discharge"
        left = max(0.0, book.t_open + cfg.run.discharge_s - t)
    q_now = run.rows[-1]["mass_flow_gps"] if run.rows and book.phase == "discharge" else 0.0
    q_mean = run.mean_mass_flow_gps()
    f_run, f_now = meter.factor(), meter.factor(recent=True)
    eta = f_now * left if f_now == f_now else float("nan")
    fields = {
        "phase": book.phase + ("" if book.phase != "discharge" or run.outlet_open else " (gate closed)"),
        "time": clock,
        "particles": f"{sim.particles.count():,}",
        "mass flow": f"{q_now:.1f} g/s now, {q_mean:.1f} g/s since opening",
        "discharged": f"{1e3 * book.discharged_mass:.1f} g ({book.discharged_count:,} particles)",
        "steps/s": _num(meter.steps_per_s(), "{:,.0f}"),
        "real-time factor": f"{factor_text(f_now)} wall s per simulated s now, {factor_text(f_run)} overall",
        "wall": f"{meter.wall_s():.0f} s, about {_num(eta, '{:.0f}')} s to go",
    }
    return fields


def _num(x: float, fmt: str) -> str:
    return fmt.format(x) if x == x else "-"


def factor_text(f: float) -> str:
    """A real-time factor as text: three figures, whole numbers from 1000 up, "-" when unknown."""
    return _num(f, "{:,.0f}" if f >= 1000 else "{:.3g}")


class LivePanel:
    """The rich panel ``tdem run`` shows in the terminal while it computes (a run watcher).

    Parameters
    ----------
    run : sweeps.run.ExchangerRun
    console : rich.console.Console, optional
    """

    def __init__(self, run, console=None):
        from rich.live import Live

        self.run = run
        self.meter = RateMeter()
        self._live = Live(self._render(), console=console, refresh_per_second=4, transient=False)
        self._last = -1e9

    def _render(self):
        from rich.panel import Panel
        from rich.table import Table

        t = Table.grid(padding=(0, 2))
        t.add_column(style="bold")
        t.add_column()
        if self.meter.wall_s() > 0 or len(self.run.rows):
            for k, v in panel_fields(self.run, self.meter).items():
                t.add_row(k, v)
        else:
            t.add_row("starting", f"{self.run.g.name}: compiling kernels, filling")
        return Panel(t, title=f"tdem: {self.run.g.name} → {self.run.out}", expand=False)

    def start(self) -> None:
        self._live.start()
        self.run.add_watcher(self)

    def stop(self) -> None:
        self._live.update(self._render())
        self._live.stop()

    def __call__(self, boundary: bool) -> None:
        self.meter.tick(self.run.sim.time, self.run.sim.steps)
        now = time.perf_counter()
        if now - self._last >= PANEL_PERIOD_S:
            self._last = now
            self._live.update(self._render())
        # calls inside a chunk about twice per panel period
        self.run.request_watch_steps(self.meter.steps_for(PANEL_PERIOD_S / 2))
