"""Measurement sets: measured (or published) observables in TOML, validated and converted to SI once.

A measurement set says which apparatus and particles it was measured with and lists observables. Each
observable names the virtual experiment that predicts it (:data:`sweeps.studies.experiments.EXPERIMENTS`) and that
experiment's setup parameters, so a calibration can run each experiment once per distinct setup and compare
``prediction[name]`` with ``value_si ± uncertainty_si``.

Format (``assets/data/*.toml``)::

    [set]
    name = "seed_experiment"            # required
    kind = "measured"                   # "measured" or "simulation" (someone's model output, not truth)
    description = "..."                 # optional
    source = "..."                      # optional: where the numbers come from

    [apparatus]
    geometry = "seed"                   # a preset in assets/exchanger/ ...
    # ... or a full geometry block (the keys of an exchanger preset, lengths in mm):
    # [apparatus.geometry]
    # width_mm = 200.0
    # depth_mm = 80.0
    # height_mm = 430.0
    # wedge_height_mm = 130.0
    # outlet_width_mm = 8.8
    # front_material = "glass"          # wall materials must be "steel" or "glass"
    # wall_material = "steel"
    # tube_material = "steel"
    # [[apparatus.geometry.tubes]]
    # x_mm = 50.0
    # z_mm = 175.0
    # radius_mm = 25.4

    [particles]
    diameter_mm = 4.0                   # required
    density = 3628.14                   # kg/m3, optional (the model default otherwise)
    youngs_modulus = 112e9              # Pa, optional
    poisson = 0.28                      # optional
    material = "silicon"                # optional label
    size_spread = 0.1                   # optional: radii uniform in r (1 ± spread) ...
    size_distribution = "uniform_radius"  # ... or "discrete", sieve classes by number:
    # psd_diameters_mm = [3.6, 4.0, 4.4]
    # psd_number_fractions = [0.25, 0.5, 0.25]   # sum to 1

    [apparatus.materials.glass]         # optional: the walls' moduli (the defaults otherwise; also .steel)
    youngs_modulus = 63e9               # Pa
    poisson = 0.22
    density = 2500.0                    # kg/m3

    [model]                             # optional: the contact and rolling model the data were measured
    contact_model = "hertz_mindlin"     # against (a simulation set: the other code's); a prediction uses
    rolling_model = "epsd"              # rolling_model and stiffness_scale where the caller's model
    stiffness_scale = 1e-4              # does not set them

    [[observable]]
    name = "mass_flow"                  # unique in the set; the key of the prediction
    quantity = "mass_flow"              # see QUANTITIES
    value = 140.8
    uncertainty = 1.03                  # one standard uncertainty, same unit as value; required, > 0
    unit = "g/s"                        # must be one of the quantity's units (converted to SI on load)
    experiment = "discharge"            # which virtual experiment predicts it
    note = "mean of the three runs of Table 1; uncertainty = std of the mean"   # optional
    censored = "above"                  # optional: the true value is above (or "below") ``value``
    [observable.setup]                  # the experiment's setup parameters (see SETUP_KEYS)
    outlet_width_mm = 8.8
    [observable.raw]                    # optional, free-form: the raw readings it came from (not validated)
    rate_gps = [142.65, 140.64, 139.11]

A discharge's setup may fix how it was run and averaged: ``settle_s`` (fill / settling time with the outlet
closed before opening), ``settle_ke_j`` (the settling criterion: the fill ends once the mean kinetic energy
per particle is below it, at the latest at ``settle_s``), ``discharge_s``, ``recycle`` (false: a batch
discharge, nothing re-inserted at the top), ``jam_time_s`` (how long without outflow counts as stopped) and
``window_s = [t0, t1]`` (the averaging window in s after opening; default: the steady window found by
MSER-5). A velocity observable's setup names an ``area`` ("a"–"d", derived from the tube layout) or an
explicit box ``x_mm = [x0, x1]``, ``z_mm = [z0, z1]`` (in the exchanger frame, z up from the slot), and
either the ``layer`` it was seen in, ``"wall"`` (the particles touching the glass wall, what a camera sees)
or ``"bulk"`` (a diameter or more from the front and back walls), or a depth band ``y_mm = [near, far]``
(particle centres that far from the glass). Velocities are downward positive.

Fill-state observables (``fill_particle_count``, ``fill_mass``, ``fill_packing_fraction``: solids volume
over the apparatus' free volume) are those of the settled, struck-off fill at the opening. Clogging
observables of a batch discharge (``recycle = false``): ``clogged`` (1 or 0), ``clog_time`` (the last
outflow, s after opening) and ``discharged_mass`` (before the clog); "did not clog within the
observation" is ``censored = "above"`` on the time or mass.

Units: each quantity has one SI unit and a small set of accepted units (:data:`QUANTITIES`); angles are
converted to radians, so the SI value of a repose angle is in rad. Setup keys carry their unit in the suffix
(``_mm``, ``_deg``, ``_ml``, ``_s``) and are kept as written; experiments convert them.

Errors: every problem raises :class:`DataError` (a ``ValueError``) naming the file and the offending key, e.g.
``observable[2] 'v_a' (observable.unit): unit 'm/s2' not allowed for velocity; allowed: ['cm/s', 'm/s', 'mm/s']``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

DATA_DIR = Path(__file__).resolve().parents[2] / "assets" / "data"

#: names of the virtual experiments (:data:`sweeps.studies.experiments.EXPERIMENTS` has the same keys; kept here so
#: loading data does not import Taichi)
EXPERIMENT_NAMES = ("rolling", "repose", "beaker", "discharge")

#: quantity -> (SI unit, {accepted unit: factor to SI}, experiments that can predict it)
QUANTITIES: dict[str, tuple[str, dict[str, float], tuple[str, ...]]] = {
    "mass_flow": ("kg/s", {"kg/s": 1.0, "g/s": 1e-3, "kg/h": 1.0 / 3600.0}, ("discharge",)),
    "velocity": ("m/s", {"m/s": 1.0, "mm/s": 1e-3, "cm/s": 1e-2}, ("discharge",)),
    "particle_count": ("1", {"1": 1.0, "particles": 1.0}, ("discharge",)),
    "packing_fraction": ("1", {"1": 1.0, "%": 1e-2}, ("beaker", "discharge")),
    "bulk_density": ("kg/m3", {"kg/m3": 1.0, "g/cm3": 1e3, "g/ml": 1e3, "g/l": 1.0}, ("beaker",)),
    "particle_density": ("kg/m3", {"kg/m3": 1.0, "g/cm3": 1e3, "g/ml": 1e3, "g/l": 1.0}, ("beaker",)),
    "repose_angle": ("rad", {"rad": 1.0, "deg": math.pi / 180.0}, ("repose",)),
    "rolling_time": ("s", {"s": 1.0, "ms": 1e-3, "min": 60.0}, ("rolling",)),
    # the fill at the opening (settled, struck off at the rim)
    "fill_particle_count": ("1", {"1": 1.0, "particles": 1.0}, ("discharge",)),
    "fill_mass": ("kg", {"kg": 1.0, "g": 1e-3}, ("discharge",)),
    "fill_packing_fraction": ("1", {"1": 1.0, "%": 1e-2}, ("discharge",)),
    # clogging of a batch discharge (recycle = false)
    "clogged": ("1", {"1": 1.0}, ("discharge",)),
    "clog_time": ("s", {"s": 1.0, "min": 60.0}, ("discharge",)),
    "discharged_mass": ("kg", {"kg": 1.0, "g": 1e-3}, ("discharge",)),
}

#: quantities of a clogging batch discharge: they need ``setup.recycle = false``
CLOG_QUANTITIES = ("clogged", "clog_time", "discharged_mass")

#: experiment -> allowed setup keys (units in the suffix)
SETUP_KEYS: dict[str, frozenset[str]] = {
    "rolling": frozenset({"bar_length_mm", "angle_deg", "angle_uncertainty_deg", "flange_angle_deg",
                          "bar_material", "releases"}),
    "repose": frozenset({"pot_diameter_mm", "pot_material", "particles_poured"}),
    "beaker": frozenset({"volume_ml", "beaker_diameter_mm", "beaker_material"}),
    "discharge": frozenset({"outlet_width_mm", "area", "x_mm", "z_mm", "layer", "y_mm", "discharge_s",
                            "settle_s", "settle_ke_j", "jam_time_s", "recycle", "window_s"}),
}

WALL_MATERIALS = ("steel", "glass")
AREAS = ("a", "b", "c", "d")
LAYERS = ("wall", "bulk")

_SET_KEYS = {"name", "kind", "description", "source"}
_TOP_KEYS = {"set", "apparatus", "particles", "observable", "model"}
_APPARATUS_KEYS = {"geometry", "note", "materials"}
_MATERIAL_NAMES = ("steel", "glass")
_MATERIAL_KEYS = {"youngs_modulus", "poisson", "density"}
_PARTICLE_KEYS = {"diameter_mm", "density", "youngs_modulus", "poisson", "material", "note", "size_spread",
                  "size_distribution", "psd_diameters_mm", "psd_number_fractions"}
#: [model]: the contact and rolling model the set was measured against or simulated with
_MODEL_KEYS = {"contact_model", "rolling_model", "stiffness_scale", "note"}
#: names of the normal-tangential contact laws (taichi_dem.contact; kept here so loading data does not import
#: Taichi)
CONTACT_MODELS = ("hertz_mindlin",)
_OBS_KEYS = {"name", "quantity", "value", "uncertainty", "unit", "experiment", "setup", "note", "raw", "censored"}
#: a censored value: the true value lies above / below ``value`` (e.g. a rolling time "> 30 s")
CENSORED = ("above", "below")
_OBS_REQUIRED = ("name", "quantity", "value", "uncertainty", "unit", "experiment")


class DataError(ValueError):
    """A measurement set that cannot be used; the message names the file and the offending key."""


class FrozenMap(Mapping):
    """A read-only mapping that pickles: a measurement set travels to the worker processes of a diagnosis."""

    __slots__ = ("_d",)

    def __init__(self, d=()):
        object.__setattr__(self, "_d", dict(d))

    def __getitem__(self, k):
        return self._d[k]

    def __iter__(self):
        return iter(self._d)

    def __len__(self):
        return len(self._d)

    def __repr__(self):
        return f"FrozenMap({self._d!r})"

    def __reduce__(self):
        return FrozenMap, (self._d,)


def _freeze(d: Mapping) -> Mapping:
    return FrozenMap({k: (tuple(v) if isinstance(v, list) else v) for k, v in d.items()})


@dataclass(frozen=True)
class Observable:
    """One measured (or published) number with its uncertainty and the experiment that predicts it.

    Attributes
    ----------
    name : str
        Unique in its set; the key under which the experiment returns its prediction.
    quantity : str
        A key of :data:`QUANTITIES`.
    value, uncertainty : float
        As written in the file, in ``unit``.
    unit : str
        The file's unit.
    experiment : str
        One of :data:`EXPERIMENT_NAMES`.
    setup : Mapping
        The experiment's setup parameters (read-only; lists become tuples).
    value_si, uncertainty_si : float
        Converted once to the quantity's SI unit ``si_unit``.
    note : str
    raw : Mapping
        The raw readings it came from (provenance, not validated).
    censored : str
        "" for a plain value; "above" / "below" when the true value lies above / below ``value`` (a rolling
        time "> 30 s", a sphere that did not roll within the observation).
    """

    name: str
    quantity: str
    value: float
    uncertainty: float
    unit: str
    experiment: str
    setup: Mapping = field(default_factory=FrozenMap)
    value_si: float = math.nan
    uncertainty_si: float = math.nan
    si_unit: str = ""
    note: str = ""
    raw: Mapping = field(default_factory=FrozenMap)
    censored: str = ""

    def setup_key(self) -> tuple:
        """Hashable form of the setup: observables with equal keys share one experiment run.

        The measurement-window keys of a discharge velocity (area, box, layer, depth band) do not change the run and are
        left out.
        """
        skip = {"area", "x_mm", "z_mm", "layer", "y_mm"} if self.experiment == "discharge" else set()
        return (self.experiment,) + tuple(sorted((k, v) for k, v in self.setup.items() if k not in skip))

    def request(self) -> dict:
        """What an experiment needs to predict this observable: name, quantity and the setup entries."""
        return {"name": self.name, "quantity": self.quantity, **dict(self.setup)}


@dataclass(frozen=True)
class MeasurementSet:
    """A validated measurement set (see the module docstring for the TOML format).

    Attributes
    ----------
    name, kind, description, source : str
    geometry : str or Mapping
        A preset name, or a full geometry block (mm keys, as an exchanger preset).
    particles : Mapping
        ``diameter_mm`` and optionally ``density``, ``youngs_modulus``, ``poisson``, ``material``.
    observables : tuple of Observable
    path : str
        The file it was loaded from ("" for a dict).
    """

    name: str
    kind: str
    geometry: str | Mapping
    particles: Mapping
    observables: tuple[Observable, ...]
    description: str = ""
    source: str = ""
    path: str = ""
    materials: Mapping = field(default_factory=FrozenMap)
    model: Mapping = field(default_factory=FrozenMap)

    def model_defaults(self) -> dict:
        """The set's [model] as run-config model keys (``rolling_model``, ``stiffness_scale``): what a
        prediction uses where the caller's model does not say (see :func:`merge_model`)."""
        return {k: self.model[k] for k in ("rolling_model", "stiffness_scale") if k in self.model}

    def __getitem__(self, name: str) -> Observable:
        for o in self.observables:
            if o.name == name:
                return o
        raise KeyError(f"{self.name}: no observable {name!r}; have {[o.name for o in self.observables]}")

    def names(self) -> list[str]:
        return [o.name for o in self.observables]

    def by_experiment(self) -> dict[str, tuple[Observable, ...]]:
        """Observables grouped by the experiment that predicts them (in file order)."""
        out: dict[str, list[Observable]] = {}
        for o in self.observables:
            out.setdefault(o.experiment, []).append(o)
        return {k: tuple(v) for k, v in out.items()}

    def apparatus(self) -> dict:
        """The set's apparatus and particles in the form the experiments take in ``setup``."""
        geom = self.geometry if isinstance(self.geometry, str) else _thaw(self.geometry)
        out = {"geometry": geom, "particles": _thaw(self.particles)}
        if self.materials:
            out["materials"] = _thaw(self.materials)
        return out

    def runs(self) -> list[tuple[str, dict]]:
        """One (experiment, setup) per distinct experiment setup, with the observables it must predict.

        ``setup`` = apparatus + particles + the shared setup parameters + ``observables``: a list of
        :meth:`Observable.request` dicts. Pass it to ``EXPERIMENTS[experiment](model, setup, ...)``.
        """
        groups: dict[tuple, list[Observable]] = {}
        for o in self.observables:
            groups.setdefault(o.setup_key(), []).append(o)
        out = []
        for key, obs in groups.items():
            setup = {**self.apparatus(), **dict(key[1:]), "observables": [o.request() for o in obs]}
            out.append((key[0], setup))
        return out


def merge_model(mset: MeasurementSet, model: dict | None) -> dict:
    """The caller's model over the set's [model] defaults (the caller's keys win)."""
    return {**mset.model_defaults(), **dict(model or {})}


def _thaw(m):
    if isinstance(m, Mapping):
        return {k: _thaw(v) for k, v in m.items()}
    if isinstance(m, (list, tuple)):
        return [_thaw(v) for v in m]
    return m


def _number(v, where: str, src: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise DataError(f"{src}: {where} must be a finite number, got {v!r}")
    return float(v)


def _unknown(d: Mapping, allowed, where: str, src: str) -> None:
    bad = sorted(set(d) - set(allowed))
    if bad:
        raise DataError(f"{src}: unknown key {where}{bad[0]!r}; allowed: {sorted(allowed)}")


def _check_geometry(block, src: str):
    if isinstance(block, str):
        from geometry.exchanger import available_presets

        if block not in available_presets():
            raise DataError(f"{src}: apparatus.geometry: no preset {block!r}; available: {available_presets()}")
        return block
    if not isinstance(block, dict):
        raise DataError(f"{src}: apparatus.geometry must be a preset name or a table, got {block!r}")
    from geometry.exchanger import GeometryError, geometry_from_dict

    for key in ("front_material", "wall_material", "tube_material"):
        if key in block and block[key] not in WALL_MATERIALS:
            raise DataError(f"{src}: apparatus.geometry.{key} = {block[key]!r}: wall materials must be one of "
                            f"{list(WALL_MATERIALS)}")
    try:
        geometry_from_dict(block, source=f"{src}: apparatus.geometry")
    except GeometryError as e:
        raise DataError(str(e)) from None
    return _freeze({k: (tuple(_freeze(t) for t in v) if k == "tubes" else v) for k, v in block.items()})


def _check_setup(exp: str, quantity: str, setup: dict, where: str, src: str) -> None:
    _unknown(setup, SETUP_KEYS[exp], f"{where}.setup.", src)
    if "recycle" in setup and not isinstance(setup["recycle"], bool):
        raise DataError(f"{src}: {where}.setup.recycle must be true or false, got {setup['recycle']!r}")
    if "window_s" in setup:
        w = setup["window_s"]
        if not (isinstance(w, list) and len(w) == 2):
            raise DataError(f"{src}: {where}.setup.window_s must be [start, end] in s after opening, got {w!r}")
        a, b = (_number(x, f"{where}.setup.window_s", src) for x in w)
        if not 0 <= a < b:
            raise DataError(f"{src}: {where}.setup.window_s must satisfy 0 <= start < end, got {w!r}")
    for k, v in setup.items():
        if k.endswith(("_mm", "_deg", "_ml", "_s", "_j")) and k not in ("x_mm", "z_mm", "y_mm", "window_s"):
            x = _number(v, f"{where}.setup.{k}", src)
            if x <= 0 and k != "angle_deg":
                raise DataError(f"{src}: {where}.setup.{k} must be > 0, got {v!r}")
    for k in ("bar_material", "pot_material", "beaker_material"):
        if k in setup and setup[k] not in WALL_MATERIALS:
            raise DataError(f"{src}: {where}.setup.{k} = {setup[k]!r}; allowed: {list(WALL_MATERIALS)}")
    if exp != "discharge":
        return
    if quantity == "velocity":
        box = "x_mm" in setup or "z_mm" in setup
        if "area" in setup and box:
            raise DataError(f"{src}: {where}.setup: give either area or x_mm/z_mm, not both")
        if "area" in setup:
            if setup["area"] not in AREAS:
                raise DataError(f"{src}: {where}.setup.area = {setup['area']!r}; allowed: {list(AREAS)}")
        elif box:
            for k in ("x_mm", "z_mm"):
                v = setup.get(k)
                if not (isinstance(v, list) and len(v) == 2):
                    raise DataError(f"{src}: {where}.setup.{k} must be [low, high] in mm, got {v!r}")
                lo, hi = (_number(x, f"{where}.setup.{k}", src) for x in v)
                if not hi > lo:
                    raise DataError(f"{src}: {where}.setup.{k} must be increasing, got {v!r}")
        else:
            raise DataError(f"{src}: {where}.setup: a velocity needs an area (a-d) or a box (x_mm, z_mm)")
        if "y_mm" in setup:
            if "layer" in setup:
                raise DataError(f"{src}: {where}.setup: give either layer or a depth band y_mm, not both")
            v = setup["y_mm"]
            if not (isinstance(v, list) and len(v) == 2):
                raise DataError(f"{src}: {where}.setup.y_mm must be [near, far] in mm from the glass, got {v!r}")
            lo, hi = (_number(x, f"{where}.setup.y_mm", src) for x in v)
            if not 0 <= lo < hi:
                raise DataError(f"{src}: {where}.setup.y_mm must satisfy 0 <= near < far (mm from the glass), "
                                f"got {v!r}")
        elif setup.get("layer") not in LAYERS:
            raise DataError(f"{src}: {where}.setup.layer must be one of {list(LAYERS)} (or give a depth band "
                            f"y_mm), got {setup.get('layer')!r}")
    else:
        for k in ("area", "x_mm", "z_mm", "layer", "y_mm"):
            if k in setup:
                raise DataError(f"{src}: {where}.setup.{k}: only a velocity observable has a measurement area")
    if quantity in CLOG_QUANTITIES and setup.get("recycle", True) is not False:
        raise DataError(f"{src}: {where}: a {quantity} is measured in a batch discharge: set "
                        f"setup.recycle = false")


def _observable(i: int, d, src: str) -> Observable:
    if not isinstance(d, dict):
        raise DataError(f"{src}: observable[{i}] must be a table")
    label = f"observable[{i}] {d.get('name', '?')!r}"
    _unknown(d, _OBS_KEYS, f"{label}: observable.", src)
    for k in _OBS_REQUIRED:
        if k not in d:
            raise DataError(f"{src}: {label}: missing key observable.{k}")
    for k in ("name", "quantity", "unit", "experiment"):
        if not isinstance(d[k], str) or not d[k]:
            raise DataError(f"{src}: {label}: observable.{k} must be a non-empty string, got {d[k]!r}")
    q = d["quantity"]
    if q not in QUANTITIES:
        raise DataError(f"{src}: {label}: observable.quantity {q!r} unknown; allowed: {sorted(QUANTITIES)}")
    si, units, exps = QUANTITIES[q]
    exp = d["experiment"]
    if exp not in EXPERIMENT_NAMES:
        raise DataError(f"{src}: {label}: observable.experiment {exp!r} unknown; allowed: {list(EXPERIMENT_NAMES)}")
    if exp not in exps:
        raise DataError(f"{src}: {label}: observable.experiment {exp!r} cannot predict a {q}; use one of {list(exps)}")
    if d["unit"] not in units:
        raise DataError(f"{src}: {label}: observable.unit {d['unit']!r} not allowed for {q}; allowed: {sorted(units)}")
    value = _number(d["value"], f"{label}: observable.value", src)
    unc = _number(d["uncertainty"], f"{label}: observable.uncertainty", src)
    if not unc > 0:
        raise DataError(f"{src}: {label}: observable.uncertainty must be > 0 (one standard uncertainty), got {unc}")
    setup = d.get("setup", {})
    if not isinstance(setup, dict):
        raise DataError(f"{src}: {label}: observable.setup must be a table")
    _check_setup(exp, q, setup, label, src)
    raw = d.get("raw", {})
    if not isinstance(raw, dict):
        raise DataError(f"{src}: {label}: observable.raw must be a table")
    cens = d.get("censored", "")
    if cens not in ("",) + CENSORED:
        raise DataError(f"{src}: {label}: observable.censored must be one of {list(CENSORED)}, got {cens!r}")
    if q == "clogged" and value not in (0.0, 1.0):
        raise DataError(f"{src}: {label}: observable.value of a clogged observable must be 1 (clogged) or 0 "
                        f"(did not clog), got {value}")
    f = units[d["unit"]]
    return Observable(name=d["name"], quantity=q, value=value, uncertainty=unc, unit=d["unit"], experiment=exp,
                      setup=_freeze(setup), value_si=value * f, uncertainty_si=unc * f, si_unit=si,
                      note=str(d.get("note", "")), raw=_freeze(raw), censored=cens)


def _check_psd(p: Mapping, src: str) -> None:
    """The size distribution: ``size_spread`` (uniform in r) or a discrete one (``psd_*`` lists)."""
    from sweeps.config import ParticlesConfig
    from taichi_dem.errors import ConfigError

    keys = ("diameter_mm", "size_spread", "size_distribution", "psd_diameters_mm", "psd_number_fractions")
    kw = {k: p[k] for k in keys if k in p}
    for k in ("psd_diameters_mm", "psd_number_fractions"):
        if k in kw:
            if not isinstance(kw[k], list):
                raise DataError(f"{src}: particles.{k} must be a list of numbers, got {kw[k]!r}")
            kw[k] = tuple(_number(x, f"particles.{k}", src) for x in kw[k])
    if "size_distribution" in kw and not isinstance(kw["size_distribution"], str):
        raise DataError(f"{src}: particles.size_distribution must be a string, got {kw['size_distribution']!r}")
    try:
        ParticlesConfig(**kw)
    except (ConfigError, TypeError) as e:
        raise DataError(f"{src}: {e}") from None


def _check_materials(block, src: str) -> Mapping:
    """[apparatus.materials.steel | glass]: the walls' Young's modulus [Pa], Poisson ratio, density [kg/m³]."""
    if not isinstance(block, dict):
        raise DataError(f"{src}: apparatus.materials must be a table of steel / glass tables")
    _unknown(block, _MATERIAL_NAMES, "apparatus.materials.", src)
    out = {}
    for name, m in block.items():
        if not isinstance(m, dict):
            raise DataError(f"{src}: apparatus.materials.{name} must be a table")
        _unknown(m, _MATERIAL_KEYS, f"apparatus.materials.{name}.", src)
        vals = {k: _number(v, f"apparatus.materials.{name}.{k}", src) for k, v in m.items()}
        for k in ("youngs_modulus", "density"):
            if k in vals and not vals[k] > 0:
                raise DataError(f"{src}: apparatus.materials.{name}.{k} must be > 0, got {vals[k]}")
        if "poisson" in vals and not -1 < vals["poisson"] < 0.5:
            raise DataError(f"{src}: apparatus.materials.{name}.poisson must be in (-1, 0.5), got {vals['poisson']}")
        out[name] = FrozenMap(vals)
    return FrozenMap(out)


def _check_model(block, src: str) -> Mapping:
    """[model]: the contact law, rolling law and stiffness scale the data were measured against (a
    simulation set: the other code's model)."""
    from sweeps.config import ROLLING_MODELS

    if not isinstance(block, dict):
        raise DataError(f"{src}: [model] must be a table")
    _unknown(block, _MODEL_KEYS, "model.", src)
    if "contact_model" in block and block["contact_model"] not in CONTACT_MODELS:
        raise DataError(f"{src}: model.contact_model {block['contact_model']!r} unknown; allowed: "
                        f"{list(CONTACT_MODELS)}")
    if "rolling_model" in block and block["rolling_model"] not in ROLLING_MODELS:
        raise DataError(f"{src}: model.rolling_model {block['rolling_model']!r} unknown; allowed: "
                        f"{list(ROLLING_MODELS)}")
    if "stiffness_scale" in block and not 0 < _number(block["stiffness_scale"], "model.stiffness_scale", src) <= 1:
        raise DataError(f"{src}: model.stiffness_scale must be in (0, 1], got {block['stiffness_scale']!r}")
    return FrozenMap(block)


def measurement_set_from_dict(data: dict, source: str = "<dict>") -> MeasurementSet:
    """Validate a parsed measurement-set mapping and build a :class:`MeasurementSet`.

    Raises
    ------
    DataError
        Naming the offending key: unknown keys, missing keys (an observable without ``uncertainty``),
        a unit not allowed for the quantity, an unknown experiment or quantity, bad setup parameters,
        duplicate observable names, an invalid geometry.
    """
    src = source
    _unknown(data, _TOP_KEYS, "", src)
    for k in ("set", "apparatus", "particles", "observable"):
        if k not in data:
            raise DataError(f"{src}: missing table [{k}]" if k != "observable" else f"{src}: no [[observable]]")
    s = data["set"]
    _unknown(s, _SET_KEYS, "set.", src)
    if not isinstance(s.get("name"), str) or not s["name"]:
        raise DataError(f"{src}: missing key set.name")
    kind = s.get("kind", "measured")
    if kind not in ("measured", "simulation"):
        raise DataError(f"{src}: set.kind must be 'measured' or 'simulation', got {kind!r}")
    app = data["apparatus"]
    _unknown(app, _APPARATUS_KEYS, "apparatus.", src)
    if "geometry" not in app:
        raise DataError(f"{src}: missing key apparatus.geometry (a preset name or a geometry table)")
    geom = _check_geometry(app["geometry"], src)
    p = data["particles"]
    _unknown(p, _PARTICLE_KEYS, "particles.", src)
    if "diameter_mm" not in p:
        raise DataError(f"{src}: missing key particles.diameter_mm")
    for k in ("diameter_mm", "density", "youngs_modulus"):
        if k in p and not _number(p[k], f"particles.{k}", src) > 0:
            raise DataError(f"{src}: particles.{k} must be > 0, got {p[k]!r}")
    if "size_spread" in p and not 0 <= _number(p["size_spread"], "particles.size_spread", src) < 1:
        raise DataError(f"{src}: particles.size_spread must be in [0, 1) (radii r (1 ± spread)), got "
                        f"{p['size_spread']!r}")
    _check_psd(p, src)
    if "poisson" in p and not -1 < _number(p["poisson"], "particles.poisson", src) < 0.5:
        raise DataError(f"{src}: particles.poisson must be in (-1, 0.5), got {p['poisson']!r}")
    materials = _check_materials(app.get("materials", {}), src)
    model = _check_model(data.get("model", {}), src)
    obs_list = data["observable"]
    if not isinstance(obs_list, list) or not obs_list:
        raise DataError(f"{src}: [[observable]] must be a non-empty array of tables")
    obs = tuple(_observable(i, d, src) for i, d in enumerate(obs_list))
    seen = set()
    for o in obs:
        if o.name in seen:
            raise DataError(f"{src}: duplicate observable.name {o.name!r}")
        seen.add(o.name)
    return MeasurementSet(name=s["name"], kind=kind, geometry=geom, particles=_freeze(p), observables=obs,
                          materials=materials, model=model,
                          description=str(s.get("description", "")), source=str(s.get("source", "")),
                          path=source if source != "<dict>" else "")


def load_measurements(path_or_name: str | Path) -> MeasurementSet:
    """Load a measurement set from a TOML path or a name in ``assets/data`` (``"seed_experiment"``)."""
    p = Path(path_or_name)
    if not p.suffix and not p.exists():
        p = DATA_DIR / f"{p.name}.toml"
    if not p.exists():
        avail = sorted(q.stem for q in DATA_DIR.glob("*.toml"))
        raise DataError(f"no measurement set {str(path_or_name)!r}; available in {DATA_DIR}: {avail}")
    from sweeps.config import read_toml

    return measurement_set_from_dict(read_toml(p, DataError, "measurement set"), source=str(p))
