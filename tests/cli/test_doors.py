"""CLI doors that must not mislead: the self-test's own command and the options it refuses, the rig a
measurement set is run on, `view --resume`'s checks and a bad `--store`. Heavy runs are replaced by fakes:
these tests are about what the commands accept, refuse and record."""

from pathlib import Path

import pytest
from typer.testing import CliRunner

from sweeps.cli import app

runner = CliRunner()


def invoke(*args, **kw):
    return runner.invoke(app, [str(a) for a in args], **kw)


def _lines(res) -> list[str]:
    return [ln for ln in res.output.splitlines() if ln.strip()]


# ------------------------------------------------------------------------------------------ the self-test
@pytest.fixture
def fake_selftest(monkeypatch):
    """Replace the self-test by a fake that records its arguments and returns an empty result."""
    from sweeps.studies import selftest

    calls = []

    def fake(layout, model, **kw):
        calls.append({"layout": layout["set"]["name"], "model": model, **kw})
        return {"matrix": {}, "cases": [], "coverage": {"covered": 0, "of": 0}, "elapsed_s": 0.0}

    monkeypatch.setattr(selftest, "self_test", fake)
    return calls


@pytest.mark.parametrize("args", [["selftest"], ["diagnose", "--self-test"]])
def test_selftest_runs_small_by_default(fake_selftest, tmp_path, args):
    res = invoke(*args, "--no-store", "--out", tmp_path / "o")
    assert res.exit_code == 0, res.output
    assert [c["size"] for c in fake_selftest] == ["small"]
    assert (tmp_path / "o" / "selftest.json").exists()


@pytest.mark.parametrize("args", [["selftest"], ["diagnose", "--self-test"]])
def test_selftest_passes_the_options_it_uses(fake_selftest, tmp_path, args):
    res = invoke(*args, "--size", "full", "--seed", "3", "--replicates", "3", "--design-points", "7",
                 "--margin", "2.5", "--no-pairs", "--controls", "1", "--reference-design-points", "30",
                 "--strength", "4", "--strength", "8", "--candidates", "cohesion,outlet_width", "--no-store",
                 "--out", tmp_path / "o")
    assert res.exit_code == 0, res.output
    (c,) = fake_selftest
    assert (c["size"], c["seed"], c["replicates"], c["design_points"], c["margin"], c["pairs"]) == \
        ("full", 3, 3, 7, 2.5, False)
    assert (c["controls"], c["reference_design_points"], c["strengths"]) == (1, 30, (4.0, 8.0))
    assert c["candidates"] == ["cohesion", "outlet_width"]


UNUSED_BY_SELFTEST = [("--model", "m.toml"), ("--observables", "mass_flow"), ("--data-realisations", "0"),
                      ("--jobs", "2"), ("--scheduler", "tcp://127.0.0.1:9")]


@pytest.mark.parametrize("option, value", UNUSED_BY_SELFTEST)
def test_diagnose_self_test_refuses_options_it_does_not_use(fake_selftest, tmp_path, option, value):
    res = invoke("diagnose", "--self-test", option, value, "--no-store", "--out", tmp_path / "o")
    assert res.exit_code == 2
    lines = _lines(res)
    assert len(lines) == 1 and lines[0].startswith(f"error: {option}:") and "not used by the self-test" in lines[0]
    assert not fake_selftest


def test_diagnose_self_test_refuses_a_measurement_set(fake_selftest):
    res = invoke("diagnose", "seed_experiment", "--self-test", "--no-store")
    assert res.exit_code == 2 and "measurement set" in res.output and not fake_selftest


@pytest.mark.parametrize("option, value", UNUSED_BY_SELFTEST)
def test_selftest_command_has_no_such_option(fake_selftest, option, value):
    res = invoke("selftest", option, value, "--no-store")
    assert res.exit_code == 2 and f"No such option: {option}" in res.output and not fake_selftest


@pytest.mark.parametrize("option, value", [("--controls", "3"), ("--reference-design-points", "30"),
                                           ("--strength", "4")])
def test_data_diagnosis_refuses_the_self_tests_options(monkeypatch, option, value):
    from sweeps.studies import diagnose

    monkeypatch.setattr(diagnose, "diagnose", lambda *a, **kw: pytest.fail("a diagnosis started"))
    res = invoke("diagnose", "seed_experiment", option, value, "--no-store")
    assert res.exit_code == 2
    lines = _lines(res)
    assert len(lines) == 1 and lines[0].startswith(f"error: {option}:") and "self-test" in lines[0]


# ------------------------------------------------------------------------------- the rig a set is run on
@pytest.fixture
def fake_experiments(monkeypatch):
    """Every virtual experiment replaced by a fast fake (a flow and a rolling time that depend on the rolling
    friction, with a little fill-seed scatter); records the sizes it was run at."""
    import math

    import numpy as np

    from sweeps.studies import experiments as X

    sizes = []

    def fake(name):
        def run(model, setup, size="full", seed=0, arch="cpu"):
            sizes.append((name, size))
            mu = model.get("particle_steel", {}).get("rolling_friction", 0.001)
            noise = math.exp(0.03 * np.random.default_rng(seed).normal())
            out = {}
            for r in setup.get("observables", []):
                v = {"rolling": 10.0 * (1 + 50 * mu), "discharge": 0.14 * (1 - 20 * mu) * noise}.get(name, noise)
                out[r["name"]] = v
                if name == "discharge":
                    out[r["name"] + ".err"] = 0.01 * v
            return out
        return run

    for name in X.EXPERIMENTS:
        monkeypatch.setitem(X.EXPERIMENTS, name, fake(name))
    return sizes


NOTE = "note: --size small runs the discharges of seed_experiment on the mini rig, not on its apparatus 'seed'"


def test_validate_small_says_it_runs_the_mini_rig_and_records_it(fake_experiments, tmp_path):
    import json

    res = invoke("validate", "seed_experiment", "--size", "small", "--no-store", "--out", tmp_path / "o")
    assert res.exit_code == 0, res.output
    assert [ln for ln in _lines(res) if ln.startswith("note:")] == [ln for ln in _lines(res) if "mini" in ln]
    (note,) = [ln for ln in _lines(res) if ln.startswith("note:")]
    assert note.startswith(NOTE)
    r = json.loads((tmp_path / "o" / "validation.json").read_text())
    assert r["apparatus"] == {"set": "seed", "run": "mini", "substituted": True}
    assert note in (tmp_path / "o" / "validation.md").read_text()


def test_validate_defaults_to_the_sets_own_apparatus(fake_experiments, tmp_path):
    import json

    res = invoke("validate", "seed_experiment", "--no-store", "--out", tmp_path / "o")
    assert res.exit_code == 0, res.output
    assert "note:" not in res.output and {s for _, s in fake_experiments} == {"full"}
    r = json.loads((tmp_path / "o" / "validation.json").read_text())
    assert r["apparatus"] == {"set": "seed", "run": "seed", "substituted": False}


def test_small_without_discharges_or_on_the_mini_rig_keeps_the_apparatus(fake_experiments, tmp_path):
    from sweeps.studies import blindset
    from sweeps.studies.validate import apparatus_used

    res = invoke("validate", "seed_experiment", "--observables", "rolling_time", "--size", "small", "--no-store",
                 "--out", tmp_path / "o")
    assert res.exit_code == 0, res.output
    assert "note:" not in res.output  # the rolling bar does not use the apparatus
    assert apparatus_used(blindset.layout(), "small") == {"set": "mini", "run": "mini", "substituted": False}
    assert apparatus_used("seed_experiment", "small")["substituted"]


@pytest.mark.parametrize("size", ["small", None])
def test_diagnose_says_which_rig_it_runs_and_records_it(fake_experiments, tmp_path, size):
    import json

    res = invoke("diagnose", "seed_experiment", *(["--size", size] if size else []), "--observables",
                 "mass_flow,rolling_time", "--candidates", "rolling_resistance", "--no-pairs", "--replicates", "3",
                 "--design-points", "6", "--no-store", "--out", tmp_path / "o")
    assert res.exit_code == 0, res.output
    r = json.loads((tmp_path / "o" / "diagnosis.json").read_text())
    notes = [ln for ln in _lines(res) if ln.startswith("note:")]
    if size == "small":
        assert len(notes) == 1 and notes[0].startswith(NOTE)
        assert r["apparatus"] == {"set": "seed", "run": "mini", "substituted": True}
        assert notes[0] in (tmp_path / "o" / "diagnosis.md").read_text()
    else:  # the default: the set's own apparatus, at full size
        assert not notes and {s for _, s in fake_experiments} == {"full"}
        assert r["apparatus"] == {"set": "seed", "run": "seed", "substituted": False}


def test_calibrate_small_says_it_runs_the_mini_rig_and_records_it(fake_experiments, tmp_path):
    import json

    res = invoke("calibrate", "seed_experiment", "--params", "all.rolling_friction", "--budget", "3", "--size",
                 "small", "--no-store", "--out", tmp_path / "o")
    assert res.exit_code == 0, res.output
    assert [ln for ln in _lines(res) if ln.startswith("note:")][0].startswith(NOTE)
    r = json.loads((tmp_path / "o" / "calibration.json").read_text())
    assert r["apparatus"] == {"set": "seed", "run": "mini", "substituted": True}


# ------------------------------------------------------------------------------------------ view --resume
# saved_run: tests/cli/conftest.py
CONFLICTS = [(["--seed", "5"], "--seed"), (["-g", "mini_no_tubes"], "--geometry"), (["--arch", "cuda"], "--arch"),
             (["--settle", "0.3"], "--settle"), (["--outlet-width", "9"], "--outlet-width"),
             (["--out", "elsewhere"], "--out")]


@pytest.mark.parametrize("command", ["run", "view"])
@pytest.mark.parametrize("args, option", CONFLICTS)
def test_view_resume_refuses_what_run_resume_refuses(saved_run, command, args, option):
    res = invoke(command, "--resume", saved_run, *args, env={"DISPLAY": None})
    assert res.exit_code == 2, res.output
    lines = _lines(res)
    assert len(lines) == 1 and option in lines[0] and "conflicts" in lines[0]


def test_view_resume_refuses_a_conflicting_config_and_a_folder_without_one(saved_run, tmp_path):
    other = tmp_path / "other.toml"
    other.write_text('[run]\ngeometry = "mini"\nseed = 4\n\n[model]\nstiffness_scale = 1e-3\n')
    res = invoke("view", "--resume", saved_run, "-c", other, env={"DISPLAY": None})
    assert res.exit_code == 2 and "-c" in res.output and "model.stiffness_scale" in res.output
    res = invoke("view", "--resume", tmp_path / "nowhere", env={"DISPLAY": None})
    assert res.exit_code == 2 and "no config.toml" in res.output


def test_view_resume_with_agreeing_options_goes_on_to_the_window(saved_run):
    # past the checks, the next door is the display: without one it says so (exit 1), having accepted them
    res = invoke("view", "--resume", saved_run, "--seed", "4", "-g", "mini", "--duration", "2",
                 env={"DISPLAY": None})
    assert res.exit_code == 1 and "no display" in res.output and "conflicts" not in res.output


# ------------------------------------------------------------------------------------------ a bad --store
STORE_COMMANDS = [["validate", "seed_experiment"], ["calibrate", "seed_experiment", "--params", "all.rolling_friction"],
                  ["diagnose", "seed_experiment"], ["selftest"], ["diagnose", "--self-test"],
                  ["sweep", "outlet", "--widths", "12", "-g", "mini"], ["sweep", "tubes", "--arrangement", "mini"]]


@pytest.fixture
def no_runs(monkeypatch, fake_experiments, fake_selftest):
    """Fakes for every experiment, the self-test and the sweeps' runner: the list of what ran."""
    from sweeps import design

    ran = []
    monkeypatch.setattr(design, "run_cases", lambda *a, **kw: ran.append("sweep") or [])
    return lambda: ran + fake_experiments + fake_selftest


def _refused(res, *words):
    lines = _lines(res)
    assert res.exit_code == 2, res.output
    assert len(lines) == 1 and lines[0].startswith("error: ") and all(w in lines[0] for w in words), lines
    assert "Traceback" not in res.output


@pytest.mark.parametrize("args", STORE_COMMANDS, ids=lambda a: " ".join(a[:2]))
def test_store_on_a_file_is_a_one_line_error(no_runs, tmp_path, args):
    f = tmp_path / "results.txt"
    f.write_text("not a store")
    res = invoke(*args, "--store", f, "--out", tmp_path / "o")
    _refused(res, "--store", f"{f} is a file, not a folder")
    res = invoke(*args, "--store", f / "runs", "--out", tmp_path / "o")
    _refused(res, "--store", f"{f} is a file")
    assert not no_runs()


def test_store_in_an_unwritable_folder_is_a_one_line_error(no_runs, monkeypatch, tmp_path):
    import os

    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        if os.access(ro, os.W_OK):  # root passes the permission bits: answer for ro as they say
            real = os.access
            monkeypatch.setattr(os, "access", lambda p, mode, **kw: real(p, mode, **kw) and not (
                mode & os.W_OK and Path(p) == ro))
        res = invoke("validate", "seed_experiment", "--store", ro / "runs", "--out", tmp_path / "o")
        _refused(res, "--store", f"{ro / 'runs'} cannot be created: {ro} is not writable")
        res = invoke("sweep", "outlet", "--widths", "12", "-g", "mini", "--store", ro, "--out", tmp_path / "s")
        _refused(res, "--store", f"{ro} is not writable")
    finally:
        ro.chmod(0o755)
    assert not no_runs()


def test_default_store_that_cannot_be_made_is_named(no_runs, tmp_path):
    f = tmp_path / "cache"
    f.write_text("a file where the cache folder would be")
    res = invoke("validate", "seed_experiment", "--out", tmp_path / "o", env={"XDG_CACHE_HOME": str(f)})
    _refused(res, "the default run store", "--no-store")
    assert not no_runs()


def test_cache_on_a_file_is_a_one_line_error(no_runs, tmp_path):
    f = tmp_path / "cache.txt"
    f.write_text("not a folder")
    res = invoke("diagnose", "seed_experiment", "--cache", f, "--no-store", "--out", tmp_path / "o")
    _refused(res, f"cache folder {f}")
    assert not no_runs()


# ------------------------------------------------------------------------- which commands take which options
#: command -> which of --out, --arch, --seed it takes (bench writes with --json and times fixed seeds; plot
#: redraws into the folder it reads; geometry export's --out is the STL file; geometry info writes nothing)
WRITING_OPTIONS = {
    "demo": "out arch seed", "run": "out arch seed", "view": "out arch seed", "sweep outlet": "out arch seed",
    "sweep tubes": "out arch seed", "validate": "out arch seed", "calibrate": "out arch seed",
    "diagnose": "out arch seed", "selftest": "out arch seed", "experiment": "out arch seed", "bench": "arch",
    "plot": "", "geometry export": "out", "geometry info": "", "heat": "out arch seed"}


def test_which_commands_take_out_arch_and_seed():
    from typer.main import get_command

    def walk(c, path):
        for name, sub in getattr(c, "commands", {}).items():
            yield from walk(sub, [*path, name]) if hasattr(sub, "commands") else [(" ".join([*path, name]), sub)]

    got = {name: " ".join(o for o in ("out", "arch", "seed") if any(f"--{o}" in p.opts for p in c.params))
           for name, c in walk(get_command(app), [])}
    assert got == WRITING_OPTIONS


# ------------------------------------------------------------------------------- the measured null's options
def test_diagnose_passes_the_measured_null_and_the_robust_likelihood(monkeypatch, tmp_path):
    from sweeps.studies import diagnose

    seen = {}

    def stop(*a, **kw):
        seen.update(kw)
        raise ValueError("stopped after the call")

    monkeypatch.setattr(diagnose, "diagnose", stop)
    res = invoke("diagnose", "seed_experiment", "--chi2-bound", "16", "--margin-baseline", "1.82", "--nu", "4",
                 "--no-store", "--out", tmp_path / "o")
    assert res.exit_code == 2 and "stopped after the call" in res.output
    assert (seen["chi2_bound"], seen["margin_baseline"], seen["nu"]) == (16.0, 1.82, 4.0)
    seen.clear()
    invoke("diagnose", "seed_experiment", "--no-store", "--out", tmp_path / "p")
    assert seen["chi2_bound"] is None and seen["nu"] is None and "margin_baseline" not in seen  # the defaults


def test_diagnose_passes_the_method_options(monkeypatch, tmp_path):
    from sweeps.studies import diagnose

    seen = {}

    def stop(*a, **kw):
        seen.update(kw)
        raise ValueError("stopped after the call")

    monkeypatch.setattr(diagnose, "diagnose", stop)
    res = invoke("diagnose", "seed_experiment", "--surface", "gp", "--decision", "evidence", "--baseline-floor",
                 "0.48", "--discrepancy", "fill_packing_fraction=0.007,mass_flow=0.02", "--no-store", "--out",
                 tmp_path / "o")
    assert res.exit_code == 2 and "stopped after the call" in res.output
    assert (seen["surface"], seen["decision"], seen["baseline_floor"]) == ("gp", "evidence", 0.48)
    assert seen["discrepancy"] == {"fill_packing_fraction": 0.007, "mass_flow": 0.02}
    seen.clear()
    invoke("diagnose", "seed_experiment", "--no-store", "--out", tmp_path / "p")
    assert (seen["surface"], seen["decision"], seen["discrepancy"]) == ("quadratic", "margins", None)
    assert "baseline_floor" not in seen


@pytest.mark.parametrize("args, option", [
    (("--surface", "spline"), "--surface"), (("--decision", "vote"), "--decision"),
    (("--baseline-floor", "0.5"), "--baseline-floor"), (("--decision", "evidence", "--baseline-floor", "0"),
                                                         "--baseline-floor"),
    (("--discrepancy", "packing=0.01"), "--discrepancy"), (("--discrepancy", "mass_flow=2"), "--discrepancy"),
    (("--discrepancy", "mass_flow"), "--discrepancy")])
def test_diagnose_refuses_a_method_option_out_of_range(monkeypatch, args, option):
    from sweeps.studies import diagnose

    monkeypatch.setattr(diagnose, "diagnose", lambda *a, **kw: pytest.fail("a diagnosis started"))
    res = invoke("diagnose", "seed_experiment", *args, "--no-store")
    assert res.exit_code == 2
    lines = _lines(res)
    assert len(lines) == 1 and lines[0].startswith(f"error: {option}"), lines


@pytest.mark.parametrize("option, value", [("--chi2-bound", "0"), ("--nu", "-1"), ("--margin-baseline", "-0.5")])
def test_diagnose_refuses_a_bound_or_nu_out_of_range(monkeypatch, option, value):
    from sweeps.studies import diagnose

    monkeypatch.setattr(diagnose, "diagnose", lambda *a, **kw: pytest.fail("a diagnosis started"))
    res = invoke("diagnose", "seed_experiment", option, value, "--no-store")
    assert res.exit_code == 2
    lines = _lines(res)
    assert len(lines) == 1 and lines[0].startswith(f"error: {option} must be"), lines


@pytest.mark.parametrize("option, value", [("--chi2-bound", "16"), ("--nu", "4"), ("--margin-baseline", "2"),
                                           ("--surface", "gp"), ("--decision", "evidence")])
def test_the_self_test_refuses_the_data_diagnosis_thresholds(fake_selftest, tmp_path, option, value):
    res = invoke("diagnose", "--self-test", option, value, "--no-store", "--out", tmp_path / "o")
    assert res.exit_code == 2 and "not used by the self-test" in res.output and not fake_selftest
