"""Frames of a resumed run: from the PNGs written as they went, else from the stopped run's GIF."""

import numpy as np

from sweeps import frames as F
from taichi_dem.render import write_gif, write_png


def _frames(n, shape=(40, 60)):
    out = []
    for k in range(n):
        img = np.full(shape + (3,), 255, np.uint8)
        img[5:15, 4 * k: 4 * k + 8] = (200, 30, 30)  # a block that moves right
        out.append(img)
    return out


def test_pngs_before_the_checkpoint_are_kept_and_later_ones_dropped(tmp_path):
    cache = F.frames_dir(tmp_path, save_pngs=False)
    cache.mkdir()
    imgs = _frames(7)
    for k, img in enumerate(imgs):
        write_png(img, cache / f"frame_{k:05d}.png")
    kept, note = F.earlier_frames(tmp_path, 5, save_pngs=False)
    assert note == "" and len(kept) == 5
    assert all(np.array_equal(a, b) for a, b in zip(kept, imgs[:5], strict=True))
    assert sorted(p.name for p in cache.iterdir()) == [f"frame_{k:05d}.png" for k in range(5)]
    F.drop_cache(tmp_path)
    assert not cache.exists()


def test_gif_frames_come_back_with_merged_repeats_expanded(tmp_path):
    imgs = _frames(4)
    imgs = [imgs[0], imgs[1], imgs[1], imgs[1], imgs[2], imgs[3]]  # Pillow stores frame 1 once, 3 times as long
    write_gif(imgs, tmp_path / "flow.gif", fps=10)
    back = F.gif_frames(tmp_path / "flow.gif", fps=10)
    assert len(back) == 6
    for a, b in zip(back, imgs, strict=True):
        assert np.abs(a.astype(int) - b).mean() < 2.0  # one shared palette: colours within a few levels
    kept, note = F.earlier_frames(tmp_path, 4, save_pngs=False, fps=10)  # no PNGs: the GIF's first four
    assert len(kept) == 4 and note == ""


def test_missing_frames_are_reported(tmp_path):
    kept, note = F.earlier_frames(tmp_path, 3, save_pngs=True)
    assert kept == [] and "3 of the 3 frames" in note
