"""`tdem bench` writes the documented JSON schema (tiny smoke case; timings are not asserted)."""

import json

from typer.testing import CliRunner

from sweeps.cli import app

KEYS = {"case", "particles", "steps", "particle_steps_per_s", "ms_per_step", "bytes_per_particle", "arch",
        "threads", "contacts_per_step", "compile_warmup_s", "kernel_ms", "mass_flow_gps", "mass_flow_err_gps",
        "bytes_per_slot", "memory_bytes", "rebuilds", "sorts", "real_time_factor"}
PHASES = {"step_ms", "forces_ms", "walls_ms", "contacts_ms", "integrate_ms", "build_ms", "sensors_ms_per_step"}


def test_bench_json_schema(tmp_path):
    out = tmp_path / "bench.json"
    res = CliRunner().invoke(app, ["bench", "--case", "mini", "--steps", "60", "--json", str(out)])
    assert res.exit_code == 0, res.output
    r = json.loads(out.read_text())
    assert KEYS <= set(r)
    assert PHASES <= set(r["kernel_ms"])
    assert r["case"] == "mini" and r["steps"] == 60 and r["particles"] > 1000
    assert r["particle_steps_per_s"] > 0 and r["contacts_per_step"] > r["particles"]  # a packed bed
    assert r["particle_steps_per_s"] == r["particles"] * r["steps"] / r["seconds"] or abs(
        r["particle_steps_per_s"] * r["seconds"] / (r["particles"] * r["steps"]) - 1) < 0.01
    # per particle: all allocated bytes over the live particles (at least the per-slot figure)
    assert r["bytes_per_particle"] == -(-r["memory_bytes"] // r["particles"]) or abs(
        r["bytes_per_particle"] * r["particles"] / r["memory_bytes"] - 1) < 0.01
    assert r["bytes_per_particle"] >= r["bytes_per_slot"] > 100
    assert "tdem bench" in res.output
    # wall s per simulated s of the timed steps: the step time over dt
    assert abs(r["real_time_factor"] * r["dt_s"] * r["steps"] / r["seconds"] - 1) < 1e-9
    line = f"mini ({r['particles']:,}): real-time factor {r['real_time_factor']:.4g} wall s per simulated s"
    assert line in res.output


def test_bench_refuses_unknown_case():
    res = CliRunner().invoke(app, ["bench", "--case", "huge"])
    assert res.exit_code == 2 and "--case must be one of" in res.output


def test_bench_model_file_is_checked(tmp_path):
    bad = tmp_path / "model.toml"
    bad.write_text("[model.particle_particle]\nrolling_friciton = 0.03\n")
    res = CliRunner().invoke(app, ["bench", "--case", "mini", "--steps", "10", "--model", str(bad)])
    assert res.exit_code == 2 and "rolling_friciton" in res.output, res.output


def test_bench_runs_the_given_model(monkeypatch, tmp_path):
    """The model tables reach the bench's run config (the case itself is not run here)."""
    from sweeps import bench as B

    seen = {}

    def fake(case, steps, **kw):
        seen.update(kw)
        raise SystemExit(0)

    monkeypatch.setattr(B, "bench_exchanger", fake)
    m = tmp_path / "model.toml"
    m.write_text('[model]\nrolling_model = "epsd"\n[model.particle_steel]\nrolling_friction = 0.0308\n')
    CliRunner().invoke(app, ["bench", "--case", "mini", "--model", str(m)])
    assert seen["model"] == {"rolling_model": "epsd", "particle_steel": {"rolling_friction": 0.0308}}
