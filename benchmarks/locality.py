"""What the particle order costs: one state, timed in three orders.

    python benchmarks/locality.py runs/seed_full/checkpoint.npz --threads 1 --json out.json

The active particles of an exchanger checkpoint (positions, radii, velocities; its geometry preset and
capacity) are added to a fresh run of the same preset in the slot order of the checkpoint (``as-is``),
in a random order (``random``), or in the order of their 5 mm cell (``cell``); 30 steps with the outlet
open build the contact histories. Then the two force passes (own pairs with the walls; mirror sums)
and a neighbour build are timed, best of 5 × 4 calls (the forces they overwrite are put back), before
and after a ``Simulation.sort_by_cell`` (also timed, with the neighbour build it ends with). Each order
runs in its own process, so each gets a fresh Taichi runtime.
"""

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def _best(fn, reps=20):
    import taichi as ti

    fn()
    ti.sync()
    best = float("inf")
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(reps // 5):
            fn()
        ti.sync()
        best = min(best, (time.perf_counter() - t0) / (reps // 5))
    return 1e3 * best


def _passes(sim) -> dict:
    import taichi as ti

    st, n, L = sim.particles, sim.particles.high, sim.grid.pool

    @ti.kernel
    def own(n: ti.i32):
        for i in range(n):
            sim._forces_own(i, L, 0.0)

    @ti.kernel
    def mirror(n: ti.i32):
        for i in range(n):
            if st.active[i] == 1:
                sim._forces_mirror(i, L)

    # the mirror pass adds into force/torque at every call: keep the state's own for the steps after
    kept = st.force.to_numpy(), st.torque.to_numpy()
    out = {"own_ms": _best(lambda: own(n)), "mirror_ms": _best(lambda: mirror(n)),
           "build_ms": _best(lambda: sim.grid.build(sim._r_max), reps=5)}
    st.force.from_numpy(kept[0])
    st.torque.from_numpy(kept[1])
    return out


def measure(checkpoint: Path, order: str, threads: int, preset: str) -> dict:
    from taichi_dem import runtime
    from taichi_dem.config import load_config
    from taichi_dem.exchanger import ExchangerRun

    runtime.ensure("cpu", "f32", threads)
    d = np.load(checkpoint)
    cap = d["p_pos"].shape[0]
    a = d["p_active"].astype(bool)
    pos, rad, vel = d["p_pos"][a], d["p_radius"][a], d["p_vel"][a]
    if order == "random":
        k = np.random.default_rng(0).permutation(len(pos))
    elif order == "cell":
        c = np.floor((pos - pos.min(0)) / 5e-3).astype(np.int64)
        k = np.lexsort((c[:, 0], c[:, 1], c[:, 2]))
    else:
        k = np.arange(len(pos))
    cfg = load_config(overrides={"run": {"geometry": preset, "execution": "parallel", "max_particles": cap},
                                 "output": {"frame_interval_s": 0.0}})
    r = ExchangerRun(cfg, tempfile.mkdtemp(prefix="tdem-locality-"))
    sim = r.sim
    sim.add_particles(pos[k], rad[k], "particle", velocity=vel[k])
    sim.set_gate("outlet", True)
    sim.run(steps=30)
    out = {"order": order, "particles": int(a.sum()), "threads": threads, "before_sort": _passes(sim)}
    sorts = []
    for _ in range(2):  # the first sort compiles its copies; each includes the neighbour build after it
        t0 = time.perf_counter()
        sim.sort_by_cell()
        sorts.append(time.perf_counter() - t0)
    sim.run(steps=30)
    out["after_sort"] = _passes(sim)
    out["sort_s"] = sorts
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkpoint", type=Path)
    ap.add_argument("--preset", default="seed", help="geometry preset of the checkpoint's run")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--orders", default="as-is,random,cell")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--one", default=None, help=argparse.SUPPRESS)  # one order, in this process
    a = ap.parse_args()
    if a.one:
        print(json.dumps(measure(a.checkpoint, a.one, a.threads, a.preset)))
        return
    results = []
    for order in a.orders.split(","):
        r = subprocess.run([sys.executable, __file__, str(a.checkpoint), "--preset", a.preset, "--threads",
                            str(a.threads), "--one", order], capture_output=True, text=True, check=True)
        res = json.loads(r.stdout.strip().splitlines()[-1])
        results.append(res)
        b, s = res["before_sort"], res["after_sort"]
        print(f"{order:>7}: own {b['own_ms']:.2f} -> {s['own_ms']:.2f} ms, mirror {b['mirror_ms']:.2f} -> "
              f"{s['mirror_ms']:.2f} ms, build {b['build_ms']:.1f} -> {s['build_ms']:.1f} ms; "
              f"sort {res['sort_s'][1]:.3f} s (first {res['sort_s'][0]:.2f} s)", flush=True)
    if a.json:
        a.json.write_text(json.dumps({"checkpoint": str(a.checkpoint), "results": results}, indent=1))


if __name__ == "__main__":
    main()
