"""Virtual experiments: DEM simulations that predict the observables of a measurement set.

Every experiment has the signature ``run_<name>(model, setup, size="full", seed=0, arch="cpu") -> dict[str, float]``:

* ``model``: contact parameters in the shape of :class:`sweeps.config.ModelConfig` (missing keys take its
  defaults)::

      {"stiffness_scale": 1e-4, "rolling_model": "epsd",
       "particle_particle": {"restitution": 0.5, "friction": 0.268, "rolling_friction": 0.001,
                             "rolling_damping": 0.3},
       "particle_steel": {...}, "particle_glass": {...}}

* ``setup``: the apparatus and particles (``MeasurementSet.apparatus()``), the experiment's setup parameters
  (:data:`sweeps.studies.data.SETUP_KEYS`, units in the key suffix) and optionally ``observables``: the requests of
  :meth:`sweeps.studies.data.MeasurementSet.runs` (``{"name", "quantity", ...}``). Missing parameters take the seed
  study's values.
* ``arch``: the Taichi backend of its Simulation (``cpu``, ``cuda``, ...; :func:`with_arch` binds it for a whole
  validation, calibration or diagnosis).
* ``size``: ``"full"`` (the real apparatus) or ``"small"`` (a reduced version for tests; each function says
  what it reduces and how that biases the result).
* returns: observable name -> predicted value in SI (kg/s, m/s downward positive, kg/m3, rad, s). Without
  ``observables`` in the setup each experiment returns its default names (listed in its docstring).

Stiffness is reduced (``stiffness_scale``, default E x 1e-4) for speed: every predicted quantity here is a
rigid-body or quasi-static one that must not depend on it. :data:`EXPERIMENTS` maps the names used in
measurement sets to the functions. Taichi is imported lazily and not reset between experiments: a Simulation
of a shape made before in the process borrows its arrays and compiled kernels (:mod:`taichi_dem.engine`; same
bits as a new one), so a design's repeated runs pay Taichi's front end once.
"""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

import numpy as np

from sweeps.dem_setup import materials_and_interactions, settle
from sweeps.studies import fills

G = 9.81


# ---------------------------------------------------------------------------------------------- helpers
def _model(model: dict | None):
    from sweeps.config import ModelConfig, from_dict

    return from_dict(ModelConfig, dict(model or {}), "model")


def _particles(setup: dict):
    from sweeps.config import ParticlesConfig

    p = dict(setup.get("particles", {}))
    keep = {k: float(p[k]) for k in ("diameter_mm", "size_spread", "density", "youngs_modulus", "poisson")
            if k in p}
    if "size_distribution" in p:
        keep["size_distribution"] = str(p["size_distribution"])
    for k in ("psd_diameters_mm", "psd_number_fractions"):
        if k in p:
            keep[k] = tuple(float(x) for x in p[k])
    return ParticlesConfig(**keep)


def _materials(setup: dict):
    """The wall materials of the apparatus (``setup["materials"]``: steel / glass moduli), else the defaults."""
    import dataclasses

    from sweeps.config import MaterialsConfig, from_dict

    given = dict(setup.get("materials") or {})
    base = dataclasses.asdict(MaterialsConfig())
    return from_dict(MaterialsConfig, {k: {**base[k], **dict(v)} for k, v in given.items()}, "materials")


def _radii(pc, n: int, rng) -> np.ndarray | float:
    """Particle radii from the distribution (:meth:`sweeps.config.ParticlesConfig.draw_radii`), or the
    scalar r of a monosized set."""
    if pc.size_distribution == "discrete" or pc.size_spread > 0:
        return pc.draw_radii(n, rng)
    return pc.radius


def _named(setup: dict, values: dict[str, float], defaults: dict[str, str]) -> dict[str, float]:
    """Map the computed quantities onto the requested observable names (or the default names)."""
    reqs = setup.get("observables")
    if not reqs:
        return {name: values[q] for name, q in defaults.items()}
    out = {}
    for r in reqs:
        if r["quantity"] not in values:
            raise ValueError(f"observable {r['name']!r}: this experiment cannot predict a {r['quantity']}; "
                             f"it predicts {sorted(values)}")
        out[r["name"]] = values[r["quantity"]]
    return out


def _check_size(size: str) -> None:
    if size not in ("full", "small"):
        raise ValueError(f"size must be 'full' or 'small', got {size!r}")


def _top_surface(pos, d, r_max):
    """(r, z_top) of surface cells: particles binned in polar cells of about d x 2d, highest centre per cell."""
    r = np.hypot(pos[:, 0], pos[:, 1])
    ang = np.arctan2(pos[:, 1], pos[:, 0])
    out_r, out_z = [], []
    for k in range(int(math.ceil(r_max / d))):
        ring = (r >= k * d) & (r < (k + 1) * d)
        if not ring.any():
            continue
        n_sec = max(1, int(2 * math.pi * (k + 0.5) * d / (2 * d)))
        sec = np.floor((ang[ring] + math.pi) / (2 * math.pi) * n_sec).astype(int)
        zr, rr = pos[ring, 2], r[ring]
        for s in np.unique(sec):
            j = np.argmax(np.where(sec == s, zr, -np.inf))
            out_r.append(rr[j])
            out_z.append(zr[j])
    return np.array(out_r), np.array(out_z)


# ---------------------------------------------------------------------------------------------- rolling
def v_groove_acceleration(theta: float, mu_r: float = 0.0, flange_angle: float = math.pi / 2) -> float:
    """Rigid-body acceleration [m/s²] of a solid sphere rolling down a V groove (see :func:`run_rolling`)."""
    beta = 0.5 * (math.pi - flange_angle)  # angle of each contact normal from the vertical
    return G * (math.sin(theta) - mu_r * math.cos(theta) / math.cos(beta)) / (1 + 0.4 / math.cos(beta) ** 2)


def mu_r_from_rolling_time(t: float, length: float, theta: float, flange_angle: float = math.pi / 2) -> float:
    """Rolling-resistance coefficient μr that makes a sphere roll ``length`` in ``t`` from rest (V groove)."""
    beta = 0.5 * (math.pi - flange_angle)
    a = 2 * length / t**2
    return (math.sin(theta) - a * (1 + 0.4 / math.cos(beta) ** 2) / G) * math.cos(beta) / math.cos(theta)


def run_rolling(model: dict, setup: dict, size: str = "full", seed: int = 0,
                arch: str = "cpu") -> dict[str, float]:
    """Time for one sphere released from rest to roll the length of an inclined angle-iron bar.

    Apparatus: an angle iron is a V of two plane walls (``flange_angle_deg``, 90°, opening upward) along x,
    of ``bar_material`` (steel). The sphere touches both flanges. The bar's inclination θ (``angle_deg``) is
    applied by tilting gravity, g = g (sin θ, 0, −cos θ), not the walls. The sphere starts at the static
    Hertz overlap of each flange (no bounce). ``seed`` is unused (deterministic).

    Theory (rigid body, no slip). With β = (π − flange angle)/2 the contact normals make β with the vertical
    (45° for a 90° V). Each contact carries F_n = m g cos θ / (2 cos β). Rolling about the horizontal axis
    through the centre, the contact points lie r_eff = R cos β from the axis, so v = ω R cos β (the sphere
    rolls on a smaller radius and turns faster than on a flat). Each contact's rolling torque μr R F_n acts
    along the rolling part of ω (ω minus its component along n), whose horizontal part is cos β of it; the two
    contacts give M_r = 2 μr R F_n cos β = μr R m g cos θ about the rolling axis. Then

        m a = m g sin θ − F_t,   I a / r_eff = F_t r_eff − M_r,   I = 2/5 m R²

        a = g (sin θ − μr cos θ / cos β) / (1 + I / (m r_eff²)) = g (sin θ − √2 μr cos θ) / 1.8   (β = 45°)

    and the time to roll L from rest is t = √(2 L / a) (:func:`v_groove_acceleration`). Note the √2: in a
    90° V the rolling resistance is √2 times more effective than on a flat plate (a = 5/7 g (sin θ − μr cos θ)),
    and 1.8 replaces 1.4.

    Seed rig: L = 1.319 m, θ = 2.7°, t = 11.60 s ⇒ a = 2L/t² = 0.0196 m/s². Without rolling resistance the
    theory gives a = 0.257 m/s², t = 3.21 s; μr = 0.001 (the paper's value) gives t = 3.26 s. The measured
    time needs μr = 0.0308 (:func:`mu_r_from_rolling_time`): the paper's μ_R = a / (2 g cos θ) = 0.0010 is the
    kinematic acceleration divided by 2g, not a rolling-resistance coefficient. Because a ∝ sin θ − √2 μr cos θ
    is a small difference, ±0.1° on the angle moves the inferred μr by ±0.0012, ±0.3 s on t by ±0.0001.

    Measurement: x(t) of the centre is sampled every ~2 ms and fitted by x0 + v0 t + a t²/2 after the first
    20 % of the run (an EPSD rolling spring loads at the start). ``size="full"`` rolls the whole bar and
    interpolates the time at x = L. ``size="small"`` rolls min(L, 0.1 m) and extrapolates with the fitted
    (constant) acceleration, t = √(2 L / a); exact for a constant acceleration from rest, which the rigid-body
    theory gives and the test checks. If the sphere does not start rolling (tan θ ≤ √2 μr with EPSD) the time
    is ``inf``.

    Default names: ``rolling_time`` [s], ``rolling_acceleration`` [m/s²].
    """
    _check_size(size)
    from taichi_dem import Plane, Simulation
    from taichi_dem.materials import effective_youngs

    mc, pc = _model(model), _particles(setup)
    length = float(setup.get("bar_length_mm", 1319.0)) * 1e-3
    theta = math.radians(float(setup.get("angle_deg", 2.7)))
    flange = math.radians(float(setup.get("flange_angle_deg", 90.0)))
    bar = setup.get("bar_material", "steel")
    beta = 0.5 * (math.pi - flange)
    r = pc.radius
    mats, inter = materials_and_interactions(pc, _materials(setup), mc)
    walls = [Plane((0, 0, 0), (0, math.sin(beta), math.cos(beta)), bar, name="flange_left"),
             Plane((0, 0, 0), (0, -math.sin(beta), math.cos(beta)), bar, name="flange_right")]
    sim = Simulation(mats, inter, walls=walls, gravity=(G * math.sin(theta), 0.0, -G * math.cos(theta)),
                     capacity=1, precision="f64", arch=arch, rolling_model=mc.rolling_model)
    m = pc.density * 4 / 3 * math.pi * r**3
    pm = next(x for x in mats if x.name == "particle")
    wm = next(x for x in mats if x.name == bar)
    fn = m * G * math.cos(theta) / (2 * math.cos(beta))
    delta = (fn / (4 / 3 * effective_youngs(pm, wm) * math.sqrt(r))) ** (2 / 3)
    sim.add_particles([[0.0, 0.0, (r - delta) / math.cos(beta)]], r, "particle")

    target = length if size == "full" else min(length, 0.1)
    a_free = v_groove_acceleration(theta, 0.0, flange)
    t_cap = 30 * math.sqrt(2 * target / a_free) if a_free > 0 else 10.0
    ts, xs = _roll(sim, target, t_cap)
    t, x = np.array(ts), np.array(xs)
    if x[-1] < target:
        values = {"rolling_time": math.inf, "rolling_acceleration": 0.0}
    else:
        keep = t > 0.2 * t[-1]
        a = 2 * np.polyfit(t[keep], x[keep], 2)[0]
        if size == "full":
            k = int(np.searchsorted(x, length))
            t_roll = float(np.interp(length, x[k - 1:k + 1], t[k - 1:k + 1]))
        else:
            t_roll = math.sqrt(2 * length / a) if a > 0 else math.inf
        values = {"rolling_time": t_roll, "rolling_acceleration": float(a)}
    return _named(setup, values, {"rolling_time": "rolling_time", "rolling_acceleration": "rolling_acceleration"})


#: the rolling sphere's x is sampled every this much simulated time [s]
ROLL_SAMPLE_S = 0.002
#: samples taken per call of Simulation.run (a call ends with the state checks; the samples come from its
#: callback, so the samples, and the time at each, are those of one call per sample)
ROLL_SAMPLES_PER_RUN = 50


def _roll(sim, target: float, t_cap: float) -> tuple[list[float], list[float]]:
    """Times and x of the centre, every :data:`ROLL_SAMPLE_S`, from t = 0 until x reaches ``target``, the time
    ``t_cap``, or the sphere stops rolling (after 0.5 s, x moved under 1 µm over the second half of the samples).

    One ``run`` call per sample made every sample pay the call and its checks, several times the steps of
    one sphere: here a call takes :data:`ROLL_SAMPLES_PER_RUN` samples from its callback, and the samples are
    then read in order against the same stopping rules (those past the stop are dropped). The simulated time
    depends on the step count alone, so the samples are the same bits as one call per sample."""
    sim.prepare()  # dt fixed
    every = max(1, int(round(ROLL_SAMPLE_S / sim.dt)))
    ts, xs = [0.0], [0.0]
    taken: list[tuple[float, float]] = []

    def sample(s):
        taken.append((s.time, float(s.particles.pos[0][0])))

    while xs[-1] < target and ts[-1] < t_cap:
        taken.clear()
        sim.run(steps=every * ROLL_SAMPLES_PER_RUN, callback=sample, callback_interval=every)
        for t, x in taken:
            if not (xs[-1] < target and ts[-1] < t_cap):
                return ts, xs
            ts.append(t)
            xs.append(x)
            if ts[-1] > 0.5 and xs[-1] - xs[len(xs) // 2] < 1e-6:  # not rolling
                return ts, xs
    return ts, xs


# ---------------------------------------------------------------------------------------------- beaker
def _lattice_in_cylinder(radius_free, z0, z1, spacing, rng, jitter):
    xs = np.arange(-radius_free, radius_free + 1e-12, spacing)
    zs = np.arange(z0, z1, spacing)
    x, y, z = (a.ravel() for a in np.meshgrid(xs, xs, zs, indexing="ij"))
    pts = np.stack([x, y, z], 1) + jitter * rng.uniform(-1, 1, (len(x), 3))
    return pts[np.hypot(pts[:, 0], pts[:, 1]) <= radius_free]


def run_beaker(model: dict, setup: dict, size: str = "full", seed: int = 0,
               arch: str = "cpu") -> dict[str, float]:
    """Bulk density of the particles poured into a cylindrical beaker (the seed study's bulk-density test).

    Procedure: a glass (``beaker_material``) cylindrical container (``Cylinder(inside=True)``) on a floor
    plane is filled with a jittered loose lattice (spacing 1.1 d, lateral and vertical jitter 0.1 d, random
    downward speed up to 0.3 m/s) tall enough that the settled bed stands above the fill level; the particles
    fall and settle until the mean kinetic energy is below 1e-9 J per particle (at least 0.3 s). The bed is
    then struck off like reading the mark: the surface height z_s is the median of the highest centres in
    polar cells of ~d × 2d, and the packing fraction is counted over the whole cross-section, floor and
    wall layers included as in the real beaker, up to z_cut = z_s − 1.5 d:

        φ = Σ_{z_i < z_cut} (4/3) π R³ / (π R_b² z_cut),   ρ_bulk = φ ρ_p

    (centre counting: the cut plane passes through particles and is unbiased on average). The particle
    density of the virtual test is the model's input ρ_p (its solid volume is exact).

    Sizes: ``full`` — a 500 ml low-form beaker, ASSUMED 85 mm in diameter (filled to 500 ml: 88 mm), about
    9,000 particles. ``small`` — a beaker 10 d wide filled to 10 d (about 1,100 particles poured). The wall
    layer (the first half diameter at the glass is nearly empty) and the floor layer take a larger share of a
    narrow beaker, so its packing is lower than the full beaker's by roughly 3 (R/R_b) × (1 − φ_wall/φ)
    ≈ 0.02–0.03; random loose-to-close packing of monosized spheres is 0.55–0.64.

    Default names: ``packing_fraction`` [1], ``bulk_density`` [kg/m³], ``particle_density`` [kg/m³] and, for
    diagnosis, ``packing_fraction_core`` (centres more than 1.5 d from the wall and the floor).
    """
    _check_size(size)
    from taichi_dem import Cylinder, Plane, Simulation

    mc, pc = _model(model), _particles(setup)
    rng = np.random.default_rng(seed)
    d = 2 * pc.radius
    mat = setup.get("beaker_material", "glass")
    if size == "full":
        rb = 0.5 * float(setup.get("beaker_diameter_mm", 85.0)) * 1e-3
        level = float(setup.get("volume_ml", 500.0)) * 1e-6 / (math.pi * rb**2)
    else:
        rb, level = 5 * d, 10 * d
    r_max = pc.r_max
    spacing = 2.2 * r_max
    z_fill = (level + 3 * d) * 0.62 / ((math.pi / 6) / (spacing / d) ** 3)
    # jitter under half the lattice gap: two neighbours never start overlapping (a ±0.1 d jitter at a
    # 0.1 d gap let them start 10 % of d into each other, and the repulsion launched particles out of the
    # domain of a full-size beaker)
    pts = _lattice_in_cylinder(rb - 1.15 * r_max, 1.1 * r_max, z_fill, spacing, rng, 0.45 * (spacing - 2 * r_max))
    height = z_fill + 4 * d
    mats, inter = materials_and_interactions(pc, _materials(setup), mc)
    walls = [Plane((0, 0, 0), (0, 0, 1), mat, name="floor"),
             Cylinder((0, 0, 0.5 * height), (0, 0, 1), rb, height, mat, name="beaker", inside=True)]
    sim = Simulation(mats, inter, walls=walls, gravity=(0, 0, -G), capacity=len(pts), precision="f32", arch=arch,
                     rolling_model=mc.rolling_model, execution="serial" if len(pts) <= 3000 else "auto",
                     domain=((-rb - d, -rb - d, -d), (rb + d, rb + d, height + 2 * d)))
    vel = np.zeros_like(pts)
    vel[:, 2] = -0.3 * rng.uniform(0, 1, len(pts))
    rad = _radii(pc, len(pts), rng)
    sim.add_particles(pts, rad, "particle", velocity=vel)
    settle(lambda d: sim.run(duration=d), sim, 1e-9, 0.3, 3.0, 0.05)  # still after 0.3 s, at most 3 s
    s = sim.state()
    pos = s["position"][s["active"]]
    rr, zz = _top_surface(pos, d, rb)
    z_cut = float(np.median(zz)) - 1.5 * d
    v_all = (4 / 3) * math.pi * np.broadcast_to(np.asarray(rad, float), (len(pts),))[s["active"]] ** 3
    phi = float(np.sum(v_all[pos[:, 2] < z_cut]) / (math.pi * rb**2 * z_cut))
    rc = rb - 1.5 * d  # core: away from the wall and floor layers, for diagnosis
    core = (np.hypot(pos[:, 0], pos[:, 1]) < rc) & (pos[:, 2] > 1.5 * d) & (pos[:, 2] < z_cut)
    phi_core = float(np.sum(v_all[core]) / (math.pi * rc**2 * (z_cut - 1.5 * d)))
    values = {"packing_fraction": phi, "bulk_density": phi * pc.density, "particle_density": pc.density,
              "packing_fraction_core": phi_core}
    return _named(setup, values, {k: k for k in values})


# ---------------------------------------------------------------------------------------------- repose
def run_repose(model: dict, setup: dict, size: str = "full", seed: int = 0,
               arch: str = "cpu") -> dict[str, float]:
    """Angle of repose of a pile poured centrally into a confined cylindrical pot.

    The seed study measured 15° "on a pile confined in a cylindrical pot (the spheres would not pile
    freely)": on a free flat base, monosized spheres with little rolling resistance roll away and no heap
    forms. Here a cylindrical pot (``Cylinder(inside=True)`` of ``pot_material``, steel, on a floor plane of the
    same material) confines the base of the pile. Procedure:

    1. a base layer: a jittered lattice of about 2.5 d settled height is dropped over the whole floor;
    2. pouring: batches of particles (a disc of radius 2.5 d, two lattice layers, 0.5 m/s downward, as the
       paper's injection) are inserted 3 d above the current top of the centre every 0.04 s, until
       ``particles_poured`` (default: the base plus a cone of 25° over the pot) are in; batches that would
       overlap a particle are thinned;
    3. settling until the mean kinetic energy is below 1e-9 J per particle (at least 0.3 s).

    Measurement: the free surface is the highest centre in polar cells of about d × 2d; a straight line
    z = z0 − r tan α is fitted (least squares) to the surface cells between r = 3 d (outside the pouring
    spot) and R_pot − 1.5 d (outside the wall layer). The angle α is returned in radians. Heaps of a few
    particle layers are rough: the fit's standard error is of the order of a degree.

    Sizes: ``full`` — pot ``pot_diameter_mm`` (not given by the study; default 30 d = 120 mm), about 3,500
    particles. ``small`` — a pot of 16 d (64 mm), about 900 particles; the wall supports a larger part of a
    narrow pile, which raises the angle (Zhou et al. 2002: the angle falls as the container widens).

    Default name: ``repose_angle`` [rad].
    """
    _check_size(size)
    from taichi_dem import Cylinder, Plane, Simulation

    mc, pc = _model(model), _particles(setup)
    rng = np.random.default_rng(seed)
    d, r = 2 * pc.radius, pc.radius
    mat = setup.get("pot_material", "steel")
    rp = 0.5 * float(setup.get("pot_diameter_mm", 30 * d * 1e3)) * 1e-3 if size == "full" else 8 * d
    v_p = 4 / 3 * math.pi * r**3
    base_h = 2.5 * d
    cone_h = rp * math.tan(math.radians(25.0))
    n_total = int(setup.get("particles_poured", 0.6 * math.pi * rp**2 * (base_h + cone_h / 3) / v_p))
    height = base_h + cone_h + 12 * d
    mats, inter = materials_and_interactions(pc, _materials(setup), mc)
    walls = [Plane((0, 0, 0), (0, 0, 1), mat, name="floor"),
             Cylinder((0, 0, 0.5 * height), (0, 0, 1), rp, height, mat, name="pot", inside=True)]
    cap = n_total + 200
    sim = Simulation(mats, inter, walls=walls, gravity=(0, 0, -G), capacity=cap, precision="f32", arch=arch,
                     rolling_model=mc.rolling_model, execution="serial" if cap <= 3000 else "auto",
                     domain=((-rp - d, -rp - d, -d), (rp + d, rp + d, height + 4 * d)))
    base = _lattice_in_cylinder(rp - 1.15 * r, 1.1 * r, base_h * 0.6 / 0.39, 1.1 * d, rng, 0.1 * d)
    base = base[:n_total]
    sim.add_particles(base, r, "particle")
    n_in = len(base)
    batch = _lattice_in_cylinder(2.5 * d, 0.0, 2.2 * d, 1.1 * d, rng, 0.0)
    while n_in < n_total:
        sim.run(duration=0.04)
        s = sim.state()
        pos = s["position"][s["active"]]
        centre = np.hypot(pos[:, 0], pos[:, 1]) < 3.5 * d
        z_top = float(pos[centre, 2].max()) if centre.any() else 0.0
        cand = batch + np.array([0.0, 0.0, z_top + 3 * d]) + 0.05 * d * rng.uniform(-1, 1, batch.shape)
        near = pos[pos[:, 2] > z_top]
        if len(near):
            dmin = np.min(np.linalg.norm(cand[:, None, :] - near[None, :, :], axis=2), axis=1)
            cand = cand[dmin > 1.02 * d]
        cand = cand[: n_total - n_in]
        if len(cand):
            sim.add_particles(cand, r, "particle", velocity=np.tile([0.0, 0.0, -0.5], (len(cand), 1)))
            n_in += len(cand)
        if cand[:, 2].max(initial=0.0) > height - 2 * d:
            break  # the pot is full
    settle(lambda d: sim.run(duration=d), sim, 1e-9, 0.3, 3.0, 0.05)  # still after 0.3 s, at most 3 s
    s = sim.state()
    pos = s["position"][s["active"]]
    rr, zz = _top_surface(pos, d, rp)
    sel = (rr >= 3 * d) & (rr <= rp - 1.5 * d)
    slope = np.polyfit(rr[sel], zz[sel], 1)[0]
    values = {"repose_angle": float(math.atan(max(-slope, 0.0)))}
    return _named(setup, values, {"repose_angle": "repose_angle"})


# ---------------------------------------------------------------------------------------------- discharge
def _geometry_arg(geom, out: Path) -> str:
    """A preset name as it is; a geometry block written to ``out/geometry.toml`` (mm keys)."""
    if isinstance(geom, str):
        return geom
    lines, tubes = [], []
    for k, v in geom.items():
        if k == "tubes":
            tubes = list(v)
        else:
            lines.append(f"{k} = {v!r}" if not isinstance(v, str) else f'{k} = "{v}"')
    for t in tubes:
        lines += ["", "[[tubes]]"] + [f"{k} = {float(x)!r}" for k, x in dict(t).items()]
    p = out / "geometry.toml"
    p.write_text("\n".join(lines) + "\n")
    return str(p)


def _preset_outlet_mm(geom: str) -> float:
    """The nominal outlet width [mm] of a geometry preset name or geometry file."""
    from sweeps.config import read_toml

    p = Path(geom)
    if not p.suffix:
        p = Path(__file__).resolve().parents[2] / "assets" / "exchanger" / f"{geom}.toml"
    return float(read_toml(p, ValueError, "geometry file")["outlet_width_mm"])


def _run_geometry_file(setup: dict, geom: str) -> Path | None:
    """The geometry file a discharge wrote into its own folder (from a geometry block), or None."""
    return Path(geom) if isinstance(setup.get("geometry"), dict) else None


def _geometry_text(geom: str) -> str:
    """A geometry preset name as it is, a geometry file as its text (what a fill's key holds)."""
    p = Path(geom)
    return p.read_text() if p.suffix == ".toml" and p.is_file() else geom


def _probe_sampler(probes, depth: float, rows: list):
    """A sampler for :meth:`sweeps.run.ExchangerRun.add_sampler` that records, one row per sample, the
    downward velocity of each probe ``(key, AreaBox, layer)``: layer "wall" / "bulk" as the run measures its
    areas, or a depth band ``(y0, y1)`` [m] from the glass (:func:`sweeps.sensors.band_velocity`)."""
    from sweeps.sensors import area_velocities, band_velocity

    layered = [(k, b, lay) for k, b, lay in probes if isinstance(lay, str)]

    def sample(t, phase, pos, vel, rad):
        row = {"t_s": t, "phase": phase}
        av = area_velocities(pos, vel, rad, [b for _, b, _ in layered], depth) if layered else {}
        for k, b, lay in layered:
            vw, _, vb, _ = av[b.name]
            row[k] = vw if lay == "wall" else vb
        for k, b, lay in probes:
            if not isinstance(lay, str):
                row[k] = band_velocity(pos, vel, b, *lay)[0]
        rows.append(row)

    return sample


def _probe(k: int, q: dict, g):
    """The probe of a velocity request measured by the sampler: an explicit box, or an area with a depth band."""
    from geometry.exchanger import velocity_areas
    from sweeps.sensors import AreaBox

    key = f"probe{k}"
    if "x_mm" in q:
        box = AreaBox(key, q["x_mm"][0] * 1e-3, q["x_mm"][1] * 1e-3, q["z_mm"][0] * 1e-3, q["z_mm"][1] * 1e-3)
    else:
        areas = velocity_areas(g)
        if q["area"] not in areas:
            raise ValueError(f"observable {q['name']!r}: the geometry has no area {q['area']!r}; it has "
                             f"{sorted(areas)}")
        b = areas[q["area"]]
        box = AreaBox(key, b.x0, b.x1, b.z0, b.z1)
    layer = (q["y_mm"][0] * 1e-3, q["y_mm"][1] * 1e-3) if "y_mm" in q else q["layer"]
    return key, box, layer


def _sampled(q: dict) -> bool:
    """Whether a velocity request is measured by the probe sampler (not by the run's own area series)."""
    return q["quantity"] == "velocity" and ("x_mm" in q or "y_mm" in q)


def window_stats(series, t_open: float, window_s) -> dict:
    """Batch means of a run's time series (``timeseries.csv``) over a fixed window [t0, t1] s after opening,
    in the form of the summary's ``steady`` block (what a measurement with a fixed averaging window sees)."""
    import csv

    from sweeps.run import SERIES_AREAS
    from sweeps.sensors import batch_mean

    with open(series, newline="") as fh:
        rows = [r for r in csv.DictReader(fh) if r["phase"] == "discharge"
                and t_open + float(window_s[0]) - 1e-9 <= float(r["t_s"]) <= t_open + float(window_s[1]) + 1e-9]
    if len(rows) < 4:
        return {"detected": False, "reason": f"only {len(rows)} samples in the window {list(window_s)} s"}

    def col(k):
        return [float(r[k]) for r in rows]

    out = {"detected": True, "start_s": float(rows[0]["t_s"]), "end_s": float(rows[-1]["t_s"]),
           "samples": len(rows)}
    for key, c in (("mass_flow_gps", "mass_flow_gps"), ("particles", "n_particles")):
        m, e, _ = batch_mean(col(c))
        out[key] = {"mean": m, "stderr": e}
    out["area_velocity_mm_s"] = {}
    for a in SERIES_AREAS:
        layers = {}
        for layer in ("wall", "bulk"):
            m, e, _ = batch_mean(col(f"v_{a}_{layer}_mm_s"))
            layers[layer] = {"mean": m, "stderr": e}
        if any(np.isfinite(v["mean"]) for v in layers.values()):
            out["area_velocity_mm_s"][a] = layers
    return out


#: a checkpoint interval no run reaches: the only checkpoint written before the end is fill.npz
FILL_ONLY_CHECKPOINT_S = 1e9


def _run_config(run: dict, pc, mc, materials, keep_fill: bool):
    """The RunConfig of a discharge; ``keep_fill``: write ``fill.npz`` at the opening (and no other
    checkpoint), for a discharge at another width to start from."""
    from sweeps.config import RunConfig, from_dict

    output = {"frame_interval_s": 0.0}
    if keep_fill:
        output["checkpoint_interval_s"] = FILL_ONLY_CHECKPOINT_S
    cfg = from_dict(RunConfig, {"run": run, "output": output})
    return RunConfig(run=cfg.run, particles=pc, model=mc, materials=materials, output=cfg.output)


def _shared_fill(fill_key: str, run: dict, pc, mc, materials, out: Path, geometry_file: Path | None) -> Path:
    """The kept fill of ``fill_key`` (:mod:`sweeps.studies.fills`), made now if this process has none: the
    run's fill over its own slot (``run``'s width), without a discharge (``geometry_file``: see
    :func:`sweeps.studies.fills.put`)."""
    from sweeps.run import ExchangerRun
    from taichi_dem.errors import SimulationError

    kept = fills.get(fill_key)
    if kept is not None:
        return kept
    fill_only = {**run, "discharge_s": 0.0}
    where = out / "shared_fill"
    (where / "fill.npz").unlink(missing_ok=True)
    summary = ExchangerRun(_run_config(fill_only, pc, mc, materials, keep_fill=True), where).execute()
    if not (where / "fill.npz").is_file():
        raise SimulationError(f"the fill a wider outlet starts from did not reach the opening "
                              f"({summary['status']}: {summary.get('message') or 'no message'})")
    return fills.put(fill_key, where, geometry_file)


def _discharge_run(setup: dict, size: str, seed: int, arch: str, geom: str, pc, mc, out: Path):
    """The ``[run]`` section of a discharge (:func:`run_discharge`), the key of the fill it makes or shares, and
    whether it keeps its fill for other widths."""
    run = {"geometry": geom, "seed": int(seed) + 1, "fill": "lattice", "arch": arch,
           "settle_s": float(setup.get("settle_s", 0.3 if size == "small" else 0.6)),
           "recycle": bool(setup.get("recycle", True)),
           "discharge_s": (min(1.0, float(setup.get("discharge_s", 1.0))) if size == "small"
                           else float(setup.get("discharge_s", 5.0)))}
    for k in ("settle_ke_j", "jam_time_s"):
        if k in setup:
            run[k] = float(setup[k])
    if "precision" in setup:  # the state's float width (the blind generator's f64: not the design's path)
        run["precision"] = str(setup["precision"])
    if size == "small":
        # one thread and one chunk: the bits, and so the stored result, do not depend on the cores a
        # run gets (a diagnosis shares its runs between machines, workers and test processes)
        run.update(execution="serial", chunks=1)
    nominal = _preset_outlet_mm(geom)
    delta = float(setup.get("outlet_delta_mm", 0.0))
    given = setup.get("outlet_width_mm") if size == "full" or setup.get("geometry") == "mini" else None
    fill_width = nominal + delta  # the slot the fill is made over: the apparatus' own (with its offset)
    width = (nominal if given is None else float(given)) + delta
    materials = _materials(setup)
    fill_key = fills.key(_geometry_text(geom), {**run, "fill_outlet_width_mm": fill_width}, pc, mc, materials)
    if fill_width != nominal:
        run["outlet_width_mm"] = fill_width
    if width > fill_width:
        # a wider slot continues the fill made over the apparatus' own: its wedge walls open a gap at the
        # lips (a narrower slot's would cut into the particles resting there, so it fills anew)
        run["start_from"] = str(_shared_fill(fill_key, run, pc, mc, materials, out,
                                             _run_geometry_file(setup, geom)))
    if width != fill_width:
        run["outlet_width_mm"] = width
    return run, fill_key, "start_from" not in run and width == fill_width


def run_discharge(model: dict, setup: dict, size: str = "full", seed: int = 0,
                  arch: str = "cpu") -> dict[str, float]:
    """Steady discharge of the exchanger: mass flow, area velocities and retained particle count.

    A thin wrapper around :func:`sweeps.run.run_exchanger`: builds a RunConfig from ``model`` (the
    ``[model]`` section), ``setup["particles"]``, the apparatus ``setup["geometry"]`` (a preset name, or a
    geometry block written to ``geometry.toml`` in the run folder), ``outlet_width_mm``, ``settle_s``,
    ``discharge_s`` and ``recycle``, fills (lattice), opens the slot (re-inserting the discharged particles at
    the top unless ``recycle`` is false) and reads the steady-state means (MSER-5 window, or the fixed
    ``window_s = [t0, t1]`` s after opening, :func:`window_stats`; batch means): mass flow [kg/s], area
    velocities a–d in the wall or bulk layer [m/s, downward positive], particles retained. Velocity
    observables with an explicit box (``x_mm``, ``z_mm``) are measured the same way (displacement velocities
    over the sensor interval, same window) by a sampler added to the run.
    A jammed outlet gives mass flow 0 and NaN velocities; ``discharge_jammed`` is 1.

    Sizes (``settle_s`` in the setup overrides the settling time): ``full`` — the apparatus, 0.6 s settling,
    ``discharge_s`` (default 5 s) of discharge; on 2 CPU
    cores the seed rig takes hours. ``small`` — the ``mini`` preset (80 × 16 × 140 mm, 12 mm slot; NOT a scale
    model: its outlet is widened against clogging) whatever the apparatus, 0.3 s settling, 1.0 s discharge;
    for smoke tests only; an ``outlet_width_mm`` is honoured there only when the apparatus is the mini rig
    itself. ``setup["out_dir"]`` keeps the run folder (default: a temporary one, deleted).

    A width other than the apparatus' own (``outlet_width_mm``, ``outlet_delta_mm``) starts from the fill
    made at the apparatus' own width (``run.start_from``, the fill kept by :mod:`sweeps.studies.fills`,
    made anew without a discharge where this process has none): the fill is taken with the gate shut, so
    two widths of one set share their fill, and a second width costs only its discharge. A geometry block
    (not a preset or a file) fills anew at every width.

    The setup may also give ``settle_ke_j`` (the settling criterion, :class:`sweeps.config.RunSection`),
    ``jam_time_s`` (how long without outflow counts as stopped) and, for a velocity, a depth band ``y_mm``
    from the glass instead of a layer. Fill-state (:func:`fill_values`) and clogging (:func:`clog_values`)
    observables are read from the run's summary.

    Default names: ``mass_flow``, ``particles``, ``discharge_jammed``, ``v_{a..d}_{wall,bulk}``. Requested
    mass-flow and velocity observables (area or box) also get ``<name>.err``: the batch-mean standard error of the
    steady window (the simulation's statistical uncertainty, σ_pred in :mod:`sweeps.studies.validate`).
    """
    _check_size(size)
    from sweeps.run import ExchangerRun

    mc, pc = _model(model), _particles(setup)
    reqs = setup.get("observables") or []
    probe_reqs = [q for q in reqs if _sampled(q)]
    tmp = None
    if setup.get("out_dir"):
        out = Path(setup["out_dir"])
        out.mkdir(parents=True, exist_ok=True)
    else:
        tmp = tempfile.TemporaryDirectory(prefix="tdem_discharge_")
        out = Path(tmp.name)
    try:
        geom = "mini" if size == "small" else _geometry_arg(setup.get("geometry", "seed"), out)
        run, fill_key, keep = _discharge_run(setup, size, seed, arch, geom, pc, mc, out)
        materials = _materials(setup)
        (out / "fill.npz").unlink(missing_ok=True)  # kept below only when this run wrote it
        cfg = _run_config(run, pc, mc, materials, keep_fill=keep)
        runner = ExchangerRun(cfg, out)
        probes = {id(q): _probe(k, q, runner.g) for k, q in enumerate(probe_reqs)}
        probe_rows: list[dict] = []
        if probes:
            runner.add_sampler(_probe_sampler(list(probes.values()), runner.g.depth, probe_rows))
        summary = runner.execute()
        if keep and (out / "fill.npz").is_file():
            fills.put(fill_key, out, _run_geometry_file(setup, geom))
        if "window_s" in setup and summary["status"] == "ok":
            summary["steady"] = window_stats(out / "timeseries.csv", summary["discharge"]["opened_at_s"],
                                             setup["window_s"])
    finally:
        if tmp is not None:
            tmp.cleanup()
    return _discharge_values(summary, reqs, probes, probe_rows)


def _discharge_values(summary: dict, reqs: list, probes: dict, probe_rows: list) -> dict[str, float]:
    """The observables of a finished discharge (:func:`run_discharge`): the default names, or those ``reqs``
    asks for, from its summary and the box probes' rows."""
    from sweeps.sensors import batch_mean

    st = summary.get("steady", {})
    ok = summary["status"] == "ok" and st.get("detected", False)
    values = {"mass_flow": 1e-3 * st["mass_flow_gps"]["mean"] if ok else 0.0,
              "particle_count": st["particles"]["mean"] if ok else float((summary.get("end") or {}).get(
                  "particles", math.nan)),
              "discharge_jammed": 0.0 if summary["status"] == "ok" else 1.0,
              "packing_fraction": float((summary.get("end") or {}).get("packing_fraction", math.nan)),
              **fill_values(summary), **clog_values(summary)}
    areas = st.get("area_velocity_mm_s", {}) if ok else {}

    def area_v(a, layer, key="mean"):
        return 1e-3 * areas.get(a, {}).get(layer, {}).get(key, math.nan)

    if not reqs:
        out_d = {"mass_flow": values["mass_flow"], "particles": values["particle_count"],
                 "discharge_jammed": values["discharge_jammed"]}
        for a in "abcd":
            for layer in ("wall", "bulk"):
                out_d[f"v_{a}_{layer}"] = area_v(a, layer)
        return out_d
    res = {}
    for q in reqs:
        if q["quantity"] == "velocity":
            if _sampled(q):
                key = probes[id(q)][0]
                rows = [rw[key] for rw in probe_rows
                        if rw["phase"] == "discharge" and ok
                        and st["start_s"] - 1e-9 <= rw["t_s"] <= st.get("end_s", math.inf) + 1e-9]
                bm = batch_mean(rows) if rows else (math.nan, math.nan, 0)
                res[q["name"]] = 1e-3 * bm[0]
                res[q["name"] + ".err"] = 1e-3 * bm[1] if math.isfinite(bm[1]) else 0.0
            else:
                res[q["name"]] = area_v(q["area"], q["layer"])
                res[q["name"] + ".err"] = area_v(q["area"], q["layer"], "stderr") if ok else 0.0
        elif q["quantity"] in values:
            res[q["name"]] = values[q["quantity"]]
            if q["quantity"] == "mass_flow":
                res[q["name"] + ".err"] = 1e-3 * st["mass_flow_gps"]["stderr"] if ok else 0.0
        else:
            raise ValueError(f"observable {q['name']!r}: discharge cannot predict a {q['quantity']}")
    return res


def fill_values(summary: dict) -> dict[str, float]:
    """The fill-state observables of a run's summary: particle count, mass [kg] and packing over the free
    volume at the opening (the settled, struck-off fill)."""
    f = summary.get("fill") or {}
    return {"fill_particle_count": float(f.get("particles", math.nan)),
            "fill_mass": float(f.get("mass_kg", math.nan)),
            "fill_packing_fraction": float(f.get("packing_fraction_free_volume", math.nan))}


def clog_values(summary: dict) -> dict[str, float]:
    """The clogging observables of a run's summary (a batch discharge).

    ``clogged`` is 1 when the outflow stopped (the run jammed: no outflow for ``run.jam_time_s``) with
    particles still over the slot (an arch; an emptied bin leaves none there), else 0. ``clog_time`` [s after
    opening] is the time of the last outflow and ``discharged_mass`` [kg] the mass that left before the
    clog; for a run that did not clog both are +inf, "above the observation" (a censored value: the
    diagnosis leaves such a run out of those features' surfaces).
    """
    dis, end = summary.get("discharge") or {}, summary.get("end") or {}
    clogged = summary.get("status") == "jammed" and int(end.get("over_outlet", 0)) > 0
    t_open, t_last = dis.get("opened_at_s"), dis.get("last_outflow_s")
    if clogged:
        t = (t_last - t_open) if (t_last is not None and t_open is not None) else 0.0
        mass = 1e-3 * float(dis.get("discharged_g", 0.0))
    else:
        t = mass = math.inf
    return {"clogged": 1.0 if clogged else 0.0, "clog_time": float(t), "discharged_mass": float(mass)}


#: experiment name (as in measurement sets) -> function
EXPERIMENTS = {"rolling": run_rolling, "repose": run_repose, "beaker": run_beaker, "discharge": run_discharge}


def run_discharge_f64(model: dict, setup: dict, size: str = "full", seed: int = 0,
                      arch: str = "cpu") -> dict[str, float]:
    """:func:`run_discharge` with the state in f64 (``run.precision``): the blind generator's discharge
    (:mod:`sweeps.studies.generator`), a discretisation the diagnosis' design (f32) never runs."""
    return run_discharge(model, {**setup, "precision": "f64"}, size, seed, arch)


def with_arch(arch: str | None, experiments=None) -> dict | None:
    """The experiments (default :data:`EXPERIMENTS`) with their ``arch`` bound, for the ``experiments=``
    argument of validate / calibrate / diagnose; ``None`` when neither is given (their own default: all
    on the CPU)."""
    import functools

    from taichi_dem.errors import ConfigError
    from taichi_dem.runtime import ARCHS

    if arch is None:
        return None if experiments is None else dict(experiments)
    if arch not in ARCHS:  # before any run, not at the first Simulation
        raise ConfigError(f"--arch must be one of {sorted(ARCHS)}, got {arch!r}")
    return {k: functools.partial(fn, arch=arch) for k, fn in (experiments or EXPERIMENTS).items()}
