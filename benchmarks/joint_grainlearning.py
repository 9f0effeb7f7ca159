"""GrainLearning beside the joint calibration's posterior, on the same emulators.

    python benchmarks/joint_grainlearning.py benchmarks/results/seed_joint/joint.json
        [--samples 256] [--iterations 6] [--json benchmarks/results/seed_joint/grainlearning.json]

GrainLearning (Cheng et al. 2024, iterative Bayesian filter: sequential Monte Carlo with a Gaussian-mixture
resampler; ``pip install grainlearning``, 2.0.5, which pins numpy < 2: install it with ``--no-deps`` beside
this project's numpy) is run with the campaign's emulators as its model: each of its samples is scored on the
seven rows' predicted means (the emulators of ``sweeps.studies.joint_fit``, refitted from the campaign's
data in the JSON). Its covariance is its own, σ_GL × diag(obs²) × the normalised inverse weights; the weights
are set so that each row's variance is proportional to this project's s_r² = σ_meas² + σ_ref² at the
roll-test set, and GrainLearning chooses σ_GL for its effective-sample-size target (0.3). Printed and written:
its estimated means and coefficients of variation at each iteration and its most probable sample, beside the
posterior means and 90 % intervals of ``joint_fit`` (all seven rows).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from sweeps.studies import joint, joint_fit


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("result", type=Path)
    ap.add_argument("--samples", type=int, default=256)
    ap.add_argument("--iterations", type=int, default=6)
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args(argv)

    from grainlearning import BayesianCalibration
    from grainlearning.dynamic_systems import DynamicSystem

    res = json.loads(a.result.read_text())
    emus = joint_fit.emulators(res["data"])
    ref = {k: tuple(v) for k, v in res["reference"].items()}
    meas = {k: tuple(v) for k, v in res["measured"].items()}
    rows = list(joint_fit.ROWS)
    names = list(joint.PRIORS)
    lo = [joint.PRIORS[k][0] for k in names]
    hi = [joint.PRIORS[k][1] for k in names]
    at_base = joint_fit.predict(emus, ref, joint_fit.scaled([joint.BASELINE]))[1]
    s2 = np.array([float(at_base[r][0]) + meas[r][1] ** 2 for r in rows])
    obs = np.array([meas[r][0] for r in rows])

    def run_sim(calib):
        th = 2 * (np.asarray(calib.system.param_data) - lo) / (np.array(hi) - lo) - 1
        mean, _ = joint_fit.predict(emus, ref, th)
        calib.system.set_sim_data(np.stack([mean[r] for r in rows], axis=1)[:, :, None])

    calib = BayesianCalibration.from_dict({
        "num_iter": a.iterations, "callback": run_sim,
        "system": {"system_type": DynamicSystem, "model_name": "seed_joint", "param_names": names,
                   "param_min": lo, "param_max": hi, "num_samples": a.samples, "obs_names": rows,
                   "obs_data": obs[:, None].tolist(), "ctrl_data": [0.0],
                   "inv_obs_weight": (s2 / obs**2).tolist(), "sim_name": "seed_joint"},
        "inference": {"Bayes_filter": {"ess_target": 0.3}, "sampling": {"max_num_components": 2, "seed": 0}},
        "save_fig": -1})
    np.random.seed(0)
    calib.run()
    est = [dict(zip(names, calib.system.estimated_params[-1].tolist(), strict=True))]
    cv = dict(zip(names, calib.system.estimated_params_cv[-1].tolist(), strict=True))
    best = dict(zip(names, calib.get_most_prob_params().tolist(), strict=True))
    ours = res["all_rows"]["params"]
    out = {"grainlearning": {"estimated_mean": est[0], "estimated_cv": cv, "most_probable": best,
                             "sigma_max": float(np.ravel(calib.system.sigma_max)[0]), "samples": a.samples,
                             "iterations": calib.num_iter},
           "joint_fit": {k: {q: ours[k][q] for q in ("mean", "q05", "q95", "best")} for k in names}}
    for k in names:
        print(f"{k}: GrainLearning mean {est[0][k]:.4f} (cv {cv[k]:.2f}), most probable {best[k]:.4f}; "
              f"joint_fit mean {ours[k]['mean']:.4f} [{ours[k]['q05']:.4f}, {ours[k]['q95']:.4f}], "
              f"best {ours[k]['best']:.4f}")
    if a.json:
        a.json.parent.mkdir(parents=True, exist_ok=True)
        a.json.write_text(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
