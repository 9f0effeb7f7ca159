"""Unit tests for the geometry package (fast, no taichi)."""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st

from geometry import (
    ExchangerGeometry,
    GeometryError,
    Tube,
    available_presets,
    bounding_box,
    export_stl,
    fluid_mesh,
    geometry_from_dict,
    load_exchanger,
    mesh_volume,
    tape_to_z,
    velocity_areas,
    wall_mesh,
    wall_specs,
)

PAPER_VOLUME_MM3 = 5_075_028.03
PRESETS = ["seed", "inline", "staggered_wide", "no_tubes", "slice", "mini"]


@pytest.fixture(scope="module")
def seed() -> ExchangerGeometry:
    return load_exchanger("seed")


def seed_dict() -> dict:
    return {
        "width_mm": 200.0, "depth_mm": 80.0, "height_mm": 430.0, "wedge_height_mm": 130.0,
        "outlet_width_mm": 8.8, "tubes": [{"x_mm": 100.0, "z_mm": 300.0, "radius_mm": 25.4}],
    }


# ---------------------------------------------------------------- presets and volume
def test_all_presets_present_and_valid():
    assert set(PRESETS) <= set(available_presets())
    for name in PRESETS:
        g = load_exchanger(name)
        assert g.name == name
        g.validate()
        assert g.free_volume() > 0.0


def test_seed_dimensions(seed):
    assert (seed.width, seed.depth, seed.height) == pytest.approx((0.2, 0.08, 0.43))
    assert seed.wedge_height == pytest.approx(0.13)
    assert seed.outlet_width == pytest.approx(0.0088)
    assert seed.outlet_depth == pytest.approx(0.08)
    assert seed.slot_edges == pytest.approx((0.0956, 0.1044))
    assert len(seed.tubes) == 5 and all(t.radius == pytest.approx(0.0254) for t in seed.tubes)
    assert (seed.front_material, seed.wall_material, seed.tube_material) == ("glass", "steel", "steel")


def test_seed_analytic_volume_matches_paper(seed):
    assert seed.free_volume() * 1e9 == pytest.approx(PAPER_VOLUME_MM3, rel=1e-9)


def test_load_by_path_equals_load_by_name(seed):
    path = Path(__file__).resolve().parents[2] / "assets" / "exchanger" / "seed.toml"
    assert load_exchanger(path) == seed
    assert load_exchanger(str(path)) == seed


def test_reduced_presets_use_wider_outlet():
    for name in ("slice", "mini"):
        g = load_exchanger(name)
        assert g.outlet_width >= 3 * g.particle_diameter - 1e-12
    assert load_exchanger("slice").depth == pytest.approx(0.024)


@pytest.mark.parametrize("name", ["seed", "mini", "inline"])
def test_mesh_volume_matches_analytic(name):
    g = load_exchanger(name)
    m = fluid_mesh(g)
    assert m.is_watertight and m.is_winding_consistent
    assert mesh_volume(g) == pytest.approx(g.free_volume(), rel=1e-3)
    assert mesh_volume(g) == pytest.approx(g.free_volume(), rel=1e-6)  # equal-area polygons: much better
    # Inscribed polygons (not area-corrected) must still meet 0.1 % at the default 128 sections.
    assert mesh_volume(g, equal_area=False) == pytest.approx(g.free_volume(), rel=1e-3)
    lo, hi = m.bounds
    assert lo == pytest.approx([0, 0, 0], abs=1e-9) and hi == pytest.approx([g.width, g.depth, g.height])


@settings(max_examples=25, deadline=None)
@given(w_mm=st.floats(min_value=4.0, max_value=60.0))
def test_free_volume_formula_for_any_outlet(seed, w_mm):
    g = seed.with_outlet_width(w_mm / 1000.0)
    tubes = sum(math.pi * t.radius**2 for t in g.tubes) * g.depth
    wedges = (g.width - g.outlet_width) / 2 * g.wedge_height * g.depth
    assert g.free_volume() == pytest.approx(g.width * g.depth * g.height - tubes - wedges, rel=1e-12)
    assert g.tubes == seed.tubes and g.outlet_width == pytest.approx(w_mm / 1000.0)


# ---------------------------------------------------------------- refusals
def _refuse(match: str, **changes) -> None:
    base = load_exchanger("seed")
    with pytest.raises(GeometryError, match=match):
        dataclasses.replace(base, **changes)


def test_refuses_tube_through_side_wall(seed):
    with pytest.raises(GeometryError, match="tubes\\[0\\].*side wall"):
        seed.with_tubes([Tube(0.01, 0.3, 0.0254)])


def test_refuses_tube_through_wedge(seed):
    with pytest.raises(GeometryError, match="tubes\\[0\\].*wedge wall"):
        seed.with_tubes([Tube(0.04, 0.11, 0.0254)])


def test_refuses_tube_through_top_and_bottom(seed):
    with pytest.raises(GeometryError, match="tubes\\[0\\].*top"):
        seed.with_tubes([Tube(0.1, 0.42, 0.0254)])
    with pytest.raises(GeometryError, match="tubes\\[0\\].*bottom"):
        seed.with_tubes([Tube(0.1, 0.01, 0.0254)])


def test_refuses_tube_overlap(seed):
    with pytest.raises(GeometryError, match="tubes\\[0\\] and tubes\\[1\\] overlap"):
        seed.with_tubes([Tube(0.06, 0.3, 0.0254), Tube(0.11, 0.3, 0.0254)])


def test_refuses_narrow_gaps(seed):
    # tube-tube gap 2 mm
    with pytest.raises(GeometryError, match="tubes\\[0\\] and tubes\\[1\\]: gap 2.000 mm.*particle_diameter"):
        seed.with_tubes([Tube(0.05, 0.3, 0.0254), Tube(0.1028, 0.3, 0.0254)])
    # tube-side wall gap 2 mm
    with pytest.raises(GeometryError, match="gap to the right side wall is 2.000 mm"):
        seed.with_tubes([Tube(0.2 - 0.0274, 0.3, 0.0254)])
    # tube-wedge gap: centre 27.4 mm from the left wedge plane, above the wedge's middle
    n = np.array([0.13, 0.0956]) / math.hypot(0.13, 0.0956)
    c = np.array([0.0478, 0.065]) + 0.0274 * n
    with pytest.raises(GeometryError, match="gap to the left wedge wall is 2.000 mm"):
        seed.with_tubes([Tube(float(c[0]), float(c[1]), 0.0254)])


def test_refuses_outlet_narrower_than_particle(seed):
    with pytest.raises(GeometryError, match="outlet_width 3.000 mm.*limit 4.000 mm"):
        seed.with_outlet_width(0.003)
    with pytest.raises(GeometryError, match="outlet_width"):
        seed.with_outlet_width(0.25)


@pytest.mark.parametrize("param", ["width", "depth", "height", "wedge_height", "outlet_width",
                                   "particle_diameter"])
def test_refuses_non_positive_sizes(param):
    _refuse(param, **{param: -0.01})
    _refuse(param, **{param: 0.0})


def test_refuses_wedge_taller_than_box():
    _refuse("wedge_height", wedge_height=0.5)


def test_refuses_outlet_depth_beyond_depth():
    _refuse("outlet_depth", outlet_depth=0.09)


def test_unknown_toml_keys_refused():
    data = seed_dict() | {"widht_mm": 1.0}
    with pytest.raises(GeometryError, match="unknown key 'widht_mm'.*allowed keys.*width_mm"):
        geometry_from_dict(data)
    data = seed_dict()
    data["tubes"][0]["r_mm"] = 3.0
    with pytest.raises(GeometryError, match="unknown key 'r_mm' in tubes\\[0\\].*radius_mm"):
        geometry_from_dict(data)
    data = seed_dict()
    del data["height_mm"]
    with pytest.raises(GeometryError, match="height_mm"):
        geometry_from_dict(data)


def test_toml_file_unknown_key(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text('width_mm = 200.0\ndepth_mm = 80.0\nheight_mm = 430.0\nwedge_height_mm = 130.0\n'
                 'outlet_width_mm = 8.8\ncolour = "red"\n')
    with pytest.raises(GeometryError, match="colour"):
        load_exchanger(p)


def test_unknown_preset_name():
    with pytest.raises(FileNotFoundError, match="seed"):
        load_exchanger("no_such_preset")


def test_partial_outlet_depth_is_centred(seed):
    g = dataclasses.replace(seed, outlet_depth=0.04)
    slot = [s for s in wall_specs(g) if s["kind"] == "slot"][0]
    assert slot["length"] == pytest.approx(0.04) and slot["point"][1] == pytest.approx(0.04)
    assert g.free_volume() == pytest.approx(seed.free_volume())
    # The floor strips beside the aperture are solid: wall mesh gains exactly their area.
    assert wall_mesh(g).area - wall_mesh(seed).area == pytest.approx(0.0088 * 0.04, rel=1e-6)


# ---------------------------------------------------------------- velocity areas
def test_seed_areas_match_table2_and_tape(seed):
    areas = velocity_areas(seed)
    assert set(areas) == {"a", "b", "c", "d"}
    a, b, c, d = (areas[k] for k in "abcd")
    assert a.z1 < b.z0  # a is between the lower tubes, b between the top ones
    assert c.x1 == pytest.approx(seed.width) and d.x1 == pytest.approx(seed.width)
    assert a.x0 < seed.width / 2 < a.x1 and b.x0 < seed.width / 2 < b.x1
    # Tape positions of Table 3 (L from the top of the glass): the tracked paths pass through the areas.
    for box, (l1, l2) in ((b, (0.040, 0.122)), (d, (0.040, 0.122)), (c, (0.220, 0.290))):
        z_hi, z_lo = tape_to_z(seed, l1), tape_to_z(seed, l2)
        assert z_lo <= box.z0 and box.z1 <= z_hi
    assert a.contains(0.1, tape_to_z(seed, 0.252))  # track a starts inside area a


def test_areas_follow_tubes(seed):
    before = velocity_areas(seed)
    moved = seed.with_tubes(t.shifted(dz=0.010) for t in seed.tubes)
    after = velocity_areas(moved)
    for k in "abcd":
        assert after[k].z0 - before[k].z0 == pytest.approx(0.010)
        assert after[k].z1 - before[k].z1 == pytest.approx(0.010)
        assert (after[k].x0, after[k].x1) == pytest.approx((before[k].x0, before[k].x1))
    wide = velocity_areas(load_exchanger("staggered_wide"))
    assert wide["a"].x1 - wide["a"].x0 > before["a"].x1 - before["a"].x0


def test_areas_without_tube_rows():
    assert velocity_areas(load_exchanger("no_tubes")) == {}
    mini = velocity_areas(load_exchanger("mini"))
    assert mini["a"] == mini["b"] and mini["c"] == mini["d"]


def test_tape_to_z(seed):
    assert tape_to_z(seed, 0.040) == pytest.approx(0.390)
    assert seed.tape_to_z(0.352) == pytest.approx(0.078)


# ---------------------------------------------------------------- engine wall specs
PLANE_KEYS = {"kind", "name", "point", "normal", "material", "u_axis", "half_size"}
CYL_KEYS = {"kind", "name", "center", "axis", "radius", "length", "material", "inside"}
SLOT_KEYS = {"kind", "name", "point", "normal", "u_axis", "width", "length", "material", "open", "floor"}


@pytest.mark.parametrize("name", PRESETS)
def test_wall_spec_keys_and_units(name):
    g = load_exchanger(name)
    specs = wall_specs(g, gate_open=True, lid_height=g.height + 0.02)
    kinds = [s["kind"] for s in specs]
    assert kinds.count("slot") == 1 and kinds.count("cylinder") == len(g.tubes)
    names = [s["name"] for s in specs]
    assert len(set(names)) == len(names)
    assert {"front", "back", "left", "right", "wedge_left", "wedge_right", "outlet", "lid"} <= set(names)
    for s in specs:
        keys = {"plane": PLANE_KEYS, "cylinder": CYL_KEYS, "slot": SLOT_KEYS}[s["kind"]]
        assert set(s) == keys
        for k in ("normal", "axis", "u_axis"):
            if s.get(k) is not None:
                assert np.linalg.norm(s[k]) == pytest.approx(1.0)
        if s["kind"] == "plane" and s["u_axis"] is not None:
            assert np.dot(s["u_axis"], s["normal"]) == pytest.approx(0.0, abs=1e-12)
    front = specs[names.index("front")]
    assert front["material"] == "glass" and front["normal"] == (0.0, 1.0, 0.0)
    assert specs[names.index("outlet")]["open"] is True
    assert [s for s in wall_specs(g) if s["kind"] == "slot"][0]["open"] is False
    assert "lid" not in [s["name"] for s in wall_specs(g)]


def test_tube_centres_on_particle_side_of_planes(seed):
    specs = wall_specs(seed, lid_height=0.45)
    planes = [s for s in specs if s["kind"] in ("plane", "slot")]
    for t in seed.tubes:
        c = np.array([t.x, seed.depth / 2, t.z])
        for p in planes:
            assert np.dot(c - np.array(p["point"]), p["normal"]) > 0.0, p["name"]
    cyl = [s for s in specs if s["kind"] == "cylinder"]
    assert [(s["center"][0], s["center"][2], s["radius"]) for s in cyl] == [(t.x, t.z, t.radius)
                                                                             for t in seed.tubes]


def test_wedge_planes_span_side_wall_to_slot_edge(seed):
    specs = {s["name"]: s for s in wall_specs(seed)}
    for name, top_x, slot_x in (("wedge_left", 0.0, seed.slot_edges[0]),
                                ("wedge_right", seed.width, seed.slot_edges[1])):
        s = specs[name]
        v = np.cross(s["normal"], s["u_axis"])
        p = np.array(s["point"])
        ends = sorted([p + s["half_size"][1] * v, p - s["half_size"][1] * v], key=lambda e: e[2])
        assert ends[0][[0, 2]] == pytest.approx([slot_x, 0.0], abs=1e-12)
        assert ends[1][[0, 2]] == pytest.approx([top_x, seed.wedge_height], abs=1e-12)
    left = specs["left"]
    assert left["point"][2] - left["half_size"][1] == pytest.approx(seed.wedge_height)


def test_bounding_box(seed):
    lo, hi = bounding_box(seed, headroom=0.05)
    assert lo == pytest.approx((0.0, 0.0, -0.012)) and hi == pytest.approx((0.2, 0.08, 0.48))


# ---------------------------------------------------------------- STL and import hygiene
def test_export_stl_roundtrip(seed, tmp_path):
    path = export_stl(seed, tmp_path / "seed.stl")
    m = trimesh.load(path)
    assert len(m.faces) > 100
    assert m.bounds[1] == pytest.approx([0.2, 0.08, 0.43])
    # Open at the top and at the slot: the wall surface is not watertight.
    assert not m.is_watertight


def test_geometry_does_not_import_taichi():
    code = "import sys, geometry, geometry.mesh; sys.exit('taichi' in sys.modules)"
    root = Path(__file__).resolve().parents[2]
    assert subprocess.run([sys.executable, "-c", code], cwd=root).returncode == 0
    for f in (root / "geometry").glob("*.py"):
        assert "import taichi" not in f.read_text()
