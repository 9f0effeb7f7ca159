"""Independent reference for a sphere's oblique impact on a rigid plane under Hertz–Mindlin.

Plain numpy, no tdem code: the equations of motion of a rigid sphere (mass m, I = 2/5 m R²) whose
contact with the plane z = 0 obeys the law stated in ``taichi_dem/contact/hertz_mindlin.py``
(Hertz normal force with Tsuji damping, Mindlin tangential spring with damping, Coulomb cap),
integrated with a step far below the engine's so that the answer is the law's, not a scheme's.

Motion is planar: x tangential, z normal, spin ω about y. With overlap δ = R − z and contact lever
l (the distance from the centre to where the tangential force acts), the contact-point slip
velocity is v_t = ẋ − l ω and

    m z̈ = F_n = 4/3 E* √R δ^{3/2} − 2 √(5/6) β √(S_n m) ż ,   S_n = 2 E* √(R δ)
    m ẍ = F_t ,   I ω̇ = −l F_t ,   c_t = −2 √(5/6) β √(S_t m) ,   S_t = 8 G* √(R δ)

Two formulations of the tangential part (``formulation``):

* ``tdem`` (incremental force): the spring force is the history, F_s ← F_s − S_t v_t Δt; the total
  F_t = F_s − c_t v_t is capped at μ max(F_n, 0), and when it is, F_s = F_t + c_t v_t (spring +
  damping = cap); lever l = R − δ (the contact point on the plane).
* ``liggghts`` (LIGGGHTS 3.8 ``tangential history``, tangential_model_history.h and
  fix_wall_gran): the history is the slip displacement u ← u + v_t Δt and the spring force is
  −S_t(δ) u with the *current* stiffness; if |S_t u| exceeds μ |F_n| (absolute value: a tensile F_n
  at the end of a damped contact still allows friction), u is scaled so that S_t u is on the cap
  and there is no tangential damping; otherwise F_t = −S_t u − c_t v_t. Lever l = R − δ/2.

The two agree while the spring does not slide and δ does not change; they differ when the
stiffness changes under a stored displacement (δ varies through an impact), which is the
sticking regime of an oblique impact.

Convergence: with ``substeps`` = 20 000 steps per Hertz contact time the rebound velocities
change by < 1e-7 (relative) when the step is halved.
"""

from __future__ import annotations

import math

import numpy as np

SQRT_5_6 = math.sqrt(5.0 / 6.0)


def damping_ratio(e: float) -> float:
    """β = ln e / sqrt(ln² e + π²) (≤ 0)."""
    return math.log(e) / math.sqrt(math.log(e) ** 2 + math.pi**2) if e < 1.0 else 0.0


def hertz_contact_time(m: float, r: float, e_star: float, v: float) -> float:
    """t_c = 2.87 (m² / (R E*² v))^{1/5} for a sphere on a rigid plane at normal speed v."""
    return 2.87 * (m * m / (r * e_star * e_star * v)) ** 0.2


def oblique_impact(theta_deg, *, radius: float, density: float, e_star: float, g_star: float,
                   restitution: float, mu: float, speed: float, formulation: str = "tdem",
                   substeps: int = 20000, step: float | None = None, gap: float = 0.0,
                   tangential_damping: float = 1.0) -> dict[str, np.ndarray]:
    """Rebound of spheres hitting the plane at ``speed`` and angles ``theta_deg`` from the normal.

    ``substeps`` steps per Hertz contact time, or a given ``step`` [s]; the sphere starts ``gap``
    [m] above the plane. ``tangential_damping`` scales c_t (0: LIGGGHTS ``tangential_damping off``).

    Returns
    -------
    dict of arrays over the angles: ``e_t`` = v_t'/v_t (centre), ``spin`` = ω' R / v_t,
    ``e_n`` = v_n'/v_n, ``v_t``, ``v_n`` (impact components) and ``omega`` (rebound spin, rad/s).
    """
    if formulation not in ("tdem", "liggghts"):
        raise ValueError(f"formulation must be 'tdem' or 'liggghts', got {formulation!r}")
    th = np.radians(np.atleast_1d(np.asarray(theta_deg, float)))
    r = radius
    m = density * 4.0 / 3.0 * math.pi * r**3
    inertia = 0.4 * m * r * r
    beta = damping_ratio(restitution)
    vn0, vt0 = speed * np.cos(th), speed * np.sin(th)
    h = step if step is not None else hertz_contact_time(m, r, e_star, speed) / substeps
    lever_fraction = 1.0 if formulation == "tdem" else 0.5

    z = np.full_like(th, r + gap)
    vz, vx, w = -vn0.copy(), vt0.copy(), np.zeros_like(th)
    hist = np.zeros_like(th)  # F_s (incremental) or u (displacement)

    def forces(z, vz, vx, w, hist):
        d = np.maximum(r - z, 0.0)
        on = r - z > 0.0
        sq = np.sqrt(r * d)
        s_n, s_t = 2.0 * e_star * sq, 8.0 * g_star * sq
        fn = 4.0 / 3.0 * e_star * sq * d - 2.0 * SQRT_5_6 * beta * np.sqrt(s_n * m) * (-vz)  # −ż = dδ/dt
        c_t = -2.0 * SQRT_5_6 * beta * np.sqrt(s_t * m) * tangential_damping
        lv = r - lever_fraction * d
        vt = vx - lv * w
        if formulation == "tdem":
            cap = mu * np.maximum(fn, 0.0)
            fs = hist - s_t * h * vt
            ft = fs - c_t * vt
            slide = np.abs(ft) > cap
            ft = np.where(slide, np.sign(ft) * cap, ft)
            new = np.where(slide, ft + c_t * vt, fs)
        else:
            cap = mu * np.abs(fn)
            u = hist + vt * h
            fs = -s_t * u
            slide = np.abs(fs) > cap
            ft = np.where(slide, np.sign(fs) * cap, fs - c_t * vt)
            new = np.where(slide, np.where(s_t > 0, -ft / np.where(s_t > 0, s_t, 1.0), 0.0), u)
        zero = np.zeros_like(z)
        return (np.where(on, fn, zero), np.where(on, ft, zero), np.where(on, -lv * ft, zero),
                np.where(on, new, zero))

    fz, fx, tq = np.zeros_like(th), np.zeros_like(th), np.zeros_like(th)  # not yet touching
    left = np.zeros_like(th, dtype=bool)
    n_max = int(4 * hertz_contact_time(m, r, e_star, speed) / h + 4 * gap / (h * vn0.min()))
    for _ in range(n_max):
        vz = vz + 0.5 * h * fz / m
        vx = vx + 0.5 * h * fx / m
        w = w + 0.5 * h * tq / inertia
        z = z + h * vz
        fz, fx, tq, hist = forces(z, vz, vx, w, hist)
        vz = vz + 0.5 * h * fz / m
        vx = vx + 0.5 * h * fx / m
        w = w + 0.5 * h * tq / inertia
        left |= (z > r) & (vz > 0)
        if left.all():
            break
    else:
        raise RuntimeError("the reference impact did not end within 4 contact times")
    return {"e_t": vx / vt0, "spin": w * r / vt0, "e_n": vz / vn0, "v_t": vt0, "v_n": vn0, "omega": w}
