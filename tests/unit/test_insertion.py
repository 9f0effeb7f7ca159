"""Random sequential addition (:func:`sweeps.insertion.free_spots`) against a brute-force pairwise loop."""

import numpy as np
import pytest

from sweeps.insertion import free_spots


def brute_force(existing, cand, diameter, n):
    """Each candidate in turn, tested against every existing and taken centre, pair by pair."""
    d2 = diameter**2
    taken = []
    for p in cand:
        others = list(existing) + taken
        if all((p[0] - q[0]) ** 2 + (p[1] - q[1]) ** 2 + (p[2] - q[2]) ** 2 >= d2 for q in others):
            taken.append(p)
            if len(taken) >= n:
                break
    return np.array(taken).reshape(-1, 3)


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("n", [5, 10**9])
def test_same_points_in_the_same_order_as_brute_force(seed, n):
    rng = np.random.default_rng(seed)
    existing = rng.uniform(0, 0.02, (150, 3)).astype(np.float32)  # float32 centres, as a Taichi f32 state
    cand = rng.uniform(0, 0.02, (600, 3))
    cand = cand[np.argsort(cand[:, 2])]
    got = free_spots(existing, cand, 0.002, n)
    want = brute_force(existing.astype(float), cand, 0.002, n)
    assert len(want) > 3
    np.testing.assert_array_equal(got, want)


def test_points_keep_one_diameter_and_a_point_on_a_taken_one_is_refused():
    rng = np.random.default_rng(7)
    got = free_spots(np.zeros((0, 3)), rng.uniform(0, 0.02, (5000, 3)), 0.002, 10**9)
    d = np.linalg.norm(got[:, None] - got[None], axis=2)[np.triu_indices(len(got), 1)]
    assert d.min() >= 0.002
    assert len(free_spots(got, got[:1] + 1e-4, 0.002, 1)) == 0
    assert len(free_spots(got, got[:3], 0.002, 0)) == 0


def test_exactly_one_diameter_apart_is_free_and_a_hair_closer_is_not():
    # 0.25 and 0.5 are exact in binary: the distance is exactly the diameter
    existing = np.array([[0.0, 0.0, 0.0]])
    got = free_spots(existing, [[0.25, 0.0, 0.0], [0.0, np.nextafter(0.25, 0.0), 0.0], [0.5, 0.0, 0.0]], 0.25, 10)
    np.testing.assert_array_equal(got, [[0.25, 0.0, 0.0], [0.5, 0.0, 0.0]])
