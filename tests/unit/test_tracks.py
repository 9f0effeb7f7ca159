"""The track operator against motions with a known transit time (sweeps.studies.tracks)."""

import numpy as np
import pytest

from sweeps.sensors import TRACK_DTYPE, TrackRecorder, read_tracks
from sweeps.studies.tracks import TapeGap, direct_transits, displacement_pool, glass_layer, stitched_transits, summarise

H = 0.43
R = 2e-3
DT = 0.05
#: positions are stored in float32 (3e-8 m at 0.43 m): the transit times agree to this relative error
REL = 1e-4


def recording(v_of_x, xs, z0s, duration, y=R):
    """Particles at x (fixed) moving down at v_of_x(x) from z0, sampled every DT."""
    times = np.arange(0.0, duration + 1e-9, DT)
    rows = []
    uid = 0
    for x in xs:
        for z0 in z0s:
            z = z0 - v_of_x(x) * times
            rec = np.empty(len(times), TRACK_DTYPE)
            rec["t_s"], rec["uid"], rec["x"], rec["y"], rec["z"], rec["r"] = times, uid, x, y, z, R
            rows.append(rec)
            uid += 1
    return np.concatenate(rows)


def test_uniform_velocity_gives_the_exact_transit_time_direct_and_stitched():
    v = 5e-3
    gap = TapeGap("a", L1=0.252, L2=0.352, x0=0.075, x1=0.125)
    expected = (gap.L2 - gap.L1) / v  # 20 s
    # starts between samples so that both crossings are interpolated
    rec = recording(lambda x: v, xs=np.linspace(0.08, 0.12, 5), z0s=[0.1801, 0.1837, 0.1890], duration=30.0)
    t = direct_transits(glass_layer(rec), gap, H)
    assert len(t) == 15
    np.testing.assert_allclose(t, expected, rtol=REL)
    for lag in (1, 7):
        pool = displacement_pool(glass_layer(rec), lag=lag)
        ts = stitched_transits(pool, gap, H, n_tracks=50, seed=3)
        np.testing.assert_allclose(ts, expected, rtol=REL)
    s = summarise(ts, gap)
    assert s["reached"] == 50 and s["v_mean_mm_s"] == pytest.approx(5.0, rel=REL)
    assert s["v_sd_mm_s"] < 1e-3


def test_stitched_tracks_keep_the_local_velocity_of_their_gap():
    # two columns: slow at x < 0.1, fast at x > 0.1; a track started in the slow gap stays slow
    def v(x):
        return 2e-3 if x < 0.1 else 8e-3

    rec = recording(v, xs=np.arange(0.002, 0.2, 0.004), z0s=np.arange(0.14, 0.26, 0.004), duration=2.0)
    pool = displacement_pool(glass_layer(rec), lag=2)
    slow = TapeGap("slow", L1=0.20, L2=0.27, x0=0.02, x1=0.08)
    fast = TapeGap("fast", L1=0.20, L2=0.27, x0=0.12, x1=0.18)
    np.testing.assert_allclose(stitched_transits(pool, slow, H, n_tracks=30), 0.07 / 2e-3, rtol=REL)
    np.testing.assert_allclose(stitched_transits(pool, fast, H, n_tracks=30), 0.07 / 8e-3, rtol=REL)
    # 2 s of recording at 2-8 mm/s: no particle went the 70 mm, so there is no direct track
    assert len(direct_transits(glass_layer(rec), slow, H)) == 0


def test_a_particle_off_the_glass_or_outside_the_gap_is_not_a_track():
    gap = TapeGap("a", L1=0.252, L2=0.352, x0=0.075, x1=0.125)
    behind = recording(lambda x: 5e-3, xs=[0.1], z0s=[0.181], duration=25.0, y=3 * R)  # second layer
    outside = recording(lambda x: 5e-3, xs=[0.15], z0s=[0.181], duration=25.0)
    assert len(glass_layer(behind)) == 0
    assert len(direct_transits(glass_layer(outside), gap, H)) == 0


def test_bad_tape_positions_are_refused():
    with pytest.raises(ValueError, match="L2 must be below L1"):
        TapeGap("a", L1=0.3, L2=0.2, x0=0.0, x1=0.1)
    with pytest.raises(ValueError, match="lag"):
        displacement_pool(recording(lambda x: 1e-3, [0.1], [0.2], 1.0), lag=0)


def test_recorder_appends_and_truncates(tmp_path):
    path = tmp_path / "tracks.bin"
    tr = TrackRecorder(path, band=3 * R)
    pos = np.array([[0.1, R, 0.2], [0.1, 5 * R, 0.2], [0.05, 1.2 * R, 0.3]])
    rad = np.full(3, R)
    assert tr.record(0.1, np.array([7, 8, 9]), pos, rad) == 2
    tr.record(0.2, np.array([7, 8, 9]), pos, rad)
    rec = read_tracks(path)
    assert list(rec["uid"]) == [7, 9, 7, 9] and list(rec["t_s"]) == [0.1, 0.1, 0.2, 0.2]
    tr.truncate(0.15)
    assert list(read_tracks(path)["t_s"]) == [0.1, 0.1]
