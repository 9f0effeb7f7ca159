"""Two source trees of tdem timed at the same time, one core each: the ratio of their step speeds.

    git worktree add --detach ../tdem-before HEAD~1
    python benchmarks/paired_trees.py ../tdem-before . --case 20k --steps 2000 --rounds 4 --out DIR

On a shared machine the speed drifts by ±20–30 % within minutes, more than most changes to a kernel gain,
and runs made in turns see different drifts. Here both trees run ``tdem bench --threads 1`` at once, each
pinned to its own core (``taskset``, the first two cores this process may use), so that a drift of the
machine slows both; the cores are swapped every round, so that a difference between the two cores cancels
over an even number of rounds. Each tree runs with its own Taichi offline cache (``DIR/ticache_a``,
``DIR/ticache_b``), and each JSON goes to ``DIR/{a,b}_<round>.json``.

Printed and written to ``DIR/paired.json``: per round, the particle-steps/s of both trees, their ratio
(b over a) and the contact pass's time (``kernel_ms.contacts_ms``); the median ratio over the rounds.
Needs two cores and ``taskset`` (util-linux).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
from pathlib import Path


def bench_command(case: str, steps: int, out: Path) -> list[str]:
    return [sys.executable, "-m", "sweeps.cli", "bench", "--case", case, "--steps", str(steps), "--threads", "1",
            "--json", str(out)]


def run_round(trees: dict[str, Path], cores: dict[str, int], case: str, steps: int, out: Path, k: int) -> dict:
    procs = {}
    for side, tree in trees.items():
        env = dict(os.environ, PYTHONPATH=str(tree), OMP_NUM_THREADS="1",
                   TI_OFFLINE_CACHE_FILE_PATH=str(out / f"ticache_{side}"))
        log = (out / f"{side}_{k}.log").open("w")
        procs[side] = (subprocess.Popen(["taskset", "-c", str(cores[side])]
                                        + bench_command(case, steps, out / f"{side}_{k}.json"),
                                        cwd=tree, env=env, stdout=log, stderr=subprocess.STDOUT), log)
    for proc, log in procs.values():
        proc.wait()
        log.close()
    row = {"round": k, "cores": cores}
    for side, (proc, _) in procs.items():
        if proc.returncode != 0:
            raise SystemExit(f"tree {side} ({trees[side]}): tdem bench failed, see {out / f'{side}_{k}.log'}")
        r = json.loads((out / f"{side}_{k}.json").read_text())
        row[side] = {"particle_steps_per_s": r["particle_steps_per_s"], "particles": r["particles"],
                     "contacts_ms": r["kernel_ms"].get("contacts_ms"), "compile_warmup_s": r["compile_warmup_s"]}
    row["ratio_b_over_a"] = row["b"]["particle_steps_per_s"] / row["a"]["particle_steps_per_s"]
    return row


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("tree_a", type=Path, help="the reference tree (a checkout of tdem)")
    ap.add_argument("tree_b", type=Path, help="the tree compared with it")
    ap.add_argument("--case", default="20k", help="a case of tdem bench: full, 20k or mini")
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--rounds", type=int, default=4, help="an even number swaps the cores equally often")
    ap.add_argument("--out", type=Path, required=True)
    a = ap.parse_args(argv)
    if a.rounds < 1 or a.steps < 1:
        raise SystemExit(f"--rounds and --steps must be >= 1, got {a.rounds} and {a.steps}")
    trees = {"a": a.tree_a.resolve(), "b": a.tree_b.resolve()}
    for side, tree in trees.items():
        if not (tree / "taichi_dem").is_dir():
            raise SystemExit(f"tree_{side} = {tree}: not a checkout of tdem (no taichi_dem/ in it)")
    if shutil.which("taskset") is None:
        raise SystemExit("taskset not found (package util-linux): it pins each tree to its own core")
    if len(os.sched_getaffinity(0)) < 2:
        raise SystemExit("two usable cores are needed: the trees run at the same time, one core each")
    a.out.mkdir(parents=True, exist_ok=True)
    c0, c1 = sorted(os.sched_getaffinity(0))[:2]
    rows = []
    for k in range(1, a.rounds + 1):
        cores = {"a": c0, "b": c1} if k % 2 else {"a": c1, "b": c0}
        row = run_round(trees, cores, a.case, a.steps, a.out, k)
        rows.append(row)
        speed = {side: row[side]["particle_steps_per_s"] / 1e6 for side in "ab"}
        print(f"round {k}: a {speed['a']:.3f}, b {speed['b']:.3f} M particle-steps/s, b/a {row['ratio_b_over_a']:.3f};"
              f" contact pass a {row['a']['contacts_ms']} ms, b {row['b']['contacts_ms']} ms", flush=True)
    result = {"case": a.case, "steps": a.steps, "rounds": rows,
              "median_ratio_b_over_a": statistics.median(r["ratio_b_over_a"] for r in rows)}
    (a.out / "paired.json").write_text(json.dumps(result, indent=1))
    print(f"median b/a over {len(rows)} rounds: {result['median_ratio_b_over_a']:.3f}")
    return result


if __name__ == "__main__":
    main()
