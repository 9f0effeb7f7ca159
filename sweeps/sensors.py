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


def band_velocity(pos, vel, box, y0: float, y1: float) -> tuple[float, int]:
    """Mean downward velocity [mm/s] of the particles whose centres lie in the x–z window ``box`` and at a
    distance y0 <= y <= y1 [m] from the front (glass) wall y = 0: one depth band of a layered measurement.
    Returns (mean, count); NaN when the band is empty."""
    y = pos[:, 1]
    sel = ((pos[:, 0] >= box.x0) & (pos[:, 0] <= box.x1) & (pos[:, 2] >= box.z0) & (pos[:, 2] <= box.z1)
           & (y >= y0) & (y <= y1))
    return (float(-1e3 * vel[sel, 2].mean()) if sel.any() else float("nan")), int(sel.sum())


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


#: one record per particle and sample of a :class:`TrackRecorder` (SI: seconds, metres)
TRACK_DTYPE = np.dtype([("t_s", "<f8"), ("uid", "<i8"), ("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("r", "<f4")])


class TrackRecorder:
    """Positions of the particles near the glass front wall, with persistent ids, over time.

    What the camera films: each sample appends one :data:`TRACK_DTYPE` record per active
    particle whose centre lies within ``band`` of the front wall (y < band) to a binary file, so
    a stopped run keeps what it recorded. Which records form the glass layer, and where a track
    starts and ends, is for the track operator to decide (``sweeps.studies.tracks``); the band
    only bounds the file size (about 30 bytes per particle and sample).

    Parameters
    ----------
    path : path
        The file (created, or appended to).
    band : float
        Distance from the front wall [m] within which centres are recorded.
    """

    def __init__(self, path, band: float):
        if band <= 0:
            raise ValueError(f"track band must be > 0 m, got {band}")
        self.path = path
        self.band = float(band)

    def record(self, t: float, uid, pos, radius) -> int:
        """Append the records of one sample; returns how many were written."""
        sel = pos[:, 1] < self.band
        rec = np.empty(int(sel.sum()), TRACK_DTYPE)
        rec["t_s"], rec["uid"] = t, uid[sel]
        rec["x"], rec["y"], rec["z"], rec["r"] = pos[sel, 0], pos[sel, 1], pos[sel, 2], radius[sel]
        with open(self.path, "ab") as fh:
            rec.tofile(fh)
        return len(rec)

    def truncate(self, t_max: float) -> None:
        """Drop the records after ``t_max`` (a resumed run re-records from its checkpoint)."""
        try:
            rec = read_tracks(self.path)
        except FileNotFoundError:
            return
        rec[rec["t_s"] <= t_max + 1e-9].tofile(self.path)


def read_tracks(path) -> np.ndarray:
    """The records a :class:`TrackRecorder` wrote, as a structured array of :data:`TRACK_DTYPE`."""
    return np.fromfile(path, dtype=TRACK_DTYPE)
