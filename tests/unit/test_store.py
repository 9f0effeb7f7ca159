"""Run store: key stability, atomic entries, partial entries ignored, concurrent writers."""

import json
import multiprocessing as mp

import pytest

from sweeps import store as S
from sweeps.config import load_config
from sweeps.store import RunStore, make_key, run_key_inputs


def _key(**run):
    return make_key("exchanger", run_key_inputs(load_config(overrides={"run": {"geometry": "mini", **run}})))


def test_key_is_stable_and_follows_every_input(tmp_path, monkeypatch):
    k = _key()
    assert k == _key() and len(k) == 64
    assert _key(seed=2) != k
    assert _key(outlet_width_mm=13.0) != k
    assert _key(chunks=2) != k
    # the outlet width as a preset's default or given explicitly is the same geometry: the same key
    from geometry import load_exchanger

    assert _key(outlet_width_mm=load_exchanger("mini").outlet_width * 1e3) == k
    # a geometry file is keyed by its content, not its path
    src = (S.Path(S.__file__).resolve().parent.parent / "assets" / "exchanger" / "mini.toml").read_text()
    a, b = tmp_path / "a" / "g.toml", tmp_path / "b" / "g.toml"
    for p in (a, b):
        p.parent.mkdir()
        p.write_text(src)
    assert _key(geometry=str(a)) == _key(geometry=str(b))
    b.write_text("# a comment only\n" + src)
    assert _key(geometry=str(a)) == _key(geometry=str(b))
    # a new code version is a new key
    monkeypatch.setattr(S, "code_version", lambda: {"version": "x", "source_sha256": "0" * 64})
    assert _key() != k


def test_code_version_hashes_the_package_sources():
    v = S.code_version()
    assert set(v) == {"version", "source_sha256"} and len(v["source_sha256"]) == 64


def test_put_get_roundtrip_and_partial_entries_are_ignored(tmp_path):
    st = RunStore(tmp_path / "store")
    assert st.get("ab" * 32) is None
    src = tmp_path / "summary.json"
    src.write_text('{"status": "ok"}')
    d = st.put("ab" * 32, files={"summary.json": src}, data={"timeseries.csv": "t_s\n0.0\n"}, inputs={"x": 1})
    assert st.get("ab" * 32) == d and (d / "summary.json").read_text() == '{"status": "ok"}'
    assert st.meta("ab" * 32)["inputs"] == {"x": 1}
    assert not list(d.parent.glob(".tmp-*"))
    # a writer killed midway leaves a temporary folder only: never read as the entry
    key = "cd" * 32
    tmp = st.path(key).parent / f".tmp-{key[:16]}-1-deadbeef"
    tmp.mkdir(parents=True)
    (tmp / "summary.json").write_text("{")
    assert st.get(key) is None
    # an entry whose files do not match its meta.json (truncated, missing) is absent
    d = st.put(key, data={"summary.json": '{"status": "ok"}'})
    (d / "summary.json").write_text("{")
    assert st.get(key) is None
    (d / "summary.json").unlink()
    assert st.get(key) is None
    (d / "meta.json").write_text("{not json")
    assert st.get(key) is None
    # a new put replaces the damaged entry
    st.put(key, data={"summary.json": '{"status": "ok"}'})
    assert json.loads((st.get(key) / "summary.json").read_text()) == {"status": "ok"}


def _writer(root, key, k, n):
    st = RunStore(root)
    for _ in range(n):
        st.put(key, data={"summary.json": json.dumps({"writer": "any", "pad": "x" * 100_000}),
                          "timeseries.csv": "t_s\n" + "0.1\n" * 10_000})
    return k


def test_concurrent_writers_leave_one_whole_entry(tmp_path):
    key = "ef" * 32
    ctx = mp.get_context("spawn")
    with ctx.Pool(4) as pool:
        pool.starmap(_writer, [(str(tmp_path), key, k, 5) for k in range(4)])
    st = RunStore(tmp_path)
    d = st.get(key)
    assert d is not None
    assert json.loads((d / "summary.json").read_text())["writer"] == "any"
    assert not list(d.parent.glob(".tmp-*"))
    assert sorted(p.name for p in d.iterdir()) == ["meta.json", "summary.json", "timeseries.csv"]


def test_default_root_is_the_user_cache(monkeypatch, tmp_path):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert S.default_root() == tmp_path / "tdem" / "runs"
    monkeypatch.delenv("XDG_CACHE_HOME")
    assert S.default_root() == S.Path.home() / ".cache" / "tdem" / "runs"
    assert S.open_store(False) is None
    assert S.open_store(tmp_path).root == tmp_path


@pytest.mark.parametrize("bad", [object()])
def test_unkeyable_inputs_are_refused(bad):
    with pytest.raises(TypeError, match="not keyable"):
        make_key("x", {"a": bad})
