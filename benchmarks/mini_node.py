"""Where the time of one diagnosis run on the mini rig goes: steps and neighbour builds per phase, warm.

    python benchmarks/mini_node.py --seeds 1,2,3 --out mini_node.json

Runs the blind tests' discharge (:mod:`sweeps.studies.blindset`: the mini rig, E × 1e-5, 0.3 s of settling
from a lattice, 0.4 s of discharge, size "small") once per seed in one process, as a warm worker of a
diagnosis runs them: the first run compiles, the others reuse its engine. For each run: its wall time, and
per phase (fill, discharge) the steps, the neighbour builds and the wall time of ``ExchangerRun.advance``
(the steps with their sensors and sorts), with the run's own timings (``summary.json``).
"""

from __future__ import annotations

import argparse
import collections
import json
import tempfile
import time
from pathlib import Path


def main(argv=None) -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="1,2,3", help="comma-separated fill seeds, one run each")
    ap.add_argument("--out", type=Path, default=None, help="write the rows as JSON here")
    a = ap.parse_args(argv)
    seeds = [int(s) for s in a.seeds.split(",") if s.strip()]
    if not seeds:
        raise SystemExit("--seeds: give at least one seed")

    import sweeps.run as run_module
    from sweeps.studies import blindset
    from sweeps.studies.experiments import run_discharge

    phases: dict = collections.defaultdict(lambda: {"steps": 0, "builds": 0, "wall_s": 0.0})
    advance = run_module.ExchangerRun.advance

    def counted(self, duration, phase):
        s0, b0, t0 = self.sim.steps, (self.sim.grid.builds if self.sim.grid else 0), time.perf_counter()
        advance(self, duration, phase)
        row = phases[phase]
        row["steps"] += self.sim.steps - s0
        row["builds"] += self.sim.grid.builds - b0
        row["wall_s"] += time.perf_counter() - t0

    run_module.ExchangerRun.advance = counted
    rows = []
    try:
        for seed in seeds:
            phases.clear()
            with tempfile.TemporaryDirectory(prefix="tdem_mini_node_") as out:
                t0 = time.perf_counter()
                run_discharge(dict(blindset.MODEL), {"discharge_s": blindset.DISCHARGE_S, "out_dir": out},
                              size="small", seed=seed)
                wall = time.perf_counter() - t0
                summary = json.loads((Path(out) / "summary.json").read_text())
            row = {"seed": seed, "wall_s": round(wall, 3), "phases": {k: dict(v) for k, v in phases.items()},
                   "timings_s": summary["timings_s"], "steps": summary["simulation"]["steps"],
                   "neighbor_builds": summary["simulation"]["neighbor_builds"]}
            rows.append(row)
            per = ", ".join(f"{k} {v['steps']} steps / {v['builds']} builds / {v['wall_s']:.2f} s"
                            for k, v in row["phases"].items())
            print(f"seed {seed}: {wall:.2f} s; {per}", flush=True)
    finally:
        run_module.ExchangerRun.advance = advance
    if a.out:
        a.out.write_text(json.dumps(rows, indent=1))
    return rows


if __name__ == "__main__":
    main()
