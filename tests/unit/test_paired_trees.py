"""benchmarks/paired_trees.py: both trees at once on swapped cores, the ratio b/a per round and its median.

The bench itself is replaced by a stand-in that writes the JSON ``tdem bench`` would, with a speed fixed by
the tree it runs in, so the pairing, the core swap and the arithmetic are checked in a second, without Taichi.
"""

import json
import os
import shutil
import sys

import pytest

from benchmarks import paired_trees

TWO_CORES = shutil.which("taskset") is not None and len(os.sched_getaffinity(0)) >= 2

#: the stand-in for `tdem bench`: the speed of round k is the k-th number in the tree's file `speed` (the round
#: is in the JSON's name, `<side>_<k>.json`), the core is read from the affinity
STAND_IN = (
    "import json, os, sys; from pathlib import Path; out = Path(sys.argv[1]);"
    "speed = float(Path('speed').read_text().split()[int(out.stem.split('_')[1]) - 1]);"
    "out.write_text(json.dumps({'particle_steps_per_s': speed, 'particles': 10, 'compile_warmup_s': 0.0,"
    "'kernel_ms': {'contacts_ms': 1.0}, 'core': sorted(os.sched_getaffinity(0))}))"
)


def _tree(tmp_path, name, *speeds):
    tree = tmp_path / name
    (tree / "taichi_dem").mkdir(parents=True)
    (tree / "speed").write_text(" ".join(map(str, speeds)))
    return tree


@pytest.mark.skipif(not TWO_CORES, reason="needs taskset and two usable cores")
def test_rounds_swap_cores_and_report_the_median_ratio(tmp_path, monkeypatch):
    monkeypatch.setattr(paired_trees, "bench_command", lambda case, steps, out: [sys.executable, "-c", STAND_IN,
                                                                                   str(out)])
    a, b = _tree(tmp_path, "a", 4.0e6, 4.0e6, 4.0e6), _tree(tmp_path, "b", 5.0e6, 6.0e6, 4.5e6)
    out = tmp_path / "out"
    res = paired_trees.main([str(a), str(b), "--rounds", "3", "--out", str(out)])
    assert [r["ratio_b_over_a"] for r in res["rounds"]] == pytest.approx([1.25, 1.5, 1.125])
    assert res["median_ratio_b_over_a"] == pytest.approx(1.25)  # the median, not the mean (1.29)
    c0, c1 = sorted(os.sched_getaffinity(0))[:2]
    cores = [json.loads((out / f"a_{k}.json").read_text())["core"] for k in (1, 2, 3)]
    assert cores == [[c0], [c1], [c0]]  # a's core alternates; b took the other
    assert [json.loads((out / f"b_{k}.json").read_text())["core"] for k in (1, 2, 3)] == [[c1], [c0], [c1]]
    assert json.loads((out / "paired.json").read_text())["median_ratio_b_over_a"] == pytest.approx(1.25)


def test_a_tree_that_is_not_a_checkout_is_named(tmp_path):
    a = _tree(tmp_path, "a", 1.0)
    with pytest.raises(SystemExit, match="tree_b = .*not a checkout of tdem"):
        paired_trees.main([str(a), str(tmp_path / "elsewhere"), "--out", str(tmp_path / "out")])
    with pytest.raises(SystemExit, match="--rounds and --steps must be >= 1"):
        paired_trees.main([str(a), str(a), "--rounds", "0", "--out", str(tmp_path / "out")])
