"""The measurement-set layout the blind tests and the self-test use on the mini rig (one layout, fixed).

Observables (every set, every hidden case, the same): the mini rig's discharge (0.4 s after 0.3 s of
settling, size "small") — mass flow, the packing of the settled fill before the gate opens (solids volume
over the free volume: the filled rig weighed), and the downward velocities in the glass-wall layer and in
the bulk of two boxes spanning the rig's width above and below the tube row —, the mass flow of the same
fill through a slot widened from 12 to 16 mm (:data:`WIDE_MM`; the flow against the width, Beverloo's
line, which an effective outlet width shifts and a change of the flow's level alone does not), and the
rolling times of one sphere on the steel angle-iron bar at 2.7° and 4.0°.

The fill's packing, not the bed's at the end of the discharge: it is taken with the gate closed, so the
outlet cannot move it while size spread and cohesion do (both raise it at E × 1e-5: cohesion deepens the
overlaps, and the packing counts sphere volumes); the bed's packing at the end follows the flow's dilation
and so carries the flow level a second time.
"""

from __future__ import annotations

import copy
import tomllib
from pathlib import Path

#: velocity boxes over the whole mini rig width, above and below the tube row (x, z in mm; tubes at z 82-98)
BOXES = {"up": ([0.0, 80.0], [105.0, 135.0]), "low": ([0.0, 80.0], [45.0, 75.0])}
DISCHARGE_S = 0.4
#: the second slot width [mm] (the mini rig's own is 12 mm): wider, not narrower, so that no hidden outlet
#: offset of the range (± 3 mm) brings it near the clogging widths below 2.5 d
WIDE_MM = 16.0

#: the baseline model of the blind tests: the defaults with all Young's moduli × 1e-5 (the default is 1e-4):
#: a 3.2× longer time step. Data and diagnosis share it, so it biases neither; the overlaps under the mini
#: bed's load stay near 3 % of d, and the cohesion range's Bond number scales with it.
MODEL = {"stiffness_scale": 1e-5}

OBSERVABLES = (
    [{"name": "mass_flow", "quantity": "mass_flow", "unit": "g/s", "experiment": "discharge",
      "setup": {"discharge_s": DISCHARGE_S}},
     {"name": "fill_packing", "quantity": "fill_packing_fraction", "unit": "1", "experiment": "discharge",
      "setup": {"discharge_s": DISCHARGE_S}},
     {"name": f"mass_flow_{WIDE_MM:g}", "quantity": "mass_flow", "unit": "g/s", "experiment": "discharge",
      "setup": {"discharge_s": DISCHARGE_S, "outlet_width_mm": WIDE_MM}}]
    + [{"name": f"v_{b}_{lay}", "quantity": "velocity", "unit": "mm/s", "experiment": "discharge",
        "setup": {"discharge_s": DISCHARGE_S, "x_mm": x, "z_mm": z, "layer": lay}}
       for b, (x, z) in BOXES.items() for lay in ("wall", "bulk")]
    + [{"name": f"t_roll_{k}", "quantity": "rolling_time", "unit": "s", "experiment": "rolling",
        "setup": {"bar_length_mm": 1319.0, "angle_deg": a, "bar_material": "steel"}}
       for k, a in (("27", 2.7), ("40", 4.0))])

#: "measurement" uncertainty of each quantity, relative (the instrument's, on top of the realisation's)
REL_SIGMA = {"mass_flow": 0.02, "fill_packing_fraction": 0.005, "velocity": 0.02, "rolling_time": 0.015}


def layout(name: str = "mini_blind") -> dict:
    """The set as a dict in the TOML's shape, with placeholder values (1 ± 1)."""
    return {"set": {"name": name, "kind": "simulation"}, "apparatus": {"geometry": "mini"},
            "particles": {"diameter_mm": 4.0},
            "observable": [dict(copy.deepcopy(o), value=1.0, uncertainty=1.0) for o in OBSERVABLES]}


#: the slice's discharge observed [s] (after 0.6 s of settling, size "full")
SLICE_DISCHARGE_S = 1.0


def slice_geometry(depth_mm: float = 20.0, outlet_mm: float = 12.0) -> dict:
    """The slice preset's block (``assets/exchanger/slice.toml``) at another depth, with a glass front."""
    root = Path(__file__).resolve().parents[2]
    g = tomllib.loads((root / "assets" / "exchanger" / "slice.toml").read_text())
    g.pop("description", None)
    return {**g, "name": f"slice{depth_mm:g}", "depth_mm": depth_mm, "outlet_width_mm": outlet_mm,
            "front_material": "glass"}


def slice_layout(depth_mm: float = 20.0) -> dict:
    """The slice set's layout (placeholder values), size "full": the seed rig's x/z layout and tubes, ``depth_mm``
    deep, glass front, steel back, a 12 mm slot; the mass flow and the downward velocities in the glass-wall
    layer and in the bulk of the four areas a-d, as a user of this rig would observe it."""
    obs = [{"name": "mass_flow", "quantity": "mass_flow", "unit": "g/s", "experiment": "discharge",
            "setup": {"discharge_s": SLICE_DISCHARGE_S}, "value": 1.0, "uncertainty": 1.0}]
    obs += [{"name": f"v_{a}_{lay}", "quantity": "velocity", "unit": "mm/s", "experiment": "discharge",
             "setup": {"area": a, "layer": lay, "discharge_s": SLICE_DISCHARGE_S}, "value": 1.0,
             "uncertainty": 1.0}
            for a in "abcd" for lay in ("wall", "bulk")]
    return {"set": {"name": "slice_blind", "kind": "simulation"},
            "apparatus": {"geometry": slice_geometry(depth_mm)}, "particles": {"diameter_mm": 4.0},
            "observable": obs}
