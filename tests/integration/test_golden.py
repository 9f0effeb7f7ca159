"""Seeded golden run: particles poured onto a plane and a tube; compared with a stored result.

Regenerate (only after an intended physics change) with
``python -m tests.integration.test_golden`` and say why in the commit.
"""

import json
from pathlib import Path

import numpy as np

from taichi_dem import Cylinder, Interaction, Material, Plane, Simulation
from taichi_dem.runtime import reset

GOLDEN = Path(__file__).resolve().parent.parent / "golden" / "pour_f64.json"
ATOL_M = 1e-6  # 1 µm on positions after 4000 steps (room for other CPUs' rounding)


def pour(seed=7):
    rng = np.random.default_rng(seed)
    bead = Material("bead", 3628.0, 1e7, 0.28)
    steel = Material("steel", 7800.0, 2e7, 0.3)
    sim = Simulation([bead, steel], [Interaction("bead", "bead", 0.5, 0.27, 0.01),
                                     Interaction("bead", "steel", 0.5, 0.27, 0.01)],
                     walls=[Plane((0, 0, 0), (0, 0, 1), "steel"),
                            Cylinder((0.0, 0.0, 0.012), (0, 1, 0), 0.006, 0.04, "steel", name="tube")],
                     capacity=40, precision="f64")
    pos = np.column_stack([rng.uniform(-0.01, 0.01, 40), rng.uniform(-0.006, 0.006, 40),
                           0.024 + 0.0045 * np.arange(40)])
    sim.add_particles(pos, rng.uniform(0.0018, 0.0022, 40), "bead")
    sim.run(steps=4000)
    return sim


def test_seeded_pour_matches_golden_and_repeats_exactly():
    a = pour().state()["position"]
    reset()
    b = pour().state()["position"]
    assert np.array_equal(a, b)  # same seed, same machine: bit-identical
    ref = np.array(json.loads(GOLDEN.read_text())["position"])
    assert np.allclose(a, ref, atol=ATOL_M, rtol=0)


if __name__ == "__main__":
    GOLDEN.write_text(json.dumps({"steps": 4000, "position": pour().state()["position"].tolist()}))
    print(f"wrote {GOLDEN}")
