"""The heat pass: conduction over the engine's pair lists and wall entries, then explicit Euler.

Every ``interval`` flow steps (``dt_h = interval × dt``), for each listed pair (i, j) and each
listed wall w of particle i::

    Q_ij = (G_c + G_g) (T_j − T_i)            G from the laws of :mod:`taichi_dem.thermal`
    Q_wi = (G_c + G_g) (T_w − T_i)            walls held at T_w (fixed temperature or fixed flux)
    T_i ← T_i + dt_h Σ Q / (m_i c_i)

Each pair's Q is added to i and subtracted from j in double precision, so with adiabatic walls the
bed's heat content Σ m c T changes by round-off only. A fixed-flux wall of power P = q A (q the
flux, A its area) is an isothermal surface whose temperature is found each pass from its current
contacts, ``T_w = (P + Σ G_k T_k) / Σ G_k``, so that they carry P (none when nothing is near it).
The pair lists hold every pair within the Verlet skin at the last build; gaps wider than that
(at most skin + the displacements since the build) are not seen by the gas-gap law.
"""

import numpy as np
import taichi as ti

from taichi_dem.errors import ConfigError, SimulationError
from taichi_dem.neighbors import WALL_KEY
from taichi_dem.thermal import get_law
from taichi_dem.thermal.model import WALL_MODES, ThermalModel, pair_row
from taichi_dem.thermal.pair_constants import heat_params_type

ADIABATIC, FIXED_T, FIXED_FLUX = (WALL_MODES.index(m) for m in WALL_MODES)  # wall_mode values


def wall_area(wall) -> float | None:
    """Surface area [m²] of a cylinder (its mantle) or a bounded plane; None for others."""
    from taichi_dem.walls.specs import Cylinder, Plane

    if isinstance(wall, Cylinder):
        return 2.0 * np.pi * wall.radius * wall.length
    if isinstance(wall, Plane) and wall.half_size is not None:
        return 4.0 * wall.half_size[0] * wall.half_size[1]
    return None


@ti.data_oriented
class HeatTransfer:
    """Temperatures of the particles and the heat pass of a simulation.

    Parameters
    ----------
    model : ThermalModel
    particles : ParticleState
    walls : WallSet
    materials : list of Material
        In the simulation's material-id order.
    wall_material : i32 field
        Material id of each wall, by wall id.
    """

    def __init__(self, model: ThermalModel, particles, walls, materials, wall_material):
        self.model = model
        self.particles = particles
        self.walls = walls
        self.wall_material = wall_material
        self.contact_law = get_law("contact", model.contact)
        self.gas_law = get_law("gas", model.gas_model)
        props = model.props_by_material(materials)
        n_mat = len(materials)
        cap = particles.capacity
        f64 = ti.f64
        self.temperature = ti.field(f64, shape=cap)
        self.rate = ti.field(f64, shape=cap)  # heat flow into each particle this pass [W]
        self.g_sum = ti.field(f64, shape=cap)  # Σ G of each particle this pass [W/K]
        self.heat_capacity = ti.field(f64, shape=n_mat)
        kind = heat_params_type()
        self.pair_heat = kind.field(shape=(n_mat, n_mat))
        self.wall_heat = kind.field(shape=(n_mat, n_mat))  # (particle material, wall material)
        for a in range(n_mat):
            self.heat_capacity[a] = props[a].heat_capacity
            for b in range(n_mat):
                self.pair_heat[a, b] = pair_row(materials[a], materials[b], props[a], props[b], model.gas, False)
                self.wall_heat[a, b] = pair_row(materials[a], materials[b], props[a], props[b], model.gas, True)
        nw = max(1, walls.count)
        self.wall_mode = ti.field(ti.i32, shape=nw)
        self.wall_temperature = ti.field(f64, shape=nw)  # surface temperature [K] (fixed, or found for flux)
        self.wall_power = ti.field(f64, shape=nw)  # imposed power of a flux wall [W]
        self.wall_rate = ti.field(f64, shape=nw)  # heat flow into the bed in the last pass [W]
        self.wall_energy = ti.field(f64, shape=nw)  # heat into the bed since the start [J]
        self.wall_g = ti.field(f64, shape=nw)
        self.wall_gt = ti.field(f64, shape=nw)
        self.unstable = ti.field(ti.i32, shape=())
        by_name = {n: k for k, n in enumerate(walls.names)}
        for w in model.walls:
            if w.wall not in by_name:
                raise ConfigError(f"WallHeat({w.wall!r}): no wall of that name; walls: {walls.names}")
            k = by_name[w.wall]
            self.wall_mode[k] = WALL_MODES.index(w.mode)
            if w.mode == "temperature":
                self.wall_temperature[k] = w.value
            elif w.mode == "flux":
                area = wall_area(walls.ordered[k])
                if area is None:
                    raise ConfigError(f"WallHeat({w.wall!r}): a fixed flux needs a wall of finite area "
                                          "(a cylinder or a bounded plane)")
                self.wall_power[k] = w.value * area
        self.any_flux = any(w.mode == "flux" for w in model.walls)
        self.passes = 0
        # simulated time the passes have integrated so far [s] (the time base of a heat rate)
        self.integrated_s = 0.0

    # ------------------------------------------------------------------ geometry
    @ti.func
    def wall_overlap(self, wid, pos, r):
        """Overlap δ (negative: minus the gap) of particle (pos, r) with wall ``wid``."""
        delta, _ = self.walls.gap(wid, pos, r)
        return ti.cast(delta, ti.f64)

    @ti.func
    def wall_conductance(self, i, wid, t_i):
        """(G [W/K], wall temperature) of particle i at wall ``wid``; G = 0 at an adiabatic wall."""
        state = self.particles
        g = ti.cast(0.0, ti.f64)
        t_w = self.wall_temperature[wid]
        if self.wall_mode[wid] != ADIABATIC:
            r = ti.cast(state.radius[i], ti.f64)
            delta = self.wall_overlap(wid, state.pos[i], state.radius[i])
            p = self.wall_heat[state.material[i], self.wall_material[wid]]
            g = self.contact_law(delta, r, p) + self.gas_law(-delta, r, 1.0, 0.5 * (t_i + t_w), p)
        return g, t_w

    # ------------------------------------------------------------------ kernels
    @ti.kernel
    def _flux_sums(self, n: ti.i32, pool: ti.template()):
        state = self.particles
        for i in range(n):
            if state.active[i] == 1:
                t_i = self.temperature[i]
                e = pool.start[i]
                row_end = pool.start[i + 1]
                while e < row_end and pool.key[e] < 0:
                    wid = pool.key[e] + WALL_KEY
                    if self.wall_mode[wid] == FIXED_FLUX:
                        g, _ = self.wall_conductance(i, wid, t_i)
                        self.wall_g[wid] += g
                        self.wall_gt[wid] += g * t_i
                    e += 1

    @ti.kernel
    def _flux_temperatures(self, nw: ti.i32):
        for w in range(nw):
            if self.wall_mode[w] == FIXED_FLUX:
                if self.wall_g[w] > 0.0:
                    self.wall_temperature[w] = (self.wall_power[w] + self.wall_gt[w]) / self.wall_g[w]
                else:
                    self.wall_temperature[w] = 0.0  # nothing to heat: G = 0 below, no power passes
            self.wall_g[w] = 0.0
            self.wall_gt[w] = 0.0

    @ti.kernel
    def _exchange(self, n: ti.i32, pool: ti.template()):
        state = self.particles
        for i in range(n):
            if state.active[i] == 1:
                t_i = self.temperature[i]
                pos_i = state.pos[i]
                r_i = ti.cast(state.radius[i], ti.f64)
                mat_i = state.material[i]
                q_i = ti.cast(0.0, ti.f64)
                g_i = ti.cast(0.0, ti.f64)
                for e in range(pool.start[i], pool.start[i + 1]):
                    key = pool.key[e]
                    if key < 0:
                        wid = key + WALL_KEY
                        g, t_w = self.wall_conductance(i, wid, t_i)
                        if g > 0.0:
                            q = g * (t_w - t_i)
                            q_i += q
                            g_i += g
                            self.wall_rate[wid] += q
                    elif state.active[key] == 1:
                        j = key
                        r_j = ti.cast(state.radius[j], ti.f64)
                        dist = ti.cast((state.pos[j] - pos_i).norm(), ti.f64)
                        delta = r_i + r_j - dist
                        r_star = r_i * r_j / (r_i + r_j)
                        t_j = self.temperature[j]
                        p = self.pair_heat[mat_i, state.material[j]]
                        g = self.contact_law(delta, r_star, p) + self.gas_law(
                            -delta, 2.0 * r_star, 2.0, 0.5 * (t_i + t_j), p)
                        if g > 0.0:
                            q = g * (t_j - t_i)
                            q_i += q
                            g_i += g
                            self.rate[j] -= q
                            self.g_sum[j] += g
                self.rate[i] += q_i
                self.g_sum[i] += g_i

    @ti.kernel
    def _integrate(self, n: ti.i32, nw: ti.i32, dt_h: ti.f64):
        state = self.particles
        for i in range(n):
            if state.active[i] == 1:
                mc = ti.cast(state.mass[i], ti.f64) * self.heat_capacity[state.material[i]]
                self.temperature[i] += dt_h * self.rate[i] / mc
                if dt_h * self.g_sum[i] > mc:
                    ti.atomic_max(self.unstable[None], 1)
            self.rate[i] = 0.0
            self.g_sum[i] = 0.0
        for w in range(nw):
            self.wall_energy[w] += dt_h * self.wall_rate[w]

    @ti.kernel
    def _clear_wall_rate(self, nw: ti.i32):
        for w in range(nw):
            self.wall_rate[w] = 0.0

    @ti.kernel
    def _set(self, idx: ti.types.ndarray(), value: ti.types.ndarray()):
        for k in range(idx.shape[0]):
            self.temperature[idx[k]] = value[k]

    # ------------------------------------------------------------------ host
    def update(self, pool, dt_h: float) -> None:
        """One heat pass over ``dt_h`` seconds with the current positions and lists."""
        n = self.particles.high
        nw = max(1, self.walls.count)
        if self.any_flux:
            self._flux_sums(n, pool)
            self._flux_temperatures(nw)
        self._clear_wall_rate(nw)
        self._exchange(n, pool)
        self._integrate(n, nw, dt_h)
        self.passes += 1
        self.integrated_s += dt_h
        if int(self.unstable[None]):
            raise SimulationError(
                f"the heat pass over dt_h = {dt_h:.4g} s is unstable (dt_h ΣG > m c for a particle); "
                f"lower ThermalModel.interval (now {self.model.interval} steps)")

    def set_temperature(self, idx, value) -> None:
        """Temperature [K] of the particles in slots ``idx`` (one value or one each)."""
        idx = np.asarray(idx, np.int32).reshape(-1)
        val = np.broadcast_to(np.asarray(value, np.float64), idx.shape).copy()
        if not np.all(val > 0):
            raise ConfigError("particle temperatures must be > 0 K")
        if len(idx):
            self._set(idx, val)

    def temperatures(self) -> np.ndarray:
        """Temperature [K] per slot (meaningful where active)."""
        return self.temperature.to_numpy()

    def heat_content(self) -> float:
        """Σ m c T over the active particles [J] (float64)."""
        s = self.particles
        a = s.active.to_numpy().astype(bool)
        mc = s.mass.to_numpy().astype(np.float64) * self.heat_capacity.to_numpy()[s.material.to_numpy()]
        return float(np.sum(mc[a] * self.temperature.to_numpy()[a]))

    def wall_report(self) -> dict[str, dict[str, float]]:
        """Per named wall: mode, surface temperature [K], heat flow in the last pass [W] and the heat
        passed since the start [J] (positive: into the bed)."""
        out = {}
        modes, temp = self.wall_mode.to_numpy(), self.wall_temperature.to_numpy()
        rate, energy = self.wall_rate.to_numpy(), self.wall_energy.to_numpy()
        for k, name in enumerate(self.walls.names):
            out[name] = {"mode": WALL_MODES[modes[k]], "temperature_K": float(temp[k]),
                         "rate_W": float(rate[k]), "energy_J": float(energy[k])}
        return out

    def permute(self, perm: np.ndarray) -> None:
        """Slot k takes the temperature of slot perm[k] (after a renumbering of the particles)."""
        self.temperature.from_numpy(self.temperature.to_numpy()[perm])

    def state_arrays(self) -> dict[str, np.ndarray]:
        return {"thermal_temperature": self.temperature.to_numpy(),
                "thermal_wall_energy": self.wall_energy.to_numpy(),
                "thermal_wall_temperature": self.wall_temperature.to_numpy(),
                "thermal_integrated_s": np.array(self.integrated_s)}

    def load_arrays(self, arrays: dict) -> None:
        self.temperature.from_numpy(np.asarray(arrays["thermal_temperature"], np.float64))
        self.wall_energy.from_numpy(np.asarray(arrays["thermal_wall_energy"], np.float64))
        self.integrated_s = float(arrays.get("thermal_integrated_s", 0.0))
        wt = np.asarray(arrays["thermal_wall_temperature"], np.float64)
        modes = self.wall_mode.to_numpy()
        cur = self.wall_temperature.to_numpy()
        cur[modes == FIXED_FLUX] = wt[modes == FIXED_FLUX]  # fixed ones stay as configured
        self.wall_temperature.from_numpy(cur)
