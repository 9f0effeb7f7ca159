"""Near-independent features of a measurement set's observables, and their measurement covariance.

Why features: every observable of one discharge run shares that run's flow level, which moves by several
per cent from one fill to the next (the dominant noise of a small rig). Scored as independent, nine
observables count that one fluctuation nine times, and an effect that changes a *ratio* (glass friction
slows the wall layer against the bulk) drowns in it. The features are a fixed linear map of the transformed
observables (nothing is lost; the map is invertible) that puts the common level in one feature:

* per discharge setup, ``level`` = ln Q (the mass flow; without one, the mean ln v of the bulk velocities);
  a setup that differs from an earlier one with a mass flow only in ``outlet_width_mm`` gives
  ``width_ratio:<flow>`` = ln Q − ln Q_earlier instead: the flow against the width (Beverloo's exponent
  and its offset k d), which an effective outlet width moves and a change of the level alone does not. A
  slot wider than the apparatus' own continues the fill made over it (:mod:`sweeps.studies.fills`), so the
  ratio cancels that fill's part of the level; it is counted with the earlier setup's run in the noise
  covariance;
* per velocity box with both layers, ``wall_ratio:<box>`` = ln v_wall − ln v_bulk (glass friction's
  signature; the level cancels); a box measured in depth bands from the glass (``y_mm``) gives
  ``wall_ratio:<box>:<band>`` = ln v_band − ln v_deepest for each band but the deepest (the bulk when
  measured): the velocity profile away from the glass;
* per velocity box, ``share:<box>`` = ln v_bulk − ln Q (or ln v_wall − ln Q without a bulk layer): where the
  flow goes, the level cancels;
* a rolling time as 1/t² [s⁻²], proportional to the acceleration, linear in μr in the V-groove theory and 0
  for a sphere that does not roll (a censored value: the true acceleration is ≤ 0);
* clogging times and discharged masses as ln x;
* everything else (packing, bulk density, repose angle, fill state, clogged or not) as it is.

Measurement covariance: Σ_meas = J diag(σ_i²) Jᵀ with J the Jacobian of the map at the measured values
(measurement errors of different observables independent). A censored measurement (``censored =
"above"``: the true value is above ``value``, e.g. a rolling time "> 30 s") becomes a bound on its feature.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

#: quantities mapped to ln x: flows, velocities and the clogging times and masses (which span decades; a run
#: that did not clog predicts +inf, "above the observation", which leaves it out of those surfaces)
_LOG = ("mass_flow", "velocity", "clog_time", "discharged_mass")


@dataclass(frozen=True)
class Feature:
    """One feature: ``Σ_j coef_j T(obs_j)`` with T the observable's transform (:func:`transform`)."""

    name: str
    terms: tuple[tuple[str, float], ...]
    kind: str  # level | width_ratio | wall_ratio | share | rolling | value
    setup: str = ""  # the group (experiment setup) it belongs to: the unit of leave-one-setup-out


@dataclass
class FeatureMap:
    """The features of a set and how to compute them from observables."""

    features: list[Feature]
    quantities: dict[str, str]
    owner: dict[str, str] = field(default_factory=dict)  # observable -> the group (setup) that measures it
    index: dict[str, int] = field(default_factory=dict)

    def __post_init__(self):
        self.index = {f.name: i for i, f in enumerate(self.features)}

    @property
    def names(self) -> list[str]:
        return [f.name for f in self.features]

    def __len__(self) -> int:
        return len(self.features)

    def values(self, obs: dict[str, float], censored_as_nan: bool = False) -> np.ndarray:
        """Feature values from observable values (SI); NaN where an observable is missing or not usable.

        ``censored_as_nan``: a sphere that did not roll (t = inf) gives NaN instead of 0, so a design node
        past the stopping limit is left out of the rolling surfaces (the surface, linear in μr there,
        extrapolates below 0: "does not roll") instead of bending them.
        """
        out = np.empty(len(self.features))
        for i, f in enumerate(self.features):
            vals = [obs.get(n, math.nan) for n, _ in f.terms]
            if censored_as_nan and any(v == math.inf for v in vals):
                out[i] = math.nan
                continue
            out[i] = sum(c * transform(self.quantities[n], v) for (n, c), v in zip(f.terms, vals, strict=True))
        return out

    def jacobian(self, obs: dict[str, float], names: list[str]) -> np.ndarray:
        """d feature / d observable (features x ``names``) at ``obs``."""
        col = {n: j for j, n in enumerate(names)}
        J = np.zeros((len(self.features), len(names)))
        for i, f in enumerate(self.features):
            for n, c in f.terms:
                J[i, col[n]] += c * dtransform(self.quantities[n], obs[n])
        return J

    def covariance(self, obs: dict[str, float], sigma: dict[str, float]) -> np.ndarray:
        """Σ = J diag(σ²) Jᵀ: the features' covariance from independent errors ``sigma`` of the observables."""
        names = list(sigma)
        J = self.jacobian(obs, names)
        return J @ np.diag([sigma[n] ** 2 for n in names]) @ J.T


def transform(quantity: str, x: float) -> float:
    """ln x for flows and velocities (NaN unless > 0); 1/t² for rolling times (0 for t = inf); else x."""
    if quantity in _LOG:
        return math.log(x) if (math.isfinite(x) and x > 0) else math.nan
    if quantity == "rolling_time":
        if x == math.inf:
            return 0.0
        return 1.0 / x**2 if (math.isfinite(x) and x > 0) else math.nan
    return float(x)


def dtransform(quantity: str, x: float) -> float:
    if quantity in _LOG:
        return 1.0 / x
    if quantity == "rolling_time":
        return -2.0 / x**3 if math.isfinite(x) else 0.0
    return 1.0


def _layer_id(req) -> str:
    """``wall`` / ``bulk``, or a depth band ``y<near>-<far>`` (mm from the glass)."""
    if "y_mm" in req:
        return "y{:g}-{:g}".format(*req["y_mm"])
    return str(req["layer"])


def _depth_order(layer: str) -> float:
    """Glass side first: the wall layer, then bands by their near edge, the bulk last."""
    if layer == "wall":
        return -1.0
    if layer == "bulk":
        return math.inf
    return float(layer[1:].split("-")[0])


def _reference(layers: dict[str, str]) -> str:
    """The observable a box's other layers are compared with: the bulk, else its deepest band, else the wall."""
    if "bulk" in layers:
        return layers["bulk"]
    bands = sorted((lay for lay in layers if lay != "wall"), key=_depth_order)
    return layers[bands[-1]] if bands else layers["wall"]


def _box_id(setup) -> str:
    if "area" in setup:
        return str(setup["area"])
    return "x{}-{}_z{}-{}".format(*(f"{v:g}" for v in (*setup["x_mm"], *setup["z_mm"])))


def feature_map(ms) -> FeatureMap:
    """The features of a measurement set (see the module docstring), in a fixed order."""
    feats: list[Feature] = []
    quantities = {o.name: o.quantity for o in ms.observables}
    owner: dict[str, str] = {}
    widths: list[tuple[dict, str, str]] = []  # (setup without its width, its first flow, group): earlier ones
    for gi, (exp, setup) in enumerate(ms.runs()):
        group = f"{exp}{gi}"
        reqs = setup["observables"]
        owner.update((r["name"], group) for r in reqs)
        if exp != "discharge":
            for r in reqs:
                kind = "rolling" if r["quantity"] == "rolling_time" else "value"
                feats.append(Feature(r["name"], ((r["name"], 1.0),), kind, group))
            continue
        flows = [r["name"] for r in reqs if r["quantity"] == "mass_flow"]
        boxes: dict[str, dict[str, str]] = {}
        for r in reqs:
            if r["quantity"] == "velocity":
                boxes.setdefault(_box_id(r), {})[_layer_id(r)] = r["name"]
        if flows:
            level = ((flows[0], 1.0),)
        else:
            ref = [_reference(b) for b in boxes.values()]
            level = tuple((n, 1.0 / len(ref)) for n in ref)
        same_fill = _same_fill(setup, widths) if flows else None
        if same_fill is not None:
            ref_flow, ref_group = same_fill
            feats.append(Feature(f"width_ratio:{flows[0]}", ((flows[0], 1.0), (ref_flow, -1.0)), "width_ratio",
                                 ref_group))
        elif flows or boxes:
            feats.append(Feature(f"level:{flows[0] if flows else 'velocity'}", level, "level", group))
        if flows:
            widths.append((_without_width(setup), flows[0], group))
        for f in flows[1:]:
            feats.append(Feature(f"flow:{f}", ((f, 1.0), (flows[0], -1.0)), "share", group))
        for bid, layers in boxes.items():
            order, ref = sorted(layers, key=_depth_order), _reference(layers)
            if "wall" in layers and "bulk" in layers:
                feats.append(Feature(f"wall_ratio:{bid}", ((layers["wall"], 1.0), (layers["bulk"], -1.0)),
                                     "wall_ratio", group))
            # each depth band against the deepest layer of its box: the velocity profile from the glass
            for lay in order:
                if lay in ("wall", "bulk") or layers[lay] == ref:
                    continue
                feats.append(Feature(f"wall_ratio:{bid}:{lay}", ((layers[lay], 1.0), (ref, -1.0)), "wall_ratio",
                                     group))
            if ref != layers.get("bulk") and "wall" in layers and layers["wall"] != ref:
                feats.append(Feature(f"wall_ratio:{bid}:wall", ((layers["wall"], 1.0), (ref, -1.0)), "wall_ratio",
                                     group))
            if flows:
                feats.append(Feature(f"share:{bid}", ((ref, 1.0), (flows[0], -1.0)), "share", group))
            elif len(level) > 1:
                feats.append(Feature(f"share:{bid}", ((ref, 1.0),) + tuple((n, -c) for n, c in level), "share",
                                     group))
        for r in reqs:
            if r["quantity"] not in ("mass_flow", "velocity"):
                feats.append(Feature(r["name"], ((r["name"], 1.0),), "value", group))
    fm = FeatureMap(feats, quantities, owner)
    _check_rank(fm, ms)
    return fm


def _without_width(setup: dict) -> dict:
    return {k: v for k, v in setup.items() if k not in ("outlet_width_mm", "observables")}


def _same_fill(setup: dict, earlier: list[tuple[dict, str, str]]) -> tuple[str, str] | None:
    """(flow, group) of an earlier discharge setup this one differs from only in ``outlet_width_mm``, or None."""
    if "outlet_width_mm" not in setup:
        return None
    mine = _without_width(setup)
    return next(((flow, group) for other, flow, group in earlier if other == mine), None)


def _check_rank(fm: FeatureMap, ms) -> None:
    """The map must lose nothing: as many independent features as observables (a dropped one is a bug)."""
    names = ms.names()
    A = np.zeros((len(fm), len(names)))
    col = {n: j for j, n in enumerate(names)}
    for i, f in enumerate(fm.features):
        for n, c in f.terms:
            A[i, col[n]] += c
    if np.linalg.matrix_rank(A) < len(names):
        raise ValueError(f"{ms.name}: the features {fm.names} do not determine the observables {names}")


def measured(ms, fm: FeatureMap) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(feature values, their measurement covariance, censoring) of the set's measurements.

    Censoring per feature: 0 for a plain value, +1 when the measured feature is a lower bound, −1 an upper
    bound (a rolling time "> t" is an upper bound on 1/t²).
    """
    obs = {o.name: o.value_si for o in ms.observables}
    sig = {o.name: o.uncertainty_si for o in ms.observables}
    f = fm.values(obs)
    cens = np.zeros(len(fm))
    finite = {n: (v if math.isfinite(v) else 1.0) for n, v in obs.items()}
    cov = fm.covariance(finite, sig)
    for o in ms.observables:
        side = getattr(o, "censored", "")
        if not side:
            continue
        for i, ft in enumerate(fm.features):
            for n, c in ft.terms:
                if n == o.name:
                    d = dtransform(o.quantity, o.value_si) * c
                    cens[i] = (1.0 if side == "above" else -1.0) * (1.0 if d > 0 else -1.0)
    return f, cov, cens
