"""`tdem sweep` with --jobs, --store, --no-store and --scheduler, via typer's CliRunner (CPU, a tiny rig)."""

import csv

from typer.testing import CliRunner

from sweeps.cli import app
from tests.integration.test_executors import RIG, VARYING

runner = CliRunner()
SHORT = ["--settle", "0.1", "--duration", "0.1", "--quiet"]


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args])


def _rows(out):
    with (out / "sweep.csv").open() as fh:
        return [{k: v for k, v in r.items() if k not in VARYING} for r in csv.DictReader(fh)]


def test_sweep_with_jobs_stores_results_and_a_second_sweep_reads_them(tmp_path):
    rig = tmp_path / "tiny.toml"
    rig.write_text(RIG)
    store = tmp_path / "store"
    a = invoke("sweep", "outlet", "--widths", "9,12", "-g", rig, "--jobs", "2", "--store", store,
               "--out", tmp_path / "a", *SHORT)
    assert a.exit_code == 0, a.output
    assert len(list(store.glob("*/*/meta.json"))) == 2
    b = invoke("sweep", "outlet", "--widths", "9,12", "-g", rig, "--store", store, "--out", tmp_path / "b", *SHORT)
    assert b.exit_code == 0, b.output
    assert b.output.count("from the store") == 2
    assert _rows(tmp_path / "a") == _rows(tmp_path / "b")
    assert [r["status"] for r in _rows(tmp_path / "b")] == ["ok", "ok"]
    # --no-store: run again, nothing read or written
    c = invoke("sweep", "outlet", "--widths", "12", "-g", rig, "--no-store", "--store", tmp_path / "other",
               "--out", tmp_path / "c", *SHORT)
    assert c.exit_code == 0, c.output
    assert "from the store" not in c.output and not (tmp_path / "other").exists()
    assert _rows(tmp_path / "c") == _rows(tmp_path / "a")[1:]


def test_unreachable_scheduler_is_a_clear_error(tmp_path):
    res = invoke("sweep", "outlet", "--widths", "12", "-g", "mini", "--scheduler", "tcp://127.0.0.1:9",
                 "--no-store", "--out", tmp_path / "s", *SHORT)
    assert res.exit_code == 2
    assert "--scheduler" in res.output and "127.0.0.1:9" in res.output
