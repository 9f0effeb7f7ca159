"""Rolling resistance models of Ai, Chen, Rotter & Ooi (2011), Powder Technol. 206:269.

``omega_r`` is the rolling part of the relative angular velocity ω_i − ω_j (its component
along the contact normal — twisting — removed by the caller), and the torque returned acts
on body i (body j receives the opposite).
"""

import taichi as ti

from taichi_dem.contact.hertz_mindlin import TINY


@ti.func
def rolling_none(omega_r, mr_old, fn, kn, r_star, i_roll, p, dt):
    """No rolling resistance: zero torque, zero history."""
    z = ti.Vector([0.0, 0.0, 0.0])
    return z, z


@ti.func
def rolling_constant_torque(omega_r, mr_old, fn, kn, r_star, i_roll, p, dt):
    """Type A, constant directional torque: M_r = −μr R* F_n ω_r/|ω_r|.

    Decelerates a rolling sphere uniformly; it chatters (sign flips each step) at rest,
    a known property of the model (Ai et al. 2011, §2.1).
    """
    w = omega_r.norm()
    torque = ti.Vector([0.0, 0.0, 0.0])
    if w > 0.0:
        torque = -p.mu_r * r_star * ti.max(fn, 0.0) / w * omega_r
    return torque, mr_old * 0.0


@ti.func
def rolling_epsd(omega_r, mr_old, fn, kn, r_star, i_roll, p, dt):
    """Type C, elastic–plastic spring–dashpot (EPSD), as LIGGGHTS ``rolling_friction epsd``.

    Spring:   M_k ← M_k − k_r ω_r Δt,  k_r = 2.25 k_n μr² R*²   (k_n = F_el/δ, secant)
    Limit:    |M_k| ≤ M_m = μr R* F_n (full mobilisation: M_k scaled to M_m, damping off)
    Damping:  M_d = −η_r C_crit ω_r,   C_crit = 2 sqrt(I_r k_r), I_r the rolling inertia

    A sphere stays at rest on a slope while tan θ ≤ μr.
    """
    k_r = 2.25 * kn * p.mu_r * p.mu_r * r_star * r_star
    m_k = mr_old - k_r * dt * omega_r
    m_max = p.mu_r * r_star * ti.max(fn, 0.0)
    m_mag = m_k.norm()
    torque = m_k - p.eta_r * 2.0 * ti.sqrt(i_roll * k_r) * omega_r
    # selects, not a branch (mobilised or not is random across a bed; see hertz_mindlin)
    full = m_mag > m_max
    m_k = m_k * ti.select(full, m_max / ti.max(m_mag, TINY), 1.0)
    torque = ti.select(full, m_k, torque)
    return torque, m_k
