"""The runs behind the diagnosis' measured null and error rates, on the mini rig (size ``small``).

Every run is appended as one JSON line to ``--out`` (default ``runs/diagnosis_campaign/runs.jsonl``) as it
finishes, and a restart skips the runs the file already holds (a failed run is tried again, once more at
the end of a pass and at a restart; the last record of a run counts): an interruption loses at most the run
in progress. The noiseless observables are recorded (the noise is added when the sets are analysed, from each
set's seed: :func:`sweeps.studies.generator.noisy_set`), so the record does not depend on the code version
an evaluation cache is keyed by.

Runs, in this order (fill seeds never shared between roles):

* ``design``: the diagnosis' design: ``--replicates`` baseline runs (seeds 0 ..) and ``--design-points``
  Halton nodes (seeds 1000 ..) over the five candidates' parameters, on the design's path;
* ``null``: ``--nulls`` baseline realisations on the design's path (seeds 20000 ..): they set the "no cause
  needed" bound and the naming threshold and report no error rate;
* ``control`` (seeds 30000 ..) and ``hidden`` (seeds 40000 ..), alternating: the blind generator's path
  (:mod:`sweeps.studies.generator`: f64 state, restitution 0.5 ± 0.1), controls with nothing hidden, hidden
  sets with the values of one candidate or a pair drawn from the prior (singles first in turn, then each pair;
  :func:`sweeps.studies.generator.plan`).

``--rig slice``: the same roles on the 20 mm slice at a 12 mm slot (:func:`sweeps.studies.blindset.slice_layout`,
size ``full``, the default model), each run on ``--threads`` CPU threads.

Run::

    nohup python benchmarks/diagnosis_campaign.py > runs/diagnosis_campaign/log.txt 2>&1 &
    nohup python benchmarks/diagnosis_campaign.py --rig slice --candidates \
        glass_wall_friction,rolling_resistance,outlet_width --replicates 2 --design-points 6 --nulls 2 \
        --controls 4 --hidden 4 --pairs 0 --threads 1 --out runs/diagnosis_slice/runs.jsonl \
        > runs/diagnosis_slice/log.txt 2>&1 &

(``sweeps/studies/rates.py`` reads the file: ``python -m sweeps.studies.rates runs/diagnosis_campaign/runs.jsonl``)
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from sweeps.studies import blindset
from sweeps.studies.diagnose import CANDIDATES, check_candidates
from sweeps.studies.evalcache import EvalCache
from sweeps.studies.generator import CONTROL_SEED, HIDDEN_SEED, plan, run_job
from sweeps.studies.validate import as_set
from taichi_dem import runtime


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="runs/diagnosis_campaign/runs.jsonl")
    ap.add_argument("--replicates", type=int, default=8)
    ap.add_argument("--design-points", type=int, default=20)
    ap.add_argument("--nulls", type=int, default=40)
    ap.add_argument("--controls", type=int, default=30)
    ap.add_argument("--hidden", type=int, default=40)
    ap.add_argument("--control-seed", type=int, default=CONTROL_SEED, help="first fill seed of the controls")
    ap.add_argument("--hidden-seed", type=int, default=HIDDEN_SEED, help="first fill seed of the hidden sets")
    ap.add_argument("--sets-only", action="store_true", help="only the controls and hidden sets (a second round)")
    ap.add_argument("--rig", choices=("mini", "slice"), default="mini")
    ap.add_argument("--candidates", default=None, help="comma-separated candidate names (default: all five)")
    ap.add_argument("--pairs", type=int, default=None, help="hidden sets with two effects at most (default: all pairs)")
    ap.add_argument("--threads", type=int, default=None, help="CPU threads of every run (default: Taichi's)")
    a = ap.parse_args(argv)
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    if a.threads:
        runtime.set_cpu_threads(a.threads)
    ms, model, size = ((as_set(blindset.slice_layout()), {}, "full") if a.rig == "slice"
                       else (as_set(blindset.layout()), blindset.MODEL, "small"))
    names = [t.strip() for t in a.candidates.split(",")] if a.candidates else list(CANDIDATES)
    check_candidates(names)
    cache = EvalCache()  # in memory: the rolling runs of one model are shared; the record is the file
    jobs = plan(model, {n: CANDIDATES[n] for n in names}, a.replicates, a.design_points, a.nulls, a.controls,
                a.hidden, a.control_seed, a.hidden_seed, a.pairs)
    if a.sets_only:
        jobs = [j for j in jobs if j["kind"] in ("control", "hidden")]
    for _ in range(2):  # a second pass retries the runs that failed (e.g. while the sources were being edited)
        done = set()
        if out.is_file():
            done = {(r["kind"], r["seed"]) for r in map(json.loads, out.read_text().splitlines())
                    if r and not r["node"]["failed"]}
        for job in jobs:
            if (job["kind"], job["seed"]) in done:
                continue
            t0 = time.perf_counter()
            try:
                node = run_job(ms, job, model, size, cache)
            except Exception as e:  # noqa: BLE001  (a failed run is recorded, the campaign goes on)
                node = {"values": {}, "failed": ["all"], "jammed": False, "error": repr(e)}
            rec = {**job, "node": node, "elapsed_s": time.perf_counter() - t0}
            with out.open("a") as fh:
                fh.write(json.dumps(rec, allow_nan=True) + "\n")
            print(f"{job['kind']} {job['seed']} {rec['elapsed_s']:.1f} s{' FAILED' if node['failed'] else ''}",
                  flush=True)

if __name__ == "__main__":
    main()
