"""`--arch` reaches every run a command makes: each command's run function is replaced by one that records
the backend it was given (no simulation runs here, so "cuda" needs no GPU)."""

import math

import pytest
from typer.testing import CliRunner

import taichi_dem
from sweeps.cli import app
from sweeps.studies import experiments as X

runner = CliRunner()


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args])


def fake_summary(cfg):
    return {"status": "ok", "message": "", "seed": cfg.run.seed,
            "geometry": {"name": cfg.run.geometry, "outlet_width_mm": cfg.run.outlet_width_mm or 12.0, "tubes": 2},
            "steady": {"mass_flow_gps": {"mean": 50.0, "stderr": 1.0}}, "end": {"packing_fraction": 0.6},
            "timings_s": {"total": 0.0}, "outputs": {"gif": None}}


@pytest.fixture
def runs(monkeypatch):
    """Every exchanger run's config, recorded instead of run."""
    import sweeps.run

    seen = []

    def fake(cfg, out_dir, progress=False, resume=False):
        seen.append(cfg)
        return fake_summary(cfg)

    monkeypatch.setattr(sweeps.run, "run_exchanger", fake)
    return seen


@pytest.mark.parametrize("args", [
    ["demo"], ["run", "-g", "mini"], ["sweep", "outlet", "--widths", "9,12,16", "-g", "mini", "--no-store"],
    ["sweep", "tubes", "--arrangement", "mini,mini_no_tubes", "--no-store"],
])
def test_run_and_sweep_commands_pass_arch(runs, tmp_path, args):
    res = invoke(*args, "--arch", "cuda", "--quiet", "--out", tmp_path / "o")
    assert res.exit_code == 0, res.output
    assert runs and all(c.run.arch == "cuda" for c in runs)


@pytest.fixture
def experiment_archs(monkeypatch):
    """Every virtual experiment's arch, recorded; the rolling time follows the V-groove theory."""
    seen = []

    def rolling(model, setup, size="full", seed=0, arch="cpu"):
        seen.append(arch)
        mu = model.get("particle_steel", {}).get("rolling_friction", 0.001)
        a = X.v_groove_acceleration(math.radians(setup.get("angle_deg", 2.7)), mu)
        t = math.sqrt(2 * setup.get("bar_length_mm", 1319.0) * 1e-3 / a) if a > 0 else math.inf
        return {r["name"]: t for r in setup.get("observables", [])} or {"rolling_time": t}

    def other(model, setup, size="full", seed=0, arch="cpu"):
        seen.append(arch)
        return {r["name"]: 1.0 for r in setup.get("observables", [])}

    for name in X.EXPERIMENTS:
        monkeypatch.setitem(X.EXPERIMENTS, name, rolling if name == "rolling" else other)
    return seen


@pytest.mark.parametrize("args", [
    ["validate", "seed_experiment", "--observables", "rolling_time", "--no-store"],
    ["calibrate", "seed_experiment", "--params", "all.rolling_friction", "--observables", "rolling_time",
     "--budget", "3", "--no-store"],
    ["experiment", "rolling"],
])
def test_study_commands_pass_arch_to_every_experiment(experiment_archs, tmp_path, args):
    res = invoke(*args, "--size", "small", "--arch", "cuda", "--out", tmp_path / "o")
    assert res.exit_code == 0, res.output
    assert experiment_archs and set(experiment_archs) == {"cuda"}


@pytest.mark.parametrize("target, args", [
    ("sweeps.studies.diagnose.diagnose", ["diagnose", "seed_experiment", "--no-store"]),
    ("sweeps.studies.selftest.self_test", ["diagnose", "--self-test", "--no-store"]),
])
def test_diagnose_passes_arch_to_its_experiments(experiment_archs, monkeypatch, tmp_path, target, args):
    got = {}

    def fake(*a, experiments=None, **kw):
        got["experiments"] = experiments
        experiments["rolling"]({}, {"observables": []})  # a run the diagnosis would make
        raise ValueError("stopped by the test")

    mod, name = target.rsplit(".", 1)
    monkeypatch.setattr(__import__(mod, fromlist=[name]), name, fake)
    res = invoke(*args, "--size", "small", "--arch", "cuda", "--out", tmp_path / "o")
    assert res.exit_code == 2 and "stopped by the test" in res.output
    assert set(got["experiments"]) == set(X.EXPERIMENTS) and experiment_archs == ["cuda"]


class _Stop(Exception):
    pass


@pytest.mark.parametrize("name", sorted(X.EXPERIMENTS))
def test_experiments_build_their_simulation_on_the_arch(monkeypatch, name):
    def fake_simulation(*a, arch="cpu", **kw):
        raise _Stop(arch)

    monkeypatch.setattr(taichi_dem, "Simulation", fake_simulation)
    with pytest.raises(_Stop) as e:
        X.EXPERIMENTS[name]({}, {}, size="small", arch="cuda")
    assert e.value.args == ("cuda",)


def test_unknown_arch_is_refused_before_any_run(experiment_archs, tmp_path):
    res = invoke("validate", "seed_experiment", "--arch", "tpu", "--no-store", "--out", tmp_path / "o")
    assert res.exit_code == 2 and "--arch" in res.output and not experiment_archs


def test_bench_passes_arch(monkeypatch):
    from sweeps import bench

    seen = []

    def fake(case, steps, arch="cpu", **kw):
        seen.append(arch)
        return {"case": case, "particles": 10, "steps": steps, "ms_per_step": 1.0, "particle_steps_per_s": 1e4,
                "contacts_per_step": 5, "bytes_per_particle": 300, "compile_warmup_s": 0.1, "threads": 1,
                "real_time_factor": 10.0,
                "kernel_ms": {"step": 1.0}}

    monkeypatch.setattr(bench, "bench_exchanger", fake)
    monkeypatch.setattr(bench, "bench_scaling", lambda sizes, steps, arch="cpu", **kw: [fake(f"sc{n}", steps, arch)
                                                                                       for n in sizes])
    res = invoke("bench", "--case", "all", "--arch", "cuda", "--sizes", "100")
    assert res.exit_code == 0, res.output
    assert seen == ["cuda"] * 3
