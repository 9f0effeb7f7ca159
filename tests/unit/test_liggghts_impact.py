"""tdem against LIGGGHTS 3.8 on oblique impacts (Chung & Ooi 2011 test 4), same case, same step.

Both codes run the deck of ``benchmarks/liggghts_impact.py`` (Al oxide sphere, R = 2.5 mm, 3.9 m/s,
μ = 0.092, on a plane 1e6× stiffer; e = 0.98 and 0.5; dt = 2e-8 s ≈ t_c/375; velocity Verlet in
both) with ``model hertz tangential history`` in LIGGGHTS, tangential damping on. The normal laws
are the same. The tangential laws differ in one stated way (see ``tests/unit/impact_reference.py``):
LIGGGHTS keeps the slip displacement u and returns −S_t(δ) u with the current stiffness, its cap
acts on μ|F_n| and its lever is R − δ/2; tdem integrates force increments ΔF = −S_t Δu (as LAMMPS
``granular mindlin`` and EDEM) with μ max(F_n, 0) and lever R − δ. So:

* LIGGGHTS equals the reference run with its formulation at the same step (measured ≤ 1.4e-14;
  tolerance 1e-9, as for tdem in ``test_oblique_impact.py``): the deck is the case and LIGGGHTS runs
  the law we say it runs;
* e_n agrees between the codes (measured 6e-16; tolerance 1e-9): the normal law is the same;
* gross sliding (35°, 45°, 60°, e = 0.98): both reach the rigid-body values; e_t agrees to 2.1e-5
  and the spin to 1.2e-3, the two levers (δ/2R); tolerances 1e-4 and 2e-3. At e = 0.5 they do not
  (e_t 1-3 %, spin 10-11 %): LIGGGHTS keeps friction μ|F_n| while the damped F_n is tensile at the
  end of the contact, so it is not compared there;
* sticking (2°, 5°, 10°, 20°): the codes differ by what the two formulations give (e = 0.98, ω'R/v_t
  tdem / LIGGGHTS: 0.129 / 0.035, 0.275 / 0.125, 0.712 / 0.747, 0.973 / 0.944); the test prints
  both and checks that each code is its own law, so the difference is that stated choice alone.

Skipped, with the reason printed (``-rs``), where ``liggghts`` is not on the PATH; ``.ci/run``
installs it (Debian package ``liggghts``).
"""

import numpy as np
import pytest

from benchmarks import liggghts_impact as li
from tests.unit.impact_reference import oblique_impact
from tests.unit.test_oblique_impact import E_STAR, G_STAR, GAP, impacts

STICKING = (2.0, 5.0, 10.0, 20.0)
SLIDING = (35.0, 45.0, 60.0)
DT = 2e-8

pytestmark = pytest.mark.skipif(li.liggghts_executable() is None,
                                reason="liggghts (LIGGGHTS 3.8) is not on the PATH: apt-get install liggghts")


@pytest.fixture(scope="module")
def liggghts(tmp_path_factory):
    """LIGGGHTS results {restitution: dict of arrays over STICKING + SLIDING}."""
    out = {}
    for e in (0.98, 0.5):
        case = li.ImpactCase(angles_deg=STICKING + SLIDING, restitution=e, dt=DT, gap=GAP)
        assert abs(case.speed - 3.9) < 1e-12 and case.radius == 0.0025
        out[e] = li.run(case, tmp_path_factory.mktemp(f"impact_e{e}"))
    return out


def _law(angles, e, formulation):
    case = li.ImpactCase()
    return oblique_impact(angles, radius=case.radius, density=case.density, e_star=E_STAR, g_star=G_STAR,
                          restitution=e, mu=case.friction, speed=case.speed, step=DT, gap=GAP,
                          formulation=formulation)


@pytest.mark.parametrize("e", [0.98, 0.5])
def test_liggghts_runs_its_stated_law(liggghts, e):
    want = _law(STICKING + SLIDING, e, "liggghts")
    for k in ("e_t", "spin", "e_n"):
        np.testing.assert_allclose(liggghts[e][k], want[k], rtol=1e-9, err_msg=k)


@pytest.mark.parametrize("e", [0.98, 0.5])
def test_normal_restitution_agrees(liggghts, e):
    _, _, e_n = impacts(STICKING + SLIDING, e, DT)
    np.testing.assert_allclose(e_n, liggghts[e]["e_n"], rtol=1e-9)


def test_gross_sliding_agrees(liggghts):
    e_t, spin, _ = impacts(SLIDING, 0.98, DT)
    lig = liggghts[0.98]
    k = len(STICKING)
    np.testing.assert_allclose(e_t, lig["e_t"][k:], rtol=1e-4)
    np.testing.assert_allclose(spin, lig["spin"][k:], rtol=2e-3)


@pytest.mark.parametrize("e", [0.98, 0.5])
def test_sticking_difference_is_the_history_formulation(liggghts, e, capsys):
    e_t, spin, _ = impacts(STICKING, e, DT)
    lig = {k: v[: len(STICKING)] for k, v in liggghts[e].items()}
    ours = _law(STICKING, e, "tdem")
    np.testing.assert_allclose(e_t, ours["e_t"], rtol=1e-9)
    np.testing.assert_allclose(spin, ours["spin"], rtol=1e-9)
    with capsys.disabled():
        print(f"\noblique impact, e = {e}: theta, e_t tdem / LIGGGHTS, spin w'R/v_t tdem / LIGGGHTS")
        for k, t in enumerate(STICKING):
            print(f"  {t:4.0f}  {e_t[k]:.5f} / {lig['e_t'][k]:.5f}   {spin[k]:.5f} / {lig['spin'][k]:.5f}")
