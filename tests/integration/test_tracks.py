"""Particle tracks keep their ids through sorts and a resume.

In a file of its own, after the long files: the test is ``exclusive`` (with ``auto`` on every core it runs
the spin-barrier mode), and an exclusive test waits for the other worker's current test, which early in the
suite is the blind design's setup (minutes).
"""

import numpy as np
import pytest

from sweeps.config import load_config
from sweeps.run import ExchangerRun, run_exchanger


@pytest.mark.exclusive  # every core (see CHANGELOG, Known: a serial run resumed at a sort)
def test_tracks_keep_ids_through_sorts_and_resume(tmp_path):
    from sweeps.sensors import read_tracks
    from taichi_dem import runtime

    def cfg(discharge_s):
        run = {"geometry": "mini", "settle_s": 0.15, "discharge_s": discharge_s, "sort_interval_s": 0.05}
        return load_config(overrides={"run": run, "output": {"frame_interval_s": 0.0, "track_interval_s": 0.02,
                                                             "checkpoint_interval_s": 0.1}})

    run_exchanger(cfg(0.2), tmp_path / "straight")
    rec = read_tracks(tmp_path / "straight" / "tracks.bin")
    times = np.unique(rec["t_s"])
    assert len(times) == 10 and (tmp_path / "straight" / "fill.npz").exists()
    assert np.all(rec["y"] < 3 * 2e-3)
    # ids are unique within a sample and follow their particles through the 4 sorts of the discharge:
    # ids scrambled by a renumbering would jump by centimetres; the bed above the wedge moves by a
    # fraction of a millimetre per 0.02 s (median), nothing by more than two diameters
    for t0, t1 in zip(times, times[1:], strict=False):
        a, b = rec[rec["t_s"] == t0], rec[rec["t_s"] == t1]
        assert len(np.unique(a["uid"])) == len(a)
        common, ia, ib = np.intersect1d(a["uid"], b["uid"], return_indices=True)
        assert len(common) > 0.8 * len(a)
        bed = (a["z"][ia] > 0.05) & (b["z"][ib] > 0.05)
        step = np.hypot(a["x"][ia] - b["x"][ib], a["z"][ia] - b["z"][ib])[bed]
        assert bed.sum() > 0.5 * len(common) and np.median(step) < 1e-3 and step.max() < 8e-3
    runtime.reset()
    run_exchanger(cfg(0.1), tmp_path / "split")
    runtime.reset()
    ExchangerRun(cfg(0.2), tmp_path / "split").execute(resume=True)
    again = read_tracks(tmp_path / "split" / "tracks.bin")
    np.testing.assert_array_equal(again, rec)
