"""tdem against LIGGGHTS 3.8 on the same exchanger discharge case, on this machine, in one go.

    python benchmarks/side_by_side.py --case 20k --cores 1,2 --steps 5000 --fill-steps 8000

1. tdem: ``tdem bench --case CASE --json FILE --threads N`` for each N in ``--cores`` (skip with
   ``--skip-tdem``). Expected JSON keys: case, particles, steps, particle_steps_per_s, ms_per_step,
   bytes_per_particle, arch, threads, mass_flow_gps, mass_flow_err_gps.
2. LIGGGHTS: the deck of ``benchmarks/make_liggghts_deck.py`` for the same preset (written to
   ``benchmarks/liggghts/<preset>/``). The settle (outlet closed) runs once, at the largest rank count,
   and is reused by every discharge run (``--reuse-settle`` also reuses an earlier one with the same
   deck); then the discharge runs from the same restart at 1, 2, ... MPI ranks. Speed = discharge
   steps × mean atoms / the sum of LIGGGHTS' "Loop time"s of the discharge run (which runs in 0.02 s
   recycle chunks), in particle-steps per second.
3. Mass flow, both codes the same way: the mass that has crossed 2 r below the slot plane per second
   in steady state. LIGGGHTS records the counted mass every 0.01 s; the interval flows get tdem's own
   estimator (``sweeps.sensors``: MSER-5 warm-up truncation, then the mean with a batch-means
   standard error). Agreement criterion: |Q_tdem - Q_liggghts| < 2 sqrt(σ_tdem² + σ_liggghts²)
   + 5 % of their mean.
4. Prints a table and the ratios tdem/LIGGGHTS (particle-steps/s) at each core count; writes
   ``benchmarks/results/side_by_side.json``.

Nothing is installed by this script: without ``liggghts`` on the PATH it says how to install it and
exits with status 2. The load average before each run is recorded, since a busy machine slows both.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from benchmarks.make_liggghts_deck import PROCESSORS, make_deck  # noqa: E402
from sweeps.sensors import batch_mean, mser_truncation  # noqa: E402

CASES = {"20k": "bench20k", "full": "seed"}
#: tdem bench's fixed seed (sweeps.bench.BENCH_SEED), so both start from the same lattice
try:
    from sweeps.bench import BENCH_SEED
except ImportError:  # pragma: no cover - older tdem without the bench module
    BENCH_SEED = 12345
INSTALL_HINT = ("liggghts was not found on the PATH. Install LIGGGHTS 3.8 (Debian/Ubuntu package) with\n"
                "    sudo apt-get install liggghts\n"
                "(MPI runs use: mpirun -np 2 liggghts -in deck). This script does not install anything.")
LOOP_RE = re.compile(r"Loop time of ([0-9.eE+-]+) on (\d+) procs for (\d+) steps with (\d+) atoms")


def agreement(q1: float, e1: float, q2: float, e2: float, sigmas: float = 2.0, rel: float = 0.05) -> dict:
    """|q1 - q2| < sigmas × sqrt(e1² + e2²) + rel × mean(q1, q2); NaN errors count as 0."""
    e1 = 0.0 if not np.isfinite(e1) else e1
    e2 = 0.0 if not np.isfinite(e2) else e2
    diff = abs(q1 - q2)
    tol = sigmas * math.hypot(e1, e2) + rel * 0.5 * (abs(q1) + abs(q2))
    return {"diff_gps": diff, "tolerance_gps": tol, "agree": bool(diff < tol),
            "criterion": f"|dQ| < {sigmas:g} sqrt(s1^2 + s2^2) + {rel:.0%} of the mean"}


def parse_loop_times(log_text: str) -> list[dict]:
    """Every 'Loop time of T on P procs for N steps with M atoms' line of a LIGGGHTS log."""
    return [{"loop_s": float(m[1]), "procs": int(m[2]), "steps": int(m[3]), "atoms": int(m[4])}
            for m in LOOP_RE.finditer(log_text)]


def read_massflow(path: Path) -> np.ndarray:
    """Rows (step, discharged_kg, discharged_n, atoms) of the deck's fix print file."""
    rows = [[float(c) for c in ln.split()] for ln in Path(path).read_text().splitlines()
            if ln.strip() and not ln.startswith("#") and not ln.startswith("step")]
    return np.array(rows).reshape(-1, 4)


def window_mass_flow(rows: np.ndarray, dt: float, start_step: int) -> dict:
    """Mass flow [g/s] over the timed window (steps >= start_step), as ``tdem bench`` measures it:
    discharged mass / window time, standard error from up to 10 batch means of the sample flows."""
    rows = rows[rows[:, 0] >= start_step]
    if len(rows) < 3:
        return {"detected": False, "reason": f"only {len(rows)} samples in the window"}
    t = rows[:, 0] * dt
    m = rows[:, 1]
    q = 1e3 * np.diff(m) / np.diff(t)
    nb = min(10, len(q))
    err = float(np.std([b.mean() for b in np.array_split(q, nb)], ddof=1) / math.sqrt(nb)) if nb > 1 else math.nan
    return {"detected": True, "mass_flow_gps": float(1e3 * (m[-1] - m[0]) / (t[-1] - t[0])),
            "mass_flow_err_gps": err, "samples": int(len(q)), "window_s": float(t[-1] - t[0]),
            "discharged_g": float(1e3 * m[-1]), "discharged_n": int(rows[-1, 2]),
            "mean_atoms": float(rows[:, 3].mean())}


def steady_mass_flow(rows: np.ndarray, dt: float) -> dict:
    """Steady mass flow [g/s] ± standard error of a whole record (tdem's run estimator: MSER-5
    warm-up truncation, then the mean with a batch-means standard error)."""
    if len(rows) < 3:
        return {"detected": False, "reason": f"only {len(rows)} samples"}
    t = rows[:, 0] * dt
    m = rows[:, 1]
    q = 1e3 * np.diff(m) / np.diff(t)  # g/s per sample interval
    k = mser_truncation(q)
    mean, err, n = batch_mean(q[k:])
    return {"detected": n >= 4, "mass_flow_gps": mean, "mass_flow_err_gps": err, "samples": int(n),
            "start_after_opening_s": float(t[k + 1] - t[0]),
            "discharged_g": float(1e3 * m[-1]), "discharged_n": int(rows[-1, 2]),
            "mean_atoms": float(rows[:, 3].mean())}


def _mpi_cmd(ranks: int, args: list[str]) -> list[str]:
    if ranks == 1:
        return ["liggghts", *args]
    return ["mpirun", "--allow-run-as-root", "-np", str(ranks), "liggghts", *args]


def _run(cmd: list[str], cwd: Path, log: Path, timeout: float) -> tuple[int, float]:
    t0 = time.perf_counter()
    with open(log.with_suffix(".out"), "w") as fh:
        rc = subprocess.run(cmd, cwd=cwd, stdout=fh, stderr=subprocess.STDOUT, timeout=timeout).returncode
    return rc, time.perf_counter() - t0


def repo_relative(path: Path) -> str:
    """``path`` relative to the repository when inside it (results name no machine's folders), else as given."""
    try:
        return str(Path(path).resolve().relative_to(HERE.parent))
    except ValueError:
        return str(path)


def run_liggghts(deck_dir: Path, ranks_list: list[int], timeout: float, reuse_settle: bool,
                 warmup_steps: int = 0) -> dict:
    """Settle once, then the discharge at each rank count; speed and flow over the steps after
    ``warmup_steps`` (the flow development, untimed as in ``tdem bench``)."""
    meta = json.loads((deck_dir / "deck.json").read_text())
    settle_key = {k: meta[k] for k in ("preset", "seed", "fill_steps", "lattice_particles", "dt_s", "processors")}
    stamp = deck_dir / "settled.json"
    out: dict = {"deck": repo_relative(deck_dir), "processors": meta["processors"], "dt_s": meta["dt_s"], "runs": []}
    have = (reuse_settle and (deck_dir / "settled.restart").exists() and stamp.exists()
            and json.loads(stamp.read_text()) == settle_key)
    if have:
        out["settle"] = {"reused": True}
    else:
        ranks = max(ranks_list)
        load = os.getloadavg()[0]
        rc, wall = _run(_mpi_cmd(ranks, ["-in", "settle.in", "-log", "settle.log"]), deck_dir,
                        deck_dir / "settle.log", timeout)
        if rc != 0:
            raise RuntimeError(f"LIGGGHTS settle failed (rc {rc}); see {deck_dir / 'settle.out'}")
        loops = parse_loop_times((deck_dir / "settle.log").read_text())
        out["settle"] = {"reused": False, "ranks": ranks, "wall_s": wall, "load_avg_before": load,
                         "loop": loops[-1] if loops else None}
        stamp.write_text(json.dumps(settle_key))
    for ranks in ranks_list:
        tag = f"np{ranks}"
        log = deck_dir / f"discharge_{tag}.log"
        load = os.getloadavg()[0]
        rc, wall = _run(_mpi_cmd(ranks, ["-in", "discharge.in", "-log", log.name, "-var", "tag", tag]),
                        deck_dir, log, timeout)
        if rc != 0:
            raise RuntimeError(f"LIGGGHTS discharge at {ranks} ranks failed (rc {rc}); see {log.with_suffix('.out')}")
        loops = parse_loop_times(log.read_text())
        if not loops:
            raise RuntimeError(f"no 'Loop time' line in {log}")
        # the discharge runs in recycle chunks: sum the loop times and steps of the chunks after the
        # warm-up (a chunk counts when it starts at or after warmup_steps)
        starts = np.cumsum([0] + [x["steps"] for x in loops[:-1]])
        timed = [x for x, s0 in zip(loops, starts, strict=True) if s0 >= warmup_steps] or loops
        first = int(starts[len(loops) - len(timed)])
        loop = {"loop_s": sum(x["loop_s"] for x in timed), "steps": sum(x["steps"] for x in timed),
                "atoms": loops[-1]["atoms"], "chunks": len(timed)}
        rows = read_massflow(deck_dir / f"massflow_{tag}.txt")
        step0 = int(rows[0, 0]) if len(rows) else 0
        flow = window_mass_flow(rows, meta["dt_s"], step0 + first)
        flow["whole_record_mser"] = steady_mass_flow(rows, meta["dt_s"])
        atoms = flow.get("mean_atoms", loop["atoms"])
        out["runs"].append({"ranks": ranks, "steps": loop["steps"], "loop_s": loop["loop_s"],
                            "atoms_end": loop["atoms"], "mean_atoms": atoms, "chunks": loop["chunks"],
                            "particle_steps_per_s": loop["steps"] * atoms / loop["loop_s"],
                            "ms_per_step": 1e3 * loop["loop_s"] / loop["steps"], "wall_s": wall,
                            "load_avg_before": load, "flow": flow})
    return out


def run_tdem(case: str, threads: int, json_path: Path, extra: list[str], timeout: float) -> dict:
    exe = shutil.which("tdem") or str(Path(sys.executable).with_name("tdem"))
    cmd = [exe, "bench", "--case", case, "--json", str(json_path), "--threads", str(threads), *extra]
    load = os.getloadavg()[0]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    if r.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed (rc {r.returncode}):\n{r.stderr[-2000:]}")
    res = json.loads(json_path.read_text())
    if isinstance(res, dict) and "results" in res:
        res = res["results"]
    if isinstance(res, list):  # a list of case results: take this case's
        res = next((x for x in res if x.get("case") == case), res[0])
    res["load_avg_before"] = load
    return res


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="tdem vs LIGGGHTS 3.8 on the same exchanger discharge")
    ap.add_argument("--case", choices=sorted(CASES), default="20k")
    ap.add_argument("--steps", type=int, default=2550,
                    help="timed discharge steps, both codes (tdem bench --steps; LIGGGHTS after its warm-up)")
    ap.add_argument("--fill-s", type=float, default=0.3, help="settle time, outlet closed (tdem bench: 0.3 s)")
    ap.add_argument("--flow-s", type=float, default=0.15,
                    help="untimed flow development after opening (tdem bench: 0.15 s)")
    ap.add_argument("--cores", default="1,2", help="comma-separated thread / MPI rank counts")
    ap.add_argument("--seed", type=int, default=BENCH_SEED, help="lattice seed (tdem bench's BENCH_SEED)")
    ap.add_argument("--skip-tdem", action="store_true", help="LIGGGHTS only")
    ap.add_argument("--skip-liggghts", action="store_true", help="tdem only")
    ap.add_argument("--tdem-arg", action="append", default=[], help="extra argument for tdem bench (repeatable)")
    ap.add_argument("--model", type=Path, default=None,
                    help="model TOML (its [model] tables) for both codes, e.g. a calibrated set; default: tdem's")
    ap.add_argument("--reuse-settle", action="store_true", help="reuse an earlier settle of the same deck")
    ap.add_argument("--deck-dir", type=Path, default=None)
    ap.add_argument("--processors", default=PROCESSORS, help="LIGGGHTS MPI grid (default: '%(default)s')")
    ap.add_argument("--out", type=Path, default=HERE / "results" / "side_by_side.json")
    ap.add_argument("--timeout", type=float, default=3600.0, help="per run [s]")
    a = ap.parse_args(argv)
    cores = [int(c) for c in a.cores.split(",") if c.strip()]
    preset = CASES[a.case]

    if not a.skip_liggghts and shutil.which("liggghts") is None:
        print(INSTALL_HINT, file=sys.stderr)
        return 2
    if not a.skip_liggghts and max(cores) > 1 and shutil.which("mpirun") is None:
        print("mpirun was not found (needed for more than one LIGGGHTS rank): sudo apt-get install openmpi-bin",
              file=sys.stderr)
        return 2

    result: dict = {"case": a.case, "preset": preset, "model": str(a.model) if a.model else None,
                    "cores": cores, "cpu_count": os.cpu_count(),
                    "started": time.strftime("%Y-%m-%dT%H:%M:%S"), "tdem": {}, "liggghts": None}
    a.out.parent.mkdir(parents=True, exist_ok=True)

    if not a.skip_tdem:
        for n in cores:
            jp = a.out.parent / f"tdem_{a.case}_t{n}.json"
            print(f"tdem bench --case {a.case} --threads {n} ...", flush=True)
            model_arg = ["--model", str(a.model)] if a.model else []
            res = run_tdem(a.case, n, jp, ["--steps", str(a.steps), *model_arg, *a.tdem_arg], a.timeout)
            result["tdem"][str(n)] = res

    if not a.skip_liggghts:
        deck_dir = a.deck_dir or HERE / "liggghts" / preset
        from benchmarks.make_liggghts_deck import tdem_time_step
        from sweeps.config import load_config
        from sweeps.studies.commands import load_model

        # the same [model] tables as tdem's run: the deck writes its pair coefficients from cfg.model
        cfg = load_config(overrides={"model": load_model(str(a.model)) if a.model else {}})
        dt = tdem_time_step(cfg)
        every = max(1, int(round(cfg.run.recycle_interval_s / dt)))
        # warm-up rounded up to whole recycle chunks, so the timed window is exactly --steps steps
        fill_steps, warmup = int(round(a.fill_s / dt)), every * math.ceil(round(a.flow_s / dt) / every)
        make_deck(preset, deck_dir, steps=warmup + a.steps, fill_steps=fill_steps, seed=a.seed,
                  processors=a.processors, cfg=cfg)
        print(f"LIGGGHTS deck {deck_dir}; settle {fill_steps} steps, discharge {warmup} + {a.steps} timed steps "
              f"at ranks {cores}", flush=True)
        result["liggghts"] = run_liggghts(deck_dir, cores, a.timeout, a.reuse_settle, warmup_steps=warmup)

    # ------------------------------------------------------------------ table
    rows = []
    lig = {r["ranks"]: r for r in (result["liggghts"] or {}).get("runs", [])}
    for n in cores:
        t = result["tdem"].get(str(n))
        g = lig.get(n)
        row = {"cores": n,
               "tdem_particle_steps_per_s": t["particle_steps_per_s"] if t else None,
               "liggghts_particle_steps_per_s": g["particle_steps_per_s"] if g else None}
        row["ratio_tdem_over_liggghts"] = (row["tdem_particle_steps_per_s"] / row["liggghts_particle_steps_per_s"]
                                           if t and g else None)
        row["tdem_mass_flow_gps"] = [t.get("mass_flow_gps"), t.get("mass_flow_err_gps")] if t else None
        row["liggghts_mass_flow_gps"] = ([g["flow"].get("mass_flow_gps"), g["flow"].get("mass_flow_err_gps")]
                                         if g else None)
        if t and g and g["flow"].get("detected") and t.get("mass_flow_gps") is not None:
            row["mass_flow_check"] = agreement(t["mass_flow_gps"], t.get("mass_flow_err_gps", float("nan")),
                                               g["flow"]["mass_flow_gps"], g["flow"]["mass_flow_err_gps"])
        rows.append(row)
    result["table"] = rows

    def f(x, fmt="{:.3g}"):
        return "-" if x is None else fmt.format(x)

    def q(pair):
        return "-" if not pair or pair[0] is None else f"{pair[0]:.2f} ± {pair[1]:.2f}"

    print(f"\ncase {a.case} ({preset}); load average now {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    print(f"{'cores':>5} | {'tdem p-steps/s':>15} | {'LIGGGHTS p-steps/s':>18} | {'tdem/LIGGGHTS':>13} | "
          f"{'Q tdem [g/s]':>15} | {'Q LIGGGHTS [g/s]':>16} | agree")
    for r in rows:
        chk = r.get("mass_flow_check")
        print(f"{r['cores']:>5} | {f(r['tdem_particle_steps_per_s']):>15} | "
              f"{f(r['liggghts_particle_steps_per_s']):>18} | "
              f"{f(r['ratio_tdem_over_liggghts'], '{:.2f}'):>13} | {q(r['tdem_mass_flow_gps']):>15} | "
              f"{q(r['liggghts_mass_flow_gps']):>16} | {'-' if chk is None else ('yes' if chk['agree'] else 'NO')}")
    a.out.write_text(json.dumps(result, indent=2, default=float))
    print(f"\nwrote {a.out}")
    bad = [r for r in rows if r.get("mass_flow_check") and not r["mass_flow_check"]["agree"]]
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
