"""The rolling experiment's sampling (:func:`sweeps.studies.experiments._roll`): several samples per
``Simulation.run`` call, from its callback, give the samples of one call per sample bit for bit, and stop
where that would (at the target, at the time cap, or when the sphere does not roll)."""

import pytest

from sweeps.studies.experiments import ROLL_SAMPLE_S, ROLL_SAMPLES_PER_RUN, _roll
from tests.unit.test_rolling import R, make


def one_call_per_sample(sim, target, t_cap):
    """The sampling as one ``run(duration=...)`` call per sample, with the same stopping rules."""
    ts, xs = [0.0], [0.0]
    while xs[-1] < target and ts[-1] < t_cap:
        sim.run(duration=ROLL_SAMPLE_S)
        ts.append(sim.time)
        xs.append(float(sim.particles.pos[0][0]))
        if ts[-1] > 0.5 and xs[-1] - xs[len(xs) // 2] < 1e-6:
            break
    return ts, xs


def sphere(model, mu_r, theta_deg):
    sim, z0 = make(model, mu_r, theta_deg)
    sim.add_particles([[0, 0, z0]], R, "bead")
    return sim


@pytest.mark.parametrize("model, mu_r, theta_deg, target, t_cap, samples", [
    ("constant_torque", 0.0, 5.0, 0.004, 10.0, (52, 62)),  # x reaches the target (a = 5/7 g sin θ: 57)
    ("epsd", 0.3, 10.0, 1.0, 10.0, (251, 252)),  # held (tan θ < μr): not rolling after 0.5 s
    ("constant_torque", 0.0, 5.0, 1.0, 0.05, (25, 27)),  # the time cap
])
def test_samples_are_those_of_one_call_per_sample(model, mu_r, theta_deg, target, t_cap, samples):
    got = _roll(sphere(model, mu_r, theta_deg), target, t_cap)
    want = one_call_per_sample(sphere(model, mu_r, theta_deg), target, t_cap)
    assert got == want
    # the stop falls inside a call, not at its end, so that dropping the samples past it is exercised
    assert samples[0] <= len(got[0]) - 1 <= samples[1] and (len(got[0]) - 1) % ROLL_SAMPLES_PER_RUN
