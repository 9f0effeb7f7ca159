"""Packages import downwards only: the CLI and ``sweeps`` stand on ``taichi_dem`` and ``geometry``.

Read from the source (every import statement, also those inside functions), so a lazy import that
points upwards is caught too.
"""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def _imports(path: Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module)
    return names


def _modules(package: str):
    return sorted((ROOT / package).rglob("*.py"))


#: package (or module prefix) -> module prefixes it must not import
FORBIDDEN = {
    "taichi_dem": ("sweeps", "geometry", "benchmarks", "tests"),
    "geometry": ("taichi_dem", "sweeps", "benchmarks", "tests"),
    "sweeps": ("benchmarks", "tests"),
}


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_packages_import_downwards_only(package):
    bad = []
    for path in _modules(package):
        for name in _imports(path):
            if name.split(".")[0] in FORBIDDEN[package]:
                bad.append(f"{path.relative_to(ROOT)} imports {name}")
    assert not bad, "\n".join(bad)


def test_only_the_cli_looks_at_the_studies_and_the_engine_never_at_the_renderer():
    bad = []
    for path in _modules("sweeps"):
        rel = path.relative_to(ROOT).as_posix()
        if rel.startswith("sweeps/studies/") or rel == "sweeps/cli.py":
            continue
        bad += [f"{rel} imports {n}" for n in _imports(path) if n.startswith(("sweeps.studies", "sweeps.cli"))]
    for path in _modules("taichi_dem"):
        rel = path.relative_to(ROOT).as_posix()
        if rel != "taichi_dem/render.py":
            bad += [f"{rel} imports {n}" for n in _imports(path) if n == "taichi_dem.render"]
    assert not bad, "\n".join(bad)


def test_one_module_per_name():
    """No two modules share a file name across the packages (one name per thing)."""
    seen: dict[str, str] = {}
    dup = []
    for package in ("taichi_dem", "geometry", "sweeps"):
        for path in _modules(package):
            if path.name == "__init__.py":
                continue
            rel = path.relative_to(ROOT).as_posix()
            if path.name in seen:
                dup.append(f"{seen[path.name]} and {rel}")
            seen[path.name] = rel
    assert not dup, dup
