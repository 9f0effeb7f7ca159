"""Candidates that continue one saved state (``run.start_from``), each against the baseline's continuation.

    python benchmarks/paired_continuations.py T0 BASE/timeseries.csv CAND1/timeseries.csv [CAND2/...]

For every column (mass flow, the areas' wall and bulk velocities): the means over the sensor intervals at
t >= T0 [s], and per candidate the mean of (candidate − baseline) over the same intervals with the standard
error of that paired mean (:func:`sweeps.studies.continuations.paired`). JSON on standard output.
"""

import json
import sys

from sweeps.studies.continuations import paired

if __name__ == "__main__":
    if len(sys.argv) < 4:
        sys.exit(__doc__)
    print(json.dumps(paired(float(sys.argv[1]), sys.argv[2], sys.argv[3:]), indent=1))
