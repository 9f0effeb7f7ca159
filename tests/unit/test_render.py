"""Unit tests of the off-screen renderer: geometry of the splats, depth order, overlays, colours, GIFs."""

import numpy as np
import pytest

from taichi_dem import render as R

BOX = ((0.0, 0.0, 0.0), (0.1, 0.05, 0.1))  # 400 x 400 px at 4000 px/m in the front view
BG = np.array([255, 255, 255], dtype=np.uint8)


@pytest.fixture(scope="module")
def front():
    return R.Renderer(BOX, view="front", height_px=400)


@pytest.fixture(scope="module")
def side():
    return R.Renderer(BOX, view="side", height_px=400)


def _covered(img):
    return np.any(img != BG, axis=-1)


def test_size_from_aspect(front, side):
    assert (front.height, front.width) == (400, 400)
    assert (side.height, side.width) == (400, 200)
    assert front.scale == pytest.approx(4000.0)


def test_single_sphere_disc_size_and_place(front):
    r_m = 0.005  # 20 px
    img = front.render([[0.03, 0.02, 0.06]], [r_m], [[200, 60, 60]])
    assert img.shape == (400, 400, 3) and img.dtype == np.uint8
    mask = _covered(img)
    r_px = r_m * front.scale
    assert mask.sum() == pytest.approx(np.pi * r_px**2, rel=0.10)
    rows, cols = np.nonzero(mask)
    # expected centre: column from x, row from the top (max z)
    assert cols.mean() + 0.5 == pytest.approx(0.03 * 4000, abs=1.0)
    assert rows.mean() + 0.5 == pytest.approx((0.1 - 0.06) * 4000, abs=1.0)


def test_shading_brighter_upper_left(front):
    img = front.render([[0.05, 0.02, 0.05]], [0.005], [[1.0, 1.0, 1.0]]).astype(int)
    c = 200
    assert img[c - 10, c - 10].sum() > img[c + 10, c + 10].sum()


@pytest.mark.parametrize("order", [0, 1])
def test_nearer_sphere_wins_front(front, order):
    # red at y = 0.01 (nearer the glass), blue at y = 0.03; both discs cover (0.05, 0.05)
    pos = [[0.05, 0.01, 0.05], [0.053, 0.03, 0.05]]
    col = [[255, 0, 0], [0, 0, 255]]
    if order:
        pos, col = pos[::-1], col[::-1]
    img = front.render(pos, [0.006, 0.006], col)
    overlap = img[190:210, 205:215].reshape(-1, 3).astype(int)
    assert np.all(overlap[:, 0] > 0) and np.all(overlap[:, 2] == 0)


@pytest.mark.parametrize("order", [0, 1])
def test_nearer_sphere_wins_side(side, order):
    # side view looks towards -x: the larger x is nearer
    pos = [[0.08, 0.025, 0.05], [0.02, 0.027, 0.05]]
    col = [[0, 255, 0], [0, 0, 255]]
    if order:
        pos, col = pos[::-1], col[::-1]
    img = side.render(pos, [0.006, 0.006], col)
    c, r = side.to_pixel(0.026, 0.05)
    patch = img[int(r) - 5:int(r) + 5, int(c) - 5:int(c) + 5].reshape(-1, 3).astype(int)
    assert np.all(patch[:, 1] > 0) and np.all(patch[:, 2] == 0)


def test_deterministic(front):
    rng = np.random.default_rng(1)
    pos = rng.uniform(BOX[0], BOX[1], (3000, 3))
    pos[:, 1] = 0.01  # many exact depth ties between overlapping spheres
    col = R.colors_by_band(np.arange(3000))
    a = front.render(pos, 0.002, col)
    b = front.render(pos, 0.002, col)
    assert np.array_equal(a, b)


def test_tubes_and_segments_front(front):
    img = front.render(np.zeros((0, 3)), np.zeros(0), np.zeros((0, 3)),
                       tubes=[(0.05, 0.05, 0.01)], segments=[((0.0, 0.02), (0.1, 0.02))])
    assert tuple(img[200, 200]) == R.STEEL
    rows, cols = np.nonzero(_covered(img[:300]))  # tube only (the segment is lower)
    assert cols.mean() + 0.5 == pytest.approx(200, abs=0.6)
    assert rows.mean() + 0.5 == pytest.approx(200, abs=0.6)
    ring = img[200, 200 - 41:200 - 37]  # the dark outline at the rim (r = 40 px)
    assert any(tuple(p) == R.DARK for p in ring)
    line_row = int(round((0.1 - 0.02) * 4000))
    assert np.all(np.any(img[line_row - 1:line_row + 1, 10:390] == R.DARK, axis=(0, 2)))


def test_tubes_over_particles_front(front):
    img = front.render([[0.05, 0.001, 0.05]], [0.003], [[255, 0, 0]], tubes=[(0.05, 0.05, 0.01)])
    assert tuple(img[200, 200]) == R.STEEL


def test_tubes_side_band(side):
    img = side.render(np.zeros((0, 3)), np.zeros(0), np.zeros((0, 3)), tubes=[(0.05, 0.05, 0.01)])
    c, r = side.to_pixel(0.025, 0.05)
    assert np.any(img[int(r), int(c)] != BG)
    assert np.all(img[10, int(c)] == BG)


def test_empty_particle_set(front):
    img = front.render(np.zeros((0, 3)), np.zeros(0), np.zeros((0, 3)))
    assert img.shape == (400, 400, 3)
    assert np.all(img == BG)


def test_offscreen_and_nonfinite_are_culled(front):
    img = front.render([[5.0, 0.0, 5.0], [np.nan, 0.0, 0.0]], [0.001, 0.001], [[1, 0, 0], [1, 0, 0]])
    assert np.all(img == BG)


def test_colors_by_band_cycles():
    c = R.colors_by_band(np.arange(8))
    assert c.shape == (8, 3) and c.dtype == np.uint8
    assert len({tuple(x) for x in c[:4]}) == 4
    assert np.array_equal(c[:4], c[4:])
    assert np.all(c.astype(int).sum(axis=1) < 3 * 250)  # the "white" band stays visible on white
    # heights: cut into equal bands from the bottom
    h = R.colors_by_band(np.array([0.0, 0.3, 0.6, 0.99]), n_bands=4)
    assert np.array_equal(h, R.BAND_COLORS)


def test_colors_by_speed_monotone():
    s = np.linspace(0.0, 2.0, 50)
    c, (vmin, vmax) = R.colors_by_speed(s)
    assert (vmin, vmax) == (0.0, 2.0)
    lum = c.astype(float) @ np.array([0.2126, 0.7152, 0.0722])
    assert np.all(np.diff(lum) >= -1.0)
    assert lum[-1] - lum[0] > 100
    c2, rng = R.colors_by_speed(np.zeros((3, 3)), vmax=None)
    assert c2.shape == (3, 3) and rng[1] > rng[0]
    with pytest.raises(ValueError):
        R.colors_by_speed(s, cmap="jet")


def test_colorbar_and_caption(front):
    img = front.render([[0.05, 0.02, 0.05]], [0.004], [[0.2, 0.4, 0.8]])
    bar = R.add_colorbar(img, 0.0, 12.0)
    assert bar.shape[0] == 400 and bar.shape[1] > 400 + 30
    assert np.array_equal(bar[:, :400], img)
    cap = R.add_caption(img, "t = 1.20 s   N = 9,812   Q = 130 g/s")
    assert cap.shape == img.shape
    assert np.any(cap[:15, :100] != img[:15, :100])


def test_write_gif_and_png(tmp_path, front):
    import imageio.v3 as iio

    small = R.Renderer(BOX, height_px=60)
    frames = [small.render([[0.05, 0.02, 0.02 + 0.01 * k]], [0.005], [[200, 50, 50]]) for k in range(5)]
    path = R.write_gif(frames, tmp_path / "a.gif", fps=5)
    back = iio.imread(path, index=None)
    assert back.shape[0] == 5 and back.shape[1:3] == (60, 60)
    # the shared palette keeps the colours close to the originals
    assert np.abs(back[3, ..., :3].astype(int) - frames[3]).mean() < 4.0
    p = R.write_png(frames[0], tmp_path / "a.png")
    assert iio.imread(p).shape == (60, 60, 3)
    with pytest.raises(ValueError):
        R.write_gif([frames[0], frames[0][:30]], tmp_path / "b.gif")


def test_gif_of_static_frames_is_small(tmp_path):
    import imageio.v3 as iio

    # unchanged pixels become transparent, so repeated frames add almost nothing
    r = R.Renderer(BOX, height_px=200)
    rng = np.random.default_rng(2)
    pos = rng.uniform(BOX[0], BOX[1], (2000, 3))
    img = r.render(pos, 0.001, R.colors_by_band(pos[:, 2]))
    frames = [R.add_caption(img, f"t = {k:.2f} s") for k in range(20)]  # only the caption changes
    R.write_gif(frames[:1], tmp_path / "one.gif")
    R.write_gif(frames, tmp_path / "many.gif")
    assert (tmp_path / "many.gif").stat().st_size < 1.5 * (tmp_path / "one.gif").stat().st_size
    assert iio.imread(tmp_path / "many.gif", index=None).shape[0] == 20


def test_frame_recorder(tmp_path, front, side):
    rec = R.FrameRecorder(front, side, tubes=[(0.05, 0.05, 0.005)],
                          segments_front=[((0.0, 0.0), (0.1, 0.0))], frames_dir=tmp_path / "frames",
                          colorbar=(0.0, 10.0, "speed [mm/s]"))
    for k in range(3):
        rec.capture([[0.05, 0.02, 0.08 - 0.01 * k]], [0.003], [[0, 0, 255]], caption=f"t = {k:.2f} s")
    assert len(rec.frames) == 3
    assert sorted(p.name for p in (tmp_path / "frames").iterdir()) == [
        "frame_00000.png", "frame_00001.png", "frame_00002.png"]
    assert rec.frames[0].shape[1] > 400 + 6 + 200
    assert (tmp_path / "r.gif").exists() is False
    rec.save_gif(tmp_path / "r.gif")
    assert (tmp_path / "r.gif").stat().st_size > 0


def test_bad_arguments():
    with pytest.raises(ValueError):
        R.Renderer(BOX, view="top")
    with pytest.raises(ValueError):
        R.Renderer(((0, 0, 0), (0, 1, 1)))
    r = R.Renderer(BOX, height_px=20, max_particles=2)
    with pytest.raises(ValueError):
        r.render(np.zeros((3, 3)), np.ones(3), np.zeros((3, 3)))
    with pytest.raises(ValueError):
        r.render(np.zeros((1, 3)), np.ones(1), np.zeros((2, 3)))
