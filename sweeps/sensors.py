"""Sensors of an exchanger run (plain numpy on state snapshots) and steady-state statistics.

Velocities are displacement velocities between two snapshots (Δx/Δt over the sensor interval),
as a camera measures them, not the instantaneous vibration-laden velocities.
"""

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class AreaBox:
    """An x–z window (metres) in which downward velocities are averaged."""

    name: str
    x0: float
    x1: float
    z0: float
    z1: float


def area_velocities(pos, vel, radius, areas, depth, wall_layer_tol=0.25):
    """Mean downward velocity [mm/s] per area, in the glass-wall layer and in the bulk.

    Glass-wall layer: particles touching the front wall (y − r < wall_layer_tol · r), what the
    camera sees. Bulk: particles at least one diameter away from the front and back walls.
    Returns {name: (wall_mean, wall_n, bulk_mean, bulk_n)}; NaN where the window is empty.
    """
    out = {}
    y = pos[:, 1]
    front = y - radius < wall_layer_tol * radius
    bulk = (y >= 2 * radius) & (y <= depth - 2 * radius)
    for a in areas:
        inside = (pos[:, 0] >= a.x0) & (pos[:, 0] <= a.x1) & (pos[:, 2] >= a.z0) & (pos[:, 2] <= a.z1)
        w, b = inside & front, inside & bulk
        vw = -1e3 * vel[w, 2].mean() if w.any() else np.nan
        vb = -1e3 * vel[b, 2].mean() if b.any() else np.nan
        out[a.name] = (float(vw), int(w.sum()), float(vb), int(b.sum()))
    return out


def mser_truncation(x, batch: int = 5) -> int:
    """MSER-5 warm-up truncation (White 1997): index where the steady part of ``x`` starts.

    Batches ``x`` in means of ``batch`` samples and picks the truncation d (at most half the
    batches) that minimises the squared standard error of the mean of what remains.
    """
    x = np.asarray(x, float)
    nb = len(x) // batch
    if nb < 4:
        return 0
    b = x[: nb * batch].reshape(nb, batch).mean(1)
    best, best_d = np.inf, 0
    for d in range(nb // 2 + 1):
        rest = b[d:]
        m = len(rest)
        val = np.sum((rest - rest.mean()) ** 2) / (m * m)
        if val < best:
            best, best_d = val, d
    return best_d * batch


def batch_mean(x, n_batches: int = 10) -> tuple[float, float, int]:
    """Mean and its standard error from non-overlapping batch means (handles autocorrelation)."""
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    if len(x) == 0:
        return float("nan"), float("nan"), 0
    k = max(2, min(n_batches, len(x) // 2)) if len(x) >= 4 else 1
    if k == 1:
        return float(x.mean()), float("nan"), len(x)
    m = len(x) // k
    b = x[: m * k].reshape(k, m).mean(1)
    return float(x.mean()), float(b.std(ddof=1) / np.sqrt(k)), len(x)


def packing_fraction(pos, radius, region_volume, inside_region) -> float:
    """Solid fraction from centre counting: Σ V_p of centres in the region / region volume."""
    sel = inside_region(pos)
    return float(np.sum(4.0 / 3.0 * np.pi * radius[sel] ** 3) / region_volume)
