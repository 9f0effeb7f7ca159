"""Off-screen renderer of spheres in an exchanger box: frames, PNGs and GIFs of granular flow.

No display and no GPU are needed: a Taichi kernel (on whatever backend the process already
uses, CPU by default) splats every sphere as a shaded disc into a depth buffer, and Pillow draws
the overlays (tubes, wall outlines, captions, colour bars).

Coordinate frame (metres): x = width, y = depth (y = 0 is the glass front wall the camera looks
through), z = height (up). Two orthographic views:

``"front"``
    Projection onto the x–z plane, seen from y < 0 looking towards +y: image column grows with
    x, the nearest sphere is the one with the smallest y (what the camera behind the glass sees).
``"side"``
    Projection onto the y–z plane, seen from x > x1 looking towards −x: image column grows with
    y (the glass, y = 0, is on the left), the nearest sphere is the one with the largest x.

Image row 0 is the top of the box (max z) in both views.

The depth test is deterministic: every covered pixel keeps the minimum of an int64 key
``(quantised surface depth << 26) | particle index``, so the nearer surface wins and an exact
tie goes to the lower index, whatever order the threads run in.

The renderer never imports the solver; it only uses :mod:`taichi_dem.runtime` to initialise
Taichi when nobody has done so yet. All kernel data are explicit ``f32``/``i64``/``u8`` arrays,
so it works unchanged inside an f64 solver process.
"""

import math
import os
from collections.abc import Sequence

import numpy as np
import taichi as ti

from taichi_dem import runtime

# ----------------------------------------------------------------------------- colours

#: Dye colours of the experiment's layers: brown, blue, green, ivory. Ivory rather than pure white
#: so that, with shading, white-dyed particles remain visible on the white background.
BAND_COLORS = np.array(
    [
        [139, 90, 43],  # brown
        [40, 90, 200],  # blue
        [50, 160, 60],  # green
        [232, 226, 205],  # ivory ("white")
    ],
    dtype=np.uint8,
)

#: Viridis sampled at 10 evenly spaced points (matplotlib's values), interpolated linearly.
_VIRIDIS = np.array(
    [
        [68, 1, 84],
        [72, 40, 120],
        [62, 73, 137],
        [49, 104, 142],
        [38, 130, 142],
        [31, 158, 137],
        [53, 183, 121],
        [110, 206, 88],
        [181, 222, 43],
        [253, 231, 37],
    ],
    dtype=np.float64,
)
_CMAPS = {"viridis": _VIRIDIS}

STEEL = (150, 156, 166)
DARK = (40, 40, 45)


def colormap(values01, cmap="viridis"):
    """Map values in [0, 1] (clipped) to uint8 RGB through a built-in colour map.

    Parameters
    ----------
    values01 : array_like
        Values; anything outside [0, 1] is clipped, NaN maps to 0.
    cmap : {"viridis"}

    Returns
    -------
    numpy.ndarray
        ``values01.shape + (3,)`` uint8.
    """
    if cmap not in _CMAPS:
        raise ValueError(f"cmap must be one of {sorted(_CMAPS)}, got {cmap!r}")
    table = _CMAPS[cmap]
    t = np.nan_to_num(np.asarray(values01, dtype=np.float64), nan=0.0)
    t = np.clip(t, 0.0, 1.0) * (len(table) - 1)
    i0 = np.minimum(np.floor(t).astype(np.int64), len(table) - 2)
    f = (t - i0)[..., None]
    rgb = table[i0] * (1.0 - f) + table[i0 + 1] * f
    return np.rint(rgb).astype(np.uint8)


def colors_by_band(tags_or_heights, n_bands=4):
    """Colour particles by dye band, cycling brown, blue, green, ivory.

    Parameters
    ----------
    tags_or_heights : array_like
        Integer array: a band / tag per particle, coloured ``BAND_COLORS[tag % 4]``.
        Float array: heights (e.g. z at the time of dyeing), cut into ``n_bands`` equal bands
        between their min and max (band 0 at the bottom), then coloured as integer bands.
    n_bands : int
        Number of height bands; only used for float input.

    Returns
    -------
    numpy.ndarray
        (n, 3) uint8.
    """
    a = np.asarray(tags_or_heights)
    if a.size == 0:
        return np.zeros((0, 3), dtype=np.uint8)
    if np.issubdtype(a.dtype, np.integer) or a.dtype == bool:
        band = a.astype(np.int64)
    else:
        if n_bands < 1:
            raise ValueError(f"n_bands must be >= 1, got {n_bands}")
        lo, hi = float(np.nanmin(a)), float(np.nanmax(a))
        span = hi - lo if hi > lo else 1.0
        band = np.clip(np.floor((a - lo) / span * n_bands), 0, n_bands - 1).astype(np.int64)
    return BAND_COLORS[np.mod(band, len(BAND_COLORS))]


def colors_by_speed(speed, vmax=None, cmap="viridis", vmin=0.0):
    """Colour particles by speed through a viridis-like map (dark = slow, yellow = fast).

    Parameters
    ----------
    speed : array_like
        (n,) speeds, or (n, 3) velocities (their norm is used).
    vmax : float, optional
        Upper end of the scale; default the largest speed (1 if all are zero).
    cmap : {"viridis"}
    vmin : float
        Lower end of the scale.

    Returns
    -------
    colors : numpy.ndarray
        (n, 3) uint8.
    (vmin, vmax) : tuple of float
        The scale used, for :func:`add_colorbar`.
    """
    s = np.asarray(speed, dtype=np.float64)
    if s.ndim == 2:
        s = np.linalg.norm(s, axis=1)
    if vmax is None:
        vmax = float(np.nanmax(s)) if s.size and np.isfinite(s).any() else 1.0
    vmin, vmax = float(vmin), float(vmax)
    if not vmax > vmin:
        vmax = vmin + 1.0  # flat field: avoid 0/0, everything maps to the low end
    return colormap((s - vmin) / (vmax - vmin), cmap), (vmin, vmax)


def colors_by_value(values, vmin, vmax, cmap="viridis"):
    """Colour particles by any scalar (e.g. temperature) on the fixed scale [vmin, vmax]: (n, 3) uint8."""
    return colormap((np.asarray(values, np.float64) - vmin) / (vmax - vmin), cmap)


def _as_rgb01(colors, n):
    """(n, 3) float32 colours in [0, 1] from uint8 or float input (one colour broadcasts)."""
    c = np.asarray(colors)
    if c.dtype.kind in "ui":
        c = c.astype(np.float32) / 255.0
    else:
        c = np.clip(c.astype(np.float32), 0.0, 1.0)
    if c.shape == (3,):
        c = np.broadcast_to(c, (n, 3))
    if c.shape != (n, 3):
        raise ValueError(f"colors must have shape ({n}, 3) or (3,), got {c.shape}")
    return np.ascontiguousarray(c, dtype=np.float32)


# ----------------------------------------------------------------------------- renderer


@ti.data_oriented
class Renderer:
    """Orthographic sphere renderer with a depth buffer and Lambert + ambient shading.

    Parameters
    ----------
    bounds : ((x0, y0, z0), (x1, y1, z1))
        Box to frame, metres. The image covers its projection exactly (uniform scale).
    view : {"front", "side"}
        See the module docstring.
    width_px : int, optional
        Image width. Default: from the box aspect ratio. If given, the scale is the largest one
        that fits both dimensions and the box is centred.
    height_px : int
        Image height.
    background : (r, g, b)
        Background colour, uint8.
    max_particles : int
        Largest number of spheres per frame (the index shares the 64-bit depth key, 26 bits).
    ambient : float
        Ambient fraction of the shading (the rest is Lambertian).
    """

    INDEX_BITS = 26
    DEPTH_LEVELS = (1 << 30) - 1
    EMPTY = np.iinfo(np.int64).max
    MIN_RADIUS_PX = 0.71  # a sub-pixel sphere still covers the pixel holding its centre

    def __init__(
        self,
        bounds,
        view="front",
        width_px=None,
        height_px=400,
        background=(255, 255, 255),
        max_particles=1 << 24,
        ambient=0.35,
    ):
        if runtime.current() is None:
            runtime.ensure("cpu", "f32")
        if view not in ("front", "side"):
            raise ValueError(f"view must be 'front' or 'side', got {view!r}")
        lo, hi = (np.asarray(b, dtype=np.float64).reshape(3) for b in bounds)
        if not np.all(hi > lo):
            raise ValueError(f"bounds must have max > min on every axis, got {bounds}")
        if not 1 <= max_particles <= (1 << self.INDEX_BITS):
            raise ValueError(f"max_particles must be in [1, 2**{self.INDEX_BITS}], got {max_particles}")
        self.bounds = (tuple(lo), tuple(hi))
        self.view = view
        self.max_particles = int(max_particles)
        self.background = tuple(int(c) for c in background)
        self.ambient = float(ambient)
        # horizontal axis (index into xyz) and its range; vertical is always z
        self._hax = 0 if view == "front" else 1
        h0, h1 = lo[self._hax], hi[self._hax]
        zspan = hi[2] - lo[2]
        self.height = int(height_px)
        if self.height < 2:
            raise ValueError(f"height_px must be >= 2, got {height_px}")
        if width_px is None:
            self.scale = self.height / zspan
            self.width = max(2, int(round((h1 - h0) * self.scale)))
        else:
            self.width = int(width_px)
            if self.width < 2:
                raise ValueError(f"width_px must be >= 2, got {width_px}")
            self.scale = min(self.width / (h1 - h0), self.height / zspan)
        # offsets centre the box when the requested aspect ratio differs from the box's
        self._off_u = 0.5 * (self.width - (h1 - h0) * self.scale)
        self._off_v = 0.5 * (self.height - zspan * self.scale)
        self._h0, self._z1 = h0, hi[2]
        # light from the viewer's upper left, in (right, up, towards viewer) screen axes
        light = np.array([-1.0, 1.0, 1.4])
        self._light = tuple(float(c) for c in light / np.linalg.norm(light))
        self._key = np.empty((self.height, self.width), dtype=np.int64)

    # -- projection ---------------------------------------------------------------------
    def to_pixel(self, a, z):
        """Continuous pixel coordinates (column, row) of view-plane points.

        Parameters
        ----------
        a : array_like
            Horizontal view-plane coordinate: x (front view) or y (side view), metres.
        z : array_like
            Height, metres.

        Returns
        -------
        (col, row) : numpy arrays
            Pixel (i, j) spans [j, j + 1) × [i, i + 1); its centre is (j + 0.5, i + 0.5).
        """
        a = np.asarray(a, dtype=np.float64)
        z = np.asarray(z, dtype=np.float64)
        return (a - self._h0) * self.scale + self._off_u, (self._z1 - z) * self.scale + self._off_v

    def _depth(self, pos):
        """Distance from the viewer along the view direction, metres (up to a constant)."""
        if self.view == "front":
            return pos[:, 1]
        return self.bounds[1][0] - pos[:, 0]

    # -- kernels ------------------------------------------------------------------------
    @ti.kernel
    def _depth_pass(
        self,
        u: ti.types.ndarray(dtype=ti.f32, ndim=1),
        v: ti.types.ndarray(dtype=ti.f32, ndim=1),
        d: ti.types.ndarray(dtype=ti.f32, ndim=1),
        r: ti.types.ndarray(dtype=ti.f32, ndim=1),
        key: ti.types.ndarray(dtype=ti.i64, ndim=2),
        n: ti.i32,
        dmin: ti.f32,
        dscale: ti.f32,
    ):
        H = key.shape[0]
        W = key.shape[1]
        for p in range(n):  # parallel over spheres; each scans its own bounding box
            cu = u[p]
            cv = v[p]
            rr = r[p]
            r2 = rr * rr
            j0 = ti.max(0, ti.cast(ti.floor(cu - rr), ti.i32))
            j1 = ti.min(W - 1, ti.cast(ti.floor(cu + rr), ti.i32))
            i0 = ti.max(0, ti.cast(ti.floor(cv - rr), ti.i32))
            i1 = ti.min(H - 1, ti.cast(ti.floor(cv + rr), ti.i32))
            for i in range(i0, i1 + 1):
                dy = ti.cast(i, ti.f32) + ti.f32(0.5) - cv
                for j in range(j0, j1 + 1):
                    dx = ti.cast(j, ti.f32) + ti.f32(0.5) - cu
                    d2 = dx * dx + dy * dy
                    if d2 <= r2:
                        surf = d[p] - ti.sqrt(r2 - d2)  # front surface of the sphere
                        q = ti.cast((surf - dmin) * dscale, ti.i64)
                        q = ti.min(ti.max(q, ti.i64(0)), ti.i64(self.DEPTH_LEVELS))
                        k = (q << self.INDEX_BITS) | ti.cast(p, ti.i64)
                        ti.atomic_min(key[i, j], k)

    @ti.kernel
    def _shade_pass(
        self,
        u: ti.types.ndarray(dtype=ti.f32, ndim=1),
        v: ti.types.ndarray(dtype=ti.f32, ndim=1),
        r: ti.types.ndarray(dtype=ti.f32, ndim=1),
        col: ti.types.ndarray(dtype=ti.f32, ndim=2),
        key: ti.types.ndarray(dtype=ti.i64, ndim=2),
        img: ti.types.ndarray(dtype=ti.u8, ndim=3),
        lx: ti.f32,
        ly: ti.f32,
        lz: ti.f32,
        ambient: ti.f32,
    ):
        mask = ti.i64((1 << self.INDEX_BITS) - 1)
        for i, j in ti.ndrange(key.shape[0], key.shape[1]):
            k = key[i, j]
            if k != ti.i64(self.EMPTY):
                p = ti.cast(k & mask, ti.i32)
                inv = ti.f32(1.0) / r[p]
                nx = (ti.cast(j, ti.f32) + ti.f32(0.5) - u[p]) * inv
                ny = (v[p] - ti.cast(i, ti.f32) - ti.f32(0.5)) * inv  # screen up is -row
                nz = ti.sqrt(ti.max(ti.f32(0.0), ti.f32(1.0) - nx * nx - ny * ny))
                lam = ti.max(ti.f32(0.0), nx * lx + ny * ly + nz * lz)
                # the rim factor darkens silhouettes so pale spheres stand out on white
                s = (ambient + (ti.f32(1.0) - ambient) * lam) * (ti.f32(0.8) + ti.f32(0.2) * nz)
                for c in ti.static(range(3)):
                    val = ti.min(ti.f32(255.0), col[p, c] * s * ti.f32(255.0) + ti.f32(0.5))
                    img[i, j, c] = ti.cast(val, ti.u8)

    # -- public -------------------------------------------------------------------------
    def render(self, positions, radii, colors, tubes=(), segments=()):
        """Render one frame.

        Parameters
        ----------
        positions : array_like
            (n, 3) sphere centres, metres.
        radii : array_like
            (n,) radii, metres (a scalar broadcasts).
        colors : array_like
            (n, 3) uint8 or float in [0, 1] (one colour broadcasts).
        tubes : sequence of (x, z, radius)
            Tubes (cylinders along y spanning the full depth). Front view: filled steel-grey
            discs with a dark outline drawn over the particles, as the tubes hide what lies
            behind them. Side view: translucent horizontal bands at z ± radius with outlines.
        segments : sequence of ((a0, z0), (a1, z1))
            Wall outline segments in view-plane coordinates (x–z for the front view, y–z for the
            side view), drawn as dark 2-px lines.

        Returns
        -------
        numpy.ndarray
            (height, width, 3) uint8, row 0 at the top (max z).
        """
        if runtime.current() is None:  # the runtime may have been reset since construction
            runtime.ensure("cpu", "f32")
        img = np.empty((self.height, self.width, 3), dtype=np.uint8)
        img[:] = np.asarray(self.background, dtype=np.uint8)
        pos = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
        n = len(pos)
        if n > self.max_particles:
            raise ValueError(f"{n} particles exceed max_particles={self.max_particles}")
        if n:
            rad = np.broadcast_to(np.asarray(radii, dtype=np.float64), (n,))
            col = _as_rgb01(colors, n)
            u, v = self.to_pixel(pos[:, self._hax], pos[:, 2])
            rp = np.maximum(rad * self.scale, self.MIN_RADIUS_PX)
            d = self._depth(pos) * self.scale
            # cull non-finite and off-image spheres so the kernel only sees sane boxes
            keep = (
                np.isfinite(u) & np.isfinite(v) & np.isfinite(d) & np.isfinite(rp)
                & (u + rp >= 0) & (u - rp <= self.width) & (v + rp >= 0) & (v - rp <= self.height)
            )
            if not keep.all():
                u, v, d, rp, col = u[keep], v[keep], d[keep], rp[keep], col[keep]
            m = len(u)
            if m:
                u32, v32, d32, r32 = (np.ascontiguousarray(a, dtype=np.float32) for a in (u, v, d, rp))
                dmin = float(np.min(d - rp)) - 1.0
                dmax = float(np.max(d)) + 1.0
                dscale = self.DEPTH_LEVELS / (dmax - dmin)
                self._key.fill(self.EMPTY)
                self._depth_pass(u32, v32, d32, r32, self._key, m, dmin, dscale)
                lx, ly, lz = self._light
                self._shade_pass(u32, v32, r32, np.ascontiguousarray(col), self._key, img,
                                 lx, ly, lz, self.ambient)
        if len(tubes) or len(segments):
            img = self._overlay(img, tubes, segments)
        return img

    def _overlay(self, img, tubes, segments):
        from PIL import Image, ImageDraw

        tubes = np.asarray(tubes, dtype=np.float64).reshape(-1, 3)
        if self.view == "side" and len(tubes):
            # bands spanning the box depth; blended in numpy because ImageDraw has no alpha on RGB
            (lo, hi) = self.bounds
            c0, _ = self.to_pixel(lo[1], 0.0)
            c1, _ = self.to_pixel(hi[1], 0.0)
            j0, j1 = max(0, int(np.floor(c0))), min(self.width, int(np.ceil(c1)))
            f = img.astype(np.float32)
            for _x, z, r in tubes:
                _, top = self.to_pixel(0.0, z + r)
                _, bot = self.to_pixel(0.0, z - r)
                i0, i1 = max(0, int(np.floor(top))), min(self.height, int(np.ceil(bot)))
                if i1 > i0 and j1 > j0:
                    f[i0:i1, j0:j1] = 0.6 * f[i0:i1, j0:j1] + 0.4 * np.asarray(STEEL, np.float32)
            img = np.rint(f).astype(np.uint8)
        pil = Image.fromarray(img)
        draw = ImageDraw.Draw(pil)
        # Pillow's integer coordinate k is the centre of pixel k, ours is k + 0.5: lines shift by
        # 0.5; an ellipse box is inclusive of both end pixels, so its far corner shifts by 1
        for _x, z, r in tubes:
            if self.view == "front":
                cu, cv = self.to_pixel(_x, z)
                rp = r * self.scale
                box = [cu - rp, cv - rp, cu + rp - 1.0, cv + rp - 1.0]
                draw.ellipse(box, fill=STEEL, outline=DARK, width=2 if rp >= 4 else 1)
            else:
                c0, _ = self.to_pixel(self.bounds[0][1], 0.0)
                c1, _ = self.to_pixel(self.bounds[1][1], 0.0)
                for zz in (z + r, z - r):
                    _, row = self.to_pixel(0.0, zz)
                    draw.line([(c0 - 0.5, row - 0.5), (c1 - 0.5, row - 0.5)], fill=DARK, width=1)
        for (a0, z0), (a1, z1) in segments:
            p0 = self.to_pixel(a0, z0)
            p1 = self.to_pixel(a1, z1)
            draw.line([(p0[0] - 0.5, p0[1] - 0.5), (p1[0] - 0.5, p1[1] - 0.5)], fill=DARK, width=2)
        return np.asarray(pil).copy()


# ----------------------------------------------------------------------------- annotations


def _font(size=None):
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size) if size else ImageFont.load_default()
    except TypeError:  # Pillow < 10.1 has no size argument
        return ImageFont.load_default()


def add_colorbar(image, vmin, vmax, label="speed [mm/s]", cmap="viridis", n_ticks=5):
    """Append a vertical colour bar with tick labels to the right of an image.

    Parameters
    ----------
    image : numpy.ndarray
        (H, W, 3) uint8.
    vmin, vmax : float
        Scale ends, in the units of ``label`` (convert before calling: the bar only labels).
    label : str
        Text above the bar.
    cmap : {"viridis"}
    n_ticks : int
        Number of labelled ticks, evenly spaced, including both ends.

    Returns
    -------
    numpy.ndarray
        (H, W + panel, 3) uint8; the input is not modified.
    """
    from PIL import Image, ImageDraw

    img = np.asarray(image, dtype=np.uint8)
    h = img.shape[0]
    font = _font()
    probe = ImageDraw.Draw(Image.new("RGB", (1, 1)))
    ticks = np.linspace(vmin, vmax, max(2, int(n_ticks)))
    texts = [f"{t:.3g}" for t in ticks]
    tw = max(probe.textlength(t, font=font) for t in texts)
    bar_x, bar_w, top, bottom = 8, 14, 22, 10
    panel_w = int(math.ceil(max(bar_x + bar_w + 6 + tw + 6, probe.textlength(label, font=font) + 10)))
    panel = np.full((h, panel_w, 3), 255, dtype=np.uint8)
    bar_h = max(2, h - top - bottom)
    grad = colormap(np.linspace(1.0, 0.0, bar_h), cmap)  # top of the bar = vmax
    panel[top:top + bar_h, bar_x:bar_x + bar_w] = grad[:, None, :]
    pil = Image.fromarray(np.concatenate([img, panel], axis=1))
    draw = ImageDraw.Draw(pil)
    x0 = img.shape[1] + bar_x
    draw.rectangle([x0 - 1, top - 1, x0 + bar_w, top + bar_h], outline=DARK)
    draw.text((img.shape[1] + 4, 4), label, fill=DARK, font=font)
    for t, s in zip(ticks, texts, strict=True):
        frac = 0.0 if vmax == vmin else (t - vmin) / (vmax - vmin)
        y = top + (1.0 - frac) * (bar_h - 1)
        draw.line([(x0 + bar_w, y), (x0 + bar_w + 3, y)], fill=DARK)
        draw.text((x0 + bar_w + 6, y), s, fill=DARK, font=font, anchor="lm")
    return np.asarray(pil).copy()


def add_caption(image, text, color=(0, 0, 0)):
    """Write ``text`` at the top-left of an image on a pale box (readable over particles).

    Parameters
    ----------
    image : numpy.ndarray
        (H, W, 3) uint8.
    text : str
        E.g. ``"t = 1.20 s   N = 9,812   Q = 130 g/s"``; newlines allowed.
    color : (r, g, b)

    Returns
    -------
    numpy.ndarray
        New image, same shape.
    """
    from PIL import Image, ImageDraw

    pil = Image.fromarray(np.asarray(image, dtype=np.uint8)).convert("RGBA")
    font = _font()
    over = Image.new("RGBA", pil.size, (0, 0, 0, 0))
    draw = ImageDraw.Draw(over)
    x0, y0, x1, y1 = draw.multiline_textbbox((4, 3), text, font=font)
    draw.rectangle([x0 - 2, y0 - 2, x1 + 2, y1 + 2], fill=(255, 255, 255, 190))
    draw.multiline_text((4, 3), text, fill=tuple(color) + (255,), font=font)
    return np.asarray(Image.alpha_composite(pil, over).convert("RGB")).copy()


# ----------------------------------------------------------------------------- output


def write_png(image, path):
    """Write an (H, W, 3) uint8 image as PNG; returns the path."""
    import imageio.v3 as iio

    path = os.fspath(path)
    iio.imwrite(path, np.asarray(image, dtype=np.uint8), extension=".png")
    return path


def write_gif(frames, path, fps=10, subsample=1, colors=64, optimize=True):
    """Write frames as a looping GIF.

    All frames are mapped, without dithering, onto one shared palette computed from a few of
    them. A pixel that does not change then keeps exactly its colour, so Pillow's GIF writer
    (``optimize``) stores it as transparent and the file holds little more than what moved.
    Pillow merges identical consecutive frames into one longer frame.

    Parameters
    ----------
    frames : sequence of numpy.ndarray
        Equal-shape (H, W, 3) uint8 images.
    path : str or path-like
    fps : float
        Frames per second.
    subsample : int
        Keep every ``subsample``-th frame (the duration per kept frame grows to match).
    colors : int
        Shared palette size, at most 255 (one index stays free for transparency): fewer colours
        give a smaller file and coarser shading. 40 frames of 300 × 600 px of a moving dense bed
        take about 2.2 MB at 64 colours, 3.2 MB at 128, 1.6 MB at 32.
    optimize : bool
        Let Pillow store unchanged pixels as transparent.

    Returns
    -------
    str
        The path written.
    """
    import imageio.v3 as iio
    from PIL import Image

    step = max(1, int(subsample))
    kept = [np.asarray(f, dtype=np.uint8) for f in list(frames)[::step]]
    if not kept:
        raise ValueError("write_gif needs at least one frame")
    shapes = {f.shape for f in kept}
    if len(shapes) != 1 or len(kept[0].shape) != 3 or kept[0].shape[2] != 3:
        raise ValueError(f"frames must all have one (H, W, 3) shape, got {sorted(shapes)}")
    ncol = int(np.clip(colors, 2, 255))
    # palette from up to 4 frames spread over the sequence, stacked into one image
    sample = np.concatenate([kept[i] for i in np.unique(np.linspace(0, len(kept) - 1, 4).astype(int))])
    pal = Image.fromarray(sample).quantize(ncol, method=Image.Quantize.MEDIANCUT)
    mapped = np.stack([
        np.asarray(Image.fromarray(f).quantize(palette=pal, dither=Image.Dither.NONE).convert("RGB"))
        for f in kept
    ])
    path = os.fspath(path)
    iio.imwrite(path, mapped, extension=".gif", plugin="pillow", duration=1000.0 * step / float(fps),
                loop=0, optimize=bool(optimize))
    return path


class FrameRecorder:
    """Collect rendered frames of a run (front view, optionally side by side with a side view).

    The exchanger run (:mod:`sweeps.run`) uses it; nothing in the engine renders.

    Parameters
    ----------
    front : Renderer
        Main view.
    side : Renderer, optional
        Second view, placed right of the first (padded to the taller height).
    tubes : sequence of (x, z, radius)
        Static tubes drawn in every frame (both views).
    segments_front, segments_side : sequence of ((a0, z0), (a1, z1))
        Static wall outlines for each view, in that view's plane coordinates.
    frames_dir : str or path-like, optional
        If given, every captured frame is also saved there as ``frame_00012.png``.
    colorbar : (vmin, vmax, label), optional
        Colour bar appended to every frame (use with a fixed speed scale).
    keep : bool
        Keep frames in memory for :meth:`save_gif` (turn off for very long runs saved as PNGs).
    """

    def __init__(self, front, side=None, tubes=(), segments_front=(), segments_side=(),
                 frames_dir=None, colorbar=None, keep=True):
        self.front, self.side = front, side
        self.tubes = list(tubes)
        self.segments_front, self.segments_side = list(segments_front), list(segments_side)
        self.frames_dir = os.fspath(frames_dir) if frames_dir is not None else None
        if self.frames_dir:
            os.makedirs(self.frames_dir, exist_ok=True)
        self.colorbar = colorbar
        self.keep = keep
        self.frames: list[np.ndarray] = []
        self.count = 0

    def capture(self, positions, radii, colors, caption=None):
        """Render the current state, append it, save the PNG if asked; returns the frame."""
        img = self.front.render(positions, radii, colors, self.tubes, self.segments_front)
        if self.side is not None:
            img2 = self.side.render(positions, radii, colors, self.tubes, self.segments_side)
            h = max(img.shape[0], img2.shape[0])
            gap = np.full((h, 6, 3), 255, dtype=np.uint8)
            img = np.concatenate([_pad_to_height(img, h), gap, _pad_to_height(img2, h)], axis=1)
        if self.colorbar is not None:
            vmin, vmax, label = self.colorbar
            img = add_colorbar(img, vmin, vmax, label)
        if caption:
            img = add_caption(img, caption)
        if self.frames_dir:
            write_png(img, os.path.join(self.frames_dir, f"frame_{self.count:05d}.png"))
        if self.keep:
            self.frames.append(img)
        self.count += 1
        return img

    def save_gif(self, path, fps=10, subsample=1, colors=64):
        """Write the kept frames as a looping GIF (see :func:`write_gif`); returns the path."""
        return write_gif(self.frames, path, fps=fps, subsample=subsample, colors=colors)

    def clear(self):
        """Drop the kept frames (the PNG numbering continues)."""
        self.frames.clear()

    def restore(self, frames, count=None):
        """Start from frames captured before (a resumed run): keep them for :meth:`save_gif` and number
        the next PNG ``count`` (default: one past them)."""
        if self.keep:
            self.frames = [np.asarray(f, dtype=np.uint8) for f in frames]
        self.count = len(frames) if count is None else int(count)


def _pad_to_height(img, h):
    if img.shape[0] == h:
        return img
    pad = np.full((h - img.shape[0],) + img.shape[1:], 255, dtype=np.uint8)
    return np.concatenate([img, pad], axis=0)


__all__: Sequence[str] = [
    "BAND_COLORS",
    "FrameRecorder",
    "Renderer",
    "add_caption",
    "add_colorbar",
    "colormap",
    "colors_by_band",
    "colors_by_speed",
    "colors_by_value",
    "write_gif",
    "write_png",
]
