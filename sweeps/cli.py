"""The ``tdem`` command line. Commands are thin: parse, load config, call the library, write a
summary beside the outputs. Heavy imports (Taichi, numpy, trimesh) happen inside commands so
``tdem --help`` is instant."""

import datetime as _dt
import json
import sys
from pathlib import Path
from typing import Annotated

import typer

app = typer.Typer(help="tdem: DEM of granular flow through moving-bed heat exchangers.", no_args_is_help=True,
                  pretty_exceptions_enable=False)
sweep_app = typer.Typer(help="Design sweeps: one run per case, a summary CSV, resumable.", no_args_is_help=True)
geometry_app = typer.Typer(help="Exchanger geometry: presets, volume, mesh export.", no_args_is_help=True)
app.add_typer(sweep_app, name="sweep")
app.add_typer(geometry_app, name="geometry")

OutOpt = Annotated[Path | None, typer.Option("--out", help="Output folder (default: a new folder under runs/).")]
ArchOpt = Annotated[str | None, typer.Option("--arch", help="Backend: cpu (default), cuda, vulkan, metal.")]
SeedOpt = Annotated[int | None, typer.Option("--seed", help="Random seed (fill positions, radii).")]
ConfigOpt = Annotated[Path | None, typer.Option("--config", "-c", help="Run config TOML (see README).")]
GeomOpt = Annotated[str | None, typer.Option("--geometry", "-g", help="Geometry preset name or TOML path.")]
DurOpt = Annotated[float | None, typer.Option("--duration", help="Discharge time to simulate [s].")]
SettleOpt = Annotated[float | None, typer.Option("--settle", help="Fill/settle time before opening [s].")]
QuietOpt = Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar.")]
JobsOpt = Annotated[int | None, typer.Option("--jobs", "-j", min=1, help="Runs side by side in a local process pool, "
                                             "each on its share of the cores (default: one per core, at most one "
                                             "per run; 1 on a GPU; --jobs 1: one after the other here).")]
SchedOpt = Annotated[str | None, typer.Option("--scheduler", help="Address of a Dask distributed scheduler "
                                              "(tcp://host:8786): one run per task on its workers.")]
StoreOpt = Annotated[Path | None, typer.Option("--store", help="Run store folder (default: the user's cache, "
                                               "~/.cache/tdem/runs).")]
NoStoreOpt = Annotated[bool, typer.Option("--no-store", help="Neither read nor write the run store.")]


def _default_out(kind: str) -> Path:
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    p = Path("runs") / f"{kind}-{stamp}"
    k = 1
    while p.exists():
        k += 1
        p = Path("runs") / f"{kind}-{stamp}-{k}"
    return p


def _config(config, geometry=None, arch=None, seed=None, duration=None, settle=None, extra_run=None):
    from sweeps.config import load_config

    run = {"geometry": geometry, "arch": arch, "seed": seed, "discharge_s": duration, "settle_s": settle}
    run.update(extra_run or {})
    return load_config(config, overrides={"run": run})


ModelOpt = Annotated[str | None, typer.Option("--model", help="Model TOML file, its 'model' table (default: the "
                                              "paper's parameters).")]


def _fail(msg: str) -> None:
    typer.secho(f"error: {msg}", fg=typer.colors.RED, err=True)
    raise typer.Exit(2)


def _print_summary(s: dict, out: Path) -> None:
    st = s.get("steady", {})
    q = st.get("mass_flow_gps", {})
    line = f"{s['status']}: {s['geometry']['name']}, outlet {s['geometry']['outlet_width_mm']:g} mm"
    if q:
        line += f", mass flow {q['mean']:.1f} ± {q['stderr']:.1f} g/s"
    typer.echo(line)
    for a, v in st.get("area_velocity_mm_s", {}).items():
        typer.echo(f"  area {a}: wall {v['wall']['mean']:.2f} mm/s, bulk {v['bulk']['mean']:.2f} mm/s")
    if "thermal" in s:
        from sweeps.thermal import summary_lines

        for text in summary_lines(s["thermal"]):
            typer.echo(f"  {text}")
    if s.get("message"):
        typer.echo(f"  {s['message']}")
    typer.echo(f"outputs in {out}")


def _plot(name: str, folder: Path) -> None:
    """Draw ``sweeps.plots.<name>(folder)`` at the end of a command."""
    from sweeps import plots

    try:
        typer.echo(f"plot: {getattr(plots, name)(folder)}")
    except Exception as e:  # the results are on disk already: a failed plot must not turn them into an error
        typer.secho(f"warning: plot not written ({type(e).__name__}: {e}); `tdem plot {folder}` redraws it",
                    fg=typer.colors.YELLOW, err=True)


def _run_one(cfg, out: Path, quiet: bool, resume: bool = False, runner=None) -> dict:
    from sweeps.run import run_exchanger  # noqa: I001
    from taichi_dem.errors import ConfigError, SimulationError

    try:
        s = (runner or run_exchanger)(cfg, out, progress=not quiet, resume=resume)
    except (ConfigError, ValueError, FileNotFoundError) as e:  # GeometryError is a ValueError
        _fail(str(e))
    except SimulationError as e:
        typer.secho(f"run stopped: {e}", fg=typer.colors.RED, err=True)
        typer.echo(f"outputs written so far are in {out}")
        _plot("plot_run", out)
        raise typer.Exit(1) from None
    _print_summary(s, out)
    _plot("plot_run", out)
    if s["status"] == "interrupted":
        raise typer.Exit(130)
    return s


@app.command()
def demo(out: OutOpt = None, arch: ArchOpt = None, seed: SeedOpt = None, duration: DurOpt = 2.5,
         quiet: QuietOpt = False,
         thermal: Annotated[bool, typer.Option("--thermal", help="Heat the bed from the tubes (150 °C tubes, "
                                               "20 °C inlet): temperature.gif and the heat duty.")] = False):
    """Main job: a small exchanger (preset "mini") filled, then discharged with recycling, to GIF + CSV."""
    out = out or _default_out("demo")
    cfg = _config(None, geometry="mini", arch=arch, seed=seed, duration=duration, settle=0.5)
    if thermal:
        # a few seconds heat the first layers by a few kelvin: a colour scale that shows them
        cfg = cfg.replace(thermal={"enabled": True, "frame_max_C": 30.0})
    _run_one(cfg, out, quiet)


@app.command()
def run(config: ConfigOpt = None, geometry: GeomOpt = None, outlet_width: Annotated[float | None, typer.Option(
        "--outlet-width", help="Outlet width [mm] (overrides the preset).")] = None,
        duration: DurOpt = None, settle: SettleOpt = None, out: OutOpt = None, arch: ArchOpt = None,
        seed: SeedOpt = None, quiet: QuietOpt = False,
        resume: Annotated[Path | None, typer.Option("--resume", help="Continue the run in this folder from its "
                                                    "checkpoint with its saved config (--duration may extend "
                                                    "it; other options that differ are refused).")] = None):
    """Run one exchanger discharge from a config file and/or options."""
    cfg, out = _run_config("run", config, geometry, outlet_width, duration, settle, out, arch, seed, resume)
    _run_one(cfg, out, quiet, resume=resume is not None)


def _run_config(kind, config, geometry, outlet_width, duration, settle, out, arch, seed, resume):
    """The config and output folder of `run` and `view`: a new run's from the options, or, with ``resume``,
    the saved config of that folder, which the options given must agree with (:func:`sweeps.resume.resume_config`)."""
    from taichi_dem.errors import ConfigError

    try:
        if resume is not None:
            from sweeps.resume import resume_config

            return resume_config(resume, duration, config=config, out=out, geometry=geometry,
                                 outlet_width_mm=outlet_width, arch=arch, seed=seed, settle_s=settle), resume
        cfg = _config(config, geometry, arch, seed, duration, settle, {"outlet_width_mm": outlet_width})
    except ConfigError as e:
        _fail(str(e))
    return cfg, out or _default_out(kind)


@app.command()
def view(config: ConfigOpt = None, geometry: GeomOpt = None, outlet_width: Annotated[float | None, typer.Option(
         "--outlet-width", help="Outlet width [mm] (overrides the preset).")] = None,
         duration: DurOpt = None, settle: SettleOpt = None, out: OutOpt = None, arch: ArchOpt = None,
         seed: SeedOpt = None, quiet: QuietOpt = False,
         resume: Annotated[Path | None, typer.Option("--resume", help="Continue the run in this folder, as `tdem run "
                                                     "--resume` does (--duration may extend it; other options that "
                                                     "differ are refused).")] = None,
         color: Annotated[str | None, typer.Option("--color", help="First colour mode: band, speed or, in a "
                                                   "thermal run, temperature (key c cycles).")] = None,
         height_px: Annotated[int, typer.Option("--height-px", min=120, help="Height of the views [px].")] = 480,
         screenshot: Annotated[Path | None, typer.Option("--screenshot", help="Write the last frame here (PNG).")
                               ] = None,
         hold: Annotated[bool, typer.Option("--hold/--no-hold", help="Keep the window open after the run.")] = True,
         draw_budget: Annotated[float | None, typer.Option(
             "--draw-budget", min=0.01, max=1.0, help="Share of the wall time drawing may take (default 0.1; "
                                                      "keys are read at each frame, 1 draws at up to 30 frames/s)."
         )] = None):
    """The run of `tdem run` (same config, same outputs), drawn live in a window; keys: space pause,
    n step, c colour, g gate, s screenshot, Esc quit (outputs kept, resumable)."""
    from sweeps.view import display_problem, view_run

    # the options first: one refused is refused with or without a display
    cfg, out = _run_config("view", config, geometry, outlet_width, duration, settle, out, arch, seed, resume)
    problem = display_problem()
    if problem:
        typer.secho(f"tdem view: {problem}; `tdem run` with the same options runs it without a window",
                    fg=typer.colors.RED, err=True)
        raise typer.Exit(1)

    def runner(cfg, out, progress, resume):
        s = view_run(cfg, out, progress=progress, resume=resume, height_px=height_px, color_by=color,
                     screenshot=screenshot, hold=hold, draw_budget=draw_budget)
        v = s.get("view", {})
        typer.echo(f"real-time factor {s['real_time_factor']} wall s per simulated s; the window drew "
                   f"{v.get('frames', 0)} frames in {v.get('draw_s', 0):.1f} s "
                   f"({100 * v.get('draw_fraction', 0):.1f} % of the run)")
        return s

    _run_one(cfg, out, quiet, resume=resume is not None, runner=runner)


def _floats(text: str, what: str) -> list[float]:
    try:
        vals = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        _fail(f"{what} must be comma-separated numbers, got {text!r}")
    if not vals:
        _fail(f"{what} is empty")
    return vals


def _sweep(cases, out: Path, quiet: bool, jobs: int | None = None, scheduler: str | None = None,
           store: Path | None = None, no_store: bool = False, steady_heat: dict | None = None):
    from sweeps.design import run_cases
    from sweeps.executors import make_executor
    from sweeps.heat_steady.sweep_steady import steady_text
    from sweeps.thermal import sweep_text

    run_store = _run_store(store, no_store)
    try:
        rows = run_cases(cases, out, progress=not quiet, log=typer.echo,
                         executor=make_executor(jobs, scheduler, runs=len(cases), arch=_arch_of(cases)),
                         store=run_store, steady_heat=steady_heat)
    except ValueError as e:  # an unreachable scheduler
        _fail(str(e))
    except KeyboardInterrupt:
        typer.secho(f"sweep interrupted: the finished runs are in {out / 'sweep.csv'} and the store", err=True)
        raise typer.Exit(130) from None
    for r in rows:
        heat = sweep_text(r) + steady_text(r)  # empty without heat transfer or the steady duty
        typer.echo(f"  {r['case']}: {r['status']}, {r['mass_flow_gps']:.1f} ± {r['mass_flow_err_gps']:.1f} g/s{heat}")
    typer.echo(f"summary: {out / 'sweep.csv'}")
    return rows


def _arch_of(cases) -> str:
    """The backend of a sweep's cases: ``cpu`` unless one of them runs elsewhere."""
    return next((c.cfg.run.arch for c in cases if c.cfg.run.arch != "cpu"), "cpu")


@sweep_app.command("outlet")
def sweep_outlet(widths: Annotated[str, typer.Option("--widths", help="Outlet widths in mm, e.g. 6,8.8,12,16")],
                 config: ConfigOpt = None, geometry: GeomOpt = None, duration: DurOpt = None,
                 settle: SettleOpt = None, out: OutOpt = None, arch: ArchOpt = None, seed: SeedOpt = None,
                 quiet: QuietOpt = False, jobs: JobsOpt = None, scheduler: SchedOpt = None, store: StoreOpt = None,
                 no_store: NoStoreOpt = False):
    """Outlet-width sweep, with a Beverloo slot-law fit of the flowing widths."""
    from sweeps.design import beverloo_report, outlet_cases
    from taichi_dem.errors import ConfigError

    out = out or _default_out("sweep-outlet")
    try:
        base = _config(config, geometry, arch, seed, duration, settle)
        cases = outlet_cases(base, _floats(widths, "--widths"))

        for c in cases:
            c.cfg.exchanger()  # refuse bad widths before any run
    except (ConfigError, ValueError) as e:
        _fail(str(e))
    rows = _sweep(cases, out, quiet, jobs, scheduler, store, no_store)
    fit = beverloo_report(rows, base)
    (out / "beverloo.json").write_text(json.dumps(fit, indent=2))
    if fit["ok"]:
        typer.echo(f"Beverloo slot fit: C = {fit['C']:.3f} ± {fit['C_err']:.3f}, "
                   f"k = {fit['k']:.2f} ± {fit['k_err']:.2f}")
    else:
        typer.echo(f"Beverloo fit not possible: {fit['reason']}")
    if fit.get("jammed_widths_mm"):
        typer.echo(f"jammed widths: {fit['jammed_widths_mm']} mm")
    _plot("plot_outlet_sweep", out)


@sweep_app.command("tubes")
def sweep_tubes(arrangement: Annotated[str, typer.Option("--arrangement", help="Geometry presets, e.g. seed,inline")],
                config: ConfigOpt = None, duration: DurOpt = None, settle: SettleOpt = None, out: OutOpt = None,
                arch: ArchOpt = None, seed: SeedOpt = None, quiet: QuietOpt = False, jobs: JobsOpt = None,
                scheduler: SchedOpt = None, store: StoreOpt = None, no_store: NoStoreOpt = False,
                steady_heat: Annotated[bool, typer.Option(
                    "--steady-heat", help="Also record each case's section field and solve the heat duty at steady "
                                          "operation on it (steady_* columns; docs/thermal.md)")] = False):
    """Tube-arrangement sweep over geometry presets."""
    from sweeps.design import tube_cases
    from taichi_dem.errors import ConfigError

    out = out or _default_out("sweep-tubes")
    names = [a.strip() for a in arrangement.split(",") if a.strip()]
    try:
        from geometry import load_exchanger

        for n in names:
            load_exchanger(n)
        base = _config(config, None, arch, seed, duration, settle)
    except (ConfigError, ValueError, FileNotFoundError) as e:
        _fail(str(e))
    _sweep(tube_cases(base, names), out, quiet, jobs, scheduler, store, no_store,
           steady_heat={} if steady_heat else None)
    _plot("plot_tube_sweep", out)


@app.command()
def heat(run_folder: Annotated[Path, typer.Argument(help="Run folder with section_field.npz (with --config: the "
                                                         "folder to run that discharge into first)")],
         out: Annotated[Path | None, typer.Option("--out", help="Output folder (default: RUN_FOLDER/heat).")] = None,
         config: ConfigOpt = None, arch: ArchOpt = None, seed: SeedOpt = None,
         cell_mm: Annotated[float | None, typer.Option("--cell-mm", help="Finest grid's cell in mm (default: an "
                                                       "eighth of the particle diameter).")] = None,
         window_start: Annotated[float | None, typer.Option("--window-start", help="Start of the steady window in "
                                                            "s (default: the later of the run's steady window and "
                                                            "the discharge's middle).")] = None,
         tube_temperature: Annotated[float | None, typer.Option("--tube-temperature", help="Tube surface "
                                                                "temperature in °C (default: the config's).")] = None,
         inlet_temperature: Annotated[float | None, typer.Option("--inlet-temperature", help="Inlet temperature "
                                                                 "in °C (default: the config's).")] = None,
         short: Annotated[float | None, typer.Option("--short", help="Also the first seconds from the inlet "
                                                     "temperature, to set beside a DEM thermal run.")] = None,
         mass_flow: Annotated[str, typer.Option("--mass-flow", help="outlet: the DEM's discharge over the window "
                                                "(default); field: the field's own flux at the inlet line")] = "outlet",
         scheme: Annotated[str, typer.Option("--scheme", help="tvd (default) or upwind")] = "tvd",
         grids: Annotated[int, typer.Option("--grids", help="3: cells 4, 2 and 1 times the finest (the grid's "
                                            "error estimate); 1: the finest only")] = 3,
         no_transient: Annotated[bool, typer.Option("--no-transient", help="Skip the march to steady state.")] = False):
    """Heat duty at steady operation: the bed's energy equation on a recorded discharge's flow field."""
    from sweeps.heat_steady.heat_command import heat_command, summary_lines
    from taichi_dem.errors import ConfigError, SimulationError

    try:
        res = heat_command(run_folder, out=out, config=config, cell_mm=cell_mm, window_start_s=window_start,
                           tube_temperature_C=tube_temperature, inlet_temperature_C=inlet_temperature,
                           scheme=scheme, transient=not no_transient, grids=grids, short_s=short,
                           mass_flow=mass_flow, arch=arch, seed=seed, log=typer.echo)
    except (ConfigError, ValueError, FileNotFoundError) as e:
        _fail(str(e))
    except SimulationError as e:
        typer.secho(f"discharge stopped: {e}", fg=typer.colors.RED, err=True)
        raise typer.Exit(1) from None
    for line in summary_lines(res):
        typer.echo(line)
    typer.echo(f"outputs in {out or run_folder / 'heat'}")


@app.command()
def bench(case: Annotated[str, typer.Option("--case", help="full, 20k, scaling, mini (smoke) or all")] = "20k",
          steps: Annotated[int, typer.Option("--steps", help="Timed steps per case.")] = 400,
          threads: Annotated[int | None, typer.Option("--threads", help="CPU threads (default: all).")] = None,
          sizes: Annotated[str, typer.Option("--sizes", help="Particle counts of the scaling series.")] =
          "10000,20000,50000,100000,200000",
          precision: Annotated[str, typer.Option("--precision", help="f32 or f64")] = "f32",
          json_out: Annotated[Path | None, typer.Option("--json", help="Write the results as JSON here.")] = None,
          execution: Annotated[str, typer.Option("--execution", help="auto, serial, threads or parallel")] = "auto",
          arch: ArchOpt = None, model: ModelOpt = None,
          thermal: Annotated[bool, typer.Option("--thermal", help="Heat transfer on (the defaults of the thermal "
                                                "config block); the exchanger cases then time the heat "
                                                "passes too.")] = False):
    """Benchmark standard cases (fixed seeds); times only simulation steps."""
    from rich.console import Console
    from rich.table import Table

    from sweeps import bench as B
    from sweeps.studies.commands import load_model

    try:
        model_tables = load_model(model) if model else None
    except (ValueError, FileNotFoundError) as e:  # ConfigError names the key
        _fail(str(e))
    names = ["full", "20k", "scaling"] if case == "all" else [case]
    for n in names:
        if n not in B.CASES and n != "scaling":
            _fail(f"--case must be one of {sorted(B.CASES) + ['scaling', 'all']}, got {n!r}")
    results = []
    for n in names:
        if n == "scaling":
            results += B.bench_scaling([int(v) for v in _floats(sizes, "--sizes")], steps=max(20, steps // 4),
                                       arch=arch or "cpu", threads=threads, precision=precision, execution=execution)
        else:
            results.append(B.bench_exchanger(n, steps, arch=arch or "cpu", threads=threads, precision=precision,
                                             execution=execution, thermal=thermal, model=model_tables))
    t = Table(title="tdem bench")
    for col in ("case", "particles", "steps", "ms/step", "particle-steps/s", "contacts", "B/particle", "compile s",
                "threads", "mass flow g/s", "wall s/sim s"):
        t.add_column(col, justify="right")
    for r in results:
        q = f"{r['mass_flow_gps']:.1f} ± {r['mass_flow_err_gps']:.1f}" if "mass_flow_gps" in r else "-"
        t.add_row(r["case"], f"{r['particles']:,}", str(r["steps"]), f"{r['ms_per_step']:.2f}",
                  f"{r['particle_steps_per_s']:.3g}", f"{r['contacts_per_step']:,}", str(r["bytes_per_particle"]),
                  f"{r['compile_warmup_s']:.1f}", str(r["threads"]), q, f"{r['real_time_factor']:.3g}")
    Console().print(t)
    for r in results:
        typer.echo(f"{r['case']} ({r['particles']:,}): kernel ms " +
                   ", ".join(f"{k}={v:.3f}" for k, v in r["kernel_ms"].items()))
        typer.echo(f"{r['case']} ({r['particles']:,}): real-time factor {r['real_time_factor']:.4g} wall s per "
                   f"simulated s")
    if json_out is not None:
        B.write_json(results if len(results) > 1 else results[0], json_out)
        typer.echo(f"wrote {json_out}")


SizeOpt = Annotated[str, typer.Option("--size", help="full (the set's own apparatus) or small (reduced, for quick "
                                      "checks: every discharge on the mini rig, whatever the apparatus)")]
ObsOpt = Annotated[str | None, typer.Option("--observables", help="Comma-separated observable names (default: all).")]


def _names(text: str | None) -> list[str] | None:
    return [t.strip() for t in text.split(",") if t.strip()] if text else None


def _run_store(store: Path | None, no_store: bool):
    """The run store of --store / --no-store; a folder that cannot hold one is a one-line error."""
    from sweeps.store import open_store
    from taichi_dem.errors import ConfigError

    try:
        return open_store(False if no_store else store)
    except ConfigError as e:
        what = "--store" if store is not None else "the default run store"
        _fail(f"{what}: {e} (the store is a folder of results; --store DIR picks another, --no-store runs "
              "without one)")


def _note(text: str) -> None:
    typer.secho(text, fg=typer.colors.YELLOW, err=True)


def _data_command(fn, out: Path, **kw):
    try:
        typer.echo(fn(out=out, **kw))
    except (ValueError, FileNotFoundError) as e:  # DataError, ConfigError, GeometryError
        _fail(str(e))
    typer.echo(f"outputs in {out}")


@app.command()
def validate(data: Annotated[str, typer.Argument(help="Measurement set (TOML path or name in assets/data)")],
             model: ModelOpt = None, observables: ObsOpt = None, size: SizeOpt = "full", out: OutOpt = None,
             seed: SeedOpt = None, store: StoreOpt = None, no_store: NoStoreOpt = False, arch: ArchOpt = None):
    """Run the model through every virtual experiment the data needs: measured vs predicted, z-scores."""
    from sweeps.studies.commands import cmd_validate

    out = out or _default_out("validate")
    _data_command(cmd_validate, out, data=data, model=model, size=size,
                  seed=seed or 0, observables=_names(observables), store=_run_store(store, no_store), arch=arch,
                  log=_note)
    _plot("plot_validation", out)


@app.command()
def calibrate(data: Annotated[str, typer.Argument(help="Measurement set")],
              params: Annotated[str, typer.Option("--params", help="Parameters to fit, e.g. all.rolling_friction")],
              observables: ObsOpt = None, budget: Annotated[int, typer.Option("--budget", help="Max model runs")] = 12,
              model: ModelOpt = None, size: SizeOpt = "full", out: OutOpt = None, seed: SeedOpt = None,
              store: StoreOpt = None, no_store: NoStoreOpt = False, arch: ArchOpt = None):
    """Fit model parameters to measured observables (derivative-free, within a run budget)."""
    from sweeps.studies.commands import cmd_calibrate

    _data_command(cmd_calibrate, out or _default_out("calibrate"), data=data, params=_names(params),
                  observables=_names(observables), budget=budget, model=model, size=size, seed=seed or 0,
                  store=_run_store(store, no_store), arch=arch, log=_note)


ReplicatesOpt = Annotated[int, typer.Option("--replicates", min=2, help="Baseline runs with independent fill seeds")]
DesignOpt = Annotated[int, typer.Option("--design-points", min=0,
                                        help="Space-filling design nodes over the candidates")]
MarginOpt = Annotated[float, typer.Option("--margin", help="Score margin a cause must win by")]
PairsOpt = Annotated[bool, typer.Option("--pairs/--no-pairs", help="Also two effects at once")]
CacheOpt = Annotated[str | None, typer.Option("--cache", help="Run cache folder shared by data sets")]
CandOpt = Annotated[str | None, typer.Option("--candidates", help="Comma-separated candidate effects (default: all "
                                             "of them)")]
ControlsOpt = Annotated[int, typer.Option("--controls", min=0, help="Control sets (no hidden effect)")]
RefOpt = Annotated[int | None, typer.Option("--reference-design-points", min=1, help="Set the hidden values with the "
                                            "emulator of a design this large (default: the diagnosis' own)")]
StrengthOpt = Annotated[list[float] | None, typer.Option("--strength", help="Hidden strengths in σ of one data set, "
                                                         "repeatable (default 3 and 6)")]
#: diagnose's options that only a self-test reads, and those a self-test does not read (by parameter name)
_SELFTEST_ONLY = ("controls", "reference_design_points", "strength")
_DATA_ONLY = ("data", "model", "observables", "data_realisations", "jobs", "scheduler", "margin_baseline",
              "chi2_bound", "nu", "surface", "decision", "baseline_floor", "discrepancy")


def _diagnosis_method(surface: str, decision: str, baseline_floor: float | None, discrepancy: str | None) -> dict:
    """``diagnose``'s method options from the command line, checked (one-line errors naming the option)."""
    from sweeps.studies.data import QUANTITIES
    from sweeps.studies.diagnose import DECISIONS
    from sweeps.studies.emulator import SURFACES

    if surface not in SURFACES:
        _fail(f"--surface must be one of {', '.join(SURFACES)}, got {surface!r}")
    if decision not in DECISIONS:
        _fail(f"--decision must be one of {', '.join(DECISIONS)}, got {decision!r}")
    if baseline_floor is not None and not (0 < baseline_floor <= 1 and decision == "evidence"):
        _fail(f"--baseline-floor must be in (0, 1] and goes with --decision evidence, got {baseline_floor:g}"
              + ("" if decision == "evidence" else f" with --decision {decision}"))
    disc = {}
    for item in (discrepancy or "").split(","):
        if not item.strip():
            continue
        q, _, v = item.partition("=")
        try:
            disc[q.strip()] = float(v)
        except ValueError:
            _fail(f"--discrepancy: {item!r} is not quantity=relative_sd")
        if q.strip() not in QUANTITIES or not 0 <= disc[q.strip()] < 1:
            _fail(f"--discrepancy: {q.strip()!r} must be a quantity ({', '.join(QUANTITIES)}) with a relative sd in "
                  f"[0, 1), got {v}")
    out = {"surface": surface, "decision": decision, "discrepancy": disc or None}
    if baseline_floor is not None:
        out["baseline_floor"] = baseline_floor
    return out


def _given(ctx: typer.Context, names) -> list[str]:
    """The options of ``names`` the user set (command line or environment), by their option name."""
    out = []
    for p in ctx.command.params:
        src = ctx.get_parameter_source(p.name)  # typer's own click: compare the enum by name
        if p.name in names and src is not None and src.name in ("COMMANDLINE", "ENVIRONMENT"):
            out.append(p.opts[0] if p.opts[0].startswith("-") else f"the measurement set ({p.name.upper()})")
    return out


def _it(names: list) -> str:
    return "it" if len(names) == 1 else "them"


def _candidate_names(candidates: str | None) -> list[str] | None:
    from sweeps.studies.diagnose import check_candidates

    names = _names(candidates)
    try:
        if names is not None:
            check_candidates(names)
    except ValueError as e:
        _fail(f"--{e}")
    return names


def _selftest(out, size, seed, replicates, design_points, margin, pairs, cache, controls, reference_design_points,
              strength, candidates, store, no_store, arch) -> None:
    from sweeps.studies.commands import cmd_selftest

    names = _candidate_names(candidates)
    _data_command(cmd_selftest, out or _default_out("selftest"), size=size, candidates=names,
                  seed=seed or 0, cache=cache, replicates=replicates, design_points=design_points,
                  margin=margin, pairs=pairs, controls=controls, strengths=tuple(strength or (3.0, 6.0)),
                  reference_design_points=reference_design_points, store=_run_store(store, no_store), arch=arch)


@app.command()
def selftest(size: Annotated[str, typer.Option("--size", help="small (the mini rig's quick runs, default) or full "
                                               "(the same rig, the full experiments' run times)")] = "small",
             out: OutOpt = None, seed: SeedOpt = None, replicates: ReplicatesOpt = 4, design_points: DesignOpt = 20,
             margin: MarginOpt = 4.0, pairs: PairsOpt = True, cache: CacheOpt = None, controls: ControlsOpt = 2,
             reference_design_points: RefOpt = None, strength: StrengthOpt = None, candidates: CandOpt = None,
             store: StoreOpt = None, no_store: NoStoreOpt = False, arch: ArchOpt = None):
    """Error rates of the diagnosis: each candidate hidden in data made on the mini rig, and controls, diagnosed
    (confusion matrix, interval coverage)."""
    _selftest(out, size, seed, replicates, design_points, margin, pairs, cache, controls, reference_design_points,
              strength, candidates, store, no_store, arch)


@app.command()
def diagnose(ctx: typer.Context,
             data: Annotated[str | None, typer.Argument(help="Measurement set (not with --self-test)")] = None,
             model: ModelOpt = None, observables: ObsOpt = None,
             size: Annotated[str | None, typer.Option("--size", help="full (the set's own apparatus; the default) or "
                                                      "small (reduced rigs, the mini rig for discharges; the default "
                                                      "with --self-test)")] = None,
             out: OutOpt = None, seed: SeedOpt = None, replicates: ReplicatesOpt = 4, design_points: DesignOpt = 20,
             margin: MarginOpt = 4.0, pairs: PairsOpt = True,
             data_realisations: Annotated[float, typer.Option(
                 "--data-realisations", help="Fills the data average (0: their σ includes the scatter)")] = 1.0,
             margin_baseline: Annotated[float | None, typer.Option(
                 "--margin-baseline", help="Δscore the best candidate must win by over the baseline before a cause "
                                           "is named (default 6; a measured null's largest gain: docs/diagnose.md)")
             ] = None,
             chi2_bound: Annotated[float | None, typer.Option(
                 "--chi2-bound", help="The baseline's χ² below which no cause is needed (default: the 95 % point "
                                      "of χ² with the feature count; a measured null's largest: docs/diagnose.md)")
             ] = None,
             nu: Annotated[float | None, typer.Option(
                 "--nu", help="A Student-t likelihood of nu degrees of freedom (robust to one clogged observable; "
                              "default: Gaussian)")] = None,
             surface: Annotated[str, typer.Option(
                 "--surface", help="The emulator's surface per feature: quadratic or gp (a Gaussian process with a "
                                   "learned nugget)")] = "quadratic",
             decision: Annotated[str, typer.Option(
                 "--decision", help="Name the cause by score margins or by posterior model probabilities "
                                    "(evidence)")] = "margins",
             baseline_floor: Annotated[float | None, typer.Option(
                 "--baseline-floor", help="With --decision evidence: the baseline's posterior at or above which no "
                                          "cause is needed (default 0.5; a measured null's smallest)")] = None,
             discrepancy: Annotated[str | None, typer.Option(
                 "--discrepancy", help="The model-discrepancy term, relative sd per quantity, e.g. "
                                       "fill_packing_fraction=0.007,mass_flow=0.02")] = None,
             cache: CacheOpt = None,
             self_test: Annotated[bool, typer.Option(
                 "--self-test", help="Run `tdem selftest` (same options; --size small by default)")] = False,
             controls: ControlsOpt = 2, reference_design_points: RefOpt = None, strength: StrengthOpt = None,
             candidates: CandOpt = None, store: StoreOpt = None, no_store: NoStoreOpt = False, arch: ArchOpt = None,
             jobs: JobsOpt = None, scheduler: SchedOpt = None):
    """What the model gets wrong, which candidate extension explains it (or that it is ambiguous), and the gain."""
    if self_test:
        unused = _given(ctx, _DATA_ONLY)
        if unused:
            _fail(f"{', '.join(unused)}: not used by the self-test, which diagnoses data sets of its own, one at a "
                  f"time, made on the mini rig with its own model; leave {_it(unused)} out")
        _selftest(out, size or "small", seed, replicates, design_points, margin, pairs, cache, controls,
                  reference_design_points, strength, candidates, store, no_store, arch)
        return
    unused = _given(ctx, _SELFTEST_ONLY)
    if unused:
        _fail(f"{', '.join(unused)}: read only by the self-test (`tdem selftest`); leave {_it(unused)} out")
    if data is None:
        _fail("diagnose needs a measurement set (or --self-test, or `tdem selftest`)")
    for option, value in (("--margin-baseline", margin_baseline), ("--chi2-bound", chi2_bound), ("--nu", nu)):
        if value is not None and not (value > 0 if option != "--margin-baseline" else value >= 0):
            _fail(f"{option} must be {'>= 0' if option == '--margin-baseline' else '> 0'}, got {value:g}")
    method = _diagnosis_method(surface, decision, baseline_floor, discrepancy)
    from sweeps.executors import Serial, make_executor
    from sweeps.studies.commands import cmd_diagnose

    names = _candidate_names(candidates)
    out = out or _default_out("diagnose")
    executor = make_executor(jobs, scheduler, arch=arch)
    _data_command(cmd_diagnose, out, data=data, model=model, size=size or "full",
                  seed=seed or 0, observables=_names(observables), candidates=names, cache=cache, replicates=replicates,
                  design_points=design_points, margin=margin, pairs=pairs, data_realisations=data_realisations,
                  margin_baseline=margin_baseline, chi2_bound=chi2_bound, nu=nu, method=method,
                  store=_run_store(store, no_store), arch=arch, log=_note,
                  executor=None if isinstance(executor, Serial) else executor)
    _plot("plot_diagnosis", out)


@app.command()
def experiment(name: Annotated[str, typer.Argument(help="rolling, beaker, repose or discharge")],
               param: Annotated[list[str] | None, typer.Option("--param", help="k=v, e.g. all.rolling_friction=0.03"
                                                               )] = None,
               size: SizeOpt = "full", out: OutOpt = None, seed: SeedOpt = None, arch: ArchOpt = None):
    """Run one virtual experiment and print its predictions."""
    from sweeps.studies.commands import cmd_experiment

    _data_command(cmd_experiment, out or _default_out(f"experiment-{name}"), name=name, params=param,
                  size=size, seed=seed or 0, arch=arch)


@app.command()
def plot(folder: Annotated[Path, typer.Argument(help="A run, sweep, validation or diagnosis folder")]):
    """Redraw the PNGs of a folder and its subfolders from their CSV/JSON files (timeseries.png,
    sweep.png, validation.png, diagnosis.png)."""
    from sweeps.plots import plot_folder

    try:
        paths = plot_folder(folder)
    except (FileNotFoundError, ValueError, KeyError) as e:
        _fail(f"{folder}: {e}")
    for p in paths:
        typer.echo(f"wrote {p}")


@geometry_app.command("info")
def geometry_info(name: Annotated[str, typer.Argument(help="Preset name or TOML path")] = "seed"):
    """Dimensions, free volume (analytic and mesh) and velocity areas of a geometry."""
    import geometry as geo

    try:
        g = geo.load_exchanger(name)
    except (ValueError, FileNotFoundError) as e:
        _fail(str(e))
    va = g.free_volume()
    vm = geo.mesh_volume(g)
    typer.echo(f"{g.name}: {g.width*1e3:g} x {g.depth*1e3:g} x {g.height*1e3:g} mm, outlet {g.outlet_width*1e3:g} mm, "
               f"{len(g.tubes)} tubes")
    typer.echo(f"free volume: analytic {va*1e9:,.2f} mm3, mesh {vm*1e9:,.2f} mm3 ({(vm/va-1)*100:+.4f} %)")
    for k, b in sorted(geo.velocity_areas(g).items()):
        typer.echo(f"area {k}: x {b.x0*1e3:.1f}-{b.x1*1e3:.1f} mm, z {b.z0*1e3:.1f}-{b.z1*1e3:.1f} mm")


@geometry_app.command("export")
def geometry_export(name: Annotated[str, typer.Argument(help="Preset name or TOML path")] = "seed",
                    out: Annotated[Path, typer.Option("--out", help="STL file to write")] = Path("exchanger.stl")):
    """Write an STL of the walls and tubes."""
    import geometry as geo

    try:
        g = geo.load_exchanger(name)
    except (ValueError, FileNotFoundError) as e:
        _fail(str(e))
    out.parent.mkdir(parents=True, exist_ok=True)
    geo.export_stl(g, out)
    typer.echo(f"wrote {out}")


def main():  # pragma: no cover
    app()


if __name__ == "__main__":  # pragma: no cover
    sys.exit(app())
