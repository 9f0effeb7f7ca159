"""Heat transfer in an exchanger run: the ``[thermal]`` config block, the engine's thermal model built
from it, and the sensors (heat duty and h per tube, outlet temperature, bed temperature).

Definitions (docs/thermal.md):

* duty of tube k [W]: the heat it passed to the bed over a sensor interval, divided by the interval;
* h of tube k [W/(m² K)]: ``h_k = Q_k / (A_k (T_k − T_near,k))``, A_k the tube's mantle area, T_k its
  surface temperature, T_near,k the mean temperature of the particles whose centres lie within
  ``near_tube_mm`` of its surface (three diameters by default: the layer the tube heats in a run of a
  few seconds and the bed just beyond it);
* outlet temperature: of the particles discharged in the interval, at the moment they left (mean,
  standard deviation; the mixing-cup value is the mean for one particle size).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from taichi_dem.errors import ConfigError

CELSIUS = 273.15
CONDITIONS = ("temperature", "flux", "adiabatic")
#: names in taichi_dem.thermal's registries (kept here so loading a config does not import Taichi)
CONTACT_MODELS = ("batchelor_obrien", "none")
GAS_MODELS = ("column", "isothermal", "none")


def _check(cond: bool, msg: str) -> None:
    if not cond:
        raise ConfigError(msg)


@dataclass(frozen=True)
class ThermalSection:
    """``[thermal]``: heat transfer from the tubes to the bed (off unless ``enabled``).

    Temperatures in °C (``_C``), conductivities W/(m K), heat capacity J/(kg K), fluxes W/m². The
    particle defaults are those of a sintered-bauxite ceramic (k ≈ 2 W/(m K), c ≈ 900 J/(kg K)), an
    assumption: the seed study does not give them.
    """

    enabled: bool = False
    inlet_temperature_C: float = 20.0
    tube_condition: str = "temperature"  # "temperature", "flux" or "adiabatic", every tube
    tube_temperature_C: float = 150.0
    tube_heat_flux_W_m2: float = 2000.0
    tube_conditions: list = field(default_factory=list)  # per tube, overriding tube_condition
    tube_values: list = field(default_factory=list)  # per tube: °C or W/m² as its condition says
    walls: str = "adiabatic"  # the other walls: "adiabatic" or "temperature"
    wall_temperature_C: float = 20.0
    particle_conductivity_W_mK: float = 2.0
    particle_heat_capacity_J_kgK: float = 900.0
    steel_conductivity_W_mK: float = 16.0
    glass_conductivity_W_mK: float = 1.0
    contact_model: str = "batchelor_obrien"
    gas_model: str = "column"
    radiation: str = "none"
    gas_min_gap_m: float = 1.0e-6
    gas_layer: float = 0.4
    interval_steps: int = 50
    near_tube_mm: float = 12.0
    frame_max_C: float | None = None  # top of temperature.gif's colour scale (None: the hottest fixed tube)

    def __post_init__(self):
        _check(self.tube_condition in CONDITIONS,
               f"thermal.tube_condition must be one of {list(CONDITIONS)}, got {self.tube_condition!r}")
        _check(self.contact_model in CONTACT_MODELS,
               f"thermal.contact_model must be one of {list(CONTACT_MODELS)}, got {self.contact_model!r}")
        _check(self.gas_model in GAS_MODELS,
               f"thermal.gas_model must be one of {list(GAS_MODELS)}, got {self.gas_model!r}")
        _check(self.radiation == "none", f"thermal.radiation must be 'none' (not modelled), got {self.radiation!r}")
        _check(self.walls in ("adiabatic", "temperature"),
               f"thermal.walls must be 'adiabatic' or 'temperature', got {self.walls!r}")
        for k in ("inlet_temperature_C", "tube_temperature_C", "wall_temperature_C"):
            _check(getattr(self, k) > -CELSIUS, f"thermal.{k} must be above -273.15 °C, got {getattr(self, k)}")
        for k in ("particle_conductivity_W_mK", "particle_heat_capacity_J_kgK", "steel_conductivity_W_mK",
                  "glass_conductivity_W_mK", "gas_min_gap_m", "gas_layer", "near_tube_mm"):
            _check(getattr(self, k) > 0, f"thermal.{k} must be > 0, got {getattr(self, k)}")
        _check(isinstance(self.interval_steps, int) and self.interval_steps >= 1,
               f"thermal.interval_steps must be an integer >= 1, got {self.interval_steps!r}")
        _check(isinstance(self.tube_conditions, list) and all(c in CONDITIONS for c in self.tube_conditions),
               f"thermal.tube_conditions must be a list of {list(CONDITIONS)}, got {self.tube_conditions!r}")
        _check(isinstance(self.tube_values, list)
               and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in self.tube_values),
               f"thermal.tube_values must be a list of numbers, got {self.tube_values!r}")

    def tube_conditions_for(self, n_tubes: int) -> list[tuple[str, float]]:
        """(condition, value in SI: K or W/m²) of each of ``n_tubes`` tubes."""
        for name in ("tube_conditions", "tube_values"):
            got = len(getattr(self, name))
            _check(got in (0, n_tubes), f"thermal.{name} has {got} entries; the geometry has {n_tubes} tubes")
        out = []
        for k in range(n_tubes):
            cond = self.tube_conditions[k] if self.tube_conditions else self.tube_condition
            if self.tube_values:
                v = float(self.tube_values[k])
            else:
                v = self.tube_temperature_C if cond == "temperature" else self.tube_heat_flux_W_m2
            if cond == "temperature":
                _check(v > -CELSIUS, f"thermal: tube {k} temperature {v} °C is below absolute zero")
                v += CELSIUS
            out.append((cond, v))
        return out


def thermal_model(cfg, g, wall_names: list[str]):
    """The engine's ThermalModel for run config ``cfg`` and exchanger geometry ``g`` (None when off)."""
    th = cfg.thermal
    if not th.enabled:
        return None
    from taichi_dem import Gas, ThermalModel, ThermalProperties, WallHeat

    p, mats = cfg.particles, cfg.materials
    props = [ThermalProperties("particle", th.particle_conductivity_W_mK, th.particle_heat_capacity_J_kgK,
                               p.youngs_modulus),
             ThermalProperties("steel", th.steel_conductivity_W_mK, 500.0, mats.steel.youngs_modulus),
             ThermalProperties("glass", th.glass_conductivity_W_mK, 800.0, mats.glass.youngs_modulus)]
    walls = []
    tubes = {f"tube{k}": c for k, c in enumerate(th.tube_conditions_for(len(g.tubes)))}
    for name in wall_names:
        if name in tubes:
            cond, v = tubes[name]
            walls.append(WallHeat(name, cond, v if cond != "adiabatic" else 0.0))
        elif th.walls == "temperature":
            walls.append(WallHeat(name, "temperature", th.wall_temperature_C + CELSIUS))
    return ThermalModel(props, walls=walls, contact=th.contact_model, gas_model=th.gas_model,
                        radiation=th.radiation, gas=Gas(min_gap=th.gas_min_gap_m, layer=th.gas_layer),
                        initial_temperature=th.inlet_temperature_C + CELSIUS, interval=th.interval_steps)


class ThermalSensors:
    """Heat duty and h per tube, outlet and bed temperatures, sampled with the run's sensors."""

    def __init__(self, sim, g, th: ThermalSection):
        self.sim, self.g, self.th = sim, g, th
        self.tube_names = [f"tube{k}" for k in range(len(g.tubes))]
        self.areas = [2 * np.pi * t.radius * g.depth for t in g.tubes]
        self.last_t = sim.time
        self.last_energy = self._energies()
        self.last_integrated = sim.heat.integrated_s  # the passes' time at the last sample [s]
        self.outlet: list[float] = []  # temperatures [K] of the particles discharged since the last sample
        self.outlet_all: list[float] = []
        self.t_in = th.inlet_temperature_C + CELSIUS
        self.c_p = th.particle_heat_capacity_J_kgK
        self.opened: tuple[float, float] | None = None  # (walls' heat [J], bed's heat rel. inlet [J]) at opening
        self.outflow_J = 0.0  # Σ m c (T − T_in) of the particles discharged since the opening

    def _bed_heat(self) -> float:
        # relative to the inlet temperature, at which every particle enters: insertions add nothing
        return self.sim.heat.heat_content() - self.t_in * self.c_p * self._bed_mass()

    def _bed_mass(self) -> float:
        s = self.sim.state()
        return float(np.sum(s["mass"][s["active"]].astype(np.float64)))

    def _walls_heat(self) -> float:
        return float(sum(w["energy_J"] for w in self.sim.heat.wall_report().values()))

    def on_open(self) -> None:
        """The outlet opens: the energy balance of the discharge starts here."""
        self.opened = (self._walls_heat(), self._bed_heat())
        self.outflow_J = 0.0

    def start_now(self) -> None:
        """The sensors start at the present state (a run that continues another's discharge, sweeps.start):
        the first duty is measured from now, and the energy balance too."""
        self.last_t, self.last_energy = self.sim.time, self._energies()
        self.last_integrated = self.sim.heat.integrated_s
        self.on_open()

    def state(self) -> dict:
        """What a checkpoint keeps of the sensors (plain JSON types)."""
        return {"last_t": self.last_t, "last_energy": self.last_energy.tolist(),
                "last_integrated": self.last_integrated, "outlet": self.outlet,
                "outlet_all": self.outlet_all, "opened": self.opened, "outflow_J": self.outflow_J}

    def restore(self, st: dict) -> None:
        self.last_t, self.last_energy = st["last_t"], np.array(st["last_energy"])
        self.last_integrated = st.get("last_integrated", self.sim.heat.integrated_s)
        self.outlet, self.outlet_all = list(st["outlet"]), list(st["outlet_all"])
        self.opened = None if st["opened"] is None else tuple(st["opened"])
        self.outflow_J = st["outflow_J"]

    def energy_balance(self) -> dict | None:
        """Heat from the walls since the opening = the bed's gain + the heat carried out (relative to the
        inlet temperature); the residual is round-off when the bookkeeping is right."""
        if self.opened is None:
            return None
        walls = self._walls_heat() - self.opened[0]
        gain = self._bed_heat() - self.opened[1]
        scale = max(abs(walls), abs(gain), abs(self.outflow_J), 1e-300)
        return {"walls_J": walls, "bed_gain_J": gain, "outflow_J": self.outflow_J,
                "residual_relative": (walls - gain - self.outflow_J) / scale}

    def _energies(self) -> np.ndarray:
        rep = self.sim.heat.wall_report()
        return np.array([rep[n]["energy_J"] for n in self.tube_names])

    def on_discharge(self, ids, mass) -> None:
        """Record the temperatures of the particles just discharged (their slots are not yet reused)."""
        t = self.sim.temperatures()[np.asarray(ids, int)]
        self.outflow_J += float(np.sum(np.asarray(mass, np.float64) * self.c_p * (t - self.t_in)))
        self.outlet += t.tolist()
        self.outlet_all += t.tolist()

    def row(self) -> dict:
        sim = self.sim
        t_now = sim.time
        energy = self._energies()
        # over the time the interval's heat passes integrated: over the interval itself, the duty would
        # step with the whole number of passes that fall in it; no pass in the interval: no rate
        covered = sim.heat.integrated_s - self.last_integrated
        duty = (energy - self.last_energy) / covered if covered > 0 else np.full(len(energy), np.nan)
        self.last_t, self.last_energy, self.last_integrated = t_now, energy, sim.heat.integrated_s
        s = sim.state()
        a = s["active"]
        temp = sim.temperatures()
        rep = sim.heat.wall_report()
        row = {"duty_W": float(np.sum(duty)) if len(duty) else 0.0}
        for k, tube in enumerate(self.g.tubes):
            name = self.tube_names[k]
            d = np.hypot(s["position"][:, 0] - tube.x, s["position"][:, 2] - tube.z) - tube.radius
            near = a & (d < 1e-3 * self.th.near_tube_mm)
            t_near = float(temp[near].mean()) if near.any() else np.nan
            t_wall = rep[name]["temperature_K"]
            row[f"duty_{name}_W"] = float(duty[k])
            dt_wall = t_wall - t_near
            row[f"h_{name}_W_m2K"] = (float(duty[k] / (self.areas[k] * dt_wall))
                                      if np.isfinite(t_near) and abs(dt_wall) > 1e-9 else np.nan)
            row[f"T_{name}_C"] = t_wall - CELSIUS
        row["T_bed_mean_C"] = float(temp[a].mean()) - CELSIUS if a.any() else np.nan
        out = np.array(self.outlet)
        row["T_out_mean_C"] = float(out.mean()) - CELSIUS if len(out) else np.nan
        row["T_out_std_C"] = float(out.std()) if len(out) > 1 else np.nan
        self.outlet = []
        return row

    def summary(self, rows: list[dict], window_start_s: float | None) -> dict:
        """Means over the discharge samples from ``window_start_s`` (the flow's steady window; None: the
        second half of the discharge), with their batch-means standard errors."""
        from sweeps.sensors import batch_mean

        dis = [r for r in rows if r["phase"] == "discharge"]
        if window_start_s is None and dis:
            window_start_s = dis[len(dis) // 2]["t_s"]
        sel = [r for r in dis if window_start_s is not None and r["t_s"] >= window_start_s]

        def stat(key):
            vals = [r[key] for r in sel if key in r and np.isfinite(r[key])]
            if len(vals) < 2:
                return {"mean": float(np.mean(vals)) if vals else None, "stderr": None, "samples": len(vals)}
            m, e, _ = batch_mean(vals)
            return {"mean": m, "stderr": e, "samples": len(vals)}

        out = np.array(self.outlet_all)
        duty = stat("duty_W")
        stagnant = stat("stagnant_fraction")
        score = (duty["mean"] / self.g.height * (1.0 - stagnant["mean"])
                 if duty["mean"] is not None and stagnant["mean"] is not None else None)
        tubes = {n: {"condition": c, "duty_W": stat(f"duty_{n}_W"), "h_W_m2K": stat(f"h_{n}_W_m2K"),
                     "surface_temperature_C": stat(f"T_{n}_C"), "area_m2": a}
                 for n, (c, _), a in zip(self.tube_names, self.th.tube_conditions_for(len(self.g.tubes)),
                                         self.areas, strict=True)}
        return {
            "window_start_s": window_start_s,
            "inlet_temperature_C": self.th.inlet_temperature_C,
            "duty_W": duty,
            "tubes": tubes,
            # duty per metre of rig height, weighted by the moving fraction of the bed (1 − stagnant)
            "design_score_W_m": score,
            "outlet_temperature_C": stat("T_out_mean_C"),
            "outlet_spread_C": stat("T_out_std_C"),
            "outlet_all": {"n": int(len(out)),
                           "mean_C": float(out.mean()) - CELSIUS if len(out) else None,
                           "std_C": float(out.std()) if len(out) > 1 else None,
                           "p10_C": float(np.percentile(out, 10)) - CELSIUS if len(out) else None,
                           "p90_C": float(np.percentile(out, 90)) - CELSIUS if len(out) else None},
            "bed_mean_temperature_C": stat("T_bed_mean_C"),
            "heat_passes": self.sim.heat.passes,
            "energy_balance": self.energy_balance(),
            "note": ("h from a run of a few simulated seconds is the short-contact-time value: the bed's "
                     "residence time at the tubes in a real unit is far longer"),
        }

    # ------------------------------------------------------------------ frames
    def scale_C(self) -> tuple[float, float]:
        """The fixed colour scale of temperature frames [°C]: inlet to the hottest fixed tube (or
        inlet + 50 K when no tube has a fixed temperature), so frames of a GIF compare."""
        lo = self.th.inlet_temperature_C
        if self.th.frame_max_C is not None:
            return (min(lo, self.th.frame_max_C), max(lo, self.th.frame_max_C) if self.th.frame_max_C != lo else lo + 1)
        fixed = [v - CELSIUS for c, v in self.th.tube_conditions_for(len(self.g.tubes)) if c == "temperature"]
        # inlet .. the hottest tube: frames of a GIF compare
        hi = max(fixed) if fixed else lo + 50.0
        return (min(lo, hi), max(lo, hi) if hi != lo else lo + 1.0)

    def recorder(self, front, side, tubes, segments_front, segments_side):
        from taichi_dem import render

        lo, hi = self.scale_C()
        return render.FrameRecorder(front, side, tubes=tubes, segments_front=segments_front,
                                    segments_side=segments_side, colorbar=(lo, hi, "temperature [°C]"))

    def colors(self, active) -> np.ndarray:
        from taichi_dem import render

        lo, hi = self.scale_C()
        return render.colors_by_value(self.sim.temperatures()[active] - CELSIUS, lo, hi)


def summary_lines(th: dict) -> list[str]:
    """Lines for the console: total duty, duty and h per tube, outlet temperature."""

    def fmt(stat, unit, digits=1):
        if not stat or stat.get("mean") is None:
            return "n/a"
        err = stat.get("stderr")
        return f"{stat['mean']:.{digits}f}" + (f" ± {err:.{digits}f}" if err is not None else "") + f" {unit}"

    out = [f"heat duty {fmt(th['duty_W'], 'W', 2)} (inlet {th['inlet_temperature_C']:g} °C)"]
    for name, t in th["tubes"].items():
        out.append(f"{name}: {fmt(t['duty_W'], 'W', 2)}, h {fmt(t['h_W_m2K'], 'W/m²K')}")
    out.append(f"outlet {fmt(th['outlet_temperature_C'], '°C', 2)}, spread (std) {fmt(th['outlet_spread_C'], 'K', 2)}")
    return out


#: sweep.csv columns of a thermal run (empty for a run without heat transfer)
SWEEP_COLUMNS = ["duty_W", "duty_err_W", "h_mean_W_m2K", "T_out_mean_C", "T_out_std_C", "design_score_W_m"]


def sweep_row(summary: dict) -> dict:
    """The thermal columns of a sweep row from a run's summary."""
    th = summary.get("thermal")
    if not th:
        return dict.fromkeys(SWEEP_COLUMNS, np.nan)
    hs = [t["h_W_m2K"]["mean"] for t in th["tubes"].values() if t["h_W_m2K"]["mean"] is not None]

    def val(x):
        return np.nan if x is None else x

    return {"duty_W": val(th["duty_W"]["mean"]), "duty_err_W": val(th["duty_W"]["stderr"]),
            "h_mean_W_m2K": float(np.mean(hs)) if hs else np.nan,
            "T_out_mean_C": val(th["outlet_all"]["mean_C"]), "T_out_std_C": val(th["outlet_all"]["std_C"]),
            "design_score_W_m": val(th.get("design_score_W_m"))}


def sweep_text(row: dict) -> str:
    """", duty … W, h … W/m²K, outlet … °C" for a sweep row of a thermal run; "" otherwise."""
    d = row.get("duty_W", np.nan)
    if d is None or not np.isfinite(d):
        return ""
    return f", duty {d:.2f} W, h {row['h_mean_W_m2K']:.0f} W/m²K, outlet {row['T_out_mean_C']:.2f} °C"
