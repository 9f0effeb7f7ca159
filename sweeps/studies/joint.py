"""The seed rig, jointly: the parameters and priors, the design, and the campaign's jobs.

The joint calibration varies every contact parameter no test fixes, all at once, so that their
interactions are in the data (one-at-a-time shifts of these parameters do not add: docs/seed_study.md).

Parameters and priors (stated before any run; uniform within the range):

* ``glass_mu_s`` 0.05–0.40: the sphere–glass sliding friction. No test measured it; steel or glass on
  glass lies in 0.1–0.4 dry, lower for polished glass, and the range brackets the paper's 0.268.
* ``glass_mu_r`` 0.002–0.031: the sphere–glass rolling resistance. The roll test gives 0.0308 on steel;
  a glass pane is smoother and harder, so the prior runs from near zero up to the steel value.
* ``pp_mu_s`` 0.05–0.40 and ``pp_mu_r`` 0.002–0.031: the particle–particle pair, which the repose pot and
  the beaker see and the roll test does not; the range holds the material tests' point (0.10, 0.003) and
  the roll-test set (0.268, 0.0308).
* ``steel_mu_s`` 0.15–0.50: the sphere–steel sliding friction (2205 stainless, as rolled); the paper's
  0.268 lies inside, and area c, the gap next to the steel side wall, reacts to it.
* Fixed: the sphere–steel rolling resistance, 0.0308 ± 0.0012 from the roll test (its σ is below every
  prior width above, so it is not varied).
* Layout (fresh fills, scored on the track pattern): the lower pair's x positions. Table 3's tapes fix the
  rows' heights only; a lower tube close to the side wall (gap 2.5 d) is the candidate that could slow
  area c by arching and widen area a.
* Nuisance, not varied here: the stiffness scale (E × 1e-4). A tenfold stiffer run costs √10 more steps.

The campaign (:func:`jobs`), each job a command with its output as the mark of being done, so a stopped
campaign resumes where it stopped (``python -m sweeps.studies.joint run ROOT``); a stopped run goes on from
its checkpoint (``tdem run --resume``), and every finished job is kept in the run store
(:mod:`sweeps.store`), from which a new campaign folder takes the results of the same inputs and code:

1. ``fill``: a fresh fill of the roll-test set (seed :data:`FILL_SEED`) discharged to t = 1.6 s; its end
   state and config are copied to ``state/``, the start of every contact continuation;
2. ``base``: the same state continued 0.6 s with the roll-test set (the paired baseline);
3. ``p00`` … : the design points (a scrambled Sobol sequence over the five contact parameters), each
   continued 0.6 s from the same state with tracks recorded;
4. ``mat_p00`` …: the repose pot and the beaker at each design point (``experiments``; pot diameter and
   pouring as in docs/seed_study.md, stated as fixed), and ``mat_base`` at the roll-test set;
5. ``layout_gap25``: a fresh fill with the lower pair 2.5 d from the side walls, roll-test set;
6. sequential rounds: the analysis (:mod:`sweeps.studies.joint_fit` ``--round K``) adds the posterior's
   best point and its mean as ``rK_best`` and ``rK_mean`` to ``rounds.json``; each is continued from the
   same state and run through the material tests, so the emulator's prediction there is checked by runs
   it had not seen, and they become nodes of the next round's fit;
7. once the analysis has written ``best.json``: fresh fills at that point (seeds :data:`CHECK_SEEDS`) for the
   flow's spread between fills and the rig's bulk density.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

#: name -> (low, high, config key as pair.key); uniform priors, reasons in the module doc
PRIORS: dict[str, tuple[float, float, str]] = {
    "glass_mu_s": (0.05, 0.40, "particle_glass.friction"),
    "glass_mu_r": (0.002, 0.031, "particle_glass.rolling_friction"),
    "pp_mu_s": (0.05, 0.40, "particle_particle.friction"),
    "pp_mu_r": (0.002, 0.031, "particle_particle.rolling_friction"),
    "steel_mu_s": (0.15, 0.50, "particle_steel.friction"),
}
#: the roll-test set (docs/seed_study.md): the campaign's baseline
BASELINE = {"glass_mu_s": 0.268, "glass_mu_r": 0.0308, "pp_mu_s": 0.268, "pp_mu_r": 0.0308, "steel_mu_s": 0.268}
STEEL_MU_R = 0.0308
FILL_SEED = 21
DESIGN_SEED = 31
DESIGN_POINTS = 16
#: the fill is opened at settle_s and run to T_STATE; the continuations to T_STATE + CONTINUE_S
SETTLE_S = 0.5
T_STATE = 1.6
CONTINUE_S = 0.6
#: layout candidates, fresh fills with the roll-test set: the lower pair's centres for a side-wall gap of
#: 2.5 d (10 mm) with tubes of radius 25.4 mm; with the upper pair too at the 120 mm pitch of
#: docs/seed_study.md's spacing candidate (side gap 14.6 mm); and the first again from another fill
LAYOUTS = {"gap25": {"lower_x_mm": (35.4, 164.6)},
           "gap25_top40": {"lower_x_mm": (35.4, 164.6), "upper_x_mm": (40.0, 160.0)},
           "gap25_s22": {"lower_x_mm": (35.4, 164.6), "seed": 22}}
#: fresh fills at the analysis' best point (its flow spread between fills and its bulk density)
CHECK_SEEDS = (22, 23)


def design(n: int = DESIGN_POINTS, seed: int = DESIGN_SEED) -> list[dict[str, float]]:
    """``n`` points of a scrambled Sobol sequence (:class:`scipy.stats.qmc.Sobol`) scaled to the priors."""
    from scipy.stats import qmc

    u = qmc.Sobol(d=len(PRIORS), scramble=True, seed=seed).random(n)
    return [{k: float(lo + (hi - lo) * x) for x, (k, (lo, hi, _)) in zip(row, PRIORS.items(), strict=True)}
            for row in u]


def model_of(point: dict[str, float]) -> dict:
    """The ``[model]`` pair tables of a parameter point (steel's μr fixed at the roll test's)."""
    m = {"particle_particle": {}, "particle_steel": {"rolling_friction": STEEL_MU_R}, "particle_glass": {}}
    for k, v in point.items():
        pair, key = PRIORS[k][2].split(".")
        m[pair][key] = float(v)
    return m


def _toml(run: dict, model: dict, output: dict) -> str:
    def fmt(v):
        return f'"{v}"' if isinstance(v, str) else repr(v).lower() if isinstance(v, bool) else repr(v)

    lines = ["[run]"] + [f"{k} = {fmt(v)}" for k, v in run.items()]
    lines += ["", "[model]", 'rolling_model = "epsd"']
    for pair, kv in model.items():
        lines += ["", f"[model.{pair}]"] + [f"{k} = {fmt(v)}" for k, v in kv.items()]
    lines += ["", "[output]"] + [f"{k} = {fmt(v)}" for k, v in output.items()]
    return "\n".join(lines) + "\n"


OUTPUT = {"sensor_interval_s": 0.05, "frame_interval_s": 0.0, "checkpoint_interval_s": 0.1, "track_interval_s": 0.05}


def layout_geometry(name: str) -> str:
    """The seed rig's geometry as TOML, with the layout ``name``'s lower pair (the bottom row at z 175 mm)."""
    from geometry.exchanger import load_exchanger

    g = load_exchanger("seed")
    spec = LAYOUTS[name]
    lower, upper = iter(spec["lower_x_mm"]), iter(spec.get("upper_x_mm", (50.0, 150.0)))
    head = [f'name = "seed_{name}"', f'description = "Seed rig, lower pair at x {spec["lower_x_mm"]} mm, upper '
            f'pair at x {spec.get("upper_x_mm", (50.0, 150.0))} mm"']
    head += [f"{k}_mm = {getattr(g, k) * 1e3!r}" for k in ("width", "depth", "height", "wedge_height",
                                                           "outlet_width", "outlet_depth", "particle_diameter")]
    head += [f'{k} = "{getattr(g, k)}"' for k in ("front_material", "wall_material", "tube_material")]
    for t in g.tubes:
        x = next(lower) if abs(t.z - 0.175) < 1e-9 else next(upper) if abs(t.z - 0.35) < 1e-9 else t.x * 1e3
        head += ["", "[[tubes]]", f"x_mm = {round(x, 6)!r}", f"z_mm = {round(t.z * 1e3, 6)!r}",
                 f"radius_mm = {round(t.radius * 1e3, 6)!r}"]
    return "\n".join(head) + "\n"


@dataclass(frozen=True)
class Job:
    """One command of the campaign; ``done`` is the file whose presence marks it finished."""

    name: str
    argv: tuple[str, ...]
    done: Path
    after: tuple[str, ...] = ()
    resume_dir: Path | None = None
    point: str | None = None  # a material-test job's point


def points(root: Path | None = None) -> dict[str, dict[str, float]]:
    """The campaign's parameter points by name: ``base``, the design's ``p00`` … and, once the analysis has
    written ``root/best.json``, ``best``."""
    out = {"base": dict(BASELINE)}
    out.update({f"p{i:02d}": p for i, p in enumerate(design())})
    if root is not None and (Path(root) / ROUNDS).exists():
        out.update(json.loads((Path(root) / ROUNDS).read_text()))
    return out


#: the sequential rounds' points (``r1_best``, ``r1_mean``, …), added by :mod:`sweeps.studies.joint_fit`
ROUNDS = "rounds.json"


def best_point(root: Path) -> dict[str, float] | None:
    """The point the fresh fills check (``root/best.json``, written by the analysis), if chosen."""
    path = Path(root) / "best.json"
    return json.loads(path.read_text())["params"] if path.exists() else None


def write_configs(root: Path) -> None:
    """Every run config and ``design.json`` under ``root`` (written once; kept if present)."""
    root.mkdir(parents=True, exist_ok=True)
    (root / "configs").mkdir(exist_ok=True)
    pts = points(root)
    (root / "design.json").write_text(json.dumps({"priors": {k: v[:2] for k, v in PRIORS.items()},
                                                  "fixed": {"particle_steel.rolling_friction": STEEL_MU_R},
                                                  "fill_seed": FILL_SEED, "design_seed": DESIGN_SEED,
                                                  "points": pts}, indent=2))
    run = {"geometry": "seed", "seed": FILL_SEED, "execution": "serial", "settle_s": SETTLE_S,
           "discharge_s": round(T_STATE - SETTLE_S, 6)}
    (root / "configs/fill.toml").write_text(_toml(run, model_of(BASELINE), OUTPUT))
    cont = dict(run, discharge_s=round(T_STATE + CONTINUE_S - SETTLE_S, 6),
                start_from=str(root / "state" / "checkpoint.npz"))
    for name, p in pts.items():
        (root / f"configs/{name}.toml").write_text(_toml(cont, model_of(p), OUTPUT))
    for name in LAYOUTS:
        g = root / f"configs/geometry_{name}.toml"
        g.write_text(layout_geometry(name))
        lay = dict(run, geometry=str(g), discharge_s=round(T_STATE + CONTINUE_S - SETTLE_S, 6),
                   seed=LAYOUTS[name].get("seed", FILL_SEED))
        (root / f"configs/layout_{name}.toml").write_text(_toml(lay, model_of(BASELINE), OUTPUT))
    best = best_point(root)
    if best is not None:
        for seed in CHECK_SEEDS:
            fresh = dict(run, seed=seed, discharge_s=round(T_STATE + CONTINUE_S - SETTLE_S, 6))
            (root / f"configs/best_fill_s{seed}.toml").write_text(_toml(fresh, model_of(best), OUTPUT))


def jobs(root: Path) -> list[Job]:
    """The campaign's jobs in their order (module doc)."""
    py, runs = sys.executable, root / "runs"
    tdem = [str(Path(py).parent / "tdem")]
    out = [Job("fill", (*tdem, "run", "-c", str(root / "configs/fill.toml"), "--out", str(runs / "fill"), "--quiet"),
               root / "state" / "checkpoint.npz", resume_dir=runs / "fill")]
    pts = points(root)
    for name in pts:
        out.append(Job(name, (*tdem, "run", "-c", str(root / f"configs/{name}.toml"), "--out", str(runs / name),
                              "--quiet"), runs / name / "summary.json", after=("fill",), resume_dir=runs / name))
    for name in pts:
        out.append(Job(f"mat_{name}", (py, "-m", "sweeps.studies.joint", "materials", str(root), name),
                       root / "materials" / f"{name}.json", point=name))
    for name in LAYOUTS:
        out.append(Job(f"layout_{name}", (*tdem, "run", "-c", str(root / f"configs/layout_{name}.toml"), "--out",
                                          str(runs / f"layout_{name}"), "--quiet"),
                       runs / f"layout_{name}" / "summary.json", resume_dir=runs / f"layout_{name}"))
    if best_point(root) is not None:
        for seed in CHECK_SEEDS:
            name = f"best_fill_s{seed}"
            out.append(Job(name, (*tdem, "run", "-c", str(root / f"configs/{name}.toml"), "--out", str(runs / name),
                                  "--quiet"), runs / name / "summary.json", resume_dir=runs / name))
    return out


def _order(all_jobs: list[Job], first: list[str] | None) -> list[Job]:
    if not first:
        return all_jobs
    rank = {n: i for i, n in enumerate(first)}
    return sorted(all_jobs, key=lambda j: rank.get(j.name, len(rank)))


def argv_of(job: Job) -> tuple[str, ...]:
    """A run job whose folder holds a checkpoint goes on from it (``tdem run --resume``)."""
    if job.resume_dir is not None and (job.resume_dir / "checkpoint.npz").exists():
        return (job.argv[0], "run", "--resume", str(job.resume_dir), "--quiet")
    return job.argv


#: files of a finished run kept in the run store; the fill's checkpoint too (it starts the continuations)
STORED_FILES = ("summary.json", "timeseries.csv", "config.toml", "tracks.bin")


def store_key(job: Job, root: Path) -> str:
    """The run-store key of a job's result: an exchanger run's by its resolved config and the content of the
    state it starts from (:func:`sweeps.store.run_key_inputs`), a material test's by its model."""
    from sweeps.config import load_config
    from sweeps.store import make_key, run_key_inputs

    if job.point is not None:
        return make_key("experiment", {"joint_materials": model_of(points(root)[job.point]), "size": "full",
                                       "seed": 0})
    return make_key("exchanger", run_key_inputs(load_config(job.argv[job.argv.index("-c") + 1])))


def from_store(job: Job, root: Path, store) -> bool:
    """Copy a job's result from the run store into the campaign, if it is there."""
    hit = store.get(store_key(job, root))
    if hit is None:
        return False
    if job.point is not None:
        job.done.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(hit / "result.json", job.done)
        return True
    job.resume_dir.mkdir(parents=True, exist_ok=True)
    for f in (*STORED_FILES, "checkpoint.npz"):
        if (hit / f).is_file():
            shutil.copyfile(hit / f, job.resume_dir / f)
    if job.name == "fill":
        keep_state(root)
    return True


def to_store(job: Job, root: Path, store) -> None:
    """Keep a finished job's result in the run store."""
    key = store_key(job, root)
    if job.point is not None:
        store.put(key, files={"result.json": job.done}, inputs={"joint": job.name})
        return
    names = (*STORED_FILES, "checkpoint.npz") if job.name == "fill" else STORED_FILES
    store.put(key, files={n: job.resume_dir / n for n in names if (job.resume_dir / n).is_file()},
              inputs={"joint": job.name})


def keep_state(root: Path) -> None:
    """Copy the fill's end state and its config to ``root/state``, the start of every continuation (a
    later resume of the fill would move its own checkpoint on)."""
    (root / "state").mkdir(exist_ok=True)
    shutil.copyfile(root / "runs/fill/config.toml", root / "state/config.toml")
    shutil.copyfile(root / "runs/fill/checkpoint.npz", root / "state/checkpoint.npz")


def campaign(root: Path, workers: int = 2, first: list[str] | None = None, log=print,
             only: list[str] | None = None, store=True) -> None:
    """Run every job not yet done, ``workers`` at a time, each as a process with its log in ``root/logs``.

    A job starts when the jobs it waits for are done; a job that fails is logged and not retried in this
    call (its partial output stays, and the next call resumes it). ``store``: the run store, as
    :func:`sweeps.store.open_store` takes it (True: the default folder; False: none): a job whose result is
    there is copied from it, and every job finished here or before is put there.
    """
    from sweeps.store import open_store

    store = open_store(store)
    write_configs(root)
    (root / "logs").mkdir(exist_ok=True)
    by_name = {j.name: j for j in jobs(root)}
    todo = [j for j in _order(list(by_name.values()), first)
            if not j.done.exists() and (only is None or j.name in only)]
    if store is not None:
        for j in by_name.values():
            if j.done.exists() and (j.resume_dir is None or (j.resume_dir / "summary.json").exists()):
                to_store(j, root, store)
    running: dict[str, tuple[subprocess.Popen, Job, float]] = {}
    failed: set[str] = set()
    env = dict(os.environ, OMP_NUM_THREADS="1")
    while todo or running:
        for name, (proc, job, t0) in list(running.items()):
            if proc.poll() is None:
                continue
            del running[name]
            if name == "fill" and proc.returncode == 0:
                keep_state(root)
            ok = proc.returncode == 0 and job.done.exists()
            failed |= set() if ok else {name}
            if ok and store is not None:
                to_store(job, root, store)
            log(f"{time.strftime('%H:%M:%S')} {name}: {'done' if ok else f'FAILED rc {proc.returncode}'} "
                f"in {time.time() - t0:.0f} s")
        blocked = {j.name for j in todo if any(a in failed for a in j.after)}
        todo = [j for j in todo if j.name not in blocked]
        ready = [j for j in todo if all(by_name[a].done.exists() for a in j.after)]
        while ready and len(running) < workers:
            job = ready.pop(0)
            todo.remove(job)
            if store is not None and from_store(job, root, store):
                log(f"{time.strftime('%H:%M:%S')} {job.name}: from the run store")
                continue
            fh = open(root / "logs" / f"{job.name}.log", "a")
            running[job.name] = (subprocess.Popen(argv_of(job), stdout=fh, stderr=subprocess.STDOUT, env=env),
                                 job, time.time())
            log(f"{time.strftime('%H:%M:%S')} {job.name}: started")
        time.sleep(2.0)


def materials(root: Path, name: str) -> dict:
    """The repose pot and the beaker at the campaign's point ``name`` (full size, seed 0), written to
    ``root/materials/name.json``."""
    from sweeps.studies.data import load_measurements
    from sweeps.studies.seed_study import beaker_check, repose_deg

    mset = load_measurements("seed_experiment")
    model = model_of(points(root)[name])
    deg, wall_s = repose_deg(model, mset, "full", 0)
    res = {"point": name, "repose_deg": deg, "repose_wall_s": wall_s, "beaker": beaker_check(model, mset)}
    path = root / "materials" / f"{name}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(res, indent=2))
    return res


def main(argv=None) -> None:
    """``run ROOT [--workers N] [--first a,b] [--only a,b] [--no-store]`` | ``materials ROOT NAME`` |
    ``configs ROOT``."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if len(argv) < 2 or argv[0] not in ("run", "materials", "configs"):
        raise SystemExit(main.__doc__)
    root = Path(argv[1])
    if argv[0] == "configs":
        write_configs(root)
    elif argv[0] == "materials":
        materials(root, argv[2])
    else:
        workers = int(argv[argv.index("--workers") + 1]) if "--workers" in argv else 2
        first = argv[argv.index("--first") + 1].split(",") if "--first" in argv else None
        only = argv[argv.index("--only") + 1].split(",") if "--only" in argv else None
        campaign(root, workers, first, only=only, store="--no-store" not in argv)


if __name__ == "__main__":
    main()

