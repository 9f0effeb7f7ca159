"""The wall time of one diagnosis from an empty cache, on the mini rig or on a 20 mm-deep slice of the seed rig.

``--rig slice``: the slice (the seed rig's x/z layout and tubes, 20 mm deep, glass front, steel back, a 12 mm
slot), size ``full`` (0.6 s settling, 1.0 s discharge, E × 1e-4, the defaults), observed as a user of this
rig would: the mass flow and the downward velocities in the glass-wall layer and in the bulk of the four
areas a-d. ``--rig mini``: the blind tests' layout and model (:mod:`sweeps.studies.blindset`: the mini rig's
discharge through the 12 and 16 mm slots, the fill's packing, wall and bulk velocities in two boxes, and the
rolling times; E × 1e-5), size ``small``.

The data are one simulation from fill seed ``--data-seed`` with ``--hidden`` on, plus the blind layout's
measurement noise (:data:`sweeps.studies.blindset.REL_SIGMA`); the diagnosis is the default call (all five
candidates and their pairs, 4 replicates + 20 design nodes; ``--candidates`` and ``--design-points`` narrow
it), with ``--jobs`` workers.

Run::

    python benchmarks/diagnosis_wall_time.py --rig mini --jobs 2 --cache DIR --out mini_diagnosis.json
    python benchmarks/diagnosis_wall_time.py --rig slice --jobs 1 --candidates \
        glass_wall_friction,rolling_resistance --design-points 6 --cache DIR --out slice_diagnosis.json

(the commands of docs/diagnose.md's figures; the slice's default call, 24 runs, takes over an hour)

The wall time of the data run and of the diagnosis are written apart; the diagnosis' runs are its own
(a cache that already holds them gives the analysis time only, and the result says how many it ran).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from sweeps.executors import make_executor
from sweeps.studies import blindset
from sweeps.studies.diagnose import check_candidates, diagnose
from sweeps.studies.evalcache import EvalCache
from sweeps.studies.selftest import synthetic_set


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rig", choices=("slice", "mini"), default="slice")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--cache", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--data-seed", type=int, default=2001)
    ap.add_argument("--hidden", default='{"particle_glass.friction": 0.10}', help="JSON: parameter -> value")
    ap.add_argument("--candidates", default=None,
                    help="comma-separated candidate names (default: all five, as diagnose's default call)")
    ap.add_argument("--design-points", type=int, default=20, help="design nodes besides the replicates")
    ap.add_argument("--replicates", type=int, default=4, help="baseline replicates (fill seeds 0 onwards)")
    a = ap.parse_args(argv)
    cache, hidden = EvalCache(Path(a.cache)), json.loads(a.hidden)
    candidates = [t.strip() for t in a.candidates.split(",") if t.strip()] if a.candidates else None
    if candidates:
        check_candidates(candidates)
    t0 = time.perf_counter()
    lay, model, size = ((blindset.slice_layout(), {}, "full") if a.rig == "slice"
                        else (blindset.layout(), blindset.MODEL, "small"))
    data = synthetic_set(lay, model, hidden, size, a.data_seed, cache, blindset.REL_SIGMA,
                         name=f"{a.rig}_{a.data_seed}")
    t_data = time.perf_counter() - t0
    t0 = time.perf_counter()
    r = diagnose(data, model, size=size, seed=0, cache=cache, candidates=candidates,
                 design_points=a.design_points, replicates=a.replicates, executor=make_executor(a.jobs))
    t_diag = time.perf_counter() - t0
    res = {"rig": a.rig, "hidden": hidden, "data_seed": a.data_seed, "jobs": a.jobs,
           "candidates_tried": a.candidates or "all", "design_points": a.design_points,
           "replicates": a.replicates, "data_wall_s": round(t_data, 1),
           "diagnosis_wall_s": round(t_diag, 1), "diagnosis_runs": r["runs"], "cause": r["cause"],
           "candidates": [{k: c[k] for k in ("name", "score", "consistent") if k in c} for c in r["candidates"]],
           "features": {k: {kk: v[kk] for kk in ("z_baseline",) if kk in v} for k, v in r["features"].items()},
           "data": data}
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(res, indent=1, default=str))
    print(json.dumps({k: res[k] for k in ("data_wall_s", "diagnosis_wall_s", "diagnosis_runs", "cause")},
                     default=str))
    return res


if __name__ == "__main__":
    main()
