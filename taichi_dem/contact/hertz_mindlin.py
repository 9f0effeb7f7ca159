"""Hertz–Mindlin no-slip contact with viscous damping and a Coulomb cap.

Normal (Hertz 1882; damping as Tsuji et al. 1992 in the EDEM/LIGGGHTS form)::

    F_el = 4/3 E* sqrt(R*) δ^{3/2},     S_n = 2 E* sqrt(R* δ)
    F_n  = F_el − 2 sqrt(5/6) β sqrt(S_n m*) v_n ,     v_n = −dδ/dt

With this damping the coefficient of restitution equals the input e independently of the
impact speed, provided the (small) tensile force at the end of the contact is kept, which
is what EDEM and LIGGGHTS do and what we do; friction uses max(F_n, 0).

Tangential (Mindlin 1949 no-slip stiffness, incremental force history)::

    S_t = 8 G* sqrt(R* δ)
    F_s ← rot(F_s) − S_t v_t Δt                         (spring, stored per contact)
    F_t = F_s − 2 sqrt(5/6) β sqrt(S_t m*) v_t            (spring + damping)
    |F_t| ≤ μs F_n : when exceeded, F_t is scaled to μs F_n and the spring history is reset
    so that spring + damping equals the capped force (LAMMPS GRANULAR ``mindlin``).

Cohesion (simplified JKR, LIGGGHTS ``cohesion sjkr``): ``F_n −= k_c π R* δ``, the cohesion energy
density times the Hertz contact area π a² = π R* δ, while the bodies overlap. Zero by default.

``rot`` (done by the caller) projects the stored history onto the current tangent plane and
restores its length (LIGGGHTS ``tangential_history``).
"""

import taichi as ti

SQRT_5_6 = 0.9128709291752769  # sqrt(5/6), from the Tsuji damping coefficient
PI = 3.141592653589793
#: a floor for divisors that only matter when positive (a normal number in f32)
TINY = 1e-30


@ti.func
def hertz_mindlin(delta, delta_rate, v_t, ft_old, r_star, m_star, p, dt):
    """Hertz–Mindlin normal and tangential force of one contact.

    Parameters
    ----------
    delta : overlap δ > 0 [m]
    delta_rate : dδ/dt [m/s], positive while approaching
    v_t : tangential velocity of body i relative to body j at the contact point [m/s]
    ft_old : tangential spring force history on body i, already rotated into the tangent plane [N]
    r_star, m_star : effective radius [m] and mass [kg]
    p : pair parameter struct (e_star, g_star, beta, mu_s, ...)
    dt : time step [s]

    Returns
    -------
    fn : normal force magnitude, positive = repulsive [N]
    ft : tangential force on body i [N]
    ft_hist : new tangential spring history [N]
    kn : secant normal stiffness F_el/δ [N/m] (for rolling laws)
    """
    sqrt_rd = ti.sqrt(r_star * delta)
    s_n = 2.0 * p.e_star * sqrt_rd
    s_t = 8.0 * p.g_star * sqrt_rd
    kn = (4.0 / 3.0) * p.e_star * sqrt_rd
    fn = kn * delta + (-2.0 * SQRT_5_6 * p.beta) * ti.sqrt(s_n * m_star) * delta_rate
    fn -= p.k_coh * PI * r_star * delta
    c_t = (-2.0 * SQRT_5_6 * p.beta) * ti.sqrt(s_t * m_star)
    ft_hist = ft_old - s_t * dt * v_t
    ft = ft_hist - c_t * v_t
    f_cap = p.mu_s * ti.max(fn, 0.0)
    ft_mag = ft.norm()
    # selects, not a branch: whether a contact slides is random across a flowing bed, and a
    # mispredicted branch per contact cost more than the division it saved (TINY keeps x/0 out)
    slides = ft_mag > f_cap
    ft = ft * ti.select(slides, f_cap / ti.max(ft_mag, TINY), 1.0)
    ft_hist = ti.select(slides, ft + c_t * v_t, ft_hist)
    return fn, ft, ft_hist, kn
