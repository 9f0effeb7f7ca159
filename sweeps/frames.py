"""The frames of a run's ``flow.gif`` across a resume.

A run writes every frame as it is captured to ``frames/`` (when ``output.save_pngs``) or to a cache
``.frames/`` (removed once the GIF is written), and its checkpoints record how many frames it had. A resumed
run starts from the frames before its checkpoint: the PNGs when they are all there (a run killed after a
checkpoint), else the frames of the ``flow.gif`` the stopped run wrote (a run that ended, was interrupted or
blew up: its GIF and its checkpoint were written together). Frames after the checkpoint are dropped, so the
GIF of a resumed run is the GIF of the straight run.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

CACHE = ".frames"
_PNG = re.compile(r"frame_(\d{5})\.png$")


def frames_dir(out: Path, save_pngs: bool) -> Path:
    """Where a run writes its frames as PNGs."""
    return Path(out) / ("frames" if save_pngs else CACHE)


def _pngs(folder: Path) -> dict[int, Path]:
    if not folder.is_dir():
        return {}
    return {int(m.group(1)): p for p in folder.iterdir() if (m := _PNG.match(p.name))}


def gif_frames(path: Path, fps: float = 10.0) -> list[np.ndarray]:
    """The frames of a GIF as (H, W, 3) uint8 images, a frame held for k frame times repeated k times
    (Pillow merges identical consecutive frames into one longer one when it writes)."""
    from PIL import Image, ImageSequence

    out = []
    with Image.open(path) as im:
        for fr in ImageSequence.Iterator(im):
            reps = max(1, round(float(fr.info.get("duration", 1000.0 / fps)) * fps / 1000.0))
            rgb = np.asarray(fr.convert("RGB"), dtype=np.uint8)
            out += [rgb] * reps
    return out


def earlier_frames(out: Path, count: int, save_pngs: bool, fps: float = 10.0) -> tuple[list[np.ndarray], str]:
    """The first ``count`` frames of the run in ``out`` and a note (empty, or what could not be found);
    PNGs of later frames are removed."""
    out = Path(out)
    folder = frames_dir(out, save_pngs)
    pngs = _pngs(folder)
    for k, p in pngs.items():
        if k >= count:
            p.unlink()
    if count <= 0:
        return [], ""
    if all(k in pngs for k in range(count)):
        import imageio.v3 as iio

        return [np.asarray(iio.imread(pngs[k]), dtype=np.uint8)[..., :3] for k in range(count)], ""
    gif = out / "flow.gif"
    frames = gif_frames(gif, fps)[:count] if gif.exists() else []
    note = "" if len(frames) == count else (f"flow.gif: {count - len(frames)} of the {count} frames before the "
                                            f"resume were not found ({folder.name}/ and flow.gif)")
    return frames, note


def drop_cache(out: Path) -> None:
    """Remove the frame cache of a run whose GIF is written."""
    import shutil

    shutil.rmtree(Path(out) / CACHE, ignore_errors=True)
