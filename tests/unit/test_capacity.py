"""Run capacities come in a few sizes, so that neighbouring runs share one engine shape."""

import numpy as np

from sweeps.config import load_config
from sweeps.filling import capacity_of, round_capacity


def test_rounded_capacity_holds_the_estimate_with_at_most_a_64th_spare():
    n = np.arange(1, 200_001)
    r = np.array([round_capacity(int(k)) for k in n])
    assert np.all(r >= n) and np.all(r <= n + np.maximum(1, n // 64))
    assert np.all(np.diff(r) >= 0)  # more particles never get fewer slots
    assert len(np.unique(r[1000:])) < len(n[1000:]) / 60  # a few sizes, not one per count
    assert all(round_capacity(round_capacity(int(k))) == round_capacity(int(k)) for k in n[::997])


def test_outlet_widths_a_millimetre_apart_share_a_capacity():
    # the mini rig's estimate moves by a few particles per millimetre of slot (2999 ... 3018 over 11-14 mm)
    caps = {capacity_of(load_config(overrides={"run": {"geometry": "mini", "seed": 1, "outlet_width_mm": w}}))
            for w in (11.0, 12.0)}
    assert len(caps) == 1
