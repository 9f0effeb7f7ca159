"""The camera's velocity measurement as an operator on recorded glass-layer tracks.

The seed study's Table 3 is one particle seen through the glass wall, followed from tape position
L1 to L2 (L measured down from the top of the glass, z = H − L) and timed: v = (L2 − L1)/t. The
operator predicts exactly that from a run's ``tracks.bin`` (:class:`sweeps.sensors.TrackRecorder`):

* **Direct tracks**: glass-layer particles whose recorded path crosses z(L1) downwards inside the
  gap's x-window and later crosses z(L2); the transit time is interpolated linearly between samples
  at both crossings. A particle that leaves the glass layer in between is lost, as to the camera.
* **Stitched tracks**, for transits longer than the recorded time: a track is advanced from
  z(L1) by displacements drawn at random from the glass-layer displacements recorded in the x–z cell
  it is in (over ``lag`` sample intervals). This is a first-order Markov model of the particle's path
  in steady flow: it keeps the mean field and the cell's scatter, and loses correlations longer than
  the lag, so the spread of transit times it gives is a lower bound where particles keep to slow or
  fast streamlines for longer than the lag. Compare it with direct tracks where both exist.

A uniform downward velocity v gives the exact transit (L2 − L1)/v from both: each step is exact and
the last is interpolated linearly, which is exact for linear motion.
"""

from dataclasses import dataclass

import numpy as np

#: glass layer: centre within (1 + tol) r of the front wall, as the area sensor's wall layer
GLASS_TOL = 0.25


@dataclass(frozen=True)
class TapeGap:
    """One camera measurement: tape L1 → L2 [m] down from the top, inside x0 ≤ x ≤ x1 [m] at L1."""

    name: str
    L1: float
    L2: float
    x0: float
    x1: float

    def __post_init__(self):
        if not self.L2 > self.L1:
            raise ValueError(f"tape gap {self.name!r}: L2 must be below L1 (L2 > L1), got {self.L1} -> {self.L2}")
        if not self.x1 > self.x0:
            raise ValueError(f"tape gap {self.name!r}: x1 must be > x0, got {self.x0} .. {self.x1}")

    def z(self, height: float) -> tuple[float, float]:
        """z of L1 and L2 [m] in a rig of this height."""
        return height - self.L1, height - self.L2


def glass_layer(rec: np.ndarray, tol: float = GLASS_TOL) -> np.ndarray:
    """The records of particles touching the front wall (y − r < tol · r)."""
    return rec[rec["y"] - rec["r"] < tol * rec["r"]]


def _by_particle(rec: np.ndarray):
    """Records sorted by (uid, t), with the index where each particle's records start."""
    order = np.lexsort((rec["t_s"], rec["uid"]))
    r = rec[order]
    starts = np.flatnonzero(np.r_[True, r["uid"][1:] != r["uid"][:-1]])
    return r, starts


def sample_times(rec: np.ndarray) -> np.ndarray:
    """The distinct sample times of a recording."""
    return np.unique(rec["t_s"])


def _consecutive(r, times):
    """Mask of records whose next record is the same particle at the next sample time."""
    k = np.searchsorted(times, r["t_s"])
    same = np.r_[r["uid"][1:] == r["uid"][:-1], False]
    nxt = np.r_[k[1:], -1]
    return same & (nxt == k + 1)


def direct_transits(rec: np.ndarray, gap: TapeGap, height: float) -> np.ndarray:
    """Transit times [s] of the glass-layer particles that went from L1 (inside the gap) to L2.

    ``rec`` are glass-layer records (:func:`glass_layer`). A particle counts from its first
    downward crossing of z(L1) with x inside [x0, x1] to its first crossing of z(L2) after it,
    both interpolated linearly between samples, while it stays in the layer at every sample.
    """
    z1, z2 = gap.z(height)
    times = sample_times(rec)
    r, _ = _by_particle(rec)
    cont = _consecutive(r, times)
    out = []
    i, n = 0, len(r)
    while i < n:
        j = i
        while j < n - 1 and cont[j]:
            j += 1
        z, x, t = r["z"][i:j + 1].astype(float), r["x"][i:j + 1].astype(float), r["t_s"][i:j + 1]
        out.extend(_transits_on_path(t, x, z, z1, z2, gap.x0, gap.x1))
        i = j + 1
    return np.array(out, float)


def _transits_on_path(t, x, z, z1, z2, x0, x1):
    down1 = np.flatnonzero((z[:-1] > z1) & (z[1:] <= z1))
    for k in down1:
        f = (z[k] - z1) / (z[k] - z[k + 1])
        xc = x[k] + f * (x[k + 1] - x[k])
        if not x0 <= xc <= x1:
            continue
        t1 = t[k] + f * (t[k + 1] - t[k])
        after = np.flatnonzero((z[k:-1] > z2) & (z[k + 1:] <= z2)) + k
        if len(after):
            m = after[0]
            g = (z[m] - z2) / (z[m] - z[m + 1])
            return [t[m] + g * (t[m + 1] - t[m]) - t1]
        return []
    return []


@dataclass
class DisplacementPool:
    """Glass-layer displacements over ``lag`` sample intervals, binned on an x–z grid of ``cell``."""

    x: np.ndarray
    z: np.ndarray
    dx: np.ndarray
    dz: np.ndarray
    dt: np.ndarray
    cell: float

    def __len__(self):
        return len(self.x)


def displacement_pool(rec: np.ndarray, lag: int = 1, cell: float = 4e-3) -> DisplacementPool:
    """Displacements of glass-layer particles that stay in the layer for ``lag`` consecutive intervals."""
    if lag < 1:
        raise ValueError(f"lag must be >= 1 sample interval, got {lag}")
    if cell <= 0:
        raise ValueError(f"cell must be > 0 m, got {cell}")
    times = sample_times(rec)
    r, _ = _by_particle(rec)
    cont = _consecutive(r, times)
    # run[i] = how many consecutive steps follow record i for the same particle
    ok = cont.copy()
    for s in range(1, lag):
        ok[: len(ok) - s] &= cont[s:]
        ok[len(ok) - s:] = False
    i = np.flatnonzero(ok)
    j = i + lag
    return DisplacementPool(
        x=r["x"][i].astype(float), z=r["z"][i].astype(float),
        dx=(r["x"][j] - r["x"][i]).astype(float), dz=(r["z"][j] - r["z"][i]).astype(float),
        dt=r["t_s"][j] - r["t_s"][i], cell=cell)


def stitched_transits(pool: DisplacementPool, gap: TapeGap, height: float, n_tracks: int = 400,
                      seed: int = 0, max_time: float = 600.0, return_paths: int = 0):
    """Transit times [s] of ``n_tracks`` tracks stitched from the pool, from L1 to L2.

    Tracks start at z(L1), x uniform in the gap's window, and take displacements drawn from their
    current cell (a cell with no recorded displacement borrows from its 3 × 3 neighbours; with none
    there either the track is stuck). A track that is stuck or takes longer than ``max_time`` gets
    NaN: the camera would have seen a stagnant particle.

    Returns
    -------
    times : ndarray (n_tracks,)
    paths : list of (t, x, z) arrays, the first ``return_paths`` tracks (only if return_paths > 0)
    """
    if len(pool) == 0:
        raise ValueError("the displacement pool is empty: no glass-layer particle was followed")
    z1, z2 = gap.z(height)
    rng = np.random.default_rng(seed)
    c = pool.cell
    ix, iz = np.floor(pool.x / c).astype(np.int64), np.floor(pool.z / c).astype(np.int64)
    nx, nz = int(ix.max()) + 3, int(iz.max()) + 3
    key = (ix + 1) * nz + (iz + 1)
    order = np.argsort(key, kind="stable")
    skey = key[order]
    count = np.bincount(skey, minlength=nx * nz)
    start = np.r_[0, np.cumsum(count)[:-1]]
    # cells without data borrow the fullest neighbour of their 3 x 3 block
    donor = np.arange(nx * nz)
    empty = np.flatnonzero(count == 0)
    ex, ez = empty // nz, empty % nz
    best = np.zeros(len(empty), np.int64)
    donor[empty] = -1
    for ddx in (-1, 0, 1):
        for ddz in (-1, 0, 1):
            qx, qz = np.clip(ex + ddx, 0, nx - 1), np.clip(ez + ddz, 0, nz - 1)
            q = qx * nz + qz
            better = count[q] > best
            best = np.where(better, count[q], best)
            donor[empty] = np.where(better, q, donor[empty])
    x = rng.uniform(gap.x0, gap.x1, n_tracks)
    z = np.full(n_tracks, z1)
    t = np.zeros(n_tracks)
    done = np.zeros(n_tracks, bool)
    dead = np.zeros(n_tracks, bool)
    keep = min(return_paths, n_tracks)
    paths = [[(0.0, x[k], z1)] for k in range(keep)]
    while True:
        live = np.flatnonzero(~done & ~dead)
        if len(live) == 0:
            break
        cx = np.clip(np.floor(x[live] / c).astype(np.int64) + 1, 0, nx - 1)
        cz = np.clip(np.floor(z[live] / c).astype(np.int64) + 1, 0, nz - 1)
        cell = donor[cx * nz + cz]
        stuck = cell < 0
        dead[live[stuck]] = True
        live, cell = live[~stuck], cell[~stuck]
        pick = order[start[cell] + (rng.random(len(live)) * count[cell]).astype(np.int64)]
        znew = z[live] + pool.dz[pick]
        cross = znew <= z2
        f = np.where(cross, (z[live] - z2) / np.maximum(z[live] - znew, 1e-30), 1.0)
        t[live] += f * pool.dt[pick]
        x[live] += f * pool.dx[pick]
        z[live] = np.where(cross, z2, znew)
        done[live[cross]] = True
        dead[live[t[live] > max_time]] = True
        for k in live[live < keep]:
            paths[k].append((t[k], x[k], z[k]))
    out = np.where(done, t, np.nan)
    if return_paths:
        return out, [np.array(p) for p in paths]
    return out


def summarise(times: np.ndarray, gap: TapeGap) -> dict:
    """Camera velocities v = (L2 − L1)/t over tracks [mm/s]: mean, one-track σ, median, 16/84 %."""
    t = np.asarray(times, float)
    reached = t[np.isfinite(t)]
    out = {"tracks": int(len(t)), "reached": int(len(reached))}
    if len(reached) == 0:
        return out
    v = 1e3 * (gap.L2 - gap.L1) / reached
    out.update({"v_mean_mm_s": float(v.mean()), "v_sd_mm_s": float(v.std(ddof=1)) if len(v) > 1 else float("nan"),
                "v_median_mm_s": float(np.median(v)), "v_p16_mm_s": float(np.percentile(v, 16)),
                "v_p84_mm_s": float(np.percentile(v, 84)), "t_median_s": float(np.median(reached))})
    return out
